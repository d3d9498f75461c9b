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
//! 3. **Merged model**: the union of all views at the final poses, voxel-downsampled, with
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
    /// Iteration cap (default 30).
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
}

/// Neighbours of the boundary test of [`JointParams::reject_boundary`].
pub const BOUNDARY_K: usize = 16;
/// Threshold of the boundary test of [`JointParams::reject_boundary`].
pub const BOUNDARY_OFFSET: f64 = 0.3;

impl Default for JointParams {
    fn default() -> Self {
        Self {
            max_iterations: 30,
            max_correspondence_distance_m: 0.002,
            max_normal_angle_rad: 30f64.to_radians(),
            sample_voxel_m: 0.0015,
            min_pairs: 200,
            min_update_m: 1e-6,
            reject_boundary: true,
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
}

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
                ..GlobalParams::for_voxel(0.003)
            },
            joint: Some(JointParams::default()),
            merge_voxel_m: 0.0005,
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
        if j.max_iterations == 0
            || !(j.max_correspondence_distance_m > 0.0 && j.sample_voxel_m > 0.0)
        {
            return Err(RegisterError::InvalidParameter {
                name: "joint",
                reason: format!("{j:?} needs iterations >= 1 and positive lengths"),
            });
        }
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
            StopReason::Converged | StopReason::MaxIterations => icp.target_from_source,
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
    let sequential = poses.clone();
    let joint = match &params.joint {
        Some(j) => Some(joint_refine(views, &mut poses, j)?),
        None => None,
    };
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
    })
}

/// A point with its unit normal.
type Oriented = (Point3<f64>, Vector3<f64>);

