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
