//! Fragments: connected components of the intact-beam graph (model.md §8 "Fragments").
//!
//! Vertices are particles, edges are intact beams; an isolated particle is a fragment of one.
//! Contacts do not bond (model.md §8); [`group_with_contacts`] is the separate, optional grouping
//! that also joins touching fragments.
//!
//! [`FragmentTracker`] keeps the partition current while beams break, so that the fragment ids can
//! be published every frame of a paper-size run (22 013 particles, 135 948 beams, model.md §7).
//! Beams only ever break, so a component can only split. On a break the tracker searches from the
//! two ends of the beam at once, one vertex per side in turn, over intact beams only. It stops
//! when the two searches meet (no split) or when one side runs out of vertices (that side is a
//! whole component). The exhausted side is never larger than the other, so the cost is
//! O(size of the smaller side × its degree), and it gets a new fragment id, while the larger side
//! keeps the old one. A break inside a large fragment that splits nothing usually meets within a
//! few vertices, because the lattice is full of triangles.

use nalgebra::Vector3;

use super::error::{Result, bail, check_positive};

/// Fragment id that marks "no parent": the fragment existed before the first break.
pub const NO_PARENT: u32 = u32::MAX;

/// What one [`FragmentTracker::break_beam`] call changed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Split {
    /// The fragment that was split; it keeps the larger side and its id.
    pub parent: u32,
    /// The new fragment id given to the smaller side.
    pub child: u32,
    /// Particles in the new fragment.
    pub child_particles: u32,
    /// Mass of the new fragment \[kg].
    pub child_mass_kg: f64,
}

/// Incremental connected components of the intact-beam graph; see the module docs.
#[derive(Clone, Debug)]
pub struct FragmentTracker {
    /// CSR adjacency over all beams, built once: the neighbours of particle p are
    /// `nbr[start[p]..start[p + 1]]`, reached through beam `via[..]` at the same position.
    start: Vec<u32>,
    nbr: Vec<u32>,
    via: Vec<u32>,
    ends: Vec<[u32; 2]>,
    intact: Vec<bool>,
    /// Particle masses \[kg].
    particle_mass: Vec<f64>,
    /// Fragment id of each particle.
    label: Vec<u32>,
    /// Per fragment id: mass \[kg], particle count, the time it split off \[s] (NaN for the
    /// fragments present at construction), and the fragment it split from.
    frag_mass: Vec<f64>,
    frag_count: Vec<u32>,
    frag_time: Vec<f64>,
    frag_parent: Vec<u32>,
    /// Search scratch, kept between calls so that a break allocates nothing once the queues have
    /// grown: `mark[p] == 2·epoch` means "reached from end 0 in this search", `2·epoch + 1`
    /// "reached from end 1"; stale values from older epochs mean unvisited, so nothing is cleared.
    mark: Vec<u32>,
    epoch: u32,
    queue: [Vec<u32>; 2],
}

impl FragmentTracker {
    /// Builds the adjacency and labels the initial components.
    ///
    /// `beam_ends[b]` are particle indices, `intact[b]` the state of beam b, `particle_mass_kg`
    /// one positive mass per particle. Fragment ids start as 0..k in order of the lowest particle
    /// index of each component.
    pub fn new(n_particles: usize, beam_ends: &[[u32; 2]], intact: &[bool], particle_mass_kg: &[f64]) -> Result<Self> {
        if n_particles == 0 {
            bail!("FragmentTracker::new: no particles");
        }
        if n_particles >= u32::MAX as usize || 2 * beam_ends.len() >= u32::MAX as usize {
            bail!("FragmentTracker::new: too many particles or beams for u32 indices");
        }
        if intact.len() != beam_ends.len() {
            bail!("FragmentTracker::new: {} intact flags for {} beams", intact.len(), beam_ends.len());
        }
        if particle_mass_kg.len() != n_particles {
            bail!("FragmentTracker::new: {} masses for {} particles", particle_mass_kg.len(), n_particles);
        }
        check_positive(particle_mass_kg, "particle_mass_kg")?;
        check_ends(beam_ends, n_particles, "FragmentTracker::new")?;

        let mut start = vec![0u32; n_particles + 1];
        for &[a, b] in beam_ends {
            start[a as usize + 1] += 1;
            start[b as usize + 1] += 1;
        }
        for p in 0..n_particles {
            start[p + 1] += start[p];
        }
        let mut fill = start.clone();
        let mut nbr = vec![0u32; 2 * beam_ends.len()];
        let mut via = vec![0u32; 2 * beam_ends.len()];
        for (b, &[i, j]) in beam_ends.iter().enumerate() {
            for (p, q) in [(i, j), (j, i)] {
                let slot = fill[p as usize] as usize;
                nbr[slot] = q;
                via[slot] = b as u32;
                fill[p as usize] += 1;
            }
        }

        let (label, n_frag) = components_csr(&start, &nbr, &via, intact);
        let mut frag_mass = vec![0.0; n_frag];
        let mut frag_count = vec![0u32; n_frag];
        for (p, &f) in label.iter().enumerate() {
            frag_mass[f as usize] += particle_mass_kg[p];
            frag_count[f as usize] += 1;
        }
        Ok(Self {
            start,
            nbr,
            via,
            ends: beam_ends.to_vec(),
            intact: intact.to_vec(),
            particle_mass: particle_mass_kg.to_vec(),
            label,
            frag_mass,
            frag_count,
            frag_time: vec![f64::NAN; n_frag],
            frag_parent: vec![NO_PARENT; n_frag],
            mark: vec![0; n_particles],
            epoch: 0,
            queue: [Vec::new(), Vec::new()],
        })
    }

