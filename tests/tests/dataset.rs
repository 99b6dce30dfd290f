//! The dataset builder on labelled simulator sessions.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use selfsense_labeler::dataset::{Manifest, PROPRIO_LEN};
use selfsense_tests::{SCENES, TestDir, labelled_scene_sessions, record_sim, selfsense};

#[test]
fn builds_groups_and_cases_deterministically() {
    let dir = TestDir::new();
    let sessions = labelled_scene_sessions(&dir, "160x90", "8");
    let build_with = |name: &str, extra: &[&str]| {
        let out = dir.join(name);
        let _ = selfsense()
            .arg("dataset")
            .args(&sessions)
            .args(["--size", "32", "--seed", "5", "--case5"])
            .args(extra)
            .arg("-o")
            .arg(&out)
            .run_ok();
        out
    };
    let build = |name: &str| build_with(name, &[]);
    let a = build("a");
    let b = build("b");
    for file in ["images.u8", "proprio.f32", "manifest.json"] {
        assert!(
            std::fs::read(a.join(file)).unwrap() == std::fs::read(b.join(file)).unwrap(),
            "{file} differs between two builds"
        );
    }
    let manifest: Manifest =
        serde_json::from_slice(&std::fs::read(a.join("manifest.json")).unwrap()).unwrap();
    let n = manifest.samples.len();
    // Eight 8 s sessions at 15 fps; the last frame of a session may fall past its duration.
    assert!((8 * 118..=8 * 120).contains(&n), "{n} samples");
    assert_eq!(
        std::fs::metadata(a.join("images.u8")).unwrap().len() as usize,
        n * 32 * 32 * 3
    );
    assert_eq!(
        std::fs::metadata(a.join("proprio.f32")).unwrap().len() as usize,
        n * PROPRIO_LEN * 4
    );
    assert_eq!(manifest.groups.len(), 4);
    for (g, scene) in manifest.groups.iter().zip(SCENES) {
        assert_eq!(g.test_scene, scene);
        let test_scenes: std::collections::HashSet<&str> = g
            .test
            .iter()
            .map(|&i| {
                manifest.sessions[manifest.samples[manifest.items[i].image].session]
                    .scene
                    .as_str()
            })
            .collect();
        assert_eq!(
            test_scenes.len(),
            1,
            "the test set is the unseen scene only"
        );
        let total = g.train.len() + g.validation.len();
        assert!(
            (g.validation.len() as f64 / total as f64 - 0.2).abs() < 0.01,
            "80/20 split"
        );
        assert!(
            g.train
                .iter()
                .chain(&g.validation)
                .all(|i| !g.test.contains(i))
        );
    }
    // Provenance: each item's parts come from real samples with the right labels.
    for item in &manifest.items {
        let image = &manifest.samples[item.image];
        let proprio = &manifest.samples[item.proprio];
        match item.case {
            1 => assert!(
                image.tag == selfsense_labeler::Tag::SelfInView && item.image == item.proprio
            ),
            3 => assert!(
                image.tag == selfsense_labeler::Tag::SelfInView
                    && proprio.tag == selfsense_labeler::Tag::Environment
            ),
            4 => assert!(
                image.tag == selfsense_labeler::Tag::Environment
                    && proprio.tag == selfsense_labeler::Tag::SelfInView
            ),
            _ => {}
        }
    }
    assert!(
        manifest
            .statistics
            .values()
            .all(|cases| cases.contains_key("case1") && cases.contains_key("case4"))
    );

    // --min-confidence keeps exactly the samples whose label is at least that certain.
    let c = build_with("c", &["--min-confidence", "0.95"]);
    let curated: Manifest =
        serde_json::from_slice(&std::fs::read(c.join("manifest.json")).unwrap()).unwrap();
    let kept: std::collections::HashSet<(std::path::PathBuf, u64)> = curated
        .samples
        .iter()
        .map(|s| {
            (
                curated.sessions[s.session].path.clone(),
                s.image_stamp_nanos,
            )
        })
        .collect();
    let mut left_out = 0;
    for s in &manifest.samples {
        let path = &manifest.sessions[s.session].path;
        let labels = selfsense_labeler::store::LabelStore::open_for(path)
            .unwrap()
            .current();
        let certain = labels[&s.image_stamp_nanos].confidence >= 0.95;
        assert_eq!(
            kept.contains(&(path.clone(), s.image_stamp_nanos)),
            certain,
            "kept if and only if confidence >= 0.95"
        );
        left_out += usize::from(!certain);
    }
    assert!(
        left_out > 0,
        "these sessions have arms entering and leaving view"
    );
    let refused = selfsense()
        .arg("dataset")
        .args(&sessions)
        .args(["--min-confidence", "0.3", "-o"])
        .arg(dir.join("d"))
        .run_expecting(1);
    assert!(
        refused.stderr.contains("--min-confidence"),
        "{}",
        refused.stderr
    );
}

