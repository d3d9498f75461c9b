//! Depth images (16-bit PNG / TIFF) with pinhole intrinsics (in progress).

use crate::{Document, Format, IoError, ReadOptions, WriteOptions};
use std::io::Write;
use std::path::Path;

/// Reads a 16-bit depth image into a range image.
///
/// # Errors
/// [`IoError`] naming the file.
pub fn read(_bytes: &[u8], path: &Path, _opts: &ReadOptions) -> Result<Document, IoError> {
    Err(IoError::Unsupported { format: "depth", path: path.to_path_buf(), what: "reading (in progress)".into() })
}

/// Writes a range image as a 16-bit depth image.
///
/// # Errors
/// [`IoError::CannotWrite`] for anything but a range image.
pub fn write(_doc: &Document, _format: Format, _opts: &WriteOptions, _out: &mut dyn Write, path: &Path) -> Result<(), IoError> {
    Err(IoError::Unsupported { format: "depth", path: path.to_path_buf(), what: "writing (in progress)".into() })
}
