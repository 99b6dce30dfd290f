//! # selfsense-labeler
//!
//! Labels every synchronised sample of a session as *self* (the robot's
//! arms are in view) or *environment*, keeps them in a sidecar beside the
//! recording, and builds the paper's datasets.
//!
//! * [`auto`]: the automatic labeller — the sample's joint positions through
//!   Baxter's forward kinematics and the recorded camera model give each
//!   arm's and gripper's coverage of the image;
//! * [`store`]: [`store::LabelStore`], an append-only journal beside the
//!   session (`NAME.mcap.labels.ndjson`): every change kept with its
//!   provenance and time, undo and redo, atomic appends;
//! * [`exchange`]: CSV and NDJSON import and export;
//! * [`dataset`]: the dataset builder and reader; [`cases`]: its two
//!   mechanics of the confounding cases; [`kinematic`]: the labeller's
//!   decision on any proprioception; [`proprio`]: the 51
//!   proprioception values per sample, their layout defined once;
//!   [`input`]: one sample made into a network's input;
//! * [`ui`]: the keyboard-first review window (egui), `selfsense label SESSION`.
//!
//! ```no_run
//! use selfsense_labeler::{auto, store::LabelStore};
//! # fn main() -> Result<(), selfsense_labeler::Error> {
//! let session = std::path::Path::new("session.mcap");
//! let report = auto::auto_label(session, &auto::AutoConfig::default())?;
//! let mut store = LabelStore::open_for(session)?;
//! store.apply(report.change())?;
//! println!("{} samples labelled", store.current().len());
//! # Ok(()) }
//! ```

pub mod auto;
pub mod cases;
pub mod dataset;
pub mod error;
pub mod exchange;
pub mod input;
pub mod kinematic;
pub mod label;
pub mod proprio;
pub mod resize;
pub mod store;
pub mod ui;

pub use error::{Error, Result};
pub use label::{Label, Provenance, Tag};
