//! [`Ros1Bag`]: a ROS 1 bag opened through the `rosbag` crate, after its
//! framing has been checked here.

use std::collections::HashMap;
use std::fs::File;
use std::path::{Path, PathBuf};

use rosbag::{ChunkRecord, IndexRecord, MessageRecord, RosBag};

use super::definition::normalise_type_name;
use super::file::{self, BagHeader, REINDEX_ADVICE};
use crate::bag::{Bag, Message, Serialization, Topic};
use crate::error::{Error, Result};

/// One connection of the bag, as its index lists it.
#[derive(Debug, Clone)]
struct Connection {
    topic: usize,
}

/// A chunk, as the index's chunk-info record lists it.
#[derive(Debug, Clone)]
struct ChunkEntry {
    pos: u64,
    /// `(connection id, messages)` in this chunk.
    counts: Vec<(u32, u32)>,
}

/// A ROS 1 bag (format 2.0; chunks uncompressed, bz2 or lz4) opened for import.
///
/// Its topics merge every connection that publishes on one topic (a topic
/// with two publishers has two connections); their type must agree.
/// Message counts come from the index. [`Bag::read`] walks the chunks in
/// file order. The file is memory-mapped while open: it must not be
/// changed or cut short meanwhile.
pub struct Ros1Bag {
    path: PathBuf,
    bag: RosBag,
    header: BagHeader,
    file: File,
    topics: Vec<Topic>,
    latched: Vec<bool>,
    connections: HashMap<u32, Connection>,
    chunks: Vec<ChunkEntry>,
}

impl std::fmt::Debug for Ros1Bag {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ros1Bag")
            .field("path", &self.path)
            .field("topics", &self.topics)
            .field("chunks", &self.chunks.len())
            .finish_non_exhaustive()
    }
}

/// `pkg/msg/Type` for ROS 1's `pkg/Type`.
fn ros2_type_name(ros1_type: &str) -> Option<String> {
    let normalised = normalise_type_name(ros1_type).ok()?;
    let (package, name) = normalised.split_once('/')?;
    Some(format!("{package}/msg/{name}"))
}

fn damaged_index(path: &Path, what: impl std::fmt::Display) -> Error {
    Error::input(
        path,
        format!("the bag's index is damaged ({what}); {REINDEX_ADVICE}"),
    )
}

impl Ros1Bag {
    /// Opens the ROS 1 bag at `path` and reads its index.
    ///
    /// A bag that was not closed (a recording cut off) or was cut short is
    /// refused, with the advice to repair it with `rosbag reindex`.
    pub fn open(path: &Path) -> Result<Self> {
        let file = File::open(path).map_err(|e| Error::io("opening", path, e))?;
        let metadata = file
            .metadata()
            .map_err(|e| Error::io("reading the size of", path, e))?;
        if !metadata.is_file() {
            return Err(Error::input(
                path,
                "not a ROS 1 bag: it is not a regular file (name the .bag file itself)",
            ));
        }
        let file_len = metadata.len();
        let header = file::read_bag_header(&file, file_len).map_err(|e| Error::input(path, e))?;
        let bag = RosBag::new(path).map_err(|e| Error::io("mapping", path, e))?;

        let mut topics: Vec<Topic> = Vec::new();
        let mut latched = Vec::new();
        let mut md5sums: Vec<[u8; 16]> = Vec::new();
        let mut by_name: HashMap<String, usize> = HashMap::new();
        let mut connections = HashMap::new();
        let mut chunks = Vec::new();
        let mut raw_connections = Vec::new();
        for record in bag.index_records() {
            match record.map_err(|e| damaged_index(path, e))? {
                IndexRecord::Connection(c) => raw_connections.push(c),
                IndexRecord::ChunkInfo(info) => chunks.push(ChunkEntry {
                    pos: info.chunk_pos,
                    counts: info.entries().map(|e| (e.conn_id, e.count)).collect(),
                }),
                // Only the chunk section holds index data; tolerate it here.
                IndexRecord::IndexData(_) => {}
            }
        }
        raw_connections.sort_by_key(|c| c.id);
        for c in &raw_connections {
            let topic_name = c.storage_topic;
            let type_name = ros2_type_name(c.tp).ok_or_else(|| {
                Error::input(
                    path,
                    format!(
                        "topic {topic_name} has type `{}`, which is not a ROS message type name",
                        c.tp
                    ),
                )
            })?;
            let topic = if let Some(&i) = by_name.get(topic_name) {
                if topics[i].type_name != type_name {
                    return Err(Error::input(
                        path,
                        format!(
                            "topic {topic_name} is published with two types, {} and {type_name}; a topic needs one type: leave one out with ROS 1's `rosbag filter`",
                            topics[i].type_name
                        ),
                    ));
                }
                if md5sums[i] != c.md5sum {
                    return Err(Error::input(
                        path,
                        format!(
                            "the publishers of topic {topic_name} disagree on the definition of {type_name} (their md5sums differ); leave one out with ROS 1's `rosbag filter`"
                        ),
                    ));
                }
                latched[i] |= c.latching;
                i
            } else {
                let i = topics.len();
                topics.push(Topic {
                    name: topic_name.to_owned(),
                    type_name,
                    serialization: Serialization::Ros1,
                    definition: c.message_definition.to_owned(),
                    messages: Some(0),
                });
                latched.push(c.latching);
                md5sums.push(c.md5sum);
                by_name.insert(topic_name.to_owned(), i);
                i
            };
            if connections.insert(c.id, Connection { topic }).is_some() {
                return Err(damaged_index(
                    path,
                    format!("connection {} is listed twice", c.id),
                ));
            }
        }
        drop(raw_connections);
        if connections.len() != header.conn_count as usize
            || chunks.len() != header.chunk_count as usize
        {
            return Err(damaged_index(
                path,
                format!(
                    "it lists {} connections and {} chunks, the bag header {} and {}",
                    connections.len(),
                    chunks.len(),
                    header.conn_count,
                    header.chunk_count
                ),
            ));
        }
        for chunk in &chunks {
            for &(conn, count) in &chunk.counts {
                let c = connections.get(&conn).ok_or_else(|| {
                    damaged_index(
                        path,
                        format!(
                            "a chunk counts messages of connection {conn}, which it does not list"
                        ),
                    )
                })?;
                let messages = topics[c.topic].messages.get_or_insert(0);
                *messages = messages.saturating_add(u64::from(count));
            }
        }
        chunks.sort_by_key(|c| c.pos);
        if chunks.windows(2).any(|w| w[0].pos == w[1].pos) {
            return Err(damaged_index(path, "two chunks at one offset"));
        }
        Ok(Self {
            path: path.to_owned(),
            bag,
            header,
            file,
            topics,
            latched,
            connections,
            chunks,
        })
    }

