//! The error type of the analysis stages.
//!
//! Every public analysis function validates its slices (lengths, indices, finite and positive
//! masses) and returns an `AnalysisError` with a message naming the offending argument, instead
//! of panicking, because the inputs come from files and replays as well as from the live engine.

use std::fmt;

/// A bad input to an analysis function; the message names the argument and the value.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AnalysisError(pub String);

impl fmt::Display for AnalysisError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "analysis: {}", self.0)
    }
}

impl std::error::Error for AnalysisError {}

pub type Result<T> = std::result::Result<T, AnalysisError>;

/// Shorthand for `Err(AnalysisError(format!(..)))`.
macro_rules! bail {
    ($($arg:tt)*) => {
        return Err($crate::analysis::error::AnalysisError(format!($($arg)*)))
    };
}
pub(crate) use bail;

/// Checks that every mass is finite and > 0; `what` names the argument in the message.
pub(crate) fn check_positive(values: &[f64], what: &str) -> Result<()> {
    if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| !(v.is_finite() && **v > 0.0)) {
        bail!("{what}[{i}] = {v} must be finite and > 0");
    }
    Ok(())
}

impl From<crate::record::RecordError> for AnalysisError {
    fn from(e: crate::record::RecordError) -> Self {
        AnalysisError(format!("writing a table: {e}"))
    }
}
