//! Beam damping against the analytic decay of a damped two-sphere oscillator, one test per mode
//! (`engine::beam::damping_time_constants`, docs/decisions.md, "Beam damping"), and the
//! time-step guard against viscous rates beyond stability.
//!
//! Two equal free spheres of diameter L = 0.5 mm joined by one Table I beam (d = L, E = G =
//! 6 GPa), no contacts, no plate. Each test starts one pure mode with a small rate and no
//! displacement, so the coordinate follows q(t) = q̇0/ω_d·e^{−ζωt}·sin(ω_d t), ω_d = ω√(1−ζ²),
//! with ω computed here from the section and the spheres (not taken from the engine).

mod common;

use sonofrag::engine::simulation::{Simulation, beam_deformation_now};

const L: f64 = 0.5e-3;
const E: f64 = 6e9;
const G: f64 = 6e9;
const RHO: f64 = 3000.0;
const ZETA: f64 = 0.1;

fn sphere_mass() -> f64 {
    RHO * 4.0 / 3.0 * std::f64::consts::PI * (0.5 * L).powi(3)
}

fn sphere_inertia() -> f64 {
    0.4 * sphere_mass() * (0.5 * L).powi(2)
}

/// The scene: sphere i at the origin, j at (L, 0, 0), with the given velocities and angular
/// velocities, damping ratio ZETA on `mode` (axial, bending or torsion), Gear-6 at `dt`.
fn scene(mode: &str, vel: [[f64; 3]; 2], angvel: [[f64; 3]; 2], dt: f64) -> String {
    format!(
        r#"
name = "beam-damping-{mode}"
[particles]
[[particles.sphere]]
radius_m = {r}
position_m = [0.0, 0.0, 0.0]
velocity_m_per_s = {vi:?}
angular_velocity_rad_per_s = {wi:?}
[[particles.sphere]]
radius_m = {r}
position_m = [{L}, 0.0, 0.0]
velocity_m_per_s = {vj:?}
angular_velocity_rad_per_s = {wj:?}
[[beams.beam]]
i = 0
j = 1
[material]
particle_density_kg_per_m3 = {RHO}
beam_youngs_modulus_pa = {E}
beam_shear_modulus_pa = {G}
beam_diameter_m = {L}
beam_damping_ratio_{mode} = {ZETA}
[interactions]
particle_contact = false
beam_failure = false
[target]
kind = "none"
[integrator]
scheme = "gear6"
time_step_s = {dt:e}
"#,
        r = 0.5 * L,
        vi = vel[0],
        vj = vel[1],
        wi = angvel[0],
        wj = angvel[1],
    )
}

/// Runs the mode for three periods and compares its coordinate (read by `coordinate` from the
/// simulation) with the analytic damped oscillator; also checks the energy books.
fn check_mode(
    mode: &str,
    omega: f64,
    rate0: f64,
    vel: [[f64; 3]; 2],
    angvel: [[f64; 3]; 2],
    coordinate: impl Fn(&Simulation) -> f64,
) {
    // 400 steps a period: Gear-6's phase error at ω·Δt = 0.016 is ~1e-9 a period.
    let dt = 2.0 * std::f64::consts::PI / omega / 400.0;
    let mut sim = common::simulation(&scene(mode, vel, angvel, dt));
    let e0 = sim.energies();
    let omega_d = omega * (1.0 - ZETA * ZETA).sqrt();
    let amplitude = rate0 / omega_d;
    let mut worst: f64 = 0.0;
    for _ in 0..1200 {
        sim.step().unwrap();
        let t = sim.time_s;
        let want = amplitude * (-ZETA * omega * t).exp() * (omega_d * t).sin();
        worst = worst.max((coordinate(&sim) - want).abs() / amplitude);
    }
    let e1 = sim.energies();
    println!("{mode}: ω = {omega:.6e} rad/s, worst deviation {worst:.3e} of the amplitude");
    // 1e-4 of the amplitude: the integrator's error is ~1e-8; what is left is the geometric
    // nonlinearity of the co-rotational beam at angles/strains of 1e-6 (second order, ~1e-6) and
    // the one-off start-up of Gear's higher derivatives.
    assert!(worst < 1e-4, "{mode}: the decay departs from the damped oscillator by {worst:e}");
    // After three periods e^{−ζω·3T} = e^{−6πζ/√(1−ζ²)}: 15 % of the amplitude is left, 2 % of
    // the energy, and the beam damping booked the rest: the books close to the Gear quadrature's
    // error (1e-9 relative here).
    let initial = e0.mechanical_j();
    let booked = e1.beam_damping_dissipated_j;
    assert!(booked > 0.9 * initial, "{mode}: dissipated {booked:e} of {initial:e} J");
    let balance = (e1.mechanical_j() + booked - initial).abs() / initial;
    assert!(balance < 1e-6, "{mode}: energy balance off by {balance:e}");
}

#[test]
fn axial_mode_decays_as_the_damped_oscillator() {
    // m* = m/2, k = EA/L: ω² = 2EA/(L m).
    let area = std::f64::consts::PI * L * L / 4.0;
    let omega = (2.0 * E * area / (L * sphere_mass())).sqrt();
    let v = 1e-6 * L * omega; // a strain amplitude of ~1e-6
    check_mode("axial", omega, v / L, [[-0.5 * v, 0.0, 0.0], [0.5 * v, 0.0, 0.0]], [[0.0; 3]; 2], |sim| {
        beam_deformation_now(&sim.particles, &sim.beams, 0).strain
    });
}

