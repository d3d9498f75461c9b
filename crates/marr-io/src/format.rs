//! Format detection and the read / write entry points.

use crate::{IoError, Location};
use marr_geom::{PinholeIntrinsics, PointCloud, RangeImage, TriangleMesh};
use std::io::Write;
use std::path::Path;

/// A file format marr reads or writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Format {
    /// Stanford polygon file.
    Ply,
    /// Point Cloud Library PCD.
    Pcd,
    /// Wavefront OBJ.
    Obj,
    /// STL, ascii or binary.
    Stl,
    /// Object File Format.
    Off,
    /// Whitespace-separated columns (`x y z [nx ny nz | r g b | ...]`), `.xyz` / `.pts`.
    Xyz,
    /// Legacy VTK (ASCII POLYDATA).
    Vtk,
    /// 16-bit PNG depth image.
    DepthPng,
    /// 16-bit TIFF depth image.
    DepthTiff,
}

impl Format {
    /// Lower-case name used on the command line and in JSON.
    pub fn name(self) -> &'static str {
        match self {
            Format::Ply => "ply",
            Format::Pcd => "pcd",
            Format::Obj => "obj",
            Format::Stl => "stl",
            Format::Off => "off",
            Format::Xyz => "xyz",
            Format::Vtk => "vtk",
            Format::DepthPng => "depth-png",
            Format::DepthTiff => "depth-tiff",
        }
    }

    /// The format an output path's extension asks for (writers have no content to sniff).
    pub fn from_extension(path: &Path) -> Option<Format> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        Some(match ext.as_str() {
            "ply" => Format::Ply,
            "pcd" => Format::Pcd,
            "obj" => Format::Obj,
            "stl" => Format::Stl,
            "off" => Format::Off,
            "xyz" | "pts" | "txt" | "xyzn" | "xyzrgb" => Format::Xyz,
            "vtk" => Format::Vtk,
            "png" => Format::DepthPng,
            "tif" | "tiff" => Format::DepthTiff,
            _ => return None,
        })
    }
}

/// The geometry a file holds.
#[derive(Debug, Clone, PartialEq)]
pub enum Geometry {
    /// An unorganised cloud.
    Cloud(PointCloud),
    /// An organised grid (organised PCD, Stanford scan, depth image).
    Range(RangeImage),
    /// A triangle mesh.
    Mesh(TriangleMesh),
}

impl Geometry {
    /// Vertex arrays and triangles for a writer of vertex-and-face formats (OBJ, OFF): a
    /// mesh's vertices, normals, colours and faces; any other geometry as its cloud
    /// ([`Geometry::to_cloud`]) with no faces.
    #[allow(clippy::type_complexity)]
    pub fn vertex_arrays(
        &self,
    ) -> (
        Vec<marr_geom::Point3<f64>>,
        Option<Vec<marr_geom::Vector3<f64>>>,
        Option<Vec<marr_geom::Rgba>>,
        &[[u32; 3]],
    ) {
        match self {
            Geometry::Mesh(m) => (
                m.vertices.clone(),
                m.vertex_normals.clone(),
                m.vertex_colors.clone(),
                &m.faces,
            ),
            g => {
                let c = g.to_cloud();
                (c.points, c.normals, c.colors, &[])
            }
        }
    }

    /// Scales every length by `factor` (unit conversion).
    pub fn scale(&mut self, factor: f64) {
        if factor == 1.0 {
            return;
        }
        match self {
            Geometry::Cloud(c) => {
                c.points.iter_mut().for_each(|p| p.coords *= factor);
                if let Some(vp) = &mut c.viewpoint {
                    vp.translation.vector *= factor;
                }
            }
            Geometry::Range(r) => {
                r.points.iter_mut().for_each(|p| p.coords *= factor);
                r.world_from_sensor.translation.vector *= factor;
                if let marr_geom::SensorModel::Orthographic { x0, y0, dx, dy } = &mut r.sensor {
                    *x0 *= factor;
                    *y0 *= factor;
                    *dx *= factor;
                    *dy *= factor;
                }
            }
            Geometry::Mesh(m) => m.vertices.iter_mut().for_each(|p| p.coords *= factor),
        }
    }

