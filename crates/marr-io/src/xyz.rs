//! XYZ / PTS column text: `x y z [extra columns]`, one point per line.
//!
//! Columns may be separated by whitespace, commas or semicolons. Blank lines and lines
//! starting with `#` or `//` are skipped (the `#` ones are kept in [`crate::Meta::comments`]).
//! A line holding a single integer is a point-count line (the Leica `.pts` convention, one
//! per scan); it is skipped, and a count that disagrees with the points that follow is
//! tolerated, since the data, not the count, is what the file holds.
//!
//! What the columns mean is decided from the number of columns of the first data line and
//! from the values of every row:
//!
//! | columns | meaning |
//! |---|---|
//! | 3 | `x y z` |
//! | 4 | `x y z intensity` |
//! | 6 | `x y z nx ny nz` when every row's extra triple is a unit vector (or NaN / zero), else `x y z r g b` when every extra value is an integer in 0..=255, else `x y z r g b` with floats in 0..=1, else three scalars `field_3..field_5` |
//! | 7 | `x y z intensity r g b` (Leica PTS) |
//! | 9 | `x y z nx ny nz r g b` or `x y z r g b nx ny nz`, whichever triple is unit |
//! | other | `x y z` plus scalars `field_3`, `field_4`, ... |
//!
//! Every row must have the same number of columns. NaN and infinite coordinates are read as
//! they are.
//!
//! The writer emits `x y z [nx ny nz] [r g b]` separated by single spaces, each number in the
//! shortest form that parses back to the same `f64` (Rust's `{:?}` formatting), so
//! write -> read is exact.
//!
//! Written by hand: column text is simpler to parse directly than through a CSV crate,
//! because of the count lines and the column-meaning heuristics. This module also holds
//! the small text helpers the OBJ, OFF and STL readers share.

use crate::{Document, Geometry, IoError, Location, Meta, ReadOptions, WriteOptions};
use marr_geom::{Point3, PointCloud, Rgba, ScalarField, ScalarKind, Vector3};
use std::io::Write;
use std::path::Path;

const FORMAT: &str = "XYZ";

// ---------------------------------------------------------------------------------------------
// Shared text helpers (OBJ, OFF, STL ascii, VTK).
// ---------------------------------------------------------------------------------------------

/// Splits `bytes` into lines (`\n`, `\r\n` or lone `\r`), yielding `(1-based line, line)`.
pub(crate) fn lines(bytes: &[u8]) -> impl Iterator<Item = (usize, &[u8])> {
    let mut rest = bytes;
    let mut no = 0usize;
    std::iter::from_fn(move || {
        if rest.is_empty() {
            return None;
        }
        no += 1;
        let end = rest
            .iter()
            .position(|&b| b == b'\n' || b == b'\r')
            .unwrap_or(rest.len());
        let line = &rest[..end];
        let mut next = end;
        if rest.get(end) == Some(&b'\r') && rest.get(end + 1) == Some(&b'\n') {
            next += 2;
        } else if end < rest.len() {
            next += 1;
        }
        rest = &rest[next..];
        Some((no, line))
    })
}

/// A line as UTF-8 text, or a parse error naming the line.
pub(crate) fn line_str<'a>(
    format: &'static str,
    path: &Path,
    no: usize,
    line: &'a [u8],
) -> Result<&'a str, IoError> {
    std::str::from_utf8(line).map_err(|e| {
        IoError::parse(
            format,
            path,
            Location::Line(no),
            format!("not UTF-8 text: {e}"),
        )
    })
}

/// Parses one number, naming the line and the token on failure.
pub(crate) fn parse_f64(
    format: &'static str,
    path: &Path,
    no: usize,
    tok: &str,
    what: &str,
) -> Result<f64, IoError> {
    tok.parse::<f64>().map_err(|_| {
        IoError::parse(
            format,
            path,
            Location::Line(no),
            format!("expected a number for {what}, got {tok:?}"),
        )
    })
}

/// Parses a non-negative integer count, naming the line on failure.
pub(crate) fn parse_count(
    format: &'static str,
    path: &Path,
    no: usize,
    tok: &str,
    what: &str,
) -> Result<usize, IoError> {
    tok.parse::<usize>().map_err(|_| {
        IoError::parse(
            format,
            path,
            Location::Line(no),
            format!("expected a non-negative integer for {what}, got {tok:?}"),
        )
    })
}

/// Shortest text that parses back to the same `f64` (`{:?}`: `1.0`, `0.1`, `1e-300`, `NaN`).
pub(crate) fn fmt_f64(x: f64) -> String {
    format!("{x:?}")
}

/// An error for a file holding nothing.
pub(crate) fn empty_file(format: &'static str, path: &Path) -> IoError {
    IoError::parse(format, path, Location::File, "empty file: no data")
}

// ---------------------------------------------------------------------------------------------
// XYZ reader.
// ---------------------------------------------------------------------------------------------

