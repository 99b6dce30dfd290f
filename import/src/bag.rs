//! What every recording source offers the importer.

use std::path::Path;

use crate::error::Result;

/// How a topic's payloads are serialised in the source.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Serialization {
    /// ROS 2's CDR (rosbag2), encapsulation header included.
    Cdr,
    /// ROS 1's serialisation (ROS 1 bags): little-endian, unaligned,
    /// `uint32` lengths.
    Ros1,
}

/// One topic of a recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topic {
    /// Its name, e.g. `/robot/joint_states`.
    pub name: String,
    /// Its type in ROS 2's form, e.g. `sensor_msgs/msg/Image` (a ROS 1
    /// bag's `sensor_msgs/Image` is rewritten).
    pub type_name: String,
    /// How its payloads are serialised.
    pub serialization: Serialization,
    /// The type's definition as the source stores it: a ROS 1 connection's
    /// `message_definition`, or a rosbag2 `ros2msg` schema; empty when the
    /// source has none (sqlite3 bags before ROS 2 Iron).
    pub definition: String,
    /// Messages on it, when the source's index says.
    pub messages: Option<u64>,
}

/// One message, borrowed from the source while it is visited.
#[derive(Debug, Clone, Copy)]
pub struct Message<'a> {
    /// Index of its topic in [`Bag::topics`].
    pub topic: usize,
    /// When it was recorded (the bag's receive time).
    pub log_time_nanos: u64,
    /// Its payload, serialised as its topic says.
    pub data: &'a [u8],
    /// Bytes of the source read so far (for progress), at most [`Bag::total_bytes`].
    pub bytes_read: u64,
}

/// A recording opened for import.
pub trait Bag {
    /// What the recording is, for messages: "ROS 1 bag", "rosbag2 bag (sqlite3)", ….
    fn format(&self) -> &'static str;

    /// The file or directory it was opened from.
    fn path(&self) -> &Path;

    /// Its topics, in a stable order.
    fn topics(&self) -> &[Topic];

    /// Bytes [`Bag::read`] goes through (the progress bar's length).
    fn total_bytes(&self) -> u64;

    /// Calls `visit` for every message on a topic whose entry in `wanted`
    /// is true (indexed like [`Bag::topics`]), in the source's order, and
    /// stops at the first error `visit` returns.
    fn read(
        &mut self,
        wanted: &[bool],
        visit: &mut dyn FnMut(Message<'_>) -> Result<()>,
    ) -> Result<()>;
}
