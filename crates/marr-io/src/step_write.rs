//! STEP (ISO 10303-21, AP214 `AUTOMOTIVE_DESIGN`) export of an open shell of B-rep faces.
//!
//! **In:** a [`StepShell`]: vertices (metres), edges with their curves ([`StepCurveOut`]:
//! line, circle, polyline, B-spline) between two vertices, and faces
//! ([`StepFaceOut`]) on a plane, cylinder, cone, sphere or B-spline surface
//! ([`StepSurfaceOut`]) bounded by loops of oriented edges. **Out:** the text of a STEP
//! file: the AP214 product structure, a `MANIFOLD_SURFACE_SHAPE_REPRESENTATION` holding a
//! `SHELL_BASED_SURFACE_MODEL` of one `OPEN_SHELL` (a range image sees one side of a part,
//! so the shell is open) of `ADVANCED_FACE`s bounded by `EDGE_LOOP`s of `ORIENTED_EDGE`s
//! on `EDGE_CURVE`s with `VERTEX_POINT`s, and a representation context with the length
//! unit ([`StepLengthUnit`]: metre, or millimetre as `SI_UNIT(.MILLI.,.METRE.)`), the
//! plane angle in radians and a distance uncertainty.
//!
//! The shell types live in `marr_geom::shell` (re-exported here under their writer-side
//! names). The writer knows nothing of segmentation: `marr_segment::shell` converts a
//! `marr_segment::brep::Brep` into a [`StepShell`], and surface fitting can pass
//! `marr_geom::nurbs::NurbsSurface` faces through [`StepSurfaceOut::BSpline`].
//!
//! Checked by reading the output back with [`crate::step::read_step`] and by loading it into
//! OpenCASCADE (`tests/step_write_occ.rs`).
//!
//! # Written by hand
//! The exchange structure is plain text with numbered entities; no Rust crate writes AP214
//! B-reps without pulling a whole modelling kernel (`truck-stepio`).

use crate::error::IoError;
use nalgebra::{Point3, Unit, UnitVector3, Vector3};
use std::fmt::Write as _;
use std::io::Write;
use std::path::Path;

/// Length unit of the written file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StepLengthUnit {
    /// `SI_UNIT($,.METRE.)`.
    Metre,
    /// `SI_UNIT(.MILLI.,.METRE.)` (what CAD systems usually expect).
    #[default]
    Millimetre,
}

impl StepLengthUnit {
    fn per_metre(self) -> f64 {
        match self {
            StepLengthUnit::Metre => 1.0,
            StepLengthUnit::Millimetre => 1000.0,
        }
    }
}

/// The B-rep shell types moved to `marr_geom::shell`; their writer-side names stay.
pub use marr_geom::shell::{
    EdgeCurve as StepCurveOut, FaceBound as StepBoundOut, FaceSurface as StepSurfaceOut,
    OrientedEdge as StepOrientedEdge, Pcurve as StepPcurveOut, Shell as StepShell,
    ShellEdge as StepEdgeOut, ShellFace as StepFaceOut,
};

/// Options of [`write_step_shell`].
#[derive(Debug, Clone, PartialEq)]
pub struct StepWriteOptions {
    /// Length unit of the file.
    pub unit: StepLengthUnit,
    /// `FILE_NAME` time stamp (ISO 8601); fixed by default so output is reproducible.
    pub timestamp: String,
    /// Distance uncertainty written to the context (metres).
    pub uncertainty_m: f64,
}

impl Default for StepWriteOptions {
    fn default() -> Self {
        Self {
            unit: StepLengthUnit::Millimetre,
            timestamp: "2026-01-01T00:00:00".into(),
            uncertainty_m: 1e-6,
        }
    }
}

fn invalid(path: &Path, what: impl Into<String>) -> IoError {
    IoError::CannotWrite {
        format: "STEP",
        path: path.to_path_buf(),
        what: what.into(),
    }
}

