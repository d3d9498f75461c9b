//! Seed regions (seed 003, "Curvature Classification", "Morphological Hysteresis
//! Thresholding", "Connected Components Analysis").
//!
//! H and K come from [`marr_features::curvature::curvature_range_image`] (bicubic 5 x 5 fits,
//! optional curvature-consistency smoothing) on the diffused image; their signs are
//! classified by [`marr_features::hk::classify_hk`] with inner / outer thresholds and the
//! 3 x 3 cross dilation into Unknown pixels. 4-connected components of equal HK class
//! (Unknown excluded) are the seeds; each is eroded by `erosion_px` 4-neighbour steps (the
//! curvature window straddles boundaries, so seed borders are the least reliable pixels)
//! and kept if at least `min_seed_px` pixels remain.
//!
//! # Thresholds from the noise (measured; off by default)
//! The curvature noise of a fixed-window fit grows like `sigma / s^2` (range noise over the
//! squared pixel footprint); [`estimate_range_noise`] measures both per image (second
//! differences along the rays, robust to creases: 0.50-0.51 mm on the 0.5 mm ABW-like
//! scans). At 0.5 mm noise and 1 mm pixels the 5 x 5 `|H|` on planes has a median of
//! 12-36 / m (after diffusion), so the default 8 / 15 / m thresholds leave planes with few
//! flat pixels (a stepped-shaft end face gets no seed). Raising `h_inner` to
//! `hk_noise_inner sigma / s^2` (0.024 / 0.032 / 0.04 / 0.05, outer ~1.9x) gave 74 / 74 /
//! 76 / 71 of 88 regions on 3 views (baseline 73), 104 / 101 of 117 on 4 views (0.032 /
//! 0.04; baseline 104) and 48 -> 43 of 92 at Perceptron-like noise: no consistent gain,
//! because a shallow cone's `H` (~18 / m) is inside the same noise band and turns flat.
//! Larger curvature windows (7 x 7, 9 x 9; [`grid_quadric_hk_window`]) were worse (72, 68
//! of 88). The estimate is reported in `SegmentDiagnostics`; the scaling is opt-in.
//!
//! # Seeds at the scale of the noise
//! The thresholds above were tuned where `c = sigma / s^2` (range noise over squared pixel
//! footprint) is about 500 / m (0.5 mm noise, 1 mm pixels). On finer pixels the 5 x 5
//! curvature and normals are dominated by noise: at Perceptron-like 2 mm noise on 0.22 mm
//! pixels (`c` = 40,000 / m) the block-holes part came out with 2 of 14 regions correct
//! and the analytic cone and sphere with none. With `c` above
//! [`SeedParams::coarse_curvature_scale`], [`find_seeds_at_noise_scale`] finds the seeds on
//! a [`block_average`] of `f x f` pixels and maps them back, and the growing stage's pixel
//! normals use a window of stride `f`; growing, fitting and boundaries stay at full
//! resolution. Measured (`examples/evaluate.rs`, 3 views of the 7 parts, correct regions
//! at T = 0.8; limit 0 = off / 1000 / 2000 / 3000; before curvature on incomplete
//! windows, which later moved 120 px ABW-like to 82/86 and left 1000 vs 2000 equal on
//! ABW-like up to 256 px, 121 vs 138 of 261 at 512 px, Perceptron-like 51-59 vs 50-56):
//!
//! | image side, noise | off | 1000 | 2000 | 3000 |
//! |---|---|---|---|---|
//! | 120 px, ABW-like | 78/86 | 78 | 78 | 78 |
//! | 256 px, ABW-like | 114/146 | 115 | 114 | 114 |
//! | 512 px, ABW-like | 147/261 | 125 | 137 | 142 |
//! | 256 px, Perceptron-like | 40/152 | 60 | 55 | 42 |
//! | 512 px, Perceptron-like | 9/280 | 45 | 50 | 37 |
//!
//! The cost of the default (2000) is at 512 px ABW-like: `featuretype`'s 1-3 mm fillets and
//! bosses (100-500 px regions at 0.27 mm pixels) average away in the blocks (72 -> 62 of
//! 157); block-holes, the cone, the sphere and the l-bracket do not change or improve. At
//! 512 px most of the regions still missed are such small features whose sag from their
//! neighbours' intersection is under `tau`, which no choice of seeds recovers. A second
//! round of full-resolution HK components after the coarse seeds was tried (neutral to
//! worse: abc 24 -> 21, block-holes at 256 px 14 -> 10 with the fine seeds in round 0).
//!
//! # Curvature for seeding: separable 5 x 5 quadric (deviation from the seed, for speed)
//! The default [`SeedCurvature::Quadric5x5Grid`] fits, per window, a least-squares quadratic
//! `X(u, v)` to each coordinate of the 3-D points over the pixel grid (`u` = column, `v` =
//! row offsets in -2..=2) and takes H and K from the fundamental forms of that
//! parametrisation (exact for any sensor model, as seed 000's finite differences). On a
//! complete 5 x 5 grid the basis `1, u, v, u^2 - 2, uv, v^2 - 2` is orthogonal, so the
//! derivatives are fixed separable kernels (`X_u = sum u X / 50`, `X_uu = 2 sum (u^2-2) X /
//! 70`, `X_uv = sum u v X / 100`); the second derivatives equal those of a bicubic fit on
//! the same grid (the cubic terms are odd and orthogonal to them). Windows with an invalid
//! pixel or a depth step (`|dz| > 0.02 z` per pixel of Chebyshev distance, as in
//! `marr_features`) are undefined; a window with up to 40 % of its pixels missing (grazing
//! dropouts, a silhouette through its edge) gets the same quadratic by least squares on
//! its valid pixels (`window_lsq`). Measured on the issue-4 evaluation (3 views, 120 px,
//! T = 0.8): ABW-like 78 -> 82 of 86 regions correct, Perceptron-like 54 -> 50 of 90; at
//! 160 px 92 -> 92 and 52 -> 56; a cone seen along its axis (30-40 % dropouts, no complete
//! window) went from no labelled pixel to one cone region. Restricting it to windows
//! whose rows and columns all keep most pixels (no silhouette) gave 78 and 54 at 120 px. It replaces the per-pixel PCA frame + 10 x 10 bicubic
//! least squares of [`SeedCurvature::Bicubic5x5`] (`marr_features::curvature`), which took
//! 0.56 s of the 2.17 s bench (16 % of all cycles in `perf`); the separable path takes
//! ~0.02 s. Accuracy: every test in `tests/segment.rs` and `tests/kinect.rs` (region
//! recovery, plane angles within 0.2 degrees, cylinder radius within 0.2 mm, Kinect table
//! as one region) passes with either path; the fitted surfaces come from the growing stage,
//! not from the seed curvature.

