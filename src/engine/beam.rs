//! Euler–Bernoulli beams between particle centres (model.md §2) and their failure rule (§3).
//!
//! The beam is co-rotational: its axis x̂ follows the current chord, so only the end rotations
//! relative to the chord and the relative twist remain as deformations (§2.2). With φ_p the
//! rotation vector that turns x̂ onto end p's attached copy of the axis (§2.4), the law of §2.2
//! reads, frame-free,
//!
//!   F_i = s·EI/(l0·l) · x̂ × (φ_i + φ_j),   F_j = −F_i + (axial)
//!   T_i = −EI/l0 · (a·φ_i + b·φ_j) + GJ/l0 · Δθˣ x̂
//!   T_j = −EI/l0 · (b·φ_i + a·φ_j) − GJ/l0 · Δθˣ x̂
//!
//! with (a, b, s) = (4, 2, 6) for the Euler–Bernoulli element. A shear-flexible (Timoshenko)
//! element with Φ = 12EI/(κGAL²) has (a, b, s) = ((4+Φ)/(1+Φ), (2−Φ)/(1+Φ), 6/(1+Φ)) (model.md
//! §2.2); Φ = 1 gives s = 3, [C08] Eq. 3's printed shear force, in an element that keeps moment
//! balance (a + b = s), see docs/decisions.md "Calibration".
//!
//! where s is the shear prefactor: 6 (Φ = 0) is the energy-consistent value (Σ moments then vanish
//! exactly, and for deformation in one plane the strain energy below is the exact potential of
//! these forces), 3 is [C08] Eq. 3 as printed. Out of plane, rotating one end about the chord
//! changes φ_i·φ_j, a term of second order in the angles that the small-angle law of §2.2 leaves
//! out: the law is then the energy gradient to first order only (tests/beam_single.rs measures
//! the mismatch at 6·EI/L·θ²), which shows as an energy drift linear in the deformation
//! amplitude in undamped 3D runs (tests/conservation.rs). The y–z components of φ in §2.2 only enter through φ_i + φ_j, |φ|² and φ_i·φ_j, so no
//! beam frame has to be carried for bending; the reference directions u_p are needed for torsion.
//!
//! The kernel is written once over a number type `Lane` (`engine::lanes`): the functions without
//! `_lanes` are its scalar case, and the beam pass runs it on four beams per AVX register, with
//! the same bits.

use super::lanes::{Lane, M3, V3};
use super::math::{Mat3, Vec3};

/// Cross-section and moduli shared by all beams (model.md §2.3, §5).
#[derive(Clone, Copy, Debug)]
pub struct BeamSection {
    /// E_b·A \[N].
    pub axial_rigidity_n: f64,
    /// E_b·I \[N·m²].
    pub bending_rigidity_n_m2: f64,
    /// G_b·J \[N·m²].
    pub torsional_rigidity_n_m2: f64,
    /// Shear-force prefactor s: 6 for Euler–Bernoulli, 3 as printed in [C08] Eq. 3, 6/(1+Φ) for a
    /// shear-flexible element.
    pub shear_prefactor: f64,
    /// End-moment coefficients a (own end) and b (far end): T_i = −EI/l0·(a·φ_i + b·φ_j).
    /// (4, 2) for Euler–Bernoulli; ((4+Φ)/(1+Φ), (2−Φ)/(1+Φ)) with shear flexibility Φ.
    pub moment_near: f64,
    pub moment_far: f64,
}

impl BeamSection {
    /// A circular section of diameter `d` with moduli E and G.
    pub fn circular(diameter_m: f64, youngs_modulus_pa: f64, shear_modulus_pa: f64, shear_prefactor: f64) -> Self {
        let pi = std::f64::consts::PI;
        let area = pi * diameter_m.powi(2) / 4.0;
        let second_moment = pi * diameter_m.powi(4) / 64.0;
        let polar_moment = 2.0 * second_moment;
        Self {
            axial_rigidity_n: youngs_modulus_pa * area,
            bending_rigidity_n_m2: youngs_modulus_pa * second_moment,
            torsional_rigidity_n_m2: shear_modulus_pa * polar_moment,
            shear_prefactor,
            moment_near: 4.0,
            moment_far: 2.0,
        }
    }

