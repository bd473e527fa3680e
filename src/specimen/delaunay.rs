//! 3D Delaunay triangulation of particle centres with Qhull (model.md §7 step 4: beams on all
//! edges of the Delaunay triangulation, as in [C08]).
//!
//! Degeneracy. Lattice and cospherical inputs have Delaunay regions with more than four
//! cospherical vertices, for which Qhull either merges facets (non-simplicial output) or, with
//! 'Qt', triangulates them into possibly zero-volume tetrahedra. Jittering the *positions* does
//! not cure this: on a lattice the jittered hull edges and faces carry needle and sliver
//! tetrahedra whose volume (~jitter²·L) is below the rounding error of their orientation test,
//! and the hull itself changes. Instead we perturb only the *lifted* coordinate (the paraboloid
//! height |x|²) by a tiny seeded amount, uniform in ±`lift_jitter` (in coordinates scaled to
//! [−1, 1]). That is a regular (weighted Delaunay) triangulation with tiny random weights: it
//! refines the exact Delaunay subdivision, splitting each cospherical region into tetrahedra of
//! its own vertices, so every tetrahedron has a genuine, positive volume in the *unchanged*
//! input coordinates, the hull is exactly the input hull, and four coplanar points can never form
//! a tetrahedron (their lifted images span a vertical 3-flat, never a lower facet). Points are not
//! hidden, since a weight of 1e-10 is far below any squared spacing. The perturbation starts at
//! 1e-10 and grows ×10 up to 1e-7 if Qhull's output fails a check (a point missing, a
//! non-simplicial or numerically flat tetrahedron); failing at the largest value is an error,
//! never a silently shortened result. For a random packing no region is near-cospherical and
//! the perturbation changes nothing.
//!
//! Hull edges. Like any Delaunay triangulation of a finite set, the one of a packed agglomerate
//! has long, flat tetrahedra along its surface. model.md §7 builds a larger packing, bonds it and
//! then trims it to the sphere (step 7), which removes them.
//!
//! The lifting to the paraboloid is done here, isotropically (one scale for all three axes):
//! `qhull::Qh::new_delaunay` scales each axis by its own half-width before lifting, which gives
//! the Delaunay triangulation of an anisotropically stretched point set when the extents differ
//! (e.g. the 16×8×8 mm calibration bar).

use super::SpecimenError;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Perturbations of the lifted coordinate tried in turn (coordinates scaled to [−1, 1]).
const LIFT_JITTER_LEVELS: [f64; 4] = [1e-10, 1e-9, 1e-8, 1e-7];

/// Output of [`delaunay`].
#[derive(Clone, Debug, PartialEq)]
pub struct Triangulation {
    /// Tetrahedra as particle-index quads, each positively oriented in the input coordinates:
    /// (b−a)·((c−a)×(d−a)) > 0.
    pub tetrahedra: Vec<[u32; 4]>,
    /// Unique edges (i < j), sorted lexicographically: the beam candidates.
    pub edges: Vec<[u32; 2]>,
    /// The perturbation of the lifted coordinate that was used (dimensionless, module doc).
    pub lift_jitter: f64,
}

/// Signed volume of the tetrahedron (a, b, c, d) \[m³]; positive for positive orientation.
pub fn tetra_volume_m3(a: &[f64; 3], b: &[f64; 3], c: &[f64; 3], d: &[f64; 3]) -> f64 {
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    let w = [d[0] - a[0], d[1] - a[1], d[2] - a[2]];
    (u[0] * (v[1] * w[2] - v[2] * w[1]) - u[1] * (v[0] * w[2] - v[2] * w[0]) + u[2] * (v[0] * w[1] - v[1] * w[0])) / 6.0
}

