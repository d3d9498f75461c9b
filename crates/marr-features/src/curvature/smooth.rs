//! Curvature-consistency smoothing of a range image's Darboux frames (seed 001, 4.1.2:
//! "an iterative curvature smoothing algorithm based on the curvature consistency criterion
//! (Ferrie, Mathur and Soucy 1993) ... 15 iterations").
//!
//! Seed 001 only cites the method; this is the Ferrie et al. scheme as reconstructed here
//! (the cited paper's equations are not in the seed):
//! each pixel `i` carries a Darboux frame `(n, d1, d2, k1, k2)`. Every valid neighbour `j`
//! in the 3x3 window **predicts** the frame at `i` by extrapolating its own osculating
//! paraboloid `w = -(k1 x^2 + k2 y^2)/2` (in `j`'s frame, `w` along `n_j`) to the position of
//! `i`: the predicted normal is the paraboloid's normal there, the predicted curvature
//! tensor `k1 d1 d1ᵀ + k2 d2 d2ᵀ` is carried along by the minimal rotation from `n_j` to the
//! predicted normal. Predictions whose normal differs from `i`'s current normal by more than
//! `max_normal_angle_rad`, or that come across a depth discontinuity, are **inconsistent**
//! and ignored (this keeps creases and occluding edges sharp). The new frame is the average
//! of the consistent predictions and of `i`'s own frame (weight `self_weight`): normal =
//! normalised mean normal, curvature tensor = mean tensor projected onto the new tangent
//! plane and re-diagonalised. All pixels update at once (Jacobi), `iterations` times.

use super::{CurvatureField, LocalCurvature};
use crate::FeatureError;
use marr_geom::{Matrix3, RangeImage, Vector3};
use rayon::prelude::*;

/// Parameters of the curvature-consistency smoothing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmoothingParams {
    /// Number of Jacobi iterations (seed 001: 15).
    pub iterations: usize,
    /// A neighbour's predicted normal must be within this angle of the current normal
    /// (radians; default 20 degrees).
    pub max_normal_angle_rad: f64,
    /// Weight of the pixel's own frame in the average (neighbours weigh 1 each).
    pub self_weight: f64,
    /// Neighbours whose depth differs from the pixel's by more than this fraction of its
    /// depth are across a discontinuity and ignored (default 0.02).
    pub max_depth_step_rel: f64,
}

impl Default for SmoothingParams {
    fn default() -> Self {
        Self {
            iterations: 15,
            max_normal_angle_rad: 20f64.to_radians(),
            self_weight: 1.0,
            max_depth_step_rel: 0.02,
        }
    }
}

/// Minimal rotation taking unit `a` to unit `b` (Rodrigues), as a matrix.
fn rotation_between(a: &Vector3<f64>, b: &Vector3<f64>) -> Matrix3<f64> {
    let v = a.cross(b);
    let c = a.dot(b);
    if c <= -1.0 + 1e-12 {
        return Matrix3::identity(); // opposite normals are rejected before this is used
    }
    let vx = v.cross_matrix();
    Matrix3::identity() + vx + vx * vx / (1.0 + c)
}

/// Curvature tensor `k1 d1 d1ᵀ + k2 d2 d2ᵀ`.
fn tensor(c: &LocalCurvature) -> Matrix3<f64> {
    c.dir1 * c.dir1.transpose() * c.k1 + c.dir2 * c.dir2.transpose() * c.k2
}

/// Principal curvatures and directions of tensor `t` restricted to the plane normal to `n`.
pub(crate) fn diagonalise_in_plane(t: &Matrix3<f64>, n: &Vector3<f64>) -> LocalCurvature {
    let helper = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = (helper - n * n.dot(&helper)).normalize();
    let e2 = n.cross(&e1);
    let a = e1.dot(&(t * e1));
    let b = 0.5 * (e1.dot(&(t * e2)) + e2.dot(&(t * e1)));
    let c = e2.dot(&(t * e2));
    let mid = 0.5 * (a + c);
    let rad = (0.25 * (a - c) * (a - c) + b * b).sqrt();
    let theta = 0.5 * (2.0 * b).atan2(a - c);
    let dir1 = e1 * theta.cos() + e2 * theta.sin();
    LocalCurvature {
        k1: mid + rad,
        k2: mid - rad,
        dir1,
        dir2: n.cross(&dir1),
        normal: *n,
    }
}

/// Runs the smoothing on a field computed from `img` (same size; NaN samples stay NaN).
///
/// # Errors
/// [`FeatureError::InvalidParameter`] for a size mismatch or invalid parameters.
pub fn smooth_range_image(
    img: &RangeImage,
    field: &CurvatureField,
    params: &SmoothingParams,
) -> Result<CurvatureField, FeatureError> {
    let (w, h) = (img.width, img.height);
    if field.len() != w * h || img.points.len() != w * h {
        return Err(FeatureError::InvalidParameter {
            name: "field",
            reason: format!("field has {} samples, image {} pixels", field.len(), w * h),
        });
    }
    let angle_ok = params.max_normal_angle_rad.is_finite() && params.max_normal_angle_rad > 0.0;
    let weight_ok = params.self_weight.is_finite() && params.self_weight >= 0.0;
    if !angle_ok || !weight_ok || !params.max_depth_step_rel.is_finite() {
        return Err(FeatureError::InvalidParameter {
            name: "smoothing",
            reason: format!("invalid {params:?}"),
        });
    }
    let cos_max = params.max_normal_angle_rad.cos();
    let mut cur: Vec<LocalCurvature> = (0..w * h).map(|i| field.local(i)).collect();
    for _ in 0..params.iterations {
        let next: Vec<LocalCurvature> = (0..w * h)
            .into_par_iter()
            .with_min_len(w.max(1))
            .map(|i| {
                let ci = &cur[i];
                if !ci.k1.is_finite() || !ci.normal.x.is_finite() {
                    return *ci;
                }
                let pi = img.points[i];
                let (row, col) = (i / w, i % w);
                let mut nsum = ci.normal * params.self_weight;
                let mut tsum = tensor(ci) * params.self_weight;
                let mut wsum = params.self_weight;
                for r in row.saturating_sub(1)..=(row + 1).min(h - 1) {
                    for c in col.saturating_sub(1)..=(col + 1).min(w - 1) {
                        let j = r * w + c;
                        let cj = &cur[j];
                        if j == i || !cj.k1.is_finite() || !cj.normal.x.is_finite() {
                            continue;
                        }
                        let pj = img.points[j];
                        if (pj.z - pi.z).abs() > params.max_depth_step_rel * pi.z.abs() {
                            continue;
                        }
                        let d = pi - pj;
                        let (x, y) = (d.dot(&cj.dir1), d.dot(&cj.dir2));
                        let Some(np) = (cj.normal + cj.dir1 * (cj.k1 * x) + cj.dir2 * (cj.k2 * y))
                            .try_normalize(1e-300)
                        else {
                            continue;
                        };
                        if np.dot(&ci.normal) < cos_max {
                            continue;
                        }
                        let rot = rotation_between(&cj.normal, &np);
                        nsum += np;
                        tsum += rot * tensor(cj) * rot.transpose();
                        wsum += 1.0;
                    }
                }
                match nsum.try_normalize(1e-300) {
                    Some(n) if wsum > 0.0 => diagonalise_in_plane(&(tsum / wsum), &n),
                    _ => *ci,
                }
            })
            .collect();
        cur = next;
    }
    Ok(CurvatureField::from_local(&cur))
}
