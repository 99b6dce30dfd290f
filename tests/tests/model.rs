//! The network trained for real on small simulator data, reloaded,
//! evaluated and explained (torchvision's agreement is checked in
//! `model/tests/net.rs`).

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use selfsense_tests::{TestDir, labelled_scene_sessions, selfsense};

fn json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

/// One figure of every epoch in a run's `train.jsonl`, in order.
fn log_column(run: &std::path::Path, key: &str) -> Vec<f64> {
    std::fs::read_to_string(run.join("train.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()[key]
                .as_f64()
                .unwrap()
        })
        .collect()
}

/// A small dataset (32×32 images, with case 5) from eight short simulator
/// sessions.
fn small_dataset(dir: &TestDir) -> std::path::PathBuf {
    selfsense_tests::small_dataset(dir, "dataset", &["--case5"])
}

/// A 32² dataset of `sessions` with case 5, `extra` added.
fn dataset_of(
    dir: &TestDir,
    sessions: &[std::path::PathBuf],
    name: &str,
    extra: &[&str],
) -> std::path::PathBuf {
    selfsense_tests::dataset_of(dir, sessions, name, &[&["--case5"], extra].concat())
}

/// Four steps of one epoch on group 1, on the CPU: enough to write a
/// checkpoint whose options can be checked.
const QUICK_TRAINING: [&str; 9] = [
    "--group",
    "1",
    "--batch-size",
    "16",
    "--max-steps",
    "4",
    "--epochs",
    "1",
    "--cpu",
];

#[test]
fn pasted_backgrounds_train_and_need_a_dataset_with_masks() {
    let dir = TestDir::new();
    let sessions = labelled_scene_sessions(&dir, "160x90", "8");
    let dataset = dataset_of(&dir, &sessions, "dataset", &["--masks"]);
    let train = |paste: &str, out: &str| {
        let _ = selfsense()
            .arg("train")
            .arg(&dataset)
            .args(QUICK_TRAINING)
            .args(["--paste", paste, "-o"])
            .arg(dir.join(out))
            .run_ok();
        std::fs::read(dir.join(out).join("last.safetensors")).unwrap()
    };
    let pasted = train("1", "pasted");
    let last = json(&dir.join("pasted").join("last.json"));
    assert!(
        (last["train"]["paste"].as_f64().unwrap() - 1.0).abs() < 1e-6,
        "{last}"
    );
    assert_ne!(
        pasted,
        train("0", "plain"),
        "the same seed trained on other images gives other weights"
    );
    // Without masks the option is refused before any training.
    let plain = dataset_of(&dir, &sessions, "plain-dataset", &[]);
    let err = selfsense()
        .arg("train")
        .arg(&plain)
        .args(["--paste", "0.5", "-o"])
        .arg(dir.join("refused"))
        .run_expecting(1)
        .stderr;
    assert!(err.contains("--masks"), "{err}");
    assert!(!dir.join("refused").join("train.jsonl").exists());
    let err = selfsense()
        .arg("train")
        .arg(&dataset)
        .args(["--paste", "1.5", "-o"])
        .arg(dir.join("refused"))
        .run_expecting(1)
        .stderr;
    assert!(err.contains("--paste"), "{err}");
}

