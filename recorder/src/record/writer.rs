//! The writer thread: owns the session file(s).

use std::collections::VecDeque;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError};

use crate::error::{Error, Result};
use crate::record::stats::LiveStats;
use crate::record::sync::{ApproximateSync, Pairing};
use crate::record::{Incoming, Payload, PreviewItem, RecordConfig, RecordSummary, StopReason};
use crate::ros2msg::{GroundTruth, Header, SyncedSample};
use crate::session::{SessionWriter, StreamingFile};
use crate::topics;

/// Free bytes on the filesystem holding `path` (for `--min-free-space`).
pub fn free_bytes(path: &Path) -> Result<u64> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let stat =
        rustix::fs::statvfs(dir).map_err(|e| Error::io("checking free space", dir, e.into()))?;
    Ok(stat.f_bavail.saturating_mul(stat.f_frsize))
}

fn numbered(output: &Path, part: usize) -> PathBuf {
    let stem = output
        .file_stem()
        .map_or_else(|| "session".into(), |s| s.to_string_lossy().into_owned());
    let ext = output
        .extension()
        .map_or_else(|| "mcap".into(), |s| s.to_string_lossy().into_owned());
    output.with_file_name(format!("{stem}_{part:04}.{ext}"))
}

pub(crate) struct Sink {
    config: RecordConfig,
    stats: Arc<LiveStats>,
    writer: Option<SessionWriter<StreamingFile>>,
    path: PathBuf,
    files: Vec<PathBuf>,
    sync: ApproximateSync,
    /// Recent images of the sync topic: (stamp, sequence), for ground truth.
    image_sequences: VecDeque<(u64, u32)>,
    pending_truth: Vec<(u64, GroundTruth)>,
    first_log: Option<u64>,
    file_first_log: Option<u64>,
    last_preview_log: Option<u64>,
    last_flush: Instant,
    started: Instant,
    flushed_len: u64,
    bytes_in_closed_files: u64,
}

impl Sink {
    pub(crate) fn open(config: RecordConfig, stats: Arc<LiveStats>) -> Result<Self> {
        if let Some(parent) = config.output.parent()
            && !parent.as_os_str().is_empty()
            && !parent.is_dir()
        {
            return Err(Error::InvalidArgument(format!(
                "the output directory {} does not exist; create it first",
                parent.display()
            )));
        }
        // A disk already below the threshold would start a recording only to
        // stop it at the first flush: refuse before writing anything.
        let free = free_bytes(&config.output)?;
        if free < config.min_free_bytes {
            return Err(Error::InvalidArgument(format!(
                "not starting: the output's disk has {:.0} MB free, less than the {:.0} MB to keep free \
                 (--min-free-space); free some space, record onto another disk, or lower --min-free-space: {}",
                free as f64 / 1e6,
                config.min_free_bytes as f64 / 1e6,
                config.output.display()
            )));
        }
        let split = config.split_size_bytes.is_some() || config.split_duration.is_some();
        let path = if split {
            numbered(&config.output, 0)
        } else {
            config.output.clone()
        };
        let mut sink = Self {
            sync: ApproximateSync::new(config.max_interval_nanos),
            config,
            stats,
            writer: None,
            path: path.clone(),
            files: Vec::new(),
            image_sequences: VecDeque::new(),
            pending_truth: Vec::new(),
            first_log: None,
            file_first_log: None,
            last_preview_log: None,
            last_flush: Instant::now(),
            started: Instant::now(),
            flushed_len: 0,
            bytes_in_closed_files: 0,
        };
        sink.create(path)?;
        Ok(sink)
    }

    fn create(&mut self, path: PathBuf) -> Result<()> {
        let mut description = self.config.description.clone();
        if self.config.split_size_bytes.is_some() || self.config.split_duration.is_some() {
            description
                .meta
                .insert("split_part".to_owned(), self.files.len().to_string());
        }
        let mut writer = SessionWriter::create(&path, &description, &self.config.writer)?;
        writer.flush()?;
        self.flushed_len = file_len(&path);
        self.writer = Some(writer);
        self.files.push(path.clone());
        self.path = path;
        self.file_first_log = None;
        self.last_flush = Instant::now();
        Ok(())
    }

    fn writer(&mut self) -> &mut SessionWriter<StreamingFile> {
        self.writer
            .as_mut()
            .expect("a file is open while recording")
    }

    pub(crate) fn run(&mut self, rx: &Receiver<Incoming>, stop: &AtomicBool) -> RecordSummary {
        let reason = self.record(rx, stop);
        stop.store(true, Ordering::Relaxed);
        let reason = match reason {
            Ok(reason) => match self.close() {
                Ok(()) => reason,
                Err(e) => self.salvage(&e),
            },
            Err(e) => self.salvage(&e),
        };
        self.publish_stats();
        RecordSummary {
            files: self.files.clone(),
            stop_reason: reason,
            status: self.stats.snapshot(false),
        }
    }

