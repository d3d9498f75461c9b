//! COSMOS recognition of one view against the view database (seed 001 §4.2): two-tier
//! spectral retrieval, patch-group graph matching, coarse pose, ICP refinement against the
//! model surface, verification and rejection.
//!
//! 1. **Features** of the query ([`marr_represent::cosmos::view_features`]).
//! 2. **Retrieval** (§4.2.1): the query's moment vector against every cluster centroid, the
//!    [`RecognizeParams::clusters`] nearest clusters, then the views in them by moment
//!    distance (the clusters are those stored, split into leaves of at most
//!    [`IndexParams::leaf_views`] views, which the paper's cut alone does not bound); the best [`RecognizeParams::views`] views are kept, at most
//!    [`RecognizeParams::views_per_object`] of one object so that several objects reach
//!    verification. `examined_views` counts the views compared in the second tier. Each
//!    object that reaches the candidates also brings its examined views most similar in
//!    viewpoint ([`crate::viewpoint`]), which the spectrum cannot tell apart.
//! 3. **Matching and coarse pose** (§4.2.2): the patch-group graphs of the query and of each
//!    candidate view are matched ([`crate::patch_match`]); the matched groups' normals and
//!    centroids give a coarse pose ([`crate::pose::from_patch_pairs`]). As the paper notes,
//!    symmetric structures can match inversely, and machined parts with few patches may give
//!    no determined pose; the view's principal axes ([`crate::pose::principal_axes_hypotheses`])
//!    and [`RecognizeParams::rolls`] rolls about its line of sight
//!    ([`crate::pose::roll_hypotheses`]) are always tried as well; every hypothesis is
//!    screened by a short ICP and the best two refined. Views retrieved for their viewpoint
//!    bring the rolls that align their Gauss maps with the query's instead of the uniform
//!    ones. When no candidate's pose is strong and the best pose of one of the two best
//!    objects is weak, every stored view of that object seeds coarse poses (the pose sweep,
//!    [`RecognizeParams::sweep_objects`]).
//! 4. **Refinement** by marr's point-to-plane ICP of the query points against the model
//!    mesh, from each coarse pose.
//! 5. **Verification** decides ([`crate::verify`]): the object whose refined pose explains
//!    the query and whose visible side the query explains best wins; under
//!    [`RecognizeParams::accept_score`], or explaining less than
//!    [`RecognizeParams::min_query_explained`] of the query, the answer is "not in the
//!    database" with the nearest candidates listed.
//!
//! Spectra retrieve, verification decides: the paper's 82 % recognition came from spectra
//! plus graph matching alone, and our measurements on machined parts (mostly planar views,
//! whose spectra differ little) showed that graph goodness does not separate objects well
//! enough to pick the winner; it orders the coarse poses.

use crate::db::{CosmosIndexRows, DbError, ModelStore, ObjectId, ViewId};
use crate::patch_match::{match_views, PatchMatchParams};
use crate::pose;
use crate::verify::{model_side, verify, with_query_side, ModelSide, ModelSurface, Verification};
use crate::viewpoint::ViewSignature;
use marr_geom::{Isometry3, Point3, PointCloud, RangeImage, SensorModel, TriangleMesh, Vector3};
use marr_register::icp::{register_icp, IcpMethod, IcpParams, IcpTarget, Multiscale};
use marr_represent::cosmos::{view_features, CosmosFeatures, CosmosParams, CosmosView};
use marr_represent::sampling::{sample_surface, SamplingParams};
use rayon::prelude::*;
use serde::Serialize;
use std::sync::OnceLock;
use std::time::Instant;

/// Errors of recognition.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecognizeError {
    /// The database could not be read.
    #[error(transparent)]
    Db(#[from] DbError),
    /// The database holds no view with COSMOS features.
    #[error("the model database has no views with COSMOS features{}; add objects with `marr db add MODEL --db DB` (views are rendered by default){}",
        if objects.is_empty() { String::new() } else { format!(" (objects without views: {})", objects.join(", ")) },
        if objects.is_empty() { "" } else { "; objects added by an older marr must be removed (`marr db remove NAME`) and added again" })]
    NoViews {
        /// Objects stored without views.
        objects: Vec<String>,
    },
    /// The query's features could not be computed (too few pixels, no curvature, ...).
    #[error("query view: {0}")]
    Features(#[from] marr_represent::RepresentError),
    /// A stored view's features do not decode.
    #[error("stored view {view}: features do not decode ({detail}); the database was written by another marr version: remove and re-add the object")]
    BadFeatures {
        /// The view id.
        view: i64,
        /// The decoding error.
        detail: String,
    },
    /// A parameter is invalid.
    #[error("invalid parameter {name}: {reason}")]
    InvalidParameter {
        /// Its name.
        name: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The ECV pose between two views could not be found ([`crate::ecv_pose`]).
    #[error("ECV pose: {0}")]
    EcvPose(String),
    /// Grasps could not be computed for this input ([`crate::grasp`]).
    #[error("grasps: {0}")]
    Grasp(String),
}

/// How coarse poses are obtained (`marr recognize --coarse`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum CoarseMethod {
    /// Matched patch groups' normals and centroids (seed 001), with line-of-sight rolls as
    /// the fallback.
    #[default]
    Patches,
    /// The orientation of the extended Gaussian images of query and view (seed 000), with the
    /// same fallback.
    Egi,
}

/// Parameters of the in-memory index built when a database is loaded
/// ([`Recognizer::from_store_with`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IndexParams {
    /// Largest number of views in one leaf of the retrieval index (default 12). The stored
    /// clusters (complete link cut at 0.1, seed 001 §4.2.1) are split, by complete link
    /// bounded to this size ([`crate::cluster::complete_link_bounded`]), into leaves whose
    /// centroids the first retrieval tier compares. Deviation from the paper, measured: on
    /// machined parts and free-form objects whose spectra barely change from view to view
    /// the 0.1 cut leaves clusters of 100-300 views (the UWA parasaurolophus: 320 views in
    /// 2 clusters; the 12 shared meshes: 97 clusters of 3,813 views, the largest 300), so
    /// the first tier could not narrow the second: 25-28 % of the database was examined per
    /// query. With leaves of at most 12 views, 24 leaves cover at most 288 views.
    pub leaf_views: usize,
}

impl Default for IndexParams {
    fn default() -> Self {
        Self { leaf_views: 12 }
    }
}

