//! The error type of `marr-io`.

use std::path::PathBuf;

/// Where in a file an error was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Location {
    /// 1-based line number (text formats and headers).
    Line(usize),
    /// 0-based byte offset (binary payloads).
    Byte(u64),
    /// The whole file.
    File,
}

impl std::fmt::Display for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Location::Line(l) => write!(f, "line {l}"),
            Location::Byte(b) => write!(f, "byte {b}"),
            Location::File => write!(f, "file"),
        }
    }
}

/// Errors from reading or writing files.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IoError {
    /// The operating system refused (missing file, permissions, a directory, ...).
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The path names a directory, not a file.
    #[error("{}: is a directory, expected a file", path.display())]
    IsDirectory {
        /// The path.
        path: PathBuf,
    },
    /// The content matches no format marr reads.
    #[error("{}: unknown format ({hint})", path.display())]
    UnknownFormat {
        /// The file.
        path: PathBuf,
        /// What the first bytes looked like.
        hint: String,
    },
    /// The file is malformed.
    #[error("{}: {format} {location}: {message}", path.display())]
    Parse {
        /// Format name (`PLY`, `PCD`, ...).
        format: &'static str,
        /// The file.
        path: PathBuf,
        /// Line or byte offset.
        location: Location,
        /// What was expected and what was found.
        message: String,
    },
    /// The file is valid but uses a feature marr does not read or write.
    #[error("{}: {format}: unsupported: {what}", path.display())]
    Unsupported {
        /// Format name.
        format: &'static str,
        /// The file.
        path: PathBuf,
        /// The feature.
        what: String,
    },
    /// The geometry cannot be stored in the requested format.
    #[error("{}: cannot write {what} as {format}", path.display())]
    CannotWrite {
        /// Format name.
        format: &'static str,
        /// The file.
        path: PathBuf,
        /// What cannot be written.
        what: String,
    },
    /// The output file exists and overwriting was not allowed.
    #[error("{}: exists; refusing to overwrite (pass --force to replace it)", path.display())]
    WouldOverwrite {
        /// The file.
        path: PathBuf,
    },
    /// The geometry itself is invalid.
    #[error("{}: {source}", path.display())]
    Geometry {
        /// The file.
        path: PathBuf,
        /// The geometry error.
        #[source]
        source: marr_geom::GeomError,
    },
}

impl IoError {
    /// Shorthand for a [`IoError::Parse`].
    pub fn parse(
        format: &'static str,
        path: &std::path::Path,
        location: Location,
        message: impl Into<String>,
    ) -> Self {
        IoError::Parse {
            format,
            path: path.to_path_buf(),
            location,
            message: message.into(),
        }
    }
}
