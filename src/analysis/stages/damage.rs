//! The damage stage (model.md §8 "Meridional crack angular correlation", "Damage maps",
//! "Damage evolution plots"): from the `BeamFailed` messages, with the initial configuration
//! (first `Frame`) and the beam ends (`Topology`):
//!
//! - `azimuthal_correlation`: g(θ) of broken-beam midpoints (where they broke, i.e. the
//!   configuration at failure) about the impact axis through the specimen's initial centre of
//!   mass, per time window of `damage_window_s` and cumulated up to each window's end;
//! - `polar_orientation`: |cos θ| of broken beams' axes against z, taken in the initial
//!   configuration (the bond direction in the specimen), per window and cumulated, with the ratio
//!   to all initial beams (removes the packing's own anisotropy);
//! - `damage_map`: (r, h) bins of broken / initial beams at their initial midpoints, h above the
//!   initial plate surface;
//! - `damage_front`: every `front_window_s`, the breaks of the last window and their maximum and
//!   mean height above the plate (the plate height of the latest `TargetState` at the break);
//! - the failure-mode shares for the summary: tension, compression (strain term larger, by the
//!   sign of the strain) and bending, and breaks in the contact zone;
//! - for the summary, broken / initial beams in four equal height bands of the initial
//!   configuration (lowest sphere bottom to highest sphere top, [`HeightBands`]), by the same
//!   initial midpoints as the damage map.
//!
//! Everything is computed in `finish` from the stored breaks (a few tens of bytes each), in
//! message order, so live and replay give identical tables.

use std::f64::consts::PI;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::Vector3;

use super::{AnalysisOptions, DamageEnd, MAX_TABLE_ROWS, Pen, close, need_topology, to_vectors, window_count};
use crate::analysis::damage::{AzimuthalCorrelation, DamageMap, HeightBands, PolarOrientation, damage_front};
use crate::analysis::error::{AnalysisError, Result, bail};
use crate::analysis::tables;
use crate::bus::{Message, Topology};
use crate::engine::state::FailureMode;
use crate::record::parquet::{Cell, Table};

/// One break as the stage keeps it.
#[derive(Clone, Copy, Debug)]
struct Break {
    time_s: f64,
    beam: u32,
    midpoint_m: Vector3<f64>,
    /// Midpoint height above the plate at the time of the break \[m].
    height_m: f64,
    mode: FailureMode,
    strain: f64,
}

/// The initial configuration.
struct Reference {
    position_m: Vec<Vector3<f64>>,
    /// Initial centre of mass, x and y: the impact axis.
    axis_xy_m: [f64; 2],
    /// max |x_p − c| + r_p.
    radius_m: f64,
    /// Lowest particle bottom, the plate height when no `TargetState` arrives.
    lowest_m: f64,
    /// Highest particle top: with `lowest_m` the specimen's initial height (the height bands).
    highest_m: f64,
}

pub struct DamageStage {
    dir: PathBuf,
    options: AnalysisOptions,
    topology: Option<Arc<Topology>>,
    reference: Option<Reference>,
    initial_plate_m: Option<f64>,
    plate_m: Option<f64>,
    breaks: Vec<Break>,
    last_time_s: f64,
    pen: Option<Pen>,
}

