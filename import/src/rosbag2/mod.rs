//! rosbag2 bags: a bag directory (`metadata.yaml` beside one or more MCAP
//! or sqlite3 storage files, read in the order it lists them) or a bare
//! rosbag2 MCAP file.
//!
//! * `metadata.yaml`, versions 4 to 9: storage
//!   identifier, storage files, topics with their types, serialisation and
//!   message counts; compressed bags (`compression_mode` `FILE` or
//!   `MESSAGE`) are refused with what to do;
//! * MCAP storage — read by the recorder's streaming
//!   [`SessionReader`](selfsense_recorder::session::SessionReader) (every
//!   length capped, chunk CRCs checked where the writer computed them), the
//!   topics from the file's summary section: type = schema name, definition
//!   = the `ros2msg` schema text;
//! * sqlite3 storage — the `.db3` files opened read-only as immutable (no
//!   journal, lock or WAL file is created beside the bag), messages in
//!   `timestamp` order one row at a time, definitions from the
//!   `message_definitions` table where the bag has one (ROS 2 Iron on).
//!
//! Every topic must be CDR (`serialization_format` / MCAP message encoding
//! `cdr`); a bag with any other topic is refused, naming it, because the
//! importer has no reader for it. [`Bag::total_bytes`] is the MCAP files'
//! size, or the sqlite3 files' summed payload sizes; [`Message::bytes_read`]
//! counts the same way.

mod mcap_files;
mod metadata;
mod sqlite;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::bag::{Bag, Message, Serialization, Topic};
use crate::error::{Error, Result};

use metadata::{Information, METADATA_FILE};

/// The storage plugin a bag was written with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Storage {
    /// `mcap`: `.mcap` files.
    Mcap,
    /// `sqlite3`: `.db3` files.
    Sqlite3,
}

/// A rosbag2 bag directory or bare rosbag2 MCAP file, opened for import.
///
/// ```no_run
/// use selfsense_import::Bag as _;
/// use selfsense_import::rosbag2::Rosbag2Bag;
///
/// let mut bag = Rosbag2Bag::open("rosbag2_2024_01_01-12_00_00".as_ref())?;
/// let wanted: Vec<bool> = bag.topics().iter().map(|t| t.name == "/joint_states").collect();
/// let mut count = 0;
/// bag.read(&wanted, &mut |_message| {
///     count += 1;
///     Ok(())
/// })?;
/// # Ok::<(), selfsense_import::Error>(())
/// ```
#[derive(Debug)]
pub struct Rosbag2Bag {
    path: PathBuf,
    storage: Storage,
    /// Opened from a bag directory (with or without `metadata.yaml`), not a bare file.
    directory: bool,
    files: Vec<StorageFile>,
    topics: Vec<Topic>,
    by_name: HashMap<String, usize>,
    total_bytes: u64,
    start_nanos: Option<u64>,
    duration_nanos: Option<u64>,
}

/// One storage file and what reading it needs.
#[derive(Debug)]
struct StorageFile {
    path: PathBuf,
    /// What it adds to [`Bag::total_bytes`].
    bytes: u64,
    kind: FileKind,
}

#[derive(Debug)]
enum FileKind {
    /// Its channels' `(topic, schema name)`.
    Mcap(Vec<(String, String)>),
    /// Its `topics` table's ids, as indexes into the bag's topics.
    Sqlite(HashMap<i64, usize>),
}

/// A topic as one storage file has it.
#[derive(Debug)]
struct FoundTopic {
    name: String,
    /// Empty when the file does not say (an MCAP channel without a schema).
    type_name: String,
    definition: String,
    /// Its messages in this file, when the file counts them.
    messages: Option<u64>,
}

/// Whether `path` is a directory that [`Rosbag2Bag::open`] reads as a
/// bag: one with rosbag2's `metadata.yaml`, or with `.mcap` files and no
/// `metadata.yaml`.
#[must_use]
pub fn is_rosbag2_dir(path: &Path) -> bool {
    if !path.is_dir() {
        return false;
    }
    if path.join(METADATA_FILE).exists() {
        return metadata::looks_like_rosbag2(path);
    }
    files_with_extension(path, "mcap").is_ok_and(|files| !files.is_empty())
}

