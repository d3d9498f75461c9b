//! Global alignment with no initial guess: FPFH correspondences, RANSAC with geometric
//! consistency checks, then ICP.
//!
//! The pipeline of [`register_global`] (Rusu et al. 2009 §V; Open3D's
//! `registration_ransac_based_on_feature_matching`, whose defaults it mirrors):
//!
//! 1. both clouds are voxel-downsampled to [`GlobalParams::voxel_size_m`], normals are
//!    estimated ([`GlobalParams::normals`]; the sign follows the input normals when the cloud
//!    has them, else [`GlobalParams::normal_orientation`]) and FPFH descriptors computed
//!    ([`GlobalParams::fpfh`]; [`marr_features::descriptors`]);
//! 2. each source descriptor is matched to its nearest target descriptor in the 33-D feature
//!    space (exact `f64` nearest neighbour: an `f32` matrix product nominates candidates
//!    within a proven rounding bound, re-scored in `f64`; `global/matching.rs`), optionally
//!    kept only when the match is mutual ([`CorrespondenceRule`]);
//! 3. RANSAC ([`ransac_on_correspondences`]): samples of [`RansacParams::sample_size`]
//!    correspondences are rejected unless every pair of edges agrees in length to
//!    [`RansacParams::edge_length_ratio`] (Open3D's `CorrespondenceCheckerBasedOnEdgeLength`,
//!    0.9) and, after the closed-form fit of the sample, every sample point lands within the
//!    correspondence distance (`CorrespondenceCheckerBasedOnDistance`); surviving hypotheses
//!    are scored by the number of correspondences within
//!    [`GlobalParams::max_correspondence_distance_m`]. The iteration count adapts to the
//!    best inlier ratio `w`: stop after `log(1 - confidence) / log(1 - w^n)` hypotheses
//!    (capped by [`RansacParams::max_iterations`]). The best hypothesis is re-fitted to all
//!    its inlier correspondences (local optimisation, Chum et al. 2003) until the inlier set
//!    stops growing;
//! 4. optionally, ICP from that start ([`GlobalParams::refine`], [`crate::icp`]) on the
//!    full-resolution clouds.
//!
//! **Determinism.** Hypothesis `i` draws its sample from its own ChaCha8 stream `(seed, i)`;
//! hypotheses run in parallel in fixed blocks of [`BLOCK`], and the best one is chosen by
//! (inliers, then squared error, then index), so the result does not depend on the thread
//! count. Scoring on the correspondences, not on every point of the cloud, makes each
//! hypothesis a few microseconds; the full-cloud fitness (Open3D's) is measured once, at the
//! end. Written by hand: no maintained Rust crate does feature-based RANSAC registration.

use crate::icp::{register_icp, IcpParams, IcpResult, IcpTarget};
use crate::RegisterError;
use marr_features::descriptors::{compute_fpfh, FpfhParams, FPFH_BINS};
use marr_features::normals::{estimate_normals, Neighborhood, NormalParams, Orientation};
use marr_geom::filters::{voxel_downsample, VoxelParams};
use marr_geom::neighbors::KdIndex;
use marr_geom::PointCloud;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

mod matching;

/// Hypotheses evaluated per parallel block (the unit of the adaptive stopping test).
pub const BLOCK: usize = 512;

/// How feature correspondences are formed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum CorrespondenceRule {
    /// Each source point and its nearest target descriptor (Open3D's `mutual_filter=False`).
    Nearest,
    /// Only pairs that are each other's nearest descriptor (`mutual_filter=True`): fewer,
    /// cleaner correspondences.
    Mutual,
}

/// RANSAC parameters (Open3D's `RANSACConvergenceCriteria` and checkers).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RansacParams {
    /// Hypotheses at most (default 100,000, Open3D's default), counting rejected samples.
    pub max_iterations: usize,
    /// Probability of drawing at least one all-inlier sample before stopping (default
    /// 0.999, Open3D's).
    pub confidence: f64,
    /// Correspondences per sample: 3 or 4 (default 3, Open3D's `ransac_n`).
    pub sample_size: usize,
    /// Edge-length similarity: every pair of sample edges must satisfy
    /// `min(a, b) >= ratio * max(a, b)` (default 0.9, Open3D's tutorial value).
    pub edge_length_ratio: f64,
}

impl Default for RansacParams {
    fn default() -> Self {
        Self {
            max_iterations: 100_000,
            confidence: 0.999,
            sample_size: 3,
            edge_length_ratio: 0.9,
        }
    }
}

impl RansacParams {
    /// Checks the parameters.
    ///
    /// # Errors
    /// [`RegisterError::InvalidParameter`] naming the field.
    pub fn validate(&self) -> Result<(), RegisterError> {
        let bad =
            |name: &'static str, reason: String| RegisterError::InvalidParameter { name, reason };
        if self.max_iterations == 0 {
            return Err(bad("max_iterations", "must be at least 1".into()));
        }
        if !(self.confidence > 0.0 && self.confidence < 1.0) {
            return Err(bad(
                "confidence",
                format!("{} is outside (0, 1)", self.confidence),
            ));
        }
        if !(3..=4).contains(&self.sample_size) {
            return Err(bad(
                "sample_size",
                format!("{} is not 3 or 4", self.sample_size),
            ));
        }
        if !(self.edge_length_ratio >= 0.0 && self.edge_length_ratio < 1.0) {
            return Err(bad(
                "edge_length_ratio",
                format!("{} is outside [0, 1)", self.edge_length_ratio),
            ));
        }
        Ok(())
    }
}

