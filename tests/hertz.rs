//! Hertz collisions without damping or friction, against the closed-form solution (model.md §10.3).
//!
//! For F = k·ξ^{3/2} and a reduced mass m*, energy conservation during the contact reads
//! ½m*ξ̇² + (2/5)k·ξ^{5/2} = ½m*v², so
//!
//! * the deepest overlap (ξ̇ = 0) is δ_max = (5m*v²/(4k))^{2/5};
//! * the peak force is F_max = k·δ_max^{3/2};
//! * with x = ξ/δ_max, ξ̇ = v·√(1 − x^{5/2}), and the contact lasts
//!   t_c = 2·(δ_max/v)·∫₀¹ dx/√(1 − x^{5/2}).
//!
//! The integral: with u = x^{5/2}, dx = (2/5)u^{−3/5}du, so
//! ∫₀¹ dx/√(1 − x^{5/2}) = (2/5)·B(2/5, 1/2) = (2/5)·Γ(2/5)Γ(1/2)/Γ(9/10) = √π·Γ(7/5)/Γ(9/10)
//! (Γ(7/5) = (2/5)Γ(2/5)), hence t_c = 2√π·Γ(7/5)/Γ(9/10)·δ_max/v = 2.943275·δ_max/v.
//! With Γ(7/5) = 0.887264, Γ(9/10) = 1.068629: 2·1.772454·0.887264/1.068629 = 2.943275.
//! `the_contact_time_constant_is_right` recomputes it by quadrature.
//!
//! Measurement: the collision is stepped with Δt ≈ t_c/2000 and sampled every step. The peak of a
//! smooth curve sampled at spacing Δt is missed by at most ≈ ½|f''|(Δt/2)² ≈ (π/2000)²/8·f_max
//! ≈ 3e-7 relative (the overlap is ≈ δ_max·sin(πt/t_c) near its peak); the duration, taken from
//! linear interpolation of the overlap at its two zero crossings, is exact to far better than
//! Δt/t_c = 5e-4 (ξ is linear in t at the crossings, up to a t^{5/2} term). A 0.5 % tolerance
//! therefore measures the engine, not the sampling.

use sonofrag::engine::simulation::Simulation;
use sonofrag::scene::{self, Scene};

/// 2√π·Γ(7/5)/Γ(9/10): t_c = HERTZ_TIME_FACTOR·δ_max/v (derivation in the module comment).
const HERTZ_TIME_FACTOR: f64 = 2.943_275_184;

/// [C08]-like particle material (model.md §5): ρ = 3000 kg/m³, E_p = 3 GPa, ν_p = 0.2.
const DENSITY: f64 = 3000.0;

fn sphere_mass(radius: f64) -> f64 {
    DENSITY * 4.0 / 3.0 * std::f64::consts::PI * radius.powi(3)
}

/// The closed-form collision of a Hertz contact.
#[derive(Clone, Copy, Debug)]
struct Analytic {
    max_overlap_m: f64,
    contact_time_s: f64,
    peak_force_n: f64,
}

impl Analytic {
    fn new(effective_modulus_pa: f64, r_eff: f64, m_eff: f64, v: f64) -> Self {
        let k = 4.0 / 3.0 * effective_modulus_pa * r_eff.sqrt();
        let d = (5.0 * m_eff * v * v / (4.0 * k)).powf(0.4);
        Self { max_overlap_m: d, contact_time_s: HERTZ_TIME_FACTOR * d / v, peak_force_n: k * d.powf(1.5) }
    }
}

/// What the stepped collision showed.
#[derive(Clone, Copy, Debug)]
struct Measured {
    contact_time_s: f64,
    max_overlap_m: f64,
    peak_force_n: f64,
    /// Normal separating speed once the contact is over.
    rebound_speed_m_per_s: f64,
}

/// Overlap \[m], contact force magnitude \[N] and normal separating speed \[m/s] of the one contact.
type Probe = fn(&Simulation) -> (f64, f64, f64);

