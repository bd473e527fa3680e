//! `sonofrag sweep`: the point grid and its overrides, the per-realization seeds, the errors of a
//! bad parameter, resuming after an interruption, and the aggregation over realizations.
//! Runs use the reduced specimen (specimens/reduced-6mm) for 3 µs, without .mcap or .rrd.

use std::path::{Path, PathBuf};

use arrow::array::{Array, Float64Array, StringArray, UInt64Array};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use sonofrag::sweep::aggregate::{aggregate, schema_document};
use sonofrag::sweep::{Plan, SweepOptions, claim_out, realization_seed, run_dir, run_sweep, tmp_dir};

mod cli;

const BASE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/reduced-145.toml");

fn temp(name: &str) -> PathBuf {
    cli::out_dir(&format!("sweep-{name}"))
}

/// Writes a sweep file into `dir` with the given parameter entries and realizations.
fn sweep_file(dir: &Path, realizations: usize, parameters: &str) -> PathBuf {
    let text = format!(
        "base_scene = {BASE:?}\nrealizations = {realizations}\nseed = 7\n\n[set]\nend.time_s = 3e-6\n\
         output.recorders = [\"parquet\", \"analysis\"]\noutput.final_state = false\n\n{parameters}"
    );
    let path = dir.join("sweep.toml");
    std::fs::write(&path, text).unwrap();
    path
}

const VELOCITY: &str =
    "[[parameter]]\nkey = \"particles.impact_velocity_m_per_s\"\nlabel = \"v\"\nvalues = [100.0, 200.0]\n";

fn column(path: &Path, name: &str) -> Vec<f64> {
    let b = ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(path).unwrap()).unwrap();
    let mut out = Vec::new();
    for batch in b.build().unwrap() {
        let batch = batch.unwrap();
        let c = batch.column_by_name(name).unwrap_or_else(|| panic!("{}: no {name}", path.display()));
        if let Some(f) = c.as_any().downcast_ref::<Float64Array>() {
            out.extend(f.values().iter().copied());
        } else {
            out.extend(c.as_any().downcast_ref::<UInt64Array>().unwrap().values().iter().map(|&u| u as f64));
        }
    }
    out
}

#[test]
fn grid_overrides_and_seeds() {
    let dir = temp("grid");
    let params = format!(
        "{VELOCITY}\n[[parameter]]\nkey = \"target.period_s\"\nstart = 10e-6\nstop = 30e-6\ncount = 3\n\n\
         [[parameter]]\nkey = \"failure.weibull_shape\"\nvalues = [3.0]\n"
    );
    let path = sweep_file(&dir, 3, &params);
    let plan = Plan::load(&path).unwrap();
    assert_eq!(plan.points.len(), 2 * 3, "Cartesian product of 2 × 3 × 1 values");
    let ids: Vec<&str> = plan.points.iter().map(|p| p.id.as_str()).collect();
    assert_eq!(ids[0], "p000_v100_ps1e-5_ws3");
    assert_eq!(ids[5], "p005_v200_ps3e-5_ws3");
    // The last parameter varies fastest; the values reach the parsed scene.
    for (n, p) in plan.points.iter().enumerate() {
        assert_eq!(p.scene.particles.impact_velocity_m_per_s, [100.0, 200.0][n / 3]);
        let period = [10e-6, 20e-6, 30e-6][n % 3];
        assert!((p.scene.target.period_s - period).abs() < 1e-18, "{} {}", p.scene.target.period_s, period);
        assert_eq!(p.scene.failure.weibull_shape, 3.0);
        // [set] is merged in; the rest of the base scene is kept.
        assert_eq!(p.scene.end.time_s, Some(3e-6));
        assert_eq!(p.scene.end.quiet_time_s, 10e-6);
        assert_eq!(p.scene.name, "reduced-6mm-145");
    }
    assert!(plan.specimen);
    // Seeds: the documented formula, distinct over the whole sweep, the same on every load.
    let again = Plan::load(&path).unwrap();
    let mut seeds = Vec::new();
    for p in &plan.points {
        for k in 0..3 {
            let (scene, text) = plan.scene(p, k);
            assert_eq!(scene.seed, realization_seed(7, p.index, k));
            assert_eq!(scene.seed, again.scene(&again.points[p.index], k).0.seed);
            assert!(scene.particles.random_rotation, "a specimen source is rotated per realization");
            // The recorded scene text parses back to the same seed and rotation.
            let back = sonofrag::scene::Scene::from_toml(&text, "recorded").unwrap();
            assert_eq!((back.seed, back.particles.random_rotation), (scene.seed, true));
            seeds.push(scene.seed);
        }
    }
    seeds.sort();
    seeds.dedup();
    assert_eq!(seeds.len(), 18, "every realization has its own seed");
    assert_ne!(realization_seed(8, 0, 0), realization_seed(7, 0, 0), "the sweep seed enters");
}

