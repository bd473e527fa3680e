//! The MCAP recorder: one channel per message type, chunked and zstd-compressed.
//!
//! | topic | schema (encoding) | message encoding |
//! |---|---|---|
//! | `/run_start` | `sonofrag.RunStart` (jsonschema, schemas/run_start.json) | json |
//! | `/topology` | `sonofrag.Topology` (protobuf, schemas/sonofrag.proto) | protobuf |
//! | `/frames` | `sonofrag.Frame` (protobuf, schemas/sonofrag.proto) | protobuf |
//! | `/beam_failed` | `sonofrag.BeamFailed` (jsonschema) | json |
//! | `/energy` | `sonofrag.EnergySample` (jsonschema) | json |
//! | `/target` | `sonofrag.TargetState` (jsonschema) | json |
//! | `/run_end` | `sonofrag.RunEnd` (jsonschema) | json |
//!
//! `log_time` and `publish_time` are the simulated time in ns (rounded; the exact `f64` is in the
//! message). The file also holds a metadata record `run` (scene name, program version, seeds,
//! specimen hash, time step) and the scene as the attachment `scene.toml`.
//!
//! Interruption: the recorder writes to `<path>.tmp`. A chunk is closed and flushed to the OS when
//! it reaches `chunk_size` and, at the latest, `flush_interval` of wall time after the previous
//! flush, so a killed run leaves a `.tmp` file whose complete chunks any streaming MCAP reader
//! reads (no summary, no footer); [`recover`] rewrites it into a complete file. A panic in this
//! stage still finishes the file (the runner calls `finish`, and mcap's writer finishes on drop).

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use ::mcap::records::{MessageHeader, Metadata};
use ::mcap::{Attachment, Compression, WriteOptions, Writer};

use super::{RecordError, proto, temporary_path};
use crate::bus::{Message, MessageKind, Stage, StageError, StageOutput};

/// Topic of each message kind (indexed by [`MessageKind::index`]).
pub const TOPICS: [&str; 7] = ["/run_start", "/topology", "/frames", "/beam_failed", "/energy", "/target", "/run_end"];

const SCHEMA_NAMES: [&str; 7] = [
    "sonofrag.RunStart",
    "sonofrag.Topology",
    "sonofrag.Frame",
    "sonofrag.BeamFailed",
    "sonofrag.EnergySample",
    "sonofrag.TargetState",
    "sonofrag.RunEnd",
];

/// The JSON schemas, embedded from schemas/.
pub const JSON_SCHEMAS: [(MessageKind, &[u8]); 5] = [
    (MessageKind::RunStart, include_bytes!("../../schemas/run_start.json")),
    (MessageKind::BeamFailed, include_bytes!("../../schemas/beam_failed.json")),
    (MessageKind::EnergySample, include_bytes!("../../schemas/energy_sample.json")),
    (MessageKind::TargetState, include_bytes!("../../schemas/target_state.json")),
    (MessageKind::RunEnd, include_bytes!("../../schemas/run_end.json")),
];

pub fn topic(kind: MessageKind) -> &'static str {
    TOPICS[kind.index()]
}

pub fn kind_of_topic(topic: &str) -> Option<MessageKind> {
    TOPICS.iter().position(|&t| t == topic).map(|i| MessageKind::ALL[i])
}

fn is_protobuf(kind: MessageKind) -> bool {
    matches!(kind, MessageKind::Frame | MessageKind::Topology)
}

/// Options of the MCAP recorder.
#[derive(Clone, Copy, Debug)]
pub struct McapOptions {
    /// Uncompressed bytes per chunk before it is closed.
    pub chunk_size: u64,
    /// zstd level.
    pub compression_level: u32,
    /// Longest wall time between two flushes to the OS.
    pub flush_interval: Duration,
}

impl Default for McapOptions {
    fn default() -> Self {
        Self { chunk_size: 4 << 20, compression_level: 3, flush_interval: Duration::from_secs(1) }
    }
}

