//! `sonofrag replay` on bad input: a file that is not MCAP, and a recording cut short, are refused
//! before anything is written (so the retry the error suggests is not blocked by the failed
//! replay's outputs); a cut recording then replays with `--partial`. And a replay runs the stages
//! the recorded scene's `output.recorders` chose, not every one (`--all-stages` asks for all).

mod cli;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use cli::{bin, impact, out_dir, parquet_files, sonofrag_ok};

/// The reduced 6 mm ball at 200 m/s (1 217 particles) for 100 steps, frames every 10 steps;
/// `output` is extra `[output]` lines.
fn small_scene(dir: &Path, output: &str) -> PathBuf {
    let text = format!(
        "name = \"replay-errors\"\nseed = 1\n[particles]\nspecimen = \"{}/specimens/reduced-6mm\"\n\
         specimen_hash = \"fnv1a64:a8572e52e9fbecdd\"\nimpact_velocity_m_per_s = 200.0\ngap_m = 1e-6\n\
         [target]\nkind = \"static\"\n[integrator]\nscheme = \"gear6\"\ntime_step_s = 3e-9\n[end]\ntime_s = 3e-7\n\
         [output]\nfinal_state = false\n{output}\n",
        env!("CARGO_MANIFEST_DIR")
    );
    cli::write_scene(dir, &text)
}

