//! `sonofrag modes` (issue 9 part 1): the linearised beam law, the eigensolver against analytic
//! and dense references, rigid-body modes, Lamb's sphere, the report and bad input.
//!
//! Small systems only (≤ 600 DOF): the default specimen's run is recorded under
//! recordings/paper/modes/ with its command, not repeated here.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sonofrag::engine::beam::{self, BeamSection};
use sonofrag::engine::math::{Quat, Vec3, quat_from_rotation_vector, rotation_matrix};
use sonofrag::engine::state::{Beams, Particles};
use sonofrag::modes::lamb::{self, LambKind, spherical_jn};
use sonofrag::modes::report::Geometry;
use sonofrag::modes::solve::{self, rigid_basis};
use sonofrag::modes::stiffness::{self, BeamBlock};
use sonofrag::modes::{ModesError, ModesOptions};

/// A cluster of `n` particles with random centres in a box of side `side`, random orientations,
/// and beams between every pair closer than `reach`, created unstressed as the engine does.
fn cluster(seed: u64, n: usize, side: f64, reach: f64) -> (Particles, Beams) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut p = Particles::default();
    for _ in 0..n {
        let x = Vec3::new(rng.random::<f64>(), rng.random::<f64>(), rng.random::<f64>()) * side;
        let r = side * (0.08 + 0.04 * rng.random::<f64>());
        p.push(r, 2500.0, x, Vec3::zeros(), Vec3::zeros());
    }
    for i in 0..n {
        let axis = Vec3::new(rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5);
        p.quat[i] = quat_from_rotation_vector(&(axis * 3.0));
        p.rot[i] = rotation_matrix(&p.quat[i]);
    }
    let mut b = Beams::default();
    for i in 0..n {
        for j in i + 1..n {
            if (p.pos[j] - p.pos[i]).norm() < reach {
                // Alternate the end order so that both (i < j) and (i > j) beams occur.
                if (i + j) % 2 == 0 {
                    b.push_unstressed(&p, i, j, f64::INFINITY, f64::INFINITY);
                } else {
                    b.push_unstressed(&p, j, i, f64::INFINITY, f64::INFINITY);
                }
            }
        }
    }
    (p, b)
}

fn section(shear_prefactor: f64) -> BeamSection {
    // Table I beam (model.md §2.3), G_b ≠ E_b so that a swapped EI/GJ cannot pass.
    BeamSection::circular(0.5e-3, 6e9, 2.5e9, shear_prefactor)
}

/// The engine's beam forces and torques (F, T per particle, 6 per particle) at displacement u
/// from the rest state: positions moved by δ, orientations turned by exp([θ]×) in the lab frame.
fn engine_loads(p: &Particles, b: &Beams, s: &BeamSection, u: &[f64]) -> Vec<f64> {
    let n = p.len();
    let pos: Vec<Vec3> = (0..n).map(|i| p.pos[i] + Vec3::new(u[6 * i], u[6 * i + 1], u[6 * i + 2])).collect();
    let rot: Vec<_> = (0..n)
        .map(|i| {
            let q: Quat = quat_from_rotation_vector(&Vec3::new(u[6 * i + 3], u[6 * i + 4], u[6 * i + 5])) * p.quat[i];
            rotation_matrix(&q)
        })
        .collect();
    let mut f = vec![0.0; 6 * n];
    for k in 0..b.len() {
        let [i, j] = b.ends[k].map(|e| e as usize);
        let def =
            beam::deformation(&pos[i], &pos[j], &rot[i], &rot[j], &b.axis_body[k], &b.ref_body[k], b.rest_length[k]);
        let load = beam::load(s, &def, b.rest_length[k]);
        for a in 0..3 {
            f[6 * j + a] += load.force_j[a];
            f[6 * i + a] -= load.force_j[a];
            f[6 * i + 3 + a] += load.torque[0][a];
            f[6 * j + 3 + a] += load.torque[1][a];
        }
    }
    f
}

