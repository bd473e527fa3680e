//! Gear 6-value predictor–corrector (model.md §6.1) for translation, and for rotation as a
//! second-order ODE in the quaternion (§6.2 option A): q̈ = −¼|ω|² q + ½ (0, ω̇) ⊗ q in the lab
//! frame, which for isotropic spheres (ω̇ = T/I, no gyroscopic term) equals the body-frame form.

use rayon::prelude::*;

use super::CHUNK;
use crate::engine::math::{Quat, Vec3, lab_angular_velocity, pure, quat_derivative};
use crate::engine::state::Particles;

/// The corrector's c0 (model.md §6.1, §11.10).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum GearC0 {
    /// 3/16, for forces that depend on velocity (damping, friction): the default.
    #[serde(rename = "3/16")]
    ThreeSixteenths,
    /// 3/20, for forces that depend on position only.
    #[serde(rename = "3/20")]
    ThreeTwentieths,
}

impl GearC0 {
    pub fn value(&self) -> f64 {
        match self {
            GearC0::ThreeSixteenths => 3.0 / 16.0,
            GearC0::ThreeTwentieths => 3.0 / 20.0,
        }
    }
}

/// Scaled derivatives r_k = Δt^k/k!·d^k r/dt^k beyond what `Particles` holds: position is r0,
/// velocity·Δt is r1, the quaternion is q0.
#[derive(Clone, Debug)]
pub struct Gear6 {
    coeff: [f64; 6],
    /// r2..r5 of the position, per particle.
    translation: Vec<[Vec3; 4]>,
    /// q1..q5 of the quaternion, per particle.
    rotation: Vec<[Quat; 5]>,
}

/// Pascal-triangle predictor on six scaled values.
#[inline]
fn taylor<T: Copy + std::ops::AddAssign>(r: &mut [T; 6]) {
    for k in 0..5 {
        for j in (k..5).rev() {
            let next = r[j + 1];
            r[j] += next;
        }
    }
}

/// `x`, or 0 where |x| is below the smallest normal f64 (2.2·10⁻³⁰⁸).
///
/// The translational r2..r5 of a particle that no force reaches (a fragment in flight) decay
/// geometrically, step after step, through the subnormal range; on x86 every operation with a
/// subnormal result costs a microcode assist of ~100 cycles, which made the corrector 2.3×
/// slower late in the default run (docs/performance.md). Flushed, they reach an exact
/// 0 and stay there. A subnormal is below half an ulp of any position or velocity it could be
/// added to, so no particle's state changes by it (the default run's final state is
/// byte-identical). The flush is done here, not by the CPU's FTZ/DAZ mode, so that every thread
/// and every caller computes the same bits. The rotational q1..q5 need none: a free sphere
/// keeps its spin, and q(t) of a steady rotation has no vanishing derivative.
#[inline(always)]
fn flush_subnormal(x: f64) -> f64 {
    if x.abs() < f64::MIN_POSITIVE { 0.0 } else { x }
}

/// q̈ from the state and the torque (lab frame).
#[inline]
fn quat_second_derivative(q: &Quat, q_dot: &Quat, angacc_lab: &Vec3) -> Quat {
    let w = lab_angular_velocity(q, q_dot);
    let qn = q.normalize();
    qn * (-0.25 * w.norm_squared()) + (pure(angacc_lab) * qn) * 0.5
}

/// The loads and orientations at a state shifted in time, for the start-up of the derivatives.
#[derive(Clone, Debug)]
pub struct ProbedLoads {
    pub quat: Vec<Quat>,
    pub angvel: Vec<Vec3>,
    pub force: Vec<Vec3>,
    pub torque: Vec<Vec3>,
}

