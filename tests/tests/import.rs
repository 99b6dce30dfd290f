//! `selfsense import`: recordings written by `rosbags` (ROS 1 bags, rosbag2
//! bags with MCAP and sqlite3 storage) become sessions that an independent
//! reader decodes whole and that every later stage takes; bad recordings
//! get a clear error and leave nothing behind.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use std::fmt::Write as _;

use std::path::{Path, PathBuf};

use selfsense_tests::{Output, TestDir, python, python_script, selfsense};
use serde_json::Value;

/// Writes a recording with the independent writer; returns it and what it holds.
fn foreign(dir: &TestDir, name: &str, args: &[&str]) -> (PathBuf, Value) {
    let out = dir.join(name);
    let _ = python()
        .arg(python_script("foreign_bags.py"))
        .args(args)
        .arg(&out)
        .run_ok();
    let expected = PathBuf::from(format!("{}.expected.json", out.display()));
    let facts: Value = serde_json::from_str(&std::fs::read_to_string(&expected).unwrap()).unwrap();
    (out, facts)
}

fn import(input: &Path, output: &Path, extra: &[&str]) -> Output {
    selfsense()
        .arg("import")
        .arg(input)
        .args(["--scene", "lab_bench", "--class", "self", "--quiet", "-o"])
        .arg(output)
        .args(extra)
        .run_ok()
}

/// Every message of `session`, decoded by mcap-ros2-support from the
/// session's own schemas: per topic the count and the schema name, and the
/// joint states and images in full.
fn decode_all(session: &Path) -> Value {
    const SCRIPT: &str = r#"
import json, sys
from collections import Counter, defaultdict
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
counts, types, meta = Counter(), {}, {}
joints, images, tf = [], [], 0
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    for m in reader.iter_metadata():
        meta[m.name] = dict(m.metadata)
    for schema, channel, message, decoded in reader.iter_decoded_messages():
        counts[channel.topic] += 1
        types[channel.topic] = schema.name
        if schema.name == "sensor_msgs/msg/JointState" and len(decoded.name) == 17 and not joints:
            joints.append({"name": list(decoded.name), "position": list(decoded.position),
                           "velocity": list(decoded.velocity), "effort": list(decoded.effort),
                           "stamp": decoded.header.stamp.sec * 10**9 + decoded.header.stamp.nanosec})
        if schema.name in ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage") and not images:
            images.append({"len": len(decoded.data), "frame_id": decoded.header.frame_id})
        if schema.name == "tf2_msgs/msg/TFMessage":
            tf += len(decoded.transforms)
print(json.dumps({"counts": counts, "types": types, "meta": meta, "joints": joints,
                  "images": images, "transforms": tf}))
"#;
    let out = python().arg("-c").arg(SCRIPT).arg(session).run_ok();
    serde_json::from_str(&out.stdout).expect("the reader prints JSON")
}

/// The checks every imported fixture must pass.
fn check_import(bag: &Path, facts: &Value, session: &Path, summary: &str) {
    let decoded = decode_all(session);
    let image_topic = facts["image_topic"].as_str().unwrap();
    let image_count = facts["image"]["count"].as_u64().unwrap();
    assert_eq!(
        decoded["counts"][image_topic].as_u64(),
        Some(image_count),
        "{decoded}"
    );
    let joint_count = facts["topics"]["/robot/joint_states"]["count"]
        .as_u64()
        .unwrap();
    assert_eq!(
        decoded["counts"]["/robot/joint_states"].as_u64(),
        Some(joint_count)
    );
    // Every image pairs with a joint state: 100 Hz joints, 20 ms tolerance.
    assert_eq!(
        decoded["counts"]["/selfsense/samples"].as_u64(),
        Some(image_count),
        "{summary}"
    );
    // The other topics came along and decode from their own schemas.
    for topic in ["/tf", "/tf_static"] {
        assert_eq!(
            decoded["counts"][topic].as_u64(),
            facts["topics"][topic]["count"].as_u64(),
            "{topic}: {decoded}"
        );
        assert_eq!(decoded["types"][topic], "tf2_msgs/msg/TFMessage");
    }
    assert!(decoded["transforms"].as_u64().unwrap() > 0);
    // The calibration sits beside the camera, where readers look for it.
    let info_topic = selfsense_recorder::topics::camera_info_topic(image_topic);
    assert_eq!(
        decoded["counts"][info_topic.as_str()].as_u64(),
        facts["camera_info"]["count"].as_u64(),
        "{info_topic}: {decoded}"
    );
    let first = &facts["first_joint_state"];
    let joints = &decoded["joints"][0];
    assert_eq!(joints["name"], first["name"]);
    assert_eq!(joints["position"], first["position"]);
    assert_eq!(joints["effort"], first["effort"]);
    assert_eq!(joints["stamp"], first["stamp_nanos"]);
    assert_eq!(
        decoded["images"][0]["len"],
        facts["image"]["first_data_len"]
    );
    let session_meta = &decoded["meta"]["selfsense.session"];
    assert_eq!(session_meta["scene"], "lab_bench");
    assert_eq!(session_meta["meta.source"], "import");
    assert_eq!(
        session_meta["meta.import.from"],
        bag.file_name().unwrap().to_str().unwrap()
    );
    assert!(
        summary.contains(&format!(
            "{image_count} synchronised samples (0 images unpaired)"
        )),
        "{summary}"
    );
}

