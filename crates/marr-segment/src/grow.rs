//! Region growing (seed 003, "Region growing", "Expansion", "Contraction", "Intersection
//! boundary consistency") and the entry point [`segment_range_image`].
//!
//! 1. [`crate::preprocess`]: spikes out, diffusion (for curvature only).
//! 2. [`crate::seeds`]: HK seeds, largest first.
//! 3. For each seed (skipped when more than half of it already belongs to a grown region):
//!    fit ([`crate::fit::fit_surface`]: plane or robust Taubin quadric), then iterate
//!    **expand** (flood fill over 4-neighbours of pixels that satisfy the five conditions:
//!    4-adjacent; exact perpendicular distance <= `tau_m`; closer to this surface than to the
//!    surface of the region the pixel currently belongs to; 5 x 5 plane-fit pixel normal
//!    within `theta_rad` of the surface normal; normal angle smaller than to that other
//!    surface), **refit** on the expanded set, **contract** (pixels that fail the
//!    conditions against the new surface go back to their previous owner; the largest
//!    4-connected piece is kept), until the pixel set is stable or `max_iterations`.
//!    The exact distance ([`crate::fit::distance`]) is evaluated only where the Sampson
//!    distance is below `10 tau` (near a surface both agree to first order; far from it the
//!    Sampson distance overestimates only inside a tenth of the radius of the centre, where
//!    the exact distance exceeds `tau` anyway for radii above `11 tau`).
//! 4. **Merging**: adjacent regions whose union one surface explains (at least
//!    `merge_min_inlier_fraction` of each of the two regions within `tau` and `theta`; two planes merge
//!    only into a plane, and a quadric that is a plane pair is never accepted) are merged.
//!    Two adjacent planes whose normals differ by less than `merge_strip_angle_rad` (60
//!    degrees) may also merge into one curved surface that is not a plane pair: a gently
//!    curved surface grows as planar strips (each strip of width `sqrt(8 r tau)` fits a
//!    plane within `tau`; adjacent strip normals differ by `sqrt(8 tau / r)`, 26 degrees
//!    for r = 40 mm at tau = 1 mm), which the plane-only rule left apart (the bench
//!    cylinder was 10 strips; now 1 region). Regions larger than 1500 pixels are fitted and
//!    tested on an even subsample of at most 1500 pixels each (the 95 % test to about
//!    +-0.6 %); the merged region is refitted on all pixels by the next clean-up. Measured
//!    (`examples/evaluate`, ABW-like, 120 px): 3 views 73/88 unchanged, 4 views 101 -> 104
//!    of 117; Perceptron-like 3 views 47 -> 52 of 92; bench merge stage 0.18-0.25 s ->
//!    0.04 s without strips, 0.09 s with them.
//!
//! # Model selection over adjacent regions (issue 14 item 2)
//! An extension of the seed, which selects plane or quadric only within one region: where
//! one curved surface explains the union of two adjacent planes within `tau`, it replaces
//! them when it is also the better model of the union by
//! the Bayesian information criterion (`union_preferred`: `n ln(RSS / n) + k ln n` over the
//! union's sample, `k` = 3 per plane and 9 per quadric, residuals clipped at `tau`), the
//! same criterion [`crate::fit::fit_surface`] uses between plane and quadric within a
//! region. Candidates (`first_union_surface`, cheapest first): the Taubin quadric of the
//! union; for two planes, the circular cylinder about their common direction (an
//! algebraic circle in the cross-section, then the Levenberg-Marquardt cylinder of
//! [`crate::specialize`]). Below 45 degrees (the old strip angle) the Taubin quadric is
//! still accepted on the inlier rule alone, as before: with BIC there, `office1.pcd`
//! (tau 128 mm) kept two strips the old rule merged and one STEP face of that
//! segmentation was invalid in OpenCASCADE (the `marr` pipeline test). Greedy: a merged
//! union is a region again, so strips join one by one; a plane beside a curved region
//! joins it by the inlier rule as before. Two strips of a cylinder fit a plane *pair* as well as the cylinder and
//! Taubin returns the pair (a rank-2 quadric, rejected), which is why the cylinder is
//! proposed directly. A crease is fitted exactly by its two planes and only approximately
//! by any smooth quadric, so BIC keeps the planes even where the angle rule lets them be
//! tried; the strip angle went from 45 to 60 degrees because a Kinect-like bottle
//! (r = 35 mm, 1.6 m, tau 5.0 mm) grew as three strips 49-55 degrees apart
//! (`tests/cylinder_merge.rs`). Not to 90: on `office1.pcd` (tau 128 mm) two walls at a
//! corner became one quadric, BIC preferring it because the real walls are not planar
//! at that scale; the angle rule stays the guard there.
//! Measured before -> after (`examples/cylinder_survey`, `examples/evaluate`):
//! - Lying cylinders r = 20-200 mm, fine (0.5-1 mm) and coarse (2-4 mm) pixels, 0.5-1 mm
//!   noise: range images 1 region each before and after; unorganised clouds 33 -> 24
//!   regions on the ten cylinders; r = 120 mm fine 13 regions, not detected at T = 0.8 ->
//!   3 regions, detected, radius 120.00 mm. Loss: r = 200 mm fine, 7 regions and detected
//!   -> 9 regions, not detected (with BIC also below 45 degrees it was 6 and detected, but
//!   that broke `office1.pcd`'s STEP export, below).
//! - Kinect-like bottle r = 35 mm at 1.6 m: 3 planes -> 1 cylinder (r 34.05 mm); r = 50 mm
//!   at 2.2 m (tau 11.6 mm): 2 planes -> 1 quadric; at 1 m one cylinder before and after.
//!   As unorganised clouds the bottles stay in 3-5 pieces: the cloud's `tau` (measured on
//!   81-point patches, 1.2-5.8 mm) is half the range image's, which sees the depth
//!   quantisation, so no surface explains the quantised bottle within it.
//! - Folds of 90-175 degrees (faces 40 and 100 mm, both paths): every face a plane before
//!   and after, no quadric.
//! - Simulated table scenes (`cylinder_survey --tables`: `marr demo`'s six parts on a
//!   table, seeds 1-6 at 55 and 35 degrees, ABW-like): 88/96 correct before and after,
//!   with tau = 2 sigma and with the defaults.
//! - CAD and built-in parts (3 views at 120 px; 4 views at 200 px), tau = 2 sigma:
//!   ABW-like 82/86 -> 82/86 and 123/144 -> 125/144, Perceptron-like 50/90 -> 51/90 and
//!   65/149 -> 66/149; with the defaults (`EVAL_DEFAULT=1`) 82/86 -> 82/86, 125/144 ->
//!   126/144, 49/90 -> 51/90, 67/149 -> 68/149.
//! - 512 x 512 bench image to B-rep (`cylinder_survey --bench`, best of 5, defaults):
//!   0.992 s before, 0.953 s after (merge stage 0.108 -> 0.092 s; same load).
//!
//! The BIC test is applied only where two planes become one curved surface: a plane strip
//! beside a cylinder region is fitted slightly better by its own plane than by the union's
//! cylinder (0.33 vs 0.39 mm RMS on a 223-pixel flank strip of an r = 20 mm cylinder), so
//! BIC there left the r = 20-80 mm cylinders in 2-3 regions; those merges keep the
//! inlier rule alone, as before.
//! 5. **Boundary consistency** ([`boundary`]): `boundary_passes` passes over all pixels next
//!    to a region; a pixel compatible with one surface takes it, a pixel compatible with two
//!    (ambiguous) is labelled by the decision surface between their local tangent planes.
//! 6. Regions below `min_region_px` are dropped and the rest refitted.
//!
//! # Adjacency across dropouts
//! Condition 1 is 4-adjacency on the label image. A scanner loses returns at grazing
//! incidence (ABW-like: half of the pixels at 70 degrees), which leaves the measured pixels
//! of an oblique face below the 4-connected percolation density (0.59): no region could
//! grow over it. A dropout is missing data, not a boundary, so the 4-neighbour of a pixel
//! in each grid direction is the first *measured* pixel across a run of at most
//! `max_gap_px` unmeasured ones ([`crate::seeds::bridged_neighbours`]); every connectivity
//! of this module (expansion, largest piece, components, merging adjacency, boundary
//! passes) uses it. Conditions 2-5 still decide membership.
//!
//! # tau from the flat seeds
//! Seed 003 chooses `tau` so that about 95 % of the range points lie within it of their
//! true surface. The flat HK seeds are eroded interiors of planar patches, so their
//! plane-fit residuals sample the sensor noise of *this* image: with
//! `tau_from_seeds`, `tau = max(tau_m, 1.96 sigma)` where `sigma` is the median over flat
//! seeds of `1.4826 MAD` of the residuals (the median over seeds discounts a gently
//! curved patch classified flat). A fixed `tau` below the noise fragments every surface.
//! The flat seeds under-estimate strong noise (they are the pixels whose noise happens to
//! look flat: 1.09 mm for `tau` on a block scanned at 1 mm noise, which left 29 % of its
//! top face unlabelled), and a scan may have no flat seed at all (on 0.43 mm pixels a
//! stepped shaft had none, `tau` stayed 0.6 mm and its cylinders broke up: 4 of 7 regions
//! correct, 6 with the fix), so `1.96 sigma` of [`crate::seeds::estimate_range_noise`]
//! (second differences along the rays, unbiased for white noise; 0.50-0.51 mm on 0.5 mm
//! ABW-like scans) is a lower bound too. Measured with these defaults on the evaluation
//! images (`tests/evaluation_cad.rs`, `EVAL_DEFAULT=1`): ABW-like 77/86 (tau = 2 sigma
//! given: 78), 90/101 at 160 px (92). More measurements raise `tau` where the seeds
//! cannot see the noise: [`tau::patch_noise`] (planar 9 x 9 patches, `sigma = k t^2`, `tau` at the 90th
//! percentile range) and, for quantised depth (OpenNI / Kinect millimetre or disparity
//! steps, stereo), [`tau::depth_quantisation`] (1.5 far-range steps). At Kinect noise no
//! pixel is flat at the default HK thresholds; with only the seeds `tau` stayed 0.6 mm and
//! the PCL table scenes came out in pieces (`tests/kinect.rs`). On the simulated ABW-like
//! images (continuous noise, not quantised) correct detections are unchanged (78/86) and
//! the mean angle error moves from 0.51 to 0.56 degrees (46 pairs instead of 45).
//!
//! # Model selection and unclassified starts
//! Every refit chooses plane or quadric by [`crate::fit::fit_surface`] (the seed's
//! eigenvalue-ratio rule as a fast path, BIC otherwise), so a region that keeps failing as
//! a plane becomes a quadric as it grows. Components of unlabelled pixels without a
//! curvature class (rounds 2 and later) may span a crease; they start from the best of
//! several local tangent-plane hypotheses (RANSAC-like) instead of one straddling fit,
//! and the rounds repeat while they grow new regions.

