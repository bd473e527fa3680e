//! `cargo bench --bench fragments`: cost of keeping the fragment partition current, through the
//! fragment stage's own `on_message`, on the 22 000-particle lattice-ball graph of
//! `benches/step.rs` (D = 18 mm, spacing 0.5 mm).
//!
//! - per beam break: a `BeamFailed` message (one `FragmentTracker::break_beam`), over every beam
//!   broken in a seeded random order, in tenths (the cost depends on how fragmented the ball
//!   already is), and the worst single break;
//! - per frame: a `Frame` message (moments over the current fragments and one history row), at
//!   each tenth;
//! - a planar crack: every beam crossing the plane x = 0, in order of |y| + |z| from the axis,
//!   which ends in one split into two halves of ~11 000 particles.

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sonofrag::analysis::AnalysisOptions;
use sonofrag::analysis::stages::fragments::FragmentStage;
use sonofrag::bus::{Frame, Message, Stage, Topology};
use sonofrag::engine::simulation::{BeamFailure, Simulation};
use sonofrag::engine::state::FailureMode;
use sonofrag::scene::{Scene, build};

const SCENE: &str = r#"
name = "bench-fragments"
[particles]
impact_velocity_m_per_s = 145.0
[particles.lattice_ball]
diameter_m = 18e-3
spacing_m = 0.5e-3
[target]
kind = "static"
"#;

fn failure(beam: usize, ends: [u32; 2], t: f64) -> Message {
    Message::BeamFailed(BeamFailure {
        step: 1,
        time_s: t,
        beam: beam as u32,
        ends,
        midpoint_m: [0.0; 3],
        strain: 0.01,
        theta_i_rad: 0.0,
        theta_j_rad: 0.0,
        strain_term: 1.0,
        bending_term: 0.0,
        mode: FailureMode::Strain,
        energy_j: 0.0,
    })
}

fn us(d: Duration, n: usize) -> f64 {
    d.as_secs_f64() * 1e6 / n.max(1) as f64
}

fn main() {
    let scene = Scene::from_toml(SCENE, "bench").expect("bench scene");
    let b = build(&scene).expect("bench scene builds");
    let sim = Simulation::new(b.physics, b.particles, b.beams, b.loads);
    let topo = Arc::new(Topology::from_simulation(&sim));
    let frame = Arc::new(Frame::from_simulation(&sim));
    let (n, nb) = (topo.particle_count(), topo.beam_count());
    println!("lattice ball: {n} particles, {nb} beams; quick/release profile as built");
    let dir = std::env::temp_dir().join(format!("sonofrag-bench-fragments-{}", std::process::id()));
    let frames_per_probe = 20;

    // Random order.
    let mut stage = FragmentStage::new(&dir, &AnalysisOptions::default(), None).expect("stage");
    let t0 = Instant::now();
    stage.on_message(&Message::Topology(topo.clone())).unwrap();
    println!("build (Topology message): {:.2} ms", t0.elapsed().as_secs_f64() * 1e3);
    let mut order: Vec<usize> = (0..nb).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for k in (1..nb).rev() {
        order.swap(k, rng.random_range(0..=k));
    }
    let frame_msg = Message::Frame(frame.clone());
    let probe = |stage: &mut FragmentStage| {
        let t = Instant::now();
        for _ in 0..frames_per_probe {
            stage.on_message(&frame_msg).unwrap();
        }
        us(t.elapsed(), frames_per_probe)
    };
    println!("\nrandom break order, by tenths of the beams:");
    println!("  broken    fragments   us/break (mean)   us/break (worst)   us/frame");
    println!("  {:>6}   {:>9}   {:>15}   {:>16}   {:>8.2}", 0, 1, "-", "-", probe(&mut stage));
    let mut total = Duration::ZERO;
    let mut worst_all = Duration::ZERO;
    for tenth in 0..10 {
        let chunk = &order[tenth * nb / 10..(tenth + 1) * nb / 10];
        let mut worst = Duration::ZERO;
        let t = Instant::now();
        for (k, &beam) in chunk.iter().enumerate() {
            let tb = Instant::now();
            stage.on_message(&failure(beam, topo.beam_ends[beam], k as f64 * 1e-9)).unwrap();
            worst = worst.max(tb.elapsed());
        }
        let d = t.elapsed();
        total += d;
        worst_all = worst_all.max(worst);
        let nf = stage.tracker().unwrap().n_fragments();
        println!(
            "  {:>6}   {:>9}   {:>15.3}   {:>16.1}   {:>8.2}",
            (tenth + 1) * nb / 10,
            nf,
            us(d, chunk.len()),
            worst.as_secs_f64() * 1e6,
            probe(&mut stage)
        );
    }
    println!(
        "  all {nb} breaks: {:.1} ms, mean {:.3} us/break, worst {:.1} us",
        total.as_secs_f64() * 1e3,
        us(total, nb),
        worst_all.as_secs_f64() * 1e6
    );
    drop(stage);

    // Planar crack through the centre.
    let mut stage = FragmentStage::new(&dir, &AnalysisOptions::default(), None).expect("stage");
    stage.on_message(&Message::Topology(topo.clone())).unwrap();
    let p = &frame.position_m;
    let mut crack: Vec<usize> = (0..nb)
        .filter(|&k| (p[topo.beam_ends[k][0] as usize][0] < 0.0) != (p[topo.beam_ends[k][1] as usize][0] < 0.0))
        .collect();
    let dist = |k: usize| {
        let q = p[topo.beam_ends[k][0] as usize];
        q[1].abs() + q[2].abs()
    };
    crack.sort_by(|&a, &b| dist(a).total_cmp(&dist(b)).then(a.cmp(&b)));
    let mut worst = Duration::ZERO;
    let t = Instant::now();
    for &beam in &crack {
        let tb = Instant::now();
        stage.on_message(&failure(beam, topo.beam_ends[beam], 0.0)).unwrap();
        worst = worst.max(tb.elapsed());
    }
    let d = t.elapsed();
    let tr = stage.tracker().unwrap();
    let (nf, largest) = (tr.n_fragments(), *tr.counts().iter().max().unwrap());
    let per_frame = probe(&mut stage);
    println!(
        "\nplanar crack: {} beams, {} fragments after (largest {} particles): {:.3} us/break mean, {:.1} us worst (the final split), {:.2} us/frame",
        crack.len(),
        nf,
        largest,
        us(d, crack.len()),
        worst.as_secs_f64() * 1e6,
        per_frame
    );
    drop(stage);
    let _ = std::fs::remove_dir_all(Path::new(&dir));
}