impl Gear6 {
    /// Sets r3, r4 (and q3, q4) from central differences of the accelerations at ±s around the
    /// start, where `p` holds the loads at the start: d³x/dt³ ≈ (a₊ − a₋)/2s and
    /// d⁴x/dt⁴ ≈ (a₊ − 2a₀ + a₋)/s², both to O(s²).
    pub fn start_higher_derivatives(
        &mut self,
        p: &Particles,
        dt: f64,
        s: f64,
        plus: &ProbedLoads,
        minus: &ProbedLoads,
    ) {
        let (c3, c4) = (dt.powi(3) / 6.0, dt.powi(4) / 24.0);
        for i in 0..p.len() {
            let inv_m = 1.0 / p.mass[i];
            let (ap, a0, am) = (plus.force[i] * inv_m, p.force[i] * inv_m, minus.force[i] * inv_m);
            self.translation[i][1] = (ap - am) * (c3 / (2.0 * s));
            self.translation[i][2] = (ap - a0 * 2.0 + am) * (c4 / (s * s));
            let q_ddot =
                |q: &Quat, w: &Vec3, t: &Vec3| quat_second_derivative(q, &quat_derivative(q, w), &(t / p.inertia[i]));
            let qp = q_ddot(&plus.quat[i], &plus.angvel[i], &plus.torque[i]);
            let q0 = q_ddot(&p.quat[i], &p.angvel[i], &p.torque[i]);
            let qm = q_ddot(&minus.quat[i], &minus.angvel[i], &minus.torque[i]);
            self.rotation[i][2] = (qp - qm) * (c3 / (2.0 * s));
            self.rotation[i][3] = (qp - q0 * 2.0 + qm) * (c4 / (s * s));
        }
    }

    /// Starts from the state in `p`, with `p.force` and `p.torque` evaluated on it.
    pub fn new(p: &Particles, dt: f64, c0: GearC0) -> Self {
        let h2 = 0.5 * dt * dt;
        let translation = (0..p.len())
            .map(|i| [p.force[i] * (h2 / p.mass[i]), Vec3::zeros(), Vec3::zeros(), Vec3::zeros()])
            .collect();
        let rotation = (0..p.len())
            .map(|i| {
                let q = p.quat[i];
                let q_dot = quat_derivative(&q, &p.angvel[i]);
                let q_ddot = quat_second_derivative(&q, &q_dot, &(p.torque[i] / p.inertia[i]));
                let z = Quat::new(0.0, 0.0, 0.0, 0.0);
                [q_dot * dt, q_ddot * h2, z, z, z]
            })
            .collect();
        Self { coeff: [c0.value(), 251.0 / 360.0, 1.0, 11.0 / 18.0, 1.0 / 6.0, 1.0 / 60.0], translation, rotation }
    }

    /// The per-particle history, r2..r5 and q1..q5, for checkpoints.
    pub(crate) fn history(&self) -> (&[[Vec3; 4]], &[[Quat; 5]]) {
        (&self.translation, &self.rotation)
    }

    /// The history, to be overwritten by a checkpoint (same lengths as made by `new`).
    pub(crate) fn history_mut(&mut self) -> (&mut [[Vec3; 4]], &mut [[Quat; 5]]) {
        (&mut self.translation, &mut self.rotation)
    }

    /// Translation and rotation in one pass over the particles (one sweep through memory and one
    /// parallel dispatch instead of two), with the rotation matrix of the predicted orientation.
    pub fn predict(&mut self, p: &mut Particles, dt: f64) {
        let inv_dt = 1.0 / dt;
        let n = p.len();
        (
            (
                p.pos[..n].par_chunks_mut(CHUNK),
                p.vel[..n].par_chunks_mut(CHUNK),
                self.translation[..n].par_chunks_mut(CHUNK),
            ),
            (
                p.quat[..n].par_chunks_mut(CHUNK),
                p.angvel[..n].par_chunks_mut(CHUNK),
                p.rot[..n].par_chunks_mut(CHUNK),
                self.rotation[..n].par_chunks_mut(CHUNK),
            ),
        )
            .into_par_iter()
            .for_each(|((x, v, th), (q, w, rot, qh))| {
                let m = x.len();
                let (v, th, q, w, rot, qh) =
                    (&mut v[..m], &mut th[..m], &mut q[..m], &mut w[..m], &mut rot[..m], &mut qh[..m]);
                for i in 0..m {
                    let mut r = [x[i], v[i] * dt, th[i][0], th[i][1], th[i][2], th[i][3]];
                    taylor(&mut r);
                    x[i] = r[0];
                    v[i] = r[1] * inv_dt;
                    th[i].copy_from_slice(&r[2..]);
                    let qhi = &mut qh[i];
                    let mut r = [q[i], qhi[0], qhi[1], qhi[2], qhi[3], qhi[4]];
                    taylor(&mut r);
                    q[i] = r[0];
                    qhi.copy_from_slice(&r[1..]);
                    w[i] = lab_angular_velocity(&q[i], &(qhi[0] * inv_dt));
                    rot[i] = crate::engine::math::rotation_matrix(&q[i]);
                }
            });
    }

