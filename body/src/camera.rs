//! The ZED stereo camera on Baxter's head: intrinsics, mount and
//! projection.

use serde::Deserialize;

use crate::error::{Error, Result};
use crate::math::{Mat3, Pose, Vec3};
use crate::robot::RobotModel;

const ZED_TOML: &str = include_str!("../../assets/camera/zed.toml");

/// Which eye of the stereo pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Eye {
    /// The reference eye.
    Left,
    /// `baseline_m` to the right of the left eye.
    Right,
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
