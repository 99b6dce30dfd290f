//! Errors of the importers: each names the file and says what to do.

use std::path::{Path, PathBuf};

/// What went wrong while importing.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The input is not what it claims, or is damaged.
    #[error("{}: {message}", path.display())]
    Input {
        /// The file or directory.
        path: PathBuf,
        /// What is wrong and what to do.
        message: String,
    },
    /// Reading or writing failed.
    #[error("{context} {}: {source}", path.display())]
    Io {
        /// What was being done.
        context: &'static str,
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The session writer or reader failed.
    #[error(transparent)]
    Recorder(#[from] selfsense_recorder::Error),
}

impl Error {
    /// An input error about `path`.
    #[must_use]
    pub fn input(path: &Path, message: impl Into<String>) -> Self {
        Self::Input {
            path: path.to_owned(),
            message: message.into(),
        }
    }

    /// An I/O error while doing `context` on `path`.
    #[must_use]
    pub fn io(context: &'static str, path: &Path, source: std::io::Error) -> Self {
        Self::Io {
            context,
            path: path.to_owned(),
            source,
        }
    }
}

/// Result of the importers.
pub type Result<T, E = Error> = std::result::Result<T, E>;