    /// Translation and rotation corrected in one pass over the particles.
    pub fn correct(&mut self, p: &mut Particles, dt: f64) {
        let c = self.coeff;
        let h2 = 0.5 * dt * dt;
        let inv_dt = 1.0 / dt;
        let n = p.len();
        (
            (
                p.pos[..n].par_chunks_mut(CHUNK),
                p.vel[..n].par_chunks_mut(CHUNK),
                self.translation[..n].par_chunks_mut(CHUNK),
                p.force[..n].par_chunks(CHUNK),
                p.mass[..n].par_chunks(CHUNK),
            ),
            (
                p.quat[..n].par_chunks_mut(CHUNK),
                p.angvel[..n].par_chunks_mut(CHUNK),
                self.rotation[..n].par_chunks_mut(CHUNK),
                p.torque[..n].par_chunks(CHUNK),
                p.inertia[..n].par_chunks(CHUNK),
            ),
        )
            .into_par_iter()
            .for_each(|((x, v, th, f, mass), (q, w, qh, t, inertia))| {
                let m = x.len();
                let (v, th, f, mass) = (&mut v[..m], &mut th[..m], &f[..m], &mass[..m]);
                let (q, w, qh, t, inertia) = (&mut q[..m], &mut w[..m], &mut qh[..m], &t[..m], &inertia[..m]);
                for i in 0..m {
                    let delta = f[i] * (h2 / mass[i]) - th[i][0];
                    x[i] += delta * c[0];
                    v[i] += delta * (c[1] * inv_dt);
                    for k in 0..4 {
                        th[i][k] = (th[i][k] + delta * c[k + 2]).map(flush_subnormal);
                    }
                    let qhi = &mut qh[i];
                    let q_dot = qhi[0] * inv_dt;
                    let q_ddot = quat_second_derivative(&q[i], &q_dot, &(t[i] / inertia[i]));
                    let delta = q_ddot * h2 - qhi[1];
                    q[i] += delta * c[0];
                    for k in 0..5 {
                        qhi[k] += delta * c[k + 1];
                    }
                    // Keep q on the unit sphere and q̇ tangent to it (q·q̇ = 0 for unit q).
                    q[i] = q[i].normalize();
                    let radial = q[i].coords.dot(&qhi[0].coords);
                    qhi[0] -= q[i] * radial;
                    w[i] = lab_angular_velocity(&q[i], &(qhi[0] * inv_dt));
                }
            });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A particle in free flight that left a contact with non-zero r2..r5: its history decays to
    /// exact zeros, never through subnormals (which cost ~100 cycles an operation), while it
    /// comes within 1e-250 of them, so the flush is what keeps it out of that range.
    #[test]
    fn a_free_particle_history_reaches_zero_without_subnormals() {
        let mut p = Particles::default();
        p.push(2.5e-4, 3000.0, Vec3::new(1e-3, 2e-3, 3e-3), Vec3::new(10.0, -20.0, 5.0), Vec3::new(1e3, 0.0, 0.0));
        p.update_rotations();
        let dt = 3e-9;
        let mut gear = Gear6::new(&p, dt, GearC0::ThreeSixteenths);
        gear.translation[0] = [Vec3::repeat(1e-12), Vec3::repeat(-3e-13), Vec3::repeat(2e-14), Vec3::repeat(-1e-15)];
        let (mut smallest, mut steps_to_zero) = (f64::INFINITY, None);
        for step in 0..200_000 {
            gear.predict(&mut p, dt);
            gear.correct(&mut p, dt);
            let values = gear.translation[0].iter().flat_map(|v| v.iter().copied()).collect::<Vec<_>>();
            assert!(values.iter().all(|x| !x.is_subnormal()), "step {step}: {values:?}");
            smallest = values.iter().map(|x| x.abs()).filter(|&x| x > 0.0).fold(smallest, f64::min);
            if values.iter().all(|&x| x == 0.0) {
                steps_to_zero = Some(step);
                break;
            }
        }
        assert!(steps_to_zero.is_some(), "r2..r5 did not reach zero");
        assert!(smallest < 1e-250, "the decay stopped at {smallest:e}, short of the subnormal range");
    }
}
