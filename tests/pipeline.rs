//! The pipeline end to end: a tiny real simulation → bus → MCAP + Parquet → replay, the
//! backpressure and fault-isolation guarantees of the bus, and the external Python readers.

mod common;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use sonofrag::bus::{Message, MessageKind, Publisher, SimulationTap, Stage, StageError, StageOutput};
use sonofrag::record::mcap::{McapOptions, McapRecorder};
use sonofrag::record::parquet::{ParquetRecorder, TABLES};
use sonofrag::record::replay;

/// A 2 mm lattice ball at 145 m/s for 1.5 µs, with the realization seed `seed` (7 by default).
fn scene(seed: u64) -> String {
    common::lattice_ball_scene("pipeline-tiny-ball", seed, 2e-3, 145.0, "\n[end]\ntime_s = 1.5e-6\n")
}

const STEPS: u64 = 500;

fn out_dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("pipeline").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A stage that keeps every message it sees (the test's eyes).
struct Collect(Arc<Mutex<Vec<Message>>>);

impl Stage for Collect {
    fn name(&self) -> String {
        "collect".into()
    }
    fn on_message(&mut self, msg: &Message) -> Result<(), StageError> {
        self.0.lock().unwrap().push(msg.clone());
        Ok(())
    }
    fn finish(self: Box<Self>) -> Result<StageOutput, StageError> {
        Ok(StageOutput::default())
    }
}

/// Runs the tiny scene through a publisher with `stages` and returns the published messages.
fn run_tiny(stages: Vec<Box<dyn Stage>>) -> (Vec<Message>, sonofrag::bus::Report) {
    let seen = Arc::new(Mutex::new(Vec::new()));
    let mut all: Vec<Box<dyn Stage>> = vec![Box::new(Collect(seen.clone()))];
    all.extend(stages);
    let tap = SimulationTap { frame_interval_steps: 50, energy_interval_steps: 10, target_interval_steps: 10 };
    let (_, _, report) = common::drive(&scene(7), all, tap, STEPS);
    let seen = std::mem::take(&mut *seen.lock().unwrap());
    (seen, report)
}

fn debug_bits(msgs: &[Message]) -> Vec<String> {
    // `{:?}` of an f64 is its shortest round-trip form, so equal strings mean equal bits
    // (and -0.0 differs from 0.0).
    msgs.iter().map(|m| format!("{m:?}")).collect()
}

#[test]
fn live_run_to_mcap_and_parquet_then_replay_gives_identical_messages() {
    let dir = out_dir("live");
    let mcap_path = dir.join("run.mcap");
    let stages: Vec<Box<dyn Stage>> = vec![
        Box::new(McapRecorder::create(&mcap_path, McapOptions::default()).unwrap()),
        Box::new(ParquetRecorder::create(dir.join("tables")).unwrap()),
    ];
    let (live, report) = run_tiny(stages);
    assert!(report.is_ok(), "{:?}", report.faults());
    assert!(mcap_path.exists() && !dir.join("run.mcap.tmp").exists());
    let count = |k: MessageKind| live.iter().filter(|m| m.kind() == k).count();
    assert_eq!(count(MessageKind::Frame), 11); // steps 0, 50, …, 500
    assert_eq!(count(MessageKind::EnergySample), 51);
    assert_eq!(count(MessageKind::TargetState), 51);
    assert_eq!(live.len() as u64, report.published_total());
    for s in &report.stages {
        assert_eq!(s.received, live.len() as u64, "stage {}", s.name);
    }
    let breaks = count(MessageKind::BeamFailed);
    eprintln!("tiny run: {} messages, {breaks} beam failures", live.len());

    // Replay: the same messages, bit for bit, through the same kind of stages.
    let back = replay::read_messages(&mcap_path).unwrap();
    assert_eq!(back.len(), live.len());
    assert_eq!(debug_bits(&back), debug_bits(&live));
    let seen = Arc::new(Mutex::new(Vec::new()));
    let rdir = dir.join("replayed");
    let stages: Vec<Box<dyn Stage>> =
        vec![Box::new(Collect(seen.clone())), Box::new(ParquetRecorder::create(&rdir).unwrap())];
    let report = replay::replay(&mcap_path, stages, 4).map_err(|(e, _)| e).unwrap();
    assert!(report.is_ok(), "{:?}", report.faults());
    assert_eq!(debug_bits(&seen.lock().unwrap()), debug_bits(&live));
    // The tables written afresh from the recording hold the same rows as the live ones. (The
    // files' bytes also carry the writer's version string only, so compare them whole.)
    for t in ["frames", "breaks", "energies", "target", "summary"] {
        let a = std::fs::read(dir.join("tables").join(format!("{t}.parquet"))).unwrap();
        let b = std::fs::read(rdir.join(format!("{t}.parquet"))).unwrap();
        assert!(a == b, "{t}.parquet differs between live and replay");
    }

    // Parquet tables read back with the right row counts and units.
    use parquet::file::reader::{FileReader, SerializedFileReader};
    let rows = |t: &str| {
        let r =
            SerializedFileReader::new(std::fs::File::open(dir.join("tables").join(format!("{t}.parquet"))).unwrap())
                .unwrap();
        r.metadata().file_metadata().num_rows() as usize
    };
    assert_eq!(rows("frames"), 11 * 19);
    assert_eq!(rows("breaks"), breaks);
    assert_eq!(rows("energies"), 51);
    assert_eq!(rows("target"), 51);
    assert_eq!(rows("summary"), 1);
    let f = std::fs::File::open(dir.join("tables").join("frames.parquet")).unwrap();
    let builder = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(f).unwrap();
    let schema = builder.schema().clone();
    assert_eq!(schema.field_with_name("x_m").unwrap().metadata().get("unit").map(String::as_str), Some("m"));
    assert_eq!(
        schema.field_with_name("wz_rad_per_s").unwrap().metadata().get("unit").map(String::as_str),
        Some("rad/s")
    );
    // The same metadata as the file's own key–value pairs, which non-Arrow readers (DuckDB's
    // parquet_kv_metadata) list: the embedded Arrow schema alone hides it from them.
    let kv = |t: &str, key: &str| {
        let r =
            SerializedFileReader::new(std::fs::File::open(dir.join("tables").join(format!("{t}.parquet"))).unwrap())
                .unwrap();
        let pairs = r.metadata().file_metadata().key_value_metadata().cloned().unwrap_or_default();
        pairs.into_iter().find(|p| p.key == key).and_then(|p| p.value)
    };
    assert_eq!(kv("frames", "sonofrag.column.x_m.unit").as_deref(), Some("m"));
    assert_eq!(kv("energies", "sonofrag.table").as_deref(), Some("energies"));
    assert!(kv("breaks", "sonofrag.column.time_s.description").is_some_and(|d| !d.is_empty()));
    let batches: Vec<_> = builder.build().unwrap().collect::<Result<_, _>>().unwrap();
    let last = batches.last().unwrap();
    let z = last.column_by_name("z_m").unwrap().as_any().downcast_ref::<arrow::array::Float64Array>().unwrap();
    let Message::Frame(final_frame) = live.iter().rev().find(|m| m.kind() == MessageKind::Frame).unwrap() else {
        unreachable!()
    };
    assert_eq!(z.value(z.len() - 1).to_bits(), final_frame.position_m[18][2].to_bits());

    // The external reader, when the venv of tools/check_mcap.py is present.
    let py = python_reader();
    if Path::new(&py).exists() {
        let out = std::process::Command::new(&py)
            .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/tools/check_mcap.py"))
            .arg(&mcap_path)
            .arg("--tables")
            .arg(dir.join("tables"))
            .output()
            .unwrap();
        eprintln!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
        assert!(out.status.success(), "tools/check_mcap.py failed");
    } else {
        eprintln!("skipping tools/check_mcap.py: no python at {py} (set SONOFRAG_PYTHON)");
    }
}

/// A stage that sleeps on every message and counts them.
struct Slow(Arc<AtomicU64>);

impl Stage for Slow {
    fn name(&self) -> String {
        "slow".into()
    }
    fn on_message(&mut self, _msg: &Message) -> Result<(), StageError> {
        std::thread::sleep(Duration::from_micros(300));
        self.0.fetch_add(1, Ordering::SeqCst);
        Ok(())
    }
    fn finish(self: Box<Self>) -> Result<StageOutput, StageError> {
        Ok(StageOutput { files: Vec::new(), value: Some(Box::new(self.0.load(Ordering::SeqCst))) })
    }
}

fn synthetic(n: usize) -> impl Iterator<Item = Message> {
    (0..n).map(|k| {
        let t = k as f64 * 1e-9;
        Message::TargetState(sonofrag::bus::TargetState {
            step: k as u64,
            time_s: t,
            plate_height_m: -t,
            plate_velocity_m_per_s: 0.0,
            plate_force_n: k as f64,
            touching_particles: 0,
        })
    })
}

#[test]
fn a_slow_stage_loses_nothing_and_the_wait_is_measured() {
    let counter = Arc::new(AtomicU64::new(0));
    let mut p = Publisher::new(vec![Box::new(Slow(counter.clone()))], 2).unwrap();
    let n = 400;
    for m in synthetic(n) {
        p.publish(m);
    }
    let blocked = p.blocked();
    let report = p.finish();
    assert!(report.is_ok());
    assert_eq!(counter.load(Ordering::SeqCst), n as u64);
    let s = report.stage("slow").unwrap();
    assert_eq!((s.received, s.handled), (n as u64, n as u64));
    let seen = *s.output.as_ref().unwrap().value.as_ref().unwrap().downcast_ref::<u64>().unwrap();
    assert_eq!(seen, n as u64);
    // 400 × 0.3 ms of work behind a 2-message channel: the publisher must have waited most of it.
    assert!(blocked >= Duration::from_millis(60), "blocked only {blocked:?}");
    assert_eq!(report.blocked, blocked);
}

struct Panics {
    at: u64,
    seen: u64,
}

impl Stage for Panics {
    fn name(&self) -> String {
        "panics".into()
    }
    fn on_message(&mut self, _msg: &Message) -> Result<(), StageError> {
        self.seen += 1;
        if self.seen == self.at {
            panic!("deliberate panic at message {}", self.at);
        }
        Ok(())
    }
    fn finish(self: Box<Self>) -> Result<StageOutput, StageError> {
        Err("finish after a panic".into())
    }
}

#[test]
fn a_panicking_stage_does_not_stop_the_mcap_recording() {
    let dir = out_dir("panic");
    let path = dir.join("run.mcap");
    let stages: Vec<Box<dyn Stage>> = vec![
        Box::new(Panics { at: 5, seen: 0 }),
        Box::new(McapRecorder::create(&path, McapOptions::default()).unwrap()),
    ];
    let (live, report) = run_tiny(stages);
    let p = report.stage("panics").unwrap();
    assert!(matches!(&p.fault, Some(sonofrag::bus::StageFault::Panic(m)) if m.contains("deliberate")));
    assert_eq!(p.handled, 4);
    assert_eq!(p.received, live.len() as u64, "the faulted stage's channel is still drained");
    assert!(report.stage("mcap").unwrap().is_ok());
    let back = replay::read_messages(&path).unwrap();
    assert_eq!(debug_bits(&back), debug_bits(&live));
}

#[test]
fn a_killed_recording_keeps_its_flushed_prefix_and_recovers() {
    let dir = out_dir("killed");
    let path = dir.join("run.mcap");
    let opts = McapOptions { chunk_size: 4096, flush_interval: Duration::ZERO, ..Default::default() };
    let mut rec = McapRecorder::create(&path, opts).unwrap();
    let msgs: Vec<Message> = synthetic(2000).collect();
    for m in &msgs {
        rec.on_message(m).unwrap();
    }
    // Simulate SIGKILL: copy the .tmp as it is on disk now, before any finish.
    let tmp = sonofrag::record::temporary_path(&path);
    let mut bytes = std::fs::read(&tmp).unwrap();
    bytes.truncate(bytes.len() - 7); // and cut it mid-record
    let cut = dir.join("cut.mcap.tmp");
    std::fs::write(&cut, &bytes).unwrap();
    drop(rec);
    let prefix = replay::read_prefix(&bytes);
    assert!(prefix.len() > 1000, "only {} messages readable", prefix.len());
    assert_eq!(debug_bits(&prefix), debug_bits(&msgs[..prefix.len()]));
    let fixed = dir.join("recovered.mcap");
    let n = sonofrag::record::mcap::recover(&cut, &fixed).unwrap();
    assert_eq!(n as usize, prefix.len());
    assert_eq!(debug_bits(&replay::read_messages(&fixed).unwrap()), debug_bits(&prefix));
}

#[test]
fn table_schemas_match_the_schema_file() {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/schemas/tables.json")).unwrap();
    let doc: serde_json::Value = serde_json::from_str(&text).unwrap();
    for spec in TABLES {
        let cols = doc["tables"][spec.name]["columns"].as_array().unwrap_or_else(|| panic!("{} missing", spec.name));
        let got: Vec<(String, String)> = cols
            .iter()
            .map(|c| (c["name"].as_str().unwrap().to_string(), c["unit"].as_str().unwrap().to_string()))
            .collect();
        let want: Vec<(String, String)> = spec.columns.iter().map(|c| (c.0.to_string(), c.2.to_string())).collect();
        assert_eq!(got, want, "table {}", spec.name);
    }
}

/// The child of `a_sigkilled_run_leaves_a_readable_prefix`: records forever until killed.
#[test]
#[ignore = "run only as the child process of a_sigkilled_run_leaves_a_readable_prefix"]
fn child_recorder_until_killed() {
    let Ok(path) = std::env::var("SONOFRAG_CHILD_MCAP") else { return };
    let opts = McapOptions { chunk_size: 1 << 16, flush_interval: Duration::from_millis(5), ..Default::default() };
    let mut rec = McapRecorder::create(&path, opts).unwrap();
    for m in synthetic(usize::MAX) {
        rec.on_message(&m).unwrap();
        std::thread::sleep(Duration::from_micros(20));
    }
}

#[test]
fn a_sigkilled_run_leaves_a_readable_prefix() {
    let dir = out_dir("sigkill");
    let path = dir.join("run.mcap");
    let tmp = sonofrag::record::temporary_path(&path);
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "child_recorder_until_killed", "--ignored", "--nocapture"])
        .env("SONOFRAG_CHILD_MCAP", &path)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while std::fs::metadata(&tmp).map_or(0, |m| m.len()) < 20_000 && t0.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(10));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    assert!(!path.exists(), "a killed run never renames its .tmp");
    let prefix = replay::read_prefix(&std::fs::read(&tmp).unwrap());
    assert!(prefix.len() > 100, "only {} messages readable", prefix.len());
    let want: Vec<Message> = synthetic(prefix.len()).collect();
    assert_eq!(debug_bits(&prefix), debug_bits(&want));
    let py = python_reader();
    if Path::new(&py).exists() {
        let out = std::process::Command::new(&py)
            .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/tools/check_mcap.py"))
            .args(["--partial".as_ref(), tmp.as_os_str()])
            .output()
            .unwrap();
        eprintln!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
        assert!(out.status.success(), "tools/check_mcap.py --partial failed");
    }
}

