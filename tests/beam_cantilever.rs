//! A clamped chain of bonded particles under a tip load, relaxed to rest, against beam theory
//! (model.md §2.2, §10.2).
//!
//! n = 11 spheres of diameter d = 0.5 mm on the x-axis at spacing L = d, 10 beams, total length
//! ℓ = 10·L = 5 mm, sphere 0 clamped (`fixed = true`). In the small-deflection limit the
//! co-rotational beam of §2.2 is exactly the cubic-Hermite Euler–Bernoulli element, and for a
//! point load Hermite elements reproduce the continuum solution at the nodes, so the only
//! departures from the closed forms are geometric nonlinearity, O((δ/ℓ)²) ~ 1e-8 at the
//! δ/ℓ ~ 1e-4 used here, the residual motion after relaxation, and round-off. The tests assert
//! the 0.5 % asked of them and, separately, 1e-6, which those three effects stay far below.

use sonofrag::engine::math::{Quat, Vec3};
use sonofrag::engine::simulation::Simulation;
use sonofrag::scene::{self, Scene};

const N: usize = 11;
const L: f64 = 0.5e-3;
const D: f64 = 0.5e-3;
const E: f64 = 6e9;
const G: f64 = 6e9;
const RHO: f64 = 3000.0;

fn ell() -> f64 {
    (N - 1) as f64 * L
}
fn ei() -> f64 {
    E * std::f64::consts::PI * D.powi(4) / 64.0
}
fn gj() -> f64 {
    G * std::f64::consts::PI * D.powi(4) / 32.0
}
fn ea() -> f64 {
    E * std::f64::consts::PI * D * D / 4.0
}
fn sphere_mass() -> f64 {
    RHO * 4.0 / 3.0 * std::f64::consts::PI * (0.5 * D).powi(3)
}

fn scene_text(force: Vec3, torque: Vec3, damping_per_s: f64, dt: f64) -> String {
    let mut s = format!(
        r#"
name = "cantilever"
[material]
particle_density_kg_per_m3 = {RHO}
beam_youngs_modulus_pa = {E}
beam_shear_modulus_pa = {G}
beam_diameter_m = {D}
beam_shear_prefactor = 6.0
[interactions]
particle_contact = false
plate_contact = false
beam_failure = false
background_damping_per_s = {damping_per_s:e}
[target]
kind = "none"
[integrator]
scheme = "verlet"
time_step_s = {dt:e}
[particles]
"#
    );
    for k in 0..N {
        s += &format!("[[particles.sphere]]\nradius_m = {}\nposition_m = [{:e}, 0.0, 0.0]\n", 0.5 * D, k as f64 * L);
        if k == 0 {
            s += "fixed = true\n";
        }
        if k == N - 1 {
            s += &format!("force_n = [{:e}, {:e}, {:e}]\n", force.x, force.y, force.z);
            s += &format!("torque_n_m = [{:e}, {:e}, {:e}]\n", torque.x, torque.y, torque.z);
        }
    }
    for k in 0..N - 1 {
        s += &format!("[[beams.beam]]\ni = {k}\nj = {}\n", k + 1);
    }
    s
}

/// The rotation vector of a unit quaternion (angle |θ| about θ/|θ|).
fn rotation_vector(q: &Quat) -> Vec3 {
    let v = Vec3::new(q.i, q.j, q.k);
    let s = v.norm();
    if s == 0.0 { Vec3::zeros() } else { v * (2.0 * s.atan2(q.w) / s) }
}

struct Rest {
    tip_displacement: Vec3,
    tip_rotation: Vec3,
    kinetic_j: f64,
    elastic_j: f64,
    steps: u64,
}

