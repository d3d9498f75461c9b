//! Legacy VTK reader (ASCII `DATASET POLYDATA` only; read-only in marr).
//!
//! Header: `# vtk DataFile Version x.y`, a title line (kept in [`crate::Meta::comments`]),
//! `ASCII`, `DATASET POLYDATA`. Sections, in any order:
//! - `POINTS n float|double|int|...` — `3n` numbers;
//! - `VERTICES`, `LINES`, `POLYGONS`, `TRIANGLE_STRIPS` `ncells size` — `size` integers,
//!   each cell `k i_1 .. i_k`; or the version 5 layout `OFFSETS <type>` then `ncells`
//!   offsets, `CONNECTIVITY <type>` then `size` indices. Polygons are cut as zig-zag strips,
//!   strips unrolled with alternating orientation; lines and vertices carry no surface;
//! - `POINT_DATA n` followed by `NORMALS name type` (kept as normals) and `SCALARS name type
//!   [k]` + `LOOKUP_TABLE name` (single-component scalars kept as named scalars); other
//!   attributes (`CELL_DATA`, `FIELD`, `COLOR_SCALARS`, `VECTORS`, ...) end the read, and what
//!   was read so far is returned.
//!
//! Polygons or strips give a [`Geometry::Mesh`], otherwise the points are a
//! [`Geometry::Cloud`]. Every count is checked against the tokens left in the file before
//! anything is allocated. `BINARY` files and other datasets are [`IoError::Unsupported`].
//!
//! Written by hand: no maintained Rust crate reads legacy VTK with error positions; the
//! `vtkio` crate exists but pulls in much more than this subset needs.

use crate::xyz::{empty_file, line_str, lines};
use crate::{Document, Encoding, Geometry, IoError, Location, Meta, ReadOptions, WriteOptions};
use marr_geom::{Point3, PointCloud, ScalarField, TriangleMesh, Vector3};
use std::io::Write;
use std::path::Path;

const FORMAT: &str = "VTK";

/// Whitespace tokens with their line numbers.
struct Tokens<'a> {
    toks: Vec<(usize, &'a str)>,
    pos: usize,
    path: &'a Path,
}

impl<'a> Tokens<'a> {
    fn line(&self) -> usize {
        self.toks
            .get(self.pos)
            .or(self.toks.last())
            .map_or(1, |t| t.0)
    }
    fn left(&self) -> usize {
        self.toks.len() - self.pos
    }
    fn err(&self, m: impl Into<String>) -> IoError {
        IoError::parse(FORMAT, self.path, Location::Line(self.line()), m)
    }
    fn peek(&self) -> Option<&'a str> {
        self.toks.get(self.pos).map(|t| t.1)
    }
    fn next(&mut self, what: &str) -> Result<&'a str, IoError> {
        let t = self
            .toks
            .get(self.pos)
            .ok_or_else(|| self.err(format!("file ends early: expected {what}")))?;
        self.pos += 1;
        Ok(t.1)
    }
    fn f64(&mut self, what: &str) -> Result<f64, IoError> {
        let t = self.next(what)?;
        t.parse().map_err(|_| {
            IoError::parse(
                FORMAT,
                self.path,
                Location::Line(self.toks[self.pos - 1].0),
                format!("expected {what}, got {t:?}"),
            )
        })
    }
    fn usize(&mut self, what: &str) -> Result<usize, IoError> {
        let t = self.next(what)?;
        t.parse().map_err(|_| {
            IoError::parse(
                FORMAT,
                self.path,
                Location::Line(self.toks[self.pos - 1].0),
                format!("expected {what} (a non-negative integer), got {t:?}"),
            )
        })
    }
    /// Errors unless at least `n` tokens are left (before allocating for them).
    fn need(&self, n: usize, what: &str) -> Result<(), IoError> {
        if n > self.left() {
            // Report at the header line that announced the count (the previous token's).
            let line = self
                .pos
                .checked_sub(1)
                .and_then(|i| self.toks.get(i))
                .map_or(1, |t| t.0);
            return Err(IoError::parse(
                FORMAT,
                self.path,
                Location::Line(line),
                format!(
                    "file ends early: {what} needs {n} values, {} left",
                    self.left()
                ),
            ));
        }
        Ok(())
    }
}

/// Cells as flat (offsets, connectivity) arrays.
struct Cells {
    offsets: Vec<usize>,
    conn: Vec<usize>,
}

