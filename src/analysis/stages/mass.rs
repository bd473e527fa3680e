//! The mass-distribution stage: at the end of a run, the log-binned F(m) of its fragments
//! (`mass_distribution`, bin edges and normalisation in the table metadata), the Åström fit of
//! seed Eq. 1 with τ fixed at 5/3 and free (`astrom_fit`), Q3(s) (`q3`) and its Weibull fit
//! (`q3_weibull_fit`); model.md §8.
//!
//! The same tables for several realizations of a parameter set come from
//! [`accumulate_fragment_tables`] (reads the runs' `fragments.parquet`) and
//! [`write_mass_tables`], which the stage itself uses for one run.

use std::path::{Path, PathBuf};

use arrow::array::{Array, Float64Array};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

use super::{AnalysisOptions, MassEnd, Pen, TrackedFragments, close};
use crate::analysis::error::{AnalysisError, Result, bail};
use crate::analysis::mass_distribution::{
    AstromFit, AstromFitOptions, AstromParams, LogBins, MassDensity, MassHistogram, fit_astrom_fixed_and_free,
    fit_weibull_q3, q3_distribution,
};
use crate::analysis::tables::{self, meta};
use crate::bus::Message;
use crate::record::parquet::{Cell, Table};

/// How this stage names itself in its errors.
const WHO: &str = "mass stage";

pub struct MassStage {
    dir: PathBuf,
    options: AnalysisOptions,
    fragments: TrackedFragments,
    pen: Option<Pen>,
}

impl MassStage {
    pub fn new(dir: &Path, options: &AnalysisOptions, pen: Option<Pen>) -> Result<Self> {
        options.validate()?;
        std::fs::create_dir_all(dir).map_err(|e| AnalysisError(format!("{}: {e}", dir.display())))?;
        Ok(Self { dir: dir.to_path_buf(), options: options.clone(), fragments: TrackedFragments::default(), pen })
    }

    fn handle(&mut self, msg: &Message) -> Result<()> {
        self.fragments.handle(msg, WHO)
    }

    fn close(mut self) -> Result<Vec<PathBuf>> {
        let (topo, tracker) = self.fragments.get(WHO, "the end of the run")?;
        let run = RunFragments {
            masses_kg: tracker.masses_kg().to_vec(),
            particle_mass_min_kg: topo.mass_kg.iter().copied().fold(f64::INFINITY, f64::min),
            total_mass_kg: topo.mass_kg.iter().sum(),
        };
        let (hist, normalised) = accumulate_fragment_masses(&[run], self.options.mass_bins_per_decade)?;
        let (files, end) = write_mass_tables(&self.dir, &hist, &normalised, &self.options)?;
        if let Some(pen) = self.pen.take() {
            pen.put_mass(end);
        }
        Ok(files)
    }
}

super::impl_stage!(MassStage, "analysis-mass");

/// The fragment masses of one realization.
#[derive(Clone, Debug, PartialEq)]
pub struct RunFragments {
    pub masses_kg: Vec<f64>,
    /// Smallest particle mass of the specimen \[kg] (fixes the first bin edge).
    pub particle_mass_min_kg: f64,
    /// Specimen mass \[kg], the normaliser m = M/M_tot.
    pub total_mass_kg: f64,
}

/// Reads a run's `fragments.parquet` (or `fragments_touching.parquet`): the `mass_kg` column and
/// the total and smallest particle mass from its metadata.
pub fn read_fragment_table(path: &Path) -> Result<RunFragments> {
    let err = |e: &dyn std::fmt::Display| AnalysisError(format!("read_fragment_table {}: {e}", path.display()));
    let file = std::fs::File::open(path).map_err(|e| err(&e))?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| err(&e))?;
    let md = builder.schema().metadata().clone();
    let number = |key: &str| -> Result<f64> {
        let v = md.get(key).ok_or_else(|| err(&format!("no {key} in the table metadata")))?;
        v.parse::<f64>().map_err(|e| err(&format!("{key} = {v}: {e}")))
    };
    let total_mass_kg = number(meta::TOTAL_MASS_KG)?;
    let particle_mass_min_kg = number(meta::PARTICLE_MASS_MIN_KG)?;
    let mut masses_kg = Vec::new();
    for batch in builder.build().map_err(|e| err(&e))? {
        let batch = batch.map_err(|e| err(&e))?;
        let col = batch.column_by_name("mass_kg").ok_or_else(|| err(&"no mass_kg column"))?;
        let col = col.as_any().downcast_ref::<Float64Array>().ok_or_else(|| err(&"mass_kg is not float64"))?;
        if col.null_count() > 0 {
            return Err(err(&"mass_kg has nulls"));
        }
        masses_kg.extend_from_slice(col.values());
    }
    Ok(RunFragments { masses_kg, particle_mass_min_kg, total_mass_kg })
}

