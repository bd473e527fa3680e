//! The replay source: an MCAP recording read back into the same [`Message`]s (every `f64` with
//! the same bits) in the order they were published, fed through a [`Publisher`] to stages.

use std::path::Path;

use std::borrow::Cow;
use std::collections::HashMap;

use ::mcap::read::{LinearReader, Options};
use ::mcap::records::{ChunkHeader, Record};

use super::RecordError;
use super::mcap::{decode, kind_of_topic};
use crate::bus::{Message, Publisher, Report, RunStart, Stage};

/// Every message of a complete recording, in file (= publish) order.
pub fn read_messages(path: &Path) -> Result<Vec<Message>, RecordError> {
    read_messages_from(&std::fs::read(path)?)
}

/// [`read_messages`] of the bytes of a recording: the whole file must be readable (magic at both
/// ends), else the error says what is wrong.
pub fn read_messages_from(buf: &[u8]) -> Result<Vec<Message>, RecordError> {
    match read_available_with(buf, false) {
        (messages, None) => Ok(messages),
        (_, Some(e)) => Err(e),
    }
}

/// Runs `f` on hostile bytes, turning a panic of a decoder (the mcap crate's or ours) into an
/// error: the second line of defence behind the decoders' own checks (tests/hostile_files.rs
/// fuzzes this boundary).
fn guarded<T>(what: &str, f: impl FnOnce() -> T) -> Result<T, RecordError> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f))
        .map_err(|_| RecordError::Format(format!("the {what} decoder panicked on these bytes")))
}

/// Largest decompressed chunk accepted (1 GiB; the recorder closes chunks at 4 MB, or at one
/// message when a frame is larger).
const MAX_CHUNK_BYTES: u64 = 1 << 30;

/// The records of a chunk, decompressed (zstd or none) with its claimed size bounded by
/// [`MAX_CHUNK_BYTES`] and the output checked against it and against the chunk's CRC.
fn chunk_records<'a>(header: &ChunkHeader, data: &'a [u8]) -> Result<Cow<'a, [u8]>, RecordError> {
    let size = header.uncompressed_size;
    if size > MAX_CHUNK_BYTES {
        return Err(RecordError::Format(format!(
            "a chunk claims {size} bytes uncompressed (at most {MAX_CHUNK_BYTES})"
        )));
    }
    let out: Cow<[u8]> = match header.compression.as_str() {
        "" => Cow::Borrowed(data),
        "zstd" => Cow::Owned(
            zstd::bulk::decompress(data, size as usize)
                .map_err(|e| RecordError::Format(format!("chunk: zstd: {e}")))?,
        ),
        other => return Err(RecordError::Format(format!("chunk compression {other:?}: this reader knows zstd"))),
    };
    if out.len() as u64 != size {
        return Err(RecordError::Format(format!("a chunk holds {} bytes, its header says {size}", out.len())));
    }
    if header.uncompressed_crc != 0 && crc32fast::hash(&out) != header.uncompressed_crc {
        return Err(RecordError::Format("a chunk fails its CRC".into()));
    }
    Ok(out)
}

/// Why `buf` is no MCAP recording at all (empty, foreign, or cut inside its magic or header
/// record), whatever its end: a cut-short file with a whole header is a killed run's, and
/// `partial` reads it. `None` when it starts as an MCAP file does.
fn not_mcap(buf: &[u8]) -> Option<String> {
    let magic = ::mcap::MAGIC;
    if buf.is_empty() {
        return Some("is empty (0 bytes): not an MCAP file".into());
    }
    if !buf.starts_with(magic) {
        if magic.starts_with(buf) {
            return Some(format!("ends after {} bytes, inside the MCAP magic: it holds no recording", buf.len()));
        }
        return Some(format!(
            "is not an MCAP file (it does not start with the MCAP magic bytes {})",
            magic.iter().map(|b| format!("{b:02X}")).collect::<Vec<_>>().join(" ")
        ));
    }
    // The header record (opcode 0x01, u64 length, content) follows the magic; a file cut inside
    // it holds no schema, channel or message.
    let rest = &buf[magic.len()..];
    let whole_header = match rest.split_first() {
        // Another opcode: a damaged MCAP file, for the record reader to describe.
        Some((&opcode, _)) if opcode != 0x01 => true,
        Some((_, len)) if len.len() >= 8 => {
            let content = u64::from_le_bytes(len[..8].try_into().expect("8 bytes"));
            (len.len() - 8) as u64 >= content
        }
        _ => false,
    };
    (!whole_header).then(|| format!("ends after {} bytes, inside the MCAP header: it holds no recording", buf.len()))
}

