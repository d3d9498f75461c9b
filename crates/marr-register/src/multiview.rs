//! Multi-view model building (seed 002 §2.1): views registered one by one against the model
//! built so far, then a joint refinement of all poses over every overlapping pair.
//!
//! [`build_model`] takes views (clouds in their own sensor frames, with normals facing the
//! sensor and, for the visibility test, `viewpoint` = `view_from_sensor`) and optional
//! approximate poses `world_from_view` (a Stanford `.conf`, turntable angles):
//!
//! 1. **Sequential registration.** View 0 defines the world frame (its given pose, or the
//!    identity). Every further view, in order, is registered against the union of the views
//!    already placed, from its given pose or, when it has none, from global alignment
//!    ([`crate::global::register_global`]). Model points not visible from the new view's
//!    sensor — normals facing away from its position at the starting pose (seed §2.1:
//!    "excluding points not visible in it") — are left out of its target.
//! 2. **Joint refinement** (pose-graph style, so errors do not accumulate): for every
//!    ordered pair of views `(i, j)`, points of `i` are matched to their closest point of
//!    `j` within a gate (with compatible normals); all point-to-plane residuals
//!    `n_j · (T_i p - T_j q)` are linearised in the six-parameter increments of every pose
//!    (left perturbation about the model centroid) and solved together as one
//!    `6 (N - 1)` least-squares system with the first view held fixed, iterated with
//!    re-matching until the largest pose update is below [`JointParams::min_update_m`]-
//!    equivalent or the iteration cap (Pulli 1999; Neugebauer 1997 use the same
//!    simultaneous formulation). Tukey weights with a MAD scale reject the remaining outliers.
//!    Which pairs enter matters more than the solver: a pair is used only when its links
//!    are at least [`JointParams::min_overlap_fraction`] of the smaller view's samples
//!    (rim-only overlaps are grazing on both scans and pull the optimum by tenths of a
//!    degree), and each pair's links are weighted by the inverse of its own robust residual
//!    variance ([`PairWeighting::InverseVariance`]). [`evaluate_joint`] gives the same
//!    objective at fixed poses, e.g. to compare a reference alignment with the optimum.
//! 3. **World frame** ([`Gauge`]): registration fixes the views relative to each other and
//!    view 0 held the frame so far; when two or more views came with poses, all poses are
//!    then moved together by the rigid motion that best fits them to those given poses, so
//!    the frame is the sensor set-up's rather than view 0's alone.
//! 4. **Merged model**: the union of all views at the final poses, voxel-downsampled, with
//!    the view index of each point as its label (the most frequent view of its voxel).
//!
//! Written by hand: the 6N normal equations are a few lines over `nalgebra`'s Cholesky.

use crate::global::{register_global, GlobalParams};
use crate::icp::{register_icp, IcpParams, IcpResult, IcpTarget, StopReason};
use crate::RegisterError;
use marr_geom::filters::{voxel_downsample, VoxelParams};
use marr_geom::neighbors::KdIndex;
use marr_geom::PointCloud;
use nalgebra::{
    DMatrix, DVector, Isometry3, Matrix6, Point3, Translation3, UnitQuaternion, Vector3, Vector6,
};
use rayon::prelude::*;

/// Parameters of the joint refinement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointParams {
    /// Iteration cap (default 60). The bunny's 8 and 10 views converge in 7-10 iterations,
    /// but a weakly linked set drifts slowly: without bun090 the refinement needed 37
    /// (and stopped "not converged" at the former cap of 30).
    pub max_iterations: usize,
    /// Correspondence gate (metres, default 0.002: a few times the bunny scans' 0.3 mm
    /// aligned spacing, after sequential ICP has brought views within a millimetre).
    pub max_correspondence_distance_m: f64,
    /// Largest angle between the two normals of a pair (radians, default 30 degrees).
    pub max_normal_angle_rad: f64,
    /// Source points per view used for matching (a voxel subsample; default voxel 0.0015 m).
    pub sample_voxel_m: f64,
    /// Fewest pairs for two views to count as overlapping (default 200).
    pub min_pairs: usize,
    /// Stop when no pose moves by more than this (metres at the model's radius, combining
    /// rotation and translation; default 1e-6).
    pub min_update_m: f64,
    /// Drop pairs whose matched point lies on the boundary of its view (Turk & Levoy 1994:
    /// points beyond a scan's edge otherwise all match its rim; default on). A point is on
    /// the boundary when the centroid of its [`BOUNDARY_K`] nearest neighbours is offset
    /// from it, in its tangent plane, by more than [`BOUNDARY_OFFSET`] times their mean
    /// distance (0 inside a uniform disk, about 0.64 on the edge of a half disk).
    pub reject_boundary: bool,
    /// Extra k-nearest-neighbour rings of boundary points rejected inside the rim (default
    /// 0; only with [`JointParams::reject_boundary`]).
    pub boundary_rings: usize,
    /// Residual of a link (default point-to-plane on the target normal).
    pub objective: JointObjective,
    /// Weight each link by the product of its two points' incidence cosines (normal against
    /// the direction to the view's sensor, from `viewpoint`): grazing samples of a
    /// triangulation scanner are the noisiest (Curless & Levoy 1996). Default off.
    pub incidence_weighting: bool,
    /// Points whose incidence cosine is below this are not used (default 0: only points
    /// facing away from their sensor are dropped).
    pub min_incidence_cos: f64,
    /// How links of different view pairs are weighted against each other (default
    /// [`PairWeighting::InverseVariance`]).
    pub pair_weighting: PairWeighting,
    /// Fewest links of an ordered pair as a fraction of the smaller of the two views'
    /// sample counts for the pair to be used (default 0.1). Small overlaps lie along the
    /// rims of both scans, where range data are grazing: on the Stanford bunny the pairs
    /// below 10 % (bun000-top2, bun090-bun315, bun180-chin, chin-ear_back, ...) fit
    /// `bun.conf` with 0.23-0.44 mm RMS against 0.12-0.17 mm for the others, and their
    /// pairwise optima lie 0.3-0.7 degrees from it. Weaker pairs are still used where they
    /// are the only ones joining the views into one connected set.
    pub min_overlap_fraction: f64,
    /// A fixed Tukey scale (metres) instead of 4.685 times the MAD of the current residuals
    /// (default `None`).
    pub fixed_tukey_c_m: Option<f64>,
}

