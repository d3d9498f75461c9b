//! PLY body decoding and geometry assembly.

use super::header::{is_integer, parse_header, Element, Header, Property, FORMAT};
use super::source::{decode, Ascii, Binary, Source};
use crate::{Document, Encoding, Geometry, IoError, Location, Meta};
use marr_geom::{
    PointCloud, RangeImage, Rgba, ScalarField, ScalarKind, SensorModel, TriangleMesh, Vector3,
};
use nalgebra::Point3;
use std::path::Path;

/// Vertex columns as read: one `Vec<f64>` per scalar property (empty for list properties).
struct VertexTable {
    el: Element,
    cols: Vec<Vec<f64>>,
    /// Binary fast path: x y z decoded straight into points (their columns are then empty).
    xyz: Option<Vec<Point3<f64>>>,
    /// Binary fast path: nx ny nz decoded straight into vectors (not yet normalised).
    nxyz: Option<Vec<Vector3<f64>>>,
}

struct Faces {
    tris: Vec<[u32; 3]>,
    labels: Option<Vec<u32>>,
    /// Largest vertex index seen (checked against the vertex count at the end).
    max_index: Option<u32>,
}

/// The raw range grid: per pixel in file order, the vertex it holds.
struct Grid {
    pixels: Vec<Option<u32>>,
    line: usize,
}

pub(crate) fn read_document(bytes: &[u8], path: &Path) -> Result<Document, IoError> {
    let header = parse_header(bytes, path)?;
    let body = bytes.get(header.body_offset..).unwrap_or_default();
    let (vertex, faces, grid, warnings) = match header.encoding {
        Encoding::Ascii => {
            let source = |lines| Ascii {
                data: body,
                pos: 0,
                line: header.body_line,
                last_line: header.body_line,
                path,
                lines,
            };
            // Records as a token stream (they may share or span lines). When that fails or
            // leaves values over (it misread something), re-read one record per line,
            // dropping what a row holds beyond the declared properties (with a warning). If
            // that fails too, the stream's error stands, or the per-line one when the stream
            // only left values over.
            let mut stream = source(false);
            match read_elements(&header, &mut stream) {
                Ok(parts) if stream.rest_is_blank() => parts,
                first => match (read_elements(&header, &mut source(true)), first) {
                    (Ok(parts), _) => parts,
                    (Err(_), Err(first)) => return Err(first),
                    (Err(per_line), Ok(_)) => return Err(per_line),
                },
            }
        }
        enc => {
            let big = enc == Encoding::BinaryBigEndian;
            let mut src = Binary {
                data: body,
                pos: 0,
                big,
                path,
            };
            let r = read_elements(&header, &mut src);
            // report binary offsets relative to the file start
            r.map_err(|e| shift_offset(e, header.body_offset))?
        }
    };
    let geometry = assemble(&header, vertex, faces, grid, path)?;
    let meta = Meta {
        format: Some(crate::Format::Ply),
        encoding: Some(header.encoding),
        comments: header.comments.clone(),
        obj_info: header.obj_info.clone(),
        unit: None,
        warnings,
    };
    Ok(Document { geometry, meta })
}

fn shift_offset(e: IoError, by: usize) -> IoError {
    match e {
        IoError::Parse {
            format,
            path,
            location: Location::Byte(b),
            message,
        } => IoError::Parse {
            format,
            path,
            location: Location::Byte(b + by as u64),
            message,
        },
        other => other,
    }
}

fn is_vertex_indices(name: &str) -> bool {
    name == "vertex_indices" || name == "vertex_index"
}

type Parts = (
    Option<VertexTable>,
    Option<Faces>,
    Option<Grid>,
    Vec<String>,
);

/// ASCII rows of one element holding values beyond the header's properties (dropped).
#[derive(Default)]
struct Surplus {
    rows: usize,
    values: usize,
    first_line: usize,
}

impl Surplus {
    /// Ends a record: skips the rest of its line and counts what was there.
    fn end_record<S: Source>(&mut self, src: &mut S) {
        if let Some((values, line)) = src.end_record() {
            if self.rows == 0 {
                self.first_line = line;
            }
            self.rows += 1;
            self.values += values;
        }
    }

    fn warning(&self, el: &Element) -> Option<String> {
        (self.rows > 0).then(|| {
            format!(
                "line {}: {} {} row(s) hold {} value(s) beyond the {} properties the header declares; the surplus was dropped",
                self.first_line,
                self.rows,
                el.name,
                self.values,
                el.props.len()
            )
        })
    }
}

