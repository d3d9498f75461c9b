//! Ground-truth surface labels for real CAD meshes: each triangle takes the label of the
//! exact surface that fits it.
//!
//! **In:** a [`TriangleMesh`] in metres and a list of [`LabelSurface`]s — analytic
//! surfaces ([`SurfaceKind`], shared with [`crate::parts`]) or NURBS patches, optionally
//! with the boundary loops of their B-rep face — built from an ABC features file
//! ([`surfaces_from_abc`]) or a STEP B-rep ([`surfaces_from_step`]). **Out:** a
//! [`LabelReport`]: a 1-based label per triangle (`surfaces[label - 1]`), its residual and
//! the triangles that fit no surface within the tolerance. [`label_mesh_by_surfaces`]
//! does the work; the mesh's `face_labels` can be set from [`LabelReport::labels`].
//!
//! **Residual.** For a triangle and a surface, the largest of the four distances from the
//! triangle's three corners and its centroid to the surface (planes and cylinders extended
//! without bound; NURBS by Newton closest point from the nearest of a grid of samples).
//! The centroid catches a triangle whose corners lie on a cylinder but which cuts across it
//! as a chord.
//!
//! **Choice and ties.** The candidates are the surfaces whose residual is within
//! [`LabelParams::tolerance`] of the smallest residual. When several qualify — coplanar faces of a B-rep, a thin
//! triangle along the tangent line of a fillet, coincident surfaces of different bodies —
//! surfaces with boundary loops are tested for containing the centroid
//! ([`LabelSurface::contains`]: point in polygon in the plane for planes; the angular and
//! axial span of the loops for cylinders; the loops' bounding box otherwise), and the
//! candidates that contain it are preferred. Among the remaining candidates the smallest
//! residual wins, then the lower label. A triangle whose residual exceeds the tolerance
//! still gets its best surface and is listed in [`LabelReport::outside_tolerance`]. Counts
//! of ambiguous triangles and of those the loops decided are reported. Without loops (the
//! ABC YAML), coincident surfaces of different faces tie exactly and the lower label wins:
//! the other one labels no triangle.
//!
//! Written by hand: the distance functions are [`SurfaceKind::distance`] and
//! `marr_geom::nurbs`; the choice rule is specific to labelling B-rep meshes.

use crate::analytic::SimError;
use crate::parts::SurfaceKind;
use marr_geom::nurbs::{NurbsSurface, ParametricSurface};
use marr_geom::{Point3, TriangleMesh, Vector3};
use marr_io::abc::{AbcFeatures, AbcSurfaceKind};
use marr_io::step::{StepModel, StepSurface};
use nalgebra::Unit;

/// Samples per parameter direction for the NURBS closest-point start.
const NURBS_GRID: usize = 48;

/// The exact geometry a label stands for.
#[derive(Debug, Clone, PartialEq)]
pub enum LabelGeometry {
    /// A plane, cylinder, cone, sphere or torus.
    Analytic(SurfaceKind),
    /// A NURBS patch with a grid of `(u, v, point)` samples to start closest-point search.
    Nurbs {
        /// The surface (metres).
        surface: Box<NurbsSurface>,
        /// `(u, v)` and the surface point, on a regular parameter grid.
        samples: Vec<([f64; 2], Point3<f64>)>,
    },
}

impl LabelGeometry {
    /// A NURBS geometry with its sample grid.
    pub fn nurbs(surface: NurbsSurface) -> Self {
        let ([u0, u1], [v0, v1]) = surface.domain();
        let mut samples = Vec::with_capacity(NURBS_GRID * NURBS_GRID);
        for i in 0..NURBS_GRID {
            for j in 0..NURBS_GRID {
                let u = u0 + (u1 - u0) * i as f64 / (NURBS_GRID - 1) as f64;
                let v = v0 + (v1 - v0) * j as f64 / (NURBS_GRID - 1) as f64;
                samples.push(([u, v], surface.eval(u, v)));
            }
        }
        LabelGeometry::Nurbs {
            surface: Box::new(surface),
            samples,
        }
    }

    /// Unsigned distance (metres) from `p`; `None` for a free-form analytic kind.
    pub fn distance(&self, p: &Point3<f64>) -> Option<f64> {
        match self {
            LabelGeometry::Analytic(k) => k.distance(p),
            LabelGeometry::Nurbs { surface, samples } => {
                let (guess, d0) = samples
                    .iter()
                    .map(|(uv, q)| (*uv, (q - p).norm()))
                    .min_by(|a, b| a.1.total_cmp(&b.1))?;
                let cp = surface.closest_point(p, guess);
                Some(if cp.distance.is_finite() {
                    cp.distance.min(d0)
                } else {
                    d0
                })
            }
        }
    }
}

