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

/// The pixel encodings selfsense can turn into RGB (`sensor_msgs`'
/// `image_encodings` names). How each becomes 8-bit RGB is
/// [`super::frame`]'s rule: 8-bit colour and grey as they are, 16-bit
/// colour and `mono16` scaled from their full range, depth (`16UC1`,
/// `32FC1`) stretched over the frame's valid values.
///
/// Not accepted: `8UC3`, `8UC4` and the other generic `NUCn` types beyond
/// the single-channel ones listed, which ROS defines without a colour
/// order (`cv_bridge` refuses to turn them into colour), Bayer and YUV.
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
    /// 8-bit grey (`mono8`, or the generic single channel `8UC1`).
    Mono8,
    /// 16-bit blue, green, red, alpha.
    Bgra16,
    /// 16-bit red, green, blue, alpha.
    Rgba16,
    /// 16-bit blue, green, red.
    Bgr16,
    /// 16-bit red, green, blue.
    Rgb16,
    /// 16-bit grey, full scale 65535.
    Mono16,
    /// 16-bit depth (`16UC1`; millimetres by REP 118, 0 where there is no
    /// reading).
    Depth16,
    /// 32-bit float depth (`32FC1`; metres by REP 118, NaN where there is
    /// no reading, ±inf beyond the sensor's range).
    Depth32F,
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
            "bgra16" => Self::Bgra16,
            "rgba16" => Self::Rgba16,
            "bgr16" => Self::Bgr16,
            "rgb16" => Self::Rgb16,
            "mono16" => Self::Mono16,
            "16UC1" => Self::Depth16,
            "32FC1" => Self::Depth32F,
            _ => return None,
        })
    }

    /// The names [`PixelEncoding::parse`] accepts, for messages.
    pub const NAMES: &'static str = "bgra8, rgba8, bgr8, rgb8, mono8, 8UC1, bgra16, rgba16, bgr16, rgb16, mono16, 16UC1 and 32FC1";

    /// Bytes per pixel.
    #[must_use]
    pub fn bytes_per_pixel(self) -> usize {
        self.channels() * self.bytes_per_channel()
    }

    /// Values per pixel.
    #[must_use]
    pub fn channels(self) -> usize {
        match self {
            Self::Bgra8 | Self::Rgba8 | Self::Bgra16 | Self::Rgba16 => 4,
            Self::Bgr8 | Self::Rgb8 | Self::Bgr16 | Self::Rgb16 => 3,
            Self::Mono8 | Self::Mono16 | Self::Depth16 | Self::Depth32F => 1,
        }
    }

    /// Bytes per value (`is_bigendian` orders those of a multi-byte one).
    #[must_use]
    pub fn bytes_per_channel(self) -> usize {
        match self {
            Self::Bgra8 | Self::Rgba8 | Self::Bgr8 | Self::Rgb8 | Self::Mono8 => 1,
            Self::Bgra16
            | Self::Rgba16
            | Self::Bgr16
            | Self::Rgb16
            | Self::Mono16
            | Self::Depth16 => 2,
            Self::Depth32F => 4,
        }
    }

    /// Which value of a pixel holds red, green and blue (all 0 for one
    /// channel).
    #[must_use]
    pub fn rgb_channels(self) -> [usize; 3] {
        match self {
            Self::Bgra8 | Self::Bgr8 | Self::Bgra16 | Self::Bgr16 => [2, 1, 0],
            Self::Rgba8 | Self::Rgb8 | Self::Rgba16 | Self::Rgb16 => [0, 1, 2],
            Self::Mono8 | Self::Mono16 | Self::Depth16 | Self::Depth32F => [0, 0, 0],
        }
    }

    /// Whether the values are depth, shown by stretching each frame's
    /// range rather than by a fixed scale.
    #[must_use]
    pub fn is_depth(self) -> bool {
        matches!(self, Self::Depth16 | Self::Depth32F)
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
    let parsed = PixelEncoding::parse(encoding).ok_or_else(|| {
        CdrError::Inconsistent(format!(
            "unknown image encoding {encoding:?} (selfsense decodes {})",
            PixelEncoding::NAMES
        ))
    })?;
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

    /// The pixels as tightly packed RGB, 3 bytes a pixel, by
    /// [`super::frame`]'s rule for the encoding.
    pub fn to_rgb8(&self) -> Result<Vec<u8>, CdrError> {
        super::frame::PixelRows::of_image(self).map(|rows| rows.to_rgb8())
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

    /// An image from its full CDR payload (as a bag stores it), kept as it
    /// is: the fields before the pixels are read, the pixels are not copied.
    pub fn from_cdr(cdr: Vec<u8>) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(&cdr)?;
        let header = Header::decode(&mut r)?;
        let height = r.u32()?;
        let width = r.u32()?;
        let encoding = r.string()?;
        let _is_bigendian = r.u8()?;
        let step = r.u32()?;
        let at = cdr.len() - r.remaining();
        let data_len = r.u32()? as usize;
        if data_len > r.remaining() {
            return Err(CdrError::LengthOverflow { len: data_len, at });
        }
        Ok(Self {
            header,
            height,
            width,
            encoding,
            step,
            data_len,
            cdr,
        })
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

#[cfg(test)]
mod encoded_from_cdr {
    use super::*;

    #[test]
    fn a_stored_payload_is_kept_as_it_is_and_a_cut_one_is_refused() {
        let image = Image {
            header: Header::new(1_700_000_000_123_456_789, "camera"),
            height: 2,
            width: 3,
            encoding: "bgr8".into(),
            is_bigendian: 0,
            step: 9,
            data: (0..18).collect(),
        };
        let cdr = image.to_cdr();
        let encoded = EncodedImage::from_cdr(cdr.clone()).unwrap();
        assert_eq!(encoded.cdr(), cdr.as_slice());
        assert_eq!((encoded.width, encoded.height, encoded.step), (3, 2, 9));
        assert_eq!(encoded.data_len, 18);
        assert_eq!(encoded.decode().unwrap(), image);
        assert!(encoded.validate().is_ok());
        for cut in [4, 20, cdr.len() - 1] {
            assert!(
                EncodedImage::from_cdr(cdr[..cut].to_vec()).is_err(),
                "cut at {cut}"
            );
        }
    }
}
