//! Segmentation of unorganised point clouds (issue 14 item 7): the variable-order region
//! growing of [`crate::grow`] (seed 003) over a k-NN graph of the points instead of the
//! pixel grid.
//!
//! **In:** points (metres, any frame) and optionally a viewpoint. **Out:**
//! [`CloudSegmentation`]: a label per input point, the regions with their fitted plane or
//! quadric, each specialised to a plane, cylinder, cone or sphere where it is one
//! ([`crate::specialize`]), the `tau` used and where it came from.
//!
//! # What changes from the range-image path
//! Only the inputs of the engine; the engine is the same code ([`crate::grow`]'s
//! `grow_and_finish`: the five growing conditions, expand / refit / contract, plane or
//! quadric by [`crate::fit::fit_surface`], rounds of unclassified starts, merging with
//! the strip rule, boundary consistency, clean-up):
//! - **Condition 1 (adjacency)**: the symmetric k-NN graph ([`knn_graph`]; `j` is adjacent
//!   to `i` when either is among the other's `graph_k` nearest neighbours) instead of the
//!   bridged 4-neighbours. The boundary decision reads the regions' sides from the graph
//!   neighbours instead of the 5 x 5 window, and orients the two tangent planes by the
//!   point's normal instead of toward the sensor (the side test only needs the two signs
//!   consistent).
//! - **Point normals (condition 4)**: PCA over the `normal_k` nearest neighbours
//!   ([`marr_features::normals::estimate_normals`]) instead of the 5 x 5 plane fit.
//! - **Seeds**: H and K of the cloud quadric ([`marr_features::curvature::curvature_cloud`]
//!   over `curvature_k` neighbours), classified per point by the inner / outer thresholds
//!   of [`crate::seeds::SeedParams`] (no hysteresis: a point between the thresholds is
//!   Unknown), components of equal class over the graph, eroded by `erosion_px` graph
//!   steps. There is no pre-processing: no spike removal (a spike is not defined without a
//!   ray) and no diffusion. At 0.5 mm noise on 1 mm spacing most points fall between the
//!   default thresholds (8 / 15 per metre): the bench view has 5 HK seeds, and the rounds of
//!   unclassified starts grow the rest (measured: 5/5 surfaces correct at T = 0.8). The
//!   thresholds are left at the range-image defaults; scaling them with the measured noise
//!   was not measured for clouds.
//! - **tau** ([`CloudTau`]): from the cloud's own noise, [`measure_cloud_noise`].
//!
//! # Point order
//! The cloud is processed in Morton order
//! ([`marr_features::normals::morton_sorted_indices`]) and the labels mapped back: the
//! k-NN queries then run on neighbouring points one after another (on the shuffled
//! 262,144-point bench view the graph, normals and curvature took 18 s in input order and
//! 5.4 s in Morton order, test profile on a loaded machine; one shared grid k-NN query
//! per point for the graph and the curvature then brought it to 2.8 s),
//! and the result does not depend on the order of the input points (the seed order and
//! every tie are decided in the Morton order).
//!
//! # tau from the noise of the cloud
//! Seed 003 takes `tau` as the 95th-percentile residual of the sensor. Without a grid the
//! range-image estimators (second differences along rays, 9 x 9 patches) do not apply;
//! their cloud analogue is [`measure_cloud_noise`]: up to [`NOISE_PATCHES`] patches of the
//! [`NOISE_PATCH_POINTS`] nearest neighbours (81, as a 9 x 9 patch) of evenly strided
//! centres, a total-least-squares plane per patch and its residual
//! `s_p = sqrt(RSS / (n - 3))` (unbiased for white noise on a plane); `sigma` is the 30th
//! percentile of `s_p` (planar patches are the lower part of the distribution, as in
//! [`crate::grow::tau::patch_noise`]) and `tau = 1.96 sigma`. The paper's 0.6 mm
//! (`SegmentParams::tau_m`) is used only when fewer than 20 patches can be measured
//! ([`TauSource::Default`]); a given `tau` (`tau_from_seeds = false`) is used as given.
//! A noise-free cloud measures `sigma` near 0: `tau` is kept at least
//! [`MIN_TAU_SPACINGS`] of the sampling spacing so that the fits' rounding and the
//! closest-point solver's tolerance do not reject exact points.
//! Deviation: the noise is taken as constant over the cloud (no `k t^2` growth with the
//! range as in `patch_noise`), since an unorganised cloud need not be in a sensor frame.