/// A rounding-error bound for [`tetra_volume_m3`]: a tetrahedron whose |volume| is below it has
/// no reliable orientation. The determinant of three vectors is computed with about a dozen
/// roundings, each at most ε·|u||v||w|; 64ε leaves a wide margin.
fn volume_noise_m3(a: &[f64; 3], b: &[f64; 3], c: &[f64; 3], d: &[f64; 3]) -> f64 {
    let n = |p: &[f64; 3]| ((p[0] - a[0]).powi(2) + (p[1] - a[1]).powi(2) + (p[2] - a[2]).powi(2)).sqrt();
    64.0 * f64::EPSILON * n(b) * n(c) * n(d) / 6.0
}

fn bounding_box(points: &[[f64; 3]]) -> ([f64; 3], [f64; 3]) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in points {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    (lo, hi)
}

// `!(a > b)` on purpose: a NaN extent fails the check too.
#[allow(clippy::neg_cmp_op_on_partial_ord)]
fn check_input(points_m: &[[f64; 3]]) -> Result<([f64; 3], f64), SpecimenError> {
    if points_m.len() < 5 {
        // Qhull's 4D lifted hull needs five points for an initial simplex.
        return Err(SpecimenError::invalid("points_m", format!("{} points", points_m.len()), "at least 5 points"));
    }
    if points_m.len() > u32::MAX as usize {
        return Err(SpecimenError::invalid("points_m", format!("{} points", points_m.len()), "at most u32::MAX"));
    }
    if let Some((k, p)) = points_m.iter().enumerate().find(|(_, p)| !p.iter().all(|c| c.is_finite())) {
        return Err(SpecimenError::invalid("points_m", format!("points_m[{k}] = {p:?}"), "finite coordinates"));
    }
    let (lo, hi) = bounding_box(points_m);
    let ext = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
    let extent = ext[0].max(ext[1]).max(ext[2]);
    let thin = ext[0].min(ext[1]).min(ext[2]);
    // A planar set would be triangulated into slivers of jitter thickness: refuse it.
    if !(thin > 1e-6 * extent) {
        return Err(SpecimenError::invalid(
            "points_m",
            format!("bounding box {ext:?} m"),
            "a three-dimensional point set (smallest extent > 1e-6 of the largest)",
        ));
    }
    let centre = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.5 * (lo[2] + hi[2])];
    Ok((centre, extent))
}

