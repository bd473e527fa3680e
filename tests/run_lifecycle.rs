//! The life of a run folder through the built binary: what `impact`, `replay` and `resume` accept
//! and refuse, what `--force` removes, and that `run.status.json` tells the truth about the folder
//! after a failed start, an error, or a second Ctrl-C.

mod cli;

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use cli::{bin, impact, out_dir, small_breaking_scene, write_scene};

/// `sonofrag ARGS…` with `--threads 1`, whatever its exit status.
fn sonofrag(args: &[&OsStr]) -> Output {
    Command::new(bin()).args(["--threads", "1"]).args(args).output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn impact_args<'a>(scene: &'a Path, out: &'a Path, extra: &[&'a str]) -> Vec<&'a OsStr> {
    let mut v: Vec<&OsStr> = vec!["impact".as_ref(), "--scene".as_ref(), scene.as_os_str(), "--out".as_ref()];
    v.extend([out.as_os_str(), "--quiet".as_ref()]);
    v.extend(extra.iter().map(|e| OsStr::new(*e)));
    v
}

fn status(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("run.status.json")).unwrap()).unwrap()
}

/// Sets the `state` of a finished run's status (to stage an unfinished folder without a kill).
fn set_state(dir: &Path, state: &str) {
    let text = std::fs::read_to_string(dir.join("run.status.json")).unwrap();
    std::fs::write(dir.join("run.status.json"), text.replace("\"finished\"", &format!("\"{state}\""))).unwrap();
}

/// A short finished run (0.3 µs) in `dir/name`.
fn finished_run(dir: &Path, name: &str, extra: &[&str]) -> PathBuf {
    let scene = write_scene(dir, &small_breaking_scene("time_s = 0.3e-6", ""));
    let out = dir.join(name);
    impact(&scene, &out, extra);
    out
}

/// A run far longer than any test, started in `out`; returns once its status file is there.
fn start_long_run(dir: &Path, out: &Path, extra: &[&str]) -> Child {
    start_long_run_with(dir, out, extra, "")
}

/// [`start_long_run`] with extra `[output]` lines in its scene.
fn start_long_run_with(dir: &Path, out: &Path, extra: &[&str], output: &str) -> Child {
    let scene = dir.join("long.toml");
    std::fs::write(&scene, small_breaking_scene("time_s = 1e-3", output)).unwrap();
    let mut child = Command::new(bin())
        .args(["--threads", "1"])
        .args(impact_args(&scene, out, extra))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while !out.join("run.status.json").is_file() {
        assert!(child.try_wait().unwrap().is_none(), "the run ended before it started");
        assert!(t0.elapsed() < Duration::from_secs(60), "the run did not start");
        std::thread::sleep(Duration::from_millis(20));
    }
    child
}

fn sigint(child: &Child) {
    let pid = nix::unistd::Pid::from_raw(child.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGINT).unwrap();
}

/// Every file under `dir`, relative to it.
fn files_under(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(files_under(&p).into_iter().map(|f| format!("{}/{f}", e.file_name().to_string_lossy())));
        } else {
            out.push(e.file_name().to_string_lossy().into_owned());
        }
    }
    out
}

#[test]
fn force_never_replaces_a_live_run() {
    let dir = out_dir("lifecycle-live");
    let done = finished_run(&dir, "done", &["--no-rerun"]);
    let live = dir.join("live");
    let mut child = start_long_run(&dir, &live, &["--no-rerun"]);
    let scene = dir.join("scene.toml");
    let o = sonofrag(&impact_args(&scene, &live, &["--no-rerun", "--force"]));
    let recording = done.join("run.mcap");
    let replay_args: Vec<&OsStr> = vec![
        "replay".as_ref(),
        recording.as_os_str(),
        "--out".as_ref(),
        live.as_os_str(),
        "--force".as_ref(),
        "--no-rerun".as_ref(),
    ];
    let r = sonofrag(&replay_args);
    let alive = child.try_wait().unwrap().is_none();
    child.kill().unwrap();
    child.wait().unwrap();
    let (err, rerr) = (stderr(&o), stderr(&r));
    assert!(!o.status.success() && err.contains("still running") && err.contains("process"), "{err}");
    assert!(!r.status.success() && rerr.contains("still running"), "{rerr}");
    assert!(alive, "the first run did not survive the second command");
    // Once the process is gone, --force replaces the killed run.
    let o = sonofrag(&impact_args(&scene, &live, &["--no-rerun", "--force"]));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(status(&live)["state"], "finished");
}

