//! Weibull failure thresholds per beam (model.md §3, [C08] Eq. 6).

use super::SpecimenError;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Per-beam thresholds drawn by [`draw_thresholds`].
#[derive(Clone, Debug, PartialEq)]
pub struct Thresholds {
    /// ε_th, dimensionless.
    pub strain: Vec<f64>,
    /// θ_th \[rad].
    pub bending_rad: Vec<f64>,
}

/// Draws ε_th = ε0(−ln U)^{1/k} and θ_th = θ0(−ln U')^{1/k} with U, U' ~ U(0, 1] independent
/// (model.md §3: same shape k for both). One ChaCha8 stream, beam by beam, strain then bending,
/// so a seed fixes the result. U = 1 − u with u ∈ [0, 1) from `random::<f64>()`, which excludes
/// U = 0 (−ln 0 = ∞) and keeps U = 1 (a threshold of exactly 0 has probability 2⁻⁵³).
pub fn draw_thresholds(
    n_beams: usize,
    seed: u64,
    strain_scale: f64,
    bending_scale_rad: f64,
    shape_k: f64,
) -> Result<Thresholds, SpecimenError> {
    if !(strain_scale.is_finite() && strain_scale > 0.0) {
        return Err(SpecimenError::invalid("strain_scale", strain_scale.to_string(), "finite and > 0"));
    }
    if !(bending_scale_rad.is_finite() && bending_scale_rad > 0.0) {
        return Err(SpecimenError::invalid("bending_scale_rad", bending_scale_rad.to_string(), "finite and > 0"));
    }
    // Below k ≈ 0.1 the (−ln U)^{1/k} tail overflows for ordinary U; the paper uses 3 and 10.
    if !(shape_k.is_finite() && (0.1..=1000.0).contains(&shape_k)) {
        return Err(SpecimenError::invalid("shape_k", shape_k.to_string(), "[0.1, 1000]"));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut draw = |scale: f64| crate::engine::beam::weibull_threshold(scale, shape_k, 1.0 - rng.random::<f64>());
    let mut strain = Vec::with_capacity(n_beams);
    let mut bending_rad = Vec::with_capacity(n_beams);
    for _ in 0..n_beams {
        strain.push(draw(strain_scale));
        bending_rad.push(draw(bending_scale_rad));
    }
    Ok(Thresholds { strain, bending_rad })
}

#[cfg(test)]
mod tests {
    use super::super::stats::gamma;
    use super::*;

    /// Sample means against ε0·Γ(1+1/k) (model.md §3: 0.893 ε0 at k = 3, 0.951 ε0 at k = 10).
    /// Tolerance 4 standard errors, σ² = ε0²[Γ(1+2/k) − Γ(1+1/k)²]/N (CLT; N = 2e5 makes the mean
    /// normal to far better than the 4σ band needs): a correct sampler fails with p ≈ 6e-5.
    #[test]
    fn weibull_means_and_median_match_theory() {
        let n = 200_000;
        for (k, seed) in [(3.0, 1u64), (10.0, 2)] {
            let (e0, t0) = (0.02, 3f64.to_radians());
            let t = draw_thresholds(n, seed, e0, t0, k).unwrap();
            for (sample, scale) in [(&t.strain, e0), (&t.bending_rad, t0)] {
                let mean = sample.iter().sum::<f64>() / n as f64;
                let m1 = gamma(1.0 + 1.0 / k);
                let var = scale * scale * (gamma(1.0 + 2.0 / k) - m1 * m1);
                let se = (var / n as f64).sqrt();
                assert!((mean - scale * m1).abs() < 4.0 * se, "k {k}: mean {mean} vs {}", scale * m1);
                // The median is scale·(ln 2)^{1/k}: the fraction below it ~ Binomial(N, ½), 4σ.
                let med = scale * 2f64.ln().powf(1.0 / k);
                let below = sample.iter().filter(|&&x| x < med).count() as f64;
                assert!((below - 0.5 * n as f64).abs() < 4.0 * (0.25 * n as f64).sqrt());
                assert!(sample.iter().all(|&x| x.is_finite() && x >= 0.0));
            }
        }
        assert!((gamma(1.0 + 1.0 / 3.0) - 0.893).abs() < 5e-4 && (gamma(1.1) - 0.951).abs() < 5e-4);
    }

    #[test]
    fn seeded_and_validated() {
        let a = draw_thresholds(100, 9, 0.02, 0.05, 3.0).unwrap();
        assert_eq!(a, draw_thresholds(100, 9, 0.02, 0.05, 3.0).unwrap());
        assert_ne!(a, draw_thresholds(100, 10, 0.02, 0.05, 3.0).unwrap());
        // Strain and bending use different uniforms: they are not proportional.
        assert!(a.strain.iter().zip(&a.bending_rad).any(|(e, t)| (e / 0.02 - t / 0.05).abs() > 1e-3));
        let e = draw_thresholds(10, 0, 0.02, 0.05, 0.0).unwrap_err().to_string();
        assert!(e.contains("shape_k") && e.contains("[0.1, 1000]"), "{e}");
        assert!(draw_thresholds(10, 0, -0.02, 0.05, 3.0).is_err());
        assert!(draw_thresholds(10, 0, 0.02, f64::INFINITY, 3.0).is_err());
    }
}
