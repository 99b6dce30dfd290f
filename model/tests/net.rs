//! The network: shapes, names, determinism, checkpoints, saliency.

use selfsense_model::checkpoint::Model;
use selfsense_model::config::{Arch, CheckpointInfo, TrainConfig};
use selfsense_model::predict::{Input, p_self};
use selfsense_model::saliency::{Method, Target, saliency};
use tch::{Device, Kind, Tensor};

fn info(arch: Arch, size: u32) -> CheckpointInfo {
    CheckpointInfo {
        format: 1,
        arch,
        image_size: size,
        proprio_mean: vec![0.0; 51],
        proprio_std: vec![1.0; 51],
        train: TrainConfig::default(),
        epoch: 1,
        validation_accuracy: 0.5,
        test_scene: "in_lab".to_owned(),
    }
}

fn inputs(n: i64, size: i64) -> (Tensor, Tensor) {
    // Deterministic without libtorch's global generator (tests run in parallel).
    let wave = |len: i64, step: f64| (Tensor::arange(len, (Kind::Float, Device::Cpu)) * step).sin();
    (
        wave(n * 3 * size * size, 0.173).view([n, 3, size, size]),
        wave(n * 51, 0.71).view([n, 51]),
    )
}

#[test]
fn layouts_have_the_papers_widths_and_torchvision_names() {
    let paper = Model::new(info(Arch::Paper, 32), Device::Cpu, 1);
    let vars = paper.vs.variables();
    for (name, shape) in [
        ("conv1.weight", vec![64, 3, 7, 7]),
        ("bn1.running_var", vec![64]),
        ("layer1.0.conv1.weight", vec![64, 64, 3, 3]),
        ("layer2.0.downsample.0.weight", vec![128, 64, 1, 1]),
        ("layer4.1.bn2.bias", vec![512]),
        ("fc.weight", vec![19, 512]),
        ("fc0.weight", vec![76, 51]),
        ("fc1.weight", vec![32, 95]),
        ("fc2.weight", vec![2, 32]),
    ] {
        assert_eq!(vars[name].size(), shape, "{name}");
    }
    let reference = Model::new(info(Arch::ReferenceCode, 32), Device::Cpu, 1);
    let vars = reference.vs.variables();
    assert!(!vars.contains_key("fc0.weight"));
    assert_eq!(vars["fc1.weight"].size(), [50, 70]);
    assert_eq!(vars["fc2.weight"].size(), [2, 50]);
}

#[test]
fn same_seed_same_outputs_and_a_checkpoint_reproduces_them() {
    let (images, proprio) = inputs(3, 32);
    let a = Model::new(info(Arch::Paper, 32), Device::Cpu, 5);
    let b = Model::new(info(Arch::Paper, 32), Device::Cpu, 5);
    let c = Model::new(info(Arch::Paper, 32), Device::Cpu, 6);
    let pa = a.probabilities(&images, &proprio);
    assert!(pa.allclose(&b.probabilities(&images, &proprio), 0.0, 0.0, false));
    assert!(!pa.allclose(&c.probabilities(&images, &proprio), 1e-6, 1e-6, false));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.safetensors");
    a.save(&path).unwrap();
    let back = Model::load(&path, Device::Cpu).unwrap();
    assert_eq!(back.info, a.info);
    assert!(pa.allclose(&back.probabilities(&images, &proprio), 0.0, 0.0, false));
    // The wrong architecture's weights are refused with a hint.
    let mut wrong = info(Arch::ReferenceCode, 32);
    wrong.epoch = 2;
    std::fs::write(
        path.with_extension("json"),
        serde_json::to_vec(&wrong).unwrap(),
    )
    .unwrap();
    let err = Model::load(&path, Device::Cpu).unwrap_err().to_string();
    assert!(
        err.contains("--arch") && err.contains("m.safetensors"),
        "{err}"
    );
}

#[test]
fn saliency_maps_cover_the_image_and_differ_by_method() {
    let model = Model::new(info(Arch::Paper, 32), Device::Cpu, 3);
    let pixels: Vec<u8> = (0..32 * 32 * 3).map(|i| (i * 13 % 256) as u8).collect();
    let proprio = vec![0.1f32; 51];
    let input = Input {
        pixels: &pixels,
        proprio: &proprio,
        mask: None,
    };
    let vanilla = saliency(&model, input, Method::Vanilla, Target::Predicted, None).unwrap();
    let guided = saliency(&model, input, Method::Guided, Target::Predicted, None).unwrap();
    for s in [&vanilla, &guided] {
        let map = s.display_map();
        assert_eq!(map.len(), 32 * 32);
        assert!(map.iter().all(|v| (0.0..=1.0).contains(v)));
        assert!(
            s.max_map().iter().filter(|v| **v != 0.0).count() > 100,
            "a map that is mostly zero"
        );
    }
    assert!((vanilla.p_self - guided.p_self).abs() < 1e-6);
    assert_ne!(vanilla.max_map(), guided.max_map());
}

