//! `sonofrag fidelity RUN [RUN ...]`: does a run break the ball the way the papers describe
//! (meridional cracks through the ball, little debris) or crush it from the contact up? The
//! numbers are the fidelity columns of each run's `RUN/tables/analysis_summary.parquet`
//! (`analysis::stages::summary`, `schemas/analysis_tables.json`): the broken-beam fraction, the
//! single-particle mass fraction, M_max, N_f and, per height band of the initial specimen (band 1
//! next to the plate), the broken fraction of the band's beams and the band's share of all breaks.
//!
//! Printed per run and, with several runs, as mean ± sample standard deviation (n − 1) over the
//! runs where the value is defined (`sweep::aggregate::stats`, as a sweep's `points.parquet`).
//! `--json FILE` writes the same numbers as fractions, keyed by the column names.

use std::path::{Path, PathBuf};

use serde_json::{Map, Value, json};

use crate::analysis::damage::HEIGHT_BANDS;

/// How a metric is printed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shown {
    /// A fraction, printed in percent with two decimals.
    Percent,
    /// A fraction, printed as is with four decimals.
    Fraction,
    /// A count (whole per run; the mean with two decimals).
    Count,
    /// A length in m, printed in mm with three decimals.
    Millimetres,
}

/// One reported number: its `analysis_summary` column, its label, how it is printed.
pub type Metric = (&'static str, &'static str, Shown);

/// The reported numbers, in print order.
pub const METRICS: [Metric; 5 + 2 * HEIGHT_BANDS] = [
    ("broken_beam_fraction", "broken beams [%]", Shown::Percent),
    ("single_particle_mass_fraction", "single-particle mass [%]", Shown::Percent),
    ("m_max", "M_max", Shown::Fraction),
    ("fragments", "N_f", Shown::Count),
    ("broken_beam_fraction_band1", "band 1 (plate) broken [%]", Shown::Percent),
    ("broken_beam_fraction_band2", "band 2 broken [%]", Shown::Percent),
    ("broken_beam_fraction_band3", "band 3 broken [%]", Shown::Percent),
    ("broken_beam_fraction_band4", "band 4 (top) broken [%]", Shown::Percent),
    ("break_share_band1", "band 1 (plate) share of breaks [%]", Shown::Percent),
    ("break_share_band2", "band 2 share of breaks [%]", Shown::Percent),
    ("break_share_band3", "band 3 share of breaks [%]", Shown::Percent),
    ("break_share_band4", "band 4 (top) share of breaks [%]", Shown::Percent),
    ("band_height_m", "band height [mm]", Shown::Millimetres),
];

/// The fidelity numbers of one run.
#[derive(Clone, Debug, PartialEq)]
pub struct RunFidelity {
    /// The run folder as given.
    pub run: PathBuf,
    /// The [`METRICS`] in their order (NaN where undefined).
    pub values: Vec<f64>,
}

/// The numbers of several runs, and their statistics.
#[derive(Clone, Debug, PartialEq)]
pub struct FidelityReport {
    pub runs: Vec<RunFidelity>,
    /// Mean and sample standard deviation of each metric over the runs where it is finite (NaN
    /// where no run has it; the standard deviation also NaN with fewer than two).
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
}

/// The table a run folder holds the numbers in.
pub fn summary_path(run: &Path) -> PathBuf {
    crate::run::tables_dir(run).join("analysis_summary.parquet")
}

/// Reads the fidelity numbers of one run folder (what `sonofrag impact --out RUN` wrote). Every
/// error names the folder or the file.
pub fn read_run(run: &Path) -> Result<RunFidelity, String> {
    if !run.is_dir() {
        let what = if run.exists() { "is not a folder" } else { "no such folder" };
        return Err(format!(
            "fidelity: {}: {what} (expected a run folder, the --out of sonofrag impact)",
            run.display()
        ));
    }
    let path = summary_path(run);
    if !path.is_file() {
        return Err(format!(
            "fidelity: {}: no such file (was the run made with the analysis, i.e. without --no-analysis?)",
            path.display()
        ));
    }
    let table = crate::report::data::read_table(&path).map_err(|e| format!("fidelity: {e}"))?;
    if table.rows != 1 {
        return Err(format!("fidelity: {}: {} rows, expected the one row of a run", path.display(), table.rows));
    }
    let values = METRICS
        .iter()
        .map(|(name, _, _)| {
            table.num(name).map(|v| v[0]).ok_or_else(|| {
                format!(
                    "fidelity: {}: no numeric column {name} (written by an older sonofrag? `sonofrag replay {}` \
                     writes the tables afresh)",
                    path.display(),
                    run.join("run.mcap").display()
                )
            })
        })
        .collect::<Result<Vec<f64>, String>>()?;
    Ok(RunFidelity { run: run.to_path_buf(), values })
}

