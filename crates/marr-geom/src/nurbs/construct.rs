//! Exact NURBS primitives and sweep constructors (The NURBS Book ch. 7-8).
//!
//! Every surface here has its normal `su x sv` pointing **outward** (away from the enclosed
//! solid) when built with the documented orientation, so that closed models assembled from
//! them tessellate consistently oriented.

use super::{NurbsCurve, NurbsSurface};
use crate::GeomError;
use nalgebra::{Point3, Unit, Vector3};
use std::f64::consts::FRAC_1_SQRT_2;

/// Knots of the 9-point rational quadratic full circle.
const CIRCLE_KNOTS: [f64; 12] = [
    0.0, 0.0, 0.0, 0.25, 0.25, 0.5, 0.5, 0.75, 0.75, 1.0, 1.0, 1.0,
];
/// Control points of the unit circle on the square `[-1, 1]^2`, counter-clockwise from (1, 0).
const CIRCLE_CTRL: [(f64, f64); 9] = [
    (1.0, 0.0),
    (1.0, 1.0),
    (0.0, 1.0),
    (-1.0, 1.0),
    (-1.0, 0.0),
    (-1.0, -1.0),
    (0.0, -1.0),
    (1.0, -1.0),
    (1.0, 0.0),
];
const CIRCLE_W: [f64; 9] = [
    1.0,
    FRAC_1_SQRT_2,
    1.0,
    FRAC_1_SQRT_2,
    1.0,
    FRAC_1_SQRT_2,
    1.0,
    FRAC_1_SQRT_2,
    1.0,
];

/// Two unit vectors completing `axis` to a right-handed frame `(e1, e2, axis)`.
pub fn frame_of(axis: &Unit<Vector3<f64>>) -> (Vector3<f64>, Vector3<f64>) {
    let a = axis.into_inner();
    let helper = if a.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = (helper - a * a.dot(&helper)).normalize();
    let e2 = a.cross(&e1);
    (e1, e2)
}

fn check_len(name: &'static str, x: f64) -> Result<(), GeomError> {
    if !(x.is_finite() && x > 0.0) {
        return Err(GeomError::InvalidParameter {
            name,
            reason: format!("must be finite and > 0, got {x}"),
        });
    }
    Ok(())
}

/// Full circle of `radius` about `centre` in the plane spanned by unit `e1` and `e2`,
/// counter-clockwise from `centre + radius e1` toward `e2`: the 9-point rational quadratic
/// circle with knots `{0,0,0,1/4,1/4,1/2,1/2,3/4,3/4,1,1,1}` (exact).
///
/// # Errors
/// [`GeomError::InvalidParameter`] for a radius that is not finite and positive.
pub fn circle(
    centre: Point3<f64>,
    e1: Vector3<f64>,
    e2: Vector3<f64>,
    radius: f64,
) -> Result<NurbsCurve, GeomError> {
    check_len("radius", radius)?;
    let ctrl = CIRCLE_CTRL
        .iter()
        .map(|&(a, b)| centre + (e1 * a + e2 * b) * radius)
        .collect();
    NurbsCurve::try_new(2, CIRCLE_KNOTS.to_vec(), ctrl, CIRCLE_W.to_vec())
}

/// Surface of revolution: `profile` revolved 360 degrees about the line through
/// `axis_point` along `axis`, counter-clockwise (right-handed about `axis`). u is the angle
/// (9-point rational circle, u in [0, 1]), v the profile parameter. A profile that runs in
/// the `+axis` direction on the positive-radius side yields outward normals. Profile points
/// on the axis give degenerate (pole) rows.
///
/// # Errors
/// From [`NurbsSurface::try_new`] (never for a valid profile).
pub fn revolve(
    profile: &NurbsCurve,
    axis_point: Point3<f64>,
    axis: Unit<Vector3<f64>>,
) -> Result<NurbsSurface, GeomError> {
    let d = axis.into_inner();
    let nv = profile.control().len();
    let mut control = Vec::with_capacity(9 * nv);
    let mut weights = Vec::with_capacity(9 * nv);
    for (&(a, b), &wc) in CIRCLE_CTRL.iter().zip(&CIRCLE_W) {
        for (q, &wq) in profile.control().iter().zip(profile.weights()) {
            let o = axis_point + d * (q - axis_point).dot(&d);
            let x = q - o;
            let y = d.cross(&x);
            control.push(o + x * a + y * b);
            weights.push(wc * wq);
        }
    }
    NurbsSurface::try_new(
        2,
        profile.degree(),
        CIRCLE_KNOTS.to_vec(),
        profile.knots().to_vec(),
        control,
        weights,
    )
}

