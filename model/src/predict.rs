//! One sample to one prediction, the one way live inference does it
//! (`infer`, `review` and `bench infer`, through app-torch's engine, and
//! adapting the batch norm to a stream):
//!
//! * [`preparer`] gives what makes the network's input from a sample
//!   ([`Preparer::prepare`]): its image (a raw image in any encoding the
//!   recorder decodes, or a JPEG/PNG compressed one, decoded once by the
//!   recorder's `ros2msg::sensor_msgs::frame`) resized to the model's size
//!   by area averaging (as the dataset builder resizes), its joint state's 51
//!   proprioception values and, for a model trained with `--proprio-mask`,
//!   the arms' mask drawn where the joint state puts them through the
//!   frame's camera model (torch-free, so the labeller's; the model does
//!   not depend on the recorder's message types);
//! * [`p_self`] runs the network on one [`Input`] (a [`Prepared`] sample
//!   converts into one), without gradients.
//!
//! Saliency ([`crate::saliency`]) turns the same input into the same tensors.

use tch::Tensor;

use selfsense_labeler::input::{Prepared, Preparer};
use selfsense_labeler::proprio::PROPRIO_LEN;

use crate::checkpoint::Model;
use crate::data::{image_tensor, normalise_images, normalise_masks};

/// One sample as the network takes it.
#[derive(Debug, Clone, Copy)]
pub struct Input<'a> {
    /// RGB HWC at the model's image size.
    pub pixels: &'a [u8],
    /// The 51 raw proprioception values
    /// ([`selfsense_labeler::proprio::Proprio`]'s layout).
    pub proprio: &'a [f32],
    /// The arms where the proprioception puts them (`size²` bytes, 0–255),
    /// for a model trained with `--proprio-mask`; ignored otherwise.
    pub mask: Option<&'a [u8]>,
}

impl<'a> From<&'a Prepared> for Input<'a> {
    fn from(prepared: &'a Prepared) -> Self {
        Self {
            pixels: &prepared.pixels,
            proprio: prepared.proprio.values(),
            mask: prepared.mask.as_deref(),
        }
    }
}

/// What prepares samples for `model`: its image size, and the arms' mask
/// when it was trained with `--proprio-mask`.
#[must_use]
pub fn preparer(model: &Model) -> Preparer {
    Preparer::new(model.info.image_size, model.info.train.proprio_mask)
}

/// The network's probability of self for one sample, without gradients.
///
/// # Panics
/// When the input has the wrong lengths, or the model takes a mask and
/// none is given.
#[must_use]
pub fn p_self(model: &Model, input: Input<'_>) -> f32 {
    let (images, proprio) = tensors(model, input);
    model.probabilities(&images, &proprio).double_value(&[0, 1]) as f32
}

/// The image (with its mask plane, for a model that takes one) and the
/// normalised proprioception of one sample, on the model's device.
///
/// # Panics
/// As [`p_self`].
pub(crate) fn tensors(model: &Model, input: Input<'_>) -> (Tensor, Tensor) {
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
    let normaliser = model.normaliser();
    let images = if normaliser.sees_image() {
        images
    } else {
        images.zeros_like()
    };
    let mut values = proprio.to_vec();
    normaliser.apply(&mut values);
    let proprio = Tensor::from_slice(&values)
        .view([1, PROPRIO_LEN as i64])
        .to_device(device);
    (images, proprio)
}
