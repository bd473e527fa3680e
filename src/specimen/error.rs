//! The error type of the specimen module: every variant says what was wrong and, for bad
//! parameters, the field, its value and the allowed range.

use std::fmt;

#[derive(Debug)]
pub enum SpecimenError {
    /// A parameter or input array entry outside its allowed range.
    InvalidParameter { field: String, value: String, allowed: String },
    /// Qhull failed, or its output was unusable (a point missing, a degenerate tetrahedron).
    Delaunay(String),
    /// File system error, with the path.
    Io { path: String, source: std::io::Error },
    /// The file is not a valid specimen file (truncated, corrupted, wrong schema).
    Format { path: String, reason: String },
    /// The content hash stored in the file does not match the data read back.
    HashMismatch { path: String, stored: String, computed: String },
    /// A recipe file that cannot be read or parsed.
    Recipe { path: String, reason: String },
    /// The packing dynamics went wrong (a non-finite state).
    Dynamics(String),
    /// The output folder cannot be written (checked before the build).
    Output(String),
}

impl SpecimenError {
    pub fn invalid(field: impl Into<String>, value: impl Into<String>, allowed: impl Into<String>) -> Self {
        Self::InvalidParameter { field: field.into(), value: value.into(), allowed: allowed.into() }
    }
}

impl fmt::Display for SpecimenError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::InvalidParameter { field, value, allowed } => {
                write!(f, "invalid {field}: {value} (allowed: {allowed})")
            }
            Self::Delaunay(m) => write!(f, "Delaunay triangulation failed: {m}"),
            Self::Io { path, source } => write!(f, "{path}: {source}"),
            Self::Format { path, reason } => {
                write!(f, "{path}: not a valid specimen file: {reason}")
            }
            Self::HashMismatch { path, stored, computed } => write!(
                f,
                "{path}: content hash mismatch (stored {stored}, computed {computed}): the data are corrupted"
            ),
            Self::Recipe { path, reason } => write!(f, "{path}: not a valid specimen recipe: {reason}"),
            Self::Dynamics(m) => write!(f, "specimen packing failed: {m}"),
            Self::Output(m) => f.write_str(m),
        }
    }
}

impl std::error::Error for SpecimenError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}
