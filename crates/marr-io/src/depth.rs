//! Depth images: 16-bit grey PNG and TIFF with pinhole intrinsics, and Open3D's camera JSON.
//!
//! **Reading.** A 16-bit single-channel image (PNG through the `png` crate, TIFF through the
//! `tiff` crate) becomes a [`Geometry::Range`] built by [`RangeImage::from_depth`] with
//! [`SensorModel::Pinhole`]: depth in metres is `value / ReadOptions::depth_units_per_m`
//! (1000 for Redwood / PrimeSense / Kinect millimetres, 5000 for TUM), 0 means no return, and
//! depths at or beyond `ReadOptions::max_depth_m` are treated as no return too. The
//! intrinsics are `ReadOptions::intrinsics`, or the PrimeSense default (525, 525, 319.5,
//! 239.5) when none is given — pass the real ones ([`read_intrinsics_json`]) for any other
//! camera. Anything but 16-bit grey (8-bit PNG, RGB, float TIFF) is an error that says what
//! the file holds.
//!
//! **Memory.** A header alone cannot make the reader allocate: before the image buffer is
//! allocated, the claimed `width x height` is checked against what the file can hold (a
//! PNG's deflate data expands at most 1032-fold, so a 94-byte file cannot hold 10^12
//! pixels) and against [`ReadOptions::max_memory_bytes`] at [`READ_BYTES_PER_PIXEL`] bytes
//! per pixel (the default 4 GiB admits 130 M pixels; a 20,000 x 20,000 deflate bomb is
//! refused). Either failure is [`IoError::TooLarge`] naming the file, the claimed size and
//! the memory it would need. The decoders' own buffers are bounded by their limits (64 MiB
//! for the PNG decoder's rows; the TIFF decoder's image buffer by the same budget).
//!
//! **Writing.** A range image whose sensor is pinhole or orthographic is written as 16-bit
//! grey PNG ([`Format::DepthPng`]) or uncompressed TIFF ([`Format::DepthTiff`]) holding
//! `round(z * depth_units_per_m)` (`WriteOptions::depth_units_per_m`, default 1000 =
//! millimetres). Quantisation: the stored depth is within `0.5 / depth_units_per_m` metres of
//! the point's z (0.5 mm at the default); depths beyond `65535 / depth_units_per_m` saturate
//! at 65535; invalid pixels, and depths that round to 0, are written as 0 (no return). Only
//! z is stored: x and y are recovered from the pixel and the intrinsics on reading, and the
//! intrinsics themselves are not in the image (write them with [`write_intrinsics_json`]).
//!
//! Written by hand: only the mapping between pixels and metres; decoding and encoding are
//! the `png` and `tiff` crates', JSON is `serde_json`'s.

use crate::{Document, Format, Geometry, IoError, Location, Meta, ReadOptions, WriteOptions};
use marr_geom::{GeomError, PinholeIntrinsics, RangeImage, SensorModel};
use std::io::{Cursor, Write};
use std::path::Path;

/// A pinhole camera as Open3D's `PinholeCameraIntrinsic` JSON holds it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraIntrinsics {
    /// Focal lengths and principal point (pixels).
    pub intrinsics: PinholeIntrinsics,
    /// Image width (pixels).
    pub width: usize,
    /// Image height (pixels).
    pub height: usize,
}

/// 16-bit depth samples as stored in the file, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthPixels {
    /// Number of columns.
    pub width: usize,
    /// Number of rows.
    pub height: usize,
    /// Stored values (`depth_units_per_m` per metre; 0 = no return).
    pub values: Vec<u16>,
}

fn invalid_option(name: &'static str, reason: String, path: &Path) -> IoError {
    IoError::Geometry {
        path: path.to_path_buf(),
        source: GeomError::InvalidParameter { name, reason },
    }
}

