//! Stages, the fan-out publisher and its report.
//!
//! Each stage runs on its own thread and reads its own bounded crossbeam channel. `publish` sends
//! every message to every channel in registration order; when a channel is full it blocks until
//! that stage catches up (backpressure), so no message is ever dropped, and the time it spent
//! blocked is added to [`Publisher::blocked`]. Every stage sees the same messages in the same order.
//!
//! A stage that returns an error or panics in `on_message` is marked faulted: its thread keeps
//! draining (and counting) its channel so the simulation never stalls on it, it gets no further
//! messages, and its `finish` is still called (under `catch_unwind`) so that a recorder can close
//! its file. Other stages are unaffected.

use std::any::Any;
use std::collections::BTreeMap;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Sender, TrySendError, bounded};

use super::message::{Message, MessageKind, RunEnd};

/// An error a stage reports.
pub type StageError = Box<dyn std::error::Error + Send + Sync>;

/// A consumer of the bus, run on its own thread.
pub trait Stage: Send {
    /// A short name for reports and thread names (unique within one publisher is best).
    fn name(&self) -> String;
    /// Handles one message. Messages arrive in publish order.
    fn on_message(&mut self, msg: &Message) -> Result<(), StageError>;
    /// Called once after the last message (also after a fault, so files can be closed).
    fn finish(self: Box<Self>) -> Result<StageOutput, StageError>;
    /// Makes everything received so far durable enough to be read back by a later process
    /// ([`Publisher::sync`], before a checkpoint). Only a stage whose file a resumed run reads
    /// needs it (the MCAP recorder); the others rewrite their files from that recording.
    fn flush(&mut self) -> Result<(), StageError> {
        Ok(())
    }
}

/// What travels on a stage's channel: a message, or a flush request to acknowledge.
enum Envelope {
    Message(Message),
    Flush(Sender<Result<(), String>>),
}

/// What a stage leaves behind.
#[derive(Default)]
pub struct StageOutput {
    /// Files the stage wrote (final names).
    pub files: Vec<PathBuf>,
    /// A typed result for the caller to downcast (analysis tables, counters, …).
    pub value: Option<Box<dyn Any + Send>>,
}

impl std::fmt::Debug for StageOutput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StageOutput").field("files", &self.files).field("value", &self.value.is_some()).finish()
    }
}

/// How a stage failed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum StageFault {
    Error(String),
    Panic(String),
}

impl std::fmt::Display for StageFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StageFault::Error(e) => write!(f, "error: {e}"),
            StageFault::Panic(e) => write!(f, "panic: {e}"),
        }
    }
}

/// One stage's part of the [`Report`].
#[derive(Debug)]
pub struct StageReport {
    pub name: String,
    /// Messages that reached the stage's thread.
    pub received: u64,
    /// Messages `on_message` handled without fault.
    pub handled: u64,
    /// The first fault in `on_message`, if any; no message after it was delivered.
    pub fault: Option<StageFault>,
    /// The result of `finish`.
    pub output: Result<StageOutput, StageFault>,
}

impl StageReport {
    pub fn is_ok(&self) -> bool {
        self.fault.is_none() && self.output.is_ok()
    }
}

/// What [`Publisher::finish`] returns.
#[derive(Debug)]
pub struct Report {
    /// In registration order.
    pub stages: Vec<StageReport>,
    /// Messages published, by kind.
    pub published: BTreeMap<MessageKind, u64>,
    /// Total time `publish` spent blocked on full channels.
    pub blocked: Duration,
}

impl Report {
    pub fn is_ok(&self) -> bool {
        self.stages.iter().all(StageReport::is_ok)
    }

    pub fn stage(&self, name: &str) -> Option<&StageReport> {
        self.stages.iter().find(|s| s.name == name)
    }

    pub fn published_total(&self) -> u64 {
        self.published.values().sum()
    }

    /// Every fault, as "stage: fault" lines.
    pub fn faults(&self) -> Vec<String> {
        let mut out = Vec::new();
        for s in &self.stages {
            if let Some(f) = &s.fault {
                out.push(format!("{}: {f}", s.name));
            }
            if let Err(f) = &s.output {
                out.push(format!("{}: finish: {f}", s.name));
            }
        }
        out
    }
}

/// The fan-out that the simulation loop (or a replay) publishes into.
pub struct Publisher {
    senders: Vec<Sender<Envelope>>,
    handles: Vec<(String, JoinHandle<StageReport>)>,
    blocked: Duration,
    counts: [u64; 7],
}

/// Default capacity of each stage's channel, in messages.
pub const DEFAULT_CAPACITY: usize = 64;

