//! Live counters shared by the source and writer threads.

use std::collections::{BTreeMap, VecDeque};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use crate::session::{RecordingStatistics, SkewOverview, TopicCounts, skew_overview};

/// Counts for one topic.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TopicStatus {
    /// Arrived.
    pub received: u64,
    /// Written to the file.
    pub written: u64,
    /// Not written: queue full or writer gone.
    pub dropped: u64,
    /// Did not decode or failed validation; skipped.
    pub malformed: u64,
    /// Never arrived: gaps in the publishers' DDS sequence numbers (lost in
    /// the network stack or overwritten in a history before it was read).
    pub lost: u64,
    /// Discarded while paused.
    pub paused: u64,
    /// Bytes received.
    pub bytes: u64,
}

/// A consistent view of the recording for the status line and the summary.
#[derive(Debug, Clone, Default)]
pub struct StatusSnapshot {
    /// Seconds since the recording started.
    pub elapsed_secs: f64,
    /// Per topic.
    pub topics: BTreeMap<String, TopicStatus>,
    /// Synchronised samples written.
    pub samples: u64,
    /// Images without a joint state in the interval.
    pub unpaired: u64,
    /// Skew of the recent samples.
    pub skew: Option<SkewOverview>,
    /// Bytes of the current file.
    pub file_bytes: u64,
    /// Bytes written over all files.
    pub written_bytes: u64,
    /// Files started.
    pub files: usize,
    /// Whether paused.
    pub paused: bool,
    /// Payload bytes waiting for the writer.
    pub queued_bytes: u64,
}

impl StatusSnapshot {
    /// Total dropped over all topics.
    #[must_use]
    pub fn dropped(&self) -> u64 {
        self.topics.values().map(|t| t.dropped).sum()
    }

    /// Total malformed over all topics.
    #[must_use]
    pub fn malformed(&self) -> u64 {
        self.topics.values().map(|t| t.malformed).sum()
    }

    /// Total lost upstream over all topics.
    #[must_use]
    pub fn lost(&self) -> u64 {
        self.topics.values().map(|t| t.lost).sum()
    }

    /// The counts stored in the file.
    #[must_use]
    pub fn statistics(&self) -> RecordingStatistics {
        RecordingStatistics {
            topics: self
                .topics
                .iter()
                .map(|(topic, t)| {
                    (
                        topic.clone(),
                        TopicCounts {
                            received: t.received,
                            dropped: t.dropped,
                            malformed: t.malformed,
                            lost: t.lost,
                        },
                    )
                })
                .collect(),
        }
    }
}

struct Inner {
    topics: BTreeMap<String, TopicStatus>,
    recent_skews: VecDeque<u64>,
    samples: u64,
    unpaired: u64,
    file_bytes: u64,
    written_bytes: u64,
    files: usize,
}

/// Counters behind a mutex: a few hundred updates a second, never contended for long.
pub struct LiveStats {
    started: Instant,
    inner: Mutex<Inner>,
    /// Payload bytes waiting in the queue for the writer.
    queued_bytes: AtomicU64,
}

impl Default for LiveStats {
    fn default() -> Self {
        Self {
            started: Instant::now(),
            inner: Mutex::new(Inner {
                topics: BTreeMap::new(),
                recent_skews: VecDeque::new(),
                samples: 0,
                unpaired: 0,
                file_bytes: 0,
                written_bytes: 0,
                files: 0,
            }),
            queued_bytes: AtomicU64::new(0),
        }
    }
}

/// Skews kept for the live percentiles.
const RECENT_SKEWS: usize = 2000;

impl LiveStats {
    /// Takes `bytes` of the queue's budget; false (nothing taken) when they
    /// would go over `budget`.
    pub(crate) fn reserve_queue(&self, bytes: u64, budget: u64) -> bool {
        self.queued_bytes
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |queued| {
                (queued.saturating_add(bytes) <= budget).then(|| queued + bytes)
            })
            .is_ok()
    }

    /// Gives back what [`Self::reserve_queue`] took (the writer took the message).
    pub(crate) fn release_queue(&self, bytes: u64) {
        let _ = self
            .queued_bytes
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |queued| {
                Some(queued.saturating_sub(bytes))
            });
    }

    fn with<T>(&self, f: impl FnOnce(&mut Inner) -> T) -> T {
        let mut guard = self
            .inner
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        f(&mut guard)
    }

    fn topic<T>(&self, topic: &str, f: impl FnOnce(&mut TopicStatus) -> T) -> T {
        self.with(|inner| {
            if !inner.topics.contains_key(topic) {
                inner
                    .topics
                    .insert(topic.to_owned(), TopicStatus::default());
            }
            f(inner.topics.get_mut(topic).expect("inserted above"))
        })
    }

    pub(crate) fn received(&self, topic: &str, bytes: u64) {
        self.topic(topic, |t| {
            t.received += 1;
            t.bytes += bytes;
        });
    }

    pub(crate) fn dropped(&self, topic: &str) {
        self.topic(topic, |t| t.dropped += 1);
    }

    pub(crate) fn malformed(&self, topic: &str) {
        self.topic(topic, |t| t.malformed += 1);
    }

    pub(crate) fn lost(&self, topic: &str, messages: u64) {
        self.topic(topic, |t| t.lost += messages);
    }

    pub(crate) fn paused(&self, topic: &str) {
        self.topic(topic, |t| t.paused += 1);
    }

    pub(crate) fn written(&self, topic: &str) {
        self.topic(topic, |t| t.written += 1);
    }

    pub(crate) fn sample(&self, skew_nanos: i64) {
        self.with(|inner| {
            inner.samples += 1;
            inner.recent_skews.push_back(skew_nanos.unsigned_abs());
            if inner.recent_skews.len() > RECENT_SKEWS {
                inner.recent_skews.pop_front();
            }
        });
    }

    pub(crate) fn file(&self, file_bytes: u64, written_bytes: u64, files: usize, unpaired: u64) {
        self.with(|inner| {
            inner.file_bytes = file_bytes;
            inner.written_bytes = written_bytes;
            inner.files = files;
            inner.unpaired = unpaired;
        });
    }

    /// Samples written so far.
    #[must_use]
    pub fn samples(&self) -> u64 {
        self.with(|inner| inner.samples)
    }

    /// A copy of every counter.
    #[must_use]
    pub fn snapshot(&self, paused: bool) -> StatusSnapshot {
        let elapsed_secs = self.started.elapsed().as_secs_f64();
        self.with(|inner| StatusSnapshot {
            elapsed_secs,
            topics: inner.topics.clone(),
            samples: inner.samples,
            unpaired: inner.unpaired,
            skew: skew_overview(inner.recent_skews.make_contiguous()),
            file_bytes: inner.file_bytes,
            written_bytes: inner.written_bytes,
            files: inner.files,
            paused,
            queued_bytes: self.queued_bytes.load(Ordering::Acquire),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_queue_budget_refuses_what_would_go_over_and_takes_it_back() {
        let stats = LiveStats::default();
        assert!(stats.reserve_queue(600, 1000));
        assert!(!stats.reserve_queue(600, 1000), "600 + 600 is over 1000");
        assert_eq!(
            stats.snapshot(false).queued_bytes,
            600,
            "a refusal takes nothing"
        );
        assert!(stats.reserve_queue(400, 1000));
        stats.release_queue(600);
        assert!(stats.reserve_queue(600, 1000));
        stats.release_queue(5000);
        assert_eq!(stats.snapshot(false).queued_bytes, 0, "never below empty");
    }
}