fn read_elements<S: Source>(h: &Header, src: &mut S) -> Result<Parts, IoError> {
    let mut vertex: Option<VertexTable> = None;
    let mut faces: Option<Faces> = None;
    let mut grid: Option<Grid> = None;
    let mut warnings = Vec::new();
    for el in &h.elements {
        if el.props.is_empty() {
            // records without properties occupy no bytes: nothing to read or allocate
            continue;
        }
        src.check_fits(el)?;
        let n = el.count as usize; // fits: count <= bytes left
        let mut surplus = Surplus::default();
        match el.name.as_str() {
            "vertex" if vertex.is_none() => {
                vertex = Some(read_vertex(el, n, src, &mut surplus)?);
            }
            "face" if faces.is_none() => {
                let nv = vertex.as_ref().map(|v| v.el.count);
                faces = Some(read_faces(el, n, src, nv, &mut surplus)?);
            }
            "range_grid" if grid.is_none() => {
                grid = Some(read_grid(el, n, src, &mut surplus)?);
            }
            _ => skip_element(el, n, src, &mut surplus)?,
        }
        warnings.extend(surplus.warning(el));
    }
    Ok((vertex, faces, grid, warnings))
}

fn skip_element<S: Source>(
    el: &Element,
    n: usize,
    src: &mut S,
    surplus: &mut Surplus,
) -> Result<(), IoError> {
    if let (Some(rec), Some(_)) = (el.fixed_record(), src.big_endian()) {
        let what = || format!("element {}", el.name);
        return src.block(n.saturating_mul(rec), &what).map(|_| ());
    }
    for r in 0..n {
        for p in &el.props {
            let what = || format!("{} {r}, property {}", el.name, p.name());
            src.skip_property(p, &what)?;
        }
        surplus.end_record(src);
    }
    Ok(())
}

fn read_vertex<S: Source>(
    el: &Element,
    n: usize,
    src: &mut S,
    surplus: &mut Surplus,
) -> Result<VertexTable, IoError> {
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); el.props.len()];
    if let (Some(rec), Some(big)) = (el.fixed_record(), src.big_endian()) {
        // fast path: fixed-layout records, decoded column by column
        let len = n.saturating_mul(rec);
        let what = || format!("{n} vertex records of {rec} bytes");
        let body = src.block(len, &what)?;
        let mut offsets = Vec::with_capacity(el.props.len());
        let mut off = 0usize;
        for p in &el.props {
            offsets.push(off);
            if let Property::Scalar { kind, .. } = p {
                off += kind.size();
            }
        }
        let mut done = vec![false; el.props.len()];
        let xyz = triple(
            el,
            &offsets,
            &mut done,
            [&["x"], &["y"], &["z"]],
            body,
            rec,
            big,
        );
        let nxyz = triple(
            el,
            &offsets,
            &mut done,
            [
                &NORMAL_NAMES[0][..],
                &NORMAL_NAMES[1][..],
                &NORMAL_NAMES[2][..],
            ],
            body,
            rec,
            big,
        );
        for (pi, p) in el.props.iter().enumerate() {
            if let (Property::Scalar { kind, .. }, false) = (p, done[pi]) {
                cols[pi] = column(body, rec, offsets[pi], *kind, big);
            }
        }
        return Ok(VertexTable {
            el: el.clone(),
            cols,
            xyz: xyz.map(|v| v.into_iter().map(Point3::from).collect()),
            nxyz: nxyz.map(|v| v.into_iter().map(Vector3::from).collect()),
        });
    }
    for (pi, p) in el.props.iter().enumerate() {
        if matches!(p, Property::Scalar { .. }) {
            cols[pi].reserve_exact(n);
        }
    }
    for r in 0..n {
        for (pi, p) in el.props.iter().enumerate() {
            let what = || format!("vertex {r}, property {}", p.name());
            match p {
                Property::Scalar { kind, .. } => {
                    let v = src.scalar(*kind, &what)?;
                    if let Some(c) = cols.get_mut(pi) {
                        c.push(v);
                    }
                }
                list => src.skip_property(list, &what)?,
            }
        }
        surplus.end_record(src);
    }
    Ok(VertexTable {
        el: el.clone(),
        cols,
        xyz: None,
        nxyz: None,
    })
}