/// Test-time adaptation sets the first batch norm's statistics to those of
/// `conv1`'s output over the given images (the mean of the batches'
/// statistics), changes nothing trainable, and leaves the model as it was
/// when a batch fails to load.
#[test]
fn batch_norm_adaptation_measures_the_new_images_statistics() {
    use selfsense_model::eval::adapt_batch_norm_on;
    let mut model = Model::new(info(Arch::Paper, 32), Device::Cpu, 2);
    let (a, pa) = inputs(4, 32);
    // A second batch shifted and scaled, as another scene's light would.
    let b = &a * 2.0 + 0.5;
    let labels = Tensor::zeros([4], (Kind::Int64, Device::Cpu));
    let weights = model.vs.variables()["conv1.weight"].copy();
    let trainable_before: Vec<Tensor> = model
        .vs
        .trainable_variables()
        .iter()
        .map(Tensor::copy)
        .collect();
    let batches = [&a, &b].map(|x| Ok((x.shallow_clone(), pa.shallow_clone(), labels.copy())));
    assert_eq!(
        adapt_batch_norm_on(&mut model, batches.into_iter()).unwrap(),
        2
    );
    let conv = |x: &Tensor| x.conv2d(&weights, None::<Tensor>, [2, 2], [3, 3], [1, 1], 1);
    let (ca, cb) = (conv(&a), conv(&b));
    let mean = (ca.mean_dim([0i64, 2, 3].as_slice(), false, Kind::Float)
        + cb.mean_dim([0i64, 2, 3].as_slice(), false, Kind::Float))
        / 2.0;
    // Unbiased per-batch variances, averaged.
    let var = |c: &Tensor| c.var_correction([0i64, 2, 3].as_slice(), 1, false);
    let variance = (var(&ca) + var(&cb)) / 2.0;
    let vars = model.vs.variables();
    assert!(vars["bn1.running_mean"].allclose(&mean, 1e-4, 1e-5, false));
    assert!(vars["bn1.running_var"].allclose(&variance, 1e-3, 1e-5, false));
    for (before, after) in trainable_before.iter().zip(model.vs.trainable_variables()) {
        assert!(before.equal(&after), "adaptation changed a weight");
    }
    // A failing batch after a good one: the statistics are put back.
    let adapted = vars["layer3.1.bn2.running_var"].copy();
    let failing = vec![
        Ok((a.shallow_clone(), pa.shallow_clone(), labels.copy())),
        Err(selfsense_model::error::Error::InvalidArgument(
            "unreadable".to_owned(),
        )),
    ];
    assert!(adapt_batch_norm_on(&mut model, failing.into_iter()).is_err());
    assert!(model.vs.variables()["layer3.1.bn2.running_var"].equal(&adapted));
    assert!(adapt_batch_norm_on(&mut model, std::iter::empty()).is_err());
}

/// The workspace's Python (`SELFSENSE_PYTHON`, else `.venv/bin/python`).
fn python() -> std::path::PathBuf {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let python = std::env::var_os("SELFSENSE_PYTHON")
        .map_or_else(|| root.join(".venv/bin/python"), std::path::PathBuf::from);
    assert!(
        python.exists(),
        "{} is missing: run scripts/test, which creates .venv with torchvision",
        python.display()
    );
    python
}

#[test]
fn the_backbone_loads_into_torchvision_resnet18_and_agrees_with_it() {
    let dir = tempfile::tempdir().unwrap();
    let model = Model::new(info(Arch::Paper, 64), Device::Cpu, 11);
    let ckpt = dir.path().join("m.safetensors");
    model.save(&ckpt).unwrap();
    let io = dir.path().join("io.safetensors");
    selfsense_model::net::write_reference_outputs(&model, &io).unwrap();
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/python/torchvision_check.py");
    let out = std::process::Command::new(python())
        .arg(script)
        .arg(&ckpt)
        .arg(&io)
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(
        out.status.success() && stdout.contains("torchvision agrees"),
        "{stdout}\n{stderr}"
    );
}

/// A network trained with `--proprio-mask` takes a fourth image plane, its
/// prediction depends on it, its saliency stays one map over the colour
/// planes, and torchvision's RGB filters load into it with the mask's
/// filters at zero.
#[test]
fn a_network_that_feels_where_its_arms_are_takes_their_mask() {
    let mut with_mask = info(Arch::Paper, 32);
    with_mask.train.proprio_mask = true;
    assert_eq!(with_mask.image_channels(), 4);
    let mut model = Model::new(with_mask, Device::Cpu, 3);
    assert_eq!(model.vs.variables()["conv1.weight"].size(), [64, 4, 7, 7]);
    let pixels: Vec<u8> = (0..32 * 32 * 3).map(|i| (i * 13 % 256) as u8).collect();
    let proprio = vec![0.1f32; 51];
    let none = vec![0u8; 32 * 32];
    let left: Vec<u8> = (0..32 * 32)
        .map(|i| if i % 32 < 16 { 255 } else { 0 })
        .collect();
    let input = |mask| Input {
        pixels: &pixels,
        proprio: &proprio,
        mask: Some(mask),
    };
    assert!(
        (p_self(&model, input(&none)) - p_self(&model, input(&left))).abs() > 1e-7,
        "the mask changes the prediction"
    );
    let s = saliency(
        &model,
        input(&left),
        Method::Vanilla,
        Target::Predicted,
        None,
    )
    .unwrap();
    assert_eq!(s.gradient.len(), 3 * 32 * 32);
    assert_eq!(s.max_map().len(), 32 * 32);
    // ImageNet-style RGB filters: copied into the colour planes, mask plane zero.
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("resnet18.safetensors");
    let rgb = Tensor::ones([64, 3, 7, 7], (Kind::Float, Device::Cpu)) * 0.5;
    Tensor::write_safetensors(&[("conv1.weight", &rgb)], &file).unwrap();
    assert_eq!(model.load_backbone(&file).unwrap(), 1);
    let conv1 = model.vs.variables()["conv1.weight"].copy();
    assert!(conv1.narrow(1, 0, 3).allclose(&rgb, 0.0, 0.0, false));
    let mask_filters = conv1
        .narrow(1, 3, 1)
        .abs()
        .sum(Kind::Float)
        .double_value(&[]);
    assert!(
        mask_filters.abs() < f64::EPSILON,
        "mask filters start at 0: {mask_filters}"
    );
}
