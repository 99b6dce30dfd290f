//! The label store: an append-only journal beside the session.
//!
//! `NAME.mcap.labels.ndjson` holds one JSON object per line: a header naming
//! the session, then changes (a batch of labels with provenance and time),
//! undos and redos. Nothing is ever rewritten: each change is one appended
//! line, flushed to disk before `apply` returns, so a kill loses at most the
//! line being written — which is then ignored and cut off on the next open.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::label::{Label, Provenance};

/// The sidecar of a session file.
#[must_use]
pub fn sidecar_path(session: &Path) -> PathBuf {
    let mut name = session.file_name().unwrap_or_default().to_os_string();
    name.push(".labels.ndjson");
    session.with_file_name(name)
}

/// A batch of labels applied together, undone together.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Change {
    /// Where the labels came from.
    pub provenance: Provenance,
    /// What was done, for the history.
    pub note: String,
    /// When, nanoseconds since the epoch.
    pub time_unix_nanos: u64,
    /// The labels.
    pub labels: Vec<Label>,
}

impl Change {
    /// A change stamped now.
    #[must_use]
    pub fn new(provenance: Provenance, note: &str, labels: Vec<Label>) -> Self {
        Self {
            provenance,
            note: note.to_owned(),
            time_unix_nanos: selfsense_recorder::session::unix_nanos_now(),
            labels,
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
enum Entry {
    Header { format: u32, session_id: String },
    Change { id: u64, change: Change },
    Undo { id: u64, time_unix_nanos: u64 },
    Redo { id: u64, time_unix_nanos: u64 },
}

/// One change in the history and whether it is in effect.
#[derive(Debug, Clone, PartialEq)]
pub struct HistoryItem {
    /// Its id.
    pub id: u64,
    /// The change.
    pub change: Change,
    /// False after an undo.
    pub applied: bool,
}

/// The labels of one session, with their history.
pub struct LabelStore {
    path: PathBuf,
    session_id: String,
    history: Vec<HistoryItem>,
    /// Ids undone since the last new change, most recent last.
    redo_stack: Vec<u64>,
    file: File,
}

const FORMAT: u32 = 1;

impl LabelStore {
    /// Opens (or creates) the sidecar of `session`.
    pub fn open_for(session: &Path) -> Result<Self> {
        let reader = selfsense_recorder::session::SessionReader::open(session)?;
        let id = reader.require_description()?.session_id.clone();
        Self::open(&sidecar_path(session), &id)
    }

    /// Opens (or creates) the sidecar at `path` for the session `session_id`.
    pub fn open(path: &Path, session_id: &str) -> Result<Self> {
        let mut history: Vec<HistoryItem> = Vec::new();
        let mut redo_stack = Vec::new();
        let mut found_id = None;
        let mut good_len = 0u64;
        if path.exists() {
            let file =
                File::open(path).map_err(|e| Error::io("opening the label sidecar", path, e))?;
            let mut reader = BufReader::new(file);
            let mut line = String::new();
            let mut number = 0;
            loop {
                line.clear();
                let n = reader
                    .read_line(&mut line)
                    .map_err(|e| Error::io("reading the label sidecar", path, e))?;
                if n == 0 {
                    break;
                }
                number += 1;
                let complete = line.ends_with('\n');
                let entry = match (serde_json::from_str::<Entry>(line.trim_end()), complete) {
                    (Ok(entry), true) => entry,
                    // A torn last line: it was never fully saved.
                    (_, false) => break,
                    (Err(e), true) => {
                        return Err(Error::CorruptSidecar {
                            line: number,
                            problem: e.to_string(),
                            path: path.to_owned(),
                        });
                    }
                };
                good_len += n as u64;
                match entry {
                    Entry::Header { session_id: id, .. } => found_id = Some(id),
                    Entry::Change { id, change } => {
                        history.push(HistoryItem {
                            id,
                            change,
                            applied: true,
                        });
                        redo_stack.clear();
                    }
                    Entry::Undo { id, .. } => {
                        if let Some(item) = history.iter_mut().find(|h| h.id == id) {
                            item.applied = false;
                            redo_stack.push(id);
                        }
                    }
                    Entry::Redo { id, .. } => {
                        if let Some(item) = history.iter_mut().find(|h| h.id == id) {
                            item.applied = true;
                            redo_stack.retain(|r| *r != id);
                        }
                    }
                }
            }
            match &found_id {
                Some(found) if found != session_id => {
                    return Err(Error::WrongSession {
                        found: found.clone(),
                        expected: session_id.to_owned(),
                        path: path.to_owned(),
                    });
                }
                None if good_len > 0 => {
                    return Err(Error::CorruptSidecar {
                        line: 1,
                        problem: "no header line".to_owned(),
                        path: path.to_owned(),
                    });
                }
                _ => {}
            }
        }
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| Error::io("opening the label sidecar", path, e))?;
        // Cut off a torn last line so appends start on a line boundary.
        if file
            .metadata()
            .map_err(|e| Error::io("reading the label sidecar", path, e))?
            .len()
            != good_len
        {
            file.set_len(good_len)
                .map_err(|e| Error::io("repairing the label sidecar", path, e))?;
        }
        let mut store = Self {
            path: path.to_owned(),
            session_id: session_id.to_owned(),
            history,
            redo_stack,
            file,
        };
        if good_len == 0 {
            store.append(&Entry::Header {
                format: FORMAT,
                session_id: session_id.to_owned(),
            })?;
        }
        Ok(store)
    }

    fn append(&mut self, entry: &Entry) -> Result<()> {
        let mut line =
            serde_json::to_string(entry).map_err(|e| Error::InvalidArgument(e.to_string()))?;
        line.push('\n');
        self.file
            .write_all(line.as_bytes())
            .and_then(|()| self.file.sync_data())
            .map_err(|e| Error::io("saving to the label sidecar", &self.path, e))
    }

    /// The sidecar file.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The session the labels belong to.
    #[must_use]
    pub fn session_id(&self) -> &str {
        &self.session_id
    }

    /// Every change ever made, in order.
    #[must_use]
    pub fn history(&self) -> &[HistoryItem] {
        &self.history
    }

    /// Saves a change; returns its id.
    pub fn apply(&mut self, change: Change) -> Result<u64> {
        let id = self.history.last().map_or(1, |h| h.id + 1);
        self.append(&Entry::Change {
            id,
            change: change.clone(),
        })?;
        self.history.push(HistoryItem {
            id,
            change,
            applied: true,
        });
        self.redo_stack.clear();
        Ok(id)
    }

    /// Undoes the most recent change in effect; returns its id.
    pub fn undo(&mut self) -> Result<u64> {
        let id = self
            .history
            .iter()
            .rev()
            .find(|h| h.applied)
            .map(|h| h.id)
            .ok_or_else(|| Error::InvalidArgument("nothing to undo".to_owned()))?;
        self.append(&Entry::Undo {
            id,
            time_unix_nanos: selfsense_recorder::session::unix_nanos_now(),
        })?;
        if let Some(item) = self.history.iter_mut().find(|h| h.id == id) {
            item.applied = false;
        }
        self.redo_stack.push(id);
        Ok(id)
    }

    /// Redoes the most recently undone change; returns its id.
    pub fn redo(&mut self) -> Result<u64> {
        let id = *self
            .redo_stack
            .last()
            .ok_or_else(|| Error::InvalidArgument("nothing to redo".to_owned()))?;
        self.append(&Entry::Redo {
            id,
            time_unix_nanos: selfsense_recorder::session::unix_nanos_now(),
        })?;
        if let Some(item) = self.history.iter_mut().find(|h| h.id == id) {
            item.applied = true;
        }
        self.redo_stack.pop();
        Ok(id)
    }

    /// The label in effect for each sample, by image stamp.
    #[must_use]
    pub fn current(&self) -> BTreeMap<u64, Label> {
        let mut out = BTreeMap::new();
        for item in self.history.iter().filter(|h| h.applied) {
            for label in &item.change.labels {
                out.insert(label.stamp_nanos, label.clone());
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::label::Tag;

    fn label(stamp: u64, tag: Tag, provenance: Provenance) -> Label {
        Label {
            stamp_nanos: stamp,
            tag,
            confidence: 0.9,
            provenance,
            image_self: None,
            proprio_self: None,
            coverage: None,
        }
    }

    #[test]
    fn changes_undo_redo_and_survive_reopening() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.mcap.labels.ndjson");
        let mut store = LabelStore::open(&path, "abc").unwrap();
        store
            .apply(Change::new(
                Provenance::AutoKinematics,
                "auto",
                vec![
                    label(1, Tag::SelfInView, Provenance::AutoKinematics),
                    label(2, Tag::Environment, Provenance::AutoKinematics),
                ],
            ))
            .unwrap();
        store
            .apply(Change::new(
                Provenance::Manual,
                "fix",
                vec![label(2, Tag::SelfInView, Provenance::Manual)],
            ))
            .unwrap();
        assert_eq!(store.current()[&2].tag, Tag::SelfInView);
        store.undo().unwrap();
        assert_eq!(store.current()[&2].tag, Tag::Environment);
        drop(store);
        let mut store = LabelStore::open(&path, "abc").unwrap();
        assert_eq!(
            store.current()[&2].tag,
            Tag::Environment,
            "the undo was saved"
        );
        store.redo().unwrap();
        assert_eq!(store.current()[&2].provenance, Provenance::Manual);
        assert_eq!(store.history().len(), 2, "the history is kept");
        assert!(store.redo().is_err());
    }

    #[test]
    fn a_torn_last_line_loses_nothing_saved_before() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.labels.ndjson");
        let mut store = LabelStore::open(&path, "abc").unwrap();
        store
            .apply(Change::new(
                Provenance::Manual,
                "one",
                vec![label(1, Tag::SelfInView, Provenance::Manual)],
            ))
            .unwrap();
        drop(store);
        // A kill in the middle of saving the next change.
        let mut f = OpenOptions::new().append(true).open(&path).unwrap();
        f.write_all(br#"{"kind":"change","id":2,"change":{"provenance":"man"#)
            .unwrap();
        drop(f);
        let mut store = LabelStore::open(&path, "abc").unwrap();
        assert_eq!(store.current().len(), 1);
        store
            .apply(Change::new(
                Provenance::Manual,
                "two",
                vec![label(2, Tag::Environment, Provenance::Manual)],
            ))
            .unwrap();
        drop(store);
        assert_eq!(LabelStore::open(&path, "abc").unwrap().current().len(), 2);
    }

    #[test]
    fn corrupt_or_foreign_sidecars_are_clear_errors_and_stay_untouched() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.labels.ndjson");
        let mut store = LabelStore::open(&path, "abc").unwrap();
        store
            .apply(Change::new(
                Provenance::Manual,
                "one",
                vec![label(1, Tag::SelfInView, Provenance::Manual)],
            ))
            .unwrap();
        drop(store);
        let err = LabelStore::open(&path, "other").err().unwrap().to_string();
        assert!(err.contains("belongs to session abc"), "{err}");
        let mut text = std::fs::read_to_string(&path).unwrap();
        text.insert_str(text.find('\n').unwrap() + 1, "garbage\n");
        std::fs::write(&path, &text).unwrap();
        let err = LabelStore::open(&path, "abc").err().unwrap().to_string();
        assert!(
            err.contains("line 2") && err.contains("history before it is intact"),
            "{err}"
        );
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            text,
            "nothing rewritten"
        );
    }
}
