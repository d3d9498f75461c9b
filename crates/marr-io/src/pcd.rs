//! PCD reader and writer (in progress).

use crate::{Document, IoError, ReadOptions, WriteOptions};
use std::io::Write;
use std::path::Path;

/// Reads a PCD file from memory.
///
/// # Errors
/// [`IoError`] naming the file and position.
pub fn read(_bytes: &[u8], path: &Path, _opts: &ReadOptions) -> Result<Document, IoError> {
    Err(IoError::Unsupported { format: "PCD", path: path.to_path_buf(), what: "reading (in progress)".into() })
}

/// Writes a document as PCD.
///
/// # Errors
/// [`IoError::CannotWrite`] when the geometry does not fit.
pub fn write(_doc: &Document, _opts: &WriteOptions, _out: &mut dyn Write, path: &Path) -> Result<(), IoError> {
    Err(IoError::Unsupported { format: "PCD", path: path.to_path_buf(), what: "writing (in progress)".into() })
}
