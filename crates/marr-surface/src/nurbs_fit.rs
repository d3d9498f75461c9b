//! Tensor-product NURBS fitting to a tolerance (seed 002 §3.4).
//!
//! # Procedure (the seed's six steps)
//! 1. **Control-mesh size from surface types.** Mean and Gaussian curvature of the data
//!    (`marr_features::curvature`, bicubic 5x5 windows) are classified into the Besl-Jain
//!    HK types (`marr_features::hk`, the sign of `LN - M^2` and of `H`); the number of
//!    homogeneous patches met along the lines of the grid (90th percentile over lines, runs
//!    shorter than a twentieth of the line ignored) is the initial number of knot spans in
//!    each direction. The HK zero thresholds follow from the tolerance: a patch of extent `L`
//!    is flat when its sag `k L^2 / 8` stays below the tolerance, so `|H| <= 8 tol / L^2`.
//! 2. **Least-squares control points (eq. 6)**, `B = (C^T C)^-1 C^T S`, with all weights 1,
//!    plus a small second-difference (thin-plate-like) penalty on the control net weighted
//!    by [`NurbsFitParams::smoothing`] so spans without data stay well posed. The normal
//!    equations are banded and solved by a band Cholesky.
//! 3. **Parameter refinement (eq. 7)**: every sample is projected onto the current surface
//!    (`ParametricSurface::closest_point`, Newton from its current `(u, v)`), which makes the
//!    residual orthogonal to the surface; the seed's step `delta = (P - S) . S_u / |S_u|` is
//!    the first Newton step of that projection.
//! 4. Control points re-estimated with the new parameters.
//! 5. **Knot insertion** (Boehm, The NURBS Book A5.4 — the Oslo algorithm's refinement) at
//!    the middle of every knot span holding a sample farther than the tolerance, in u and v,
//!    then steps 2-4 again.
//! 6. **Control-point modification (eq. 8)**, Piegl 1989: for a sample still off by `D` in
//!    direction `V`, the control point `F_ij` with the largest basis value `R_ij(u, v)` moves
//!    by `D / R_ij * V / |V|`; a pass is kept only when it lowers the maximum error.
//!
//! Steps 5 and 6 act only on samples the range noise does not explain
//! ([`NurbsFitParams::noise_test_sigmas`]; the noise is measured on the image by fourth
//! differences, `marr_features::range_noise::estimate_detrended_noise`): a tolerance
//! below the noise would otherwise make the surface follow the noise.
//!
//! The loop ends when every sample is within the tolerance (`converged`), when every sample
//! still beyond it is noise (`noise_limited`), at [`NurbsFitParams::max_iterations`], or
//! when no span can be split any more.
//!
//! # Parameterisation
//! Range images: the pixel grid, `u = (col - c0) / (c1 - c0)`, `v = (row - r0) / (r1 - r0)`
//! over the bounding box of the valid (and masked) pixels. Clouds: the coordinates along
//! the two larger principal axes of the cloud's best-fit (PCA) plane, normalised to
//! `[0, 1]`. The surface lives in the frame of the input points (the sensor frame of a range
//! image).
//!
//! # Trimming
//! The valid region (pixel mask, or the occupied cells of a rasterised cloud closed by one
//! 3x3 dilation and erosion) is traced by marching squares into closed loops in `(u, v)`:
//! the largest is the outer boundary, loops inside it are holes ([`Trim`]). These become the
//! IGES 142/144 trimmed surface in `marr_io::iges`.
//!
//! # Written by hand
//! The fitting loop, the band Cholesky (nalgebra has only dense factorisations) and the
//! contour tracing; B-spline evaluation, knot insertion and projection are
//! `marr_geom::nurbs`, curvature and HK maps `marr_features`, parallel loops `rayon`.

mod banded;
pub mod shell;
pub mod trim;

pub use trim::Trim;

use crate::SurfaceError;
use banded::BandMatrix;
use marr_features::curvature::{curvature_range_image, GridCurvatureParams, GridMethod};
use marr_features::hk::{classify_hk, HkClass, HkParams};
use marr_features::range_noise::{cloud_noise_residuals, estimate_detrended_noise};
use marr_geom::nurbs::basis::{ders_basis, find_span};
use marr_geom::nurbs::{NurbsSurface, ParametricSurface};
use marr_geom::{Matrix3, Point3, RangeImage, SensorModel, Vector3};
use rayon::prelude::*;

/// The samples to fit.
#[derive(Debug, Clone, Copy)]
pub enum FitInput<'a> {
    /// An organised range image; only valid pixels with finite points are used, and of those
    /// only the ones where `mask` (row-major, `width * height`) is true when given.
    RangeImage {
        /// The image (points in the sensor frame).
        image: &'a RangeImage,
        /// Optional region of interest.
        mask: Option<&'a [bool]>,
    },
    /// An unorganised cloud that is a height field over its best-fit plane (non-finite points
    /// are skipped).
    Cloud(&'a [Point3<f64>]),
}

