//! `std_msgs` package.

mod header;

pub use header::{HEADER_DEFINITION, Header};
