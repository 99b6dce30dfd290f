//! `bench record`'s compressed stereo scenario: both of the ZED's eyes as
//! the wrapper's JPEG topics (`sensor_msgs/CompressedImage` on
//! `…/image_rect_color/compressed`) at 60 fps, with their camera infos and
//! 100 Hz joint states, over DDS on loopback into `selfsense record`.
//!
//! The simulator cannot render two 720p eyes 60 times a second on a small
//! machine, and encoding them live would measure the encoder. So one
//! second of simulated frames is rendered and encoded first, and a
//! publisher in this process sends them in turn, each stamped when it goes
//! out: what is measured is the transport and the recorder.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use selfsense_recorder::ros2::{self, DdsOptions};
use selfsense_recorder::ros2msg::{CameraInfo, CompressedImage, Image, JointState, Time};
use selfsense_recorder::session::SkewOverview;
use selfsense_recorder::topics;

use super::record_paced::FPS;

/// JPEG quality of the encoded frames (`image_transport`'s default is 80).
const QUALITY: u8 = 80;

/// What one compressed stereo run measured.
pub(super) struct JpegRun {
    /// Frame pairs published.
    pub frames: u64,
    /// Left and right frames missing from the recording.
    pub lost: [u64; 2],
    /// Joint states published and missing.
    pub joints: u64,
    pub lost_joints: u64,
    /// Lost as the recorder counted them (DDS sequence gaps).
    pub counted_lost: u64,
    /// Dropped by the recorder's queue.
    pub dropped: u64,
    /// Mean size of one encoded frame.
    pub mean_frame_bytes: f64,
    /// Frame pairs due while the publisher was still sending the previous one.
    pub late: u64,
    /// Synchronised samples the recorder wrote.
    pub samples: u64,
    pub skew: SkewOverview,
}

/// One eye's topic names: the compressed image and its camera info.
fn compressed_topic(raw: &str) -> String {
    format!("{raw}/compressed")
}

/// One second of the simulator's stereo frames at 1280×720, each eye
/// JPEG-encoded, with their camera infos; and its joint states.
type Encoded = (Vec<[(CompressedImage, CameraInfo); 2]>, Vec<JointState>);

fn encode(image: &Image) -> anyhow::Result<CompressedImage> {
    let rgb = image::RgbImage::from_raw(image.width, image.height, image.to_rgb8()?)
        .ok_or_else(|| anyhow::anyhow!("a simulated frame has the wrong size"))?;
    let mut data = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut data, QUALITY).encode_image(&rgb)?;
    Ok(CompressedImage {
        header: image.header.clone(),
        format: "bgr8; jpeg compressed bgr8".to_owned(),
        data,
    })
}

fn rendered() -> anyhow::Result<Encoded> {
    let rendered = super::record_paced::Frames::render()?;
    let mut frames = Vec::with_capacity(rendered.pairs.len());
    for [(left, left_info), (right, right_info)] in rendered.pairs {
        frames.push([(encode(&left)?, left_info), (encode(&right)?, right_info)]);
    }
    Ok((frames, rendered.joints))
}

/// Now, as a ROS stamp.
fn now_stamp() -> Time {
    Time::from_nanos(selfsense_recorder::session::unix_nanos_now())
}

