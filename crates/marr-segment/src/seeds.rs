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
//! `marr_features`) are undefined. It replaces the per-pixel PCA frame + 10 x 10 bicubic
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
    /// Erosion of each component (4-neighbour steps).
    pub erosion_px: usize,
    /// Smallest seed kept (pixels, after erosion).
    pub min_seed_px: usize,
    /// Components never join across a relative depth jump larger than this.
    pub depth_jump_rel: f64,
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
pub(crate) fn components_bridged<K: PartialEq + Copy>(
    nbrs: &[[u32; 4]],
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
            for &j in &nbrs[i] {
                if j == NO_NEIGHBOUR {
                    continue;
                }
                let j = j as usize;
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
        nbrs,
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

/// Mean and Gaussian curvature per pixel by the separable 5 x 5 grid quadric (module docs);
/// NaN where the window is incomplete or crosses a depth step.
pub fn grid_quadric_hk(img: &RangeImage) -> (Vec<f64>, Vec<f64>) {
    const STEP_REL: f64 = 0.02;
    let (w, h) = (img.width, img.height);
    let pinhole = matches!(img.sensor, SensorModel::Pinhole(_));
    let hk: Vec<(f64, f64)> = (0..w * h)
        .into_par_iter()
        .with_min_len(w.max(1))
        .map(|i| {
            let nan = (f64::NAN, f64::NAN);
            let (row, col) = (i / w, i % w);
            if !img.valid[i] || row < 2 || col < 2 || row + 2 >= h || col + 2 >= w {
                return nan;
            }
            let c = img.points[i];
            let zc = c.z.abs();
            // Row sums S0 = sum X, S1 = sum u X, S2 = sum (u^2 - 2) X per row v.
            let mut s0 = [Vector3::zeros(); 5];
            let mut s1 = [Vector3::zeros(); 5];
            let mut s2 = [Vector3::zeros(); 5];
            for (k, r) in (row - 2..=row + 2).enumerate() {
                let dv = r.abs_diff(row);
                for (m, cc) in (col - 2..=col + 2).enumerate() {
                    let j = r * w + cc;
                    if !img.valid[j] {
                        return nan;
                    }
                    let p = img.points[j];
                    let dist = dv.max(cc.abs_diff(col)) as f64;
                    if !((p.z - c.z).abs() <= STEP_REL * zc * dist) && j != i {
                        return nan;
                    }
                    let d = p - c;
                    let u = m as f64 - 2.0;
                    s0[k] += d;
                    s1[k] += d * u;
                    s2[k] += d * (u * u - 2.0);
                }
            }
            let mut xu = Vector3::zeros();
            let mut xv = Vector3::zeros();
            let mut xuu = Vector3::zeros();
            let mut xvv = Vector3::zeros();
            let mut xuv = Vector3::zeros();
            for k in 0..5 {
                let v = k as f64 - 2.0;
                xu += s1[k];
                xuu += s2[k];
                xv += s0[k] * v;
                xvv += s0[k] * (v * v - 2.0);
                xuv += s1[k] * v;
            }
            let (xu, xv) = (xu / 50.0, xv / 50.0);
            let (xuu, xvv, xuv) = (xuu * (2.0 / 70.0), xvv * (2.0 / 70.0), xuv / 100.0);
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
    params.validate()?;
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
            h_inner: params.h_inner,
            h_outer: params.h_outer,
            k_inner: params.k_inner,
            k_outer: params.k_outer,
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
