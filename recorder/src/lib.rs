//! # selfsense-recorder
//!
//! The first stage of selfsense: what a Baxter robot sees through its ZED
//! camera and feels through its joints, stored as rosbag2-compatible MCAP.
//!
//! * [`ros2msg`]: the ROS 2 message types of a session (`sensor_msgs/Image`,
//!   `CameraInfo`, `JointState`, …) with CDR (de)serialisers and their
//!   `.msg` definitions;
//! * [`session`]: [`session::SessionWriter`] writes a session file,
//!   [`session::SessionReader`] streams it back in bounded memory;
//! * [`topics`]: topic names and metadata keys;
//! * [`tuning`]: allocator and thread-priority settings that keep the DDS
//!   receive thread fed on a busy machine.
//!
//! ```
//! use selfsense_recorder::ros2msg::{Header, JointState};
//! use selfsense_recorder::session::{SessionClass, SessionDescription, SessionReader, SessionWriter, WriterOptions};
//! use selfsense_recorder::topics;
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let dir = std::env::temp_dir().join(format!("selfsense-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir)?;
//! let path = dir.join("session.mcap");
//! # let _ = std::fs::remove_file(&path);
//! let description = SessionDescription::new("in_lab", SessionClass::SelfInView);
//! let mut writer = SessionWriter::create(&path, &description, &WriterOptions::default())?;
//! let joints = JointState {
//!     header: Header::new(1_000_000_000, ""),
//!     name: vec!["head_pan".into()],
//!     position: vec![0.1],
//!     velocity: vec![0.0],
//!     effort: vec![0.0],
//! };
//! writer.write(topics::JOINT_STATES, &joints, 1_000_500_000)?;
//! writer.finish()?;
//!
//! let mut reader = SessionReader::open(&path)?;
//! assert_eq!(reader.require_description()?.scene, "in_lab");
//! let message = reader.next().expect("one message")?;
//! assert_eq!(message.decode::<JointState>()?, joints);
//! # std::fs::remove_dir_all(&dir)?;
//! # Ok(())
//! # }
//! ```

#![cfg_attr(
    test,
    allow(
        clippy::naive_bytecount,
        clippy::float_cmp,
        clippy::type_complexity,
        clippy::unreadable_literal,
        reason = "test code favours plain arithmetic and literal figures"
    )
)]

pub mod error;
pub mod record;
pub mod ros2;
pub mod ros2msg;
pub mod session;
pub mod sim;
pub mod topics;
pub mod tuning;

pub use error::{Error, Result};
