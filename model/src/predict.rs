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

use tch::{Device, Tensor};

use selfsense_labeler::input::{Prepared, Preparer};
use selfsense_labeler::proprio::PROPRIO_LEN;

use crate::checkpoint::Model;
use crate::config::CheckpointInfo;
use crate::data::{image_tensor, normalise_images, normalise_masks};
use crate::error::{Error, Result};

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
    match input_tensors(&model.info, model.vs.device(), input) {
        Ok(tensors) => tensors,
        Err(e) => panic!("{e}"),
    }
}

/// Checks that `input` is what the model `info` describes was trained on:
/// an image of its size, 51 proprioception values, and the arms' mask of
/// its size for a model trained with `--proprio-mask`.
///
/// # Errors
/// [`Error::InvalidArgument`], saying what was given and what the model takes.
pub fn check_input(info: &CheckpointInfo, input: Input<'_>) -> Result<()> {
    let size = info.image_size as usize;
    let pixels = input.pixels.len();
    if pixels != size * size * 3 {
        let side = ((pixels / 3) as f64).sqrt().round() as usize;
        let given = if side * side * 3 == pixels {
            format!("{side}×{side} RGB")
        } else {
            format!("{pixels} bytes of")
        };
        return Err(Error::InvalidArgument(format!(
            "the model was trained on {size}×{size} images and was given a {given} image; prepare inputs with the model's preparer (its image size), or use a model trained at this size"
        )));
    }
    if input.proprio.len() != PROPRIO_LEN {
        return Err(Error::InvalidArgument(format!(
            "the model takes {PROPRIO_LEN} proprioception values and was given {}",
            input.proprio.len()
        )));
    }
    if info.train.proprio_mask {
        match input.mask {
            None => {
                return Err(Error::InvalidArgument(
                    "the model was trained with --proprio-mask and takes the arms' mask, and none was given; prepare inputs with the model's preparer".to_owned(),
                ));
            }
            Some(mask) if mask.len() != size * size => {
                return Err(Error::InvalidArgument(format!(
                    "the model was trained on {size}×{size} masks and was given {} bytes of mask",
                    mask.len()
                )));
            }
            Some(_) => {}
        }
    }
    Ok(())
}

/// The image (with its mask plane, for a model that takes one) and the
/// normalised proprioception of one sample for the model `info`
/// describes, on `device`.
///
/// # Errors
/// The input does not fit the model ([`check_input`]).
pub(crate) fn input_tensors(
    info: &CheckpointInfo,
    device: Device,
    input: Input<'_>,
) -> Result<(Tensor, Tensor)> {
    check_input(info, input)?;
    let Input {
        pixels,
        proprio,
        mask,
    } = input;
    let size = info.image_size as usize;
    let mask = match (info.train.proprio_mask, mask) {
        (true, Some(mask)) => Some(normalise_masks(mask, 1, size, &[])),
        _ => None,
    };
    let images = image_tensor(
        &normalise_images(pixels, 1, size, &[]),
        mask.as_deref(),
        1,
        size,
    )
    .to_device(device);
    let normaliser = crate::checkpoint::normaliser_for(info);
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
    Ok((images, proprio))
}
