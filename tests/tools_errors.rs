//! The tool commands (`specimen`, `modes`, `calibrate`, `bench`) on bad or awkward input: the
//! built binary on tiny specimens (1 and 2 mm balls, built here in a second), each case a
//! clear error naming the option, or a result, never a panic (exit code 101) and never work
//! thrown away.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

fn root() -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR")).join("tools_errors")
}

/// A fresh folder for one test.
fn dir(name: &str) -> PathBuf {
    let d = root().join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs the binary on one thread; (exit code, stdout, stderr).
fn run(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_sonofrag")).arg("--threads").arg("1").args(args).output().unwrap();
    let code = out.status.code().unwrap_or(-1);
    let (so, se) =
        (String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr).into_owned());
    assert_ne!(code, 101, "panic on {args:?}:\n{se}");
    (code, so, se)
}

fn fails_with(args: &[&str], needles: &[&str]) -> String {
    let (code, so, se) = run(args);
    assert_eq!(code, 1, "{args:?} should fail:\n{so}\n{se}");
    for n in needles {
        assert!(se.contains(n), "{args:?}: {n:?} missing from:\n{se}");
    }
    se
}

/// A ball of `diameter_m` built once per test binary (1 mm: 6 particles; 2 mm: 51).
fn ball(diameter_m: &'static str) -> PathBuf {
    static BALLS: OnceLock<std::sync::Mutex<std::collections::HashMap<&'static str, PathBuf>>> = OnceLock::new();
    let mut balls = BALLS.get_or_init(Default::default).lock().unwrap_or_else(|e| e.into_inner());
    balls
        .entry(diameter_m)
        .or_insert_with(|| {
            let d = root().join(format!("ball-{diameter_m}"));
            let _ = std::fs::remove_dir_all(&d);
            let (code, _, se) = run(&["specimen", "--diameter-m", diameter_m, "--quiet", "--out", d.to_str().unwrap()]);
            assert_eq!(code, 0, "{se}");
            d
        })
        .clone()
}

/// A scene of the ball at 145 m/s on a static plate, in `dir`.
fn scene(dir: &Path, specimen: &Path) -> PathBuf {
    let path = dir.join("scene.toml");
    std::fs::write(
        &path,
        format!(
            "name = \"tiny\"\n[particles]\nspecimen = {:?}\nimpact_velocity_m_per_s = 145.0\ngap_m = 1e-6\n\
             [target]\nkind = \"static\"\n[integrator]\nscheme = \"gear6\"\ntime_step_s = 3e-9\n[end]\nquiet_time_s = 1e-6\nmax_time_s = 2e-6\n",
            specimen.display().to_string()
        ),
    )
    .unwrap();
    path
}

fn frequencies(csv: &Path) -> Vec<f64> {
    std::fs::read_to_string(csv)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
        .collect()
}

/// Defect 1: faer's Krylov solver panicked once the requested subspace reached the matrix size
/// (any count on a tiny ball); small systems now take a dense solve with the same result.
#[test]
fn modes_of_small_systems_and_many_modes() {
    let d = dir("modes");
    let (code, _, se) = run(&["modes", ball("1e-3").to_str().unwrap(), "--count", "1"]);
    assert_eq!(code, 0, "{se}");
    let s2 = ball("2e-3");
    let (sparse, dense) = (d.join("sparse"), d.join("dense"));
    let (code, _, se) = run(&["modes", s2.to_str().unwrap(), "--count", "20", "--out", sparse.to_str().unwrap()]);
    assert_eq!(code, 0, "{se}");
    // 150 of 306 DOF: beyond the Krylov basis (2·(150 + 75) ≥ 306), so the dense path.
    let (code, _, se) = run(&["modes", s2.to_str().unwrap(), "--count", "150", "--out", dense.to_str().unwrap()]);
    assert_eq!(code, 0, "{se}");
    let (fs, fd) = (frequencies(&sparse.join("modes.csv")), frequencies(&dense.join("modes.csv")));
    assert_eq!((fs.len(), fd.len()), (20, 150));
    for (a, b) in fs.iter().zip(&fd) {
        assert!((a / b - 1.0).abs() < 1e-8, "sparse {a} against dense {b}");
    }
    // Each report names the factorisation that ran: the dense path has no sparse factor.
    let md = |d: &Path| std::fs::read_to_string(d.join("modes.md")).unwrap();
    let (md_sparse, md_dense) = (md(&sparse), md(&dense));
    assert!(md_sparse.contains("Cholesky factor"), "{md_sparse}");
    assert!(md_dense.contains("dense path (306 DOF)") && !md_dense.contains("Cholesky factor"), "{md_dense}");
    fails_with(&["modes", s2.to_str().unwrap(), "--count", "301"], &["--count", "301", "at most 300"]);
    // A refusal known only after loading leaves no empty --out folder behind.
    let refused = d.join("refused");
    fails_with(&["modes", s2.to_str().unwrap(), "--count", "301", "--out", refused.to_str().unwrap()], &["--count"]);
    assert!(!refused.exists(), "an empty --out folder was left behind");
}

