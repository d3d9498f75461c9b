//! STEP (ISO 10303-21) import of B-rep faces and their surfaces, in metres.
//!
//! **In:** the bytes of a `.step` / `.stp` file (AP203 / AP214 / AP242 B-rep).
//! **Out:** a [`StepModel`]: the file's length unit and every `ADVANCED_FACE` with its
//! surface ([`StepSurface`]: plane, cylinder, cone, sphere, torus, B-spline with raw data, or
//! the name of anything else), its `same_sense` flag and its boundary loops
//! ([`StepLoop`], edges with their curves and end points). All lengths are converted to
//! metres from the unit the file declares (`SI_UNIT` with a prefix such as `.MILLI.`, or a
//! `CONVERSION_BASED_UNIT` such as `'INCH'` with its factor); plane angles to radians.
//!
//! **Why by hand.** `truck-stepio` 0.3 was evaluated first. It does load both test files
//! (`featuretype.STEP`: 1 shell, 96 face surfaces, 49 planes, 46 cylinders, 1 B-spline
//! surface; the ABC sample: 3 shells, 43 faces, 20 planes, 23 cylinders), but
//! `Table::from_step` returns an `Option` — no line or entity number when a file is
//! broken — it reads no length unit (the INCH factor would need a second parser anyway),
//! and it pulls `ruststep`, `chrono` and the `truck` modelling stack into `marr-io`. The
//! exchange structure itself is small (ISO 10303-21 §5–§10: tokens, simple and complex
//! instances, typed parameters), so a strict single-pass parser with typed errors carrying
//! the line and entity number is written here ([`parse_exchange`]), and the handful of
//! geometry entities marr needs are resolved from it.
//!
//! **Robustness.** List nesting is bounded ([`parse::MAX_DEPTH`]); B-spline knot
//! multiplicities are checked against the control-point count before the knot vector is
//! expanded, so a file claiming a multiplicity of 10^18 is an error, not an allocation.
//! Every reference is looked up; a dangling one is [`StepError::DanglingReference`].
//!
//! # Example
//! ```no_run
//! let model = marr_io::step::read_step_path("part.step".as_ref()).unwrap();
//! println!("unit {} m, {} faces", model.unit_m, model.faces.len());
//! ```

pub mod parse;
mod resolve;

pub use parse::{parse_exchange, Entity, ExchangeFile, Param, Record};

use nalgebra::{Point3, Unit, Vector3};
use std::path::{Path, PathBuf};

/// Errors from reading a STEP file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StepError {
    /// The file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The exchange structure is malformed.
    #[error("{}: STEP line {line}: {message}", path.display())]
    Syntax {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What was expected and found.
        message: String,
    },
    /// An entity refers to an entity number that the file does not define.
    #[error("{}: STEP line {line}: #{entity} refers to #{target}, which is not defined", path.display())]
    DanglingReference {
        /// The file.
        path: PathBuf,
        /// The referring entity.
        entity: u64,
        /// Its line.
        line: usize,
        /// The missing entity number.
        target: u64,
    },
    /// An entity's parameters do not match its type.
    #[error("{}: STEP line {line}: #{entity} {name}: {message}", path.display())]
    BadEntity {
        /// The file.
        path: PathBuf,
        /// The entity number.
        entity: u64,
        /// Its line.
        line: usize,
        /// Its type name.
        name: String,
        /// What is wrong.
        message: String,
    },
    /// The length unit is missing a factor or several contexts disagree.
    #[error("{}: STEP: length unit: {message}", path.display())]
    Unit {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

impl StepError {
    /// The 1-based line the error refers to, if any.
    pub fn line(&self) -> Option<usize> {
        match self {
            StepError::Syntax { line, .. }
            | StepError::DanglingReference { line, .. }
            | StepError::BadEntity { line, .. } => Some(*line),
            _ => None,
        }
    }
}

impl From<StepError> for crate::IoError {
    fn from(e: StepError) -> Self {
        match e {
            StepError::Io { path, source } => crate::IoError::Io { path, source },
            other => {
                let location = other
                    .line()
                    .map_or(crate::Location::File, crate::Location::Line);
                let path = match &other {
                    StepError::Syntax { path, .. }
                    | StepError::DanglingReference { path, .. }
                    | StepError::BadEntity { path, .. }
                    | StepError::Unit { path, .. }
                    | StepError::Io { path, .. } => path.clone(),
                };
                crate::IoError::Parse {
                    format: "STEP",
                    path,
                    location,
                    message: other.to_string(),
                }
            }
        }
    }
}

/// A right-handed frame (`AXIS2_PLACEMENT_3D`): origin and orthonormal axes, in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    /// Origin (metres).
    pub location: Point3<f64>,
    /// The z axis (plane normal, cylinder / cone / torus axis).
    pub axis: Unit<Vector3<f64>>,
    /// The x axis, orthogonal to `axis` (the file's `ref_direction` made orthogonal).
    pub ref_direction: Unit<Vector3<f64>>,
}

