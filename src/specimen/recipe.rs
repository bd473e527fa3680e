//! The whole specimen recipe of model.md §7, step by step, with every knob an option:
//!
//! 1. a cubic lattice of bi-disperse spheres ([`lattice::cubic_lattice`]), its size chosen from
//!    the requested shape so that the agglomerate contains it;
//! 2. random velocities in a periodic box ([`packing::gas_and_collapse`]);
//! 3. a central field with dissipation until the kinetic energy has gone (same function);
//! 4. Delaunay beams on all edges ([`delaunay::delaunay`]), optionally pruned by length;
//! 5. a slow ramp of the beam stiffness while the field goes to zero ([`packing::stiffness_ramp`]);
//! 6. the reset: the specimen stores positions only, and every consumer builds its beams
//!    unstressed in them ([`Specimen::to_state`], `Beams::push_unstressed`);
//! 7. trimming to a sphere of diameter D or to the calibration bar ([`lattice::trim`]).
//!
//! Unconfirmed knobs (model.md §7: gas speed, field strength, dissipation, packing stiffness,
//! durations, pruning) are documented options; docs/decisions.md, "Specimen packing", says why
//! each default is what it is.

use std::path::Path;
use std::time::Instant;

use crate::progress::step_bar;
use crate::scene::fmt_number;
use serde::{Deserialize, Serialize};

use super::delaunay::delaunay;
use super::file::{SpecimenMeta, content_hash, write_specimen};
use super::lattice::{Containment, LatticeParams, MAX_SITES_PER_SIDE, TrimRegion, cubic_lattice, trim};
use super::packing::{
    GasCollapseParams, GasCollapseReport, RampParams, RampReport, gas_and_collapse, hertz_collision_time_s,
    stiffness_ramp,
};
use super::quality::{QualityParams, QualityReport, Shape, quality_report};
use super::{Specimen, SpecimenError};
use crate::engine::math::Vec3;
use crate::engine::simulation::{Loads, Simulation};

/// The shape the agglomerate is trimmed to (model.md §7 step 7).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RecipeShape {
    /// A ball of diameter `diameter_m` (the impact specimen).
    Sphere,
    /// An axis-aligned bar of `bar_size_m` (the 16×8×8 mm tension bar of the calibration).
    Bar,
}

