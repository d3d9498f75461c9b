//! Surface models of the segmentation (planes and general quadrics) and their fits
//! (seed 003, "Surface fitting").
//!
//! - [`SurfaceModel`]: a plane `n . x = d` or a quadric `x^T A x + 2 b . x + c = 0`, with the
//!   value, gradient, exact point-to-surface distance ([`distance`]) and normal.
//! - [`fit_plane`]: total least squares (centroid and smallest covariance eigenvector).
//! - [`taubin::fit_quadric_taubin`]: Taubin's generalized-eigenvector fit (GEVFIT), which
//!   minimises the approximate mean square distance `sum F^2 / sum |grad F|^2`.
//! - [`fit_surface`]: the seed's choice of plane or quadric from the ratio of the two smallest
//!   covariance eigenvalues, then a robust (iteratively reweighted, Cauchy weights on the
//!   Sampson / perpendicular distance) fit of the chosen model.
//!
//! # Written by hand
//! The Taubin reduction and the closest-point polynomial (small dense problems solved with
//! nalgebra's Cholesky, `SymmetricEigen` and Schur-based complex eigenvalues); 3x3 PCA uses
//! `marr_features::eigen::symmetric_eigen3`.

pub mod distance;
pub mod taubin;

use crate::SegmentError;
use marr_features::eigen::symmetric_eigen3;
use marr_geom::median::median_upper;
use nalgebra::{Matrix3, Point3, Vector3};
use serde::{Deserialize, Serialize};

pub use distance::{closest_point, ClosestPoint};
pub use taubin::{fit_quadric_taubin, fit_quadric_taubin_weighted};

/// Number of coefficients of a general quadric.
pub const QUADRIC_COEFFS: usize = 10;

/// A fitted surface.
///
/// Quadric coefficients are in the ABC-dataset order
/// `[A11, A22, A33, A12, A13, A23, b1, b2, b3, c]` of
/// `F(x) = x^T A x + 2 b . x + c`, i.e.
/// `F = A11 x^2 + A22 y^2 + A33 z^2 + 2 A12 xy + 2 A13 xz + 2 A23 yz + 2 b1 x + 2 b2 y + 2 b3 z + c`
/// (metres; the overall scale is arbitrary, fitted quadrics are normalised to
/// `|(A, b)|_2 = 1` over the nine non-constant coefficients).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum SurfaceModel {
    /// The plane `normal . x = d` (unit normal, `d` in metres). Fitted planes have their
    /// normal turned toward the sensor origin (`d < 0` for a plane in front of a pinhole).
    Plane {
        /// Unit normal.
        normal: Vector3<f64>,
        /// Offset (metres): `normal . x = d` on the plane.
        d: f64,
    },
    /// The quadric `x^T A x + 2 b . x + c = 0` (order in the type docs).
    Quadric {
        /// `[A11, A22, A33, A12, A13, A23, b1, b2, b3, c]`.
        coeffs: [f64; 10],
    },
}

/// The monomial vector `l(x)` with `F(x) = coeffs . l(x)` in the [`SurfaceModel`] order.
#[inline]
pub fn quadric_monomials(p: &Point3<f64>) -> [f64; 10] {
    let (x, y, z) = (p.x, p.y, p.z);
    [
        x * x,
        y * y,
        z * z,
        2.0 * x * y,
        2.0 * x * z,
        2.0 * y * z,
        2.0 * x,
        2.0 * y,
        2.0 * z,
        1.0,
    ]
}

/// The symmetric matrix `A` and vector `b` of quadric coefficients (order in [`SurfaceModel`]).
pub fn quadric_parts(c: &[f64; 10]) -> (Matrix3<f64>, Vector3<f64>, f64) {
    let a = Matrix3::new(c[0], c[3], c[4], c[3], c[1], c[5], c[4], c[5], c[2]);
    (a, Vector3::new(c[6], c[7], c[8]), c[9])
}

