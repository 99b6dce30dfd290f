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
    /// The file's own checks show damage: a chunk whose CRC does not match
    /// its records, or a record longer than the file could hold.
    #[error("the file is damaged near byte {offset}: {problem}; `selfsense recover` copies everything undamaged into a new file: {}", path.display())]
    Damaged {
        /// What the check found.
        problem: String,
        /// About where in the file (bytes read so far).
        offset: u64,
        /// The file.
        path: PathBuf,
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

impl From<selfsense_body::Error> for Error {
    fn from(error: selfsense_body::Error) -> Self {
        match error {
            selfsense_body::Error::Asset { name, problem } => Self::Asset { name, problem },
        }
    }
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

    /// A read error of the MCAP library at about `offset`: damage the file's
    /// own checks found becomes [`Error::Damaged`], the rest [`Error::Mcap`].
    pub(crate) fn mcap_read(
        action: &'static str,
        path: impl Into<PathBuf>,
        offset: u64,
        source: mcap::McapError,
    ) -> Self {
        use mcap::McapError as E;
        let problem = match &source {
            E::BadChunkCrc { saved, calculated } => {
                format!("a chunk's CRC is {calculated:#010x}, its header says {saved:#010x}")
            }
            E::BadDataCrc { .. } => "the data section's CRC does not match".to_owned(),
            E::RecordTooLarge { opcode, len } => format!(
                "a record (opcode {opcode:#04x}) declares {len} bytes, more than a record may hold"
            ),
            E::ChunkTooLarge(len) => {
                format!("a chunk declares {len} bytes, more than a chunk may hold")
            }
            E::BadChunkLength { header, available } => {
                format!("a chunk's header ({header} bytes) is longer than the chunk ({available})")
            }
            _ => return Self::mcap(action, path, source),
        };
        Self::Damaged {
            problem,
            offset,
            path: path.into(),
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