use crate::SegmentError;
use marr_features::curvature::{
    curvature_range_image, smooth::SmoothingParams, GridCurvatureParams,
};
use marr_features::hk::{classify_hk, HkClass, HkMap, HkParams};
use marr_geom::{RangeImage, SensorModel};
use nalgebra::Vector3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Curvature estimator of the seeding stage (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SeedCurvature {
    /// Separable least-squares quadratic of the 3-D points over the 5 x 5 pixel grid
    /// (fast; default).
    #[default]
    Quadric5x5Grid,
    /// `marr_features::curvature` bicubic 5 x 5 in each window's PCA tangent frame (with
    /// `curvature_smoothing_iterations` of curvature-consistency smoothing).
    Bicubic5x5,
}

/// Parameters of [`find_seeds`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SeedParams {
    /// `|H| <=` this is Zero (1/m).
    pub h_inner: f64,
    /// `|H| >=` this is signed (1/m).
    pub h_outer: f64,
    /// `|K| <=` this is Zero (1/m^2).
    pub k_inner: f64,
    /// `|K| >=` this is signed (1/m^2).
    pub k_outer: f64,
    /// Passes of 3 x 3 cross dilation into Unknown pixels.
    pub dilation_iterations: usize,
    /// Curvature-consistency smoothing iterations after the curvature estimate (0 = none;
    /// only with [`SeedCurvature::Bicubic5x5`]).
    pub curvature_smoothing_iterations: usize,
    /// Curvature estimator.
    #[serde(default)]
    pub curvature: SeedCurvature,
    /// Noise-scaled thresholds (module docs, "Thresholds from the noise"): with a measured
    /// range noise `sigma` and pixel footprint `s`, `h_inner` is raised to at least
    /// `hk_noise_inner * sigma / s^2` (and `k_inner` to its square); 0 = fixed thresholds.
    #[serde(default = "default_hk_noise_inner")]
    pub hk_noise_inner: f64,
    /// As `hk_noise_inner` for `h_outer` (and `k_outer`).
    #[serde(default = "default_hk_noise_outer")]
    pub hk_noise_outer: f64,

    /// Seeds of images whose pixels are fine for their noise come from a block-averaged
    /// copy (module docs, "Seeds at the scale of the noise"): the block side is
    /// `f = round(sqrt(c / this))` with `c = sigma / s^2` the measured curvature-noise
    /// scale (1/m); the pixel normals of the growing stage use the same factor as their
    /// window stride. 0 = always full resolution. Default 2000 / m (measured, module docs):
    /// `f = 1` up to 0.5 mm noise on 0.6 mm pixels.
    #[serde(default = "default_coarse_curvature_scale")]
    pub coarse_curvature_scale: f64,
    /// Erosion of each component (4-neighbour steps).
    pub erosion_px: usize,
    /// Smallest seed kept (pixels, after erosion).
    pub min_seed_px: usize,
    /// Components never join across a relative depth jump larger than this.
    pub depth_jump_rel: f64,
}

