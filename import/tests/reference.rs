//! The authors' reference layout imported as labelled sessions, against a
//! fixture written by an independent Python writer
//! (`tests/python/reference_layout.py`).

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use std::collections::{BTreeMap, HashMap};
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use selfsense_import::reference::{
    Eye, ImageForm, LEFT_IMAGE_TOPIC, RIGHT_IMAGE_TOPIC, ReferenceOptions, import_reference_layout,
};
use selfsense_labeler::store::{LabelStore, sidecar_path};
use selfsense_labeler::{Provenance, Tag};
use selfsense_recorder::ros2msg::{CompressedImage, Image, JointState};
use selfsense_recorder::session::{SampleJoin, SessionClass, SessionReader};
use serde_json::Value;

struct Fixture {
    _dir: tempfile::TempDir,
    root: PathBuf,
    data: PathBuf,
    out: PathBuf,
    expected: Value,
}

/// Writes the fixture with `samples` samples per scene and class.
fn fixture(samples: u32) -> Fixture {
    let python = std::env::var_os("SELFSENSE_PYTHON").expect(
        "SELFSENSE_PYTHON is not set: source scripts/env.sh (it points it at the project's .venv)",
    );
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/python/reference_layout.py");
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("fixture");
    let output = Command::new(&python)
        .arg(&script)
        .arg(&root)
        .args(["--samples", &samples.to_string(), "--seed", "2481"])
        .output()
        .unwrap_or_else(|e| panic!("running {}: {e}", python.to_string_lossy()));
    assert!(
        output.status.success(),
        "{} failed:\n{}",
        script.display(),
        String::from_utf8_lossy(&output.stderr)
    );
    let expected: Value =
        serde_json::from_slice(&fs::read(root.join("expected.json")).unwrap()).unwrap();
    let data = root.join(expected["dataset"].as_str().unwrap());
    let out = dir.path().join("sessions");
    fs::create_dir(&out).unwrap();
    Fixture {
        _dir: dir,
        root,
        data,
        out,
        expected,
    }
}

impl Fixture {
    fn options(&self) -> ReferenceOptions {
        ReferenceOptions::new(self.out.clone())
    }

    fn group(&self, folder: &str) -> &Value {
        self.expected["groups"]
            .as_array()
            .unwrap()
            .iter()
            .find(|g| g["folder"] == folder)
            .unwrap_or_else(|| panic!("no group {folder} in expected.json"))
    }

    fn index(&self, name: &str) -> PathBuf {
        self.root
            .join(self.expected["indexes"][name]["path"].as_str().unwrap())
    }

    fn out_is_empty(&self) {
        let left: Vec<_> = fs::read_dir(&self.out)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert!(left.is_empty(), "the failed import left {left:?}");
    }
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_owned()];
    while let Some(d) = stack.pop() {
        for entry in fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                out.insert(path.clone(), fs::read(&path).unwrap());
            }
        }
    }
    out
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// What a session holds, by stamp.
#[derive(Default)]
struct Contents {
    joints: HashMap<u64, JointState>,
    compressed: HashMap<String, HashMap<u64, CompressedImage>>,
    raw: HashMap<String, HashMap<u64, Image>>,
    samples: usize,
}

fn contents(session: &Path) -> Contents {
    let mut c = Contents::default();
    for message in SessionReader::open(session).unwrap() {
        let m = message.unwrap();
        let topic = m.channel.topic.clone();
        if m.is::<JointState>() {
            let j: JointState = m.decode().unwrap();
            assert!(c.joints.insert(j.header.stamp.as_nanos(), j).is_none());
        } else if m.is::<CompressedImage>() {
            let i: CompressedImage = m.decode().unwrap();
            c.compressed
                .entry(topic)
                .or_default()
                .insert(i.header.stamp.as_nanos(), i);
        } else if m.is::<Image>() {
            let i: Image = m.decode().unwrap();
            c.raw
                .entry(topic)
                .or_default()
                .insert(i.header.stamp.as_nanos(), i);
        } else if topic == "/selfsense/samples" {
            c.samples += 1;
        }
    }
    c
}

fn check_joints(joint: &JointState, sample: &Value) {
    let names: Vec<&str> = sample["name"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    assert_eq!(joint.name, names, "{}", sample["pro"]);
    for field in ["position", "velocity", "effort"] {
        let got = match field {
            "position" => &joint.position,
            "velocity" => &joint.velocity,
            _ => &joint.effort,
        };
        let want = floats(&sample[field]);
        // Bit for bit: the YAML's shortest decimal reads back to its float.
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(got), bits(&want), "{field} of {}", sample["pro"]);
    }
}