/// Bytes [`read`] allocates per pixel at its peak: the `f64` depth map (8) while the range
/// image's `Point3<f64>` (24) and validity flag (1) are filled. The 16-bit samples (2 + 2
/// while decoding) are freed by then.
pub const READ_BYTES_PER_PIXEL: u64 = 33;

/// Bytes [`decode_depth_pixels`] allocates per pixel: the decoded buffer and the samples.
const DECODE_BYTES_PER_PIXEL: u64 = 4;

/// The most bytes deflate can expand one compressed byte to: a length/distance pair of at
/// least 2 bits yields at most 258 bytes (RFC 1951), 258 * 8 / 2 = 1032.
const DEFLATE_MAX_EXPANSION: u64 = 1032;

/// The PNG decoder's limit for its own buffers (rows being unfiltered, chunk data).
const PNG_DECODER_LIMIT_BYTES: usize = 64 << 20;

/// Refuses an image of `w x h` pixels of `sample_bytes` each before its buffers are
/// allocated: the stored samples must fit in what `payload_bytes` of compressed data can
/// expand to (`None`: no such bound), and `w * h * bytes_per_pixel` in `max_memory_bytes`.
fn check_image_size(
    format: &'static str,
    path: &Path,
    (w, h, sample_bytes): (u64, u64, u64),
    payload_bytes: Option<(u64, u64)>,
    bytes_per_pixel: u64,
    max_memory_bytes: u64,
) -> Result<(), IoError> {
    let pixels = w.saturating_mul(h);
    let needed_bytes = pixels.saturating_mul(bytes_per_pixel);
    let stored = pixels.saturating_mul(sample_bytes);
    let too_large = |reason: String| IoError::TooLarge {
        format,
        path: path.to_path_buf(),
        location: Location::File,
        declared: format!("{w} x {h} {}-bit pixels", 8 * sample_bytes),
        needed_bytes,
        reason,
    };
    if let Some((payload, ratio)) = payload_bytes {
        let most = payload.saturating_mul(ratio);
        if stored > most {
            return Err(too_large(format!(
                "the header lies: the file's {payload} bytes can expand to at most {} ({ratio}-fold), not the {} its samples take",
                crate::error::human_bytes(most),
                crate::error::human_bytes(stored)
            )));
        }
    }
    if needed_bytes > max_memory_bytes {
        return Err(too_large(format!(
            "more than the {} limit ({} pixels at {bytes_per_pixel} bytes each; raise ReadOptions::max_memory_bytes to read it)",
            crate::error::human_bytes(max_memory_bytes),
            max_memory_bytes / bytes_per_pixel
        )));
    }
    Ok(())
}

/// Width and height from a PNG's `IHDR` (the first chunk), for error messages.
fn png_ihdr_size(bytes: &[u8]) -> Option<(u32, u32)> {
    if bytes.get(12..16)? != b"IHDR" {
        return None;
    }
    let w = u32::from_be_bytes(bytes.get(16..20)?.try_into().ok()?);
    let h = u32::from_be_bytes(bytes.get(20..24)?.try_into().ok()?);
    Some((w, h))
}

/// What [`decode_grey_png`] accepts and how it names it.
pub(crate) struct GreyPngSpec {
    /// The format in errors (`depth PNG`, `label PNG`).
    pub format: &'static str,
    /// The bit depths read (8 and/or 16).
    pub depths: &'static [png::BitDepth],
    /// What the format must be, in errors (`16-bit grey`).
    pub expected: &'static str,
    /// Bytes the caller allocates per pixel at its peak (for the memory limit).
    pub bytes_per_pixel: u64,
    /// The memory limit (bytes).
    pub max_memory_bytes: u64,
}

/// Grey PNG samples, row-major, widened to 16 bits.
pub(crate) struct GreySamples {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// One value per pixel.
    pub values: Vec<u16>,
}

