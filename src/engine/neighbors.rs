//! Contact candidates: a cell list with a Verlet skin, rebuilt only when some particle has moved
//! more than half the skin since the last build.

use super::math::Vec3;

/// Candidate contact pairs and a per-particle index over them.
#[derive(Clone, Debug)]
pub struct NeighborList {
    /// Candidate pairs `[i, j]` with `i < j`, sorted by `(i, j)`: every pair whose gap
    /// |r_i − r_j| − R_i − R_j was below `skin_m` at the last build.
    pub pairs: Vec<[u32; 2]>,
    /// Per-particle CSR over `pairs`: the entries of particle p are `adj[adj_start[p]..adj_start[p+1]]`,
    /// each `2·pair + side` (side 0: p is `pairs[pair][0]`), in increasing pair order.
    pub adj_start: Vec<u32>,
    pub adj: Vec<u32>,
    /// Verlet skin \[m].
    pub skin_m: f64,
    /// How many times the list was built.
    pub builds: u64,
}

impl NeighborList {
    pub fn new(_n_particles: usize, _skin_m: f64) -> Self {
        unimplemented!("filled in by the neighbour-search work")
    }
    pub fn needs_rebuild(&self, _pos: &[Vec3]) -> bool {
        unimplemented!()
    }
    pub fn rebuild(&mut self, _pos: &[Vec3], _radius: &[f64]) {
        unimplemented!()
    }
    /// Rebuilds if needed; returns whether it did.
    pub fn update(&mut self, pos: &[Vec3], radius: &[f64]) -> bool {
        if self.needs_rebuild(pos) {
            self.rebuild(pos, radius);
            true
        } else {
            false
        }
    }
}
