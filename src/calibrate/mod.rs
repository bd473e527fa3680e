//! `sonofrag calibrate`: the calibration checks of [C08] (model.md §7 "Calibration checks", §9,
//! §10) on a specimen, with the material, beam and contact settings of a scene (the paper's
//! defaults without one), measured against the paper's targets:
//!
//! * quasi-static uniaxial tension of the 16×8×8 mm bar ([`tension`]): E = 7.4 ± 0.5 GPa,
//!   ν = 0.2, failure strain ≈ 0.019, strength 110 MPa;
//! * the longitudinal wave speed along the impact axis of the unbreakable ball on the static
//!   plate ([`impact`]): 2210 ± 100 m/s;
//! * the contact time of that impact at 145 m/s: ≈ 31 µs.
//!
//! The result is printed and saved as JSON with the unit in every key, the target, tolerance and
//! pass/fail of every quantity, the command line and the program version. Where a default misses
//! a target, the model choice behind it is discussed in docs/decisions.md, "Calibration".

pub mod fit;
pub mod impact;
pub mod inverse;
pub mod tension;

use std::path::{Path, PathBuf};

use crate::engine::simulation::NonFinite;
use crate::scene::{Scene, SceneErrors, TargetKind};

pub use impact::{ImpactMeasurement, ImpactOptions};
pub use tension::{TensionMeasurement, TensionOptions};

/// Which check to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Check {
    Tension,
    Wave,
    Contact,
}

impl Check {
    /// The name as `--only` takes it.
    pub fn name(self) -> &'static str {
        match self {
            Check::Tension => "tension",
            Check::Wave => "wave",
            Check::Contact => "contact",
        }
    }
}

#[derive(Debug)]
pub enum CalibrateError {
    /// An option outside its range: the field, its value and what is allowed.
    Invalid {
        field: String,
        value: String,
        allowed: String,
    },
    Scene(SceneErrors),
    Specimen(crate::specimen::SpecimenError),
    NonFinite(NonFinite),
    /// The run did not give what the measurement needs.
    Measurement(String),
    Io {
        path: String,
        source: std::io::Error,
    },
    /// The output location cannot be written (checked before any run).
    Output(String),
    /// Some checks finished and some failed: the report holds both and was written to `out`.
    ChecksFailed {
        report: Box<CalibrationReport>,
        out: Option<PathBuf>,
    },
}

impl CalibrateError {
    pub fn invalid(field: impl Into<String>, value: impl std::fmt::Display, allowed: impl Into<String>) -> Self {
        Self::Invalid { field: field.into(), value: value.to_string(), allowed: allowed.into() }
    }
}

impl std::fmt::Display for CalibrateError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Invalid { field, value, allowed } => write!(f, "{field} = {value}: expected {allowed}"),
            Self::Scene(e) => write!(f, "{e}"),
            Self::Specimen(e) => write!(f, "{e}"),
            Self::NonFinite(e) => write!(f, "the run stopped: {e}"),
            Self::Measurement(m) => write!(f, "measurement failed: {m}"),
            Self::Io { path, source } => write!(f, "{path}: {source}"),
            Self::Output(m) => f.write_str(m),
            Self::ChecksFailed { report, out } => {
                let names: Vec<&str> = report.failed.iter().map(|c| c.check.name()).collect();
                writeln!(f, "the {} check{} failed:", names.join(" and "), if names.len() > 1 { "s" } else { "" })?;
                for c in &report.failed {
                    writeln!(f, "  {}: {}", c.check.name(), c.error)?;
                }
                write!(f, "the finished checks:\n{}", report.table())?;
                match out {
                    Some(p) => write!(f, "report with the finished checks and the errors in {}", p.display()),
                    None => write!(f, "(no --out: nothing written)"),
                }
            }
        }
    }
}

impl std::error::Error for CalibrateError {}

