//! Sessions whose synchronised camera topic is not a raw 8-bit image — a
//! `CompressedImage` topic (JPEG or PNG) or a big-endian `16UC1` depth
//! image — recorded through the recorder's own `Recording` (its pairing,
//! its sample table), then labelled, built into a dataset, trained on,
//! predicted from (`infer --source mcap`), reviewed (`review`) and shown in
//! the review window, each stage through its ordinary entry point.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use selfsense_labeler::ui::frames::FrameCache;
use selfsense_recorder::record::{Incoming, Payload, RecordConfig, Recording};
use selfsense_recorder::ros2msg::sensor_msgs::{ImageMessage, decode_rgb};
use selfsense_recorder::ros2msg::{CompressedImage, Image};
use selfsense_recorder::session::{SampleJoin, SessionClass};
use selfsense_recorder::sim::{SceneKind, SimConfig, SimEvent, SimSource};
use selfsense_recorder::topics;
use selfsense_tests::{TestDir, selfsense};

/// `image_transport`'s compressed topic beside the ZED's left image.
const COMPRESSED_TOPIC: &str = "/zed/zed_node/left/image_rect_color/compressed";
/// A depth image topic, its camera info beside it.
const DEPTH_TOPIC: &str = "/zed/zed_node/depth/depth_registered";
const WIDTH: u32 = 160;
const HEIGHT: u32 = 90;

/// How the simulator's left frames are published.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Camera {
    Jpeg,
    Png,
    /// Big-endian 16UC1 millimetres made from the frame's brightness, 0
    /// (no reading) where it is darkest.
    Depth,
}

impl Camera {
    fn topic(self) -> &'static str {
        match self {
            Self::Jpeg | Self::Png => COMPRESSED_TOPIC,
            Self::Depth => DEPTH_TOPIC,
        }
    }

    fn payload(self, left: &Image) -> Payload {
        let rgb =
            image::RgbImage::from_raw(left.width, left.height, left.to_rgb8().unwrap()).unwrap();
        let compressed = |format: &str, data: Vec<u8>| {
            Payload::CompressedImage(CompressedImage {
                header: left.header.clone(),
                format: format.to_owned(),
                data,
            })
        };
        match self {
            Self::Jpeg => {
                let mut data = Vec::new();
                image::codecs::jpeg::JpegEncoder::new_with_quality(&mut data, 90)
                    .encode_image(&rgb)
                    .unwrap();
                compressed("bgr8; jpeg compressed bgr8", data)
            }
            Self::Png => {
                let mut data = std::io::Cursor::new(Vec::new());
                rgb.write_to(&mut data, image::ImageFormat::Png).unwrap();
                compressed("bgr8; png compressed bgr8", data.into_inner())
            }
            Self::Depth => {
                let data = rgb
                    .pixels()
                    .flat_map(|p| {
                        let grey = u16::from(p[0]) + u16::from(p[1]) + u16::from(p[2]);
                        let mm = if grey < 30 { 0 } else { 400 + 8 * grey };
                        mm.to_be_bytes()
                    })
                    .collect();
                Payload::Image(Image {
                    header: left.header.clone(),
                    height: left.height,
                    width: left.width,
                    encoding: "16UC1".to_owned(),
                    is_bigendian: 1,
                    step: left.width * 2,
                    data,
                })
            }
        }
    }
}

