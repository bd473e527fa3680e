//! Checkpoints and `sonofrag resume` (issue 8, item 3), through the built binary: a run killed
//! with SIGKILL at random moments and resumed each time ends with the same tables, byte for byte,
//! as the run never stopped; so does a run stopped by SIGINT; a resume that cannot work says why.

mod cli;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use cli::{bin, impact, out_dir, small_breaking_scene, write_scene};
use rand::{Rng, SeedableRng};

/// Every file under `dir/tables`, by name, with its bytes; but `summary.parquet`, the recorder's
/// copy of `RunEnd`, whose `backpressure_wait_s` is wall time and differs between any two runs.
fn tables(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir.join("tables"))
        .unwrap()
        .flatten()
        .filter(|e| e.file_name() != "summary.parquet")
        .map(|e| (e.file_name().to_string_lossy().into_owned(), std::fs::read(e.path()).unwrap()))
        .collect();
    out.sort();
    out
}

fn spawn(args: &[&str], extra: &[&Path]) -> Child {
    let mut c = Command::new(bin());
    c.args(args).args(extra).stdout(Stdio::null()).stderr(Stdio::piped());
    c.spawn().unwrap()
}

fn status_state(dir: &Path) -> String {
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("run.status.json")).unwrap()).unwrap();
    s["state"].as_str().unwrap().to_string()
}

/// Starts the run (again, from scratch, when no checkpoint exists yet) or resumes it.
fn start_or_resume(scene: &Path, out: &Path) -> Child {
    if out.join("checkpoint.bin").is_file() {
        spawn(&["resume", "--quiet"], &[out])
    } else {
        let mut c = Command::new(bin());
        c.args(["impact", "--quiet", "--no-rerun", "--force", "--scene"]).arg(scene).arg("--out").arg(out);
        c.stdout(Stdio::null()).stderr(Stdio::piped());
        c.spawn().unwrap()
    }
}

/// A run long enough to be killed five times: the small breaking ball (about 2 500 particles)
/// for 12 µs = 4 000 steps, a checkpoint every 0.3 µs (100 steps).
fn scene(dir: &Path, recorders: &str) -> PathBuf {
    write_scene(
        dir,
        &small_breaking_scene("time_s = 12e-6", &format!("checkpoint_interval_s = 0.3e-6\nrecorders = {recorders}")),
    )
}

