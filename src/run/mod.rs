//! Runs one scene to its end condition through the streaming pipeline, and replays a recording
//! through the same stages.
//!
//! The simulation loop publishes through [`SimulationTap`] into a [`Publisher`]; the stages that
//! listen are built by [`stages`], the one place that turns an [`OutputSelection`] and an output
//! folder into recorders (and, at merge time, the analysis stages), for `impact` and `replay`
//! alike. Layout of an output folder:
//!
//! ```text
//! DIR/summary.json          the run's summary (this module), units in every key
//! DIR/run.mcap              the canonical recording (record::mcap), replayable
//! DIR/tables/*.parquet      tidy tables (record::parquet), one glob reads a sweep
//! DIR/run.rrd               the Rerun viewer's recording (record::rerun)
//! DIR/final_particles.csv   the final particle state (output.final_state)
//! DIR/run.status.json       written first and replaced last: running → finished / interrupted /
//!                           failed (see [`RunStatus`]); a run killed outright leaves `running`
//! DIR/checkpoint.bin        the last checkpoint (output.checkpoint_interval_s, and on SIGINT), from
//!                           which `sonofrag resume DIR` continues bit for bit ([`checkpoint`]);
//!                           removed when the run finishes
//! DIR/checkpoint/journal.mcap  the messages of a checkpointed run that records no MCAP
//! ```
//!
//! Crash safety: every file is written under `<name>.tmp` and renamed when complete (the MCAP
//! `.tmp` of a killed run stays readable: `sonofrag replay --partial`), and a folder that holds
//! any output of an earlier run is refused unless `force` (`--force`) is given, which first
//! removes those outputs (and only those names).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use crate::bus::message::PROGRAM_VERSION;
use crate::bus::runner::DEFAULT_CAPACITY;
use crate::bus::{Message, Publisher, RunStart, SimulationTap, Stage};
use crate::engine::energy::Energies;
use crate::engine::simulation::{NonFinite, PlateRecord, Simulation};
use crate::record::mcap::{McapOptions, McapRecorder};
use crate::record::parquet::ParquetRecorder;
use crate::record::{RecordError, Viewer};
use crate::scene::{BuiltScene, Output, Recorder, Scene};

pub mod checkpoint;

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
    /// Stopped by SIGINT/SIGTERM (Ctrl-C): the loop ended after the current step and every
    /// recorder closed its files.
    Interrupted,
    /// The energy balance's relative error passed `end.max_balance_relative_error`: the run is
    /// unstable or under-resolved, and ends `failed`.
    BalanceExceeded,
}

impl EndReason {
    /// The snake_case name (`RunEnd.reason`, `summary.json`).
    pub fn name(self) -> &'static str {
        match self {
            EndReason::TimeReached => "time_reached",
            EndReason::Quiet => "quiet",
            EndReason::MaxTimeReached => "max_time_reached",
            EndReason::Interrupted => "interrupted",
            EndReason::BalanceExceeded => "balance_exceeded",
        }
    }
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
    /// Publishing cadences used, in steps (0 = off).
    pub frame_interval_steps: u64,
    pub energy_interval_steps: u64,
    pub target_interval_steps: u64,
    /// Messages published, by kind.
    pub messages: BTreeMap<String, u64>,
    /// Wall time the simulation spent blocked on full stage channels (backpressure) \[s].
    pub backpressure_wait_s: f64,
    /// Wall time of the step loop alone, publishing included \[s].
    pub loop_wall_s: f64,
    /// Wall time from the end of the loop until every stage had finished its files \[s].
    pub stage_drain_s: f64,
    /// Files the stages wrote (final names).
    pub files: Vec<PathBuf>,
    /// Stages that failed ("stage: fault"); their files may be incomplete.
    pub stage_faults: Vec<String>,
}

/// Which stages listen to a run or a replay, and how.
#[derive(Clone, Debug)]
pub struct OutputSelection {
    /// `run.mcap` (ignored by `replay`, which never rewrites its own input).
    pub mcap: bool,
    /// `tables/*.parquet`.
    pub parquet: bool,
    /// `run.rrd` (needs the `rerun` cargo feature).
    pub rerun: bool,
    /// A live viewer besides `run.rrd`.
    pub viewer: Viewer,
    pub mcap_options: McapOptions,
    /// The analysis stages and their options (`None`: off). A replay takes the options recorded
    /// with the run's scene, so that it reproduces the live tables.
    pub analysis: Option<crate::analysis::AnalysisOptions>,
}

impl Default for OutputSelection {
    /// Every recorder, no viewer.
    fn default() -> Self {
        Self::from_output(&Output::default(), &crate::analysis::AnalysisOptions::default())
    }
}

impl OutputSelection {
    /// The stages a scene's `[output]` asks for, with its `[analysis]` options.
    pub fn from_scene(scene: &Scene) -> Self {
        Self::from_output(&scene.output, &scene.analysis)
    }

    fn from_output(output: &Output, analysis: &crate::analysis::AnalysisOptions) -> Self {
        Self {
            analysis: output.records(Recorder::Analysis).then(|| analysis.clone()),
            mcap: output.records(Recorder::Mcap),
            parquet: output.records(Recorder::Parquet),
            rerun: output.records(Recorder::Rerun),
            viewer: Viewer::None,
            mcap_options: McapOptions::default(),
        }
    }

    /// Nothing: the bare simulation (benchmarks).
    pub fn none() -> Self {
        Self { mcap: false, parquet: false, rerun: false, analysis: None, ..Self::default() }
    }
}

/// The MCAP recording in an output folder.
pub fn mcap_path(out_dir: &Path) -> PathBuf {
    out_dir.join("run.mcap")
}

/// The folder of the Parquet tables (and, once merged, the analysis tables) in an output folder.
pub fn tables_dir(out_dir: &Path) -> PathBuf {
    out_dir.join("tables")
}

/// The Rerun recording in an output folder.
pub fn rrd_path(out_dir: &Path) -> PathBuf {
    out_dir.join("run.rrd")
}

/// The stages of a run or a replay writing into `out_dir`, in a fixed order (recorders first).
/// Used by both [`run`] and [`replay`], so that the two feed the same stages.
pub fn stages(selection: &OutputSelection, out_dir: &Path) -> Result<Vec<Box<dyn Stage>>, RunError> {
    std::fs::create_dir_all(out_dir)?;
    let mut stages: Vec<Box<dyn Stage>> = Vec::new();
    if selection.mcap {
        stages.push(Box::new(McapRecorder::create(mcap_path(out_dir), selection.mcap_options)?));
    }
    if selection.parquet {
        stages.push(Box::new(ParquetRecorder::create(tables_dir(out_dir))?));
    }
    if selection.rerun {
        stages.push(rerun_stage(&rrd_path(out_dir), &selection.viewer)?);
    }
    // The analysis stages write into the same table folder, so that one glob reads a run and
    // tests/replay.rs compares their tables between a live run and its replay, byte for byte.
    if let Some(options) = &selection.analysis {
        let tables = tables_dir(out_dir);
        std::fs::create_dir_all(&tables)?;
        stages
            .extend(crate::analysis::stages::standard(&tables, options).map_err(|e| RunError::Config(e.to_string()))?);
    }
    Ok(stages)
}