/// Parameters of [`Recognizer::recognize`].
#[derive(Debug, Clone, PartialEq)]
pub struct RecognizeParams {
    /// View features (must be those the database was built with; the defaults are).
    pub cosmos: CosmosParams,
    /// Index leaves (clusters, split to at most [`IndexParams::leaf_views`] views) kept by
    /// the first retrieval tier (K; default 24).
    pub clusters: usize,
    /// At most this many of the K leaves of one object (default 2), so that the K
    /// leaves reach K/2 objects at least: the spectra of machined parts (mostly planar
    /// views) differ little, and the nearest clusters of a view often belong to other parts
    /// (measured: the right part missing from the 12 nearest clusters in a third of the
    /// views of the built-in parts).
    pub clusters_per_object: usize,
    /// Views kept by the second tier (m; default 16; the paper verified 5).
    pub views: usize,
    /// At most this many of the m views of one object (default 2).
    pub views_per_object: usize,
    /// Views added per candidate object by viewpoint similarity (default 2; see
    /// [`Recognizer::retrieve`]).
    pub signature_views: usize,
    /// Coarse pose method.
    pub coarse: CoarseMethod,
    /// Rolls about the line of sight tried as coarse poses (default 12, every 30 degrees).
    pub rolls: usize,
    /// Rolls from the alignment of the patches' Gauss maps about the line of sight
    /// ([`crate::viewpoint`]) tried as coarse poses besides the uniform ones (default 3).
    pub aligned_rolls: usize,
    /// Patch-group matching.
    pub patch_match: PatchMatchParams,
    /// Verification tolerance as a fraction of the model's diameter (default 0.01), at least
    /// the query's pixel spacing and 3 times its range noise.
    pub tolerance_fraction: f64,
    /// Smallest verification score recognised (default 0.5). Measured: correct answers on
    /// simulated views score 0.63-1.0 (most above 0.9), the real Stanford scans 0.77-0.99,
    /// the real featuretype scan 0.55; objects left out of the database score 0.1-0.45
    /// (the pose sweep finds better wrong poses: a block-round-pocket view posed as an
    /// L-bracket at 0.43) unless a stored object looks the same from that side (an L-bracket
    /// seen from its back as a block: 0.96).
    pub accept_score: f64,
    /// Smallest fraction of the query the posed model must explain to be recognised
    /// (default 0.9; [`RecognizeParams::accepts`]). A view holds one object (clutter is
    /// split first), so the right model at the right pose explains nearly all of it: on
    /// Open3D renders of the 12 shared meshes (94 correct answers of 96) the least was
    /// 0.975, on the eight Stanford bunny scans 1.0; the ABC part (left out) was named the
    /// idler riser at scores 0.61-0.62 with 0.84 of the query explained (the ring matches,
    /// the arm does not).
    pub min_query_explained: f64,
    /// Query points used per coarse hypothesis (default 300).
    pub hypothesis_points: usize,
    /// Query points of the final refinement (default 3000).
    pub refine_points: usize,
    /// Candidates (of distinct objects) refined in full before deciding (default 3).
    pub finalists: usize,
    /// Objects (the best after the candidates are verified) whose every stored view seeds
    /// coarse poses when their best pose scores under [`RecognizeParams::sweep_below`]
    /// (default 2; see [`Recognizer::recognize_features`]).
    pub sweep_objects: usize,
    /// Score under which an object's poses are swept (default 0.9). No object is swept
    /// when the best candidate already reaches it: sweeping the runner-up then changed no
    /// answer on 140 Open3D-rendered views of the 12 shared meshes and of two meshes left
    /// out (four cameras; ADD-S moved by at most 0.08 % of the diameter, within the noise
    /// of the scorer's random model samples) and took a third of the verification time
    /// (measured 2026-12-24: 0.08-0.65 s of 0.5-1.7 s a query).
    pub sweep_below: f64,
    /// Screened coarse poses of each candidate view refined and verified (default 2; 1 measured as good on the built-in parts, 3 no better and half again as slow).
    pub refined_hypotheses: usize,
    /// Of those, at most this many per object over all its candidate views, the best
    /// screened first (default 4). Measured 2026-12-24 on 140 Open3D-rendered views (12
    /// shared meshes, 2 left out, four cameras) and the built-in parts' `recognize_sim`:
    /// 4 gave the answers and ADD-S of refining every candidate's poses with 4 % less
    /// CPU; 2 lost one ADD-S on the built-in parts and gained one answer on the close views.
    pub refined_per_object: usize,
}

impl RecognizeParams {
    /// Whether a verified pose is recognised: its score reaches
    /// [`RecognizeParams::accept_score`] and it explains at least
    /// [`RecognizeParams::min_query_explained`] of the query.
    pub fn accepts(&self, v: &Verification) -> bool {
        v.score >= self.accept_score
            && (v.query_explained.is_nan() || v.query_explained >= self.min_query_explained)
    }
}

impl Default for RecognizeParams {
    fn default() -> Self {
        Self {
            cosmos: CosmosParams::default(),
            clusters: 24,
            clusters_per_object: 2,
            views: 16,
            views_per_object: 2,
            signature_views: 2,
            coarse: CoarseMethod::Patches,
            rolls: 12,
            aligned_rolls: 3,
            patch_match: PatchMatchParams::default(),
            tolerance_fraction: 0.01,
            accept_score: 0.5,
            min_query_explained: 0.9,
            hypothesis_points: 300,
            refine_points: 3000,
            finalists: 3,
            refined_hypotheses: 2,
            refined_per_object: 4,
            sweep_objects: 2,
            sweep_below: 0.9,
        }
    }
}

/// A refined pose of the sweep: its verification, the pose, how it was seeded, the view.
type SweptPose = (Verification, Isometry3<f64>, &'static str, usize);

/// Coarse poses of the pose sweep screened by ICP (the best by their raw verification).
const SWEEP_SCREENED: usize = 48;

/// A view retrieved for verification.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Retrieved {
    /// Index into [`Recognizer::views`].
    pub view: usize,
    /// Moment distance to the query.
    pub spectral_distance: f64,
    /// Retrieved for its viewpoint similarity rather than its spectrum.
    pub by_viewpoint: bool,
}

/// A candidate view and how it verified.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Candidate {
    /// Object name.
    pub object: String,
    /// Database view id.
    pub view: i64,
    /// Verification score of its best pose (0 when no pose verified).
    pub score: f64,
    /// Moment distance to the query.
    pub spectral_distance: f64,
    /// Patch-graph goodness.
    pub patch_goodness: f64,
    /// Which coarse pose won (`patches`, `egi`, `roll`, `aligned`, `axes`).
    pub coarse: &'static str,
    /// The verification of the best pose.
    pub verification: Option<Verification>,
    /// The best pose (query sensor from model).
    #[serde(skip)]
    pub sensor_from_model: Option<Isometry3<f64>>,
}

/// Seconds per stage.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct StageSeconds {
    /// Query features.
    pub features: f64,
    /// Two-tier retrieval.
    pub retrieval: f64,
    /// Patch matching, coarse poses, ICP and verification of the candidates.
    pub verification: f64,
    /// Everything.
    pub total: f64,
}

/// The answer for one view.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Recognition {
    /// The recognised object, or `None` ("not in the database").
    pub object: Option<String>,
    /// Verification score of the answer (of the best candidate when rejected).
    pub score: f64,
    /// The pose of the recognised object (query sensor frame from model frame).
    #[serde(serialize_with = "ser_pose")]
    pub sensor_from_model: Option<Isometry3<f64>>,
    /// Verified candidates, best first.
    pub candidates: Vec<Candidate>,
    /// Views compared in the second retrieval tier.
    pub examined_views: usize,
    /// Stored views that seeded coarse poses in the pose sweep (0 when no sweep ran).
    pub swept_views: usize,
    /// Views in the database.
    pub database_views: usize,
    /// Time per stage.
    pub seconds: StageSeconds,
    /// Why nothing was recognised, when nothing was.
    pub rejection: Option<String>,
    /// The query's representation summary: patches, planar fraction, moments.
    #[serde(skip)]
    pub query: Option<CosmosView>,
}

