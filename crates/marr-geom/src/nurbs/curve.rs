//! Rational B-spline curves (profiles for extrusion and revolution).

use super::{basis, insert_knot_h, multiplicity, reverse_knots, validate_points};
use crate::GeomError;
use nalgebra::{Point3, Vector3, Vector4};

/// Point and first two derivatives of a curve at one parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurveDerivatives {
    /// Curve point (metres).
    pub p: Point3<f64>,
    /// dC/dt.
    pub d1: Vector3<f64>,
    /// d2C/dt2.
    pub d2: Vector3<f64>,
}

/// A non-uniform rational B-spline curve in 3D, validated by [`NurbsCurve::try_new`].
#[derive(Debug, Clone, PartialEq)]
pub struct NurbsCurve {
    degree: usize,
    knots: Vec<f64>,
    control: Vec<Point3<f64>>,
    weights: Vec<f64>,
}

impl NurbsCurve {
    /// A validated curve; the control count must be `knots.len() - degree - 1`.
    ///
    /// # Errors
    /// As [`super::NurbsSurface::try_new`].
    ///
    /// # Example
    /// ```
    /// use marr_geom::nurbs::NurbsCurve;
    /// use marr_geom::Point3;
    /// let c = NurbsCurve::try_new(1, vec![0.0, 0.0, 1.0, 1.0],
    ///     vec![Point3::origin(), Point3::new(2.0, 0.0, 0.0)], vec![1.0, 1.0]).unwrap();
    /// assert!((c.eval(0.5).x - 1.0).abs() < 1e-15);
    /// ```
    pub fn try_new(
        degree: usize,
        knots: Vec<f64>,
        control: Vec<Point3<f64>>,
        weights: Vec<f64>,
    ) -> Result<Self, GeomError> {
        basis::validate_knots("curve", degree, control.len(), &knots)?;
        validate_points(&control, &weights)?;
        Ok(Self {
            degree,
            knots,
            control,
            weights,
        })
    }

    /// Degree.
    pub fn degree(&self) -> usize {
        self.degree
    }
    /// Knot vector.
    pub fn knots(&self) -> &[f64] {
        &self.knots
    }
    /// Control points (metres).
    pub fn control(&self) -> &[Point3<f64>] {
        &self.control
    }
    /// Weights.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }
    /// Parameter domain `[t0, t1]`.
    pub fn domain(&self) -> [f64; 2] {
        [self.knots[self.degree], self.knots[self.control.len()]]
    }
    /// True when the first and last points coincide within `tol` metres.
    pub fn is_closed(&self, tol: f64) -> bool {
        let [a, b] = self.domain();
        (self.eval(a) - self.eval(b)).norm() <= tol
    }

    /// Point and derivatives at `t` (clamped to the domain; NaN gives NaN) by A2.3 + A4.2.
    pub fn derivatives(&self, t: f64) -> CurveDerivatives {
        let [a, b] = self.domain();
        if t.is_nan() {
            let n = Vector3::repeat(f64::NAN);
            return CurveDerivatives {
                p: Point3::from(n),
                d1: n,
                d2: n,
            };
        }
        let t = t.clamp(a, b);
        let p = self.degree;
        let span = basis::find_span(p, self.control.len(), &self.knots, t);
        let n = basis::ders_basis(span, t, p, 2, &self.knots);
        let mut h = [Vector4::zeros(); 3];
        for (k, hk) in h.iter_mut().enumerate() {
            for r in 0..=p {
                let i = span - p + r;
                let w = self.weights[i];
                let c = &self.control[i];
                *hk += Vector4::new(c.x * w, c.y * w, c.z * w, w) * n[k][r];
            }
        }
        let xyz = |v: &Vector4<f64>| Vector3::new(v.x, v.y, v.z);
        let c0 = xyz(&h[0]) / h[0].w;
        let c1 = (xyz(&h[1]) - c0 * h[1].w) / h[0].w;
        let c2 = (xyz(&h[2]) - c1 * (2.0 * h[1].w) - c0 * h[2].w) / h[0].w;
        CurveDerivatives {
            p: Point3::from(c0),
            d1: c1,
            d2: c2,
        }
    }

    /// The curve point at `t` (clamped to the domain).
    pub fn eval(&self, t: f64) -> Point3<f64> {
        self.derivatives(t).p
    }

    fn homogeneous(&self) -> Vec<Vector4<f64>> {
        self.control
            .iter()
            .zip(&self.weights)
            .map(|(p, &w)| Vector4::new(p.x * w, p.y * w, p.z * w, w))
            .collect()
    }

    fn from_h(degree: usize, knots: Vec<f64>, h: &[Vector4<f64>]) -> Result<Self, GeomError> {
        Self::try_new(
            degree,
            knots,
            h.iter()
                .map(|v| Point3::new(v.x / v.w, v.y / v.w, v.z / v.w))
                .collect(),
            h.iter().map(|v| v.w).collect(),
        )
    }

    /// Inserts knot `t` `times` times (Boehm, A5.1); the curve is unchanged.
    ///
    /// # Errors
    /// [`GeomError::InvalidParameter`] when `t` is not strictly inside the domain or the
    /// multiplicity would exceed the degree.
    pub fn insert_knot(&self, t: f64, times: usize) -> Result<Self, GeomError> {
        let (k, h) = insert_knot_h(
            self.degree,
            &self.knots,
            &self.homogeneous(),
            t,
            times,
            "curve",
        )?;
        Self::from_h(self.degree, k, &h)
    }

