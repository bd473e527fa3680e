//! Random rotation of a specimen (model.md §7 step 9: realizations differ in a random rotation
//! of the sample, i.e. in the impact point).

use super::Specimen;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A uniformly random (Haar) unit quaternion (w, x, y, z) by Shoemake's method (Graphics Gems
/// III, 1992): with u1, u2, u3 ~ U[0,1), q = (√(1−u1) sin 2πu2, √(1−u1) cos 2πu2,
/// √u1 sin 2πu3, √u1 cos 2πu3) is uniform on S³.
pub fn random_unit_quaternion(rng: &mut impl Rng) -> [f64; 4] {
    let tau = std::f64::consts::TAU;
    let (u1, u2, u3): (f64, f64, f64) = (rng.random(), rng.random(), rng.random());
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    [b * (tau * u3).cos(), a * (tau * u2).sin(), a * (tau * u2).cos(), b * (tau * u3).sin()]
}

/// The rotation matrix of a unit quaternion (w, x, y, z), acting on column vectors.
pub fn quaternion_matrix(q: &[f64; 4]) -> [[f64; 3]; 3] {
    let [w, x, y, z] = *q;
    let r = crate::engine::math::rotation_matrix(&crate::engine::math::Quat::new(w, x, y, z));
    [[r[(0, 0)], r[(0, 1)], r[(0, 2)]], [r[(1, 0)], r[(1, 1)], r[(1, 2)]], [r[(2, 0)], r[(2, 1)], r[(2, 2)]]]
}

/// Rotates the specimen rigidly about its centre ([`Specimen::centre_m`]) by a uniformly random
/// rotation drawn from `seed`; returns the rotated copy and the quaternion (w, x, y, z) used.
/// The beam topology and thresholds are unchanged; beam frames are made later, unstressed, in
/// the rotated configuration ([`Specimen::to_state`]).
pub fn rotate_random(s: &Specimen, seed: u64) -> (Specimen, [f64; 4]) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let q = random_unit_quaternion(&mut rng);
    let m = quaternion_matrix(&q);
    let c = s.centre_m();
    let mut out = s.clone();
    for p in out.pos_m.iter_mut() {
        let d = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
        for a in 0..3 {
            p[a] = c[a] + m[a][0] * d[0] + m[a][1] * d[1] + m[a][2] * d[2];
        }
    }
    (out, q)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Specimen {
        Specimen {
            radius_m: vec![1e-3, 2e-3, 1.5e-3, 1e-3],
            pos_m: vec![[0.0, 0.0, 0.0], [3e-3, 0.0, 1e-3], [0.0, 4e-3, 0.0], [1e-3, 1e-3, 5e-3]],
            beams: vec![[0, 1], [1, 2], [2, 3]],
            strain_threshold: None,
            bending_threshold_rad: None,
        }
    }

    #[test]
    fn rotation_is_rigid_about_the_centre() {
        let s = sample();
        let (r, q) = rotate_random(&s, 5);
        let norm = q.iter().map(|x| x * x).sum::<f64>();
        assert!((norm - 1.0).abs() < 1e-15);
        let (c0, c1) = (s.centre_m(), r.centre_m());
        for a in 0..3 {
            assert!((c0[a] - c1[a]).abs() < 1e-17);
        }
        let d =
            |p: &[f64; 3], q: &[f64; 3]| ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
        for i in 0..4 {
            for j in 0..4 {
                // Distances are preserved to rounding: a few ulps of the 5 mm scale.
                assert!((d(&s.pos_m[i], &s.pos_m[j]) - d(&r.pos_m[i], &r.pos_m[j])).abs() < 1e-17);
            }
        }
        // Proper rotation (det +1), not a reflection: the triple product keeps its sign.
        let m = quaternion_matrix(&q);
        let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
        assert!((det - 1.0).abs() < 1e-14);
        assert_eq!(r.beams, s.beams);
        assert_eq!(rotate_random(&s, 5).0, r);
    }

    /// For Haar-random rotations E[R] = 0 and E[R_ab²] = 1/3 for every entry (each column is a
    /// uniform unit vector). Over N = 20000 draws each entry mean has σ = √(1/(3N)); test at 4σ,
    /// and the second moment, whose variance is E[x⁴] − 1/9 = 1/5 − 1/9 = 4/45, also at 4σ.
    #[test]
    fn rotations_are_uniform() {
        let n = 20_000;
        let mut rng = ChaCha8Rng::seed_from_u64(77);
        let mut m1 = [[0.0; 3]; 3];
        let mut m2 = [[0.0; 3]; 3];
        for _ in 0..n {
            let m = quaternion_matrix(&random_unit_quaternion(&mut rng));
            for a in 0..3 {
                for b in 0..3 {
                    m1[a][b] += m[a][b] / n as f64;
                    m2[a][b] += m[a][b] * m[a][b] / n as f64;
                }
            }
        }
        let s1 = (1.0 / (3.0 * n as f64)).sqrt();
        let s2 = (4.0 / 45.0 / n as f64).sqrt();
        for a in 0..3 {
            for b in 0..3 {
                assert!(m1[a][b].abs() < 4.0 * s1, "E[R{a}{b}] = {}", m1[a][b]);
                assert!((m2[a][b] - 1.0 / 3.0).abs() < 4.0 * s2, "E[R{a}{b}²] = {}", m2[a][b]);
            }
        }
    }
}
