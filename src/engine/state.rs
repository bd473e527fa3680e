//! Structure-of-arrays simulation state: particles and beams (model.md §1, §2).
//!
//! Everything here is plain data. The kernels in `beam`, `contact` and `integrate` are free
//! functions over these slices.

use super::math::{Mat3, Quat, Vec3};

/// Rigid spheres, one entry per particle in every array.
#[derive(Clone, Debug, Default)]
pub struct Particles {
    /// Sphere radius \[m].
    pub radius: Vec<f64>,
    /// Mass \[kg].
    pub mass: Vec<f64>,
    /// Moment of inertia of a solid sphere, 2/5 m R² \[kg·m²].
    pub inertia: Vec<f64>,
    /// Centre position \[m].
    pub pos: Vec<Vec3>,
    /// Centre velocity \[m/s].
    pub vel: Vec<Vec3>,
    /// Orientation, body → lab (not necessarily unit between predictor and corrector).
    pub quat: Vec<Quat>,
    /// Lab-frame angular velocity \[rad/s].
    pub angvel: Vec<Vec3>,
    /// Body → lab rotation matrix, computed once per step from `quat`.
    pub rot: Vec<Mat3>,
    /// Total force of the current evaluation \[N].
    pub force: Vec<Vec3>,
    /// Total torque of the current evaluation, lab frame \[N·m].
    pub torque: Vec<Vec3>,
}

impl Particles {
    pub fn len(&self) -> usize {
        self.radius.len()
    }

    pub fn is_empty(&self) -> bool {
        self.radius.is_empty()
    }

    /// Adds a sphere of uniform density at rest orientation.
    pub fn push(&mut self, radius_m: f64, density_kg_per_m3: f64, pos: Vec3, vel: Vec3, angvel: Vec3) {
        let mass = density_kg_per_m3 * 4.0 / 3.0 * std::f64::consts::PI * radius_m.powi(3);
        self.radius.push(radius_m);
        self.mass.push(mass);
        self.inertia.push(0.4 * mass * radius_m * radius_m);
        self.pos.push(pos);
        self.vel.push(vel);
        self.quat.push(Quat::identity());
        self.angvel.push(angvel);
        self.rot.push(Mat3::identity());
        self.force.push(Vec3::zeros());
        self.torque.push(Vec3::zeros());
    }

    /// Recomputes every rotation matrix from the current quaternion (once per step).
    pub fn update_rotations(&mut self) {
        use rayon::prelude::*;
        self.rot.par_iter_mut().zip(self.quat.par_iter()).for_each(|(r, q)| *r = super::math::rotation_matrix(q));
    }

    pub fn total_mass(&self) -> f64 {
        self.mass.iter().sum()
    }
}

/// Why a beam failed: which term of the criterion of model.md §3 was larger.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailureMode {
    Strain,
    Bending,
}

/// Euler–Bernoulli beams on particle pairs (model.md §2).
#[derive(Clone, Debug, Default)]
pub struct Beams {
    /// Particle indices of the two ends, i then j; the beam axis points from i to j.
    pub ends: Vec<[u32; 2]>,
    /// Rest length l0 \[m].
    pub rest_length: Vec<f64>,
    /// The beam axis in each end's body frame at creation, n_i and n_j (model.md §2.4).
    pub axis_body: Vec<[Vec3; 2]>,
    /// A reference direction ⊥ the axis in each end's body frame, u_i and u_j, for torsion.
    pub ref_body: Vec<[Vec3; 2]>,
    /// Strain threshold ε_th (dimensionless).
    pub strain_threshold: Vec<f64>,
    /// Bending threshold θ_th \[rad].
    pub bending_threshold: Vec<f64>,
    pub intact: Vec<bool>,
    /// Simulated time of failure \[s]; NaN while intact.
    pub failure_time: Vec<f64>,
}

impl Beams {
    pub fn len(&self) -> usize {
        self.ends.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ends.is_empty()
    }

    /// Creates a beam between particles `i` and `j` in their current configuration, so that it is
    /// unstressed: l0 is the current distance and the reference axes are the current chord
    /// expressed in each body frame (the reset of model.md §7 step 6).
    pub fn push_unstressed(
        &mut self,
        particles: &Particles,
        i: usize,
        j: usize,
        strain_threshold: f64,
        bending_threshold_rad: f64,
    ) {
        let d = particles.pos[j] - particles.pos[i];
        let l0 = d.norm();
        let x = d / l0;
        // Any unit vector ⊥ x, shared by both ends; pick the lab axis least aligned with x.
        let helper = if x.x.abs() < 0.9 { Vec3::x() } else { Vec3::y() };
        let y = (helper - x * x.dot(&helper)).normalize();
        let ri = particles.rot[i].transpose();
        let rj = particles.rot[j].transpose();
        self.ends.push([i as u32, j as u32]);
        self.rest_length.push(l0);
        self.axis_body.push([ri * x, rj * x]);
        self.ref_body.push([ri * y, rj * y]);
        self.strain_threshold.push(strain_threshold);
        self.bending_threshold.push(bending_threshold_rad);
        self.intact.push(true);
        self.failure_time.push(f64::NAN);
    }