/// Decodes an 8- or 16-bit grey PNG (as `spec` allows) with its claimed size checked
/// against what the file can hold and the memory limit before any image buffer is
/// allocated (module docs, "Memory").
pub(crate) fn decode_grey_png(
    bytes: &[u8],
    path: &Path,
    spec: &GreyPngSpec,
) -> Result<GreySamples, IoError> {
    let (format, bytes_per_pixel, max_memory_bytes) =
        (spec.format, spec.bytes_per_pixel, spec.max_memory_bytes);
    let err = |m: String| IoError::parse(format, path, Location::File, m);
    let limits = png::Limits {
        bytes: PNG_DECODER_LIMIT_BYTES.min(usize::try_from(max_memory_bytes).unwrap_or(usize::MAX)),
    };
    let mut dec = png::Decoder::new_with_limits(Cursor::new(bytes), limits);
    dec.set_transformations(png::Transformations::IDENTITY);
    let mut reader = dec
        .read_info()
        .map_err(|e| match (e, png_ihdr_size(bytes)) {
            (png::DecodingError::LimitsExceeded, Some((w, h))) => IoError::TooLarge {
                format,
                path: path.to_path_buf(),
                location: Location::File,
                declared: format!("{w} x {h} pixels"),
                needed_bytes: u64::from(w)
                    .saturating_mul(u64::from(h))
                    .saturating_mul(bytes_per_pixel),
                reason: format!(
                    "the PNG decoder's buffers alone exceed its {} limit",
                    crate::error::human_bytes(limits.bytes as u64)
                ),
            },
            (e, _) => err(format!("cannot decode: {e}")),
        })?;
    let info = reader.info();
    let (w, h, color, depth) = (info.width, info.height, info.color_type, info.bit_depth);
    if color != png::ColorType::Grayscale || !spec.depths.contains(&depth) {
        return Err(IoError::Unsupported {
            format,
            path: path.to_path_buf(),
            what: format!(
                "{format} must be {}, got {}-bit {color:?}",
                spec.expected, depth as u8
            ),
        });
    }
    let sample_bytes: usize = if depth == png::BitDepth::Sixteen {
        2
    } else {
        1
    };
    check_image_size(
        format,
        path,
        (u64::from(w), u64::from(h), sample_bytes as u64),
        Some((bytes.len() as u64, DEFLATE_MAX_EXPANSION)),
        bytes_per_pixel,
        max_memory_bytes,
    )?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| err(format!("{w} x {h} pixels is too large")))?;
    let mut buf = vec![0u8; size];
    let frame = reader
        .next_frame(&mut buf)
        .map_err(|e| err(format!("cannot decode: {e}")))?;
    let (w, h) = (w as usize, h as usize);
    let line = frame.line_size;
    if line < w * sample_bytes || buf.len() < line * h {
        return Err(err(format!(
            "decoded {} bytes for {w} x {h} {}-bit pixels",
            buf.len(),
            8 * sample_bytes
        )));
    }
    let mut values = Vec::with_capacity(w * h);
    for r in 0..h {
        let row = &buf[r * line..r * line + w * sample_bytes];
        if sample_bytes == 2 {
            values.extend(
                row.chunks_exact(2)
                    .map(|c| u16::from_be_bytes([c[0], c[1]])),
            );
        } else {
            values.extend(row.iter().map(|&v| u16::from(v)));
        }
    }
    Ok(GreySamples {
        width: w,
        height: h,
        values,
    })
}

fn decode_png(
    bytes: &[u8],
    path: &Path,
    bytes_per_pixel: u64,
    max_memory_bytes: u64,
) -> Result<DepthPixels, IoError> {
    let g = decode_grey_png(
        bytes,
        path,
        &GreyPngSpec {
            format: "depth PNG",
            depths: &[png::BitDepth::Sixteen],
            expected: "16-bit grey",
            bytes_per_pixel,
            max_memory_bytes,
        },
    )?;
    Ok(DepthPixels {
        width: g.width,
        height: g.height,
        values: g.values,
    })
}

