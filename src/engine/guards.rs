//! Stability guards: upper bounds on the highest angular frequency and on the highest damping
//! rate of the linearised system, and the critical time step that follows from them (model.md
//! §6.3).
//!
//! The bounds are Gershgorin's: no eigenvalue of the mass-scaled stiffness M^{-½}KM^{-½} (or
//! damping M^{-½}CM^{-½}) exceeds its largest absolute row sum. Each beam contributes 6-DOF
//! blocks whose norms are known from §2.2; each possible contact contributes its Hertz stiffness
//! at an overlap of one particle radius, the deepest overlap that the model can meaningfully
//! reach. Beam damping is the beam's stiffness times its largest time constant τ
//! (`beam::damping_time_constants`), so it adds τ times the beam's stiffness terms; the viscous
//! rates of contacts, friction and background drag add their rates.
//!
//! Without damping the critical step is the scheme's stable ω·Δt over ω_max, as it always was.
//! With damping it is the largest Δt for which the whole box [0, ω_max·Δt] × [0, Γ_max·Δt] of
//! the damped oscillator ẍ = −ω²x − Γẋ lies in the scheme's stability region, sampled on a grid
//! ([`scheme_is_stable`]): Gear-6's region is small on the damping axis (Γ·Δt ≤ 0.163), which is
//! why a viscous rate that looks harmless blows a run up. The frequency bound is a true bound;
//! treating stiffness and damping mode by mode is an estimate (K and C need not share modes), so
//! the step a scene runs at should stay below the critical one with a margin.

use super::beam;
use super::contact::{NormalDamping, hertz_prefactor};
use super::integrate::{GearC0, Scheme};
use super::simulation::Physics;
use super::state::{BeamAdjacency, Beams, Particles};

/// Largest number of spheres that can touch one sphere of a similar size (kissing number).
const MAX_CONTACTS: usize = 12;

/// max over mass ratios x of m_eff·(1/m + 1/√(m·m_q))·m = (x + √x)/(1 + x), at x = 3 + 2√2: the
/// row sum of a viscous pair force −γ·m_eff·v_rel, mass-scaled, for any partner's mass.
const PAIR_RATE_FACTOR: f64 = 1.207_106_781_186_547_6;

/// The row sum of viscous friction at a contact point, −γ_t·m_eff·v_t, per unit γ_t and per
/// contact, over translation and rotation of two equal spheres (I = 2/5·m·R²): the rotational
/// row, m_eff/m·(R²/I + R²/I + 2R/√(m·I))·m = ½(2.5 + 2.5 + 2·1.58) = 4.08, times the mass-ratio
/// factor above and rounded up.
const FRICTION_RATE_FACTOR: f64 = 5.0;

/// Upper bounds on the scene's linearised dynamics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StabilityBounds {
    /// ω_max \[rad/s].
    pub angular_frequency_rad_per_s: f64,
    /// Γ_max \[1/s]: the largest eigenvalue of the mass-scaled damping, 2ζω of the most damped
    /// mode.
    pub damping_rate_per_s: f64,
}

/// Upper bound on ω_max \[rad/s] of the scene's linearised dynamics.
pub fn max_angular_frequency(physics: &Physics, particles: &Particles, beams: &Beams) -> f64 {
    stability_bounds(physics, particles, beams).angular_frequency_rad_per_s
}

