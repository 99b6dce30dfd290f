//! Gradient saliency of the image input for the predicted class: vanilla
//! gradients (what FlashTorch's `Backprop.calculate_gradients` computes)
//! and guided backpropagation, reduced to one map per image (the largest
//! absolute gradient over the colour channels) and scaled to 0–1.

use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor};

use crate::checkpoint::Model;
use crate::data::{PROPRIO_LEN, image_tensor, normalise_images, normalise_masks};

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

/// One sample as the network takes it.
#[derive(Debug, Clone, Copy)]
pub struct Input<'a> {
    /// RGB HWC at the model's image size.
    pub pixels: &'a [u8],
    /// The 51 raw proprioception values.
    pub proprio: &'a [f32],
    /// The arms where the proprioception puts them (`size²` bytes, 0–255),
    /// for a model trained with `--proprio-mask`; ignored otherwise.
    pub mask: Option<&'a [u8]>,
}

/// Saliency of one sample.
///
/// # Panics
/// When the input has the wrong lengths, or the model takes a mask and
/// none is given.
#[must_use]
pub fn saliency(model: &Model, input: Input<'_>, method: Method) -> Saliency {
    let p_self = p_self(model, input);
    saliency_given(model, input, method, p_self)
}

/// [`saliency`] when the prediction is already known (`p_self` from
/// [`p_self`] on the same inputs): one forward pass fewer, which live
/// inference, having just predicted, saves.
///
/// # Panics
/// As [`saliency`].
#[must_use]
pub fn saliency_given(model: &Model, input: Input<'_>, method: Method, p_self: f32) -> Saliency {
    let size = model.info.image_size;
    let (images, proprio) = inputs(model, input);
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

/// The network's probability of self for one sample, without gradients.
///
/// # Panics
/// As [`saliency`].
#[must_use]
pub fn p_self(model: &Model, input: Input<'_>) -> f32 {
    let (images, proprio) = inputs(model, input);
    model.probabilities(&images, &proprio).double_value(&[0, 1]) as f32
}

fn inputs(model: &Model, input: Input<'_>) -> (Tensor, Tensor) {
    let Input {
        pixels,
        proprio,
        mask,
    } = input;
    let size = model.info.image_size as usize;
    assert_eq!(pixels.len(), size * size * 3, "image of the model's size");
    assert_eq!(proprio.len(), PROPRIO_LEN, "51 proprioception values");
    let device = model.vs.device();
    let mask = model.info.train.proprio_mask.then(|| {
        let mask = mask.expect("a model trained with --proprio-mask takes the mask");
        assert_eq!(mask.len(), size * size, "mask of the model's size");
        normalise_masks(mask, 1, size, &[])
    });
    let images = image_tensor(
        &normalise_images(pixels, 1, size, &[]),
        mask.as_deref(),
        1,
        size,
    )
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
