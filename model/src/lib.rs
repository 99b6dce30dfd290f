//! # selfsense-model
//!
//! The paper's vision + proprioception network in tch (libtorch), and what
//! its experiments do with it:
//!
//! * [`net::SelfNet`] — ResNet18 (torchvision's parameter names) on the
//!   image, proprioception beside it, two classes; [`config::Arch`] picks the
//!   paper's layout or the authors' published code's;
//! * [`checkpoint::Model`] — the network with its variable store and its
//!   [`config::CheckpointInfo`] (architecture, image size, the training
//!   split's proprioception statistics), saved as safetensors + JSON;
//! * [`data`] — dataset items to normalised tensors, with a prefetching
//!   [`data::Loader`];
//! * [`predict`] — one sample (image, joint state, camera model) to the
//!   network's input ([`predict::preparer`]) and its prediction
//!   ([`predict::p_self`]);
//! * [`inference::InferenceNet`] — the network as live inference runs it:
//!   batch norms folded into the convolutions, weights laid out for
//!   oneDNN, and traced passes whose saliency costs only the backward pass;
//! * [`train::train`], [`eval::evaluate`], [`saliency::saliency`],
//!   [`mi::mutual_information`], and [`plot`] for their figures.
//!
//! ```
//! use selfsense_model::checkpoint::Model;
//! use selfsense_model::config::{Arch, CheckpointInfo, TrainConfig};
//!
//! let info = CheckpointInfo {
//!     format: 1,
//!     arch: Arch::Paper,
//!     image_size: 32,
//!     proprio_mean: vec![0.0; 51],
//!     proprio_std: vec![1.0; 51],
//!     train: TrainConfig::default(),
//!     epoch: 0,
//!     validation_accuracy: 0.0,
//!     test_scene: "in_lab".to_owned(),
//! };
//! let model = Model::new(info, tch::Device::Cpu, 7);
//! let images = tch::Tensor::zeros([2, 3, 32, 32], (tch::Kind::Float, tch::Device::Cpu));
//! let proprio = tch::Tensor::zeros([2, 51], (tch::Kind::Float, tch::Device::Cpu));
//! assert_eq!(model.probabilities(&images, &proprio).size(), [2, 2]);
//! ```

pub mod bench;
pub mod checkpoint;
pub mod config;
pub mod data;
pub mod error;
pub mod eval;
pub mod experiment;
pub mod figures;
pub mod inference;
pub mod memory;
pub mod mi;
pub mod net;
pub mod plot;
pub mod predict;
pub mod saliency;
pub mod train;

pub use error::{Error, Result};

use torch_sys as _;

/// The device training and inference use: the first CUDA GPU when libtorch
/// sees one, otherwise the CPU.
#[must_use]
pub fn default_device() -> tch::Device {
    tch::Device::cuda_if_available()
}

/// The libtorch release tch 0.26 is built against (its build checks it).
pub const LIBTORCH_VERSION: &str = "2.13.0";

/// One line about the libtorch runtime: version and devices.
#[must_use]
pub fn runtime_summary() -> String {
    let cuda = if tch::Cuda::is_available() {
        format!("{} CUDA device(s)", tch::Cuda::device_count())
    } else {
        "no CUDA device".to_owned()
    };
    format!(
        "libtorch {LIBTORCH_VERSION} ({cuda}, {} CPU threads)",
        tch::get_num_threads()
    )
}

/// The compute device type, re-exported so callers need not depend on tch.
pub use tch::Device;

/// Sets libtorch's intra-op threads (0 leaves libtorch's default). The
/// count is kept per thread once a thread has used libtorch: threads that
/// already ran an operation (or called [`threads_here`]) keep theirs, so a
/// worker thread can run with fewer than the main one.
pub fn set_threads(threads: usize) {
    if threads > 0 {
        tch::set_num_threads(i32::try_from(threads).unwrap_or(i32::MAX));
    }
    let _ = threads_here();
}

/// libtorch's intra-op thread count for the calling thread (fixing it for
/// this thread if it had not used libtorch yet).
#[must_use]
pub fn threads_here() -> usize {
    usize::try_from(tch::get_num_threads()).unwrap_or(1)
}

/// One line about where training runs.
#[must_use]
pub fn runtime_summary_for(device: Device) -> String {
    let place = match device {
        Device::Cuda(i) => format!("CUDA device {i}"),
        _ => format!("the CPU, {} threads", tch::get_num_threads()),
    };
    format!("{place} (libtorch {LIBTORCH_VERSION})")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn libtorch_computes() {
        let t = tch::Tensor::from_slice(&[1.0f32, 2.0, 3.0]).to_device(default_device());
        let sum = t.sum(tch::Kind::Float).double_value(&[]);
        assert!((sum - 6.0).abs() < 1e-6);
    }

    #[test]
    fn summary_names_libtorch() {
        assert!(runtime_summary().starts_with("libtorch 2.13"));
    }
}