#[test]
fn ros1_bags_of_every_chunk_compression_and_camera_import_whole() {
    let dir = TestDir::new();
    for (camera, encoding, compression) in [
        ("baxter-head", "bgr8", "none"),
        ("zed-ros1", "jpeg", "bz2"),
        ("zed-ros1-old", "bgr8", "lz4"),
    ] {
        let name = format!("{camera}-{compression}.bag");
        let (bag, facts) = foreign(
            &dir,
            &name,
            &[
                "--format",
                "ros1",
                "--camera",
                camera,
                "--encoding",
                encoding,
                "--compression",
                compression,
            ],
        );
        let before = std::fs::read(&bag).unwrap();
        let session = dir.join(&format!("{camera}-{compression}.mcap"));
        let out = import(&bag, &session, &[]);
        assert!(
            out.stdout.contains(&format!("set-up {camera}")),
            "recognised as {camera}: {}",
            out.stdout
        );
        check_import(&bag, &facts, &session, &out.stdout);
        assert_eq!(std::fs::read(&bag).unwrap(), before, "the bag is only read");
        // The built-in camera model is the ZED's: another camera is told
        // to bring its own mount before labelling.
        assert_eq!(
            out.stderr
                .contains("give this camera's model and mount with --camera FILE"),
            camera == "baxter-head",
            "{}",
            out.stderr
        );
    }
}

#[test]
fn rosbag2_bags_in_mcap_and_sqlite3_and_a_bare_mcap_import_whole() {
    let dir = TestDir::new();
    for (format, encoding) in [("rosbag2-mcap", "jpeg"), ("rosbag2-sqlite3", "bgr8")] {
        let (bag, facts) = foreign(
            &dir,
            format,
            &[
                "--format",
                format,
                "--camera",
                "zed-ros2",
                "--encoding",
                encoding,
            ],
        );
        let session = dir.join(&format!("{format}.mcap"));
        let out = import(&bag, &session, &[]);
        assert!(out.stdout.contains("set-up zed-ros2"), "{}", out.stdout);
        check_import(&bag, &facts, &session, &out.stdout);
        if format == "rosbag2-mcap" {
            let file = std::fs::read_dir(&bag)
                .unwrap()
                .map(|e| e.unwrap().path())
                .find(|p| p.extension().is_some_and(|e| e == "mcap"))
                .expect("the bag holds an .mcap");
            let bare = dir.join("bare.mcap");
            let out = import(&file, &bare, &[]);
            check_import(&file, &facts, &bare, &out.stdout);
        }
    }
}