fn default_hk_noise_inner() -> f64 {
    0.0
}

fn default_hk_noise_outer() -> f64 {
    0.0
}

fn default_coarse_curvature_scale() -> f64 {
    2000.0
}

impl Default for SeedParams {
    /// Seed 003 gives no numbers ("inner ~ the median curvature of the planar region, outer ~
    /// the smallest curvature of the curved one"); these suit parts of 5-50 mm radius at
    /// ABW-like noise: `|H| < 8 / m` flat, `|H| > 15 / m` curved (a 30 mm cylinder has
    /// `H = 16.7 / m`), K thresholds squared-consistent.
    fn default() -> Self {
        Self {
            h_inner: 8.0,
            h_outer: 15.0,
            k_inner: 60.0,
            k_outer: 200.0,
            dilation_iterations: 10,
            curvature_smoothing_iterations: 0,
            curvature: SeedCurvature::Quadric5x5Grid,
            hk_noise_inner: default_hk_noise_inner(),
            hk_noise_outer: default_hk_noise_outer(),
            coarse_curvature_scale: default_coarse_curvature_scale(),
            erosion_px: 1,
            min_seed_px: 30,
            depth_jump_rel: 0.005,
        }
    }
}

impl SeedParams {
    /// Checks thresholds and sizes.
    ///
    /// # Errors
    /// [`SegmentError::InvalidParameter`] naming the field.
    pub fn validate(&self) -> Result<(), SegmentError> {
        let ok = |i: f64, o: f64| i.is_finite() && o.is_finite() && i >= 0.0 && o >= i;
        if !ok(self.h_inner, self.h_outer) || !ok(self.k_inner, self.k_outer) {
            return Err(SegmentError::InvalidParameter {
                name: "hk thresholds",
                reason: format!("need 0 <= inner <= outer, got {self:?}"),
            });
        }
        if !(self.coarse_curvature_scale >= 0.0 && self.coarse_curvature_scale.is_finite()) {
            return Err(SegmentError::InvalidParameter {
                name: "coarse_curvature_scale",
                reason: format!(
                    "must be finite and >= 0, got {}",
                    self.coarse_curvature_scale
                ),
            });
        }
        if self.min_seed_px == 0 {
            return Err(SegmentError::InvalidParameter {
                name: "min_seed_px",
                reason: "must be at least 1".into(),
            });
        }
        Ok(())
    }
}

/// One seed region.
#[derive(Debug, Clone, PartialEq)]
pub struct Seed {
    /// Its HK class.
    pub class: HkClass,
    /// Row-major pixel indices (ascending).
    pub pixels: Vec<u32>,
}

/// Result of [`find_seeds`].
#[derive(Debug, Clone, PartialEq)]
pub struct SeedMap {
    /// The HK classification.
    pub hk: HkMap,
    /// Seeds, largest first.
    pub seeds: Vec<Seed>,
    /// Connected components before erosion and size filtering.
    pub components: usize,
}

/// 4-connected components of pixels with `key(i) = Some(k)` and equal keys whose
/// neighbours join only when `linked(i, j)`; returns the component id per pixel
/// (`u32::MAX` = none) and the component count.
pub(crate) fn components4_linked<K: PartialEq + Copy>(
    w: usize,
    h: usize,
    key: impl Fn(usize) -> Option<K>,
    linked: impl Fn(usize, usize) -> bool,
) -> (Vec<u32>, usize) {
    let mut comp = vec![u32::MAX; w * h];
    let mut n = 0u32;
    let mut stack = Vec::new();
    for s in 0..w * h {
        if comp[s] != u32::MAX {
            continue;
        }
        let Some(k) = key(s) else { continue };
        comp[s] = n;
        stack.push(s);
        while let Some(i) = stack.pop() {
            let (r, c) = (i / w, i % w);
            let mut visit = |j: usize, stack: &mut Vec<usize>| {
                if comp[j] == u32::MAX && key(j) == Some(k) && linked(i, j) {
                    comp[j] = n;
                    stack.push(j);
                }
            };
            if r > 0 {
                visit(i - w, &mut stack);
            }
            if r + 1 < h {
                visit(i + w, &mut stack);
            }
            if c > 0 {
                visit(i - 1, &mut stack);
            }
            if c + 1 < w {
                visit(i + 1, &mut stack);
            }
        }
        n += 1;
    }
    (comp, n as usize)
}