#[test]
fn bad_parameters_name_the_field() {
    let dir = temp("bad");
    let unknown = sweep_file(&dir, 1, "[[parameter]]\nkey = \"particles.impact_speed\"\nvalues = [100.0]\n");
    let e = Plan::load(&unknown).unwrap_err().to_string();
    assert!(e.contains("impact_speed") && e.contains("p000"), "{e}");
    // A value out of range: every bad point is reported, each naming field, value and range.
    let range = sweep_file(&dir, 1, "[[parameter]]\nkey = \"failure.weibull_shape\"\nvalues = [-1.0, 3.0, -2.0]\n");
    let e = Plan::load(&range).unwrap_err().to_string();
    assert!(e.starts_with("2 problem(s)"), "{e}");
    assert!(e.contains("failure.weibull_shape = -1") && e.contains("failure.weibull_shape = -2"), "{e}");
    assert!(e.contains("expected"), "the allowed range is stated: {e}");
    // A value of the wrong type.
    let ty = sweep_file(&dir, 1, "[[parameter]]\nkey = \"failure.weibull_shape\"\nvalues = [\"three\"]\n");
    let e = Plan::load(&ty).unwrap_err().to_string();
    assert!(e.contains("failure.weibull_shape") && e.contains("three"), "{e}");
    // Both forms at once, or neither.
    let both = sweep_file(&dir, 1, "[[parameter]]\nkey = \"target.period_s\"\nvalues = [1e-6]\nstart = 1e-6\n");
    let e = Plan::load(&both).unwrap_err().to_string();
    assert!(e.contains("target.period_s") && e.contains("start, stop, count"), "{e}");
    let zero = sweep_file(&dir, 0, VELOCITY);
    assert!(Plan::load(&zero).unwrap_err().to_string().contains("realizations = 0"));
}

#[test]
fn resume_skips_finished_and_redoes_interrupted() {
    let dir = temp("resume");
    let plan = Plan::load(&sweep_file(&dir, 2, VELOCITY)).unwrap();
    let out = dir.join("out");
    let options = SweepOptions { jobs: 2, threads: 2, ..Default::default() };
    let first = run_sweep(&plan, &out, &options).unwrap();
    assert_eq!((first.total, first.ran, first.skipped), (4, 4, 0));
    assert!(first.failed.is_empty(), "{:?}", first.failed);
    let mtime = |d: &Path| std::fs::metadata(d.join("summary.json")).unwrap().modified().unwrap();
    let done = run_dir(&out, &plan.points[0], 0);
    let before = mtime(&done);
    // An interrupted run: its folder is still the temporary, without summary.json.
    let victim = run_dir(&out, &plan.points[1], 1);
    let broken_before = column(&victim.join("tables/analysis_summary.parquet"), "broken_beams");
    let tmp = tmp_dir(&out, &plan.points[1], 1);
    std::fs::rename(&victim, &tmp).unwrap();
    std::fs::remove_file(tmp.join("summary.json")).unwrap();
    let second = run_sweep(&plan, &out, &options).unwrap();
    assert_eq!((second.ran, second.skipped, second.removed_temporaries), (1, 3, 1), "{second:?}");
    assert_eq!(mtime(&done), before, "a finished run is not redone");
    assert!(!tmp.exists() && victim.join("summary.json").is_file());
    // The redone run reproduces the interrupted one (its seed is fixed by the plan).
    assert_eq!(column(&victim.join("tables/analysis_summary.parquet"), "broken_beams"), broken_before);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(victim.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["seed"].as_u64(), Some(plan.seed(1, 1)));
    assert!(
        summary["files"].as_array().unwrap().iter().all(|f| !f.as_str().unwrap().contains(".tmp/")),
        "summary.json names the final paths"
    );
    // A third call has nothing left to do; a different sweep into the same folder is refused.
    let third = run_sweep(&plan, &out, &options).unwrap();
    assert_eq!((third.ran, third.skipped), (0, 4));
    let other = Plan::load(&sweep_file(&dir, 3, VELOCITY)).unwrap();
    assert!(run_sweep(&other, &out, &options).unwrap_err().to_string().contains("another sweep"));
}

