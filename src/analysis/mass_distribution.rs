//! Fragment mass distribution F(m), its Åström fit, and the mass-weighted size distribution Q3(s)
//! with its Weibull fit (model.md §8 "Fragment mass density", "Cumulative mass-weighted size
//! distribution", "Åström et al. 2004"; seed Eq. 1).
//!
//! Masses are normalised by the total mass of their realization: m = M/M_tot.
//!
//! **Binning.** Geometric edges m_min·10^{k/n}, n bins per decade, from m_min (by default the
//! smallest particle mass / M_tot, so a one-particle fragment lands in the first bin) up to the
//! first edge ≥ 1. With the bi-disperse packing (D2 = 0.95 D1, model.md §1) the two one-particle
//! masses differ by 0.857, which fits in one bin for n ≤ 14.
//!
//! **Normalisation.** F(m_k) = N_k / (S · Δm_k), where N_k is the count in bin k summed over
//! realizations and S is the normaliser: S = N_real (per realization, model.md §8's practical
//! form; ∫F dm = mean number of fragments per realization) or S = Σ_k N_k (per fragment; F is
//! then a probability density). Which one the papers used is unconfirmed (model.md §8); exponents
//! do not depend on it, and both are offered. S and the choice are returned with the density.

use nalgebra::{DMatrix, DVector};

use super::error::{Result, bail, check_positive};
use super::lm;

/// Geometric bin edges in normalised mass m = M/M_tot.
#[derive(Clone, Debug, PartialEq)]
pub struct LogBins {
    /// Bins per decade.
    pub per_decade: usize,
    /// n_bins + 1 increasing edges; edges\[0] = m_min, edges\[k] = m_min·10^{k/per_decade}.
    pub edges: Vec<f64>,
}

impl LogBins {
    /// Edges from `m_min` up to the first edge ≥ `m_max` (normalised masses, 0 < m_min < m_max).
    pub fn new(m_min: f64, m_max: f64, per_decade: usize) -> Result<Self> {
        if !(m_min.is_finite() && m_min > 0.0 && m_max.is_finite() && m_max > m_min) {
            bail!("LogBins::new: need 0 < m_min < m_max, got m_min = {m_min}, m_max = {m_max}");
        }
        if per_decade == 0 || per_decade > 1000 {
            bail!("LogBins::new: per_decade = {per_decade} must be in 1..=1000");
        }
        // The 1e-9 keeps an m_max that is itself an edge (up to round-off) from adding a bin.
        let n_bins = ((m_max / m_min).log10() * per_decade as f64 - 1e-9).ceil().max(1.0) as usize;
        let edges = (0..=n_bins).map(|k| m_min * 10f64.powf(k as f64 / per_decade as f64)).collect();
        Ok(Self { per_decade, edges })
    }

    /// Edges from m_min = (smallest particle mass)/(Σ particle masses) to 1.
    pub fn from_particle_masses(particle_mass_kg: &[f64], per_decade: usize) -> Result<Self> {
        if particle_mass_kg.is_empty() {
            bail!("LogBins::from_particle_masses: no particles");
        }
        check_positive(particle_mass_kg, "particle_mass_kg")?;
        let total: f64 = particle_mass_kg.iter().sum();
        let min = particle_mass_kg.iter().copied().fold(f64::INFINITY, f64::min);
        if particle_mass_kg.len() == 1 {
            bail!("LogBins::from_particle_masses: one particle gives no mass range");
        }
        Self::new(min / total, 1.0, per_decade)
    }

    pub fn n_bins(&self) -> usize {
        self.edges.len() - 1
    }

    /// Δm_k = upper − lower edge.
    pub fn width(&self, k: usize) -> f64 {
        self.edges[k + 1] - self.edges[k]
    }

    /// Geometric centre √(lower·upper), where a log-binned density is plotted.
    pub fn centre(&self, k: usize) -> f64 {
        (self.edges[k] * self.edges[k + 1]).sqrt()
    }

    /// The bin holding m (half-open [lo, hi), the last bin closed), or None outside the edges.
    /// A relative slack of 1e-9 at both ends keeps a one-particle fragment, whose m is computed
    /// by the caller with different round-off from m_min, inside the first bin.
    #[inline]
    pub fn index(&self, m: f64) -> Option<usize> {
        let n = self.n_bins();
        if !(m >= self.edges[0] * (1.0 - 1e-9) && m <= self.edges[n] * (1.0 + 1e-9)) {
            return None;
        }
        Some(self.edges.partition_point(|&e| e <= m).clamp(1, n) - 1)
    }
}

/// How the accumulated counts are normalised into a density; see the module docs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Normalisation {
    /// S = number of realizations: ∫F dm = mean fragments per realization.
    PerRealization,
    /// S = number of fragments counted in the bins: ∫F dm = 1.
    PerFragment,
}

/// Counts of normalised fragment masses in log bins, accumulated over realizations.
#[derive(Clone, Debug, PartialEq)]
pub struct MassHistogram {
    pub bins: LogBins,
    pub counts: Vec<u64>,
    pub n_realizations: u64,
    /// Fragments below the first edge and above the last (not in `counts`).
    pub n_below: u64,
    pub n_above: u64,
}

impl MassHistogram {
    pub fn new(bins: LogBins) -> Self {
        let n = bins.n_bins();
        Self { bins, counts: vec![0; n], n_realizations: 0, n_below: 0, n_above: 0 }
    }

    /// Adds one realization given its fragment masses normalised by its total mass.
    pub fn add_realization(&mut self, fragment_mass_normalised: &[f64]) -> Result<()> {
        check_positive(fragment_mass_normalised, "fragment_mass_normalised")?;
        self.add_unchecked(fragment_mass_normalised, 1.0);
        Ok(())
    }