fn pair_probe(sim: &Simulation) -> (f64, f64, f64) {
    let p = &sim.particles;
    let d = p.pos[1] - p.pos[0];
    let n = d / d.norm();
    let overlap = p.radius[0] + p.radius[1] - d.norm();
    (overlap, p.force[1].norm(), (p.vel[1] - p.vel[0]).dot(&n))
}

fn plate_probe(sim: &Simulation) -> (f64, f64, f64) {
    let p = &sim.particles;
    // The plate is static at height 0.
    (p.radius[0] - p.pos[0].z, p.force[0].z, p.vel[0].z)
}

/// Steps through one collision, sampling every step: the overlap at the corrected state, the force
/// of the evaluation that led to it.
fn measure(sim: &mut Simulation, probe: Probe, max_steps: usize) -> Measured {
    let dt = sim.physics.time_step_s;
    let (mut prev_overlap, ..) = probe(sim);
    assert!(prev_overlap < 0.0, "the collision must start with a gap");
    let (mut t_in, mut t_out) = (None, None);
    let (mut max_overlap, mut peak_force) = (0.0f64, 0.0f64);
    let mut after = 0;
    for _ in 0..max_steps {
        sim.step().expect("finite state");
        let (overlap, force, _) = probe(sim);
        let t = sim.time_s;
        // Linear interpolation of the overlap between the two samples around each crossing.
        let crossing = t - dt * overlap / (overlap - prev_overlap);
        if prev_overlap <= 0.0 && overlap > 0.0 && t_in.is_none() {
            t_in = Some(crossing);
        }
        if prev_overlap > 0.0 && overlap <= 0.0 && t_out.is_none() {
            t_out = Some(crossing);
        }
        if t_in.is_some() && t_out.is_none() {
            max_overlap = max_overlap.max(overlap);
            peak_force = peak_force.max(force);
        }
        prev_overlap = overlap;
        if let Some(out) = t_out {
            // Gear's higher derivatives relax to zero over a few steps after the force ends; read
            // the rebound once they have (the free flight after that is exact).
            after += 1;
            if after == 50 {
                let (_, _, speed) = probe(sim);
                return Measured {
                    contact_time_s: out - t_in.unwrap(),
                    max_overlap_m: max_overlap,
                    peak_force_n: peak_force,
                    rebound_speed_m_per_s: speed,
                };
            }
        }
    }
    panic!("the collision did not end within {max_steps} steps (in: {t_in:?}, out: {t_out:?})");
}

fn material_toml() -> String {
    format!(
        "[material]\nparticle_density_kg_per_m3 = {DENSITY:?}\nparticle_youngs_modulus_pa = 3.0e9\n\
         particle_poisson_ratio = 0.2\nhertz_prefactor = \"as_printed\"\n"
    )
}

const NO_DISSIPATION: &str = "damping = false\nfriction = false\nbeams = false\nbeam_failure = false\n";

/// Two spheres approaching head-on along x at relative speed v, a short gap apart.
fn pair_collision(r: [f64; 2], v: f64, scheme: &str, steps_per_contact: f64) -> (Measured, Analytic, f64) {
    let m = [sphere_mass(r[0]), sphere_mass(r[1])];
    let m_eff = m[0] * m[1] / (m[0] + m[1]);
    let r_eff = r[0] * r[1] / (r[0] + r[1]);
    // The time step follows the analytic contact time, so the modulus must be known first.
    let probe_scene = pair_scene(r, v, 1e-9, scheme, 1e-6);
    let e_eff = scene::build(&probe_scene).expect("valid scene").physics.pair_contact.unwrap().law.effective_modulus_pa;
    let expected = Analytic::new(e_eff, r_eff, m_eff, v);
    let dt = expected.contact_time_s / steps_per_contact;
    // A gap of 10.37 steps of free flight: the first contact falls inside a step.
    let built = scene::build(&pair_scene(r, v, dt, scheme, 10.37 * v * dt)).expect("valid scene");
    let mut sim = Simulation::new(built.physics, built.particles, built.beams, built.loads);
    let max_steps = (3.0 * steps_per_contact) as usize;
    (measure(&mut sim, pair_probe, max_steps), expected, dt)
}

