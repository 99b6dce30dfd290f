//! Session fixtures built in memory by the writer (no binary blobs): small
//! images with a known pattern, Baxter's 17-joint states at 100 Hz with
//! the interleaved gripper-only messages, camera info and synchronised samples.

use std::path::Path;

use selfsense_recorder::ros2msg::{CameraInfo, Header, Image, JointState, SyncedSample};
use selfsense_recorder::session::{
    ChunkCompression, SessionClass, SessionDescription, SessionWriter, WriterOptions,
};
use selfsense_recorder::topics;

/// What a fixture session holds, for assertions.
#[derive(Debug, Clone)]
pub struct FixtureFacts {
    /// Images written on the left image topic.
    pub images: usize,
    /// Full 17-joint state messages.
    pub joint_states: usize,
    /// Gripper-only joint messages.
    pub gripper_states: usize,
    /// Synchronised samples.
    pub samples: usize,
    /// Image size.
    pub width: u32,
    /// Image size.
    pub height: u32,
    /// The session description written.
    pub description: SessionDescription,
}

/// Stamp of the first message.
pub const START_NANOS: u64 = 1_700_000_000_000_000_000;

/// Pixel value at byte `i` of image `n`.
#[must_use]
pub fn pattern_byte(n: usize, i: usize) -> u8 {
    ((i * 7 + n * 13) % 251) as u8
}

/// Position of joint `j` in full message `n`.
#[must_use]
pub fn joint_position(n: usize, j: usize) -> f64 {
    (n as f64 * 0.01 + j as f64 * 0.1).sin()
}

/// Writes a one-second session: 100 joint states, 10 images, 10 samples.
#[must_use]
pub fn write_reference_session(path: &Path, compression: ChunkCompression) -> FixtureFacts {
    write_reference_session_with(path, compression, 0)
}