/// 4-connected components of equal, known HK class among the pixels with `take(i)`, never
/// joined across a depth jump (`|dz| > depth_jump_rel * z`; the dilation fills step pixels
/// too, and would otherwise connect surfaces on both sides of a step).
pub(crate) fn hk_components(
    img: &RangeImage,
    classes: &[HkClass],
    depth_jump_rel: f64,
    take: impl Fn(usize) -> bool,
) -> (Vec<u32>, usize) {
    components4_linked(
        img.width,
        img.height,
        |i| {
            let c = classes[i];
            (img.valid[i] && c != HkClass::Unknown && take(i)).then_some(c)
        },
        |i, j| {
            let (a, b) = (img.points[i].z, img.points[j].z);
            (a - b).abs() <= depth_jump_rel * a.abs().max(b.abs())
        },
    )
}

/// No neighbour in a [`bridged_neighbours`] table.
pub(crate) const NO_NEIGHBOUR: u32 = u32::MAX;

/// The 4-neighbours of every valid pixel across dropouts: in each of the four grid
/// directions, the first valid pixel at most `max_gap + 1` steps away when every pixel in
/// between is invalid ([`NO_NEIGHBOUR`] otherwise, and for invalid pixels). The relation is
/// symmetric; with `max_gap = 0` it is the plain 4-adjacency of valid pixels.
pub(crate) fn bridged_neighbours(
    valid: &[bool],
    w: usize,
    h: usize,
    max_gap: usize,
) -> Vec<[u32; 4]> {
    (0..w * h)
        .into_par_iter()
        .with_min_len(w.max(1))
        .map(|i| {
            let mut out = [NO_NEIGHBOUR; 4];
            if !valid[i] {
                return out;
            }
            let (r, c) = ((i / w) as isize, (i % w) as isize);
            for (k, (dr, dc)) in [(-1isize, 0isize), (1, 0), (0, -1), (0, 1)]
                .into_iter()
                .enumerate()
            {
                for step in 1..=(max_gap as isize + 1) {
                    let (rr, cc) = (r + dr * step, c + dc * step);
                    if rr < 0 || cc < 0 || rr >= h as isize || cc >= w as isize {
                        break;
                    }
                    let j = rr as usize * w + cc as usize;
                    if valid[j] {
                        out[k] = j as u32;
                        break;
                    }
                }
            }
            out
        })
        .collect()
}

/// Grid steps between two pixels of the same row or column (1 for plain neighbours).
pub(crate) fn grid_steps(i: usize, j: usize, w: usize) -> usize {
    let d = i.abs_diff(j);
    if d < w {
        d.max(1)
    } else {
        (d / w.max(1)).max(1)
    }
}

/// As [`components4_linked`] over a [`bridged_neighbours`] table.
/// (Also over the k-NN graph of an unorganised cloud.)
pub(crate) fn components_bridged<K: PartialEq + Copy>(
    nbrs: crate::grow::Adjacency<'_>,
    key: impl Fn(usize) -> Option<K>,
    linked: impl Fn(usize, usize) -> bool,
) -> (Vec<u32>, usize) {
    let mut comp = vec![u32::MAX; nbrs.len()];
    let mut n = 0u32;
    let mut stack = Vec::new();
    for s in 0..nbrs.len() {
        if comp[s] != u32::MAX {
            continue;
        }
        let Some(k) = key(s) else { continue };
        comp[s] = n;
        stack.push(s);
        while let Some(i) = stack.pop() {
            for j in crate::grow::neighbours(nbrs, i) {
                if comp[j] == u32::MAX && key(j) == Some(k) && linked(i, j) {
                    comp[j] = n;
                    stack.push(j);
                }
            }
        }
        n += 1;
    }
    (comp, n as usize)
}

