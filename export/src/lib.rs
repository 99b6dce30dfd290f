//! # selfsense-export
//!
//! Sessions turned into other ecosystems' dataset formats, read through
//! the recorder's sample join and the labeller's label store (read-only),
//! never changing a session or its labels.
//!
//! - [`lerobot::export`]: labelled sessions as one LeRobot dataset, format
//!   v3.0 ([`lerobot::LeRobotConfig`] in, [`lerobot::LeRobotReport`] out):
//!   Parquet tables of the frames (joint states, labels, stamps) and the
//!   episodes, and the camera as H.264 MP4 video;
//! - [`video::VideoWriter`]: RGB frames to an H.264 MP4 file at a constant
//!   frame rate (OpenH264 built from source, no system codec);
//! - [`stats`]: the per-feature statistics LeRobot's `stats.json` holds.
//!
//! ```no_run
//! use selfsense_export::lerobot::{LeRobotConfig, export};
//!
//! # fn main() -> selfsense_export::Result<()> {
//! let sessions = vec!["a.mcap".into(), "b.mcap".into()];
//! let report = export(&sessions, "lerobot/".as_ref(), &LeRobotConfig::default(), &mut |_| {})?;
//! println!("{} frames at {} fps", report.frames(), report.fps);
//! # Ok(())
//! # }
//! ```

#![expect(
    clippy::doc_markdown,
    reason = "LeRobot and OpenH264 are product names, not code"
)]

pub mod error;
pub mod lerobot;
pub mod stats;
pub mod video;

pub use error::{Error, Result};
