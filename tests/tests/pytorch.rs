//! The PyTorch trainer (`python -m selfsense.train`) under torchrun: two
//! CPU processes (gloo) in a private network namespace train a few steps
//! on a small dataset, and `selfsense eval` and `saliency` take the
//! checkpoint as their own; a bad invocation says what is wrong.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use selfsense_tests::{Cmd, TestDir, in_private_network, selfsense, small_dataset, workspace_root};
use serde_json::Value;

/// The project's Python, as `scripts/env.sh` exports it.
fn venv_python() -> String {
    std::env::var("SELFSENSE_PYTHON").unwrap_or_else(|_| {
        workspace_root()
            .join(".venv/bin/python")
            .display()
            .to_string()
    })
}

/// `python -m selfsense.train DATASET -o RUN`, expected to fail with exit 1.
fn train_python(dataset: &std::path::Path, run: &std::path::Path) -> selfsense_tests::Output {
    Cmd::new(venv_python())
        .env("PYTHONPATH", workspace_root().join("python"))
        .args(["-m", "selfsense.train"])
        .arg(dataset)
        .arg("-o")
        .arg(run)
        .run_expecting(1)
}

fn json(path: &std::path::Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn two_torchrun_processes_train_a_checkpoint_selfsense_evaluates_and_explains() {
    let dir = TestDir::new();
    let dataset = small_dataset(&dir, "dataset", &[]);
    let run = dir.join("ddp-run");
    let script = format!(
        r#"
export PYTHONPATH="{package}" GLOO_SOCKET_IFNAME=lo
timeout 300 "{python}" -m torch.distributed.run --nproc_per_node 2 --master_addr 127.0.0.1 --master_port 29531 \
    -m selfsense.train "{dataset}" -o "{run}" --epochs 2 --batch-size 8 --max-steps-per-epoch 3 --device cpu
"#,
        package = workspace_root().join("python").display(),
        python = venv_python(),
        dataset = dataset.display(),
        run = run.display(),
    );
    let out = in_private_network(&script).run_ok();
    assert!(out.stdout.contains("trained 2 epochs"), "{}", out.stdout);
    let lines = std::fs::read_to_string(run.join("train.jsonl")).unwrap();
    let epochs: Vec<Value> = lines
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(
        epochs.len(),
        2,
        "one line an epoch, written once (rank 0): {lines}"
    );
    for e in &epochs {
        let loss = e["train_loss"].as_f64().unwrap();
        let accuracy = e["validation_accuracy"].as_f64().unwrap();
        assert!(loss.is_finite() && loss > 0.0, "{e}");
        assert!((0.0..=1.0).contains(&accuracy), "{e}");
    }
    let best = json(&run.join("best.json"));
    assert_eq!(best["train"]["recipe"], "paper", "{best}");
    assert_eq!(best["train"]["batch_size"], 8, "the global batch: {best}");
    assert_eq!(best["image_size"], 32, "{best}");
    let eval_dir = dir.join("eval");
    let _ = selfsense()
        .arg("eval")
        .arg(&dataset)
        .arg("--model")
        .arg(&run)
        .args(["--cpu", "-o"])
        .arg(&eval_dir)
        .run_ok();
    let report = json(&eval_dir.join("eval.json"));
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
    assert!(!entries.as_array().unwrap().is_empty(), "{entries}");
}

#[test]
fn a_missing_dataset_is_a_clear_error_and_a_failed_exit() {
    let dir = TestDir::new();
    let missing = dir.join("no-such-dataset");
    let out = Cmd::new(venv_python())
        .env("PYTHONPATH", workspace_root().join("python"))
        .args(["-m", "selfsense.train"])
        .arg(&missing)
        .arg("-o")
        .arg(dir.join("run"))
        .run_expecting(1);
    assert!(
        out.stderr.contains("cannot read the dataset manifest")
            && out.stderr.contains("no-such-dataset/manifest.json"),
        "{}",
        out.stderr
    );
    assert!(
        !dir.join("run").exists(),
        "nothing written for a refused run"
    );
    // Another format, and a data file of the wrong size.
    let other = dir.join("other-format");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("manifest.json"), r#"{"format": 3}"#).unwrap();
    let err = train_python(&other, &dir.join("run")).stderr;
    assert!(
        err.contains("the manifest's format is 3")
            && err.contains("rebuild the dataset with `selfsense dataset`"),
        "{err}"
    );
    let short = dir.join("short");
    std::fs::create_dir_all(&short).unwrap();
    let manifest = serde_json::json!({
        "format": 1, "size": 16, "seed": 0,
        "sessions": [{"path": "s.mcap", "session_id": "s", "scene": "in_lab"}],
        "samples": [{"session": 0, "image_stamp_nanos": 0, "joint_stamp_nanos": 0, "tag": "self"}],
        "items": [{"image": 0, "proprio": 0, "tag": "self", "case": 0}],
        "groups": [{"number": 1, "test_scene": "front_computers", "train": [0], "validation": [0], "test": []}],
        "statistics": {},
    });
    std::fs::write(short.join("manifest.json"), manifest.to_string()).unwrap();
    std::fs::write(short.join("images.u8"), vec![0u8; 16 * 16 * 3 - 1]).unwrap();
    std::fs::write(short.join("proprio.f32"), vec![0u8; 51 * 4]).unwrap();
    let err = train_python(&short, &dir.join("run")).stderr;
    assert!(
        err.contains("images.u8 has 767 bytes") && err.contains("short/images.u8"),
        "{err}"
    );
    let refused = Cmd::new(venv_python())
        .env("PYTHONPATH", workspace_root().join("python"))
        .args(["-m", "selfsense.train"])
        .arg(&missing)
        .arg("-o")
        .arg(dir.join("run"))
        .args(["--ema", "0.99"])
        .run_expecting(1);
    assert!(
        refused
            .stderr
            .contains("--ema is only in `selfsense train`"),
        "{}",
        refused.stderr
    );
}

#[test]
fn bench_pytorch_measures_both_loaders_and_both_trainers_in_one_run() {
    let script = format!(
        r#"
export SELFSENSE_PYTHON="{python}"
"{selfsense}" bench pytorch --samples 2400 --size 32 --seconds 1
"#,
        python = venv_python(),
        selfsense = selfsense_tests::selfsense_path().display(),
    );
    let out = in_private_network(&script).run_ok();
    for row in [
        "| paper | ",
        "| selfsense | ",
        "| `selfsense train` (tch",
        "| `python -m selfsense.train`, 1 process",
        "| `torchrun --nproc_per_node 2`",
    ] {
        let line = out
            .stdout
            .lines()
            .find(|l| l.starts_with(row))
            .unwrap_or_else(|| panic!("no row {row:?} in:\n{}", out.stdout));
        // Every figure in the row is a positive rate or ratio.
        let figures: Vec<f64> = line
            .split(['|', ' ', '×'])
            .filter_map(|w| w.parse::<f64>().ok())
            .collect();
        assert!(
            !figures.is_empty() && figures.iter().all(|&f| f.is_finite() && f > 0.0),
            "{line}"
        );
    }
}

/// `scripts/env.sh` installs the package into the environment: it imports
/// with no `PYTHONPATH`, from any directory, as the checkout's `python/`.
#[test]
fn the_package_is_installed_from_the_checkout() {
    let dir = TestDir::new();
    let out = Cmd::new(venv_python())
        .env("PYTHONPATH", "")
        .current_dir(dir.path())
        .args([
            "-c",
            "import selfsense.train, selfsense.data, os; print(os.path.realpath(selfsense.__file__))",
        ])
        .run_ok();
    let expected = workspace_root()
        .join("python/selfsense/__init__.py")
        .canonicalize()
        .unwrap();
    assert_eq!(out.stdout.trim(), expected.display().to_string());
}