/// As [`hk_components`] over a [`bridged_neighbours`] table; the depth-jump test scales
/// with the number of grid steps bridged.
pub(crate) fn hk_components_bridged(
    img: &RangeImage,
    nbrs: &[[u32; 4]],
    classes: &[HkClass],
    depth_jump_rel: f64,
    take: impl Fn(usize) -> bool,
) -> (Vec<u32>, usize) {
    let w = img.width;
    components_bridged(
        crate::grow::Adjacency::Grid(nbrs),
        |i| {
            let c = classes[i];
            (img.valid[i] && c != HkClass::Unknown && take(i)).then_some(c)
        },
        |i, j| {
            let (a, b) = (img.points[i].z, img.points[j].z);
            (a - b).abs() <= depth_jump_rel * a.abs().max(b.abs()) * grid_steps(i, j, w) as f64
        },
    )
}

/// Largest `half` of [`grid_quadric_hk_window`] (larger values are clamped).
pub const MAX_HALF: usize = 5;

pub use marr_features::range_noise::{estimate_range_noise, RangeNoise};

/// Mean and Gaussian curvature per pixel by the separable 5 x 5 grid quadric (module docs);
/// NaN where the window is incomplete or crosses a depth step.
pub fn grid_quadric_hk(img: &RangeImage) -> (Vec<f64>, Vec<f64>) {
    grid_quadric_hk_window(img, 2)
}

/// `(X_u, X_v, X_uu, X_vv, X_uv)` of one window (metres per pixel and per pixel^2).
type WindowDerivatives = (
    Vector3<f64>,
    Vector3<f64>,
    Vector3<f64>,
    Vector3<f64>,
    Vector3<f64>,
);

/// Derivatives `(X_u, X_v, X_uu, X_vv, X_uv)` of the least-squares quadratic
/// `X(u, v) = X0 + a u + b v + c u^2 + d uv + e v^2` (each coordinate) through the valid
/// pixels of the window, for windows with missing pixels (grazing dropouts leave 30-40 %
/// of a steep surface's pixels empty in a random pattern, so no complete window exists and
/// the separable kernels would leave the whole surface without curvature: a cone seen
/// along its axis at ABW-like noise got no seed and not one labelled pixel). The basis is
/// not orthogonal on an incomplete grid, so the 6 x 6 normal equations are solved
/// (Cholesky); `None` when they are singular.
fn window_lsq(img: &RangeImage, row: usize, col: usize, half: usize) -> Option<WindowDerivatives> {
    let w = img.width;
    let c = img.points[row * w + col];
    let mut ata = nalgebra::Matrix6::<f64>::zeros();
    let mut atb = nalgebra::Matrix6x3::<f64>::zeros();
    for r in row - half..=row + half {
        for cc in col - half..=col + half {
            let j = r * w + cc;
            if !img.valid[j] {
                continue;
            }
            let (u, v) = (cc as f64 - col as f64, r as f64 - row as f64);
            let phi = nalgebra::Vector6::new(1.0, u, v, u * u, u * v, v * v);
            ata += phi * phi.transpose();
            let d = img.points[j] - c;
            atb += phi * d.transpose();
        }
    }
    let sol = ata.cholesky()?.solve(&atb);
    let row_of = |k: usize| Vector3::new(sol[(k, 0)], sol[(k, 1)], sol[(k, 2)]);
    Some((
        row_of(1),
        row_of(2),
        row_of(3) * 2.0,
        row_of(5) * 2.0,
        row_of(4),
    ))
}