/// Every option of the build. Field names carry their SI unit; defaults are the paper's values
/// where it gives one (model.md §7, [C08] Table I) and documented choices elsewhere.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Recipe {
    pub shape: RecipeShape,
    /// Diameter D of the ball \[m] (16 mm).
    pub diameter_m: f64,
    /// Sides of the bar \[m] (16 × 8 × 8 mm, long axis x).
    pub bar_size_m: [f64; 3],
    /// Large diameter D1 \[m] (0.5 mm).
    pub d1_m: f64,
    /// D2/D1 (0.95).
    pub d2_over_d1: f64,
    /// Lattice sites per side; absent: the smallest lattice whose agglomerate contains the shape
    /// with `agglomerate_margin_d1` to spare (30 for the paper's ball, as in [C08]).
    pub lattice_sites_per_side: Option<usize>,
    /// Solid fraction assumed for the agglomerate when sizing the lattice.
    pub agglomerate_solid_fraction_estimate: f64,
    /// Shell \[D1] between the shape's bounding sphere and the agglomerate's estimated radius; it
    /// takes the rough surface and the long hull edges of the Delaunay graph.
    pub agglomerate_margin_d1: f64,
    /// Periodic box volume over the total sphere volume (model.md §7 step 2: about 8).
    pub box_volume_over_sphere_volume: f64,
    /// Particle density during the packing \[kg/m³] (the material's 3000; only the ratio to the
    /// field and the stiffness matters for the packing).
    pub density_kg_per_m3: f64,
    /// E_eff of the packing contacts in 4/3·E_eff·√R_eff \[Pa]: softer than the material's, for
    /// a larger time step (docs/decisions.md, "Specimen packing").
    pub packing_contact_modulus_pa: f64,
    /// Initial speed of every particle in the gas \[m/s] (unconfirmed in the paper).
    pub gas_speed_m_per_s: f64,
    /// Length of the gas stage as the mean free-flight distance at `gas_speed_m_per_s`, in
    /// lattice spacings (the paper runs 50 000 steps of unstated size).
    pub gas_travel_over_spacing: f64,
    /// Packing time step over the Hertz collision time of two D1 spheres closing at the
    /// reference speed max(2·gas speed, √(g·L)), L the box side.
    pub time_step_over_collision_time: f64,
    /// Centripetal acceleration of the collapse and the start of the ramp \[m/s²] (unconfirmed).
    pub field_acceleration_m_per_s2: f64,
    /// Damping ratio ζ of the packing contacts during the collapse and the ramp.
    pub collapse_damping_ratio: f64,
    /// Viscous drag during the collapse and the ramp \[1/s].
    pub collapse_background_damping_per_s: f64,
    /// The collapse stops when E_kin < this × N·m̄·g·D1.
    pub rest_kinetic_energy_ratio: f64,
    pub collapse_max_steps: u64,
    /// Beam Young's modulus at the end of the ramp \[Pa] (the packing beams only hold the packing
    /// while the field goes; the specimen's beams are reset afterwards).
    pub ramp_beam_modulus_pa: f64,
    pub ramp_stages: u32,
    pub ramp_steps_per_stage: u64,
    /// Delaunay edges longer than this × (r_i + r_j) at bonding get no beam (default 1.37, chosen
    /// to meet the paper's mean coordination 12.35: docs/decisions.md, "Edge pruning"). In TOML,
    /// `inf` keeps every edge (the literal "beams on all edges" of model.md §7 step 4); in the API,
    /// `None` does too.
    pub max_beam_length_over_contact: Option<f64>,
    /// Which part of a particle must lie inside the shape to be kept.
    pub containment: Containment,
}

impl Default for Recipe {
    fn default() -> Self {
        Self {
            shape: RecipeShape::Sphere,
            diameter_m: 16e-3,
            bar_size_m: [16e-3, 8e-3, 8e-3],
            d1_m: 0.5e-3,
            d2_over_d1: 0.95,
            lattice_sites_per_side: None,
            agglomerate_solid_fraction_estimate: 0.64,
            agglomerate_margin_d1: 0.9,
            box_volume_over_sphere_volume: 8.0,
            density_kg_per_m3: 3000.0,
            packing_contact_modulus_pa: 1e8,
            gas_speed_m_per_s: 5.0,
            gas_travel_over_spacing: 10.0,
            time_step_over_collision_time: 0.2,
            field_acceleration_m_per_s2: 5000.0,
            collapse_damping_ratio: 0.5,
            collapse_background_damping_per_s: 2000.0,
            rest_kinetic_energy_ratio: 1e-3,
            collapse_max_steps: 100_000,
            ramp_beam_modulus_pa: 1e6,
            ramp_stages: 10,
            ramp_steps_per_stage: 50,
            max_beam_length_over_contact: Some(1.37),
            containment: Containment::Centre,
        }
    }
}

fn check(field: &str, v: f64, lo: f64, hi: f64) -> Result<(), SpecimenError> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(SpecimenError::invalid(field, fmt_number(v), format!("[{lo:e}, {hi:e}]")))
    }
}

/// The shape's size against [`Recipe::size_range_m`], the range stated with its reasons.
fn check_size(field: &str, v: f64, lo: f64, hi: f64) -> Result<(), SpecimenError> {
    if v.is_finite() && v >= lo && v <= hi {
        return Ok(());
    }
    Err(SpecimenError::invalid(
        field,
        format!("{} m", fmt_number(v)),
        format!(
            "[{lo:.3e}, {hi:.3e}] m: at least 2·d1_m (a smaller shape keeps too few particles for a beam), at most what \
             the largest lattice ({MAX_SITES_PER_SIDE}³ sites) packs at this d1_m, \
             agglomerate_solid_fraction_estimate and agglomerate_margin_d1"
        ),
    ))
}