#[test]
fn killed_five_times_at_random_and_resumed_gives_the_same_tables() {
    let dir = out_dir("checkpoint-kill");
    let scene = scene(&dir, r#"["mcap", "parquet", "analysis"]"#);
    let reference = dir.join("reference");
    let t0 = Instant::now();
    impact(&scene, &reference, &[]);
    let whole_run = t0.elapsed();
    assert_eq!(status_state(&reference), "finished");
    assert!(!reference.join("checkpoint.bin").exists(), "a finished run removes its checkpoint");

    // Kill moments drawn (seeded) over 8–20 % of an uninterrupted run's wall time after each
    // start: past the start-up (most attempts reach a new checkpoint), and five of them add up to
    // less than the whole run, so the fifth still finds it running.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
    let out = dir.join("killed");
    let mut kills = 0;
    let mut resumed_from_checkpoint = 0;
    let mut attempts = 0;
    while kills < 5 {
        attempts += 1;
        assert!(attempts < 20, "the run kept finishing before it was killed");
        let had_checkpoint = out.join("checkpoint.bin").is_file();
        let mut child = start_or_resume(&scene, &out);
        let wait = whole_run.mul_f64(rng.random_range(0.08..0.2));
        std::thread::sleep(wait);
        if child.try_wait().unwrap().is_some() {
            // It finished (or failed) first: fine if it finished; the loop needs 5 real kills.
            let o = child.wait_with_output().unwrap();
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            assert_eq!(status_state(&out), "finished");
            break;
        }
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        kills += 1;
        if had_checkpoint {
            resumed_from_checkpoint += 1;
        }
    }
    // Then let it finish.
    if status_state(&out) != "finished" {
        let o = start_or_resume(&scene, &out).wait_with_output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    assert_eq!(kills, 5, "five kills landed on a running process");
    assert!(resumed_from_checkpoint >= 3, "only {resumed_from_checkpoint} attempts resumed from a checkpoint");
    assert_eq!(status_state(&out), "finished");
    let (a, b) = (tables(&reference), tables(&out));
    assert!(a.iter().any(|(n, _)| n == "fragments.parquet"), "no fragment table: {:?}", a.iter().map(|t| &t.0));
    let names = |t: &[(String, Vec<u8>)]| t.iter().map(|(n, _)| n.clone()).collect::<Vec<_>>();
    assert_eq!(names(&a), names(&b));
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        assert!(x == y, "{name} differs after {kills} kills and resumes");
    }
    // The recording itself holds the same messages (its chunking may differ: wall-time flushes).
    let read = |d: &Path| sonofrag::record::replay::read_messages(&d.join("run.mcap")).unwrap();
    let (ma, mb) = (read(&reference), read(&out));
    assert_eq!(ma.len(), mb.len());
    let strip = |m: &sonofrag::bus::Message| match m {
        // RunEnd carries the wall time spent waiting on stages.
        sonofrag::bus::Message::RunEnd(e) => format!("{} {} {}", e.reason, e.step, e.broken_beams),
        other => format!("{other:?}"),
    };
    for (x, y) in ma.iter().zip(&mb) {
        assert_eq!(strip(x), strip(y));
    }
}

#[test]
fn an_interrupted_run_without_mcap_resumes_from_its_journal() {
    // SIGINT: the run stops after a step, writes a checkpoint and closes its files; without the
    // MCAP recorder its messages are in checkpoint/journal.mcap. Resumed, it ends as the
    // uninterrupted run did, and the private journal is gone.
    let dir = out_dir("checkpoint-sigint");
    let scene = scene(&dir, r#"["parquet", "analysis"]"#);
    let reference = dir.join("reference");
    let t0 = Instant::now();
    impact(&scene, &reference, &[]);
    let whole_run = t0.elapsed();
    let out = dir.join("interrupted");
    let child = start_or_resume(&scene, &out);
    std::thread::sleep(whole_run.mul_f64(0.5).max(Duration::from_millis(300)));
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(child.id() as i32), nix::sys::signal::Signal::SIGINT).unwrap();
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(status_state(&out), "interrupted");
    assert!(out.join("checkpoint.bin").is_file() && out.join("checkpoint/journal.mcap").is_file());
    let o = Command::new(bin()).args(["resume", "--quiet"]).arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(status_state(&out), "finished");
    assert!(!out.join("checkpoint").exists() && !out.join("checkpoint.bin").exists());
    let (a, b) = (tables(&reference), tables(&out));
    assert_eq!(a.len(), b.len());
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        assert!(x == y, "{name} differs after an interrupt and a resume");
    }
}

#[test]
fn resume_says_why_it_cannot() {
    let dir = out_dir("checkpoint-refusals");
    // Not a run folder.
    let o = Command::new(bin()).args(["resume", "--quiet"]).arg(&dir).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("run.status.json"), "{err}");
    // A finished run.
    let scene = write_scene(&dir, &small_breaking_scene("time_s = 0.3e-6", ""));
    let done = dir.join("done");
    impact(&scene, &done, &["--no-rerun"]);
    let o = Command::new(bin()).args(["resume", "--quiet"]).arg(&done).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("finished"), "{err}");
    // A run whose process is alive: two writers would corrupt the folder.
    let live = dir.join("live");
    let long = write_scene(&dir, &small_breaking_scene("time_s = 30e-6", ""));
    let mut child = start_or_resume(&long, &live);
    let t0 = Instant::now();
    while !live.join("run.status.json").is_file() {
        assert!(t0.elapsed() < Duration::from_secs(30), "the run did not start");
        std::thread::sleep(Duration::from_millis(20));
    }
    let o = Command::new(bin()).args(["resume", "--quiet"]).arg(&live).output().unwrap();
    child.kill().unwrap();
    child.wait().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("still running"), "{err}");
    // A damaged checkpoint: named, with what is wrong, never a panic.
    std::fs::write(done.join("checkpoint.bin"), b"SONOFRAG-RUN-CHECKPOINT\0garbage").unwrap();
    let status = std::fs::read_to_string(done.join("run.status.json")).unwrap();
    std::fs::write(done.join("run.status.json"), status.replace("\"finished\"", "\"running\"")).unwrap();
    let o = Command::new(bin()).args(["resume", "--quiet"]).arg(&done).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("checkpoint.bin") && !err.contains("panicked"), "{err}");
}