impl DamageStage {
    pub fn new(dir: &Path, options: &AnalysisOptions, pen: Option<Pen>) -> Result<Self> {
        options.validate()?;
        std::fs::create_dir_all(dir).map_err(|e| AnalysisError(format!("{}: {e}", dir.display())))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            options: options.clone(),
            topology: None,
            reference: None,
            initial_plate_m: None,
            plate_m: None,
            breaks: Vec::new(),
            last_time_s: 0.0,
            pen,
        })
    }

    fn plate_now(&self) -> f64 {
        self.plate_m.or(self.reference.as_ref().map(|r| r.lowest_m)).unwrap_or(0.0)
    }

    fn handle(&mut self, msg: &Message) -> Result<()> {
        self.last_time_s = self.last_time_s.max(msg.time_s());
        match msg {
            Message::Topology(t) => self.topology = Some(t.clone()),
            Message::Frame(f) if self.reference.is_none() => {
                let t = need_topology(&self.topology, "damage stage", "Frame")?;
                if f.particle_count() != t.particle_count() {
                    bail!(
                        "damage stage: first frame has {} particles, topology {}",
                        f.particle_count(),
                        t.particle_count()
                    );
                }
                let mut position_m = Vec::new();
                to_vectors(&f.position_m, &mut position_m);
                let total: f64 = t.mass_kg.iter().sum();
                let c = position_m.iter().zip(&t.mass_kg).fold(Vector3::zeros(), |a, (p, m)| a + *m * p) / total;
                let radius_m = position_m.iter().zip(&t.radius_m).map(|(p, r)| (p - c).norm() + r).fold(0.0, f64::max);
                let lowest_m = position_m.iter().zip(&t.radius_m).map(|(p, r)| p.z - r).fold(f64::INFINITY, f64::min);
                let highest_m =
                    position_m.iter().zip(&t.radius_m).map(|(p, r)| p.z + r).fold(f64::NEG_INFINITY, f64::max);
                self.reference = Some(Reference { position_m, axis_xy_m: [c.x, c.y], radius_m, lowest_m, highest_m });
            }
            Message::TargetState(s) => {
                self.initial_plate_m.get_or_insert(s.plate_height_m);
                self.plate_m = Some(s.plate_height_m);
            }
            Message::BeamFailed(b) => {
                need_topology(&self.topology, "damage stage", "BeamFailed")?;
                let midpoint_m = Vector3::new(b.midpoint_m[0], b.midpoint_m[1], b.midpoint_m[2]);
                let height_m = midpoint_m.z - self.plate_now();
                self.breaks.push(Break {
                    time_s: b.time_s,
                    beam: b.beam,
                    midpoint_m,
                    height_m,
                    mode: b.mode,
                    strain: b.strain,
                });
            }
            _ => {}
        }
        Ok(())
    }

    fn close(mut self) -> Result<Vec<PathBuf>> {
        let topo = need_topology(&self.topology, "damage stage", "finish")?.clone();
        let Some(reference) = self.reference.take() else {
            bail!(
                "damage stage: the run had no Frame message (it needs the initial configuration: publish frames, frame interval > 0)"
            )
        };
        let o = &self.options;
        let plate0 = self.initial_plate_m.unwrap_or(reference.lowest_m);
        let ends = &topo.beam_ends;
        let ref_pos = &reference.position_m;
        let axis_of = |b: usize| ref_pos[ends[b][1] as usize] - ref_pos[ends[b][0] as usize];
        let mid_of = |b: usize| 0.5 * (ref_pos[ends[b][0] as usize] + ref_pos[ends[b][1] as usize]);
        if let Some(b) = self.breaks.iter().find(|b| b.beam as usize >= ends.len()) {
            bail!("damage stage: broken beam {} out of range ({} beams)", b.beam, ends.len());
        }
        let min_radius_m = o.azimuth_min_radius_fraction * reference.radius_m;
        let t_end = self.last_time_s.max(self.breaks.last().map_or(0.0, |b| b.time_s));
        // A replay or a scene checked without its end could still ask for windows beyond any
        // table: refuse before allocating or looping over them.
        if let Some(e) = o.window_problems(t_end).first() {
            bail!("damage stage: {e}");
        }
        let mut files = Vec::new();

        // Angular distributions per window.
        let w = o.damage_window_s;
        let n_windows = window_count(t_end, w, MAX_TABLE_ROWS).unwrap_or(1) as usize;
        let mut initial = PolarOrientation::new(o.polar_bins)?;
        for b in 0..ends.len() {
            if topo.intact[b] {
                initial.add_axis(&axis_of(b))?;
            }
        }
        let times: Vec<f64> = self.breaks.iter().map(|b| b.time_s).collect();
        let mut g_table = Table::create(&self.dir, &tables::AZIMUTHAL_CORRELATION)?;
        let mut p_table = Table::create(&self.dir, &tables::POLAR_ORIENTATION)?;
        let mut points = Vec::new();
        for k in 0..n_windows {
            let (t0, t1) = (k as f64 * w, (k + 1) as f64 * w);
            let lo = times.partition_point(|&t| t < t0);
            // The last window also takes a break exactly at its end.
            let hi = if k + 1 == n_windows { times.len() } else { times.partition_point(|&t| t < t1) };
            for (scope, range) in [("window", lo..hi), ("cumulative", 0..hi)] {
                let set = &self.breaks[range];
                points.clear();
                points.extend(set.iter().map(|b| b.midpoint_m));
                let mut g = AzimuthalCorrelation::new(o.azimuth_bins)?;
                g.add(&points, reference.axis_xy_m, min_radius_m)?;
                let gv = g.g();
                let dt = PI / o.azimuth_bins as f64;
                for bin in 0..o.azimuth_bins {
                    g_table.push(&[
                        Cell::Str(Some(scope)),
                        Cell::U32(k as u32),
                        Cell::F64(t0),
                        Cell::F64(t1),
                        Cell::F64(bin as f64 * dt),
                        Cell::F64((bin + 1) as f64 * dt),
                        Cell::U64(g.n_points),
                        Cell::U64(g.pair_counts[bin]),
                        Cell::F64(gv.get(bin).copied().unwrap_or(f64::NAN)),
                    ])?;
                }
                let mut p = PolarOrientation::new(o.polar_bins)?;
                for b in set {
                    p.add_axis(&axis_of(b.beam as usize))?;
                }
                let density = p.density();
                let ratio = p.ratio_to(&initial).unwrap_or_default();
                let dc = 1.0 / o.polar_bins as f64;
                for bin in 0..o.polar_bins {
                    let (c0, c1) = (bin as f64 * dc, ((bin + 1) as f64 * dc).min(1.0));
                    p_table.push(&[
                        Cell::Str(Some(scope)),
                        Cell::U32(k as u32),
                        Cell::F64(t0),
                        Cell::F64(t1),
                        Cell::F64(c0),
                        Cell::F64(c1),
                        Cell::F64(c1.acos()),
                        Cell::F64(c0.acos()),
                        Cell::U64(p.counts[bin]),
                        Cell::F64(density.get(bin).copied().unwrap_or(f64::NAN)),
                        Cell::F64(ratio.get(bin).copied().unwrap_or(f64::NAN)),
                    ])?;
                }
            }
        }
        files.push(close(g_table)?);
        files.push(close(p_table)?);

        // Damage map over the initially intact beams, initial configuration.
        let mut broken = vec![false; ends.len()];
        for b in &self.breaks {
            broken[b.beam as usize] = true;
        }
        let beams: Vec<usize> = (0..ends.len()).filter(|&b| topo.intact[b]).collect();
        let mids: Vec<Vector3<f64>> = beams.iter().map(|&b| mid_of(b)).collect();
        let intact_end: Vec<bool> = beams.iter().map(|&b| !broken[b]).collect();
        let mut t = Table::create(&self.dir, &tables::DAMAGE_MAP)?;
        if !mids.is_empty() {
            // Bins fixed by the specimen's bounding sphere (radius R about its centre of mass):
            // r in [0, R], h from the lowest surface point up 2R, which holds every midpoint. Bin
            // (k, l) is then the same region of every realization of a specimen, however it was
            // rotated, and realizations pool by summing counts ([`pool_damage_maps`]).
            let radius = reference.radius_m;
            let h_low = reference.lowest_m - plate0;
            let mut map =
                DamageMap::new(radius, h_low, h_low + 2.0 * radius, o.damage_map_r_bins, o.damage_map_h_bins)?;
            map.add_realization(&mids, &intact_end, reference.axis_xy_m, plate0)?;
            let damage = map.damage();
            let (dr, dh) = (map.r_max_m / map.n_r as f64, (map.h_max_m - map.h_min_m) / map.n_h as f64);
            for l in 0..map.n_h {
                for k in 0..map.n_r {
                    let i = l * map.n_r + k;
                    t.push(&[
                        Cell::U32(k as u32),
                        Cell::U32(l as u32),
                        Cell::F64(k as f64 * dr),
                        Cell::F64((k + 1) as f64 * dr),
                        Cell::F64(map.h_min_m + l as f64 * dh),
                        Cell::F64(map.h_min_m + (l + 1) as f64 * dh),
                        Cell::U64(map.initial[i]),
                        Cell::U64(map.broken[i]),
                        Cell::F64(damage[i]),
                    ])?;
                }
            }
        }
        files.push(close(t)?);

        // Damage front.
        let fw = o.front_window_s;
        let n_front = window_count(t_end, fw, MAX_TABLE_ROWS).unwrap_or(1) as usize;
        let heights: Vec<f64> = self.breaks.iter().map(|b| b.height_m).collect();
        let front = damage_front(&times, &heights, &front_windows(n_front, fw, t_end))?;
        let mut t = Table::create(&self.dir, &tables::DAMAGE_FRONT)?;
        for p in &front {
            t.push(&[
                Cell::F64(p.time_s),
                Cell::U64(p.n_failures as u64),
                Cell::F64(p.max_height_m),
                Cell::F64(p.mean_height_m),
            ])?;
        }
        files.push(close(t)?);

        if let Some(pen) = self.pen.take() {
            let zone_m = o.contact_zone_height_fraction * 2.0 * reference.radius_m;
            let count = |f: &dyn Fn(&Break) -> bool| self.breaks.iter().filter(|b| f(b)).count() as u64;
            let mut all = AzimuthalCorrelation::new(o.azimuth_bins)?;
            points.clear();
            points.extend(self.breaks.iter().map(|b| b.midpoint_m));
            all.add(&points, reference.axis_xy_m, min_radius_m)?;
            // The same initially intact beams and initial midpoints as the damage map.
            let mid_z: Vec<f64> = mids.iter().map(|m| m.z).collect();
            let broken_end: Vec<bool> = intact_end.iter().map(|&ok| !ok).collect();
            let bands = HeightBands::new(reference.lowest_m, reference.highest_m, &mid_z, &broken_end)?;
            pen.put_damage(DamageEnd {
                tension: count(&|b| b.mode == FailureMode::Strain && b.strain > 0.0),
                compression: count(&|b| b.mode == FailureMode::Strain && b.strain <= 0.0),
                bending: count(&|b| b.mode == FailureMode::Bending),
                contact_zone: count(&|b| mid_of(b.beam as usize).z - plate0 < zone_m),
                contact_zone_height_m: zone_m,
                azimuthal_peak_rad: all.first_peak_rad(o.azimuth_peak_min_angle_rad, 1).unwrap_or(f64::NAN),
                bands,
            });
        }
        Ok(files)
    }
}

