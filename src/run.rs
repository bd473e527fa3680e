//! Runs one scene to its end condition and writes the run's outputs.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::engine::energy::Energies;
use crate::engine::simulation::{NonFinite, PlateRecord, Simulation};
use crate::scene::{BuiltScene, Scene};

/// Why a run stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EndReason {
    /// `end.time_s` reached.
    TimeReached,
    /// No beam broke for `end.quiet_time_s` and nothing touched the plate.
    Quiet,
    /// `end.max_time_s` reached first.
    MaxTimeReached,
}

/// `summary.json`: units in every key.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RunSummary {
    pub scene: String,
    pub seed: u64,
    pub program_version: String,
    pub threads: usize,
    pub particles: usize,
    pub beams: usize,
    pub steps: u64,
    pub time_step_s: f64,
    pub critical_time_step_s: f64,
    pub simulated_time_s: f64,
    pub wall_time_s: f64,
    pub end_reason: EndReason,
    pub energies_start: Energies,
    pub energies_end: Energies,
    /// (balance_end − balance_start) / (initial kinetic energy + plate work), dimensionless.
    pub energy_balance_relative_error: f64,
    pub plate: PlateRecord,
    pub broken_beams: usize,
    pub last_break_s: Option<f64>,
    pub sphere_contacts_end: usize,
    pub neighbor_list_builds: u64,
}

/// Options of a run that are not physics.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Where to write the outputs; nothing is written when `None`.
    pub out_dir: Option<PathBuf>,
    /// Show a progress bar on stderr.
    pub progress: bool,
}

#[derive(Debug)]
pub enum RunError {
    Scene(crate::scene::SceneErrors),
    NonFinite(NonFinite),
    Io(std::io::Error),
}

impl std::fmt::Display for RunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RunError::Scene(e) => write!(f, "{e}"),
            RunError::NonFinite(e) => write!(f, "the run stopped: {e}"),
            RunError::Io(e) => write!(f, "could not write the outputs: {e}"),
        }
    }
}

impl std::error::Error for RunError {}

impl From<std::io::Error> for RunError {
    fn from(e: std::io::Error) -> Self {
        RunError::Io(e)
    }
}

/// The first-to-last relative error of the energy balance.
pub fn balance_error(start: &Energies, end: &Energies) -> f64 {
    let scale =
        start.mechanical_j().abs().max(end.plate_work_j.abs()).max(end.external_work_j.abs()).max(f64::MIN_POSITIVE);
    (end.balance_j() - start.balance_j()) / scale
}