/// Reads every run and computes the statistics.
pub fn fidelity(runs: &[PathBuf]) -> Result<FidelityReport, String> {
    if runs.is_empty() {
        return Err("fidelity: no run folder given; expected at least one RUN".into());
    }
    let runs = runs.iter().map(|r| read_run(r)).collect::<Result<Vec<_>, String>>()?;
    let (mut mean, mut std) = (Vec::new(), Vec::new());
    for m in 0..METRICS.len() {
        let column: Vec<f64> = runs.iter().map(|r| r.values[m]).collect();
        let (mu, sigma, _) = crate::sweep::aggregate::stats(&column);
        mean.push(mu);
        std.push(sigma);
    }
    Ok(FidelityReport { runs, mean, std })
}

/// One value as printed: "n/a" for NaN.
fn show(v: f64, how: Shown, whole: bool) -> String {
    if !v.is_finite() {
        return "n/a".into();
    }
    let v = v + 0.0; // −0 prints as 0
    match how {
        Shown::Percent => format!("{:.2}", 100.0 * v),
        Shown::Fraction => format!("{v:.4}"),
        Shown::Count if whole => format!("{v:.0}"),
        Shown::Count => format!("{v:.2}"),
        Shown::Millimetres => format!("{:.3}", 1e3 * v),
    }
}

impl FidelityReport {
    /// The aligned plain-text table: a legend of the runs, then one row per metric with a column
    /// per run and, with several runs, "mean ± std".
    pub fn table(&self) -> String {
        let several = self.runs.len() > 1;
        let mut header = vec!["quantity".to_string()];
        header.extend((1..=self.runs.len()).map(|k| format!("run {k}")));
        if several {
            header.push("mean ± std".into());
        }
        let mut rows = vec![header];
        for (m, &(_, label, how)) in METRICS.iter().enumerate() {
            let mut row = vec![label.to_string()];
            row.extend(self.runs.iter().map(|r| show(r.values[m], how, true)));
            if several {
                row.push(format!("{} ± {}", show(self.mean[m], how, false), show(self.std[m], how, false)));
            }
            rows.push(row);
        }
        let widths: Vec<usize> =
            (0..rows[0].len()).map(|c| rows.iter().map(|r| r[c].chars().count()).max().unwrap_or(0)).collect();
        let mut out = String::new();
        for (k, r) in self.runs.iter().enumerate() {
            out.push_str(&format!("run {}: {}\n", k + 1, r.run.display()));
        }
        out.push('\n');
        for row in &rows {
            let mut line = format!("{:<w$}", row[0], w = widths[0]);
            for (cell, &w) in row.iter().zip(&widths).skip(1) {
                line.push_str(&format!("  {}{cell}", " ".repeat(w - cell.chars().count())));
            }
            out.push_str(line.trim_end());
            out.push('\n');
        }
        out.push_str(&format!(
            "\nbands: {HEIGHT_BANDS} equal slices of the initial height (lowest sphere bottom to highest sphere top), \
             band 1 next to the plate; a beam belongs to the band of its initial midpoint.\n"
        ));
        out.push_str("n/a: undefined (no beam in the band, or no beam broke)");
        if several {
            out.push_str("; mean ± sample standard deviation over the runs where defined");
        }
        out.push('\n');
        out
    }

