//! Robot, camera and scene set-ups as files: a session recorded with a
//! shifted camera mount is labelled worse with the built-in mount and as
//! well as ever with the corrected one, the history names both files by
//! their digests, and undo brings the first labels back; a scene of one's
//! own flows by name from its file into the session and the dataset's
//! groups; too few scenes for a group is an error offering `--split
//! random`, which is seeded; bad files are errors naming them.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use std::path::{Path, PathBuf};

use selfsense_labeler::store::LabelStore;
use selfsense_tests::{TestDir, label_auto, record_sim, selfsense, workspace_root};

/// The built-in camera file, with the mount turned 0.15 rad further down
/// and 0.4 rad to the left.
fn shifted_camera(dir: &TestDir) -> PathBuf {
    let text = std::fs::read_to_string(workspace_root().join("assets/camera/zed.toml")).unwrap();
    assert!(text.contains("mount_pitch_down_rad = 0.55"), "{text}");
    let shifted = text.replace(
        "mount_pitch_down_rad = 0.55",
        "mount_pitch_down_rad = 0.7\nmount_yaw_left_rad = 0.4",
    );
    let path = dir.join("shifted.toml");
    std::fs::write(&path, shifted).unwrap();
    path
}

/// A mixed session of `secs` at 320×180, mono.
fn record(dir: &TestDir, name: &str, secs: &str, extra: &[&str]) -> PathBuf {
    let out = dir.join(name);
    let mut args = vec![
        "--class",
        "mixed",
        "--seed",
        "11",
        "--resolution",
        "320x180",
        "--mono",
        "--duration",
        secs,
    ];
    args.extend_from_slice(extra);
    let _ = record_sim(&out, &args);
    out
}

fn sha256_of(path: &Path) -> String {
    selfsense_body::setup::sha256_hex(&std::fs::read(path).unwrap())
}

#[test]
fn a_corrected_mount_relabels_a_session_recorded_with_it() {
    let dir = TestDir::new();
    let camera = shifted_camera(&dir);
    let camera_arg = camera.to_str().unwrap();
    // The default level: a session of the built-in mount, labelled with it.
    let plain = record(&dir, "plain.mcap", "20", &[]);
    let (default_level, _) = label_auto(&plain, &[]);
    // The simulator's ground truth follows the shifted mount.
    let shifted = record(&dir, "shifted.mcap", "20", &["--camera", camera_arg]);
    let description = selfsense_recorder::session::SessionReader::open(&shifted)
        .unwrap()
        .require_description()
        .unwrap()
        .clone();
    assert_eq!(description.meta["camera_sha256"], sha256_of(&camera));
    assert_eq!(description.meta["camera_file"], camera_arg);
    let (wrong, _) = label_auto(&shifted, &[]);
    let (corrected, out) = label_auto(&shifted, &["--camera", camera_arg]);
    eprintln!(
        "agreement: default mount {default_level:.2} %, shifted session with the default mount {wrong:.2} %, with the corrected mount {corrected:.2} %"
    );
    assert!(
        wrong < default_level - 5.0,
        "the wrong mount labels worse: {wrong} vs {default_level}"
    );
    assert!(
        corrected >= default_level - 1.0 && corrected >= 97.0,
        "the corrected mount is back to the default level: {corrected} vs {default_level}"
    );
    assert!(out.contains(&sha256_of(&camera)[..12]), "{out}");

    // The history shows both changes with the files' digests.
    let zed_sha = sha256_of(&workspace_root().join("assets/camera/zed.toml"));
    let history = selfsense()
        .arg("label")
        .arg(&shifted)
        .arg("--history")
        .run_ok()
        .stdout;
    let changes: Vec<&str> = history
        .lines()
        .filter(|l| l.starts_with("change "))
        .collect();
    assert_eq!(changes.len(), 2, "{history}");
    assert!(
        changes
            .iter()
            .all(|l| l.contains("auto-kinematics") && l.contains("in effect"))
    );
    let cameras: Vec<&str> = history
        .lines()
        .filter(|l| l.trim_start().starts_with("camera "))
        .collect();
    assert_eq!(cameras.len(), 2, "{history}");
    assert!(
        cameras[0].contains("built-in assets/camera/zed.toml") && cameras[0].contains(&zed_sha),
        "{history}"
    );
    assert!(
        cameras[1].contains(camera_arg) && cameras[1].contains(&sha256_of(&camera)),
        "{history}"
    );
    let store = LabelStore::read_for(&shifted).unwrap();
    let [first, second] = store.history() else {
        panic!("two changes")
    };
    assert_eq!(
        second.change.setup.as_ref().unwrap().camera.sha256,
        sha256_of(&camera)
    );
    assert_ne!(first.change.labels, second.change.labels);
    assert_eq!(
        store.current().into_values().collect::<Vec<_>>(),
        second.change.labels
    );
    // Undo restores the labels of the built-in mount.
    let _ = selfsense()
        .arg("label")
        .arg(&shifted)
        .arg("--undo")
        .run_ok();
    let store = LabelStore::read_for(&shifted).unwrap();
    assert_eq!(
        store.current().into_values().collect::<Vec<_>>(),
        first.change.labels
    );
    let history = selfsense()
        .arg("label")
        .arg(&shifted)
        .arg("--history")
        .run_ok()
        .stdout;
    assert!(history.contains("change 2 (undone)"), "{history}");
}

