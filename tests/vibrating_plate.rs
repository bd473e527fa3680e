//! A sphere on the vibrating plate z_w(t) = a·sin(2πt/w) (model.md §4.3): it follows the drive, and
//! the plate's work closes the energy balance.
//!
//! There is no gravity in the engine, so a constant external force −F_h·ẑ holds the sphere on the
//! plate. Its static overlap is ξ₀ = (F_h/k)^{2/3} with k = 4/3·E*·√R, and the linearised contact
//! is a spring k_n = dF/dξ = 3/2·k·ξ₀^{1/2}, i.e. a resonance ω_c = √(k_n/m). A drive at ω ≪ ω_c
//! whose acceleration a·ω² stays below F_h/m keeps the sphere in contact, and the sphere then moves
//! as z(t) = z₀ + A·sin ωt with A = a/(1 − (ω/ω_c)²) (base excitation of an undamped oscillator).

use std::f64::consts::{PI, TAU};

use sonofrag::engine::simulation::Simulation;
use sonofrag::scene::{self, Scene};

const RADIUS: f64 = 0.25e-3;
const DENSITY: f64 = 3000.0;
/// Holding force \[N]: F_h/m = 5.1e4 m/s².
const HOLD_N: f64 = 0.01;

fn mass() -> f64 {
    DENSITY * 4.0 / 3.0 * PI * RADIUS.powi(3)
}

/// The holding-force scene; `z` and `vz` are the sphere's initial height and speed.
fn scene_text(amplitude: f64, period: f64, dt: f64, scheme: &str, z: f64, vz: f64, hold: f64) -> String {
    format!(
        "[[particles.sphere]]\nradius_m = {RADIUS:?}\nposition_m = [0.0, 0.0, {z:?}]\n\
         velocity_m_per_s = [0.0, 0.0, {vz:?}]\nforce_n = [0.0, 0.0, {f:?}]\n\
         [material]\nparticle_density_kg_per_m3 = {DENSITY:?}\nparticle_youngs_modulus_pa = 3.0e9\n\
         particle_poisson_ratio = 0.2\n\
         [interactions]\nbeams = false\nbeam_failure = false\nparticle_contact = false\nplate_contact = true\n\
         damping = false\nfriction = false\n\
         [target]\nkind = \"vibrating\"\nheight_m = 0.0\namplitude_m = {amplitude:?}\nperiod_s = {period:?}\n\
         phase_rad = 0.0\nyoungs_modulus_pa = 70.0e9\n\
         [integrator]\nscheme = \"{scheme}\"\ntime_step_s = {dt:?}\n",
        f = -hold,
    )
}

/// The resting sphere's static overlap ξ₀ \[m] and contact resonance ω_c \[rad/s].
struct Rest {
    overlap_m: f64,
    omega_c: f64,
}

fn rest() -> Rest {
    // Any valid scene gives the plate's effective modulus.
    let probe = Scene::from_toml(&scene_text(1e-6, 1e-4, 1e-9, "gear6", RADIUS, 0.0, HOLD_N), "probe").unwrap();
    let e_eff = scene::build(&probe).expect("valid scene").physics.plate.unwrap().law.effective_modulus_pa;
    let k = 4.0 / 3.0 * e_eff * RADIUS.sqrt();
    let overlap_m = (HOLD_N / k).powf(2.0 / 3.0);
    let k_n = 1.5 * k * overlap_m.sqrt();
    Rest { overlap_m, omega_c: (k_n / mass()).sqrt() }
}

/// Starts the sphere at its static overlap, moving with the steady-state velocity A·ω, so that the
/// free oscillation at ω_c is not excited (to first order).
fn resting_sphere(amplitude: f64, period: f64, dt: f64, scheme: &str) -> Simulation {
    let rest = rest();
    let omega = TAU / period;
    let response = amplitude / (1.0 - (omega / rest.omega_c).powi(2));
    let text = scene_text(amplitude, period, dt, scheme, RADIUS - rest.overlap_m, response * omega, HOLD_N);
    let built = scene::build(&Scene::from_toml(&text, "resting").unwrap()).expect("valid scene");
    Simulation::new(built.physics, built.particles, built.beams, built.loads)
}

