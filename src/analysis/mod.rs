//! Analysis stages (fragment clustering, mass distributions, damage, energy).
//!
//! Inputs are plain slices in SI units (kg, m, s); the impact axis is z with the plate below and
//! its normal +z. Definitions follow `model.md` §8.

pub mod damage;
pub mod error;
pub mod fidelity;
pub mod fragments;
mod lm;
pub mod mass_distribution;
pub mod moments;
pub mod stages;
pub mod tables;

pub use error::{AnalysisError, Result};
pub use stages::{AnalysisOptions, standard};