#[test]
fn baxters_urdf_labels_a_session_and_is_named_in_the_history() {
    let dir = TestDir::new();
    // Baxter as a URDF from an independent writer (Python's TOML parser and
    // XML emitter, from our TOML's figures).
    let urdf = dir.join("baxter.urdf");
    let _ = selfsense_tests::python()
        .arg(selfsense_tests::python_script("baxter_urdf.py"))
        .arg(workspace_root().join("assets/robot/baxter.toml"))
        .arg(&urdf)
        .run_ok();
    let session = record(&dir, "s.mcap", "4", &[]);
    let (agreement, out) = label_auto(&session, &["--robot", urdf.to_str().unwrap()]);
    // The URDF's shapes are the TOML's collision shapes.
    assert!(agreement >= 90.0, "{out}");
    let store = LabelStore::read_for(&session).unwrap();
    let setup = store.history()[0].change.setup.clone().unwrap();
    assert_eq!(setup.robot.sha256, sha256_of(&urdf));
    assert!(setup.camera.file.starts_with("built-in"), "{setup:?}");
}

/// A copy of the built-in in-lab scene under another name.
fn kitchen(dir: &TestDir) -> PathBuf {
    let text = std::fs::read_to_string(workspace_root().join("assets/scenes/in_lab.toml")).unwrap();
    let path = dir.join("kitchen.toml");
    std::fs::write(
        &path,
        text.replace("name = \"in_lab\"", "name = \"Ada's kitchen\""),
    )
    .unwrap();
    path
}

/// A labelled mixed session of 20 s at 160×90, mono: arms in view and out.
fn small(dir: &TestDir, name: &str, extra: &[&str]) -> PathBuf {
    let out = dir.join(name);
    let mut args = vec![
        "--class",
        "mixed",
        "--resolution",
        "160x90",
        "--mono",
        "--duration",
        "20",
    ];
    args.extend_from_slice(extra);
    let _ = record_sim(&out, &args);
    let _ = selfsense().arg("label").arg(&out).arg("--auto").run_ok();
    out
}

fn manifest(dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).unwrap()).unwrap()
}

#[test]
fn a_scene_of_ones_own_flows_into_the_session_and_the_datasets_groups() {
    let dir = TestDir::new();
    let file = kitchen(&dir);
    let own = small(
        &dir,
        "kitchen.mcap",
        &["--scene-file", file.to_str().unwrap(), "--seed", "11"],
    );
    let reader = selfsense_recorder::session::SessionReader::open(&own).unwrap();
    assert_eq!(reader.require_description().unwrap().scene, "Ada's kitchen");
    let lab = small(&dir, "lab.mcap", &["--scene", "in_lab", "--seed", "12"]);
    let out = dir.join("d");
    let printed = selfsense()
        .arg("dataset")
        .args([&own, &lab])
        .args(["--size", "16", "-o"])
        .arg(&out)
        .run_ok()
        .stdout;
    let m = manifest(&out);
    assert_eq!(m["split"], "leave_one_scene_out");
    let groups = m["groups"].as_array().unwrap();
    let scenes: Vec<&str> = groups
        .iter()
        .map(|g| g["test_scene"].as_str().unwrap())
        .collect();
    assert_eq!(scenes, ["in_lab", "Ada's kitchen"], "{printed}");
    assert!(printed.contains("unseen Ada's kitchen"), "{printed}");
    // Each group tests on its own scene's items only.
    let sessions = m["sessions"].as_array().unwrap();
    let samples = m["samples"].as_array().unwrap();
    let items = m["items"].as_array().unwrap();
    for g in groups {
        let test = g["test"].as_array().unwrap();
        assert!(!test.is_empty());
        for i in test {
            let item = &items[i.as_u64().unwrap() as usize];
            let sample = &samples[item["image"].as_u64().unwrap() as usize];
            let session = &sessions[sample["session"].as_u64().unwrap() as usize];
            assert_eq!(session["scene"], g["test_scene"]);
        }
    }
    // A scene name the simulator has no file for is refused, saying how.
    let err = selfsense()
        .args([
            "record",
            "--source",
            "sim",
            "--scene",
            "kitchen",
            "--duration",
            "1",
            "-o",
        ])
        .arg(dir.join("never.mcap"))
        .run_expecting(1)
        .stderr;
    assert!(err.contains("--scene-file"), "{err}");
    // …while a recording from ROS 2 takes any name (refused here only for
    // a flag of the simulator's).
    let err = selfsense()
        .args(["record", "--source", "ros2", "--scene-file"])
        .arg(&file)
        .arg("-o")
        .arg(dir.join("never.mcap"))
        .run_expecting(2)
        .stderr;
    assert!(err.contains("--source sim"), "{err}");
}

