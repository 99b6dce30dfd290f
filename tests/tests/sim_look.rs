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
/// the baseline's. With `--experiment`, each recipe is trained and scored
/// on a dataset of the ideal rig and one of the realistic rig, beside the
/// baselines.
#[test]
fn bench_realism_measures_what_each_imperfection_costs_the_labels_and_the_network() {
    let all = selfsense()
        .args([
            "bench",
            "realism",
            "--seconds",
            "8",
            "--resolution",
            "160x90",
            "--experiment",
            "--epochs",
            "1",
        ])
        .run_ok()
        .stdout;
    let (out, experiment) = all
        .split_once("\nbench realism --experiment:")
        .unwrap_or_else(|| panic!("no experiment table:\n{all}"));
    let table = |text: &str, header: &str| -> Vec<Vec<String>> {
        text.lines()
            .filter(|l| l.starts_with("| ") && !l.starts_with(header))
            .map(|l| {
                l.trim_matches('|')
                    .split(" | ")
                    .map(|c| c.trim().to_owned())
                    .collect()
            })
            .collect()
    };
    let trained = table(experiment, "| row |");
    assert!(
        experiment.contains(
            "| row | ideal rig, primitives look | realistic rig, mesh look | realistic ÷ ideal |"
        ),
        "{experiment}"
    );
    assert_eq!(trained.len(), 5, "{experiment}");
    assert!(
        trained[0][0].starts_with("always environment"),
        "{experiment}"
    );
    for row in &trained {
        let figure = |cell: &str| -> f64 { cell.split(" %").next().unwrap().parse().unwrap() };
        let (ideal, realistic) = (figure(&row[1]), figure(&row[2]));
        assert!(
            (0.0..=100.0).contains(&ideal) && (0.0..=100.0).contains(&realistic),
            "{row:?}"
        );
        let ratio: f64 = row[3].parse().unwrap();
        assert!((ratio - realistic / ideal).abs() < 0.002, "{row:?}");
    }
    // Cases 1–4 are a quarter self on either rig.
    assert!(
        trained[0][1].starts_with("75.0 %") && trained[0][2].starts_with("75.0 %"),
        "{experiment}"
    );
    let rows: Vec<Vec<&str>> = out
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| set-up"))
        .map(|l| l.trim_matches('|').split(" | ").map(str::trim).collect())
        .collect();
    assert_eq!(rows.len(), 17, "{out}");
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
    // The realistic rig keeps the arms out of view by what the camera
    // shows; judged by the labeller's model instead, covers wider than the
    // model show at the image's edge and the labels miss them.
    let (realistic, by_model, grown) = (&rows[11], &rows[12], &rows[13]);
    assert!(
        realistic[0].starts_with("realistic rig, mesh look (rig"),
        "{out}"
    );
    assert!(
        by_model[0].starts_with("realistic rig, mesh look, view judged by the model (rig"),
        "{out}"
    );
    assert!(percent(realistic[2]) > percent(by_model[2]) + 5.0, "{out}");
    // Labelled with the chosen arm margin, that one agrees better.
    assert!(
        grown[0].starts_with("realistic rig, mesh look, view judged by the model, arms grown by "),
        "{out}"
    );
    assert!(percent(grown[2]) > percent(by_model[2]) + 5.0, "{out}");
    assert!(
        rows[14][0].starts_with("held out (front_towel, in_lab)"),
        "{out}"
    );
    assert!(
        rows[15][0].starts_with("held out (front_towel, in_lab)"),
        "{out}"
    );
    assert!(rows[16][0].starts_with("baseline, arms grown by "), "{out}");
    for (i, row) in rows.iter().enumerate() {
        let frames: usize = row[1].parse().unwrap();
        // The held-out rows count two scenes of four.
        let least = if i == 14 || i == 15 { 450 } else { 900 };
        assert!(frames > least, "{row:?}");
        let ratio: f64 = row[6].parse().unwrap();
        let expected = percent(row[2]) / percent(baseline[2]);
        assert!((ratio - expected).abs() < 0.002, "{row:?}");
    }
}

/// `label --auto --arm-margin`: on a mesh-look session of `front_glass` on
/// the ideal rig (whose operator judges the view by the labeller's model),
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
