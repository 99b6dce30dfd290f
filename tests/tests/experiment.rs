//! `selfsense experiment` on small simulator data: the baselines computed
//! from the items themselves, every row and override named, the recipe
//! chosen without reading the unseen scene, recipes recorded in the
//! checkpoints they train, and every figure over several seeds with its
//! spread.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use std::path::{Path, PathBuf};

use selfsense_tests::{TestDir, selfsense};

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

/// A 32² dataset of the four scenes, reference cases (the default).
fn dataset(dir: &TestDir) -> PathBuf {
    selfsense_tests::small_dataset(dir, "dataset", &[])
}

/// A copy of `dataset` whose samples' proprioception is permuted (seeded),
/// everything else as it was.
fn with_shuffled_proprioception(dataset: &Path, out: &Path) {
    std::fs::create_dir_all(out).unwrap();
    for file in ["images.u8", "manifest.json"] {
        std::fs::copy(dataset.join(file), out.join(file)).unwrap();
    }
    let bytes = std::fs::read(dataset.join("proprio.f32")).unwrap();
    let row = 51 * 4;
    let n = bytes.len() / row;
    let mut order: Vec<usize> = (0..n).collect();
    let mut state = 0x2481_u64;
    for i in (1..n).rev() {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        let j = usize::try_from(state >> 33).unwrap() % (i + 1);
        order.swap(i, j);
    }
    let shuffled: Vec<u8> = order
        .iter()
        .flat_map(|&k| bytes[k * row..(k + 1) * row].iter().copied())
        .collect();
    std::fs::write(out.join("proprio.f32"), shuffled).unwrap();
}

/// The baselines of `dataset` as `experiment --baselines-only` measures
/// them: for each, (correct, total, balanced accuracy) over every group's
/// test items together.
fn baselines(dataset: &Path, out: &Path) -> Vec<(String, u64, u64, f64)> {
    let _ = selfsense()
        .arg("experiment")
        .arg(dataset)
        .arg("--baselines-only")
        .arg("-o")
        .arg(out)
        .run_ok();
    let results = json(&out.join("results.json"));
    results["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|row| {
            let mut counts = [[0u64; 2]; 2];
            for g in row["groups"].as_array().unwrap() {
                for (a, line) in counts.iter_mut().enumerate() {
                    for (p, cell) in line.iter_mut().enumerate() {
                        *cell += g["test"]["counts"][a][p].as_u64().unwrap();
                    }
                }
            }
            let right = counts[0][0] + counts[1][1];
            let total = right + counts[0][1] + counts[1][0];
            let recall = |a: usize| counts[a][a] as f64 / (counts[a][0] + counts[a][1]) as f64;
            (
                row["name"].as_str().unwrap().to_owned(),
                right,
                total,
                f64::midpoint(recall(0), recall(1)),
            )
        })
        .collect()
}

#[test]
fn the_baselines_are_computed_from_the_items_and_fall_to_chance_without_their_proprioception() {
    let dir = TestDir::new();
    let dataset = dataset(&dir);
    let manifest = json(&dataset.join("manifest.json"));
    let plain = baselines(&dataset, &dir.join("plain"));
    let names: Vec<&str> = plain.iter().map(|b| b.0.as_str()).collect();
    assert_eq!(names, ["always-environment", "kinematic-rule"]);
    // "Always environment" is right on every environment item: the share
    // the manifest's test items say.
    let items = manifest["items"].as_array().unwrap();
    let mut env = 0u64;
    let mut tested = 0u64;
    for g in manifest["groups"].as_array().unwrap() {
        for i in g["test"].as_array().unwrap() {
            tested += 1;
            let item = &items[usize::try_from(i.as_u64().unwrap()).unwrap()];
            env += u64::from(item["tag"] != "self");
        }
    }
    let (_, right, total, balanced) = &plain[0];
    assert_eq!((*right, *total), (env, tested));
    assert!((balanced - 0.5).abs() < 1e-9, "{balanced}");
    // The kinematic rule is the labeller's decision on each item's
    // proprioception: right on cases 1-3, wrong on case 4.
    let (_, right, total, balanced) = &plain[1];
    let accuracy = *right as f64 / *total as f64;
    assert!((accuracy - 0.75).abs() < 0.03, "{accuracy}");
    assert!((balanced - 5.0 / 6.0).abs() < 0.03, "{balanced}");
    // The same items with the proprioception of other samples: the rule
    // no longer knows which items show the arms.
    let shuffled = dir.join("shuffled");
    with_shuffled_proprioception(&dataset, &shuffled);
    let chance = baselines(&shuffled, &dir.join("shuffled-run"));
    let (_, _, _, balanced) = &chance[1];
    assert!((balanced - 0.5).abs() < 0.1, "{balanced}");
    assert_eq!(
        chance[0].1, plain[0].1,
        "always environment reads no proprioception"
    );
}

