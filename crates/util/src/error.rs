//! The crate's one error type.

use std::path::PathBuf;

/// What went wrong in a shared helper.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum UtilError {
    /// A file operation failed.
    #[error("{action} {}: {source}", path.display())]
    Io {
        /// What was being done (`writing`, `renaming into place`, ...).
        action: &'static str,
        /// The file asked for (never the temp file, an implementation detail).
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}

impl UtilError {
    /// The file the error is about.
    pub fn path(&self) -> &std::path::Path {
        match self {
            UtilError::Io { path, .. } => path,
        }
    }

    /// What was being done, the file and the OS error, taken apart (for crates whose own error
    /// has an `Io { action, path, source }` of its own).
    pub fn into_parts(self) -> (&'static str, PathBuf, std::io::Error) {
        match self {
            UtilError::Io {
                action,
                path,
                source,
            } => (action, path, source),
        }
    }

    /// The OS error, taken out (for crates whose own error holds one).
    pub fn into_io(self) -> std::io::Error {
        match self {
            UtilError::Io { source, .. } => source,
        }
    }
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, UtilError>;