    /// A cloud view: the cloud itself, a range image's valid pixels, a mesh's vertices.
    pub fn to_cloud(&self) -> PointCloud {
        match self {
            Geometry::Cloud(c) => c.clone(),
            Geometry::Range(r) => r.to_cloud(),
            Geometry::Mesh(m) => m.to_cloud(),
        }
    }

    /// `cloud`, `range_image` or `mesh`.
    pub fn kind(&self) -> &'static str {
        match self {
            Geometry::Cloud(_) => "cloud",
            Geometry::Range(_) => "range_image",
            Geometry::Mesh(_) => "mesh",
        }
    }
}

/// A length unit of a file's coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LengthUnit {
    /// Metres (marr's internal unit).
    #[default]
    Metre,
    /// Millimetres.
    Millimetre,
    /// Centimetres.
    Centimetre,
    /// Inches.
    Inch,
}

impl LengthUnit {
    /// Metres per unit.
    pub fn metres(self) -> f64 {
        match self {
            LengthUnit::Metre => 1.0,
            LengthUnit::Millimetre => 1e-3,
            LengthUnit::Centimetre => 1e-2,
            LengthUnit::Inch => 0.0254,
        }
    }

    /// Parses `m`, `mm`, `cm`, `in`.
    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "m" => LengthUnit::Metre,
            "mm" => LengthUnit::Millimetre,
            "cm" => LengthUnit::Centimetre,
            "in" | "inch" => LengthUnit::Inch,
            _ => return None,
        })
    }

    /// The short name (`m`, `mm`, `cm`, `in`).
    pub fn name(self) -> &'static str {
        match self {
            LengthUnit::Metre => "m",
            LengthUnit::Millimetre => "mm",
            LengthUnit::Centimetre => "cm",
            LengthUnit::Inch => "in",
        }
    }
}

/// The storage encoding of a file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Encoding {
    /// Human-readable text.
    Ascii,
    /// Little-endian binary (the default for writing).
    #[default]
    BinaryLittleEndian,
    /// Big-endian binary (PLY only).
    BinaryBigEndian,
    /// PCD's LZF-compressed, field-major binary.
    BinaryCompressed,
}

/// What a file said about itself besides the geometry.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Meta {
    /// The detected format.
    pub format: Option<Format>,
    /// The encoding found in the file.
    pub encoding: Option<Encoding>,
    /// Comment lines (PLY `comment`, PCD `#`, OBJ `#`), without the marker.
    pub comments: Vec<String>,
    /// PLY `obj_info` lines, without the keyword.
    pub obj_info: Vec<String>,
    /// The unit the coordinates were converted from, if known or given.
    pub unit: Option<LengthUnit>,
    /// What the reader dropped or repaired to read a slightly malformed file, one sentence
    /// each with the line it was first seen on (OBJ faces with fewer than 3 corners, OBJ
    /// normal indices with no `vn`, PLY ascii rows with surplus values). Empty for a clean
    /// file; callers should show them.
    pub warnings: Vec<String>,
}

/// A file's geometry and metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct Document {
    /// The geometry.
    pub geometry: Geometry,
    /// Comments, encoding, unit.
    pub meta: Meta,
}

impl Document {
    /// A document with empty metadata.
    pub fn new(geometry: Geometry) -> Self {
        Self {
            geometry,
            meta: Meta::default(),
        }
    }
}