fn read_cells(t: &mut Tokens, what: &str) -> Result<Cells, IoError> {
    let n = t.usize("a cell count")?;
    let size = t.usize("a cell list size")?;
    if t.peek() == Some("OFFSETS") {
        // Version 5: `n` is the number of offsets (cells + 1), `size` the connectivity length.
        t.next("OFFSETS")?;
        t.next("an offsets type")?;
        t.need(n, what)?;
        let offsets = (0..n)
            .map(|_| t.usize("an offset"))
            .collect::<Result<Vec<_>, _>>()?;
        if t.next("CONNECTIVITY")? != "CONNECTIVITY" {
            return Err(t.err(format!("{what}: expected CONNECTIVITY after the offsets")));
        }
        t.next("a connectivity type")?;
        t.need(size, what)?;
        let conn = (0..size)
            .map(|_| t.usize("a point index"))
            .collect::<Result<Vec<_>, _>>()?;
        if offsets.windows(2).any(|w| w[0] > w[1]) || offsets.last().is_some_and(|&o| o > size) {
            return Err(t.err(format!("{what}: offsets decrease or pass the connectivity")));
        }
        return Ok(Cells { offsets, conn });
    }
    t.need(size, what)?;
    if n > size {
        return Err(t.err(format!("{what}: {n} cells cannot fit in {size} values")));
    }
    let mut offsets = Vec::with_capacity(n + 1);
    let mut conn = Vec::with_capacity(size - n);
    offsets.push(0);
    let mut used = 0usize;
    for _ in 0..n {
        let k = t.usize("a cell size")?;
        used = used.saturating_add(k).saturating_add(1);
        if used > size {
            return Err(t.err(format!(
                "{what}: cells hold more than the {size} values announced"
            )));
        }
        for _ in 0..k {
            conn.push(t.usize("a point index")?);
        }
        offsets.push(conn.len());
    }
    if used != size {
        return Err(t.err(format!(
            "{what}: cells hold {used} values, header says {size}"
        )));
    }
    Ok(Cells { offsets, conn })
}

