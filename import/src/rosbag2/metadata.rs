//! A rosbag2 bag directory's `metadata.yaml`.
//!
//! Versions 4 to 9 of the file differ in fields this reader does not use
//! (per-file entries from 5, `custom_data` from 6, type hashes from 7,
//! `ros_distro` from 8, quality-of-service profiles as a YAML list from 9); only the
//! fields read here are declared, and every other one is ignored.

use std::io::Read;
use std::path::{Component, Path, PathBuf};

use serde::Deserialize;

use crate::error::{Error, Result};

/// The name of the file rosbag2 writes beside its storage files.
pub const METADATA_FILE: &str = "metadata.yaml";

/// The key every rosbag2 metadata file is under.
const TOP_KEY: &str = "rosbag2_bagfile_information";

/// The longest `metadata.yaml` read. A bag with thousands of topics writes
/// a few MiB; anything longer is not a rosbag2 metadata file.
const MAX_METADATA_BYTES: u64 = 16 << 20;

#[derive(Debug, Deserialize)]
struct MetadataFile {
    rosbag2_bagfile_information: Information,
}

/// What this reader takes from `metadata.yaml`.
#[derive(Debug, Default, Deserialize)]
#[serde(default)]
pub(crate) struct Information {
    pub version: Option<u64>,
    pub storage_identifier: String,
    pub relative_file_paths: Vec<String>,
    pub files: Vec<FileInformation>,
    pub topics_with_message_count: Vec<TopicWithCount>,
    pub starting_time: Option<StartingTime>,
    pub duration: Option<Duration>,
    pub compression_format: String,
    pub compression_mode: String,
}

/// One of `files` (version 5 on).
#[derive(Debug, Default, Deserialize)]
#[serde(default)]
pub(crate) struct FileInformation {
    pub path: String,
}

/// One of `topics_with_message_count`.
#[derive(Debug, Default, Deserialize)]
#[serde(default)]
pub(crate) struct TopicWithCount {
    pub topic_metadata: TopicMetadata,
    pub message_count: Option<u64>,
}

/// A topic's `topic_metadata`.
#[derive(Debug, Default, Deserialize)]
#[serde(default)]
pub(crate) struct TopicMetadata {
    pub name: String,
    #[serde(rename = "type")]
    pub type_name: String,
    pub serialization_format: String,
}

/// `starting_time`.
#[derive(Debug, Default, Deserialize)]
#[serde(default)]
pub(crate) struct StartingTime {
    pub nanoseconds_since_epoch: Option<i64>,
}

/// `duration`.
#[derive(Debug, Default, Deserialize)]
#[serde(default)]
pub(crate) struct Duration {
    pub nanoseconds: Option<i64>,
}

/// Reads at most [`MAX_METADATA_BYTES`] of `path` as text.
fn read_capped(path: &Path) -> Result<String> {
    let file = std::fs::File::open(path).map_err(|e| Error::io("opening", path, e))?;
    let mut text = String::new();
    file.take(MAX_METADATA_BYTES + 1)
        .read_to_string(&mut text)
        .map_err(|e| {
            if e.kind() == std::io::ErrorKind::InvalidData {
                Error::input(
                    path,
                    "is not text (not UTF-8), so not a rosbag2 metadata file; \
                     give the bag directory that `ros2 bag record` wrote",
                )
            } else {
                Error::io("reading", path, e)
            }
        })?;
    if text.len() as u64 > MAX_METADATA_BYTES {
        return Err(Error::input(
            path,
            format!(
                "is longer than {} MiB, more than any rosbag2 metadata file; \
                 give the bag directory that `ros2 bag record` wrote",
                MAX_METADATA_BYTES >> 20
            ),
        ));
    }
    Ok(text)
}

/// Whether `dir/metadata.yaml` looks like rosbag2's (names its top key).
pub(crate) fn looks_like_rosbag2(dir: &Path) -> bool {
    read_capped(&dir.join(METADATA_FILE)).is_ok_and(|text| text.contains(TOP_KEY))
}

impl Information {
    /// Parses `path` (a `metadata.yaml`).
    pub(crate) fn read(path: &Path) -> Result<Self> {
        let text = read_capped(path)?;
        Self::parse(&text, path)
    }

