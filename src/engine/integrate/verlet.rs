//! Velocity Verlet, with the orientation advanced by the exact rotation of the half-step angular
//! velocity (spheres: ω̇ = T/I in the lab frame, no gyroscopic term).

use rayon::prelude::*;

use super::CHUNK;
use crate::engine::math::{Vec3, quat_from_rotation_vector, rotation_matrix};
use crate::engine::state::Particles;

#[derive(Clone, Debug)]
pub struct Verlet {
    /// Acceleration and angular acceleration of the last force evaluation.
    acc: Vec<[Vec3; 2]>,
}

impl Verlet {
    /// Starts from the forces evaluated on the initial state.
    pub fn new(p: &Particles) -> Self {
        Self { acc: (0..p.len()).map(|i| [p.force[i] / p.mass[i], p.torque[i] / p.inertia[i]]).collect() }
    }

    /// The accelerations of the last evaluation, for checkpoints.
    pub(crate) fn acc(&self) -> &[[Vec3; 2]] {
        &self.acc
    }

    /// The accelerations, to be overwritten by a checkpoint (same length as made by `new`).
    pub(crate) fn acc_mut(&mut self) -> &mut [[Vec3; 2]] {
        &mut self.acc
    }

    /// Half kick with the old accelerations, then a full drift.
    pub fn drift(&mut self, p: &mut Particles, dt: f64) {
        let h = 0.5 * dt;
        let n = p.len();
        (
            p.pos[..n].par_chunks_mut(CHUNK),
            p.vel[..n].par_chunks_mut(CHUNK),
            p.quat[..n].par_chunks_mut(CHUNK),
            p.angvel[..n].par_chunks_mut(CHUNK),
            p.rot[..n].par_chunks_mut(CHUNK),
            self.acc[..n].par_chunks(CHUNK),
        )
            .into_par_iter()
            .for_each(|(x, v, q, w, rot, a)| {
                let m = x.len();
                let (v, q, w, rot, a) = (&mut v[..m], &mut q[..m], &mut w[..m], &mut rot[..m], &a[..m]);
                for i in 0..m {
                    v[i] += a[i][0] * h;
                    x[i] += v[i] * dt;
                    w[i] += a[i][1] * h;
                    q[i] = (quat_from_rotation_vector(&(w[i] * dt)) * q[i]).normalize();
                    rot[i] = rotation_matrix(&q[i]);
                }
            });
    }

    /// Half kick with the new forces.
    pub fn kick(&mut self, p: &mut Particles, dt: f64) {
        let h = 0.5 * dt;
        let n = p.len();
        (
            (
                p.vel[..n].par_chunks_mut(CHUNK),
                p.angvel[..n].par_chunks_mut(CHUNK),
                self.acc[..n].par_chunks_mut(CHUNK),
            ),
            (
                p.force[..n].par_chunks(CHUNK),
                p.torque[..n].par_chunks(CHUNK),
                p.mass[..n].par_chunks(CHUNK),
                p.inertia[..n].par_chunks(CHUNK),
            ),
        )
            .into_par_iter()
            .for_each(|((v, w, a), (f, t, mass, inertia))| {
                let m = v.len();
                let (w, a, f, t, mass, inertia) =
                    (&mut w[..m], &mut a[..m], &f[..m], &t[..m], &mass[..m], &inertia[..m]);
                for i in 0..m {
                    a[i] = [f[i] / mass[i], t[i] / inertia[i]];
                    v[i] += a[i][0] * h;
                    w[i] += a[i][1] * h;
                }
            });
    }
}