/// Amplitude of the Fourier component of `x` (uniform samples over the record length `t_total`)
/// at `cycles` cycles per record: the least-squares sinusoid fit at that frequency, exact for an
/// integer number of cycles; returns (amplitude, phase of the sine).
fn fourier(x: &[f64], cycles: f64) -> (f64, f64) {
    let n = x.len() as f64;
    let (mut s, mut c) = (0.0, 0.0);
    for (i, v) in x.iter().enumerate() {
        let phase = TAU * cycles * i as f64 / n;
        s += v * phase.sin();
        c += v * phase.cos();
    }
    let (s, c) = (2.0 * s / n, 2.0 * c / n);
    ((s * s + c * c).sqrt(), c.atan2(s))
}

/// Drive: a = 5 µm, w = 200 µs. Then ω/ω_c = 0.062 (ω_c = 5.1e5 rad/s, an 81 kHz contact
/// resonance, against a 5 kHz drive), and the plate's peak acceleration a·ω² = 4.9e3 m/s² is
/// 9.7 % of F_h/m, so the sphere never leaves the plate.
const AMPLITUDE: f64 = 5e-6;
const PERIOD: f64 = 200e-6;

#[test]
fn resting_sphere_follows_the_plate() {
    let rest = rest();
    let omega = TAU / PERIOD;
    let ratio = omega / rest.omega_c;
    assert!(ratio < 0.1 && AMPLITUDE * omega * omega < 0.2 * HOLD_N / mass(), "the drive is not gentle");
    let periods = 5;
    // 200 steps per contact-resonance period (the scene's critical step allows no fewer than 110): Gear-6 is accurate to ≪ 1e-6 there.
    let dt = TAU / rest.omega_c / 200.0;
    let steps = (periods as f64 * PERIOD / dt).round() as usize;
    let dt = periods as f64 * PERIOD / steps as f64;
    let mut sim = resting_sphere(AMPLITUDE, PERIOD, dt, "gear6");
    let motion = sim.physics.plate.unwrap().motion;
    let mut z = Vec::with_capacity(steps);
    let mut min_overlap = f64::INFINITY;
    for _ in 0..steps {
        // Sample at t = 0, dt, …, (steps − 1)·dt: a whole number of drive periods.
        z.push(sim.particles.pos[0].z);
        min_overlap = min_overlap.min(RADIUS - (sim.particles.pos[0].z - motion.height(sim.time_s)));
        sim.step().expect("finite state");
    }
    assert!(min_overlap > 0.0, "the sphere left the plate (overlap {min_overlap:e} m)");
    let mean = z.iter().sum::<f64>() / z.len() as f64;
    let x: Vec<f64> = z.iter().map(|v| v - mean).collect();
    // Spectrum at every resolved frequency j/T up to 4× the drive: the peak must be the drive's,
    // j = periods, i.e. 1/w within the resolution 1/T = 1/(5w).
    let spectrum: Vec<(usize, f64)> = (1..=4 * periods).map(|j| (j, fourier(&x, j as f64).0)).collect();
    let &(peak, peak_amp) = spectrum.iter().max_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
    let runner_up = spectrum.iter().filter(|(j, _)| *j != peak).map(|p| p.1).fold(0.0, f64::max);
    let (amp, phase) = fourier(&x, periods as f64);
    let expected = AMPLITUDE / (1.0 - ratio * ratio);
    println!(
        "ξ₀ = {:.4e} m, ω_c = {:.4e} rad/s, ω/ω_c = {ratio:.4}; min overlap {min_overlap:.3e} m; peak at \
         {peak} cycles per record ({:.1} Hz, drive {:.1} Hz), amplitude {peak_amp:.6e} m, next {runner_up:.3e} m; \
         A/a = {:.6} (linear theory {:.6}), phase {phase:+.2e} rad",
        rest.overlap_m,
        rest.omega_c,
        peak as f64 / (periods as f64 * PERIOD),
        1.0 / PERIOD,
        amp / AMPLITUDE,
        expected / AMPLITUDE,
    );
    assert_eq!(peak, periods, "dominant frequency {peak}/T instead of {periods}/T");
    // Everything else is a leakage of the start-up and the Hertz nonlinearity: ≪ the drive's line.
    assert!(runner_up < 1e-3 * peak_amp, "a second line at {:.2e} of the drive's", runner_up / peak_amp);
    // The sphere follows the plate: A/a = 1 to within (ω/ω_c)² = 0.4 %, and within 1 % overall.
    assert!((amp / AMPLITUDE - 1.0).abs() < 1e-2, "A/a = {}", amp / AMPLITUDE);
    // The linear base-excitation law gives the 0.38 % excess; the Hertz nonlinearity (the force
    // varies by ±9.7 % around F_h, so k_n by ±3 %) may shift it by a few % of itself: allow 10 %.
    assert!((amp - expected).abs() < 0.1 * (expected - AMPLITUDE), "A = {amp:e} m vs {expected:e} m");
    assert!(phase.abs() < 1e-2, "the sphere lags the plate by {phase} rad");
}

