//! The simulator's rig from the command line: `--rig ideal` is the
//! simulator as it was and `--rig realistic` is seeded; a session records
//! its rig by name and digest; `record --source sim` pairs within the rig's
//! slop unless told otherwise; a mount off its nominal place costs the
//! labeller agreement and puts its coverage off the truth, which the true
//! mount written by `sim --write-true-camera` gives back; bad rig files are
//! errors naming them.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use std::path::{Path, PathBuf};

use selfsense_labeler::store::LabelStore;
use selfsense_recorder::session::{SampleJoin, SessionReader};
use selfsense_tests::{TestDir, label_auto, record_sim, selfsense, workspace_root};

/// Every file of a snapshot directory, by name, with its bytes.
fn snapshot(dir: &TestDir, name: &str, rig: Option<&str>) -> Vec<(String, Vec<u8>)> {
    let out = dir.join(name);
    let mut cmd = selfsense().arg("sim").arg("--snapshot").arg(&out).args([
        "--resolution",
        "160x90",
        "--seed",
        "4",
    ]);
    if let Some(rig) = rig {
        cmd = cmd.args(["--rig", rig]);
    }
    let _ = cmd.run_ok();
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    files.sort();
    assert!(files.len() >= 16, "{}", files.len());
    files
}

#[test]
fn the_realistic_rig_is_the_default_and_seeded_and_every_frame_differs_from_the_ideal() {
    let dir = TestDir::new();
    let default = snapshot(&dir, "default", None);
    assert_eq!(default, snapshot(&dir, "realistic", Some("realistic")));
    assert_eq!(default, snapshot(&dir, "again", Some("realistic")));
    let ideal = snapshot(&dir, "ideal", Some("ideal"));
    let differ = default
        .iter()
        .zip(&ideal)
        .filter(|(a, b)| a.1 != b.1)
        .count();
    assert_eq!(differ, default.len(), "every realistic frame differs");
}