    /// The same section with the shear flexibility Φ = 12EI/(κGAL²) of a Timoshenko element
    /// (model.md §2.2), one Φ for all beams. It scales the shear prefactor by 1/(1+Φ) and sets
    /// the end-moment coefficients, so a balanced section (s = 6) stays balanced; Φ = 0 changes
    /// nothing.
    pub fn with_shear_flexibility(self, phi: f64) -> Self {
        let inv = 1.0 / (1.0 + phi);
        Self {
            shear_prefactor: self.shear_prefactor * inv,
            moment_near: (4.0 + phi) * inv,
            moment_far: (2.0 - phi) * inv,
            ..self
        }
    }

    /// Whether the end moments balance the shear couple, a + b = s: then Σ moments vanish, angular
    /// momentum is conserved and the linearised law is symmetric (model.md §2.2).
    pub fn is_moment_balanced(&self) -> bool {
        (self.moment_near + self.moment_far - self.shear_prefactor).abs() <= 1e-12 * self.shear_prefactor.abs()
    }
}

/// The deformation of one beam in its current configuration.
#[derive(Clone, Copy, Debug)]
pub struct BeamDeformation {
    /// Current chord direction x̂ (i → j).
    pub axis: Vec3,
    /// Current length l \[m].
    pub length_m: f64,
    /// Axial strain ε = (l − l0)/l0.
    pub strain: f64,
    /// End rotations relative to the chord, rotation vectors ⊥ x̂ \[rad]; |φ_p| is θ_p of §2.4.
    pub phi: [Vec3; 2],
    /// θ_p² = |φ_p|² \[rad²], from the same series as φ, so that the failure rule takes one
    /// square root per beam instead of two.
    pub theta_sq_rad2: [f64; 2],
    /// Twist of end j relative to end i about x̂ \[rad].
    pub twist_rad: f64,
    /// 1/l \[1/m] and 1/l0 \[1/m], computed once here so that [`load`] needs no division.
    pub inv_length_per_m: f64,
    pub inv_rest_length_per_m: f64,
}

/// The forces and torques a beam puts on its two ends, lab frame.
#[derive(Clone, Copy, Debug, Default)]
pub struct BeamLoad {
    /// Force on end j \[N]; end i gets the opposite.
    pub force_j: Vec3,
    /// Torques on end i and end j \[N·m].
    pub torque: [Vec3; 2],
}

/// Largest tan² for which the series below replaces `atan2`: tan² ≤ 2.5·10⁻³ (angles below
/// 2.86°, far beyond what an intact beam reaches before the rule of §3 breaks it).
const SERIES_MAX_TAN2: f64 = 2.5e-3;

/// atan(t)/t for t² ≤ [`SERIES_MAX_TAN2`]: Σ (−1)^k t^{2k}/(2k+1) to k = 5. The first term left
/// out, t¹²/13, is below 2·10⁻¹⁷ relative there, under one ulp, so this agrees with libm's atan to
/// round-off (the unit test below checks it against `f64::atan2`). Estrin's scheme keeps the
/// dependency chain three multiply–adds deep: the beam kernel needs three such angles per beam
/// per step (model.md §2.4), and their latency, not the arithmetic, bounded it.
#[inline(always)]
fn atan_over_tan<L: Lane>(z: L) -> L {
    let z2 = z * z;
    let z4 = z2 * z2;
    let c = L::splat;
    let p01 = c(1.0) - z * c(1.0 / 3.0);
    let p23 = c(1.0 / 5.0) - z * c(1.0 / 7.0);
    let p45 = c(1.0 / 9.0) - z * c(1.0 / 11.0);
    p01 + z2 * p23 + z4 * p45
}

/// The rotation vector that turns the direction of `d` onto the unit vector `e`, x̂ × e·θ/sin θ
/// with x̂ = d/|d|, and θ² (§2.4). |d| cancels: x̂ × e·θ/sin θ = (d × e)·(atan t/t)/(d·e) with
/// t = |d × e|/(d·e) = tan θ, so neither a square root nor a normalisation is on this path.
/// Every lane takes the series, without a branch (so that the lanes stay in one vector); the
/// returned [`ExactAngle`] redoes, after the vector part, the rare lane outside its range.
#[inline(always)]
fn rotation_between<L: Lane>(d: &V3<L>, e: &V3<L>) -> (V3<L>, L, ExactAngle<L>) {
    let s_vec = d.cross(e);
    let s2 = s_vec.norm_squared();
    let c = d.dot(e);
    let inv_c = L::splat(1.0) / c;
    let z = s2 * inv_c * inv_c;
    let a = atan_over_tan(z);
    // θ = atan t = t·a, so θ² = z·a².
    (s_vec.scale(a * inv_c), z * a * a, ExactAngle { s_vec, s2, c })
}

