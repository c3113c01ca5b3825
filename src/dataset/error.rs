//! What is wrong with a dataset folder: one line naming the file and the row
//! or field (the binary prints it and exits with code 2).

use std::path::{Path, PathBuf};

/// A dataset folder the reader cannot use.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A file the layout needs is missing.
    #[error("{}: missing ({what})", path.display())]
    Missing {
        /// The missing file or folder.
        path: PathBuf,
        /// What it should hold.
        what: String,
    },
    /// A file cannot be read.
    #[error("{}: cannot read: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A row of a CSV file is malformed (1-based line number, header included).
    #[error("{}: line {line}: {what}", path.display())]
    Row {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        what: String,
    },
    /// A field of a `sensor.yaml` is missing or malformed.
    #[error("{}: {field}: {what}", path.display())]
    Field {
        /// The file.
        path: PathBuf,
        /// The field (`T_BS.data`, `intrinsics`, …).
        field: String,
        /// What is wrong.
        what: String,
    },
    /// An image does not decode.
    #[error("{}: image does not decode: {what}", path.display())]
    Image {
        /// The image file.
        path: PathBuf,
        /// The decoder's message.
        what: String,
    },
    /// The data cannot start the filter (e.g. it begins in motion).
    #[error("{}: {what}", path.display())]
    Unusable {
        /// The file whose content is the reason.
        path: PathBuf,
        /// Why, and what would help.
        what: String,
    },
}

impl DatasetError {
    pub(crate) fn row(path: &Path, line: usize, what: impl Into<String>) -> Self {
        Self::Row {
            path: path.to_path_buf(),
            line,
            what: what.into(),
        }
    }

    pub(crate) fn field(path: &Path, field: &str, what: impl Into<String>) -> Self {
        Self::Field {
            path: path.to_path_buf(),
            field: field.to_string(),
            what: what.into(),
        }
    }

    pub(crate) fn missing(path: &Path, what: impl Into<String>) -> Self {
        Self::Missing {
            path: path.to_path_buf(),
            what: what.into(),
        }
    }

    pub(crate) fn io(path: &Path) -> impl FnOnce(std::io::Error) -> Self + '_ {
        move |source| Self::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// Result of the dataset reader.
pub type Result<T> = std::result::Result<T, DatasetError>;
