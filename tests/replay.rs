//! `sonofrag impact` then `sonofrag replay` on a small breaking scene: the tables written live
//! and from the recording are byte-identical, and the outside readers (Python mcap, pyarrow,
//! duckdb) read every channel and table with its schema and units.

mod cli;

use std::ffi::OsStr;

use cli::{impact, out_dir, parquet_files, python, python_tool, small_breaking_scene, sonofrag_ok, write_scene};

#[test]
fn live_and_replayed_tables_are_byte_identical() {
    let dir = out_dir("replay");
    // 3 µs: contact at ≈ 7 ns, the first beams break about 1 µs later.
    let scene = write_scene(&dir, &small_breaking_scene("time_s = 3e-6", ""));
    let live = dir.join("live");
    let stdout = impact(&scene, &live, &["--no-rerun"]);
    // The CLI says where each output went and how to open it.
    assert!(stdout.contains("run.mcap") && stdout.contains("duckdb -c") && stdout.contains("energies.parquet"));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(live.join("summary.json")).unwrap()).unwrap();
    let broken = summary["broken_beams"].as_u64().unwrap();
    assert!(broken > 0, "the scene must break beams for the test to mean anything");
    assert_eq!(summary["end_reason"], "time_reached");
    assert!(summary["backpressure_wait_s"].as_f64().unwrap() >= 0.0);
    assert_eq!(summary["messages"]["beam_failed"].as_u64(), Some(broken));

    let replayed = dir.join("replayed");
    let out = sonofrag_ok(&[
        "replay".as_ref(),
        live.join("run.mcap").as_os_str(),
        "--out".as_ref(),
        replayed.as_os_str(),
        "--no-rerun".as_ref(),
    ]);
    eprintln!("{}", String::from_utf8_lossy(&out.stdout));
    assert!(!replayed.join("run.mcap").exists(), "replay never rewrites the recording");

    let tables = parquet_files(&live.join("tables"));
    // The recorder's five tables and every analysis table (issue 5: live equals replay).
    for spec in sonofrag::record::parquet::TABLES
        .iter()
        .chain(sonofrag::analysis::tables::TABLES.iter().filter(|s| s.name != "fragments_touching"))
    {
        assert!(tables.contains(&format!("{}.parquet", spec.name)), "{} missing from {tables:?}", spec.name);
    }
    assert_eq!(parquet_files(&replayed.join("tables")), tables);
    for t in &tables {
        let a = std::fs::read(live.join("tables").join(t)).unwrap();
        let b = std::fs::read(replayed.join("tables").join(t)).unwrap();
        assert!(a == b, "{t} differs between the live run and its replay");
    }
    eprintln!("{} tables byte-identical; {broken} beams broke", tables.len());

    if let Some(py) = python("live_and_replayed_tables_are_byte_identical") {
        let text = python_tool(
            &py,
            "check_mcap.py",
            &[
                live.join("run.mcap").as_os_str(),
                "--tables".as_ref(),
                live.join("tables").as_os_str(),
                "--end-reason".as_ref(),
                OsStr::new("time_reached"),
            ],
        );
        assert!(text.contains("decoded through their stored schemas"));
        assert!(text.contains("units present on every column"));
    }
}

#[test]
fn replay_of_a_missing_or_damaged_file_is_a_clear_error() {
    let dir = out_dir("replay-bad");
    let bad = dir.join("run.mcap");
    std::fs::write(&bad, b"not an mcap file").unwrap();
    let out = std::process::Command::new(cli::bin())
        .args(["replay".as_ref(), bad.as_os_str(), "--out".as_ref(), dir.join("o").as_os_str()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    // Not an MCAP file at all: --partial would not help, and nothing is written.
    assert!(err.contains("run.mcap is not an MCAP file") && !err.contains("--partial"), "{err}");
    assert!(!dir.join("o").exists());
}