/// What [`rotation_between`] needs to redo a lane with `atan2`.
#[derive(Clone, Copy)]
struct ExactAngle<L: Lane> {
    s_vec: V3<L>,
    s2: L,
    c: L,
}

impl<L: Lane> ExactAngle<L> {
    /// Replaces the series result of every lane outside the series' range. The test is one
    /// vector comparison; the rare lanes it finds are redone out of line (`exact_rotation`), so
    /// that the kernel's hot loop stays small (docs/performance.md).
    #[inline(always)]
    fn fix(&self, phi: &mut V3<L>, theta2: &mut L) {
        let outside = outside_series(self.c, self.s2);
        if outside == 0 {
            return;
        }
        for l in 0..L::WIDTH {
            if (outside >> l) & 1 == 1 {
                let (p, t2) = exact_rotation(self.s_vec.lane(l), self.s2.get(l), self.c.get(l));
                phi.set_lane(l, p);
                theta2.set(l, t2);
            }
        }
    }
}

/// The lanes for which the series is not used: bit `l` set where !(c > 0 and t²·c² ≤
/// [`SERIES_MAX_TAN2`]·c²), NaN included, with t²·c² = `s2` (the scalar test, lane by lane).
#[inline(always)]
fn outside_series<L: Lane>(c: L, s2: L) -> u32 {
    let inside = c.gt_mask(L::splat(0.0)) & s2.le_mask(L::splat(SERIES_MAX_TAN2) * c * c);
    !inside & L::ALL
}

/// φ and θ² of one lane by `atan2`, for an angle outside the series' range.
#[cold]
#[inline(never)]
fn exact_rotation(s_vec: Vec3, s2: f64, c: f64) -> (Vec3, f64) {
    let s = s2.sqrt();
    let theta = s.atan2(c);
    // θ/|d × e| → 1/(d·e) as the angle → 0; below 1e-8 relative the series error is < 1e-16.
    let scale = if s > 1e-8 * c.abs() { theta / s } else { 1.0 / c };
    (s_vec * scale, theta * theta)
}

/// The twist of one lane by `atan2`, outside the series' range.
#[cold]
#[inline(never)]
fn exact_twist(y: f64, x: f64) -> f64 {
    y.atan2(x)
}

/// The deformation of beams side by side, one per lane of `L` (the lanes of [`BeamDeformation`]).
#[derive(Clone, Copy, Debug)]
pub struct BeamDeformationLanes<L: Lane> {
    pub axis: V3<L>,
    pub length_m: L,
    pub strain: L,
    pub phi: [V3<L>; 2],
    pub theta_sq_rad2: [L; 2],
    pub twist_rad: L,
    pub inv_length_per_m: L,
    pub inv_rest_length_per_m: L,
}

impl BeamDeformationLanes<f64> {
    /// One scalar deformation as the single lane of `f64`.
    fn one(d: &BeamDeformation) -> Self {
        let v = |v: Vec3| V3::gather(|_| v);
        Self {
            axis: v(d.axis),
            length_m: d.length_m,
            strain: d.strain,
            phi: d.phi.map(v),
            theta_sq_rad2: d.theta_sq_rad2,
            twist_rad: d.twist_rad,
            inv_length_per_m: d.inv_length_per_m,
            inv_rest_length_per_m: d.inv_rest_length_per_m,
        }
    }
}

impl<L: Lane> BeamDeformationLanes<L> {
    #[inline(always)]
    pub fn lane(&self, l: usize) -> BeamDeformation {
        BeamDeformation {
            axis: self.axis.lane(l),
            length_m: self.length_m.get(l),
            strain: self.strain.get(l),
            phi: [self.phi[0].lane(l), self.phi[1].lane(l)],
            theta_sq_rad2: [self.theta_sq_rad2[0].get(l), self.theta_sq_rad2[1].get(l)],
            twist_rad: self.twist_rad.get(l),
            inv_length_per_m: self.inv_length_per_m.get(l),
            inv_rest_length_per_m: self.inv_rest_length_per_m.get(l),
        }
    }
}

