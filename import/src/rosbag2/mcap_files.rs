//! rosbag2's MCAP storage: topics from each file's summary section,
//! messages streamed by the recorder's [`SessionReader`].

use std::collections::HashMap;
use std::fs::File;
use std::io::Read;
use std::path::Path;

use selfsense_recorder::session::{SessionReader, read_summary};

use super::FoundTopic;
use crate::bag::Message;
use crate::error::{Error, Result};

/// The message encoding of rosbag2's ROS 2 channels.
const CDR: &str = "cdr";

/// The schema encoding whose data is a `.msg` definition.
const ROS2MSG: &str = "ros2msg";

/// What [`scan`] found in one file.
pub(super) struct McapScan {
    /// One entry per channel, by channel id.
    pub topics: Vec<FoundTopic>,
    /// The file's size.
    pub file_bytes: u64,
    /// First and last log time, from the summary's statistics.
    pub log_times: Option<(u64, u64)>,
}

/// Reads the channels and schemas of `path` from its summary section.
pub(super) fn scan(path: &Path) -> Result<McapScan> {
    let mut file = File::open(path).map_err(|e| Error::io("opening", path, e))?;
    let file_bytes = file
        .metadata()
        .map_err(|e| Error::io("reading the size of", path, e))?
        .len();
    let mut magic = [0u8; 8];
    let read = read_up_to(&mut file, &mut magic).map_err(|e| Error::io("reading", path, e))?;
    if magic[..read] != *mcap::MAGIC {
        let what = if magic.starts_with(b"SQLite f") {
            "is an SQLite file, not MCAP: a sqlite3 bag is read through its directory, \
             so give the directory holding it and its metadata.yaml"
        } else {
            "is not an MCAP file (it does not start with MCAP's magic bytes); \
             give a rosbag2 bag directory or a .mcap file that `ros2 bag record` wrote"
        };
        return Err(Error::input(path, what));
    }
    drop(file);
    let Some(summary) = read_summary(path)? else {
        return Err(Error::input(
            path,
            "has no readable summary section: the recording was not closed (a killed \
             recorder, a full disk) or the file is cut short or damaged; \
             `selfsense recover FILE -o FIXED` rebuilds it from everything undamaged \
             (put FIXED in its place, or import it alone)",
        ));
    };
    let mut channels: Vec<_> = summary.channels.values().collect();
    channels.sort_by_key(|c| c.id);
    let mut topics = Vec::with_capacity(channels.len());
    for channel in channels {
        if channel.message_encoding != CDR {
            return Err(Error::input(
                path,
                format!(
                    "topic {} has message encoding `{}`, not `{CDR}`; only ROS 2 (CDR) \
                     topics can be imported",
                    channel.topic, channel.message_encoding
                ),
            ));
        }
        let (type_name, definition) = match &channel.schema {
            Some(schema) => (
                schema.name.clone(),
                definition(path, &channel.topic, &schema.encoding, &schema.data),
            ),
            None => (String::new(), String::new()),
        };
        let messages = summary.stats.as_ref().map(|stats| {
            stats
                .channel_message_counts
                .get(&channel.id)
                .copied()
                .unwrap_or(0)
        });
        topics.push(FoundTopic {
            name: channel.topic.clone(),
            type_name,
            definition,
            messages,
        });
    }
    let log_times = summary
        .stats
        .as_ref()
        .filter(|stats| stats.message_count > 0)
        .map(|stats| (stats.message_start_time, stats.message_end_time));
    Ok(McapScan {
        topics,
        file_bytes,
        log_times,
    })
}

/// The definition a schema holds: its text when it is `ros2msg`, else
/// nothing (with a warning: the topic is still read, its definition is
/// what the importer knows of the type).
fn definition(path: &Path, topic: &str, encoding: &str, data: &[u8]) -> String {
    if encoding != ROS2MSG {
        if !data.is_empty() {
            tracing::warn!(
                "{}: topic {topic}'s schema is `{encoding}`, not `{ROS2MSG}`; its definition is left out",
                path.display()
            );
        }
        return String::new();
    }
    if let Ok(text) = std::str::from_utf8(data) {
        text.to_owned()
    } else {
        tracing::warn!(
            "{}: topic {topic}'s schema is not UTF-8 text; its definition is left out",
            path.display()
        );
        String::new()
    }
}

/// Fills as much of `buf` as the file has.
fn read_up_to(file: &mut File, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut filled = 0;
    while filled < buf.len() {
        match file.read(&mut buf[filled..]) {
            Ok(0) => break,
            Ok(n) => filled += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(filled)
}

/// Which messages of one file [`read`] hands out.
pub(super) struct Selection<'a> {
    /// The bag's topics by name.
    pub by_name: &'a HashMap<String, usize>,
    /// This file's channels' `(topic, schema name)`.
    pub channels: &'a [(String, String)],
    /// Indexed like the bag's topics.
    pub wanted: &'a [bool],
}

impl Selection<'_> {
    fn topic(&self, name: &str) -> Option<(usize, bool)> {
        let index = *self.by_name.get(name)?;
        Some((index, self.wanted.get(index).copied().unwrap_or(false)))
    }

    /// Schema names no wanted topic of this file has: their messages are
    /// passed over without a copy.
    fn skipped_schemas(&self) -> Vec<&str> {
        let mut wanted_by_schema: HashMap<&str, bool> = HashMap::new();
        for (topic, schema) in self.channels {
            let wanted = self.topic(topic).is_some_and(|(_, wanted)| wanted);
            *wanted_by_schema.entry(schema.as_str()).or_default() |= wanted;
        }
        wanted_by_schema
            .into_iter()
            .filter(|&(_, wanted)| !wanted)
            .map(|(schema, _)| schema)
            .collect()
    }
}

/// Streams the wanted messages of `path`; `bytes_read` runs from `base`
/// (the earlier files' bytes) to `end`.
pub(super) fn read(
    path: &Path,
    selection: &Selection<'_>,
    base: u64,
    end: u64,
    visit: &mut dyn FnMut(Message<'_>) -> Result<()>,
) -> Result<()> {
    let mut reader = SessionReader::open(path)?.skipping(&selection.skipped_schemas());
    while let Some(message) = reader.next() {
        let message = message?;
        let channel = &message.channel;
        let Some((topic, is_wanted)) = selection.topic(&channel.topic) else {
            return Err(Error::input(
                path,
                format!(
                    "holds messages on topic {}, which its summary section does not list; \
                     the file is damaged: `selfsense recover FILE -o FIXED` rebuilds it",
                    channel.topic
                ),
            ));
        };
        if channel.message_encoding != CDR {
            return Err(Error::input(
                path,
                format!(
                    "holds messages on topic {} with message encoding `{}`, not `{CDR}`; \
                     only ROS 2 (CDR) topics can be imported",
                    channel.topic, channel.message_encoding
                ),
            ));
        }
        if !is_wanted {
            continue;
        }
        visit(Message {
            topic,
            log_time_nanos: message.log_time_nanos,
            data: &message.payload,
            bytes_read: base.saturating_add(reader.bytes_read()).min(end),
        })?;
    }
    Ok(())
}