    /// Adds one realization given fragment masses in kg; normalises by their sum (the fragments
    /// of one realization partition the specimen).
    pub fn add_realization_kg(&mut self, fragment_mass_kg: &[f64]) -> Result<()> {
        if fragment_mass_kg.is_empty() {
            bail!("add_realization_kg: no fragments");
        }
        check_positive(fragment_mass_kg, "fragment_mass_kg")?;
        let total: f64 = fragment_mass_kg.iter().sum();
        self.add_unchecked(fragment_mass_kg, 1.0 / total);
        Ok(())
    }

    fn add_unchecked(&mut self, m: &[f64], scale: f64) {
        for &v in m {
            let v = v * scale;
            match self.bins.index(v) {
                Some(k) => self.counts[k] += 1,
                None if v < self.bins.edges[0] => self.n_below += 1,
                None => self.n_above += 1,
            }
        }
        self.n_realizations += 1;
    }

    /// The density F(m_k) = N_k/(S·Δm_k) with Poisson errors √N_k/(S·Δm_k).
    pub fn density(&self, normalisation: Normalisation) -> Result<MassDensity> {
        if self.n_realizations == 0 {
            bail!("MassHistogram::density: no realizations added");
        }
        let in_bins: u64 = self.counts.iter().sum();
        let normaliser = match normalisation {
            Normalisation::PerRealization => self.n_realizations as f64,
            Normalisation::PerFragment if in_bins > 0 => in_bins as f64,
            Normalisation::PerFragment => bail!("MassHistogram::density: no fragment in the bins"),
        };
        let n = self.bins.n_bins();
        let counts: Vec<f64> = self.counts.iter().map(|&c| c as f64).collect();
        let w: Vec<f64> = (0..n).map(|k| self.bins.width(k)).collect();
        Ok(MassDensity {
            m_lo: self.bins.edges[..n].to_vec(),
            m_hi: self.bins.edges[1..].to_vec(),
            m_centre: (0..n).map(|k| self.bins.centre(k)).collect(),
            density: (0..n).map(|k| counts[k] / (normaliser * w[k])).collect(),
            sigma: (0..n).map(|k| counts[k].sqrt() / (normaliser * w[k])).collect(),
            counts,
            normaliser,
            normalisation,
            n_realizations: self.n_realizations,
        })
    }
}

/// A log-binned density with its metadata: everything needed to plot it or to refit it.
#[derive(Clone, Debug, PartialEq)]
pub struct MassDensity {
    /// Bin edges and geometric centres (normalised mass).
    pub m_lo: Vec<f64>,
    pub m_hi: Vec<f64>,
    pub m_centre: Vec<f64>,
    /// Raw counts N_k summed over realizations (f64 so synthetic or merged data fit the type).
    pub counts: Vec<f64>,
    /// F(m_k) = N_k/(S·Δm_k), per unit normalised mass.
    pub density: Vec<f64>,
    /// Poisson error √N_k/(S·Δm_k).
    pub sigma: Vec<f64>,
    /// S, the divisor of the normalisation.
    pub normaliser: f64,
    pub normalisation: Normalisation,
    pub n_realizations: u64,
}

// ---------------------------------------------------------------------------------------------
// Åström fit

/// Parameters of F(m) = A[(1−β) m^{−τ} exp(−m/m̄0) + β exp(−m/m̄1)] (seed Eq. 1), m normalised.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AstromParams {
    /// A, in the units of the density (per unit normalised mass, per S).
    pub amplitude: f64,
    /// β ∈ [0, 1]: weight of Poisson nucleation against branching–merging.
    pub beta: f64,
    /// τ, 5/3 in 3D (model.md §8).
    pub tau: f64,
    /// m̄0, cutoff of the power-law part (normalised mass).
    pub m0: f64,
    /// m̄1, scale of the exponential part (normalised mass).
    pub m1: f64,
}

impl AstromParams {
    /// F(m).
    pub fn density(&self, m: f64) -> f64 {
        self.amplitude
            * ((1.0 - self.beta) * m.powf(-self.tau) * (-m / self.m0).exp() + self.beta * (-m / self.m1).exp())
    }
}

/// Result of [`fit_astrom`]. The uncertainties are 1σ from the covariance (JᵀWJ)⁻¹ with Poisson
/// weights, *not* scaled by χ²/ν, because the weights are absolute errors; if `chi2 / dof` is
/// well above 1 the model does not describe the data and the errors should be read as lower
/// bounds (multiply by √(χ²/ν) for the usual conservative estimate).
#[derive(Clone, Debug, PartialEq)]
pub struct AstromFit {
    pub params: AstromParams,
    /// 1σ of each parameter; `sigma.tau` is 0 when τ was fixed, and a σ is NaN for a parameter
    /// the data do not constrain at the minimum (m̄1 when β = 0; τ and m̄0 when β = 1).
    pub sigma: AstromParams,
    /// Covariance in the order (A, β, τ, m̄0, m̄1).
    pub covariance: [[f64; 5]; 5],
    pub tau_fixed: bool,
    /// Free parameters the data do not constrain at the minimum (their σ is NaN), by name.
    pub unidentified: Vec<&'static str>,
    /// Pearson χ² = Σ (N_k − μ_k)²/μ_k over the bins used, with μ_k the fitted expected count.
    pub chi2: f64,
    /// Bins used − free parameters.
    pub dof: usize,
    pub bins_used: usize,
    pub iterations: usize,
}

/// The Åström parameters in the fit's order (A, β, τ, m̄0, m̄1), as named in `unidentified`.
const PARAMETER_NAMES: [&str; 5] = ["amplitude", "beta", "tau", "m0", "m1"];

impl AstromFit {
    /// The parameters the data determine: those in `unidentified` are NaN, so that means over
    /// runs do not average arbitrary values.
    pub fn determined(&self) -> AstromParams {
        let p = self.params;
        let mut v = [p.amplitude, p.beta, p.tau, p.m0, p.m1];
        for (k, name) in PARAMETER_NAMES.iter().enumerate() {
            if self.unidentified.contains(name) {
                v[k] = f64::NAN;
            }
        }
        AstromParams { amplitude: v[0], beta: v[1], tau: v[2], m0: v[3], m1: v[4] }
    }
}

