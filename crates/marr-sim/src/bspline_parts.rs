//! Multi-patch B-spline models: the seed-000 Fig. 8 Coons patch (peak, pit, two saddles),
//! extruded and revolved B-spline profiles, and exact closed primitives (sphere, capped
//! cylinder, torus) built from `marr_geom::nurbs`.
//!
//! Every closed model has outward normals `su x sv` on every patch, so
//! [`crate::tessellate::tessellate_model`] produces a consistently oriented, watertight mesh.
//! Patch adjacency is not stored: the tessellator recovers it from the geometry (shared
//! corners and coincident side curves), which also covers neighbours parameterised
//! differently.

use marr_geom::nurbs::{construct, NurbsCurve, NurbsSurface};
use marr_geom::{GeomError, Point3, Vector3};
use nalgebra::Unit;
use std::f64::consts::PI;

/// A solid or sheet bounded by tensor-product NURBS patches.
#[derive(Debug, Clone, PartialEq)]
pub struct BsplineModel {
    /// Model name (e.g. `"nurbs_sphere"`).
    pub name: String,
    /// The patches; the tessellator labels faces with the patch index.
    pub patches: Vec<NurbsSurface>,
    /// One human-readable label per patch (`"side"`, `"cap_top"`, ...).
    pub labels: Vec<String>,
}

impl BsplineModel {
    /// A model from patches and one label per patch.
    ///
    /// # Errors
    /// [`GeomError::Empty`] without patches, [`GeomError::LengthMismatch`] when the label
    /// count differs from the patch count.
    pub fn try_new(
        name: &str,
        patches: Vec<NurbsSurface>,
        labels: Vec<String>,
    ) -> Result<Self, GeomError> {
        if patches.is_empty() {
            return Err(GeomError::Empty(format!("model {name} has no patches")));
        }
        if labels.len() != patches.len() {
            return Err(GeomError::LengthMismatch {
                what: "labels".into(),
                expected: patches.len(),
                got: labels.len(),
            });
        }
        Ok(Self {
            name: name.into(),
            patches,
            labels,
        })
    }

    /// The model moved rigidly.
    pub fn transformed(&self, world_from_model: &nalgebra::Isometry3<f64>) -> Self {
        Self {
            name: self.name.clone(),
            patches: self
                .patches
                .iter()
                .map(|p| p.transformed(world_from_model))
                .collect(),
            labels: self.labels.clone(),
        }
    }
}

/// Exact sphere as two hemispherical patches (the revolved semicircle split at u = 1/2).
///
/// # Errors
/// [`GeomError::InvalidParameter`] for a radius that is not finite and positive.
pub fn sphere_model(centre: Point3<f64>, radius: f64) -> Result<BsplineModel, GeomError> {
    let s = construct::sphere(centre, radius)?;
    let (a, b) = s.split_u(0.5)?;
    BsplineModel::try_new(
        "nurbs_sphere",
        vec![a, b],
        vec!["hemisphere_east".into(), "hemisphere_west".into()],
    )
}

/// Closed cylinder: the revolved lateral surface plus two flat caps, each ONE biquadratic
/// disk patch with four 90-degree-arc sides (so one rim side of the lateral patch meets
/// four cap sides, with different degree, knots and start angle). The bottom cap's v
/// direction is flipped for an outward normal.
///
/// # Errors
/// [`GeomError::InvalidParameter`] for a radius or height that is not finite and positive.
pub fn cylinder_model(
    base: Point3<f64>,
    axis: Unit<Vector3<f64>>,
    radius: f64,
    height: f64,
) -> Result<BsplineModel, GeomError> {
    let side = construct::cylinder(base, axis, radius, height)?;
    let (e1, e2) = construct::frame_of(&axis);
    let top = construct::disk(base + axis.into_inner() * height, e1, e2, radius)?;
    let bottom = construct::disk(base, e1, -e2, radius)?;
    BsplineModel::try_new(
        "nurbs_cylinder",
        vec![side, top, bottom],
        vec!["side".into(), "cap_top".into(), "cap_bottom".into()],
    )
}

/// Exact torus as one patch (both directions closed).
///
/// # Errors
/// [`GeomError::InvalidParameter`] unless `0 < minor < major`.
pub fn torus_model(
    centre: Point3<f64>,
    axis: Unit<Vector3<f64>>,
    major: f64,
    minor: f64,
) -> Result<BsplineModel, GeomError> {
    BsplineModel::try_new(
        "nurbs_torus",
        vec![construct::torus(centre, axis, major, minor)?],
        vec!["torus".into()],
    )
}

/// Samples of a curve for shape checks.
fn sample(c: &NurbsCurve, n: usize) -> Vec<Point3<f64>> {
    let [a, b] = c.domain();
    (0..n)
        .map(|i| c.eval(a + (b - a) * i as f64 / n as f64))
        .collect()
}

