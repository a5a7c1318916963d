//! The one error type of the failure-aware plan: bundle, executor and learning pipeline.

use std::path::PathBuf;

/// Everything that can go wrong loading, saving, composing, executing or learning a plan.
///
/// Every variant names the file (or the stage) and what is wrong, so a user can act on the
/// message alone.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlanError {
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A file is not what it should be (bad JSON, wrong format tag, missing field).
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The bundle was written by another format version.
    #[error("{path}: plan format version {found}, this build reads version {expected}")]
    Version {
        /// plan.json.
        path: PathBuf,
        /// Version in the file.
        found: u64,
        /// Version this build reads.
        expected: u64,
    },
    /// A bundle file does not match its recorded checksum (tampered or partially written).
    #[error("{path}: checksum mismatch (recorded {expected}, file has {found}): the bundle was modified or is incomplete")]
    Checksum {
        /// The file.
        path: PathBuf,
        /// Recorded FNV-1a 64 checksum (hex).
        expected: String,
        /// The file's checksum (hex).
        found: String,
    },
    /// plan.json no longer matches the checksum it was written with (edited by hand, or
    /// damaged).
    #[error("{path}: changed since it was written (recorded checksum {expected}, the file gives {found}); to change a threshold use `planguard plan thresholds`, otherwise relearn or restore the bundle")]
    ManifestEdited {
        /// plan.json.
        path: PathBuf,
        /// The checksum the manifest records.
        expected: String,
        /// The checksum of the manifest as read.
        found: String,
    },
    /// A file the bundle lists is missing.
    #[error("{path}: missing from the bundle (listed in plan.json)")]
    Missing {
        /// The file.
        path: PathBuf,
    },
    /// The detectors expect other state features than the world provides.
    #[error("{context}: feature layout mismatch: {message}")]
    FeatureLayout {
        /// Where (plan.json, a detector folder, a dataset).
        context: String,
        /// What differs.
        message: String,
    },
    /// The plan has no detector or controller for an action kind of a task.
    #[error("{context}: no {what} for action kind `{kind}` (the plan has: {available})")]
    UnknownKind {
        /// The task or plan.
        context: String,
        /// `detector` or `controller`.
        what: String,
        /// The kind.
        kind: String,
        /// What the plan has.
        available: String,
    },
    /// An option or argument is invalid.
    #[error("invalid {what}: {problem}")]
    InvalidArgument {
        /// Which option.
        what: String,
        /// Why.
        problem: String,
    },
    /// The data library refused (e.g. a folder another process is writing). Boxed: the data
    /// error is large, and every plan result would carry its size.
    #[error(transparent)]
    Data(Box<planguard_data::DataError>),
    /// The neural network library failed (model files, shapes, training).
    #[error("{context}: {source}")]
    Nn {
        /// What was being done.
        context: String,
        /// The error.
        source: Box<planguard_nn::NnError>,
    },
    /// The simulator failed (scenario, task, physics).
    #[error("{context}: {source}")]
    Sim {
        /// What was being done.
        context: String,
        /// The error.
        source: Box<planguard_sim::SimError>,
    },
    /// Learning or loading the DMP controllers failed.
    #[error("{context}: {source}")]
    Controllers {
        /// What was being done.
        context: String,
        /// The error.
        source: Box<planguard_controllers::ControllersError>,
    },
    /// A step of running a plan failed for another reason. (The learning stages have their
    /// own error, `planguard_learn::LearnError`.)
    #[error("plan step `{stage}`: {message}")]
    Stage {
        /// The step (`execute`).
        stage: String,
        /// What went wrong.
        message: String,
    },
}

/// Result alias of the plan modules.
pub type Result<T> = std::result::Result<T, PlanError>;

impl PlanError {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        PlanError::Io {
            path: path.into(),
            source,
        }
    }

    /// A format error in `path`.
    pub fn format(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        PlanError::Format {
            path: path.into(),
            message: message.into(),
        }
    }

    /// An nn error while doing `context`.
    pub fn nn(context: impl Into<String>, source: planguard_nn::NnError) -> Self {
        PlanError::Nn {
            context: context.into(),
            source: Box::new(source),
        }
    }

    /// A controllers error while doing `context`.
    pub fn controllers(
        context: impl Into<String>,
        source: planguard_controllers::ControllersError,
    ) -> Self {
        PlanError::Controllers {
            context: context.into(),
            source: Box::new(source),
        }
    }

    /// A simulator error while doing `context`.
    pub fn sim(context: impl Into<String>, source: planguard_sim::SimError) -> Self {
        PlanError::Sim {
            context: context.into(),
            source: Box::new(source),
        }
    }
}

impl From<planguard_data::DataError> for PlanError {
    fn from(e: planguard_data::DataError) -> Self {
        PlanError::Data(Box::new(e))
    }
}

/// A shared helper's file error (`planguard_util`) as the plan's: `{path}: {source}`.
impl From<planguard_util::UtilError> for PlanError {
    fn from(e: planguard_util::UtilError) -> Self {
        let (_, path, source) = e.into_parts();
        PlanError::io(path, source)
    }
}
