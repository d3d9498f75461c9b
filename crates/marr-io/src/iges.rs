//! IGES 5.3 export (and re-import) of trimmed NURBS surfaces.
//!
//! **Writer** ([`write_iges`], [`to_iges_string`]): the five fixed-format sections — Start
//! (`S`), Global (`G`), Directory Entry (`D`, two 80-column lines per entity), Parameter
//! Data (`P`, data in columns 1-64, the back pointer to the entity's DE in 66-72) and
//! Terminate (`T`) — every line exactly 80 columns with its section letter in column 73 and
//! its sequence number right-justified in 74-80. Entities:
//! * 128 rational B-spline surface (every face; polynomial flag set when all weights are 1),
//! * 126 rational B-spline curve, for trimming loops in parameter space (`z = 0`, planar
//!   flag and normal `+z`, entity use "2-D parametric") and their model-space images,
//! * 142 curve on a parametric surface (the loop in `(u, v)` and its image on the surface;
//!   the parameter-space curve is preferred),
//! * 144 trimmed parametric surface (outer boundary plus holes) for faces with a
//!   [`IgesTrim`]; untrimmed faces are a bare 128.
//!
//! **Units: metres.** The Global section says unit flag 6 (`M`), model-space scale 1.0, and
//! coordinates are written in metres as marr holds them (no scaling, no rounding). Reals
//! are written in their shortest round-trip decimal form, so [`read_iges`] reproduces every
//! knot, weight and control point bit for bit.
//!
//! **Reader** ([`read_iges`]): parses the Global section (delimiters, units, scale), the
//! DE/PD pairs, and rebuilds 128 surfaces, 126 curves and 142/144 trims; other entities are
//! skipped. Lengths are converted to metres from the unit flag and model scale. Malformed
//! input gives [`IoError::Parse`] with the line; counts read from the file are checked
//! against the tokens present before anything is allocated from them.
//!
//! # Written by hand
//! No maintained Rust crate writes or reads IGES; the format is fixed-column text.

use crate::error::{IoError, Location};
use marr_geom::nurbs::{NurbsCurve, NurbsSurface, ParametricSurface};
use nalgebra::Point3;
use std::io::Write;
use std::path::Path;

const FORMAT: &str = "IGES";

/// Trimming loops of a face, as curves in the surface's parameter space (`x = u`, `y = v`,
/// `z = 0`).
#[derive(Debug, Clone, PartialEq)]
pub struct IgesTrim {
    /// The outer boundary (closed curve).
    pub outer: NurbsCurve,
    /// Inner boundaries (holes).
    pub holes: Vec<NurbsCurve>,
}

impl IgesTrim {
    /// The trim of closed `(u, v)` polylines in the surface's parameter space: `outer` and
    /// each of `holes` becomes a closed degree-1 curve in `z = 0` (repeated consecutive
    /// vertices dropped, the first vertex repeated at the end once), as entity 126 of the
    /// 142 curve on the surface that [`write_iges`] writes.
    ///
    /// # Errors
    /// [`IoError::Geometry`] (naming `path`, the file being written) for a loop of fewer
    /// than two distinct vertices or a non-finite vertex.
    pub fn from_parameter_loops(
        outer: &[[f64; 2]],
        holes: &[Vec<[f64; 2]>],
        path: &Path,
    ) -> Result<Self, IoError> {
        Ok(Self {
            outer: parameter_loop_curve(outer, path)?,
            holes: holes
                .iter()
                .map(|h| parameter_loop_curve(h, path))
                .collect::<Result<_, _>>()?,
        })
    }
}

/// A closed `(u, v)` polyline as a degree-1 curve in `z = 0` ([`IgesTrim::from_parameter_loops`]).
fn parameter_loop_curve(lp: &[[f64; 2]], path: &Path) -> Result<NurbsCurve, IoError> {
    let mut pts: Vec<Point3<f64>> = lp.iter().map(|q| Point3::new(q[0], q[1], 0.0)).collect();
    pts.dedup_by(|a, b| (*a - *b).norm() <= 0.0);
    if let Some(&first) = pts.first() {
        if pts.last().is_some_and(|l| (*l - first).norm() <= 0.0) {
            pts.pop();
        }
        pts.push(first);
    }
    NurbsCurve::polyline(&pts).map_err(|e| IoError::Geometry {
        path: path.to_path_buf(),
        source: e,
    })
}

/// One face: a NURBS surface, optionally trimmed.
#[derive(Debug, Clone, PartialEq)]
pub struct IgesFace {
    /// The surface (metres).
    pub surface: NurbsSurface,
    /// Trimming loops in parameter space; `None` = the whole parameter rectangle.
    pub trim: Option<IgesTrim>,
}

