//! The inference copy of the network (`inference::InferenceNet`): batch
//! norms folded into the convolutions, each weight layout, traced passes,
//! and inputs of another size refused.

use selfsense_model::checkpoint::Model;
use selfsense_model::config::{Arch, CheckpointInfo, TrainConfig};
use selfsense_model::inference::{InferenceNet, Layout};
use selfsense_model::predict::{Input, p_self};
use selfsense_model::saliency::{Method, Target, saliency, saliency_given, saliency_traced};
use tch::{Device, Kind, Tensor};

const LAYOUTS: [Layout; 3] = [Layout::Plain, Layout::ChannelsLast, Layout::Mkldnn];

fn info(arch: Arch, size: u32, proprio_mask: bool) -> CheckpointInfo {
    CheckpointInfo {
        format: 1,
        arch,
        image_size: size,
        proprio_mean: vec![0.0; 51],
        proprio_std: vec![1.0; 51],
        train: TrainConfig {
            proprio_mask,
            ..TrainConfig::default()
        },
        epoch: 1,
        validation_accuracy: 0.5,
        test_scene: "in_lab".to_owned(),
    }
}

/// Deterministic values without libtorch's global generator (tests run in
/// parallel): a sine wave of `len` values.
fn wave(len: i64, step: f64, phase: f64) -> Tensor {
    ((Tensor::arange(len, (Kind::Float, Device::Cpu)) * step) + phase).sin()
}

/// A network whose batch norms have statistics of their own, as training
/// leaves them: every batch norm's scale and shift set per channel (0.6–1.4,
/// ±0.2), then its running means and variances estimated by 40
/// training-mode passes over batches of varied images (nothing else
/// changes), so each channel's mean and variance are far from their
/// initial 0 and 1 and differ channel to channel.
fn model_with_statistics(arch: Arch, size: u32, proprio_mask: bool, seed: u64) -> Model {
    let model = Model::new(info(arch, size, proprio_mask), Device::Cpu, seed);
    let mut vars = model.vs.variables();
    tch::no_grad(|| {
        for (k, (name, var)) in vars.iter_mut().enumerate() {
            let is_bn =
                name.starts_with("bn") || name.contains(".bn") || name.contains("downsample.1");
            if !is_bn || name.contains("running") {
                continue;
            }
            let n = var.numel() as i64;
            let value = if name.ends_with(".weight") {
                wave(n, 0.51, k as f64) * 0.4 + 1.0
            } else {
                wave(n, 0.19, k as f64) * 0.2
            };
            var.copy_(&value.view(var.size().as_slice()));
        }
        let channels = if proprio_mask { 4 } else { 3 };
        let s = i64::from(size);
        for pass in 0..40 {
            let images = (wave(
                4 * channels * s * s,
                0.01 + 0.003 * f64::from(pass),
                f64::from(pass),
            ) * 1.5
                + 0.2)
                .view([4, channels, s, s]);
            let proprio = wave(4 * 51, 0.3, f64::from(pass)).view([4, 51]);
            let _ = model.net.forward_t(&images, &proprio, true);
        }
    });
    model
}

fn inputs(n: i64, channels: i64, size: i64) -> (Tensor, Tensor) {
    (
        wave(n * channels * size * size, 0.173, 0.0).view([n, channels, size, size]),
        wave(n * 51, 0.71, 0.3).view([n, 51]),
    )
}

fn values(t: &Tensor) -> Vec<f32> {
    Vec::try_from(t.to_kind(Kind::Float).contiguous().flatten(0, -1))
        .expect("a float tensor converts to a Vec<f32>")
}

fn largest_difference(a: &Tensor, b: &Tensor) -> f64 {
    (a - b).abs().max().double_value(&[])
}

#[test]
fn folded_logits_and_probabilities_equal_the_networks() {
    for (arch, mask) in [
        (Arch::Paper, false),
        (Arch::ReferenceCode, false),
        (Arch::Paper, true),
    ] {
        let model = model_with_statistics(arch, 64, mask, 3);
        let channels = if mask { 4 } else { 3 };
        let (images, proprio) = inputs(3, channels, 64);
        let expected = tch::no_grad(|| model.net.forward_t(&images, &proprio, false));
        let probabilities = model.probabilities(&images, &proprio);
        // The statistics matter: the same weights with batch norm's initial
        // statistics give other logits, so a fold that dropped them fails.
        let fresh = Model::new(info(arch, 64, mask), Device::Cpu, 3);
        let initial = tch::no_grad(|| fresh.net.forward_t(&images, &proprio, false));
        assert!(
            largest_difference(&initial, &expected) > 1e-2,
            "{arch:?}: the statistics change the logits"
        );
        for layout in LAYOUTS {
            let net = InferenceNet::with_layout(&model, layout).unwrap();
            let logits = net.logits(&images, &proprio).unwrap();
            assert_eq!(logits.size(), [3, 2]);
            let d = largest_difference(&logits, &expected);
            assert!(
                d <= 1e-4,
                "{arch:?} {layout:?} mask {mask}: logits differ by {d} ({expected})"
            );
            let d = largest_difference(
                &net.probabilities(&images, &proprio).unwrap(),
                &probabilities,
            );
            assert!(
                d <= 1e-4,
                "{arch:?} {layout:?}: probabilities differ by {d}"
            );
        }
    }
}