/// Everything `sonofrag calibrate` needs.
#[derive(Clone, Debug, Default)]
pub struct CalibrateOptions {
    /// Specimen folder of the ball (wave speed, contact time).
    pub ball_dir: Option<PathBuf>,
    /// Specimen folder of the bar (tension).
    pub bar_dir: Option<PathBuf>,
    /// Scene whose material, beam, contact, failure and integrator settings are used.
    pub scene: Option<PathBuf>,
    /// Where to write the JSON report.
    pub out: Option<PathBuf>,
    /// Run only this check.
    pub only: Option<Check>,
    pub tension: TensionOptions,
    pub impact: ImpactOptions,
    pub progress: bool,
    /// The command line, recorded in the report.
    pub command_line: Vec<String>,
}

/// One measured quantity against its target.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Verdict {
    pub measured: f64,
    pub target: f64,
    /// Pass when |measured − target| ≤ tolerance.
    pub tolerance: f64,
    pub pass: bool,
}

impl Verdict {
    pub fn new(measured: f64, target: Target) -> Self {
        Self {
            measured,
            target: target.value,
            tolerance: target.tolerance,
            pass: (measured - target.value).abs() <= target.tolerance,
        }
    }
}

/// A target of model.md §5/§9 with the tolerance the check uses.
#[derive(Clone, Copy, Debug, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Target {
    pub value: f64,
    pub tolerance: f64,
}

/// E = 7.4 ± 0.5 GPa [C08] (the paper's own spread).
pub const YOUNGS_MODULUS_PA: Target = Target { value: 7.4e9, tolerance: 0.5e9 };
/// ν = 0.2 [C08, SEED], given without error; ±0.05 is our choice (a quarter of the value).
pub const POISSON_RATIO: Target = Target { value: 0.2, tolerance: 0.05 };
/// ε_f ≈ 0.019 [C08] Fig. 2 caption, read from a figure; ±0.003 is our choice (about 15 %).
pub const FAILURE_STRAIN: Target = Target { value: 0.019, tolerance: 0.003 };
/// σ_c = 110 MPa [C08] Table I; E·ε_f ≈ 140 MPa is inconsistent with it (model.md §11.11), so the
/// ±30 MPa tolerance spans both readings.
pub const STRENGTH_PA: Target = Target { value: 110e6, tolerance: 30e6 };
/// c = 2210 ± 100 m/s, DEM of [C08] (FEM 2270 ± 20).
pub const WAVE_SPEED_M_PER_S: Target = Target { value: 2210.0, tolerance: 100.0 };
/// t_c = 31.4 µs [C08] (DEM = FEM), ≈ 30–31 µs at 145 m/s [SEED]; ±2 µs is our choice.
pub const CONTACT_TIME_S: Target = Target { value: 31.4e-6, tolerance: 2e-6 };

