//! The one error type of the learning stages.

use std::path::PathBuf;

/// Why learning a failure-aware plan failed. Each variant names the file, the stage or the
/// setting involved, so a caller can report it without parsing a message; the messages read
/// as [`planguard_plan::PlanError`]'s did when learn returned that.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LearnError {
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A dataset could not be used.
    #[error("dataset {path}: {message}")]
    Dataset {
        /// The dataset folder.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The data library refused (e.g. a folder another process is writing). Boxed: the data
    /// error is large.
    #[error(transparent)]
    Data(Box<planguard_data::DataError>),
    /// Two inputs disagree on the state features (or a view names a feature there is not).
    #[error("{context}: feature layout mismatch: {message}")]
    FeatureLayout {
        /// Where (a dataset, a view).
        context: String,
        /// What differs.
        message: String,
    },
    /// The task names an action kind the datasets have no label for.
    #[error("{context}: no {what} for action kind `{kind}` (the plan has: {available})")]
    UnknownKind {
        /// The dataset.
        context: String,
        /// What is missing (`action label`).
        what: String,
        /// The kind.
        kind: String,
        /// What there is.
        available: String,
    },
    /// A setting is invalid.
    #[error("invalid {what}: {problem}")]
    InvalidArgument {
        /// Which setting.
        what: String,
        /// Why.
        problem: String,
    },
    /// The neural network library failed (model files, shapes, training).
    #[error("{context}: {source}")]
    Nn {
        /// What was being done.
        context: String,
        /// The error.
        source: Box<planguard_nn::NnError>,
    },
    /// Fitting or loading the DMP controllers failed.
    #[error("{context}: {source}")]
    Controllers {
        /// What was being done.
        context: String,
        /// The error.
        source: Box<planguard_controllers::ControllersError>,
    },
    /// Building, writing or checking the plan bundle failed.
    #[error(transparent)]
    Plan(Box<planguard_plan::PlanError>),
    /// A learning stage failed for another reason.
    #[error("learning stage `{stage}`: {message}")]
    Stage {
        /// The stage (action-model, segment, controllers, detect-model, detectors, bundle).
        stage: String,
        /// What went wrong.
        message: String,
    },
}

/// Result alias of the learning stages.
pub type Result<T> = std::result::Result<T, LearnError>;

impl LearnError {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        LearnError::Io {
            path: path.into(),
            source,
        }
    }

    /// An nn error while doing `context`.
    pub fn nn(context: impl Into<String>, source: planguard_nn::NnError) -> Self {
        LearnError::Nn {
            context: context.into(),
            source: Box::new(source),
        }
    }

    /// A controllers error while doing `context`.
    pub fn controllers(
        context: impl Into<String>,
        source: planguard_controllers::ControllersError,
    ) -> Self {
        LearnError::Controllers {
            context: context.into(),
            source: Box::new(source),
        }
    }
}

impl From<planguard_data::DataError> for LearnError {
    fn from(e: planguard_data::DataError) -> Self {
        LearnError::Data(Box::new(e))
    }
}

impl From<planguard_plan::PlanError> for LearnError {
    fn from(e: planguard_plan::PlanError) -> Self {
        LearnError::Plan(Box::new(e))
    }
}
