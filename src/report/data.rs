//! What the report reads: any Parquet table as named columns (numbers as f64, text as strings),
//! and a sweep output folder as its points (parameters and statistics from
//! `aggregate/points.parquet`, schemas/sweep_tables.json) with the paths of their runs.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use arrow::array::{Array, Float64Array, Int64Array, StringArray, UInt32Array, UInt64Array};
use arrow::datatypes::DataType;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

use super::{ReportError, Result};

/// One column of a table.
#[derive(Clone, Debug)]
pub enum Column {
    Num(Vec<f64>),
    Text(Vec<String>),
}

/// A whole Parquet table in memory (the report's tables are small: one row per point, bin or
/// break).
#[derive(Clone, Debug, Default)]
pub struct Table {
    pub names: Vec<String>,
    pub columns: Vec<Column>,
    /// The field metadata `description` of each column ("" if none).
    pub descriptions: Vec<String>,
    /// The schema metadata.
    pub metadata: HashMap<String, String>,
    pub rows: usize,
}

impl Table {
    pub fn num(&self, name: &str) -> Option<&[f64]> {
        match self.names.iter().position(|n| n == name).map(|i| &self.columns[i]) {
            Some(Column::Num(v)) => Some(v),
            _ => None,
        }
    }
    pub fn text(&self, name: &str) -> Option<&[String]> {
        match self.names.iter().position(|n| n == name).map(|i| &self.columns[i]) {
            Some(Column::Text(v)) => Some(v),
            _ => None,
        }
    }
    /// A numeric column that must exist.
    pub fn need(&self, name: &str, path: &Path) -> Result<&[f64]> {
        self.num(name).ok_or_else(|| ReportError(format!("{}: no numeric column {name}", path.display())))
    }
}

/// Reads a Parquet table: float64, uint32/64 and int64 columns as f64, utf8 as text; columns
/// of other types are left out.
pub fn read_table(path: &Path) -> Result<Table> {
    let e = |x: &dyn std::fmt::Display| ReportError(format!("{}: {x}", path.display()));
    let file = std::fs::File::open(path).map_err(|x| e(&x))?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file).map_err(|x| e(&x))?;
    let schema = builder.schema().clone();
    let mut t = Table { metadata: schema.metadata().clone(), ..Default::default() };
    let mut kept = Vec::new();
    for (i, f) in schema.fields().iter().enumerate() {
        let col = match f.data_type() {
            DataType::Float64 | DataType::UInt32 | DataType::UInt64 | DataType::Int64 => Column::Num(Vec::new()),
            DataType::Utf8 => Column::Text(Vec::new()),
            _ => continue,
        };
        kept.push(i);
        t.names.push(f.name().clone());
        t.descriptions.push(f.metadata().get("description").cloned().unwrap_or_default());
        t.columns.push(col);
    }
    for batch in builder.build().map_err(|x| e(&x))? {
        let batch = batch.map_err(|x| e(&x))?;
        t.rows += batch.num_rows();
        for (c, &i) in t.columns.iter_mut().zip(&kept) {
            let a = batch.column(i).as_any();
            match c {
                Column::Num(v) => {
                    if let Some(x) = a.downcast_ref::<Float64Array>() {
                        v.extend((0..x.len()).map(|k| if x.is_null(k) { f64::NAN } else { x.value(k) }));
                    } else if let Some(x) = a.downcast_ref::<UInt64Array>() {
                        v.extend(x.values().iter().map(|&u| u as f64));
                    } else if let Some(x) = a.downcast_ref::<UInt32Array>() {
                        v.extend(x.values().iter().map(|&u| u as f64));
                    } else if let Some(x) = a.downcast_ref::<Int64Array>() {
                        v.extend(x.values().iter().map(|&u| u as f64));
                    }
                }
                Column::Text(v) => {
                    let x = a.downcast_ref::<StringArray>().ok_or_else(|| e(&"a utf8 column is not a string array"))?;
                    v.extend((0..x.len()).map(|k| if x.is_null(k) { String::new() } else { x.value(k).to_string() }));
                }
            }
        }
    }
    Ok(t)
}

/// Mean and standard error of one metric at one point.
#[derive(Clone, Copy, Debug)]
pub struct Stat {
    pub mean: f64,
    pub std: f64,
    pub sem: f64,
    /// Realizations behind the statistic.
    pub n: f64,
}

/// One point of a sweep.
#[derive(Clone, Debug)]
pub struct SweepPoint {
    pub id: String,
    pub realizations: usize,
    /// (dotted scene key, value) of each swept numeric parameter.
    pub params: Vec<(String, f64)>,
    /// Row of the point in `points.parquet`.
    row: usize,
    /// Finished run folders `runs/<id>/r<k>/` (summary.json present), by k.
    pub runs: Vec<PathBuf>,
}

/// A sweep output folder.
#[derive(Clone, Debug)]
pub struct Sweep {
    pub dir: PathBuf,
    /// The folder's name, used in captions and tables.
    pub name: String,
    /// The swept numeric parameters (dotted scene keys), in sweep order.
    pub parameters: Vec<String>,
    pub points: Vec<SweepPoint>,
    table: Table,
}

