//! The PyTorch half (`python/selfsense`) against this crate: the same
//! checkpoint gives the same logits and each side loads the other's
//! weights; both loaders give the same batches and tensors from a seed; a
//! short training run from one initialisation follows the same curve, on
//! one process and on two `DistributedDataParallel` processes.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use std::path::{Path, PathBuf};
use std::process::Command;

use selfsense_body::rng::Rng;
use selfsense_labeler::dataset::DatasetReader;
use selfsense_model::checkpoint::Model;
use selfsense_model::config::{Arch, CheckpointInfo, Recipe, TrainConfig};
use selfsense_model::data::{Normaliser, load_batch};
use selfsense_model::train::{EpochLog, RunOptions, epoch_plan, group, paste_for, train};
use tch::{Device, Kind, Tensor};

/// Image side of [`write_dataset`]'s images.
const SIDE: usize = 32;
/// Samples per session (half self, half environment).
const PER_SESSION: usize = 16;
const SCENES: [&str; 4] = ["front_computers", "front_towel", "in_lab", "front_glass"];

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn python() -> PathBuf {
    let python = std::env::var_os("SELFSENSE_PYTHON")
        .map_or_else(|| root().join(".venv/bin/python"), PathBuf::from);
    assert!(
        python.exists(),
        "{} is missing: source scripts/env.sh (it creates .venv and installs python/)",
        python.display()
    );
    python
}