#[cfg(feature = "rerun")]
fn rerun_stage(path: &Path, viewer: &Viewer) -> Result<Box<dyn Stage>, RunError> {
    Ok(Box::new(crate::record::rerun::RerunRecorder::create(path, viewer)?))
}

#[cfg(not(feature = "rerun"))]
fn rerun_stage(_path: &Path, _viewer: &Viewer) -> Result<Box<dyn Stage>, RunError> {
    Err(no_rerun_support())
}

#[cfg(not(feature = "rerun"))]
fn no_rerun_support() -> RunError {
    RunError::Config(
        "output.recorders: \"rerun\" asks for run.rrd, but this build has no Rerun support (built without the \
         `rerun` cargo feature); pass --no-rerun or drop it from output.recorders"
            .into(),
    )
}

/// Options of a run that are not physics.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Where to write the outputs; nothing is written when `None`.
    pub out_dir: Option<PathBuf>,
    /// Show a progress bar on stderr.
    pub progress: bool,
    /// The stages; `None` takes the scene's `[output]` choice.
    pub outputs: Option<OutputSelection>,
    /// The scene file's text, recorded in `RunStart` (default: the parsed scene written back).
    pub scene_toml: Option<String>,
    /// Set to stop the run gracefully after the current step (the CLI's SIGINT/SIGTERM handler).
    pub interrupt: Option<Arc<AtomicBool>>,
    /// Replace the outputs of an earlier run in `out_dir` (`--force`); without it such a folder is
    /// refused, so that nothing a finished run wrote is overwritten.
    pub force: bool,
}

/// The marker of a run's state in its output folder.
pub const STATUS_FILE: &str = "run.status.json";

/// The names a run or a replay writes in its output folder (and their `.tmp` while writing):
/// what [`claim_out_dir`] looks for, and what `force` removes. Nothing else is ever removed.
const OUTPUT_NAMES: [&str; 7] = [
    STATUS_FILE,
    "summary.json",
    "run.mcap",
    "run.rrd",
    "final_particles.csv",
    checkpoint::FILE,
    "run.mcap.resume.tmp",
];

/// The files a run writes in `dir`, each with its `.tmp` (whether they exist or not): the
/// [`OUTPUT_NAMES`], the tables in `tables/` and the private journal in `checkpoint/`. The two
/// folders are the user's too: only these files in them are ours.
fn output_paths(dir: &Path) -> Vec<PathBuf> {
    let tables = tables_dir(dir);
    let journal = dir.join(checkpoint::JOURNAL_DIR).join("journal.mcap");
    let finals = OUTPUT_NAMES
        .iter()
        .map(|n| dir.join(n))
        .chain(crate::record::parquet::TABLES.iter().map(|t| tables.join(format!("{}.parquet", t.name))))
        .chain(crate::analysis::tables::TABLES.iter().map(|t| tables.join(format!("{}.parquet", t.name))))
        .chain([journal.clone(), PathBuf::from(format!("{}.resume.tmp", journal.display()))]);
    finals.flat_map(|p| [crate::record::temporary_path(&p), p]).collect()
}

/// The output folders inside a run folder, removed by `force` once they hold nothing else.
fn output_subdirs(dir: &Path) -> [PathBuf; 2] {
    [tables_dir(dir), dir.join(checkpoint::JOURNAL_DIR)]
}

/// The outputs of a run that are in `dir` now.
fn existing_outputs(dir: &Path) -> Vec<PathBuf> {
    output_paths(dir).into_iter().filter(|p| p.symlink_metadata().is_ok()).collect()
}

/// The state of a run, in `run.status.json`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RunState {
    /// Started and not ended: while the run is alive, or for good when it was killed (SIGKILL,
    /// power loss); its files are then the `.tmp` names listed in `incomplete`.
    Running,
    /// Reached its end condition; every file is complete.
    Finished,
    /// Stopped by SIGINT/SIGTERM after a step; every file is complete up to that step.
    Interrupted,
    /// Stopped by an error (non-finite state, a failed stage); `error` says which.
    Failed,
}

/// `run.status.json`: written (atomically) before the first step and replaced when the run ends.
/// A later checkpoint/resume adds its own keys beside these (the reader ignores unknown keys).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct RunStatus {
    /// `sonofrag-run-status-v1`.
    pub format: String,
    pub state: RunState,
    pub scene: String,
    pub seed: u64,
    pub program_version: String,
    /// The process that ran it.
    pub pid: u32,
    /// Wall-clock start and last update, seconds since the Unix epoch.
    pub started_unix_s: f64,
    pub updated_unix_s: f64,
    /// Steps done (at the end).
    pub steps: Option<u64>,
    /// `RunEnd.reason` (at the end).
    pub end_reason: Option<String>,
    pub error: Option<String>,
    /// While running: what is not complete yet and where its partial data are.
    pub incomplete: Vec<String>,
    /// At the end: the complete files, relative to the folder.
    pub files: Vec<PathBuf>,
}

fn unix_s() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}

impl RunStatus {
    fn running(scene: &Scene, selection: &OutputSelection) -> Self {
        let mut incomplete = Vec::new();
        if selection.mcap {
            incomplete.push(
                "run.mcap: being written as run.mcap.tmp; if this run was killed, `sonofrag replay --partial \
                 run.mcap.tmp --out NEW` recovers its readable prefix"
                    .to_string(),
            );
        }
        if selection.parquet || selection.analysis.is_some() {
            incomplete.push("tables/*.parquet: being written as tables/*.parquet.tmp".into());
        }
        if selection.rerun {
            incomplete.push("run.rrd: being written as run.rrd.tmp".into());
        }
        incomplete.push("summary.json, final_particles.csv: written when the run ends".into());
        let now = unix_s();
        Self {
            format: "sonofrag-run-status-v1".into(),
            state: RunState::Running,
            scene: scene.name.clone(),
            seed: scene.seed,
            program_version: PROGRAM_VERSION.into(),
            pid: std::process::id(),
            started_unix_s: now,
            updated_unix_s: now,
            steps: None,
            end_reason: None,
            error: None,
            incomplete,
            files: Vec::new(),
        }
    }

    /// The same run, ended in `state`.
    fn ended(
        &self,
        state: RunState,
        steps: u64,
        end_reason: &str,
        error: Option<String>,
        files: &[PathBuf],
        dir: &Path,
    ) -> Self {
        Self {
            state,
            updated_unix_s: unix_s(),
            steps: Some(steps),
            end_reason: Some(end_reason.into()),
            error,
            incomplete: Vec::new(),
            files: files.iter().map(|f| f.strip_prefix(dir).unwrap_or(f).to_path_buf()).collect(),
            ..self.clone()
        }
    }

