//! # selfsense-import
//!
//! Recordings that selfsense did not write, turned into sessions exactly as
//! `selfsense record` writes them: the recording is read, never changed,
//! and the session is written beside a temporary name and renamed only
//! when complete.
//!
//! * [`bag`]: what every source offers — its topics (ROS 2 type names, how
//!   payloads are serialised, definitions) and its messages in file order;
//! * [`ros1`]: ROS 1 bags (format 2.0), and ROS 1 payloads turned into CDR
//!   from the connection's own message definition;
//! * [`rosbag2`]: rosbag2 bag directories (`metadata.yaml` with MCAP or
//!   sqlite3 files) and bare rosbag2 MCAP files;
//! * [`presets`]: the known camera and robot set-ups, recognised from a
//!   recording's topics;
//! * [`session`]: [`session::import`] writes a session from any [`Bag`]
//!   through the recorder's own writer;
//! * [`calibration`]: a camera's calibration from a ROS calibration YAML
//!   file or pinhole intrinsics, for recordings without one;
//! * [`reference`](mod@reference): the paper authors' own data layout (image files, YAML
//!   joint states, `me`/`env` folders) as labelled sessions.
//!
//! ```no_run
//! use selfsense_import::{ImportConfig, import};
//! use selfsense_recorder::session::{SessionClass, SessionDescription};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let mut bag = selfsense_import::open(std::path::Path::new("run1.bag"))?;
//! println!("{}: {} topics", bag.format(), bag.topics().len());
//! let config = ImportConfig::new(
//!     "run1.session.mcap".into(),
//!     SessionDescription::new("lab_bench", SessionClass::SelfInView),
//! );
//! let report = import(bag.as_mut(), &config, &mut |_bytes_read| {})?;
//! println!("{} synchronised samples", report.status.samples);
//! # Ok(())
//! # }
//! ```

#![cfg_attr(
    test,
    allow(
        clippy::float_cmp,
        reason = "test code compares values read back with those written"
    )
)]

pub mod bag;
pub mod calibration;
pub mod error;
pub mod presets;
pub mod reference;
pub mod ros1;
pub mod rosbag2;
pub mod session;

pub use bag::{Bag, Message, Serialization, Topic};
pub use error::{Error, Result};
pub use session::{ImportConfig, ImportReport, import};

/// Opens any recording the importer reads, by what it is: a directory is a
/// rosbag2 bag, a file starting with `#ROSBAG V2.0` a ROS 1 bag, one with
/// MCAP's magic a bare rosbag2 MCAP file.
pub fn open(path: &std::path::Path) -> Result<Box<dyn Bag>> {
    if path.is_dir() {
        return Ok(Box::new(rosbag2::Rosbag2Bag::open(path)?));
    }
    if ros1::is_ros1_bag(path) {
        return Ok(Box::new(ros1::Ros1Bag::open(path)?));
    }
    let mut magic = [0_u8; 8];
    let read = std::fs::File::open(path)
        .and_then(|mut f| std::io::Read::read(&mut f, &mut magic))
        .map_err(|e| Error::io("opening", path, e))?;
    if read == magic.len() && &magic == b"\x89MCAP0\r\n" {
        return Ok(Box::new(rosbag2::Rosbag2Bag::open(path)?));
    }
    if magic.starts_with(b"SQLite") {
        return Err(Error::input(
            path,
            "is a sqlite3 file: import its bag directory (the one holding metadata.yaml) instead",
        ));
    }
    Err(Error::input(
        path,
        "is neither a ROS 1 bag (it does not start with #ROSBAG V2.0), a rosbag2 bag directory nor an MCAP file; check the path",
    ))
}
