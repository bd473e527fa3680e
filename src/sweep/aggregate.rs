//! Aggregation of a sweep over the realizations of each point: `OUT/aggregate/points.parquet`
//! (one row per point: the parameter values and mean, standard deviation and standard error of
//! every numeric column of the runs' `analysis_summary`), and per point `OUT/aggregate/<id>/`
//! with F(m), the Åström fits and Q3 over the point's realizations
//! ([`write_mass_tables`](crate::analysis::stages::mass::write_mass_tables)) and the damage map
//! pooled over them ([`pool_damage_maps`]). `schemas/sweep_tables.json` describes the tables
//! ([`schema_document`]).
//!
//! Statistics over the n finished realizations of a point whose value is finite (a NaN, such as
//! `m_second` with a single fragment or a failed fit, is left out): mean, sample standard
//! deviation (n − 1; NaN for n < 2) and standard error std/√n.

use std::path::{Path, PathBuf};

use arrow::array::{Array, Float64Array, UInt64Array};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

use super::{Plan, Result, SweepError, finished_runs};
use crate::analysis::stages::damage::pool_damage_maps;
use crate::analysis::stages::mass::{accumulate_fragment_tables, write_mass_tables};
use crate::analysis::tables::{self, ANALYSIS_SUMMARY};
use crate::record::parquet::{Cell, ColSpec, ColType, Table, TableSpec};

/// The damage map of a point pooled over its realizations.
pub const DAMAGE_MAP_POOLED: TableSpec = TableSpec {
    name: "damage_map_pooled",
    row: "one axisymmetric (r, h) bin of the damage map summed over a point's realizations (model.md §8)",
    columns: &[
        ("r_bin", ColType::U32, "1", "radial bin index, 0 at the impact axis (as damage_map)"),
        ("h_bin", ColType::U32, "1", "height bin index, 0 at the specimen's lowest point (as damage_map)"),
        ("initial_beams", ColType::U64, "1", "beams whose initial midpoint lies in the bin, summed over runs"),
        ("broken_beams", ColType::U64, "1", "of those, broken at the end, summed over runs"),
        ("damage", ColType::F64, "1", "sum of broken / sum of initial; NaN where the bin holds no beam"),
        ("realizations", ColType::U64, "1", "runs pooled"),
    ],
};

/// The fixed leading columns of `points.parquet`; the parameter and statistics columns follow
/// (see [`points_spec`]).
pub const POINTS_FIXED: [ColSpec; 3] = [
    ("point_index", ColType::U64, "index", "index of the point in the grid (the last parameter varies fastest)"),
    ("point_id", ColType::Utf8, "", "the point's folder name under runs/ and aggregate/"),
    ("realizations", ColType::U64, "1", "finished runs aggregated"),
];

/// The numeric columns of `analysis_summary` that `points.parquet` aggregates.
pub fn summary_metrics() -> Vec<&'static ColSpec> {
    ANALYSIS_SUMMARY.columns.iter().filter(|c| matches!(c.1, ColType::F64 | ColType::U64)).collect()
}

/// The SI unit of a scene key, read from its name's suffix.
pub fn unit_of_key(key: &str) -> &'static str {
    const SUFFIXES: [(&str, &str); 9] = [
        ("_m_per_s", "m/s"),
        ("_rad_per_s", "rad/s"),
        ("_kg_per_m3", "kg/m^3"),
        ("_per_s", "1/s"),
        ("_pa", "Pa"),
        ("_rad", "rad"),
        ("_s", "s"),
        ("_m", "m"),
        ("_n", "N"),
    ];
    SUFFIXES.iter().find(|(s, _)| key.ends_with(s)).map_or("1", |(_, u)| u)
}

fn leak(s: String) -> &'static str {
    // A table spec takes static names; a sweep builds one spec per aggregation (a few hundred
    // bytes per call of a command-line tool).
    Box::leak(s.into_boxed_str())
}

/// The spec of `points.parquet` for a plan: the fixed columns, one column per parameter (its
/// dotted key; float64, or utf8 for non-numeric values), then `<metric>_mean`, `<metric>_std`,
/// `<metric>_sem` for every numeric column of `analysis_summary`.
pub fn points_spec(plan: &Plan) -> TableSpec {
    let mut cols: Vec<ColSpec> = POINTS_FIXED.to_vec();
    for p in &plan.file.parameters {
        let numeric = plan.points.iter().all(|pt| {
            pt.values
                .iter()
                .find(|(k, _)| k == &p.key)
                .is_some_and(|(_, v)| v.as_float().or(v.as_integer().map(|i| i as f64)).is_some())
        });
        let ty = if numeric { ColType::F64 } else { ColType::Utf8 };
        cols.push((leak(p.key.clone()), ty, unit_of_key(&p.key), "swept scene parameter"));
    }
    for (name, _, unit, description) in summary_metrics() {
        for (stat, what) in [("mean", "mean"), ("std", "sample standard deviation"), ("sem", "standard error")] {
            cols.push((
                leak(format!("{name}_{stat}")),
                ColType::F64,
                unit,
                leak(format!("{what} over realizations of: {description}")),
            ));
        }
    }
    TableSpec {
        name: "points",
        row: "one sweep point: its parameters and statistics over its realizations",
        columns: Box::leak(cols.into_boxed_slice()),
    }
}

