//! Helpers shared by the integration tests.
#![allow(dead_code)]

mod scene_text;
#[allow(unused_imports)] // not every test that includes this module runs a lattice ball
pub use scene_text::lattice_ball_scene;

use sonofrag::engine::simulation::Simulation;
use sonofrag::scene::{BuiltScene, Scene, build};

/// Parses and builds a scene from TOML text, panicking with the scene errors on failure.
pub fn built(toml_text: &str) -> BuiltScene {
    let scene = Scene::from_toml(toml_text, "test scene").unwrap_or_else(|e| panic!("{e}"));
    build(&scene).unwrap_or_else(|e| panic!("{e}"))
}

/// A simulation of a scene given as TOML text.
pub fn simulation(toml_text: &str) -> Simulation {
    let b = built(toml_text);
    Simulation::new(b.physics, b.particles, b.beams, b.loads)
}

/// Runs `f` in a rayon pool of `threads` threads.
pub fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(f)
}

/// Drives a scene given as TOML text for `steps` steps through a publisher with `stages`, as
/// `sonofrag impact` does (RunStart, topology, the tap's cadence, the final samples, RunEnd);
/// returns the simulation at the end, the number of broken beams and the publisher's report.
pub fn drive(
    toml_text: &str,
    stages: Vec<Box<dyn sonofrag::bus::Stage>>,
    tap: sonofrag::bus::SimulationTap,
    steps: u64,
) -> (Simulation, u64, sonofrag::bus::Report) {
    use sonofrag::bus::{Message, Publisher, RunStart};
    let scene = Scene::from_toml(toml_text, "test scene").unwrap_or_else(|e| panic!("{e}"));
    let b = build(&scene).unwrap_or_else(|e| panic!("{e}"));
    let time_step_s = b.physics.time_step_s;
    let mut sim = Simulation::new(b.physics, b.particles, b.beams, b.loads);
    let mut publisher = Publisher::new(stages, sonofrag::bus::runner::DEFAULT_CAPACITY).unwrap();
    let run_start = RunStart {
        scene_name: scene.name.clone(),
        scene_toml: toml_text.to_string(),
        seeds: std::collections::BTreeMap::from([("scene".to_string(), scene.seed)]),
        specimen_hash: None,
        program_version: sonofrag::bus::message::PROGRAM_VERSION.into(),
        time_step_s,
    };
    tap.start(&mut publisher, run_start, &mut sim);
    let mut broken = 0u64;
    while sim.step < steps {
        sim.step().unwrap();
        broken += tap.after_step(&mut publisher, &mut sim) as u64;
    }
    tap.last(&mut publisher, &mut sim);
    let end = publisher.run_end("time_reached", sim.step, sim.time_s, broken);
    publisher.publish(Message::RunEnd(std::sync::Arc::new(end)));
    (sim, broken, publisher.finish())
}
