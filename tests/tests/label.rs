//! Automatic labels from kinematics against the
//! simulator's ground truth, the sidecar's history, CSV/NDJSON exchange.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use selfsense_tests::{TestDir, label_auto, record_sim, selfsense};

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
        let (percent, out) = label_auto(&session, &[]);
        assert!(percent >= 99.0, "{scene}: {out}");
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

/// The reference fixture session, its sidecar and its sample stamps.
fn reference_session(dir: &TestDir) -> (std::path::PathBuf, std::path::PathBuf, Vec<u64>) {
    let session = dir.join("r.mcap");
    let _ = selfsense_tests::fixtures::write_reference_session(
        &session,
        selfsense_recorder::session::ChunkCompression::None,
    );
    let stamps = selfsense_labeler::ui::index::SampleIndex::build(&session)
        .unwrap()
        .samples
        .iter()
        .map(|s| s.stamp_nanos)
        .collect();
    let sidecar = selfsense_labeler::store::sidecar_path(&session);
    (session, sidecar, stamps)
}

const CSV_HEADER: &str = "stamp_nanos,tag,confidence,provenance,image_self,proprio_self,coverage";

#[test]
fn imports_refuse_non_finite_or_out_of_range_values_and_foreign_stamps() {
    let dir = TestDir::new();
    let (session, sidecar, stamps) = reference_session(&dir);
    let good_row = format!("{},self,0.9,manual,,,", stamps[0]);
    let good = dir.join("good.csv");
    std::fs::write(&good, format!("{CSV_HEADER}\n{good_row}\n")).unwrap();
    let _ = selfsense()
        .arg("label")
        .arg(&session)
        .arg("--import")
        .arg(&good)
        .run_ok();
    let before = std::fs::read(&sidecar).unwrap();
    let s = stamps[1];
    let stranger = stamps.iter().max().unwrap() + 1;
    for (name, row, needle) in [
        (
            "nan.csv",
            format!("{s},self,NaN,manual,,,"),
            "confidence NaN".to_owned(),
        ),
        (
            "inf.csv",
            format!("{s},self,inf,manual,,,"),
            "confidence inf".to_owned(),
        ),
        (
            "low.csv",
            format!("{s},environment,0.2,manual,,,"),
            "confidence 0.2".to_owned(),
        ),
        (
            "high.csv",
            format!("{s},self,1.5,manual,,,"),
            "confidence 1.5".to_owned(),
        ),
        (
            "coverage.csv",
            format!("{s},self,0.9,manual,,,NaN"),
            "coverage NaN".to_owned(),
        ),
        (
            "stranger.csv",
            format!("{stranger},self,0.9,manual,,,"),
            format!("stamp {stranger}"),
        ),
    ] {
        let file = dir.join(name);
        std::fs::write(&file, format!("{CSV_HEADER}\n{good_row}\n{row}\n")).unwrap();
        let err = selfsense()
            .arg("label")
            .arg(&session)
            .arg("--import")
            .arg(&file)
            .run_expecting(1)
            .stderr;
        assert!(
            err.contains(&needle) && err.contains("(line 3)") && err.trim_end().ends_with(name),
            "{name}: {err}"
        );
        assert_eq!(
            std::fs::read(&sidecar).unwrap(),
            before,
            "{name}: nothing saved"
        );
    }
    let ndjson = dir.join("huge.ndjson");
    std::fs::write(
        &ndjson,
        format!(r#"{{"stamp_nanos":{s},"tag":"self","confidence":1e39,"provenance":"manual"}}"#),
    )
    .unwrap();
    let err = selfsense()
        .arg("label")
        .arg(&session)
        .arg("--import")
        .arg(&ndjson)
        .run_expecting(1)
        .stderr;
    assert!(err.contains("(line 1)"), "{err}");
    assert_eq!(std::fs::read(&sidecar).unwrap(), before);
    let out = selfsense()
        .arg("label")
        .arg(&session)
        .arg("--export")
        .arg(dir.join("after.csv"))
        .run_ok()
        .stdout;
    assert!(out.contains("exported 1 labels"), "{out}");
}

#[test]
fn export_onto_the_sidecar_itself_is_refused() {
    let dir = TestDir::new();
    let (session, sidecar, stamps) = reference_session(&dir);
    let good = dir.join("good.csv");
    std::fs::write(
        &good,
        format!("{CSV_HEADER}\n{},self,0.9,manual,,,\n", stamps[0]),
    )
    .unwrap();
    let _ = selfsense()
        .arg("label")
        .arg(&session)
        .arg("--import")
        .arg(&good)
        .run_ok();
    let before = std::fs::read(&sidecar).unwrap();
    let dotted = dir.path().join(".").join("r.mcap.labels.ndjson");
    for target in [&sidecar, &dotted] {
        for extra in [&[][..], &["--undo"][..]] {
            let err = selfsense()
                .arg("label")
                .arg(&session)
                .args(extra)
                .arg("--export")
                .arg(target)
                .run_expecting(1)
                .stderr;
            assert!(
                err.contains("refusing to export labels over a label sidecar"),
                "{err}"
            );
            assert_eq!(
                std::fs::read(&sidecar).unwrap(),
                before,
                "the journal is kept, and nothing is done before the export is refused"
            );
        }
    }
}

#[test]
fn an_old_sidecar_with_lost_confidences_says_which_line_and_can_be_undone() {
    let dir = TestDir::new();
    let (session, sidecar, stamps) = reference_session(&dir);
    let good = dir.join("good.csv");
    std::fs::write(
        &good,
        format!("{CSV_HEADER}\n{},self,0.9,manual,,,\n", stamps[0]),
    )
    .unwrap();
    let _ = selfsense()
        .arg("label")
        .arg(&session)
        .arg("--import")
        .arg(&good)
        .run_ok();
    // What the older version wrote for an imported NaN: change 2, `null`.
    let mut text = std::fs::read_to_string(&sidecar).unwrap();
    let change = text.lines().nth(1).unwrap().to_owned();
    assert!(change.contains(r#""confidence":0.9"#), "{change}");
    text.push_str(
        &change
            .replace(r#""id":1"#, r#""id":2"#)
            .replace(r#""confidence":0.9"#, r#""confidence":null"#),
    );
    text.push('\n');
    std::fs::write(&sidecar, &text).unwrap();
    let export = dir.join("e.csv");
    let err = selfsense()
        .arg("label")
        .arg(&session)
        .arg("--export")
        .arg(&export)
        .run_expecting(1)
        .stderr;
    assert!(
        err.contains("line 3") && err.contains("change 2") && err.contains("--undo"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(&sidecar).unwrap(),
        text,
        "nothing changed"
    );
    let out = selfsense()
        .arg("label")
        .arg(&session)
        .arg("--undo")
        .run_ok()
        .stdout;
    assert!(out.contains("undid change 2"), "{out}");
    let out = selfsense()
        .arg("label")
        .arg(&session)
        .arg("--export")
        .arg(&export)
        .run_ok()
        .stdout;
    assert!(out.contains("exported 1 labels"), "{out}");
}