    fn record(&mut self, rx: &Receiver<Incoming>, stop: &AtomicBool) -> Result<StopReason> {
        loop {
            if stop.load(Ordering::Relaxed) {
                // Write what is already queued, then stop.
                while let Ok(incoming) = rx.try_recv() {
                    if let Some(reason) = self.handle(incoming)? {
                        return Ok(reason);
                    }
                }
                return Ok(StopReason::Requested);
            }
            match rx.recv_timeout(Duration::from_millis(50)) {
                Ok(incoming) => {
                    if let Some(reason) = self.handle(incoming)? {
                        return Ok(reason);
                    }
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => {
                    return Ok(if stop.load(Ordering::Relaxed) {
                        StopReason::Requested
                    } else {
                        StopReason::SourceEnded
                    });
                }
            }
            if self.last_flush.elapsed() >= self.config.flush_interval {
                self.flush()?;
                let free = free_bytes(&self.path)?;
                if free < self.config.min_free_bytes {
                    return Ok(StopReason::LowDiskSpace { free_bytes: free });
                }
            }
            // Log time decides while messages flow (a simulator run as fast as
            // possible); wall time when they stop coming.
            if self
                .config
                .duration
                .is_some_and(|d| self.started.elapsed() >= d)
            {
                return Ok(StopReason::Duration);
            }
            if let Some(max) = self.config.max_samples
                && self.stats.samples() >= max
            {
                return Ok(StopReason::MaxSamples);
            }
        }
    }

    fn flush(&mut self) -> Result<()> {
        self.writer().flush()?;
        self.flushed_len = file_len(&self.path);
        self.last_flush = Instant::now();
        self.publish_stats();
        Ok(())
    }

    fn publish_stats(&self) {
        let file_bytes = file_len(&self.path);
        self.stats.file(
            file_bytes,
            self.bytes_in_closed_files + file_bytes,
            self.files.len(),
            self.sync.unpaired(),
        );
    }

    /// Hands a written image to the live preview when one is due.
    /// Offers the preview an image (made by `image` only when one is due).
    fn preview_image(&mut self, log: u64, image: impl FnOnce() -> Option<crate::ros2msg::Image>) {
        let Some(tx) = &self.config.preview else {
            return;
        };
        let interval = self.config.preview_interval.as_nanos() as u64;
        if self
            .last_preview_log
            .is_some_and(|last| log.saturating_sub(last) < interval)
        {
            return;
        }
        let Some(image) = image() else {
            return;
        };
        if tx.try_send(PreviewItem::Image(log, image)).is_ok() {
            self.last_preview_log = Some(log);
        }
    }

    /// Writes one message; `Some` when the recording must end before it.
    fn handle(&mut self, incoming: Incoming) -> Result<Option<StopReason>> {
        self.stats.release_queue(incoming.payload.approx_bytes());
        let log = incoming.receive_nanos;
        let first = *self.first_log.get_or_insert(log);
        let file_first = *self.file_first_log.get_or_insert(log);
        if let Some(duration) = self.config.duration
            && log.saturating_sub(first) >= duration.as_nanos() as u64
        {
            return Ok(Some(StopReason::Duration));
        }
        let split_due = self
            .config
            .split_duration
            .is_some_and(|d| log.saturating_sub(file_first) >= d.as_nanos() as u64)
            || self
                .config
                .split_size_bytes
                .is_some_and(|s| self.writer.as_ref().is_some_and(|w| w.payload_bytes() >= s));
        if split_due {
            self.split()?;
        }
        let topic = Arc::clone(&incoming.topic);
        match incoming.payload {
            Payload::Image(image) => {
                if image.validate().is_err() {
                    self.stats.malformed(&topic);
                    return Ok(None);
                }
                let r = self.writer().write(&topic, &image, log)?;
                if *topic == *self.config.sync_image_topic {
                    self.remember_image(r.publish_time_nanos, r.sequence)?;
                    let pairings = self.sync.push_image(r);
                    self.write_pairings(pairings)?;
                    self.preview_image(log, || Some(image));
                }
            }
            Payload::EncodedImage(image) => {
                if image.validate().is_err() {
                    self.stats.malformed(&topic);
                    return Ok(None);
                }
                let r = self.writer().write_cdr::<crate::ros2msg::Image>(
                    &topic,
                    image.cdr(),
                    log,
                    image.header.stamp.as_nanos(),
                )?;
                if *topic == *self.config.sync_image_topic {
                    self.remember_image(r.publish_time_nanos, r.sequence)?;
                    let pairings = self.sync.push_image(r);
                    self.write_pairings(pairings)?;
                    self.preview_image(log, || image.decode().ok());
                }
            }
            Payload::CompressedImage(image) => {
                let r = self.writer().write(&topic, &image, log)?;
                if *topic == *self.config.sync_image_topic {
                    self.remember_image(r.publish_time_nanos, r.sequence)?;
                    let pairings = self.sync.push_image(r);
                    self.write_pairings(pairings)?;
                }
            }
            Payload::CameraInfo(info) => {
                self.writer().write(&topic, &info, log)?;
            }
            Payload::JointState(joints) => {
                if joints.validate().is_err() {
                    self.stats.malformed(&topic);
                    return Ok(None);
                }
                let full = crate::session::is_full_joint_state(&joints.name);
                let r = self.writer().write(&topic, &joints, log)?;
                if full && *topic == *self.config.joint_topic {
                    let pairings = self.sync.push_joint(r);
                    self.write_pairings(pairings)?;
                    if let Some(tx) = &self.config.preview {
                        let _dropped_when_behind = tx.try_send(PreviewItem::Joints(log, joints));
                    }
                }
            }
            Payload::GroundTruth(truth) => {
                self.pending_truth.push((log, truth));
                self.write_ready_truth(false)?;
            }
            Payload::Foreign(message) => {
                self.writer().write_foreign(
                    &topic,
                    &message.schema,
                    &message.cdr,
                    log,
                    message.publish_time_nanos,
                )?;
            }
        }
        self.stats.written(&topic);
        Ok(None)
    }

    fn remember_image(&mut self, stamp: u64, sequence: u32) -> Result<()> {
        self.image_sequences.push_back((stamp, sequence));
        if self.image_sequences.len() > 256 {
            self.image_sequences.pop_front();
        }
        self.write_ready_truth(false)
    }

    /// Ground truth names its image by stamp; written once that image's
    /// sequence number in this file is known (or at the end, unresolved).
    fn write_ready_truth(&mut self, force: bool) -> Result<()> {
        let pending = std::mem::take(&mut self.pending_truth);
        for (log, mut truth) in pending {
            let stamp = truth.header.stamp.as_nanos();
            let found = self
                .image_sequences
                .iter()
                .find(|(s, _)| *s == stamp)
                .map(|(_, q)| *q);
            match found {
                Some(sequence) => {
                    truth.image_sequence = sequence;
                    truth.image_topic.clone_from(&self.config.sync_image_topic);
                    self.writer().write(topics::GROUND_TRUTH, &truth, log)?;
                }
                None if force => {
                    truth.image_sequence = u32::MAX;
                    self.writer().write(topics::GROUND_TRUTH, &truth, log)?;
                }
                None => self.pending_truth.push((log, truth)),
            }
        }
        Ok(())
    }

    fn write_pairings(&mut self, pairings: Vec<Pairing>) -> Result<()> {
        for p in pairings {
            let sample = SyncedSample {
                header: Header::new(p.image.publish_time_nanos, ""),
                image_topic: p.image.topic,
                image_sequence: p.image.sequence,
                image_log_time: p.image.log_time_nanos,
                joint_topic: p.joint.topic,
                joint_sequence: p.joint.sequence,
                joint_log_time: p.joint.log_time_nanos,
                skew_nanos: p.skew_nanos,
            };
            let log = p.image.log_time_nanos.max(p.joint.log_time_nanos);
            self.writer().write(topics::SAMPLES, &sample, log)?;
            self.stats.sample(p.skew_nanos);
        }
        Ok(())
    }

    /// Finishes the current file and opens the next numbered one.
    fn split(&mut self) -> Result<()> {
        self.close()?;
        self.bytes_in_closed_files += file_len(&self.path);
        self.sync = ApproximateSync::new(self.config.max_interval_nanos);
        self.image_sequences.clear();
        let next = numbered(&self.config.output, self.files.len());
        self.create(next)
    }

    fn close(&mut self) -> Result<()> {
        let pairings = self.sync.finish();
        self.write_pairings(pairings)?;
        self.write_ready_truth(true)?;
        let statistics = self.stats.snapshot(false).statistics();
        let mut writer = self.writer.take().expect("a file is open");
        writer.write_statistics(&statistics)?;
        writer.finish()?;
        Ok(())
    }

    /// After a failed write (disk full): cut the file back to its last
    /// flushed chunk, which is readable, and say so.
    fn salvage(&mut self, error: &Error) -> StopReason {
        // Dropping the writer tries to finish it; on a full disk that fails,
        // and the truncation below restores the last good state.
        if let Some(writer) = self.writer.take() {
            drop(writer);
        }
        let truncated = File::options()
            .write(true)
            .open(&self.path)
            .and_then(|f| f.set_len(self.flushed_len));
        let note = match truncated {
            Ok(()) => format!(
                "{error}; {} was cut back to its last flushed chunk ({} bytes) and is readable; `selfsense recover` adds its index",
                self.path.display(),
                self.flushed_len
            ),
            Err(e) => format!(
                "{error}; also could not truncate {}: {e}",
                self.path.display()
            ),
        };
        StopReason::WriteFailed(note)
    }
}

fn file_len(path: &Path) -> u64 {
    std::fs::metadata(path).map_or(0, |m| m.len())
}
