//! Velocity Verlet, with the orientation advanced by the exact rotation of the half-step angular
//! velocity (spheres: ω̇ = T/I in the lab frame, no gyroscopic term).

use rayon::prelude::*;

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
        (&mut p.pos, &mut p.vel, &mut p.quat, (&mut p.angvel, &mut p.rot), &self.acc).into_par_iter().for_each(
            |(x, v, q, (w, rot), a)| {
                *v += a[0] * h;
                *x += *v * dt;
                *w += a[1] * h;
                *q = (quat_from_rotation_vector(&(*w * dt)) * *q).normalize();
                *rot = rotation_matrix(q);
            },
        );
    }

    /// Half kick with the new forces.
    pub fn kick(&mut self, p: &mut Particles, dt: f64) {
        let h = 0.5 * dt;
        (&mut p.vel, &mut p.angvel, &mut self.acc, (&p.force, &p.torque, &p.mass, &p.inertia))
            .into_par_iter()
            .for_each(|(v, w, a, (f, t, m, inertia))| {
                *a = [f / *m, t / *inertia];
                *v += a[0] * h;
                *w += a[1] * h;
            });
    }
}
