//! A small figure module over `plotters`: panels of line/scatter series with error bars, log
//! axes, heat maps and colour-coded points, laid out in a grid and written as PNG and SVG from
//! the same drawing code.
//!
//! API in brief:
//!
//! ```text
//! Figure { title, columns, panel_px: (w, h), panels: Vec<Panel> }
//!   .save(dir, "fig4")            -> [dir/fig4.png, dir/fig4.svg]
//!   .svg() / .png_rgb()           -> the SVG text / the RGB pixels (Figure::size())
//! Panel::Lines(LinePanel { title, x: Axis, y: Axis, series: Vec<Series> })
//!   Series { label, points: Vec<XyErr>, line, markers, dashed }   y_err = half-length of the bar
//! Panel::Colour(ColourPanel { title, x, y, cells: Vec<Cell>, dots: Vec<Dot>, value_label, value_range })
//!   cells: heat-map rectangles [x0, x1] × [y0, y1]; dots: points coloured by value (viridis)
//! Panel::Note(text)                a panel that says why it is empty (no text: a blank panel)
//! Axis::linear("v_i [m/s]"), Axis::log("F(m) [1]"), .range(lo, hi)
//! ```
//!
//! Log axes are drawn in log10 coordinates with the tick labels written as the values (with as
//! many digits as the axis's ticks need to differ, [`tick_labels`]), so one coordinate type
//! serves both axes kinds; values ≤ 0 or non-finite are left out of a log axis
//! (an error bar reaching below zero is cut at the axis). Text in the PNG is rasterised by
//! `ab_glyph` from the embedded DejaVu Sans (no system font library); the SVG names the
//! `sans-serif` family and keeps the text as text.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};
use plotters::prelude::*;
use plotters::style::colors::colormaps::ViridisRGB;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// DejaVu Sans 2.37 (Bitstream Vera licence, fonts/LICENSE-DejaVu.txt).
const FONT: &[u8] = include_bytes!("fonts/DejaVuSans.ttf");

/// A drawing error (a font or backend failure), with the figure it came from.
#[derive(Debug)]
pub struct PlotError(pub String);

impl std::fmt::Display for PlotError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for PlotError {}

type Result<T> = std::result::Result<T, PlotError>;

fn perr(e: impl std::fmt::Display) -> PlotError {
    PlotError(e.to_string())
}

/// Registers the embedded font as `sans-serif` once per process (plotters' font table is global).
fn register_font() -> Result<()> {
    static ONCE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *ONCE.get_or_init(|| plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok());
    if ok { Ok(()) } else { Err(PlotError("the embedded DejaVu Sans font did not load".into())) }
}

/// One axis: its label (with the unit in brackets), linear or log10, and an optional fixed range.
#[derive(Clone, Debug)]
pub struct Axis {
    pub label: String,
    pub log: bool,
    pub range: Option<(f64, f64)>,
}

impl Axis {
    pub fn linear(label: impl Into<String>) -> Self {
        Axis { label: label.into(), log: false, range: None }
    }
    pub fn log(label: impl Into<String>) -> Self {
        Axis { label: label.into(), log: true, range: None }
    }
    /// A fixed range in data units (for a log axis both ends must be > 0).
    pub fn range(mut self, lo: f64, hi: f64) -> Self {
        self.range = Some((lo, hi));
        self
    }
    /// Data value to drawing coordinate (log10 on a log axis); None when it cannot be drawn.
    fn to_coord(&self, v: f64) -> Option<f64> {
        if !v.is_finite() {
            return None;
        }
        if self.log { (v > 0.0).then(|| v.log10()) } else { Some(v) }
    }
    /// Drawing coordinate to data value.
    fn value(&self, c: f64) -> f64 {
        if self.log { 10f64.powf(c) } else { c }
    }
}

/// A data point with the half-length of its error bar (NaN or 0: no bar).
#[derive(Clone, Copy, Debug)]
pub struct XyErr {
    pub x: f64,
    pub y: f64,
    pub y_err: f64,
}

/// One curve of a [`LinePanel`].
#[derive(Clone, Debug, Default)]
pub struct Series {
    pub label: String,
    pub points: Vec<XyErr>,
    /// Join the points by a line.
    pub line: bool,
    /// Draw a marker at each point.
    pub markers: bool,
    /// A dashed line (fits, references).
    pub dashed: bool,
    /// Colour index into the palette (None: the series' position in the panel).
    pub colour: Option<usize>,
}