/// The Python of the external readers (.ci/run makes it). Outside CI a missing venv skips the
/// Python checks; in CI (CI set) it is an error, so the checks can never silently vanish there.
fn python_reader() -> String {
    let py = std::env::var("SONOFRAG_PYTHON").unwrap_or_else(|_| "/tmp/venv/bin/python".into());
    if std::env::var_os("CI").is_some() && !Path::new(&py).exists() {
        panic!("CI is set but the Python readers are missing at {py}: run .ci/run");
    }
    py
}

#[test]
fn output_section_cadences_and_errors() {
    use sonofrag::scene::{Recorder, Scene, validate};
    let with_output = |output: &str| format!("{}\n[output]\n{output}\n", scene(7));
    // Seconds round to whole steps (dt = 3 ns): 1 µs → 333 steps; defaults: 100, 10, 2 µs.
    let s = Scene::from_toml(&with_output("frame_interval_s = 1e-6\ntarget_interval_steps = 0"), "t").unwrap();
    validate(&s).unwrap();
    let c = s.output.cadence(3e-9);
    assert_eq!((c.frame_interval_steps, c.energy_interval_steps, c.target_interval_steps), (333, 100, 0));
    let d = Scene::from_toml(&scene(7), "t").unwrap();
    assert_eq!(d.output.cadence(3e-9).frame_interval_steps, 667);
    assert!(
        d.output.records(Recorder::Mcap) && d.output.records(Recorder::Parquet) && d.output.records(Recorder::Rerun)
    );

    let errors = |output: &str| {
        let s = Scene::from_toml(&with_output(output), "t").unwrap();
        validate(&s).unwrap_err().to_string()
    };
    let e = errors("frame_interval_steps = 10\nframe_interval_s = 1e-6");
    assert!(e.contains("output.frame_interval_s") && e.contains("only one of"), "{e}");
    let e = errors("energy_interval_s = -1e-6");
    assert!(e.contains("output.energy_interval_s") && e.contains("-0.000001") && e.contains("> 0"), "{e}");
    let e = errors("recorders = [\"mcap\", \"mcap\"]");
    assert!(e.contains("output.recorders") && e.contains("at most once"), "{e}");
    let e = Scene::from_toml(&with_output("recorders = [\"hdf5\"]"), "t").unwrap_err().to_string();
    assert!(e.contains("hdf5") && e.contains("mcap") && e.contains("rerun"), "{e}");
}

