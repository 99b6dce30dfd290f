//! Malformed messages are counted and skipped, a writer that falls behind
//! drops and counts what it cannot queue, and a failing disk is an error,
//! never a panic.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use std::io::{Cursor, Seek, SeekFrom, Write};
use std::sync::Arc;

use selfsense_recorder::record::{Incoming, Payload, RecordConfig, Recording, StopReason};
use selfsense_recorder::ros2msg::{Header, Image, JointState};
use selfsense_recorder::session::{
    SessionClass, SessionDescription, SessionOverview, SessionWriter, WriterOptions,
};
use selfsense_recorder::topics;

fn joints(stamp: u64) -> JointState {
    JointState {
        header: Header::new(stamp, ""),
        name: topics::BAXTER_JOINT_NAMES
            .iter()
            .map(|s| (*s).to_owned())
            .collect(),
        position: vec![0.1; 17],
        velocity: vec![0.0; 17],
        effort: vec![1.0; 17],
    }
}

fn image(stamp: u64, encoding: &str, bytes: usize) -> Image {
    Image {
        header: Header::new(stamp, topics::LEFT_OPTICAL_FRAME),
        height: 2,
        width: 2,
        encoding: encoding.into(),
        is_bigendian: 0,
        step: 8,
        data: vec![7; bytes],
    }
}

#[test]
fn malformed_messages_are_counted_and_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("faults.mcap");
    let recording = Recording::start(RecordConfig::new(
        path.clone(),
        SessionDescription::new("in_lab", SessionClass::Mixed),
    ))
    .unwrap();
    let feeder = recording.feeder();
    let send = |topic: &str, t: u64, payload: Payload| {
        feeder.offer(Incoming {
            topic: Arc::from(topic),
            receive_nanos: t + 1_000,
            payload,
        });
    };
    for k in 0..10u64 {
        send(
            topics::JOINT_STATES,
            k * 10_000_000,
            Payload::JointState(joints(k * 10_000_000)),
        );
    }
    let mut mismatched = joints(5);
    mismatched.velocity.truncate(3);
    let mut nan = joints(6);
    nan.effort[4] = f64::NAN;
    send(topics::JOINT_STATES, 5, Payload::JointState(mismatched));
    send(topics::JOINT_STATES, 6, Payload::JointState(nan));
    send(
        topics::LEFT_IMAGE,
        40_000_000,
        Payload::Image(image(40_000_000, "yuv422_yuy2", 16)),
    );
    send(
        topics::LEFT_IMAGE,
        41_000_000,
        Payload::Image(image(41_000_000, "bgra8", 5)),
    );
    send(
        topics::LEFT_IMAGE,
        42_000_000,
        Payload::Image(image(42_000_000, "bgra8", 16)),
    );
    feeder.malformed(topics::LEFT_IMAGE); // as the DDS reader reports an undecodable payload
    drop(feeder);
    let summary = recording.finish().unwrap();
    assert_eq!(summary.stop_reason, StopReason::SourceEnded);
    let joints_status = &summary.status.topics[topics::JOINT_STATES];
    assert_eq!((joints_status.written, joints_status.malformed), (10, 2));
    let images = &summary.status.topics[topics::LEFT_IMAGE];
    assert_eq!((images.written, images.malformed), (1, 3));
    let overview = SessionOverview::scan(&path).unwrap();
    assert_eq!(overview.statistics.unwrap().total_malformed(), 5);
    assert_eq!(overview.sample_count, 1, "the valid image is paired");
}

/// A sink that accepts `budget` bytes and then fails like a full disk.
struct FullDisk {
    inner: Cursor<Vec<u8>>,
    budget: usize,
}

impl Write for FullDisk {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if self.inner.get_ref().len() + buf.len() > self.budget {
            return Err(std::io::Error::from_raw_os_error(28)); // ENOSPC
        }
        self.inner.write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Seek for FullDisk {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.inner.seek(pos)
    }
}

#[test]
fn a_failing_disk_is_an_error_not_a_panic() {
    let description = SessionDescription::new("in_lab", SessionClass::SelfInView);
    let sink = FullDisk {
        inner: Cursor::new(Vec::new()),
        budget: 64 * 1024,
    };
    let options = WriterOptions {
        chunk_size_bytes: 4096,
        ..WriterOptions::default()
    };
    let mut writer = SessionWriter::new(
        sink,
        std::path::Path::new("full.mcap"),
        &description,
        &options,
    )
    .unwrap();
    let mut failed = None;
    for k in 0..10_000u64 {
        if let Err(e) = writer.write(topics::JOINT_STATES, &joints(k), k) {
            failed = Some(e.to_string());
            break;
        }
    }
    let message = failed.expect("the disk fills up");
    assert!(message.contains("full.mcap"), "{message}");
    // Finishing a writer whose disk is full reports the failure too.
    assert!(writer.finish().is_err());
}

/// A writer whose chunk compression is slower than its messages arrive
/// falls behind. The feeder never waits for it: every message that found
/// the queue full is counted as dropped in the live status by the time the
/// offers are done, and the file holds the rest with that count in its
/// statistics.
#[test]
fn a_writer_behind_its_compression_drops_and_counts_live_and_never_holds_the_feeder() {
    use selfsense_recorder::session::ChunkCompression;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("behind.mcap");
    let mut config = RecordConfig::new(
        path.clone(),
        SessionDescription::new("in_lab", SessionClass::Mixed),
    );
    config.writer.compression = ChunkCompression::Zstd;
    config.queue_depth = 4;
    config.queue_bytes = 16 * 1024 * 1024;
    let recording = Recording::start(config).unwrap();
    let feeder = recording.feeder();
    // 720p bgra8 frames of noise: zstd spends its time and saves nothing.
    let (width, height) = (1280u32, 720u32);
    let mut state = 0x9E37_79B9_7F4A_7C15_u64;
    let noise: Vec<u8> = (0..width * height * 4)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 56) as u8
        })
        .collect();
    let offered = 120u64;
    for k in 0..offered {
        let stamp = 1_000_000_000 + k * 16_666_667;
        feeder.offer(Incoming {
            topic: Arc::from(topics::LEFT_IMAGE),
            receive_nanos: stamp + 1_000,
            payload: Payload::Image(Image {
                header: Header::new(stamp, topics::LEFT_OPTICAL_FRAME),
                height,
                width,
                encoding: "bgra8".into(),
                is_bigendian: 0,
                step: width * 4,
                data: noise.clone(),
            }),
        });
    }
    let live = recording.status().topics[topics::LEFT_IMAGE].clone();
    assert_eq!(live.received, offered);
    // A feeder that waited for the writer would have dropped nothing.
    assert!(
        live.dropped > 0,
        "the writer fell behind and the drops are counted: {live:?}"
    );
    drop(feeder);
    let summary = recording.finish().unwrap();
    let done = &summary.status.topics[topics::LEFT_IMAGE];
    assert_eq!(done.written + done.dropped, offered, "{done:?}");
    assert_eq!(
        done.dropped, live.dropped,
        "nothing was dropped after the offers"
    );
    let overview = SessionOverview::scan(&path).unwrap();
    assert_eq!(overview.statistics.unwrap().total_dropped(), done.dropped);
    let written = overview
        .channels
        .iter()
        .find(|c| c.topic == topics::LEFT_IMAGE)
        .map_or(0, |c| c.count);
    assert_eq!(written, done.written);
}
