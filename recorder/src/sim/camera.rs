//! The ZED stereo camera on Baxter's head: intrinsics, mount, projection and
//! `sensor_msgs/CameraInfo` for each eye.

use serde::Deserialize;

use crate::error::{Error, Result};
use crate::ros2msg::{CameraInfo, Header};
use crate::sim::math::{Mat3, Pose, Vec3};
use crate::sim::robot::RobotModel;
use crate::topics;

const ZED_TOML: &str = include_str!("../../../assets/camera/zed.toml");

/// Which eye of the stereo pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Eye {
    /// The reference eye.
    Left,
    /// `baseline_m` to the right of the left eye.
    Right,
}

impl Eye {
    /// The eye's optical frame id.
    #[must_use]
    pub fn frame_id(self) -> &'static str {
        match self {
            Self::Left => topics::LEFT_OPTICAL_FRAME,
            Self::Right => topics::RIGHT_OPTICAL_FRAME,
        }
    }

    /// The eye's image topic.
    #[must_use]
    pub fn image_topic(self) -> &'static str {
        match self {
            Self::Left => topics::LEFT_IMAGE,
            Self::Right => topics::RIGHT_IMAGE,
        }
    }

    /// The eye's camera-info topic.
    #[must_use]
    pub fn camera_info_topic(self) -> &'static str {
        match self {
            Self::Left => topics::LEFT_CAMERA_INFO,
            Self::Right => topics::RIGHT_CAMERA_INFO,
        }
    }
}

/// A pinhole stereo camera rigidly mounted on a robot link.
#[derive(Debug, Clone, Deserialize)]
pub struct CameraModel {
    /// Model name, e.g. `zed`.
    pub name: String,
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Focal length in pixels, x.
    pub fx: f64,
    /// Focal length in pixels, y.
    pub fy: f64,
    /// Principal point, x.
    pub cx: f64,
    /// Principal point, y.
    pub cy: f64,
    /// Distance between the eyes, metres.
    pub baseline_m: f64,
    /// Link the camera is mounted on.
    pub mount_parent: String,
    /// Left optical frame origin in the mount link.
    pub mount_xyz: [f64; 3],
    /// Downward pitch of the optical axis, radians.
    pub mount_pitch_down_rad: f64,
    /// Mean delay from capture to publication, ms.
    pub latency_ms: f64,
    /// Standard deviation of that delay, ms.
    pub latency_jitter_ms: f64,
    /// Standard deviation of capture instants around the nominal period, ms.
    pub capture_jitter_ms: f64,
}

impl CameraModel {
    /// The ZED at HD720 on Baxter's head, from `assets/camera/zed.toml`.
    pub fn zed() -> Result<Self> {
        toml::from_str(ZED_TOML).map_err(|e| Error::Asset {
            name: "camera description".to_owned(),
            problem: e.to_string(),
        })
    }

    /// The same camera at another resolution (intrinsics scaled; the field of view is kept).
    #[must_use]
    pub fn scaled(&self, width: u32, height: u32) -> Self {
        let sx = f64::from(width) / f64::from(self.width);
        let sy = f64::from(height) / f64::from(self.height);
        Self {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: self.cx * sx,
            cy: self.cy * sy,
            ..self.clone()
        }
    }

    /// `mount_from_left_optical`: optical z forward, x right, y down; the
    /// link's x forward, y left, z up; then pitched down about the link's y.
    #[must_use]
    pub fn mount_from_left(&self) -> Pose {
        let level = Mat3::from_columns(
            Vec3::new(0.0, -1.0, 0.0),
            Vec3::new(0.0, 0.0, -1.0),
            Vec3::new(1.0, 0.0, 0.0),
        );
        let pitch = Mat3::from_axis_angle(Vec3::new(0.0, 1.0, 0.0), self.mount_pitch_down_rad);
        Pose {
            rotation: pitch * level,
            translation: Vec3::from_array(self.mount_xyz),
        }
    }

    /// `left_from_eye`.
    #[must_use]
    pub fn left_from_eye(&self, eye: Eye) -> Pose {
        match eye {
            Eye::Left => Pose::IDENTITY,
            Eye::Right => Pose {
                rotation: Mat3::IDENTITY,
                translation: Vec3::new(self.baseline_m, 0.0, 0.0),
            },
        }
    }

