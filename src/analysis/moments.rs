//! Moments of the fragment mass distribution per frame (model.md §8 "Moments"; [C08]; [SEED]
//! citing Kun & Herrmann 1996).
//!
//! All masses here are normalised by the total mass, m_i = M_i / M_tot, with M_tot = Σ M_i over
//! the fragments given (they partition the specimen, so this is the specimen mass). The moments
//! exclude the largest fragment: M_k = Σ_i m_i^k − m_max^k, the customary form that separates the
//! residue from the debris, and the mean fragment mass is M2/M1.

use super::error::{Result, bail, check_positive};

/// Moments of one frame's fragment masses, normalised by total mass.
#[derive(Clone, Debug, PartialEq)]
pub struct MassMoments {
    /// Number of fragments N_f (largest included).
    pub n_fragments: usize,
    /// Total mass M_tot = Σ M_i \[kg], the normaliser of every other field.
    pub total_mass_kg: f64,
    /// Largest fragment mass / M_tot.
    pub m_max: f64,
    /// Second-largest fragment mass / M_tot; `None` when there is only one fragment.
    pub m_second: Option<f64>,
    /// M_0 = N_f − 1 (count without the largest), as f64.
    pub m0: f64,
    /// M_1 = Σ m_i − m_max (mass fraction of the debris).
    pub m1: f64,
    /// M_2 = Σ m_i² − m_max².
    pub m2: f64,
    /// Mean fragment mass M_2/M_1 (normalised); `None` when M_1 = 0 (a single fragment).
    pub mean_mass: Option<f64>,
}

/// N_f, m_max, m_second, M_0, M_1, M_2 and M_2/M_1 of one frame from fragment masses \[kg].
///
/// The sums skip the index of the largest fragment instead of subtracting m_max^k, because below
/// the fragmentation threshold m_max ≈ 1 and the subtraction would cancel all the debris' digits.
/// With ties for the largest, only one of them is excluded.
pub fn mass_moments(fragment_mass_kg: &[f64]) -> Result<MassMoments> {
    if fragment_mass_kg.is_empty() {
        bail!("mass_moments: no fragments");
    }
    check_positive(fragment_mass_kg, "fragment_mass_kg")?;
    let total: f64 = fragment_mass_kg.iter().sum();
    let (i_max, m_max) = largest(fragment_mass_kg);
    let m1 = moment_excluding(fragment_mass_kg, total, i_max, 1);
    let m2 = moment_excluding(fragment_mass_kg, total, i_max, 2);
    let m_second = fragment_mass_kg
        .iter()
        .enumerate()
        .filter(|&(i, _)| i != i_max)
        .map(|(_, &m)| m)
        .fold(None, |acc: Option<f64>, m| Some(acc.map_or(m, |a| a.max(m))))
        .map(|m| m / total);
    Ok(MassMoments {
        n_fragments: fragment_mass_kg.len(),
        total_mass_kg: total,
        m_max: m_max / total,
        m_second,
        m0: (fragment_mass_kg.len() - 1) as f64,
        m1,
        m2,
        mean_mass: (m1 > 0.0).then(|| m2 / m1),
    })
}

/// M_k = Σ_i (M_i/M_tot)^k − (M_max/M_tot)^k for any real k, with M_tot = Σ M_i.
pub fn mass_moment(fragment_mass_kg: &[f64], k: f64) -> Result<f64> {
    if fragment_mass_kg.is_empty() {
        bail!("mass_moment: no fragments");
    }
    if !k.is_finite() {
        bail!("mass_moment: order k = {k} must be finite");
    }
    check_positive(fragment_mass_kg, "fragment_mass_kg")?;
    let total: f64 = fragment_mass_kg.iter().sum();
    let (i_max, _) = largest(fragment_mass_kg);
    Ok(fragment_mass_kg.iter().enumerate().filter(|&(i, _)| i != i_max).map(|(_, &m)| (m / total).powf(k)).sum())
}

fn largest(m: &[f64]) -> (usize, f64) {
    m.iter().copied().enumerate().fold((0, m[0]), |best, (i, v)| if v > best.1 { (i, v) } else { best })
}

fn moment_excluding(m: &[f64], total: f64, skip: usize, k: i32) -> f64 {
    m.iter().enumerate().filter(|&(i, _)| i != skip).map(|(_, &v)| (v / total).powi(k)).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_moments() {
        // Masses 5, 2, 2, 1 kg: M_tot = 10, m = 0.5, 0.2, 0.2, 0.1.
        // M_1 = 0.2 + 0.2 + 0.1 = 0.5; M_2 = 0.04 + 0.04 + 0.01 = 0.09; M_2/M_1 = 0.18.
        // Tolerance 1e-15: a few roundings of numbers of order 1.
        let m = mass_moments(&[2.0, 5.0, 1.0, 2.0]).unwrap();
        assert_eq!(m.n_fragments, 4);
        assert_eq!(m.total_mass_kg, 10.0);
        assert_eq!(m.m_max, 0.5);
        assert_eq!(m.m_second, Some(0.2));
        assert_eq!(m.m0, 3.0);
        assert!((m.m1 - 0.5).abs() < 1e-15);
        assert!((m.m2 - 0.09).abs() < 1e-15);
        assert!((m.mean_mass.unwrap() - 0.18).abs() < 1e-15);
        // M_3 = 0.008 + 0.008 + 0.001 = 0.017.
        assert!((mass_moment(&[2.0, 5.0, 1.0, 2.0], 3.0).unwrap() - 0.017).abs() < 1e-15);
    }

    #[test]
    fn ties_exclude_one_largest_and_tiny_debris_keeps_its_digits() {
        // Masses 4, 4, 2 kg: M_tot = 10, two tied largest of 0.4; only one is excluded, so
        // M_1 = 0.4 + 0.2 = 0.6, M_2 = 0.16 + 0.04 = 0.2 and the second largest is 0.4.
        let m = mass_moments(&[4.0, 4.0, 2.0]).unwrap();
        assert_eq!(m.m_second, Some(0.4));
        assert!((m.m1 - 0.6).abs() < 1e-15 && (m.m2 - 0.2).abs() < 1e-15);
        // Residue of 1 kg with one 1e-9 kg chip: M_2 = (1e-9/(1+1e-9))² ≈ 1e-18, which
        // Σ m² − m_max² (≈ 1 − 1) would lose entirely. Relative tolerance 1e-12.
        let m = mass_moments(&[1.0, 1e-9]).unwrap();
        let chip: f64 = 1e-9 / (1.0 + 1e-9);
        assert!((m.m2 - chip * chip).abs() < 1e-12 * chip * chip);
        assert!((m.mean_mass.unwrap() - chip).abs() < 1e-12 * chip);
    }

    #[test]
    fn single_fragment_and_bad_input() {
        let m = mass_moments(&[3.0]).unwrap();
        assert_eq!((m.m_max, m.m_second, m.m1, m.mean_mass), (1.0, None, 0.0, None));
        assert!(mass_moments(&[]).is_err());
        assert!(mass_moments(&[1.0, -1.0]).is_err());
        assert!(mass_moments(&[1.0, 0.0]).is_err());
        assert!(mass_moment(&[1.0], f64::NAN).is_err());
    }
}
