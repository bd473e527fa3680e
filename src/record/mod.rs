//! Recorders (stages that write files) and the MCAP replay source.
//!
//! - [`mcap`]: the canonical recording, one channel per message type.
//! - [`replay`]: reads a recording back into the same [`crate::bus::Message`]s and feeds stages.
//! - [`parquet`]: tidy tables for users (duckdb, polars, pyarrow).
//! - [`rerun`] (cargo feature `rerun`, on by default): the `.rrd` for the Rerun viewer.
//!
//! Every recorder writes under `<final name>.tmp` and renames on finish.

pub mod mcap;
pub mod parquet;
pub mod proto;
pub mod replay;
#[cfg(feature = "rerun")]
pub mod rerun;

/// Where the Rerun stage streams besides its `.rrd` file (`impact`/`replay` `--spawn`,
/// `--connect URL`). Defined here, not in [`rerun`], so that builds without the feature still
/// parse the flags and report that the viewer is not built in.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum Viewer {
    /// Only the file.
    #[default]
    None,
    /// Start a viewer (`rerun` on PATH, from `pip install rerun-sdk==0.36.3`) and stream to it.
    Spawn,
    /// Stream to a running viewer at this gRPC proxy URL (`rerun+http://127.0.0.1:9876/proxy`).
    Connect(String),
}

/// An error of a recorder or of the replay source.
#[derive(Debug)]
pub enum RecordError {
    Io(std::io::Error),
    Mcap(::mcap::McapError),
    Json(serde_json::Error),
    Proto(proto::DecodeError),
    Parquet(::parquet::errors::ParquetError),
    Arrow(arrow::error::ArrowError),
    Format(String),
}

impl std::fmt::Display for RecordError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RecordError::Io(e) => write!(f, "i/o: {e}"),
            RecordError::Mcap(e) => write!(f, "mcap: {e}"),
            RecordError::Json(e) => write!(f, "json: {e}"),
            RecordError::Proto(e) => write!(f, "{e}"),
            RecordError::Parquet(e) => write!(f, "parquet: {e}"),
            RecordError::Arrow(e) => write!(f, "arrow: {e}"),
            RecordError::Format(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for RecordError {}

macro_rules! from_err {
    ($t:ty, $v:ident) => {
        impl From<$t> for RecordError {
            fn from(e: $t) -> Self {
                RecordError::$v(e)
            }
        }
    };
}
from_err!(std::io::Error, Io);
from_err!(::mcap::McapError, Mcap);
from_err!(serde_json::Error, Json);
from_err!(proto::DecodeError, Proto);
from_err!(::parquet::errors::ParquetError, Parquet);
from_err!(arrow::error::ArrowError, Arrow);

/// `<path>.tmp`: where a recorder writes until it finishes.
pub fn temporary_path(path: &std::path::Path) -> std::path::PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(".tmp");
    s.into()
}