/// `train --proprio-mask`: the network sees, beside the image, the arms
/// where the proprioception puts them. It trains on a dataset with masks
/// (and says so in its checkpoint), is evaluated (adapted too) and explained
/// with them, is refused, with what to do, on a dataset without them, and
/// runs live, drawing each frame's mask itself.
#[test]
fn a_network_shown_where_it_feels_its_arms_trains_evaluates_and_runs_live() {
    let dir = TestDir::new();
    let sessions = labelled_scene_sessions(&dir, "160x90", "8");
    let dataset = dataset_of(&dir, &sessions, "dataset", &["--masks"]);
    let run = dir.join("felt");
    let _ = selfsense()
        .arg("train")
        .arg(&dataset)
        .args(QUICK_TRAINING)
        .args(["--proprio-mask", "-o"])
        .arg(&run)
        .run_ok();
    let last = json(&run.join("last.json"));
    assert_eq!(last["train"]["proprio_mask"], true, "{last}");
    let _ = selfsense()
        .arg("eval")
        .arg(&dataset)
        .arg("--model")
        .arg(&run)
        .args(["--cpu", "--adapt-bn", "-o"])
        .arg(dir.join("eval"))
        .run_ok();
    let report = json(&dir.join("eval").join("eval.json"));
    let counted: f64 = (0..2)
        .flat_map(|r| (0..2).map(move |k| (r, k)))
        .map(|(r, k)| report["overall"]["counts"][r][k].as_f64().unwrap())
        .sum();
    assert!(counted > 0.0, "the test split was predicted: {report}");
    let sal = dir.join("saliency");
    let _ = selfsense()
        .args(["saliency", "--per-case", "1", "--model"])
        .arg(&run)
        .arg(&dataset)
        .arg("-o")
        .arg(&sal)
        .run_ok();
    let entries = json(&sal.join("saliency.json"));
    let entries = entries.as_array().unwrap();
    assert!(!entries.is_empty());
    assert_eq!(
        std::fs::read_dir(&sal).unwrap().count(),
        5 * entries.len() + 2,
        "per item a panel and 2 methods × (map, overlay); the index and its JSON"
    );
    // Where the masks are missing, a clear refusal.
    let plain = dataset_of(&dir, &sessions, "plain-dataset", &[]);
    let err = selfsense()
        .arg("train")
        .arg(&plain)
        .args(["--proprio-mask", "-o"])
        .arg(dir.join("refused"))
        .run_expecting(1)
        .stderr;
    assert!(
        err.contains("--masks") && err.contains("--proprio-mask"),
        "{err}"
    );
    assert!(!dir.join("refused").join("train.jsonl").exists());
    let err = selfsense()
        .arg("eval")
        .arg(&plain)
        .arg("--model")
        .arg(&run)
        .args(["--cpu", "-o"])
        .arg(dir.join("refused-eval"))
        .run_expecting(1)
        .stderr;
    assert!(err.contains("--masks"), "{err}");
    // Live, each frame's mask is drawn from its joint states through its
    // camera model: from the simulator (after adapting to the first
    // frames) and from a recording.
    let out = selfsense()
        .args([
            "infer",
            "--source",
            "sim",
            "--resolution",
            "160x90",
            "--max-samples",
            "4",
            "--adapt-bn",
            "2",
            "--as-fast-as-possible",
            "--save",
        ])
        .arg(dir.join("live.rrd"))
        .arg("--model")
        .arg(&run)
        .run_ok();
    assert!(out.stderr.contains("4 samples"), "{}", out.stderr);
    let predictions = dir.join("predictions.ndjson");
    let out = selfsense()
        .args(["infer", "--source", "mcap"])
        .arg(&sessions[0])
        .args([
            "--max-samples",
            "3",
            "--as-fast-as-possible",
            "--viewer",
            "none",
            "--predictions",
        ])
        .arg(&predictions)
        .arg("--model")
        .arg(&run)
        .run_ok();
    assert!(out.stderr.contains("3 samples"), "{}", out.stderr);
    assert!(predictions.exists());
}