/// Options of [`fit_astrom`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AstromFitOptions {
    /// Only bins lying wholly inside [m_lo, m_hi] are fitted (normalised mass). The smallest
    /// bins are often worth excluding: fragments of 1, 2, 3 particles are discrete masses.
    pub m_lo: f64,
    pub m_hi: f64,
    /// Reweighting passes; see [`fit_astrom`]. 3 is enough for the weights to settle.
    pub passes: usize,
    pub max_iter: usize,
}

impl Default for AstromFitOptions {
    fn default() -> Self {
        Self { m_lo: 0.0, m_hi: f64::INFINITY, passes: 3, max_iter: 500 }
    }
}

/// Gauss–Legendre nodes and weights on [−1, 1], 5 points: exact for polynomials of degree 9 in
/// ln m, so the bin integral of the smooth Åström density is exact to ~1e-10 for ≤ 1-decade bins.
const GL5: [(f64, f64); 5] = [
    (0.0, 0.568_888_888_888_888_9),
    (-0.538_469_310_105_683_1, 0.478_628_670_499_366_5),
    (0.538_469_310_105_683_1, 0.478_628_670_499_366_5),
    (-0.906_179_845_938_664, 0.236_926_885_056_189_1),
    (0.906_179_845_938_664, 0.236_926_885_056_189_1),
];