/// Coefficients from `A`, `b`, `c` (inverse of [`quadric_parts`]; `A` is symmetrised).
pub fn quadric_from_parts(a: &Matrix3<f64>, b: &Vector3<f64>, c: f64) -> [f64; 10] {
    let s = |i: usize, j: usize| 0.5 * (a[(i, j)] + a[(j, i)]);
    [
        a[(0, 0)],
        a[(1, 1)],
        a[(2, 2)],
        s(0, 1),
        s(0, 2),
        s(1, 2),
        b.x,
        b.y,
        b.z,
        c,
    ]
}

/// Normalises quadric coefficients to unit norm over the nine non-constant ones.
pub fn normalize_quadric(c: &[f64; 10]) -> [f64; 10] {
    let n = c[..9].iter().map(|v| v * v).sum::<f64>().sqrt();
    if n > 0.0 && n.is_finite() {
        c.map(|v| v / n)
    } else {
        *c
    }
}

impl SurfaceModel {
    /// The plane `normal . x = d` through `point`.
    pub fn plane_through(point: &Point3<f64>, normal: &Vector3<f64>) -> Self {
        let n = normal.normalize();
        SurfaceModel::Plane {
            normal: n,
            d: n.dot(&point.coords),
        }
    }

    /// The sphere `|x - center|^2 = r^2` as a quadric.
    pub fn sphere(center: &Point3<f64>, radius: f64) -> Self {
        let b = -center.coords;
        SurfaceModel::Quadric {
            coeffs: normalize_quadric(&quadric_from_parts(
                &Matrix3::identity(),
                &b,
                center.coords.norm_squared() - radius * radius,
            )),
        }
    }

    /// The circular cylinder of `radius` about the line through `axis_point` along `axis`,
    /// as a quadric: `|x - a|^2 - ((x - a) . u)^2 = r^2`.
    pub fn cylinder(axis_point: &Point3<f64>, axis: &Vector3<f64>, radius: f64) -> Self {
        let u = axis.normalize();
        let a = Matrix3::identity() - u * u.transpose();
        let p0 = axis_point.coords;
        let b = -(a * p0);
        let c = p0.dot(&(a * p0)) - radius * radius;
        SurfaceModel::Quadric {
            coeffs: normalize_quadric(&quadric_from_parts(&a, &b, c)),
        }
    }

    /// The circular cone with apex `apex`, axis `axis` and half-angle `half_angle_rad`:
    /// `((x - a) . u)^2 cos^2 - |x - a|^2 + ... = 0`, i.e.
    /// `(x-a)^T (cos^2 I - u u^T) (x-a) = 0`.
    pub fn cone(apex: &Point3<f64>, axis: &Vector3<f64>, half_angle_rad: f64) -> Self {
        let u = axis.normalize();
        let c2 = half_angle_rad.cos().powi(2);
        let a = Matrix3::identity() * c2 - u * u.transpose();
        let p0 = apex.coords;
        let b = -(a * p0);
        let c = p0.dot(&(a * p0));
        SurfaceModel::Quadric {
            coeffs: normalize_quadric(&quadric_from_parts(&a, &b, c)),
        }
    }

    /// The algebraic value `F(p)` (signed distance for a plane).
    #[inline]
    pub fn value(&self, p: &Point3<f64>) -> f64 {
        match self {
            SurfaceModel::Plane { normal, d } => normal.dot(&p.coords) - d,
            SurfaceModel::Quadric { coeffs } => {
                let m = quadric_monomials(p);
                coeffs.iter().zip(&m).map(|(a, b)| a * b).sum()
            }
        }
    }

    /// The gradient `grad F(p)` (the unit normal for a plane).
    #[inline]
    pub fn gradient(&self, p: &Point3<f64>) -> Vector3<f64> {
        match self {
            SurfaceModel::Plane { normal, .. } => *normal,
            SurfaceModel::Quadric { coeffs: c } => {
                let (x, y, z) = (p.x, p.y, p.z);
                2.0 * Vector3::new(
                    c[0] * x + c[3] * y + c[4] * z + c[6],
                    c[3] * x + c[1] * y + c[5] * z + c[7],
                    c[4] * x + c[5] * y + c[2] * z + c[8],
                )
            }
        }
    }