impl Series {
    /// Points with error bars joined by a line, the default for a quantity against a parameter.
    pub fn with_errors(label: impl Into<String>, points: Vec<XyErr>) -> Self {
        Series { label: label.into(), points, line: true, markers: true, ..Default::default() }
    }
    /// A line without markers (a fit or a model curve).
    pub fn curve(label: impl Into<String>, xy: impl IntoIterator<Item = (f64, f64)>) -> Self {
        let points = xy.into_iter().map(|(x, y)| XyErr { x, y, y_err: f64::NAN }).collect();
        Series { label: label.into(), points, line: true, ..Default::default() }
    }
    pub fn dashed(mut self) -> Self {
        self.dashed = true;
        self
    }
    pub fn colour(mut self, c: usize) -> Self {
        self.colour = Some(c);
        self
    }
}

/// Line/scatter series against shared axes.
#[derive(Clone, Debug)]
pub struct LinePanel {
    pub title: String,
    pub x: Axis,
    pub y: Axis,
    pub series: Vec<Series>,
}

/// One heat-map rectangle.
#[derive(Clone, Copy, Debug)]
pub struct Cell {
    pub x0: f64,
    pub x1: f64,
    pub y0: f64,
    pub y1: f64,
    pub value: f64,
}

/// One colour-coded point.
#[derive(Clone, Copy, Debug)]
pub struct Dot {
    pub x: f64,
    pub y: f64,
    pub value: f64,
}

/// Values shown by colour (viridis) with a colour bar: heat-map cells and/or dots.
#[derive(Clone, Debug)]
pub struct ColourPanel {
    pub title: String,
    pub x: Axis,
    pub y: Axis,
    pub cells: Vec<Cell>,
    pub dots: Vec<Dot>,
    /// Label of the colour bar, with unit.
    pub value_label: String,
    /// Colour range (None: min and max of the finite values).
    pub value_range: Option<(f64, f64)>,
}

#[derive(Clone, Debug)]
pub enum Panel {
    Lines(LinePanel),
    Colour(ColourPanel),
    /// An empty panel carrying a note (why the data are missing).
    Note(String),
}

/// Panels in a grid of `columns` columns, each `panel_px` pixels.
#[derive(Clone, Debug)]
pub struct Figure {
    pub title: String,
    pub columns: usize,
    pub panel_px: (u32, u32),
    pub panels: Vec<Panel>,
}

/// The categorical palette (Tableau 10): distinct in colour and in grey level.
const PALETTE: [(u8, u8, u8); 10] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
];

pub fn palette(i: usize) -> RGBColor {
    let (r, g, b) = PALETTE[i % PALETTE.len()];
    RGBColor(r, g, b)
}

/// The viridis colour of `v` in `[lo, hi]` (clamped).
fn viridis(v: f64, lo: f64, hi: f64) -> RGBColor {
    let t = if hi > lo { ((v - lo) / (hi - lo)).clamp(0.0, 1.0) } else { 0.5 };
    ViridisRGB.get_color(t as f32)
}

const TITLE_PX: u32 = 30;

impl Figure {
    /// Pixel size of the whole figure.
    pub fn size(&self) -> (u32, u32) {
        let cols = self.columns.max(1) as u32;
        let rows = self.panels.len().div_ceil(self.columns.max(1)).max(1) as u32;
        (cols * self.panel_px.0, rows * self.panel_px.1 + TITLE_PX)
    }

    /// The figure as an SVG document.
    pub fn svg(&self) -> Result<String> {
        register_font()?;
        let mut text = String::new();
        {
            let root = SVGBackend::with_string(&mut text, self.size()).into_drawing_area();
            self.draw(&root)?;
            root.present().map_err(perr)?;
        }
        Ok(text)
    }

