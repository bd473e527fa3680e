//! The summary stage: one `analysis_summary` row per run with the end values of the other
//! stages (read from the [`Board`] once they have all finished), the time the last beam broke,
//! and the specific breakage energy.
//!
//! **Specific breakage energy.** Per broken beam: dissipated (and breakage-released) energy over
//! the number of broken beams. Per new fragment surface: a broken beam becomes fragment surface
//! only if its two ends end in different fragments (a beam broken inside a fragment is internal
//! damage). Each such *surface beam* opens two faces of the beam's circular section,
//! π d_b²/4 each, with d_b = `material.beam_diameter_m` of the run's scene (from `RunStart`). So
//! A_new = 2 · (surface beams) · π d_b²/4, and the specific energy is dissipated energy / A_new
//! \[J/m²]. It is a proxy of the new surface (a bond stands for the contact face between two
//! spheres, not for a measured area); see docs/decisions.md.
//!
//! **Fidelity** (does the ball split along meridional cracks, or is it crushed from the contact
//! up?): `broken_beam_fraction` = broken beams / beams intact in the `Topology` (t = 0);
//! `single_particle_mass_fraction` = mass in one-particle fragments of the final beam partition
//! / total mass (fragment stage); and by height band of the initial configuration (four equal
//! slices from the lowest sphere bottom to the highest sphere top, band 1 next to the plate,
//! each beam by its initial midpoint; damage stage, [`HeightBands`]) the broken fraction of the
//! band's beams and the band's share of all breaks. `sonofrag fidelity` prints them
//! (`analysis::fidelity`).
//!
//! [`HeightBands`]: crate::analysis::damage::HeightBands

use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::{Board, close, need_topology};
use crate::analysis::damage::HEIGHT_BANDS;
use crate::analysis::error::{AnalysisError, Result};
use crate::analysis::tables;
use crate::bus::{Message, RunStart, Topology};
use crate::record::parquet::{Cell, Table};

pub struct SummaryStage {
    dir: PathBuf,
    board: Board,
    run_start: Option<Arc<RunStart>>,
    topology: Option<Arc<Topology>>,
    broken: Vec<u32>,
    last_break_s: f64,
    final_time_s: f64,
}

