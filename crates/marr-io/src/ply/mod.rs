//! PLY (Stanford polygon file) reader and writer: ascii, binary little- and big-endian.
//!
//! ## Reading
//! - Every scalar type, by classic or sized name (`char`/`int8` ... `double`/`float64`).
//! - Vertex `x y z` (required), `nx ny nz` (or `normal_x ...`), `red green blue alpha` (or
//!   `diffuse_*`; float colours are scaled from 0..1), `label` (unsigned integer types) and
//!   every other scalar as a [`marr_geom::ScalarField`] keeping its [`marr_geom::ScalarKind`].
//!   Normals are made unit (files such as the UWA models store |n| ~ 4-6); normals already
//!   unit to 1e-12 in squared norm are kept bit for bit; zero normals become NaN.
//! - `face` with a `vertex_indices` / `vertex_index` list of any count and index types;
//!   polygons are cut as zig-zag strips (as OBJ polygons), a face `label` becomes `face_labels`, other face
//!   properties (colours, ...) are skipped. Unknown elements and list properties are skipped
//!   in every encoding. `comment` and `obj_info` lines go to [`crate::Meta`]. LF and CRLF.
//! - ASCII records are read as a token stream (they may share or span lines). When that
//!   fails or leaves values over, the body is re-read one record per line, and values a row
//!   holds beyond the declared properties are dropped, reported in
//!   [`crate::Meta::warnings`] (count and first line per element). If that fails too, the
//!   token stream's error stands (or the per-line one, when the stream read but left values
//!   over, a sign it misread them).
//! - Geometry: a Stanford raw scan (`element range_grid`, one list of 0 or 1 vertex indices
//!   per pixel, with `obj_info num_cols` / `num_rows`) becomes a [`marr_geom::RangeImage`]
//!   with [`marr_geom::SensorModel::Scanner`] whose description holds the `obj_info` lines.
//!   **Row direction:** the Stanford grid is stored bottom row first (in bun000.ply the
//!   lowest populated file row has mean y = 0.036 m, the highest 0.188 m, with y up), so the
//!   reader flips it: image row 0 is the top of the object and the row index grows downward,
//!   towards smaller y in the scan's frame; the column index grows with x. Vertex normals of a
//!   scan travel as scalar fields `nx ny nz` (range images have no normal array). Otherwise a
//!   declared `face` element gives a [`marr_geom::TriangleMesh`] (vertex `label` is then a
//!   vertex scalar), and anything else a [`marr_geom::PointCloud`].
//! - Safety: every element count is checked against the bytes left before anything is
//!   allocated (binary: count x smallest record size; ascii: one byte per value), so a header
//!   claiming 10^12 vertices fails at once. Errors carry the byte offset (binary, from the
//!   file start) or the line (ascii and header). NaN / inf coordinates are read as they are.
//!
//! ## Writing
//! Positions and normals are written as `float` when every value is exactly representable in
//! f32 (so files read from float PLYs go back as float, losslessly), otherwise as `double`.
//! Colours as `uchar` RGBA, labels as `int label` (`uint` beyond `i32::MAX`; Open3D drops `uint` labels), scalar fields with their kind, mesh faces
//! as `list uchar int vertex_indices` (plus `int label` from `face_labels`), range images as a
//! cloud of their valid pixels plus a `range_grid` element and `num_cols` / `num_rows`
//! obj_info, so they read back as the same image (pose and invalid-pixel attributes are not
//! stored: PLY has no place for them). `comment` and `obj_info` lines are written back.
//! [`crate::Encoding::BinaryCompressed`] (a PCD encoding) falls back to binary little-endian.
//! ASCII floats are printed with Rust's shortest round-trip formatting, so ascii files
//! round-trip bit for bit as well.
//!
//! ## Written by hand, and why
//! `ply-rs` decodes every value through a generic property map (~10 MB/s here). `serde-ply`
//! 0.2 is fast for records known at compile time, but maps them onto serde structs: arbitrary
//! runtime-named scalars go through its slow string-keyed fallback, it reads from a `BufRead`
//! (no byte offsets in errors, no check of claimed counts against the file size), and the
//! range grid would still need hand work. The binary reader here decodes fixed-layout vertex
//! records column by column straight from the byte slice; ASCII uses `str::parse` (Rust's
//! Eisel-Lemire float parser), which measured fast enough: `benches/ply_read.rs` (1M vertices,
//! x y z nx ny nz float, 2-core dev machine) reads binary at ~550 MB/s and ascii at ~210 MB/s.

mod chunks;
mod header;
mod read;
mod source;
mod write;

pub use chunks::VertexChunks;

use crate::{Document, IoError, ReadOptions, WriteOptions};
use std::io::Write;
use std::path::Path;

/// Reads a PLY file from memory; `path` names it in errors.
///
/// # Errors
/// [`IoError::Parse`] with the line (header, ascii) or byte offset (binary) for malformed
/// or truncated files, counts that do not fit the file, face indices out of range, unknown
/// types or a missing `end_header`.
///
/// # Example
/// ```
/// let text = b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n\
///              property float z\nend_header\n0 0 0\n1 2 3\n";
/// let doc = marr_io::ply::read(text, "a.ply".as_ref(), &Default::default()).unwrap();
/// assert_eq!(doc.geometry.to_cloud().len(), 2);
/// ```
pub fn read(bytes: &[u8], path: &Path, _opts: &ReadOptions) -> Result<Document, IoError> {
    read::read_document(bytes, path)
}

/// Writes a document as PLY in `opts.encoding`.
///
/// # Errors
/// [`IoError::Geometry`] when the geometry's attribute arrays are inconsistent,
/// [`IoError::CannotWrite`] for scalar names with spaces, duplicated or reserved names;
/// [`IoError::Io`] when `out` fails.
///
/// # Example
/// ```
/// use marr_io::{Document, Geometry, WriteOptions};
/// use marr_geom::{PointCloud, Point3};
/// let doc = Document::new(Geometry::Cloud(PointCloud::from_points(vec![Point3::new(1.0, 2.0, 3.0)])));
/// let mut out = Vec::new();
/// marr_io::ply::write(&doc, &WriteOptions::default(), &mut out, "a.ply".as_ref()).unwrap();
/// let back = marr_io::ply::read(&out, "a.ply".as_ref(), &Default::default()).unwrap();
/// assert_eq!(back.geometry, doc.geometry);
/// ```
pub fn write(
    doc: &Document,
    opts: &WriteOptions,
    out: &mut dyn Write,
    path: &Path,
) -> Result<(), IoError> {
    write::write_document(doc, opts, out, path)
}