/// Records a simulated session through `Recording`, its left frames
/// published as `camera` on [`Camera::topic`] (the sync topic), its camera
/// info beside that topic; returns the samples written.
fn record(path: &Path, scene: SceneKind, class: SessionClass, seed: u64, camera: Camera) -> u64 {
    let sim = SimConfig {
        scene,
        class,
        seed,
        layout_seed: 3,
        fps: 15,
        duration_secs: 8.0,
        width: WIDTH,
        height: HEIGHT,
        stereo: false,
        ..SimConfig::default()
    };
    let mut config = RecordConfig::new(
        path.to_owned(),
        selfsense_recorder::record::sim::description(&sim),
    );
    camera.topic().clone_into(&mut config.sync_image_topic);
    let recording = Recording::start(config).unwrap();
    let feeder = recording.feeder();
    let (image_topic, info_topic): (Arc<str>, Arc<str>) = (
        Arc::from(camera.topic()),
        Arc::from(topics::camera_info_topic(camera.topic()).as_str()),
    );
    let (joints, truth): (Arc<str>, Arc<str>) = (
        Arc::from(topics::JOINT_STATES),
        Arc::from(topics::GROUND_TRUTH),
    );
    for event in SimSource::new(sim).unwrap() {
        let receive_nanos = event.receive_nanos();
        let send = |topic: &Arc<str>, payload| {
            feeder.offer_waiting(Incoming {
                topic: Arc::clone(topic),
                receive_nanos,
                payload,
            });
        };
        match event {
            SimEvent::Joints(t) | SimEvent::Gripper(t) => {
                send(&joints, Payload::JointState(t.message));
            }
            SimEvent::Frame(frame) => {
                send(&info_topic, Payload::CameraInfo(frame.left_info.clone()));
                send(&image_topic, camera.payload(&frame.left));
                send(&truth, Payload::GroundTruth(frame.ground_truth.clone()));
            }
        }
    }
    drop(feeder);
    let summary = recording.finish().unwrap();
    let images = &summary.status.topics[camera.topic()];
    assert_eq!(
        images.malformed, 0,
        "{camera:?} frames are stored: {images:?}"
    );
    assert_eq!(images.written, 120, "{camera:?}: 8 s at 15 fps");
    assert!(summary.status.samples > 100, "{:?}", summary.status);
    summary.status.samples
}

/// The join and the sample table agree on a session whose sync topic is
/// `camera`'s, every joined image decodes at the simulator's size, and the
/// camera model beside the topic is found.
fn check_join(path: &Path, camera: Camera, samples: u64) {
    let table = SampleJoin::open(path).unwrap();
    assert!(table.from_table(), "the writer attached the sample table");
    assert_eq!(table.image_topic(), Some(camera.topic()));
    assert_eq!(
        table.camera_info().unwrap().map(|c| (c.width, c.height)),
        Some((WIDTH, HEIGHT))
    );
    let from_table: Vec<u64> = table.map(|s| s.unwrap().stamp_nanos).collect();
    assert_eq!(from_table.len() as u64, samples);
    let mut streamed = Vec::new();
    let mut join = SampleJoin::with_images(path).unwrap();
    for sample in join.by_ref() {
        let sample = sample.unwrap();
        let raw = sample.image.unwrap();
        let image = ImageMessage::from_cdr(&raw.channel.schema_name, &raw.payload).unwrap();
        assert_eq!(image.stamp_nanos(), sample.stamp_nanos);
        assert_eq!(
            matches!(image, ImageMessage::Compressed(_)),
            camera != Camera::Depth
        );
        let frame = decode_rgb(&image).unwrap();
        assert_eq!((frame.width, frame.height), (WIDTH, HEIGHT));
        assert!(sample.camera.is_some() && sample.truth.is_some());
        streamed.push(sample.stamp_nanos);
    }
    assert_eq!(join.unmatched().samples, 0);
    assert_eq!(streamed, from_table);
}

fn labels(session: &Path) -> usize {
    selfsense_labeler::store::LabelStore::open_for(session)
        .unwrap()
        .current()
        .len()
}