use crate::fit::SurfaceModel;
use crate::grow::{
    grow_and_finish, Adjacency, Ctx, SegmentDiagnostics, SegmentParams, StageTimings,
};
use crate::partition::Partition;
use crate::specialize::{specialise_surface, Specialisation, SpecialiseParams};
use crate::SegmentError;
use marr_features::curvature::cloud::{
    curvature_cloud, curvature_cloud_from_rows, CloudCurvatureParams, CloudNeighborhood,
};
use marr_features::hk::HkClass;
use marr_features::normals::{estimate_normals, Neighborhood, NormalParams, Orientation};
use marr_geom::neighbors::KdIndex;
use marr_geom::PointCloud;
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Points per patch of [`measure_cloud_noise`] (as a 9 x 9 pixel patch).
pub const NOISE_PATCH_POINTS: usize = 81;

/// Most patches [`measure_cloud_noise`] fits (evenly strided centres).
pub const NOISE_PATCHES: usize = 2000;

/// Smallest `tau` in sampling spacings (module docs): a guard for noise-free clouds.
pub const MIN_TAU_SPACINGS: f64 = 0.01;

/// Parameters of [`segment_cloud`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CloudSegmentParams {
    /// The engine's parameters, as for range images. Sizes in pixels (`min_region_px`,
    /// `seeds.min_seed_px`) count points; the grid-only fields (`max_gap_px`,
    /// `normal_half_window`, `preprocess`, `seeds.dilation_iterations`, `seeds.curvature`,
    /// `seeds.coarse_curvature_scale`, `seeds.depth_jump_rel`) are not used.
    /// `tau_from_seeds = true` (default) measures `tau` ([`measure_cloud_noise`]);
    /// `false` uses `tau_m` as given.
    pub segment: SegmentParams,
    /// Neighbours per point in the adjacency graph of condition 1. Default 10: the grid's
    /// 4-adjacency has 4 neighbours per pixel, but a k-NN graph of a surface needs about 6
    /// to be connected like a triangulation, and a few more to bridge sampling gaps.
    pub graph_k: usize,
    /// Neighbours of the PCA point normals. Default 20, as PCL's and Open3D's examples and
    /// `marr normals`.
    pub normal_k: usize,
    /// Neighbours of the seed curvature quadric. Default 30: the cloud quadric has 6
    /// coefficients; 30 points spread like a 5 x 5 window plus its border (the grid path's
    /// seed curvature).
    pub curvature_k: usize,
    /// Quadric specialisation of the regions (cylinders, cones, spheres).
    pub specialise: SpecialiseParams,
}

impl Default for CloudSegmentParams {
    fn default() -> Self {
        Self {
            segment: SegmentParams::default(),
            graph_k: 10,
            normal_k: 20,
            curvature_k: 30,
            specialise: SpecialiseParams::default(),
        }
    }
}

impl CloudSegmentParams {
    /// Checks every field.
    ///
    /// # Errors
    /// [`SegmentError::InvalidParameter`] naming the field.
    pub fn validate(&self) -> Result<(), SegmentError> {
        self.segment.validate()?;
        self.specialise.validate()?;
        let bad = |name, reason: String| Err(SegmentError::InvalidParameter { name, reason });
        if self.graph_k < 3 {
            return bad("graph_k", format!("need at least 3, got {}", self.graph_k));
        }
        if self.normal_k < 3 {
            return bad(
                "normal_k",
                format!("need at least 3, got {}", self.normal_k),
            );
        }
        if self.curvature_k < 6 {
            return bad(
                "curvature_k",
                format!("a quadric needs at least 6, got {}", self.curvature_k),
            );
        }
        Ok(())
    }
}

