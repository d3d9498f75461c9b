//! Label images as 16-bit grey PNGs: the file form of a segmentation or of the simulator's
//! ground truth (0 = no label), written by `marr scan` and `marr segment` and read by
//! `marr eval-seg` (decoding is `marr_io::label_png`'s, which bounds what a header can make
//! it allocate).
//!
//! **In:** row-major labels (`u32`; one label per pixel of a `width x height` grid).
//! **Out:** PNG bytes (16-bit grey, big-endian as PNG stores it; labels above 65535 are
//! clamped to 65535). File writing stays with the caller (`marr_io::output::write_file`
//! writes whole).

use crate::error::VizError;

/// Encodes row-major labels as a 16-bit grey PNG (labels above 65535 are clamped).
///
/// # Errors
/// [`VizError::LabelPng`] when a side does not fit in `u32` or the encoder fails (a label
/// count other than `width * height`).
///
/// # Example
/// ```
/// let png = marr_viz::encode_label_png(&[0, 1, 2, 70_000], 2, 2).unwrap();
/// assert!(png.starts_with(b"\x89PNG\r\n\x1a\n"));
/// ```
pub fn encode_label_png(labels: &[u32], width: usize, height: usize) -> Result<Vec<u8>, VizError> {
    let err = |reason: String| VizError::LabelPng { reason };
    let (w32, h32) = (
        u32::try_from(width).map_err(|_| err("width exceeds u32".into()))?,
        u32::try_from(height).map_err(|_| err("height exceeds u32".into()))?,
    );
    let mut buf = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut buf, w32, h32);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Sixteen);
        let mut writer = enc.write_header().map_err(|e| err(e.to_string()))?;
        let bytes: Vec<u8> = labels
            .iter()
            .flat_map(|v| (u16::try_from(*v).unwrap_or(u16::MAX)).to_be_bytes())
            .collect();
        writer
            .write_image_data(&bytes)
            .map_err(|e| err(e.to_string()))?;
        writer.finish().map_err(|e| err(e.to_string()))?;
    }
    Ok(buf)
}
