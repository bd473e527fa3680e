//! The engine holds a specimen's particles and beams in Morton order (`engine::layout`); every
//! message leaves in the specimen file's order, and the physics is that of the file order to
//! round-off.

use std::path::Path;

use sonofrag::bus::{Frame, Topology};
use sonofrag::engine::layout::FileOrder;
use sonofrag::engine::simulation::Simulation;
use sonofrag::scene::{BuiltScene, Scene, build};
use sonofrag::specimen::file::read_specimen;

fn reduced() -> (Scene, BuiltScene) {
    let scene = Scene::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/reduced-145.toml")).unwrap();
    let b = build(&scene).unwrap_or_else(|e| panic!("{e}"));
    (scene, b)
}

/// The same built scene with the layout undone: engine order = file order.
fn in_file_order(mut b: BuiltScene) -> BuiltScene {
    let o = b.file_order.take().expect("a specimen scene is reordered");
    FileOrder::apply(o.particle_engine.clone(), &mut b.particles, &mut b.beams, &mut b.loads);
    b
}

fn simulation(b: BuiltScene) -> Simulation {
    let mut sim = Simulation::new(b.physics, b.particles, b.beams, b.loads);
    sim.file_order = b.file_order;
    sim
}

#[test]
fn messages_are_in_the_specimen_file_order() {
    let (scene, b) = reduced();
    let o = b.file_order.clone().expect("a specimen scene is reordered");
    assert_ne!(
        o.particle_file,
        (0..o.particle_file.len() as u32).collect::<Vec<_>>(),
        "the packing is not in Morton order"
    );
    let file = read_specimen(&scene.base_dir.join(scene.particles.specimen.as_ref().unwrap())).unwrap().specimen;
    let reordered = simulation(b);
    let plain = simulation(in_file_order(reduced().1));
    assert!(plain.file_order.is_none());
    // Topology: the file's beams, ends and all, whichever order the engine holds.
    let topology = Topology::from_simulation(&reordered);
    assert_eq!(topology, Topology::from_simulation(&plain));
    assert_eq!(topology.beam_ends, file.beams);
    assert_eq!(topology.radius_m, file.radius_m);
    // Frames: the file's positions, lifted onto the plate by the same amount for every particle.
    let frame = Frame::from_simulation(&reordered);
    assert_eq!(frame, Frame::from_simulation(&plain));
    let lift = frame.position_m[0][2] - file.pos_m[0][2];
    for (got, want) in frame.position_m.iter().zip(&file.pos_m) {
        assert_eq!([got[0], got[1]], [want[0], want[1]]);
        assert!((got[2] - want[2] - lift).abs() <= 1e-15, "{} vs {} + {lift}", got[2], want[2]);
    }
}

#[test]
fn the_morton_order_changes_only_round_off() {
    // 300 steps (0.9 µs) of the reduced ball on the plate, with and without the layout. Only the
    // order of the per-particle force sums differs, a relative 1e-16 per step. By then one beam of
    // 6 831 has broken, in both runs alike (the last assertion), and the trajectories stay within
    // round-off amplified by a few hundred steps. 1e-10 of the displacement scale is
    // far above that and far below any real difference (a swapped beam end or a lost load moves
    // particles by the whole displacement).
    let mut reordered = simulation(reduced().1);
    let mut plain = simulation(in_file_order(reduced().1));
    let start = Frame::from_simulation(&plain);
    for _ in 0..300 {
        reordered.step().unwrap();
        plain.step().unwrap();
    }
    let (a, b) = (Frame::from_simulation(&reordered), Frame::from_simulation(&plain));
    let moved = b.position_m.iter().zip(&start.position_m).map(|(x, y)| (x[2] - y[2]).abs()).fold(0.0, f64::max);
    let worst = a
        .position_m
        .iter()
        .zip(&b.position_m)
        .flat_map(|(x, y)| (0..3).map(move |k| (x[k] - y[k]).abs()))
        .fold(0.0, f64::max);
    println!("largest displacement {moved:e} m, largest difference {worst:e} m");
    assert!(moved > 1e-7, "the ball must have moved: {moved:e}");
    assert!(worst <= 1e-10 * moved, "difference {worst:e} m against displacement {moved:e} m");
    println!("intact beams {} of {}", plain.beams.intact_count(), plain.beams.len());
    assert_eq!(reordered.beams.intact_count(), plain.beams.intact_count());
}
