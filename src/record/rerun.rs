//! The Rerun stage: a `.rrd` recording (and, when asked, a live viewer) of the run, everything on
//! the `sim_time` timeline (simulated seconds) plus a `step` sequence timeline.
//!
//! | entity | archetype | from |
//! |---|---|---|
//! | `world/particles` | `Points3D`, radius = particle radius, coloured by fragment (model.md §8 "Fragments": components of the intact-beam graph, tracked by [`FragmentTracker`]); by speed when the scene has no beams | `Frame` |
//! | `world/broken_beams/<n>` | `LineStrips3D`, the beams that broke since the previous frame, one segment each between its ends' positions at the first frame after the failure, logged once (so the file grows with the breaks, not with frames × breaks) and coloured by failure time (blue = early, red = late, over 0 … the scene's end time): the seed's Fig. 7 view | `Frame`, `BeamFailed` |
//! | `world/plate` | `Boxes3D`, a slab under the plate surface, moved with the plate | `TargetState` |
//! | `energy/<component>_j` | `Scalars`, every component of the balance (model.md §8) | `EnergySample` |
//! | `counts/broken_beams`, `counts/fragments` | `Scalars` | `EnergySample`, `Frame` |
//! | `target/plate_force_n`, `target/plate_height_m` | `Scalars` | `TargetState` |
//! | `damage/azimuthal_correlation_g` | `BarChart`, g(θ) of the broken beams' azimuths about the impact axis, θ in 36 bins over 0 … π (model.md §8, [`AzimuthalCorrelation`]; flat 1 for uncorrelated azimuths) | `Frame`, `BeamFailed` |
//!
//! The `.rrd` is written to `<path>.tmp` and renamed once the stream is flushed and closed, like
//! the other recorders. Positions are `f32` in the viewer (display only; the exact `f64`s are in
//! the MCAP file and the Parquet tables).

use std::path::{Path, PathBuf};

use rerun::{
    AsComponents, Boxes3D, Color, EntityPath, LineStrips3D, Points3D, RecordingStream, RecordingStreamBuilder,
    RecordingStreamError, Scalars,
};

use super::{RecordError, Viewer, temporary_path};
use crate::analysis::damage::AzimuthalCorrelation;
use crate::analysis::fragments::FragmentTracker;
use crate::bus::{Message, Stage, StageError, StageOutput, Topology};

/// The colour scale of failure times when the recorded scene gives no end time \[s].
const DEFAULT_COLOUR_TIME_SCALE_S: f64 = 100e-6;

/// The Rerun recorder stage.
pub struct RerunRecorder {
    path: PathBuf,
    tmp: PathBuf,
    rec: Option<Streams>,
    topology: Option<std::sync::Arc<Topology>>,
    tracker: Option<FragmentTracker>,
    /// Broken beams so far: ends and failure time \[s].
    broken: Vec<([u32; 2], f64)>,
    /// Their midpoints at failure \[m] (for g(θ)).
    broken_mid_m: Vec<nalgebra::Vector3<f64>>,
    /// How many of `broken` are already logged, and in how many batches.
    broken_logged: usize,
    broken_batches: u64,
    /// Failure time that gets the last colour of the ramp \[s]: the scene's end time.
    colour_time_scale_s: f64,
    /// Plate slab: centre x, y and half sizes \[m], from the first frame.
    plate_box: Option<([f32; 2], [f32; 3])>,
    last_plate_height_m: Option<f64>,
    /// Scratch reused between frames.
    points: Vec<[f32; 3]>,
    colors: Vec<Color>,
}

