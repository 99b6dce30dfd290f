//! What `selfsense info` shows: a one-pass scan of a session file.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

use crate::error::{Error, Result};
use crate::ros2msg::SyncedSample;
use crate::session::{
    FileLayout, RecordingStatistics, SessionDescription, SessionReader, read_layout,
};

/// Per-channel figures.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ChannelOverview {
    /// Topic.
    pub topic: String,
    /// Schema name.
    pub schema_name: String,
    /// Messages.
    pub count: u64,
    /// Payload bytes.
    pub payload_bytes: u64,
    /// Messages per second over the channel's own first-to-last log time.
    pub rate_hz: f64,
}

/// Skew of the synchronised samples (joint stamp minus image stamp), absolute, in nanoseconds.
#[derive(Debug, Clone, Serialize, PartialEq, Eq, Default)]
pub struct SkewOverview {
    /// Median.
    pub p50_nanos: u64,
    /// 99th percentile.
    pub p99_nanos: u64,
    /// Largest.
    pub max_nanos: u64,
}

/// Everything `selfsense info` reports about one file.
#[derive(Debug, Clone, Serialize)]
pub struct SessionOverview {
    /// File size in bytes.
    pub file_bytes: u64,
    /// Whether the file has its summary (it was closed properly).
    pub finished: bool,
    /// Chunk layout, when finished.
    pub layout: Option<FileLayout>,
    /// The session description.
    pub description: Option<SessionDescription>,
    /// First to last log time over all messages, seconds.
    pub duration_secs: f64,
    /// Messages in the file.
    pub message_count: u64,
    /// Channels, sorted by topic.
    pub channels: Vec<ChannelOverview>,
    /// Synchronised samples.
    pub sample_count: u64,
    /// Their skew, when there are any.
    pub skew: Option<SkewOverview>,
    /// What the recorder counted (drops, malformed), when it wrote them.
    pub statistics: Option<RecordingStatistics>,
    /// Why reading stopped before the end, for a damaged file (the figures
    /// above cover what came before).
    pub damaged: Option<String>,
}

#[derive(Default)]
struct ChannelScan {
    schema_name: String,
    count: u64,
    payload_bytes: u64,
    first_log: Option<u64>,
    last_log: u64,
}

impl SessionOverview {
    /// Scans `path` once, streaming.
    pub fn scan(path: &Path) -> Result<Self> {
        let file_bytes = std::fs::metadata(path)
            .map_err(|e| Error::io("opening the session file", path, e))?
            .len();
        let layout = read_layout(path)?;
        let mut reader = SessionReader::open(path)?;
        let mut channels: BTreeMap<String, ChannelScan> = BTreeMap::new();
        let mut skews = Vec::new();
        let (mut first, mut last) = (u64::MAX, 0);
        let mut message_count = 0;
        let mut damaged = None;
        for message in reader.by_ref() {
            let message = match message {
                Ok(m) => m,
                Err(e) => {
                    // The whole chain: the cause is often in the source.
                    let mut why = e.to_string();
                    let mut source = std::error::Error::source(&e);
                    while let Some(cause) = source {
                        why = format!("{why}: {cause}");
                        source = cause.source();
                    }
                    damaged = Some(why);
                    break;
                }
            };
            message_count += 1;
            first = first.min(message.log_time_nanos);
            last = last.max(message.log_time_nanos);
            let scan = channels.entry(message.channel.topic.clone()).or_default();
            if scan.first_log.is_none() {
                scan.schema_name.clone_from(&message.channel.schema_name);
                scan.first_log = Some(message.log_time_nanos);
            }
            scan.count += 1;
            scan.payload_bytes += message.payload.len() as u64;
            scan.last_log = scan.last_log.max(message.log_time_nanos);
            if message.is::<SyncedSample>() {
                skews.push(message.decode::<SyncedSample>()?.skew_nanos.unsigned_abs());
            }
        }
        let channels = channels
            .into_iter()
            .map(|(topic, scan)| {
                let span_secs =
                    (scan.last_log - scan.first_log.unwrap_or(scan.last_log)) as f64 / 1e9;
                ChannelOverview {
                    topic,
                    schema_name: scan.schema_name,
                    count: scan.count,
                    payload_bytes: scan.payload_bytes,
                    rate_hz: if span_secs > 0.0 {
                        (scan.count - 1) as f64 / span_secs
                    } else {
                        0.0
                    },
                }
            })
            .collect();
        Ok(Self {
            file_bytes,
            finished: layout.is_some(),
            layout,
            description: reader.description().cloned(),
            duration_secs: if message_count > 0 {
                (last - first) as f64 / 1e9
            } else {
                0.0
            },
            message_count,
            channels,
            sample_count: skews.len() as u64,
            skew: skew_overview(&skews),
            statistics: reader.statistics().cloned(),
            damaged,
        })
    }
}

/// Percentiles of absolute skews ([`selfsense_body::stats::percentile`], nearest-rank).
#[must_use]
pub fn skew_overview(skews: &[u64]) -> Option<SkewOverview> {
    use selfsense_body::stats::percentile;
    Some(SkewOverview {
        p50_nanos: percentile(skews, 0.50)?,
        p99_nanos: percentile(skews, 0.99)?,
        max_nanos: percentile(skews, 1.0)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_nearest_rank() {
        let v: Vec<u64> = (1..=100).rev().collect();
        let s = skew_overview(&v).unwrap();
        assert_eq!((s.p50_nanos, s.p99_nanos, s.max_nanos), (50, 99, 100));
        assert_eq!(skew_overview(&[]), None);
    }
}
