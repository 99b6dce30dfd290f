//! What `selfsense info` shows: a one-pass scan of a session file, and
//! the first bytes that tell an MCAP file from the other recordings a user
//! may hand it ([`FileFormat`]).

use std::collections::BTreeMap;
use std::io::Read as _;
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
    /// Messages per second over the channel's own first-to-last log time,
    /// or 0 when there is no rate: fewer than two messages, or all at one
    /// time (JSON `null` then; [`Self::rate`] says it as an `Option`).
    #[serde(serialize_with = "rate_or_null")]
    pub rate_hz: f64,
    /// Whether the channel's schema carries a message definition: `false`
    /// for a type recorded from DDS that selfsense has no definition of
    /// (discovery names a type but does not describe it); `None` when the
    /// file has no summary to say (not finished).
    pub has_definition: Option<bool>,
}

impl ChannelOverview {
    /// [`Self::rate_hz`], `None` when the channel has no rate.
    #[must_use]
    pub fn rate(&self) -> Option<f64> {
        (self.rate_hz > 0.0).then_some(self.rate_hz)
    }
}

/// A rate of 0 (none) as `null`.
#[expect(
    clippy::trivially_copy_pass_by_ref,
    reason = "serde's serialize_with passes the field by reference"
)]
fn rate_or_null<S: serde::Serializer>(rate_hz: &f64, s: S) -> std::result::Result<S::Ok, S::Error> {
    if *rate_hz > 0.0 {
        s.serialize_f64(*rate_hz)
    } else {
        s.serialize_none()
    }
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
    /// The earliest message log time (receive time), nanoseconds since the
    /// Unix epoch; `None` for a file without messages.
    pub start_time_nanos: Option<u64>,
    /// The latest message log time, nanoseconds since the Unix epoch.
    pub end_time_nanos: Option<u64>,
    /// [`Self::start_time_nanos`] as UTC in ISO 8601 ([`utc_iso8601`]).
    pub start_time: Option<String>,
    /// [`Self::end_time_nanos`] as UTC in ISO 8601.
    pub end_time: Option<String>,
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
    /// Scans `path` once, streaming. A file that is not MCAP (a ROS 1 bag,
    /// a rosbag2 sqlite3 file, anything else) is refused by its first bytes
    /// with what reads it instead ([`FileFormat::refusal`]).
    pub fn scan(path: &Path) -> Result<Self> {
        let file_bytes = std::fs::metadata(path)
            .map_err(|e| Error::io("opening the session file", path, e))?
            .len();
        if let Some(why) = FileFormat::sniff(path)?.refusal() {
            return Err(Error::InvalidArgument(format!(
                "cannot show this file: {why}: {}",
                path.display()
            )));
        }
        let layout = read_layout(path)?;
        let definitions = schema_definitions(path);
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
                let span_nanos = scan.last_log - scan.first_log.unwrap_or(scan.last_log);
                ChannelOverview {
                    has_definition: definitions
                        .as_ref()
                        .map(|d| d.get(&topic).copied().unwrap_or(false)),
                    rate_hz: rate_hz(scan.count, span_nanos).unwrap_or(0.0),
                    topic,
                    schema_name: scan.schema_name,
                    count: scan.count,
                    payload_bytes: scan.payload_bytes,
                }
            })
            .collect();
        let (start, end) = if message_count > 0 {
            (Some(first), Some(last))
        } else {
            (None, None)
        };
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
            start_time_nanos: start,
            end_time_nanos: end,
            start_time: start.map(utc_iso8601),
            end_time: end.map(utc_iso8601),
            message_count,
            channels,
            sample_count: skews.len() as u64,
            skew: skew_overview(&skews),
            statistics: reader.statistics().cloned(),
            damaged,
        })
    }
}

/// Messages per second of `count` messages whose log times span
/// `span_nanos`: `None` unless there are two or more over a positive span
/// (one message, or messages that all share one time, have no rate).
fn rate_hz(count: u64, span_nanos: u64) -> Option<f64> {
    (count >= 2 && span_nanos > 0).then(|| (count - 1) as f64 / (span_nanos as f64 / 1e9))
}

/// Whether each topic's schema has a definition, from the summary (`None`
/// when the file has none, or it does not read).
fn schema_definitions(path: &Path) -> Option<BTreeMap<String, bool>> {
    let summary = crate::session::read_summary(path).ok().flatten()?;
    Some(
        summary
            .channels
            .values()
            .map(|c| {
                let defined = c
                    .schema
                    .as_ref()
                    .is_some_and(|s| !s.encoding.is_empty() && !s.data.trim_ascii().is_empty());
                (c.topic.clone(), defined)
            })
            .collect(),
    )
}

/// What a file is, by its first bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum FileFormat {
    /// MCAP (a session, a rosbag2 `.mcap`, any other MCAP file).
    Mcap,
    /// A ROS 1 bag (`#ROSBAG V2.0`, or an older version).
    Ros1Bag,
    /// An `SQLite` 3 database: rosbag2's `sqlite3` storage (`.db3`).
    Sqlite3,
    /// Anything else (empty, truncated before its magic, another format).
    Other,
}

/// MCAP's magic, at the start (and the end) of every MCAP file.
const MCAP_MAGIC: &[u8] = mcap::MAGIC;
/// The start of every ROS 1 bag's version line (`#ROSBAG V2.0\n`).
const ROS1_MAGIC: &[u8] = b"#ROSBAG V";
/// The start of every `SQLite` 3 database.
const SQLITE3_MAGIC: &[u8] = b"SQLite format 3\0";

