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

/// The most pixel bytes reserved ahead of a received image's data: the
/// declared size comes from the sender, so it only guides the first
/// allocation, and the buffer grows with what really arrives.
const MAX_RESERVED_PIXEL_BYTES: usize = 64 << 20;

/// Checks that `encoding` is one we decode, that the image has pixels, and
/// that `data_len` bytes hold `height` rows of `step` bytes, each long enough
/// for `width` pixels.
fn validate_layout(
    encoding: &str,
    width: u32,
    height: u32,
    step: u32,
    data_len: usize,
) -> Result<PixelEncoding, CdrError> {
    let parsed = PixelEncoding::parse(encoding)
        .ok_or_else(|| CdrError::Inconsistent(format!("unknown image encoding {encoding:?}")))?;
    if width == 0 || height == 0 {
        return Err(CdrError::Inconsistent(format!(
            "the image has no pixels ({width}×{height})"
        )));
    }
    let row = u64::from(width) * parsed.bytes_per_pixel() as u64;
    if u64::from(step) < row {
        return Err(CdrError::Inconsistent(format!(
            "step {step} is shorter than a row of {width} {encoding} pixels"
        )));
    }
    if (data_len as u64) < u64::from(step) * u64::from(height) {
        return Err(CdrError::Inconsistent(format!(
            "{data_len} data bytes for {height} rows of {step} bytes"
        )));
    }
    Ok(parsed)
}

impl Image {
    /// Checks that the encoding is one we decode and that `data` holds every row.
    pub fn validate(&self) -> Result<PixelEncoding, CdrError> {
        validate_layout(
            &self.encoding,
            self.width,
            self.height,
            self.step,
            self.data.len(),
        )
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

/// A `sensor_msgs/Image` as a DDS reader receives it: the fields the
/// recorder looks at, and the whole message already in its CDR form. The
/// form is built while the message is deserialised, the pixels copied once,
/// from the DDS buffer straight behind the fields, so the writer stores the
/// message without encoding it (and copying its pixels) again.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EncodedImage {
    /// Capture stamp and camera frame.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel layout.
    pub encoding: String,
    /// Bytes per row.
    pub step: u32,
    /// Bytes of pixels.
    pub data_len: usize,
    cdr: Vec<u8>,
}

impl EncodedImage {
    /// Encodes `image` (a copy of its pixels).
    #[must_use]
    pub fn from_image(image: &Image) -> Self {
        Self {
            header: image.header.clone(),
            height: image.height,
            width: image.width,
            encoding: image.encoding.clone(),
            step: image.step,
            data_len: image.data.len(),
            cdr: image.to_cdr(),
        }
    }

    /// The full CDR payload, encapsulation header included: what
    /// [`Image::to_cdr`] gives for the same message.
    #[must_use]
    pub fn cdr(&self) -> &[u8] {
        &self.cdr
    }

    /// Checks the encoding and the rows as [`Image::validate`] does.
    pub fn validate(&self) -> Result<PixelEncoding, CdrError> {
        validate_layout(
            &self.encoding,
            self.width,
            self.height,
            self.step,
            self.data_len,
        )
    }

    /// The image itself (a copy of its pixels).
    pub fn decode(&self) -> Result<Image, CdrError> {
        Image::from_cdr(&self.cdr)
    }
}

impl<'de> serde::Deserialize<'de> for EncodedImage {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        const FIELDS: &[&str] = &[
            "header",
            "height",
            "width",
            "encoding",
            "is_bigendian",
            "step",
            "data",
        ];
        deserializer.deserialize_struct("Image", FIELDS, EncodedImageVisitor)
    }
}

struct EncodedImageVisitor;

impl<'de> serde::de::Visitor<'de> for EncodedImageVisitor {
    type Value = EncodedImage;

    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("a sensor_msgs/Image")
    }

    fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
        fn field<'de, T: serde::Deserialize<'de>, A: serde::de::SeqAccess<'de>>(
            seq: &mut A,
            index: usize,
        ) -> Result<T, A::Error> {
            seq.next_element()?
                .ok_or_else(|| serde::de::Error::invalid_length(index, &EncodedImageVisitor))
        }
        let header: Header = field(&mut seq, 0)?;
        let height: u32 = field(&mut seq, 1)?;
        let width: u32 = field(&mut seq, 2)?;
        let encoding: String = field(&mut seq, 3)?;
        let is_bigendian: u8 = field(&mut seq, 4)?;
        let step: u32 = field(&mut seq, 5)?;
        // The fields before the pixels, then the pixels behind them. The
        // declared size is the sender's word, so it bounds the first
        // reservation only (validation, after decoding, compares the two).
        let expected =
            (u64::from(step) * u64::from(height)).min(MAX_RESERVED_PIXEL_BYTES as u64) as usize;
        let mut w = CdrWriter::with_capacity(128 + encoding.len() + expected);
        header.encode(&mut w);
        w.u32(height);
        w.u32(width);
        w.string(&encoding);
        w.u8(is_bigendian);
        w.u32(step);
        let data_len = seq
            .next_element_seed(PixelsInto(&mut w))?
            .ok_or_else(|| serde::de::Error::invalid_length(6, &EncodedImageVisitor))?;
        Ok(EncodedImage {
            header,
            height,
            width,
            encoding,
            step,
            data_len,
            cdr: w.into_bytes(),
        })
    }
}

/// Deserialises a byte sequence into the writer, as CDR's length and bytes;
/// gives the length.
struct PixelsInto<'w>(&'w mut CdrWriter);

impl<'de> serde::de::DeserializeSeed<'de> for PixelsInto<'_> {
    type Value = usize;

    fn deserialize<D: serde::Deserializer<'de>>(self, deserializer: D) -> Result<usize, D::Error> {
        deserializer.deserialize_bytes(self)
    }
}

impl<'de> serde::de::Visitor<'de> for PixelsInto<'_> {
    type Value = usize;

    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("image bytes")
    }

    fn visit_bytes<E: serde::de::Error>(self, v: &[u8]) -> Result<usize, E> {
        self.0.bytes(v);
        Ok(v.len())
    }

    fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<usize, A::Error> {
        let mut bytes = Vec::with_capacity(seq.size_hint().unwrap_or(0));
        while let Some(b) = seq.next_element::<u8>()? {
            bytes.push(b);
        }
        self.visit_bytes(&bytes)
    }
}
