//! Parameter sweeps: one base scene, a Cartesian grid of parameter values, several realizations
//! per point (each with its own seed and specimen rotation), run locally in parallel, resumable,
//! and aggregated over the realizations of each point.
//!
//! A sweep file (TOML, every key checked):
//!
//! ```toml
//! base_scene = "reduced-145.toml"   # relative to the sweep file
//! realizations = 4                  # per point, 1 … 100 000 (10^6 runs in all)
//! seed = 1                          # base seed of the whole sweep
//!
//! [set]                             # optional: merged into every point's scene (a partial scene)
//! end.max_time_s = 30e-6
//!
//! [[parameter]]
//! key = "particles.impact_velocity_m_per_s"   # a dotted scene key (each key once)
//! label = "v"                                 # optional short name in the point ids
//! values = [100.0, 175.0, 250.0]              # distinct; or start/stop/count (linear, both ends)
//! ```
//!
//! Layout of an output folder (see docs/decisions.md "Sweeps"):
//!
//! ```text
//! OUT/plan.json                       the resolved points, seeds and a hash of each point's
//!                                      scene (a restart must match it)
//! OUT/runs/<point_id>/r<k>/           one finished run (run::run's folder, summary.json last)
//! OUT/runs/<point_id>/r<k>.tmp/       a run in progress; on restart continued from its
//!                                      checkpoint.bin (`run::resume`), else removed and redone
//! OUT/aggregate/points.parquet        one row per point: parameters, mean/std/sem over runs
//! OUT/aggregate/<point_id>/           F(m), Åström, Q3 over the point's runs, pooled damage map
//! ```
//!
//! **Seeds.** Realization k of point p gets the scene seed
//! `splitmix64(splitmix64(splitmix64(seed) ^ p) ^ k) >> 1` ([`realization_seed`]); the seed draws the
//! beam thresholds and, for a specimen, the random rotation (model.md §7 step 9), so
//! `particles.random_rotation` is set to `true` for specimen sources.

pub mod aggregate;
pub mod slurm;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use serde::{Deserialize, Serialize};

use crate::scene::{Recorder, Scene};

/// Most realizations per point, and most runs of a sweep. No study needs more (the paper's has
/// 48 runs); the bounds keep a typo such as `realizations = 1e11` from allocating seeds and points
/// until the memory runs out.
pub const MAX_REALIZATIONS: usize = 100_000;
pub const MAX_RUNS: usize = 1_000_000;

/// A sweep file.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepFile {
    /// The base scene, relative to the sweep file.
    pub base_scene: PathBuf,
    /// Realizations per point, 1 … [`MAX_REALIZATIONS`].
    pub realizations: usize,
    /// Base seed of the sweep; every run's seed derives from it ([`realization_seed`]).
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// A partial scene merged into the base scene of every point (tables merge key by key,
    /// other values replace), before the parameters are applied.
    #[serde(default)]
    pub set: toml::Table,
    /// The swept parameters; the points are their Cartesian product (the first varies slowest).
    #[serde(default, rename = "parameter")]
    pub parameters: Vec<Parameter>,
}

fn default_seed() -> u64 {
    1
}

/// One swept parameter: a dotted scene key and its values.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Parameter {
    /// A dotted scene key, e.g. `particles.impact_velocity_m_per_s`, `target.period_s`.
    pub key: String,
    /// A short name used in the point ids (default: the initials of the key's last part).
    pub label: Option<String>,
    /// Explicit values.
    pub values: Option<Vec<toml::Value>>,
    /// Linear range: `count` values from `start` to `stop`, both included.
    pub start: Option<f64>,
    pub stop: Option<f64>,
    pub count: Option<usize>,
}

/// A sweep error: what is wrong, naming the field, value and allowed range.
#[derive(Debug)]
pub struct SweepError(pub String);

impl std::fmt::Display for SweepError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for SweepError {}

pub type Result<T> = std::result::Result<T, SweepError>;

fn err<T>(msg: impl Into<String>) -> Result<T> {
    Err(SweepError(msg.into()))
}

/// One point of the grid, resolved into a scene.
#[derive(Clone, Debug)]
pub struct Point {
    pub index: usize,
    /// Readable folder name, e.g. `p003_v145`.
    pub id: String,
    /// (key, value) of each parameter at this point, in sweep order.
    pub values: Vec<(String, toml::Value)>,
    /// The scene of the point (seed and rotation still those of the base; see [`Plan::scene`]).
    pub scene: Scene,
    /// The scene's TOML tree (recorded in each run's RunStart).
    pub scene_tree: toml::Table,
}