    /// `base_from_eye`, given the robot's link poses.
    pub fn base_from_eye(&self, robot: &RobotModel, link_poses: &[Pose], eye: Eye) -> Result<Pose> {
        let mount = robot.link(&self.mount_parent).ok_or_else(|| Error::Asset {
            name: "camera description".to_owned(),
            problem: format!("mount link {:?} is not in the robot", self.mount_parent),
        })?;
        Ok(link_poses[mount] * self.mount_from_left() * self.left_from_eye(eye))
    }

    /// Pixel coordinates of a point in the eye's optical frame, if it is in
    /// front of the camera (the image may or may not contain them).
    #[must_use]
    pub fn project(&self, p: Vec3) -> Option<(f64, f64)> {
        (p.z > 1e-6).then(|| (self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }

    /// Whether pixel coordinates fall inside the image.
    #[must_use]
    pub fn contains(&self, (u, v): (f64, f64)) -> bool {
        u >= 0.0 && v >= 0.0 && u < f64::from(self.width) && v < f64::from(self.height)
    }

    /// Calibration of one eye, as the ZED wrapper publishes it (rectified: no distortion).
    #[must_use]
    pub fn camera_info(&self, eye: Eye, stamp_nanos: u64) -> CameraInfo {
        let tx = match eye {
            Eye::Left => 0.0,
            Eye::Right => -self.fx * self.baseline_m,
        };
        CameraInfo {
            header: Header::new(stamp_nanos, eye.frame_id()),
            height: self.height,
            width: self.width,
            distortion_model: "plumb_bob".to_owned(),
            d: vec![0.0; 5],
            k: [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                self.fx, 0.0, self.cx, tx, 0.0, self.fy, self.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
            binning_x: 0,
            binning_y: 0,
            roi: crate::ros2msg::RegionOfInterest::default(),
        }
    }

    /// Parses intrinsics and stereo baseline back from a pair of
    /// `CameraInfo` messages (as a labeller sees a recording).
    #[must_use]
    pub fn baseline_from_infos(left: &CameraInfo, right: &CameraInfo) -> Option<f64> {
        let fx = right.p[0];
        (fx > 0.0 && left.p[3] == 0.0).then(|| -right.p[3] / fx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zed_figures() {
        let zed = CameraModel::zed().unwrap();
        assert_eq!((zed.width, zed.height), (1280, 720));
        assert!((zed.baseline_m - 0.12).abs() < 1e-12);
        let hfov = 2.0 * (zed.cx / zed.fx).atan();
        assert!(
            (hfov.to_degrees() - 85.0).abs() < 2.0,
            "{}",
            hfov.to_degrees()
        );
        let left = zed.camera_info(Eye::Left, 5);
        let right = zed.camera_info(Eye::Right, 5);
        assert!((CameraModel::baseline_from_infos(&left, &right).unwrap() - 0.12).abs() < 1e-12);
        assert_eq!(right.header.frame_id, topics::RIGHT_OPTICAL_FRAME);
    }

    #[test]
    fn looks_forward_and_down_at_the_workspace() {
        let robot = RobotModel::baxter().unwrap();
        let zed = CameraModel::zed().unwrap();
        let poses = robot.forward(&robot.zero_positions());
        let base_from_left = zed.base_from_eye(&robot, &poses, Eye::Left).unwrap();
        let forward = base_from_left.transform_vector(Vec3::new(0.0, 0.0, 1.0));
        assert!(forward.x > 0.7 && forward.z < -0.4, "{forward:?}");
        // A point on the table in front of the robot projects near the image centre.
        let left_from_base = base_from_left.inverse();
        let px = zed
            .project(left_from_base.transform_point(Vec3::new(1.5, 0.06, -0.22)))
            .unwrap();
        assert!(zed.contains(px), "{px:?}");
        assert!((px.0 - 640.0).abs() < 40.0, "{px:?}");
        // The right eye sees the same point further left in its image.
        let base_from_right = zed.base_from_eye(&robot, &poses, Eye::Right).unwrap();
        let pr = zed
            .project(
                base_from_right
                    .inverse()
                    .transform_point(Vec3::new(1.5, 0.06, -0.22)),
            )
            .unwrap();
        assert!(pr.0 < px.0 && (pr.1 - px.1).abs() < 1e-6, "{px:?} {pr:?}");
    }
}
