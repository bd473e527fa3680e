//! One beam between two particles against closed forms (model.md §2.2, §2.3, §3, §10.1).
//!
//! Table I beam: d = L = 0.5 mm, E_b = G_b = 6 GPa. The stiffnesses are computed here from the
//! section (A = πd²/4, I = πd⁴/64, J = πd⁴/32), not taken from the engine, so a wrong section
//! formula in `BeamSection::circular` fails these tests too.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sonofrag::engine::beam::{self, BeamDeformation, BeamLoad, BeamSection, BendingMeasure, FailureRule};
use sonofrag::engine::math::{Quat, Vec3, quat_from_rotation_vector, rotation_matrix};
use sonofrag::engine::simulation::Simulation;
use sonofrag::engine::state::{Beams, FailureMode, Particles};
use sonofrag::scene::{self, Scene};

const D: f64 = 0.5e-3;
const L: f64 = 0.5e-3;
const E: f64 = 6e9;
const G: f64 = 6e9;

/// Closed-form stiffnesses of §2.2 for the Table I section.
struct Closed {
    ea_l: f64,
    k12: f64,
    k6: f64,
    k4: f64,
    k2: f64,
    gj_l: f64,
    ei_l: f64,
}

fn closed() -> Closed {
    let pi = std::f64::consts::PI;
    let a = pi * D * D / 4.0;
    let i = pi * D.powi(4) / 64.0;
    let j = pi * D.powi(4) / 32.0;
    Closed {
        ea_l: E * a / L,
        k12: 12.0 * E * i / L.powi(3),
        k6: 6.0 * E * i / (L * L),
        k4: 4.0 * E * i / L,
        k2: 2.0 * E * i / L,
        gj_l: G * j / L,
        ei_l: E * i / L,
    }
}

fn section(shear_prefactor: f64) -> BeamSection {
    BeamSection::circular(D, E, G, shear_prefactor)
}

/// A beam created unstressed between particles at `ri`, `rj` with orientations `qi`, `qj`.
struct Bond {
    beams: Beams,
}

impl Bond {
    fn new(ri: Vec3, rj: Vec3, qi: Quat, qj: Quat) -> Self {
        let mut p = Particles::default();
        p.push(0.5 * L, 3000.0, ri, Vec3::zeros(), Vec3::zeros());
        p.push(0.5 * L, 3000.0, rj, Vec3::zeros(), Vec3::zeros());
        p.quat[0] = qi;
        p.quat[1] = qj;
        p.update_rotations();
        let mut beams = Beams::default();
        beams.push_unstressed(&p, 0, 1, 0.02, 0.05);
        Self { beams }
    }

    /// The canonical beam: i at the origin, j at (L, 0, 0), both at the identity orientation.
    fn canonical() -> Self {
        Self::new(Vec3::zeros(), Vec3::new(L, 0.0, 0.0), Quat::identity(), Quat::identity())
    }

    fn l0(&self) -> f64 {
        self.beams.rest_length[0]
    }

    fn def(&self, ri: &Vec3, rj: &Vec3, qi: &Quat, qj: &Quat) -> BeamDeformation {
        beam::deformation(
            ri,
            rj,
            &rotation_matrix(qi),
            &rotation_matrix(qj),
            &self.beams.axis_body[0],
            &self.beams.ref_body[0],
            self.l0(),
        )
    }

    fn load(&self, s: &BeamSection, ri: &Vec3, rj: &Vec3, qi: &Quat, qj: &Quat) -> BeamLoad {
        beam::load(s, &self.def(ri, rj, qi, qj), self.l0())
    }

    fn energy(&self, s: &BeamSection, ri: &Vec3, rj: &Vec3, qi: &Quat, qj: &Quat) -> f64 {
        beam::strain_energy(s, &self.def(ri, rj, qi, qj), self.l0())
    }
}

