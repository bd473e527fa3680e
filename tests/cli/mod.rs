//! Shared by the tests that drive the built `sonofrag` binary (replay, interrupt, rerun): the
//! binary, a fresh output folder, the small breaking scene and the Python readers.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

#[path = "../common/scene_text.rs"]
mod scene_text;
use scene_text::lattice_ball_scene;

/// The built binary.
pub fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_sonofrag")
}

/// An empty folder for one test's outputs.
pub fn out_dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("cli").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A lattice ball of 8.4 mm (2 103 particles, 5 730 beams) at 145 m/s on a static plate: beams
/// start to break within the first µs of contact (347 by 3 µs). `end` is the `[end]` section, `output` extra
/// `[output]` lines.
pub fn small_breaking_scene(end: &str, output: &str) -> String {
    let tail = format!(
        "
[end]
{end}

[output]
frame_interval_s = 0.5e-6
energy_interval_steps = 20
target_interval_steps = 10
{output}
"
    );
    lattice_ball_scene("small-breaking-ball", 3, 8.4e-3, 145.0, &tail)
}

/// Writes `text` to `dir/scene.toml` and returns the path.
pub fn write_scene(dir: &Path, text: &str) -> PathBuf {
    let p = dir.join("scene.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// Runs the binary with `args`; panics with its output unless it exits 0.
pub fn sonofrag_ok(args: &[&std::ffi::OsStr]) -> Output {
    let out = Command::new(bin()).args(args).output().unwrap();
    if !out.status.success() {
        panic!(
            "sonofrag {:?} failed ({}):\n{}{}",
            args,
            out.status,
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    out
}

/// `sonofrag impact --scene SCENE --out OUT --quiet EXTRA…`; returns its stdout (echoed).
pub fn impact(scene: &Path, out: &Path, extra: &[&str]) -> String {
    let mut args: Vec<&std::ffi::OsStr> =
        vec!["impact".as_ref(), "--scene".as_ref(), scene.as_os_str(), "--out".as_ref(), out.as_os_str()];
    args.push("--quiet".as_ref());
    args.extend(extra.iter().map(std::ffi::OsStr::new));
    let stdout = String::from_utf8_lossy(&sonofrag_ok(&args).stdout).into_owned();
    eprintln!("{stdout}");
    stdout
}

/// The Python with the readers (.ci/run makes it and sets SONOFRAG_PYTHON). `None`, with a
/// message, only when SONOFRAG_PYTHON is unset; set but missing is a failure.
pub fn python(test: &str) -> Option<PathBuf> {
    match std::env::var_os("SONOFRAG_PYTHON") {
        None => {
            if std::env::var_os("CI").is_some() {
                panic!("{test}: CI is set but SONOFRAG_PYTHON is not: run the tests through .ci/run");
            }
            eprintln!("{test}: SKIPPING the Python reader checks: SONOFRAG_PYTHON is unset (.ci/run sets it)");
            None
        }
        Some(p) => {
            let p = PathBuf::from(p);
            assert!(p.exists(), "SONOFRAG_PYTHON={} does not exist: run .ci/run", p.display());
            Some(p)
        }
    }
}

/// Runs `python tools/<script> args…`; panics with its output unless it exits 0.
pub fn python_tool(py: &Path, script: &str, args: &[&std::ffi::OsStr]) -> String {
    let out = Command::new(py)
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tools").join(script))
        .args(args)
        .output()
        .unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    eprintln!("{text}");
    assert!(out.status.success(), "tools/{script} failed:\n{text}");
    text
}

/// Every `*.parquet` in `dir`, sorted by name.
pub fn parquet_files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".parquet"))
        .collect();
    v.sort();
    v
}

/// Writes a sweep file `text` into `dir`, runs it (one job, two threads) into `dir/out` and
/// aggregates it; returns the output folder.
pub fn run_sweep_text(dir: &Path, text: &str) -> PathBuf {
    use sonofrag::sweep::{Plan, SweepOptions, aggregate::aggregate, run_sweep};
    let file = dir.join("sweep.toml");
    std::fs::write(&file, text).unwrap();
    let plan = Plan::load(&file).unwrap();
    let out = dir.join("out");
    let report = run_sweep(&plan, &out, &SweepOptions { jobs: 1, threads: 2, ..Default::default() }).unwrap();
    assert!(report.failed.is_empty(), "{:?}", report.failed);
    aggregate(&plan, &out).unwrap();
    out
}
