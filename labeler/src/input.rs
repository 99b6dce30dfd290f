//! The network's input from one sample, torch-free: its image (any
//! encoding or compression, as the recorder's `ros2msg::sensor_msgs::frame`
//! decodes it) resized to the network's size by area averaging (as the
//! dataset builder resizes),
//! its joint state's 51 proprioception values ([`Proprio`]) and, for a
//! network trained with the arms' mask, the mask drawn where the joint
//! state puts the arms through the frame's camera model (as
//! `selfsense dataset --masks` draws it). The model crate makes a
//! [`Preparer`] for a checkpoint (`selfsense_model::predict::preparer`)
//! and predicts from what it prepares; live inference (`infer`, `review`,
//! `bench infer`) prepares every frame through it.

use std::sync::Arc;

use selfsense_recorder::ros2msg::sensor_msgs::PixelRows;
use selfsense_recorder::ros2msg::{CameraInfo, JointState};

use crate::auto::ArmMasks;
use crate::error::{Error, Result};
use crate::proprio::{MissingJoint, Proprio};
use crate::resize::area_resize_rgb;

/// One sample prepared for a network.
#[derive(Debug, Clone, PartialEq)]
pub struct Prepared {
    /// RGB HWC, `size × size`.
    pub pixels: Vec<u8>,
    /// The proprioception.
    pub proprio: Proprio,
    /// The arms' mask (`size²` bytes, 0–255), for a network that takes one.
    pub mask: Option<Vec<u8>>,
}

/// Prepares samples for one network, keeping the arms' renderer for the
/// camera model it was made for (made again when the camera changes).
pub struct Preparer {
    size: u32,
    /// Whether the network takes the arms' mask.
    takes_masks: bool,
    /// The arms' renderer, with the camera model it was made for.
    renderer: Option<(Arc<CameraInfo>, ArmMasks)>,
    /// The robot and camera mount the arms are drawn with (the built-in
    /// Baxter and ZED when `None`).
    setup: Option<Arc<selfsense_body::Setup>>,
}

impl Preparer {
    /// For a network taking `size × size` images, and the arms' mask when
    /// `takes_masks`.
    #[must_use]
    pub fn new(size: u32, takes_masks: bool) -> Self {
        Self {
            size,
            takes_masks,
            renderer: None,
            setup: None,
        }
    }

    /// Draws the arms' mask with `setup`'s robot and camera mount instead
    /// of the built-in ones.
    #[must_use]
    pub fn with_setup(mut self, setup: Arc<selfsense_body::Setup>) -> Self {
        self.setup = Some(setup);
        self.renderer = None;
        self
    }

    /// Whether the network takes the arms' mask, so a sample needs its
    /// camera model.
    #[must_use]
    pub fn takes_masks(&self) -> bool {
        self.takes_masks
    }

    /// The network's input from a sample's decoded image
    /// ([`ImageMessage::rows`](selfsense_recorder::ros2msg::sensor_msgs::ImageMessage::rows)),
    /// joint state and (for a network that takes the arms' mask) camera
    /// model; `index` names the frame in errors.
    ///
    /// # Errors
    /// The network's size is 0, the joint state lacks one of Baxter's 17
    /// joints, the network takes masks and no camera model came with the
    /// frame, or the camera model or robot description cannot be used.
    pub fn prepare(
        &mut self,
        index: u64,
        image: &PixelRows<'_>,
        joints: &JointState,
        camera: Option<&Arc<CameraInfo>>,
    ) -> Result<Prepared> {
        let proprio = Proprio::from_joint_state(joints).map_err(|MissingJoint(name)| {
            Error::InvalidArgument(format!(
                "frame {index}: its joint state lacks {name:?}: Baxter's 17 joints are needed, in any order"
            ))
        })?;
        let pixels = area_resize_rgb(image, self.size).map_err(|e| {
            Error::InvalidArgument(format!("frame {index}: its image cannot be used ({e})"))
        })?;
        let mask = if self.takes_masks {
            let camera = camera.ok_or_else(|| {
                Error::InvalidArgument(format!(
                    "no camera info came with frame {index} (the image's camera_info topic): a model trained with --proprio-mask draws the arms where the joint states put them through the camera model; publish or record that topic too"
                ))
            })?;
            let renderer = match &mut self.renderer {
                Some((made_for, renderer)) if made_for == camera => renderer,
                slot => {
                    let renderer = match &self.setup {
                        Some(setup) => ArmMasks::with_setup(camera, self.size, setup)?,
                        None => ArmMasks::new(camera, self.size)?,
                    };
                    &mut slot.insert((Arc::clone(camera), renderer)).1
                }
            };
            Some(renderer.mask(&proprio.positions())?)
        } else {
            None
        };
        Ok(Prepared {
            pixels,
            proprio,
            mask,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use selfsense_recorder::ros2msg::{Header, Image};
    use selfsense_recorder::topics::BAXTER_JOINT_NAMES;

    fn frame() -> (Image, JointState, Arc<CameraInfo>) {
        let image = Image {
            header: Header::new(1, ""),
            height: 2,
            width: 2,
            encoding: "rgb8".into(),
            step: 6,
            data: vec![200; 12],
            ..Image::default()
        };
        let joints = JointState {
            name: BAXTER_JOINT_NAMES.iter().map(|s| (*s).to_owned()).collect(),
            position: vec![0.0; 17],
            ..JointState::default()
        };
        let camera = CameraInfo {
            width: 64,
            height: 36,
            k: [50.0, 0.0, 32.0, 0.0, 50.0, 18.0, 0.0, 0.0, 1.0],
            ..CameraInfo::default()
        };
        (image, joints, Arc::new(camera))
    }

    #[test]
    fn a_sample_is_resized_with_its_proprioception_and_mask_when_asked() {
        let (image, joints, camera) = frame();
        let image = PixelRows::of_image(&image).unwrap();
        let plain = Preparer::new(4, false)
            .prepare(0, &image, &joints, None)
            .unwrap();
        assert_eq!(plain.pixels, vec![200; 4 * 4 * 3]);
        assert_eq!(plain.mask, None);
        assert_eq!(plain.proprio, Proprio::from_joint_state(&joints).unwrap());

        let mut with_masks = Preparer::new(4, true);
        assert!(with_masks.takes_masks());
        let err = with_masks
            .prepare(3, &image, &joints, None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("no camera info came with frame 3"), "{err}");
        let masked = with_masks
            .prepare(4, &image, &joints, Some(&camera))
            .unwrap();
        assert_eq!(masked.mask.map(|m| m.len()), Some(16));

        let mut short = joints;
        short.name.pop();
        let err = Preparer::new(4, false)
            .prepare(5, &image, &short, None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("frame 5") && err.contains("torso_t0"), "{err}");
    }
}