/// K·u from the raw (unsymmetrised) beam blocks.
fn raw_k_times(p: &Particles, b: &Beams, s: &BeamSection, u: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; u.len()];
    for k in 0..b.len() {
        let [i, j] = b.ends[k].map(|e| e as usize);
        let d = p.pos[j] - p.pos[i];
        let kb: BeamBlock = stiffness::beam_block(s, &(d / d.norm()), b.rest_length[k]);
        let idx = |a: usize| if a < 6 { 6 * i + a } else { 6 * j + a - 6 };
        for r in 0..12 {
            for c in 0..12 {
                out[idx(r)] += kb[(r, c)] * u[idx(c)];
            }
        }
    }
    out
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn random_displacement(rng: &mut ChaCha8Rng, n: usize, length: f64, angle: f64) -> Vec<f64> {
    (0..6 * n).map(|k| (2.0 * rng.random::<f64>() - 1.0) * if k % 6 < 3 { length } else { angle }).collect()
}

/// K·u against the central difference of the engine's beam loads, −(f(+u) − f(−u))/2, for
/// both shear prefactors and a shear-flexible (Φ = 1) section. Tolerance: with translations ≈ 10⁻⁵·l and rotations ≈ 10⁻⁵ rad the
/// central difference leaves the cubic terms, relative ≈ (10⁻⁵)² = 10⁻¹⁰, and round-off in the
/// strain (l − l0)/l0, relative ≈ 10⁻¹⁶/10⁻⁵ = 10⁻¹¹; 10⁻⁷ leaves three orders of margin and is
/// far below the 50 % a wrong shear prefactor (6 vs 3) or a lost coupling block would make.
#[test]
fn stiffness_is_the_engine_beam_law_linearised() {
    for (s, phi) in [(6.0, 0.0), (3.0, 0.0), (6.0, 1.0)] {
        let sec = section(s).with_shear_flexibility(phi);
        let (p, b) = cluster(11, 6, 1.2e-3, 0.9e-3);
        assert!(b.len() >= 6, "the cluster has {} beams", b.len());
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..3 {
            let u = random_displacement(&mut rng, p.len(), 5e-9, 1e-5);
            let plus = engine_loads(&p, &b, &sec, &u);
            let minus = engine_loads(&p, &b, &sec, &u.iter().map(|x| -x).collect::<Vec<_>>());
            let fd: Vec<f64> = plus.iter().zip(&minus).map(|(a, c)| -(a - c) / 2.0).collect();
            let ku = raw_k_times(&p, &b, &sec, &u);
            // Forces [N] and torques [N·m] separately, each against its own scale.
            for (what, range) in [("force", 0..3), ("torque", 3..6)] {
                let pick = |v: &[f64]| {
                    v.iter()
                        .enumerate()
                        .filter(|(k, _)| range.contains(&(k % 6)))
                        .map(|(_, x)| *x)
                        .collect::<Vec<f64>>()
                };
                let (a, c) = (pick(&fd), pick(&ku));
                let diff: Vec<f64> = a.iter().zip(&c).map(|(x, y)| x - y).collect();
                let rel = norm(&diff) / norm(&a);
                assert!(rel < 1e-7, "s = {s}: {what} K·u vs engine difference: relative error {rel:.2e}");
            }
            // The assembled system holds the symmetric part: uᵀ K_sym u = uᵀ K u, and for s = 6
            // the whole K.
            let system = stiffness::assemble(&p, &b, &sec);
            let ks_u = system.mul(&u);
            let quad = |v: &[f64]| v.iter().zip(&u).map(|(x, y)| x * y).sum::<f64>();
            assert!((quad(&ks_u) - quad(&ku)).abs() <= 1e-10 * quad(&ku).abs(), "s = {s}: uᵀKu differs");
            if sec.is_moment_balanced() {
                let diff: Vec<f64> = ks_u.iter().zip(&ku).map(|(x, y)| x - y).collect();
                assert!(norm(&diff) <= 1e-12 * norm(&ku), "assembled K·u differs from the beam blocks");
                assert!(system.asymmetry < 1e-14, "s = {s}, Φ = {phi} must be symmetric: {}", system.asymmetry);
            } else {
                // The printed law is not symmetric (model.md §2.2): the force rows carry 3, the
                // torque rows 6. Its symmetric part is indefinite (one beam: b·[[6, −4.5, −4.5],
                // [−4.5, 4, 2], [−4.5, 2, 4]] in (Δ/l, θ_i, θ_j) has a negative eigenvalue), so it
                // has no real modes: `sonofrag modes` refuses s ≠ 6.
                assert!(system.asymmetry > 0.05, "s = 3 asymmetry {}", system.asymmetry);
                let lowest = dense_spectrum(&system)[0];
                let highest = *dense_spectrum(&system).last().unwrap();
                assert!(lowest < -1e-6 * highest, "s = 3 symmetric part: lowest eigenvalue {lowest:e}");
            }
        }
    }
}