pub const VELOCITY: &str = "particles.impact_velocity_m_per_s";
pub const AMPLITUDE: &str = "target.amplitude_m";
pub const PERIOD: &str = "target.period_s";

impl Sweep {
    /// Opens a sweep output folder (`sonofrag sweep FILE --out DIR`).
    pub fn open(dir: &Path) -> Result<Sweep> {
        let points_path = dir.join("aggregate").join("points.parquet");
        if !dir.is_dir() {
            return Err(ReportError(format!(
                "{}: no such folder; expected a sweep output folder (`sonofrag sweep FILE --out DIR`)",
                dir.display()
            )));
        }
        if !points_path.is_file() {
            return Err(ReportError(format!(
                "{}: not a sweep output folder: {} is missing (run `sonofrag sweep FILE --out {}`, or \
                 `--aggregate-only` after an interrupted sweep)",
                dir.display(),
                points_path.display(),
                dir.display()
            )));
        }
        let table = read_table(&points_path)?;
        let ids = table
            .text("point_id")
            .ok_or_else(|| ReportError(format!("{}: no point_id column", points_path.display())))?
            .to_vec();
        let reals = table.need("realizations", &points_path)?.to_vec();
        // The parameter columns are those aggregate::points_spec describes as swept parameters.
        let parameters: Vec<String> = table
            .names
            .iter()
            .zip(&table.descriptions)
            .filter(|(n, d)| d.as_str() == "swept scene parameter" && table.num(n).is_some())
            .map(|(n, _)| n.clone())
            .collect();
        let mut points = Vec::new();
        for (row, id) in ids.iter().enumerate() {
            let params = parameters.iter().map(|k| (k.clone(), table.num(k).map_or(f64::NAN, |c| c[row]))).collect();
            let run_root = dir.join("runs").join(id);
            let mut runs: Vec<(usize, PathBuf)> = std::fs::read_dir(&run_root)
                .map(|rd| {
                    rd.filter_map(|e| e.ok())
                        .filter_map(|e| {
                            let name = e.file_name().to_string_lossy().to_string();
                            let k = name.strip_prefix('r')?.parse::<usize>().ok()?;
                            e.path().join("summary.json").is_file().then(|| (k, e.path()))
                        })
                        .collect()
                })
                .unwrap_or_default();
            runs.sort();
            points.push(SweepPoint {
                id: id.clone(),
                realizations: reals[row] as usize,
                params,
                row,
                runs: runs.into_iter().map(|(_, p)| p).collect(),
            });
        }
        let name = dir
            .canonicalize()
            .ok()
            .and_then(|d| d.file_name().map(|s| s.to_string_lossy().to_string()))
            .unwrap_or_else(|| dir.display().to_string());
        Ok(Sweep { dir: dir.to_path_buf(), name, parameters, points, table })
    }

    /// Mean, std and standard error of `metric` (an `analysis_summary` column) at a point; or,
    /// for `pooled:<fit>:<parameter>` (e.g. `pooled:tau_free:tau`), a parameter of the Åström fit
    /// to the point's F(m) pooled over its realizations (`aggregate/<id>/astrom_fit`), with its 1σ
    /// in `sem` and `std` (NaN when that fit failed or does not determine the parameter).
    pub fn stat(&self, p: &SweepPoint, metric: &str) -> Stat {
        if let Some(rest) = metric.strip_prefix("pooled:") {
            let (fit, param) = rest.split_once(':').unwrap_or((rest, ""));
            let (value, sigma) = self.pooled_fit(p, fit, param).unwrap_or((f64::NAN, f64::NAN));
            let ok = value.is_finite() && sigma.is_finite();
            let (mean, err) = if ok { (value, sigma) } else { (f64::NAN, f64::NAN) };
            return Stat { mean, std: err, sem: err, n: p.realizations as f64 };
        }
        let get = |s: &str| self.table.num(&format!("{metric}_{s}")).map_or(f64::NAN, |c| c[p.row]);
        Stat { mean: get("mean"), std: get("std"), sem: get("sem"), n: p.realizations as f64 }
    }

    /// (value, 1σ) of `param` in the `fit` row (`tau_fixed`, `tau_free`) of the point's pooled
    /// Åström fit, when its status is ok.
    fn pooled_fit(&self, p: &SweepPoint, fit: &str, param: &str) -> Option<(f64, f64)> {
        let t = read_table(&self.dir.join("aggregate").join(&p.id).join("astrom_fit.parquet")).ok()?;
        let k = (0..t.rows).find(|&k| t.text("fit").is_some_and(|c| c[k] == fit))?;
        if t.text("status")?[k] != "ok" {
            return None;
        }
        Some((t.num(param)?[k], t.num(&format!("{param}_sigma"))?[k]))
    }

    pub fn has_parameter(&self, key: &str) -> bool {
        self.parameters.iter().any(|k| k == key)
    }

