//! `cargo bench --bench step`: cost of one step of the default specimen hitting the plate.
//!
//! `scenes/default.toml` (the 16 mm specimen, 22 755 particles, 138 691 beams, at 145 m/s on a
//! static plate, dt = 3 ns) for each integrator, after a warm-up of 500 steps (1.5 µs: the ball
//! starts 1 µm above the plate, so the beams are loaded and the first beams break): the time per
//! step, per particle-step and per beam-update, the spread over 5 timed windows, and the split
//! between the phases of the step (of all windows together).
//!
//! `SONOFRAG_BENCH_STEPS` sets the steps per window (default 200), `SONOFRAG_BENCH_SCENE` another
//! scene file. `SONOFRAG_BENCH_FILE_ORDER=1` puts the particles back in the specimen file's order
//! before timing (the A/B of `engine::layout`'s Morton order). The loop steps on an engine-pool
//! worker, as the CLI does; `SONOFRAG_BENCH_OUTSIDE_POOL=1` steps from the main thread instead
//! (the A/B of `engine::pool`).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use sonofrag::bench::{load_average, process_cpu_s};
use sonofrag::engine::integrate::Scheme;
use sonofrag::engine::layout::FileOrder;
use sonofrag::engine::simulation::{PhaseTimes, Simulation};
use sonofrag::scene::{Scene, build};

const WINDOWS: usize = 5;
const WARM_UP: u64 = 500;

fn ms(d: Duration, steps: u64) -> f64 {
    d.as_secs_f64() * 1e3 / steps as f64
}

fn main() {
    if std::env::var("SONOFRAG_BENCH_OUTSIDE_POOL").is_ok_and(|v| v == "1") {
        println!("(stepping from outside the pool)");
        bench();
    } else {
        sonofrag::engine::pool::on_worker(bench);
    }
}

fn bench() {
    let steps: u64 = std::env::var("SONOFRAG_BENCH_STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(200);
    let path = std::env::var("SONOFRAG_BENCH_SCENE")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenes/default.toml"));
    println!("threads: {}; scene {}", rayon::current_num_threads(), path.display());
    for scheme in [Scheme::Gear6, Scheme::Verlet] {
        let mut s = Scene::load(&path).expect("bench scene");
        s.integrator.scheme = scheme;
        let mut b = build(&s).expect("bench scene builds");
        if std::env::var("SONOFRAG_BENCH_FILE_ORDER").is_ok_and(|v| v == "1")
            && let Some(o) = b.file_order.take()
        {
            FileOrder::apply(o.particle_engine.clone(), &mut b.particles, &mut b.beams, &mut b.loads);
            println!("(particles and beams in the specimen file's order)");
        }
        let (n, nb) = (b.particles.len(), b.beams.len());
        let mut sim = Simulation::new(b.physics, b.particles, b.beams, b.loads);
        for _ in 0..WARM_UP {
            sim.step().expect("finite");
        }
        sim.times = PhaseTimes::default();
        let mut per_window = Vec::new();
        let mut total = Duration::ZERO;
        let cpu0 = process_cpu_s();
        for _ in 0..WINDOWS {
            let t0 = Instant::now();
            for _ in 0..steps {
                sim.step().expect("finite");
            }
            let wall = t0.elapsed();
            total += wall;
            per_window.push(ms(wall, steps));
        }
        let all_steps = steps * WINDOWS as u64;
        let cpu_ms = (process_cpu_s() - cpu0) * 1e3 / all_steps as f64;
        let t = sim.times;
        let mut sorted = per_window.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[WINDOWS / 2];
        println!(
            "\n{scheme:?}: {n} particles, {nb} beams ({} intact), {WINDOWS} windows of {steps} steps after {WARM_UP} \
             warm-up steps",
            sim.beams.intact_count()
        );
        println!(
            "  time per step            {median:8.3} ms median, min {:.3}, max {:.3} (windows: {})",
            sorted[0],
            sorted[WINDOWS - 1],
            per_window.iter().map(|x| format!("{x:.3}")).collect::<Vec<_>>().join(" ")
        );
        println!(
            "  CPU time per step        {cpu_ms:8.3} ms (all threads; the machine's load average was {})",
            load_average()
        );
        println!("  time per particle-step   {:8.1} ns", median * 1e6 / n as f64);
        println!("  time per beam-update     {:8.1} ns", median * 1e6 / nb as f64);
        println!("  split (ms per step, all windows):");
        for (name, d) in t.named() {
            println!(
                "    {name:<26} {:8.3}  ({:4.1} %)",
                ms(d, all_steps),
                100.0 * d.as_secs_f64() / total.as_secs_f64()
            );
        }
        println!("  neighbour-list builds so far: {}", sim.neighbor_builds());
    }
}