/// Parameters of [`fit_nurbs`].
#[derive(Debug, Clone, PartialEq)]
pub struct NurbsFitParams {
    /// Maximum allowed distance from every sample to the surface (metres).
    pub tolerance_m: f64,
    /// Degree in u (3 = bicubic).
    pub degree_u: usize,
    /// Degree in v.
    pub degree_v: usize,
    /// Initial numbers of knot spans `[u, v]`; `None` estimates them from the HK surface
    /// types (seed step 1).
    pub initial_spans: Option<[usize; 2]>,
    /// Refinement iterations (knot insertion rounds) at most.
    pub max_iterations: usize,
    /// Parameter-refinement passes (eq. 7 followed by eq. 6) per iteration.
    pub parameter_refinements: usize,
    /// Weight of the second-difference penalty on the control net relative to the data
    /// term (scaled by samples per control point internally). Small: it only keeps empty
    /// spans well posed.
    pub smoothing: f64,
    /// Cap on control points per direction.
    pub max_controls: usize,
    /// Minimum samples across a knot span (a span narrower than this many sample spacings is
    /// not split).
    pub min_samples_per_span: f64,
    /// Trace trimming loops of the valid region.
    pub trim: bool,
    /// Douglas-Peucker tolerance of the trimming loops, in grid cells (pixels).
    pub trim_simplify_cells: f64,
    /// Empty regions of fewer grid cells (pixels) than this, enclosed by the valid region,
    /// are not holes of the trim (sensor dropout specks); larger ones are.
    pub trim_min_hole_cells: usize,
    /// How far the trimming loops run outside the outermost sample centres, in grid cells
    /// (0.5: the pixels' footprint). Small, because beyond the last samples the surface is
    /// extrapolated, and at a silhouette a fraction of a pixel is a wide band of surface.
    pub trim_margin_cells: f64,
    /// Range noise of the samples (metres, one standard deviation along the rays, or along
    /// the surface normal for a cloud). `None` measures it: on a range image by fourth
    /// differences ([`marr_features::range_noise::estimate_detrended_noise`]), on a cloud
    /// by local quadric fits ([`marr_features::range_noise::estimate_cloud_noise`], 24
    /// neighbours).
    pub noise_sigma_m: Option<f64>,
    /// Noise test of the refinement, in standard deviations (`None`: the seed's plain rule,
    /// every sample beyond the tolerance drives refinement). A knot span cell whose
    /// samples' mean squared distance stays within `sigma^2 (1 + k sqrt(2 / n))` (`n`
    /// samples, `k` this value: the chi-square bound) fits its data to the noise, and its
    /// samples beyond the tolerance are noise, not shape: they insert no knots and move no
    /// control points (eq. 8).
    ///
    /// Why this deviates from the seed: with a tolerance under the noise's largest
    /// excursions (about 4 sigma over 10^4 samples) the plain rule inserts knots until
    /// the control-point cap and follows the noise. Measured on an ABW-like (0.5 mm)
    /// orthographic scan of the block-holes top at 1 mm tolerance: 64 x 64 control points
    /// and a surface 53 % larger in area than the plane it samples (OpenCASCADE: 8,516 mm^2
    /// as STEP, 10,378 as IGES, against 5,558 noise-free), versus 4 x 4 and the
    /// plane's area with the test.
    pub noise_test_sigmas: Option<f64>,
}

impl Default for NurbsFitParams {
    /// 1 mm tolerance, bicubic, spans from the HK map, 12 iterations, 2 parameter
    /// refinements, smoothing 1e-6, up to 64 controls per direction, spans of at least 2
    /// samples, trimmed with 0.5-pixel loops a quarter pixel outside the samples, holes of
    /// fewer than 20 pixels filled; noise measured, 3-sigma noise test.
    fn default() -> Self {
        Self {
            tolerance_m: 1e-3,
            degree_u: 3,
            degree_v: 3,
            initial_spans: None,
            max_iterations: 12,
            parameter_refinements: 2,
            smoothing: 1e-6,
            max_controls: 64,
            min_samples_per_span: 2.0,
            trim: true,
            trim_simplify_cells: 0.5,
            trim_min_hole_cells: 20,
            trim_margin_cells: 0.25,
            noise_sigma_m: None,
            noise_test_sigmas: Some(3.0),
        }
    }
}

/// One iteration of the fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitIteration {
    /// Control points `[u, v]` of the surface measured.
    pub controls: [usize; 2],
    /// Largest sample-to-surface distance (metres).
    pub max_error_m: f64,
    /// Root-mean-square sample-to-surface distance (metres).
    pub rms_error_m: f64,
    /// Control points moved by the eq. 8 modification in this iteration.
    pub modified_controls: usize,
}

/// Result of [`fit_nurbs`].
#[derive(Debug, Clone, PartialEq)]
pub struct NurbsFitResult {
    /// The fitted surface over `[0, 1]^2`, in the frame of the input points.
    pub surface: NurbsSurface,
    /// Largest sample-to-surface distance (metres).
    pub max_error_m: f64,
    /// RMS sample-to-surface distance (metres).
    pub rms_error_m: f64,
    /// Whether every sample is within the tolerance.
    pub converged: bool,
    /// Range noise used by the noise test (metres; measured or given, 0 for exact data).
    pub noise_sigma_m: f64,
    /// Not converged, but every sample still beyond the tolerance lies in a knot span cell
    /// whose residuals the noise explains ([`NurbsFitParams::noise_test_sigmas`]): the
    /// tolerance is below the data's noise, and the surface was not bent to follow it.
    pub noise_limited: bool,
    /// Iterations run.
    pub iterations: usize,
    /// HK patches counted `[u, v]` (0 when the spans were given).
    pub hk_patches: [usize; 2],
    /// Control points of the initial mesh `[u, v]`.
    pub initial_controls: [usize; 2],
    /// Knots inserted `[u, v]`.
    pub knots_inserted: [usize; 2],
    /// Control points moved by eq. 8 in total.
    pub modified_controls: usize,
    /// The samples fitted (input frame).
    pub points: Vec<Point3<f64>>,
    /// Index of each sample in the input (pixel index `row * width + col`, or cloud index).
    pub source_index: Vec<usize>,
    /// Final parameters `(u, v)` of each sample (its foot point on the surface).
    pub params: Vec<[f64; 2]>,
    /// Distance of each sample to the surface (metres).
    pub errors: Vec<f64>,
    /// Trimming loops of the valid region (when requested and found).
    pub trim: Option<Trim>,
    /// Per-iteration errors.
    pub history: Vec<FitIteration>,
}

/// Relative depth step that ends a noise triple (1 % of the range, as segmentation's
/// default depth-jump gate).
const NOISE_DEPTH_JUMP_REL: f64 = 0.01;

/// Neighbours of each local quadric of the cloud noise estimate.
const CLOUD_NOISE_NEIGHBOURS: usize = 24;