/// Runs `python ARGS…` with the package importable from the checkout;
/// panics with its output unless it succeeds. Returns its stdout.
fn run_python(args: &[&std::ffi::OsStr]) -> String {
    let out = Command::new(python())
        .args(args)
        .env("PYTHONPATH", root().join("python"))
        .env("GLOO_SOCKET_IFNAME", "lo")
        .output()
        .expect("python starts");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "python {args:?} failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

fn equivalence_script() -> PathBuf {
    root().join("python/tests/equivalence.py")
}

/// A synthetic dataset in `dir` (format 1, masks): four scenes of
/// [`PER_SESSION`] samples each, random images, rectangular arm masks on
/// the self samples, random proprioception (one joint never moves); items
/// each sample as recorded plus, per scene, four environment images with
/// a self sample's proprioception; group 1 tests the first scene and
/// validates every fifth item of the others. With `shard`, also a copy in
/// `dir/sharded` (format 2, shards of `shard` samples).
fn write_dataset(dir: &Path, shard: usize) {
    let mut rng = Rng::new(42, 0);
    let plane = SIDE * SIDE;
    let (mut images, mut masks, mut proprio) = (Vec::new(), Vec::new(), Vec::<f32>::new());
    let mut samples = Vec::new();
    let mut items = Vec::new();
    let mut scene_items: Vec<Vec<usize>> = vec![Vec::new(); SCENES.len()];
    for (session, _) in SCENES.iter().enumerate() {
        let tone = rng.below(120) as u8;
        for k in 0..PER_SESSION {
            let me = k % 2 == 0;
            let sample = samples.len();
            samples.push(serde_json::json!({"session": session, "image_stamp_nanos": k, "joint_stamp_nanos": k, "tag": if me { "self" } else { "environment" }}));
            images.extend((0..3 * plane).map(|_| tone + rng.below(136) as u8));
            let (x0, y0) = (rng.below(SIDE / 2), rng.below(SIDE / 2));
            for y in 0..SIDE {
                for x in 0..SIDE {
                    let inside =
                        (x0..x0 + SIDE / 2).contains(&x) && (y0..y0 + SIDE / 2).contains(&y);
                    let edge = x == x0 || y == y0;
                    masks.push(match (me, inside, edge) {
                        (true, true, true) => 128,
                        (true, true, false) => 255,
                        _ => 0,
                    });
                }
            }
            for v in 0..51 {
                proprio.push(if v == 7 {
                    0.25
                } else {
                    (rng.normal() * (1.0 + v as f64 / 10.0) + v as f64) as f32
                });
            }
            scene_items[session].push(items.len());
            items.push(serde_json::json!({"image": sample, "proprio": sample, "tag": if me { "self" } else { "environment" }, "case": 0}));
        }
        for k in 0..4 {
            let base = session * PER_SESSION;
            scene_items[session].push(items.len());
            items.push(serde_json::json!({"image": base + 2 * k + 1, "proprio": base + 2 * k, "tag": "environment", "case": 4}));
        }
    }
    let (mut train, mut validation) = (Vec::new(), Vec::new());
    for list in &scene_items[1..] {
        for (k, &i) in list.iter().enumerate() {
            if k % 5 == 4 {
                validation.push(i);
            } else {
                train.push(i);
            }
        }
    }
    let mut manifest = serde_json::json!({
        "format": 1,
        "size": SIDE,
        "seed": 0,
        "sessions": SCENES.iter().map(|s| serde_json::json!({"path": format!("{s}.mcap"), "session_id": s, "scene": s})).collect::<Vec<_>>(),
        "samples": samples,
        "items": items,
        "groups": [{"number": 1, "test_scene": SCENES[0], "train": train, "validation": validation, "test": scene_items[0]}],
        "statistics": {},
        "masks": true,
    });
    let bytes: Vec<u8> = proprio.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(dir.join("images.u8"), &images).unwrap();
    std::fs::write(dir.join("masks.u8"), &masks).unwrap();
    std::fs::write(dir.join("proprio.f32"), &bytes).unwrap();
    std::fs::write(
        dir.join("manifest.json"),
        serde_json::to_vec(&manifest).unwrap(),
    )
    .unwrap();
    let sharded = dir.join("sharded");
    std::fs::create_dir_all(&sharded).unwrap();
    let n = SCENES.len() * PER_SESSION;
    let mut shards = Vec::new();
    for (k, start) in (0..n).step_by(shard).enumerate() {
        let end = (start + shard).min(n);
        let name = |stem: &str, ext: &str| format!("{stem}-{k:05}.{ext}");
        std::fs::write(
            sharded.join(name("images", "u8")),
            &images[start * 3 * plane..end * 3 * plane],
        )
        .unwrap();
        std::fs::write(
            sharded.join(name("masks", "u8")),
            &masks[start * plane..end * plane],
        )
        .unwrap();
        std::fs::write(
            sharded.join(name("proprio", "f32")),
            &bytes[start * 51 * 4..end * 51 * 4],
        )
        .unwrap();
        shards.push(serde_json::json!({"samples": end - start, "images": name("images", "u8"), "proprio": name("proprio", "f32"), "masks": name("masks", "u8")}));
    }
    manifest["format"] = 2.into();
    manifest["shards"] = shards.into();
    std::fs::write(
        sharded.join("manifest.json"),
        serde_json::to_vec(&manifest).unwrap(),
    )
    .unwrap();
}

fn info(arch: Arch, recipe: Recipe) -> CheckpointInfo {
    CheckpointInfo {
        format: 1,
        arch,
        image_size: SIDE as u32,
        proprio_mean: (0..51).map(|v| v as f32 / 7.0).collect(),
        proprio_std: (0..51).map(|v| 0.5 + v as f32 / 20.0).collect(),
        train: TrainConfig {
            arch,
            ..recipe.config()
        },
        epoch: 1,
        validation_accuracy: 0.5,
        test_scene: "in_lab".to_owned(),
    }
}

fn read(path: &Path) -> std::collections::HashMap<String, Tensor> {
    Tensor::read_safetensors(path)
        .unwrap()
        .into_iter()
        .collect()
}

fn max_diff(a: &Tensor, b: &Tensor) -> f64 {
    assert_eq!(a.size(), b.size());
    (a - b).abs().max().double_value(&[])
}

/// (a) One checkpoint, both sides: the same logits within 1e-4; each side
/// loads the other's weights (exact names and shapes, nothing extra).
#[test]
fn a_checkpoint_gives_the_same_logits_in_pytorch_and_each_side_loads_the_others() {
    let dir = tempfile::tempdir().unwrap();
    for (name, arch, train) in [
        ("paper", Arch::Paper, Recipe::Paper),
        ("reference", Arch::ReferenceCode, Recipe::ReferenceCode),
        ("mask", Arch::Paper, Recipe::Selfsense),
    ] {
        let model = Model::new(info(arch, train), Device::Cpu, 9);
        let ckpt = dir.path().join(format!("{name}.safetensors"));
        model.save(&ckpt).unwrap();
        let channels = model.info.image_channels();
        let wave =
            |len: i64, step: f64| (Tensor::arange(len, (Kind::Float, Device::Cpu)) * step).sin();
        let s = SIDE as i64;
        let images = wave(3 * channels * s * s, 0.0173).view([3, channels, s, s]);
        let proprio = wave(3 * 51, 0.71).view([3, 51]) * 2.0;
        let inputs = dir.path().join(format!("{name}-inputs.safetensors"));
        Tensor::write_safetensors(&[("images", &images), ("proprio", &proprio)], &inputs).unwrap();
        let out = dir.path().join(name);
        let printed = run_python(&[
            equivalence_script().as_os_str(),
            "logits".as_ref(),
            ckpt.as_os_str(),
            inputs.as_os_str(),
            out.as_os_str(),
        ]);
        assert!(printed.contains("exact names"), "{printed}");
        let from_python = read(&out.join("logits.safetensors"));
        let ours = tch::no_grad(|| model.net.forward_t(&images, &proprio, false));
        let diff = max_diff(&ours, &from_python["rust_weights"]);
        assert!(
            diff < 1e-4,
            "{name}: logits of the Rust checkpoint differ by {diff}"
        );
        // The Python network's checkpoint loads here (Model::load checks
        // every name and shape, missing and unexpected) and agrees.
        let theirs = Model::load(&out.join("python.safetensors"), Device::Cpu)
            .unwrap_or_else(|e| panic!("{name}: the PyTorch checkpoint does not load: {e}"));
        assert_eq!(
            theirs.info, model.info,
            "{name}: the description round-trips"
        );
        let mut ours_names: Vec<_> = model.vs.variables().into_keys().collect();
        let mut their_names: Vec<_> = theirs.vs.variables().into_keys().collect();
        ours_names.sort();
        their_names.sort();
        assert_eq!(ours_names, their_names);
        let logits = tch::no_grad(|| theirs.net.forward_t(&images, &proprio, false));
        let diff = max_diff(&logits, &from_python["python_weights"]);
        assert!(
            diff < 1e-4,
            "{name}: logits of the PyTorch checkpoint differ by {diff}"
        );
        assert!(
            max_diff(&logits, &ours) > 1e-3,
            "{name}: the two networks' own weights differ, so the comparison above tells"
        );
    }
}

/// Recipes checked for (b): flips; crops and scene batches; paste, jitter
/// and the mask plane; raw blocks.
const LOADER_RECIPES: [(Recipe, usize); 4] = [
    (Recipe::Paper, 8),
    (Recipe::SelfsenseNoMask, 8),
    (Recipe::Selfsense, 8),
    (Recipe::ReferenceCode, 4),
];

/// (b) The same seed gives both loaders the same batches (items in the same
/// order) and the same image, proprioception and label tensors within
/// 1e-5, for epochs 1 and 2, unsharded and sharded; and two processes'
/// parts make up each global batch.
#[test]
fn both_loaders_give_the_same_batches_and_tensors_from_a_seed() {
    let dir = tempfile::tempdir().unwrap();
    write_dataset(dir.path(), 7);
    let reader = DatasetReader::open(dir.path()).unwrap();
    // The sharded copy reads as the single files in Rust too.
    let sharded = DatasetReader::open(&dir.path().join("sharded")).unwrap();
    let all: Vec<usize> = (0..reader.manifest().items.len()).collect();
    let (images, proprio, labels) = reader.batch(&all).unwrap();
    assert_eq!(sharded.batch(&all).unwrap(), (images, proprio, labels));
    let g = group(&reader, 1).unwrap().clone();
    for (recipe, batch_size) in LOADER_RECIPES {
        let config = TrainConfig {
            batch_size,
            seed: 5,
            max_steps_per_epoch: if recipe == Recipe::ReferenceCode {
                9
            } else {
                0
            },
            ..recipe.config()
        };
        let normaliser = Normaliser::for_config(&reader, &g.train, &config).unwrap();
        let paste = paste_for(&reader, &g.train, &config);
        let mut tensors: Vec<(String, Tensor)> = Vec::new();
        let mut pasted = 0;
        for epoch in 1..=2 {
            let plan = epoch_plan(&reader, &g.train, &config, paste.clone(), epoch).unwrap();
            tensors.push((
                format!("e{epoch}.count"),
                Tensor::from_slice(&[plan.len() as i64]),
            ));
            for (k, planned) in plan.iter().enumerate() {
                pasted += planned
                    .augment
                    .iter()
                    .filter(|a| a.background.is_some())
                    .count();
                let batch =
                    load_batch(&reader, &planned.items, &normaliser, &planned.augment).unwrap();
                let items: Vec<i64> = batch.items.iter().map(|&i| i as i64).collect();
                for (what, t) in [
                    ("images", batch.images),
                    ("proprio", batch.proprio),
                    ("labels", batch.labels),
                    ("items", Tensor::from_slice(&items)),
                ] {
                    tensors.push((format!("e{epoch}.b{k}.{what}"), t));
                }
            }
        }
        if recipe == Recipe::Selfsense {
            assert!(pasted > 0, "the selfsense recipe's plan pastes some arms");
        }
        let reference = dir.path().join(format!("{}.safetensors", recipe.name()));
        Tensor::write_safetensors(&tensors, &reference).unwrap();
        for dataset in [dir.path().to_owned(), dir.path().join("sharded")] {
            let printed = run_python(&[
                equivalence_script().as_os_str(),
                "batches".as_ref(),
                dataset.as_os_str(),
                reference.as_os_str(),
                recipe.name().as_ref(),
                batch_size.to_string().as_ref(),
                "5".as_ref(),
                config.max_steps_per_epoch.to_string().as_ref(),
            ]);
            assert!(printed.contains("batches agree"), "{printed}");
        }
    }
}

fn log(run: &Path) -> Vec<EpochLog> {
    std::fs::read_to_string(run.join("train.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// Trains `recipe` in PyTorch on `processes` processes from `init`.
fn train_python(dataset: &Path, run: &Path, init: &Path, recipe: Recipe, processes: usize) {
    let common: Vec<std::ffi::OsString> = [
        dataset.as_os_str(),
        "-o".as_ref(),
        run.as_os_str(),
        "--recipe".as_ref(),
        recipe.name().as_ref(),
        "--epochs".as_ref(),
        "2".as_ref(),
        "--batch-size".as_ref(),
        "8".as_ref(),
        "--seed".as_ref(),
        "3".as_ref(),
        "--init".as_ref(),
        init.as_os_str(),
        "--device".as_ref(),
        "cpu".as_ref(),
    ]
    .iter()
    .map(|s| s.to_os_string())
    .collect();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .unwrap()
        .port()
        .to_string();
    let mut args: Vec<std::ffi::OsString> = if processes == 1 {
        vec!["-m".into(), "selfsense.train".into()]
    } else {
        [
            "-m",
            "torch.distributed.run",
            "--nproc_per_node",
            &processes.to_string(),
            "--master_addr",
            "127.0.0.1",
            "--master_port",
            &port,
            "-m",
            "selfsense.train",
        ]
        .iter()
        .map(Into::into)
        .collect()
    };
    args.extend(common);
    let refs: Vec<&std::ffi::OsStr> = args.iter().map(std::ffi::OsString::as_os_str).collect();
    let _ = run_python(&refs);
}

/// (c) From one initialisation (written by the PyTorch side, loaded by the
/// Rust trainer as its pretrained weights), two epochs of the paper,
/// selfsense-no-mask (balanced loss, crops, scene batches) and
/// reference-code (SGD, raw blocks) recipes follow the same curve. On one
/// process within 1e-6 relative, validation accuracy equal: the same
/// libtorch computes the same batches, and the PyTorch trainer steps with
/// libtorch's Adam and SGD arithmetic. On two `DistributedDataParallel`
/// processes within 15 % relative, validation accuracy within 0.2: each
/// process normalises its half batch by its own statistics.
#[test]
fn a_short_run_follows_the_same_curve_in_both_trainers() {
    let dir = tempfile::tempdir().unwrap();
    write_dataset(dir.path(), 7);
    for recipe in [
        Recipe::Paper,
        Recipe::SelfsenseNoMask,
        Recipe::ReferenceCode,
    ] {
        let init = dir
            .path()
            .join(format!("init-{}.safetensors", recipe.name()));
        let _ = run_python(&[
            equivalence_script().as_os_str(),
            "init".as_ref(),
            init.as_os_str(),
            recipe.name().as_ref(),
        ]);
        let config = TrainConfig {
            epochs: 2,
            batch_size: 8,
            seed: 3,
            ..recipe.config()
        };
        let rust_run = dir.path().join(format!("rust-{}", recipe.name()));
        let options = RunOptions {
            pretrained: Some(init.clone()),
            ..RunOptions::fresh(Device::Cpu)
        };
        let _ = train(dir.path(), &rust_run, &config, &options, &mut |_| {}).unwrap();
        let rust = log(&rust_run);
        for (processes, tolerance, accuracy) in [(1, 1e-6, 1e-9), (2, 0.15, 0.2 + 1e-9)] {
            let run = dir
                .path()
                .join(format!("python-{}-{processes}", recipe.name()));
            train_python(dir.path(), &run, &init, recipe, processes);
            let python = log(&run);
            assert_eq!(python.len(), 2);
            for (r, p) in rust.iter().zip(&python) {
                let relative = (r.train_loss - p.train_loss).abs() / r.train_loss.abs();
                eprintln!(
                    "{} on {processes}: epoch {}: train loss {} (Rust) {} (PyTorch), relative {relative:.2e}; validation accuracy {} {}",
                    recipe.name(),
                    r.epoch,
                    r.train_loss,
                    p.train_loss,
                    r.validation_accuracy,
                    p.validation_accuracy
                );
                assert!(
                    relative < tolerance,
                    "{} on {processes} processes, epoch {}: train loss {} against {}",
                    recipe.name(),
                    r.epoch,
                    r.train_loss,
                    p.train_loss
                );
                if processes == 1 {
                    let relative =
                        (r.validation_loss - p.validation_loss).abs() / r.validation_loss.abs();
                    assert!(
                        relative < tolerance,
                        "{}, epoch {}: validation loss {} against {}",
                        recipe.name(),
                        r.epoch,
                        r.validation_loss,
                        p.validation_loss
                    );
                }
                assert!(
                    (r.validation_accuracy - p.validation_accuracy).abs() <= accuracy,
                    "{} on {processes} processes, epoch {}: validation accuracy {} against {}",
                    recipe.name(),
                    r.epoch,
                    r.validation_accuracy,
                    p.validation_accuracy
                );
            }
            // The PyTorch run's checkpoints load here.
            let model = Model::load(&run, Device::Cpu).unwrap();
            assert_eq!(model.info.train.recipe, recipe);
        }
    }
}
