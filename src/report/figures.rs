//! The report's figures, tables and trend statements, built from a [`Study`] (the input sweeps
//! sorted into their roles). Each figure function returns the figure (or none), the Markdown text
//! that goes under it and the lines saying what was skipped and why.

use std::path::{Path, PathBuf};

use super::Result;
use super::data::{AMPLITUDE, PERIOD, Stat, Sweep, SweepPoint, VELOCITY, display_unit, display_value, read_table};
use super::plot::{Axis, Cell, ColourPanel, Dot, Figure, LinePanel, Panel, Series, XyErr};
use crate::sweep::aggregate::stats;

/// The input sweeps by role.
pub struct Study<'a> {
    pub sweeps: &'a [Sweep],
    /// Sweeps over the impact velocity whose plates do not vibrate.
    pub statics: Vec<&'a Sweep>,
    /// Sweeps over the vibration period.
    pub vibrations: Vec<&'a Sweep>,
    /// Any other sweep with a numeric parameter (drawn against its last parameter).
    pub others: Vec<&'a Sweep>,
    /// Energy-transfer sweeps ([`super::fig2::is_energy_transfer`]): drawn in Fig. 2a only.
    pub energy_transfers: Vec<&'a Sweep>,
}

/// A point chosen for the per-run figures (Figs. 6, 7) and its caption.
#[derive(Clone, Copy)]
pub struct Featured<'a> {
    pub sweep: &'a Sweep,
    pub point: &'a SweepPoint,
}

impl Featured<'_> {
    pub fn label(&self) -> String {
        let s = self.sweep;
        let v = s.velocity(self.point);
        let mut parts = vec![format!("v_i = {} m/s", super::plot::tick_label(v))];
        if s.vibrating(self.point) {
            for key in [AMPLITUDE, PERIOD] {
                if s.has_parameter(key) {
                    parts.push(format!(
                        "{} = {}",
                        super::data::short_name(key),
                        display_value(key, s.param(self.point, key))
                    ));
                }
            }
        } else {
            parts.push("static plate".into());
        }
        parts.join(", ")
    }
}

impl<'a> Study<'a> {
    pub fn new(sweeps: &'a [Sweep]) -> Self {
        let mut st = Study {
            sweeps,
            statics: Vec::new(),
            vibrations: Vec::new(),
            others: Vec::new(),
            energy_transfers: Vec::new(),
        };
        for s in sweeps {
            if super::fig2::is_energy_transfer(s) {
                st.energy_transfers.push(s);
            } else if s.has_parameter(PERIOD) {
                st.vibrations.push(s);
            } else if s.has_parameter(VELOCITY) && !s.points.iter().any(|p| s.vibrating(p)) {
                st.statics.push(s);
            } else if s.x_parameter().is_some() {
                st.others.push(s);
            }
        }
        st
    }

    /// Whether any sweep is for the fragmentation figures (4, 6, 7, 8, energy balance, trends):
    /// a study of energy-transfer sweeps alone has none.
    pub fn has_fragmentation(&self) -> bool {
        !(self.statics.is_empty() && self.vibrations.is_empty() && self.others.is_empty())
    }

    /// The "medium" period of a vibration sweep: the median of its distinct periods (12 µs of
    /// 4, 12, 40 µs; the seed's w_t = 12 µs is its highlighted case, model.md §9).
    pub fn medium_period(s: &Sweep) -> f64 {
        let mut ps: Vec<f64> = s.points.iter().map(|p| s.param(p, PERIOD)).filter(|v| v.is_finite()).collect();
        ps.sort_by(f64::total_cmp);
        ps.dedup();
        ps.get(ps.len() / 2).copied().unwrap_or(f64::NAN)
    }

    /// The vibrating point of the per-run figures: the largest amplitude at the medium period.
    pub fn featured_vibrating(&self) -> Option<Featured<'a>> {
        let s = *self.vibrations.first()?;
        let mid = Self::medium_period(s);
        let amax = Self::max_amplitude(s);
        let point = s
            .points
            .iter()
            .filter(|p| s.vibrating(p) && !p.runs.is_empty())
            .filter(|p| !s.has_parameter(AMPLITUDE) || s.param(p, AMPLITUDE) == amax)
            .min_by(|a, b| (s.param(a, PERIOD) - mid).abs().total_cmp(&(s.param(b, PERIOD) - mid).abs()))?;
        Some(Featured { sweep: s, point })
    }

    fn max_amplitude(s: &Sweep) -> f64 {
        s.points.iter().map(|p| s.param(p, AMPLITUDE)).filter(|v| v.is_finite()).fold(f64::NAN, f64::max)
    }

    /// The static point of the per-run figures: a non-vibrating point of the vibration sweep
    /// (amplitude 0) at the medium period, else the static sweep's point nearest in velocity to
    /// the vibration sweep (or to 145 m/s, the seed's velocity).
    pub fn featured_static(&self) -> Option<Featured<'a>> {
        if let Some(&s) = self.vibrations.first() {
            let mid = Self::medium_period(s);
            if let Some(point) = s
                .points
                .iter()
                .filter(|p| !s.vibrating(p) && !p.runs.is_empty())
                .min_by(|a, b| (s.param(a, PERIOD) - mid).abs().total_cmp(&(s.param(b, PERIOD) - mid).abs()))
            {
                return Some(Featured { sweep: s, point });
            }
        }
        let target = self.vibration_velocity().unwrap_or(145.0);
        let s = *self.statics.first()?;
        let point = s
            .points
            .iter()
            .filter(|p| !p.runs.is_empty())
            .min_by(|a, b| (s.velocity(a) - target).abs().total_cmp(&(s.velocity(b) - target).abs()))?;
        Some(Featured { sweep: s, point })
    }

    /// The impact velocity of the vibration sweep (its first point's).
    pub fn vibration_velocity(&self) -> Option<f64> {
        let s = self.vibrations.first()?;
        let v = s.velocity(s.points.first()?);
        v.is_finite().then_some(v)
    }

    /// N_f (or another metric) of a static plate at the vibration sweep's velocity, pooled over
    /// the sweep's non-vibrating points, or else the static sweep's point at that velocity
    /// (within 0.5 m/s). With the source described.
    pub fn static_reference(&self, metric: &str) -> Option<(Stat, String)> {
        let s = *self.vibrations.first()?;
        let refs: Vec<&SweepPoint> = s.points.iter().filter(|p| !s.vibrating(p)).collect();
        if !refs.is_empty() {
            let pooled = pool(&refs.iter().map(|p| s.stat(p, metric)).collect::<Vec<_>>());
            let ids: Vec<&str> = refs.iter().map(|p| p.id.as_str()).collect();
            return Some((pooled, format!("the amplitude-0 points of {} pooled ({})", s.name, ids.join(", "))));
        }
        let v = self.vibration_velocity()?;
        for st in &self.statics {
            if let Some(p) = st.points.iter().find(|p| (st.velocity(p) - v).abs() < 0.5) {
                return Some((st.stat(p, metric), format!("{} point {}", st.name, p.id)));
            }
        }
        None
    }
}