#[test]
fn an_imported_session_goes_through_labels_a_dataset_training_and_inference() {
    let dir = TestDir::new();
    let mut sessions = Vec::new();
    for (i, (scene, encoding)) in [("bench_a", "jpeg"), ("bench_b", "bgr8")]
        .iter()
        .enumerate()
    {
        let (bag, _) = foreign(
            &dir,
            &format!("{scene}.bag"),
            &[
                "--format",
                "ros1",
                "--camera",
                "zed-ros1",
                "--encoding",
                encoding,
                "--seconds",
                "4",
                "--width",
                "128",
                "--height",
                "72",
                "--seed",
                &(i + 3).to_string(),
            ],
        );
        let session = dir.join(&format!("{scene}.mcap"));
        let _ = selfsense()
            .arg("import")
            .arg(&bag)
            .args(["--scene", scene, "--class", "from-labels", "--quiet", "-o"])
            .arg(&session)
            .run_ok();
        let _ = selfsense()
            .arg("label")
            .arg(&session)
            .arg("--auto")
            .run_ok();
        // The writer's joint values keep the arms out of view, so every
        // automatic label is environment; a person marks every other
        // sample self, as in the review window, through a label file.
        let exported = dir.join(&format!("{scene}.csv"));
        let _ = selfsense()
            .arg("label")
            .arg(&session)
            .arg("--export")
            .arg(&exported)
            .run_ok();
        let text = std::fs::read_to_string(&exported).unwrap();
        let mut lines = text.lines();
        let mut reviewed = format!("{}\n", lines.next().unwrap());
        for (n, line) in lines.enumerate() {
            let stamp = line.split(',').next().unwrap();
            if n % 2 == 0 {
                writeln!(reviewed, "{stamp},self,1.0,manual,true,true,").unwrap();
            } else {
                reviewed.push_str(line);
                reviewed.push('\n');
            }
        }
        let reviewed_path = dir.join(&format!("{scene}-reviewed.csv"));
        std::fs::write(&reviewed_path, reviewed).unwrap();
        let _ = selfsense()
            .arg("label")
            .arg(&session)
            .arg("--import")
            .arg(&reviewed_path)
            .run_ok();
        sessions.push(session);
    }
    let dataset = dir.join("dataset");
    let out = selfsense()
        .arg("dataset")
        .args(&sessions)
        .args(["--size", "32", "--split", "random", "-o"])
        .arg(&dataset)
        .run_ok();
    assert!(out.stdout.contains("random split"), "{}", out.stdout);
    assert!(out.stdout.contains(": case1"), "{}", out.stdout);
    let manifest = std::fs::read_to_string(dataset.join("manifest.json")).unwrap();
    assert!(manifest.contains("\"scene\": \"bench_a\""), "{manifest}");
    let run = dir.join("run");
    let _ = selfsense()
        .arg("train")
        .arg(&dataset)
        .args(["--epochs", "1", "--batch-size", "8", "--cpu", "-o"])
        .arg(&run)
        .run_ok();
    let predictions = dir.join("predictions.csv");
    let rrd = dir.join("predictions.rrd");
    let _ = selfsense()
        .arg("infer")
        .arg("--model")
        .arg(&run)
        .args(["--source", "mcap"])
        .arg(&sessions[0])
        .args(["--as-fast-as-possible", "--viewer", "none", "--predictions"])
        .arg(&predictions)
        .arg("--save")
        .arg(&rrd)
        .run_ok();
    let rows = std::fs::read_to_string(&predictions).unwrap();
    let decoded = decode_all(&sessions[0]);
    let samples = decoded["counts"]["/selfsense/samples"].as_u64().unwrap();
    assert_eq!(
        rows.lines().count() as u64,
        samples + 1,
        "a prediction per sample, after the header: {rows}"
    );
    // The recording Rerun saved opens in Rerun's own tooling.
    let out = selfsense_tests::rerun_cli()
        .args(["rrd", "stats"])
        .arg(&rrd)
        .run_ok();
    assert!(!out.stdout.is_empty() || !out.stderr.is_empty());
}

fn refused(input: &Path, output: &Path, extra: &[&str], code: i32) -> String {
    let out = selfsense()
        .arg("import")
        .arg(input)
        .args(["--scene", "lab_bench", "--class", "self", "--quiet", "-o"])
        .arg(output)
        .args(extra)
        .run_expecting(code);
    assert!(!out.stderr.contains("panicked"), "{}", out.stderr);
    assert!(!output.exists(), "nothing at {}", output.display());
    let dir = output.parent().unwrap();
    let partial: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".partial"))
        .collect();
    assert!(partial.is_empty(), "left behind: {partial:?}");
    out.stderr
}