/// The session's samples, labels and description against the group.
fn check_session(session: &Path, group: &Value) -> Contents {
    let reader = SessionReader::open(session).unwrap();
    let description = reader.require_description().unwrap().clone();
    assert_eq!(description.scene, group["scene"].as_str().unwrap());
    let class: SessionClass = group["class"].as_str().unwrap().parse().unwrap();
    assert_eq!(description.class, class);
    assert_eq!(
        description.meta["reference.folder"],
        group["folder"].as_str().unwrap()
    );
    assert_eq!(
        description.meta["reference.scene_code"],
        group["scene_code"].as_str().unwrap()
    );
    let samples: Vec<&Value> = group["samples"].as_array().unwrap().iter().collect();
    let c = contents(session);
    assert_eq!(c.samples, samples.len(), "{}", session.display());
    assert_eq!(c.joints.len(), samples.len());
    for sample in &samples {
        let stamp = sample["stamp_nanos"].as_u64().unwrap();
        check_joints(&c.joints[&stamp], sample);
    }
    // The sample join pairs each image with its own joint state.
    let mut join = SampleJoin::open(session).unwrap();
    let mut joined: Vec<u64> = Vec::new();
    for s in join.by_ref() {
        let s = s.unwrap();
        assert_eq!(s.skew_nanos, 0);
        assert_eq!(s.joint_stamp_nanos(), s.stamp_nanos);
        joined.push(s.stamp_nanos);
    }
    let mut stamps: Vec<u64> = samples
        .iter()
        .map(|s| s["stamp_nanos"].as_u64().unwrap())
        .collect();
    stamps.sort_unstable();
    assert_eq!(joined, stamps);
    // Every sample labelled with its folder's class, as an import.
    let store = LabelStore::read(&sidecar_path(session), &description.session_id).unwrap();
    let labels = store.labels().unwrap();
    let tag = if class == SessionClass::SelfInView {
        Tag::SelfInView
    } else {
        Tag::Environment
    };
    assert_eq!(labels.keys().copied().collect::<Vec<_>>(), stamps);
    for label in labels.values() {
        assert_eq!(label.tag, tag);
        assert_eq!(label.provenance, Provenance::Imported);
        assert!((label.confidence - 1.0).abs() < f32::EPSILON);
    }
    c
}

#[test]
fn imports_every_folder_group_as_a_labelled_session() {
    let f = fixture(6);
    let before = snapshot(&f.root);
    let report = import_reference_layout(&f.data, &f.options()).unwrap();
    assert_eq!(snapshot(&f.root), before, "the layout was changed");
    let folders: Vec<&str> = report.sessions.iter().map(|s| s.folder.as_str()).collect();
    assert_eq!(folders, ["fcenv", "fcme", "ilenv", "ilme"]);
    assert_eq!(report.samples(), 24);
    let mut per_class: BTreeMap<String, u64> = BTreeMap::new();
    for imported in &report.sessions {
        let group = f.group(&imported.folder);
        let name = format!(
            "{}_{}.mcap",
            group["scene"].as_str().unwrap(),
            group["class"].as_str().unwrap()
        );
        assert_eq!(imported.session, f.out.join(&name));
        assert_eq!(imported.sidecar, sidecar_path(&imported.session));
        *per_class.entry(imported.class.to_string()).or_default() += imported.samples;
        let c = check_session(&imported.session, group);
        // The images are the JPEG files' bytes, unchanged, both eyes.
        for sample in group["samples"].as_array().unwrap() {
            let stamp = sample["stamp_nanos"].as_u64().unwrap();
            for (topic, file) in [(RIGHT_IMAGE_TOPIC, "right"), (LEFT_IMAGE_TOPIC, "left")] {
                let image = &c.compressed[&format!("{topic}/compressed")][&stamp];
                let bytes = fs::read(f.data.join(sample[file].as_str().unwrap())).unwrap();
                assert!(
                    image.data == bytes,
                    "{} differs from its file",
                    sample[file]
                );
                assert_eq!(image.format, "jpeg");
            }
        }
        assert!(c.raw.is_empty());
    }
    assert_eq!(per_class["self"], 12);
    assert_eq!(per_class["environment"], 12);
    // Nothing but the sessions and their sidecars.
    let mut written: Vec<String> = fs::read_dir(&f.out)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    written.sort();
    assert_eq!(
        written,
        [
            "front_computers_environment.mcap",
            "front_computers_environment.mcap.labels.ndjson",
            "front_computers_self.mcap",
            "front_computers_self.mcap.labels.ndjson",
            "in_lab_environment.mcap",
            "in_lab_environment.mcap.labels.ndjson",
            "in_lab_self.mcap",
            "in_lab_self.mcap.labels.ndjson",
        ]
    );
    // A second import into the same directory refuses and changes nothing.
    let sessions = snapshot(&f.out);
    let e = import_reference_layout(&f.data, &f.options())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("front_computers_environment.mcap") && e.contains("exists"),
        "{e}"
    );
    assert_eq!(snapshot(&f.out), sessions);
}

