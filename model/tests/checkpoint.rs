//! Checkpoints are checked before use: the description's fields against
//! their ranges, the weights' names, shapes, dtypes and values against the
//! network the description names; each refusal names what is wrong, what
//! was expected, what to do, and ends with the file.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use std::path::{Path, PathBuf};

use selfsense_model::checkpoint::Model;
use selfsense_model::config::{Arch, CheckpointInfo, TrainConfig};
use tch::{Device, Kind, Tensor};

fn info(arch: Arch) -> CheckpointInfo {
    CheckpointInfo {
        format: 1,
        arch,
        image_size: 32,
        proprio_mean: vec![0.0; 51],
        proprio_std: vec![1.0; 51],
        train: TrainConfig {
            arch,
            ..TrainConfig::default()
        },
        epoch: 1,
        validation_accuracy: 0.5,
        test_scene: "in_lab".to_owned(),
    }
}

/// A saved paper network (seeded) in a fresh directory.
fn saved() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.safetensors");
    Model::new(info(Arch::Paper), Device::Cpu, 11)
        .save(&path)
        .unwrap();
    (dir, path)
}

/// Rewrites the weights file through `edit` of its named tensors.
fn edit_weights(path: &Path, edit: impl FnOnce(&mut Vec<(String, Tensor)>)) {
    let mut tensors = Tensor::read_safetensors(path).unwrap();
    edit(&mut tensors);
    Tensor::write_safetensors(&tensors, path).unwrap();
}

/// Rewrites the description through `edit` of its JSON.
fn edit_info(path: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let json = path.with_extension("json");
    let mut value: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    edit(&mut value);
    std::fs::write(&json, serde_json::to_vec(&value).unwrap()).unwrap();
}

fn refusal(path: &Path) -> String {
    Model::load(path, Device::Cpu).unwrap_err().to_string()
}

fn replace(tensors: &mut [(String, Tensor)], name: &str, value: Tensor) {
    let slot = tensors.iter_mut().find(|(n, _)| n == name).unwrap();
    slot.1 = value;
}

#[test]
fn broadcastable_but_wrong_shapes_are_refused_with_both_shapes() {
    let (_dir, path) = saved();
    edit_weights(&path, |t| {
        replace(
            t,
            "fc2.weight",
            Tensor::zeros([1, 32], (Kind::Float, Device::Cpu)),
        );
        replace(
            t,
            "conv1.weight",
            Tensor::zeros([1], (Kind::Float, Device::Cpu)),
        );
    });
    let err = refusal(&path);
    assert!(
        err.contains("fc2.weight has shape [1, 32], and it must be [2, 32]")
            && err.contains("conv1.weight has shape [1], and it must be [64, 3, 7, 7]"),
        "{err}"
    );
    assert!(
        err.contains("retrain or re-export") && err.ends_with("m.safetensors"),
        "{err}"
    );
    assert!(
        !err.contains("--arch"),
        "no architecture fits these shapes, so no --arch hint: {err}"
    );
}

#[test]
fn a_tensor_of_another_dtype_is_refused_by_name() {
    let (_dir, path) = saved();
    edit_weights(&path, |t| {
        let bias = t
            .iter()
            .find(|(n, _)| n == "fc2.bias")
            .unwrap()
            .1
            .to_kind(Kind::Double);
        replace(t, "fc2.bias", bias);
    });
    let err = refusal(&path);
    assert!(
        err.contains("fc2.bias is F64, and the network's tensors are F32")
            && err.ends_with("m.safetensors"),
        "{err}"
    );
}

#[test]
fn nan_or_infinite_weights_are_refused_with_their_count() {
    let (_dir, path) = saved();
    edit_weights(&path, |t| {
        replace(
            t,
            "fc2.weight",
            Tensor::full([2, 32], f64::NAN, (Kind::Float, Device::Cpu)),
        );
    });
    let err = refusal(&path);
    assert!(
        err.contains("fc2.weight holds 64 NaN or infinite value(s) of 64"),
        "{err}"
    );
    let (_dir, path) = saved();
    edit_weights(&path, |t| {
        let var = t
            .iter()
            .find(|(n, _)| n == "bn1.running_var")
            .unwrap()
            .1
            .copy();
        let _ = var.get(3).fill_(f64::INFINITY);
        replace(t, "bn1.running_var", var);
    });
    let err = refusal(&path);
    assert!(
        err.contains("bn1.running_var holds 1 NaN or infinite"),
        "{err}"
    );
}

#[test]
fn negative_batch_norm_variances_are_refused() {
    let (_dir, path) = saved();
    edit_weights(&path, |t| {
        replace(
            t,
            "layer1.0.bn2.running_var",
            Tensor::full([64], -1.0, (Kind::Float, Device::Cpu)),
        );
    });
    let err = refusal(&path);
    assert!(
        err.contains("layer1.0.bn2.running_var holds 64 negative variance(s)"),
        "{err}"
    );
}

