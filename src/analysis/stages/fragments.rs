//! The fragment stage: the partition of the intact-beam graph (model.md §8 Fragments) kept
//! current as `BeamFailed` messages arrive ([`FragmentTracker`]), one `fragment_history` row per
//! `Frame` (N_f, m_max, second largest, M_1, M_2, M_2/M_1 from [`mass_moments`]), and at the end
//! the `fragments` table from the last frame's positions and velocities. With
//! `group_touching_fragments`, `fragments_touching` groups fragments whose particles touch at the
//! last frame ([`group_with_contacts`] over the engine's own cell-list neighbour search).
//!
//! Cost: a break is one [`FragmentTracker::break_beam`] (two interleaved searches from the beam's
//! ends, bounded by the smaller side); a frame is one pass over the fragment masses. Both are
//! measured in `benches/fragments.rs`.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::Vector3;

use super::{AnalysisOptions, FragmentEnd, Pen, TrackedFragments, close, or_nan, to_vectors};
use crate::analysis::error::{Result, bail};
use crate::analysis::fragments::{FragmentStats, FragmentTracker, group_with_contacts};
use crate::analysis::moments::mass_moments;
use crate::analysis::tables::{self, meta};
use crate::bus::{Frame, Message};
use crate::engine::neighbors::NeighborList;
use crate::record::parquet::{Cell, Table, TableSpec};

/// How this stage names itself in its errors.
const WHO: &str = "fragment stage";

pub struct FragmentStage {
    dir: PathBuf,
    options: AnalysisOptions,
    history: Table,
    fragments: TrackedFragments,
    last_frame: Option<Arc<Frame>>,
    broken: u64,
    pen: Option<Pen>,
}

impl FragmentStage {
    pub fn new(dir: &Path, options: &AnalysisOptions, pen: Option<Pen>) -> Result<Self> {
        options.validate()?;
        std::fs::create_dir_all(dir).map_err(|e| crate::analysis::AnalysisError(format!("{}: {e}", dir.display())))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            options: options.clone(),
            history: Table::create(dir, &tables::FRAGMENT_HISTORY)?,
            fragments: TrackedFragments::default(),
            last_frame: None,
            broken: 0,
            pen,
        })
    }

    /// The tracker, current up to the last message handled.
    pub fn tracker(&self) -> Option<&FragmentTracker> {
        self.fragments.tracker()
    }

    fn handle(&mut self, msg: &Message) -> Result<()> {
        self.fragments.handle(msg, WHO)?;
        match msg {
            Message::BeamFailed(_) => self.broken += 1,
            Message::Frame(f) => {
                let (t, tracker) = self.fragments.get(WHO, "Frame")?;
                if f.particle_count() != t.particle_count() {
                    bail!(
                        "fragment stage: frame at step {} has {} particles, topology {}",
                        f.step,
                        f.particle_count(),
                        t.particle_count()
                    );
                }
                let m = mass_moments(tracker.masses_kg())?;
                self.history.push(&[
                    Cell::U64(f.step),
                    Cell::F64(f.time_s),
                    Cell::U64(self.broken),
                    Cell::U64(m.n_fragments as u64),
                    Cell::F64(m.m_max),
                    Cell::F64(or_nan(m.m_second)),
                    Cell::F64(m.m1),
                    Cell::F64(m.m2),
                    Cell::F64(or_nan(m.mean_mass)),
                ])?;
                self.last_frame = Some(f.clone());
            }
            _ => {}
        }
        Ok(())
    }

    fn close(mut self) -> Result<Vec<PathBuf>> {
        let mut files = vec![close(self.history)?];
        let (topo, tracker) = self.fragments.get(WHO, "the end of the run")?;
        let Some(frame) = &self.last_frame else {
            bail!(
                "fragment stage: the run had no Frame message (the fragment table needs the final positions: publish frames, frame interval > 0)"
            )
        };
        let (mut pos, mut vel) = (Vec::new(), Vec::new());
        to_vectors(&frame.position_m, &mut pos);
        to_vectors(&frame.velocity_m_per_s, &mut vel);
        let stats = tracker.stats(&pos, &vel, &topo.radius_m)?;
        let extra = table_metadata(&topo.mass_kg, "beams", &self.options);
        files.push(write_fragment_table(&self.dir, &tables::FRAGMENTS, &stats, tracker.parents(), &extra)?);
        let mut touching = f64::NAN;
        if self.options.group_touching_fragments {
            let contacts = touching_pairs(&pos, &topo.radius_m, self.options.touching_gap_m);
            let (groups, n) = group_with_contacts(tracker.labels(), &contacts)?;
            let stats =
                crate::analysis::fragments::fragment_stats(&groups, &topo.mass_kg, &pos, &vel, &topo.radius_m, &[])?;
            let parents = vec![crate::analysis::fragments::NO_PARENT; n];
            let extra = table_metadata(&topo.mass_kg, "beams_and_contacts", &self.options);
            files.push(write_fragment_table(&self.dir, &tables::FRAGMENTS_TOUCHING, &stats, &parents, &extra)?);
            touching = n as f64;
        }
        if let Some(pen) = self.pen.take() {
            let masses: Vec<f64> = stats.iter().map(|s| s.mass_kg).collect();
            let m = mass_moments(&masses)?;
            let total: f64 = topo.mass_kg.iter().sum();
            // A fold from +0 (an empty f64 sum is −0).
            let single = stats.iter().filter(|s| s.n_particles == 1).fold(0.0, |a, s| a + s.mass_kg);
            pen.put_fragments(FragmentEnd {
                fragments: m.n_fragments as u64,
                m_max: m.m_max,
                m_second: or_nan(m.m_second),
                mean_mass: or_nan(m.mean_mass),
                fragments_touching: touching,
                mass_conservation_error: (m.total_mass_kg - total) / total,
                single_particle_mass_fraction: single / total,
                labels: tracker.labels().to_vec(),
            });
        }
        Ok(files)
    }
}