/// The residual of one link `p` (view `i`) -> `q` (view `j`) in the joint refinement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum JointObjective {
    /// `n_q . (T_i p - T_j q)` with the target normal (Chen & Medioni 1992).
    #[default]
    PointToPlane,
    /// `(n_p + n_q) / |n_p + n_q| . (T_i p - T_j q)`, the symmetric objective
    /// (Rusinkiewicz 2019).
    Symmetric,
}

/// Relative weight of the view pairs in the joint refinement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum PairWeighting {
    /// Every link counts the same: large overlaps dominate.
    PerLink,
    /// Links of a pair with `m` links weigh `1 / sqrt(m)`.
    SqrtBalanced,
    /// Links of a pair weigh `sigma^2 / sigma_pair^2`, with `sigma_pair` the robust (MAD)
    /// scale of the pair's residuals and `sigma` that of all residuals: each pair as a
    /// measurement with its own noise level.
    #[default]
    InverseVariance,
}

impl JointParams {
    /// Checks the parameters.
    ///
    /// # Errors
    /// [`RegisterError::InvalidParameter`] for a zero iteration cap or non-positive lengths.
    pub fn validate(&self) -> Result<(), RegisterError> {
        let lengths_ok = [self.max_correspondence_distance_m, self.sample_voxel_m]
            .iter()
            .all(|v| v.is_finite() && *v > 0.0);
        let c_ok = self
            .fixed_tukey_c_m
            .is_none_or(|c| c.is_finite() && c > 0.0);
        if self.max_iterations == 0
            || !lengths_ok
            || !c_ok
            || !self.max_normal_angle_rad.is_finite()
            || self.min_incidence_cos.is_nan()
            || !(0.0..=1.0).contains(&self.min_overlap_fraction)
        {
            return Err(RegisterError::InvalidParameter {
                name: "joint",
                reason: format!("{self:?} needs iterations >= 1 and positive finite lengths"),
            });
        }
        Ok(())
    }
}

/// Neighbours of the boundary test of [`JointParams::reject_boundary`].
pub const BOUNDARY_K: usize = 16;
/// Threshold of the boundary test of [`JointParams::reject_boundary`].
pub const BOUNDARY_OFFSET: f64 = 0.3;

impl Default for JointParams {
    fn default() -> Self {
        Self {
            max_iterations: 60,
            max_correspondence_distance_m: 0.002,
            max_normal_angle_rad: 30f64.to_radians(),
            sample_voxel_m: 0.0015,
            min_pairs: 200,
            min_update_m: 1e-6,
            reject_boundary: true,
            boundary_rings: 0,
            objective: JointObjective::PointToPlane,
            incidence_weighting: false,
            min_incidence_cos: 0.0,
            pair_weighting: PairWeighting::InverseVariance,
            fixed_tukey_c_m: None,
            min_overlap_fraction: 0.1,
        }
    }
}

/// Parameters of [`build_model`].
#[derive(Debug, Clone, PartialEq)]
pub struct MultiviewParams {
    /// Voxel size of each view's copy used in the sequential stage, and of the model target
    /// (metres, default 0.001).
    pub register_voxel_m: f64,
    /// ICP of each new view against the model (default point-to-plane, coarse-to-fine gates
    /// 15, 5 and 2 mm).
    pub icp: IcpParams,
    /// Global alignment for views without a starting pose (default voxel 3 mm).
    pub global: GlobalParams,
    /// Joint refinement; `None` skips it.
    pub joint: Option<JointParams>,
    /// Voxel size of the merged model (metres, default 0.0005).
    pub merge_voxel_m: f64,
    /// Which world frame the final poses are expressed in (default [`Gauge::FitGiven`]).
    pub gauge: Gauge,
}

/// The world frame of the result. Registration fixes the views only relative to each
/// other: any rigid motion applied to every pose fits the scans equally well, so one frame
/// has to be chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum Gauge {
    /// The first view keeps the pose it started with (its given pose, or the identity):
    /// the world frame is that view's, and its start error is in every pose.
    FirstView,
    /// When two or more views have given poses, the final poses are moved together by the
    /// one rigid motion `G` that best fits them to those given poses: the least-squares
    /// motion over [`GAUGE_POINTS_PER_VIEW`] points of every posed view, `G T_i p ≈ T_i^0 p`
    /// (Kabsch). The relative poses, the fit and the merged model's shape are unchanged;
    /// the frame is the sensor set-up's (turntable, tracker), estimated from all its poses
    /// instead of trusting one view's alone. With one or no given pose this is
    /// [`Gauge::FirstView`].
    ///
    /// Measured on the 8 shared Stanford bunny scans started at `bun.conf`: worst view
    /// 0.290 deg / 0.434 mm from `bun.conf` in the first-view frame, 0.185 deg / 0.451 mm
    /// in this one (`tests/multiview_bunny.rs`). From starts 3 deg / 3 mm off each, the
    /// frame is the average of eight independent start errors (about 1/sqrt(8) of one).
    #[default]
    FitGiven,
}

impl MultiviewParams {
    /// The defaults with every length multiplied by `factor`: the voxels, the ICP levels'
    /// voxels and gates, the global alignment's voxel, the joint refinement's gate and
    /// sample voxel (angles, counts and fractions unchanged). The defaults are tuned on the
    /// Stanford bunny scans (0.5 mm spacing, 0.1 mm noise); data sampled `factor` times
    /// coarser, such as a depth camera's frames at 1-3 m (3-6 mm spacing), needs them
    /// scaled: with the bunny's 2 mm gates, 3 mm global voxel and 1 mm ICP voxel, two
    /// Redwood depth frames gave FPFH matching over 200,000 points a view, which asked for
    /// 24 GB and was killed.
    pub fn scaled(factor: f64) -> Self {
        use crate::icp::Multiscale;
        let mut p = Self::default();
        p.register_voxel_m *= factor;
        p.merge_voxel_m *= factor;
        p.icp.max_correspondence_distance_m *= factor;
        if let Multiscale::Levels(levels) = &mut p.icp.multiscale {
            for l in levels {
                l.voxel_m *= factor;
                l.max_correspondence_distance_m *= factor;
            }
        }
        if let crate::icp::RobustKernel::Huber(crate::icp::KernelScale::Adaptive {
            min_m, ..
        })
        | crate::icp::RobustKernel::Tukey(crate::icp::KernelScale::Adaptive {
            min_m, ..
        }) = &mut p.icp.robust_kernel
        {
            *min_m *= factor;
        }
        p.global = GlobalParams {
            refine: None,
            ..GlobalParams::for_voxel(BUNNY_GLOBAL_VOXEL_M * factor)
        };
        if let Some(j) = &mut p.joint {
            j.max_correspondence_distance_m *= factor;
            j.sample_voxel_m *= factor;
        }
        p
    }
}