/// Where the `tau` of a cloud segmentation came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TauSource {
    /// Given by the caller (`tau_from_seeds = false`).
    Given,
    /// `1.96 sigma` of the cloud's measured noise ([`measure_cloud_noise`]).
    Measured,
    /// The measured noise was below the spacing guard ([`MIN_TAU_SPACINGS`]).
    SpacingFloor,
    /// Nothing could be measured: the default `tau_m` (seed 003's 0.6 mm).
    Default,
}

/// The `tau` of a cloud segmentation and how it was chosen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CloudTau {
    /// The inlier distance used (metres).
    pub tau_m: f64,
    /// Where it came from.
    pub source: TauSource,
    /// The measured noise, if any.
    pub noise: Option<CloudNoise>,
}

/// Noise measured on a cloud ([`measure_cloud_noise`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CloudNoise {
    /// Robust noise sigma (metres): the 30th percentile of the patch residuals.
    pub sigma_m: f64,
    /// Median distance of a point to its nearest neighbour (metres).
    pub spacing_m: f64,
    /// Patches fitted.
    pub patches: usize,
}

/// Measures the noise of a cloud from planar patches (module docs, "tau from the noise of
/// the cloud"). `None` with fewer than 20 patches (a cloud below [`NOISE_PATCH_POINTS`]
/// points has none).
pub fn measure_cloud_noise(points: &[Point3<f64>], index: &KdIndex) -> Option<CloudNoise> {
    let n = points.len();
    if n < NOISE_PATCH_POINTS {
        return None;
    }
    let stride = (n / NOISE_PATCHES).max(1);
    let s: Vec<(f64, f64)> = (0..n)
        .into_par_iter()
        .step_by(stride)
        .filter_map(|c| {
            let nb = index.knn(&points[c], NOISE_PATCH_POINTS);
            let spacing = nb.get(1).map(|x| x.dist_sq.sqrt())?;
            let pts: Vec<Point3<f64>> = nb.iter().map(|x| points[x.index]).collect();
            let m = crate::fit::fit_plane(&pts).ok()?;
            let rss: f64 = pts.iter().map(|p| m.value(p).powi(2)).sum();
            let sp = (rss / (pts.len() as f64 - 3.0)).sqrt();
            sp.is_finite().then_some((sp, spacing))
        })
        .collect();
    if s.len() < 20 {
        return None;
    }
    let sig: Vec<f64> = s.iter().map(|v| v.0).collect();
    let sp: Vec<f64> = s.iter().map(|v| v.1).filter(|v| *v > 0.0).collect();
    Some(CloudNoise {
        sigma_m: crate::fit::quantile(&sig, 0.3),
        spacing_m: if sp.is_empty() {
            0.0
        } else {
            marr_geom::median::median_upper(&mut sp.to_vec())
        },
        patches: s.len(),
    })
}

/// The symmetric k-NN graph of `points` in compressed rows (`offsets` has `n + 1` entries;
/// the neighbours of `i` are `targets[offsets[i]..offsets[i + 1]]`, ascending, `i`
/// excluded): `j` is a neighbour of `i` when either is among the other's `k` nearest.
///
/// # Errors
/// [`SegmentError::Feature`] when no point is finite.
pub fn knn_graph(points: &[Point3<f64>], k: usize) -> Result<(Vec<u32>, Vec<u32>), SegmentError> {
    let rows = marr_features::normals::knn_graph(points, k)?;
    Ok(symmetric_graph(points, &rows, k, k))
}