#[test]
fn an_index_chooses_the_samples() {
    let f = fixture(5);
    for (index, folders) in [
        ("unseen_fc", ["fcenv", "fcme"]),
        ("class_me", ["fcme", "ilme"]),
    ] {
        let out = f.out.join(index);
        fs::create_dir(&out).unwrap();
        let options = ReferenceOptions {
            index: Some(f.index(index)),
            ..ReferenceOptions::new(out)
        };
        let report = import_reference_layout(&f.data, &options).unwrap();
        let got: Vec<&str> = report.sessions.iter().map(|s| s.folder.as_str()).collect();
        assert_eq!(got, folders, "{index}");
        for imported in &report.sessions {
            let named = f.expected["indexes"][index]["samples"][&imported.folder]
                .as_u64()
                .unwrap();
            assert_eq!(imported.samples, named);
            check_session(&imported.session, f.group(&imported.folder));
            let description = SessionReader::open(&imported.session)
                .unwrap()
                .require_description()
                .unwrap()
                .clone();
            assert_eq!(
                description.meta["reference.index"],
                f.index(index).display().to_string()
            );
        }
    }
}

#[test]
fn raw_images_and_the_left_eye() {
    let f = fixture(3);
    let options = ReferenceOptions {
        eye: Eye::Left,
        other_eye: false,
        images: ImageForm::Raw,
        ..f.options()
    };
    let report = import_reference_layout(&f.data, &options).unwrap();
    assert_eq!(report.sessions.len(), 4);
    let width = f.expected["width"].as_u64().unwrap() as u32;
    let height = f.expected["height"].as_u64().unwrap() as u32;
    for imported in &report.sessions {
        let group = f.group(&imported.folder);
        let c = check_session(&imported.session, group);
        assert!(c.compressed.is_empty());
        assert_eq!(c.raw.len(), 1, "the left eye alone");
        let images = &c.raw[LEFT_IMAGE_TOPIC];
        let join = SampleJoin::open(&imported.session).unwrap();
        assert_eq!(join.image_topic(), Some(LEFT_IMAGE_TOPIC));
        for sample in group["samples"].as_array().unwrap() {
            let image = &images[&sample["stamp_nanos"].as_u64().unwrap()];
            assert_eq!((image.width, image.height), (width, height));
            assert_eq!(image.encoding, "rgb8");
            // Each quarter keeps its colour through JPEG (the middle of it).
            let quarters = sample["left_quarters"].as_array().unwrap();
            for (q, (y, x)) in [(0, 0), (0, 1), (1, 0), (1, 1)].into_iter().enumerate() {
                let (py, px) = (height / 4 + y * height / 2, width / 4 + x * width / 2);
                let at = (py * image.step + px * 3) as usize;
                for (ch, want) in quarters[q].as_array().unwrap().iter().enumerate() {
                    let want = want.as_i64().unwrap();
                    let got = i64::from(image.data[at + ch]);
                    assert!(
                        (got - want).abs() <= 6,
                        "quarter {q} channel {ch}: {got} vs {want}"
                    );
                }
            }
        }
    }
}

#[test]
fn a_missing_folder_is_named() {
    let f = fixture(2);
    fs::remove_dir_all(f.data.join("pro_ilenv")).unwrap();
    let e = import_reference_layout(&f.data, &f.options())
        .unwrap_err()
        .to_string();
    assert!(e.contains("pro_ilenv") && e.contains("missing"), "{e}");
    f.out_is_empty();
    // The other eye's folder too, unless only the paired eye is imported.
    let f = fixture(2);
    fs::remove_dir_all(f.data.join("images_left_fcme")).unwrap();
    let e = import_reference_layout(&f.data, &f.options())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("images_left_fcme") && e.contains("right eye alone"),
        "{e}"
    );
    f.out_is_empty();
    let right_only = ReferenceOptions {
        other_eye: false,
        ..f.options()
    };
    assert_eq!(
        import_reference_layout(&f.data, &right_only)
            .unwrap()
            .samples(),
        8
    );
    // And a layout that is not there at all.
    let e = import_reference_layout(&f.root.join("nowhere"), &f.options())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("nowhere") && e.contains("no such directory"),
        "{e}"
    );
}