/// Recording under load (issue 8): realizations of a small sweep (three seeds of the tiny
/// ball, beams breaking) each run through the real MCAP recorder beside a stage that sleeps on
/// every message. Backpressure must slow the simulation, never drop a message: each recording
/// holds exactly as many messages of each kind as were published, and the slow stage saw them all.
#[test]
fn realizations_with_a_slow_stage_record_every_message() {
    let dir = std::env::temp_dir().join(format!("sonofrag-slow-sweep-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    for seed in [7, 8, 9] {
        let text = scene(seed);
        let path = dir.join(format!("r{seed}.mcap"));
        let counter = Arc::new(AtomicU64::new(0));
        let stages: Vec<Box<dyn Stage>> = vec![
            Box::new(McapRecorder::create(&path, McapOptions::default()).unwrap()),
            Box::new(Slow(counter.clone())),
        ];
        // An energy and a plate sample every step: 800+ messages, at 0.3 ms each far more than
        // the 64-message channel holds while the step takes microseconds.
        let tap = SimulationTap { frame_interval_steps: 20, energy_interval_steps: 1, target_interval_steps: 1 };
        let (_, _, report) = common::drive(&text, stages, tap, 400);
        assert!(report.is_ok(), "{:?}", report.faults());
        let recorded = replay::read_messages(&path).unwrap();
        let total: u64 = report.published.values().sum();
        assert_eq!(recorded.len() as u64, total, "seed {seed}: recording against published");
        for (kind, &n) in &report.published {
            let got = recorded.iter().filter(|m| m.kind() == *kind).count() as u64;
            assert_eq!(got, n, "seed {seed}: {kind:?}");
        }
        assert!(total > 800, "seed {seed}: {total} messages");
        assert_eq!(counter.load(Ordering::SeqCst), total, "seed {seed}: the slow stage saw every message");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