/// The sampling spacing the defaults of [`MultiviewParams`] are tuned for (metres: the
/// Stanford bunny scans' median nearest-neighbour distance, about 0.5 mm).
pub const BUNNY_SPACING_M: f64 = 0.0005;
/// The global alignment voxel of the defaults (metres).
const BUNNY_GLOBAL_VOXEL_M: f64 = 0.003;

/// The start of the error [`joint_refine`] returns when its normal equations are singular;
/// [`build_model`] then keeps the sequential poses and reports why in
/// [`MultiviewResult::joint_skipped`].
pub const JOINT_SINGULAR: &str = "the joint normal equations are singular";

/// Points per view (evenly strided) in the fit of [`Gauge::FitGiven`].
pub const GAUGE_POINTS_PER_VIEW: usize = 2000;

impl Default for MultiviewParams {
    fn default() -> Self {
        use crate::icp::{Multiscale, ScaleLevel};
        Self {
            register_voxel_m: 0.001,
            icp: IcpParams {
                max_correspondence_distance_m: 0.002,
                relative_error_stop: 1e-4,
                multiscale: Multiscale::Levels(vec![
                    ScaleLevel {
                        voxel_m: 0.002,
                        max_correspondence_distance_m: 0.015,
                        max_iterations: 30,
                    },
                    ScaleLevel {
                        voxel_m: 0.0,
                        max_correspondence_distance_m: 0.005,
                        max_iterations: 30,
                    },
                    ScaleLevel {
                        voxel_m: 0.0,
                        max_correspondence_distance_m: 0.002,
                        max_iterations: 30,
                    },
                ]),
                ..Default::default()
            },
            global: GlobalParams {
                refine: None,
                ..GlobalParams::for_voxel(BUNNY_GLOBAL_VOXEL_M)
            },
            joint: Some(JointParams::default()),
            merge_voxel_m: 0.0005,
            gauge: Gauge::FitGiven,
        }
    }
}

/// How a view got its starting pose in the sequential stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum StartSource {
    /// The first view: defines the world frame.
    Anchor,
    /// The caller's approximate pose.
    Given,
    /// Global alignment (FPFH + RANSAC) against the model.
    Global,
}

/// The sequential registration of one view.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewReport {
    /// Where the starting pose came from.
    pub start: StartSource,
    /// Model points in its target after the visibility test.
    pub visible_model_points: usize,
    /// The ICP against the model (`None` for the anchor).
    pub icp: Option<IcpResult>,
}

/// Diagnostics of the joint refinement.
#[derive(Debug, Clone, PartialEq)]
pub struct JointReport {
    /// Iterations run.
    pub iterations: usize,
    /// RMS point-to-plane residual of the gated pairs before the first iteration (metres).
    pub rmse_before_m: f64,
    /// The same after the last update (metres).
    pub rmse_after_m: f64,
    /// Overlapping ordered pairs `(i, j, pairs)` at the last iteration.
    pub overlaps: Vec<(usize, usize, usize)>,
    /// Whether the updates fell below [`JointParams::min_update_m`].
    pub converged: bool,
}

/// Output of [`build_model`].
#[derive(Debug, Clone, PartialEq)]
pub struct MultiviewResult {
    /// Final pose of every view: `p_in_world = world_from_view[i] * p_in_view_i`.
    pub world_from_view: Vec<Isometry3<f64>>,
    /// Poses after the sequential stage (before the joint refinement).
    pub sequential_world_from_view: Vec<Isometry3<f64>>,
    /// The merged model in the world frame; `labels` holds the view index.
    pub model: PointCloud,
    /// Per-view sequential reports.
    pub views: Vec<ViewReport>,
    /// The joint refinement, when it ran.
    pub joint: Option<JointReport>,
    /// Why the joint refinement was skipped and the sequential poses kept (its normal
    /// equations were singular), when it was.
    pub joint_skipped: Option<String>,
    /// The motion `G` of [`Gauge::FitGiven`] applied to every pose after registration
    /// (sequential and final poses alike: both are in the same world frame); `None` when
    /// the first view's frame was kept.
    pub gauge_correction: Option<Isometry3<f64>>,
}

fn transform_cloud(c: &PointCloud, pose: &Isometry3<f64>) -> PointCloud {
    let mut out = c.clone();
    for p in &mut out.points {
        *p = pose * *p;
    }
    if let Some(ns) = &mut out.normals {
        for n in ns {
            *n = pose.rotation * *n;
        }
    }
    out.viewpoint = c.viewpoint.map(|v| pose * v);
    out
}

fn downsample(c: &PointCloud, voxel: f64) -> Result<PointCloud, RegisterError> {
    Ok(voxel_downsample(
        c,
        &VoxelParams {
            voxel_size_m: voxel,
            ..Default::default()
        },
    )?)
}

fn concat(parts: &[PointCloud]) -> PointCloud {
    let mut out = PointCloud::default();
    let mut normals = Vec::new();
    let mut labels = Vec::new();
    for c in parts {
        out.points.extend_from_slice(&c.points);
        match &c.normals {
            Some(n) => normals.extend_from_slice(n),
            None => normals.extend(std::iter::repeat_n(
                Vector3::new(f64::NAN, f64::NAN, f64::NAN),
                c.len(),
            )),
        }
        match &c.labels {
            Some(l) => labels.extend_from_slice(l),
            None => labels.extend(std::iter::repeat_n(0, c.len())),
        }
    }
    out.normals = Some(normals);
    out.labels = Some(labels);
    out
}