    /// Parses the text of `path`.
    pub(crate) fn parse(text: &str, path: &Path) -> Result<Self> {
        let file: MetadataFile = serde_norway::from_str(text).map_err(|e| {
            if text.contains(TOP_KEY) {
                Error::input(
                    path,
                    format!(
                        "is not a readable rosbag2 metadata file ({e}); \
                         `ros2 bag reindex` rewrites it from the storage files"
                    ),
                )
            } else {
                Error::input(
                    path,
                    format!(
                        "has no `{TOP_KEY}`, so it is not rosbag2's metadata file; \
                         give the bag directory that `ros2 bag record` wrote"
                    ),
                )
            }
        })?;
        let info = file.rosbag2_bagfile_information;
        let mode = info.compression_mode.trim();
        if !(mode.is_empty() || mode.eq_ignore_ascii_case("none")) {
            return Err(Error::input(
                path,
                format!(
                    "says the bag is compressed (compression mode {mode}, format {}); \
                     write an uncompressed copy with `ros2 bag convert` and import that",
                    info.compression_format
                ),
            ));
        }
        for (i, entry) in info.topics_with_message_count.iter().enumerate() {
            let topic = &entry.topic_metadata;
            if topic.name.is_empty() || topic.type_name.is_empty() {
                return Err(Error::input(
                    path,
                    format!(
                        "topic {} in topics_with_message_count has no name or no type; \
                         `ros2 bag reindex` rewrites the file from the storage files",
                        i + 1
                    ),
                ));
            }
            if topic.serialization_format != "cdr" {
                return Err(Error::input(
                    path,
                    format!(
                        "topic {} is serialised as `{}`, not `cdr`; only ROS 2 (CDR) \
                         topics can be imported",
                        topic.name, topic.serialization_format
                    ),
                ));
            }
        }
        Ok(info)
    }

    /// The storage files, in the order listed, resolved inside `dir`; each
    /// must exist.
    pub(crate) fn storage_files(&self, dir: &Path, metadata_path: &Path) -> Result<Vec<PathBuf>> {
        let listed: Vec<&str> = if self.relative_file_paths.is_empty() {
            self.files.iter().map(|f| f.path.as_str()).collect()
        } else {
            self.relative_file_paths
                .iter()
                .map(String::as_str)
                .collect()
        };
        if listed.is_empty() {
            return Err(Error::input(
                metadata_path,
                "lists no storage files (relative_file_paths is empty); \
                 `ros2 bag reindex` rewrites it from the storage files",
            ));
        }
        listed
            .into_iter()
            .map(|relative| resolve(dir, relative, metadata_path))
            .collect()
    }

    /// `starting_time` in nanoseconds, when given and not negative.
    pub(crate) fn start_nanos(&self) -> Option<u64> {
        self.starting_time
            .as_ref()
            .and_then(|t| t.nanoseconds_since_epoch)
            .and_then(|n| u64::try_from(n).ok())
    }

    /// `duration` in nanoseconds, when given and not negative.
    pub(crate) fn duration_nanos(&self) -> Option<u64> {
        self.duration
            .as_ref()
            .and_then(|d| d.nanoseconds)
            .and_then(|n| u64::try_from(n).ok())
    }
}

