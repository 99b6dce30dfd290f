//! Measurements for `selfsense bench model`: the same steps the PyTorch
//! baseline (`assets/bench/pytorch_model.py`) times, on random inputs
//! (compute only), and training fed by the real [`Loader`] from a dataset.

use std::sync::Arc;
use std::time::{Duration, Instant};

use tch::nn::OptimizerConfig as _;
use tch::{Device, Kind, Tensor, nn};

use selfsense_body::rng::Rng;
use selfsense_labeler::dataset::DatasetReader;

use crate::checkpoint::Model;
use crate::config::{Arch, CheckpointInfo, TrainConfig};
use crate::data::{Loader, Normaliser, PROPRIO_LEN};
use crate::error::Result;
use crate::inference::{InferenceNet, Layout};

/// What one configuration reached.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Figures {
    /// Median batch-1 inference latency, milliseconds.
    pub latency_p50_ms: f64,
    /// Batch-64 inference, samples per second.
    pub inference_samples_per_sec: f64,
    /// Batch-64 training steps (forward, loss, backward, Adam), samples per second.
    pub train_samples_per_sec: f64,
}

fn model(arch: Arch, size: u32) -> Model {
    let info = CheckpointInfo {
        format: crate::config::CHECKPOINT_FORMAT,
        arch,
        image_size: size,
        proprio_mean: vec![0.0; PROPRIO_LEN],
        proprio_std: vec![1.0; PROPRIO_LEN],
        train: TrainConfig::default(),
        epoch: 0,
        validation_accuracy: 0.0,
        test_scene: String::new(),
    };
    Model::new(info, Device::Cpu, 0)
}

/// Which network a latency measurement runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Network {
    /// [`crate::net::SelfNet`] as trained (batch norms apart).
    Plain,
    /// [`InferenceNet`] in a layout: batch norms folded into the convolutions.
    Folded(Layout),
}

/// Median batch-1 inference latency (milliseconds) of `network` at `size`,
/// on random inputs, for about `budget` (at least 5 passes after one to warm up).
///
/// # Errors
/// libtorch fails.
pub fn latency_p50_ms(arch: Arch, size: u32, network: Network, budget: Duration) -> Result<f64> {
    let m = model(arch, size);
    let s = i64::from(size);
    let x1 = Tensor::randn([1, 3, s, s], (Kind::Float, Device::Cpu));
    let p1 = Tensor::randn([1, PROPRIO_LEN as i64], (Kind::Float, Device::Cpu));
    let folded = match network {
        Network::Plain => None,
        Network::Folded(layout) => Some(InferenceNet::with_layout(&m, layout)?),
    };
    let pass = || -> Result<()> {
        let _ = match &folded {
            None => tch::no_grad(|| m.net.forward_t(&x1, &p1, false)),
            Some(net) => net.logits(&x1, &p1)?,
        };
        Ok(())
    };
    pass()?;
    let mut lat = Vec::new();
    let start = Instant::now();
    while start.elapsed() < budget || lat.len() < 5 {
        let t = Instant::now();
        pass()?;
        lat.push(t.elapsed().as_secs_f64());
    }
    Ok(1000.0 * selfsense_body::stats::percentile(&lat, 0.5).unwrap_or(f64::NAN))
}

/// Multiply-adds of one ResNet18 forward at 224² (torchvision's count,
/// 1.82 billion): the backbone the network spends nearly all its time in.
pub const RESNET18_GMACS_224: f64 = 1.82;

/// Billions of floating-point operations of one forward at `size`²: two a
/// multiply-add, the convolutions' count scaling with the image's area (the
/// heads' are negligible).
#[must_use]
pub fn forward_gflop(size: u32) -> f64 {
    2.0 * RESNET18_GMACS_224 * (f64::from(size) / 224.0).powi(2)
}

/// libtorch's fp32 matrix-product rate on the CPU at the current thread
/// count, in GFLOP/s: the fastest of square products of side 1024 for
/// about `budget` (at least 5 after one to warm up) — the peak a
/// convolution lowered to such products can reach.
#[must_use]
pub fn gemm_gflops(budget: Duration) -> f64 {
    const SIDE: i64 = 1024;
    let a = Tensor::randn([SIDE, SIDE], (Kind::Float, Device::Cpu));
    let b = Tensor::randn([SIDE, SIDE], (Kind::Float, Device::Cpu));
    let _ = a.matmul(&b);
    let flop = 2.0 * (SIDE as f64).powi(3);
    let mut best = f64::INFINITY;
    let (mut n, start) = (0, Instant::now());
    while start.elapsed() < budget || n < 5 {
        let t = Instant::now();
        let _ = a.matmul(&b);
        best = best.min(t.elapsed().as_secs_f64());
        n += 1;
    }
    flop / best / 1e9
}

