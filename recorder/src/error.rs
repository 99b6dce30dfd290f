//! The recorder crate's error type.

use std::path::PathBuf;

use crate::ros2msg::CdrError;

/// Result alias for this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong reading or writing sessions, simulating or recording.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be opened, read or written.
    #[error("{action} failed: {}", path.display())]
    Io {
        /// What we were doing, e.g. "creating the session file".
        action: &'static str,
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The MCAP library refused a read or write.
    #[error("MCAP {action} failed (if the file is damaged, `selfsense recover` rebuilds it): {}", path.display())]
    Mcap {
        /// What we were doing.
        action: &'static str,
        /// The file.
        path: PathBuf,
        /// The cause.
        source: mcap::McapError,
    },
    /// A message payload did not decode.
    #[error("message {sequence} on {topic} does not decode: {source}")]
    Cdr {
        /// Its topic.
        topic: String,
        /// Its MCAP sequence number.
        sequence: u32,
        /// The cause.
        source: CdrError,
    },
    /// A file has no (or a broken) selfsense session description.
    #[error("{problem}; record it with `selfsense record` or add the description with `--scene`/`--class`: {}", path.display())]
    Description {
        /// What is wrong.
        problem: String,
        /// The file.
        path: PathBuf,
    },
    /// A data file in `assets/` (robot, scene, config) is invalid.
    #[error("invalid asset {name}: {problem}")]
    Asset {
        /// The asset's name.
        name: String,
        /// What is wrong.
        problem: String,
    },
    /// A value given by the user is out of range.
    #[error("{0}")]
    InvalidArgument(String),
}

impl Error {
    pub(crate) fn io(
        action: &'static str,
        path: impl Into<PathBuf>,
        source: std::io::Error,
    ) -> Self {
        Self::Io {
            action,
            path: path.into(),
            source,
        }
    }

    pub(crate) fn mcap(
        action: &'static str,
        path: impl Into<PathBuf>,
        source: mcap::McapError,
    ) -> Self {
        Self::Mcap {
            action,
            path: path.into(),
            source,
        }
    }
}
