//! The Parquet recorder: tidy tables, one row per entity and time, units in the field metadata
//! (`unit`, `description`), zstd-compressed. Layout and columns: schemas/tables.json, which a test
//! checks against [`TABLES`].
//!
//! One folder per run holds `frames.parquet`, `breaks.parquet`, `energies.parquet`,
//! `target.parquet` and `summary.parquet`, so one glob (`OUT/runs/*/*/tables/energies.parquet`) reads a sweep.
//! Each file is written as `<name>.tmp` and renamed on finish.

use std::collections::HashMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow::array::{ArrayRef, Float64Array, StringArray, UInt32Array, UInt64Array};
use arrow::datatypes::{DataType, Field, Schema, SchemaRef};
use arrow::record_batch::RecordBatch;
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;

use super::{RecordError, temporary_path};
use crate::bus::{Message, MessageKind, RunEnd, RunStart, Stage, StageError, StageOutput};

/// Column type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ColType {
    U32,
    U64,
    F64,
    Utf8,
    /// Nullable UTF-8.
    OptUtf8,
}

impl ColType {
    /// The type's name in the JSON schema documents of `schemas/`.
    pub fn schema_name(self) -> &'static str {
        match self {
            ColType::U32 => "uint32",
            ColType::U64 => "uint64",
            ColType::F64 => "float64",
            ColType::Utf8 | ColType::OptUtf8 => "utf8",
        }
    }
}