#[test]
fn an_experiment_names_its_rows_overrides_and_a_choice_made_on_the_training_scenes() {
    let dir = TestDir::new();
    let dataset = dataset(&dir);
    let out = dir.join("exp");
    let _ = selfsense()
        .arg("experiment")
        .arg(&dataset)
        .args([
            "--recipe",
            "paper",
            "--ablations",
            "--select-on",
            "training-scenes",
            "--candidates",
            "paper,selfsense-no-mask",
            "--select-epochs",
            "1",
            "--epochs",
            "1",
            "--max-steps",
            "2",
            "--batch-size",
            "8",
            "--saliency",
            "1",
            "--cpu",
            "-o",
        ])
        .arg(&out)
        .run_ok();
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(!report.contains("the paper's protocol\n"), "{report}");
    assert!(
        report.contains("Not the paper's protocol as it stands"),
        "{report}"
    );
    for said in [
        "epochs 1 (recipe: 24)",
        "image size 32² (recipe: 224²",
        "| always environment (baseline) |",
        "image only (paper recipe, proprioception zeroed)",
        "## Which figure compares with the paper's",
        "## How the recipe was chosen",
        "one run of a noisy process: one seed (0)",
        "--seeds N",
    ] {
        assert!(report.contains(said), "{said:?} missing:\n{report}");
    }
    let results = json(&out.join("results.json"));
    let rows: Vec<&str> = results["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        rows,
        [
            "always-environment",
            "kinematic-rule",
            "paper-image-only",
            "paper-proprio-only",
            "paper",
            "chosen-on-training-scenes",
        ]
    );
    // The choice read only the training scenes: three folds per group and
    // candidate, none of them the group's unseen scene.
    let manifest = json(&dataset.join("manifest.json"));
    let folds = results["selection"].as_array().unwrap();
    assert_eq!(folds.len(), 4 * 2 * 3);
    for fold in folds {
        let group = fold["group"].as_u64().unwrap();
        let unseen = manifest["groups"]
            .as_array()
            .unwrap()
            .iter()
            .find(|g| g["number"].as_u64() == Some(group))
            .unwrap()["test_scene"]
            .clone();
        assert_ne!(fold["held_out_scene"], unseen, "{fold}");
        assert!(fold["items"][2].as_u64().unwrap() > 0, "{fold}");
        // A scored fold keeps its log but not its weights.
        let run = out
            .join("selection")
            .join(format!("group{group}"))
            .join(fold["candidate"].as_str().unwrap())
            .join(fold["held_out_scene"].as_str().unwrap());
        assert!(run.join("train.jsonl").is_file(), "{}", run.display());
        let weights: Vec<_> = std::fs::read_dir(&run)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
            .collect();
        assert!(weights.is_empty(), "{weights:?}");
    }
    let chosen = &results["rows"][5]["groups"];
    for g in chosen.as_array().unwrap() {
        let name = g["chosen"].as_str().unwrap();
        assert!(["paper", "selfsense-no-mask"].contains(&name), "{name}");
    }
    // Each ablation's checkpoint says what it was given.
    let info = json(&out.join("paper-proprio-only/group2/best.json"));
    assert_eq!(info["train"]["inputs"], "proprio-only");
    assert_eq!(info["train"]["recipe"], "paper");
    assert!(out.join("paper/group4/eval-unpaired/eval.json").is_file());
}

/// The mean over the groups of `row`'s accuracy on the case mix, per seed
/// of `row["seeds"]`, from the counts.
fn per_seed_means(
    row: &serde_json::Value,
    of: impl Fn(&serde_json::Value) -> Option<f64>,
) -> Vec<f64> {
    row["seeds"]
        .as_array()
        .unwrap()
        .iter()
        .map(|seed| {
            let values: Vec<f64> = seed["groups"]
                .as_array()
                .unwrap()
                .iter()
                .filter_map(&of)
                .collect();
            values.iter().sum::<f64>() / values.len() as f64
        })
        .collect()
}

/// Accuracy from a confusion matrix's counts.
fn accuracy(confusion: &serde_json::Value) -> f64 {
    let c = |a: usize, p: usize| confusion["counts"][a][p].as_f64().unwrap();
    (c(0, 0) + c(1, 1)) / (c(0, 0) + c(0, 1) + c(1, 0) + c(1, 1))
}

