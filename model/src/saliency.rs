//! Gradient saliency of the image input for the predicted class: vanilla
//! gradients (what FlashTorch's `Backprop.calculate_gradients` computes)
//! and guided backpropagation, reduced to one map per image (the largest
//! absolute gradient over the colour channels) and scaled to 0–1.

use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor};

use crate::checkpoint::Model;
use crate::data::{PROPRIO_LEN, normalise_images};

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

/// Saliency of one sample: `pixels` RGB HWC at the model's image size,
/// `proprio` the 51 raw values.
///
/// # Panics
/// When `pixels` or `proprio` have the wrong length.
#[must_use]
pub fn saliency(model: &Model, pixels: &[u8], proprio: &[f32], method: Method) -> Saliency {
    let p_self = p_self(model, pixels, proprio);
    saliency_given(model, pixels, proprio, method, p_self)
}

/// [`saliency`] when the prediction is already known (`p_self` from
/// [`p_self`] on the same inputs): one forward pass fewer, which live
/// inference, having just predicted, saves.
///
/// # Panics
/// When `pixels` or `proprio` have the wrong length.
#[must_use]
pub fn saliency_given(
    model: &Model,
    pixels: &[u8],
    proprio: &[f32],
    method: Method,
    p_self: f32,
) -> Saliency {
    let size = model.info.image_size;
    let (images, proprio) = inputs(model, pixels, proprio);
    let class = i64::from(p_self >= 0.5);
    let grad = match method {
        Method::Vanilla => model.net.vanilla(&images, &proprio, class),
        Method::Guided => model.net.guided(&images, &proprio, class),
    };
    let map = grad
        .abs()
        .amax([1], false)
        .get(0)
        .to_device(Device::Cpu)
        .to_kind(Kind::Float);
    let mut map: Vec<f32> = Vec::try_from(map.flatten(0, -1)).unwrap_or_default();
    scale(&mut map);
    Saliency { map, size, p_self }
}

/// The network's probability of self for one sample (`pixels` RGB HWC at
/// the model's size, `proprio` the 51 raw values), without gradients.
///
/// # Panics
/// When `pixels` or `proprio` have the wrong length.
#[must_use]
pub fn p_self(model: &Model, pixels: &[u8], proprio: &[f32]) -> f32 {
    let (images, proprio) = inputs(model, pixels, proprio);
    model.probabilities(&images, &proprio).double_value(&[0, 1]) as f32
}

fn inputs(model: &Model, pixels: &[u8], proprio: &[f32]) -> (Tensor, Tensor) {
    let size = model.info.image_size as usize;
    assert_eq!(pixels.len(), size * size * 3, "image of the model's size");
    assert_eq!(proprio.len(), PROPRIO_LEN, "51 proprioception values");
    let device = model.vs.device();
    let images = Tensor::from_slice(&normalise_images(pixels, 1, size, &[]))
        .view([1, 3, size as i64, size as i64])
        .to_device(device);
    let mut values = proprio.to_vec();
    model.normaliser().apply(&mut values);
    let proprio = Tensor::from_slice(&values)
        .view([1, PROPRIO_LEN as i64])
        .to_device(device);
    (images, proprio)
}

/// Scales to 0–1 by the 99th percentile (a few extreme gradients would
/// otherwise make the rest invisible).
fn scale(map: &mut [f32]) {
    let mut sorted: Vec<f32> = map.iter().copied().filter(|v| v.is_finite()).collect();
    if sorted.is_empty() {
        return;
    }
    sorted.sort_by(f32::total_cmp);
    let top = sorted[(sorted.len() - 1) * 99 / 100].max(1e-12);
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
