//! Damage statistics of broken beams (model.md §8 "Meridional crack angular correlation",
//! "Damage maps", "Damage evolution plots"; model.md §9 for the published numbers).
//!
//! The impact axis is z, the plate is below with normal +z. A beam's position is its midpoint
//! (model.md §8); functions take midpoints in m so the caller chooses the configuration (current,
//! or reference for maps that should not move with the fragments).
//!
//! * (a) [`AzimuthalCorrelation`]: g(θ) of broken-beam azimuths about the impact axis, the
//!   quantity whose peaks give the ≈ 60° spacing of meridional cracks at 120 m/s ([C08] Fig. 5b).
//! * (b) [`PolarOrientation`]: orientation of broken beams' axes against z (the other reading of
//!   [SEED] Fig. 6a, model.md §8).
//! * (c) [`DamageMap`]: axisymmetric (r, z) map of broken / initial beams.
//! * (d) [`damage_front`]: height of the newest failures above the plate against time.
//! * (e) [`HeightBands`]: broken / initial beams in four equal slices of the initial height.

use nalgebra::Vector3;
use std::f64::consts::{PI, TAU};

use super::error::{Result, bail};

/// Midpoints ½(x_i + x_j) of the given beams \[m], written into `out` (cleared first; reuse it
/// across frames to avoid allocating).
pub fn beam_midpoints(position_m: &[Vector3<f64>], beam_ends: &[[u32; 2]], out: &mut Vec<Vector3<f64>>) -> Result<()> {
    check_ends(beam_ends, position_m.len(), "beam_midpoints")?;
    out.clear();
    out.extend(beam_ends.iter().map(|&[i, j]| 0.5 * (position_m[i as usize] + position_m[j as usize])));
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// (a) azimuthal pair correlation

/// g(θ) of azimuth separations, accumulated over point sets (frames or realizations).
///
/// φ = atan2(y − y_c, x − x_c) about the impact axis through (x_c, y_c); for each unordered pair
/// the separation θ = min(|φ_a − φ_b|, 2π − |φ_a − φ_b|) ∈ [0, π] goes into one of `n_bins`
/// equal bins. **Normalisation**: g_k = N_k / (P · Δθ/π), with P the number of pairs, so that
/// independent uniform azimuths (θ then uniform on [0, π]) give g = 1 in expectation and
/// (1/n_bins) Σ g_k = 1 exactly. Over several sets the counts and the pair totals are summed.
///
/// The pair count is exact (no binning of the azimuths first) and costs O(n log n + n·n_bins) per
/// set instead of O(n²): sort the azimuths, then for every bin edge θ_e sweep two pointers round
/// the circle to count the pairs with forward gap < θ_e (for θ_e ≤ π each pair with separation
/// < θ_e is seen exactly once, from the member whose forward gap is the short one).
#[derive(Clone, Debug, PartialEq)]
pub struct AzimuthalCorrelation {
    pub n_bins: usize,
    /// Pairs per separation bin, summed over sets.
    pub pair_counts: Vec<u64>,
    /// Σ n(n−1)/2 over sets.
    pub n_pairs: u64,
    /// Points used (after the `min_radius_m` cut), summed over sets.
    pub n_points: u64,
    /// Scratch for the sorted azimuths, kept to avoid allocating per frame.
    phi: Vec<f64>,
}

impl AzimuthalCorrelation {
    pub fn new(n_bins: usize) -> Result<Self> {
        if n_bins == 0 {
            bail!("AzimuthalCorrelation::new: n_bins must be > 0");
        }
        Ok(Self { n_bins, pair_counts: vec![0; n_bins], n_pairs: 0, n_points: 0, phi: Vec::new() })
    }

    /// Adds one set of points \[m]. Points closer than `min_radius_m` to the axis are skipped:
    /// their azimuth is dominated by noise (and undefined on the axis).
    pub fn add(&mut self, point_m: &[Vector3<f64>], axis_xy_m: [f64; 2], min_radius_m: f64) -> Result<()> {
        if min_radius_m.is_nan() || min_radius_m < 0.0 || !axis_xy_m.iter().all(|v| v.is_finite()) {
            bail!("AzimuthalCorrelation::add: need finite axis and min_radius_m ≥ 0");
        }
        self.phi.clear();
        for p in point_m {
            let (dx, dy) = (p.x - axis_xy_m[0], p.y - axis_xy_m[1]);
            if !(dx.is_finite() && dy.is_finite()) {
                bail!("AzimuthalCorrelation::add: non-finite point {p:?}");
            }
            // Strictly beyond the radius, so a point exactly on the axis is skipped even at 0.
            if dx.hypot(dy) > min_radius_m {
                self.phi.push(dy.atan2(dx).rem_euclid(TAU));
            }
        }
        self.phi.sort_by(f64::total_cmp);
        // rem_euclid can return exactly TAU for tiny negative inputs; fold it to 0 and re-sort
        // only if that happened (keeps every azimuth in [0, 2π), which the sweep relies on).
        if self.phi.last().is_some_and(|&v| v >= TAU) {
            self.phi.iter_mut().filter(|v| **v >= TAU).for_each(|v| *v = 0.0);
            self.phi.sort_by(f64::total_cmp);
        }
        let n = self.phi.len();
        self.n_points += n as u64;
        let pairs = (n as u64) * (n as u64).saturating_sub(1) / 2;
        self.n_pairs += pairs;
        // below[e] = pairs with separation < θ_e; bin k = below[k+1] − below[k], the last bin
        // takes the remainder up to P (separation ≤ π).
        let mut prev = 0u64;
        for e in 1..=self.n_bins {
            let below =
                if e == self.n_bins { pairs } else { pairs_closer_than(&self.phi, e as f64 * PI / self.n_bins as f64) };
            self.pair_counts[e - 1] += below - prev;
            prev = below;
        }
        Ok(())
    }

    /// Bin centres \[rad].
    pub fn bin_centres_rad(&self) -> Vec<f64> {
        (0..self.n_bins).map(|k| (k as f64 + 0.5) * PI / self.n_bins as f64).collect()
    }

    /// g_k, normalised as in the type docs; empty if no pair has been added.
    pub fn g(&self) -> Vec<f64> {
        if self.n_pairs == 0 {
            return Vec::new();
        }
        let norm = self.n_bins as f64 / self.n_pairs as f64;
        self.pair_counts.iter().map(|&c| c as f64 * norm).collect()
    }

    /// Centre \[rad] of the first bin beyond `min_angle_rad` where g > 1 and g is the maximum of
    /// the bins within ±`half_window` (a peak robust to bin noise). Use `min_angle_rad` to step
    /// over the θ ≈ 0 peak of pairs on the same crack plane; the answer is then the spacing of
    /// neighbouring crack planes.
    pub fn first_peak_rad(&self, min_angle_rad: f64, half_window: usize) -> Option<f64> {
        let g = self.g();
        let c = self.bin_centres_rad();
        (0..g.len())
            .find(|&k| {
                let (lo, hi) = (k.saturating_sub(half_window), (k + half_window).min(g.len() - 1));
                c[k] > min_angle_rad && g[k] > 1.0 && (lo..=hi).all(|j| g[j] <= g[k])
            })
            .map(|k| c[k])
    }
}

/// Unordered pairs of `phi` (sorted, in [0, 2π)) with circular separation < θ, for θ ≤ π, by
/// counting for each i the points that follow it round the circle within θ.
fn pairs_closer_than(phi: &[f64], theta: f64) -> u64 {
    let n = phi.len();
    if n < 2 {
        return 0;
    }
    // Position k in the doubled circle: phi[k] for k < n, phi[k − n] + 2π beyond.
    let at = |k: usize| if k < n { phi[k] } else { phi[k - n] + TAU };
    let mut total = 0u64;
    let mut end = 1; // first position not within θ of i (exclusive), never behind i + 1
    for (i, &phi_i) in phi.iter().enumerate() {
        end = end.max(i + 1);
        while end < i + n && at(end) - phi_i < theta {
            end += 1;
        }
        total += (end - i - 1) as u64;
    }
    total
}

// ---------------------------------------------------------------------------------------------
// (b) polar orientation of broken beams

/// Histogram of |cos θ| = |a·ẑ|/|a| of beam axes a against the impact axis, on [0, 1].
///
/// For isotropic axes |cos θ| is uniform on [0, 1], so the density
/// p_k = N_k/(N·Δ) has the isotropic reference 1 in every bin. The packing itself need not be
/// isotropic: add the initial beams to a second histogram and compare with [`Self::ratio_to`].
/// The bin edges in angle are θ = arccos(edge).
#[derive(Clone, Debug, PartialEq)]
pub struct PolarOrientation {
    pub n_bins: usize,
    pub counts: Vec<u64>,
    pub n_axes: u64,
}

impl PolarOrientation {
    pub fn new(n_bins: usize) -> Result<Self> {
        if n_bins == 0 {
            bail!("PolarOrientation::new: n_bins must be > 0");
        }
        Ok(Self { n_bins, counts: vec![0; n_bins], n_axes: 0 })
    }

    /// Adds the axes x_j − x_i of the beams with `selected[b]` (e.g. `!intact[b]` for broken).
    pub fn add_beams(&mut self, position_m: &[Vector3<f64>], beam_ends: &[[u32; 2]], selected: &[bool]) -> Result<()> {
        if selected.len() != beam_ends.len() {
            bail!("PolarOrientation::add_beams: {} flags for {} beams", selected.len(), beam_ends.len());
        }
        check_ends(beam_ends, position_m.len(), "PolarOrientation::add_beams")?;
        for (b, &[i, j]) in beam_ends.iter().enumerate() {
            if selected[b] {
                self.add_axis(&(position_m[j as usize] - position_m[i as usize]))?;
            }
        }
        Ok(())
    }

    /// Adds one axis (any length > 0).
    pub fn add_axis(&mut self, axis: &Vector3<f64>) -> Result<()> {
        let len = axis.norm();
        if !(len > 0.0 && len.is_finite()) {
            bail!("PolarOrientation::add_axis: axis {axis:?} has no direction");
        }
        let c = (axis.z / len).abs().min(1.0);
        let k = ((c * self.n_bins as f64) as usize).min(self.n_bins - 1);
        self.counts[k] += 1;
        self.n_axes += 1;
        Ok(())
    }

    /// Density p_k of |cos θ| (isotropic reference: 1); empty if nothing was added.
    pub fn density(&self) -> Vec<f64> {
        if self.n_axes == 0 {
            return Vec::new();
        }
        let norm = self.n_bins as f64 / self.n_axes as f64;
        self.counts.iter().map(|&c| c as f64 * norm).collect()
    }

    /// Per-bin ratio of this density to a reference one (same binning), NaN where the reference
    /// is empty.
    pub fn ratio_to(&self, reference: &PolarOrientation) -> Result<Vec<f64>> {
        if reference.n_bins != self.n_bins {
            bail!("PolarOrientation::ratio_to: different bin counts");
        }
        let (a, b) = (self.density(), reference.density());
        if a.is_empty() || b.is_empty() {
            bail!("PolarOrientation::ratio_to: empty histogram");
        }
        Ok(a.iter().zip(&b).map(|(x, y)| if *y > 0.0 { x / y } else { f64::NAN }).collect())
    }
}

// ---------------------------------------------------------------------------------------------
// (c) axisymmetric damage map

/// Broken / initial beams in (r, h) bins, r the distance from the impact axis and h the height
/// above the plate, accumulated over realizations (model.md §8's proposal for [SEED] Fig. 6b).
///
/// Averaging over azimuth is implied by binning in r. Over realizations the map is the pooled
/// ratio Σ broken / Σ initial per bin, which weights each realization by its beams in the bin.
/// Bins are `[r_k, r_{k+1}) × [h_l, h_{l+1})`, stored row-major with index l·n_r + k.
#[derive(Clone, Debug, PartialEq)]
pub struct DamageMap {
    pub r_max_m: f64,
    pub h_min_m: f64,
    pub h_max_m: f64,
    pub n_r: usize,
    pub n_h: usize,
    pub broken: Vec<u64>,
    pub initial: Vec<u64>,
    pub n_realizations: u64,
    /// Beams outside the map's range, summed over realizations.
    pub n_outside: u64,
}

impl DamageMap {
    pub fn new(r_max_m: f64, h_min_m: f64, h_max_m: f64, n_r: usize, n_h: usize) -> Result<Self> {
        let finite = r_max_m.is_finite() && h_min_m.is_finite() && h_max_m.is_finite();
        if !(finite && r_max_m > 0.0 && h_max_m > h_min_m) || n_r == 0 || n_h == 0 {
            bail!(
                "DamageMap::new: need r_max > 0, h_min < h_max (finite), n_r, n_h > 0; got {r_max_m}, {h_min_m}, {h_max_m}, {n_r}, {n_h}"
            );
        }
        Ok(Self {
            r_max_m,
            h_min_m,
            h_max_m,
            n_r,
            n_h,
            broken: vec![0; n_r * n_h],
            initial: vec![0; n_r * n_h],
            n_realizations: 0,
            n_outside: 0,
        })
    }

    /// Adds one realization: every beam's midpoint \[m] (reference configuration, so that the
    /// map shows where in the specimen damage happened) and its intact flag at the end.
    pub fn add_realization(
        &mut self,
        midpoint_m: &[Vector3<f64>],
        intact: &[bool],
        axis_xy_m: [f64; 2],
        plate_z_m: f64,
    ) -> Result<()> {
        if midpoint_m.len() != intact.len() {
            bail!("DamageMap::add_realization: {} midpoints for {} flags", midpoint_m.len(), intact.len());
        }
        for (p, &ok) in midpoint_m.iter().zip(intact) {
            match self.bin(p, axis_xy_m, plate_z_m) {
                Some(k) => {
                    self.initial[k] += 1;
                    self.broken[k] += (!ok) as u64;
                }
                None => self.n_outside += 1,
            }
        }
        self.n_realizations += 1;
        Ok(())
    }

    fn bin(&self, p: &Vector3<f64>, axis: [f64; 2], plate_z: f64) -> Option<usize> {
        let r = (p.x - axis[0]).hypot(p.y - axis[1]);
        let h = p.z - plate_z;
        if !(r < self.r_max_m && h >= self.h_min_m && h < self.h_max_m) {
            return None;
        }
        let k = ((r / self.r_max_m * self.n_r as f64) as usize).min(self.n_r - 1);
        let l = (((h - self.h_min_m) / (self.h_max_m - self.h_min_m) * self.n_h as f64) as usize).min(self.n_h - 1);
        Some(l * self.n_r + k)
    }

    /// Damage fraction per bin (row-major l·n_r + k); NaN where no beam was ever.
    pub fn damage(&self) -> Vec<f64> {
        self.broken
            .iter()
            .zip(&self.initial)
            .map(|(&b, &i)| if i > 0 { b as f64 / i as f64 } else { f64::NAN })
            .collect()
    }

    /// Centre (r, h) \[m] of bin (k, l).
    pub fn bin_centre_m(&self, k: usize, l: usize) -> (f64, f64) {
        (
            (k as f64 + 0.5) * self.r_max_m / self.n_r as f64,
            self.h_min_m + (l as f64 + 0.5) * (self.h_max_m - self.h_min_m) / self.n_h as f64,
        )
    }
}

// ---------------------------------------------------------------------------------------------
// (d) damage front

/// The newest failures at one time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrontPoint {
    pub time_s: f64,
    /// Failures with time in (t − window, t].
    pub n_failures: usize,
    /// Highest and mean height above the plate of those failures \[m]; NaN if there are none.
    pub max_height_m: f64,
    pub mean_height_m: f64,
}