#[test]
fn too_few_scenes_offer_a_seeded_random_split() {
    let dir = TestDir::new();
    let a = small(&dir, "a.mcap", &["--scene", "front_towel", "--seed", "11"]);
    let b = small(&dir, "b.mcap", &["--scene", "front_towel", "--seed", "12"]);
    let err = selfsense()
        .arg("dataset")
        .args([&a, &b])
        .arg("-o")
        .arg(dir.join("refused"))
        .run_expecting(1)
        .stderr;
    assert!(
        err.contains("only one scene")
            && err.contains("front_towel")
            && err.contains("--split random"),
        "{err}"
    );
    assert!(!dir.join("refused").exists(), "nothing written");
    let build = |name: &str, seed: &str| {
        let out = dir.join(name);
        let _ = selfsense()
            .arg("dataset")
            .args([&a, &b])
            .args(["--size", "16", "--split", "random", "--seed", seed, "-o"])
            .arg(&out)
            .run_ok();
        manifest(&out)
    };
    let (one, again, other) = (build("one", "7"), build("again", "7"), build("other", "8"));
    assert_eq!(one["split"], "random");
    let groups = one["groups"].as_array().unwrap();
    assert_eq!(groups.len(), 1);
    let g = &groups[0];
    assert_eq!(g["test_scene"], "");
    let n = |key: &str| g[key].as_array().unwrap().len();
    // The confounding cases split into train, validation and test; the
    // test pool's samples, a fifth of them, also as recorded (case 0).
    let items = one["items"].as_array().unwrap();
    let paired = items.iter().filter(|i| i["case"] != 0).count();
    assert_eq!(n("train") + n("validation") + n("test"), paired);
    assert_eq!(n("unpaired"), items.len() - paired);
    let samples = one["samples"].as_array().unwrap().len();
    assert_eq!(n("unpaired"), (samples as f64 * 0.2).round() as usize);
    assert_eq!(one["groups"], again["groups"], "same seed, same split");
    assert_ne!(
        one["groups"], other["groups"],
        "another seed, another split"
    );
}

#[test]
fn bad_set_up_files_are_errors_naming_the_file() {
    let dir = TestDir::new();
    let session = record(&dir, "s.mcap", "1", &[]);
    let malformed = dir.join("malformed.toml");
    std::fs::write(&malformed, "name = \"zed\"\nwidth = [\n").unwrap();
    let urdf = dir.join("broken.urdf");
    std::fs::write(
        &urdf,
        r#"<robot name="r"><link name="base"/><joint name="j" type="fixed"><parent link="base"/><child link="arm"/></joint></robot>"#,
    )
    .unwrap();
    let missing = dir.join("missing.toml");
    let cases: [(&str, &Path, &[&str]); 4] = [
        ("--camera", &missing, &["cannot open"]),
        ("--camera", &malformed, &["camera description"]),
        (
            "--robot",
            &urdf,
            &["\"j\"", "\"arm\"", "no link has that name"],
        ),
        ("--scene-file", &missing, &["scene file", "cannot open"]),
    ];
    for (flag, file, words) in cases {
        let err = if flag == "--scene-file" {
            selfsense()
                .args(["record", "--source", "sim", "--duration", "1", flag])
                .arg(file)
                .arg("-o")
                .arg(dir.join("never.mcap"))
                .run_expecting(1)
                .stderr
        } else {
            selfsense()
                .arg("label")
                .arg(&session)
                .args(["--auto", flag])
                .arg(file)
                .run_expecting(1)
                .stderr
        };
        assert!(err.contains(&file.display().to_string()), "{flag}: {err}");
        for word in words {
            assert!(err.contains(word), "{flag} {word:?}: {err}");
        }
        assert!(!err.contains("panicked"), "{err}");
    }
    // The same robot file refused by the simulator too, before it records.
    let err = selfsense()
        .args(["record", "--source", "sim", "--duration", "1", "--robot"])
        .arg(&urdf)
        .arg("-o")
        .arg(dir.join("never.mcap"))
        .run_expecting(1)
        .stderr;
    assert!(err.contains("broken.urdf"), "{err}");
    assert!(!dir.join("never.mcap").exists());
}
