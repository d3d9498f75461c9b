//! PLY serialisation.

use super::header::kind_name;
use crate::{Document, Encoding, Geometry, IoError, WriteOptions};
use marr_geom::{Point3, RangeImage, ScalarKind, Vector3};
use std::io::Write;
use std::path::Path;

/// One scalar column of an element.
struct Col {
    name: String,
    kind: ScalarKind,
    values: Vec<f64>,
}

/// A list property written as `list uchar <index_kind>`: one list per record.
struct ListCol {
    name: &'static str,
    index_kind: ScalarKind,
    lists: Vec<Vec<u32>>,
}

struct ElementOut {
    name: &'static str,
    count: usize,
    /// Scalar columns come before the list unless `list_first`.
    cols: Vec<Col>,
    list: Option<ListCol>,
    list_first: bool,
}

const FLUSH_AT: usize = 1 << 20;

fn f32_exact(v: &[f64]) -> bool {
    v.iter().all(|&x| x.is_nan() || f64::from(x as f32) == x)
}

fn float_kind(cols: &[&[f64]]) -> ScalarKind {
    if cols.iter().all(|c| f32_exact(c)) {
        ScalarKind::F32
    } else {
        ScalarKind::F64
    }
}

fn position_cols(points: &[Point3<f64>]) -> Vec<Col> {
    let xs: Vec<f64> = points.iter().map(|p| p.x).collect();
    let ys: Vec<f64> = points.iter().map(|p| p.y).collect();
    let zs: Vec<f64> = points.iter().map(|p| p.z).collect();
    let kind = float_kind(&[&xs, &ys, &zs]);
    vec![
        Col {
            name: "x".into(),
            kind,
            values: xs,
        },
        Col {
            name: "y".into(),
            kind,
            values: ys,
        },
        Col {
            name: "z".into(),
            kind,
            values: zs,
        },
    ]
}

fn normal_cols(normals: &[Vector3<f64>]) -> Vec<Col> {
    let xs: Vec<f64> = normals.iter().map(|p| p.x).collect();
    let ys: Vec<f64> = normals.iter().map(|p| p.y).collect();
    let zs: Vec<f64> = normals.iter().map(|p| p.z).collect();
    let kind = float_kind(&[&xs, &ys, &zs]);
    vec![
        Col {
            name: "nx".into(),
            kind,
            values: xs,
        },
        Col {
            name: "ny".into(),
            kind,
            values: ys,
        },
        Col {
            name: "nz".into(),
            kind,
            values: zs,
        },
    ]
}

fn color_cols(colors: &[[u8; 4]]) -> Vec<Col> {
    ["red", "green", "blue", "alpha"]
        .iter()
        .enumerate()
        .map(|(ch, name)| Col {
            name: (*name).into(),
            kind: ScalarKind::U8,
            values: colors.iter().map(|c| f64::from(c[ch])).collect(),
        })
        .collect()
}

/// Labels as `int` when every label fits (Open3D reads `int` label properties and drops
/// `uint` ones), else `uint`.
fn label_col(labels: &[u32]) -> Col {
    let fits = labels.iter().all(|&l| l <= i32::MAX as u32);
    Col {
        name: "label".into(),
        kind: if fits {
            ScalarKind::I32
        } else {
            ScalarKind::U32
        },
        values: labels.iter().map(|&l| f64::from(l)).collect(),
    }
}

fn index_kind(n_vertices: usize) -> ScalarKind {
    if n_vertices <= i32::MAX as usize {
        ScalarKind::I32
    } else {
        ScalarKind::U32
    }
}

/// Replaces (in place) or appends the `num_cols` / `num_rows` lines of a scan's obj_info.
fn grid_obj_info(img: &RangeImage, meta_obj_info: &[String]) -> Vec<String> {
    let mut lines: Vec<String> = if !meta_obj_info.is_empty() {
        meta_obj_info.to_vec()
    } else if let marr_geom::SensorModel::Scanner { description } = &img.sensor {
        description
            .lines()
            .map(str::to_string)
            .filter(|l| !l.trim().is_empty())
            .collect()
    } else {
        Vec::new()
    };
    for (key, value) in [("num_cols", img.width), ("num_rows", img.height)] {
        let line = format!("{key} {value}");
        match lines
            .iter_mut()
            .find(|l| l.split_whitespace().next() == Some(key))
        {
            Some(l) => *l = line,
            None => lines.push(line),
        }
    }
    lines
}