fn pair_scene(r: [f64; 2], v: f64, dt: f64, scheme: &str, gap: f64) -> Scene {
    let x = 0.5 * (r[0] + r[1] + gap);
    let text = format!(
        "[[particles.sphere]]\nradius_m = {r0:?}\nposition_m = [{xl:?}, 0.0, 0.0]\nvelocity_m_per_s = [{vh:?}, 0.0, 0.0]\n\
         [[particles.sphere]]\nradius_m = {r1:?}\nposition_m = [{x:?}, 0.0, 0.0]\nvelocity_m_per_s = [{vl:?}, 0.0, 0.0]\n\
         {mat}[interactions]\n{NO_DISSIPATION}particle_contact = true\nplate_contact = false\n\
         [target]\nkind = \"none\"\n[integrator]\nscheme = \"{scheme}\"\ntime_step_s = {dt:?}\n",
        r0 = r[0],
        r1 = r[1],
        xl = -x,
        vh = 0.5 * v,
        vl = -0.5 * v,
        mat = material_toml(),
    );
    Scene::from_toml(&text, "pair").expect("scene parses")
}

fn plate_scene(r: f64, v: f64, dt: f64, scheme: &str, gap: f64) -> Scene {
    let text = format!(
        "[[particles.sphere]]\nradius_m = {r:?}\nposition_m = [0.0, 0.0, {z:?}]\nvelocity_m_per_s = [0.0, 0.0, {vz:?}]\n\
         {mat}[interactions]\n{NO_DISSIPATION}particle_contact = false\nplate_contact = true\n\
         [target]\nkind = \"static\"\nheight_m = 0.0\nyoungs_modulus_pa = 70.0e9\n\
         [integrator]\nscheme = \"{scheme}\"\ntime_step_s = {dt:?}\n",
        z = r + gap,
        vz = -v,
        mat = material_toml(),
    );
    Scene::from_toml(&text, "plate").expect("scene parses")
}

/// A sphere hitting the static plate at speed v; also returns the engine's own plate record.
fn plate_collision(
    r: f64,
    v: f64,
    scheme: &str,
    steps_per_contact: f64,
) -> (Measured, Analytic, f64, sonofrag::engine::simulation::PlateRecord) {
    let e_eff = scene::build(&plate_scene(r, v, 1e-9, scheme, 1e-6))
        .expect("valid scene")
        .physics
        .plate
        .unwrap()
        .law
        .effective_modulus_pa;
    // Against a plate the reduced mass is the sphere's and R_eff = R (model.md §4.1).
    let expected = Analytic::new(e_eff, r, sphere_mass(r), v);
    let dt = expected.contact_time_s / steps_per_contact;
    let built = scene::build(&plate_scene(r, v, dt, scheme, 10.37 * v * dt)).expect("valid scene");
    let mut sim = Simulation::new(built.physics, built.particles, built.beams, built.loads);
    let max_steps = (3.0 * steps_per_contact) as usize;
    let measured = measure(&mut sim, plate_probe, max_steps);
    (measured, expected, dt, sim.plate)
}

fn rel(measured: f64, expected: f64) -> f64 {
    (measured - expected) / expected
}

