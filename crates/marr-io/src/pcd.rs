//! PCD (Point Cloud Library) reader and writer: `VERSION` 0.5 and 0.7, `DATA` ascii, binary
//! and binary_compressed.
//!
//! ## Reading
//! - **Header** ([`read_header`]): `# .PCD v...` banner and other `#` comments anywhere
//!   before `DATA`; v0.5 files without `COUNT` / `VIEWPOINT`; `SIZE`, `TYPE`, `COUNT` default
//!   to 4, `F`, 1. `POINTS` must equal `WIDTH * HEIGHT`.
//! - **Bodies.** `ascii`: one point per line, all `COUNT` values of every field (padding
//!   `_` included) in order; text after the last point is ignored, as PCL does. Floats are
//!   parsed by the standard library (an Eisel-Lemire / fast_float parser), `F 4` values via
//!   `f32` so they equal what PCL holds in memory. `binary`: packed little-endian records,
//!   point-major. `binary_compressed`: `u32` compressed size, `u32` uncompressed size, an
//!   LZF block ([`lzf`](self) by hand, see there) whose content is **field-major**.
//! - **Fields.** `x y z` -> positions (any numeric type, held as `f64`); `normal_x normal_y
//!   normal_z` -> normals; `rgba` (`U 4`, packed `0xAARRGGBB`) or `rgb` (`U 4`, or `F 4`
//!   holding the same four bytes) -> colours; for `rgb` the alpha byte is ignored and set to
//!   255 (PCL leaves it 0 in old files); in ascii an `rgb F` token that is a plain integer is
//!   the packed value (PCL >= 1.8 writes it so), any other token a float whose bits are the
//!   packed value; `label` of TYPE `U` -> labels; every other field -> a
//!   [`marr_geom::ScalarField`] of the stored [`marr_geom::ScalarKind`] (`I 8` / `U 8` become
//!   `F64`), a field with `COUNT n > 1` (an FPFH histogram) -> `n` scalars `name_0 ..
//!   name_{n-1}`; `_` padding is skipped. A file without `x y z` is refused as
//!   [`IoError::Unsupported`] (a feature file, not geometry).
//! - **Organised** files (`WIDTH > 1` and `HEIGHT > 1`) become [`Geometry::Range`] with
//!   [`SensorModel::Scanner`] (PCD holds no intrinsics), the points as stored (NaN x/y/z =
//!   invalid pixel), `world_from_sensor` from `VIEWPOINT`, colours and labels per pixel, and
//!   normals kept as the scalars `normal_x/y/z` (a range image has no normal array). `WIDTH 1`
//!   or `HEIGHT 1` files (PCL's `colored_cloud.pcd` is `WIDTH 1 HEIGHT 1000`) are lists and
//!   become [`Geometry::Cloud`], NaN points included.
//! - **VIEWPOINT** `tx ty tz qw qx qy qz` is the sensor pose in the cloud's frame. A cloud
//!   gets `viewpoint = Some(..)` only when it is not the identity (so writing a cloud without
//!   a viewpoint and reading it back gives `None` again). The points are never moved: PCL's
//!   Kinect frames hold optical-frame points (z > 0) with `VIEWPOINT 0 0 0 0 1 0 0`.
//! - **Safety.** Counts are checked against the bytes present before anything is allocated
//!   (a header claiming 10^12 points is an error at once); an LZF block may expand at most
//!   88-fold (a 3-byte back-reference yields at most 264 bytes), and a `binary_compressed`
//!   body whose points would need more than [`ReadOptions::max_memory_bytes`] (default
//!   4 GiB: the decompressed block plus 8 bytes per value and 24 per point) is refused as
//!   [`IoError::TooLarge`] before decompressing (a 15 MB LZF bomb declaring 110 M points
//!   would need 5.3 GB); every error names the header line or the byte offset.
//!
//! ## Writing
//! [`WriteOptions::encoding`] `Ascii`, `BinaryLittleEndian` or `BinaryCompressed`
//! (`BinaryBigEndian`, which PCD lacks, falls back to little-endian binary). VERSION 0.7
//! headers as PCL writes them. Positions are `F 4` (PCL's convention) unless rounding to
//! `f32` would move a coordinate by more than [`F32_POSITION_TOLERANCE_M`] or overflow
//! (georeferenced coordinates), then `F 8`; normals `normal_x/y/z F 4`; colours `rgba U 4`
//! (PCL's `PointXYZRGBA`, read by PCL and Open3D); labels `label U 4`; scalars by their
//! kind, widened to `F 8` when a value does not fit an integer kind. A range image is
//! written organised (`WIDTH` x `HEIGHT`, NaN x/y/z for invalid pixels) with `VIEWPOINT`
//! from `world_from_sensor`; a cloud as `HEIGHT 1` with its viewpoint (identity if none).
//! `pixel_of_point` is not written. Meshes cannot be written as PCD. A scalar named like a
//! PCD role (`normal_x`, `label`, `rgb`) is read back in that role.
//!
//! Checked with Open3D 0.20 (`read_point_cloud`) on bun0, office1, milk_color and
//! cloud_bin_0 re-written in all three encodings: same NaN masks, colours and normals;
//! binary positions bit-identical, ascii positions within half an `f32` ulp (Open3D parses
//! text as `f64`, our text is the shortest `f32` representation).
//!
//! ## Example
//! ```
//! use marr_io::{pcd, Document, Encoding, Geometry, ReadOptions, WriteOptions};
//! use marr_geom::{PointCloud, Point3};
//! let cloud = PointCloud::from_points(vec![Point3::new(0.5, -1.0, 2.0); 3]);
//! let opts = WriteOptions { encoding: Encoding::BinaryCompressed, ..Default::default() };
//! let mut buf = Vec::new();
//! pcd::write(&Document::new(Geometry::Cloud(cloud.clone())), &opts, &mut buf, "a.pcd".as_ref()).unwrap();
//! let back = pcd::read(&buf, "a.pcd".as_ref(), &ReadOptions::default()).unwrap();
//! assert_eq!(back.geometry, Geometry::Cloud(cloud));
//! ```