/// The symmetric graph of the `graph_k` nearest of each point's `k` slots in `rows`
/// (flat, `u32::MAX` = empty; any order within a row), in compressed rows.
fn symmetric_graph(
    points: &[Point3<f64>],
    rows: &[u32],
    k: usize,
    graph_k: usize,
) -> (Vec<u32>, Vec<u32>) {
    let n = points.len();
    let rows: Vec<Vec<u32>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let mut r: Vec<(f64, u32)> = rows[i * k..(i + 1) * k]
                .iter()
                .filter(|&&j| j != u32::MAX)
                .map(|&j| ((points[j as usize] - points[i]).norm_squared(), j))
                .collect();
            r.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            r.into_iter().take(graph_k).map(|x| x.1).collect()
        })
        .collect();
    let mut degree = vec![0u32; n];
    for (i, r) in rows.iter().enumerate() {
        degree[i] += r.len() as u32;
        for &j in r {
            degree[j as usize] += 1;
        }
    }
    let mut offsets = vec![0u32; n + 1];
    for i in 0..n {
        offsets[i + 1] = offsets[i] + degree[i];
    }
    let mut fill = offsets.clone();
    let mut targets = vec![0u32; offsets[n] as usize];
    for (i, r) in rows.iter().enumerate() {
        for &j in r {
            targets[fill[i] as usize] = j;
            fill[i] += 1;
            targets[fill[j as usize] as usize] = i as u32;
            fill[j as usize] += 1;
        }
    }
    // Sort and de-duplicate each row (mutual neighbours appear twice), then compact.
    let mut new_offsets = vec![0u32; n + 1];
    let mut out = Vec::with_capacity(targets.len());
    for i in 0..n {
        let row = &mut targets[offsets[i] as usize..offsets[i + 1] as usize];
        row.sort_unstable();
        let start = out.len();
        for &j in row.iter() {
            if out.len() == start || *out.last().unwrap_or(&u32::MAX) != j {
                out.push(j);
            }
        }
        new_offsets[i + 1] = out.len() as u32;
    }
    (new_offsets, out)
}

/// Counts of the cloud front end.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct CloudDiagnostics {
    /// Input points.
    pub points: usize,
    /// Edges of the symmetric k-NN graph (each counted once).
    pub graph_edges: usize,
    /// Points with a curvature (finite H and K).
    pub curvature_points: usize,
    /// Building the graph, normals and curvature (seconds).
    pub graph_s: f64,
    /// Specialisation of the regions (seconds).
    pub specialise_s: f64,
}

/// Result of [`segment_cloud`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CloudSegmentation {
    /// Labels and regions. A cloud is a one-row "image": `width` = the number of points,
    /// `height` = 1, `labels[i]` is the label of input point `i` (0 = no surface), a
    /// region's `pixels` are point indices. Surfaces are in the cloud's frame (metres).
    pub partition: Partition,
    /// The specialised surface of every region, in the order of `partition.regions`.
    pub surfaces: Vec<Specialisation>,
    /// The `tau` used and where it came from.
    pub tau: CloudTau,
    /// The engine's counts (`tau_used_m` included).
    pub diagnostics: SegmentDiagnostics,
    /// The cloud front end's counts.
    pub cloud: CloudDiagnostics,
    /// Stage timings (`preprocess_s` is 0; `normals_s` covers graph, normals and curvature).
    pub timings: StageTimings,
}

/// Smallest cloud [`segment_cloud`] accepts: a region needs a seed of `min_seed_px` points,
/// and a quadric 10.
pub fn min_cloud_points(params: &CloudSegmentParams) -> usize {
    params
        .segment
        .seeds
        .min_seed_px
        .max(crate::fit::QUADRIC_COEFFS)
}