fn write(dir: &TestDir, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

/// Samples and unpaired images, from `record`'s summary line.
fn samples_and_unpaired(stdout: &str) -> (u64, u64) {
    let line = stdout
        .lines()
        .find(|l| l.contains("synchronised samples"))
        .unwrap_or_else(|| panic!("{stdout}"));
    let numbers: Vec<u64> = line
        .split(|c: char| !c.is_ascii_digit())
        .filter_map(|w| w.parse().ok())
        .collect();
    (numbers[0], numbers[1])
}

#[test]
fn a_session_records_its_rig_and_pairs_within_its_slop() {
    let dir = TestDir::new();
    // Frames stamped 90 ms early: the first ones lie before the first
    // joint state by more than the default 20 ms.
    let rig = write(
        &dir,
        "early.toml",
        "[clock]\ncamera_offset_ms = -90.0\npairing_slop_ms = 100.0\n",
    );
    let rig_arg = rig.to_str().unwrap();
    let base = [
        "--mono",
        "--resolution",
        "160x90",
        "--duration",
        "3",
        "--rig",
        rig_arg,
    ];
    let wide = dir.join("wide.mcap");
    let (wide_samples, unpaired) = samples_and_unpaired(&record_sim(&wide, &base).stdout);
    assert!(
        wide_samples >= 40 && unpaired == 0,
        "the rig's 100 ms slop pairs every frame: {wide_samples} {unpaired}"
    );
    let skews: Vec<i64> = SampleJoin::open(&wide)
        .unwrap()
        .map(|s| s.unwrap().skew_nanos)
        .collect();
    assert!(skews.iter().any(|s| s.abs() > 20_000_000), "{skews:?}");
    assert!(skews.iter().all(|s| s.abs() <= 100_000_000), "{skews:?}");
    let mut narrow_args = base.to_vec();
    narrow_args.extend(["--max-interval-ms", "20"]);
    let narrow = dir.join("narrow.mcap");
    let (samples, unpaired) = samples_and_unpaired(&record_sim(&narrow, &narrow_args).stdout);
    assert!(
        unpaired >= 1 && (samples + unpaired).abs_diff(wide_samples) <= 1,
        "{samples} {unpaired} of {wide_samples}"
    );

    // The session names its rig and its digest, and nothing of its values.
    let meta = SessionReader::open(&wide)
        .unwrap()
        .require_description()
        .unwrap()
        .meta
        .clone();
    assert_eq!(meta["rig"], rig_arg);
    assert_eq!(
        meta["rig_sha256"],
        selfsense_body::setup::sha256_hex(&std::fs::read(&rig).unwrap())
    );
    let plain = dir.join("plain.mcap");
    let _ = record_sim(
        &plain,
        &["--mono", "--resolution", "160x90", "--duration", "1"],
    );
    let meta = SessionReader::open(&plain)
        .unwrap()
        .require_description()
        .unwrap()
        .meta
        .clone();
    assert_eq!(meta["rig"], "ideal");
    assert_eq!(
        meta["rig_sha256"],
        selfsense_body::setup::sha256_hex(
            &std::fs::read(workspace_root().join("assets/rigs/ideal.toml")).unwrap()
        )
    );
    assert!(
        !meta
            .keys()
            .any(|k| k.contains("offset") || k.contains("latency")),
        "{meta:?}"
    );
}

/// How far the labeller's coverage of each sample lies from the ground
/// truth's visible share, on average, for the labels now in effect.
fn coverage_error(session: &Path) -> f64 {
    let labels = LabelStore::read_for(session).unwrap().current();
    let errors: Vec<f64> = SampleJoin::stream(session)
        .unwrap()
        .map(|s| {
            let s = s.unwrap();
            let coverage = labels[&s.stamp_nanos].coverage.unwrap();
            (coverage - s.visible_fraction.unwrap()).abs()
        })
        .collect();
    errors.iter().sum::<f64>() / errors.len() as f64
}

#[test]
fn an_offset_mount_costs_agreement_and_the_true_camera_gives_it_back() {
    let dir = TestDir::new();
    let rig = write(
        &dir,
        "offset.toml",
        "[mount]\noffset_xyz_m = [0.0, 0.02, 0.02]\noffset_rpy_deg = [0.0, 2.0, 2.0]\n",
    );
    let rig_arg = rig.to_str().unwrap();
    let session = |name: &str, extra: &[&str]| {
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
            "40",
        ];
        args.extend_from_slice(extra);
        let _ = record_sim(&out, &args);
        out
    };
    let ideal_session = session("ideal.mcap", &[]);
    let ideal = label_auto(&ideal_session, &[]).0;
    let ideal_error = coverage_error(&ideal_session);
    let offset_session = session("offset.mcap", &["--rig", rig_arg]);
    let nominal = label_auto(&offset_session, &[]).0;
    let nominal_error = coverage_error(&offset_session);
    let true_camera = dir.join("true.toml");
    let _ = selfsense()
        .args(["sim", "--rig", rig_arg, "--write-true-camera"])
        .arg(&true_camera)
        .run_ok();
    let text = std::fs::read_to_string(&true_camera).unwrap();
    assert!(text.contains("mount_yaw_left_rad"), "{text}");
    let corrected = label_auto(
        &offset_session,
        &["--camera", true_camera.to_str().unwrap()],
    )
    .0;
    let corrected_error = coverage_error(&offset_session);
    eprintln!(
        "agreement: ideal {ideal:.2} %, offset mount labelled nominally {nominal:.2} %, with the true mount {corrected:.2} %; \
         mean coverage error {ideal_error:.5}, {nominal_error:.5}, {corrected_error:.5}"
    );
    // Only samples near the self threshold can flip, so the agreement
    // falls a little; how far the labeller's coverage lies from the truth
    // shows the wrong mount on every sample with the arms in view.
    assert!(
        nominal < ideal,
        "the nominal mount labels worse: {nominal} vs {ideal}"
    );
    assert!(
        nominal_error > 4.0 * ideal_error,
        "{nominal_error} vs {ideal_error}"
    );
    assert!(
        (corrected - ideal).abs() <= 0.2,
        "the true mount is back: {corrected} vs {ideal}"
    );
    assert!(
        corrected_error < 1.5 * ideal_error && corrected_error < nominal_error / 4.0,
        "{corrected_error} vs {ideal_error} and {nominal_error}"
    );
}

#[test]
fn bad_rig_files_are_errors_naming_the_file_and_the_key() {
    let dir = TestDir::new();
    let out = dir.join("s.mcap");
    let missing = dir.join("missing.toml");
    let cases = [
        (
            write(&dir, "typo.toml", "[clock]\njoint_latncy_ms = 4.0\n"),
            vec!["typo.toml", "joint_latncy_ms"],
        ),
        (
            write(
                &dir,
                "far.toml",
                "[mount]\noffset_rpy_deg = [0.0, 5.0, 0.0]\n",
            ),
            vec!["far.toml", "mount.offset_rpy_deg (pitch)", "-3 to 3"],
        ),
        (missing.clone(), vec!["missing.toml", "ideal", "realistic"]),
    ];
    for (rig, words) in cases {
        let err = selfsense()
            .args(["record", "--source", "sim", "--duration", "1", "--rig"])
            .arg(&rig)
            .arg("-o")
            .arg(&out)
            .run_expecting(1)
            .stderr;
        for word in words {
            assert!(err.contains(word), "{word}: {err}");
        }
        assert!(!out.exists(), "nothing recorded");
    }
}
