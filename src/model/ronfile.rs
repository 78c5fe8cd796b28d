//! Reading RON files: the two ways that fails, shared by layouts and
//! policy files so both report a missing file or a syntax error alike.

use serde::de::DeserializeOwned;
use std::path::Path;

/// Largest text input read (layouts, policy files, run JSON): far above any
/// real layout, small enough that `--layout /dev/zero` fails at once
/// instead of filling memory.
pub const MAX_TEXT_BYTES: u64 = 16 << 20;

/// Why a RON file could not be read into a value.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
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

/// Reads at most `limit` bytes of `path`; a longer file (or an endless
/// one, like `/dev/zero`) is an error naming the limit, not a memory blow-up.
pub(crate) fn read_bounded(path: &Path, limit: u64) -> std::io::Result<Vec<u8>> {
    use std::io::Read;
    let file = std::fs::File::open(path)?;
    let mut bytes = Vec::new();
    file.take(limit + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!(
                "larger than {} MiB, the limit for this kind of input",
                limit >> 20
            ),
        ));
    }
    Ok(bytes)
}

/// Reads at most [`MAX_TEXT_BYTES`] of `path` as UTF-8 text.
pub fn read_text(path: &Path) -> std::io::Result<String> {
    let bytes = read_bounded(path, MAX_TEXT_BYTES)?;
    String::from_utf8(bytes).map_err(|_| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            "not a text file (it is not UTF-8); expected RON or JSON text",
        )
    })
}

/// Reads `path` as text (bounded, see [`read_text`]); the error names the
/// file as given.
pub fn read(path: &Path) -> Result<String, RonFileError> {
    read_text(path).map_err(|reason| RonFileError::Io {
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