/// Serialises a pose as its 4 x 4 row-major matrix (or null).
pub fn ser_pose<S: serde::Serializer>(p: &Option<Isometry3<f64>>, s: S) -> Result<S::Ok, S::Error> {
    match p {
        None => s.serialize_none(),
        Some(p) => {
            let m = p.to_homogeneous();
            let rows: Vec<[f64; 4]> = (0..4)
                .map(|r| [m[(r, 0)], m[(r, 1)], m[(r, 2)], m[(r, 3)]])
                .collect();
            s.collect_seq(rows)
        }
    }
}

/// Serialises a pose as its 4 x 4 row-major matrix.
pub fn ser_iso<S: serde::Serializer>(p: &Isometry3<f64>, s: S) -> Result<S::Ok, S::Error> {
    ser_pose(&Some(*p), s)
}

/// A refined pose and its verification.
type Refined = (Isometry3<f64>, Verification);

/// The `k` best of `poses` (model side, pose, label, view) by verification score, best
/// first, ties by view then by position in `poses`: exactly what verifying every pose
/// and sorting would give, but the query side (`query_side`, a closest-point search per
/// query point, the costly half) is computed only until the poses left cannot reach the
/// `k`-th score (a score never exceeds its model side's [`ModelSide::bound`]). Measured
/// on the pose sweep: the query side of 1,280 poses was 27 % of a query's CPU.
fn best_verified(
    poses: Vec<(ModelSide, Isometry3<f64>, &'static str, usize)>,
    k: usize,
    query_side: impl Fn(&ModelSide, &Isometry3<f64>) -> f64 + Sync,
) -> Vec<(f64, Isometry3<f64>, &'static str, usize)> {
    const CHUNK: usize = 64;
    if k == 0 {
        return Vec::new();
    }
    let mut order: Vec<usize> = (0..poses.len()).collect();
    order.sort_by(|&a, &b| {
        poses[b]
            .0
            .bound()
            .total_cmp(&poses[a].0.bound())
            .then(a.cmp(&b))
    });
    // (score, view, position)
    let mut done: Vec<(f64, usize, usize)> = Vec::new();
    for chunk in order.chunks(CHUNK) {
        if done.len() >= k {
            done.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
            done.truncate(k);
            let kth = done[k - 1].0;
            if poses[chunk[0]].0.bound() < kth {
                break;
            }
        }
        done.par_extend(chunk.par_iter().map(|&i| {
            let (side, init, _, v) = &poses[i];
            (query_side(side, init), *v, i)
        }));
    }
    done.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    done.truncate(k);
    done.into_iter()
        .map(|(score, v, i)| (score, poses[i].1, poses[i].2, v))
        .collect()
}

/// A coarse pose screened by a short ICP: screening score, the pose, how it was made.
type Screened = (f64, Isometry3<f64>, &'static str);

/// Which screened poses are refined: of each object, the `per_object` best screened poses
/// over all its candidate views (`screened[k]`'s object is `object_of[k]`). Returns, per
/// candidate with at least one pose chosen, its index and those poses, best first, in
/// candidate order.
fn refinement_jobs(
    screened: &[(Candidate, usize, Vec<Screened>)],
    object_of: &[usize],
    per_object: usize,
) -> Vec<(usize, Vec<Screened>)> {
    let mut all: Vec<(usize, usize, usize)> = Vec::new(); // (object, candidate, pose)
    for (k, (_, _, poses)) in screened.iter().enumerate() {
        all.extend((0..poses.len()).map(|j| (object_of[k], k, j)));
    }
    all.sort_by(|a, b| {
        a.0.cmp(&b.0)
            .then(screened[b.1].2[b.2].0.total_cmp(&screened[a.1].2[a.2].0))
            .then(a.1.cmp(&b.1))
            .then(a.2.cmp(&b.2))
    });
    let mut chosen: Vec<Vec<Screened>> = vec![Vec::new(); screened.len()];
    let mut last = usize::MAX;
    let mut taken = 0;
    for (o, k, j) in all {
        if o != last {
            last = o;
            taken = 0;
        }
        if taken < per_object.max(1) {
            taken += 1;
            chosen[k].push(screened[k].2[j]);
        }
    }
    chosen
        .into_iter()
        .enumerate()
        .filter(|(_, poses)| !poses.is_empty())
        .collect()
}

/// One object of the index.
pub struct IndexedObject {
    /// Database id.
    pub id: ObjectId,
    /// Name.
    pub name: String,
    /// Mesh (metres, model frame).
    pub mesh: TriangleMesh,
    samples: OnceLock<Result<SurfaceSamples, String>>,
    surface: OnceLock<Result<ModelSurface, String>>,
}

impl IndexedObject {
    pub(crate) fn new(
        id: ObjectId,
        name: String,
        mesh: TriangleMesh,
        samples: Option<SurfaceSamples>,
    ) -> Self {
        let cell = OnceLock::new();
        if let Some(s) = samples {
            let _ = cell.set(Ok(s));
        }
        Self {
            id,
            name,
            mesh,
            samples: cell,
            surface: OnceLock::new(),
        }
    }

    /// The surface samples (drawn on first use unless the database's index cache held them).
    ///
    /// # Errors
    /// The reason the mesh cannot be sampled (no triangle with area, say).
    pub fn samples(&self) -> Result<&SurfaceSamples, String> {
        self.samples
            .get_or_init(|| SurfaceSamples::of(&self.mesh))
            .as_ref()
            .map_err(Clone::clone)
    }

    /// The prepared surface (built on first use: BVH and about 4,000 samples).
    ///
    /// # Errors
    /// The reason the mesh cannot be indexed (no triangle with area, say).
    pub fn surface(&self) -> Result<&ModelSurface, String> {
        self.surface
            .get_or_init(|| prepare_surface(&self.mesh, self.samples()?))
            .as_ref()
            .map_err(Clone::clone)
    }
}

/// The uniform surface samples verification and ICP use (model frame, metres; outward unit
/// normals), drawn by [`sample_surface`] at a spacing set by the mesh's area.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SurfaceSamples {
    /// About 4,000 samples `[x, y, z, nx, ny, nz]`: the visible-side test of verification.
    pub coarse: Vec<[f64; 6]>,
    /// About 20,000 samples: the point-to-plane ICP target.
    pub dense: Vec<[f64; 6]>,
}

impl SurfaceSamples {
    /// Draws the samples of `mesh` (deterministic: [`SamplingParams`]' fixed seed).
    ///
    /// # Errors
    /// A mesh without area, or the sampler's error, as text.
    pub fn of(mesh: &TriangleMesh) -> Result<Self, String> {
        let area = mesh.area();
        let diameter_m = mesh.bounding_box().map(|b| b.diagonal()).unwrap_or(0.0);
        if !(area > 0.0 && diameter_m > 0.0) {
            return Err("the mesh has no area".into());
        }
        let draw = |count: f64| -> Result<Vec<[f64; 6]>, String> {
            let s = sample_surface(
                mesh,
                &SamplingParams {
                    resolution_m: (area / count).sqrt(),
                    ..Default::default()
                },
            )
            .map_err(|e| e.to_string())?;
            let normals = s.cloud.normals.unwrap_or_default();
            Ok(s.cloud
                .points
                .iter()
                .zip(normals)
                .map(|(p, n)| [p.x, p.y, p.z, n.x, n.y, n.z])
                .collect())
        };
        Ok(Self {
            coarse: draw(4000.0)?,
            dense: draw(20000.0)?,
        })
    }
}

fn split6(v: &[f64; 6]) -> (Point3<f64>, Vector3<f64>) {
    (
        Point3::new(v[0], v[1], v[2]),
        Vector3::new(v[3], v[4], v[5]),
    )
}

fn prepare_surface(mesh: &TriangleMesh, s: &SurfaceSamples) -> Result<ModelSurface, String> {
    let target = IcpTarget::from_mesh(mesh).map_err(|e| e.to_string())?;
    let diameter_m = mesh.bounding_box().map(|b| b.diagonal()).unwrap_or(0.0);
    let (points, normals) = s.dense.iter().map(split6).unzip();
    let dense = PointCloud {
        points,
        normals: Some(normals),
        ..Default::default()
    };
    let icp_target = IcpTarget::from_cloud(&dense).map_err(|e| e.to_string())?;
    Ok(ModelSurface {
        target,
        icp_target,
        samples: s.coarse.iter().map(split6).collect(),
        diameter_m,
    })
}

/// One database view of the index.
pub struct IndexedView {
    /// Index into [`Recognizer::objects`].
    pub object: usize,
    /// Database id.
    pub view: ViewId,
    /// Object pose in the view's sensor frame.
    pub sensor_from_model: Isometry3<f64>,
    /// Spectrum moments.
    pub moments: [f64; 10],
    /// The view's representation.
    pub features: CosmosView,
    signature: OnceLock<Option<ViewSignature>>,
}

impl IndexedView {
    /// Its viewpoint signature (polar histogram, roll alignment; built on first use),
    /// `None` without patches.
    pub fn signature(&self) -> Option<&ViewSignature> {
        self.signature
            .get_or_init(|| {
                // Stored views come from a pinhole: the line of sight runs to the centroid.
                ViewSignature::new(&self.features, &Vector3::from(self.features.centroid))
            })
            .as_ref()
    }
}

/// A view cluster.
pub struct IndexedCluster {
    /// Index into [`Recognizer::objects`].
    pub object: usize,
    /// Moment centroid.
    pub centroid: [f64; 10],
    /// Indices into [`Recognizer::views`].
    pub views: Vec<usize>,
}

/// The in-memory view database.
pub struct Recognizer {
    /// Objects.
    pub objects: Vec<IndexedObject>,
    /// Views.
    pub views: Vec<IndexedView>,
    /// Clusters, as stored.
    pub clusters: Vec<IndexedCluster>,
    /// The retrieval index: the clusters split into leaves of at most
    /// [`IndexParams::leaf_views`] views.
    leaves: Vec<IndexedCluster>,
}

struct Query<'a> {
    feats: &'a CosmosFeatures,
    /// Subsamples for screening hypotheses, for the candidates and for the final
    /// refinement, with normals.
    tiny: PointCloud,
    coarse: PointCloud,
    fine: PointCloud,
    axis: Vector3<f64>,
    centroid: Point3<f64>,
    signature: Option<ViewSignature>,
    spacing_m: f64,
    noise_m: f64,
}

