//! Ground-truth descriptions of the labelled surfaces of a part.

use marr_geom::{Isometry3, Point3, UnitVector3, Vector3};
use serde::{Deserialize, Serialize};

/// The exact geometry of one labelled surface (part frame, metres, radians).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum SurfaceKind {
    /// A plane through `point` with the solid's unit outward `normal`.
    Plane {
        /// A point of the plane (metres).
        point: Point3<f64>,
        /// Unit outward normal of the solid.
        normal: UnitVector3<f64>,
    },
    /// An infinite circular cylinder.
    Cylinder {
        /// A point of the axis (metres).
        axis_point: Point3<f64>,
        /// Unit axis direction (its sign carries no meaning).
        axis: UnitVector3<f64>,
        /// Radius (metres).
        radius: f64,
    },
    /// One nappe of a circular cone: the points `apex + t (cos a * axis + sin a * r)` for
    /// `t >= 0` and every unit `r` perpendicular to `axis`.
    Cone {
        /// The apex (metres).
        apex: Point3<f64>,
        /// Unit axis pointing from the apex into the nappe.
        axis: UnitVector3<f64>,
        /// Half opening angle between the axis and a ruling (radians, in (0, pi/2)).
        half_angle: f64,
    },
    /// A sphere.
    Sphere {
        /// Centre (metres).
        center: Point3<f64>,
        /// Radius (metres).
        radius: f64,
    },
    /// A ring torus: the tube of radius `minor` around the circle of radius `major` about
    /// `axis` through `center`.
    Torus {
        /// Centre (metres).
        center: Point3<f64>,
        /// Unit axis of revolution.
        axis: UnitVector3<f64>,
        /// Radius of the centre circle of the tube (metres).
        major: f64,
        /// Radius of the tube (metres).
        minor: f64,
    },
    /// A free-form (e.g. B-spline) surface without a closed-form description here.
    Freeform,
}

/// One labelled surface of a part: its `label` is the mesh `face_labels` value of its
/// triangles (1-based; 0 is never used).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PartSurface {
    /// Face label of the surface's triangles (1-based).
    pub label: u32,
    /// A short human-readable role, e.g. `top`, `hole 2`, `shoulder 1`.
    pub name: String,
    /// The exact surface.
    pub kind: SurfaceKind,
    /// For curved surfaces: true when the solid's outward normal points away from the axis
    /// or centre (a shaft, a ball, a torus tube), false when it points toward it (the wall of
    /// a drilled hole or of a round pocket). Planes carry their outward normal in
    /// [`SurfaceKind::Plane`] and are always `true`.
    pub convex: bool,
}

impl SurfaceKind {
    /// The surface moved by the rigid motion `b_from_a` (the surface given in frame `a`).
    pub fn transformed(&self, b_from_a: &Isometry3<f64>) -> SurfaceKind {
        let dir =
            |v: &UnitVector3<f64>| UnitVector3::new_unchecked(b_from_a.rotation * v.into_inner());
        match *self {
            SurfaceKind::Plane { point, normal } => SurfaceKind::Plane {
                point: b_from_a * point,
                normal: dir(&normal),
            },
            SurfaceKind::Cylinder {
                axis_point,
                axis,
                radius,
            } => SurfaceKind::Cylinder {
                axis_point: b_from_a * axis_point,
                axis: dir(&axis),
                radius,
            },
            SurfaceKind::Cone {
                apex,
                axis,
                half_angle,
            } => SurfaceKind::Cone {
                apex: b_from_a * apex,
                axis: dir(&axis),
                half_angle,
            },
            SurfaceKind::Sphere { center, radius } => SurfaceKind::Sphere {
                center: b_from_a * center,
                radius,
            },
            SurfaceKind::Torus {
                center,
                axis,
                major,
                minor,
            } => SurfaceKind::Torus {
                center: b_from_a * center,
                axis: dir(&axis),
                major,
                minor,
            },
            SurfaceKind::Freeform => SurfaceKind::Freeform,
        }
    }

