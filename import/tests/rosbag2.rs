//! rosbag2 bags written by an independent writer (the `rosbags` package,
//! through `tests/python/foreign_bags.py`) read by [`Rosbag2Bag`].

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::process::Command;

use selfsense_import::rosbag2::{Rosbag2Bag, Storage, is_rosbag2_dir};
use selfsense_import::{Bag, Serialization};
use selfsense_recorder::ros2msg::{CompressedImage, Image, JointState, RosMessage};
use serde_json::Value;

const JOINT_STATES: &str = "/robot/joint_states";

/// The interpreter with `rosbags` installed (`scripts/env.sh` sets it).
fn python() -> PathBuf {
    std::env::var_os("SELFSENSE_PYTHON")
        .map(PathBuf::from)
        .expect(
            "SELFSENSE_PYTHON is not set: `source scripts/env.sh` sets it to the project's \
         Python environment, which the fixture writer needs",
        )
}

/// Writes a bag with the fixture writer into `dir/name`; returns its path
/// and what the writer says it holds.
fn write_bag(dir: &Path, name: &str, args: &[&str]) -> (PathBuf, Value) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/python/foreign_bags.py");
    let out = dir.join(name);
    let output = Command::new(python())
        .arg(&script)
        .args(args)
        .arg(&out)
        .output()
        .expect("running the fixture writer");
    assert!(
        output.status.success(),
        "{} {args:?} failed:\n{}",
        script.display(),
        String::from_utf8_lossy(&output.stderr)
    );
    let expected = out.with_file_name(format!("{name}.expected.json"));
    let expected = serde_json::from_str(&std::fs::read_to_string(expected).unwrap()).unwrap();
    (out, expected)
}

fn rosbag2(dir: &Path, name: &str, format: &str, encoding: &str) -> (PathBuf, Value) {
    write_bag(
        dir,
        name,
        &[
            "--format",
            format,
            "--camera",
            "zed-ros2",
            "--encoding",
            encoding,
        ],
    )
}

/// Every file under `dir` with its contents.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut pending = vec![dir.to_owned()];
    while let Some(at) = pending.pop() {
        for entry in std::fs::read_dir(&at).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                pending.push(path);
            } else {
                out.insert(path.clone(), std::fs::read(&path).unwrap());
            }
        }
    }
    out
}

/// One message as read, copied.
struct Copied {
    topic: usize,
    log_time_nanos: u64,
    data: Vec<u8>,
    bytes_read: u64,
}

fn read_all(bag: &mut Rosbag2Bag, wanted: &[bool]) -> Vec<Copied> {
    let mut out = Vec::new();
    bag.read(wanted, &mut |m| {
        out.push(Copied {
            topic: m.topic,
            log_time_nanos: m.log_time_nanos,
            data: m.data.to_vec(),
            bytes_read: m.bytes_read,
        });
        Ok(())
    })
    .unwrap();
    out
}

fn u64_of(v: &Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("{v} is not a u64"))
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// Topics, types and counts as the writer says.
fn check_topics(bag: &Rosbag2Bag, expected: &Value) {
    let want = expected["topics"].as_object().unwrap();
    let got: BTreeMap<&str, (&str, Option<u64>)> = bag
        .topics()
        .iter()
        .map(|t| (t.name.as_str(), (t.type_name.as_str(), t.messages)))
        .collect();
    let want: BTreeMap<&str, (&str, Option<u64>)> = want
        .iter()
        .map(|(name, t)| {
            (
                name.as_str(),
                (t["type"].as_str().unwrap(), Some(u64_of(&t["count"]))),
            )
        })
        .collect();
    assert_eq!(got, want);
    for topic in bag.topics() {
        assert_eq!(topic.serialization, Serialization::Cdr, "{}", topic.name);
    }
}