    /// Marks beam `b` broken at simulated time `time_s` and updates the partition.
    ///
    /// Returns `Ok(Some(split))` when the break cut a fragment in two, `Ok(None)` when the two
    /// ends are still connected. Breaking a beam that is already broken is an error, because it
    /// means the caller's event stream and the tracker disagree.
    pub fn break_beam(&mut self, b: usize, time_s: f64) -> Result<Option<Split>> {
        if b >= self.ends.len() {
            bail!("break_beam: beam {b} out of range ({} beams)", self.ends.len());
        }
        if !self.intact[b] {
            bail!("break_beam: beam {b} is already broken");
        }
        self.intact[b] = false;
        let [e0, e1] = self.ends[b];
        if self.label[e0 as usize] != self.label[e1 as usize] {
            // Only possible if the tracker was built with inconsistent data; the invariant is
            // that an intact beam joins two particles of the same fragment.
            bail!("break_beam: ends of intact beam {b} lie in different fragments");
        }

        // Fresh epoch; on wrap-around clear the marks once so stale values cannot collide.
        if self.epoch >= u32::MAX / 2 - 1 {
            self.mark.iter_mut().for_each(|m| *m = 0);
            self.epoch = 0;
        }
        self.epoch += 1;
        let stamp = [2 * self.epoch, 2 * self.epoch + 1];
        let mut head = [0usize; 2];
        for side in 0..2 {
            self.queue[side].clear();
        }
        self.queue[0].push(e0);
        self.mark[e0 as usize] = stamp[0];
        self.queue[1].push(e1);
        self.mark[e1 as usize] = stamp[1];

        // Alternate one vertex expansion per side. A side whose queue empties is a component.
        let exhausted = 'search: loop {
            for side in 0..2 {
                if head[side] == self.queue[side].len() {
                    break 'search side;
                }
                let p = self.queue[side][head[side]] as usize;
                head[side] += 1;
                let (lo, hi) = (self.start[p] as usize, self.start[p + 1] as usize);
                for k in lo..hi {
                    if !self.intact[self.via[k] as usize] {
                        continue;
                    }
                    let q = self.nbr[k] as usize;
                    let m = self.mark[q];
                    if m == stamp[1 - side] {
                        return Ok(None); // the searches met: still one fragment
                    }
                    if m != stamp[side] {
                        self.mark[q] = stamp[side];
                        self.queue[side].push(q as u32);
                    }
                }
            }
        };