impl Placement {
    /// The y axis, `axis x ref_direction`.
    pub fn y_axis(&self) -> Unit<Vector3<f64>> {
        Unit::new_normalize(self.axis.cross(&self.ref_direction))
    }
}

/// Raw data of a (possibly rational) tensor-product B-spline surface.
#[derive(Debug, Clone, PartialEq)]
pub struct BSplineSurfaceData {
    /// Degree in u.
    pub u_degree: usize,
    /// Degree in v.
    pub v_degree: usize,
    /// Number of control points along u (rows).
    pub u_count: usize,
    /// Number of control points along v (columns).
    pub v_count: usize,
    /// Control points, row-major: index `i * v_count + j` for u index `i`, v index `j`
    /// (metres).
    pub control_points: Vec<Point3<f64>>,
    /// Weights in the same order for a rational surface.
    pub weights: Option<Vec<f64>>,
    /// The u knot vector with multiplicities expanded (`u_count + u_degree + 1` values).
    pub u_knots: Vec<f64>,
    /// The v knot vector with multiplicities expanded (`v_count + v_degree + 1` values).
    pub v_knots: Vec<f64>,
    /// `u_closed` flag.
    pub u_closed: bool,
    /// `v_closed` flag.
    pub v_closed: bool,
    /// The surface form enum (`UNSPECIFIED`, `PLANE_SURF`, ...).
    pub form: String,
}

impl BSplineSurfaceData {
    /// The surface as a validated [`marr_geom::nurbs::NurbsSurface`] (weights 1 when the
    /// file gives none; same row-major control-point order).
    ///
    /// # Errors
    /// [`marr_geom::GeomError`] when the knot vectors, counts or weights are invalid.
    pub fn to_nurbs(&self) -> Result<marr_geom::nurbs::NurbsSurface, marr_geom::GeomError> {
        let weights = self
            .weights
            .clone()
            .unwrap_or_else(|| vec![1.0; self.control_points.len()]);
        marr_geom::nurbs::NurbsSurface::try_new(
            self.u_degree,
            self.v_degree,
            self.u_knots.clone(),
            self.v_knots.clone(),
            self.control_points.clone(),
            weights,
        )
    }
}

/// The geometry of a face.
#[derive(Debug, Clone, PartialEq)]
pub enum StepSurface {
    /// `PLANE`: normal `placement.axis` through `placement.location`.
    Plane {
        /// The frame.
        placement: Placement,
    },
    /// `CYLINDRICAL_SURFACE` about `placement.axis`.
    Cylinder {
        /// The frame.
        placement: Placement,
        /// Radius (metres).
        radius: f64,
    },
    /// `CONICAL_SURFACE`: radius `radius` in the plane z = 0 of the frame, opening by
    /// `semi_angle` towards +z.
    Cone {
        /// The frame.
        placement: Placement,
        /// Radius at the placement (metres).
        radius: f64,
        /// Half opening angle (radians).
        semi_angle: f64,
    },
    /// `SPHERICAL_SURFACE` centred at `placement.location`.
    Sphere {
        /// The frame.
        placement: Placement,
        /// Radius (metres).
        radius: f64,
    },
    /// `TOROIDAL_SURFACE` about `placement.axis`.
    Torus {
        /// The frame.
        placement: Placement,
        /// Distance of the tube centre from the axis (metres).
        major_radius: f64,
        /// Tube radius (metres).
        minor_radius: f64,
    },
    /// `B_SPLINE_SURFACE_WITH_KNOTS`, rational or not.
    BSpline(Box<BSplineSurfaceData>),
    /// Any other surface type (offset, swept, ...), by entity name.
    Other {
        /// The entity type name.
        name: String,
    },
}

