//! Format detection and the read / write entry points.

use crate::{IoError, Location};
use marr_geom::{PinholeIntrinsics, PointCloud, RangeImage, TriangleMesh};
use std::io::Write;
use std::path::{Path, PathBuf};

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
    /// Depth images: values at or beyond this depth (metres) are treated as no return.
    pub max_depth_m: f64,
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

/// Default of [`ReadOptions::max_memory_bytes`]: 4 GiB.
pub const DEFAULT_MAX_MEMORY_BYTES: u64 = 4 << 30;

impl Default for ReadOptions {
    fn default() -> Self {
        Self {
            unit: None,
            depth_units_per_m: 1000.0,
            intrinsics: None,
            max_depth_m: f64::INFINITY,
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
    if stl::is_binary_stl(bytes) {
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
    let hint: String = text.chars().take(40).filter(|c| !c.is_control()).collect();
    Err(IoError::UnknownFormat {
        path: path.to_path_buf(),
        hint: format!("starts with {hint:?}"),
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
/// # Errors
/// [`IoError::Io`] for a missing or unreadable file, [`IoError::IsDirectory`], or the
/// reader's error.
///
/// # Example
/// ```no_run
/// let doc = marr_io::read_path("scan.pcd".as_ref(), &marr_io::ReadOptions::default()).unwrap();
/// println!("{} holds a {}", "scan.pcd", doc.geometry.kind());
/// ```
pub fn read_path(path: &Path, opts: &ReadOptions) -> Result<Document, IoError> {
    if path.is_dir() {
        return Err(IoError::IsDirectory {
            path: path.to_path_buf(),
        });
    }
    let bytes = std::fs::read(path).map_err(|source| IoError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    read_bytes(&bytes, path, opts)
}

/// Writes a document in `opts.format` (default: from the extension of `path`).
///
/// The file is written to a temporary sibling and renamed into place, so a crash never
/// leaves a half-written output; an existing file is replaced only with `opts.overwrite`.
///
/// # Errors
/// [`IoError::WouldOverwrite`], [`IoError::CannotWrite`], [`IoError::UnknownFormat`] or
/// [`IoError::Io`].
pub fn write_path(doc: &Document, path: &Path, opts: &WriteOptions) -> Result<(), IoError> {
    if path.exists() && !opts.overwrite {
        return Err(IoError::WouldOverwrite {
            path: path.to_path_buf(),
        });
    }
    let format = opts
        .format
        .or_else(|| Format::from_extension(path))
        .ok_or_else(|| IoError::UnknownFormat {
            path: path.to_path_buf(),
            hint: "cannot tell the output format from the extension".into(),
        })?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        if !dir.is_dir() {
            return Err(IoError::Io {
                path: path.to_path_buf(),
                source: std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    format!("the output directory {} does not exist", dir.display()),
                ),
            });
        }
    }
    let mut buf: Vec<u8> = Vec::new();
    write_to(doc, format, opts, &mut buf, path)?;
    let tmp = tmp_sibling(path);
    let io = |source| IoError::Io {
        path: path.to_path_buf(),
        source,
    };
    std::fs::write(&tmp, &buf).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        io(e)
    })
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

fn tmp_sibling(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.marr-tmp-{}", std::process::id()))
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