/// Defect 2: `--out` is checked before the work, naming the option and what is wrong.
#[test]
fn out_is_checked_before_the_work() {
    let d = dir("out");
    let file = d.join("afile");
    std::fs::write(&file, "keep").unwrap();
    let (f, below) = (file.to_str().unwrap().to_string(), file.join("x").to_str().unwrap().to_string());
    fails_with(&["specimen", "--diameter-m", "1e-3", "--quiet", "--out", &f], &["--out", "exists and is not a folder"]);
    fails_with(&["specimen", "--diameter-m", "1e-3", "--quiet", "--out", &below], &["is a file, not a folder"]);
    let s1 = ball("1e-3");
    let s1 = s1.to_str().unwrap();
    let se = fails_with(&["modes", s1, "--out", &f], &["--out", "exists and is not a folder"]);
    assert!(!se.contains("File exists"), "{se}");
    let json = file.join("x.json");
    fails_with(
        &["calibrate", "--ball", s1, "--only", "contact", "--out", json.to_str().unwrap()],
        &["--out", "is a file, not a folder"],
    );
    let (code, so, se) =
        run(&["calibrate", "--ball", s1, "--only", "contact", "--quiet", "--out", d.to_str().unwrap()]);
    assert_eq!(code, 1, "{so}{se}");
    assert!(se.contains("is a folder") && !so.contains("contact time"), "refused before the run:\n{so}\n{se}");
    let sc = scene(&d, Path::new(s1));
    let sc = sc.to_str().unwrap();
    for case in [
        vec!["bench", "split", "--scene", sc, "--steps", "5", "--warm-up", "0", "--out", &f],
        vec!["bench", "size", "--sizes", "20", "--steps", "5", "--out", &f],
        vec!["bench", "speed-error", "--scene", sc, "--duration-s", "1e-6", "--dt-min-s", "2e-9", "--out", &f],
    ] {
        let se = fails_with(&case, &["--out", "exists and is not a folder"]);
        assert!(!se.contains("dt ="), "no run before the check: {se}");
    }
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "keep");
}

