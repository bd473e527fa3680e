//! A run's checkpoint: `checkpoint.bin` in its output folder (issue 8, item 3).
//!
//! A resumed run must give the same results as an uninterrupted one, bit for bit. It needs three
//! things, all in this file:
//! - the engine's evolving state, exactly ([`crate::engine::checkpoint`]);
//! - the run loop's own state (beams broken so far, the last break, the energies at t = 0);
//! - how many messages had been published, so that the resumed run feeds its fresh stages
//!   exactly that prefix of the run's recording (`run.mcap`, or `checkpoint/journal.mcap` when
//!   the scene records no MCAP) before it continues. The recording is flushed
//!   ([`crate::bus::Publisher::sync`]) before the checkpoint is written, so the prefix is on disk.
//!
//! Layout, little-endian: the magic `SONOFRAG-RUN-CHECKPOINT\0` (24 bytes), a format version
//! (u32), the JSON header's length (u64) and bytes ([`Header`]), the engine state's length (u64)
//! and bytes, then a CRC32 of everything before it. The file is written to `checkpoint.bin.tmp`,
//! synced, and renamed, so a kill leaves the previous checkpoint or the new one, never a torn file.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::engine::energy::Energies;

const MAGIC: &[u8; 24] = b"SONOFRAG-RUN-CHECKPOINT\0";
/// `Header::format` of this version.
pub const FORMAT: &str = "sonofrag-run-checkpoint-v1";
const VERSION: u32 = 1;
/// The checkpoint file in a run's output folder.
pub const FILE: &str = "checkpoint.bin";
/// The folder of the message journal of a run that records no MCAP.
pub const JOURNAL_DIR: &str = "checkpoint";
/// A header longer than this is not one of ours (the scene text is a few kB).
const MAX_HEADER_BYTES: u64 = 64 << 20;

/// Which stages the run fed: what a resumed run must rebuild.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Stages {
    pub mcap: bool,
    pub parquet: bool,
    pub rerun: bool,
    pub analysis: Option<crate::analysis::AnalysisOptions>,
}

/// The run-level part of a checkpoint.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Header {
    /// [`FORMAT`].
    pub format: String,
    pub program_version: String,
    /// Steps done and the simulated time \[s] at the checkpoint.
    pub step: u64,
    pub time_s: f64,
    /// The scene as it ran (TOML, every field explicit) and the folder its relative paths
    /// resolve against.
    pub scene_toml: String,
    pub base_dir: PathBuf,
    /// The text recorded in `RunStart` (the scene file as written, or the scene above).
    pub run_start_scene_toml: Option<String>,
    pub stages: Stages,
    /// The recording that holds the published messages, relative to the output folder.
    pub journal: PathBuf,
    /// Whether the journal is private to the checkpoint (deleted when the run finishes).
    pub journal_is_private: bool,
    /// Messages published before the checkpoint: the prefix of the journal to feed again.
    pub messages_published: u64,
    /// The run loop's state.
    pub broken_beams: u64,
    pub last_break_s: Option<f64>,
    pub energies_start: Energies,
    /// Wall time of the run before this checkpoint, over all its resumptions \[s].
    pub wall_time_s: f64,
}

/// A checkpoint read back: the header, and the engine state for `engine::checkpoint::read_state`.
pub struct Checkpoint {
    pub header: Header,
    pub engine_state: Vec<u8>,
}

/// Why a checkpoint cannot be used.
#[derive(Debug)]
pub struct CheckpointFileError(pub String);

impl std::fmt::Display for CheckpointFileError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for CheckpointFileError {}

/// `dir/checkpoint.bin`.
pub fn path(dir: &Path) -> PathBuf {
    dir.join(FILE)
}

/// Writes the checkpoint atomically (temporary name, fsync, rename).
pub fn write(dir: &Path, header: &Header, engine: &crate::engine::simulation::Simulation) -> std::io::Result<()> {
    let mut buf = Vec::new();
    buf.extend_from_slice(MAGIC);
    buf.extend_from_slice(&VERSION.to_le_bytes());
    let json = serde_json::to_vec(header).map_err(std::io::Error::other)?;
    buf.extend_from_slice(&(json.len() as u64).to_le_bytes());
    buf.extend_from_slice(&json);
    let len_at = buf.len();
    buf.extend_from_slice(&0u64.to_le_bytes());
    crate::engine::checkpoint::write_state(engine, &mut buf)?;
    let engine_len = (buf.len() - len_at - 8) as u64;
    buf[len_at..len_at + 8].copy_from_slice(&engine_len.to_le_bytes());
    let crc = crc32fast::hash(&buf);
    buf.extend_from_slice(&crc.to_le_bytes());
    let final_path = path(dir);
    let tmp = dir.join(format!("{FILE}.tmp"));
    let mut f = std::fs::File::create(&tmp)?;
    f.write_all(&buf)?;
    f.sync_all()?;
    drop(f);
    std::fs::rename(&tmp, &final_path)
}