impl Rosbag2Bag {
    /// Opens a bag directory, or a bare rosbag2 `.mcap` file, and reads its
    /// topics (from `metadata.yaml` and each storage file's own index). The
    /// messages are read by [`Bag::read`].
    pub fn open(path: &Path) -> Result<Self> {
        let metadata = std::fs::metadata(path).map_err(|e| Error::io("opening", path, e))?;
        if metadata.is_dir() {
            Self::open_dir(path)
        } else {
            Self::open_file(path)
        }
    }

    /// The storage plugin the bag was written with.
    #[must_use]
    pub fn storage(&self) -> Storage {
        self.storage
    }

    /// The storage files, in reading order.
    pub fn files(&self) -> impl Iterator<Item = &Path> {
        self.files.iter().map(|f| f.path.as_path())
    }

    /// The bag's start time (`metadata.yaml`'s `starting_time`, or the
    /// first message's log time in a bare MCAP file), when known.
    #[must_use]
    pub fn start_nanos(&self) -> Option<u64> {
        self.start_nanos
    }

    /// The bag's duration (`metadata.yaml`'s `duration`, or first to last
    /// log time in a bare MCAP file), when known.
    #[must_use]
    pub fn duration_nanos(&self) -> Option<u64> {
        self.duration_nanos
    }

    fn open_dir(dir: &Path) -> Result<Self> {
        let metadata_path = dir.join(METADATA_FILE);
        if !metadata_path.exists() {
            let mcaps = files_with_extension(dir, "mcap")?;
            if mcaps.is_empty() {
                let hint = if files_with_extension(dir, "db3")?.is_empty() {
                    "give the directory that `ros2 bag record` wrote, or a .mcap file"
                } else {
                    "its .db3 files are read through metadata.yaml: \
                     `ros2 bag reindex` rebuilds it"
                };
                return Err(Error::input(
                    dir,
                    format!(
                        "is not a rosbag2 bag: it has no {METADATA_FILE} and no .mcap file; {hint}"
                    ),
                ));
            }
            let mut bag = Self::empty(dir, Storage::Mcap, true);
            for file in &mcaps {
                bag.add_mcap(file)?;
            }
            bag.finish(&[])?;
            return Ok(bag);
        }
        let info = Information::read(&metadata_path)?;
        let storage = match info.storage_identifier.as_str() {
            "mcap" => Storage::Mcap,
            "sqlite3" => Storage::Sqlite3,
            other => {
                return Err(Error::input(
                    &metadata_path,
                    format!(
                        "names the storage identifier `{other}`; only `mcap` and `sqlite3` \
                         bags can be read: convert it with `ros2 bag convert`"
                    ),
                ));
            }
        };
        let files = info.storage_files(dir, &metadata_path)?;
        let mut bag = Self::empty(dir, storage, true);
        bag.start_nanos = info.start_nanos();
        bag.duration_nanos = info.duration_nanos();
        let mut listed_counts = Vec::new();
        for entry in &info.topics_with_message_count {
            let topic = &entry.topic_metadata;
            let index = bag.topic_index(&metadata_path, &topic.name, &topic.type_name)?;
            listed_counts.push((index, entry.message_count));
        }
        for file in &files {
            match storage {
                Storage::Mcap => {
                    bag.add_mcap(file)?;
                }
                Storage::Sqlite3 => bag.add_sqlite(file)?,
            }
        }
        bag.finish(&listed_counts)?;
        Ok(bag)
    }

    fn open_file(path: &Path) -> Result<Self> {
        let mut bag = Self::empty(path, Storage::Mcap, false);
        let times = bag.add_mcap(path)?;
        if let Some((start, end)) = times {
            bag.start_nanos = Some(start);
            bag.duration_nanos = Some(end.saturating_sub(start));
        }
        bag.finish(&[])?;
        Ok(bag)
    }

    fn empty(path: &Path, storage: Storage, directory: bool) -> Self {
        Self {
            path: path.to_owned(),
            storage,
            directory,
            files: Vec::new(),
            topics: Vec::new(),
            by_name: HashMap::new(),
            total_bytes: 0,
            start_nanos: None,
            duration_nanos: None,
        }
    }