/// Options for reading.
#[derive(Debug, Clone, PartialEq)]
pub struct ReadOptions {
    /// Unit of the file's coordinates for formats without one (default: metres).
    pub unit: Option<LengthUnit>,
    /// Depth images: stored units per metre (1000 for Redwood / PrimeSense / Kinect mm, 5000
    /// for TUM). Default 1000.
    pub depth_units_per_m: f64,
    /// Depth images: pinhole intrinsics. Default: PrimeSense (525, 525, 319.5, 239.5).
    pub intrinsics: Option<PinholeIntrinsics>,
    /// Depth images: the `(width, height)` in pixels the intrinsics were calibrated for (an
    /// Open3D camera JSON's `width` and `height`); an image of another size is refused
    /// ([`IoError::Parse`]) instead of being back-projected with the wrong camera. `None`
    /// (the default) checks nothing.
    pub intrinsics_size: Option<(usize, usize)>,
    /// Depth images: values at or beyond this depth (metres) are treated as no return.
    pub max_depth_m: f64,
    /// Depth images: how the stored 16-bit value encodes the depth (default linear).
    pub depth_encoding: DepthEncoding,
    /// The most memory (bytes) a reader may allocate for data the file declares but does
    /// not hold byte for byte, and the most bytes read from an input that is not a regular
    /// file. Default [`DEFAULT_MAX_MEMORY_BYTES`] (4 GiB).
    ///
    /// It applies where a small file can ask for a lot: depth PNG / TIFF (about 33 bytes per
    /// pixel on the way to a range image, so 4 GiB admits 130 M pixels, e.g. 13,000 x
    /// 10,000), PCD `binary_compressed` (the decompressed block plus 8 bytes per value and
    /// 24 per point), and pipes or devices (`/dev/stdin`, `/dev/zero`). A file that needs
    /// more is refused with [`IoError::TooLarge`] or [`IoError::StreamTooLong`] before the
    /// memory is allocated; raise the limit to read it. Uncompressed formats are bounded by
    /// the file's own size and ignore it.
    pub max_memory_bytes: u64,
}

/// How a depth image's 16-bit samples encode depth.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum DepthEncoding {
    /// `depth = value / depth_units_per_m` (Redwood, TUM, Kinect).
    #[default]
    Linear,
    /// SUN RGB-D: the bits are rotated, `stored = (v << 3) | (v >> 13)`; the reader undoes it
    /// (`v = (stored >> 3) | (stored << 13)` in 16 bits, millimetres) before scaling.
    SunBitRotated,
}

/// Default of [`ReadOptions::max_memory_bytes`]: 4 GiB.
pub const DEFAULT_MAX_MEMORY_BYTES: u64 = 4 << 30;

impl Default for ReadOptions {
    fn default() -> Self {
        Self {
            unit: None,
            depth_units_per_m: 1000.0,
            intrinsics: None,
            intrinsics_size: None,
            max_depth_m: f64::INFINITY,
            depth_encoding: DepthEncoding::Linear,
            max_memory_bytes: DEFAULT_MAX_MEMORY_BYTES,
        }
    }
}

/// Options for writing.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct WriteOptions {
    /// The encoding; formats that lack it fall back to their only one.
    pub encoding: Encoding,
    /// Replace an existing file. Off by default: nothing is overwritten without asking.
    pub overwrite: bool,
    /// The output format; default from the output path's extension.
    pub format: Option<Format>,
    /// Depth images: stored units per metre (default 1000 = millimetres).
    pub depth_units_per_m: Option<f64>,
}

/// Detects the format of a file from its first bytes and its length.
///
/// `path` is used only in the error and, as a last resort, for its extension (XYZ text
/// has no magic number).
///
/// # Errors
/// [`IoError::UnknownFormat`] when nothing matches.
pub fn detect_format(bytes: &[u8], path: &Path) -> Result<Format, IoError> {
    detect(bytes, path, Content::Whole)
}

/// Whether [`detect`] sees a whole file or only the first bytes of a stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Content {
    Whole,
    Prefix,
}

/// Whether `prefix` can begin a binary STL: the triangle count at bytes 80..84 announces a
/// file at least as long as the prefix (`/dev/zero` announces 0 triangles), and the
/// triangles in the prefix hold finite numbers below 10^10 (random bytes do not: about a
/// third of random `f32` are larger).
fn may_begin_binary_stl(prefix: &[u8]) -> bool {
    let Some(c) = prefix.get(80..84) else {
        return false;
    };
    let n = u64::from(u32::from_le_bytes([c[0], c[1], c[2], c[3]]));
    if n == 0 || 84 + 50 * n < prefix.len() as u64 {
        return false;
    }
    prefix
        .get(84..)
        .unwrap_or_default()
        .chunks_exact(50)
        .all(|t| {
            t[..48].chunks_exact(4).all(|v| {
                let x = f32::from_le_bytes([v[0], v[1], v[2], v[3]]);
                x.is_finite() && x.abs() < 1e10
            })
        })
}