/// Reads the numeric columns of a run's `analysis_summary.parquet` (one row), as f64, in
/// [`summary_metrics`] order.
pub fn read_summary(path: &Path) -> Result<Vec<f64>> {
    let e = |x: &dyn std::fmt::Display| SweepError(format!("{}: {x}", path.display()));
    let file = std::fs::File::open(path).map_err(|x| e(&x))?;
    let mut reader = ParquetRecordBatchReaderBuilder::try_new(file).map_err(|x| e(&x))?.build().map_err(|x| e(&x))?;
    let batch = reader.next().ok_or_else(|| e(&"no rows"))?.map_err(|x| e(&x))?;
    summary_metrics()
        .iter()
        .map(|(name, ty, _, _)| {
            let col = batch.column_by_name(name).ok_or_else(|| e(&format!("no {name} column")))?;
            match ty {
                ColType::F64 => col.as_any().downcast_ref::<Float64Array>().map(|a| a.value(0)),
                _ => col.as_any().downcast_ref::<UInt64Array>().map(|a| a.value(0) as f64),
            }
            .ok_or_else(|| e(&format!("{name} has another type")))
        })
        .collect()
}

/// Mean, sample standard deviation and standard error of the finite values.
pub fn stats(values: &[f64]) -> (f64, f64, f64) {
    let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    let n = v.len() as f64;
    if v.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    let mean = v.iter().sum::<f64>() / n;
    if v.len() < 2 {
        return (mean, f64::NAN, f64::NAN);
    }
    let std = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    (mean, std, std / n.sqrt())
}

/// What [`aggregate`] wrote.
#[derive(Clone, Debug, Default)]
pub struct AggregateReport {
    /// `points.parquet` first, then the per-point tables.
    pub files: Vec<PathBuf>,
    /// One line per point: runs, N_f, m_max and broken beams as mean ± standard error.
    pub lines: Vec<String>,
}

/// The tables [`aggregate`] writes into `OUT/aggregate/<point_id>/`.
const POINT_TABLES: [&TableSpec; 5] =
    [&tables::MASS_DISTRIBUTION, &tables::ASTROM_FIT, &tables::Q3, &tables::Q3_WEIBULL_FIT, &DAMAGE_MAP_POOLED];

/// Removes `dir/<table>.parquet` if it is there.
fn remove_table(dir: &Path, spec: &TableSpec) -> Result<()> {
    let path = dir.join(format!("{}.parquet", spec.name));
    match std::fs::remove_file(&path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(SweepError(format!("{}: {e}", path.display()))),
        _ => Ok(()),
    }
}

