//! The ABC dataset's `*_features_*.yml` ground truth (Koch et al., CVPR 2019): the
//! parametric surfaces and curves of a CAD model, converted from millimetres to metres.
//!
//! **In:** the YAML text. **Out:** [`AbcFeatures`]: [`AbcSurface`]s (plane, cylinder, cone,
//! sphere, torus, B-spline, ...; frame, radius, implicit coefficients) and [`AbcCurve`]s
//! (line, circle, B-spline, ...; `sharp` flag). **Next:** label a mesh of the part by its
//! surfaces (`marr_sim::cad_labels`) or check fitted primitives against them.
//!
//! **Units.** The YAML is in millimetres; every length here is in metres (`/ 1000`).
//! Implicit coefficients are converted so that the equation still holds for points in
//! metres: a plane `[a, b, c, d]` (`a x + b y + c z + d = 0`) keeps its normal and divides
//! `d` by 1000; a quadric `[A11, A22, A33, A12, A13, A23, b1, b2, b3, c]`
//! (`x^T A x + 2 b.x + c = 0`, the order checked on the sample's first cylinder) keeps `A`,
//! divides `b` by 1000 and `c` by 10^6. B-spline poles are scaled; knots are parameters and
//! kept as stored (for the sample's degree-1 curves they are arc lengths in millimetres).
//!
//! **Not kept.** `vert_indices`, `vert_parameters` and `face_indices` refer to the dataset's
//! `.obj` mesh, which is not the STL triangulation shipped with the sample; they are
//! skipped (their counts are kept in [`AbcSurface::obj_face_count`]).
//!
//! Parsing is `serde_norway`'s; YAML errors carry their line.

use crate::{IoError, Location};
use nalgebra::{Point3, Vector3};
use serde::Deserialize;
use std::path::Path;

const FORMAT: &str = "ABC features YAML";
const M_PER_MM: f64 = 1e-3;

/// The type of an ABC surface.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum AbcSurfaceKind {
    /// A plane.
    Plane,
    /// A circular cylinder.
    Cylinder,
    /// A circular cone.
    Cone,
    /// A sphere.
    Sphere,
    /// A torus.
    Torus,
    /// A B-spline surface.
    BSpline,
    /// A surface of revolution.
    Revolution,
    /// A surface of extrusion.
    Extrusion,
    /// Anything else, by the YAML's type name.
    Other(String),
}

impl AbcSurfaceKind {
    fn parse(s: &str) -> Self {
        match s {
            "Plane" => Self::Plane,
            "Cylinder" => Self::Cylinder,
            "Cone" => Self::Cone,
            "Sphere" => Self::Sphere,
            "Torus" => Self::Torus,
            "BSpline" => Self::BSpline,
            "Revolution" => Self::Revolution,
            "Extrusion" => Self::Extrusion,
            other => Self::Other(other.to_string()),
        }
    }
}

/// The type of an ABC curve.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum AbcCurveKind {
    /// A straight line.
    Line,
    /// A circle.
    Circle,
    /// An ellipse.
    Ellipse,
    /// A B-spline curve.
    BSpline,
    /// Anything else, by the YAML's type name.
    Other(String),
}

impl AbcCurveKind {
    fn parse(s: &str) -> Self {
        match s {
            "Line" => Self::Line,
            "Circle" => Self::Circle,
            "Ellipse" => Self::Ellipse,
            "BSpline" => Self::BSpline,
            other => Self::Other(other.to_string()),
        }
    }
}

/// One ground-truth surface, in metres.
#[derive(Debug, Clone, PartialEq)]
pub struct AbcSurface {
    /// The surface type.
    pub kind: AbcSurfaceKind,
    /// Frame origin: a point of a plane, a point of a cylinder's axis, a cone's or sphere's
    /// or torus' centre (metres).
    pub location: Option<Point3<f64>>,
    /// Frame x axis.
    pub x_axis: Option<Vector3<f64>>,
    /// Frame y axis.
    pub y_axis: Option<Vector3<f64>>,
    /// Frame z axis: plane normal, cylinder / cone / torus axis.
    pub z_axis: Option<Vector3<f64>>,
    /// Radius of a cylinder, sphere or cone (at `location`) (metres).
    pub radius: Option<f64>,
    /// A cone's half angle (radians).
    pub angle: Option<f64>,
    /// A torus' major radius (metres).
    pub max_radius: Option<f64>,
    /// A torus' minor radius (metres).
    pub min_radius: Option<f64>,
    /// Implicit coefficients converted to metres (see the module doc): 4 for a plane,
    /// 10 for a quadric.
    pub coefficients: Vec<f64>,
    /// Number of `.obj` faces the dataset assigns to the surface (indices not kept).
    pub obj_face_count: usize,
}

