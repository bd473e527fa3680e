//! Per-mode quantities, the continuum comparison, and the files: modes.parquet, lamb.parquet,
//! modes.md, modes.csv (schemas/modes.json).
//!
//! Generalized mass (seed paper §3, Fig. 2b): θ_αᵀ M θ_α with θ_α scaled so that its largest
//! translational component is 1, divided by the total mass. That is Abaqus' default
//! ("displacement") eigenvector normalisation, the one the seed's FE model reports; a
//! mass-normalised θ would give 1 for every mode. Rotations are left out of the scaling (they
//! are not lengths; the seed's axisymmetric continuum elements have none).
//!
//! Coupling to the contact zone: r is a unit z displacement of the bottom-cap particles (centre
//! below the lowest point + cap height). The cap's effective mass of mode α,
//! (θᵀMr)²/(θᵀMθ), divided by the cap mass rᵀMr, is independent of the scaling of θ and sums to
//! 1 over all 6N modes (rigid ones included): the share of a z displacement of the contact zone
//! that excites mode α.

use std::path::{Path, PathBuf};

use super::lamb::{self, Continuum, LambMode};
use super::solve::Eigen;
use super::stiffness::System;
use super::{Loaded, ModesError, ModesOptions, RIGID_MODES};
use crate::engine::math::Vec3;
use crate::record::parquet::{Cell, ColType, Table, TableSpec};

/// A mode with less than this share of θᵀMθ in radial displacement is "torsional-like": the
/// continuum's torsional modes have none, its spheroidal modes of degree n ≤ 4 well over 10 %.
pub const TORSIONAL_RADIAL_FRACTION: f64 = 0.1;

/// Relative frequency gap that separates two DEM multiplets (in the default specimen the
/// disorder splits a multiplet by ≤ 1.4 % with gaps ≤ 0.5 % inside it, and neighbouring
/// multiplets lie ≥ 6 % apart; recordings/paper/modes/README.md).
pub const MULTIPLET_GAP: f64 = 0.02;

/// The paper's continuum sphere (seed §3: "E = 7.4 GPa, ρ = 1920 kg/m³, ν = 0.2", D = 16 mm).
/// A ball built for another diameter is compared with the paper's material at that diameter.
pub const PAPER_CONTINUUM: Continuum =
    Continuum { youngs_modulus_pa: 7.4e9, poisson_ratio: 0.2, density_kg_per_m3: 1920.0, diameter_m: 16e-3 };

use ColType::*;

pub const MODES: TableSpec = TableSpec {
    name: "modes",
    row: "one elastic eigenmode of the bonded specimen at rest (rigid-body modes excluded)",
    columns: &[
        ("mode", U32, "1", "1-based index of the elastic mode, ascending in frequency"),
        ("eigenvalue_rad2_per_s2", F64, "rad^2/s^2", "lambda = omega^2 of K theta = lambda M theta"),
        ("angular_frequency_rad_per_s", F64, "rad/s", "omega"),
        ("frequency_hz", F64, "Hz", "omega / (2 pi)"),
        ("period_s", F64, "s", "2 pi / omega"),
        (
            "generalized_mass_fraction",
            F64,
            "1",
            "theta^T M theta / total mass, theta scaled so its largest translational component is 1 (seed Fig. 2b)",
        ),
        ("translational_mass_fraction", F64, "1", "the translational part of generalized_mass_fraction"),
        (
            "cap_effective_mass_fraction",
            F64,
            "1",
            "(theta^T M r)^2 / (theta^T M theta * r^T M r), r = unit z displacement of the bottom cap; sums to 1 over all modes",
        ),
        ("cap_mean_uz", F64, "1", "mass-weighted mean z displacement of the cap particles, theta scaled as above"),
        (
            "radial_fraction",
            F64,
            "1",
            "share of theta^T M theta in centre displacement along the radius from the centre of mass",
        ),
        ("tangential_fraction", F64, "1", "share of theta^T M theta in centre displacement across the radius"),
        ("rotational_fraction", F64, "1", "share of theta^T M theta in particle rotation (I |theta_rot|^2)"),
        ("kind", Utf8, "", "torsional-like (radial_fraction < 0.1) or spheroidal-like"),
        ("residual", F64, "1", "|K theta - lambda M theta| / |K theta|"),
    ],
};

