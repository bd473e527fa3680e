//! Contact candidates: a cell list with a Verlet skin, rebuilt only when some particle has moved
//! more than half the skin since the last build.
//!
//! # Design
//!
//! * **Verlet skin.** A pair is a candidate when its surface gap |r_i − r_j| − R_i − R_j is below
//!   the skin `s` at the build. Two particles that each move at most `s/2` close their gap by at
//!   most `s`, so no contact can start between rebuilds unless some particle moved more than
//!   `s/2` — exactly what [`NeighborList::needs_rebuild`] checks. The skin trades list length
//!   (pairs grow roughly like (2R + s)³) against rebuild frequency; the caller chooses it.
//! * **Cell edge.** `h ≥ 2·R_max + s`, so any candidate pair lies in the same or adjacent cells
//!   (|d| < R_i + R_j + s ≤ h). A tiny relative margin keeps floor() rounding from splitting a
//!   pair two cells apart.
//! * **Sort-based, not a dense grid.** A fragmenting ball's bounding box grows by orders of
//!   magnitude while almost every cell is empty, so a dense grid would need (box/h)³ cells.
//!   Instead every particle gets a 63-bit lexicographic cell key (21 bits per axis), the
//!   particles are sorted by (key, index), and neighbour cells are found by binary search. With
//!   lexicographic keys the three cells (x+dx, y+dy, z−1..z+1) are one contiguous key range, so
//!   a half shell of 13 neighbour cells plus the own cell costs 5 searches per occupied cell.
//!   Memory is O(N + pairs) whatever the extent; time is O(N log N). If the box is wider than
//!   2²⁰ cells along some axis, `h` is enlarged to fit (still ≥ 2·R_max + s, so still correct).
//! * **Deterministic.** The sorts are over distinct keys, so `par_sort_unstable` has a unique
//!   result; chunk boundaries depend only on N; the final pair list is sorted. The output is the
//!   same for any rayon thread count.
//! * **No steady-state allocation.** Every buffer, including the per-chunk output buffers, is
//!   cleared and refilled, keeping its capacity.

use rayon::prelude::*;

use super::math::Vec3;

/// Bits per axis in a cell key (3·21 = 63 bits).
const KEY_BITS: u32 = 21;
/// Most cells along one axis before the cell edge is enlarged. Cell coordinates are offset by
/// one and lie in `1..=MAX_CELLS + 1`, so the neighbours `c ± 1` never leave `0..2^KEY_BITS`.
const MAX_CELLS: f64 = (1u64 << 20) as f64;
const MAX_COORD: u64 = (1u64 << 20) + 1;
/// Relative safety margin on the cell edge against rounding in floor((x − x_min) / h).
const EDGE_MARGIN: f64 = 1e-6;
/// Sorted particles per parallel work item.
const CHUNK: usize = 1024;

#[inline]
fn pack(cx: u64, cy: u64, cz: u64) -> u64 {
    (cx << (2 * KEY_BITS)) | (cy << KEY_BITS) | cz
}

#[inline]
fn unpack(k: u64) -> (u64, u64, u64) {
    let m = (1u64 << KEY_BITS) - 1;
    (k >> (2 * KEY_BITS), (k >> KEY_BITS) & m, k & m)
}

/// Candidate contact pairs and a per-particle index over them.
///
/// Lengths are in metres, like every position and radius in the engine (SI throughout, so the
/// skin can be compared directly with gaps computed from the state).
#[derive(Clone, Debug)]
pub struct NeighborList {
    /// Candidate pairs `[i, j]` with `i < j`, sorted by `(i, j)`: every pair whose gap
    /// |r_i − r_j| − R_i − R_j was below `skin_m` at the last build.
    pub pairs: Vec<[u32; 2]>,
    /// Per-particle CSR over `pairs`: the entries of particle p are `adj[adj_start[p]..adj_start[p+1]]`,
    /// each `2·pair + side` (side 0: p is `pairs[pair][0]`), in increasing pair order.
    pub adj_start: Vec<u32>,
    pub adj: Vec<u32>,
    /// Verlet skin \[m]. Must be positive and finite (the caller's responsibility).
    pub skin_m: f64,
    /// How many times the list was built.
    pub builds: u64,