/// F(m) counts over several realizations, binned alike from the smallest one-particle mass
/// fraction of any run up to 1, plus every normalised mass (concatenated, for Q3). Each run is
/// normalised by its own total mass.
pub fn accumulate_fragment_masses(runs: &[RunFragments], per_decade: usize) -> Result<(MassHistogram, Vec<f64>)> {
    if runs.is_empty() {
        bail!("accumulate_fragment_masses: no runs");
    }
    let mut m_min = f64::INFINITY;
    for (k, r) in runs.iter().enumerate() {
        if !(r.total_mass_kg.is_finite() && r.particle_mass_min_kg > 0.0 && r.total_mass_kg > r.particle_mass_min_kg) {
            bail!(
                "accumulate_fragment_masses: run {k}: need 0 < particle_mass_min_kg ({}) < total_mass_kg ({})",
                r.particle_mass_min_kg,
                r.total_mass_kg
            );
        }
        m_min = m_min.min(r.particle_mass_min_kg / r.total_mass_kg);
    }
    let mut hist = MassHistogram::new(LogBins::new(m_min, 1.0, per_decade)?);
    let mut all = Vec::new();
    for (k, r) in runs.iter().enumerate() {
        if r.masses_kg.is_empty() {
            bail!("accumulate_fragment_masses: run {k} has no fragments");
        }
        let start = all.len();
        all.extend(r.masses_kg.iter().map(|m| m / r.total_mass_kg));
        hist.add_realization(&all[start..])?;
    }
    Ok((hist, all))
}

/// [`accumulate_fragment_masses`] over fragment tables on disk (one per realization).
pub fn accumulate_fragment_tables(paths: &[PathBuf], per_decade: usize) -> Result<(MassHistogram, Vec<f64>)> {
    let runs = paths.iter().map(|p| read_fragment_table(p)).collect::<Result<Vec<_>>>()?;
    accumulate_fragment_masses(&runs, per_decade)
}