/// Builds one model from several views (see the module docs). `initial[i]` is an
/// approximate `world_from_view` for view `i` or `None` (an empty slice means none given).
/// Every view needs normals; `viewpoint` (the sensor pose in the view's frame) enables the
/// visibility test.
///
/// # Errors
/// [`RegisterError::NotEnoughPoints`] for fewer than two views,
/// [`RegisterError::MissingNormals`] for a view without normals,
/// [`RegisterError::InvalidParameter`] for mismatched `initial` or bad parameters, and the
/// errors of ICP and global alignment.
pub fn build_model(
    views: &[PointCloud],
    initial: &[Option<Isometry3<f64>>],
    params: &MultiviewParams,
) -> Result<MultiviewResult, RegisterError> {
    if views.len() < 2 {
        return Err(RegisterError::NotEnoughPoints {
            what: "multi-view model building (views)",
            need: 2,
            got: views.len(),
        });
    }
    if !initial.is_empty() && initial.len() != views.len() {
        return Err(RegisterError::InvalidParameter {
            name: "initial",
            reason: format!("{} poses for {} views", initial.len(), views.len()),
        });
    }
    for (name, v) in [
        ("register_voxel_m", params.register_voxel_m),
        ("merge_voxel_m", params.merge_voxel_m),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(RegisterError::InvalidParameter {
                name,
                reason: format!("{v} m is not a positive finite length"),
            });
        }
    }
    params.icp.validate()?;
    if let Some(j) = &params.joint {
        j.validate()?;
    }
    for v in views {
        v.validate()?;
        if v.normals.is_none() {
            return Err(RegisterError::MissingNormals {
                what: "view",
                method: "multi-view model building",
            });
        }
    }
    let given = |i: usize| initial.get(i).copied().flatten();
    // Working copies, labelled by view.
    let small: Vec<PointCloud> = views
        .par_iter()
        .enumerate()
        .map(|(i, v)| {
            let mut c = v.clone();
            c.labels = Some(vec![i as u32; c.len()]);
            downsample(&c, params.register_voxel_m)
        })
        .collect::<Result<_, _>>()?;
    let anchor = given(0).unwrap_or_else(Isometry3::identity);
    let mut poses = vec![anchor; views.len()];
    let mut placed = vec![transform_cloud(&small[0], &anchor)];
    let mut reports = vec![ViewReport {
        start: StartSource::Anchor,
        visible_model_points: 0,
        icp: None,
    }];
    for k in 1..views.len() {
        let model = concat(&placed);
        let (start, init) = match given(k) {
            Some(p) => (StartSource::Given, p),
            None => {
                let r = register_global(&small[k], &model, &params.global)?;
                (StartSource::Global, r.target_from_source)
            }
        };
        // Visibility: keep model points facing the new view's sensor at its starting pose.
        let target = match small[k].viewpoint {
            Some(vp) => {
                let sensor = (init * vp).translation.vector;
                let keep: Vec<usize> = (0..model.len())
                    .filter(|&i| {
                        let n = model.normals.as_ref().map(|n| n[i]);
                        n.is_some_and(|n| n.dot(&(sensor - model.points[i].coords)) > 0.0)
                    })
                    .collect();
                model.select(&keep)
            }
            None => model,
        };
        let visible = target.len();
        let icp = register_icp(
            &small[k],
            &IcpTarget::from_cloud(&target)?,
            &init,
            &params.icp,
        )?;
        let pose = match icp.stop_reason {
            // Stopped before settling (cap, rising at the cap): still the best estimate.
            StopReason::Converged | StopReason::MaxIterations | StopReason::ErrorRising => {
                icp.target_from_source
            }
            _ => init,
        };
        poses[k] = pose;
        placed.push(transform_cloud(&small[k], &pose));
        reports.push(ViewReport {
            start,
            visible_model_points: visible,
            icp: Some(icp),
        });
    }
    let mut sequential = poses.clone();
    let mut joint_skipped = None;
    let joint = match &params.joint {
        Some(j) => match joint_refine(views, &mut poses, j) {
            Ok(r) => Some(r),
            Err(RegisterError::InvalidParameter { reason, .. })
                if reason.starts_with(JOINT_SINGULAR) =>
            {
                poses.clone_from(&sequential);
                joint_skipped = Some(reason);
                None
            }
            Err(e) => return Err(e),
        },
        None => None,
    };
    let gauge_correction = match params.gauge {
        Gauge::FitGiven => fit_gauge(views, &poses, initial),
        _ => None,
    };
    if let Some(g) = gauge_correction {
        for p in poses.iter_mut().chain(sequential.iter_mut()) {
            *p = g * *p;
        }
    }
    let merged: Vec<PointCloud> = views
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let mut c = transform_cloud(v, &poses[i]);
            c.labels = Some(vec![i as u32; c.len()]);
            c.viewpoint = None;
            c.pixel_of_point = None;
            c.colors = None;
            c.scalars.clear();
            c
        })
        .collect();
    let model = downsample(&concat(&merged), params.merge_voxel_m)?;
    Ok(MultiviewResult {
        world_from_view: poses,
        sequential_world_from_view: sequential,
        model,
        views: reports,
        joint,
        joint_skipped,
        gauge_correction,
    })
}

/// The motion of [`Gauge::FitGiven`]: `G` minimising `sum |G T_i p - T_i^0 p|^2` over
/// [`GAUGE_POINTS_PER_VIEW`] finite points of every view `i` with a given pose `T_i^0`
/// (equal weight per view). `None` with fewer than two given poses or a degenerate fit.
fn fit_gauge(
    views: &[PointCloud],
    poses: &[Isometry3<f64>],
    initial: &[Option<Isometry3<f64>>],
) -> Option<Isometry3<f64>> {
    let given: Vec<(usize, Isometry3<f64>)> = initial
        .iter()
        .enumerate()
        .filter_map(|(i, p)| p.map(|p| (i, p)))
        .collect();
    if given.len() < 2 {
        return None;
    }
    let (mut src, mut dst) = (Vec::new(), Vec::new());
    for &(i, t0) in &given {
        let finite: Vec<&Point3<f64>> = views[i]
            .points
            .iter()
            .filter(|p| p.coords.iter().all(|c| c.is_finite()))
            .collect();
        let step = finite.len().div_ceil(GAUGE_POINTS_PER_VIEW).max(1);
        for p in finite.into_iter().step_by(step) {
            src.push(poses[i] * p);
            dst.push(t0 * p);
        }
    }
    crate::global::fit_rigid(&src, &dst)
}