mod header;
mod lzf;
mod write;

pub use header::{read_header, PcdData, PcdField, PcdHeader, PcdValueType};
pub use write::F32_POSITION_TOLERANCE_M;

use crate::{Document, Encoding, Geometry, IoError, Location, Meta, ReadOptions, WriteOptions};
use header::FORMAT;
use marr_geom::{
    Isometry3, Point3, PointCloud, RangeImage, Rgba, ScalarField, ScalarKind, SensorModel,
    Translation3, UnitQuaternion, Vector3,
};
use nalgebra::Quaternion;
use std::io::Write;
use std::path::Path;

/// One decoded value column: one element of one field.
struct Column {
    /// `name` or `name_i` for `COUNT > 1`.
    name: String,
    /// Index of the field in the header.
    field: usize,
    /// Element index within the field (`0..count`).
    elem: usize,
    /// Storage type.
    ty: PcdValueType,
    /// Whether the values are packed colours (`rgb` / `rgba` of size 4): decoded as the raw
    /// `u32` bits.
    colour: bool,
}

fn plan_columns(h: &PcdHeader) -> Vec<Column> {
    let mut cols = Vec::new();
    for (fi, f) in h.fields.iter().enumerate() {
        if f.name == "_" {
            continue;
        }
        let colour = (f.name == "rgb" || f.name == "rgba") && f.ty.size() == 4 && f.count == 1;
        for e in 0..f.count {
            let name = if f.count == 1 {
                f.name.clone()
            } else {
                format!("{}_{e}", f.name)
            };
            cols.push(Column {
                name,
                field: fi,
                elem: e,
                ty: f.ty,
                colour,
            });
        }
    }
    cols
}

fn parse_err(path: &Path, loc: Location, msg: impl Into<String>) -> IoError {
    IoError::parse(FORMAT, path, loc, msg)
}

/// Decodes `n` values of type `ty` at `base, base + stride, ...` in `data` (bounds already
/// checked by the caller; a short slice yields NaN rather than a panic).
fn decode_binary(
    data: &[u8],
    base: usize,
    stride: usize,
    n: usize,
    ty: PcdValueType,
    colour: bool,
) -> Vec<f64> {
    let src = data.get(base..).unwrap_or_default();
    macro_rules! col {
        ($t:ty, $s:literal) => {
            src.chunks(stride)
                .take(n)
                .map(|c| {
                    c.first_chunk::<$s>()
                        .map_or(f64::NAN, |a| <$t>::from_le_bytes(*a) as f64)
                })
                .collect()
        };
    }
    if colour {
        return col!(u32, 4);
    }
    match ty {
        PcdValueType::I8 => col!(i8, 1),
        PcdValueType::U8 => col!(u8, 1),
        PcdValueType::I16 => col!(i16, 2),
        PcdValueType::U16 => col!(u16, 2),
        PcdValueType::I32 => col!(i32, 4),
        PcdValueType::U32 => col!(u32, 4),
        PcdValueType::I64 => col!(i64, 8),
        PcdValueType::U64 => col!(u64, 8),
        PcdValueType::F32 => col!(f32, 4),
        PcdValueType::F64 => col!(f64, 8),
    }
}