/// Decodes three same-typed float properties (x y z, or nx ny nz) of fixed-size records in
/// one pass, marking them `done`; `None` when they are absent or of mixed / integer types.
fn triple(
    el: &Element,
    offsets: &[usize],
    done: &mut [bool],
    names: [&[&str]; 3],
    body: &[u8],
    rec: usize,
    big: bool,
) -> Option<Vec<[f64; 3]>> {
    let mut idx = [0usize; 3];
    let mut kinds = [ScalarKind::F32; 3];
    for k in 0..3 {
        idx[k] = el.props.iter().position(|p| names[k].contains(&p.name()))?;
        match el.props.get(idx[k]) {
            Some(Property::Scalar { kind, .. }) => kinds[k] = *kind,
            _ => return None,
        }
    }
    if kinds[0] != kinds[1] || kinds[1] != kinds[2] {
        return None;
    }
    let o = idx.map(|i| offsets.get(i).copied().unwrap_or(0));
    macro_rules! tri {
        ($t:ty, $n:expr) => {
            body.chunks_exact(rec)
                .map(|r| {
                    let g = |off: usize| match r.get(off..off + $n) {
                        Some(b) => {
                            let a: [u8; $n] = b.try_into().unwrap_or([0u8; $n]);
                            if big {
                                <$t>::from_be_bytes(a) as f64
                            } else {
                                <$t>::from_le_bytes(a) as f64
                            }
                        }
                        None => f64::NAN,
                    };
                    [g(o[0]), g(o[1]), g(o[2])]
                })
                .collect()
        };
    }
    let out = match kinds[0] {
        ScalarKind::F32 => tri!(f32, 4),
        ScalarKind::F64 => tri!(f64, 8),
        _ => return None,
    };
    for i in idx {
        done[i] = true;
    }
    Some(out)
}

/// Decodes one property of every fixed-size record in `body`.
fn column(body: &[u8], rec: usize, off: usize, k: ScalarKind, big: bool) -> Vec<f64> {
    macro_rules! col {
        ($t:ty, $n:expr) => {
            body.chunks_exact(rec)
                .map(|r| match r.get(off..off + $n) {
                    Some(b) => {
                        let a: [u8; $n] = b.try_into().unwrap_or([0u8; $n]);
                        if big {
                            <$t>::from_be_bytes(a) as f64
                        } else {
                            <$t>::from_le_bytes(a) as f64
                        }
                    }
                    None => f64::NAN,
                })
                .collect()
        };
    }
    match k {
        ScalarKind::F32 => col!(f32, 4),
        ScalarKind::F64 => col!(f64, 8),
        _ => body
            .chunks_exact(rec)
            .map(|r| {
                r.get(off..off + k.size())
                    .map_or(f64::NAN, |b| decode(b, k, big))
            })
            .collect(),
    }
}

fn read_faces<S: Source>(
    el: &Element,
    n: usize,
    src: &mut S,
    n_vertices: Option<u64>,
    surplus: &mut Surplus,
) -> Result<Faces, IoError> {
    let idx_prop = el
        .props
        .iter()
        .position(|p| matches!(p, Property::List { name, .. } if is_vertex_indices(name)))
        .ok_or_else(|| {
            IoError::parse(
                FORMAT,
                src.path(),
                Location::Line(el.line),
                "element face has no list property vertex_indices / vertex_index",
            )
        })?;
    if let Some(Property::List { item, .. }) = el.props.get(idx_prop) {
        if !is_integer(*item) {
            return Err(IoError::parse(
                FORMAT,
                src.path(),
                Location::Line(el.line),
                "face vertex indices must have an integer type",
            ));
        }
    }
    let label_prop = el.props.iter().position(
        |p| matches!(p, Property::Scalar { name, kind } if name == "label" && is_integer(*kind)),
    );
    let limit = n_vertices.unwrap_or(u32::MAX as u64 + 1);
    let mut tris = Vec::with_capacity(n);
    let mut labels = label_prop.map(|_| Vec::with_capacity(n));
    let mut poly: Vec<u32> = Vec::with_capacity(8);
    let mut max_index: Option<u32> = None;
    for r in 0..n {
        poly.clear();
        let mut label = 0u32;
        for (pi, p) in el.props.iter().enumerate() {
            let what = || format!("face {r}, property {}", p.name());
            if pi == idx_prop {
                if let Property::List { count, item, .. } = p {
                    let len = src.list_len(*count, &what)?;
                    for _ in 0..len {
                        let v = src.scalar(*item, &what)?;
                        if v < 0.0 || v >= limit as f64 {
                            return Err(src.error(format!(
                                "face {r}: vertex index {v} out of range ({limit} vertices)"
                            )));
                        }
                        poly.push(v as u32);
                    }
                }
            } else if Some(pi) == label_prop {
                if let Property::Scalar { kind, .. } = p {
                    let v = src.scalar(*kind, &what)?;
                    label = if v < 0.0 { u32::MAX } else { v as u32 };
                }
            } else {
                src.skip_property(p, &what)?;
            }
        }
        surplus.end_record(src);
        if let Some(&m) = poly.iter().max() {
            max_index = Some(max_index.map_or(m, |o: u32| o.max(m)));
        }
        // polygons cut as zig-zag strips; fewer than 3 corners yields nothing
        let added = crate::polygon::triangulate_polygon(&poly, &mut tris);
        if let Some(l) = &mut labels {
            l.extend(std::iter::repeat_n(label, added));
        }
    }
    Ok(Faces {
        tris,
        labels,
        max_index,
    })
}

