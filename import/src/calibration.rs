//! A camera's calibration from outside the recording: a ROS camera
//! calibration file (the YAML `camera_calibration` writes and
//! `camera_info_manager` reads, e.g. `~/.ros/camera_info/head_camera.yaml`),
//! or pinhole intrinsics given on the command line.

use std::path::Path;

use selfsense_recorder::ros2msg::CameraInfo;
use serde::Deserialize;

use crate::error::{Error, Result};

/// The largest calibration file read (they are a few hundred bytes).
const MAX_FILE_BYTES: u64 = 1 << 20;

#[derive(Debug, Deserialize)]
struct Matrix {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

#[derive(Debug, Deserialize)]
struct CalibrationFile {
    image_width: u32,
    image_height: u32,
    #[serde(default)]
    camera_name: String,
    camera_matrix: Matrix,
    #[serde(default)]
    distortion_model: Option<String>,
    #[serde(default)]
    distortion_coefficients: Option<Matrix>,
    #[serde(default)]
    rectification_matrix: Option<Matrix>,
    #[serde(default)]
    projection_matrix: Option<Matrix>,
}

fn fixed<const N: usize>(
    path: &Path,
    name: &str,
    matrix: &Matrix,
    shape: (usize, usize),
) -> Result<[f64; N]> {
    if (matrix.rows, matrix.cols) != shape || matrix.data.len() != N {
        return Err(Error::input(
            path,
            format!(
                "{name} must be {}×{} with {N} values (it says {}×{} with {}); fix the calibration file",
                shape.0,
                shape.1,
                matrix.rows,
                matrix.cols,
                matrix.data.len()
            ),
        ));
    }
    if matrix.data.iter().any(|v| !v.is_finite()) {
        return Err(Error::input(
            path,
            format!("{name} holds a value that is not a finite number; fix the calibration file"),
        ));
    }
    let mut out = [0.0; N];
    out.copy_from_slice(&matrix.data);
    Ok(out)
}

/// Reads a ROS camera calibration YAML file.
pub fn read_calibration_file(path: &Path) -> Result<CameraInfo> {
    let file = std::fs::File::open(path)
        .map_err(|e| Error::io("opening the calibration file", path, e))?;
    let mut text = String::new();
    std::io::Read::read_to_string(&mut std::io::Read::take(file, MAX_FILE_BYTES), &mut text)
        .map_err(|e| Error::io("reading the calibration file", path, e))?;
    let parsed: CalibrationFile = serde_norway::from_str(&text).map_err(|e| {
        Error::input(
            path,
            format!("is not a ROS camera calibration file ({e}); it needs image_width, image_height and camera_matrix (rows, cols, data)"),
        )
    })?;
    if parsed.image_width == 0 || parsed.image_height == 0 {
        return Err(Error::input(
            path,
            "image_width and image_height must be positive; fix the calibration file",
        ));
    }
    let k = fixed::<9>(path, "camera_matrix", &parsed.camera_matrix, (3, 3))?;
    let r = match &parsed.rectification_matrix {
        Some(m) => fixed::<9>(path, "rectification_matrix", m, (3, 3))?,
        None => [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
    };
    let p = match &parsed.projection_matrix {
        Some(m) => fixed::<12>(path, "projection_matrix", m, (3, 4))?,
        None => [
            k[0], k[1], k[2], 0.0, k[3], k[4], k[5], 0.0, k[6], k[7], k[8], 0.0,
        ],
    };
    let d = parsed
        .distortion_coefficients
        .map(|m| m.data)
        .unwrap_or_default();
    if d.iter().any(|v| !v.is_finite()) {
        return Err(Error::input(
            path,
            "distortion_coefficients holds a value that is not a finite number; fix the calibration file",
        ));
    }
    let mut info = CameraInfo {
        width: parsed.image_width,
        height: parsed.image_height,
        distortion_model: parsed
            .distortion_model
            .unwrap_or_else(|| "plumb_bob".to_owned()),
        d,
        k,
        r,
        p,
        ..CameraInfo::default()
    };
    info.header.frame_id = parsed.camera_name;
    info.validate().map_err(|e| {
        Error::input(
            path,
            format!("describes an impossible camera ({e}); fix the calibration file"),
        )
    })?;
    Ok(info)
}

/// Pinhole intrinsics `fx, fy, cx, cy` in pixels, no distortion; the
/// image size is filled in from the first image (width and height 0 here).
pub fn pinhole(fx: f64, fy: f64, cx: f64, cy: f64) -> std::result::Result<CameraInfo, String> {
    if ![fx, fy, cx, cy].iter().all(|v| v.is_finite()) || fx <= 0.0 || fy <= 0.0 {
        return Err(
            "intrinsics must be finite, with positive focal lengths: FX,FY,CX,CY in pixels"
                .to_owned(),
        );
    }
    Ok(CameraInfo {
        distortion_model: "plumb_bob".to_owned(),
        d: vec![0.0; 5],
        k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        ..CameraInfo::default()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEAD: &str = "image_width: 1280
image_height: 800
camera_name: head_camera
camera_matrix:
  rows: 3
  cols: 3
  data: [404.5, 0, 640.2, 0, 404.1, 400.3, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.01, -0.02, 0, 0, 0.003]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [404.5, 0, 640.2, 0, 0, 404.1, 400.3, 0, 0, 0, 1, 0]
";

    #[test]
    fn a_ros_calibration_file_reads_as_camera_info() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("head_camera.yaml");
        std::fs::write(&path, HEAD).unwrap();
        let info = read_calibration_file(&path).unwrap();
        assert_eq!((info.width, info.height), (1280, 800));
        assert_eq!(info.k[0], 404.5);
        assert_eq!(info.k[5], 400.3);
        assert_eq!(info.d.len(), 5);
        assert_eq!(info.p[6], 400.3);
        assert_eq!(info.header.frame_id, "head_camera");
    }

    #[test]
    fn a_wrong_matrix_or_another_file_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.yaml");
        std::fs::write(
            &path,
            HEAD.replace(
                "rows: 3\n  cols: 3\n  data: [404.5, 0, 640.2, 0, 404.1, 400.3, 0, 0, 1]",
                "rows: 3\n  cols: 3\n  data: [404.5, 0, 640.2]",
            ),
        )
        .unwrap();
        let e = read_calibration_file(&path).unwrap_err().to_string();
        assert!(e.contains("camera_matrix must be 3×3 with 9 values"), "{e}");
        assert!(e.contains("bad.yaml"), "{e}");
        std::fs::write(&path, "just: text\n").unwrap();
        let e = read_calibration_file(&path).unwrap_err().to_string();
        assert!(e.contains("is not a ROS camera calibration file"), "{e}");
        assert!(pinhole(0.0, 1.0, 1.0, 1.0).is_err());
        assert!(pinhole(f64::NAN, 1.0, 1.0, 1.0).is_err());
        assert_eq!(pinhole(500.0, 500.0, 320.0, 240.0).unwrap().k[2], 320.0);
    }
}
