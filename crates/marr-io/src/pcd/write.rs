//! The PCD writer.

use super::header::FORMAT;
use super::lzf;
use crate::{Document, Encoding, Geometry, IoError, WriteOptions};
use marr_geom::{Isometry3, Point3, Rgba, ScalarKind, Vector3};
use std::fmt::Write as _;
use std::io::Write;
use std::path::Path;

/// Positions are written as `F 4` unless rounding some finite coordinate to `f32` would move
/// it by more than this (metres), in which case they are written as `F 8`. 0.1 mm keeps
/// scans within about 2 km of the origin in `f32`, as PCL does.
pub const F32_POSITION_TOLERANCE_M: f64 = 1e-4;

/// Storage type of an output field.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Ty {
    F32,
    F64,
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
}

impl Ty {
    fn letter_size(self) -> (char, usize) {
        match self {
            Ty::F32 => ('F', 4),
            Ty::F64 => ('F', 8),
            Ty::I8 => ('I', 1),
            Ty::U8 => ('U', 1),
            Ty::I16 => ('I', 2),
            Ty::U16 => ('U', 2),
            Ty::I32 => ('I', 4),
            Ty::U32 => ('U', 4),
        }
    }

    fn from_kind(k: ScalarKind) -> Self {
        match k {
            ScalarKind::I8 => Ty::I8,
            ScalarKind::U8 => Ty::U8,
            ScalarKind::I16 => Ty::I16,
            ScalarKind::U16 => Ty::U16,
            ScalarKind::I32 => Ty::I32,
            ScalarKind::U32 => Ty::U32,
            ScalarKind::F32 => Ty::F32,
            ScalarKind::F64 => Ty::F64,
        }
    }

    /// Whether integer type `self` holds `v` exactly.
    fn holds(self, v: f64) -> bool {
        let (lo, hi) = match self {
            Ty::F32 | Ty::F64 => return true,
            Ty::I8 => (i8::MIN as f64, i8::MAX as f64),
            Ty::U8 => (0.0, u8::MAX as f64),
            Ty::I16 => (i16::MIN as f64, i16::MAX as f64),
            Ty::U16 => (0.0, u16::MAX as f64),
            Ty::I32 => (i32::MIN as f64, i32::MAX as f64),
            Ty::U32 => (0.0, u32::MAX as f64),
        };
        v.fract() == 0.0 && (lo..=hi).contains(&v)
    }

    fn put(self, v: f64, out: &mut Vec<u8>) {
        match self {
            Ty::F32 => out.extend_from_slice(&(v as f32).to_le_bytes()),
            Ty::F64 => out.extend_from_slice(&v.to_le_bytes()),
            Ty::I8 => out.extend_from_slice(&(v as i8).to_le_bytes()),
            Ty::U8 => out.extend_from_slice(&(v as u8).to_le_bytes()),
            Ty::I16 => out.extend_from_slice(&(v as i16).to_le_bytes()),
            Ty::U16 => out.extend_from_slice(&(v as u16).to_le_bytes()),
            Ty::I32 => out.extend_from_slice(&(v as i32).to_le_bytes()),
            Ty::U32 => out.extend_from_slice(&(v as u32).to_le_bytes()),
        }
    }

    fn text(self, v: f64, s: &mut String) {
        match self {
            Ty::F32 => fmt_float(v as f32 as f64, true, s),
            Ty::F64 => fmt_float(v, false, s),
            _ => {
                let _ = write!(s, "{}", v as i64);
            }
        }
    }
}

/// Shortest round-trip text, `nan` / `inf` in PCL's spelling, exponent form for very large
/// or small magnitudes.
fn fmt_float(v: f64, single: bool, s: &mut String) {
    if v.is_nan() {
        s.push_str("nan");
    } else if v.is_infinite() {
        s.push_str(if v > 0.0 { "inf" } else { "-inf" });
    } else if v == 0.0 || (1e-5..1e16).contains(&v.abs()) {
        let _ = if single {
            write!(s, "{}", v as f32)
        } else {
            write!(s, "{v}")
        };
    } else {
        let _ = if single {
            write!(s, "{:e}", v as f32)
        } else {
            write!(s, "{v:e}")
        };
    }
}

