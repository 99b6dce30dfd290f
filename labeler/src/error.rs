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
    /// The robot or camera description is invalid.
    #[error(transparent)]
    Body(#[from] selfsense_body::Error),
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
    /// The sidecar holds labels whose confidence an older version saved as
    /// `null` (from a NaN or an infinity); nothing was changed.
    #[error("label sidecar line {line} holds change {id}, whose labels lost their confidence (saved as null by an older selfsense from a NaN or infinite number); nothing was changed — undo it with `selfsense label SESSION --undo` (once for it and once for each change after it), or delete that line, then try again: {}", path.display())]
    LostConfidence {
        /// 1-based line number.
        line: usize,
        /// The change's id.
        id: u64,
        /// The sidecar.
        path: PathBuf,
    },
    /// A change holds a label that cannot be saved; nothing was saved.
    #[error("refusing to save the label of sample {stamp_nanos}: {problem}; nothing was saved — fix where the label came from, then try again: {}", path.display())]
    BadLabel {
        /// The sample's image stamp.
        stamp_nanos: u64,
        /// What is wrong.
        problem: String,
        /// The sidecar.
        path: PathBuf,
    },
    /// Saving a change failed; the sidecar was cut back to what it held.
    #[error("saving to the label sidecar failed ({cause}); the file was cut back to its last saved change, so only this change is lost — free some space (or fix the cause) and do it again: {}", path.display())]
    SaveFailed {
        /// Why the write or the sync failed.
        cause: std::io::Error,
        /// The sidecar.
        path: PathBuf,
    },
    /// Saving a change failed and so did cutting the partial line off.
    #[error("saving to the label sidecar failed ({cause}) and cutting off what was partly written failed too ({cut}); nothing more is saved until the file has been read again and cut back, which the next save tries first — free some space (or fix the cause) and do it again: {}", path.display())]
    SaveNotUndone {
        /// Why the write or the sync failed.
        cause: std::io::Error,
        /// Why the truncation failed.
        cut: std::io::Error,
        /// The sidecar.
        path: PathBuf,
    },
    /// An unfinished last line (a save that was killed) could not be cut off.
    #[error("the label sidecar ends in an unfinished line that could not be cut off ({cause}); nothing was saved — make the file writable (or free some space), then try again: {}", path.display())]
    CutFailed {
        /// Why the truncation failed.
        cause: std::io::Error,
        /// The sidecar.
        path: PathBuf,
    },
    /// A store opened to read was asked to change.
    #[error("this label store was opened only to read, so it saves nothing; open it with `LabelStore::open` to change labels: {}", path.display())]
    ReadOnly {
        /// The sidecar.
        path: PathBuf,
    },
    /// An export would replace a label sidecar and its history.
    #[error("refusing to export labels over a label sidecar: its history of changes would be lost and every later command would fail; export to another file: {}", path.display())]
    ExportOverSidecar {
        /// The sidecar named as the export.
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