/// Delaunay triangulation of `points_m` (particle centres, \[m]). `seed` fixes the perturbation
/// of degenerate (cospherical) configurations, so the result is a pure function of (points, seed).
pub fn delaunay(points_m: &[[f64; 3]], seed: u64) -> Result<Triangulation, SpecimenError> {
    let (centre, extent) = check_input(points_m)?;
    let mut last_problem = String::new();
    for (level, &lift_jitter) in LIFT_JITTER_LEVELS.iter().enumerate() {
        // A fresh stream per level, so a given level's perturbation does not depend on earlier tries.
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ (level as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let dh: Vec<f64> = (0..points_m.len()).map(|_| lift_jitter * (2.0 * rng.random::<f64>() - 1.0)).collect();
        match triangulate_once(points_m, &dh, centre, extent) {
            Ok(tetrahedra) => {
                let edges = edges_of(&tetrahedra);
                return Ok(Triangulation { tetrahedra, edges, lift_jitter });
            }
            Err(problem) => last_problem = problem,
        }
    }
    Err(SpecimenError::Delaunay(format!(
        "no valid triangulation up to a lift perturbation of {:e}: {last_problem}",
        LIFT_JITTER_LEVELS[LIFT_JITTER_LEVELS.len() - 1]
    )))
}

/// One Qhull run on points assumed in general position. Returns a description of the first
/// problem found, so that the caller can retry with more jitter.
fn triangulate_once(points: &[[f64; 3]], dh: &[f64], centre: [f64; 3], extent: f64) -> Result<Vec<[u32; 4]>, String> {
    // Lift to the paraboloid in coordinates centred and scaled to O(1), one scale for all axes
    // (module doc), which keeps Qhull's roundoff estimates meaningful.
    let s = 2.0 / extent;
    let mut coords = Vec::with_capacity(points.len() * 4);
    for (p, h) in points.iter().zip(dh) {
        let q = [(p[0] - centre[0]) * s, (p[1] - centre[1]) * s, (p[2] - centre[2]) * s];
        coords.extend_from_slice(&q);
        coords.push(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + h);
    }
    // 'd' (Delaunay: keep the lower hull), 'Qbb' (scale the lifted coordinate), 'Qt' (triangulate
    // merged facets; lower facets are simplicial after the perturbation, and the checks below
    // catch any flat simplex 'Qt' could still make; merged vertical facets are upper facets).
    let qh = qhull::Qh::builder()
        .delaunay(true)
        .scale_last(true)
        .triangulate(true)
        .build_managed(4, coords)
        .map_err(|e| format!("qhull: {e}"))?;
    let mut tets = Vec::new();
    let mut seen = vec![false; points.len()];
    for f in qh.facets() {
        if f.upper_delaunay() {
            continue;
        }
        let verts = f.vertices().ok_or("a lower facet without vertices")?;
        let idx: Vec<usize> = verts
            .iter()
            .map(|v| v.index(&qh).ok_or("a vertex that is not an input point"))
            .collect::<Result<_, _>>()?;
        if !f.simplicial() || idx.len() != 4 {
            return Err(format!("a non-simplicial Delaunay region with {} vertices", idx.len()));
        }
        let mut t = [idx[0] as u32, idx[1] as u32, idx[2] as u32, idx[3] as u32];
        let [a, b, c, d] = t.map(|k| &points[k as usize]);
        let v = tetra_volume_m3(a, b, c, d);
        if v.abs() <= volume_noise_m3(a, b, c, d) {
            return Err(format!("a numerically flat tetrahedron {t:?} (volume {v:e} m³)"));
        }
        if v < 0.0 {
            t.swap(2, 3);
        }
        for &k in &t {
            seen[k as usize] = true;
        }
        tets.push(t);
    }
    if let Some(k) = seen.iter().position(|s| !s) {
        return Err(format!("point {k} is in no tetrahedron (duplicate or coincident point?)"));
    }
    // Qhull's facet order is deterministic for identical input; sorting makes the output
    // independent of it anyway (vertex order inside a quad is kept, it carries the orientation).
    tets.sort_unstable();
    Ok(tets)
}

/// The six edges of every tetrahedron, as unique sorted (i < j) pairs.
pub fn edges_of(tetrahedra: &[[u32; 4]]) -> Vec<[u32; 2]> {
    let mut e = Vec::with_capacity(tetrahedra.len() * 6);
    for t in tetrahedra {
        for (p, q) in [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)] {
            let (a, b) = (t[p].min(t[q]), t[p].max(t[q]));
            e.push([a, b]);
        }
    }
    e.sort_unstable();
    e.dedup();
    e
}

