//! The analysis as pipeline stages: each is a [`Stage`] that runs live (behind the engine's
//! `Publisher`) and on replay (`record::replay::replay`) and writes Parquet tables
//! (`analysis::tables`, `schemas/analysis_tables.json`) into one folder.
//!
//! - [`fragments::FragmentStage`]: the fragment partition kept current as beams break, a row per
//!   frame (N_f, m_max, second largest, M2/M1), and a row per fragment at the end.
//! - [`mass::MassStage`]: F(m) per run, the Åström fits (τ fixed at 5/3 and free), Q3(s) and its
//!   Weibull fit; [`mass::accumulate_fragment_tables`] pools several runs' fragment tables.
//! - [`damage::DamageStage`]: g(θ) and polar orientation of broken beams in time windows, the
//!   (r, h) damage map, the damage front and the failure-mode shares.
//! - [`energy::EnergyStage`]: the energy balance over time and where the input went.
//! - [`summary::SummaryStage`]: one row per run with the end values of all the others.
//!
//! Every stage reads only the messages (no engine state), so live and replay see the same input
//! and write the same bytes. The stages run on their own threads; the summary gets the other
//! stages' end values through a [`Board`] that each of them fills in its `finish` (or leaves
//! empty if it faulted: its pen is released when the stage is dropped).

/// `impl Stage` for an analysis stage with `handle(&mut self, &Message) -> Result<()>` and
/// `close(self) -> Result<Vec<PathBuf>>`: errors become stage faults, files the stage output.
macro_rules! impl_stage {
    ($ty:ty, $name:literal) => {
        impl crate::bus::Stage for $ty {
            fn name(&self) -> String {
                $name.into()
            }

            fn on_message(&mut self, msg: &crate::bus::Message) -> std::result::Result<(), crate::bus::StageError> {
                Ok(self.handle(msg)?)
            }

            fn finish(self: Box<Self>) -> std::result::Result<crate::bus::StageOutput, crate::bus::StageError> {
                Ok(crate::bus::StageOutput { files: (*self).close()?, value: None })
            }
        }
    };
}
pub(crate) use impl_stage;

pub mod damage;
pub mod energy;
pub mod fragments;
pub mod mass;
pub mod summary;

use std::path::{Path, PathBuf};
use std::sync::{Arc, Condvar, Mutex};

use serde::{Deserialize, Serialize};

use super::error::{AnalysisError, Result, bail};
use super::fragments::FragmentTracker;
use super::mass_distribution::{AstromParams, Normalisation};
use crate::bus::{Message, Stage, Topology};
use crate::scene::{SceneError, fmt_number};

/// How F(m) is normalised (see `mass_distribution`): the paper's practical form per realization
/// by default.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MassNormalisation {
    #[default]
    PerRealization,
    PerFragment,
}

impl MassNormalisation {
    pub fn to_normalisation(self) -> Normalisation {
        match self {
            MassNormalisation::PerRealization => Normalisation::PerRealization,
            MassNormalisation::PerFragment => Normalisation::PerFragment,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            MassNormalisation::PerRealization => "per_realization",
            MassNormalisation::PerFragment => "per_fragment",
        }
    }
}

/// Start of the Åström fit (normalised masses). The amplitude is not given: it is set so that
/// the start integrates to the observed number of fragments.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AstromStart {
    pub beta: f64,
    pub tau: f64,
    pub m0: f64,
    pub m1: f64,
}

impl Default for AstromStart {
    fn default() -> Self {
        // β between the seed's two regimes (0.99 at 145 m/s, 0.01 at 200 m/s); m̄0, m̄1 of the
        // order of C08's fit at 122.5 m/s (model.md §9).
        Self { beta: 0.5, tau: 5.0 / 3.0, m0: 0.02, m1: 0.08 }
    }
}