#[test]
fn missing_and_unexpected_tensors_are_both_reported() {
    let (_dir, path) = saved();
    edit_weights(&path, |t| {
        t.retain(|(n, _)| n != "fc0.bias" && n != "layer3.1.bn1.running_mean");
        t.push((
            "fc3.weight".to_owned(),
            Tensor::zeros([2, 2], (Kind::Float, Device::Cpu)),
        ));
    });
    let err = refusal(&path);
    assert!(
        err.contains("2 tensor(s) missing (fc0.bias, layer3.1.bn1.running_mean)")
            && err.contains("1 unexpected tensor(s) (fc3.weight)"),
        "{err}"
    );
}

#[test]
fn another_networks_weights_get_the_option_that_made_them_as_a_hint() {
    // Paper weights, a description saying reference code: --arch.
    let (_dir, path) = saved();
    edit_info(&path, |v| {
        v["arch"] = "reference-code".into();
        v["train"]["arch"] = "reference-code".into();
    });
    let err = refusal(&path);
    assert!(
        err.contains("these are the weights of a paper network (3 image planes)")
            && err.contains("another --arch")
            && !err.contains("--proprio-mask"),
        "{err}"
    );
    // Three-plane weights, a description saying the mask's fourth: --proprio-mask.
    let (_dir, path) = saved();
    edit_info(&path, |v| v["train"]["proprio_mask"] = true.into());
    let err = refusal(&path);
    assert!(
        err.contains("trained without --proprio-mask") && !err.contains("--arch"),
        "{err}"
    );
}

#[test]
fn a_damaged_weights_file_is_called_damaged_not_another_architecture() {
    let (_dir, path) = saved();
    let bytes = std::fs::read(&path).unwrap();
    let header_too_long = {
        let mut b = bytes.clone();
        b[..8].copy_from_slice(&(1u64 << 63).to_le_bytes());
        b
    };
    for (what, content) in [
        ("half", bytes[..bytes.len() / 2].to_vec()),
        ("8 bytes", bytes[..8].to_vec()),
        ("empty", Vec::new()),
        ("header length 2^63", header_too_long),
    ] {
        std::fs::write(&path, &content).unwrap();
        let err = refusal(&path);
        assert!(
            err.contains("not a readable safetensors file")
                && err.contains("truncated or damaged")
                && !err.contains("--arch")
                && err.ends_with("m.safetensors"),
            "{what}: {err}"
        );
    }
}

#[test]
fn description_fields_out_of_range_are_refused_by_name() {
    type Edit = Box<dyn Fn(&mut serde_json::Value)>;
    let cases: [(&str, Edit, &str); 8] = [
        (
            "empty mean",
            Box::new(|v| v["proprio_mean"] = serde_json::json!([])),
            "proprio_mean has 0 values, and the network takes 51",
        ),
        (
            "zero deviations",
            Box::new(|v| v["proprio_std"] = serde_json::json!(vec![0.0; 51])),
            "proprio_std[0] is 0, below 0.001",
        ),
        (
            "huge images",
            Box::new(|v| v["image_size"] = 60_000.into()),
            "image_size is 60000, outside 16 to 1024",
        ),
        (
            "no image",
            Box::new(|v| v["image_size"] = 0.into()),
            "image_size is 0, outside 16 to 1024",
        ),
        (
            "another format",
            Box::new(|v| v["format"] = 2.into()),
            "format is 2, and this selfsense reads format 1",
        ),
        (
            "accuracy above one",
            Box::new(|v| v["validation_accuracy"] = 1.5.into()),
            "validation_accuracy is 1.5",
        ),
        (
            "group 0",
            Box::new(|v| v["train"]["group"] = 0.into()),
            "train.group is 0, and groups are 1 to 4",
        ),
        (
            "negative rate",
            Box::new(|v| v["train"]["learning_rate"] = (-1.0).into()),
            "train.learning_rate is -1",
        ),
    ];
    for (what, edit, expected) in cases {
        let (_dir, path) = saved();
        edit_info(&path, edit);
        let err = refusal(&path);
        assert!(
            err.contains(expected)
                && err.contains("retrain or re-export")
                && err.ends_with("m.json"),
            "{what}: {err}"
        );
    }
}

#[test]
fn a_valid_checkpoint_still_loads_exactly() {
    let (_dir, path) = saved();
    let original = Model::new(info(Arch::Paper), Device::Cpu, 11);
    let back = Model::load(&path, Device::Cpu).unwrap();
    let ours = original.vs.variables();
    for (name, value) in back.vs.variables() {
        assert_eq!(value.kind(), Kind::Float, "{name}");
        assert!(value.equal(&ours[&name]), "{name} differs after loading");
    }
}
