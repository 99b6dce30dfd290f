//! The model crate's error type.

use std::path::PathBuf;

/// Result alias for this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// What can go wrong training, evaluating or explaining.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The dataset could not be read.
    #[error(transparent)]
    Dataset(#[from] selfsense_labeler::Error),
    /// libtorch refused an operation. Only the first line of its message
    /// is shown: libtorch appends the C++ stack trace on the lines after
    /// it, which says nothing to a user (the error is not chained as a
    /// source, so `{:#}` does not print the trace either).
    #[error("libtorch: {}", torch_message(.0))]
    Torch(tch::TchError),
    /// A file could not be read or written.
    #[error("{action} failed ({source}): {}", path.display())]
    Io {
        /// What we were doing.
        action: &'static str,
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A checkpoint does not fit the network or is damaged.
    #[error("{problem}: {}", path.display())]
    Checkpoint {
        /// What is wrong and what to do.
        problem: String,
        /// The checkpoint.
        path: PathBuf,
    },
    /// The network gave, or training reached, NaN or infinite numbers.
    #[error("{0}")]
    NotFinite(String),
    /// A setting is out of range.
    #[error("{0}")]
    InvalidArgument(String),
    /// An allocation failed while working on one batch
    /// ([`crate::memory::guard`]).
    #[error(
        "{what} ran out of {} memory at batch size {batch_size} (libtorch: {detail}); {}",
        if *.on_gpu { "GPU" } else { "CPU" },
        crate::memory::advice(*.batch_size, *.on_gpu)
    )]
    OutOfMemory {
        /// What was running: "training", "evaluation"…
        what: &'static str,
        /// The batch size that did not fit.
        batch_size: usize,
        /// Whether the network was on a GPU.
        on_gpu: bool,
        /// libtorch's first line about it.
        detail: String,
    },
}

impl From<tch::TchError> for Error {
    fn from(e: tch::TchError) -> Self {
        Self::Torch(e)
    }
}

/// The first line of a libtorch error, without the C++ stack trace that
/// follows it ("Exception raised from … (most recent call first): frame #0 …").
#[must_use]
pub fn torch_message(e: &tch::TchError) -> String {
    let text = e.to_string();
    let first = text.lines().next().unwrap_or_default().trim_end();
    first.to_owned()
}

impl Error {
    pub(crate) fn io(
        action: &'static str,
        path: impl Into<PathBuf>,
        source: std::io::Error,
    ) -> Self {
        Self::Io {
            action,
            path: path.into(),
            source,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_torch_error_shows_its_first_line_only() {
        let e = Error::from(tch::TchError::Torch(
            "self and mat2 must have the same dtype, but got Double and Float\nException raised from meta at /pytorch/aten/src/ATen/native/LinearAlgebra.cpp:191 (most recent call first):\nframe #0: c10::Error::Error(…)"
                .to_owned(),
        ));
        let shown = e.to_string();
        assert_eq!(
            shown,
            "libtorch: Internal torch error: self and mat2 must have the same dtype, but got Double and Float"
        );
        assert!(
            std::error::Error::source(&e).is_none(),
            "the trace must not come back through the error chain"
        );
    }
}
