//! Gradient saliency of the image input for the predicted class: vanilla
//! gradients (what FlashTorch's `Backprop.calculate_gradients` computes)
//! and guided backpropagation, reduced to one map per image (the largest
//! absolute gradient over the colour channels) and scaled to 0–1.

use serde::{Deserialize, Serialize};
use tch::{Device, Kind};

use crate::checkpoint::Model;
use crate::predict::Input;

/// Which gradients.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Plain input gradients.
    #[default]
    Vanilla,
    /// Guided backpropagation.
    Guided,
}

/// One image's saliency.
#[derive(Debug, Clone, PartialEq)]
pub struct Saliency {
    /// `size × size`, row-major, 0–1.
    pub map: Vec<f32>,
    /// Side.
    pub size: u32,
    /// The network's probability of self.
    pub p_self: f32,
}

/// Saliency of one sample.
///
/// # Panics
/// When the input has the wrong lengths, or the model takes a mask and
/// none is given.
#[must_use]
pub fn saliency(model: &Model, input: Input<'_>, method: Method) -> Saliency {
    let p_self = crate::predict::p_self(model, input);
    saliency_given(model, input, method, p_self)
}

/// [`saliency`] when the prediction is already known (`p_self` from
/// [`crate::predict::p_self`] on the same inputs): one forward pass fewer, which live
/// inference, having just predicted, saves.
///
/// # Panics
/// As [`saliency`].
#[must_use]
pub fn saliency_given(model: &Model, input: Input<'_>, method: Method, p_self: f32) -> Saliency {
    let size = model.info.image_size;
    let (images, proprio) = crate::predict::tensors(model, input);
    let class = i64::from(p_self >= 0.5);
    let grad = match method {
        Method::Vanilla => model.net.vanilla(&images, &proprio, class),
        Method::Guided => model.net.guided(&images, &proprio, class),
    };
    // Over the colour planes: the mask plane is what the network felt, not saw.
    let map = grad
        .narrow(1, 0, 3)
        .abs()
        .amax([1], false)
        .get(0)
        .to_device(Device::Cpu)
        .to_kind(Kind::Float);
    let mut map: Vec<f32> = Vec::try_from(map.flatten(0, -1)).unwrap_or_default();
    scale(&mut map);
    Saliency { map, size, p_self }
}

/// Scales to 0–1 by the 99th percentile (a few extreme gradients would
/// otherwise make the rest invisible).
fn scale(map: &mut [f32]) {
    let finite: Vec<f32> = map.iter().copied().filter(|v| v.is_finite()).collect();
    let Some(top) = selfsense_body::stats::percentile(&finite, 0.99) else {
        return;
    };
    let top = top.max(1e-12);
    for v in map.iter_mut() {
        *v = if v.is_finite() {
            (*v / top).clamp(0.0, 1.0)
        } else {
            0.0
        };
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn scaling_clips_the_top_percent() {
        let mut map: Vec<f32> = (0..200).map(|i| i as f32).collect();
        map[199] = 1e6;
        super::scale(&mut map);
        assert!((map[100] - 100.0 / 197.0).abs() < 1e-3);
        assert!((map[199] - 1.0).abs() < f32::EPSILON);
    }
}
