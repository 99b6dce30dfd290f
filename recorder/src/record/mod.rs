//! The recorder: messages from a source (ROS 2 or the in-process simulator)
//! go through one bounded queue to one named writer thread, which writes
//! every message as received, pairs images with joint states, flushes a
//! chunk at least every second, splits files, watches free disk space and
//! counts what it could not write.
//!
//! ```text
//! source thread ──Feeder::offer (try_send; full → dropped)──► [bounded queue] ──► session-writer thread
//!                                                                                  ├─ SessionWriter (MCAP)
//!                                                                                  ├─ ApproximateSync → /selfsense/samples
//!                                                                                  └─ LiveStats (shown live, stored at the end)
//! ```

pub mod dds;
pub mod sim;
mod stats;
pub mod sync;
mod writer;

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_channel::{Sender, TrySendError};

use crate::error::{Error, Result};
use crate::ros2msg::{CameraInfo, CompressedImage, EncodedImage, GroundTruth, Image, JointState};
use crate::session::{ForeignSchema, SessionDescription, WriterOptions};
use crate::topics;

pub use stats::{LiveStats, StatusSnapshot, TopicStatus};
pub use writer::free_bytes;

/// A message on its way to the writer.
#[derive(Debug, Clone)]
#[expect(
    clippy::large_enum_variant,
    reason = "messages are moved once into the queue; boxing would add an allocation per message"
)]
pub enum Payload {
    /// `sensor_msgs/Image`.
    Image(Image),
    /// `sensor_msgs/Image` as received over DDS, already in its CDR form.
    EncodedImage(EncodedImage),
    /// `sensor_msgs/CompressedImage`.
    CompressedImage(CompressedImage),
    /// `sensor_msgs/CameraInfo`.
    CameraInfo(CameraInfo),
    /// `sensor_msgs/JointState`.
    JointState(JointState),
    /// `selfsense_msgs/GroundTruth`.
    GroundTruth(GroundTruth),
    /// A message of a type selfsense stores as it came (extra topics,
    /// `/tf`, `/robot_description`): its CDR payload and schema.
    Foreign(ForeignMessage),
}

/// A CDR payload of a type selfsense does not decode (see [`Payload::Foreign`]).
#[derive(Debug, Clone)]
pub struct ForeignMessage {
    /// Its type's schema, shared by every message of the topic.
    pub schema: Arc<ForeignSchema>,
    /// Full CDR payload, encapsulation header included.
    pub cdr: Vec<u8>,
    /// Header stamp, or the receive time for a type without one (MCAP's publish time).
    pub publish_time_nanos: u64,
}

impl Payload {
    pub(crate) fn approx_bytes(&self) -> u64 {
        match self {
            Self::Image(m) => m.data.len() as u64 + 64,
            Self::EncodedImage(m) => m.cdr().len() as u64,
            Self::CompressedImage(m) => m.data.len() as u64 + 64,
            Self::CameraInfo(_) => 350,
            Self::JointState(m) => m.name.len() as u64 * 40 + 32,
            Self::GroundTruth(m) => m.part.len() as u64 * 32 + 80,
            Self::Foreign(m) => m.cdr.len() as u64 + 32,
        }
    }
}

/// One received message.
#[derive(Debug, Clone)]
pub struct Incoming {
    /// Topic it came on.
    pub topic: Arc<str>,
    /// When it was received (MCAP log time).
    pub receive_nanos: u64,
    /// The message.
    pub payload: Payload,
}

/// Why a recording ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StopReason {
    /// The source ended (simulator session over).
    SourceEnded,
    /// `--duration` reached.
    Duration,
    /// `--max-samples` reached.
    MaxSamples,
    /// Asked to stop (Ctrl-C, SIGTERM).
    Requested,
    /// Free space fell under `--min-free-space`.
    LowDiskSpace {
        /// Bytes free when it stopped.
        free_bytes: u64,
    },
    /// A write failed (disk full, I/O error): the file was cut back to its last flushed chunk.
    WriteFailed(String),
}

