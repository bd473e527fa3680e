//! Small vector and quaternion helpers shared by the kernels.
//!
//! Quaternions are Hamilton, scalar first in formulas (`nalgebra::Quaternion::new(w, i, j, k)`),
//! and rotate body-frame vectors into the lab frame: `v_lab = R(q) v_body` (model.md §2.4, §6.2).

pub type Vec3 = nalgebra::Vector3<f64>;
pub type Mat3 = nalgebra::Matrix3<f64>;
pub type Quat = nalgebra::Quaternion<f64>;

/// The body→lab rotation matrix of a quaternion. The quaternion need not be normalised: the
/// Gear predictor leaves it slightly off the unit sphere, and dividing by |q|² here gives the
/// rotation of the normalised quaternion without a square root.
#[inline]
pub fn rotation_matrix(q: &Quat) -> Mat3 {
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    let s = 2.0 / (w * w + x * x + y * y + z * z);
    let (xs, ys, zs) = (x * s, y * s, z * s);
    let (wx, wy, wz) = (w * xs, w * ys, w * zs);
    let (xx, xy, xz) = (x * xs, x * ys, x * zs);
    let (yy, yz, zz) = (y * ys, y * zs, z * zs);
    Mat3::new(1.0 - (yy + zz), xy - wz, xz + wy, xy + wz, 1.0 - (xx + zz), yz - wx, xz - wy, yz + wx, 1.0 - (xx + yy))
}

/// A pure quaternion (0, v).
#[inline]
pub fn pure(v: &Vec3) -> Quat {
    Quat::new(0.0, v.x, v.y, v.z)
}

/// The vector part of a quaternion.
#[inline]
pub fn vector_part(q: &Quat) -> Vec3 {
    Vec3::new(q.i, q.j, q.k)
}

/// The unit quaternion of the rotation by the rotation vector `phi` (angle |phi| about phi/|phi|).
#[inline]
pub fn quat_from_rotation_vector(phi: &Vec3) -> Quat {
    let angle = phi.norm();
    if angle < 1e-12 {
        // Second-order series keeps the result unit to round-off for tiny angles.
        let h = 0.5 * phi;
        let w = 1.0 - 0.125 * angle * angle;
        return Quat::new(w, h.x, h.y, h.z).normalize();
    }
    let (s, c) = (0.5 * angle).sin_cos();
    let axis = phi / angle;
    Quat::new(c, s * axis.x, s * axis.y, s * axis.z)
}

/// Lab-frame angular velocity from a quaternion and its time derivative: ω = 2 vec(q̇ ⊗ q*) / |q|²
/// (model.md §6.2).
#[inline]
pub fn lab_angular_velocity(q: &Quat, q_dot: &Quat) -> Vec3 {
    let n2 = q.norm_squared();
    2.0 * vector_part(&(q_dot * q.conjugate())) / n2
}

/// q̇ = ½ (0, ω_lab) ⊗ q.
#[inline]
pub fn quat_derivative(q: &Quat, angvel_lab: &Vec3) -> Quat {
    (pure(angvel_lab) * q) * 0.5
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_matrix_matches_nalgebra() {
        let q = Quat::new(0.3, -0.5, 0.7, 0.2);
        let r = rotation_matrix(&q);
        let u = nalgebra::UnitQuaternion::from_quaternion(q);
        let r_ref = u.to_rotation_matrix().into_inner();
        assert!((r - r_ref).norm() < 1e-14);
    }

    #[test]
    fn angular_velocity_round_trip() {
        let q = Quat::new(0.3, -0.5, 0.7, 0.2).normalize();
        let w = Vec3::new(1.5, -2.0, 0.25);
        let qd = quat_derivative(&q, &w);
        assert!((lab_angular_velocity(&q, &qd) - w).norm() < 1e-14);
    }

    #[test]
    fn rotation_vector_quaternion_rotates_by_angle() {
        let phi = Vec3::new(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let r = rotation_matrix(&quat_from_rotation_vector(&phi));
        let v = r * Vec3::x();
        assert!((v - Vec3::y()).norm() < 1e-15);
    }
}