fn decode_tiff(
    bytes: &[u8],
    path: &Path,
    bytes_per_pixel: u64,
    max_memory_bytes: u64,
) -> Result<DepthPixels, IoError> {
    use tiff::decoder::{Decoder, DecodingResult, Limits};
    let err = |m: String| IoError::parse("depth TIFF", path, Location::File, m);
    // The decoded image (2 bytes per pixel) gets the share of the budget its pixels do.
    let mut limits = Limits::default();
    limits.decoding_buffer_size =
        usize::try_from(max_memory_bytes / bytes_per_pixel * 2).unwrap_or(usize::MAX);
    let mut dec = Decoder::new(Cursor::new(bytes))
        .map_err(|e| err(format!("cannot decode: {e}")))?
        .with_limits(limits);
    let (w, h) = dec
        .dimensions()
        .map_err(|e| err(format!("cannot decode: {e}")))?;
    let color = dec
        .colortype()
        .map_err(|e| err(format!("cannot decode: {e}")))?;
    if color != tiff::ColorType::Gray(16) {
        return Err(IoError::Unsupported {
            format: "depth TIFF",
            path: path.to_path_buf(),
            what: format!("depth TIFF must be 16-bit grey, got {color:?}"),
        });
    }
    check_image_size(
        "depth TIFF",
        path,
        (u64::from(w), u64::from(h), 2),
        None,
        bytes_per_pixel,
        max_memory_bytes,
    )?;
    let img = dec
        .read_image()
        .map_err(|e| err(format!("cannot decode: {e}")))?;
    let DecodingResult::U16(values) = img else {
        return Err(err(
            "16-bit grey TIFF did not decode to 16-bit samples".into()
        ));
    };
    let (w, h) = (w as usize, h as usize);
    if values.len() != w * h {
        return Err(err(format!(
            "decoded {} samples for {w} x {h} pixels",
            values.len()
        )));
    }
    Ok(DepthPixels {
        width: w,
        height: h,
        values,
    })
}

/// Decodes a 16-bit grey PNG or TIFF (detected from the magic bytes) without converting units.
///
/// Images whose samples (4 bytes per pixel while decoding) would need more than
/// [`crate::DEFAULT_MAX_MEMORY_BYTES`], or more than a PNG's data can expand to, are refused
/// before allocating (see the module doc).
///
/// # Errors
/// [`IoError::Unsupported`] for anything but 16-bit grey; [`IoError::TooLarge`] for a
/// claimed size the file cannot hold or the memory limit refuses; [`IoError::Parse`] when
/// decoding fails.
pub fn decode_depth_pixels(bytes: &[u8], path: &Path) -> Result<DepthPixels, IoError> {
    decode_pixels(
        bytes,
        path,
        DECODE_BYTES_PER_PIXEL,
        crate::DEFAULT_MAX_MEMORY_BYTES,
    )
}

fn decode_pixels(
    bytes: &[u8],
    path: &Path,
    bytes_per_pixel: u64,
    max_memory_bytes: u64,
) -> Result<DepthPixels, IoError> {
    if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        decode_png(bytes, path, bytes_per_pixel, max_memory_bytes)
    } else if bytes.starts_with(b"II*\0") || bytes.starts_with(b"MM\0*") {
        decode_tiff(bytes, path, bytes_per_pixel, max_memory_bytes)
    } else {
        Err(IoError::UnknownFormat {
            path: path.to_path_buf(),
            hint: "a depth image must be PNG or TIFF".into(),
        })
    }
}

