//! OFF (Object File Format, Geomview / Princeton / ModelNet) reader and writer.
//!
//! Reads `OFF`, `COFF` (vertex colours), `NOFF` (vertex normals), `CNOFF` and `STOFF` /
//! `STCOFF` (texture coordinates, ignored). `#` starts a comment anywhere on a line; blank
//! lines are skipped. The counts `nv nf ne` may follow the keyword on the same line, and
//! ModelNet's `OFF490 518 0` (no space) is accepted. Each vertex and each face must be on
//! its own line (the Geomview convention): a vertex line is `x y z [nx ny nz] [r g b [a]]
//! [s t]`, a face line `n i_1 .. i_n [colour]` (face colours are ignored). Polygons are
//! cut into triangles as zig-zag strips (as OBJ polygons). A file with no face is a point cloud.
//!
//! Colours are integers 0..=255 unless some colour token of the file holds a `.` or an
//! exponent, in which case all are floats in 0..=1.
//!
//! Counts are checked against the lines present before anything is allocated.
//! Unsupported: `4OFF` (homogeneous) and `nOFF` (n-dimensional) and binary OFF.
//!
//! Written by hand: the format is a few lines of text rules.

use crate::xyz::{empty_file, fmt_f64, line_str, lines, parse_count, parse_f64};
use crate::{Document, Encoding, Geometry, IoError, Location, Meta, ReadOptions, WriteOptions};
use marr_geom::{Point3, PointCloud, Rgba, TriangleMesh, Vector3};
use std::io::Write;
use std::path::Path;

const FORMAT: &str = "OFF";

/// Non-comment, non-blank lines with their numbers.
fn content_lines(bytes: &[u8], path: &Path) -> Result<Vec<(usize, String)>, IoError> {
    let mut out = Vec::new();
    for (no, raw) in lines(bytes) {
        let raw = match raw.iter().position(|&b| b == b'#') {
            Some(i) => &raw[..i],
            None => raw,
        };
        let s = line_str(FORMAT, path, no, raw)?.trim();
        if !s.is_empty() {
            out.push((no, s.to_string()));
        }
    }
    Ok(out)
}

#[derive(Default)]
struct Header {
    normals: bool,
    colors: bool,
    texcoords: bool,
}

fn parse_keyword(kw: &str) -> Option<Header> {
    let mut h = Header::default();
    let mut rest = kw;
    if let Some(r) = rest.strip_prefix("ST") {
        h.texcoords = true;
        rest = r;
    }
    if let Some(r) = rest.strip_prefix('C') {
        h.colors = true;
        rest = r;
    }
    if let Some(r) = rest.strip_prefix('N') {
        h.normals = true;
        rest = r;
    }
    (rest == "OFF").then_some(h)
}