/// Contact time, deepest overlap and peak force within 0.5 %, rebound speed within `rebound_tol`.
fn check(label: &str, m: &Measured, a: &Analytic, v: f64, rebound_tol: f64) -> [f64; 4] {
    let errors = [
        rel(m.contact_time_s, a.contact_time_s),
        rel(m.max_overlap_m, a.max_overlap_m),
        rel(m.peak_force_n, a.peak_force_n),
        rel(m.rebound_speed_m_per_s, v),
    ];
    println!(
        "{label}: t_c {:.6e} s (analytic {:.6e}, rel {:+.2e}); δ_max {:.6e} m ({:.6e}, {:+.2e}); \
         F_max {:.6e} N ({:.6e}, {:+.2e}); rebound {:.9} m/s (rel {:+.2e})",
        m.contact_time_s,
        a.contact_time_s,
        errors[0],
        m.max_overlap_m,
        a.max_overlap_m,
        errors[1],
        m.peak_force_n,
        a.peak_force_n,
        errors[2],
        m.rebound_speed_m_per_s,
        errors[3],
    );
    for (name, e) in ["contact time", "max overlap", "peak force"].iter().zip(&errors) {
        assert!(e.abs() < 5e-3, "{label}: {name} off by {e:+.3e}");
    }
    assert!(errors[3].abs() < rebound_tol, "{label}: rebound speed off by {:+.3e}", errors[3]);
    errors
}

/// Gear-6 conserves the collision's energy to 1e-6 relative at Δt = t_c/2000 (a high-order scheme:
/// its error on the contact is far below that; see the measured values in the test output).
const GEAR_REBOUND_TOL: f64 = 1e-6;

const R1: f64 = 0.25e-3;
/// D2 = 0.95·D1 (model.md §1).
const R2: f64 = 0.2375e-3;

#[test]
fn the_contact_time_constant_is_right() {
    // ∫₀¹ dx/√(1 − x^{5/2}) with x = 1 − y², which removes the endpoint singularity: the integrand
    // 2y/√(1 − (1 − y²)^{5/2}) is smooth on [0, 1], and the midpoint rule converges as 1/n².
    let n = 200_000;
    let h = 1.0 / n as f64;
    let integral: f64 = (0..n)
        .map(|i| {
            let y = (i as f64 + 0.5) * h;
            2.0 * y / (1.0 - (1.0 - y * y).powf(2.5)).sqrt()
        })
        .sum::<f64>()
        * h;
    assert!((2.0 * integral - HERTZ_TIME_FACTOR).abs() < 1e-8, "2∫ = {}", 2.0 * integral);
}

#[test]
fn equal_spheres_head_on_gear6() {
    for v in [1.0, 10.0] {
        let (m, a, _) = pair_collision([R1, R1], v, "gear6", 2000.0);
        check(&format!("pair R = {R1} m, v = {v} m/s, gear6"), &m, &a, v, GEAR_REBOUND_TOL);
    }
}

#[test]
fn unequal_spheres_head_on_gear6() {
    let v = 1.0;
    let (m, a, _) = pair_collision([R1, R2], v, "gear6", 2000.0);
    check(&format!("pair R = {R1}/{R2} m, v = {v} m/s, gear6"), &m, &a, v, GEAR_REBOUND_TOL);
}

#[test]
fn sphere_on_static_plate_gear6() {
    for v in [1.0, 10.0] {
        let (m, a, dt, record) = plate_collision(R1, v, "gear6", 2000.0);
        check(&format!("plate R = {R1} m, v = {v} m/s, gear6"), &m, &a, v, GEAR_REBOUND_TOL);
        // The engine's own plate record samples the predicted states, one per step: its peak
        // values agree with the analytic ones to the same 0.5 %, its contact window to ±2 steps.
        assert!(rel(record.peak_force_n, a.peak_force_n).abs() < 5e-3, "record {record:?}");
        assert!(rel(record.max_overlap_m, a.max_overlap_m).abs() < 5e-3, "record {record:?}");
        let window = record.last_contact_s.unwrap() - record.first_contact_s.unwrap();
        assert!(
            (window - a.contact_time_s).abs() <= 2.0 * dt,
            "record window {window:e} s vs {:e} s",
            a.contact_time_s
        );
    }
}