/// As [`grid_quadric_hk`] over a `(2 half + 1)^2` window (`half >= 1`; 2 = 5 x 5): the
/// separable kernels of the orthogonal basis `1, u, v, u^2 - m, uv, v^2 - m` with
/// `m = half (half + 1) / 3` the mean of `u^2` over the window.
pub fn grid_quadric_hk_window(img: &RangeImage, half: usize) -> (Vec<f64>, Vec<f64>) {
    const STEP_REL: f64 = 0.02;
    let half = half.clamp(1, MAX_HALF);
    let n = 2 * half + 1;
    let hf = half as f64;
    let m2 = hf * (hf + 1.0) / 3.0;
    let su2: f64 = (0..n).map(|k| (k as f64 - hf).powi(2)).sum();
    let sq: f64 = (0..n).map(|k| ((k as f64 - hf).powi(2) - m2).powi(2)).sum();
    let (w, h) = (img.width, img.height);
    let pinhole = matches!(img.sensor, SensorModel::Pinhole(_));
    let hk: Vec<(f64, f64)> = (0..w * h)
        .into_par_iter()
        .with_min_len(w.max(1))
        .map(|i| {
            let nan = (f64::NAN, f64::NAN);
            let (row, col) = (i / w, i % w);
            if !img.valid[i] || row < half || col < half || row + half >= h || col + half >= w {
                return nan;
            }
            let c = img.points[i];
            let zc = c.z.abs();
            // Row sums S0 = sum X, S1 = sum u X, S2 = sum (u^2 - m) X per row v.
            let mut s0 = [Vector3::zeros(); 2 * MAX_HALF + 1];
            let mut s1 = [Vector3::zeros(); 2 * MAX_HALF + 1];
            let mut s2 = [Vector3::zeros(); 2 * MAX_HALF + 1];
            let mut missing = 0usize;
            for (k, r) in (row - half..=row + half).enumerate() {
                let dv = r.abs_diff(row);
                for (m, cc) in (col - half..=col + half).enumerate() {
                    let j = r * w + cc;
                    if !img.valid[j] {
                        missing += 1;
                        continue;
                    }
                    let p = img.points[j];
                    let dist = dv.max(cc.abs_diff(col)) as f64;
                    if !((p.z - c.z).abs() <= STEP_REL * zc * dist) && j != i {
                        return nan;
                    }
                    let d = p - c;
                    let u = m as f64 - hf;
                    s0[k] += d;
                    s1[k] += d * u;
                    s2[k] += d * (u * u - m2);
                }
            }
            let (xu, xv, xuu, xvv, xuv) = if missing == 0 {
                let mut xu = Vector3::zeros();
                let mut xv = Vector3::zeros();
                let mut xuu = Vector3::zeros();
                let mut xvv = Vector3::zeros();
                let mut xuv = Vector3::zeros();
                for k in 0..n {
                    let v = k as f64 - hf;
                    xu += s1[k];
                    xuu += s2[k];
                    xv += s0[k] * v;
                    xvv += s0[k] * (v * v - m2);
                    xuv += s1[k] * v;
                }
                let nf = n as f64;
                (
                    xu / (nf * su2),
                    xv / (nf * su2),
                    xuu * (2.0 / (nf * sq)),
                    xvv * (2.0 / (nf * sq)),
                    xuv / (su2 * su2),
                )
            } else if 5 * missing <= 2 * n * n {
                match window_lsq(img, row, col, half) {
                    Some(d) => d,
                    None => return nan,
                }
            } else {
                return nan;
            };
            let Some(mut n) = xu.cross(&xv).try_normalize(1e-300) else {
                return nan;
            };
            let toward = if pinhole { -c.coords } else { -Vector3::z() };
            if n.dot(&toward) < 0.0 {
                n = -n;
            }
            let (e, f, g) = (xu.dot(&xu), xu.dot(&xv), xv.dot(&xv));
            let (l, m, nn) = (-xuu.dot(&n), -xuv.dot(&n), -xvv.dot(&n));
            let det = e * g - f * f;
            if !(det > 0.0 && det.is_finite()) {
                return nan;
            }
            (
                (e * nn - 2.0 * f * m + g * l) / (2.0 * det),
                (l * nn - m * m) / det,
            )
        })
        .collect();
    hk.into_iter().unzip()
}

/// HK seeds of a (pre-processed) range image (module docs).
///
/// # Errors
/// [`SegmentError::InvalidParameter`] from [`SeedParams::validate`];
/// [`SegmentError::Feature`] from the curvature and HK estimators.
pub fn find_seeds(img: &RangeImage, params: &SeedParams) -> Result<SeedMap, SegmentError> {
    find_seeds_with_noise(img, params, None)
}

/// The H and K thresholds of `params` raised by the noise (see
/// [`SeedParams::hk_noise_inner`]): `(h_inner, h_outer, k_inner, k_outer)`.
pub fn noise_scaled_thresholds(params: &SeedParams, noise: Option<RangeNoise>) -> [f64; 4] {
    let mut t = [
        params.h_inner,
        params.h_outer,
        params.k_inner,
        params.k_outer,
    ];
    if let Some(n) = noise {
        let c = n.curvature_scale();
        if c.is_finite() {
            let (hi, ho) = (params.hk_noise_inner * c, params.hk_noise_outer * c);
            t[0] = t[0].max(hi);
            t[1] = t[1].max(ho).max(t[0]);
            t[2] = t[2].max(hi * hi);
            t[3] = t[3].max(ho * ho).max(t[2]);
        }
    }
    t
}