fn finite(p: &Point3<f64>) -> bool {
    p.x.is_finite() && p.y.is_finite() && p.z.is_finite()
}

/// Checks indices, finiteness, radii and loop connectivity.
fn validate(shell: &StepShell, path: &Path) -> Result<(), IoError> {
    for (i, v) in shell.vertices.iter().enumerate() {
        if !finite(v) {
            return Err(invalid(
                path,
                format!("vertex {i} with a non-finite coordinate"),
            ));
        }
    }
    let nv = shell.vertices.len();
    for (i, e) in shell.edges.iter().enumerate() {
        if e.start >= nv || e.end >= nv {
            return Err(invalid(
                path,
                format!("edge {i} refers to vertex {} of {nv}", e.start.max(e.end)),
            ));
        }
        match &e.curve {
            StepCurveOut::Line if e.start == e.end => {
                return Err(invalid(
                    path,
                    format!("edge {i}: a line needs two vertices"),
                ))
            }
            StepCurveOut::Circle { center, radius, .. }
                if !(finite(center) && *radius > 0.0 && radius.is_finite()) =>
            {
                return Err(invalid(path, format!("edge {i}: circle radius {radius}")))
            }
            StepCurveOut::Polyline(p) if p.len() < 2 || !p.iter().all(finite) => {
                return Err(invalid(
                    path,
                    format!(
                        "edge {i}: polyline of {} points (need >= 2, finite)",
                        p.len()
                    ),
                ))
            }
            _ => {}
        }
    }
    let ne = shell.edges.len();
    for (k, pc) in shell.pcurves.iter().enumerate() {
        let points = match shell.edges.get(pc.edge).map(|e| &e.curve) {
            Some(StepCurveOut::Polyline(p)) => p.len(),
            Some(_) => {
                return Err(invalid(
                    path,
                    format!("pcurve {k}: edge {} is not a polyline", pc.edge),
                ))
            }
            None => {
                return Err(invalid(
                    path,
                    format!("pcurve {k}: edge {} of {ne}", pc.edge),
                ))
            }
        };
        if pc.face >= shell.faces.len() {
            return Err(invalid(
                path,
                format!("pcurve {k}: face {} of {}", pc.face, shell.faces.len()),
            ));
        }
        if pc.uv.len() != points || !pc.uv.iter().flatten().all(|x| x.is_finite()) {
            return Err(invalid(
                path,
                format!(
                    "pcurve {k}: {} finite (u, v) points needed for edge {}, got {}",
                    points,
                    pc.edge,
                    pc.uv.len()
                ),
            ));
        }
    }
    for (fi, f) in shell.faces.iter().enumerate() {
        let ok = match &f.surface {
            StepSurfaceOut::Plane { origin, .. } => finite(origin),
            StepSurfaceOut::Cylinder { origin, radius, .. } => {
                finite(origin) && *radius > 0.0 && radius.is_finite()
            }
            StepSurfaceOut::Cone {
                origin,
                radius,
                semi_angle,
                ..
            } => {
                finite(origin)
                    && *radius >= 0.0
                    && radius.is_finite()
                    && *semi_angle > 0.0
                    && *semi_angle < std::f64::consts::FRAC_PI_2
            }
            StepSurfaceOut::Sphere { center, radius, .. } => {
                finite(center) && *radius > 0.0 && radius.is_finite()
            }
            StepSurfaceOut::BSpline(_) => true,
        };
        if !ok {
            return Err(invalid(
                path,
                format!("face {fi}: invalid surface parameters"),
            ));
        }
        if f.bounds.is_empty() {
            return Err(invalid(path, format!("face {fi} has no boundary loop")));
        }
        for (bi, b) in f.bounds.iter().enumerate() {
            if b.edges.is_empty() {
                return Err(invalid(path, format!("face {fi} loop {bi} is empty")));
            }
            let ends = |oe: &StepOrientedEdge| -> Result<(usize, usize), IoError> {
                let e = shell.edges.get(oe.edge).ok_or_else(|| {
                    invalid(
                        path,
                        format!("face {fi} loop {bi}: edge {} of {ne}", oe.edge),
                    )
                })?;
                Ok(if oe.forward {
                    (e.start, e.end)
                } else {
                    (e.end, e.start)
                })
            };
            for k in 0..b.edges.len() {
                let (_, end) = ends(&b.edges[k])?;
                let (start, _) = ends(&b.edges[(k + 1) % b.edges.len()])?;
                if end != start {
                    return Err(invalid(
                        path,
                        format!(
                            "face {fi} loop {bi}: edge {} ends at vertex {end} but the next starts at {start}",
                            b.edges[k].edge
                        ),
                    ));
                }
            }
        }
    }
    Ok(())
}