        let parent = self.label[e0 as usize];
        let child = self.frag_mass.len() as u32;
        let mut child_mass = 0.0;
        for &p in &self.queue[exhausted] {
            self.label[p as usize] = child;
            child_mass += self.particle_mass[p as usize];
        }
        let child_particles = self.queue[exhausted].len() as u32;
        self.frag_mass[parent as usize] -= child_mass;
        self.frag_count[parent as usize] -= child_particles;
        self.frag_mass.push(child_mass);
        self.frag_count.push(child_particles);
        self.frag_time.push(time_s);
        self.frag_parent.push(parent);
        Ok(Some(Split { parent, child, child_particles, child_mass_kg: child_mass }))
    }

    /// Number of particles.
    pub fn n_particles(&self) -> usize {
        self.label.len()
    }

    /// Number of fragments. Ids are dense, 0..n_fragments, and never reused (fragments only
    /// split), so this is also the length of every per-fragment slice.
    pub fn n_fragments(&self) -> usize {
        self.frag_mass.len()
    }

    /// Fragment id of each particle.
    pub fn labels(&self) -> &[u32] {
        &self.label
    }

    /// Mass of each fragment \[kg], indexed by fragment id. Kept current by subtraction on every
    /// split, so it can drift from a fresh sum by a few ulp per split; `fragment_stats` re-sums.
    pub fn masses_kg(&self) -> &[f64] {
        &self.frag_mass
    }

    /// Particle count of each fragment, indexed by fragment id.
    pub fn counts(&self) -> &[u32] {
        &self.frag_count
    }

    /// Simulated time \[s] at which each fragment split off its parent; NaN for the fragments
    /// present at construction.
    pub fn separation_times_s(&self) -> &[f64] {
        &self.frag_time
    }

    /// The fragment each fragment split from, or [`NO_PARENT`].
    pub fn parents(&self) -> &[u32] {
        &self.frag_parent
    }

    /// Current intact flags, one per beam.
    pub fn intact(&self) -> &[bool] {
        &self.intact
    }

    /// Per-fragment statistics at the given configuration; see [`fragment_stats`].
    pub fn stats(
        &self,
        position_m: &[Vector3<f64>],
        velocity_m_s: &[Vector3<f64>],
        radius_m: &[f64],
    ) -> Result<Vec<FragmentStats>> {
        fragment_stats(&self.label, &self.particle_mass, position_m, velocity_m_s, radius_m, &self.frag_time)
    }
}

/// Statistics of one fragment.
#[derive(Clone, Debug, PartialEq)]
pub struct FragmentStats {
    pub id: u32,
    /// Σ particle masses \[kg].
    pub mass_kg: f64,
    pub n_particles: u32,
    /// Centre of mass, Σ m_p x_p / M \[m].
    pub centroid_m: Vector3<f64>,
    /// Centre-of-mass velocity, Σ m_p v_p / M \[m/s].
    pub velocity_m_s: Vector3<f64>,
    /// Diameter of a sphere whose volume is the fragment's solid volume Σ (4/3)π r_p³:
    /// d = 2 (Σ r_p³)^{1/3} \[m]. Pore space is not counted, so the whole specimen (solid fraction
    /// ≈ 0.65, model.md §7) has d ≈ 0.65^{1/3} D ≈ 0.87 D.
    pub equivalent_diameter_m: f64,
    /// Time the fragment split off \[s]; NaN if it existed from the start.
    pub separation_time_s: f64,
}

/// Per-fragment statistics from a labelling (from the tracker, [`label_components`] or
/// [`group_with_contacts`]). `separation_time_s` is indexed by fragment id and may be empty, in
/// which case every time is NaN. Fragments with no particles (impossible for a tracker's
/// labelling) are omitted. One pass over the particles; allocates the output only.
pub fn fragment_stats(
    labels: &[u32],
    particle_mass_kg: &[f64],
    position_m: &[Vector3<f64>],
    velocity_m_s: &[Vector3<f64>],
    radius_m: &[f64],
    separation_time_s: &[f64],
) -> Result<Vec<FragmentStats>> {
    let n = labels.len();
    for (len, what) in [
        (particle_mass_kg.len(), "particle_mass_kg"),
        (position_m.len(), "position_m"),
        (velocity_m_s.len(), "velocity_m_s"),
        (radius_m.len(), "radius_m"),
    ] {
        if len != n {
            bail!("fragment_stats: {what} has {len} entries for {n} particles");
        }
    }
    check_positive(particle_mass_kg, "particle_mass_kg")?;
    check_positive(radius_m, "radius_m")?;
    let n_frag = labels.iter().map(|&f| f as usize + 1).max().unwrap_or(0);
    if !separation_time_s.is_empty() && separation_time_s.len() < n_frag {
        bail!("fragment_stats: {} separation times for {} fragment ids", separation_time_s.len(), n_frag);
    }
    let mut mass = vec![0.0; n_frag];
    let mut count = vec![0u32; n_frag];
    let mut mx = vec![Vector3::zeros(); n_frag];
    let mut mv = vec![Vector3::zeros(); n_frag];
    let mut r3 = vec![0.0; n_frag];
    for p in 0..n {
        let f = labels[p] as usize;
        let m = particle_mass_kg[p];
        mass[f] += m;
        count[f] += 1;
        mx[f] += m * position_m[p];
        mv[f] += m * velocity_m_s[p];
        r3[f] += radius_m[p].powi(3);
    }
    Ok((0..n_frag)
        .filter(|&f| count[f] > 0)
        .map(|f| FragmentStats {
            id: f as u32,
            mass_kg: mass[f],
            n_particles: count[f],
            centroid_m: mx[f] / mass[f],
            velocity_m_s: mv[f] / mass[f],
            equivalent_diameter_m: 2.0 * r3[f].cbrt(),
            separation_time_s: separation_time_s.get(f).copied().unwrap_or(f64::NAN),
        })
        .collect())
}