/// "m ± s %" and "min %" of `values`, the sample standard deviation.
fn mean_std_min(values: &[f64]) -> (String, String) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    let min = values.iter().copied().fold(f64::INFINITY, f64::min);
    (
        format!("{:.1} ± {:.1} %", 100.0 * mean, 100.0 * var.sqrt()),
        format!("{:.1} %", 100.0 * min),
    )
}

#[test]
fn two_seeds_give_every_figure_with_its_mean_deviation_and_minimum() {
    let dir = TestDir::new();
    let dataset = dataset(&dir);
    // No seeds is a usage error, said before any work.
    let refused = selfsense()
        .arg("experiment")
        .arg(&dataset)
        .args(["--seeds", "0", "-o"])
        .arg(dir.join("none"))
        .run();
    assert_eq!(refused.code, Some(2), "{refused:?}");
    assert!(refused.stderr.contains("--seeds"), "{}", refused.stderr);
    assert!(!dir.join("none").exists());
    let out = dir.join("exp");
    let _ = selfsense()
        .arg("experiment")
        .arg(&dataset)
        .args([
            "--recipe",
            "paper",
            "--seeds",
            "2",
            "--seed",
            "5",
            "--select-on",
            "training-scenes",
            "--candidates",
            "paper",
            "--select-epochs",
            "1",
            "--epochs",
            "1",
            "--max-steps",
            "2",
            "--batch-size",
            "8",
            "--saliency",
            "1",
            "--cpu",
            "-o",
        ])
        .arg(&out)
        .run_ok();
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    let results = json(&out.join("results.json"));
    let rows = results["rows"].as_array().unwrap();
    let paper = rows.iter().find(|r| r["name"] == "paper").unwrap();
    let seeds: Vec<u64> = paper["seeds"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["seed"].as_u64().unwrap())
        .collect();
    assert_eq!(seeds, [5, 6]);
    // The row's own groups are its first seed's.
    assert_eq!(paper["groups"], paper["seeds"][0]["groups"]);
    // Baselines are deterministic: no seeds.
    let always = rows
        .iter()
        .find(|r| r["name"] == "always-environment")
        .unwrap();
    assert!(always["seeds"].as_array().unwrap().is_empty());
    // The seed table: each seed's mean over the groups, then the spread,
    // as computed here from the per-seed counts.
    let means = per_seed_means(paper, |g| Some(accuracy(&g["test"])));
    let line = |start: &str| {
        report
            .lines()
            .find(|l| l.starts_with(start))
            .unwrap_or_else(|| panic!("no line {start:?}:\n{report}"))
            .to_owned()
    };
    for (seed, mean) in seeds.iter().zip(&means) {
        let row = line(&format!("| paper | {seed} |"));
        assert!(
            row.contains(&format!(" {:.1} % |", 100.0 * mean)),
            "{row} lacks seed {seed}'s {mean}"
        );
    }
    let (mean_std, min) = mean_std_min(&means);
    assert!(
        line("| paper | mean ± std |").contains(&mean_std),
        "{mean_std}\n{report}"
    );
    assert!(line("| paper | min |").contains(&min), "{min}\n{report}");
    // The headline gives the spread with its minimum.
    let headline = format!("**{mean_std} (min {min})**");
    assert!(
        line("| paper recipe |").contains(&headline),
        "{headline}\n{report}"
    );
    assert!(
        report.contains(&format!("(`paper`): {mean_std} (min {min}) over 2 seeds")),
        "{report}"
    );
    let spread = &paper["spread"]["accuracy"];
    let n = means.len() as f64;
    let mean = means.iter().sum::<f64>() / n;
    assert!((spread["mean"].as_f64().unwrap() - mean).abs() < 1e-12);
    assert_eq!(spread["n"], 2);
    // Per case, over the groups: the row's case table.
    let case1 = per_seed_means(paper, |g| g["cases"].get("case1").map(accuracy));
    let (mean_std, min) = mean_std_min(&case1);
    let cell = format!("{mean_std} (min {min}) |");
    assert!(
        report
            .lines()
            .any(|l| l.starts_with("| case1 |") && l.ends_with(&cell)),
        "{cell}\n{report}"
    );
    // The first seed's runs keep their weights; the other seed's keep
    // their logs and evaluations, not their weights.
    for group in 1..=4 {
        assert!(
            out.join(format!("paper/group{group}/best.safetensors"))
                .is_file()
        );
        let other = out.join(format!("paper/seed6/group{group}"));
        assert!(other.join("train.jsonl").is_file(), "{}", other.display());
        assert!(
            other.join("eval/eval.json").is_file(),
            "{}",
            other.display()
        );
        let weights: Vec<_> = std::fs::read_dir(&other)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
            .collect();
        assert!(weights.is_empty(), "{weights:?}");
    }
    assert!(out.join("paper/mi/mi.md").is_file());
    // The choice is made once; its only candidate is the paper row, whose
    // figures it takes seed by seed.
    let chosen = rows
        .iter()
        .find(|r| r["name"] == "chosen-on-training-scenes")
        .unwrap();
    assert_eq!(results["selection"].as_array().unwrap().len(), 4 * 3);
    for (a, b) in chosen["seeds"]
        .as_array()
        .unwrap()
        .iter()
        .zip(paper["seeds"].as_array().unwrap())
    {
        assert_eq!(a["seed"], b["seed"]);
        for (x, y) in a["groups"]
            .as_array()
            .unwrap()
            .iter()
            .zip(b["groups"].as_array().unwrap())
        {
            assert_eq!(x["test"], y["test"]);
            assert_eq!(x["chosen"], "paper");
        }
    }
    assert_eq!(chosen["seeds"].as_array().unwrap().len(), 2);
}

