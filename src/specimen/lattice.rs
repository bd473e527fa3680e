//! The starting cubic lattice of model.md §7 step 1, and the trimming of step 7.

use super::{Specimen, SpecimenError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Parameters of the starting lattice (model.md §7 step 1: 30³ = 27000 sites in [C08]).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LatticeParams {
    /// Sites per side, n (n³ particles).
    pub n_per_side: usize,
    /// Large diameter D1 \[m] (Table I: 0.5 mm, model.md §5).
    pub d1_m: f64,
    /// D2/D1 (model.md §1: 0.95).
    pub d2_over_d1: f64,
    /// Lattice spacing \[m]; ≥ D1 so that no two spheres overlap at the start. model.md §7 step 2
    /// puts the packing in a box of about 8× the sphere volume, i.e. a spacing near
    /// (8·π/6)^{1/3}·D1 ≈ 1.61·D1, but any spacing ≥ D1 is allowed.
    pub spacing_m: f64,
    /// Seed of the D1/D2 draw.
    pub seed: u64,
}

/// Most lattice sites per side: 1600³ ≈ 4.1e9 would overflow the u32 particle index.
pub const MAX_SITES_PER_SIDE: usize = 1600;

impl LatticeParams {
    /// The paper's lattice: 30³ sites, D1 = 0.5 mm, D2 = 0.95·D1, box ≈ 8× the sphere volume.
    pub fn paper(seed: u64) -> Self {
        let d1 = 0.5e-3;
        Self {
            n_per_side: 30,
            d1_m: d1,
            d2_over_d1: 0.95,
            spacing_m: (8.0 * std::f64::consts::PI / 6.0f64).cbrt() * d1,
            seed,
        }
    }

    pub fn validate(&self) -> Result<(), SpecimenError> {
        if self.n_per_side == 0 || self.n_per_side > MAX_SITES_PER_SIDE {
            return Err(SpecimenError::invalid(
                "n_per_side",
                self.n_per_side.to_string(),
                format!("1..={MAX_SITES_PER_SIDE}"),
            ));
        }
        if !(self.d1_m.is_finite() && self.d1_m > 0.0) {
            return Err(SpecimenError::invalid("d1_m", self.d1_m.to_string(), "finite and > 0"));
        }
        if !(self.d2_over_d1 > 0.0 && self.d2_over_d1 <= 1.0) {
            return Err(SpecimenError::invalid("d2_over_d1", self.d2_over_d1.to_string(), "(0, 1]"));
        }
        if !(self.spacing_m.is_finite() && self.spacing_m >= self.d1_m) {
            return Err(SpecimenError::invalid(
                "spacing_m",
                self.spacing_m.to_string(),
                format!("finite and ≥ d1_m = {}", self.d1_m),
            ));
        }
        Ok(())
    }
}

/// n³ particles on a simple cubic lattice centred on the origin, no beams. Each diameter is D1 or
/// D2 with probability ½ (model.md §1), drawn sequentially from one ChaCha8 stream in site order
/// (x slowest, z fastest), so the result depends only on the parameters.
pub fn cubic_lattice(p: &LatticeParams) -> Result<Specimen, SpecimenError> {
    p.validate()?;
    let n = p.n_per_side;
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let half = 0.5 * (n - 1) as f64 * p.spacing_m;
    let (r1, r2) = (0.5 * p.d1_m, 0.5 * p.d1_m * p.d2_over_d1);
    let mut s = Specimen::default();
    s.radius_m.reserve(n * n * n);
    s.pos_m.reserve(n * n * n);
    for i in 0..n {
        for j in 0..n {
            for k in 0..n {
                s.pos_m.push([i, j, k].map(|c| c as f64 * p.spacing_m - half));
                s.radius_m.push(if rng.random_bool(0.5) { r1 } else { r2 });
            }
        }
    }
    Ok(s)
}

/// Region kept by [`trim`].
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum TrimRegion {
    /// A sphere of diameter D (model.md §7 step 7: D = 16 mm).
    Sphere { centre_m: [f64; 3], diameter_m: f64 },
    /// An axis-aligned box, e.g. the 16×8×8 mm calibration bar of model.md §7.
    Box { centre_m: [f64; 3], size_m: [f64; 3] },
}

/// Which part of a particle must lie inside the region for it to be kept.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Containment {
    /// The centre is inside (what "deleting particles outside it" most simply means).
    Centre,
    /// The whole sphere is inside.
    Whole,
}