/// Parameters of [`register_global`].
#[derive(Debug, Clone, PartialEq)]
pub struct GlobalParams {
    /// Voxel size of the downsampled clouds (metres; default 0.005, Open3D's tutorial value
    /// for objects of tens of centimetres; 2-3 mm for the Stanford bunny).
    pub voxel_size_m: f64,
    /// Normal neighbourhood (default `KnnRadius { k: 30, radius: 2 * voxel }`, Open3D's
    /// tutorial; [`GlobalParams::for_voxel`] scales it).
    pub normals: Neighborhood,
    /// Sign of the normals when the input cloud carries none (default
    /// [`Orientation::Auto`]: toward the cloud's viewpoint, else propagated).
    pub normal_orientation: Orientation,
    /// FPFH parameters (default radius 5 voxels, at most 100 neighbours).
    pub fpfh: FpfhParams,
    /// Correspondence rule (default [`CorrespondenceRule::Mutual`]).
    pub correspondence: CorrespondenceRule,
    /// Inlier distance for RANSAC scoring and the final fitness (metres; default 1.5 voxels,
    /// Open3D's tutorial).
    pub max_correspondence_distance_m: f64,
    /// RANSAC parameters.
    pub ransac: RansacParams,
    /// ICP refinement on the full clouds from the RANSAC pose; `None` skips it (default:
    /// point-to-plane, gate 1.5 voxels).
    pub refine: Option<IcpParams>,
    /// Seed of the sampling.
    pub seed: u64,
}

impl GlobalParams {
    /// Open3D's tutorial set-up scaled to `voxel_size_m`: normals over `2 v` (30 nearest),
    /// FPFH over `5 v` (100 nearest), inlier distance `1.5 v`, ICP refinement gated at
    /// `1.5 v`.
    pub fn for_voxel(voxel_size_m: f64) -> Self {
        Self {
            voxel_size_m,
            normals: Neighborhood::KnnRadius {
                k: 30,
                radius: 2.0 * voxel_size_m,
            },
            normal_orientation: Orientation::Auto,
            fpfh: FpfhParams {
                neighborhood: Neighborhood::KnnRadius {
                    k: 100,
                    radius: 5.0 * voxel_size_m,
                },
                ..Default::default()
            },
            correspondence: CorrespondenceRule::Mutual,
            max_correspondence_distance_m: 1.5 * voxel_size_m,
            ransac: RansacParams::default(),
            refine: Some(IcpParams {
                max_correspondence_distance_m: 1.5 * voxel_size_m,
                ..Default::default()
            }),
            seed: 0,
        }
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`RegisterError::InvalidParameter`] naming the field.
    pub fn validate(&self) -> Result<(), RegisterError> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !pos(self.voxel_size_m) {
            return Err(RegisterError::InvalidParameter {
                name: "voxel_size_m",
                reason: format!("{} m is not a positive finite length", self.voxel_size_m),
            });
        }
        if !pos(self.max_correspondence_distance_m) {
            return Err(RegisterError::InvalidParameter {
                name: "max_correspondence_distance_m",
                reason: format!(
                    "{} m is not a positive finite length",
                    self.max_correspondence_distance_m
                ),
            });
        }
        NormalParams {
            neighborhood: self.normals,
            orientation: self.normal_orientation,
            ..Default::default()
        }
        .validate()?;
        self.fpfh.validate()?;
        self.ransac.validate()?;
        if let Some(icp) = &self.refine {
            icp.validate()?;
        }
        Ok(())
    }
}

impl Default for GlobalParams {
    fn default() -> Self {
        Self::for_voxel(0.005)
    }
}

/// Why RANSAC stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum GlobalStopReason {
    /// The adaptive count for the requested confidence was reached.
    Confidence,
    /// [`RansacParams::max_iterations`] hypotheses were drawn first.
    MaxIterations,
    /// Fewer correspondences than a sample needs.
    TooFewCorrespondences,
    /// No sample passed the consistency checks: no pose found (the returned pose is the
    /// identity and must not be used).
    NoConsistentSample,
}

/// Output of [`ransac_on_correspondences`].
#[derive(Debug, Clone, PartialEq)]
pub struct RansacResult {
    /// Best pose: `p_in_target = target_from_source * p_in_source` (identity if none).
    pub target_from_source: Isometry3<f64>,
    /// Correspondences within the inlier distance at that pose.
    pub inliers: usize,
    /// RMS distance of those inlier correspondences (metres; NaN if none).
    pub inlier_rmse_m: f64,
    /// Hypotheses drawn.
    pub iterations: usize,
    /// Hypotheses that passed both consistency checks.
    pub consistent_samples: usize,
    /// Why it stopped.
    pub stop_reason: GlobalStopReason,
}