fn check_count(field: &str, v: u64, lo: u64, hi: u64) -> Result<(), SpecimenError> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(SpecimenError::invalid(field, v.to_string(), format!("{lo}..={hi}")))
    }
}

impl Recipe {
    /// Reads a TOML recipe; absent fields keep their defaults, unknown fields are an error.
    pub fn load(path: &Path) -> Result<Self, SpecimenError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| SpecimenError::Io { path: path.display().to_string(), source: e })?;
        let r: Self = toml::from_str(&text)
            .map_err(|e| SpecimenError::Recipe { path: path.display().to_string(), reason: e.to_string() })?;
        r.validate()?;
        Ok(r)
    }

    /// Range checks; every error names the field, its value and the allowed range.
    pub fn validate(&self) -> Result<(), SpecimenError> {
        check("d1_m", self.d1_m, 1e-7, 1.0)?;
        check("d2_over_d1", self.d2_over_d1, 0.1, 1.0)?;
        if let Some(n) = self.lattice_sites_per_side {
            check_count("lattice_sites_per_side", n as u64, 4, 400)?;
        }
        check("agglomerate_solid_fraction_estimate", self.agglomerate_solid_fraction_estimate, 0.3, 0.74)?;
        check("agglomerate_margin_d1", self.agglomerate_margin_d1, 0.0, 100.0)?;
        // The shape's size: at least 2·D1 (a smaller shape keeps too few particles for a beam), at
        // most what the largest lattice (MAX_SITES_PER_SIDE per side) packs around it.
        let (lo, hi) = self.size_range_m();
        match self.shape {
            RecipeShape::Sphere => check_size("diameter_m", self.diameter_m, lo, hi)?,
            RecipeShape::Bar => {
                for (a, &s) in self.bar_size_m.iter().enumerate() {
                    check_size(&format!("bar_size_m[{a}]"), s, lo, hi)?;
                }
                if self.lattice_sites_per_side.is_none() && self.sites_estimate() > MAX_SITES_PER_SIDE as f64 {
                    return Err(SpecimenError::invalid(
                        "bar_size_m",
                        format!("{:?}", self.bar_size_m.map(fmt_number)),
                        format!(
                            "sides whose half-diagonal is at most {:e} m (the largest lattice, {MAX_SITES_PER_SIDE} \
                             sites per side at D1 = {:e} m)",
                            0.5 * hi,
                            self.d1_m
                        ),
                    ));
                }
            }
        }
        // The lattice spacing must be at least D1 (no overlap at the start): box/sphere volume
        // ≥ D1³ / mean sphere volume.
        let min_ratio = self.d1_m.powi(3) / self.mean_sphere_volume_m3();
        check("box_volume_over_sphere_volume", self.box_volume_over_sphere_volume, min_ratio, 1000.0)?;
        check("density_kg_per_m3", self.density_kg_per_m3, 1.0, 1e5)?;
        check("packing_contact_modulus_pa", self.packing_contact_modulus_pa, 1e3, 1e12)?;
        check("gas_speed_m_per_s", self.gas_speed_m_per_s, 1e-3, 1e3)?;
        check("gas_travel_over_spacing", self.gas_travel_over_spacing, 0.0, 1e4)?;
        check("time_step_over_collision_time", self.time_step_over_collision_time, 1e-4, 0.5)?;
        check("field_acceleration_m_per_s2", self.field_acceleration_m_per_s2, 1e-3, 1e9)?;
        check("collapse_damping_ratio", self.collapse_damping_ratio, 0.0, 1.0)?;
        check("collapse_background_damping_per_s", self.collapse_background_damping_per_s, 0.0, 1e7)?;
        check("rest_kinetic_energy_ratio", self.rest_kinetic_energy_ratio, 1e-15, 1.0)?;
        check_count("collapse_max_steps", self.collapse_max_steps, 100, 100_000_000)?;
        check("ramp_beam_modulus_pa", self.ramp_beam_modulus_pa, 1e3, 1e12)?;
        check_count("ramp_stages", self.ramp_stages as u64, 1, 10_000)?;
        check_count("ramp_steps_per_stage", self.ramp_steps_per_stage, 1, 10_000_000)?;
        if let Some(f) = self.max_beam_length_over_contact
            && f != f64::INFINITY
        {
            check("max_beam_length_over_contact", f, 1.0, 10.0)
                .map_err(|_| SpecimenError::invalid("max_beam_length_over_contact", f.to_string(), "[1, 10] or inf"))?;
        }
        Ok(())
    }

    /// Mean volume of one sphere \[m³]: equal portions of D1 and D2.
    pub fn mean_sphere_volume_m3(&self) -> f64 {
        std::f64::consts::PI / 6.0 * self.d1_m.powi(3) * 0.5 * (1.0 + self.d2_over_d1.powi(3))
    }

    /// Radius of the smallest sphere about the centre that contains the shape \[m].
    pub fn shape_bounding_radius_m(&self) -> f64 {
        match self.shape {
            RecipeShape::Sphere => 0.5 * self.diameter_m,
            RecipeShape::Bar => 0.5 * self.bar_size_m.iter().map(|s| s * s).sum::<f64>().sqrt(),
        }
    }

    /// Lattice sites per side: given, or the smallest n whose n³ spheres at the estimated solid
    /// fraction fill a ball of the shape's bounding radius plus the margin.
    pub fn sites_per_side(&self) -> usize {
        self.lattice_sites_per_side.unwrap_or_else(|| (self.sites_estimate().ceil() as usize).max(4))
    }

    /// The n of [`Self::sites_per_side`] before rounding up.
    fn sites_estimate(&self) -> f64 {
        let r = self.shape_bounding_radius_m() + self.agglomerate_margin_d1 * self.d1_m;
        let n = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3) * self.agglomerate_solid_fraction_estimate
            / self.mean_sphere_volume_m3();
        n.cbrt()
    }

    /// The allowed ball diameter (or bar side, bar half-diagonal for the upper end) \[m]: from 2·D1
    /// to the diameter whose bounding ball plus margin the largest lattice fills; with
    /// `lattice_sites_per_side` given, the upper end is that of the lattice limit too (the build
    /// then says whether the given lattice is large enough).
    pub fn size_range_m(&self) -> (f64, f64) {
        let sites = MAX_SITES_PER_SIDE as f64;
        let r = (sites.powi(3) * self.mean_sphere_volume_m3()
            / (4.0 / 3.0 * std::f64::consts::PI * self.agglomerate_solid_fraction_estimate))
            .cbrt()
            - self.agglomerate_margin_d1 * self.d1_m;
        (2.0 * self.d1_m, 2.0 * r)
    }

    /// Lattice spacing \[m] that gives the periodic box its volume ratio.
    pub fn spacing_m(&self) -> f64 {
        (self.box_volume_over_sphere_volume * self.mean_sphere_volume_m3()).cbrt()
    }

    fn trim_region(&self, centre_m: [f64; 3]) -> TrimRegion {
        match self.shape {
            RecipeShape::Sphere => TrimRegion::Sphere { centre_m, diameter_m: self.diameter_m },
            RecipeShape::Bar => TrimRegion::Box { centre_m, size_m: self.bar_size_m },
        }
    }
}