#[test]
fn a_tiny_run_learns_and_its_checkpoint_reproduces_its_predictions() {
    let dir = TestDir::new();
    let dataset = small_dataset(&dir);
    let run = dir.join("run");
    let train = selfsense()
        .arg("train")
        .arg(&dataset)
        .args([
            "--group",
            "3",
            "--epochs",
            "8",
            "--batch-size",
            "32",
            "--seed",
            "4",
            "--cpu",
            "-o",
        ])
        .arg(&run)
        .run_ok();
    for file in [
        "best.safetensors",
        "best.json",
        "last.safetensors",
        "train.jsonl",
        "curves.png",
    ] {
        assert!(
            run.join(file).is_file(),
            "{file} missing; stdout:\n{}",
            train.stdout
        );
    }
    let log = std::fs::read_to_string(run.join("train.jsonl")).unwrap();
    assert_eq!(log.lines().count(), 8);
    let best = json(&run.join("best.json"));
    let best_acc = best["validation_accuracy"].as_f64().unwrap();

    // A network that learned nothing outputs its training split's class
    // prior, whose cross-entropy is that prior's entropy: one that learned
    // fits its training items far better than that.
    let manifest = json(&dataset.join("manifest.json"));
    let group = &manifest["groups"][2];
    let items = manifest["items"].as_array().unwrap();
    let self_share = |split: &str| {
        let list = group[split].as_array().unwrap();
        let selfs = list
            .iter()
            .filter(|i| items[i.as_u64().unwrap() as usize]["tag"] == "self")
            .count();
        selfs as f64 / list.len() as f64
    };
    let entropy = |p: f64| -(p * p.ln() + (1.0 - p) * (1.0 - p).ln());
    let train_prior = self_share("train");
    let last_train_loss = *log_column(&run, "train_loss").last().unwrap();
    assert!(
        last_train_loss <= 0.5 * entropy(train_prior),
        "the last epoch's training loss {last_train_loss:.3} is not half the class-prior entropy {:.3}\n{log}",
        entropy(train_prior)
    );
    // On the validation split (other frames of the training scenes) it does
    // better than the majority class and than a constant output. With a few
    // dozen items these are steps of one item; the recordings use the
    // simulated clock, so the items and the figures are the same every run.
    let prior = self_share("validation");
    let majority = prior.max(1.0 - prior);
    assert!(
        best_acc > majority,
        "validation accuracy {best_acc:.3} is not above the majority rate {majority:.3}\n{log}"
    );
    let best_loss = log_column(&run, "validation_loss")
        .into_iter()
        .fold(f64::INFINITY, f64::min);
    assert!(
        best_loss < entropy(prior),
        "best validation loss {best_loss:.3} is not below the class-prior entropy {:.3}\n{log}",
        entropy(prior)
    );

    // Reloaded, the checkpoint gives exactly the validation accuracy it was kept for.
    let _ = selfsense()
        .args(["eval", "--cpu", "--split", "validation", "--model"])
        .arg(&run)
        .arg(&dataset)
        .arg("-o")
        .arg(dir.join("val"))
        .run_ok();
    let val = json(&dir.join("val").join("eval.json"));
    let c = &val["overall"]["counts"];
    let right = c[0][0].as_f64().unwrap() + c[1][1].as_f64().unwrap();
    let total: f64 = (0..2)
        .flat_map(|r| (0..2).map(move |k| (r, k)))
        .map(|(r, k)| c[r][k].as_f64().unwrap())
        .sum();
    assert!(
        (right / total - best_acc).abs() < 1e-9,
        "{} vs {best_acc}",
        right / total
    );

    // Test split: the unseen scene, per case; twice, the same bytes.
    for out in ["e1", "e2"] {
        let _ = selfsense()
            .args(["eval", "--cpu", "--model"])
            .arg(run.join("best.safetensors"))
            .arg(&dataset)
            .arg("-o")
            .arg(dir.join(out))
            .run_ok();
    }
    let e1 = std::fs::read(dir.join("e1").join("eval.json")).unwrap();
    assert_eq!(e1, std::fs::read(dir.join("e2").join("eval.json")).unwrap());
    let report = json(&dir.join("e1").join("eval.json"));
    assert_eq!(report["test_scene"], "in_lab");
    for case in ["case1", "case2", "case3", "case4", "case5"] {
        assert!(report["cases"][case]["counts"].is_array(), "{case} missing");
        assert!(
            dir.join("e1")
                .join(format!("confusion-{case}.png"))
                .is_file()
        );
    }

    saliency_as_the_paper_shows_it(&dir, &run, &dataset, &report);

    weights_mi_against_its_nulls(&dir, &run);

    // Resume continues the epoch count to a larger budget.
    let _ = selfsense()
        .arg("train")
        .arg(&dataset)
        .args([
            "--group",
            "3",
            "--epochs",
            "9",
            "--batch-size",
            "32",
            "--seed",
            "4",
            "--cpu",
            "--resume",
            "-o",
        ])
        .arg(&run)
        .run_ok();
    let log = std::fs::read_to_string(run.join("train.jsonl")).unwrap();
    assert_eq!(log.lines().count(), 9);
    // Without --resume an existing run is refused, not overwritten.
    let err = selfsense()
        .arg("train")
        .arg(&dataset)
        .args(["--epochs", "1", "-o"])
        .arg(&run)
        .run_expecting(1)
        .stderr;
    assert!(err.contains("--resume"), "{err}");
}