/// Header text of [`write_iges`].
#[derive(Debug, Clone, PartialEq)]
pub struct IgesWriteOptions {
    /// Start-section text (free form, one or more lines).
    pub description: String,
    /// File name recorded in the Global section.
    pub file_name: String,
    /// Author recorded in the Global section.
    pub author: String,
    /// Organisation recorded in the Global section.
    pub organisation: String,
    /// Generation time `YYYYMMDD.HHNNSS` (fixed by default so output is reproducible).
    pub timestamp: String,
    /// Samples per parameter-space segment of the model-space image of each trimming loop
    /// (entity 142's `C` curve, a 3-D polyline on the surface).
    pub model_curve_samples: usize,
}

impl Default for IgesWriteOptions {
    fn default() -> Self {
        Self {
            description: "marr NURBS surface fit".into(),
            file_name: "marr.igs".into(),
            author: "marr".into(),
            organisation: "marr".into(),
            timestamp: "20250101.000000".into(),
            model_curve_samples: 4,
        }
    }
}

/// What [`read_iges`] returns.
#[derive(Debug, Clone, PartialEq)]
pub struct IgesModel {
    /// Faces: every 144 trimmed surface, and every 128 surface no 144 refers to.
    pub faces: Vec<IgesFace>,
    /// Unit flag of the Global section (6 = metres).
    pub unit_flag: i64,
    /// Metres per file unit (from the unit flag and model-space scale) applied to lengths.
    pub metres_per_unit: f64,
    /// Entity counts by type number, ascending.
    pub entity_counts: Vec<(i64, usize)>,
}

// ---------------------------------------------------------------- writing

/// A real in shortest round-trip form with a decimal point and an `E` exponent.
fn real(x: f64) -> String {
    let s = format!("{x:?}");
    match s.split_once('e') {
        Some((m, e)) => {
            let m = if m.contains('.') {
                m.to_string()
            } else {
                format!("{m}.0")
            };
            format!("{m}E{e}")
        }
        None => s,
    }
}

fn hollerith(s: &str) -> String {
    let clean: String = s
        .chars()
        .filter(|c| c.is_ascii() && !c.is_ascii_control())
        .collect();
    format!("{}H{}", clean.len(), clean)
}

struct Entity {
    kind: i64,
    form: i64,
    status: &'static str,
    params: Vec<String>,
}

struct Writer {
    entities: Vec<Entity>,
}

impl Writer {
    /// Adds an entity; returns its DE pointer (odd sequence number of its first DE line).
    fn push(&mut self, kind: i64, form: i64, status: &'static str, params: Vec<String>) -> usize {
        self.entities.push(Entity {
            kind,
            form,
            status,
            params,
        });
        2 * self.entities.len() - 1
    }

    fn surface(&mut self, s: &NurbsSurface, status: &'static str) -> usize {
        let (nu, nv) = (s.count_u(), s.count_v());
        let poly = s.weights().iter().all(|&w| w == 1.0);
        let mut p = vec![
            "128".to_string(),
            (nu - 1).to_string(),
            (nv - 1).to_string(),
            s.degree_u().to_string(),
            s.degree_v().to_string(),
            "0".into(),
            "0".into(),
            if poly { "1" } else { "0" }.into(),
            "0".into(),
            "0".into(),
        ];
        p.extend(s.knots_u().iter().map(|&k| real(k)));
        p.extend(s.knots_v().iter().map(|&k| real(k)));
        // IGES order: the first (u) index varies fastest.
        for j in 0..nv {
            for i in 0..nu {
                p.push(real(s.weights()[i * nv + j]));
            }
        }
        for j in 0..nv {
            for i in 0..nu {
                let c = s.control()[i * nv + j];
                p.extend([real(c.x), real(c.y), real(c.z)]);
            }
        }
        let (du, dv) = s.domain();
        p.extend([real(du[0]), real(du[1]), real(dv[0]), real(dv[1])]);
        self.push(128, 0, status, p)
    }