/// Weighted non-linear least squares fit of the Åström form to a log-binned density.
///
/// * The fit compares counts, not densities: the model's expected count in bin k is
///   μ_k = S ∫_bin F(m) dm, integrated by 5-point Gauss–Legendre in ln m, so wide log bins
///   carry no bin-centre bias (≈ 0.1 % for m^{−5/3} at 10 bins per decade otherwise).
/// * Weights are Poisson: residual (μ_k − N_k)/√V_k. The first pass takes V_k = max(N_k, 1)
///   (Neyman); each later pass takes V_k = μ_k of the previous pass (Pearson), which removes the
///   low bias that Neyman weights give at small counts and lets empty bins count. The fit is
///   therefore close to the Poisson maximum-likelihood fit, and includes empty bins.
/// * LM works in (ln A, β, τ, u0, u1) with ln m̄ = c + w·tanh(u) (m̄ within three decades of the
///   fitted masses), which keeps A, m̄0, m̄1 positive; steps with β outside [0, 1] are rejected. The covariance is mapped back to (A, β, τ, m̄0, m̄1).
/// * `fix_tau = Some(τ)` holds τ at that value (5/3 in the seed), ignoring `start.tau`.
pub fn fit_astrom(
    density: &MassDensity,
    start: &AstromParams,
    fix_tau: Option<f64>,
    options: &AstromFitOptions,
) -> Result<AstromFit> {
    let n = density.counts.len();
    if density.m_lo.len() != n || density.m_hi.len() != n {
        bail!("fit_astrom: density arrays have different lengths");
    }
    if !(density.normaliser.is_finite() && density.normaliser > 0.0) {
        bail!("fit_astrom: normaliser {} must be > 0", density.normaliser);
    }
    let p0 = AstromParams { tau: fix_tau.unwrap_or(start.tau), ..*start };
    let p0_ok = p0.amplitude > 0.0 && p0.m0 > 0.0 && p0.m1 > 0.0 && p0.tau.is_finite();
    if !(p0_ok && (0.0..=1.0).contains(&p0.beta)) {
        bail!("fit_astrom: start {p0:?} needs A, m̄0, m̄1 > 0, β in [0, 1], finite τ");
    }
    let used: Vec<usize> =
        (0..n).filter(|&k| density.m_lo[k] >= options.m_lo && density.m_hi[k] <= options.m_hi).collect();
    if used.iter().any(|&k| !(density.m_lo[k] > 0.0 && density.m_hi[k] > density.m_lo[k])) {
        bail!("fit_astrom: bin edges must be positive and increasing");
    }
    if used.iter().any(|&k| density.counts[k].is_nan() || density.counts[k] < 0.0) {
        bail!("fit_astrom: negative or NaN count");
    }
    let nu = used.len();
    // Each free parameter needs a populated bin: one fragment (an unbroken sphere) or a few
    // masses in range would otherwise be "fitted" through empty bins, with meaningless numbers.
    let populated = used.iter().filter(|&&k| density.counts[k] > 0.0).count();
    let needed = if fix_tau.is_some() { 4 } else { 5 };
    if populated <= needed {
        bail!(
            "fit_astrom: {populated} populated bins in the fit range for {needed} free parameters (too few fragments)"
        );
    }
    // Quadrature nodes (m, weight including dm = m du and S) for every used bin, once.
    let mut nodes = Vec::with_capacity(nu * GL5.len());
    for &k in &used {
        let (u0, u1) = (density.m_lo[k].ln(), density.m_hi[k].ln());
        let (mid, half) = (0.5 * (u0 + u1), 0.5 * (u1 - u0));
        for &(x, w) in &GL5 {
            let m = (mid + half * x).exp();
            nodes.push((m, density.normaliser * w * half * m));
        }
    }
    let observed: Vec<f64> = used.iter().map(|&k| density.counts[k]).collect();
    // m̄0 and m̄1 live within three decades of the fitted masses: beyond, a cutoff or a scale no
    // longer shapes F(m) over the data (and ln m̄0 ran to overflow when the data show no cutoff).
    // They are fitted through ln m̄ = c + w·tanh(u), smooth and unbounded in u, so LM never stalls
    // on a hard bound; near a bound ∂/∂u → 0 and the parameter is reported not identifiable.
    let (ln_lo, ln_hi) = (
        (used.iter().map(|&k| density.m_lo[k]).fold(f64::INFINITY, f64::min) * 1e-3).ln(),
        (used.iter().map(|&k| density.m_hi[k]).fold(0.0, f64::max) * 1e3).ln(),
    );
    let (c, w) = (0.5 * (ln_lo + ln_hi), 0.5 * (ln_hi - ln_lo));
    let to_u = |m: f64| ((m.ln() - c) / w).clamp(-0.999_999, 0.999_999).atanh();
    let scale_of = |u: f64| ((c + w * u.tanh()).exp(), w * (1.0 - u.tanh().powi(2)));
    // μ_k and ∂μ_k/∂θ for θ = (ln A, β, τ, u0, u1).
    let expected = |x: &[f64], mu: &mut [f64], dmu: &mut DMatrix<f64>| {
        let ((m0, dm0), (m1, dm1)) = (scale_of(x[3]), scale_of(x[4]));
        let (a, beta, tau) = (x[0].exp(), x[1], x[2]);
        for b in 0..nu {
            let mut s = [0.0; 6];
            for &(m, w) in &nodes[b * GL5.len()..(b + 1) * GL5.len()] {
                let p = m.powf(-tau) * (-m / m0).exp();
                let e = (-m / m1).exp();
                let f = a * ((1.0 - beta) * p + beta * e);
                s[0] += w * f;
                s[1] += w * f; // ∂/∂ln A
                s[2] += w * a * (e - p);
                s[3] += -w * a * (1.0 - beta) * p * m.ln();
                s[4] += w * a * (1.0 - beta) * p * m / m0 * dm0;
                s[5] += w * a * beta * e * m / m1 * dm1;
            }
            mu[b] = s[0];
            for i in 0..5 {
                dmu[(b, i)] = s[i + 1];
            }
        }
    };
    let mut x = vec![p0.amplitude.ln(), p0.beta, p0.tau, to_u(p0.m0), to_u(p0.m1)];
    let free = [true, true, fix_tau.is_none(), true, true];
    let valid = |x: &[f64]| (0.0..=1.0).contains(&x[1]) && x.iter().all(|v| v.is_finite());
    let mut variance: Vec<f64> = observed.iter().map(|&c| c.max(1.0)).collect();
    let mut mu = vec![0.0; nu];
    let mut dmu = DMatrix::zeros(nu, 5);
    let mut result = None;
    for _ in 0..options.passes.max(1) {
        let sd: Vec<f64> = variance.iter().map(|v| v.sqrt()).collect();
        let res = lm::minimize(
            nu,
            &x,
            &free,
            |x, r: &mut DVector<f64>, j: &mut DMatrix<f64>| {
                expected(x, &mut mu, &mut dmu);
                for b in 0..nu {
                    r[b] = (mu[b] - observed[b]) / sd[b];
                    for i in 0..5 {
                        j[(b, i)] = dmu[(b, i)] / sd[b];
                    }
                }
                true
            },
            valid,
            options.max_iter,
        )?;
        x.copy_from_slice(&res.x);
        expected(&x, &mut mu, &mut dmu);
        // Floor: a bin the model says is empty would get infinite weight otherwise.
        variance = mu.iter().map(|&m| m.max(1e-3)).collect();
        result = Some(res);
    }
    let res = result.expect("at least one pass");
    let chi2 = (0..nu).map(|b| (mu[b] - observed[b]).powi(2) / variance[b]).sum();
    let ((m0, dm0), (m1, dm1)) = (scale_of(x[3]), scale_of(x[4]));
    let params = AstromParams { amplitude: x[0].exp(), beta: x[1], tau: x[2], m0, m1 };
    // Natural = D·θ-covariance·D with D = diag(A, 1, 1, m̄0·dln m̄0/du0, m̄1·dln m̄1/du1).
    let scale = [params.amplitude, 1.0, 1.0, m0 * dm0, m1 * dm1];
    let mut covariance = [[0.0; 5]; 5];
    for i in 0..5 {
        for j in 0..5 {
            covariance[i][j] = scale[i] * scale[j] * res.covariance[(i, j)];
        }
    }
    // NaN (not 0) for a parameter the data do not constrain (lm::LmResult::unidentified), e.g.
    // m̄1 once β = 0: `f64::max` would turn the NaN into 0, a false certainty.
    let sd = |i: usize| if covariance[i][i].is_nan() { f64::NAN } else { covariance[i][i].max(0.0).sqrt() };
    let n_free = free.iter().filter(|&&f| f).count();
    Ok(AstromFit {
        params,
        sigma: AstromParams { amplitude: sd(0), beta: sd(1), tau: sd(2), m0: sd(3), m1: sd(4) },
        covariance,
        tau_fixed: fix_tau.is_some(),
        unidentified: res.unidentified.iter().map(|&i| PARAMETER_NAMES[i]).collect(),
        chi2,
        dof: nu - n_free,
        bins_used: nu,
        iterations: res.iterations,
    })
}

/// The seed's two fits: τ fixed at 5/3 (the 3D branching–merging value), then τ free, starting
/// from the fixed-τ result (or from `start` when that failed). Each result stands on its own, so
/// a failure of one keeps the other. The free model contains the τ = 5/3 one, so its minimum
/// cannot lie above the fixed fit's χ²; a free fit that ends there has stalled (typically τ runs
/// off once β → 1 empties the power-law term) and is an error, not a fitted τ.
pub fn fit_astrom_fixed_and_free(
    density: &MassDensity,
    start: &AstromParams,
    options: &AstromFitOptions,
) -> (Result<AstromFit>, Result<AstromFit>) {
    let fixed = fit_astrom(density, start, Some(5.0 / 3.0), options);
    let free_start = fixed.as_ref().map_or(*start, |f| f.params);
    let mut free = fit_astrom(density, &free_start, None, options);
    if let (Ok(g), Ok(f)) = (&free, &fixed)
        && g.chi2 > f.chi2 * (1.0 + 1e-6)
    {
        free = Err(super::error::AnalysisError(format!(
            "fit: the free fit stalled at χ² = {:.4e}, above the τ = 5/3 fit's {:.4e} (τ = {:.3}, β = {:.6}): no τ \
             is determined",
            g.chi2, f.chi2, g.params.tau, g.params.beta
        )));
    }
    (fixed, free)
}