pub const LAMB: TableSpec = TableSpec {
    name: "lamb",
    row: "one mode of Lamb's free continuum sphere (multiplicity 2n+1)",
    columns: &[
        (
            "continuum",
            Utf8,
            "",
            "paper (E 7.4 GPa, nu 0.2, rho 1920 kg/m^3; D the ball's recipe diameter, 16 mm for a specimen whose file names none) or measured (the given E, nu; the specimen's D and mass / ball volume)",
        ),
        ("youngs_modulus_pa", F64, "Pa", "E"),
        ("poisson_ratio", F64, "1", "nu"),
        ("density_kg_per_m3", F64, "kg/m^3", "rho"),
        ("diameter_m", F64, "m", "D"),
        ("kind", Utf8, "", "spheroidal or torsional"),
        ("degree", U32, "1", "angular degree n"),
        ("overtone", U32, "1", "1 = lowest root of this kind and degree"),
        ("multiplicity", U32, "1", "2n + 1"),
        ("eta", F64, "1", "omega a / c_s"),
        ("frequency_hz", F64, "Hz", "eta c_s / (2 pi a)"),
        ("period_s", F64, "s", "1 / frequency"),
    ],
};

/// Wall times \[s].
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Timings {
    pub load_s: f64,
    pub assemble_s: f64,
    pub factor_s: f64,
    pub eigensolve_s: f64,
    pub total_s: f64,
}

/// One elastic mode's row.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ModeRow {
    pub mode: u32,
    pub eigenvalue_rad2_per_s2: f64,
    pub frequency_hz: f64,
    pub period_s: f64,
    pub generalized_mass_fraction: f64,
    pub translational_mass_fraction: f64,
    pub cap_effective_mass_fraction: f64,
    pub cap_mean_uz: f64,
    pub radial_fraction: f64,
    pub tangential_fraction: f64,
    pub rotational_fraction: f64,
    pub kind: &'static str,
    pub residual: f64,
}

/// Per-mode quantities of θ (any scaling) on a specimen.
pub struct Geometry<'a> {
    pub pos: &'a [Vec3],
    pub mass: &'a [f64],
    pub inertia: &'a [f64],
    pub centre: Vec3,
    pub total_mass: f64,
    pub cap: Vec<usize>,
    pub cap_mass: f64,
}

impl<'a> Geometry<'a> {
    pub fn new(pos: &'a [Vec3], mass: &'a [f64], inertia: &'a [f64], radius: &[f64], cap_height_m: f64) -> Self {
        let total_mass: f64 = mass.iter().sum();
        let centre = pos.iter().zip(mass).map(|(x, m)| x * *m).sum::<Vec3>() / total_mass;
        let lowest = pos.iter().zip(radius).map(|(x, r)| x.z - r).fold(f64::INFINITY, f64::min);
        let cap: Vec<usize> = (0..pos.len()).filter(|&p| pos[p].z < lowest + cap_height_m).collect();
        let cap_mass = cap.iter().map(|&p| mass[p]).sum();
        Self { pos, mass, inertia, centre, total_mass, cap, cap_mass }
    }