/// Reads `dir/checkpoint.bin`: `Ok(None)` when there is none.
pub fn read(dir: &Path) -> Result<Option<Checkpoint>, CheckpointFileError> {
    let p = path(dir);
    let bytes = match std::fs::read(&p) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(CheckpointFileError(format!("{}: {e}", p.display()))),
    };
    parse(&bytes).map(Some).map_err(|e| CheckpointFileError(format!("{}: {e}", p.display())))
}

/// Parses checkpoint bytes; every length is checked against what is there before it is used.
pub fn parse(bytes: &[u8]) -> Result<Checkpoint, String> {
    let fixed = MAGIC.len() + 4 + 8;
    if bytes.len() < fixed + 8 + 4 {
        return Err(format!("{} bytes: too short for a checkpoint (truncated?)", bytes.len()));
    }
    if &bytes[..MAGIC.len()] != MAGIC {
        return Err("not a sonofrag run checkpoint (bad magic)".into());
    }
    let version = u32::from_le_bytes(bytes[24..28].try_into().expect("4 bytes"));
    if version != VERSION {
        return Err(format!("checkpoint format version {version}; this sonofrag reads version {VERSION}"));
    }
    let (body, crc) = bytes.split_at(bytes.len() - 4);
    let crc = u32::from_le_bytes(crc.try_into().expect("4 bytes"));
    if crc32fast::hash(body) != crc {
        return Err("CRC mismatch: the file is damaged or truncated".into());
    }
    let u64_at = |at: usize| -> Result<u64, String> {
        body.get(at..at + 8)
            .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
            .ok_or_else(|| "truncated length field".to_string())
    };
    let header_len = u64_at(28)?;
    if header_len > MAX_HEADER_BYTES || header_len > (body.len() - fixed) as u64 {
        return Err(format!("header length {header_len} exceeds the file"));
    }
    let header_end = fixed + header_len as usize;
    let header: Header =
        serde_json::from_slice(&body[fixed..header_end]).map_err(|e| format!("header does not parse: {e}"))?;
    if header.format != FORMAT {
        return Err(format!("header format {:?}, expected {FORMAT:?}", header.format));
    }
    let engine_len = u64_at(header_end)?;
    let engine_start = header_end + 8;
    if engine_len != (body.len() - engine_start) as u64 {
        return Err(format!(
            "engine state length {engine_len} does not match the {} bytes left",
            body.len() - engine_start
        ));
    }
    Ok(Checkpoint { header, engine_state: body[engine_start..].to_vec() })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> Header {
        Header {
            format: FORMAT.into(),
            program_version: "test".into(),
            step: 12,
            time_s: 3.6e-8,
            scene_toml: "name = \"x\"".into(),
            base_dir: "/tmp".into(),
            run_start_scene_toml: None,
            stages: Stages { mcap: true, parquet: false, rerun: false, analysis: None },
            journal: "run.mcap".into(),
            journal_is_private: false,
            messages_published: 7,
            broken_beams: 3,
            last_break_s: Some(1.0 / 3.0 * 1e-6),
            energies_start: Energies::default(),
            wall_time_s: 0.5,
        }
    }

    fn bytes(engine: &[u8]) -> Vec<u8> {
        let mut buf = MAGIC.to_vec();
        buf.extend_from_slice(&VERSION.to_le_bytes());
        let json = serde_json::to_vec(&header()).unwrap();
        buf.extend_from_slice(&(json.len() as u64).to_le_bytes());
        buf.extend_from_slice(&json);
        buf.extend_from_slice(&(engine.len() as u64).to_le_bytes());
        buf.extend_from_slice(engine);
        let crc = crc32fast::hash(&buf);
        buf.extend_from_slice(&crc.to_le_bytes());
        buf
    }

    #[test]
    fn round_trip_and_every_truncation_or_flip_is_an_error() {
        let good = bytes(&[1, 2, 3, 4, 5]);
        let c = parse(&good).unwrap();
        assert_eq!(c.header, header(), "f64 fields must survive exactly (serde_json float_roundtrip)");
        assert_eq!(c.engine_state, vec![1, 2, 3, 4, 5]);
        for n in 0..good.len() {
            assert!(parse(&good[..n]).is_err(), "prefix of {n} bytes accepted");
        }
        // Any single flipped bit breaks the CRC (CRC32 detects every single-bit error).
        for at in 0..good.len() {
            let mut bad = good.clone();
            bad[at] ^= 0x10;
            assert!(parse(&bad).is_err(), "flip at {at} accepted");
        }
    }
}