/// Residual load of the reset specimen under the material's physics (model.md §7 step 6).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ResidualForce {
    /// Largest and mean |F| on a particle from beams and contacts at rest \[N].
    pub max_n: f64,
    pub mean_n: f64,
    /// The force scale: E_b·A·ε0, the axial force of a beam at the Weibull strain scale \[N].
    pub scale_n: f64,
    pub max_relative: f64,
    pub mean_relative: f64,
    /// Sphere pairs that overlap without a beam (they push at the reset state).
    pub unbonded_touching_pairs: usize,
}

/// Evaluates beams and contacts of the scene defaults (src/scene, [C08] Table I, beams
/// unbreakable) on the specimen at rest and reports the per-particle force.
pub fn residual_force(s: &Specimen) -> Result<ResidualForce, SpecimenError> {
    // The scene's default physics, through the scene code itself (one implementation): a
    // default scene of one sphere, whose built physics is the defaults'.
    let scene: crate::scene::Scene =
        toml::from_str("[[particles.sphere]]\nradius_m = 0.25e-3\nposition_m = [0.0, 0.0, 1.0]\n")
            .map_err(|e| SpecimenError::Dynamics(format!("default scene: {e}")))?;
    let mut physics =
        crate::scene::build(&scene).map_err(|e| SpecimenError::Dynamics(format!("default scene: {e}")))?.physics;
    physics.plate = None;
    if let Some(b) = physics.beams.as_mut() {
        b.failure = None;
    }
    let with_thresholds = Specimen {
        strain_threshold: Some(vec![1.0; s.n_beams()]),
        bending_threshold_rad: Some(vec![1.0; s.n_beams()]),
        ..s.clone()
    };
    let (particles, beams) = with_thresholds.to_state(scene.material.particle_density_kg_per_m3)?;
    let sim = Simulation::new(physics, particles, beams, Loads::default());
    let f: Vec<f64> = sim.particles.force.iter().map(Vec3::norm).collect();
    let max_n = f.iter().copied().fold(0.0, f64::max);
    let mean_n = f.iter().sum::<f64>() / f.len().max(1) as f64;
    let scale_n = physics.beams.map_or(1.0, |b| b.section.axial_rigidity_n) * scene.failure.strain_scale;
    Ok(ResidualForce {
        max_n,
        mean_n,
        scale_n,
        max_relative: max_n / scale_n,
        mean_relative: mean_n / scale_n,
        unbonded_touching_pairs: sim.touching_pairs(),
    })
}

