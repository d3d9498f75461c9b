//! Estimating the inlier distance `tau` (seed 003, "Choice of minimum perpendicular distance
//! threshold": image a surface of known geometry, such as a sphere or a plane, fit it
//! robustly, and take the 95th percentile residual).
//!
//! The robust fit is iteratively reweighted least squares with Cauchy weights (scale
//! 1.4826 MAD): a total-least-squares plane, or an algebraic sphere
//! `|x|^2 + 2 b . x + c = 0` (linear in `b`, `c`) reweighted on the geometric residual
//! `| |x - centre| - r |`. Residuals are exact perpendicular distances.

use crate::fit::{fit_plane_weighted, median, quantile, SurfaceModel};
use crate::SegmentError;
use marr_geom::RangeImage;
use nalgebra::{Matrix4, Point3, Vector3, Vector4};
use serde::{Deserialize, Serialize};

/// The shape of the calibration target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KnownShape {
    /// A plane.
    Plane,
    /// A sphere.
    Sphere,
}

/// Result of [`estimate_tau`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TauEstimate {
    /// 95th percentile of the absolute residuals (metres): use as `SegmentParams::tau_m`.
    pub tau_m: f64,
    /// The fitted surface.
    pub surface: SurfaceModel,
    /// Sphere radius (metres) for [`KnownShape::Sphere`].
    pub sphere_radius_m: Option<f64>,
    /// RMS residual (metres).
    pub rms_m: f64,
    /// Median absolute residual (metres).
    pub median_abs_m: f64,
    /// `1.4826 * median_abs`: a robust noise sigma (metres).
    pub robust_sigma_m: f64,
    /// Points used (all valid pixels).
    pub n_points: usize,
}

fn weights(r: &[f64]) -> Vec<f64> {
    let s = (1.4826 * median(&r.iter().map(|v| v.abs()).collect::<Vec<_>>())).max(1e-12);
    r.iter()
        .map(|v| 1.0 / (1.0 + (v / (2.385 * s)).powi(2)))
        .collect()
}

fn fit_sphere(pts: &[Point3<f64>], w: Option<&[f64]>) -> Result<(Point3<f64>, f64), SegmentError> {
    let mut ata = Matrix4::zeros();
    let mut atb = Vector4::zeros();
    let c0 = pts.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / pts.len() as f64;
    for (i, p) in pts.iter().enumerate() {
        let q = p.coords - c0;
        let wi = w.map_or(1.0, |w| w[i]);
        let row = Vector4::new(2.0 * q.x, 2.0 * q.y, 2.0 * q.z, 1.0);
        ata += wi * row * row.transpose();
        atb += wi * row * (-q.norm_squared());
    }
    let sol = ata
        .cholesky()
        .map(|c| c.solve(&atb))
        .ok_or_else(|| SegmentError::Degenerate {
            model: "sphere",
            reason: "points do not determine a sphere (coplanar or collinear)".into(),
        })?;
    let b = Vector3::new(sol[0], sol[1], sol[2]);
    let r2 = b.norm_squared() - sol[3];
    if !(r2 > 0.0 && r2.is_finite()) {
        return Err(SegmentError::Degenerate {
            model: "sphere",
            reason: format!("imaginary sphere (r^2 = {r2:e})"),
        });
    }
    Ok((Point3::from(c0 - b), r2.sqrt()))
}

/// Estimates `tau` from a range image of a known plane or sphere (module docs). Every valid
/// pixel should see the target.
///
/// # Errors
/// [`SegmentError::NoValidPixels`] for an empty image, [`SegmentError::NotEnoughPoints`] /
/// [`SegmentError::Degenerate`] when the points do not determine the shape.
///
/// # Example
/// ```
/// use marr_geom::SensorModel;
/// use marr_segment::grow::{estimate_tau, KnownShape};
/// use marr_sim::analytic::{scan_range_image, AnalyticScanParams, AnalyticSurface};
/// use nalgebra::{Point3, Vector3};
/// let plane = AnalyticSurface::Plane { point: Point3::new(0.0, 0.0, 1.0), normal: -Vector3::z() };
/// let sensor = SensorModel::Orthographic { x0: 0.0, y0: 0.0, dx: 1e-3, dy: 1e-3 };
/// let p = AnalyticScanParams { width: 64, height: 64, sensor, noise_sigma_m: 1e-3, ..Default::default() };
/// let scan = scan_range_image(&plane, &p).unwrap();
/// let est = estimate_tau(&scan.image, KnownShape::Plane).unwrap();
/// // 95% of |N(0, 1 mm)| lie within 1.96 mm.
/// assert!((est.tau_m - 1.96e-3).abs() < 0.2e-3, "tau {}", est.tau_m);
/// ```
pub fn estimate_tau(img: &RangeImage, shape: KnownShape) -> Result<TauEstimate, SegmentError> {
    crate::preprocess::check_image(img)?;
    let pts: Vec<Point3<f64>> = img
        .points
        .iter()
        .zip(&img.valid)
        .filter(|(p, &v)| v && p.coords.iter().all(|c| c.is_finite()))
        .map(|(p, _)| *p)
        .collect();
    if pts.is_empty() {
        return Err(SegmentError::NoValidPixels(
            "tau estimation needs an image of the target".into(),
        ));
    }
    let (surface, radius, res) = match shape {
        KnownShape::Plane => {
            let mut m = fit_plane_weighted(&pts, None)?;
            for _ in 0..10 {
                let r: Vec<f64> = pts.iter().map(|p| m.value(p)).collect();
                m = fit_plane_weighted(&pts, Some(&weights(&r)))?;
            }
            let r: Vec<f64> = pts.iter().map(|p| m.value(p).abs()).collect();
            (m, None, r)
        }
        KnownShape::Sphere => {
            if pts.len() < 4 {
                return Err(SegmentError::NotEnoughPoints {
                    model: "sphere",
                    need: 4,
                    got: pts.len(),
                });
            }
            let (mut c, mut r) = fit_sphere(&pts, None)?;
            for _ in 0..10 {
                let res: Vec<f64> = pts.iter().map(|p| (p - c).norm() - r).collect();
                (c, r) = fit_sphere(&pts, Some(&weights(&res)))?;
            }
            let res: Vec<f64> = pts.iter().map(|p| ((p - c).norm() - r).abs()).collect();
            (SurfaceModel::sphere(&c, r), Some(r), res)
        }
    };
    let med = median(&res);
    Ok(TauEstimate {
        tau_m: quantile(&res, 0.95),
        surface,
        sphere_radius_m: radius,
        rms_m: (res.iter().map(|v| v * v).sum::<f64>() / res.len() as f64).sqrt(),
        median_abs_m: med,
        robust_sigma_m: 1.4826 * med,
        n_points: pts.len(),
    })
}
