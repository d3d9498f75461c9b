//! Tensor-product NURBS surfaces and curves with exact evaluation, derivatives, curvature,
//! knot insertion and subdivision.
//!
//! * [`ParametricSurface`]: `eval`, `derivatives` (up to second order), `domain`, `normal`,
//!   and the differential geometry built on them ([`ParametricSurface::principal_curvatures`]
//!   from the first and second fundamental forms, seed 000 "curvatures from continuous
//!   B-spline surfaces"; [`ParametricSurface::closest_point`] by damped Newton in parameter
//!   space).
//! * [`NurbsSurface`]: validated by [`NurbsSurface::try_new`]; Cox-de Boor basis functions and
//!   their derivatives (The NURBS Book A2.2/A2.3), surface derivatives of the homogeneous
//!   surface (A3.6) turned rational by the quotient rule (A4.4); Boehm knot insertion (A5.1),
//!   refinement, splitting at a parameter and decomposition into Bezier patches (the
//!   subdivision the Oslo algorithm performs in Alpha_1). Exact primitives in [`construct`]:
//!   rational circle, sphere, cylinder, torus, disk, plane, surfaces of revolution and
//!   extrusion.
//! * [`NurbsCurve`]: the same for curves (profiles of extruded and revolved parts).
//!
//! # Sign convention
//! Curvatures are taken with respect to the unit normal `n = su x sv / |su x sv|` and are
//! positive where the surface curves away from `n` (the convention of
//! `marr_features::curvature`): a sphere whose normals point outward has `k1 = k2 = H = 1/r`.
//!
//! # Written by hand
//! No maintained Rust crate offers rational B-spline surfaces with second derivatives, knot
//! insertion and validation of untrusted input in a dependency this small (`truck-geometry`
//! has NURBS but pulls in the whole truck stack and panics on bad knot vectors), so the
//! algorithms of Piegl & Tiller's *The NURBS Book* are written out here.

pub mod basis;
pub mod construct;
mod curve;

pub use curve::{CurveDerivatives, NurbsCurve};

use crate::GeomError;
use nalgebra::{Matrix2, Point3, Vector2, Vector3, Vector4};

/// A point and its partial derivatives up to second order at one parameter `(u, v)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceDerivatives {
    /// Surface point (metres).
    pub p: Point3<f64>,
    /// dS/du (metres per unit of u).
    pub su: Vector3<f64>,
    /// dS/dv.
    pub sv: Vector3<f64>,
    /// d2S/du2.
    pub suu: Vector3<f64>,
    /// d2S/dudv.
    pub suv: Vector3<f64>,
    /// d2S/dv2.
    pub svv: Vector3<f64>,
}

/// Principal curvatures and directions at a surface point (see the module's sign convention).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PrincipalCurvatures {
    /// Larger principal curvature (1/m).
    pub k1: f64,
    /// Smaller principal curvature (1/m), `k2 <= k1`.
    pub k2: f64,
    /// Mean curvature `(k1 + k2) / 2` (1/m).
    pub mean: f64,
    /// Gaussian curvature `k1 k2` (1/m^2).
    pub gaussian: f64,
    /// Unit direction of `k1` in 3D (tangent to the surface).
    pub dir1: Vector3<f64>,
    /// Unit direction of `k2` in 3D, `normal x dir1`.
    pub dir2: Vector3<f64>,
    /// Unit normal `su x sv / |su x sv|` the signs refer to.
    pub normal: Vector3<f64>,
}

impl PrincipalCurvatures {
    fn nan() -> Self {
        let n = Vector3::repeat(f64::NAN);
        Self {
            k1: f64::NAN,
            k2: f64::NAN,
            mean: f64::NAN,
            gaussian: f64::NAN,
            dir1: n,
            dir2: n,
            normal: n,
        }
    }
}

/// Result of [`ParametricSurface::closest_point`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClosestPoint {
    /// Parameter u of the foot point.
    pub u: f64,
    /// Parameter v of the foot point.
    pub v: f64,
    /// The foot point on the surface (metres).
    pub point: Point3<f64>,
    /// Distance from the query to `point` (metres).
    pub distance: f64,
    /// Newton iterations used.
    pub iterations: usize,
}