/// Settings of a recording, validated.
#[derive(Debug, Clone)]
pub struct RecordConfig {
    /// Output file (`name.mcap`; split files become `name_0000.mcap`, …).
    pub output: PathBuf,
    /// Written into every file.
    pub description: SessionDescription,
    /// Compression and chunk size.
    pub writer: WriterOptions,
    /// Image topic whose messages are paired with joint states.
    pub sync_image_topic: String,
    /// Joint-state topic.
    pub joint_topic: String,
    /// Largest image-to-joint stamp difference a pairing may have.
    pub max_interval_nanos: u64,
    /// Stop after this much log time.
    pub duration: Option<Duration>,
    /// Stop after this many synchronised samples.
    pub max_samples: Option<u64>,
    /// Start a new file after this many payload bytes.
    pub split_size_bytes: Option<u64>,
    /// Start a new file after this much log time.
    pub split_duration: Option<Duration>,
    /// Stop (cleanly) when free space on the output's disk falls below this.
    pub min_free_bytes: u64,
    /// Messages the queue between source and writer holds.
    pub queue_depth: usize,
    /// Bytes of payload the queue may hold (the memory a slow disk may
    /// borrow before messages are dropped): about 2 s of raw 720p at 60 fps
    /// by default.
    pub queue_bytes: u64,
    /// Longest time between chunk flushes (what a crash can lose).
    pub flush_interval: Duration,
    /// Where the live preview gets its messages, if there is one: the sync
    /// topic's images (at most one every `preview_interval`) and the full
    /// joint states, handed over after they are written — moved, not
    /// copied — and dropped when the preview is behind, never waited for.
    pub preview: Option<Sender<PreviewItem>>,
    /// Least log time between two preview images.
    pub preview_interval: Duration,
}

/// A message for the live preview (see [`RecordConfig::preview`]).
#[derive(Debug)]
pub enum PreviewItem {
    /// An image of the sync topic, with its receive time.
    Image(u64, crate::ros2msg::Image),
    /// A full joint state, with its receive time.
    Joints(u64, crate::ros2msg::JointState),
}

impl RecordConfig {
    /// Defaults for recording to `output`.
    #[must_use]
    pub fn new(output: PathBuf, description: SessionDescription) -> Self {
        Self {
            output,
            description,
            // Uncompressed: the only setting that keeps up with raw 720p
            // stereo on two cores (sensor noise defeats LZ4 anyway).
            writer: WriterOptions {
                compression: crate::session::ChunkCompression::None,
                ..WriterOptions::default()
            },
            sync_image_topic: topics::LEFT_IMAGE.to_owned(),
            joint_topic: topics::JOINT_STATES.to_owned(),
            max_interval_nanos: 20_000_000,
            duration: None,
            max_samples: None,
            split_size_bytes: None,
            split_duration: None,
            min_free_bytes: 256 * 1024 * 1024,
            queue_depth: 4096,
            queue_bytes: 512 * 1024 * 1024,
            flush_interval: Duration::from_secs(1),
            preview: None,
            preview_interval: Duration::from_millis(100),
        }
    }
}

/// What a finished recording produced.
#[derive(Debug, Clone)]
pub struct RecordSummary {
    /// Files written, in order.
    pub files: Vec<PathBuf>,
    /// Why it ended.
    pub stop_reason: StopReason,
    /// Final counts.
    pub status: StatusSnapshot,
}

/// The producer side: offers messages to the writer without ever blocking.
#[derive(Clone)]
pub struct Feeder {
    tx: Sender<Incoming>,
    queue_bytes: u64,
    stats: Arc<LiveStats>,
    paused: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
}