/// [`write_reference_session`] with its chunks compressed on
/// `compression_threads` threads beside the writer's (0: on the writer's).
#[must_use]
pub fn write_reference_session_with(
    path: &Path,
    compression: ChunkCompression,
    compression_threads: usize,
) -> FixtureFacts {
    let (width, height) = (32u32, 24u32);
    let mut description = SessionDescription::new("front_computers", SessionClass::SelfInView);
    "fixture: known pattern".clone_into(&mut description.note);
    description
        .meta
        .insert("fixture".to_owned(), "reference".to_owned());
    let options = WriterOptions {
        compression,
        chunk_size_bytes: 64 * 1024,
        compression_threads,
        ..WriterOptions::default()
    };
    let mut writer =
        SessionWriter::create(path, &description, &options).expect("creating the fixture");
    let info = CameraInfo {
        header: Header::new(START_NANOS, topics::LEFT_OPTICAL_FRAME),
        height,
        width,
        distortion_model: "plumb_bob".to_owned(),
        d: vec![0.0; 5],
        k: [700.0, 0.0, 16.0, 0.0, 700.0, 12.0, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            700.0, 0.0, 16.0, 0.0, 0.0, 700.0, 12.0, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
        ..CameraInfo::default()
    };
    writer
        .write(topics::LEFT_CAMERA_INFO, &info, START_NANOS)
        .expect("camera info");
    let mut facts = FixtureFacts {
        images: 0,
        joint_states: 0,
        gripper_states: 0,
        samples: 0,
        width,
        height,
        description: description.clone(),
    };
    for n in 0..100usize {
        let stamp = START_NANOS + n as u64 * 10_000_000;
        let joints = JointState {
            header: Header::new(stamp, ""),
            name: topics::BAXTER_JOINT_NAMES
                .iter()
                .map(|s| (*s).to_owned())
                .collect(),
            position: (0..17).map(|j| joint_position(n, j)).collect(),
            velocity: (0..17).map(|j| j as f64 * 0.01).collect(),
            effort: (0..17).map(|j| -(j as f64)).collect(),
        };
        let joint_ref = writer
            .write(topics::JOINT_STATES, &joints, stamp + 200_000)
            .expect("joint state");
        facts.joint_states += 1;
        if n % 5 == 2 {
            let gripper = JointState {
                header: Header::new(stamp + 1_000_000, ""),
                name: topics::LEFT_GRIPPER_JOINT_NAMES
                    .iter()
                    .map(|s| (*s).to_owned())
                    .collect(),
                position: vec![0.02, -0.02],
                velocity: vec![0.0, 0.0],
                effort: vec![0.0, 0.0],
            };
            writer
                .write(topics::JOINT_STATES, &gripper, stamp + 1_200_000)
                .expect("gripper state");
            facts.gripper_states += 1;
        }
        if n % 10 == 0 {
            let image_n = facts.images;
            let image = Image {
                header: Header::new(stamp + 1_000, topics::LEFT_OPTICAL_FRAME),
                height,
                width,
                encoding: "bgra8".to_owned(),
                is_bigendian: 0,
                step: width * 4,
                data: (0..(width * height * 4) as usize)
                    .map(|i| pattern_byte(image_n, i))
                    .collect(),
            };
            let image_ref = writer
                .write(topics::LEFT_IMAGE, &image, stamp + 5_000_000)
                .expect("image");
            facts.images += 1;
            let sample = SyncedSample {
                header: Header::new(image_ref.publish_time_nanos, topics::LEFT_OPTICAL_FRAME),
                image_topic: image_ref.topic,
                image_sequence: image_ref.sequence,
                image_log_time: image_ref.log_time_nanos,
                joint_topic: joint_ref.topic,
                joint_sequence: joint_ref.sequence,
                joint_log_time: joint_ref.log_time_nanos,
                skew_nanos: joint_ref.publish_time_nanos as i64
                    - image_ref.publish_time_nanos as i64,
            };
            writer
                .write(topics::SAMPLES, &sample, image_ref.log_time_nanos)
                .expect("sample");
            facts.samples += 1;
        }
    }
    writer.finish().expect("finishing the fixture");
    facts
}

/// A session of one synchronised sample (a 1×1 image, joint states naming
/// `joint_names`), with or without camera info: the smallest input for
/// bad-input tests.
///
/// # Panics
/// When the file cannot be written.
pub fn write_one_sample_session(
    path: &Path,
    scene: &str,
    joint_names: &[&str],
    with_camera_info: bool,
) {
    let description = SessionDescription::new(scene, SessionClass::SelfInView);
    let mut w = SessionWriter::create(path, &description, &WriterOptions::default())
        .expect("writing the fixture");
    let n = joint_names.len();
    let joints = JointState {
        header: Header::new(1_000, ""),
        name: joint_names.iter().map(|s| (*s).to_owned()).collect(),
        position: vec![0.0; n],
        velocity: vec![0.0; n],
        effort: vec![0.0; n],
    };
    let j = w
        .write(topics::JOINT_STATES, &joints, 1_100)
        .expect("writing the fixture");
    if with_camera_info {
        let info = CameraInfo {
            header: Header::new(1_500, "zed_left_camera_optical_frame"),
            width: 1,
            height: 1,
            ..CameraInfo::default()
        };
        w.write(topics::LEFT_CAMERA_INFO, &info, 1_600)
            .expect("writing the fixture");
    }
    let image = Image {
        header: Header::new(2_000, ""),
        height: 1,
        width: 1,
        encoding: "bgra8".into(),
        step: 4,
        data: vec![0; 4],
        ..Image::default()
    };
    let i = w
        .write(topics::LEFT_IMAGE, &image, 2_100)
        .expect("writing the fixture");
    let sample = SyncedSample {
        header: Header::new(2_000, ""),
        image_topic: i.topic,
        image_sequence: i.sequence,
        image_log_time: i.log_time_nanos,
        joint_topic: j.topic,
        joint_sequence: j.sequence,
        joint_log_time: j.log_time_nanos,
        skew_nanos: -1_000,
    };
    w.write(topics::SAMPLES, &sample, 2_100)
        .expect("writing the fixture");
    w.finish().expect("finishing the fixture");
}
