//! Files written by the session writer are read back by three
//! independent readers: `mcap-ros2-support`, `rosbags`, and Rerun's importer.

#![allow(
    clippy::unwrap_used,
    clippy::float_cmp,
    reason = "test helpers panic on purpose; exact floats are expected"
)]

use selfsense_recorder::session::ChunkCompression;
use selfsense_tests::fixtures::{self, FixtureFacts};
use selfsense_tests::{TestDir, python, python_script, rerun_cli};
use serde_json::Value;

fn crc32(bytes: &[u8]) -> u32 {
    // Bitwise CRC-32 (IEEE), the same as Python's zlib.crc32.
    let mut crc = !0u32;
    for &b in bytes {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 == 1 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

fn check_summary(summary: &Value, facts: &FixtureFacts) {
    let counts = &summary["counts"];
    assert_eq!(counts["/zed/zed_node/left/image_rect_color"], facts.images);
    assert_eq!(
        counts["/robot/joint_states"],
        facts.joint_states + facts.gripper_states
    );
    assert_eq!(counts["/zed/zed_node/left/camera_info"], 1);
    assert_eq!(counts["/selfsense/samples"], facts.samples);

    let images = summary["images"].as_array().unwrap();
    assert_eq!(images.len(), facts.images);
    for (n, image) in images.iter().enumerate() {
        let len = (facts.width * facts.height * 4) as usize;
        let expected: Vec<u8> = (0..len).map(|i| fixtures::pattern_byte(n, i)).collect();
        assert_eq!(image["width"], facts.width);
        assert_eq!(image["height"], facts.height);
        assert_eq!(image["encoding"], "bgra8");
        assert_eq!(image["step"], facts.width * 4);
        assert_eq!(image["len"], len);
        assert_eq!(image["crc32"], crc32(&expected), "pixels of image {n}");
        assert_eq!(image["frame_id"], "zed_left_camera_optical_frame");
        assert_eq!(
            image["stamp"],
            fixtures::START_NANOS + n as u64 * 100_000_000 + 1_000
        );
    }

    let joints = summary["joints"].as_array().unwrap();
    let full: Vec<&Value> = joints
        .iter()
        .filter(|j| j["name"].as_array().unwrap().len() == 17)
        .collect();
    assert_eq!(full.len(), facts.joint_states);
    for (n, js) in full.iter().enumerate() {
        assert_eq!(js["name"][0], "head_nod");
        assert_eq!(js["name"][16], "torso_t0");
        for j in 0..17 {
            let got = js["position"][j].as_f64().unwrap();
            assert!(
                (got - fixtures::joint_position(n, j)).abs() < 1e-15,
                "joint {j} of message {n}"
            );
            assert_eq!(js["effort"][j].as_f64().unwrap(), -(j as f64));
        }
    }
    let grippers = joints.len() - full.len();
    assert_eq!(grippers, facts.gripper_states);

    let samples = summary["samples"].as_array().unwrap();
    assert_eq!(samples.len(), facts.samples);
    assert!(
        samples.iter().all(|s| s["skew_nanos"] == -1_000),
        "{samples:?}"
    );
}

fn read_with(reader: &str, compression: ChunkCompression) {
    read_with_threads(reader, compression, 0);
}

fn read_with_threads(reader: &str, compression: ChunkCompression, threads: usize) {
    let dir = TestDir::new();
    let path = dir.join("session.mcap");
    let facts = fixtures::write_reference_session_with(&path, compression, threads);
    let out = python()
        .arg(python_script("read_session.py"))
        .arg(reader)
        .arg(&path)
        .run_ok();
    let summary: Value = serde_json::from_str(&out.stdout).expect("reader prints JSON");
    check_summary(&summary, &facts);
}

#[test]
fn mcap_ros2_support_decodes_every_message() {
    read_with("mcap-ros2", ChunkCompression::Zstd);
    read_with("mcap-ros2", ChunkCompression::None);
}

#[test]
fn rosbags_any_reader_deserialises_every_message() {
    read_with("rosbags", ChunkCompression::Lz4);
    read_with("rosbags", ChunkCompression::Zstd);
}

#[test]
fn chunks_compressed_on_a_pool_read_back_with_every_reader() {
    for compression in [ChunkCompression::Lz4, ChunkCompression::Zstd] {
        read_with_threads("mcap-ros2", compression, 3);
        read_with_threads("rosbags", compression, 2);
    }
}

#[test]
fn rerun_importer_converts_and_verifies() {
    let dir = TestDir::new();
    let path = dir.join("session.mcap");
    let _ = fixtures::write_reference_session(&path, ChunkCompression::Zstd);
    let rrd = dir.join("session.rrd");
    let _ = rerun_cli()
        .args(["mcap", "convert"])
        .arg(&path)
        .arg("-o")
        .arg(&rrd)
        .run_ok();
    let _ = rerun_cli().args(["rrd", "verify"]).arg(&rrd).run_ok();
    let printed = rerun_cli().args(["rrd", "print"]).arg(&rrd).run_ok().stdout;
    let entities = rrd_entities(&printed);
    let image = entities
        .get("/zed/zed_node/left/image_rect_color")
        .unwrap_or_else(|| panic!("no image entity in {entities:?}"));
    assert!(
        image.iter().any(|c| c == "Image:buffer"),
        "image entity holds no image: {image:?}"
    );
    let positions = entities
        .get("/robot/joint_states/position")
        .unwrap_or_else(|| panic!("no joint positions in {entities:?}"));
    assert!(
        positions.iter().any(|c| c == "Scalars:scalars"),
        "joint positions are not scalars: {positions:?}"
    );
}

/// Entity path → data columns, from `rerun rrd print`'s chunk lines
/// (`Chunk(..) with N rows (..) - /entity - data columns: [A:b C:d]`).
fn rrd_entities(printed: &str) -> std::collections::BTreeMap<String, Vec<String>> {
    let mut out = std::collections::BTreeMap::<String, Vec<String>>::new();
    for line in printed.lines().filter(|l| l.starts_with("Chunk(")) {
        let Some((head, columns)) = line.split_once(" - data columns: [") else {
            continue;
        };
        let Some((_, entity)) = head.rsplit_once(" - ") else {
            continue;
        };
        out.entry(entity.to_owned()).or_default().extend(
            columns
                .trim_end_matches(']')
                .split_whitespace()
                .map(str::to_owned),
        );
    }
    out
}
