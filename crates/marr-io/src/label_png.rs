//! Label images as 16-bit (or 8-bit) grey PNGs, read: the file form of a segmentation or of
//! the simulator's ground truth (0 = no label), written by `marr scan` and `marr segment`
//! (through `marr_viz::encode_label_png`) and read by `marr eval-seg`.
//!
//! **In:** PNG bytes, 8- or 16-bit grey (16-bit big-endian as PNG stores it). **Out:** a
//! [`LabelImage`], row-major `u32` labels. Like the depth reader ([`crate::depth`]), the
//! decoder never sizes a buffer from the header alone: the claimed `width x height` is
//! checked against what the file's deflate data can expand to and against
//! [`crate::DEFAULT_MAX_MEMORY_BYTES`] at [`LABEL_BYTES_PER_PIXEL`] bytes per pixel first
//! ([`IoError::TooLarge`]), so a 100-byte file claiming 10^12 pixels is refused.
//!
//! Written by hand: only the sample layout; decoding is the `png` crate's.

use crate::depth::{decode_grey_png, GreyPngSpec};
use crate::IoError;
use std::path::Path;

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

/// Bytes [`decode_label_png`] allocates per pixel at its peak: the decoded rows (at most
/// 2), the 16-bit samples (2) and the `u32` labels (4).
pub const LABEL_BYTES_PER_PIXEL: u64 = 8;

/// Decodes a 16-bit or 8-bit grey PNG as labels; `path` names the file in errors.
///
/// # Errors
/// [`IoError::Unsupported`] for anything but 8- or 16-bit grey; [`IoError::TooLarge`] for a
/// claimed size the file's data cannot hold or that needs more than
/// [`crate::DEFAULT_MAX_MEMORY_BYTES`]; [`IoError::Parse`] when decoding fails.
///
/// # Example
/// ```
/// use std::path::Path;
/// let e = marr_io::label_png::decode_label_png(b"not a PNG", Path::new("labels.png"));
/// assert!(e.unwrap_err().to_string().contains("labels.png"));
/// ```
pub fn decode_label_png(bytes: &[u8], path: &Path) -> Result<LabelImage, IoError> {
    let g = decode_grey_png(
        bytes,
        path,
        &GreyPngSpec {
            format: "label PNG",
            depths: &[png::BitDepth::Eight, png::BitDepth::Sixteen],
            expected: "8- or 16-bit grey",
            bytes_per_pixel: LABEL_BYTES_PER_PIXEL,
            max_memory_bytes: crate::DEFAULT_MAX_MEMORY_BYTES,
        },
    )?;
    Ok(LabelImage {
        width: g.width,
        height: g.height,
        labels: g.values.into_iter().map(u32::from).collect(),
    })
}

/// Reads a label PNG file ([`decode_label_png`]).
///
/// # Errors
/// [`IoError::Io`] when the file cannot be read, else as [`decode_label_png`].
pub fn read_label_png(path: &Path) -> Result<LabelImage, IoError> {
    let bytes = std::fs::read(path).map_err(|source| IoError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    decode_label_png(&bytes, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grey_png(w: u32, h: u32, depth: png::BitDepth, data: &[u8]) -> Vec<u8> {
        let mut buf = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut buf, w, h);
            enc.set_color(png::ColorType::Grayscale);
            enc.set_depth(depth);
            let mut wr = enc.write_header().unwrap();
            wr.write_image_data(data).unwrap();
            wr.finish().unwrap();
        }
        buf
    }

    #[test]
    fn sixteen_and_eight_bit_grey_decode_row_major() {
        let p = Path::new("labels.png");
        let sixteen: Vec<u8> = [0u16, 1, 2, 65_535, 300, 7]
            .iter()
            .flat_map(|v| v.to_be_bytes())
            .collect();
        let l = decode_label_png(&grey_png(3, 2, png::BitDepth::Sixteen, &sixteen), p).unwrap();
        assert_eq!((l.width, l.height), (3, 2));
        assert_eq!(l.labels, vec![0, 1, 2, 65_535, 300, 7]);
        let l =
            decode_label_png(&grey_png(2, 2, png::BitDepth::Eight, &[0, 9, 255, 1]), p).unwrap();
        assert_eq!(l.labels, vec![0, 9, 255, 1]);
    }

    #[test]
    fn colour_and_lying_headers_are_refused_before_allocating() {
        let p = Path::new("labels.png");
        let mut rgb = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut rgb, 1, 1);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut wr = enc.write_header().unwrap();
            wr.write_image_data(&[1, 2, 3]).unwrap();
            wr.finish().unwrap();
        }
        let e = decode_label_png(&rgb, p).unwrap_err();
        assert!(matches!(e, IoError::Unsupported { .. }), "{e}");
        assert!(e.to_string().contains("8- or 16-bit grey"), "{e}");
        // A 1 x 1 image whose header is rewritten to claim 60,000 x 60,000 pixels (3.6e9
        // samples from a file of under 100 bytes): the header lies, refused by size.
        let mut lying = grey_png(1, 1, png::BitDepth::Sixteen, &[0, 1]);
        lying[16..20].copy_from_slice(&60_000u32.to_be_bytes());
        lying[20..24].copy_from_slice(&60_000u32.to_be_bytes());
        let crc = crc32(&lying[12..29]);
        lying[29..33].copy_from_slice(&crc.to_be_bytes());
        let e = decode_label_png(&lying, p).unwrap_err();
        assert!(matches!(e, IoError::TooLarge { .. }), "{e}");
    }

    /// CRC-32 (ISO-HDLC) of a PNG chunk's type and data.
    fn crc32(bytes: &[u8]) -> u32 {
        let mut c = 0xffff_ffffu32;
        for &b in bytes {
            c ^= u32::from(b);
            for _ in 0..8 {
                c = if c & 1 != 0 {
                    0xedb8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
        }
        !c
    }
}