    /// The same run, stopped by `error` before it could end normally (a failed start, an error
    /// while writing, a second interrupt that exits at once): the files that are in `dir` now,
    /// complete or not, so that the status matches the folder.
    fn stopped(&self, dir: &Path, error: &str) -> Self {
        let mut files = Vec::new();
        let mut incomplete = Vec::new();
        for p in existing_outputs(dir) {
            let rel = p.strip_prefix(dir).unwrap_or(&p).to_path_buf();
            let name = rel.to_string_lossy().into_owned();
            if name == STATUS_FILE || name.ends_with(".json.tmp") {
                continue;
            }
            if name.ends_with(".mcap.tmp") {
                incomplete.push(format!(
                    "{name}: not closed; `sonofrag replay --partial {name} --out NEW` recovers its readable prefix"
                ));
            } else if name.ends_with(".resume.tmp") {
                incomplete.push(format!("{name}: the recording up to the checkpoint; `sonofrag resume` reads it"));
            } else if name.ends_with(".tmp") {
                incomplete.push(format!("{name}: not closed (not readable; a replay or a resume writes it again)"));
            } else {
                files.push(rel);
            }
        }
        let resume = if checkpoint::path(dir).is_file() {
            format!("; `sonofrag resume {}` continues it from its checkpoint", dir.display())
        } else {
            String::new()
        };
        Self {
            state: RunState::Failed,
            updated_unix_s: unix_s(),
            error: Some(format!("{error}{resume}")),
            incomplete,
            files,
            ..self.clone()
        }
    }

    /// The process of this run if it is alive and is not this one: another process writing the
    /// folder would corrupt it. A killed run's pid may have been reused, so the process must run
    /// `sonofrag` and be older than this status.
    fn live_process(&self) -> Option<u32> {
        if self.state != RunState::Running || self.pid == std::process::id() {
            return None;
        }
        let cmdline = std::fs::read(format!("/proc/{}/cmdline", self.pid)).ok()?;
        if !String::from_utf8_lossy(&cmdline).contains("sonofrag") {
            return None;
        }
        match process_start_unix_s(self.pid) {
            Some(t) if t > self.started_unix_s + 2.0 => None,
            _ => Some(self.pid),
        }
    }

    /// Reads `dir/run.status.json`.
    pub fn read(dir: &Path) -> Option<Self> {
        serde_json::from_str(&std::fs::read_to_string(dir.join(STATUS_FILE)).ok()?).ok()
    }

    fn write(&self, dir: &Path) -> std::io::Result<()> {
        write_json(&dir.join(STATUS_FILE), self)
    }
}

/// When process `pid` started, seconds since the Unix epoch (Linux: `/proc`; clock ticks are
/// USER_HZ = 100 there). `None` where it cannot be told.
fn process_start_unix_s(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) may hold spaces; the fields after it are plain numbers.
    let after_name = &stat[stat.rfind(')')? + 1..];
    let ticks: f64 = after_name.split_whitespace().nth(19)?.parse().ok()?;
    let boot: f64 = std::fs::read_to_string("/proc/stat")
        .ok()?
        .lines()
        .find_map(|l| l.strip_prefix("btime "))?
        .trim()
        .parse()
        .ok()?;
    Some(boot + ticks / 100.0)
}

/// Run folders whose status this process wrote as `running` and has not ended yet. A status is
/// only written while this lock is held, so a second interrupt ([`abandon_running`]) and the
/// run's own end never write one folder's status at once.
static RUNNING: std::sync::Mutex<Vec<(PathBuf, RunStatus)>> = std::sync::Mutex::new(Vec::new());

fn running_runs() -> std::sync::MutexGuard<'static, Vec<(PathBuf, RunStatus)>> {
    RUNNING.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Writes the `running` status of a run starting in `dir`.
fn begin_status(dir: &Path, status: &RunStatus) -> Result<(), RunError> {
    let mut running = running_runs();
    status
        .write(dir)
        .map_err(|e| RunError::Config(format!("--out {}: cannot write {STATUS_FILE}: {e}", dir.display())))?;
    running.retain(|(d, _)| d != dir);
    running.push((dir.to_path_buf(), status.clone()));
    Ok(())
}

/// Replaces the `running` status of `dir` by `end(status)`; nothing when this process has no
/// running status there (never started, already ended or abandoned).
fn end_status(dir: &Path, end: impl FnOnce(&RunStatus) -> RunStatus) {
    let mut running = running_runs();
    let Some(k) = running.iter().position(|(d, _)| d == dir) else { return };
    let (_, status) = running.remove(k);
    if let Err(e) = end(&status).write(dir) {
        eprintln!("warning: {}: {e}", dir.join(STATUS_FILE).display());
    }
}

/// An error after a run's status said `running` ends it as `failed`, with the error, so that
/// the folder does not look like a killed run (or, to `resume` and `--force`, a live one).
fn settle_status<T>(dir: Option<&Path>, result: Result<T, RunError>) -> Result<T, RunError> {
    if let (Some(dir), Err(e)) = (dir, &result) {
        end_status(dir, |s| s.stopped(dir, &e.to_string()));
    }
    result
}

/// For a process about to exit at once (a second SIGINT/SIGTERM): the status of every run still
/// running here becomes `failed` with `why` and the files as they are (the caller exits right
/// after); those runs are forgotten, so their own end writes no status after this.
pub fn abandon_running(why: &str) {
    let mut running = running_runs();
    for (dir, status) in running.drain(..) {
        // The stages may still be closing files: look again until two looks agree.
        let mut written: Option<RunStatus> = None;
        for _ in 0..5 {
            let mut now = status.stopped(&dir, why);
            now.incomplete.push("any other *.tmp: still being written when the process exited".into());
            if written.as_ref().is_some_and(|w| w.files == now.files && w.incomplete == now.incomplete) {
                break;
            }
            if let Err(e) = now.write(&dir) {
                eprintln!("warning: {}: {e}", dir.join(STATUS_FILE).display());
                break;
            }
            written = Some(now);
        }
    }
}

