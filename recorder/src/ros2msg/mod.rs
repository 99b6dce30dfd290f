//! ROS 2 message types that a session holds, with their CDR (de)serialisers
//! and `.msg` definitions (kept in `assets/msg/`), laid out by package.
//!
//! Every type implements [`RosMessage`]: its rosbag2 type name, its definition
//! text with dependencies in rosbag2's concatenated form, and CDR encode and
//! decode. Payloads are little-endian CDR with the encapsulation header.

pub mod builtin_interfaces;
pub mod cdr;
pub mod selfsense_msgs;
pub mod sensor_msgs;
pub mod std_msgs;

pub use builtin_interfaces::Time;
pub use cdr::{CdrReader, CdrWriter};
pub use selfsense_msgs::{GroundTruth, SyncedSample};
pub use sensor_msgs::{
    CameraInfo, CompressedImage, EncodedImage, Image, JointState, RegionOfInterest,
};
pub use std_msgs::Header;

/// Why a CDR payload could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CdrError {
    /// The payload ended before a field did.
    #[error("payload truncated: needed {needed} more bytes at offset {at}")]
    Truncated {
        /// Bytes the next field needed.
        needed: usize,
        /// Offset into the payload, header included.
        at: usize,
    },
    /// A sequence or string length larger than the payload could hold.
    #[error("sequence length {len} at offset {at} exceeds the payload")]
    LengthOverflow {
        /// The length read.
        len: usize,
        /// Offset into the payload, header included.
        at: usize,
    },
    /// A string that is not UTF-8.
    #[error("string at offset {at} is not valid UTF-8")]
    InvalidUtf8 {
        /// Offset into the payload, header included.
        at: usize,
    },
    /// An encapsulation header other than plain CDR.
    #[error("unsupported CDR encapsulation header {0:02x?} (expected plain CDR)")]
    Encapsulation([u8; 4]),
    /// Decoded, but the fields contradict each other.
    #[error("inconsistent message: {0}")]
    Inconsistent(String),
}

/// A ROS 2 message type stored in sessions.
pub trait RosMessage: Sized {
    /// rosbag2's schema name, e.g. `sensor_msgs/msg/Image`.
    const TYPE_NAME: &'static str;
    /// The type's own `.msg` text.
    const DEFINITION: &'static str;
    /// Definitions this type refers to, as `(name, text)`, dependencies
    /// before dependents, names as they appear in the text (`std_msgs/Header`).
    const DEPENDENCIES: &'static [(&'static str, &'static str)];

    /// The message's header stamp in nanoseconds (MCAP's publish time).
    fn stamp_nanos(&self) -> u64;

    /// Writes the fields into `w`.
    fn encode_fields(&self, w: &mut CdrWriter);
    /// Reads the fields from `r`.
    fn decode_fields(r: &mut CdrReader<'_>) -> Result<Self, CdrError>;

    /// The full CDR payload, encapsulation header included.
    fn to_cdr(&self) -> Vec<u8> {
        let mut w = CdrWriter::default();
        self.encode_fields(&mut w);
        w.into_bytes()
    }

    /// Decodes a full CDR payload.
    fn from_cdr(payload: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(payload)?;
        Self::decode_fields(&mut r)
    }

    /// The schema data rosbag2 stores: the definition, then each dependency
    /// after a line of 80 `=` and a `MSG: name` line.
    #[must_use]
    fn schema_text() -> String {
        concatenated_definition(Self::DEFINITION, Self::DEPENDENCIES)
    }
}

/// The separator rosbag2 puts between concatenated definitions.
const DEFINITION_SEPARATOR: &str =
    "================================================================================";

fn concatenated_definition(definition: &str, dependencies: &[(&str, &str)]) -> String {
    let mut out = definition.trim_end().to_owned();
    out.push('\n');
    for (name, text) in dependencies {
        out.push_str(DEFINITION_SEPARATOR);
        out.push_str("\nMSG: ");
        out.push_str(name);
        out.push('\n');
        out.push_str(text.trim_end());
        out.push('\n');
    }
    out
}

/// `(name, text)` of `std_msgs/Header` and what it needs.
pub(crate) const HEADER_DEPENDENCIES: [(&str, &str); 2] = [
    ("std_msgs/Header", std_msgs::HEADER_DEFINITION),
    (
        "builtin_interfaces/Time",
        builtin_interfaces::TIME_DEFINITION,
    ),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schema_text_has_rosbag2_layout() {
        let text = Image::schema_text();
        assert!(text.starts_with("# An uncompressed image"));
        let sections: Vec<&str> = text.split(DEFINITION_SEPARATOR).collect();
        assert_eq!(sections.len(), 3);
        assert!(sections[1].starts_with("\nMSG: std_msgs/Header\n"));
        assert!(sections[2].starts_with("\nMSG: builtin_interfaces/Time\n"));
        assert!(sections[2].contains("uint32 nanosec"));
    }

    #[test]
    fn camera_info_schema_includes_region_of_interest() {
        let text = CameraInfo::schema_text();
        assert!(text.contains("MSG: sensor_msgs/RegionOfInterest\n"));
        assert!(text.contains("float64[12] p"));
    }
}
