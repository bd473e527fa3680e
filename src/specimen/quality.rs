//! Quality report of a specimen: the checks of model.md §5 (counts, coordination, solid fraction)
//! and §7 step 8 (no crystallisation, no radial alignment). The caller saves it as JSON.

use super::stats::chi2_sf;
use super::{Specimen, SpecimenError};

/// Outer shape of the specimen, which defines "the surface" for the bulk coordination and the
/// size of the solid-fraction probe.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Shape {
    /// Surface = the sphere about [`Specimen::centre_m`] of radius max(|x − c| + r).
    Sphere,
    /// Surface = the faces of the axis-aligned bounding box of the spheres.
    Box,
}

/// Parameters of [`quality_report`].
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct QualityParams {
    /// Large diameter D1 \[m]: the length unit of the report, and the surface-layer depth.
    pub d1_m: f64,
    /// Small diameter D2 \[m] (0.95·D1 in model.md §1).
    pub d2_m: f64,
    pub shape: Shape,
    /// Bins of the beam-length histogram, spread over [min, max].
    pub length_bins: usize,
    /// Orientation bins in cos θ ∈ [0, 1] and in φ ∈ [0, 2π) (equal-area cells on the hemisphere).
    pub cos_theta_bins: usize,
    pub phi_bins: usize,
}

impl QualityParams {
    /// D1 = 0.5 mm (model.md §5) and 5 × 10 orientation cells, which keeps ≥ 5 expected counts per
    /// cell (the usual χ² validity rule) down to 250 beams.
    pub fn paper(shape: Shape) -> Self {
        Self { d1_m: 0.5e-3, d2_m: 0.95 * 0.5e-3, shape, length_bins: 20, cos_theta_bins: 5, phi_bins: 10 }
    }
}

/// A histogram with explicit bin edges (len = counts.len() + 1).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Histogram {
    pub edges: Vec<f64>,
    pub counts: Vec<u64>,
}

/// The report (all lengths in units of D1 where the name says `_d1`).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct QualityReport {
    pub n_particles: usize,
    pub n_beams: usize,
    /// Particles whose radius is nearer D1/2 than D2/2, and the rest.
    pub fraction_d1: f64,
    pub fraction_d2: f64,
    /// `coordination_histogram[z]` = number of particles with z beams.
    pub coordination_histogram: Vec<u64>,
    /// 2·N_b/N_p (12.35 in [C08], model.md §5).
    pub mean_coordination: f64,
    /// Mean coordination of particles more than one D1 from the surface (`Shape`), and how many
    /// particles that is.
    pub bulk_mean_coordination: f64,
    pub n_bulk_particles: usize,
    /// Solid fraction in a probe sphere of radius 0.8·R_in about the centre (R_in = the sphere
    /// radius, or the smallest half-side of the box): Σ V(sphere ∩ probe) / V(probe), with the
    /// exact lens volume for spheres cut by the probe boundary (0.65 in [C08]).
    pub solid_fraction: f64,
    pub probe_radius_m: f64,
    pub beam_length_min_d1: f64,
    pub beam_length_mean_d1: f64,
    pub beam_length_max_d1: f64,
    pub beam_length_histogram_d1: Histogram,
    /// χ² of beam directions (folded to z ≥ 0, beams are undirected) against uniform on the
    /// sphere in `cos_theta_bins × phi_bins` equal-area cells, its degrees of freedom (cells − 1)
    /// and p-value. A small p-value means anisotropy, e.g. crystallisation (model.md §7 step 8).
    pub orientation_chi2: f64,
    pub orientation_dof: usize,
    pub orientation_p_value: f64,
    /// ⟨|cos ∠(beam axis, radial direction at the beam midpoint)|⟩; isotropic value ½ with
    /// standard error √(1/12)/√N (|cos| is uniform on [0, 1] for isotropic axes).
    pub radial_alignment: f64,
    pub radial_alignment_isotropic: f64,
    pub radial_alignment_std_error: f64,
    /// The same over the beams whose midpoint lies more than one D1 from the surface (the trim
    /// removes more radial than tangential beams at the surface, so the whole-specimen value
    /// carries a surface bias the bulk value does not), and its standard error.
    pub radial_alignment_bulk: f64,
    pub radial_alignment_bulk_std_error: f64,
    /// ⟨|u_x|⟩, ⟨|u_y|⟩, ⟨|u_z|⟩ of the beam axes: ½ each for isotropy, standard error as for
    /// the radial alignment. Memory of the starting cubic lattice shows here.
    pub axis_alignment: [f64; 3],
    /// The χ² test restricted to the bulk beams (midpoint more than one D1 deep): the surface
    /// layer's tangential beams are isotropic only on average over the whole surface, which
    /// correlates them in patches and inflates χ² beyond its multinomial law.
    pub orientation_bulk_chi2: f64,
    pub orientation_bulk_p_value: f64,
    pub n_bulk_beams: usize,
    /// The χ² test on one beam per particle (the first beam, in file order, of which it is end
    /// i), so that no two directions share a particle: nearer the independent draws the χ² law
    /// assumes. docs/decisions.md ("Specimen packing") gives the measured inflation of the
    /// all-beam χ² of a finite packing.
    pub orientation_per_particle_chi2: f64,
    pub orientation_per_particle_p_value: f64,
    pub n_per_particle_beams: usize,
}

