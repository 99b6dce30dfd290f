//! `sensor_msgs/msg/Image`.

use crate::ros2msg::{CdrError, CdrReader, CdrWriter, HEADER_DEPENDENCIES, Header, RosMessage};

/// An uncompressed image.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Image {
    /// Capture stamp and camera frame.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel layout, e.g. `bgra8` (what the ZED wrapper publishes) or `rgb8`.
    pub encoding: String,
    /// 1 if multi-byte pixel values are big-endian.
    pub is_bigendian: u8,
    /// Bytes per row.
    pub step: u32,
    /// `step * height` bytes of pixels.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// The pixel encodings selfsense can turn into RGB.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelEncoding {
    /// 8-bit blue, green, red, alpha.
    Bgra8,
    /// 8-bit red, green, blue, alpha.
    Rgba8,
    /// 8-bit blue, green, red.
    Bgr8,
    /// 8-bit red, green, blue.
    Rgb8,
    /// 8-bit grey.
    Mono8,
}

impl PixelEncoding {
    /// Parses a ROS encoding name; `None` for one we cannot decode.
    #[must_use]
    pub fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "bgra8" => Self::Bgra8,
            "rgba8" => Self::Rgba8,
            "bgr8" => Self::Bgr8,
            "rgb8" => Self::Rgb8,
            "mono8" | "8UC1" => Self::Mono8,
            _ => return None,
        })
    }

    /// Bytes per pixel.
    #[must_use]
    pub fn bytes_per_pixel(self) -> usize {
        match self {
            Self::Bgra8 | Self::Rgba8 => 4,
            Self::Bgr8 | Self::Rgb8 => 3,
            Self::Mono8 => 1,
        }
    }
}

impl Image {
    /// Checks that the encoding is one we decode and that `data` holds every row.
    pub fn validate(&self) -> Result<PixelEncoding, CdrError> {
        let encoding = PixelEncoding::parse(&self.encoding).ok_or_else(|| {
            CdrError::Inconsistent(format!("unknown image encoding {:?}", self.encoding))
        })?;
        let row = self.width as usize * encoding.bytes_per_pixel();
        if (self.step as usize) < row {
            return Err(CdrError::Inconsistent(format!(
                "step {} is shorter than a row of {} {} pixels",
                self.step, self.width, self.encoding
            )));
        }
        if self.data.len() < self.step as usize * self.height as usize {
            return Err(CdrError::Inconsistent(format!(
                "{} data bytes for {} rows of {} bytes",
                self.data.len(),
                self.height,
                self.step
            )));
        }
        Ok(encoding)
    }

    /// The pixels as tightly packed RGB, 3 bytes a pixel.
    pub fn to_rgb8(&self) -> Result<Vec<u8>, CdrError> {
        let encoding = self.validate()?;
        let bpp = encoding.bytes_per_pixel();
        let mut out = Vec::with_capacity(self.width as usize * self.height as usize * 3);
        for row in self
            .data
            .chunks(self.step as usize)
            .take(self.height as usize)
        {
            for px in row[..self.width as usize * bpp].chunks_exact(bpp) {
                let rgb = match encoding {
                    PixelEncoding::Bgra8 | PixelEncoding::Bgr8 => [px[2], px[1], px[0]],
                    PixelEncoding::Rgba8 | PixelEncoding::Rgb8 => [px[0], px[1], px[2]],
                    PixelEncoding::Mono8 => [px[0]; 3],
                };
                out.extend_from_slice(&rgb);
            }
        }
        Ok(out)
    }
}

impl RosMessage for Image {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/Image";
    const DEFINITION: &'static str =
        include_str!("../../../../assets/msg/sensor_msgs/msg/Image.msg");
    const DEPENDENCIES: &'static [(&'static str, &'static str)] = &HEADER_DEPENDENCIES;

    fn stamp_nanos(&self) -> u64 {
        self.header.stamp.as_nanos()
    }

    fn encode_fields(&self, w: &mut CdrWriter) {
        self.header.encode(w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.encoding);
        w.u8(self.is_bigendian);
        w.u32(self.step);
        w.bytes(&self.data);
    }

    fn decode_fields(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::decode(r)?,
            height: r.u32()?,
            width: r.u32()?,
            encoding: r.string()?,
            is_bigendian: r.u8()?,
            step: r.u32()?,
            data: r.bytes()?,
        })
    }
}