    /// Whether the list was ever built.
    built: bool,
    /// Positions at the last build \[m]; its length is the particle count of that build.
    ref_pos: Vec<Vec3>,
    /// (cell key, particle index), sorted.
    keyed: Vec<(u64, u32)>,
    /// Cell keys in sorted order (binary-searched; kept apart from the payload for locality).
    sorted_keys: Vec<u64>,
    /// Position \[m] and radius \[m] in sorted order.
    sorted_pr: Vec<[f64; 4]>,
    /// Particle indices in sorted order.
    sorted_idx: Vec<u32>,
    /// Per-chunk pair output; only the first ⌈N / CHUNK⌉ are used, none is ever dropped.
    chunk_out: Vec<Vec<[u32; 2]>>,
    /// CSR fill cursor, one per particle.
    cursor: Vec<u32>,
}

impl NeighborList {
    /// An empty list for `n_particles` particles with Verlet skin `skin_m` \[m].
    ///
    /// `skin_m` must be positive and finite: a non-positive skin would make the list miss
    /// contacts between rebuilds. This is checked only by a debug assertion; in release builds a
    /// bad skin gives a useless but panic-free list.
    pub fn new(n_particles: usize, skin_m: f64) -> Self {
        debug_assert!(skin_m > 0.0 && skin_m.is_finite(), "Verlet skin must be positive and finite, got {skin_m}");
        NeighborList {
            pairs: Vec::new(),
            adj_start: vec![0; n_particles + 1],
            adj: Vec::new(),
            skin_m,
            builds: 0,
            built: false,
            ref_pos: Vec::with_capacity(n_particles),
            keyed: Vec::with_capacity(n_particles),
            sorted_keys: Vec::with_capacity(n_particles),
            sorted_pr: Vec::with_capacity(n_particles),
            sorted_idx: Vec::with_capacity(n_particles),
            chunk_out: Vec::new(),
            cursor: Vec::with_capacity(n_particles),
        }
    }

    /// True if the list was never built, if the particle count changed, or if any particle moved
    /// more than `skin_m / 2` \[m] from its position at the last build. A non-finite displacement
    /// also counts as a move (conservative).
    pub fn needs_rebuild(&self, pos: &[Vec3]) -> bool {
        if !self.built || pos.len() != self.ref_pos.len() {
            return true;
        }
        let half = 0.5 * self.skin_m;
        let lim2 = half * half;
        pos.par_iter().zip(self.ref_pos.par_iter()).with_min_len(4096).any(|(p, q)| {
            let d2 = (p - q).norm_squared();
            d2 > lim2 || d2.is_nan()
        })
    }