super::impl_stage!(FragmentStage, "analysis-fragments");

/// Schema metadata of a fragment table: total and smallest particle mass (so that several runs'
/// tables can be binned alike), the grouping, and the options.
pub fn table_metadata(
    particle_mass_kg: &[f64],
    grouping: &str,
    options: &AnalysisOptions,
) -> Vec<(&'static str, String)> {
    let total: f64 = particle_mass_kg.iter().sum();
    let min = particle_mass_kg.iter().copied().fold(f64::INFINITY, f64::min);
    vec![
        (meta::TOTAL_MASS_KG, format!("{total:?}")),
        (meta::PARTICLE_MASS_MIN_KG, format!("{min:?}")),
        (meta::GROUPING, grouping.to_string()),
        (meta::OPTIONS, options.to_json()),
    ]
}

/// Writes one row per fragment (`fragments` or `fragments_touching`); `parents` is indexed by
/// fragment id. Mass fractions are relative to the sum of the fragment masses.
pub fn write_fragment_table(
    dir: &Path,
    spec: &TableSpec,
    stats: &[FragmentStats],
    parents: &[u32],
    extra: &[(&str, String)],
) -> Result<PathBuf> {
    let total: f64 = stats.iter().map(|s| s.mass_kg).sum();
    let mut t = Table::create_with_metadata(dir, spec, extra)?;
    for s in stats {
        let frac = s.mass_kg / total;
        let Some(&parent) = parents.get(s.id as usize) else {
            bail!("write_fragment_table: no parent entry for fragment {}", s.id);
        };
        t.push(&[
            Cell::U32(s.id),
            Cell::U32(parent),
            Cell::U32(s.n_particles),
            Cell::F64(s.mass_kg),
            Cell::F64(frac),
            Cell::F64(frac.cbrt()),
            Cell::F64(s.centroid_m.x),
            Cell::F64(s.centroid_m.y),
            Cell::F64(s.centroid_m.z),
            Cell::F64(s.velocity_m_s.x),
            Cell::F64(s.velocity_m_s.y),
            Cell::F64(s.velocity_m_s.z),
            Cell::F64(s.equivalent_diameter_m),
            Cell::F64(s.separation_time_s),
        ])?;
    }
    close(t)
}

/// Pairs of particles whose surface gap is at most `gap_m` (≥ 0) at positions `pos`, from the
/// engine's cell-list search (skin = the gap, or a hair above 0 so the list is valid), sorted.
pub fn touching_pairs(pos: &[Vector3<f64>], radius_m: &[f64], gap_m: f64) -> Vec<[u32; 2]> {
    let r_min = radius_m.iter().copied().fold(f64::INFINITY, f64::min);
    let skin = gap_m.max(1e-9 * r_min).max(f64::MIN_POSITIVE);
    let mut list = NeighborList::new(pos.len(), skin);
    list.rebuild(pos, radius_m);
    list.pairs
        .iter()
        .copied()
        .filter(|&[i, j]| {
            let (i, j) = (i as usize, j as usize);
            (pos[i] - pos[j]).norm() - radius_m[i] - radius_m[j] <= gap_m
        })
        .collect()
}