impl RerunRecorder {
    /// Opens `<path>.tmp` (and the viewer connection, if any).
    pub fn create(path: impl Into<PathBuf>, viewer: &Viewer) -> Result<Self, RecordError> {
        let path = path.into();
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        let tmp = temporary_path(&path);
        let err = |e: &dyn std::fmt::Display| RecordError::Format(format!("rerun: {e}"));
        let file = rerun::sink::FileSink::new(&tmp).map_err(|e| err(&e))?;
        let file = RecordingStreamBuilder::new("sonofrag").set_sinks((file,)).map_err(|e| err(&e))?;
        // The viewer gets a stream of its own, so that a viewer that is gone cannot hold up the
        // file's closing (a gRPC sink blocks its stream's drop until it has delivered).
        let viewer = match viewer {
            Viewer::None => None,
            Viewer::Spawn => {
                let opts = rerun::SpawnOptions::default();
                rerun::spawn(&opts).map_err(|e| err(&e))?;
                Some(format!("rerun+http://{}/proxy", opts.connect_addr()))
            }
            Viewer::Connect(url) => Some(url.clone()),
        }
        .map(|url| -> Result<RecordingStream, RecordError> {
            let sink = grpc_sink(&url)?;
            RecordingStreamBuilder::new("sonofrag").set_sinks((sink,)).map_err(|e| err(&e))
        })
        .transpose()?;
        let rec = Streams { file, viewer };
        Ok(Self {
            path,
            tmp,
            rec: Some(rec),
            topology: None,
            tracker: None,
            broken: Vec::new(),
            broken_mid_m: Vec::new(),
            broken_logged: 0,
            broken_batches: 0,
            colour_time_scale_s: DEFAULT_COLOUR_TIME_SCALE_S,
            plate_box: None,
            last_plate_height_m: None,
            points: Vec::new(),
            colors: Vec::new(),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn write(&mut self, msg: &Message) -> Result<(), RecordError> {
        let rec = self.rec.as_ref().ok_or_else(|| RecordError::Format("rerun recorder already finished".into()))?;
        match msg {
            Message::RunStart(r) => {
                // The colour scale of failure times is fixed for the run, so a beam keeps its
                // colour from the frame it appears on: the scene's end time.
                if let Ok(scene) = toml::from_str::<crate::scene::Scene>(&r.scene_toml) {
                    let t = scene.end.time_s.unwrap_or(scene.end.max_time_s);
                    if t.is_finite() && t > 0.0 {
                        self.colour_time_scale_s = t;
                    }
                }
                rec.log_static("run", &rerun::TextDocument::new(format!("{} ({})", r.scene_name, r.program_version)))?;
            }
            Message::Topology(t) => {
                let tracker = FragmentTracker::new(t.particle_count(), &t.beam_ends, &t.intact, &t.mass_kg)
                    .map_err(|e| RecordError::Format(format!("rerun: fragments: {e}")))?;
                self.tracker = Some(tracker);
                self.topology = Some(t.clone());
            }
            Message::BeamFailed(b) => {
                self.broken.push((b.ends, b.time_s));
                self.broken_mid_m.push(nalgebra::Vector3::from(b.midpoint_m));
                if let Some(tr) = self.tracker.as_mut() {
                    tr.break_beam(b.beam as usize, b.time_s)
                        .map_err(|e| RecordError::Format(format!("rerun: fragments: {e}")))?;
                }
            }
            Message::Frame(f) => {
                rec.set_time(f.step, f.time_s);
                let topo = self.topology.as_ref().ok_or_else(|| RecordError::Format("frame before topology".into()))?;
                self.points.clear();
                self.points.extend(f.position_m.iter().map(|p| [p[0] as f32, p[1] as f32, p[2] as f32]));
                self.colors.clear();
                match (&self.tracker, topo.beam_count()) {
                    (Some(tr), n) if n > 0 => self.colors.extend(tr.labels().iter().map(|&l| fragment_color(l))),
                    _ => {
                        let vmax = f.velocity_m_per_s.iter().map(norm).fold(f64::MIN_POSITIVE, f64::max);
                        self.colors.extend(f.velocity_m_per_s.iter().map(|v| ramp(norm(v) / vmax)));
                    }
                }
                let radii = topo.radius_m.iter().map(|&r| r as f32);
                rec.log(
                    "world/particles",
                    &Points3D::new(self.points.iter().copied())
                        .with_radii(radii)
                        .with_colors(self.colors.iter().copied()),
                )?;
                let new = &self.broken[self.broken_logged..];
                if !new.is_empty() {
                    let scale = self.colour_time_scale_s;
                    let strips = new.iter().map(|(e, _)| [self.points[e[0] as usize], self.points[e[1] as usize]]);
                    let colors = new.iter().map(|(_, t)| ramp(t / scale));
                    let radius = topo.radius_m.iter().copied().fold(f64::INFINITY, f64::min) as f32 * 0.3;
                    rec.log(
                        format!("world/broken_beams/{:05}", self.broken_batches),
                        &LineStrips3D::new(strips).with_colors(colors).with_radii([radius]),
                    )?;
                    self.broken_logged = self.broken.len();
                    self.broken_batches += 1;
                }
                self.log_counts(rec)?;
                if self.plate_box.is_none() {
                    self.plate_box = Some(plate_box(&f.position_m, &topo.radius_m));
                }
                if let Some((c, h)) = self.plate_box
                    && self.broken_mid_m.len() >= 2
                {
                    // Axis through the sample's initial centre; skip midpoints within 2 % of the
                    // sample's size of it (their azimuth is noise). h[0] = 1.5 × the size.
                    let fail = |e| RecordError::Format(format!("rerun: g(θ): {e}"));
                    let mut g = AzimuthalCorrelation::new(36).map_err(fail)?;
                    g.add(&self.broken_mid_m, [c[0] as f64, c[1] as f64], 0.02 * h[0] as f64 / 1.5).map_err(fail)?;
                    if g.n_pairs > 0 {
                        rec.log("damage/azimuthal_correlation_g", &rerun::BarChart::new(g.g()))?;
                    }
                }
            }
            Message::EnergySample(s) => {
                rec.set_time(s.step, s.energies.time_s);
                let e = &s.energies;
                for (name, v) in [
                    ("kinetic_translational_j", e.kinetic_translational_j),
                    ("kinetic_rotational_j", e.kinetic_rotational_j),
                    ("beam_elastic_j", e.beam_elastic_j),
                    ("contact_elastic_j", e.contact_elastic_j),
                    ("plate_contact_elastic_j", e.plate_contact_elastic_j),
                    ("plate_work_j", e.plate_work_j),
                    ("external_work_j", e.external_work_j),
                    ("contact_damping_dissipated_j", e.contact_damping_dissipated_j),
                    ("plate_damping_dissipated_j", e.plate_damping_dissipated_j),
                    ("friction_dissipated_j", e.friction_dissipated_j),
                    ("background_damping_dissipated_j", e.background_damping_dissipated_j),
                    ("breakage_dissipated_j", e.breakage_dissipated_j),
                    ("beam_damping_dissipated_j", e.beam_damping_dissipated_j),
                    ("balance_j", e.balance_j()),
                ] {
                    rec.log(format!("energy/{name}"), &Scalars::single(v))?;
                }
                self.log_counts(rec)?;
            }
            Message::TargetState(t) => {
                rec.set_time(t.step, t.time_s);
                rec.log("target/plate_force_n", &Scalars::single(t.plate_force_n))?;
                rec.log("target/plate_height_m", &Scalars::single(t.plate_height_m))?;
                // The slab moves only when the plate does (a static plate is logged once).
                if let Some((c, h)) = self.plate_box {
                    let moved =
                        self.last_plate_height_m.is_none_or(|z| (z - t.plate_height_m).abs() > 1e-3 * h[2] as f64);
                    if moved {
                        let centre = [c[0], c[1], t.plate_height_m as f32 - h[2]];
                        rec.log(
                            "world/plate",
                            &Boxes3D::from_centers_and_half_sizes([centre], [h])
                                .with_colors([Color::from_unmultiplied_rgba(150, 150, 160, 160)]),
                        )?;
                        self.last_plate_height_m = Some(t.plate_height_m);
                    }
                }
            }
            Message::RunEnd(r) => {
                rec.log_static("run_end", &rerun::TextDocument::new(format!("{} at step {}", r.reason, r.step)))?;
            }
        }
        Ok(())
    }

    fn log_counts(&self, rec: &Streams) -> Result<(), RecordError> {
        rec.log("counts/broken_beams", &Scalars::single(self.broken.len() as f64))?;
        if let Some(tr) = &self.tracker {
            rec.log("counts/fragments", &Scalars::single(tr.n_fragments() as f64))?;
        }
        Ok(())
    }

    fn close(&mut self) -> Result<(), RecordError> {
        let Some(Streams { file, viewer }) = self.rec.take() else { return Ok(()) };
        file.flush_blocking().map_err(|e| RecordError::Format(format!("rerun: flush: {e}")))?;
        // Dropping the last handle closes the file sink; it finishes writing then.
        drop(file);
        std::fs::rename(&self.tmp, &self.path)?;
        if let Some(v) = viewer {
            match v.flush_with_timeout(std::time::Duration::from_secs(10)) {
                Ok(()) => drop(v),
                Err(e) => {
                    // Dropping would wait for the viewer forever; the process ends soon anyway.
                    eprintln!("warning: rerun viewer: {e}; {} is complete", self.path.display());
                    std::mem::forget(v);
                }
            }
        }
        Ok(())
    }
}

/// The file stream and, when asked, the viewer's stream: every call goes to both.
struct Streams {
    file: RecordingStream,
    viewer: Option<RecordingStream>,
}

impl Streams {
    fn each(&self, mut f: impl FnMut(&RecordingStream) -> Result<(), RecordingStreamError>) -> Result<(), RecordError> {
        for r in std::iter::once(&self.file).chain(self.viewer.as_ref()) {
            f(r).map_err(|e| RecordError::Format(format!("rerun: {e}")))?;
        }
        Ok(())
    }

    fn log(&self, path: impl Into<EntityPath>, a: &impl AsComponents) -> Result<(), RecordError> {
        let path = path.into();
        self.each(|r| r.log(path.clone(), a))
    }

    fn log_static(&self, path: impl Into<EntityPath>, a: &impl AsComponents) -> Result<(), RecordError> {
        let path = path.into();
        self.each(|r| r.log_static(path.clone(), a))
    }

    fn set_time(&self, step: u64, time_s: f64) {
        let _ = self.each(|r| {
            r.set_duration_secs("sim_time", time_s);
            r.set_time_sequence("step", step as i64);
            Ok(())
        });
    }
}

fn grpc_sink(url: &str) -> Result<rerun::sink::GrpcSink, RecordError> {
    match url.parse::<rerun::external::re_uri::RedapUri>() {
        Ok(rerun::external::re_uri::RedapUri::Proxy(uri)) => Ok(rerun::sink::GrpcSink::new(uri)),
        _ => Err(RecordError::Format(format!(
            "--connect {url}: expected a Rerun proxy URL such as rerun+http://127.0.0.1:9876/proxy"
        ))),
    }
}

fn norm(v: &[f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// A blue → green → red ramp over `x` in \[0, 1] (clamped).
fn ramp(x: f64) -> Color {
    let x = if x.is_finite() { x.clamp(0.0, 1.0) } else { 0.0 };
    let (r, g, b) = if x < 0.5 { (0.0, 2.0 * x, 1.0 - 2.0 * x) } else { (2.0 * x - 1.0, 2.0 - 2.0 * x, 0.0) };
    Color::from_rgb((r * 255.0) as u8, (g * 255.0) as u8, (b * 255.0) as u8)
}

/// A distinct, deterministic colour per fragment id: hues spaced by the golden angle.
fn fragment_color(label: u32) -> Color {
    let h = (label as f64 * 0.618_033_988_749_895).fract() * 6.0;
    let k = h.floor() as u32;
    let f = h - k as f64;
    let (hi, lo, up, down) = (0.95, 0.35, 0.35 + 0.6 * f, 0.95 - 0.6 * f);
    let (r, g, b) = match k % 6 {
        0 => (hi, up, lo),
        1 => (down, hi, lo),
        2 => (lo, hi, up),
        3 => (lo, down, hi),
        4 => (up, lo, hi),
        _ => (hi, lo, down),
    };
    Color::from_rgb((r * 255.0) as u8, (g * 255.0) as u8, (b * 255.0) as u8)
}

/// The plate slab under the sample: centred below it, three sample radii wide, a fifth of the
/// sample's size thick.
fn plate_box(pos: &[[f64; 3]], radius: &[f64]) -> ([f32; 2], [f32; 3]) {
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for (p, r) in pos.iter().zip(radius) {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k] - r);
            hi[k] = hi[k].max(p[k] + r);
        }
    }
    let size = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max).max(f64::MIN_POSITIVE);
    let c = [(0.5 * (lo[0] + hi[0])) as f32, (0.5 * (lo[1] + hi[1])) as f32];
    (c, [(1.5 * size) as f32, (1.5 * size) as f32, (0.1 * size) as f32])
}

impl Stage for RerunRecorder {
    fn name(&self) -> String {
        "rerun".into()
    }

    fn on_message(&mut self, msg: &Message) -> Result<(), StageError> {
        Ok(self.write(msg)?)
    }

    fn finish(mut self: Box<Self>) -> Result<StageOutput, StageError> {
        self.close()?;
        Ok(StageOutput { files: vec![self.path.clone()], value: None })
    }
}