/// A resolved sweep: every point checked, ready to run.
#[derive(Clone, Debug)]
pub struct Plan {
    pub file: SweepFile,
    pub points: Vec<Point>,
    /// Whether the base scene uses a specimen (then each realization is randomly rotated).
    pub specimen: bool,
}

/// SplitMix64 (Steele, Lea, Flood 2014): a bijective 64-bit mixer.
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The scene seed of realization `realization` of point `point` in a sweep of seed `seed`:
/// `splitmix64(splitmix64(splitmix64(seed) ^ point) ^ realization) >> 1`, 63 bits so that the
/// seed is a TOML integer in the scene each run records.
pub fn realization_seed(seed: u64, point: usize, realization: usize) -> u64 {
    splitmix64(splitmix64(splitmix64(seed) ^ point as u64) ^ realization as u64) >> 1
}

impl SweepFile {
    /// Reads a sweep file. The errors do not name the file: like every error of [`Plan::load`],
    /// they are about the file the caller names (`sonofrag sweep` prints it once in front).
    pub fn load(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).map_err(|e| SweepError(format!("expected a readable sweep file ({e})")))?;
        toml::from_str(&text).map_err(|e| SweepError(format!("not a valid sweep file:\n{e}")))
    }

    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        toml::from_str(text).map_err(|e| SweepError(format!("{origin}: not a valid sweep file:\n{e}")))
    }
}

impl Parameter {
    /// The values of the parameter, checked.
    pub fn resolved_values(&self, n: usize) -> Result<Vec<toml::Value>> {
        let name = format!("parameter[{n}] ({})", self.key);
        match (&self.values, self.start, self.stop, self.count) {
            (Some(v), None, None, None) => {
                if v.is_empty() {
                    return err(format!("{name}.values = []: expected at least one value"));
                }
                Ok(v.clone())
            }
            (None, Some(a), Some(b), Some(c)) => {
                if !(a.is_finite() && b.is_finite()) {
                    return err(format!("{name}.start/stop = {a}/{b}: expected finite numbers"));
                }
                if c == 0 || (c == 1 && a != b) {
                    return err(format!("{name}.count = {c}: expected >= 2 (or 1 with start = stop)"));
                }
                if c > MAX_RUNS {
                    return err(format!("{name}.count = {c}: expected at most {MAX_RUNS} (the most runs of a sweep)"));
                }
                Ok((0..c)
                    .map(|i| {
                        let x = if c == 1 { a } else { a + (b - a) * i as f64 / (c - 1) as f64 };
                        toml::Value::Float(if i + 1 == c { b } else { x })
                    })
                    .collect())
            }
            _ => err(format!("{name}: expected either values = [...] or all of start, stop, count")),
        }
    }

    /// The short name of the parameter in point ids.
    pub fn label(&self) -> String {
        match &self.label {
            Some(l) => sanitize(l),
            None => {
                let last = self.key.rsplit('.').next().unwrap_or(&self.key);
                last.split('_').filter_map(|w| w.chars().next()).collect()
            }
        }
    }
}

/// The values that occur more than once in a parameter's list, each with the indices where it
/// does, in the order of first occurrence; numbers compare by value (`120` and `120.0` are the
/// same point). Grouped through a sorted map: a range may hold up to [`MAX_RUNS`] values.
fn repeated_values(values: &[toml::Value]) -> Vec<(String, Vec<usize>)> {
    #[derive(PartialEq, Eq, PartialOrd, Ord)]
    enum Key {
        Number(u64),
        Other(String),
    }
    let mut groups: std::collections::BTreeMap<Key, Vec<usize>> = Default::default();
    for (i, v) in values.iter().enumerate() {
        let key = match v.as_float().or(v.as_integer().map(|i| i as f64)) {
            // -0 and 0 are one point.
            Some(x) => Key::Number(if x == 0.0 { 0 } else { x.to_bits() }),
            None => Key::Other(v.to_string()),
        };
        groups.entry(key).or_default().push(i);
    }
    let mut out: Vec<(String, Vec<usize>)> =
        groups.into_values().filter(|at| at.len() > 1).map(|at| (values[at[0]].to_string(), at)).collect();
    out.sort_by_key(|(_, at)| at[0]);
    out
}