/// Volume of the convex hull of `points_m` \[m³], from Qhull's triangulated 3D hull ('Qt'): the sum
/// of the cones from an interior point (the centroid) over the hull triangles. An independent
/// check of the Delaunay volumes (a different Qhull computation, in 3D, on unjittered input).
pub fn convex_hull_volume_m3(points_m: &[[f64; 3]]) -> Result<f64, SpecimenError> {
    check_input(points_m)?;
    let n = points_m.len() as f64;
    let c = points_m.iter().fold([0.0; 3], |acc, p| [acc[0] + p[0] / n, acc[1] + p[1] / n, acc[2] + p[2] / n]);
    let qh = qhull::Qh::builder()
        .triangulate(true)
        .build_from_iter(points_m.iter().copied())
        .map_err(|e| SpecimenError::Delaunay(format!("qhull convex hull: {e}")))?;
    let mut vol = 0.0;
    for f in qh.facets() {
        let verts = f.vertices().ok_or_else(|| SpecimenError::Delaunay("hull facet without vertices".into()))?;
        let idx: Vec<usize> = verts
            .iter()
            .map(|v| v.index(&qh).ok_or_else(|| SpecimenError::Delaunay("hull vertex not an input point".into())))
            .collect::<Result<_, _>>()?;
        if idx.len() != 3 {
            return Err(SpecimenError::Delaunay(format!("hull facet with {} vertices after 'Qt'", idx.len())));
        }
        vol += tetra_volume_m3(&c, &points_m[idx[0]], &points_m[idx[1]], &points_m[idx[2]]).abs();
    }
    Ok(vol)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lattice(n: usize, a: f64) -> Vec<[f64; 3]> {
        let mut p = Vec::new();
        for i in 0..n {
            for j in 0..n {
                for k in 0..n {
                    p.push([i as f64 * a, j as f64 * a, k as f64 * a]);
                }
            }
        }
        p
    }

    fn volumes(t: &Triangulation, pts: &[[f64; 3]]) -> Vec<f64> {
        t.tetrahedra
            .iter()
            .map(|q| {
                let [a, b, c, d] = q.map(|k| &pts[k as usize]);
                tetra_volume_m3(a, b, c, d)
            })
            .collect()
    }

    /// Cubic lattice, the worst case for cosphericity (8 cospherical points per cell). The
    /// volumes are those of the unchanged input, so their sum is the cube volume up to rounding
    /// (~1e-16 per tetrahedron, ~1e-13 relative in all); 1e-9 is the required bound.
    #[test]
    fn lattice_tetrahedra_fill_the_cube() {
        let (n, a) = (8, 0.5e-3);
        let pts = lattice(n, a);
        let t = delaunay(&pts, 7).unwrap();
        let exact = ((n - 1) as f64 * a).powi(3);
        let v = volumes(&t, &pts);
        assert!(v.iter().all(|&x| x > 0.0), "min volume {:e}", v.iter().cloned().fold(f64::INFINITY, f64::min));
        let sum: f64 = v.iter().sum();
        assert!((sum - exact).abs() <= 1e-9 * exact, "sum {sum:e} vs {exact:e}");
        // Each cell is triangulated on its own 8 corners (the perturbation refines the Delaunay
        // subdivision into cubes), with 5 or 6 tetrahedra: volumes a³/6 (corner or Kuhn
        // tetrahedra) or a³/3 (the central one of a 5-split).
        let cells = (n - 1).pow(3);
        assert!(t.tetrahedra.len() >= 5 * cells && t.tetrahedra.len() <= 6 * cells);
        let a3 = a * a * a;
        assert!(v.iter().all(|&x| (x - a3 / 6.0).abs() < 1e-12 * a3 || (x - a3 / 3.0).abs() < 1e-12 * a3));
        // Edges: the 3n²(n−1) lattice edges must all be present (they are Delaunay edges of the
        // lattice whatever the tie-breaking); beyond them only face/body diagonals of one cell.
        let axis_edges = 3 * n * n * (n - 1);
        let e2: std::collections::HashSet<_> = t.edges.iter().copied().collect();
        let idx = |i: usize, j: usize, k: usize| (i * n * n + j * n + k) as u32;
        let mut missing = 0;
        for i in 0..n {
            for j in 0..n {
                for k in 0..n - 1 {
                    for (p, q) in [
                        (idx(i, j, k), idx(i, j, k + 1)),
                        (idx(i, k, j), idx(i, k + 1, j)),
                        (idx(k, i, j), idx(k + 1, i, j)),
                    ] {
                        if !e2.contains(&[p.min(q), p.max(q)]) {
                            missing += 1;
                        }
                    }
                }
            }
        }
        assert_eq!(missing, 0, "of {axis_edges} lattice edges");
        for &[i, j] in &t.edges {
            assert!(i < j);
            let d2: f64 = (0..3).map(|c| (pts[i as usize][c] - pts[j as usize][c]).powi(2)).sum();
            assert!(d2 <= 3.0 * a * a * (1.0 + 1e-9), "edge longer than a body diagonal");
        }
        assert!(t.edges.windows(2).all(|w| w[0] < w[1]));
    }

    /// Points on a sphere (Fibonacci spiral, all cospherical) plus the centre. The hull volume is
    /// computed independently by Qhull's 3D convex hull of the unjittered points.
    #[test]
    fn sphere_surface_plus_centre_fills_the_hull() {
        let m = 300;
        let r = 8e-3;
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        let mut pts: Vec<[f64; 3]> = (0..m)
            .map(|k| {
                let z = 1.0 - 2.0 * (k as f64 + 0.5) / m as f64;
                let rho = (1.0 - z * z).sqrt();
                let phi = golden * k as f64;
                [r * rho * phi.cos(), r * rho * phi.sin(), r * z]
            })
            .collect();
        pts.push([0.0; 3]);
        let t = delaunay(&pts, 11).unwrap();
        let v = volumes(&t, &pts);
        assert!(v.iter().all(|&x| x > 0.0));
        let hull = convex_hull_volume_m3(&pts).unwrap();
        let sum: f64 = v.iter().sum();
        assert!((sum - hull).abs() <= 1e-9 * hull, "sum {sum:e} vs hull {hull:e}");
        // Sanity of the independent hull volume: inscribed polyhedron, a little under 4/3πr³
        // (for 300 well-spread points the deficit is about 1%).
        let ball = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
        assert!(hull < ball && hull > 0.97 * ball);
        // Every tetrahedron must touch the centre (index m): the hull triangles coned to it.
        assert!(t.tetrahedra.iter().all(|q| q.contains(&(m as u32))));
    }

    #[test]
    fn same_seed_same_result_and_bad_input_is_an_error() {
        let pts = lattice(4, 1.0);
        assert_eq!(delaunay(&pts, 3).unwrap(), delaunay(&pts, 3).unwrap());
        assert!(delaunay(&pts[..4], 3).is_err());
        let mut nan = pts.clone();
        nan[5][1] = f64::NAN;
        let e = delaunay(&nan, 3).unwrap_err().to_string();
        assert!(e.contains("points_m[5]"), "{e}");
        let flat: Vec<[f64; 3]> = (0..25).map(|k| [(k % 5) as f64, (k / 5) as f64, 0.0]).collect();
        assert!(delaunay(&flat, 3).is_err());
        let mut dup = pts.clone();
        dup.push(pts[10]);
        // A coincident pair cannot both be Delaunay vertices without a degenerate tet at small
        // jitter; whatever happens must be a clean Ok with every point used, or an Err.
        if let Ok(t) = delaunay(&dup, 3) {
            assert!(t.tetrahedra.iter().any(|q| q.contains(&(dup.len() as u32 - 1))));
        }
    }

    /// Poisson points: the mean Delaunay degree of an interior vertex is 2 + 48π²/35 = 15.535
    /// (Miles 1970). 8000 uniform points in a unit cube; vertices more than 0.2 from every face
    /// (0.6³·8000 ≈ 1700, beyond the reach of hull effects at spacing ≈ 0.05) have degree sd ≈ 3.4,
    /// so the mean's se ≈ 0.08; 0.4 allows for 5 se.
    #[test]
    fn poisson_points_have_the_miles_mean_degree() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        let pts: Vec<[f64; 3]> = (0..8000).map(|_| [rng.random(), rng.random(), rng.random()]).collect();
        let t = delaunay(&pts, 0).unwrap();
        assert_eq!(t.lift_jitter, 1e-10, "random input needs no escalation");
        let mut deg = vec![0usize; pts.len()];
        for &[i, j] in &t.edges {
            deg[i as usize] += 1;
            deg[j as usize] += 1;
        }
        let inner: Vec<usize> = (0..pts.len()).filter(|&k| pts[k].iter().all(|&c| c > 0.2 && c < 0.8)).collect();
        let mean = inner.iter().map(|&k| deg[k] as f64).sum::<f64>() / inner.len() as f64;
        let miles = 2.0 + 48.0 * std::f64::consts::PI.powi(2) / 35.0;
        assert!((mean - miles).abs() < 0.4, "mean degree {mean} vs {miles} over {} vertices", inner.len());
        let hull = convex_hull_volume_m3(&pts).unwrap();
        let sum: f64 = volumes(&t, &pts).iter().sum();
        assert!((sum - hull).abs() <= 1e-9 * hull);
    }
}