impl FileFormat {
    /// The format of a file starting with `head`.
    #[must_use]
    pub fn of_bytes(head: &[u8]) -> Self {
        if head.starts_with(MCAP_MAGIC) {
            Self::Mcap
        } else if head.starts_with(ROS1_MAGIC) {
            Self::Ros1Bag
        } else if head.starts_with(SQLITE3_MAGIC) {
            Self::Sqlite3
        } else {
            Self::Other
        }
    }

    /// The format of the file at `path`, from its first bytes.
    pub fn sniff(path: &Path) -> Result<Self> {
        let file = std::fs::File::open(path).map_err(|e| Error::io("opening the file", path, e))?;
        let mut head = Vec::with_capacity(16);
        file.take(16)
            .read_to_end(&mut head)
            .map_err(|e| Error::io("reading the file", path, e))?;
        Ok(Self::of_bytes(&head))
    }

    /// Why a file of this format is not read as MCAP and what reads it
    /// instead; `None` for MCAP.
    #[must_use]
    pub fn refusal(self) -> Option<&'static str> {
        match self {
            Self::Mcap => None,
            Self::Ros1Bag => Some(
                "it is a ROS 1 bag (it starts with `#ROSBAG V`), not an MCAP file; \
                 `selfsense import FILE --scene SCENE --class CLASS` makes a session of it",
            ),
            Self::Sqlite3 => Some(
                "it is a rosbag2 sqlite3 bag (`.db3`), not an MCAP file; sqlite3 bags are read \
                 by `selfsense import BAG_DIR --scene SCENE --class CLASS`, which makes a session of it",
            ),
            Self::Other => Some(
                "it is not an MCAP file (it does not start with MCAP's magic bytes, so \
                 `selfsense recover` cannot rebuild it either): give a session or a rosbag2 \
                 `.mcap` file",
            ),
        }
    }
}

/// `unix_nanos` as UTC in ISO 8601 with nanoseconds,
/// e.g. `2023-11-14T22:13:20.001000000Z`.
#[must_use]
pub fn utc_iso8601(unix_nanos: u64) -> String {
    let secs = unix_nanos / 1_000_000_000;
    let nanos = unix_nanos % 1_000_000_000;
    let (year, month, day) = civil_from_days(secs / 86_400);
    let in_day = secs % 86_400;
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}.{nanos:09}Z",
        in_day / 3600,
        in_day % 3600 / 60,
        in_day % 60
    )
}

/// Year, month and day of the proleptic Gregorian calendar `days` after
/// 1970-01-01, counted in 400-year eras of 146 097 days that start on
/// 1 March (so the leap day ends each era's year).
fn civil_from_days(days: u64) -> (u64, u64, u64) {
    // 0000-03-01 is 719 468 days before 1970-01-01.
    let since_0000_03_01 = days + 719_468;
    let era = since_0000_03_01 / 146_097;
    let day_of_era = since_0000_03_01 % 146_097;
    let year_of_era =
        (day_of_era - day_of_era / 1460 + day_of_era / 36_524 - day_of_era / 146_096) / 365;
    let day_of_year = day_of_era - (365 * year_of_era + year_of_era / 4 - year_of_era / 100);
    // Months from March, each five-month run 153 days long.
    let month_from_march = (5 * day_of_year + 2) / 153;
    let day = day_of_year - (153 * month_from_march + 2) / 5 + 1;
    let month = if month_from_march < 10 {
        month_from_march + 3
    } else {
        month_from_march - 9
    };
    let year = era * 400 + year_of_era + u64::from(month <= 2);
    (year, month, day)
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

    #[test]
    fn rates_need_two_messages_over_a_positive_span() {
        assert_eq!(rate_hz(0, 0), None);
        assert_eq!(rate_hz(1, 0), None);
        assert_eq!(rate_hz(50, 0), None, "all at one time: no rate");
        assert_eq!(rate_hz(11, 1_000_000_000), Some(10.0));
    }

    #[test]
    fn utc_times_are_iso_8601() {
        assert_eq!(utc_iso8601(0), "1970-01-01T00:00:00.000000000Z");
        assert_eq!(
            utc_iso8601(1_700_000_000_001_000_000),
            "2023-11-14T22:13:20.001000000Z"
        );
        // A leap day, the day after, and the end of a century year that is not leap.
        assert_eq!(
            utc_iso8601(951_782_400_000_000_000),
            "2000-02-29T00:00:00.000000000Z"
        );
        assert_eq!(
            utc_iso8601(951_868_800_000_000_000),
            "2000-03-01T00:00:00.000000000Z"
        );
        assert_eq!(
            utc_iso8601(4_107_542_399_999_999_999),
            "2100-02-28T23:59:59.999999999Z"
        );
        assert_eq!(
            utc_iso8601(4_107_542_400_000_000_000),
            "2100-03-01T00:00:00.000000000Z"
        );
        assert_eq!(utc_iso8601(u64::MAX), "2554-07-21T23:34:33.709551615Z");
    }

    #[test]
    fn formats_are_told_by_their_first_bytes() {
        assert_eq!(FileFormat::of_bytes(b"\x89MCAP0\r\n"), FileFormat::Mcap);
        assert_eq!(
            FileFormat::of_bytes(b"#ROSBAG V2.0\nE"),
            FileFormat::Ros1Bag
        );
        assert_eq!(
            FileFormat::of_bytes(b"SQLite format 3\0"),
            FileFormat::Sqlite3
        );
        assert_eq!(FileFormat::of_bytes(b""), FileFormat::Other);
        assert_eq!(FileFormat::of_bytes(b"\x89MCA"), FileFormat::Other);
        assert!(FileFormat::Mcap.refusal().is_none());
        assert!(
            FileFormat::Ros1Bag
                .refusal()
                .unwrap()
                .contains("selfsense import")
        );
    }
}
