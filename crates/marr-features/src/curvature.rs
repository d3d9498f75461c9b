//! Principal curvatures, principal directions, mean and Gaussian curvature of range images
//! ([`curvature_range_image`], optional curvature-consistency smoothing in [`smooth`]),
//! unorganised clouds ([`cloud::curvature_cloud`]) and triangle meshes
//! ([`mesh::curvature_mesh`]).
//!
//! # Sign convention (shared with `marr_sim::analytic`)
//! Curvatures are taken with respect to the unit normal that points **toward the sensor**
//! (outward on a closed mesh) and are **positive where the surface curves away from that
//! normal**, i.e. convex toward the viewer: a sphere seen from outside has
//! `k1 = k2 = H = 1/r`, `K = 1/r^2`; a cylinder `k1 = 1/r`, `k2 = 0`. Always `k1 >= k2`,
//! `H = (k1 + k2)/2`, `K = k1 k2`. Units: 1/m and 1/m^2. Undefined values are NaN.
//!
//! # Range images: which frame the window is fitted in
//! A pinhole image's 5x5 window is not a regular grid in sensor x/y, and on an oblique
//! surface a graph over sensor x/y has large slopes (ill-conditioned and anisotropic). The
//! fitted graph `w = f(u, v)` is therefore expressed in the **tangent frame of the window's
//! PCA plane** (origin at the centre pixel's point, `w` along the PCA normal turned toward
//! the sensor, `u, v` along the two larger principal axes): slopes are small, the fit is
//! well conditioned and isotropic, and the fundamental forms of the graph at `(0, 0)` give
//! the curvature at the centre pixel. [`GridMethod::FiniteDifference`] instead differentiates
//! the 3D points `X(row, col)` as a parametric surface (central differences, seed 000) and
//! uses the fundamental forms of that parametrisation, which is exact for any sensor model.
//!
//! # Written by hand
//! The fits and fundamental forms (tiny least-squares problems; solved with nalgebra's
//! Cholesky), the curvature-consistency iteration, and the discrete mesh operators; PCA uses
//! [`crate::eigen::symmetric_eigen3`], parallel loops `rayon`, k-NN `marr_geom::neighbors`.

pub mod cloud;
pub mod mesh;
pub mod smooth;

use crate::FeatureError;
use marr_geom::{Matrix3, Point3, RangeImage, Vector3};
use nalgebra::{SMatrix, SVector};
use rayon::prelude::*;

/// Per-sample curvature: principal curvatures and directions, mean and Gaussian curvature,
/// and the normal they refer to (NaN where undefined).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CurvatureField {
    /// Larger principal curvature (1/m).
    pub k1: Vec<f64>,
    /// Smaller principal curvature (1/m).
    pub k2: Vec<f64>,
    /// Unit direction of `k1` (NaN vector where undefined or unknown).
    pub dir1: Vec<Vector3<f64>>,
    /// Unit direction of `k2`.
    pub dir2: Vec<Vector3<f64>>,
    /// Mean curvature `(k1 + k2)/2` (1/m).
    pub mean: Vec<f64>,
    /// Gaussian curvature `k1 k2` (1/m^2).
    pub gaussian: Vec<f64>,
    /// The unit normal (toward the sensor / outward) the signs refer to.
    pub normals: Vec<Vector3<f64>>,
}

/// Curvature at one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalCurvature {
    /// Larger principal curvature (1/m).
    pub k1: f64,
    /// Smaller principal curvature (1/m).
    pub k2: f64,
    /// Unit direction of `k1`.
    pub dir1: Vector3<f64>,
    /// Unit direction of `k2`.
    pub dir2: Vector3<f64>,
    /// Unit normal the signs refer to.
    pub normal: Vector3<f64>,
}

impl LocalCurvature {
    /// All-NaN value for undefined samples.
    pub const NAN: LocalCurvature = LocalCurvature {
        k1: f64::NAN,
        k2: f64::NAN,
        dir1: Vector3::new(f64::NAN, f64::NAN, f64::NAN),
        dir2: Vector3::new(f64::NAN, f64::NAN, f64::NAN),
        normal: Vector3::new(f64::NAN, f64::NAN, f64::NAN),
    };
}

impl CurvatureField {
    /// A field of `n` undefined (NaN) samples.
    pub fn nan(n: usize) -> Self {
        Self::from_local(&vec![LocalCurvature::NAN; n])
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.k1.len()
    }

    /// Whether the field has no sample.
    pub fn is_empty(&self) -> bool {
        self.k1.is_empty()
    }