/// A surface `S(u, v)` over a rectangular parameter domain with second derivatives.
pub trait ParametricSurface {
    /// Parameter domain `([u0, u1], [v0, v1])`.
    fn domain(&self) -> ([f64; 2], [f64; 2]);

    /// Point and first and second partial derivatives at `(u, v)`; parameters outside the
    /// domain are clamped to it, NaN parameters give NaN results.
    fn derivatives(&self, u: f64, v: f64) -> SurfaceDerivatives;

    /// The surface point at `(u, v)` (clamped to the domain).
    fn eval(&self, u: f64, v: f64) -> Point3<f64> {
        self.derivatives(u, v).p
    }

    /// Unit normal `su x sv / |su x sv|`; zero vector where the parametrisation is singular
    /// (e.g. at the pole of a sphere of revolution).
    fn normal(&self, u: f64, v: f64) -> Vector3<f64> {
        let d = self.derivatives(u, v);
        let n = d.su.cross(&d.sv);
        let l = n.norm();
        if l > 0.0 && l.is_finite() {
            n / l
        } else {
            Vector3::zeros()
        }
    }

    /// Principal curvatures from the first and second fundamental forms (seed 000: "the unit
    /// normal vector is found from the cross product of the first partial derivatives").
    /// All fields are NaN where `su x sv` vanishes.
    fn principal_curvatures(&self, u: f64, v: f64) -> PrincipalCurvatures {
        curvatures_from_derivatives(&self.derivatives(u, v))
    }

    /// Closest surface point to `query`, by damped Newton iteration in parameter space from
    /// `guess = (u, v)` (clamped to the domain). A local method: start near the answer.
    fn closest_point(&self, query: &Point3<f64>, guess: [f64; 2]) -> ClosestPoint {
        closest_point_newton(self, query, guess)
    }
}

/// Curvatures from a [`SurfaceDerivatives`] (shared by every [`ParametricSurface`]).
pub fn curvatures_from_derivatives(d: &SurfaceDerivatives) -> PrincipalCurvatures {
    let nc = d.su.cross(&d.sv);
    let len = nc.norm();
    if len.is_nan() || len <= 0.0 || !len.is_finite() {
        return PrincipalCurvatures::nan();
    }
    let n = nc / len;
    let (e, f, g) = (d.su.dot(&d.su), d.su.dot(&d.sv), d.sv.dot(&d.sv));
    // Positive where the surface bends away from n.
    let (l, m, nn) = (-d.suu.dot(&n), -d.suv.dot(&n), -d.svv.dot(&n));
    let det_i = e * g - f * f;
    if det_i.is_nan() || det_i <= 0.0 {
        return PrincipalCurvatures::nan();
    }
    let gaussian = (l * nn - m * m) / det_i;
    let mean = (e * nn - 2.0 * f * m + g * l) / (2.0 * det_i);
    let disc = (mean * mean - gaussian).max(0.0).sqrt();
    let (k1, k2) = (mean + disc, mean - disc);
    // Direction of k1: (II - k1 I)(du, dv) = 0; take the better-conditioned row.
    let r1 = Vector2::new(l - k1 * e, m - k1 * f);
    let r2 = Vector2::new(m - k1 * f, nn - k1 * g);
    let row = if r1.norm_squared() >= r2.norm_squared() {
        r1
    } else {
        r2
    };
    let scale = l.abs().max(m.abs()).max(nn.abs()).max(1e-300) * (e + g);
    let mut dir1 = if row.norm() > 1e-12 * scale {
        d.su * (-row.y) + d.sv * row.x
    } else {
        d.su // umbilic: every direction is principal
    };
    let dl = dir1.norm();
    dir1 = if dl > 0.0 {
        dir1 / dl
    } else {
        d.su / d.su.norm()
    };
    // Make dir1 exactly tangent and unit.
    dir1 = (dir1 - n * n.dot(&dir1)).normalize();
    let dir2 = n.cross(&dir1);
    PrincipalCurvatures {
        k1,
        k2,
        mean,
        gaussian,
        dir1,
        dir2,
        normal: n,
    }
}