/// Why `buf` is not a whole MCAP file at its end (no closing magic: a killed run's `.tmp`, a
/// copy in progress, a full disk), `None` when it ends as one does.
fn cut_short(buf: &[u8]) -> Option<String> {
    let magic = ::mcap::MAGIC;
    (buf.len() < 2 * magic.len() || !buf.ends_with(magic))
        .then(|| format!("ends at byte {} without the MCAP footer and closing magic: it was cut short", buf.len()))
}

/// Calls `f(topic, data)` for every message of a recording in file order, chunks included.
/// Built on mcap's `LinearReader`, whose record lengths are bounded by the buffer, rather than
/// its `MessageStream`, which reads the records inside a chunk without that bound (see
/// [`chunk_records`]). `partial` accepts a file without its closing magic.
fn for_each_message(
    buf: &[u8],
    partial: bool,
    mut f: impl FnMut(&str, &[u8]) -> Result<bool, RecordError>,
) -> Result<(), RecordError> {
    if let Some(why) = not_mcap(buf).or_else(|| if partial { None } else { cut_short(buf) }) {
        return Err(RecordError::Format(format!("the recording {why}")));
    }
    let mut topics: HashMap<u16, String> = HashMap::new();
    // `f` returns false to stop early.
    let mut visit = |record: Record, topics: &mut HashMap<u16, String>| -> Result<bool, RecordError> {
        match record {
            Record::Channel(c) => {
                topics.insert(c.id, c.topic);
                Ok(true)
            }
            Record::Message { header, data } => {
                let topic = topics.get(&header.channel_id).ok_or_else(|| {
                    RecordError::Format(format!("a message on channel {} that was never declared", header.channel_id))
                })?;
                f(topic, &data)
            }
            _ => Ok(true),
        }
    };
    let reader = if partial {
        LinearReader::new_with_options(buf, Options::IgnoreEndMagic.into())?
    } else {
        LinearReader::new(buf)?
    };
    for record in reader {
        match record? {
            Record::Chunk { header, data } => {
                let inner = chunk_records(&header, &data)?;
                for r in LinearReader::sans_magic(&inner) {
                    if !visit(r?, &mut topics)? {
                        return Ok(());
                    }
                }
            }
            other => {
                if !visit(other, &mut topics)? {
                    return Ok(());
                }
            }
        }
    }
    Ok(())
}

/// The messages of the readable part of a recording, and the error that ended the reading, if
/// any: a truncated or damaged file gives back what precedes the damage plus the reason.
/// `partial` accepts a file without its closing magic (a killed run's `.tmp`).
fn read_available_with(buf: &[u8], partial: bool) -> (Vec<Message>, Option<RecordError>) {
    let mut out = Vec::new();
    let result = guarded("MCAP", || {
        for_each_message(buf, partial, |topic, data| {
            if kind_of_topic(topic).is_some() {
                // (a channel some other tool added is skipped)
                out.push(decode(topic, data)?);
            }
            Ok(true)
        })
    });
    // A file read without its closing magic was cut short: say so, with what was read.
    let cut = if partial { cut_short(buf) } else { None };
    match result {
        Ok(Ok(())) => (out, cut.map(|why| RecordError::Format(format!("the recording {why}")))),
        Ok(Err(e)) | Err(e) => (out, Some(e)),
    }
}

/// What can be read of a possibly truncated recording (a killed run's `.tmp`, a file cut by a
/// full disk), and why the reading stopped (`None`: the whole file was read).
pub fn read_available(buf: &[u8]) -> (Vec<Message>, Option<RecordError>) {
    match read_available_with(buf, false) {
        (all, None) => (all, None),
        // Not a whole file: read what precedes the damage, and report why the file is not whole
        // when the prefix reader saw nothing wrong (bytes after the footer, a bad end magic).
        (_, Some(whole)) => match read_available_with(buf, true) {
            (some, None) => (some, Some(whole)),
            other => other,
        },
    }
}