/// Defects 3 and 4: a ball too small for the wave-speed fit band says so (before the run, from
/// its geometry), and with every check asked for, the contact check that did finish is written
/// and printed beside the failed wave check, with a non-zero exit.
#[test]
fn calibrate_keeps_finished_checks_and_explains_the_wave_band() {
    let d = dir("calibrate");
    let s2 = ball("2e-3");
    let s2 = s2.to_str().unwrap();
    fails_with(
        &["calibrate", "--ball", s2, "--only", "wave", "--quiet"],
        &["too small for the wave-speed fit", "station(s)", "at least 3"],
    );
    let json = d.join("cal.json");
    // No --bar: only the ball's checks (tension would need it) — ask for them explicitly.
    let (code, so, se) =
        run(&["calibrate", "--ball", s2, "--only", "contact", "--quiet", "--out", json.to_str().unwrap()]);
    assert_eq!(code, 0, "{so}{se}");
    assert!(so.contains("contact time"), "{so}");
    let _ = std::fs::remove_file(&json);
    // Wave and contact together (tension needs a bar: a tiny one from a recipe).
    let recipe = d.join("bar.toml");
    std::fs::write(&recipe, "shape = \"bar\"\nbar_size_m = [3e-3, 1.5e-3, 1.5e-3]\n").unwrap();
    let bar = d.join("bar");
    let (code, _, se) =
        run(&["specimen", "--recipe", recipe.to_str().unwrap(), "--quiet", "--out", bar.to_str().unwrap()]);
    assert_eq!(code, 0, "{se}");
    let (code, so, se) =
        run(&["calibrate", "--ball", s2, "--bar", bar.to_str().unwrap(), "--quiet", "--out", json.to_str().unwrap()]);
    assert_eq!(code, 1, "{so}{se}");
    assert!(se.contains("wave") && se.contains("too small for the wave-speed fit"), "{se}");
    assert!(se.contains("contact time") && se.contains(json.to_str().unwrap()), "{se}");
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(report["contact_time"]["contact_time_s"]["measured"].as_f64().unwrap() > 0.0, "{report}");
    assert!(report["wave"].is_null());
    let failed = report["failed"].as_array().unwrap();
    assert!(failed.iter().any(|f| f["check"] == "wave"), "{report}");
}

/// Defects 5, 6, 7: the ball diameter's real range, checked first and printed readably; recipe
/// errors name the fields that led to them; `--diameter-m` is refused for a bar.
#[test]
fn specimen_sizes_and_recipe_fields() {
    let d = dir("specimen");
    let out = d.join("s");
    let out = out.to_str().unwrap();
    for v in ["10", "5e-4"] {
        fails_with(
            &["specimen", "--diameter-m", v, "--quiet", "--out", out],
            &["--diameter-m", "[1.000e-3, 9.048e-1] m"],
        );
    }
    let se = fails_with(&["specimen", "--diameter-m", "1e300", "--quiet", "--out", out], &["1e300"]);
    assert!(!se.contains("0000000000"), "{se}");
    fails_with(
        &["specimen", "--shape", "bar", "--diameter-m", "1e-2", "--quiet", "--out", out],
        &["--diameter-m", "--shape bar"],
    );
    for (field, text) in [
        ("agglomerate_margin_d1", "diameter_m = 2e-3\nagglomerate_margin_d1 = 0\n"),
        ("agglomerate_solid_fraction_estimate", "diameter_m = 2e-3\nagglomerate_solid_fraction_estimate = 0.3\n"),
    ] {
        let recipe = d.join(format!("{field}.toml"));
        std::fs::write(&recipe, text).unwrap();
        let se = fails_with(&["specimen", "--recipe", recipe.to_str().unwrap(), "--quiet", "--out", out], &[field]);
        assert!(!se.contains("invalid lattice_sites_per_side"), "{se}");
    }
    assert!(!Path::new(out).join("particles.arrow").exists());
}