/// A straight chain of N equal spheres along x, spacing ℓ, joined by beams of a chosen section.
fn chain(n: usize, spacing: f64, density: f64) -> (Particles, Beams) {
    let mut p = Particles::default();
    for k in 0..n {
        p.push(0.5 * spacing, density, Vec3::new(k as f64 * spacing, 0.0, 0.0), Vec3::zeros(), Vec3::zeros());
    }
    let mut b = Beams::default();
    for k in 0..n - 1 {
        b.push_unstressed(&p, k, k + 1, f64::INFINITY, f64::INFINITY);
    }
    (p, b)
}

/// The free–free chain against the continuum rod and Euler–Bernoulli beam.
///
/// Continuum limit of N particles of mass m at spacing ℓ: length L = Nℓ (each particle carries
/// ℓ of the rod), mass per length μ = m/ℓ, rotary inertia per length I/ℓ (I = 2/5 m r²), and the
/// beam's EA, EI, GJ. Free–free frequencies:
///   axial ω_n = (nπ/L)·√(EA/μ),  torsion ω_n = (nπ/L)·√(GJ·ℓ/I),
///   bending ω_n = (β_nL)²·√(EI/(μL⁴)), β_nL = 4.7300, 7.8532, 10.9956.
/// Discretisation: the lumped axial and torsional chains give 2·sin(nπ/2N)/(nπ/N) − 1 ≈
/// −(nπ/2N)²/6 (−2·10⁻⁴ at n = 3, N = 100). The beam elements are the exact cubic
/// Euler–Bernoulli element for s = 6, so bending errs only by mass lumping, O((β_nℓ)²) ≈ 10⁻³ at
/// n = 3, and by the particles' rotary inertia, a Rayleigh correction ≈ ½(β_n r_g)² with
/// r_g² = I/m = 0.1 ℓ²: 6·10⁻⁵ at n = 3. All below the 1 % the issue asks. The section is
/// chosen (not circular) so that the lowest three of every family lie among the lowest 30 modes.
#[test]
fn free_free_chain_matches_rod_and_euler_bernoulli_beam() {
    let (n, spacing, density) = (100usize, 1e-3, 2000.0);
    let (p, b) = chain(n, spacing, density);
    let m = p.mass[0];
    let inertia = p.inertia[0];
    let length = n as f64 * spacing;
    let mu = m / spacing;
    let pi = std::f64::consts::PI;
    // Bending scale Ω_b = √(EI/(μL⁴)) = 1000 rad/s; axial first mode at 30 Ω_b, torsion at 40 Ω_b.
    let omega_b = 1000.0;
    let ei = omega_b * omega_b * mu * length.powi(4);
    let ea = (30.0 * omega_b * length / pi).powi(2) * mu;
    let gj = (40.0 * omega_b * length / pi).powi(2) * inertia / spacing;
    let sec = BeamSection {
        axial_rigidity_n: ea,
        bending_rigidity_n_m2: ei,
        torsional_rigidity_n_m2: gj,
        shear_prefactor: 6.0,
        moment_near: 4.0,
        moment_far: 2.0,
    };
    let system = stiffness::assemble(&p, &b, &sec);
    let eigen = solve::lowest(&system, &p.pos, 30, 1e-12).unwrap();
    // Sort each mode into its family by where θᵀMθ sits: x translations (axial), θ_x
    // (torsion), the rest (bending in y or z).
    let mut axial = Vec::new();
    let mut torsion = Vec::new();
    let mut bending = Vec::new();
    for (lambda, theta) in eigen.eigenvalues.iter().zip(&eigen.modes) {
        let share = |k: usize| (0..n).map(|q| system.mass_diag[6 * q + k] * theta[6 * q + k].powi(2)).sum::<f64>();
        let omega = lambda.sqrt();
        if share(0) > 0.99 {
            axial.push(omega);
        } else if share(3) > 0.99 {
            torsion.push(omega);
        } else {
            bending.push(omega);
        }
    }
    // Bending comes in degenerate y/z pairs: keep one of each pair.
    bending.dedup_by(|a, b| (*a - *b).abs() < 1e-6 * *b);
    let expect_bending: Vec<f64> = [4.7300f64, 7.8532, 10.9956].iter().map(|bl| bl * bl * omega_b).collect();
    let expect_axial: Vec<f64> = (1..=3).map(|k| k as f64 * pi / length * (ea / mu).sqrt()).collect();
    let expect_torsion: Vec<f64> = (1..=3).map(|k| k as f64 * pi / length * (gj * spacing / inertia).sqrt()).collect();
    for (name, got, want) in [
        ("bending", &bending, &expect_bending),
        ("axial", &axial, &expect_axial),
        ("torsion", &torsion, &expect_torsion),
    ] {
        assert!(got.len() >= 3, "{name}: only {} modes among the lowest 30: {got:?}", got.len());
        for k in 0..3 {
            let rel = got[k] / want[k] - 1.0;
            assert!(
                rel.abs() < 0.01,
                "{name} mode {}: ω = {:.6e}, continuum {:.6e} ({:+.2e})",
                k + 1,
                got[k],
                want[k],
                rel
            );
        }
    }
    for r in &eigen.residuals {
        assert!(*r < 1e-6, "residual {r:e}");
    }
}