/// A point with its unit normal.
type Oriented = (Point3<f64>, Vector3<f64>);

/// A source sample of the joint refinement.
struct Sample {
    p: Point3<f64>,
    n: Vector3<f64>,
    /// Static weight (incidence confidence), 1 when incidence weighting is off.
    w: f64,
}

struct JointView {
    /// Voxel subsample used as sources (boundary and grazing samples already removed).
    sample: Vec<Sample>,
    /// Full-resolution points, normals and static weights, matched against.
    points: Vec<Point3<f64>>,
    normals: Vec<Vector3<f64>>,
    weight: Vec<f64>,
    /// Whether each full-resolution point is rejected as a target (boundary or grazing).
    rejected: Vec<bool>,
    index: KdIndex,
}

/// Boundary flags of [`JointParams::reject_boundary`].
fn boundary_flags(points: &[Point3<f64>], normals: &[Vector3<f64>], index: &KdIndex) -> Vec<bool> {
    points
        .par_iter()
        .zip(normals.par_iter())
        .map_init(Vec::new, |nb, (p, n)| {
            index.knn_into(p, BOUNDARY_K, nb);
            if nb.len() < 4 {
                return true;
            }
            let mut c = Vector3::zeros();
            let mut mean = 0.0;
            for x in nb.iter() {
                let d = points[x.index] - p;
                c += d;
                mean += d.norm();
            }
            let k = (nb.len() - 1) as f64;
            let (c, mean) = (c / k, mean / k);
            let tangential = c - n * n.dot(&c);
            tangential.norm() > BOUNDARY_OFFSET * mean
        })
        .collect()
}

/// Grows `flags` by `rings` k-nearest-neighbour rings (a point is flagged when one of its
/// [`BOUNDARY_K`] neighbours was flagged in the previous ring).
fn dilate_flags(flags: &mut Vec<bool>, points: &[Point3<f64>], index: &KdIndex, rings: usize) {
    for _ in 0..rings {
        let prev = flags.clone();
        *flags = points
            .par_iter()
            .enumerate()
            .map_init(Vec::new, |nb, (i, p)| {
                if prev[i] {
                    return true;
                }
                index.knn_into(p, 8, nb);
                nb.iter().any(|x| prev[x.index])
            })
            .collect();
    }
}

/// Cosine between a point's normal and the direction to its sensor (1 when the view has no
/// viewpoint).
fn incidence_cos(p: &Point3<f64>, n: &Vector3<f64>, sensor: Option<&Vector3<f64>>) -> f64 {
    match sensor {
        Some(s) => {
            let d = s - p.coords;
            let len = d.norm();
            if len > 0.0 {
                n.dot(&d) / len
            } else {
                0.0
            }
        }
        None => 1.0,
    }
}

fn prepare_view(v: &PointCloud, params: &JointParams) -> Result<JointView, RegisterError> {
    let usable = |c: &PointCloud| -> Result<Vec<Oriented>, RegisterError> {
        let normals = c.normals.as_ref().ok_or(RegisterError::MissingNormals {
            what: "view",
            method: "joint refinement",
        })?;
        Ok(c.points
            .iter()
            .zip(normals)
            .filter(|(p, n)| {
                p.coords.iter().chain(n.iter()).all(|c| c.is_finite()) && n.norm() > 0.0
            })
            .map(|(p, n)| (*p, n.normalize()))
            .collect())
    };
    let sensor = v.viewpoint.map(|s| s.translation.vector);
    let full = usable(v)?;
    let points: Vec<Point3<f64>> = full.iter().map(|x| x.0).collect();
    let normals: Vec<Vector3<f64>> = full.iter().map(|x| x.1).collect();
    let index = KdIndex::build(&points)?;
    let mut rejected = if params.reject_boundary {
        boundary_flags(&points, &normals, &index)
    } else {
        vec![false; points.len()]
    };
    if params.reject_boundary && params.boundary_rings > 0 {
        dilate_flags(&mut rejected, &points, &index, params.boundary_rings);
    }
    let cos: Vec<f64> = points
        .iter()
        .zip(&normals)
        .map(|(p, n)| incidence_cos(p, n, sensor.as_ref()))
        .collect();
    for (r, c) in rejected.iter_mut().zip(&cos) {
        if *c < params.min_incidence_cos {
            *r = true;
        }
    }
    let weight: Vec<f64> = cos
        .iter()
        .map(|&c| {
            if params.incidence_weighting {
                c.max(0.0)
            } else {
                1.0
            }
        })
        .collect();
    // Samples: the voxel subsample, each inheriting the flags of its nearest full point.
    let sample = usable(&downsample(v, params.sample_voxel_m)?)?
        .into_iter()
        .filter_map(|(p, n)| {
            let nb = index.nearest(&p);
            (!rejected[nb.index]).then_some(Sample {
                p,
                n,
                w: weight[nb.index],
            })
        })
        .collect();
    Ok(JointView {
        sample,
        points,
        normals,
        weight,
        rejected,
        index,
    })
}

/// One gated pair between a sample `p` (normal `np`) of view `i` and its closest point `q`
/// (normal `nq`) of view `j`, both in their views' own frames.
struct Link {
    i: usize,
    j: usize,
    p: Point3<f64>,
    np: Vector3<f64>,
    q: Point3<f64>,
    nq: Vector3<f64>,
    /// Static weight: the product of the two points' incidence weights.
    w: f64,
}

/// Shared state of the joint refinement over prepared views.
struct JointProblem<'a> {
    jv: &'a [JointView],
    params: &'a JointParams,
}