#[test]
fn masks_outline_the_arms_the_labels_counted() {
    let dir = TestDir::new();
    let sessions = labelled_scene_sessions(&dir, "160x90", "8");
    let build = |name: &str, extra: &[&str]| {
        let out = dir.join(name);
        let _ = selfsense()
            .arg("dataset")
            .args(&sessions)
            .args(["--size", "32"])
            .args(extra)
            .arg("-o")
            .arg(&out)
            .run_ok();
        out
    };
    let plain = build("plain", &[]);
    let masked = build("masked", &["--masks"]);
    let read = |dir: &std::path::Path| -> Manifest {
        serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).unwrap()).unwrap()
    };
    let (a, b) = (read(&plain), read(&masked));
    assert!(!a.masks && b.masks);
    assert!(!plain.join("masks.u8").exists());
    assert_eq!(a.items, b.items, "masks change nothing else");
    assert_eq!(
        std::fs::read(plain.join("images.u8")).unwrap(),
        std::fs::read(masked.join("images.u8")).unwrap()
    );
    let masks = std::fs::read(masked.join("masks.u8")).unwrap();
    assert_eq!(masks.len(), b.samples.len() * 32 * 32);
    // Each mask covers about as much of the image as the label's coverage,
    // rendered at another resolution by the labeller.
    let (mut compared, mut empty_without_arms, mut without_arms) = (0, 0, 0);
    for (s, mask) in b.samples.iter().zip(masks.chunks_exact(32 * 32)) {
        let path = &b.sessions[s.session].path;
        let labels = selfsense_labeler::store::LabelStore::open_for(path)
            .unwrap()
            .current();
        let coverage = labels[&s.image_stamp_nanos].coverage.unwrap();
        let covered = mask.iter().map(|&m| f64::from(m)).sum::<f64>() / (255.0 * 1024.0);
        if coverage == 0.0 {
            without_arms += 1;
            empty_without_arms += usize::from(mask.iter().all(|&m| m == 0));
        } else if coverage > 0.05 {
            compared += 1;
            assert!(
                (covered - coverage).abs() <= 0.25 * coverage,
                "mask covers {covered:.3}, the label counted {coverage:.3}"
            );
        }
    }
    assert!(compared > 50, "{compared} samples with arms well in view");
    assert!(
        empty_without_arms * 100 >= without_arms * 99,
        "{empty_without_arms} of {without_arms} samples without arms have empty masks"
    );
    // A rebuild without masks does not leave an earlier build's behind.
    let _ = selfsense()
        .arg("dataset")
        .args(&sessions)
        .args(["--size", "32", "-o"])
        .arg(&masked)
        .run_ok();
    assert!(!read(&masked).masks && !masked.join("masks.u8").exists());
}

#[test]
fn an_unlabelled_session_is_a_clear_error() {
    let dir = TestDir::new();
    let path = dir.join("raw.mcap");
    let _ = record_sim(
        &path,
        &["--resolution", "160x90", "--mono", "--duration", "2"],
    );
    let err = selfsense()
        .arg("dataset")
        .arg(&path)
        .args(["--split", "random", "-o"])
        .arg(dir.join("d"))
        .run_expecting(1)
        .stderr;
    assert!(
        err.contains("has no label") && err.contains("selfsense label"),
        "{err}"
    );
}

#[test]
fn joint_names_that_differ_between_sessions_are_a_clear_error() {
    use selfsense_recorder::topics::BAXTER_JOINT_NAMES;
    use selfsense_tests::fixtures::write_one_sample_session;
    let dir = TestDir::new();
    let a = dir.join("a.mcap");
    let b = dir.join("b.mcap");
    write_one_sample_session(&a, "in_lab", &BAXTER_JOINT_NAMES, true);
    let mut extra = BAXTER_JOINT_NAMES.to_vec();
    extra.push("head_tilt");
    write_one_sample_session(&b, "front_glass", &extra, true);
    let csv = dir.join("labels.csv");
    std::fs::write(
        &csv,
        "stamp_nanos,tag,confidence,provenance,image_self,proprio_self,coverage\n2000,self,1,manual,true,true,0.5\n",
    )
    .unwrap();
    for session in [&a, &b] {
        let _ = selfsense()
            .arg("label")
            .arg(session)
            .arg("--import")
            .arg(&csv)
            .run_ok();
    }
    // Each alone builds; together they are refused, naming both files.
    let _ = selfsense()
        .arg("dataset")
        .arg(&a)
        .args(["--split", "random", "-o"])
        .arg(dir.join("ok"))
        .run_ok();
    let err = selfsense()
        .arg("dataset")
        .args([&a, &b])
        .args(["--split", "random", "-o"])
        .arg(dir.join("d"))
        .run_expecting(1)
        .stderr;
    assert!(
        err.contains("joint names differ")
            && err.contains("only here: [\"head_tilt\"]")
            && err.contains("a.mcap")
            && err.contains("b.mcap"),
        "{err}"
    );
}