fn clamp_param(x: f64, r: [f64; 2]) -> f64 {
    if x.is_nan() {
        x
    } else {
        x.clamp(r[0], r[1])
    }
}

fn closest_point_newton<S: ParametricSurface + ?Sized>(
    s: &S,
    q: &Point3<f64>,
    guess: [f64; 2],
) -> ClosestPoint {
    let (du, dv) = s.domain();
    let mut u = clamp_param(guess[0], du);
    let mut v = clamp_param(guess[1], dv);
    if u.is_nan() {
        u = 0.5 * (du[0] + du[1]);
    }
    if v.is_nan() {
        v = 0.5 * (dv[0] + dv[1]);
    }
    let mut d = s.derivatives(u, v);
    let mut dist2 = (d.p - q).norm_squared();
    let mut lambda = 1e-9;
    let mut it = 0;
    while it < 50 {
        it += 1;
        let r = d.p - q;
        let grad = Vector2::new(r.dot(&d.su), r.dot(&d.sv));
        let j = Matrix2::new(
            d.su.dot(&d.su) + r.dot(&d.suu),
            d.su.dot(&d.sv) + r.dot(&d.suv),
            d.su.dot(&d.sv) + r.dot(&d.suv),
            d.sv.dot(&d.sv) + r.dot(&d.svv),
        );
        let tr = (j[(0, 0)].abs() + j[(1, 1)].abs()).max(1e-300);
        let mut accepted = false;
        for _ in 0..30 {
            let jd = j + Matrix2::identity() * (lambda * tr);
            let Some(inv) = jd.try_inverse() else {
                lambda *= 10.0;
                continue;
            };
            let step = inv * grad;
            let nu = clamp_param(u - step.x, du);
            let nv = clamp_param(v - step.y, dv);
            let nd = s.derivatives(nu, nv);
            let nd2 = (nd.p - q).norm_squared();
            if nd2.is_finite() && nd2 <= dist2 {
                let moved = (nu - u).abs() + (nv - v).abs();
                u = nu;
                v = nv;
                d = nd;
                let improvement = dist2 - nd2;
                dist2 = nd2;
                lambda = (lambda * 0.1).max(1e-12);
                accepted = true;
                if moved < 1e-15 * (1.0 + u.abs() + v.abs()) || improvement <= 1e-30 {
                    return finish(u, v, d.p, dist2, it);
                }
                break;
            }
            lambda *= 10.0;
        }
        if !accepted {
            break;
        }
    }
    finish(u, v, d.p, dist2, it)
}

fn finish(u: f64, v: f64, p: Point3<f64>, dist2: f64, iterations: usize) -> ClosestPoint {
    ClosestPoint {
        u,
        v,
        point: p,
        distance: dist2.sqrt(),
        iterations,
    }
}

/// A tensor-product non-uniform rational B-spline surface.
///
/// Control points are stored row-major: `control[i * count_v + j]` is `P_ij`, `i` along u.
/// Fields are private so that every surface in existence has passed [`NurbsSurface::try_new`].
#[derive(Debug, Clone, PartialEq)]
pub struct NurbsSurface {
    degree_u: usize,
    degree_v: usize,
    knots_u: Vec<f64>,
    knots_v: Vec<f64>,
    control: Vec<Point3<f64>>,
    weights: Vec<f64>,
    count_u: usize,
    count_v: usize,
}

pub(crate) fn validate_points(control: &[Point3<f64>], weights: &[f64]) -> Result<(), GeomError> {
    if weights.len() != control.len() {
        return Err(GeomError::LengthMismatch {
            what: "weights".into(),
            expected: control.len(),
            got: weights.len(),
        });
    }
    if let Some(i) = control
        .iter()
        .position(|p| !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()))
    {
        return Err(GeomError::NonFinite { index: i });
    }
    if let Some(i) = weights.iter().position(|w| !(w.is_finite() && *w > 0.0)) {
        return Err(GeomError::InvalidWeight {
            index: i,
            value: weights[i],
        });
    }
    Ok(())
}