#[test]
fn force_keeps_the_users_files_in_tables() {
    let dir = out_dir("lifecycle-tables");
    let out = finished_run(&dir, "out", &["--no-rerun"]);
    let notes = out.join("tables").join("notes.txt");
    std::fs::write(&notes, "x").unwrap();
    let scene = dir.join("scene.toml");
    let o = sonofrag(&impact_args(&scene, &out, &["--no-rerun", "--force"]));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(&notes).unwrap(), "x");
    assert!(out.join("tables").join("frames.parquet").is_file());
    // A run without tables leaves tables/ with the user's file only.
    let o = sonofrag(&impact_args(&scene, &out, &["--no-rerun", "--no-parquet", "--no-analysis", "--force"]));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(files_under(&out.join("tables")), vec!["notes.txt".to_string()]);
    // A folder whose tables/ holds nothing of ours is not an earlier run's output.
    let other = dir.join("other");
    std::fs::create_dir_all(other.join("tables")).unwrap();
    std::fs::write(other.join("tables").join("notes.txt"), "y").unwrap();
    let o = sonofrag(&impact_args(&scene, &other, &["--no-rerun"]));
    assert!(o.status.success(), "{}", stderr(&o));
    // And when tables/ held only ours, --force removes the folder with them.
    let o = sonofrag(&impact_args(&scene, &out, &["--no-rerun", "--force"]));
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::remove_file(&notes).unwrap();
    let o = sonofrag(&impact_args(&scene, &out, &["--no-rerun", "--no-parquet", "--no-analysis", "--force"]));
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!out.join("tables").exists());
}

#[test]
fn a_viewer_that_cannot_start_is_refused_before_anything_is_written() {
    if std::net::TcpStream::connect_timeout(&"127.0.0.1:9876".parse().unwrap(), Duration::from_millis(200)).is_ok() {
        eprintln!("SKIPPING: something listens on 127.0.0.1:9876, so --spawn would reuse it");
        return;
    }
    let dir = out_dir("lifecycle-spawn");
    let scene = write_scene(&dir, &small_breaking_scene("time_s = 0.3e-6", ""));
    let out = dir.join("out");
    let o = Command::new(bin())
        .env("PATH", dir.join("no-such-bin"))
        .args(["--threads", "1"])
        .args(impact_args(&scene, &out, &["--spawn"]))
        .output()
        .unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("--spawn") && err.contains("rerun") && err.contains("PATH"), "{err}");
    assert!(!out.join("run.status.json").exists(), "a failed start left {:?}", files_under(&out));
    // The folder is as good as new: the retry without --spawn runs.
    let o = sonofrag(&impact_args(&scene, &out, &["--no-rerun"]));
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn resume_without_a_checkpoint_gives_a_command_that_runs() {
    let dir = out_dir("lifecycle-resume-text");
    let out = finished_run(&dir, "out", &["--no-rerun"]);
    set_state(&out, "interrupted");
    let o = sonofrag(&["resume".as_ref(), "--quiet".as_ref(), out.as_os_str()]);
    let err = stderr(&o);
    let hint = format!("sonofrag impact --scene SCENE --out {} --force", out.display());
    assert!(!o.status.success() && err.contains(&hint), "{err}");
}

#[test]
fn a_bad_out_path_is_named_with_what_is_wrong() {
    let dir = out_dir("lifecycle-bad-out");
    let done = finished_run(&dir, "done", &["--no-rerun"]);
    let scene = dir.join("scene.toml");
    let file = dir.join("afile");
    std::fs::write(&file, "").unwrap();
    let o = sonofrag(&impact_args(&scene, &file, &["--no-rerun"]));
    let err = stderr(&o);
    assert!(!o.status.success() && err.contains(&format!("--out {}: is a file", file.display())), "{err}");
    let sub = file.join("sub");
    let o = sonofrag(&impact_args(&scene, &sub, &["--no-rerun"]));
    let err = stderr(&o);
    assert!(!o.status.success() && err.contains(&format!("{} is a file", file.display())), "{err}");
    assert!(err.contains(&format!("--out {}", sub.display())) && !err.contains("os error"), "{err}");
    let recording = done.join("run.mcap");
    let o = sonofrag(&["replay".as_ref(), recording.as_os_str(), "--out".as_ref(), file.as_os_str()]);
    let err = stderr(&o);
    assert!(!o.status.success() && err.contains(&format!("--out {}: is a file", file.display())), "{err}");
}