/// The specimen a check ran on.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SpecimenInfo {
    pub dir: String,
    pub content_hash: String,
    pub particles: usize,
    pub beams: usize,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct TensionReport {
    pub specimen: SpecimenInfo,
    pub options: TensionOptions,
    pub youngs_modulus_pa: Verdict,
    pub poisson_ratio: Verdict,
    pub failure_strain: Verdict,
    pub strength_pa: Verdict,
    /// Mass over the bounding volume of the spheres \[kg/m³].
    pub bar_density_kg_per_m3: f64,
    /// L/√(E/ρ) with the measured E \[s].
    pub axial_transit_time_s: f64,
    /// ε_f/ε̇ over the transit time: ≫ 1 for a quasi-static test.
    pub loading_time_over_transit_time: f64,
    pub measurement: TensionMeasurement,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct WaveReport {
    pub specimen: SpecimenInfo,
    pub options: ImpactOptions,
    pub speed_m_per_s: Verdict,
    pub measurement: impact::WaveMeasurement,
    /// The fit under the other arrival criteria of `options.sensitivity_threshold_fractions`.
    pub sensitivity: Vec<impact::WaveMeasurement>,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct ContactReport {
    pub specimen: SpecimenInfo,
    pub options: ImpactOptions,
    pub contact_time_s: Verdict,
    /// Hertz (model.md §10.3) for a continuum ball of the target E and ν = 0.2 with this ball's
    /// mass and radius on the scene's plate, for orientation only \[s].
    pub hertz_continuum_contact_time_s: f64,
    pub measurement: impact::ContactMeasurement,
}

/// The JSON report.
#[derive(Clone, Debug, serde::Serialize)]
pub struct CalibrationReport {
    pub program: String,
    pub program_version: String,
    pub command_line: Vec<String>,
    /// The scene file, or "paper defaults".
    pub scene: String,
    pub threads: usize,
    pub time_step_s: f64,
    pub integrator: crate::scene::Integrator,
    pub material: crate::scene::Material,
    pub failure: crate::scene::Failure,
    pub contact: crate::scene::Contact,
    /// The plate of the impact checks (its kind is set to static there).
    pub target: crate::scene::Target,
    /// As the scene declares them; the tension check turns the plate off, the impact checks turn
    /// beam failure off.
    pub interactions: crate::scene::Interactions,
    pub tension: Option<TensionReport>,
    pub wave: Option<WaveReport>,
    pub contact_time: Option<ContactReport>,
    /// The checks that did not finish, with their errors (empty when all did).
    pub failed: Vec<FailedCheck>,
    /// Wall time of each run \[s].
    pub wall_time_s: f64,
}

/// The base scene: the file's, or the paper's defaults (model.md §5).
pub fn base_scene(path: Option<&Path>) -> Result<Scene, CalibrateError> {
    match path {
        Some(p) => Scene::load(p).map_err(CalibrateError::Scene),
        None => Scene::from_toml("[particles]\n", "paper defaults").map_err(CalibrateError::Scene),
    }
}

/// `base` with its particles replaced by the specimen in `dir` (explicit spheres and beams
/// dropped). The scene's `specimen_hash` pins the scene's own specimen, not the one named here,
/// so it is dropped too: an impact scene can lend its material to the bar's tension test.
pub fn with_specimen(base: &Scene, dir: &Path) -> Result<Scene, CalibrateError> {
    let abs =
        std::path::absolute(dir).map_err(|e| CalibrateError::Io { path: dir.display().to_string(), source: e })?;
    let mut s = base.clone();
    s.particles.lattice_ball = None;
    s.particles.sphere.clear();
    s.beams.beam.clear();
    s.particles.specimen = Some(abs);
    s.particles.specimen_hash = None;
    Ok(s)
}

/// The tension scene: the bar at rest, no plate, failure as the scene declares it.
pub fn tension_scene(base: &Scene, bar_dir: &Path) -> Result<Scene, CalibrateError> {
    let mut s = with_specimen(base, bar_dir)?;
    s.target.kind = TargetKind::None;
    s.particles.impact_velocity_m_per_s = 0.0;
    Ok(s)
}

/// The impact scene: the ball, unbreakable, moving down onto the static plate.
pub fn impact_scene(base: &Scene, ball_dir: &Path, o: &ImpactOptions) -> Result<Scene, CalibrateError> {
    let mut s = with_specimen(base, ball_dir)?;
    s.target.kind = TargetKind::Static;
    s.interactions.plate_contact = true;
    s.interactions.beam_failure = false;
    s.particles.impact_velocity_m_per_s = o.impact_velocity_m_per_s;
    Ok(s)
}

fn specimen_info(dir: &Path) -> Result<SpecimenInfo, CalibrateError> {
    let f = crate::specimen::file::read_specimen(dir).map_err(CalibrateError::Specimen)?;
    Ok(SpecimenInfo {
        dir: dir.display().to_string(),
        content_hash: format!("fnv1a64:{:016x}", f.content_hash),
        particles: f.specimen.n_particles(),
        beams: f.specimen.n_beams(),
    })
}

fn required<'a>(dir: &'a Option<PathBuf>, flag: &str, check: &str) -> Result<&'a Path, CalibrateError> {
    dir.as_deref()
        .ok_or_else(|| CalibrateError::invalid(flag, "(missing)", format!("a specimen folder for the {check} check")))
}

/// A check that did not finish, with why; recorded in the report beside the finished ones.
#[derive(Clone, Debug, serde::Serialize)]
pub struct FailedCheck {
    pub check: Check,
    pub error: String,
}

/// Runs the requested checks, writes the JSON report if asked, and returns it. A check that fails
/// does not lose the others: when at least one finished, the report (finished checks, and the
/// failed ones with their errors in `failed`) is written and returned inside
/// [`CalibrateError::ChecksFailed`].
pub fn calibrate(o: &CalibrateOptions) -> Result<CalibrationReport, CalibrateError> {
    calibrate_scene(base_scene(o.scene.as_deref())?, o)
}