/// Builds the scene, takes dt = ½ the critical step, and relaxes with viscous damping
/// c = 2ω₁ (ω₁ the estimated first-mode frequency of the loaded deformation): that mode is then
/// critically damped, decaying like (1 + ω₁t)e^{−ω₁t}, and every higher mode is underdamped with
/// envelope e^{−ct/2} = e^{−ω₁t}. Running to ω₁t = 45 leaves (1 + 45)e^{−45} ≈ 1e-18 of the
/// initial transient amplitude, far below the tolerances, even if the estimate of ω₁ is off by
/// a factor ~1.5 (then ω₁t ≥ 30 in the worse direction, residual ~1e-12).
fn relax(force: Vec3, torque: Vec3, omega1: f64) -> Rest {
    let damping = 2.0 * omega1;
    let probe = scene::build(&Scene::from_toml(&scene_text(force, torque, damping, 1e-12), "probe").unwrap()).unwrap();
    let dt = 0.5 * probe.critical_time_step_s;
    let built =
        scene::build(&Scene::from_toml(&scene_text(force, torque, damping, dt), "cantilever").unwrap()).unwrap();
    assert!(dt < built.critical_time_step_s);
    // Explicit damping is stable for c·dt < 2 with a wide margin here.
    assert!(damping * dt < 0.2, "c·dt = {}", damping * dt);
    let x0 = built.particles.pos[N - 1];
    let mut sim = Simulation::new(built.physics, built.particles, built.beams, built.loads);
    let steps = (45.0 / omega1 / dt).ceil() as u64;
    for _ in 0..steps {
        sim.step().unwrap();
    }
    assert_eq!(sim.particles.pos[0], Vec3::zeros(), "the clamp moved");
    assert_eq!(sim.particles.quat[0], Quat::identity(), "the clamp rotated");
    let e = sim.energies();
    Rest {
        tip_displacement: sim.particles.pos[N - 1] - x0,
        tip_rotation: rotation_vector(&sim.particles.quat[N - 1]),
        kinetic_j: e.kinetic_j(),
        elastic_j: e.beam_elastic_j,
        steps,
    }
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// The 0.5 % of the brief and the tight bound argued in the module comment.
fn check(what: &str, got: f64, want: f64) {
    let err = rel(got, want);
    println!("{what}: {got:.12e}, closed form {want:.12e}, rel err {err:.2e}");
    assert!(err < 5e-3, "{what}: off by more than 0.5 %");
    assert!(err < 1e-6, "{what}: off by {err:e}, more than the O((δ/ℓ)²) nonlinearity allows");
}

/// At rest the stored energy is half the work of the constant load (Clapeyron): U = ½ P·δ.
/// Relaxed to a residual ~1e-12 of the response, the kinetic energy is ~1e-24 of U; asserting
/// 1e-12 proves rest without being fragile.
fn check_rest(r: &Rest, work_at_rest: f64) {
    println!(
        "after {} steps: kinetic {:.3e} J, elastic {:.6e} J, ½·load·displacement {:.6e} J",
        r.steps,
        r.kinetic_j,
        r.elastic_j,
        0.5 * work_at_rest
    );
    assert!(r.kinetic_j < 1e-12 * r.elastic_j, "not at rest: kinetic/elastic = {:e}", r.kinetic_j / r.elastic_j);
    assert!(rel(r.elastic_j, 0.5 * work_at_rest) < 1e-6, "Clapeyron: U ≠ ½ P·δ");
}

#[test]
fn transverse_tip_load_gives_euler_bernoulli_deflection_and_rotation() {
    let l = ell();
    // δ/ℓ = 1e-4: P = 3EI·δ/ℓ³.
    let p = 3.0 * ei() * 1e-4 * l / l.powi(3);
    // First bending mode of a clamped–free beam: ω₁ = 1.875²·√(EI/(μℓ⁴)), μ = m/L the mass per
    // length of the chain, ≈ 3.0e4 rad/s (period ~0.2 ms). The spheres' rotary inertia lowers it
    // by a few per cent; the relaxation budget covers that.
    let omega1 = 1.875f64.powi(2) * (ei() / (sphere_mass() / L * l.powi(4))).sqrt();
    let r = relax(Vec3::new(0.0, p, 0.0), Vec3::zeros(), omega1);
    check("tip deflection Pℓ³/(3EI)", r.tip_displacement.y, p * l.powi(3) / (3.0 * ei()));
    check("tip rotation Pℓ²/(2EI)", r.tip_rotation.z, p * l * l / (2.0 * ei()));
    // Nothing out of the loading plane, and the axial shortening is second order, ~δ²/ℓ.
    assert!(r.tip_displacement.z.abs() < 1e-12 * r.tip_displacement.y);
    assert!(r.tip_rotation.x.abs() < 1e-9 * r.tip_rotation.z && r.tip_rotation.y.abs() < 1e-9 * r.tip_rotation.z);
    assert!(r.tip_displacement.x.abs() < 1e-3 * r.tip_displacement.y);
    check_rest(&r, p * r.tip_displacement.y);
}

#[test]
fn tip_torque_gives_twist_t_ell_over_gj() {
    let l = ell();
    // Twist 1e-4 rad at the tip.
    let t = 1e-4 * gj() / l;
    // Fixed–free torsional chain of 10 rotors (I = 0.4·m·(d/2)², k = GJ/L):
    // ω₁ = 2√(k/I)·sin(π/42) ≈ 5.8e5 rad/s.
    let inertia = 0.4 * sphere_mass() * (0.5 * D).powi(2);
    let omega1 = 2.0 * (gj() / L / inertia).sqrt() * (std::f64::consts::PI / (2.0 * (2.0 * 10.0 + 1.0))).sin();
    let r = relax(Vec3::zeros(), Vec3::new(t, 0.0, 0.0), omega1);
    check("tip twist Tℓ/(GJ)", r.tip_rotation.x, t * l / gj());
    assert!(r.tip_displacement.norm() < 1e-12 * l);
    check_rest(&r, t * r.tip_rotation.x);
}

#[test]
fn axial_tip_load_gives_p_ell_over_ea() {
    let l = ell();
    // Strain 1e-4.
    let p = 1e-4 * ea();
    // Fixed–free chain of 10 masses on springs k = EA/L: ω₁ = 2√(k/m)·sin(π/42) ≈ 5.2e5 rad/s.
    let omega1 = 2.0 * (ea() / L / sphere_mass()).sqrt() * (std::f64::consts::PI / 42.0).sin();
    let r = relax(Vec3::new(p, 0.0, 0.0), Vec3::zeros(), omega1);
    check("tip extension Pℓ/(EA)", r.tip_displacement.x, p * l / ea());
    assert!(r.tip_rotation.norm() == 0.0 && r.tip_displacement.y == 0.0 && r.tip_displacement.z == 0.0);
    check_rest(&r, p * r.tip_displacement.x);
}