impl NurbsSurface {
    /// A validated NURBS surface. The control-point counts follow from the knot vectors:
    /// `count_u = knots_u.len() - degree_u - 1`, likewise for v.
    ///
    /// # Errors
    /// [`GeomError::InvalidParameter`] (degree 0 or above [`basis::MAX_DEGREE`], too few
    /// knots), [`GeomError::InvalidKnotVector`], [`GeomError::LengthMismatch`] (control or
    /// weights not `count_u * count_v`), [`GeomError::NonFinite`] (control point),
    /// [`GeomError::InvalidWeight`] (weight not finite and positive).
    ///
    /// # Example
    /// ```
    /// use marr_geom::nurbs::{NurbsSurface, ParametricSurface};
    /// use marr_geom::Point3;
    /// let plane = NurbsSurface::try_new(
    ///     1, 1, vec![0.0, 0.0, 1.0, 1.0], vec![0.0, 0.0, 1.0, 1.0],
    ///     vec![Point3::new(0.0, 0.0, 0.0), Point3::new(0.0, 1.0, 0.0),
    ///          Point3::new(1.0, 0.0, 0.0), Point3::new(1.0, 1.0, 0.0)],
    ///     vec![1.0; 4],
    /// ).unwrap();
    /// assert!((plane.eval(0.25, 0.5) - Point3::new(0.25, 0.5, 0.0)).norm() < 1e-15);
    /// assert!(NurbsSurface::try_new(1, 1, vec![0.0, 1.0, 0.0, 1.0], vec![0.0, 0.0, 1.0, 1.0],
    ///     vec![Point3::origin(); 4], vec![1.0; 4]).is_err());
    /// ```
    pub fn try_new(
        degree_u: usize,
        degree_v: usize,
        knots_u: Vec<f64>,
        knots_v: Vec<f64>,
        control: Vec<Point3<f64>>,
        weights: Vec<f64>,
    ) -> Result<Self, GeomError> {
        let count = |dir: &'static str, knots: &[f64], p: usize| {
            knots
                .len()
                .checked_sub(p + 1)
                .filter(|&c| c > 0)
                .ok_or_else(|| GeomError::InvalidKnotVector {
                    direction: dir,
                    reason: format!("{} knots cannot carry degree {p}", knots.len()),
                })
        };
        let count_u = count("u", &knots_u, degree_u)?;
        let count_v = count("v", &knots_v, degree_v)?;
        basis::validate_knots("u", degree_u, count_u, &knots_u)?;
        basis::validate_knots("v", degree_v, count_v, &knots_v)?;
        let expected = count_u
            .checked_mul(count_v)
            .ok_or(GeomError::InvalidParameter {
                name: "control",
                reason: "control-point count overflows".into(),
            })?;
        if control.len() != expected {
            return Err(GeomError::LengthMismatch {
                what: "control".into(),
                expected,
                got: control.len(),
            });
        }
        validate_points(&control, &weights)?;
        Ok(Self {
            degree_u,
            degree_v,
            knots_u,
            knots_v,
            control,
            weights,
            count_u,
            count_v,
        })
    }

    /// Degree in u.
    pub fn degree_u(&self) -> usize {
        self.degree_u
    }
    /// Degree in v.
    pub fn degree_v(&self) -> usize {
        self.degree_v
    }
    /// Knot vector in u.
    pub fn knots_u(&self) -> &[f64] {
        &self.knots_u
    }
    /// Knot vector in v.
    pub fn knots_v(&self) -> &[f64] {
        &self.knots_v
    }
    /// Control points, row-major `count_u x count_v` (metres).
    pub fn control(&self) -> &[Point3<f64>] {
        &self.control
    }
    /// Weights, same layout as [`Self::control`].
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }
    /// Number of control points along u.
    pub fn count_u(&self) -> usize {
        self.count_u
    }
    /// Number of control points along v.
    pub fn count_v(&self) -> usize {
        self.count_v
    }
    /// True when all weights are equal (a polynomial B-spline surface).
    pub fn is_polynomial(&self) -> bool {
        self.weights.iter().all(|w| *w == self.weights[0])
    }

    fn homogeneous(&self) -> Vec<Vector4<f64>> {
        self.control
            .iter()
            .zip(&self.weights)
            .map(|(p, &w)| Vector4::new(p.x * w, p.y * w, p.z * w, w))
            .collect()
    }

    fn from_homogeneous(
        degree_u: usize,
        degree_v: usize,
        knots_u: Vec<f64>,
        knots_v: Vec<f64>,
        hw: &[Vector4<f64>],
    ) -> Result<Self, GeomError> {
        let control = hw
            .iter()
            .map(|h| Point3::new(h.x / h.w, h.y / h.w, h.z / h.w))
            .collect();
        let weights = hw.iter().map(|h| h.w).collect();
        Self::try_new(degree_u, degree_v, knots_u, knots_v, control, weights)
    }

    /// Derivatives `A[k][l]` (k + l <= 2) of the homogeneous surface (A3.6).
    fn homogeneous_derivs(&self, u: f64, v: f64) -> [[Vector4<f64>; 3]; 3] {
        let (pu, pv) = (self.degree_u, self.degree_v);
        let su = basis::find_span(pu, self.count_u, &self.knots_u, u);
        let sv = basis::find_span(pv, self.count_v, &self.knots_v, v);
        // The stack path for the usual degrees (no allocation per evaluation).
        if let (Some(nu), Some(nv)) = (
            basis::ders_basis_2(su, u, pu, &self.knots_u),
            basis::ders_basis_2(sv, v, pv, &self.knots_v),
        ) {
            let mut temp = [Vector4::zeros(); basis::STACK_MAX_DEGREE + 1];
            return self.combine_derivs(su, sv, |k, r| nu[k][r], |l, s| nv[l][s], &mut temp[..=pv]);
        }
        let nu = basis::ders_basis(su, u, pu, 2, &self.knots_u);
        let nv = basis::ders_basis(sv, v, pv, 2, &self.knots_v);
        let mut temp = vec![Vector4::zeros(); pv + 1];
        self.combine_derivs(su, sv, |k, r| nu[k][r], |l, s| nv[l][s], &mut temp)
    }

    /// The homogeneous derivatives from the basis derivatives `nu(k, r)` and `nv(l, s)` at
    /// spans `su`, `sv` (`temp` holds `degree_v + 1` rows).
    fn combine_derivs(
        &self,
        su: usize,
        sv: usize,
        nu: impl Fn(usize, usize) -> f64,
        nv: impl Fn(usize, usize) -> f64,
        temp: &mut [Vector4<f64>],
    ) -> [[Vector4<f64>; 3]; 3] {
        let (pu, pv) = (self.degree_u, self.degree_v);
        let mut out = [[Vector4::zeros(); 3]; 3];
        for k in 0..=2 {
            for (s, t) in temp.iter_mut().enumerate() {
                *t = Vector4::zeros();
                for r in 0..=pu {
                    let i = su - pu + r;
                    let j = sv - pv + s;
                    let idx = i * self.count_v + j;
                    let w = self.weights[idx];
                    let p = &self.control[idx];
                    *t += Vector4::new(p.x * w, p.y * w, p.z * w, w) * nu(k, r);
                }
            }
            for l in 0..=(2 - k) {
                let mut acc = Vector4::zeros();
                for (s, t) in temp.iter().enumerate() {
                    acc += t * nv(l, s);
                }
                out[k][l] = acc;
            }
        }
        out
    }

    /// Inserts knot `u` into the u knot vector `times` times (Boehm, A5.1); the surface
    /// stays geometrically identical.
    ///
    /// # Errors
    /// [`GeomError::InvalidParameter`] when `u` is not strictly inside the domain or the
    /// multiplicity would exceed the degree.
    pub fn insert_knot_u(&self, u: f64, times: usize) -> Result<Self, GeomError> {
        let hw = self.homogeneous();
        let (nu, nv) = (self.count_u, self.count_v);
        let mut new_cols = Vec::with_capacity(nv);
        let mut new_knots = Vec::new();
        for j in 0..nv {
            let col: Vec<Vector4<f64>> = (0..nu).map(|i| hw[i * nv + j]).collect();
            let (k, c) = insert_knot_h(self.degree_u, &self.knots_u, &col, u, times, "u")?;
            new_knots = k;
            new_cols.push(c);
        }
        let nnu = nu + times;
        let mut out = vec![Vector4::zeros(); nnu * nv];
        for (j, col) in new_cols.iter().enumerate() {
            for (i, h) in col.iter().enumerate() {
                out[i * nv + j] = *h;
            }
        }
        Self::from_homogeneous(
            self.degree_u,
            self.degree_v,
            new_knots,
            self.knots_v.clone(),
            &out,
        )
    }

    /// Inserts knot `v` into the v knot vector `times` times (Boehm, A5.1).
    ///
    /// # Errors
    /// As [`Self::insert_knot_u`].
    pub fn insert_knot_v(&self, v: f64, times: usize) -> Result<Self, GeomError> {
        Ok(self.transpose().insert_knot_u(v, times)?.transpose())
    }

    /// Inserts every knot of `us` (each once, any order) into the u knot vector.
    ///
    /// # Errors
    /// As [`Self::insert_knot_u`].
    pub fn refine_u(&self, us: &[f64]) -> Result<Self, GeomError> {
        let mut s = self.clone();
        for &u in us {
            s = s.insert_knot_u(u, 1)?;
        }
        Ok(s)
    }

    /// Inserts every knot of `vs` into the v knot vector.
    ///
    /// # Errors
    /// As [`Self::insert_knot_u`].
    pub fn refine_v(&self, vs: &[f64]) -> Result<Self, GeomError> {
        Ok(self.transpose().refine_u(vs)?.transpose())
    }

    /// Splits the surface at `u` (strictly inside the domain) into the pieces over
    /// `[u0, u]` and `[u, u1]`, each geometrically identical to its part of `self`.
    ///
    /// # Errors
    /// [`GeomError::InvalidParameter`] when `u` is not strictly inside the domain.
    pub fn split_u(&self, u: f64) -> Result<(Self, Self), GeomError> {
        let p = self.degree_u;
        let s = multiplicity(&self.knots_u, u);
        let ins = if s >= p {
            self.clone()
        } else {
            self.insert_knot_u(u, p - s)?
        };
        check_inside(&ins.knots_u, p, ins.count_u, u, "u")?;
        let k = ins.knots_u.iter().rposition(|&x| x == u).unwrap_or(p);
        let nv = ins.count_v;
        let mut lk: Vec<f64> = ins.knots_u[..=k].to_vec();
        lk.push(u);
        let mut rk = vec![u];
        rk.extend_from_slice(&ins.knots_u[k - p + 1..]);
        let split = |range: std::ops::Range<usize>| {
            let mut c = Vec::with_capacity(range.len() * nv);
            let mut w = Vec::with_capacity(range.len() * nv);
            for i in range {
                c.extend_from_slice(&ins.control[i * nv..(i + 1) * nv]);
                w.extend_from_slice(&ins.weights[i * nv..(i + 1) * nv]);
            }
            (c, w)
        };
        let (lc, lw) = split(0..k - p + 1);
        let (rc, rw) = split(k - p..ins.count_u);
        let left = Self::try_new(p, self.degree_v, lk, self.knots_v.clone(), lc, lw)?;
        let right = Self::try_new(p, self.degree_v, rk, self.knots_v.clone(), rc, rw)?;
        Ok((left, right))
    }

    /// Splits at `v` (strictly inside the domain).
    ///
    /// # Errors
    /// As [`Self::split_u`].
    pub fn split_v(&self, v: f64) -> Result<(Self, Self), GeomError> {
        let (a, b) = self.transpose().split_u(v)?;
        Ok((a.transpose(), b.transpose()))
    }

    /// Splits at every distinct interior knot in both directions; for clamped knot vectors
    /// the pieces are Bezier patches. Returned row-major (u outer, v inner).
    ///
    /// # Errors
    /// Only on internal inconsistency (never for a valid surface).
    pub fn to_bezier_patches(&self) -> Result<Vec<Self>, GeomError> {
        let mut strips = vec![self.clone()];
        for u in interior_knots(&self.knots_u, self.degree_u, self.count_u) {
            let Some(last) = strips.pop() else { break };
            let (a, b) = last.split_u(u)?;
            strips.push(a);
            strips.push(b);
        }
        let mut out = Vec::new();
        for strip in strips {
            let mut cols = vec![strip.clone()];
            for v in interior_knots(&strip.knots_v, strip.degree_v, strip.count_v) {
                let Some(last) = cols.pop() else { break };
                let (a, b) = last.split_v(v)?;
                cols.push(a);
                cols.push(b);
            }
            out.extend(cols);
        }
        Ok(out)
    }

    /// The same surface with u and v exchanged (the normal flips).
    pub fn transpose(&self) -> Self {
        let (nu, nv) = (self.count_u, self.count_v);
        let mut control = Vec::with_capacity(nu * nv);
        let mut weights = Vec::with_capacity(nu * nv);
        for j in 0..nv {
            for i in 0..nu {
                control.push(self.control[i * nv + j]);
                weights.push(self.weights[i * nv + j]);
            }
        }
        Self {
            degree_u: self.degree_v,
            degree_v: self.degree_u,
            knots_u: self.knots_v.clone(),
            knots_v: self.knots_u.clone(),
            control,
            weights,
            count_u: nv,
            count_v: nu,
        }
    }

    /// The same surface with the u direction reversed, `S'(u, v) = S(u0 + u1 - u, v)` (the
    /// normal flips).
    pub fn reverse_u(&self) -> Self {
        let (nu, nv) = (self.count_u, self.count_v);
        let mut control = Vec::with_capacity(nu * nv);
        let mut weights = Vec::with_capacity(nu * nv);
        for i in (0..nu).rev() {
            control.extend_from_slice(&self.control[i * nv..(i + 1) * nv]);
            weights.extend_from_slice(&self.weights[i * nv..(i + 1) * nv]);
        }
        Self {
            knots_u: reverse_knots(&self.knots_u),
            control,
            weights,
            ..self.clone()
        }
    }

    /// The same surface with the v direction reversed (the normal flips).
    pub fn reverse_v(&self) -> Self {
        self.transpose().reverse_u().transpose()
    }

    /// The surface moved rigidly: `world_from_model * S(u, v)` (rational surfaces are
    /// invariant under affine maps of their control points).
    pub fn transformed(&self, world_from_model: &nalgebra::Isometry3<f64>) -> Self {
        Self {
            control: self.control.iter().map(|p| world_from_model * p).collect(),
            ..self.clone()
        }
    }
}