pub mod boundary;
pub mod tau;

pub use tau::{estimate_tau, estimate_tau_cloud, KnownShape, TauEstimate};

use crate::fit::{fit_surface, FitParams, SurfaceModel};
use crate::partition::{Partition, Region};
use crate::preprocess::{pixel_normals_strided, preprocess, PreprocessParams};
use crate::seeds::{components_bridged, SeedParams, NO_NEIGHBOUR};
use crate::SegmentError;
use marr_geom::{RangeImage, SensorModel};
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Parameters of [`segment_range_image`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SegmentParams {
    /// Inlier distance `tau` (metres): about 95 % of the sensor's points lie within it of
    /// their true surface ([`estimate_tau`]). Seed 003: 0.6 mm on its laser striper (1 mm on
    /// ABW, 4 mm on Perceptron images).
    pub tau_m: f64,
    /// Largest angle between pixel normal and surface normal (radians). Seed 003: 80 degrees.
    pub theta_rad: f64,
    /// Expand / refit / contract cycles per region.
    pub max_iterations: usize,
    /// Regions smaller than this are dropped at the end (pixels).
    pub min_region_px: usize,
    /// Boundary-consistency passes after the first pass.
    pub boundary_passes: usize,
    /// Smallest fraction of a union of two adjacent regions that one surface must explain
    /// for them to merge (set above 1 to disable merging).
    pub merge_min_inlier_fraction: f64,
    /// Half-size of the pixel-normal window (2 = the seed's 5 x 5).
    pub normal_half_window: usize,
    /// Runs of up to this many unmeasured pixels along a row or column are bridged by the
    /// 4-adjacency of condition 1 (module docs, "Adjacency across dropouts"); 0 = the
    /// plain 4-adjacency of the pixel grid.
    #[serde(default = "default_max_gap_px")]
    pub max_gap_px: usize,
    /// Raise `tau_m` to the noise measured on the image (module docs, "tau from the flat
    /// seeds"): `tau = max(tau_m, 1.96 * median over flat seeds of 1.4826 MAD of their plane
    /// residuals, 1.96 sigma of the second-difference noise, the planar-patch estimate,
    /// 1.5 depth-quantisation steps)`. `tau_m` stays a
    /// lower bound, so a known sensor tau is never lowered.
    #[serde(default = "default_tau_from_seeds")]
    pub tau_from_seeds: bool,
    /// Two adjacent planes whose normals differ by less than this (radians) may merge into
    /// one curved surface when BIC prefers it (module docs, "Merging" and "Model selection
    /// over adjacent regions"); 0 = planes merge only into a plane. Default 60 degrees: a
    /// Kinect-like bottle grew as strips 49-55 degrees apart (45 left it in 3 planes); at
    /// 90 degrees the two walls of `office1.pcd` meeting at a corner (tau 128 mm there)
    /// became one quadric, since real Kinect walls are not planar at that scale and BIC
    /// took the quadric (on simulated folds of 90-175 degrees BIC kept every face a
    /// plane). Was 45 degrees without BIC, where 90 merged grazing side faces of
    /// `featuretype`.
    #[serde(default = "default_merge_strip_angle_rad")]
    pub merge_strip_angle_rad: f64,
    /// Pre-processing.
    pub preprocess: PreprocessParams,
    /// Seeds (includes `min_seed_px`).
    pub seeds: SeedParams,
    /// Surface fitting (its `inlier_distance_m` is replaced by `tau_m`).
    pub fit: FitParams,
}

fn default_max_gap_px() -> usize {
    3
}

fn default_tau_from_seeds() -> bool {
    true
}

fn default_merge_strip_angle_rad() -> f64 {
    60f64.to_radians()
}

/// Depth steps of `5 sigma` are noise, not discontinuities: `params` with the relative
/// depth-jump thresholds of pre-processing and seeding raised to at least `5 sigma / t`
/// (`sigma` from [`crate::seeds::estimate_range_noise`] on the raw image, `t` the median
/// range; the difference of two neighbours has `sqrt(2) sigma`, so `5 sigma` passes
/// 99.96 % of noise pairs). At ~1 m and 0.5 mm noise this is 0.0025 and changes nothing;
/// a block scanned at 0.15 m with 1 mm noise had a 0.75 mm seed gate (0.005 t), so noise
/// split its faces (29 % of the top face unlabelled; now 1 region, 94.8 % labelled).
/// On the Perceptron-like evaluation images (2 mm at ~1 m, so the seed gate rises from 5
/// to 10 mm) the counts are sensitive to the factor: 3 / 4 / 5 / 6 sigma gave 51 / 48 /
/// 54 / 48 of 90 regions at 120 px and 51 / 51 / 57 / 52 of 103 at 160 px (54 and 49
/// before); ABW-like counts did not change.
fn noise_aware_jumps(img: &RangeImage, params: &SegmentParams) -> SegmentParams {
    let mut p = *params;
    let Some(n) = crate::seeds::estimate_range_noise(img, params.preprocess.depth_jump_rel) else {
        return p;
    };
    let ortho = matches!(img.sensor, SensorModel::Orthographic { .. });
    let mut ts: Vec<f64> = img
        .points
        .iter()
        .zip(&img.valid)
        .filter(|(_, &v)| v)
        .map(|(q, _)| if ortho { q.z.abs() } else { q.coords.norm() })
        .filter(|t| t.is_finite() && *t > 0.0)
        .collect();
    if ts.is_empty() {
        return p;
    }
    let k = ts.len() / 2;
    let t_med = *ts.select_nth_unstable_by(k, f64::total_cmp).1;
    let floor = 5.0 * n.sigma_m / t_med;
    if floor.is_finite() {
        p.preprocess.depth_jump_rel = p.preprocess.depth_jump_rel.max(floor);
        p.seeds.depth_jump_rel = p.seeds.depth_jump_rel.max(floor);
    }
    p
}

/// The noise-derived `tau` (see [`SegmentParams::tau_from_seeds`]); `None` without a flat
/// seed of `min_px` pixels.
fn tau_from_flat_seeds(
    points: &[Point3<f64>],
    seeds: &crate::seeds::SeedMap,
    min_px: usize,
) -> Option<f64> {
    let mut sigmas: Vec<f64> = seeds
        .seeds
        .par_iter()
        .filter(|s| s.class == marr_features::hk::HkClass::Flat && s.pixels.len() >= min_px)
        .filter_map(|s| {
            let pts: Vec<Point3<f64>> = s.pixels.iter().map(|&i| points[i as usize]).collect();
            let m = crate::fit::fit_plane(&pts).ok()?;
            let r: Vec<f64> = pts.iter().map(|p| m.value(p).abs()).collect();
            let sigma = 1.4826 * marr_geom::median::median_upper(&mut r.to_vec());
            sigma.is_finite().then_some(sigma)
        })
        .collect();
    if sigmas.is_empty() {
        return None;
    }
    sigmas.sort_by(f64::total_cmp);
    Some(1.96 * sigmas[sigmas.len() / 2])
}

impl Default for SegmentParams {
    /// Seed 003's `tau = 0.6 mm`, `theta = 80 degrees`; 10 cycles; regions of 50 pixels.
    fn default() -> Self {
        Self {
            tau_m: 0.6e-3,
            theta_rad: 80f64.to_radians(),
            max_iterations: 10,
            min_region_px: 50,
            boundary_passes: 2,
            merge_min_inlier_fraction: 0.95,
            normal_half_window: 2,
            max_gap_px: default_max_gap_px(),
            tau_from_seeds: default_tau_from_seeds(),
            merge_strip_angle_rad: default_merge_strip_angle_rad(),
            preprocess: PreprocessParams::default(),
            seeds: SeedParams::default(),
            fit: FitParams::default(),
        }
    }
}

impl SegmentParams {
    /// Parameters for a sensor whose `tau` is known (from a calibration image,
    /// [`estimate_tau`], as seed 003 does): `tau_m` is used as given
    /// (`tau_from_seeds = false`); everything else default.
    pub fn with_tau(tau_m: f64) -> Self {
        Self {
            tau_m,
            tau_from_seeds: false,
            ..Default::default()
        }
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`SegmentError::InvalidParameter`] naming the field.
    pub fn validate(&self) -> Result<(), SegmentError> {
        let bad = |name, reason: String| Err(SegmentError::InvalidParameter { name, reason });
        if !(self.tau_m > 0.0 && self.tau_m.is_finite()) {
            return bad("tau_m", format!("must be positive, got {}", self.tau_m));
        }
        if !(self.theta_rad > 0.0 && self.theta_rad <= std::f64::consts::FRAC_PI_2) {
            return bad(
                "theta_rad",
                format!("must be in (0, pi/2], got {}", self.theta_rad),
            );
        }
        if self.normal_half_window == 0 {
            return bad("normal_half_window", "must be at least 1".into());
        }
        if !self.merge_min_inlier_fraction.is_finite() {
            return bad("merge_min_inlier_fraction", "must be finite".into());
        }
        self.preprocess.validate()?;
        self.seeds.validate()
    }
}

/// Wall-clock seconds per stage.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct StageTimings {
    /// Spike removal and diffusion.
    pub preprocess_s: f64,
    /// Pixel normals.
    pub normals_s: f64,
    /// Curvature, HK classes, seeds.
    pub seeds_s: f64,
    /// Expand / refit / contract over all seeds.
    pub grow_s: f64,
    /// Merging of adjacent regions.
    pub merge_s: f64,
    /// Boundary-consistency passes and the final refit.
    pub boundary_s: f64,
    /// Everything.
    pub total_s: f64,
}

