//! `std_msgs/msg/Header`.

use crate::ros2msg::{CdrError, CdrReader, CdrWriter, Time};

/// Definition text of `std_msgs/msg/Header`.
pub const HEADER_DEFINITION: &str = include_str!("../../../../assets/msg/std_msgs/msg/Header.msg");

/// Stamp and frame of a message.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Header {
    /// When the data was captured.
    pub stamp: Time,
    /// The coordinate frame the data is expressed in.
    pub frame_id: String,
}

impl Header {
    /// A header stamped `stamp_nanos` in `frame_id`.
    #[must_use]
    pub fn new(stamp_nanos: u64, frame_id: &str) -> Self {
        Self {
            stamp: Time::from_nanos(stamp_nanos),
            frame_id: frame_id.to_owned(),
        }
    }

    pub(crate) fn encode(&self, w: &mut CdrWriter) {
        self.stamp.encode(w);
        w.string(&self.frame_id);
    }

    pub(crate) fn decode(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self {
            stamp: Time::decode(r)?,
            frame_id: r.string()?,
        })
    }
}