/// Segments an unorganised cloud into planes and quadrics, specialised to cylinders, cones
/// and spheres (module docs). The cloud's viewpoint (or else the frame origin) orients the
/// normals and the curvature signs of the seeds; the regions do not depend on it.
///
/// # Errors
/// [`SegmentError::EmptyCloud`] for a cloud without points,
/// [`SegmentError::NonFinitePoint`] when a coordinate is NaN or infinite (the first such
/// point is named), [`SegmentError::NotEnoughPoints`] below [`min_cloud_points`],
/// [`SegmentError::InvalidParameter`] for invalid parameters, [`SegmentError::Feature`] from
/// the normal and curvature estimators.
///
/// # Example
/// ```
/// use marr_geom::{Point3, PointCloud};
/// use marr_segment::cloud::{segment_cloud, CloudSegmentParams};
/// // Two perpendicular planes of 40 x 40 points, 1 mm apart.
/// let mut pts = Vec::new();
/// for i in 0..40 {
///     for j in 0..40 {
///         pts.push(Point3::new(i as f64 * 1e-3, j as f64 * 1e-3, 0.5));
///         pts.push(Point3::new(0.0415, j as f64 * 1e-3, 0.5 - 1e-3 - i as f64 * 1e-3));
///     }
/// }
/// let seg = segment_cloud(&PointCloud::from_points(pts), &CloudSegmentParams::default()).unwrap();
/// assert_eq!(seg.partition.regions.len(), 2);
/// assert!(seg.surfaces.iter().all(|s| s.surface.kind() == "plane"));
/// ```
pub fn segment_cloud(
    cloud: &PointCloud,
    params: &CloudSegmentParams,
) -> Result<CloudSegmentation, SegmentError> {
    params.validate()?;
    let t0 = Instant::now();
    let n = cloud.points.len();
    if n == 0 {
        return Err(SegmentError::EmptyCloud);
    }
    if let Some(i) = cloud
        .points
        .iter()
        .position(|p| !p.coords.iter().all(|c| c.is_finite()))
    {
        return Err(SegmentError::NonFinitePoint {
            index: i,
            count: cloud
                .points
                .iter()
                .filter(|p| !p.coords.iter().all(|c| c.is_finite()))
                .count(),
        });
    }
    let need = min_cloud_points(params);
    if n < need {
        return Err(SegmentError::NotEnoughPoints {
            model: "cloud segmentation",
            need,
            got: n,
        });
    }
    // Everything runs in Morton order (module docs, "Point order"); results are mapped
    // back to the input order at the end.
    let order = marr_features::normals::morton_sorted_indices(&cloud.points);
    let sorted_points: Vec<Point3<f64>> = order.iter().map(|&i| cloud.points[i as usize]).collect();
    let points = &sorted_points;
    let mut timings = StageTimings::default();
    let mut diag = SegmentDiagnostics {
        valid_pixels: n,
        ..Default::default()
    };
    let mut cdiag = CloudDiagnostics {
        points: n,
        ..Default::default()
    };
    let sp = &params.segment;

    // Graph, normals, curvature.
    let t = Instant::now();
    let index = KdIndex::build(points)?;
    // One k-NN query per point serves the curvature (the `curvature_k - 1` nearest plus
    // the point) and the adjacency graph (the `graph_k` nearest of them).
    let kq = (params.curvature_k - 1).max(params.graph_k);
    let rows = marr_features::normals::knn_graph(points, kq)?;
    let (offsets, targets) = symmetric_graph(points, &rows, kq, params.graph_k);
    cdiag.graph_edges = targets.len() / 2;
    let viewpoint = cloud
        .viewpoint
        .map(|v| Point3::from(v.translation.vector))
        .unwrap_or_else(Point3::origin);
    let normals = estimate_normals(
        &PointCloud::from_points(sorted_points.clone()),
        &NormalParams {
            neighborhood: Neighborhood::Knn(params.normal_k),
            orientation: Orientation::Viewpoint(viewpoint),
            ..Default::default()
        },
    )?
    .normals;
    let curv = if kq == params.curvature_k - 1 {
        curvature_cloud_from_rows(points, Some(&normals), &rows, kq, &viewpoint)?
    } else {
        let mut curv_cloud = PointCloud::from_points(sorted_points.clone());
        curv_cloud.viewpoint = cloud.viewpoint;
        curvature_cloud(
            &curv_cloud,
            Some(&normals),
            &CloudCurvatureParams {
                neighborhood: CloudNeighborhood::Knn(params.curvature_k),
            },
        )?
    };
    drop(rows);
    timings.normals_s = t.elapsed().as_secs_f64();

    // tau.
    let noise = measure_cloud_noise(points, &index);
    if let Some(nz) = noise {
        diag.range_noise_m = nz.sigma_m;
        diag.pixel_spacing_m = nz.spacing_m;
    }
    let tau = choose_tau(sp, noise);
    diag.tau_used_m = tau.tau_m;

    // Seeds.
    let t = Instant::now();
    let adjacency = Adjacency::Graph {
        offsets: &offsets,
        targets: &targets,
    };
    let classes: Vec<HkClass> = (0..n)
        .map(|i| classify_point(curv.mean[i], curv.gaussian[i], &sp.seeds))
        .collect();
    cdiag.curvature_points = (0..n)
        .filter(|&i| curv.mean[i].is_finite() && curv.gaussian[i].is_finite())
        .count();
    diag.hk_thresholds = [
        sp.seeds.h_inner,
        sp.seeds.h_outer,
        sp.seeds.k_inner,
        sp.seeds.k_outer,
    ];
    let (seed_list, components) = graph_seeds(adjacency, &classes, &sp.seeds);
    diag.hk_components = components;
    diag.seeds = seed_list.len();
    diag.seed_block_px = 1;
    timings.seeds_s = t.elapsed().as_secs_f64();

    let valid = vec![true; n];
    let ctx = Ctx {
        w: n,
        h: 1,
        points,
        valid: &valid,
        normals: &normals,
        nbrs: adjacency,
        tau: tau.tau_m,
        cos_theta: sp.theta_rad.cos(),
        sensor: None,
    };
    let round_components = |cls: Option<&[HkClass]>, labels: &[u32]| {
        crate::seeds::components_bridged(
            adjacency,
            |i| {
                if labels[i] != 0 {
                    return None;
                }
                match cls {
                    Some(c) => (c[i] != HkClass::Unknown).then_some(c[i]),
                    None => Some(HkClass::Flat),
                }
            },
            |_, _| true,
        )
    };
    let (sorted_labels, mut regions) = grow_and_finish(
        &ctx,
        seed_list,
        &classes,
        &round_components,
        sp,
        &mut diag,
        &mut timings,
    );

    // Specialisation.
    let t = Instant::now();
    let surfaces: Vec<Specialisation> = regions
        .par_iter()
        .map(|r| {
            let pts: Vec<Point3<f64>> = r.pixels.iter().map(|&i| points[i as usize]).collect();
            specialise_surface(&r.surface, &pts, &params.specialise)
                .unwrap_or_else(|_| unspecialised(&r.surface, &pts))
        })
        .collect();
    cdiag.specialise_s = t.elapsed().as_secs_f64();
    let mut labels = vec![0u32; n];
    for (si, &l) in sorted_labels.iter().enumerate() {
        labels[order[si] as usize] = l;
    }
    for r in &mut regions {
        for p in &mut r.pixels {
            *p = order[*p as usize];
        }
        r.pixels.sort_unstable();
    }
    cdiag.graph_s = timings.normals_s;
    timings.total_s = t0.elapsed().as_secs_f64();
    Ok(CloudSegmentation {
        partition: Partition {
            width: n,
            height: 1,
            labels,
            regions,
        },
        surfaces,
        tau,
        diagnostics: diag,
        cloud: cdiag,
        timings,
    })
}