/// Statistics of several groups pooled into one (the groups are realizations of the same
/// physical case, e.g. a zero-amplitude plate at several periods): the total count, the weighted
/// mean and the sample standard deviation of all values, from each group's n, mean and std.
pub fn pool(groups: &[Stat]) -> Stat {
    let g: Vec<&Stat> = groups.iter().filter(|s| s.mean.is_finite() && s.n > 0.0).collect();
    let n: f64 = g.iter().map(|s| s.n).sum();
    if n == 0.0 {
        return Stat { mean: f64::NAN, std: f64::NAN, sem: f64::NAN, n: 0.0 };
    }
    let mean = g.iter().map(|s| s.n * s.mean).sum::<f64>() / n;
    // Σ (n_i − 1) s_i² + n_i (m_i − m)²: the sum of squared deviations of all values.
    let ss: f64 = g
        .iter()
        .map(|s| (s.n - 1.0) * if s.std.is_finite() { s.std * s.std } else { 0.0 } + s.n * (s.mean - mean).powi(2))
        .sum();
    let std = if n > 1.0 { (ss / (n - 1.0)).sqrt() } else { f64::NAN };
    Stat { mean, std, sem: std / n.sqrt(), n }
}

/// A number with three significant digits (scientific outside 0.01–10⁴).
pub fn num(v: f64) -> String {
    if !v.is_finite() {
        return "–".into();
    }
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if !(0.01..1e4).contains(&a) {
        return format!("{v:.2e}");
    }
    let decimals = (2 - a.log10().floor() as i32).max(0) as usize;
    format!("{v:.decimals$}")
}

/// `mean ± sem`, or the mean alone when the standard error is undefined (one realization).
pub fn pm(s: Stat) -> String {
    if s.sem.is_finite() { format!("{} ± {}", num(s.mean), num(s.sem)) } else { num(s.mean) }
}

/// One figure: the figure (file stem and drawing) if any data, the text under it, what was
/// skipped.
pub type FigOut = Result<(Option<(String, Figure)>, String, Vec<String>)>;

const PANEL: (u32, u32) = (470, 330);

/// A column of a metric grid: a sweep, or a note where the role has no sweep.
enum GridCol<'a> {
    Sweep(&'a Sweep),
    Missing(String),
}

/// The columns of Figs. 4, 8 (c, d) and the energy figure: the static sweeps (or a note), the
/// vibration sweeps (or a note), then any other sweep.
fn grid_columns<'a>(s: &Study<'a>, what: &str, skipped: &mut Vec<String>) -> Vec<GridCol<'a>> {
    let mut cols: Vec<GridCol> = s.statics.iter().map(|w| GridCol::Sweep(w)).collect();
    if s.statics.is_empty() {
        let note =
            format!("{what} against impact velocity (static plate): no static sweep over {VELOCITY} among the inputs");
        skipped.push(note.clone());
        cols.push(GridCol::Missing(note));
    }
    cols.extend(s.vibrations.iter().map(|w| GridCol::Sweep(w)));
    if s.vibrations.is_empty() {
        let note = format!("{what} against period (vibrating plate): no sweep over {PERIOD} among the inputs");
        skipped.push(note.clone());
        cols.push(GridCol::Missing(note));
    }
    cols.extend(s.others.iter().map(|w| GridCol::Sweep(w)));
    cols
}

/// The axis of a sweep's x parameter, with its display unit.
fn x_axis(key: &str) -> (Axis, f64) {
    let (scale, unit) = display_unit(key);
    let name = super::data::short_name(key);
    let label = if unit.is_empty() { format!("{name} [1]") } else { format!("{name} [{unit}]") };
    // Periods span decades (1 to 40 µs): a log axis, as the seed's Fig. 4 right column.
    let axis = if key == PERIOD { Axis::log(label) } else { Axis::linear(label) };
    (axis, scale)
}

/// Rows of metrics (`analysis_summary` columns) × columns of sweeps: mean ± standard error
/// against the sweep's x parameter, one curve per value of the other parameters.
fn metric_grid(cols: &[GridCol], metrics: &[(&str, &str, bool)]) -> Vec<Panel> {
    let mut panels = Vec::new();
    for (row, &(metric, label, log)) in metrics.iter().enumerate() {
        for col in cols {
            let sweep = match col {
                GridCol::Sweep(s) => *s,
                GridCol::Missing(note) => {
                    panels.push(Panel::Note(if row == 0 { note.clone() } else { String::new() }));
                    continue;
                }
            };
            let Some(xkey) = sweep.x_parameter() else { continue };
            let (x, scale) = x_axis(xkey);
            let series = sweep
                .curves()
                .into_iter()
                .map(|(name, pts)| {
                    let points = pts
                        .iter()
                        .map(|p| {
                            let st = sweep.stat(p, metric);
                            XyErr { x: sweep.param(p, xkey) * scale, y: st.mean, y_err: st.sem }
                        })
                        .collect();
                    Series::with_errors(name, points)
                })
                .collect();
            let y = if log { Axis::log(label) } else { Axis::linear(label) };
            panels
                .push(Panel::Lines(LinePanel { title: format!("{} – {}", short(label), sweep.name), x, y, series }));
        }
    }
    panels
}

/// The quantity of an axis label without its unit.
fn short(label: &str) -> &str {
    label.split(" [").next().unwrap_or(label)
}