struct JointView {
    /// Voxel subsample used as sources.
    sample: Vec<Oriented>,
    /// Full-resolution points and normals, matched against.
    points: Vec<Point3<f64>>,
    normals: Vec<Vector3<f64>>,
    /// Whether each full-resolution point is on the view's boundary.
    boundary: Vec<bool>,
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

/// One gated pair between views `i` (point `p`, normal `np`) and `j` (point `q`, normal
/// `nq`), all in the views' own frames.
struct Link {
    i: usize,
    j: usize,
    p: Point3<f64>,
    q: Point3<f64>,
    nq: Vector3<f64>,
}

/// Joint point-to-plane refinement of `poses` (`world_from_view`) over all overlapping pairs,
/// view 0 fixed (see the module docs).
///
/// # Errors
/// [`RegisterError::MissingNormals`] for a view without normals, geometry errors for empty
/// views.
pub fn joint_refine(
    views: &[PointCloud],
    poses: &mut [Isometry3<f64>],
    params: &JointParams,
) -> Result<JointReport, RegisterError> {
    let n = views.len();
    if poses.len() != n {
        return Err(RegisterError::InvalidParameter {
            name: "poses",
            reason: format!("{} poses for {n} views", poses.len()),
        });
    }
    let jv: Vec<JointView> = views
        .par_iter()
        .map(|v| {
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
            let full = usable(v)?;
            let sample = usable(&downsample(v, params.sample_voxel_m)?)?;
            let points: Vec<Point3<f64>> = full.iter().map(|x| x.0).collect();
            let normals: Vec<Vector3<f64>> = full.iter().map(|x| x.1).collect();
            let index = KdIndex::build(&points)?;
            let boundary = if params.reject_boundary {
                boundary_flags(&points, &normals, &index)
            } else {
                vec![false; points.len()]
            };
            Ok(JointView {
                sample,
                points,
                normals,
                boundary,
                index,
            })
        })
        .collect::<Result<_, RegisterError>>()?;
    // Centre of the linearisation: centroid of all points at the starting poses.
    let total: usize = jv.iter().map(|v| v.sample.len()).sum();
    let centre = jv
        .iter()
        .zip(poses.iter())
        .fold(Vector3::zeros(), |a, (v, p)| {
            a + v
                .sample
                .iter()
                .fold(Vector3::zeros(), |b, x| b + (p * x.0).coords)
        })
        / total.max(1) as f64;
    let radius = jv
        .iter()
        .zip(poses.iter())
        .flat_map(|(v, p)| {
            v.sample
                .iter()
                .map(move |x| ((p * x.0).coords - centre).norm())
        })
        .fold(0.0f64, f64::max)
        .max(1e-3);
    let gate_sq = params.max_correspondence_distance_m.powi(2);
    let cos_max = params.max_normal_angle_rad.cos();
    let mut rmse_before = f64::NAN;
    let mut rmse_after = f64::NAN;
    let mut overlaps = Vec::new();
    let mut converged = false;
    let mut iterations = 0;
    let dim = 6 * (n - 1);
    for _ in 0..params.max_iterations {
        iterations += 1;
        // Match every ordered pair in parallel.
        let pairs: Vec<(usize, usize)> = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .collect();
        let links: Vec<Vec<Link>> = pairs
            .par_iter()
            .map(|&(i, j)| {
                let j_from_i = poses[j].inverse() * poses[i];
                let mut out = Vec::new();
                for (p, np) in &jv[i].sample {
                    let pj = j_from_i * p;
                    let nb = jv[j].index.nearest(&pj);
                    if nb.dist_sq > gate_sq || jv[j].boundary[nb.index] {
                        continue;
                    }
                    let nq = jv[j].normals[nb.index];
                    if (j_from_i.rotation * np).dot(&nq) < cos_max {
                        continue;
                    }
                    out.push(Link {
                        i,
                        j,
                        p: *p,
                        q: jv[j].points[nb.index],
                        nq,
                    });
                }
                out
            })
            .collect();
        overlaps = links
            .iter()
            .zip(&pairs)
            .filter(|(l, _)| l.len() >= params.min_pairs)
            .map(|(l, &(i, j))| (i, j, l.len()))
            .collect();
        let used: Vec<&Link> = links
            .iter()
            .filter(|l| l.len() >= params.min_pairs)
            .flatten()
            .collect();
        if used.len() < 6 {
            break;
        }
        // Residuals and a robust scale.
        let resid: Vec<f64> = used
            .par_iter()
            .map(|l| {
                let x = poses[l.i] * l.p;
                let y = poses[l.j] * l.q;
                (poses[l.j].rotation * l.nq).dot(&(x - y))
            })
            .collect();
        let rmse = (resid.iter().map(|r| r * r).sum::<f64>() / resid.len() as f64).sqrt();
        if rmse_before.is_nan() {
            rmse_before = rmse;
        }
        let mut abs: Vec<f64> = resid.iter().map(|r| r.abs()).collect();
        abs.sort_unstable_by(f64::total_cmp);
        let mad = abs[abs.len() / 2] * 1.4826;
        let c = (4.685 * mad).max(1e-7);
        // Normal equations, accumulated per link in a fixed order.
        let mut h = DMatrix::<f64>::zeros(dim, dim);
        let mut g = DVector::<f64>::zeros(dim);
        for (l, &r) in used.iter().zip(&resid) {
            let u = r / c;
            if u.abs() >= 1.0 {
                continue;
            }
            let w = (1.0 - u * u).powi(2);
            let x = (poses[l.i] * l.p).coords - centre;
            let y = (poses[l.j] * l.q).coords - centre;
            let nw = poses[l.j].rotation * l.nq;
            let ji = Vector6::new(
                x.cross(&nw).x,
                x.cross(&nw).y,
                x.cross(&nw).z,
                nw.x,
                nw.y,
                nw.z,
            );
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
        // Tikhonov-free solve; a view without overlap makes H singular.
        let Some(chol) = h.clone().cholesky() else {
            return Err(RegisterError::InvalidParameter {
                name: "views",
                reason: "a view overlaps no other view within the joint gate".into(),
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