/// Wall time of each stage \[s].
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct StageTimes {
    pub gas_and_collapse_s: f64,
    pub delaunay_s: f64,
    pub ramp_s: f64,
    pub trim_and_report_s: f64,
    pub total_s: f64,
}

/// Everything the build measured; saved as `quality.json` next to the specimen.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BuildReport {
    pub seed: u64,
    pub recipe: Recipe,
    pub lattice_sites_per_side: usize,
    pub lattice_spacing_m: f64,
    pub box_side_m: f64,
    pub gas_and_collapse: GasCollapseReport,
    /// Agglomerate radius from its radius of gyration, √(5/3·⟨|x − c|²⟩) \[m], and the shape's
    /// bounding radius that it must exceed.
    pub agglomerate_radius_m: f64,
    pub shape_bounding_radius_m: f64,
    pub delaunay_edges: usize,
    pub pruned_edges: usize,
    pub lift_jitter: f64,
    pub ramp: RampReport,
    pub quality: QualityReport,
    pub residual_force: ResidualForce,
    /// `fnv1a64:…`, as stored in the file.
    pub content_hash: String,
    pub wall_times: StageTimes,
}

/// The built specimen and its report.
pub struct Built {
    pub specimen: Specimen,
    pub report: BuildReport,
}

/// Seeds of the random stages, derived from the one build seed (SplitMix64-style constants, so
/// the streams differ).
fn sub_seed(seed: u64, stage: u64) -> u64 {
    seed ^ stage.wrapping_mul(0x9E37_79B9_7F4A_7C15)
}