/// Options of the analysis stages (`[analysis]` of a scene, or the CLI). Every field has a
/// default; lengths in m, times in s.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AnalysisOptions {
    /// Also write `fragments_touching`: fragments joined by contacts grouped (not the paper's
    /// fragment definition, model.md §8).
    pub group_touching_fragments: bool,
    /// Two particles touch when their surface gap |x_i − x_j| − r_i − r_j is at most this \[m].
    pub touching_gap_m: f64,
    /// F(m) bins per decade (model.md §8: 5–10; ≤ 14 keeps both one-particle masses of the
    /// bi-disperse packing in the first bin).
    pub mass_bins_per_decade: usize,
    pub mass_normalisation: MassNormalisation,
    /// Åström fit range: only bins wholly inside [min, max] (normalised mass), and above
    /// `astrom_fit_min_particles`.
    pub astrom_fit_m_min: f64,
    pub astrom_fit_m_max: f64,
    /// The fit also leaves out bins whose lower edge lies below this many smallest-particle
    /// masses. Fragments of a few particles have discrete masses, so the narrow log bins there
    /// hold structural zeros (no fragment mass lies between one and two particles) that no
    /// smooth F(m) can follow. Above ~10 particles a 10-per-decade bin is ≥ 2.6 particles wide
    /// and the spread of the bi-disperse n-particle masses closes the gaps (tested in
    /// analysis::mass_distribution). 0 fits from the first bin. See docs/decisions.md.
    pub astrom_fit_min_particles: f64,
    pub astrom_start: AstromStart,
    /// Smallest s fitted by the Q3 Weibull form ("large fragments", model.md §8).
    pub weibull_s_min: f64,
    /// Width of the time windows of g(θ) and of the polar orientation \[s].
    pub damage_window_s: f64,
    pub azimuth_bins: usize,
    /// Midpoints closer to the impact axis than this fraction of the specimen radius are left out
    /// of g(θ) (their azimuth is noise).
    pub azimuth_min_radius_fraction: f64,
    /// The summary's g(θ) peak is the first beyond this angle (steps over the same-plane peak).
    pub azimuth_peak_min_angle_rad: f64,
    pub polar_bins: usize,
    pub damage_map_r_bins: usize,
    pub damage_map_h_bins: usize,
    /// Sliding window of the damage front \[s]; it is evaluated every window.
    pub front_window_s: f64,
    /// The contact zone: initial midpoint height above the plate below this fraction of the
    /// specimen diameter.
    pub contact_zone_height_fraction: f64,
}

impl Default for AnalysisOptions {
    fn default() -> Self {
        Self {
            group_touching_fragments: false,
            touching_gap_m: 0.0,
            mass_bins_per_decade: 10,
            mass_normalisation: MassNormalisation::PerRealization,
            astrom_fit_m_min: 0.0,
            astrom_fit_m_max: 1.0,
            astrom_fit_min_particles: 10.0,
            astrom_start: AstromStart::default(),
            weibull_s_min: 0.2,
            damage_window_s: 2e-6,
            azimuth_bins: 36,
            azimuth_min_radius_fraction: 0.1,
            azimuth_peak_min_angle_rad: 20f64.to_radians(),
            polar_bins: 10,
            damage_map_r_bins: 10,
            damage_map_h_bins: 20,
            front_window_s: 1e-6,
            contact_zone_height_fraction: 0.1,
        }
    }
}

/// Most rows an analysis option may ask of one table: the windows of the damage front, the
/// windows × bins of g(θ) and of the polar orientation (each also recomputed over every break so
/// far), the cells of the damage map. 10⁶ rows are tens of MB and seconds to write; the defaults
/// over the longest default run (400 µs) ask for at most 14 400.
pub const MAX_TABLE_ROWS: u64 = 1_000_000;

/// Windows of `window_s` covering `duration_s` (at least one), or `None` beyond `max`: the count
/// is taken in f64 first, so a tiny window can neither overflow nor ask for a huge loop. A
/// duration that is a whole number of windows up to rounding (60 µs / 1 µs = 60.000000000000007)
/// is that many windows, not one more past the end of the run; the last window then also takes
/// what lies in the rounding sliver after n·window_s.
pub fn window_count(duration_s: f64, window_s: f64, max: u64) -> Option<u64> {
    let r = duration_s / window_s;
    let n = if (r - r.round()).abs() <= 1e-9 * r.round() { r.round() } else { r.ceil() };
    let n = n.max(1.0);
    (n <= max as f64).then_some(n as u64)
}