    /// The row of mode `theta` (6 per particle) with eigenvalue λ.
    pub fn row(&self, mode: u32, lambda: f64, theta: &[f64], residual: f64) -> ModeRow {
        let n = self.pos.len();
        let t = |p: usize| Vec3::new(theta[6 * p], theta[6 * p + 1], theta[6 * p + 2]);
        let w = |p: usize| Vec3::new(theta[6 * p + 3], theta[6 * p + 4], theta[6 * p + 5]);
        // Scale: largest translational component → +1 (sign fixed by that component).
        let (mut big, mut sign) = (0.0f64, 1.0);
        for p in 0..n {
            for &v in &theta[6 * p..6 * p + 3] {
                if v.abs() > big {
                    big = v.abs();
                    sign = v.signum();
                }
            }
        }
        let scale = if big > 0.0 { sign / big } else { 1.0 };
        let (mut trans, mut radial, mut rot) = (0.0, 0.0, 0.0);
        for p in 0..n {
            let d = t(p) * scale;
            let r = self.pos[p] - self.centre;
            let rn = r.norm();
            trans += self.mass[p] * d.norm_squared();
            if rn > 0.0 {
                radial += self.mass[p] * (d.dot(&r) / rn).powi(2);
            }
            rot += self.inertia[p] * (w(p) * scale).norm_squared();
        }
        let generalized = trans + rot;
        let cap_m_uz: f64 = self.cap.iter().map(|&p| self.mass[p] * theta[6 * p + 2] * scale).sum();
        let radial_fraction = radial / generalized;
        let omega = lambda.max(0.0).sqrt();
        ModeRow {
            mode,
            eigenvalue_rad2_per_s2: lambda,
            frequency_hz: omega / (2.0 * std::f64::consts::PI),
            period_s: 2.0 * std::f64::consts::PI / omega,
            generalized_mass_fraction: generalized / self.total_mass,
            translational_mass_fraction: trans / self.total_mass,
            cap_effective_mass_fraction: if self.cap_mass > 0.0 {
                cap_m_uz * cap_m_uz / (generalized * self.cap_mass)
            } else {
                0.0
            },
            cap_mean_uz: if self.cap_mass > 0.0 { cap_m_uz / self.cap_mass } else { 0.0 },
            radial_fraction,
            tangential_fraction: (trans - radial) / generalized,
            rotational_fraction: rot / generalized,
            kind: if radial_fraction < TORSIONAL_RADIAL_FRACTION { "torsional-like" } else { "spheroidal-like" },
            residual,
        }
    }
}

/// A continuum sphere's lowest modes.
#[derive(Clone, Debug)]
pub struct ContinuumModes {
    pub label: &'static str,
    pub continuum: Continuum,
    pub modes: Vec<LambMode>,
}

impl ContinuumModes {
    /// Modes up to η = 8 and degree 12: more than the lowest 20 DEM modes span.
    pub fn new(label: &'static str, continuum: Continuum) -> Self {
        Self { label, continuum, modes: lamb::modes(continuum.poisson_ratio, 8.0, 12) }
    }
}

/// The whole report of one run.
pub struct Report {
    pub particles: usize,
    pub beams: usize,
    pub n_dof: usize,
    pub total_mass_kg: f64,
    pub cap_particles: usize,
    pub cap_mass_kg: f64,
    pub cap_height_m: f64,
    pub shear_prefactor: f64,
    /// ‖K̃ − K̃ᵀ‖/‖K̃‖ of the beam law (0 for s = 6, the only prefactor `run` accepts).
    pub asymmetry: f64,
    pub shift_rad2_per_s2: f64,
    /// Nonzeros of K's lower triangle and of its sparse Cholesky factor (`None`: the dense path).
    pub nnz_lower: usize,
    pub factor_nnz: Option<usize>,
    /// Eigenvalues of the modes taken as rigid-body modes \[rad²/s²].
    pub rigid_eigenvalues: Vec<f64>,
    pub rows: Vec<ModeRow>,
    pub continua: Vec<ContinuumModes>,
    pub timings: Timings,
    pub command_line: Vec<String>,
    pub specimen: String,
}

