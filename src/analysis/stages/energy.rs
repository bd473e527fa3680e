//! The energy stage (model.md §8 Energetics; seed §3): one `energy_balance` row per
//! `EnergySample` from the engine's accounting (kinetic, elastic, each dissipation channel, plate
//! and external work, the balance and its drift), and at the end `energy_partition`: the sources
//! (initial mechanical energy, plate work, external work) and where they went (final kinetic and
//! elastic energy, each dissipation channel, the balance drift), as fractions of the input.
//!
//! The energy a vibrating plate pumps in: the plate work is signed (the plate both pushes the
//! sample and takes energy back when it recedes under a contact), so besides the net work the
//! stage sums the positive and the negative increments of the plate work between consecutive
//! samples, `plate_work_in_j` and `plate_work_out_j`. At the sampling resolution this is the
//! integral of the positive and negative parts of the plate power; sampling every step makes it
//! exact up to the engine's quadrature.

use std::path::{Path, PathBuf};

use super::{AnalysisOptions, EnergyEnd, Pen, close};
use crate::analysis::error::{AnalysisError, Result, bail};
use crate::analysis::tables;
use crate::bus::Message;
use crate::engine::energy::Energies;
use crate::record::parquet::{Cell, Table};

pub struct EnergyStage {
    dir: PathBuf,
    table: Table,
    first: Option<Energies>,
    last: Option<Energies>,
    work_in_j: f64,
    work_out_j: f64,
    pen: Option<Pen>,
}

fn elastic_j(e: &Energies) -> f64 {
    e.beam_elastic_j + e.contact_elastic_j + e.plate_contact_elastic_j
}

impl EnergyStage {
    pub fn new(dir: &Path, options: &AnalysisOptions, pen: Option<Pen>) -> Result<Self> {
        options.validate()?;
        std::fs::create_dir_all(dir).map_err(|e| AnalysisError(format!("{}: {e}", dir.display())))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            table: Table::create(dir, &tables::ENERGY_BALANCE)?,
            first: None,
            last: None,
            work_in_j: 0.0,
            work_out_j: 0.0,
            pen,
        })
    }

    fn handle(&mut self, msg: &Message) -> Result<()> {
        let Message::EnergySample(s) = msg else { return Ok(()) };
        let e = s.energies;
        if let Some(prev) = &self.last {
            let d = e.plate_work_j - prev.plate_work_j;
            if d > 0.0 {
                self.work_in_j += d;
            } else {
                self.work_out_j -= d;
            }
        }
        let first = *self.first.get_or_insert(e);
        self.table.push(&[
            Cell::U64(s.step),
            Cell::F64(e.time_s),
            Cell::F64(e.kinetic_j()),
            Cell::F64(elastic_j(&e)),
            Cell::F64(e.contact_damping_dissipated_j),
            Cell::F64(e.plate_damping_dissipated_j),
            Cell::F64(e.friction_dissipated_j),
            Cell::F64(e.background_damping_dissipated_j),
            Cell::F64(e.breakage_dissipated_j),
            Cell::F64(e.beam_damping_dissipated_j),
            Cell::F64(e.dissipated_j()),
            Cell::F64(e.plate_work_j),
            Cell::F64(self.work_in_j),
            Cell::F64(self.work_out_j),
            Cell::F64(e.external_work_j),
            Cell::F64(e.balance_j()),
            Cell::F64(e.balance_j() - first.balance_j()),
        ])?;
        self.last = Some(e);
        Ok(())
    }

    fn close(mut self) -> Result<Vec<PathBuf>> {
        let mut files = vec![close(self.table)?];
        let (Some(first), Some(last)) = (self.first, self.last) else {
            bail!("energy stage: the run had no EnergySample message (publish energies, energy interval > 0)");
        };
        // Sources are counted from the first sample on, so the first sample's work and
        // dissipation (zero in a fresh run) are subtracted.
        let initial = first.mechanical_j();
        let plate = last.plate_work_j - first.plate_work_j;
        let external = last.external_work_j - first.external_work_j;
        let input = initial + plate + external;
        let drift = last.balance_j() - first.balance_j();
        let rows: [(&str, &str, f64); 12] = [
            ("initial_mechanical", "source", initial),
            ("plate_work", "source", plate),
            ("external_work", "source", external),
            ("final_kinetic", "sink", last.kinetic_j()),
            ("final_elastic", "sink", elastic_j(&last)),
            ("contact_damping", "sink", last.contact_damping_dissipated_j - first.contact_damping_dissipated_j),
            ("plate_damping", "sink", last.plate_damping_dissipated_j - first.plate_damping_dissipated_j),
            ("friction", "sink", last.friction_dissipated_j - first.friction_dissipated_j),
            (
                "background_damping",
                "sink",
                last.background_damping_dissipated_j - first.background_damping_dissipated_j,
            ),
            ("breakage", "sink", last.breakage_dissipated_j - first.breakage_dissipated_j),
            ("beam_damping", "sink", last.beam_damping_dissipated_j - first.beam_damping_dissipated_j),
            // Sinks + (−drift) = sources: the energy the books lack closes them. It is named apart
            // from `balance_drift_j` (energy_balance, analysis_summary), whose sign it reverses.
            ("unaccounted", "sink", -drift),
        ];
        let mut t = Table::create(&self.dir, &tables::ENERGY_PARTITION)?;
        for (name, side, v) in rows {
            t.push(&[Cell::Str(Some(name)), Cell::Str(Some(side)), Cell::F64(v), Cell::F64(v / input)])?;
        }
        files.push(close(t)?);
        if let Some(pen) = self.pen.take() {
            pen.put_energy(EnergyEnd {
                initial_mechanical_j: initial,
                plate_work_in_j: self.work_in_j,
                plate_work_j: plate,
                dissipated_j: last.dissipated_j() - first.dissipated_j(),
                breakage_dissipated_j: last.breakage_dissipated_j - first.breakage_dissipated_j,
                balance_drift_j: drift,
                final_mechanical_j: last.mechanical_j(),
            });
        }
        Ok(files)
    }
}

super::impl_stage!(EnergyStage, "analysis-energy");