/// Damage front: for each window (start, end], the failures with time in it and their maximum
/// and mean height above the plate, reported at t = end. Windows are given by their edges, so
/// that consecutive windows sharing an edge partition the failures exactly (an edge recomputed
/// as t − w would differ from the previous window's t in the last bit and count a failure on it
/// twice). `failure_time_s[b]` may be NaN for beams that never failed (the engine's convention),
/// and those are skipped; heights are z_mid − z_plate of each failure \[m]. Cost
/// O(F log F + Σ window sizes).
pub fn damage_front(
    failure_time_s: &[f64],
    failure_height_m: &[f64],
    windows_s: &[(f64, f64)],
) -> Result<Vec<FrontPoint>> {
    if failure_time_s.len() != failure_height_m.len() {
        bail!("damage_front: {} times for {} heights", failure_time_s.len(), failure_height_m.len());
    }
    if let Some(&(a, b)) = windows_s.iter().find(|(a, b)| !(a.is_finite() && b.is_finite() && a < b)) {
        bail!("damage_front: window ({a}, {b}] must have finite edges, start < end");
    }
    let mut ev: Vec<(f64, f64)> =
        failure_time_s.iter().zip(failure_height_m).filter(|(t, _)| !t.is_nan()).map(|(&t, &h)| (t, h)).collect();
    if ev.iter().any(|&(t, h)| !(t.is_finite() && h.is_finite())) {
        bail!("damage_front: infinite time or non-finite height");
    }
    ev.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(windows_s
        .iter()
        .map(|&(start, t)| {
            let lo = ev.partition_point(|e| e.0 <= start);
            let hi = ev.partition_point(|e| e.0 <= t);
            let w = &ev[lo..hi.max(lo)];
            let (max, sum) = w.iter().fold((f64::NEG_INFINITY, 0.0), |(m, s), e| (m.max(e.1), s + e.1));
            FrontPoint {
                time_s: t,
                n_failures: w.len(),
                max_height_m: if w.is_empty() { f64::NAN } else { max },
                mean_height_m: if w.is_empty() { f64::NAN } else { sum / w.len() as f64 },
            }
        })
        .collect())
}