impl AnalysisOptions {
    /// Every field out of its range, each naming the field (`analysis.<name>`), the value and the
    /// allowed range. The windows are checked against a run's duration by [`Self::window_problems`].
    pub fn problems(&self) -> Vec<SceneError> {
        let o = self;
        let mut out = Vec::new();
        let mut bad = |name: &str, v: String, allowed: String| {
            out.push(SceneError::new(format!("analysis.{name}"), v, allowed));
        };
        let num = fmt_number;
        let finite_in = |v: f64, ok: bool| v.is_finite() && ok;
        for (name, v) in [
            ("touching_gap_m", o.touching_gap_m),
            ("astrom_fit_m_min", o.astrom_fit_m_min),
            ("astrom_fit_min_particles", o.astrom_fit_min_particles),
        ] {
            if !finite_in(v, v >= 0.0) {
                bad(name, num(v), "finite and >= 0".into());
            }
        }
        for (name, v, max) in [
            ("mass_bins_per_decade", o.mass_bins_per_decade, 1000),
            ("azimuth_bins", o.azimuth_bins, 3600),
            ("polar_bins", o.polar_bins, 3600),
            ("damage_map_r_bins", o.damage_map_r_bins, 10_000),
            ("damage_map_h_bins", o.damage_map_h_bins, 10_000),
        ] {
            if v == 0 || v > max {
                bad(name, v.to_string(), format!("in 1..={max}"));
            }
        }
        let cells = o.damage_map_r_bins as u64 * o.damage_map_h_bins as u64;
        if cells > MAX_TABLE_ROWS && o.damage_map_r_bins <= 10_000 && o.damage_map_h_bins <= 10_000 {
            bad(
                "damage_map_h_bins",
                o.damage_map_h_bins.to_string(),
                format!(
                    "at most {} with damage_map_r_bins = {}: the map's r × h cells at most {MAX_TABLE_ROWS}",
                    MAX_TABLE_ROWS / o.damage_map_r_bins as u64,
                    o.damage_map_r_bins
                ),
            );
        }
        if o.astrom_fit_m_min.is_finite() && !(o.astrom_fit_m_max > o.astrom_fit_m_min) {
            bad(
                "astrom_fit_m_max",
                num(o.astrom_fit_m_max),
                format!("> astrom_fit_m_min = {}", num(o.astrom_fit_m_min)),
            );
        }
        let s = &o.astrom_start;
        if !(0.0..=1.0).contains(&s.beta) {
            bad("astrom_start.beta", num(s.beta), "in [0, 1]".into());
        }
        if !finite_in(s.tau, s.tau > 0.0 && s.tau < 10.0) {
            bad("astrom_start.tau", num(s.tau), "in (0, 10)".into());
        }
        for (name, v) in [
            ("astrom_start.m0", s.m0),
            ("astrom_start.m1", s.m1),
            ("damage_window_s", o.damage_window_s),
            ("front_window_s", o.front_window_s),
        ] {
            if !finite_in(v, v > 0.0) {
                bad(name, num(v), "finite and > 0".into());
            }
        }
        if !(0.0..1.0).contains(&o.weibull_s_min) {
            bad("weibull_s_min", num(o.weibull_s_min), "in [0, 1)".into());
        }
        if !(0.0..1.0).contains(&o.azimuth_min_radius_fraction) {
            bad("azimuth_min_radius_fraction", num(o.azimuth_min_radius_fraction), "in [0, 1)".into());
        }
        if !(0.0..std::f64::consts::PI).contains(&o.azimuth_peak_min_angle_rad) {
            bad("azimuth_peak_min_angle_rad", num(o.azimuth_peak_min_angle_rad), "in [0, pi)".into());
        }
        if !(0.0..=1.0).contains(&o.contact_zone_height_fraction) {
            bad("contact_zone_height_fraction", num(o.contact_zone_height_fraction), "in [0, 1]".into());
        }
        out
    }