/// What happened during segmentation.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct SegmentDiagnostics {
    /// Valid input pixels.
    pub valid_pixels: usize,
    /// Spikes removed.
    pub spikes_removed: usize,
    /// HK components before erosion / size filtering.
    pub hk_components: usize,
    /// Seeds kept.
    pub seeds: usize,
    /// Seeds actually grown (others were absorbed first).
    pub seeds_grown: usize,
    /// Expand / refit / contract cycles, summed over regions.
    pub iterations: usize,
    /// Merges performed.
    pub merges: usize,
    /// Ambiguous pixels decided by a decision surface.
    pub ambiguous_pixels: usize,
    /// Labelled pixels at the end.
    pub labelled_pixels: usize,
    /// The `tau` used (metres): `tau_m`, or the noise measured on the flat seeds if larger.
    #[serde(default)]
    pub tau_used_m: f64,
    /// `tau` from the image's planar patches at its far range (metres; 0 = not measured;
    /// [`tau::patch_noise`]).
    #[serde(default)]
    pub tau_patches_m: f64,
    /// Depth quantisation step at the far range (metres; 0 = not quantised;
    /// [`tau::depth_quantisation`]).
    #[serde(default)]
    pub depth_step_far_m: f64,
    /// The relative depth-jump threshold of pre-processing used (the parameter, or raised
    /// to `6 sigma / t` for noisy close-range scans).
    #[serde(default)]
    pub depth_jump_rel_used: f64,
    /// Side of the blocks the seeds were found on (1 = full resolution;
    /// [`crate::seeds::find_seeds_at_noise_scale`]).
    #[serde(default)]
    pub seed_block_px: usize,
    /// Range noise measured on the image (metres; [`crate::seeds::estimate_range_noise`]).
    #[serde(default)]
    pub range_noise_m: f64,
    /// Pixel footprint measured on the image (metres).
    #[serde(default)]
    pub pixel_spacing_m: f64,
    /// H / K thresholds used (`h_inner, h_outer` in 1/m, `k_inner, k_outer` in 1/m^2).
    #[serde(default)]
    pub hk_thresholds: [f64; 4],
}

/// Result of [`segment_range_image`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Segmentation {
    /// The labelled regions and their surfaces.
    pub partition: Partition,
    /// Stage timings.
    pub timings: StageTimings,
    /// Counts.
    pub diagnostics: SegmentDiagnostics,
}

/// Condition-1 adjacency of the growing stages: the bridged 4-neighbours of a range image's
/// grid ([`crate::seeds::bridged_neighbours`]) or the symmetric k-NN graph of an unorganised
/// cloud ([`crate::cloud`]). Both relations are symmetric.
#[derive(Clone, Copy)]
pub(crate) enum Adjacency<'a> {
    /// Four slots per pixel, [`NO_NEIGHBOUR`] where empty.
    Grid(&'a [[u32; 4]]),
    /// Compressed rows: the neighbours of point `i` are `targets[offsets[i]..offsets[i + 1]]`.
    Graph {
        offsets: &'a [u32],
        targets: &'a [u32],
    },
}

impl<'a> Adjacency<'a> {
    /// Number of nodes (pixels or points).
    pub fn len(self) -> usize {
        match self {
            Adjacency::Grid(n) => n.len(),
            Adjacency::Graph { offsets, .. } => offsets.len().saturating_sub(1),
        }
    }

    /// The raw neighbour slots of `i` (may hold [`NO_NEIGHBOUR`]).
    #[inline]
    pub fn slots(self, i: usize) -> &'a [u32] {
        match self {
            Adjacency::Grid(n) => &n[i],
            Adjacency::Graph { offsets, targets } => {
                &targets[offsets[i] as usize..offsets[i + 1] as usize]
            }
        }
    }
}

