//! Estimating the inlier distance `tau` (seed 003, "Choice of minimum perpendicular distance
//! threshold": image a surface of known geometry, such as a sphere or a plane, fit it
//! robustly, and take the 95th percentile residual).
//!
//! The robust fit is iteratively reweighted least squares with Cauchy weights (scale
//! 1.4826 MAD): a total-least-squares plane, or an algebraic sphere
//! `|x|^2 + 2 b . x + c = 0` (linear in `b`, `c`) reweighted on the geometric residual
//! `| |x - centre| - r |`. Residuals are exact perpendicular distances.

use crate::fit::{fit_plane_weighted, quantile, SurfaceModel};
use crate::SegmentError;
use marr_geom::median::median_upper;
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
    /// Correlation of the signed residuals of horizontally neighbouring pixels: about 0
    /// for sensor noise, near 1 when the residuals are a smooth misfit (the target is not
    /// the given shape, or not one surface), in which case `tau_m` measures the misfit.
    /// Measured on ABW-like scans (`marr scan`, 0.5 mm): a block's top as a plane -0.003, a
    /// sphere as a sphere 0.001; the sphere as a plane 0.99, the block as a sphere 0.9998,
    /// a cone as a sphere 0.996.
    #[serde(default)]
    pub neighbour_correlation: f64,
}

fn weights(r: &[f64]) -> Vec<f64> {
    let s = (1.4826 * median_upper(&mut r.iter().map(|v| v.abs()).collect::<Vec<_>>())).max(1e-12);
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
    let idx: Vec<usize> = (0..img.len())
        .filter(|&i| img.valid[i] && img.points[i].coords.iter().all(|c| c.is_finite()))
        .collect();
    let pts: Vec<Point3<f64>> = idx.iter().map(|&i| img.points[i]).collect();
    if pts.is_empty() {
        return Err(SegmentError::NoValidPixels(
            "tau estimation needs an image of the target".into(),
        ));
    }
    let (surface, radius, res) = fit_known_shape(&pts, shape)?;
    let neighbour_correlation = neighbour_correlation(img.width, img.len(), &idx, &res);
    Ok(summarise(surface, radius, &res, neighbour_correlation))
}

/// [`estimate_tau`] for an unorganised cloud of the target: the same robust fit and 95th
/// percentile; `neighbour_correlation` is taken over each point and its nearest neighbour
/// (instead of horizontal pixel pairs).
///
/// # Errors
/// [`SegmentError::EmptyCloud`] for no points, [`SegmentError::NonFinitePoint`] for a NaN
/// or infinite coordinate, [`SegmentError::NotEnoughPoints`] / [`SegmentError::Degenerate`]
/// when the points do not determine the shape.
///
/// # Example
/// ```
/// use marr_segment::grow::{estimate_tau_cloud, KnownShape};
/// use nalgebra::Point3;
/// // A plane z = 1 with residuals +-0.5 mm in a checkerboard.
/// let pts: Vec<_> = (0..400)
///     .map(|i| Point3::new((i % 20) as f64 * 1e-3, (i / 20) as f64 * 1e-3, 1.0 + if (i % 20 + i / 20) % 2 == 0 { 5e-4 } else { -5e-4 }))
///     .collect();
/// let est = estimate_tau_cloud(&pts, KnownShape::Plane).unwrap();
/// assert!((est.tau_m - 5e-4).abs() < 1e-6, "tau {}", est.tau_m);
/// ```
pub fn estimate_tau_cloud(
    points: &[Point3<f64>],
    shape: KnownShape,
) -> Result<TauEstimate, SegmentError> {
    if points.is_empty() {
        return Err(SegmentError::EmptyCloud);
    }
    let bad: Vec<usize> = (0..points.len())
        .filter(|&i| !points[i].coords.iter().all(|c| c.is_finite()))
        .collect();
    if let Some(&index) = bad.first() {
        return Err(SegmentError::NonFinitePoint {
            index,
            count: bad.len(),
        });
    }
    let (surface, radius, res) = fit_known_shape(points, shape)?;
    let corr = nearest_neighbour_correlation(points, &res)?;
    Ok(summarise(surface, radius, &res, corr))
}