/// Serialises one message to its channel's encoding.
pub fn encode(msg: &Message) -> Result<Vec<u8>, RecordError> {
    Ok(match msg {
        Message::RunStart(m) => serde_json::to_vec(&**m)?,
        Message::Topology(m) => proto::encode_topology(m),
        Message::Frame(m) => proto::encode_frame(m),
        Message::BeamFailed(m) => serde_json::to_vec(m)?,
        Message::EnergySample(m) => serde_json::to_vec(m)?,
        Message::TargetState(m) => serde_json::to_vec(m)?,
        Message::RunEnd(m) => serde_json::to_vec(&**m)?,
    })
}

/// Parses one message of the channel `topic`.
pub fn decode(topic: &str, data: &[u8]) -> Result<Message, RecordError> {
    let kind = kind_of_topic(topic).ok_or_else(|| RecordError::Format(format!("unknown topic {topic}")))?;
    Ok(match kind {
        MessageKind::RunStart => Message::RunStart(Arc::new(serde_json::from_slice(data)?)),
        MessageKind::Topology => Message::Topology(Arc::new(proto::decode_topology(data)?)),
        MessageKind::Frame => Message::Frame(Arc::new(proto::decode_frame(data)?)),
        MessageKind::BeamFailed => Message::BeamFailed(serde_json::from_slice(data)?),
        MessageKind::EnergySample => Message::EnergySample(serde_json::from_slice(data)?),
        MessageKind::TargetState => Message::TargetState(serde_json::from_slice(data)?),
        MessageKind::RunEnd => Message::RunEnd(Arc::new(serde_json::from_slice(data)?)),
    })
}

/// Simulated time in ns for MCAP's u64 timestamps (negative or non-finite times give 0).
pub fn time_ns(time_s: f64) -> u64 {
    let ns = (time_s * 1e9).round();
    if ns.is_finite() && ns > 0.0 { ns as u64 } else { 0 }
}

/// Registers the schemas and channels; returns the channel id of each kind.
fn add_channels<W: Write + std::io::Seek>(w: &mut Writer<W>) -> Result<[u16; 7], RecordError> {
    let descriptors = proto::file_descriptor_set();
    let mut ids = [0u16; 7];
    for kind in MessageKind::ALL {
        let k = kind.index();
        let (schema_id, encoding) = if is_protobuf(kind) {
            (w.add_schema(SCHEMA_NAMES[k], "protobuf", &descriptors)?, "protobuf")
        } else {
            let data = JSON_SCHEMAS.iter().find(|(j, _)| *j == kind).expect("a JSON schema per JSON kind").1;
            (w.add_schema(SCHEMA_NAMES[k], "jsonschema", data)?, "json")
        };
        ids[k] = w.add_channel(schema_id, TOPICS[k], encoding, &BTreeMap::new())?;
    }
    Ok(ids)
}

fn write_options(o: &McapOptions) -> WriteOptions {
    WriteOptions::new()
        .compression(Some(Compression::Zstd))
        .compression_level(o.compression_level)
        .chunk_size(Some(o.chunk_size))
        .profile("sonofrag")
}

/// The MCAP recorder stage.
pub struct McapRecorder {
    path: PathBuf,
    tmp: PathBuf,
    options: McapOptions,
    writer: Option<Writer<BufWriter<File>>>,
    channels: [u16; 7],
    sequence: [u32; 7],
    last_flush: Instant,
}

