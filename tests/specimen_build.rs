//! The specimen recipe of model.md §7 on small balls (about 1200 particles, D = 6 mm, the
//! paper's D1 = 0.5 mm): determinism, bi-disperse fractions, beam lengths, bonding of the bulk,
//! the residual force after the reset and the isotropy of the beams.

use std::sync::OnceLock;

use sonofrag::specimen::quality::orientation_chi2;
use sonofrag::specimen::recipe::{Built, Recipe, RecipeShape, build};

/// The small ball with every other option at its default.
fn small_recipe() -> Recipe {
    Recipe { diameter_m: 6e-3, ..Recipe::default() }
}

/// One build shared by the tests of its properties (~10 s in the quick profile).
fn small() -> &'static Built {
    static BUILT: OnceLock<Built> = OnceLock::new();
    BUILT.get_or_init(|| build(&small_recipe(), 7, false).expect("the small ball builds"))
}

fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(f)
}

/// A seed fixes the specimen on 1 and on 2 threads; another seed gives another specimen. The
/// stages are shortened (the collapse is cut off early) so that three builds stay fast: every
/// stage still runs, which is what determinism is about.
#[test]
fn seed_fixes_the_specimen_on_one_and_two_threads() {
    let r = Recipe {
        diameter_m: 4e-3,
        collapse_max_steps: 3000,
        ramp_stages: 4,
        ramp_steps_per_stage: 25,
        gas_travel_over_spacing: 3.0,
        ..Recipe::default()
    };
    // An early cut-off leaves the agglomerate smaller than its rest size; the ball fits anyway.
    let one = in_pool(1, || build(&r, 11, false).unwrap());
    let two = in_pool(2, || build(&r, 11, false).unwrap());
    assert!(one.specimen.n_particles() > 300, "{} particles", one.specimen.n_particles());
    assert_eq!(one.specimen, two.specimen);
    assert_eq!(one.report.content_hash, two.report.content_hash);
    let other = in_pool(2, || build(&r, 12, false).unwrap());
    assert_ne!(other.report.content_hash, one.report.content_hash);
}

/// Each lattice site is D1 or D2 by a fair coin (model.md §7 step 1). The kept count of D1
/// spheres is then Binomial(N, ½) up to a possible size segregation in the collapse; 4σ fails
/// with probability 6e-5 for a fair coin.
#[test]
fn bidisperse_fractions_within_binomial_bounds() {
    let b = small();
    let (r1, r2) = (0.25e-3, 0.95 * 0.25e-3);
    let s = &b.specimen;
    let n = s.n_particles() as f64;
    assert!(s.radius_m.iter().all(|&r| r == r1 || r == r2), "only the two radii of model.md §1");
    let n1 = s.radius_m.iter().filter(|&&r| r == r1).count() as f64;
    let sigma = (0.25 * n).sqrt();
    assert!((n1 - 0.5 * n).abs() < 4.0 * sigma, "{n1} D1 spheres of {n}");
    assert!(n > 1000.0 && n < 3000.0, "{n} particles");
}

/// Stated cut-off: no beam longer than 2·D1, i.e. no beam bridges a gap wider than one particle.
/// The Delaunay graph of the agglomerate has long edges only across its hull; the margin between
/// agglomerate and ball (`agglomerate_margin_d1`) puts them in the trimmed shell. The default
/// pruning keeps an edge only if it is ≤ f·(r_i + r_j) at bonding (f = 1.37); the ramp then
/// relaxes the packing overlaps (≤ `max_overlap_over_d1`, ~1 % of D1), so a beam can lengthen by
/// about that much: the stated bound after the reset is f·(r_i + r_j) + 2·max overlap.
#[test]
fn no_beam_longer_than_the_cut_off() {
    let b = small();
    let s = &b.specimen;
    let d1 = 0.5e-3;
    let len = |&[i, j]: &[u32; 2]| {
        let (a, b) = (s.pos_m[i as usize], s.pos_m[j as usize]);
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    };
    let longest = s.beams.iter().map(len).fold(0.0, f64::max);
    assert!(longest <= 2.0 * d1, "longest beam {} D1", longest / d1);
    let f = b.report.recipe.max_beam_length_over_contact.expect("pruning on by default");
    let slack = 2.0 * b.report.gas_and_collapse.max_overlap_over_d1 * d1;
    assert!(slack < 0.05 * d1, "packing overlaps {slack} m");
    for e in &s.beams {
        let contact = s.radius_m[e[0] as usize] + s.radius_m[e[1] as usize];
        assert!(len(e) <= f * contact + slack, "beam {e:?}: {} of the contact distance", len(e) / contact);
    }
    // Pruning removed edges: without it the longest Delaunay edges of a dense packing reach
    // ≈ √2 D1 and beyond (diagonals of four-sphere rings).
    assert!(b.report.pruned_edges > 0);
}

/// Every particle more than one D1 inside the surface carries beams, and those more than 2·D1
/// inside (all of whose Delaunay neighbours, within 2·D1 by the cut-off, are kept) carry at least
/// four: an interior vertex of a 3D triangulation lies inside the hull of its neighbours.
#[test]
fn no_bulk_particle_without_beams() {
    let s = &small().specimen;
    let d1 = 0.5e-3;
    let mut z = vec![0usize; s.n_particles()];
    for &[i, j] in &s.beams {
        z[i as usize] += 1;
        z[j as usize] += 1;
    }
    let c = s.centre_m();
    let dist = |p: &[f64; 3]| ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt();
    let big_r = s.pos_m.iter().zip(&s.radius_m).map(|(p, r)| dist(p) + r).fold(0.0, f64::max);
    let mut bulk = 0;
    for (k, p) in s.pos_m.iter().enumerate() {
        let depth = big_r - dist(p);
        if depth > d1 {
            bulk += 1;
            assert!(z[k] >= 1, "bulk particle {k} at depth {depth} m has no beam");
        }
        if depth > 2.0 * d1 {
            assert!(z[k] >= 4, "particle {k} at depth {depth} m has {} beams", z[k]);
        }
    }
    assert!(bulk > s.n_particles() / 2, "{bulk} bulk particles");
}