/// Shared per-image (or per-cloud) data of the growing stages.
pub(crate) struct Ctx<'a> {
    /// Grid columns (the point count for a cloud).
    pub w: usize,
    /// Grid rows (1 for a cloud).
    pub h: usize,
    pub points: &'a [Point3<f64>],
    pub valid: &'a [bool],
    pub normals: &'a [Vector3<f64>],
    /// Condition-1 adjacency.
    pub nbrs: Adjacency<'a>,
    pub tau: f64,
    pub cos_theta: f64,
    /// The sensor of a range image (`None` for an unorganised cloud: the boundary decision
    /// orients tangent planes by the point's normal instead).
    pub sensor: Option<&'a SensorModel>,
}

/// Distance and normal agreement (`|cos|`) of pixel `i` with a surface, if within `tau`
/// and `theta` (pixels without a normal pass the angle test with the worst agreement).
pub(crate) fn evaluate(ctx: &Ctx, i: usize, s: &SurfaceModel) -> Option<(f64, f64)> {
    let p = &ctx.points[i];
    let ds = s.sampson_distance(p);
    if !(ds <= 10.0 * ctx.tau) {
        return None;
    }
    let (d, n) = match s {
        SurfaceModel::Plane { normal, .. } => (ds, *normal),
        SurfaceModel::Quadric { .. } => {
            let cp = crate::fit::closest_point(s, p)?;
            (cp.distance, cp.normal)
        }
    };
    if d > ctx.tau {
        return None;
    }
    let np = ctx.normals[i];
    let cos = if np.x.is_finite() {
        np.dot(&n).abs()
    } else {
        ctx.cos_theta
    };
    (cos >= ctx.cos_theta).then_some((d, cos))
}

/// Whether `i` may move from `owner` (model `other`) to the surface `s` with
/// evaluation `(d, cos)`: conditions 3 and 5.
fn beats(ctx: &Ctx, i: usize, d: f64, cos: f64, other: Option<&SurfaceModel>) -> bool {
    match other {
        None => true,
        Some(o) => match evaluate(ctx, i, o) {
            None => true,
            Some((d_o, cos_o)) => d < d_o && cos >= cos_o,
        },
    }
}

/// The condition-1 neighbours of pixel (or point) `i`.
pub(crate) fn neighbours<'a>(nbrs: Adjacency<'a>, i: usize) -> impl Iterator<Item = usize> + 'a {
    nbrs.slots(i)
        .iter()
        .filter(|&&j| j != NO_NEIGHBOUR)
        .map(|&j| j as usize)
}

/// Largest 4-connected subset of `set` (given as a membership mask over `members`, which
/// must be false elsewhere); clears the mask. The mask doubles as the visited set (no hash
/// set: `HashSet` inserts were 10 % of the bench cycles).
fn largest_component(nbrs: Adjacency<'_>, members: &[usize], mask: &mut [bool]) -> Vec<usize> {
    let mut best: Vec<usize> = Vec::new();
    let mut comp: Vec<usize> = Vec::new();
    for &s in members {
        if !mask[s] {
            continue;
        }
        comp.clear();
        comp.push(s);
        mask[s] = false;
        let mut k = 0;
        while k < comp.len() {
            let i = comp[k];
            k += 1;
            for j in neighbours(nbrs, i) {
                if mask[j] {
                    mask[j] = false;
                    comp.push(j);
                }
            }
        }
        if comp.len() > best.len() {
            std::mem::swap(&mut best, &mut comp);
        }
    }
    best
}

fn fit_pixels(ctx: &Ctx, pix: &[usize], fp: &FitParams) -> Option<SurfaceModel> {
    let pts: Vec<Point3<f64>> = pix.iter().map(|&i| ctx.points[i]).collect();
    fit_surface(&pts, fp).ok().map(|f| f.model)
}

/// Expand / refit / contract of one region (module docs). Returns the final pixels, model
/// and the number of cycles.
fn grow_region(
    ctx: &Ctx,
    start: Vec<usize>,
    model: SurfaceModel,
    labels: &[u32],
    models: &[SurfaceModel],
    params: &SegmentParams,
    fp: &FitParams,
    mask: &mut [bool],
) -> (Vec<usize>, SurfaceModel, usize) {
    let other = |i: usize| -> Option<&SurfaceModel> {
        let l = labels[i];
        (l != 0).then(|| &models[l as usize - 1])
    };
    let mut pix = start;
    let mut model = model;
    let mut iters = 0;
    for _ in 0..params.max_iterations {
        iters += 1;
        // Expand.
        for &i in &pix {
            mask[i] = true;
        }
        let mut grown = pix.clone();
        let mut k = 0;
        while k < grown.len() {
            let i = grown[k];
            k += 1;
            for j in neighbours(ctx.nbrs, i) {
                if mask[j] || !ctx.valid[j] {
                    continue;
                }
                if let Some((d, cos)) = evaluate(ctx, j, &model) {
                    if beats(ctx, j, d, cos, other(j)) {
                        mask[j] = true;
                        grown.push(j);
                    }
                }
            }
        }
        for &i in &grown {
            mask[i] = false;
        }
        // Refit.
        let Some(new_model) = fit_pixels(ctx, &grown, fp) else {
            break;
        };
        // Contract.
        let mut kept = Vec::with_capacity(grown.len());
        for &i in &grown {
            if let Some((d, cos)) = evaluate(ctx, i, &new_model) {
                if beats(ctx, i, d, cos, other(i)) {
                    mask[i] = true;
                    kept.push(i);
                }
            }
        }
        let mut next = largest_component(ctx.nbrs, &kept, mask);
        next.sort_unstable();
        model = new_model;
        if next.len() < 3 {
            pix = next;
            break;
        }
        let stable = next == pix;
        pix = next;
        if stable {
            break;
        }
    }
    (pix, model, iters)
}

/// Passes over the unlabelled pixels whatever their HK class (after the two HK rounds); a
/// pass that grows nothing ends the loop.
const ANY_CLASS_ROUNDS: usize = 3;

/// Hypotheses tried by [`local_plane_hypothesis`].
const PLANE_HYPOTHESES: usize = 16;

/// Robust start for a component without curvature class (it may span several surfaces, so
/// one least-squares fit straddles a crease): the tangent planes (5 x 5 pixel normal through
/// the pixel's point) of up to [`PLANE_HYPOTHESES`] pixels spread over the component are
/// scored by how many component pixels they explain within `tau` and `theta` (a RANSAC with
/// local hypotheses); the best one's inliers are refitted ([`fit_surface`]).
fn local_plane_hypothesis(ctx: &Ctx, pix: &[usize], fp: &FitParams) -> Option<SurfaceModel> {
    let with_normal: Vec<usize> = pix
        .iter()
        .copied()
        .filter(|&i| ctx.normals[i].x.is_finite())
        .collect();
    if with_normal.is_empty() {
        return fit_pixels(ctx, pix, fp);
    }
    let step = (with_normal.len() / PLANE_HYPOTHESES).max(1);
    let best = with_normal
        .par_iter()
        .skip(step / 2)
        .step_by(step)
        .map(|&c| {
            let hyp = SurfaceModel::plane_through(&ctx.points[c], &ctx.normals[c]);
            let n = pix
                .iter()
                .filter(|&&i| evaluate(ctx, i, &hyp).is_some())
                .count();
            (n, std::cmp::Reverse(c), hyp)
        })
        .max_by(|a, b| a.0.cmp(&b.0).then(a.1.cmp(&b.1)))?;
    let inl: Vec<usize> = pix
        .iter()
        .copied()
        .filter(|&i| evaluate(ctx, i, &best.2).is_some())
        .collect();
    if inl.len() < 3 {
        return None;
    }
    fit_pixels(ctx, &inl, fp)
}

/// Pairs of adjacent labels (condition-1 adjacency) with their shared edge counts.
fn label_adjacency(nbrs: Adjacency<'_>, labels: &[u32]) -> Vec<((u32, u32), usize)> {
    let mut map = std::collections::BTreeMap::new();
    for (i, &a) in labels.iter().enumerate() {
        if a == 0 {
            continue;
        }
        for j in neighbours(nbrs, i) {
            let b = labels[j];
            if j > i && b != 0 && b != a {
                *map.entry((a.min(b), a.max(b))).or_insert(0usize) += 1;
            }
        }
    }
    map.into_iter().collect()
}

