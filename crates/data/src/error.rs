//! The one error type of the data crate.

use std::path::PathBuf;

/// Everything that can go wrong reading, writing, validating, merging or converting a dataset.
///
/// Every variant names the file it is about (and the episode, row or column where that is known)
/// so that a user who brings their own logs can find and fix the problem without a debugger.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DataError {
    /// The operating system refused a read, write, rename or directory listing.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder involved.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A data file no longer matches the checksum recorded when it was written (changed or
    /// damaged since).
    #[error("{path}: checksum mismatch (recorded {expected}, the file gives {found}): the file changed or was damaged after it was written")]
    Checksum {
        /// The file.
        path: PathBuf,
        /// The checksum `meta/episodes.parquet` records.
        expected: String,
        /// The file's checksum.
        found: String,
    },
    /// A file the format requires is absent (for example `meta/info.json`).
    #[error("{path}: missing ({what})")]
    MissingFile {
        /// The path that should exist.
        path: PathBuf,
        /// What the file is for, in words.
        what: String,
    },
    /// A Parquet file could not be decoded: it is corrupt, truncated or not Parquet at all.
    #[error("{path}: corrupt or truncated Parquet file: {message}")]
    CorruptParquet {
        /// The Parquet file.
        path: PathBuf,
        /// What the Parquet/Arrow reader reported.
        message: String,
    },
    /// A JSON file or JSON-encoded cell could not be parsed or has the wrong shape.
    #[error("{path}: invalid JSON{}: {message}", location(.row, None))]
    Json {
        /// The JSON file, or the Parquet file holding the JSON cell.
        path: PathBuf,
        /// The row of the cell, when the JSON is a cell of a table.
        row: Option<usize>,
        /// What the JSON parser reported.
        message: String,
    },
    /// A column is missing or has an unexpected Arrow type.
    #[error("{path}: column `{column}`: {problem}")]
    Schema {
        /// The Parquet file.
        path: PathBuf,
        /// The column name.
        column: String,
        /// What is wrong with it.
        problem: String,
    },
    /// A fixed-size list column has a width different from the one `meta/info.json` declares.
    #[error(
        "{path}: column `{column}` has {found} values per row but meta/info.json declares {expected}"
    )]
    FeatureCount {
        /// The Parquet or CSV file.
        path: PathBuf,
        /// `observation.state` or `action`.
        column: String,
        /// The width from `meta/info.json` (or from the dataset being written).
        expected: usize,
        /// The width found in the file.
        found: usize,
    },
    /// A state or command value is NaN or infinite; models would silently learn garbage.
    #[error("{path}: episode {episode}, frame {frame}: {column}[{feature}] is {value}")]
    NonFinite {
        /// The file holding the value (or `<memory>` for an episode being written).
        path: PathBuf,
        /// The episode index.
        episode: u64,
        /// The frame index within the episode.
        frame: usize,
        /// `observation.state` or `action`.
        column: String,
        /// The name of the feature or command.
        feature: String,
        /// The offending value, printed.
        value: String,
    },
    /// A label value names no entry of the dataset's action label set.
    #[error("{path}{}: unknown action label {label:?} (known: {known})", location(.row, .episode.as_ref()))]
    UnknownLabel {
        /// The file holding the label.
        path: PathBuf,
        /// The episode, when known.
        episode: Option<u64>,
        /// The row (frame within the episode, or CSV line), when known.
        row: Option<usize>,
        /// The label as found (a name or an out-of-range index).
        label: String,
        /// The label set, comma-separated.
        known: String,
    },
    /// A dataset (or CSV input) holds no episodes or no frames where some are required.
    #[error("{path}: empty dataset: {detail}")]
    EmptyDataset {
        /// The dataset folder or input file.
        path: PathBuf,
        /// What is empty.
        detail: String,
    },
    /// Two datasets (an existing `--out` and what is being written, or merge inputs) disagree.
    #[error("{path}: holds a different dataset: {field} is {found} there but {expected} here")]
    Incompatible {
        /// The folder holding the other dataset.
        path: PathBuf,
        /// The field that differs (fps, robot, state_names, ...).
        field: String,
        /// The value in the dataset being written or the first merge input.
        expected: String,
        /// The value found in `path`.
        found: String,
    },
    /// Another writer holds the folder's lock ([`crate::FolderLock`]).
    #[error("{path}: is being written by {holder}; wait for it to finish, or delete {path}/.planguard.lock if that process is gone")]
    Locked {
        /// The folder.
        path: PathBuf,
        /// Who holds it.
        holder: String,
    },
    /// The target folder exists, is not empty and is not a dataset; writing there could clobber it.
    #[error("{path}: folder is not empty and holds no dataset (no meta/info.json); refusing to write there")]
    NotADataset {
        /// The folder.
        path: PathBuf,
    },
    /// The output folder of a merge already exists and is not empty; merge writes a fresh dataset.
    #[error(
        "{path}: already exists and is not empty; merge writes a fresh dataset, pick a new --out"
    )]
    OutputExists {
        /// The output folder.
        path: PathBuf,
    },
    /// The output folder of a LeRobot export already exists and is not empty; an export writes
    /// a fresh folder and never mixes with other files.
    #[error("{path}: already exists and is not empty; the LeRobot export writes a fresh folder, pick a new one or remove this one")]
    ExportExists {
        /// The output folder.
        path: PathBuf,
    },
    /// The dataset has something the LeRobot v3.0 format cannot express (a fractional fps).
    #[error("{path}: cannot be exported in the LeRobot v3.0 layout: {problem}")]
    LeRobotExport {
        /// The file holding the offending value.
        path: PathBuf,
        /// What cannot be expressed, and why.
        problem: String,
    },
    /// An episode index is written twice.
    #[error("{path}: episode {episode} already exists")]
    DuplicateEpisode {
        /// The dataset folder.
        path: PathBuf,
        /// The repeated episode index.
        episode: u64,
    },
    /// An episode index is asked for but the dataset does not hold it.
    #[error("{path}: no episode {episode}")]
    NoSuchEpisode {
        /// The dataset folder.
        path: PathBuf,
        /// The missing episode index.
        episode: u64,
    },
    /// An episode's contents contradict themselves or the dataset (lengths, order, ranges).
    #[error("{path}{}: {problem}", location(.row, Some(.episode)))]
    InvalidEpisode {
        /// The file, or `<memory>` for an episode being written.
        path: PathBuf,
        /// The episode index.
        episode: u64,
        /// The frame/row, when the problem is at one row.
        row: Option<usize>,
        /// What is wrong.
        problem: String,
    },
    /// `meta/info.json` parses but its contents are unusable (empty feature list, fps <= 0, ...).
    #[error("{path}: {problem}")]
    InvalidInfo {
        /// The info file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// A CSV file could not be used for import.
    #[error("{path}: line {line}: {problem}")]
    Csv {
        /// The CSV file.
        path: PathBuf,
        /// The 1-based line number (1 is the header).
        line: usize,
        /// What is wrong.
        problem: String,
    },
    /// An MCAP mapping file (`data import --mcap --mapping`) is unreadable or asks for something
    /// its topics cannot give.
    #[error("{path}: {problem}")]
    Mapping {
        /// The mapping file.
        path: PathBuf,
        /// What is wrong, naming the key (`state[3] ("odom_x")`).
        problem: String,
    },
    /// An MCAP file cannot be imported: not MCAP, damaged, compressed in a way planguard does
    /// not read, or its topics do not fit the mapping.
    #[error("{path}: {problem}")]
    Mcap {
        /// The MCAP file.
        path: PathBuf,
        /// What is wrong, naming the topic or mapping key.
        problem: String,
    },
    /// An argument to a library function is unusable (for example an empty merge input list).
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
}

/// Formats the optional "episode E, row R" part of a message.
fn location(row: &Option<usize>, episode: Option<&u64>) -> String {
    match (episode, row) {
        (Some(e), Some(r)) => format!(": episode {e}, row {r}"),
        (Some(e), None) => format!(": episode {e}"),
        (None, Some(r)) => format!(": row {r}"),
        (None, None) => String::new(),
    }
}

/// Shorthand for results of this crate.
pub type Result<T, E = DataError> = std::result::Result<T, E>;

impl DataError {
    /// Wraps an I/O error with the path it concerns.
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        DataError::Io {
            path: path.into(),
            source,
        }
    }

    /// Wraps a Parquet or Arrow decoding failure as "corrupt or truncated".
    pub(crate) fn corrupt(path: impl Into<PathBuf>, message: impl std::fmt::Display) -> Self {
        DataError::CorruptParquet {
            path: path.into(),
            message: message.to_string(),
        }
    }
}

/// A shared helper's file error (`planguard_util`) as the data library's: the file asked for
/// and the OS error.
impl From<planguard_util::UtilError> for DataError {
    fn from(e: planguard_util::UtilError) -> Self {
        let (_, path, source) = e.into_parts();
        DataError::io(path, source)
    }
}
