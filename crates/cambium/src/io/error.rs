use std::path::{Path, PathBuf};

/// Everything that can go wrong reading or writing a file. Each variant names the file, and,
/// where there is one, the record (point index or 1-based text line).
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: the file is empty", path.display())]
    Empty { path: PathBuf },
    #[error("{}: {what}", path.display())]
    Format { path: PathBuf, what: String },
    #[error("{}: {what} {record}: {msg}", path.display())]
    Record {
        path: PathBuf,
        /// "line" (text, 1-based) or "point" (binary, 0-based).
        what: &'static str,
        record: u64,
        msg: String,
    },
    #[error("{}: {what}", path.display())]
    Unsupported { path: PathBuf, what: String },
    #[error("{what}")]
    Invalid { what: String },
}

impl Error {
    pub fn io(path: &Path, source: std::io::Error) -> Error {
        Error::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    pub fn format(path: &Path, what: impl Into<String>) -> Error {
        Error::Format {
            path: path.to_path_buf(),
            what: what.into(),
        }
    }

    pub fn line(path: &Path, line: u64, msg: impl Into<String>) -> Error {
        Error::Record {
            path: path.to_path_buf(),
            what: "line",
            record: line,
            msg: msg.into(),
        }
    }

    pub fn point(path: &Path, index: u64, msg: impl Into<String>) -> Error {
        Error::Record {
            path: path.to_path_buf(),
            what: "point",
            record: index,
            msg: msg.into(),
        }
    }

    pub fn unsupported(path: &Path, what: impl Into<String>) -> Error {
        Error::Unsupported {
            path: path.to_path_buf(),
            what: what.into(),
        }
    }
}

pub type Result<T> = std::result::Result<T, Error>;