impl McapRecorder {
    /// Opens `<path>.tmp` and writes the header, schemas and channels.
    pub fn create(path: impl Into<PathBuf>, options: McapOptions) -> Result<Self, RecordError> {
        let path = path.into();
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        let tmp = temporary_path(&path);
        let mut writer = write_options(&options).create(BufWriter::new(File::create(&tmp)?))?;
        let channels = add_channels(&mut writer)?;
        Ok(Self { path, tmp, options, writer: Some(writer), channels, sequence: [0; 7], last_flush: Instant::now() })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn write(&mut self, msg: &Message) -> Result<(), RecordError> {
        let w = self.writer.as_mut().ok_or_else(|| RecordError::Format("recorder already finished".into()))?;
        if let Message::RunStart(rs) = msg {
            let mut m = BTreeMap::new();
            m.insert("scene_name".into(), rs.scene_name.clone());
            m.insert("program_version".into(), rs.program_version.clone());
            m.insert("seeds".into(), serde_json::to_string(&rs.seeds)?);
            m.insert("specimen_hash".into(), rs.specimen_hash.clone().unwrap_or_default());
            m.insert("time_step_s".into(), format!("{:e}", rs.time_step_s));
            m.insert("format".into(), "sonofrag-mcap-v1".into());
            w.write_metadata(&Metadata { name: "run".into(), metadata: m })?;
            w.attach(&Attachment {
                log_time: 0,
                create_time: 0,
                name: "scene.toml".into(),
                media_type: "application/toml".into(),
                data: Cow::Borrowed(rs.scene_toml.as_bytes()),
            })?;
        }
        let k = msg.kind().index();
        let t = time_ns(msg.time_s());
        let header =
            MessageHeader { channel_id: self.channels[k], sequence: self.sequence[k], log_time: t, publish_time: t };
        self.sequence[k] = self.sequence[k].wrapping_add(1);
        w.write_to_known_channel(&header, &encode(msg)?)?;
        if self.last_flush.elapsed() >= self.options.flush_interval || matches!(msg, Message::RunEnd(_)) {
            w.flush()?;
            self.last_flush = Instant::now();
        }
        Ok(())
    }

    fn close(&mut self) -> Result<(), RecordError> {
        let Some(mut w) = self.writer.take() else { return Ok(()) };
        w.finish()?;
        let file = w.into_inner().into_inner().map_err(|e| RecordError::Io(e.into_error()))?;
        file.sync_all()?;
        drop(file);
        std::fs::rename(&self.tmp, &self.path)?;
        Ok(())
    }
}

impl Stage for McapRecorder {
    fn name(&self) -> String {
        "mcap".into()
    }

    fn on_message(&mut self, msg: &Message) -> Result<(), StageError> {
        Ok(self.write(msg)?)
    }

    fn finish(mut self: Box<Self>) -> Result<StageOutput, StageError> {
        self.close()?;
        Ok(StageOutput { files: vec![self.path.clone()], value: None })
    }

    /// Closes the open chunk and hands it to the OS, so that a process killed after a checkpoint
    /// leaves every message published before it readable (`replay::read_prefix`).
    fn flush(&mut self) -> Result<(), StageError> {
        if let Some(w) = self.writer.as_mut() {
            w.flush().map_err(RecordError::from)?;
            self.last_flush = Instant::now();
        }
        Ok(())
    }
}

/// Rewrites the readable prefix of a damaged or unfinished recording (a `.tmp` left by a killed
/// run) into a complete MCAP file at `out`, through a fresh [`McapRecorder`] (so the `run`
/// metadata and the scene attachment are rewritten from the `RunStart` message). The result has
/// no `/run_end` message. Returns the number of messages saved. A file with no readable message
/// (not MCAP, or killed before its first chunk) is an error, and nothing is written.
pub fn recover(damaged: &Path, out: &Path) -> Result<u64, RecordError> {
    let buf = std::fs::read(damaged)?;
    let (messages, error) = super::replay::read_available(&buf);
    if messages.is_empty() {
        let why = error.map(|e| format!(": {e}")).unwrap_or_default();
        return Err(RecordError::Format(format!("{}: no message to recover{why}", damaged.display())));
    }
    let mut rec = McapRecorder::create(out, McapOptions::default())?;
    for msg in &messages {
        rec.write(msg)?;
    }
    rec.close()?;
    Ok(messages.len() as u64)
}