    /// Rebuilds the pair list and CSR from positions `pos` \[m] and radii `radius` \[m].
    ///
    /// Panics if the slices differ in length or there are `u32::MAX` or more particles.
    pub fn rebuild(&mut self, pos: &[Vec3], radius: &[f64]) {
        assert_eq!(pos.len(), radius.len(), "positions and radii differ in length");
        let n = pos.len();
        assert!(n < u32::MAX as usize, "too many particles for u32 indices");
        let skin = self.skin_m;

        self.built = true;
        self.builds += 1;
        self.ref_pos.clear();
        self.ref_pos.extend_from_slice(pos);
        self.pairs.clear();
        self.adj.clear();
        self.adj_start.clear();
        self.adj_start.resize(n + 1, 0);
        if n < 2 {
            return;
        }

        // Bounding box over finite coordinates, and the largest radius (order-independent).
        let (lo, hi) = pos
            .par_iter()
            .with_min_len(4096)
            .fold(
                || ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]),
                |(mut lo, mut hi), p| {
                    for a in 0..3 {
                        if p[a].is_finite() {
                            lo[a] = lo[a].min(p[a]);
                            hi[a] = hi[a].max(p[a]);
                        }
                    }
                    (lo, hi)
                },
            )
            .reduce(
                || ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]),
                |(l1, h1), (l2, h2)| {
                    (
                        [l1[0].min(l2[0]), l1[1].min(l2[1]), l1[2].min(l2[2])],
                        [h1[0].max(h2[0]), h1[1].max(h2[1]), h1[2].max(h2[2])],
                    )
                },
            );
        let r_max = radius.par_iter().with_min_len(4096).copied().filter(|r| r.is_finite()).reduce(|| 0.0, f64::max);
        let mut extent = 0.0f64;
        for a in 0..3 {
            if hi[a] > lo[a] {
                extent = extent.max(hi[a] - lo[a]);
            }
        }
        let lo = [0, 1, 2].map(|a| if lo[a].is_finite() { lo[a] } else { 0.0 });

        // Cell edge: ≥ 2·R_max + skin, enlarged if the box would need more than MAX_CELLS.
        let mut h = (2.0 * r_max + skin) * (1.0 + EDGE_MARGIN);
        if !(h > 0.0 && h.is_finite()) {
            h = extent.max(1.0);
        }
        if extent / h > MAX_CELLS {
            h = extent / MAX_CELLS * (1.0 + EDGE_MARGIN);
        }
        let inv_h = 1.0 / h;

        // Key every particle, sort by (key, index).
        self.keyed.clear();
        self.keyed.extend(pos.iter().enumerate().map(|(i, p)| {
            // `as u64` saturates (NaN → 0); the clamp keeps neighbours c ± 1 representable.
            let c =
                [0, 1, 2].map(|a| ((((p[a] - lo[a]) * inv_h).floor() as u64).saturating_add(1)).clamp(1, MAX_COORD));
            (pack(c[0], c[1], c[2]), i as u32)
        }));
        self.keyed.par_sort_unstable();
        self.sorted_keys.clear();
        self.sorted_keys.extend(self.keyed.iter().map(|&(k, _)| k));
        self.sorted_idx.clear();
        self.sorted_idx.extend(self.keyed.iter().map(|&(_, i)| i));
        self.sorted_pr.clear();
        self.sorted_pr.extend(self.keyed.iter().map(|&(_, i)| {
            let p = &pos[i as usize];
            [p.x, p.y, p.z, radius[i as usize]]
        }));

        // Half-shell search, one output buffer per chunk of sorted particles.
        let n_chunks = n.div_ceil(CHUNK);
        if self.chunk_out.len() < n_chunks {
            self.chunk_out.resize_with(n_chunks, Vec::new);
        }
        let keys = &self.sorted_keys[..];
        let pr = &self.sorted_pr[..];
        let idx = &self.sorted_idx[..];
        self.chunk_out[..n_chunks].par_iter_mut().enumerate().for_each(|(c, out)| {
            out.clear();
            search_chunk(c * CHUNK, ((c + 1) * CHUNK).min(n), keys, pr, idx, skin, out);
        });

        let total: usize = self.chunk_out[..n_chunks].iter().map(Vec::len).sum();
        assert!(total < (u32::MAX / 2) as usize, "too many pairs for u32 CSR entries");
        for out in &self.chunk_out[..n_chunks] {
            self.pairs.extend_from_slice(out);
        }
        // Pairs are distinct, so the unstable sort has a unique result.
        self.pairs.par_sort_unstable();
        self.fill_csr(n);
    }

    /// The CSR over `pairs` for `n` particles, into `adj_start` (zeroed, of length `n + 1`) and
    /// `adj` (empty).
    fn fill_csr(&mut self, n: usize) {
        // CSR: count, prefix-sum, then fill in pair order (so each row is increasing).
        for &[i, j] in &self.pairs {
            self.adj_start[i as usize + 1] += 1;
            self.adj_start[j as usize + 1] += 1;
        }
        for p in 0..n {
            self.adj_start[p + 1] += self.adj_start[p];
        }
        self.cursor.clear();
        self.cursor.extend_from_slice(&self.adj_start[..n]);
        self.adj.resize(2 * self.pairs.len(), 0);
        for (k, &[i, j]) in self.pairs.iter().enumerate() {
            let k = k as u32;
            let ci = &mut self.cursor[i as usize];
            self.adj[*ci as usize] = 2 * k;
            *ci += 1;
            let cj = &mut self.cursor[j as usize];
            self.adj[*cj as usize] = 2 * k + 1;
            *cj += 1;
        }
    }

    /// Whether the list was ever built, and the positions of the last build \[m] (a checkpoint's
    /// part of the list: with `pairs` and `builds` it fixes every later step).
    pub(crate) fn build_state(&self) -> (bool, &[Vec3]) {
        (self.built, &self.ref_pos)
    }

    /// Puts back a list saved by a checkpoint: `pairs` (sorted, `i < j < n_particles`, as a build
    /// leaves them), the build flag, the positions of the last build and the build count; the
    /// CSR is rebuilt from the pairs exactly as a build fills it. The caller has checked the pairs.
    pub(crate) fn restore(
        &mut self,
        n_particles: usize,
        pairs: &[[u32; 2]],
        built: bool,
        ref_pos: &[Vec3],
        builds: u64,
    ) {
        self.built = built;
        self.builds = builds;
        self.ref_pos.clear();
        self.ref_pos.extend_from_slice(ref_pos);
        self.pairs.clear();
        self.pairs.extend_from_slice(pairs);
        self.adj.clear();
        self.adj_start.clear();
        self.adj_start.resize(n_particles + 1, 0);
        self.fill_csr(n_particles);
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

    /// Total capacity, in elements, of the private buffers, for memory tests.
    #[cfg(test)]
    fn scratch_elements(&self) -> usize {
        self.ref_pos.capacity()
            + self.keyed.capacity()
            + self.sorted_keys.capacity()
            + self.sorted_pr.capacity()
            + self.sorted_idx.capacity()
            + self.cursor.capacity()
            + self.chunk_out.capacity()
            + self.chunk_out.iter().map(Vec::capacity).sum::<usize>()
    }

    /// (address, capacity) of every buffer, to check that a rebuild reuses them.
    #[cfg(test)]
    fn buffer_fingerprint(&self) -> Vec<(usize, usize)> {
        let mut v = vec![
            (self.pairs.as_ptr() as usize, self.pairs.capacity()),
            (self.adj_start.as_ptr() as usize, self.adj_start.capacity()),
            (self.adj.as_ptr() as usize, self.adj.capacity()),
            (self.ref_pos.as_ptr() as usize, self.ref_pos.capacity()),
            (self.keyed.as_ptr() as usize, self.keyed.capacity()),
            (self.sorted_keys.as_ptr() as usize, self.sorted_keys.capacity()),
            (self.sorted_pr.as_ptr() as usize, self.sorted_pr.capacity()),
            (self.sorted_idx.as_ptr() as usize, self.sorted_idx.capacity()),
            (self.cursor.as_ptr() as usize, self.cursor.capacity()),
            (self.chunk_out.as_ptr() as usize, self.chunk_out.capacity()),
        ];
        v.extend(self.chunk_out.iter().map(|b| (b.as_ptr() as usize, b.capacity())));
        v
    }
}

