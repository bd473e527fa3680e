//! Scene files: what one run simulates, in TOML (serde).
//!
//! Every field carries its SI unit in its name, and every default is the paper's value
//! (model.md §5) or, where the papers leave the choice open (§11), the reading documented in
//! `docs/decisions.md`. Unknown keys are rejected. `validate` reports every problem at once,
//! each naming the field, the value and the allowed range.

mod build;
mod collect;
mod locate;
mod validate;

pub use build::{BuiltScene, build};
pub use collect::MAX_PROBLEMS;
pub use locate::{Location, locate};
pub use validate::{SceneError, SceneErrors, fmt_number, validate};

use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::engine::beam::{BendingMeasure, CompressionRule};
use crate::engine::integrate::{GearC0, Scheme};

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// A name for the run, used in outputs.
    #[serde(default = "default_name")]
    pub name: String,
    /// Seed of every random draw of the run (beam thresholds).
    #[serde(default = "default_seed")]
    pub seed: u64,
    pub particles: ParticleSource,
    #[serde(default)]
    pub beams: BeamSource,
    #[serde(default)]
    pub material: Material,
    #[serde(default)]
    pub failure: Failure,
    #[serde(default)]
    pub contact: Contact,
    #[serde(default)]
    pub target: Target,
    #[serde(default)]
    pub interactions: Interactions,
    #[serde(default)]
    pub integrator: Integrator,
    #[serde(default)]
    pub end: End,
    #[serde(default)]
    pub output: Output,
    /// Options of the analysis stages (fragments, mass distribution, damage, energy, summary).
    #[serde(default)]
    pub analysis: crate::analysis::AnalysisOptions,
    /// The folder of the scene file, against which relative paths resolve.
    #[serde(skip)]
    pub base_dir: std::path::PathBuf,
    /// The file name and text the scene was parsed from, so that every error of `validate` and
    /// `build` names the line of its field (`None` for a scene made in code).
    #[serde(skip)]
    pub source: Option<SceneSource>,
}

/// Where a scene was read from: its name in messages and its TOML text.
#[derive(Clone, Debug)]
pub struct SceneSource {
    pub origin: String,
    pub text: std::sync::Arc<str>,
}

fn default_name() -> String {
    "impact".into()
}
fn default_seed() -> u64 {
    1
}

/// Where the particles come from: exactly one of `lattice_ball`, `specimen` or `sphere`.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParticleSource {
    /// A ball cut from a simple cubic lattice, bonded to its 6 nearest neighbours: a stand-in
    /// specimen for benchmarks and tests (not the paper's random packing).
    pub lattice_ball: Option<LatticeBall>,
    /// A specimen folder written by the specimen builder (particles.arrow, beams.arrow), relative
    /// to the scene file; its beams come with it, and its thresholds when it stores them.
    pub specimen: Option<std::path::PathBuf>,
    /// For a specimen source: rotate it rigidly about its centre by a uniformly random rotation
    /// drawn from the scene seed before placing it, so that realizations differ in the impact
    /// point (model.md §7 step 9). `false` places the specimen as stored.
    #[serde(default)]
    pub random_rotation: bool,
    /// An explicit list of spheres.
    #[serde(default)]
    pub sphere: Vec<Sphere>,
    /// For a bulk source: the speed of the whole sample towards the plate (along −z) \[m/s].
    #[serde(default = "default_impact_velocity")]
    pub impact_velocity_m_per_s: f64,
    /// For a bulk source: gap between the lowest sphere surface and the plate at t = 0 \[m].
    #[serde(default = "default_gap")]
    pub gap_m: f64,
    /// For a specimen source: the content hash the specimen must have (`fnv1a64:` and 16 hex
    /// digits, as `sonofrag.content_hash` in its files), so that a scene never runs on another
    /// specimen than the one it was written for. Unchecked when absent.
    #[serde(default)]
    pub specimen_hash: Option<String>,
    /// Largest overlap R_i + R_j − |x_i − x_j| of two spheres at t = 0, as a fraction of the
    /// smaller radius; a deeper one is reported with the indices of the pair (see
    /// docs/decisions.md, "Decisions: reliability", for the default).
    #[serde(default = "default_max_initial_overlap")]
    pub max_initial_overlap_fraction: f64,
}

