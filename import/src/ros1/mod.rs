//! ROS 1 bags (format 2.0) and ROS 1 payloads turned into ROS 2 CDR.
//!
//! * [`Ros1Bag`] implements [`crate::Bag`] for a `.bag` file: its topics
//!   (connections on one topic merged, types in ROS 2's form, payloads
//!   [`crate::Serialization::Ros1`], definitions as the connections carry
//!   them) and its messages, chunk by chunk in file order. The bag's
//!   framing is checked here first; a bag that was not closed or was cut
//!   short is refused with the advice to run `rosbag reindex`.
//! * [`Ros1ToCdr`] converts one type's payloads to CDR, driven by the
//!   connection's own `message_definition`, and gives the ROS 2 type name
//!   and schema a session stores.
//!
//! ```no_run
//! use std::path::Path;
//! use selfsense_import::{Bag, ros1::{Ros1Bag, Ros1ToCdr}};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let mut bag = Ros1Bag::open(Path::new("baxter.bag"))?;
//! let converters = bag
//!     .topics()
//!     .iter()
//!     .map(|t| Ros1ToCdr::new(&t.type_name, &t.definition))
//!     .collect::<Result<Vec<_>, _>>()?;
//! let wanted = vec![true; bag.topics().len()];
//! bag.read(&wanted, &mut |message| {
//!     let cdr = converters[message.topic].convert(message.data);
//!     # drop(cdr);
//!     Ok(())
//! })?;
//! # Ok(()) }
//! ```

mod bag;
mod convert;
mod definition;
mod file;

use std::io::Read;
use std::path::Path;

pub use bag::Ros1Bag;
pub use convert::Ros1ToCdr;

/// Whether the file at `path` starts like a ROS 1 bag (`#ROSBAG V`, any
/// format version: [`Ros1Bag::open`] then says when the version is not 2.0).
#[must_use]
pub fn is_ros1_bag(path: &Path) -> bool {
    let mut start = [0; file::ANY_VERSION_PREFIX.len()];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut start))
        .is_ok()
        && start == file::ANY_VERSION_PREFIX
}