fn split_cols(s: &str) -> impl Iterator<Item = &str> {
    s.split(|c: char| c.is_whitespace() || c == ',' || c == ';')
        .filter(|t| !t.is_empty())
}

/// What the columns after `x y z` hold.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Layout {
    Plain,
    Intensity,
    Normals,
    RgbInt,
    RgbUnit,
    /// x y z intensity r g b.
    Pts,
    /// normals at 3..6, rgb at 6..9.
    NormalsRgb,
    /// rgb at 3..6, normals at 6..9.
    RgbNormals,
    Scalars,
}

fn triple_is_normal(rows: &[f64], ncols: usize, at: usize) -> bool {
    let mut any_unit = false;
    for r in rows.chunks_exact(ncols) {
        let (a, b, c) = (r[at], r[at + 1], r[at + 2]);
        if a.is_nan() && b.is_nan() && c.is_nan() {
            continue;
        }
        if a == 0.0 && b == 0.0 && c == 0.0 {
            continue;
        }
        let n = (a * a + b * b + c * c).sqrt();
        if (n - 1.0).abs() > 1e-3 {
            return false;
        }
        any_unit = true;
    }
    any_unit
}

fn triple_is_rgb_int(rows: &[f64], ncols: usize, at: usize) -> bool {
    rows.chunks_exact(ncols).all(|r| {
        r[at..at + 3]
            .iter()
            .all(|&v| v.fract() == 0.0 && (0.0..=255.0).contains(&v))
    })
}

fn triple_is_rgb_unit(rows: &[f64], ncols: usize, at: usize) -> bool {
    rows.chunks_exact(ncols)
        .all(|r| r[at..at + 3].iter().all(|&v| (0.0..=1.0).contains(&v)))
}

fn choose_layout(rows: &[f64], ncols: usize) -> Layout {
    match ncols {
        3 => Layout::Plain,
        4 => Layout::Intensity,
        6 if triple_is_normal(rows, ncols, 3) => Layout::Normals,
        6 if triple_is_rgb_int(rows, ncols, 3) => Layout::RgbInt,
        6 if triple_is_rgb_unit(rows, ncols, 3) => Layout::RgbUnit,
        7 if triple_is_rgb_int(rows, ncols, 4) => Layout::Pts,
        9 if triple_is_normal(rows, ncols, 3)
            && (triple_is_rgb_int(rows, ncols, 6) || triple_is_rgb_unit(rows, ncols, 6)) =>
        {
            Layout::NormalsRgb
        }
        9 if triple_is_normal(rows, ncols, 6)
            && (triple_is_rgb_int(rows, ncols, 3) || triple_is_rgb_unit(rows, ncols, 3)) =>
        {
            Layout::RgbNormals
        }
        _ => Layout::Scalars,
    }
}

fn rgb_at(r: &[f64], at: usize, unit: bool) -> Rgba {
    let s = if unit { 255.0 } else { 1.0 };
    let c = |v: f64| (v * s).round().clamp(0.0, 255.0) as u8;
    [c(r[at]), c(r[at + 1]), c(r[at + 2]), 255]
}