    /// The windows of a run of `duration_s` that would ask for more than [`MAX_TABLE_ROWS`] rows
    /// of a table (g(θ) and the polar orientation: two scopes × windows × bins; the damage front:
    /// one row a window). Windows or bins out of their own range are left to [`Self::problems`].
    pub fn window_problems(&self, duration_s: f64) -> Vec<SceneError> {
        let o = self;
        let mut out = Vec::new();
        let bins = o.azimuth_bins.max(o.polar_bins) as u64;
        for (name, window_s, rows_per_window) in
            [("damage_window_s", o.damage_window_s, 2 * bins), ("front_window_s", o.front_window_s, 1)]
        {
            if !(window_s.is_finite() && window_s > 0.0) || rows_per_window == 0 {
                continue;
            }
            let max_windows = MAX_TABLE_ROWS / rows_per_window;
            if window_count(duration_s, window_s, max_windows).is_none() {
                let per = if rows_per_window > 1 {
                    format!("2 scopes × max(azimuth_bins, polar_bins) = {rows_per_window} table rows a window")
                } else {
                    "one table row a window".to_string()
                };
                out.push(SceneError::new(
                    format!("analysis.{name}"),
                    fmt_number(window_s),
                    format!(
                        "at least {} s for a run of {} s ({per}, at most {MAX_TABLE_ROWS} table rows)",
                        fmt_number(duration_s / max_windows as f64),
                        fmt_number(duration_s)
                    ),
                ));
            }
        }
        out
    }

    /// Checks every field; the error lists every problem, each naming the field, its value and
    /// the allowed range.
    pub fn validate(&self) -> Result<()> {
        let problems = self.problems();
        if problems.is_empty() {
            return Ok(());
        }
        let list: Vec<String> = problems.iter().map(ToString::to_string).collect();
        bail!("{}", list.join("; "))
    }

    /// The options as JSON, stored in the tables' metadata.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("options serialise")
    }

    pub(crate) fn astrom_start_params(&self) -> AstromParams {
        let s = self.astrom_start;
        AstromParams { amplitude: 1.0, beta: s.beta, tau: s.tau, m0: s.m0, m1: s.m1 }
    }
}

/// The standard analysis: fragments, mass distribution, damage, energy and the summary, writing
/// their tables into `out_dir` (created if needed). Pass the result to the `Publisher` (live) or
/// to `record::replay::replay`, next to the recorders.
pub fn standard(out_dir: &Path, options: &AnalysisOptions) -> Result<Vec<Box<dyn Stage>>> {
    options.validate()?;
    std::fs::create_dir_all(out_dir)
        .map_err(|e| AnalysisError(format!("analysis: cannot create the output folder {}: {e}", out_dir.display())))?;
    let board = Board::new();
    let stages: Vec<Box<dyn Stage>> = vec![
        Box::new(fragments::FragmentStage::new(out_dir, options, Some(board.pen(Slot::Fragments)))?),
        Box::new(mass::MassStage::new(out_dir, options, Some(board.pen(Slot::Mass)))?),
        Box::new(damage::DamageStage::new(out_dir, options, Some(board.pen(Slot::Damage)))?),
        Box::new(energy::EnergyStage::new(out_dir, options, Some(board.pen(Slot::Energy)))?),
        Box::new(summary::SummaryStage::new(out_dir, board)?),
    ];
    Ok(stages)
}

// ---------------------------------------------------------------------------------------------
// The board: end values handed from the stages to the summary.

/// End values of the fragment stage.
#[derive(Clone, Debug, Default)]
pub struct FragmentEnd {
    pub fragments: u64,
    pub m_max: f64,
    pub m_second: f64,
    pub mean_mass: f64,
    /// NaN when grouping is off.
    pub fragments_touching: f64,
    pub mass_conservation_error: f64,
    /// Mass in fragments of exactly one particle at the end / total mass.
    pub single_particle_mass_fraction: f64,
    /// Fragment id of each particle at the end (beam partition).
    pub labels: Vec<u32>,
}