    /// Scans one MCAP file's summary; returns its first and last log time.
    fn add_mcap(&mut self, path: &Path) -> Result<Option<(u64, u64)>> {
        let scan = mcap_files::scan(path)?;
        let mut channels = Vec::new();
        for found in scan.topics {
            self.found_topic(path, &found)?;
            channels.push((found.name, found.type_name));
        }
        self.total_bytes = self.total_bytes.saturating_add(scan.file_bytes);
        self.files.push(StorageFile {
            path: path.to_owned(),
            bytes: scan.file_bytes,
            kind: FileKind::Mcap(channels),
        });
        Ok(scan.log_times)
    }

    /// Scans one sqlite3 file's tables.
    fn add_sqlite(&mut self, path: &Path) -> Result<()> {
        let scan = sqlite::scan(path)?;
        let mut ids = HashMap::new();
        for (id, found) in scan.topics {
            let index = self.found_topic(path, &found)?;
            ids.insert(id, index);
        }
        self.total_bytes = self.total_bytes.saturating_add(scan.payload_bytes);
        self.files.push(StorageFile {
            path: path.to_owned(),
            bytes: scan.payload_bytes,
            kind: FileKind::Sqlite(ids),
        });
        Ok(())
    }

    /// The index of topic `name`, added if new; its type must agree with
    /// what was known before.
    fn topic_index(&mut self, source: &Path, name: &str, type_name: &str) -> Result<usize> {
        if let Some(&index) = self.by_name.get(name) {
            let known = &mut self.topics[index];
            if known.type_name.is_empty() {
                type_name.clone_into(&mut known.type_name);
            } else if !type_name.is_empty() && known.type_name != type_name {
                return Err(Error::input(
                    source,
                    format!(
                        "topic {name} is {type_name} here but {} elsewhere in the bag; \
                         a topic must keep one type: `ros2 bag reindex` rewrites \
                         metadata.yaml from the storage files",
                        known.type_name
                    ),
                ));
            }
            return Ok(index);
        }
        self.topics.push(Topic {
            name: name.to_owned(),
            type_name: type_name.to_owned(),
            serialization: Serialization::Cdr,
            definition: String::new(),
            messages: Some(0),
        });
        self.by_name.insert(name.to_owned(), self.topics.len() - 1);
        Ok(self.topics.len() - 1)
    }

    /// Adds what one storage file says about a topic. While being built,
    /// `Topic::messages` sums the storage files' own counts (`None` once
    /// one cannot say); [`Self::finish`] falls back on `metadata.yaml`'s.
    fn found_topic(&mut self, file: &Path, found: &FoundTopic) -> Result<usize> {
        let index = self.topic_index(file, &found.name, &found.type_name)?;
        let topic = &mut self.topics[index];
        if topic.definition.is_empty() {
            topic.definition.clone_from(&found.definition);
        }
        topic.messages = topic
            .messages
            .and_then(|sum| found.messages.map(|n| sum.saturating_add(n)));
        Ok(index)
    }

    /// Settles each topic's count (the storage files' own, else the one
    /// `metadata.yaml` lists) and checks that every topic has a type.
    fn finish(&mut self, listed_counts: &[(usize, Option<u64>)]) -> Result<()> {
        for &(index, listed) in listed_counts {
            let topic = &mut self.topics[index];
            if topic.messages.is_none() {
                topic.messages = listed;
            } else if listed.is_some() && topic.messages != listed {
                tracing::warn!(
                    "{}: topic {} has {} messages in its storage files but {} in {METADATA_FILE}; \
                     the storage files' count is used",
                    self.path.display(),
                    topic.name,
                    topic.messages.unwrap_or_default(),
                    listed.unwrap_or_default()
                );
            }
        }
        if let Some(topic) = self.topics.iter().find(|t| t.type_name.is_empty()) {
            return Err(Error::input(
                &self.path,
                format!(
                    "topic {} has no type: its MCAP channel has no schema and no \
                     {METADATA_FILE} names one, so its messages cannot be decoded",
                    topic.name
                ),
            ));
        }
        Ok(())
    }
}