/// Pixels of each label (index = label - 1).
fn pixels_by_label(labels: &[u32], n: usize) -> Vec<Vec<usize>> {
    let mut out = vec![Vec::new(); n];
    for (i, &l) in labels.iter().enumerate() {
        if l != 0 && (l as usize) <= n {
            out[l as usize - 1].push(i);
        }
    }
    out
}

/// Fraction of `pix` explained by `s` within tau and theta.
fn inlier_fraction(ctx: &Ctx, pix: &[usize], s: &SurfaceModel) -> f64 {
    if pix.is_empty() {
        return 0.0;
    }
    let n = pix
        .par_iter()
        .filter(|&&i| evaluate(ctx, i, s).is_some())
        .count();
    n as f64 / pix.len() as f64
}

/// Greedy merging of adjacent regions (module docs); returns the number of merges.
fn merge_regions(
    ctx: &Ctx,
    labels: &mut [u32],
    models: &mut [SurfaceModel],
    alive: &mut [bool],
    params: &SegmentParams,
    fp: &FitParams,
) -> usize {
    let mut merges = 0;
    // Pairs that failed while neither region changed fail again: not retried.
    let mut failed: std::collections::BTreeSet<(u32, u32)> = Default::default();
    loop {
        let mut adj = label_adjacency(ctx.nbrs, labels);
        adj.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        let by = pixels_by_label(labels, models.len());
        let mut merged_any = false;
        let mut touched = vec![false; models.len()];
        for ((a, b), _) in adj {
            let (ia, ib) = (a as usize - 1, b as usize - 1);
            if touched[ia] || touched[ib] || !alive[ia] || !alive[ib] || failed.contains(&(a, b)) {
                continue;
            }
            let union: Vec<usize> = by[ia].iter().chain(&by[ib]).copied().collect();
            let both_planes = models[ia].is_plane() && models[ib].is_plane();
            let choice = if both_planes {
                crate::fit::ModelChoice::Plane
            } else {
                fp.choice
            };
            let f = params.merge_min_inlier_fraction;
            let explains = |m: &SurfaceModel| {
                inlier_fraction(ctx, &by[ia], m) >= f && inlier_fraction(ctx, &by[ib], m) >= f
            };
            // Fits and tests on an even subsample of each region (at most STRIP_SAMPLE
            // pixels) first: most attempted pairs meet at a crease and fail there cheaply.
            let (sa, sb) = (subsample(&by[ia]), subsample(&by[ib]));
            let pts: Vec<Point3<f64>> = sa.iter().chain(&sb).map(|&i| ctx.points[i]).collect();
            let sample_fit = |choice| {
                fit_surface(&pts, &FitParams { choice, ..*fp })
                    .ok()
                    .map(|r| r.model)
            };
            let sample_explains = |m: &SurfaceModel, slack: f64| {
                inlier_fraction(ctx, &sa, m) >= f - slack
                    && inlier_fraction(ctx, &sb, m) >= f - slack
            };
            let small = sa.len() == by[ia].len() && sb.len() == by[ib].len();
            // Regions larger than the sample merge on the sample's evidence (the merged
            // region is refitted on all its pixels by the next clean-up).
            let mut model = if small {
                fit_pixels(ctx, &union, &FitParams { choice, ..*fp }).filter(|m| explains(m))
            } else {
                sample_fit(choice).filter(|m| sample_explains(m, 0.0))
            };
            // A quadric over the union must also beat the two regions' own surfaces by BIC
            // (module docs, "Merging"); a plane over two planes has fewer parameters.
            let preferred = |m: &SurfaceModel| {
                m.is_plane()
                    || !both_planes
                    || union_preferred(ctx, (&sa, &models[ia]), (&sb, &models[ib]), m)
            };
            model = model.filter(|m| preferred(m));
            // Strips of one curved surface (module docs, "Merging"): the general quadric of
            // the subsample, else a cylinder about the axis of two planar strips, else the
            // curved region's own kind refitted over the union; each must explain both
            // regions within tau and beat them by BIC. Refitted on all pixels by the next
            // clean-up.
            let strips = both_planes
                && planes_within(&models[ia], &models[ib], params.merge_strip_angle_rad);
            if model.is_none() && strips {
                // Cheapest tests first: BIC on Sampson distances rejects most creases
                // before the exact distances of the inlier test are computed.
                let accept = |m: &SurfaceModel| {
                    !m.is_plane()
                        && preferred(m)
                        && !crate::fit::is_plane_pair(m, &pts)
                        && sample_explains(m, 0.0)
                };
                let taubin = sample_fit(crate::fit::ModelChoice::Quadric);
                // Below 45 degrees the Taubin quadric keeps the inlier rule alone, as before
                // this model selection: with BIC there, `office1.pcd` (tau 128 mm) kept two
                // strips the old rule merged, and one STEP face of that segmentation was
                // invalid in OpenCASCADE (`marr` pipeline test); the new candidates and
                // the 45-60 degree pairs must pass BIC.
                if planes_within(&models[ia], &models[ib], LEGACY_STRIP_ANGLE_RAD) {
                    model = taubin.filter(|m| {
                        !m.is_plane()
                            && !crate::fit::is_plane_pair(m, &pts)
                            && sample_explains(m, 0.0)
                    });
                }
                if model.is_none() {
                    model = first_union_surface(taubin, &models[ia], &models[ib], &pts, &accept);
                }
            }
            if let Some(m) = model {
                for &i in &by[ib] {
                    labels[i] = a;
                }
                models[ia] = m;
                alive[ib] = false;
                touched[ia] = true;
                touched[ib] = true;
                merges += 1;
                merged_any = true;
                failed.retain(|&(x, y)| x != a && y != a);
            } else {
                failed.insert((a, b));
            }
        }
        if !merged_any {
            return merges;
        }
    }
}

/// Largest subsample of a region in the merge tests.
const STRIP_SAMPLE: usize = 1500;

/// The strip angle of the merge rule before the union BIC (45 degrees, radians): below it
/// a Taubin quadric over two planes is accepted on the inlier rule alone (module docs,
/// "Model selection over adjacent regions").
const LEGACY_STRIP_ANGLE_RAD: f64 = std::f64::consts::FRAC_PI_4;

/// Parameters of a surface in the BIC of [`union_preferred`]: 3 for a plane, 9 for a
/// quadric (10 coefficients up to scale; a specialised cylinder, cone or sphere has fewer,
/// so 9 is the conservative count, against merging).
fn bic_parameters(m: &SurfaceModel) -> f64 {
    if m.is_plane() {
        3.0
    } else {
        9.0
    }
}

/// Model selection between one surface `union` over two adjacent regions and the regions'
/// own surfaces (module docs, "Merging"): the Bayesian information criterion
/// `BIC = n ln(RSS / n) + k ln n` over the same `n` points (Gaussian residuals of unknown
/// variance, as [`crate::fit::bic_prefers_quadric`] within a seed), `k` summed over the two
/// separate surfaces. Residuals are Sampson distances clipped at `tau` (the truncated
/// quadratic cost of MSAC), so the few pixels beyond `tau` of either hypothesis (mixed
/// pixels, a neighbour's border) do not decide; `RSS / n` is floored at `(tau / 1000)^2`
/// so that noise-free data compares finite numbers. A true crease is explained exactly by
/// the two planes and only approximately by any smooth quadric, so the planes win; planar
/// strips of a curved surface leave the sag in the plane residuals, so the quadric wins.
fn union_preferred(
    ctx: &Ctx,
    (pa, ma): (&[usize], &SurfaceModel),
    (pb, mb): (&[usize], &SurfaceModel),
    union: &SurfaceModel,
) -> bool {
    let n = pa.len() + pb.len();
    if n < 20 {
        return false;
    }
    let cost = |pix: &[usize], m: &SurfaceModel| -> f64 {
        pix.iter()
            .map(|&i| m.sampson_distance(&ctx.points[i]).min(ctx.tau).powi(2))
            .sum()
    };
    let n_f = n as f64;
    let floor = (1e-3 * ctx.tau).powi(2);
    let bic = |rss: f64, k: f64| n_f * (rss / n_f).max(floor).ln() + k * n_f.ln();
    let separate = bic(
        cost(pa, ma) + cost(pb, mb),
        bic_parameters(ma) + bic_parameters(mb),
    );
    let one = bic(cost(pa, union) + cost(pb, union), bic_parameters(union));
    one < separate
}

