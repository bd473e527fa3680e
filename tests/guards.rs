//! Bad scenes give clear errors that name the field, never a panic.

mod common;

use sonofrag::engine::math::Vec3;
use sonofrag::scene::{Scene, build};

const TWO_SPHERES: &str = r#"
    [[particles.sphere]]
    radius_m = 0.25e-3
    position_m = [0.0, 0.0, 1e-3]
    velocity_m_per_s = [0.0, 0.0, -10.0]
    [[particles.sphere]]
    radius_m = 0.25e-3
    position_m = [0.0, 0.0, 2e-3]
    [[beams.beam]]
    i = 0
    j = 1
"#;

fn errors_of(text: &str) -> sonofrag::scene::SceneErrors {
    match Scene::from_toml(text, "test").and_then(|s| build(&s).map(|_| ())) {
        Ok(()) => panic!("the scene was accepted"),
        Err(e) => e,
    }
}

#[test]
fn a_time_step_above_the_critical_one_is_refused_with_both_numbers() {
    let e = errors_of(&format!("{TWO_SPHERES}\n[integrator]\ntime_step_s = 1e-6\n"));
    assert!(e.names("integrator.time_step_s"), "{e}");
    let text = e.to_string();
    assert!(text.contains("1e-6") && text.contains("critical time step"), "{text}");
    // The critical step it names is the one the scene builder computes for an accepted scene.
    let ok = common::built(TWO_SPHERES);
    assert!(text.contains(&format!("{:.4e}", ok.critical_time_step_s)), "{text}");
}

#[test]
fn a_nan_initial_velocity_is_refused() {
    let text = TWO_SPHERES.replace("[0.0, 0.0, -10.0]", "[nan, 0.0, -10.0]");
    let e = errors_of(&text);
    assert!(e.names("particles.sphere[0].velocity_m_per_s"), "{e}");
}

#[test]
fn a_negative_radius_is_refused() {
    let text = TWO_SPHERES.replacen("radius_m = 0.25e-3", "radius_m = -0.25e-3", 1);
    let e = errors_of(&text);
    assert!(e.names("particles.sphere[0].radius_m"), "{e}");
    assert!(e.to_string().contains("> 0"), "{e}");
}

#[test]
fn every_problem_is_reported_at_once() {
    let text = format!(
        "{}\n[material]\nparticle_density_kg_per_m3 = -1.0\n[failure]\nweibull_shape = 0.0\n",
        TWO_SPHERES.replacen("radius_m = 0.25e-3", "radius_m = 0.0", 1)
    );
    let e = errors_of(&text);
    for field in ["particles.sphere[0].radius_m", "material.particle_density_kg_per_m3", "failure.weibull_shape"] {
        assert!(e.names(field), "{field} missing from {e}");
    }
}

#[test]
fn unknown_keys_are_rejected() {
    let e = errors_of(&format!("{TWO_SPHERES}\n[integrator]\ntime_stepp_s = 1e-9\n"));
    assert!(e.to_string().contains("time_stepp_s"), "{e}");
}

#[test]
fn a_non_finite_state_stops_the_run_with_a_diagnostic() {
    let mut sim = common::simulation(TWO_SPHERES);
    sim.step().unwrap();
    // The beam carries the NaN to the other sphere within the step; the first index is reported.
    sim.particles.vel[0] = Vec3::new(f64::NAN, 0.0, 0.0);
    let e = sim.step().unwrap_err();
    assert_eq!(e.particle, 0);
    assert_eq!(e.step, 2);
    assert!(e.to_string().contains("particle 0") && e.to_string().contains("step 2"), "{e}");
}