/// One surface to label with, optionally bounded by its B-rep face's loops.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelSurface {
    /// The exact geometry.
    pub geometry: LabelGeometry,
    /// Boundary loops of the face as closed polylines (metres); empty = unbounded.
    pub loops: Vec<Vec<Point3<f64>>>,
    /// Where the surface came from (`STEP #123 plane`, `ABC surface 4 Cylinder`).
    pub source: String,
}

impl LabelSurface {
    /// Whether `p` (a point near the surface) lies inside the face bounded by the loops,
    /// with slack `tol` (metres). Always true without loops.
    pub fn contains(&self, p: &Point3<f64>, tol: f64) -> bool {
        let pts: Vec<&Point3<f64>> = self.loops.iter().flatten().collect();
        if pts.is_empty() {
            return true;
        }
        match &self.geometry {
            LabelGeometry::Analytic(SurfaceKind::Plane { point, normal }) => {
                let (u, v) = plane_axes(normal);
                let to2 = |q: &Point3<f64>| [(q - point).dot(&u), (q - point).dot(&v)];
                let q = to2(p);
                let mut inside = false;
                for l in &self.loops {
                    let poly: Vec<[f64; 2]> = l.iter().map(to2).collect();
                    if near_polyline(&poly, q, tol) {
                        return true;
                    }
                    inside ^= point_in_polygon(&poly, q);
                }
                inside
            }
            LabelGeometry::Analytic(SurfaceKind::Cylinder {
                axis_point,
                axis,
                radius,
            }) => {
                let (u, v) = plane_axes(axis);
                let cyl = |q: &Point3<f64>| {
                    let d = q - axis_point;
                    (d.dot(axis), d.dot(&v).atan2(d.dot(&u)))
                };
                let (h, theta) = cyl(p);
                let mut hs = (f64::INFINITY, f64::NEG_INFINITY);
                let mut angles = Vec::with_capacity(pts.len());
                let mut wraps = false;
                for l in &self.loops {
                    let mut winding = 0.0;
                    let mut prev: Option<f64> = None;
                    for q in l.iter().chain(l.first()) {
                        let (hq, tq) = cyl(q);
                        hs = (hs.0.min(hq), hs.1.max(hq));
                        angles.push(tq);
                        if let Some(pt) = prev {
                            winding += wrap_angle(tq - pt);
                        }
                        prev = Some(tq);
                    }
                    wraps |= winding.abs() > std::f64::consts::PI;
                }
                if h < hs.0 - tol || h > hs.1 + tol {
                    return false;
                }
                wraps || in_angular_span(&mut angles, theta, tol / radius.max(1e-12))
            }
            _ => {
                let (mut lo, mut hi) = (*pts[0], *pts[0]);
                for q in &pts {
                    lo = lo.inf(q);
                    hi = hi.sup(q);
                }
                (0..3).all(|k| p[k] >= lo[k] - tol && p[k] <= hi[k] + tol)
            }
        }
    }
}

/// Two unit vectors spanning the plane perpendicular to `n`.
fn plane_axes(n: &Unit<Vector3<f64>>) -> (Vector3<f64>, Vector3<f64>) {
    let a = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let u = (a - n.into_inner() * a.dot(n)).normalize();
    (u, n.cross(&u))
}

fn wrap_angle(a: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    let mut a = a.rem_euclid(tau);
    if a > std::f64::consts::PI {
        a -= tau;
    }
    a
}

/// True when `theta` lies in the smallest arc covering `angles` (the complement of their
/// largest gap), with slack `slack` radians.
fn in_angular_span(angles: &mut [f64], theta: f64, slack: f64) -> bool {
    let tau = std::f64::consts::TAU;
    for a in angles.iter_mut() {
        *a = a.rem_euclid(tau);
    }
    angles.sort_by(f64::total_cmp);
    let n = angles.len();
    if n == 0 {
        return true;
    }
    // The largest gap between consecutive angles (cyclically).
    let (mut gap, mut start) = (tau - angles[n - 1] + angles[0], angles[0]);
    for k in 1..n {
        let g = angles[k] - angles[k - 1];
        if g > gap {
            gap = g;
            start = angles[k];
        }
    }
    let span = tau - gap;
    let t = (theta - start + slack).rem_euclid(tau);
    t <= span + 2.0 * slack
}