/// Candidate pairs of the sorted particles `s0..s1` with partners later in sorted order, over the
/// own cell and the 13 lexicographically larger neighbour cells.
fn search_chunk(s0: usize, s1: usize, keys: &[u64], pr: &[[f64; 4]], idx: &[u32], skin: f64, out: &mut Vec<[u32; 2]>) {
    // Column offsets (dx, dy) whose three cells z−1..z+1 all lie after the own cell.
    const COLUMNS: [(i64, i64); 4] = [(0, 1), (1, -1), (1, 0), (1, 1)];
    let mut cached_key = u64::MAX;
    // Own column: the end of cells (x, y, z..=z+1); other columns: [start, end).
    let mut own_end = 0usize;
    let mut ranges = [(0usize, 0usize); 4];
    for s in s0..s1 {
        let k = keys[s];
        if k != cached_key {
            cached_key = k;
            let (cx, cy, cz) = unpack(k);
            own_end = keys.partition_point(|&q| q <= pack(cx, cy, cz + 1));
            for (r, &(dx, dy)) in ranges.iter_mut().zip(COLUMNS.iter()) {
                let nx = (cx as i64 + dx) as u64;
                let ny = (cy as i64 + dy) as u64;
                let a = keys.partition_point(|&q| q < pack(nx, ny, cz - 1));
                let b = a + keys[a..].partition_point(|&q| q <= pack(nx, ny, cz + 1));
                *r = (a, b);
            }
        }
        let [xs, ys, zs, rs] = pr[s];
        let is = idx[s];
        let mut test = |t: usize| {
            let [xt, yt, zt, rt] = pr[t];
            let (dx, dy, dz) = (xs - xt, ys - yt, zs - zt);
            let cut = rs + rt + skin;
            if cut > 0.0 && dx * dx + dy * dy + dz * dz < cut * cut {
                let it = idx[t];
                out.push(if is < it { [is, it] } else { [it, is] });
            }
        };
        for t in s + 1..own_end {
            test(t);
        }
        for &(a, b) in &ranges {
            for t in a..b {
                test(t);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    const R_BIG: f64 = 0.25e-3;
    const R_SMALL: f64 = 0.2375e-3;

    /// Random bi-disperse packing: `n` centres uniform in a cube of edge `side` \[m].
    fn packing(n: usize, side: f64, seed: u64) -> (Vec<Vec3>, Vec<f64>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let pos = (0..n)
            .map(|_| Vec3::new(rng.random_range(0.0..side), rng.random_range(0.0..side), rng.random_range(0.0..side)))
            .collect();
        let radius = (0..n).map(|_| if rng.random_bool(0.5) { R_BIG } else { R_SMALL }).collect();
        (pos, radius)
    }

    /// The definition, O(N²): pairs and CSR built independently of the implementation.
    fn brute(pos: &[Vec3], radius: &[f64], skin: f64) -> (Vec<[u32; 2]>, Vec<u32>, Vec<u32>) {
        let n = pos.len();
        let mut pairs = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                if (pos[i] - pos[j]).norm() - radius[i] - radius[j] < skin {
                    pairs.push([i as u32, j as u32]);
                }
            }
        }
        let mut rows: Vec<Vec<u32>> = vec![Vec::new(); n];
        for (k, &[i, j]) in pairs.iter().enumerate() {
            rows[i as usize].push(2 * k as u32);
            rows[j as usize].push(2 * k as u32 + 1);
        }
        let mut adj_start = vec![0u32];
        let mut adj = Vec::new();
        for row in rows {
            adj.extend(row);
            adj_start.push(adj.len() as u32);
        }
        (pairs, adj_start, adj)
    }

    fn assert_matches_brute(nl: &NeighborList, pos: &[Vec3], radius: &[f64]) {
        let (pairs, adj_start, adj) = brute(pos, radius, nl.skin_m);
        assert_eq!(nl.pairs.len(), pairs.len(), "pair count");
        assert_eq!(nl.pairs, pairs);
        assert_eq!(nl.adj_start, adj_start);
        assert_eq!(nl.adj, adj);
    }

    #[test]
    fn matches_brute_force_on_random_bidisperse_packings() {
        // 2000 particles at a solid fraction of about 0.5, several seeds and skins.
        let side = 6.3e-3;
        for (seed, skin) in [(1u64, 0.05e-3), (2, 0.025e-3), (3, 0.2e-3), (4, 1e-6)] {
            let (pos, radius) = packing(2000, side, seed);
            let mut nl = NeighborList::new(pos.len(), skin);
            nl.rebuild(&pos, &radius);
            assert!(nl.pairs.len() > 2000, "test packing too sparse: {}", nl.pairs.len());
            assert_matches_brute(&nl, &pos, &radius);
        }
    }

    #[test]
    fn matches_brute_force_on_touching_lattice() {
        // Simple cubic lattice at spacing 2R: every neighbour gap is 0 (< skin), diagonals are not.
        let (n1, skin) = (12usize, 0.05e-3);
        let mut pos = Vec::new();
        for i in 0..n1 {
            for j in 0..n1 {
                for k in 0..n1 {
                    pos.push(Vec3::new(i as f64, j as f64, k as f64) * (2.0 * R_BIG) + Vec3::repeat(-1.0e-3));
                }
            }
        }
        let radius = vec![R_BIG; pos.len()];
        let mut nl = NeighborList::new(pos.len(), skin);
        nl.rebuild(&pos, &radius);
        assert_eq!(nl.pairs.len(), 3 * n1 * n1 * (n1 - 1));
        assert_matches_brute(&nl, &pos, &radius);
    }

    #[test]
    fn sparse_expanding_cloud_is_correct_with_bounded_memory() {
        // A cluster that flies apart until it fills a box 1000 cells wide; a dense grid would
        // need 10⁹ cells.
        let n = 4000;
        let skin = 0.05e-3;
        let h = 2.0 * R_BIG + skin;
        let (pos0, radius) = packing(n, 8e-3, 7);
        let centre = Vec3::repeat(4e-3);
        let mut nl = NeighborList::new(n, skin);
        let mut max_pairs = 0;
        for scale in [1.0, 3.0, 10.0, 40.0, 125.0] {
            let pos: Vec<Vec3> = pos0.iter().map(|p| centre + (p - centre) * scale).collect();
            nl.rebuild(&pos, &radius);
            assert_matches_brute(&nl, &pos, &radius);
            // Capacities are kept, so the bound is in the densest build's pair count: six O(N)
            // arrays plus the per-chunk outputs (at most twice the pairs, from doubling).
            max_pairs = max_pairs.max(nl.pairs.len());
            let scratch = nl.scratch_elements();
            assert!(scratch <= 6 * n + 2 * max_pairs + 64, "scratch {scratch}, n = {n}, pairs ≤ {max_pairs}");
            assert!(nl.pairs.capacity() <= 2 * max_pairs + 16);
            assert!(nl.adj.capacity() <= 4 * max_pairs + 16);
        }
        let width = 8e-3 * 125.0;
        assert!(width / h > 1000.0, "the cloud must span over 1000 cells");
        assert!(nl.pairs.len() < max_pairs / 10, "the cloud did not thin out");
    }

    #[test]
    fn huge_extent_enlarges_cells_and_stays_correct() {
        // Two clusters 10 km apart: 2·10⁷ cells along x, more than a key can hold, so the cell
        // edge is enlarged; pairs must still be exactly the brute-force set.
        let (mut pos, radius) = packing(1500, 5e-3, 11);
        for p in pos.iter_mut().skip(750) {
            p.x += 1.0e4;
        }
        pos.push(Vec3::new(-3.0e3, 2.0e3, 0.0));
        let radius: Vec<f64> = radius.into_iter().chain([R_BIG]).collect();
        let mut nl = NeighborList::new(pos.len(), 0.05e-3);
        nl.rebuild(&pos, &radius);
        assert!(!nl.pairs.is_empty());
        assert_matches_brute(&nl, &pos, &radius);
    }

    #[test]
    fn needs_rebuild_tracks_half_skin() {
        let skin = 0.05e-3;
        let (mut pos, radius) = packing(500, 4e-3, 5);
        let mut nl = NeighborList::new(pos.len(), skin);
        assert!(nl.needs_rebuild(&pos), "never built");
        assert!(nl.update(&pos, &radius));
        assert_eq!(nl.builds, 1);
        assert!(!nl.needs_rebuild(&pos));

        // Every particle moves a bit under skin/2 in a random direction.
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for p in pos.iter_mut() {
            let d = Vec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            *p += d.normalize() * (0.49 * skin);
        }
        assert!(!nl.needs_rebuild(&pos));
        assert!(!nl.update(&pos, &radius));
        assert_eq!(nl.builds, 1);

        // One particle moves just over skin/2 from its build position.
        let built_at = nl.ref_pos[123];
        pos[123] = built_at + Vec3::new(0.0, 0.0, 0.51 * skin);
        assert!(nl.needs_rebuild(&pos));
        assert!(nl.update(&pos, &radius));
        assert_eq!(nl.builds, 2);
        assert!(!nl.needs_rebuild(&pos));
        assert_matches_brute(&nl, &pos, &radius);

        // A changed particle count forces a rebuild.
        assert!(nl.needs_rebuild(&pos[..499]));
        // So does a NaN.
        let mut bad = pos.clone();
        bad[7].x = f64::NAN;
        assert!(nl.needs_rebuild(&bad));
    }

    #[test]
    fn identical_for_one_and_two_threads() {
        // Large enough for many chunks, so work is really split.
        let (pos, radius) = packing(20_000, 14e-3, 21);
        let run = |k: usize| {
            rayon::ThreadPoolBuilder::new().num_threads(k).build().unwrap().install(|| {
                let mut nl = NeighborList::new(pos.len(), 0.05e-3);
                nl.rebuild(&pos, &radius);
                (nl.pairs, nl.adj_start, nl.adj)
            })
        };
        let one = run(1);
        assert!(one.0.len() > 20_000);
        for k in [2, 3] {
            let other = run(k);
            assert!(one == other, "{k} threads differ from 1");
        }
    }

    #[test]
    fn steady_state_rebuild_reuses_buffers() {
        let (mut pos, radius) = packing(5000, 8e-3, 13);
        let mut nl = NeighborList::new(pos.len(), 0.05e-3);
        nl.rebuild(&pos, &radius);
        nl.rebuild(&pos, &radius);
        let before = nl.buffer_fingerprint();
        // Small moves keep the pair count from growing past the capacities already reached.
        for p in pos.iter_mut() {
            *p *= 1.0 + 1e-7;
        }
        for _ in 0..3 {
            nl.rebuild(&pos, &radius);
        }
        assert_eq!(nl.buffer_fingerprint(), before);
        assert_eq!(nl.builds, 5);
    }

    #[test]
    fn edge_cases_do_not_panic() {
        let skin = 0.05e-3;
        // No particles.
        let mut nl = NeighborList::new(0, skin);
        assert_eq!(nl.adj_start, vec![0]);
        assert!(nl.update(&[], &[]));
        assert!(nl.pairs.is_empty() && nl.adj.is_empty());
        assert_eq!(nl.adj_start, vec![0]);
        assert!(!nl.needs_rebuild(&[]));

        // One particle.
        let one = [Vec3::new(1.0, 2.0, 3.0)];
        assert!(nl.update(&one, &[R_BIG]));
        assert!(nl.pairs.is_empty());
        assert_eq!(nl.adj_start, vec![0, 0]);

        // All particles at one point: every pair is a candidate.
        let m = 40;
        let pos = vec![Vec3::new(-0.5, 0.25, 7.0); m];
        let radius = vec![R_SMALL; m];
        nl.rebuild(&pos, &radius);
        assert_eq!(nl.pairs.len(), m * (m - 1) / 2);
        assert_matches_brute(&nl, &pos, &radius);

        // Zero radii, and a non-finite position that simply pairs with nothing.
        let mut pos: Vec<Vec3> = (0..10).map(|i| Vec3::new(i as f64 * 1e-5, 0.0, 0.0)).collect();
        pos.push(Vec3::new(f64::NAN, 0.0, 0.0));
        pos.push(Vec3::new(f64::INFINITY, 0.0, 0.0));
        let radius = vec![0.0; pos.len()];
        nl.rebuild(&pos, &radius);
        assert_matches_brute(&nl, &pos, &radius);
        assert_eq!(nl.adj_start.len(), pos.len() + 1);
    }

    /// Timing at the target size; `cargo test --profile quick neighbors -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn rebuild_200k_timing() {
        let (pos, radius) = packing(200_000, 29.2e-3, 3);
        let mut nl = NeighborList::new(pos.len(), 0.05e-3);
        for _ in 0..4 {
            let t = std::time::Instant::now();
            nl.rebuild(&pos, &radius);
            eprintln!("rebuild: {:?}, {} pairs", t.elapsed(), nl.pairs.len());
        }
        let t = std::time::Instant::now();
        assert!(!nl.needs_rebuild(&pos));
        eprintln!("needs_rebuild: {:?}", t.elapsed());
    }
}