#[test]
fn folding_follows_the_models_statistics_when_built() {
    let mut model = model_with_statistics(Arch::Paper, 32, false, 4);
    let (images, proprio) = inputs(2, 3, 32);
    let before = InferenceNet::new(&model).unwrap();
    let logits_before = before.logits(&images, &proprio).unwrap();
    // Statistics changed afterwards (as adapting to a stream does).
    tch::no_grad(|| {
        let mut vars = model.vs.variables();
        let _ = vars
            .get_mut("layer3.1.bn2.running_mean")
            .unwrap()
            .fill_(0.7);
    });
    let expected = tch::no_grad(|| model.net.forward_t(&images, &proprio, false));
    let after = InferenceNet::new(&model).unwrap();
    assert!(largest_difference(&after.logits(&images, &proprio).unwrap(), &expected) <= 1e-4);
    assert!(
        largest_difference(&before.logits(&images, &proprio).unwrap(), &logits_before) < 1e-7,
        "a copy keeps the statistics it was built with"
    );
    assert!(largest_difference(&logits_before, &expected) > 1e-4);
    model.info.epoch = 2; // the model stays usable
}

#[test]
fn a_traced_pass_gives_the_prediction_and_the_vanilla_gradient() {
    for mask in [false, true] {
        let model = model_with_statistics(Arch::Paper, 48, mask, 5);
        let size = 48usize;
        let pixels: Vec<u8> = (0..size * size * 3).map(|i| (i * 7 % 251) as u8).collect();
        let proprio: Vec<f32> = (0..51).map(|i| (f64::from(i) * 0.4).cos() as f32).collect();
        let drawn: Vec<u8> = (0..size * size)
            .map(|i| if i % 5 < 2 { 255 } else { 0 })
            .collect();
        let input = Input {
            pixels: &pixels,
            proprio: &proprio,
            mask: mask.then_some(drawn.as_slice()),
        };
        let expected_p = p_self(&model, input);
        for layout in LAYOUTS {
            let net = InferenceNet::with_layout(&model, layout).unwrap();
            assert!((net.p_self(input).unwrap() - expected_p).abs() <= 1e-4);
            let traced = net.p_self_traced(input).unwrap();
            assert!((traced.p_self - expected_p).abs() <= 1e-4, "{layout:?}");
            for class in [0, 1] {
                let target = if class == 1 {
                    Target::SelfClass
                } else {
                    Target::Environment
                };
                let ours =
                    saliency_traced(net.p_self_traced(input).unwrap(), target, None).unwrap();
                let theirs =
                    saliency_given(&model, input, Method::Vanilla, target, None, expected_p)
                        .unwrap();
                let top = theirs.gradient.iter().fold(0.0f32, |m, v| m.max(v.abs()));
                assert!(top > 0.0);
                let worst = ours
                    .gradient
                    .iter()
                    .zip(&theirs.gradient)
                    .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
                assert!(
                    worst <= 1e-4 * top,
                    "{layout:?} mask {mask} class {class}: gradients differ by {worst} (largest {top})"
                );
                assert_eq!(ours.explained_self, class == 1);
            }
            // Explaining the prediction, as live overlays do.
            let predicted = saliency_traced(traced, Target::Predicted, None).unwrap();
            assert_eq!(predicted.explained_self, expected_p >= 0.5);
            assert_eq!(predicted.size, 48);
        }
    }
}