/// Samples with initial parameters and the grid used for HK spans and trimming.
struct Prepared {
    points: Vec<Point3<f64>>,
    source_index: Vec<usize>,
    uv: Vec<[f64; 2]>,
    /// Grid for the HK estimate (points, validity, dims): a range image.
    hk_image: RangeImage,
    /// Noise measured on the samples (metres; 0 when too few to measure).
    measured_noise_m: f64,
    /// Clouds: each sample's standardised local residual (metres, NaN where unknown), so
    /// the noise test can use each cell's own noise (a pinhole cloud's noise along the
    /// normal varies with the incidence).
    local_noise: Option<Vec<f64>>,
    /// Size `(width, height)` of the occupancy grid the trim is traced on.
    occ_w: usize,
    occ_h: usize,
    /// Grid `(x, y)` to `(u, v)`: `u = (x - ox) * sx`.
    to_uv: [f64; 4],
    /// Sample spacing in parameter units `[u, v]`.
    spacing: [f64; 2],
    /// Diagonal of the samples' bounding box (metres).
    extent: f64,
}

fn invalid(name: &'static str, reason: impl Into<String>) -> SurfaceError {
    SurfaceError::InvalidParameter {
        name,
        reason: reason.into(),
    }
}

fn validate(p: &NurbsFitParams) -> Result<(), SurfaceError> {
    if !(p.tolerance_m.is_finite() && p.tolerance_m > 0.0) {
        return Err(invalid(
            "tolerance_m",
            format!("must be positive, got {}", p.tolerance_m),
        ));
    }
    for (name, d) in [("degree_u", p.degree_u), ("degree_v", p.degree_v)] {
        if !(1..=7).contains(&d) {
            return Err(invalid(name, format!("must be in 1..=7, got {d}")));
        }
    }
    if !(p.smoothing.is_finite() && p.smoothing >= 0.0) {
        return Err(invalid(
            "smoothing",
            format!("must be >= 0, got {}", p.smoothing),
        ));
    }
    if p.max_controls < p.degree_u.max(p.degree_v) + 1 || p.max_controls > 1024 {
        return Err(invalid(
            "max_controls",
            format!("must be in degree+1..=1024, got {}", p.max_controls),
        ));
    }
    if !(p.min_samples_per_span.is_finite() && p.min_samples_per_span > 0.0) {
        return Err(invalid("min_samples_per_span", "must be positive"));
    }
    if let Some([a, b]) = p.initial_spans {
        if a == 0 || b == 0 {
            return Err(invalid("initial_spans", "spans must be at least 1"));
        }
    }
    Ok(())
}

fn prepare_image(image: &RangeImage, mask: Option<&[bool]>) -> Result<Prepared, SurfaceError> {
    let (w, h) = (image.width, image.height);
    let n = w * h;
    if image.points.len() != n || image.valid.len() != n {
        return Err(invalid(
            "image",
            "points/valid length differs from width * height",
        ));
    }
    if let Some(m) = mask {
        if m.len() != n {
            return Err(invalid(
                "mask",
                format!("need {n} entries, got {}", m.len()),
            ));
        }
    }
    let finite = |p: &Point3<f64>| p.x.is_finite() && p.y.is_finite() && p.z.is_finite();
    let use_px: Vec<bool> = (0..n)
        .map(|i| image.valid[i] && finite(&image.points[i]) && mask.is_none_or(|m| m[i]))
        .collect();
    let (mut c0, mut c1, mut r0, mut r1) = (usize::MAX, 0, usize::MAX, 0);
    let mut count = 0;
    for (i, _) in use_px.iter().enumerate().filter(|(_, &u)| u) {
        let (r, c) = (i / w, i % w);
        c0 = c0.min(c);
        c1 = c1.max(c);
        r0 = r0.min(r);
        r1 = r1.max(r);
        count += 1;
    }
    if count < 16 || c1 <= c0 || r1 <= r0 {
        return Err(SurfaceError::NotEnoughPoints {
            what: "NURBS fit (a 2-D region of valid pixels)",
            need: 16,
            got: count,
        });
    }
    let used = || (0..n).filter(|&i| use_px[i]).map(|i| &image.points[i]);
    if !crate::spans_plane(used()) {
        return Err(SurfaceError::NoPlane { points: count });
    }
    let (su, sv) = (1.0 / (c1 - c0) as f64, 1.0 / (r1 - r0) as f64);
    let mut points = Vec::with_capacity(count);
    let mut source_index = Vec::with_capacity(count);
    let mut uv = Vec::with_capacity(count);
    for (i, _) in use_px.iter().enumerate().filter(|(_, &u)| u) {
        let (r, c) = (i / w, i % w);
        points.push(image.points[i]);
        source_index.push(i);
        uv.push([(c - c0) as f64 * su, (r - r0) as f64 * sv]);
    }
    let (ow, oh) = (c1 - c0 + 1, r1 - r0 + 1);
    let mut hk_image = image.clone();
    hk_image.valid = use_px;
    let measured_noise_m = estimate_detrended_noise(&hk_image, NOISE_DEPTH_JUMP_REL).unwrap_or(0.0);
    if !matches!(image.sensor, SensorModel::Pinhole(_)) {
        // Parallel rays along z: lift the depths far from z = 0 so the estimator's relative
        // depth-step test does not reject every window (curvature is translation invariant).
        let lift = 10.0 * diagonal(&points).max(f64::MIN_POSITIVE);
        hk_image.points.iter_mut().for_each(|p| p.z += lift);
    }
    Ok(Prepared {
        extent: diagonal(&points),
        points,
        source_index,
        uv,
        hk_image,
        measured_noise_m,
        local_noise: None,
        occ_w: ow,
        occ_h: oh,
        to_uv: [0.0, su, 0.0, sv],
        spacing: [su, sv],
    })
}

