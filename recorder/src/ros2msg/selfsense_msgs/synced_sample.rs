//! `selfsense_msgs/msg/SyncedSample`.

use crate::ros2msg::{CdrError, CdrReader, CdrWriter, HEADER_DEPENDENCIES, Header, RosMessage};

/// An image message paired with the nearest full joint-state message.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct SyncedSample {
    /// Stamp of the image; frame of the camera.
    pub header: Header,
    /// Topic of the image message.
    pub image_topic: String,
    /// MCAP sequence number of the image message on its channel.
    pub image_sequence: u32,
    /// Receive time of the image message.
    pub image_log_time: u64,
    /// Topic of the joint-state message.
    pub joint_topic: String,
    /// MCAP sequence number of the joint-state message on its channel.
    pub joint_sequence: u32,
    /// Receive time of the joint-state message.
    pub joint_log_time: u64,
    /// Joint-state stamp minus image stamp.
    pub skew_nanos: i64,
}

impl RosMessage for SyncedSample {
    const TYPE_NAME: &'static str = "selfsense_msgs/msg/SyncedSample";
    const DEFINITION: &'static str =
        include_str!("../../../../assets/msg/selfsense_msgs/msg/SyncedSample.msg");
    const DEPENDENCIES: &'static [(&'static str, &'static str)] = &HEADER_DEPENDENCIES;

    fn stamp_nanos(&self) -> u64 {
        self.header.stamp.as_nanos()
    }

    fn encode_fields(&self, w: &mut CdrWriter) {
        self.header.encode(w);
        w.string(&self.image_topic);
        w.u32(self.image_sequence);
        w.u64(self.image_log_time);
        w.string(&self.joint_topic);
        w.u32(self.joint_sequence);
        w.u64(self.joint_log_time);
        w.i64(self.skew_nanos);
    }

    fn decode_fields(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::decode(r)?,
            image_topic: r.string()?,
            image_sequence: r.u32()?,
            image_log_time: r.u64()?,
            joint_topic: r.string()?,
            joint_sequence: r.u32()?,
            joint_log_time: r.u64()?,
            skew_nanos: r.i64()?,
        })
    }
}
