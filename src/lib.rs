//! sonofrag: bonded-particle DEM of brittle sphere impact on static and vibrating targets.
//!
//! The pipeline reads left to right: `scene` (what to simulate) → `specimen` (which particles and
//! beams) → `engine` (the physics of `model.md` §1–§6) → `analysis` (fragments, damage, energy)
//! → `bus` and `record` (messages, MCAP, Parquet); `run` drives one scene. See `docs/architecture.md`.

pub mod analysis;
pub mod bench;
pub mod bus;
pub mod calibrate;
pub mod engine;
pub mod hash;
pub mod modes;
pub mod output;
pub mod progress;
pub mod record;
pub mod report;
pub mod run;
pub mod scene;
pub mod specimen;
pub mod sweep;
