//! The crate's single error type.

use std::path::PathBuf;

/// Everything that can go wrong in planguard-nn.
///
/// Each variant carries enough structure (file, field, expected and found values) for the CLI to
/// print an actionable message instead of a panic.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum NnError {
    /// A tensor operation inside candle failed (usually a shape bug, reported with its context).
    #[error("tensor operation failed while {context}: {error}")]
    Candle {
        /// What the crate was doing.
        context: &'static str,
        /// The underlying candle error (in the message, not chained, so it prints once).
        error: candle_core::Error,
    },
    /// Data of the wrong shape (window length, feature dimension, label count, ...).
    #[error("shape mismatch in {what}: expected {expected}, found {found}")]
    Shape {
        /// The offending input.
        what: String,
        /// What was expected.
        expected: String,
        /// What was found.
        found: String,
    },
    /// An input that must not be empty was empty.
    #[error("empty input: {what}")]
    Empty {
        /// The empty input.
        what: String,
    },
    /// A NaN or infinity in an input or a parameter.
    #[error("non-finite value in {what} at flat index {index}")]
    NonFinite {
        /// The input holding it.
        what: String,
        /// Flat index of the first bad value.
        index: usize,
    },
    /// A label outside `0..num_classes`.
    #[error("label {label} out of range in {what}: the model has {num_classes} classes")]
    Label {
        /// Where the label came from.
        what: String,
        /// The bad label.
        label: usize,
        /// Number of classes of the model.
        num_classes: usize,
    },
    /// A configuration value that cannot work.
    #[error("invalid configuration: {field}: {reason}")]
    Config {
        /// The field name.
        field: &'static str,
        /// Why it is invalid.
        reason: String,
    },
    /// Reading or writing a file failed.
    #[error("I/O error on {}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error (in the message, not chained, so it prints once).
        error: std::io::Error,
    },
    /// A model file is corrupt, truncated, of the wrong kind or does not match its config.
    #[error("invalid model file {}: {reason}", path.display())]
    ModelFile {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// A model directory written by an incompatible version of this crate.
    #[error("model file {} has format version {found}, this build reads version {expected}", path.display())]
    FormatVersion {
        /// The config file.
        path: PathBuf,
        /// Version found in the file.
        found: u32,
        /// Version this build understands.
        expected: u32,
    },
}

impl From<candle_core::Error> for NnError {
    fn from(error: candle_core::Error) -> Self {
        NnError::Candle {
            context: "running the network",
            error,
        }
    }
}

impl From<planguard_util::UtilError> for NnError {
    fn from(e: planguard_util::UtilError) -> Self {
        NnError::Io {
            path: e.path().to_path_buf(),
            error: e.into_io(),
        }
    }
}

/// Attach a context to a candle result (the context names the step that failed).
pub(crate) trait CandleContext<T> {
    fn ctx(self, context: &'static str) -> Result<T, NnError>;
}

impl<T> CandleContext<T> for Result<T, candle_core::Error> {
    fn ctx(self, context: &'static str) -> Result<T, NnError> {
        self.map_err(|error| NnError::Candle { context, error })
    }
}

/// Result alias used throughout the crate.
pub type Result<T, E = NnError> = std::result::Result<T, E>;