/// One ground-truth curve, in metres.
#[derive(Debug, Clone, PartialEq)]
pub struct AbcCurve {
    /// The curve type.
    pub kind: AbcCurveKind,
    /// True for a sharp (feature) edge.
    pub sharp: bool,
    /// A point of a line, a circle's centre (metres).
    pub location: Option<Point3<f64>>,
    /// A line's unit direction.
    pub direction: Option<Vector3<f64>>,
    /// A circle's radius (metres).
    pub radius: Option<f64>,
    /// Frame x axis (circles, ellipses).
    pub x_axis: Option<Vector3<f64>>,
    /// Frame y axis.
    pub y_axis: Option<Vector3<f64>>,
    /// Frame z axis (the circle's normal).
    pub z_axis: Option<Vector3<f64>>,
    /// B-spline degree.
    pub degree: Option<usize>,
    /// B-spline knot vector as stored.
    pub knots: Vec<f64>,
    /// B-spline control points (metres).
    pub poles: Vec<Point3<f64>>,
    /// B-spline weights.
    pub weights: Vec<f64>,
    /// B-spline: closed.
    pub closed: Option<bool>,
    /// B-spline: rational.
    pub rational: Option<bool>,
}

/// The features file of one ABC model.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct AbcFeatures {
    /// The surfaces, in file order (label `i + 1` is `surfaces[i]`).
    pub surfaces: Vec<AbcSurface>,
    /// The curves, in file order.
    pub curves: Vec<AbcCurve>,
}

#[derive(Deserialize)]
struct RawFile {
    #[serde(default)]
    surfaces: Vec<RawSurface>,
    #[serde(default)]
    curves: Vec<RawCurve>,
}

#[derive(Deserialize)]
struct RawSurface {
    #[serde(rename = "type")]
    kind: String,
    location: Option<Vec<f64>>,
    x_axis: Option<Vec<f64>>,
    y_axis: Option<Vec<f64>>,
    z_axis: Option<Vec<f64>>,
    radius: Option<f64>,
    angle: Option<f64>,
    max_radius: Option<f64>,
    min_radius: Option<f64>,
    #[serde(default)]
    coefficients: Vec<f64>,
    #[serde(default)]
    face_indices: Vec<serde::de::IgnoredAny>,
}

#[derive(Deserialize)]
struct RawCurve {
    #[serde(rename = "type")]
    kind: String,
    #[serde(default)]
    sharp: bool,
    location: Option<Vec<f64>>,
    direction: Option<Vec<f64>>,
    radius: Option<f64>,
    x_axis: Option<Vec<f64>>,
    y_axis: Option<Vec<f64>>,
    z_axis: Option<Vec<f64>>,
    degree: Option<usize>,
    #[serde(default)]
    knots: Vec<f64>,
    #[serde(default)]
    poles: Vec<Vec<f64>>,
    #[serde(default)]
    weights: Vec<f64>,
    closed: Option<bool>,
    rational: Option<bool>,
}

fn vec3(v: &Option<Vec<f64>>, what: &str, path: &Path) -> Result<Option<Vector3<f64>>, IoError> {
    match v {
        None => Ok(None),
        Some(v) if v.len() == 3 && v.iter().all(|x| x.is_finite()) => {
            Ok(Some(Vector3::new(v[0], v[1], v[2])))
        }
        Some(v) => Err(IoError::parse(
            FORMAT,
            path,
            Location::File,
            format!(
                "{what} has {} components, expected 3 finite numbers",
                v.len()
            ),
        )),
    }
}

