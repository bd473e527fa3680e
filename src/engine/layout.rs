//! The order in which the engine holds particles and beams, and the map back to the order of the
//! specimen file that every published message and output uses.
//!
//! A packed specimen leaves its particles in the order of the lattice sites they started from,
//! which the gas stage of model.md §7 scrambles: neighbours end up anywhere in the arrays, so the
//! beam pass reads both ends' position and rotation at scattered addresses. Sorting the particles
//! along a Morton (Z-order) curve of their positions, and the beams by their ends in that order,
//! keeps the ends of consecutive beams close in memory (docs/performance.md: about 10 % per step
//! on the default specimen). The physics is the same; only the order of a few floating-point sums
//! changes, and the order is a function of the specimen alone, so runs stay deterministic.

use super::math::Vec3;
use super::simulation::{BeamFailure, Loads};
use super::state::{Beams, Particles};

/// Bits per axis of the Morton key: 2^10 cells across the sample's bounding cube, 16 µm for the
/// 16 mm ball (a thirtieth of a particle diameter), so no two particles share a cell.
const BITS_PER_AXIS: u32 = 10;

/// The engine's order against the file's: `*_file[k]` is the file index of engine item k.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FileOrder {
    pub particle_file: Vec<u32>,
    pub beam_file: Vec<u32>,
    /// Inverses: `particle_engine[f]` is the engine index of file particle f.
    pub particle_engine: Vec<u32>,
    pub beam_engine: Vec<u32>,
}

fn morton_key(x: &Vec3, lo: &Vec3, scale: f64) -> u64 {
    let max = ((1u64 << BITS_PER_AXIS) - 1) as f64;
    let mut key = 0u64;
    for a in 0..3 {
        let q = ((x[a] - lo[a]) * scale).clamp(0.0, max) as u64;
        for bit in 0..BITS_PER_AXIS {
            key |= ((q >> bit) & 1) << (3 * bit + a as u32);
        }
    }
    key
}

/// File indices in Morton order of `pos` (ties, which the resolution makes rare, by index).
pub fn morton_order(pos: &[Vec3]) -> Vec<u32> {
    let (mut lo, mut hi) = (Vec3::repeat(f64::INFINITY), Vec3::repeat(f64::NEG_INFINITY));
    for x in pos {
        lo = lo.inf(x);
        hi = hi.sup(x);
    }
    let span = (hi - lo).max();
    let scale = if span > 0.0 { ((1u64 << BITS_PER_AXIS) - 1) as f64 / span } else { 0.0 };
    let mut order: Vec<u32> = (0..pos.len() as u32).collect();
    // A stable sort: equal keys keep file order.
    order.sort_by_key(|&k| morton_key(&pos[k as usize], &lo, scale));
    order
}

fn gather<T: Clone>(v: &mut Vec<T>, order: &[u32]) {
    *v = order.iter().map(|&k| v[k as usize].clone()).collect();
}

fn inverse(order: &[u32]) -> Vec<u32> {
    let mut inv = vec![0u32; order.len()];
    for (k, &f) in order.iter().enumerate() {
        inv[f as usize] = k as u32;
    }
    inv
}

impl FileOrder {
    /// Reorders `particles`, `beams` and `loads` in place: particles to `particle_order` (file
    /// indices, engine order), beams by their (smaller, larger) engine end. Each beam keeps its
    /// ends' roles (i stays i), so its body-frame data stay valid.
    pub fn apply(particle_order: Vec<u32>, particles: &mut Particles, beams: &mut Beams, loads: &mut Loads) -> Self {
        assert_eq!(particle_order.len(), particles.len(), "one entry per particle");
        let particle_engine = inverse(&particle_order);
        let p = particles;
        for v in [&mut p.radius, &mut p.mass, &mut p.inertia] {
            gather(v, &particle_order);
        }
        for v in [&mut p.pos, &mut p.vel, &mut p.angvel, &mut p.force, &mut p.torque] {
            gather(v, &particle_order);
        }
        gather(&mut p.quat, &particle_order);
        gather(&mut p.rot, &particle_order);
        for e in &mut beams.ends {
            *e = e.map(|f| particle_engine[f as usize]);
        }
        let mut beam_file: Vec<u32> = (0..beams.len() as u32).collect();
        beam_file.sort_by_key(|&k| {
            let [i, j] = beams.ends[k as usize];
            (i.min(j), i.max(j))
        });
        let b = beams;
        gather(&mut b.ends, &beam_file);
        gather(&mut b.rest_length, &beam_file);
        gather(&mut b.axis_body, &beam_file);
        gather(&mut b.ref_body, &beam_file);
        gather(&mut b.strain_threshold, &beam_file);
        gather(&mut b.bending_threshold, &beam_file);
        gather(&mut b.intact, &beam_file);
        gather(&mut b.failure_time, &beam_file);
        for i in &mut loads.fixed {
            *i = particle_engine[*i as usize];
        }
        for (i, _, _) in &mut loads.external {
            *i = particle_engine[*i as usize];
        }
        let beam_engine = inverse(&beam_file);
        Self { particle_file: particle_order, beam_file, particle_engine, beam_engine }
    }