fn range_elements(img: &RangeImage) -> Vec<ElementOut> {
    let (w, h) = (img.width, img.height);
    // vertices in the file's grid order: bottom image row first (see the reader)
    let mut order = Vec::with_capacity(img.valid_count());
    let mut grid = Vec::with_capacity(w * h);
    for file_row in 0..h {
        let row = h - 1 - file_row;
        for col in 0..w {
            let i = row * w + col;
            if img.valid.get(i).copied().unwrap_or(false) {
                grid.push(vec![order.len() as u32]);
                order.push(i);
            } else {
                grid.push(Vec::new());
            }
        }
    }
    let points: Vec<Point3<f64>> = order.iter().map(|&i| img.points[i]).collect();
    let mut cols = position_cols(&points);
    if let Some(c) = &img.colors {
        let c: Vec<[u8; 4]> = order.iter().map(|&i| c[i]).collect();
        cols.extend(color_cols(&c));
    }
    if let Some(l) = &img.labels {
        let l: Vec<u32> = order.iter().map(|&i| l[i]).collect();
        cols.push(label_col(&l));
    }
    for s in &img.scalars {
        cols.push(Col {
            name: s.name.clone(),
            kind: s.kind,
            values: order.iter().map(|&i| s.values[i]).collect(),
        });
    }
    let nv = points.len();
    vec![
        ElementOut {
            name: "vertex",
            count: nv,
            cols,
            list: None,
            list_first: false,
        },
        ElementOut {
            name: "range_grid",
            count: w * h,
            cols: Vec::new(),
            list: Some(ListCol {
                name: "vertex_indices",
                index_kind: index_kind(nv),
                lists: grid,
            }),
            list_first: true,
        },
    ]
}

fn check_names(
    elements: &[ElementOut],
    reserved: &[&str],
    n_builtin: usize,
    path: &Path,
) -> Result<(), IoError> {
    let bad = |what: String| IoError::CannotWrite {
        format: "PLY",
        path: path.to_path_buf(),
        what,
    };
    if let Some(v) = elements.first() {
        let mut seen = std::collections::HashSet::new();
        for (i, c) in v.cols.iter().enumerate() {
            if c.name.is_empty() || c.name.chars().any(char::is_whitespace) {
                return Err(bad(format!(
                    "a scalar field named {:?} (PLY names have no spaces)",
                    c.name
                )));
            }
            if !seen.insert(c.name.as_str()) {
                return Err(bad(format!("two fields named {:?}", c.name)));
            }
            if i >= n_builtin && reserved.contains(&c.name.as_str()) {
                return Err(bad(format!(
                    "a scalar field named {:?} (reserved for a built-in attribute)",
                    c.name
                )));
            }
        }
    }
    Ok(())
}

const RESERVED: [&str; 19] = [
    "x",
    "y",
    "z",
    "nx",
    "ny",
    "nz",
    "normal_x",
    "normal_y",
    "normal_z",
    "red",
    "green",
    "blue",
    "alpha",
    "diffuse_red",
    "diffuse_green",
    "diffuse_blue",
    "diffuse_alpha",
    "label",
    "vertex_indices",
];