/// Defects 10, 11, 12: bench counts and factors are bounded before any work; an export without
/// bonds is refused; repeated schemes and a duration below the time step are refused; a short
/// run's CPU time is not printed as 0.
#[test]
fn bench_bounds_and_exports() {
    let d = dir("bench");
    let s1 = ball("1e-3");
    let sc = scene(&d, &s1);
    let sc = sc.to_str().unwrap();
    let out = d.join("o");
    let out = out.to_str().unwrap();
    let huge = "18446744073709551615";
    fails_with(&["bench", "split", "--scene", sc, "--warm-up", huge, "--out", out], &["--warm-up", "10000000"]);
    fails_with(&["bench", "size", "--steps", huge, "--out", out], &["--steps", "10000000"]);
    fails_with(&["bench", "lammps-export", "--scene", sc, "--steps", huge, "--out", out], &["--steps"]);
    fails_with(
        &["bench", "speed-error", "--scene", sc, "--dt-factor", "1.0000001", "--out", out],
        &["--dt-factor", "at most 50"],
    );
    fails_with(
        &["bench", "speed-error", "--scene", sc, "--schemes", "verlet,verlet", "--out", out],
        &["--schemes", "twice"],
    );
    fails_with(
        &["bench", "speed-error", "--scene", sc, "--duration-s", "1e-12", "--dt-min-s", "1e-12", "--out", out],
        &["--duration-s", "at least 2 steps"],
    );
    assert!(!Path::new(out).exists(), "nothing created by refused benches");
    let spheres = d.join("spheres.toml");
    std::fs::write(
        &spheres,
        "name = \"two\"\n[[particles.sphere]]\nradius_m = 0.25e-3\nposition_m = [0.0, 0.0, 1e-3]\n\
         [[particles.sphere]]\nradius_m = 0.25e-3\nposition_m = [0.0, 0.0, 2e-3]\n[target]\nkind = \"static\"\n",
    )
    .unwrap();
    fails_with(&["bench", "lammps-export", "--scene", spheres.to_str().unwrap(), "--out", out], &["no beams"]);
    let (code, so, se) = run(&["bench", "split", "--scene", sc, "--steps", "3", "--warm-up", "0", "--out", out]);
    assert_eq!(code, 0, "{se}");
    // Three steps of six particles take far less than the 10 ms clock tick of the CPU time, but
    // a loaded machine may still see one tick: either way the line must not read "0.000 ms".
    let cpu = so.lines().find(|l| l.starts_with("CPU time of all threads per step:")).expect("a CPU time line");
    assert!(cpu.contains("below the 10 ms clock resolution") || !cpu.contains(" 0.000 ms"), "{so}");
}

/// `bench threads` measures every count of its `--counts` list even though `run` passes the
/// global `--threads 1`: the global option once replaced the list (both were named "threads").
#[test]
fn bench_threads_keeps_its_list_under_global_threads() {
    let d = dir("bench-threads");
    let s1 = ball("1e-3");
    let sc = scene(&d, &s1);
    let out = d.join("o");
    let (code, _, se) = run(&[
        "bench",
        "threads",
        "--scene",
        sc.to_str().unwrap(),
        "--counts",
        "1,2,3",
        "--steps",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{se}");
    let csv = std::fs::read_to_string(out.join("threads.csv")).unwrap();
    let counts: Vec<&str> = csv.lines().skip(1).map(|l| l.split(',').next().unwrap()).collect();
    assert_eq!(counts, ["1", "2", "3"], "{csv}");
    fails_with(&["bench", "threads", "--counts", "0", "--out", out.to_str().unwrap()], &["--counts", "0", "1 to 1024"]);
}

/// Defect 12: calibrate's errors name the command-line option.
#[test]
fn calibrate_options_name_the_flag() {
    let s1 = ball("1e-3");
    fails_with(
        &["calibrate", "--ball", s1.to_str().unwrap(), "--only", "contact", "--impact-velocity-m-per-s=-1"],
        &["--impact-velocity-m-per-s", "-1"],
    );
    fails_with(
        &["calibrate", "--ball", s1.to_str().unwrap(), "--only", "wave", "--wave-threshold-fraction=2"],
        &["--wave-threshold-fraction"],
    );
}

/// A closed pipe or a full device on stdout (`sonofrag check s.toml | head -0`, `> /dev/full`)
/// once made every command panic (exit 101) in println! after its work: the report is dropped
/// (a full device says so on stderr) and the command's own exit status stands.
#[test]
fn a_closed_or_full_stdout_is_no_panic() {
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/reduced-145.toml");
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let out = Command::new(env!("CARGO_BIN_EXE_sonofrag"))
        .args(["--threads", "1", "check", scene])
        .stdout(writer)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    if let Ok(full) = std::fs::OpenOptions::new().write(true).open("/dev/full") {
        let out = Command::new(env!("CARGO_BIN_EXE_sonofrag"))
            .args(["--threads", "1", "check", scene])
            .stdout(full)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(0), "{err}");
        assert!(err.contains("could not be written to stdout"), "{err}");
    }
}