    /// A failure record with file indices.
    pub fn failure_in_file_order(&self, f: &BeamFailure) -> BeamFailure {
        BeamFailure {
            beam: self.beam_file[f.beam as usize],
            ends: f.ends.map(|e| self.particle_file[e as usize]),
            ..*f
        }
    }
}

fn read_back<T: Clone>(engine: &[T], engine_index_of_file: Option<&[u32]>) -> Vec<T> {
    match engine_index_of_file {
        None => engine.to_vec(),
        Some(idx) => idx.iter().map(|&k| engine[k as usize].clone()).collect(),
    }
}

/// A per-particle engine array read back in file order (a copy as it is without an order).
pub fn particles_in_file_order<T: Clone>(engine: &[T], order: Option<&FileOrder>) -> Vec<T> {
    read_back(engine, order.map(|o| &o.particle_engine[..]))
}

/// A per-beam engine array read back in file order (a copy as it is without an order).
pub fn beams_in_file_order<T: Clone>(engine: &[T], order: Option<&FileOrder>) -> Vec<T> {
    read_back(engine, order.map(|o| &o.beam_engine[..]))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reordering then reading back in file order gives the original arrays, and beam ends
    /// still name the same particles.
    #[test]
    fn apply_and_read_back_round_trip() {
        let mut p = Particles::default();
        let xs = [[3.0, 0.0, 0.0], [0.0, 0.0, 0.0], [2.0, 1.0, 0.0], [1.0, 0.0, 1.0], [0.5, 0.5, 0.5]];
        for (k, x) in xs.iter().enumerate() {
            p.push(0.1 + 0.01 * k as f64, 1000.0, Vec3::from(*x), Vec3::new(k as f64, 0.0, 0.0), Vec3::zeros());
        }
        let mut b = Beams::default();
        for (i, j) in [(0, 2), (1, 3), (4, 1), (3, 0)] {
            b.push_unstressed(&p, i, j, 0.01 * (i + 1) as f64, 0.02);
        }
        let (p0, b0) = (p.clone(), b.clone());
        let mut loads = Loads { external: vec![(2, Vec3::x(), Vec3::zeros())], fixed: vec![4] };
        let order = morton_order(&p.pos);
        let o = FileOrder::apply(order, &mut p, &mut b, &mut loads);
        assert_ne!(o.particle_file, vec![0, 1, 2, 3, 4], "these positions are not in Morton order");
        assert_eq!(particles_in_file_order(&p.pos, Some(&o)), p0.pos);
        assert_eq!(particles_in_file_order(&p.vel, Some(&o)), p0.vel);
        assert_eq!(beams_in_file_order(&b.strain_threshold, Some(&o)), b0.strain_threshold);
        for (k, e) in b.ends.iter().enumerate() {
            let f = o.beam_file[k] as usize;
            assert_eq!(e.map(|x| o.particle_file[x as usize]), b0.ends[f], "beam {k} (file {f})");
            assert_eq!(b.axis_body[k], b0.axis_body[f]);
        }
        // Beams sorted by their smaller engine end.
        assert!(b.ends.windows(2).all(|w| w[0][0].min(w[0][1]) <= w[1][0].min(w[1][1])));
        assert_eq!(o.particle_file[loads.fixed[0] as usize], 4);
        assert_eq!(o.particle_file[loads.external[0].0 as usize], 2);
    }

    /// The Morton key separates the sites of a simple cubic lattice of 32 sites per side (the
    /// default ball's size), and `morton_order` is a permutation.
    #[test]
    fn morton_keys_separate_lattice_sites() {
        let n = 32;
        let pos: Vec<Vec3> = (0..n * n * n)
            .map(|k| Vec3::new((k % n) as f64, ((k / n) % n) as f64, (k / (n * n)) as f64) * 0.5e-3)
            .collect();
        let lo = Vec3::zeros();
        let scale = ((1u64 << BITS_PER_AXIS) - 1) as f64 / (0.5e-3 * (n - 1) as f64);
        let mut keys: Vec<u64> = pos.iter().map(|x| morton_key(x, &lo, scale)).collect();
        keys.sort_unstable();
        keys.dedup();
        assert_eq!(keys.len(), pos.len());
        let order = morton_order(&pos);
        let mut seen = order.clone();
        seen.sort_unstable();
        assert_eq!(seen, (0..pos.len() as u32).collect::<Vec<_>>(), "a permutation");
    }
}