fn subsample(feats: &CosmosFeatures, n: usize) -> PointCloud {
    let g = &feats.grid;
    let idx: Vec<usize> = (0..g.len())
        .filter(|&i| g.valid[i] && feats.normals[i].iter().all(|v| v.is_finite()))
        .collect();
    let step = (idx.len() as f64 / n.max(1) as f64).max(1.0);
    let mut pts = Vec::new();
    let mut nrm = Vec::new();
    let mut k = 0.0;
    while (k as usize) < idx.len() {
        let i = idx[k as usize];
        pts.push(g.points[i]);
        nrm.push(feats.normals[i]);
        k += step;
    }
    let mut c = PointCloud::from_points(pts);
    c.normals = Some(nrm);
    c
}

impl Recognizer {
    /// Loads the index from a model database.
    ///
    /// # Errors
    /// [`RecognizeError::NoViews`] when no view has features, [`RecognizeError::BadFeatures`],
    /// database errors.
    pub fn from_store(store: &impl ModelStore) -> Result<Self, RecognizeError> {
        Self::from_store_with(store, &IndexParams::default())
    }

    /// Loads the index from a model database with the given index parameters.
    ///
    /// # Errors
    /// As [`Recognizer::from_store`]; [`RecognizeError::InvalidParameter`] for
    /// `leaf_views == 0`.
    pub fn from_store_with(
        store: &impl ModelStore,
        index: &IndexParams,
    ) -> Result<Self, RecognizeError> {
        Self::from_rows_with(store, store.cosmos_index()?, index)
    }

    /// [`Recognizer::from_store_with`] of rows already read.
    pub(crate) fn from_rows_with(
        store: &impl ModelStore,
        rows: CosmosIndexRows,
        index: &IndexParams,
    ) -> Result<Self, RecognizeError> {
        if index.leaf_views == 0 {
            return Err(RecognizeError::InvalidParameter {
                name: "leaf_views",
                reason: "a leaf holds at least one view".into(),
            });
        }
        let mut rec = Self::from_rows(store, rows, None)?;
        rec.leaves = rec.split_clusters(index.leaf_views);
        Ok(rec)
    }

    /// The retrieval index's leaves (module docs, [`IndexParams::leaf_views`]).
    pub fn leaves(&self) -> &[IndexedCluster] {
        &self.leaves
    }

    pub(crate) fn set_leaves(&mut self, leaves: Vec<IndexedCluster>) {
        self.leaves = leaves;
    }

    /// Every cluster of more than `leaf_views` views split by bounded complete link on the
    /// views' moments; the cut is the stored clusters' own (0.1), which a stored cluster
    /// meets already, so only the size bound splits.
    fn split_clusters(&self, leaf_views: usize) -> Vec<IndexedCluster> {
        use crate::cluster::complete_link_bounded;
        self.clusters
            .par_iter()
            .flat_map_iter(|c| {
                let items: Vec<[f64; 10]> =
                    c.views.iter().map(|&v| self.views[v].moments).collect();
                let parts = complete_link_bounded(&items, f64::INFINITY, leaf_views);
                let centroids = parts.centroids(&items);
                parts
                    .members
                    .into_iter()
                    .zip(centroids)
                    .map(|(m, centroid)| IndexedCluster {
                        object: c.object,
                        centroid,
                        views: m.into_iter().map(|i| c.views[i]).collect(),
                    })
                    .collect::<Vec<_>>()
            })
            .collect()
    }