/// `selfsense saliency` on the test split of group 3 (`report`, the
/// evaluation of `run` there): two items of every case present, case 4
/// included, then up to two environment items the network calls self, each
/// with its panel and caption; `--class true` explains the label's logit,
/// the default the predicted class's.
fn saliency_as_the_paper_shows_it(
    dir: &TestDir,
    run: &std::path::Path,
    dataset: &std::path::Path,
    report: &serde_json::Value,
) {
    let sal = dir.join("sal");
    let _ = selfsense()
        .args(["saliency", "--per-case", "2", "--seed", "3", "--model"])
        .arg(run)
        .arg(dataset)
        .arg("-o")
        .arg(&sal)
        .run_ok();
    let entries = json(&sal.join("saliency.json"));
    let entries = entries.as_array().unwrap();
    let manifest = json(&dataset.join("manifest.json"));
    let items = manifest["items"].as_array().unwrap();
    let test = manifest["groups"][2]["test"].as_array().unwrap();
    let case_of = |i: u64| items[i as usize]["case"].as_u64().unwrap();
    let label_of = |i: u64| items[i as usize]["tag"].as_str().unwrap().to_owned();
    let mut per_case = std::collections::BTreeMap::<u64, usize>::new();
    for i in test {
        *per_case.entry(case_of(i.as_u64().unwrap())).or_default() += 1;
    }
    assert!(
        per_case.contains_key(&4),
        "the test split holds case 4: {per_case:?}"
    );
    let picked = per_case.values().map(|n| (*n).min(2)).sum::<usize>();
    let (cases, extra) = entries.split_at(picked);
    for (case, n) in &per_case {
        let shown = cases
            .iter()
            .filter(|e| e["case"] == *case && case_of(e["item"].as_u64().unwrap()) == *case)
            .count();
        assert_eq!(shown, (*n).min(2), "case {case}");
    }
    // The false positives: environment items the evaluation, too, says are self.
    let said_self: std::collections::BTreeSet<u64> = report["predictions"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["p_self"].as_f64().unwrap() >= 0.5)
        .map(|p| p["item"].as_u64().unwrap())
        .collect();
    let candidates = test
        .iter()
        .map(|i| i.as_u64().unwrap())
        .filter(|i| label_of(*i) == "environment" && said_self.contains(i))
        .filter(|i| !cases.iter().any(|e| e["item"] == *i))
        .count();
    assert_eq!(extra.len(), candidates.min(2), "{extra:?}");
    for e in extra {
        let i = e["item"].as_u64().unwrap();
        assert_eq!(label_of(i), "environment");
        assert!(said_self.contains(&i) && e["predicted_self"] == true, "{e}");
    }
    let index = std::fs::read_to_string(sal.join("saliency.md")).unwrap();
    for e in entries {
        assert_eq!(
            e["explained_self"], e["predicted_self"],
            "the predicted class by default"
        );
        let panel = sal.join(e["panel"].as_str().unwrap());
        let img = image::open(&panel).unwrap();
        assert!(
            img.width() > 3 * img.height() / 2,
            "tiles side by side: {}",
            panel.display()
        );
        let caption = e["caption"].as_str().unwrap();
        assert!(caption.contains(&format!("case {}", e["case"])) && caption.contains("p(self)"));
        assert!(index.contains(caption) && index.contains(e["panel"].as_str().unwrap()));
    }
    // The true label's logit, for an item the network gets wrong if there is one.
    let wrong = entries
        .iter()
        .find(|e| e["predicted_self"] != (e["label"] == "self"))
        .unwrap_or(&entries[0]);
    let item = wrong["item"].to_string();
    let truth = dir.join("sal-true");
    let _ = selfsense()
        .args([
            "saliency", "--class", "true", "--method", "vanilla", "--items", &item, "--model",
        ])
        .arg(run)
        .arg(dataset)
        .arg("-o")
        .arg(&truth)
        .run_ok();
    let explained = json(&truth.join("saliency.json"));
    assert_eq!(explained[0]["item"], wrong["item"]);
    assert_eq!(explained[0]["explained_self"], wrong["label"] == "self");
}