/// Reads XYZ / PTS column text from memory into a [`Geometry::Cloud`].
///
/// # Errors
/// [`IoError::Parse`] with the line for a non-numeric token, a row with a different column
/// count, fewer than 3 columns, or a file without a point.
pub fn read(bytes: &[u8], path: &Path, _opts: &ReadOptions) -> Result<Document, IoError> {
    let mut meta = Meta {
        encoding: Some(crate::Encoding::Ascii),
        ..Default::default()
    };
    let mut ncols = 0usize;
    let mut rows: Vec<f64> = Vec::new();
    let mut tmp: Vec<f64> = Vec::with_capacity(16);
    // Rows of one whole number, read as .pts point counts: (first line, how many).
    let mut count_lines: Option<(usize, usize)> = None;
    for (no, raw) in lines(bytes) {
        let s = line_str(FORMAT, path, no, raw)?.trim();
        if s.is_empty() || s.starts_with("//") {
            continue;
        }
        if let Some(c) = s.strip_prefix('#') {
            meta.comments.push(c.trim().to_string());
            continue;
        }
        tmp.clear();
        for tok in split_cols(s) {
            tmp.push(parse_f64(FORMAT, path, no, tok, "a column")?);
        }
        if tmp.len() == 1 && tmp[0].fract() == 0.0 && tmp[0] >= 0.0 {
            let c = count_lines.get_or_insert((no, 0));
            c.1 += 1;
            continue; // a .pts point-count line
        }
        if ncols == 0 {
            if tmp.len() < 3 {
                return Err(IoError::parse(
                    FORMAT,
                    path,
                    Location::Line(no),
                    format!("expected at least 3 columns (x y z), got {}", tmp.len()),
                ));
            }
            ncols = tmp.len();
        } else if tmp.len() != ncols {
            return Err(IoError::parse(
                FORMAT,
                path,
                Location::Line(no),
                format!(
                    "expected {ncols} columns like the first point, got {}",
                    tmp.len()
                ),
            ));
        }
        rows.extend_from_slice(&tmp);
    }
    if ncols == 0 {
        if let Some((first, n)) = count_lines {
            return Err(IoError::parse(
                FORMAT,
                path,
                Location::Line(first),
                format!(
                    "the rows have 1 column ({n} row{} of one number from this line, read as \
                     .pts point counts) and no point: expected at least 3 columns (x y z)",
                    if n == 1 { "" } else { "s" }
                ),
            ));
        }
        return Err(empty_file(FORMAT, path));
    }
    let layout = choose_layout(&rows, ncols);
    let n = rows.len() / ncols;
    let mut cloud = PointCloud {
        points: rows
            .chunks_exact(ncols)
            .map(|r| Point3::new(r[0], r[1], r[2]))
            .collect(),
        ..Default::default()
    };
    let normals_at = |at: usize| -> Vec<Vector3<f64>> {
        rows.chunks_exact(ncols)
            .map(|r| Vector3::new(r[at], r[at + 1], r[at + 2]))
            .collect()
    };
    let colors_at = |at: usize, unit: bool| -> Vec<Rgba> {
        rows.chunks_exact(ncols)
            .map(|r| rgb_at(r, at, unit))
            .collect()
    };
    let column = |k: usize| -> Vec<f64> { rows.chunks_exact(ncols).map(|r| r[k]).collect() };
    let intensity = |k: usize| -> ScalarField {
        let v = column(k);
        let kind = if v.iter().all(|x| x.fract() == 0.0) {
            ScalarKind::I32
        } else {
            ScalarKind::F32
        };
        ScalarField {
            name: "intensity".into(),
            kind,
            values: v,
        }
    };
    match layout {
        Layout::Plain => {}
        Layout::Intensity => cloud.scalars.push(intensity(3)),
        Layout::Normals => cloud.normals = Some(normals_at(3)),
        Layout::RgbInt => cloud.colors = Some(colors_at(3, false)),
        Layout::RgbUnit => cloud.colors = Some(colors_at(3, true)),
        Layout::Pts => {
            cloud.scalars.push(intensity(3));
            cloud.colors = Some(colors_at(4, false));
        }
        Layout::NormalsRgb | Layout::RgbNormals => {
            let (na, ca) = if layout == Layout::NormalsRgb {
                (3, 6)
            } else {
                (6, 3)
            };
            cloud.normals = Some(normals_at(na));
            let int = triple_is_rgb_int(&rows, ncols, ca);
            cloud.colors = Some(colors_at(ca, !int));
        }
        Layout::Scalars => {
            for k in 3..ncols {
                cloud
                    .scalars
                    .push(ScalarField::new(format!("field_{k}"), column(k)));
            }
        }
    }
    debug_assert_eq!(cloud.points.len(), n);
    Ok(Document {
        geometry: Geometry::Cloud(cloud),
        meta,
    })
}

// ---------------------------------------------------------------------------------------------
// XYZ writer.
// ---------------------------------------------------------------------------------------------

/// Writes a document as `x y z [nx ny nz] [r g b]` lines (a range image: its valid pixels;
/// a mesh: its vertices), numbers in shortest round-trip form.
///
/// # Errors
/// [`IoError::Io`] when the output fails.
pub fn write(
    doc: &Document,
    _opts: &WriteOptions,
    out: &mut dyn Write,
    path: &Path,
) -> Result<(), IoError> {
    let cloud = doc.geometry.to_cloud();
    let mut s = String::with_capacity(cloud.len() * 64);
    for (i, p) in cloud.points.iter().enumerate() {
        s.push_str(&fmt_f64(p.x));
        s.push(' ');
        s.push_str(&fmt_f64(p.y));
        s.push(' ');
        s.push_str(&fmt_f64(p.z));
        if let Some(n) = cloud.normals.as_ref().and_then(|n| n.get(i)) {
            for v in [n.x, n.y, n.z] {
                s.push(' ');
                s.push_str(&fmt_f64(v));
            }
        }
        if let Some(c) = cloud.colors.as_ref().and_then(|c| c.get(i)) {
            use std::fmt::Write as _;
            let _ = write!(s, " {} {} {}", c[0], c[1], c[2]);
        }
        s.push('\n');
        if s.len() > 1 << 20 {
            out.write_all(s.as_bytes())
                .map_err(crate::format::write_err(path))?;
            s.clear();
        }
    }
    out.write_all(s.as_bytes())
        .map_err(crate::format::write_err(path))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_handle_all_endings() {
        let v: Vec<_> = lines(b"a\r\nb\rc\nd")
            .map(|(n, l)| (n, l.to_vec()))
            .collect();
        assert_eq!(
            v,
            vec![
                (1, b"a".to_vec()),
                (2, b"b".to_vec()),
                (3, b"c".to_vec()),
                (4, b"d".to_vec())
            ]
        );
    }
}