/// Points of the Levenberg-Marquardt refits of [`first_union_surface`] (a stride
/// subsample of the union's sample): the candidates only have to explain the union within
/// `tau`; the merged region is specialised on all its pixels later.
const UNION_REFIT_POINTS: usize = 1000;

/// The first of the candidate surfaces over the union of two adjacent regions with
/// surfaces `ma` and `mb` that `accept` takes (module docs, "Merging"), on the union's
/// sample `pts`, tried in this order: the general (Taubin) quadric of the sample; for two
/// planes, the circular cylinder about their common direction `ma x mb`
/// ([`cylinder_about`]), then the same refined by the Levenberg-Marquardt fit of
/// [`crate::specialize`]. Two planar strips of a cylinder
/// are explained within the noise by a plane *pair* as well as by the cylinder, and
/// Taubin's fit returns the pair (measured: 20 of 22 strip pairs of a shuffled r = 120 mm
/// cylinder cloud), which is why the cylinder is proposed directly.
fn first_union_surface(
    taubin: Option<SurfaceModel>,
    ma: &SurfaceModel,
    mb: &SurfaceModel,
    pts: &[Point3<f64>],
    accept: &dyn Fn(&SurfaceModel) -> bool,
) -> Option<SurfaceModel> {
    if let Some(t) = taubin.filter(|m| accept(m)) {
        return Some(t);
    }
    let sp = crate::specialize::SpecialiseParams {
        max_fit_points: UNION_REFIT_POINTS,
        ..Default::default()
    };
    let refine = |m: &SurfaceModel| {
        crate::specialize::specialise_surface(m, pts, &sp)
            .ok()
            .and_then(|s| specialised_model(&s.surface))
            .filter(|m| accept(m))
    };
    match (ma, mb) {
        (SurfaceModel::Plane { normal: na, .. }, SurfaceModel::Plane { normal: nb, .. }) => {
            let c = cylinder_about(&na.cross(nb), pts)?;
            if accept(&c) {
                Some(c)
            } else {
                refine(&c)
            }
        }
        _ => None,
    }
}

/// The quadric of a specialised cylinder, cone or sphere (`None` for the other kinds).
fn specialised_model(s: &crate::specialize::Specialised) -> Option<SurfaceModel> {
    use crate::specialize::Specialised;
    let m = match s {
        Specialised::Cylinder {
            axis_point,
            axis,
            radius,
        } => SurfaceModel::cylinder(axis_point, axis, *radius),
        Specialised::Cone {
            apex,
            axis,
            half_angle,
        } => SurfaceModel::cone(apex, axis, *half_angle),
        Specialised::Sphere { center, radius } => SurfaceModel::sphere(center, *radius),
        _ => return None,
    };
    let SurfaceModel::Quadric { coeffs } = &m else {
        return None;
    };
    coeffs.iter().all(|c| c.is_finite()).then_some(m)
}

/// The circular cylinder along `axis` that best fits `pts` in the cross-section: the
/// algebraic (Kasa) circle `x^2 + y^2 + D x + E y + F = 0` of the points projected on the
/// plane normal to the axis. `None` for an axis shorter than `sin 1 degree` (parallel
/// planes have no common direction) or a singular system.
fn cylinder_about(axis: &Vector3<f64>, pts: &[Point3<f64>]) -> Option<SurfaceModel> {
    if axis.norm() < 1f64.to_radians().sin() || pts.len() < 5 {
        return None;
    }
    let u = axis.normalize();
    let helper = if u.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = u.cross(&helper).normalize();
    let e2 = u.cross(&e1);
    let c0 = pts.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / pts.len() as f64;
    let mut ata = nalgebra::Matrix3::<f64>::zeros();
    let mut atb = Vector3::<f64>::zeros();
    for p in pts {
        let d = p.coords - c0;
        let (x, y) = (d.dot(&e1), d.dot(&e2));
        let row = Vector3::new(x, y, 1.0);
        ata += row * row.transpose();
        atb += row * -(x * x + y * y);
    }
    let sol = ata.cholesky()?.solve(&atb);
    let (cx, cy) = (-0.5 * sol.x, -0.5 * sol.y);
    let r2 = cx * cx + cy * cy - sol.z;
    if !(r2 > 0.0 && r2.is_finite()) {
        return None;
    }
    let centre = Point3::from(c0 + e1 * cx + e2 * cy);
    Some(SurfaceModel::cylinder(&centre, &u, r2.sqrt()))
}

/// Every k-th pixel of `pix` so that at most [`STRIP_SAMPLE`] remain.
fn subsample(pix: &[usize]) -> Vec<usize> {
    let step = pix.len().div_ceil(STRIP_SAMPLE).max(1);
    pix.iter().step_by(step).copied().collect()
}

/// Whether two planes' normals are within `angle` (either orientation).
fn planes_within(a: &SurfaceModel, b: &SurfaceModel, angle: f64) -> bool {
    match (a, b) {
        (SurfaceModel::Plane { normal: na, .. }, SurfaceModel::Plane { normal: nb, .. }) => {
            na.dot(nb).abs() >= angle.cos()
        }
        _ => false,
    }
}

/// Keeps the largest 4-connected piece of every label and drops labels below
/// `min_px` pixels; refits the surviving models.
fn clean_labels(
    ctx: &Ctx,
    labels: &mut [u32],
    models: &mut [SurfaceModel],
    alive: &mut [bool],
    min_px: usize,
    fp: &FitParams,
) {
    let (comp, n) = components_bridged(
        ctx.nbrs,
        |i| (labels[i] != 0).then_some(labels[i]),
        |_, _| true,
    );
    let mut size = vec![0usize; n];
    for &c in &comp {
        if c != u32::MAX {
            size[c as usize] += 1;
        }
    }
    let mut best = vec![(0usize, u32::MAX); models.len()];
    for (i, &c) in comp.iter().enumerate() {
        if c == u32::MAX {
            continue;
        }
        let l = labels[i] as usize - 1;
        if size[c as usize] > best[l].0 || (size[c as usize] == best[l].0 && c < best[l].1) {
            best[l] = (size[c as usize], c);
        }
    }
    for (i, &c) in comp.iter().enumerate() {
        if c == u32::MAX {
            continue;
        }
        let l = labels[i] as usize - 1;
        if best[l].1 != c || best[l].0 < min_px {
            labels[i] = 0;
        }
    }
    let by = pixels_by_label(labels, models.len());
    let refits: Vec<Option<SurfaceModel>> = by
        .par_iter()
        .map(|pix| {
            if pix.is_empty() {
                None
            } else {
                fit_pixels(ctx, pix, fp)
            }
        })
        .collect();
    for (l, m) in refits.into_iter().enumerate() {
        match m {
            Some(m) => models[l] = m,
            None => {
                alive[l] = false;
                for &i in &by[l] {
                    labels[i] = 0;
                }
            }
        }
        if by[l].is_empty() {
            alive[l] = false;
        }
    }
}