impl Report {
    pub fn new(
        loaded: &Loaded,
        system: &System,
        eigen: &Eigen,
        o: &ModesOptions,
        timings: Timings,
    ) -> Result<Self, ModesError> {
        let p = &loaded.built.particles;
        let geometry = Geometry::new(&p.pos, &p.mass, &p.inertia, &p.radius, o.cap_height_m);
        if geometry.cap.is_empty() {
            return Err(ModesError::invalid(
                "--cap-height-m",
                o.cap_height_m,
                "a height that holds at least one particle centre",
            ));
        }
        // The rigid modes are deflated; an elastic eigenvalue this near zero is a seventh zero
        // mode (round-off of K·rigid is ~1e-16 λ_max, the shift 1e-6 × the mean diagonal, the
        // first elastic mode of a connected specimen orders of magnitude above both).
        let threshold = 1e-2 * eigen.shift.abs();
        let n_zero = eigen.eigenvalues.iter().filter(|l| l.abs() < threshold).count();
        if n_zero > 0 {
            return Err(ModesError::invalid(
                "SPECIMEN_DIR",
                o.specimen_dir.display(),
                format!(
                    "a connected specimen with only the {RIGID_MODES} rigid-body zero modes; found {n_zero} more below \
                     {threshold:.3e} rad²/s² (loose particles or a mechanism)"
                ),
            ));
        }
        let rigid_eigenvalues = eigen.rigid_eigenvalues.clone();
        let rows = (0..eigen.eigenvalues.len())
            .map(|k| geometry.row((k + 1) as u32, eigen.eigenvalues[k], &eigen.modes[k], eigen.residuals[k]))
            .collect();
        // The specimen's own ball: the diameter of the smallest centred sphere that holds every
        // particle, and the density of its mass spread over that ball.
        let diameter_m =
            2.0 * p.pos.iter().zip(&p.radius).map(|(x, r)| (x - geometry.centre).norm() + r).fold(0.0, f64::max);
        let volume = std::f64::consts::PI * diameter_m.powi(3) / 6.0;
        let paper = Continuum {
            diameter_m: loaded.nominal_diameter_m.unwrap_or(PAPER_CONTINUUM.diameter_m),
            ..PAPER_CONTINUUM
        };
        let mut continua = vec![ContinuumModes::new("paper", paper)];
        if let Some((e, nu)) = o.measured_elastic {
            continua.push(ContinuumModes::new(
                "measured",
                Continuum {
                    youngs_modulus_pa: e,
                    poisson_ratio: nu,
                    density_kg_per_m3: geometry.total_mass / volume,
                    diameter_m,
                },
            ));
        }
        Ok(Self {
            particles: p.len(),
            beams: loaded.built.beams.len(),
            n_dof: system.n_dof,
            total_mass_kg: geometry.total_mass,
            cap_particles: geometry.cap.len(),
            cap_mass_kg: geometry.cap_mass,
            cap_height_m: o.cap_height_m,
            shear_prefactor: loaded.section.shear_prefactor,
            asymmetry: system.asymmetry,
            shift_rad2_per_s2: eigen.shift,
            nnz_lower: eigen.nnz_lower,
            factor_nnz: eigen.factor_nnz,
            rigid_eigenvalues,
            rows,
            continua,
            timings,
            command_line: o.command_line.clone(),
            specimen: o.specimen_dir.display().to_string(),
        })
    }

    /// Largest rigid-mode frequency \[Hz] (|λ| → √|λ|/2π).
    pub fn rigid_max_frequency_hz(&self) -> f64 {
        self.rigid_eigenvalues.iter().map(|l| l.abs().sqrt() / (2.0 * std::f64::consts::PI)).fold(0.0, f64::max)
    }

    /// The mode table as Markdown.
    pub fn mode_table(&self) -> String {
        let mut s = String::from(
            "| mode | f [kHz] | T [µs] | gen. mass / M | cap eff. mass | cap mean u_z | radial | tangential | rotation | kind |\n\
             |---:|---:|---:|---:|---:|---:|---:|---:|---:|---|\n",
        );
        for r in &self.rows {
            s += &format!(
                "| {} | {:.2} | {:.3} | {:.4} | {:.4} | {:+.4} | {:.3} | {:.3} | {:.3} | {} |\n",
                r.mode,
                r.frequency_hz * 1e-3,
                r.period_s * 1e6,
                r.generalized_mass_fraction,
                r.cap_effective_mass_fraction,
                r.cap_mean_uz,
                r.radial_fraction,
                r.tangential_fraction,
                r.rotational_fraction,
                r.kind
            );
        }
        s
    }