/// Runs the recipe (model.md §7 steps 1–7) and measures the result.
pub fn build(recipe: &Recipe, seed: u64, progress: bool) -> Result<Built, SpecimenError> {
    recipe.validate()?;
    let t_start = Instant::now();
    let mut times = StageTimes::default();
    // Step 1: the lattice.
    let n = recipe.sites_per_side();
    let spacing = recipe.spacing_m();
    let lattice = cubic_lattice(&LatticeParams {
        n_per_side: n,
        d1_m: recipe.d1_m,
        d2_over_d1: recipe.d2_over_d1,
        spacing_m: spacing,
        seed: sub_seed(seed, 1),
    })?;
    let box_side = n as f64 * spacing;

    // Steps 2–3: the gas and the collapse, with the time step from the Hertz collision time.
    let r1 = 0.5 * recipe.d1_m;
    let m1 = recipe.density_kg_per_m3 * 4.0 / 3.0 * std::f64::consts::PI * r1.powi(3);
    let g = recipe.field_acceleration_m_per_s2;
    let v_ref = (2.0 * recipe.gas_speed_m_per_s).max((g * box_side).sqrt());
    let dt = recipe.time_step_over_collision_time
        * hertz_collision_time_s(0.5 * m1, 0.5 * r1, recipe.packing_contact_modulus_pa, v_ref);
    let gas_steps = (recipe.gas_travel_over_spacing * spacing / (recipe.gas_speed_m_per_s * dt)).ceil() as u64;
    let t0 = Instant::now();
    let (gas_bar, collapse_bar) = (step_bar(progress, 0, "gas"), step_bar(progress, 0, "collapse"));
    let (packed, gc) = gas_and_collapse(
        &lattice.radius_m,
        &lattice.pos_m,
        &GasCollapseParams {
            box_side_m: box_side,
            density_kg_per_m3: recipe.density_kg_per_m3,
            contact_modulus_pa: recipe.packing_contact_modulus_pa,
            gas_speed_m_per_s: recipe.gas_speed_m_per_s,
            gas_steps,
            time_step_s: dt,
            field_acceleration_m_per_s2: g,
            collapse_damping_ratio: recipe.collapse_damping_ratio,
            collapse_background_damping_per_s: recipe.collapse_background_damping_per_s,
            rest_kinetic_energy_ratio: recipe.rest_kinetic_energy_ratio,
            collapse_max_steps: recipe.collapse_max_steps,
            seed: sub_seed(seed, 2),
        },
        [&gas_bar, &collapse_bar],
    )?;
    times.gas_and_collapse_s = t0.elapsed().as_secs_f64();

    // Step 4: Delaunay beams on all edges, optionally pruned by length.
    let t1 = Instant::now();
    let tri = delaunay(&packed, sub_seed(seed, 3))?;
    let all_edges = tri.edges.len();
    let edges: Vec<[u32; 2]> = match recipe.max_beam_length_over_contact {
        None => tri.edges,
        Some(f) => tri
            .edges
            .into_iter()
            .filter(|&[i, j]| {
                let (a, b) = (&packed[i as usize], &packed[j as usize]);
                let l = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
                l <= f * (lattice.radius_m[i as usize] + lattice.radius_m[j as usize])
            })
            .collect(),
    };
    times.delaunay_s = t1.elapsed().as_secs_f64();

    // Step 5: the ramp of the beam stiffness while the field goes to zero.
    let t2 = Instant::now();
    let ramp_bar = step_bar(progress, 0, "ramp");
    let (relaxed, ramp) = stiffness_ramp(
        &lattice.radius_m,
        &packed,
        &edges,
        &RampParams {
            density_kg_per_m3: recipe.density_kg_per_m3,
            contact_modulus_pa: recipe.packing_contact_modulus_pa,
            contact_damping_ratio: recipe.collapse_damping_ratio,
            final_beam_modulus_pa: recipe.ramp_beam_modulus_pa,
            beam_diameter_m: recipe.d1_m,
            field_acceleration_m_per_s2: g,
            stages: recipe.ramp_stages,
            steps_per_stage: recipe.ramp_steps_per_stage,
            max_time_step_s: dt,
            background_damping_per_s: recipe.collapse_background_damping_per_s,
        },
        &ramp_bar,
    )?;
    times.ramp_s = t2.elapsed().as_secs_f64();

    // Step 6: the reset — positions are stored, beams are rebuilt unstressed from them.
    let t3 = Instant::now();
    let agglomerate = Specimen { radius_m: lattice.radius_m, pos_m: relaxed, beams: edges, ..Default::default() };
    let c = agglomerate.centre_m();
    let mean_r2 = agglomerate.pos_m.iter().map(|q| (0..3).map(|a| (q[a] - c[a]).powi(2)).sum::<f64>()).sum::<f64>()
        / agglomerate.n_particles() as f64;
    let agglomerate_radius = (5.0 / 3.0 * mean_r2).sqrt();
    let needed = recipe.shape_bounding_radius_m();
    if agglomerate_radius < needed + 0.5 * recipe.d1_m {
        let wanted = format!("an agglomerate that exceeds the shape's bounding radius {needed:.4e} m by ≥ D1/2");
        return Err(match recipe.lattice_sites_per_side {
            Some(_) => SpecimenError::invalid(
                "lattice_sites_per_side",
                format!("{n} (agglomerate radius {agglomerate_radius:.4e} m)"),
                format!("a lattice large enough for {wanted}"),
            ),
            // The lattice was sized from these two estimates: name them, not the derived size.
            None => SpecimenError::invalid(
                "agglomerate_margin_d1 and agglomerate_solid_fraction_estimate",
                format!(
                    "{} and {} (they sized the lattice to {n} sites per side, whose agglomerate radius is \
                     {agglomerate_radius:.4e} m)",
                    recipe.agglomerate_margin_d1, recipe.agglomerate_solid_fraction_estimate
                ),
                format!("values that give {wanted}: raise either, or set lattice_sites_per_side above {n}"),
            ),
        });
    }

    // Step 7: trim to the shape about the agglomerate's centre.
    let (specimen, _) = trim(&agglomerate, &recipe.trim_region(c), recipe.containment)?;
    let mut qp = QualityParams::paper(match recipe.shape {
        RecipeShape::Sphere => Shape::Sphere,
        RecipeShape::Bar => Shape::Box,
    });
    qp.d1_m = recipe.d1_m;
    qp.d2_m = recipe.d1_m * recipe.d2_over_d1;
    let quality = quality_report(&specimen, &qp)?;
    let residual = residual_force(&specimen)?;
    times.trim_and_report_s = t3.elapsed().as_secs_f64();
    times.total_s = t_start.elapsed().as_secs_f64();
    let report = BuildReport {
        seed,
        recipe: recipe.clone(),
        lattice_sites_per_side: n,
        lattice_spacing_m: spacing,
        box_side_m: box_side,
        gas_and_collapse: gc,
        agglomerate_radius_m: agglomerate_radius,
        shape_bounding_radius_m: needed,
        delaunay_edges: all_edges,
        pruned_edges: all_edges - agglomerate.n_beams(),
        lift_jitter: tri.lift_jitter,
        ramp,
        quality,
        residual_force: residual,
        content_hash: format!("fnv1a64:{:016x}", content_hash(&specimen)),
        wall_times: times,
    };
    Ok(Built { specimen, report })
}

