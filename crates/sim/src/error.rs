//! The crate's one error type.

use std::path::PathBuf;

/// Everything that can go wrong when loading or running the simulated world. Every variant
/// names the file (or the object) and what is wrong, so the CLI can print it as is.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A file could not be read.
    #[error("cannot read {path}: {err}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error (in the message; not a `source`, so error chains do not repeat it).
        err: std::io::Error,
    },
    /// A TOML file is malformed or misses fields.
    #[error("{path}: malformed TOML: {message}")]
    Toml {
        /// The file.
        path: PathBuf,
        /// The parser's message (with line and column).
        message: String,
    },
    /// A file parsed but a value is invalid (negative size, NaN, empty range, ...).
    #[error("{path}: invalid value for `{field}`: {message}")]
    Invalid {
        /// The file (or `<memory>`).
        path: PathBuf,
        /// The offending field.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A task names an object the scenario does not have.
    #[error("{path}: action {index} (`{action}`) names unknown object `{name}`; the scenario has: {known}")]
    UnknownObject {
        /// The task file.
        path: PathBuf,
        /// Index of the action in the task.
        index: usize,
        /// The action label.
        action: String,
        /// The unknown name.
        name: String,
        /// The names the scenario defines.
        known: String,
    },
    /// A task's action targets an object of the wrong type (a pick of a table, a move to a cube).
    #[error("{path}: action {index} (`{action}`) targets `{name}`, which is a {}; `{action}` needs a {needs} (the scenario's: {candidates})", if *needs == "cube" { "table" } else { "cube" })]
    WrongObjectKind {
        /// The task file.
        path: PathBuf,
        /// Index of the action in the task.
        index: usize,
        /// The action label.
        action: String,
        /// The object named.
        name: String,
        /// What the action needs (`table` or `cube`); the object is the other.
        needs: &'static str,
        /// The scenario's objects of the needed type.
        candidates: String,
    },
    /// The URDF could not be parsed.
    #[error("{path}: cannot parse URDF: {message}")]
    Urdf {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// The URDF lacks the structure the simulator needs.
    #[error("{path}: robot description is not usable: {message}")]
    RobotStructure {
        /// The file.
        path: PathBuf,
        /// What is missing.
        message: String,
    },
    /// A link asked for (the tip or the base of a chain) is not in the URDF.
    #[error("{path}: no link named `{name}` (the {role}); the URDF's root link is `{root}` and its leaf links are: {candidates}")]
    UnknownLink {
        /// The file.
        path: PathBuf,
        /// Which link was asked for (`tip link`, `base link`).
        role: &'static str,
        /// The name asked for.
        name: String,
        /// The URDF's root link (where a chain starts by default).
        root: String,
        /// The links a chain could end at (comma-separated).
        candidates: String,
    },
    /// The tip link of a chain is not below its base link, so no serial chain joins them.
    #[error("{path}: link `{tip}` is not below `{base}`, so no chain runs from `{base}` to `{tip}`; the leaf links below `{base}` are: {candidates}")]
    NotBelow {
        /// The file.
        path: PathBuf,
        /// The base link.
        base: String,
        /// The tip link.
        tip: String,
        /// The leaf links below the base (comma-separated).
        candidates: String,
    },
    /// A chain was given the wrong number of joint values.
    #[error("{path}: expected {expected} joint values, for {joints}; got {got}")]
    JointValues {
        /// The robot file.
        path: PathBuf,
        /// How many the chain takes.
        expected: usize,
        /// How many were given.
        got: usize,
        /// The chain's input joints, in order (comma-separated).
        joints: String,
    },
    /// A command-line style input had the wrong shape (e.g. 6 joint values instead of 7).
    #[error("wrong shape for {what}: expected {expected}, got {got}")]
    Shape {
        /// What was being read.
        what: String,
        /// Expected count.
        expected: usize,
        /// Actual count.
        got: usize,
    },
    /// The physics produced non-finite or exploding values.
    #[error("physics became invalid at step {step}: {message}")]
    Physics {
        /// Control step at which it was detected.
        step: usize,
        /// What was detected.
        message: String,
    },
    /// An output file could not be written.
    #[error("cannot write {path}: {err}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The OS error (in the message).
        err: std::io::Error,
    },
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, SimError>;

impl From<planguard_util::UtilError> for SimError {
    fn from(e: planguard_util::UtilError) -> Self {
        SimError::Write {
            path: e.path().to_path_buf(),
            err: e.into_io(),
        }
    }
}

impl SimError {
    /// A TOML parse error of `text` (read from `path`) as one line: where, then what
    /// (`line 28, column 1: unknown field `heigth`, expected one of ...`). The parser's own
    /// message spans several lines with a snippet, and its first line says only "TOML parse
    /// error at ...".
    pub fn toml(path: &std::path::Path, text: &str, e: &toml::de::Error) -> SimError {
        let at = e.span().map(|s| {
            let before = &text[..s.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
            format!("line {line}, column {column}: ")
        });
        SimError::Toml {
            path: path.to_path_buf(),
            message: format!(
                "{}{}",
                at.unwrap_or_default(),
                e.message().trim().replace('\n', " ")
            ),
        }
    }
}
