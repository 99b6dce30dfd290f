//! An image message of either kind — `sensor_msgs/Image` in any encoding
//! [`PixelEncoding`] names, or `sensor_msgs/CompressedImage` holding a JPEG
//! or PNG — turned into 8-bit RGB: the one place that decodes camera
//! frames, for the dataset builder, live inference, the review window and
//! the viewer.
//!
//! [`ImageMessage`] holds either message; [`ImageMessage::rows`] gives its
//! pixels as [`PixelRows`] (8-bit rows with red, green and blue at known
//! offsets in each pixel, borrowed from the message where its bytes already
//! are 8-bit), and [`decode_rgb`] packs them into an [`RgbFrame`].
//!
//! # The rule, per encoding
//!
//! * **8-bit colour and grey** (`bgra8`, `rgba8`, `bgr8`, `rgb8`, `mono8`,
//!   `8UC1`): as they are; alpha is dropped, grey is repeated in R, G, B.
//! * **16-bit colour and `mono16`**: each value `v` of 0…65535 becomes
//!   `round(v × 255 / 65535)`: these are intensities with a fixed full
//!   scale, so a fixed scale keeps a scene equally bright from frame to frame.
//! * **Depth** (`16UC1`, `32FC1`, REP 118): stretched over the frame's own
//!   range. The valid values are those that are readings — nonzero for
//!   `16UC1`, finite for `32FC1` — with `lo` the least and `hi` the
//!   greatest; a valid value `v` becomes `1 + round(254 × (v − lo) / (hi − lo))`
//!   (255 when `hi = lo`), farther brighter, and every invalid one (0, NaN,
//!   ±inf) becomes 0. So black means "no reading" and nothing else, and the
//!   mapping needs nothing but the frame itself. Depth has no fixed scale a
//!   grey image could keep (millimetres from a few hundred to tens of
//!   thousands, depending on the sensor and the room), and the paper's
//!   network was trained on colour: the rule only has to be predictable.
//! * **Multi-byte values** follow the message's `is_bigendian`.
//! * **Compressed**: JPEG or PNG, recognised by their first bytes (the
//!   `format` field, free text such as `bgr8; jpeg compressed bgr8`, is
//!   only read for what it says beyond the codec). The header's size is
//!   read first and a frame of more than [`MAX_DECODED_PIXELS`] pixels is
//!   refused before anything is decoded. Colour and 8-bit grey come out as
//!   they are; a 16-bit grey PNG follows `mono16`'s rule, or depth's when
//!   `format` starts with `16UC1` (what `image_transport`'s PNG transport
//!   writes for a `16UC1` image). `compressedDepth` (a header of its own
//!   before the PNG) is not decoded.
//!
//! ```
//! use selfsense_recorder::ros2msg::{Image, sensor_msgs::{ImageMessage, decode_rgb}};
//!
//! // A 2×1 big-endian 16UC1 depth image: no reading, then 1200 mm.
//! let image = Image {
//!     width: 2,
//!     height: 1,
//!     encoding: "16UC1".into(),
//!     is_bigendian: 1,
//!     step: 4,
//!     data: vec![0, 0, 0x04, 0xB0],
//!     ..Image::default()
//! };
//! let frame = decode_rgb(&ImageMessage::Raw(image)).unwrap();
//! assert_eq!((frame.width, frame.height), (2, 1));
//! assert_eq!(frame.pixels, [0, 0, 0, 255, 255, 255]);
//! ```

use std::borrow::Cow;
use std::io::Cursor;

use super::image::PixelEncoding;
use super::{CompressedImage, Image};
use crate::ros2msg::{CdrError, Header, RosMessage};

/// The most pixels a compressed frame may have (8192 × 4096: well above
/// any camera selfsense records, far below what a forged header can claim).
pub const MAX_DECODED_PIXELS: u64 = 8192 * 4096;