#[test]
fn an_unfinished_run_with_a_checkpoint_is_refused_with_resume_suggested() {
    let dir = out_dir("lifecycle-resume-hint");
    let scene = write_scene(&dir, &small_breaking_scene("time_s = 0.3e-6", ""));
    for state in ["interrupted", "running"] {
        let out = finished_run(&dir, state, &["--no-rerun"]);
        set_state(&out, state);
        std::fs::write(out.join("checkpoint.bin"), b"stand-in").unwrap();
        let o = sonofrag(&impact_args(&scene, &out, &["--no-rerun"]));
        let err = stderr(&o);
        let hint = format!("sonofrag resume {}", out.display());
        assert!(!o.status.success() && err.contains(&hint) && err.contains("--force"), "{state}: {err}");
    }
    // A finished one is not offered a resume.
    let out = finished_run(&dir, "finished", &["--no-rerun"]);
    let err = stderr(&sonofrag(&impact_args(&scene, &out, &["--no-rerun"])));
    assert!(err.contains("a finished run") && !err.contains("sonofrag resume"), "{err}");
}

#[test]
fn a_viewer_without_the_rrd_is_refused() {
    let dir = out_dir("lifecycle-no-rerun");
    let scene = write_scene(&dir, &small_breaking_scene("time_s = 0.3e-6", ""));
    let out = dir.join("out");
    for viewer in [&["--connect", "rerun+http://127.0.0.1:1/proxy"][..], &["--spawn"][..]] {
        let extra: Vec<&str> = viewer.iter().copied().chain(["--no-rerun"]).collect();
        let o = sonofrag(&impact_args(&scene, &out, &extra));
        let err = stderr(&o);
        assert!(!o.status.success() && err.contains("--no-rerun") && err.contains("cannot be used"), "{err}");
        assert!(!out.exists(), "the refused command wrote {:?}", files_under(&out));
    }
}

#[test]
fn a_second_interrupt_leaves_a_status_that_matches_the_files() {
    let dir = out_dir("lifecycle-double-interrupt");
    // Two signals a few ms apart must both arrive before the graceful stop has finished; a run that
    // finished its graceful stop first is tried again with a shorter gap.
    for (attempt, gap_ms) in [40u64, 15, 5, 1, 0].into_iter().enumerate() {
        let out = dir.join(format!("out{attempt}"));
        let mut child = start_long_run(&dir, &out, &["--no-rerun"]);
        let tmp = out.join("run.mcap.tmp");
        let t0 = Instant::now();
        while std::fs::metadata(&tmp).map_or(0, |m| m.len()) < 100_000 {
            assert!(t0.elapsed() < Duration::from_secs(60), "no recording after 60 s");
            std::thread::sleep(Duration::from_millis(20));
        }
        sigint(&child);
        std::thread::sleep(Duration::from_millis(gap_ms));
        if child.try_wait().unwrap().is_none() {
            sigint(&child);
        }
        let o = child.wait_with_output().unwrap();
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(130), "{err}");
        if !err.contains("stopped at once") {
            eprintln!("attempt {attempt}: the graceful stop finished within {gap_ms} ms; again");
            continue;
        }
        let s = status(&out);
        assert_eq!(s["state"], "failed", "{s}");
        assert!(s["error"].as_str().unwrap().contains("second interrupt"), "{s}");
        let listed: Vec<String> = s["files"].as_array().unwrap().iter().map(|f| f.as_str().unwrap().into()).collect();
        let incomplete: Vec<String> =
            s["incomplete"].as_array().unwrap().iter().map(|f| f.as_str().unwrap().into()).collect();
        // Complete files stay complete; a .tmp may still have been closed between the status
        // and the exit, but never is one listed both ways.
        for f in &listed {
            assert!(out.join(f).is_file() && !f.ends_with(".tmp"), "{f} is listed complete: {s}");
            let tmp = format!("{f}.tmp:");
            assert!(!incomplete.iter().any(|l| l.starts_with(&tmp)), "{f} is listed both ways: {s}");
        }
        if out.join("run.mcap").is_file() && listed.contains(&"run.mcap".to_string()) {
            assert!(!s["incomplete"].to_string().contains("run.mcap.tmp"), "{s}");
        }
        if out.join("run.mcap.tmp").is_file() {
            assert!(incomplete.iter().any(|l| l.starts_with("run.mcap.tmp:") && l.contains("--partial")), "{s}");
        }
        assert!(incomplete.iter().any(|l| l.contains("any other *.tmp")), "{s}");
        return;
    }
    panic!("no attempt caught the run between the two interrupts");
}