/// Upper bounds on ω_max and Γ_max of the scene's linearised dynamics.
pub fn stability_bounds(physics: &Physics, particles: &Particles, beams: &Beams) -> StabilityBounds {
    let adjacency = BeamAdjacency::build(particles.len(), beams);
    let mut omega2_max: f64 = 0.0;
    let mut rate_max: f64 = 0.0;
    let damped_beams = physics.beams.and_then(|bp| bp.damping.map(|d| (bp.section, d)));
    for p in 0..particles.len() {
        let (m, inertia) = (particles.mass[p], particles.inertia[p]);
        let mut row_t = 0.0;
        let mut row_r = 0.0;
        let (mut rate_t, mut rate_r) = (0.0, 0.0);
        let mut n_beams = 0;
        if let Some(bp) = physics.beams {
            let s = &bp.section;
            for &e in adjacency.of(p) {
                let b = (e / 2) as usize;
                let q = beams.ends[b][1 - (e % 2) as usize] as usize;
                let l = beams.rest_length[b];
                let (mq, iq) = (particles.mass[q], particles.inertia[q]);
                let ei = s.bending_rigidity_n_m2;
                let k_t = (s.axial_rigidity_n / l).max(2.0 * s.shear_prefactor * ei / l.powi(3));
                let k_c = s.shear_prefactor * ei / (l * l);
                let k_r = (s.torsional_rigidity_n_m2 / l).max(s.moment_near * ei / l);
                let k_r_other = (s.torsional_rigidity_n_m2 / l).max(s.moment_far.abs() * ei / l);
                let beam_t = k_t / m + k_t / (m * mq).sqrt() + k_c / (m * inertia).sqrt() + k_c / (m * iq).sqrt();
                let beam_r = k_r / inertia
                    + k_r_other / (inertia * iq).sqrt()
                    + k_c / (inertia * m).sqrt()
                    + k_c / (inertia * mq).sqrt();
                row_t += beam_t;
                row_r += beam_r;
                if let Some((section, damping)) = &damped_beams {
                    let tau = beam::damping_time_constants(section, damping, l, [m, mq], [inertia, iq]);
                    let tau_max = tau[0].max(tau[1]).max(tau[2]);
                    rate_t += tau_max * beam_t;
                    rate_r += tau_max * beam_r;
                }
                n_beams += 1;
            }
        }
        let r = particles.radius[p];
        if let Some(pc) = physics.pair_contact {
            // Bonded neighbours only touch when declared; the free slots can hold contacts.
            let slots = if pc.between_bonded { MAX_CONTACTS } else { MAX_CONTACTS.saturating_sub(n_beams) };
            let k_n = 1.5 * hertz_prefactor(pc.law.effective_modulus_pa, 0.5 * r) * r.sqrt();
            row_t += slots as f64 * 2.0 * k_n / m;
            let slots = slots as f64;
            rate_t += slots * normal_damping_rate(pc.law.damping, 2.0 * k_n / m) * PAIR_RATE_FACTOR;
            if let Some(fr) = pc.law.friction {
                let friction = slots * FRICTION_RATE_FACTOR * fr.gamma_t_per_s;
                rate_t += friction;
                rate_r += friction;
            }
        }
        if let Some(plate) = physics.plate {
            let k_n = 1.5 * hertz_prefactor(plate.law.effective_modulus_pa, r) * r.sqrt();
            row_t += k_n / m;
            rate_t += normal_damping_rate(plate.law.damping, k_n / m);
        }
        if let Some(c) = physics.background_damping_per_s {
            rate_t += c;
            rate_r += c;
        }
        omega2_max = omega2_max.max(row_t).max(row_r);
        rate_max = rate_max.max(rate_t).max(rate_r);
    }
    StabilityBounds { angular_frequency_rad_per_s: omega2_max.sqrt(), damping_rate_per_s: rate_max }
}

/// The rate 2ζω (or γ_n) of a contact's normal damping on the relative velocity, for a contact
/// whose mass-scaled stiffness is `omega2` = k_n/m \[1/s²].
fn normal_damping_rate(damping: NormalDamping, omega2: f64) -> f64 {
    match damping {
        NormalDamping::Off => 0.0,
        NormalDamping::Rate { gamma_n_per_s } => gamma_n_per_s,
        NormalDamping::Ratio { ratio } => 2.0 * ratio * omega2.sqrt(),
    }
}

/// The critical time step \[s] of the scene under its integrator.
pub fn critical_time_step(physics: &Physics, particles: &Particles, beams: &Beams) -> f64 {
    let bounds = stability_bounds(physics, particles, beams);
    critical_time_step_of(physics.scheme, physics.gear_c0, bounds)
}

