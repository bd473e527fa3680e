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
//!   which ends in one split into two halves of ~11 000 particles;
//! - the whole `standard()` set on a synthetic paper-size run (all beams broken over 100 µs):
//!   each stage's message handling and its finish (table writing).

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sonofrag::analysis::stages::fragments::FragmentStage;
use sonofrag::analysis::{AnalysisOptions, standard};
use sonofrag::bus::{EnergySample, Frame, Message, Stage, TargetState, Topology};
use sonofrag::engine::energy::Energies;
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
    println!("\nrandom break order, by tenths of the beams (per-break percentiles: a shared machine");
    println!("preempts the bench thread now and then, which shows in the max, not in the median):");
    println!("  broken  fragments  us/break: mean   p50    p99     max  us/frame");
    println!("  {:>6}  {:>9}  {:>14}  {:>5}  {:>5}  {:>6}  {:>8.2}", 0, 1, "-", "-", "-", "-", probe(&mut stage));
    let mut total = Duration::ZERO;
    let mut all = Vec::with_capacity(nb);
    let mut each = Vec::with_capacity(nb / 10 + 1);
    let pct = |v: &mut Vec<f64>, q: f64| {
        v.sort_by(f64::total_cmp);
        v[((v.len() - 1) as f64 * q).round() as usize]
    };
    for tenth in 0..10 {
        let chunk = &order[tenth * nb / 10..(tenth + 1) * nb / 10];
        each.clear();
        let t = Instant::now();
        for (k, &beam) in chunk.iter().enumerate() {
            let tb = Instant::now();
            stage.on_message(&failure(beam, topo.beam_ends[beam], k as f64 * 1e-9)).unwrap();
            each.push(tb.elapsed().as_secs_f64() * 1e6);
        }
        let d = t.elapsed();
        total += d;
        all.extend_from_slice(&each);
        let nf = stage.tracker().unwrap().n_fragments();
        let (p50, p99, max) = (pct(&mut each, 0.5), pct(&mut each, 0.99), pct(&mut each, 1.0));
        println!(
            "  {:>6}  {:>9}  {:>14.3}  {:>5.2}  {:>5.1}  {:>6.0}  {:>8.2}",
            (tenth + 1) * nb / 10,
            nf,
            us(d, chunk.len()),
            p50,
            p99,
            max,
            probe(&mut stage)
        );
    }
    println!(
        "  all {nb} breaks: {:.1} ms, mean {:.3} us/break, p50 {:.2} us, p99 {:.1} us, max {:.0} us",
        total.as_secs_f64() * 1e3,
        us(total, nb),
        pct(&mut all, 0.5),
        pct(&mut all, 0.99),
        pct(&mut all, 1.0)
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

    // The whole standard set on a synthetic paper-size run: every beam broken in the random
    // order above, spread evenly over 100 µs, a frame every 1 µs, an energy sample and a plate
    // state every 0.1 µs. Each stage is driven on this thread in turn, so the times add up to
    // what one stage thread costs; finish writes the tables (damage: 50 windows of 2 µs).
    let mut msgs = vec![Message::Topology(topo.clone())];
    let t_end = 100e-6;
    let (n_frames, n_samples) = (100usize, 1000usize);
    let mut k_break = 0;
    for s in 0..=n_samples {
        let t = s as f64 * t_end / n_samples as f64;
        while k_break < nb && (k_break as f64 + 0.5) * t_end / nb as f64 <= t {
            let beam = order[k_break];
            let [i, j] = topo.beam_ends[beam];
            let (a, c) = (frame.position_m[i as usize], frame.position_m[j as usize]);
            if let Message::BeamFailed(mut f) = failure(beam, [i, j], (k_break as f64 + 0.5) * t_end / nb as f64) {
                f.midpoint_m = [0.5 * (a[0] + c[0]), 0.5 * (a[1] + c[1]), 0.5 * (a[2] + c[2])];
                msgs.push(Message::BeamFailed(f));
            }
            k_break += 1;
        }
        let e = Energies { time_s: t, kinetic_translational_j: 1.0, ..Default::default() };
        msgs.push(Message::EnergySample(EnergySample { step: s as u64, energies: e }));
        msgs.push(Message::TargetState(TargetState {
            step: s as u64,
            time_s: t,
            plate_height_m: -1e-3,
            plate_velocity_m_per_s: 0.0,
            plate_force_n: 0.0,
            touching_particles: 0,
        }));
        if s % (n_samples / n_frames) == 0 {
            let mut f = (*frame).clone();
            f.time_s = t;
            msgs.push(Message::Frame(Arc::new(f)));
        }
    }
    println!(
        "
standard analysis set, synthetic paper-size run ({} messages, {nb} breaks):",
        msgs.len()
    );
    println!("  stage                 on_message total   finish (tables)");
    let stages = standard(&dir, &AnalysisOptions::default()).expect("stages");
    let mut handled = Vec::new();
    for mut stage in stages {
        let t = Instant::now();
        for m in &msgs {
            stage.on_message(m).unwrap();
        }
        handled.push((stage, t.elapsed()));
    }
    for (stage, d) in handled {
        let name = stage.name();
        let t = Instant::now();
        stage.finish().expect("finish");
        println!("  {name:<20} {:>12.1} ms   {:>10.1} ms", d.as_secs_f64() * 1e3, t.elapsed().as_secs_f64() * 1e3);
    }
    let _ = std::fs::remove_dir_all(Path::new(&dir));
}
