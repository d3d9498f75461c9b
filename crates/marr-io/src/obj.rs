//! Wavefront OBJ reader and writer (geometry only).
//!
//! **Read:** `v x y z [w]` and `v x y z r g b` (colours as floats 0..=1, kept only if every
//! vertex has them), `vn`, and `f` with corners `v`, `v/vt`, `v//vn` or `v/vt/vn`; indices
//! are 1-based, negative ones count back from the last element defined so far. Polygons are
//! cut into triangles as zig-zag strips (triangles and quads as a fan from the first corner; big
//! polygons with every corner in at most 4 triangles, not slivers on one corner). `vt`, `o`, `g`, `s`, `usemtl`, `mtllib` and other
//! statements are ignored; `l` (lines) and `p` (points) only mark the file as holding no
//! surface. `#` lines are kept in [`crate::Meta::comments`]; a trailing `\` continues a line.
//!
//! A file with at least one `f` is a [`Geometry::Mesh`]; otherwise (vertices only, lines or
//! points) a [`Geometry::Cloud`] of all `v`, with normals when there are exactly as many
//! `vn` as `v` (the order of a point export).
//!
//! **Lenient reading.** A face with fewer than 3 corners is dropped, and a face corner whose
//! normal index names no `vn` (`f 1//1 2//2 3//3` in a file without `vn`) loses its normal
//! index, keeping the vertex; each kind is reported once in [`crate::Meta::warnings`] with
//! its count and first line. Vertex indices out of range stay an error.
//!
//! **Vertex normals** come from `vn` only when the faces map them one per vertex: every face
//! corner names a `vn`, and every corner of the same vertex names the same normal (same index,
//! or an identical vector). Otherwise (faceted `vn` per face corner, missing ones) the mesh
//! has no vertex normals; recompute them. Vertices no face uses get a NaN normal.
//!
//! **Write:** `v` (with `r g b` when the mesh has colours), `vn` when it has normals, and
//! `f a//a b//b c//c` (or `f a b c`); numbers in shortest round-trip form. A cloud (or a
//! range image's valid pixels) is written as `v` / `vn` lines.
//!
//! Written by hand: the geometry subset of OBJ is small; crates such as `tobj` do not report
//! errors with line numbers or keep the per-vertex normal rule above.

use crate::xyz::{empty_file, fmt_f64, line_str, lines, parse_f64};
use crate::{Document, Encoding, Geometry, IoError, Location, Meta, ReadOptions, WriteOptions};
use marr_geom::{Point3, PointCloud, Rgba, TriangleMesh, Vector3};
use std::io::Write;
use std::path::Path;

const FORMAT: &str = "OBJ";

const NO_NORMAL: u32 = u32::MAX;

/// An OBJ index looked up against the elements defined so far.
enum Index {
    /// 0-based index of a defined element.
    Found(u32),
    /// A well-formed index (as written) naming no defined element.
    Dangling(i64),
}

/// Looks up an OBJ index (1-based, or negative = relative) among `count` elements.
fn lookup(tok: &str, count: usize, what: &str, path: &Path, no: usize) -> Result<Index, IoError> {
    let err = |m: String| IoError::parse(FORMAT, path, Location::Line(no), m);
    let i: i64 = tok
        .parse()
        .map_err(|_| err(format!("expected a {what} index, got {tok:?}")))?;
    let r = if i > 0 {
        i - 1
    } else if i < 0 {
        count as i64 + i
    } else {
        return Err(err(format!(
            "{what} index 0 is invalid (OBJ indices start at 1)"
        )));
    };
    if r < 0 || r as usize >= count || r >= i64::from(u32::MAX) {
        return Ok(Index::Dangling(i));
    }
    Ok(Index::Found(r as u32))
}

/// Resolves an OBJ index that must name a defined element.
fn resolve(tok: &str, count: usize, what: &str, path: &Path, no: usize) -> Result<u32, IoError> {
    match lookup(tok, count, what, path, no)? {
        Index::Found(r) => Ok(r),
        Index::Dangling(i) => Err(IoError::parse(
            FORMAT,
            path,
            Location::Line(no),
            format!("{what} index {i} out of range ({count} defined so far)"),
        )),
    }
}

/// Occurrences of one kind of repair: how many, and the first line and detail.
#[derive(Default)]
struct Repairs {
    count: usize,
    first: Option<(usize, String)>,
}

