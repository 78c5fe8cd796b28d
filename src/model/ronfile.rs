//! Reading RON files: the two ways that fails, shared by layouts and
//! policy files so both report a missing file or a syntax error alike.

use serde::de::DeserializeOwned;
use std::path::Path;

/// Why a RON file could not be read into a value.
#[derive(Debug, thiserror::Error)]
pub enum RonFileError {
    /// The file could not be read.
    // The reason is part of the message and deliberately not a `source`:
    // reporters that print the cause chain would say it twice.
    #[error("{file}: cannot read: {reason}")]
    Io {
        /// The file that was asked for.
        file: String,
        /// The underlying error.
        reason: std::io::Error,
    },
    /// The text is not valid RON or does not match the schema.
    #[error("{file}:{line}:{col}: {message}")]
    Parse {
        /// The file being parsed.
        file: String,
        /// 1-based line RON reported.
        line: usize,
        /// 1-based column RON reported.
        col: usize,
        /// RON's message.
        message: String,
    },
}

/// Reads `path` as text; the error names the file as given.
pub fn read(path: &Path) -> Result<String, RonFileError> {
    std::fs::read_to_string(path).map_err(|reason| RonFileError::Io {
        file: path.display().to_string(),
        reason,
    })
}

/// Parses RON `text`; `file` is only used in messages.
pub fn parse<T: DeserializeOwned>(text: &str, file: &str) -> Result<T, RonFileError> {
    ron::from_str(text).map_err(|e| RonFileError::Parse {
        file: file.to_string(),
        line: e.position.line,
        col: e.position.col,
        message: e.code.to_string(),
    })
}