fn sanitize(s: &str) -> String {
    s.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '.' { c } else { '-' }).collect()
}

/// A value as it appears in a point id: numbers compactly (`145`, `5e-5`, `0.25`).
fn value_label(v: &toml::Value) -> String {
    match v {
        toml::Value::Integer(i) => i.to_string(),
        toml::Value::Float(x) => {
            if *x == x.round() && x.abs() < 1e6 {
                format!("{}", *x as i64)
            } else if x.abs() >= 1e-3 && x.abs() < 1e6 {
                format!("{x}")
            } else {
                format!("{x:e}")
            }
        }
        toml::Value::String(s) => sanitize(s),
        toml::Value::Boolean(b) => b.to_string(),
        other => sanitize(&other.to_string()),
    }
}

/// Sets a dotted key in a TOML tree, creating the tables on the way. Fails when a part of the
/// path is a value that is not a table.
pub fn set_dotted(tree: &mut toml::Table, key: &str, value: toml::Value) -> std::result::Result<(), String> {
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(format!("key {key:?}: expected a dotted scene key such as particles.impact_velocity_m_per_s"));
    }
    let mut t = tree;
    for p in &parts[..parts.len() - 1] {
        let entry = t.entry(p.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        t = match entry {
            toml::Value::Table(t) => t,
            _ => return Err(format!("key {key:?}: {p} is a value, not a table of the scene")),
        };
    }
    t.insert(parts[parts.len() - 1].to_string(), value);
    Ok(())
}

/// Merges `over` into `base`: tables key by key, everything else replaced.
pub fn merge(base: &mut toml::Table, over: &toml::Table) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

/// `key = value, …` of a point's parameters, for its error messages.
fn describe(values: &[(String, toml::Value)]) -> String {
    values.iter().map(|(k, v)| format!("{k} = {v}")).collect::<Vec<_>>().join(", ")
}

/// Whether the field path `path` (`a.b`, `a.b[2].c`) is `key` or lies inside it.
fn under(path: &str, key: &str) -> bool {
    path == key || path.strip_prefix(key).is_some_and(|rest| rest.starts_with(['.', '[']))
}

/// Whether a table sets the field path `path` (or a value holding it, such as a whole array).
fn in_table(table: &toml::Table, path: &str) -> bool {
    let mut t = table;
    for part in path.split('.') {
        match t.get(part.split('[').next().unwrap_or(part)) {
            Some(toml::Value::Table(inner)) => t = inner,
            Some(_) => return true,
            None => return false,
        }
    }
    true
}

/// The field path (`end.max_tme_s`, `particles.sphere[1].radius_m`) of the key or value at byte
/// `at` of the TOML document `text`: where a parse error of a point's generated scene text
/// points, as the user would name it.
fn key_at(text: &str, at: usize) -> Option<String> {
    use toml::de::{DeTable, DeValue};
    fn walk(t: &DeTable, at: usize, path: &str) -> Option<String> {
        for (k, v) in t.iter() {
            let here = if path.is_empty() { k.get_ref().to_string() } else { format!("{path}.{}", k.get_ref()) };
            let inner = match v.get_ref() {
                DeValue::Table(inner) => walk(inner, at, &here),
                DeValue::Array(items) => items.iter().enumerate().find_map(|(i, item)| match item.get_ref() {
                    DeValue::Table(inner) => walk(inner, at, &format!("{here}[{i}]")),
                    _ => None,
                }),
                _ => None,
            };
            if inner.is_some() {
                return inner;
            }
            if k.span().contains(&at) || v.span().contains(&at) {
                return Some(here);
            }
        }
        None
    }
    walk(DeTable::parse(text).ok()?.get_ref(), at, "")
}

impl Plan {
    /// Reads a sweep file and its base scene, and resolves and checks every point. Every problem
    /// of every point is reported at once, before anything runs.
    pub fn load(sweep_path: &Path) -> Result<Self> {
        let file = SweepFile::load(sweep_path)?;
        let dir = sweep_path.parent().map(Path::to_path_buf).unwrap_or_default();
        Self::resolve(file, &dir)
    }