/// Geometry of beams at their current state, one per lane, each as [`deformation`].
#[inline(always)]
pub fn deformation_lanes<L: Lane>(
    pos_i: &V3<L>,
    pos_j: &V3<L>,
    rot_i: &M3<L>,
    rot_j: &M3<L>,
    axis_body: &[V3<L>; 2],
    ref_body: &[V3<L>; 2],
    rest_length_m: L,
) -> BeamDeformationLanes<L> {
    let d = *pos_j - *pos_i;
    let l2 = d.norm_squared();
    let length = l2.sqrt();
    let (mut phi_i, mut theta2_i, exact_i) = rotation_between(&d, &rot_i.mul_vec(&axis_body[0]));
    let (mut phi_j, mut theta2_j, exact_j) = rotation_between(&d, &rot_j.mul_vec(&axis_body[1]));
    // Twist: the angle from a = w_i − x̂(x̂·w_i) to b = w_j − x̂(x̂·w_j) about x̂, w_p = R_p u_p.
    // x̂·(a × b) = x̂·(w_i × w_j) since a and b differ from w_p by multiples of x̂, and
    // a·b = w_i·w_j − (x̂·w_i)(x̂·w_j); scaled by l² > 0 both keep the angle's atan2:
    // atan2(|d|·d·(w_i × w_j), l²·w_i·w_j − (d·w_i)(d·w_j)). No projection, one division.
    let wi = rot_i.mul_vec(&ref_body[0]);
    let wj = rot_j.mul_vec(&ref_body[1]);
    let y = length * d.dot(&wi.cross(&wj));
    let x = l2 * wi.dot(&wj) - d.dot(&wi) * d.dot(&wj);
    let t = y / x;
    let mut twist = t * atan_over_tan(t * t);
    let inv_l0 = L::splat(1.0) / rest_length_m;
    let inv_length = L::splat(1.0) / length;
    // The branches last, so that everything above is one stretch of vector code.
    exact_i.fix(&mut phi_i, &mut theta2_i);
    exact_j.fix(&mut phi_j, &mut theta2_j);
    let outside = outside_series(x, y * y);
    if outside != 0 {
        for l in 0..L::WIDTH {
            if (outside >> l) & 1 == 1 {
                twist.set(l, exact_twist(y.get(l), x.get(l)));
            }
        }
    }
    BeamDeformationLanes {
        axis: d.scale(inv_length),
        length_m: length,
        strain: (length - rest_length_m) * inv_l0,
        phi: [phi_i, phi_j],
        theta_sq_rad2: [theta2_i, theta2_j],
        twist_rad: twist,
        inv_length_per_m: inv_length,
        inv_rest_length_per_m: inv_l0,
    }
}

/// Geometry of one beam at its current state. `rot_*` map body to lab; `axis_body` and
/// `ref_body` are the beam's stored n_p and u_p (§2.4).
#[inline(always)]
pub fn deformation(
    pos_i: &Vec3,
    pos_j: &Vec3,
    rot_i: &Mat3,
    rot_j: &Mat3,
    axis_body: &[Vec3; 2],
    ref_body: &[Vec3; 2],
    rest_length_m: f64,
) -> BeamDeformation {
    let v = |v: &Vec3| V3::<f64>::gather(|_| *v);
    let m = |m: &Mat3| M3::<f64>::gather(|_| *m);
    deformation_lanes(
        &v(pos_i),
        &v(pos_j),
        &m(rot_i),
        &m(rot_j),
        &[v(&axis_body[0]), v(&axis_body[1])],
        &[v(&ref_body[0]), v(&ref_body[1])],
        rest_length_m,
    )
    .lane(0)
}

/// The loads of beams side by side, one per lane, by component.
#[derive(Clone, Copy, Debug)]
pub struct BeamLoadLanes<L: Lane> {
    pub force_j: V3<L>,
    pub torque: [V3<L>; 2],
}

impl<L: Lane> BeamLoadLanes<L> {
    #[inline(always)]
    pub fn lane(&self, l: usize) -> BeamLoad {
        BeamLoad { force_j: self.force_j.lane(l), torque: [self.torque[0].lane(l), self.torque[1].lane(l)] }
    }
}