/// [`find_seeds`] with the thresholds raised by the measured range noise of the unsmoothed
/// image ([`noise_scaled_thresholds`]; `None` = the fixed thresholds).
///
/// # Errors
/// As [`find_seeds`].
pub fn find_seeds_with_noise(
    img: &RangeImage,
    params: &SeedParams,
    noise: Option<RangeNoise>,
) -> Result<SeedMap, SegmentError> {
    params.validate()?;
    let [h_inner, h_outer, k_inner, k_outer] = noise_scaled_thresholds(params, noise);
    crate::preprocess::check_image(img)?;
    let (w, h) = (img.width, img.height);
    let (mean, gaussian) = match params.curvature {
        SeedCurvature::Quadric5x5Grid => grid_quadric_hk(img),
        SeedCurvature::Bicubic5x5 => {
            let gp = GridCurvatureParams {
                smoothing: (params.curvature_smoothing_iterations > 0).then(|| SmoothingParams {
                    iterations: params.curvature_smoothing_iterations,
                    ..Default::default()
                }),
                ..Default::default()
            };
            let field = curvature_range_image(img, &gp)?;
            (field.mean, field.gaussian)
        }
    };
    let hk = classify_hk(
        &mean,
        &gaussian,
        &img.valid,
        w,
        h,
        &HkParams {
            h_inner,
            h_outer,
            k_inner,
            k_outer,
            dilation_iterations: params.dilation_iterations,
        },
    )?;
    let (comp, ncomp) = hk_components(img, &hk.classes, params.depth_jump_rel, |_| true);
    // Erosion: keep pixels whose 4-neighbours are all in the same component.
    let mut inner = comp.clone();
    for _ in 0..params.erosion_px {
        let prev = inner.clone();
        for i in 0..w * h {
            let k = prev[i];
            if k == u32::MAX {
                continue;
            }
            let (r, c) = (i / w, i % w);
            let keep = r > 0
                && r + 1 < h
                && c > 0
                && c + 1 < w
                && prev[i - w] == k
                && prev[i + w] == k
                && prev[i - 1] == k
                && prev[i + 1] == k;
            if !keep {
                inner[i] = u32::MAX;
            }
        }
    }
    let mut pix: Vec<Vec<u32>> = vec![Vec::new(); ncomp];
    for (i, &k) in inner.iter().enumerate() {
        if k != u32::MAX {
            pix[k as usize].push(i as u32);
        }
    }
    let mut seeds: Vec<Seed> = pix
        .into_iter()
        .filter(|p| p.len() >= params.min_seed_px)
        .map(|pixels| Seed {
            class: hk.classes[pixels[0] as usize],
            pixels,
        })
        .collect();
    seeds.sort_by(|a, b| {
        b.pixels
            .len()
            .cmp(&a.pixels.len())
            .then(a.pixels[0].cmp(&b.pixels[0]))
    });
    Ok(SeedMap {
        hk,
        seeds,
        components: ncomp,
    })
}

/// The block side for seeding (see [`SeedParams::coarse_curvature_scale`]): 1 when the
/// scaling is off, the noise is unknown, or the coarse image would be under 16 x 16.
pub fn coarse_factor(params: &SeedParams, noise: Option<RangeNoise>, w: usize, h: usize) -> usize {
    let Some(n) = noise else { return 1 };
    if params.coarse_curvature_scale <= 0.0 {
        return 1;
    }
    let c = n.curvature_scale();
    if !c.is_finite() {
        return 1;
    }
    let mut f = (c / params.coarse_curvature_scale)
        .sqrt()
        .round()
        .clamp(1.0, 8.0) as usize;
    while f > 1 && (w / f < 16 || h / f < 16) {
        f -= 1;
    }
    f
}

