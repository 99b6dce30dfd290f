//! The export's one error type.

use std::path::PathBuf;

/// What can go wrong while exporting sessions.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Reading a session failed (the recorder's error names the file).
    #[error(transparent)]
    Session(#[from] selfsense_recorder::Error),
    /// Reading a label sidecar failed (the labeller's error names the file).
    #[error(transparent)]
    Labels(#[from] selfsense_labeler::Error),
    /// A file or directory could not be read or written.
    #[error("{action} failed ({source}): {}", path.display())]
    Io {
        /// What was being done.
        action: String,
        /// The file or directory.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A session cannot be exported as it is; `problem` says why and what
    /// to do.
    #[error("{problem}: {}", path.display())]
    Unexportable {
        /// Why, and what to do.
        problem: String,
        /// The session (or sidecar) it is about.
        path: PathBuf,
    },
    /// The export's settings or target are not usable; the message says
    /// what to change.
    #[error("{0}")]
    Config(String),
    /// Writing a Parquet table failed.
    #[error("writing the Parquet table failed ({source}): {}", path.display())]
    Parquet {
        /// The table.
        path: PathBuf,
        /// The cause.
        source: parquet::errors::ParquetError,
    },
    /// Building a table's columns failed.
    #[error("building the columns of a table failed ({source}): {}", path.display())]
    Arrow {
        /// The table.
        path: PathBuf,
        /// The cause.
        source: arrow_schema::ArrowError,
    },
    /// The H.264 encoder failed.
    #[error("encoding frame {frame} as H.264 failed ({problem}): {}", path.display())]
    Encode {
        /// The video's frame number.
        frame: u64,
        /// The encoder's message.
        problem: String,
        /// The video file.
        path: PathBuf,
    },
    /// Writing the MP4 container failed.
    #[error("writing the MP4 container failed ({problem}): {}", path.display())]
    Mp4 {
        /// The muxer's message.
        problem: String,
        /// The video file.
        path: PathBuf,
    },
}

impl Error {
    /// An I/O error while doing `action` on `path`.
    pub(crate) fn io(action: &str, path: &std::path::Path, source: std::io::Error) -> Self {
        Self::Io {
            action: action.to_owned(),
            path: path.to_owned(),
            source,
        }
    }
}

/// The export's result.
pub type Result<T, E = Error> = std::result::Result<T, E>;
