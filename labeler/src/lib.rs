//! # selfsense-labeler
//!
//! Self/environment labels for the synchronised samples of a session, the
//! label store, the paper's confounding pairs and the dataset builder
//! (issue 5). Not built yet: this crate only fixes its place in the
//! dependency chain (app → model → labeler → recorder).

use selfsense_recorder as _;
