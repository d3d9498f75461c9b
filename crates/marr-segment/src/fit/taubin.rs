//! Taubin's generalized-eigenvector quadric fit (GEVFIT; Taubin 1991, cited by seed 003).
//!
//! Minimises the approximate mean square distance
//! `eps^2 = sum_k w_k F(x_k)^2 / sum_k w_k |grad F(x_k)|^2` over the ten coefficients: with
//! `l(x)` the monomial vector (order of [`super::SurfaceModel`]), `M = sum w l l^T` and
//! `N = sum w sum_j (d l / d x_j)(d l / d x_j)^T`, the minimiser is the generalized
//! eigenvector of `M a = lambda N a` with the smallest `lambda`. `N` is singular (the
//! constant term has no gradient), so the constant is eliminated first
//! (`c = -m^T a' / m_cc`, `M' = M_11 - m m^T / m_cc`), then `M' a' = lambda N_11 a'` is
//! reduced to a symmetric 9x9 problem by the Cholesky factor of `N_11`.
//! Points are centred and scaled to unit RMS radius before the fit and the quadric is
//! mapped back afterwards, so the fit is invariant to translation and scale.

use super::{normalize_quadric, quadric_from_parts, quadric_monomials, quadric_parts};
use crate::SegmentError;
use nalgebra::{Point3, SMatrix, Vector3};

type M9 = SMatrix<f64, 9, 9>;

/// Unweighted Taubin fit; see [`fit_quadric_taubin_weighted`].
///
/// # Errors
/// As [`fit_quadric_taubin_weighted`].
///
/// # Example
/// ```
/// use marr_segment::fit::{fit_quadric_taubin, SurfaceModel};
/// use nalgebra::Point3;
/// // Points on the unit sphere.
/// let pts: Vec<_> = (0..50).map(|i| {
///     let (t, p) = (0.3 + 0.05 * i as f64, 0.7 * i as f64);
///     Point3::new(t.sin() * p.cos(), t.sin() * p.sin(), t.cos())
/// }).collect();
/// let q = fit_quadric_taubin(&pts).unwrap();
/// assert!(pts.iter().all(|p| q.sampson_distance(p) < 1e-9));
/// ```
pub fn fit_quadric_taubin(points: &[Point3<f64>]) -> Result<super::SurfaceModel, SegmentError> {
    fit_quadric_taubin_weighted(points, None)
}

/// Weighted Taubin fit of a general quadric (module docs).
///
/// # Errors
/// [`SegmentError::NotEnoughPoints`] below 9 points (or 9 points of positive weight),
/// [`SegmentError::Degenerate`] for non-finite input, weights of the wrong length, or points
/// whose gradient matrix `N_11` is singular (collinear or coplanar with an axis, coincident).
pub fn fit_quadric_taubin_weighted(
    points: &[Point3<f64>],
    weights: Option<&[f64]>,
) -> Result<super::SurfaceModel, SegmentError> {
    let degenerate = |reason: String| SegmentError::Degenerate {
        model: "quadric",
        reason,
    };
    if let Some(w) = weights {
        if w.len() != points.len() {
            return Err(degenerate(format!(
                "{} weights for {} points",
                w.len(),
                points.len()
            )));
        }
    }
    let wt = |i: usize| weights.map_or(1.0, |w| w[i]);
    let n_pos = (0..points.len()).filter(|&i| wt(i) > 0.0).count();
    if n_pos < 9 {
        return Err(SegmentError::NotEnoughPoints {
            model: "quadric",
            need: 9,
            got: n_pos,
        });
    }
    // Normalisation.
    let mut sw = 0.0;
    let mut c0 = Vector3::zeros();
    for (i, p) in points.iter().enumerate() {
        let w = wt(i);
        if !(w.is_finite() && w >= 0.0 && p.coords.iter().all(|v| v.is_finite())) {
            return Err(degenerate("non-finite point or weight".into()));
        }
        sw += w;
        c0 += w * p.coords;
    }
    c0 /= sw;
    let mut r2 = 0.0;
    for (i, p) in points.iter().enumerate() {
        r2 += wt(i) * (p.coords - c0).norm_squared();
    }
    let s = (r2 / sw).sqrt();
    if !(s > 0.0) {
        return Err(degenerate("coincident points".into()));
    }
    let mut m = SMatrix::<f64, 10, 10>::zeros();
    let mut n = M9::zeros();
    for (i, p) in points.iter().enumerate() {
        let w = wt(i);
        if w == 0.0 {
            continue;
        }
        let q = Point3::from((p.coords - c0) / s);
        let l = SMatrix::<f64, 10, 1>::from(quadric_monomials(&q));
        m += w * l * l.transpose();
        let (x, y, z) = (q.x, q.y, q.z);
        let gx =
            SMatrix::<f64, 9, 1>::from([2.0 * x, 0.0, 0.0, 2.0 * y, 2.0 * z, 0.0, 2.0, 0.0, 0.0]);
        let gy =
            SMatrix::<f64, 9, 1>::from([0.0, 2.0 * y, 0.0, 2.0 * x, 0.0, 2.0 * z, 0.0, 2.0, 0.0]);
        let gz =
            SMatrix::<f64, 9, 1>::from([0.0, 0.0, 2.0 * z, 0.0, 2.0 * x, 2.0 * y, 0.0, 0.0, 2.0]);
        n += w * (gx * gx.transpose() + gy * gy.transpose() + gz * gz.transpose());
    }
    let m22 = m[(9, 9)];
    let mv: SMatrix<f64, 9, 1> = m.fixed_view::<9, 1>(0, 9).into_owned();
    let m11: M9 = m.fixed_view::<9, 9>(0, 0).into_owned();
    let mr = m11 - mv * mv.transpose() / m22;
    // Cholesky of N_11, with a relative conditioning check.
    let trace = n.trace();
    let chol = n.cholesky().ok_or_else(|| {
        degenerate("gradient matrix N is singular (collinear/planar-axis points)".into())
    })?;
    let l = chol.l();
    let diag_min = (0..9).map(|i| l[(i, i)]).fold(f64::INFINITY, f64::min);
    if !(diag_min * diag_min > 1e-13 * trace) {
        return Err(degenerate(format!(
            "gradient matrix N is near-singular (pivot {:.3e}, trace {:.3e})",
            diag_min * diag_min,
            trace
        )));
    }
    let linv = l
        .solve_lower_triangular(&M9::identity())
        .ok_or_else(|| degenerate("triangular solve failed".into()))?;
    let c = linv * mr * linv.transpose();
    let c = (c + c.transpose()) * 0.5;
    let eig = c.symmetric_eigen();
    let (k, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .ok_or_else(|| degenerate("no eigenvalue".into()))?;
    let y = eig.eigenvectors.column(k).into_owned();
    let a9 = linv.transpose() * y;
    let cc = -(mv.dot(&a9)) / m22;
    let mut q = [0.0; 10];
    q[..9].copy_from_slice(a9.as_slice());
    q[9] = cc;
    // Back to the input frame: x' = (x - c0) / s.
    let (ap, bp, cp) = quadric_parts(&q);
    let a = ap / (s * s);
    let b = bp / s - ap * c0 / (s * s);
    let c = cp + c0.dot(&(ap * c0)) / (s * s) - 2.0 * bp.dot(&c0) / s;
    let coeffs = normalize_quadric(&quadric_from_parts(&a, &b, c));
    if !coeffs.iter().all(|v| v.is_finite()) {
        return Err(degenerate("non-finite coefficients".into()));
    }
    Ok(super::SurfaceModel::Quadric { coeffs })
}