/// End values of the mass stage (NaN where a fit failed).
#[derive(Clone, Copy, Debug)]
pub struct MassEnd {
    pub fixed: AstromParams,
    pub fixed_sigma: AstromParams,
    pub fixed_chi2_per_dof: f64,
    pub free: AstromParams,
    pub free_sigma: AstromParams,
    pub weibull_s_c: f64,
    pub weibull_k_s: f64,
}

/// End values of the damage stage.
#[derive(Clone, Copy, Debug)]
pub struct DamageEnd {
    pub tension: u64,
    pub compression: u64,
    pub bending: u64,
    pub contact_zone: u64,
    pub contact_zone_height_m: f64,
    pub azimuthal_peak_rad: f64,
    /// Broken / initial beams by height band of the initial configuration.
    pub bands: crate::analysis::damage::HeightBands,
}

/// End values of the energy stage.
#[derive(Clone, Copy, Debug)]
pub struct EnergyEnd {
    pub initial_mechanical_j: f64,
    pub plate_work_in_j: f64,
    pub plate_work_j: f64,
    pub dissipated_j: f64,
    pub breakage_dissipated_j: f64,
    pub balance_drift_j: f64,
    /// Kinetic + elastic energy at the last sample: after the contact, what the sphere keeps.
    pub final_mechanical_j: f64,
}

/// Which stage a [`Pen`] writes for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Slot {
    Fragments,
    Mass,
    Damage,
    Energy,
}

#[derive(Default)]
struct BoardState {
    /// Pens not yet released.
    open: usize,
    fragments: Option<FragmentEnd>,
    mass: Option<MassEnd>,
    damage: Option<DamageEnd>,
    energy: Option<EnergyEnd>,
}

/// Shared by the stages of one [`standard`] set.
#[derive(Clone, Default)]
pub struct Board(Arc<(Mutex<BoardState>, Condvar)>);

/// Everything on the board once every pen is released.
#[derive(Clone, Debug, Default)]
pub struct BoardValues {
    pub fragments: Option<FragmentEnd>,
    pub mass: Option<MassEnd>,
    pub damage: Option<DamageEnd>,
    pub energy: Option<EnergyEnd>,
}

impl Board {
    pub fn new() -> Self {
        Self::default()
    }

    /// A pen for one stage; the board waits for it until it is dropped.
    pub fn pen(&self, slot: Slot) -> Pen {
        self.0.0.lock().unwrap_or_else(|e| e.into_inner()).open += 1;
        Pen { board: self.clone(), slot }
    }

    /// Blocks until every pen is released, then returns what was written.
    pub fn wait(&self) -> BoardValues {
        let (lock, cv) = &*self.0;
        let mut s = lock.lock().unwrap_or_else(|e| e.into_inner());
        while s.open > 0 {
            s = cv.wait(s).unwrap_or_else(|e| e.into_inner());
        }
        BoardValues { fragments: s.fragments.clone(), mass: s.mass, damage: s.damage, energy: s.energy }
    }
}

/// A stage's right to write its end values; released (and the summary woken) on drop, whether
/// or not anything was written.
pub struct Pen {
    board: Board,
    slot: Slot,
}

impl Pen {
    fn with<F: FnOnce(&mut BoardState)>(&self, f: F) {
        f(&mut self.board.0.0.lock().unwrap_or_else(|e| e.into_inner()));
    }

    pub fn put_fragments(&self, v: FragmentEnd) {
        debug_assert_eq!(self.slot, Slot::Fragments);
        self.with(|s| s.fragments = Some(v));
    }

    pub fn put_mass(&self, v: MassEnd) {
        debug_assert_eq!(self.slot, Slot::Mass);
        self.with(|s| s.mass = Some(v));
    }

    pub fn put_damage(&self, v: DamageEnd) {
        debug_assert_eq!(self.slot, Slot::Damage);
        self.with(|s| s.damage = Some(v));
    }

    pub fn put_energy(&self, v: EnergyEnd) {
        debug_assert_eq!(self.slot, Slot::Energy);
        self.with(|s| s.energy = Some(v));
    }
}