/// Writes `OUT/aggregate/` from the finished runs of a plan.
pub fn aggregate(plan: &Plan, out: &Path) -> Result<AggregateReport> {
    let rec = |x: crate::record::RecordError| SweepError(format!("aggregate: {x}"));
    let dir = out.join("aggregate");
    std::fs::create_dir_all(&dir).map_err(|x| SweepError(format!("{}: {x}", dir.display())))?;
    let spec = points_spec(plan);
    let mut files = Vec::new();
    let mut lines = Vec::new();
    let metrics = summary_metrics();
    let at = |name: &str| metrics.iter().position(|c| c.0 == name);
    // What an earlier aggregate wrote goes first, so that no table outlives the runs it came
    // from (runs deleted since, or a failure below): only the files written here are removed.
    remove_table(&dir, &spec)?;
    let mut table = Table::create(&dir, &spec).map_err(rec)?;
    for point in &plan.points {
        let runs = finished_runs(plan, out, point);
        let tables: Vec<PathBuf> = runs.iter().map(|r| crate::run::tables_dir(r)).collect();
        let rows =
            tables.iter().map(|t| read_summary(&t.join("analysis_summary.parquet"))).collect::<Result<Vec<_>>>()?;
        let texts: Vec<String> = point.values.iter().map(|(_, v)| v.to_string()).collect();
        let mut cells = vec![Cell::U64(point.index as u64), Cell::Str(Some(&point.id)), Cell::U64(runs.len() as u64)];
        for ((_, v), (text, col)) in point.values.iter().zip(texts.iter().zip(&spec.columns[POINTS_FIXED.len()..])) {
            cells.push(match col.1 {
                ColType::F64 => Cell::F64(v.as_float().or(v.as_integer().map(|i| i as f64)).unwrap_or(f64::NAN)),
                _ => Cell::Str(Some(text.as_str())),
            });
        }
        let mut all = Vec::with_capacity(metrics.len());
        for m in 0..metrics.len() {
            let column: Vec<f64> = rows.iter().map(|r| r[m]).collect();
            let (mean, std, sem) = stats(&column);
            cells.extend([Cell::F64(mean), Cell::F64(std), Cell::F64(sem)]);
            all.push((mean, sem));
        }
        let show = |name: &str| at(name).map_or("?".to_string(), |m| format!("{:.4} ± {:.4}", all[m].0, all[m].1));
        lines.push(format!(
            "{}: {} runs, fragments {}, m_max {}, m_second {}, broken beams {}",
            point.id,
            runs.len(),
            show("fragments"),
            show("m_max"),
            show("m_second"),
            show("broken_beams")
        ));
        table.push(&cells).map_err(rec)?;
        let pdir = dir.join(&point.id);
        if pdir.is_dir() {
            for spec in POINT_TABLES {
                remove_table(&pdir, spec)?;
            }
        }
        if runs.is_empty() {
            // Emptied, the folder goes too (it fails, and stays, if it holds files of the user's).
            let _ = std::fs::remove_dir(&pdir);
            continue;
        }
        std::fs::create_dir_all(&pdir).map_err(|x| SweepError(format!("{}: {x}", pdir.display())))?;
        let options = &point.scene.analysis;
        let fragments: Vec<PathBuf> = tables.iter().map(|t| t.join("fragments.parquet")).collect();
        let ae = |x: crate::analysis::error::AnalysisError| SweepError(format!("aggregate {}: {x}", point.id));
        let (hist, masses) = accumulate_fragment_tables(&fragments, options.mass_bins_per_decade).map_err(ae)?;
        files.extend(write_mass_tables(&pdir, &hist, &masses, options).map_err(ae)?.0);
        let maps: Vec<PathBuf> = tables.iter().map(|t| t.join("damage_map.parquet")).collect();
        let pooled = pool_damage_maps(&maps).map_err(ae)?;
        let mut t = Table::create(&pdir, &DAMAGE_MAP_POOLED).map_err(rec)?;
        for b in &pooled {
            t.push(&[
                Cell::U32(b.r_bin),
                Cell::U32(b.h_bin),
                Cell::U64(b.initial_beams),
                Cell::U64(b.broken_beams),
                Cell::F64(b.damage()),
                Cell::U64(runs.len() as u64),
            ])
            .map_err(rec)?;
        }
        files.push(t.close().map_err(rec)?);
    }
    files.insert(0, table.close().map_err(rec)?);
    Ok(AggregateReport { files, lines })
}

/// The JSON document of `schemas/sweep_tables.json` (tests/sweep.rs checks the file against it).
pub fn schema_document() -> serde_json::Value {
    use serde_json::json;
    let col = crate::record::parquet::column_schema;
    let metrics: Vec<serde_json::Value> = summary_metrics().iter().map(|c| col(c)).collect();
    json!({
        "$comment": "Parquet tables of a sweep's OUT/aggregate/ (src/sweep/aggregate.rs; tests/sweep.rs checks this file against the code). Conventions of schemas/tables.json: zstd; each field's Arrow metadata carries 'unit' and 'description'. OUT/aggregate/<point_id>/ also holds mass_distribution, astrom_fit, q3 and q3_weibull_fit over the point's realizations, as in schemas/analysis_tables.json. Statistics leave out NaN values; std is the sample standard deviation (n - 1), sem = std / sqrt(n).",
        "format_version": 1,
        "tables": {
            "points": {
                "file": "aggregate/points.parquet",
                "row": "one sweep point: its parameters and statistics over its realizations",
                "columns_fixed": POINTS_FIXED.iter().map(col).collect::<Vec<_>>(),
                "columns_parameters": "one column per [[parameter]], named by its dotted scene key, float64 (utf8 for non-numeric values), unit from the key's suffix",
                "columns_statistics": "for each metric below: <name>_mean, <name>_std, <name>_sem (float64, the metric's unit)",
                "metrics": metrics,
            },
            "damage_map_pooled": {
                "file": "aggregate/<point_id>/damage_map_pooled.parquet",
                "row": DAMAGE_MAP_POOLED.row,
                "columns": DAMAGE_MAP_POOLED.columns.iter().map(col).collect::<Vec<_>>(),
            },
        },
    })
}