    fn curve(&mut self, c: &NurbsCurve, planar_z: bool, status: &'static str) -> usize {
        let n = c.control().len();
        let poly = c.weights().iter().all(|&w| w == 1.0);
        let closed = c.is_closed(0.0);
        let mut p = vec![
            "126".to_string(),
            (n - 1).to_string(),
            c.degree().to_string(),
            if planar_z { "1" } else { "0" }.into(),
            if closed { "1" } else { "0" }.into(),
            if poly { "1" } else { "0" }.into(),
            "0".into(),
        ];
        p.extend(c.knots().iter().map(|&k| real(k)));
        p.extend(c.weights().iter().map(|&w| real(w)));
        for q in c.control() {
            p.extend([real(q.x), real(q.y), real(q.z)]);
        }
        let d = c.domain();
        p.extend([real(d[0]), real(d[1])]);
        if planar_z {
            p.extend(["0.0".into(), "0.0".into(), "1.0".into()]);
        } else {
            p.extend(["0.0".into(), "0.0".into(), "0.0".into()]);
        }
        self.push(126, 0, status, p)
    }

    /// Entity 142 for a parameter-space loop on surface `sptr`.
    fn curve_on_surface(
        &mut self,
        s: &NurbsSurface,
        sptr: usize,
        loop_uv: &NurbsCurve,
        samples: usize,
        path: &Path,
    ) -> Result<usize, IoError> {
        let bptr = self.curve(loop_uv, true, "00010500");
        // Model-space image: the surface along the loop, sampled per knot span.
        let ks = loop_uv.knots();
        let mut pts: Vec<Point3<f64>> = Vec::new();
        let spans: Vec<(f64, f64)> = ks
            .windows(2)
            .filter(|w| w[1] > w[0])
            .map(|w| (w[0], w[1]))
            .collect();
        for (a, b) in &spans {
            for k in 0..samples.max(1) {
                let t = a + (b - a) * k as f64 / samples.max(1) as f64;
                let q = loop_uv.eval(t);
                pts.push(s.eval(q.x, q.y));
            }
        }
        let end = loop_uv.eval(loop_uv.domain()[1]);
        pts.push(s.eval(end.x, end.y));
        pts.dedup_by(|a, b| (*a - *b).norm() <= 0.0);
        let model = NurbsCurve::polyline(&pts).map_err(|e| IoError::Geometry {
            path: path.to_path_buf(),
            source: e,
        })?;
        let cptr = self.curve(&model, false, "00010000");
        Ok(self.push(
            142,
            0,
            "00010000",
            vec![
                "142".into(),
                "0".into(),
                sptr.to_string(),
                bptr.to_string(),
                cptr.to_string(),
                "1".into(),
            ],
        ))
    }
}

fn section_line(data: &str, letter: char, seq: usize) -> String {
    format!("{data:<72}{letter}{seq:>7}\n")
}

/// Packs tokens into lines of at most `width` characters, never splitting a token.
fn pack(tokens: &[String], last: char, width: usize) -> Vec<String> {
    let mut lines = Vec::new();
    let mut cur = String::new();
    for (i, t) in tokens.iter().enumerate() {
        let d = if i + 1 == tokens.len() { last } else { ',' };
        let piece = format!("{t}{d}");
        if !cur.is_empty() && cur.len() + piece.len() > width {
            lines.push(std::mem::take(&mut cur));
        }
        cur.push_str(&piece);
    }
    if !cur.is_empty() {
        lines.push(cur);
    }
    lines
}

