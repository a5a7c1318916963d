//! The crate's single error type.

use std::path::PathBuf;

/// Everything that can go wrong when reading demos, fitting, rolling out or loading a model.
///
/// Each variant carries the facts a user needs to fix the input (the file, the line, the column,
/// the value), so that callers can print it as is or match on it.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum DmpError {
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file concerned.
        path: PathBuf,
        /// The operating-system error.
        #[source]
        source: std::io::Error,
    },
    /// A CSV file is empty or its first line is data instead of a header.
    #[error("{}: no header line (expected a first line like `t,x,y`){}", path.display(), if let Some(l) = line { format!(", line {l} looks like data") } else { String::new() })]
    CsvNoHeader {
        /// The file concerned.
        path: PathBuf,
        /// The line that looked like data, if the file was not empty.
        line: Option<usize>,
    },
    /// The CSV header is malformed (no `t` first, duplicate or empty names, no DoF column).
    #[error("{}: line {line}: bad header: {message}", path.display())]
    CsvBadHeader {
        /// The file concerned.
        path: PathBuf,
        /// The header's line number (1-based).
        line: usize,
        /// What is wrong with it.
        message: String,
    },
    /// A CSV row has a different number of fields than the header.
    #[error("{}: line {line}: {found} fields, but the header has {expected}", path.display())]
    CsvRagged {
        /// The file concerned.
        path: PathBuf,
        /// The offending line (1-based).
        line: usize,
        /// The number of fields on that line.
        found: usize,
        /// The number of header fields.
        expected: usize,
    },
    /// A CSV field is not a number.
    #[error("{}: line {line}, column `{column}`: `{value}` is not a number", path.display())]
    CsvNotANumber {
        /// The file concerned.
        path: PathBuf,
        /// The offending line (1-based).
        line: usize,
        /// The column's header name.
        column: String,
        /// The text found.
        value: String,
    },
    /// A CSV field is NaN or infinite.
    #[error("{}: line {line}, column `{column}`: value `{value}` is not finite", path.display())]
    CsvNonFinite {
        /// The file concerned.
        path: PathBuf,
        /// The offending line (1-based).
        line: usize,
        /// The column's header name.
        column: String,
        /// The text found.
        value: String,
    },
    /// Time stamps must strictly increase from one row to the next.
    #[error("{}: line {line}: t = {found} is not greater than the previous t = {previous}", path.display())]
    CsvTimeNotIncreasing {
        /// The file concerned.
        path: PathBuf,
        /// The offending line (1-based).
        line: usize,
        /// The previous time stamp.
        previous: f64,
        /// The time stamp found on this line.
        found: f64,
    },
    /// A trajectory has too few samples for what was asked of it.
    #[error("{source_name}: {found} sample(s), need at least {needed} ({why})")]
    TooFewSamples {
        /// The trajectory's source (file name or label).
        source_name: String,
        /// The number of samples it has.
        found: usize,
        /// The minimum number required.
        needed: usize,
        /// Why that many are needed.
        why: &'static str,
    },
    /// A trajectory built in memory is inconsistent (ragged, unsorted times, bad names).
    #[error("{source_name}: invalid trajectory: {message}")]
    InvalidTrajectory {
        /// The trajectory's source (file name or label).
        source_name: String,
        /// What is wrong.
        message: String,
    },
    /// `fit` was called without any demonstration.
    #[error("no demonstrations given: need at least one to fit a DMP")]
    NoDemos,
    /// Demonstrations of one DMP must have the same columns in the same order.
    #[error("{source_name}: columns {found:?} differ from the first demo's {expected:?}")]
    DemoColumnsMismatch {
        /// The offending demo's source.
        source_name: String,
        /// The columns of the first demo.
        expected: Vec<String>,
        /// The columns of this demo.
        found: Vec<String>,
    },
    /// A configuration parameter is out of range.
    #[error("invalid DMP configuration: `{field}` {message}")]
    InvalidConfig {
        /// The parameter's name.
        field: &'static str,
        /// What is wrong with its value.
        message: String,
    },
    /// A vector argument (start, goal, state, ...) has the wrong length.
    #[error("`{what}` has {found} value(s), but the DMP has {expected} degree(s) of freedom")]
    DimensionMismatch {
        /// Which argument.
        what: &'static str,
        /// The DMP's number of degrees of freedom.
        expected: usize,
        /// The length given.
        found: usize,
    },
    /// A numeric argument is NaN, infinite, or out of its range.
    #[error("invalid `{what}`: {message}")]
    InvalidArgument {
        /// Which argument.
        what: &'static str,
        /// What is wrong with it.
        message: String,
    },
    /// A name (of a degree of freedom) is not known.
    #[error("unknown degree of freedom `{name}`; known: {known:?}")]
    UnknownDof {
        /// The name asked for.
        name: String,
        /// The names the DMP or demo has.
        known: Vec<String>,
    },
    /// The fit produced non-finite weights (degenerate or extreme demo data).
    #[error("fit failed for `{dof}`: {message}")]
    FitFailed {
        /// The degree of freedom concerned.
        dof: String,
        /// What went wrong.
        message: String,
    },
    /// A model file is not valid JSON or does not have the expected fields.
    #[error("{}: not a valid DMP model file: {message}", path.display())]
    ModelParse {
        /// The file concerned.
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A model file is JSON but not a planguard DMP model.
    #[error("{}: `format` is {found:?}, expected \"{expected}\"", path.display())]
    ModelFormat {
        /// The file concerned.
        path: PathBuf,
        /// The `format` field found (None if missing).
        found: Option<String>,
        /// The expected tag.
        expected: &'static str,
    },
    /// A model file has a format version this build cannot read.
    #[error("{}: model format version {found} is not supported (this build reads version {supported})", path.display())]
    ModelVersion {
        /// The file concerned.
        path: PathBuf,
        /// The version found.
        found: u64,
        /// The version this build reads and writes.
        supported: u64,
    },
    /// A model (from a file or built by hand) is internally inconsistent.
    #[error("{source_name}: invalid DMP model: {message}")]
    InvalidModel {
        /// Where the model came from.
        source_name: String,
        /// What is wrong.
        message: String,
    },
}

/// Shorthand for results of this crate.
pub type Result<T, E = DmpError> = std::result::Result<T, E>;