/// Entity numbering and text buffer.
struct Out {
    text: String,
    next: u64,
    scale: f64,
}

fn real(x: f64) -> String {
    // STEP reals need a decimal point; `{:?}` gives the shortest exact form ("1.0", "1e-5").
    let s = format!("{x:?}");
    if s.contains('e') {
        let (m, e) = s.split_once('e').unwrap_or((&s, "0"));
        let m = if m.contains('.') {
            m.to_string()
        } else {
            format!("{m}.")
        };
        format!("{m}E{e}")
    } else if s.contains('.') {
        s
    } else {
        format!("{s}.")
    }
}

impl Out {
    fn add(&mut self, body: impl AsRef<str>) -> u64 {
        let id = self.next;
        self.next += 1;
        let _ = writeln!(self.text, "#{id}={};", body.as_ref());
        id
    }
    fn point(&mut self, p: &Point3<f64>) -> u64 {
        let s = self.scale;
        self.add(format!(
            "CARTESIAN_POINT('',({},{},{}))",
            real(p.x * s),
            real(p.y * s),
            real(p.z * s)
        ))
    }
    fn direction(&mut self, d: &Vector3<f64>) -> u64 {
        self.add(format!(
            "DIRECTION('',({},{},{}))",
            real(d.x),
            real(d.y),
            real(d.z)
        ))
    }
    fn placement(&mut self, origin: &Point3<f64>, axis: &UnitVector3<f64>) -> u64 {
        self.placement_ref(origin, axis, None)
    }
    fn placement_ref(
        &mut self,
        origin: &Point3<f64>,
        axis: &UnitVector3<f64>,
        ref_direction: Option<&UnitVector3<f64>>,
    ) -> u64 {
        let refd = ref_direction
            .and_then(|r| (r.into_inner() - axis.into_inner() * r.dot(axis)).try_normalize(1e-9))
            .unwrap_or_else(|| perpendicular(axis));
        let o = self.point(origin);
        let a = self.direction(axis);
        let r = self.direction(&refd);
        self.add(format!("AXIS2_PLACEMENT_3D('',#{o},#{a},#{r})"))
    }
    fn length(&self, x: f64) -> String {
        real(x * self.scale)
    }
    fn refs(ids: &[u64]) -> String {
        ids.iter()
            .map(|i| format!("#{i}"))
            .collect::<Vec<_>>()
            .join(",")
    }
}

/// A unit vector perpendicular to `axis` (the reference direction of placements).
fn perpendicular(axis: &UnitVector3<f64>) -> Vector3<f64> {
    let a = if axis.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let r = a - axis.into_inner() * a.dot(axis);
    r.normalize()
}

/// Knot vector with multiplicities collapsed: `(multiplicities, distinct knots)`.
fn collapse_knots(knots: &[f64]) -> (Vec<usize>, Vec<f64>) {
    let mut mults = Vec::new();
    let mut vals: Vec<f64> = Vec::new();
    for &k in knots {
        match vals.last() {
            Some(&v) if v == k => {
                if let Some(m) = mults.last_mut() {
                    *m += 1;
                }
            }
            _ => {
                vals.push(k);
                mults.push(1);
            }
        }
    }
    (mults, vals)
}