/// Wall-clock time of each stage of one [`register_global`] run (seconds; diagnostics that
/// differ from run to run, unlike the rest of [`GlobalResult`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GlobalTimings {
    /// Downsampling, normals and FPFH of both clouds (step 1, the two clouds in parallel).
    pub features_s: f64,
    /// Descriptor matching (step 2).
    pub matching_s: f64,
    /// RANSAC and the fitness evaluation at its pose (steps 3-4).
    pub ransac_s: f64,
    /// ICP refinement (0 when it did not run).
    pub refine_s: f64,
}

/// Output of [`register_global`].
#[derive(Debug, Clone, PartialEq)]
pub struct GlobalResult {
    /// Final pose (after ICP refinement when it ran and converged or stopped at its cap;
    /// else the RANSAC pose): `p_in_target = target_from_source * p_in_source`.
    pub target_from_source: Isometry3<f64>,
    /// The RANSAC pose, before refinement.
    pub coarse_target_from_source: Isometry3<f64>,
    /// Share of the downsampled source points with a downsampled target point within
    /// [`GlobalParams::max_correspondence_distance_m`] at the RANSAC pose (Open3D's
    /// `fitness`).
    pub fitness: f64,
    /// RMS distance of those points (metres; Open3D's `inlier_rmse`; NaN if none).
    pub inlier_rmse_m: f64,
    /// RANSAC hypotheses drawn.
    pub iterations: usize,
    /// Feature correspondences RANSAC worked on.
    pub correspondences: usize,
    /// Correspondences within the inlier distance at the RANSAC pose.
    pub correspondence_inliers: usize,
    /// Points after downsampling (source, target).
    pub downsampled: (usize, usize),
    /// Why RANSAC stopped.
    pub stop_reason: GlobalStopReason,
    /// The ICP refinement, when it ran.
    pub refinement: Option<IcpResult>,
    /// Time per stage.
    pub timings: GlobalTimings,
}

/// Points, normals and FPFH descriptors of a downsampled cloud, ready for matching.
#[derive(Debug, Clone)]
pub struct FeatureCloud {
    /// Downsampled points with a valid descriptor (metres).
    pub points: Vec<Point3<f64>>,
    /// Their unit normals.
    pub normals: Vec<Vector3<f64>>,
    /// Their FPFH descriptors.
    pub descriptors: Vec<[f64; FPFH_BINS]>,
}

/// Downsamples `cloud`, estimates normals and FPFH descriptors as [`register_global`] does
/// (step 1 of the module docs); points without a valid descriptor are dropped.
///
/// # Errors
/// [`RegisterError`] from the filters and feature estimators (empty clouds, too few points,
/// bad parameters).
pub fn prepare_features(
    cloud: &PointCloud,
    params: &GlobalParams,
) -> Result<FeatureCloud, RegisterError> {
    params.validate()?;
    let mut down = voxel_downsample(
        cloud,
        &VoxelParams {
            voxel_size_m: params.voxel_size_m,
            ..Default::default()
        },
    )?;
    let prior = down.normals.take();
    let est = estimate_normals(
        &down,
        &NormalParams {
            neighborhood: params.normals,
            orientation: match (&prior, params.normal_orientation) {
                // The input normals decide the sign below; avoid a costly propagation.
                (Some(_), Orientation::Auto) => Orientation::Viewpoint(Point3::origin()),
                (_, o) => o,
            },
            ..Default::default()
        },
    )?;
    let mut normals = est.normals;
    if let Some(prior) = prior {
        for (n, p) in normals.iter_mut().zip(&prior) {
            if n.dot(p) < 0.0 {
                *n = -*n;
            }
        }
    }
    down.normals = Some(normals);
    let f = compute_fpfh(&down, &params.fpfh)?;
    let normals = down.normals.unwrap_or_default();
    let mut out = FeatureCloud {
        points: Vec::with_capacity(f.valid_count),
        normals: Vec::with_capacity(f.valid_count),
        descriptors: Vec::with_capacity(f.valid_count),
    };
    for i in 0..down.points.len() {
        if f.valid[i] {
            out.points.push(down.points[i]);
            out.normals.push(normals[i]);
            out.descriptors.push(f.descriptors[i]);
        }
    }
    Ok(out)
}

/// Descriptors as `f32` rows padded to a multiple of 8 lanes (vectorises well).
const PADDED: usize = 40;

fn to_f32(desc: &[[f64; FPFH_BINS]]) -> Vec<[f32; PADDED]> {
    desc.iter()
        .map(|d| std::array::from_fn(|b| if b < FPFH_BINS { d[b] as f32 } else { 0.0 }))
        .collect()
}