/// Reads a 16-bit depth image into a [`Geometry::Range`] with a pinhole sensor.
///
/// # Errors
/// [`IoError::Unsupported`] for anything but 16-bit grey ("depth PNG must be 16-bit grey, got
/// 8-bit Grayscale"); [`IoError::TooLarge`] for a claimed size the file's data cannot hold
/// or that needs more than `opts.max_memory_bytes` ([`READ_BYTES_PER_PIXEL`] per pixel);
/// [`IoError::Parse`] when decoding fails or the image's size differs from
/// `opts.intrinsics_size`; [`IoError::Geometry`] for `depth_units_per_m <= 0` or
/// non-positive focal lengths.
pub fn read(bytes: &[u8], path: &Path, opts: &ReadOptions) -> Result<Document, IoError> {
    let units = opts.depth_units_per_m;
    if !(units.is_finite() && units > 0.0) {
        return Err(invalid_option(
            "depth_units_per_m",
            format!("must be > 0, got {units}"),
            path,
        ));
    }
    let k = opts.intrinsics.unwrap_or(PinholeIntrinsics::PRIMESENSE);
    if !(k.fx.is_finite() && k.fy.is_finite() && k.fx > 0.0 && k.fy > 0.0) {
        return Err(invalid_option(
            "intrinsics",
            format!("focal lengths must be > 0, got {k:?}"),
            path,
        ));
    }
    let px = decode_pixels(bytes, path, READ_BYTES_PER_PIXEL, opts.max_memory_bytes)?;
    if let Some((w, h)) = opts.intrinsics_size {
        if (w, h) != (px.width, px.height) {
            return Err(IoError::parse(
                "depth image",
                path,
                Location::File,
                format!(
                    "the image is {} x {} pixels but the intrinsics are for {w} x {h}: they \
                     belong to another camera or resolution",
                    px.width, px.height
                ),
            ));
        }
    }
    let max = opts.max_depth_m;
    let sun = opts.depth_encoding == crate::DepthEncoding::SunBitRotated;
    let depth: Vec<f64> = px
        .values
        .iter()
        .map(|&v| {
            let v = if sun { v.rotate_right(3) } else { v };
            let z = f64::from(v) / units;
            if v == 0 || z >= max {
                0.0
            } else {
                z
            }
        })
        .collect();
    let (width, height) = (px.width, px.height);
    drop(px); // the samples are not needed while the range image is built
    let img = RangeImage::from_depth(width, height, &depth, SensorModel::Pinhole(k)).map_err(
        |source| IoError::Geometry {
            path: path.to_path_buf(),
            source,
        },
    )?;
    let meta = Meta {
        comments: vec![format!("depth_units_per_m {units}")],
        ..Default::default()
    };
    Ok(Document {
        geometry: Geometry::Range(img),
        meta,
    })
}

/// The 16-bit values a range image is written as (see the module doc for the quantisation).
///
/// # Errors
/// [`IoError::CannotWrite`] for anything but a range image with a pinhole or orthographic
/// sensor, or a non-positive `depth_units_per_m`.
pub fn encode_depth_pixels(
    doc: &Document,
    opts: &WriteOptions,
    path: &Path,
) -> Result<DepthPixels, IoError> {
    let cannot = |what: String| IoError::CannotWrite {
        format: "depth image",
        path: path.to_path_buf(),
        what,
    };
    let Geometry::Range(r) = &doc.geometry else {
        return Err(cannot(format!(
            "a {} (depth images hold range images)",
            doc.geometry.kind()
        )));
    };
    if !matches!(
        r.sensor,
        SensorModel::Pinhole(_) | SensorModel::Orthographic { .. }
    ) {
        return Err(cannot(format!(
            "a range image with a {} sensor (needs pinhole or orthographic)",
            r.sensor.kind()
        )));
    }
    let units = opts.depth_units_per_m.unwrap_or(1000.0);
    if !(units.is_finite() && units > 0.0) {
        return Err(cannot(format!(
            "with depth_units_per_m = {units} (must be > 0)"
        )));
    }
    r.validate().map_err(|source| IoError::Geometry {
        path: path.to_path_buf(),
        source,
    })?;
    let values = r
        .points
        .iter()
        .zip(&r.valid)
        .map(|(p, &v)| {
            if v && p.z > 0.0 {
                (p.z * units).round().min(65535.0) as u16
            } else {
                0
            }
        })
        .collect();
    Ok(DepthPixels {
        width: r.width,
        height: r.height,
        values,
    })
}

