//! The crate's one error type.

use std::path::PathBuf;

/// Everything that can stop `reproduce` or `report`. Each variant names the file, folder or
/// stage concerned so the user knows what to fix (or which cached file to delete).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ExperimentError {
    /// A file or folder could not be read, written, created or removed.
    #[error("{action} {path}: {source}")]
    Io {
        /// What was being done.
        action: &'static str,
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The output folder is unusable (e.g. it is a file).
    #[error("output folder {path}: {problem}")]
    OutDir {
        /// The folder given with `--out`.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// A cached intermediate exists but cannot be read: delete it to recompute it.
    #[error("cached file {path} is corrupt ({problem}); delete it to recompute it")]
    CorruptCache {
        /// The cached file.
        path: PathBuf,
        /// What the parser said.
        problem: String,
    },
    /// A settings value is unusable.
    #[error("invalid setting {field}: {problem}")]
    Config {
        /// The setting.
        field: &'static str,
        /// What is wrong.
        problem: String,
    },
    /// A pipeline stage failed in a lower crate.
    #[error("{stage}: {message}")]
    Stage {
        /// The stage (`collect D_M`, `learn Ours (5)`, `table 1 baseline (5) SeR`, ...).
        stage: String,
        /// The lower crate's error, with its cause chain.
        message: String,
    },
    /// Reading results or writing the report failed.
    #[error(transparent)]
    Eval(#[from] planguard_eval::EvalError),
}

/// Result alias of this crate.
pub type Result<T, E = ExperimentError> = std::result::Result<T, E>;

/// Wraps any lower-level error as a [`ExperimentError::Stage`] with its cause chain.
pub(crate) fn stage<E: std::error::Error>(
    stage: impl Into<String>,
) -> impl FnOnce(E) -> ExperimentError {
    let stage = stage.into();
    move |e| {
        let mut message = e.to_string();
        let mut src = e.source();
        while let Some(s) = src {
            let m = s.to_string();
            if !message.contains(&m) {
                message.push_str(": ");
                message.push_str(&m);
            }
            src = s.source();
        }
        ExperimentError::Stage { stage, message }
    }
}
