//! `bench record`'s compressed stereo writer scenario: both of the ZED's
//! eyes at 720p and 60 fps with 100 Hz joint states, offered in real time
//! to a recorder in this process as its DDS readers offer them (each image
//! in its received CDR form; a message the queue has no room for is
//! dropped and counted), written with lz4 chunks.
//!
//! The simulator cannot render two 720p eyes 60 times a second on a small
//! machine beside the recorder, so one second of its stereo frames is
//! rendered first and offered in turn, each stamped when it is offered.

use std::sync::Arc;
use std::time::{Duration, Instant};

use selfsense_recorder::record::{Incoming, Payload, RecordConfig, Recording};
use selfsense_recorder::ros2msg::{CameraInfo, EncodedImage, Image, JointState, Time};
use selfsense_recorder::session::{ChunkCompression, SessionClass, SessionDescription};
use selfsense_recorder::sim::{SimConfig, SimEvent, SimSource};
use selfsense_recorder::topics;

/// The rate of each eye (here and in the JPEG scenario).
pub(super) const FPS: u32 = 60;

/// One second of simulated stereo frames at 1280×720, each eye with its
/// camera info, and its joint states.
pub(super) struct Frames {
    pub pairs: Vec<[(Image, CameraInfo); 2]>,
    pub joints: Vec<JointState>,
}

impl Frames {
    pub(super) fn render() -> anyhow::Result<Self> {
        let source = SimSource::new(SimConfig {
            class: SessionClass::Mixed,
            fps: FPS,
            duration_secs: 1.0,
            width: 1280,
            height: 720,
            stereo: true,
            ..SimConfig::default()
        })?;
        let (mut pairs, mut joints) = (Vec::new(), Vec::new());
        for event in source {
            match event {
                SimEvent::Frame(frame) => {
                    let right = frame
                        .right
                        .ok_or_else(|| anyhow::anyhow!("a stereo frame without its right eye"))?;
                    pairs.push([(frame.left, frame.left_info), (right, frame.right_info)]);
                }
                SimEvent::Joints(t) => joints.push(t.message),
                SimEvent::Gripper(_) => {}
            }
        }
        anyhow::ensure!(
            !pairs.is_empty() && !joints.is_empty(),
            "the simulator gave no frames"
        );
        Ok(Self { pairs, joints })
    }
}

/// What one paced run measured.
pub(super) struct PacedRun {
    /// Frame pairs offered.
    pub pairs: u64,
    /// Left and right images written.
    pub written: [u64; 2],
    /// Joint states offered and written.
    pub joints: u64,
    pub joints_written: u64,
    /// Messages dropped by the recorder's queue.
    pub dropped: u64,
    /// Image and joint payload bytes offered.
    pub payload_bytes: u64,
    /// Image and joint payload bytes written.
    pub written_bytes: u64,
    /// Bytes of the file written.
    pub file_bytes: u64,
    /// Synchronised samples written.
    pub samples: u64,
    /// Frame pairs offered more than a frame late (the offering thread
    /// itself behind).
    pub late: u64,
}

/// Offers `frames` in real time for `seconds` to a recorder writing lz4
/// chunks compressed on `threads` threads beside its writer (0: on the
/// writer's own); the file is removed after it is measured.
pub(super) fn paced_stereo(
    frames: &mut Frames,
    dir: &std::path::Path,
    seconds: Duration,
    threads: usize,
) -> anyhow::Result<PacedRun> {
    let path = dir.join("paced.mcap");
    let mut config = RecordConfig::new(
        path.clone(),
        SessionDescription::new("front_computers", SessionClass::Mixed),
    );
    config.writer.compression = ChunkCompression::Lz4;
    config.writer.compression_threads = threads;
    let recording = Recording::start(config)?;
    let feeder = recording.feeder();
    let eyes: [Arc<str>; 2] = [
        Arc::from(topics::LEFT_IMAGE),
        Arc::from(topics::RIGHT_IMAGE),
    ];
    let joint_topic: Arc<str> = Arc::from(topics::JOINT_STATES);

    let frame_period = Duration::from_secs(1) / FPS;
    let joint_period = Duration::from_millis(10);
    let started = Instant::now();
    let end = started + seconds;
    let (mut next_frame, mut next_joint) = (started, started);
    let (mut pairs, mut joints, mut late, mut payload_bytes) = (0u64, 0u64, 0u64, 0u64);
    while next_frame < end || next_joint < end {
        let due = next_frame.min(next_joint);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        let now = selfsense_recorder::session::unix_nanos_now();
        if next_joint <= next_frame {
            let mut message = frames.joints[joints as usize % frames.joints.len()].clone();
            message.header.stamp = Time::from_nanos(now);
            payload_bytes += (message.position.len() * 3 * 8) as u64;
            feeder.offer(Incoming {
                topic: Arc::clone(&joint_topic),
                receive_nanos: now,
                payload: Payload::JointState(message),
            });
            joints += 1;
            next_joint += joint_period;
        } else {
            let n = frames.pairs.len();
            let pair = &mut frames.pairs[pairs as usize % n];
            for (eye, (image, _)) in pair.iter_mut().enumerate() {
                image.header.stamp = Time::from_nanos(now);
                payload_bytes += image.data.len() as u64;
                feeder.offer(Incoming {
                    topic: Arc::clone(&eyes[eye]),
                    receive_nanos: now,
                    payload: Payload::EncodedImage(EncodedImage::from_image(image)),
                });
            }
            pairs += 1;
            next_frame += frame_period;
            if Instant::now() > next_frame {
                late += 1;
            }
        }
    }
    drop(feeder);
    let summary = recording.finish()?;
    let mut file_bytes = 0;
    for file in &summary.files {
        file_bytes += std::fs::metadata(file)?.len();
        std::fs::remove_file(file)?;
    }
    let written = |topic: &str| summary.status.topics.get(topic).map_or(0, |t| t.written);
    let image_bytes = frames.pairs[0][0].0.data.len() as u64;
    let joint_bytes = (frames.joints[0].position.len() * 3 * 8) as u64;
    Ok(PacedRun {
        pairs,
        written: [written(topics::LEFT_IMAGE), written(topics::RIGHT_IMAGE)],
        joints,
        joints_written: written(topics::JOINT_STATES),
        dropped: summary.status.dropped(),
        payload_bytes,
        written_bytes: (written(topics::LEFT_IMAGE) + written(topics::RIGHT_IMAGE)) * image_bytes
            + written(topics::JOINT_STATES) * joint_bytes,
        file_bytes,
        samples: summary.status.samples,
        late,
    })
}
