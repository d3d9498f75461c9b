//! STL reader and writer (in progress).

use crate::{Document, IoError, ReadOptions, WriteOptions};
use std::io::Write;
use std::path::Path;

/// Reads a STL file from memory.
///
/// # Errors
/// [`IoError`] naming the file and position.
pub fn read(_bytes: &[u8], path: &Path, _opts: &ReadOptions) -> Result<Document, IoError> {
    Err(IoError::Unsupported { format: "STL", path: path.to_path_buf(), what: "reading (in progress)".into() })
}

/// Writes a document as STL.
///
/// # Errors
/// [`IoError::CannotWrite`] when the geometry does not fit.
pub fn write(_doc: &Document, _opts: &WriteOptions, _out: &mut dyn Write, path: &Path) -> Result<(), IoError> {
    Err(IoError::Unsupported { format: "STL", path: path.to_path_buf(), what: "writing (in progress)".into() })
}

/// Whether `bytes` is a binary STL: `84 + 50 * n == len` with `n` the u32 at byte 80. A
/// leading `solid` does not make a file ASCII (several CAD exporters write it in binary
/// headers).
pub fn is_binary_stl(bytes: &[u8]) -> bool {
    if bytes.len() < 84 {
        return false;
    }
    let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as u64;
    84 + 50 * n == bytes.len() as u64
}
