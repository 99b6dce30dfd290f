//! The headless demo at a small size — the whole pipeline from
//! simulated recordings to a report and a predictions `.rrd` — and what it
//! may write into, and how `scripts/demo` passes its arguments on.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use selfsense_tests::{Cmd, TestDir, rerun_cli, selfsense, workspace_root};

/// The mark `selfsense demo` leaves in the directory it writes.
const MARKER: &str = ".selfsense-demo";

/// Also a rerun: the directory holds an earlier demo's output (and its
/// mark) and a file of the user's; the run replaces the one and keeps the other.
#[test]
fn the_headless_demo_writes_every_output_and_exits_0() {
    let dir = TestDir::new();
    let out = dir.join("demo");
    std::fs::create_dir_all(out.join("sessions")).unwrap();
    std::fs::write(out.join(MARKER), "made by selfsense demo\n").unwrap();
    std::fs::write(out.join("sessions/stale_self.mcap"), b"an earlier run's").unwrap();
    std::fs::create_dir_all(out.join("experiment/group9")).unwrap();
    std::fs::write(out.join("report.md"), b"an earlier run's").unwrap();
    std::fs::write(out.join("notes.txt"), b"the user's").unwrap();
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
            "-o",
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
        "experiment/selfsense/group1/best.safetensors",
        "experiment/selfsense/group4/eval/eval.json",
        "experiment/selfsense/group4/eval-unpaired/eval.json",
        "experiment/selfsense/mi/mi.md",
        "experiment/results.json",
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
        format!("| {:.1} % |", 100.0 * right / total)
    };
    let acc = accuracy("experiment/selfsense/group3/eval/eval.json");
    let row = report
        .lines()
        .find(|l| l.starts_with("| 3 | in_lab"))
        .unwrap_or_default();
    assert!(row.contains(&acc), "group 3 row {row:?} lacks {acc}");
    // The baselines lead the table, and the demo says whether its network
    // is clearly above them.
    assert!(
        report.contains("| always environment (baseline) |")
            && report.contains("kinematic rule")
            && report.contains("clearly above both baselines"),
        "{report}"
    );
    // The demo also scores each group with its batch norm adapted to the
    // unseen scene: the results hold that evaluation's figures.
    let results: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("experiment/results.json")).unwrap())
            .unwrap();
    let trained = results["rows"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["name"] == "selfsense")
        .unwrap();
    let adapted: serde_json::Value = serde_json::from_slice(
        &std::fs::read(out.join("experiment/selfsense/group3/eval-adapted/eval.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(trained["groups"][2]["adapted"], adapted["overall"]);
    assert!(
        report.contains("## Timings") && report.contains("| total |"),
        "{report}"
    );
    let verify = rerun_cli()
        .args(["rrd", "verify"])
        .arg(out.join("predictions.rrd"))
        .run();
    assert_eq!(verify.code, Some(0), "{}\n{}", verify.stdout, verify.stderr);
    // The earlier run's output is gone, the user's file and the mark stay.
    assert!(!out.join("sessions/stale_self.mcap").exists());
    assert!(!out.join("experiment/group9").exists());
    assert_eq!(std::fs::read(out.join("notes.txt")).unwrap(), b"the user's");
    assert!(out.join(MARKER).is_file());
}

/// `demo -o DIR` never writes into (or deletes from) a non-empty
/// directory it did not make: `-o .` in a user's project is refused,
/// before any work, and every file is left as it was.
#[test]
fn the_demo_refuses_a_non_empty_directory_it_did_not_make() {
    let dir = TestDir::new();
    for name in [
        "sessions/mine.mcap",
        "dataset/manifest.json",
        "experiment/x",
        "report.md",
        "notes.txt",
    ] {
        let path = dir.join(name);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, name).unwrap();
    }
    let before = listing(dir.path());
    for out in [dir.path().to_owned(), std::path::PathBuf::from(".")] {
        let run = selfsense()
            .args(["demo", "--headless", "--output"])
            .arg(&out)
            .current_dir(dir.path())
            .run_expecting(1);
        assert!(
            run.stderr.contains("not empty") && run.stderr.contains("empty or new directory"),
            "{}",
            run.stderr
        );
        assert_eq!(listing(dir.path()), before, "--output {}", out.display());
    }
    for name in ["sessions/mine.mcap", "report.md", "notes.txt"] {
        assert_eq!(std::fs::read_to_string(dir.join(name)).unwrap(), name);
    }
    // A file is not a directory to write into (`--out`, the older
    // spelling, is still taken).
    let run = selfsense()
        .args(["demo", "--headless", "--out"])
        .arg(dir.join("notes.txt"))
        .run_expecting(1);
    assert!(run.stderr.contains("not a directory"), "{}", run.stderr);
}

/// Every path under `dir` with its contents, sorted.
fn listing(dir: &std::path::Path) -> Vec<(std::path::PathBuf, Vec<u8>)> {
    let mut found = Vec::new();
    let mut stack = vec![dir.to_owned()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                found.push((path.clone(), Vec::new()));
                stack.push(path);
            } else {
                let bytes = std::fs::read(&path).unwrap();
                found.push((path, bytes));
            }
        }
    }
    found.sort();
    found
}

/// What `scripts/demo` would run (`SELFSENSE_DEMO_DRY_RUN`), one argument
/// a line, from `cwd`.
fn demo_script(args: &[&str], cwd: &std::path::Path) -> Vec<String> {
    let out = Cmd::new(workspace_root().join("scripts/demo"))
        .args(args)
        .env("SELFSENSE_DEMO_DRY_RUN", "1")
        .env("SELFSENSE_DEMO_OUT", "")
        .current_dir(cwd)
        .run_ok();
    out.stdout.lines().skip(1).map(str::to_owned).collect()
}

/// Every form the README shows: `scripts/demo` alone writes to out/demo in
/// the checkout; the user's `-o DIR` (or `--output=DIR`, or the older
/// `--out DIR`) is passed through as the only output flag (clap refuses two).
#[test]
fn scripts_demo_passes_the_users_out_through_once() {
    let dir = TestDir::new();
    let default_out = workspace_root().join("out/demo");
    assert_eq!(
        demo_script(&[], dir.path()),
        ["demo", "--output", default_out.to_str().unwrap()]
    );
    assert_eq!(
        demo_script(&["--headless", "-o", "DIR"], dir.path()),
        ["demo", "--headless", "-o", "DIR"]
    );
    assert_eq!(
        demo_script(
            &["--headless", "--output=my dir", "--epochs", "1"],
            dir.path()
        ),
        ["demo", "--headless", "--output=my dir", "--epochs", "1"]
    );
    assert_eq!(
        demo_script(&["--headless", "--out", "DIR"], dir.path()),
        ["demo", "--headless", "--out", "DIR"]
    );
    assert_eq!(
        demo_script(&["--headless"], dir.path()),
        [
            "demo",
            "--output",
            default_out.to_str().unwrap(),
            "--headless"
        ]
    );
}
