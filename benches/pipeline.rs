//! `cargo bench --profile quick --bench pipeline`: the cost of the recorders to the simulation.
//!
//! The bonded lattice ball of benches/step.rs (D = 18 mm, 22 575 particles, 64 806 beams) at
//! 145 m/s on a static plate, dt = 3 ns, run through `sonofrag::run::run` with the default
//! `[output]` cadences (a frame every 2 µs, energies every 100 steps, the plate every 10) and
//! (a) every recorder on (MCAP, Parquet, Rerun), (b) none. Prints the simulation loop's steps per
//! second for both (medians of interleaved repeats; "none" still runs the tap, which samples the
//! energies at the same cadence, so the difference is the recorders' cost), the wait on backpressure, the time the stages
//! needed after the loop to finish their files, and the recording size per simulated µs.
//!
//! `SONOFRAG_BENCH_STEPS` (default 1500) sets the steps per run, `SONOFRAG_BENCH_REPEATS`
//! (default 4) the repeats of each configuration, run in ABBA order.

use std::path::Path;

use sonofrag::run::{OutputSelection, RunOptions, RunSummary, run};
use sonofrag::scene::Scene;

fn scene(steps: u64) -> String {
    format!(
        r#"
        name = "bench-pipeline-lattice-ball"
        [particles]
        impact_velocity_m_per_s = 145.0
        [particles.lattice_ball]
        diameter_m = 18e-3
        spacing_m = 0.5e-3
        [target]
        kind = "static"
        [integrator]
        scheme = "gear6"
        time_step_s = 3e-9
        [end]
        time_s = {}
        "#,
        steps as f64 * 3e-9
    )
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn size(path: &Path) -> u64 {
    match std::fs::metadata(path) {
        Ok(m) if m.is_dir() => std::fs::read_dir(path).unwrap().filter_map(|e| e.ok()).map(|e| size(&e.path())).sum(),
        Ok(m) => m.len(),
        Err(_) => 0,
    }
}

/// CPU time of this process, all threads, from /proc/self/stat (Linux; clock ticks of 10 ms) \[s].
fn cpu_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let fields: Vec<&str> = stat.rsplit(')').next().unwrap_or("").split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|f| f.parse::<f64>().ok()).unwrap_or(f64::NAN);
    // After the ")" the state is field 0, so utime (field 14 of the whole line) is 11, stime 12.
    (ticks(11) + ticks(12)) / 100.0
}

fn main() {
    let env = |k: &str, d: u64| std::env::var(k).ok().and_then(|s| s.parse().ok()).unwrap_or(d);
    let steps = env("SONOFRAG_BENCH_STEPS", 1500);
    let repeats = env("SONOFRAG_BENCH_REPEATS", 4);
    let s = Scene::from_toml(&scene(steps), "bench").expect("bench scene");
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("bench-pipeline");
    println!("threads: {}; {steps} steps per run, {repeats} interleaved repeats", rayon::current_num_threads());
    let mut none = Vec::new();
    let mut all = Vec::new();
    let (mut cpu_none, mut cpu_all) = (Vec::new(), Vec::new());
    let mut last: Option<(RunSummary, Vec<(&str, u64)>)> = None;
    for r in 0..repeats {
        // ABBA order, so that a drift of the machine's load affects both configurations alike.
        let mut order = [("none", OutputSelection::none()), ("all", OutputSelection::default())];
        if r % 2 == 1 {
            order.reverse();
        }
        for (label, selection) in order {
            let _ = std::fs::remove_dir_all(&out);
            let options = RunOptions { out_dir: Some(out.clone()), outputs: Some(selection), ..RunOptions::default() };
            let cpu0 = cpu_s();
            let summary = run(&s, &options).expect("bench run");
            let cpu_per_step_ms = (cpu_s() - cpu0) * 1e3 / summary.steps as f64;
            assert!(summary.stage_faults.is_empty(), "{:?}", summary.stage_faults);
            let rate = summary.steps as f64 / summary.loop_wall_s;
            println!(
                "  repeat {r} {label:>4}: {rate:7.1} steps/s (loop {:.2} s, backpressure wait {:.3} s, stages finished \
                 {:.2} s after the loop; CPU of all threads {cpu_per_step_ms:.2} ms per step)",
                summary.loop_wall_s, summary.backpressure_wait_s, summary.stage_drain_s
            );
            if label == "none" {
                none.push(rate);
                cpu_none.push(cpu_per_step_ms);
            } else {
                all.push(rate);
                cpu_all.push(cpu_per_step_ms);
                let sizes = vec![
                    ("run.mcap", size(&out.join("run.mcap"))),
                    ("tables/*.parquet", size(&out.join("tables"))),
                    ("run.rrd", size(&out.join("run.rrd"))),
                ];
                last = Some((summary, sizes));
            }
        }
    }
    let (summary, sizes) = last.expect("one run");
    let (a, n) = (median(all), median(none));
    let (ca, cn) = (median(cpu_all), median(cpu_none));
    println!(
        "\n{} particles, {} beams, {} steps ({:.2} µs simulated)",
        summary.particles,
        summary.beams,
        summary.steps,
        summary.simulated_time_s * 1e6
    );
    println!("  steps/s, no recorder          {n:8.1}   (median)");
    println!("  steps/s, every recorder       {a:8.1}   ({:+.1} %)", (a / n - 1.0) * 100.0);
    println!("  CPU ms per step, no recorder  {cn:8.2}   (all threads, median)");
    println!("  CPU ms per step, every rec.   {ca:8.2}   ({:+.1} %)", (ca / cn - 1.0) * 100.0);
    println!("  messages (last run, all):     {:?}", summary.messages);
    let us = summary.simulated_time_s * 1e6;
    let mut total = 0;
    for (name, b) in &sizes {
        total += b;
        println!("  {name:<18} {:9.1} kB  = {:8.1} kB per simulated µs", *b as f64 / 1e3, *b as f64 / 1e3 / us);
    }
    println!(
        "  all recordings     {:9.1} kB  = {:8.1} kB per simulated µs",
        total as f64 / 1e3,
        total as f64 / 1e3 / us
    );
}