// ---------------------------------------------------------------------------------------------
// Q3(s) and its Weibull fit

/// Cumulative mass-weighted size distribution, points sorted by size.
#[derive(Clone, Debug, PartialEq)]
pub struct Q3Curve {
    /// s = (M/M_tot)^{1/3}, the equal-mass sphere diameter over D (uniform density, model.md §8).
    pub s: Vec<f64>,
    /// Mass fraction of fragments with size ≤ s (the fragment at s included).
    pub q3: Vec<f64>,
    /// Mid-step value: fragments smaller than s plus half of those at s. The least-biased point
    /// for a fit of a continuous curve to a step function.
    pub q3_mid: Vec<f64>,
}

/// Q3 from normalised fragment masses; several realizations may be concatenated, each summing
/// to 1, and Q3 is then their average (it is normalised by the sum of all masses given).
pub fn q3_distribution(fragment_mass_normalised: &[f64]) -> Result<Q3Curve> {
    if fragment_mass_normalised.is_empty() {
        bail!("q3_distribution: no fragments");
    }
    check_positive(fragment_mass_normalised, "fragment_mass_normalised")?;
    let mut m = fragment_mass_normalised.to_vec();
    m.sort_by(f64::total_cmp);
    let total: f64 = m.iter().sum();
    let mut cum = 0.0;
    let (mut q3, mut q3_mid) = (Vec::with_capacity(m.len()), Vec::with_capacity(m.len()));
    for &v in &m {
        q3_mid.push((cum + 0.5 * v) / total);
        cum += v;
        q3.push(cum / total);
    }
    Ok(Q3Curve { s: m.iter().map(|v| v.cbrt()).collect(), q3, q3_mid })
}

/// Q3(s) = 1 − exp[−(s/s_c)^{k_s}] fitted to the points with s ≥ s_min.
#[derive(Clone, Debug, PartialEq)]
pub struct WeibullFit {
    pub s_c: f64,
    pub k_s: f64,
    /// 1σ from the covariance scaled by the residual variance χ²/(n−2). The points of a
    /// cumulative curve are correlated, so these are indicative, not rigorous.
    pub sigma_s_c: f64,
    pub sigma_k_s: f64,
    /// √(χ²/(n−2)), the rms misfit in Q3.
    pub rms_residual: f64,
    pub n_points: usize,
}

