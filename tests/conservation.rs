//! An undamped, unbreakable bonded cluster conserves energy and momenta (model.md §10.8).

mod common;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sonofrag::engine::math::Vec3;
use sonofrag::engine::simulation::Simulation;

/// A lattice ball of about 1200 particles with random velocities and spins; contacts
/// between unbonded neighbours on, no damping, friction, failure or plate.
fn cluster(scheme: &str) -> Simulation {
    cluster_with(scheme, "")
}

/// `cluster` with extra `[material]` lines.
fn cluster_with(scheme: &str, material: &str) -> Simulation {
    let mut b = common::built(&format!(
        r#"
        [material]
        {material}
        [particles.lattice_ball]
        diameter_m = 7e-3
        spacing_m = 0.5e-3
        [interactions]
        beam_failure = false
        damping = false
        friction = false
        [target]
        kind = "none"
        [integrator]
        scheme = "{scheme}"
        time_step_s = 3e-9
        "#
    ));
    assert!(b.particles.len() >= 1000, "{} particles", b.particles.len());
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut centred =
        |scale: f64| Vec3::new(rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5) * scale;
    // Components within ±0.05 m/s and ±50 rad/s: strains and end angles of order 1e-5.
    //
    // The amplitude matters. The co-rotational law of model.md §2.2 is the exact gradient of its
    // strain energy only to first order in the end angles (the twist–bending coupling terms are
    // second order and left out), so its non-conservative part grows with the deformation: the
    // relative energy error over 1e4 Gear steps was measured at 8e-8, 7e-7 and 7.5e-6 for speeds
    // scaled 1:10:100 from this scene's 0.1, i.e. linear in the amplitude, and nearly independent
    // of dt (7.2e-6 at 3 ns, 5.0e-6 at 1.5 ns). At this amplitude the integrator, not the law,
    // is what the test sees.
    for i in 0..b.particles.len() {
        b.particles.vel[i] = centred(0.1);
        b.particles.angvel[i] = centred(100.0);
    }
    Simulation::new(b.physics, b.particles, b.beams, b.loads)
}

/// Relative energy error after every `every` steps, and the momenta at start and end.
fn run(sim: &mut Simulation, steps: u64, every: u64) -> (Vec<f64>, [(Vec3, Vec3); 2], f64) {
    let e0 = sim.energies();
    let m0 = sim.momenta();
    let scale = e0.mechanical_j();
    let mut errors = Vec::new();
    for s in 1..=steps {
        sim.step().unwrap();
        if s % every == 0 {
            errors.push((sim.energies().balance_j() - e0.balance_j()) / scale);
        }
    }
    let p = &sim.particles;
    let momentum_scale: f64 = (0..p.len()).map(|i| p.mass[i] * p.vel[i].norm()).sum();
    (errors, [m0, sim.momenta()], momentum_scale)
}

#[test]
fn gear6_keeps_energy_below_1e6_over_1e4_steps() {
    let mut sim = cluster("gear6");
    let (errors, [(p0, l0), (p1, l1)], scale) = run(&mut sim, 10_000, 500);
    let worst = errors.iter().fold(0.0f64, |a, e| a.max(e.abs()));
    assert!(worst < 1e-6, "largest relative energy error {worst:e}");
    // Linear momentum: every interaction is an equal and opposite pair, and the Gear corrector is
    // linear in the forces, so Σ m·v changes only by round-off (1e4 steps × ~1e-16).
    assert!((p1 - p0).norm() < 1e-12 * scale, "Δp = {:e}", (p1 - p0).norm());
    // Angular momentum: moments balance exactly in every evaluation, but the corrector's
    // position and velocity updates are not exactly torque-free; the change is of the order of the
    // integrator's truncation error, like the energy.
    let l_scale = scale * 3.5e-3;
    assert!((l1 - l0).norm() < 1e-6 * l_scale, "ΔL = {:e} of {:e}", (l1 - l0).norm(), l_scale);
}

#[test]
fn verlet_energy_stays_bounded_without_drift() {
    let mut sim = cluster("verlet");
    let (errors, [(p0, l0), (p1, l1)], scale) = run(&mut sim, 10_000, 100);
    let worst = errors.iter().fold(0.0f64, |a, e| a.max(e.abs()));
    // Verlet's energy oscillates at O((ω·dt)²) with ω·dt ≈ 0.05 for the stiffest modes, averaged
    // over many modes: a bound of 1e-3 leaves room, and is far below what an unstable run gives.
    assert!(worst < 1e-3, "largest relative energy error {worst:e}");
    // No drift: the mean error of the last quarter is not larger than the first quarter's by
    // more than the spread of the oscillation itself.
    let q = errors.len() / 4;
    let mean = |xs: &[f64]| xs.iter().sum::<f64>() / xs.len() as f64;
    let (first, last) = (mean(&errors[..q]), mean(&errors[errors.len() - q..]));
    assert!((last - first).abs() < 0.5 * worst, "drift from {first:e} to {last:e} (spread {worst:e})");
    // Velocity Verlet conserves both momenta exactly for balanced pairs: round-off only.
    assert!((p1 - p0).norm() < 1e-12 * scale, "Δp = {:e}", (p1 - p0).norm());
    let l_scale = scale * 3.5e-3;
    assert!((l1 - l0).norm() < 1e-12 * l_scale, "ΔL = {:e} of {:e}", (l1 - l0).norm(), l_scale);
}

#[test]
fn a_shear_flexible_beam_conserves_both_momenta_and_the_printed_prefactor_does_not() {
    // The Timoshenko element with Φ = 1 has the printed shear force 3EI/L² and end moments that
    // balance it (tests/beam_single.rs), so under Verlet both momenta keep to round-off, as for
    // Euler–Bernoulli above (1e-12 of the scales), and the energy stays bounded (same 1e-3 as
    // above: the element's strain energy is its potential in the same sense as EB's, model.md
    // §2.2). The printed law with moments of EB (prefactor 3) puts a net moment −3EI/L·(φ_i + φ_j)
    // on every bent beam: the angular momentum then wanders by far more than round-off; 1e-9
    // is three orders above the bound of the balanced law and still far below what it shows.
    let steps = 2_000;
    let mut sim = cluster_with("verlet", "beam_shear_flexibility = 1.0");
    let (errors, [(p0, l0), (p1, l1)], scale) = run(&mut sim, steps, 100);
    let worst = errors.iter().fold(0.0f64, |a, e| a.max(e.abs()));
    assert!(worst < 1e-3, "Φ = 1: largest relative energy error {worst:e}");
    assert!((p1 - p0).norm() < 1e-12 * scale, "Φ = 1: Δp = {:e}", (p1 - p0).norm());
    let l_scale = scale * 3.5e-3;
    assert!((l1 - l0).norm() < 1e-12 * l_scale, "Φ = 1: ΔL = {:e} of {:e}", (l1 - l0).norm(), l_scale);
    let mut printed = cluster_with("verlet", "beam_shear_prefactor = 3.0");
    let (_, [(_, l0), (_, l1)], scale) = run(&mut printed, steps, 100);
    let dl = (l1 - l0).norm() / (scale * 3.5e-3);
    println!("ΔL/scale: printed prefactor 3 {dl:e}");
    assert!(dl > 1e-9, "the printed prefactor 3 should not conserve angular momentum: {dl:e}");
}