impl Bag for Rosbag2Bag {
    fn format(&self) -> &'static str {
        match (self.directory, self.storage) {
            (true, Storage::Mcap) => "rosbag2 bag (mcap)",
            (true, Storage::Sqlite3) => "rosbag2 bag (sqlite3)",
            (false, _) => "rosbag2 MCAP file",
        }
    }

    fn path(&self) -> &Path {
        &self.path
    }

    fn topics(&self) -> &[Topic] {
        &self.topics
    }

    fn total_bytes(&self) -> u64 {
        self.total_bytes
    }

    fn read(
        &mut self,
        wanted: &[bool],
        visit: &mut dyn FnMut(Message<'_>) -> Result<()>,
    ) -> Result<()> {
        let mut base = 0u64;
        for file in &self.files {
            let end = base.saturating_add(file.bytes);
            match &file.kind {
                FileKind::Mcap(channels) => mcap_files::read(
                    &file.path,
                    &mcap_files::Selection {
                        by_name: &self.by_name,
                        channels,
                        wanted,
                    },
                    base,
                    end,
                    visit,
                )?,
                FileKind::Sqlite(ids) => sqlite::read(&file.path, ids, wanted, base, end, visit)?,
            }
            base = end;
        }
        Ok(())
    }
}

/// The files in `dir` whose names end in `.extension`, in natural order
/// (`bag_2` before `bag_10`, as rosbag2 numbers its splits).
fn files_with_extension(dir: &Path, extension: &str) -> Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io("listing", dir, e))?;
    let mut files = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| Error::io("listing", dir, e))?;
        let path = entry.path();
        if path.is_file() && path.extension().is_some_and(|e| e == extension) {
            files.push(path);
        }
    }
    files.sort_by(|a, b| natural_order(&a.to_string_lossy(), &b.to_string_lossy()));
    Ok(files)
}