/// The restoring load of §2.2, one deformation per lane, each as [`load`].
#[inline(always)]
pub fn load_lanes<L: Lane>(section: &BeamSection, def: &BeamDeformationLanes<L>) -> BeamLoadLanes<L> {
    generalized_load(section, def, def.strain, &def.phi, def.twist_rad)
}

/// The load of §2.2 for generalised coordinates (strain, end rotations ⊥ x̂, twist) in the
/// beam's current frame: the restoring load for the deformation itself, the damping load for
/// its rates times the modes' time constants ([`damping_load_lanes`]). Any (ε, φ, Δθˣ) gives a
/// load with ΣF = 0, and with Σ moments = 0 when the section is balanced (a + b = s).
#[inline(always)]
fn generalized_load<L: Lane>(
    section: &BeamSection,
    def: &BeamDeformationLanes<L>,
    strain: L,
    phi: &[V3<L>; 2],
    twist_rad: L,
) -> BeamLoadLanes<L> {
    let ei_l = L::splat(section.bending_rigidity_n_m2) * def.inv_rest_length_per_m;
    let gj_l = L::splat(section.torsional_rigidity_n_m2) * def.inv_rest_length_per_m;
    let (near, far) = (L::splat(section.moment_near), L::splat(section.moment_far));
    let [pi, pj] = *phi;
    let x = def.axis;
    // The chord rotates by δ/l when an end moves by δ ⊥ x̂, hence the current length here.
    let shear_i = x.cross(&(pi + pj)).scale(L::splat(section.shear_prefactor) * ei_l * def.inv_length_per_m);
    let axial_j = x.scale(L::splat(-section.axial_rigidity_n) * strain);
    let twist = x.scale(gj_l * twist_rad);
    BeamLoadLanes {
        force_j: axial_j - shear_i,
        torque: [
            (pi.scale(near) + pj.scale(far)).scale(-ei_l) + twist,
            (pi.scale(far) + pj.scale(near)).scale(-ei_l) - twist,
        ],
    }
}

/// Damping ratios of a beam's three two-sphere modes (the scene's `material.beam_damping_ratio_*`;
/// docs/decisions.md, "Beam damping").
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BeamDamping {
    /// ζ of the axial mode: the two spheres oscillating along the chord.
    pub axial_ratio: f64,
    /// ζ of the bending mode: the two spheres counter-rotating about one axis ⊥ the chord
    /// (φ_i = −φ_j, no shear force).
    pub bending_ratio: f64,
    /// ζ of the torsion mode: the two spheres counter-twisting about the chord.
    pub torsion_ratio: f64,
}

/// The time constants τ = 2ζ/ω \[s] of one beam's axial, bending and torsion modes, for ends of
/// masses `mass_kg` and moments of inertia `inertia_kg_m2`. With the reduced mass
/// m* = m_i m_j/(m_i + m_j) and inertia I* alike, the modes' angular frequencies are
/// ω_a² = EA/(l0 m*), ω_b² = (a − b)·EI/(2 l0 I*) (= EI/(l0 I*): a − b = 2 for every Φ) and
/// ω_t² = GJ/(l0 I*). The damping load is the restoring law of §2.2 applied to the deformation
/// rates times these τ (stiffness-proportional per mode, [`damping_load_lanes`]), so each of the
/// three modes decays with exactly its ratio ζ; other modes of the pair (the S-shaped shear mode)
/// get ζ·ω/ω_b.
pub fn damping_time_constants(
    section: &BeamSection,
    damping: &BeamDamping,
    rest_length_m: f64,
    mass_kg: [f64; 2],
    inertia_kg_m2: [f64; 2],
) -> [f64; 3] {
    let reduced = |a: f64, b: f64| a * b / (a + b);
    let m = reduced(mass_kg[0], mass_kg[1]);
    let inertia = reduced(inertia_kg_m2[0], inertia_kg_m2[1]);
    let k_axial = section.axial_rigidity_n / rest_length_m;
    let k_bending = 0.5 * (section.moment_near - section.moment_far) * section.bending_rigidity_n_m2 / rest_length_m;
    let k_torsion = section.torsional_rigidity_n_m2 / rest_length_m;
    // τ = 2ζ/ω = 2ζ·√(inertia/k); a stiffness of zero has no mode to damp.
    let tau = |ratio: f64, inertia: f64, k: f64| if k > 0.0 { 2.0 * ratio * (inertia / k).sqrt() } else { 0.0 };
    [
        tau(damping.axial_ratio, m, k_axial),
        tau(damping.bending_ratio, inertia, k_bending),
        tau(damping.torsion_ratio, inertia, k_torsion),
    ]
}