/// [`calibrate`] with the base scene given (`calibrate --fit` checks its fitted material so).
pub fn calibrate_scene(base: Scene, o: &CalibrateOptions) -> Result<CalibrationReport, CalibrateError> {
    // Everything that can be checked before a run is: options, the output file, the specimens.
    o.tension.validate()?;
    o.impact.validate()?;
    if let Some(path) = &o.out {
        crate::output::check_file("--out", path).map_err(CalibrateError::Output)?;
    }
    let wall = std::time::Instant::now();
    let wants = |c: Check| o.only.is_none_or(|only| only == c);
    let bar_dir = if wants(Check::Tension) { Some(required(&o.bar_dir, "--bar", "tension")?) } else { None };
    let ball_dir = if wants(Check::Wave) || wants(Check::Contact) {
        Some(required(&o.ball_dir, "--ball", if wants(Check::Wave) { "wave" } else { "contact" })?)
    } else {
        None
    };
    let mut failed = Vec::new();
    let tension = bar_dir.and_then(|dir| keep(&mut failed, Check::Tension, tension_check(&base, dir, o)));
    let (mut wave, mut contact_time) = (None, None);
    if let Some(dir) = ball_dir {
        let (w, c) = impact_checks(&base, dir, o, wants(Check::Wave), wants(Check::Contact));
        wave = w.and_then(|w| keep(&mut failed, Check::Wave, w));
        contact_time = c.and_then(|c| keep(&mut failed, Check::Contact, c));
    }
    if tension.is_none() && wave.is_none() && contact_time.is_none() && !failed.is_empty() {
        // Nothing finished, so nothing is lost: the first error as it is.
        return Err(failed.swap_remove(0).1);
    }
    let report = CalibrationReport {
        program: "sonofrag calibrate".into(),
        program_version: env!("CARGO_PKG_VERSION").into(),
        command_line: o.command_line.clone(),
        scene: o.scene.as_ref().map_or("paper defaults".into(), |p| p.display().to_string()),
        threads: rayon::current_num_threads(),
        time_step_s: base.integrator.time_step_s,
        integrator: base.integrator.clone(),
        material: base.material.clone(),
        failure: base.failure.clone(),
        contact: base.contact.clone(),
        target: base.target.clone(),
        interactions: base.interactions.clone(),
        tension,
        wave,
        contact_time,
        failed: failed.iter().map(|(check, e)| FailedCheck { check: *check, error: e.to_string() }).collect(),
        wall_time_s: wall.elapsed().as_secs_f64(),
    };
    if let Some(path) = &o.out {
        let io = |e| CalibrateError::Io { path: path.display().to_string(), source: e };
        let text = serde_json::to_string_pretty(&report).expect("serialisable report");
        std::fs::write(path, text + "\n").map_err(io)?;
    }
    if failed.is_empty() {
        Ok(report)
    } else {
        Err(CalibrateError::ChecksFailed { report: Box::new(report), out: o.out.clone() })
    }
}

/// The result of a finished check, or None with its error noted in `failed`.
fn keep<T>(failed: &mut Vec<(Check, CalibrateError)>, check: Check, r: Result<T, CalibrateError>) -> Option<T> {
    r.map_err(|e| failed.push((check, e))).ok()
}

/// The tension check on the bar in `dir`.
fn tension_check(base: &Scene, dir: &Path, o: &CalibrateOptions) -> Result<TensionReport, CalibrateError> {
    let specimen = specimen_info(dir)?;
    let built = crate::scene::build(&tension_scene(base, dir)?).map_err(CalibrateError::Scene)?;
    let volume = bounding_volume_m3(&built.particles);
    let density = built.particles.total_mass() / volume;
    let bar = crate::progress::step_bar(o.progress, 1, "");
    let m = tension::run(built, &o.tension, &bar)?;
    bar.finish_and_clear();
    let transit = m.length_m / (m.youngs_modulus_pa.max(f64::MIN_POSITIVE) / density).sqrt();
    Ok(TensionReport {
        specimen,
        options: o.tension.clone(),
        youngs_modulus_pa: Verdict::new(m.youngs_modulus_pa, YOUNGS_MODULUS_PA),
        poisson_ratio: Verdict::new(m.poisson_ratio, POISSON_RATIO),
        failure_strain: Verdict::new(m.failure_strain, FAILURE_STRAIN),
        strength_pa: Verdict::new(m.strength_pa, STRENGTH_PA),
        bar_density_kg_per_m3: density,
        axial_transit_time_s: transit,
        loading_time_over_transit_time: m.failure_strain / o.tension.strain_rate_per_s / transit,
        measurement: m,
    })
}