impl JointProblem<'_> {
    /// All gated links of every ordered pair at `poses`, grouped by ordered pair.
    fn links(&self, poses: &[Isometry3<f64>]) -> Vec<((usize, usize), Vec<Link>)> {
        let n = self.jv.len();
        let gate_sq = self.params.max_correspondence_distance_m.powi(2);
        let cos_max = self.params.max_normal_angle_rad.cos();
        let pairs: Vec<(usize, usize)> = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .collect();
        pairs
            .par_iter()
            .map(|&(i, j)| {
                let j_from_i = poses[j].inverse() * poses[i];
                let (vi, vj) = (&self.jv[i], &self.jv[j]);
                let mut out = Vec::new();
                for s in &vi.sample {
                    let pj = j_from_i * s.p;
                    let nb = vj.index.nearest(&pj);
                    if nb.dist_sq > gate_sq || vj.rejected[nb.index] {
                        continue;
                    }
                    let nq = vj.normals[nb.index];
                    if (j_from_i.rotation * s.n).dot(&nq) < cos_max {
                        continue;
                    }
                    out.push(Link {
                        i,
                        j,
                        p: s.p,
                        np: s.n,
                        q: vj.points[nb.index],
                        nq,
                        w: s.w * vj.weight[nb.index],
                    });
                }
                ((i, j), out)
            })
            .collect()
    }

    /// Which ordered pairs of `groups` are used: those with at least
    /// [`JointParams::min_pairs`] links and [`JointParams::min_overlap_fraction`] of the
    /// smaller view's samples, plus, where those leave the views in several connected
    /// components, the largest weaker pairs (still `min_pairs`) that join them (Kruskal), so
    /// that a sparse set of views is never cut apart by the overlap fraction.
    fn select(&self, groups: &[((usize, usize), Vec<Link>)]) -> Vec<bool> {
        let n = self.jv.len();
        let strong = |i: usize, j: usize, m: usize| {
            let smaller = self.jv[i].sample.len().min(self.jv[j].sample.len()) as f64;
            m >= self.params.min_pairs && m as f64 >= self.params.min_overlap_fraction * smaller
        };
        let mut keep: Vec<bool> = groups
            .iter()
            .map(|((i, j), l)| strong(*i, *j, l.len()))
            .collect();
        let mut parent: Vec<usize> = (0..n).collect();
        fn root(parent: &mut [usize], mut a: usize) -> usize {
            while parent[a] != a {
                parent[a] = parent[parent[a]];
                a = parent[a];
            }
            a
        }
        for (((i, j), _), &k) in groups.iter().zip(&keep) {
            if k {
                let (a, b) = (root(&mut parent, *i), root(&mut parent, *j));
                parent[a] = b;
            }
        }
        let mut weak: Vec<usize> = (0..groups.len())
            .filter(|&g| !keep[g] && groups[g].1.len() >= self.params.min_pairs)
            .collect();
        weak.sort_by_key(|&g| std::cmp::Reverse(groups[g].1.len()));
        for g in weak {
            let (i, j) = groups[g].0;
            let (a, b) = (root(&mut parent, i), root(&mut parent, j));
            if a != b {
                parent[a] = b;
                // Both directions of the joining pair.
                for (h, ((x, y), l)) in groups.iter().enumerate() {
                    if ((*x, *y) == (i, j) || (*x, *y) == (j, i))
                        && l.len() >= self.params.min_pairs
                    {
                        keep[h] = true;
                    }
                }
            }
        }
        keep
    }

    /// World-frame residual normal of a link at `poses`.
    fn normal(&self, l: &Link, poses: &[Isometry3<f64>]) -> Vector3<f64> {
        let nq = poses[l.j].rotation * l.nq;
        match self.params.objective {
            JointObjective::PointToPlane => nq,
            JointObjective::Symmetric => {
                let s = poses[l.i].rotation * l.np + nq;
                let len = s.norm();
                if len > 1e-9 {
                    s / len
                } else {
                    nq
                }
            }
        }
    }
}

/// Evaluation of the joint objective at fixed poses (see [`evaluate_joint`]).
#[derive(Debug, Clone, PartialEq)]
pub struct JointEvaluation {
    /// RMS of the gated point-to-plane (or symmetric) residuals of all overlapping pairs
    /// (metres, unweighted).
    pub rmse_m: f64,
    /// Weighted robust cost: the mean Tukey loss (scale `c` fixed by
    /// [`JointParams::fixed_tukey_c_m`] or the MAD of these residuals) times the static
    /// link weights, divided by the sum of those weights (metres squared). Comparable between
    /// two pose sets only for the same `c`.
    pub robust_cost_m2: f64,
    /// The Tukey scale used (metres).
    pub tukey_c_m: f64,
    /// Gated links counted.
    pub links: usize,
    /// Overlapping ordered pairs `(i, j, links, rms_m)`.
    pub pairs: Vec<(usize, usize, usize, f64)>,
}

fn tukey_rho(r: f64, c: f64) -> f64 {
    let u = r / c;
    if u.abs() >= 1.0 {
        c * c / 6.0
    } else {
        c * c / 6.0 * (1.0 - (1.0 - u * u).powi(3))
    }
}

/// Median absolute residual times 1.4826 (a robust standard deviation).
fn mad_scale(resid: &[f64]) -> f64 {
    let mut abs: Vec<f64> = resid.iter().map(|r| r.abs()).collect();
    if abs.is_empty() {
        return 0.0;
    }
    abs.sort_unstable_by(f64::total_cmp);
    abs[abs.len() / 2] * 1.4826
}

fn check_poses(views: &[PointCloud], poses: &[Isometry3<f64>]) -> Result<(), RegisterError> {
    if poses.len() != views.len() {
        return Err(RegisterError::InvalidParameter {
            name: "poses",
            reason: format!("{} poses for {} views", poses.len(), views.len()),
        });
    }
    Ok(())
}