fn diagonal(points: &[Point3<f64>]) -> f64 {
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for p in points {
        lo = lo.inf(&p.coords);
        hi = hi.sup(&p.coords);
    }
    (hi - lo).norm()
}

fn prepare_cloud(cloud: &[Point3<f64>]) -> Result<Prepared, SurfaceError> {
    let (points, source_index): (Vec<Point3<f64>>, Vec<usize>) = cloud
        .iter()
        .enumerate()
        .filter(|(_, p)| p.x.is_finite() && p.y.is_finite() && p.z.is_finite())
        .map(|(i, p)| (*p, i))
        .unzip();
    let n = points.len();
    if n < 16 {
        return Err(SurfaceError::NotEnoughPoints {
            what: "NURBS fit of a cloud",
            need: 16,
            got: n,
        });
    }
    if !crate::spans_plane(points.iter()) {
        return Err(SurfaceError::NoPlane { points: n });
    }
    let mean = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n as f64;
    let mut cov = Matrix3::zeros();
    for p in &points {
        let d = p.coords - mean;
        cov += d * d.transpose();
    }
    let eig = marr_features::eigen::symmetric_eigen3(&cov);
    let normal = eig.vectors[0];
    let (f1, f2) = (eig.vectors[2], normal.cross(&eig.vectors[2]));
    // In-plane axes of the smallest bounding rectangle (0.5 then 0.01 degree steps): a square patch
    // then fills its parameter domain instead of leaving empty corners to extrapolate.
    let planar: Vec<(f64, f64)> = points
        .iter()
        .map(|p| {
            let d = p.coords - mean;
            (d.dot(&f1), d.dot(&f2))
        })
        .collect();
    let area_at = |t: f64| {
        let (c, s) = (t.cos(), t.sin());
        let (mut a0, mut a1, mut b0, mut b1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for &(x, y) in &planar {
            let (a, b) = (c * x + s * y, -s * x + c * y);
            a0 = a0.min(a);
            a1 = a1.max(a);
            b0 = b0.min(b);
            b1 = b1.max(b);
        }
        (a1 - a0) * (b1 - b0)
    };
    let coarse = (0..180)
        .map(|k| k as f64 * std::f64::consts::PI / 360.0)
        .min_by(|&a, &b| area_at(a).total_cmp(&area_at(b)))
        .unwrap_or(0.0);
    // Refine to 0.01 degree around the coarse optimum.
    let best = (-50..=50)
        .map(|k| coarse + k as f64 * std::f64::consts::PI / 18000.0)
        .min_by(|&a, &b| area_at(a).total_cmp(&area_at(b)))
        .unwrap_or(coarse);
    let e1 = f1 * best.cos() + f2 * best.sin();
    let e2 = normal.cross(&e1);
    let local: Vec<[f64; 3]> = points
        .iter()
        .map(|p| {
            let d = p.coords - mean;
            [d.dot(&e1), d.dot(&e2), d.dot(&normal)]
        })
        .collect();
    let (mut a0, mut a1, mut b0, mut b1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for q in &local {
        a0 = a0.min(q[0]);
        a1 = a1.max(q[0]);
        b0 = b0.min(q[1]);
        b1 = b1.max(q[1]);
    }
    let (la, lb) = (a1 - a0, b1 - b0);
    if !(la > 0.0 && lb > 0.0 && la.is_finite() && lb.is_finite()) {
        return Err(SurfaceError::NotEnoughPoints {
            what: "NURBS fit of a cloud spanning two dimensions",
            need: 16,
            got: 0,
        });
    }
    // Grid cell: about 1.5 mean sample spacings, at most 512 cells per side.
    let cell = (1.5 * (la * lb / n as f64).sqrt())
        .max(la / 512.0)
        .max(lb / 512.0);
    let gw = ((la / cell).floor() as usize + 1).max(2);
    let gh = ((lb / cell).floor() as usize + 1).max(2);
    let mut sum = vec![[0.0f64; 3]; gw * gh];
    let mut cnt = vec![0usize; gw * gh];
    let uv: Vec<[f64; 2]> = local
        .iter()
        .map(|q| {
            let (u, v) = ((q[0] - a0) / la, (q[1] - b0) / lb);
            let x = (((q[0] - a0) / cell).floor() as usize).min(gw - 1);
            let y = (((q[1] - b0) / cell).floor() as usize).min(gh - 1);
            let k = y * gw + x;
            for d in 0..3 {
                sum[k][d] += q[d];
            }
            cnt[k] += 1;
            [u, v]
        })
        .collect();
    // Cell means, lifted far from the sensor plane so the relative depth-step test of the
    // curvature estimator does not reject them (curvature is translation invariant).
    let lift = 10.0 * (la + lb);
    let mut hk_image = RangeImage::new(
        gw,
        gh,
        SensorModel::Orthographic {
            x0: a0 + 0.5 * cell,
            y0: b0 + 0.5 * cell,
            dx: cell,
            dy: cell,
        },
    );
    for k in 0..gw * gh {
        if cnt[k] > 0 {
            let c = cnt[k] as f64;
            hk_image.points[k] = Point3::new(sum[k][0] / c, sum[k][1] / c, sum[k][2] / c + lift);
            hk_image.valid[k] = true;
        }
    }
    let sample = (la * lb / n as f64).sqrt();
    let local = cloud_noise_residuals(&points, CLOUD_NOISE_NEIGHBOURS);
    let mut finite_r: Vec<f64> = local.iter().copied().filter(|r| r.is_finite()).collect();
    let measured_noise_m = if finite_r.len() >= 100 {
        let m = finite_r.len() / 2;
        1.4826 * *finite_r.select_nth_unstable_by(m, f64::total_cmp).1
    } else {
        0.0
    };
    Ok(Prepared {
        extent: diagonal(&points),
        points,
        source_index,
        uv,
        hk_image,
        measured_noise_m,
        local_noise: (measured_noise_m > 0.0).then_some(local),
        occ_w: gw,
        occ_h: gh,
        // Cell (x, y) has centre a0 + (x + 0.5) cell.
        to_uv: [0.5, cell / la, 0.5, cell / lb],
        spacing: [sample / la, sample / lb],
    })
}

fn close3x3(occ: &[bool], w: usize, h: usize) -> Vec<bool> {
    let morph = |src: &[bool], dilate: bool| -> Vec<bool> {
        (0..w * h)
            .map(|i| {
                let (r, c) = (i / w, i % w);
                let mut any = false;
                let mut all = true;
                for rr in r.saturating_sub(1)..=(r + 1).min(h - 1) {
                    for cc in c.saturating_sub(1)..=(c + 1).min(w - 1) {
                        let x = src[rr * w + cc];
                        any |= x;
                        all &= x;
                    }
                }
                if dilate {
                    any
                } else {
                    all
                }
            })
            .collect()
    };
    let d = morph(occ, true);
    let e = morph(&d, false);
    // Erosion at the grid border must not eat original cells.
    e.iter().zip(occ).map(|(&a, &b)| a || b).collect()
}

/// HK patches along the grid's rows (u) and columns (v).
fn hk_patches(prep: &Prepared, tol: f64) -> Result<[usize; 2], SurfaceError> {
    let img = &prep.hk_image;
    let field = curvature_range_image(
        img,
        &GridCurvatureParams {
            method: GridMethod::Bicubic5x5,
            half_window: 2,
            max_depth_step_rel: 0.02,
            smoothing: None,
        },
    )?;
    let l = prep.extent.max(f64::MIN_POSITIVE);
    let h_inner = 8.0 * tol / (l * l);
    let params = HkParams {
        h_inner,
        h_outer: 2.0 * h_inner,
        k_inner: h_inner * h_inner,
        k_outer: 4.0 * h_inner * h_inner,
        dilation_iterations: 10,
    };
    let map = classify_hk(
        &field.mean,
        &field.gaussian,
        &img.valid,
        img.width,
        img.height,
        &params,
    )?;
    let (w, h) = (img.width, img.height);
    let count_line = |classes: &mut dyn Iterator<Item = HkClass>, len: usize| -> Option<usize> {
        let min_run = (len / 20).max(3);
        let mut runs: Vec<(HkClass, usize)> = Vec::new();
        let mut known = 0;
        for c in classes.filter(|c| *c != HkClass::Unknown) {
            known += 1;
            match runs.last_mut() {
                Some((k, n)) if *k == c => *n += 1,
                _ => runs.push((c, 1)),
            }
        }
        if known < min_run {
            return None;
        }
        let mut merged: Vec<HkClass> = Vec::new();
        for (c, n) in runs {
            if n >= min_run && merged.last() != Some(&c) {
                merged.push(c);
            }
        }
        Some(merged.len().max(1))
    };
    let percentile = |mut v: Vec<usize>| -> usize {
        if v.is_empty() {
            return 1;
        }
        v.sort_unstable();
        v[((v.len() - 1) as f64 * 0.9).round() as usize]
    };
    let rows: Vec<usize> = (0..h)
        .filter_map(|r| count_line(&mut (0..w).map(|c| map.classes[r * w + c]), w))
        .collect();
    let cols: Vec<usize> = (0..w)
        .filter_map(|c| count_line(&mut (0..h).map(|r| map.classes[r * w + c]), h))
        .collect();
    Ok([percentile(rows), percentile(cols)])
}

fn uniform_knots(p: usize, spans: usize) -> Vec<f64> {
    let mut k = vec![0.0; p + 1];
    k.extend((1..spans).map(|i| i as f64 / spans as f64));
    k.extend(std::iter::repeat_n(1.0, p + 1));
    k
}

/// Eq. 6 with the second-difference penalty: control points of a polynomial B-spline
/// surface on knots `ku`, `kv` fitted to `points` at `uv`.
fn least_squares(
    pu: usize,
    pv: usize,
    ku: &[f64],
    kv: &[f64],
    points: &[Point3<f64>],
    uv: &[[f64; 2]],
    smoothing: f64,
) -> Result<NurbsSurface, SurfaceError> {
    let nu = ku.len() - pu - 1;
    let nv = kv.len() - pv - 1;
    let nc = nu * nv;
    let band = pu.max(2) * nv + pv.max(2);
    let centre =
        points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / points.len().max(1) as f64;
    let mut a = BandMatrix::zeros(nc, band);
    let mut rhs = [vec![0.0; nc], vec![0.0; nc], vec![0.0; nc]];
    let mut idx = Vec::with_capacity((pu + 1) * (pv + 1));
    let mut wts = Vec::with_capacity((pu + 1) * (pv + 1));
    for (p, &[u, v]) in points.iter().zip(uv) {
        let su = find_span(pu, nu, ku, u);
        let sv = find_span(pv, nv, kv, v);
        let bu = ders_basis(su, u, pu, 0, ku);
        let bv = ders_basis(sv, v, pv, 0, kv);
        idx.clear();
        wts.clear();
        for (a_, nu_) in bu[0].iter().enumerate() {
            for (b_, nv_) in bv[0].iter().enumerate() {
                idx.push((su - pu + a_) * nv + (sv - pv + b_));
                wts.push(nu_ * nv_);
            }
        }
        let d = p.coords - centre;
        for x in 0..idx.len() {
            for y in 0..=x {
                a.add(idx[x], idx[y], wts[x] * wts[y]);
            }
            for (c, r) in rhs.iter_mut().enumerate() {
                r[idx[x]] += wts[x] * d[c];
            }
        }
    }
    let lambda = smoothing * points.len() as f64 / nc as f64;
    if lambda > 0.0 {
        let mut second = |k0: usize, k1: usize, k2: usize| {
            let ks = [k0, k1, k2];
            let cs = [1.0, -2.0, 1.0];
            for x in 0..3 {
                for y in 0..3 {
                    if ks[x] >= ks[y] {
                        a.add(ks[x], ks[y], lambda * cs[x] * cs[y]);
                    }
                }
            }
        };
        for i in 0..nu {
            for j in 0..nv {
                if i + 2 < nu {
                    second(i * nv + j, (i + 1) * nv + j, (i + 2) * nv + j);
                }
                if j + 2 < nv {
                    second(i * nv + j, i * nv + j + 1, i * nv + j + 2);
                }
            }
        }
    }
    // A tiny ridge relative to the mean diagonal guards against exactly singular systems
    // when smoothing is 0 and a control point has no data.
    let mean_diag = (0..a.order()).map(|i| a.diag(i)).sum::<f64>() / nc as f64;
    for i in 0..nc {
        a.add(i, i, 1e-12 * mean_diag);
    }
    let chol = a.cholesky().ok_or(SurfaceError::NotEnoughPoints {
        what: "least-squares control points (the normal equations are singular)",
        need: nc,
        got: points.len(),
    })?;
    for r in rhs.iter_mut() {
        chol.solve_in_place(r);
    }
    let control: Vec<Point3<f64>> = (0..nc)
        .map(|k| Point3::from(centre + Vector3::new(rhs[0][k], rhs[1][k], rhs[2][k])))
        .collect();
    Ok(NurbsSurface::try_new(
        pu,
        pv,
        ku.to_vec(),
        kv.to_vec(),
        control,
        vec![1.0; nc],
    )?)
}

/// Eq. 7: projects every sample onto `s` from its current parameters; returns distances.
fn project(s: &NurbsSurface, points: &[Point3<f64>], uv: &mut [[f64; 2]]) -> Vec<f64> {
    points
        .par_iter()
        .zip(uv.par_iter_mut())
        .with_min_len(256)
        .map(|(p, t)| {
            let cp = s.closest_point(p, *t);
            if cp.u.is_finite() && cp.v.is_finite() {
                *t = [cp.u, cp.v];
            }
            cp.distance
        })
        .collect()
}

fn stats(errors: &[f64]) -> (f64, f64) {
    let max = errors.iter().copied().fold(0.0, f64::max);
    let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len().max(1) as f64).sqrt();
    (max, rms)
}

/// Midpoints of the spans of `knots` (degree `p`) holding a parameter from `bad`, wider than
/// `min_width`; at most `room` of them (the spans with the most bad samples first).
fn spans_to_split(p: usize, knots: &[f64], bad: &[f64], min_width: f64, room: usize) -> Vec<f64> {
    let n = knots.len() - p - 1;
    let mut hits = vec![0usize; knots.len()];
    for &t in bad {
        hits[find_span(p, n, knots, t)] += 1;
    }
    let mut cand: Vec<(usize, usize)> = hits
        .iter()
        .enumerate()
        .filter(|&(s, &h)| h > 0 && s + 1 < knots.len() && knots[s + 1] - knots[s] > min_width)
        .map(|(s, &h)| (h, s))
        .collect();
    cand.sort_unstable_by(|a, b| b.cmp(a));
    let mut out: Vec<f64> = cand
        .into_iter()
        .take(room)
        .map(|(_, s)| 0.5 * (knots[s] + knots[s + 1]))
        .collect();
    out.sort_by(f64::total_cmp);
    out
}

/// Eq. 8 (Piegl 1989): moves, for each sample off by more than the tolerance (largest
/// first), the control point of largest basis value so that the foot point reaches the
/// sample; each control point moves at most once per pass. Returns the modified surface and
/// the number of control points moved.
fn modify_controls(
    s: &NurbsSurface,
    points: &[Point3<f64>],
    uv: &[[f64; 2]],
    errors: &[f64],
    tol: f64,
) -> Result<(NurbsSurface, usize), SurfaceError> {
    let (pu, pv) = (s.degree_u(), s.degree_v());
    let (nu, nv) = (s.count_u(), s.count_v());
    let (ku, kv) = (s.knots_u(), s.knots_v());
    let mut order: Vec<usize> = (0..points.len()).filter(|&i| errors[i] > tol).collect();
    order.sort_by(|&a, &b| errors[b].total_cmp(&errors[a]));
    let mut control = s.control().to_vec();
    let mut moved = vec![false; nu * nv];
    let mut count = 0;
    for i in order {
        let [u, v] = uv[i];
        let su = find_span(pu, nu, ku, u);
        let sv = find_span(pv, nv, kv, v);
        let bu = ders_basis(su, u, pu, 0, ku);
        let bv = ders_basis(sv, v, pv, 0, kv);
        let mut best = (0.0, 0usize);
        for (a, x) in bu[0].iter().enumerate() {
            for (b, y) in bv[0].iter().enumerate() {
                if x * y > best.0 {
                    best = (x * y, (su - pu + a) * nv + (sv - pv + b));
                }
            }
        }
        if best.0 <= 0.05 || moved[best.1] {
            continue;
        }
        let foot = s.eval(u, v);
        let vdir = points[i] - foot;
        let d = vdir.norm();
        if !(d.is_finite() && d > 0.0) {
            continue;
        }
        // F_new = F + alpha V, alpha = D / (|V| R_ij): the foot point moves by D along V.
        control[best.1] += vdir * (d / (d * best.0));
        moved[best.1] = true;
        count += 1;
    }
    let out = NurbsSurface::try_new(
        pu,
        pv,
        ku.to_vec(),
        kv.to_vec(),
        control,
        s.weights().to_vec(),
    )?;
    Ok((out, count))
}

/// The noise the refinement tests against: a global standard deviation (metres) and, for
/// clouds, each sample's local residual.
struct Noise<'a> {
    sigma: f64,
    local: Option<&'a [f64]>,
}