fn ints(v: &[usize]) -> String {
    v.iter()
        .map(|x| x.to_string())
        .collect::<Vec<_>>()
        .join(",")
}

fn reals(v: &[f64]) -> String {
    v.iter().map(|x| real(*x)).collect::<Vec<_>>().join(",")
}

fn curve_entity(o: &mut Out, e: &StepEdgeOut, verts: &[Point3<f64>]) -> u64 {
    match &e.curve {
        StepCurveOut::Line => {
            let (a, b) = (verts[e.start], verts[e.end]);
            let d = b - a;
            let len = d.norm();
            let dir = if len > 0.0 { d / len } else { Vector3::x() };
            let p = o.point(&a);
            let di = o.direction(&dir);
            let v = o.add(format!("VECTOR('',#{di},{})", o.length(len.max(1e-9))));
            o.add(format!("LINE('',#{p},#{v})"))
        }
        StepCurveOut::Circle {
            center,
            normal,
            radius,
        } => {
            let ax = o.placement(center, normal);
            o.add(format!("CIRCLE('',#{ax},{})", o.length(*radius)))
        }
        StepCurveOut::Polyline(pts) => {
            let ids: Vec<u64> = pts.iter().map(|p| o.point(p)).collect();
            o.add(format!("POLYLINE('',({}))", Out::refs(&ids)))
        }
        StepCurveOut::BSpline(c) => {
            let ids: Vec<u64> = c.control().iter().map(|p| o.point(p)).collect();
            let (m, k) = collapse_knots(c.knots());
            let rational = c.weights().iter().any(|w| (w - 1.0).abs() > 1e-15);
            if rational {
                o.add(format!(
                    "(BOUNDED_CURVE() B_SPLINE_CURVE({},({}),.UNSPECIFIED.,.F.,.F.) \
                     B_SPLINE_CURVE_WITH_KNOTS(({}),({}),.UNSPECIFIED.) CURVE() \
                     GEOMETRIC_REPRESENTATION_ITEM() RATIONAL_B_SPLINE_CURVE(({})) \
                     REPRESENTATION_ITEM(''))",
                    c.degree(),
                    Out::refs(&ids),
                    ints(&m),
                    reals(&k),
                    reals(c.weights())
                ))
            } else {
                o.add(format!(
                    "B_SPLINE_CURVE_WITH_KNOTS('',{},({}),.UNSPECIFIED.,.F.,.F.,({}),({}),.UNSPECIFIED.)",
                    c.degree(),
                    Out::refs(&ids),
                    ints(&m),
                    reals(&k)
                ))
            }
        }
    }
}

