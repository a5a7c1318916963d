//! The crate's one error type: every variant names the file or input it is about.

use std::path::PathBuf;

/// Why a replay could not be built or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReplayError {
    /// The operating system refused a read, write or rename.
    #[error("{path}: {err}")]
    Io {
        /// The file or folder involved.
        path: PathBuf,
        /// The OS error (in the message; not a `source`, so error chains do not repeat it).
        err: std::io::Error,
    },
    /// A dataset could not be read (its own error names the file).
    #[error(transparent)]
    Data(#[from] planguard_data::DataError),
    /// A plan bundle could not be read or executed.
    #[error("{context}: {err}")]
    Plan {
        /// What was being done (`load plan`, `execute run 3`, ...).
        context: String,
        /// The plan crate's error (in the message, not a `source`: chains do not repeat it).
        err: planguard_plan::PlanError,
    },
    /// The simulator's files (robot, scenario) could not be read.
    #[error(transparent)]
    Sim(#[from] planguard_sim::SimError),
    /// The requested episode or run is not in the input.
    #[error("{path}: no episode {episode} (available: {available})")]
    UnknownEpisode {
        /// The dataset or recording folder.
        path: PathBuf,
        /// The requested index.
        episode: u64,
        /// The indices there are, abbreviated.
        available: String,
    },
    /// The input is readable but unusable: a missing state feature, a corrupt recording, NaN
    /// values, an empty episode, a wrong shape.
    #[error("{path}: {problem}")]
    Invalid {
        /// The file or folder involved.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// The path is none of the inputs replay understands.
    #[error(
        "{path}: not a planguard dataset (meta/info.json), report folder (data/...), plan \
         bundle (plan.json) or execution recording (*.json from `planguard run --record`): \
         {problem}"
    )]
    UnknownInput {
        /// The path given.
        path: PathBuf,
        /// What was found there instead.
        problem: String,
    },
    /// This build has no rerun writer.
    #[error(
        "this planguard was built without the `rerun` feature, so it cannot write {path}; \
         rebuild with `cargo build --release -p planguard-cli --features rerun` (Rust 1.95 or \
         newer; adds a few minutes of build)"
    )]
    RerunDisabled {
        /// The recording that was asked for.
        path: PathBuf,
    },
    /// The rerun SDK failed to encode or decode a recording.
    #[error("{path}: rerun: {message}")]
    Rerun {
        /// The recording.
        path: PathBuf,
        /// What rerun reported.
        message: String,
    },
}

/// Shorthand for results of this crate.
pub type Result<T> = std::result::Result<T, ReplayError>;

impl From<planguard_util::UtilError> for ReplayError {
    fn from(e: planguard_util::UtilError) -> Self {
        ReplayError::Io {
            path: e.path().to_path_buf(),
            err: e.into_io(),
        }
    }
}

/// Maps an io error to [`ReplayError::Io`] for `path`.
pub(crate) fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> ReplayError {
    let path = path.into();
    move |err| ReplayError::Io { path, err }
}

/// A [`ReplayError::Invalid`] for `path`.
pub(crate) fn invalid(path: impl Into<PathBuf>, problem: impl Into<String>) -> ReplayError {
    ReplayError::Invalid {
        path: path.into(),
        problem: problem.into(),
    }
}
