//! `sonofrag modes`: eigenmodes of the bonded specimen at rest (issue 9 part 1).
//!
//! The specimen is loaded as a scene loads it (`scene::build`, so masses, inertia 2/5 m r²,
//! rest lengths and an optional random rotation are the engine's own); the beam law is
//! linearised at rest ([`stiffness`]); the lowest eigenpairs come from a shift-invert
//! Krylov–Schur solve ([`solve`]); each elastic mode is reported with the seed paper's
//! generalized mass (its Fig. 2b) and its coupling to the contact zone ([`report`]); Lamb's
//! continuum sphere ([`lamb`]) is the reference for the frequencies. Choices:
//! docs/decisions.md "Decisions: eigenmodes".

pub mod lamb;
pub mod ordering;
pub mod report;
pub mod solve;
pub mod stiffness;

use std::path::{Path, PathBuf};

use crate::scene::SceneErrors;

/// Rigid-body modes of a free body.
pub const RIGID_MODES: usize = 6;

/// Options of one `sonofrag modes` run.
#[derive(Clone, Debug)]
pub struct ModesOptions {
    pub specimen_dir: PathBuf,
    /// Scene whose material (beam moduli, diameter, shear prefactor, particle density) is used;
    /// None = the paper's defaults (model.md §5).
    pub scene: Option<PathBuf>,
    /// Elastic modes to report (rigid-body modes excluded).
    pub count: usize,
    pub out_dir: Option<PathBuf>,
    /// Height of the bottom cap above the specimen's lowest point \[m].
    pub cap_height_m: f64,
    /// Overrides the scene's `material.beam_shear_prefactor`.
    pub shear_prefactor: Option<f64>,
    /// Relative tolerance of the Krylov–Schur solver.
    pub tolerance: f64,
    /// E \[Pa] and ν measured on the packed specimen (recordings/calibration*.json), for a second
    /// continuum comparison.
    pub measured_elastic: Option<(f64, f64)>,
    /// Recorded in the outputs.
    pub command_line: Vec<String>,
    /// Show which stage runs, with the elapsed time, on stderr (the factorisation and the
    /// eigensolve take a minute each on the default specimen).
    pub progress: bool,
}

impl ModesOptions {
    pub fn new(specimen_dir: impl Into<PathBuf>) -> Self {
        Self {
            specimen_dir: specimen_dir.into(),
            scene: None,
            count: 20,
            out_dir: None,
            cap_height_m: DEFAULT_CAP_HEIGHT_M,
            shear_prefactor: None,
            tolerance: 1e-10,
            measured_elastic: None,
            command_line: Vec::new(),
            progress: true,
        }
    }
}

/// Default cap height \[m]: about two particle layers, above the Hertz contact depth a²/(2R)
/// ≈ 0.6 mm of the 16 mm ball at 145 m/s (contact radius ≈ 3 mm; docs/decisions.md).
pub const DEFAULT_CAP_HEIGHT_M: f64 = 1e-3;

/// Why `sonofrag modes` stopped.
#[derive(Debug)]
pub enum ModesError {
    /// An option outside its range: the field, its value and what is allowed.
    Invalid {
        field: String,
        value: String,
        allowed: String,
    },
    Scene(SceneErrors),
    Solve(solve::SolveError),
    Record(crate::record::RecordError),
    Io {
        path: String,
        source: std::io::Error,
    },
    /// The output folder cannot be written (checked before any work).
    Output(String),
}

impl ModesError {
    pub fn invalid(field: impl Into<String>, value: impl std::fmt::Display, allowed: impl Into<String>) -> Self {
        Self::Invalid { field: field.into(), value: value.to_string(), allowed: allowed.into() }
    }
}

impl std::fmt::Display for ModesError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Invalid { field, value, allowed } => write!(f, "{field} = {value}: expected {allowed}"),
            Self::Scene(e) => write!(f, "{e}"),
            Self::Solve(e) => write!(f, "{e}"),
            Self::Record(e) => write!(f, "{e}"),
            Self::Io { path, source } => write!(f, "{path}: {source}"),
            Self::Output(m) => f.write_str(m),
        }
    }
}

