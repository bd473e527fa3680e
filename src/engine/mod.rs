//! The DEM engine: state, force kernels, integrators and the step loop.

pub mod beam;
pub mod checkpoint;
pub mod contact;
pub mod energy;
pub mod guards;
pub mod integrate;
pub mod lanes;
pub mod layout;
pub mod math;
pub mod neighbors;
pub mod pool;
pub mod reduce;
pub mod simulation;
pub mod state;
pub mod target;

pub use checkpoint::{CheckpointError, read_state, write_state};