/// Makes `dir` ready for a run's or a replay's outputs: refuses a path that cannot be a folder,
/// a folder whose run is alive (even with `force`: two writers corrupt it), and a folder that
/// holds outputs of an earlier run ([`output_paths`]) unless `force`, which removes exactly those
/// (and `tables/`, `checkpoint/` if nothing else is left in them). Other files are left alone.
pub fn claim_out_dir(dir: &Path, force: bool) -> Result<(), RunError> {
    let shown = dir.display();
    let status = RunStatus::read(dir);
    if let Some(pid) = status.as_ref().and_then(RunStatus::live_process) {
        return Err(RunError::Config(format!(
            "--out {shown}: its run is still running (process {pid}); a second run would corrupt its files, so \
             even --force does not replace it: stop it first (Ctrl-C leaves a checkpoint for `sonofrag resume \
             {shown}`), or choose another folder"
        )));
    }
    let found = existing_outputs(dir);
    if found.is_empty() {
        return crate::output::prepare_dir("--out", dir).map_err(RunError::Config);
    }
    if !force {
        let what = match &status {
            Some(s) => match s.state {
                RunState::Finished => "a finished run".to_string(),
                RunState::Interrupted => "an interrupted run".to_string(),
                RunState::Failed => {
                    format!("a failed run ({})", s.error.as_deref().unwrap_or("no error recorded"))
                }
                RunState::Running => "a run that is still running or was killed (its .tmp files may hold data: \
                                      `sonofrag replay --partial`)"
                    .to_string(),
            },
            None => "the outputs of an earlier run".to_string(),
        };
        // An unfinished run with a checkpoint is usually meant to be continued, not replaced.
        let resume =
            if status.as_ref().is_some_and(|s| s.state != RunState::Finished) && checkpoint::path(dir).is_file() {
                format!("`sonofrag resume {shown}` continues it from its checkpoint; or ")
            } else {
                String::new()
            };
        // The files of tables/ and checkpoint/ as one entry each: the list stays readable.
        let mut names: Vec<String> = Vec::new();
        for p in &found {
            let sub = output_subdirs(dir).into_iter().find(|d| p.starts_with(d));
            let name = match sub {
                Some(d) => format!("{}/ ({} files)", d.display(), found.iter().filter(|q| q.starts_with(&d)).count()),
                None => p.display().to_string(),
            };
            if !names.contains(&name) {
                names.push(name);
            }
        }
        return Err(RunError::Config(format!(
            "--out {shown}: the folder holds {what} ({}); nothing a run wrote is overwritten: {resume}choose \
             another folder, or pass --force to replace those outputs",
            names.join(", ")
        )));
    }
    for p in found {
        let r = if p.is_dir() { std::fs::remove_dir_all(&p) } else { std::fs::remove_file(&p) };
        r.map_err(|e| RunError::Config(format!("--force: could not remove {}: {e}", p.display())))?;
    }
    for d in output_subdirs(dir) {
        // Fails, as meant, while the folder holds files that are not ours.
        let _ = std::fs::remove_dir(d);
    }
    crate::output::prepare_dir("--out", dir).map_err(RunError::Config)
}

#[derive(Debug)]
pub enum RunError {
    Scene(crate::scene::SceneErrors),
    NonFinite(NonFinite),
    Io(std::io::Error),
    Record(RecordError),
    Config(String),
    /// The energy balance left `end.max_balance_relative_error`; the outputs were written and
    /// the status says `failed`.
    BalanceExceeded(String),
}

impl std::fmt::Display for RunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RunError::Scene(e) => write!(f, "{e}"),
            RunError::NonFinite(e) => write!(f, "the run stopped: {e}"),
            RunError::Io(e) => write!(f, "could not write the outputs: {e}"),
            RunError::Record(e) => write!(f, "recorder: {e}"),
            RunError::Config(e) => write!(f, "{e}"),
            RunError::BalanceExceeded(e) => write!(f, "the run failed: {e}"),
        }
    }
}

impl From<RecordError> for RunError {
    fn from(e: RecordError) -> Self {
        RunError::Record(e)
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

/// Whether the balance error from `start` to `now` is within `bound` (a NaN error is not).
fn balance_within(start: &Energies, now: &Energies, bound: f64) -> bool {
    balance_error(start, now).abs() <= bound
}

/// Why a run's balance failed, for the status and the error.
fn balance_message(start: &Energies, now: &Energies, bound: f64, time_s: f64) -> String {
    format!(
        "the energy balance's relative error reached {:.3e} at t = {:.3e} s, beyond end.max_balance_relative_error = {} \
         (the time step is too large for the scene's stiffness or damping, or the scene is unstable)",
        balance_error(start, now),
        time_s,
        crate::scene::fmt_number(bound)
    )
}

/// Runs a scene to its end condition, publishing to the stages of `options.outputs` (or the
/// scene's `[output]`). A run stopped by a non-finite value still ends its recording (`RunEnd`
/// reason `non_finite`) and closes every file before the error is returned.
pub fn run(scene: &Scene, options: &RunOptions) -> Result<RunSummary, RunError> {
    let BuiltScene { physics, particles, beams, loads, critical_time_step_s, specimen_hash, file_order } =
        crate::scene::build(scene).map_err(RunError::Scene)?;
    let wall = Instant::now();
    let mut sim = Simulation::new(physics, particles, beams, loads);
    sim.file_order = file_order;
    let dt = physics.time_step_s;
    let tap = tap_of(scene, dt);
    let run_start = run_start(scene, options, dt, specimen_hash)?;
    let dir = options.out_dir.as_deref();
    let selection = options.outputs.clone().unwrap_or_else(|| OutputSelection::from_scene(scene));
    if let Some(dir) = dir {
        // Whatever can fail before the first step is checked before anything is written.
        check_selection(&selection)?;
        claim_out_dir(dir, options.force)?;
        // The marker goes first, so that a run killed at any later point says so.
        begin_status(dir, &RunStatus::running(scene, &selection))?;
    }
    let started = || {
        let mut journal = None;
        let stages = match dir {
            Some(dir) => {
                let mut stages = stages(&selection, dir)?;
                if scene.output.checkpoint_interval_s > 0.0 {
                    let (j, private) = journal_stage(&selection, dir, &mut stages)?;
                    journal = Some(JournalInfo { path: j, private, stages: checkpoint::Stages::of(&selection) });
                }
                stages
            }
            None => Vec::new(),
        };
        let mut publisher = Publisher::new(stages, DEFAULT_CAPACITY)?;
        let energies_start = sim.energies();
        tap.start(&mut publisher, run_start, &mut sim);
        let resume_from = LoopState { broken: 0, last_break_s: None, energies_start, wall_before_s: 0.0 };
        drive(scene, options, sim, publisher, tap, journal, resume_from, critical_time_step_s, wall)
    };
    settle_status(dir, started())
}

/// What can be checked of a selection before a run or a replay writes anything, so that a
/// failed start leaves no folder behind that looks like a killed run.
fn check_selection(selection: &OutputSelection) -> Result<(), RunError> {
    if selection.rerun {
        rerun_viewer_available(&selection.viewer)?;
    }
    Ok(())
}

/// `--spawn` starts `rerun` from PATH unless a viewer already listens on its port (what
/// `rerun::spawn` does): fail here, before any file exists, if neither holds.
#[cfg(feature = "rerun")]
fn rerun_viewer_available(viewer: &Viewer) -> Result<(), RunError> {
    if *viewer != Viewer::Spawn {
        return Ok(());
    }
    let opts = rerun::SpawnOptions::default();
    let addr = opts.connect_addr();
    if std::net::TcpStream::connect_timeout(&addr, std::time::Duration::from_secs(1)).is_ok() {
        return Ok(());
    }
    let exe = opts.executable_path();
    if executable_on_path(&exe) {
        return Ok(());
    }
    Err(RunError::Config(format!(
        "--spawn: no Rerun viewer to start: `{exe}` is not on PATH ({}) and nothing listens at {addr}; install it \
         (pip install rerun-sdk==0.36.3), or start a viewer and pass --connect, or leave out --spawn",
        std::env::var("PATH").unwrap_or_default()
    )))
}

#[cfg(not(feature = "rerun"))]
fn rerun_viewer_available(_viewer: &Viewer) -> Result<(), RunError> {
    Err(no_rerun_support())
}

/// Whether `exe` names an executable file, as a path or found in PATH.
#[cfg(feature = "rerun")]
fn executable_on_path(exe: &str) -> bool {
    let runnable = |p: &Path| {
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            p.metadata().is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
        }
        #[cfg(not(unix))]
        {
            p.is_file()
        }
    };
    if exe.contains(std::path::MAIN_SEPARATOR) {
        return runnable(Path::new(exe));
    }
    std::env::var_os("PATH").is_some_and(|path| std::env::split_paths(&path).any(|d| runnable(&d.join(exe))))
}

/// Where a checkpointed run keeps its messages: `run.mcap` when it records one, else a private
/// `checkpoint/journal.mcap` added to `stages` (first, like the MCAP recorder).
fn journal_stage(
    selection: &OutputSelection,
    dir: &Path,
    stages: &mut Vec<Box<dyn Stage>>,
) -> Result<(PathBuf, bool), RunError> {
    if selection.mcap {
        return Ok((PathBuf::from("run.mcap"), false));
    }
    let rel = Path::new(checkpoint::JOURNAL_DIR).join("journal.mcap");
    stages.insert(0, Box::new(McapRecorder::create(dir.join(&rel), selection.mcap_options)?));
    Ok((rel, true))
}

/// The tap of a scene: which messages are published how often.
fn tap_of(scene: &Scene, dt: f64) -> SimulationTap {
    let cadence = scene.output.cadence(dt);
    SimulationTap {
        frame_interval_steps: cadence.frame_interval_steps,
        energy_interval_steps: cadence.energy_interval_steps,
        target_interval_steps: cadence.target_interval_steps,
    }
}

/// What the run loop carries from step to step besides the engine (saved in a checkpoint).
struct LoopState {
    broken: usize,
    last_break_s: Option<f64>,
    energies_start: Energies,
    /// Wall time of earlier attempts of this run (before a resume) \[s].
    wall_before_s: f64,
}

impl checkpoint::Stages {
    /// The stages of `selection`, as a checkpoint records them (a live viewer is not resumed).
    fn of(selection: &OutputSelection) -> Self {
        Self {
            mcap: selection.mcap,
            parquet: selection.parquet,
            rerun: selection.rerun,
            analysis: selection.analysis.clone(),
        }
    }