    /// The Sampson (first-order) distance `|F(p)| / |grad F(p)|` (metres; exact for planes).
    #[inline]
    pub fn sampson_distance(&self, p: &Point3<f64>) -> f64 {
        let g = self.gradient(p).norm();
        if g > 0.0 {
            self.value(p).abs() / g
        } else {
            f64::INFINITY
        }
    }

    /// The exact perpendicular distance from `p` to the surface (metres); see
    /// [`distance::closest_point`]. `INFINITY` for an empty (imaginary) quadric.
    pub fn distance(&self, p: &Point3<f64>) -> f64 {
        match self {
            SurfaceModel::Plane { .. } => self.value(p).abs(),
            SurfaceModel::Quadric { .. } => closest_point(self, p)
                .map(|c| c.distance)
                .unwrap_or(f64::INFINITY),
        }
    }

    /// The unit surface normal at `p` (the normalised gradient; at a point off the surface
    /// this is the normal of the level set through `p`). Sign is the gradient's.
    pub fn normal_at(&self, p: &Point3<f64>) -> Option<Vector3<f64>> {
        let g = self.gradient(p);
        let n = g.norm();
        (n > 0.0 && n.is_finite()).then(|| g / n)
    }

    /// Whether this is a plane.
    pub fn is_plane(&self) -> bool {
        matches!(self, SurfaceModel::Plane { .. })
    }

    /// A short name: `plane` or `quadric`.
    pub fn kind(&self) -> &'static str {
        match self {
            SurfaceModel::Plane { .. } => "plane",
            SurfaceModel::Quadric { .. } => "quadric",
        }
    }
}

/// Which model [`fit_surface`] fits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelChoice {
    /// The seed's rule (covariance eigenvalue ratio, then the residual fallback).
    Auto,
    /// Always a plane.
    Plane,
    /// Always a general quadric.
    Quadric,
}

/// Parameters of [`fit_surface`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FitParams {
    /// Plane if `lambda_mid / lambda_min` of the covariance exceeds this (seed 003, "Surface
    /// fitting": the seed gives no value; 1e3 separates a 0.5 mm-noise plane of 10 mm extent
    /// (ratio ~ 30 per mm^2 of extent... measured ~ 1e3 at 20 mm) from a 15 mm radius
    /// cylinder patch (ratio ~ 10)).
    pub plane_eigen_ratio: f64,
    /// Inlier distance of the robust fit and of the plane fallback (metres): when the ratio
    /// rule asks for a quadric but 95% of the plane residuals are within this, the plane is
    /// kept (Occam's razor; a plane is a degenerate quadric).
    pub inlier_distance_m: f64,
    /// Iteratively-reweighted passes (Cauchy weights `1 / (1 + (r / (2.385 s))^2)`, `s` the
    /// larger of 1.4826 MAD of the residuals and `inlier_distance_m / 1.96`); 0 = plain
    /// least squares.
    pub irls_iterations: usize,
    /// Model choice.
    pub choice: ModelChoice,
    /// Noise-consistency test of the [`ModelChoice::Auto`] rule, in sensor noise sigmas
    /// (`sigma = inlier_distance_m / 1.96`, `tau` being the 95th percentile residual): a
    /// region the eigenvalue ratio calls planar stays a plane when the RMS of its plane
    /// residuals is within this many sigmas (no quadric fit); any region stays a plane when
    /// the robust sigma (1.4826 MAD) of its plane residuals is; otherwise the plane and the
    /// quadric compete by BIC. `0` selects the residual rule instead: a plane only when 95 %
    /// of its residuals are within `inlier_distance_m`, else the quadric.
    #[serde(default = "default_plane_rms_factor")]
    pub plane_rms_factor: f64,
}

fn default_plane_rms_factor() -> f64 {
    1.1
}

