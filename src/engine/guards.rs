//! Stability guards: an upper bound on the highest angular frequency of the linearised system,
//! and the critical time step that follows from it (model.md §6.3).
//!
//! The bound is Gershgorin's: no eigenvalue of the mass-scaled stiffness M^{-½}KM^{-½} exceeds its
//! largest absolute row sum. Each beam contributes 6-DOF blocks whose norms are known from §2.2;
//! each possible contact contributes its Hertz stiffness at an overlap of one particle radius, the
//! deepest overlap that the model can meaningfully reach. A bound, not an estimate: the true limit
//! is never below it, so a scene at 0.9 × the critical step stays stable.

use super::contact::hertz_prefactor;
use super::simulation::Physics;
use super::state::{BeamAdjacency, Beams, Particles};

/// Largest number of spheres that can touch one sphere of a similar size (kissing number).
const MAX_CONTACTS: usize = 12;

/// Upper bound on ω_max \[rad/s] of the scene's linearised dynamics.
pub fn max_angular_frequency(physics: &Physics, particles: &Particles, beams: &Beams) -> f64 {
    let adjacency = BeamAdjacency::build(particles.len(), beams);
    let mut omega2_max: f64 = 0.0;
    for p in 0..particles.len() {
        let (m, inertia) = (particles.mass[p], particles.inertia[p]);
        let mut row_t = 0.0;
        let mut row_r = 0.0;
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
                row_t += k_t / m + k_t / (m * mq).sqrt() + k_c / (m * inertia).sqrt() + k_c / (m * iq).sqrt();
                row_r += k_r / inertia
                    + k_r_other / (inertia * iq).sqrt()
                    + k_c / (inertia * m).sqrt()
                    + k_c / (inertia * mq).sqrt();
                n_beams += 1;
            }
        }
        let r = particles.radius[p];
        if let Some(pc) = physics.pair_contact {
            // Bonded neighbours only touch when declared; the free slots can hold contacts.
            let slots = if pc.between_bonded { MAX_CONTACTS } else { MAX_CONTACTS.saturating_sub(n_beams) };
            let k_n = 1.5 * hertz_prefactor(pc.law.effective_modulus_pa, 0.5 * r) * r.sqrt();
            row_t += slots as f64 * 2.0 * k_n / m;
        }
        if let Some(plate) = physics.plate {
            row_t += 1.5 * hertz_prefactor(plate.law.effective_modulus_pa, r) * r.sqrt() / m;
        }
        omega2_max = omega2_max.max(row_t).max(row_r);
    }
    omega2_max.sqrt()
}

/// The critical time step \[s] of the scene under its integrator.
pub fn critical_time_step(physics: &Physics, particles: &Particles, beams: &Beams) -> f64 {
    let omega = max_angular_frequency(physics, particles, beams);
    if omega > 0.0 { physics.scheme.stability_limit() / omega } else { f64::INFINITY }
}
