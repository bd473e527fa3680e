//! The replay source: an MCAP recording read back into the same [`Message`]s (every `f64` with
//! the same bits) in the order they were published, fed through a [`Publisher`] to stages.

use std::path::Path;

use ::mcap::MessageStream;
use ::mcap::read::Options;

use super::RecordError;
use super::mcap::{decode, kind_of_topic};
use crate::bus::{Message, Publisher, Report, Stage};

/// Every message of a complete recording, in file (= publish) order.
pub fn read_messages(path: &Path) -> Result<Vec<Message>, RecordError> {
    let buf = std::fs::read(path)?;
    let mut out = Vec::new();
    for m in MessageStream::new(&buf)? {
        let m = m?;
        if kind_of_topic(&m.channel.topic).is_none() {
            continue; // a channel some other tool added
        }
        out.push(decode(&m.channel.topic, &m.data)?);
    }
    Ok(out)
}

/// The `RunStart` of a recording (its first message), if it has one; reads no further.
pub fn read_run_start(path: &Path) -> Result<Option<crate::bus::RunStart>, RecordError> {
    let buf = std::fs::read(path)?;
    let stream = MessageStream::new_with_options(&buf, Options::IgnoreEndMagic.into())?;
    for m in stream {
        let m = m?;
        if kind_of_topic(&m.channel.topic) == Some(crate::bus::MessageKind::RunStart) {
            return match decode(&m.channel.topic, &m.data)? {
                Message::RunStart(s) => Ok(Some((*s).clone())),
                _ => Ok(None),
            };
        }
    }
    Ok(None)
}

/// The messages of the readable prefix of a possibly truncated recording: everything up to the
/// first record that cannot be read.
pub fn read_prefix(buf: &[u8]) -> Vec<Message> {
    let mut out = Vec::new();
    let Ok(stream) = MessageStream::new_with_options(buf, Options::IgnoreEndMagic.into()) else { return out };
    for m in stream {
        let Ok(m) = m else { break };
        if kind_of_topic(&m.channel.topic).is_none() {
            continue;
        }
        match decode(&m.channel.topic, &m.data) {
            Ok(msg) => out.push(msg),
            Err(_) => break,
        }
    }
    out
}

/// Feeds a recording to `stages` through a fresh [`Publisher`], exactly as the live run did,
/// decoding as it goes (one message in memory at a time besides the channels' contents). On a
/// read error the stages are still finished; the error is returned with their report.
pub fn replay(path: &Path, stages: Vec<Box<dyn Stage>>, capacity: usize) -> Result<Report, (RecordError, Report)> {
    let mut publisher = match Publisher::new(stages, capacity) {
        Ok(p) => p,
        Err(e) => return Err((e.into(), Publisher::new(Vec::new(), 1).expect("no threads").finish())),
    };
    let result = (|| -> Result<(), RecordError> {
        let buf = std::fs::read(path)?;
        for m in MessageStream::new(&buf)? {
            let m = m?;
            if kind_of_topic(&m.channel.topic).is_none() {
                continue;
            }
            publisher.publish(decode(&m.channel.topic, &m.data)?);
        }
        Ok(())
    })();
    let report = publisher.finish();
    match result {
        Ok(()) => Ok(report),
        Err(e) => Err((e, report)),
    }
}