impl StepSurface {
    /// Short type name: `plane`, `cylinder`, `cone`, `sphere`, `torus`, `bspline`, or the
    /// entity name.
    pub fn kind_name(&self) -> &str {
        match self {
            StepSurface::Plane { .. } => "plane",
            StepSurface::Cylinder { .. } => "cylinder",
            StepSurface::Cone { .. } => "cone",
            StepSurface::Sphere { .. } => "sphere",
            StepSurface::Torus { .. } => "torus",
            StepSurface::BSpline(_) => "bspline",
            StepSurface::Other { name } => name,
        }
    }
}

/// The geometry of an edge.
#[derive(Debug, Clone, PartialEq)]
pub enum StepCurve {
    /// `LINE`: the straight segment between the edge's vertices.
    Line,
    /// `CIRCLE` in the frame's xy plane, counter-clockwise about `placement.axis`.
    Circle {
        /// The frame.
        placement: Placement,
        /// Radius (metres).
        radius: f64,
    },
    /// `ELLIPSE`, `semi_axis_1` along `ref_direction`.
    Ellipse {
        /// The frame.
        placement: Placement,
        /// Semi axis along x (metres).
        semi_axis_1: f64,
        /// Semi axis along y (metres).
        semi_axis_2: f64,
    },
    /// `B_SPLINE_CURVE_WITH_KNOTS`, rational or not (metres).
    BSpline(Box<marr_geom::nurbs::NurbsCurve>),
    /// Anything else (surface curves, polylines, ...), by entity name; sampled as the
    /// chord between the vertices.
    Other {
        /// The entity type name.
        name: String,
    },
}

/// One oriented edge of a face boundary.
#[derive(Debug, Clone, PartialEq)]
pub struct StepEdge {
    /// The `EDGE_CURVE` entity number.
    pub id: u64,
    /// The edge curve's start vertex (metres).
    pub start: Point3<f64>,
    /// The edge curve's end vertex (metres).
    pub end: Point3<f64>,
    /// The curve.
    pub curve: StepCurve,
    /// `EDGE_CURVE.same_sense`: the curve's direction runs from `start` to `end`.
    pub same_sense: bool,
    /// `ORIENTED_EDGE.orientation`: the loop traverses the edge from `start` to `end`.
    pub orientation: bool,
}

/// One boundary loop of a face.
#[derive(Debug, Clone, PartialEq)]
pub struct StepLoop {
    /// `FACE_OUTER_BOUND` rather than `FACE_BOUND`.
    pub outer: bool,
    /// The bound's orientation flag.
    pub orientation: bool,
    /// The edges in loop order (empty for a `VERTEX_LOOP`).
    pub edges: Vec<StepEdge>,
    /// The vertex of a `VERTEX_LOOP` (metres).
    pub vertex: Option<Point3<f64>>,
}

impl StepLoop {
    /// The loop as a closed polyline (first point not repeated), circles and ellipses
    /// sampled every `max_angle` radians or finer, other curves as chords.
    pub fn polyline(&self, max_angle: f64) -> Vec<Point3<f64>> {
        let step = if max_angle.is_finite() && max_angle > 1e-3 {
            max_angle
        } else {
            0.1
        };
        let mut out = Vec::new();
        if let Some(v) = self.vertex {
            out.push(v);
        }
        for e in &self.edges {
            let mut pts = e.sample(step);
            if !e.orientation {
                pts.reverse();
            }
            // Drop the last point: it is the next edge's first.
            pts.pop();
            out.extend(pts);
        }
        out
    }
}