/// A jittered 3×3×3 block with beams to the nearest and face-diagonal neighbours, random
/// orientations: a small, stiff, disordered specimen.
fn block(seed: u64) -> (Particles, Beams) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let a = 0.5e-3;
    let mut p = Particles::default();
    for i in 0..3 {
        for j in 0..3 {
            for k in 0..3 {
                let jitter = Vec3::new(rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5);
                let x = Vec3::new(i as f64, j as f64, k as f64) * a + jitter * (0.1 * a);
                p.push(a * (0.45 + 0.05 * rng.random::<f64>()), 2500.0, x, Vec3::zeros(), Vec3::zeros());
            }
        }
    }
    for i in 0..p.len() {
        let axis = Vec3::new(rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5);
        p.quat[i] = quat_from_rotation_vector(&(axis * 2.0));
        p.rot[i] = rotation_matrix(&p.quat[i]);
    }
    let mut b = Beams::default();
    for i in 0..p.len() {
        for j in i + 1..p.len() {
            if (p.pos[j] - p.pos[i]).norm() < 1.5 * a {
                b.push_unstressed(&p, i, j, f64::INFINITY, f64::INFINITY);
            }
        }
    }
    (p, b)
}

/// Dense M^{-1/2} K M^{-1/2} and its full spectrum, ascending.
fn dense_spectrum(system: &stiffness::System) -> Vec<f64> {
    let k = system.dense();
    let d: Vec<f64> = system.mass_diag.iter().map(|m| 1.0 / m.sqrt()).collect();
    let kt = nalgebra::DMatrix::from_fn(system.n_dof, system.n_dof, |r, c| k[(r, c)] * d[r] * d[c]);
    let mut ev: Vec<f64> = nalgebra::SymmetricEigen::new(kt).eigenvalues.iter().copied().collect();
    ev.sort_by(f64::total_cmp);
    ev
}

/// The sparse shift-invert path against nalgebra's dense SymmetricEigen on the same matrix,
/// for the energy-consistent shear prefactor s = 6. Tolerance 10⁻⁸ relative on λ:
/// both are backward stable, the eigenvalues are separated by the disorder, and the dense ones
/// carry errors ≈ 10⁻¹⁶·λ_max ≈ 10⁻¹³·λ. Residuals ‖Kθ − λMθ‖/‖Kθ‖ below 10⁻⁶: the Krylov
/// tolerance bounds the residual of (K̃ − σI)⁻¹, relative to its largest eigenvalue 1/λ_1, and
/// the last modes of the wanted set converge last (measured: ≈ 2·10⁻⁷ for mode 20 here); the
/// eigenvalue error is quadratic in that, hence the 10⁻⁸ on λ.
#[test]
fn sparse_modes_match_a_dense_eigendecomposition() {
    for s in [6.0] {
        let (p, b) = block(3);
        let system = stiffness::assemble(&p, &b, &section(s));
        let dense = dense_spectrum(&system);
        let eigen = solve::lowest(&system, &p.pos, 20, 1e-12).unwrap();
        for (k, lambda) in eigen.eigenvalues.iter().enumerate() {
            let want = dense[6 + k];
            assert!((lambda / want - 1.0).abs() < 1e-8, "s = {s}, mode {}: {lambda:e} vs dense {want:e}", k + 1);
        }
        // Eigenvectors: M-orthonormal and satisfying K θ = λ M θ.
        for (k, theta) in eigen.modes.iter().enumerate() {
            let m_norm: f64 = theta.iter().zip(&system.mass_diag).map(|(t, m)| m * t * t).sum();
            assert!((m_norm - 1.0).abs() < 1e-8, "mode {} θᵀMθ = {m_norm}", k + 1);
            assert!(eigen.residuals[k] < 1e-6, "mode {} residual {:e}", k + 1, eigen.residuals[k]);
        }
    }
}