fn detect(bytes: &[u8], path: &Path, content: Content) -> Result<Format, IoError> {
    if bytes.is_empty() {
        return Err(IoError::UnknownFormat {
            path: path.to_path_buf(),
            hint: "the file is empty (0 bytes)".into(),
        });
    }
    let head = &bytes[..bytes.len().min(512)];
    let text = String::from_utf8_lossy(head);
    let trimmed = text.trim_start();
    if head.starts_with(b"ply\n") || head.starts_with(b"ply\r\n") || head.starts_with(b"ply\r") {
        return Ok(Format::Ply);
    }
    if head.starts_with(b"\x89PNG\r\n\x1a\n") {
        return Ok(Format::DepthPng);
    }
    if head.starts_with(b"II*\0") || head.starts_with(b"MM\0*") {
        return Ok(Format::DepthTiff);
    }
    if trimmed.starts_with("# vtk DataFile") {
        return Ok(Format::Vtk);
    }
    // A binary STL is told by its length, which a stream's prefix does not have: for a
    // prefix it is the last guess (below), after every text format.
    if content == Content::Whole && stl::is_binary_stl(bytes) {
        return Ok(Format::Stl);
    }
    if trimmed.starts_with("solid") {
        return Ok(Format::Stl);
    }
    let first_keyword = text
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with('#'))
        .unwrap_or("");
    if trimmed.starts_with("# .PCD")
        || first_keyword.starts_with("VERSION")
        || first_keyword.starts_with("FIELDS")
    {
        return Ok(Format::Pcd);
    }
    // ModelNet writes the counts glued to the keyword: `OFF490 518 0`.
    if ["OFF", "COFF", "NOFF", "CNOFF", "STOFF"].iter().any(|k| {
        first_keyword.strip_prefix(k).is_some_and(|rest| {
            rest.is_empty() || rest.starts_with(|c: char| c.is_whitespace() || c.is_ascii_digit())
        })
    }) {
        return Ok(Format::Off);
    }
    let obj_kw = [
        "v ", "vn ", "vt ", "f ", "o ", "g ", "mtllib ", "usemtl ", "s ",
    ];
    if obj_kw.iter().any(|k| first_keyword.starts_with(k)) {
        return Ok(Format::Obj);
    }
    let numeric = first_keyword
        .split(|c: char| c.is_whitespace() || c == ',' || c == ';')
        .filter(|s| !s.is_empty())
        .all(|t| t.parse::<f64>().is_ok());
    if numeric && !first_keyword.is_empty() {
        return Ok(Format::Xyz);
    }
    if let Some(f) = Format::from_extension(path).filter(|f| *f == Format::Xyz) {
        return Ok(f);
    }
    if content == Content::Prefix && may_begin_binary_stl(bytes) {
        return Ok(Format::Stl);
    }
    let hint: String = text.chars().take(40).filter(|c| !c.is_control()).collect();
    let hint = if hint.is_empty() {
        let hex: Vec<String> = head.iter().take(8).map(|b| format!("{b:02x}")).collect();
        format!("starts with the bytes {}", hex.join(" "))
    } else {
        format!("starts with {hint:?}")
    };
    Err(IoError::UnknownFormat {
        path: path.to_path_buf(),
        hint,
    })
}

use crate::{obj, off, pcd, ply, stl, vtk, xyz};

/// Reads a document from bytes already in memory; `path` names the source in errors.
///
/// # Errors
/// Any [`IoError`] the format's reader raises.
pub fn read_bytes(bytes: &[u8], path: &Path, opts: &ReadOptions) -> Result<Document, IoError> {
    let format = detect_format(bytes, path)?;
    let mut doc = match format {
        Format::Ply => ply::read(bytes, path, opts)?,
        Format::Pcd => pcd::read(bytes, path, opts)?,
        Format::Obj => obj::read(bytes, path, opts)?,
        Format::Stl => stl::read(bytes, path, opts)?,
        Format::Off => off::read(bytes, path, opts)?,
        Format::Xyz => xyz::read(bytes, path, opts)?,
        Format::Vtk => vtk::read(bytes, path, opts)?,
        Format::DepthPng | Format::DepthTiff => crate::depth::read(bytes, path, opts)?,
    };
    doc.meta.format = Some(format);
    let is_depth = matches!(format, Format::DepthPng | Format::DepthTiff);
    if let (Some(unit), false) = (opts.unit, is_depth) {
        doc.geometry.scale(unit.metres());
        doc.meta.unit = Some(unit);
    }
    validate(&doc, path)?;
    Ok(doc)
}