/// Particles of each fragment, CSR: the members of fragment f are
/// `particles[start[f]..start[f + 1]]`, in ascending particle index.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct FragmentMembers {
    pub start: Vec<u32>,
    pub particles: Vec<u32>,
}

impl FragmentMembers {
    /// The particles of fragment `f` (empty for an id past the end).
    pub fn of(&self, f: usize) -> &[u32] {
        if f + 1 >= self.start.len() {
            return &[];
        }
        &self.particles[self.start[f] as usize..self.start[f + 1] as usize]
    }
}

/// Groups particles by fragment id (counting sort, O(n)). `n_fragments` must exceed every label;
/// pass [`FragmentTracker::n_fragments`] or the k of [`label_components`].
pub fn fragment_members(labels: &[u32], n_fragments: usize) -> Result<FragmentMembers> {
    if let Some(p) = labels.iter().position(|&f| f as usize >= n_fragments) {
        bail!("fragment_members: particle {p} has label {} ≥ {n_fragments}", labels[p]);
    }
    let mut start = vec![0u32; n_fragments + 1];
    for &f in labels {
        start[f as usize + 1] += 1;
    }
    for f in 0..n_fragments {
        start[f + 1] += start[f];
    }
    let mut fill = start.clone();
    let mut particles = vec![0u32; labels.len()];
    for (p, &f) in labels.iter().enumerate() {
        particles[fill[f as usize] as usize] = p as u32;
        fill[f as usize] += 1;
    }
    Ok(FragmentMembers { start, particles })
}

/// From-scratch labelling of the intact-beam graph by breadth-first search. Returns the fragment
/// id of each particle (0..k in order of each component's lowest particle index) and k.
pub fn label_components(n_particles: usize, beam_ends: &[[u32; 2]], intact: &[bool]) -> Result<(Vec<u32>, usize)> {
    if intact.len() != beam_ends.len() {
        bail!("label_components: {} intact flags for {} beams", intact.len(), beam_ends.len());
    }
    check_ends(beam_ends, n_particles, "label_components")?;
    if n_particles == 0 {
        return Ok((Vec::new(), 0));
    }
    let t = FragmentTracker::new(n_particles, beam_ends, intact, &vec![1.0; n_particles])?;
    let k = t.n_fragments();
    Ok((t.label, k))
}

/// Groups fragments that touch: particles in the same fragment, or joined by a contact pair
/// `contacts[c] = [p, q]` (particle indices; whether the pair also has a beam does not matter),
/// get the same group. Union–find over fragment ids with path halving. Returns the group of each
/// particle (0..g in order of lowest particle index) and g. This is not the fragment definition
/// of model.md §8 (contacts do not bond); it is the "touching clusters" view, for example for a
/// fragment that is still resting on another when the run stops.
pub fn group_with_contacts(labels: &[u32], contacts: &[[u32; 2]]) -> Result<(Vec<u32>, usize)> {
    let n = labels.len();
    let n_frag = labels.iter().map(|&f| f as usize + 1).max().unwrap_or(0);
    check_ends(contacts, n, "group_with_contacts")?;
    let mut parent: Vec<u32> = (0..n_frag as u32).collect();
    fn find(parent: &mut [u32], mut x: u32) -> u32 {
        while parent[x as usize] != x {
            parent[x as usize] = parent[parent[x as usize] as usize];
            x = parent[x as usize];
        }
        x
    }
    for &[p, q] in contacts {
        let a = find(&mut parent, labels[p as usize]);
        let b = find(&mut parent, labels[q as usize]);
        if a != b {
            parent[a.max(b) as usize] = a.min(b);
        }
    }
    let mut group_of_root = vec![u32::MAX; n_frag];
    let mut next = 0u32;
    let mut out = Vec::with_capacity(n);
    for &f in labels {
        let r = find(&mut parent, f) as usize;
        if group_of_root[r] == u32::MAX {
            group_of_root[r] = next;
            next += 1;
        }
        out.push(group_of_root[r]);
    }
    Ok((out, next as usize))
}