/// Reads an OFF file from memory: a [`Geometry::Mesh`], or a [`Geometry::Cloud`] when the file
/// has no face.
///
/// # Errors
/// [`IoError::Parse`] naming the line for a bad header, counts larger than the lines present,
/// a malformed vertex or face, or a face index out of range; [`IoError::Unsupported`] for
/// `4OFF`, `nOFF` or binary OFF.
///
/// # Example
/// ```
/// let off = b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
/// let doc = marr_io::off::read(off, "t.off".as_ref(), &Default::default()).unwrap();
/// assert_eq!(doc.geometry.kind(), "mesh");
/// ```
pub fn read(bytes: &[u8], path: &Path, _opts: &ReadOptions) -> Result<Document, IoError> {
    let ls = content_lines(bytes, path)?;
    let Some((hno, first)) = ls.first() else {
        return Err(empty_file(FORMAT, path));
    };
    let hno = *hno;
    let err = |no: usize, m: String| IoError::parse(FORMAT, path, Location::Line(no), m);
    // Keyword: the leading letters; anything after them (counts) belongs to the count line.
    let split = first.find("OFF").map_or(first.len(), |i| i + 3);
    let (kw, after) = first.split_at(split);
    if kw.contains(['4', 'n']) {
        return Err(IoError::Unsupported {
            format: FORMAT,
            path: path.to_path_buf(),
            what: format!("{kw} (homogeneous or n-dimensional OFF)"),
        });
    }
    let header = parse_keyword(kw).ok_or_else(|| {
        err(
            hno,
            format!("expected OFF, COFF, NOFF, CNOFF or STOFF, got {kw:?}"),
        )
    })?;
    if after.trim_start().starts_with("BINARY") {
        return Err(IoError::Unsupported {
            format: FORMAT,
            path: path.to_path_buf(),
            what: "binary OFF".into(),
        });
    }
    let mut idx = 1usize;
    let (cno, counts): (usize, Vec<&str>) = if after.trim().is_empty() {
        let (no, s) = ls
            .get(1)
            .ok_or_else(|| err(hno, "file ends early: no `nv nf ne` line".into()))?;
        idx = 2;
        (*no, s.split_ascii_whitespace().collect())
    } else {
        (hno, after.split_ascii_whitespace().collect())
    };
    if counts.len() < 2 {
        return Err(err(
            cno,
            format!("expected `nv nf [ne]`, got {:?}", counts.join(" ")),
        ));
    }
    let nv = parse_count(FORMAT, path, cno, counts[0], "the vertex count")?;
    let nf = parse_count(FORMAT, path, cno, counts[1], "the face count")?;
    let avail = ls.len() - idx;
    if nv > avail || nf > avail - nv {
        return Err(err(
            cno,
            format!(
                "file ends early: header claims {nv} vertices and {nf} faces, but only {avail} lines follow"
            ),
        ));
    }
    // Vertices.
    let mut points = Vec::with_capacity(nv);
    let mut normals: Vec<Vector3<f64>> = Vec::new();
    let mut raw_colors: Vec<[f64; 4]> = Vec::new();
    let mut float_colors = false;
    let base = 3 + if header.normals { 3 } else { 0 };
    for (no, s) in &ls[idx..idx + nv] {
        let toks: Vec<&str> = s.split_ascii_whitespace().collect();
        let tex = if header.texcoords { 2 } else { 0 };
        let need = base + if header.colors { 3 } else { 0 } + tex;
        if toks.len() < need {
            return Err(err(
                *no,
                format!("vertex line needs {need} values, got {}", toks.len()),
            ));
        }
        let ncol = toks.len() - base - tex;
        let v = |k: usize| parse_f64(FORMAT, path, *no, toks[k], "a vertex value");
        points.push(Point3::new(v(0)?, v(1)?, v(2)?));
        if header.normals {
            normals.push(Vector3::new(v(3)?, v(4)?, v(5)?));
        }
        if header.colors {
            let mut c = [0.0, 0.0, 0.0, f64::NAN];
            for (k, slot) in c.iter_mut().enumerate().take(ncol.min(4)) {
                let t = toks[base + k];
                float_colors |= t.contains(['.', 'e', 'E']);
                *slot = v(base + k)?;
            }
            raw_colors.push(c);
        }
    }
    idx += nv;
    let colors: Option<Vec<Rgba>> = header.colors.then(|| {
        let s = if float_colors { 255.0 } else { 1.0 };
        let q = |x: f64| (x * s).round().clamp(0.0, 255.0) as u8;
        raw_colors
            .iter()
            .map(|c| {
                [
                    q(c[0]),
                    q(c[1]),
                    q(c[2]),
                    if c[3].is_nan() { 255 } else { q(c[3]) },
                ]
            })
            .collect()
    });
    let normals = header.normals.then_some(normals);
    let meta = Meta {
        encoding: Some(Encoding::Ascii),
        ..Default::default()
    };
    if nf == 0 {
        let cloud = PointCloud {
            points,
            normals,
            colors,
            ..Default::default()
        };
        return Ok(Document {
            geometry: Geometry::Cloud(cloud),
            meta,
        });
    }
    let mut faces = Vec::with_capacity(nf);
    let mut poly: Vec<u32> = Vec::with_capacity(8);
    for (no, s) in &ls[idx..idx + nf] {
        let mut toks = s.split_ascii_whitespace();
        let k = parse_count(
            FORMAT,
            path,
            *no,
            toks.next().unwrap_or(""),
            "the face corner count",
        )?;
        if k < 3 {
            return Err(err(
                *no,
                format!("a face needs at least 3 corners, got {k}"),
            ));
        }
        poly.clear();
        for _ in 0..k {
            let t = toks
                .next()
                .ok_or_else(|| err(*no, format!("face claims {k} corners but lists fewer")))?;
            let i = parse_count(FORMAT, path, *no, t, "a vertex index")?;
            if i >= nv {
                return Err(err(
                    *no,
                    format!("vertex index {i} out of range (file has {nv} vertices)"),
                ));
            }
            poly.push(i as u32);
        }
        crate::polygon::triangulate_polygon(&poly, &mut faces);
    }
    let mesh = TriangleMesh {
        vertices: points,
        faces,
        vertex_normals: normals,
        vertex_colors: colors,
        ..Default::default()
    };
    Ok(Document {
        geometry: Geometry::Mesh(mesh),
        meta,
    })
}

/// Writes a mesh (or a cloud, or a range image's valid pixels, as a face-less OFF) as
/// `OFF` / `COFF` / `NOFF` / `CNOFF`, numbers in shortest round-trip form, colours as
/// integers `r g b a`.
///
/// # Errors
/// [`IoError::Io`] when the output fails.
pub fn write(
    doc: &Document,
    _opts: &WriteOptions,
    out: &mut dyn Write,
    path: &Path,
) -> Result<(), IoError> {
    let (points, normals, colors, faces) = doc.geometry.vertex_arrays();
    let mut s = String::with_capacity(points.len() * 60 + faces.len() * 24 + 32);
    let kw = match (colors.is_some(), normals.is_some()) {
        (true, true) => "CNOFF",
        (true, false) => "COFF",
        (false, true) => "NOFF",
        (false, false) => "OFF",
    };
    s.push_str(&format!("{kw}\n{} {} 0\n", points.len(), faces.len()));
    for (i, p) in points.iter().enumerate() {
        s.push_str(&format!(
            "{} {} {}",
            fmt_f64(p.x),
            fmt_f64(p.y),
            fmt_f64(p.z)
        ));
        if let Some(n) = normals.as_ref().and_then(|n| n.get(i)) {
            s.push_str(&format!(
                " {} {} {}",
                fmt_f64(n.x),
                fmt_f64(n.y),
                fmt_f64(n.z)
            ));
        }
        if let Some(c) = colors.as_ref().and_then(|c| c.get(i)) {
            s.push_str(&format!(" {} {} {} {}", c[0], c[1], c[2], c[3]));
        }
        s.push('\n');
    }
    for f in faces {
        s.push_str(&format!("3 {} {} {}\n", f[0], f[1], f[2]));
    }
    out.write_all(s.as_bytes())
        .map_err(crate::format::write_err(path))
}