    /// Resolves a parsed sweep file whose relative paths start at `dir`.
    pub fn resolve(file: SweepFile, dir: &Path) -> Result<Self> {
        if !(1..=MAX_REALIZATIONS).contains(&file.realizations) {
            return err(format!("realizations = {}: expected 1 … {MAX_REALIZATIONS}", file.realizations));
        }
        let base_path = dir.join(&file.base_scene);
        let base_text = std::fs::read_to_string(&base_path).map_err(|e| {
            SweepError(format!("base_scene = {}: expected a readable scene file ({e})", base_path.display()))
        })?;
        let mut base: toml::Table = toml::from_str(&base_text)
            .map_err(|e| SweepError(format!("base_scene = {}: not valid TOML:\n{e}", base_path.display())))?;
        merge(&mut base, &file.set);
        let base_dir = base_path.parent().map(Path::to_path_buf).unwrap_or_default();
        let mut problems = Vec::new();
        let mut axes = Vec::new();
        for (n, p) in file.parameters.iter().enumerate() {
            // A repeated key: the later entry would override the earlier one in every scene while
            // the point ids and points.parquet still showed the earlier one's values.
            if let Some(first) = file.parameters[..n].iter().position(|q| q.key == p.key) {
                problems.push(format!(
                    "parameter[{n}].key = {:?}: also parameter[{first}]'s key; expected each key once",
                    p.key
                ));
            }
            match p.resolved_values(n) {
                Ok(v) => {
                    problems.extend(repeated_values(&v).into_iter().map(|(value, at)| {
                        format!(
                            "parameter[{n}] ({}): value {value} given {} times (values[{}]); expected distinct \
                             values (each copy would be the same point again)",
                            p.key,
                            at.len(),
                            at.iter().map(ToString::to_string).collect::<Vec<_>>().join("], values[")
                        )
                    }));
                    axes.push(v);
                }
                Err(e) => problems.push(e.0),
            }
        }
        if !problems.is_empty() {
            return err(format!("{} problem(s) in the sweep:\n{}", problems.len(), problems.join("\n")));
        }
        let specimen = base.get("particles").and_then(|p| p.get("specimen")).is_some();
        // Checked before the points are allocated; saturating, so a product beyond usize is refused too.
        let total = axes.iter().fold(1usize, |n, a| n.saturating_mul(a.len()));
        let runs = total.saturating_mul(file.realizations);
        if runs > MAX_RUNS {
            return err(format!(
                "realizations × points = {} × {total} = {runs} runs: expected at most {MAX_RUNS}",
                file.realizations
            ));
        }
        let width = (total.saturating_sub(1)).to_string().len().max(3);
        let mut points = Vec::with_capacity(total);
        for index in 0..total {
            // Mixed-radix digits, the last parameter varying fastest.
            let mut rest = index;
            let mut digits = vec![0; axes.len()];
            for a in (0..axes.len()).rev() {
                digits[a] = rest % axes[a].len();
                rest /= axes[a].len();
            }
            let mut tree = base.clone();
            let mut values = Vec::new();
            let mut id = format!("p{index:0width$}");
            let mut point_problems = Vec::new();
            for (a, p) in file.parameters.iter().enumerate() {
                let v = axes[a][digits[a]].clone();
                if let Err(e) = set_dotted(&mut tree, &p.key, v.clone()) {
                    point_problems.push(format!("parameter {}: {e}", p.key));
                }
                id.push('_');
                id.push_str(&p.label());
                id.push_str(&value_label(&v));
                values.push((p.key.clone(), v));
            }
            if !point_problems.is_empty() {
                problems.push(format!("point {id} ({}): {}", describe(&values), point_problems.join("; ")));
                continue;
            }
            let origin = format!("point {id} ({})", describe(&values));
            let text = toml::to_string(&tree).map_err(|e| SweepError(format!("{origin}: scene → TOML: {e}")))?;
            // The TOML parser's own message: the generated text's line and byte mean nothing to the
            // user, the point and its parameter values (in `origin`) do.
            match toml::from_str::<Scene>(&text) {
                Ok(mut scene) => {
                    scene.base_dir = base_dir.clone();
                    if let Err(e) = crate::scene::validate(&scene) {
                        let list: Vec<String> = e.0.iter().map(ToString::to_string).collect();
                        problems.push(format!("{origin}: {}", list.join("; ")));
                    } else if !scene.output.records(Recorder::Analysis) {
                        problems.push(format!(
                            "{origin}: output.recorders = {:?}: expected a list with \"analysis\" (the sweep \
                             aggregates the analysis tables)",
                            scene.output.recorders
                        ));
                    } else {
                        points.push(Point { index, id, values, scene, scene_tree: tree });
                    }
                }
                Err(e) => match e.span().and_then(|s| key_at(&text, s.start)) {
                    // A key that no parameter sets comes from [set] or the base scene: the same
                    // problem at every point, reported once, with its path there.
                    Some(path) if !file.parameters.iter().any(|p| under(&path, &p.key) || under(&p.key, &path)) => {
                        let line = if in_table(&file.set, &path) {
                            format!("set.{path}: {}", e.message())
                        } else {
                            format!("base_scene = {}: {path}: {}", base_path.display(), e.message())
                        };
                        if !problems.contains(&line) {
                            problems.push(line);
                        }
                    }
                    Some(path) => problems.push(format!("{origin}: {path}: {}", e.message())),
                    None => problems.push(format!("{origin}: {}", e.message())),
                },
            }
        }
        if !problems.is_empty() {
            return err(format!("{} problem(s) in the sweep:\n{}", problems.len(), problems.join("\n")));
        }
        let plan = Plan { file, points, specimen };
        let mut seen = std::collections::BTreeSet::new();
        for p in &plan.points {
            for k in 0..plan.file.realizations {
                if !seen.insert(plan.seed(p.index, k)) {
                    return err(format!("seed = {}: two runs draw the same seed; choose another", plan.file.seed));
                }
            }
        }
        Ok(plan)
    }