    /// Builds the field from per-sample values.
    pub fn from_local(v: &[LocalCurvature]) -> Self {
        Self {
            k1: v.iter().map(|c| c.k1).collect(),
            k2: v.iter().map(|c| c.k2).collect(),
            dir1: v.iter().map(|c| c.dir1).collect(),
            dir2: v.iter().map(|c| c.dir2).collect(),
            mean: v.iter().map(|c| 0.5 * (c.k1 + c.k2)).collect(),
            gaussian: v.iter().map(|c| c.k1 * c.k2).collect(),
            normals: v.iter().map(|c| c.normal).collect(),
        }
    }

    /// The sample `i` (NaN beyond the end).
    pub fn local(&self, i: usize) -> LocalCurvature {
        if i >= self.len() {
            return LocalCurvature::NAN;
        }
        LocalCurvature {
            k1: self.k1[i],
            k2: self.k2[i],
            dir1: self.dir1[i],
            dir2: self.dir2[i],
            normal: self.normals[i],
        }
    }
}

/// Curvature of the parametric surface `X(u, v)` from its derivatives, with respect to the
/// unit normal along `xu x xv` turned toward `toward`; positive where the surface curves
/// away from that normal (module convention). Returns NaN values for a degenerate metric.
pub fn parametric_curvature(
    xu: &Vector3<f64>,
    xv: &Vector3<f64>,
    xuu: &Vector3<f64>,
    xuv: &Vector3<f64>,
    xvv: &Vector3<f64>,
    toward: &Vector3<f64>,
) -> LocalCurvature {
    let Some(mut n) = xu.cross(xv).try_normalize(1e-300) else {
        return LocalCurvature::NAN;
    };
    if n.dot(toward) < 0.0 {
        n = -n;
    }
    let (e, f, g) = (xu.dot(xu), xu.dot(xv), xv.dot(xv));
    let (l, m, nn) = (-xuu.dot(&n), -xuv.dot(&n), -xvv.dot(&n));
    let det = e * g - f * f;
    if !det.is_finite() || det <= 0.0 {
        return LocalCurvature::NAN;
    }
    let k = (l * nn - m * m) / det;
    let h = (e * nn - 2.0 * f * m + g * l) / (2.0 * det);
    let disc = (h * h - k).max(0.0).sqrt();
    let (k1, k2) = (h + disc, h - disc);
    // Eigenvector of I^-1 II for k1 from the better-conditioned row of (II - k1 I).
    let r1 = (m - k1 * f, -(l - k1 * e));
    let r2 = (nn - k1 * g, -(m - k1 * f));
    let (a, b) = if r1.0.hypot(r1.1) >= r2.0.hypot(r2.1) {
        r1
    } else {
        r2
    };
    let scale = (l.abs() + m.abs() + nn.abs()) * (e + g) + f64::MIN_POSITIVE;
    let dir1 = if disc * (e + g) <= 1e-12 * scale || a.hypot(b) <= 1e-14 * scale {
        xu.normalize() // umbilic: every direction is principal
    } else {
        (xu * a + xv * b).normalize()
    };
    let dir2 = n.cross(&dir1);
    LocalCurvature {
        k1,
        k2,
        dir1,
        dir2,
        normal: n,
    }
}

/// Curvature at `(0, 0)` of the graph `w = f(u, v)` over the orthonormal frame
/// `(e1, e2, n)` (`n` toward the sensor), from the derivatives of `f` at the origin.
pub fn graph_curvature_in_frame(
    fu: f64,
    fv: f64,
    fuu: f64,
    fuv: f64,
    fvv: f64,
    e1: &Vector3<f64>,
    e2: &Vector3<f64>,
    n: &Vector3<f64>,
) -> LocalCurvature {
    parametric_curvature(
        &(e1 + n * fu),
        &(e2 + n * fv),
        &(n * fuu),
        &(n * fuv),
        &(n * fvv),
        n,
    )
}

/// How [`curvature_range_image`] estimates derivatives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GridMethod {
    /// Least-squares bicubic `w = f(u, v)` (10 coefficients) in the window's tangent frame
    /// (seed 001, 4.1.2: 5x5 window).
    Bicubic5x5,
    /// Least-squares quadric (6 coefficients) in the window's tangent frame.
    Quadric5x5,
    /// Central finite differences of the 3D points on the pixel grid (seed 000); uses only
    /// the 3x3 neighbourhood whatever `half_window` is.
    FiniteDifference,
}