/// Byte offset of each field within a point record.
fn field_offsets(h: &PcdHeader) -> Vec<usize> {
    let mut off = 0;
    h.fields
        .iter()
        .map(|f| {
            let o = off;
            off += f.ty.size() * f.count;
            o
        })
        .collect()
}

fn read_binary(
    bytes: &[u8],
    h: &PcdHeader,
    n: usize,
    cols: &[Column],
    path: &Path,
) -> Result<Vec<Vec<f64>>, IoError> {
    let rs = h.record_size();
    let body = bytes.get(h.data_offset..).unwrap_or_default();
    let need = (n as u128) * (rs as u128);
    if need > body.len() as u128 {
        return Err(parse_err(
            path,
            Location::Byte(bytes.len() as u64),
            format!(
                "file ends early: {n} points of {rs} bytes need {need} bytes after the header (byte {}), {} present",
                h.data_offset,
                body.len()
            ),
        ));
    }
    let offs = field_offsets(h);
    Ok(cols
        .iter()
        .map(|c| {
            decode_binary(
                body,
                offs[c.field] + c.elem * c.ty.size(),
                rs,
                n,
                c.ty,
                c.colour,
            )
        })
        .collect())
}

/// Peak bytes reading a `binary_compressed` body allocates: the decompressed block and the
/// `f64` value columns, then the columns and the `Point3<f64>` positions (and normals) built
/// from them. Measured: 110 M `x y z` points peak at 5.17 GB resident, this says 5.28 GB.
fn compressed_read_memory(h: &PcdHeader, n: usize, columns: usize, uncompressed: u64) -> u64 {
    let n = n as u64;
    let values = n.saturating_mul(8).saturating_mul(columns as u64);
    let has_normals = h.fields.iter().any(|f| f.name == "normal_x") && !h.is_organised();
    let vectors = n.saturating_mul(if has_normals { 48 } else { 24 });
    uncompressed
        .saturating_add(values)
        .max(values.saturating_add(vectors))
}

fn read_compressed(
    bytes: &[u8],
    h: &PcdHeader,
    n: usize,
    cols: &[Column],
    path: &Path,
    max_memory_bytes: u64,
) -> Result<Vec<Vec<f64>>, IoError> {
    let at = h.data_offset;
    let word = |o: usize| -> Result<u32, IoError> {
        bytes
            .get(o..o + 4)
            .and_then(|s| s.first_chunk::<4>())
            .map(|a| u32::from_le_bytes(*a))
            .ok_or_else(|| {
                parse_err(
                    path,
                    Location::Byte(bytes.len() as u64),
                    format!("file ends early: binary_compressed needs two u32 sizes at byte {at}"),
                )
            })
    };
    let compressed = word(at)? as usize;
    let uncompressed = word(at + 4)? as u64;
    let rs = h.record_size();
    let need = (n as u64).saturating_mul(rs as u64);
    if uncompressed != need {
        return Err(parse_err(
            path,
            Location::Byte(at as u64 + 4),
            format!("uncompressed size {uncompressed} != {n} points x {rs} bytes = {need}"),
        ));
    }
    let start = at + 8;
    let avail = bytes.len().saturating_sub(start);
    if compressed > avail {
        return Err(parse_err(
            path,
            Location::Byte(at as u64),
            format!("file ends early: compressed size {compressed} larger than the {avail} bytes after byte {start}"),
        ));
    }
    let needed_bytes = compressed_read_memory(h, n, cols.len(), uncompressed);
    let too_large = |reason: String| IoError::TooLarge {
        format: FORMAT,
        path: path.to_path_buf(),
        location: Location::Byte(at as u64 + 4),
        declared: format!(
            "{n} points of {rs} bytes ({} decompressed)",
            crate::error::human_bytes(uncompressed)
        ),
        needed_bytes,
        reason,
    };
    let most = (compressed as u64).saturating_mul(lzf::MAX_EXPANSION);
    if uncompressed > most {
        return Err(too_large(format!(
            "the header lies: {compressed} LZF bytes expand to at most {most} ({}-fold)",
            lzf::MAX_EXPANSION
        )));
    }
    if needed_bytes > max_memory_bytes {
        return Err(too_large(format!(
            "more than the {} limit (raise ReadOptions::max_memory_bytes to read it)",
            crate::error::human_bytes(max_memory_bytes)
        )));
    }
    let block = bytes.get(start..start + compressed).unwrap_or_default();
    let raw = lzf::decompress(block, need as usize).map_err(|e| {
        parse_err(
            path,
            Location::Byte((start + e.offset) as u64),
            format!("LZF: {}", e.message),
        )
    })?;
    let offs = field_offsets(h);
    Ok(cols
        .iter()
        .map(|c| {
            let f = &h.fields[c.field];
            let base = n * offs[c.field] + c.elem * f.ty.size();
            decode_binary(&raw, base, f.ty.size() * f.count, n, c.ty, c.colour)
        })
        .collect())
}