super::impl_stage!(DamageStage, "analysis-damage");

/// The damage front's `n` consecutive windows (k·w, (k+1)·w]: each edge is one expression, so
/// neighbours share it bit for bit, and the last ends at the run's end `t_end_s` if that lies in
/// the rounding sliver past n·w (`window_count`), so no window reaches past the run.
fn front_windows(n: usize, w: f64, t_end_s: f64) -> Vec<(f64, f64)> {
    let mut windows: Vec<(f64, f64)> = (0..n).map(|k| (k as f64 * w, (k + 1) as f64 * w)).collect();
    if let Some(last) = windows.last_mut() {
        last.1 = last.1.max(t_end_s);
    }
    windows
}

/// One bin of damage maps pooled over realizations.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PooledDamageBin {
    pub r_bin: u32,
    pub h_bin: u32,
    pub initial_beams: u64,
    pub broken_beams: u64,
}

impl PooledDamageBin {
    /// Broken over initial beams, summed over the realizations (NaN for an empty bin).
    pub fn damage(&self) -> f64 {
        if self.initial_beams == 0 { f64::NAN } else { self.broken_beams as f64 / self.initial_beams as f64 }
    }
}

/// The damage map averaged over realizations (model.md §8): the `damage_map` tables of several
/// runs of one parameter set, summed bin by bin. Bins are fixed by each run's specimen radius
/// (see the stage), so realizations of one specimen share them; tables with a different bin
/// layout are an error. In SQL the same is
/// `SELECT r_bin, h_bin, sum(broken_beams) / sum(initial_beams) FROM 'OUT/runs/*/*/tables/damage_map.parquet' GROUP BY ALL`.
pub fn pool_damage_maps(paths: &[std::path::PathBuf]) -> Result<Vec<PooledDamageBin>> {
    use arrow::array::{Array, UInt32Array, UInt64Array};
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
    if paths.is_empty() {
        bail!("pool_damage_maps: no tables");
    }
    let mut pooled: Vec<PooledDamageBin> = Vec::new();
    for (run, path) in paths.iter().enumerate() {
        let err = |e: &dyn std::fmt::Display| AnalysisError(format!("pool_damage_maps {}: {e}", path.display()));
        let file = std::fs::File::open(path).map_err(|e| err(&e))?;
        let mut bins = Vec::new();
        for batch in
            ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| err(&e))?.build().map_err(|e| err(&e))?
        {
            let batch = batch.map_err(|e| err(&e))?;
            let col = |name: &str| batch.column_by_name(name).ok_or_else(|| err(&format!("no {name} column")));
            let u32s = |name: &str| -> Result<UInt32Array> {
                col(name)?
                    .as_any()
                    .downcast_ref::<UInt32Array>()
                    .cloned()
                    .ok_or_else(|| err(&format!("{name} is not uint32")))
            };
            let u64s = |name: &str| -> Result<UInt64Array> {
                col(name)?
                    .as_any()
                    .downcast_ref::<UInt64Array>()
                    .cloned()
                    .ok_or_else(|| err(&format!("{name} is not uint64")))
            };
            let (r, h, i, b) = (u32s("r_bin")?, u32s("h_bin")?, u64s("initial_beams")?, u64s("broken_beams")?);
            for k in 0..batch.num_rows() {
                bins.push(PooledDamageBin {
                    r_bin: r.value(k),
                    h_bin: h.value(k),
                    initial_beams: i.value(k),
                    broken_beams: b.value(k),
                });
            }
        }
        if run == 0 {
            pooled = bins;
            continue;
        }
        if bins.len() != pooled.len() || bins.iter().zip(&pooled).any(|(a, p)| (a.r_bin, a.h_bin) != (p.r_bin, p.h_bin))
        {
            bail!(
                "pool_damage_maps: {} has {} bins in another layout than {} ({} bins); pool runs of one set of analysis options",
                path.display(),
                bins.len(),
                paths[0].display(),
                pooled.len()
            );
        }
        for (p, a) in pooled.iter_mut().zip(&bins) {
            p.initial_beams += a.initial_beams;
            p.broken_beams += a.broken_beams;
        }
    }
    Ok(pooled)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::Frame;

    /// Topology, two frames 1 µs apart and the end of a three-particle chain, through a damage
    /// stage with `options`; the result of its close.
    fn run(options: &AnalysisOptions, name: &str) -> Result<Vec<PathBuf>> {
        let dir = std::env::temp_dir().join(format!("sonofrag-damage-stage-{}-{name}", std::process::id()));
        let mut stage = DamageStage::new(&dir, options, None)?;
        let topology = Topology {
            radius_m: vec![2.5e-4; 3],
            mass_kg: vec![1.0; 3],
            beam_ends: vec![[0, 1], [1, 2]],
            rest_length_m: vec![5e-4; 2],
            strain_threshold: vec![0.02; 2],
            bending_threshold_rad: vec![0.05; 2],
            intact: vec![true; 2],
        };
        stage.handle(&Message::Topology(Arc::new(topology)))?;
        for (step, time_s) in [(0, 0.0), (333, 1e-6)] {
            stage.handle(&Message::Frame(Arc::new(Frame {
                step,
                time_s,
                position_m: vec![[0.0, 0.0, 2.5e-4], [5e-4, 0.0, 2.5e-4], [1e-3, 0.0, 2.5e-4]],
                orientation: vec![[1.0, 0.0, 0.0, 0.0]; 3],
                velocity_m_per_s: vec![[0.0; 3]; 3],
                angular_velocity_rad_per_s: vec![[0.0; 3]; 3],
            })))?;
        }
        let out = stage.close();
        let _ = std::fs::remove_dir_all(&dir);
        out
    }

    /// A 60 µs run of 3 ns steps with 1 µs front windows: 60 windows (not the 61 that
    /// ceil(60.000000000000007) once gave, the last one past the run), each edge shared bit for
    /// bit with the next, the last ending at the run's end; breaks on the edges (steps 3000 and
    /// 4000) and at the very end are each counted once.
    #[test]
    fn front_windows_partition_the_run() {
        let dt = 3e-9;
        let t_end = 20_000.0 * dt;
        let n = window_count(t_end, 1e-6, MAX_TABLE_ROWS).unwrap() as usize;
        let w = front_windows(n, 1e-6, t_end);
        assert_eq!(w.len(), 60);
        assert!(w.windows(2).all(|p| p[0].1.to_bits() == p[1].0.to_bits()));
        assert_eq!((w[0].0, w[59].1), (0.0, t_end));
        let times: Vec<f64> = [1u32, 3000, 3001, 4000, 19_999, 20_000].iter().map(|&s| f64::from(s) * dt).collect();
        let front = damage_front(&times, &[1e-3; 6], &w).unwrap();
        assert_eq!(front.iter().map(|p| p.n_failures).sum::<usize>(), 6);
    }

    /// A window of 1e-300 s over a 1 µs run once overflowed an allocation (front) or looped for
    /// ever (g(θ)); it is now an error naming the option, its value and the bound.
    #[test]
    fn tiny_windows_are_an_error_not_a_panic_or_a_hang() {
        for (options, field) in [
            (AnalysisOptions { front_window_s: 1e-300, ..Default::default() }, "analysis.front_window_s"),
            (AnalysisOptions { damage_window_s: 1e-300, ..Default::default() }, "analysis.damage_window_s"),
        ] {
            let e = run(&options, field).unwrap_err().to_string();
            assert!(e.contains(&format!("{field} = 1e-300")) && e.contains("table rows"), "{e}");
        }
        // The defaults over the same run write their tables.
        assert_eq!(run(&AnalysisOptions::default(), "defaults").unwrap().len(), 4);
    }
}