/// Waits for the review window's frame cache to decode sample 0.
fn first_frame(cache: &mut FrameCache) -> Arc<selfsense_labeler::ui::frames::Frame> {
    let started = Instant::now();
    cache.want(0, 1);
    loop {
        cache.poll();
        if let Some(frame) = cache.get(0) {
            return Arc::clone(frame);
        }
        assert!(cache.failure(0).is_none(), "{:?}", cache.failure(0));
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "the frame never came"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn compressed_and_depth_sessions_label_build_train_predict_and_review() {
    let dir = TestDir::new();
    // Four scenes, a self and an environment session each (what a group
    // needs): JPEG in two scenes, PNG in the others.
    let mut sessions: Vec<(PathBuf, Camera, u64)> = Vec::new();
    for (k, scene) in SceneKind::ALL.into_iter().enumerate() {
        let camera = if k < 2 { Camera::Jpeg } else { Camera::Png };
        for (c, class) in [SessionClass::SelfInView, SessionClass::Environment]
            .into_iter()
            .enumerate()
        {
            let path = dir.join(&format!("{}_{c}.mcap", scene.name()));
            let samples = record(&path, scene, class, (20 + 2 * k + c) as u64, camera);
            sessions.push((path, camera, samples));
        }
    }
    let depth = dir.join("depth.mcap");
    let depth_samples = record(
        &depth,
        SceneKind::InLab,
        SessionClass::SelfInView,
        40,
        Camera::Depth,
    );
    sessions.push((depth.clone(), Camera::Depth, depth_samples));

    for (path, camera, samples) in &sessions {
        check_join(path, *camera, *samples);
        let _ = selfsense().arg("label").arg(path).arg("--auto").run_ok();
        assert_eq!(labels(path) as u64, *samples, "{}", path.display());
    }

    // A dataset of every session: their images, decoded, resized, not blank.
    let paths: Vec<&PathBuf> = sessions.iter().map(|(p, _, _)| p).collect();
    let dataset = dir.join("dataset");
    let _ = selfsense()
        .arg("dataset")
        .args(&paths)
        .args(["--size", "32", "--case5", "-o"])
        .arg(&dataset)
        .run_ok();
    let reader = selfsense_labeler::dataset::DatasetReader::open(&dataset).unwrap();
    let manifest = reader.manifest();
    assert_eq!(manifest.sessions.len(), sessions.len());
    let mut pixels = vec![0u8; reader.image_bytes()];
    for session in 0..sessions.len() {
        let first = manifest
            .samples
            .iter()
            .position(|s| s.session == session)
            .unwrap_or_else(|| panic!("session {session} has samples in the dataset"));
        reader.read_image(first, &mut pixels).unwrap();
        let (lo, hi) = (pixels.iter().min().unwrap(), pixels.iter().max().unwrap());
        assert!(
            hi - lo > 40,
            "session {session}'s image is not blank: {lo}…{hi}"
        );
    }

    // A tiny model, then live predictions from the recordings.
    let run = dir.join("run");
    let _ = selfsense()
        .arg("train")
        .arg(&dataset)
        .args([
            "--group",
            "1",
            "--batch-size",
            "16",
            "--max-steps",
            "4",
            "--epochs",
            "1",
            "--cpu",
            "-o",
        ])
        .arg(&run)
        .run_ok();
    for (path, camera) in [
        (&sessions[0].0, "jpeg"),
        (&sessions[4].0, "png"),
        (&depth, "depth"),
    ] {
        let predictions = dir.join(&format!("{camera}-predictions.csv"));
        let _ = selfsense()
            .args(["infer", "--source", "mcap"])
            .arg(path)
            .args(["--as-fast-as-possible", "--viewer", "none"])
            .arg("--model")
            .arg(&run)
            .arg("--predictions")
            .arg(&predictions)
            .run_ok();
        let written = selfsense_labeler::exchange::import(&predictions).unwrap();
        assert_eq!(
            written.len(),
            labels(path),
            "{camera}: one prediction per sample"
        );
        assert!(
            written.iter().all(|p| (0.5..=1.0).contains(&p.confidence)),
            "{camera}"
        );
    }
    let rrd = dir.join("review.rrd");
    let out = selfsense()
        .arg("review")
        .arg(&sessions[0].0)
        .arg("--model")
        .arg(&run)
        .arg("--save")
        .arg(&rrd)
        .run_ok();
    let expected = format!("{} samples", sessions[0].2);
    assert!(out.stdout.contains(&expected), "{}", out.stdout);
    assert!(std::fs::metadata(&rrd).unwrap().len() > 0);

    // The review window's frame cache decodes the compressed and depth frames.
    for (path, camera, _) in [&sessions[0], &sessions[4], sessions.last().unwrap()] {
        let join = SampleJoin::open(path).unwrap();
        let log_times: Vec<u64> = SampleJoin::open(path)
            .unwrap()
            .map(|s| s.unwrap().image_log_time)
            .collect();
        let mut cache =
            FrameCache::start(path, join.image_topic().unwrap(), log_times, 16, || {}).unwrap();
        let frame = first_frame(&mut cache);
        assert_eq!(
            (frame.width, frame.height),
            (WIDTH as usize, HEIGHT as usize)
        );
        assert_eq!(frame.rgba.len(), frame.width * frame.height * 4);
        let reds: Vec<u8> = frame.rgba.chunks(4).map(|p| p[0]).collect();
        let (lo, hi) = (reds.iter().min().unwrap(), reds.iter().max().unwrap());
        assert!(
            hi - lo > 40,
            "{camera:?}: the frame is not blank ({lo}…{hi})"
        );
    }
}