    pub fn seed(&self, point: usize, realization: usize) -> u64 {
        realization_seed(self.file.seed, point, realization)
    }

    /// The scene of one realization: the point's scene with its seed, rotated for a specimen.
    pub fn scene(&self, point: &Point, realization: usize) -> (Scene, String) {
        let mut scene = point.scene.clone();
        scene.seed = self.seed(point.index, realization);
        scene.name = format!("{}/{}/r{realization}", point.scene.name, point.id);
        let mut tree = point.scene_tree.clone();
        tree.insert("seed".into(), toml::Value::Integer(scene.seed as i64));
        tree.insert("name".into(), toml::Value::String(scene.name.clone()));
        if self.specimen {
            scene.particles.random_rotation = true;
            let _ = set_dotted(&mut tree, "particles.random_rotation", toml::Value::Boolean(true));
        }
        let text = toml::to_string(&tree).unwrap_or_default();
        (scene, text)
    }

    /// Builds the scene of each given point (realization 0: its seed and rotation) and reports
    /// every failure at once. A build makes checks that parsing and validation cannot (the
    /// specimen and its hash, the overlaps at t = 0, the critical time step); without this, a bad
    /// point would fail only when its first run started, after the earlier points had run.
    pub fn check_builds<'a>(&self, points: impl IntoIterator<Item = &'a Point>) -> Result<()> {
        let mut problems = Vec::new();
        for p in points {
            if let Err(e) = crate::scene::build(&self.scene(p, 0).0) {
                let list: Vec<String> = e.0.iter().map(ToString::to_string).collect();
                problems.push(format!("point {} ({}): {}", p.id, describe(&p.values), list.join("; ")));
            }
        }
        if problems.is_empty() {
            Ok(())
        } else {
            err(format!("{} problem(s) in the sweep:\n{}", problems.len(), problems.join("\n")))
        }
    }

    /// The number of runs.
    pub fn total_runs(&self) -> usize {
        self.points.len() * self.file.realizations
    }

    /// The JSON of `plan.json`: points, values, seeds and a hash of each point's scene.
    pub fn to_json(&self) -> serde_json::Value {
        let points: Vec<serde_json::Value> = self
            .points
            .iter()
            .map(|p| {
                let values: serde_json::Map<String, serde_json::Value> = p
                    .values
                    .iter()
                    .map(|(k, v)| (k.clone(), serde_json::to_value(v).unwrap_or(serde_json::Value::Null)))
                    .collect();
                let seeds: Vec<u64> = (0..self.file.realizations).map(|k| self.seed(p.index, k)).collect();
                // toml::Table is sorted by key, so the text (and the hash) is deterministic.
                let scene = toml::to_string(&p.scene_tree).unwrap_or_default();
                let scene_hash = crate::specimen::file::hash_string(crate::hash::fnv1a64(scene.as_bytes()));
                serde_json::json!({"index": p.index, "id": p.id, "values": values, "seeds": seeds, "scene_hash": scene_hash})
            })
            .collect();
        serde_json::json!({
            "seed_formula": "splitmix64(splitmix64(splitmix64(seed) ^ point_index) ^ realization_index) >> 1",
            "scene_hash_of": "the point's scene as TOML text (base scene, then [set], then the point's values; \
                              before each realization's seed, name and rotation)",
            "seed": self.file.seed,
            "realizations": self.file.realizations,
            "random_rotation": self.specimen,
            "points": points,
        })
    }
}

