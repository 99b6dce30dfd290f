//! `sensor_msgs/msg/CameraInfo` and `sensor_msgs/msg/RegionOfInterest`.

use crate::ros2msg::{
    CdrError, CdrReader, CdrWriter, Header, RosMessage, builtin_interfaces::TIME_DEFINITION,
    std_msgs::HEADER_DEFINITION,
};

const ROI_DEFINITION: &str =
    include_str!("../../../../assets/msg/sensor_msgs/msg/RegionOfInterest.msg");

/// A sub-window of an image.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct RegionOfInterest {
    /// Leftmost column.
    pub x_offset: u32,
    /// Topmost row.
    pub y_offset: u32,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Whether the window applies to rectified images.
    pub do_rectify: bool,
}

/// Calibration of one camera of a (stereo) pair.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CameraInfo {
    /// Stamp and optical frame.
    pub header: Header,
    /// Image rows.
    pub height: u32,
    /// Image columns.
    pub width: u32,
    /// e.g. `plumb_bob`.
    pub distortion_model: String,
    /// Distortion coefficients.
    pub d: Vec<f64>,
    /// Intrinsics, row-major 3×3.
    pub k: [f64; 9],
    /// Rectification rotation, row-major 3×3.
    pub r: [f64; 9],
    /// Projection, row-major 3×4; `p[3] = -fx * baseline` on the right eye.
    pub p: [f64; 12],
    /// Horizontal binning.
    pub binning_x: u32,
    /// Vertical binning.
    pub binning_y: u32,
    /// Region of interest.
    pub roi: RegionOfInterest,
}

/// The widest or tallest camera image a `CameraInfo` may describe, in
/// pixels (well above any stereo camera's sensor).
pub const MAX_CAMERA_SIDE: u32 = 16_384;

/// The most elongated image a `CameraInfo` may describe, long side to short.
pub const MAX_CAMERA_ASPECT: u32 = 8;

impl CameraInfo {
    /// Checks what a camera model is built from: an image size of 1 to
    /// `MAX_CAMERA_SIDE` pixels a side and at most `MAX_CAMERA_ASPECT`:1,
    /// positive finite focal lengths and
    /// finite principal point and projection.
    pub fn validate(&self) -> Result<(), CdrError> {
        let bad = |problem: String| Err(CdrError::Inconsistent(problem));
        for (name, side) in [("width", self.width), ("height", self.height)] {
            if side == 0 || side > MAX_CAMERA_SIDE {
                return bad(format!(
                    "camera_info {name} {side} is outside 1..={MAX_CAMERA_SIDE} pixels"
                ));
            }
        }
        let (long, short) = (self.width.max(self.height), self.width.min(self.height));
        if long > MAX_CAMERA_ASPECT * short {
            return bad(format!(
                "camera_info size {}×{} is more than {MAX_CAMERA_ASPECT}:1",
                self.width, self.height
            ));
        }
        let [fx, _, cx, _, fy, cy, ..] = self.k;
        if !(fx.is_finite() && fy.is_finite() && fx > 0.0 && fy > 0.0) {
            return bad(format!(
                "camera_info focal lengths fx {fx}, fy {fy} are not positive and finite"
            ));
        }
        if !(cx.is_finite() && cy.is_finite()) || self.p.iter().any(|v| !v.is_finite()) {
            return bad("camera_info principal point or projection is not finite".to_owned());
        }
        Ok(())
    }
}

impl RosMessage for CameraInfo {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/CameraInfo";
    const DEFINITION: &'static str =
        include_str!("../../../../assets/msg/sensor_msgs/msg/CameraInfo.msg");
    const DEPENDENCIES: &'static [(&'static str, &'static str)] = &[
        ("std_msgs/Header", HEADER_DEFINITION),
        ("builtin_interfaces/Time", TIME_DEFINITION),
        ("sensor_msgs/RegionOfInterest", ROI_DEFINITION),
    ];

    fn stamp_nanos(&self) -> u64 {
        self.header.stamp.as_nanos()
    }

    fn encode_fields(&self, w: &mut CdrWriter) {
        self.header.encode(w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.distortion_model);
        w.f64_seq(&self.d);
        w.f64_array(&self.k);
        w.f64_array(&self.r);
        w.f64_array(&self.p);
        w.u32(self.binning_x);
        w.u32(self.binning_y);
        w.u32(self.roi.x_offset);
        w.u32(self.roi.y_offset);
        w.u32(self.roi.height);
        w.u32(self.roi.width);
        w.bool(self.roi.do_rectify);
    }

    fn decode_fields(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::decode(r)?,
            height: r.u32()?,
            width: r.u32()?,
            distortion_model: r.string()?,
            d: r.f64_seq()?,
            k: r.f64_array()?,
            r: r.f64_array()?,
            p: r.f64_array()?,
            binning_x: r.u32()?,
            binning_y: r.u32()?,
            roi: RegionOfInterest {
                x_offset: r.u32()?,
                y_offset: r.u32()?,
                height: r.u32()?,
                width: r.u32()?,
                do_rectify: r.bool()?,
            },
        })
    }
}