/// `selfsense record` on the two compressed topics, then the frames
/// published at 60 fps and the joint states at 100 Hz for `seconds`; the
/// recorder is stopped with SIGINT 2 s after the last message and its file
/// read back.
pub(super) fn jpeg_stereo(
    exe: &std::path::Path,
    dir: &std::path::Path,
    seconds: Duration,
) -> anyhow::Result<JpegRun> {
    let (frames, joints) = rendered()?;
    let mean_frame_bytes = frames
        .iter()
        .flat_map(|pair| pair.iter().map(|(image, _)| image.data.len() as f64))
        .sum::<f64>()
        / (2 * frames.len()) as f64;
    let eyes = [
        compressed_topic(topics::LEFT_IMAGE),
        compressed_topic(topics::RIGHT_IMAGE),
    ];
    let out = dir.join("jpeg.mcap");
    let recorder = Command::new(exe)
        .args(["record", "--quiet", "--scene", "front_computers"])
        .args([
            "--compressed-topic",
            &eyes[0],
            "--compressed-topic",
            &eyes[1],
        ])
        .arg("-o")
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()?;
    let options = DdsOptions::default();
    let mut node = ros2::node("selfsense_bench_jpeg", &options)?;
    let images = [
        ros2::publisher::<CompressedImage>(&mut node, &eyes[0], &options)?,
        ros2::publisher::<CompressedImage>(&mut node, &eyes[1], &options)?,
    ];
    let infos = [
        ros2::publisher::<CameraInfo>(&mut node, topics::LEFT_CAMERA_INFO, &options)?,
        ros2::publisher::<CameraInfo>(&mut node, topics::RIGHT_CAMERA_INFO, &options)?,
    ];
    let joint_states = ros2::publisher::<JointState>(&mut node, topics::JOINT_STATES, &options)?;
    // The spinner keeps the matched-subscriber counts current.
    ros2::spin_in_background(&mut node, "bench-spinner")?;
    // Nothing is sent before the recorder has matched every writer: what
    // is missing afterwards was lost.
    let matched = futures::future::join3(
        images[0].wait_for_subscription(&node),
        images[1].wait_for_subscription(&node),
        joint_states.wait_for_subscription(&node),
    );
    anyhow::ensure!(
        ros2::block_on_for(matched, Duration::from_secs(20)).is_some(),
        "`selfsense record` did not subscribe to the compressed topics within 20 s"
    );

    let frame_period = Duration::from_secs(1) / FPS;
    let joint_period = Duration::from_millis(10);
    let started = Instant::now();
    let end = started + seconds;
    let (mut next_frame, mut next_joint) = (started, started);
    let (mut sent_frames, mut sent_joints, mut late) = (0u64, 0u64, 0u64);
    let publish_error = |topic: &str, e: &dyn std::fmt::Debug| {
        anyhow::anyhow!("publishing on {topic} failed: {e:?}")
    };
    while next_frame < end || next_joint < end {
        let due = next_frame.min(next_joint);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        if next_joint <= next_frame {
            let mut message = joints[sent_joints as usize % joints.len()].clone();
            message.header.stamp = now_stamp();
            joint_states
                .publish(message)
                .map_err(|e| publish_error(topics::JOINT_STATES, &e))?;
            sent_joints += 1;
            next_joint += joint_period;
        } else {
            let stamp = now_stamp();
            let pair = &frames[sent_frames as usize % frames.len()];
            for (eye, (image, info)) in pair.iter().enumerate() {
                let mut info = info.clone();
                info.header.stamp = stamp;
                infos[eye]
                    .publish(info)
                    .map_err(|e| publish_error("camera_info", &e))?;
                let mut image = image.clone();
                image.header.stamp = stamp;
                images[eye]
                    .publish(image)
                    .map_err(|e| publish_error(&eyes[eye], &e))?;
            }
            sent_frames += 1;
            next_frame += frame_period;
            if Instant::now() > next_frame {
                late += 1;
            }
        }
    }
    let overview = super::record::stop_and_scan(recorder, &out, || {})?;
    let got = |topic: &str| super::record::messages_on(&overview, topic);
    let statistics = overview.statistics.clone().unwrap_or_default();
    Ok(JpegRun {
        frames: sent_frames,
        lost: [
            sent_frames.saturating_sub(got(&eyes[0])),
            sent_frames.saturating_sub(got(&eyes[1])),
        ],
        joints: sent_joints,
        lost_joints: sent_joints.saturating_sub(got(topics::JOINT_STATES)),
        counted_lost: statistics.topics.values().map(|c| c.lost).sum(),
        dropped: statistics.total_dropped(),
        mean_frame_bytes,
        late,
        samples: overview.sample_count,
        skew: overview.skew.unwrap_or_default(),
    })
}