fn parse_int_token(t: &str, lo: f64, hi: f64) -> Option<f64> {
    let v = match t.parse::<i64>() {
        Ok(v) => v as f64,
        Err(_) => match t.parse::<u64>() {
            Ok(v) => v as f64,
            Err(_) => {
                let f = t.parse::<f64>().ok()?;
                if f.fract() != 0.0 {
                    return None;
                }
                f
            }
        },
    };
    (lo..=hi).contains(&v).then_some(v)
}

fn parse_ascii_value(t: &str, ty: PcdValueType, colour: bool) -> Option<f64> {
    if colour {
        // Packed 0xAARRGGBB: integer text is the packed value (negative for `I 4`); a float
        // token of an `rgb F` field carries the packed bits.
        let plain = !t.is_empty() && t.bytes().all(|b| b.is_ascii_digit());
        if ty == PcdValueType::F32 && !plain {
            return Some(f64::from(t.parse::<f32>().ok()?.to_bits()));
        }
        let v = parse_int_token(t, f64::from(i32::MIN), f64::from(u32::MAX))?;
        return Some(if v < 0.0 {
            f64::from(v as i32 as u32)
        } else {
            v
        });
    }
    match ty {
        PcdValueType::F32 => t.parse::<f32>().ok().map(f64::from),
        PcdValueType::F64 => t.parse::<f64>().ok(),
        PcdValueType::I8 => parse_int_token(t, i8::MIN as f64, i8::MAX as f64),
        PcdValueType::U8 => parse_int_token(t, 0.0, u8::MAX as f64),
        PcdValueType::I16 => parse_int_token(t, i16::MIN as f64, i16::MAX as f64),
        PcdValueType::U16 => parse_int_token(t, 0.0, u16::MAX as f64),
        PcdValueType::I32 => parse_int_token(t, i32::MIN as f64, i32::MAX as f64),
        PcdValueType::U32 => parse_int_token(t, 0.0, u32::MAX as f64),
        PcdValueType::I64 => parse_int_token(t, i64::MIN as f64, i64::MAX as f64),
        PcdValueType::U64 => parse_int_token(t, 0.0, u64::MAX as f64),
    }
}

fn read_ascii(
    bytes: &[u8],
    h: &PcdHeader,
    n: usize,
    cols: &[Column],
    path: &Path,
) -> Result<Vec<Vec<f64>>, IoError> {
    let body = bytes.get(h.data_offset..).unwrap_or_default();
    let per_point: usize = h.fields.iter().map(|f| f.count).sum();
    // Each point needs at least `per_point` one-byte tokens and as many separators.
    let min_bytes = (n as u128) * (2 * per_point as u128);
    if min_bytes > body.len() as u128 + 1 {
        return Err(parse_err(
            path,
            Location::Line(h.data_line + 1),
            format!("file ends early: POINTS {n} with {per_point} values each cannot fit in the {} bytes after DATA", body.len()),
        ));
    }
    // token index of each column within a line
    let mut starts = Vec::with_capacity(h.fields.len());
    let mut k = 0;
    for f in &h.fields {
        starts.push(k);
        k += f.count;
    }
    let tok_of: Vec<usize> = cols.iter().map(|c| starts[c.field] + c.elem).collect();
    let mut out: Vec<Vec<f64>> = cols.iter().map(|_| Vec::with_capacity(n)).collect();
    let mut toks: Vec<&str> = Vec::with_capacity(per_point);
    let mut got = 0usize;
    let mut line_no = h.data_line;
    for raw in body.split(|&b| b == b'\n') {
        if got == n {
            break;
        }
        line_no += 1;
        let line = std::str::from_utf8(raw)
            .map_err(|_| parse_err(path, Location::Line(line_no), "not UTF-8 text"))?;
        toks.clear();
        toks.extend(line.split_ascii_whitespace());
        if toks.is_empty() {
            continue;
        }
        if toks.len() != per_point {
            return Err(parse_err(
                path,
                Location::Line(line_no),
                format!(
                    "point {got}: {} values, the header declares {per_point}",
                    toks.len()
                ),
            ));
        }
        for ((c, &ti), o) in cols.iter().zip(&tok_of).zip(out.iter_mut()) {
            let t = toks.get(ti).copied().unwrap_or_default();
            let v = parse_ascii_value(t, c.ty, c.colour).ok_or_else(|| {
                let t: String = t.chars().take(40).collect();
                parse_err(
                    path,
                    Location::Line(line_no),
                    format!("field {}: cannot parse {t:?} as {:?}", c.name, c.ty),
                )
            })?;
            o.push(v);
        }
        got += 1;
    }
    if got < n {
        return Err(parse_err(
            path,
            Location::Line(line_no + 1),
            format!("file ends early: {got} of {n} points present"),
        ));
    }
    Ok(out)
}