    /// The figure as 8-bit RGB pixels, row by row (`size()` wide and high).
    pub fn png_rgb(&self) -> Result<Vec<u8>> {
        register_font()?;
        let (w, h) = self.size();
        let mut buf = vec![255u8; (w * h * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            self.draw(&root)?;
            root.present().map_err(perr)?;
        }
        Ok(buf)
    }

    /// Writes `dir/stem.png` and `dir/stem.svg`.
    pub fn save(&self, dir: &Path, stem: &str) -> Result<[PathBuf; 2]> {
        let png = dir.join(format!("{stem}.png"));
        let svg = dir.join(format!("{stem}.svg"));
        let io = |p: &Path, e: std::io::Error| PlotError(format!("{}: {e}", p.display()));
        write_png(&png, self.size(), &self.png_rgb()?)?;
        std::fs::write(&svg, self.svg()?).map_err(|e| io(&svg, e))?;
        Ok([png, svg])
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        root.fill(&WHITE).map_err(perr)?;
        let (_, h) = self.size();
        let (head, body) = root.split_vertically(TITLE_PX);
        head.draw(&Text::new(self.title.clone(), (10, 6), ("sans-serif", 20).into_font().color(&BLACK)))
            .map_err(perr)?;
        let cols = self.columns.max(1);
        let rows = self.panels.len().div_ceil(cols).max(1);
        debug_assert_eq!(h, rows as u32 * self.panel_px.1 + TITLE_PX);
        let areas = body.split_evenly((rows, cols));
        for (panel, area) in self.panels.iter().zip(areas.iter()) {
            match panel {
                Panel::Lines(p) => draw_lines(area, p)?,
                Panel::Colour(p) => draw_colour(area, p)?,
                Panel::Note(text) => draw_note(area, text)?,
            }
        }
        Ok(())
    }
}

/// Encodes RGB pixels as an 8-bit PNG.
fn write_png(path: &Path, (w, h): (u32, u32), rgb: &[u8]) -> Result<()> {
    let e = |x: &dyn std::fmt::Display| PlotError(format!("{}: {x}", path.display()));
    let file = std::fs::File::create(path).map_err(|x| e(&x))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().map_err(|x| e(&x))?;
    writer.write_image_data(rgb).map_err(|x| e(&x))?;
    writer.finish().map_err(|x| e(&x))
}

/// A short tick label of a value: plain for ordinary magnitudes, scientific otherwise.
pub fn tick_label(v: f64) -> String {
    label_with(v, 0)
}

/// [`tick_label`] with `extra` more digits (3 + extra decimals plain, 1 + extra in a scientific
/// mantissa), trailing zeros trimmed.
fn label_with(v: f64, extra: usize) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let a = v.abs();
    if !(1e-3..1e4).contains(&a) {
        let s = format!("{v:.*e}", 1 + extra);
        let (m, e) = s.split_once('e').unwrap_or((&s, ""));
        return format!("{}e{e}", m.trim_end_matches('0').trim_end_matches('.'));
    }
    let s = format!("{v:.*}", 3 + extra);
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// The labels of an axis's tick values: [`tick_label`] with as many more digits as it takes for
/// every label to read back as its value to a thousandth of the smallest tick spacing, so that no
/// two labels are equal (0.0015 between 0.001 and 0.002 is not written 0.002).
pub fn tick_labels(values: &[f64]) -> Vec<String> {
    let mut sorted: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    sorted.sort_by(f64::total_cmp);
    let gap = sorted.windows(2).map(|w| w[1] - w[0]).filter(|g| *g > 0.0).fold(f64::INFINITY, f64::min);
    let tol = 1e-3 * if gap.is_finite() { gap } else { sorted.iter().map(|v| v.abs()).fold(0.0, f64::max) };
    let exact =
        |extra: usize| sorted.iter().all(|&v| label_with(v, extra).parse::<f64>().is_ok_and(|l| (l - v).abs() <= tol));
    let extra = (0..12).find(|&e| exact(e)).unwrap_or(12);
    values.iter().map(|&v| label_with(v, extra)).collect()
}

/// The tick labels an axis draws over the data range `[lo, hi]` (a log axis: both > 0).
pub fn axis_tick_labels(axis: &Axis, lo: f64, hi: f64) -> Vec<String> {
    let (Some(a), Some(b)) = (axis.to_coord(lo), axis.to_coord(hi)) else { return Vec::new() };
    let values: Vec<f64> = ticks(axis, (a, b)).into_iter().map(|c| axis.value(c)).collect();
    tick_labels(&values)
}

/// The drawing range of an axis from its fixed range or the coordinates, padded by 5 %.
fn coord_range(axis: &Axis, coords: impl Iterator<Item = f64>) -> (f64, f64) {
    if let Some((a, b)) = axis.range.and_then(|(lo, hi)| Some((axis.to_coord(lo)?, axis.to_coord(hi)?)))
        && b > a
    {
        return (a, b);
    }
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for c in coords {
        lo = lo.min(c);
        hi = hi.max(c);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo <= 1e-12 * lo.abs().max(1e-300) {
        // One value: a range around it (a decade on a log axis, ±10 % or ±1 on a linear one).
        let d = if axis.log {
            0.5
        } else if lo != 0.0 {
            0.1 * lo.abs()
        } else {
            1.0
        };
        return (lo - d, hi + d);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

/// A linear f64 coordinate with given tick positions (plotters' own picks ticks at round
/// *coordinates*, which on a log10 axis are not round values).
#[derive(Clone, Debug)]
struct Ticked {
    lo: f64,
    hi: f64,
    ticks: Vec<f64>,
}

impl Ticked {
    fn new((lo, hi): (f64, f64), ticks: Vec<f64>) -> Self {
        Ticked { lo, hi, ticks }
    }
}

impl Ranged for Ticked {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;
    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        let t = if self.hi > self.lo { (v - self.lo) / (self.hi - self.lo) } else { 0.5 };
        (limit.0 as f64 + t * (limit.1 - limit.0) as f64).round() as i32
    }
    fn key_points<H: KeyPointHint>(&self, hint: H) -> Vec<f64> {
        // Only the bold lines: the ticks; no light grid.
        if hint.weight().allow_light_points() { Vec::new() } else { self.ticks.clone() }
    }
    fn range(&self) -> std::ops::Range<f64> {
        self.lo..self.hi
    }
}

/// Tick positions (drawing coordinates) for an axis over `[lo, hi]`: steps of 1, 2 or 5 × 10^k
/// on a linear axis (about six ticks); decades on a log axis, or 1, 2, 5 per decade, or linear
/// steps in value when the range spans less than that.
fn ticks(axis: &Axis, (lo, hi): (f64, f64)) -> Vec<f64> {
    fn linear(lo: f64, hi: f64) -> Vec<f64> {
        let raw = (hi - lo) / 6.0;
        if !(raw > 0.0 && raw.is_finite()) {
            return vec![lo];
        }
        let mag = 10f64.powf(raw.log10().floor());
        let step = [1.0, 2.0, 5.0, 10.0].into_iter().map(|k| k * mag).find(|s| *s >= raw).unwrap_or(10.0 * mag);
        let (k0, k1) = ((lo / step).ceil() as i64, (hi / step).floor() as i64);
        (k0..=k1).map(|k| k as f64 * step).collect()
    }
    if !axis.log {
        return linear(lo, hi);
    }
    let (d0, d1) = (lo.ceil() as i64, hi.floor() as i64);
    if d1 - d0 >= 2 {
        let every = ((d1 - d0) / 6 + 1) as usize;
        return (d0..=d1).step_by(every).map(|d| d as f64).collect();
    }
    let fine: Vec<f64> = (lo.floor() as i64..=hi.ceil() as i64)
        .flat_map(|d| [1.0f64, 2.0, 5.0].map(|k| k.log10() + d as f64))
        .filter(|c| (lo..=hi).contains(c))
        .collect();
    if fine.len() >= 3 {
        return fine;
    }
    linear(10f64.powf(lo), 10f64.powf(hi)).into_iter().filter(|v| *v > 0.0).map(f64::log10).collect()
}

/// The label of each tick coordinate of an axis (the labels of [`tick_labels`]).
fn axis_formatter(axis: &Axis, ticks: &[f64]) -> impl Fn(&f64) -> String + use<> {
    let values: Vec<f64> = ticks.iter().map(|&c| axis.value(c)).collect();
    let labels: Vec<(f64, String)> = ticks.iter().copied().zip(tick_labels(&values)).collect();
    let axis = axis.clone();
    move |c: &f64| labels.iter().find(|(t, _)| t == c).map_or_else(|| tick_label(axis.value(*c)), |(_, l)| l.clone())
}

fn draw_note<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, text: &str) -> Result<()> {
    // A note without text (the lower rows under a column's note) leaves the panel blank.
    if text.trim().is_empty() {
        return Ok(());
    }
    area.draw(&Rectangle::new(
        [(5, 5), (area.dim_in_pixel().0 as i32 - 5, 60)],
        ShapeStyle::from(&RED).stroke_width(1),
    ))
    .map_err(perr)?;
    // A long note is wrapped at about 60 characters.
    let mut line = String::new();
    let mut y = 12;
    let style = ("sans-serif", 13).into_font().color(&BLACK);
    for word in text.split_whitespace() {
        if line.len() + word.len() > 60 {
            area.draw(&Text::new(std::mem::take(&mut line), (12, y), style.clone())).map_err(perr)?;
            y += 16;
        }
        if !line.is_empty() {
            line.push(' ');
        }
        line.push_str(word);
    }
    area.draw(&Text::new(line, (12, y), style)).map_err(perr)?;
    Ok(())
}

/// The chart of a panel: caption, the two axes with their labels and ticks, and the grid of the
/// ticks (`grid`) or none (heat maps).
fn axes<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    title: &str,
    (x, x_range): (&Axis, (f64, f64)),
    (y, y_range): (&Axis, (f64, f64)),
    y_label_px: u32,
    grid: bool,
) -> Result<ChartContext<'a, DB, Cartesian2d<Ticked, Ticked>>> {
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 15))
        .margin(8)
        .x_label_area_size(38)
        .y_label_area_size(y_label_px)
        .build_cartesian_2d(Ticked::new(x_range, ticks(x, x_range)), Ticked::new(y_range, ticks(y, y_range)))
        .map_err(perr)?;
    let (fx, fy) = (axis_formatter(x, &ticks(x, x_range)), axis_formatter(y, &ticks(y, y_range)));
    let mut mesh = chart.configure_mesh();
    if grid {
        mesh.bold_line_style(RGBColor(225, 225, 225));
    } else {
        mesh.disable_mesh();
    }
    mesh.x_desc(&x.label)
        .y_desc(&y.label)
        .x_label_formatter(&fx)
        .y_label_formatter(&fy)
        .label_style(("sans-serif", 12))
        .axis_desc_style(("sans-serif", 13))
        .draw()
        .map_err(perr)?;
    Ok(chart)
}

