//! Topic names, frame ids and metadata keys, in one place.

/// Left rectified colour image, as the ZED ROS 2 wrapper publishes it.
pub const LEFT_IMAGE: &str = "/zed/zed_node/left/image_rect_color";
/// Right rectified colour image.
pub const RIGHT_IMAGE: &str = "/zed/zed_node/right/image_rect_color";
/// Calibration of the left eye.
pub const LEFT_CAMERA_INFO: &str = "/zed/zed_node/left/camera_info";
/// Calibration of the right eye.
pub const RIGHT_CAMERA_INFO: &str = "/zed/zed_node/right/camera_info";
/// Baxter's joint states (17 joints at 100 Hz, plus short gripper messages).
pub const JOINT_STATES: &str = "/robot/joint_states";
/// Our synchronised samples channel.
pub const SAMPLES: &str = "/selfsense/samples";
/// The simulator's per-frame ground truth.
pub const GROUND_TRUTH: &str = "/selfsense/ground_truth";

/// Optical frame of the left eye.
pub const LEFT_OPTICAL_FRAME: &str = "zed_left_camera_optical_frame";
/// Optical frame of the right eye.
pub const RIGHT_OPTICAL_FRAME: &str = "zed_right_camera_optical_frame";

/// MCAP metadata record holding the session description.
pub const SESSION_METADATA: &str = "selfsense.session";
/// MCAP metadata record holding the recorder's statistics (drops, malformed).
pub const STATISTICS_METADATA: &str = "selfsense.statistics";
/// MCAP header profile for ROS 2 recordings.
pub const ROS2_PROFILE: &str = "ros2";

/// The 17 joints Baxter reports on [`JOINT_STATES`], in the robot's order.
pub const BAXTER_JOINT_NAMES: [&str; 17] = [
    "head_nod", "head_pan", "left_e0", "left_e1", "left_s0", "left_s1", "left_w0", "left_w1",
    "left_w2", "right_e0", "right_e1", "right_s0", "right_s1", "right_w0", "right_w1", "right_w2",
    "torso_t0",
];

/// Joints of the short left-gripper messages Baxter interleaves on [`JOINT_STATES`].
pub const LEFT_GRIPPER_JOINT_NAMES: [&str; 2] =
    ["l_gripper_l_finger_joint", "l_gripper_r_finger_joint"];
/// Joints of the short right-gripper messages on [`JOINT_STATES`].
pub const RIGHT_GRIPPER_JOINT_NAMES: [&str; 2] =
    ["r_gripper_l_finger_joint", "r_gripper_r_finger_joint"];

/// The `camera_info` topic beside an image topic (the ZED wrapper's layout:
/// `…/left/image_rect_color` → `…/left/camera_info`). A compressed topic
/// (`image_transport`'s `…/image_rect_color/compressed`) has the same
/// calibration as its raw image.
#[must_use]
pub fn camera_info_topic(image_topic: &str) -> String {
    let image_topic = image_topic
        .strip_suffix("/compressed")
        .unwrap_or(image_topic);
    match image_topic.rsplit_once('/') {
        Some((namespace, _)) => format!("{namespace}/camera_info"),
        None => "camera_info".to_owned(),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn camera_info_topic_is_the_sibling() {
        assert_eq!(
            super::camera_info_topic(super::LEFT_IMAGE),
            super::LEFT_CAMERA_INFO
        );
        assert_eq!(super::camera_info_topic("image"), "camera_info");
        assert_eq!(
            super::camera_info_topic("/cameras/head_camera/image/compressed"),
            "/cameras/head_camera/camera_info"
        );
    }
}
