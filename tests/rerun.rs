//! The Rerun stage through the CLI: `sonofrag impact` writes `run.rrd`, which the Rerun
//! command-line tool of the matching pip package (`rerun-sdk==0.36.3`) verifies and lists with
//! the expected entities (tools/check_rrd.py); `replay` writes it afresh from the recording.

#![cfg(feature = "rerun")]

mod cli;

use cli::{impact, out_dir, python, python_tool, small_breaking_scene, sonofrag_ok, write_scene};

#[test]
fn impact_and_replay_write_an_rrd_that_the_rerun_cli_reads() {
    let dir = out_dir("rerun");
    let scene = write_scene(&dir, &small_breaking_scene("time_s = 3e-6", "recorders = [\"mcap\", \"rerun\"]"));
    let live = dir.join("live");
    let stdout = impact(&scene, &live, &[]);
    assert!(stdout.contains(&format!("rerun {}", live.join("run.rrd").display())), "the CLI says how to open it");
    assert!(!live.join("tables").exists(), "output.recorders without parquet writes no tables");
    let rrd = std::fs::metadata(live.join("run.rrd")).unwrap().len();
    assert!(rrd > 10_000, "run.rrd is only {rrd} bytes");
    assert!(!live.join("run.rrd.tmp").exists());

    let replayed = dir.join("replayed");
    sonofrag_ok(&[
        "replay".as_ref(),
        live.join("run.mcap").as_os_str(),
        "--out".as_ref(),
        replayed.as_os_str(),
        "--no-parquet".as_ref(),
    ]);
    assert!(replayed.join("run.rrd").exists());

    if let Some(py) = python("impact_and_replay_write_an_rrd_that_the_rerun_cli_reads") {
        for f in [live.join("run.rrd"), replayed.join("run.rrd")] {
            let text = python_tool(&py, "check_rrd.py", &[f.as_os_str()]);
            assert!(text.contains("rrd verify passed"));
        }
    }
}