/// Why an image message could not become RGB.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// The payload does not decode, or its fields contradict each other
    /// (an encoding we do not decode, rows shorter than its step says…).
    #[error(transparent)]
    Cdr(#[from] CdrError),
    /// A schema that is neither image type.
    #[error("{0} is not an image type (sensor_msgs/msg/Image or sensor_msgs/msg/CompressedImage)")]
    NotAnImage(String),
    /// A compressed image whose data is not a JPEG or PNG we can decode.
    #[error("its {format:?} data {problem}")]
    Compressed {
        /// The message's `format` field.
        format: String,
        /// What is wrong.
        problem: String,
    },
    /// A frame larger than [`MAX_DECODED_PIXELS`].
    #[error(
        "it is {width}×{height} pixels, more than the {MAX_DECODED_PIXELS} a frame may have; the message is damaged or not a camera frame"
    )]
    TooLarge {
        /// Columns its header claims.
        width: u32,
        /// Rows its header claims.
        height: u32,
    },
    /// A frame (or an output asked for) with no pixels.
    #[error("it has no pixels ({width}×{height})")]
    Empty {
        /// Columns.
        width: u32,
        /// Rows.
        height: u32,
    },
}

/// An image message of either kind.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ImageMessage {
    /// `sensor_msgs/Image`.
    Raw(Image),
    /// `sensor_msgs/CompressedImage`.
    Compressed(CompressedImage),
}

impl From<Image> for ImageMessage {
    fn from(image: Image) -> Self {
        Self::Raw(image)
    }
}

impl From<CompressedImage> for ImageMessage {
    fn from(image: CompressedImage) -> Self {
        Self::Compressed(image)
    }
}

impl ImageMessage {
    /// Whether `type_name` (a schema name such as `sensor_msgs/msg/Image`)
    /// is one of the two image types.
    #[must_use]
    pub fn is_image_type(type_name: &str) -> bool {
        type_name == Image::TYPE_NAME || type_name == CompressedImage::TYPE_NAME
    }

    /// Decodes a CDR payload of schema `type_name`.
    ///
    /// # Errors
    /// The schema is not an image type, or the payload does not decode.
    pub fn from_cdr(type_name: &str, payload: &[u8]) -> Result<Self, FrameError> {
        if type_name == Image::TYPE_NAME {
            Ok(Self::Raw(Image::from_cdr(payload)?))
        } else if type_name == CompressedImage::TYPE_NAME {
            Ok(Self::Compressed(CompressedImage::from_cdr(payload)?))
        } else {
            Err(FrameError::NotAnImage(type_name.to_owned()))
        }
    }

    /// Its header.
    #[must_use]
    pub fn header(&self) -> &Header {
        match self {
            Self::Raw(image) => &image.header,
            Self::Compressed(image) => &image.header,
        }
    }

    /// Its header stamp, nanoseconds.
    #[must_use]
    pub fn stamp_nanos(&self) -> u64 {
        self.header().stamp.as_nanos()
    }

    /// Its pixels as 8-bit rows, by the module's rule (a compressed image
    /// is decoded; a raw 8-bit one is borrowed).
    ///
    /// # Errors
    /// As [`PixelRows::of_image`] and [`PixelRows::of_compressed`].
    pub fn rows(&self) -> Result<PixelRows<'_>, FrameError> {
        match self {
            Self::Raw(image) => Ok(PixelRows::of_image(image)?),
            Self::Compressed(image) => PixelRows::of_compressed(image),
        }
    }
}

/// A decoded frame: tightly packed RGB, 3 bytes a pixel, row-major.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbFrame {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// `width × height × 3` bytes.
    pub pixels: Vec<u8>,
}

/// Any image message as packed RGB, by the module's rule.
///
/// # Errors
/// As [`ImageMessage::rows`].
pub fn decode_rgb(image: &ImageMessage) -> Result<RgbFrame, FrameError> {
    Ok(image.rows()?.into_frame())
}

/// A frame's pixels as rows of 8-bit values, each pixel
/// [`bytes_per_pixel`](Self::bytes_per_pixel) bytes with red, green and
/// blue at [`channels`](Self::channels): what an image's bytes already are
/// for the 8-bit encodings (borrowed, not copied), else what decoding made.
#[derive(Debug, Clone)]
pub struct PixelRows<'a> {
    width: usize,
    height: usize,
    step: usize,
    bytes_per_pixel: usize,
    channels: [usize; 3],
    data: Cow<'a, [u8]>,
}