#[test]
fn aggregate_means_match_runs_and_job_count() {
    let dir = temp("aggregate");
    let plan = Plan::load(&sweep_file(&dir, 2, VELOCITY)).unwrap();
    let out = dir.join("out");
    run_sweep(&plan, &out, &SweepOptions { jobs: 2, threads: 2, ..Default::default() }).unwrap();
    let files = aggregate(&plan, &out).unwrap().files;
    let points = out.join("aggregate/points.parquet");
    assert_eq!(files[0], points);
    let ids: Vec<String> = {
        let b = ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(&points).unwrap()).unwrap();
        let batch = b.build().unwrap().next().unwrap().unwrap();
        let c = batch.column_by_name("point_id").unwrap().as_any().downcast_ref::<StringArray>().unwrap().clone();
        (0..c.len()).map(|i| c.value(i).to_string()).collect()
    };
    assert_eq!(ids, ["p000_v100", "p001_v200"]);
    assert_eq!(column(&points, "particles.impact_velocity_m_per_s"), [100.0, 200.0]);
    assert_eq!(column(&points, "realizations"), [2.0, 2.0]);
    for metric in ["fragments", "m_max", "broken_beams", "dissipated_j"] {
        let means = column(&points, &format!("{metric}_mean"));
        let stds = column(&points, &format!("{metric}_std"));
        for (n, p) in plan.points.iter().enumerate() {
            let v: Vec<f64> = (0..2)
                .map(|k| column(&run_dir(&out, p, k).join("tables/analysis_summary.parquet"), metric)[0])
                .collect();
            let mean = (v[0] + v[1]) / 2.0;
            // Two values: sample std = |a − b|/√2. Both are sums of two doubles: 1e-12 relative.
            let std = (v[0] - v[1]).abs() / 2f64.sqrt();
            assert!((means[n] - mean).abs() <= 1e-12 * mean.abs().max(1e-300), "{metric} {n}: {} vs {mean}", means[n]);
            assert!((stds[n] - std).abs() <= 1e-12 * mean.abs().max(1e-300), "{metric} {n}: {} vs {std}", stds[n]);
        }
    }
    // Per point: F(m) over both realizations, and the pooled damage map sums the runs' maps.
    let p0 = &plan.points[0];
    let agg = out.join("aggregate").join(&p0.id);
    assert!(agg.join("mass_distribution.parquet").is_file() && agg.join("astrom_fit.parquet").is_file());
    let pooled = column(&agg.join("damage_map_pooled.parquet"), "initial_beams");
    let r0 = column(&run_dir(&out, p0, 0).join("tables/damage_map.parquet"), "initial_beams");
    let r1 = column(&run_dir(&out, p0, 1).join("tables/damage_map.parquet"), "initial_beams");
    let sum: Vec<f64> = r0.iter().zip(&r1).map(|(a, b)| a + b).collect();
    assert_eq!(pooled, sum);
    // One job with two threads gives the same table as two jobs with one thread each.
    let out1 = dir.join("out1");
    run_sweep(&plan, &out1, &SweepOptions { jobs: 1, threads: 2, ..Default::default() }).unwrap();
    aggregate(&plan, &out1).unwrap();
    assert_eq!(std::fs::read(&points).unwrap(), std::fs::read(out1.join("aggregate/points.parquet")).unwrap());
    // The runs of a point deleted: aggregating again leaves none of its old pooled tables (the
    // report would draw them), and keeps a file of the user's there.
    let p1 = &plan.points[1];
    let agg1 = out.join("aggregate").join(&p1.id);
    std::fs::write(agg1.join("notes.txt"), "mine").unwrap();
    std::fs::remove_dir_all(out.join("runs").join(&p1.id)).unwrap();
    aggregate(&plan, &out).unwrap();
    assert_eq!(column(&points, "realizations"), [2.0, 0.0]);
    let left: Vec<_> = std::fs::read_dir(&agg1).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(left, ["notes.txt"], "only the user's file stays");
    std::fs::remove_file(agg1.join("notes.txt")).unwrap();
    aggregate(&plan, &out).unwrap();
    assert!(!agg1.exists(), "an emptied point folder is removed");
    assert!(agg.join("damage_map_pooled.parquet").is_file(), "the other point keeps its tables");
}