fn surface_entity(o: &mut Out, s: &StepSurfaceOut) -> u64 {
    match s {
        StepSurfaceOut::Plane { origin, normal } => {
            let ax = o.placement(origin, normal);
            o.add(format!("PLANE('',#{ax})"))
        }
        StepSurfaceOut::Cylinder {
            origin,
            axis,
            radius,
            ref_direction,
        } => {
            let ax = o.placement_ref(origin, axis, ref_direction.as_ref());
            o.add(format!(
                "CYLINDRICAL_SURFACE('',#{ax},{})",
                o.length(*radius)
            ))
        }
        StepSurfaceOut::Cone {
            origin,
            axis,
            radius,
            semi_angle,
            ref_direction,
        } => {
            let ax = o.placement_ref(origin, axis, ref_direction.as_ref());
            o.add(format!(
                "CONICAL_SURFACE('',#{ax},{},{})",
                o.length(*radius),
                real(*semi_angle)
            ))
        }
        StepSurfaceOut::Sphere {
            center,
            radius,
            axis,
            ref_direction,
        } => {
            let ax = o.placement_ref(
                center,
                &axis.unwrap_or_else(Vector3::z_axis),
                ref_direction.as_ref(),
            );
            o.add(format!("SPHERICAL_SURFACE('',#{ax},{})", o.length(*radius)))
        }
        StepSurfaceOut::BSpline(n) => {
            let (cu, cv) = (n.count_u(), n.count_v());
            let mut rows = Vec::with_capacity(cu);
            for i in 0..cu {
                let ids: Vec<u64> = (0..cv)
                    .map(|j| {
                        let p = n.control()[i * cv + j];
                        o.point(&p)
                    })
                    .collect();
                rows.push(format!("({})", Out::refs(&ids)));
            }
            let (mu, ku) = collapse_knots(n.knots_u());
            let (mv, kv) = collapse_knots(n.knots_v());
            let rational = n.weights().iter().any(|w| (w - 1.0).abs() > 1e-15);
            if rational {
                let wrows: Vec<String> = (0..cu)
                    .map(|i| format!("({})", reals(&n.weights()[i * cv..(i + 1) * cv])))
                    .collect();
                o.add(format!(
                    "(BOUNDED_SURFACE() B_SPLINE_SURFACE({},{},({}),.UNSPECIFIED.,.F.,.F.,.F.) \
                     B_SPLINE_SURFACE_WITH_KNOTS(({}),({}),({}),({}),.UNSPECIFIED.) \
                     GEOMETRIC_REPRESENTATION_ITEM() RATIONAL_B_SPLINE_SURFACE(({})) \
                     REPRESENTATION_ITEM('') SURFACE())",
                    n.degree_u(),
                    n.degree_v(),
                    rows.join(","),
                    ints(&mu),
                    ints(&mv),
                    reals(&ku),
                    reals(&kv),
                    wrows.join(",")
                ))
            } else {
                o.add(format!(
                    "B_SPLINE_SURFACE_WITH_KNOTS('',{},{},({}),.UNSPECIFIED.,.F.,.F.,.F.,({}),({}),({}),({}),.UNSPECIFIED.)",
                    n.degree_u(),
                    n.degree_v(),
                    rows.join(","),
                    ints(&mu),
                    ints(&mv),
                    reals(&ku),
                    reals(&kv)
                ))
            }
        }
    }
}

fn escape(s: &str) -> String {
    s.chars()
        .filter(|c| c.is_ascii() && !c.is_ascii_control())
        .collect::<String>()
        .replace('\'', "''")
}