impl<'a> PixelRows<'a> {
    /// The pixels of a raw image.
    ///
    /// # Errors
    /// Its encoding is not one [`PixelEncoding`] names, it has no pixels,
    /// or its data is shorter than its rows.
    pub fn of_image(image: &'a Image) -> Result<Self, CdrError> {
        let encoding = image.validate()?;
        let (width, height) = (image.width as usize, image.height as usize);
        let step = image.step as usize;
        let value = encoding.bytes_per_channel();
        if value == 1 {
            return Ok(Self {
                width,
                height,
                step,
                bytes_per_pixel: encoding.bytes_per_pixel(),
                channels: encoding.rgb_channels(),
                data: Cow::Borrowed(&image.data[..step * height]),
            });
        }
        let big = image.is_bigendian != 0;
        let bpp = encoding.bytes_per_pixel();
        let data = &image.data;
        // Where value `c` of pixel `x` in row `y` starts.
        let at = |x: usize, y: usize, c: usize| y * step + x * bpp + c * value;
        let u16_at = |x: usize, y: usize, c: usize| {
            let i = at(x, y, c);
            let pair = [data[i], data[i + 1]];
            if big {
                u16::from_be_bytes(pair)
            } else {
                u16::from_le_bytes(pair)
            }
        };
        Ok(match encoding {
            PixelEncoding::Depth16 => Self::grey(
                width,
                height,
                stretch(width, height, |x, y| {
                    let v = u16_at(x, y, 0);
                    (v != 0).then_some(f64::from(v))
                }),
            ),
            PixelEncoding::Depth32F => Self::grey(
                width,
                height,
                stretch(width, height, |x, y| {
                    let i = at(x, y, 0);
                    let quad = [data[i], data[i + 1], data[i + 2], data[i + 3]];
                    let v = if big {
                        f32::from_be_bytes(quad)
                    } else {
                        f32::from_le_bytes(quad)
                    };
                    v.is_finite().then_some(f64::from(v))
                }),
            ),
            PixelEncoding::Mono16 => {
                let mut grey = Vec::with_capacity(width * height);
                for y in 0..height {
                    grey.extend((0..width).map(|x| full_scale(u16_at(x, y, 0))));
                }
                Self::grey(width, height, grey)
            }
            _ => {
                let channels = encoding.rgb_channels();
                let mut rgb = Vec::with_capacity(width * height * 3);
                for y in 0..height {
                    for x in 0..width {
                        rgb.extend(channels.map(|c| full_scale(u16_at(x, y, c))));
                    }
                }
                Self::rgb(width, height, rgb)
            }
        })
    }

    /// Packed RGB.
    fn rgb(width: usize, height: usize, rgb: Vec<u8>) -> Self {
        Self {
            width,
            height,
            step: width * 3,
            bytes_per_pixel: 3,
            channels: [0, 1, 2],
            data: Cow::Owned(rgb),
        }
    }

    /// Packed grey.
    fn grey(width: usize, height: usize, grey: Vec<u8>) -> Self {
        Self {
            width,
            height,
            step: width,
            bytes_per_pixel: 1,
            channels: [0, 0, 0],
            data: Cow::Owned(grey),
        }
    }

    /// Columns.
    #[must_use]
    pub fn width(&self) -> u32 {
        self.width as u32
    }

    /// Rows.
    #[must_use]
    pub fn height(&self) -> u32 {
        self.height as u32
    }

    /// Bytes of one pixel in [`row`](Self::row).
    #[must_use]
    pub fn bytes_per_pixel(&self) -> usize {
        self.bytes_per_pixel
    }

    /// Which byte of a pixel holds red, green and blue.
    #[must_use]
    pub fn channels(&self) -> [usize; 3] {
        self.channels
    }

    /// Row `y`: `width × bytes_per_pixel` bytes.
    ///
    /// # Panics
    /// When `y` is not below the height.
    #[must_use]
    pub fn row(&self, y: usize) -> &[u8] {
        assert!(y < self.height, "row {y} of {}", self.height);
        &self.data[y * self.step..][..self.width * self.bytes_per_pixel]
    }