type Outcome<T> = Option<Result<T, CalibrateError>>;

/// The wave and contact checks (those wanted) from one impact run of the ball in `dir`. A ball
/// too small for the wave fit band fails the wave check before the run; the contact check still
/// runs.
fn impact_checks(
    base: &Scene,
    dir: &Path,
    o: &CalibrateOptions,
    want_wave: bool,
    want_contact: bool,
) -> (Outcome<WaveReport>, Outcome<ContactReport>) {
    let both = |e: CalibrateError| {
        let text = e.to_string();
        (want_wave.then_some(Err(e)), want_contact.then(|| Err(CalibrateError::Measurement(text))))
    };
    let prepared = specimen_info(dir).and_then(|specimen| {
        let scene = impact_scene(base, dir, &o.impact)?;
        let built = crate::scene::build(&scene).map_err(CalibrateError::Scene)?;
        Ok((specimen, scene, built))
    });
    let (specimen, scene, built) = match prepared {
        Ok(p) => p,
        Err(e) => return both(e),
    };
    let band = impact::fit_band(&built.particles, &o.impact);
    let band_error = || {
        CalibrateError::Measurement(format!(
            "--ball {}: the ball is too small for the wave-speed fit: {} station(s) of {:.2e} m lie in the fit band \
             {:.2e}–{:.2e} m above its bottom (fit margin {:.2e} m from each end of its {:.2e} m height), at least 3 \
             needed: a ball taller than about {:.1e} m",
            dir.display(),
            band.stations,
            o.impact.bin_height_m,
            band.heights_m[0],
            band.heights_m[1],
            o.impact.fit_margin_m,
            band.sample_height_m,
            2.0 * o.impact.fit_margin_m + 3.0 * o.impact.bin_height_m
        ))
    };
    let wave_possible = band.stations >= 3;
    if want_wave && !wave_possible && !want_contact {
        return (Some(Err(band_error())), None);
    }
    let p = &built.particles;
    let (mass, radius) = (p.total_mass(), 0.5 * max_extent_m(p));
    let nu = POISSON_RATIO.value;
    let t = &scene.target;
    let e_star =
        1.0 / ((1.0 - nu * nu) / YOUNGS_MODULUS_PA.value + (1.0 - t.poisson_ratio.powi(2)) / t.youngs_modulus_pa);
    let hertz = impact::hertz_contact_time_s(mass, radius, e_star, o.impact.impact_velocity_m_per_s);
    let bar = crate::progress::step_bar(o.progress, 1, "");
    let run = impact::run(built, &o.impact, want_contact, &bar);
    bar.finish_and_clear();
    let m = match run {
        Ok(m) => m,
        Err(e) => return both(e),
    };
    let wave = want_wave.then(|| {
        if !wave_possible {
            return Err(band_error());
        }
        let w = m.wave.clone().ok_or_else(|| {
            CalibrateError::Measurement(format!(
                "fewer than three of the {} stations between {:.2e} m and {:.2e} m above the plate saw the front \
                 within {:e} s",
                band.stations, band.heights_m[0], band.heights_m[1], o.impact.max_time_s
            ))
        })?;
        Ok(WaveReport {
            specimen: specimen.clone(),
            options: o.impact.clone(),
            speed_m_per_s: Verdict::new(w.speed_m_per_s, WAVE_SPEED_M_PER_S),
            measurement: w,
            sensitivity: m.wave_sensitivity.clone(),
        })
    });
    let contact = want_contact.then(|| {
        let c = m.contact.ok_or_else(|| {
            CalibrateError::Measurement(format!("the ball never touched the plate within {:e} s", o.impact.max_time_s))
        })?;
        Ok(ContactReport {
            specimen,
            options: o.impact.clone(),
            contact_time_s: Verdict::new(c.contact_time_s, CONTACT_TIME_S),
            hertz_continuum_contact_time_s: hertz,
            measurement: c,
        })
    });
    (wave, contact)
}