impl Drop for Pen {
    fn drop(&mut self) {
        let (lock, cv) = &*self.board.0;
        lock.lock().unwrap_or_else(|e| e.into_inner()).open -= 1;
        cv.notify_all();
    }
}

// ---------------------------------------------------------------------------------------------
// Shared helpers of the stages.

/// The topology, or an error naming the stage and the message that came too early.
pub(crate) fn need_topology<'a>(t: &'a Option<Arc<Topology>>, who: &str, what: &str) -> Result<&'a Arc<Topology>> {
    match t {
        Some(t) => Ok(t),
        None => bail!("{who}: {what} before the Topology message"),
    }
}

/// The fragments of a run as its messages arrive: the topology and the partition of its
/// intact-beam graph ([`FragmentTracker`]), which the fragment and mass stages both keep.
#[derive(Default)]
pub(crate) struct TrackedFragments {
    topology: Option<Arc<Topology>>,
    tracker: Option<FragmentTracker>,
}

impl TrackedFragments {
    /// Starts the partition on `Topology` and breaks a beam on `BeamFailed` (an error, naming
    /// `who`, if that comes first); every other message leaves it alone.
    pub(crate) fn handle(&mut self, msg: &Message, who: &str) -> Result<()> {
        match msg {
            Message::Topology(t) => {
                self.tracker = Some(FragmentTracker::new(t.particle_count(), &t.beam_ends, &t.intact, &t.mass_kg)?);
                self.topology = Some(t.clone());
            }
            Message::BeamFailed(b) => {
                need_topology(&self.topology, who, "BeamFailed")?;
                self.tracker.as_mut().expect("built with the topology").break_beam(b.beam as usize, b.time_s)?;
            }
            _ => {}
        }
        Ok(())
    }

    /// The topology and the partition, or an error naming `who` and the message `what` that
    /// needed them before the topology came.
    pub(crate) fn get(&self, who: &str, what: &str) -> Result<(&Arc<Topology>, &FragmentTracker)> {
        let topology = need_topology(&self.topology, who, what)?;
        Ok((topology, self.tracker.as_ref().expect("built with the topology")))
    }

    pub(crate) fn tracker(&self) -> Option<&FragmentTracker> {
        self.tracker.as_ref()
    }
}

/// Positions of a frame as nalgebra vectors, into a reused buffer.
pub(crate) fn to_vectors(v: &[[f64; 3]], out: &mut Vec<nalgebra::Vector3<f64>>) {
    out.clear();
    out.extend(v.iter().map(|p| nalgebra::Vector3::new(p[0], p[1], p[2])));
}

/// NaN for `None`.
pub(crate) fn or_nan(v: Option<f64>) -> f64 {
    v.unwrap_or(f64::NAN)
}