/// Volume of the intersection of a sphere of radius r with a ball of radius R whose centres are
/// d apart \[m³] (the lens formula; the whole small sphere when d ≤ R − r, none when d ≥ R + r).
pub fn sphere_ball_overlap_m3(r: f64, big_r: f64, d: f64) -> f64 {
    let pi = std::f64::consts::PI;
    if d >= r + big_r {
        return 0.0;
    }
    if d <= (big_r - r).abs() {
        let m = r.min(big_r);
        return 4.0 / 3.0 * pi * m * m * m;
    }
    // V = π (R + r − d)² (d² + 2dr − 3r² + 2dR + 6rR − 3R²) / (12 d).
    pi * (big_r + r - d).powi(2)
        * (d * d + 2.0 * d * r - 3.0 * r * r + 2.0 * d * big_r + 6.0 * r * big_r - 3.0 * big_r * big_r)
        / (12.0 * d)
}

/// Equal-area χ² test of undirected unit vectors against isotropy: returns (χ², dof, p).
/// Each direction is folded to z ≥ 0 (v and −v are the same beam), then binned by cos θ = z
/// (uniform on [0, 1] for isotropy) and φ (uniform on [0, 2π)).
pub fn orientation_chi2(directions: &[[f64; 3]], cos_bins: usize, phi_bins: usize) -> (f64, usize, f64) {
    let cells = cos_bins * phi_bins;
    let mut counts = vec![0u64; cells];
    for d in directions {
        let v = if d[2] < 0.0 { [-d[0], -d[1], -d[2]] } else { *d };
        let c = ((v[2] * cos_bins as f64) as usize).min(cos_bins - 1);
        let phi = v[1].atan2(v[0]).rem_euclid(std::f64::consts::TAU);
        let p = ((phi / std::f64::consts::TAU * phi_bins as f64) as usize).min(phi_bins - 1);
        counts[c * phi_bins + p] += 1;
    }
    let expected = directions.len() as f64 / cells as f64;
    let chi2: f64 = counts.iter().map(|&o| (o as f64 - expected).powi(2) / expected).sum();
    let dof = cells - 1;
    (chi2, dof, chi2_sf(chi2, dof as f64))
}