fn draw_lines<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &LinePanel) -> Result<()> {
    let xs = p.series.iter().flat_map(|s| s.points.iter()).filter_map(|q| p.x.to_coord(q.x));
    let x_range = coord_range(&p.x, xs);
    let ys = p.series.iter().flat_map(|s| s.points.iter()).flat_map(|q| {
        let e = if q.y_err.is_finite() { q.y_err } else { 0.0 };
        [p.y.to_coord(q.y), p.y.to_coord(q.y - e), p.y.to_coord(q.y + e)]
    });
    let y_range = coord_range(&p.y, ys.flatten());
    let mut chart = axes(area, &p.title, (&p.x, x_range), (&p.y, y_range), 58, true)?;
    let cap = 0.008 * (x_range.1 - x_range.0);
    let mut labelled = false;
    for (k, s) in p.series.iter().enumerate() {
        let colour = palette(s.colour.unwrap_or(k));
        // (x, y) in drawing coordinates, with the data point; None where it cannot be drawn.
        let all: Vec<Option<(f64, f64, XyErr)>> =
            s.points.iter().map(|q| Some((p.x.to_coord(q.x)?, p.y.to_coord(q.y)?, *q))).collect();
        let pts: Vec<(f64, f64, XyErr)> = all.iter().flatten().copied().collect();
        let style = ShapeStyle::from(&colour).stroke_width(2);
        // A line is broken where a value is missing (a failed fit, an empty bin) rather than
        // bridging the gap.
        for run in all.split(|q| q.is_none()).filter(|r| s.line && r.len() > 1) {
            let xy: Vec<(f64, f64)> = run.iter().flatten().map(|&(x, y, _)| (x, y)).collect();
            if s.dashed {
                chart.draw_series(DashedLineSeries::new(xy, 6, 4, style)).map_err(perr)?;
            } else {
                chart.draw_series(LineSeries::new(xy, style)).map_err(perr)?;
            }
        }
        if s.markers {
            chart.draw_series(pts.iter().map(|&(x, y, _)| Circle::new((x, y), 3, colour.filled()))).map_err(perr)?;
        }
        // Error bars: [y - e, y + e] in data units, cut at the bottom of a log axis.
        for &(x, _, q) in &pts {
            let e = q.y_err;
            if !(e.is_finite() && e > 0.0) {
                continue;
            }
            let lo = p.y.to_coord(q.y - e).unwrap_or(y_range.0).max(y_range.0);
            let Some(hi) = p.y.to_coord(q.y + e) else { continue };
            let bar = ShapeStyle::from(&colour).stroke_width(1);
            chart
                .draw_series([
                    PathElement::new(vec![(x, lo), (x, hi)], bar),
                    PathElement::new(vec![(x - cap, lo), (x + cap, lo)], bar),
                    PathElement::new(vec![(x - cap, hi), (x + cap, hi)], bar),
                ])
                .map_err(perr)?;
        }
        if !s.label.is_empty() {
            labelled = true;
            // The legend entry: an invisible series carrying the label and the swatch.
            let (dashed, marker) = (s.dashed, s.markers);
            chart
                .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
                .map_err(perr)?
                .label(s.label.clone())
                .legend(move |(x, y)| {
                    let st = ShapeStyle::from(&colour).stroke_width(2);
                    let len = if dashed { 8 } else { 18 };
                    EmptyElement::at((x, y))
                        + PathElement::new(vec![(0, 0), (len, 0)], st)
                        + Circle::new((9, 0), if marker { 3 } else { 0 }, colour.filled())
                });
        }
    }
    if labelled {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(RGBColor(180, 180, 180))
            .label_font(("sans-serif", 11))
            .draw()
            .map_err(perr)?;
    }
    Ok(())
}