fn point_in_polygon(poly: &[[f64; 2]], q: [f64; 2]) -> bool {
    let n = poly.len();
    let mut inside = false;
    for i in 0..n {
        let a = poly[i];
        let b = poly[(i + 1) % n];
        if (a[1] > q[1]) != (b[1] > q[1]) {
            let x = a[0] + (q[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1]);
            if q[0] < x {
                inside = !inside;
            }
        }
    }
    inside
}

fn near_polyline(poly: &[[f64; 2]], q: [f64; 2], tol: f64) -> bool {
    let n = poly.len();
    (0..n).any(|i| {
        let a = poly[i];
        let b = poly[(i + 1) % n];
        let ab = [b[0] - a[0], b[1] - a[1]];
        let aq = [q[0] - a[0], q[1] - a[1]];
        let l2 = ab[0] * ab[0] + ab[1] * ab[1];
        let t = if l2 > 0.0 {
            ((aq[0] * ab[0] + aq[1] * ab[1]) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let d = [aq[0] - t * ab[0], aq[1] - t * ab[1]];
        d[0] * d[0] + d[1] * d[1] <= tol * tol
    })
}

/// Parameters of [`label_mesh_by_surfaces`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabelParams {
    /// A triangle fits a surface when all four residual points are within this distance
    /// (metres). Default 1e-5 m = 0.01 mm, the bound the ABC sample's PROVENANCE measured
    /// for every STL vertex.
    pub tolerance: f64,
    /// Largest angle (radians) between samples when turning the circle arcs of B-rep loops
    /// into polylines ([`surfaces_from_step`]). Default 0.05.
    pub loop_max_angle: f64,
}

impl Default for LabelParams {
    fn default() -> Self {
        Self {
            tolerance: 1e-5,
            loop_max_angle: 0.05,
        }
    }
}

impl LabelParams {
    /// Checks the parameters.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for a non-positive or non-finite value.
    pub fn validate(&self) -> Result<(), SimError> {
        for (name, v) in [
            ("tolerance", self.tolerance),
            ("loop_max_angle", self.loop_max_angle),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(SimError::InvalidParameter {
                    name,
                    reason: format!("must be finite and positive, got {v}"),
                });
            }
        }
        Ok(())
    }
}

/// Result of [`label_mesh_by_surfaces`].
#[derive(Debug, Clone, PartialEq)]
pub struct LabelReport {
    /// 1-based label per triangle (`surfaces[label - 1]`); 0 only when no surface has a
    /// finite distance.
    pub labels: Vec<u32>,
    /// Residual (metres) of each triangle against its label.
    pub residuals: Vec<f64>,
    /// Largest residual over all triangles (metres).
    pub max_residual: f64,
    /// Largest distance of a triangle corner (centroid excluded) from its label's surface
    /// (metres): the tessellation error without the chord sagitta.
    pub max_corner_residual: f64,
    /// Triangles whose best residual exceeds the tolerance (still labelled by it).
    pub outside_tolerance: Vec<u32>,
    /// Triangles with two or more surfaces within `tolerance` of the best residual.
    pub ambiguous: usize,
    /// Ambiguous triangles decided by a face's boundary loops.
    pub decided_by_loops: usize,
    /// Triangles per label (index 0 = label 1).
    pub counts: Vec<usize>,
}

impl LabelReport {
    /// Fraction of triangles within the tolerance of their label.
    pub fn fraction_within_tolerance(&self) -> f64 {
        if self.labels.is_empty() {
            return 1.0;
        }
        1.0 - self.outside_tolerance.len() as f64 / self.labels.len() as f64
    }
}

