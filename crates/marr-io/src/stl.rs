//! STL reader and writer, ascii and binary.
//!
//! **Detection.** A file is binary when `84 + 50 * n` equals its length, `n` being the
//! little-endian `u32` at byte 80 ([`is_binary_stl`]); a leading `solid` does not make a file
//! ascii (SolidWorks and others write `solid` into binary headers). Otherwise a file whose
//! text starts with `solid` is read as ascii; anything else is a binary file whose size
//! disagrees with its triangle count, reported as such.
//!
//! **Welding.** STL is a triangle soup: every facet repeats its corners. The reader welds
//! vertices by **exact** coordinate equality — the bit pattern of the three stored
//! coordinates (`f32` for binary, the parsed `f64` for ascii), with `-0.0` taken equal to
//! `0.0` — so vertex order is first appearance and no two distinct stored values are ever
//! merged. For tolerance welding call [`marr_geom::TriangleMesh::weld`] afterwards. Every
//! facet becomes a face, even one whose corners coincide (its count is the file's count).
//!
//! **Dropped.** Facet normals (recompute them from the faces; they are often wrong or zero)
//! and the two attribute bytes of binary facets. The 80-byte binary header (NULs trimmed) or
//! the ascii solid name is kept as the first entry of [`crate::Meta::comments`].
//!
//! **Writing.** [`WriteOptions::encoding`] `Ascii` writes ascii STL with shortest round-trip
//! `f64` text; anything else writes little-endian binary with `f32` coordinates and a header
//! that does not start with `solid`. Facet normals are computed from the faces.
//!
//! Written by hand: STL is small and the welding and detection rules matter more than a
//! crate's convenience.

use crate::xyz::{empty_file, fmt_f64, line_str, lines, parse_f64};
use crate::{Document, Encoding, Geometry, IoError, Location, Meta, ReadOptions, WriteOptions};
use marr_geom::{Point3, TriangleMesh};
use std::collections::HashMap;
use std::io::Write;
use std::path::Path;

const FORMAT: &str = "STL";

/// Welds corners by exact bit equality of their coordinates.
struct Welder {
    map: HashMap<[u64; 3], u32>,
    vertices: Vec<Point3<f64>>,
}

impl Welder {
    fn with_capacity(n: usize) -> Self {
        Self {
            map: HashMap::with_capacity(n),
            vertices: Vec::with_capacity(n),
        }
    }

    /// `key` holds the bit patterns of the stored values, `p` the position.
    fn index(&mut self, key: [u64; 3], p: Point3<f64>) -> Result<u32, ()> {
        if let Some(&i) = self.map.get(&key) {
            return Ok(i);
        }
        let i = u32::try_from(self.vertices.len()).map_err(|_| ())?;
        self.vertices.push(p);
        self.map.insert(key, i);
        Ok(i)
    }
}

fn key_f32(v: f32) -> u64 {
    if v == 0.0 {
        0
    } else {
        u64::from(v.to_bits())
    }
}