/// The IGES text of `faces` (see the module documentation).
///
/// # Errors
/// [`IoError::CannotWrite`] for no faces or a token longer than a Parameter Data line (a
/// Hollerith string over 64 characters), [`IoError::Geometry`] if a loop's model-space image
/// is degenerate.
pub fn to_iges_string(
    faces: &[IgesFace],
    opts: &IgesWriteOptions,
    path: &Path,
) -> Result<String, IoError> {
    if faces.is_empty() {
        return Err(IoError::CannotWrite {
            format: FORMAT,
            path: path.to_path_buf(),
            what: "an empty list of faces".into(),
        });
    }
    let mut w = Writer {
        entities: Vec::new(),
    };
    let mut max_coord: f64 = 0.0;
    for f in faces {
        for c in f.surface.control() {
            max_coord = max_coord.max(c.x.abs()).max(c.y.abs()).max(c.z.abs());
        }
        match &f.trim {
            None => {
                w.surface(&f.surface, "00000000");
            }
            Some(t) => {
                let sptr = w.surface(&f.surface, "00010000");
                let samples = opts.model_curve_samples;
                let outer = w.curve_on_surface(&f.surface, sptr, &t.outer, samples, path)?;
                let mut holes = Vec::with_capacity(t.holes.len());
                for h in &t.holes {
                    holes.push(w.curve_on_surface(&f.surface, sptr, h, samples, path)?);
                }
                let mut p = vec![
                    "144".to_string(),
                    sptr.to_string(),
                    "1".into(),
                    holes.len().to_string(),
                    outer.to_string(),
                ];
                p.extend(holes.iter().map(|h| h.to_string()));
                w.push(144, 0, "00000000", p);
            }
        }
    }
    // Start section.
    let mut out = String::new();
    let mut s_count = 0;
    for chunk in opts.description.lines().flat_map(|l| {
        let b: Vec<char> = l
            .chars()
            .filter(|c| c.is_ascii() && !c.is_ascii_control())
            .collect();
        if b.is_empty() {
            vec![String::new()]
        } else {
            b.chunks(72).map(|c| c.iter().collect::<String>()).collect()
        }
    }) {
        s_count += 1;
        out.push_str(&section_line(&chunk, 'S', s_count));
    }
    if s_count == 0 {
        s_count = 1;
        out.push_str(&section_line("", 'S', 1));
    }
    // Global section.
    let global = vec![
        "1H,".to_string(),
        "1H;".to_string(),
        hollerith("marr"),
        hollerith(&opts.file_name),
        hollerith("marr"),
        hollerith(env!("CARGO_PKG_VERSION")),
        "32".into(),
        "38".into(),
        "6".into(),
        "308".into(),
        "15".into(),
        hollerith("marr"),
        "1.0".into(),
        "6".into(),
        hollerith("M"),
        "1".into(),
        "1.0".into(),
        hollerith(&opts.timestamp),
        "1.0E-9".into(),
        real(max_coord.max(1e-9)),
        hollerith(&opts.author),
        hollerith(&opts.organisation),
        "11".into(),
        "0".into(),
        hollerith(&opts.timestamp),
    ];
    if let Some(t) = global.iter().find(|t| t.len() + 1 > 72) {
        return Err(IoError::CannotWrite {
            format: FORMAT,
            path: path.to_path_buf(),
            what: format!("Global parameter longer than a line: {t}"),
        });
    }
    let g_lines = pack(&global, ';', 72);
    for (i, l) in g_lines.iter().enumerate() {
        out.push_str(&section_line(l, 'G', i + 1));
    }
    // Parameter data first (to know the pointers and line counts), then the DE.
    let mut pd = String::new();
    let mut p_seq = 0;
    let mut de = String::new();
    for (k, e) in w.entities.iter().enumerate() {
        let de_ptr = 2 * k + 1;
        if let Some(t) = e.params.iter().find(|t| t.len() + 1 > 64) {
            return Err(IoError::CannotWrite {
                format: FORMAT,
                path: path.to_path_buf(),
                what: format!("parameter longer than a PD line: {t}"),
            });
        }
        let lines = pack(&e.params, ';', 64);
        let first = p_seq + 1;
        for l in &lines {
            p_seq += 1;
            pd.push_str(&format!("{l:<64} {de_ptr:>7}P{p_seq:>7}\n"));
        }
        let f = |x: &dyn std::fmt::Display| format!("{x:>8}");
        let l1 = [
            f(&e.kind),
            f(&first),
            f(&0),
            f(&0),
            f(&0),
            f(&0),
            f(&0),
            f(&0),
            f(&e.status),
        ]
        .concat();
        let l2 = [
            f(&e.kind),
            f(&0),
            f(&0),
            f(&lines.len()),
            f(&e.form),
            f(&""),
            f(&""),
            f(&""),
            f(&0),
        ]
        .concat();
        de.push_str(&section_line(&l1, 'D', de_ptr));
        de.push_str(&section_line(&l2, 'D', de_ptr + 1));
    }
    out.push_str(&de);
    out.push_str(&pd);
    let term = format!(
        "S{s_count:>7}G{:>7}D{:>7}P{p_seq:>7}",
        g_lines.len(),
        2 * w.entities.len()
    );
    out.push_str(&section_line(&term, 'T', 1));
    Ok(out)
}

/// Writes `faces` as IGES 5.3 to `out` (see [`to_iges_string`]).
///
/// # Errors
/// As [`to_iges_string`], plus [`IoError::Io`] when writing fails.
pub fn write_iges(
    faces: &[IgesFace],
    opts: &IgesWriteOptions,
    out: &mut dyn Write,
    path: &Path,
) -> Result<(), IoError> {
    let s = to_iges_string(faces, opts, path)?;
    out.write_all(s.as_bytes()).map_err(|e| IoError::Io {
        path: path.to_path_buf(),
        source: e,
    })
}

// ---------------------------------------------------------------- reading

#[derive(Debug, Clone)]
enum Token {
    Num(String),
    Str(String),
    Empty,
}

