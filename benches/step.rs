//! `cargo bench --bench step`: cost of one step of a bonded ball hitting the plate.
//!
//! A lattice ball of D = 18 mm (22 000+ particles, 6 beams per particle, ≈ 66 000 beams) at
//! 145 m/s on a static plate, dt = 3 ns, for each integrator: the time per step, per
//! particle-step and per beam-update, and the split between the phases of the step. Set
//! `SONOFRAG_BENCH_STEPS` to change the number of timed steps (default 400).

use std::time::{Duration, Instant};

use sonofrag::engine::simulation::{PhaseTimes, Simulation};
use sonofrag::scene::{Scene, build};

fn scene(scheme: &str) -> String {
    format!(
        r#"
        name = "bench-lattice-ball"
        [particles]
        impact_velocity_m_per_s = 145.0
        [particles.lattice_ball]
        diameter_m = 18e-3
        spacing_m = 0.5e-3
        [target]
        kind = "static"
        [integrator]
        scheme = "{scheme}"
        time_step_s = 3e-9
        "#
    )
}

fn ms(d: Duration, steps: u64) -> f64 {
    d.as_secs_f64() * 1e3 / steps as f64
}

fn main() {
    let steps: u64 = std::env::var("SONOFRAG_BENCH_STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(400);
    println!("threads: {}", rayon::current_num_threads());
    for scheme in ["gear6", "verlet"] {
        let s = Scene::from_toml(&scene(scheme), "bench").expect("bench scene");
        let b = build(&s).expect("bench scene builds");
        let (n, nb) = (b.particles.len(), b.beams.len());
        let mut sim = Simulation::new(b.physics, b.particles, b.beams, b.loads);
        // Warm up into the contact phase (1.5 µs: the ball starts 1 µm above the plate).
        for _ in 0..500 {
            sim.step().expect("finite");
        }
        sim.times = PhaseTimes::default();
        let t0 = Instant::now();
        for _ in 0..steps {
            sim.step().expect("finite");
        }
        let wall = t0.elapsed();
        let t = sim.times;
        let per_step = ms(wall, steps);
        println!("\n{scheme}: {n} particles, {nb} beams, {steps} steps after 500 warm-up steps");
        println!("  time per step          {per_step:8.3} ms");
        println!("  time per particle-step {:8.1} ns", per_step * 1e6 / n as f64);
        println!("  time per beam-update   {:8.1} ns", per_step * 1e6 / nb as f64);
        println!("  split (ms per step):");
        for (name, d) in [
            ("predictor", t.predictor),
            ("neighbour search", t.neighbour_search),
            ("contacts + plate + gather", t.contacts),
            ("beams", t.beams),
            ("failure check", t.failure),
            ("corrector", t.corrector),
        ] {
            println!("    {name:<26} {:8.3}  ({:4.1} %)", ms(d, steps), 100.0 * d.as_secs_f64() / wall.as_secs_f64());
        }
        println!("  neighbour-list builds so far: {}", sim.neighbor_builds());
    }
}