/// The messages of the readable prefix of a possibly truncated recording: everything up to the
/// first record that cannot be read ([`read_available`] without the reason).
pub fn read_prefix(buf: &[u8]) -> Vec<Message> {
    read_available(buf).0
}

/// What [`check`] found in a recording.
#[derive(Clone, Debug, Default)]
pub struct Contents {
    /// The messages a replay feeds (with `partial`: those of the readable prefix).
    pub messages: u64,
    /// The first `RunStart` (the scene the run was made with), if any.
    pub run_start: Option<RunStart>,
    /// The last `RunEnd.reason`; `None` when the recording has none (a killed run).
    pub end_reason: Option<String>,
    /// Frames and energy samples among the messages: the analysis stages need both.
    pub frames: u64,
    pub energy_samples: u64,
}

/// Reads a recording through before a replay writes anything, decoding every message and
/// keeping none, so that a file a replay would fail on is refused while the output folder is
/// still untouched (its outputs would block the retry the error suggests). Refused, each with an
/// error that names the file and says what helps: a file that is not MCAP (empty, foreign, cut
/// inside its header); without `partial`, one cut short or damaged (`--partial` reads what
/// precedes the end or the damage); with `partial`, one with no readable message.
pub fn check(path: &Path, partial: bool) -> Result<Contents, RecordError> {
    let shown = path.display();
    let buf = std::fs::read(path).map_err(|e| RecordError::Format(format!("{shown}: {e}")))?;
    if let Some(why) = not_mcap(&buf) {
        return Err(RecordError::Format(format!("{shown} {why}")));
    }
    let mut contents = Contents::default();
    let read = guarded("MCAP", || {
        for_each_message(&buf, partial, |topic, data| {
            if kind_of_topic(topic).is_some() {
                match decode(topic, data)? {
                    Message::RunStart(s) if contents.run_start.is_none() => contents.run_start = Some((*s).clone()),
                    Message::RunEnd(e) => contents.end_reason = Some(e.reason.clone()),
                    Message::Frame(_) => contents.frames += 1,
                    Message::EnergySample(_) => contents.energy_samples += 1,
                    _ => {}
                }
                contents.messages += 1;
            }
            Ok(true)
        })
    })
    .and_then(|r| r);
    match read {
        Err(e) if !partial => {
            let help = if cut_short(&buf).is_some() {
                "the run.mcap.tmp of a killed run? add --partial to replay its readable prefix"
            } else {
                "add --partial to replay the messages before the damage"
            };
            Err(RecordError::Format(format!("{shown}: {e} ({help})")))
        }
        _ if contents.messages == 0 => {
            let why = read.err().map(|e| format!(" ({e})")).unwrap_or_default();
            Err(RecordError::Format(format!(
                "{shown}: no message of this program could be read{why}: nothing to replay"
            )))
        }
        _ => Ok(contents),
    }
}

/// Feeds a recording to `stages` through a fresh [`Publisher`], exactly as the live run did,
/// decoding as it goes (one message in memory at a time besides the channels' contents). On a
/// read error the stages are still finished; the error is returned with their report.
pub fn replay(path: &Path, stages: Vec<Box<dyn Stage>>, capacity: usize) -> Result<Report, (RecordError, Report)> {
    let mut publisher = match Publisher::new(stages, capacity) {
        Ok(p) => p,
        Err(e) => return Err((e.into(), Publisher::new(Vec::new(), 1).expect("no threads").finish())),
    };
    let buf = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) => return Err((e.into(), publisher.finish())),
    };
    let result = guarded("MCAP", || {
        for_each_message(&buf, false, |topic, data| {
            if kind_of_topic(topic).is_some() {
                publisher.publish(decode(topic, data)?);
            }
            Ok(true)
        })
    })
    .and_then(|r| r);
    let report = publisher.finish();
    match result {
        Ok(()) => Ok(report),
        Err(e) => Err((e, report)),
    }
}