impl Publisher {
    /// Starts one thread per stage, each behind a channel of `capacity` messages (≥ 1).
    pub fn new(stages: Vec<Box<dyn Stage>>, capacity: usize) -> std::io::Result<Self> {
        let mut senders = Vec::with_capacity(stages.len());
        let mut handles = Vec::with_capacity(stages.len());
        for stage in stages {
            let name = stage.name();
            let (tx, rx) = bounded::<Envelope>(capacity.max(1));
            let thread_name = format!("stage-{name}");
            let report_name = name.clone();
            let handle = std::thread::Builder::new().name(thread_name).spawn(move || {
                let mut stage = stage;
                let mut report = StageReport {
                    name: report_name,
                    received: 0,
                    handled: 0,
                    fault: None,
                    output: Ok(Default::default()),
                };
                for envelope in rx.iter() {
                    let msg = match envelope {
                        Envelope::Message(m) => m,
                        Envelope::Flush(ack) => {
                            let done = match &report.fault {
                                Some(f) => Err(f.to_string()),
                                None => match catch_unwind(AssertUnwindSafe(|| stage.flush())) {
                                    Ok(r) => r.map_err(|e| e.to_string()),
                                    Err(p) => Err(panic_text(p)),
                                },
                            };
                            let _ = ack.send(done);
                            continue;
                        }
                    };
                    report.received += 1;
                    if report.fault.is_some() {
                        continue;
                    }
                    match catch_unwind(AssertUnwindSafe(|| stage.on_message(&msg))) {
                        Ok(Ok(())) => report.handled += 1,
                        Ok(Err(e)) => report.fault = Some(StageFault::Error(e.to_string())),
                        Err(p) => report.fault = Some(StageFault::Panic(panic_text(p))),
                    }
                }
                report.output = match catch_unwind(AssertUnwindSafe(move || stage.finish())) {
                    Ok(Ok(out)) => Ok(out),
                    Ok(Err(e)) => Err(StageFault::Error(e.to_string())),
                    Err(p) => Err(StageFault::Panic(panic_text(p))),
                };
                report
            })?;
            senders.push(tx);
            handles.push((name, handle));
        }
        Ok(Self { senders, handles, blocked: Duration::ZERO, counts: [0; 7] })
    }

    /// Sends `msg` to every stage, blocking while a stage's channel is full.
    pub fn publish(&mut self, msg: Message) {
        self.counts[msg.kind().index()] += 1;
        let n = self.senders.len();
        let mut msg = Some(msg);
        for (k, tx) in self.senders.iter().enumerate() {
            let m = if k + 1 == n { msg.take().expect("message") } else { msg.clone().expect("message") };
            match tx.try_send(Envelope::Message(m)) {
                Ok(()) => {}
                Err(TrySendError::Full(m)) => {
                    let t0 = Instant::now();
                    // Err only when the stage thread is gone, which `finish` reports.
                    let _ = tx.send(m);
                    self.blocked += t0.elapsed();
                }
                Err(TrySendError::Disconnected(_)) => {}
            }
        }
    }

    /// Waits until every stage has handled every message published so far and flushed its output
    /// ([`Stage::flush`]): after this, a recording holds everything published, for a checkpoint.
    /// Fails with the stage's fault if a stage has failed or is gone.
    pub fn sync(&mut self) -> Result<(), String> {
        let (ack_tx, ack_rx) = crossbeam_channel::unbounded();
        let t0 = Instant::now();
        let mut sent = 0;
        for (tx, (name, _)) in self.senders.iter().zip(&self.handles) {
            if tx.send(Envelope::Flush(ack_tx.clone())).is_err() {
                return Err(format!("stage {name} is gone"));
            }
            sent += 1;
        }
        drop(ack_tx);
        for _ in 0..sent {
            match ack_rx.recv() {
                Ok(Ok(())) => {}
                Ok(Err(e)) => return Err(e),
                Err(_) => return Err("a stage ended before it flushed".into()),
            }
        }
        self.blocked += t0.elapsed();
        Ok(())
    }

    /// Messages published so far, all kinds.
    pub fn published_total(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// Total time `publish` has spent blocked so far.
    pub fn blocked(&self) -> Duration {
        self.blocked
    }

    /// Messages of `kind` published so far.
    pub fn published(&self, kind: MessageKind) -> u64 {
        self.counts[kind.index()]
    }

    /// A [`RunEnd`] carrying this publisher's counters and backpressure wait.
    pub fn run_end(&self, reason: &str, step: u64, final_time_s: f64, broken_beams: u64) -> RunEnd {
        RunEnd {
            reason: reason.into(),
            step,
            final_time_s,
            broken_beams,
            messages: MessageKind::ALL.iter().map(|k| (k.name().to_string(), self.counts[k.index()])).collect(),
            backpressure_wait_s: self.blocked.as_secs_f64(),
        }
    }

    /// Closes every channel, waits for every stage to drain and finish, and reports.
    pub fn finish(self) -> Report {
        let Self { senders, handles, blocked, counts } = self;
        drop(senders);
        let stages = handles
            .into_iter()
            .map(|(name, h)| {
                h.join().unwrap_or_else(|p| StageReport {
                    name,
                    received: 0,
                    handled: 0,
                    fault: Some(StageFault::Panic(panic_text(p))),
                    output: Err(StageFault::Panic("stage thread died".into())),
                })
            })
            .collect();
        let published = MessageKind::ALL.iter().map(|&k| (k, counts[k.index()])).collect();
        Report { stages, published, blocked }
    }
}

fn panic_text(p: Box<dyn Any + Send>) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "non-string panic payload".into()
    }
}
