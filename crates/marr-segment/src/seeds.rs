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

use crate::SegmentError;
use marr_features::curvature::{
    curvature_range_image, smooth::SmoothingParams, GridCurvatureParams,
};
use marr_features::hk::{classify_hk, HkClass, HkMap, HkParams};
use marr_geom::RangeImage;
use serde::{Deserialize, Serialize};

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
    /// Curvature-consistency smoothing iterations after the curvature estimate (0 = none).
    pub curvature_smoothing_iterations: usize,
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

/// 4-connected components of pixels with `key(i) = Some(k)` and equal keys; returns the
/// component id per pixel (`u32::MAX` = none) and the component count.
pub(crate) fn components4<K: PartialEq + Copy>(
    w: usize,
    h: usize,
    key: impl Fn(usize) -> Option<K>,
) -> (Vec<u32>, usize) {
    components4_linked(w, h, key, |_, _| true)
}

/// As [`components4`], but neighbours join only when `linked(i, j)`.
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

/// HK seeds of a (pre-processed) range image (module docs).
///
/// # Errors
/// [`SegmentError::InvalidParameter`] from [`SeedParams::validate`];
/// [`SegmentError::Feature`] from the curvature and HK estimators.
pub fn find_seeds(img: &RangeImage, params: &SeedParams) -> Result<SeedMap, SegmentError> {
    params.validate()?;
    crate::preprocess::check_image(img)?;
    let (w, h) = (img.width, img.height);
    let gp = GridCurvatureParams {
        smoothing: (params.curvature_smoothing_iterations > 0).then(|| SmoothingParams {
            iterations: params.curvature_smoothing_iterations,
            ..Default::default()
        }),
        ..Default::default()
    };
    let field = curvature_range_image(img, &gp)?;
    let hk = classify_hk(
        &field.mean,
        &field.gaussian,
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