/// Every figure, in report order.
pub fn all(s: &Study) -> Vec<FigOut> {
    vec![fig4(s), fig6_angular(s), fig6_maps(s), fig7(s), fig8(s), energy(s)]
}

/// A figure of metrics (rows) against each sweep's parameter (columns), with the notes of the
/// roles that have no sweep.
fn grid_figure(s: &Study, what: &str, title: &str, metrics: &[(&str, &str, bool)]) -> (Figure, Vec<String>) {
    let mut skipped = Vec::new();
    let cols = grid_columns(s, what, &mut skipped);
    let fig = Figure { title: title.into(), columns: cols.len(), panel_px: PANEL, panels: metric_grid(&cols, metrics) };
    (fig, skipped)
}

fn fig4(s: &Study) -> FigOut {
    let metrics = [
        ("m_max", "M_max/M_tot [1]", true),
        ("m_second", "M_2nd/M_tot [1]", true),
        ("mean_mass", "M_2/M_1 [1]", true),
        ("fragments", "N_f [1]", false),
    ];
    let title = "Fig. 4: largest, second-largest and mean fragment mass, fragment number";
    let (fig, skipped) = grid_figure(s, "Fig. 4", title, &metrics);
    let text = "Fig. 4 (seed Fig. 4). Rows: the largest fragment M_max, the second largest M_2nd (both \
                over the specimen mass), the mean fragment mass M_2/M_1 (moments without the largest \
                fragment, model.md §8) and the fragment number N_f at the end of the run. Columns: \
                against the impact velocity on a static plate, and against the period w_t (one curve \
                per amplitude a; a = 0 is a plate at rest) on a vibrating plate. Points are means over \
                the realizations, error bars one standard error.\n\n";
    Ok((Some(("fig4".into(), fig)), text.into(), skipped))
}

/// Per-bin mean and standard error over a point's runs of one angular table, per window.
struct Angular {
    /// (window end \[s], curve of (bin centre \[deg], mean, sem)).
    windows: Vec<(f64, Vec<XyErr>)>,
}

fn angular(point: &SweepPoint, table: &str, value: &str, theta: (&str, &str)) -> Option<Angular> {
    let tables: Vec<_> = point
        .runs
        .iter()
        .filter_map(|r| read_table(&crate::run::tables_dir(r).join(format!("{table}.parquet"))).ok())
        .collect();
    let first = tables.first()?;
    let key = |t: &super::data::Table, k: usize| -> Option<(u64, u64)> {
        // (window, bin) identity: the window index and the lower bin edge in µrad.
        Some((t.num("window")?[k] as u64, (t.num(theta.0)?[k] * 1e6).round() as u64))
    };
    let cumulative = |t: &super::data::Table, k: usize| t.text("scope").is_some_and(|s| s[k] == "cumulative");
    let mut windows: Vec<(u64, f64, Vec<XyErr>)> = Vec::new();
    for k in 0..first.rows {
        if !cumulative(first, k) {
            continue;
        }
        let (w, _) = key(first, k)?;
        let (lo, hi) = (first.num(theta.0)?[k], first.num(theta.1)?[k]);
        let id = key(first, k);
        let values: Vec<f64> = tables
            .iter()
            .filter_map(|t| {
                (0..t.rows).find(|&j| cumulative(t, j) && key(t, j) == id).map(|j| t.num(value).unwrap()[j])
            })
            .collect();
        let (mean, _, sem) = stats(&values);
        let t_end = first.num("t_end_s")?[k];
        let point = XyErr { x: 0.5 * (lo + hi).to_degrees(), y: mean, y_err: sem };
        match windows.iter_mut().find(|x| x.0 == w) {
            Some(x) => x.2.push(point),
            None => windows.push((w, t_end, vec![point])),
        }
    }
    windows.sort_by_key(|w| w.0);
    Some(Angular { windows: windows.into_iter().map(|(_, t, c)| (t, c)).collect() })
}

/// At most `n` of the windows, evenly spaced, the last always included.
fn pick_windows<T: Clone>(all: &[T], n: usize) -> Vec<T> {
    if all.len() <= n {
        return all.to_vec();
    }
    (0..n).map(|k| all[((k + 1) * all.len()) / n - 1].clone()).collect()
}

fn featured_points<'a>(s: &Study<'a>, skipped: &mut Vec<String>, what: &str) -> Vec<Featured<'a>> {
    let mut out = Vec::new();
    match s.featured_static() {
        Some(f) => out.push(f),
        None => skipped.push(format!("{what}, static plate: no static point with a finished run among the inputs")),
    }
    match s.featured_vibrating() {
        Some(f) => out.push(f),
        None => {
            skipped.push(format!("{what}, vibrating plate: no vibration sweep with a finished run among the inputs"))
        }
    }
    out
}

fn fig6_angular(s: &Study) -> FigOut {
    let mut skipped = Vec::new();
    let featured = featured_points(s, &mut skipped, "Fig. 6a");
    let mut panels = Vec::new();
    let rows = [
        ("azimuthal_correlation", "g", "g(θ) [1]", "θ, azimuth separation [deg]", ("theta_lo_rad", "theta_hi_rad")),
        (
            "polar_orientation",
            "ratio_to_initial",
            "broken/initial density [1]",
            "θ to the impact axis [deg]",
            ("theta_lo_rad", "theta_hi_rad"),
        ),
    ];
    for (table, value, ylabel, xlabel, theta) in rows {
        for f in &featured {
            match angular(f.point, table, value, theta) {
                Some(a) if !a.windows.is_empty() => {
                    let series = pick_windows(&a.windows, 5)
                        .into_iter()
                        .enumerate()
                        .map(|(k, (t, c))| {
                            Series::with_errors(format!("t < {} µs", super::plot::tick_label(t * 1e6)), c).colour(k)
                        })
                        .collect();
                    panels.push(Panel::Lines(LinePanel {
                        title: format!("{} – {}", table.replace('_', " "), f.label()),
                        x: Axis::linear(xlabel),
                        y: Axis::linear(ylabel),
                        series,
                    }));
                }
                _ => {
                    let note = format!("Fig. 6a: {}: no {table} table in its runs", f.point.id);
                    skipped.push(note.clone());
                    panels.push(Panel::Note(note));
                }
            }
        }
    }
    if panels.is_empty() {
        return Ok((None, String::new(), skipped));
    }
    let fig = Figure {
        title: "Fig. 6a: evolution of the angular distribution of broken beams".into(),
        columns: featured.len().max(1),
        panel_px: PANEL,
        panels,
    };
    let names: Vec<String> = featured.iter().map(|f| format!("{} ({})", f.label(), f.point.id)).collect();
    let text = format!(
        "Fig. 6a (seed Fig. 6a): broken beams cumulated up to successive times t, for {}. Top: the \
         azimuthal pair correlation g(θ) of broken-beam midpoints about the impact axis (1 for \
         uncorrelated azimuths; peaks mark the spacing of meridional cracks). Bottom: the polar \
         orientation of broken-beam axes against the impact axis, over that of all initial beams \
         (1 for no preferred orientation). Means over the realizations, error bars one standard \
         error.\n\n",
        names.join(" and ")
    );
    Ok((Some(("fig6a".into(), fig)), text, skipped))
}