fn replay(recording: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut c = Command::new(bin());
    c.args(["--threads", "1", "replay"]).arg(recording).arg("--out").arg(out).args(extra);
    c.output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `dir` holds nothing (or does not exist).
fn untouched(dir: &Path) -> bool {
    std::fs::read_dir(dir).map_or(true, |mut d| d.next().is_none())
}

#[test]
fn a_file_that_is_not_mcap_is_refused_before_any_output() {
    let dir = out_dir("replay-errors-not-mcap");
    let mcap = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/corpus/mcap/small.mcap")).unwrap();
    let cases: [(&str, &[u8], &str); 5] = [
        ("hello.mcap", b"hello\n", "is not an MCAP file (it does not start with the MCAP magic bytes 89 4D 43 41"),
        ("empty.mcap", b"", "is empty (0 bytes): not an MCAP file"),
        ("ten.mcap", b"0123456789", "is not an MCAP file"),
        ("magic.mcap", &mcap[..5], "ends after 5 bytes, inside the MCAP magic"),
        ("header.mcap", &mcap[..12], "ends after 12 bytes, inside the MCAP header"),
    ];
    for (name, bytes, says) in cases {
        let file = dir.join(name);
        std::fs::write(&file, bytes).unwrap();
        for partial in [&[][..], &["--partial"][..]] {
            let out = dir.join(format!("out-{name}"));
            let r = replay(&file, &out, partial);
            let err = stderr(&r);
            assert!(!r.status.success(), "{name} {partial:?}: accepted");
            assert!(err.contains(&format!("{} {says}", file.display())), "{name} {partial:?}: {err}");
            assert!(!err.contains("warning: stage") && !err.contains("--partial"), "{name} {partial:?}: {err}");
            assert!(untouched(&out), "{name} {partial:?}: wrote into {}", out.display());
        }
    }
    // The library readers say the same, and recovering such a file writes nothing.
    let e = sonofrag::record::replay::read_messages_from(b"hello\n").unwrap_err().to_string();
    assert!(e.contains("is not an MCAP file"), "{e}");
    let fixed = dir.join("recovered.mcap");
    assert!(sonofrag::record::mcap::recover(&dir.join("hello.mcap"), &fixed).is_err());
    assert!(!fixed.exists() && !sonofrag::record::temporary_path(&fixed).exists());
}

#[test]
fn a_cut_recording_is_refused_with_the_partial_advice_and_nothing_written_then_replays_with_partial() {
    let dir = out_dir("replay-errors-cut");
    let scene = small_scene(&dir, "frame_interval_steps = 10");
    let live = dir.join("live");
    impact(&scene, &live, &["--no-rerun", "--no-analysis"]);
    // Rewritten in 64 kB chunks, as a long run's is in 4 MB ones, and cut in the middle: the
    // chunks before the cut are whole, as in a killed run's .tmp.
    use sonofrag::bus::Stage;
    let messages = sonofrag::record::replay::read_messages(&live.join("run.mcap")).unwrap();
    let chunked = dir.join("chunked.mcap");
    let options = sonofrag::record::mcap::McapOptions { chunk_size: 64 << 10, ..Default::default() };
    let mut rec = Box::new(sonofrag::record::mcap::McapRecorder::create(&chunked, options).unwrap());
    for m in &messages {
        rec.on_message(m).unwrap();
    }
    rec.finish().unwrap();
    let bytes = std::fs::read(&chunked).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();

    let out = dir.join("rp");
    let r = replay(&cut, &out, &["--no-rerun"]);
    let err = stderr(&r);
    assert!(!r.status.success());
    assert!(err.contains("cut short") && err.contains("--partial"), "{err}");
    assert!(!err.contains("warning: stage"), "{err}");
    assert!(untouched(&out), "the refused replay wrote into {}", out.display());

    // The retry the error suggests, into the same folder.
    let ok = sonofrag_ok(&[
        "--threads".as_ref(),
        "1".as_ref(),
        "replay".as_ref(),
        cut.as_os_str(),
        "--partial".as_ref(),
        "--out".as_ref(),
        out.as_os_str(),
        "--no-rerun".as_ref(),
    ]);
    let text = String::from_utf8_lossy(&ok.stdout);
    assert!(text.contains("messages replayed"), "{text}");
    let back = sonofrag::record::replay::read_messages(&out.join("run.mcap")).unwrap();
    assert!(back.len() > 2 && back.len() < messages.len(), "{} of {} messages", back.len(), messages.len());
    assert!(out.join("tables").join("frames.parquet").exists());
}

#[test]
fn a_replay_runs_the_stages_the_recorded_scene_chose() {
    let dir = out_dir("replay-errors-recorders");
    // No frames, no energies, and no analysis or Rerun view: the live run is fine without them.
    let scene =
        small_scene(&dir, "frame_interval_steps = 0\nenergy_interval_steps = 0\nrecorders = [\"mcap\", \"parquet\"]");
    let live = dir.join("live");
    impact(&scene, &live, &[]);
    let out = dir.join("rp");
    let r = replay(&live.join("run.mcap"), &out, &[]);
    assert!(r.status.success(), "{}", stderr(&r));
    assert!(!out.join("run.rrd").exists(), "a Rerun view the live run did not write");
    let tables = parquet_files(&live.join("tables"));
    assert_eq!(parquet_files(&out.join("tables")), tables, "the replay writes the live run's tables");
    for t in &tables {
        let a = std::fs::read(live.join("tables").join(t)).unwrap();
        let b = std::fs::read(out.join("tables").join(t)).unwrap();
        assert!(a == b, "{t} differs between the live run and its replay");
    }

    // Every stage on request: the analysis cannot work without frames, and the error says how
    // to replay without it.
    let all = dir.join("rp-all");
    let r = replay(&live.join("run.mcap"), &all, &["--all-stages"]);
    let err = stderr(&r);
    assert!(!r.status.success(), "{err}");
    assert!(err.contains("analysis-") && err.contains("--no-analysis"), "{err}");
    assert!(all.join("run.rrd").exists());
    let r = replay(&live.join("run.mcap"), &dir.join("rp-all-2"), &["--all-stages", "--no-analysis"]);
    assert!(r.status.success(), "{}", stderr(&r));

    // A recording whose scene chose no stage but the MCAP: nothing to replay, said before any output.
    let only_mcap = small_scene(&dir, "recorders = [\"mcap\"]");
    let live2 = dir.join("live-mcap-only");
    impact(&only_mcap, &live2, &[]);
    let out2 = dir.join("rp-none");
    let r = replay(&live2.join("run.mcap"), &out2, &[]);
    let err = stderr(&r);
    assert!(!r.status.success() && err.contains("--all-stages"), "{err}");
    assert!(untouched(&out2));
}

/// A scene without frames that keeps the default recorders (analysis among them) runs with
/// `impact --no-analysis`, which it once refused; without the flag the refusal names it. Its
/// recording keeps the user's scene, whose analysis stages the recording cannot feed: a replay
/// leaves them out and says so (it once ran them and failed), and --all-stages still asks.
#[test]
fn no_analysis_lets_a_scene_without_frames_run() {
    let dir = out_dir("replay-errors-no-analysis");
    let scene = small_scene(&dir, "frame_interval_steps = 0");
    let refused = dir.join("refused");
    let r = Command::new(bin())
        .args(["--threads", "1", "impact", "--quiet", "--scene"])
        .arg(&scene)
        .arg("--out")
        .arg(&refused)
        .output()
        .unwrap();
    let err = stderr(&r);
    assert!(!r.status.success(), "{err}");
    assert!(err.contains("output.frame_interval_steps") && err.contains("impact --no-analysis"), "{err}");
    assert!(untouched(&refused));

    let live = dir.join("live");
    impact(&scene, &live, &["--no-analysis"]);
    assert!(live.join("run.mcap").is_file());
    let tables = parquet_files(&live.join("tables"));
    assert!(
        !tables.is_empty() && tables.iter().all(|t| !t.starts_with("fragment") && t != "analysis_summary.parquet"),
        "{tables:?}"
    );

    let r = replay(&live.join("run.mcap"), &dir.join("rp"), &[]);
    let err = stderr(&r);
    assert!(r.status.success(), "{err}");
    assert!(err.contains("note: the analysis stages are left out") && err.contains("holds 0 frames"), "{err}");
    assert_eq!(parquet_files(&dir.join("rp").join("tables")), tables, "the live run's tables, no analysis tables");
    let r = replay(&live.join("run.mcap"), &dir.join("rp-mcap"), &["--no-mcap"]);
    assert!(!r.status.success() && stderr(&r).contains("--no-mcap: a replay never writes run.mcap"), "{}", stderr(&r));
    let r = replay(&live.join("run.mcap"), &dir.join("rp-all"), &["--all-stages"]);
    let err = stderr(&r);
    assert!(!r.status.success() && err.contains("--no-analysis"), "{err}");
}