/// Index of the nearest row of `data` to every query, by exhaustive search (the fallback
/// of [`match_features`] for non-finite descriptors; in 33 dimensions a k-d tree prunes
/// little: on the bunny pair, 3,333 x 3,477 descriptors both ways, kiddo took 172 ms, this
/// loop 114-214 ms, the GEMM path of `matching.rs` 15-30 ms). Ties go to the lower index.
fn nearest_all(data: &[[f32; PADDED]], queries: &[[f32; PADDED]]) -> Vec<u32> {
    queries
        .par_iter()
        .map(|q| {
            let mut best = f32::INFINITY;
            let mut arg = 0u32;
            for (k, row) in data.iter().enumerate() {
                let mut acc = [0.0f32; 8];
                for c in 0..PADDED / 8 {
                    for l in 0..8 {
                        let d = q[c * 8 + l] - row[c * 8 + l];
                        acc[l] += d * d;
                    }
                }
                let dist = acc.iter().sum::<f32>();
                if dist < best {
                    best = dist;
                    arg = k as u32;
                }
            }
            arg
        })
        .collect()
}

/// Source rows per parallel task of [`nearest_both`].
const ROW_CHUNK: usize = 64;
/// Target rows per cache tile of [`nearest_both`] (256 x 160 B = 40 KB).
const COL_TILE: usize = 256;

#[inline]
fn dist_sq(a: &[f32; PADDED], b: &[f32; PADDED]) -> f32 {
    let mut acc = [0.0f32; 8];
    for c in 0..PADDED / 8 {
        for l in 0..8 {
            let d = a[c * 8 + l] - b[c * 8 + l];
            acc[l] += d * d;
        }
    }
    acc.iter().sum::<f32>()
}

/// Nearest target of every source row AND nearest source of every target row in one pass
/// over the distance matrix (each distance computed once, not twice as two
/// [`nearest_all`] calls would): source rows are split into parallel chunks, target rows
/// tiled for the cache; each chunk keeps the best source per target, and chunks are
/// reduced in order. The distances and ties (lower index wins) are those of
/// [`nearest_all`], so the result is identical to the two calls.
fn nearest_both(src: &[[f32; PADDED]], tgt: &[[f32; PADDED]]) -> (Vec<u32>, Vec<u32>) {
    type ColBest = Vec<(f32, u32)>;
    let chunks: Vec<(Vec<u32>, ColBest)> = src
        .par_chunks(ROW_CHUNK)
        .enumerate()
        .map(|(ci, rows)| {
            let base = (ci * ROW_CHUNK) as u32;
            let mut row_best = vec![(f32::INFINITY, 0u32); rows.len()];
            let mut col_best: ColBest = vec![(f32::INFINITY, 0u32); tgt.len()];
            for (ti, tile) in tgt.chunks(COL_TILE).enumerate() {
                let t0 = ti * COL_TILE;
                for (r, a) in rows.iter().enumerate() {
                    let rb = &mut row_best[r];
                    for (c, b) in tile.iter().enumerate() {
                        let d = dist_sq(a, b);
                        if d < rb.0 {
                            *rb = (d, (t0 + c) as u32);
                        }
                        let cb = &mut col_best[t0 + c];
                        if d < cb.0 {
                            *cb = (d, base + r as u32);
                        }
                    }
                }
            }
            (row_best.into_iter().map(|x| x.1).collect(), col_best)
        })
        .collect();
    let mut s_to_t = Vec::with_capacity(src.len());
    let mut col = vec![(f32::INFINITY, 0u32); tgt.len()];
    for (rows, cb) in chunks {
        s_to_t.extend(rows);
        for (best, c) in col.iter_mut().zip(cb) {
            // Chunks come in source order: a strict improvement keeps the lower index on ties.
            if c.0 < best.0 {
                *best = c;
            }
        }
    }
    (s_to_t, col.into_iter().map(|x| x.1).collect())
}

/// Feature correspondences `(source index, target index)` between two descriptor sets, by
/// exact nearest neighbour in descriptor space (squared Euclidean distance in `f64`, ties
/// to the lower index; see `global/matching.rs`), in source order. Non-finite descriptor
/// values fall back to an exhaustive `f32` loop in which a NaN distance never wins.
///
/// # Errors
/// [`RegisterError::NotEnoughPoints`] when either set is empty.
pub fn match_features(
    source: &[[f64; FPFH_BINS]],
    target: &[[f64; FPFH_BINS]],
    rule: CorrespondenceRule,
) -> Result<Vec<(u32, u32)>, RegisterError> {
    if source.is_empty() || target.is_empty() {
        return Err(RegisterError::NotEnoughPoints {
            what: "feature matching (descriptors per cloud)",
            need: 1,
            got: source.len().min(target.len()),
        });
    }
    let mutual = matches!(rule, CorrespondenceRule::Mutual);
    let (s_to_t, t_to_s) = match matching::nearest_gemm(source, target, mutual) {
        Some(r) => r,
        None => {
            // Non-finite values: the plain loop (a NaN distance never wins).
            let (src32, tgt32) = (to_f32(source), to_f32(target));
            if mutual {
                nearest_both(&src32, &tgt32)
            } else {
                (nearest_all(&tgt32, &src32), Vec::new())
            }
        }
    };
    let pairs = s_to_t
        .iter()
        .enumerate()
        .filter(|&(s, &t)| !mutual || t_to_s[t as usize] as usize == s)
        .map(|(s, &t)| (s as u32, t))
        .collect();
    Ok(pairs)
}