#[test]
fn schema_file_matches_the_code() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/schemas/sweep_tables.json");
    if std::env::var_os("SONOFRAG_WRITE_SCHEMAS").is_some() {
        std::fs::write(path, serde_json::to_string_pretty(&schema_document()).unwrap() + "\n").unwrap();
    }
    let file: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    assert_eq!(file, schema_document(), "regenerate schemas/sweep_tables.json from sweep::aggregate::schema_document");
}

/// The command end to end: SIGINT during a sweep stops it (exit 130) with the finished runs
/// kept; the same command again finishes it, running only what was not finished.
#[test]
fn cli_interrupt_then_resume_runs_nothing_twice() {
    use std::process::{Command, Stdio};
    use std::time::{Duration, Instant};
    let dir = temp("cli");
    let file = sweep_file(&dir, 3, "[[parameter]]\nkey = \"particles.impact_velocity_m_per_s\"\nvalues = [150.0]\n");
    let out = dir.join("out");
    let sweep = || {
        let mut c = Command::new(cli::bin());
        c.args(["--threads".as_ref(), "1".as_ref(), "sweep".as_ref(), file.as_os_str()]).args([
            "--out".as_ref(),
            out.as_os_str(),
            "--quiet".as_ref(),
        ]);
        c
    };
    let plan = Plan::load(&file).unwrap();
    let p = &plan.points[0];
    let mut child = sweep().stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let t0 = Instant::now();
    while !run_dir(&out, p, 0).join("summary.json").is_file() {
        assert!(t0.elapsed() < Duration::from_secs(60), "no finished run after 60 s");
        std::thread::sleep(Duration::from_millis(20));
    }
    let pid = nix::unistd::Pid::from_raw(child.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGINT).unwrap();
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "an interrupted sweep exits with 130");
    let finished: Vec<usize> = (0..3).filter(|&k| run_dir(&out, p, k).join("summary.json").is_file()).collect();
    assert!(finished.len() < 3, "the interrupt came before the end");
    let mtime = |k: usize| std::fs::metadata(run_dir(&out, p, k).join("summary.json")).unwrap().modified().unwrap();
    let before: Vec<_> = finished.iter().map(|&k| mtime(k)).collect();
    // The run the interrupt stopped (if one was under way) left a checkpoint: it is continued.
    let checkpointed = (0..3).filter(|&k| tmp_dir(&out, p, k).join("checkpoint.bin").is_file()).count();
    let again = sweep().output().unwrap();
    let stdout = String::from_utf8_lossy(&again.stdout);
    assert!(again.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&again.stderr));
    let expect = format!(
        "{} done now ({checkpointed} continued from a checkpoint), {} already finished",
        3 - finished.len(),
        finished.len()
    );
    assert!(stdout.contains(&expect), "expected {expect:?} in {stdout}");
    for (&k, t) in finished.iter().zip(&before) {
        assert_eq!(mtime(k), *t, "run r{k} finished before the interrupt and was not redone");
    }
    assert!((0..3).all(|k| run_dir(&out, p, k).join("summary.json").is_file() && !tmp_dir(&out, p, k).exists()));
    assert!(out.join("aggregate/points.parquet").is_file());
}