/// The `tau` of a cloud (module docs).
fn choose_tau(sp: &SegmentParams, noise: Option<CloudNoise>) -> CloudTau {
    if !sp.tau_from_seeds {
        return CloudTau {
            tau_m: sp.tau_m,
            source: TauSource::Given,
            noise,
        };
    }
    match noise {
        None => CloudTau {
            tau_m: sp.tau_m,
            source: TauSource::Default,
            noise,
        },
        Some(nz) => {
            let measured = 1.96 * nz.sigma_m;
            let floor = MIN_TAU_SPACINGS * nz.spacing_m;
            if measured >= floor && measured > 0.0 {
                CloudTau {
                    tau_m: measured,
                    source: TauSource::Measured,
                    noise,
                }
            } else if floor > 0.0 {
                CloudTau {
                    tau_m: floor,
                    source: TauSource::SpacingFloor,
                    noise,
                }
            } else {
                CloudTau {
                    tau_m: sp.tau_m,
                    source: TauSource::Default,
                    noise,
                }
            }
        }
    }
}

/// HK class of one point by the inner / outer thresholds (module docs): a sign is 0 at or
/// below inner, +-1 at or above outer, unresolved between (Unknown).
fn classify_point(h: f64, k: f64, p: &crate::seeds::SeedParams) -> HkClass {
    let sign = |v: f64, inner: f64, outer: f64| -> Option<i8> {
        if !v.is_finite() {
            None
        } else if v.abs() <= inner {
            Some(0)
        } else if v.abs() >= outer {
            Some(if v > 0.0 { 1 } else { -1 })
        } else {
            None
        }
    };
    match (sign(h, p.h_inner, p.h_outer), sign(k, p.k_inner, p.k_outer)) {
        (Some(hs), Some(ks)) => HkClass::from_signs(hs, ks),
        _ => HkClass::Unknown,
    }
}