/// The damage map of a point pooled over its runs, as cells in mm, with the bin edges from the
/// first run's `damage_map` (every realization shares them, see `pool_damage_maps`).
fn damage_cells(sweep: &Sweep, p: &SweepPoint) -> Option<Vec<Cell>> {
    let pooled = read_table(&sweep.aggregate_dir(p).join("damage_map_pooled.parquet")).ok()?;
    let edges = read_table(&sweep.first_run_tables(p)?.join("damage_map.parquet")).ok()?;
    let (er, eh) = (edges.num("r_bin")?, edges.num("h_bin")?);
    let (r0, r1, h0, h1) = (edges.num("r_lo_m")?, edges.num("r_hi_m")?, edges.num("h_lo_m")?, edges.num("h_hi_m")?);
    let (pr, ph, d) = (pooled.num("r_bin")?, pooled.num("h_bin")?, pooled.num("damage")?);
    let cells = (0..pooled.rows)
        .filter_map(|k| {
            let j = (0..edges.rows).find(|&j| er[j] == pr[k] && eh[j] == ph[k])?;
            Some(Cell { x0: r0[j] * 1e3, x1: r1[j] * 1e3, y0: h0[j] * 1e3, y1: h1[j] * 1e3, value: d[k] })
        })
        .collect();
    Some(cells)
}

fn fig6_maps(s: &Study) -> FigOut {
    let mut skipped = Vec::new();
    let mut chosen: Vec<Featured> = Vec::new();
    let what;
    if let Some(&v) = s.vibrations.first() {
        if let Some(f) = s.featured_static() {
            chosen.push(f);
        }
        let amax = Study::max_amplitude(v);
        let mut pts: Vec<&SweepPoint> = v
            .points
            .iter()
            .filter(|p| v.vibrating(p) && (!v.has_parameter(AMPLITUDE) || v.param(p, AMPLITUDE) == amax))
            .collect();
        pts.sort_by(|a, b| v.param(a, PERIOD).total_cmp(&v.param(b, PERIOD)));
        chosen.extend(pts.into_iter().map(|point| Featured { sweep: v, point }));
        what = format!(
            "per period at the largest amplitude of {} ({}), with the static plate",
            v.name,
            display_value(AMPLITUDE, amax)
        );
    } else if let Some(&st) = s.statics.first() {
        skipped.push(format!(
            "Fig. 6b per period: no sweep over {PERIOD} among the inputs; the maps are shown per impact velocity instead"
        ));
        chosen.extend(st.points.iter().map(|point| Featured { sweep: st, point }));
        what = format!("per impact velocity of {}", st.name);
    } else {
        skipped.push("Fig. 6b: neither a static nor a vibration sweep among the inputs".into());
        return Ok((None, String::new(), skipped));
    }
    let maps: Vec<(Featured, Option<Vec<Cell>>)> =
        chosen.into_iter().map(|f| (f, damage_cells(f.sweep, f.point))).collect();
    // One colour scale for all maps so that they compare.
    let vmax = maps
        .iter()
        .flat_map(|(_, c)| c.iter().flatten().map(|c| c.value))
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max);
    let mut panels = Vec::new();
    for (f, cells) in maps {
        match cells {
            Some(cells) => panels.push(Panel::Colour(ColourPanel {
                title: f.label(),
                x: Axis::linear("r, distance from the impact axis [mm]"),
                y: Axis::linear("h, height above the plate [mm]"),
                cells,
                dots: Vec::new(),
                value_label: "damage [1]".into(),
                value_range: Some((0.0, if vmax > 0.0 { vmax } else { 1.0 })),
            })),
            None => {
                let note = format!("Fig. 6b: {}: no damage_map_pooled or damage_map table", f.point.id);
                skipped.push(note.clone());
                panels.push(Panel::Note(note));
            }
        }
    }
    let columns = panels.len().clamp(1, 4);
    let fig = Figure {
        title: "Fig. 6b: damage maps (broken/initial beams), pooled over realizations".into(),
        columns,
        panel_px: (400, 330),
        panels,
    };
    let text = format!(
        "Fig. 6b (seed Fig. 6b): the fraction of beams broken at the end in axisymmetric (r, h) bins of \
         their initial midpoints, pooled over each point's realizations (aggregate/<id>/damage_map_pooled), \
         {what}. One colour scale for all panels; white bins hold no beam.\n\n"
    );
    Ok((Some(("fig6b".into(), fig)), text, skipped))
}

/// Most broken beams drawn per panel of Fig. 7 (an SVG circle each); more are thinned by a fixed
/// stride so that the picture stays deterministic.
const FIG7_MAX_DOTS: usize = 20_000;

/// The broken-beam dots of a run and their count, or the note saying why there are none.
type Broken = std::result::Result<(Vec<Dot>, usize), String>;