// ---------------------------------------------------------------------------------------------
// (e) damage by height band

/// Number of height bands of [`HeightBands`] (and of the `*_band{k}` columns of
/// `analysis_summary`).
pub const HEIGHT_BANDS: usize = 4;

/// Broken / initial beams in [`HEIGHT_BANDS`] equal slices of the specimen's initial height: from
/// the lowest sphere bottom `bottom_m` to the highest sphere top `top_m` of the initial
/// configuration, band thickness h = (top − bottom) / 4. Band k (0-based here, 1-based in the
/// table columns) holds the beams whose initial midpoint z lies in [bottom + k·h, bottom + (k+1)·h);
/// band 0 is next to the plate (impact along −z). A midpoint is always strictly between the lowest
/// bottom and the highest top, so every beam has a band (rounding at the two ends is clamped in).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeightBands {
    /// Band thickness h \[m].
    pub band_height_m: f64,
    pub initial: [u64; HEIGHT_BANDS],
    pub broken: [u64; HEIGHT_BANDS],
}

impl HeightBands {
    /// Counts the beams with initial midpoint heights `midpoint_z_m` \[m], `broken[b]` whether
    /// beam b is broken at the end.
    pub fn new(bottom_m: f64, top_m: f64, midpoint_z_m: &[f64], broken: &[bool]) -> Result<Self> {
        if !(bottom_m.is_finite() && top_m.is_finite() && top_m > bottom_m) {
            bail!("HeightBands::new: need finite bottom < top; got {bottom_m}, {top_m}");
        }
        if midpoint_z_m.len() != broken.len() {
            bail!("HeightBands::new: {} midpoints for {} flags", midpoint_z_m.len(), broken.len());
        }
        if let Some(z) = midpoint_z_m.iter().find(|z| !z.is_finite()) {
            bail!("HeightBands::new: non-finite midpoint height {z}");
        }
        let h = (top_m - bottom_m) / HEIGHT_BANDS as f64;
        let mut out = Self { band_height_m: h, initial: [0; HEIGHT_BANDS], broken: [0; HEIGHT_BANDS] };
        for (&z, &b) in midpoint_z_m.iter().zip(broken) {
            let k = (((z - bottom_m) / h).floor().max(0.0) as usize).min(HEIGHT_BANDS - 1);
            out.initial[k] += 1;
            out.broken[k] += b as u64;
        }
        Ok(out)
    }