/// Least-squares rigid motion `q ≈ T p` of matched points (Kabsch / Umeyama via the SVD
/// of the 3 x 3 cross-covariance, with the reflection fix). `None` for fewer than 3 pairs
/// or coincident / collinear points.
pub fn fit_rigid(src: &[Point3<f64>], dst: &[Point3<f64>]) -> Option<Isometry3<f64>> {
    let n = src.len();
    if n < 3 || dst.len() != n {
        return None;
    }
    let inv = 1.0 / n as f64;
    let cs = src.iter().fold(Vector3::zeros(), |a, p| a + p.coords) * inv;
    let cd = dst.iter().fold(Vector3::zeros(), |a, p| a + p.coords) * inv;
    let mut h = Matrix3::zeros();
    let mut spread = 0.0;
    for (p, q) in src.iter().zip(dst) {
        let a = p.coords - cs;
        h += a * (q.coords - cd).transpose();
        spread += a.norm_squared();
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let sv = svd.singular_values;
    // Collinear or coincident sources leave the rotation about their line undetermined.
    if spread.is_nan() || spread <= 0.0 || sv[1] <= 1e-12 * spread {
        return None;
    }
    let mut d = Matrix3::identity();
    if (vt.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = vt.transpose() * d * u.transpose();
    if !r.iter().all(|v| v.is_finite()) {
        return None;
    }
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let t = cd - rot * cs;
    Some(Isometry3::from_parts(Translation3::from(t), rot))
}

#[derive(Clone, Copy)]
struct Hypothesis {
    pose: Isometry3<f64>,
    inliers: usize,
    sse: f64,
    index: usize,
}

fn better(a: &Hypothesis, b: &Hypothesis) -> bool {
    a.inliers > b.inliers
        || (a.inliers == b.inliers && (a.sse < b.sse || (a.sse == b.sse && a.index < b.index)))
}

fn score(
    pose: &Isometry3<f64>,
    src: &[Point3<f64>],
    dst: &[Point3<f64>],
    corr: &[(u32, u32)],
    dist_sq: f64,
) -> (usize, f64) {
    let mut n = 0;
    let mut sse = 0.0;
    for &(s, t) in corr {
        let d = (pose * src[s as usize] - dst[t as usize]).norm_squared();
        if d <= dist_sq {
            n += 1;
            sse += d;
        }
    }
    (n, sse)
}

/// RANSAC over feature correspondences with Open3D's edge-length and distance checks (see
/// the module docs). `source` and `target` are the matched point sets, `corr` pairs indices
/// into them, `max_distance_m` is the inlier distance.
///
/// # Errors
/// [`RegisterError::InvalidParameter`] for bad parameters or out-of-range indices.
pub fn ransac_on_correspondences(
    source: &[Point3<f64>],
    target: &[Point3<f64>],
    corr: &[(u32, u32)],
    max_distance_m: f64,
    params: &RansacParams,
    seed: u64,
) -> Result<RansacResult, RegisterError> {
    params.validate()?;
    if !(max_distance_m.is_finite() && max_distance_m > 0.0) {
        return Err(RegisterError::InvalidParameter {
            name: "max_correspondence_distance_m",
            reason: format!("{max_distance_m} m is not a positive finite length"),
        });
    }
    if let Some(&(s, t)) = corr
        .iter()
        .find(|&&(s, t)| s as usize >= source.len() || t as usize >= target.len())
    {
        return Err(RegisterError::InvalidParameter {
            name: "corr",
            reason: format!(
                "pair ({s}, {t}) is outside {} source / {} target points",
                source.len(),
                target.len()
            ),
        });
    }
    let n = params.sample_size;
    let empty = |stop| RansacResult {
        target_from_source: Isometry3::identity(),
        inliers: 0,
        inlier_rmse_m: f64::NAN,
        iterations: 0,
        consistent_samples: 0,
        stop_reason: stop,
    };
    if corr.len() < n {
        return Ok(empty(GlobalStopReason::TooFewCorrespondences));
    }
    let dist_sq = max_distance_m * max_distance_m;
    let ratio = params.edge_length_ratio;
    let log_fail = (1.0 - params.confidence).ln();
    let mut best: Option<Hypothesis> = None;
    let mut done = 0usize;
    let mut consistent = 0usize;
    let mut needed = params.max_iterations;
    while done < needed.min(params.max_iterations) {
        let end = (done + BLOCK).min(params.max_iterations);
        let (block_best, block_consistent) = (done..end)
            .into_par_iter()
            .map(|it| {
                hypothesis(it, seed, source, target, corr, n, ratio, dist_sq)
                    .map_or((None, 0usize), |h| (Some(h), 1))
            })
            .reduce(
                || (None, 0),
                |a, b| {
                    let pick = match (a.0, b.0) {
                        (Some(x), Some(y)) => Some(if better(&y, &x) { y } else { x }),
                        (x, None) => x,
                        (None, y) => y,
                    };
                    (pick, a.1 + b.1)
                },
            );
        consistent += block_consistent;
        done = end;
        if let Some(h) = block_best {
            if best.as_ref().is_none_or(|b| better(&h, b)) {
                best = Some(h);
                let w = h.inliers as f64 / corr.len() as f64;
                let p_good = w.powi(n as i32);
                if p_good >= 1.0 {
                    needed = done;
                } else if p_good > 0.0 {
                    let k = log_fail / (1.0 - p_good).ln();
                    if k.is_finite() && k < needed as f64 {
                        needed = k.ceil() as usize;
                    }
                }
            }
        }
    }
    let Some(best) = best else {
        let mut r = empty(GlobalStopReason::NoConsistentSample);
        r.iterations = done;
        return Ok(r);
    };
    // Local optimisation: refit on all inlier correspondences while the set grows.
    let mut pose = best.pose;
    let (mut inliers, mut sse) = (best.inliers, best.sse);
    let mut ps = Vec::new();
    let mut qs = Vec::new();
    for _ in 0..10 {
        ps.clear();
        qs.clear();
        for &(s, t) in corr {
            let (p, q) = (source[s as usize], target[t as usize]);
            if (pose * p - q).norm_squared() <= dist_sq {
                ps.push(p);
                qs.push(q);
            }
        }
        let Some(refit) = fit_rigid(&ps, &qs) else {
            break;
        };
        let (ni, nsse) = score(&refit, source, target, corr, dist_sq);
        if ni > inliers || (ni == inliers && nsse < sse) {
            pose = refit;
            inliers = ni;
            sse = nsse;
        } else {
            break;
        }
    }
    Ok(RansacResult {
        target_from_source: pose,
        inliers,
        inlier_rmse_m: if inliers > 0 {
            (sse / inliers as f64).sqrt()
        } else {
            f64::NAN
        },
        iterations: done,
        consistent_samples: consistent,
        stop_reason: if done >= params.max_iterations && needed >= params.max_iterations {
            GlobalStopReason::MaxIterations
        } else {
            GlobalStopReason::Confidence
        },
    })
}

fn hypothesis(
    it: usize,
    seed: u64,
    source: &[Point3<f64>],
    target: &[Point3<f64>],
    corr: &[(u32, u32)],
    n: usize,
    ratio: f64,
    dist_sq: f64,
) -> Option<Hypothesis> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(it as u64);
    let mut pick = [0usize; 4];
    for j in 0..n {
        pick[j] = rng.random_range(0..corr.len());
        if pick[..j].contains(&pick[j]) {
            return None;
        }
    }
    let mut ps = [Point3::origin(); 4];
    let mut qs = [Point3::origin(); 4];
    for j in 0..n {
        let (s, t) = corr[pick[j]];
        ps[j] = source[s as usize];
        qs[j] = target[t as usize];
    }
    for a in 0..n {
        for b in a + 1..n {
            let ds = (ps[a] - ps[b]).norm();
            let dt = (qs[a] - qs[b]).norm();
            if ds < dt * ratio || dt < ds * ratio {
                return None;
            }
        }
    }
    let pose = fit_rigid(&ps[..n], &qs[..n])?;
    for j in 0..n {
        if (pose * ps[j] - qs[j]).norm_squared() > dist_sq {
            return None;
        }
    }
    let (inliers, sse) = score(&pose, source, target, corr, dist_sq);
    Some(Hypothesis {
        pose,
        inliers,
        sse,
        index: it,
    })
}

/// Share of `source` points (moved by `target_from_source`) with a point of the indexed
/// target within `max_distance_m`, and their RMS distance (Open3D's `fitness` and
/// `inlier_rmse`; NaN RMS when none).
pub fn evaluate_alignment(
    source: &[Point3<f64>],
    target: &KdIndex,
    target_from_source: &Isometry3<f64>,
    max_distance_m: f64,
) -> (f64, f64) {
    if source.is_empty() {
        return (0.0, f64::NAN);
    }
    let d_sq = max_distance_m * max_distance_m;
    // Distances in parallel, summed in order: the same bits for any thread count.
    let dist: Vec<f64> = source
        .par_iter()
        .map(|p| target.nearest(&(target_from_source * p)).dist_sq)
        .collect();
    let (n, sse) = dist
        .iter()
        .filter(|&&d| d <= d_sq)
        .fold((0usize, 0.0), |a, &d| (a.0 + 1, a.1 + d));
    let rmse = if n > 0 {
        (sse / n as f64).sqrt()
    } else {
        f64::NAN
    };
    (n as f64 / source.len() as f64, rmse)
}

/// Aligns `source` to `target` with no initial guess: FPFH + RANSAC, then ICP (see the
/// module docs). A failure to find a pose is reported in [`GlobalResult::stop_reason`]
/// ([`GlobalStopReason::NoConsistentSample`], [`GlobalStopReason::TooFewCorrespondences`]),
/// never as an error.
///
/// # Errors
/// [`RegisterError`] for bad parameters, inconsistent or empty clouds, or clouds too small
/// for normals and descriptors.
///
/// # Example
/// ```no_run
/// use marr_register::global::{register_global, GlobalParams};
/// # let (source, target) = (marr_geom::PointCloud::default(), marr_geom::PointCloud::default());
/// let r = register_global(&source, &target, &GlobalParams::for_voxel(0.003)).unwrap();
/// println!("fitness {} after {} hypotheses", r.fitness, r.iterations);
/// ```
pub fn register_global(
    source: &PointCloud,
    target: &PointCloud,
    params: &GlobalParams,
) -> Result<GlobalResult, RegisterError> {
    params.validate()?;
    let t0 = std::time::Instant::now();
    let (fs, ft) = rayon::join(
        || prepare_features(source, params),
        || prepare_features(target, params),
    );
    let (fs, ft) = (fs?, ft?);
    let t1 = std::time::Instant::now();
    let corr = match_features(&fs.descriptors, &ft.descriptors, params.correspondence)?;
    let t2 = std::time::Instant::now();
    let ransac = ransac_on_correspondences(
        &fs.points,
        &ft.points,
        &corr,
        params.max_correspondence_distance_m,
        &params.ransac,
        params.seed,
    )?;
    let tindex = KdIndex::build(&ft.points)?;
    let (fitness, inlier_rmse_m) = evaluate_alignment(
        &fs.points,
        &tindex,
        &ransac.target_from_source,
        params.max_correspondence_distance_m,
    );
    let found = matches!(
        ransac.stop_reason,
        GlobalStopReason::Confidence | GlobalStopReason::MaxIterations
    );
    let t3 = std::time::Instant::now();
    let mut pose = ransac.target_from_source;
    let mut refinement = None;
    if let (Some(icp), true) = (&params.refine, found) {
        let r = refine(source, target, &pose, icp, params)?;
        if matches!(
            r.stop_reason,
            crate::icp::StopReason::Converged
                | crate::icp::StopReason::MaxIterations
                | crate::icp::StopReason::ErrorRising
        ) {
            pose = r.target_from_source;
        }
        refinement = Some(r);
    }
    Ok(GlobalResult {
        target_from_source: pose,
        coarse_target_from_source: ransac.target_from_source,
        fitness,
        inlier_rmse_m,
        iterations: ransac.iterations,
        correspondences: corr.len(),
        correspondence_inliers: ransac.inliers,
        downsampled: (fs.points.len(), ft.points.len()),
        stop_reason: ransac.stop_reason,
        refinement,
        timings: GlobalTimings {
            features_s: (t1 - t0).as_secs_f64(),
            matching_s: (t2 - t1).as_secs_f64(),
            ransac_s: (t3 - t2).as_secs_f64(),
            refine_s: t3.elapsed().as_secs_f64(),
        },
    })
}

fn refine(
    source: &PointCloud,
    target: &PointCloud,
    init: &Isometry3<f64>,
    icp: &IcpParams,
    params: &GlobalParams,
) -> Result<IcpResult, RegisterError> {
    let needs_normals = !matches!(icp.method, crate::icp::IcpMethod::PointToPoint);
    let tgt = if needs_normals && target.normals.is_none() {
        let mut t = target.clone();
        let est = estimate_normals(
            &t,
            &NormalParams {
                neighborhood: Neighborhood::KnnRadius {
                    k: 30,
                    radius: match params.normals {
                        Neighborhood::KnnRadius { radius, .. } | Neighborhood::Radius(radius) => {
                            radius
                        }
                        Neighborhood::Knn(_) => 2.0 * params.voxel_size_m,
                    },
                },
                orientation: params.normal_orientation,
                ..Default::default()
            },
        )?;
        t.normals = Some(est.normals);
        std::borrow::Cow::Owned(t)
    } else {
        std::borrow::Cow::Borrowed(target)
    };
    let index = IcpTarget::from_cloud(&tgt)?;
    register_icp(source, &index, init, icp)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_rigid_recovers_pose_and_rejects_collinear() {
        let pose = Isometry3::new(Vector3::new(0.1, -0.2, 0.3), Vector3::new(0.4, -0.5, 1.1));
        let src = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 2.0, 0.5),
        ];
        let dst: Vec<_> = src.iter().map(|p| pose * p).collect();
        let got = fit_rigid(&src, &dst).expect("fit");
        let (a, d) = marr_geom::transform::pose_difference(&got, &pose);
        assert!(a < 1e-12 && d < 1e-12, "{a} rad {d} m");
        let line = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(2.0, 0.0, 0.0),
        ];
        assert!(fit_rigid(&line, &line).is_none(), "collinear");
    }

    #[test]
    fn ransac_finds_pose_among_outliers_deterministically() {
        let pose = Isometry3::new(
            Vector3::new(0.05, 0.02, -0.01),
            Vector3::new(0.3, 2.0, -0.7),
        );
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let src: Vec<Point3<f64>> = (0..400)
            .map(|_| {
                Point3::new(
                    rng.random_range(-0.1..0.1),
                    rng.random_range(-0.1..0.1),
                    rng.random_range(-0.1..0.1),
                )
            })
            .collect();
        let dst: Vec<Point3<f64>> = src.iter().map(|p| pose * p).collect();
        // 25% correct correspondences, the rest random.
        let corr: Vec<(u32, u32)> = (0..400u32)
            .map(|i| {
                if i % 4 == 0 {
                    (i, i)
                } else {
                    (i, rng.random_range(0..400))
                }
            })
            .collect();
        let p = RansacParams::default();
        let r = ransac_on_correspondences(&src, &dst, &corr, 0.002, &p, 3).expect("ransac");
        let (a, d) = marr_geom::transform::pose_difference(&r.target_from_source, &pose);
        assert!(a < 1e-9 && d < 1e-9, "{a} rad {d} m");
        assert!(r.inliers >= 100, "{} inliers", r.inliers);
        assert_eq!(r.stop_reason, GlobalStopReason::Confidence);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .expect("pool");
        let r1 = pool
            .install(|| ransac_on_correspondences(&src, &dst, &corr, 0.002, &p, 3))
            .expect("ransac");
        assert_eq!(r, r1, "thread-count independent");
    }

    #[test]
    fn fused_matching_equals_two_exhaustive_passes() {
        // Small integer-valued descriptors make many exact ties; sizes straddle the chunk
        // and tile lengths.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut rows = |n: usize| -> Vec<[f32; PADDED]> {
            (0..n)
                .map(|_| {
                    std::array::from_fn(|b| {
                        if b < FPFH_BINS {
                            rng.random_range(0..3) as f32
                        } else {
                            0.0
                        }
                    })
                })
                .collect()
        };
        let (src, tgt) = (rows(3 * ROW_CHUNK + 5), rows(2 * COL_TILE + 17));
        let (st, ts) = nearest_both(&src, &tgt);
        assert_eq!(st, nearest_all(&tgt, &src), "source -> target");
        assert_eq!(ts, nearest_all(&src, &tgt), "target -> source");
    }

    #[test]
    fn gemm_matching_equals_exact_brute_force() {
        // Integer-valued descriptors make many exact ties (lowest index must win); real-valued
        // ones with near ties test the f32 nomination + f64 re-scoring. Sizes straddle the
        // GEMM block and the parallel wave.
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for integer in [true, false] {
            let mut rows = |n: usize| -> Vec<[f64; FPFH_BINS]> {
                (0..n)
                    .map(|_| {
                        std::array::from_fn(|_| {
                            if integer {
                                rng.random_range(0..3) as f64
                            } else {
                                rng.random_range(0.0..200.0)
                            }
                        })
                    })
                    .collect()
            };
            let (mut src, tgt) = (rows(17 * 128 + 5), rows(611));
            if !integer {
                // Near-duplicates of targets, 1e-6 apart: f32 alone cannot order them.
                src[..50].copy_from_slice(&tgt[..50]);
                for (i, d) in src[..50].iter_mut().enumerate() {
                    d[0] += 1e-6 * (i % 3) as f64;
                }
            }
            let (st, ts) = matching::nearest_gemm(&src, &tgt, true).expect("finite");
            assert_eq!(st, matching::nearest_brute(&tgt, &src), "source -> target");
            assert_eq!(ts, matching::nearest_brute(&src, &tgt), "target -> source");
            let (st1, ts1) = matching::nearest_gemm(&src, &tgt, false).expect("finite");
            assert_eq!(st1, st);
            assert!(ts1.is_empty());
        }
        // Every descriptor the same (planar regions): every pair ties, the lowest index wins
        // both ways, and each block hands on one candidate per target, not all 128.
        let flat = vec![[2.5; FPFH_BINS]; 3 * 128 + 7];
        let (st, ts) = matching::nearest_gemm(&flat, &flat[..300], true).expect("finite");
        assert!(st.iter().all(|&j| j == 0) && ts.iter().all(|&i| i == 0));
        let mut bad = vec![[1.0; FPFH_BINS]; 3];
        bad[1][4] = f64::NAN;
        assert!(matching::nearest_gemm(&bad, &bad, true).is_none());
        let pairs = match_features(&bad, &bad, CorrespondenceRule::Mutual).expect("falls back");
        assert!(pairs.len() <= 3);
    }

    #[test]
    fn ransac_reports_no_pose() {
        let pts = vec![Point3::origin(); 3];
        let r =
            ransac_on_correspondences(&pts, &pts, &[(0, 0), (1, 1)], 0.01, &Default::default(), 0)
                .expect("runs");
        assert_eq!(r.stop_reason, GlobalStopReason::TooFewCorrespondences);
        let r = ransac_on_correspondences(
            &pts,
            &pts,
            &[(0, 0), (1, 1), (2, 2)],
            0.01,
            &RansacParams {
                max_iterations: 100,
                ..Default::default()
            },
            0,
        )
        .expect("runs");
        assert_eq!(r.stop_reason, GlobalStopReason::NoConsistentSample);
    }
}