    /// Groups of DEM modes that split one continuum multiplet: runs of modes whose frequencies
    /// differ by less than `MULTIPLET_GAP` (relative), divided by kind (a torsional and a
    /// spheroidal multiplet can overlap in frequency, as T3 and S3 do in the default specimen).
    /// Each group: row indices, ascending, and its kind.
    pub fn multiplets(&self) -> Vec<(Vec<usize>, &'static str)> {
        let mut out = Vec::new();
        let mut start = 0;
        for k in 1..=self.rows.len() {
            let split = k == self.rows.len()
                || self.rows[k].frequency_hz > self.rows[k - 1].frequency_hz * (1.0 + MULTIPLET_GAP);
            if split {
                for (label, kind) in [("torsional-like", "torsional"), ("spheroidal-like", "spheroidal")] {
                    let group: Vec<usize> = (start..k).filter(|&r| self.rows[r].kind == label).collect();
                    if !group.is_empty() {
                        out.push((group, kind));
                    }
                }
                start = k;
            }
        }
        out
    }

    /// The DEM multiplets against the continuum: each group of `multiplets` is matched to the
    /// lowest unused Lamb mode of its kind whose multiplicity 2n+1 equals the group size (the
    /// disorder splits the degeneracy, so groups are compared by their mean). A group with no
    /// such mode (e.g. cut by `--count`) is listed unmatched.
    pub fn comparison_table(&self) -> String {
        let mut s = String::new();
        for c in &self.continua {
            let cs = c.continuum.shear_speed_m_per_s();
            s += &format!(
                "\nContinuum `{}`: E = {:.3} GPa, ν = {:.3}, ρ = {:.0} kg/m³, D = {:.1} mm, c_s = {:.0} m/s\n\n",
                c.label,
                c.continuum.youngs_modulus_pa * 1e-9,
                c.continuum.poisson_ratio,
                c.continuum.density_kg_per_m3,
                c.continuum.diameter_m * 1e3,
                cs
            );
            s += "| DEM modes | DEM kind | DEM f [kHz] mean (min–max) | Lamb mode | ωa/c_s | f Lamb [kHz] | DEM / Lamb |\n\
                  |---|---|---:|---|---:|---:|---:|\n";
            let mut used = vec![false; c.modes.len()];
            for (indices, kind) in self.multiplets() {
                let group: Vec<&ModeRow> = indices.iter().map(|&r| &self.rows[r]).collect();
                let mean = group.iter().map(|r| r.frequency_hz).sum::<f64>() / group.len() as f64;
                let (first, last) = (group[0], group[group.len() - 1]);
                let contiguous = indices.windows(2).all(|w| w[1] == w[0] + 1);
                let names = if contiguous {
                    format!("{}–{}", first.mode, last.mode)
                } else {
                    group.iter().map(|r| r.mode.to_string()).collect::<Vec<_>>().join(", ")
                };
                let dem = format!(
                    "| {names} | {} ×{} | {:.2} ({:.2}–{:.2}) ",
                    kind,
                    group.len(),
                    mean * 1e-3,
                    first.frequency_hz * 1e-3,
                    last.frequency_hz * 1e-3
                );
                let found = c
                    .modes
                    .iter()
                    .enumerate()
                    .position(|(k, m)| !used[k] && m.kind.name() == kind && m.multiplicity() == group.len());
                match found {
                    Some(k) => {
                        used[k] = true;
                        let m = &c.modes[k];
                        let fl = c.continuum.frequency_hz(m);
                        s += &format!(
                            "{dem}| {} n={} ({}) | {:.4} | {:.2} | {:.3} |\n",
                            m.kind.name(),
                            m.degree,
                            m.overtone,
                            m.eta,
                            fl * 1e-3,
                            mean / fl
                        );
                    }
                    None => s += &format!("{dem}| (no {kind} mode with 2n+1 = {}) | | | |\n", group.len()),
                }
            }
        }
        s
    }