fn rot(phi: Vec3) -> Quat {
    quat_from_rotation_vector(&phi)
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

fn unit(rng: &mut ChaCha8Rng) -> Vec3 {
    loop {
        let v = Vec3::new(rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5);
        let n = v.norm();
        if n > 0.05 && n < 0.5 {
            return v / n;
        }
    }
}

/// Round-off bound for the stiffness ratios: the loads are a handful of products of the inputs
/// (relative error ≲ 10 ulp ≈ 2e-15), the small angle enters through atan2 of exactly computed
/// sines, and the geometric nonlinearity at 1e-7 rad is O(θ²) = 1e-14. 1e-9 leaves five orders
/// of margin and still catches any wrong factor.
const STIFFNESS_TOL: f64 = 1e-9;

/// Off-axis components must vanish to round-off relative to the main component.
fn assert_zero(v: &Vec3, scale: f64, what: &str) {
    assert!(v.norm() <= 1e-12 * scale, "{what} should vanish: {v:?} against a scale of {scale:e}");
}

#[test]
fn section_values_match_model_table() {
    // model.md §2.3 prints these to 4 digits.
    let c = closed();
    assert!(rel(c.ea_l, 2.356e6) < 5e-4, "EA/L = {}", c.ea_l);
    assert!(rel(c.k12, 1.767e6) < 5e-4, "12EI/L³ = {}", c.k12);
    assert!(rel(c.k4, 0.1473) < 5e-4, "4EI/L = {}", c.k4);
    assert!(rel(c.gj_l, 0.0736) < 5e-4, "GJ/L = {}", c.gj_l);
}

#[test]
fn axial_stiffness_is_ea_over_l() {
    let c = closed();
    let s = section(6.0);
    let b = Bond::canonical();
    let q = Quat::identity();
    for strain in [1e-7, -1e-7] {
        let rj = Vec3::new(L * (1.0 + strain), 0.0, 0.0);
        // Sterbenz: rj.x − L is exact, so k is measured against the displacement actually applied.
        let delta = rj.x - L;
        let load = b.load(&s, &Vec3::zeros(), &rj, &q, &q);
        let k = -load.force_j.x / delta;
        println!("axial: k = {k:.12e}, closed form {:.12e}, rel err {:.2e}", c.ea_l, rel(k, c.ea_l));
        assert!(rel(k, c.ea_l) < STIFFNESS_TOL);
        assert_zero(&Vec3::new(0.0, load.force_j.y, load.force_j.z), load.force_j.norm(), "transverse force");
        assert_zero(&load.torque[0], load.force_j.norm() * L, "torque on i");
        assert_zero(&load.torque[1], load.force_j.norm() * L, "torque on j");
    }
}

#[test]
fn torsional_stiffness_is_gj_over_l() {
    let c = closed();
    let s = section(6.0);
    let b = Bond::canonical();
    let (ri, rj) = (Vec3::zeros(), Vec3::new(L, 0.0, 0.0));
    let alpha = 1e-7;
    // Twist end j by +α about the axis: T_j = −GJ/L·α x̂, T_i = +GJ/L·α x̂ (§2.2 torsion).
    let load = b.load(&s, &ri, &rj, &Quat::identity(), &rot(Vec3::new(alpha, 0.0, 0.0)));
    let kj = -load.torque[1].x / alpha;
    let ki = load.torque[0].x / alpha;
    println!("torsion: k_j = {kj:.12e}, k_i = {ki:.12e}, closed form {:.12e}", c.gj_l);
    assert!(rel(kj, c.gj_l) < STIFFNESS_TOL, "rel err {:e}", rel(kj, c.gj_l));
    assert!(rel(ki, c.gj_l) < STIFFNESS_TOL, "rel err {:e}", rel(ki, c.gj_l));
    let scale = c.gj_l * alpha;
    assert_zero(&Vec3::new(0.0, load.torque[1].y, load.torque[1].z), scale, "bending torque on j");
    assert_zero(&load.force_j, scale / L, "force");
}

#[test]
fn bending_stiffness_matches_hermite_element() {
    bending_stiffness_matches_closed_form(0.0);
}

/// The shear-flexible element against the Timoshenko beam stiffness (Przemieniecki, Theory of
/// Matrix Structural Analysis, 1968, §5.4; model.md §2.2): with Φ = 12EI/(κGAL²) the terms
/// 12EI/L³, 6EI/L², 4EI/L and 2EI/L become 12EI/((1+Φ)L³), 6EI/((1+Φ)L²), (4+Φ)EI/((1+Φ)L) and
/// (2−Φ)EI/((1+Φ)L). Φ = 1 is the printed shear force of [C08] Eq. 3 in a balanced element;
/// Φ = 0.83 the Table I beam's own Timoshenko value (G = E, κ = 0.9); Φ = 3 makes the far-end
/// coefficient negative.
#[test]
fn shear_flexible_bending_stiffness_matches_timoshenko_element() {
    for phi in [1.0, 0.83, 3.0] {
        bending_stiffness_matches_closed_form(phi);
    }
}

fn bending_stiffness_matches_closed_form(phi: f64) {
    let c0 = closed();
    let f = 1.0 / (1.0 + phi);
    let c =
        Closed { k12: c0.k12 * f, k6: c0.k6 * f, k4: c0.ei_l * (4.0 + phi) * f, k2: c0.ei_l * (2.0 - phi) * f, ..c0 };
    let s = section(6.0).with_shear_flexibility(phi);
    let b = Bond::canonical();
    let (ri, rj) = (Vec3::zeros(), Vec3::new(L, 0.0, 0.0));
    let theta = 1e-7;
    let id = Quat::identity();
    // (rotated end, rotation axis, expected T_i/θ, T_j/θ, F_i/θ) from §2.2, both planes, both ends.
    let z = Vec3::z();
    let y = Vec3::y();
    let cases = [
        ("i about z", true, z, -c.k4 * z, -c.k2 * z, -c.k6 * y),
        ("j about z", false, z, -c.k2 * z, -c.k4 * z, -c.k6 * y),
        ("i about y", true, y, -c.k4 * y, -c.k2 * y, c.k6 * z),
        ("j about y", false, y, -c.k2 * y, -c.k4 * y, c.k6 * z),
    ];
    for (name, end_i, axis, ti, tj, fi) in cases {
        let q = rot(axis * theta);
        let load = if end_i { b.load(&s, &ri, &rj, &q, &id) } else { b.load(&s, &ri, &rj, &id, &q) };
        let f_i = -load.force_j;
        for (what, got, want) in [("T_i", load.torque[0], ti), ("T_j", load.torque[1], tj), ("F_i", f_i, fi)] {
            let err = (got / theta - want).norm() / want.norm();
            println!(
                "Φ = {phi}, bending {name}: {what}/θ = {:?}, closed form {:?}, rel err {err:.2e}",
                got / theta,
                want
            );
            assert!(err < STIFFNESS_TOL, "{name}: {what}");
        }
        // The shear pair: F_j = −F_i exactly (the struct stores one force, so this is by construction).
        assert!((load.force_j + f_i).norm() == 0.0);
    }
    // Moving end j transversely by δ (orientations fixed) turns the chord by δ/L, so both ends
    // are rotated by −δ/L relative to it: F_j = −12EI/L³·δ ŷ, T_i = T_j = +6EI/L²·δ ẑ. The chord
    // angle is atan(δ/L), so the closed form holds up to O((δ/L)²) = 1e-14.
    let delta = 1e-7 * L;
    let load = b.load(&s, &ri, &Vec3::new(L, delta, 0.0), &id, &id);
    let k = -load.force_j.y / delta;
    println!("transverse: k = {k:.12e}, 12EI/L³ = {:.12e}, rel err {:.2e}", c.k12, rel(k, c.k12));
    assert!(rel(k, c.k12) < STIFFNESS_TOL);
    for t in load.torque {
        assert!(rel(t.z / delta, c.k6) < STIFFNESS_TOL, "end moment {:e} vs {:e}", t.z / delta, c.k6);
    }
    // The axial force from the O(δ²) stretch: ε = ½(δ/L)² = 5e-15, far below the shear force.
    assert!(load.force_j.x.abs() < 1e-6 * load.force_j.y.abs());
}

/// A random deformed configuration around a random unstressed one: a beam anywhere in space,
/// along any direction, between particles at arbitrary orientations; then end rotations of size
/// `angle` about random axes (twist included), a stretch and a transverse offset of end j.
struct Config {
    bond: Bond,
    ri: Vec3,
    rj: Vec3,
    qi: Quat,
    qj: Quat,
}

fn random_config(rng: &mut ChaCha8Rng, angle: f64, stretch: f64) -> Config {
    let origin = Vec3::new(rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5) * 6e-3;
    let dir = unit(rng);
    let (qi0, qj0) = (rot(unit(rng) * 3.0 * rng.random::<f64>()), rot(unit(rng) * 3.0 * rng.random::<f64>()));
    let rj0 = origin + dir * L;
    let bond = Bond::new(origin, rj0, qi0, qj0);
    let eps = stretch * (2.0 * rng.random::<f64>() - 1.0);
    let offset = unit(rng) * (angle * L * rng.random::<f64>());
    let rj = origin + dir * (L * (1.0 + eps)) + (offset - dir * dir.dot(&offset));
    let qi = rot(unit(rng) * angle) * qi0;
    let qj = rot(unit(rng) * angle) * qj0;
    Config { bond, ri: origin, rj, qi, qj }
}

/// T_i + T_j + r_i × F_i + r_j × F_j, and the scale of its largest term.
fn moment_sum(load: &BeamLoad, ri: &Vec3, rj: &Vec3) -> (Vec3, f64) {
    let fi = -load.force_j;
    let terms = [load.torque[0], load.torque[1], ri.cross(&fi), rj.cross(&load.force_j)];
    let sum = terms.iter().fold(Vec3::zeros(), |a, t| a + t);
    (sum, terms.iter().map(|t| t.norm()).fold(0.0, f64::max))
}

#[test]
fn forces_and_moments_balance_for_random_deformations() {
    let mut rng = ChaCha8Rng::seed_from_u64(20080502);
    let mut worst = 0.0f64;
    // Euler–Bernoulli and two shear-flexible elements (a + b = s holds for every Φ).
    for k in 0..2000 {
        let s = section(6.0).with_shear_flexibility([0.0, 1.0, 0.83][k % 3]);
        let cfg = random_config(&mut rng, 0.05, 1e-3);
        let load = cfg.bond.load(&s, &cfg.ri, &cfg.rj, &cfg.qi, &cfg.qj);
        // ΣF: F_i = −F_j is how the engine stores the pair; check it survives the gather's sign.
        let f_i = -load.force_j;
        assert!((f_i + load.force_j).norm() == 0.0);
        let (m, scale) = moment_sum(&load, &cfg.ri, &cfg.rj);
        worst = worst.max(m.norm() / scale);
    }
    println!("moment balance: worst |ΣM|/max term = {worst:.2e}");
    // Each term carries ~1e-16 relative round-off; the lever arms r ~ 3 mm exceed L by ~6, so
    // the cancellation costs a few more ulp. 1e-13 is ~500 ulp; a violated law (e.g. shear
    // prefactor 3, below) gives ~0.5.
    assert!(worst < 1e-13, "worst relative moment imbalance {worst:e}");
}

#[test]
fn as_printed_shear_prefactor_three_violates_moment_balance() {
    // With s = 3 ([C08] Eq. 3 as printed) the chord moment is l x̂ × F_j = +3EI/L·(φ_i + φ_j)
    // while T_i + T_j = −6EI/L·(φ_i + φ_j): the beam exerts a net moment −3EI/L·(φ_i + φ_j).
    let s3 = section(3.0);
    let c = closed();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut worst = 0.0f64;
    for _ in 0..200 {
        let cfg = random_config(&mut rng, 0.05, 1e-3);
        let def = cfg.bond.def(&cfg.ri, &cfg.rj, &cfg.qi, &cfg.qj);
        let load = beam::load(&s3, &def, cfg.bond.l0());
        let (m, scale) = moment_sum(&load, &cfg.ri, &cfg.rj);
        let predicted = -(def.phi[0] + def.phi[1]) * (3.0 * c.ei_l);
        assert!(predicted.norm() > 1e-3 * scale, "the sample must bend");
        worst = worst.max((m - predicted).norm() / predicted.norm());
    }
    println!("prefactor 3: worst |ΣM − predicted|/|predicted| = {worst:.2e}");
    assert!(worst < 1e-10);
}

/// The generalised force (F_i, F_j, T_i, T_j) from central differences of U: positions moved by
/// ±h_x along the lab axes, orientations by ±h_r rotation vectors left-multiplied (lab frame).
// k indexes the lab axis of both the perturbation and the component, so a range loop reads best.
#[allow(clippy::needless_range_loop)]
fn fd_gradient(s: &BeamSection, cfg: &Config, h_x: f64, h_r: f64) -> [Vec3; 4] {
    let b = &cfg.bond;
    let mut out = [Vec3::zeros(); 4];
    for k in 0..3 {
        let e = Vec3::ith(k, 1.0);
        let (dx, dr) = (e * h_x, e * h_r);
        let u = |ri: Vec3, rj: Vec3, qi: Quat, qj: Quat| b.energy(s, &ri, &rj, &qi, &qj);
        let (ri, rj, qi, qj) = (cfg.ri, cfg.rj, cfg.qi, cfg.qj);
        out[0][k] = -(u(ri + dx, rj, qi, qj) - u(ri - dx, rj, qi, qj)) / (2.0 * h_x);
        out[1][k] = -(u(ri, rj + dx, qi, qj) - u(ri, rj - dx, qi, qj)) / (2.0 * h_x);
        out[2][k] = -(u(ri, rj, rot(dr) * qi, qj) - u(ri, rj, rot(-dr) * qi, qj)) / (2.0 * h_r);
        out[3][k] = -(u(ri, rj, qi, rot(dr) * qj) - u(ri, rj, qi, rot(-dr) * qj)) / (2.0 * h_r);
    }
    out
}

/// |g_fd − g_engine| over the 12 components, forces scaled by L to N·m, and |g_engine|.
fn gradient_mismatch(s: &BeamSection, cfg: &Config, h_x: f64, h_r: f64) -> (f64, f64) {
    let load = cfg.bond.load(s, &cfg.ri, &cfg.rj, &cfg.qi, &cfg.qj);
    let engine = [-load.force_j, load.force_j, load.torque[0], load.torque[1]];
    let fd = fd_gradient(s, cfg, h_x, h_r);
    let scale = [L, L, 1.0, 1.0];
    let diff: f64 = (0..4).map(|k| ((fd[k] - engine[k]) * scale[k]).norm_squared()).sum::<f64>().sqrt();
    let norm: f64 = (0..4).map(|k| (engine[k] * scale[k]).norm_squared()).sum::<f64>().sqrt();
    (diff, norm)
}

#[test]
fn planar_bending_and_stretch_are_the_exact_gradient_of_the_energy() {
    // In one plane (bending about ẑ, stretch and displacement in x–y, reference direction ŷ in
    // the plane, no twist) φ_p = (α_p − β) ẑ holds exactly, with β the chord angle, so the law
    // of §2.2 is the exact gradient of U_b at any angle, here up to 0.05 rad. The only error is
    // the central difference: truncation ~ (h/θ)² ≲ 1e-8 and round-off ε_mach·U/h, largest for
    // the position steps h = 1e-8·L: ~1e-16·θ·L/h ≈ 1e-9 (measured worst 6e-9). A wrong shear
    // or moment factor would show as an O(1) mismatch. The same holds in the x–z plane
    // (reference ŷ normal to it).
    // The shear-flexible element (Φ = 1) has the energy EI/L·(½a(θ_i² + θ_j²) + b·θ_iθ_j) with
    // its own a, b, and must be its exact gradient too.
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut worst = 0.0f64;
    for (plane_normal, s) in [Vec3::z(), Vec3::y()]
        .into_iter()
        .flat_map(|n| [(n, section(6.0)), (n, section(6.0).with_shear_flexibility(1.0))])
    {
        let in_plane = plane_normal.cross(&Vec3::x());
        for _ in 0..50 {
            let bond = Bond::canonical();
            let r = |rng: &mut ChaCha8Rng| 2.0 * rng.random::<f64>() - 1.0;
            let rj = Vec3::new(L * (1.0 + 1e-3 * r(&mut rng)), 0.0, 0.0) + in_plane * (0.05 * L * r(&mut rng));
            let qi = rot(plane_normal * (0.05 * r(&mut rng)));
            let qj = rot(plane_normal * (0.05 * r(&mut rng)));
            let cfg = Config { bond, ri: Vec3::zeros(), rj, qi, qj };
            let (diff, norm) = gradient_mismatch(&s, &cfg, 1e-8 * L, 1e-6);
            worst = worst.max(diff / norm);
        }
    }
    println!("planar: worst |∇U + load|/|load| = {worst:.2e}");
    assert!(worst < 1e-7, "planar gradient mismatch {worst:e}");
}

#[test]
fn three_dimensional_law_is_the_energy_gradient_to_first_order() {
    // Out of one plane the co-rotational law is the gradient of U_b only to first order in the
    // end angles: e.g. a rotation δ of end i about x̂ turns φ_i into φ_i + δ x̂ × φ_i, which
    // changes the bending energy by 2EI/L·φ_j·(x̂ × φ_i)·δ, a torque O(EI/L·θ²) that the law
    // leaves out (likewise for the θ-dependence of the twist angle). So the absolute mismatch is
    // O(EI/L·θ²), the relative one O(θ). We check the constant of that bound and that the
    // mismatch falls by ~100 when all angles (and stretches) fall by 10, which rules out a
    // first-order error (a wrong prefactor gives a mismatch ∝ θ, relative O(1)).
    let s = section(6.0);
    let c = closed();
    let measure = |angle: f64| {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut worst_abs = 0.0f64;
        let mut worst_rel = 0.0f64;
        for _ in 0..200 {
            let cfg = random_config(&mut rng, angle, 0.1 * angle);
            let (diff, norm) = gradient_mismatch(&s, &cfg, 1e-4 * angle * L, 1e-4 * angle);
            worst_abs = worst_abs.max(diff / (c.ei_l * angle * angle));
            worst_rel = worst_rel.max(diff / norm);
        }
        (worst_abs, worst_rel)
    };
    let (abs_big, rel_big) = measure(1e-2);
    let (abs_small, rel_small) = measure(1e-3);
    println!("3D, θ = 1e-2: mismatch/(EI/L·θ²) = {abs_big:.3}, relative {rel_big:.2e}");
    println!("3D, θ = 1e-3: mismatch/(EI/L·θ²) = {abs_small:.3}, relative {rel_small:.2e}");
    // Same seed and directions at both amplitudes: the normalised constant must agree (second
    // order) and stay O(1); with ~4 rotations of size θ the bound 2EI/L·|φ||φ|·few ≲ 20·EI/L·θ².
    assert!(abs_big < 20.0 && abs_small < 20.0);
    assert!((abs_big / abs_small - 1.0).abs() < 0.2, "mismatch not second order: {abs_big} vs {abs_small}");
    assert!(rel_small < 10.0 * 1e-3 && rel_big < 10.0 * 1e-2);
}

#[test]
fn failure_criterion_combines_both_terms() {
    // (ε/ε_th)² + max(θ_i, θ_j)/θ_th ≥ 1 (§3), evaluated on prescribed deformations.
    let b = Bond::canonical();
    let (eps_th, theta_th) = (0.02, 0.05);
    let at = |eps: f64, theta_i: f64, theta_j: f64| {
        let def = b.def(
            &Vec3::zeros(),
            &Vec3::new(L * (1.0 + eps), 0.0, 0.0),
            &rot(Vec3::new(0.0, theta_i, 0.0)),
            &rot(Vec3::new(0.0, 0.0, theta_j)),
        );
        beam::failure_terms(&def, eps_th, theta_th, &FailureRule::AS_PRINTED)
    };
    let t = at(0.6 * eps_th, 0.3 * theta_th, -0.65 * theta_th);
    assert!((t.strain_term - 0.36).abs() < 1e-12 && (t.bending_term - 0.65).abs() < 1e-12, "{t:?}");
    assert!(t.fails());
    assert!(!at(0.6 * eps_th, 0.0, 0.63 * theta_th).fails());
    assert!(!at(0.0, 0.0, 0.0).fails());
}

// ---------------------------------------------------------------------------------------------
// Failure in a running simulation.

const EPS_TH: f64 = 0.02;
const THETA_TH: f64 = 0.05236;
/// The `[failure]` lines of the printed rule.
const SYMMETRIC: &str = r#"compression = "symmetric""#;

/// Two spheres of diameter L, bonded, with loads on each; Verlet; viscous relaxation at
/// `damping_per_s`. Returns the simulation with dt = `dt_fraction` × the critical step.
fn two_particle_sim(
    failure_toml: &str,
    fixed_i: bool,
    load_i: ([f64; 3], [f64; 3]),
    load_j: ([f64; 3], [f64; 3]),
    damping_per_s: f64,
    dt_fraction: f64,
) -> Simulation {
    let text = |dt: f64| {
        format!(
            r#"
name = "beam-failure"
[particles]
[[particles.sphere]]
radius_m = {r}
position_m = [0.0, 0.0, 0.0]
fixed = {fixed_i}
force_n = {fi:?}
torque_n_m = {ti:?}
[[particles.sphere]]
radius_m = {r}
position_m = [{L}, 0.0, 0.0]
force_n = {fj:?}
torque_n_m = {tj:?}
[[beams.beam]]
i = 0
j = 1
strain_threshold = {EPS_TH}
bending_threshold_rad = {THETA_TH}
[material]
beam_youngs_modulus_pa = {E}
beam_shear_modulus_pa = {G}
beam_diameter_m = {D}
[failure]
{failure_toml}
[interactions]
particle_contact = false
plate_contact = false
beam_failure = true
background_damping_per_s = {damping_per_s}
[target]
kind = "none"
[integrator]
scheme = "verlet"
time_step_s = {dt:e}
"#,
            r = 0.5 * L,
            fi = load_i.0,
            ti = load_i.1,
            fj = load_j.0,
            tj = load_j.1,
        )
    };
    let probe = scene::build(&Scene::from_toml(&text(1e-12), "probe").unwrap()).unwrap();
    let dt = dt_fraction * probe.critical_time_step_s;
    let built = scene::build(&Scene::from_toml(&text(dt), "beam-failure").unwrap()).unwrap();
    Simulation::new(built.physics, built.particles, built.beams, built.loads)
}

fn current_def(sim: &Simulation) -> BeamDeformation {
    let p = &sim.particles;
    let b = &sim.beams;
    beam::deformation(
        &p.pos[0],
        &p.pos[1],
        &rotation_matrix(&p.quat[0]),
        &rotation_matrix(&p.quat[1]),
        &b.axis_body[0],
        &b.ref_body[0],
        b.rest_length[0],
    )
}

/// Steps until the beam fails (or `max_steps`), checking after every step that the criterion
/// evaluated on the state is below 1 while the beam holds: with Verlet the forces (and the
/// failure check) are evaluated at the drifted positions and orientations, which the kick leaves
/// unchanged, so the state after a step is exactly what the criterion saw. Returns the failure
/// record with the criterion values of the last intact state and of the failure state.
struct Broke {
    record: sonofrag::engine::simulation::BeamFailure,
    before: BeamDeformation,
    at: BeamDeformation,
}

fn run_to_failure(sim: &mut Simulation, rule: &FailureRule, max_steps: u64) -> Option<Broke> {
    let mut before = current_def(sim);
    for _ in 0..max_steps {
        sim.step().unwrap();
        let at = current_def(sim);
        let terms = beam::failure_terms(&at, EPS_TH, THETA_TH, rule);
        if let Some(record) = sim.failures.first().copied() {
            assert_eq!(record.step, sim.step);
            assert!(!sim.beams.intact[0]);
            assert!(terms.fails(), "engine broke the beam below the criterion: {terms:?}");
            assert!(
                (record.strain - at.strain).abs() <= 1e-15,
                "record strain {} vs state {}",
                record.strain,
                at.strain
            );
            return Some(Broke { record, before, at });
        }
        assert!(!terms.fails(), "step {}: criterion {terms:?} ≥ 1 but the beam holds", sim.step);
        before = at;
    }
    None
}

/// Single-particle estimate for the damping: ω = √(k/m) with k = EA/L (axial) and m the sphere
/// mass; c = 4ω makes the motion overdamped, so the strain creeps monotonically through the
/// threshold and each step's strain increment is a small fraction of ε_th.
fn axial_omega() -> f64 {
    let m = 3000.0 * 4.0 / 3.0 * std::f64::consts::PI * (0.5 * L).powi(3);
    (closed().ea_l / m).sqrt()
}

#[test]
fn tension_breaks_at_strain_threshold_within_one_step() {
    let c = closed();
    // Static strain 1.5 ε_th, so the beam must cross ε_th on its way there.
    let f = 1.5 * EPS_TH * c.ea_l * L;
    let mut sim =
        two_particle_sim(SYMMETRIC, true, ([0.0; 3], [0.0; 3]), ([f, 0.0, 0.0], [0.0; 3]), 4.0 * axial_omega(), 0.2);
    let broke = run_to_failure(&mut sim, &FailureRule::AS_PRINTED, 20_000).expect("the beam must break");
    let increment = broke.at.strain - broke.before.strain;
    println!(
        "tension: broke at step {} with ε = {:.6e} (ε_th = {EPS_TH}), previous step ε = {:.6e}, increment {:.2e}",
        broke.record.step, broke.at.strain, broke.before.strain, increment
    );
    assert_eq!(broke.record.mode, FailureMode::Strain);
    assert_eq!(broke.record.bending_term, 0.0);
    assert!(increment > 0.0 && increment < 0.05 * EPS_TH, "loading too fast to call quasi-static");
    assert!(broke.before.strain < EPS_TH && broke.at.strain >= EPS_TH);
    assert!(broke.at.strain - EPS_TH <= increment);
    // The released energy is booked: ½EA·l0·ε² at the failure strain.
    let released = 0.5 * c.ea_l * L * L * broke.at.strain.powi(2);
    assert!(rel(broke.record.energy_j, released) < 1e-9);
    assert!(rel(sim.energies().breakage_dissipated_j, released) < 1e-9);
}

#[test]
fn bending_breaks_at_angle_threshold_within_one_step() {
    let c = closed();
    // Equal and opposite torques about ẑ on two free spheres: the antisymmetric mode φ_i = −φ_j,
    // in which φ_i + φ_j = 0, so there is no shear force and no stretch: pure bending with
    // T = 2EI/L·θ, θ = |φ_i| = |φ_j|. Static angle 1.5 θ_th. ω = √(2EI/L / I_sphere).
    let t = 1.5 * THETA_TH * c.k2;
    let m = 3000.0 * 4.0 / 3.0 * std::f64::consts::PI * (0.5 * L).powi(3);
    let omega = (c.k2 / (0.4 * m * (0.5 * L).powi(2))).sqrt();
    let mut sim =
        two_particle_sim(SYMMETRIC, false, ([0.0; 3], [0.0, 0.0, -t]), ([0.0; 3], [0.0, 0.0, t]), 4.0 * omega, 0.2);
    let broke = run_to_failure(&mut sim, &FailureRule::AS_PRINTED, 20_000).expect("the beam must break");
    let theta = |d: &BeamDeformation| d.phi[0].norm().max(d.phi[1].norm());
    let increment = theta(&broke.at) - theta(&broke.before);
    println!(
        "bending: broke at step {} with θ = {:.6e} (θ_th = {THETA_TH}), previous θ = {:.6e}, ε = {:e}",
        broke.record.step,
        theta(&broke.at),
        theta(&broke.before),
        broke.at.strain
    );
    assert_eq!(broke.record.mode, FailureMode::Bending);
    assert!(broke.at.strain.abs() < 1e-12 && broke.record.strain_term < 1e-18, "not pure bending");
    assert!((broke.at.phi[0] + broke.at.phi[1]).norm() < 1e-12 * theta(&broke.at), "not antisymmetric");
    assert!(increment > 0.0 && increment < 0.05 * THETA_TH);
    assert!(theta(&broke.before) < THETA_TH && theta(&broke.at) >= THETA_TH);
    assert!(theta(&broke.at) - THETA_TH <= increment);
}

#[test]
fn compression_breaks_only_under_the_symmetric_rule() {
    let c = closed();
    let f = -1.5 * EPS_TH * c.ea_l * L;
    let load_j = ([f, 0.0, 0.0], [0.0; 3]);
    let mut sim = two_particle_sim(SYMMETRIC, true, ([0.0; 3], [0.0; 3]), load_j, 4.0 * axial_omega(), 0.2);
    let broke = run_to_failure(&mut sim, &FailureRule::AS_PRINTED, 20_000).expect("symmetric: must break");
    let increment = broke.before.strain - broke.at.strain;
    println!(
        "compression, symmetric: broke at step {} with ε = {:.6e}, previous {:.6e}",
        broke.record.step, broke.at.strain, broke.before.strain
    );
    assert!(broke.before.strain > -EPS_TH && broke.at.strain <= -EPS_TH);
    assert!(-EPS_TH - broke.at.strain <= increment && increment < 0.05 * EPS_TH);

    // Tension only: the same load compresses the beam to its static −1.5 ε_th and it holds.
    let mut sim = two_particle_sim(
        r#"compression = "tension_only""#,
        true,
        ([0.0; 3], [0.0; 3]),
        load_j,
        4.0 * axial_omega(),
        0.2,
    );
    assert!(run_to_failure(&mut sim, &FailureRule::TENSION_ONLY, 3000).is_none());
    let def = current_def(&sim);
    println!("compression, tension_only: final ε = {:.9e} (static {:.9e})", def.strain, -1.5 * EPS_TH);
    assert!(sim.beams.intact[0]);
    // The slow overdamped root −0.27ω gives e^{-0.27·ω·dt·3000} ≪ 1e-6 after 3000 steps.
    assert!(rel(def.strain, -1.5 * EPS_TH) < 1e-6, "not at rest: ε = {}", def.strain);
    assert_eq!(beam::failure_terms(&def, EPS_TH, THETA_TH, &FailureRule::TENSION_ONLY).strain_term, 0.0);
    assert!(beam::failure_terms(&def, EPS_TH, THETA_TH, &FailureRule::AS_PRINTED).fails());
}

#[test]
fn a_separate_compressive_threshold_breaks_at_r_times_the_strain_threshold() {
    // failure.compression = "separate", r = 4: ε_eff = ε/4 in compression. A static load of
    // −1.5 ε_th (ε_eff = −0.375 ε_th, strain term 0.14) holds; −5 ε_th breaks as ε crosses −4 ε_th,
    // within one step's increment, as the tension test crosses +ε_th.
    let c = closed();
    let separate = r#"compression = "separate"
compressive_threshold_ratio = 4.0"#;
    let rule = FailureRule::AS_PRINTED.with_compression(sonofrag::engine::beam::CompressionRule::Separate, 4.0);
    let load = |eps: f64| ([-eps * EPS_TH * c.ea_l * L, 0.0, 0.0], [0.0; 3]);
    let mut sim = two_particle_sim(separate, true, ([0.0; 3], [0.0; 3]), load(1.5), 4.0 * axial_omega(), 0.2);
    assert!(run_to_failure(&mut sim, &rule, 3000).is_none());
    let def = current_def(&sim);
    assert!(rel(def.strain, -1.5 * EPS_TH) < 1e-6, "not at rest: ε = {}", def.strain);
    let terms = beam::failure_terms(&def, EPS_TH, THETA_TH, &rule);
    // (1.5/4)² = 0.140625, to the relaxation's 1e-6.
    assert!((terms.strain_term - 0.140625).abs() < 1e-5, "{terms:?}");

    let mut sim = two_particle_sim(separate, true, ([0.0; 3], [0.0; 3]), load(5.0), 4.0 * axial_omega(), 0.2);
    let broke = run_to_failure(&mut sim, &rule, 40_000).expect("r = 4: must break beyond −4 ε_th");
    let increment = broke.before.strain - broke.at.strain;
    println!("separate r = 4: broke at ε = {:.6e}, previous {:.6e}", broke.at.strain, broke.before.strain);
    assert!(broke.before.strain > -4.0 * EPS_TH && broke.at.strain <= -4.0 * EPS_TH);
    assert!(increment > 0.0 && increment < 0.05 * EPS_TH);
    assert_eq!(broke.record.mode, FailureMode::Strain);
}

#[test]
fn bending_readings_on_prescribed_deformations() {
    // φ_i = φ_j = θ about ŷ: an S-shaped beam (the chord turned against both ends alike);
    // φ_i = −φ_j = θ: a pure bend. The chord reading counts θ for both; the relative reading
    // counts |φ_i − φ_j|: 0 and 2θ. The gate drops the term of a compressed beam only.
    let b = Bond::canonical();
    let (eps_th, theta_th, theta) = (0.02, 0.05, 0.01);
    let def = |eps: f64, sign_j: f64| {
        b.def(
            &Vec3::zeros(),
            &Vec3::new(L * (1.0 + eps), 0.0, 0.0),
            &rot(Vec3::new(0.0, theta, 0.0)),
            &rot(Vec3::new(0.0, sign_j * theta, 0.0)),
        )
    };
    let relative = FailureRule { bending: BendingMeasure::Relative, ..FailureRule::AS_PRINTED };
    let gated = FailureRule { bending_in_compression: false, ..FailureRule::AS_PRINTED };
    let term = |d: &BeamDeformation, r: &FailureRule| beam::failure_terms(d, eps_th, theta_th, r).bending_term;
    // Round-off of the angle series (8 ulp of θ, `beam` unit tests) over θ_th.
    let tol = 1e-12;
    let (s_shape, bend) = (def(0.0, 1.0), def(0.0, -1.0));
    assert!((term(&s_shape, &FailureRule::AS_PRINTED) - theta / theta_th).abs() < tol);
    assert!(term(&s_shape, &relative).abs() < tol);
    assert!((term(&bend, &FailureRule::AS_PRINTED) - theta / theta_th).abs() < tol);
    assert!((term(&bend, &relative) - 2.0 * theta / theta_th).abs() < tol);
    // The gate: the same bend stretched by +0.1 ε_th counts, compressed by −0.1 ε_th does not;
    // the strain term is untouched by it.
    let (stretched, compressed) = (def(0.1 * eps_th, -1.0), def(-0.1 * eps_th, -1.0));
    assert!((term(&stretched, &gated) - theta / theta_th).abs() < tol);
    assert_eq!(term(&compressed, &gated), 0.0);
    let t = beam::failure_terms(&compressed, eps_th, theta_th, &gated);
    assert!((t.strain_term - 0.01).abs() < 1e-9, "{t:?}");
    // A compressed beam bent past θ_th breaks under the printed rule, and holds behind the gate.
    let big = b.def(
        &Vec3::zeros(),
        &Vec3::new(L * (1.0 - 0.5 * eps_th), 0.0, 0.0),
        &rot(Vec3::new(0.0, 1.2 * theta_th, 0.0)),
        &rot(Vec3::new(0.0, -1.2 * theta_th, 0.0)),
    );
    assert!(beam::failure_terms(&big, eps_th, theta_th, &FailureRule::AS_PRINTED).fails());
    assert!(!beam::failure_terms(&big, eps_th, theta_th, &gated).fails());
}

#[test]
fn the_scene_spells_the_failure_readings() {
    // [failure] keys → the engine's rule: a compression reading, its ratio, the bending measure
    // and gate; "separate" needs its ratio and the others refuse one.
    let rule = |failure: &str| {
        let text = format!(
            "name = \"rule\"\n[particles]\n[[particles.sphere]]\nradius_m = 1e-3\nposition_m = [0.0, 0.0, 0.0]\n\
             [target]\nkind = \"none\"\n[failure]\n{failure}\n"
        );
        scene::build(&Scene::from_toml(&text, "rule").unwrap()).map(|b| b.physics.beams.and_then(|bp| bp.failure))
    };
    let separate = rule(
        "compression = \"separate\"\ncompressive_threshold_ratio = 8.0\nbending_measure = \"relative\"\nbending_in_compression = false",
    );
    let got = separate.ok().flatten().unwrap();
    assert_eq!(got.compressive_ratio_inv, 0.125);
    assert_eq!(got.bending, BendingMeasure::Relative);
    assert!(!got.bending_in_compression);
    assert_eq!(rule("compression = \"tension_only\"").ok().flatten().unwrap(), FailureRule::TENSION_ONLY);
    assert_eq!(rule("").ok().flatten().unwrap(), FailureRule::AS_PRINTED);
    let missing = rule("compression = \"separate\"").err().expect("a ratio is needed").to_string();
    assert!(missing.contains("failure.compressive_threshold_ratio") && missing.contains("absent"), "{missing}");
    let stray = rule("compressive_threshold_ratio = 2.0").err().expect("no ratio for symmetric").to_string();
    assert!(stray.contains("failure.compressive_threshold_ratio") && stray.contains("2"), "{stray}");
    let bad = rule("compression = \"separate\"\ncompressive_threshold_ratio = -1.0").err().unwrap().to_string();
    assert!(bad.contains("a finite number > 0"), "{bad}");
}