/// Computes the report. Errors on an invalid specimen or parameters, or on a specimen without
/// beams (no length or orientation statistics exist then).
pub fn quality_report(s: &Specimen, p: &QualityParams) -> Result<QualityReport, SpecimenError> {
    s.validate()?;
    if !(p.d1_m.is_finite() && p.d1_m > 0.0) {
        return Err(SpecimenError::invalid("d1_m", p.d1_m.to_string(), "finite and > 0"));
    }
    if !(p.d2_m.is_finite() && p.d2_m > 0.0 && p.d2_m <= p.d1_m) {
        return Err(SpecimenError::invalid("d2_m", p.d2_m.to_string(), format!("(0, d1_m = {}]", p.d1_m)));
    }
    for (name, v) in [("length_bins", p.length_bins), ("cos_theta_bins", p.cos_theta_bins), ("phi_bins", p.phi_bins)] {
        if !(1..=10_000).contains(&v) {
            return Err(SpecimenError::invalid(name, v.to_string(), "1..=10000"));
        }
    }
    if p.cos_theta_bins * p.phi_bins < 2 {
        return Err(SpecimenError::invalid("cos_theta_bins × phi_bins", "1".to_string(), "≥ 2 cells"));
    }
    let np = s.n_particles();
    let nb = s.n_beams();
    if nb == 0 {
        return Err(SpecimenError::invalid("beams", "0 beams".to_string(), "at least one beam"));
    }

    // Size classes by the nearer nominal radius.
    let (r1, r2) = (0.5 * p.d1_m, 0.5 * p.d2_m);
    let n1 = s.radius_m.iter().filter(|&&r| (r - r1).abs() <= (r - r2).abs()).count();

    // Coordination.
    let mut z = vec![0usize; np];
    for &[i, j] in &s.beams {
        z[i as usize] += 1;
        z[j as usize] += 1;
    }
    let zmax = z.iter().copied().max().unwrap_or(0);
    let mut coordination_histogram = vec![0u64; zmax + 1];
    for &k in &z {
        coordination_histogram[k] += 1;
    }

    // Surface distance per particle, for the bulk mean and the probe size.
    let c = s.centre_m();
    let dist = |q: &[f64; 3]| ((q[0] - c[0]).powi(2) + (q[1] - c[1]).powi(2) + (q[2] - c[2]).powi(2)).sqrt();
    let (depth, r_in, probe_centre): (Vec<f64>, f64, [f64; 3]) = match p.shape {
        Shape::Sphere => {
            let big_r = s.pos_m.iter().zip(&s.radius_m).map(|(q, r)| dist(q) + r).fold(0.0, f64::max);
            (s.pos_m.iter().map(|q| big_r - dist(q)).collect(), big_r, c)
        }
        Shape::Box => {
            let mut lo = [f64::INFINITY; 3];
            let mut hi = [f64::NEG_INFINITY; 3];
            for (q, r) in s.pos_m.iter().zip(&s.radius_m) {
                for a in 0..3 {
                    lo[a] = lo[a].min(q[a] - r);
                    hi[a] = hi[a].max(q[a] + r);
                }
            }
            let depth = s
                .pos_m
                .iter()
                .map(|q| (0..3).map(|a| (q[a] - lo[a]).min(hi[a] - q[a])).fold(f64::INFINITY, f64::min))
                .collect();
            let half = (0..3).map(|a| 0.5 * (hi[a] - lo[a])).fold(f64::INFINITY, f64::min);
            (depth, half, [0, 1, 2].map(|a| 0.5 * (lo[a] + hi[a])))
        }
    };
    let bulk: Vec<usize> = (0..np).filter(|&k| depth[k] > p.d1_m).collect();
    let bulk_mean_coordination =
        if bulk.is_empty() { f64::NAN } else { bulk.iter().map(|&k| z[k] as f64).sum::<f64>() / bulk.len() as f64 };

    // Solid fraction in the probe, exact for spheres cut by its boundary.
    let probe_r = 0.8 * r_in;
    let pd = |q: &[f64; 3]| {
        ((q[0] - probe_centre[0]).powi(2) + (q[1] - probe_centre[1]).powi(2) + (q[2] - probe_centre[2]).powi(2)).sqrt()
    };
    let solid: f64 = s.pos_m.iter().zip(&s.radius_m).map(|(q, &r)| sphere_ball_overlap_m3(r, probe_r, pd(q))).sum();
    let solid_fraction = solid / (4.0 / 3.0 * std::f64::consts::PI * probe_r.powi(3));

    // Beam lengths and directions.
    let mut lengths = Vec::with_capacity(nb);
    let mut dirs = Vec::with_capacity(nb);
    let mut radial_sum = 0.0;
    let mut radial_n = 0usize;
    let mut bulk_sum = 0.0;
    let mut bulk_n = 0usize;
    let mut axis_sum = [0.0; 3];
    let mut bulk_dirs = Vec::new();
    for &[i, j] in &s.beams {
        let (a, b) = (&s.pos_m[i as usize], &s.pos_m[j as usize]);
        let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        if l == 0.0 {
            return Err(SpecimenError::invalid("beams", format!("beam [{i}, {j}] of zero length"), "distinct centres"));
        }
        let u = d.map(|x| x / l);
        lengths.push(l / p.d1_m);
        dirs.push(u);
        let m = [0.5 * (a[0] + b[0]) - c[0], 0.5 * (a[1] + b[1]) - c[1], 0.5 * (a[2] + b[2]) - c[2]];
        let mr = (m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt();
        // A midpoint at the centre has no radial direction; 1e-9 D1 is far below any spacing.
        for a in 0..3 {
            axis_sum[a] += u[a].abs();
        }
        if mr > 1e-9 * p.d1_m {
            let cos = ((u[0] * m[0] + u[1] * m[1] + u[2] * m[2]) / mr).abs();
            radial_sum += cos;
            radial_n += 1;
            if 0.5 * (depth[i as usize] + depth[j as usize]) > p.d1_m {
                bulk_sum += cos;
                bulk_n += 1;
                bulk_dirs.push(u);
            }
        }
    }
    let lmin = lengths.iter().copied().fold(f64::INFINITY, f64::min);
    let lmax = lengths.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let lmean = lengths.iter().sum::<f64>() / nb as f64;
    let nbins = p.length_bins;
    let width = if lmax > lmin { (lmax - lmin) / nbins as f64 } else { 1.0 };
    let edges: Vec<f64> = (0..=nbins).map(|k| lmin + k as f64 * width).collect();
    let mut counts = vec![0u64; nbins];
    for &l in &lengths {
        counts[(((l - lmin) / width) as usize).min(nbins - 1)] += 1;
    }
    let (chi2, dof, pval) = orientation_chi2(&dirs, p.cos_theta_bins, p.phi_bins);
    let mut first = vec![usize::MAX; np];
    for (b, &[i, _]) in s.beams.iter().enumerate() {
        if first[i as usize] == usize::MAX {
            first[i as usize] = b;
        }
    }
    let per_particle: Vec<[f64; 3]> = first.iter().filter(|&&b| b != usize::MAX).map(|&b| dirs[b]).collect();
    let (pp_chi2, _, pp_pval) = orientation_chi2(&per_particle, p.cos_theta_bins, p.phi_bins);
    let (bulk_chi2, _, bulk_pval) = if bulk_dirs.is_empty() {
        (f64::NAN, dof, f64::NAN)
    } else {
        orientation_chi2(&bulk_dirs, p.cos_theta_bins, p.phi_bins)
    };

    Ok(QualityReport {
        n_particles: np,
        n_beams: nb,
        fraction_d1: n1 as f64 / np as f64,
        fraction_d2: (np - n1) as f64 / np as f64,
        coordination_histogram,
        mean_coordination: 2.0 * nb as f64 / np as f64,
        bulk_mean_coordination,
        n_bulk_particles: bulk.len(),
        solid_fraction,
        probe_radius_m: probe_r,
        beam_length_min_d1: lmin,
        beam_length_mean_d1: lmean,
        beam_length_max_d1: lmax,
        beam_length_histogram_d1: Histogram { edges, counts },
        orientation_chi2: chi2,
        orientation_dof: dof,
        orientation_p_value: pval,
        radial_alignment: if radial_n > 0 { radial_sum / radial_n as f64 } else { f64::NAN },
        radial_alignment_isotropic: 0.5,
        radial_alignment_std_error: (1.0f64 / 12.0).sqrt() / (radial_n.max(1) as f64).sqrt(),
        radial_alignment_bulk: if bulk_n > 0 { bulk_sum / bulk_n as f64 } else { f64::NAN },
        radial_alignment_bulk_std_error: (1.0f64 / 12.0).sqrt() / (bulk_n.max(1) as f64).sqrt(),
        axis_alignment: axis_sum.map(|x| x / nb as f64),
        orientation_bulk_chi2: bulk_chi2,
        orientation_bulk_p_value: bulk_pval,
        n_bulk_beams: bulk_dirs.len(),
        orientation_per_particle_chi2: pp_chi2,
        orientation_per_particle_p_value: pp_pval,
        n_per_particle_beams: per_particle.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::super::delaunay::delaunay;
    use super::super::lattice::{Containment, LatticeParams, TrimRegion, cubic_lattice, trim};
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn uniform_unit(rng: &mut ChaCha8Rng) -> [f64; 3] {
        // Archimedes: z uniform on [−1, 1] and φ uniform give a uniform point on the sphere.
        let z: f64 = 2.0 * rng.random::<f64>() - 1.0;
        let phi = std::f64::consts::TAU * rng.random::<f64>();
        let rho = (1.0 - z * z).sqrt();
        [rho * phi.cos(), rho * phi.sin(), z]
    }

    /// Uniform directions pass at 1 %. The p-value of a correct test is U(0, 1); over 20 seeds the
    /// count of p < 0.01 is Binomial(20, 0.01), so allowing at most 2 fails with probability 1e-3.
    /// Lattice directions (3 axes) give χ² ≈ N·cells, p = 0 to machine precision.
    #[test]
    fn chi2_passes_uniform_and_fails_lattice() {
        let mut low = 0;
        for seed in 0..20 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let dirs: Vec<[f64; 3]> = (0..5000).map(|_| uniform_unit(&mut rng)).collect();
            let (_, dof, p) = orientation_chi2(&dirs, 5, 10);
            assert_eq!(dof, 49);
            if p < 0.01 {
                low += 1;
            }
        }
        assert!(low <= 2, "{low} of 20 uniform samples rejected at 1 %");
        let axes: Vec<[f64; 3]> =
            (0..3000).map(|k| [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]][k % 3]).collect();
        let (chi2, _, p) = orientation_chi2(&axes, 5, 10);
        assert!(p < 1e-12 && chi2 > 3000.0, "chi2 {chi2}, p {p}");
    }

    #[test]
    fn lens_volume_limits() {
        let pi = std::f64::consts::PI;
        let (r, big_r) = (1.0, 3.0);
        assert_eq!(sphere_ball_overlap_m3(r, big_r, 4.0), 0.0);
        assert!((sphere_ball_overlap_m3(r, big_r, 1.5) - 4.0 / 3.0 * pi).abs() < 1e-14);
        // Continuity at both contact distances, and the half-space limit: a sphere centred on the
        // surface of a very large ball is half inside (up to O(r/R)).
        assert!((sphere_ball_overlap_m3(r, big_r, 2.0 + 1e-12) - 4.0 / 3.0 * pi).abs() < 1e-9);
        assert!(sphere_ball_overlap_m3(r, big_r, 4.0 - 1e-9) < 1e-15);
        let half = sphere_ball_overlap_m3(1.0, 1e6, 1e6) / (4.0 / 3.0 * pi);
        assert!((half - 0.5).abs() < 1e-5, "{half}");
    }

    /// A lattice specimen with Delaunay beams, trimmed to a sphere: every number of the report
    /// against its exact lattice value.
    #[test]
    fn report_of_a_lattice_sphere() {
        let a = 0.5e-3;
        let s0 =
            cubic_lattice(&LatticeParams { n_per_side: 16, d1_m: a, d2_over_d1: 0.95, spacing_m: a, seed: 3 }).unwrap();
        let t = delaunay(&s0.pos_m, 1).unwrap();
        let s1 = Specimen { beams: t.edges.clone(), ..s0 };
        let (s, _) =
            trim(&s1, &TrimRegion::Sphere { centre_m: [0.0; 3], diameter_m: 7e-3 }, Containment::Whole).unwrap();
        let r = quality_report(&s, &QualityParams::paper(Shape::Sphere)).unwrap();
        assert_eq!(r.n_particles, s.n_particles());
        assert!((r.fraction_d1 + r.fraction_d2 - 1.0).abs() < 1e-15);
        // Binomial 4σ on the D1 fraction.
        let sig = (0.25 / r.n_particles as f64).sqrt();
        assert!((r.fraction_d1 - 0.5).abs() < 4.0 * sig);
        assert!((r.mean_coordination - 2.0 * r.n_beams as f64 / r.n_particles as f64).abs() < 1e-12);
        // Beams are lattice edges (1), face diagonals (√2) or body diagonals (√3) of one cell,
        // and every cell edge is present, so the shortest is 1 D1 and the longest ≤ √3.
        assert!((r.beam_length_min_d1 - 1.0).abs() < 1e-12);
        assert!(r.beam_length_max_d1 <= 3f64.sqrt() + 1e-12);
        // A simple cubic bulk site has 6 edges plus the diagonals its cells chose: between 6 and
        // 6 + 12 + 8 = 26.
        assert!(r.bulk_mean_coordination >= 6.0 && r.bulk_mean_coordination <= 26.0);
        // Lattice beams are anisotropic.
        assert!(r.orientation_p_value < 1e-6);
        // Solid fraction of simple cubic packing of spheres of mean volume ½(1 + 0.95³)·πa³/6
        // per a³ cell: 0.5236·0.9287 = 0.4863; the probe (R ≈ 2.8 mm, ~190 cells) averages over
        // ~190 spheres, each D1 or D2 by a fair coin: relative sd ≈ (1 − 0.857)/(1 + 0.857)
        // /√190 ≈ 0.6 %; 4σ ≈ 2.3 %, plus ~1 % for the discreteness of the cut.
        let expect = std::f64::consts::PI / 6.0 * 0.5 * (1.0 + 0.95f64.powi(3));
        assert!((r.solid_fraction - expect).abs() < 0.035 * expect, "{} vs {expect}", r.solid_fraction);
        let json = serde_json::to_string(&r).unwrap();
        assert!(json.contains("\"orientation_p_value\""));
        assert_eq!(r.coordination_histogram.iter().sum::<u64>() as usize, r.n_particles);
    }

    /// Beams from a centre to points on a sphere are perfectly radial: alignment 1. Random
    /// uniform directions at independent random midpoints: ½ within 4 standard errors.
    #[test]
    fn radial_alignment_limits() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let params = QualityParams {
            d1_m: 1.0,
            d2_m: 0.95,
            shape: Shape::Sphere,
            length_bins: 4,
            cos_theta_bins: 2,
            phi_bins: 2,
        };
        // Star: particle 0 at the centre, others on a shell; the volume-weighted centre is the
        // origin up to the shell's imbalance, so use symmetric ± pairs.
        let mut pos = vec![[0.0; 3]];
        for _ in 0..200 {
            let u = uniform_unit(&mut rng);
            pos.push(u.map(|x| 10.0 * x));
            pos.push(u.map(|x| -10.0 * x));
        }
        let star = Specimen {
            radius_m: vec![0.5; pos.len()],
            beams: (1..pos.len() as u32).map(|k| [0, k]).collect(),
            pos_m: pos,
            ..Default::default()
        };
        assert!((quality_report(&star, &params).unwrap().radial_alignment - 1.0).abs() < 1e-12);
        // Random: pairs (c − u/2, c + u/2) with c uniform in a ball and u an independent uniform
        // direction, so the midpoint is c and its radial direction is independent of u.
        let mut pos = Vec::new();
        let mut beams = Vec::new();
        for k in 0..4000u32 {
            let c = uniform_unit(&mut rng).map(|x| x * 20.0 * rng.random::<f64>().cbrt());
            let u = uniform_unit(&mut rng);
            pos.push([c[0] - 0.5 * u[0], c[1] - 0.5 * u[1], c[2] - 0.5 * u[2]]);
            pos.push([c[0] + 0.5 * u[0], c[1] + 0.5 * u[1], c[2] + 0.5 * u[2]]);
            beams.push([2 * k, 2 * k + 1]);
        }
        let rand_s = Specimen { radius_m: vec![0.5; pos.len()], pos_m: pos, beams, ..Default::default() };
        let r = quality_report(&rand_s, &params).unwrap();
        assert!((r.radial_alignment - 0.5).abs() < 4.0 * r.radial_alignment_std_error, "{}", r.radial_alignment);
        assert!(quality_report(&Specimen { beams: vec![], ..rand_s.clone() }, &params).is_err());
        let bad = QualityParams { d2_m: 2.0, ..params };
        assert!(quality_report(&rand_s, &bad).unwrap_err().to_string().contains("d2_m"));
    }
}
