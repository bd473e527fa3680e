//! Interrupting `sonofrag impact`: SIGINT stops the run gracefully (the loop ends, `RunEnd` says
//! `interrupted`, every recorder closes its file); SIGKILL leaves `run.mcap.tmp`, readable up to
//! its last complete chunk by the Python streaming reader, and `sonofrag replay --partial`
//! recovers it into a complete recording and tables.

mod cli;

use std::ffi::OsStr;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use cli::{bin, out_dir, python, python_tool, small_breaking_scene, sonofrag_ok, write_scene};
use sonofrag::bus::Message;
use sonofrag::record::replay;

/// Starts a run far longer than the test (1 ms simulated, minutes of wall time) that writes
/// frames often, so chunks close quickly.
fn start_long_run(dir: &Path) -> Child {
    let scene = write_scene(dir, &small_breaking_scene("time_s = 1e-3", ""));
    Command::new(bin())
        .args([
            "impact".as_ref(),
            "--scene".as_ref(),
            scene.as_os_str(),
            "--out".as_ref(),
            dir.join("out").as_os_str(),
            "--quiet".as_ref(),
            "--no-rerun".as_ref(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Waits until the run's MCAP `.tmp` holds at least `bytes` (a few flushed chunks).
fn wait_for_recording(tmp: &Path, bytes: u64) {
    let t0 = Instant::now();
    while std::fs::metadata(tmp).map_or(0, |m| m.len()) < bytes {
        assert!(t0.elapsed() < Duration::from_secs(60), "no recording at {} after 60 s", tmp.display());
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn sigint_stops_gracefully_and_every_file_is_complete() {
    let dir = out_dir("sigint");
    let mut child = start_long_run(&dir);
    let out = dir.join("out");
    wait_for_recording(&sonofrag::record::temporary_path(&out.join("run.mcap")), 300_000);
    let pid = nix::unistd::Pid::from_raw(child.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGINT).unwrap();
    let t0 = Instant::now();
    let code = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "the run did not stop within 30 s of SIGINT");
        std::thread::sleep(Duration::from_millis(20));
    };
    let output = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    eprintln!("{}{stderr}", String::from_utf8_lossy(&output.stdout));
    assert_eq!(code.code(), Some(130), "an interrupted run exits with 130");
    // Every recorder closed and renamed its file.
    assert!(out.join("run.mcap").exists() && !out.join("run.mcap.tmp").exists());
    for t in ["frames", "breaks", "energies", "target", "summary"] {
        assert!(out.join("tables").join(format!("{t}.parquet")).exists(), "{t}.parquet");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["end_reason"], "interrupted");
    let msgs = replay::read_messages(&out.join("run.mcap")).unwrap();
    let Some(Message::RunEnd(end)) = msgs.last() else { panic!("the recording does not end with RunEnd") };
    assert_eq!(end.reason, "interrupted");
    assert_eq!(end.step, summary["steps"].as_u64().unwrap());
    assert!(end.step < 333_333, "stopped long before end.time_s (333 333 steps)");
    if let Some(py) = python("sigint_stops_gracefully_and_every_file_is_complete") {
        python_tool(
            &py,
            "check_mcap.py",
            &[
                out.join("run.mcap").as_os_str(),
                "--tables".as_ref(),
                out.join("tables").as_os_str(),
                "--end-reason".as_ref(),
                OsStr::new("interrupted"),
            ],
        );
    }
}

#[test]
fn sigkill_leaves_a_readable_prefix_that_replay_recovers() {
    let dir = out_dir("sigkill");
    let mut child = start_long_run(&dir);
    let out = dir.join("out");
    let tmp = sonofrag::record::temporary_path(&out.join("run.mcap"));
    // The chunk being written is not readable yet (its length is written when it closes, at
    // 4 MB or after 1 s of wall time): wait until a closed chunk holds two frames.
    let t0 = Instant::now();
    while replay::read_prefix(&std::fs::read(&tmp).unwrap_or_default())
        .iter()
        .filter(|m| matches!(m, Message::Frame(_)))
        .count()
        < 2
    {
        assert!(t0.elapsed() < Duration::from_secs(60), "no complete chunk after 60 s");
        std::thread::sleep(Duration::from_millis(100));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    assert!(!out.join("run.mcap").exists(), "a killed run never renames its .tmp");
    let prefix = replay::read_prefix(&std::fs::read(&tmp).unwrap());
    let frames = prefix.iter().filter(|m| matches!(m, Message::Frame(_))).count();
    assert!(matches!(prefix.first(), Some(Message::RunStart(_))));
    assert!(frames >= 2, "{} messages, {frames} frames readable", prefix.len());
    if let Some(py) = python("sigkill_leaves_a_readable_prefix_that_replay_recovers") {
        let text = python_tool(&py, "check_mcap.py", &["--partial".as_ref(), tmp.as_os_str()]);
        assert!(text.contains("readable prefix of"));
    }
    // Recovery: the readable prefix becomes a complete recording plus fresh tables.
    let fixed = dir.join("recovered");
    let out_text = sonofrag_ok(&[
        "replay".as_ref(),
        tmp.as_os_str(),
        "--partial".as_ref(),
        "--out".as_ref(),
        fixed.as_os_str(),
        "--no-rerun".as_ref(),
    ]);
    eprintln!("{}", String::from_utf8_lossy(&out_text.stdout));
    let back = replay::read_messages(&fixed.join("run.mcap")).unwrap();
    assert_eq!(back.len(), prefix.len());
    assert!(fixed.join("tables").join("frames.parquet").exists());
    // With no RunEnd, the summary row says what the prefix holds: its breaks and its last step.
    let breaks = prefix.iter().filter(|m| matches!(m, Message::BeamFailed(_))).count() as u64;
    let last_step = prefix
        .iter()
        .filter_map(|m| match m {
            Message::Frame(f) => Some(f.step),
            Message::BeamFailed(b) => Some(b.step),
            Message::EnergySample(e) => Some(e.step),
            Message::TargetState(t) => Some(t.step),
            _ => None,
        })
        .max()
        .unwrap();
    let summary = summary_row(&fixed.join("tables").join("summary.parquet"));
    assert_eq!(summary.0, "missing_run_end");
    assert_eq!(summary.1, last_step);
    assert_eq!(summary.2, breaks);
    // The recovered file is a complete MCAP without /run_end, which the reader accepts and says
    // (it once failed an assertion on it).
    if let Some(py) = python("sigkill_leaves_a_readable_prefix_that_replay_recovers") {
        let text = python_tool(&py, "check_mcap.py", &[fixed.join("run.mcap").as_os_str()]);
        assert!(text.contains("no /run_end"), "{text}");
    }
}

/// `end_reason`, `steps` and `broken_beams` of a summary table's one row.
fn summary_row(path: &std::path::Path) -> (String, u64, u64) {
    use arrow::array::{AsArray, RecordBatch};
    use arrow::datatypes::UInt64Type;
    let reader =
        parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(path).unwrap())
            .unwrap()
            .build()
            .unwrap();
    let batch: RecordBatch = reader.map(Result::unwrap).next().unwrap();
    let u64_of = |name: &str| batch.column_by_name(name).unwrap().as_primitive::<UInt64Type>().value(0);
    let reason = batch.column_by_name("end_reason").unwrap().as_string::<i32>().value(0).to_string();
    (reason, u64_of("steps"), u64_of("broken_beams"))
}