/// The folder of a finished run.
pub fn run_dir(out: &Path, point: &Point, realization: usize) -> PathBuf {
    out.join("runs").join(&point.id).join(format!("r{realization}"))
}

/// The temporary folder of a run in progress.
pub fn tmp_dir(out: &Path, point: &Point, realization: usize) -> PathBuf {
    out.join("runs").join(&point.id).join(format!("r{realization}.tmp"))
}

/// Whether a run folder holds a finished run: renamed from its temporary, with summary.json and
/// a `run.status.json` that says `finished` (folders of older versions have no status file).
pub fn is_finished(dir: &Path) -> bool {
    dir.join("summary.json").is_file()
        && match crate::run::RunStatus::read(dir) {
            Some(s) => s.state == crate::run::RunState::Finished,
            None => !dir.join(crate::run::STATUS_FILE).exists(),
        }
}

/// Options of [`run_sweep`].
#[derive(Clone, Debug, Default)]
pub struct SweepOptions {
    /// Realizations run at once, 1 … threads (each gets threads/jobs worker threads).
    pub jobs: usize,
    /// Total worker threads shared by the jobs (0: rayon's current pool size).
    pub threads: usize,
    /// Show the overall progress bar.
    pub progress: bool,
    /// Set to stop after the runs in progress (each ends gracefully; it is redone on restart).
    pub interrupt: Option<Arc<AtomicBool>>,
    /// Run only the realizations of this point (a Slurm array task, [`slurm`]).
    pub only_point: Option<usize>,
}

/// What [`run_sweep`] did.
#[derive(Clone, Debug, Default)]
pub struct SweepReport {
    pub total: usize,
    /// Finished runs found on start and skipped.
    pub skipped: usize,
    /// Runs done now.
    pub ran: usize,
    /// Unfinished temporaries removed (those without a checkpoint to resume from).
    pub removed_temporaries: usize,
    /// Unfinished runs continued from their checkpoint (`run::resume`) instead of redone.
    pub resumed: usize,
    /// Runs that failed: (run folder, reason). They are redone on restart.
    pub failed: Vec<(PathBuf, String)>,
    pub interrupted: bool,
    pub wall_time_s: f64,
}

/// Claims an output folder for a plan: creates `OUT/runs/` and writes `OUT/plan.json`, or checks
/// that the one there is this plan's (a restart, or another array task of the same sweep).
pub fn claim_out(plan: &Plan, out: &Path) -> Result<()> {
    let io = |p: &Path, e: std::io::Error| SweepError(format!("{}: {e}", p.display()));
    std::fs::create_dir_all(out.join("runs")).map_err(|e| io(out, e))?;
    let plan_json = serde_json::to_string_pretty(&plan.to_json()).expect("plan JSON");
    let plan_path = out.join("plan.json");
    match std::fs::read_to_string(&plan_path) {
        Ok(old) if old != plan_json => err(format!(
            "{}: the output folder holds another sweep (its plan.json differs: {}); expected the same sweep \
             file, [set] and base scene as its runs, or a fresh --out",
            out.display(),
            plan_differences(&old, &plan.to_json()).join("; ")
        )),
        Ok(_) => Ok(()),
        // Array tasks may start together: each writes the same text through its own temporary.
        Err(_) => slurm::write_atomic(&plan_path, &plan_json),
    }
}