fn point_m(v: &Option<Vec<f64>>, what: &str, path: &Path) -> Result<Option<Point3<f64>>, IoError> {
    Ok(vec3(v, what, path)?.map(|v| Point3::from(v * M_PER_MM)))
}

fn coefficients_m(kind: &AbcSurfaceKind, c: &[f64]) -> Vec<f64> {
    let mut out = c.to_vec();
    match (kind, c.len()) {
        (AbcSurfaceKind::Plane, 4) => out[3] *= M_PER_MM,
        (_, 10) => {
            for b in &mut out[6..9] {
                *b *= M_PER_MM;
            }
            out[9] *= M_PER_MM * M_PER_MM;
        }
        _ => {}
    }
    out
}

/// Parses the text of an ABC `*_features_*.yml` file.
///
/// # Errors
/// [`IoError::Parse`] with the YAML line for malformed YAML or a missing `type`; with
/// [`Location::File`] for a vector that is not three finite numbers.
pub fn read_features(bytes: &[u8], path: &Path) -> Result<AbcFeatures, IoError> {
    let raw: RawFile = serde_norway::from_slice(bytes).map_err(|e| {
        let location = e
            .location()
            .map_or(Location::File, |l| Location::Line(l.line()));
        IoError::parse(FORMAT, path, location, e.to_string())
    })?;
    let mut surfaces = Vec::with_capacity(raw.surfaces.len());
    for s in &raw.surfaces {
        let kind = AbcSurfaceKind::parse(&s.kind);
        let mm = |v: Option<f64>| v.map(|v| v * M_PER_MM);
        surfaces.push(AbcSurface {
            location: point_m(&s.location, "location", path)?,
            x_axis: vec3(&s.x_axis, "x_axis", path)?,
            y_axis: vec3(&s.y_axis, "y_axis", path)?,
            z_axis: vec3(&s.z_axis, "z_axis", path)?,
            radius: mm(s.radius),
            angle: s.angle,
            max_radius: mm(s.max_radius),
            min_radius: mm(s.min_radius),
            coefficients: coefficients_m(&kind, &s.coefficients),
            obj_face_count: s.face_indices.len(),
            kind,
        });
    }
    let mut curves = Vec::with_capacity(raw.curves.len());
    for c in &raw.curves {
        let kind = AbcCurveKind::parse(&c.kind);
        let mut poles = Vec::with_capacity(c.poles.len());
        for p in &c.poles {
            if let Some(p) = point_m(&Some(p.clone()), "pole", path)? {
                poles.push(p);
            }
        }
        curves.push(AbcCurve {
            sharp: c.sharp,
            location: point_m(&c.location, "location", path)?,
            direction: vec3(&c.direction, "direction", path)?,
            radius: c.radius.map(|r| r * M_PER_MM),
            x_axis: vec3(&c.x_axis, "x_axis", path)?,
            y_axis: vec3(&c.y_axis, "y_axis", path)?,
            z_axis: vec3(&c.z_axis, "z_axis", path)?,
            degree: c.degree,
            knots: c.knots.clone(),
            poles,
            weights: c.weights.clone(),
            closed: c.closed,
            rational: c.rational,
            kind,
        });
    }
    Ok(AbcFeatures { surfaces, curves })
}

/// Reads an ABC `*_features_*.yml` file.
///
/// # Errors
/// [`IoError::Io`] when the file cannot be read; [`IoError::UnknownFormat`] or
/// [`IoError::StreamTooLong`] for a pipe or device that holds binary data or does not end
/// within the default read limit (4 GiB); else as [`read_features`].
///
/// # Example
/// ```no_run
/// let f = marr_io::abc::read_features_path("model_features_000.yml".as_ref()).unwrap();
/// println!("{} surfaces, {} curves", f.surfaces.len(), f.curves.len());
/// ```
pub fn read_features_path(path: &Path) -> Result<AbcFeatures, IoError> {
    let bytes = crate::format::read_text_input(path, crate::DEFAULT_MAX_MEMORY_BYTES)
        .map_err(|e| e.into_io_error(path))?;
    read_features(&bytes, path)
}
