//! # selfsense-model
//!
//! The paper's vision + proprioception network, in tch (libtorch). So far
//! this crate picks the compute device; the network, training, evaluation
//! and saliency arrive with issue 7.
//!
//! ```
//! let device = selfsense_model::default_device();
//! assert!(matches!(device, tch::Device::Cpu | tch::Device::Cuda(_)));
//! ```

use selfsense_labeler as _;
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
