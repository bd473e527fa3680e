//! The bus: typed messages from a source (the live engine or an MCAP replay) to stages, each on its
//! own thread behind a bounded channel.
//!
//! - [`message`]: one Rust type per message, and the [`Message`] enum that travels (large payloads
//!   behind `Arc`, so the fan-out copies pointers, not particle arrays).
//! - [`runner`]: the [`Stage`] trait, the fan-out [`Publisher`] with explicit backpressure (a slow
//!   stage blocks `publish`, nothing is ever dropped, the blocked time is measured), and the
//!   [`Report`] of a finished run.
//! - [`tap`]: what the simulation loop calls after each step to publish frames, failures, energies
//!   and target state at the scene's cadence.
//!
//! Derived messages (fragment updates from clustering) and a Rerun recorder plug in as further
//! stages; see `docs/decisions-pipeline.md` for the seams.

pub mod message;
pub mod runner;
pub mod tap;

pub use message::{BeamFailed, EnergySample, Frame, Message, MessageKind, RunEnd, RunStart, TargetState, Topology};
pub use runner::{Publisher, Report, Stage, StageError, StageFault, StageOutput, StageReport};
pub use tap::SimulationTap;