/// Compares names with runs of digits compared as numbers.
fn natural_order(a: &str, b: &str) -> std::cmp::Ordering {
    let (mut a, mut b) = (a, b);
    loop {
        let (Some(ca), Some(cb)) = (a.chars().next(), b.chars().next()) else {
            return a.len().cmp(&b.len());
        };
        if ca.is_ascii_digit() && cb.is_ascii_digit() {
            let end_a = a.find(|c: char| !c.is_ascii_digit()).unwrap_or(a.len());
            let end_b = b.find(|c: char| !c.is_ascii_digit()).unwrap_or(b.len());
            let (na, nb) = (
                a[..end_a].trim_start_matches('0'),
                b[..end_b].trim_start_matches('0'),
            );
            let order = na.len().cmp(&nb.len()).then_with(|| na.cmp(nb));
            if order.is_ne() {
                return order;
            }
            a = &a[end_a..];
            b = &b[end_b..];
        } else {
            if ca != cb {
                return ca.cmp(&cb);
            }
            a = &a[ca.len_utf8()..];
            b = &b[cb.len_utf8()..];
        }
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;
    use std::fmt::Write as _;
    use std::io::BufWriter;

    use super::*;

    /// A channel of a test MCAP file: topic, schema (name, encoding, data)
    /// or none, message encoding.
    type TestChannel<'a> = (&'a str, Option<(&'a str, &'a str, &'a str)>, &'a str);

    /// Writes an MCAP file with these channels and `(channel, log time,
    /// payload)` messages (zstd chunks, as `ros2 bag record` writes by default).
    fn write_mcap(path: &Path, channels: &[TestChannel<'_>], messages: &[(usize, u64, &[u8])]) {
        write_mcap_with(
            path,
            channels,
            messages,
            mcap::WriteOptions::new().profile("ros2"),
        );
    }

    fn write_mcap_with(
        path: &Path,
        channels: &[TestChannel<'_>],
        messages: &[(usize, u64, &[u8])],
        options: mcap::WriteOptions,
    ) {
        let file = BufWriter::new(std::fs::File::create(path).unwrap());
        let mut writer = mcap::Writer::with_options(file, options).unwrap();
        let ids: Vec<u16> = channels
            .iter()
            .map(|(topic, schema, encoding)| {
                let schema_id = schema.map_or(0, |(name, schema_encoding, data)| {
                    writer
                        .add_schema(name, schema_encoding, data.as_bytes())
                        .unwrap()
                });
                writer
                    .add_channel(schema_id, topic, encoding, &BTreeMap::new())
                    .unwrap()
            })
            .collect();
        for (sequence, &(channel, log_time, data)) in messages.iter().enumerate() {
            writer
                .write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: ids[channel],
                        sequence: sequence as u32,
                        log_time,
                        publish_time: log_time,
                    },
                    data,
                )
                .unwrap();
        }
        writer.finish().unwrap();
    }

    const JOINTS: TestChannel<'static> = (
        "/joints",
        Some(("sensor_msgs/msg/JointState", "ros2msg", "string[] name\n")),
        "cdr",
    );
    const CLOCK: TestChannel<'static> = (
        "/clock",
        Some((
            "rosgraph_msgs/msg/Clock",
            "ros2msg",
            "builtin_interfaces/Time clock\n",
        )),
        "cdr",
    );

    /// `(topic, log time, payload)` of every wanted message.
    fn read_all(bag: &mut Rosbag2Bag, wanted: &[bool]) -> Vec<(String, u64, Vec<u8>, u64)> {
        let names: Vec<String> = bag.topics().iter().map(|t| t.name.clone()).collect();
        let mut out = Vec::new();
        bag.read(wanted, &mut |m| {
            out.push((
                names[m.topic].clone(),
                m.log_time_nanos,
                m.data.to_vec(),
                m.bytes_read,
            ));
            Ok(())
        })
        .unwrap();
        out
    }

    fn metadata(storage: &str, files: &[&str], topics: &[(&str, &str, u64)]) -> String {
        let mut text = format!(
            "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: {storage}\n  relative_file_paths:\n"
        );
        for file in files {
            writeln!(text, "    - {file}").unwrap();
        }
        text.push_str("  topics_with_message_count:\n");
        for (name, type_name, count) in topics {
            writeln!(
                text,
                "    - topic_metadata:\n        name: {name}\n        type: {type_name}\n        serialization_format: cdr\n        offered_qos_profiles: ''\n      message_count: {count}"
            )
            .unwrap();
        }
        text
    }

    #[test]
    fn mcap_splits_are_read_in_the_listed_order() {
        let dir = tempfile::tempdir().unwrap();
        // Listed 1 before 0: the list decides, not the names.
        write_mcap(
            &dir.path().join("b_1.mcap"),
            &[JOINTS, CLOCK],
            &[(0, 10, b"a"), (1, 11, b"bb")],
        );
        write_mcap(&dir.path().join("b_0.mcap"), &[JOINTS], &[(0, 20, b"ccc")]);
        std::fs::write(
            dir.path().join(METADATA_FILE),
            metadata(
                "mcap",
                &["b_1.mcap", "b_0.mcap"],
                &[
                    ("/joints", "sensor_msgs/msg/JointState", 2),
                    ("/clock", "rosgraph_msgs/msg/Clock", 1),
                ],
            ),
        )
        .unwrap();
        let mut bag = Rosbag2Bag::open(dir.path()).unwrap();
        assert_eq!(bag.format(), "rosbag2 bag (mcap)");
        let names: Vec<(&str, Option<u64>)> = bag
            .topics()
            .iter()
            .map(|t| (t.name.as_str(), t.messages))
            .collect();
        assert_eq!(names, [("/joints", Some(2)), ("/clock", Some(1))]);
        assert_eq!(bag.topics()[0].definition, "string[] name\n");
        let total: u64 = ["b_1.mcap", "b_0.mcap"]
            .iter()
            .map(|f| std::fs::metadata(dir.path().join(f)).unwrap().len())
            .sum();
        assert_eq!(bag.total_bytes(), total);
        let all = read_all(&mut bag, &[true, true]);
        let order: Vec<(&str, u64, &[u8])> = all
            .iter()
            .map(|(t, time, d, _)| (t.as_str(), *time, d.as_slice()))
            .collect();
        assert_eq!(
            order,
            [
                ("/joints", 10, &b"a"[..]),
                ("/clock", 11, b"bb"),
                ("/joints", 20, b"ccc")
            ]
        );
        // The second file's progress starts after the whole first file.
        let first_size = std::fs::metadata(dir.path().join("b_1.mcap"))
            .unwrap()
            .len();
        assert!(all[1].3 <= first_size && all[2].3 > first_size && all[2].3 <= total);

        let joints_only = read_all(&mut bag, &[true, false]);
        assert_eq!(joints_only.len(), 2);
        assert!(joints_only.iter().all(|(t, ..)| t == "/joints"));
        assert!(read_all(&mut bag, &[false, false]).is_empty());
    }

    #[test]
    fn mcap_channels_that_cannot_be_read_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let json = dir.path().join("json.mcap");
        write_mcap(
            &json,
            &[
                JOINTS,
                ("/status", Some(("Status", "jsonschema", "{}")), "json"),
            ],
            &[(0, 1, b"x"), (1, 2, b"{}")],
        );
        let e = Rosbag2Bag::open(&json).unwrap_err().to_string();
        assert!(
            e.contains("topic /status") && e.contains("`json`, not `cdr`"),
            "{e}"
        );

        // Without a schema a bare file has no type for the topic …
        let bare = dir.path().join("bag");
        std::fs::create_dir(&bare).unwrap();
        let file = bare.join("bag_0.mcap");
        write_mcap(&file, &[("/joints", None, "cdr")], &[(0, 1, b"x")]);
        let e = Rosbag2Bag::open(&file).unwrap_err().to_string();
        assert!(e.contains("topic /joints has no type"), "{e}");
        // … which metadata.yaml can give.
        std::fs::write(
            bare.join(METADATA_FILE),
            metadata(
                "mcap",
                &["bag_0.mcap"],
                &[("/joints", "sensor_msgs/msg/JointState", 1)],
            ),
        )
        .unwrap();
        let mut bag = Rosbag2Bag::open(&bare).unwrap();
        assert_eq!(bag.topics()[0].type_name, "sensor_msgs/msg/JointState");
        assert_eq!(bag.topics()[0].definition, "");
        assert_eq!(read_all(&mut bag, &[true]).len(), 1);

        // A type that contradicts metadata.yaml.
        write_mcap(&file, &[CLOCK], &[]);
        std::fs::write(
            bare.join(METADATA_FILE),
            metadata(
                "mcap",
                &["bag_0.mcap"],
                &[("/clock", "std_msgs/msg/String", 0)],
            ),
        )
        .unwrap();
        let e = Rosbag2Bag::open(&bare).unwrap_err().to_string();
        assert!(
            e.contains("topic /clock is rosgraph_msgs/msg/Clock here but std_msgs/msg/String"),
            "{e}"
        );
    }

    #[test]
    fn a_damaged_mcap_chunk_points_to_recover() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("damaged.mcap");
        let payload = vec![0x42u8; 4000];
        write_mcap_with(
            &file,
            &[JOINTS],
            &[(0, 1, &payload)],
            mcap::WriteOptions::new().profile("ros2").compression(None),
        );
        let mut bytes = std::fs::read(&file).unwrap();
        let at = bytes
            .windows(64)
            .position(|w| w.iter().all(|&b| b == 0x42))
            .unwrap();
        bytes[at + 100] ^= 0xff;
        std::fs::write(&file, &bytes).unwrap();
        // The summary is intact, so it opens; the chunk's CRC stops the read.
        let mut bag = Rosbag2Bag::open(&file).unwrap();
        let mut visited = 0;
        let e = bag
            .read(&[true], &mut |_| {
                visited += 1;
                Ok(())
            })
            .unwrap_err()
            .to_string();
        assert_eq!(visited, 0, "no damaged payload is handed out");
        assert!(
            e.contains("damaged") && e.contains("selfsense recover"),
            "{e}"
        );
    }

    /// A `.db3` as rosbag2 before Iron wrote it (schema 1: no `offered_qos_profiles`, no
    /// definitions), without the timestamp index, messages inserted out of
    /// timestamp order.
    fn write_old_db3(path: &Path) {
        let db = rusqlite::Connection::open(path).unwrap();
        db.execute_batch(
            "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
                                 serialization_format TEXT NOT NULL);
             CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL,
                                   timestamp INTEGER NOT NULL, data BLOB NOT NULL);
             INSERT INTO topics VALUES (1, '/joints', 'sensor_msgs/msg/JointState', 'cdr');
             INSERT INTO topics VALUES (7, '/clock', 'rosgraph_msgs/msg/Clock', 'cdr');
             INSERT INTO messages (topic_id, timestamp, data) VALUES (1, 30, x'03');
             INSERT INTO messages (topic_id, timestamp, data) VALUES (7, 10, x'0101');
             INSERT INTO messages (topic_id, timestamp, data) VALUES (1, 20, x'02');
             INSERT INTO messages (topic_id, timestamp, data) VALUES (1, 10, x'01');",
        )
        .unwrap();
    }

    #[test]
    fn sqlite_messages_come_in_timestamp_order_without_an_index() {
        let dir = tempfile::tempdir().unwrap();
        // Characters a file: URI has to escape.
        let bag = dir.path().join("a bag?#%");
        std::fs::create_dir(&bag).unwrap();
        write_old_db3(&bag.join("a_0.db3"));
        std::fs::write(
            bag.join(METADATA_FILE),
            metadata(
                "sqlite3",
                &["a_0.db3"],
                &[
                    ("/joints", "sensor_msgs/msg/JointState", 3),
                    ("/clock", "rosgraph_msgs/msg/Clock", 1),
                ],
            )
            .replace("version: 5", "version: 4"),
        )
        .unwrap();
        let files_before: Vec<_> = std::fs::read_dir(&bag)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        let mut opened = Rosbag2Bag::open(&bag).unwrap();
        assert_eq!(opened.format(), "rosbag2 bag (sqlite3)");
        assert_eq!(opened.total_bytes(), 5);
        let topics: Vec<(&str, Option<u64>, &str)> = opened
            .topics()
            .iter()
            .map(|t| (t.name.as_str(), t.messages, t.definition.as_str()))
            .collect();
        assert_eq!(topics, [("/joints", Some(3), ""), ("/clock", Some(1), "")]);
        let all = read_all(&mut opened, &[true, true]);
        let order: Vec<(&str, u64, &[u8])> = all
            .iter()
            .map(|(t, time, d, _)| (t.as_str(), *time, d.as_slice()))
            .collect();
        // Equal timestamps keep insertion order.
        assert_eq!(
            order,
            [
                ("/clock", 10, &[1u8, 1][..]),
                ("/joints", 10, &[1][..]),
                ("/joints", 20, &[2][..]),
                ("/joints", 30, &[3][..])
            ]
        );
        // Progress counts payload bytes.
        let progress: Vec<u64> = all.iter().map(|m| m.3).collect();
        assert_eq!(progress, [2, 3, 4, 5]);
        let joints = read_all(&mut opened, &[true, false]);
        let progress: Vec<u64> = joints.iter().map(|m| m.3).collect();
        assert_eq!(progress, [3, 4, 5], "unwanted payloads count too");
        let files_after: Vec<_> = std::fs::read_dir(&bag)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(files_before, files_after, "no journal or lock file appears");
    }

    #[test]
    fn sqlite_with_an_unreplayed_log_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        write_old_db3(&dir.path().join("a_0.db3"));
        std::fs::write(
            dir.path().join(METADATA_FILE),
            metadata("sqlite3", &["a_0.db3"], &[]),
        )
        .unwrap();
        assert_eq!(Rosbag2Bag::open(dir.path()).unwrap().topics().len(), 2);
        std::fs::write(dir.path().join("a_0.db3-wal"), b"pages").unwrap();
        let e = Rosbag2Bag::open(dir.path()).unwrap_err().to_string();
        assert!(e.contains("a_0.db3-wal") && e.contains("not closed"), "{e}");

        // A message on a topic the table does not list.
        std::fs::remove_file(dir.path().join("a_0.db3-wal")).unwrap();
        let db = rusqlite::Connection::open(dir.path().join("a_0.db3")).unwrap();
        db.execute(
            "INSERT INTO messages (topic_id, timestamp, data) VALUES (9, 1, x'00')",
            [],
        )
        .unwrap();
        drop(db);
        let e = Rosbag2Bag::open(dir.path()).unwrap_err().to_string();
        assert!(e.contains("topic id 9") && e.contains("damaged"), "{e}");
    }

    #[test]
    fn splits_sort_by_number() {
        let mut names = vec![
            "bag_10.mcap",
            "bag_2.mcap",
            "bag_0.mcap",
            "bag_1.mcap",
            "a.mcap",
        ];
        names.sort_by(|a, b| natural_order(a, b));
        assert_eq!(
            names,
            [
                "a.mcap",
                "bag_0.mcap",
                "bag_1.mcap",
                "bag_2.mcap",
                "bag_10.mcap"
            ]
        );
    }
}
