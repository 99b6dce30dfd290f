//! The labeller's error type.

use std::path::PathBuf;

/// Result alias for this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// What can go wrong labelling.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Reading the recording failed.
    #[error(transparent)]
    Session(#[from] selfsense_recorder::Error),
    /// A file could not be read or written.
    #[error("{action} failed: {}", path.display())]
    Io {
        /// What we were doing.
        action: &'static str,
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The session lacks something labelling needs.
    #[error("{problem}: {}", path.display())]
    Unlabellable {
        /// What is missing and what to do.
        problem: String,
        /// The session.
        path: PathBuf,
    },
    /// The label sidecar is damaged; nothing was rewritten.
    #[error("label sidecar line {line} is unreadable ({problem}); the history before it is intact and nothing was changed — move the file aside or fix that line: {}", path.display())]
    CorruptSidecar {
        /// 1-based line number.
        line: usize,
        /// Parser message.
        problem: String,
        /// The sidecar.
        path: PathBuf,
    },
    /// The sidecar belongs to another session.
    #[error("label sidecar belongs to session {found}, not {expected}; it was not changed: {}", path.display())]
    WrongSession {
        /// Session id in the sidecar.
        found: String,
        /// Session id of the recording.
        expected: String,
        /// The sidecar.
        path: PathBuf,
    },
    /// An imported file has a bad row.
    #[error("{problem} (line {line}): {}", path.display())]
    BadImport {
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        problem: String,
        /// The file.
        path: PathBuf,
    },
    /// Nothing to undo or redo, or a bad argument.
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
}