/// One column: name, type, unit, description.
pub type ColSpec = (&'static str, ColType, &'static str, &'static str);

/// A column in the JSON schema documents of `schemas/`: name, type, unit, description.
pub fn column_schema(&(name, ty, unit, description): &ColSpec) -> serde_json::Value {
    serde_json::json!({"name": name, "type": ty.schema_name(), "unit": unit, "description": description})
}

/// One table: file stem, what a row is, columns.
pub struct TableSpec {
    pub name: &'static str,
    pub row: &'static str,
    pub columns: &'static [ColSpec],
}

use ColType::*;

pub const FRAMES: TableSpec = TableSpec {
    name: "frames",
    row: "one particle in one frame",
    columns: &[
        ("step", U64, "1", "step of the frame"),
        ("time_s", F64, "s", "simulated time"),
        ("particle", U32, "index", "particle index (Topology order)"),
        ("x_m", F64, "m", "centre x"),
        ("y_m", F64, "m", "centre y"),
        ("z_m", F64, "m", "centre z"),
        ("qw", F64, "1", "orientation quaternion w (body to lab)"),
        ("qx", F64, "1", "orientation quaternion x"),
        ("qy", F64, "1", "orientation quaternion y"),
        ("qz", F64, "1", "orientation quaternion z"),
        ("vx_m_per_s", F64, "m/s", "velocity x"),
        ("vy_m_per_s", F64, "m/s", "velocity y"),
        ("vz_m_per_s", F64, "m/s", "velocity z"),
        ("wx_rad_per_s", F64, "rad/s", "angular velocity x, lab frame"),
        ("wy_rad_per_s", F64, "rad/s", "angular velocity y, lab frame"),
        ("wz_rad_per_s", F64, "rad/s", "angular velocity z, lab frame"),
    ],
};

pub const BREAKS: TableSpec = TableSpec {
    name: "breaks",
    row: "one beam failure (model.md §3)",
    columns: &[
        ("step", U64, "1", "step of the failure"),
        ("time_s", F64, "s", "simulated time"),
        ("beam", U32, "index", "beam index (Topology order)"),
        ("i", U32, "index", "first end"),
        ("j", U32, "index", "second end"),
        ("mid_x_m", F64, "m", "midpoint x"),
        ("mid_y_m", F64, "m", "midpoint y"),
        ("mid_z_m", F64, "m", "midpoint z"),
        ("strain", F64, "1", "axial strain at failure"),
        ("theta_i_rad", F64, "rad", "bending angle at end i"),
        ("theta_j_rad", F64, "rad", "bending angle at end j"),
        ("strain_term", F64, "1", "strain term of the criterion"),
        ("bending_term", F64, "1", "bending term of the criterion"),
        ("mode", Utf8, "", "the larger term: strain or bending"),
        ("energy_j", F64, "J", "strain energy released"),
    ],
};

pub const ENERGIES: TableSpec = TableSpec {
    name: "energies",
    row: "one energy sample (model.md §8)",
    columns: &[
        ("step", U64, "1", "step"),
        ("time_s", F64, "s", "simulated time"),
        ("kinetic_translational_j", F64, "J", "translational kinetic energy"),
        ("kinetic_rotational_j", F64, "J", "rotational kinetic energy"),
        ("beam_elastic_j", F64, "J", "elastic energy in intact beams"),
        ("contact_elastic_j", F64, "J", "Hertz energy of sphere contacts"),
        ("plate_contact_elastic_j", F64, "J", "Hertz energy of plate contacts"),
        ("plate_work_j", F64, "J", "work done by the plate"),
        ("external_work_j", F64, "J", "work of constant external loads"),
        ("contact_damping_dissipated_j", F64, "J", "dissipated by contact damping"),
        ("plate_damping_dissipated_j", F64, "J", "dissipated by plate damping"),
        ("friction_dissipated_j", F64, "J", "dissipated by friction"),
        ("background_damping_dissipated_j", F64, "J", "dissipated by background damping"),
        ("breakage_dissipated_j", F64, "J", "released by broken beams"),
        ("beam_damping_dissipated_j", F64, "J", "dissipated by beam damping"),
        ("balance_j", F64, "J", "mechanical + dissipated - work in (constant in exact arithmetic)"),
    ],
};

pub const TARGET: TableSpec = TableSpec {
    name: "target",
    row: "the target plate at one step",
    columns: &[
        ("step", U64, "1", "step"),
        ("time_s", F64, "s", "simulated time"),
        ("plate_height_m", F64, "m", "plate surface height"),
        ("plate_velocity_m_per_s", F64, "m/s", "plate surface velocity along z"),
        ("plate_force_n", F64, "N", "total force of the plate on the sample"),
        ("touching_particles", U64, "1", "particles touching the plate"),
    ],
};

pub const SUMMARY: TableSpec = TableSpec {
    name: "summary",
    row: "one run",
    columns: &[
        ("scene_name", Utf8, "", "scene name"),
        ("program_version", Utf8, "", "sonofrag version"),
        ("seeds", Utf8, "", "JSON object of the run's seeds by purpose"),
        ("specimen_hash", OptUtf8, "", "specimen content hash (fnv1a64:...), null without a specimen file"),
        ("time_step_s", F64, "s", "integration time step"),
        ("particles", U64, "1", "particle count"),
        ("beams", U64, "1", "beam count at the start"),
        ("frames", U64, "1", "frames recorded"),
        ("end_reason", Utf8, "", "why the run stopped; missing_run_end if the recording has no RunEnd"),
        ("steps", U64, "1", "last step"),
        ("final_time_s", F64, "s", "simulated time at the end"),
        ("broken_beams", U64, "1", "beams broken during the run"),
        ("backpressure_wait_s", F64, "s", "wall time the simulation waited on slow stages"),
    ],
};

/// Every table, in file order.
pub const TABLES: [&TableSpec; 5] = [&FRAMES, &BREAKS, &ENERGIES, &TARGET, &SUMMARY];

/// The Arrow schema of a table, units and descriptions in the field metadata.
pub fn arrow_schema(spec: &TableSpec) -> SchemaRef {
    let fields: Vec<Field> = spec
        .columns
        .iter()
        .map(|&(name, ty, unit, desc)| {
            let (dt, nullable) = match ty {
                U32 => (DataType::UInt32, false),
                U64 => (DataType::UInt64, false),
                F64 => (DataType::Float64, false),
                Utf8 => (DataType::Utf8, false),
                OptUtf8 => (DataType::Utf8, true),
            };
            let md = HashMap::from([("unit".to_string(), unit.to_string()), ("description".to_string(), desc.into())]);
            Field::new(name, dt, nullable).with_metadata(md)
        })
        .collect();
    let md = HashMap::from([
        ("sonofrag.table".to_string(), spec.name.to_string()),
        ("sonofrag.row".to_string(), spec.row.to_string()),
        ("sonofrag.format_version".to_string(), "1".to_string()),
    ]);
    Arc::new(Schema::new(fields).with_metadata(md))
}

enum Col {
    U32(Vec<u32>),
    U64(Vec<u64>),
    F64(Vec<f64>),
    Str(Vec<Option<String>>),
}

impl Col {
    fn take(&mut self) -> ArrayRef {
        match self {
            Col::U32(v) => Arc::new(UInt32Array::from(std::mem::take(v))),
            Col::U64(v) => Arc::new(UInt64Array::from(std::mem::take(v))),
            Col::F64(v) => Arc::new(Float64Array::from(std::mem::take(v))),
            Col::Str(v) => Arc::new(StringArray::from(std::mem::take(v))),
        }
    }
}

/// A cell value for [`Table::push`].
pub enum Cell<'a> {
    U32(u32),
    U64(u64),
    F64(f64),
    Str(Option<&'a str>),
}

/// Rows of one table, buffered and written in batches; written to a temporary name and renamed on
/// `close`, so a table that exists under its final name is complete.
pub struct Table {
    path: PathBuf,
    tmp: PathBuf,
    schema: SchemaRef,
    cols: Vec<Col>,
    rows: usize,
    writer: ArrowWriter<File>,
}

const BATCH_ROWS: usize = 65_536;

impl Table {
    pub fn create(dir: &Path, spec: &TableSpec) -> Result<Self, RecordError> {
        Self::create_with_metadata(dir, spec, &[])
    }

    pub fn push(&mut self, row: &[Cell]) -> Result<(), RecordError> {
        debug_assert_eq!(row.len(), self.cols.len());
        for (c, v) in self.cols.iter_mut().zip(row) {
            match (c, v) {
                (Col::U32(c), Cell::U32(v)) => c.push(*v),
                (Col::U64(c), Cell::U64(v)) => c.push(*v),
                (Col::F64(c), Cell::F64(v)) => c.push(*v),
                (Col::Str(c), Cell::Str(v)) => c.push(v.map(str::to_string)),
                _ => return Err(RecordError::Format("parquet: cell type does not match the column".into())),
            }
        }
        self.rows += 1;
        if self.rows >= BATCH_ROWS {
            self.flush()?;
        }
        Ok(())
    }

    /// Writes whole columns at once (a frame) as a row group of their own, so that a frame is
    /// on disk (and out of memory) once this returns.
    pub fn push_columns(&mut self, cols: Vec<ArrayRef>) -> Result<(), RecordError> {
        self.flush()?;
        self.writer.write(&RecordBatch::try_new(self.schema.clone(), cols)?)?;
        self.writer.flush()?;
        Ok(())
    }

    fn flush(&mut self) -> Result<(), RecordError> {
        if self.rows == 0 {
            return Ok(());
        }
        let arrays = self.cols.iter_mut().map(Col::take).collect();
        self.rows = 0;
        self.writer.write(&RecordBatch::try_new(self.schema.clone(), arrays)?)?;
        // Close the row group: at most BATCH_ROWS rows are ever held in memory.
        self.writer.flush()?;
        Ok(())
    }

    pub fn close(mut self) -> Result<PathBuf, RecordError> {
        self.flush()?;
        // `into_inner` writes the footer (it finishes the file writer).
        let file = self.writer.into_inner()?;
        file.sync_all()?;
        drop(file);
        std::fs::rename(&self.tmp, &self.path)?;
        Ok(self.path)
    }

    /// Like [`Table::create`], with `extra` key–value pairs added to the schema metadata (bin
    /// edges, normalisation, fit settings of an analysis table). Keys must not collide with the
    /// `sonofrag.table`/`sonofrag.row`/`sonofrag.format_version` keys of [`arrow_schema`].
    pub fn create_with_metadata(dir: &Path, spec: &TableSpec, extra: &[(&str, String)]) -> Result<Self, RecordError> {
        let path = dir.join(format!("{}.parquet", spec.name));
        let tmp = temporary_path(&path);
        let base = arrow_schema(spec);
        let mut md = base.metadata().clone();
        for (k, v) in extra {
            if md.insert(k.to_string(), v.clone()).is_some() {
                return Err(RecordError::Format(format!("parquet: metadata key {k} is reserved")));
            }
        }
        let schema: SchemaRef = Arc::new(Schema::new(base.fields().clone()).with_metadata(md));
        let writer = ArrowWriter::try_new(File::create(&tmp)?, schema.clone(), Some(writer_properties(&schema)?))?;
        let cols = spec
            .columns
            .iter()
            .map(|c| match c.1 {
                U32 => Col::U32(Vec::new()),
                U64 => Col::U64(Vec::new()),
                F64 => Col::F64(Vec::new()),
                Utf8 | OptUtf8 => Col::Str(Vec::new()),
            })
            .collect();
        Ok(Self { path, tmp, schema, cols, rows: 0, writer })
    }
}

/// zstd, and the schema's table and column metadata repeated as the file's own key–value pairs
/// (`sonofrag.table`, …, and `sonofrag.column.<name>.unit` / `.description`): the embedded Arrow
/// schema carries them too, but only Arrow readers decode it, while DuckDB's
/// `parquet_kv_metadata` and `parquet-tools` list the file's pairs. Sorted by key, so that the
/// file's bytes do not depend on a hash map's order (replay writes byte-identical tables).
fn writer_properties(schema: &Schema) -> Result<WriterProperties, RecordError> {
    let mut pairs: Vec<(String, String)> = schema.metadata().iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    for f in schema.fields() {
        pairs.extend(f.metadata().iter().map(|(k, v)| (format!("sonofrag.column.{}.{k}", f.name()), v.clone())));
    }
    pairs.sort();
    let kv = pairs.into_iter().map(|(k, v)| KeyValue::new(k, v)).collect();
    Ok(WriterProperties::builder()
        .set_compression(Compression::ZSTD(ZstdLevel::try_new(3)?))
        .set_key_value_metadata(Some(kv))
        .build())
}

/// The Parquet recorder stage.
pub struct ParquetRecorder {
    frames: Table,
    breaks: Table,
    energies: Table,
    target: Table,
    summary: Table,
    run_start: Option<Arc<RunStart>>,
    run_end: Option<Arc<RunEnd>>,
    particles: u64,
    beams: u64,
    frame_count: u64,
    /// What a recording without a `RunEnd` (a killed run's prefix) says of its end: the breaks
    /// and the last step and time of any message seen.
    break_count: u64,
    last_step: Option<(u64, f64)>,
}

impl ParquetRecorder {
    /// Creates `dir` and opens the five tables in it.
    pub fn create(dir: impl AsRef<Path>) -> Result<Self, RecordError> {
        let dir = dir.as_ref();
        std::fs::create_dir_all(dir)?;
        Ok(Self {
            frames: Table::create(dir, &FRAMES)?,
            breaks: Table::create(dir, &BREAKS)?,
            energies: Table::create(dir, &ENERGIES)?,
            target: Table::create(dir, &TARGET)?,
            summary: Table::create(dir, &SUMMARY)?,
            run_start: None,
            run_end: None,
            particles: 0,
            beams: 0,
            frame_count: 0,
            break_count: 0,
            last_step: None,
        })
    }

    /// The latest step a message carried (messages arrive in step order; `max` keeps it safe).
    fn saw_step(&mut self, step: u64, time_s: f64) {
        if self.last_step.is_none_or(|(s, _)| step >= s) {
            self.last_step = Some((step, time_s));
        }
    }

    fn write(&mut self, msg: &Message) -> Result<(), RecordError> {
        use Cell as C;
        match msg {
            Message::RunStart(r) => self.run_start = Some(r.clone()),
            Message::RunEnd(r) => self.run_end = Some(r.clone()),
            Message::Topology(t) => {
                self.particles = t.particle_count() as u64;
                self.beams = t.beam_count() as u64;
            }
            Message::Frame(f) => {
                self.frame_count += 1;
                self.saw_step(f.step, f.time_s);
                let n = f.particle_count();
                let f64col =
                    |g: &dyn Fn(usize) -> f64| -> ArrayRef { Arc::new(Float64Array::from_iter_values((0..n).map(g))) };
                let (p, q, v, w) = (&f.position_m, &f.orientation, &f.velocity_m_per_s, &f.angular_velocity_rad_per_s);
                let cols: Vec<ArrayRef> = vec![
                    Arc::new(UInt64Array::from(vec![f.step; n])),
                    Arc::new(Float64Array::from(vec![f.time_s; n])),
                    Arc::new(UInt32Array::from_iter_values(0..n as u32)),
                    f64col(&|i| p[i][0]),
                    f64col(&|i| p[i][1]),
                    f64col(&|i| p[i][2]),
                    f64col(&|i| q[i][0]),
                    f64col(&|i| q[i][1]),
                    f64col(&|i| q[i][2]),
                    f64col(&|i| q[i][3]),
                    f64col(&|i| v[i][0]),
                    f64col(&|i| v[i][1]),
                    f64col(&|i| v[i][2]),
                    f64col(&|i| w[i][0]),
                    f64col(&|i| w[i][1]),
                    f64col(&|i| w[i][2]),
                ];
                self.frames.push_columns(cols)?;
            }
            Message::BeamFailed(b) => {
                self.break_count += 1;
                self.saw_step(b.step, b.time_s);
                let mode = serde_json::to_value(b.mode)?;
                self.breaks.push(&[
                    C::U64(b.step),
                    C::F64(b.time_s),
                    C::U32(b.beam),
                    C::U32(b.ends[0]),
                    C::U32(b.ends[1]),
                    C::F64(b.midpoint_m[0]),
                    C::F64(b.midpoint_m[1]),
                    C::F64(b.midpoint_m[2]),
                    C::F64(b.strain),
                    C::F64(b.theta_i_rad),
                    C::F64(b.theta_j_rad),
                    C::F64(b.strain_term),
                    C::F64(b.bending_term),
                    C::Str(mode.as_str()),
                    C::F64(b.energy_j),
                ])?;
            }
            Message::EnergySample(s) => {
                let e = &s.energies;
                self.saw_step(s.step, e.time_s);
                self.energies.push(&[
                    C::U64(s.step),
                    C::F64(e.time_s),
                    C::F64(e.kinetic_translational_j),
                    C::F64(e.kinetic_rotational_j),
                    C::F64(e.beam_elastic_j),
                    C::F64(e.contact_elastic_j),
                    C::F64(e.plate_contact_elastic_j),
                    C::F64(e.plate_work_j),
                    C::F64(e.external_work_j),
                    C::F64(e.contact_damping_dissipated_j),
                    C::F64(e.plate_damping_dissipated_j),
                    C::F64(e.friction_dissipated_j),
                    C::F64(e.background_damping_dissipated_j),
                    C::F64(e.breakage_dissipated_j),
                    C::F64(e.beam_damping_dissipated_j),
                    C::F64(e.balance_j()),
                ])?;
            }
            Message::TargetState(t) => {
                self.saw_step(t.step, t.time_s);
                self.target.push(&[
                    C::U64(t.step),
                    C::F64(t.time_s),
                    C::F64(t.plate_height_m),
                    C::F64(t.plate_velocity_m_per_s),
                    C::F64(t.plate_force_n),
                    C::U64(t.touching_particles),
                ])?;
            }
        }
        Ok(())
    }

    fn close(mut self) -> Result<Vec<PathBuf>, RecordError> {
        use Cell as C;
        let rs = self.run_start.take();
        let re = self.run_end.take();
        let last_step = self.last_step;
        let seeds = match &rs {
            Some(r) => serde_json::to_string(&r.seeds)?,
            None => "{}".into(),
        };
        let frames = match &re {
            Some(r) => r.messages.get(MessageKind::Frame.name()).copied().unwrap_or(self.frame_count),
            None => self.frame_count,
        };
        self.summary.push(&[
            C::Str(Some(rs.as_ref().map_or("", |r| r.scene_name.as_str()))),
            C::Str(Some(rs.as_ref().map_or("", |r| r.program_version.as_str()))),
            C::Str(Some(&seeds)),
            C::Str(rs.as_ref().and_then(|r| r.specimen_hash.as_deref())),
            C::F64(rs.as_ref().map_or(f64::NAN, |r| r.time_step_s)),
            C::U64(self.particles),
            C::U64(self.beams),
            C::U64(frames),
            C::Str(Some(re.as_ref().map_or("missing_run_end", |r| r.reason.as_str()))),
            C::U64(re.as_ref().map_or(last_step.map_or(0, |(s, _)| s), |r| r.step)),
            C::F64(re.as_ref().map_or(last_step.map_or(f64::NAN, |(_, t)| t), |r| r.final_time_s)),
            C::U64(re.as_ref().map_or(self.break_count, |r| r.broken_beams)),
            C::F64(re.as_ref().map_or(f64::NAN, |r| r.backpressure_wait_s)),
        ])?;
        Ok(vec![
            self.frames.close()?,
            self.breaks.close()?,
            self.energies.close()?,
            self.target.close()?,
            self.summary.close()?,
        ])
    }
}

impl Stage for ParquetRecorder {
    fn name(&self) -> String {
        "parquet".into()
    }

    fn on_message(&mut self, msg: &Message) -> Result<(), StageError> {
        Ok(self.write(msg)?)
    }

    fn finish(self: Box<Self>) -> Result<StageOutput, StageError> {
        Ok(StageOutput { files: (*self).close()?, value: None })
    }
}