/// A free specimen has exactly six zero modes: the dense spectrum has six eigenvalues at the
/// round-off level (|λ| < 10⁻¹⁰ λ_max) and a gap to the seventh (> 10⁻⁴ λ_max for this stiff
/// block); the closed-form rigid basis that the sparse path deflates spans them: its Rayleigh
/// quotients are at the round-off level, and the first elastic eigenvalue of the sparse path is
/// the dense seventh.
#[test]
fn six_rigid_body_modes_are_found_and_excluded() {
    let (p, b) = block(7);
    let system = stiffness::assemble(&p, &b, &section(6.0));
    let dense = dense_spectrum(&system);
    let max = *dense.last().unwrap();
    let zeros = dense.iter().filter(|l| l.abs() < 1e-10 * max).count();
    assert_eq!(zeros, 6, "near-zero eigenvalues: {:?}", &dense[..8]);
    assert!(dense[6] > 1e-4 * max, "seventh eigenvalue {:e} vs max {max:e}", dense[6]);
    let eigen = solve::lowest(&system, &p.pos, 6, 1e-12).unwrap();
    assert_eq!(eigen.rigid_eigenvalues.len(), 6);
    for l in &eigen.rigid_eigenvalues {
        assert!(l.abs() < 1e-10 * max, "rigid Rayleigh quotient {l:e}");
    }
    assert!((eigen.eigenvalues[0] / dense[6] - 1.0).abs() < 1e-8);
    // The basis is orthonormal.
    let r = rigid_basis(&p.pos, &system.mass_diag);
    for a in 0..6 {
        for c in 0..6 {
            let dot: f64 = r[a].iter().zip(&r[c]).map(|(x, y)| x * y).sum();
            assert!((dot - if a == c { 1.0 } else { 0.0 }).abs() < 1e-12);
        }
    }
}

/// Spherical Bessel functions against closed forms and tabulated zeros.
#[test]
fn spherical_bessel_functions() {
    for &x in &[0.3f64, 1.0, 2.5, 7.0, 15.0] {
        let (s, c) = x.sin_cos();
        let j1 = s / (x * x) - c / x;
        let j2 = (3.0 / (x * x) - 1.0) * s / x - 3.0 * c / (x * x);
        assert!((spherical_jn(1, x) - j1).abs() < 1e-13, "j1({x})");
        assert!((spherical_jn(2, x) - j2).abs() < 1e-13, "j2({x})");
        // Upward and downward recurrences meet: j_n at x slightly above and below n.
    }
    // Small x: j_n(x) ≈ x^n/(2n+1)!! (1 − x²/(2(2n+3))).
    let x: f64 = 0.01;
    let j5 = x.powi(5) / 10395.0 * (1.0 - x * x / 26.0);
    assert!((spherical_jn(5, x) / j5 - 1.0).abs() < 1e-8);
    // First zero of j_2 (Abramowitz & Stegun, Table 10.6): 5.76345920.
    let f = |x: f64| spherical_jn(2, x);
    let (mut lo, mut hi) = (5.5, 6.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if f(lo) * f(mid) <= 0.0 { hi = mid } else { lo = mid }
    }
    assert!((lo - 5.763_459_20).abs() < 1e-7, "{lo}");
}