fn read_grid<S: Source>(
    el: &Element,
    n: usize,
    src: &mut S,
    surplus: &mut Surplus,
) -> Result<Grid, IoError> {
    let list = el
        .props
        .iter()
        .position(|p| matches!(p, Property::List { .. }))
        .ok_or_else(|| {
            IoError::parse(
                FORMAT,
                src.path(),
                Location::Line(el.line),
                "range_grid has no list property",
            )
        })?;
    let mut pixels = Vec::with_capacity(n);
    for r in 0..n {
        let mut px = None;
        for (pi, p) in el.props.iter().enumerate() {
            let what = || format!("range_grid {r}");
            match p {
                Property::List { count, item, .. } if pi == list => {
                    let len = src.list_len(*count, &what)?;
                    for j in 0..len {
                        let v = src.scalar(*item, &what)?;
                        if v < 0.0 || v.fract() != 0.0 || v > u32::MAX as f64 {
                            return Err(src.error(format!("range_grid {r}: bad vertex index {v}")));
                        }
                        if j == 0 {
                            px = Some(v as u32);
                        }
                    }
                }
                other => src.skip_property(other, &what)?,
            }
        }
        surplus.end_record(src);
        pixels.push(px);
    }
    Ok(Grid {
        pixels,
        line: el.line,
    })
}

/// Vertex attributes resolved from the columns.
struct Attributes {
    points: Vec<Point3<f64>>,
    normals: Option<Vec<Vector3<f64>>>,
    /// Normal columns with their kinds, for range images (kept as scalars there).
    normal_fields: Vec<ScalarField>,
    colors: Option<Vec<Rgba>>,
    labels: Option<(ScalarKind, Vec<u32>)>,
    scalars: Vec<ScalarField>,
}

const NORMAL_NAMES: [[&str; 2]; 3] = [["nx", "normal_x"], ["ny", "normal_y"], ["nz", "normal_z"]];
const COLOR_NAMES: [[&str; 2]; 4] = [
    ["red", "diffuse_red"],
    ["green", "diffuse_green"],
    ["blue", "diffuse_blue"],
    ["alpha", "diffuse_alpha"],
];