/// Splits free-format parameter text into tokens up to the record delimiter.
fn tokenize(s: &str, pd: char, rd: char) -> Result<Vec<Token>, String> {
    let b: Vec<char> = s.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    let mut cur = String::new();
    loop {
        let Some(&c) = b.get(i) else {
            if !cur.trim().is_empty() {
                out.push(Token::Num(cur.trim().to_string()));
            }
            return Ok(out);
        };
        if c == pd || c == rd {
            let t = cur.trim();
            out.push(if t.is_empty() {
                Token::Empty
            } else {
                Token::Num(t.to_string())
            });
            cur.clear();
            i += 1;
            if c == rd {
                return Ok(out);
            }
            continue;
        }
        if c == 'H' && !cur.trim().is_empty() && cur.trim().chars().all(|d| d.is_ascii_digit()) {
            let n: usize = cur
                .trim()
                .parse()
                .map_err(|_| format!("bad Hollerith count {cur}"))?;
            if i + 1 + n > b.len() {
                return Err(format!(
                    "Hollerith string of {n} characters runs past the data"
                ));
            }
            out.push(Token::Str(b[i + 1..i + 1 + n].iter().collect()));
            cur.clear();
            i += 1 + n;
            // Skip to the next delimiter.
            while let Some(&d) = b.get(i) {
                if d == pd || d == rd {
                    break;
                }
                i += 1;
            }
            if let Some(&d) = b.get(i) {
                i += 1;
                if d == rd {
                    return Ok(out);
                }
            }
            continue;
        }
        cur.push(c);
        i += 1;
    }
}

fn parse_real(t: &Token) -> Result<f64, String> {
    match t {
        Token::Num(s) => {
            let mut s = s.replace(['D', 'd'], "E");
            if let Some(p) = s.find(".E") {
                s.insert(p + 1, '0');
            }
            if s.ends_with('.') {
                s.push('0');
            }
            s.parse::<f64>().map_err(|_| format!("not a real: {s}"))
        }
        _ => Err("expected a real".into()),
    }
}

fn parse_int(t: &Token) -> Result<i64, String> {
    match t {
        Token::Num(s) => s.parse::<i64>().map_err(|_| format!("not an integer: {s}")),
        Token::Empty => Ok(0),
        Token::Str(_) => Err("expected an integer".into()),
    }
}

struct De {
    kind: i64,
    pd_first: usize,
    pd_lines: usize,
    line: usize,
}

struct Cursor<'a> {
    t: &'a [Token],
    i: usize,
}

impl Cursor<'_> {
    fn int(&mut self) -> Result<i64, String> {
        let t = self.t.get(self.i).ok_or("too few parameters")?;
        self.i += 1;
        parse_int(t)
    }
    fn count(&mut self, what: &str) -> Result<usize, String> {
        let v = self.int()?;
        usize::try_from(v).map_err(|_| format!("{what} is negative: {v}"))
    }
    fn real(&mut self) -> Result<f64, String> {
        let t = self.t.get(self.i).ok_or("too few parameters")?;
        self.i += 1;
        parse_real(t)
    }
    fn need(&self, n: usize) -> Result<(), String> {
        if self.t.len().saturating_sub(self.i) < n {
            Err(format!(
                "needs {n} more parameters, {} present",
                self.t.len().saturating_sub(self.i)
            ))
        } else {
            Ok(())
        }
    }
    fn reals(&mut self, n: usize) -> Result<Vec<f64>, String> {
        self.need(n)?;
        (0..n).map(|_| self.real()).collect()
    }
}

fn metres_per(flag: i64, name: &str) -> Option<f64> {
    Some(match flag {
        1 => 0.0254,
        2 => 0.001,
        4 => 0.3048,
        5 => 1609.344,
        6 => 1.0,
        7 => 1000.0,
        8 => 0.0000254,
        9 => 1e-6,
        10 => 0.01,
        11 => 0.0000000254,
        3 => match name.trim().to_ascii_uppercase().as_str() {
            "IN" | "INCH" => 0.0254,
            "MM" => 0.001,
            "FT" => 0.3048,
            "M" => 1.0,
            "CM" => 0.01,
            _ => return None,
        },
        _ => return None,
    })
}