/// What differs between the text of an old plan.json and a plan's JSON, for the refusal.
fn plan_differences(old: &str, new: &serde_json::Value) -> Vec<String> {
    let Ok(old) = serde_json::from_str::<serde_json::Value>(old) else {
        return vec!["it is not valid JSON".into()];
    };
    let few = |ids: &[String]| {
        let more = if ids.len() > 3 { format!(" and {} more", ids.len() - 3) } else { String::new() };
        format!("{}{more}", ids[..ids.len().min(3)].join(", "))
    };
    let mut out = Vec::new();
    for key in ["seed", "realizations", "random_rotation"] {
        if old[key] != new[key] {
            out.push(format!("{key} = {} there, {} now", old[key], new[key]));
        }
    }
    let none = Vec::new();
    let (a, b) = (old["points"].as_array().unwrap_or(&none), new["points"].as_array().unwrap_or(&none));
    let id = |p: &serde_json::Value| p["id"].as_str().unwrap_or("?").to_string();
    let differ = |field: &str| -> Vec<String> {
        a.iter().zip(b).filter(|(x, y)| x[field] != y[field]).map(|(x, _)| id(x)).collect()
    };
    if a.len() != b.len() || !differ("id").is_empty() {
        let (x, y): (Vec<String>, Vec<String>) = (a.iter().map(id).collect(), b.iter().map(id).collect());
        out.push(format!("other points ({} there: {}; {} now: {})", x.len(), few(&x), y.len(), few(&y)));
    } else {
        for (field, what) in [("values", "the values"), ("seeds", "the seeds")] {
            let d = differ(field);
            // Other seeds follow from another seed or count of realizations, named above.
            if !d.is_empty() && (field != "seeds" || out.is_empty()) {
                out.push(format!("{what} of point(s) {}", few(&d)));
            }
        }
        if a.iter().any(|p| p["scene_hash"].is_null()) {
            out.push(
                "it records no scene per point (an older sonofrag wrote it; if the base scene and [set] are \
                 unchanged since its runs, remove plan.json and run again)"
                    .into(),
            );
        } else {
            let d = differ("scene_hash");
            if !d.is_empty() {
                out.push(format!(
                    "the scene of point(s) {} (the sweep file's [set] or the base scene changed)",
                    few(&d)
                ));
            }
        }
    }
    if out.is_empty() {
        out.push("its text".into());
    }
    out
}

/// Runs every unfinished realization of a plan into `out` (see the module docs for the layout).
pub fn run_sweep(plan: &Plan, out: &Path, options: &SweepOptions) -> Result<SweepReport> {
    let io = |p: &Path, e: std::io::Error| SweepError(format!("{}: {e}", p.display()));
    // Every check before OUT is claimed: a refused command leaves no plan.json or runs/ behind.
    let threads = if options.threads == 0 { rayon::current_num_threads() } else { options.threads };
    if !(1..=threads).contains(&options.jobs) {
        return err(format!(
            "--jobs = {}: allowed 1 to {threads}, the worker threads (--threads): each of the J runs at \
             once gets threads/J of them",
            options.jobs
        ));
    }
    if let Some(i) = options.only_point
        && i >= plan.points.len()
    {
        return err(format!(
            "--point = {i}: allowed 0 to {} (the sweep has {} points)",
            plan.points.len().saturating_sub(1),
            plan.points.len()
        ));
    }
    let selected = plan.points.iter().filter(|p| options.only_point.is_none_or(|i| i == p.index));
    // A restart does not build again the points whose runs are all finished.
    plan.check_builds(selected.clone().filter(|p| finished_runs(plan, out, p).len() < plan.file.realizations))?;
    claim_out(plan, out)?;
    let start = std::time::Instant::now();
    let total = if options.only_point.is_some() { plan.file.realizations } else { plan.total_runs() };
    let mut report = SweepReport { total, ..Default::default() };
    let mut pending = Vec::new();
    for p in selected {
        for k in 0..plan.file.realizations {
            let tmp = tmp_dir(out, p, k);
            // A killed or interrupted run with a checkpoint is continued (run_one), not redone.
            if tmp.exists() && !crate::run::checkpoint::path(&tmp).is_file() {
                std::fs::remove_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
                report.removed_temporaries += 1;
            }
            if is_finished(&run_dir(out, p, k)) {
                report.skipped += 1;
            } else {
                pending.push((p, k));
            }
        }
    }
    let jobs = options.jobs.min(pending.len().max(1));
    let per_job = (threads / jobs).max(1);
    let bar = if options.progress {
        indicatif::ProgressBar::new(report.total as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} runs, ETA {eta_precise} {msg}",
        )
        .expect("template")
        .progress_chars("=> "),
    );
    bar.set_position(report.skipped as u64);
    bar.reset_eta();
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<(PathBuf, std::result::Result<bool, String>)>> = Mutex::new(Vec::new());
    let interrupted = AtomicBool::new(false);
    std::thread::scope(|s| {
        for _ in 0..jobs {
            s.spawn(|| {
                let pool = match rayon::ThreadPoolBuilder::new().num_threads(per_job).build() {
                    Ok(p) => p,
                    Err(e) => {
                        results.lock().unwrap().push((out.to_path_buf(), Err(format!("thread pool: {e}"))));
                        return;
                    }
                };
                loop {
                    if options.interrupt.as_ref().is_some_and(|f| f.load(Ordering::Relaxed)) {
                        interrupted.store(true, Ordering::Relaxed);
                        return;
                    }
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&(point, k)) = pending.get(i) else { return };
                    let r = pool.install(|| run_one(plan, point, k, out, options.interrupt.clone()));
                    if matches!(&r, Err(e) if e == INTERRUPTED) {
                        interrupted.store(true, Ordering::Relaxed);
                    }
                    bar.inc(1);
                    bar.set_message(format!("{}/r{k}", point.id));
                    results.lock().unwrap().push((run_dir(out, point, k), r));
                }
            });
        }
    });
    bar.finish_and_clear();
    for (dir, r) in results.into_inner().unwrap() {
        match r {
            Ok(resumed) => {
                report.ran += 1;
                report.resumed += resumed as usize;
            }
            Err(e) if e == INTERRUPTED => {}
            Err(e) => report.failed.push((dir, e)),
        }
    }
    report.failed.sort_by(|a, b| a.0.cmp(&b.0));
    report.interrupted = interrupted.load(Ordering::Relaxed);
    report.wall_time_s = start.elapsed().as_secs_f64();
    Ok(report)
}