/// Writes `mass_distribution`, `astrom_fit`, `q3` and `q3_weibull_fit` into `dir` from an
/// accumulated histogram and the normalised masses of the same realizations. A fit that fails
/// (too few fragments, no convergence) is written with its reason and NaN values; it does not
/// fail the stage.
pub fn write_mass_tables(
    dir: &Path,
    hist: &MassHistogram,
    normalised_masses: &[f64],
    options: &AnalysisOptions,
) -> Result<(Vec<PathBuf>, MassEnd)> {
    let density = hist.density(options.mass_normalisation.to_normalisation())?;
    let edges: Vec<String> = hist.bins.edges.iter().map(|e| format!("{e:?}")).collect();
    let extra = vec![
        (meta::BIN_EDGES, format!("[{}]", edges.join(","))),
        (meta::BINS_PER_DECADE, hist.bins.per_decade.to_string()),
        (meta::NORMALISATION, options.mass_normalisation.name().to_string()),
        (meta::NORMALISER, format!("{:?}", density.normaliser)),
        (meta::REALIZATIONS, hist.n_realizations.to_string()),
        (meta::FRAGMENTS_BELOW, hist.n_below.to_string()),
        (meta::FRAGMENTS_ABOVE, hist.n_above.to_string()),
        (meta::OPTIONS, options.to_json()),
    ];
    let mut files = Vec::new();
    let mut t = Table::create_with_metadata(dir, &tables::MASS_DISTRIBUTION, &extra)?;
    for k in 0..density.counts.len() {
        t.push(&[
            Cell::U32(k as u32),
            Cell::F64(density.m_lo[k]),
            Cell::F64(density.m_hi[k]),
            Cell::F64(density.m_centre[k]),
            Cell::F64(density.counts[k]),
            Cell::F64(density.density[k]),
            Cell::F64(density.sigma[k]),
        ])?;
    }
    files.push(close(t)?);

    // Åström fits: τ fixed at 5/3, then free (each recorded with its own status).
    // edges[0] is the smallest one-particle mass fraction (accumulate_fragment_masses).
    let m_lo = options.astrom_fit_m_min.max(options.astrom_fit_min_particles * hist.bins.edges[0]);
    let fit_options = AstromFitOptions { m_lo, m_hi: options.astrom_fit_m_max, ..Default::default() };
    let start = scaled_start(&density, &options.astrom_start_params());
    let (fixed, free) = fit_astrom_fixed_and_free(&density, &start, &fit_options);
    let mut t = Table::create_with_metadata(dir, &tables::ASTROM_FIT, &[(meta::OPTIONS, options.to_json())])?;
    for (name, fit) in [("tau_fixed", &fixed), ("tau_free", &free)] {
        push_fit(&mut t, name, fit)?;
    }
    files.push(close(t)?);

    // Q3 and its Weibull fit.
    let q3 = q3_distribution(normalised_masses)?;
    let mut t = Table::create(dir, &tables::Q3)?;
    for k in 0..q3.s.len() {
        t.push(&[Cell::F64(q3.s[k]), Cell::F64(q3.q3[k]), Cell::F64(q3.q3_mid[k])])?;
    }
    files.push(close(t)?);
    let weibull = fit_weibull_q3(&q3.s, &q3.q3_mid, options.weibull_s_min);
    let mut t = Table::create(dir, &tables::Q3_WEIBULL_FIT)?;
    let (status, v) = match &weibull {
        Ok(w) => ("ok".to_string(), [w.s_c, w.sigma_s_c, w.k_s, w.sigma_k_s, w.rms_residual, w.n_points as f64]),
        Err(e) => (e.to_string(), [f64::NAN; 6]),
    };
    t.push(&[
        Cell::Str(Some(&status)),
        Cell::F64(options.weibull_s_min),
        Cell::F64(v[0]),
        Cell::F64(v[1]),
        Cell::F64(v[2]),
        Cell::F64(v[3]),
        Cell::F64(v[4]),
        Cell::U64(v[5].max(0.0) as u64),
    ])?;
    files.push(close(t)?);

    let nan = AstromParams { amplitude: f64::NAN, beta: f64::NAN, tau: f64::NAN, m0: f64::NAN, m1: f64::NAN };
    let pick = |f: &Result<AstromFit>| f.as_ref().map_or((nan, nan), |f| (f.determined(), f.sigma));
    let ((fp, fs), (gp, gs)) = (pick(&fixed), pick(&free));
    let end = MassEnd {
        fixed: fp,
        fixed_sigma: fs,
        fixed_chi2_per_dof: fixed.as_ref().map_or(f64::NAN, |f| f.chi2 / f.dof as f64),
        free: gp,
        free_sigma: gs,
        weibull_s_c: weibull.as_ref().map_or(f64::NAN, |w| w.s_c),
        weibull_k_s: weibull.as_ref().map_or(f64::NAN, |w| w.k_s),
    };
    Ok((files, end))
}

/// The start with its amplitude set so that S ∫F dm over the bins equals the counts in them.
fn scaled_start(d: &MassDensity, p: &AstromParams) -> AstromParams {
    let shape = AstromParams { amplitude: 1.0, ..*p };
    let integral: f64 = (0..d.counts.len()).map(|k| shape.density(d.m_centre[k]) * (d.m_hi[k] - d.m_lo[k])).sum();
    let counted: f64 = d.counts.iter().sum::<f64>() / d.normaliser;
    let a = counted / integral;
    AstromParams { amplitude: if a.is_finite() && a > 0.0 { a } else { 1.0 }, ..shape }
}

fn push_fit(t: &mut Table, name: &str, fit: &Result<AstromFit>) -> Result<()> {
    let (status, p, s, chi2, dof, used, iter) = match fit {
        Ok(f) => ("ok".to_string(), f.params, f.sigma, f.chi2, f.dof as u64, f.bins_used as u64, f.iterations as u64),
        Err(e) => {
            let nan = AstromParams { amplitude: f64::NAN, beta: f64::NAN, tau: f64::NAN, m0: f64::NAN, m1: f64::NAN };
            (e.to_string(), nan, nan, f64::NAN, 0, 0, 0)
        }
    };
    t.push(&[
        Cell::Str(Some(name)),
        Cell::Str(Some(&status)),
        Cell::F64(p.amplitude),
        Cell::F64(s.amplitude),
        Cell::F64(p.beta),
        Cell::F64(s.beta),
        Cell::F64(p.tau),
        Cell::F64(s.tau),
        Cell::F64(p.m0),
        Cell::F64(s.m0),
        Cell::F64(p.m1),
        Cell::F64(s.m1),
        Cell::F64(chi2),
        Cell::U64(dof),
        Cell::U64(used),
        Cell::U64(iter),
    ])?;
    Ok(())
}
