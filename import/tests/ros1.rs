//! ROS 1 bags written by an independent writer (the `rosbags` Python
//! package, through `tests/python/foreign_bags.py`) read with [`Ros1Bag`],
//! every message converted with [`Ros1ToCdr`] and decoded with the
//! recorder's decoders, and compared with what the writer says it wrote.

#![allow(
    clippy::unwrap_used,
    clippy::float_cmp,
    reason = "test helpers panic on purpose; values are copied through, so they compare exactly"
)]

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use selfsense_import::ros1::{Ros1Bag, Ros1ToCdr, is_ros1_bag};
use selfsense_import::{Bag, Error, Serialization};
use selfsense_recorder::ros2msg::{
    CameraInfo, CdrReader, CompressedImage, Image, JointState, RosMessage,
};
use serde_json::Value;

const CAMERAS: [&str; 4] = ["zed-ros2", "zed-ros1", "zed-ros1-old", "baxter-head"];

fn python() -> String {
    std::env::var("SELFSENSE_PYTHON").expect(
        "SELFSENSE_PYTHON is not set: run `source scripts/env.sh` first (it names the project's Python)",
    )
}

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/python/foreign_bags.py")
}

/// Writes a ROS 1 bag with the fixture writer; returns it and its expectations.
fn write_bag(dir: &Path, camera: &str, encoding: &str, compression: &str) -> (PathBuf, Value) {
    let out = dir.join(format!("{camera}-{encoding}-{compression}.bag"));
    let output = Command::new(python())
        .arg(script())
        .args([
            "--format",
            "ros1",
            "--camera",
            camera,
            "--encoding",
            encoding,
        ])
        .args([
            "--compression",
            compression,
            "--seconds",
            "1.5",
            "--seed",
            "7",
        ])
        .args(["--width", "40", "--height", "30"])
        .arg(&out)
        .output()
        .expect("the fixture writer runs");
    assert!(
        output.status.success(),
        "foreign_bags.py failed:\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let expected_path = dir.join(format!(
        "{camera}-{encoding}-{compression}.bag.expected.json"
    ));
    let expected: Value =
        serde_json::from_str(&std::fs::read_to_string(expected_path).unwrap()).unwrap();
    (out, expected)
}

fn u64_of(v: &Value) -> u64 {
    v.as_u64()
        .unwrap_or_else(|| panic!("{v} is not an unsigned integer"))
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn strings(v: &Value) -> Vec<String> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_str().unwrap().to_owned())
        .collect()
}