pub(crate) fn write_document(
    doc: &Document,
    opts: &WriteOptions,
    out: &mut dyn Write,
    path: &Path,
) -> Result<(), IoError> {
    let encoding = match opts.encoding {
        Encoding::BinaryCompressed => Encoding::BinaryLittleEndian,
        e => e,
    };
    // attribute arrays are indexed per point below: refuse inconsistent geometry up front
    let valid = match &doc.geometry {
        Geometry::Cloud(c) => c.validate(),
        Geometry::Mesh(m) => m.validate(),
        Geometry::Range(r) => r.validate(),
    };
    valid.map_err(|source| IoError::Geometry {
        path: path.to_path_buf(),
        source,
    })?;
    let mut obj_info = doc.meta.obj_info.clone();
    let elements = match &doc.geometry {
        Geometry::Cloud(c) => {
            let mut cols = position_cols(&c.points);
            if let Some(n) = &c.normals {
                cols.extend(normal_cols(n));
            }
            if let Some(col) = &c.colors {
                cols.extend(color_cols(col));
            }
            if let Some(l) = &c.labels {
                cols.push(label_col(l));
            }
            let builtin = cols.len();
            cols.extend(c.scalars.iter().map(|s| Col {
                name: s.name.clone(),
                kind: s.kind,
                values: s.values.clone(),
            }));
            let els = vec![ElementOut {
                name: "vertex",
                count: c.points.len(),
                cols,
                list: None,
                list_first: false,
            }];
            check_names(&els, &RESERVED, builtin, path)?;
            els
        }
        Geometry::Mesh(m) => {
            let mut cols = position_cols(&m.vertices);
            if let Some(n) = &m.vertex_normals {
                cols.extend(normal_cols(n));
            }
            if let Some(col) = &m.vertex_colors {
                cols.extend(color_cols(col));
            }
            let builtin = cols.len();
            cols.extend(m.vertex_scalars.iter().map(|s| Col {
                name: s.name.clone(),
                kind: s.kind,
                values: s.values.clone(),
            }));
            let face_cols = match &m.face_labels {
                Some(l) => vec![label_col(l)],
                None => Vec::new(),
            };
            let els = vec![
                ElementOut {
                    name: "vertex",
                    count: m.vertices.len(),
                    cols,
                    list: None,
                    list_first: false,
                },
                ElementOut {
                    name: "face",
                    count: m.faces.len(),
                    cols: face_cols,
                    list: Some(ListCol {
                        name: "vertex_indices",
                        index_kind: index_kind(m.vertices.len()),
                        lists: m.faces.iter().map(|f| f.to_vec()).collect(),
                    }),
                    list_first: true,
                },
            ];
            // a mesh has no vertex label array, so a vertex scalar "label" is fine
            check_names(&els, &RESERVED[..17], builtin, path)?;
            els
        }
        Geometry::Range(img) => {
            obj_info = grid_obj_info(img, &doc.meta.obj_info);
            let els = range_elements(img);
            let builtin =
                3 + if img.colors.is_some() { 4 } else { 0 } + usize::from(img.labels.is_some());
            // normals travel as scalars nx, ny, nz on range images
            let reserved: Vec<&str> = RESERVED
                .iter()
                .copied()
                .filter(|n| !n.starts_with('n'))
                .collect();
            check_names(&els, &reserved, builtin, path)?;
            els
        }
    };

    let mut buf: Vec<u8> = Vec::with_capacity(FLUSH_AT + 4096);
    let wr = crate::format::write_err(path);
    let fmt = match encoding {
        Encoding::Ascii => "ascii",
        Encoding::BinaryBigEndian => "binary_big_endian",
        _ => "binary_little_endian",
    };
    let mut head = format!("ply\nformat {fmt} 1.0\n");
    for c in &doc.meta.comments {
        for l in c.lines() {
            head.push_str(&format!("comment {l}\n"));
        }
        if c.is_empty() {
            head.push_str("comment\n");
        }
    }
    for o in &obj_info {
        head.push_str(&format!("obj_info {}\n", o.replace('\n', " ")));
    }
    for el in &elements {
        head.push_str(&format!("element {} {}\n", el.name, el.count));
        let list_line = el.list.as_ref().map(|l| {
            format!(
                "property list uchar {} {}\n",
                kind_name(l.index_kind),
                l.name
            )
        });
        if el.list_first {
            head.push_str(list_line.as_deref().unwrap_or(""));
        }
        for c in &el.cols {
            head.push_str(&format!("property {} {}\n", kind_name(c.kind), c.name));
        }
        if !el.list_first {
            head.push_str(list_line.as_deref().unwrap_or(""));
        }
    }
    head.push_str("end_header\n");
    buf.extend_from_slice(head.as_bytes());

    let big = encoding == Encoding::BinaryBigEndian;
    let ascii = encoding == Encoding::Ascii;
    for el in &elements {
        for r in 0..el.count {
            let mut first = true;
            let mut sep = |buf: &mut Vec<u8>| {
                if ascii && !first {
                    buf.push(b' ');
                }
                first = false;
            };
            let write_list =
                |buf: &mut Vec<u8>, sep: &mut dyn FnMut(&mut Vec<u8>)| -> Result<(), IoError> {
                    if let Some(l) = &el.list {
                        let items = l.lists.get(r).map(Vec::as_slice).unwrap_or_default();
                        if items.len() > u8::MAX as usize {
                            return Err(IoError::CannotWrite {
                                format: "PLY",
                                path: path.to_path_buf(),
                                what: format!("a list of {} entries (uchar count)", items.len()),
                            });
                        }
                        sep(buf);
                        put(buf, items.len() as f64, ScalarKind::U8, ascii, big);
                        for &v in items {
                            sep(buf);
                            put(buf, f64::from(v), l.index_kind, ascii, big);
                        }
                    }
                    Ok(())
                };
            if el.list_first {
                write_list(&mut buf, &mut sep)?;
            }
            for c in &el.cols {
                sep(&mut buf);
                put(
                    &mut buf,
                    c.values.get(r).copied().unwrap_or(0.0),
                    c.kind,
                    ascii,
                    big,
                );
            }
            if !el.list_first {
                write_list(&mut buf, &mut sep)?;
            }
            if ascii {
                buf.push(b'\n');
            }
            if buf.len() >= FLUSH_AT {
                out.write_all(&buf).map_err(&wr)?;
                buf.clear();
            }
        }
    }
    out.write_all(&buf).map_err(&wr)?;
    out.flush().map_err(&wr)
}

/// Appends one value of kind `k`.
#[inline]
fn put(buf: &mut Vec<u8>, v: f64, k: ScalarKind, ascii: bool, big: bool) {
    if ascii {
        // Display prints the shortest string that parses back to the same value
        let _ = match k {
            ScalarKind::F32 => write!(buf, "{}", v as f32),
            ScalarKind::F64 => write!(buf, "{v}"),
            _ => write!(buf, "{}", v as i64),
        };
        return;
    }
    macro_rules! bytes {
        ($x:expr) => {
            if big {
                buf.extend_from_slice(&$x.to_be_bytes())
            } else {
                buf.extend_from_slice(&$x.to_le_bytes())
            }
        };
    }
    match k {
        ScalarKind::I8 => bytes!(v as i8),
        ScalarKind::U8 => bytes!(v as u8),
        ScalarKind::I16 => bytes!(v as i16),
        ScalarKind::U16 => bytes!(v as u16),
        ScalarKind::I32 => bytes!(v as i32),
        ScalarKind::U32 => bytes!(v as u32),
        ScalarKind::F32 => bytes!(v as f32),
        ScalarKind::F64 => bytes!(v),
    }
}
