//! Helpers shared by the integration tests.
#![allow(dead_code)]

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