/// Unweighted least squares fit of the Weibull form to (s, Q3) points with s ≥ `s_min` (use
/// [`Q3Curve::q3_mid`] for fragment data). The start comes from the linearised form
/// ln(−ln(1−Q3)) = k ln s − k ln s_c over the points with 0 < Q3 < 1, so no guess is needed.
pub fn fit_weibull_q3(s: &[f64], q3: &[f64], s_min: f64) -> Result<WeibullFit> {
    if s.len() != q3.len() {
        bail!("fit_weibull_q3: {} sizes for {} Q3 values", s.len(), q3.len());
    }
    let pts: Vec<(f64, f64)> = s.iter().zip(q3).filter(|&(&s, _)| s >= s_min).map(|(&s, &q)| (s, q)).collect();
    if pts.iter().any(|&(s, q)| !(s > 0.0 && s.is_finite() && q.is_finite())) {
        bail!("fit_weibull_q3: sizes must be finite and > 0, Q3 finite");
    }
    // Linearised start.
    let lin: Vec<(f64, f64)> =
        pts.iter().filter(|&&(_, q)| q > 0.0 && q < 1.0).map(|&(s, q)| (s.ln(), (-(1.0 - q).ln()).ln())).collect();
    if lin.len() < 2 {
        bail!("fit_weibull_q3: fewer than 2 points with 0 < Q3 < 1 and s ≥ {s_min}");
    }
    let nl = lin.len() as f64;
    let (mx, my) = (lin.iter().map(|p| p.0).sum::<f64>() / nl, lin.iter().map(|p| p.1).sum::<f64>() / nl);
    let sxx: f64 = lin.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = lin.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    // Both are finite here (finite inputs), so plain comparisons suffice.
    if sxx <= 0.0 || sxy <= 0.0 {
        bail!("fit_weibull_q3: Q3 does not increase with s over the fitted points");
    }
    let k0 = sxy / sxx;
    let sc0 = (mx - my / k0).exp();
    // LM in (ln s_c, ln k) keeps both positive.
    let n = pts.len();
    let res = lm::minimize(
        n,
        &[sc0.ln(), k0.ln()],
        &[true, true],
        |x, r, j| {
            let (sc, k) = (x[0].exp(), x[1].exp());
            for (i, &(s, q)) in pts.iter().enumerate() {
                let z = (s / sc).powf(k);
                let e = (-z).exp();
                r[i] = 1.0 - e - q;
                // ∂Q/∂ln s_c = −k z e; ∂Q/∂ln k = z ln(z) e.
                j[(i, 0)] = -k * z * e;
                j[(i, 1)] = if z > 0.0 { z * z.ln() * e } else { 0.0 };
            }
            true
        },
        |x| x.iter().all(|v| v.is_finite()),
        500,
    )?;
    let (sc, k) = (res.x[0].exp(), res.x[1].exp());
    let var = res.chi2 / (n - 2) as f64;
    Ok(WeibullFit {
        s_c: sc,
        k_s: k,
        sigma_s_c: sc * (var * res.covariance[(0, 0)]).sqrt(),
        sigma_k_s: k * (var * res.covariance[(1, 1)]).sqrt(),
        rms_residual: var.sqrt(),
        n_points: n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn bins_edges_and_index() {
        // m_min = 1e-3, 2 per decade → edges 1e-3, 10^-2.5, 1e-2, ..., 1 (6 bins), exact to
        // round-off of powf (1e-14 relative).
        let b = LogBins::new(1e-3, 1.0, 2).unwrap();
        assert_eq!(b.n_bins(), 6);
        assert!((b.edges[6] - 1.0).abs() < 1e-14);
        assert!((b.centre(0) - 10f64.powf(-2.75)).abs() < 1e-14 * 1e-2);
        assert_eq!(b.index(1e-3), Some(0));
        assert_eq!(b.index(1e-3 * (1.0 - 1e-12)), Some(0));
        assert_eq!(b.index(0.005), Some(1)); // 10^-2.30 in [10^-2.5, 10^-2)
        assert_eq!(b.index(1.0), Some(5));
        assert_eq!(b.index(9e-4), None);
        assert_eq!(b.index(1.1), None);
        // Particle masses 1, 1, 2 kg → m_min = 1/4.
        let b = LogBins::from_particle_masses(&[1.0, 2.0, 1.0], 10).unwrap();
        assert_eq!(b.edges[0], 0.25);
        assert!(LogBins::new(0.0, 1.0, 10).is_err());
        assert!(LogBins::new(1e-3, 1.0, 0).is_err());
        assert!(LogBins::from_particle_masses(&[1.0, -1.0], 10).is_err());
    }

    /// Inverse-CDF sample of p(m) ∝ m^{−τ} on [a, b].
    fn power_law(rng: &mut ChaCha8Rng, tau: f64, a: f64, b: f64) -> f64 {
        let (ea, eb) = (a.powf(1.0 - tau), b.powf(1.0 - tau));
        (ea + rng.random::<f64>() * (eb - ea)).powf(1.0 / (1.0 - tau))
    }

    #[test]
    fn log_binning_recovers_a_power_law_density() {
        // 40 realizations × 5000 fragments from p(m) ∝ m^{−1.9} on [1e-4, 1]. The expected count
        // in bin k is exactly μ_k = 5000·40·(P(hi) − P(lo)) with the CDF P; F must equal
        // μ_k/(40 Δm_k) up to Poisson noise. Criterion: every bin with μ_k ≥ 10 has
        // |N_k − μ_k| ≤ 4√μ_k (a 4σ band: the chance that any of ~40 bins fails by noise alone
        // is ~3e-3, and the seed is fixed). A wrong Δm, normaliser or bin index shifts whole
        // decades by factors ≥ 10^{0.1}, i.e. tens of σ in the populated bins.
        let (tau, a, n_per, n_real): (f64, f64, usize, usize) = (1.9, 1e-4, 5000, 40);
        let cdf = |m: f64| {
            let m = m.min(1.0);
            (a.powf(1.0 - tau) - m.powf(1.0 - tau)) / (a.powf(1.0 - tau) - 1.0)
        };
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut h = MassHistogram::new(LogBins::new(a, 1.0, 5).unwrap());
        let mut sample = vec![0.0; n_per];
        for _ in 0..n_real {
            sample.iter_mut().for_each(|m| *m = power_law(&mut rng, tau, a, 1.0));
            h.add_realization(&sample).unwrap();
        }
        assert_eq!(h.counts.iter().sum::<u64>(), (n_per * n_real) as u64);
        let d = h.density(Normalisation::PerRealization).unwrap();
        assert_eq!(d.normaliser, n_real as f64);
        let mut checked = 0;
        for k in 0..d.counts.len() {
            let mu = (n_per * n_real) as f64 * (cdf(d.m_hi[k]) - cdf(d.m_lo[k]));
            if mu >= 10.0 {
                checked += 1;
                assert!((d.counts[k] - mu).abs() <= 4.0 * mu.sqrt(), "bin {k}: N = {}, μ = {mu}", d.counts[k]);
                let f_exp = mu / (n_real as f64 * (d.m_hi[k] - d.m_lo[k]));
                assert!((d.density[k] - f_exp).abs() <= 4.0 * d.sigma[k].max(1e-300) + 1e-12);
            }
        }
        assert!(checked >= 15, "only {checked} bins tested");
        // Per-fragment normalisation integrates to 1 (exactly, up to summation round-off).
        let p = h.density(Normalisation::PerFragment).unwrap();
        let integral: f64 = (0..p.counts.len()).map(|k| p.density[k] * (p.m_hi[k] - p.m_lo[k])).sum();
        assert!((integral - 1.0).abs() < 1e-12);
    }

    fn truth() -> AstromParams {
        // β = 0.99 as in the seed's 145 m/s fit; A set below from the sample size.
        AstromParams { amplitude: 1.0, beta: 0.99, tau: 5.0 / 3.0, m0: 0.02, m1: 0.08 }
    }

    /// ∫_a^b F dm by composite Simpson in ln m (4000 panels: error ≪ 1e-8 relative).
    fn integral(p: &AstromParams, a: f64, b: f64) -> f64 {
        let n = 4000;
        let (u0, u1) = (a.ln(), b.ln());
        let h = (u1 - u0) / n as f64;
        let f = |u: f64| p.density(u.exp()) * u.exp();
        let mut s = f(u0) + f(u1);
        for i in 1..n {
            s += f(u0 + i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        s * h / 3.0
    }

    #[test]
    fn astrom_fit_is_exact_on_noise_free_counts() {
        // Counts set to the exact expected values (Simpson, independent of the fit's
        // Gauss–Legendre): the fit must return the truth to quadrature accuracy (1e-6 relative)
        // from a start off by factors of 2 in every parameter.
        let bins = LogBins::new(5e-5, 1.0, 8).unwrap();
        let mut p = truth();
        p.amplitude = 300.0;
        let n = bins.n_bins();
        let counts: Vec<f64> = (0..n).map(|k| 10.0 * integral(&p, bins.edges[k], bins.edges[k + 1])).collect();
        let d = MassDensity {
            m_lo: bins.edges[..n].to_vec(),
            m_hi: bins.edges[1..].to_vec(),
            m_centre: (0..n).map(|k| bins.centre(k)).collect(),
            density: vec![0.0; n],
            sigma: vec![0.0; n],
            counts,
            normaliser: 10.0,
            normalisation: Normalisation::PerRealization,
            n_realizations: 10,
        };
        let start = AstromParams { amplitude: 600.0, beta: 0.9, tau: 1.4, m0: 0.04, m1: 0.04 };
        let f = fit_astrom(&d, &start, None, &AstromFitOptions::default()).unwrap();
        let q = f.params;
        for (got, want) in [(q.amplitude, p.amplitude), (q.beta, p.beta), (q.tau, p.tau), (q.m0, p.m0), (q.m1, p.m1)] {
            assert!((got - want).abs() < 1e-6 * want, "{q:?}");
        }
        assert!(f.chi2 < 1e-8);
    }

    #[test]
    fn astrom_fit_of_an_unbroken_sphere_is_refused() {
        // One fragment of mass 1 (an unbroken sphere): a single populated bin cannot determine
        // four or five parameters, so both fits must fail with the reason, not return numbers.
        let mut h = MassHistogram::new(LogBins::new(1e-4, 1.0, 10).unwrap());
        h.add_realization(&[1.0]).unwrap();
        let d = h.density(Normalisation::PerRealization).unwrap();
        for fix in [Some(5.0 / 3.0), None] {
            let e = fit_astrom(&d, &truth(), fix, &AstromFitOptions::default()).unwrap_err();
            assert!(e.to_string().contains("too few fragments"), "{e}");
        }
    }

    #[test]
    fn astrom_fit_recovers_parameters_from_sampled_fragments() {
        // 50 realizations × 4000 fragments sampled from the Åström density on [m_min, 1]
        // (m_min = 1/22013, one particle of the paper specimen) as a mixture: the power-law
        // part by inverse CDF of m^{−τ} plus rejection with exp(−m/m̄0), the exponential part by
        // inverse CDF of the truncated exponential, chosen with the exact mixture weights.
        // Criterion: every parameter within 4σ of the truth (σ from the fit), and χ² within
        // 5√(2ν) of ν, for both the τ-fixed and τ-free fits. A wrong Jacobian or weight would
        // bias the estimates by many σ or inflate χ² (the noise-free test checks exactness).
        let m_min = 1.0 / 22013.0;
        let mut p = truth();
        let w_pow = (1.0 - p.beta) * integral(&AstromParams { beta: 0.0, ..p }, m_min, 1.0);
        let w_exp = p.beta * p.m1 * ((-m_min / p.m1).exp() - (-1.0 / p.m1).exp());
        let (n_real, n_per) = (50usize, 4000usize);
        p.amplitude = n_per as f64 / (w_pow + w_exp); // ∫F dm = fragments per realization
        let mut rng = ChaCha8Rng::seed_from_u64(2026);
        let mut h = MassHistogram::new(LogBins::new(m_min, 1.0, 10).unwrap());
        let mut sample = Vec::with_capacity(n_per);
        let (e0, e1) = ((-m_min / p.m1).exp(), (-1.0 / p.m1).exp());
        for _ in 0..n_real {
            sample.clear();
            while sample.len() < n_per {
                if rng.random::<f64>() * (w_pow + w_exp) < w_pow {
                    let m = power_law(&mut rng, p.tau, m_min, 1.0);
                    if rng.random::<f64>() < (-m / p.m0).exp() {
                        sample.push(m);
                    }
                } else {
                    sample.push(-p.m1 * (e0 - rng.random::<f64>() * (e0 - e1)).ln());
                }
            }
            h.add_realization(&sample).unwrap();
        }
        let d = h.density(Normalisation::PerRealization).unwrap();
        let start = AstromParams { amplitude: 2.0 * p.amplitude, beta: 0.9, tau: 1.5, m0: 0.01, m1: 0.15 };
        let (fixed, free) = fit_astrom_fixed_and_free(&d, &start, &AstromFitOptions::default());
        let (fixed, free) = (fixed.unwrap(), free.unwrap());
        for f in [&fixed, &free] {
            let (q, s) = (f.params, f.sigma);
            for (name, got, sd, want) in [
                ("A", q.amplitude, s.amplitude, p.amplitude),
                ("beta", q.beta, s.beta, p.beta),
                ("m0", q.m0, s.m0, p.m0),
                ("m1", q.m1, s.m1, p.m1),
                ("tau", q.tau, s.tau, p.tau),
            ] {
                if name == "tau" && f.tau_fixed {
                    assert_eq!(got, 5.0 / 3.0);
                    continue;
                }
                assert!(sd > 0.0 && sd < 0.5 * want, "{name}: σ = {sd}");
                assert!(
                    (got - want).abs() < 4.0 * sd,
                    "{name} = {got} ± {sd}, truth {want} (tau fixed: {})",
                    f.tau_fixed
                );
            }
            let nu = f.dof as f64;
            assert!((f.chi2 - nu).abs() < 5.0 * (2.0 * nu).sqrt(), "χ² {} ν {nu}", f.chi2);
        }
        assert!(!free.tau_fixed && fixed.tau_fixed && free.sigma.tau > 0.0);
    }

    #[test]
    fn astrom_fit_of_particle_masses_needs_the_discrete_bins_left_out() {
        // A DEM fragment is a whole number of particles, each of one of the two masses of the
        // bi-disperse packing (1 and 0.95³ = 0.857 in units of the larger, model.md §1). Sample
        // the Åström density (τ = 5/3, β = 0.5, 20 realizations × 3000 fragments, m in units of
        // the total mass of 22013 particles), round each to n ≥ 1 particles, and give the
        // fragment the mass of n particles drawn at random. For a few particles the masses are
        // discrete clusters and the 10-per-decade bins narrower than a particle, so some bins
        // can hold no mass at all: fitted from the first bin, no smooth F(m) follows them (this
        // is what made the fits of the quick sweeps fail, or end with χ²/ν ≫ 1). Above ~10
        // particles a bin is ≥ 2.6 particles wide and the spread of the n-particle masses
        // (0.14 n) closes the gaps, so the default cut (`astrom_fit_min_particles` = 10) fits a
        // continuous density. Criteria: τ within the fit's 4σ plus 0.03 (the residual
        // rounding, ≤ half a particle at each edge of a bin ≥ 2.6 wide), χ²/ν < 2.
        let m_p = 1.0 / 22013.0;
        let small = 0.95f64.powi(3);
        let mut p = AstromParams { amplitude: 1.0, beta: 0.99, tau: 5.0 / 3.0, m0: 0.02, m1: 0.08 };
        let w_pow = (1.0 - p.beta) * integral(&AstromParams { beta: 0.0, ..p }, m_p, 1.0);
        let w_exp = p.beta * p.m1 * ((-m_p / p.m1).exp() - (-1.0 / p.m1).exp());
        let (n_real, n_per) = (20usize, 3000usize);
        p.amplitude = n_per as f64 / (w_pow + w_exp);
        let (e0, e1) = ((-m_p / p.m1).exp(), (-1.0 / p.m1).exp());
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let m_min = small * m_p;
        let mut h = MassHistogram::new(LogBins::new(m_min, 1.0, 10).unwrap());
        let mut sample = Vec::with_capacity(n_per);
        for _ in 0..n_real {
            sample.clear();
            while sample.len() < n_per {
                let m = if rng.random::<f64>() * (w_pow + w_exp) < w_pow {
                    let m = power_law(&mut rng, p.tau, m_p, 1.0);
                    if rng.random::<f64>() >= (-m / p.m0).exp() {
                        continue;
                    }
                    m
                } else {
                    -p.m1 * (e0 - rng.random::<f64>() * (e0 - e1)).ln()
                };
                let n = (m / m_p).round().max(1.0) as usize;
                let mass: f64 = (0..n).map(|_| if rng.random::<bool>() { 1.0 } else { small }).sum();
                sample.push(mass * m_p);
            }
            h.add_realization(&sample).unwrap();
        }
        let d = h.density(Normalisation::PerRealization).unwrap();
        let start = AstromParams { amplitude: p.amplitude, beta: 0.9, tau: 1.5, m0: 0.01, m1: 0.15 };
        let first_bin = fit_astrom(&d, &start, None, &AstromFitOptions::default());
        if let Ok(g) = &first_bin {
            assert!(g.chi2 / g.dof as f64 > 2.0, "the first-bin fit should not describe the data: {g:?}");
        }
        let cut = AstromFitOptions { m_lo: 10.0 * m_min, ..Default::default() };
        let f = fit_astrom(&d, &start, None, &cut).unwrap();
        let chi2_per_dof = f.chi2 / f.dof as f64;
        assert!((f.params.tau - p.tau).abs() < 4.0 * f.sigma.tau + 0.03, "τ = {} ± {}", f.params.tau, f.sigma.tau);
        assert!(chi2_per_dof < 2.0, "χ²/ν = {chi2_per_dof}: {f:?}");
    }

    #[test]
    fn q3_by_hand_and_weibull_recovery() {
        // Masses 0.5, 0.3, 0.2: sorted 0.2, 0.3, 0.5 → Q3 = 0.2, 0.5, 1.0; mid 0.1, 0.35, 0.75.
        let c = q3_distribution(&[0.5, 0.2, 0.3]).unwrap();
        assert!((c.s[0] - 0.2f64.cbrt()).abs() < 1e-15);
        for (got, want) in c.q3.iter().zip([0.2, 0.5, 1.0]) {
            assert!((got - want).abs() < 1e-15);
        }
        for (got, want) in c.q3_mid.iter().zip([0.1, 0.35, 0.75]) {
            assert!((got - want).abs() < 1e-15);
        }
        assert!(q3_distribution(&[]).is_err() && q3_distribution(&[0.1, 0.0]).is_err());

        // Exact Weibull points with C08's s_c = 0.75, k_s = 5.8 (model.md §9) and s ≥ 0.3: the
        // fit is exact to LM tolerance (1e-8). Then seeded Gaussian noise of 0.005: recovery
        // within 4σ of the reported (residual-scaled) uncertainty.
        let s: Vec<f64> = (0..60).map(|i| 0.3 + 0.012 * i as f64).collect();
        let q = |s: f64| 1.0 - (-(s / 0.75f64).powf(5.8)).exp();
        let exact: Vec<f64> = s.iter().map(|&s| q(s)).collect();
        let f = fit_weibull_q3(&s, &exact, 0.3).unwrap();
        assert!((f.s_c - 0.75).abs() < 1e-8 && (f.k_s - 5.8).abs() < 1e-8, "{f:?}");
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let noisy: Vec<f64> = exact
            .iter()
            .map(|&v| {
                // Box–Muller normal deviate.
                let (u1, u2): (f64, f64) = (1.0 - rng.random::<f64>(), rng.random());
                v + 0.005 * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
            })
            .collect();
        let f = fit_weibull_q3(&s, &noisy, 0.3).unwrap();
        assert!((f.s_c - 0.75).abs() < 4.0 * f.sigma_s_c, "{f:?}");
        assert!((f.k_s - 5.8).abs() < 4.0 * f.sigma_k_s, "{f:?}");
        // The rms misfit estimates the noise level (60 points: within 30 %).
        assert!((f.rms_residual - 0.005).abs() < 0.3 * 0.005, "{f:?}");
        assert!(fit_weibull_q3(&s, &exact[..3], 0.3).is_err());
    }
}