    /// The selection that rebuilds these stages.
    fn selection(&self) -> OutputSelection {
        OutputSelection {
            mcap: self.mcap,
            parquet: self.parquet,
            rerun: self.rerun,
            viewer: Viewer::None,
            mcap_options: McapOptions::default(),
            analysis: self.analysis.clone(),
        }
    }
}

/// The journal of a checkpointed run and the stages it fed.
struct JournalInfo {
    /// Relative to the output folder.
    path: PathBuf,
    private: bool,
    stages: checkpoint::Stages,
}

/// Continues a run that was killed or interrupted in `dir` from its last checkpoint: the scene
/// and the engine state come from `checkpoint.bin`, the stages are rebuilt and fed the
/// recording's messages up to the checkpoint, then the run goes on to its end. The result is the
/// same, bit for bit, as that of a run never stopped (tests/checkpoint.rs).
pub fn resume(dir: &Path, options: &RunOptions) -> Result<RunSummary, RunError> {
    let wall = Instant::now();
    let fail = |what: String| RunError::Config(format!("resume {}: {what}", dir.display()));
    let Some(old_status) = RunStatus::read(dir) else {
        return Err(fail(format!("no readable {STATUS_FILE}: not the output folder of a run")));
    };
    if old_status.state == RunState::Finished {
        return Err(fail("the run has finished; there is nothing to resume".into()));
    }
    // Two processes writing one folder would corrupt it: refuse while the run's process lives.
    if let Some(pid) = old_status.live_process() {
        return Err(fail(format!("its process {pid} is still running; stop it first (Ctrl-C leaves a checkpoint)")));
    }
    let ckpt = checkpoint::read(dir).map_err(|e| fail(e.to_string()))?.ok_or_else(|| {
        fail(format!(
            "no {} (the run stopped before its first checkpoint, or ran with output.checkpoint_interval_s = 0): \
             start it again with `sonofrag impact --scene SCENE --out {} --force`",
            checkpoint::FILE,
            dir.display()
        ))
    })?;
    let h = ckpt.header;
    let mut scene =
        Scene::from_toml(&h.scene_toml, &checkpoint::path(dir).display().to_string()).map_err(RunError::Scene)?;
    scene.base_dir = h.base_dir.clone();
    crate::scene::validate(&scene).map_err(RunError::Scene)?;
    let BuiltScene { physics, particles, beams, loads, critical_time_step_s, file_order, .. } =
        crate::scene::build(&scene).map_err(RunError::Scene)?;
    let mut sim = Simulation::new(physics, particles, beams, loads);
    sim.file_order = file_order;
    crate::engine::checkpoint::read_state(&mut sim, &mut &ckpt.engine_state[..])
        .map_err(|e| fail(format!("{}: {e}", checkpoint::FILE)))?;

    // The recorded messages up to the checkpoint. The source is moved aside first (a resume
    // killed before it has rewritten them leaves it there, and the next resume takes it again).
    let journal = dir.join(&h.journal);
    let aside = PathBuf::from(format!("{}.resume.tmp", journal.display()));
    if !aside.exists() {
        let partial = crate::record::temporary_path(&journal);
        let source = [partial, journal.clone()].into_iter().find(|p| p.is_file()).ok_or_else(|| {
            fail(format!(
                "neither {} nor its .tmp is there: the messages before the checkpoint are lost",
                journal.display()
            ))
        })?;
        std::fs::rename(&source, &aside)?;
    }
    let bytes = std::fs::read(&aside)?;
    let mut prefix = crate::record::replay::read_prefix(&bytes);
    drop(bytes);
    let needed = h.messages_published as usize;
    if prefix.len() < needed {
        return Err(fail(format!(
            "{} holds {} readable messages; the checkpoint needs the first {needed}",
            aside.display(),
            prefix.len()
        )));
    }
    prefix.truncate(needed);

    let selection = h.stages.selection();
    begin_status(dir, &RunStatus::running(&scene, &selection))?;
    let options =
        RunOptions { out_dir: Some(dir.to_path_buf()), scene_toml: h.run_start_scene_toml.clone(), ..options.clone() };
    let resumed = || {
        let mut stages = stages(&selection, dir)?;
        if h.journal_is_private {
            journal_stage(&selection, dir, &mut stages)?;
        }
        let mut publisher = Publisher::new(stages, DEFAULT_CAPACITY)?;
        for m in prefix {
            publisher.publish(m);
        }
        // Once the new recording holds the prefix, the old copy can go.
        publisher.sync().map_err(|e| fail(format!("a stage failed while the recording was fed again: {e}")))?;
        std::fs::remove_file(&aside)?;
        let tap = tap_of(&scene, physics.time_step_s);
        let journal =
            Some(JournalInfo { path: h.journal.clone(), private: h.journal_is_private, stages: h.stages.clone() });
        let state = LoopState {
            broken: h.broken_beams as usize,
            last_break_s: h.last_break_s,
            energies_start: h.energies_start,
            wall_before_s: h.wall_time_s,
        };
        drive(&scene, &options, sim, publisher, tap, journal, state, critical_time_step_s, wall)
    };
    settle_status(Some(dir), resumed())
}

/// The step loop and the end of a run, shared by [`run`] and [`resume`].
#[allow(clippy::too_many_arguments)]
fn drive(
    scene: &Scene,
    options: &RunOptions,
    mut sim: Simulation,
    mut publisher: Publisher,
    tap: SimulationTap,
    journal: Option<JournalInfo>,
    state: LoopState,
    critical_time_step_s: f64,
    wall: Instant,
) -> Result<RunSummary, RunError> {
    let dt = sim.physics.time_step_s;
    let cadence = scene.output.cadence(dt);
    // Ends the status marker, if any (a failure to write it is reported, not fatal to the run's
    // own result, which is already on disk).
    let finish_status = |state: RunState, steps: u64, reason: &str, error: Option<String>, files: &[PathBuf]| {
        if let Some(dir) = &options.out_dir {
            end_status(dir, |s| s.ended(state, steps, reason, error, files, dir));
        }
    };
    let LoopState { mut broken, mut last_break_s, energies_start, wall_before_s } = state;
    let checkpoint_steps = if journal.is_some() { scene.output.checkpoint_interval_steps(dt) } else { 0 };
    // The scene as run, written into every checkpoint (it does not change during the run).
    let scene_toml = match journal.as_ref().map(|_| toml::to_string(scene)) {
        Some(Err(e)) => {
            eprintln!("warning: no checkpoints: scene → TOML: {e}");
            None
        }
        other => other.and_then(Result::ok),
    };
    // Writes a checkpoint of the run as it stands after a whole loop iteration.
    let write_checkpoint = |publisher: &mut Publisher, sim: &Simulation, broken: usize, last_break_s: Option<f64>| {
        let (Some(dir), Some(j), Some(scene_toml)) = (&options.out_dir, &journal, &scene_toml) else { return };
        if let Err(e) = publisher.sync() {
            eprintln!("warning: no checkpoint at step {}: a stage failed ({e})", sim.step);
            return;
        }
        let header = checkpoint::Header {
            format: checkpoint::FORMAT.into(),
            program_version: PROGRAM_VERSION.into(),
            step: sim.step,
            time_s: sim.time_s,
            scene_toml: scene_toml.clone(),
            base_dir: std::path::absolute(&scene.base_dir).unwrap_or_else(|_| scene.base_dir.clone()),
            run_start_scene_toml: options.scene_toml.clone(),
            stages: j.stages.clone(),
            journal: j.path.clone(),
            journal_is_private: j.private,
            messages_published: publisher.published_total(),
            broken_beams: broken as u64,
            last_break_s,
            energies_start,
            wall_time_s: wall_before_s + wall.elapsed().as_secs_f64(),
        };
        if let Err(e) = checkpoint::write(dir, &header, sim) {
            eprintln!("warning: no checkpoint at step {}: {e}", sim.step);
        }
    };
    let end = &scene.end;
    let max_steps = (end.time_s.unwrap_or(end.max_time_s) / dt).round().max(1.0) as u64;
    let bar = crate::progress::step_bar(options.progress, max_steps, "");
    bar.set_position(sim.step);
    let loop_start = Instant::now();
    let first_step = sim.step;
    let reason = loop {
        if options.interrupt.as_ref().is_some_and(|f| f.load(Ordering::Relaxed)) {
            write_checkpoint(&mut publisher, &sim, broken, last_break_s);
            break EndReason::Interrupted;
        }
        if let Err(e) = sim.step() {
            bar.finish_and_clear();
            let end = publisher.run_end("non_finite", sim.step, sim.time_s, broken as u64);
            publisher.publish(Message::RunEnd(Arc::new(end)));
            let report = publisher.finish();
            for f in report.faults() {
                eprintln!("warning: stage {f}");
            }
            finish_status(RunState::Failed, sim.step, "non_finite", Some(e.to_string()), &[]);
            return Err(RunError::NonFinite(e));
        }
        let (n, sampled) = tap.after_step_sampled(&mut publisher, &mut sim);
        if n > 0 {
            broken += n;
            last_break_s = Some(sim.time_s);
        }
        if let Some(e) = sampled
            && !balance_within(&energies_start, &e, end.max_balance_relative_error)
        {
            break EndReason::BalanceExceeded;
        }
        if sim.step.is_multiple_of(100) {
            bar.set_position(sim.step);
            bar.set_message(format!(
                "t = {:.3} µs, {:.0} steps/s, {broken} beams broken, {:.2} s waited on stages",
                sim.time_s * 1e6,
                (sim.step - first_step) as f64 / loop_start.elapsed().as_secs_f64().max(1e-9),
                publisher.blocked().as_secs_f64()
            ));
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
        if checkpoint_steps > 0 && sim.step.is_multiple_of(checkpoint_steps) {
            write_checkpoint(&mut publisher, &sim, broken, last_break_s);
        }
    };
    bar.finish_and_clear();
    let loop_wall_s = loop_start.elapsed().as_secs_f64();
    tap.last(&mut publisher, &mut sim);
    let run_end = publisher.run_end(reason.name(), sim.step, sim.time_s, broken as u64);
    let backpressure_wait_s = run_end.backpressure_wait_s;
    publisher.publish(Message::RunEnd(Arc::new(run_end)));
    let drain = Instant::now();
    let report = publisher.finish();
    let stage_drain_s = drain.elapsed().as_secs_f64();
    // Every message published, `RunEnd` itself included (its own counts stop before it).
    let messages = report.published.iter().map(|(k, n)| (k.name().to_string(), *n)).collect();
    let private_journal = journal.as_ref().filter(|j| j.private).and_then(|j| j.path.parent().map(Path::to_path_buf));
    let mut files: Vec<PathBuf> = report
        .stages
        .iter()
        .filter_map(|s| s.output.as_ref().ok())
        .flat_map(|o| o.files.iter().cloned())
        .filter(|f| {
            !private_journal.as_ref().zip(options.out_dir.as_ref()).is_some_and(|(j, d)| f.starts_with(d.join(j)))
        })
        .collect();
    let energies_end = sim.energies();
    let mut summary = RunSummary {
        scene: scene.name.clone(),
        seed: scene.seed,
        program_version: PROGRAM_VERSION.into(),
        threads: rayon::current_num_threads(),
        particles: sim.particles.len(),
        beams: sim.beams.len(),
        steps: sim.step,
        time_step_s: dt,
        critical_time_step_s,
        simulated_time_s: sim.time_s,
        wall_time_s: wall_before_s + wall.elapsed().as_secs_f64(),
        end_reason: reason,
        energy_balance_relative_error: balance_error(&energies_start, &energies_end),
        energies_start,
        energies_end,
        plate: sim.plate,
        broken_beams: broken,
        last_break_s,
        sphere_contacts_end: sim.touching_pairs(),
        neighbor_list_builds: sim.neighbor_builds(),
        frame_interval_steps: cadence.frame_interval_steps,
        energy_interval_steps: cadence.energy_interval_steps,
        target_interval_steps: cadence.target_interval_steps,
        messages,
        backpressure_wait_s,
        loop_wall_s,
        stage_drain_s,
        files: Vec::new(),
        stage_faults: report.faults(),
    };
    if let Some(dir) = &options.out_dir {
        if scene.output.final_state {
            let path = dir.join("final_particles.csv");
            write_final_state(&path, &sim)?;
            files.push(path);
        }
        let path = dir.join("summary.json");
        files.push(path.clone());
        summary.files = files;
        write_json(&path, &summary)?;
        let balance_failed = reason == EndReason::BalanceExceeded
            || !balance_within(&energies_start, &energies_end, end.max_balance_relative_error);
        let state = if !summary.stage_faults.is_empty() || balance_failed {
            RunState::Failed
        } else if reason == EndReason::Interrupted {
            RunState::Interrupted
        } else {
            RunState::Finished
        };
        // A finished run needs its checkpoint no more; an interrupted or failed one keeps it.
        if state == RunState::Finished {
            let _ = std::fs::remove_file(checkpoint::path(dir));
            if let Some(j) = &private_journal {
                let _ = std::fs::remove_dir_all(dir.join(j));
            }
        }
        let mut errors = Vec::new();
        if !summary.stage_faults.is_empty() {
            errors.push(format!("stage faults: {}", summary.stage_faults.join("; ")));
        }
        if balance_failed {
            errors.push(balance_message(&energies_start, &energies_end, end.max_balance_relative_error, sim.time_s));
        }
        let error = (!errors.is_empty()).then(|| errors.join("; "));
        finish_status(state, sim.step, reason.name(), error, &summary.files);
    }
    if reason == EndReason::BalanceExceeded
        || !balance_within(&energies_start, &energies_end, end.max_balance_relative_error)
    {
        return Err(RunError::BalanceExceeded(balance_message(
            &energies_start,
            &energies_end,
            end.max_balance_relative_error,
            sim.time_s,
        )));
    }
    Ok(summary)
}

/// The `RunStart` message of a run: scene text, seeds, specimen hash, version, time step.
fn run_start(
    scene: &Scene,
    options: &RunOptions,
    time_step_s: f64,
    specimen_hash: Option<u64>,
) -> Result<RunStart, RunError> {
    let scene_toml = match &options.scene_toml {
        Some(t) => t.clone(),
        None => toml::to_string(scene).map_err(|e| RunError::Config(format!("scene → TOML: {e}")))?,
    };
    // Verified by `scene::build` when it read the specimen: no second read.
    let specimen_hash = specimen_hash.map(crate::specimen::file::hash_string);
    Ok(RunStart {
        scene_name: scene.name.clone(),
        scene_toml,
        seeds: BTreeMap::from([("scene".to_string(), scene.seed)]),
        specimen_hash,
        program_version: PROGRAM_VERSION.into(),
        time_step_s,
    })
}

/// What [`replay`] did.
#[derive(Debug)]
pub struct ReplaySummary {
    /// Messages fed to the stages.
    pub messages: u64,
    /// Files the stages wrote, plus the recovered recording if any.
    pub files: Vec<PathBuf>,
    /// The complete MCAP file rewritten from a partial one (`partial`).
    pub recovered: Option<PathBuf>,
    pub stage_faults: Vec<String>,
    /// `RunEnd.reason` of the recording, `None` when it has no `RunEnd` (a killed run).
    pub end_reason: Option<String>,
    /// Stages the recorded scene chose that the recording cannot feed, and why.
    pub notes: Vec<String>,
}

/// Feeds the recording `recording` into the stages of `selection` writing into `out_dir` (its
/// MCAP recorder excepted: a replay never rewrites its input), limited to those the recorded
/// scene's `output.recorders` chose unless `all_stages`, with the analysis options recorded in
/// that scene, so that a replay reproduces the live run's outputs. With `partial`, the recording
/// is the `.tmp` of a killed run: its readable prefix is first rewritten into `out_dir/run.mcap`
/// (`record::mcap::recover`), and that file is replayed. The recording is read through first
/// (`record::replay::check`): one the replay would fail on is refused before anything is written.
pub fn replay(
    recording: &Path,
    out_dir: &Path,
    selection: &OutputSelection,
    all_stages: bool,
    partial: bool,
    force: bool,
) -> Result<ReplaySummary, RunError> {
    if !recording.is_file() {
        return Err(RunError::Config(format!("{}: no such recording", recording.display())));
    }
    if same_file(recording.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new(".")), out_dir) {
        return Err(RunError::Config(format!(
            "--out {}: the recording's own folder; a replay writes its tables and run.rrd into another one",
            out_dir.display()
        )));
    }
    let contents = crate::record::replay::check(recording, partial).map_err(|e| RunError::Config(e.to_string()))?;
    let (selection, notes) = replay_selection(recording, &contents, selection, all_stages)?;
    check_selection(&selection)?;
    claim_out_dir(out_dir, force)?;
    let (source, recovered) = if partial {
        let fixed = mcap_path(out_dir);
        if same_file(recording, &fixed) {
            return Err(RunError::Config(format!(
                "--out {}: the recovered recording would overwrite its input {}",
                out_dir.display(),
                recording.display()
            )));
        }
        crate::record::mcap::recover(recording, &fixed)?;
        (fixed.clone(), Some(fixed))
    } else {
        (recording.to_path_buf(), None)
    };
    let stages = stages(&selection, out_dir)?;
    let report = crate::record::replay::replay(&source, stages, DEFAULT_CAPACITY).map_err(|(e, report)| {
        for f in report.faults() {
            eprintln!("warning: stage {f}");
        }
        let hint = if partial { "" } else { " (a killed run's .tmp file: add --partial)" };
        RunError::Config(format!("{}: {e}{hint}", recording.display()))
    })?;
    let mut files: Vec<PathBuf> =
        report.stages.iter().filter_map(|s| s.output.as_ref().ok()).flat_map(|o| o.files.iter().cloned()).collect();
    files.extend(recovered.iter().cloned());
    Ok(ReplaySummary {
        messages: report.published_total(),
        files,
        recovered,
        stage_faults: report.faults(),
        end_reason: contents.end_reason,
        notes,
    })
}

/// The stages of a replay: the user's `selection` (the flags), within those the recorded
/// scene's `output.recorders` chose unless `all_stages` (a viewer asked for keeps the Rerun
/// stage), with the scene's analysis options; the defaults when the recording has no scene.
fn replay_selection(
    recording: &Path,
    contents: &crate::record::replay::Contents,
    selection: &OutputSelection,
    all_stages: bool,
) -> Result<(OutputSelection, Vec<String>), RunError> {
    let mut selection = OutputSelection { mcap: false, ..selection.clone() };
    let mut notes = Vec::new();
    let Some(start) = &contents.run_start else { return Ok((selection, notes)) };
    let scene: Scene = toml::from_str(&start.scene_toml)
        .map_err(|e| RunError::Config(format!("{}: the recorded scene does not parse: {e}", recording.display())))?;
    let recorded = OutputSelection::from_scene(&scene);
    if !all_stages {
        selection.parquet &= recorded.parquet;
        selection.rerun &= recorded.rerun || selection.viewer != Viewer::None;
        if recorded.analysis.is_none() {
            selection.analysis = None;
        }
    }
    // A run made with `impact --no-analysis` and no frames or energy samples (an interval of 0
    // steps) cannot feed the analysis stages its scene lists: left out, and said; --all-stages
    // still runs them, and they fail naming --no-analysis.
    if !all_stages && selection.analysis.is_some() && (contents.frames == 0 || contents.energy_samples == 0) {
        selection.analysis = None;
        notes.push(format!(
            "the analysis stages are left out: they need frames and energy samples, and the recording holds {} \
             frames and {} energy samples",
            contents.frames, contents.energy_samples
        ));
    }
    if selection.analysis.is_some() {
        selection.analysis = Some(scene.analysis);
    }
    if !(selection.parquet || selection.rerun || selection.analysis.is_some()) {
        return Err(RunError::Config(format!(
            "{}: nothing to replay into: the recorded scene's output.recorders = {} and the --no-* flags leave no \
             stage (tables, run.rrd, analysis); --all-stages runs every one",
            recording.display(),
            serde_json::to_string(&scene.output.recorders).unwrap_or_default()
        )));
    }
    Ok((selection, notes))
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

/// Where each output went and how to open it, one line per kind of file.
pub fn open_hints(files: &[PathBuf]) -> String {
    let mut out = String::new();
    let mut tables_done = false;
    for f in files {
        let shown = f.display();
        let name = f.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        let line = if name.ends_with(".mcap") {
            format!(
                "  {shown}\n      python3 -c \"from mcap.reader import make_reader; r = make_reader(open('{shown}', 'rb')); \
                 print(r.get_summary().statistics)\"   (or: python3 tools/check_mcap.py {shown})"
            )
        } else if name.ends_with(".parquet") {
            if tables_done {
                continue;
            }
            tables_done = true;
            let dir = f.parent().unwrap_or(Path::new(".")).display();
            format!(
                "  {dir}/*.parquet\n      duckdb -c \"SELECT time_s, kinetic_translational_j, beam_elastic_j FROM \
                 '{dir}/energies.parquet' LIMIT 5\""
            )
        } else if name.ends_with(".rrd") {
            format!("  {shown}\n      rerun {shown}   (pip install rerun-sdk==0.36.3)")
        } else {
            format!("  {shown}")
        };
        out.push_str(&line);
        out.push('\n');
    }
    out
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
    for f in 0..p.len() {
        // Rows in the specimen file's order (`engine::layout`).
        let i = sim.file_order.as_ref().map_or(f, |o| o.particle_engine[f] as usize);
        let (x, v, w_, q) = (p.pos[i], p.vel[i], p.angvel[i], p.quat[i]);
        writeln!(
            w,
            "{f},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e}",
            p.radius[i], p.mass[i], x.x, x.y, x.z, v.x, v.y, v.z, w_.x, w_.y, w_.z, q.w, q.i, q.j, q.k
        )?;
    }
    w.flush()?;
    drop(w);
    std::fs::rename(tmp, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TINY_SCENE: &str = r#"
name = "tiny"
seed = 1

[particles]
impact_velocity_m_per_s = 10.0
gap_m = 1e-6

[particles.lattice_ball]
diameter_m = 3e-3
spacing_m = 0.5e-3

[target]
kind = "static"

[integrator]
scheme = "gear6"
time_step_s = 3e-9

[end]
time_s = 3e-8
"#;

    /// An error after `running` was written (here: analysis options the stages refuse) ends the
    /// status `failed` with the error and the files left; the retry is told so, and `--force`
    /// clears the folder.
    #[test]
    fn an_error_after_the_status_was_written_ends_it_failed() {
        let dir = std::env::temp_dir().join(format!("sonofrag-run-failed-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let scene = Scene::from_toml(TINY_SCENE, "tiny").unwrap();
        let mut selection = OutputSelection::from_scene(&scene);
        selection.rerun = false;
        selection.analysis.as_mut().unwrap().touching_gap_m = -1.0;
        let options = RunOptions { out_dir: Some(dir.clone()), outputs: Some(selection), ..Default::default() };
        let err = run(&scene, &options).unwrap_err().to_string();
        assert!(err.contains("touching_gap_m"), "{err}");
        let status = RunStatus::read(&dir).unwrap();
        assert_eq!(status.state, RunState::Failed);
        assert!(status.error.as_deref().unwrap().contains("touching_gap_m"), "{status:?}");
        assert!(status.incomplete.iter().any(|l| l.starts_with("run.mcap.tmp")), "{status:?}");
        assert!(running_runs().iter().all(|(d, _)| d != &dir));
        let refusal = claim_out_dir(&dir, false).unwrap_err().to_string();
        assert!(refusal.contains("a failed run (") && refusal.contains("touching_gap_m"), "{refusal}");
        assert!(refusal.contains("--force"), "{refusal}");
        claim_out_dir(&dir, true).unwrap();
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0, "--force left files of the run");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A status of this process, or of a process that is gone, is not a live run.
    #[test]
    fn only_another_live_sonofrag_process_counts_as_live() {
        let scene = Scene::from_toml(TINY_SCENE, "tiny").unwrap();
        let mut s = RunStatus::running(&scene, &OutputSelection::none());
        assert_eq!(s.live_process(), None, "this process");
        s.pid = u32::MAX;
        assert_eq!(s.live_process(), None, "no such process");
        s.pid = 1;
        assert_eq!(s.live_process(), None, "init is not sonofrag");
    }
}