fn evaluate_prepared(
    prob: &JointProblem<'_>,
    poses: &[Isometry3<f64>],
    tukey_c: Option<f64>,
) -> JointEvaluation {
    let groups = prob.links(poses);
    let keep = prob.select(&groups);
    let mut resid = Vec::new();
    let mut weights = Vec::new();
    let mut pairs = Vec::new();
    for (((i, j), links), _) in groups.iter().zip(&keep).filter(|(_, k)| **k) {
        let mut ss = 0.0;
        for l in links {
            let r = prob
                .normal(l, poses)
                .dot(&(poses[l.i] * l.p - poses[l.j] * l.q));
            ss += r * r;
            resid.push(r);
            weights.push(l.w);
        }
        pairs.push((*i, *j, links.len(), (ss / links.len() as f64).sqrt()));
    }
    let rmse = (resid.iter().map(|r| r * r).sum::<f64>() / resid.len().max(1) as f64).sqrt();
    let c = tukey_c.unwrap_or_else(|| (4.685 * mad_scale(&resid)).max(1e-7));
    let wsum: f64 = weights.iter().sum();
    let cost = resid
        .iter()
        .zip(&weights)
        .map(|(r, w)| w * tukey_rho(*r, c))
        .sum::<f64>()
        / wsum.max(f64::MIN_POSITIVE);
    JointEvaluation {
        rmse_m: if resid.is_empty() { f64::NAN } else { rmse },
        robust_cost_m2: cost,
        tukey_c_m: c,
        links: resid.len(),
        pairs,
    }
}

/// The joint objective of [`joint_refine`] at the given poses, without moving them: for
/// comparing, e.g., a reference alignment (a Stanford `.conf`) with the refinement's optimum
/// on the same correspondences rules.
///
/// # Errors
/// As [`joint_refine`].
pub fn evaluate_joint(
    views: &[PointCloud],
    poses: &[Isometry3<f64>],
    params: &JointParams,
) -> Result<JointEvaluation, RegisterError> {
    check_poses(views, poses)?;
    params.validate()?;
    let jv: Vec<JointView> = views
        .par_iter()
        .map(|v| prepare_view(v, params))
        .collect::<Result<_, _>>()?;
    let prob = JointProblem { jv: &jv, params };
    Ok(evaluate_prepared(&prob, poses, params.fixed_tukey_c_m))
}