/// Everything one bag is checked for.
fn check_bag(path: &Path, expected: &Value) {
    assert!(is_ros1_bag(path));
    let mut bag = Ros1Bag::open(path).unwrap();
    assert_eq!(bag.format(), "ROS 1 bag");
    assert_eq!(bag.path(), path);

    let expected_topics = expected["topics"].as_object().unwrap();
    let topics = bag.topics().to_vec();
    let mut names: Vec<&str> = topics.iter().map(|t| t.name.as_str()).collect();
    names.sort_unstable();
    let mut expected_names: Vec<&str> = expected_topics.keys().map(String::as_str).collect();
    expected_names.sort_unstable();
    assert_eq!(names, expected_names);
    for topic in &topics {
        let e = &expected_topics[&topic.name];
        assert_eq!(
            topic.type_name,
            e["type"].as_str().unwrap(),
            "{}",
            topic.name
        );
        assert_eq!(topic.serialization, Serialization::Ros1);
        assert_eq!(topic.messages, Some(u64_of(&e["count"])), "{}", topic.name);
        assert!(!topic.definition.is_empty());
    }
    let index = |name: &str| topics.iter().position(|t| t.name == name).unwrap();
    // Two publishers on /tf are two connections: one topic.
    assert_eq!(u64_of(&expected_topics["/tf"]["connections"]), 2);
    assert!(bag.latched(index("/tf_static")));
    assert!(!bag.latched(index("/tf")));

    let converters: Vec<Ros1ToCdr> = topics
        .iter()
        .map(|t| Ros1ToCdr::new(&t.type_name, &t.definition).unwrap())
        .collect();
    for (topic, converter) in topics.iter().zip(&converters) {
        assert_eq!(converter.ros2_type_name(), topic.type_name);
        let schema = converter.ros2_schema();
        assert!(!schema.contains("uint32 seq"), "{schema}");
        if topic.name != "/tf" && topic.name != "/tf_static" {
            assert!(schema.contains(
                "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
            ));
        }
    }

    let image_topic = index(expected["image_topic"].as_str().unwrap());
    let info_topic = index(expected["camera_info_topic"].as_str().unwrap());
    let joints_topic = index("/robot/joint_states");
    let jpeg = expected["encoding"] == "jpeg";
    let e_image = &expected["image"];
    let (width, height) = (
        u64_of(&e_image["width"]) as u32,
        u64_of(&e_image["height"]) as u32,
    );

    let mut counts: HashMap<usize, u64> = HashMap::new();
    let mut first_full: Option<(u64, JointState)> = None;
    let mut full = 0u64;
    let mut gripper = 0u64;
    let mut image_stamps = Vec::new();
    let mut first_image_len = None;
    let mut last_bytes = 0;
    let mut log_times = Vec::new();
    let total = bag.total_bytes();
    let wanted = vec![true; topics.len()];
    bag.read(&wanted, &mut |m| {
        assert!(m.bytes_read >= last_bytes && m.bytes_read <= total);
        last_bytes = m.bytes_read;
        log_times.push(m.log_time_nanos);
        *counts.entry(m.topic).or_default() += 1;
        let cdr = converters[m.topic]
            .convert(m.data)
            .unwrap_or_else(|e| panic!("{}: {e}", topics[m.topic].name));
        if m.topic == joints_topic {
            let js = JointState::from_cdr(&cdr).unwrap();
            js.validate().unwrap();
            // Byte for byte what the recorder writes for the same values.
            assert_eq!(cdr, js.to_cdr());
            if js.name.len() == 17 {
                full += 1;
                if first_full.is_none() {
                    first_full = Some((m.log_time_nanos, js));
                }
            } else {
                assert_eq!(js.name.len(), 2);
                gripper += 1;
            }
        } else if m.topic == image_topic {
            if jpeg {
                let image = CompressedImage::from_cdr(&cdr).unwrap();
                assert_eq!(image.format, e_image["format"].as_str().unwrap());
                assert_eq!(&image.data[..2], &[0xff, 0xd8], "a JPEG starts with SOI");
                assert_eq!(cdr, image.to_cdr());
                image_stamps.push(image.stamp_nanos());
                first_image_len.get_or_insert(image.data.len());
            } else {
                let image = Image::from_cdr(&cdr).unwrap();
                assert_eq!((image.width, image.height), (width, height));
                assert_eq!(image.encoding, "bgr8");
                assert_eq!(image.step, width * 3);
                assert_eq!(image.data.len(), (width * height * 3) as usize);
                assert_eq!(cdr, image.to_cdr());
                image_stamps.push(image.stamp_nanos());
                first_image_len.get_or_insert(image.data.len());
            }
        } else if m.topic == info_topic {
            let info = CameraInfo::from_cdr(&cdr).unwrap();
            let e = &expected["camera_info"];
            assert_eq!((info.width, info.height), (width, height));
            assert_eq!(
                info.distortion_model,
                e["distortion_model"].as_str().unwrap()
            );
            assert_eq!(info.d, f64s(&e["d"]));
            assert_eq!(info.k.to_vec(), f64s(&e["k"]));
            assert_eq!(info.r.to_vec(), f64s(&e["r"]));
            assert_eq!(info.p.to_vec(), f64s(&e["p"]));
            assert_eq!(info.header.frame_id, e_image["frame_id"].as_str().unwrap());
            assert_eq!(cdr, info.to_cdr());
        } else {
            // tf2_msgs/TFMessage: transforms, each header, child, 7 float64.
            let mut r = CdrReader::new(&cdr).unwrap();
            let n = r.u32().unwrap();
            assert!(n == 2 || n == 3, "{n} transforms");
            for _ in 0..n {
                r.i32().unwrap();
                r.u32().unwrap();
                assert!(!r.string().unwrap().is_empty());
                assert!(!r.string().unwrap().is_empty());
                for _ in 0..7 {
                    assert!(r.f64().unwrap().is_finite());
                }
            }
            assert_eq!(r.remaining(), 0);
        }
        Ok(())
    })
    .unwrap();

    for (i, topic) in topics.iter().enumerate() {
        assert_eq!(
            counts.get(&i).copied().unwrap_or(0),
            u64_of(&expected_topics[&topic.name]["count"]),
            "{}",
            topic.name
        );
    }
    assert_eq!(log_times.len() as u64, u64_of(&expected["message_count"]));
    assert!(
        log_times.windows(2).all(|w| w[0] <= w[1]),
        "file order is log-time order here"
    );
    assert_eq!(log_times[0], u64_of(&expected["first_log_time_nanos"]));
    assert_eq!(
        *log_times.last().unwrap(),
        u64_of(&expected["last_log_time_nanos"])
    );
    assert_eq!(full, u64_of(&expected["joint_states"]["full"]));
    assert_eq!(gripper, u64_of(&expected["joint_states"]["gripper"]));

    let (log_time, js) = first_full.unwrap();
    let e = &expected["first_joint_state"];
    assert_eq!(log_time, u64_of(&e["log_time_nanos"]));
    assert_eq!(js.header.stamp.as_nanos(), u64_of(&e["stamp_nanos"]));
    assert_eq!(js.name, strings(&e["name"]));
    assert_eq!(js.name, strings(&expected["joint_states"]["names"]));
    assert_eq!(js.position, f64s(&e["position"]));
    assert_eq!(js.velocity, f64s(&e["velocity"]));
    assert_eq!(js.effort, f64s(&e["effort"]));

    assert_eq!(image_stamps.len() as u64, u64_of(&e_image["count"]));
    assert_eq!(image_stamps[0], u64_of(&e_image["first_stamp_nanos"]));
    assert_eq!(
        *image_stamps.last().unwrap(),
        u64_of(&e_image["last_stamp_nanos"])
    );
    assert_eq!(
        first_image_len.unwrap() as u64,
        u64_of(&e_image["first_data_len"])
    );

    // Only the wanted topic is visited.
    let mut only_joints = vec![false; topics.len()];
    only_joints[joints_topic] = true;
    let mut seen = 0u64;
    bag.read(&only_joints, &mut |m| {
        assert_eq!(m.topic, joints_topic);
        seen += 1;
        Ok(())
    })
    .unwrap();
    assert_eq!(
        seen,
        u64_of(&expected_topics["/robot/joint_states"]["count"])
    );

    // An error from the visitor stops the walk and comes back unchanged.
    let mut visited = 0;
    let err = bag
        .read(&wanted, &mut |_| {
            visited += 1;
            if visited == 5 {
                Err(Error::input(Path::new("stop"), "enough"))
            } else {
                Ok(())
            }
        })
        .unwrap_err();
    assert_eq!(visited, 5);
    assert!(err.to_string().contains("enough"));
}