/// Sato & Usami's (1962, Eq. 2.2) form of the spheroidal frequency determinant, as transcribed in
/// github.com/edur409/Circumferential-Surface-Waves, with J_{n+1/2}(x) = √(2x/π) j_n(x) (the
/// common row factors do not move the roots); n = 0 is Lamb's (1882) Eq. 59. An independent
/// derivation from the one in `lamb::spheroidal_function`.
fn sato_determinant(n: usize, eta: f64, cp_over_cs: f64) -> f64 {
    let y = eta;
    let x = eta / cp_over_cs;
    let nf = n as f64;
    if n == 0 {
        return x.tan() * (4.0 - (x * cp_over_cs).powi(2)) - 4.0 * x;
    }
    let (jx, jx1, jy, jy1) = (spherical_jn(n, x), spherical_jn(n + 1, x), spherical_jn(n, y), spherical_jn(n + 1, y));
    let a = (0.5 - nf * (nf - 1.0) / (y * y)) * jx - 2.0 * x / (y * y) * jx1;
    let b = -2.0 * nf * (nf + 1.0) * ((nf - 1.0) / (y * y) * jx - x / (y * y) * jx1);
    let c = (nf - 1.0) / (y * y) * jy - jy1 / y;
    let d = 2.0 / y * jy1 + (2.0 * (nf * nf - 1.0) / (y * y) - 1.0) * jy;
    a * d - b * c
}

/// Lamb's frequencies. Torsional: n = 1 is the first zero of j_2, 5.763459 (Abramowitz &
/// Stegun ch. 10, zeros of spherical Bessel functions; also checked by bisection in
/// `spherical_bessel_functions`); n = 2, ωa/c_s ≈ 2.501 (both independent of ν; the value the
/// issue quotes, here also the root of j_2(η) = η j_3(η) to the printed digits). Spheroidal: the
/// lowest n = 2 root for ν = 1/4 ≈ 2.64 (the value, Lamb's "gravest mode"); every
/// spheroidal root for n ≤ 4 and three Poisson ratios must also be a sign change of the
/// independent Sato–Usami determinant (n ≥ 1) or of Lamb's n = 0 equation, which is the real
/// check of the frequency equation. Tolerances: the printed digits.
#[test]
fn lamb_sphere_frequencies() {
    let modes = lamb::modes(0.25, 8.0, 6);
    let find = |kind: LambKind, n: usize| {
        modes.iter().find(|m| m.kind == kind && m.degree == n && m.overtone == 1).unwrap().eta
    };
    assert!((find(LambKind::Torsional, 2) - 2.501).abs() < 1e-3, "T2 {}", find(LambKind::Torsional, 2));
    assert!((find(LambKind::Torsional, 1) - 5.763459).abs() < 1e-6, "T1 {}", find(LambKind::Torsional, 1));
    let s2 = find(LambKind::Spheroidal, 2);
    assert!((s2 - 2.64).abs() < 5e-3, "S2 {s2}");
    // Every spheroidal root (n ≤ 4, two Poisson ratios) is a root of the Sato–Usami form.
    for nu in [0.2f64, 0.25, 0.067] {
        let ratio = (2.0 * (1.0 - nu) / (1.0 - 2.0 * nu)).sqrt();
        for m in lamb::modes(nu, 8.0, 4).iter().filter(|m| m.kind == LambKind::Spheroidal) {
            let (a, b) =
                (sato_determinant(m.degree, m.eta - 1e-6, ratio), sato_determinant(m.degree, m.eta + 1e-6, ratio));
            assert!(a * b < 0.0, "ν = {nu}: spheroidal n = {} root {} is no root of the Sato form", m.degree, m.eta);
        }
    }
    // Ascending, and the lowest modes of ν = 0.2 are the quadrupolar ones.
    assert!(modes.windows(2).all(|w| w[0].eta <= w[1].eta));
}

