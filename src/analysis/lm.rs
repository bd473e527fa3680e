//! A compact Levenberg–Marquardt least-squares solver over nalgebra, for the few-parameter fits
//! of the analysis (Åström FMD, Weibull Q3). See docs/decisions-analysis.md for why this is not
//! the `levenberg-marquardt` crate (its newest release pulls a second nalgebra).
//!
//! Minimises χ² = Σ r_k(x)² with Marquardt's diagonal scaling, (JᵀJ + λ diag JᵀJ) δ = −Jᵀr, so the
//! step does not depend on the units of each parameter. Parameters can be held fixed, and a
//! validity predicate rejects steps that leave the domain (treated like a χ² increase). The
//! covariance returned is (JᵀJ)⁻¹ at the minimum over the free parameters, i.e. unscaled: the
//! caller decides whether the residuals carry absolute errors or must be scaled by χ²/ν.

use nalgebra::{DMatrix, DVector};

use super::error::{Result, bail};

pub(crate) struct LmResult {
    pub x: Vec<f64>,
    pub chi2: f64,
    /// Full n_par × n_par covariance; rows and columns of fixed parameters are zero, those of
    /// free parameters that the data do not constrain at the minimum are NaN.
    pub covariance: DMatrix<f64>,
    /// Free parameters with no effect on the residuals at the minimum (a zero Jacobian column,
    /// e.g. the scale of a term whose weight went to zero): their value is arbitrary.
    pub unidentified: Vec<usize>,
    pub iterations: usize,
}