/// The STEP text of `shell` (module docs).
///
/// # Errors
/// [`IoError::CannotWrite`] (naming `path`) when an index is out of range, a coordinate is
/// not finite, a radius or angle is invalid, a face has no loop or a loop is not closed.
pub fn step_shell_to_string(
    shell: &StepShell,
    opts: &StepWriteOptions,
    path: &Path,
) -> Result<String, IoError> {
    validate(shell, path)?;
    let file_name = path
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "model.step".into());
    let name = if shell.name.is_empty() {
        "marr".to_string()
    } else {
        escape(&shell.name)
    };
    let mut o = Out {
        text: String::new(),
        next: 1,
        scale: opts.unit.per_metre(),
    };
    let app = o.add("APPLICATION_CONTEXT('core data for automotive mechanical design processes')");
    o.add(format!(
        "APPLICATION_PROTOCOL_DEFINITION('international standard','automotive_design',2000,#{app})"
    ));
    let pc = o.add(format!("PRODUCT_CONTEXT('',#{app},'mechanical')"));
    let pdc = o.add(format!(
        "PRODUCT_DEFINITION_CONTEXT('part definition',#{app},'design')"
    ));
    let prod = o.add(format!("PRODUCT('{name}','{name}','',(#{pc}))"));
    o.add(format!(
        "PRODUCT_RELATED_PRODUCT_CATEGORY('part',$,(#{prod}))"
    ));
    let pdf = o.add(format!("PRODUCT_DEFINITION_FORMATION('','',#{prod})"));
    let pd = o.add(format!("PRODUCT_DEFINITION('design','',#{pdf},#{pdc})"));
    let pds = o.add(format!("PRODUCT_DEFINITION_SHAPE('','',#{pd})"));
    let unit = match opts.unit {
        StepLengthUnit::Metre => o.add("(LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT($,.METRE.))"),
        StepLengthUnit::Millimetre => {
            o.add("(LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT(.MILLI.,.METRE.))")
        }
    };
    let rad = o.add("(NAMED_UNIT(*) PLANE_ANGLE_UNIT() SI_UNIT($,.RADIAN.))");
    let sr = o.add("(NAMED_UNIT(*) SI_UNIT($,.STERADIAN.) SOLID_ANGLE_UNIT())");
    let unc = o.add(format!(
        "UNCERTAINTY_MEASURE_WITH_UNIT(LENGTH_MEASURE({}),#{unit},'distance_accuracy_value','confusion accuracy')",
        real(opts.uncertainty_m * o.scale)
    ));
    let ctx = o.add(format!(
        "(GEOMETRIC_REPRESENTATION_CONTEXT(3) GLOBAL_UNCERTAINTY_ASSIGNED_CONTEXT((#{unc})) \
         GLOBAL_UNIT_ASSIGNED_CONTEXT((#{unit},#{rad},#{sr})) REPRESENTATION_CONTEXT('Context #1','3D Context with UNIT and UNCERTAINTY'))"
    ));
    // Vertices.
    let vids: Vec<u64> = shell
        .vertices
        .iter()
        .map(|v| {
            let p = o.point(v);
            o.add(format!("VERTEX_POINT('',#{p})"))
        })
        .collect();
    // Surfaces first: pcurves refer to them.
    let sids: Vec<u64> = shell
        .faces
        .iter()
        .map(|f| surface_entity(&mut o, &f.surface))
        .collect();
    let ctx2d = if shell.pcurves.is_empty() {
        0
    } else {
        o.add(
            "(GEOMETRIC_REPRESENTATION_CONTEXT(2) PARAMETRIC_REPRESENTATION_CONTEXT() \
             REPRESENTATION_CONTEXT('2D SPACE',''))",
        )
    };
    // Edges.
    let eids: Vec<u64> = shell
        .edges
        .iter()
        .enumerate()
        .map(|(k, e)| {
            let mut c = curve_entity(&mut o, e, &shell.vertices);
            let pcs: Vec<u64> = shell
                .pcurves
                .iter()
                .filter(|pc| pc.edge == k)
                .map(|pc| {
                    let ids: Vec<u64> = pc
                        .uv
                        .iter()
                        .map(|q| {
                            o.add(format!(
                                "CARTESIAN_POINT('',({},{}))",
                                real(q[0]),
                                real(q[1])
                            ))
                        })
                        .collect();
                    let pl = o.add(format!("POLYLINE('',({}))", Out::refs(&ids)));
                    let rep = o.add(format!("DEFINITIONAL_REPRESENTATION('',(#{pl}),#{ctx2d})"));
                    o.add(format!("PCURVE('',#{},#{rep})", sids[pc.face]))
                })
                .collect();
            if !pcs.is_empty() {
                c = o.add(format!(
                    "SURFACE_CURVE('',#{c},({}),.PCURVE_S1.)",
                    Out::refs(&pcs)
                ));
            }
            o.add(format!(
                "EDGE_CURVE('',#{},#{},#{c},.T.)",
                vids[e.start], vids[e.end]
            ))
        })
        .collect();
    // Faces.
    let mut fids = Vec::with_capacity(shell.faces.len());
    for (f, &s) in shell.faces.iter().zip(&sids) {
        let mut bids = Vec::with_capacity(f.bounds.len());
        for b in &f.bounds {
            let oes: Vec<u64> = b
                .edges
                .iter()
                .map(|oe| {
                    let flag = if oe.forward { ".T." } else { ".F." };
                    o.add(format!("ORIENTED_EDGE('',*,*,#{},{flag})", eids[oe.edge]))
                })
                .collect();
            let lp = o.add(format!("EDGE_LOOP('',({}))", Out::refs(&oes)));
            let kind = if b.outer {
                "FACE_OUTER_BOUND"
            } else {
                "FACE_BOUND"
            };
            bids.push(o.add(format!("{kind}('',#{lp},.T.)")));
        }
        let flag = if f.same_sense { ".T." } else { ".F." };
        fids.push(o.add(format!(
            "ADVANCED_FACE('',({}),#{s},{flag})",
            Out::refs(&bids)
        )));
    }
    let shell_id = o.add(format!("OPEN_SHELL('',({}))", Out::refs(&fids)));
    let model = o.add(format!("SHELL_BASED_SURFACE_MODEL('',(#{shell_id}))"));
    let origin = o.placement(&Point3::origin(), &Unit::new_normalize(Vector3::z()));
    let rep = o.add(format!(
        "MANIFOLD_SURFACE_SHAPE_REPRESENTATION('{name}',(#{origin},#{model}),#{ctx})"
    ));
    o.add(format!("SHAPE_DEFINITION_REPRESENTATION(#{pds},#{rep})"));
    let mut text = String::with_capacity(o.text.len() + 1024);
    text.push_str("ISO-10303-21;\nHEADER;\n");
    let _ = writeln!(
        text,
        "FILE_DESCRIPTION(('marr B-rep from a range image'),'2;1');"
    );
    let _ = writeln!(
        text,
        "FILE_NAME('{}','{}',('marr'),(''),'marr','marr','');",
        escape(&file_name),
        escape(&opts.timestamp)
    );
    text.push_str(
        "FILE_SCHEMA(('AUTOMOTIVE_DESIGN { 1 0 10303 214 1 1 1 1 }'));\nENDSEC;\nDATA;\n",
    );
    text.push_str(&o.text);
    text.push_str("ENDSEC;\nEND-ISO-10303-21;\n");
    Ok(text)
}