    /// Whether any publisher of topic `topic` (indexed like [`Bag::topics`])
    /// was latched (ROS 1's counterpart of ROS 2's transient-local durability,
    /// as `/tf_static` is published).
    #[must_use]
    pub fn latched(&self, topic: usize) -> bool {
        self.latched.get(topic).copied().unwrap_or(false)
    }
}

impl Bag for Ros1Bag {
    fn format(&self) -> &'static str {
        "ROS 1 bag"
    }

    fn path(&self) -> &Path {
        &self.path
    }

    fn topics(&self) -> &[Topic] {
        &self.topics
    }

    /// The chunk section's end: what [`Bag::read`] goes through.
    fn total_bytes(&self) -> u64 {
        self.header.index_pos
    }

    fn read(
        &mut self,
        wanted: &[bool],
        visit: &mut dyn FnMut(Message<'_>) -> Result<()>,
    ) -> Result<()> {
        let path = self.path.as_path();
        let is_wanted = |conn: u32| {
            self.connections
                .get(&conn)
                .is_some_and(|c| wanted.get(c.topic).copied().unwrap_or(false))
        };
        let mut records = self.bag.chunk_records();
        let mut previous_end = self.header.data_start;
        for chunk in &self.chunks {
            let frame = file::chunk_frame(&self.file, chunk.pos, &self.header)
                .map_err(|e| Error::input(path, format!("{e}; {REINDEX_ADVICE}")))?;
            if chunk.pos < previous_end {
                return Err(damaged_index(
                    path,
                    format!("the chunk at offset {} overlaps the one before", chunk.pos),
                ));
            }
            previous_end = frame.end;
            if !chunk.counts.iter().any(|&(conn, _)| is_wanted(conn)) {
                continue;
            }
            let damaged = |e: &dyn std::fmt::Display| {
                Error::input(
                    path,
                    format!(
                        "the chunk at offset {} is damaged ({e}); {REINDEX_ADVICE}",
                        chunk.pos
                    ),
                )
            };
            records.seek(chunk.pos).map_err(|e| damaged(&e))?;
            let data = match records.next() {
                Some(Ok(ChunkRecord::Chunk(data))) => data,
                Some(Ok(ChunkRecord::IndexData(_))) => {
                    return Err(damaged(
                        &"an index-data record where the index says a chunk is",
                    ));
                }
                Some(Err(e)) => return Err(damaged(&e)),
                None => return Err(damaged(&"nothing there")),
            };
            let in_chunk: u64 = chunk.counts.iter().map(|&(_, n)| u64::from(n)).sum();
            let chunk_bytes = frame.end - chunk.pos;
            let mut seen = 0u64;
            for record in data.messages() {
                let message = match record.map_err(|e| damaged(&e))? {
                    MessageRecord::MessageData(m) => m,
                    MessageRecord::Connection(_) => continue,
                };
                seen += 1;
                let Some(connection) = self.connections.get(&message.conn_id) else {
                    return Err(damaged(&format!(
                        "a message on connection {}, which the index does not list",
                        message.conn_id
                    )));
                };
                if !wanted.get(connection.topic).copied().unwrap_or(false) {
                    continue;
                }
                let within = chunk_bytes
                    .saturating_mul(seen.min(in_chunk))
                    .checked_div(in_chunk)
                    .unwrap_or(chunk_bytes);
                visit(Message {
                    topic: connection.topic,
                    log_time_nanos: message.time,
                    data: message.data,
                    bytes_read: chunk.pos + within,
                })?;
            }
        }
        Ok(())
    }
}
