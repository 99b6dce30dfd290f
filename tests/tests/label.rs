//! Issue 5 (first part): automatic labels from kinematics against the
//! simulator's ground truth, the sidecar's history, CSV/NDJSON exchange.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use selfsense_tests::{TestDir, record_sim, selfsense};

fn record(
    dir: &TestDir,
    name: &str,
    scene: &str,
    class: &str,
    extra: &[&str],
) -> std::path::PathBuf {
    let out = dir.join(name);
    let mut args = vec![
        "--scene",
        scene,
        "--class",
        class,
        "--seed",
        "11",
        "--resolution",
        "320x180",
        "--mono",
        "--duration",
        "20",
    ];
    args.extend_from_slice(extra);
    let _ = record_sim(&out, &args);
    out
}

#[test]
fn automatic_labels_agree_with_ground_truth() {
    let dir = TestDir::new();
    for scene in ["front_computers", "front_glass"] {
        let session = record(&dir, &format!("{scene}.mcap"), scene, "mixed", &[]);
        let out = selfsense()
            .arg("label")
            .arg(&session)
            .arg("--auto")
            .run_ok()
            .stdout;
        let line = out
            .lines()
            .find(|l| l.starts_with("agreement"))
            .unwrap_or_else(|| panic!("{out}"));
        let percent: f64 = line
            .split_whitespace()
            .find_map(|w| w.parse().ok())
            .unwrap();
        assert!(percent >= 99.0, "{scene}: {line}");
        let counts = out.lines().next().unwrap();
        assert!(counts.contains("labelled 300 samples"), "{counts}");
        assert!(
            !counts.contains(" 0 self") && !counts.contains(" 0 environment"),
            "a mixed session has both: {counts}"
        );
    }
}

#[test]
fn sidecar_keeps_history_and_exchanges_labels() {
    let dir = TestDir::new();
    let session = record(&dir, "s.mcap", "in_lab", "self", &[]);
    let before = std::fs::read(&session).unwrap();
    let csv = dir.join("labels.csv");
    let _ = selfsense()
        .arg("label")
        .arg(&session)
        .arg("--auto")
        .arg("--export")
        .arg(&csv)
        .run_ok();
    assert_eq!(
        std::fs::read(&session).unwrap(),
        before,
        "labelling never rewrites the recording"
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(text.lines().count(), 301, "header and 300 samples");
    // Flip every label by hand in the CSV and import it as a change.
    let flipped: String = text
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i == 0 {
                format!("{l}\n")
            } else {
                let swapped = if l.contains(",self,") {
                    l.replace(",self,", ",environment,")
                } else {
                    l.replace(",environment,", ",self,")
                };
                format!("{swapped}\n")
            }
        })
        .collect();
    let edited = dir.join("edited.csv");
    std::fs::write(&edited, flipped).unwrap();
    let _ = selfsense()
        .arg("label")
        .arg(&session)
        .arg("--import")
        .arg(&edited)
        .run_ok();
    let after_import = dir.join("after.ndjson");
    let _ = selfsense()
        .arg("label")
        .arg(&session)
        .arg("--export")
        .arg(&after_import)
        .run_ok();
    let imported = std::fs::read_to_string(&after_import).unwrap();
    assert!(
        imported.lines().all(|l| l.contains("\"imported\"")),
        "imported labels are marked so"
    );
    let _ = selfsense()
        .arg("label")
        .arg(&session)
        .arg("--undo")
        .arg("--export")
        .arg(&csv)
        .run_ok();
    assert_eq!(
        std::fs::read_to_string(&csv).unwrap(),
        text,
        "undo restores the automatic labels exactly"
    );
    let _ = selfsense()
        .arg("label")
        .arg(&session)
        .arg("--redo")
        .arg("--export")
        .arg(&after_import)
        .run_ok();
    assert!(
        std::fs::read_to_string(&after_import)
            .unwrap()
            .contains("\"imported\"")
    );
}

#[test]
fn bad_input_is_a_clear_error() {
    let dir = TestDir::new();
    let session = dir.join("nocam.mcap");
    selfsense_tests::fixtures::write_one_sample_session(
        &session,
        "in_lab",
        &selfsense_recorder::topics::BAXTER_JOINT_NAMES,
        false,
    );
    let err = selfsense()
        .arg("label")
        .arg(&session)
        .arg("--auto")
        .run_expecting(1)
        .stderr;
    assert!(
        err.contains("no camera info") && err.contains("nocam.mcap"),
        "{err}"
    );

    let session = record(&dir, "ok.mcap", "in_lab", "self", &[]);
    let sidecar = dir.join("ok.mcap.labels.ndjson");
    let _ = selfsense()
        .arg("label")
        .arg(&session)
        .arg("--auto")
        .run_ok();
    let mut text = std::fs::read_to_string(&sidecar).unwrap();
    text.insert_str(text.find('\n').unwrap() + 1, "{not json\n");
    std::fs::write(&sidecar, &text).unwrap();
    let err = selfsense()
        .arg("label")
        .arg(&session)
        .arg("--auto")
        .run_expecting(1)
        .stderr;
    assert!(err.contains("line 2") && err.contains("intact"), "{err}");
    assert_eq!(
        std::fs::read_to_string(&sidecar).unwrap(),
        text,
        "a corrupt sidecar is never rewritten"
    );
}