/// Exact sphere of `radius` about `centre`: a rational degree-2 semicircle from the south
/// pole (`-z`) to the north pole revolved about `z`; u = longitude in [0, 1], v = latitude
/// in [0, 1] (poles at v = 0 and 1), normals outward.
///
/// # Errors
/// [`GeomError::InvalidParameter`] for a radius that is not finite and positive.
///
/// # Example
/// ```
/// use marr_geom::nurbs::{construct, ParametricSurface};
/// use marr_geom::Point3;
/// let s = construct::sphere(Point3::origin(), 2.0).unwrap();
/// let c = s.principal_curvatures(0.3, 0.4);
/// assert!((c.gaussian - 0.25).abs() < 1e-12 && (c.mean - 0.5).abs() < 1e-12);
/// ```
pub fn sphere(centre: Point3<f64>, radius: f64) -> Result<NurbsSurface, GeomError> {
    check_len("radius", radius)?;
    let r = radius;
    let q = |x: f64, z: f64| centre + Vector3::new(x, 0.0, z);
    let profile = NurbsCurve::try_new(
        2,
        vec![0.0, 0.0, 0.0, 0.5, 0.5, 1.0, 1.0, 1.0],
        vec![q(0.0, -r), q(r, -r), q(r, 0.0), q(r, r), q(0.0, r)],
        vec![1.0, FRAC_1_SQRT_2, 1.0, FRAC_1_SQRT_2, 1.0],
    )?;
    revolve(&profile, centre, Vector3::z_axis())
}

/// Exact lateral surface of a cylinder: the segment from `base + radius e1` to
/// `base + radius e1 + height axis` revolved about `axis`; u = angle, v = height fraction,
/// normals outward. Degree (2, 1).
///
/// # Errors
/// [`GeomError::InvalidParameter`] for a radius or height that is not finite and positive.
pub fn cylinder(
    base: Point3<f64>,
    axis: Unit<Vector3<f64>>,
    radius: f64,
    height: f64,
) -> Result<NurbsSurface, GeomError> {
    check_len("radius", radius)?;
    check_len("height", height)?;
    let (e1, _) = frame_of(&axis);
    let a = base + e1 * radius;
    let b = a + axis.into_inner() * height;
    let line = NurbsCurve::try_new(1, vec![0.0, 0.0, 1.0, 1.0], vec![a, b], vec![1.0, 1.0])?;
    revolve(&line, base, axis)
}

/// Exact torus: a circle of `minor` radius centred at distance `major` from `centre`,
/// revolved about `axis`; u = angle about the axis, v = angle about the tube, normals
/// outward. Degree (2, 2), 9 x 9 control points.
///
/// # Errors
/// [`GeomError::InvalidParameter`] unless `0 < minor < major`, both finite.
pub fn torus(
    centre: Point3<f64>,
    axis: Unit<Vector3<f64>>,
    major: f64,
    minor: f64,
) -> Result<NurbsSurface, GeomError> {
    check_len("major", major)?;
    check_len("minor", minor)?;
    if minor >= major {
        return Err(GeomError::InvalidParameter {
            name: "minor",
            reason: format!("minor radius {minor} must be below major radius {major}"),
        });
    }
    let (e1, _) = frame_of(&axis);
    let tube = circle(centre + e1 * major, e1, axis.into_inner(), minor)?;
    revolve(&tube, centre, axis)
}