/// `relative` inside `dir`: plain names only (no `..`, no absolute path),
/// so the bag never points outside its directory. Bags before version 4
/// wrote paths starting with the directory's own name; those are accepted
/// too.
fn resolve(dir: &Path, relative: &str, metadata_path: &Path) -> Result<PathBuf> {
    let relative_path = Path::new(relative);
    let plain = !relative.is_empty()
        && relative_path
            .components()
            .all(|c| matches!(c, Component::Normal(_)));
    if !plain {
        return Err(Error::input(
            metadata_path,
            format!(
                "lists the storage file `{relative}`, which is not a plain name inside \
                 the bag directory; fix relative_file_paths or reindex the bag with \
                 `ros2 bag reindex`"
            ),
        ));
    }
    let inside = dir.join(relative_path);
    if inside.is_file() {
        return Ok(inside);
    }
    if let Some(rest) = dir
        .file_name()
        .and_then(|name| relative_path.strip_prefix(name).ok())
        .filter(|rest| !rest.as_os_str().is_empty())
    {
        let older = dir.join(rest);
        if older.is_file() {
            return Ok(older);
        }
    }
    Err(Error::input(
        &inside,
        format!(
            "is listed in {METADATA_FILE} but missing; copy the whole bag directory \
             (every file it lists)"
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    const VERSION_4: &str = "\
rosbag2_bagfile_information:
  version: 4
  storage_identifier: sqlite3
  relative_file_paths:
    - bag_0.db3
  duration:
    nanoseconds: 2000
  starting_time:
    nanoseconds_since_epoch: 1000
  message_count: 3
  topics_with_message_count:
    - topic_metadata:
        name: /robot/joint_states
        type: sensor_msgs/msg/JointState
        serialization_format: cdr
        offered_qos_profiles: \"- history: 3\\n  depth: 0\\n\"
      message_count: 3
  compression_format: \"\"
  compression_mode: \"\"
";

    #[test]
    fn version_4_is_read() {
        let info = Information::parse(VERSION_4, Path::new("m.yaml")).unwrap();
        assert_eq!(info.version, Some(4));
        assert_eq!(info.storage_identifier, "sqlite3");
        assert_eq!(info.relative_file_paths, ["bag_0.db3"]);
        assert_eq!(info.start_nanos(), Some(1000));
        assert_eq!(info.duration_nanos(), Some(2000));
        let topic = &info.topics_with_message_count[0];
        assert_eq!(topic.topic_metadata.name, "/robot/joint_states");
        assert_eq!(topic.topic_metadata.type_name, "sensor_msgs/msg/JointState");
        assert_eq!(topic.message_count, Some(3));
    }

    #[test]
    fn later_fields_are_ignored() {
        let text = VERSION_4.replace("version: 4", "version: 9\n  ros_distro: jazzy\n  custom_data: {a: b}\n  files:\n    - path: bag_0.db3\n      message_count: 3\n      starting_time: {nanoseconds_since_epoch: 1000}");
        let text = text.replace(
            "offered_qos_profiles: \"- history: 3\\n  depth: 0\\n\"",
            "offered_qos_profiles:\n          - history: keep_last\n            depth: 1\n        type_description_hash: RIHS01_00",
        );
        let info = Information::parse(&text, Path::new("m.yaml")).unwrap();
        assert_eq!(info.version, Some(9));
        assert_eq!(info.files[0].path, "bag_0.db3");
        assert_eq!(info.topics_with_message_count.len(), 1);
    }

    #[test]
    fn bad_files_are_refused() {
        let not_cdr = VERSION_4.replace("serialization_format: cdr", "serialization_format: json");
        let e = Information::parse(&not_cdr, Path::new("m.yaml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("/robot/joint_states") && e.contains("not `cdr`"),
            "{e}"
        );

        let compressed = VERSION_4
            .replace("compression_mode: \"\"", "compression_mode: FILE")
            .replace("compression_format: \"\"", "compression_format: zstd");
        let e = Information::parse(&compressed, Path::new("m.yaml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("compressed") && e.contains("ros2 bag convert"),
            "{e}"
        );

        let e = Information::parse("other: 1\n", Path::new("m.yaml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("not rosbag2's metadata file"), "{e}");

        let e = Information::parse("rosbag2_bagfile_information: [", Path::new("m.yaml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a readable rosbag2 metadata file"), "{e}");
    }

    #[test]
    fn files_stay_inside_the_directory() {
        let dir = tempfile::tempdir().unwrap();
        let bag = dir.path().join("bag");
        std::fs::create_dir(&bag).unwrap();
        std::fs::write(bag.join("bag_0.db3"), b"x").unwrap();
        let m = bag.join(METADATA_FILE);
        assert_eq!(
            resolve(&bag, "bag_0.db3", &m).unwrap(),
            bag.join("bag_0.db3")
        );
        // Before version 4: the directory's name in front.
        assert_eq!(
            resolve(&bag, "bag/bag_0.db3", &m).unwrap(),
            bag.join("bag_0.db3")
        );
        for outside in ["../bag/bag_0.db3", "/etc/passwd", ""] {
            let e = resolve(&bag, outside, &m).unwrap_err().to_string();
            assert!(e.contains("not a plain name"), "{outside}: {e}");
        }
        let e = resolve(&bag, "bag_1.db3", &m).unwrap_err().to_string();
        assert!(e.contains("bag_1.db3") && e.contains("missing"), "{e}");
    }
}