/// The build parameters stored in the specimen file: the recipe, the derived lattice size and
/// the builder's version.
pub fn build_params(recipe: &Recipe, n_per_side: usize) -> serde_json::Value {
    serde_json::json!({
        "builder": concat!("sonofrag specimen ", env!("CARGO_PKG_VERSION")),
        "recipe": recipe,
        "lattice_sites_per_side": n_per_side,
    })
}

/// Builds the specimen and writes `dir/particles.arrow`, `dir/beams.arrow` and
/// `dir/quality.json`. Thresholds are not stored: each realization draws its own (model.md §7
/// step 9).
pub fn build_and_write(dir: &Path, recipe: &Recipe, seed: u64, progress: bool) -> Result<BuildReport, SpecimenError> {
    let built = build(recipe, seed, progress)?;
    let meta = SpecimenMeta { seed, build_params: build_params(recipe, built.report.lattice_sites_per_side) };
    write_specimen(dir, &built.specimen, &meta)?;
    let path = dir.join("quality.json");
    let json = serde_json::to_string_pretty(&built.report)
        .map_err(|e| SpecimenError::Format { path: path.display().to_string(), reason: e.to_string() })?;
    std::fs::write(&path, json + "\n")
        .map_err(|e| SpecimenError::Io { path: path.display().to_string(), source: e })?;
    Ok(built.report)
}