/// Writes `shell` as STEP to `out` (`path` names the file in errors and `FILE_NAME`).
///
/// # Errors
/// As [`step_shell_to_string`], and [`IoError::Io`] when writing fails.
///
/// # Example
/// ```
/// use marr_io::step_write::*;
/// use nalgebra::{Point3, Vector3};
/// let shell = StepShell {
///     name: "square".into(),
///     vertices: vec![
///         Point3::new(0.0, 0.0, 0.0),
///         Point3::new(0.01, 0.0, 0.0),
///         Point3::new(0.01, 0.01, 0.0),
///         Point3::new(0.0, 0.01, 0.0),
///     ],
///     edges: (0..4)
///         .map(|i| StepEdgeOut { start: i, end: (i + 1) % 4, curve: StepCurveOut::Line })
///         .collect(),
///     faces: vec![StepFaceOut {
///         surface: StepSurfaceOut::Plane { origin: Point3::origin(), normal: Vector3::z_axis() },
///         bounds: vec![StepBoundOut {
///             outer: true,
///             edges: (0..4).map(|edge| StepOrientedEdge { edge, forward: true }).collect(),
///         }],
///         same_sense: true,
///     }],
///     pcurves: Vec::new(),
/// };
/// let path = std::path::Path::new("square.step");
/// let text = step_shell_to_string(&shell, &StepWriteOptions::default(), path).unwrap();
/// let model = marr_io::step::read_step(text.as_bytes(), path).unwrap();
/// assert_eq!(model.faces.len(), 1);
/// assert!((model.unit_m - 0.001).abs() < 1e-15);
/// ```
pub fn write_step_shell(
    shell: &StepShell,
    opts: &StepWriteOptions,
    out: &mut dyn Write,
    path: &Path,
) -> Result<(), IoError> {
    let text = step_shell_to_string(shell, opts, path)?;
    out.write_all(text.as_bytes())
        .map_err(|source| IoError::Io {
            path: path.to_path_buf(),
            source,
        })
}