#[test]
fn the_reference_code_recipe_trains_on_raw_values_in_blocks_with_its_optimiser() {
    let dir = TestDir::new();
    let dataset = dataset(&dir);
    let run = dir.join("ref");
    let _ = selfsense()
        .arg("train")
        .arg(&dataset)
        .args([
            "--recipe",
            "reference-code",
            "--epochs",
            "1",
            "--batch-size",
            "8",
            "--max-steps",
            "2",
            "--cpu",
            "-o",
        ])
        .arg(&run)
        .run_ok();
    // Its own batch of 1 cannot train on 32² images; said before any work.
    let refused = selfsense()
        .arg("train")
        .arg(&dataset)
        .args(["--recipe", "reference-code", "--cpu", "-o"])
        .arg(dir.join("batch-one"))
        .run();
    assert_eq!(refused.code, Some(1), "{}", refused.stderr);
    assert!(
        refused
            .stderr
            .contains("batch 1 needs images larger than 32²")
            && refused.stderr.contains("--batch-size 2"),
        "{}",
        refused.stderr
    );
    assert!(!dir.join("batch-one").exists());
    let info = json(&run.join("best.json"));
    let train = &info["train"];
    assert_eq!(train["recipe"], "reference-code");
    assert_eq!(info["arch"], "reference-code");
    assert_eq!(train["proprio_input"], "raw-blocks");
    assert_eq!(train["optimiser"], "sgd-step");
    assert_eq!(train["flip"], true);
    assert_eq!(train["epochs"], 1, "the override, not the recipe's 25");
    assert!(
        info["proprio_mean"]
            .as_array()
            .unwrap()
            .iter()
            .all(|v| v.as_f64() == Some(0.0))
            && info["proprio_std"]
                .as_array()
                .unwrap()
                .iter()
                .all(|v| v.as_f64() == Some(1.0)),
        "raw values are not normalised"
    );
    // The checkpoint evaluates as it trained.
    let _ = selfsense()
        .arg("eval")
        .arg("--model")
        .arg(&run)
        .arg(&dataset)
        .args(["--split", "unpaired", "--cpu"])
        .run_ok();
}

#[test]
fn an_experiment_too_big_for_its_disk_is_refused_before_it_trains() {
    let dir = TestDir::new();
    let dataset = dataset(&dir);
    let fs = dir.join("fs");
    std::fs::create_dir(&fs).unwrap();
    // Room for one checkpoint, not for an experiment's.
    let _ = selfsense_tests::Cmd::new("/usr/bin/unshare")
        .args(["-m", "bash", "-euo", "pipefail", "-c"])
        .arg(format!(
            r#"
mount -t tmpfs -o size=64m tmpfs "{fs}"
set +e
"$SELFSENSE" experiment "{dataset}" -o "{fs}/exp/run" --recipe paper --epochs 1 --max-steps 1 \
    > "{dir}/out" 2> "{dir}/err"
echo $? > "{dir}/rc"
set -e
ls -A "{fs}" > "{dir}/ls"
umount "{fs}"
"#,
            fs = fs.display(),
            dataset = dataset.display(),
            dir = dir.path().display()
        ))
        .env("SELFSENSE", selfsense_tests::selfsense_path())
        .run_ok();
    let read = |name: &str| std::fs::read_to_string(dir.join(name)).unwrap();
    assert_eq!(read("rc").trim(), "1", "{}", read("out"));
    let err = read("err");
    assert!(
        err.contains("GB of checkpoints")
            && err.contains("GB free")
            && err.contains("roomier disk"),
        "{err}"
    );
    assert_eq!(read("ls"), "", "nothing was written before the refusal");
}