/// The `sonofrag specimen` command: the recipe file (or the defaults) with the command-line
/// overrides, built, written and summarised on stdout.
pub fn command(
    out: &Path,
    seed: u64,
    shape: Option<RecipeShape>,
    recipe_file: Option<&Path>,
    diameter_m: Option<f64>,
    progress: bool,
) -> Result<BuildReport, SpecimenError> {
    let mut recipe = match recipe_file {
        Some(p) => Recipe::load(p)?,
        None => Recipe::default(),
    };
    if let Some(s) = shape {
        recipe.shape = s;
    }
    if let Some(d) = diameter_m {
        if recipe.shape == RecipeShape::Bar {
            return Err(SpecimenError::invalid(
                "--diameter-m",
                fmt_number(d),
                "no value with --shape bar (the bar's sides are bar_size_m of a --recipe file)",
            ));
        }
        recipe.diameter_m = d;
    }
    // Name the option the user wrote, not the recipe field it sets.
    recipe.validate().map_err(|e| match e {
        SpecimenError::InvalidParameter { field, value, allowed } if diameter_m.is_some() && field == "diameter_m" => {
            SpecimenError::InvalidParameter { field: "--diameter-m".into(), value, allowed }
        }
        e => e,
    })?;
    crate::output::prepare_dir("--out", out).map_err(SpecimenError::Output)?;
    let r = build_and_write(out, &recipe, seed, progress)?;
    if !r.gas_and_collapse.collapse_came_to_rest {
        eprintln!(
            "warning: the collapse stopped at collapse_max_steps = {} with E_kin at {:.2e} of N·m̄·g·D1 (rest \
             criterion {:.0e}): raise collapse_max_steps or the damping",
            recipe.collapse_max_steps, r.gas_and_collapse.final_kinetic_energy_ratio, recipe.rest_kinetic_energy_ratio
        );
    }
    let q = &r.quality;
    crate::outln!(
        "{}: {} particles, {} beams (of {} Delaunay edges, {} pruned before the trim), mean coordination {:.2} \
         (bulk {:.2}), solid fraction {:.3}, orientation χ² p = {:.3} (one beam per particle: {:.3}), radial alignment {:.3} ± {:.3}, residual \
         force max {:.2e} of E_b·A·ε0; built in {:.1} s",
        out.display(),
        q.n_particles,
        q.n_beams,
        r.delaunay_edges,
        r.pruned_edges,
        q.mean_coordination,
        q.bulk_mean_coordination,
        q.solid_fraction,
        q.orientation_p_value,
        q.orientation_per_particle_p_value,
        q.radial_alignment,
        q.radial_alignment_std_error,
        r.residual_force.max_relative,
        r.wall_times.total_s
    );
    crate::outln!("files: particles.arrow, beams.arrow, quality.json; content hash {}", r.content_hash);
    Ok(r)
}