/// Segments a range image into planes and quadrics (seed 003; module docs).
///
/// An image without valid pixels, or too small for any seed, yields an empty partition
/// (not an error).
///
/// # Errors
/// [`SegmentError::InvalidParameter`] for invalid parameters, [`SegmentError::Geom`] for an
/// image whose buffers do not match its size, [`SegmentError::Feature`] from curvature.
pub fn segment_range_image(
    img: &RangeImage,
    params: &SegmentParams,
) -> Result<Segmentation, SegmentError> {
    params.validate()?;
    let t0 = Instant::now();
    let mut timings = StageTimings::default();
    let mut diag = SegmentDiagnostics::default();
    let (w, h) = (img.width, img.height);
    crate::preprocess::check_image(img)?;
    let owned = noise_aware_jumps(img, params);
    let params = &owned;
    diag.depth_jump_rel_used = params.preprocess.depth_jump_rel;
    let pre = preprocess(img, &params.preprocess)?;
    diag.valid_pixels = img.valid.iter().filter(|&&v| v).count();
    diag.spikes_removed = pre.spikes_removed;
    timings.preprocess_s = t0.elapsed().as_secs_f64();
    let empty = |timings: StageTimings, diag: SegmentDiagnostics| Segmentation {
        partition: Partition {
            width: w,
            height: h,
            labels: vec![0; w * h],
            regions: Vec::new(),
        },
        timings,
        diagnostics: diag,
    };
    if pre.cleaned.valid.iter().all(|&v| !v) {
        timings.total_s = t0.elapsed().as_secs_f64();
        return Ok(empty(timings, diag));
    }
    let t = Instant::now();
    let nbrs = crate::seeds::bridged_neighbours(&pre.cleaned.valid, w, h, params.max_gap_px);
    let noise = crate::seeds::estimate_range_noise(&pre.cleaned, params.preprocess.depth_jump_rel);
    let scale = crate::seeds::coarse_factor(&params.seeds, noise, w, h);
    let normals = pixel_normals_strided(
        &pre.cleaned,
        params.normal_half_window,
        scale,
        params.preprocess.depth_jump_rel,
    );
    timings.normals_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    if let Some(n) = noise {
        diag.range_noise_m = n.sigma_m;
        diag.pixel_spacing_m = n.spacing_m;
    }
    diag.hk_thresholds = crate::seeds::noise_scaled_thresholds(&params.seeds, noise);
    let (seeds, seed_factor) =
        crate::seeds::find_seeds_at_noise_scale(&pre.smoothed, &params.seeds, noise)?;
    diag.seed_block_px = seed_factor;
    diag.hk_components = seeds.components;
    diag.seeds = seeds.seeds.len();
    timings.seeds_s = t.elapsed().as_secs_f64();

    let tau = if params.tau_from_seeds {
        let seeds_tau = tau_from_flat_seeds(&pre.cleaned.points, &seeds, params.seeds.min_seed_px);
        let patch = tau::patch_noise(&pre.cleaned, params.preprocess.depth_jump_rel);
        diag.tau_patches_m = patch.map_or(0.0, |p| p.tau_far_m);
        let quant = tau::depth_quantisation(&pre.cleaned, params.preprocess.depth_jump_rel);
        diag.depth_step_far_m = quant.map_or(0.0, |q| q.step_far_m);
        let measured = [
            match (seeds_tau, noise) {
                (Some(a), Some(n)) => Some(a.max(1.96 * n.sigma_m)),
                (a, n) => a.or(n.map(|n| 1.96 * n.sigma_m)),
            },
            patch.map(|p| p.tau_far_m),
            quant.map(|q| tau::QUANTISED_TAU_STEPS * q.step_far_m),
        ]
        .into_iter()
        .flatten()
        .reduce(f64::max);
        measured.map_or(params.tau_m, |t| t.max(params.tau_m))
    } else {
        params.tau_m
    };
    diag.tau_used_m = tau;
    let ctx = Ctx {
        w,
        h,
        points: &pre.cleaned.points,
        valid: &pre.cleaned.valid,
        normals: &normals,
        nbrs: Adjacency::Grid(&nbrs),
        tau,
        cos_theta: params.theta_rad.cos(),
        sensor: Some(&img.sensor),
    };
    // Round 0: the HK seeds; round 1: components of the same HK classes among the pixels
    // still unlabelled (seeds absorbed by a neighbour's surface, or split by a step).
    let seed_list: Vec<(marr_features::hk::HkClass, Vec<usize>)> = seeds
        .seeds
        .iter()
        .map(|s| (s.class, s.pixels.iter().map(|&i| i as usize).collect()))
        .collect();
    let components = |classes: Option<&[marr_features::hk::HkClass]>, labels: &[u32]| {
        let all_flat;
        let classes = match classes {
            Some(c) => c,
            None => {
                all_flat = vec![marr_features::hk::HkClass::Flat; w * h];
                &all_flat
            }
        };
        crate::seeds::hk_components_bridged(
            &pre.smoothed,
            &nbrs,
            classes,
            params.seeds.depth_jump_rel,
            |i| labels[i] == 0,
        )
    };
    let (labels, regions) = grow_and_finish(
        &ctx,
        seed_list,
        &seeds.hk.classes,
        &components,
        params,
        &mut diag,
        &mut timings,
    );
    timings.total_s = t0.elapsed().as_secs_f64();
    Ok(Segmentation {
        partition: Partition {
            width: w,
            height: h,
            labels,
            regions,
        },
        timings,
        diagnostics: diag,
    })
}

/// Components of unlabelled nodes for the later rounds: `classes` given (round 1) joins
/// equal known HK classes, `None` (rounds 2 and later) joins any; `labels` says which nodes
/// are taken. Returns the component id per node (`u32::MAX` = none) and the count.
pub(crate) type RoundComponents<'a> =
    dyn Fn(Option<&[marr_features::hk::HkClass]>, &[u32]) -> (Vec<u32>, usize) + 'a;