/// Runs a scene to its end condition. Energies go to `energies.csv` as the run goes, so a run
/// stopped by a non-finite value leaves what it had.
pub fn run(scene: &Scene, options: &RunOptions) -> Result<RunSummary, RunError> {
    let BuiltScene { physics, particles, beams, loads, critical_time_step_s } =
        crate::scene::build(scene).map_err(RunError::Scene)?;
    let wall = Instant::now();
    let mut sim = Simulation::new(physics, particles, beams, loads);
    let dt = physics.time_step_s;
    let energies_start = sim.energies();
    let mut energy_log = match &options.out_dir {
        Some(dir) => {
            std::fs::create_dir_all(dir)?;
            let mut w = std::io::BufWriter::new(std::fs::File::create(dir.join("energies.csv"))?);
            writeln!(w, "{}", ENERGY_HEADER)?;
            write_energy_row(&mut w, &energies_start)?;
            Some(w)
        }
        None => None,
    };
    let end = &scene.end;
    let max_steps = (end.time_s.unwrap_or(end.max_time_s) / dt).round().max(1.0) as u64;
    let bar = progress_bar(options.progress, max_steps);
    let mut last_break_s: Option<f64> = None;
    let mut broken = 0usize;
    let reason = loop {
        if let Err(e) = sim.step() {
            if let Some(w) = energy_log.as_mut() {
                w.flush()?;
            }
            return Err(RunError::NonFinite(e));
        }
        if !sim.failures.is_empty() {
            broken += sim.failures.len();
            last_break_s = Some(sim.time_s);
        }
        if sim.step % scene.output.energy_interval_steps == 0 {
            if let Some(w) = energy_log.as_mut() {
                write_energy_row(w, &sim.energies())?;
            }
        }
        if sim.step % 200 == 0 {
            bar.set_position(sim.step);
            bar.set_message(format!("t = {:.2} µs, {broken} beams broken", sim.time_s * 1e6));
        }
        if sim.step >= max_steps {
            break if end.time_s.is_some() { EndReason::TimeReached } else { EndReason::MaxTimeReached };
        }
        if end.time_s.is_none() {
            let touching = sim.plate.touching_particles > 0;
            let last_event = last_break_s.unwrap_or(0.0).max(sim.plate.last_contact_s.unwrap_or(0.0));
            if !touching && sim.time_s - last_event >= end.quiet_time_s {
                break EndReason::Quiet;
            }
        }
    };
    bar.finish_and_clear();
    let energies_end = sim.energies();
    let summary = RunSummary {
        scene: scene.name.clone(),
        seed: scene.seed,
        program_version: env!("CARGO_PKG_VERSION").into(),
        threads: rayon::current_num_threads(),
        particles: sim.particles.len(),
        beams: sim.beams.len(),
        steps: sim.step,
        time_step_s: dt,
        critical_time_step_s,
        simulated_time_s: sim.time_s,
        wall_time_s: wall.elapsed().as_secs_f64(),
        end_reason: reason,
        energy_balance_relative_error: balance_error(&energies_start, &energies_end),
        energies_start,
        energies_end,
        plate: sim.plate,
        broken_beams: broken,
        last_break_s,
        sphere_contacts_end: sim.touching_pairs(),
        neighbor_list_builds: sim.neighbor_builds(),
    };
    if let Some(dir) = &options.out_dir {
        if let Some(mut w) = energy_log {
            write_energy_row(&mut w, &energies_end)?;
            w.flush()?;
        }
        write_json(&dir.join("summary.json"), &summary)?;
        if scene.output.final_state {
            write_final_state(&dir.join("final_particles.csv"), &sim)?;
        }
    }
    Ok(summary)
}

fn progress_bar(show: bool, steps: u64) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(steps);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} steps ({per_sec}, eta {eta}) {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar
}

const ENERGY_HEADER: &str = "time_s,kinetic_translational_j,kinetic_rotational_j,beam_elastic_j,contact_elastic_j,\
plate_contact_elastic_j,plate_work_j,external_work_j,contact_damping_dissipated_j,plate_damping_dissipated_j,friction_dissipated_j,\
background_damping_dissipated_j,breakage_dissipated_j,balance_j";

fn write_energy_row(w: &mut impl Write, e: &Energies) -> std::io::Result<()> {
    writeln!(
        w,
        "{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e}",
        e.time_s,
        e.kinetic_translational_j,
        e.kinetic_rotational_j,
        e.beam_elastic_j,
        e.contact_elastic_j,
        e.plate_contact_elastic_j,
        e.plate_work_j,
        e.external_work_j,
        e.contact_damping_dissipated_j,
        e.plate_damping_dissipated_j,
        e.friction_dissipated_j,
        e.background_damping_dissipated_j,
        e.breakage_dissipated_j,
        e.balance_j()
    )
}

fn write_json(path: &Path, value: &impl serde::Serialize) -> std::io::Result<()> {
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, serde_json::to_string_pretty(value).expect("serialisable summary"))?;
    std::fs::rename(tmp, path)
}

fn write_final_state(path: &Path, sim: &Simulation) -> std::io::Result<()> {
    let tmp = path.with_extension("csv.tmp");
    let mut w = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
    writeln!(
        w,
        "particle,radius_m,mass_kg,x_m,y_m,z_m,vx_m_per_s,vy_m_per_s,vz_m_per_s,wx_rad_per_s,wy_rad_per_s,wz_rad_per_s,qw,qx,qy,qz"
    )?;
    let p = &sim.particles;
    for i in 0..p.len() {
        let (x, v, w_, q) = (p.pos[i], p.vel[i], p.angvel[i], p.quat[i]);
        writeln!(
            w,
            "{i},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e}",
            p.radius[i], p.mass[i], x.x, x.y, x.z, v.x, v.y, v.z, w_.x, w_.y, w_.z, q.w, q.i, q.j, q.k
        )?;
    }
    w.flush()?;
    drop(w);
    std::fs::rename(tmp, path)
}