fn check_compression(compression: &str) {
    let dir = tempfile::tempdir().unwrap();
    for (i, camera) in CAMERAS.iter().enumerate() {
        // Both encodings with every compression, each camera with both.
        let encoding = if (i + compression.len()).is_multiple_of(2) {
            "bgr8"
        } else {
            "jpeg"
        };
        let (path, expected) = write_bag(dir.path(), camera, encoding, compression);
        assert_eq!(expected["compression"], compression);
        check_bag(&path, &expected);
    }
}

#[test]
fn uncompressed_bags_read_and_convert() {
    check_compression("none");
}

#[test]
fn bz2_bags_read_and_convert() {
    check_compression("bz2");
}

#[test]
fn lz4_bags_read_and_convert() {
    check_compression("lz4");
}

fn open_error(path: &Path) -> String {
    match Ros1Bag::open(path) {
        Ok(_) => panic!("{} opened", path.display()),
        Err(e) => {
            let text = e.to_string();
            assert!(text.contains(&path.display().to_string()), "{text}");
            text
        }
    }
}

/// Offset of the bag header's `index_pos` value.
fn index_pos_offset(bytes: &[u8]) -> usize {
    let needle = b"index_pos=";
    bytes[..4096]
        .windows(needle.len())
        .position(|w| w == needle)
        .unwrap()
        + needle.len()
}

