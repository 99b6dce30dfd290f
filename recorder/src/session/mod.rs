//! The session format: rosbag2-compatible MCAP.
//!
//! * header profile `ros2`; one schema per type, encoding `ros2msg`, named
//!   like `sensor_msgs/msg/Image`, holding the definition with its
//!   dependencies concatenated as rosbag2 does;
//! * channels with message encoding `cdr`, payloads little-endian CDR;
//! * log time = receive time, publish time = the header stamp (nanoseconds);
//! * our own channels are ROS 2 messages too ([`SyncedSample`] on
//!   [`topics::SAMPLES`], [`GroundTruth`] on [`topics::GROUND_TRUTH`]), so
//!   stock ROS tools decode every channel;
//! * the [`SessionDescription`] is MCAP metadata `selfsense.session`, written
//!   first; the [`RecordingStatistics`] are metadata `selfsense.statistics`,
//!   written at the end;
//! * the [`samples::SampleTable`] (every synchronised sample's stamps, joint
//!   values and ground truth) is the attachment `selfsense/samples`, written
//!   at the end, so a reader can list the samples from the summary alone;
//! * [`SampleJoin`] joins each sample with the joint state, image, ground
//!   truth and camera model it names, from the table or by one streaming
//!   pass, by one rule (in [`SampleJoin`]'s documentation).
//!
//! [`SyncedSample`]: crate::ros2msg::SyncedSample
//! [`GroundTruth`]: crate::ros2msg::GroundTruth
//! [`topics::SAMPLES`]: crate::topics::SAMPLES
//! [`topics::GROUND_TRUTH`]: crate::topics::GROUND_TRUTH

mod chunk_crc;
mod description;
mod disk;
mod join;
mod overview;
mod pooled;
mod reader;
mod recover;
pub mod samples;
mod writer;

use std::collections::BTreeMap;

pub use chunk_crc::{ChunkCrcs, PARALLEL_HASH_BYTES};
pub use description::{SessionClass, SessionDescription, splitmix64, unix_nanos_now};
pub use disk::{DEFAULT_WINDOW_BYTES, StreamingFile};
pub use join::{
    JOIN_WINDOW_NANOS, JoinedSample, Piece, SampleJoin, Unmatched, UnmatchedSample,
    is_full_joint_state,
};
pub use overview::{
    ChannelOverview, FileFormat, SessionOverview, SkewOverview, skew_overview, utc_iso8601,
};
pub use pooled::PooledWriter;
pub use reader::{
    ChannelInfo, FileLayout, MAX_RECORD_BYTES, RawMessage, SessionReader, read_layout,
    read_summary, verify_chunk_data,
};
pub use recover::{RecoverReport, recover};
pub use writer::{
    Checksums, ChunkCompression, ForeignSchema, MessageRef, SessionWriter, WriterOptions,
};

/// Creates `path` for writing, refusing to replace an existing file.
pub(crate) fn create_new(
    path: &std::path::Path,
    action: &'static str,
) -> crate::Result<std::fs::File> {
    std::fs::File::options()
        .write(true)
        .create_new(true)
        .open(path)
        .map_err(|e| {
            if e.kind() == std::io::ErrorKind::AlreadyExists {
                crate::Error::InvalidArgument(format!(
                    "{} already exists; choose another output name or delete it first",
                    path.display()
                ))
            } else {
                crate::Error::io(action, path, e)
            }
        })
}

/// What the recorder counted per topic: received, dropped (queue full or
/// disk too slow), malformed (did not decode, skipped), lost (published but
/// never received: gaps in the publishers' DDS sequence numbers).
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct RecordingStatistics {
    /// Counts by topic.
    pub topics: BTreeMap<String, TopicCounts>,
}

/// Counts for one topic.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct TopicCounts {
    /// Messages that arrived.
    pub received: u64,
    /// Messages that arrived but were not written.
    pub dropped: u64,
    /// Messages that did not decode and were skipped.
    pub malformed: u64,
    /// Messages published but never received (DDS sequence gaps).
    pub lost: u64,
}

impl RecordingStatistics {
    /// Total dropped over all topics.
    #[must_use]
    pub fn total_dropped(&self) -> u64 {
        self.topics.values().map(|c| c.dropped).sum()
    }

    /// Total malformed over all topics.
    #[must_use]
    pub fn total_malformed(&self) -> u64 {
        self.topics.values().map(|c| c.malformed).sum()
    }

    /// Total lost upstream over all topics.
    #[must_use]
    pub fn total_lost(&self) -> u64 {
        self.topics.values().map(|c| c.lost).sum()
    }

    fn to_metadata(&self) -> BTreeMap<String, String> {
        let mut out = BTreeMap::new();
        for (topic, counts) in &self.topics {
            out.insert(format!("received:{topic}"), counts.received.to_string());
            out.insert(format!("dropped:{topic}"), counts.dropped.to_string());
            out.insert(format!("malformed:{topic}"), counts.malformed.to_string());
            out.insert(format!("lost:{topic}"), counts.lost.to_string());
        }
        out
    }

    fn from_metadata(map: &BTreeMap<String, String>) -> Self {
        let mut out = Self::default();
        for (key, value) in map {
            let Some((field, topic)) = key.split_once(':') else {
                continue;
            };
            let value = value.parse().unwrap_or(0);
            let counts = out.topics.entry(topic.to_owned()).or_default();
            match field {
                "received" => counts.received = value,
                "dropped" => counts.dropped = value,
                "malformed" => counts.malformed = value,
                "lost" => counts.lost = value,
                _ => {}
            }
        }
        out
    }
}