fn scalar_kind(ty: PcdValueType) -> ScalarKind {
    match ty {
        PcdValueType::I8 => ScalarKind::I8,
        PcdValueType::U8 => ScalarKind::U8,
        PcdValueType::I16 => ScalarKind::I16,
        PcdValueType::U16 => ScalarKind::U16,
        PcdValueType::I32 => ScalarKind::I32,
        PcdValueType::U32 => ScalarKind::U32,
        PcdValueType::F32 => ScalarKind::F32,
        PcdValueType::I64 | PcdValueType::U64 | PcdValueType::F64 => ScalarKind::F64,
    }
}

fn unpack_colour(bits: f64, keep_alpha: bool) -> Rgba {
    let v = bits as u32;
    let a = if keep_alpha { (v >> 24) as u8 } else { 255 };
    [(v >> 16) as u8, (v >> 8) as u8, v as u8, a]
}

/// The `VIEWPOINT` as an isometry (`cloud_frame_from_sensor`).
fn viewpoint_isometry(v: &[f64; 7], h: &PcdHeader, path: &Path) -> Result<Isometry3<f64>, IoError> {
    let q = Quaternion::new(v[3], v[4], v[5], v[6]);
    let norm = q.norm();
    if norm < 1e-9 {
        return Err(parse_err(
            path,
            Location::Line(h.data_line),
            "VIEWPOINT quaternion has zero length",
        ));
    }
    let rot = if (norm - 1.0).abs() <= 1e-12 {
        UnitQuaternion::new_unchecked(q)
    } else {
        UnitQuaternion::new_normalize(q)
    };
    Ok(Isometry3::from_parts(
        Translation3::new(v[0], v[1], v[2]),
        rot,
    ))
}