/// `img` averaged over `f x f` blocks: per block, the mean of the valid points whose ray
/// parameter lies within `depth_jump_rel` of the block's median (so a block across a depth
/// step takes the majority side, never a blend); a block with fewer than half its pixels
/// so kept is invalid. The sensor model is scaled to the coarse grid.
pub fn block_average(img: &RangeImage, f: usize, depth_jump_rel: f64) -> RangeImage {
    let f = f.max(1);
    let (w, h) = (img.width, img.height);
    let (cw, ch) = (w / f, h / f);
    let sensor = match &img.sensor {
        SensorModel::Pinhole(k) => {
            let ff = f as f64;
            SensorModel::Pinhole(marr_geom::PinholeIntrinsics {
                fx: k.fx / ff,
                fy: k.fy / ff,
                cx: (k.cx - 0.5 * (ff - 1.0)) / ff,
                cy: (k.cy - 0.5 * (ff - 1.0)) / ff,
            })
        }
        SensorModel::Orthographic { x0, y0, dx, dy } => {
            let ff = f as f64;
            SensorModel::Orthographic {
                x0: x0 + 0.5 * (ff - 1.0) * dx,
                y0: y0 + 0.5 * (ff - 1.0) * dy,
                dx: dx * ff,
                dy: dy * ff,
            }
        }
        other => other.clone(),
    };
    let ortho = matches!(img.sensor, SensorModel::Orthographic { .. });
    let t_of = |p: &nalgebra::Point3<f64>| if ortho { p.z } else { p.coords.norm() };
    let cells: Vec<Option<nalgebra::Point3<f64>>> = (0..cw * ch)
        .into_par_iter()
        .with_min_len(cw.max(1))
        .map(|b| {
            let (br, bc) = (b / cw, b % cw);
            let mut ts: Vec<(f64, usize)> = Vec::with_capacity(f * f);
            for r in br * f..(br + 1) * f {
                for c in bc * f..(bc + 1) * f {
                    let i = r * w + c;
                    if img.valid[i] {
                        ts.push((t_of(&img.points[i]), i));
                    }
                }
            }
            if 2 * ts.len() < f * f {
                return None;
            }
            let k = ts.len() / 2;
            let med = ts
                .select_nth_unstable_by(k, |a, b| a.0.total_cmp(&b.0))
                .1
                 .0;
            let tol = depth_jump_rel * med.abs();
            let (mut sum, mut n) = (Vector3::zeros(), 0usize);
            for &(t, i) in &ts {
                if (t - med).abs() <= tol {
                    sum += img.points[i].coords;
                    n += 1;
                }
            }
            (2 * n >= f * f).then(|| nalgebra::Point3::from(sum / n as f64))
        })
        .collect();
    let mut out = RangeImage::new(cw, ch, sensor);
    out.world_from_sensor = img.world_from_sensor;
    for (b, p) in cells.into_iter().enumerate() {
        if let Some(p) = p {
            out.points[b] = p;
            out.valid[b] = true;
        }
    }
    out
}

/// [`find_seeds_with_noise`] at the scale of the noise: with `f =` [`coarse_factor`] `> 1`
/// the seeds are found on [`block_average`]`(img, f)` and mapped back (every valid pixel
/// of a seed's blocks; each pixel takes its block's HK class; pixels beyond the last full
/// block take the class of the nearest block). Returns the map and `f`.
///
/// # Errors
/// As [`find_seeds`].
pub fn find_seeds_at_noise_scale(
    img: &RangeImage,
    params: &SeedParams,
    noise: Option<RangeNoise>,
) -> Result<(SeedMap, usize), SegmentError> {
    let f = coarse_factor(params, noise, img.width, img.height);
    if f <= 1 {
        return Ok((find_seeds_with_noise(img, params, noise)?, 1));
    }
    crate::preprocess::check_image(img)?;
    let coarse = block_average(img, f, params.depth_jump_rel);
    let cnoise = estimate_range_noise(&coarse, params.depth_jump_rel);
    let cm = find_seeds_with_noise(&coarse, params, cnoise.or(noise))?;
    let (w, h) = (img.width, img.height);
    let (cw, ch) = (coarse.width, coarse.height);
    let block_of = |i: usize| ((i / w / f).min(ch - 1)) * cw + ((i % w) / f).min(cw - 1);
    let classes = (0..w * h).map(|i| cm.hk.classes[block_of(i)]).collect();
    let h_sign = (0..w * h).map(|i| cm.hk.h_sign[block_of(i)]).collect();
    let k_sign = (0..w * h).map(|i| cm.hk.k_sign[block_of(i)]).collect();
    let seeds = cm
        .seeds
        .iter()
        .map(|s| {
            let mut pixels = Vec::with_capacity(s.pixels.len() * f * f);
            for &b in &s.pixels {
                let (br, bc) = (b as usize / cw, b as usize % cw);
                for r in br * f..(br + 1) * f {
                    for c in bc * f..(bc + 1) * f {
                        let i = r * w + c;
                        if img.valid[i] {
                            pixels.push(i as u32);
                        }
                    }
                }
            }
            pixels.sort_unstable();
            Seed {
                class: s.class,
                pixels,
            }
        })
        .filter(|s| !s.pixels.is_empty())
        .collect();
    Ok((
        SeedMap {
            hk: HkMap {
                width: w,
                height: h,
                classes,
                h_sign,
                k_sign,
            },
            seeds,
            components: cm.components,
        },
        f,
    ))
}