fn attributes(
    v: VertexTable,
    path: &Path,
    want_normal_fields: bool,
) -> Result<Attributes, IoError> {
    let VertexTable {
        el,
        mut cols,
        xyz,
        nxyz,
    } = v;
    let find = |names: &[&str]| {
        el.props.iter().position(
            |p| matches!(p, Property::Scalar { name, .. } if names.contains(&name.as_str())),
        )
    };
    let kind_of = |i: usize| match el.props.get(i) {
        Some(Property::Scalar { kind, .. }) => *kind,
        _ => ScalarKind::F64,
    };
    let (Some(ix), Some(iy), Some(iz)) = (find(&["x"]), find(&["y"]), find(&["z"])) else {
        return Err(IoError::parse(
            FORMAT,
            path,
            Location::Line(el.line),
            "element vertex lacks one of the scalar properties x, y, z",
        ));
    };
    let mut used = vec![false; el.props.len()];
    let take = |i: usize, cols: &mut Vec<Vec<f64>>, used: &mut Vec<bool>| {
        used[i] = true;
        std::mem::take(&mut cols[i])
    };
    let points: Vec<Point3<f64>> = match xyz {
        Some(p) => {
            for i in [ix, iy, iz] {
                used[i] = true;
            }
            p
        }
        None => {
            let (xs, ys, zs) = (
                take(ix, &mut cols, &mut used),
                take(iy, &mut cols, &mut used),
                take(iz, &mut cols, &mut used),
            );
            xs.iter()
                .zip(&ys)
                .zip(&zs)
                .map(|((&x, &y), &z)| Point3::new(x, y, z))
                .collect()
        }
    };

    let normal_idx = [
        find(&NORMAL_NAMES[0]),
        find(&NORMAL_NAMES[1]),
        find(&NORMAL_NAMES[2]),
    ];
    let mut normals = None;
    let mut normal_fields = Vec::new();
    if let ([Some(a), Some(b), Some(c)], Some(raw)) = (normal_idx, nxyz) {
        for (k, i) in [a, b, c].into_iter().enumerate() {
            used[i] = true;
            if want_normal_fields {
                normal_fields.push(ScalarField {
                    name: el.props[i].name().to_string(),
                    kind: kind_of(i),
                    values: raw.iter().map(|v| v[k]).collect(),
                });
            }
        }
        normals = Some(raw.into_iter().map(unit_normal).collect());
    } else if let [Some(a), Some(b), Some(c)] = normal_idx {
        for i in [a, b, c] {
            let name = el.props[i].name().to_string();
            normal_fields.push(ScalarField {
                name,
                kind: kind_of(i),
                values: take(i, &mut cols, &mut used),
            });
        }
        normals = Some(
            normal_fields[0]
                .values
                .iter()
                .zip(&normal_fields[1].values)
                .zip(&normal_fields[2].values)
                .map(|((&x, &y), &z)| unit_normal(Vector3::new(x, y, z)))
                .collect(),
        );
    }

    let color_idx: Vec<Option<usize>> = COLOR_NAMES.iter().map(|n| find(n)).collect();
    let mut colors = None;
    if color_idx[..3].iter().any(Option::is_some) {
        let n = points.len();
        let mut c: Vec<Rgba> = vec![[0, 0, 0, 255]; n];
        for (ch, idx) in color_idx.iter().enumerate() {
            if let Some(i) = *idx {
                let k = kind_of(i);
                let vals = take(i, &mut cols, &mut used);
                for (dst, v) in c.iter_mut().zip(vals) {
                    dst[ch] = to_u8(v, k);
                }
            }
        }
        colors = Some(c);
    }

    let mut labels = None;
    if let Some(i) = find(&["label"]) {
        let k = kind_of(i);
        let unsigned = matches!(k, ScalarKind::U8 | ScalarKind::U16 | ScalarKind::U32);
        // `int label` (what marr and Open3D write) is a label array when no value is
        // negative; with negatives (say -1 for "unlabelled") it stays a scalar field.
        let signed_non_negative = matches!(k, ScalarKind::I8 | ScalarKind::I16 | ScalarKind::I32)
            && cols[i].iter().all(|&v| v >= 0.0);
        if unsigned || signed_non_negative {
            let vals = take(i, &mut cols, &mut used);
            labels = Some((k, vals.into_iter().map(|v| v as u32).collect()));
        }
    }

    let mut scalars = Vec::new();
    for (i, p) in el.props.iter().enumerate() {
        if let Property::Scalar { name, kind } = p {
            if !used[i] {
                used[i] = true;
                scalars.push(ScalarField {
                    name: name.clone(),
                    kind: *kind,
                    values: std::mem::take(&mut cols[i]),
                });
            }
        }
    }
    Ok(Attributes {
        points,
        normals,
        normal_fields,
        colors,
        labels,
        scalars,
    })
}

/// Normalises a normal read from a file; zero or non-finite normals become NaN.
///
/// Normals already unit to 1e-12 (in squared norm) are kept bit for bit, so double-precision
/// files round-trip exactly; others (float files, or the UWA files with |n| ~ 4-6) are scaled.
fn unit_normal(n: Vector3<f64>) -> Vector3<f64> {
    let n2 = n.norm_squared();
    if (n2 - 1.0).abs() <= 1e-12 {
        n
    } else if n2 > 0.0 && n2.is_finite() {
        n / n2.sqrt()
    } else {
        Vector3::repeat(f64::NAN)
    }
}

fn to_u8(v: f64, k: ScalarKind) -> u8 {
    let v = match k {
        ScalarKind::F32 | ScalarKind::F64 => v * 255.0,
        ScalarKind::U16 => v / 257.0,
        _ => v,
    };
    if v.is_nan() {
        0
    } else {
        v.round().clamp(0.0, 255.0) as u8
    }
}