/// Correlation of the signed residuals of every point and its nearest other point; 0 with
/// fewer than 10 pairs.
fn nearest_neighbour_correlation(points: &[Point3<f64>], res: &[f64]) -> Result<f64, SegmentError> {
    let index = marr_geom::neighbors::KdIndex::build(points)?;
    let mean = res.iter().sum::<f64>() / res.len().max(1) as f64;
    let (mut sab, mut saa, mut sbb, mut pairs) = (0.0, 0.0, 0.0, 0usize);
    for (i, p) in points.iter().enumerate() {
        let Some(j) = index.knn(p, 2).iter().map(|n| n.index).find(|&j| j != i) else {
            continue;
        };
        let (a, b) = (res[i] - mean, res[j] - mean);
        sab += a * b;
        saa += a * a;
        sbb += b * b;
        pairs += 1;
    }
    if pairs < 10 || !(saa > 0.0 && sbb > 0.0) {
        return Ok(0.0);
    }
    Ok(sab / (saa * sbb).sqrt())
}

/// The robust fit of a known shape: surface, sphere radius, signed residuals.
fn fit_known_shape(
    pts: &[Point3<f64>],
    shape: KnownShape,
) -> Result<(SurfaceModel, Option<f64>, Vec<f64>), SegmentError> {
    Ok(match shape {
        KnownShape::Plane => {
            let mut m = fit_plane_weighted(pts, None)?;
            for _ in 0..10 {
                let r: Vec<f64> = pts.iter().map(|p| m.value(p)).collect();
                m = fit_plane_weighted(pts, Some(&weights(&r)))?;
            }
            let r: Vec<f64> = pts.iter().map(|p| m.value(p)).collect();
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
            let (mut c, mut r) = fit_sphere(pts, None)?;
            for _ in 0..10 {
                let res: Vec<f64> = pts.iter().map(|p| (p - c).norm() - r).collect();
                (c, r) = fit_sphere(pts, Some(&weights(&res)))?;
            }
            let res: Vec<f64> = pts.iter().map(|p| (p - c).norm() - r).collect();
            (SurfaceModel::sphere(&c, r), Some(r), res)
        }
    })
}

/// The estimate from signed residuals.
fn summarise(
    surface: SurfaceModel,
    radius: Option<f64>,
    res: &[f64],
    neighbour_correlation: f64,
) -> TauEstimate {
    let res: Vec<f64> = res.iter().map(|v| v.abs()).collect();
    let med = median_upper(&mut res.to_vec());
    TauEstimate {
        tau_m: quantile(&res, 0.95),
        surface,
        sphere_radius_m: radius,
        rms_m: (res.iter().map(|v| v * v).sum::<f64>() / res.len() as f64).sqrt(),
        median_abs_m: med,
        robust_sigma_m: 1.4826 * med,
        n_points: res.len(),
        neighbour_correlation,
    }
}

/// Correlation of `res` (signed, at pixels `idx` of an image `w` wide with `n` pixels)
/// over horizontal neighbour pairs; 0 with fewer than 10 pairs.
fn neighbour_correlation(w: usize, n: usize, idx: &[usize], res: &[f64]) -> f64 {
    let mut at = vec![f64::NAN; n];
    for (&i, &r) in idx.iter().zip(res) {
        at[i] = r;
    }
    let mean = res.iter().sum::<f64>() / res.len().max(1) as f64;
    let (mut sab, mut saa, mut sbb, mut pairs) = (0.0, 0.0, 0.0, 0usize);
    for &i in idx {
        if (i + 1) % w == 0 || i + 1 >= n {
            continue;
        }
        let (a, b) = (at[i], at[i + 1]);
        if a.is_finite() && b.is_finite() {
            let (a, b) = (a - mean, b - mean);
            sab += a * b;
            saa += a * a;
            sbb += b * b;
            pairs += 1;
        }
    }
    if pairs < 10 || !(saa > 0.0 && sbb > 0.0) {
        return 0.0;
    }
    sab / (saa * sbb).sqrt()
}