/// Closes a table, mapping the recorder's error.
pub(crate) fn close(t: crate::record::parquet::Table) -> Result<PathBuf> {
    Ok(t.close()?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::BeamFailed;
    use crate::engine::state::FailureMode;

    fn failed(beam: u32) -> Message {
        Message::BeamFailed(BeamFailed {
            step: 1,
            time_s: 3e-9,
            beam,
            ends: [beam, beam + 1],
            midpoint_m: [0.0; 3],
            strain: 0.02,
            theta_i_rad: 0.0,
            theta_j_rad: 0.0,
            strain_term: 1.0,
            bending_term: 0.0,
            mode: FailureMode::Strain,
            energy_j: 0.0,
        })
    }

    /// A chain of three particles (beams 0–1 and 1–2): breaking beam 1 leaves fragments of
    /// masses m0 + m1 and m2; a break before the topology is an error naming the stage.
    #[test]
    fn tracked_fragments_follow_breaks_and_need_the_topology_first() {
        let mut f = TrackedFragments::default();
        let err = f.handle(&failed(0), "mass stage").unwrap_err().to_string();
        assert!(err.contains("mass stage: BeamFailed before the Topology message"), "{err}");
        assert!(f.get("mass stage", "the end of the run").is_err());
        let topology = Topology {
            radius_m: vec![2.5e-4; 3],
            mass_kg: vec![1.0, 2.0, 4.0],
            beam_ends: vec![[0, 1], [1, 2]],
            rest_length_m: vec![5e-4; 2],
            strain_threshold: vec![0.02; 2],
            bending_threshold_rad: vec![0.05; 2],
            intact: vec![true; 2],
        };
        f.handle(&Message::Topology(Arc::new(topology)), "mass stage").unwrap();
        assert_eq!(f.get("mass stage", "Frame").unwrap().1.masses_kg(), &[7.0]);
        f.handle(&failed(1), "mass stage").unwrap();
        let mut masses = f.tracker().unwrap().masses_kg().to_vec();
        masses.sort_by(f64::total_cmp);
        // Masses are small integers, exact in f64 through the tracker's subtraction.
        assert_eq!(masses, [3.0, 4.0]);
    }
}

#[cfg(test)]
mod option_tests {
    use super::*;

    /// Every bad option is reported, not just the first, each with its field, value and range.
    #[test]
    fn every_bad_option_is_listed() {
        let o = AnalysisOptions { azimuth_bins: 0, polar_bins: 0, front_window_s: -1.0, ..Default::default() };
        let p = o.problems();
        let fields: Vec<&str> = p.iter().map(|e| e.field.as_str()).collect();
        assert_eq!(fields, ["analysis.azimuth_bins", "analysis.polar_bins", "analysis.front_window_s"], "{p:?}");
        assert_eq!((p[0].value.as_str(), p[0].allowed.as_str()), ("0", "in 1..=3600"));
        assert_eq!((p[2].value.as_str(), p[2].allowed.as_str()), ("-1", "finite and > 0"));
        let e = o.validate().unwrap_err().to_string();
        assert!(e.contains("azimuth_bins") && e.contains("polar_bins") && e.contains("front_window_s"), "{e}");
        assert!(AnalysisOptions::default().validate().is_ok());
    }

    /// The damage map's cells are bounded together, not only each axis.
    #[test]
    fn the_damage_map_is_bounded_in_cells() {
        let o = AnalysisOptions { damage_map_r_bins: 10_000, damage_map_h_bins: 10_000, ..Default::default() };
        let p = o.problems();
        assert_eq!(p.len(), 1, "{p:?}");
        assert_eq!((p[0].field.as_str(), p[0].value.as_str()), ("analysis.damage_map_h_bins", "10000"));
        assert!(p[0].allowed.contains("at most 100 with damage_map_r_bins = 10000"), "{p:?}");
    }

    /// Windows are counted without overflow, and bounded against the run's duration.
    #[test]
    fn windows_are_counted_and_bounded() {
        assert_eq!(window_count(1.0, 0.25, 100), Some(4));
        // Whole numbers of windows up to rounding, either side, are not one window more.
        assert_eq!(window_count(20_000.0 * 3e-9, 1e-6, 100), Some(60));
        assert_eq!(window_count(6e-5, 1e-6, 100), Some(60));
        assert_eq!(window_count(6e-5, 2e-6, 100), Some(30));
        assert_eq!(window_count(6.1e-5, 2e-6, 100), Some(31));
        assert_eq!(window_count(1.0, 0.25, 3), None);
        assert_eq!(window_count(0.0, 2e-6, 100), Some(1));
        assert_eq!(window_count(1e-6, 1e-300, u64::MAX), None);
        // The defaults over the longest default run, 400 µs.
        assert!(AnalysisOptions::default().window_problems(400e-6).is_empty());
        let o = AnalysisOptions { damage_window_s: 1e-300, front_window_s: 1e-11, ..Default::default() };
        let p = o.window_problems(1e-6);
        assert_eq!(p.len(), 1, "{p:?}");
        assert_eq!((p[0].field.as_str(), p[0].value.as_str()), ("analysis.damage_window_s", "1e-300"));
        // 2 scopes × 36 bins = 72 rows a window: at most 13 888 windows of 1 µs.
        assert!(p[0].allowed.contains("at least 7.2") && p[0].allowed.contains("1000000 table rows"), "{p:?}");
    }
}