fn check_ends(ends: &[[u32; 2]], n: usize, who: &str) -> Result<()> {
    for (b, &[i, j]) in ends.iter().enumerate() {
        if i as usize >= n || j as usize >= n {
            bail!("{who}: pair {b} = [{i}, {j}] refers past {n} particles");
        }
        if i == j {
            bail!("{who}: pair {b} joins particle {i} to itself");
        }
    }
    Ok(())
}

/// BFS labelling over the CSR adjacency, skipping broken beams.
fn components_csr(start: &[u32], nbr: &[u32], via: &[u32], intact: &[bool]) -> (Vec<u32>, usize) {
    let n = start.len() - 1;
    let mut label = vec![u32::MAX; n];
    let mut queue = Vec::new();
    let mut next = 0u32;
    for s in 0..n {
        if label[s] != u32::MAX {
            continue;
        }
        label[s] = next;
        queue.clear();
        queue.push(s as u32);
        let mut head = 0;
        while head < queue.len() {
            let p = queue[head] as usize;
            head += 1;
            for k in start[p] as usize..start[p + 1] as usize {
                let q = nbr[k] as usize;
                if intact[via[k] as usize] && label[q] == u32::MAX {
                    label[q] = next;
                    queue.push(q as u32);
                }
            }
        }
        next += 1;
    }
    (label, next as usize)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Relabels a partition by first occurrence, so two labellings of the same partition compare
    /// equal whatever ids they use.
    fn canonical(labels: &[u32]) -> Vec<u32> {
        let mut map = std::collections::HashMap::new();
        labels
            .iter()
            .map(|l| {
                let k = map.len() as u32;
                *map.entry(*l).or_insert(k)
            })
            .collect()
    }

    /// Independent reference: union–find over intact edges (different algorithm from the BFS
    /// and from the tracker's incremental search).
    fn reference_partition(n: usize, ends: &[[u32; 2]], intact: &[bool]) -> Vec<u32> {
        let mut parent: Vec<usize> = (0..n).collect();
        fn root(p: &mut [usize], mut x: usize) -> usize {
            while p[x] != x {
                x = p[x];
            }
            x
        }
        for (b, &[i, j]) in ends.iter().enumerate() {
            if intact[b] {
                let (a, c) = (root(&mut parent, i as usize), root(&mut parent, j as usize));
                parent[a] = c;
            }
        }
        let roots: Vec<u32> = (0..n).map(|x| root(&mut parent, x) as u32).collect();
        canonical(&roots)
    }

    #[test]
    fn chain_breaks_into_the_two_expected_pieces() {
        // 0-1-2-3-4, masses 1..5 kg. Breaking beam 1 (1-2) gives {0,1} (3 kg) and {2,3,4} (12 kg);
        // the smaller side by count, {0,1}, is the new fragment.
        let ends = [[0, 1], [1, 2], [2, 3], [3, 4]];
        let mass = [1.0, 2.0, 3.0, 4.0, 5.0];
        let mut t = FragmentTracker::new(5, &ends, &[true; 4], &mass).unwrap();
        assert_eq!(t.n_fragments(), 1);
        let s = t.break_beam(1, 2.5e-6).unwrap().unwrap();
        assert_eq!(s.parent, 0);
        assert_eq!(s.child, 1);
        assert_eq!(s.child_particles, 2);
        assert_eq!(s.child_mass_kg, 3.0); // 1 + 2, exact in binary
        assert_eq!(t.labels(), &[1, 1, 0, 0, 0]);
        assert_eq!(t.masses_kg(), &[12.0, 3.0]);
        assert_eq!(t.counts(), &[3, 2]);
        assert_eq!(t.separation_times_s()[1], 2.5e-6);
        assert!(t.separation_times_s()[0].is_nan());
        assert_eq!(t.parents(), &[NO_PARENT, 0]);
        // Breaking the end beam 3-4 isolates particle 4.
        let s = t.break_beam(3, 3e-6).unwrap().unwrap();
        assert_eq!((s.child_particles, s.child_mass_kg), (1, 5.0));
        assert_eq!(t.labels(), &[1, 1, 0, 0, 2]);
        let members = fragment_members(t.labels(), t.n_fragments()).unwrap();
        assert_eq!(
            (members.of(0), members.of(1), members.of(2), members.of(3)),
            (&[2, 3][..], &[0, 1][..], &[4][..], &[][..])
        );
        assert!(fragment_members(t.labels(), 2).is_err());
        // Double break and bad index are errors, not panics.
        assert!(t.break_beam(3, 0.0).is_err());
        assert!(t.break_beam(9, 0.0).is_err());
    }

    #[test]
    fn two_triangles_joined_by_one_beam() {
        // Triangles {0,1,2} and {3,4,5}, bridge 2-3 (beam 6). Breaking a triangle edge splits
        // nothing; breaking the bridge gives exactly the two triangles.
        let ends = [[0, 1], [1, 2], [2, 0], [3, 4], [4, 5], [5, 3], [2, 3]];
        let mut t = FragmentTracker::new(6, &ends, &[true; 7], &[1.0; 6]).unwrap();
        assert_eq!(t.break_beam(0, 0.0).unwrap(), None);
        assert_eq!(t.n_fragments(), 1);
        let s = t.break_beam(6, 1.0).unwrap().unwrap();
        assert_eq!(s.child_particles, 3);
        assert_eq!(canonical(t.labels()), vec![0, 0, 0, 1, 1, 1]);
        assert_eq!(t.counts(), &[3, 3]);
    }

    #[test]
    fn star_loses_one_leaf_per_break() {
        // Hub 0 with leaves 1..=5. Each of the first four breaks isolates exactly one leaf, which
        // becomes the new fragment of one particle, while the hub keeps id 0. (The last break is
        // a 1-vs-1 tie, where either side may take the new id, so only its partition is checked.)
        let ends: Vec<[u32; 2]> = (1..=5).map(|k| [0, k]).collect();
        let mut t = FragmentTracker::new(6, &ends, &[true; 5], &[2.0; 6]).unwrap();
        for b in 0..4 {
            let s = t.break_beam(b, b as f64).unwrap().unwrap();
            assert_eq!((s.parent, s.child_particles, s.child_mass_kg), (0, 1, 2.0));
            assert_eq!(t.labels()[b + 1], s.child);
            assert_eq!(t.counts()[0], (5 - b) as u32);
        }
        assert_eq!(t.counts()[0], 2);
        assert!(t.break_beam(4, 4.0).unwrap().is_some());
        assert_eq!(canonical(t.labels()), vec![0, 1, 2, 3, 4, 5]);
        assert_eq!(t.masses_kg(), &[2.0; 6]);
    }

    #[test]
    fn initial_labelling_counts_isolated_particles_and_broken_beams() {
        // Particle 3 has no beam, beam 2 is broken from the start: {0,1}, {2}, {3}.
        let ends = [[0, 1], [1, 0], [1, 2]];
        let (l, k) = label_components(4, &ends, &[true, true, false]).unwrap();
        assert_eq!((l, k), (vec![0, 0, 1, 2], 3));
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(FragmentTracker::new(0, &[], &[], &[]).is_err());
        assert!(FragmentTracker::new(2, &[[0, 2]], &[true], &[1.0, 1.0]).is_err());
        assert!(FragmentTracker::new(2, &[[0, 0]], &[true], &[1.0, 1.0]).is_err());
        assert!(FragmentTracker::new(2, &[[0, 1]], &[true], &[1.0, 0.0]).is_err());
        assert!(FragmentTracker::new(2, &[[0, 1]], &[true], &[1.0, f64::NAN]).is_err());
        assert!(FragmentTracker::new(2, &[[0, 1]], &[], &[1.0, 1.0]).is_err());
    }

    #[test]
    fn random_break_sequences_match_a_from_scratch_partition() {
        // 300 nodes, 1500 random edges (some duplicated, none self-loops), random masses. After
        // every break the tracker's partition must equal an independent union–find partition,
        // and its incremental masses must equal fresh sums. Masses are multiples of 1/8 kg below
        // 2^10, so every sum is exact in f64 and the comparison can be exact.
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let n = 300;
        let mass: Vec<f64> = (0..n).map(|_| rng.random_range(1..64) as f64 / 8.0).collect();
        let mut ends = Vec::new();
        while ends.len() < 1500 {
            let (i, j) = (rng.random_range(0..n as u32), rng.random_range(0..n as u32));
            if i != j {
                ends.push([i, j]);
            }
        }
        let mut intact = vec![true; ends.len()];
        let mut t = FragmentTracker::new(n, &ends, &intact, &mass).unwrap();
        let initial = t.n_fragments();
        let mut order: Vec<usize> = (0..ends.len()).collect();
        for k in (1..order.len()).rev() {
            order.swap(k, rng.random_range(0..=k));
        }
        let mut splits = 0;
        for (step, &b) in order.iter().enumerate() {
            let before = t.n_fragments();
            let s = t.break_beam(b, step as f64).unwrap();
            intact[b] = false;
            splits += s.is_some() as usize;
            assert_eq!(t.n_fragments(), before + s.is_some() as usize);
            let reference = reference_partition(n, &ends, &intact);
            assert_eq!(canonical(t.labels()), reference, "partition after break {step}");
            let mut fresh = vec![0.0; t.n_fragments()];
            let mut count = vec![0u32; t.n_fragments()];
            for p in 0..n {
                fresh[t.labels()[p] as usize] += mass[p];
                count[t.labels()[p] as usize] += 1;
            }
            assert_eq!(t.masses_kg(), &fresh[..], "masses after break {step}");
            assert_eq!(t.counts(), &count[..]);
        }
        // Everything broken: every particle alone. The test must have exercised many splits.
        assert_eq!(t.n_fragments(), n);
        assert_eq!(splits, n - initial);
        assert!(splits > 250, "only {splits} splits exercised");
    }

    #[test]
    fn stats_of_two_fragments() {
        // Fragment A: particles 0 (1 kg at x=0, v=+1 x) and 1 (3 kg at x=4 m, v=-1 x), radii 1 m
        // each: centroid x = (0 + 12)/4 = 3 m, velocity (1 - 3)/4 = -0.5 m/s, d = 2·2^{1/3} m.
        // Fragment B: particle 2 alone, radius 0.5 m: d = 1 m.
        let pos = [Vector3::new(0.0, 0.0, 0.0), Vector3::new(4.0, 0.0, 0.0), Vector3::new(0.0, 0.0, 9.0)];
        let vel = [Vector3::new(1.0, 0.0, 0.0), Vector3::new(-1.0, 0.0, 0.0), Vector3::new(0.0, 0.0, 2.0)];
        let mut t = FragmentTracker::new(3, &[[0, 1], [1, 2]], &[true; 2], &[1.0, 3.0, 2.0]).unwrap();
        t.break_beam(1, 1e-5).unwrap().unwrap();
        let s = t.stats(&pos, &vel, &[1.0, 1.0, 0.5]).unwrap();
        assert_eq!(s.len(), 2);
        // Tolerances: a handful of flops each, so 1e-12 relative is ample.
        assert_eq!(s[0].mass_kg, 4.0);
        assert!((s[0].centroid_m - Vector3::new(3.0, 0.0, 0.0)).norm() < 1e-12);
        assert!((s[0].velocity_m_s - Vector3::new(-0.5, 0.0, 0.0)).norm() < 1e-12);
        assert!((s[0].equivalent_diameter_m - 2.0 * 2f64.cbrt()).abs() < 1e-12);
        assert!(s[0].separation_time_s.is_nan());
        assert_eq!((s[1].n_particles, s[1].separation_time_s), (1, 1e-5));
        assert!((s[1].equivalent_diameter_m - 1.0).abs() < 1e-12);
        assert!(t.stats(&pos[..2], &vel, &[1.0; 3]).is_err());
    }

    #[test]
    fn contact_grouping_joins_touching_fragments_only() {
        // Fragments {0,1}, {2}, {3}, {4}; contacts 1-2 and 3-2 join {0,1,2,3}; 4 stays alone.
        let labels = [0, 0, 1, 2, 3];
        let (g, k) = group_with_contacts(&labels, &[[1, 2], [3, 2]]).unwrap();
        assert_eq!((g, k), (vec![0, 0, 0, 0, 1], 2));
        assert!(group_with_contacts(&labels, &[[1, 7]]).is_err());
    }
}
