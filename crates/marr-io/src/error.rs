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
    /// The file declares more data than marr will decode from it: more than its own bytes
    /// can hold (a lying header), or more memory than [`crate::ReadOptions::max_memory_bytes`]
    /// allows (a decompression bomb). Raised before the memory is allocated.
    #[error("{}: {format} {location}: {declared} would need {} of memory; {reason}", path.display(), human_bytes(*needed_bytes))]
    TooLarge {
        /// Format name.
        format: &'static str,
        /// The file.
        path: PathBuf,
        /// Where the size is declared.
        location: Location,
        /// What the file declares (`1000000 x 1000000 16-bit pixels`).
        declared: String,
        /// Bytes the reader would allocate for it.
        needed_bytes: u64,
        /// Why that is refused (the limit, or what the compressed data can expand to).
        reason: String,
    },
    /// An input that is not a regular file (a pipe, a device such as `/dev/zero`) did not end
    /// within the read limit.
    #[error("{}: not a regular file ({kind}) and longer than the {} read limit (ReadOptions::max_memory_bytes)", path.display(), human_bytes(*limit_bytes))]
    StreamTooLong {
        /// The path.
        path: PathBuf,
        /// What the path is (`character device`, `FIFO`, `socket`, ...).
        kind: &'static str,
        /// The limit that was reached, in bytes.
        limit_bytes: u64,
    },
    /// Two images that must be registered pixel for pixel (colour and depth) differ in size.
    #[error("{}: {what} is {got_width} x {got_height} but must be {expected_width} x {expected_height} (registered pixel for pixel to {})", path.display(), other.display())]
    SizeMismatch {
        /// The file whose size is wrong.
        path: PathBuf,
        /// What it holds (`colour image`).
        what: &'static str,
        /// Its columns.
        got_width: usize,
        /// Its rows.
        got_height: usize,
        /// The columns it must have.
        expected_width: usize,
        /// The rows it must have.
        expected_height: usize,
        /// The file it must match.
        other: PathBuf,
    },
    /// An association file (`rgbd.match`, TUM `associations.txt`) exists beside a frame but
    /// does not list it.
    #[error("{}: no entry for {}", path.display(), entry.display())]
    MissingAssociation {
        /// The association file.
        path: PathBuf,
        /// The frame it should list.
        entry: PathBuf,
    },
    /// A pose file is malformed or does not fit the views it should pose (`crate::pose`).
    #[error("pose file {}: {reason}", path.display())]
    Pose {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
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

/// `n` bytes with a binary unit (`2.0 TiB`, `512 MiB`, `94 B`) for error messages.
pub fn human_bytes(n: u64) -> String {
    const UNITS: [&str; 6] = ["B", "KiB", "MiB", "GiB", "TiB", "PiB"];
    let mut v = n as f64;
    let mut u = 0;
    while v >= 1024.0 && u + 1 < UNITS.len() {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{n} B")
    } else {
        format!("{v:.1} {}", UNITS[u])
    }
}

#[cfg(test)]
mod tests {
    use super::human_bytes;

    #[test]
    fn human_bytes_uses_binary_units() {
        assert_eq!(human_bytes(94), "94 B");
        assert_eq!(human_bytes(1536), "1.5 KiB");
        assert_eq!(human_bytes(4 << 30), "4.0 GiB");
        assert_eq!(human_bytes(2_000_000_000_000), "1.8 TiB");
    }
}