impl StepEdge {
    /// Points from `start` to `end` along the curve (both included).
    pub fn sample(&self, max_angle: f64) -> Vec<Point3<f64>> {
        let conic = match &self.curve {
            StepCurve::Circle { placement, radius } => Some((placement, *radius, *radius)),
            StepCurve::Ellipse {
                placement,
                semi_axis_1,
                semi_axis_2,
            } => Some((placement, *semi_axis_1, *semi_axis_2)),
            _ => None,
        };
        if let StepCurve::BSpline(c) = &self.curve {
            return sample_bspline_edge(c, &self.start, &self.end);
        }
        let Some((pl, a, b)) = conic else {
            return vec![self.start, self.end];
        };
        let angle_of = |p: &Point3<f64>| {
            let d = p - pl.location;
            (d.dot(&pl.y_axis()) / b.max(1e-300)).atan2(d.dot(&pl.ref_direction) / a.max(1e-300))
        };
        let t0 = angle_of(&self.start);
        let t1 = angle_of(&self.end);
        let tau = std::f64::consts::TAU;
        // The curve runs counter-clockwise; same_sense false means the edge runs against it.
        let mut sweep = if self.same_sense { t1 - t0 } else { t0 - t1 };
        sweep = sweep.rem_euclid(tau);
        if sweep < 1e-9 {
            sweep = tau; // closed edge: a full turn
        }
        let n = ((sweep / max_angle).ceil() as usize).clamp(1, 10_000);
        let sign = if self.same_sense { 1.0 } else { -1.0 };
        let mut out = Vec::with_capacity(n + 1);
        out.push(self.start);
        for k in 1..n {
            let t = t0 + sign * sweep * k as f64 / n as f64;
            out.push(
                pl.location
                    + pl.ref_direction.into_inner() * (a * t.cos())
                    + pl.y_axis().into_inner() * (b * t.sin()),
            );
        }
        out.push(self.end);
        out
    }
}

/// Points of a B-spline edge from `start` to `end`: the curve parameters of the two
/// vertices are found on a 400-sample grid, and 64 samples are taken between them.
fn sample_bspline_edge(
    c: &marr_geom::nurbs::NurbsCurve,
    start: &Point3<f64>,
    end: &Point3<f64>,
) -> Vec<Point3<f64>> {
    const GRID: usize = 400;
    const OUT: usize = 64;
    let [t0, t1] = c.domain();
    let nearest = |p: &Point3<f64>| {
        (0..=GRID)
            .map(|k| t0 + (t1 - t0) * k as f64 / GRID as f64)
            .min_by(|a, b| (c.eval(*a) - p).norm().total_cmp(&(c.eval(*b) - p).norm()))
            .unwrap_or(t0)
    };
    let (a, b) = (nearest(start), nearest(end));
    let mut out = Vec::with_capacity(OUT + 1);
    out.push(*start);
    for k in 1..OUT {
        out.push(c.eval(a + (b - a) * k as f64 / OUT as f64));
    }
    out.push(*end);
    out
}

/// One `ADVANCED_FACE`.
#[derive(Debug, Clone, PartialEq)]
pub struct StepFace {
    /// The face's entity number `#n`.
    pub id: u64,
    /// The line of its definition.
    pub line: usize,
    /// The entity number of its surface.
    pub surface_id: u64,
    /// Its surface (metres).
    pub surface: StepSurface,
    /// `same_sense`: the face normal agrees with the surface normal.
    pub same_sense: bool,
    /// Boundary loops.
    pub bounds: Vec<StepLoop>,
}

/// The B-rep faces of a STEP file.
#[derive(Debug, Clone, PartialEq)]
pub struct StepModel {
    /// Metres per file length unit (0.0254 for INCH, 0.001 for MILLI METRE).
    pub unit_m: f64,
    /// The unit's name as declared (`INCH`, `MILLI METRE`, `METRE`), `None` when the file
    /// declares no length unit (metres assumed).
    pub unit_name: Option<String>,
    /// `FILE_SCHEMA` names.
    pub schemas: Vec<String>,
    /// Every `ADVANCED_FACE` in entity-number order, converted to metres.
    pub faces: Vec<StepFace>,
}

/// Reads the B-rep faces from the bytes of a STEP file.
///
/// # Errors
/// [`StepError`] for malformed syntax, dangling references, entities with wrong
/// parameters, or inconsistent length units; never panics.
pub fn read_step(bytes: &[u8], path: &Path) -> Result<StepModel, StepError> {
    let file = parse_exchange(bytes, path)?;
    resolve::model(&file, path)
}

/// Reads the B-rep faces of a STEP file on disk.
///
/// # Errors
/// [`StepError::Io`] when the file cannot be read (also for a pipe or device that holds
/// binary data or does not end within the default read limit, 4 GiB), else as
/// [`read_step`].
pub fn read_step_path(path: &Path) -> Result<StepModel, StepError> {
    let bytes =
        crate::format::read_text_input(path, crate::DEFAULT_MAX_MEMORY_BYTES).map_err(|e| {
            StepError::Io {
                path: path.to_path_buf(),
                source: e.into_std(),
            }
        })?;
    read_step(&bytes, path)
}