/// Seeds over the graph: components of equal known class, eroded by `erosion_px` graph
/// steps (a point with a neighbour outside its component is a border point), kept with at
/// least `min_seed_px` points, largest first (ties by smallest index). Returns the seeds
/// and the component count before erosion.
fn graph_seeds(
    adj: Adjacency<'_>,
    classes: &[HkClass],
    p: &crate::seeds::SeedParams,
) -> (Vec<(HkClass, Vec<usize>)>, usize) {
    let (comp, nc) = crate::seeds::components_bridged(
        adj,
        |i| (classes[i] != HkClass::Unknown).then_some(classes[i]),
        |_, _| true,
    );
    let mut inside: Vec<bool> = comp.iter().map(|&c| c != u32::MAX).collect();
    for _ in 0..p.erosion_px {
        let next: Vec<bool> = (0..inside.len())
            .into_par_iter()
            .map(|i| {
                inside[i]
                    && crate::grow::neighbours(adj, i).all(|j| inside[j] && comp[j] == comp[i])
            })
            .collect();
        inside = next;
    }
    let mut pix: Vec<Vec<usize>> = vec![Vec::new(); nc];
    for (i, &c) in comp.iter().enumerate() {
        if inside[i] {
            pix[c as usize].push(i);
        }
    }
    let mut seeds: Vec<(HkClass, Vec<usize>)> = pix
        .into_iter()
        .filter(|v| v.len() >= p.min_seed_px)
        .map(|v| (classes[v[0]], v))
        .collect();
    seeds.sort_by(|a, b| b.1.len().cmp(&a.1.len()).then(a.1[0].cmp(&b.1[0])));
    (seeds, nc)
}

/// The region's own surface when specialisation fails (too few points for the refit).
fn unspecialised(s: &SurfaceModel, pts: &[Point3<f64>]) -> Specialisation {
    let d: Vec<f64> = pts.iter().map(|p| s.distance(p)).collect();
    let rms = (d.iter().map(|v| v * v).sum::<f64>() / d.len().max(1) as f64).sqrt();
    let surface = match *s {
        SurfaceModel::Plane { normal, d } => crate::specialize::Specialised::Plane {
            normal: nalgebra::Unit::new_normalize(normal),
            d,
        },
        SurfaceModel::Quadric { coeffs } => crate::specialize::Specialised::Quadric { coeffs },
    };
    Specialisation {
        surface,
        class: crate::specialize::QuadricClass::Other,
        accepted: false,
        rms_m: rms,
        max_m: d.iter().copied().fold(0.0, f64::max),
        general_rms_m: rms,
        iterations: 0,
        n_points: pts.len(),
    }
}

/// Normals of a cloud's regions' planes for the Hoover angle error: the plane normal of
/// each planar region, turned toward `viewpoint`.
pub fn plane_normals_toward(
    seg: &CloudSegmentation,
    viewpoint: &Point3<f64>,
) -> std::collections::BTreeMap<u32, Vector3<f64>> {
    seg.partition
        .regions
        .iter()
        .filter_map(|r| match r.surface {
            SurfaceModel::Plane { normal, .. } => {
                let c = Point3::from(r.centroid);
                Some((
                    r.label,
                    if normal.dot(&(viewpoint - c)) < 0.0 {
                        -normal
                    } else {
                        normal
                    },
                ))
            }
            SurfaceModel::Quadric { .. } => None,
        })
        .collect()
}