impl std::error::Error for ModesError {}

/// Checks the options that do not need the specimen.
fn check_options(o: &ModesOptions) -> Result<(), ModesError> {
    if o.count == 0 {
        return Err(ModesError::invalid("--count", o.count, "at least 1 elastic mode"));
    }
    if !(o.cap_height_m.is_finite() && o.cap_height_m > 0.0) {
        return Err(ModesError::invalid("--cap-height-m", o.cap_height_m, "a finite height > 0 m"));
    }
    if !(o.tolerance > 0.0 && o.tolerance < 1e-2) {
        return Err(ModesError::invalid("--tolerance", o.tolerance, "a relative tolerance in (0, 0.01)"));
    }
    if let Some(s) = o.shear_prefactor
        && !(s.is_finite() && s > 0.0)
    {
        return Err(ModesError::invalid("--shear-prefactor", s, "a finite value > 0 (6 is the only one solved)"));
    }
    if let Some((e, nu)) = o.measured_elastic {
        if !(e.is_finite() && e > 0.0) {
            return Err(ModesError::invalid("--measured-youngs-modulus-pa", e, "a finite modulus > 0 Pa"));
        }
        if !(nu > -1.0 && nu < 0.5) {
            return Err(ModesError::invalid("--measured-poisson-ratio", nu, "a Poisson ratio in (-1, 0.5)"));
        }
    }
    Ok(())
}

/// The specimen built as a scene builds it, with the scene's beam section.
pub struct Loaded {
    pub built: crate::scene::BuiltScene,
    pub section: crate::engine::beam::BeamSection,
    pub scene: crate::scene::Scene,
    /// The diameter a ball was built for (`recipe.diameter_m` of the specimen's build
    /// parameters), `None` for a bar or a specimen whose file does not say \[m].
    pub nominal_diameter_m: Option<f64>,
}

/// Loads the scene (or the paper's defaults) with its particles replaced by the specimen.
pub fn load(o: &ModesOptions) -> Result<Loaded, ModesError> {
    if !o.specimen_dir.is_dir() {
        return Err(ModesError::invalid(
            "SPECIMEN_DIR",
            o.specimen_dir.display(),
            "a specimen folder (particles.arrow, beams.arrow) written by `sonofrag specimen`",
        ));
    }
    let map = |e: crate::calibrate::CalibrateError| match e {
        crate::calibrate::CalibrateError::Scene(s) => ModesError::Scene(s),
        other => ModesError::invalid(
            "--scene",
            o.scene.as_ref().map_or("(none)".into(), |p| p.display().to_string()),
            other.to_string(),
        ),
    };
    let base = crate::calibrate::base_scene(o.scene.as_deref()).map_err(map)?;
    let mut scene = crate::calibrate::with_specimen(&base, &o.specimen_dir).map_err(map)?;
    if let Some(s) = o.shear_prefactor {
        scene.material.beam_shear_prefactor = s;
    }
    // Beams must be on: they are the whole stiffness. Failure is irrelevant at rest.
    if !scene.interactions.beams {
        return Err(ModesError::invalid("interactions.beams", "false", "true: the stiffness comes from the beams"));
    }
    scene.interactions.beam_failure = false;
    let built = crate::scene::build(&scene).map_err(ModesError::Scene)?;
    let section = built.physics.beams.as_ref().map(|b| b.section).expect("beams are on");
    let meta = crate::specimen::file::read_specimen(&o.specimen_dir)
        .map_err(|e| ModesError::invalid("SPECIMEN_DIR", o.specimen_dir.display(), e.to_string()))?
        .meta;
    let recipe = &meta.build_params["recipe"];
    let nominal_diameter_m = (recipe["shape"] == "sphere").then(|| recipe["diameter_m"].as_f64()).flatten();
    Ok(Loaded { built, section, scene, nominal_diameter_m })
}