/// The damping load of beams side by side and the power it dissipates \[W] (≥ 0 for a balanced
/// section), from the ends' velocities and angular velocities (lab frame) and each beam's time
/// constants `tau` = \[axial, bending, torsion] of [`damping_time_constants`].
///
/// The rates of the generalised coordinates, to first order: ε̇ = x̂·Δv/l0; the chord turns at
/// ω_c = x̂ × Δv/l, so end p's rotation against it changes at φ̇_p = ω_p⊥ − ω_c (⊥ x̂); the twist
/// at x̂·(ω_j − ω_i). The damping load is [`generalized_load`] of (τ_a ε̇, τ_b φ̇, τ_t θ̇ˣ): it
/// keeps ΣF = 0 and Σ moments = 0 as the restoring law does, and its power is
/// −(EA·l0·τ_a ε̇² + EI/l0·τ_b·(a|φ̇_i|² + 2b φ̇_i·φ̇_j + a|φ̇_j|²) + GJ/l0·τ_t θ̇ˣ²) exactly, since
/// ω_p⊥ = φ̇_p + ω_c and the ω_c terms cancel when a + b = s.
#[inline(always)]
pub fn damping_load_lanes<L: Lane>(
    section: &BeamSection,
    def: &BeamDeformationLanes<L>,
    vel: [&V3<L>; 2],
    angvel: [&V3<L>; 2],
    tau: [L; 3],
) -> (BeamLoadLanes<L>, L) {
    let x = def.axis;
    let dv = *vel[1] - *vel[0];
    let strain_rate = x.dot(&dv) * def.inv_rest_length_per_m;
    let chord_rate = x.cross(&dv).scale(def.inv_length_per_m);
    let across = |w: &V3<L>| *w - x.scale(x.dot(w)) - chord_rate;
    let phi_rate = [across(angvel[0]).scale(tau[1]), across(angvel[1]).scale(tau[1])];
    let twist_rate = x.dot(&(*angvel[1] - *angvel[0]));
    let load = generalized_load(section, def, strain_rate * tau[0], &phi_rate, twist_rate * tau[2]);
    let power = -(load.force_j.dot(&dv) + load.torque[0].dot(angvel[0]) + load.torque[1].dot(angvel[1]));
    (load, power)
}

/// The restoring load of §2.2 for a deformation.
#[inline]
pub fn load(section: &BeamSection, def: &BeamDeformation, rest_length_m: f64) -> BeamLoad {
    // `def` was computed for this rest length; its 1/l0 saves the divisions here.
    debug_assert!((def.inv_rest_length_per_m * rest_length_m - 1.0).abs() < 1e-12);
    load_lanes(section, &BeamDeformationLanes::one(def)).lane(0)
}

/// Strain energy of one beam \[J] (§2.2): ½EA·l0·ε² + ½GJ/l0·Δθˣ² + EI/l0·(½a(|φ_i|² + |φ_j|²) + b·φ_i·φ_j),
/// which is 2EI/l0·(|φ_i|² + φ_i·φ_j + |φ_j|²) for Euler–Bernoulli (a, b) = (4, 2).
#[inline]
pub fn strain_energy(section: &BeamSection, def: &BeamDeformation, rest_length_m: f64) -> f64 {
    let [pi, pj] = def.phi;
    0.5 * section.axial_rigidity_n * rest_length_m * def.strain * def.strain
        + 0.5 * section.torsional_rigidity_n_m2 / rest_length_m * def.twist_rad * def.twist_rad
        + section.bending_rigidity_n_m2 / rest_length_m
            * (0.5 * section.moment_near * (pi.norm_squared() + pj.norm_squared()) + section.moment_far * pi.dot(&pj))
}