    /// The pixels as packed RGB.
    #[must_use]
    pub fn to_rgb8(&self) -> Vec<u8> {
        if self.is_packed_rgb() {
            return self.data[..self.width * self.height * 3].to_vec();
        }
        let mut out = Vec::with_capacity(self.width * self.height * 3);
        for y in 0..self.height {
            for px in self.row(y).chunks_exact(self.bytes_per_pixel) {
                out.extend(self.channels.map(|c| px[c]));
            }
        }
        out
    }

    /// The pixels as packed RGBA, alpha 255 (what a texture takes).
    #[must_use]
    pub fn to_rgba8(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.width * self.height * 4);
        for y in 0..self.height {
            for px in self.row(y).chunks_exact(self.bytes_per_pixel) {
                let [r, g, b] = self.channels.map(|c| px[c]);
                out.extend_from_slice(&[r, g, b, 255]);
            }
        }
        out
    }

    /// The pixels as an [`RgbFrame`] (no copy when decoding made packed RGB).
    #[must_use]
    pub fn into_frame(self) -> RgbFrame {
        let (width, height) = (self.width(), self.height());
        let pixels = match self.data {
            Cow::Owned(mut data) if self.is_packed_rgb() => {
                data.truncate(self.width * self.height * 3);
                data
            }
            _ => self.to_rgb8(),
        };
        RgbFrame {
            width,
            height,
            pixels,
        }
    }

    fn is_packed_rgb(&self) -> bool {
        self.bytes_per_pixel == 3 && self.channels == [0, 1, 2] && self.step == self.width * 3
    }
}

impl PixelRows<'static> {
    /// The pixels of a compressed image: its JPEG or PNG decoded, once its
    /// header's size is known to be at most [`MAX_DECODED_PIXELS`].
    ///
    /// # Errors
    /// The data is neither JPEG nor PNG (or is `compressedDepth`), its
    /// header claims no pixels or too many, or it does not decode.
    pub fn of_compressed(image: &CompressedImage) -> Result<Self, FrameError> {
        let problem = |problem: String| FrameError::Compressed {
            format: image.format.clone(),
            problem,
        };
        if image.format.contains("compressedDepth") {
            return Err(problem(
                "is compressedDepth (the depth transport), which selfsense does not decode; record the raw depth image topic instead".to_owned(),
            ));
        }
        let Ok(codec @ (image::ImageFormat::Jpeg | image::ImageFormat::Png)) =
            image::guess_format(&image.data)
        else {
            return Err(problem(
                "is neither JPEG nor PNG (its first bytes are no JPEG or PNG signature)".to_owned(),
            ));
        };
        let mut reader = image::ImageReader::with_format(Cursor::new(&image.data[..]), codec);
        // The header alone is read here: nothing of the frame's size is
        // allocated until its size has been checked.
        reader.limits(decode_limits());
        let mut decoder = reader
            .into_decoder()
            .map_err(|e| problem(format!("has an unreadable header: {e}")))?;
        let (width, height) = image::ImageDecoder::dimensions(&decoder);
        if width == 0 || height == 0 {
            return Err(FrameError::Empty { width, height });
        }
        if u64::from(width) * u64::from(height) > MAX_DECODED_PIXELS {
            return Err(FrameError::TooLarge { width, height });
        }
        image::ImageDecoder::set_limits(&mut decoder, decode_limits())
            .map_err(|e| problem(format!("cannot be decoded within the limits: {e}")))?;
        let decoded = image::DynamicImage::from_decoder(decoder)
            .map_err(|e| problem(format!("does not decode: {e}")))?;
        let (w, h) = (width as usize, height as usize);
        Ok(match decoded {
            image::DynamicImage::ImageLuma8(grey) => Self {
                width: w,
                height: h,
                step: w,
                bytes_per_pixel: 1,
                channels: [0, 0, 0],
                data: Cow::Owned(grey.into_raw()),
            },
            image::DynamicImage::ImageLuma16(grey) => {
                let values = grey.as_raw();
                let depth = image
                    .format
                    .split(';')
                    .next()
                    .and_then(|name| PixelEncoding::parse(name.trim()))
                    .is_some_and(PixelEncoding::is_depth);
                if depth {
                    Self::grey(
                        w,
                        h,
                        stretch(w, h, |x, y| {
                            let v = values[y * w + x];
                            (v != 0).then_some(f64::from(v))
                        }),
                    )
                } else {
                    let grey: Vec<u8> = values.iter().map(|&v| full_scale(v)).collect();
                    Self::grey(w, h, grey)
                }
            }
            image::DynamicImage::ImageRgba8(rgba) => Self {
                width: w,
                height: h,
                step: w * 4,
                bytes_per_pixel: 4,
                channels: [0, 1, 2],
                data: Cow::Owned(rgba.into_raw()),
            },
            other => Self::rgb(w, h, other.into_rgb8().into_raw()),
        })
    }
}