/// Largest |balance(t) − balance(0)| over the run, and the largest |plate work| (the scale).
fn balance_drift(sim: &mut Simulation, steps: usize) -> (f64, f64) {
    let start = sim.energies().balance_j();
    let (mut drift, mut scale) = (0.0f64, 0.0f64);
    for _ in 0..steps {
        sim.step().expect("finite state");
        let e = sim.energies();
        drift = drift.max((e.balance_j() - start).abs());
        scale = scale.max(e.plate_work_j.abs());
    }
    (drift, scale)
}

/// Steps per contact-resonance period 2π/ω_c → the time step.
fn step_for(per_resonance: f64) -> f64 {
    TAU / rest().omega_c / per_resonance
}

/// Undamped and frictionless, Verlet: balance_j() = K + U_plate − W_plate − W_ext stays constant to
/// O(Δt²). Halving Δt must divide the largest deviation over one drive period by 2² = 4 (±10 %);
/// a first-order term anywhere in the ledger (as the external power at v_{n+½} was) shows as 2.
/// Size: Verlet's energy error on a mode of frequency ω_c is ≲ (ω_cΔt)²·E, and E here is at most
/// the sphere's kinetic energy ½m(aω)²; that bound is asserted at 50 and 100 steps per resonance.
#[test]
fn undamped_balance_closes_at_second_order_with_verlet() {
    let steps_per_resonance = [50.0, 100.0];
    let mut rel_drift = [0.0; 2];
    for (k, n) in steps_per_resonance.iter().enumerate() {
        let dt = step_for(*n);
        let mut sim = resting_sphere(AMPLITUDE, PERIOD, dt, "verlet");
        let (drift, scale) = balance_drift(&mut sim, (PERIOD / dt).round() as usize);
        rel_drift[k] = drift / scale;
        let kinetic = 0.5 * mass() * (AMPLITUDE * TAU / PERIOD).powi(2);
        let bound = (TAU / n).powi(2) * kinetic;
        println!(
            "verlet, {n} steps per resonance: balance deviation {drift:.3e} J, plate work scale {scale:.3e} J \
             (relative {:.3e}); bound (ω_cΔt)²·K = {bound:.3e} J",
            rel_drift[k]
        );
        assert!(drift < bound, "balance deviation {drift:e} J above {bound:e} J");
    }
    let ratio = rel_drift[0] / rel_drift[1];
    println!("verlet: deviation ratio for Δt → Δt/2: {ratio:.3} (2² = 4)");
    assert!((ratio - 4.0).abs() < 0.4, "ratio {ratio}: the balance does not close at second order");
}

