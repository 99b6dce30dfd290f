//! The simulated ZED in ROS terms: each eye's frame and topics, and the
//! `sensor_msgs/CameraInfo` it publishes. The camera model itself is the
//! body's ([`selfsense_body::camera`]).

pub use selfsense_body::camera::{CameraModel, Eye};

use crate::ros2msg::{CameraInfo, Header, RegionOfInterest};
use crate::topics;

/// The eye's optical frame id.
#[must_use]
pub fn frame_id(eye: Eye) -> &'static str {
    match eye {
        Eye::Left => topics::LEFT_OPTICAL_FRAME,
        Eye::Right => topics::RIGHT_OPTICAL_FRAME,
    }
}

/// The eye's image topic.
#[must_use]
pub fn image_topic(eye: Eye) -> &'static str {
    match eye {
        Eye::Left => topics::LEFT_IMAGE,
        Eye::Right => topics::RIGHT_IMAGE,
    }
}

/// The eye's camera-info topic.
#[must_use]
pub fn camera_info_topic(eye: Eye) -> &'static str {
    match eye {
        Eye::Left => topics::LEFT_CAMERA_INFO,
        Eye::Right => topics::RIGHT_CAMERA_INFO,
    }
}

/// Calibration of one eye, as the ZED wrapper publishes it (rectified: no distortion).
#[must_use]
pub fn camera_info(camera: &CameraModel, eye: Eye, stamp_nanos: u64) -> CameraInfo {
    let tx = match eye {
        Eye::Left => 0.0,
        Eye::Right => -camera.fx * camera.baseline_m,
    };
    CameraInfo {
        header: Header::new(stamp_nanos, frame_id(eye)),
        height: camera.height,
        width: camera.width,
        distortion_model: "plumb_bob".to_owned(),
        d: vec![0.0; 5],
        k: [
            camera.fx, 0.0, camera.cx, 0.0, camera.fy, camera.cy, 0.0, 0.0, 1.0,
        ],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            camera.fx, 0.0, camera.cx, tx, 0.0, camera.fy, camera.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
        binning_x: 0,
        binning_y: 0,
        roi: RegionOfInterest::default(),
    }
}

/// Parses intrinsics and stereo baseline back from a pair of
/// `CameraInfo` messages (as a labeller sees a recording).
#[must_use]
pub fn baseline_from_infos(left: &CameraInfo, right: &CameraInfo) -> Option<f64> {
    let fx = right.p[0];
    (fx > 0.0 && left.p[3] == 0.0).then(|| -right.p[3] / fx)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_infos_carry_the_baseline_and_frames() {
        let zed = CameraModel::zed().unwrap();
        let left = camera_info(&zed, Eye::Left, 5);
        let right = camera_info(&zed, Eye::Right, 5);
        assert!((baseline_from_infos(&left, &right).unwrap() - 0.12).abs() < 1e-12);
        assert_eq!(right.header.frame_id, topics::RIGHT_OPTICAL_FRAME);
    }
}
