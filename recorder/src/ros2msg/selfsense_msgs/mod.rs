//! `selfsense_msgs` package: our own channels, as ROS 2 messages so that
//! every channel of a session decodes with stock ROS tooling.

mod ground_truth;
mod synced_sample;

pub use ground_truth::GroundTruth;
pub use synced_sample::SyncedSample;