fn bounds(p: &crate::engine::state::Particles) -> ([f64; 3], [f64; 3]) {
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for (x, r) in p.pos.iter().zip(&p.radius) {
        for a in 0..3 {
            lo[a] = lo[a].min(x[a] - r);
            hi[a] = hi[a].max(x[a] + r);
        }
    }
    (lo, hi)
}

fn bounding_volume_m3(p: &crate::engine::state::Particles) -> f64 {
    let (lo, hi) = bounds(p);
    (0..3).map(|a| hi[a] - lo[a]).product()
}

fn max_extent_m(p: &crate::engine::state::Particles) -> f64 {
    let (lo, hi) = bounds(p);
    (0..3).map(|a| hi[a] - lo[a]).fold(0.0, f64::max)
}

impl CalibrationReport {
    /// The measured-against-target table.
    pub fn table(&self) -> String {
        let mut rows: Vec<(String, Verdict, f64)> = Vec::new();
        if let Some(t) = &self.tension {
            rows.push(("Young's modulus E [GPa]".into(), t.youngs_modulus_pa, 1e-9));
            rows.push(("Poisson ratio ν".into(), t.poisson_ratio, 1.0));
            rows.push(("failure strain".into(), t.failure_strain, 1.0));
            rows.push(("strength [MPa]".into(), t.strength_pa, 1e-6));
        }
        if let Some(w) = &self.wave {
            rows.push(("wave speed [m/s]".into(), w.speed_m_per_s, 1.0));
        }
        if let Some(c) = &self.contact_time {
            rows.push(("contact time [µs]".into(), c.contact_time_s, 1e6));
        }
        let mut s = format!("{:<26} {:>12} {:>20}  {}\n", "quantity", "measured", "target", "pass");
        for (name, v, scale) in rows {
            s += &format!(
                "{:<26} {:>12.4} {:>20}  {}\n",
                name,
                v.measured * scale,
                format!("{:.4} ± {:.4}", v.target * scale, v.tolerance * scale),
                if v.pass { "yes" } else { "NO" }
            );
        }
        if let Some(t) = &self.tension {
            let m = &t.measurement;
            s += &format!(
                "(tension at {} 1/s: E fitted over strains {:.2e}–{:.2e}; {} beams broke, {} mainly by strain)\n",
                t.options.strain_rate_per_s,
                m.fit_strain_window[0],
                m.fit_strain_window[1],
                m.broken_beams,
                m.broken_by_strain
            );
            s += &format!(
                "(E over the cross-section of equal mass per length at the bulk solid fraction {:.3}: {:.4} GPa; \
                 box of the sphere surfaces {:.2} mm², mass-equivalent {:.2} mm²)\n",
                m.bulk_solid_fraction,
                m.youngs_modulus_mass_equivalent_pa * 1e-9,
                m.area_m2 * 1e6,
                m.mass_equivalent_area_m2 * 1e6
            );
        }
        if let Some(w) = &self.wave {
            let others: Vec<String> = w
                .sensitivity
                .iter()
                .map(|m| format!("{:.2} m/s → {:.0} m/s", m.threshold_m_per_s, m.speed_m_per_s))
                .collect();
            s += &format!(
                "(wave: arrival when |Δv_z| ≥ {:.2} m/s; other thresholds: {})\n",
                w.measurement.threshold_m_per_s,
                others.join(", ")
            );
        }
        if let Some(c) = &self.contact_time {
            s += &format!(
                "(Hertz, continuum ball of E = 7.4 GPa: {:.2} µs; plate peak force {:.3e} N)\n",
                c.hertz_continuum_contact_time_s * 1e6,
                c.measurement.peak_force_n
            );
        }
        s
    }
}