/// Bilinear patch with corners `S(0,0) = p00`, `S(1,0) = p10`, `S(0,1) = p01`,
/// `S(1,1) = p11` (a plane when the four are coplanar).
///
/// # Errors
/// [`GeomError::NonFinite`] for a non-finite corner.
pub fn bilinear(
    p00: Point3<f64>,
    p10: Point3<f64>,
    p01: Point3<f64>,
    p11: Point3<f64>,
) -> Result<NurbsSurface, GeomError> {
    let k = vec![0.0, 0.0, 1.0, 1.0];
    NurbsSurface::try_new(1, 1, k.clone(), k, vec![p00, p01, p10, p11], vec![1.0; 4])
}

/// Exact planar disk of `radius` about `centre` in the plane of unit `e1`, `e2` (normal
/// `e1 x e2`), as ONE biquadratic rational patch whose four sides are 90-degree arcs with
/// corners at 45, 135, 225 and 315 degrees from `e1` — a parametrisation deliberately unlike
/// a revolved cap (used to test watertight tessellation across different parametrisations).
///
/// # Errors
/// [`GeomError::InvalidParameter`] for a radius that is not finite and positive.
pub fn disk(
    centre: Point3<f64>,
    e1: Vector3<f64>,
    e2: Vector3<f64>,
    radius: f64,
) -> Result<NurbsSurface, GeomError> {
    check_len("radius", radius)?;
    let a = radius * FRAC_1_SQRT_2;
    let b = radius * std::f64::consts::SQRT_2;
    let c = FRAC_1_SQRT_2;
    let at = |x: f64, y: f64| centre + e1 * x + e2 * y;
    // i along u (x: -, 0, +), j along v (y: -, 0, +).
    let control = vec![
        at(-a, -a),
        at(-b, 0.0),
        at(-a, a),
        at(0.0, -b),
        at(0.0, 0.0),
        at(0.0, b),
        at(a, -a),
        at(b, 0.0),
        at(a, a),
    ];
    let weights = vec![1.0, c, 1.0, c, c * c, c, 1.0, c, 1.0];
    let k = vec![0.0, 0.0, 0.0, 1.0, 1.0, 1.0];
    NurbsSurface::try_new(2, 2, k.clone(), k, control, weights)
}

/// Linear extrusion `S(u, v) = C(u) + v * offset`, v in [0, 1]. For a profile running
/// counter-clockwise seen from the tip of `offset`, normals point outward.
///
/// # Errors
/// [`GeomError::NonFinite`] for a non-finite offset.
pub fn extrude(profile: &NurbsCurve, offset: Vector3<f64>) -> Result<NurbsSurface, GeomError> {
    let mut control = Vec::with_capacity(profile.control().len() * 2);
    let mut weights = Vec::with_capacity(control.capacity());
    for (p, &w) in profile.control().iter().zip(profile.weights()) {
        control.push(*p);
        control.push(p + offset);
        weights.push(w);
        weights.push(w);
    }
    NurbsSurface::try_new(
        profile.degree(),
        1,
        profile.knots().to_vec(),
        vec![0.0, 0.0, 1.0, 1.0],
        control,
        weights,
    )
}

/// Ruled surface from the point `apex` (v = 0) to the curve (v = 1):
/// `S(u, v) = (1 - v) apex + v C(u)` in homogeneous form (exact for rational curves). A
/// planar cap when `apex` lies in the plane of a planar curve; the side v = 0 degenerates
/// to `apex`.
///
/// # Errors
/// [`GeomError::NonFinite`] for a non-finite apex.
pub fn ruled_to_point(curve: &NurbsCurve, apex: Point3<f64>) -> Result<NurbsSurface, GeomError> {
    let mut control = Vec::with_capacity(curve.control().len() * 2);
    let mut weights = Vec::with_capacity(control.capacity());
    for (p, &w) in curve.control().iter().zip(curve.weights()) {
        control.push(apex);
        control.push(*p);
        weights.push(w);
        weights.push(w);
    }
    NurbsSurface::try_new(
        curve.degree(),
        1,
        curve.knots().to_vec(),
        vec![0.0, 0.0, 1.0, 1.0],
        control,
        weights,
    )
}

