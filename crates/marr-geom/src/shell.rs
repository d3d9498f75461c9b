//! B-rep topology: an open [`Shell`] of faces on surfaces, bounded by loops of oriented
//! edges over curves between vertices, with optional parameter-space curves (pcurves).
//!
//! **In:** whatever builds a boundary representation: `marr-segment` (the B-rep of a
//! segmented range image), `marr-surface` (a trimmed NURBS fit). **Out:** the shell
//! `marr-io` writes as STEP (`marr_io::step_write`) and IGES. All lengths are metres, angles
//! radians, points in the frame of the data they were built from (the sensor frame of a
//! range image, the world frame of a merged model).
//!
//! The surfaces are those AP214 and IGES name elementary (plane, cylinder, cone, sphere)
//! plus B-splines; curves are lines, circles, polylines and B-splines. A range image sees
//! one side of a part, so the shell is open.

use crate::nurbs::{NurbsCurve, NurbsSurface};
use nalgebra::{Point3, UnitVector3};

/// The geometry of an edge (metres).
#[derive(Debug, Clone, PartialEq)]
pub enum EdgeCurve {
    /// The straight line through the edge's two vertices (`LINE`).
    Line,
    /// A circle (`CIRCLE`), counter-clockwise about `normal`; the edge runs from its start
    /// vertex to its end vertex counter-clockwise (a closed edge when they are the same).
    Circle {
        /// Centre (metres).
        center: Point3<f64>,
        /// Normal of the circle's plane.
        normal: UnitVector3<f64>,
        /// Radius (metres, > 0).
        radius: f64,
    },
    /// A polyline through these points (`POLYLINE`; first and last should be the
    /// vertices; at least 2 points).
    Polyline(Vec<Point3<f64>>),
    /// A B-spline curve (`B_SPLINE_CURVE_WITH_KNOTS`, rational when any weight differs
    /// from 1).
    BSpline(NurbsCurve),
}

/// One edge between two vertices (indices into [`Shell::vertices`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ShellEdge {
    /// Start vertex.
    pub start: usize,
    /// End vertex.
    pub end: usize,
    /// The curve.
    pub curve: EdgeCurve,
}

/// The geometry of a face (metres, radians).
#[derive(Debug, Clone, PartialEq)]
pub enum FaceSurface {
    /// `PLANE` through `origin` with normal `normal`.
    Plane {
        /// A point of the plane.
        origin: Point3<f64>,
        /// Normal.
        normal: UnitVector3<f64>,
    },
    /// `CYLINDRICAL_SURFACE` about the line through `origin` along `axis`.
    Cylinder {
        /// A point of the axis.
        origin: Point3<f64>,
        /// Axis.
        axis: UnitVector3<f64>,
        /// Radius (> 0).
        radius: f64,
        /// Reference direction of the placement (where the angle `u = 0` lies; made
        /// perpendicular to the axis); `None`: any perpendicular. Put it opposite the face so
        /// the face does not straddle the seam.
        ref_direction: Option<UnitVector3<f64>>,
    },
    /// `CONICAL_SURFACE`: radius `radius` in the plane through `origin` normal to `axis`,
    /// opening by `semi_angle` toward `+axis` (the apex is at
    /// `origin - axis * radius / tan(semi_angle)`).
    Cone {
        /// Centre of the reference circle.
        origin: Point3<f64>,
        /// Axis.
        axis: UnitVector3<f64>,
        /// Radius of the reference circle (>= 0).
        radius: f64,
        /// Half opening angle (radians, in (0, pi/2)).
        semi_angle: f64,
        /// Reference direction (as for [`FaceSurface::Cylinder`]).
        ref_direction: Option<UnitVector3<f64>>,
    },
    /// `SPHERICAL_SURFACE`.
    Sphere {
        /// Centre.
        center: Point3<f64>,
        /// Radius (> 0).
        radius: f64,
        /// Polar axis of the placement (`None`: `+z`). Put it perpendicular to the face's
        /// mean normal so neither pole lies on the face.
        axis: Option<UnitVector3<f64>>,
        /// Reference direction (as for [`FaceSurface::Cylinder`]).
        ref_direction: Option<UnitVector3<f64>>,
    },
    /// `B_SPLINE_SURFACE_WITH_KNOTS` (rational when any weight differs from 1).
    BSpline(NurbsSurface),
}

/// An edge of a loop, traversed forward (start to end) or backward.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OrientedEdge {
    /// Index into [`Shell::edges`].
    pub edge: usize,
    /// `true`: the loop runs from the edge's start to its end.
    pub forward: bool,
}

/// One boundary loop of a face.
#[derive(Debug, Clone, PartialEq)]
pub struct FaceBound {
    /// `FACE_OUTER_BOUND` (the first bound of a face normally is).
    pub outer: bool,
    /// The edges in loop order; consecutive edges must share a vertex.
    pub edges: Vec<OrientedEdge>,
}

/// One face.
#[derive(Debug, Clone, PartialEq)]
pub struct ShellFace {
    /// The surface.
    pub surface: FaceSurface,
    /// The boundary loops.
    pub bounds: Vec<FaceBound>,
    /// `ADVANCED_FACE.same_sense`: the face normal agrees with the surface normal.
    pub same_sense: bool,
}

/// The parameter-space image of a polyline edge on one face's surface (a `PCURVE` of a
/// `SURFACE_CURVE`). Without it a CAD kernel has to project the 3-D polyline onto the
/// surface itself, which OpenCASCADE gets badly wrong for long loops on a B-spline surface
/// (a bun000 fit came back with 2.3 times the area of the untrimmed surface).
#[derive(Debug, Clone, PartialEq)]
pub struct Pcurve {
    /// Index into [`Shell::edges`]; the edge's curve must be a
    /// [`EdgeCurve::Polyline`] with as many points as `uv`.
    pub edge: usize,
    /// Index into [`Shell::faces`]: the face whose surface `uv` lies on.
    pub face: usize,
    /// `(u, v)` of each polyline point on the face's surface (the same parameterisation:
    /// both polylines run through their points at parameters 0, 1, 2, ...).
    pub uv: Vec<[f64; 2]>,
}

/// An open shell to write.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Shell {
    /// Product name.
    pub name: String,
    /// Vertices (metres).
    pub vertices: Vec<Point3<f64>>,
    /// Edges.
    pub edges: Vec<ShellEdge>,
    /// Faces.
    pub faces: Vec<ShellFace>,
    /// Parameter-space curves of edges on faces (written with the edge's 3-D curve as a
    /// `SURFACE_CURVE`); edges without one are written as their bare 3-D curve.
    pub pcurves: Vec<Pcurve>,
}