/// Velocity Verlet is second order: its error on the contact scales as (Δt/t_c)². At Δt = t_c/2000
/// that is of order (π/2000)² ≈ 2.5e-6 times a constant of order one, so 1e-5 on the rebound speed
/// (and the common 0.5 % on t_c, δ_max, F_max) is a bound its order justifies.
#[test]
fn collisions_with_verlet() {
    for v in [1.0, 10.0] {
        let (m, a, _) = pair_collision([R1, R1], v, "verlet", 2000.0);
        check(&format!("pair R = {R1} m, v = {v} m/s, verlet"), &m, &a, v, 1e-5);
        let (m, a, _, _) = plate_collision(R1, v, "verlet", 2000.0);
        check(&format!("plate R = {R1} m, v = {v} m/s, verlet"), &m, &a, v, 1e-5);
    }
}

/// Convergence when Δt halves (t_c/1000 → t_c/2000), pair at 1 m/s.
///
/// * Verlet's contact-time error falls as Δt²: ratio 4 (measured 4.00).
/// * The rebound-speed (energy) error of both schemes falls as Δt^{5/2}: ratio 2^{5/2} ≈ 5.66
///   (measured 5.66 for both, and the errors agree to 3 digits, −1.3e-8 then −2.3e-9). It is set
///   by the two steps in which the contact opens and closes: there F ∝ (t − t₀)^{3/2} is not
///   smooth, and a step that integrates it as if it were misses an impulse ∝ k·v^{3/2}·Δt^{5/2},
///   i.e. a relative speed error ∝ (Δt/t_c)^{5/2}. Gear-6's formal order does not help there; it
///   shows in the contact time instead (error 3e-9 then 6e-10, against Verlet's 5e-7 then 1.3e-7).
#[test]
fn convergence_when_the_time_step_halves() {
    let errors = |scheme: &str, n: f64| {
        let (m, a, _) = pair_collision([R1, R1], 1.0, scheme, n);
        (rel(m.contact_time_s, a.contact_time_s), m.rebound_speed_m_per_s - 1.0)
    };
    for scheme in ["verlet", "gear6"] {
        let (tc1, reb1) = errors(scheme, 1000.0);
        let (tc2, reb2) = errors(scheme, 2000.0);
        println!(
            "{scheme}: t_c error {tc1:+.3e} → {tc2:+.3e} (ratio {:.2}); rebound error {reb1:+.3e} → {reb2:+.3e} \
             (ratio {:.2})",
            tc1 / tc2,
            reb1 / reb2
        );
        // 2^{5/2} = 5.66 within ±15 %: the local-error argument fixes the exponent, not the constant.
        assert!((reb1 / reb2 - 5.66).abs() < 0.85, "{scheme}: rebound error ratio {}", reb1 / reb2);
        if scheme == "verlet" {
            assert!((tc1 / tc2 - 4.0).abs() < 0.4, "verlet: contact time error ratio {}", tc1 / tc2);
        } else {
            assert!(tc2.abs() < 1e-8, "gear6: contact time error {tc2:e}");
        }
    }
}

/// model.md §10.3 prints t_c = 4.22 µs at 1 m/s and 2.66 µs at 10 m/s for a "particle pair" with the
/// [C08] prefactor and ν_p = 0.2. Those numbers are those of a D1/D2 pair (R = 0.25/0.2375 mm:
/// 4.2216 µs and 2.6636 µs); two D1 spheres give 4.336 µs and 2.736 µs instead. The engine's pair
/// must reproduce the printed values to their printed precision (±0.005 µs).
#[test]
fn pair_matches_the_printed_reference_contact_times() {
    for (v, printed_s) in [(1.0, 4.22e-6), (10.0, 2.66e-6)] {
        let (m, _, _) = pair_collision([R1, R2], v, "gear6", 2000.0);
        println!("D1/D2 pair at {v} m/s: t_c = {:.4e} s, printed {printed_s:e} s", m.contact_time_s);
        assert!(
            (m.contact_time_s - printed_s).abs() < 0.005e-6,
            "t_c = {:e} s vs printed {printed_s:e} s",
            m.contact_time_s
        );
    }
}