fn key_f64(v: f64) -> u64 {
    if v == 0.0 {
        0
    } else {
        v.to_bits()
    }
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

fn header_text(h: &[u8]) -> String {
    let end = h
        .iter()
        .rposition(|&b| b != 0 && b != b' ')
        .map_or(0, |i| i + 1);
    String::from_utf8_lossy(&h[..end])
        .chars()
        .map(|c| if c.is_control() { ' ' } else { c })
        .collect::<String>()
        .trim()
        .to_string()
}

/// Reads a STL file (ascii or binary) from memory into a welded [`Geometry::Mesh`].
///
/// # Errors
/// [`IoError::Parse`] for an empty file, a binary file whose size disagrees with its
/// triangle count (with both numbers), or malformed ascii (with the line).
///
/// # Example
/// ```
/// let stl = b"solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n\
///             vertex 0 1 0\nendloop\nendfacet\nendsolid t\n";
/// let doc = marr_io::stl::read(stl, "t.stl".as_ref(), &Default::default()).unwrap();
/// let marr_io::Geometry::Mesh(m) = doc.geometry else { panic!() };
/// assert_eq!((m.vertices.len(), m.faces.len()), (3, 1));
/// ```
pub fn read(bytes: &[u8], path: &Path, _opts: &ReadOptions) -> Result<Document, IoError> {
    if bytes.iter().all(|b| b.is_ascii_whitespace()) {
        return Err(empty_file(FORMAT, path));
    }
    if is_binary_stl(bytes) {
        return read_binary(bytes, path);
    }
    let starts_solid = bytes
        .iter()
        .skip_while(|b| b.is_ascii_whitespace())
        .take(5)
        .eq(b"solid");
    let looks_binary = bytes.iter().take(512).any(|&b| b == 0);
    if starts_solid && !looks_binary {
        return read_ascii(bytes, path);
    }
    if bytes.len() < 84 {
        return Err(IoError::parse(
            FORMAT,
            path,
            Location::Byte(bytes.len() as u64),
            format!(
                "file ends early: binary STL needs an 84-byte header, file has {} bytes",
                bytes.len()
            ),
        ));
    }
    let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as u64;
    Err(IoError::parse(
        FORMAT,
        path,
        Location::Byte(80),
        format!(
            "binary STL claims {n} triangles, which needs {} bytes, but the file has {} (truncated or not STL)",
            84 + 50 * n,
            bytes.len()
        ),
    ))
}

fn read_binary(bytes: &[u8], path: &Path) -> Result<Document, IoError> {
    let n = (bytes.len() - 84) / 50;
    let mut welder = Welder::with_capacity(n / 2 + 3);
    let mut faces = Vec::with_capacity(n);
    let f32_at = |b: &[u8], o: usize| f32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]]);
    for (t, rec) in bytes[84..].chunks_exact(50).enumerate() {
        let mut face = [0u32; 3];
        for (k, slot) in face.iter_mut().enumerate() {
            let o = 12 + 12 * k;
            let (x, y, z) = (f32_at(rec, o), f32_at(rec, o + 4), f32_at(rec, o + 8));
            let key = [key_f32(x), key_f32(y), key_f32(z)];
            let p = Point3::new(f64::from(x), f64::from(y), f64::from(z));
            *slot = welder
                .index(key, p)
                .map_err(|_| too_many(path, Location::Byte(84 + 50 * t as u64)))?;
        }
        faces.push(face);
    }
    let mesh = TriangleMesh {
        vertices: welder.vertices,
        faces,
        ..Default::default()
    };
    let mut meta = Meta {
        encoding: Some(Encoding::BinaryLittleEndian),
        ..Default::default()
    };
    let h = header_text(&bytes[..80]);
    if !h.is_empty() {
        meta.comments.push(h);
    }
    Ok(Document {
        geometry: Geometry::Mesh(mesh),
        meta,
    })
}

fn too_many(path: &Path, at: Location) -> IoError {
    IoError::parse(FORMAT, path, at, "more than 2^32 distinct vertices")
}

fn read_ascii(bytes: &[u8], path: &Path) -> Result<Document, IoError> {
    let mut welder = Welder::with_capacity(1024);
    let mut faces: Vec<[u32; 3]> = Vec::new();
    let mut meta = Meta {
        encoding: Some(Encoding::Ascii),
        ..Default::default()
    };
    let mut corners: Vec<u32> = Vec::with_capacity(3);
    let mut in_facet = false;
    let mut facet_line = 0usize;
    let mut last_line = 0usize;
    let err = |no: usize, msg: String| IoError::parse(FORMAT, path, Location::Line(no), msg);
    for (no, raw) in lines(bytes) {
        last_line = no;
        let s = line_str(FORMAT, path, no, raw)?.trim();
        if s.is_empty() {
            continue;
        }
        let mut toks = s.split_ascii_whitespace();
        let kw = toks.next().unwrap_or("");
        match kw {
            "solid" => {
                let name = s["solid".len()..].trim();
                if !name.is_empty() && meta.comments.is_empty() {
                    meta.comments.push(name.to_string());
                }
            }
            "facet" => {
                if in_facet {
                    return Err(err(
                        no,
                        format!("`facet` inside the facet opened at line {facet_line}"),
                    ));
                }
                in_facet = true;
                facet_line = no;
                corners.clear();
            }
            "outer" | "endloop" => {}
            "vertex" => {
                if !in_facet {
                    return Err(err(no, "`vertex` outside a facet".into()));
                }
                let mut c = [0f64; 3];
                for v in &mut c {
                    let t = toks
                        .next()
                        .ok_or_else(|| err(no, "`vertex` needs 3 coordinates".into()))?;
                    *v = parse_f64(FORMAT, path, no, t, "a vertex coordinate")?;
                }
                if corners.len() == 3 {
                    return Err(err(
                        no,
                        format!("facet at line {facet_line} has more than 3 vertices"),
                    ));
                }
                let key = [key_f64(c[0]), key_f64(c[1]), key_f64(c[2])];
                let i = welder
                    .index(key, Point3::new(c[0], c[1], c[2]))
                    .map_err(|_| too_many(path, Location::Line(no)))?;
                corners.push(i);
            }
            "endfacet" => {
                if !in_facet {
                    return Err(err(no, "`endfacet` without `facet`".into()));
                }
                if corners.len() != 3 {
                    return Err(err(
                        no,
                        format!(
                            "facet at line {facet_line} has {} vertices, expected 3",
                            corners.len()
                        ),
                    ));
                }
                faces.push([corners[0], corners[1], corners[2]]);
                in_facet = false;
            }
            "endsolid" => {
                if in_facet {
                    return Err(err(
                        no,
                        format!("`endsolid` inside the facet opened at line {facet_line}"),
                    ));
                }
            }
            other => {
                return Err(err(
                    no,
                    format!("unexpected keyword {other:?} in ascii STL"),
                ));
            }
        }
    }
    if in_facet {
        return Err(IoError::parse(
            FORMAT,
            path,
            Location::Line(last_line),
            format!("file ends early: facet opened at line {facet_line} is not closed"),
        ));
    }
    let mesh = TriangleMesh {
        vertices: welder.vertices,
        faces,
        ..Default::default()
    };
    Ok(Document {
        geometry: Geometry::Mesh(mesh),
        meta,
    })
}

