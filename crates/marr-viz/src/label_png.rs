//! Label images as 16-bit (or 8-bit) grey PNGs: the file form of a segmentation or of the
//! simulator's ground truth (0 = no label), written by `marr scan` and `marr segment` and
//! read by `marr eval-seg`.
//!
//! **In:** row-major labels (`u32`; one label per pixel of a `width x height` grid).
//! **Out:** PNG bytes (16-bit grey, big-endian as PNG stores it; labels above 65535 are
//! clamped to 65535), and back. Decoding accepts 8-bit grey as well. File reading and
//! writing stays with the caller (`marr_io::output::write_file` writes whole).

use crate::error::VizError;

/// A label image decoded from a PNG.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelImage {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Row-major labels (0 = none).
    pub labels: Vec<u32>,
}

/// Encodes row-major labels as a 16-bit grey PNG (labels above 65535 are clamped).
///
/// # Errors
/// [`VizError::LabelPng`] when a side does not fit in `u32` or the encoder fails (a label
/// count other than `width * height`).
///
/// # Example
/// ```
/// let png = marr_viz::encode_label_png(&[0, 1, 2, 70_000], 2, 2).unwrap();
/// let back = marr_viz::decode_label_png(&png).unwrap();
/// assert_eq!(back.labels, vec![0, 1, 2, 65_535]);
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

/// Decodes a 16-bit or 8-bit grey PNG as labels.
///
/// # Errors
/// [`VizError::LabelPng`] when the bytes cannot be decoded or the PNG is not 8- or 16-bit
/// grey.
pub fn decode_label_png(bytes: &[u8]) -> Result<LabelImage, VizError> {
    let err = |reason: String| VizError::LabelPng { reason };
    let mut dec = png::Decoder::new(std::io::Cursor::new(bytes));
    dec.set_transformations(png::Transformations::IDENTITY);
    let mut reader = dec
        .read_info()
        .map_err(|e| err(format!("cannot decode: {e}")))?;
    let info = reader.info();
    let (w, h, color, depth) = (info.width, info.height, info.color_type, info.bit_depth);
    if color != png::ColorType::Grayscale {
        return Err(err(format!("label PNG must be grey, got {color:?}")));
    }
    let bytes_per = match depth {
        png::BitDepth::Sixteen => 2,
        png::BitDepth::Eight => 1,
        other => {
            return Err(err(format!(
                "label PNG must be 8- or 16-bit, got {other:?}"
            )))
        }
    };
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| err(format!("{w} x {h} pixels is too large")))?;
    let mut buf = vec![0u8; size];
    let frame = reader
        .next_frame(&mut buf)
        .map_err(|e| err(format!("cannot decode: {e}")))?;
    let (w, h) = (w as usize, h as usize);
    let line = frame.line_size;
    if line < w * bytes_per || buf.len() < line * h {
        return Err(err(format!(
            "decoded {} bytes for {w} x {h} pixels",
            buf.len()
        )));
    }
    let mut labels = Vec::with_capacity(w * h);
    for r in 0..h {
        let row = &buf[r * line..r * line + w * bytes_per];
        if bytes_per == 2 {
            labels.extend(
                row.chunks_exact(2)
                    .map(|c| u16::from_be_bytes([c[0], c[1]]) as u32),
            );
        } else {
            labels.extend(row.iter().map(|&v| v as u32));
        }
    }
    Ok(LabelImage {
        width: w,
        height: h,
        labels,
    })
}