/// Reads every message and checks it against what the writer wrote.
fn check_messages(bag: &mut Rosbag2Bag, expected: &Value) {
    let all = vec![true; bag.topics().len()];
    let messages = read_all(bag, &all);
    let index: HashMap<&str, usize> = bag
        .topics()
        .iter()
        .enumerate()
        .map(|(i, t)| (t.name.as_str(), i))
        .collect();

    assert_eq!(messages.len() as u64, u64_of(&expected["message_count"]));
    let mut counts = vec![0u64; bag.topics().len()];
    for m in &messages {
        counts[m.topic] += 1;
    }
    for (name, topic) in expected["topics"].as_object().unwrap() {
        assert_eq!(
            counts[index[name.as_str()]],
            u64_of(&topic["count"]),
            "{name}"
        );
    }
    // Log-time order, first and last as written; progress only grows.
    assert!(
        messages
            .windows(2)
            .all(|w| w[0].log_time_nanos <= w[1].log_time_nanos)
    );
    assert_eq!(
        messages[0].log_time_nanos,
        u64_of(&expected["first_log_time_nanos"])
    );
    assert_eq!(
        messages.last().unwrap().log_time_nanos,
        u64_of(&expected["last_log_time_nanos"])
    );
    assert!(
        messages
            .windows(2)
            .all(|w| w[0].bytes_read <= w[1].bytes_read)
    );
    assert!(messages.last().unwrap().bytes_read <= bag.total_bytes());
    assert!(messages.last().unwrap().bytes_read > bag.total_bytes() / 2);

    // Joint states: every one decodes; the first full one is as written.
    let joints = index[JOINT_STATES];
    let decoded: Vec<JointState> = messages
        .iter()
        .filter(|m| m.topic == joints)
        .map(|m| JointState::from_cdr(&m.data).unwrap())
        .collect();
    let full: Vec<&JointState> = decoded.iter().filter(|j| j.name.len() == 17).collect();
    assert_eq!(full.len() as u64, u64_of(&expected["joint_states"]["full"]));
    assert_eq!(
        (decoded.len() - full.len()) as u64,
        u64_of(&expected["joint_states"]["gripper"])
    );
    let first = &expected["first_joint_state"];
    let first_full = full[0];
    assert_eq!(first_full.stamp_nanos(), u64_of(&first["stamp_nanos"]));
    assert_eq!(
        first_full.header.frame_id,
        first["frame_id"].as_str().unwrap()
    );
    let names: Vec<&str> = first["name"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    assert_eq!(first_full.name, names);
    assert_eq!(first_full.position, f64s(&first["position"]));
    assert_eq!(first_full.velocity, f64s(&first["velocity"]));
    assert_eq!(first_full.effort, f64s(&first["effort"]));
    let first_full_log_time = messages
        .iter()
        .filter(|m| m.topic == joints)
        .zip(&decoded)
        .find(|(_, j)| j.name.len() == 17)
        .map(|(m, _)| m.log_time_nanos);
    assert_eq!(first_full_log_time, Some(u64_of(&first["log_time_nanos"])));

    // Images: as many as written, each the written size.
    let image = &expected["image"];
    let images = index[expected["image_topic"].as_str().unwrap()];
    let on_image_topic: Vec<&Copied> = messages.iter().filter(|m| m.topic == images).collect();
    assert_eq!(on_image_topic.len() as u64, u64_of(&image["count"]));
    let mut stamps = Vec::new();
    for (k, m) in on_image_topic.iter().enumerate() {
        let (stamp, frame_id, data_len) = if image["encoding"] == "jpeg" {
            let c = CompressedImage::from_cdr(&m.data).unwrap();
            assert_eq!(c.format, image["format"].as_str().unwrap());
            assert_eq!(&c.data[..2], [0xff, 0xd8], "a JPEG starts with SOI");
            (c.stamp_nanos(), c.header.frame_id.clone(), c.data.len())
        } else {
            let i = Image::from_cdr(&m.data).unwrap();
            assert_eq!(
                (u64::from(i.width), u64::from(i.height)),
                (u64_of(&image["width"]), u64_of(&image["height"]))
            );
            assert_eq!(i.encoding, "bgr8");
            assert_eq!(i.step, 3 * i.width);
            (i.stamp_nanos(), i.header.frame_id.clone(), i.data.len())
        };
        assert_eq!(frame_id, image["frame_id"].as_str().unwrap());
        if k == 0 {
            assert_eq!(data_len as u64, u64_of(&image["first_data_len"]));
            assert_eq!(m.log_time_nanos, u64_of(&image["first_log_time_nanos"]));
        }
        stamps.push(stamp);
    }
    assert_eq!(stamps[0], u64_of(&image["first_stamp_nanos"]));
    assert_eq!(*stamps.last().unwrap(), u64_of(&image["last_stamp_nanos"]));
}

fn check_bag(format: &str, encoding: &str) {
    let dir = tempfile::tempdir().unwrap();
    let (bag_dir, expected) = rosbag2(dir.path(), "bag", format, encoding);
    let before = snapshot(&bag_dir);
    assert!(is_rosbag2_dir(&bag_dir));

    let mut bag = Rosbag2Bag::open(&bag_dir).unwrap();
    let storage = if format == "rosbag2-mcap" {
        Storage::Mcap
    } else {
        Storage::Sqlite3
    };
    assert_eq!(bag.storage(), storage);
    assert_eq!(
        bag.format(),
        if storage == Storage::Mcap {
            "rosbag2 bag (mcap)"
        } else {
            "rosbag2 bag (sqlite3)"
        }
    );
    assert_eq!(bag.path(), bag_dir);
    assert_eq!(bag.files().count(), 1);
    assert_eq!(
        bag.start_nanos(),
        Some(u64_of(&expected["first_log_time_nanos"]))
    );
    assert_eq!(
        bag.duration_nanos(),
        Some(u64_of(&expected["last_log_time_nanos"]) - u64_of(&expected["first_log_time_nanos"]))
    );
    check_topics(&bag, &expected);
    // Both storages carry the definitions (MCAP schemas; sqlite3's
    // message_definitions table).
    let joints = bag
        .topics()
        .iter()
        .find(|t| t.name == JOINT_STATES)
        .unwrap();
    assert!(
        joints.definition.contains("string[] name"),
        "{}",
        joints.definition
    );
    assert!(
        joints.definition.contains("MSG: std_msgs/Header"),
        "{}",
        joints.definition
    );

    check_messages(&mut bag, &expected);
    // A second read gives the same again.
    check_messages(&mut bag, &expected);

    // Only the wanted topics are handed out.
    let wanted: Vec<bool> = bag
        .topics()
        .iter()
        .map(|t| t.name == JOINT_STATES)
        .collect();
    let only = read_all(&mut bag, &wanted);
    let joints_index = wanted.iter().position(|&w| w).unwrap();
    assert!(only.iter().all(|m| m.topic == joints_index));
    assert_eq!(
        only.len() as u64,
        u64_of(&expected["topics"][JOINT_STATES]["count"])
    );

    drop(bag);
    assert_eq!(
        snapshot(&bag_dir),
        before,
        "reading changed the bag directory"
    );
}

#[test]
fn rosbag2_mcap_bgr8() {
    check_bag("rosbag2-mcap", "bgr8");
}

#[test]
fn rosbag2_mcap_jpeg() {
    check_bag("rosbag2-mcap", "jpeg");
}

#[test]
fn rosbag2_sqlite3_bgr8() {
    check_bag("rosbag2-sqlite3", "bgr8");
}

#[test]
fn rosbag2_sqlite3_jpeg() {
    check_bag("rosbag2-sqlite3", "jpeg");
}

#[test]
fn metadata_version_8() {
    let dir = tempfile::tempdir().unwrap();
    for format in ["rosbag2-mcap", "rosbag2-sqlite3"] {
        let (bag_dir, expected) = write_bag(
            dir.path(),
            format,
            &[
                "--format",
                format,
                "--camera",
                "baxter-head",
                "--encoding",
                "bgr8",
                "--version",
                "8",
            ],
        );
        let text = std::fs::read_to_string(bag_dir.join("metadata.yaml")).unwrap();
        assert!(text.contains("version: 8"), "{text}");
        let mut bag = Rosbag2Bag::open(&bag_dir).unwrap();
        check_topics(&bag, &expected);
        check_messages(&mut bag, &expected);
    }
}

#[test]
fn bare_mcap_file_and_directory_without_metadata() {
    let dir = tempfile::tempdir().unwrap();
    let (bag_dir, expected) = rosbag2(dir.path(), "bag", "rosbag2-mcap", "jpeg");
    let before = snapshot(&bag_dir);
    let file = bag_dir.join("bag.mcap");

    let mut bare = Rosbag2Bag::open(&file).unwrap();
    assert_eq!(bare.format(), "rosbag2 MCAP file");
    assert_eq!(bare.path(), file);
    assert_eq!(bare.total_bytes(), std::fs::metadata(&file).unwrap().len());
    check_topics(&bare, &expected);
    check_messages(&mut bare, &expected);
    assert_eq!(
        bare.start_nanos(),
        Some(u64_of(&expected["first_log_time_nanos"]))
    );
    // The same topics in the same order as through metadata.yaml.
    let through_dir = Rosbag2Bag::open(&bag_dir).unwrap();
    let mut by_dir: Vec<_> = through_dir.topics().to_vec();
    let mut by_file: Vec<_> = bare.topics().to_vec();
    by_dir.sort_by(|a, b| a.name.cmp(&b.name));
    by_file.sort_by(|a, b| a.name.cmp(&b.name));
    assert_eq!(by_dir, by_file);

    // The .mcap alone in a directory of its own.
    let alone = dir.path().join("alone");
    std::fs::create_dir(&alone).unwrap();
    std::fs::copy(&file, alone.join("recording_0.mcap")).unwrap();
    assert!(is_rosbag2_dir(&alone));
    let mut bag = Rosbag2Bag::open(&alone).unwrap();
    assert_eq!(bag.format(), "rosbag2 bag (mcap)");
    check_topics(&bag, &expected);
    check_messages(&mut bag, &expected);

    assert_eq!(snapshot(&bag_dir), before);
}

fn open_error(path: &Path) -> String {
    match Rosbag2Bag::open(path) {
        Ok(_) => panic!("{} opened", path.display()),
        Err(e) => e.to_string(),
    }
}

fn assert_words(message: &str, words: &[&str]) {
    for word in words {
        assert!(message.contains(word), "{word:?} is not in: {message}");
    }
}

fn edit_metadata(bag_dir: &Path, from: &str, to: &str) {
    let path = bag_dir.join("metadata.yaml");
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains(from), "{from:?} not in {text}");
    std::fs::write(&path, text.replacen(from, to, 1)).unwrap();
}