#[test]
fn the_summary_counts_the_run_end_it_published() {
    let dir = out_dir("lifecycle-messages");
    let out = finished_run(&dir, "out", &["--no-rerun"]);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let messages = sonofrag::record::replay::read_messages(&out.join("run.mcap")).unwrap();
    let mut in_file = std::collections::BTreeMap::<String, u64>::new();
    for m in &messages {
        *in_file.entry(m.kind().name().to_string()).or_default() += 1;
    }
    for (kind, n) in summary["messages"].as_object().unwrap() {
        assert_eq!(n.as_u64(), Some(in_file.get(kind).copied().unwrap_or(0)), "{kind}");
    }
    assert_eq!(summary["messages"]["run_end"], 1);
}

#[test]
fn threads_are_bounded() {
    let dir = out_dir("lifecycle-threads");
    let scene = write_scene(&dir, &small_breaking_scene("time_s = 0.3e-6", ""));
    // Refused before any pool is built (4 000 threads took minutes to start before the bound).
    for n in ["4000", "0"] {
        let o = Command::new(bin()).args(["--threads", n, "check"]).arg(&scene).output().unwrap();
        let err = stderr(&o);
        assert!(!o.status.success() && err.contains(&format!("--threads {n}: must be 1 …")), "{err}");
    }
    let o = Command::new(bin()).args(["--threads", "2", "check"]).arg(&scene).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
}

/// After Ctrl-C the run names the command that continues it, with its folder, only when it left
/// a checkpoint; with checkpoints off it once still said "`sonofrag resume DIR` continues it".
#[test]
fn an_interrupt_points_to_resume_only_when_a_checkpoint_was_left() {
    let dir = out_dir("interrupt-hint");
    for (name, output, resumable) in [("ck", "", true), ("nock", "checkpoint_interval_s = 0.0", false)] {
        let out = dir.join(name);
        let child = start_long_run_with(&dir, &out, &[], output);
        std::thread::sleep(Duration::from_millis(300));
        sigint(&child);
        let o = child.wait_with_output().unwrap();
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(130), "{name}: {err}");
        assert!(!err.contains("resume DIR"), "{name}: {err}");
        assert_eq!(out.join("checkpoint.bin").is_file(), resumable, "{name}: {err}");
        if resumable {
            assert!(err.contains(&format!("`sonofrag resume {}` continues it", out.display())), "{name}: {err}");
        } else {
            assert!(err.contains("checkpoints were off") && !err.contains("sonofrag resume"), "{name}: {err}");
        }
    }
}

#[test]
fn a_run_beyond_its_balance_bound_ends_failed_and_says_why() {
    // The small breaking ball closes its books to ~1e-4 over 0.3 µs (contact damping, breakage);
    // a bound of 1e-12 is passed within the first energy samples, so the run must stop there,
    // end `failed` with reason balance_exceeded, exit non-zero, and keep its outputs readable.
    let dir = out_dir("balance-bound");
    let text = small_breaking_scene("time_s = 0.3e-6\nmax_balance_relative_error = 1e-12", "");
    let scene = write_scene(&dir, &text);
    let out = dir.join("run");
    let o = sonofrag(&impact_args(&scene, &out, &["--no-rerun"]));
    assert!(!o.status.success(), "a run beyond its balance bound exited 0");
    let e = stderr(&o);
    assert!(e.contains("end.max_balance_relative_error") && e.contains("1e-12"), "{e}");
    let s = status(&out);
    assert_eq!(s["state"], "failed", "{s}");
    assert_eq!(s["end_reason"], "balance_exceeded", "{s}");
    assert!(s["error"].as_str().unwrap().contains("energy balance"), "{s}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["end_reason"], "balance_exceeded", "{summary}");
    assert!(summary["simulated_time_s"].as_f64().unwrap() < 0.3e-6);
    // The same scene with the default bound (1 %) finishes.
    let scene = write_scene(&dir, &small_breaking_scene("time_s = 0.3e-6", ""));
    let o = sonofrag(&impact_args(&scene, &dir.join("ok"), &["--no-rerun"]));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(status(&dir.join("ok"))["state"], "finished");
}