/// Parameters of [`curvature_range_image`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridCurvatureParams {
    /// Estimator.
    pub method: GridMethod,
    /// Half-size of the fitting window in pixels (2 = the paper's 5x5).
    pub half_window: usize,
    /// A window is skipped (NaN) if any of its pixels is invalid or differs in depth from
    /// the centre by more than `max_depth_step_rel * z_centre * (Chebyshev pixel distance)`
    /// (a depth discontinuity). Default 0.02 (a slope up to about 84 degrees at 525 px focal).
    pub max_depth_step_rel: f64,
    /// Curvature-consistency smoothing run after the estimate (`None` = raw estimate).
    pub smoothing: Option<smooth::SmoothingParams>,
}

impl Default for GridCurvatureParams {
    /// Seed 001 4.1.2: bicubic on 5x5 windows, then 15 iterations of curvature-consistency
    /// smoothing.
    fn default() -> Self {
        Self {
            method: GridMethod::Bicubic5x5,
            half_window: 2,
            max_depth_step_rel: 0.02,
            smoothing: Some(smooth::SmoothingParams::default()),
        }
    }
}

/// Orientation reference for an image pixel: from the point toward the sensor
/// ([`marr_geom::SensorModel::toward_sensor`]).
pub(crate) fn toward_sensor(img: &RangeImage, p: &Point3<f64>) -> Vector3<f64> {
    img.sensor.toward_sensor(p)
}

/// Least-squares fit of `w = Σ c_j basis_j(u, v)`; returns the coefficients.
fn lsq_fit<const M: usize>(
    uvw: &[(f64, f64, f64)],
    basis: impl Fn(f64, f64) -> [f64; M],
) -> Option<SVector<f64, M>> {
    if uvw.len() < M {
        return None;
    }
    let mut ata = SMatrix::<f64, M, M>::zeros();
    let mut atb = SVector::<f64, M>::zeros();
    for &(u, v, w) in uvw {
        let b = SVector::<f64, M>::from(basis(u, v));
        ata += b * b.transpose();
        atb += b * w;
    }
    ata.cholesky().map(|c| c.solve(&atb))
}

/// Curvature at the centre of one window of points (`centre` is one of them) by a graph fit
/// in the window's PCA tangent frame. `cubic` selects 10 coefficients instead of 6.
pub fn fit_window_curvature(
    pts: &[Point3<f64>],
    centre: &Point3<f64>,
    toward: &Vector3<f64>,
    cubic: bool,
) -> LocalCurvature {
    let n_pts = pts.len();
    if n_pts < if cubic { 10 } else { 6 } {
        return LocalCurvature::NAN;
    }
    let mean = pts.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n_pts as f64;
    let mut cov = Matrix3::zeros();
    for p in pts {
        let d = p.coords - mean;
        cov += d * d.transpose();
    }
    let eig = crate::eigen::symmetric_eigen3(&cov);
    let mut n = eig.vectors[0];
    if n.dot(toward) < 0.0 {
        n = -n;
    }
    let e1 = eig.vectors[2];
    let e2 = n.cross(&e1);
    // Scale u, v to about [-1, 1] for conditioning; derivatives are rescaled below.
    let s = pts
        .iter()
        .map(|p| (p - centre).norm())
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    let uvw: Vec<(f64, f64, f64)> = pts
        .iter()
        .map(|p| {
            let d = p - centre;
            (d.dot(&e1) / s, d.dot(&e2) / s, d.dot(&n))
        })
        .collect();
    let (fu, fv, fuu, fuv, fvv) = if cubic {
        let Some(c) = lsq_fit::<10>(&uvw, |u, v| {
            [
                1.0,
                u,
                v,
                u * u,
                u * v,
                v * v,
                u * u * u,
                u * u * v,
                u * v * v,
                v * v * v,
            ]
        }) else {
            return LocalCurvature::NAN;
        };
        (c[1], c[2], 2.0 * c[3], c[4], 2.0 * c[5])
    } else {
        let Some(c) = lsq_fit::<6>(&uvw, |u, v| [1.0, u, v, u * u, u * v, v * v]) else {
            return LocalCurvature::NAN;
        };
        (c[1], c[2], 2.0 * c[3], c[4], 2.0 * c[5])
    };
    graph_curvature_in_frame(
        fu / s,
        fv / s,
        fuu / (s * s),
        fuv / (s * s),
        fvv / (s * s),
        &e1,
        &e2,
        &n,
    )
}