#[test]
fn bad_recordings_are_refused_with_what_to_do_and_nothing_written() {
    let dir = TestDir::new();
    let out_dir = dir.join("out");
    std::fs::create_dir(&out_dir).unwrap();
    let session = out_dir.join("s.mcap");

    let junk = dir.join("notes.txt");
    std::fs::write(&junk, "not a recording at all\n").unwrap();
    let e = refused(&junk, &session, &[], 1);
    assert!(e.contains("neither a ROS 1 bag"), "{e}");
    assert!(e.contains("notes.txt"), "{e}");

    let (bag, _) = foreign(
        &dir,
        "good.bag",
        &[
            "--format",
            "ros1",
            "--camera",
            "baxter-head",
            "--encoding",
            "bgr8",
        ],
    );
    let bytes = std::fs::read(&bag).unwrap();
    let cut = dir.join("cut.bag");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let e = refused(&cut, &session, &[], 1);
    assert!(e.contains("rosbag reindex"), "{e}");
    assert!(e.contains("cut.bag"), "{e}");

    let e = refused(&bag, &session, &["--image-topic", "/nope/image"], 1);
    assert!(e.contains("has no topic /nope/image"), "{e}");
    assert!(
        e.contains("/cameras/head_camera/image"),
        "lists the image topics: {e}"
    );

    let e = refused(&bag, &session, &["--joint-topic", "/robot/nothing"], 1);
    assert!(e.contains("no joint-state topic /robot/nothing"), "{e}");

    let e = refused(&bag, &session, &["--preset", "kinect"], 2);
    assert!(e.contains("baxter-head"), "lists the presets: {e}");

    // A camera that is neither a preset's nor named.
    let (other, _) = foreign(
        &dir,
        "other.bag",
        &[
            "--format",
            "ros1",
            "--camera",
            "baxter-head",
            "--encoding",
            "bgr8",
        ],
    );
    let e = refused(&other, &session, &["--preset", "zed-ros1"], 1);
    assert!(
        e.contains("has none of preset zed-ros1's image topics"),
        "{e}"
    );

    // Images whose data does not fill their size, and joints of another robot.
    let broken = dir.join("broken.bag");
    let _ = python().arg("-c").arg(BROKEN_BAG).arg(&broken).run_ok();
    let e = refused(
        &broken,
        &session,
        &[
            "--image-topic",
            "/cam/image",
            "--intrinsics",
            "500,500,32,24",
        ],
        1,
    );
    assert!(e.contains("topic /cam/image"), "{e}");
    assert!(e.contains("--skip-malformed"), "{e}");
    let e = refused(
        &broken,
        &session,
        &[
            "--image-topic",
            "/cam/image",
            "--joint-topic",
            "/other/joint_states",
            "--intrinsics",
            "500,500,32,24",
            "--skip-malformed",
        ],
        1,
    );
    assert!(e.contains("--robot"), "{e}");
    assert!(e.contains("head_pan"), "names the missing joints: {e}");

    // No calibration and none given.
    let e = refused(&broken, &session, &["--image-topic", "/cam/image"], 1);
    assert!(e.contains("--intrinsics"), "{e}");

    // An existing output is never replaced.
    std::fs::write(&session, b"mine").unwrap();
    let out = selfsense()
        .arg("import")
        .arg(&bag)
        .args(["--scene", "x", "--class", "self", "--quiet", "-o"])
        .arg(&session)
        .run_expecting(1);
    assert!(out.stderr.contains("already exists"), "{}", out.stderr);
    assert_eq!(std::fs::read(&session).unwrap(), b"mine");
}