    /// The same numbers as JSON: fractions (unit 1) and band_height_m in m, keyed by the
    /// `analysis_summary` column names; `null` where undefined. `mean` and `std` only with
    /// several runs.
    pub fn to_json(&self) -> Value {
        let object = |values: &[f64]| -> Value {
            let mut o = Map::new();
            for (&(name, _, _), &v) in METRICS.iter().zip(values) {
                o.insert(name.into(), json!(v));
            }
            Value::Object(o)
        };
        let runs: Vec<Value> = self
            .runs
            .iter()
            .map(|r| {
                let mut o = object(&r.values);
                o.as_object_mut().expect("an object").insert("run".into(), Value::String(r.run.display().to_string()));
                o
            })
            .collect();
        let mut doc = json!({
            "$comment": "sonofrag fidelity: the fidelity columns of each run's tables/analysis_summary.parquet (schemas/analysis_tables.json); fractions (1), band_height_m in m, null where undefined; mean and std (sample, n - 1) over the runs where defined",
            "runs": runs,
        });
        if self.runs.len() > 1 {
            doc["mean"] = object(&self.mean);
            doc["std"] = object(&self.std);
        }
        doc
    }
}

/// The command: reads the runs, writes `json` if given, and returns the table to print.
pub fn command(runs: &[PathBuf], json: Option<&Path>) -> Result<String, String> {
    let report = fidelity(runs)?;
    if let Some(path) = json {
        let text = serde_json::to_string_pretty(&report.to_json()).expect("JSON serialises") + "\n";
        std::fs::write(path, text).map_err(|e| format!("fidelity: --json {}: {e}", path.display()))?;
    }
    Ok(report.table())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(values: &[[f64; 2]]) -> FidelityReport {
        let runs: Vec<RunFidelity> = (0..2)
            .map(|k| RunFidelity { run: format!("out/r{k}").into(), values: values.iter().map(|v| v[k]).collect() })
            .collect();
        let (mut mean, mut std) = (Vec::new(), Vec::new());
        for v in values {
            let (m, s, _) = crate::sweep::aggregate::stats(v);
            mean.push(m);
            std.push(s);
        }
        FidelityReport { runs, mean, std }
    }

    /// Percent, counts, n/a and mean ± std as printed; columns right-aligned.
    #[test]
    fn the_table_prints_percent_and_statistics() {
        let mut v = vec![[0.5, 0.25]; METRICS.len()];
        v[3] = [5.0, 2.0]; // N_f
        v[8] = [f64::NAN, f64::NAN]; // no break in either run
        v[9] = [0.1, f64::NAN]; // defined in one run
        let t = report(&v).table();
        let tail = |label: &str| -> Vec<String> {
            let l = t.lines().find(|l| l.starts_with(label)).unwrap_or_else(|| panic!("{label}\n{t}"));
            l[label.len()..].split_whitespace().map(String::from).collect()
        };
        // (0.5 + 0.25)/2 = 0.375; std = |0.5 − 0.25|/√2 = 0.1768.
        assert_eq!(tail("broken beams [%]"), ["50.00", "25.00", "37.50", "±", "17.68"], "{t}");
        assert_eq!(tail("N_f"), ["5", "2", "3.50", "±", "2.12"], "{t}");
        assert_eq!(tail("M_max"), ["0.5000", "0.2500", "0.3750", "±", "0.1768"], "{t}");
        assert_eq!(tail("band height [mm]"), ["500.000", "250.000", "375.000", "±", "176.777"], "{t}");
        assert_eq!(tail("band 1 (plate) share of breaks [%]"), ["n/a", "n/a", "n/a", "±", "n/a"], "{t}");
        assert_eq!(tail("band 2 share of breaks [%]"), ["10.00", "n/a", "10.00", "±", "n/a"], "{t}");
        // Right-aligned columns: every line of the table (header and rows) has the same length.
        let body: Vec<&str> = t.lines().skip(3).take(1 + METRICS.len()).collect();
        assert!(
            body[0].starts_with("quantity") && body.iter().all(|l| l.chars().count() == body[0].chars().count()),
            "{t}"
        );
        assert!(t.starts_with("run 1: out/r0\nrun 2: out/r1\n"), "{t}");
        let j = report(&v).to_json();
        assert_eq!(j["runs"][1]["fragments"], json!(2.0));
        assert_eq!(j["mean"]["broken_beam_fraction"], json!(0.375));
        assert!(j["std"]["break_share_band2"].is_null());
    }
}