fn fig7(s: &Study) -> FigOut {
    let mut skipped = Vec::new();
    let featured = featured_points(s, &mut skipped, "Fig. 7");
    // Per featured point: its broken-beam dots and count, or why there are none.
    let mut found: Vec<(Featured, Broken)> = Vec::new();
    for f in &featured {
        let path = f.sweep.first_run_tables(f.point).map(|t| t.join("breaks.parquet"));
        let table = path.as_ref().and_then(|p| read_table(p).ok());
        let cols = table.as_ref().and_then(|t| Some((t.num("mid_x_m")?, t.num("mid_z_m")?, t.num("time_s")?)));
        let entry = match cols {
            Some((x, z, t)) => {
                let stride = x.len().div_ceil(FIG7_MAX_DOTS).max(1);
                let dots = (0..x.len())
                    .step_by(stride)
                    .map(|k| Dot { x: x[k] * 1e3, y: z[k] * 1e3, value: t[k] * 1e6 })
                    .collect();
                Ok((dots, x.len()))
            }
            None => {
                let note = format!(
                    "Fig. 7: {}: its first run has no breaks table (the `parquet` recorder was off)",
                    f.point.id
                );
                skipped.push(note.clone());
                Err(note)
            }
        };
        found.push((*f, entry));
    }
    if found.is_empty() {
        return Ok((None, String::new(), skipped));
    }
    // Equal scales on x and z and one time scale for both panels.
    let (mut x0, mut x1, mut z0, mut z1, mut tmax) =
        (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY, 0.0f64);
    for d in found.iter().filter_map(|(_, e)| e.as_ref().ok()).flat_map(|(d, _)| d.iter()) {
        (x0, x1, z0, z1) = (x0.min(d.x), x1.max(d.x), z0.min(d.y), z1.max(d.y));
        tmax = tmax.max(d.value);
    }
    let half = 0.5 * (x1 - x0).max(z1 - z0) * 1.05;
    let (xc, zc) = (0.5 * (x0 + x1), 0.5 * (z0 + z1));
    let mut lines = Vec::new();
    let mut panels = Vec::new();
    for (f, entry) in found {
        match entry {
            Ok((dots, n)) => {
                lines.push(format!("{} ({}, run r0: {n} broken beams)", f.label(), f.point.id));
                panels.push(Panel::Colour(ColourPanel {
                    title: f.label(),
                    x: Axis::linear("x [mm]").range(xc - half, xc + half),
                    y: Axis::linear("z, height [mm]").range(zc - half, zc + half),
                    cells: Vec::new(),
                    dots,
                    value_label: "failure time [µs]".into(),
                    value_range: Some((0.0, if tmax > 0.0 { tmax } else { 1.0 })),
                }));
            }
            Err(note) => panels.push(Panel::Note(note)),
        }
    }
    let fig = Figure {
        title: "Fig. 7: broken beams coloured by failure time (x–z projection)".into(),
        columns: panels.len().max(1),
        panel_px: (460, 400),
        panels,
    };
    let text = format!(
        "Fig. 7 (seed Fig. 7): the midpoints of all broken beams of one run, where they broke \
         (breaks.parquet: mid_x_m, mid_z_m, time_s), projected on the x–z plane (z is the impact \
         axis), coloured by failure time from dark (first) to light (last): {}. Unlike the seed, \
         single broken beams are not pruned. The run's .rrd (recorder `rerun`) shows the same in 3D.\n\n",
        lines.join("; ")
    );
    Ok((Some(("fig7".into(), fig)), text, skipped))
}

/// F(m) of a point (pooled over realizations) with its τ = 5/3 Åström fit, in one colour; and the
/// fit's status when it failed (then no curve).
fn fmd_series(sweep: &Sweep, p: &SweepPoint, label: String, colour: usize) -> Option<(Vec<Series>, Option<String>)> {
    let dir = sweep.aggregate_dir(p);
    let md = read_table(&dir.join("mass_distribution.parquet")).ok()?;
    let (m, f, sig) = (md.num("m_centre")?, md.num("density")?, md.num("sigma")?);
    let points: Vec<XyErr> =
        (0..md.rows).filter(|&k| f[k] > 0.0).map(|k| XyErr { x: m[k], y: f[k], y_err: sig[k] }).collect();
    if points.is_empty() {
        return None;
    }
    let mut data = Series::with_errors(label, points.clone()).colour(colour);
    data.line = false;
    let mut out = vec![data];
    let (fit, k) = match astrom_row(sweep, p, "tau_fixed") {
        Ok(row) => row,
        Err(why) => return Some((out, Some(why))),
    };
    let status = fit.text("status").map_or("?", |c| c[k].as_str());
    if status != "ok" {
        return Some((out, Some(status.to_string())));
    }
    let get = |name: &str| fit.num(name).map_or(f64::NAN, |c| c[k]);
    let (a, b, t, m0, m1) = (get("amplitude"), get("beta"), get("tau"), get("m0"), get("m1"));
    let (lo, hi) = (points[0].x.ln(), points[points.len() - 1].x.ln());
    // Seed Eq. 1 with the fitted parameters, on 80 log-spaced masses over the data.
    let curve = (0..80).map(|i| {
        let x = (lo + (hi - lo) * i as f64 / 79.0).exp();
        (x, a * ((1.0 - b) * x.powf(-t) * (-x / m0).exp() + b * (-x / m1).exp()))
    });
    out.push(Series::curve("", curve).dashed().colour(colour));
    Some((out, None))
}

/// A point's pooled astrom_fit table and the row of fit `fit` (`tau_fixed`, `tau_free`), or why
/// there is none.
fn astrom_row(sweep: &Sweep, p: &SweepPoint, fit: &str) -> std::result::Result<(super::data::Table, usize), String> {
    let t = read_table(&sweep.aggregate_dir(p).join("astrom_fit.parquet")).map_err(|_| "no astrom_fit table")?;
    let k = (0..t.rows)
        .find(|&k| t.text("fit").is_some_and(|c| c[k] == fit))
        .ok_or_else(|| format!("no {fit} row in astrom_fit"))?;
    Ok((t, k))
}

/// The status of a point's pooled Åström fit `fit` when it failed; None when it is ok.
fn failed_fit(sweep: &Sweep, p: &SweepPoint, fit: &str) -> Option<String> {
    let (t, k) = match astrom_row(sweep, p, fit) {
        Ok(row) => row,
        Err(why) => return Some(why),
    };
    let status = t.text("status").map_or("?", |c| c[k].as_str());
    (status != "ok").then(|| status.to_string())
}