/// Range noise measured on the image itself from small planar patches, as a function of
/// range (see [`patch_noise`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PatchNoise {
    /// `k` of the model `sigma(t) = k t^2` (1/m; `t` = range along the ray, metres): the
    /// quadratic growth of triangulation sensors (structured light, stereo, Kinect); for a
    /// sensor of constant noise over a shallow scene it is `sigma / t^2` at that range.
    pub k_per_m: f64,
    /// The 90th percentile range of the patches (metres).
    pub far_range_m: f64,
    /// `1.96 k far^2` (metres): the 95 % inlier distance at the far range.
    pub tau_far_m: f64,
    /// Patches used.
    pub patches: usize,
}

/// Side of the patches of [`patch_noise`] (pixels).
pub const NOISE_PATCH_PX: usize = 9;

/// Range noise from non-overlapping `9 x 9` patches with every pixel valid and no depth
/// step (`|dt| <= depth_jump_rel t` from the patch median): a total-least-squares plane
/// per patch, its RMS residual `s_p` and median range `t_p`; `k` is the 30th percentile of
/// `s_p / t_p^2` (planar patches are the lower part of the distribution; patches over a
/// crease or a strongly curved surface have larger residuals). `None` with fewer than 20
/// patches.
///
/// Deviation from seed 003, which takes `tau` from a calibration image of a known shape
/// ([`estimate_tau`]): when no calibration is given, the flat HK seeds supply the noise
/// (`SegmentParams::tau_from_seeds`), but at Kinect noise (several mm, quantised) no pixel
/// is flat at the default thresholds and `tau` stayed at 0.6 mm: the PCL table scene came
/// out with 51 % of its pixels labelled and the table in pieces.
pub fn patch_noise(img: &RangeImage, depth_jump_rel: f64) -> Option<PatchNoise> {
    use rayon::prelude::*;
    let (w, h) = (img.width, img.height);
    let n = NOISE_PATCH_PX;
    let ortho = matches!(img.sensor, marr_geom::SensorModel::Orthographic { .. });
    let t_of = |p: &Point3<f64>| if ortho { p.z.abs() } else { p.coords.norm() };
    let (pw, ph) = (w / n, h / n);
    let samples: Vec<(f64, f64)> = (0..pw * ph)
        .into_par_iter()
        .filter_map(|b| {
            let (br, bc) = (b / pw, b % pw);
            let mut pts = Vec::with_capacity(n * n);
            for r in br * n..(br + 1) * n {
                for c in bc * n..(bc + 1) * n {
                    let i = r * w + c;
                    if !img.valid[i] {
                        return None;
                    }
                    pts.push(img.points[i]);
                }
            }
            let mut ts: Vec<f64> = pts.iter().map(t_of).collect();
            let k = ts.len() / 2;
            let tm = *ts.select_nth_unstable_by(k, f64::total_cmp).1;
            if !(tm > 0.0 && tm.is_finite())
                || pts
                    .iter()
                    .any(|p| (t_of(p) - tm).abs() > depth_jump_rel * tm)
            {
                return None;
            }
            let m = crate::fit::fit_plane(&pts).ok()?;
            let ss: f64 = pts.iter().map(|p| m.value(p).powi(2)).sum();
            let s = (ss / pts.len() as f64).sqrt();
            (s.is_finite() && s > 0.0).then_some((s / (tm * tm), tm))
        })
        .collect();
    if samples.len() < 20 {
        return None;
    }
    let ratios: Vec<f64> = samples.iter().map(|s| s.0).collect();
    let k = quantile(&ratios, 0.3);
    let ranges: Vec<f64> = samples.iter().map(|s| s.1).collect();
    let far = quantile(&ranges, 0.9);
    Some(PatchNoise {
        k_per_m: k,
        far_range_m: far,
        tau_far_m: 1.96 * k * far * far,
        patches: samples.len(),
    })
}