/// How compression enters the strain term of the failure rule (model.md §3, §11.4): the scene's
/// `failure.compression`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CompressionRule {
    /// ε enters squared, so strong compression breaks too: [C08] Eq. 5 as printed (default).
    Symmetric,
    /// Only tension (ε > 0) counts in the strain term (compressive threshold ratio r = ∞).
    TensionOnly,
    /// A compressed beam's strain is compared with its own threshold r·ε_th, r the scene's
    /// `failure.compressive_threshold_ratio` (a separate compressive strength).
    Separate,
}

/// What the bending term of the failure rule measures (model.md §3, §11.5): the scene's
/// `failure.bending_measure`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BendingMeasure {
    /// max(θ_i, θ_j), each end's rotation against the current chord (§2.4), as [C08] reads
    /// (default). A rigid rotation of the chord against both ends (an S-shaped beam) counts.
    Chord,
    /// The angle between the two ends' copies of the beam axis, |φ_i − φ_j| to first order: the
    /// ends' rotation relative to each other, the beam's curvature. An S-shaped deformation
    /// (φ_i = φ_j) does not count; a pure bend (φ_i = −φ_j = θ) counts 2θ.
    Relative,
}

/// The failure rule of §3, (ε_eff/ε_th)² + θ/θ_th ≥ 1, with the readings the sources leave open.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FailureRule {
    /// 1/r: ε_eff = ε for ε ≥ 0 and ε/r for ε < 0. 1 is the printed rule, 0 tension only.
    pub compressive_ratio_inv: f64,
    pub bending: BendingMeasure,
    /// Whether the bending term counts while the beam is compressed (ε < 0).
    pub bending_in_compression: bool,
}

impl FailureRule {
    /// [C08] Eq. 5 as printed: symmetric strain term, end angles against the chord, always.
    pub const AS_PRINTED: FailureRule =
        FailureRule { compressive_ratio_inv: 1.0, bending: BendingMeasure::Chord, bending_in_compression: true };

    /// The printed rule with only tension in the strain term.
    pub const TENSION_ONLY: FailureRule = FailureRule { compressive_ratio_inv: 0.0, ..Self::AS_PRINTED };

    /// The rule for a compression reading; `ratio` is r for [`CompressionRule::Separate`].
    pub fn with_compression(self, rule: CompressionRule, ratio: f64) -> Self {
        let compressive_ratio_inv = match rule {
            CompressionRule::Symmetric => 1.0,
            CompressionRule::TensionOnly => 0.0,
            CompressionRule::Separate => 1.0 / ratio,
        };
        Self { compressive_ratio_inv, ..self }
    }
}

/// The two terms of the failure criterion (ε_eff/ε_th)² + θ/θ_th (model.md §3).
#[derive(Clone, Copy, Debug)]
pub struct FailureTerms {
    pub strain_term: f64,
    pub bending_term: f64,
}

impl FailureTerms {
    #[inline]
    pub fn fails(&self) -> bool {
        self.strain_term + self.bending_term >= 1.0
    }
}

/// The two terms of the criterion for the beams of a lane type.
#[derive(Clone, Copy, Debug)]
pub struct FailureTermsLanes<L> {
    pub strain_term: L,
    pub bending_term: L,
}

impl<L: Lane> FailureTermsLanes<L> {
    #[inline(always)]
    pub fn lane(&self, l: usize) -> FailureTerms {
        FailureTerms { strain_term: self.strain_term.get(l), bending_term: self.bending_term.get(l) }
    }

    /// Bit `l` set where lane `l` fails, as [`FailureTerms::fails`]: one vector comparison.
    #[inline(always)]
    pub fn fails_mask(&self) -> u32 {
        (self.strain_term + self.bending_term).ge_mask(L::splat(1.0))
    }
}

/// The two terms of the criterion, lane by lane as [`failure_terms`].
#[inline(always)]
pub fn failure_terms_lanes<L: Lane>(
    def: &BeamDeformationLanes<L>,
    strain_threshold: L,
    bending_threshold_rad: L,
    rule: &FailureRule,
) -> FailureTermsLanes<L> {
    // ε_eff = ε⁺ + ε⁻/r. For r = 1 and r = ∞ this is ε and ε⁺ to the bit (one of the two
    // parts is an exact zero), so the printed and tension-only readings cost no rounding.
    let zero = L::splat(0.0);
    let tension = def.strain.max(zero);
    let eps = tension + (def.strain - tension) * L::splat(rule.compressive_ratio_inv);
    let theta = match rule.bending {
        BendingMeasure::Chord => def.theta_sq_rad2[0].max(def.theta_sq_rad2[1]).sqrt(),
        BendingMeasure::Relative => (def.phi[0] - def.phi[1]).norm_squared().sqrt(),
    };
    let ratio = eps / strain_threshold;
    let mut bending_term = theta / bending_threshold_rad;
    if !rule.bending_in_compression {
        bending_term = def.strain.select_ge(zero, bending_term, zero);
    }
    FailureTermsLanes { strain_term: ratio * ratio, bending_term }
}

