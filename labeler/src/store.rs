//! The label store: an append-only journal beside the session.
//!
//! `NAME.mcap.labels.ndjson` holds one JSON object per line: a header naming
//! the session, then changes (a batch of labels with provenance and time),
//! undos and redos. Nothing is ever rewritten: each change is one appended
//! line, synced to disk before `apply` returns, so a kill loses at most the
//! line being written.
//!
//! Several processes may use one sidecar at once (the review window,
//! `label --auto`, `dataset`, `review`):
//!
//! * a save ([`LabelStore::apply`], [`LabelStore::undo`],
//!   [`LabelStore::redo`]) holds an exclusive lock (`flock`) on the file
//!   while it reads what others appended since, picks the id, appends and
//!   syncs, so ids are unique and the history in memory is the file's;
//! * [`LabelStore::read`] opens the file read-only under a shared lock: it
//!   needs no write access, creates nothing and cuts nothing, and never
//!   meets a line that is still being written;
//! * an unfinished last line (a save that was killed) is ignored when
//!   reading and cut off only by the next save, under its exclusive lock;
//! * a save that fails is cut back to the last saved line, so the next save
//!   never joins a fragment.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, ErrorKind, Seek, SeekFrom, Write};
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
    /// For labels computed from the kinematics: the robot and camera files
    /// they were computed with (name and SHA-256 of each). Absent in
    /// changes made by hand, and in sidecars older than this field.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub setup: Option<selfsense_body::SetupOrigin>,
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
            setup: None,
        }
    }

    /// The same change, recording the robot and camera it was computed with.
    #[must_use]
    pub fn with_setup(mut self, setup: selfsense_body::SetupOrigin) -> Self {
        self.setup = Some(setup);
        self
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
///
/// [`Self::open`] (or [`Self::open_for`]) to change labels, [`Self::read`]
/// (or [`Self::read_for`]) only to read them.
pub struct LabelStore {
    path: PathBuf,
    session_id: String,
    journal: Journal,
    /// The open file, for a store that saves.
    writer: Option<Writer>,
}

/// The sidecar as a store that saves holds it.
struct Writer {
    file: File,
    /// Bytes of the file read into the journal or written by this store:
    /// always the end of a line, and the length a failed save cuts back to.
    good_len: u64,
    /// A failed save could not be cut back: the file and the journal may
    /// differ, so the next save reads the file again from the start.
    stale: bool,
    #[cfg(test)]
    faults: tests::Faults,
}

/// What the lines read so far say.
#[derive(Default)]
struct Journal {
    history: Vec<HistoryItem>,
    /// Positions in `history` of the changes undone since the last new
    /// change, most recent last.
    redo_stack: Vec<usize>,
    /// Positions in `history` of changes whose labels lost their confidence
    /// (saved as `null` by an older version), with their line numbers.
    lost_confidence: BTreeMap<usize, usize>,
    session_id: Option<String>,
    /// Complete lines read or written.
    lines: usize,
}

impl Journal {
    fn push(&mut self, entry: Entry, lost_confidence: bool) {
        self.lines += 1;
        match entry {
            Entry::Header { session_id, .. } => self.session_id = Some(session_id),
            Entry::Change { id, change } => {
                if lost_confidence {
                    self.lost_confidence.insert(self.history.len(), self.lines);
                }
                self.history.push(HistoryItem {
                    id,
                    change,
                    applied: true,
                });
                self.redo_stack.clear();
            }
            Entry::Undo { id, .. } => {
                // The most recent change in effect with that id, which is
                // the one `undo` picked (ids repeat only in sidecars that
                // two unlocked writers shared).
                if let Some(i) = self.history.iter().rposition(|h| h.applied && h.id == id) {
                    self.history[i].applied = false;
                    self.redo_stack.push(i);
                }
            }
            Entry::Redo { id, .. } => {
                let history = &self.history;
                if let Some(k) = self
                    .redo_stack
                    .iter()
                    .rposition(|&i| history.get(i).is_some_and(|h| h.id == id))
                {
                    let i = self.redo_stack.remove(k);
                    if let Some(item) = self.history.get_mut(i) {
                        item.applied = true;
                    }
                }
            }
        }
    }

    fn next_id(&self) -> u64 {
        self.history
            .iter()
            .map(|h| h.id)
            .max()
            .map_or(1, |id| id + 1)
    }

    /// The first change in effect whose labels lost their confidence: its
    /// line and id.
    fn lost_in_effect(&self) -> Option<(usize, u64)> {
        self.lost_confidence.iter().find_map(|(&i, &line)| {
            self.history
                .get(i)
                .filter(|h| h.applied)
                .map(|h| (line, h.id))
        })
    }
}

const FORMAT: u32 = 1;

impl LabelStore {
    /// Opens (or creates) the sidecar of `session` to change its labels.
    pub fn open_for(session: &Path) -> Result<Self> {
        let reader = selfsense_recorder::session::SessionReader::open(session)?;
        let id = reader.require_description()?.session_id.clone();
        Self::open(&sidecar_path(session), &id)
    }

    /// Reads the labels of `session` without changing anything (see
    /// [`Self::read`]).
    pub fn read_for(session: &Path) -> Result<Self> {
        let reader = selfsense_recorder::session::SessionReader::open(session)?;
        let id = reader.require_description()?.session_id.clone();
        Self::read(&sidecar_path(session), &id)
    }

    /// Opens (or creates) the sidecar at `path` for the session
    /// `session_id`, to change its labels. An unfinished last line (a save
    /// that was killed) is cut off.
    ///
    /// Labels that an older version saved without a confidence do not stop
    /// the opening, so that they can be undone; [`Self::labels`] and
    /// [`Self::apply`] refuse them while they are in effect.
    pub fn open(path: &Path, session_id: &str) -> Result<Self> {
        let file = OpenOptions::new()
            .read(true)
            .append(true)
            .create(true)
            .open(path)
            .map_err(|e| Error::io("opening the label sidecar to save labels", path, e))?;
        let mut store = Self {
            path: path.to_owned(),
            session_id: session_id.to_owned(),
            journal: Journal::default(),
            writer: Some(Writer {
                file,
                good_len: 0,
                stale: false,
                #[cfg(test)]
                faults: tests::Faults::default(),
            }),
        };
        store.save(|_| Ok(()))?;
        Ok(store)
    }

    /// Reads the sidecar at `path` for the session `session_id` without
    /// changing anything: the file is opened read-only under a shared lock
    /// (so a save in progress is waited for, never seen half done), an
    /// unfinished last line is ignored, and a missing sidecar reads as no
    /// labels and is not created. The store saves nothing.
    pub fn read(path: &Path, session_id: &str) -> Result<Self> {
        let mut store = Self {
            path: path.to_owned(),
            session_id: session_id.to_owned(),
            journal: Journal::default(),
            writer: None,
        };
        let file = match File::open(path) {
            Ok(file) => file,
            Err(e) if e.kind() == ErrorKind::NotFound => return Ok(store),
            Err(e) => return Err(Error::io("opening the label sidecar to read it", path, e)),
        };
        lock(&file, false, path)?;
        let read = read_from(&file, 0, &mut store.journal, path);
        unlock(&file, path);
        // An unfinished last line is left for the next save to cut off.
        let _unfinished = read?;
        store.check_session()?;
        store.check_labels()?;
        Ok(store)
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
        &self.journal.history
    }

    /// Saves a change; returns its id.
    ///
    /// Every label must pass [`Label::validate`] (so the file never holds a
    /// number JSON cannot carry); otherwise nothing is saved.
    pub fn apply(&mut self, change: Change) -> Result<u64> {
        self.save(|store| {
            store.check_labels()?;
            let id = store.journal.next_id();
            store.append(Entry::Change { id, change })?;
            Ok(id)
        })
    }

    /// Undoes the most recent change in effect; returns its id.
    pub fn undo(&mut self) -> Result<u64> {
        self.save(|store| {
            let id = store
                .journal
                .history
                .iter()
                .rev()
                .find(|h| h.applied)
                .map(|h| h.id)
                .ok_or_else(|| Error::InvalidArgument("nothing to undo".to_owned()))?;
            store.append(Entry::Undo {
                id,
                time_unix_nanos: selfsense_recorder::session::unix_nanos_now(),
            })?;
            Ok(id)
        })
    }

    /// Redoes the most recently undone change; returns its id.
    pub fn redo(&mut self) -> Result<u64> {
        self.save(|store| {
            let journal = &store.journal;
            let id = journal
                .redo_stack
                .last()
                .and_then(|&i| journal.history.get(i))
                .map(|h| h.id)
                .ok_or_else(|| Error::InvalidArgument("nothing to redo".to_owned()))?;
            store.append(Entry::Redo {
                id,
                time_unix_nanos: selfsense_recorder::session::unix_nanos_now(),
            })?;
            Ok(id)
        })
    }

    /// The label in effect for each sample, by image stamp.
    ///
    /// Unchecked: a change that an older version saved without confidences
    /// shows here with NaN ones; [`Self::labels`] refuses it instead.
    #[must_use]
    pub fn current(&self) -> BTreeMap<u64, Label> {
        let mut out = BTreeMap::new();
        for item in self.journal.history.iter().filter(|h| h.applied) {
            for label in &item.change.labels {
                out.insert(label.stamp_nanos, label.clone());
            }
        }
        out
    }

    /// The label in effect for each sample, by image stamp, once
    /// [`Self::check_labels`] has passed.
    pub fn labels(&self) -> Result<BTreeMap<u64, Label>> {
        self.check_labels()?;
        Ok(self.current())
    }

    /// Refuses a sidecar in which a change in effect has labels without a
    /// confidence (saved as `null` by an older version); the error names
    /// its line and says how to undo it.
    pub fn check_labels(&self) -> Result<()> {
        match self.journal.lost_in_effect() {
            Some((line, id)) => Err(Error::LostConfidence {
                line,
                id,
                path: self.path.clone(),
            }),
            None => Ok(()),
        }
    }

    /// Writes the labels in effect to `target` (`.csv` or `.ndjson`, see
    /// [`crate::exchange::export`]); returns how many. Refuses the sidecar
    /// itself as the target, under any name.
    pub fn export(&self, target: &Path) -> Result<usize> {
        self.check_export_target(target)?;
        let labels: Vec<Label> = self.labels()?.into_values().collect();
        crate::exchange::export(&labels, target)?;
        Ok(labels.len())
    }

    /// Refuses `target` as an export when it is this sidecar, under any
    /// name (a link, another spelling of the path); for checking before
    /// anything else is done.
    pub fn check_export_target(&self, target: &Path) -> Result<()> {
        if same_file(target, &self.path) {
            return Err(Error::ExportOverSidecar {
                path: target.to_owned(),
            });
        }
        Ok(())
    }

    /// Runs `act` under the exclusive lock, after reading what other
    /// processes appended since this store last read (and cutting off an
    /// unfinished last line).
    fn save<T>(&mut self, act: impl FnOnce(&mut Self) -> Result<T>) -> Result<T> {
        let Some(writer) = &self.writer else {
            return Err(Error::ReadOnly {
                path: self.path.clone(),
            });
        };
        lock(&writer.file, true, &self.path)?;
        let result = self.catch_up().and_then(|()| act(self));
        if let Some(writer) = &self.writer {
            unlock(&writer.file, &self.path);
        }
        result
    }

    /// Brings the journal up to the end of the file (the exclusive lock is
    /// held), writing the header into an empty file.
    fn catch_up(&mut self) -> Result<()> {
        let Some(w) = self.writer.as_mut() else {
            return Err(Error::ReadOnly {
                path: self.path.clone(),
            });
        };
        let path = &self.path;
        let len = w
            .file
            .metadata()
            .map_err(|e| Error::io("reading the label sidecar", path, e))?
            .len();
        if w.stale || len < w.good_len {
            // What this store read may no longer be the file: read it all.
            self.journal = Journal::default();
            w.good_len = 0;
            w.stale = false;
        }
        let unfinished = match read_from(&w.file, w.good_len, &mut self.journal, path) {
            Ok((end, unfinished)) => {
                w.good_len = end;
                unfinished
            }
            Err(e) => {
                // The journal took the lines before the bad one: start over next time.
                w.stale = true;
                return Err(e);
            }
        };
        if unfinished {
            // Nobody else writes while the exclusive lock is held, so this
            // is a save that was killed: cut it off before appending (but
            // leave another session's sidecar alone).
            if !matches!(&self.journal.session_id, Some(found) if *found != self.session_id) {
                cut(w, w.good_len).map_err(|cause| Error::CutFailed {
                    cause,
                    path: path.clone(),
                })?;
            }
        }
        self.check_session()?;
        if self.journal.lines == 0 {
            self.append(Entry::Header {
                format: FORMAT,
                session_id: self.session_id.clone(),
            })?;
        }
        Ok(())
    }

    fn check_session(&self) -> Result<()> {
        match &self.journal.session_id {
            Some(found) if *found != self.session_id => Err(Error::WrongSession {
                found: found.clone(),
                expected: self.session_id.clone(),
                path: self.path.clone(),
            }),
            None if self.journal.lines > 0 => Err(Error::CorruptSidecar {
                line: 1,
                problem: "no header line".to_owned(),
                path: self.path.clone(),
            }),
            _ => Ok(()),
        }
    }

    /// Appends and syncs one line (the exclusive lock is held); on failure
    /// cuts the file back to its last good length.
    fn append(&mut self, entry: Entry) -> Result<()> {
        let Some(w) = self.writer.as_mut() else {
            return Err(Error::ReadOnly {
                path: self.path.clone(),
            });
        };
        let path = &self.path;
        if let Entry::Change { change, .. } = &entry {
            for label in &change.labels {
                label.validate().map_err(|problem| Error::BadLabel {
                    stamp_nanos: label.stamp_nanos,
                    problem,
                    path: path.clone(),
                })?;
            }
        }
        let mut line =
            serde_json::to_vec(&entry).map_err(|e| Error::InvalidArgument(e.to_string()))?;
        line.push(b'\n');
        if let Err(cause) = write_and_sync(w, &line) {
            return Err(match cut(w, w.good_len) {
                Ok(()) => Error::SaveFailed {
                    cause,
                    path: path.clone(),
                },
                Err(cut) => {
                    w.stale = true;
                    Error::SaveNotUndone {
                        cause,
                        cut,
                        path: path.clone(),
                    }
                }
            });
        }
        w.good_len += line.len() as u64;
        self.journal.push(entry, false);
        Ok(())
    }
}

fn write_and_sync(w: &mut Writer, line: &[u8]) -> std::io::Result<()> {
    #[cfg(test)]
    if let Some(fault) = w.faults.next_write.take() {
        return fault.inject(&mut w.file, line);
    }
    w.file.write_all(line)?;
    w.file.sync_data()
}

/// Truncates the sidecar to `len` bytes and syncs that.
fn cut(w: &Writer, len: u64) -> std::io::Result<()> {
    #[cfg(test)]
    if w.faults.cut_fails {
        return Err(std::io::Error::other("cutting fails (injected)"));
    }
    w.file.set_len(len)?;
    w.file.sync_data()
}

/// Takes the sidecar's advisory lock (`flock`), waiting for it.
fn lock(file: &File, exclusive: bool, path: &Path) -> Result<()> {
    loop {
        let locked = if exclusive {
            file.lock()
        } else {
            file.lock_shared()
        };
        match locked {
            Ok(()) => return Ok(()),
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(Error::io("locking the label sidecar", path, e)),
        }
    }
}

fn unlock(file: &File, path: &Path) {
    // Closing the file releases the lock too; this only lets others in sooner.
    if let Err(e) = file.unlock() {
        tracing::warn!(
            "unlocking the label sidecar failed ({e}); it is released when the file is closed: {}",
            path.display()
        );
    }
}

/// Reads the complete lines of `file` from byte `from` into `journal`;
/// returns where the last complete line ends and whether an unfinished one
/// follows it.
fn read_from(file: &File, from: u64, journal: &mut Journal, path: &Path) -> Result<(u64, bool)> {
    let mut reader = BufReader::with_capacity(1 << 16, file);
    reader
        .seek(SeekFrom::Start(from))
        .map_err(|e| Error::io("reading the label sidecar", path, e))?;
    let mut end = from;
    let mut line = Vec::new();
    loop {
        line.clear();
        let n = reader
            .read_until(b'\n', &mut line)
            .map_err(|e| Error::io("reading the label sidecar", path, e))?;
        if n == 0 {
            return Ok((end, false));
        }
        if line.last() != Some(&b'\n') {
            // A torn last line: it was never fully saved.
            return Ok((end, true));
        }
        let (entry, lost) = parse_line(&line).map_err(|problem| Error::CorruptSidecar {
            line: journal.lines + 1,
            problem,
            path: path.to_owned(),
        })?;
        journal.push(entry, lost);
        end += n as u64;
    }
}

/// One line of the journal; `true` when it is a change whose labels lost
/// their confidence.
fn parse_line(line: &[u8]) -> std::result::Result<(Entry, bool), String> {
    let text = line.trim_ascii_end();
    match serde_json::from_slice::<Entry>(text) {
        Ok(entry) => Ok((entry, false)),
        Err(e) => with_lost_confidences(text)
            .map(|entry| (entry, true))
            .ok_or_else(|| e.to_string()),
    }
}

/// A change that an older version saved with `"confidence":null` (its
/// serialisation of NaN and infinities), read with those confidences NaN.
fn with_lost_confidences(text: &[u8]) -> Option<Entry> {
    let mut value: serde_json::Value = serde_json::from_slice(text).ok()?;
    let labels = value.get_mut("change")?.get_mut("labels")?.as_array_mut()?;
    let mut lost = Vec::new();
    for (i, label) in labels.iter_mut().enumerate() {
        if let Some(confidence) = label.get_mut("confidence")
            && confidence.is_null()
        {
            *confidence = serde_json::Value::from(Label::MIN_CONFIDENCE);
            lost.push(i);
        }
    }
    if lost.is_empty() {
        return None;
    }
    let mut entry: Entry = serde_json::from_value(value).ok()?;
    if let Entry::Change { change, .. } = &mut entry {
        for i in lost {
            if let Some(label) = change.labels.get_mut(i) {
                label.confidence = f32::NAN;
            }
        }
    }
    Some(entry)
}

/// Whether `a` and `b` name one file: the same inode when both exist, else
/// the same place once their folders are resolved.
fn same_file(a: &Path, b: &Path) -> bool {
    use std::os::unix::fs::MetadataExt as _;
    if let (Ok(x), Ok(y)) = (std::fs::metadata(a), std::fs::metadata(b)) {
        return x.dev() == y.dev() && x.ino() == y.ino();
    }
    match (resolved(a), resolved(b)) {
        (Some(x), Some(y)) => x == y,
        _ => false,
    }
}

fn resolved(path: &Path) -> Option<PathBuf> {
    std::fs::canonicalize(path).ok().or_else(|| {
        let name = path.file_name()?;
        let folder = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        Some(std::fs::canonicalize(folder).ok()?.join(name))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::label::Tag;

    /// Faults a test asks a store's next save to meet.
    #[derive(Default)]
    pub(super) struct Faults {
        pub(super) next_write: Option<Fault>,
        pub(super) cut_fails: bool,
    }

    #[derive(Clone, Copy)]
    pub(super) enum Fault {
        /// Half the line reaches the file, then the disk is full.
        HalfWritten,
        /// The whole line is written, then the sync fails.
        NotSynced,
    }

    impl Fault {
        pub(super) fn inject(self, file: &mut File, line: &[u8]) -> std::io::Result<()> {
            match self {
                Self::HalfWritten => {
                    file.write_all(&line[..line.len() / 2])?;
                    Err(std::io::Error::from(ErrorKind::StorageFull))
                }
                Self::NotSynced => {
                    file.write_all(line)?;
                    Err(std::io::Error::other("sync failed (injected)"))
                }
            }
        }
    }

    fn faults(store: &mut LabelStore) -> &mut Faults {
        &mut store.writer.as_mut().unwrap().faults
    }

    fn one(stamp: u64, note: &str) -> Change {
        Change::new(
            Provenance::Manual,
            note,
            vec![label(stamp, Tag::SelfInView, Provenance::Manual)],
        )
    }

    #[test]
    fn a_changes_set_up_is_kept_and_old_lines_without_one_still_read() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.mcap.labels.ndjson");
        let mut store = LabelStore::open(&path, "sid").unwrap();
        let setup = selfsense_body::Setup::built_in().unwrap().origin;
        let _ = store.apply(one(1, "plain")).unwrap();
        let _ = store
            .apply(one(2, "auto").with_setup(setup.clone()))
            .unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(!text.lines().nth(1).unwrap().contains("setup"), "{text}");
        assert!(text.lines().nth(2).unwrap().contains(&setup.robot.sha256));
        let again = LabelStore::read(&path, "sid").unwrap();
        assert_eq!(again.history()[0].change.setup, None);
        assert_eq!(again.history()[1].change.setup, Some(setup));
    }

    fn ids(store: &LabelStore) -> Vec<u64> {
        store.history().iter().map(|h| h.id).collect()
    }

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

    #[test]
    fn two_stores_on_one_sidecar_never_share_an_id() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.labels.ndjson");
        let mut a = LabelStore::open(&path, "abc").unwrap();
        let mut b = LabelStore::open(&path, "abc").unwrap();
        assert_eq!(a.apply(one(1, "a1")).unwrap(), 1);
        assert_eq!(
            b.apply(one(2, "b1")).unwrap(),
            2,
            "b reads a's change first"
        );
        assert_eq!(a.apply(one(3, "a2")).unwrap(), 3);
        assert_eq!(ids(&a), [1, 2, 3], "the history in memory is the file's");
        assert_eq!(
            b.undo().unwrap(),
            3,
            "undo takes the last change in the file"
        );
        assert_eq!(a.undo().unwrap(), 2);
        let read = LabelStore::read(&path, "abc").unwrap();
        assert_eq!(read.current().keys().copied().collect::<Vec<_>>(), [1]);

        // Threads with a store each: every id once.
        let path = dir.path().join("t.labels.ndjson");
        std::thread::scope(|scope| {
            for t in 0..4u64 {
                let path = &path;
                scope.spawn(move || {
                    let mut store = LabelStore::open(path, "abc").unwrap();
                    for i in 0..25 {
                        store.apply(one(t * 100 + i, "thread")).unwrap();
                    }
                });
            }
        });
        let mut store = LabelStore::open(&path, "abc").unwrap();
        assert_eq!(ids(&store), (1..=100).collect::<Vec<_>>());
        for expected in (1..=100).rev() {
            assert_eq!(store.undo().unwrap(), expected);
        }
        assert!(store.current().is_empty());
    }

    #[test]
    fn undo_marks_the_change_it_picked_when_ids_repeat() {
        // What two unlocked writers left behind: ids 1, 2, 2, 3, 3, 4, 5.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.labels.ndjson");
        let mut text = String::new();
        let mut push = |entry: &Entry| {
            text.push_str(&serde_json::to_string(entry).unwrap());
            text.push('\n');
        };
        push(&Entry::Header {
            format: FORMAT,
            session_id: "abc".to_owned(),
        });
        for (stamp, id) in [1, 2, 2, 3, 3, 4, 5].into_iter().enumerate() {
            push(&Entry::Change {
                id,
                change: one(stamp as u64, "legacy"),
            });
        }
        std::fs::write(&path, text).unwrap();
        let mut store = LabelStore::open(&path, "abc").unwrap();
        for left in (0..7).rev() {
            store.undo().unwrap();
            assert_eq!(store.current().len(), left, "every undo takes one change");
            let reread = LabelStore::read(&path, "abc").unwrap();
            assert_eq!(reread.history(), store.history(), "the file says the same");
        }
        assert!(store.undo().is_err(), "nothing left to undo");
        assert!(store.redo().is_ok());
        assert_eq!(store.current().len(), 1);
        assert_eq!(
            store.apply(one(9, "new")).unwrap(),
            6,
            "ids go on after the largest"
        );
    }

    #[test]
    fn reading_changes_nothing_and_creates_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.labels.ndjson");
        let store = LabelStore::read(&path, "abc").unwrap();
        assert!(store.current().is_empty());
        assert!(!path.exists(), "reading creates no sidecar");
        let mut read_only = LabelStore::read(&path, "abc").unwrap();
        assert!(matches!(read_only.undo(), Err(Error::ReadOnly { .. })));
        assert!(!path.exists());
        let mut store = LabelStore::open(&path, "abc").unwrap();
        store.apply(one(1, "one")).unwrap();
        drop(store);
        // A save in progress (or killed) looks like an unfinished line.
        let mut f = OpenOptions::new().append(true).open(&path).unwrap();
        f.write_all(br#"{"kind":"change","id":2,"change":{"provenance":"man"#)
            .unwrap();
        drop(f);
        let before = std::fs::read(&path).unwrap();
        let store = LabelStore::read(&path, "abc").unwrap();
        assert_eq!(store.current().len(), 1, "the unfinished line is ignored");
        assert_eq!(
            std::fs::read(&path).unwrap(),
            before,
            "and never cut by a reader"
        );
        let mut store = LabelStore::open(&path, "abc").unwrap();
        assert_eq!(store.apply(one(2, "two")).unwrap(), 2);
        assert_eq!(LabelStore::read(&path, "abc").unwrap().current().len(), 2);
    }

    #[test]
    fn a_failed_save_is_cut_back_so_the_next_save_joins_nothing() {
        for fault in [Fault::HalfWritten, Fault::NotSynced] {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("s.labels.ndjson");
            let mut store = LabelStore::open(&path, "abc").unwrap();
            store.apply(one(1, "one")).unwrap();
            let before = std::fs::read(&path).unwrap();
            faults(&mut store).next_write = Some(fault);
            let err = store.apply(one(2, "lost")).unwrap_err();
            assert!(matches!(err, Error::SaveFailed { .. }), "{err}");
            let message = err.to_string();
            assert!(
                message.contains("cut back") && message.ends_with("s.labels.ndjson"),
                "{message}"
            );
            assert_eq!(
                std::fs::read(&path).unwrap(),
                before,
                "the file is as it was"
            );
            assert_eq!(ids(&store), [1]);
            assert_eq!(store.apply(one(3, "three")).unwrap(), 2);
            let reread = LabelStore::read(&path, "abc").unwrap();
            assert_eq!(reread.history(), store.history());
            assert_eq!(reread.current().keys().copied().collect::<Vec<_>>(), [1, 3]);
        }
    }

    #[test]
    fn a_save_that_cannot_be_cut_back_stops_saving_until_the_file_is_read_again() {
        // Half a line stays in the file and cannot be cut off.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.labels.ndjson");
        let mut store = LabelStore::open(&path, "abc").unwrap();
        store.apply(one(1, "one")).unwrap();
        faults(&mut store).next_write = Some(Fault::HalfWritten);
        faults(&mut store).cut_fails = true;
        let err = store.apply(one(2, "lost")).unwrap_err();
        assert!(matches!(err, Error::SaveNotUndone { .. }), "{err}");
        let fragment = std::fs::read(&path).unwrap();
        let err = store.apply(one(3, "refused")).unwrap_err();
        assert!(matches!(err, Error::CutFailed { .. }), "{err}");
        assert_eq!(
            std::fs::read(&path).unwrap(),
            fragment,
            "nothing joins the fragment"
        );
        faults(&mut store).cut_fails = false;
        assert_eq!(store.apply(one(4, "four")).unwrap(), 2);
        let reread = LabelStore::read(&path, "abc").unwrap();
        assert_eq!(reread.history(), store.history());
        assert_eq!(reread.current().keys().copied().collect::<Vec<_>>(), [1, 4]);

        // A whole line whose sync failed stays in the file: it is read back
        // in, so the next id is not given twice.
        let path = dir.path().join("t.labels.ndjson");
        let mut store = LabelStore::open(&path, "abc").unwrap();
        faults(&mut store).next_write = Some(Fault::NotSynced);
        faults(&mut store).cut_fails = true;
        assert!(store.apply(one(1, "unsure")).is_err());
        faults(&mut store).cut_fails = false;
        assert_eq!(store.apply(one(2, "two")).unwrap(), 2);
        assert_eq!(ids(&store), [1, 2]);
        assert_eq!(ids(&LabelStore::read(&path, "abc").unwrap()), [1, 2]);
    }

    #[test]
    fn a_non_finite_or_out_of_range_label_is_never_saved() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.labels.ndjson");
        let mut store = LabelStore::open(&path, "abc").unwrap();
        let before = std::fs::read(&path).unwrap();
        for (confidence, coverage) in [
            (f32::NAN, None),
            (f32::INFINITY, None),
            (0.2, None),
            (0.9, Some(f64::NAN)),
        ] {
            let mut bad = label(7, Tag::SelfInView, Provenance::Manual);
            bad.confidence = confidence;
            bad.coverage = coverage;
            let change = Change::new(
                Provenance::Manual,
                "bad",
                vec![label(6, Tag::SelfInView, Provenance::Manual), bad],
            );
            let err = store.apply(change).unwrap_err().to_string();
            assert!(
                err.contains("sample 7") && err.contains("nothing was saved"),
                "{err}"
            );
            assert_eq!(std::fs::read(&path).unwrap(), before);
        }
        assert!(store.history().is_empty());
    }

    #[test]
    fn null_confidences_from_an_older_version_name_their_line_and_can_be_undone() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.labels.ndjson");
        let mut store = LabelStore::open(&path, "abc").unwrap();
        store.apply(one(1, "good")).unwrap();
        drop(store);
        // serde_json writes NaN as null, as the older version did.
        let mut nan = label(2, Tag::SelfInView, Provenance::Imported);
        nan.confidence = f32::NAN;
        let entry = Entry::Change {
            id: 2,
            change: Change::new(Provenance::Imported, "nan", vec![nan]),
        };
        let line = serde_json::to_string(&entry).unwrap();
        assert!(line.contains(r#""confidence":null"#), "{line}");
        let mut f = OpenOptions::new().append(true).open(&path).unwrap();
        writeln!(f, "{line}").unwrap();
        drop(f);
        let before = std::fs::read(&path).unwrap();
        let err = LabelStore::read(&path, "abc").err().unwrap().to_string();
        assert!(
            err.contains("line 3") && err.contains("change 2") && err.contains("--undo"),
            "{err}"
        );
        // Opening to change it works, so that it can be undone; nothing else
        // goes on top of it.
        let mut store = LabelStore::open(&path, "abc").unwrap();
        assert!(store.labels().is_err());
        let err = store.apply(one(3, "refused")).unwrap_err();
        assert!(
            matches!(err, Error::LostConfidence { line: 3, id: 2, .. }),
            "{err}"
        );
        assert_eq!(std::fs::read(&path).unwrap(), before);
        assert_eq!(store.undo().unwrap(), 2);
        assert_eq!(store.apply(one(3, "after")).unwrap(), 3);
        let store = LabelStore::read(&path, "abc").unwrap();
        assert_eq!(
            store.labels().unwrap().keys().copied().collect::<Vec<_>>(),
            [1, 3]
        );
    }

    #[test]
    fn export_refuses_the_sidecar_under_any_name() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.mcap.labels.ndjson");
        let mut store = LabelStore::open(&path, "abc").unwrap();
        store.apply(one(1, "one")).unwrap();
        let before = std::fs::read(&path).unwrap();
        let link = dir.path().join("link.ndjson");
        std::os::unix::fs::symlink(&path, &link).unwrap();
        let hard = dir.path().join("hard.ndjson");
        std::fs::hard_link(&path, &hard).unwrap();
        let dotted = dir.path().join(".").join("s.mcap.labels.ndjson");
        for target in [&path, &link, &hard, &dotted] {
            let err = store.export(target).unwrap_err();
            assert!(matches!(err, Error::ExportOverSidecar { .. }), "{err}");
        }
        assert_eq!(std::fs::read(&path).unwrap(), before);
        // Nor the place a sidecar would go, when there is none yet.
        let none = dir.path().join("t.mcap.labels.ndjson");
        let store = LabelStore::read(&none, "abc").unwrap();
        assert!(
            store
                .export(&dir.path().join(".").join("t.mcap.labels.ndjson"))
                .is_err()
        );
        assert!(!none.exists());
        assert_eq!(store.export(&dir.path().join("t.csv")).unwrap(), 0);
    }

    #[test]
    fn a_reader_waits_for_a_save_in_progress_and_cuts_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.labels.ndjson");
        let mut store = LabelStore::open(&path, "abc").unwrap();
        store.apply(one(1, "one")).unwrap();
        let mut line = serde_json::to_vec(&Entry::Change {
            id: 2,
            change: one(2, "two"),
        })
        .unwrap();
        line.push(b'\n');
        // Another process, halfway through saving change 2.
        let mut writer = OpenOptions::new().append(true).open(&path).unwrap();
        writer.lock().unwrap();
        writer.write_all(&line[..line.len() / 2]).unwrap();
        let (done_tx, done_rx) = std::sync::mpsc::channel();
        let reader = std::thread::spawn({
            let path = path.clone();
            move || {
                let read = LabelStore::read(&path, "abc").map(|s| ids(&s));
                done_tx.send(()).unwrap();
                read
            }
        });
        assert!(
            done_rx
                .recv_timeout(std::time::Duration::from_millis(300))
                .is_err(),
            "the reader waits for the lock"
        );
        writer.write_all(&line[line.len() / 2..]).unwrap();
        writer.unlock().unwrap();
        assert_eq!(
            reader.join().unwrap().unwrap(),
            [1, 2],
            "and sees the whole save"
        );
        assert_eq!(store.apply(one(3, "three")).unwrap(), 3);
    }
}