/// The engine shared by range images and clouds (module docs, steps 3-6): grows every seed
/// (round 0 the given seeds, round 1 the HK components of `classes` still unlabelled,
/// then components of any class from local plane hypotheses), cleans, merges, runs the
/// boundary-consistency passes and builds the renumbered regions. Fills the grow, merge and
/// boundary timings and the growth diagnostics.
pub(crate) fn grow_and_finish(
    ctx: &Ctx,
    seed_list: Vec<(marr_features::hk::HkClass, Vec<usize>)>,
    classes: &[marr_features::hk::HkClass],
    components: &RoundComponents,
    params: &SegmentParams,
    diag: &mut SegmentDiagnostics,
    timings: &mut StageTimings,
) -> (Vec<u32>, Vec<Region>) {
    let n_nodes = ctx.points.len();
    let nbrs = ctx.nbrs;
    let tau = ctx.tau;
    let fp = FitParams {
        inlier_distance_m: tau,
        ..params.fit
    };
    let t = Instant::now();
    let mut labels = vec![0u32; n_nodes];
    let mut models: Vec<SurfaceModel> = Vec::new();
    let mut alive: Vec<bool> = Vec::new();
    let mut mask = vec![false; n_nodes];
    let mut grown_this_round = usize::MAX;
    let mut seed_list = seed_list;
    // Round 2: connected unlabelled pixels whatever their class (curvature undefined, e.g.
    // around holes in the data), started from the inliers of a robust fit.
    for round in 0..2 + ANY_CLASS_ROUNDS {
        if round >= 1 {
            let (comp, n) = components((round == 1).then_some(classes), &labels);
            let mut pix = vec![Vec::new(); n];
            for (i, &c) in comp.iter().enumerate() {
                if c != u32::MAX {
                    pix[c as usize].push(i);
                }
            }
            pix.retain(|p| p.len() >= params.seeds.min_seed_px);
            pix.sort_by(|a, b| b.len().cmp(&a.len()).then(a[0].cmp(&b[0])));
            seed_list = pix
                .into_iter()
                .map(|p| {
                    let c = if round == 1 {
                        classes[p[0]]
                    } else {
                        marr_features::hk::HkClass::Flat
                    };
                    (c, p)
                })
                .collect();
        }
        // The first any-class round always runs; later ones only while the previous grew.
        if round >= 3 && grown_this_round == 0 {
            break;
        }
        grown_this_round = 0;
        for (seed_class, seed) in &seed_list {
            let free: Vec<usize> = seed
                .iter()
                .copied()
                .filter(|&i| labels[i] == 0 && ctx.valid[i])
                .collect();
            if 2 * free.len() < seed.len() || free.len() < params.seeds.min_seed_px {
                continue;
            }
            // Rounds 0 and 1: fit the seed; later rounds (no curvature class, possibly
            // several surfaces in one component): the best local-plane hypothesis.
            // A seed of a curved HK class is evidence of curvature: its region uses the
            // residual rule (`plane_rms_factor = 0`), since the noise-consistency test
            // cannot see a sag below the noise on a narrow strip of a cylinder.
            let curved = round < 2
                && !matches!(
                    seed_class,
                    marr_features::hk::HkClass::Flat | marr_features::hk::HkClass::Unknown
                );
            let fp = if curved {
                FitParams {
                    plane_rms_factor: 0.0,
                    ..fp
                }
            } else {
                fp
            };
            let model = if round < 2 {
                fit_pixels(ctx, &free, &fp)
            } else {
                local_plane_hypothesis(ctx, &free, &fp)
            };
            let Some(model) = model else {
                continue;
            };
            // Start from the seed's inliers (largest connected piece).
            let inl: Vec<usize> = free
                .iter()
                .copied()
                .filter(|&i| evaluate(ctx, i, &model).is_some())
                .collect();
            for &i in &inl {
                mask[i] = true;
            }
            let mut start = largest_component(nbrs, &inl, &mut mask);
            start.sort_unstable();
            if start.len() < params.seeds.min_seed_px {
                continue;
            }
            grown_this_round += 1;
            let (pix, model, iters) =
                grow_region(ctx, start, model, &labels, &models, params, &fp, &mut mask);
            diag.iterations += iters;
            if pix.len() < params.seeds.min_seed_px {
                continue;
            }
            diag.seeds_grown += 1;
            models.push(model);
            alive.push(true);
            let l = models.len() as u32;
            for i in pix {
                labels[i] = l;
            }
        }
    }
    timings.grow_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    clean_labels(
        ctx,
        &mut labels,
        &mut models,
        &mut alive,
        params.seeds.min_seed_px,
        &fp,
    );
    if params.merge_min_inlier_fraction <= 1.0 {
        diag.merges = merge_regions(ctx, &mut labels, &mut models, &mut alive, params, &fp);
    }
    timings.merge_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    for _ in 0..params.boundary_passes {
        diag.ambiguous_pixels += boundary::consistency_pass(ctx, &mut labels, &models, &alive);
        clean_labels(
            ctx,
            &mut labels,
            &mut models,
            &mut alive,
            params.seeds.min_seed_px,
            &fp,
        );
    }
    clean_labels(
        ctx,
        &mut labels,
        &mut models,
        &mut alive,
        params.min_region_px,
        &fp,
    );
    // Renumber 1..=n and build regions.
    let mut remap = vec![0u32; models.len()];
    let mut kept = Vec::new();
    let by = pixels_by_label(&labels, models.len());
    for (l, pix) in by.iter().enumerate() {
        if alive[l] && !pix.is_empty() {
            kept.push(l);
            remap[l] = kept.len() as u32;
        }
    }
    for l in labels.iter_mut() {
        if *l != 0 {
            *l = remap[*l as usize - 1];
        }
    }
    let regions: Vec<Region> = kept
        .par_iter()
        .map(|&l| {
            let pix = &by[l];
            let s = models[l];
            let d: Vec<f64> = pix.iter().map(|&i| s.distance(&ctx.points[i])).collect();
            let rms = (d.iter().map(|v| v * v).sum::<f64>() / d.len() as f64).sqrt();
            let c = pix
                .iter()
                .fold(Vector3::zeros(), |a, &i| a + ctx.points[i].coords)
                / pix.len() as f64;
            Region {
                label: remap[l],
                surface: s,
                pixels: pix.iter().map(|&i| i as u32).collect(),
                rms_residual_m: rms,
                max_residual_m: d.iter().copied().fold(0.0, f64::max),
                centroid: [c.x, c.y, c.z],
            }
        })
        .collect();
    timings.boundary_s = t.elapsed().as_secs_f64();
    diag.labelled_pixels = labels.iter().filter(|&&l| l != 0).count();
    (labels, regions)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::{fit_plane, fit_quadric_taubin};
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    /// Two regions of noisy points (`0.3 mm` along z, seed 9) and the context of
    /// [`union_preferred`] over them (`tau` = 0.6 mm, 2 sigma).
    fn regions(
        f: impl Fn(f64) -> (f64, f64),
        xs_a: (f64, f64),
        xs_b: (f64, f64),
    ) -> (Vec<Point3<f64>>, Vec<usize>, Vec<usize>) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let noise = Normal::new(0.0, 0.3e-3).unwrap();
        let mut pts = Vec::new();
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for (range, set) in [(xs_a, &mut a), (xs_b, &mut b)] {
            for i in 0..40 {
                for j in 0..40 {
                    let t = range.0 + (range.1 - range.0) * i as f64 / 39.0;
                    let (x, z) = f(t);
                    set.push(pts.len());
                    pts.push(Point3::new(x, j as f64 * 2e-3, z + noise.sample(&mut rng)));
                }
            }
        }
        (pts, a, b)
    }

    fn check(pts: &[Point3<f64>], a: &[usize], b: &[usize]) -> (bool, Option<bool>, f64) {
        let normals = vec![Vector3::z(); pts.len()];
        let valid = vec![true; pts.len()];
        let ctx = Ctx {
            w: pts.len(),
            h: 1,
            points: pts,
            valid: &valid,
            normals: &normals,
            nbrs: Adjacency::Grid(&[]),
            tau: 0.6e-3,
            cos_theta: 0.0,
            sensor: None,
        };
        let sel = |s: &[usize]| s.iter().map(|&i| pts[i]).collect::<Vec<_>>();
        let (ma, mb) = (fit_plane(&sel(a)).unwrap(), fit_plane(&sel(b)).unwrap());
        let (SurfaceModel::Plane { normal: na, .. }, SurfaceModel::Plane { normal: nb, .. }) =
            (ma, mb)
        else {
            unreachable!()
        };
        let cyl = cylinder_about(&na.cross(&nb), pts).unwrap();
        let taubin = fit_quadric_taubin(pts)
            .ok()
            .map(|q| union_preferred(&ctx, (a, &ma), (b, &mb), &q));
        let radius = match crate::specialize::specialise_surface(
            &cyl,
            pts,
            &crate::specialize::SpecialiseParams::default(),
        )
        .map(|s| s.surface)
        {
            Ok(crate::specialize::Specialised::Cylinder { radius, .. }) => radius,
            _ => f64::NAN,
        };
        (
            union_preferred(&ctx, (a, &ma), (b, &mb), &cyl),
            taubin,
            radius,
        )
    }

    /// A 170-degree crease (two 40 mm planes, the second tilted 10 degrees): every smooth
    /// candidate over the union loses to the two planes by BIC.
    #[test]
    fn bic_keeps_a_shallow_crease_as_two_planes() {
        let s = 10f64.to_radians();
        let (pts, a, b) = regions(
            |t| {
                if t < 0.0 {
                    (t, 0.0)
                } else {
                    (t * s.cos(), t * s.sin())
                }
            },
            (-0.04, -0.001),
            (0.001, 0.04),
        );
        let (cyl, taubin, _) = check(&pts, &a, &b);
        assert!(!cyl, "the cylinder about the crease beat its two planes");
        assert_ne!(taubin, Some(true), "the Taubin quadric beat the two planes");
    }

    /// Two 15-degree strips of a cylinder of radius 100 mm: the cylinder about their common
    /// direction beats the two planes by BIC, and its refit has the true radius (within
    /// 2 %: 0.3 mm noise over a 30-degree arc).
    #[test]
    fn bic_prefers_the_cylinder_over_its_planar_strips() {
        let r = 0.1;
        let (pts, a, b) = regions(
            |t| (r * t.sin(), r * (1.0 - t.cos())),
            (-15f64.to_radians(), 0.0),
            (0.2f64.to_radians(), 15f64.to_radians()),
        );
        let (cyl, _, radius) = check(&pts, &a, &b);
        assert!(cyl, "the two strips' planes beat the cylinder");
        assert!(
            (radius - r).abs() < 0.02 * r,
            "refitted radius {:.2} mm vs 100 mm (tolerance 2 %)",
            radius * 1e3
        );
    }
}