    /// Broken / initial beams of each band; NaN for a band that holds no beam.
    pub fn broken_fraction(&self) -> [f64; HEIGHT_BANDS] {
        std::array::from_fn(|k| ratio(self.broken[k], self.initial[k]))
    }

    /// Broken beams of each band / all broken beams; NaN when none broke.
    pub fn break_share(&self) -> [f64; HEIGHT_BANDS] {
        let all: u64 = self.broken.iter().sum();
        std::array::from_fn(|k| ratio(self.broken[k], all))
    }
}

/// a / b, NaN for b = 0.
fn ratio(a: u64, b: u64) -> f64 {
    if b == 0 { f64::NAN } else { a as f64 / b as f64 }
}

fn check_ends(ends: &[[u32; 2]], n: usize, who: &str) -> Result<()> {
    if let Some((b, e)) = ends.iter().enumerate().find(|(_, e)| e[0] as usize >= n || e[1] as usize >= n) {
        bail!("{who}: beam {b} = {e:?} refers past {n} particles");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn at_azimuth(phi_deg: f64, r: f64, z: f64) -> Vector3<f64> {
        let p = phi_deg.to_radians();
        Vector3::new(1.0 + r * p.cos(), -2.0 + r * p.sin(), z)
    }
    const AXIS: [f64; 2] = [1.0, -2.0];

    #[test]
    fn pair_separations_by_hand() {
        // 18 bins of 10°. Pairs (chosen off the bin edges): (10°, 345°) → 25° (wraps round),
        // (10°, 112°) → 102°, (345°, 112°) → 233° folded to 127°. Bins 2, 10, 12 get one pair
        // each; g there = 18/3 = 6.
        let mut a = AzimuthalCorrelation::new(18).unwrap();
        let pts = [at_azimuth(10.0, 1.0, 0.0), at_azimuth(345.0, 2.0, 5.0), at_azimuth(112.0, 0.5, 1.0)];
        a.add(&pts, AXIS, 0.0).unwrap();
        let mut want = vec![0u64; 18];
        want[2] = 1;
        want[10] = 1;
        want[12] = 1;
        assert_eq!(a.pair_counts, want);
        assert_eq!(a.n_pairs, 3);
        assert_eq!(a.g()[10], 6.0);
        // A point on the axis is skipped; with min radius 0.7 so is the r = 0.5 point.
        let mut b = AzimuthalCorrelation::new(18).unwrap();
        b.add(&[pts[0], pts[1], pts[2], Vector3::new(1.0, -2.0, 3.0)], AXIS, 0.7).unwrap();
        assert_eq!((b.n_points, b.n_pairs, b.pair_counts[2]), (2, 1, 1));
        assert!(AzimuthalCorrelation::new(0).is_err());
        assert!(b.add(&pts, AXIS, -1.0).is_err());
    }

    #[test]
    fn sweep_equals_brute_force_on_random_points() {
        // 400 random azimuths (plus a duplicated one, the sweep's tie case): the O(n·n_bins)
        // sweep must give exactly the O(n²) histogram (equality: random floats essentially never
        // lie on an edge, and both use the same < / ≤ convention).
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut pts: Vec<Vector3<f64>> =
            (0..400).map(|_| at_azimuth(rng.random_range(0.0..360.0), rng.random_range(0.1..1.0), 0.0)).collect();
        pts.push(pts[7]);
        let n_bins = 36;
        let mut a = AzimuthalCorrelation::new(n_bins).unwrap();
        a.add(&pts, AXIS, 0.0).unwrap();
        let phi: Vec<f64> = pts.iter().map(|p| (p.y + 2.0).atan2(p.x - 1.0)).collect();
        let mut want = vec![0u64; n_bins];
        for i in 0..phi.len() {
            for j in i + 1..phi.len() {
                let d = (phi[i] - phi[j]).abs();
                let d = d.min(TAU - d);
                want[((d / PI * n_bins as f64) as usize).min(n_bins - 1)] += 1;
            }
        }
        assert_eq!(a.pair_counts, want);
        // Normalisation: the mean of g over the bins is 1 (sum of pair counts equals P).
        let g = a.g();
        assert!((g.iter().sum::<f64>() / n_bins as f64 - 1.0).abs() < 1e-12);
        // Uniform azimuths: no bin far from 1. Pair counts are correlated, so the band is the
        // loose ±25 % (≈ 2200 pairs per bin: Poisson alone would be ±2 %; sharing one point among
        // 400 pairs inflates it to ≈ ±6 %, and 25 % is 4σ of that).
        assert!(g.iter().all(|v| (v - 1.0).abs() < 0.25), "{g:?}");
    }

    #[test]
    fn six_meridional_planes_peak_at_sixty_degrees() {
        // 6 crack planes at 17° + 60°·j, 300 points each, azimuths jittered by a Gaussian of
        // 2° (Box–Muller), random radius and height. g(θ) has peaks at 0, 60, 120, 180°; the
        // first beyond 30° must sit within one bin (3°) of 60°. A wrong fold (e.g. |Δφ| without
        // the 2π − |Δφ| branch) or wrong pair count moves or removes it.
        let mut rng = ChaCha8Rng::seed_from_u64(60);
        let mut pts = Vec::new();
        for j in 0..6 {
            for _ in 0..300 {
                let (u1, u2): (f64, f64) = (1.0 - rng.random::<f64>(), rng.random());
                let jitter = 2.0 * (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos();
                let phi = 17.0 + 60.0 * j as f64 + jitter;
                pts.push(at_azimuth(phi, rng.random_range(1e-3..8e-3), rng.random_range(0.0..0.016)));
            }
        }
        let mut a = AzimuthalCorrelation::new(60).unwrap();
        a.add(&pts, AXIS, 5e-4).unwrap();
        let peak = a.first_peak_rad(30f64.to_radians(), 3).unwrap().to_degrees();
        assert!((peak - 60.0).abs() <= 3.0, "first peak at {peak}°");
        // Between the planes (30°) there are almost no pairs: g ≪ 1. Within 2° jitter the
        // separation 30° is 10σ from any plane pair.
        let g = a.g();
        assert!(g[10] < 0.05 && g[9] < 0.05, "g(30°) = {}", g[10]);
    }

    #[test]
    fn polar_orientation_isotropic_and_aligned() {
        // Isotropic axes (normalised Gaussian vectors): every bin of |cos θ| within 4σ of the
        // isotropic reference 1, σ = √(N/n_bins)/(N/n_bins) for independent axes.
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut h = PolarOrientation::new(10).unwrap();
        let normal = |rng: &mut ChaCha8Rng| {
            let (u1, u2): (f64, f64) = (1.0 - rng.random::<f64>(), rng.random());
            (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos()
        };
        let n = 40_000;
        for _ in 0..n {
            let a = Vector3::new(normal(&mut rng), normal(&mut rng), normal(&mut rng));
            h.add_axis(&a).unwrap();
        }
        let sigma = 1.0 / ((n / 10) as f64).sqrt();
        assert!(h.density().iter().all(|p| (p - 1.0).abs() < 4.0 * sigma), "{:?}", h.density());
        // Beams from positions: one along z (|cos| = 1 → last bin), one in the plane (first bin),
        // one at 60° from z (|cos| = 0.5 → bin 5), one not selected.
        let pos = [
            Vector3::zeros(),
            Vector3::new(0.0, 0.0, -2.0),
            Vector3::new(3.0, 0.0, 0.0),
            Vector3::new(0.0, 60f64.to_radians().sin(), 60f64.to_radians().cos() + 1e-12),
        ];
        let mut b = PolarOrientation::new(10).unwrap();
        b.add_beams(&pos, &[[0, 1], [0, 2], [0, 3], [1, 2]], &[true, true, true, false]).unwrap();
        assert_eq!(b.counts, vec![1, 0, 0, 0, 0, 1, 0, 0, 0, 1]);
        assert!(b.add_axis(&Vector3::zeros()).is_err());
        assert!(b.add_beams(&pos, &[[0, 9]], &[true]).is_err());
    }

    #[test]
    fn damage_map_pools_realizations() {
        // Map r < 2 m, h in [0, 2) m, 2×2 bins of 1 m, axis at AXIS, plate at z = −1.
        // Realization 1: bin (r0, h0) gets 2 beams at different azimuths, 1 broken; bin (r1, h1)
        // one broken beam; one beam outside (r = 5). Realization 2: bin (r0, h0) 2 beams, both
        // broken. Pooled: (r0, h0) = 3/4, (r1, h1) = 1, others NaN.
        let mut m = DamageMap::new(2.0, 0.0, 2.0, 2, 2).unwrap();
        let plate = -1.0;
        let a = [
            at_azimuth(0.0, 0.5, -0.5),
            at_azimuth(200.0, 0.5, -0.5),
            at_azimuth(90.0, 1.5, 0.5),
            at_azimuth(0.0, 5.0, 0.0),
        ];
        m.add_realization(&a, &[true, false, false, false], AXIS, plate).unwrap();
        m.add_realization(&a[..2], &[false, false], AXIS, plate).unwrap();
        let d = m.damage();
        assert_eq!(d[0], 0.75);
        assert_eq!(d[3], 1.0);
        assert!(d[1].is_nan() && d[2].is_nan());
        assert_eq!((m.n_outside, m.n_realizations), (1, 2));
        assert_eq!(m.bin_centre_m(1, 0), (1.5, 0.5));
        assert!(DamageMap::new(0.0, 0.0, 1.0, 1, 1).is_err());
        assert!(m.add_realization(&a, &[true], AXIS, plate).is_err());
    }

    #[test]
    fn damage_front_windows_by_hand_and_a_moving_front() {
        // Failures at 1..5 µs with heights 1, 3, 2, 5, 4 mm, window 1.5 µs (so no failure sits on
        // a window edge): (0.5, 2] → {1, 3}: max 3, mean 2; (2.5, 4] → {2, 5}: 5, 3.5;
        // (3.5, 5] → {5, 4}: 5, 4.5; (4.5, 6] → {4}; (98.5, 100] → none. A NaN time (never
        // failed) is skipped.
        let t = [3e-6, 1e-6, 5e-6, 2e-6, f64::NAN, 4e-6];
        let h = [2e-3, 1e-3, 4e-3, 3e-3, 9.0, 5e-3];
        let sliding = |w: f64, ends: &[f64]| ends.iter().map(|&e| (e - w, e)).collect::<Vec<_>>();
        let f = damage_front(&t, &h, &sliding(1.5e-6, &[2e-6, 4e-6, 5e-6, 6e-6, 1e-4])).unwrap();
        let got: Vec<(usize, f64, f64)> = f.iter().map(|p| (p.n_failures, p.max_height_m, p.mean_height_m)).collect();
        // Exact decimals of sums of two or one numbers: 1e-15 absolute on mm-sized values.
        let want = [(2, 3e-3, 2e-3), (2, 5e-3, 3.5e-3), (2, 5e-3, 4.5e-3), (1, 4e-3, 4e-3)];
        for (g, w) in got.iter().zip(want) {
            assert_eq!(g.0, w.0);
            assert!((g.1 - w.1).abs() < 1e-15 && (g.2 - w.2).abs() < 1e-15, "{got:?}");
        }
        assert_eq!(f[4].n_failures, 0);
        assert!(f[4].max_height_m.is_nan());
        // A front rising at 400 m/s with failures spread uniformly below it: the window maximum
        // tracks the front: every 4th failure is on the front, so the newest of those is at most
        // 4 event intervals (40 ns) behind, 16 µm, and no failure is above the front.
        let times: Vec<f64> = (1..=2000).map(|i| i as f64 * 1e-8).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let heights: Vec<f64> = times
            .iter()
            .enumerate()
            .map(|(i, &t)| if i % 4 == 0 { 400.0 * t } else { 400.0 * t * rng.random::<f64>() })
            .collect();
        let eval: Vec<f64> = (1..20).map(|k| k as f64 * 1e-6).collect();
        for p in damage_front(&times, &heights, &sliding(2e-7, &eval)).unwrap() {
            assert!((p.max_height_m - 400.0 * p.time_s).abs() <= 400.0 * 4e-8 + 1e-12, "{p:?}");
        }
        assert!(damage_front(&t, &h[..2], &[(0.0, 1e-6)]).is_err());
        assert!(damage_front(&t, &h, &[(0.0, 0.0)]).is_err());
        // Failures on the shared edges of consecutive windows are counted once: steps of 3 ns
        // put failures at exactly 3000·Δt and 4000·Δt, which k·1 µs misses in the last bit.
        let dt = 3e-9;
        let on_edges: Vec<f64> = [1000u32, 3000, 3001, 4000, 20_000].iter().map(|&s| f64::from(s) * dt).collect();
        let mut windows: Vec<(f64, f64)> = (0..60).map(|k| (f64::from(k) * 1e-6, f64::from(k + 1) * 1e-6)).collect();
        windows[59].1 = windows[59].1.max(20_000.0 * dt);
        let f = damage_front(&on_edges, &[1e-3; 5], &windows).unwrap();
        assert_eq!(f.iter().map(|p| p.n_failures).sum::<usize>(), 5, "{f:?}");
    }

    #[test]
    fn height_bands_by_hand() {
        // Height 0.4 m from 1.0 to 1.4 m: bands of 0.1 m. Midpoints 1.05, 1.15, 1.18, 1.35 and
        // 1.399 fall in bands 0, 1, 1, 3, 3; the beams at 1.15 and 1.35 are broken.
        let z = [1.05, 1.15, 1.18, 1.35, 1.399];
        let b = HeightBands::new(1.0, 1.4, &z, &[false, true, false, true, false]).unwrap();
        assert!((b.band_height_m - 0.1).abs() < 1e-15);
        assert_eq!((b.initial, b.broken), ([1, 2, 0, 2], [0, 1, 0, 1]));
        let f = b.broken_fraction();
        assert_eq!((f[0], f[1], f[3]), (0.0, 0.5, 0.5));
        assert!(f[2].is_nan(), "no beam in band 2");
        assert_eq!(b.break_share(), [0.0, 0.5, 0.0, 0.5]);
        // Without breaks the shares are undefined; bad extents and lengths are errors.
        let none = HeightBands::new(1.0, 1.4, &z, &[false; 5]).unwrap();
        assert!(none.break_share().iter().all(|s| s.is_nan()));
        assert!(HeightBands::new(1.0, 1.0, &z, &[false; 5]).is_err());
        assert!(HeightBands::new(1.0, 1.4, &z, &[false; 4]).is_err());
    }
}