    /// The index of `rows`. `decoded`, when given, holds each row's features and each
    /// object's surface samples in row order (the database's index cache,
    /// [`crate::index_cache`]); otherwise the features are parsed from the rows' text.
    pub(crate) fn from_rows(
        store: &impl ModelStore,
        rows: CosmosIndexRows,
        decoded: Option<(Vec<CosmosView>, Vec<Option<SurfaceSamples>>)>,
    ) -> Result<Self, RecognizeError> {
        if rows.views.is_empty() {
            return Err(RecognizeError::NoViews {
                objects: rows.objects_without_views,
            });
        }
        let (mut features, mut samples) = match decoded {
            Some((f, s)) => (Some(f.into_iter()), Some(s.into_iter())),
            None => (None, None),
        };
        let mut objects: Vec<IndexedObject> = Vec::new();
        let mut object_of = Vec::with_capacity(rows.views.len());
        for r in &rows.views {
            let object = match objects.iter().position(|o| o.id == r.object) {
                Some(k) => k,
                None => {
                    objects.push(IndexedObject::new(
                        r.object,
                        r.object_name.clone(),
                        store.mesh(r.object)?,
                        samples.as_mut().and_then(Iterator::next).flatten(),
                    ));
                    objects.len() - 1
                }
            };
            object_of.push(object);
        }
        let decoded: Vec<Option<CosmosView>> = match features.as_mut() {
            Some(f) => f.by_ref().map(Some).collect(),
            None => vec![None; rows.views.len()],
        };
        if decoded.len() != rows.views.len() {
            return Err(RecognizeError::BadFeatures {
                view: rows.views.first().map_or(0, |r| r.view.0),
                detail: format!(
                    "the index cache holds {} views, the database {}",
                    decoded.len(),
                    rows.views.len()
                ),
            });
        }
        // Parsing the stored features is most of the load time (3,739 views: 0.4 s serially
        // through `serde_json::Value`), so it runs in parallel straight from the stored text;
        // viewpoint signatures are built when a view is first examined.
        let views: Vec<(usize, IndexedView)> = rows
            .views
            .into_par_iter()
            .zip(object_of)
            .zip(decoded)
            .map(|((r, object), cached)| {
                let features: CosmosView = match cached {
                    Some(f) => f,
                    None => serde_json::from_str(&r.features).map_err(|e| {
                        RecognizeError::BadFeatures {
                            view: r.view.0,
                            detail: e.to_string(),
                        }
                    })?,
                };
                Ok((
                    r.cluster,
                    IndexedView {
                        object,
                        view: r.view,
                        sensor_from_model: r.sensor_from_model,
                        moments: r.moments,
                        features,
                        signature: OnceLock::new(),
                    },
                ))
            })
            .collect::<Result<_, RecognizeError>>()?;
        let mut clusters: Vec<IndexedCluster> = rows
            .clusters
            .iter()
            .filter_map(|c| {
                let object = objects.iter().position(|o| o.id == c.object)?;
                Some(IndexedCluster {
                    object,
                    centroid: c.centroid,
                    views: Vec::new(),
                })
            })
            .collect();
        let key: Vec<(ObjectId, usize)> = rows
            .clusters
            .iter()
            .filter(|c| objects.iter().any(|o| o.id == c.object))
            .map(|c| (c.object, c.cluster))
            .collect();
        let mut out_views = Vec::with_capacity(views.len());
        for (cluster, v) in views {
            let oid = objects[v.object].id;
            let k = key.iter().position(|&(o, c)| o == oid && c == cluster);
            let idx = out_views.len();
            match k {
                Some(k) => clusters[k].views.push(idx),
                None => clusters.push(IndexedCluster {
                    object: v.object,
                    centroid: v.moments,
                    views: vec![idx],
                }),
            }
            out_views.push(v);
        }
        clusters.retain(|c| !c.views.is_empty());
        Ok(Self {
            objects,
            views: out_views,
            clusters,
            leaves: Vec::new(),
        })
    }