/// A closed planar profile swept along `offset`: the side `C(u) + v offset` and two flat
/// caps, each a ruled patch from the profile's centroid to the profile (seed 000's
/// "extruding a curve in some direction"). A clockwise profile is reversed first. The
/// profile must be star-shaped about its centroid (seen along `offset`).
///
/// # Errors
/// [`GeomError::InvalidParameter`] for an open profile, a zero offset or a profile that is
/// not star-shaped about its centroid.
pub fn extruded_profile(
    profile: &NurbsCurve,
    offset: Vector3<f64>,
) -> Result<BsplineModel, GeomError> {
    let len = offset.norm();
    if !(len.is_finite() && len > 0.0) {
        return Err(GeomError::InvalidParameter {
            name: "offset",
            reason: format!("extrusion offset must be finite and non-zero, got {len}"),
        });
    }
    let d = offset / len;
    let pts = sample(profile, 256);
    let size = pts.iter().map(|p| (p - pts[0]).norm()).fold(0.0, f64::max);
    if !profile.is_closed(1e-9 * size.max(1e-300)) {
        return Err(GeomError::InvalidParameter {
            name: "profile",
            reason: "an extruded profile must be a closed curve".into(),
        });
    }
    let centroid =
        Point3::from(pts.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / pts.len() as f64);
    let area: f64 = (0..pts.len())
        .map(|i| {
            let (a, b) = (pts[i] - centroid, pts[(i + 1) % pts.len()] - centroid);
            a.cross(&b).dot(&d)
        })
        .sum();
    let profile = if area < 0.0 {
        profile.reversed()
    } else {
        profile.clone()
    };
    let [t0, t1] = profile.domain();
    for i in 0..512 {
        let t = t0 + (t1 - t0) * (i as f64 + 0.5) / 512.0;
        let c = profile.derivatives(t);
        if (c.p - centroid).cross(&c.d1).dot(&d) <= 0.0 {
            return Err(GeomError::InvalidParameter {
                name: "profile",
                reason: format!("profile is not star-shaped about its centroid (at t = {t})"),
            });
        }
    }
    let side = construct::extrude(&profile, offset)?;
    let bottom = construct::ruled_to_point(&profile, centroid)?;
    let shift = nalgebra::Isometry3::translation(offset.x, offset.y, offset.z);
    let top =
        construct::ruled_to_point(&profile.transformed(&shift), centroid + offset)?.reverse_u();
    BsplineModel::try_new(
        "extruded_profile",
        vec![side, top, bottom],
        vec!["side".into(), "cap_top".into(), "cap_bottom".into()],
    )
}

/// An open profile in a plane containing the axis, revolved 360 degrees about the line
/// through `axis_point` along `axis` (seed 000's "revolving a curve about an axis"). Ends
/// off the axis are closed by flat disk caps (revolved radial segments). A
/// profile running against `axis` is reversed first.
///
/// # Errors
/// [`GeomError::InvalidParameter`] when the profile's ends are at the same height.
pub fn revolved_profile(
    profile: &NurbsCurve,
    axis_point: Point3<f64>,
    axis: Unit<Vector3<f64>>,
) -> Result<BsplineModel, GeomError> {
    let d = axis.into_inner();
    let [t0, t1] = profile.domain();
    let (a, b) = (profile.eval(t0), profile.eval(t1));
    let rise = (b - a).dot(&d);
    let size = (b - a).norm();
    if rise.abs() <= 1e-9 * size.max(1e-300) {
        return Err(GeomError::InvalidParameter {
            name: "profile",
            reason: "profile ends must differ in height along the axis".into(),
        });
    }
    let profile = if rise < 0.0 {
        profile.reversed()
    } else {
        profile.clone()
    };
    let [t0, t1] = profile.domain();
    let (start, end) = (profile.eval(t0), profile.eval(t1));
    let on_axis = |p: &Point3<f64>| axis_point + d * (p - axis_point).dot(&d);
    let radius = |p: &Point3<f64>| (p - on_axis(p)).norm();
    let tol = 1e-9 * size.max(1e-300);
    let mut patches = vec![construct::revolve(&profile, axis_point, axis)?];
    let mut labels = vec!["side".to_string()];
    let seg = |p: Point3<f64>, q: Point3<f64>| {
        NurbsCurve::try_new(1, vec![0.0, 0.0, 1.0, 1.0], vec![p, q], vec![1.0, 1.0])
    };
    if radius(&end) > tol {
        patches.push(construct::revolve(
            &seg(end, on_axis(&end))?,
            axis_point,
            axis,
        )?);
        labels.push("cap_top".into());
    }
    if radius(&start) > tol {
        patches.push(construct::revolve(
            &seg(on_axis(&start), start)?,
            axis_point,
            axis,
        )?);
        labels.push("cap_bottom".into());
    }
    BsplineModel::try_new("revolved_profile", patches, labels)
}