impl Repairs {
    fn note(&mut self, line: usize, detail: impl FnOnce() -> String) {
        self.count += 1;
        if self.first.is_none() {
            self.first = Some((line, detail()));
        }
    }
}

/// Reads an OBJ file from memory.
///
/// # Errors
/// [`IoError::Parse`] with the line for a malformed number or index, an index that is 0, or
/// a vertex index that refers past the vertices defined so far; an empty file.
///
/// # Example
/// ```
/// let obj = b"v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n";
/// let doc = marr_io::obj::read(obj, "q.obj".as_ref(), &Default::default()).unwrap();
/// let marr_io::Geometry::Mesh(m) = doc.geometry else { panic!() };
/// assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3]]);
/// ```
pub fn read(bytes: &[u8], path: &Path, _opts: &ReadOptions) -> Result<Document, IoError> {
    let mut meta = Meta {
        encoding: Some(Encoding::Ascii),
        ..Default::default()
    };
    let mut vertices: Vec<Point3<f64>> = Vec::new();
    let mut colors: Vec<Rgba> = Vec::new();
    let mut all_colored = true;
    let mut normals: Vec<Vector3<f64>> = Vec::new();
    let mut faces: Vec<[u32; 3]> = Vec::new();
    // Per vertex: the vn index its corners name (NO_NORMAL = none yet).
    let mut vn_of: Vec<u32> = Vec::new();
    let mut normals_ok = true;
    let mut any_statement = false;
    let mut poly: Vec<(u32, u32)> = Vec::with_capacity(8);
    let mut corner_ids: Vec<u32> = Vec::with_capacity(8);
    let mut pending = String::new();
    let mut pending_no = 0usize;
    let mut short_faces = Repairs::default();
    let mut dangling_normals = Repairs::default();
    for (no, raw) in lines(bytes) {
        let s = line_str(FORMAT, path, no, raw)?;
        if let Some(head) = s.trim_end().strip_suffix('\\') {
            if pending.is_empty() {
                pending_no = no;
            }
            pending.push_str(head);
            pending.push(' ');
            continue;
        }
        let joined;
        let (no, s) = if pending.is_empty() {
            (no, s)
        } else {
            pending.push_str(s);
            joined = std::mem::take(&mut pending);
            (pending_no, joined.as_str())
        };
        let s = s.trim();
        if s.is_empty() {
            continue;
        }
        if let Some(c) = s.strip_prefix('#') {
            meta.comments.push(c.trim().to_string());
            continue;
        }
        any_statement = true;
        let mut toks = s.split_ascii_whitespace();
        let kw = toks.next().unwrap_or("");
        let err = |m: String| IoError::parse(FORMAT, path, Location::Line(no), m);
        match kw {
            "v" => {
                let vals: Vec<&str> = toks.collect();
                if vals.len() < 3 {
                    return Err(err(format!("`v` needs 3 coordinates, got {}", vals.len())));
                }
                let f = |k: usize| parse_f64(FORMAT, path, no, vals[k], "a vertex coordinate");
                vertices.push(Point3::new(f(0)?, f(1)?, f(2)?));
                if vals.len() >= 6 {
                    let q = |x: f64| (x * 255.0).round().clamp(0.0, 255.0) as u8;
                    colors.push([q(f(3)?), q(f(4)?), q(f(5)?), 255]);
                } else {
                    all_colored = false;
                }
                vn_of.push(NO_NORMAL);
            }
            "vn" => {
                let vals: Vec<&str> = toks.collect();
                if vals.len() < 3 {
                    return Err(err(format!("`vn` needs 3 components, got {}", vals.len())));
                }
                let f = |k: usize| parse_f64(FORMAT, path, no, vals[k], "a normal component");
                normals.push(Vector3::new(f(0)?, f(1)?, f(2)?));
            }
            "f" | "fo" => {
                poly.clear();
                for t in toks {
                    let mut parts = t.split('/');
                    let v = resolve(
                        parts.next().unwrap_or(""),
                        vertices.len(),
                        "vertex",
                        path,
                        no,
                    )?;
                    let _vt = parts.next();
                    let n = match parts.next() {
                        Some(n) if !n.is_empty() => {
                            match lookup(n, normals.len(), "normal", path, no)? {
                                Index::Found(n) => n,
                                Index::Dangling(i) => {
                                    let defined = normals.len();
                                    dangling_normals.note(no, || {
                                        format!("normal index {i}, {defined} `vn` defined so far")
                                    });
                                    NO_NORMAL
                                }
                            }
                        }
                        _ => NO_NORMAL,
                    };
                    poly.push((v, n));
                }
                if poly.len() < 3 {
                    let corners = poly.len();
                    short_faces.note(no, || format!("{corners} corner(s)"));
                    continue;
                }
                for &(v, n) in &poly {
                    if n == NO_NORMAL {
                        normals_ok = false;
                        continue;
                    }
                    let slot = &mut vn_of[v as usize];
                    if *slot == NO_NORMAL {
                        *slot = n;
                    } else if *slot != n && normals[*slot as usize] != normals[n as usize] {
                        normals_ok = false;
                    }
                }
                corner_ids.clear();
                corner_ids.extend(poly.iter().map(|&(v, _)| v));
                crate::polygon::triangulate_polygon(&corner_ids, &mut faces);
            }
            _ => {} // vt, l, p, o, g, s, usemtl, mtllib, ...: no geometry marr keeps.
        }
    }
    if !any_statement {
        return Err(empty_file(FORMAT, path));
    }
    if let Some((line, detail)) = &short_faces.first {
        meta.warnings.push(format!(
            "line {line}: {} face(s) with fewer than 3 corners dropped (the first has {detail})",
            short_faces.count
        ));
    }
    if let Some((line, detail)) = &dangling_normals.first {
        meta.warnings.push(format!(
            "line {line}: {} face corner(s) name a normal that is not defined ({detail}); their normal indices were dropped, the geometry kept",
            dangling_normals.count
        ));
    }
    let colors = (all_colored && !vertices.is_empty()).then_some(colors);
    if faces.is_empty() {
        let normals = (!normals.is_empty() && normals.len() == vertices.len()).then_some(normals);
        let cloud = PointCloud {
            points: vertices,
            normals,
            colors,
            ..Default::default()
        };
        return Ok(Document {
            geometry: Geometry::Cloud(cloud),
            meta,
        });
    }
    let vertex_normals = (normals_ok && !normals.is_empty()).then(|| {
        let nan = Vector3::new(f64::NAN, f64::NAN, f64::NAN);
        vn_of
            .iter()
            .map(|&n| {
                if n == NO_NORMAL {
                    nan
                } else {
                    normals[n as usize]
                }
            })
            .collect()
    });
    let mesh = TriangleMesh {
        vertices,
        faces,
        vertex_normals,
        vertex_colors: colors,
        ..Default::default()
    };
    Ok(Document {
        geometry: Geometry::Mesh(mesh),
        meta,
    })
}