fn fig8(s: &Study) -> FigOut {
    let mut skipped = Vec::new();
    let mut panels = Vec::new();
    // (a) static plates: every point of the static sweep, else the amplitude-0 points.
    let statics: Vec<Featured> = if let Some(&st) = s.statics.first() {
        st.points.iter().map(|point| Featured { sweep: st, point }).collect()
    } else if let Some(&v) = s.vibrations.first() {
        v.points.iter().filter(|p| !v.vibrating(p)).map(|point| Featured { sweep: v, point }).collect()
    } else {
        Vec::new()
    };
    let vib: Vec<Featured> = if let Some(&v) = s.vibrations.first() {
        let amax = Study::max_amplitude(v);
        v.points
            .iter()
            .filter(|p| v.vibrating(p) && (!v.has_parameter(AMPLITUDE) || v.param(p, AMPLITUDE) == amax))
            .map(|point| Featured { sweep: v, point })
            .collect()
    } else {
        Vec::new()
    };
    let mut failed = Vec::new();
    // The points whose F(m) is drawn (their failed τ = 5/3 fits are in `failed`).
    let mut drawn: Vec<(&Sweep, &str)> = Vec::new();
    let vib_title = match s.vibrations.first() {
        Some(v) if v.has_parameter(AMPLITUDE) => {
            format!("vibrating plate, a = {}", display_value(AMPLITUDE, Study::max_amplitude(v)))
        }
        _ => "vibrating plate".to_string(),
    };
    for (name, set) in [("static plate", &statics), (vib_title.as_str(), &vib)] {
        let mut series = Vec::new();
        for (k, f) in set.iter().enumerate() {
            // The legend names what varies: the velocity on a static sweep, else the period.
            let key = if f.sweep.has_parameter(PERIOD) { PERIOD } else { VELOCITY };
            let label =
                format!("{} = {}", super::data::short_name(key), display_value(key, f.sweep.param(f.point, key)));
            if let Some((s, status)) = fmd_series(f.sweep, f.point, label, k) {
                series.extend(s);
                drawn.push((f.sweep, f.point.id.as_str()));
                if let Some(status) = status {
                    failed.push(format!("{} ({status})", f.point.id));
                }
            }
        }
        if series.is_empty() {
            let note = format!("Fig. 8 F(m), {name}: no point with a mass distribution among the inputs");
            skipped.push(note.clone());
            panels.push(Panel::Note(note));
        } else {
            panels.push(Panel::Lines(LinePanel {
                title: format!("F(m), {name}"),
                x: Axis::log("m = M/M_tot [1]"),
                y: Axis::log("F(m) [1]"),
                series,
            }));
        }
    }
    let mut cols: Vec<GridCol> = Vec::new();
    cols.extend(s.statics.first().map(|w| GridCol::Sweep(w)));
    cols.extend(s.vibrations.first().map(|w| GridCol::Sweep(w)));
    if cols.len() == 1 {
        let note = "Fig. 8 fitted exponents: only one of the static and vibration sweeps among the inputs".to_string();
        skipped.push(note.clone());
        cols.push(GridCol::Missing(note));
    }
    // The inset's failed fits: free τ at every point with a pooled F(m), τ = 5/3 at those whose
    // F(m) is not drawn.
    let (mut inset_points, mut failed_free, mut failed_fixed) = (0, Vec::new(), Vec::new());
    for w in cols.iter().filter_map(|c| if let GridCol::Sweep(w) = c { Some(*w) } else { None }) {
        for p in w.points.iter().filter(|p| w.aggregate_dir(p).join("mass_distribution.parquet").is_file()) {
            inset_points += 1;
            if let Some(status) = failed_fit(w, p, "tau_free") {
                failed_free.push(format!("{} ({status})", p.id));
            }
            let is_drawn = drawn.iter().any(|(d, id)| std::ptr::eq(*d, w) && *id == p.id);
            if let Some(status) = failed_fit(w, p, "tau_fixed").filter(|_| !is_drawn) {
                failed_fixed.push(format!("{} ({status})", p.id));
            }
        }
    }
    if !cols.is_empty() {
        let inset = metric_grid(
            &cols,
            &[("pooled:tau_free:tau", "τ (free fit) [1]", false), ("pooled:tau_fixed:beta", "β (τ = 5/3) [1]", false)],
        );
        // A panel without a single point (every fit failed) says so instead of drawing empty axes.
        panels.extend(inset.into_iter().map(|panel| match panel {
            Panel::Lines(p) if !p.series.iter().flat_map(|s| &s.points).any(|q| q.y.is_finite()) => {
                Panel::Note(format!(
                    "Fig. 8 {}: no pooled fit gave a value (report.md lists the failed fits with their status)",
                    p.title
                ))
            }
            panel => panel,
        }));
    }
    let fig = Figure {
        title: "Fig. 8: fragment mass distributions with Åström fits, fitted τ and β".into(),
        columns: 2,
        panel_px: PANEL,
        panels,
    };
    let mut text = String::from(
        "Fig. 8 (seed Fig. 8). Top: the fragment mass density F(m) pooled over each point's \
         realizations (aggregate/<id>/mass_distribution; error bars the Poisson error of the \
         pooled counts), with the fit of seed Eq. 1 at τ = 5/3 (dashed, same colour; \
         aggregate/<id>/astrom_fit), for static plates and for the vibrating plate at its \
         largest amplitude. Below: the exponent τ of the free fit and β of the τ = 5/3 fit to \
         each point's pooled F(m) (aggregate/<id>/astrom_fit), with their 1σ, against the sweep \
         parameter (the seed's inset; the seed fits F(m) accumulated over realizations too); a \
         missing point is a pooled fit that failed or does not determine the parameter. The fits \
         leave out fragments of fewer than 10 particles (analysis.astrom_fit_min_particles).\n\n",
    );
    if !failed.is_empty() {
        text.push_str(&format!(
            "The pooled τ = 5/3 fit failed, so no dashed curve and no β point, for {} of the {} distributions \
             drawn: {}.\n\n",
            failed.len(),
            statics.len() + vib.len(),
            failed.join("; ")
        ));
    }
    if !failed_fixed.is_empty() {
        text.push_str(&format!(
            "The pooled τ = 5/3 fit failed, so no β point, also at {} point(s) whose F(m) is not drawn: {}.\n\n",
            failed_fixed.len(),
            failed_fixed.join("; ")
        ));
    }
    if !failed_free.is_empty() {
        text.push_str(&format!(
            "The pooled free-τ fit failed, so no τ point, for {} of the {} points with a pooled F(m): {}.\n\n",
            failed_free.len(),
            inset_points,
            failed_free.join("; ")
        ));
    }
    Ok((Some(("fig8".into(), fig)), text, skipped))
}