/// Whether BIC prefers the quadric (9 parameters) over the plane (3) for `n` points with
/// residual sums of squares `rss_plane` and `rss_quadric`:
/// `n ln(rss_plane / rss_quadric) > 6 ln n` (Gaussian residuals of unknown variance).
pub fn bic_prefers_quadric(n: usize, rss_plane: f64, rss_quadric: f64) -> bool {
    if !(rss_quadric > 0.0) || n < 10 {
        return rss_plane > 0.0 && rss_quadric == 0.0 && n >= 10;
    }
    let n_f = n as f64;
    n_f * (rss_plane / rss_quadric).ln() > 6.0 * n_f.ln()
}

impl Default for FitParams {
    fn default() -> Self {
        Self {
            plane_eigen_ratio: 1e3,
            inlier_distance_m: 1e-3,
            irls_iterations: 4,
            choice: ModelChoice::Auto,
            plane_rms_factor: default_plane_rms_factor(),
        }
    }
}

/// A fitted surface with its residuals.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SurfaceFit {
    /// The surface.
    pub model: SurfaceModel,
    /// RMS of the perpendicular (Sampson for quadrics) residuals over all points (metres).
    pub rms_residual_m: f64,
    /// Covariance eigenvalues, ascending (m^2).
    pub eigenvalues: [f64; 3],
    /// Number of points.
    pub n_points: usize,
}

fn covariance(points: &[Point3<f64>], w: Option<&[f64]>) -> (Point3<f64>, Matrix3<f64>) {
    let mut sw = 0.0;
    let mut mean = Vector3::zeros();
    for (i, p) in points.iter().enumerate() {
        let wi = w.map_or(1.0, |w| w[i]);
        sw += wi;
        mean += wi * p.coords;
    }
    let mean = mean / sw.max(f64::MIN_POSITIVE);
    let mut cov = Matrix3::zeros();
    for (i, p) in points.iter().enumerate() {
        let wi = w.map_or(1.0, |w| w[i]);
        let d = p.coords - mean;
        cov += wi * d * d.transpose();
    }
    (Point3::from(mean), cov / sw.max(f64::MIN_POSITIVE))
}

fn check_finite(points: &[Point3<f64>], model: &'static str) -> Result<(), SegmentError> {
    if points
        .iter()
        .any(|p| !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()))
    {
        return Err(SegmentError::Degenerate {
            model,
            reason: "non-finite point".into(),
        });
    }
    Ok(())
}

/// Weighted total-least-squares plane (normal turned toward the origin, i.e. a sensor at the
/// origin).
///
/// # Errors
/// [`SegmentError::NotEnoughPoints`] below 3 points, [`SegmentError::Degenerate`] for
/// non-finite, coincident or collinear points.
pub fn fit_plane_weighted(
    points: &[Point3<f64>],
    weights: Option<&[f64]>,
) -> Result<SurfaceModel, SegmentError> {
    if points.len() < 3 {
        return Err(SegmentError::NotEnoughPoints {
            model: "plane",
            need: 3,
            got: points.len(),
        });
    }
    check_finite(points, "plane")?;
    let (c, cov) = covariance(points, weights);
    let e = symmetric_eigen3(&cov);
    let scale = e.values[2].max(0.0);
    if !(scale > 0.0) || e.values[1] <= 1e-14 * scale {
        return Err(SegmentError::Degenerate {
            model: "plane",
            reason: format!(
                "points are coincident or collinear (covariance eigenvalues {:?})",
                e.values
            ),
        });
    }
    let mut n = e.vectors[0];
    if n.dot(&c.coords) > 0.0 {
        n = -n;
    }
    Ok(SurfaceModel::plane_through(&c, &n))
}

/// Total-least-squares plane through `points` (seed 003: centroid and smallest eigenvector
/// of the sample covariance).
///
/// # Errors
/// As [`fit_plane_weighted`].
///
/// # Example
/// ```
/// use marr_segment::fit::{fit_plane, SurfaceModel};
/// use nalgebra::Point3;
/// let pts: Vec<_> = (0..25).map(|i| Point3::new((i % 5) as f64, (i / 5) as f64, 2.0)).collect();
/// let SurfaceModel::Plane { normal, d } = fit_plane(&pts).unwrap() else { panic!() };
/// assert!((normal.z.abs() - 1.0).abs() < 1e-12 && (d.abs() - 2.0).abs() < 1e-12);
/// ```
pub fn fit_plane(points: &[Point3<f64>]) -> Result<SurfaceModel, SegmentError> {
    fit_plane_weighted(points, None)
}