/// Depth quantisation of an image (see [`depth_quantisation`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DepthQuantisation {
    /// Fraction of valid horizontal neighbour pairs (no depth step) with exactly equal range.
    pub equal_fraction: f64,
    /// `c` of the step model `q(t) = c t^2` (1/m): the median over neighbour pairs with
    /// unequal range of `|dt| / t^2` (disparity quantisation of stereo and structured-light
    /// sensors grows with the square of the range; a fixed millimetre grid makes `c`
    /// depend on `t` and the median is then that of the image's ranges).
    pub step_per_m: f64,
    /// The 90th percentile range (metres).
    pub far_range_m: f64,
    /// The step at the far range, `c far^2` (metres).
    pub step_far_m: f64,
}

/// Fraction of equal neighbours above which an image counts as quantised in
/// [`depth_quantisation`]: continuous noise makes equal ranges rare (0 on the simulated
/// ABW-like images); the PCL stereo table scene has 0.51, the Kinect grabber frame 0.80.
pub const QUANTISED_EQUAL_FRACTION: f64 = 0.2;

/// `tau` of a quantised image as a multiple of its far-range step (see
/// [`depth_quantisation`]): the surface comes back as a staircase whose treads lie up to
/// half a step from the true plane, plus noise, and a tenth of the pixels lie beyond the
/// 90th-percentile range. Measured on the PCL Kinect grabber frame (`--tau`, step 4.5 mm at
/// 1.39 m): 1 step -> table 174,498 px, 1.33 -> 188,741, 1.78 -> 191,759, 2.2 -> 192,152.
pub const QUANTISED_TAU_STEPS: f64 = 1.5;

/// Detects quantised ranges (OpenNI / Kinect depth in millimetres or disparity steps,
/// stereo disparities): among horizontal neighbour pairs that do not cross a depth step
/// (`|dt| <= depth_jump_rel t`), the fraction with exactly equal range, and the median
/// step of the others relative to `t^2`. `None` when the image is not quantised (equal
/// fraction below [`QUANTISED_EQUAL_FRACTION`]) or has fewer than 100 pairs.
pub fn depth_quantisation(img: &RangeImage, depth_jump_rel: f64) -> Option<DepthQuantisation> {
    let (w, h) = (img.width, img.height);
    let ortho = matches!(img.sensor, marr_geom::SensorModel::Orthographic { .. });
    let t_of = |p: &Point3<f64>| if ortho { p.z.abs() } else { p.coords.norm() };
    let (mut equal, mut pairs) = (0usize, 0usize);
    let mut ratios = Vec::new();
    let mut ranges = Vec::new();
    for r in 0..h {
        for c in 0..w.saturating_sub(1) {
            let i = r * w + c;
            if !(img.valid[i] && img.valid[i + 1]) {
                continue;
            }
            let (a, b) = (t_of(&img.points[i]), t_of(&img.points[i + 1]));
            if !(a > 0.0 && a.is_finite() && b.is_finite()) || (a - b).abs() > depth_jump_rel * a {
                continue;
            }
            pairs += 1;
            ranges.push(a);
            // Equal depth, not equal range: a pinhole image stores z per pixel.
            if img.points[i].z == img.points[i + 1].z {
                equal += 1;
            } else {
                let dz = (img.points[i].z - img.points[i + 1].z).abs();
                let z = img.points[i].z.abs();
                ratios.push(dz / (z * z));
            }
        }
    }
    if pairs < 100 || ratios.is_empty() {
        return None;
    }
    let equal_fraction = equal as f64 / pairs as f64;
    if equal_fraction < QUANTISED_EQUAL_FRACTION {
        return None;
    }
    let step_per_m = median_upper(&mut ratios.to_vec());
    let far = quantile(&ranges, 0.9);
    Some(DepthQuantisation {
        equal_fraction,
        step_per_m,
        far_range_m: far,
        step_far_m: step_per_m * far * far,
    })
}