/// A ROS 1 bag (written by rosbags) with a camera whose images are a row
/// short, and joint states of a robot that is not Baxter.
const BROKEN_BAG: &str = r#"
import sys
import numpy as np
from pathlib import Path
from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_typestore
ts = get_typestore(Stores.ROS1_NOETIC)
Image = ts.types["sensor_msgs/msg/Image"]
JointState = ts.types["sensor_msgs/msg/JointState"]
Header = ts.types["std_msgs/msg/Header"]
Time = ts.types["builtin_interfaces/msg/Time"]
with Writer(Path(sys.argv[1])) as w:
    cam = w.add_connection("/cam/image", Image.__msgtype__, typestore=ts)
    good = w.add_connection("/robot/joint_states", JointState.__msgtype__, typestore=ts)
    other = w.add_connection("/other/joint_states", JointState.__msgtype__, typestore=ts)
    for i in range(20):
        t = 1_700_000_000_000_000_000 + i * 10_000_000
        h = Header(seq=i, stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id="cam")
        names = ["head_nod", "head_pan", "left_e0", "left_e1", "left_s0", "left_s1", "left_w0", "left_w1", "left_w2",
                 "right_e0", "right_e1", "right_s0", "right_s1", "right_w0", "right_w1", "right_w2", "torso_t0"]
        z = np.zeros(17, dtype=np.float64)
        w.write(good, t, ts.serialize_ros1(JointState(header=h, name=names, position=z, velocity=z, effort=z), JointState.__msgtype__))
        ur5 = ["shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3"] * 3
        w.write(other, t, ts.serialize_ros1(JointState(header=h, name=ur5, position=np.zeros(18), velocity=np.zeros(18), effort=np.zeros(18)), JointState.__msgtype__))
        if i % 5 == 0:
            img = Image(header=h, height=48, width=64, encoding="bgr8", is_bigendian=0, step=192,
                        data=np.zeros(192 * 47, dtype=np.uint8))
            w.write(cam, t, ts.serialize_ros1(img, Image.__msgtype__))
"#;

#[test]
fn the_authors_layout_imports_as_labelled_sessions_that_build_a_dataset() {
    let dir = TestDir::new();
    let layout = dir.join("layout");
    let _ = python()
        .arg(python_script("reference_layout.py"))
        .arg(&layout)
        .run_ok();
    let sessions = dir.join("sessions");
    std::fs::create_dir(&sessions).unwrap();
    let out = selfsense()
        .arg("import")
        .arg(layout.join("20190925"))
        .args(["--layout", "reference", "--quiet", "-o"])
        .arg(&sessions)
        .run_ok();
    assert!(out.stdout.contains("labelled sessions"), "{}", out.stdout);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&sessions)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    files.sort();
    let names: Vec<String> = files
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        [
            "front_computers_environment.mcap",
            "front_computers_self.mcap",
            "in_lab_environment.mcap",
            "in_lab_self.mcap"
        ]
    );
    // The folder's class is every sample's label.
    for file in &files {
        let csv = dir.join("labels.csv");
        let _ = std::fs::remove_file(&csv);
        let _ = selfsense()
            .arg("label")
            .arg(file)
            .arg("--export")
            .arg(&csv)
            .run_ok();
        let text = std::fs::read_to_string(&csv).unwrap();
        let want = if file.to_string_lossy().ends_with("_self.mcap") {
            "self"
        } else {
            "environment"
        };
        let rows: Vec<&str> = text.lines().skip(1).collect();
        assert!(!rows.is_empty(), "{}", file.display());
        assert!(
            rows.iter()
                .all(|r| r.split(',').nth(1) == Some(want) && r.contains(",imported,")),
            "{}: {text}",
            file.display()
        );
    }
    let dataset = dir.join("dataset");
    let out = selfsense()
        .arg("dataset")
        .args(&files)
        .args(["--size", "32", "--split", "random", "-o"])
        .arg(&dataset)
        .run_ok();
    assert!(out.stdout.contains(": case1"), "{}", out.stdout);
    let manifest = std::fs::read_to_string(dataset.join("manifest.json")).unwrap();
    assert!(
        manifest.contains("\"scene\": \"front_computers\""),
        "{manifest}"
    );
    // A second import into the same place replaces nothing.
    let again = selfsense()
        .arg("import")
        .arg(layout.join("20190925"))
        .args(["--layout", "reference", "--quiet", "-o"])
        .arg(&sessions)
        .run_expecting(1);
    assert!(again.stderr.contains("exists"), "{}", again.stderr);
    // Bag flags are for bags.
    let wrong = selfsense()
        .arg("import")
        .arg(layout.join("20190925"))
        .args(["--layout", "reference", "--preset", "zed-ros1", "-o"])
        .arg(&sessions)
        .run_expecting(2);
    assert!(wrong.stderr.contains("--preset"), "{}", wrong.stderr);
}