/// Residuals used by the robust fit: exact for planes, Sampson for quadrics.
fn residuals(model: &SurfaceModel, points: &[Point3<f64>]) -> Vec<f64> {
    points.iter().map(|p| model.sampson_distance(p)).collect()
}

/// The `q`-quantile (0..1) of a slice (copies).
pub(crate) fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    let k = ((s.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    s.select_nth_unstable_by(k, f64::total_cmp);
    s[k]
}

fn cauchy_weights(r: &[f64], floor_sigma: f64) -> Vec<f64> {
    let mad = median_upper(&mut r.iter().map(|v| v.abs()).collect::<Vec<_>>());
    let s = (1.4826 * mad).max(floor_sigma).max(1e-12);
    let c = 2.385 * s;
    r.iter().map(|v| 1.0 / (1.0 + (v / c).powi(2))).collect()
}

/// Robust fit of one model kind by iterative reweighting (Cauchy weights on the residual).
///
/// # Errors
/// As [`fit_plane_weighted`] / [`fit_quadric_taubin_weighted`].
pub fn fit_model_robust(
    points: &[Point3<f64>],
    quadric: bool,
    params: &FitParams,
) -> Result<SurfaceModel, SegmentError> {
    let fit = |w: Option<&[f64]>| {
        if quadric {
            let q = fit_quadric_taubin_weighted(points, w)?;
            if is_plane_pair(&q, points) {
                return Err(SegmentError::Degenerate {
                    model: "quadric",
                    reason: "the fit is a pair of planes (rank-2 quadric)".into(),
                });
            }
            Ok(q)
        } else {
            fit_plane_weighted(points, w)
        }
    };
    let mut model = fit(None)?;
    for _ in 0..params.irls_iterations {
        let r = residuals(&model, points);
        let w = cauchy_weights(&r, params.inlier_distance_m / 1.96);
        match fit(Some(&w)) {
            Ok(m) => model = m,
            Err(_) => break,
        }
    }
    Ok(model)
}

/// Whether a quadric is (nearly) a pair of planes over the extent of `points`: the 4 x 4
/// matrix `[[A, b], [b^T, c]]`, expressed in the points' centred frame scaled to unit RMS
/// radius, has rank 2 (third singular value below 2 % of the first). Cylinders, cones and
/// every proper quadric have rank 3 or 4. A Taubin fit across a crease between two planes
/// returns such a plane pair; the segmentation rejects it.
pub fn is_plane_pair(model: &SurfaceModel, points: &[Point3<f64>]) -> bool {
    let SurfaceModel::Quadric { coeffs } = model else {
        return false;
    };
    if points.is_empty() {
        return false;
    }
    let (c0, cov) = covariance(points, None);
    let s = cov.trace().sqrt();
    if !(s > 0.0) {
        return false;
    }
    let (a, b, _) = quadric_parts(coeffs);
    let a2 = a * (s * s);
    let b2 = (a * c0.coords + b) * s;
    let c2 = model.value(&c0);
    let mut q = nalgebra::Matrix4::zeros();
    q.fixed_view_mut::<3, 3>(0, 0).copy_from(&a2);
    q.fixed_view_mut::<3, 1>(0, 3).copy_from(&b2);
    q.fixed_view_mut::<1, 3>(3, 0).copy_from(&b2.transpose());
    q[(3, 3)] = c2;
    let mut sv: Vec<f64> = q.singular_values().iter().copied().collect();
    sv.sort_by(|x, y| y.total_cmp(x));
    sv[2] < 0.02 * sv[0]
}

/// The [`ModelChoice::Auto`] rule (see [`fit_surface`]).
fn select_model(
    points: &[Point3<f64>],
    ratio: f64,
    params: &FitParams,
) -> Result<SurfaceModel, SegmentError> {
    let plane = fit_model_robust(points, false, params);
    if points.len() < 10 {
        return plane;
    }
    let rss = |m: &SurfaceModel| residuals(m, points).iter().map(|v| v * v).sum::<f64>();
    let rss_plane = plane.as_ref().ok().map(rss);
    if params.plane_rms_factor == 0.0 {
        // The residual rule: a plane only when 95 % of its residuals are within tau.
        return match plane {
            Ok(pl) if quantile(&residuals(&pl, points), 0.95) <= params.inlier_distance_m => Ok(pl),
            pl => fit_model_robust(points, true, params).or(pl),
        };
    }
    if let (Ok(pl), Some(rp)) = (&plane, rss_plane) {
        let sigma = params.inlier_distance_m / 1.96;
        let rms = (rp / points.len() as f64).sqrt();
        if ratio > params.plane_eigen_ratio && rms <= params.plane_rms_factor * sigma {
            return Ok(*pl);
        }
        // Occam: a plane whose robust residual sigma matches the sensor's stays a plane
        // (robust, so mixed pixels or a neighbour's points do not promote it).
        let r: Vec<f64> = residuals(pl, points).iter().map(|v| v.abs()).collect();
        if 1.4826 * median_upper(&mut r.to_vec()) <= params.plane_rms_factor * sigma {
            return Ok(*pl);
        }
    }
    match (fit_model_robust(points, true, params), plane) {
        (Ok(q), Ok(pl)) => {
            let rp = rss_plane.unwrap_or(f64::INFINITY);
            Ok(if bic_prefers_quadric(points.len(), rp, rss(&q)) {
                q
            } else {
                pl
            })
        }
        (Ok(q), Err(_)) => Ok(q),
        (Err(_), Ok(pl)) => Ok(pl),
        (Err(e), Err(_)) => Err(e),
    }
}

/// Fits a plane or a quadric to `points` (seed 003 "Surface fitting"), robustly.
///
/// [`ModelChoice::Auto`]: the seed's rule (a plane when the ratio of the two smallest
/// covariance eigenvalues exceeds `plane_eigen_ratio`) is the fast path, taken when the
/// plane's residuals are also consistent with the sensor noise (`plane_rms_factor`); a
/// plane whose robust residual sigma is consistent with the noise is kept too; otherwise
/// both models are fitted and the Bayesian information criterion picks one
/// ([`bic_prefers_quadric`]). The seed's fixed ratio depends on the region's extent (a
/// 15 mm plane at 0.5 mm noise has a ratio near 100, a 40 mm radius cylinder strip one
/// above 1e3); BIC does not, so small planes stay planes and planar strips of gently
/// curved surfaces become quadrics.
///
/// # Errors
/// [`SegmentError::NotEnoughPoints`] / [`SegmentError::Degenerate`] when no model can be fitted
/// (a quadric needs 9 points; collinear points fit nothing).
pub fn fit_surface(points: &[Point3<f64>], params: &FitParams) -> Result<SurfaceFit, SegmentError> {
    check_finite(points, "surface")?;
    if points.len() < 3 {
        return Err(SegmentError::NotEnoughPoints {
            model: "plane",
            need: 3,
            got: points.len(),
        });
    }
    let (_, cov) = covariance(points, None);
    let e = symmetric_eigen3(&cov);
    let ratio = e.values[1] / e.values[0].max(f64::MIN_POSITIVE);
    let model = match params.choice {
        ModelChoice::Plane => fit_model_robust(points, false, params)?,
        ModelChoice::Quadric => fit_model_robust(points, true, params)?,
        ModelChoice::Auto => select_model(points, ratio, params)?,
    };
    let r = residuals(&model, points);
    let rms = (r.iter().map(|v| v * v).sum::<f64>() / r.len() as f64).sqrt();
    Ok(SurfaceFit {
        model,
        rms_residual_m: rms,
        eigenvalues: e.values,
        n_points: points.len(),
    })
}