/// A rounded, cam-like closed cubic B-spline profile in the z = 0 plane (metres), used by
/// the extrusion examples: 8 control points on an ellipse with a flattened flank.
///
/// # Errors
/// None in practice (constant valid data); typed for uniformity.
pub fn example_extrusion_profile() -> Result<NurbsCurve, GeomError> {
    let ctrl: Vec<Point3<f64>> = (0..8)
        .map(|i| {
            let a = 2.0 * PI * i as f64 / 8.0;
            let r = if i == 2 { 0.022 } else { 0.03 };
            Point3::new(r * a.cos() * 1.3, r * a.sin(), 0.0)
        })
        .collect();
    NurbsCurve::closed_uniform(3, &ctrl)
}

/// A vase-like cubic profile in the xz plane from (0.02, 0, 0) up to (0.015, 0, 0.08),
/// used by the revolution examples.
///
/// # Errors
/// None in practice (constant valid data); typed for uniformity.
pub fn example_revolution_profile() -> Result<NurbsCurve, GeomError> {
    let ctrl = vec![
        Point3::new(0.02, 0.0, 0.0),
        Point3::new(0.035, 0.0, 0.015),
        Point3::new(0.03, 0.0, 0.04),
        Point3::new(0.012, 0.0, 0.055),
        Point3::new(0.015, 0.0, 0.08),
    ];
    NurbsCurve::clamped_uniform(3, ctrl)
}

/// Parameters of [`fig8_coons_patch`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoonsPatchParams {
    /// Side length of the square patch (metres).
    pub size: f64,
    /// Peak-to-pit height (metres).
    pub height: f64,
    /// Control points per boundary curve (cubic).
    pub control_points: usize,
}

impl Default for CoonsPatchParams {
    /// 0.2 m square, 0.04 m peak to pit, 12 control points per boundary.
    fn default() -> Self {
        Self {
            size: 0.2,
            height: 0.04,
            control_points: 12,
        }
    }
}

/// Seed 000 Fig. 8: a bicubic Coons patch over the square `[0, size]^2` with a peak, a pit
/// and two saddles. Its four boundaries are cubic B-splines whose control points sample
/// `h/2 sin(2 pi s / size)` at the Greville abscissae (Schoenberg's variation-diminishing
/// approximation), and the bilinearly blended Coons patch of such boundaries is
/// `a(x) + a(y)`: peak near `(size/4, size/4)`, pit near `(3/4, 3/4) size`, saddles at the
/// other two quarter points; `K = 0` along `x = size/2` and `y = size/2`. Normal `+z`.
///
/// # Errors
/// [`GeomError::InvalidParameter`] for a non-positive size or height or fewer than 6
/// control points.
pub fn fig8_coons_patch(params: &CoonsPatchParams) -> Result<BsplineModel, GeomError> {
    let CoonsPatchParams {
        size,
        height,
        control_points: n,
    } = *params;
    if !(size.is_finite() && size > 0.0 && height.is_finite() && height > 0.0) || n < 6 {
        return Err(GeomError::InvalidParameter {
            name: "CoonsPatchParams",
            reason: format!("need size > 0, height > 0, control_points >= 6; got {params:?}"),
        });
    }
    let p = 3;
    let spans = n - p;
    let mut knots = vec![0.0; p + 1];
    knots.extend((1..spans).map(|i| i as f64 / spans as f64));
    knots.extend(std::iter::repeat_n(1.0, p + 1));
    let greville: Vec<f64> = (0..n)
        .map(|i| knots[i + 1..=i + p].iter().sum::<f64>() / p as f64)
        .collect();
    let wave = |s: f64| 0.5 * height * (2.0 * PI * s).sin();
    let curve = |f: &dyn Fn(f64, f64) -> Point3<f64>| {
        let ctrl = greville.iter().map(|&g| f(g, wave(g))).collect();
        NurbsCurve::try_new(p, knots.clone(), ctrl, vec![1.0; n])
    };
    let bottom = curve(&|g, z| Point3::new(g * size, 0.0, z))?;
    let top = curve(&|g, z| Point3::new(g * size, size, z))?;
    let left = curve(&|g, z| Point3::new(0.0, g * size, z))?;
    let right = curve(&|g, z| Point3::new(size, g * size, z))?;
    let patch = construct::coons(&bottom, &top, &left, &right)?;
    BsplineModel::try_new("fig8_coons_patch", vec![patch], vec!["coons".into()])
}
