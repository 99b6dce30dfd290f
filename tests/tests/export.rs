//! `selfsense export --format lerobot`: simulated sessions, labelled
//! automatically, exported and read back by independent readers (pyarrow,
//! `PyAV`, `mcap_ros2`: `tests/python/lerobot_check.py`), and the refusals that
//! leave nothing behind.

#![allow(
    clippy::unwrap_used,
    reason = "test helpers panic on purpose with the failing command"
)]

use std::path::{Path, PathBuf};

use selfsense_tests::{TestDir, python, python_script, record_sim, selfsense};

/// The least PSNR a video frame may have against its session's image:
/// yuv420p halves the chroma of these small synthetic frames, which alone
/// costs them a few dB.
const MIN_PSNR_DB: &str = "28";

/// Records a simulated session (160×90, mono, 15 fps) of `scene` and `class`.
fn session(
    dir: &TestDir,
    name: &str,
    scene: &str,
    class: &str,
    seed: &str,
    extra: &[&str],
) -> PathBuf {
    let path = dir.join(name);
    let mut args = vec![
        "--scene",
        scene,
        "--class",
        class,
        "--seed",
        seed,
        "--mono",
        "--duration",
        "5",
    ];
    if !extra.contains(&"--resolution") {
        args.extend(["--resolution", "160x90"]);
    }
    args.extend(extra);
    let _ = record_sim(&path, &args);
    path
}

fn label(session: &Path) -> PathBuf {
    let _ = selfsense().arg("label").arg(session).arg("--auto").run_ok();
    let csv = session.with_extension("csv");
    let _ = selfsense()
        .arg("label")
        .arg(session)
        .arg("--export")
        .arg(&csv)
        .run_ok();
    csv
}

fn export(sessions: &[&Path], out: &Path, extra: &[&str]) -> selfsense_tests::Cmd {
    selfsense()
        .args(["export", "--format", "lerobot"])
        .args(sessions)
        .args(extra)
        .arg("-o")
        .arg(out)
}

/// The entries of `dir`, by name.
fn entries(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

#[test]
fn lerobot_export_matches_its_sessions() {
    let dir = TestDir::new();
    let a = session(&dir, "a.mcap", "front_computers", "self", "5", &[]);
    let b = session(&dir, "b.mcap", "in_lab", "environment", "21", &[]);
    let (a_csv, b_csv) = (label(&a), label(&b));
    let out = dir.join("lerobot");
    let run = export(&[&a, &b], &out, &[]).run_ok();
    assert!(run.stdout.contains("2 episodes"), "{}", run.stdout);
    assert!(run.stderr.contains("writing 2/2"), "{}", run.stderr);
    let check = python()
        .arg(python_script("lerobot_check.py"))
        .arg(&out)
        .arg(MIN_PSNR_DB)
        .args([&a, &a_csv, &b, &b_csv])
        .run_ok();
    let summary: serde_json::Value = serde_json::from_str(check.stdout.trim()).unwrap();
    assert_eq!(summary["episodes"], 2, "{summary}");
    assert_eq!(summary["fps"], 15, "{summary}");
    assert_eq!(summary["size"], serde_json::json!([160, 90]), "{summary}");
    // Five seconds at 15 fps each, every sample a frame.
    let frames = summary["frames"].as_u64().unwrap();
    assert!((140..=150).contains(&frames), "{summary}");
    // The self session shows the arms in some frames, the environment
    // session in none: the labels are the sessions' own, not a constant.
    let self_frames = summary["self_frames"].as_u64().unwrap();
    assert!(self_frames > 0 && self_frames < frames, "{summary}");
    // Only the dataset is left beside the sessions: no temporary directory.
    assert_eq!(
        entries(dir.path()),
        [
            "a.csv",
            "a.mcap",
            "a.mcap.labels.ndjson",
            "b.csv",
            "b.mcap",
            "b.mcap.labels.ndjson",
            "lerobot"
        ]
    );
}

#[test]
fn lerobot_export_refuses_unlabelled_sessions_and_used_targets() {
    let dir = TestDir::new();
    let s = session(&dir, "s.mcap", "front_towel", "self", "22", &[]);
    let out = dir.join("out");

    // No labels: told to label, nothing written.
    let refused = export(&[&s], &out, &[]).run_expecting(1);
    assert!(
        refused.stderr.contains("selfsense label") && refused.stderr.contains("--auto"),
        "{}",
        refused.stderr
    );
    assert!(
        refused.stderr.contains("--labels session"),
        "{}",
        refused.stderr
    );
    assert_eq!(entries(dir.path()), ["s.mcap"]);

    // `--labels session` needs none: every frame is the session's class.
    let run = export(
        &[&s],
        &out,
        &["--labels", "session", "--camera-key", "left"],
    )
    .run_ok();
    let frames: u64 = run
        .stdout
        .lines()
        .find(|l| l.contains("episode 0:"))
        .and_then(|l| l.split_whitespace().nth(2))
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{}", run.stdout));
    assert!(
        run.stdout
            .contains(&format!("{frames} frames ({frames} self)")),
        "{}",
        run.stdout
    );
    assert!(
        out.join("videos/observation.images.left/chunk-000/file-000.mp4")
            .is_file()
    );

    // A used target is refused and left as it was.
    let before = std::fs::read(out.join("meta/info.json")).unwrap();
    let again = export(&[&s], &out, &["--labels", "session"]).run_expecting(1);
    assert!(again.stderr.contains("not empty"), "{}", again.stderr);
    assert_eq!(std::fs::read(out.join("meta/info.json")).unwrap(), before);
    assert_eq!(entries(dir.path()), ["out", "s.mcap"]);
}

#[test]
fn lerobot_export_refuses_mixed_sizes_and_rates() {
    let dir = TestDir::new();
    let small = session(&dir, "small.mcap", "in_lab", "self", "23", &[]);
    let smaller = session(
        &dir,
        "smaller.mcap",
        "in_lab",
        "self",
        "24",
        &["--resolution", "128x72"],
    );
    let out = dir.join("out");
    let refused = export(&[&small, &smaller], &out, &["--labels", "session"]).run_expecting(1);
    assert!(
        refused.stderr.contains("128 × 72") && refused.stderr.contains("smaller.mcap"),
        "{}",
        refused.stderr
    );
    // A different rate, stated or measured, is refused before any writing.
    let stated = export(&[&small], &out, &["--labels", "session", "--fps", "30"]).run_expecting(1);
    assert!(
        stated.stderr.contains("not the export's 30") && stated.stderr.contains("small.mcap"),
        "{}",
        stated.stderr
    );
    assert_eq!(entries(dir.path()), ["small.mcap", "smaller.mcap"]);
}
