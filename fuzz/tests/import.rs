//! The importers on real recordings written by `rosbags` (a ROS 1 bag with
//! bz2 chunks, a rosbag2 bag in sqlite3) changed by the fuzzer, the ROS 1 →
//! CDR converter on the bag's real payloads, and the calibration-file
//! reader: each gives a value or an error, never a panic or an abort.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use bolero::check;
use selfsense_fuzz::{Mutation, mutated};
use selfsense_import::bag::{Bag, Serialization};
use selfsense_import::ros1::Ros1ToCdr;

struct Seeds {
    /// The ROS 1 bag's bytes.
    ros1: Vec<u8>,
    /// The sqlite3 bag's `.db3` bytes and its metadata.yaml.
    db3: Vec<u8>,
    metadata: Vec<u8>,
    /// Each ROS 1 connection's type, definition and one real payload.
    payloads: Vec<(String, String, Vec<u8>)>,
}

fn write_with_rosbags(dir: &Path, format: &str, name: &str) -> PathBuf {
    let python = std::env::var_os("SELFSENSE_PYTHON")
        .expect("SELFSENSE_PYTHON names the Python with rosbags (source scripts/env.sh)");
    let out = dir.join(name);
    let script = selfsense_tests::workspace_root().join("tests/python/foreign_bags.py");
    let mut command = std::process::Command::new(python);
    command
        .arg(script)
        .args([
            "--format",
            format,
            "--camera",
            "zed-ros1",
            "--encoding",
            "jpeg",
        ])
        .args(["--seconds", "0.5"]);
    if format == "ros1" {
        command.args(["--compression", "bz2"]);
    }
    let status = command.arg(&out).status().expect("the fixture writer runs");
    assert!(status.success(), "the fixture writer failed for {format}");
    out
}

fn seeds() -> &'static Seeds {
    static SEEDS: OnceLock<Seeds> = OnceLock::new();
    SEEDS.get_or_init(|| {
        let dir = tempfile::tempdir().expect("a temporary directory");
        let bag_path = write_with_rosbags(dir.path(), "ros1", "seed.bag");
        let mut bag = selfsense_import::ros1::Ros1Bag::open(&bag_path).expect("the seed opens");
        let topics = bag.topics().to_vec();
        let mut payloads: Vec<Option<Vec<u8>>> = vec![None; topics.len()];
        let wanted = vec![true; topics.len()];
        bag.read(&wanted, &mut |m| {
            if payloads[m.topic].is_none() {
                payloads[m.topic] = Some(m.data.to_vec());
            }
            Ok(())
        })
        .expect("the seed reads");
        let payloads = topics
            .iter()
            .zip(payloads)
            .filter(|(t, _)| t.serialization == Serialization::Ros1)
            .filter_map(|(t, p)| {
                Some((
                    t.type_name.replacen("/msg/", "/", 1),
                    t.definition.clone(),
                    p?,
                ))
            })
            .collect();
        let db3_dir = write_with_rosbags(dir.path(), "rosbag2-sqlite3", "seed-db3");
        let db3 = std::fs::read_dir(&db3_dir)
            .expect("the bag directory lists")
            .map(|e| e.expect("an entry").path())
            .find(|p| p.extension().is_some_and(|e| e == "db3"))
            .expect("the bag holds a .db3");
        Seeds {
            ros1: std::fs::read(&bag_path).expect("the seed reads back"),
            db3: std::fs::read(&db3).expect("the db3 reads back"),
            metadata: std::fs::read(db3_dir.join("metadata.yaml")).expect("metadata reads back"),
            payloads,
        }
    })
}

fn read_all(bag: &mut dyn Bag) {
    let wanted = vec![true; bag.topics().len()];
    let _ = bag.read(&wanted, &mut |m| {
        assert!(m.topic < wanted.len());
        Ok(())
    });
}

#[test]
fn ros1_bags() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let path = dir.path().join("f.bag");
    check!().with_type::<Vec<Mutation>>().for_each(|mutations| {
        std::fs::write(&path, mutated(&seeds().ros1, mutations)).expect("written");
        if let Ok(mut bag) = selfsense_import::ros1::Ros1Bag::open(&path) {
            read_all(&mut bag);
        }
    });
}

#[test]
fn ros1_payloads_into_cdr() {
    assert!(!seeds().payloads.is_empty());
    check!().with_type::<(u8, bool, Vec<Mutation>)>().for_each(
        |(which, mutate_definition, mutations)| {
            let payloads = &seeds().payloads;
            let (ros1_type, definition, payload) = &payloads[usize::from(*which) % payloads.len()];
            let definition = if *mutate_definition {
                String::from_utf8_lossy(&mutated(definition.as_bytes(), mutations)).into_owned()
            } else {
                definition.clone()
            };
            if let Ok(converter) = Ros1ToCdr::new(ros1_type, &definition) {
                let _ = converter.ros2_schema();
                let _ = converter.convert(&mutated(payload, mutations));
            }
        },
    );
}

#[test]
fn rosbag2_sqlite3_bags() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let bag = dir.path().join("bag");
    std::fs::create_dir(&bag).expect("the bag directory");
    let seed_name = String::from_utf8_lossy(&seeds().metadata)
        .lines()
        .find_map(|l| l.trim().strip_prefix("- ").map(str::to_owned))
        .unwrap_or_else(|| "seed-db3_0.db3".to_owned());
    check!()
        .with_type::<(bool, Vec<Mutation>)>()
        .for_each(|(metadata, mutations)| {
            let (db3, yaml) = if *metadata {
                (seeds().db3.clone(), mutated(&seeds().metadata, mutations))
            } else {
                (mutated(&seeds().db3, mutations), seeds().metadata.clone())
            };
            std::fs::write(bag.join(&seed_name), db3).expect("written");
            std::fs::write(bag.join("metadata.yaml"), yaml).expect("written");
            if let Ok(mut opened) = selfsense_import::rosbag2::Rosbag2Bag::open(&bag) {
                read_all(&mut opened);
            }
        });
}

#[test]
fn calibration_files() {
    const SEED: &str = "image_width: 1280\nimage_height: 720\ncamera_name: left\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [700, 0, 640, 0, 700, 360, 0, 0, 1]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0, 0, 0, 0, 0]\n";
    let dir = tempfile::tempdir().expect("a temporary directory");
    let path = dir.path().join("c.yaml");
    check!().with_type::<Vec<Mutation>>().for_each(|mutations| {
        std::fs::write(&path, mutated(SEED.as_bytes(), mutations)).expect("written");
        if let Ok(info) = selfsense_import::calibration::read_calibration_file(&path) {
            assert!(info.validate().is_ok());
        }
    });
}
