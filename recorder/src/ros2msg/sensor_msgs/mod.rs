//! `sensor_msgs` package: camera images, calibration and joint states.

mod camera_info;
mod compressed_image;
pub mod frame;
mod image;
mod joint_state;

pub use camera_info::{CameraInfo, RegionOfInterest};
pub use compressed_image::CompressedImage;
pub use frame::{FrameError, ImageMessage, PixelRows, RgbFrame, decode_rgb};
pub use image::{EncodedImage, Image, PixelEncoding};
pub use joint_state::JointState;
