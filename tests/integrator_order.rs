//! The integrators' error falls with their expected order as dt halves (model.md §6.1).

mod common;

use sonofrag::engine::integrate::{GearC0, Integrator, Scheme};
use sonofrag::engine::math::Vec3;
use sonofrag::engine::state::Particles;

/// x'' = −x from x = 1, v = 0 (ω = 1) to t = 100; the error in x against cos t.
fn oscillator_error(scheme: Scheme, c0: GearC0, dt: f64) -> f64 {
    let mut p = Particles::default();
    p.push(1.0, 1.0, Vec3::new(1.0, 0.0, 0.0), Vec3::zeros(), Vec3::zeros());
    p.mass[0] = 1.0;
    p.inertia[0] = 1.0;
    p.force[0] = -p.pos[0];
    let mut integrator = Integrator::new(scheme, c0, &p, dt);
    let n = (100.0 / dt).round() as usize;
    for _ in 0..n {
        integrator.predict(&mut p, dt);
        p.force[0] = -p.pos[0];
        integrator.correct(&mut p, dt);
    }
    (p.pos[0].x - (n as f64 * dt).cos()).abs()
}

#[test]
fn gear6_harmonic_oscillator_matches_the_reference_table() {
    // model.md §6.1 (python, t = 100): c0 = 3/16 gives 4.2e-6 at dt = 0.1 and 2.0e-7 at dt = 0.05,
    // with exact initial derivatives. The engine starts r3..r5 at zero, which the same python
    // gives as 4.37e-6 and 2.15e-7; allow 10 % around those for round-off over 2000 steps.
    let e1 = oscillator_error(Scheme::Gear6, GearC0::ThreeSixteenths, 0.1);
    let e2 = oscillator_error(Scheme::Gear6, GearC0::ThreeSixteenths, 0.05);
    assert!((e1 / 4.37e-6 - 1.0).abs() < 0.1, "dt = 0.1: {e1:e}");
    assert!((e2 / 2.15e-7 - 1.0).abs() < 0.1, "dt = 0.05: {e2:e}");
    // The observed order log2(e1/e2) ≈ 4.3: above Verlet's 2 by a wide margin.
    assert!((e1 / e2).log2() > 4.0, "order {}", (e1 / e2).log2());
    // c0 = 3/20 (position-only forces) is more accurate on this purely elastic problem: the
    // zero-start python gives 2.07e-6 and 1.13e-8.
    let f1 = oscillator_error(Scheme::Gear6, GearC0::ThreeTwentieths, 0.1);
    assert!((f1 / 2.07e-6 - 1.0).abs() < 0.1, "c0 = 3/20, dt = 0.1: {f1:e}");
}

#[test]
fn verlet_harmonic_oscillator_is_second_order() {
    let e1 = oscillator_error(Scheme::Verlet, GearC0::ThreeSixteenths, 0.02);
    let e2 = oscillator_error(Scheme::Verlet, GearC0::ThreeSixteenths, 0.01);
    // The global phase error of Verlet is ω³Δt²t/24; halving dt divides it by 4 (±5 %).
    assert!(((e1 / e2) / 4.0 - 1.0).abs() < 0.05, "ratio {}", e1 / e2);
}

/// Two equal spheres joined by one beam, pulled apart at ±v0: the relative stretch u(t) obeys
/// ü = −ω²u with ω² = 2k/m, k = E_b·A/L (the axial law is exactly linear in the length).
fn beam_oscillation_error(scheme: &str, dt: f64) -> f64 {
    let v0 = 0.01;
    let scene = format!(
        r#"
        [[particles.sphere]]
        radius_m = 0.25e-3
        position_m = [0.0, 0.0, 0.0]
        velocity_m_per_s = [-{v0}, 0.0, 0.0]
        [[particles.sphere]]
        radius_m = 0.25e-3
        position_m = [0.5e-3, 0.0, 0.0]
        velocity_m_per_s = [{v0}, 0.0, 0.0]
        [[beams.beam]]
        i = 0
        j = 1
        [interactions]
        beam_failure = false
        particle_contact = false
        [target]
        kind = "none"
        [integrator]
        scheme = "{scheme}"
        time_step_s = {dt:e}
        "#
    );
    let mut sim = common::simulation(&scene);
    let k = sim.physics.beams.unwrap().section.axial_rigidity_n / 0.5e-3;
    let m = sim.particles.mass[0];
    let omega = (2.0 * k / m).sqrt();
    // Two and a half periods.
    let n = (5.0 * std::f64::consts::PI / omega / dt).round() as u64;
    for _ in 0..n {
        sim.step().unwrap();
    }
    let u = (sim.particles.pos[1].x - sim.particles.pos[0].x) - 0.5e-3;
    let exact = 2.0 * v0 / omega * (omega * sim.time_s).sin();
    (u - exact).abs() / (2.0 * v0 / omega)
}

#[test]
fn beam_oscillation_converges_at_the_integrators_order() {
    // ω ≈ 5.2e6 rad/s here, so dt = 4 ns is ω·dt ≈ 0.02.
    let v = [beam_oscillation_error("verlet", 4e-9), beam_oscillation_error("verlet", 2e-9)];
    assert!(((v[0] / v[1]) / 4.0 - 1.0).abs() < 0.05, "Verlet ratio {}", v[0] / v[1]);
    let g = [beam_oscillation_error("gear6", 8e-9), beam_oscillation_error("gear6", 4e-9)];
    // The simulation starts Gear's third and fourth derivatives from central differences of the
    // forces, so no O(dt³) start-up offset remains and the method's own order shows: at least the
    // 4.3 of the harmonic table (measured here: about 7, errors 5e-9 and 4e-11). Without that
    // start-up the observed order was 2 (errors 1.0e-6 and 2.5e-7).
    let order = (g[0] / g[1]).log2();
    assert!(order > 4.0, "Gear order {order}: errors {g:?}");
    assert!(g[0] < 1e-3 * v[0], "Gear at 8 ns {:e} vs Verlet at 4 ns {:e}", g[0], v[0]);
}