fn validate(doc: &Document, path: &Path) -> Result<(), IoError> {
    let r = match &doc.geometry {
        Geometry::Cloud(c) => c.validate(),
        Geometry::Range(r) => r.validate(),
        Geometry::Mesh(m) => m.validate(),
    };
    r.map_err(|source| IoError::Geometry {
        path: path.to_path_buf(),
        source,
    })
}

/// Reads a file, detecting its format from the content.
///
/// A regular file is read whole. Anything else (a pipe, `/dev/stdin`, a device) is read as
/// a stream: its first 64 KiB must look like a format marr reads (so `/dev/zero` or
/// `/dev/urandom` fail at once with [`IoError::UnknownFormat`]), and the whole stream must
/// end within [`ReadOptions::max_memory_bytes`].
///
/// # Errors
/// [`IoError::Io`] for a missing or unreadable file, [`IoError::IsDirectory`],
/// [`IoError::UnknownFormat`], [`IoError::StreamTooLong`] for a stream that does not end
/// within the limit, or the reader's error.
///
/// # Example
/// ```no_run
/// let doc = marr_io::read_path("scan.pcd".as_ref(), &marr_io::ReadOptions::default()).unwrap();
/// println!("{} holds a {}", "scan.pcd", doc.geometry.kind());
/// ```
pub fn read_path(path: &Path, opts: &ReadOptions) -> Result<Document, IoError> {
    let bytes = read_input_checked(path, opts.max_memory_bytes, |prefix, kind| {
        detect(prefix, path, Content::Prefix)
            .map(|_| ())
            .map_err(|e| match e {
                IoError::UnknownFormat { path, hint } => IoError::UnknownFormat {
                    path,
                    hint: format!(
                        "{hint}; not a regular file ({kind}), judged by its first {} KiB",
                        STREAM_PREFIX_BYTES >> 10
                    ),
                },
                other => other,
            })
    })
    .map_err(|e| e.into_io_error(path))?;
    read_bytes(&bytes, path, opts)
}

/// Bytes of a stream looked at before reading on ([`read_path`]).
const STREAM_PREFIX_BYTES: usize = 64 << 10;

/// Why [`read_input`] returned no bytes.
#[derive(Debug)]
pub(crate) enum InputError {
    /// The operating system's error.
    Os(std::io::Error),
    /// The path is a directory.
    IsDirectory,
    /// A stream longer than the limit.
    TooLong {
        kind: &'static str,
        limit_bytes: u64,
    },
    /// The stream's first bytes were refused.
    Rejected(IoError),
}

impl InputError {
    /// The error as marr-io's [`IoError`].
    pub(crate) fn into_io_error(self, path: &Path) -> IoError {
        let path = path.to_path_buf();
        match self {
            InputError::Os(source) => IoError::Io { path, source },
            InputError::IsDirectory => IoError::IsDirectory { path },
            InputError::TooLong { kind, limit_bytes } => IoError::StreamTooLong {
                path,
                kind,
                limit_bytes,
            },
            InputError::Rejected(e) => e,
        }
    }

    /// The error as a `std::io::Error` (for error types that hold one), without the path.
    pub(crate) fn into_std(self) -> std::io::Error {
        use std::io::{Error, ErrorKind};
        match self {
            InputError::Os(e) => e,
            InputError::IsDirectory => Error::new(ErrorKind::IsADirectory, "is a directory"),
            InputError::TooLong { kind, limit_bytes } => Error::new(
                ErrorKind::FileTooLarge,
                format!(
                    "not a regular file ({kind}) and longer than the {} read limit",
                    crate::error::human_bytes(limit_bytes)
                ),
            ),
            InputError::Rejected(e) => Error::other(e.to_string()),
        }
    }
}

/// What a non-regular file is, for messages.
fn file_kind(ft: std::fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if ft.is_char_device() {
            return "character device";
        }
        if ft.is_block_device() {
            return "block device";
        }
        if ft.is_fifo() {
            return "FIFO";
        }
        if ft.is_socket() {
            return "socket";
        }
    }
    let _ = ft;
    "special file"
}