fn read_surface(c: &mut Cursor, scale: f64) -> Result<NurbsSurface, String> {
    let k1 = c.count("K1")?;
    let k2 = c.count("K2")?;
    let m1 = c.count("M1")?;
    let m2 = c.count("M2")?;
    for _ in 0..5 {
        c.int()?;
    }
    let (nu, nv) = (k1 + 1, k2 + 1);
    let nk_u = nu + m1 + 1;
    let nk_v = nv + m2 + 1;
    let nc = nu.checked_mul(nv).ok_or("control count overflows")?;
    c.need(nk_u + nk_v + nc.checked_mul(4).ok_or("control count overflows")?)?;
    let ku = c.reals(nk_u)?;
    let kv = c.reals(nk_v)?;
    let w_file = c.reals(nc)?;
    let p_file = c.reals(3 * nc)?;
    let mut control = vec![Point3::origin(); nc];
    let mut weights = vec![1.0; nc];
    for j in 0..nv {
        for i in 0..nu {
            let f = j * nu + i;
            weights[i * nv + j] = w_file[f];
            control[i * nv + j] =
                Point3::new(p_file[3 * f], p_file[3 * f + 1], p_file[3 * f + 2]) * scale;
        }
    }
    NurbsSurface::try_new(m1, m2, ku, kv, control, weights).map_err(|e| e.to_string())
}

fn read_curve(c: &mut Cursor, scale: f64) -> Result<NurbsCurve, String> {
    let k = c.count("K")?;
    let m = c.count("M")?;
    for _ in 0..4 {
        c.int()?;
    }
    let n = k + 1;
    c.need((n + m + 1) + 4 * n)?;
    let knots = c.reals(n + m + 1)?;
    let weights = c.reals(n)?;
    let p = c.reals(3 * n)?;
    let control = (0..n)
        .map(|i| Point3::new(p[3 * i], p[3 * i + 1], p[3 * i + 2]) * scale)
        .collect();
    NurbsCurve::try_new(m, knots, control, weights).map_err(|e| e.to_string())
}