/// After the reset (model.md §7 step 6) the beams are unstressed by construction and bonded
/// spheres do not touch (model.md §11.7 default), so only an overlapping *unbonded* pair could
/// push. Tolerance 1e-9 of E_b·A·ε0: the rest length is the centre distance to one rounding, so
/// the beam forces are ~1e-16·E_b·A; any unbonded overlap of the packing (~1e-3·D1) would give
/// ≳ 1e-3 of the scale.
#[test]
fn residual_force_vanishes_after_the_reset() {
    let r = &small().report.residual_force;
    assert_eq!(r.unbonded_touching_pairs, 0);
    assert!(r.max_relative < 1e-9, "max residual {} of E_b·A·ε0", r.max_relative);
    assert!(r.scale_n > 1.0, "scale {} N", r.scale_n);
}

/// Beam orientations against uniform on the sphere, at the 1 % level (model.md §7 step 8: no
/// crystallisation). The χ² law assumes independent directions; beams that share a particle, or
/// neighbouring particles, are correlated (docs/decisions.md, "Specimen packing"), so the test is
/// on one beam per particle (≈ 1200 directions, 24 per cell). The radial alignment of the bulk
/// beams and the alignment with each lattice axis are ½ for isotropy, tested at 4 standard errors.
#[test]
fn beam_orientations_are_isotropic() {
    let q = &small().report.quality;
    assert!(q.n_per_particle_beams > 1000);
    assert!(
        q.orientation_per_particle_p_value > 0.01,
        "χ² {} p {}",
        q.orientation_per_particle_chi2,
        q.orientation_per_particle_p_value
    );
    let se = q.radial_alignment_bulk_std_error;
    assert!((q.radial_alignment_bulk - 0.5).abs() < 4.0 * se, "{} ± {se}", q.radial_alignment_bulk);
    let se_axis = (1.0f64 / 12.0).sqrt() / (q.n_beams as f64).sqrt();
    for a in q.axis_alignment {
        assert!((a - 0.5).abs() < 4.0 * se_axis, "axis alignment {a} ± {se_axis}");
    }
    // The statistic itself rejects the starting lattice: its 3 axis directions give p ≈ 0.
    let axes: Vec<[f64; 3]> = (0..1200).map(|k| [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]][k % 3]).collect();
    assert!(orientation_chi2(&axes, 5, 10).2 < 1e-12);
}

/// Solid fraction of the small ball near the paper's 0.65 (model.md §7 step 6): ±0.03, for the
/// probe of ~450 spheres and the packing contacts' residual overlaps (~0.5 % of D1, +1.5 % in
/// volume). Mean coordination: the paper's 12.35 is for the 16 mm ball; the 6 mm ball has ~40 %
/// of its particles within one D1 of the surface (vs ~18 %), each missing about half its beams,
/// which lowers the mean by ≈ 1: the band is 12.35 − 2 to 12.35 + 0.5.
#[test]
fn coordination_and_solid_fraction_near_the_paper() {
    let q = &small().report.quality;
    assert!(q.mean_coordination > 10.35 && q.mean_coordination < 12.85, "{}", q.mean_coordination);
    assert!(q.bulk_mean_coordination > q.mean_coordination);
    assert!((q.solid_fraction - 0.65).abs() < 0.03, "{}", q.solid_fraction);
}

/// Recipe files: unknown fields and out-of-range values are errors naming the field; the lattice
/// size follows the shape (27 000 sites for the paper's ball as in [C08], more for the bar whose
/// half-diagonal is 9.8 mm).
#[test]
fn recipe_errors_and_lattice_sizing() {
    assert!(toml::from_str::<Recipe>("gas_speed = 3.0").unwrap_err().to_string().contains("gas_speed"));
    let bad = Recipe { field_acceleration_m_per_s2: -1.0, ..Recipe::default() };
    let e = bad.validate().unwrap_err().to_string();
    assert!(e.starts_with("invalid field_acceleration_m_per_s2: -1"), "{e}");
    let r: Recipe = toml::from_str("shape = \"bar\"\nramp_stages = 5").unwrap();
    assert_eq!((r.shape, r.ramp_stages), (RecipeShape::Bar, 5));
    assert_eq!(Recipe::default().sites_per_side(), 30);
    assert!((r.shape_bounding_radius_m() - 9.798e-3).abs() < 1e-6);
    assert!(r.sites_per_side() > 30);
    // `inf` switches the pruning off; a factor below contact is refused.
    let r: Recipe = toml::from_str("max_beam_length_over_contact = inf").unwrap();
    r.validate().unwrap();
    let bad = Recipe { max_beam_length_over_contact: Some(0.9), ..Recipe::default() };
    assert!(bad.validate().unwrap_err().to_string().contains("max_beam_length_over_contact: 0.9"));
    let e = build(&Recipe { d2_over_d1: 1.5, ..small_recipe() }, 1, false).err().unwrap().to_string();
    assert!(e.contains("d2_over_d1"), "{e}");
}
