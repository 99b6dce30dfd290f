//! `--robot-look`: the simulator draws Baxter's meshes when asked, and a
//! robot of one's own without Baxter's links is refused in that look with
//! a sentence saying to draw it with its primitives.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use selfsense_tests::{TestDir, label_auto, record_sim, selfsense, workspace_root};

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
    assert_eq!(rows.len(), 16, "{out}");
    // The margin is chosen on two scenes and held out on the other two.
    assert!(
        out.contains("best agreement on front_computers, front_glass")
            && out.contains("front_towel, in_lab are held out"),
        "{out}"
    );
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
    // The realistic rig with the mesh look, labelled with the chosen arm
    // margin, agrees better than without it.
    let (realistic, grown) = (&rows[11], &rows[12]);
    assert!(
        realistic[0].starts_with("realistic rig, mesh look (rig"),
        "{out}"
    );
    assert!(
        grown[0].starts_with("realistic rig, mesh look, arms grown by "),
        "{out}"
    );
    assert!(percent(grown[2]) > percent(realistic[2]) + 5.0, "{out}");
    assert!(
        rows[13][0].starts_with("held out (front_towel, in_lab)"),
        "{out}"
    );
    assert!(
        rows[14][0].starts_with("held out (front_towel, in_lab)"),
        "{out}"
    );
    assert!(rows[15][0].starts_with("baseline, arms grown by "), "{out}");
    for (i, row) in rows.iter().enumerate() {
        let frames: usize = row[1].parse().unwrap();
        // The held-out rows count two scenes of four.
        let least = if i == 13 || i == 14 { 450 } else { 900 };
        assert!(frames > least, "{row:?}");
        let ratio: f64 = row[6].parse().unwrap();
        let expected = percent(row[2]) / percent(baseline[2]);
        assert!((ratio - expected).abs() < 0.002, "{row:?}");
    }
}

/// `label --auto --arm-margin`: on a mesh-look session of `front_glass`,
/// whose environment frames show the left elbow's housing where the
/// collision model does not reach, growing the arms raises the agreement
/// with the ground truth; on the robot drawn as its collision model the
/// default (no margin) keeps it, and a margin out of range is refused.
#[test]
fn an_arm_margin_recovers_the_mesh_look_and_the_default_keeps_the_primitives() {
    let dir = TestDir::new();
    let session = |look: &str| {
        let out = dir.join(&format!("{look}.mcap"));
        let _ = record_sim(
            &out,
            &[
                "--scene",
                "front_glass",
                "--class",
                "mixed",
                "--seed",
                "14",
                "--mono",
                "--resolution",
                "160x90",
                "--duration",
                "10",
                "--robot-look",
                look,
            ],
        );
        out
    };
    let meshes = session("meshes");
    let (bare, out) = label_auto(&meshes, &[]);
    let (grown, grown_out) = label_auto(&meshes, &["--arm-margin", "0.03"]);
    assert!(bare < 90.0, "{out}");
    assert!(grown > bare + 10.0, "{out}\n{grown_out}");

    let primitives = session("primitives");
    let (default, out) = label_auto(&primitives, &[]);
    assert!(default >= 99.0, "{out}");

    let err = selfsense()
        .arg("label")
        .arg(&primitives)
        .args(["--auto", "--arm-margin=-0.01"])
        .run_expecting(2)
        .stderr;
    assert!(err.contains("margin from 0 to"), "{err}");
}
