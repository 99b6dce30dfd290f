//! `info` and `recover` on recordings selfsense did not write: rosbag2 bags
//! written by the `rosbags` package (`tests/python/foreign_bags.py`), bag
//! directories, several files at once, a ROS 1 bag; and rates of messages
//! that all share one time.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use std::path::{Path, PathBuf};

use selfsense_recorder::ros2msg::{Header, JointState};
use selfsense_recorder::session::{
    ChunkCompression, SessionClass, SessionDescription, SessionWriter, WriterOptions,
};
use selfsense_tests::fixtures::write_reference_session;
use selfsense_tests::{TestDir, python, python_script, selfsense};
use serde_json::Value;

/// Writes a recording with `foreign_bags.py --format FORMAT` at `out`;
/// returns what the script says it holds.
fn foreign_bag(out: &Path, format: &str) -> Value {
    let camera = if format == "ros1" {
        "zed-ros1"
    } else {
        "zed-ros2"
    };
    let _ = python()
        .arg(python_script("foreign_bags.py"))
        .args(["--format", format, "--camera", camera, "--encoding", "bgr8"])
        .arg(out)
        .run_ok();
    let expected = out.with_file_name(format!(
        "{}.expected.json",
        out.file_name().unwrap().to_string_lossy()
    ));
    serde_json::from_str(&std::fs::read_to_string(expected).unwrap()).unwrap()
}

/// `nanos` as UTC in ISO 8601, by Python's own calendar (not selfsense's).
fn python_iso8601(nanos: u64) -> String {
    let out = python()
        .args([
            "-c",
            "import datetime, sys; n = int(sys.argv[1]); \
             t = datetime.datetime.fromtimestamp(n // 10**9, tz=datetime.timezone.utc); \
             print(t.strftime('%Y-%m-%dT%H:%M:%S') + f'.{n % 10**9:09d}Z')",
        ])
        .arg(nanos.to_string())
        .run_ok();
    out.stdout.trim().to_owned()
}

fn json(stdout: &str) -> Value {
    serde_json::from_str(stdout).unwrap_or_else(|e| panic!("{e}: {stdout}"))
}

fn channel<'a>(overview: &'a Value, topic: &str) -> &'a Value {
    overview["channels"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["topic"] == topic)
        .unwrap_or_else(|| panic!("no channel {topic} in {overview}"))
}

/// A rosbag2 MCAP from another writer: its wall-clock start and end are the
/// writer's first and last log times, every topic and count is shown, a
/// topic with one message has no rate, and it is said to be foreign (with
/// the import command), not "not closed by the recorder".
#[test]
fn info_shows_a_rosbag2_mcap_written_by_rosbags() {
    let dir = TestDir::new();
    let bag = dir.join("bag");
    let expected = foreign_bag(&bag, "rosbag2-mcap");
    let file = bag.join("bag.mcap");
    assert!(
        file.is_file(),
        "rosbags names the storage file after the bag"
    );

    let overview = json(
        &selfsense()
            .arg("info")
            .arg(&file)
            .arg("--json")
            .run_ok()
            .stdout,
    );
    assert!(overview.is_object(), "one file, one object: {overview}");
    let first = expected["first_log_time_nanos"].as_u64().unwrap();
    let last = expected["last_log_time_nanos"].as_u64().unwrap();
    assert_eq!(overview["start_time_nanos"], first);
    assert_eq!(overview["end_time_nanos"], last);
    assert_eq!(overview["start_time"], python_iso8601(first).as_str());
    assert_eq!(overview["end_time"], python_iso8601(last).as_str());
    assert_eq!(overview["message_count"], expected["message_count"]);
    assert!(overview["description"].is_null());
    for (topic, facts) in expected["topics"].as_object().unwrap() {
        let c = channel(&overview, topic);
        assert_eq!(c["count"], facts["count"], "{topic}");
        assert_eq!(c["schema_name"], facts["type"], "{topic}");
        assert_eq!(
            c["has_definition"], true,
            "rosbags stores definitions: {topic}"
        );
    }
    assert!(
        channel(&overview, "/tf_static")["rate_hz"].is_null(),
        "one message has no rate"
    );
    let joints = channel(&overview, "/robot/joint_states")["rate_hz"]
        .as_f64()
        .unwrap();
    assert!((100.0..150.0).contains(&joints), "{joints}");

    let text = selfsense().arg("info").arg(&file).run_ok().stdout;
    assert!(
        text.contains(&format!("start:     {}", python_iso8601(first)))
            && text.contains(&format!("end:       {}", python_iso8601(last))),
        "{text}"
    );
    assert!(text.contains("not recorded by selfsense"), "{text}");
    assert!(
        text.contains(&format!("selfsense import {}", file.display())),
        "{text}"
    );
    assert!(!text.contains("not closed by the recorder"), "{text}");
    let tf_static = text.lines().find(|l| l.contains("/tf_static")).unwrap();
    assert!(tf_static.contains('\u{2013}'), "no rate: {tf_static}");
}

