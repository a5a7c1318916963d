//! The one error type of random executions, demonstrations and their conversion to episodes.

use std::path::PathBuf;

use planguard_data::DataError;
use planguard_sim::SimError;

/// Everything that can go wrong while collecting random executions or demonstrations. Every
/// variant names the file or the argument and what is wrong, so the CLI prints it as is.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    /// The simulator refused an input (scenario, task, robot file) or the physics failed.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The dataset could not be written or read (or `--out` holds a different dataset).
    #[error(transparent)]
    Data(#[from] DataError),
    /// A `--shard` value is not `i/n` with `0 <= i < n`.
    #[error("invalid shard `{spec}`: {problem} (expected i/n with 0 <= i < n, e.g. 0/4)")]
    InvalidShard {
        /// The text given.
        spec: String,
        /// What is wrong with it.
        problem: String,
    },
    /// A numeric setting is out of range (negative perturbation, zero episodes, ...).
    #[error("invalid {what}: {problem}")]
    InvalidArgument {
        /// The setting.
        what: String,
        /// What is wrong with it.
        problem: String,
    },
    /// A record does not match the dataset description (state width, command width).
    #[error(
        "episode {episode}: {what} has {found} values per step but the dataset expects {expected}"
    )]
    Shape {
        /// The episode index.
        episode: u64,
        /// `state` or `command`.
        what: String,
        /// The dataset's width.
        expected: usize,
        /// The record's width.
        found: usize,
    },
    /// `--out` holds episodes of another collection (other seed, perturbation, task, ...):
    /// resuming into it would mix two collections.
    #[error("{path} holds another collection: its {field} is {found}, this run's is {expected} (use another --out)")]
    OtherCollection {
        /// The dataset folder.
        path: PathBuf,
        /// The setting that differs.
        field: String,
        /// This run's value.
        expected: String,
        /// The dataset's value.
        found: String,
    },
    /// The worker pool could not be started.
    #[error("cannot start {jobs} worker threads: {message}")]
    Pool {
        /// Threads asked for.
        jobs: usize,
        /// The OS or rayon message.
        message: String,
    },
}

/// Result alias of the collectors.
pub type Result<T> = std::result::Result<T, CollectError>;