/// Writes a mesh as STL: ascii when `opts.encoding` is [`Encoding::Ascii`], else binary.
///
/// # Errors
/// [`IoError::CannotWrite`] for a cloud or range image (STL holds only triangles) or more than
/// `u32::MAX` faces in binary; [`IoError::Io`] when the output fails.
pub fn write(
    doc: &Document,
    opts: &WriteOptions,
    out: &mut dyn Write,
    path: &Path,
) -> Result<(), IoError> {
    let Geometry::Mesh(m) = &doc.geometry else {
        return Err(IoError::CannotWrite {
            format: FORMAT,
            path: path.to_path_buf(),
            what: format!("a {} (STL holds only triangles)", doc.geometry.kind()),
        });
    };
    m.validate().map_err(|source| IoError::Geometry {
        path: path.to_path_buf(),
        source,
    })?;
    let normals = m.face_normals();
    let werr = crate::format::write_err(path);
    if opts.encoding == Encoding::Ascii {
        let name: String = doc
            .meta
            .comments
            .first()
            .map(|c| c.chars().filter(|ch| !ch.is_control()).collect())
            .unwrap_or_else(|| "marr".to_string());
        let mut s = String::with_capacity(m.faces.len() * 200 + 64);
        s.push_str(&format!("solid {name}\n"));
        for (f, n) in normals.iter().enumerate() {
            s.push_str(&format!(
                "facet normal {} {} {}\n outer loop\n",
                fmt_f64(n.x),
                fmt_f64(n.y),
                fmt_f64(n.z)
            ));
            for p in m.triangle(f) {
                s.push_str(&format!(
                    "  vertex {} {} {}\n",
                    fmt_f64(p.x),
                    fmt_f64(p.y),
                    fmt_f64(p.z)
                ));
            }
            s.push_str(" endloop\nendfacet\n");
            if s.len() > 1 << 20 {
                out.write_all(s.as_bytes()).map_err(&werr)?;
                s.clear();
            }
        }
        s.push_str(&format!("endsolid {name}\n"));
        return out.write_all(s.as_bytes()).map_err(werr);
    }
    let count = u32::try_from(m.faces.len()).map_err(|_| IoError::CannotWrite {
        format: FORMAT,
        path: path.to_path_buf(),
        what: format!(
            "{} faces (binary STL holds at most 2^32 - 1)",
            m.faces.len()
        ),
    })?;
    let mut header = [b' '; 80];
    let text = b"binary STL written by marr";
    header[..text.len()].copy_from_slice(text);
    let mut buf = Vec::with_capacity(84 + 50 * m.faces.len());
    buf.extend_from_slice(&header);
    buf.extend_from_slice(&count.to_le_bytes());
    for (f, n) in normals.iter().enumerate() {
        for v in [n.x, n.y, n.z] {
            buf.extend_from_slice(&(v as f32).to_le_bytes());
        }
        for p in m.triangle(f) {
            for v in [p.x, p.y, p.z] {
                buf.extend_from_slice(&(v as f32).to_le_bytes());
            }
        }
        buf.extend_from_slice(&[0, 0]);
    }
    out.write_all(&buf).map_err(werr)
}