    /// The header lines: specimen, matrix, rigid modes, timings.
    pub fn header(&self) -> String {
        let t = &self.timings;
        format!(
            "specimen {}: {} particles, {} beams, {} DOF, total mass {:.4e} kg; shear prefactor {} \
             (beam law asymmetry ‖K̃−K̃ᵀ‖/‖K̃‖ = {:.1e})\n\
             bottom cap: {} particles ({:.3e} kg) within {:.3} mm of the lowest point\n\
             rigid-body modes: 6, deflated; their Rayleigh quotients |λ| ≤ {:.3e} rad²/s² (f ≤ {:.3e} Hz; \
             shift σ = {:.3e} rad²/s²; first elastic λ = {:.3e})\n\
             {}\n\
             wall time: load {:.2} s, assemble {:.2} s, {} {:.2} s, {} {:.2} s, total {:.2} s\n",
            self.specimen,
            self.particles,
            self.beams,
            self.n_dof,
            self.total_mass_kg,
            self.shear_prefactor,
            self.asymmetry,
            self.cap_particles,
            self.cap_mass_kg,
            self.cap_height_m * 1e3,
            self.rigid_eigenvalues.iter().map(|l| l.abs()).fold(0.0, f64::max),
            self.rigid_max_frequency_hz(),
            self.shift_rad2_per_s2,
            self.rows.first().map_or(f64::NAN, |r| r.eigenvalue_rad2_per_s2),
            match self.factor_nnz {
                Some(f) =>
                    format!("nonzeros: K lower triangle {}, Cholesky factor {f} (nested dissection)", self.nnz_lower),
                None => format!(
                    "dense path ({} DOF): K lower triangle {} nonzeros, shifted, inverted and deflated as a dense matrix",
                    self.n_dof, self.nnz_lower
                ),
            },
            t.load_s,
            t.assemble_s,
            if self.factor_nnz.is_some() { "Cholesky" } else { "dense inverse" },
            t.factor_s,
            if self.factor_nnz.is_some() { "eigensolve" } else { "dense eigensolve" },
            t.eigensolve_s,
            t.total_s
        )
    }