impl SummaryStage {
    pub fn new(dir: &Path, board: Board) -> Result<Self> {
        std::fs::create_dir_all(dir).map_err(|e| AnalysisError(format!("{}: {e}", dir.display())))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            board,
            run_start: None,
            topology: None,
            broken: Vec::new(),
            last_break_s: f64::NAN,
            final_time_s: 0.0,
        })
    }

    fn handle(&mut self, msg: &Message) -> Result<()> {
        self.final_time_s = self.final_time_s.max(msg.time_s());
        match msg {
            Message::RunStart(r) => self.run_start = Some(r.clone()),
            Message::Topology(t) => self.topology = Some(t.clone()),
            Message::BeamFailed(b) => {
                need_topology(&self.topology, "summary stage", "BeamFailed")?;
                self.broken.push(b.beam);
                self.last_break_s = b.time_s;
            }
            _ => {}
        }
        Ok(())
    }

    fn close(self) -> Result<Vec<PathBuf>> {
        // Waits until every other stage of the set has finished (or been dropped).
        let v = self.board.wait();
        let nan = f64::NAN;
        let beam_diameter_m = self.run_start.as_ref().map_or(nan, |r| beam_diameter_m(&r.scene_toml));
        let surface_beams = match (&v.fragments, &self.topology) {
            (Some(f), Some(t)) if f.labels.len() == t.particle_count() => self
                .broken
                .iter()
                .filter(|&&b| {
                    let [i, j] = t.beam_ends[b as usize];
                    f.labels[i as usize] != f.labels[j as usize]
                })
                .count() as u64,
            _ => 0,
        };
        let new_surface_m2 = 2.0 * surface_beams as f64 * std::f64::consts::PI * beam_diameter_m.powi(2) / 4.0;
        let n_broken = self.broken.len() as u64;
        let f = v.fragments.as_ref();
        let m = v.mass.as_ref();
        let d = v.damage.as_ref();
        let e = v.energy.as_ref();
        let per_beam = |x: f64| if n_broken > 0 { x / n_broken as f64 } else { nan };
        let dissipated = e.map_or(nan, |e| e.dissipated_j);
        let name = self.run_start.as_ref().map_or("", |r| r.scene_name.as_str());
        // Fidelity: broken over the beams intact at the start, and the damage by height band.
        let initial_beams = self.topology.as_ref().map_or(0, |t| t.intact.iter().filter(|&&ok| ok).count());
        let broken_fraction = if initial_beams > 0 { n_broken as f64 / initial_beams as f64 } else { nan };
        let bands = d.map(|d| d.bands);
        let band_fraction = bands.map_or([nan; HEIGHT_BANDS], |b| b.broken_fraction());
        let band_share = bands.map_or([nan; HEIGHT_BANDS], |b| b.break_share());
        let mut t = Table::create(&self.dir, &tables::ANALYSIS_SUMMARY)?;
        t.push(&[
            Cell::Str(Some(name)),
            Cell::F64(self.final_time_s),
            Cell::U64(n_broken),
            Cell::F64(self.last_break_s),
            Cell::F64(f.map_or(nan, |f| f.fragments as f64)),
            Cell::F64(f.map_or(nan, |f| f.m_max)),
            Cell::F64(f.map_or(nan, |f| f.m_second)),
            Cell::F64(f.map_or(nan, |f| f.mean_mass)),
            Cell::F64(f.map_or(nan, |f| f.fragments_touching)),
            Cell::F64(f.map_or(nan, |f| f.mass_conservation_error)),
            Cell::F64(m.map_or(nan, |m| m.fixed.beta)),
            Cell::F64(m.map_or(nan, |m| m.fixed_sigma.beta)),
            Cell::F64(m.map_or(nan, |m| m.fixed.m0)),
            Cell::F64(m.map_or(nan, |m| m.fixed.m1)),
            Cell::F64(m.map_or(nan, |m| m.fixed_chi2_per_dof)),
            Cell::F64(m.map_or(nan, |m| m.free.tau)),
            Cell::F64(m.map_or(nan, |m| m.free_sigma.tau)),
            Cell::F64(m.map_or(nan, |m| m.free.beta)),
            Cell::F64(m.map_or(nan, |m| m.weibull_s_c)),
            Cell::F64(m.map_or(nan, |m| m.weibull_k_s)),
            Cell::U64(d.map_or(0, |d| d.tension)),
            Cell::U64(d.map_or(0, |d| d.compression)),
            Cell::U64(d.map_or(0, |d| d.bending)),
            Cell::U64(d.map_or(0, |d| d.contact_zone)),
            Cell::F64(d.map_or(nan, |d| d.contact_zone_height_m)),
            Cell::F64(d.map_or(nan, |d| d.azimuthal_peak_rad)),
            Cell::F64(e.map_or(nan, |e| e.initial_mechanical_j)),
            Cell::F64(e.map_or(nan, |e| e.plate_work_in_j)),
            Cell::F64(e.map_or(nan, |e| e.plate_work_j)),
            Cell::F64(dissipated),
            Cell::F64(e.map_or(nan, |e| e.breakage_dissipated_j)),
            Cell::F64(per_beam(dissipated)),
            Cell::F64(per_beam(e.map_or(nan, |e| e.breakage_dissipated_j))),
            Cell::U64(surface_beams),
            Cell::F64(new_surface_m2),
            Cell::F64(if new_surface_m2 > 0.0 { dissipated / new_surface_m2 } else { nan }),
            Cell::F64(e.map_or(nan, |e| e.balance_drift_j)),
            Cell::F64(e.map_or(nan, |e| e.final_mechanical_j)),
            Cell::F64(e.map_or(nan, |e| e.final_mechanical_j / e.initial_mechanical_j)),
            Cell::F64(broken_fraction),
            Cell::F64(f.map_or(nan, |f| f.single_particle_mass_fraction)),
            Cell::F64(bands.map_or(nan, |b| b.band_height_m)),
            Cell::F64(band_fraction[0]),
            Cell::F64(band_fraction[1]),
            Cell::F64(band_fraction[2]),
            Cell::F64(band_fraction[3]),
            Cell::F64(band_share[0]),
            Cell::F64(band_share[1]),
            Cell::F64(band_share[2]),
            Cell::F64(band_share[3]),
        ])?;
        Ok(vec![close(t)?])
    }
}

super::impl_stage!(SummaryStage, "analysis-summary");

/// `material.beam_diameter_m` of a scene's TOML text (the scene's default when the scene does not
/// set it); NaN if the text does not parse. Only the `[material]` table is read, so a scene the
/// engine accepts always yields its beam diameter here.
fn beam_diameter_m(scene_toml: &str) -> f64 {
    #[derive(serde::Deserialize)]
    struct MaterialOnly {
        #[serde(default)]
        material: crate::scene::Material,
    }
    toml::from_str::<MaterialOnly>(scene_toml).map_or(f64::NAN, |s| s.material.beam_diameter_m)
}