const INTERRUPTED: &str = "interrupted";

/// Runs one realization into its temporary folder (continuing it from its checkpoint when an
/// earlier attempt left one), and renames it to its final name once complete. The summary's file
/// list is rewritten to the final paths before the rename. `Ok(true)`: it was resumed.
fn run_one(
    plan: &Plan,
    point: &Point,
    k: usize,
    out: &Path,
    interrupt: Option<Arc<AtomicBool>>,
) -> std::result::Result<bool, String> {
    let (scene, text) = plan.scene(point, k);
    let tmp = tmp_dir(out, point, k);
    let dir = run_dir(out, point, k);
    if dir.exists() {
        // An unfinished final folder cannot arise from this code; keep whatever is there.
        return Err(format!("{} exists without summary.json; move it away", dir.display()));
    }
    let options = crate::run::RunOptions {
        out_dir: Some(tmp.clone()),
        progress: false,
        outputs: None,
        scene_toml: Some(text),
        interrupt,
        // The temporary folder was removed before this run started (`run_sweep`).
        force: false,
    };
    let mut resumed = false;
    let summary = if crate::run::checkpoint::path(&tmp).is_file() {
        match crate::run::resume(&tmp, &options) {
            Ok(s) => {
                resumed = true;
                s
            }
            Err(e) => {
                // A checkpoint that cannot be used costs the run, never the sweep: start over.
                eprintln!("warning: {}: {e}; running it again from the start", tmp.display());
                std::fs::remove_dir_all(&tmp).map_err(|e| format!("{}: {e}", tmp.display()))?;
                crate::run::run(&scene, &options).map_err(|e| e.to_string())?
            }
        }
    } else {
        crate::run::run(&scene, &options).map_err(|e| e.to_string())?
    };
    if summary.end_reason == crate::run::EndReason::Interrupted {
        return Err(INTERRUPTED.into());
    }
    if !summary.stage_faults.is_empty() {
        return Err(format!("stage faults: {}", summary.stage_faults.join("; ")));
    }
    let mut json = serde_json::to_value(&summary).map_err(|e| e.to_string())?;
    let files: Vec<PathBuf> =
        summary.files.iter().map(|f| f.strip_prefix(&tmp).map(|r| dir.join(r)).unwrap_or(f.clone())).collect();
    json["files"] = serde_json::to_value(files).map_err(|e| e.to_string())?;
    let summary_path = tmp.join("summary.json");
    let w = tmp.join("summary.json.tmp");
    std::fs::write(&w, serde_json::to_string_pretty(&json).expect("summary JSON")).map_err(|e| e.to_string())?;
    std::fs::rename(&w, &summary_path).map_err(|e| e.to_string())?;
    std::fs::rename(&tmp, &dir).map_err(|e| format!("{} → {}: {e}", tmp.display(), dir.display()))?;
    Ok(resumed)
}

/// The finished run folders of a point, in realization order.
pub fn finished_runs(plan: &Plan, out: &Path, point: &Point) -> Vec<PathBuf> {
    (0..plan.file.realizations).map(|k| run_dir(out, point, k)).filter(|d| is_finished(d)).collect()
}