/// Keeps the particles inside `region` and the beams between kept particles, reindexed in the
/// original order; thresholds follow their beams. Also returns, for each kept particle, its index
/// in the input (so callers can carry other per-particle data along).
pub fn trim(s: &Specimen, region: &TrimRegion, rule: Containment) -> Result<(Specimen, Vec<u32>), SpecimenError> {
    s.validate()?;
    let finite3 = |v: &[f64; 3]| v.iter().all(|c| c.is_finite());
    match region {
        TrimRegion::Sphere { centre_m, diameter_m } => {
            if !finite3(centre_m) {
                return Err(SpecimenError::invalid("centre_m", format!("{centre_m:?}"), "finite coordinates"));
            }
            if !(diameter_m.is_finite() && *diameter_m > 0.0) {
                return Err(SpecimenError::invalid("diameter_m", diameter_m.to_string(), "finite and > 0"));
            }
        }
        TrimRegion::Box { centre_m, size_m } => {
            if !finite3(centre_m) {
                return Err(SpecimenError::invalid("centre_m", format!("{centre_m:?}"), "finite coordinates"));
            }
            if !size_m.iter().all(|x| x.is_finite() && *x > 0.0) {
                return Err(SpecimenError::invalid("size_m", format!("{size_m:?}"), "three finite values > 0"));
            }
        }
    }
    let inside = |p: &[f64; 3], r: f64| -> bool {
        let margin = match rule {
            Containment::Centre => 0.0,
            Containment::Whole => r,
        };
        match region {
            TrimRegion::Sphere { centre_m: c, diameter_m } => {
                let d = ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt();
                d + margin <= 0.5 * diameter_m
            }
            TrimRegion::Box { centre_m: c, size_m } => (0..3).all(|a| (p[a] - c[a]).abs() + margin <= 0.5 * size_m[a]),
        }
    };
    let mut new_index = vec![u32::MAX; s.n_particles()];
    let mut kept = Vec::new();
    let mut out = Specimen::default();
    for (k, (p, &r)) in s.pos_m.iter().zip(&s.radius_m).enumerate() {
        if inside(p, r) {
            new_index[k] = kept.len() as u32;
            kept.push(k as u32);
            out.pos_m.push(*p);
            out.radius_m.push(r);
        }
    }
    let mut eps = s.strain_threshold.as_ref().map(|_| Vec::new());
    let mut theta = s.bending_threshold_rad.as_ref().map(|_| Vec::new());
    for (b, &[i, j]) in s.beams.iter().enumerate() {
        let (ni, nj) = (new_index[i as usize], new_index[j as usize]);
        if ni != u32::MAX && nj != u32::MAX {
            out.beams.push([ni, nj]);
            if let (Some(e), Some(src)) = (eps.as_mut(), &s.strain_threshold) {
                e.push(src[b]);
            }
            if let (Some(t), Some(src)) = (theta.as_mut(), &s.bending_threshold_rad) {
                t.push(src[b]);
            }
        }
    }
    out.strain_threshold = eps;
    out.bending_threshold_rad = theta;
    Ok((out, kept))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lattice_geometry_and_bidisperse_fractions() {
        let p = LatticeParams { n_per_side: 30, d1_m: 0.5e-3, d2_over_d1: 0.95, spacing_m: 0.8e-3, seed: 42 };
        let s = cubic_lattice(&p).unwrap();
        let n = 27_000;
        assert_eq!(s.n_particles(), n);
        // Centred: the mean position is 0 to rounding (symmetric grid).
        let mean_x: f64 = s.pos_m.iter().map(|q| q[0]).sum::<f64>() / n as f64;
        assert!(mean_x.abs() < 1e-15);
        assert!((s.pos_m[1][2] - s.pos_m[0][2] - 0.8e-3).abs() < 1e-15);
        // D1 count ~ Binomial(27000, ½): σ = √(n/4) ≈ 82; a 4σ band fails with p ≈ 6e-5.
        let n1 = s.radius_m.iter().filter(|&&r| r == 0.25e-3).count();
        let n2 = s.radius_m.iter().filter(|&&r| r == 0.25e-3 * 0.95).count();
        assert_eq!(n1 + n2, n);
        let sigma = (n as f64 * 0.25).sqrt();
        assert!((n1 as f64 - 0.5 * n as f64).abs() < 4.0 * sigma, "n1 = {n1}");
        assert_eq!(cubic_lattice(&p).unwrap(), s, "same seed, same lattice");
        let q = LatticeParams { seed: 43, ..p.clone() };
        assert_ne!(cubic_lattice(&q).unwrap().radius_m, s.radius_m);
    }

    #[test]
    fn paper_spacing_gives_eight_times_the_sphere_volume() {
        // Cell volume a³ over the volume of a D1 sphere is 8 by construction (model.md §7 step 2).
        let p = LatticeParams::paper(0);
        let ratio = p.spacing_m.powi(3) / (std::f64::consts::PI / 6.0 * p.d1_m.powi(3));
        assert!((ratio - 8.0).abs() < 1e-12);
    }

    #[test]
    fn bad_parameters_name_the_field() {
        let good = LatticeParams { n_per_side: 3, d1_m: 1e-3, d2_over_d1: 0.95, spacing_m: 1e-3, seed: 0 };
        for (bad, field) in [
            (LatticeParams { n_per_side: 0, ..good.clone() }, "n_per_side"),
            (LatticeParams { d1_m: f64::NAN, ..good.clone() }, "d1_m"),
            (LatticeParams { d2_over_d1: 1.2, ..good.clone() }, "d2_over_d1"),
            (LatticeParams { spacing_m: 0.9e-3, ..good.clone() }, "spacing_m"),
        ] {
            let e = cubic_lattice(&bad).unwrap_err().to_string();
            assert!(e.starts_with(&format!("invalid {field}:")), "{e}");
        }
    }

    /// A 10³ lattice with beams along the lattice edges, trimmed to a sphere. The kept set is
    /// checked against a direct count, every kept beam against the original ends.
    #[test]
    fn trim_sphere_and_box_reindex_beams() {
        let n = 10;
        let a = 1e-3;
        let mut s =
            cubic_lattice(&LatticeParams { n_per_side: n, d1_m: a, d2_over_d1: 0.95, spacing_m: a, seed: 1 }).unwrap();
        let id = |i: usize, j: usize, k: usize| (i * n * n + j * n + k) as u32;
        for i in 0..n {
            for j in 0..n {
                for k in 0..n - 1 {
                    s.beams.push([id(i, j, k), id(i, j, k + 1)]);
                    s.beams.push([id(i, k, j), id(i, k + 1, j)]);
                    s.beams.push([id(k, i, j), id(k + 1, i, j)]);
                }
            }
        }
        s.strain_threshold = Some((0..s.n_beams()).map(|b| 1.0 + b as f64).collect());
        s.bending_threshold_rad = None;
        let region = TrimRegion::Sphere { centre_m: [0.0; 3], diameter_m: 6e-3 };
        let (t, kept) = trim(&s, &region, Containment::Centre).unwrap();
        let expect = s.pos_m.iter().filter(|p| p.iter().map(|c| c * c).sum::<f64>().sqrt() <= 3e-3).count();
        assert_eq!(t.n_particles(), expect);
        assert_eq!(kept.len(), expect);
        t.validate().unwrap();
        let expect_beams = s.beams.iter().filter(|[i, j]| kept.contains(i) && kept.contains(j)).count();
        assert_eq!(t.n_beams(), expect_beams);
        let eps = t.strain_threshold.as_ref().unwrap();
        for (b, &[i, j]) in t.beams.iter().enumerate() {
            let (oi, oj) = (kept[i as usize], kept[j as usize]);
            let ob = s.beams.iter().position(|&e| e == [oi, oj]).unwrap();
            assert_eq!(eps[b], s.strain_threshold.as_ref().unwrap()[ob]);
            assert_eq!(t.pos_m[i as usize], s.pos_m[oi as usize]);
        }
        assert!(t.bending_threshold_rad.is_none());
        // Whole-sphere containment keeps a subset of centre containment.
        let (w, _) = trim(&s, &region, Containment::Whole).unwrap();
        assert!(w.n_particles() < t.n_particles());
        // A bar-shaped box, 5.5×3.5×3.5 spacings (no site on a face, so rounding cannot decide) (the 2:1:1 shape of the 16×8×8 mm calibration bar is
        // just another size).
        let bx = TrimRegion::Box { centre_m: [0.0; 3], size_m: [5.5e-3, 3.5e-3, 3.5e-3] };
        let (b, _) = trim(&s, &bx, Containment::Centre).unwrap();
        // Sites are at (k − 4.5)·a: |x| ≤ 2.5a keeps k−4.5 ∈ {±0.5, ±1.5, ±2.5} (6 sites), |y|,|z| ≤ 1.5a keep 4.
        assert_eq!(b.n_particles(), 6 * 4 * 4);
        assert!(trim(&s, &TrimRegion::Sphere { centre_m: [0.0; 3], diameter_m: -1.0 }, Containment::Centre).is_err());
    }
}