#[test]
fn bad_inputs_are_refused_with_what_to_do() {
    let dir = tempfile::tempdir().unwrap();
    let (mcap_bag, _) = rosbag2(dir.path(), "m", "rosbag2-mcap", "bgr8");
    let (sqlite_bag, _) = rosbag2(dir.path(), "s", "rosbag2-sqlite3", "bgr8");
    let copy = |from: &Path, name: &str| {
        let to = dir.path().join(name);
        std::fs::create_dir(&to).unwrap();
        for entry in std::fs::read_dir(from).unwrap() {
            let path = entry.unwrap().path();
            std::fs::copy(&path, to.join(path.file_name().unwrap())).unwrap();
        }
        to
    };

    // Not a bag at all.
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    assert!(!is_rosbag2_dir(&empty));
    let e = open_error(&empty);
    assert_words(&e, &["empty", "no metadata.yaml and no .mcap"]);
    // .db3 files without their metadata.yaml.
    let no_metadata = copy(&sqlite_bag, "no_metadata");
    std::fs::remove_file(no_metadata.join("metadata.yaml")).unwrap();
    assert!(!is_rosbag2_dir(&no_metadata));
    assert_words(
        &open_error(&no_metadata),
        &["no metadata.yaml", "ros2 bag reindex"],
    );
    // A metadata.yaml that is someone else's.
    let other = dir.path().join("other");
    std::fs::create_dir(&other).unwrap();
    std::fs::write(other.join("metadata.yaml"), "name: something else\n").unwrap();
    assert!(!is_rosbag2_dir(&other));
    assert_words(
        &open_error(&other),
        &["metadata.yaml", "not rosbag2's metadata file"],
    );

    // A listed file that is missing.
    let missing = copy(&mcap_bag, "missing");
    std::fs::remove_file(missing.join("m.mcap")).unwrap();
    assert_words(
        &open_error(&missing),
        &["m.mcap", "is listed in metadata.yaml but missing"],
    );

    // A storage plugin this reader does not know.
    let unknown = copy(&mcap_bag, "unknown");
    edit_metadata(
        &unknown,
        "storage_identifier: mcap",
        "storage_identifier: rocksdb",
    );
    assert_words(
        &open_error(&unknown),
        &["storage identifier `rocksdb`", "mcap", "sqlite3"],
    );

    // A .db3 that is not SQLite.
    let garbage = copy(&sqlite_bag, "garbage");
    let db3 = garbage.join("s.db3");
    let len = std::fs::metadata(&db3).unwrap().len() as usize;
    std::fs::write(&db3, vec![0x5a; len]).unwrap();
    assert_words(&open_error(&garbage), &["s.db3", "not an SQLite database"]);

    // Truncated MCAP: in its bag and alone.
    let truncated = copy(&mcap_bag, "truncated");
    let file = truncated.join("m.mcap");
    let bytes = std::fs::read(&file).unwrap();
    std::fs::write(&file, &bytes[..bytes.len() / 2]).unwrap();
    for path in [truncated.clone(), file.clone()] {
        assert_words(
            &open_error(&path),
            &["m.mcap", "summary", "selfsense recover"],
        );
    }
    // Not MCAP at all.
    std::fs::write(&file, b"hello").unwrap();
    assert_words(&open_error(&file), &["not an MCAP file"]);

    // A topic that is not CDR, in metadata.yaml.
    let not_cdr = copy(&mcap_bag, "not_cdr");
    edit_metadata(
        &not_cdr,
        "serialization_format: cdr",
        "serialization_format: ros1",
    );
    assert_words(
        &open_error(&not_cdr),
        &["topic /tf_static", "`ros1`", "not `cdr`"],
    );
    // … and in a .db3's topics table.
    let not_cdr_db = copy(&sqlite_bag, "not_cdr_db");
    {
        let db = rusqlite::Connection::open(not_cdr_db.join("s.db3")).unwrap();
        db.execute(
            "UPDATE topics SET serialization_format = 'json' WHERE name = '/tf'",
            [],
        )
        .unwrap();
    }
    assert_words(
        &open_error(&not_cdr_db),
        &["s.db3", "topic /tf ", "`json`", "not `cdr`"],
    );

    // The originals are untouched by all of this.
    Rosbag2Bag::open(&mcap_bag).unwrap();
    Rosbag2Bag::open(&sqlite_bag).unwrap();
}