/// The authors' code's network and optimiser, as `--arch reference-code
/// --optimiser sgd-step` select them: the checkpoint holds that layout
/// (the raw 51 values beside the 19 image features, 70 → 50 → 2, no `fc0`),
/// the log shows the rate falling tenfold after epoch 7, and `eval` rebuilds
/// the network from the checkpoint alone.
#[test]
fn the_reference_codes_network_trains_on_its_schedule_and_reloads() {
    let dir = TestDir::new();
    let dataset = small_dataset(&dir);
    let run = dir.join("run");
    let _ = selfsense()
        .arg("train")
        .arg(&dataset)
        .args(["--arch", "reference-code", "--optimiser", "sgd-step"])
        .args(["--group", "1", "--batch-size", "16", "--max-steps", "1"])
        .args(["--epochs", "8", "--lr", "0.01", "--cpu", "-o"])
        .arg(&run)
        .run_ok();
    let rates = log_column(&run, "learning_rate");
    assert_eq!(rates.len(), 8, "{rates:?}");
    assert!(
        rates[..7].iter().all(|r| (r - 0.01).abs() < 1e-12) && (rates[7] - 0.001).abs() < 1e-12,
        "the rate should be 0.01 for epochs 1-7 and 0.001 for epoch 8: {rates:?}"
    );
    let best = json(&run.join("best.json"));
    assert_eq!(best["arch"], "reference-code");
    assert_eq!(best["train"]["optimiser"], "sgd-step");

    // The weights file's own header (safetensors: a little-endian length,
    // then JSON naming each tensor's shape), read without our loader.
    let bytes = std::fs::read(run.join("best.safetensors")).unwrap();
    let len = usize::try_from(u64::from_le_bytes(bytes[..8].try_into().unwrap())).unwrap();
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + len]).unwrap();
    assert_eq!(header["fc.weight"]["shape"], serde_json::json!([19, 512]));
    assert_eq!(header["fc1.weight"]["shape"], serde_json::json!([50, 70]));
    assert_eq!(header["fc2.weight"]["shape"], serde_json::json!([2, 50]));
    assert!(
        header.get("fc0.weight").is_none(),
        "the reference code has no fc0"
    );

    let _ = selfsense()
        .args(["eval", "--cpu", "--model"])
        .arg(&run)
        .arg(&dataset)
        .arg("-o")
        .arg(dir.join("eval"))
        .run_ok();
    let report = json(&dir.join("eval").join("eval.json"));
    let counted: u64 = report["overall"]["counts"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|row| row.as_array().unwrap().iter().map(|n| n.as_u64().unwrap()))
        .sum();
    let manifest = json(&dataset.join("manifest.json"));
    let tests = manifest["groups"][0]["test"].as_array().unwrap().len() as u64;
    assert_eq!(counted, tests, "every test item of group 1 predicted once");
}