/// Our own file cut before its summary still says the recorder did not
/// close it; a foreign one does not.
#[test]
fn info_keeps_not_closed_for_our_own_unfinished_files() {
    let dir = TestDir::new();
    let path = dir.join("cut.mcap");
    let _facts = write_reference_session(&path, ChunkCompression::None);
    let len = std::fs::metadata(&path).unwrap().len();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&path)
        .unwrap()
        .set_len(len * 6 / 10)
        .unwrap();
    let text = selfsense().arg("info").arg(&path).run_ok().stdout;
    assert!(text.contains("file not closed by the recorder"), "{text}");
    assert!(!text.contains("not recorded by selfsense"), "{text}");
}

/// Files and bag directories together: one JSON object per file, a bag's
/// files in its metadata.yaml's order (sorted without one), an sqlite3 bag
/// pointed to `import` with exit code 1 while the rest are still shown.
#[test]
fn info_takes_several_files_and_bag_directories() {
    let dir = TestDir::new();
    let session = dir.join("session.mcap");
    let _facts = write_reference_session(&session, ChunkCompression::Zstd);
    let mcap_bag = dir.join("mcap_bag");
    let _expected = foreign_bag(&mcap_bag, "rosbag2-mcap");
    let sqlite_bag = dir.join("sqlite_bag");
    let _expected = foreign_bag(&sqlite_bag, "rosbag2-sqlite3");

    // A split bag whose metadata lists its files out of name order.
    let split = dir.join("split");
    std::fs::create_dir(&split).unwrap();
    std::fs::copy(mcap_bag.join("mcap_bag.mcap"), split.join("b_0.mcap")).unwrap();
    std::fs::copy(&session, split.join("a_1.mcap")).unwrap();
    std::fs::write(
        split.join("metadata.yaml"),
        "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n  relative_file_paths:\n  - b_0.mcap\n  - a_1.mcap\n  duration:\n    nanoseconds: 1\n",
    )
    .unwrap();
    // The same files, no metadata: sorted by name.
    let bare = dir.join("bare");
    std::fs::create_dir(&bare).unwrap();
    std::fs::copy(split.join("b_0.mcap"), bare.join("b_0.mcap")).unwrap();
    std::fs::copy(split.join("a_1.mcap"), bare.join("a_1.mcap")).unwrap();

    let out = selfsense()
        .arg("info")
        .args([&session, &split, &bare, &sqlite_bag, &mcap_bag])
        .arg("--json")
        .run_expecting(1);
    let all = json(&out.stdout);
    let files: Vec<PathBuf> = all
        .as_array()
        .unwrap()
        .iter()
        .map(|o| PathBuf::from(o["file"].as_str().unwrap()))
        .collect();
    assert_eq!(
        files,
        [
            session.clone(),
            split.join("b_0.mcap"),
            split.join("a_1.mcap"),
            bare.join("a_1.mcap"),
            bare.join("b_0.mcap"),
            sqlite_bag.join("sqlite_bag.db3"),
            mcap_bag.join("mcap_bag.mcap"),
        ]
    );
    let objects = all.as_array().unwrap();
    assert_eq!(objects[0]["sample_count"], 10, "the session's own figures");
    assert!(objects[1]["description"].is_null(), "rosbags' file");
    assert!(
        !objects[2]["description"].is_null(),
        "the session copied in"
    );
    let sqlite = &objects[5];
    let why = sqlite["error"].as_str().unwrap();
    assert!(
        why.contains("sqlite3") && why.contains("selfsense import"),
        "{why}"
    );
    assert!(sqlite.get("channels").is_none());
    assert!(objects[6]["message_count"].as_u64().unwrap() > 0);
    assert!(
        out.stderr.contains("sqlite3") && out.stderr.contains("sqlite_bag.db3"),
        "{}",
        out.stderr
    );

    // The same as text: every readable file shown, the sqlite3 one on stderr.
    let out = selfsense()
        .arg("info")
        .args([&session, &sqlite_bag, &mcap_bag])
        .run_expecting(1);
    assert_eq!(
        out.stdout.matches("file:      ").count(),
        2,
        "{}",
        out.stdout
    );
    assert!(out.stderr.contains("selfsense import"), "{}", out.stderr);

    // Two readable files: exit 0, an array.
    let out = selfsense()
        .arg("info")
        .args([&session, &session])
        .arg("--json")
        .run_ok();
    assert_eq!(json(&out.stdout).as_array().unwrap().len(), 2);
}

