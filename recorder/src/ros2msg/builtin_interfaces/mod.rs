//! `builtin_interfaces` package.

mod time;

pub use time::{TIME_DEFINITION, Time};