/// Reads an ASCII legacy VTK POLYDATA file from memory.
///
/// # Errors
/// [`IoError::Parse`] with the line for a bad header, a count larger than the values left,
/// a malformed number or a point index out of range; [`IoError::Unsupported`] for binary
/// files and datasets other than POLYDATA.
pub fn read(bytes: &[u8], path: &Path, _opts: &ReadOptions) -> Result<Document, IoError> {
    let mut it = lines(bytes);
    let Some((_, l1)) = it.next() else {
        return Err(empty_file(FORMAT, path));
    };
    let l1 = line_str(FORMAT, path, 1, l1)?;
    if !l1.trim_start().starts_with("# vtk DataFile") {
        return Err(IoError::parse(
            FORMAT,
            path,
            Location::Line(1),
            format!("expected `# vtk DataFile Version`, got {l1:?}"),
        ));
    }
    let mut meta = Meta {
        encoding: Some(Encoding::Ascii),
        ..Default::default()
    };
    let title = it
        .next()
        .map(|(_, l)| String::from_utf8_lossy(l).trim().to_string());
    if let Some(t) = title.filter(|t| !t.is_empty()) {
        meta.comments.push(t);
    }
    let mut toks = Vec::new();
    for (no, raw) in it {
        let s = line_str(FORMAT, path, no, raw)?;
        toks.extend(s.split_ascii_whitespace().map(|t| (no, t)));
    }
    let mut t = Tokens { toks, pos: 0, path };
    let enc = t.next("ASCII or BINARY")?;
    if enc.eq_ignore_ascii_case("BINARY") {
        return Err(IoError::Unsupported {
            format: FORMAT,
            path: path.to_path_buf(),
            what: "binary legacy VTK".into(),
        });
    }
    if !enc.eq_ignore_ascii_case("ASCII") {
        return Err(t.err(format!("expected ASCII or BINARY, got {enc:?}")));
    }
    if t.next("DATASET")? != "DATASET" {
        return Err(t.err("expected `DATASET POLYDATA`"));
    }
    let ds = t.next("a dataset type")?;
    if ds != "POLYDATA" {
        return Err(IoError::Unsupported {
            format: FORMAT,
            path: path.to_path_buf(),
            what: format!("DATASET {ds} (only POLYDATA)"),
        });
    }
    let mut points: Option<Vec<Point3<f64>>> = None;
    let mut faces: Vec<[u32; 3]> = Vec::new();
    let mut has_surface = false;
    let mut normals = None;
    let mut scalars = Vec::new();
    let mut cell_lists: Vec<(&str, Cells, usize)> = Vec::new();
    while let Some(kw) = t.peek() {
        let at_line = t.line();
        t.pos += 1;
        match kw {
            "POINTS" => {
                let n = t.usize("the point count")?;
                t.next("the point type")?;
                t.need(n.saturating_mul(3), "POINTS")?;
                let mut p = Vec::with_capacity(n);
                for _ in 0..n {
                    p.push(Point3::new(t.f64("x")?, t.f64("y")?, t.f64("z")?));
                }
                points = Some(p);
            }
            "VERTICES" | "LINES" | "POLYGONS" | "TRIANGLE_STRIPS" => {
                let cells = read_cells(&mut t, kw)?;
                cell_lists.push((kw, cells, at_line));
            }
            "METADATA" => break,
            "POINT_DATA" => {
                let n = t.usize("the POINT_DATA count")?;
                let np = points.as_ref().map_or(0, Vec::len);
                if n != np {
                    return Err(t.err(format!("POINT_DATA {n} but the file has {np} points")));
                }
                loop {
                    match t.peek() {
                        Some("NORMALS") => {
                            t.pos += 1;
                            t.next("a normals name")?;
                            t.next("a normals type")?;
                            t.need(n.saturating_mul(3), "NORMALS")?;
                            let mut v = Vec::with_capacity(n);
                            for _ in 0..n {
                                v.push(Vector3::new(t.f64("nx")?, t.f64("ny")?, t.f64("nz")?));
                            }
                            normals = Some(v);
                        }
                        Some("SCALARS") => {
                            t.pos += 1;
                            let name = t.next("a scalars name")?.to_string();
                            t.next("a scalars type")?;
                            let mut k = 1;
                            if let Some(c) = t.peek().and_then(|s| s.parse::<usize>().ok()) {
                                k = c;
                                t.pos += 1;
                            }
                            if t.peek() == Some("LOOKUP_TABLE") {
                                t.pos += 2;
                            }
                            t.need(n.saturating_mul(k), "SCALARS")?;
                            let v = (0..n * k)
                                .map(|_| t.f64("a scalar"))
                                .collect::<Result<Vec<_>, _>>()?;
                            if k == 1 {
                                scalars.push(ScalarField::new(name, v));
                            }
                        }
                        _ => break,
                    }
                }
                break;
            }
            _ => break, // CELL_DATA, FIELD, ...: attributes marr does not keep.
        }
    }
    let points =
        points.ok_or_else(|| IoError::parse(FORMAT, path, Location::File, "no POINTS section"))?;
    let np = points.len();
    for (kw, cells, line) in &cell_lists {
        if let Some(&bad) = cells.conn.iter().find(|&&i| i >= np) {
            return Err(IoError::parse(
                FORMAT,
                path,
                Location::Line(*line),
                format!("{kw}: point index {bad} out of range ({np} points)"),
            ));
        }
        let polys = cells.offsets.windows(2).map(|w| &cells.conn[w[0]..w[1]]);
        match *kw {
            "POLYGONS" => {
                has_surface = true;
                let mut corners = Vec::new();
                for c in polys.filter(|c| c.len() >= 3) {
                    corners.clear();
                    corners.extend(c.iter().map(|&i| i as u32));
                    crate::polygon::triangulate_polygon(&corners, &mut faces);
                }
            }
            "TRIANGLE_STRIPS" => {
                has_surface = true;
                for c in polys {
                    for j in 0..c.len().saturating_sub(2) {
                        let (a, b, d) = (c[j] as u32, c[j + 1] as u32, c[j + 2] as u32);
                        faces.push(if j % 2 == 0 { [a, b, d] } else { [b, a, d] });
                    }
                }
            }
            _ => {}
        }
    }
    if has_surface {
        let mesh = TriangleMesh {
            vertices: points,
            faces,
            vertex_normals: normals,
            vertex_scalars: scalars,
            ..Default::default()
        };
        return Ok(Document {
            geometry: Geometry::Mesh(mesh),
            meta,
        });
    }
    let cloud = PointCloud {
        points,
        normals,
        scalars,
        ..Default::default()
    };
    Ok(Document {
        geometry: Geometry::Cloud(cloud),
        meta,
    })
}

/// VTK is read-only in marr.
///
/// # Errors
/// Always [`IoError::CannotWrite`].
pub fn write(
    _doc: &Document,
    _opts: &WriteOptions,
    _out: &mut dyn Write,
    path: &Path,
) -> Result<(), IoError> {
    Err(IoError::CannotWrite {
        format: FORMAT,
        path: path.to_path_buf(),
        what: "anything (VTK is read-only in marr)".into(),
    })
}