/// The critical time step \[s] for bounds ω_max and Γ_max: the scheme's undamped limit over ω_max
/// without damping, and otherwise the largest Δt (at most that) for which the box
/// [0, ω_max·Δt] × [0, Γ_max·Δt] is stable.
pub fn critical_time_step_of(scheme: Scheme, c0: GearC0, bounds: StabilityBounds) -> f64 {
    let StabilityBounds { angular_frequency_rad_per_s: omega, damping_rate_per_s: rate } = bounds;
    let undamped = if omega > 0.0 { scheme.stability_limit() / omega } else { f64::INFINITY };
    if !(rate > 0.0) {
        return undamped;
    }
    let mut hi = undamped.min(pure_damping_limit(scheme, c0) / rate);
    if scheme_is_stable(scheme, c0, omega * hi, rate * hi) {
        return hi;
    }
    let mut lo = 0.0;
    for _ in 0..48 {
        let mid = 0.5 * (lo + hi);
        if scheme_is_stable(scheme, c0, omega * mid, rate * mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

/// Largest stable Γ·Δt of the scheme on a purely viscous ẍ = −Γẋ (Gear-6 with c0 = 3/16:
/// 0.1633; with 3/20 about the same; Verlet: 2), found by bisection on the amplification matrix.
fn pure_damping_limit(scheme: Scheme, c0: GearC0) -> f64 {
    let (mut lo, mut hi) = (0.0, 4.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if spectral_radius(scheme, c0, 0.0, mid) <= 1.0 + RADIUS_TOLERANCE {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

/// Growth per step tolerated as round-off: Gear-6 at its undamped limit ω·Δt = 0.31 has a
/// spectral radius within 10⁻¹⁰ of 1; a true instability there grows by 4·10⁻⁷ per step.
const RADIUS_TOLERANCE: f64 = 1e-9;

/// Grid points per side of the box sampled by [`scheme_is_stable`].
const BOX_SAMPLES: usize = 16;

/// Whether the scheme is stable on every ẍ = −ω²x − Γẋ with ω·Δt ≤ `h` and Γ·Δt ≤ `g`, sampled on
/// a grid of the box (its edges included).
pub fn scheme_is_stable(scheme: Scheme, c0: GearC0, h: f64, g: f64) -> bool {
    (0..=BOX_SAMPLES).all(|a| {
        (0..=BOX_SAMPLES).all(|b| {
            let (hh, gg) = (h * a as f64 / BOX_SAMPLES as f64, g * b as f64 / BOX_SAMPLES as f64);
            spectral_radius(scheme, c0, hh, gg) <= 1.0 + RADIUS_TOLERANCE
        })
    })
}

/// The spectral radius of one step of the scheme on ẍ = −ω²x − Γẋ, with h = ω·Δt and g = Γ·Δt.
///
/// Gear-6 (model.md §6.1): the predictor is the Pascal matrix on the scaled values r_0..r_5, the
/// force is evaluated at the predicted r_0 and velocity r_1/Δt, so Δt²/2·a = −h²/2·r_0 − g/2·r_1,
/// and the corrector adds c_k·(Δt²/2·a − r_2). Verlet (the engine's, `integrate::verlet`): the
/// velocity-dependent force sees the half-step velocity.
pub fn spectral_radius(scheme: Scheme, c0: GearC0, h: f64, g: f64) -> f64 {
    match scheme {
        Scheme::Gear6 => {
            let c = [c0.value(), 251.0 / 360.0, 1.0, 11.0 / 18.0, 1.0 / 6.0, 1.0 / 60.0];
            let mut predictor = nalgebra::Matrix6::<f64>::zeros();
            for i in 0..6 {
                let mut binomial = 1.0;
                for j in i..6 {
                    // C(j, i), built along the row: C(j+1, i) = C(j, i)·(j+1)/(j+1−i).
                    predictor[(i, j)] = binomial;
                    binomial *= (j + 1) as f64 / (j + 1 - i) as f64;
                }
            }
            let e = nalgebra::RowVector6::new(-0.5 * h * h, -0.5 * g, -1.0, 0.0, 0.0, 0.0);
            let c = nalgebra::Vector6::from_column_slice(&c);
            let step = (nalgebra::Matrix6::identity() + c * e) * predictor;
            step.complex_eigenvalues().iter().map(|z| z.norm()).fold(0.0, f64::max)
        }
        Scheme::Verlet => {
            // State (x, v, a), Δt = 1: v½ = v + a/2, x' = x + v½, a' = −h²x' − g·v½, v' = v½ + a'/2.
            let mut step = nalgebra::Matrix3::<f64>::zeros();
            for k in 0..3 {
                let mut s = [0.0; 3];
                s[k] = 1.0;
                let [x, v, a] = s;
                let half = v + 0.5 * a;
                let x1 = x + half;
                let a1 = -h * h * x1 - g * half;
                step.set_column(k, &nalgebra::Vector3::new(x1, half + 0.5 * a1, a1));
            }
            step.complex_eigenvalues().iter().map(|z| z.norm()).fold(0.0, f64::max)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The amplification matrices reproduce the limits computed independently (numpy, the same
    /// matrices): Gear-6 (3/16) undamped stable to ω·Δt = 0.31 and unstable at 0.32, purely viscous
    /// stable to Γ·Δt = 0.1633; Verlet to ω·Δt = 2 and Γ·Δt = 2. Tolerances: the bisection's 10⁻³.
    #[test]
    fn stability_limits_of_the_schemes() {
        let c0 = GearC0::ThreeSixteenths;
        assert!(spectral_radius(Scheme::Gear6, c0, 0.31, 0.0) <= 1.0 + RADIUS_TOLERANCE);
        assert!(spectral_radius(Scheme::Gear6, c0, 0.32, 0.0) > 1.0 + RADIUS_TOLERANCE);
        assert!((pure_damping_limit(Scheme::Gear6, c0) - 0.1633).abs() < 1e-3);
        assert!((pure_damping_limit(Scheme::Verlet, c0) - 2.0).abs() < 1e-3);
        assert!(spectral_radius(Scheme::Verlet, c0, 1.999, 0.0) <= 1.0 + RADIUS_TOLERANCE);
        assert!(spectral_radius(Scheme::Verlet, c0, 2.01, 0.0) > 1.0 + RADIUS_TOLERANCE);
        // Without damping the critical step is the old ratio; a strong drag shrinks it.
        let bounds = StabilityBounds { angular_frequency_rad_per_s: 1e7, damping_rate_per_s: 0.0 };
        assert_eq!(critical_time_step_of(Scheme::Gear6, c0, bounds), 0.31 / 1e7);
        let damped = StabilityBounds { damping_rate_per_s: 1e8, ..bounds };
        let dt = critical_time_step_of(Scheme::Gear6, c0, damped);
        assert!(dt <= 0.1634 / 1e8 && scheme_is_stable(Scheme::Gear6, c0, 1e7 * dt, 1e8 * dt));
    }
}