pub(crate) fn reverse_knots(k: &[f64]) -> Vec<f64> {
    let (a, b) = (k[0], k[k.len() - 1]);
    k.iter().rev().map(|&x| a + b - x).collect()
}

pub(crate) fn multiplicity(knots: &[f64], u: f64) -> usize {
    knots.iter().filter(|&&k| k == u).count()
}

pub(crate) fn interior_knots(knots: &[f64], p: usize, n: usize) -> Vec<f64> {
    let (a, b) = (knots[p], knots[n]);
    let mut out: Vec<f64> = knots.iter().copied().filter(|&k| k > a && k < b).collect();
    out.dedup();
    out
}

fn check_inside(
    knots: &[f64],
    p: usize,
    n: usize,
    u: f64,
    dir: &'static str,
) -> Result<(), GeomError> {
    if !(u > knots[p] && u < knots[n]) {
        return Err(GeomError::InvalidParameter {
            name: "knot",
            reason: format!(
                "{dir} = {u} is not strictly inside the domain [{}, {}]",
                knots[p], knots[n]
            ),
        });
    }
    Ok(())
}

/// Boehm knot insertion on homogeneous control points (A5.1).
pub(crate) fn insert_knot_h(
    p: usize,
    knots: &[f64],
    ctrl: &[Vector4<f64>],
    u: f64,
    r: usize,
    dir: &'static str,
) -> Result<(Vec<f64>, Vec<Vector4<f64>>), GeomError> {
    let n = ctrl.len();
    check_inside(knots, p, n, u, dir)?;
    if r == 0 {
        return Ok((knots.to_vec(), ctrl.to_vec()));
    }
    let s = multiplicity(knots, u);
    if s + r > p {
        return Err(GeomError::InvalidParameter {
            name: "times",
            reason: format!(
                "inserting {dir} = {u} {r} times would give multiplicity {} > degree {p}",
                s + r
            ),
        });
    }
    let k = basis::find_span(p, n, knots, u);
    let np = n - 1;
    let mp = np + p + 1;
    let mut uq = Vec::with_capacity(knots.len() + r);
    uq.extend_from_slice(&knots[..=k]);
    uq.extend(std::iter::repeat_n(u, r));
    uq.extend_from_slice(&knots[k + 1..=mp]);
    let mut qw = vec![Vector4::zeros(); n + r];
    qw[..=(k - p)].copy_from_slice(&ctrl[..=(k - p)]);
    qw[(k - s + r)..=(np + r)].copy_from_slice(&ctrl[(k - s)..=np]);
    let mut rw: Vec<Vector4<f64>> = (0..=(p - s)).map(|i| ctrl[k - p + i]).collect();
    let mut l = k - p;
    for j in 1..=r {
        l = k - p + j;
        for i in 0..=(p - j - s) {
            let alpha = (u - knots[l + i]) / (knots[i + k + 1] - knots[l + i]);
            rw[i] = rw[i + 1] * alpha + rw[i] * (1.0 - alpha);
        }
        qw[l] = rw[0];
        qw[k + r - j - s] = rw[p - j - s];
    }
    if l + 1 < k - s {
        qw[(l + 1)..(k - s)].copy_from_slice(&rw[1..(k - s - l)]);
    }
    Ok((uq, qw))
}