/// Bilinearly blended Coons patch of four polynomial B-spline boundary curves, in B-spline
/// form: `bottom(u) = S(u, 0)`, `top(u) = S(u, 1)`, `left(v) = S(0, v)`, `right(v) = S(1, v)`.
/// `bottom`/`top` must share degree and knots, as must `left`/`right`, all weights 1, and the
/// corners must meet. The control net is the discrete Coons formula applied at the Greville
/// abscissae, which is exact because B-splines reproduce linear functions.
///
/// # Errors
/// [`GeomError::InvalidParameter`] for incompatible curves or corners apart by more than
/// 1e-9 of the patch size.
pub fn coons(
    bottom: &NurbsCurve,
    top: &NurbsCurve,
    left: &NurbsCurve,
    right: &NurbsCurve,
) -> Result<NurbsSurface, GeomError> {
    let bad = |reason: &str| GeomError::InvalidParameter {
        name: "boundary",
        reason: reason.into(),
    };
    if bottom.degree() != top.degree() || bottom.knots() != top.knots() {
        return Err(bad("bottom and top need the same degree and knots"));
    }
    if left.degree() != right.degree() || left.knots() != right.knots() {
        return Err(bad("left and right need the same degree and knots"));
    }
    for c in [bottom, top, left, right] {
        if c.weights().iter().any(|&w| w != 1.0) {
            return Err(bad("Coons boundaries must be polynomial (weights 1)"));
        }
        let k = c.knots();
        let p = c.degree();
        let n = c.control().len();
        if k[..=p].iter().any(|&x| x != k[0]) || k[n..].iter().any(|&x| x != k[n + p]) {
            return Err(bad("Coons boundaries must have clamped knot vectors"));
        }
    }
    let (b, t, l, r) = (
        bottom.control(),
        top.control(),
        left.control(),
        right.control(),
    );
    let (nu, nv) = (b.len(), l.len());
    let size = (b[nu - 1] - b[0]).norm() + (l[nv - 1] - l[0]).norm();
    let tol = 1e-9 * size.max(1e-300);
    let meet = |p: &Point3<f64>, q: &Point3<f64>| (p - q).norm() <= tol;
    let corners_meet = meet(&b[0], &l[0])
        && meet(&b[nu - 1], &r[0])
        && meet(&t[0], &l[nv - 1])
        && meet(&t[nu - 1], &r[nv - 1]);
    if !corners_meet {
        return Err(bad("boundary corners do not meet"));
    }
    let greville = |c: &NurbsCurve| -> Vec<f64> {
        let k = c.knots();
        let p = c.degree();
        let [a, z] = c.domain();
        (0..c.control().len())
            .map(|i| (k[i + 1..=i + p].iter().sum::<f64>() / p as f64 - a) / (z - a))
            .collect()
    };
    let gu = greville(bottom);
    let gv = greville(left);
    let mut control = Vec::with_capacity(nu * nv);
    for (i, &s) in gu.iter().enumerate() {
        for (j, &tt) in gv.iter().enumerate() {
            let ruled_v = b[i].coords * (1.0 - tt) + t[i].coords * tt;
            let ruled_u = l[j].coords * (1.0 - s) + r[j].coords * s;
            let bil = b[0].coords * ((1.0 - s) * (1.0 - tt))
                + b[nu - 1].coords * (s * (1.0 - tt))
                + t[0].coords * ((1.0 - s) * tt)
                + t[nu - 1].coords * (s * tt);
            control.push(Point3::from(ruled_v + ruled_u - bil));
        }
    }
    NurbsSurface::try_new(
        bottom.degree(),
        left.degree(),
        bottom.knots().to_vec(),
        left.knots().to_vec(),
        control,
        vec![1.0; nu * nv],
    )
}