fn default_impact_velocity() -> f64 {
    145.0
}
fn default_gap() -> f64 {
    1e-6
}
/// 5 % of the smaller radius; see docs/decisions.md ("Decisions: reliability").
pub const DEFAULT_MAX_INITIAL_OVERLAP_FRACTION: f64 = 0.05;
fn default_max_initial_overlap() -> f64 {
    DEFAULT_MAX_INITIAL_OVERLAP_FRACTION
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LatticeBall {
    /// Diameter of the ball \[m] (16 mm in the paper).
    #[serde(default = "default_ball_diameter")]
    pub diameter_m: f64,
    /// Lattice spacing, which is also the beam length \[m].
    #[serde(default = "default_spacing")]
    pub spacing_m: f64,
}

fn default_ball_diameter() -> f64 {
    16e-3
}
fn default_spacing() -> f64 {
    0.5e-3
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sphere {
    pub radius_m: f64,
    pub position_m: [f64; 3],
    #[serde(default)]
    pub velocity_m_per_s: [f64; 3],
    #[serde(default)]
    pub angular_velocity_rad_per_s: [f64; 3],
    /// Hold this sphere at its initial position and orientation (a clamp).
    #[serde(default)]
    pub fixed: bool,
    /// A constant external force on this sphere \[N].
    #[serde(default)]
    pub force_n: [f64; 3],
    /// A constant external torque on this sphere \[N·m].
    #[serde(default)]
    pub torque_n_m: [f64; 3],
}

/// Which beams join the particles.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BeamSource {
    /// Explicit beams; a lattice ball brings its own nearest-neighbour beams in addition.
    #[serde(default)]
    pub beam: Vec<BeamSpec>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BeamSpec {
    pub i: u32,
    pub j: u32,
    /// ε_th; drawn from the Weibull law of `[failure]` when absent.
    pub strain_threshold: Option<f64>,
    /// θ_th \[rad]; drawn from the Weibull law of `[failure]` when absent.
    pub bending_threshold_rad: Option<f64>,
}

/// How the Hertz prefactor of sphere–sphere contacts is read (model.md §4.1, §11.2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HertzPrefactor {
    /// E_eff = E_p/(1−ν_p²), [C08] Eq. 1 as printed (default).
    AsPrinted,
    /// E_eff = E_p/(2(1−ν_p²)), Landau–Lifshitz for two equal spheres.
    Standard,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Material {
    pub particle_density_kg_per_m3: f64,
    pub particle_youngs_modulus_pa: f64,
    pub particle_poisson_ratio: f64,
    pub hertz_prefactor: HertzPrefactor,
    pub beam_youngs_modulus_pa: f64,
    pub beam_shear_modulus_pa: f64,
    pub beam_diameter_m: f64,
    /// 6: energy-consistent Euler–Bernoulli shear (default); 3: [C08] Eq. 3 as printed.
    pub beam_shear_prefactor: f64,
    /// Shear flexibility Φ = 12EI/(κGAL²) of a Timoshenko beam element, one value for all beams
    /// (dimensionless, default 0 = Euler–Bernoulli; model.md §2.2, §11.1). Φ = 1 gives [C08]
    /// Eq. 3's printed shear force 3EI/L² in a moment-balanced element. Needs a prefactor of 6.
    pub beam_shear_flexibility: f64,
    /// Damping ratio ζ of each beam's axial two-sphere mode (dimensionless, default 0: no beam
    /// damping; model.md §4.2, §11.3; `engine::beam::damping_time_constants`).
    pub beam_damping_ratio_axial: f64,
    /// ζ of each beam's bending mode (the two spheres counter-rotating across the chord).
    pub beam_damping_ratio_bending: f64,
    /// ζ of each beam's torsion mode (the two spheres counter-twisting about the chord).
    pub beam_damping_ratio_torsion: f64,
}

impl Default for Material {
    fn default() -> Self {
        Self {
            particle_density_kg_per_m3: 3000.0,
            particle_youngs_modulus_pa: 3e9,
            particle_poisson_ratio: 0.2,
            hertz_prefactor: HertzPrefactor::AsPrinted,
            beam_youngs_modulus_pa: 6e9,
            beam_shear_modulus_pa: 6e9,
            beam_diameter_m: 0.5e-3,
            beam_shear_prefactor: 6.0,
            beam_shear_flexibility: 0.0,
            beam_damping_ratio_axial: 0.0,
            beam_damping_ratio_bending: 0.0,
            beam_damping_ratio_torsion: 0.0,
        }
    }
}

/// The failure rule and its Weibull thresholds (model.md §3).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Failure {
    /// Weibull scale ε0 of the strain threshold.
    pub strain_scale: f64,
    /// Weibull scale θ0 of the bending threshold \[rad] (3°).
    pub bending_scale_rad: f64,
    /// Weibull shape k, shared by both thresholds.
    pub weibull_shape: f64,
    /// How compression enters the strain term (model.md §3, §11.4).
    pub compression: CompressionRule,
    /// r of `compression = "separate"`: a compressed beam breaks at ε = −r·ε_th (r > 0).
    pub compressive_threshold_ratio: Option<f64>,
    /// What the bending term measures (model.md §11.5).
    pub bending_measure: BendingMeasure,
    /// Whether the bending term counts while the beam is compressed.
    pub bending_in_compression: bool,
}

impl Failure {
    /// The engine's rule for these readings (the ratio defaults to 1 where it is not used).
    pub fn rule(&self) -> crate::engine::beam::FailureRule {
        crate::engine::beam::FailureRule {
            bending: self.bending_measure,
            bending_in_compression: self.bending_in_compression,
            ..crate::engine::beam::FailureRule::AS_PRINTED
        }
        .with_compression(self.compression, self.compressive_threshold_ratio.unwrap_or(1.0))
    }
}

impl Material {
    /// The beam damping this material declares: `None` when every ratio is 0.
    pub fn beam_damping(&self) -> Option<crate::engine::beam::BeamDamping> {
        let ratios = [self.beam_damping_ratio_axial, self.beam_damping_ratio_bending, self.beam_damping_ratio_torsion];
        ratios.iter().any(|&r| r != 0.0).then_some(crate::engine::beam::BeamDamping {
            axial_ratio: ratios[0],
            bending_ratio: ratios[1],
            torsion_ratio: ratios[2],
        })
    }
}

impl Default for Failure {
    fn default() -> Self {
        Self {
            strain_scale: 0.02,
            bending_scale_rad: 3f64.to_radians(),
            weibull_shape: 3.0,
            compression: CompressionRule::Symmetric,
            compressive_threshold_ratio: None,
            bending_measure: BendingMeasure::Chord,
            bending_in_compression: true,
        }
    }
}

/// Normal damping of contacts: the paper's rate γ_n, or a damping ratio.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
#[serde(tag = "model", rename_all = "snake_case", deny_unknown_fields)]
pub enum DampingSpec {
    /// F = −γ_n·m_eff·v_n, [C08] Table I: γ_n = 0.25 s⁻¹.
    Rate { gamma_n_per_s: f64 },
    /// F = −2ζ√(m_eff k_n) v_n with the dimensionless ratio ζ.
    Ratio { ratio: f64 },
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Contact {
    pub damping: DampingSpec,
    /// Coulomb coefficient μ capping the tangential force.
    pub friction_coefficient: f64,
    /// Viscous friction rate γ_t \[1/s].
    pub gamma_t_per_s: f64,
    /// Verlet skin of the neighbour list \[m].
    pub skin_m: f64,
    /// Whether spheres joined by an intact beam also touch (model.md §11.7).
    pub between_bonded: bool,
}

impl Default for Contact {
    fn default() -> Self {
        Self {
            damping: DampingSpec::Rate { gamma_n_per_s: 0.25 },
            friction_coefficient: 1.0,
            gamma_t_per_s: 0.05,
            skin_m: 100e-6,
            between_bonded: false,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TargetKind {
    None,
    Static,
    Vibrating,
}

/// The frictionless target plate at z = height + amplitude·sin(2πt/period + phase).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Target {
    pub kind: TargetKind,
    /// Rest height of the plate surface \[m].
    pub height_m: f64,
    pub amplitude_m: f64,
    pub period_s: f64,
    pub phase_rad: f64,
    /// E_w = 70 GPa ([C08]): about 20× the particles' 3 GPa, as the seed states.
    pub youngs_modulus_pa: f64,
    pub poisson_ratio: f64,
}

impl Default for Target {
    fn default() -> Self {
        Self {
            kind: TargetKind::Static,
            height_m: 0.0,
            amplitude_m: 0.0,
            period_s: 12e-6,
            phase_rad: 0.0,
            youngs_modulus_pa: 70e9,
            poisson_ratio: 0.3,
        }
    }
}

/// Which interactions run. Physics switched off here is never computed.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Interactions {
    pub beams: bool,
    pub beam_failure: bool,
    pub particle_contact: bool,
    pub plate_contact: bool,
    pub damping: bool,
    pub friction: bool,
    /// Viscous drag on every particle \[1/s], for relaxing to rest; 0 (off) in the paper's runs.
    pub background_damping_per_s: f64,
}

impl Default for Interactions {
    fn default() -> Self {
        Self {
            beams: true,
            beam_failure: true,
            particle_contact: true,
            plate_contact: true,
            damping: true,
            friction: true,
            background_damping_per_s: 0.0,
        }
    }
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Integrator {
    pub scheme: Scheme,
    /// Δt \[s]: 3 ns in the seed paper, 10 ns in [C08].
    pub time_step_s: f64,
    pub gear_c0: GearC0,
}

impl Default for Integrator {
    fn default() -> Self {
        Self { scheme: Scheme::Gear6, time_step_s: 3e-9, gear_c0: GearC0::ThreeSixteenths }
    }
}

/// When the run stops: at `time_s`, or once no beam has broken for `quiet_time_s` while nothing
/// touches the plate, and at `max_time_s` at the latest.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct End {
    pub time_s: Option<f64>,
    pub quiet_time_s: f64,
    pub max_time_s: f64,
    /// Largest |relative error| of the energy balance (as `energy_balance_relative_error` in
    /// summary.json) that a run may reach: checked at every energy sample and at the end; a run
    /// beyond it stops and ends `failed`, since its numbers are no longer the model's.
    pub max_balance_relative_error: f64,
}

impl Default for End {
    fn default() -> Self {
        // [C08] stops once no beam has broken for 50 µs.
        Self { time_s: None, quiet_time_s: 50e-6, max_time_s: 400e-6, max_balance_relative_error: 0.01 }
    }
}

/// What a run records, and how often (`[output]`). Each cadence is given in steps
/// (`*_interval_steps`) or in simulated seconds (`*_interval_s`, rounded to a whole number of
/// steps, at least 1), not both; an interval of 0 steps turns that message off.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Output {
    /// Steps between energy samples (each costs a pass over particles and beams).
    pub energy_interval_steps: Option<u64>,
    /// Simulated time between energy samples \[s].
    pub energy_interval_s: Option<f64>,
    /// Steps between particle-state frames.
    pub frame_interval_steps: Option<u64>,
    /// Simulated time between particle-state frames \[s].
    pub frame_interval_s: Option<f64>,
    /// Steps between target-plate samples.
    pub target_interval_steps: Option<u64>,
    /// Simulated time between target-plate samples \[s].
    pub target_interval_s: Option<f64>,
    /// The recorders to run: any of `mcap`, `parquet`, `rerun`, `analysis` (default: all four).
    /// The `impact` flags `--no-mcap`, `--no-parquet`, `--no-rerun`, `--no-analysis` turn one off.
    pub recorders: Vec<Recorder>,
    /// Whether to write the final particle state table (final_particles.csv).
    pub final_state: bool,
    /// Simulated time between checkpoints \[s] (`checkpoint.bin` in the output folder, from
    /// which `sonofrag resume` continues bit for bit); 0 turns them off. A run stopped by
    /// SIGINT/SIGTERM also leaves one. Without the MCAP recorder, a checkpointed run keeps the
    /// messages in `checkpoint/journal.mcap` so that the resumed run can rebuild its tables.
    pub checkpoint_interval_s: f64,
}

/// Default checkpoint interval \[s]: a third of the paper specimen's 31 µs contact, so a killed
/// default run loses at most ~1/12 of its 120 µs.
pub const DEFAULT_CHECKPOINT_INTERVAL_S: f64 = 10e-6;

/// A recorder stage of the pipeline (`output.recorders`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Recorder {
    /// The canonical, replayable recording: `run.mcap`.
    Mcap,
    /// Tidy tables: `tables/*.parquet`.
    Parquet,
    /// The Rerun viewer's recording: `run.rrd`.
    Rerun,
    /// The analysis stages' tables (fragments, F(m) and the Åström fit, damage, energy, the run
    /// summary), in `tables/` beside the recorder's.
    Analysis,
}

/// Default cadences: energies every 100 steps, the plate every 10, a frame every 2 µs.
pub const DEFAULT_ENERGY_INTERVAL_STEPS: u64 = 100;
pub const DEFAULT_TARGET_INTERVAL_STEPS: u64 = 10;
pub const DEFAULT_FRAME_INTERVAL_S: f64 = 2e-6;

impl Default for Output {
    fn default() -> Self {
        Self {
            energy_interval_steps: None,
            energy_interval_s: None,
            frame_interval_steps: None,
            frame_interval_s: None,
            target_interval_steps: None,
            target_interval_s: None,
            recorders: vec![Recorder::Mcap, Recorder::Parquet, Recorder::Rerun, Recorder::Analysis],
            final_state: true,
            checkpoint_interval_s: DEFAULT_CHECKPOINT_INTERVAL_S,
        }
    }
}

/// The publishing cadences of a run, in steps (0 = off).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Cadence {
    pub energy_interval_steps: u64,
    pub frame_interval_steps: u64,
    pub target_interval_steps: u64,
}