/// Rational derivatives from homogeneous ones by the quotient rule (A4.4), order <= 2.
fn rational(a: &[[Vector4<f64>; 3]; 3]) -> SurfaceDerivatives {
    let xyz = |h: &Vector4<f64>| Vector3::new(h.x, h.y, h.z);
    let w = |k: usize, l: usize| a[k][l].w;
    let w00 = w(0, 0);
    let s00 = xyz(&a[0][0]) / w00;
    let s10 = (xyz(&a[1][0]) - s00 * w(1, 0)) / w00;
    let s01 = (xyz(&a[0][1]) - s00 * w(0, 1)) / w00;
    let s20 = (xyz(&a[2][0]) - s10 * (2.0 * w(1, 0)) - s00 * w(2, 0)) / w00;
    let s02 = (xyz(&a[0][2]) - s01 * (2.0 * w(0, 1)) - s00 * w(0, 2)) / w00;
    let s11 = (xyz(&a[1][1]) - s01 * w(1, 0) - s10 * w(0, 1) - s00 * w(1, 1)) / w00;
    SurfaceDerivatives {
        p: Point3::from(s00),
        su: s10,
        sv: s01,
        suu: s20,
        suv: s11,
        svv: s02,
    }
}

impl ParametricSurface for NurbsSurface {
    fn domain(&self) -> ([f64; 2], [f64; 2]) {
        (
            [self.knots_u[self.degree_u], self.knots_u[self.count_u]],
            [self.knots_v[self.degree_v], self.knots_v[self.count_v]],
        )
    }

    fn derivatives(&self, u: f64, v: f64) -> SurfaceDerivatives {
        let (du, dv) = self.domain();
        let (u, v) = (clamp_param(u, du), clamp_param(v, dv));
        let mut d = rational(&self.homogeneous_derivs(u, v));
        if u.is_nan() || v.is_nan() {
            let n = Vector3::repeat(f64::NAN);
            d = SurfaceDerivatives {
                p: Point3::from(n),
                su: n,
                sv: n,
                suu: n,
                suv: n,
                svv: n,
            };
        }
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bilinear_derivatives() {
        let s = construct::bilinear(
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(2.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
            Point3::new(2.0, 1.0, 1.0),
        )
        .unwrap();
        let d = s.derivatives(0.5, 0.5);
        assert!((d.p - Point3::new(1.0, 0.5, 0.25)).norm() < 1e-15);
        assert!((d.suv - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-14);
        assert!(d.suu.norm() < 1e-14);
    }
}
