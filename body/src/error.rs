//! The body's one error: a description (robot, camera) that does not hold.

/// Why a robot or camera description was refused.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A data file in `assets/` (robot, camera), or one given in its place,
    /// is invalid.
    #[error("invalid asset {name}: {problem}")]
    Asset {
        /// The asset's name.
        name: String,
        /// What is wrong.
        problem: String,
    },
}

/// The body's result.
pub type Result<T> = std::result::Result<T, Error>;