/// Where an output field's values come from.
enum Src<'a> {
    Coord(&'a [Point3<f64>], usize),
    Normal(&'a [Vector3<f64>], usize),
    Colour(&'a [Rgba]),
    Label(&'a [u32]),
    Scalar(&'a [f64]),
}

impl Src<'_> {
    #[inline]
    fn get(&self, i: usize) -> f64 {
        match self {
            Src::Coord(p, k) => p.get(i).map_or(f64::NAN, |p| p[*k]),
            Src::Normal(n, k) => n.get(i).map_or(f64::NAN, |n| n[*k]),
            Src::Colour(c) => c.get(i).map_or(0.0, |c| {
                (u32::from(c[3]) << 24
                    | u32::from(c[0]) << 16
                    | u32::from(c[1]) << 8
                    | u32::from(c[2])) as f64
            }),
            Src::Label(l) => l.get(i).map_or(0.0, |&l| l as f64),
            Src::Scalar(v) => v.get(i).copied().unwrap_or(f64::NAN),
        }
    }
}

struct OutField<'a> {
    name: String,
    ty: Ty,
    src: Src<'a>,
}

fn valid_name(n: &str) -> bool {
    !n.is_empty() && n != "_" && !n.chars().any(|c| c.is_whitespace() || c.is_control())
}

/// Serialises a cloud or range image as PCD.
pub(super) fn write(
    doc: &Document,
    opts: &WriteOptions,
    out: &mut dyn Write,
    path: &Path,
) -> Result<(), IoError> {
    let cannot = |what: String| IoError::CannotWrite {
        format: FORMAT,
        path: path.to_path_buf(),
        what,
    };
    let (points, normals, colors, labels, scalars, width, height, pose) = match &doc.geometry {
        Geometry::Cloud(c) => (
            &c.points,
            c.normals.as_deref(),
            c.colors.as_deref(),
            c.labels.as_deref(),
            &c.scalars,
            c.points.len(),
            1,
            c.viewpoint.unwrap_or_else(Isometry3::identity),
        ),
        Geometry::Range(r) => {
            if r.points.len() != r.width * r.height {
                return Err(cannot(format!(
                    "a range image of {} points for {} x {} pixels",
                    r.points.len(),
                    r.width,
                    r.height
                )));
            }
            (
                &r.points,
                None,
                r.colors.as_deref(),
                r.labels.as_deref(),
                &r.scalars,
                r.width,
                r.height,
                r.world_from_sensor,
            )
        }
        Geometry::Mesh(_) => {
            return Err(cannot(
                "a triangle mesh (PCD holds points only; write PLY or OBJ)".into(),
            ))
        }
    };
    let n = points.len();
    let pos_ty = if points.iter().flat_map(|p| p.iter()).any(|&c| {
        c.is_finite()
            && ((c as f32).is_infinite() || (c as f32 as f64 - c).abs() > F32_POSITION_TOLERANCE_M)
    }) {
        Ty::F64
    } else {
        Ty::F32
    };
    let mut fields: Vec<OutField> = ["x", "y", "z"]
        .iter()
        .enumerate()
        .map(|(k, nm)| OutField {
            name: (*nm).into(),
            ty: pos_ty,
            src: Src::Coord(points, k),
        })
        .collect();
    if let Some(nr) = normals {
        for (k, nm) in ["normal_x", "normal_y", "normal_z"].iter().enumerate() {
            fields.push(OutField {
                name: (*nm).into(),
                ty: Ty::F32,
                src: Src::Normal(nr, k),
            });
        }
    }
    if let Some(c) = colors {
        fields.push(OutField {
            name: "rgba".into(),
            ty: Ty::U32,
            src: Src::Colour(c),
        });
    }
    if let Some(l) = labels {
        fields.push(OutField {
            name: "label".into(),
            ty: Ty::U32,
            src: Src::Label(l),
        });
    }
    for s in scalars {
        if !valid_name(&s.name) {
            return Err(cannot(format!(
                "scalar field {:?} (PCD field names cannot be empty, `_` or contain spaces)",
                s.name
            )));
        }
        let kind = Ty::from_kind(s.kind);
        let ty = if s.values.iter().all(|&v| kind.holds(v)) {
            kind
        } else {
            Ty::F64
        };
        fields.push(OutField {
            name: s.name.clone(),
            ty,
            src: Src::Scalar(&s.values),
        });
    }
    for (i, f) in fields.iter().enumerate() {
        if fields[..i].iter().any(|g| g.name == f.name) {
            return Err(cannot(format!("two fields named {:?}", f.name)));
        }
    }
    for (what, len) in [
        ("normals", normals.map(<[_]>::len)),
        ("colors", colors.map(<[_]>::len)),
        ("labels", labels.map(<[_]>::len)),
    ]
    .into_iter()
    .chain(
        scalars
            .iter()
            .map(|s| (s.name.as_str(), Some(s.values.len()))),
    ) {
        if let Some(len) = len.filter(|&l| l != n) {
            return Err(cannot(format!("{what} with {len} entries for {n} points")));
        }
    }
    let encoding = match opts.encoding {
        Encoding::Ascii => "ascii",
        Encoding::BinaryLittleEndian | Encoding::BinaryBigEndian => "binary",
        Encoding::BinaryCompressed => "binary_compressed",
    };
    let mut head = String::from("# .PCD v0.7 - Point Cloud Data file format\n");
    for c in &doc.meta.comments {
        let c: String = c
            .chars()
            .map(|ch| if ch.is_control() { ' ' } else { ch })
            .collect();
        let _ = writeln!(head, "# {c}");
    }
    let list = |f: &dyn Fn(&OutField) -> String| fields.iter().map(f).collect::<Vec<_>>().join(" ");
    let q = pose.rotation.quaternion();
    let t = pose.translation.vector;
    let _ = write!(
        head,
        "VERSION 0.7\nFIELDS {}\nSIZE {}\nTYPE {}\nCOUNT {}\nWIDTH {width}\nHEIGHT {height}\nVIEWPOINT {} {} {} {} {} {} {}\nPOINTS {n}\nDATA {encoding}\n",
        list(&|f| f.name.clone()),
        list(&|f| f.ty.letter_size().1.to_string()),
        list(&|f| f.ty.letter_size().0.to_string()),
        list(&|_| "1".into()),
        t.x, t.y, t.z, q.w, q.i, q.j, q.k,
    );
    let io = crate::format::write_err(path);
    out.write_all(head.as_bytes()).map_err(&io)?;
    let record: usize = fields.iter().map(|f| f.ty.letter_size().1).sum();
    match opts.encoding {
        Encoding::Ascii => {
            let mut s = String::with_capacity(n * fields.len() * 10);
            for i in 0..n {
                for (k, f) in fields.iter().enumerate() {
                    if k > 0 {
                        s.push(' ');
                    }
                    f.ty.text(f.src.get(i), &mut s);
                }
                s.push('\n');
            }
            out.write_all(s.as_bytes()).map_err(&io)
        }
        Encoding::BinaryLittleEndian | Encoding::BinaryBigEndian => {
            let mut buf = Vec::with_capacity(n * record);
            for i in 0..n {
                for f in &fields {
                    f.ty.put(f.src.get(i), &mut buf);
                }
            }
            out.write_all(&buf).map_err(&io)
        }
        Encoding::BinaryCompressed => {
            let mut buf = Vec::with_capacity(n * record);
            for f in &fields {
                for i in 0..n {
                    f.ty.put(f.src.get(i), &mut buf);
                }
            }
            let packed = lzf::compress(&buf);
            let (Ok(c), Ok(u)) = (u32::try_from(packed.len()), u32::try_from(buf.len())) else {
                return Err(cannot(format!(
                    "{} bytes as binary_compressed (sizes are u32)",
                    buf.len()
                )));
            };
            out.write_all(&c.to_le_bytes()).map_err(&io)?;
            out.write_all(&u.to_le_bytes()).map_err(&io)?;
            out.write_all(&packed).map_err(&io)
        }
    }
}
