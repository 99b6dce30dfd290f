//! `sensor_msgs/msg/CompressedImage`.

use crate::ros2msg::{CdrError, CdrReader, CdrWriter, HEADER_DEPENDENCIES, Header, RosMessage};

/// A compressed image (JPEG or PNG).
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct CompressedImage {
    /// Capture stamp and camera frame.
    pub header: Header,
    /// Codec, e.g. `jpeg`, `png`, or the `image_transport` form `bgr8; jpeg compressed bgr8`.
    pub format: String,
    /// The encoded bytes.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

impl RosMessage for CompressedImage {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/CompressedImage";
    const DEFINITION: &'static str =
        include_str!("../../../../assets/msg/sensor_msgs/msg/CompressedImage.msg");
    const DEPENDENCIES: &'static [(&'static str, &'static str)] = &HEADER_DEPENDENCIES;

    fn stamp_nanos(&self) -> u64 {
        self.header.stamp.as_nanos()
    }

    fn encode_fields(&self, w: &mut CdrWriter) {
        self.header.encode(w);
        w.string(&self.format);
        w.bytes(&self.data);
    }

    fn decode_fields(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::decode(r)?,
            format: r.string()?,
            data: r.bytes()?,
        })
    }
}