    /// Inserts each knot of `ts` once.
    ///
    /// # Errors
    /// As [`Self::insert_knot`].
    pub fn refine(&self, ts: &[f64]) -> Result<Self, GeomError> {
        let mut c = self.clone();
        for &t in ts {
            c = c.insert_knot(t, 1)?;
        }
        Ok(c)
    }

    /// Splits at `t` (strictly inside the domain) into two curves.
    ///
    /// # Errors
    /// As [`Self::insert_knot`].
    pub fn split(&self, t: f64) -> Result<(Self, Self), GeomError> {
        let p = self.degree;
        let s = multiplicity(&self.knots, t);
        let c = if s >= p {
            self.clone()
        } else {
            self.insert_knot(t, p - s)?
        };
        let [a, b] = c.domain();
        if !(t > a && t < b) {
            return Err(GeomError::InvalidParameter {
                name: "t",
                reason: format!("{t} is not strictly inside [{a}, {b}]"),
            });
        }
        let k = c.knots.iter().rposition(|&x| x == t).unwrap_or(p);
        let mut lk = c.knots[..=k].to_vec();
        lk.push(t);
        let mut rk = vec![t];
        rk.extend_from_slice(&c.knots[k - p + 1..]);
        let left = Self::try_new(
            p,
            lk,
            c.control[..=k - p].to_vec(),
            c.weights[..=k - p].to_vec(),
        )?;
        let right = Self::try_new(
            p,
            rk,
            c.control[k - p..].to_vec(),
            c.weights[k - p..].to_vec(),
        )?;
        Ok((left, right))
    }

    /// The same curve traversed backwards.
    pub fn reversed(&self) -> Self {
        Self {
            degree: self.degree,
            knots: reverse_knots(&self.knots),
            control: self.control.iter().rev().copied().collect(),
            weights: self.weights.iter().rev().copied().collect(),
        }
    }

    /// The curve moved rigidly.
    pub fn transformed(&self, world_from_model: &nalgebra::Isometry3<f64>) -> Self {
        Self {
            control: self.control.iter().map(|p| world_from_model * p).collect(),
            ..self.clone()
        }
    }

    /// A degree-1 polyline through `points` with knots at cumulative chord length
    /// normalised to `[0, 1]`.
    ///
    /// # Errors
    /// [`GeomError::InvalidParameter`] for fewer than two points or coincident neighbours,
    /// [`GeomError::NonFinite`] for non-finite points.
    pub fn polyline(points: &[Point3<f64>]) -> Result<Self, GeomError> {
        if points.len() < 2 {
            return Err(GeomError::InvalidParameter {
                name: "points",
                reason: format!("a polyline needs 2 points, got {}", points.len()),
            });
        }
        let mut acc = vec![0.0];
        for w in points.windows(2) {
            let d = (w[1] - w[0]).norm();
            if d.is_nan() || d <= 0.0 {
                return Err(GeomError::InvalidParameter {
                    name: "points",
                    reason: "coincident or non-finite consecutive points".into(),
                });
            }
            acc.push(acc[acc.len() - 1] + d);
        }
        let total = acc[acc.len() - 1];
        let mut knots = vec![0.0];
        knots.extend(acc.iter().map(|a| a / total));
        knots.push(1.0);
        Self::try_new(1, knots, points.to_vec(), vec![1.0; points.len()])
    }

    /// Uniform clamped B-spline of `degree` with the given control points (non-rational).
    ///
    /// # Errors
    /// As [`Self::try_new`].
    pub fn clamped_uniform(degree: usize, control: Vec<Point3<f64>>) -> Result<Self, GeomError> {
        let n = control.len();
        if n < degree + 1 || degree == 0 {
            return Err(GeomError::InvalidParameter {
                name: "control",
                reason: format!("{n} control points cannot carry degree {degree}"),
            });
        }
        let spans = n - degree;
        let mut knots = vec![0.0; degree + 1];
        for i in 1..spans {
            knots.push(i as f64 / spans as f64);
        }
        knots.extend(std::iter::repeat_n(1.0, degree + 1));
        let w = vec![1.0; n];
        Self::try_new(degree, knots, control, w)
    }

    /// Closed (periodic-looking) uniform B-spline through the wrap-around of `control`: the
    /// first `degree` control points are repeated at the end, knots uniform and unclamped,
    /// so the curve is closed and `C^(degree-1)` at the seam.
    ///
    /// # Errors
    /// As [`Self::try_new`].
    pub fn closed_uniform(degree: usize, control: &[Point3<f64>]) -> Result<Self, GeomError> {
        if control.len() < degree + 1 || degree == 0 {
            return Err(GeomError::InvalidParameter {
                name: "control",
                reason: format!(
                    "{} control points cannot carry a closed curve of degree {degree}",
                    control.len()
                ),
            });
        }
        let mut pts = control.to_vec();
        pts.extend_from_slice(&control[..degree]);
        let n = pts.len();
        let m = n + degree + 1;
        let knots: Vec<f64> = (0..m).map(|i| i as f64).collect();
        Self::try_new(degree, knots, pts, vec![1.0; n])
    }
}