    pub fn intact_count(&self) -> usize {
        self.intact.iter().filter(|&&b| b).count()
    }
}

/// Compressed adjacency from particles to the beam ends they carry, in a fixed order (beam index
/// ascending), so that the per-particle gather of beam forces is deterministic for any thread
/// count. Entry `2·b + e` means end `e` (0 = i, 1 = j) of beam `b`. Each particle's entries hold
/// its intact beams first (`live`, still in ascending order), then its broken ones: the gather
/// sums only the intact ones, since a broken beam's load is zero (late in an impact about half the
/// beams are broken).
#[derive(Clone, Debug, Default)]
pub struct BeamAdjacency {
    pub start: Vec<u32>,
    pub entries: Vec<u32>,
    /// How many of each particle's entries are intact beams.
    pub live: Vec<u32>,
}

impl BeamAdjacency {
    pub fn build(n_particles: usize, beams: &Beams) -> Self {
        let mut count = vec![0u32; n_particles + 1];
        for e in &beams.ends {
            count[e[0] as usize + 1] += 1;
            count[e[1] as usize + 1] += 1;
        }
        for p in 0..n_particles {
            count[p + 1] += count[p];
        }
        let start = count.clone();
        let mut fill = count;
        let mut entries = vec![0u32; 2 * beams.len()];
        let mut live = vec![0u32; n_particles];
        // Intact beams first, then broken ones, each in ascending beam order.
        for intact in [true, false] {
            for (b, e) in beams.ends.iter().enumerate().filter(|&(b, _)| beams.intact[b] == intact) {
                for (side, &end) in e.iter().enumerate() {
                    let p = end as usize;
                    entries[fill[p] as usize] = (2 * b + side) as u32;
                    fill[p] += 1;
                    live[p] += intact as u32;
                }
            }
        }
        Self { start, entries, live }
    }

    /// The beam-end entries of particle `p`, intact beams first.
    #[inline]
    pub fn of(&self, p: usize) -> &[u32] {
        &self.entries[self.start[p] as usize..self.start[p + 1] as usize]
    }

    /// The entries of particle `p`'s intact beams, in ascending beam order.
    #[inline]
    pub fn live_of(&self, p: usize) -> &[u32] {
        let s = self.start[p] as usize;
        &self.entries[s..s + self.live[p] as usize]
    }

    /// Moves beam `b`, just broken, from the intact entries of both its ends to their broken ones;
    /// the intact entries keep their order.
    pub fn mark_broken(&mut self, b: usize, ends: [u32; 2]) {
        for (side, &p) in ends.iter().enumerate() {
            let p = p as usize;
            let s = self.start[p] as usize;
            let live = &mut self.entries[s..s + self.live[p] as usize];
            let entry = (2 * b + side) as u32;
            let at = live.iter().position(|&e| e == entry).expect("a beam breaks once, while intact");
            live[at..].rotate_left(1);
            self.live[p] -= 1;
        }
    }

    /// The beam joining `p` and `q`, if any.
    pub fn beam_between(&self, beams: &Beams, p: usize, q: usize) -> Option<usize> {
        self.of(p).iter().map(|&e| (e / 2) as usize).find(|&b| {
            let [a, c] = beams.ends[b];
            (a as usize == q) || (c as usize == q)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Breaking beams one by one keeps every particle's intact entries in ascending beam order,
    /// exactly those a fresh build from the intact flags gives, while `of` keeps every entry.
    #[test]
    fn broken_beams_leave_the_live_entries_in_order() {
        let mut particles = Particles::default();
        for k in 0..6 {
            particles.push(
                1e-3,
                1000.0,
                Vec3::new(k as f64 * 1.5e-3, (k % 2) as f64 * 1e-3, 0.0),
                Vec3::zeros(),
                Vec3::zeros(),
            );
        }
        let mut beams = Beams::default();
        for (i, j) in [(0, 1), (0, 2), (1, 2), (1, 3), (2, 3), (2, 4), (3, 4), (3, 5), (4, 5), (0, 5)] {
            beams.push_unstressed(&particles, i, j, 0.01, 0.05);
        }
        let mut adj = BeamAdjacency::build(particles.len(), &beams);
        for b in [4, 0, 7, 2] {
            adj.mark_broken(b, beams.ends[b]);
            beams.intact[b] = false;
            let fresh = BeamAdjacency::build(particles.len(), &beams);
            for p in 0..particles.len() {
                assert_eq!(adj.live_of(p), fresh.live_of(p), "particle {p} after breaking beam {b}");
                assert!(adj.live_of(p).windows(2).all(|w| w[0] < w[1]));
                let mut all = adj.of(p).to_vec();
                all.sort_unstable();
                let mut expected = fresh.of(p).to_vec();
                expected.sort_unstable();
                assert_eq!(all, expected, "particle {p} lost an entry");
            }
        }
    }
}
