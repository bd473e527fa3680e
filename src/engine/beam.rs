//! Euler–Bernoulli beams between particle centres (model.md §2) and their failure rule (§3).
//!
//! The beam is co-rotational: its axis x̂ follows the current chord, so only the end rotations
//! relative to the chord and the relative twist remain as deformations (§2.2). With φ_p the
//! rotation vector that turns x̂ onto end p's attached copy of the axis (§2.4), the law of §2.2
//! reads, frame-free,
//!
//!   F_i = s·EI/(l0·l) · x̂ × (φ_i + φ_j),   F_j = −F_i + (axial)
//!   T_i = −EI/l0 · (4φ_i + 2φ_j) + GJ/l0 · Δθˣ x̂
//!   T_j = −EI/l0 · (2φ_i + 4φ_j) − GJ/l0 · Δθˣ x̂
//!
//! where s is the shear prefactor: 6 is the energy-consistent value (Σ moments then vanish
//! exactly, and for deformation in one plane the strain energy below is the exact potential of
//! these forces), 3 is [C08] Eq. 3 as printed. Out of plane, rotating one end about the chord
//! changes φ_i·φ_j, a term of second order in the angles that the small-angle law of §2.2 leaves
//! out: the law is then the energy gradient to first order only (tests/beam_single.rs measures
//! the mismatch at 6·EI/L·θ²), which shows as an energy drift linear in the deformation
//! amplitude in undamped 3D runs (tests/conservation.rs). The y–z components of φ in §2.2 only enter through φ_i + φ_j, |φ|² and φ_i·φ_j, so no
//! beam frame has to be carried for bending; the reference directions u_p are needed for torsion.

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
    /// Shear-force prefactor s (6 energy-consistent, 3 as printed in [C08] Eq. 3).
    pub shear_prefactor: f64,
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
        }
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
    /// Twist of end j relative to end i about x̂ \[rad].
    pub twist_rad: f64,
}

/// The forces and torques a beam puts on its two ends, lab frame.
#[derive(Clone, Copy, Debug, Default)]
pub struct BeamLoad {
    /// Force on end j \[N]; end i gets the opposite.
    pub force_j: Vec3,
    /// Torques on end i and end j \[N·m].
    pub torque: [Vec3; 2],
}

/// Geometry of one beam at its current state. `rot_*` map body to lab; `axis_body` and
/// `ref_body` are the beam's stored n_p and u_p (§2.4).
#[inline]
pub fn deformation(
    pos_i: &Vec3,
    pos_j: &Vec3,
    rot_i: &Mat3,
    rot_j: &Mat3,
    axis_body: &[Vec3; 2],
    ref_body: &[Vec3; 2],
    rest_length_m: f64,
) -> BeamDeformation {
    let d = pos_j - pos_i;
    let length = d.norm();
    let x = d / length;
    let phi_of = |rot: &Mat3, n: &Vec3| {
        let e = rot * n;
        let s_vec = x.cross(&e);
        let s = s_vec.norm();
        let c = x.dot(&e);
        // atan2(s, c)/s → 1/c as s → 0; below 1e-8 the series error is < 1e-16.
        let scale = if s > 1e-8 { s.atan2(c) / s } else { 1.0 / c };
        s_vec * scale
    };
    let phi = [phi_of(rot_i, &axis_body[0]), phi_of(rot_j, &axis_body[1])];
    let project = |rot: &Mat3, u: &Vec3| {
        let w = rot * u;
        w - x * x.dot(&w)
    };
    let a = project(rot_i, &ref_body[0]);
    let b = project(rot_j, &ref_body[1]);
    let twist = x.dot(&a.cross(&b)).atan2(a.dot(&b));
    BeamDeformation {
        axis: x,
        length_m: length,
        strain: (length - rest_length_m) / rest_length_m,
        phi,
        twist_rad: twist,
    }
}

/// The restoring load of §2.2 for a deformation.
#[inline]
pub fn load(section: &BeamSection, def: &BeamDeformation, rest_length_m: f64) -> BeamLoad {
    let ei_l = section.bending_rigidity_n_m2 / rest_length_m;
    let gj_l = section.torsional_rigidity_n_m2 / rest_length_m;
    let [pi, pj] = def.phi;
    let x = def.axis;
    // The chord rotates by δ/l when an end moves by δ ⊥ x̂, hence the current length here.
    let shear_i = x.cross(&(pi + pj)) * (section.shear_prefactor * ei_l / def.length_m);
    let axial_j = x * (-section.axial_rigidity_n * def.strain);
    let twist = x * (gj_l * def.twist_rad);
    BeamLoad {
        force_j: axial_j - shear_i,
        torque: [(pi * 4.0 + pj * 2.0) * (-ei_l) + twist, (pi * 2.0 + pj * 4.0) * (-ei_l) - twist],
    }
}

/// Strain energy of one beam \[J] (§2.2): ½EA·l0·ε² + ½GJ/l0·Δθˣ² + 2EI/l0·(|φ_i|² + φ_i·φ_j + |φ_j|²).
#[inline]
pub fn strain_energy(section: &BeamSection, def: &BeamDeformation, rest_length_m: f64) -> f64 {
    let [pi, pj] = def.phi;
    0.5 * section.axial_rigidity_n * rest_length_m * def.strain * def.strain
        + 0.5 * section.torsional_rigidity_n_m2 / rest_length_m * def.twist_rad * def.twist_rad
        + 2.0 * section.bending_rigidity_n_m2 / rest_length_m * (pi.norm_squared() + pi.dot(&pj) + pj.norm_squared())
}

/// How compression enters the strain term of the failure rule (model.md §3, §11.4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CompressionRule {
    /// ε enters squared, so strong compression breaks too: [C08] Eq. 5 as printed (default).
    Symmetric,
    /// Only tension (ε > 0) counts in the strain term.
    TensionOnly,
}

/// The two terms of the failure criterion (ε/ε_th)² + max(θ_i, θ_j)/θ_th (model.md §3).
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

#[inline]
pub fn failure_terms(
    def: &BeamDeformation,
    strain_threshold: f64,
    bending_threshold_rad: f64,
    compression: CompressionRule,
) -> FailureTerms {
    let eps = match compression {
        CompressionRule::Symmetric => def.strain,
        CompressionRule::TensionOnly => def.strain.max(0.0),
    };
    let theta = def.phi[0].norm().max(def.phi[1].norm());
    FailureTerms { strain_term: (eps / strain_threshold).powi(2), bending_term: theta / bending_threshold_rad }
}

/// Draws a Weibull threshold by inversion, x0·(−ln U)^{1/k} with U ∈ (0, 1] (model.md §3).
#[inline]
pub fn weibull_threshold(scale: f64, shape_k: f64, uniform_open0_closed1: f64) -> f64 {
    scale * (-uniform_open0_closed1.ln()).powf(1.0 / shape_k)
}