#[test]
fn bending_mode_decays_as_the_damped_oscillator() {
    // Counter-rotation about ẑ ⊥ the chord, φ_i = −φ_j = θ: I θ̈ = −(4 − 2)·EI/L·θ, ω² = 2EI/(L I).
    let second_moment = std::f64::consts::PI * L.powi(4) / 64.0;
    let omega = (2.0 * E * second_moment / (L * sphere_inertia())).sqrt();
    let w = 1e-6 * omega;
    check_mode("bending", omega, w, [[0.0; 3]; 2], [[0.0, 0.0, w], [0.0, 0.0, -w]], |sim| {
        beam_deformation_now(&sim.particles, &sim.beams, 0).phi[0].z
    });
}

#[test]
fn torsion_mode_decays_as_the_damped_oscillator() {
    // Counter-twist about the chord, ψ = θ_j − θ_i: I/2·ψ̈ = −GJ/L·ψ, ω² = 2GJ/(L I).
    let polar = std::f64::consts::PI * L.powi(4) / 32.0;
    let omega = (2.0 * G * polar / (L * sphere_inertia())).sqrt();
    let w = 1e-6 * omega;
    check_mode("torsion", omega, 2.0 * w, [[0.0; 3]; 2], [[-w, 0.0, 0.0], [w, 0.0, 0.0]], |sim| {
        beam_deformation_now(&sim.particles, &sim.beams, 0).twist_rad
    });
}

#[test]
fn an_undamped_scene_runs_the_undamped_kernel_to_the_bit() {
    // A ratio of 0 declares no damping: the same bits as a scene without the key.
    let area = std::f64::consts::PI * L * L / 4.0;
    let omega = (2.0 * E * area / (L * sphere_mass())).sqrt();
    let dt = 2.0 * std::f64::consts::PI / omega / 400.0;
    let v = 1e-6 * L * omega;
    let text = scene("axial", [[-0.5 * v, 0.1 * v, 0.0], [0.5 * v, 0.0, 0.0]], [[0.0, 0.0, 3.0], [1.0, 0.0, 0.0]], dt);
    let mut zero =
        common::simulation(&text.replace("beam_damping_ratio_axial = 0.1", "beam_damping_ratio_axial = 0.0"));
    let mut none = common::simulation(&text.replace("beam_damping_ratio_axial = 0.1", ""));
    assert!(zero.physics.beams.unwrap().damping.is_none());
    for _ in 0..500 {
        zero.step().unwrap();
        none.step().unwrap();
    }
    let bits = |s: &Simulation| s.particles.pos.iter().flat_map(|p| p.iter().map(|x| x.to_bits())).collect::<Vec<_>>();
    assert_eq!(bits(&zero), bits(&none));
    assert_eq!(zero.energies().beam_damping_dissipated_j, 0.0);
}

/// The scene of the fidelity diagnosis' defect: a viscous friction rate γ_t = 10⁷ s⁻¹ at 6 ns on
/// a small lattice ball. Gear-6 is stable on a purely viscous ẍ = −Γẋ only to Γ·Δt = 0.163
/// (engine::guards), and a contact's friction rate on its spheres' rotation is 4–5 γ_t, so the
/// guard must refuse the step and name it; the same scene at γ_t = 0.05 s⁻¹ passes.
#[test]
fn the_guard_refuses_a_viscous_rate_beyond_stability() {
    let scene = |gamma_t: f64| {
        common::lattice_ball_scene("viscous", 1, 3e-3, 50.0, &format!("[contact]\ngamma_t_per_s = {gamma_t:e}\n"))
            .replace("time_step_s = 3e-9", "time_step_s = 6e-9")
    };
    let refused = sonofrag::scene::build(&sonofrag::scene::Scene::from_toml(&scene(1e7), "viscous").unwrap())
        .err()
        .expect("γ_t = 1e7 s⁻¹ at 6 ns must be refused")
        .to_string();
    assert!(refused.contains("integrator.time_step_s") && refused.contains("critical time step"), "{refused}");
    let ok = common::built(&scene(0.05));
    assert!(ok.critical_time_step_s > 6e-9);
    // Below the refused rate by the guard's own bound, the run stays stable: γ_t such that
    // the critical step is 6 ns / 0.9 runs 2000 steps with its balance closed.
    let critical_at = |gamma_t: f64| {
        common::built(&scene(gamma_t).replace("time_step_s = 6e-9", "time_step_s = 1e-12")).critical_time_step_s
    };
    let (mut lo, mut hi): (f64, f64) = (0.05, 1e7);
    for _ in 0..40 {
        let mid = (lo * hi).sqrt();
        if critical_at(mid) > 6e-9 / 0.9 { lo = mid } else { hi = mid }
    }
    let mut sim = common::simulation(&scene(lo));
    let e0 = sim.energies();
    for _ in 0..2000 {
        sim.step().unwrap();
    }
    let e1 = sim.energies();
    let error = (e1.balance_j() - e0.balance_j()).abs() / e0.mechanical_j();
    println!("largest accepted γ_t at 6 ns / 0.9: {lo:.3e} s⁻¹, balance error after 2000 steps {error:.2e}");
    // The balance of a stable run closes to the integrator's error; an unstable one grows
    // without bound (the diagnosis saw an error of 10).
    assert!(error < 1e-2, "balance error {error:e} at the largest accepted rate");
}