    /// The unsigned distance (metres) from `p` to the surface; `None` for
    /// [`SurfaceKind::Freeform`].
    pub fn distance(&self, p: &Point3<f64>) -> Option<f64> {
        Some(match *self {
            SurfaceKind::Plane { point, normal } => (p - point).dot(&normal).abs(),
            SurfaceKind::Cylinder {
                axis_point,
                axis,
                radius,
            } => (radial(p, &axis_point, &axis).norm() - radius).abs(),
            SurfaceKind::Cone {
                apex,
                axis,
                half_angle,
            } => {
                let w = p - apex;
                let h = w.dot(&axis);
                let rho = (w - axis.into_inner() * h).norm();
                let (s, c) = half_angle.sin_cos();
                // Position along the ruling through p's half-plane.
                let along = h * c + rho * s;
                if along >= 0.0 {
                    (rho * c - h * s).abs()
                } else {
                    w.norm()
                }
            }
            SurfaceKind::Sphere { center, radius } => ((p - center).norm() - radius).abs(),
            SurfaceKind::Torus {
                center,
                axis,
                major,
                minor,
            } => ((p - torus_circle_point(p, &center, &axis, major)).norm() - minor).abs(),
            SurfaceKind::Freeform => return None,
        })
    }

    /// The unit normal pointing away from the axis or centre (planes: the stored normal)
    /// at the point of the surface nearest to `p`; `None` for free-form surfaces and where
    /// the direction is undefined (on the axis, at the centre or apex).
    pub fn natural_normal_at(&self, p: &Point3<f64>) -> Option<UnitVector3<f64>> {
        let v = match *self {
            SurfaceKind::Plane { normal, .. } => return Some(normal),
            SurfaceKind::Cylinder {
                axis_point, axis, ..
            } => radial(p, &axis_point, &axis),
            SurfaceKind::Cone {
                apex,
                axis,
                half_angle,
            } => {
                let r = radial(p, &apex, &axis);
                let rn = r.norm();
                if rn <= 0.0 || rn.is_nan() {
                    return None;
                }
                let (s, c) = half_angle.sin_cos();
                r / rn * c - axis.into_inner() * s
            }
            SurfaceKind::Sphere { center, .. } => p - center,
            SurfaceKind::Torus {
                center,
                axis,
                major,
                ..
            } => p - torus_circle_point(p, &center, &axis, major),
            SurfaceKind::Freeform => return None,
        };
        let n = v.norm();
        (n > 0.0 && n.is_finite()).then(|| UnitVector3::new_unchecked(v / n))
    }
}

impl PartSurface {
    /// The solid's unit outward normal at the surface point nearest to `p` (see
    /// [`SurfaceKind::natural_normal_at`] for when it is `None`).
    ///
    /// # Example
    /// ```
    /// use marr_sim::parts::{by_name, SurfaceKind};
    /// use marr_geom::Point3;
    /// let part = by_name("sphere").unwrap().build().unwrap();
    /// let s = &part.surfaces[0];
    /// let n = s.outward_normal_at(&Point3::new(0.0, 0.0, 1.0)).unwrap();
    /// assert!(n.z > 0.99);
    /// ```
    pub fn outward_normal_at(&self, p: &Point3<f64>) -> Option<UnitVector3<f64>> {
        let n = self.kind.natural_normal_at(p)?;
        Some(if self.convex { n } else { -n })
    }
}

/// The component of `p - o` perpendicular to `axis`.
fn radial(p: &Point3<f64>, o: &Point3<f64>, axis: &UnitVector3<f64>) -> Vector3<f64> {
    let w = p - o;
    w - axis.into_inner() * w.dot(axis)
}

/// The point of the torus centre circle nearest to `p` (any point of it when `p` is on the
/// axis).
fn torus_circle_point(
    p: &Point3<f64>,
    center: &Point3<f64>,
    axis: &UnitVector3<f64>,
    major: f64,
) -> Point3<f64> {
    let r = radial(p, center, axis);
    let n = r.norm();
    let dir = if n > 0.0 {
        r / n
    } else {
        crate::analytic::tangent_basis(axis).0
    };
    center + dir * major
}