impl Output {
    /// The cadences in steps for a time step `time_step_s` (validated scenes only: a time
    /// interval is rounded to the nearest whole number of steps, at least 1).
    pub fn cadence(&self, time_step_s: f64) -> Cadence {
        let steps = |n: Option<u64>, s: Option<f64>, default: u64| match (n, s) {
            (Some(n), _) => n,
            (None, Some(s)) => ((s / time_step_s).round() as u64).max(1),
            (None, None) => default,
        };
        let default_frame = ((DEFAULT_FRAME_INTERVAL_S / time_step_s).round() as u64).max(1);
        Cadence {
            energy_interval_steps: steps(
                self.energy_interval_steps,
                self.energy_interval_s,
                DEFAULT_ENERGY_INTERVAL_STEPS,
            ),
            frame_interval_steps: steps(self.frame_interval_steps, self.frame_interval_s, default_frame),
            target_interval_steps: steps(
                self.target_interval_steps,
                self.target_interval_s,
                DEFAULT_TARGET_INTERVAL_STEPS,
            ),
        }
    }

    /// Steps between checkpoints (0: off), for a validated scene.
    pub fn checkpoint_interval_steps(&self, time_step_s: f64) -> u64 {
        if self.checkpoint_interval_s > 0.0 {
            ((self.checkpoint_interval_s / time_step_s).round() as u64).max(1)
        } else {
            0
        }
    }

    /// Whether `recorders` lists `r`.
    pub fn records(&self, r: Recorder) -> bool {
        self.recorders.contains(&r)
    }
}

impl Scene {
    /// Parses a scene from TOML text. `origin` names the file in error messages.
    ///
    /// A syntax error is reported alone. Otherwise every unknown key and type error is reported
    /// at once (up to [`MAX_PROBLEMS`]), each with its line, dotted path and value, an unknown key
    /// with the nearest known key; when they are all unknown keys, the range problems of the rest
    /// of the scene (`validate`) follow.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, SceneErrors> {
        collect::parse(text, origin)
    }

    /// Reads and parses a scene file.
    pub fn load(path: &Path) -> Result<Self, SceneErrors> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| {
            SceneErrors::single(SceneError::new("(file)", origin.clone(), format!("a readable file ({e})")))
        })?;
        let mut scene = Self::from_toml(&text, &origin)?;
        scene.base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        Ok(scene)
    }
}