/// Writes a document as OBJ (`v`, `vn`, `f`).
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
    let mut s = String::with_capacity(points.len() * 80 + faces.len() * 32 + 64);
    s.push_str("# written by marr\n");
    for c in &doc.meta.comments {
        for l in c.lines() {
            s.push_str(&format!("# {l}\n"));
        }
    }
    for (i, p) in points.iter().enumerate() {
        s.push_str(&format!(
            "v {} {} {}",
            fmt_f64(p.x),
            fmt_f64(p.y),
            fmt_f64(p.z)
        ));
        if let Some(c) = colors.as_ref().and_then(|c| c.get(i)) {
            let f = |x: u8| fmt_f64(f64::from(x) / 255.0);
            s.push_str(&format!(" {} {} {}", f(c[0]), f(c[1]), f(c[2])));
        }
        s.push('\n');
    }
    if let Some(ns) = &normals {
        for n in ns {
            s.push_str(&format!(
                "vn {} {} {}\n",
                fmt_f64(n.x),
                fmt_f64(n.y),
                fmt_f64(n.z)
            ));
        }
    }
    for f in faces {
        let (a, b, c) = (f[0] + 1, f[1] + 1, f[2] + 1);
        if normals.is_some() {
            s.push_str(&format!("f {a}//{a} {b}//{b} {c}//{c}\n"));
        } else {
            s.push_str(&format!("f {a} {b} {c}\n"));
        }
    }
    out.write_all(s.as_bytes())
        .map_err(crate::format::write_err(path))
}