/// The recipe beyond the paper (balanced classes, random crops, no flips, a
/// weight average) trains and is kept in the checkpoint; the best checkpoint
/// holds the averaged weights and a resumed run carries the average on;
/// out-of-range settings are refused with the flag named.
#[test]
fn balance_crops_and_weight_average_train_and_are_recorded_in_the_checkpoint() {
    let dir = TestDir::new();
    let dataset = small_dataset(&dir);
    let run = dir.join("run");
    let recipe = [
        "--group",
        "1",
        "--batch-size",
        "16",
        "--max-steps",
        "3",
        "--balance",
        "--crop",
        "0.4",
        "--no-flip",
        "--ema",
        "0.9",
        "--cpu",
    ];
    let _ = selfsense()
        .arg("train")
        .arg(&dataset)
        .args(recipe)
        .args(["--epochs", "2", "-o"])
        .arg(&run)
        .run_ok();
    let last = json(&run.join("last.json"));
    assert!((last["train"]["ema"].as_f64().unwrap() - 0.9).abs() < 1e-9);
    // The average is saved beside the raw weights and differs from them;
    // the best checkpoint is an average (the last one when the last epoch
    // validated best).
    let average = std::fs::read(run.join("last-average.safetensors")).unwrap();
    let raw = std::fs::read(run.join("last.safetensors")).unwrap();
    assert_ne!(
        average, raw,
        "three steps an epoch move the weights away from their average"
    );
    assert_eq!(json(&run.join("last-average.json"))["epoch"], 2);
    if json(&run.join("best.json"))["epoch"] == 2 {
        assert_eq!(
            std::fs::read(run.join("best.safetensors")).unwrap(),
            average
        );
    }
    let _ = selfsense()
        .arg("train")
        .arg(&dataset)
        .args(recipe)
        .args(["--epochs", "3", "--resume", "-o"])
        .arg(&run)
        .run_ok();
    assert_eq!(json(&run.join("last-average.json"))["epoch"], 3);
    let train = &last["train"];
    assert_eq!(train["balance"], true, "{train}");
    assert_eq!(train["flip"], false, "{train}");
    assert!(
        (train["crop"].as_f64().unwrap() - 0.4).abs() < 1e-6,
        "{train}"
    );
    assert_eq!(last["epoch"], 2);
    for loss in log_column(&run, "train_loss") {
        assert!(loss.is_finite() && loss > 0.0, "training loss {loss}");
    }
    for (flag, value) in [("--crop", "0.95"), ("--jitter", "1.5"), ("--ema", "1")] {
        let err = selfsense()
            .arg("train")
            .arg(&dataset)
            .args([flag, value, "-o"])
            .arg(dir.join("refused"))
            .run_expecting(1)
            .stderr;
        assert!(err.contains(flag), "{err}");
    }
    assert!(!dir.join("refused").join("train.jsonl").exists());
}

