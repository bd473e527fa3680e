//! Hertz contacts between spheres and between a sphere and the target plate, with normal damping
//! and viscous friction capped by Coulomb (model.md §4).

use super::math::Vec3;

/// Normal damping of a contact (model.md §4.2, §11.3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum NormalDamping {
    /// No normal damping.
    Off,
    /// F_d = −γ_n·m_eff·v_n, the form implied by [C08] Table I's γ_n in s⁻¹.
    Rate { gamma_n_per_s: f64 },
    /// F_d = −2ζ·√(m_eff·k_n(ξ))·v_n with k_n = dF/dξ = 1.5·k·ξ^½: a damping ratio ζ of the
    /// linearised contact oscillator.
    Ratio { ratio: f64 },
}

/// Tangential friction: F_t = −min(γ_t·m_eff·|v_t|, μ·F_n)·v̂_t (model.md §4.2); no history.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Friction {
    pub gamma_t_per_s: f64,
    pub coefficient: f64,
}

/// A Hertz law F = k·ξ^{3/2}, k = 4/3·E_eff·√R_eff, with its dissipative parts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactLaw {
    /// E_eff in the prefactor \[Pa].
    pub effective_modulus_pa: f64,
    pub damping: NormalDamping,
    pub friction: Option<Friction>,
}

/// What one sphere–sphere contact does in one evaluation.
#[derive(Clone, Copy, Debug, Default)]
pub struct PairLoad {
    /// Force on j \[N]; i gets the opposite.
    pub force_j: Vec3,
    /// Torques on i and j from friction \[N·m].
    pub torque: [Vec3; 2],
    /// Power dissipated by normal damping \[W] (≥ 0).
    pub damping_power_w: f64,
    /// Power dissipated by friction \[W] (≥ 0).
    pub friction_power_w: f64,
}

/// The Hertz prefactor k = 4/3·E_eff·√R_eff \[N/m^{3/2}].
#[inline]
pub fn hertz_prefactor(effective_modulus_pa: f64, effective_radius_m: f64) -> f64 {
    4.0 / 3.0 * effective_modulus_pa * effective_radius_m.sqrt()
}

/// Elastic energy stored in a Hertz contact, ∫k ξ^{3/2} dξ = 2/5·k·ξ^{5/2} \[J].
#[inline]
pub fn hertz_energy(prefactor: f64, overlap_m: f64) -> f64 {
    0.4 * prefactor * overlap_m * overlap_m * overlap_m.sqrt()
}

/// Total normal force magnitude (elastic + damping, never attractive) and the damping power.
/// `v_n` is the normal relative velocity, positive when separating.
#[inline]
fn normal_force(law: &ContactLaw, k: f64, overlap: f64, m_eff: f64, v_n: f64) -> (f64, f64) {
    let sqrt_xi = overlap.sqrt();
    let elastic = k * overlap * sqrt_xi;
    let damping = match law.damping {
        NormalDamping::Off => 0.0,
        NormalDamping::Rate { gamma_n_per_s } => -gamma_n_per_s * m_eff * v_n,
        NormalDamping::Ratio { ratio } => -2.0 * ratio * (m_eff * 1.5 * k * sqrt_xi).sqrt() * v_n,
    };
    let total = (elastic + damping).max(0.0);
    // The damping actually applied is total − elastic; it always opposes v_n.
    (total, -(total - elastic) * v_n)
}

/// Sphere–sphere contact. Returns `None` when the spheres do not overlap.
#[allow(clippy::too_many_arguments)]
#[inline]
pub fn pair_load(
    law: &ContactLaw,
    pos: [&Vec3; 2],
    vel: [&Vec3; 2],
    angvel: [&Vec3; 2],
    radius: [f64; 2],
    mass: [f64; 2],
) -> Option<PairLoad> {
    let d = pos[1] - pos[0];
    let dist2 = d.norm_squared();
    let reach = radius[0] + radius[1];
    if dist2 >= reach * reach {
        return None;
    }
    let dist = dist2.sqrt();
    let overlap = reach - dist;
    let n = d / dist;
    let r_eff = radius[0] * radius[1] / reach;
    let m_eff = mass[0] * mass[1] / (mass[0] + mass[1]);
    let k = hertz_prefactor(law.effective_modulus_pa, r_eff);
    // Lever arms from each centre to the middle of the overlap.
    let arm_i = n * (radius[0] - 0.5 * overlap);
    let arm_j = -n * (radius[1] - 0.5 * overlap);
    let v_rel = (vel[1] + angvel[1].cross(&arm_j)) - (vel[0] + angvel[0].cross(&arm_i));
    let v_n = v_rel.dot(&n);
    let (f_n, damping_power) = normal_force(law, k, overlap, m_eff, v_n);
    let mut out = PairLoad { force_j: n * f_n, damping_power_w: damping_power, ..Default::default() };
    if let Some(fr) = law.friction {
        let v_t = v_rel - n * v_n;
        let speed_t = v_t.norm();
        if speed_t > 0.0 {
            let magnitude = (fr.gamma_t_per_s * m_eff * speed_t).min(fr.coefficient * f_n);
            let f_t_j = v_t * (-magnitude / speed_t);
            out.force_j += f_t_j;
            out.torque = [arm_i.cross(&(-f_t_j)), arm_j.cross(&f_t_j)];
            out.friction_power_w = magnitude * speed_t;
        }
    }
    Some(out)
}

/// What the plate does to one sphere in one evaluation (frictionless plate, normal +z).
#[derive(Clone, Copy, Debug, Default)]
pub struct PlateLoad {
    /// Normal force on the sphere, along +z \[N].
    pub force_z_n: f64,
    /// Overlap with the plate \[m] (0 when not touching).
    pub overlap_m: f64,
    /// Power dissipated by normal damping \[W].
    pub damping_power_w: f64,
    /// Power the plate delivers to the sphere, F·v_plate \[W].
    pub plate_power_w: f64,
}

/// Sphere–plate contact: ξ = R − (z − z_plate) (model.md §4.1), damping on the normal velocity
/// relative to the moving plate (§4.3).
#[inline]
pub fn plate_load(
    law: &ContactLaw,
    z_m: f64,
    v_z: f64,
    radius: f64,
    mass: f64,
    plate_z_m: f64,
    plate_v_z: f64,
) -> PlateLoad {
    let overlap = radius - (z_m - plate_z_m);
    if overlap <= 0.0 {
        return PlateLoad::default();
    }
    let k = hertz_prefactor(law.effective_modulus_pa, radius);
    let (f_n, damping_power) = normal_force(law, k, overlap, mass, v_z - plate_v_z);
    PlateLoad { force_z_n: f_n, overlap_m: overlap, damping_power_w: damping_power, plate_power_w: f_n * plate_v_z }
}