    /// Two-tier retrieval (module docs): the candidate views (indices into
    /// [`Recognizer::views`] with their moment distance, nearest first by object) and the
    /// number of views examined.
    ///
    /// Tier 2 ranks the views of the chosen clusters by moment distance; with a query
    /// `signature`, each object that reaches the candidates also brings its
    /// [`RecognizeParams::signature_views`] examined views most similar in viewpoint
    /// ([`ViewSignature::similarity`]): the spectrum says little about the side a machined
    /// part is seen from, and a coarse pose only converges from a view near the query's.
    pub fn retrieve(
        &self,
        moments: &[f64; 10],
        signature: Option<&ViewSignature>,
        params: &RecognizeParams,
    ) -> (Vec<Retrieved>, usize) {
        use crate::cluster::distance;
        let mut cl: Vec<(f64, usize)> = self
            .leaves
            .iter()
            .enumerate()
            .map(|(k, c)| (distance(moments, &c.centroid), k))
            .collect();
        cl.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        // Tier 1: the nearest clusters, at most `clusters_per_object` of one object, until
        // `clusters` are taken.
        let mut taken = vec![0usize; self.objects.len()];
        let mut chosen = Vec::new();
        for &(_, k) in &cl {
            let o = self.leaves[k].object;
            if taken[o] >= params.clusters_per_object.max(1) {
                continue;
            }
            taken[o] += 1;
            chosen.push(k);
            if chosen.len() >= params.clusters.max(1) {
                break;
            }
        }
        let mut examined = Vec::new();
        for k in chosen {
            for &v in &self.leaves[k].views {
                examined.push((distance(moments, &self.views[v].moments), v));
            }
        }
        let n_examined = examined.len();
        examined.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut per_object = vec![0usize; self.objects.len()];
        let mut out = Vec::new();
        for &(d, v) in &examined {
            let o = self.views[v].object;
            if per_object[o] >= params.views_per_object.max(1) {
                continue;
            }
            per_object[o] += 1;
            out.push(Retrieved {
                view: v,
                spectral_distance: d,
                by_viewpoint: false,
            });
            if out.len() >= params.views.max(1) {
                break;
            }
        }
        if let Some(sq) = signature.filter(|_| params.signature_views > 0) {
            let mut similar: Vec<(f64, f64, usize)> = examined
                .par_iter()
                .filter(|&&(_, v)| {
                    per_object[self.views[v].object] > 0 && !out.iter().any(|u| u.view == v)
                })
                .filter_map(|&(d, v)| {
                    let sv = self.views[v].signature()?;
                    Some((sq.similarity(sv), d, v))
                })
                .collect();
            similar.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.2.cmp(&b.2)));
            let mut extra = vec![0usize; self.objects.len()];
            for (_, d, v) in similar {
                let o = self.views[v].object;
                if extra[o] < params.signature_views {
                    extra[o] += 1;
                    out.push(Retrieved {
                        view: v,
                        spectral_distance: d,
                        by_viewpoint: true,
                    });
                }
            }
        }
        (out, n_examined)
    }

    /// Recognises the object in `image` (one object; its background invalid).
    ///
    /// # Errors
    /// [`RecognizeError::Features`] when the query has too few pixels or no curvature.
    pub fn recognize(
        &self,
        image: &RangeImage,
        params: &RecognizeParams,
    ) -> Result<Recognition, RecognizeError> {
        let t0 = Instant::now();
        let feats = view_features(image, &params.cosmos)?;
        let features_s = t0.elapsed().as_secs_f64();
        let mut r = self.recognize_features(&feats, params);
        r.seconds.features = features_s;
        r.seconds.total = t0.elapsed().as_secs_f64();
        Ok(r)
    }

    /// Recognition from precomputed query features (see [`Recognizer::recognize`]).
    pub fn recognize_features(
        &self,
        feats: &CosmosFeatures,
        params: &RecognizeParams,
    ) -> Recognition {
        let t0 = Instant::now();
        let axis = if matches!(feats.grid.sensor, SensorModel::Orthographic { .. }) {
            Vector3::z()
        } else {
            Vector3::from(feats.view.centroid)
        };
        let signature = ViewSignature::new(&feats.view, &axis);
        let (cands, examined) = self.retrieve(&feats.view.moments, signature.as_ref(), params);
        let retrieval_s = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let q = self.query(feats, params);
        // Stage 1: every candidate's coarse poses (patches or EGI, principal axes, rolls),
        // screened, refined and verified, in parallel.
        let screened: Vec<(Candidate, usize, Vec<Screened>)> = cands
            .par_iter()
            .map(|c| self.screen_candidate(&q, c, params))
            .collect();
        let objects_of: Vec<usize> = screened.iter().map(|s| self.views[s.1].object).collect();
        let jobs = refinement_jobs(&screened, &objects_of, params.refined_per_object);
        let mut verified: Vec<Candidate> = jobs
            .par_iter()
            .map(|(k, poses)| {
                let (cand, view, _) = &screened[*k];
                self.refine_candidate(&q, cand.clone(), *view, poses, params)
            })
            .collect();
        verified.sort_by(|a, b| b.score.total_cmp(&a.score).then(a.view.cmp(&b.view)));
        // Stage 1b: the pose sweep. Real scans' spectra differ from the stored renders'
        // (the Stanford scans: mean shape index 0.81-0.90 against 0.65-0.83 for the stored
        // view nearest in viewpoint, less noise, shadows), so the views they retrieve can be
        // from any side, and an object that verifies only weakly may be the right one at
        // the wrong pose: its every stored view seeds coarse poses.
        let mut swept_views = 0;
        let mut swept: Vec<usize> = Vec::new();
        let mut extra = Vec::new();
        let strong = verified
            .first()
            .is_some_and(|b| b.score >= params.sweep_below);
        for c in verified.iter().filter(|_| !strong) {
            if swept.len() >= params.sweep_objects {
                break;
            }
            let Some(oi) = self.objects.iter().position(|o| o.name == c.object) else {
                continue;
            };
            if swept.contains(&oi) {
                continue;
            }
            swept.push(oi);
            if c.score >= params.sweep_below {
                continue;
            }
            let (cand, n) = self.sweep(&q, oi, params);
            swept_views += n;
            extra.extend(cand);
        }
        verified.extend(extra);
        verified.sort_by(|a, b| b.score.total_cmp(&a.score).then(a.view.cmp(&b.view)));
        // Stage 2: full refinement of the best candidate of each of the top objects.
        let mut finalists: Vec<usize> = Vec::new();
        for (k, c) in verified.iter().enumerate() {
            if c.sensor_from_model.is_some()
                && !finalists.iter().any(|&f| verified[f].object == c.object)
            {
                finalists.push(k);
            }
            if finalists.len() >= params.finalists.max(1) {
                break;
            }
        }
        let refined: Vec<(usize, Option<Refined>)> = finalists
            .par_iter()
            .map(|&k| (k, self.refine(&q, &verified[k], params)))
            .collect();
        for (k, r) in refined {
            if let Some((pose, ver)) = r {
                verified[k].sensor_from_model = Some(pose);
                verified[k].score = ver.score;
                verified[k].verification = Some(ver);
            }
        }
        verified.sort_by(|a, b| b.score.total_cmp(&a.score).then(a.view.cmp(&b.view)));
        let verification_s = t1.elapsed().as_secs_f64();
        let best = verified.first();
        let score = best.map(|c| c.score).unwrap_or(0.0);
        let accepted = best.filter(|c| {
            c.sensor_from_model.is_some() && c.verification.is_some_and(|v| params.accepts(&v))
        });
        let rejection = match (best, accepted) {
            (_, Some(_)) => None,
            (None, _) => Some("no candidate view was retrieved".to_string()),
            (Some(b), None) => match b.verification {
                Some(v) if v.score >= params.accept_score => Some(format!(
                    "best candidate {} explains {:.0} % of the query, under the {:.0} % a \
                     recognised object must explain (score {:.3})",
                    b.object,
                    100.0 * v.query_explained,
                    100.0 * params.min_query_explained,
                    b.score
                )),
                _ => Some(format!(
                    "best candidate {} scored {:.3}, under the acceptance score {:.3}",
                    b.object, b.score, params.accept_score
                )),
            },
        };
        Recognition {
            object: accepted.map(|c| c.object.clone()),
            score,
            sensor_from_model: accepted.and_then(|c| c.sensor_from_model),
            candidates: verified,
            examined_views: examined,
            swept_views,
            database_views: self.views.len(),
            seconds: StageSeconds {
                features: 0.0,
                retrieval: retrieval_s,
                verification: verification_s,
                total: t0.elapsed().as_secs_f64(),
            },
            rejection,
            query: Some(feats.view.clone()),
        }
    }

    /// The prepared surface of the object named `object`, if it exists and can be indexed.
    fn surface_of(&self, object: &str) -> Option<&ModelSurface> {
        self.objects
            .iter()
            .find(|o| o.name == object)?
            .surface()
            .ok()
    }

    /// Verifies a given pose of a named object against a view, exactly as a candidate is
    /// verified (for diagnostics: the score of the true pose of a simulated view, say).
    ///
    /// # Errors
    /// As [`Recognizer::recognize`]; `Ok(None)` for an unknown object.
    pub fn score_pose(
        &self,
        image: &RangeImage,
        object: &str,
        sensor_from_model: &Isometry3<f64>,
        params: &RecognizeParams,
    ) -> Result<Option<Verification>, RecognizeError> {
        let feats = view_features(image, &params.cosmos)?;
        let Some(surface) = self.surface_of(object) else {
            return Ok(None);
        };
        let q = self.query(&feats, params);
        let tol = self.tolerance(&q, surface, params);
        Ok(Some(verify(
            &q.fine.points,
            &q.feats.grid,
            surface,
            sensor_from_model,
            tol,
            1,
        )))
    }

    /// Refines `init` (a coarse `sensor_from_model` of a named object) exactly as a
    /// candidate's coarse pose is refined, and verifies the result (diagnostics: how far a
    /// coarse pose may be off and still converge).
    ///
    /// # Errors
    /// As [`Recognizer::recognize`]; `Ok(None)` for an unknown object or a failed ICP.
    pub fn refine_from(
        &self,
        image: &RangeImage,
        object: &str,
        init: &Isometry3<f64>,
        params: &RecognizeParams,
    ) -> Result<Option<(Isometry3<f64>, Verification)>, RecognizeError> {
        let feats = view_features(image, &params.cosmos)?;
        let Some(surface) = self.surface_of(object) else {
            return Ok(None);
        };
        let q = self.query(&feats, params);
        let tol = self.tolerance(&q, surface, params);
        let gate = 0.1 * surface.diameter_m;
        let Some(p0) = self.icp(&q.tiny, surface, init, gate, 10) else {
            return Ok(None);
        };
        Ok(self.refine_coarse(&q, surface, &p0, gate, tol))
    }

    fn query<'a>(&self, feats: &'a CosmosFeatures, params: &RecognizeParams) -> Query<'a> {
        let centroid = Point3::from(feats.view.centroid);
        let ortho = matches!(feats.grid.sensor, SensorModel::Orthographic { .. });
        let axis = if ortho { Vector3::z() } else { centroid.coords };
        Query {
            feats,
            tiny: subsample(feats, (params.hypothesis_points / 3).max(30)),
            coarse: subsample(feats, params.hypothesis_points),
            fine: subsample(feats, params.refine_points),
            signature: ViewSignature::new(&feats.view, &axis),
            axis,
            centroid,
            spacing_m: feats.view.noise.map(|n| n.spacing_m).unwrap_or(0.0),
            noise_m: feats.view.noise.map(|n| n.sigma_m).unwrap_or(0.0),
        }
    }

    fn tolerance(&self, q: &Query<'_>, surface: &ModelSurface, params: &RecognizeParams) -> f64 {
        (params.tolerance_fraction * surface.diameter_m)
            .max(1.5 * q.spacing_m)
            .max(3.0 * q.noise_m)
    }

    fn icp(
        &self,
        source: &PointCloud,
        surface: &ModelSurface,
        sensor_from_model: &Isometry3<f64>,
        gate: f64,
        iterations: usize,
    ) -> Option<Isometry3<f64>> {
        let params = IcpParams {
            method: IcpMethod::PointToPlane,
            max_correspondence_distance_m: gate,
            max_iterations: iterations,
            multiscale: Multiscale::Off,
            // The normal-compatibility test off: with it, marr's ICP rejected every pair whose
            // normals were known (source normals from the view's curvature fit, target normals
            // of the model samples, both facing the sensor at the true pose) and stopped at
            // the start with rank-deficient normal equations; without it a 30 degree roll
            // error converges on the built-in boxes (measured; to be investigated in
            // marr-register).
            normal_compatibility_rad: None,
            weak_constraint_condition: None,
            ..Default::default()
        };
        let r = register_icp(
            source,
            &surface.icp_target,
            &sensor_from_model.inverse(),
            &params,
        )
        .ok()?;
        r.target_from_source
            .to_homogeneous()
            .iter()
            .all(|v| v.is_finite())
            .then(|| r.target_from_source.inverse())
    }

    /// The coarse poses every view offers (query sensor from view sensor): its `aligned`
    /// rolls ([`crate::viewpoint`]) and its principal axes, labelled `aligned_label` and
    /// `axes_label`.
    fn view_hypotheses(
        &self,
        q: &Query<'_>,
        view: &IndexedView,
        aligned: usize,
        labels: (&'static str, &'static str),
    ) -> Vec<(Isometry3<f64>, &'static str)> {
        let mut hyps = Vec::new();
        if let (Some(sq), Some(sv)) = (&q.signature, view.signature()) {
            for roll in sq.best_rolls(sv, aligned) {
                hyps.push((sq.rolled(sv, roll), labels.0));
            }
        }
        let vc = Point3::from(view.features.centroid);
        for h in pose::principal_axes_hypotheses(
            &view.features.principal_axes,
            &vc,
            &q.feats.view.principal_axes,
            &q.centroid,
        ) {
            hyps.push((h, labels.1));
        }
        hyps
    }

    /// A short ICP of the screening points from `init`, scored loosely (twice the
    /// tolerance, every 4th model sample).
    fn screen(
        &self,
        q: &Query<'_>,
        surface: &ModelSurface,
        init: &Isometry3<f64>,
        gate: f64,
        tol: f64,
    ) -> Option<(f64, Isometry3<f64>)> {
        let p = self.icp(&q.tiny, surface, init, gate, 10)?;
        let ver = verify(&q.tiny.points, &q.feats.grid, surface, &p, 2.0 * tol, 4);
        Some((ver.score, p))
    }

    /// A screened pose refined on the coarse points, first within `gate`, then within 3
    /// tolerances, and verified.
    fn refine_coarse(
        &self,
        q: &Query<'_>,
        surface: &ModelSurface,
        p0: &Isometry3<f64>,
        gate: f64,
        tol: f64,
    ) -> Option<(Isometry3<f64>, Verification)> {
        let p1 = self.icp(&q.coarse, surface, p0, gate, 15)?;
        let p2 = self.icp(&q.coarse, surface, &p1, 3.0 * tol, 15)?;
        let ver = verify(&q.coarse.points, &q.feats.grid, surface, &p2, tol, 1);
        Some((p2, ver))
    }

    /// Patch matching and coarse poses of a retrieved view, each screened by a short ICP;
    /// returns the candidate (not yet verified) and its best
    /// [`RecognizeParams::refined_hypotheses`] screened poses, best first.
    fn screen_candidate(
        &self,
        q: &Query<'_>,
        retrieved: &Retrieved,
        params: &RecognizeParams,
    ) -> (Candidate, usize, Vec<Screened>) {
        let spectral_distance = retrieved.spectral_distance;
        let view = &self.views[retrieved.view];
        let obj = &self.objects[view.object];
        let mut cand = Candidate {
            object: obj.name.clone(),
            view: view.view.0,
            score: 0.0,
            spectral_distance,
            patch_goodness: 0.0,
            coarse: "patches",
            verification: None,
            sensor_from_model: None,
        };
        let Ok(surface) = obj.surface() else {
            return (cand, retrieved.view, Vec::new());
        };
        let m = match_views(&q.feats.view, &view.features, &params.patch_match);
        cand.patch_goodness = m.goodness;
        let mut hyps: Vec<(Isometry3<f64>, &'static str)> = Vec::new();
        match params.coarse {
            CoarseMethod::Patches => {
                if let Some(h) = pose::from_patch_pairs(&m.pairs, view.features.extent_m) {
                    hyps.push((h, "patches"));
                }
            }
            CoarseMethod::Egi => {
                if let Some(h) = crate::egi_pose::from_views(q.feats, &view.features) {
                    hyps.push((h, "egi"));
                }
            }
        }
        let vc = Point3::from(view.features.centroid);
        let ortho = matches!(q.feats.grid.sensor, SensorModel::Orthographic { .. });
        let vaxis = if ortho { Vector3::z() } else { vc.coords };
        // A view retrieved for its viewpoint brings its aligned rolls; the uniform ones are
        // for the spectral candidates, whose viewpoint may be anywhere.
        if !retrieved.by_viewpoint {
            for h in pose::roll_hypotheses(&vc, &vaxis, &q.centroid, &q.axis, params.rolls) {
                hyps.push((h, "roll"));
            }
        }
        hyps.extend(self.view_hypotheses(q, view, params.aligned_rolls, ("aligned", "axes")));
        let tol = self.tolerance(q, surface, params);
        let gate = 0.1 * surface.diameter_m;
        // Screen every hypothesis with a short ICP of a few points, then refine the best few.
        let mut screened: Vec<(f64, Isometry3<f64>, &'static str)> = hyps
            .into_iter()
            .filter_map(|(h, how)| {
                let (score, p) =
                    self.screen(q, surface, &(h * view.sensor_from_model), gate, tol)?;
                Some((score, p, how))
            })
            .collect();
        screened.sort_by(|a, b| b.0.total_cmp(&a.0));
        screened.truncate(params.refined_hypotheses.max(1));
        (cand, retrieved.view, screened)
    }

    /// Refines the screened poses of a candidate (from [`Recognizer::screen_candidate`])
    /// and keeps the best verified one.
    fn refine_candidate(
        &self,
        q: &Query<'_>,
        mut cand: Candidate,
        view: usize,
        screened: &[Screened],
        params: &RecognizeParams,
    ) -> Candidate {
        let obj = &self.objects[self.views[view].object];
        let Ok(surface) = obj.surface() else {
            return cand;
        };
        let tol = self.tolerance(q, surface, params);
        let gate = 0.1 * surface.diameter_m;
        for &(_, p0, how) in screened {
            let Some((p2, ver)) = self.refine_coarse(q, surface, &p0, gate, tol) else {
                continue;
            };
            if ver.score > cand.score {
                cand.score = ver.score;
                cand.coarse = how;
                cand.verification = Some(ver);
                cand.sensor_from_model = Some(p2);
            }
        }
        cand
    }

    /// The pose sweep of object `oi` (stage 1b): every stored view's aligned rolls and
    /// principal-axes poses, screened; the best refined as a candidate's. Returns the
    /// candidate (its `view` the view whose pose won) and the views swept.
    fn sweep(
        &self,
        q: &Query<'_>,
        oi: usize,
        params: &RecognizeParams,
    ) -> (Option<Candidate>, usize) {
        let obj = &self.objects[oi];
        let Ok(surface) = obj.surface() else {
            return (None, 0);
        };
        let views: Vec<usize> = (0..self.views.len())
            .filter(|&v| self.views[v].object == oi)
            .collect();
        let tol = self.tolerance(q, surface, params);
        let gate = 0.1 * surface.diameter_m;
        // Every hypothesis verified as it stands (loose tolerance, few points), the best
        // SWEEP_SCREENED screened by a short ICP, the best of those refined: a verification
        // costs a fraction of an ICP.
        let raw_tol = 0.03 * surface.diameter_m;
        let sides: Vec<(ModelSide, Isometry3<f64>, &'static str, usize)> = views
            .par_iter()
            .flat_map_iter(|&v| {
                let view = &self.views[v];
                let hyps = self.view_hypotheses(
                    q,
                    view,
                    params.aligned_rolls.min(2),
                    ("sweep-aligned", "sweep-axes"),
                );
                hyps.into_iter()
                    .map(|(h, how)| {
                        let init = h * view.sensor_from_model;
                        let side = model_side(&q.feats.grid, surface, &init, raw_tol, 8);
                        (side, init, how, v)
                    })
                    .collect::<Vec<_>>()
            })
            .collect();
        let raw = best_verified(sides, SWEEP_SCREENED, |side, init| {
            with_query_side(*side, &q.tiny.points, surface, init).score
        });
        let mut screened: Vec<(f64, Isometry3<f64>, &'static str, usize)> = raw
            .par_iter()
            .filter_map(|&(_, init, how, v)| {
                let (score, p) = self.screen(q, surface, &init, gate, tol)?;
                Some((score, p, how, v))
            })
            .collect();
        screened.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.3.cmp(&b.3)));
        screened.truncate(2 * params.refined_hypotheses.max(1));
        let refined: Vec<Option<SweptPose>> = screened
            .par_iter()
            .map(|&(_, p0, how, v)| {
                let (p2, ver) = self.refine_coarse(q, surface, &p0, gate, tol)?;
                Some((ver, p2, how, v))
            })
            .collect();
        let best = refined
            .into_iter()
            .flatten()
            .max_by(|a, b| a.0.score.total_cmp(&b.0.score).then(b.3.cmp(&a.3)));
        let cand = best.map(|(ver, pose, how, v)| Candidate {
            object: obj.name.clone(),
            view: self.views[v].view.0,
            score: ver.score,
            spectral_distance: crate::cluster::distance(
                &q.feats.view.moments,
                &self.views[v].moments,
            ),
            patch_goodness: 0.0,
            coarse: how,
            verification: Some(ver),
            sensor_from_model: Some(pose),
        });
        (cand, views.len())
    }

    fn refine(
        &self,
        q: &Query<'_>,
        cand: &Candidate,
        params: &RecognizeParams,
    ) -> Option<(Isometry3<f64>, Verification)> {
        let surface = self.surface_of(&cand.object)?;
        let tol = self.tolerance(q, surface, params);
        let start = cand.sensor_from_model?;
        let p = self.icp(&q.fine, surface, &start, 3.0 * tol, 30)?;
        let p = self.icp(&q.fine, surface, &p, 1.5 * tol, 30)?;
        let ver = verify(&q.fine.points, &q.feats.grid, surface, &p, tol, 1);
        Some((p, ver))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `best_verified` against verifying every pose and sorting (as the sweep did before):
    /// the same k poses in the same order, ties included, on seeded random sides and
    /// query scores.
    #[test]
    fn best_verified_equals_the_brute_force_ranking() {
        let mut seed = 7u64;
        let mut next = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 33) as f64 / (1u64 << 31) as f64
        };
        for trial in 0..40 {
            let n = 1 + (next() * 700.0) as usize;
            let projectable = trial % 7 != 0;
            let poses: Vec<(ModelSide, Isometry3<f64>, &'static str, usize)> = (0..n)
                .map(|i| {
                    let visible = 50;
                    // Coarse values so that ties occur.
                    let explained = (next() * 10.0) as usize * 5;
                    let side = ModelSide {
                        projectable,
                        visible,
                        explained,
                        tolerance_m: 1e-3,
                    };
                    let pose = Isometry3::translation(i as f64, 0.0, 0.0);
                    (side, pose, "h", (next() * 40.0) as usize)
                })
                .collect();
            let q: Vec<f64> = (0..n).map(|_| (next() * 4.0).floor() / 4.0).collect();
            let query_side = |side: &ModelSide, pose: &Isometry3<f64>| {
                let i = pose.translation.vector.x as usize;
                if side.projectable {
                    q[i] * side.fraction()
                } else {
                    q[i]
                }
            };
            let mut brute: Vec<(f64, usize, usize)> = poses
                .iter()
                .enumerate()
                .map(|(i, p)| (query_side(&p.0, &p.1), p.3, i))
                .collect();
            brute.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
            for k in [0, 1, 5, 48, n + 3] {
                let got: Vec<(f64, usize, usize)> = best_verified(poses.clone(), k, query_side)
                    .into_iter()
                    .map(|(s, p, _, v)| (s, v, p.translation.vector.x as usize))
                    .collect();
                let want: Vec<(f64, usize, usize)> = brute.iter().take(k).copied().collect();
                assert_eq!(got, want, "trial {trial}, n {n}, k {k}");
            }
        }
    }

    fn ver(score: f64, query_explained: f64) -> Verification {
        Verification {
            score,
            query_explained,
            model_explained: score / query_explained,
            model_visible: 100,
            tolerance_m: 1e-3,
        }
    }

    /// The measured cases of [`RecognizeParams::min_query_explained`]: the ABC part posed as
    /// the idler riser (0.62, 84 % of the query) is rejected; the lowest correct answers on
    /// the Open3D renders (0.75 at 99.7 %) and a low score that explains everything pass.
    #[test]
    fn acceptance_needs_the_score_and_most_of_the_query_explained() {
        let p = RecognizeParams::default();
        assert!(!p.accepts(&ver(0.624, 0.84)));
        assert!(p.accepts(&ver(0.750, 0.997)));
        assert!(p.accepts(&ver(0.52, 1.0)));
        assert!(!p.accepts(&ver(0.45, 1.0)));
        // Sensors without a projection: the query side is the score.
        assert!(p.accepts(&ver(0.95, f64::NAN)));
    }
}