/// For each sample, whether its residual is explained by range noise of standard deviation
/// `sigma` (metres; per cell from the samples' local residuals when `noise.local` has at
/// least 8 of them there): its knot span cell's mean squared distance is at most
/// `sigma^2 (1 + k sqrt(2 / n))` over the cell's `n` samples (the `k`-sigma bound of a
/// chi-square mean), and its own distance at most `sigma (sqrt(2 ln N) + 1)` over all `N`
/// samples (beyond the largest excursion of `N` Gaussian samples). All false when `sigma`
/// is 0.
fn noise_explained(
    s: &NurbsSurface,
    uv: &[[f64; 2]],
    errors: &[f64],
    noise: &Noise,
    k: f64,
) -> Vec<bool> {
    let sigma = noise.sigma;
    if !(sigma > 0.0 && k.is_finite()) {
        return vec![false; errors.len()];
    }
    let (pu, pv) = (s.degree_u(), s.degree_v());
    let (nu, nv) = (s.count_u(), s.count_v());
    let (ku, kv) = (s.knots_u(), s.knots_v());
    let cells_v = nv - pv;
    let cell: Vec<usize> = uv
        .iter()
        .map(|&[u, v]| {
            let su = find_span(pu, nu, ku, u) - pu;
            let sv = find_span(pv, nv, kv, v) - pv;
            su * cells_v + sv
        })
        .collect();
    let cells = (nu - pu) * cells_v;
    let mut sum = vec![(0usize, 0.0f64); cells];
    for (&c, &e) in cell.iter().zip(errors) {
        sum[c].0 += 1;
        sum[c].1 += e * e;
    }
    // Each cell's noise: its own samples' local residuals when known (at least 8 of them),
    // the global sigma otherwise.
    let mut cell_sigma = vec![sigma; cells];
    if let Some(local) = noise.local {
        let mut per: Vec<Vec<f64>> = vec![Vec::new(); cells];
        for (&c, &r) in cell.iter().zip(local) {
            if r.is_finite() {
                per[c].push(r);
            }
        }
        for (cs, mut v) in cell_sigma.iter_mut().zip(per) {
            if v.len() >= 8 {
                let m = v.len() / 2;
                *cs = 1.4826 * *v.select_nth_unstable_by(m, f64::total_cmp).1;
            }
        }
    }
    let ok: Vec<bool> = sum
        .iter()
        .zip(&cell_sigma)
        .map(|(&(n, ss), &sc)| {
            n > 0 && ss / n as f64 <= sc * sc * (1.0 + k * (2.0 / n as f64).sqrt())
        })
        .collect();
    // No single Gaussian sample of n lies much beyond sigma sqrt(2 ln n): one that does is
    // shape (a rim, a crease) even in a cell whose mean the noise explains.
    let n = errors.len().max(2) as f64;
    let excursion = (2.0 * n.ln()).sqrt() + 1.0;
    cell.iter()
        .zip(errors)
        .map(|(&c, &e)| ok[c] && e <= cell_sigma[c] * excursion)
        .collect()
}