    /// The value of a swept parameter at a point (NaN when not swept).
    pub fn param(&self, p: &SweepPoint, key: &str) -> f64 {
        p.params.iter().find(|(k, _)| k == key).map_or(f64::NAN, |(_, v)| *v)
    }

    /// The x variable of the sweep's figures: the period if swept, else the impact velocity,
    /// else the last numeric parameter (the one that varies fastest).
    pub fn x_parameter(&self) -> Option<&str> {
        [PERIOD, VELOCITY]
            .into_iter()
            .find(|k| self.has_parameter(k))
            .or_else(|| self.parameters.last().map(|s| s.as_str()))
    }

    /// The points grouped into curves: by the values of every swept parameter but x, each group
    /// sorted by x. The label names the other parameters' values.
    pub fn curves(&self) -> Vec<(String, Vec<&SweepPoint>)> {
        let Some(x) = self.x_parameter() else { return Vec::new() };
        let mut groups: Vec<(Vec<f64>, String, Vec<&SweepPoint>)> = Vec::new();
        for p in &self.points {
            let key: Vec<f64> = p.params.iter().filter(|(k, _)| k != x).map(|(_, v)| *v).collect();
            let label = p
                .params
                .iter()
                .filter(|(k, _)| k != x)
                .map(|(k, v)| format!("{} = {}", short_name(k), display_value(k, *v)))
                .collect::<Vec<_>>()
                .join(", ");
            match groups.iter_mut().find(|g| g.0 == key) {
                Some(g) => g.2.push(p),
                None => groups.push((key, label, vec![p])),
            }
        }
        for g in &mut groups {
            g.2.sort_by(|a, b| self.param(a, x).total_cmp(&self.param(b, x)));
        }
        groups.into_iter().map(|(_, l, ps)| (l, ps)).collect()
    }

    /// Whether a point's plate vibrates: a swept amplitude > 0, or (amplitude not swept) energy
    /// pumped in by the plate (a static plate does no positive work: exactly 0 J).
    pub fn vibrating(&self, p: &SweepPoint) -> bool {
        if self.has_parameter(AMPLITUDE) {
            return self.param(p, AMPLITUDE) > 0.0;
        }
        self.stat(p, "plate_work_in_j").mean > 0.0
    }

    /// The impact velocity of a point \[m/s]: the swept value, or else from the first run's
    /// initial translational kinetic energy and the specimen mass, v = √(2E/M) (all particles
    /// start with the same velocity and no rotation).
    pub fn velocity(&self, p: &SweepPoint) -> f64 {
        if self.has_parameter(VELOCITY) {
            return self.param(p, VELOCITY);
        }
        p.runs.first().and_then(|run| initial_velocity(run)).unwrap_or(f64::NAN)
    }

    /// The table folder of a point's first finished run.
    pub fn first_run_tables(&self, p: &SweepPoint) -> Option<PathBuf> {
        p.runs.first().map(|r| crate::run::tables_dir(r))
    }

    /// A point's aggregate folder `aggregate/<id>/`.
    pub fn aggregate_dir(&self, p: &SweepPoint) -> PathBuf {
        self.dir.join("aggregate").join(&p.id)
    }
}

/// √(2E/M) of a run from summary.json's initial translational kinetic energy and the specimen
/// mass in the metadata of its fragments table.
fn initial_velocity(run: &Path) -> Option<f64> {
    let text = std::fs::read_to_string(run.join("summary.json")).ok()?;
    let summary: serde_json::Value = serde_json::from_str(&text).ok()?;
    let e = summary["energies_start"]["kinetic_translational_j"].as_f64()?;
    let m = specimen_mass(run)?;
    (m > 0.0).then(|| (2.0 * e / m).sqrt())
}

/// The specimen mass \[kg] of a run: the metadata of its fragments table.
pub fn specimen_mass(run: &Path) -> Option<f64> {
    let file = std::fs::File::open(crate::run::tables_dir(run).join("fragments.parquet")).ok()?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file).ok()?;
    builder.schema().metadata().get(crate::analysis::tables::meta::TOTAL_MASS_KG)?.parse().ok()
}

/// A short symbol of a scene key in labels.
pub fn short_name(key: &str) -> String {
    match key {
        VELOCITY => "v_i".into(),
        AMPLITUDE => "a".into(),
        PERIOD => "w_t".into(),
        _ => key.rsplit('.').next().unwrap_or(key).to_string(),
    }
}

/// A parameter value in the unit shown in figures (µm, µs, m/s).
pub fn display_value(key: &str, v: f64) -> String {
    let (scale, unit) = display_unit(key);
    format!("{} {unit}", super::plot::tick_label(v * scale)).trim_end().to_string()
}

/// (scale, unit) of a parameter in figures: lengths in µm, times in µs, else the key's SI unit.
pub fn display_unit(key: &str) -> (f64, &'static str) {
    let unit = crate::sweep::aggregate::unit_of_key(key);
    match unit {
        "m" => (1e6, "µm"),
        "s" => (1e6, "µs"),
        "1" => (1.0, ""),
        u => (1.0, u),
    }
}
