//! Small special functions for the quality checks and the threshold tests: ln Γ, Γ, the
//! regularized incomplete gamma functions and the χ² survival function.
//!
//! Implemented here (Lanczos g = 7, n = 9; series and Lentz continued fraction as in Numerical
//! Recipes §6.1–6.2) rather than pulling in `statrs`, because four functions of ~80 lines do not
//! justify a dependency tree; each is tested against closed forms below.

/// ln Γ(x) for x > 0 (Lanczos approximation, relative error < 1e-14 over the range used here).
pub fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection: Γ(x)Γ(1−x) = π / sin(πx).
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + G + 0.5;
    for (k, c) in C.iter().enumerate().skip(1) {
        a += c / (x + k as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// Γ(x) for x > 0.
pub fn gamma(x: f64) -> f64 {
    ln_gamma(x).exp()
}

/// Regularized upper incomplete gamma Q(a, x) = Γ(a, x)/Γ(a), for a > 0, x ≥ 0.
pub fn gamma_q(a: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 1.0;
    }
    if x < a + 1.0 { 1.0 - gamma_p_series(a, x) } else { gamma_q_continued_fraction(a, x) }
}

/// P(a, x) by its power series, which converges fast for x < a + 1.
fn gamma_p_series(a: f64, x: f64) -> f64 {
    let mut ap = a;
    let mut sum = 1.0 / a;
    let mut del = sum;
    for _ in 0..10_000 {
        ap += 1.0;
        del *= x / ap;
        sum += del;
        if del.abs() < sum.abs() * 1e-16 {
            break;
        }
    }
    sum * (-x + a * x.ln() - ln_gamma(a)).exp()
}

/// Q(a, x) by its continued fraction (modified Lentz), which converges fast for x ≥ a + 1.
fn gamma_q_continued_fraction(a: f64, x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let mut b = x + 1.0 - a;
    let mut c = 1.0 / TINY;
    let mut d = 1.0 / b;
    let mut h = d;
    for i in 1..10_000 {
        let an = -(i as f64) * (i as f64 - a);
        b += 2.0;
        d = an * d + b;
        if d.abs() < TINY {
            d = TINY;
        }
        c = b + an / c;
        if c.abs() < TINY {
            c = TINY;
        }
        d = 1.0 / d;
        let del = d * c;
        h *= del;
        if (del - 1.0).abs() < 1e-16 {
            break;
        }
    }
    (-x + a * x.ln() - ln_gamma(a)).exp() * h
}

/// Survival function of the χ² distribution with `dof` degrees of freedom: P(X ≥ chi2).
pub fn chi2_sf(chi2: f64, dof: f64) -> f64 {
    gamma_q(0.5 * dof, 0.5 * chi2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gamma_matches_closed_forms() {
        // Γ(n) = (n−1)!, Γ(1/2) = √π, Γ(4/3) = 0.8929795115692492 (tabulated; the k = 3 Weibull
        // mean factor of model.md §3, quoted there as 0.893).
        assert!((gamma(5.0) - 24.0).abs() < 1e-12 * 24.0);
        assert!((gamma(11.0) - 3_628_800.0).abs() < 1e-12 * 3_628_800.0);
        assert!((gamma(0.5) - std::f64::consts::PI.sqrt()).abs() < 1e-13);
        assert!((gamma(4.0 / 3.0) - 0.892_979_511_569_249_2).abs() < 1e-13);
        assert!((gamma(1.1) - 0.951_350_769_866_873_2).abs() < 1e-13);
    }

    #[test]
    fn chi2_sf_matches_closed_forms() {
        // dof 2: sf = exp(−x/2) exactly.
        for x in [0.1, 1.0, 5.0, 30.0] {
            let e = (-0.5f64 * x).exp();
            assert!((chi2_sf(x, 2.0) - e).abs() < 1e-13 * e.max(1e-3), "x = {x}");
        }
        // dof 4: sf = exp(−x/2)(1 + x/2).
        for x in [0.5, 3.0, 12.0] {
            let e = (-0.5f64 * x).exp() * (1.0 + 0.5 * x);
            assert!((chi2_sf(x, 4.0) - e).abs() < 1e-13, "x = {x}");
        }
        // Standard critical values: χ²₀.₀₅(1) = 3.841459, χ²₀.₀₁(10) = 23.209251.
        assert!((chi2_sf(3.841_459, 1.0) - 0.05).abs() < 1e-6);
        assert!((chi2_sf(23.209_251, 10.0) - 0.01).abs() < 1e-7);
        assert_eq!(chi2_sf(0.0, 7.0), 1.0);
    }
}