fn energy(s: &Study) -> FigOut {
    let metrics = [
        ("initial_mechanical_j", "initial kinetic + elastic [J]", false),
        ("plate_work_in_j", "plate work in [J]", false),
        ("dissipated_j", "dissipated, all channels [J]", false),
        ("breakage_dissipated_j", "released by broken beams [J]", false),
    ];
    let (fig, skipped) = grid_figure(s, "Energy balance", "Energy balance at the end of the run", &metrics);
    let text = "Energy balance (model.md §8 Energetics; analysis_summary): the energy at the start \
                (kinetic + elastic), the energy the plate pumped in (sum of positive work \
                increments; 0 for a static plate), all dissipation at the end and the part of it \
                released by broken beams, mean ± standard error over the realizations. Energy gained \
                from the plate is the seed's Fig. 2a effect (only for w_t below the contact time).\n\n";
    Ok((Some(("energy".into(), fig)), text.into(), skipped))
}

/// The title, the inputs and the conventions.
pub fn header(s: &Study, dirs: &[PathBuf], out: &Path, modes: Option<&Path>) -> String {
    let mut md = String::from("# sonofrag report\n\n");
    let args: Vec<String> = dirs.iter().map(|d| d.display().to_string()).collect();
    let modes = modes.map_or(String::new(), |m| format!(" --modes {}", m.display()));
    md.push_str(&format!(
        "Made by `sonofrag report {} --out {}{modes}` (sonofrag {}).\n\n",
        args.join(" "),
        out.display(),
        env!("CARGO_PKG_VERSION")
    ));
    md.push_str("| input | role | points | finished runs | swept parameters |\n|---|---|---|---|---|\n");
    for sw in s.sweeps {
        let role = if s.energy_transfers.iter().any(|v| std::ptr::eq(*v, sw)) {
            "energy-transfer sweep (Fig. 2a only)"
        } else if s.vibrations.iter().any(|v| std::ptr::eq(*v, sw)) {
            "vibration sweep"
        } else if s.statics.iter().any(|v| std::ptr::eq(*v, sw)) {
            "static velocity sweep"
        } else {
            "other"
        };
        let runs: usize = sw.points.iter().map(|p| p.runs.len()).sum();
        md.push_str(&format!(
            "| {} (`{}`) | {role} | {} | {runs} | {} |\n",
            sw.name,
            sw.dir.display(),
            sw.points.len(),
            sw.parameters.join(", ")
        ));
    }
    md.push_str(
        "\nEvery ± and every error bar is one standard error of the mean over a point's \
         realizations (std/√n, the `_sem` columns of aggregate/points.parquet); with one \
         realization there is none. The exceptions are the Åström parameters τ and β (Fig. 8 \
         and the tables): fits to each point's pooled F(m), ± their 1σ. Masses are normalised \
         by the specimen mass.\n\n",
    );
    if let (Some(st), Some(v)) = (s.featured_static(), s.featured_vibrating()) {
        md.push_str(&format!(
            "Per-run figures (6a, 7) show the static plate {} and the vibrating plate {} (the \
             largest amplitude at the medium period).\n\n",
            st.point.id, v.point.id
        ));
    }
    md
}

/// The numbers: per sweep, per point, the parameters and mean ± standard error.
pub fn tables(s: &Study) -> String {
    const METRICS: [(&str, &str); 10] = [
        ("m_max", "M_max"),
        ("m_second", "M_2nd"),
        ("mean_mass", "M_2/M_1"),
        ("fragments", "N_f"),
        // The Åström parameters of the fit to the point's pooled F(m), ± its 1σ (as in Fig. 8).
        ("pooled:tau_free:tau", "τ (free, pooled)"),
        ("pooled:tau_fixed:beta", "β (τ=5/3, pooled)"),
        ("initial_mechanical_j", "E_0 [J]"),
        ("plate_work_in_j", "W_in [J]"),
        ("dissipated_j", "E_diss [J]"),
        ("breakage_dissipated_j", "E_break [J]"),
    ];
    let mut md = String::from("## Numbers\n\n");
    for sw in s.sweeps {
        md.push_str(&format!("### {}\n\n| point |", sw.name));
        for k in &sw.parameters {
            let (_, unit) = display_unit(k);
            md.push_str(&format!(" {} [{}] |", super::data::short_name(k), if unit.is_empty() { "1" } else { unit }));
        }
        md.push_str(" n |");
        for (_, h) in METRICS {
            md.push_str(&format!(" {h} |"));
        }
        md.push('\n');
        md.push_str(&"|---".repeat(2 + sw.parameters.len() + METRICS.len()));
        md.push_str("|\n");
        for p in &sw.points {
            md.push_str(&format!("| {} |", p.id));
            for k in &sw.parameters {
                let (scale, _) = display_unit(k);
                md.push_str(&format!(" {} |", super::plot::tick_label(sw.param(p, k) * scale)));
            }
            md.push_str(&format!(" {} |", p.realizations));
            for (m, _) in METRICS {
                md.push_str(&format!(" {} |", pm(sw.stat(p, m))));
            }
            md.push('\n');
        }
        md.push('\n');
    }
    md
}

/// Whether `a` exceeds `b` by more than twice their combined standard error.
fn clearly_greater(a: Stat, b: Stat) -> Option<bool> {
    let se = (a.sem.powi(2) + b.sem.powi(2)).sqrt();
    (a.mean.is_finite() && b.mean.is_finite() && se.is_finite()).then_some(a.mean - b.mean > 2.0 * se)
}

