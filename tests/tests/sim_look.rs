//! `--robot-look`: the simulator draws Baxter's meshes when asked, and a
//! robot of one's own without Baxter's links is refused in that look with
//! a sentence saying to draw it with its primitives.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use selfsense_tests::{TestDir, selfsense, workspace_root};

#[test]
fn the_mesh_look_snapshots_differ_and_a_foreign_robot_is_told_to_use_the_primitives() {
    let dir = TestDir::new();
    for look in ["meshes", "primitives"] {
        let _ = selfsense()
            .args(["sim", "--mono", "--resolution", "320x180", "--snapshot"])
            .arg(dir.join(look))
            .args(["--robot-look", look])
            .run_ok();
    }
    let image = |look: &str| std::fs::read(dir.join(look).join("in_lab_self_0_left.png")).unwrap();
    assert_ne!(image("meshes"), image("primitives"));
    // Environment frames show no robot: the same pixels in both looks.
    let environment =
        |look: &str| std::fs::read(dir.join(look).join("in_lab_environment_0_left.png")).unwrap();
    assert_eq!(environment("meshes"), environment("primitives"));

    let toml = std::fs::read_to_string(workspace_root().join("assets/robot/baxter.toml"))
        .unwrap()
        .replace("right_wrist", "right_carpus");
    let robot = dir.join("carpus.toml");
    std::fs::write(&robot, toml).unwrap();
    let err = selfsense()
        .args([
            "record",
            "--source",
            "sim",
            "--duration",
            "1",
            "--robot-look",
            "meshes",
            "--robot",
        ])
        .arg(&robot)
        .arg("-o")
        .arg(dir.join("never.mcap"))
        .run_expecting(1)
        .stderr;
    assert!(err.contains("right_wrist"), "{err}");
    assert!(err.contains("--robot-look primitives"), "{err}");
    assert!(!dir.join("never.mcap").exists());
    // The look is the simulator's: a recording from ROS 2 refuses it.
    let err = selfsense()
        .args(["record", "--source", "ros2", "--robot-look", "meshes", "-o"])
        .arg(dir.join("never.mcap"))
        .run_expecting(2)
        .stderr;
    assert!(err.contains("--source sim"), "{err}");
    let err = selfsense()
        .args(["sim", "--robot-look", "cad"])
        .run_expecting(2)
        .stderr;
    assert!(
        err.contains("meshes") && err.contains("primitives"),
        "{err}"
    );
}

/// `bench realism` scores the labels against the ground truth set-up by
/// set-up: on the simulator as the labeller assumes it they agree; the
/// mesh look, whose shoulders and elbows are wider than the collision
/// model the labeller projects, costs agreement; each row is a ratio of
/// the baseline's.
#[test]
fn bench_realism_measures_what_each_imperfection_costs_the_labels() {
    let out = selfsense()
        .args([
            "bench",
            "realism",
            "--seconds",
            "8",
            "--resolution",
            "160x90",
        ])
        .run_ok()
        .stdout;
    let rows: Vec<Vec<&str>> = out
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| set-up"))
        .map(|l| l.trim_matches('|').split(" | ").map(str::trim).collect())
        .collect();
    assert_eq!(rows.len(), 12, "{out}");
    let percent = |cell: &str| cell.trim_end_matches(" %").parse::<f64>().unwrap();
    let (baseline, meshes) = (&rows[0], &rows[1]);
    assert!(
        baseline[0].starts_with("baseline: ideal rig, primitives look"),
        "{out}"
    );
    assert!(percent(baseline[2]) >= 98.0, "{out}");
    assert_eq!(baseline[6], "1.000", "{out}");
    assert!(meshes[0].starts_with("mesh look"), "{out}");
    assert!(percent(meshes[2]) < percent(baseline[2]), "{out}");
    for row in &rows {
        let frames: usize = row[1].parse().unwrap();
        assert!(frames > 900, "{row:?}");
        let ratio: f64 = row[6].parse().unwrap();
        let expected = percent(row[2]) / percent(baseline[2]);
        assert!((ratio - expected).abs() < 0.002, "{row:?}");
    }
}