/// Writes a range image as a 16-bit grey PNG or TIFF (`format`).
///
/// # Errors
/// [`IoError::CannotWrite`] (see [`encode_depth_pixels`]), or [`IoError::Io`].
pub fn write(
    doc: &Document,
    format: Format,
    opts: &WriteOptions,
    out: &mut dyn Write,
    path: &Path,
) -> Result<(), IoError> {
    let px = encode_depth_pixels(doc, opts, path)?;
    let cannot = |what: String| IoError::CannotWrite {
        format: "depth image",
        path: path.to_path_buf(),
        what,
    };
    let (w, h) = match (u32::try_from(px.width), u32::try_from(px.height)) {
        (Ok(w), Ok(h)) if w > 0 && h > 0 => (w, h),
        _ => return Err(cannot(format!("a {} x {} image", px.width, px.height))),
    };
    let mut buf: Vec<u8> = Vec::new();
    match format {
        Format::DepthTiff => {
            let mut cur = Cursor::new(&mut buf);
            let mut enc = tiff::encoder::TiffEncoder::new(&mut cur)
                .map_err(|e| cannot(format!("TIFF: {e}")))?;
            enc.write_image::<tiff::encoder::colortype::Gray16>(w, h, &px.values)
                .map_err(|e| cannot(format!("TIFF: {e}")))?;
        }
        _ => {
            let mut enc = png::Encoder::new(&mut buf, w, h);
            enc.set_color(png::ColorType::Grayscale);
            enc.set_depth(png::BitDepth::Sixteen);
            let mut wr = enc
                .write_header()
                .map_err(|e| cannot(format!("PNG: {e}")))?;
            let data: Vec<u8> = px.values.iter().flat_map(|v| v.to_be_bytes()).collect();
            wr.write_image_data(&data)
                .map_err(|e| cannot(format!("PNG: {e}")))?;
            wr.finish().map_err(|e| cannot(format!("PNG: {e}")))?;
        }
    }
    out.write_all(&buf).map_err(crate::format::write_err(path))
}

#[derive(serde::Deserialize, serde::Serialize)]
struct CameraJson {
    width: i64,
    height: i64,
    intrinsic_matrix: Vec<f64>,
}

/// Parses Open3D's camera JSON (`width`, `height`, column-major 3x3 `intrinsic_matrix`).
///
/// # Errors
/// [`IoError::Parse`] for malformed JSON, a matrix that is not 9 numbers, a skewed or
/// non-pinhole matrix (row-major input is caught this way), non-positive focal lengths or
/// image size.
pub fn parse_intrinsics_json(text: &str, path: &Path) -> Result<CameraIntrinsics, IoError> {
    let err = |loc: Location, m: String| IoError::parse("camera JSON", path, loc, m);
    let j: CameraJson = serde_json::from_str(text)
        .map_err(|e| err(Location::Line(e.line().max(1)), format!("{e}")))?;
    let m = &j.intrinsic_matrix;
    if m.len() != 9 {
        return Err(err(
            Location::File,
            format!("intrinsic_matrix needs 9 numbers, got {}", m.len()),
        ));
    }
    // Column-major: [fx, 0, 0, s, fy, 0, cx, cy, 1].
    if m[1] != 0.0 || m[2] != 0.0 || m[3] != 0.0 || m[5] != 0.0 || m[8] != 1.0 {
        return Err(err(
            Location::File,
            format!("intrinsic_matrix {m:?} is not a column-major pinhole matrix [fx,0,0, 0,fy,0, cx,cy,1]"),
        ));
    }
    let k = PinholeIntrinsics {
        fx: m[0],
        fy: m[4],
        cx: m[6],
        cy: m[7],
    };
    if !(k.fx > 0.0
        && k.fy > 0.0
        && k.cx.is_finite()
        && k.cy.is_finite()
        && k.fx.is_finite()
        && k.fy.is_finite())
    {
        return Err(err(
            Location::File,
            format!("focal lengths must be positive and finite, got {k:?}"),
        ));
    }
    if j.width <= 0 || j.height <= 0 {
        return Err(err(
            Location::File,
            format!(
                "image size must be positive, got {} x {}",
                j.width, j.height
            ),
        ));
    }
    Ok(CameraIntrinsics {
        intrinsics: k,
        width: j.width as usize,
        height: j.height as usize,
    })
}