/// Reads an IGES file written by [`write_iges`] (or any file using entities 128, 126, 142
/// and 144 the same way).
///
/// # Errors
/// [`IoError::Parse`] (with the 1-based line) for lines without a section letter in column
/// 73, malformed Global or DE fields, parameter data that is short or malformed, or
/// pointers to missing entities; [`IoError::Unsupported`] for an unknown unit flag.
pub fn read_iges(bytes: &[u8], path: &Path) -> Result<IgesModel, IoError> {
    let text = String::from_utf8_lossy(bytes);
    let perr = |line: usize, m: String| IoError::parse(FORMAT, path, Location::Line(line), m);
    let mut g = String::new();
    let mut g_line = 0;
    let mut d_lines: Vec<(usize, String)> = Vec::new();
    let mut p_lines: Vec<(usize, String)> = Vec::new();
    for (n, raw) in text.lines().enumerate() {
        let line = raw.trim_end_matches(['\r', '\n']);
        if line.trim().is_empty() {
            continue;
        }
        let chars: Vec<char> = line.chars().collect();
        let Some(&letter) = chars.get(72) else {
            return Err(perr(
                n + 1,
                format!("line has {} columns, need 80", chars.len()),
            ));
        };
        let data: String = chars[..72].iter().collect();
        match letter {
            'S' | 'T' => {}
            'G' => {
                if g_line == 0 {
                    g_line = n + 1;
                }
                g.push_str(&data);
            }
            'D' => d_lines.push((n + 1, data)),
            'P' => p_lines.push((n + 1, data)),
            'C' => {
                return Err(IoError::Unsupported {
                    format: FORMAT,
                    path: path.to_path_buf(),
                    what: "compressed IGES".into(),
                })
            }
            other => return Err(perr(n + 1, format!("unknown section letter {other:?}"))),
        }
    }
    // Global: delimiters may be redefined by the first two parameters.
    let (mut pd, mut rd) = (',', ';');
    let gc: Vec<char> = g.chars().collect();
    if gc.len() >= 3 && gc[0] == '1' && gc[1] == 'H' {
        pd = gc[2];
        let rest: String = gc[4..].iter().collect();
        if rest.starts_with("1H") {
            rd = rest.chars().nth(2).unwrap_or(';');
        }
    }
    let gt = tokenize(&g, pd, rd).map_err(|m| perr(g_line.max(1), format!("Global: {m}")))?;
    let gint = |i: usize, d: i64| gt.get(i).and_then(|t| parse_int(t).ok()).unwrap_or(d);
    let greal = |i: usize, d: f64| gt.get(i).and_then(|t| parse_real(t).ok()).unwrap_or(d);
    let unit_flag = gint(13, 1);
    let unit_name = match gt.get(14) {
        Some(Token::Str(s)) => s.clone(),
        _ => String::new(),
    };
    let model_scale = greal(12, 1.0);
    let per = metres_per(unit_flag, &unit_name).ok_or_else(|| IoError::Unsupported {
        format: FORMAT,
        path: path.to_path_buf(),
        what: format!("unit flag {unit_flag} ({unit_name})"),
    })?;
    if !(model_scale.is_finite() && model_scale > 0.0) {
        return Err(perr(
            g_line.max(1),
            format!("model-space scale {model_scale}"),
        ));
    }
    let scale = per / model_scale;
    // Directory entries.
    if !d_lines.len().is_multiple_of(2) {
        return Err(perr(
            d_lines.last().map_or(1, |l| l.0),
            "odd number of Directory Entry lines".into(),
        ));
    }
    let field = |s: &str, k: usize| -> String {
        s.chars()
            .skip(8 * k)
            .take(8)
            .collect::<String>()
            .trim()
            .to_string()
    };
    let mut des = Vec::with_capacity(d_lines.len() / 2);
    for pair in d_lines.chunks(2) {
        let (l1, a) = (&pair[0].0, &pair[0].1);
        let b = &pair[1].1;
        let int = |s: String, what: &str| -> Result<i64, IoError> {
            if s.is_empty() {
                return Ok(0);
            }
            s.parse::<i64>()
                .map_err(|_| perr(*l1, format!("DE {what} {s:?} is not an integer")))
        };
        let kind = int(field(a, 0), "entity type")?;
        let pd_first = usize::try_from(int(field(a, 1), "parameter pointer")?)
            .map_err(|_| perr(*l1, "negative parameter pointer".into()))?;
        let pd_lines = usize::try_from(int(field(b, 3), "parameter line count")?)
            .map_err(|_| perr(*l1, "negative parameter line count".into()))?;
        des.push(De {
            kind,
            pd_first,
            pd_lines,
            line: *l1,
        });
    }
    // Parameter data by DE.
    let params: Vec<Vec<Token>> = des
        .iter()
        .map(|d| {
            if d.pd_first == 0 || d.pd_first + d.pd_lines - 1 > p_lines.len() || d.pd_lines == 0 {
                return Err(perr(
                    d.line,
                    format!("parameter lines {}+{} out of range", d.pd_first, d.pd_lines),
                ));
            }
            let text: String = p_lines[d.pd_first - 1..d.pd_first - 1 + d.pd_lines]
                .iter()
                .map(|(_, s)| s.chars().take(64).collect::<String>())
                .collect();
            tokenize(&text, pd, rd).map_err(|m| perr(p_lines[d.pd_first - 1].0, m))
        })
        .collect::<Result<_, _>>()?;
    let entity = |ptr: i64, line: usize| -> Result<usize, IoError> {
        if ptr <= 0 || (ptr as u64).is_multiple_of(2) || (ptr as usize - 1) / 2 >= des.len() {
            return Err(perr(line, format!("pointer {ptr} names no entity")));
        }
        Ok((ptr as usize - 1) / 2)
    };
    let with = |k: usize, f: &dyn Fn(&mut Cursor) -> Result<(), String>| -> Result<(), IoError> {
        let mut c = Cursor {
            t: &params[k],
            i: 1,
        };
        let line = p_lines
            .get(des[k].pd_first - 1)
            .map_or(des[k].line, |l| l.0);
        f(&mut c).map_err(|m| perr(line, format!("entity {}: {m}", des[k].kind)))
    };
    let surface_at = |k: usize| -> Result<NurbsSurface, IoError> {
        if des[k].kind != 128 {
            return Err(perr(
                des[k].line,
                format!("expected a 128 surface, found {}", des[k].kind),
            ));
        }
        let out = std::cell::RefCell::new(None);
        with(k, &|c| {
            *out.borrow_mut() = Some(read_surface(c, scale)?);
            Ok(())
        })?;
        out.into_inner()
            .ok_or_else(|| perr(des[k].line, "surface missing".into()))
    };
    let curve_at = |k: usize, s: f64| -> Result<NurbsCurve, IoError> {
        if des[k].kind != 126 {
            return Err(perr(
                des[k].line,
                format!("expected a 126 curve, found {}", des[k].kind),
            ));
        }
        let out = std::cell::RefCell::new(None);
        with(k, &|c| {
            *out.borrow_mut() = Some(read_curve(c, s)?);
            Ok(())
        })?;
        out.into_inner()
            .ok_or_else(|| perr(des[k].line, "curve missing".into()))
    };
    // 142 -> its parameter-space curve (unscaled: parameters are not lengths).
    let loop_at = |ptr: i64, line: usize| -> Result<NurbsCurve, IoError> {
        let k = entity(ptr, line)?;
        if des[k].kind != 142 {
            return Err(perr(
                des[k].line,
                format!("expected a 142 curve on surface, found {}", des[k].kind),
            ));
        }
        let t = &params[k];
        let bptr = t
            .get(3)
            .map(parse_int)
            .transpose()
            .map_err(|m| perr(des[k].line, m))?
            .unwrap_or(0);
        curve_at(entity(bptr, des[k].line)?, 1.0)
    };
    let mut faces = Vec::new();
    let mut used = vec![false; des.len()];
    for (k, d) in des.iter().enumerate() {
        if d.kind != 144 {
            continue;
        }
        let t = &params[k];
        let get = |i: usize| -> Result<i64, IoError> {
            t.get(i)
                .ok_or_else(|| perr(d.line, "144 has too few parameters".into()))
                .and_then(|x| parse_int(x).map_err(|m| perr(d.line, m)))
        };
        let sk = entity(get(1)?, d.line)?;
        used[sk] = true;
        let surface = surface_at(sk)?;
        let n1 = get(2)?;
        let n2 =
            usize::try_from(get(3)?).map_err(|_| perr(d.line, "negative hole count".into()))?;
        if t.len() < 5 + n2 {
            return Err(perr(
                d.line,
                format!(
                    "144 claims {n2} holes, has {} pointers",
                    t.len().saturating_sub(5)
                ),
            ));
        }
        let trim = if n1 == 0 && n2 == 0 {
            None
        } else {
            let outer = loop_at(get(4)?, d.line)?;
            let holes = (0..n2)
                .map(|h| loop_at(get(5 + h)?, d.line))
                .collect::<Result<_, _>>()?;
            Some(IgesTrim { outer, holes })
        };
        faces.push(IgesFace { surface, trim });
    }
    for (k, d) in des.iter().enumerate() {
        if d.kind == 128 && !used[k] {
            // A 128 used only by a 142 (not via 144) is still a face of its own here.
            faces.push(IgesFace {
                surface: surface_at(k)?,
                trim: None,
            });
        }
    }
    let mut counts: std::collections::BTreeMap<i64, usize> = std::collections::BTreeMap::new();
    for d in &des {
        *counts.entry(d.kind).or_default() += 1;
    }
    Ok(IgesModel {
        faces,
        unit_flag,
        metres_per_unit: scale,
        entity_counts: counts.into_iter().collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parameter_loops_become_closed_polylines_once() {
        let path = Path::new("t.igs");
        // A square given open, with a repeated vertex, and one given closed: both close once.
        let open = [[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        let closed = vec![[0.2, 0.2], [0.2, 0.4], [0.4, 0.4], [0.2, 0.2]];
        let t = IgesTrim::from_parameter_loops(&open, &[closed], path).expect("trim");
        let xy =
            |c: &NurbsCurve| -> Vec<[f64; 2]> { c.control().iter().map(|p| [p.x, p.y]).collect() };
        assert_eq!(
            xy(&t.outer),
            vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.0]]
        );
        assert_eq!(
            xy(&t.holes[0]),
            vec![[0.2, 0.2], [0.2, 0.4], [0.4, 0.4], [0.2, 0.2]]
        );
        assert!(t.outer.control().iter().all(|p| p.z == 0.0) && t.outer.degree() == 1);
        // One distinct vertex is no loop: the error names the file.
        let e = IgesTrim::from_parameter_loops(&[[0.5, 0.5], [0.5, 0.5]], &[], path).unwrap_err();
        assert!(
            matches!(&e, IoError::Geometry { path: p, .. } if p == path),
            "{e}"
        );
    }

    #[test]
    fn reals_round_trip_with_decimal_point() {
        for x in [0.0, 1.0, -2.5, 1e-10, 123456789.125, 0.1 + 0.2, -3.0e300] {
            let s = real(x);
            assert!(s.contains('.'), "{s} has a decimal point");
            assert_eq!(parse_real(&Token::Num(s.clone())).expect("parse"), x, "{s}");
        }
        assert_eq!(
            parse_real(&Token::Num("1.D0".into())).expect("D exponent"),
            1.0
        );
    }

    #[test]
    fn hollerith_tokens() {
        let t = tokenize("1H,,1H;,4Hab;c,3,4.5;", ',', ';').expect("tokens");
        assert!(matches!(&t[0], Token::Str(s) if s == ","));
        assert!(matches!(&t[1], Token::Str(s) if s == ";"));
        assert!(matches!(&t[2], Token::Str(s) if s == "ab;c"));
        assert_eq!(t.len(), 5);
    }
}