fn comparison(a: Stat, b: Stat) -> &'static str {
    match clearly_greater(a, b) {
        Some(true) => "by more than twice the combined standard error",
        Some(false) if a.mean > b.mean => "but by less than twice the combined standard error",
        Some(false) => "",
        None if a.mean > b.mean => "(no standard error: too few realizations)",
        None => "",
    }
}

/// The seed's trends (model.md §9), stated from the numbers.
pub fn trends(s: &Study) -> String {
    let mut md = String::from("## The seed's trends in these numbers\n\n");
    // 1. Static plate: M_max falls and N_f rises with velocity past a threshold.
    if s.statics.is_empty() {
        md.push_str("- Static plate against velocity: no static sweep among the inputs.\n");
    }
    for st in &s.statics {
        let mut pts: Vec<&SweepPoint> = st.points.iter().filter(|p| p.realizations > 0).collect();
        pts.sort_by(|a, b| st.velocity(a).total_cmp(&st.velocity(b)));
        if pts.len() < 2 {
            md.push_str(&format!("- {}: fewer than two velocities with runs; no trend.\n", st.name));
            continue;
        }
        let row = |metric: &str| {
            pts.iter()
                .map(|p| format!("{} at {} m/s", pm(st.stat(p, metric)), num(st.velocity(p))))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let (first, last) = (pts[0], pts[pts.len() - 1]);
        let m = |p: &SweepPoint, k: &str| st.stat(p, k);
        let falls = m(first, "m_max").mean > m(last, "m_max").mean;
        let rises = m(last, "fragments").mean > m(first, "fragments").mean;
        let monotone = |k: &str, up: bool| {
            pts.windows(2)
                .all(|w| if up { m(w[1], k).mean >= m(w[0], k).mean } else { m(w[1], k).mean <= m(w[0], k).mean })
        };
        // Where M_max drops most: the interval that brackets the threshold on this grid.
        let drop = pts
            .windows(2)
            .max_by(|a, b| {
                (m(a[0], "m_max").mean - m(a[1], "m_max").mean)
                    .total_cmp(&(m(b[0], "m_max").mean - m(b[1], "m_max").mean))
            })
            .map(|w| (st.velocity(w[0]), st.velocity(w[1])));
        md.push_str(&format!("- **Static plate, {}.** M_max: {}. N_f: {}.\n", st.name, row("m_max"), row("fragments")));
        md.push_str(&format!(
            "  M_max {} from {} to {} m/s {}{}; N_f {} {}{}.",
            if falls { "falls" } else { "does not fall" },
            num(st.velocity(first)),
            num(st.velocity(last)),
            if falls { comparison(m(first, "m_max"), m(last, "m_max")) } else { "" },
            if monotone("m_max", false) { ", monotonically" } else { ", not monotonically" },
            if rises { "rises" } else { "does not rise" },
            if rises { comparison(m(last, "fragments"), m(first, "fragments")) } else { "" },
            if monotone("fragments", true) { ", monotonically" } else { ", not monotonically" },
        ));
        if let Some((a, b)) = drop {
            md.push_str(&format!(
                " The largest drop of M_max lies between {} and {} m/s; with {} velocities this only \
                 brackets a threshold (the seed's C08 model has v_th = 115 m/s for D = 16 mm).",
                num(a),
                num(b),
                pts.len()
            ));
        }
        if m(first, "m_max").mean < 0.9 {
            md.push_str(&format!(
                " M_max is already {} at the lowest velocity, so the specimen fragments there: the \
                 threshold may lie below the grid.",
                num(m(first, "m_max").mean)
            ));
        }
        let shown = falls && rises;
        md.push_str(&format!(
            " **Seed trend (M_max falls, N_f rises with v_i past a threshold): {}.**\n",
            if shown { "shown" } else { "not shown" }
        ));
    }
    // 2. At the vibration velocity: a vibrating plate at medium period gives more fragments.
    match (s.vibrations.first(), s.static_reference("fragments")) {
        (None, _) => md.push_str("- Vibrating plate: no vibration sweep among the inputs.\n"),
        (Some(v), None) => md.push_str(&format!(
            "- Vibrating plate, {}: no static reference at its velocity (no amplitude-0 point and no static \
             sweep point at that velocity); no comparison.\n",
            v.name
        )),
        (Some(v), Some((reference, source))) => {
            let mid = Study::medium_period(v);
            let vel = s.vibration_velocity().unwrap_or(f64::NAN);
            md.push_str(&format!(
                "- **Vibrating plate at {} m/s, {}, medium period w_t = {}.** Static reference N_f = {} ({}).",
                num(vel),
                v.name,
                display_value(PERIOD, mid),
                pm(reference),
                source
            ));
            let (mut clear, mut mean_only, mut not) = (Vec::new(), Vec::new(), Vec::new());
            for p in v.points.iter().filter(|p| v.vibrating(p) && v.param(p, PERIOD) == mid) {
                let nf = v.stat(p, "fragments");
                let name = if v.has_parameter(AMPLITUDE) {
                    format!("a = {}", display_value(AMPLITUDE, v.param(p, AMPLITUDE)))
                } else {
                    p.id.clone()
                };
                let more = nf.mean > reference.mean;
                let how = if more { format!("more {}", comparison(nf, reference)) } else { "not more".into() };
                md.push_str(&format!(" {name}: N_f = {}, {}.", pm(nf), how.trim_end()));
                match (more, clearly_greater(nf, reference)) {
                    (true, Some(true)) => clear.push(name),
                    (true, _) => mean_only.push(name),
                    _ => not.push(name),
                }
            }
            let verdict = if clear.is_empty() && mean_only.is_empty() {
                "not shown".to_string()
            } else {
                let mut parts = Vec::new();
                if !clear.is_empty() {
                    parts.push(format!("shown for {}", clear.join(", ")));
                }
                if !mean_only.is_empty() {
                    parts.push(format!(
                        "in the mean only (within twice the standard error, or none for one realization) for {}",
                        mean_only.join(", ")
                    ));
                }
                if !not.is_empty() {
                    parts.push(format!("not for {}", not.join(", ")));
                }
                parts.join("; ")
            };
            md.push_str(&format!(
                " **Seed trend (more fragments than a static plate at a medium period): {verdict}.**\n"
            ));
        }
    }
    md.push('\n');
    md
}