/// Undamped and frictionless, Gear-6. The simulation starts the higher derivatives of the
/// particles and of the work integrals from central differences at ±Δt/2, so the balance deviates
/// only at round-off level in the first steps (measured: peak 1.9e-17 J at 125 steps per
/// resonance, 2.4e-18 J at 250, against a 5e-8 J plate work; with zero-started derivatives it was
/// 2.1e-15 J). After the start-up the balance is flat to round-off over three drive periods
/// (≈2e-20 J): Gear-6's own error per step is far below what a secular drift of 1e-10 of the
/// plate work would need.
#[test]
fn undamped_balance_closes_with_gear6() {
    let mut peak = [0.0; 2];
    for (k, n) in [125.0, 250.0].iter().enumerate() {
        let dt = step_for(*n);
        let mut sim = resting_sphere(AMPLITUDE, PERIOD, dt, "gear6");
        let start = sim.energies().balance_j();
        for _ in 0..10 {
            sim.step().expect("finite state");
            peak[k] = f64::max(peak[k], (sim.energies().balance_j() - start).abs());
        }
        let (drift, scale) = balance_drift(&mut sim, (3.0 * PERIOD / dt).round() as usize);
        let offset = (sim.energies().balance_j() - start).abs();
        println!(
            "gear6, {n} steps per resonance: start-up peak {:.3e} J, lasting offset {offset:.3e} J, drift after \
             start-up {drift:.3e} J, plate work scale {scale:.3e} J",
            peak[k]
        );
        assert!(peak[k].max(offset) < 1e-7 * scale, "start-up deviation {:e} J", peak[k]);
        assert!(drift < 1e-10 * scale, "secular drift {drift:e} J after start-up");
    }
    println!("gear6: start-up peak ratio for Δt → Δt/2: {:.2}", peak[0] / peak[1]);
}

/// A free sphere (no holding force) falls at 1 m/s onto a plate vibrating with a = 2 µm,
/// w = 10 µs (peak speed 1.26 m/s; the period is twice the 5 µs contact time): it hits twice and the
/// plate takes most of its energy. Once it has left, the plate's work must equal the change of its
/// kinetic energy, and balance_j() must stay constant throughout. The error is the Δt^{5/2} one
/// of the non-smooth contact opening and closing (see tests/hertz.rs), a few 1e-9 of the energy
/// per collision at Δt = t_c/2000; 1e-6 leaves room for the two collisions.
#[test]
fn free_sphere_bouncing_on_the_vibrating_plate_closes_the_balance() {
    for scheme in ["gear6", "verlet"] {
        // t_c of a 1 m/s impact on the static plate (tests/hertz.rs), over 2000.
        let dt = 5.06e-6 / 2000.0;
        let text = scene_text(2e-6, 10e-6, dt, scheme, RADIUS + 3e-6, -1.0, 0.0);
        let built = scene::build(&Scene::from_toml(&text, "bounce").unwrap()).expect("valid scene");
        let mut sim = Simulation::new(built.physics, built.particles, built.beams, built.loads);
        let e0 = sim.energies();
        let (mut drift, mut hits, mut touching) = (0.0f64, 0, false);
        for _ in 0..(40e-6 / dt).round() as usize {
            sim.step().expect("finite state");
            drift = drift.max((sim.energies().balance_j() - e0.balance_j()).abs());
            let now = sim.plate.touching_particles > 0;
            hits += (now && !touching) as usize;
            touching = now;
        }
        let e = sim.energies();
        let change = e.kinetic_j() - e0.kinetic_j();
        println!(
            "{scheme}: {hits} hits, K {:.4e} → {:.4e} J, plate work {:.4e} J, ΔK − W = {:.3e} J, balance \
             deviation {drift:.3e} J, final v_z {:.4} m/s",
            e0.kinetic_j(),
            e.kinetic_j(),
            e.plate_work_j,
            change - e.plate_work_j,
            sim.particles.vel[0].z
        );
        assert!(!touching && hits >= 1, "the sphere must have hit and left the plate");
        assert!(e.plate_work_j.abs() > 0.5 * e0.kinetic_j(), "the plate did little work");
        assert!((change - e.plate_work_j).abs() < 1e-6 * e0.kinetic_j(), "ΔK ≠ W_plate");
        assert!(drift < 1e-6 * e0.kinetic_j(), "balance deviation {drift:e} J");
    }
}