/// Per-pixel curvature of a range image (row-major, NaN where undefined), then the
/// optional curvature-consistency smoothing. Parallel over rows (rayon).
///
/// # Errors
/// [`FeatureError::InvalidParameter`] for `half_window == 0` or a negative step threshold.
pub fn curvature_range_image(
    img: &RangeImage,
    params: &GridCurvatureParams,
) -> Result<CurvatureField, FeatureError> {
    if params.half_window == 0 {
        return Err(FeatureError::InvalidParameter {
            name: "half_window",
            reason: "must be at least 1".into(),
        });
    }
    if !(params.max_depth_step_rel.is_finite() && params.max_depth_step_rel > 0.0) {
        return Err(FeatureError::InvalidParameter {
            name: "max_depth_step_rel",
            reason: format!("must be positive, got {}", params.max_depth_step_rel),
        });
    }
    let (w, h) = (img.width, img.height);
    if img.points.len() != w * h || img.valid.len() != w * h {
        return Err(FeatureError::Geom(marr_geom::GeomError::LengthMismatch {
            what: "range image".into(),
            expected: w * h,
            got: img.points.len().min(img.valid.len()),
        }));
    }
    let half = if params.method == GridMethod::FiniteDifference {
        1
    } else {
        params.half_window
    };
    let local: Vec<LocalCurvature> = (0..w * h)
        .into_par_iter()
        .with_min_len(w.max(1))
        .map_init(Vec::new, |buf, i| {
            pixel_curvature(img, i, half, params, buf)
        })
        .collect();
    let field = CurvatureField::from_local(&local);
    match &params.smoothing {
        Some(sp) => smooth::smooth_range_image(img, &field, sp),
        None => Ok(field),
    }
}

fn pixel_curvature(
    img: &RangeImage,
    i: usize,
    half: usize,
    params: &GridCurvatureParams,
    buf: &mut Vec<Point3<f64>>,
) -> LocalCurvature {
    let (w, h) = (img.width, img.height);
    let (row, col) = (i / w, i % w);
    if !img.valid[i] || row < half || col < half || row + half >= h || col + half >= w {
        return LocalCurvature::NAN;
    }
    let c = img.points[i];
    let zc = c.z.abs();
    buf.clear();
    for r in row - half..=row + half {
        for cc in col - half..=col + half {
            let j = r * w + cc;
            if !img.valid[j] {
                return LocalCurvature::NAN;
            }
            let p = img.points[j];
            let dist = r.abs_diff(row).max(cc.abs_diff(col)) as f64;
            if (p.z - c.z).abs() > params.max_depth_step_rel * zc * dist {
                return LocalCurvature::NAN;
            }
            buf.push(p);
        }
    }
    let toward = toward_sensor(img, &c);
    match params.method {
        GridMethod::Bicubic5x5 => fit_window_curvature(buf, &c, &toward, true),
        GridMethod::Quadric5x5 => fit_window_curvature(buf, &c, &toward, false),
        GridMethod::FiniteDifference => {
            // buf is the 3x3 window in row-major order; u = column, v = row.
            let x = |dr: usize, dc: usize| buf[dr * 3 + dc].coords;
            let xu = (x(1, 2) - x(1, 0)) * 0.5;
            let xv = (x(2, 1) - x(0, 1)) * 0.5;
            let xuu = x(1, 2) - 2.0 * x(1, 1) + x(1, 0);
            let xvv = x(2, 1) - 2.0 * x(1, 1) + x(0, 1);
            let xuv = (x(2, 2) - x(2, 0) - x(0, 2) + x(0, 0)) * 0.25;
            parametric_curvature(&xu, &xv, &xuu, &xuv, &xvv, &toward)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parametric_sphere_is_convex_positive() {
        // Sphere of radius 2 around the origin, seen from +z far away, at the north pole:
        // X(u, v) = (u, v, sqrt(4 - u^2 - v^2)).
        let r: f64 = 2.0;
        let xu = Vector3::new(1.0, 0.0, 0.0);
        let xv = Vector3::new(0.0, 1.0, 0.0);
        let xuu = Vector3::new(0.0, 0.0, -1.0 / r);
        let xvv = Vector3::new(0.0, 0.0, -1.0 / r);
        let c = parametric_curvature(&xu, &xv, &xuu, &Vector3::zeros(), &xvv, &Vector3::z());
        assert!(
            (c.k1 - 0.5).abs() < 1e-12 && (c.k2 - 0.5).abs() < 1e-12,
            "{c:?}"
        );
        assert!((c.normal.z - 1.0).abs() < 1e-12);
    }
}