#[test]
fn a_file_that_is_not_a_bag_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("notes.bag");
    std::fs::write(&path, "these are not the bytes of a bag\n").unwrap();
    assert!(!is_ros1_bag(&path));
    assert!(open_error(&path).contains("not a ROS 1 bag"));
    let empty = dir.path().join("empty.bag");
    std::fs::write(&empty, "").unwrap();
    assert!(!is_ros1_bag(&empty));
    assert!(open_error(&empty).contains("not a ROS 1 bag"));
    assert!(!is_ros1_bag(&dir.path().join("missing.bag")));
    assert!(matches!(
        Ros1Bag::open(&dir.path().join("missing.bag")),
        Err(Error::Io { .. })
    ));
}

#[test]
fn truncated_and_unclosed_bags_are_refused_with_reindex_advice() {
    let dir = tempfile::tempdir().unwrap();
    let (path, _) = write_bag(dir.path(), "zed-ros1", "bgr8", "lz4");
    let bytes = std::fs::read(&path).unwrap();

    let half = dir.path().join("half.bag");
    std::fs::write(&half, &bytes[..bytes.len() / 2]).unwrap();
    assert!(is_ros1_bag(&half));
    let err = open_error(&half);
    assert!(
        err.contains("truncated") && err.contains("rosbag reindex"),
        "{err}"
    );

    let at = index_pos_offset(&bytes);
    let mut unclosed = bytes.clone();
    unclosed[at..at + 8].copy_from_slice(&0u64.to_le_bytes());
    let unclosed_path = dir.path().join("unclosed.bag");
    std::fs::write(&unclosed_path, &unclosed).unwrap();
    let err = open_error(&unclosed_path);
    assert!(
        err.contains("not closed") && err.contains("rosbag reindex"),
        "{err}"
    );

    let mut beyond = bytes.clone();
    beyond[at..at + 8].copy_from_slice(&(bytes.len() as u64 + 1).to_le_bytes());
    let beyond_path = dir.path().join("beyond.bag");
    std::fs::write(&beyond_path, &beyond).unwrap();
    let err = open_error(&beyond_path);
    assert!(err.contains("truncated"), "{err}");

    // Cut inside the index section: its last record is incomplete.
    let cut = dir.path().join("cut-index.bag");
    std::fs::write(&cut, &bytes[..bytes.len() - 10]).unwrap();
    let err = open_error(&cut);
    assert!(err.contains("rosbag reindex"), "{err}");
}

#[test]
fn damaged_bags_give_errors_not_panics() {
    let dir = tempfile::tempdir().unwrap();
    for compression in ["none", "bz2", "lz4"] {
        let (path, _) = write_bag(dir.path(), "baxter-head", "jpeg", compression);
        let bytes = std::fs::read(&path).unwrap();
        let damaged = dir.path().join(format!("damaged-{compression}.bag"));
        let mut failures = 0;
        for step in 0..97 {
            let at = 13 + (bytes.len() - 29) * step / 97;
            let mut copy = bytes.clone();
            for b in &mut copy[at..at + 16] {
                *b ^= 0xa5;
            }
            std::fs::write(&damaged, &copy).unwrap();
            let outcome = Ros1Bag::open(&damaged).and_then(|mut bag| {
                let converters: Vec<Option<Ros1ToCdr>> = bag
                    .topics()
                    .iter()
                    .map(|t| Ros1ToCdr::new(&t.type_name, &t.definition).ok())
                    .collect();
                let wanted = vec![true; bag.topics().len()];
                bag.read(&wanted, &mut |m| {
                    if let Some(c) = &converters[m.topic] {
                        // A damaged payload is an error, never a panic.
                        drop(c.convert(m.data));
                    }
                    Ok(())
                })
            });
            if let Err(e) = outcome {
                failures += 1;
                assert!(e.to_string().contains("damaged-"), "{e}");
            }
        }
        assert!(
            failures > 0,
            "no damage was noticed in the {compression} bag"
        );
    }
}