fn assemble(
    h: &Header,
    vertex: Option<VertexTable>,
    faces: Option<Faces>,
    grid: Option<Grid>,
    path: &Path,
) -> Result<Geometry, IoError> {
    let Some(vertex) = vertex else {
        if faces.is_none() && grid.is_none() {
            return Err(IoError::parse(
                FORMAT,
                path,
                Location::File,
                "no element vertex",
            ));
        }
        return Err(IoError::parse(
            FORMAT,
            path,
            Location::File,
            "faces or range_grid without element vertex",
        ));
    };
    let a = attributes(vertex, path, grid.is_some())?;
    let nv = a.points.len();
    if let Some(g) = grid {
        return range_image(h, a, g, path).map(Geometry::Range);
    }
    if let Some(f) = faces {
        if let Some(m) = f.max_index.filter(|&m| m as usize >= nv) {
            return Err(IoError::parse(
                FORMAT,
                path,
                Location::File,
                format!("face vertex index {m} out of range ({nv} vertices)"),
            ));
        }
        let mut scalars = a.scalars;
        if let Some((kind, l)) = a.labels {
            scalars.insert(
                0,
                ScalarField {
                    name: "label".into(),
                    kind,
                    values: l.into_iter().map(f64::from).collect(),
                },
            );
        }
        return Ok(Geometry::Mesh(TriangleMesh {
            vertices: a.points,
            faces: f.tris,
            vertex_normals: a.normals,
            vertex_colors: a.colors,
            face_labels: f.labels,
            vertex_scalars: scalars,
        }));
    }
    Ok(Geometry::Cloud(PointCloud {
        points: a.points,
        normals: a.normals,
        colors: a.colors,
        labels: a.labels.map(|(_, l)| l),
        scalars: a.scalars,
        viewpoint: None,
        pixel_of_point: None,
    }))
}

/// Builds the range image of a Stanford raw scan.
///
/// The grid is stored bottom row first (file row 0 holds the smallest y, checked on
/// bun000.ply: mean y 0.036 m in the lowest populated file row, 0.188 m in the highest), so
/// image row `r` is file row `num_rows - 1 - r`: row index grows downward, towards smaller y.
fn range_image(h: &Header, a: Attributes, g: Grid, path: &Path) -> Result<RangeImage, IoError> {
    let loc = Location::Line(g.line);
    let (Some(w), Some(hh)) = (h.obj_info_usize("num_cols"), h.obj_info_usize("num_rows")) else {
        return Err(IoError::parse(
            FORMAT,
            path,
            loc,
            "range_grid without obj_info num_cols / num_rows",
        ));
    };
    if w.checked_mul(hh) != Some(g.pixels.len()) {
        return Err(IoError::parse(
            FORMAT,
            path,
            loc,
            format!(
                "range_grid has {} entries, but num_cols x num_rows = {w} x {hh}",
                g.pixels.len()
            ),
        ));
    }
    let description = h.obj_info.join("\n");
    let mut img = RangeImage::new(w, hh, SensorModel::Scanner { description });
    let nv = a.points.len();
    let n = w * hh;
    let mut src_of_pixel: Vec<Option<usize>> = vec![None; n];
    for (k, px) in g.pixels.iter().enumerate() {
        if let Some(v) = *px {
            let v = v as usize;
            if v >= nv {
                return Err(IoError::parse(
                    FORMAT,
                    path,
                    loc,
                    format!("range_grid entry {k}: vertex {v} out of range ({nv} vertices)"),
                ));
            }
            let (file_row, col) = (k / w, k % w);
            let i = (hh - 1 - file_row) * w + col;
            src_of_pixel[i] = Some(v);
        }
    }
    for (i, s) in src_of_pixel.iter().enumerate() {
        if let Some(v) = *s {
            img.points[i] = a.points[v];
            img.valid[i] = true;
        }
    }
    if let Some(c) = &a.colors {
        img.colors = Some(
            src_of_pixel
                .iter()
                .map(|s| s.map_or([0, 0, 0, 0], |v| c[v]))
                .collect(),
        );
    }
    if let Some((_, l)) = &a.labels {
        img.labels = Some(src_of_pixel.iter().map(|s| s.map_or(0, |v| l[v])).collect());
    }
    // range images have no normal array: normals travel as scalar fields
    for f in a.normal_fields.into_iter().chain(a.scalars) {
        let values = src_of_pixel
            .iter()
            .map(|s| s.map_or(f64::NAN, |v| f.values[v]))
            .collect();
        img.scalars.push(ScalarField {
            name: f.name,
            kind: f.kind,
            values,
        });
    }
    Ok(img)
}