/// Messages that all share one log time (or a topic of one message) have
/// no rate: JSON null and a dash, never a division by a zero span.
#[test]
fn messages_at_one_time_have_no_rate() {
    let dir = TestDir::new();
    let path = dir.join("same.mcap");
    let description = SessionDescription::new("in_lab", SessionClass::SelfInView);
    let mut writer = SessionWriter::create(&path, &description, &WriterOptions::default()).unwrap();
    let joints = JointState {
        header: Header::new(5_000, ""),
        name: vec!["j".to_owned()],
        position: vec![0.0],
        velocity: vec![0.0],
        effort: vec![0.0],
    };
    for _ in 0..50 {
        let _ = writer.write("/same", &joints, 7_000).unwrap();
    }
    let _ = writer.write("/once", &joints, 8_000).unwrap();
    for n in 0..11_u64 {
        let _ = writer
            .write("/ten_hz", &joints, 9_000 + n * 100_000_000)
            .unwrap();
    }
    writer.finish().unwrap();

    let overview = json(
        &selfsense()
            .arg("info")
            .arg(&path)
            .arg("--json")
            .run_ok()
            .stdout,
    );
    assert!(
        channel(&overview, "/same")["rate_hz"].is_null(),
        "{overview}"
    );
    assert!(
        channel(&overview, "/once")["rate_hz"].is_null(),
        "{overview}"
    );
    let rate = channel(&overview, "/ten_hz")["rate_hz"].as_f64().unwrap();
    assert!((rate - 10.0).abs() < 1e-9, "{rate}");
    let text = selfsense().arg("info").arg(&path).run_ok().stdout;
    for topic in ["/same ", "/once "] {
        let line = text.lines().find(|l| l.contains(topic)).unwrap();
        assert!(line.contains('\u{2013}'), "{line}");
    }
    assert!(
        text.lines()
            .find(|l| l.contains("/ten_hz"))
            .unwrap()
            .contains("10.0"),
        "{text}"
    );
}

/// A ROS 1 bag (written by rosbags' ROS 1 writer) is recognised by `info`
/// and `recover` and pointed to `selfsense import`; `recover` writes nothing.
#[test]
fn a_ros1_bag_is_pointed_to_import_and_recover_writes_nothing() {
    let dir = TestDir::new();
    let bag = dir.join("run.bag");
    let _expected = foreign_bag(&bag, "ros1");
    assert!(std::fs::read(&bag).unwrap().starts_with(b"#ROSBAG V2.0\n"));

    for json_flag in [false, true] {
        let mut command = selfsense().arg("info").arg(&bag);
        if json_flag {
            command = command.arg("--json");
        }
        let out = command.run_expecting(1);
        assert!(
            out.stderr.contains("ROS 1 bag")
                && out.stderr.contains("selfsense import")
                && out.stderr.contains("run.bag"),
            "{}",
            out.stderr
        );
        assert!(out.stdout.is_empty(), "{}", out.stdout);
    }

    let fixed = dir.join("fixed.mcap");
    let out = selfsense()
        .arg("recover")
        .arg(&bag)
        .arg("-o")
        .arg(&fixed)
        .run_expecting(1);
    assert!(
        out.stderr.contains("ROS 1 bag")
            && out.stderr.contains("selfsense import")
            && out.stderr.contains("nothing was written"),
        "{}",
        out.stderr
    );
    assert!(!fixed.exists(), "recover left {} behind", fixed.display());

    // Anything else that is not MCAP: said so, nothing written either.
    let text = dir.join("notes.mcap");
    std::fs::write(&text, "just some text\n").unwrap();
    let out = selfsense()
        .arg("recover")
        .arg(&text)
        .arg("-o")
        .arg(&fixed)
        .run_expecting(1);
    assert!(out.stderr.contains("not an MCAP file"), "{}", out.stderr);
    assert!(!fixed.exists());
}
