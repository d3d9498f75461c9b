//! Pictures: the `marr-viz` crate re-exported whole (colour maps, label pictures and their
//! previews, colour bars, legends, the mesh and point rasteriser, bitmap text, PNG bytes),
//! plus [`save_png`], which writes a picture whole through `marr-io` (the one place that
//! knows how files are replaced).

pub use marr_viz::*;

use image::RgbImage;
use std::path::Path;

/// Saves a picture as PNG, whole (`marr_io::output::write_file`: temporary sibling, then
/// rename; a link is replaced, never followed), refusing to replace an existing file unless
/// `overwrite`.
///
/// # Errors
/// A message naming the file when it exists (and `overwrite` is false), cannot be encoded or
/// cannot be written.
pub fn save_png(img: &RgbImage, path: &Path, overwrite: bool) -> Result<(), String> {
    let bytes = encode_png(img).map_err(|e| format!("{}: {e}", path.display()))?;
    marr_io::output::write_file(path, &bytes, overwrite).map_err(|e| e.to_string())
}
