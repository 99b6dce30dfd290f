//! `selfsense_msgs/msg/GroundTruth`.

use crate::ros2msg::{CdrError, CdrReader, CdrWriter, HEADER_DEPENDENCIES, Header, RosMessage};

/// The simulator's truth about one rendered frame.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GroundTruth {
    /// Stamp of the frame; frame of the camera.
    pub header: Header,
    /// Topic of the image this truth belongs to.
    pub image_topic: String,
    /// MCAP sequence number of that image on its channel.
    pub image_sequence: u32,
    /// Robot part names.
    pub part: Vec<String>,
    /// Visible pixels of each part.
    pub visible_pixels: Vec<u32>,
    /// Visible pixels of each part over the image's pixel count.
    pub visible_fraction: Vec<f64>,
    /// Whether the robot's arms are in view.
    pub is_self: bool,
}

impl RosMessage for GroundTruth {
    const TYPE_NAME: &'static str = "selfsense_msgs/msg/GroundTruth";
    const DEFINITION: &'static str =
        include_str!("../../../../assets/msg/selfsense_msgs/msg/GroundTruth.msg");
    const DEPENDENCIES: &'static [(&'static str, &'static str)] = &HEADER_DEPENDENCIES;

    fn stamp_nanos(&self) -> u64 {
        self.header.stamp.as_nanos()
    }

    fn encode_fields(&self, w: &mut CdrWriter) {
        self.header.encode(w);
        w.string(&self.image_topic);
        w.u32(self.image_sequence);
        w.string_seq(&self.part);
        w.u32_seq(&self.visible_pixels);
        w.f64_seq(&self.visible_fraction);
        w.bool(self.is_self);
    }

    fn decode_fields(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::decode(r)?,
            image_topic: r.string()?,
            image_sequence: r.u32()?,
            part: r.string_seq()?,
            visible_pixels: r.u32_seq()?,
            visible_fraction: r.f64_seq()?,
            is_self: r.bool()?,
        })
    }
}