#[test]
fn a_traced_pass_at_a_smaller_size_is_the_gradient_to_the_shrunk_image() {
    for mask in [false, true] {
        let model = model_with_statistics(Arch::Paper, 96, mask, 9);
        let net = InferenceNet::new(&model).unwrap();
        let planes = if mask { 4 } else { 3 };
        let (images, proprio) = inputs(1, planes, 96);
        // The image shrunk by 2×2 means, the network as trained, its
        // vanilla gradient to that image.
        let shrunk = images.avg_pool2d([2, 2], [2, 2], [0, 0], false, true, None::<i64>);
        for class in [0, 1] {
            let expected = values(&model.net.vanilla(&shrunk, &proprio, class));
            let traced = net.trace_at(&images, &proprio, 48).unwrap();
            assert_eq!(traced.size, 48);
            let expected_p = tch::no_grad(|| {
                model.probabilities(&shrunk, &proprio).double_value(&[0, 1]) as f32
            });
            assert!(
                (traced.p_self - expected_p).abs() <= 1e-4,
                "{}",
                traced.p_self
            );
            let gradient = values(&traced.gradient(class).unwrap());
            assert_eq!(gradient.len(), planes as usize * 48 * 48);
            let top = expected.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            assert!(top > 0.0);
            let worst = gradient
                .iter()
                .zip(&expected)
                .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
            assert!(
                worst <= 1e-4 * top,
                "mask {mask} class {class}: {worst} of {top}"
            );
        }
        // The model's own size is the full traced pass.
        let full = values(
            &net.trace_at(&images, &proprio, 96)
                .unwrap()
                .gradient(1)
                .unwrap(),
        );
        assert_eq!(
            full,
            values(&net.trace(&images, &proprio).unwrap().gradient(1).unwrap())
        );
    }
    let model = model_with_statistics(Arch::Paper, 64, false, 10);
    let net = InferenceNet::new(&model).unwrap();
    let (images, proprio) = inputs(1, 3, 64);
    for side in [16, 31, 65] {
        let text = net
            .trace_at(&images, &proprio, side)
            .unwrap_err()
            .to_string();
        assert!(text.contains(&format!("saliency size of {side}")), "{text}");
        assert!(text.contains("give 32 to 64"), "{text}");
    }
}

#[test]
fn the_gradient_can_be_taken_on_another_thread() {
    let model = model_with_statistics(Arch::Paper, 32, false, 6);
    let net = InferenceNet::new(&model).unwrap();
    let (images, proprio) = inputs(1, 3, 32);
    let expected = values(&model.net.vanilla(&images, &proprio, 1));
    let traced = net.trace(&images, &proprio).unwrap();
    let gradient = std::thread::spawn(move || values(&traced.gradient(1).unwrap()))
        .join()
        .unwrap();
    let top = expected.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    assert!(
        gradient
            .iter()
            .zip(&expected)
            .all(|(a, b)| (a - b).abs() <= 1e-4 * top)
    );
    assert_eq!(
        values(&net.vanilla(&images, &proprio, 1).unwrap()).len(),
        expected.len()
    );
}

#[test]
fn inputs_of_another_size_are_refused() {
    let model = model_with_statistics(Arch::Paper, 32, false, 7);
    let net = InferenceNet::new(&model).unwrap();
    let (images, proprio) = inputs(1, 3, 48);
    for err in [
        net.logits(&images, &proprio).unwrap_err(),
        net.trace(&images, &proprio).unwrap_err(),
    ] {
        let text = err.to_string();
        assert!(text.contains("trained on 32×32 images"), "{text}");
        assert!(text.contains("[1, 3, 48, 48]"), "{text}");
    }
    let (images, _) = inputs(1, 4, 32);
    let err = net.logits(&images, &proprio).unwrap_err().to_string();
    assert!(err.contains("3 planes"), "{err}");
    let (images, _) = inputs(1, 3, 32);
    let err = net
        .logits(&images, &inputs(2, 3, 32).1)
        .unwrap_err()
        .to_string();
    assert!(err.contains("51 proprioception values"), "{err}");

    // One sample: a 48×48 image for a 32×32 model, through the live path
    // and through saliency.
    let pixels = vec![128u8; 48 * 48 * 3];
    let values = vec![0.0f32; 51];
    let input = Input {
        pixels: &pixels,
        proprio: &values,
        mask: None,
    };
    for err in [
        net.p_self(input).unwrap_err(),
        net.p_self_traced(input).unwrap_err(),
        saliency(&model, input, Method::Vanilla, Target::Predicted, None).unwrap_err(),
        saliency_given(&model, input, Method::Guided, Target::Predicted, None, 0.5).unwrap_err(),
    ] {
        let text = err.to_string();
        assert!(
            text.contains("trained on 32×32 images and was given a 48×48 RGB image"),
            "{text}"
        );
    }
    // A model trained with the arms' mask, given none.
    let masked = model_with_statistics(Arch::Paper, 32, true, 8);
    let pixels = vec![128u8; 32 * 32 * 3];
    let input = Input {
        pixels: &pixels,
        proprio: &values,
        mask: None,
    };
    let err = InferenceNet::new(&masked)
        .unwrap()
        .p_self(input)
        .unwrap_err()
        .to_string();
    assert!(err.contains("--proprio-mask"), "{err}");
}