/// All files under `dir`, relative, sorted, with their bytes.
fn tree(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((p.strip_prefix(dir).unwrap().to_path_buf(), std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

/// `--slurm` writes an array with one task per point. Running its script once per task index, as
/// Slurm would (SLURM_ARRAY_TASK_ID set), then the aggregate script, gives the local sweep's
/// aggregate tables byte for byte; a task index out of range is a clear error. (A real one-node
/// Slurm runs the same scripts in CI: tools/slurm/check.sh.)
#[test]
fn slurm_array_tasks_give_the_local_tables() {
    use std::process::Command;
    let dir = temp("slurm");
    let file = sweep_file(&dir, 2, VELOCITY);
    let local = dir.join("local");
    let array = dir.join("array");
    cli::sonofrag_ok(&["sweep".as_ref(), file.as_os_str(), "--out".as_ref(), local.as_os_str(), "--quiet".as_ref()]);
    let out = cli::sonofrag_ok(&[
        "sweep".as_ref(),
        file.as_os_str(),
        "--out".as_ref(),
        array.as_os_str(),
        "--slurm".as_ref(),
        "--slurm-cpus-per-task".as_ref(),
        "1".as_ref(),
        "--slurm-max-parallel".as_ref(),
        "4".as_ref(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("2 array tasks (4 runs)"), "{stdout}");
    let script = std::fs::read_to_string(array.join("slurm/array.sh")).unwrap();
    assert!(script.contains("#SBATCH --array=0-1%4") && script.contains("#SBATCH --cpus-per-task=1"), "{script}");
    assert!(script.contains("--point \"$SLURM_ARRAY_TASK_ID\""), "{script}");
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(array.join("slurm/manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["tasks"][1]["point"], "p001_v200");
    assert!(!array.join("runs/p000_v100").exists(), "--slurm runs nothing");
    let task = |i: &str| {
        Command::new("bash")
            .arg(array.join("slurm/array.sh"))
            .env("SLURM_ARRAY_TASK_ID", i)
            .env("SLURM_CPUS_PER_TASK", "1")
            .output()
            .unwrap()
    };
    // Later tasks first: the order of array tasks is not fixed.
    for i in ["1", "0"] {
        let o = task(i);
        assert!(o.status.success(), "task {i}: {}", String::from_utf8_lossy(&o.stderr));
    }
    let bad = task("2");
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && stderr.contains("--point = 2: allowed 0 to 1"), "{stderr}");
    let o = Command::new("bash").arg(array.join("slurm/aggregate.sh")).output().unwrap();
    assert!(o.status.success(), "aggregate: {}", String::from_utf8_lossy(&o.stderr));
    let (a, b) = (tree(&local.join("aggregate")), tree(&array.join("aggregate")));
    assert_eq!(a.iter().map(|f| &f.0).collect::<Vec<_>>(), b.iter().map(|f| &f.0).collect::<Vec<_>>());
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        assert!(x == y, "aggregate/{} differs between the local and the array sweep", name.display());
    }
    // `sonofrag aggregate` on a folder of another sweep is refused.
    std::fs::create_dir_all(dir.join("other")).unwrap();
    let other = sweep_file(&dir.join("other"), 3, VELOCITY);
    let o = Command::new(cli::bin())
        .args(["aggregate".as_ref(), array.as_os_str(), "--sweep".as_ref(), other.as_os_str()])
        .output()
        .unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("another sweep"));
}

/// A repeated key (the later entry would override the earlier one) and a repeated value (two
/// identical points, `3.0` and `3` alike) are refused, all at once and before anything is written.
#[test]
fn repeated_keys_and_values_are_refused() {
    let dir = temp("repeated");
    let params = format!(
        "{VELOCITY}\n[[parameter]]\nkey = \"particles.impact_velocity_m_per_s\"\nvalues = [130.0]\n\n\
         [[parameter]]\nkey = \"failure.weibull_shape\"\nvalues = [3.0, 4.0, 3]\n"
    );
    let e = Plan::load(&sweep_file(&dir, 1, &params)).unwrap_err().to_string();
    assert!(e.starts_with("2 problem(s)"), "{e}");
    assert!(
        e.contains("parameter[1].key = \"particles.impact_velocity_m_per_s\"") && e.contains("parameter[0]"),
        "{e}"
    );
    assert!(e.contains("failure.weibull_shape") && e.contains("value 3.0 given 2 times (values[0], values[2])"), "{e}");
    // A range from a value to itself repeats it too.
    let range = sweep_file(&dir, 1, "[[parameter]]\nkey = \"target.period_s\"\nstart = 1e-5\nstop = 1e-5\ncount = 3\n");
    let e = Plan::load(&range).unwrap_err().to_string();
    assert!(e.contains("target.period_s") && e.contains("given 3 times"), "{e}");
}

/// plan.json records each point's scene: a restart after [set] or the base scene changed is
/// refused, saying so, and the same sweep is accepted again (plan.json is deterministic).
#[test]
fn restart_with_another_set_or_base_scene_is_refused() {
    let dir = temp("replan");
    let base = dir.join("base.toml");
    let base_text = std::fs::read_to_string(BASE).unwrap().replace(
        "\"../specimens/reduced-6mm\"",
        &format!("{:?}", concat!(env!("CARGO_MANIFEST_DIR"), "/specimens/reduced-6mm")),
    );
    std::fs::write(&base, &base_text).unwrap();
    let write = |set: &str| {
        let path = dir.join("sweep.toml");
        let text = format!(
            "base_scene = \"base.toml\"\nrealizations = 2\nseed = 7\n\n[set]\n{set}\n\
             output.recorders = [\"parquet\", \"analysis\"]\n\n{VELOCITY}"
        );
        std::fs::write(&path, text).unwrap();
        Plan::load(&path).unwrap()
    };
    let out = dir.join("out");
    let plan = write("end.time_s = 3e-6");
    claim_out(&plan, &out).unwrap();
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("plan.json")).unwrap()).unwrap();
    let hashes: Vec<&str> =
        json["points"].as_array().unwrap().iter().map(|p| p["scene_hash"].as_str().unwrap()).collect();
    assert!(hashes.len() == 2 && hashes[0] != hashes[1] && hashes[0].starts_with("fnv1a64:"), "{hashes:?}");
    claim_out(&write("end.time_s = 3e-6"), &out).expect("the same sweep again");
    let e = claim_out(&write("end.time_s = 4e-6"), &out).unwrap_err().to_string();
    assert!(e.contains("another sweep") && e.contains("the scene of point(s) p000_v100, p001_v200"), "{e}");
    assert!(e.contains("[set] or the base scene changed"), "{e}");
    std::fs::write(&base, base_text.replace("gap_m = 1e-6", "gap_m = 2e-6")).unwrap();
    let e = claim_out(&write("end.time_s = 3e-6"), &out).unwrap_err().to_string();
    assert!(e.contains("the scene of point(s) p000_v100, p001_v200"), "{e}");
}

/// Realizations are bounded (1 … 100 000 per point, 10⁶ runs in all), before anything is
/// allocated: a typo such as 1e11 is an error at once.
#[test]
fn realizations_and_runs_are_bounded() {
    let dir = temp("bounds");
    let e = Plan::load(&sweep_file(&dir, 100_000_000_000, VELOCITY)).unwrap_err().to_string();
    assert!(e.contains("realizations = 100000000000: expected 1 … 100000"), "{e}");
    let e = Plan::load(&sweep_file(&dir, 100_000, "[[parameter]]\nkey = \"target.period_s\"\nvalues = [1e-5, 2e-5, 3e-5, 4e-5, 5e-5, 6e-5, 7e-5, 8e-5, 9e-5, 1e-4, 2e-4]\n")).unwrap_err().to_string();
    assert!(e.contains("100000 × 11 = 1100000 runs: expected at most 1000000"), "{e}");
    let huge = "[[parameter]]\nkey = \"target.period_s\"\nstart = 1e-5\nstop = 2e-5\ncount = 1000000000000\n";
    let e = Plan::load(&sweep_file(&dir, 1, huge)).unwrap_err().to_string();
    assert!(e.contains("count = 1000000000000: expected at most 1000000"), "{e}");
}

/// A point whose scene does not build (here: a time step above the critical one) fails the sweep
/// before its first run, with every such point reported, and nothing is written to OUT.
#[test]
fn scene_build_failures_are_reported_before_anything_runs() {
    let dir = temp("build");
    let file = sweep_file(&dir, 1, "[[parameter]]\nkey = \"integrator.time_step_s\"\nvalues = [3e-9, 5e-8, 6e-8]\n");
    let plan = Plan::load(&file).unwrap();
    let out = dir.join("out");
    let e =
        run_sweep(&plan, &out, &SweepOptions { jobs: 1, threads: 1, ..Default::default() }).unwrap_err().to_string();
    assert!(e.starts_with("2 problem(s)") && e.contains("p001_") && e.contains("p002_"), "{e}");
    assert!(e.contains("critical time step"), "{e}");
    assert!(!out.exists(), "nothing written");
    let options = sonofrag::sweep::slurm::SlurmOptions {
        partition: None,
        time_limit: "01:00:00".into(),
        cpus_per_task: 1,
        jobs_per_task: 1,
        max_parallel: None,
        binary: cli::bin().into(),
    };
    let e = sonofrag::sweep::slurm::write_job(&plan, &file, &out, &options).unwrap_err().to_string();
    assert!(e.contains("p001_") && e.contains("p002_"), "{e}");
    assert!(!out.exists(), "--slurm wrote nothing either");
}

/// `--jobs` (1 … the worker threads) and `--point` are checked before OUT is claimed.
#[test]
fn jobs_and_point_are_checked_first() {
    let dir = temp("jobs");
    let file = sweep_file(&dir, 1, VELOCITY);
    let plan = Plan::load(&file).unwrap();
    let out = dir.join("out");
    let run =
        |jobs, only_point| run_sweep(&plan, &out, &SweepOptions { jobs, threads: 2, only_point, ..Default::default() });
    let e = run(0, None).unwrap_err().to_string();
    assert!(e.contains("--jobs = 0: allowed 1 to 2"), "{e}");
    let e = run(3, None).unwrap_err().to_string();
    assert!(e.contains("--jobs = 3: allowed 1 to 2"), "{e}");
    let e = run(1, Some(2)).unwrap_err().to_string();
    assert!(e.contains("--point = 2: allowed 0 to 1"), "{e}");
    assert!(!out.exists(), "nothing written");
    // The command: the worker threads are --threads.
    let o = std::process::Command::new(cli::bin())
        .args([
            "--threads".as_ref(),
            "1".as_ref(),
            "sweep".as_ref(),
            file.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
        ])
        .args(["--jobs", "2", "--quiet"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && stderr.contains("--jobs = 2: allowed 1 to 1"), "{stderr}");
    assert!(!out.exists(), "nothing written");
}

/// A bad sweep file is named once; an unknown key of [set] is reported once, by its path.
#[test]
fn parse_errors_name_the_file_and_the_set_key_once() {
    let dir = temp("parse");
    let path = dir.join("sweep.toml");
    std::fs::write(&path, format!("base_scene = {BASE:?}\nrealizations = 1\nrealisations = 2\n")).unwrap();
    let o = std::process::Command::new(cli::bin())
        .args(["sweep".as_ref(), path.as_os_str(), "--out".as_ref(), dir.join("out").as_os_str()])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && stderr.contains("realisations"), "{stderr}");
    assert_eq!(stderr.matches("sweep.toml").count(), 1, "{stderr}");
    // sweep_file puts the parameters right after [set]: the typo line lands in [set].
    let typo = sweep_file(&dir, 1, &format!("end.max_tme_s = 1e-5\n{VELOCITY}"));
    let e = Plan::load(&typo).unwrap_err().to_string();
    assert!(e.starts_with("1 problem(s)") && e.contains("set.end.max_tme_s: unknown field `max_tme_s`"), "{e}");
}