/// Joint refinement of `poses` (`world_from_view`) over all overlapping pairs, view 0 fixed
/// (see the module docs).
///
/// # Errors
/// [`RegisterError::MissingNormals`] for a view without normals, geometry errors for empty
/// views, [`RegisterError::InvalidParameter`] for bad parameters or a view that overlaps
/// no other.
pub fn joint_refine(
    views: &[PointCloud],
    poses: &mut [Isometry3<f64>],
    params: &JointParams,
) -> Result<JointReport, RegisterError> {
    check_poses(views, poses)?;
    params.validate()?;
    let n = views.len();
    let jv: Vec<JointView> = views
        .par_iter()
        .map(|v| prepare_view(v, params))
        .collect::<Result<_, _>>()?;
    let prob = JointProblem { jv: &jv, params };
    // Centre of the linearisation: centroid of all samples at the starting poses.
    let total: usize = jv.iter().map(|v| v.sample.len()).sum();
    let centre = jv
        .iter()
        .zip(poses.iter())
        .fold(Vector3::zeros(), |a, (v, p)| {
            a + v
                .sample
                .iter()
                .fold(Vector3::zeros(), |b, x| b + (p * x.p).coords)
        })
        / total.max(1) as f64;
    let radius = jv
        .iter()
        .zip(poses.iter())
        .flat_map(|(v, p)| {
            v.sample
                .iter()
                .map(move |x| ((p * x.p).coords - centre).norm())
        })
        .fold(0.0f64, f64::max)
        .max(1e-3);
    let mut rmse_before = f64::NAN;
    let mut rmse_after = f64::NAN;
    let mut overlaps = Vec::new();
    let mut converged = false;
    let mut iterations = 0;
    let dim = 6 * (n - 1);
    for _ in 0..params.max_iterations {
        iterations += 1;
        let groups = prob.links(poses);
        let keep = prob.select(&groups);
        let groups: Vec<_> = groups
            .into_iter()
            .zip(keep)
            .filter_map(|(g, k)| k.then_some(g))
            .collect();
        overlaps = groups.iter().map(|((i, j), l)| (*i, *j, l.len())).collect();
        // Per-pair robust scales (for inverse-variance pair weights).
        let pair_mad: Vec<f64> = groups
            .iter()
            .map(|(_, l)| {
                let r: Vec<f64> = l
                    .iter()
                    .map(|x| {
                        prob.normal(x, poses)
                            .dot(&(poses[x.i] * x.p - poses[x.j] * x.q))
                    })
                    .collect();
                mad_scale(&r)
            })
            .collect();
        let all_mad = {
            let mut m = pair_mad.clone();
            m.sort_unstable_by(f64::total_cmp);
            m.get(m.len() / 2).copied().unwrap_or(0.0)
        };
        let used: Vec<(&Link, f64)> = groups
            .iter()
            .zip(&pair_mad)
            .flat_map(|((_, l), &mad)| {
                let pw = match params.pair_weighting {
                    PairWeighting::PerLink => 1.0,
                    PairWeighting::SqrtBalanced => 1.0 / (l.len() as f64).sqrt(),
                    PairWeighting::InverseVariance => {
                        if mad > 0.0 {
                            (all_mad / mad).powi(2)
                        } else {
                            1.0
                        }
                    }
                };
                l.iter().map(move |x| (x, pw))
            })
            .collect();
        if used.len() < 6 {
            break;
        }
        // Residuals and a robust scale.
        let resid: Vec<(f64, Vector3<f64>)> = used
            .par_iter()
            .map(|(l, _)| {
                let nw = prob.normal(l, poses);
                (nw.dot(&(poses[l.i] * l.p - poses[l.j] * l.q)), nw)
            })
            .collect();
        let rmse = (resid.iter().map(|r| r.0 * r.0).sum::<f64>() / resid.len() as f64).sqrt();
        if rmse_before.is_nan() {
            rmse_before = rmse;
        }
        let c = params.fixed_tukey_c_m.unwrap_or_else(|| {
            let r: Vec<f64> = resid.iter().map(|r| r.0).collect();
            (4.685 * mad_scale(&r)).max(1e-7)
        });
        // Normal equations, accumulated per link in a fixed order.
        let mut h = DMatrix::<f64>::zeros(dim, dim);
        let mut g = DVector::<f64>::zeros(dim);
        for ((l, pw), &(r, nw)) in used.iter().zip(&resid) {
            let u = r / c;
            if u.abs() >= 1.0 {
                continue;
            }
            let w = (1.0 - u * u).powi(2) * l.w * pw;
            if w <= 0.0 {
                continue;
            }
            let x = (poses[l.i] * l.p).coords - centre;
            let y = (poses[l.j] * l.q).coords - centre;
            let xn = x.cross(&nw);
            let ji = Vector6::new(xn.x, xn.y, xn.z, nw.x, nw.y, nw.z);
            let yn = y.cross(&nw);
            let jj = -Vector6::new(yn.x, yn.y, yn.z, nw.x, nw.y, nw.z);
            let blocks = [(l.i, ji), (l.j, jj)];
            for &(a, ja) in &blocks {
                if a == 0 {
                    continue;
                }
                let oa = 6 * (a - 1);
                for &(b, jb) in &blocks {
                    if b == 0 {
                        continue;
                    }
                    let ob = 6 * (b - 1);
                    let m: Matrix6<f64> = ja * jb.transpose() * w;
                    let mut view = h.view_mut((oa, ob), (6, 6));
                    view += m;
                }
                let mut gv = g.rows_mut(oa, 6);
                gv -= ja * (w * r);
            }
        }
        // No damping: a view without overlap makes H singular.
        let Some(chol) = h.clone().cholesky() else {
            return Err(RegisterError::InvalidParameter {
                name: "views",
                reason: format!(
                    "{JOINT_SINGULAR}: a view has no links within the {:.1} mm joint gate \
                     (after the boundary and normal tests), or its links leave a motion \
                     unconstrained",
                    params.max_correspondence_distance_m * 1e3
                ),
            });
        };
        let delta = chol.solve(&g);
        let mut max_move = 0.0f64;
        for k in 1..n {
            let d = delta.rows(6 * (k - 1), 6);
            let omega = Vector3::new(d[0], d[1], d[2]);
            let v = Vector3::new(d[3], d[4], d[5]);
            let rot = UnitQuaternion::from_scaled_axis(omega);
            // p -> R (p - c) + c + v, applied on the left of the pose.
            let inc = Translation3::from(centre + v) * rot * Translation3::from(-centre);
            poses[k] = inc * poses[k];
            max_move = max_move.max(omega.norm() * radius + v.norm());
        }
        rmse_after = rmse;
        if max_move < params.min_update_m {
            converged = true;
            break;
        }
    }
    Ok(JointReport {
        iterations,
        rmse_before_m: rmse_before,
        rmse_after_m: rmse_after,
        overlaps,
        converged,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// A patch `x0..x1` by `0..0.1` m of the bumpy surface
    /// `z = 0.005 sin(150 x) cos(100 y)` (1 mm grid), analytic normals up, sensor 1 m above.
    fn patch(x0: f64, x1: f64) -> PointCloud {
        let (mut pts, mut nrm) = (Vec::new(), Vec::new());
        let steps = ((x1 - x0) / 0.001).round() as usize;
        for a in 0..=steps {
            for b in 0..=100 {
                let (x, y) = (x0 + a as f64 * 0.001, b as f64 * 0.001);
                let z = 0.005 * (150.0 * x).sin() * (100.0 * y).cos();
                let zx = 0.75 * (150.0 * x).cos() * (100.0 * y).cos();
                let zy = -0.5 * (150.0 * x).sin() * (100.0 * y).sin();
                pts.push(Point3::new(x, y, z));
                nrm.push(Vector3::new(-zx, -zy, 1.0).normalize());
            }
        }
        let mut c = PointCloud::from_points(pts);
        c.normals = Some(nrm);
        c.viewpoint = Some(Isometry3::translation(0.05, 0.05, 1.0));
        c
    }

    #[test]
    fn weak_only_overlap_is_kept_for_connectivity_and_recovers_the_pose() {
        // 0.1 m and 0.098 m patches sharing an 8 mm strip: below the 10 % overlap fraction.
        let views = vec![patch(0.0, 0.1), patch(0.092, 0.19)];
        let truth = Isometry3::identity();
        let start = Isometry3::new(
            Vector3::new(0.0004, -0.0003, 0.0002),
            Vector3::new(0.004, -0.006, 0.005),
        );
        let mut poses = vec![truth, start];
        let params = JointParams::default();
        let r = joint_refine(&views, &mut poses, &params).unwrap();
        assert!(!r.overlaps.is_empty(), "the weak pair joins the two views");
        let (a, d) = marr_geom::transform::pose_difference(&poses[1], &truth);
        // Measured 0.012 deg / 0.026 mm (a 1 mm grid on bumps of 0.1 mm^-1 curvature).
        assert!(
            a.to_degrees() < 0.03 && d < 5e-5,
            "recovered within {:.4} deg / {:.4} mm, bound 0.03 deg / 0.05 mm ({r:?})",
            a.to_degrees(),
            d * 1e3
        );
        // At the truth only the curvature offset of the voxel-centroid samples remains
        // (measured 0.015 mm).
        let e = evaluate_joint(&views, &[truth, truth], &params).unwrap();
        assert!(
            e.rmse_m < 3e-5 && e.pairs.len() == 2,
            "rms at the truth {} m, bound 0.03 mm, pairs {:?}",
            e.rmse_m,
            e.pairs
        );
    }

    #[test]
    fn bad_inputs_are_reported() {
        let views = vec![patch(0.0, 0.05), patch(0.03, 0.08)];
        let id = Isometry3::identity();
        let p = JointParams::default();
        assert!(evaluate_joint(&views, &[id], &p).is_err(), "pose count");
        assert!(joint_refine(&views, &mut [id], &p).is_err(), "pose count");
        for bad in [
            JointParams {
                max_iterations: 0,
                ..p
            },
            JointParams {
                min_overlap_fraction: f64::NAN,
                ..p
            },
            JointParams {
                fixed_tukey_c_m: Some(0.0),
                ..p
            },
            JointParams {
                sample_voxel_m: -1.0,
                ..p
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
            assert!(
                joint_refine(&views, &mut [id, id], &bad).is_err(),
                "{bad:?}"
            );
        }
        // Views far apart: nothing overlaps, the poses are left alone and not converged.
        let far = Isometry3::translation(1.0, 0.0, 0.0);
        let mut poses = [id, far];
        let r = joint_refine(&views, &mut poses, &p).unwrap();
        assert!(!r.converged && r.overlaps.is_empty(), "{r:?}");
        assert_eq!(poses[1], far);
    }
}