/// Beyond the paper, for unseen scenes: scene-by-scene batches and the
/// auxiliary image loss train and are kept in the checkpoint (the image
/// head beside it, carried on by `--resume`, never in it); `eval
/// --adapt-bn` re-estimates the batch-norm statistics on the evaluated
/// scene, which changes the predictions but not the checkpoint on disk.
#[test]
fn scene_batches_image_loss_and_batch_norm_adaptation() {
    let dir = TestDir::new();
    let dataset = small_dataset(&dir);
    let run = dir.join("run");
    let recipe = [
        "--group",
        "2",
        "--batch-size",
        "16",
        "--max-steps",
        "3",
        "--scene-batches",
        "--image-loss",
        "0.5",
        "--cpu",
    ];
    let _ = selfsense()
        .arg("train")
        .arg(&dataset)
        .args(recipe)
        .args(["--epochs", "1", "-o"])
        .arg(&run)
        .run_ok();
    let last = json(&run.join("last.json"));
    assert_eq!(last["train"]["scene_batches"], true, "{last}");
    assert!((last["train"]["image_loss"].as_f64().unwrap() - 0.5).abs() < 1e-6);
    let head = run.join("last-image-head.safetensors");
    let head_after_one = std::fs::read(&head).unwrap();
    let _ = selfsense()
        .arg("train")
        .arg(&dataset)
        .args(recipe)
        .args(["--epochs", "2", "--resume", "-o"])
        .arg(&run)
        .run_ok();
    assert_eq!(json(&run.join("last.json"))["epoch"], 2);
    assert_ne!(
        std::fs::read(&head).unwrap(),
        head_after_one,
        "the resumed run trains the image head on"
    );
    // The head is training's alone: the checkpoint holds the network only.
    let best = std::fs::read(run.join("best.safetensors")).unwrap();
    assert!(!String::from_utf8_lossy(&best).contains("image_head"));

    let eval = |adapt: bool, out: &str| {
        let cmd = selfsense()
            .arg("eval")
            .arg(&dataset)
            .arg("--model")
            .arg(&run)
            .args(["--cpu", "-o"])
            .arg(dir.join(out));
        let cmd = if adapt { cmd.arg("--adapt-bn") } else { cmd };
        let output = cmd.run_ok();
        if adapt {
            assert!(
                output.stderr.contains("re-estimated from"),
                "{}",
                output.stderr
            );
        }
        json(&dir.join(out).join("eval.json"))
    };
    let plain = eval(false, "plain");
    let adapted = eval(true, "adapted");
    let p_self = |report: &serde_json::Value| -> Vec<f64> {
        report["predictions"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p["p_self"].as_f64().unwrap())
            .collect()
    };
    let (a, b) = (p_self(&plain), p_self(&adapted));
    assert_eq!(a.len(), b.len());
    assert!(
        a.iter().zip(&b).any(|(x, y)| (x - y).abs() > 1e-4),
        "adapting to the unseen scene's statistics changed no prediction"
    );
    assert_eq!(
        std::fs::read(run.join("best.safetensors")).unwrap(),
        best,
        "eval --adapt-bn must not rewrite the checkpoint"
    );
    let err = selfsense()
        .arg("train")
        .arg(&dataset)
        .args(["--image-loss=-1", "-o"])
        .arg(dir.join("refused"))
        .run_expecting(1)
        .stderr;
    assert!(err.contains("--image-loss"), "{err}");
}

/// `selfsense weights-mi` on one network given twice: the pair shares
/// everything its weights hold, so it sits far above both nulls, which are
/// drawn as often as asked; every ordered pair's histogram is written.
fn weights_mi_against_its_nulls(dir: &TestDir, run: &std::path::Path) {
    let out = dir.join("mi");
    let shown = selfsense()
        .args(["weights-mi", "--null-draws", "3"])
        .arg(run)
        .arg(run)
        .arg("-o")
        .arg(&out)
        .run_ok()
        .stdout;
    assert!(
        shown.contains("trained pairs: ") && shown.contains("null (permuted): "),
        "{shown}"
    );
    let report = json(&out.join("mi.json"));
    let table = &report["table"];
    let pair = report["trained_pairs"]["mean"].as_f64().unwrap();
    assert!((pair - table[0][1].as_f64().unwrap()).abs() < 1e-12);
    assert!((pair - table[0][0].as_f64().unwrap()).abs() < 1e-12);
    for null in ["null_independent_init", "null_permuted"] {
        assert_eq!(report[null]["count"], 3, "{null}");
        let mean = report[null]["mean"].as_f64().unwrap();
        assert!(mean > 0.0 && mean < pair - 0.5, "{null} {mean} vs {pair}");
    }
    for file in ["hist-1-2.png", "hist-2-1.png", "mi.md"] {
        assert!(out.join(file).is_file(), "{file} missing");
    }
    assert!(!out.join("hist-1-1.png").exists());
}