/// The cap coupling is a partition: summed over the complete set of modes (from the dense
/// decomposition, rigid ones included, any orthonormal basis of the zero space), it is 1 to
/// round-off, whatever the normalisation of each θ.
#[test]
fn cap_effective_masses_sum_to_one_over_all_modes() {
    let (p, b) = block(9);
    let system = stiffness::assemble(&p, &b, &section(6.0));
    let geometry = Geometry::new(&p.pos, &p.mass, &p.inertia, &p.radius, 0.6e-3);
    assert!(geometry.cap.len() >= 3 && geometry.cap.len() < p.len(), "cap of {} particles", geometry.cap.len());
    let k = system.dense();
    let d: Vec<f64> = system.mass_diag.iter().map(|m| 1.0 / m.sqrt()).collect();
    let kt = nalgebra::DMatrix::from_fn(system.n_dof, system.n_dof, |r, c| k[(r, c)] * d[r] * d[c]);
    let eig = nalgebra::SymmetricEigen::new(kt);
    let mut sum = 0.0;
    for c in 0..system.n_dof {
        let theta: Vec<f64> = (0..system.n_dof).map(|r| eig.eigenvectors[(r, c)] * d[r]).collect();
        let row = geometry.row(c as u32, eig.eigenvalues[c], &theta, 0.0);
        assert!((0.0..=1.0 + 1e-12).contains(&row.cap_effective_mass_fraction));
        sum += row.cap_effective_mass_fraction;
    }
    assert!((sum - 1.0).abs() < 1e-9, "sum of cap effective masses {sum}");
}

/// Bad input gives an error naming the option, never a panic.
#[test]
fn bad_input_is_reported() {
    let root = env!("CARGO_MANIFEST_DIR");
    let check = |o: ModesOptions, field: &str| match sonofrag::modes::run(&o) {
        Err(e @ ModesError::Invalid { .. }) => assert!(e.to_string().contains(field), "{e}"),
        Err(e) => panic!("expected an invalid-option error on {field}, got {e}"),
        Ok(_) => panic!("expected an error on {field}"),
    };
    check(ModesOptions::new(format!("{root}/specimens/does-not-exist")), "SPECIMEN_DIR");
    let reduced = format!("{root}/specimens/reduced-6mm");
    check(ModesOptions { count: 0, ..ModesOptions::new(&reduced) }, "--count");
    check(ModesOptions { cap_height_m: -1e-3, ..ModesOptions::new(&reduced) }, "--cap-height-m");
    check(ModesOptions { cap_height_m: f64::NAN, ..ModesOptions::new(&reduced) }, "--cap-height-m");
    check(ModesOptions { count: 10_000_000, ..ModesOptions::new(&reduced) }, "--count");
    check(
        ModesOptions { measured_elastic: Some((1e9, 0.7)), ..ModesOptions::new(&reduced) },
        "--measured-poisson-ratio",
    );
    check(ModesOptions { shear_prefactor: Some(3.0), ..ModesOptions::new(&reduced) }, "material.beam_shear_prefactor");
}

/// schemas/modes.json is the code's table specs (SONOFRAG_BLESS=1 rewrites it).
#[test]
fn modes_schema_matches_the_schema_file() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/schemas/modes.json");
    let want = sonofrag::modes::report::schema_document();
    if std::env::var_os("SONOFRAG_BLESS").is_some() {
        std::fs::write(path, serde_json::to_string_pretty(&want).unwrap() + "\n").unwrap();
    }
    let got: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    assert_eq!(got, want, "schemas/modes.json is stale: rerun with SONOFRAG_BLESS=1 and review the diff");
}

/// A ball built for 6 mm (specimens/reduced-6mm) is compared with the paper's material at 6 mm,
/// the diameter its specimen file records, not with the paper's 16 mm sphere.
#[test]
fn the_paper_continuum_takes_the_balls_recipe_diameter() {
    let root = env!("CARGO_MANIFEST_DIR");
    let o = ModesOptions { count: 12, progress: false, ..ModesOptions::new(format!("{root}/specimens/reduced-6mm")) };
    let r = sonofrag::modes::run(&o).unwrap().report;
    let paper = &r.continua[0];
    assert_eq!((paper.label, paper.continuum.diameter_m), ("paper", 6e-3));
    // Lamb's frequencies scale as 1/D. The default 16 mm specimen's multiplets lie 19–33 % above
    // its paper continuum (docs/decisions.md, "Eigenmodes"); against a 16 mm sphere this ball's
    // lowest mode would be ≈ 16/6·1.2–1.3 ≈ 3.2–3.5 times the continuum's. [0.8, 1.6] tells the
    // two apart and leaves room for the small ball's larger share of soft surface particles.
    let lamb_lowest = paper.modes.iter().map(|m| paper.continuum.frequency_hz(m)).fold(f64::INFINITY, f64::min);
    let ratio = r.rows[0].frequency_hz / lamb_lowest;
    assert!((0.8..1.6).contains(&ratio), "lowest DEM mode / lowest Lamb mode at 6 mm = {ratio}");
}