    /// Writes modes.parquet, lamb.parquet, modes.csv and modes.md into `dir`.
    pub fn write(&self, dir: &Path) -> Result<Vec<PathBuf>, ModesError> {
        let meta = [
            ("sonofrag.modes.specimen", self.specimen.clone()),
            ("sonofrag.modes.command", self.command_line.join(" ")),
            ("sonofrag.modes.shear_prefactor", self.shear_prefactor.to_string()),
            ("sonofrag.modes.total_mass_kg", self.total_mass_kg.to_string()),
            ("sonofrag.modes.cap_height_m", self.cap_height_m.to_string()),
            ("sonofrag.modes.cap_particles", self.cap_particles.to_string()),
            ("sonofrag.modes.rigid_eigenvalues_rad2_per_s2", format!("{:?}", self.rigid_eigenvalues)),
            ("sonofrag.modes.timings_s", serde_json::to_string(&self.timings).unwrap_or_default()),
        ];
        let mut t = Table::create_with_metadata(dir, &MODES, &meta).map_err(ModesError::Record)?;
        for r in &self.rows {
            let omega = r.eigenvalue_rad2_per_s2.max(0.0).sqrt();
            t.push(&[
                Cell::U32(r.mode),
                Cell::F64(r.eigenvalue_rad2_per_s2),
                Cell::F64(omega),
                Cell::F64(r.frequency_hz),
                Cell::F64(r.period_s),
                Cell::F64(r.generalized_mass_fraction),
                Cell::F64(r.translational_mass_fraction),
                Cell::F64(r.cap_effective_mass_fraction),
                Cell::F64(r.cap_mean_uz),
                Cell::F64(r.radial_fraction),
                Cell::F64(r.tangential_fraction),
                Cell::F64(r.rotational_fraction),
                Cell::Str(Some(r.kind)),
                Cell::F64(r.residual),
            ])
            .map_err(ModesError::Record)?;
        }
        let mut files = vec![t.close().map_err(ModesError::Record)?];
        let mut l = Table::create(dir, &LAMB).map_err(ModesError::Record)?;
        for c in &self.continua {
            for m in &c.modes {
                let f = c.continuum.frequency_hz(m);
                l.push(&[
                    Cell::Str(Some(c.label)),
                    Cell::F64(c.continuum.youngs_modulus_pa),
                    Cell::F64(c.continuum.poisson_ratio),
                    Cell::F64(c.continuum.density_kg_per_m3),
                    Cell::F64(c.continuum.diameter_m),
                    Cell::Str(Some(m.kind.name())),
                    Cell::U32(m.degree as u32),
                    Cell::U32(m.overtone as u32),
                    Cell::U32(m.multiplicity() as u32),
                    Cell::F64(m.eta),
                    Cell::F64(f),
                    Cell::F64(1.0 / f),
                ])
                .map_err(ModesError::Record)?;
            }
        }
        files.push(l.close().map_err(ModesError::Record)?);
        let io = |p: &Path, e| super::io_error(p, e);
        let csv = dir.join("modes.csv");
        let mut text = String::from(
            "mode,frequency_hz,period_s,generalized_mass_fraction,cap_effective_mass_fraction,cap_mean_uz,\
             radial_fraction,tangential_fraction,rotational_fraction,kind\n",
        );
        for r in &self.rows {
            text += &format!(
                "{},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{}\n",
                r.mode,
                r.frequency_hz,
                r.period_s,
                r.generalized_mass_fraction,
                r.cap_effective_mass_fraction,
                r.cap_mean_uz,
                r.radial_fraction,
                r.tangential_fraction,
                r.rotational_fraction,
                r.kind
            );
        }
        std::fs::write(&csv, text).map_err(|e| io(&csv, e))?;
        files.push(csv);
        let md = dir.join("modes.md");
        let text = format!(
            "# Eigenmodes of {}\n\nCommand: `{}`\n\n```\n{}```\n\n{}\n## Against Lamb's continuum sphere\n{}",
            self.specimen,
            self.command_line.join(" "),
            self.header(),
            self.mode_table(),
            self.comparison_table()
        );
        std::fs::write(&md, text).map_err(|e| io(&md, e))?;
        files.push(md);
        Ok(files)
    }
}

/// The JSON schema document of the modes tables (schemas/modes.json; tests/modes.rs compares).
pub fn schema_document() -> serde_json::Value {
    use serde_json::json;
    let col = crate::record::parquet::column_schema;
    let table = |spec: &TableSpec| json!({"file": format!("{}.parquet", spec.name), "row": spec.row, "columns": spec.columns.iter().map(col).collect::<Vec<_>>()});
    json!({
        "$comment": "Parquet tables of `sonofrag modes` (src/modes/report.rs; tests/modes.rs checks this file against the code). Conventions of schemas/tables.json: zstd; each field's Arrow metadata carries 'unit' and 'description'. modes.parquet's schema metadata also holds sonofrag.modes.* keys: specimen, command, shear_prefactor, total_mass_kg, cap_height_m, cap_particles, rigid_eigenvalues_rad2_per_s2, timings_s (JSON). Fig. 2b of the seed is generalized_mass_fraction against frequency_hz or period_s.",
        "format_version": 1,
        "tables": { "modes": table(&MODES), "lamb": table(&LAMB) },
    })
}