/// The bytes of a text file at `path`: a regular file whole, anything else (a pipe, a
/// device) as a stream of at most `limit_bytes` whose first 64 KiB hold no NUL byte (so
/// `/dev/zero` is refused at once).
pub(crate) fn read_text_input(path: &Path, limit_bytes: u64) -> Result<Vec<u8>, InputError> {
    read_input_checked(path, limit_bytes, |prefix, kind| {
        if prefix.contains(&0) {
            Err(IoError::UnknownFormat {
                path: path.to_path_buf(),
                hint: format!(
                    "not a regular file ({kind}) and its first {} KiB hold NUL bytes, not text",
                    STREAM_PREFIX_BYTES >> 10
                ),
            })
        } else {
            Ok(())
        }
    })
}

/// [`read_input`], with `check_prefix` judging the first [`STREAM_PREFIX_BYTES`] of a
/// stream (with what the file is) before the rest is read.
fn read_input_checked(
    path: &Path,
    limit_bytes: u64,
    check_prefix: impl FnOnce(&[u8], &'static str) -> Result<(), IoError>,
) -> Result<Vec<u8>, InputError> {
    use std::io::Read;
    let mut file = std::fs::File::open(path).map_err(InputError::Os)?;
    let meta = file.metadata().map_err(InputError::Os)?;
    if meta.is_dir() {
        return Err(InputError::IsDirectory);
    }
    let mut bytes = Vec::new();
    if meta.is_file() {
        bytes.reserve(usize::try_from(meta.len()).unwrap_or(0));
        file.read_to_end(&mut bytes).map_err(InputError::Os)?;
        return Ok(bytes);
    }
    let kind = file_kind(meta.file_type());
    let too_long = || InputError::TooLong { kind, limit_bytes };
    let prefix = (STREAM_PREFIX_BYTES as u64).min(limit_bytes.saturating_add(1));
    (&mut file)
        .take(prefix)
        .read_to_end(&mut bytes)
        .map_err(InputError::Os)?;
    if (bytes.len() as u64) < prefix {
        return Ok(bytes); // the stream ended within the prefix
    }
    if bytes.len() as u64 > limit_bytes {
        return Err(too_long());
    }
    check_prefix(&bytes, kind).map_err(InputError::Rejected)?;
    let rest = limit_bytes.saturating_add(1) - bytes.len() as u64;
    file.take(rest)
        .read_to_end(&mut bytes)
        .map_err(InputError::Os)?;
    if bytes.len() as u64 > limit_bytes {
        return Err(too_long());
    }
    Ok(bytes)
}

/// Writes a document in `opts.format` (default: from the extension of `path`).
///
/// The file is written to a temporary sibling and renamed into place, so a crash never
/// leaves a half-written output; an existing file (or link: the link is replaced, never
/// followed) is replaced only with `opts.overwrite`; the directory must exist
/// ([`crate::output::write_file`]).
///
/// # Errors
/// [`IoError::WouldOverwrite`], [`IoError::CannotWrite`], [`IoError::UnknownFormat`],
/// [`IoError::IsDirectory`] or [`IoError::Io`].
pub fn write_path(doc: &Document, path: &Path, opts: &WriteOptions) -> Result<(), IoError> {
    crate::output::check_output_file(path, opts.overwrite)?;
    let format = opts
        .format
        .or_else(|| Format::from_extension(path))
        .ok_or_else(|| IoError::UnknownFormat {
            path: path.to_path_buf(),
            hint: "cannot tell the output format from the extension".into(),
        })?;
    let mut buf: Vec<u8> = Vec::new();
    write_to(doc, format, opts, &mut buf, path)?;
    crate::output::write_file(path, &buf, opts.overwrite)
}

/// Serialises a document in `format` into `out`; `path` names the target in errors.
///
/// # Errors
/// [`IoError::CannotWrite`] when the geometry does not fit the format.
pub fn write_to(
    doc: &Document,
    format: Format,
    opts: &WriteOptions,
    out: &mut dyn Write,
    path: &Path,
) -> Result<(), IoError> {
    match format {
        Format::Ply => ply::write(doc, opts, out, path),
        Format::Pcd => pcd::write(doc, opts, out, path),
        Format::Obj => obj::write(doc, opts, out, path),
        Format::Stl => stl::write(doc, opts, out, path),
        Format::Off => off::write(doc, opts, out, path),
        Format::Xyz => xyz::write(doc, opts, out, path),
        Format::DepthPng | Format::DepthTiff => crate::depth::write(doc, format, opts, out, path),
        Format::Vtk => Err(IoError::CannotWrite {
            format: "VTK",
            path: path.to_path_buf(),
            what: "anything (VTK is read-only in marr)".into(),
        }),
    }
}

/// Maps a `std::io::Error` raised while writing to `path`.
pub(crate) fn write_err(path: &Path) -> impl Fn(std::io::Error) -> IoError + '_ {
    move |source| IoError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Error for a premature end of data.
pub(crate) fn truncated(format: &'static str, path: &Path, offset: usize, what: &str) -> IoError {
    IoError::parse(
        format,
        path,
        Location::Byte(offset as u64),
        format!("file ends early: {what}"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn detect(bytes: &[u8]) -> Option<Format> {
        detect_format(bytes, Path::new("x")).ok()
    }

    #[test]
    fn detects_by_content() {
        assert_eq!(detect(b"ply\r\nformat ascii 1.0\r\n"), Some(Format::Ply));
        assert_eq!(
            detect(b"# .PCD v0.7 - Point Cloud Data\nVERSION 0.7\n"),
            Some(Format::Pcd)
        );
        assert_eq!(detect(b"VERSION .5\nFIELDS x y z\n"), Some(Format::Pcd));
        assert_eq!(detect(b"OFF\n3 1 0\n"), Some(Format::Off));
        assert_eq!(detect(b"OFF490 518 0\n"), Some(Format::Off));
        assert_eq!(detect(b"COFF\n"), Some(Format::Off));
        assert_eq!(detect(b"# comment\nv 1 2 3\n"), Some(Format::Obj));
        assert_eq!(
            detect(b"solid cube\nfacet normal 0 0 1\n"),
            Some(Format::Stl)
        );
        assert_eq!(detect(b"1.0 2.0 3.0\n4 5 6\n"), Some(Format::Xyz));
        assert_eq!(detect(b"# vtk DataFile Version 3.0\n"), Some(Format::Vtk));
        assert_eq!(detect(b"\x89PNG\r\n\x1a\n...."), Some(Format::DepthPng));
        assert_eq!(detect(b"II*\0...."), Some(Format::DepthTiff));
        assert_eq!(detect(b"OFFICE memo"), None);
        assert_eq!(detect(b"\x00\x01\x02garbage"), None);
    }

    #[test]
    fn binary_stl_starting_with_solid_is_binary() {
        let mut b = b"solid but binary".to_vec();
        b.resize(80, b' ');
        b.extend_from_slice(&1u32.to_le_bytes());
        b.extend_from_slice(&[0u8; 50]);
        assert!(stl::is_binary_stl(&b));
        assert_eq!(detect(&b), Some(Format::Stl));
    }

    #[test]
    fn refuses_to_overwrite_and_names_directories() {
        let dir = std::env::temp_dir().join(format!("marr-format-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let e = read_path(&dir, &ReadOptions::default()).unwrap_err();
        assert!(matches!(e, IoError::IsDirectory { .. }), "{e}");
        let e = read_path(&dir.join("missing.ply"), &ReadOptions::default()).unwrap_err();
        assert!(
            matches!(e, IoError::Io { .. }) && e.to_string().contains("missing.ply"),
            "{e}"
        );
        let out = dir.join("a.xyz");
        std::fs::write(&out, "1 2 3\n").unwrap();
        let doc = Document::new(Geometry::Cloud(PointCloud::from_points(vec![
            marr_geom::Point3::new(1.0, 2.0, 3.0),
        ])));
        let e = write_path(&doc, &out, &WriteOptions::default()).unwrap_err();
        assert!(matches!(e, IoError::WouldOverwrite { .. }), "{e}");
        assert_eq!(
            std::fs::read_to_string(&out).unwrap(),
            "1 2 3\n",
            "input untouched"
        );
        write_path(
            &doc,
            &out,
            &WriteOptions {
                overwrite: true,
                ..Default::default()
            },
        )
        .unwrap();
        let _ = std::fs::remove_dir_all(&dir);
    }
}