#[test]
fn an_index_row_naming_a_missing_image_is_named() {
    let f = fixture(3);
    let sample = &f.group("fcenv")["samples"][1];
    let right = sample["right"].as_str().unwrap();
    fs::remove_file(f.data.join(right)).unwrap();
    let options = ReferenceOptions {
        index: Some(f.index("unseen_fc")),
        ..f.options()
    };
    let e = import_reference_layout(&f.data, &options)
        .unwrap_err()
        .to_string();
    let file = Path::new(right).file_name().unwrap().to_str().unwrap();
    assert!(
        e.contains("20190925fc.csv") && e.contains("row") && e.contains(file),
        "{e}"
    );
    f.out_is_empty();
    // Without an index the folders decide: a right image whose joint file
    // is gone names that file.
    let f = fixture(3);
    let pro = f.group("ilme")["samples"][2]["pro"].as_str().unwrap();
    fs::remove_file(f.data.join(pro)).unwrap();
    let e = import_reference_layout(&f.data, &f.options())
        .unwrap_err()
        .to_string();
    let file = Path::new(pro).file_name().unwrap().to_str().unwrap();
    assert!(e.contains(file) && e.contains("missing"), "{e}");
    f.out_is_empty();
}

#[test]
fn a_joint_state_file_that_does_not_parse_is_named() {
    let f = fixture(2);
    let pro = f.group("fcme")["samples"][0]["pro"].as_str().unwrap();
    fs::write(
        f.data.join(pro),
        "!!python/object/new:sensor_msgs.msg._JointState.JointState\nstate:\n- [1, 2\n",
    )
    .unwrap();
    let e = import_reference_layout(&f.data, &f.options())
        .unwrap_err()
        .to_string();
    let file = Path::new(pro).file_name().unwrap().to_str().unwrap();
    assert!(
        e.contains(file) && e.contains("line 3") && e.contains("never closed"),
        "{e}"
    );
    f.out_is_empty();
    // YAML that holds something else than a joint state.
    fs::write(f.data.join(pro), "header: 1\nname: []\n").unwrap();
    let e = import_reference_layout(&f.data, &f.options())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains(file) && e.contains("sensor_msgs/JointState"),
        "{e}"
    );
    f.out_is_empty();
    // A joint state of the grippers alone (Baxter's short messages).
    let stamp = f.group("fcme")["samples"][0]["stamp_nanos"]
        .as_u64()
        .unwrap();
    fs::write(
        f.data.join(pro),
        format!(
            "header:\n  seq: 1\n  stamp:\n    secs: {}\n    nsecs: {}\n  frame_id: ''\nname: [l_gripper_l_finger_joint, l_gripper_r_finger_joint]\nposition: [0.0, 0.0]\nvelocity: []\neffort: []\n",
            stamp / 1_000_000_000,
            stamp % 1_000_000_000
        ),
    )
    .unwrap();
    let e = import_reference_layout(&f.data, &f.options())
        .unwrap_err()
        .to_string();
    assert!(e.contains(file) && e.contains("17 missing"), "{e}");
    f.out_is_empty();
}

#[test]
fn a_confounding_case_index_is_refused() {
    let f = fixture(2);
    let options = ReferenceOptions {
        index: Some(f.index("case3_fc")),
        ..f.options()
    };
    let e = import_reference_layout(&f.data, &options)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("20190925fc_case3.csv") && e.contains("row 2") && e.contains("confounding"),
        "{e}"
    );
    f.out_is_empty();
}

#[test]
fn a_failure_in_a_later_session_removes_the_earlier_ones() {
    let f = fixture(2);
    // The last group's image exists (so the scan passes) but is no JPEG:
    // found while writing, after three sessions are complete.
    let right = f.group("ilme")["samples"][1]["right"].as_str().unwrap();
    fs::write(f.data.join(right), b"not a jpeg").unwrap();
    let e = import_reference_layout(&f.data, &f.options())
        .unwrap_err()
        .to_string();
    let file = Path::new(right).file_name().unwrap().to_str().unwrap();
    assert!(e.contains(file) && e.contains("not a JPEG"), "{e}");
    f.out_is_empty();
}

#[test]
fn the_output_must_lie_outside_the_layout() {
    let f = fixture(2);
    let inside = ReferenceOptions::new(f.data.join("images_right_fcme"));
    let e = import_reference_layout(&f.data, &inside)
        .unwrap_err()
        .to_string();
    assert!(e.contains("inside the layout"), "{e}");
    let missing = ReferenceOptions::new(f.out.join("absent"));
    let e = import_reference_layout(&f.data, &missing)
        .unwrap_err()
        .to_string();
    assert!(e.contains("absent") && e.contains("create it first"), "{e}");
}
