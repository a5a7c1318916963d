//! The error type of the learned controllers.

use std::path::PathBuf;

/// Everything that can go wrong when extracting fragments, fitting, saving, loading or running
/// learned controllers. Variants name the action, the fragment's source or the file, so a user
/// can find the bad demo or file.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum ControllersError {
    /// No fragment of an action was given, so no controller can be learned for it.
    #[error("no demonstration fragments for action `{action}`")]
    NoFragments {
        /// The action label.
        action: String,
    },
    /// A feature the controllers need is not in the fragment's feature names.
    #[error(
        "{source_name}: unknown feature `{name}` (the fragment has {available} features: {sample})"
    )]
    UnknownFeature {
        /// The missing feature name.
        name: String,
        /// Where the fragment came from.
        source_name: String,
        /// How many features the fragment has.
        available: usize,
        /// The first few of its names, to help spot a renamed layout.
        sample: String,
    },
    /// A value in a fragment is NaN or infinite.
    #[error("{source_name}: row {row}, feature `{column}`: value {value} is not finite")]
    NonFinite {
        /// Where the fragment came from.
        source_name: String,
        /// Row within the fragment (0-based).
        row: usize,
        /// The feature name.
        column: String,
        /// The value found.
        value: f64,
    },
    /// A fragment's shape is inconsistent (ragged rows, time and row counts differ, too short,
    /// time not increasing).
    #[error("{source_name}: {problem}")]
    BadFragment {
        /// Where the fragment came from.
        source_name: String,
        /// What is wrong.
        problem: String,
    },
    /// A fragment's structure differs from the one being fitted (an arm action's phases; the
    /// fits first pick the majority's structure and leave the odd fragments out, so this is a
    /// consistency check).
    #[error(
        "action `{action}`: {source_name} has {found} {what} but the first demo has {expected}"
    )]
    StructureMismatch {
        /// The action label.
        action: String,
        /// The fragment that differs.
        source_name: String,
        /// What is counted (`phases`, `route segments`).
        what: &'static str,
        /// The count in the first demo.
        expected: usize,
        /// The count in this one.
        found: usize,
    },
    /// The demos of one action disagree on their structure (route segments, phases) and no
    /// structure is shared by more of them than any other, so there is no majority to fit
    /// (fewer odd demos are left out of the fit instead, see `BaseModel::skipped`).
    #[error(
        "action `{action}`: the demos disagree on their {what} and none is shared by more of \
         them than another: {groups}"
    )]
    NoMajorityStructure {
        /// The action label.
        action: String,
        /// What is compared (`route`, `phases`).
        what: &'static str,
        /// Each structure with the fragments that have it, `STRUCTURE in SOURCE, SOURCE; ...`.
        groups: String,
    },
    /// A fragment lacks an event the controller is built around (e.g. no gripper change in a
    /// pick, a base motion that never comes near the doorway waypoint).
    #[error("action `{action}`: {source_name}: {problem}")]
    MissingEvent {
        /// The action label.
        action: String,
        /// The fragment.
        source_name: String,
        /// What was not found.
        problem: String,
    },
    /// A label in a dataset does not match the task (e.g. more `pick` fragments than picks).
    #[error("{source_name}: {problem}")]
    LabelMismatch {
        /// The episode.
        source_name: String,
        /// What does not match.
        problem: String,
    },
    /// Fitting or running a DMP failed.
    #[error("action `{action}`: {context}: {source}")]
    Dmp {
        /// The action label.
        action: String,
        /// Which DMP (segment or phase).
        context: String,
        /// The DMP library's error.
        #[source]
        source: Box<planguard_dmp::DmpError>,
    },
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating-system error.
        #[source]
        source: std::io::Error,
    },
    /// A controllers file is not valid JSON or has the wrong shape.
    #[error("{}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A controllers file has another format tag or an unsupported version.
    #[error("{}: {message}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What was found and what is expected.
        message: String,
    },
    /// A task needs an action label for which no controller was learned.
    #[error("no learned controller for action `{label}` (learned: {learned})")]
    UnknownAction {
        /// The label the task needs.
        label: String,
        /// The labels available.
        learned: String,
    },
    /// More episodes were asked of a dataset than it has, or none.
    #[error("{}: {asked} episodes asked for (--demos-used), the dataset has {available}{}", path.display(), if *asked == 0 { "; use at least 1" } else { "" })]
    EpisodesUsed {
        /// The dataset folder.
        path: PathBuf,
        /// Episodes asked for.
        asked: usize,
        /// Episodes in the dataset.
        available: usize,
    },
    /// Reading a dataset failed.
    #[error(transparent)]
    Data(Box<planguard_data::DataError>),
    /// The simulator refused something (e.g. recording scripted demos).
    #[error(transparent)]
    Sim(Box<planguard_sim::SimError>),
}

impl From<planguard_data::DataError> for ControllersError {
    fn from(e: planguard_data::DataError) -> Self {
        ControllersError::Data(Box::new(e))
    }
}

impl From<planguard_sim::SimError> for ControllersError {
    fn from(e: planguard_sim::SimError) -> Self {
        ControllersError::Sim(Box::new(e))
    }
}

/// Result alias of the controllers module.
pub type Result<T> = std::result::Result<T, ControllersError>;