impl Feeder {
    /// Queues a message; when the queue is full it is dropped and counted.
    pub fn offer(&self, incoming: Incoming) {
        let bytes = incoming.payload.approx_bytes();
        self.stats.received(&incoming.topic, bytes);
        if self.paused.load(Ordering::Relaxed) {
            self.stats.paused(&incoming.topic);
            return;
        }
        let topic = Arc::clone(&incoming.topic);
        if !self.stats.reserve_queue(bytes, self.queue_bytes) {
            self.stats.dropped(&topic);
            return;
        }
        match self.tx.try_send(incoming) {
            Ok(()) => {}
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.stats.release_queue(bytes);
                self.stats.dropped(&topic);
            }
        }
    }

    /// Queues a message, waiting while the queue is full (for sources that
    /// can wait, like the simulator run as fast as possible).
    pub fn offer_waiting(&self, incoming: Incoming) {
        let bytes = incoming.payload.approx_bytes();
        self.stats.received(&incoming.topic, bytes);
        let topic = Arc::clone(&incoming.topic);
        // Wait for room in the byte budget too (a message larger than the
        // whole budget goes when the queue is empty).
        while !self.stats.reserve_queue(bytes, self.queue_bytes.max(bytes)) {
            if self.stopping() {
                self.stats.dropped(&topic);
                return;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        if self.tx.send(incoming).is_err() {
            self.stats.release_queue(bytes);
            self.stats.dropped(&topic);
        }
    }

    /// Counts a message that arrived but did not decode.
    pub fn malformed(&self, topic: &str) {
        self.stats.received(topic, 0);
        self.stats.malformed(topic);
    }

    /// Counts messages a publisher sent that never arrived.
    pub fn lost(&self, topic: &str, messages: u64) {
        self.stats.lost(topic, messages);
    }

    /// Whether the recording is ending (sources should stop).
    #[must_use]
    pub fn stopping(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }
}

/// A running recording.
pub struct Recording {
    feeder: Feeder,
    stats: Arc<LiveStats>,
    paused: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
    handle: JoinHandle<RecordSummary>,
}

impl Recording {
    /// Creates the first file (so a bad path fails now) and starts the writer thread.
    pub fn start(config: RecordConfig) -> Result<Self> {
        if config.queue_depth == 0 || config.queue_bytes == 0 {
            return Err(Error::InvalidArgument(
                "the queue must hold at least one message and one byte".to_owned(),
            ));
        }
        let queue_bytes = config.queue_bytes;
        let (tx, rx) = crossbeam_channel::bounded(config.queue_depth);
        let stats = Arc::new(LiveStats::default());
        let stop = Arc::new(AtomicBool::new(false));
        let paused = Arc::new(AtomicBool::new(false));
        let mut sink = writer::Sink::open(config, Arc::clone(&stats))?;
        let thread_stop = Arc::clone(&stop);
        let handle = std::thread::Builder::new()
            .name("session-writer".to_owned())
            .spawn(move || sink.run(&rx, &thread_stop))
            .map_err(|e| Error::io("starting the writer thread", "session-writer", e))?;
        Ok(Self {
            feeder: Feeder {
                tx,
                queue_bytes,
                stats: Arc::clone(&stats),
                paused: Arc::clone(&paused),
                stop: Arc::clone(&stop),
            },
            stats,
            paused,
            stop,
            handle,
        })
    }

    /// A handle for the source to offer messages with.
    #[must_use]
    pub fn feeder(&self) -> Feeder {
        self.feeder.clone()
    }

    /// Live counts.
    #[must_use]
    pub fn status(&self) -> StatusSnapshot {
        self.stats.snapshot(self.paused.load(Ordering::Relaxed))
    }

    /// Pauses (messages are then discarded, counted as paused) or resumes.
    pub fn set_paused(&self, paused: bool) {
        self.paused.store(paused, Ordering::Relaxed);
    }

    /// Whether paused.
    #[must_use]
    pub fn paused(&self) -> bool {
        self.paused.load(Ordering::Relaxed)
    }

    /// Asks the writer to finish (it drains what is queued first).
    pub fn request_stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }

    /// Whether the writer has ended (on its own: duration, samples, disk).
    #[must_use]
    pub fn is_finished(&self) -> bool {
        self.handle.is_finished()
    }

    /// Stops the source side, waits for the writer and returns the summary.
    pub fn finish(self) -> Result<RecordSummary> {
        let Self {
            feeder,
            handle,
            stats,
            ..
        } = self;
        drop(feeder);
        drop(stats);
        handle
            .join()
            .map_err(|_| Error::InvalidArgument("the writer thread panicked".to_owned()))
    }
}