#[inline]
pub fn failure_terms(
    def: &BeamDeformation,
    strain_threshold: f64,
    bending_threshold_rad: f64,
    rule: &FailureRule,
) -> FailureTerms {
    failure_terms_lanes(&BeamDeformationLanes::one(def), strain_threshold, bending_threshold_rad, rule).lane(0)
}

/// Draws a Weibull threshold by inversion, x0·(−ln U)^{1/k} with U ∈ (0, 1] (model.md §3).
#[inline]
pub fn weibull_threshold(scale: f64, shape_k: f64, uniform_open0_closed1: f64) -> f64 {
    scale * (-uniform_open0_closed1.ln()).powf(1.0 / shape_k)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The series path agrees with libm's atan2 wherever it is taken (tan² ≤ 2.5e-3): relative
    /// tolerance 4 ε, the rounding of the half-dozen operations of either side.
    #[test]
    fn series_matches_atan2() {
        let mut worst: f64 = 0.0;
        for k in 1..=100_000 {
            let t = 0.05 * k as f64 / 100_000.0;
            let a = t * atan_over_tan(t * t);
            let b = t.atan();
            worst = worst.max(((a - b) / b).abs());
        }
        assert!(worst < 4.0 * f64::EPSILON, "worst relative error {worst:e}");
        // The rotation vector and θ² against atan2(|x̂ × e|, x̂·e), on both paths and for a chord
        // d that is not a unit vector (|d| must cancel).
        for angle in [1e-12, 1e-6, 1e-3, 0.01, 0.04, 0.06, 0.5, 2.0, 3.0] {
            let d = Vec3::new(0.37e-3, 0.0, 0.0);
            let e = Vec3::new(f64::cos(angle), f64::sin(angle) * 0.6, f64::sin(angle) * 0.8);
            let (mut phi, mut theta2, exact) = rotation_between(&V3::<f64>::gather(|_| d), &V3::gather(|_| e));
            exact.fix(&mut phi, &mut theta2);
            let phi = phi.lane(0);
            let x = d.normalize();
            let reference = x.cross(&e).norm().atan2(x.dot(&e));
            let tol = 8.0 * f64::EPSILON * reference;
            assert!((theta2.sqrt() - reference).abs() <= tol, "θ at {angle}: {} vs {reference}", theta2.sqrt());
            assert!((phi.norm() - reference).abs() <= tol, "|φ| at {angle}: {} vs {reference}", phi.norm());
            assert!(phi.dot(&x).abs() <= tol, "φ ⊥ x̂ at {angle}");
        }
    }

    /// The projection-free twist equals the angle between the projected reference vectors.
    #[test]
    fn twist_matches_projected_angle() {
        let l0 = 1e-3;
        for (k, twist) in [1e-9, 1e-4, 0.02, 0.3, 2.5].into_iter().enumerate() {
            // A chord tilted off the x axis, end j's frame twisted about it by `twist`.
            let d = Vec3::new(1.0, 0.2 * k as f64, -0.1).normalize() * (1.01 * l0);
            let x = d.normalize();
            let u = x.cross(&Vec3::z()).normalize();
            let rot_i = Mat3::identity();
            let rot_j = nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(x), twist).into_inner();
            let def = deformation(&Vec3::zeros(), &d, &rot_i, &rot_j, &[x, x], &[u, u], l0);
            assert!((def.twist_rad - twist).abs() <= 8.0 * f64::EPSILON * twist.max(1.0), "{twist}: {}", def.twist_rad);
            assert!(def.phi[0].norm() < 1e-15 && def.phi[1].norm() < 1e-15);
            assert!((def.strain - 0.01).abs() < 1e-14);
        }
    }
}