fn assemble(
    h: &PcdHeader,
    cols: Vec<Column>,
    mut data: Vec<Vec<f64>>,
    path: &Path,
) -> Result<Geometry, IoError> {
    let find = |cols: &[Column], name: &str| {
        cols.iter()
            .position(|c| c.name == name && h.fields[c.field].count == 1)
    };
    let mut cols = cols;
    let mut take = |cols: &mut Vec<Column>, name: &str| -> Option<(Column, Vec<f64>)> {
        let i = find(cols, name)?;
        Some((cols.remove(i), data.remove(i)))
    };
    let (Some(x), Some(y), Some(z)) = (
        take(&mut cols, "x"),
        take(&mut cols, "y"),
        take(&mut cols, "z"),
    ) else {
        return Err(IoError::Unsupported {
            format: FORMAT,
            path: path.to_path_buf(),
            what: "a PCD without x y z fields (a feature file, not geometry)".into(),
        });
    };
    let points: Vec<Point3<f64>> =
        x.1.iter()
            .zip(&y.1)
            .zip(&z.1)
            .map(|((&x, &y), &z)| Point3::new(x, y, z))
            .collect();
    let organised = h.is_organised();
    let normals = if organised {
        None
    } else if let (Some(_), Some(_), Some(_)) = (
        find(&cols, "normal_x"),
        find(&cols, "normal_y"),
        find(&cols, "normal_z"),
    ) {
        let nx = take(&mut cols, "normal_x").map(|c| c.1).unwrap_or_default();
        let ny = take(&mut cols, "normal_y").map(|c| c.1).unwrap_or_default();
        let nz = take(&mut cols, "normal_z").map(|c| c.1).unwrap_or_default();
        Some(
            nx.iter()
                .zip(&ny)
                .zip(&nz)
                .map(|((&x, &y), &z)| Vector3::new(x, y, z))
                .collect::<Vec<_>>(),
        )
    } else {
        None
    };
    let colour_name = ["rgba", "rgb"]
        .into_iter()
        .find(|n| cols.iter().any(|c| c.name == *n && c.colour));
    let colors = colour_name
        .and_then(|nm| take(&mut cols, nm))
        .map(|(c, v)| {
            v.iter()
                .map(|&b| unpack_colour(b, c.name == "rgba"))
                .collect::<Vec<Rgba>>()
        });
    let labels = match find(&cols, "label") {
        Some(i) if cols[i].ty.letter() == 'U' && cols[i].ty.size() <= 4 => {
            take(&mut cols, "label").map(|(_, v)| v.iter().map(|&l| l as u32).collect::<Vec<u32>>())
        }
        _ => None,
    };
    let scalars: Vec<ScalarField> = cols
        .into_iter()
        .zip(data)
        .map(|(c, values)| ScalarField {
            name: c.name,
            kind: scalar_kind(c.ty),
            values,
        })
        .collect();
    let pose = h
        .viewpoint
        .as_ref()
        .map(|v| viewpoint_isometry(v, h, path))
        .transpose()?;
    if organised {
        let (w, hh) = (h.width as usize, h.height as usize);
        let sensor = SensorModel::Scanner {
            description: format!("organised PCD (WIDTH {w} x HEIGHT {hh}); intrinsics unknown"),
        };
        let mut img =
            RangeImage::from_points(w, hh, points, sensor).map_err(|source| IoError::Geometry {
                path: path.to_path_buf(),
                source,
            })?;
        img.world_from_sensor = pose.unwrap_or_else(Isometry3::identity);
        img.colors = colors;
        img.labels = labels;
        img.scalars = scalars;
        Ok(Geometry::Range(img))
    } else {
        Ok(Geometry::Cloud(PointCloud {
            points,
            normals,
            colors,
            labels,
            scalars,
            viewpoint: pose.filter(|p| *p != Isometry3::identity()),
            pixel_of_point: None,
        }))
    }
}

/// Reads a PCD file from memory.
///
/// # Errors
/// [`IoError::Parse`] naming the header line, the body line (ascii) or the byte offset
/// (binary) of the problem; [`IoError::Unsupported`] for a file without `x y z`;
/// [`IoError::TooLarge`] for a `binary_compressed` block that claims more than its LZF
/// bytes can expand to, or whose points need more than `opts.max_memory_bytes`.
pub fn read(bytes: &[u8], path: &Path, opts: &ReadOptions) -> Result<Document, IoError> {
    let h = read_header(bytes, path)?;
    let n = usize::try_from(h.points).map_err(|_| {
        parse_err(
            path,
            Location::Line(h.data_line),
            format!("POINTS {} too large", h.points),
        )
    })?;
    let cols = plan_columns(&h);
    let (data, encoding) = match h.data {
        PcdData::Ascii => (read_ascii(bytes, &h, n, &cols, path)?, Encoding::Ascii),
        PcdData::Binary => (
            read_binary(bytes, &h, n, &cols, path)?,
            Encoding::BinaryLittleEndian,
        ),
        PcdData::BinaryCompressed => (
            read_compressed(bytes, &h, n, &cols, path, opts.max_memory_bytes)?,
            Encoding::BinaryCompressed,
        ),
    };
    let geometry = assemble(&h, cols, data, path)?;
    let meta = Meta {
        format: Some(crate::Format::Pcd),
        encoding: Some(encoding),
        comments: h.comments,
        ..Meta::default()
    };
    Ok(Document { geometry, meta })
}

/// Writes a document as PCD (see the module documentation for the field layout).
///
/// # Errors
/// [`IoError::CannotWrite`] for a mesh or a scalar whose name is not a valid PCD field
/// name; [`IoError::Io`] when `out` fails.
pub fn write(
    doc: &Document,
    opts: &WriteOptions,
    out: &mut dyn Write,
    path: &Path,
) -> Result<(), IoError> {
    write::write(doc, opts, out, path)
}