/// Fits a tensor-product NURBS surface to `input` until every sample is within
/// `params.tolerance_m` (see the module documentation for the procedure).
///
/// Convergence is reported, not forced: `converged == false` with the achieved errors when
/// the iteration or control-point cap is reached first (for example when the tolerance is
/// below the noise).
///
/// # Errors
/// [`SurfaceError::InvalidParameter`] for bad parameters or a mask of the wrong length,
/// [`SurfaceError::NotEnoughPoints`] for fewer than 16 usable samples, samples without 2-D
/// extent, or singular normal equations (`smoothing == 0` with empty spans),
/// [`SurfaceError::NoPlane`] for collinear or coincident samples (no surface, only a
/// degenerate sliver, could be fitted), and [`SurfaceError::Feature`] from the curvature
/// estimate.
///
/// # Example
/// ```
/// use marr_geom::Point3;
/// use marr_surface::nurbs_fit::{fit_nurbs, FitInput, NurbsFitParams};
/// // A 20 x 20 grid on z = 0.1 x^2 (metres).
/// let pts: Vec<Point3<f64>> = (0..400)
///     .map(|i| {
///         let (x, y) = ((i % 20) as f64 * 0.01, (i / 20) as f64 * 0.01);
///         Point3::new(x, y, 0.1 * x * x)
///     })
///     .collect();
/// let fit = fit_nurbs(&FitInput::Cloud(&pts), &NurbsFitParams {
///     tolerance_m: 1e-5, trim: false, ..Default::default()
/// }).unwrap();
/// assert!(fit.converged && fit.max_error_m <= 1e-5);
/// ```
pub fn fit_nurbs(
    input: &FitInput,
    params: &NurbsFitParams,
) -> Result<NurbsFitResult, SurfaceError> {
    validate(params)?;
    let prep = match input {
        FitInput::RangeImage { image, mask } => prepare_image(image, *mask)?,
        FitInput::Cloud(c) => prepare_cloud(c)?,
    };
    let tol = params.tolerance_m;
    let noise_sigma_m = params.noise_sigma_m.unwrap_or(prep.measured_noise_m);
    let noise = Noise {
        sigma: noise_sigma_m,
        // A given sigma is the user's: per-cell estimates only for a measured one.
        local: prep
            .local_noise
            .as_deref()
            .filter(|_| params.noise_sigma_m.is_none()),
    };
    let noise_k = params.noise_test_sigmas.unwrap_or(f64::INFINITY);
    let (pu, pv) = (params.degree_u, params.degree_v);
    let max_spans_u = params.max_controls - pu;
    let max_spans_v = params.max_controls - pv;
    let (hk, spans) = match params.initial_spans {
        Some(s) => ([0, 0], s),
        None => {
            let hk = hk_patches(&prep, tol)?;
            (hk, hk)
        }
    };
    let spans = [
        spans[0].clamp(1, max_spans_u),
        spans[1].clamp(1, max_spans_v),
    ];
    let mut ku = uniform_knots(pu, spans[0]);
    let mut kv = uniform_knots(pv, spans[1]);
    let points = prep.points;
    let mut uv = prep.uv;
    let mut surface = least_squares(pu, pv, &ku, &kv, &points, &uv, params.smoothing)?;
    let initial_controls = [surface.count_u(), surface.count_v()];
    let mut history = Vec::new();
    let mut inserted = [0usize; 2];
    let mut modified_total = 0;
    let mut errors = Vec::new();
    let mut converged = false;
    let mut noise_limited = false;
    let mut iterations = 0;
    let min_w = [
        params.min_samples_per_span * prep.spacing[0],
        params.min_samples_per_span * prep.spacing[1],
    ];
    for it in 0..=params.max_iterations {
        iterations = it;
        // Steps 3-4: parameter refinement (eq. 7), then control points again (eq. 6).
        for _ in 0..params.parameter_refinements {
            project(&surface, &points, &mut uv);
            surface = least_squares(pu, pv, &ku, &kv, &points, &uv, params.smoothing)?;
        }
        errors = project(&surface, &points, &mut uv);
        let (mut max, mut rms) = stats(&errors);
        // Samples beyond the tolerance in cells the noise explains drive no refinement.
        let explained = noise_explained(&surface, &uv, &errors, &noise, noise_k);
        let shape_errors: Vec<f64> = errors
            .iter()
            .zip(&explained)
            .map(|(&e, &x)| if x { 0.0 } else { e })
            .collect();
        // Step 6: control-point modification (eq. 8) where samples are still off.
        let mut modified = 0;
        if max > tol && shape_errors.iter().any(|&e| e > tol) {
            let (cand, n_mod) = modify_controls(&surface, &points, &uv, &shape_errors, tol)?;
            if n_mod > 0 {
                let mut uv2 = uv.clone();
                let e2 = project(&cand, &points, &mut uv2);
                let (m2, r2) = stats(&e2);
                let explained2 = noise_explained(&cand, &uv2, &e2, &noise, noise_k);
                let shape_max = |e: &[f64], x: &[bool]| {
                    e.iter()
                        .zip(x)
                        .filter(|(_, &x)| !x)
                        .fold(0.0f64, |m, (&e, _)| m.max(e))
                };
                // Kept when it lowers the largest error, or (noise test on) the largest
                // error the noise does not explain without raising the largest one.
                let better = m2 < max
                    || (noise_k.is_finite()
                        && m2 <= max
                        && shape_max(&e2, &explained2) < shape_max(&errors, &explained));
                if better {
                    surface = cand;
                    uv = uv2;
                    errors = e2;
                    (max, rms) = (m2, r2);
                    modified = n_mod;
                    modified_total += n_mod;
                }
            }
        }
        history.push(FitIteration {
            controls: [surface.count_u(), surface.count_v()],
            max_error_m: max,
            rms_error_m: rms,
            modified_controls: modified,
        });
        if max <= tol {
            converged = true;
            break;
        }
        // Step 5: knots (and control points) where the error exceeds the tolerance and the
        // noise does not explain the cell's residuals.
        let explained = noise_explained(&surface, &uv, &errors, &noise, noise_k);
        let bad: Vec<usize> = (0..points.len())
            .filter(|&i| errors[i] > tol && !explained[i])
            .collect();
        if bad.is_empty() {
            noise_limited = true;
            break;
        }
        if it == params.max_iterations {
            break;
        }
        let bad_u: Vec<f64> = bad.iter().map(|&i| uv[i][0]).collect();
        let bad_v: Vec<f64> = bad.iter().map(|&i| uv[i][1]).collect();
        let room_u = params.max_controls.saturating_sub(surface.count_u());
        let room_v = params.max_controls.saturating_sub(surface.count_v());
        let new_u = spans_to_split(pu, &ku, &bad_u, min_w[0], room_u);
        let new_v = spans_to_split(pv, &kv, &bad_v, min_w[1], room_v);
        if new_u.is_empty() && new_v.is_empty() {
            break;
        }
        if !new_u.is_empty() {
            surface = surface.refine_u(&new_u)?;
        }
        if !new_v.is_empty() {
            surface = surface.refine_v(&new_v)?;
        }
        inserted[0] += new_u.len();
        inserted[1] += new_v.len();
        ku = surface.knots_u().to_vec();
        kv = surface.knots_v().to_vec();
        // The refined surface equals the old one; eq. 6 then places the new control points.
        surface = least_squares(pu, pv, &ku, &kv, &points, &uv, params.smoothing)?;
    }
    let (max_error_m, rms_error_m) = stats(&errors);
    let trim = if params.trim {
        // The occupancy of the samples' final parameters (eq. 7 moves them, most near the
        // boundary where the surface is steep), on the grid of the initial parameters: a
        // loop around where the samples now are, simple by construction.
        let (ow, oh) = (prep.occ_w, prep.occ_h);
        let [ox, sx, oy, sy] = prep.to_uv;
        let mut occ = vec![false; ow * oh];
        for t in &uv {
            let x = (t[0] / sx - ox).round().clamp(0.0, (ow - 1) as f64) as usize;
            let y = (t[1] / sy - oy).round().clamp(0.0, (oh - 1) as f64) as usize;
            occ[y * ow + x] = true;
        }
        let occ = close3x3(&occ, ow, oh);
        trim::trim_from_occupancy(
            &occ,
            ow,
            oh,
            params.trim_simplify_cells,
            params.trim_min_hole_cells,
            params.trim_margin_cells,
            |p| [(p[0] + ox) * sx, (p[1] + oy) * sy],
        )
    } else {
        None
    };
    Ok(NurbsFitResult {
        surface,
        max_error_m,
        rms_error_m,
        converged,
        noise_sigma_m,
        noise_limited,
        iterations,
        hk_patches: hk,
        initial_controls,
        knots_inserted: inserted,
        modified_controls: modified_total,
        points,
        source_index: prep.source_index,
        params: uv,
        errors,
        trim,
        history,
    })
}