/// `dir` and everything under it, copied to `to`.
fn copy_tree(dir: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(dir).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_tree(&entry.path(), &target);
        } else {
            let _ = std::fs::copy(entry.path(), &target).unwrap();
        }
    }
}

/// What an experiment measured, without the seconds it took: each row's
/// confusions seed by seed, and the selection's nested folds.
fn measured(results: &serde_json::Value) -> serde_json::Value {
    let mut rows = Vec::new();
    for row in results["rows"].as_array().unwrap() {
        let seeds: Vec<serde_json::Value> = row["seeds"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| {
                let groups: Vec<serde_json::Value> = s["groups"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|g| {
                        serde_json::json!([
                            g["group"],
                            g["test"],
                            g["cases"],
                            g["unpaired"],
                            g["chosen"]
                        ])
                    })
                    .collect();
                serde_json::json!([s["seed"], groups])
            })
            .collect();
        rows.push(serde_json::json!([
            row["name"],
            row["groups"].as_array().unwrap().len(),
            seeds
        ]));
    }
    serde_json::json!([rows, results["selection"]])
}

#[test]
fn a_resumed_experiment_reads_its_finished_runs_back_and_measures_what_an_uninterrupted_one_does() {
    let dir = TestDir::new();
    let dataset = dataset(&dir);
    let experiment = |out: &Path, extra: &[&str]| {
        selfsense()
            .arg("experiment")
            .arg(&dataset)
            .args([
                "--recipe",
                "paper",
                "--seeds",
                "2",
                "--select-on",
                "training-scenes",
                "--candidates",
                "paper",
                "--select-epochs",
                "1",
                "--max-steps",
                "2",
                "--batch-size",
                "8",
                "--saliency",
                "1",
                "--cpu",
                "--threads",
                "2",
            ])
            .args(extra)
            .arg("-o")
            .arg(out)
    };
    let whole = dir.join("whole");
    let _ = experiment(&whole, &["--epochs", "1"]).run_ok();
    let expected = json(&whole.join("results.json"));
    assert_eq!(expected["resumed_runs"], 0);

    // As if stopped part-way: the second seed's group 3 had started
    // training, its group 4 had not; one nested fold had started; the
    // results were not written yet.
    let stopped = dir.join("stopped");
    copy_tree(&whole, &stopped);
    for file in ["results.json", "report.md"] {
        std::fs::remove_file(stopped.join(file)).unwrap();
    }
    std::fs::remove_file(stopped.join("paper/seed1/group3/scores.json")).unwrap();
    std::fs::remove_dir_all(stopped.join("paper/seed1/group4")).unwrap();
    let fold = std::fs::read_dir(stopped.join("selection/group2/paper"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.join("scores.json").is_file())
        .unwrap();
    std::fs::remove_file(fold.join("scores.json")).unwrap();

    // Other settings are not the same experiment: refused, nothing moved.
    let refused = experiment(&stopped, &["--epochs", "2", "--resume"]).run_expecting(1);
    assert!(
        refused.stderr.contains("other settings"),
        "{}",
        refused.stderr
    );
    assert!(stopped.join("paper/seed1/group3/train.jsonl").is_file());

    let resumed = experiment(&stopped, &["--epochs", "1", "--resume"]).run_ok();
    let got = json(&stopped.join("results.json"));
    assert_eq!(measured(&got), measured(&expected));
    // 8 runs of the row (2 seeds × 4 groups) and 12 nested folds, less the
    // 3 that had not finished.
    assert_eq!(got["resumed_runs"], 17, "{}", resumed.stderr);
    assert!(
        resumed.stderr.contains("17 runs read back"),
        "{}",
        resumed.stderr
    );
    for started in [stopped.join("paper/seed1/group3"), fold.clone()] {
        let aside = started.with_file_name(format!(
            "{}.interrupted",
            started.file_name().unwrap().to_string_lossy()
        ));
        assert!(aside.join("train.jsonl").is_file(), "{}", aside.display());
        assert!(started.join("scores.json").is_file());
    }
    let report = std::fs::read_to_string(stopped.join("report.md")).unwrap();
    assert!(report.contains("Resumed (`--resume`): 17 runs"), "{report}");
    // The first seed's networks are kept for saliency and the information
    // table; the other seed's weights are removed once scored.
    assert!(stopped.join("paper/group1/best.safetensors").is_file());
    assert!(!stopped.join("paper/seed1/group4/best.safetensors").exists());
}
