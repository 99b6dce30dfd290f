//! Issue 9: the headless demo at a small size — the whole pipeline from
//! simulated recordings to a report and a predictions `.rrd`.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use selfsense_tests::{TestDir, rerun_cli, selfsense};

#[test]
fn the_headless_demo_writes_every_output_and_exits_0() {
    let dir = TestDir::new();
    let out = dir.join("demo");
    let run = selfsense()
        .args([
            "demo",
            "--headless",
            "--seconds",
            "10",
            "--epochs",
            "1",
            "--size",
            "32",
            "--live-samples",
            "12",
            "--out",
        ])
        .arg(&out)
        .run_ok();
    assert!(run.stdout.contains("headless demo done"), "{}", run.stdout);
    for scene in ["front_computers", "front_towel", "in_lab", "front_glass"] {
        for class in ["self", "environment"] {
            let session = out.join(format!("sessions/{scene}_{class}.mcap"));
            assert!(session.is_file(), "{} missing", session.display());
            assert!(
                out.join(format!("sessions/{scene}_{class}.mcap.labels.ndjson"))
                    .is_file()
            );
        }
    }
    for file in [
        "dataset/manifest.json",
        "experiment/group1/best.safetensors",
        "experiment/group4/eval/eval.json",
        "experiment/mi/mi.md",
        "predictions.rrd",
        "report.md",
    ] {
        assert!(out.join(file).is_file(), "{file} missing");
    }
    // The report's numbers are this run's: group 3's accuracy as its eval says.
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    let accuracy = |eval: &str| {
        let eval: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join(eval)).unwrap()).unwrap();
        let c = &eval["overall"]["counts"];
        let right = c[0][0].as_f64().unwrap() + c[1][1].as_f64().unwrap();
        let total = right + c[0][1].as_f64().unwrap() + c[1][0].as_f64().unwrap();
        format!("**{:.1} %**", 100.0 * right / total)
    };
    let acc = accuracy("experiment/group3/eval/eval.json");
    let mut rows = report.lines().filter(|l| l.starts_with("| 3 | in_lab"));
    let row = rows.next().unwrap_or_default();
    assert!(row.contains(&acc), "group 3 row {row:?} lacks {acc}");
    // The demo also scores each group with its batch norm adapted to the
    // unseen scene: the second table's row is that evaluation's.
    let adapted = accuracy("experiment/group3/eval-adapted/eval.json");
    let row = rows.next().unwrap_or_default();
    assert!(
        row.contains(&adapted),
        "adapted group 3 row {row:?} lacks {adapted}"
    );
    assert!(
        report.contains("## Timings") && report.contains("| total |"),
        "{report}"
    );
    let verify = rerun_cli()
        .args(["rrd", "verify"])
        .arg(out.join("predictions.rrd"))
        .run();
    assert_eq!(verify.code, Some(0), "{}\n{}", verify.stdout, verify.stderr);
}