/// What a run produced.
pub struct ModesRun {
    pub report: report::Report,
    pub files: Vec<PathBuf>,
}

/// The whole command: load, assemble, solve, report, write.
pub fn run(o: &ModesOptions) -> Result<ModesRun, ModesError> {
    check_options(o)?;
    // A folder made here for a run that is then refused (a count beyond the specimen's DOF is
    // known only once it is loaded) is removed again, so a refusal leaves nothing behind.
    let made = o.out_dir.as_ref().filter(|d| !d.exists());
    if let Some(dir) = &o.out_dir {
        crate::output::prepare_dir("--out", dir).map_err(ModesError::Output)?;
    }
    let t0 = std::time::Instant::now();
    // Stages: load, assemble, factorise (or the dense solve), eigensolve, report.
    let bar = crate::progress::step_bar(o.progress, 5, "modes");
    bar.enable_steady_tick(std::time::Duration::from_secs(1));
    bar.set_message(format!("loading {}", o.specimen_dir.display()));
    let result = run_stages(o, t0, &bar);
    bar.finish_and_clear();
    if let (Err(_), Some(dir)) = (&result, made) {
        let _ = std::fs::remove_dir(dir); // only if still empty
    }
    result
}

fn run_stages(o: &ModesOptions, t0: std::time::Instant, bar: &indicatif::ProgressBar) -> Result<ModesRun, ModesError> {
    let loaded = load(o)?;
    let particles = &loaded.built.particles;
    let n_dof = 6 * particles.len();
    let max_count = solve::max_count(n_dof);
    if o.count > max_count {
        let why = if n_dof <= solve::DENSE_MAX_DOF {
            "DOF − 6 rigid-body modes".to_string()
        } else {
            format!(
                "the sparse solver's limit: its Krylov basis of twice the modes plus guards must stay below the \
                 {n_dof} DOF (a dense solve is used up to {} DOF)",
                solve::DENSE_MAX_DOF
            )
        };
        return Err(ModesError::invalid(
            "--count",
            o.count,
            format!("at most {max_count} for this specimen ({} particles, {n_dof} DOF): {why}", particles.len()),
        ));
    }
    if !loaded.section.is_moment_balanced() {
        // With s ≠ α + β the force rows of K carry s and the torque rows α + β (stiffness.rs): K is not
        // symmetric, the dynamics are not conservative, and the symmetric part is indefinite
        // (tests/modes.rs), so there is no real symmetric eigenproblem to solve.
        return Err(ModesError::invalid(
            "material.beam_shear_prefactor",
            loaded.section.shear_prefactor,
            "6, the energy-consistent beam law (with any material.beam_shear_flexibility): with another \
             prefactor the linearised law is not symmetric \
             and its symmetric part is indefinite (a non-symmetric eigensolver is not implemented)",
        ));
    }
    let t_load = t0.elapsed().as_secs_f64();
    let t1 = std::time::Instant::now();
    bar.set_position(1);
    bar.set_message(format!("assembling K ({n_dof} DOF, {} beams)", loaded.built.beams.len()));
    let system = stiffness::assemble(particles, &loaded.built.beams, &loaded.section);
    let t_assemble = t1.elapsed().as_secs_f64();
    bar.set_position(2);
    let eigen =
        solve::lowest_with_progress(&system, &particles.pos, o.count, o.tolerance, bar).map_err(ModesError::Solve)?;
    bar.set_position(4);
    bar.set_message("report");
    let timings = report::Timings {
        load_s: t_load,
        assemble_s: t_assemble,
        factor_s: eigen.factor_time_s,
        eigensolve_s: eigen.solve_time_s,
        total_s: t0.elapsed().as_secs_f64(),
    };
    let report = report::Report::new(&loaded, &system, &eigen, o, timings)?;
    let mut files = Vec::new();
    if let Some(dir) = &o.out_dir {
        files = report.write(dir)?;
    }
    Ok(ModesRun { report, files })
}

fn io_error(path: &Path, source: std::io::Error) -> ModesError {
    ModesError::Io { path: path.display().to_string(), source }
}
