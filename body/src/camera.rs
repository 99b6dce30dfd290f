//! A stereo camera rigidly mounted on a robot link: intrinsics, mount and
//! projection. The built-in one is the ZED on Baxter's head
//! (`assets/camera/zed.toml`); a camera file in the same form
//! ([`CameraModel::from_toml`]) describes another camera or mount.
//!
//! The file's keys are [`CameraModel`]'s fields: the intrinsics at the
//! camera's own resolution (`width`, `height`, `fx`, `fy`, `cx`, `cy`, all
//! in pixels), `baseline_m`, the mount (`mount_parent`, a link of the
//! robot; `mount_xyz`, the left eye's optical centre in that link, metres;
//! `mount_pitch_down_rad`, and optionally `mount_yaw_left_rad` and
//! `mount_roll_rad`, see [`CameraModel::mount_from_left`]) and the timing
//! figures the simulator uses (`latency_ms`, `latency_jitter_ms`,
//! `capture_jitter_ms`). Unknown keys are refused, so a misspelt one is not
//! silently ignored.

use serde::{Deserialize, Serialize};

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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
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
    /// Turn of the optical axis to the left (about the link's z), radians.
    #[serde(default)]
    pub mount_yaw_left_rad: f64,
    /// Roll about the link's x axis (positive turns the link's y towards
    /// its z: the camera's right side goes down), radians.
    #[serde(default)]
    pub mount_roll_rad: f64,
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
        Self::from_toml(ZED_TOML)
    }

    /// The text of the built-in camera file (`assets/camera/zed.toml`).
    #[must_use]
    pub fn zed_toml() -> &'static str {
        ZED_TOML
    }

    /// Parses a camera file and checks its figures.
    pub fn from_toml(text: &str) -> Result<Self> {
        let camera: Self = toml::from_str(text).map_err(|e| camera_error(e.to_string()))?;
        camera.validate()?;
        Ok(camera)
    }

    /// The camera as a camera file (what [`Self::from_toml`] reads back).
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| camera_error(e.to_string()))
    }

    /// Refuses figures that cannot describe a camera: an image size outside
    /// 1 to 8192 pixels, focal lengths that are not positive, anything not
    /// finite, negative timing figures, an empty mount link.
    pub fn validate(&self) -> Result<()> {
        let size_ok = |v: u32| (1..=8192).contains(&v);
        if !(size_ok(self.width) && size_ok(self.height)) {
            return Err(camera_error(format!(
                "image size {}x{} is outside 1 to 8192 pixels a side",
                self.width, self.height
            )));
        }
        if !(self.fx.is_finite() && self.fx > 0.0 && self.fy.is_finite() && self.fy > 0.0) {
            return Err(camera_error(format!(
                "focal lengths fx {} and fy {} must be positive numbers of pixels",
                self.fx, self.fy
            )));
        }
        let finite = [
            ("cx", self.cx),
            ("cy", self.cy),
            ("baseline_m", self.baseline_m),
            ("mount_xyz[0]", self.mount_xyz[0]),
            ("mount_xyz[1]", self.mount_xyz[1]),
            ("mount_xyz[2]", self.mount_xyz[2]),
            ("mount_pitch_down_rad", self.mount_pitch_down_rad),
            ("mount_yaw_left_rad", self.mount_yaw_left_rad),
            ("mount_roll_rad", self.mount_roll_rad),
        ];
        if let Some((key, value)) = finite.iter().find(|(_, v)| !v.is_finite()) {
            return Err(camera_error(format!("{key} is {value}, not a number")));
        }
        let timing = [
            ("latency_ms", self.latency_ms),
            ("latency_jitter_ms", self.latency_jitter_ms),
            ("capture_jitter_ms", self.capture_jitter_ms),
        ];
        if let Some((key, value)) = timing
            .iter()
            .find(|(_, v)| !(v.is_finite() && (0.0..=10_000.0).contains(v)))
        {
            return Err(camera_error(format!(
                "{key} is {value}, and timing figures are 0 to 10000 ms"
            )));
        }
        if self.baseline_m < 0.0 {
            return Err(camera_error(format!(
                "baseline_m is {}, and the right eye is to the left eye's right (0 or more)",
                self.baseline_m
            )));
        }
        if self.mount_parent.trim().is_empty() {
            return Err(camera_error("mount_parent names no link of the robot"));
        }
        Ok(())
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
    /// link's x forward, y left, z up; rolled about the link's x by
    /// `mount_roll_rad`, then pitched down about the link's y by
    /// `mount_pitch_down_rad`, then turned left about the link's z by
    /// `mount_yaw_left_rad`.
    #[must_use]
    pub fn mount_from_left(&self) -> Pose {
        let level = Mat3::from_columns(
            Vec3::new(0.0, -1.0, 0.0),
            Vec3::new(0.0, 0.0, -1.0),
            Vec3::new(1.0, 0.0, 0.0),
        );
        let roll = Mat3::from_axis_angle(Vec3::new(1.0, 0.0, 0.0), self.mount_roll_rad);
        let pitch = Mat3::from_axis_angle(Vec3::new(0.0, 1.0, 0.0), self.mount_pitch_down_rad);
        let yaw = Mat3::from_axis_angle(Vec3::new(0.0, 0.0, 1.0), self.mount_yaw_left_rad);
        Pose {
            rotation: yaw * pitch * roll * level,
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
        let mount = robot.link(&self.mount_parent).ok_or_else(|| {
            camera_error(format!(
                "mount link {:?} is not a link of the robot {:?}",
                self.mount_parent,
                robot.name()
            ))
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

fn camera_error(problem: impl Into<String>) -> Error {
    Error::Asset {
        name: "camera description".to_owned(),
        problem: problem.into(),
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
    fn a_camera_file_round_trips_and_bad_figures_are_refused() {
        let zed = CameraModel::zed().unwrap();
        let mut moved = zed.clone();
        moved.mount_xyz[2] += 0.05;
        moved.mount_yaw_left_rad = 0.1;
        moved.name = "zed-low".to_owned();
        let text = moved.to_toml().unwrap();
        assert_eq!(CameraModel::from_toml(&text).unwrap(), moved);
        assert_ne!(CameraModel::from_toml(&text).unwrap(), zed);
        // Without the optional keys, as assets/camera/zed.toml is.
        assert_eq!(zed.mount_yaw_left_rad, 0.0);
        for (bad, word) in [
            (ZED_TOML.replace("fx = 700.0", "fx = -700.0"), "focal"),
            (ZED_TOML.replace("width = 1280", "width = 0"), "image size"),
            (
                ZED_TOML.replace("latency_ms = 28.0", "latency_ms = nan"),
                "latency_ms",
            ),
            (format!("{ZED_TOML}\nmount_pich = 1.0\n"), "mount_pich"),
            (
                ZED_TOML.replace("mount_parent = \"head\"", ""),
                "mount_parent",
            ),
        ] {
            let err = CameraModel::from_toml(&bad).unwrap_err().to_string();
            assert!(err.contains(word), "{word}: {err}");
        }
    }

    #[test]
    fn yaw_and_roll_turn_the_view_as_documented() {
        let zed = CameraModel::zed().unwrap();
        let turned = CameraModel {
            mount_yaw_left_rad: 0.3,
            ..zed.clone()
        };
        let forward = |c: &CameraModel| {
            c.mount_from_left()
                .transform_vector(Vec3::new(0.0, 0.0, 1.0))
        };
        let (a, b) = (forward(&zed), forward(&turned));
        assert!(b.y > a.y + 0.2 && (a.z - b.z).abs() < 1e-9, "{a:?} {b:?}");
        let rolled = CameraModel {
            mount_roll_rad: 0.3,
            mount_pitch_down_rad: 0.0,
            ..zed.clone()
        };
        let right = rolled
            .mount_from_left()
            .transform_vector(Vec3::new(1.0, 0.0, 0.0));
        assert!(right.z < -0.2, "{right:?}");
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