/// Reads Open3D's camera JSON (e.g. `camera_primesense.json`: fx = fy = 525, cx = 319.5,
/// cy = 239.5, 640 x 480).
///
/// # Errors
/// [`IoError::Io`] when the file cannot be read; [`IoError::UnknownFormat`] or
/// [`IoError::StreamTooLong`] for a pipe or device that holds binary data or does not end
/// within the default read limit (4 GiB); else as [`parse_intrinsics_json`].
pub fn read_intrinsics_json(path: &Path) -> Result<CameraIntrinsics, IoError> {
    let bytes = crate::format::read_text_input(path, crate::DEFAULT_MAX_MEMORY_BYTES)
        .map_err(|e| e.into_io_error(path))?;
    let text = String::from_utf8(bytes).map_err(|_| IoError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            "stream did not contain valid UTF-8",
        ),
    })?;
    parse_intrinsics_json(&text, path)
}

/// Open3D's camera JSON for `cam` (column-major `intrinsic_matrix`).
pub fn intrinsics_json(cam: &CameraIntrinsics) -> String {
    let k = cam.intrinsics;
    let j = CameraJson {
        width: cam.width as i64,
        height: cam.height as i64,
        intrinsic_matrix: vec![k.fx, 0.0, 0.0, 0.0, k.fy, 0.0, k.cx, k.cy, 1.0],
    };
    serde_json::to_string_pretty(&j).unwrap_or_default()
}

/// Writes Open3D's camera JSON to `path`, whole ([`crate::output::write_file`]: an existing
/// file or link is replaced only with `opts.overwrite`, a link never followed).
///
/// # Errors
/// [`IoError::WouldOverwrite`] or [`IoError::Io`].
pub fn write_intrinsics_json(
    cam: &CameraIntrinsics,
    path: &Path,
    opts: &WriteOptions,
) -> Result<(), IoError> {
    crate::output::write_file(path, intrinsics_json(cam).as_bytes(), opts.overwrite)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sun_bit_rotated_depth_is_undone() {
        // SUN RGB-D stores v rotated left by 3 bits; 1234 mm -> 9872 | (1234 >> 13) = 9872.
        let stored = [1234u16.rotate_left(3), 0, 40000u16.rotate_left(3)];
        let mut bytes = Vec::new();
        {
            let mut e = png::Encoder::new(&mut bytes, 3, 1);
            e.set_color(png::ColorType::Grayscale);
            e.set_depth(png::BitDepth::Sixteen);
            let mut w = e.write_header().unwrap();
            let data: Vec<u8> = stored.iter().flat_map(|v| v.to_be_bytes()).collect();
            w.write_image_data(&data).unwrap();
        }
        let opts = ReadOptions {
            depth_encoding: crate::DepthEncoding::SunBitRotated,
            ..Default::default()
        };
        let doc = read(&bytes, Path::new("sun.png"), &opts).unwrap();
        let Geometry::Range(r) = doc.geometry else {
            panic!("a range image")
        };
        assert!((r.points[0].z - 1.234).abs() < 1e-12, "{}", r.points[0].z);
        assert!(!r.valid[1], "0 stays no return");
        assert!(
            (r.points[2].z - 40.0).abs() < 1e-12,
            "values above 8191 mm survive the rotation"
        );
        let lin = read(&bytes, Path::new("sun.png"), &ReadOptions::default()).unwrap();
        let Geometry::Range(l) = lin.geometry else {
            panic!("a range image")
        };
        assert!(
            (l.points[0].z - 9.872).abs() < 1e-12,
            "read linearly it is 8x too far"
        );
    }
}