fn repeat(budget: Duration, mut step: impl FnMut()) -> (usize, Duration) {
    step(); // warm-up
    let start = Instant::now();
    let mut n = 0;
    while start.elapsed() < budget || n < 2 {
        step();
        n += 1;
    }
    (n, start.elapsed())
}

/// Times batch-1 latency, batch-64 inference and batch-64 training on the
/// CPU with the current thread setting, each for about `budget`.
///
/// # Errors
/// libtorch fails.
pub fn compute(arch: Arch, size: u32, budget: Duration) -> Result<Figures> {
    let m = model(arch, size);
    let s = i64::from(size);
    let x1 = Tensor::randn([1, 3, s, s], (Kind::Float, Device::Cpu));
    let p1 = Tensor::randn([1, PROPRIO_LEN as i64], (Kind::Float, Device::Cpu));
    let x64 = Tensor::randn([64, 3, s, s], (Kind::Float, Device::Cpu));
    let p64 = Tensor::randn([64, PROPRIO_LEN as i64], (Kind::Float, Device::Cpu));
    let y64 = Tensor::randint(2, [64], (Kind::Int64, Device::Cpu));
    let mut lat = Vec::new();
    tch::no_grad(|| {
        let _ = m.net.forward_t(&x1, &p1, false);
        let start = Instant::now();
        while start.elapsed() < budget || lat.len() < 5 {
            let t = Instant::now();
            let _ = m.net.forward_t(&x1, &p1, false);
            lat.push(t.elapsed().as_secs_f64());
        }
    });
    let (n, took) = tch::no_grad(|| {
        repeat(budget, || {
            let _ = m.net.forward_t(&x64, &p64, false);
        })
    });
    let inference = 64.0 * n as f64 / took.as_secs_f64();
    let mut opt = nn::Adam::default().build(&m.vs, 1e-3)?;
    let (n, took) = repeat(budget, || {
        let loss = m
            .net
            .forward_t(&x64, &p64, true)
            .cross_entropy_for_logits(&y64);
        opt.backward_step(&loss);
    });
    Ok(Figures {
        latency_p50_ms: 1000.0 * selfsense_body::stats::percentile(&lat, 0.5).unwrap_or(f64::NAN),
        inference_samples_per_sec: inference,
        train_samples_per_sec: 64.0 * n as f64 / took.as_secs_f64(),
    })
}

/// Training samples per second when batches of 64 come from `dataset`
/// through the prefetching [`Loader`] (with flips), for about `budget`.
///
/// # Errors
/// The dataset cannot be read or has no items.
pub fn train_from_dataset(arch: Arch, dataset: &std::path::Path, budget: Duration) -> Result<f64> {
    let reader = Arc::new(DatasetReader::open(dataset)?);
    let items: Vec<usize> = (0..reader.manifest().items.len()).collect();
    let normaliser = Arc::new(Normaliser::fit(&reader, &items)?);
    let m = model(arch, reader.manifest().size);
    let mut opt = nn::Adam::default().build(&m.vs, 1e-3)?;
    let mut epoch = 0u64;
    let mut seen = 0usize;
    let mut start: Option<Instant> = None;
    loop {
        epoch += 1;
        let loader = Loader::start(
            Arc::clone(&reader),
            items.clone(),
            64,
            Arc::clone(&normaliser),
            Some(Rng::new(1, epoch)),
            &crate::data::AugmentSettings {
                flip: true,
                ..crate::data::AugmentSettings::default()
            },
        )?;
        for batch in loader {
            let batch = batch?;
            if batch.items.len() < 64 {
                continue;
            }
            let (x, p, y) = batch.to(Device::Cpu);
            let loss = m.net.forward_t(&x, &p, true).cross_entropy_for_logits(&y);
            opt.backward_step(&loss);
            // The first step warms up (as in `compute`).
            match start {
                None => start = Some(Instant::now()),
                Some(t) => {
                    seen += 64;
                    if t.elapsed() >= budget && seen >= 128 {
                        return Ok(seen as f64 / t.elapsed().as_secs_f64());
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_forward_costs_what_resnet18_costs_and_scales_with_the_area() {
        assert!((forward_gflop(224) - 3.64).abs() < 1e-9);
        assert!((forward_gflop(112) - 3.64 / 4.0).abs() < 1e-9);
    }

    #[test]
    fn the_matrix_product_rate_is_a_rate() {
        let rate = gemm_gflops(Duration::from_millis(50));
        assert!(rate.is_finite() && rate > 0.1, "{rate}");
    }
}