/// Labels every triangle of `mesh` with the surface that fits it (see the module doc for
/// the residual and the tie rule).
///
/// # Errors
/// [`SimError::InvalidParameter`] for bad parameters, no surfaces, or more than `u32::MAX`
/// surfaces.
///
/// # Example
/// ```
/// use marr_sim::cad_labels::{label_mesh_by_surfaces, LabelGeometry, LabelParams, LabelSurface};
/// use marr_sim::parts::SurfaceKind;
/// use marr_geom::{Point3, TriangleMesh, Vector3};
/// let mesh = TriangleMesh::try_new(
///     vec![Point3::origin(), Point3::new(1.0, 0.0, 0.0), Point3::new(0.0, 1.0, 0.0)],
///     vec![[0, 1, 2]],
/// ).unwrap();
/// let plane = |z: f64| LabelSurface {
///     geometry: LabelGeometry::Analytic(SurfaceKind::Plane {
///         point: Point3::new(0.0, 0.0, z),
///         normal: Vector3::z_axis(),
///     }),
///     loops: vec![],
///     source: format!("z = {z}"),
/// };
/// let r = label_mesh_by_surfaces(&mesh, &[plane(1.0), plane(0.0)], &LabelParams::default()).unwrap();
/// assert_eq!(r.labels, vec![2]);
/// ```
pub fn label_mesh_by_surfaces(
    mesh: &TriangleMesh,
    surfaces: &[LabelSurface],
    params: &LabelParams,
) -> Result<LabelReport, SimError> {
    params.validate()?;
    if surfaces.is_empty() || u32::try_from(surfaces.len()).is_err() {
        return Err(SimError::InvalidParameter {
            name: "surfaces",
            reason: format!("need 1..=u32::MAX surfaces, got {}", surfaces.len()),
        });
    }
    let tol = params.tolerance;
    let n = mesh.faces.len();
    let mut report = LabelReport {
        labels: vec![0; n],
        residuals: vec![f64::INFINITY; n],
        max_residual: 0.0,
        max_corner_residual: 0.0,
        outside_tolerance: Vec::new(),
        ambiguous: 0,
        decided_by_loops: 0,
        counts: vec![0; surfaces.len()],
    };
    let mut residual = vec![f64::INFINITY; surfaces.len()];
    for f in 0..n {
        let Some(tri) = triangle(mesh, f) else {
            continue;
        };
        let c = Point3::from((tri[0].coords + tri[1].coords + tri[2].coords) / 3.0);
        let pts = [c, tri[0], tri[1], tri[2]];
        let mut best = f64::INFINITY;
        for (s, surf) in surfaces.iter().enumerate() {
            residual[s] = f64::INFINITY;
            let mut r: f64 = 0.0;
            for p in &pts {
                match surf.geometry.distance(p) {
                    Some(d) if d.is_finite() => r = r.max(d),
                    _ => {
                        r = f64::INFINITY;
                        break;
                    }
                }
                // Cannot beat a surface that already fits within tolerance.
                if r > best.max(tol) {
                    break;
                }
            }
            residual[s] = r;
            best = best.min(r);
        }
        let candidates: Vec<usize> = (0..surfaces.len())
            .filter(|&s| residual[s] <= best + tol)
            .collect();
        let pick_min = |set: &mut dyn Iterator<Item = usize>| {
            set.min_by(|&a, &b| residual[a].total_cmp(&residual[b]).then(a.cmp(&b)))
        };
        let chosen = if candidates.len() > 1 {
            report.ambiguous += 1;
            let inside: Vec<usize> = candidates
                .iter()
                .copied()
                .filter(|&s| surfaces[s].contains(&c, tol))
                .collect();
            let overall = pick_min(&mut candidates.iter().copied());
            let by_loops = pick_min(&mut inside.iter().copied());
            if by_loops.is_some() && by_loops != overall {
                report.decided_by_loops += 1;
            }
            by_loops.or(overall)
        } else {
            candidates.first().copied()
        };
        if let Some(s) = chosen {
            report.labels[f] = s as u32 + 1;
            report.residuals[f] = residual[s];
            report.counts[s] += 1;
            report.max_residual = report.max_residual.max(residual[s]);
            let corners = tri
                .iter()
                .filter_map(|p| surfaces[s].geometry.distance(p))
                .fold(0.0, f64::max);
            report.max_corner_residual = report.max_corner_residual.max(corners);
        }
        if report.residuals[f].is_nan() || report.residuals[f] > tol {
            report.outside_tolerance.push(f as u32);
        }
    }
    Ok(report)
}

fn triangle(mesh: &TriangleMesh, f: usize) -> Option<[Point3<f64>; 3]> {
    let [a, b, c] = *mesh.faces.get(f)?;
    Some([
        *mesh.vertices.get(a as usize)?,
        *mesh.vertices.get(b as usize)?,
        *mesh.vertices.get(c as usize)?,
    ])
}