/// What a decoder may allocate: the largest frame, at 8 bytes a pixel
/// (16-bit RGBA), and no side longer than a frame could be.
fn decode_limits() -> image::Limits {
    let mut limits = image::Limits::default();
    limits.max_alloc = Some(MAX_DECODED_PIXELS * 8);
    limits.max_image_width = Some(MAX_DECODED_PIXELS as u32);
    limits.max_image_height = Some(MAX_DECODED_PIXELS as u32);
    limits
}

/// A 16-bit value scaled from its full range: `round(v × 255 / 65535)`.
fn full_scale(v: u16) -> u8 {
    ((u32::from(v) * 255 + 32_767) / 65_535) as u8
}

/// Depth stretched over the frame's valid values (`value` gives `None`
/// for an invalid one), as the module's rule says.
fn stretch(width: usize, height: usize, value: impl Fn(usize, usize) -> Option<f64>) -> Vec<u8> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for y in 0..height {
        for x in 0..width {
            if let Some(v) = value(x, y) {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
    }
    let span = hi - lo;
    let mut out = Vec::with_capacity(width * height);
    for y in 0..height {
        for x in 0..width {
            out.push(match value(x, y) {
                None => 0,
                Some(v) => {
                    let t = if span > 0.0 { (v - lo) / span } else { 1.0 };
                    1 + (254.0 * t).round() as u8
                }
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn raw(width: u32, height: u32, encoding: &str, big: bool, step: u32, data: Vec<u8>) -> Image {
        Image {
            width,
            height,
            encoding: encoding.to_owned(),
            is_bigendian: u8::from(big),
            step,
            data,
            ..Image::default()
        }
    }

    fn rgb(image: Image) -> Vec<u8> {
        decode_rgb(&ImageMessage::Raw(image)).unwrap().pixels
    }

    #[test]
    fn eight_bit_encodings_are_reordered_and_alpha_dropped() {
        let px = [10u8, 20, 30, 40];
        assert_eq!(rgb(raw(1, 1, "bgra8", false, 4, px.to_vec())), [30, 20, 10]);
        assert_eq!(rgb(raw(1, 1, "rgba8", false, 4, px.to_vec())), [10, 20, 30]);
        assert_eq!(
            rgb(raw(1, 1, "bgr8", false, 3, px[..3].to_vec())),
            [30, 20, 10]
        );
        assert_eq!(
            rgb(raw(1, 1, "rgb8", false, 3, px[..3].to_vec())),
            [10, 20, 30]
        );
        assert_eq!(rgb(raw(1, 1, "mono8", false, 1, vec![7])), [7, 7, 7]);
        assert_eq!(rgb(raw(1, 1, "8UC1", false, 1, vec![9])), [9, 9, 9]);
    }

    #[test]
    fn padded_rows_are_read_by_their_step() {
        // 2×2 rgb8 with 2 bytes of padding after each row (step 8).
        let data = vec![
            1, 2, 3, 4, 5, 6, 0xEE, 0xEE, 7, 8, 9, 10, 11, 12, 0xEE, 0xEE,
        ];
        let image = raw(2, 2, "rgb8", false, 8, data);
        assert_eq!(rgb(image.clone()), (1..=12).collect::<Vec<u8>>());
        let rows = PixelRows::of_image(&image).unwrap();
        assert!(
            matches!(rows.data, Cow::Borrowed(_)),
            "8-bit rows are not copied"
        );
        assert_eq!(rows.row(1), &[7, 8, 9, 10, 11, 12]);
        // mono16 with padding too: one 2-byte value, 2 bytes of padding.
        let image = raw(1, 2, "mono16", false, 4, vec![0xFF, 0xFF, 9, 9, 0, 0, 9, 9]);
        assert_eq!(rgb(image), [255, 255, 255, 0, 0, 0]);
    }

    #[test]
    fn sixteen_bit_values_honour_their_byte_order_and_full_scale() {
        // 0x0101 = 257 → 1 in either order; 0x8000 → 128 (little-endian
        // bytes 00 80), 0x0080 → 0 read the other way.
        let little = raw(2, 1, "mono16", false, 4, vec![0x01, 0x01, 0x00, 0x80]);
        assert_eq!(rgb(little), [1, 1, 1, 128, 128, 128]);
        let big = raw(2, 1, "mono16", true, 4, vec![0x01, 0x01, 0x00, 0x80]);
        assert_eq!(rgb(big), [1, 1, 1, 0, 0, 0]);
        // bgr16, big-endian: blue 0xFFFF, green 0x0000, red 0x8080.
        let bgr = raw(1, 1, "bgr16", true, 6, vec![0xFF, 0xFF, 0, 0, 0x80, 0x80]);
        assert_eq!(rgb(bgr), [128, 0, 255]);
        let rgba = raw(1, 1, "rgba16", false, 8, vec![0, 0, 0xFF, 0xFF, 0, 0, 1, 2]);
        assert_eq!(rgb(rgba), [0, 255, 0]);
    }

    #[test]
    fn depth16_is_stretched_over_its_readings_with_zero_black() {
        // Big-endian millimetres: none, 1000, 2000, 3000.
        let data = [0u16, 1000, 2000, 3000]
            .iter()
            .flat_map(|v| v.to_be_bytes())
            .collect();
        let out = rgb(raw(4, 1, "16UC1", true, 8, data));
        let grey: Vec<u8> = out.chunks(3).map(|p| p[0]).collect();
        assert_eq!(grey, [0, 1, 128, 255]);
        // The same values little-endian, read as big-endian, give another
        // picture: the flag is honoured.
        let data: Vec<u8> = [0u16, 1000, 2000, 3000]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let little = rgb(raw(4, 1, "16UC1", false, 8, data.clone()));
        assert_eq!(little, out);
        assert_ne!(rgb(raw(4, 1, "16UC1", true, 8, data)), out);
        // One reading only: 255.
        let flat = rgb(raw(2, 1, "16UC1", false, 4, vec![0, 0, 5, 0]));
        assert_eq!(flat, [0, 0, 0, 255, 255, 255]);
    }

    #[test]
    fn float_depth_leaves_nan_and_infinity_black() {
        let values = [f32::NAN, 0.5, 1.5, f32::INFINITY, 2.5, f32::NEG_INFINITY];
        let data: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let out = rgb(raw(6, 1, "32FC1", false, 24, data));
        let grey: Vec<u8> = out.chunks(3).map(|p| p[0]).collect();
        assert_eq!(grey, [0, 1, 128, 0, 255, 0]);
        let big: Vec<u8> = values.iter().flat_map(|v| v.to_be_bytes()).collect();
        assert_eq!(rgb(raw(6, 1, "32FC1", true, 24, big)), out);
        // No reading at all: black, not an error.
        let none: Vec<u8> = [f32::NAN; 2].iter().flat_map(|v| v.to_le_bytes()).collect();
        assert_eq!(rgb(raw(2, 1, "32FC1", false, 8, none)), [0; 6]);
    }

    #[test]
    fn short_data_unknown_encodings_and_empty_images_are_errors() {
        let short = raw(2, 2, "16UC1", false, 4, vec![0; 7]);
        let err = decode_rgb(&ImageMessage::Raw(short))
            .unwrap_err()
            .to_string();
        assert!(err.contains("7 data bytes for 2 rows of 4 bytes"), "{err}");
        let narrow = raw(2, 1, "32FC1", false, 4, vec![0; 8]);
        assert!(decode_rgb(&ImageMessage::Raw(narrow)).is_err());
        for encoding in ["8UC3", "yuv422", "bayer_rggb8", "64FC1"] {
            let err = decode_rgb(&ImageMessage::Raw(raw(
                1,
                1,
                encoding,
                false,
                8,
                vec![0; 8],
            )))
            .unwrap_err()
            .to_string();
            assert!(
                err.contains("unknown image encoding") && err.contains("16UC1"),
                "{err}"
            );
        }
        assert!(decode_rgb(&ImageMessage::Raw(raw(0, 1, "rgb8", false, 0, vec![]))).is_err());
        // What validation accepts, the recorder stores.
        for encoding in ["mono16", "16UC1", "32FC1", "rgb16"] {
            let e = PixelEncoding::parse(encoding).unwrap();
            let step = e.bytes_per_pixel() as u32;
            assert!(
                raw(1, 1, encoding, false, step, vec![0; step as usize])
                    .validate()
                    .is_ok()
            );
        }
    }

    fn encoded(image: &image::DynamicImage, codec: image::ImageFormat) -> Vec<u8> {
        let mut out = Cursor::new(Vec::new());
        image.write_to(&mut out, codec).unwrap();
        out.into_inner()
    }

    fn compressed(format: &str, data: Vec<u8>) -> ImageMessage {
        ImageMessage::Compressed(CompressedImage {
            format: format.to_owned(),
            data,
            ..CompressedImage::default()
        })
    }

    /// A 16×8 picture: red rising left to right, green down, blue 90.
    fn picture() -> image::RgbImage {
        image::RgbImage::from_fn(16, 8, |x, y| {
            image::Rgb([(x * 16) as u8, (y * 32) as u8, 90])
        })
    }

    #[test]
    fn png_round_trips_exactly_in_colour_grey_and_sixteen_bit() {
        let picture = picture();
        let png = encoded(&picture.clone().into(), image::ImageFormat::Png);
        let frame = decode_rgb(&compressed("rgb8; png compressed rgb8", png)).unwrap();
        assert_eq!((frame.width, frame.height), (16, 8));
        assert_eq!(frame.pixels, picture.into_raw());

        let rgba = image::RgbaImage::from_pixel(2, 1, image::Rgba([1, 2, 3, 4]));
        let png = encoded(&rgba.into(), image::ImageFormat::Png);
        assert_eq!(
            decode_rgb(&compressed("png", png)).unwrap().pixels,
            [1, 2, 3, 1, 2, 3]
        );

        let grey = image::GrayImage::from_raw(2, 1, vec![5, 250]).unwrap();
        let png = encoded(&grey.into(), image::ImageFormat::Png);
        assert_eq!(
            decode_rgb(&compressed("mono8; png", png)).unwrap().pixels,
            [5, 5, 5, 250, 250, 250]
        );

        // 16-bit grey: mono16's fixed scale, or depth's stretch for 16UC1.
        let values =
            image::ImageBuffer::<image::Luma<u16>, _>::from_raw(3, 1, vec![0u16, 1000, 65535])
                .unwrap();
        let png = encoded(&values.into(), image::ImageFormat::Png);
        let mono = decode_rgb(&compressed("mono16; png compressed mono16", png.clone())).unwrap();
        assert_eq!(mono.pixels, [0, 0, 0, 4, 4, 4, 255, 255, 255]);
        let depth = decode_rgb(&compressed("16UC1; png compressed 16UC1", png)).unwrap();
        assert_eq!(depth.pixels, [0, 0, 0, 1, 1, 1, 255, 255, 255]);
    }

    #[test]
    fn jpeg_round_trips_within_its_loss() {
        let picture = picture();
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 95)
            .encode_image(&picture)
            .unwrap();
        let frame = decode_rgb(&compressed("bgr8; jpeg compressed bgr8", jpeg)).unwrap();
        assert_eq!((frame.width, frame.height), (16, 8));
        let worst = frame
            .pixels
            .iter()
            .zip(picture.as_raw())
            .map(|(a, b)| a.abs_diff(*b))
            .max()
            .unwrap();
        assert!(worst <= 24, "JPEG at quality 95 differs by {worst}");
        // Colours are not swapped: red rises to the right.
        let red = |x: usize| frame.pixels[x * 3];
        assert!(red(15) > red(0) + 150);
    }

    /// A 16×16 JPEG whose frame header (SOF0) then claims `width × height`.
    fn jpeg_claiming(width: u16, height: u16) -> Vec<u8> {
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 80)
            .encode_image(&image::RgbImage::new(16, 16))
            .unwrap();
        let sof = jpeg.windows(2).position(|w| w == [0xFF, 0xC0]).unwrap();
        // Marker, length (2), precision (1), height (2), width (2).
        jpeg[sof + 5..sof + 7].copy_from_slice(&height.to_be_bytes());
        jpeg[sof + 7..sof + 9].copy_from_slice(&width.to_be_bytes());
        jpeg
    }

    #[test]
    fn a_huge_claimed_size_is_refused_from_the_header() {
        // 60000 × 60000 × 3 bytes would be 10.8 GB: refused as too large,
        // the check made on the header before any pixel is decoded.
        let err = decode_rgb(&compressed("jpeg", jpeg_claiming(60_000, 60_000))).unwrap_err();
        assert_eq!(
            err,
            FrameError::TooLarge {
                width: 60_000,
                height: 60_000
            }
        );
        assert!(err.to_string().contains("60000×60000"), "{err}");
        // A PNG whose header (CRC recomputed) claims the same.
        let mut png = encoded(&image::RgbImage::new(4, 4).into(), image::ImageFormat::Png);
        // Signature (8), length (4), "IHDR", width, height, 5 bytes, CRC.
        png[16..20].copy_from_slice(&60_000u32.to_be_bytes());
        png[20..24].copy_from_slice(&60_000u32.to_be_bytes());
        let crc = crc32fast::hash(&png[12..29]);
        png[29..33].copy_from_slice(&crc.to_be_bytes());
        let err = decode_rgb(&compressed("png", png)).unwrap_err();
        assert_eq!(
            err,
            FrameError::TooLarge {
                width: 60_000,
                height: 60_000
            }
        );
    }

    #[test]
    fn other_codecs_garbage_and_compressed_depth_are_errors() {
        let err = decode_rgb(&compressed("jpeg", b"not an image at all".to_vec()))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("\"jpeg\" data is neither JPEG nor PNG"),
            "{err}"
        );
        let mut cut = jpeg_claiming(16, 16);
        cut.truncate(40);
        assert!(decode_rgb(&compressed("jpeg", cut)).is_err());
        let err = decode_rgb(&compressed("16UC1; compressedDepth png", vec![0; 40]))
            .unwrap_err()
            .to_string();
        assert!(err.contains("compressedDepth"), "{err}");
        assert!(decode_rgb(&compressed("png", Vec::new())).is_err());
    }

    #[test]
    fn messages_decode_by_their_schema() {
        let image = raw(1, 1, "mono8", false, 1, vec![3]);
        let message = ImageMessage::from_cdr(Image::TYPE_NAME, &image.to_cdr()).unwrap();
        assert_eq!(message, ImageMessage::Raw(image));
        let c = CompressedImage {
            header: Header::new(42, "cam"),
            format: "png".into(),
            data: vec![1, 2],
        };
        let message = ImageMessage::from_cdr(CompressedImage::TYPE_NAME, &c.to_cdr()).unwrap();
        assert_eq!(message.stamp_nanos(), 42);
        assert!(ImageMessage::is_image_type(CompressedImage::TYPE_NAME));
        assert!(matches!(
            ImageMessage::from_cdr("sensor_msgs/msg/JointState", &[]),
            Err(FrameError::NotAnImage(_))
        ));
        assert!(matches!(
            ImageMessage::from_cdr(Image::TYPE_NAME, &[0, 1, 0, 0, 1]),
            Err(FrameError::Cdr(_))
        ));
    }
}