/// `eval(x, r, j)` fills the residuals `r` (length n_res) and the Jacobian `j` (n_res × n_par,
/// ∂r_k/∂x_i) at `x`, and returns false if the model cannot be evaluated there.
pub(crate) fn minimize(
    n_res: usize,
    x0: &[f64],
    free: &[bool],
    mut eval: impl FnMut(&[f64], &mut DVector<f64>, &mut DMatrix<f64>) -> bool,
    valid: impl Fn(&[f64]) -> bool,
    max_iter: usize,
) -> Result<LmResult> {
    let n_par = x0.len();
    let idx: Vec<usize> = (0..n_par).filter(|&i| free[i]).collect();
    let nf = idx.len();
    if nf == 0 {
        bail!("fit: no free parameters");
    }
    if n_res <= nf {
        bail!("fit: {n_res} data points for {nf} free parameters");
    }
    if !valid(x0) {
        bail!("fit: starting point {x0:?} is outside the parameter domain");
    }
    let mut x = x0.to_vec();
    let mut r = DVector::zeros(n_res);
    let mut j = DMatrix::zeros(n_res, n_par);
    if !eval(&x, &mut r, &mut j) || !r.iter().all(|v| v.is_finite()) {
        bail!("fit: model cannot be evaluated at the starting point {x0:?}");
    }
    let mut chi2 = r.norm_squared();
    let mut x_try = x.clone();
    let mut r_try = DVector::zeros(n_res);
    let mut j_try = DMatrix::zeros(n_res, n_par);
    let mut lambda = 1e-3;
    let mut iterations = 0;
    let free_cols = |j: &DMatrix<f64>| DMatrix::from_fn(n_res, nf, |k, c| j[(k, idx[c])]);

    'outer: while iterations < max_iter {
        iterations += 1;
        let jf = free_cols(&j);
        let a = jf.transpose() * &jf;
        let g = jf.transpose() * &r;
        let dmax = a.diagonal().max();
        loop {
            let mut m = a.clone();
            for c in 0..nf {
                m[(c, c)] += lambda * a[(c, c)].max(1e-12 * dmax);
            }
            let Some(ch) = m.cholesky() else {
                lambda *= 10.0;
                if lambda > 1e16 {
                    break 'outer;
                }
                continue;
            };
            let delta = ch.solve(&(-&g));
            x_try.copy_from_slice(&x);
            for (c, &i) in idx.iter().enumerate() {
                x_try[i] += delta[c];
            }
            let ok = valid(&x_try) && eval(&x_try, &mut r_try, &mut j_try) && r_try.iter().all(|v| v.is_finite());
            let chi2_try = if ok { r_try.norm_squared() } else { f64::INFINITY };
            if chi2_try <= chi2 {
                let small_step = idx.iter().enumerate().all(|(c, &i)| delta[c].abs() <= 1e-10 * (x[i].abs() + 1e-10));
                let small_gain = chi2 - chi2_try <= 1e-12 * chi2 + 1e-300;
                std::mem::swap(&mut x, &mut x_try);
                std::mem::swap(&mut r, &mut r_try);
                std::mem::swap(&mut j, &mut j_try);
                chi2 = chi2_try;
                lambda = (lambda * 0.1).max(1e-12);
                if small_step || small_gain {
                    break 'outer;
                }
                break;
            }
            lambda *= 10.0;
            if lambda > 1e16 {
                // No downhill step even at gradient-descent lengths: at the minimum to round-off.
                break 'outer;
            }
        }
    }

    // Parameters the data do not constrain at the minimum are not identifiable: a vanishing
    // Jacobian column (the scale of a term whose weight went to zero), or a combination of
    // columns that vanishes (A and β once the exponential term of the Åström form is gone:
    // only A(1−β) is measured). Instead of failing the whole fit, drop them one at a time from
    // the normal matrix, the one with the largest share of its weakest direction first, until
    // the rest is well conditioned; their covariance is NaN and the others' covariance holds
    // them at their fitted values.
    let jf = free_cols(&j);
    // A column below 1e-6 of the largest (in norm) moves the residuals a million times less per
    // unit: with the parameters scaled to order one (logs, fractions, exponents), that is a
    // parameter whose term has left the model (τ once β = 1), and its σ would be ~1e6 or more.
    let norms: Vec<f64> = (0..nf).map(|c| jf.column(c).norm_squared()).collect();
    let norm_max = norms.iter().copied().fold(0.0, f64::max);
    let mut kept: Vec<usize> = (0..nf).filter(|&c| norms[c] > 1e-12 * norm_max && norms[c] > 0.0).collect();
    let ch = loop {
        if kept.is_empty() {
            bail!("fit: no parameter affects the residuals at the minimum");
        }
        let jk = DMatrix::from_fn(n_res, kept.len(), |k, c| jf[(k, kept[c])]);
        let a = jk.transpose() * &jk;
        // Correlation scaling, so that the test does not depend on the parameters' units.
        let d: Vec<f64> = (0..kept.len()).map(|c| a[(c, c)].sqrt().recip()).collect();
        let corr = DMatrix::from_fn(kept.len(), kept.len(), |r, c| a[(r, c)] * d[r] * d[c]);
        let eig = corr.clone().symmetric_eigen();
        let (weakest, &lambda_min) =
            eig.eigenvalues.iter().enumerate().min_by(|x, y| x.1.total_cmp(y.1)).expect("non-empty");
        if lambda_min > 1e-12 * kept.len() as f64
            && let Some(ch) = a.cholesky()
        {
            break ch;
        }
        let v = eig.eigenvectors.column(weakest);
        let drop = (0..kept.len()).max_by(|&x, &y| v[x].abs().total_cmp(&v[y].abs())).expect("non-empty");
        kept.remove(drop);
    };
    let unidentified: Vec<usize> = (0..nf).filter(|c| !kept.contains(c)).map(|c| idx[c]).collect();
    let cf = ch.inverse();
    let mut covariance = DMatrix::zeros(n_par, n_par);
    for &i in &unidentified {
        for k in 0..n_par {
            covariance[(i, k)] = f64::NAN;
            covariance[(k, i)] = f64::NAN;
        }
    }
    for (a, &ca) in kept.iter().enumerate() {
        for (b, &cb) in kept.iter().enumerate() {
            covariance[(idx[ca], idx[cb])] = cf[(a, b)];
        }
    }
    Ok(LmResult { x, chi2, covariance, unidentified, iterations })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_line_matches_the_closed_form() {
        // y = 2 + 3x at x = 0..4 with residual offsets +1, −1, 0, −1, +1 (sum 0, Σ x·e = 0), so the
        // least-squares line is exactly y = 2 + 3x; (JᵀJ)⁻¹ for the design [1, x] is
        // [[Σx², −Σx], [−Σx, n]]/(nΣx² − (Σx)²) = [[30, −10], [−10, 5]]/50.
        // Linear problem: LM lands on it to round-off, so 1e-9.
        let xs = [0.0, 1.0, 2.0, 3.0, 4.0];
        let e = [1.0, -1.0, 0.0, -1.0, 1.0];
        let res = minimize(
            5,
            &[0.0, 0.0],
            &[true, true],
            |p, r, j| {
                for k in 0..5 {
                    r[k] = p[0] + p[1] * xs[k] - (2.0 + 3.0 * xs[k] + e[k]);
                    j[(k, 0)] = 1.0;
                    j[(k, 1)] = xs[k];
                }
                true
            },
            |_| true,
            100,
        )
        .unwrap();
        assert!((res.x[0] - 2.0).abs() < 1e-9 && (res.x[1] - 3.0).abs() < 1e-9);
        assert!((res.chi2 - 4.0).abs() < 1e-9);
        assert!((res.covariance[(0, 0)] - 0.6).abs() < 1e-9);
        assert!((res.covariance[(0, 1)] + 0.2).abs() < 1e-9);
        assert!((res.covariance[(1, 1)] - 0.1).abs() < 1e-9);
    }

    #[test]
    fn exponential_decay_with_a_fixed_parameter() {
        // y = a·exp(−x/b), a fixed at its true 2, b free from start 3 (truth 0.5); exact data, so
        // b must come back to 1e-8, and the fixed a must not move at all.
        let xs: Vec<f64> = (0..20).map(|k| k as f64 * 0.1).collect();
        let res = minimize(
            20,
            &[2.0, 3.0],
            &[false, true],
            |p, r, j| {
                for (k, &x) in xs.iter().enumerate() {
                    let f = p[0] * (-x / p[1]).exp();
                    r[k] = f - 2.0 * (-x / 0.5).exp();
                    j[(k, 0)] = f / p[0];
                    j[(k, 1)] = f * x / (p[1] * p[1]);
                }
                true
            },
            |p| p[1] > 0.0,
            200,
        )
        .unwrap();
        assert_eq!(res.x[0], 2.0);
        assert!((res.x[1] - 0.5).abs() < 1e-8, "b = {}", res.x[1]);
        assert_eq!(res.covariance[(0, 0)], 0.0);
        assert!(minimize(1, &[1.0], &[true], |_, _, _| true, |_| true, 5).is_err());
    }

    #[test]
    fn a_parameter_without_effect_is_reported_not_fatal() {
        // y = p0 + p1·p2·x with p1 driven to 0 by the data (y = 2 exactly): at the minimum p2 has
        // no effect, its column is zero. The fit must return p0 = 2 with the variance 1/n of a
        // mean (Jacobian column of ones), p2 flagged unidentified with NaN covariance.
        // Before this rule the whole fit failed with "singular normal matrix".
        let xs = [0.0, 1.0, 2.0, 3.0];
        let res = minimize(
            4,
            &[0.0, 0.0, 1.0],
            &[true, false, true],
            |p, r, j| {
                for k in 0..4 {
                    r[k] = p[0] + p[1] * p[2] * xs[k] - 2.0;
                    j[(k, 0)] = 1.0;
                    j[(k, 1)] = p[2] * xs[k];
                    j[(k, 2)] = p[1] * xs[k];
                }
                true
            },
            |_| true,
            50,
        )
        .unwrap();
        assert!((res.x[0] - 2.0).abs() < 1e-12);
        assert_eq!(res.unidentified, vec![2]);
        assert!((res.covariance[(0, 0)] - 0.25).abs() < 1e-12);
        assert!(res.covariance[(2, 2)].is_nan() && res.covariance[(0, 2)].is_nan());
        assert_eq!(res.covariance[(1, 1)], 0.0, "a fixed parameter keeps zero covariance");
    }
}