/// Label surfaces from an ABC features file: planes, cylinders, cones, spheres and tori
/// in file order (label `i + 1` = `features.surfaces[i]` when every surface converts);
/// without loops (the YAML has none). Surfaces of other kinds or with missing fields are
/// skipped, so check the length.
pub fn surfaces_from_abc(features: &AbcFeatures) -> Vec<LabelSurface> {
    let mut out = Vec::new();
    for (i, s) in features.surfaces.iter().enumerate() {
        let (Some(loc), Some(z)) = (s.location, s.z_axis.and_then(|z| Unit::try_new(z, 1e-300)))
        else {
            continue;
        };
        let kind = match (&s.kind, s.radius) {
            (AbcSurfaceKind::Plane, _) => SurfaceKind::Plane {
                point: loc,
                normal: z,
            },
            (AbcSurfaceKind::Cylinder, Some(radius)) => SurfaceKind::Cylinder {
                axis_point: loc,
                axis: z,
                radius,
            },
            (AbcSurfaceKind::Sphere, Some(radius)) => SurfaceKind::Sphere {
                center: loc,
                radius,
            },
            (AbcSurfaceKind::Cone, Some(radius)) => match s.angle {
                Some(a) if a > 0.0 && a < std::f64::consts::FRAC_PI_2 => SurfaceKind::Cone {
                    apex: loc - z.into_inner() * (radius / a.tan()),
                    axis: z,
                    half_angle: a,
                },
                _ => continue,
            },
            (AbcSurfaceKind::Torus, _) => match (s.max_radius, s.min_radius) {
                (Some(major), Some(minor)) => SurfaceKind::Torus {
                    center: loc,
                    axis: z,
                    major,
                    minor,
                },
                _ => continue,
            },
            _ => continue,
        };
        out.push(LabelSurface {
            geometry: LabelGeometry::Analytic(kind),
            loops: Vec::new(),
            source: format!("ABC surface {} {:?}", i + 1, s.kind),
        });
    }
    out
}

/// Label surfaces from a STEP B-rep: one per `ADVANCED_FACE` in `model.faces` order, with
/// the face's loops sampled every `params.loop_max_angle` radians. Planes carry the face's
/// outward normal (`same_sense` applied); B-spline faces become NURBS; faces on other
/// surface types are skipped (returned in the second vector by entity number).
pub fn surfaces_from_step(
    model: &StepModel,
    params: &LabelParams,
) -> (Vec<LabelSurface>, Vec<u64>) {
    let mut out = Vec::new();
    let mut skipped = Vec::new();
    for face in &model.faces {
        let sign = if face.same_sense { 1.0 } else { -1.0 };
        let geometry = match &face.surface {
            StepSurface::Plane { placement } => LabelGeometry::Analytic(SurfaceKind::Plane {
                point: placement.location,
                normal: Unit::new_unchecked(placement.axis.into_inner() * sign),
            }),
            StepSurface::Cylinder { placement, radius } => {
                LabelGeometry::Analytic(SurfaceKind::Cylinder {
                    axis_point: placement.location,
                    axis: placement.axis,
                    radius: *radius,
                })
            }
            StepSurface::Cone {
                placement,
                radius,
                semi_angle,
            } if *semi_angle > 0.0 && *semi_angle < std::f64::consts::FRAC_PI_2 => {
                LabelGeometry::Analytic(SurfaceKind::Cone {
                    apex: placement.location
                        - placement.axis.into_inner() * (radius / semi_angle.tan()),
                    axis: placement.axis,
                    half_angle: *semi_angle,
                })
            }
            StepSurface::Sphere { placement, radius } => {
                LabelGeometry::Analytic(SurfaceKind::Sphere {
                    center: placement.location,
                    radius: *radius,
                })
            }
            StepSurface::Torus {
                placement,
                major_radius,
                minor_radius,
            } => LabelGeometry::Analytic(SurfaceKind::Torus {
                center: placement.location,
                axis: placement.axis,
                major: *major_radius,
                minor: *minor_radius,
            }),
            StepSurface::BSpline(b) => match b.to_nurbs() {
                Ok(s) => LabelGeometry::nurbs(s),
                Err(_) => {
                    skipped.push(face.id);
                    continue;
                }
            },
            _ => {
                skipped.push(face.id);
                continue;
            }
        };
        out.push(LabelSurface {
            geometry,
            loops: face
                .bounds
                .iter()
                .map(|l| l.polyline(params.loop_max_angle))
                .filter(|p| !p.is_empty())
                .collect(),
            source: format!("STEP #{} {}", face.id, face.surface.kind_name()),
        });
    }
    (out, skipped)
}