fn draw_colour<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &ColourPanel) -> Result<()> {
    let (w, _) = area.dim_in_pixel();
    let (main, bar) = area.split_horizontally(w.saturating_sub(78));
    let xs = p.cells.iter().flat_map(|c| [c.x0, c.x1]).chain(p.dots.iter().map(|d| d.x));
    let ys = p.cells.iter().flat_map(|c| [c.y0, c.y1]).chain(p.dots.iter().map(|d| d.y));
    let x_range = coord_range(&p.x, xs.filter_map(|v| p.x.to_coord(v)));
    let y_range = coord_range(&p.y, ys.filter_map(|v| p.y.to_coord(v)));
    let values = p.cells.iter().map(|c| c.value).chain(p.dots.iter().map(|d| d.value)).filter(|v| v.is_finite());
    let (vlo, vhi) = p
        .value_range
        .unwrap_or_else(|| values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v))));
    let (vlo, vhi) = if vlo.is_finite() && vhi > vlo { (vlo, vhi) } else { (0.0, 1.0) };
    let mut chart = axes(&main, &p.title, (&p.x, x_range), (&p.y, y_range), 52, false)?;
    let cells = p.cells.iter().filter_map(|c| {
        let (x0, x1, y0, y1) = (p.x.to_coord(c.x0)?, p.x.to_coord(c.x1)?, p.y.to_coord(c.y0)?, p.y.to_coord(c.y1)?);
        // An empty bin (NaN) is left white.
        c.value.is_finite().then(|| Rectangle::new([(x0, y0), (x1, y1)], viridis(c.value, vlo, vhi).filled()))
    });
    chart.draw_series(cells).map_err(perr)?;
    let dots = p.dots.iter().filter_map(|d| {
        let (x, y) = (p.x.to_coord(d.x)?, p.y.to_coord(d.y)?);
        d.value.is_finite().then(|| Circle::new((x, y), 2, viridis(d.value, vlo, vhi).filled()))
    });
    chart.draw_series(dots).map_err(perr)?;
    // The colour bar in pixels of its strip: 64 steps of the map from the bottom (vlo) to the
    // top (vhi), the ticks of a linear axis to its right.
    let (_, bh) = bar.dim_in_pixel();
    let (top, bottom, left, right) = (38i32, bh as i32 - 46, 6i32, 20i32);
    let y_of = |v: f64| bottom - ((v - vlo) / (vhi - vlo) * (bottom - top) as f64).round() as i32;
    let n = 64;
    let step = (vhi - vlo) / n as f64;
    for k in 0..n {
        let v0 = vlo + k as f64 * step;
        let colour = viridis(v0 + 0.5 * step, vlo, vhi);
        bar.draw(&Rectangle::new([(left, y_of(v0 + step)), (right, y_of(v0))], colour.filled())).map_err(perr)?;
    }
    bar.draw(&Rectangle::new([(left, top), (right, bottom)], ShapeStyle::from(&BLACK).stroke_width(1)))
        .map_err(perr)?;
    let style = ("sans-serif", 11).into_font().color(&BLACK).pos(Pos::new(HPos::Left, VPos::Center));
    let bar_ticks = ticks(&Axis::linear(""), (vlo, vhi));
    for (v, label) in bar_ticks.iter().zip(tick_labels(&bar_ticks)) {
        let y = y_of(*v);
        bar.draw(&PathElement::new(vec![(right, y), (right + 4, y)], BLACK)).map_err(perr)?;
        bar.draw(&Text::new(label, (right + 6, y), style.clone())).map_err(perr)?;
    }
    bar.draw(&Text::new(p.value_label.clone(), (2, 20), ("sans-serif", 11).into_font().color(&BLACK))).map_err(perr)?;
    Ok(())
}
