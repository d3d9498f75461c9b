//! `marr register SOURCE TARGET [--method ...] [--init FILE] [--json] [--aligned OUT]`:
//! ICP of one geometry onto another, with poses read and written as 4 x 4 JSON matrices or
//! Stanford `.conf` lines.
//!
//! The source becomes a cloud (range images flatten to their valid pixels, meshes to their
//! vertices). The target stays a mesh for point-to-triangle, a range image (organised scan)
//! is triangulated over its pixel grid for it ([`range_target_mesh`]: within
//! [`RANGE_TARGET_TOLERANCE_M`] of every pixel, no triangle across a depth jump); otherwise
//! the target becomes a cloud.
//! Missing normals are estimated (20 nearest neighbours, PCA, facing the file's viewpoint:
//! the same rule on both sides keeps their signs comparable for the normal test).
//!
//! Pose files: JSON is either a bare row-major 4 x 4 array `[[...], [...], [...], [...]]`
//! or an object with a `target_from_source` field holding one (what [`pose_json`] writes);
//! `.conf` is a Stanford file whose first `bmesh` line is `target_from_source`.

use marr_features::normals::{estimate_normals, NormalParams};
use marr_features::orient::orient_toward_sensor;
use marr_features::FeatureError;
use marr_geom::{PointCloud, RangeImage, TriangleMesh};
use marr_io::{Geometry, IoError};
use marr_register::icp::{
    register_icp, IcpMethod, IcpParams, IcpResult, IcpTarget, Stability, StopReason,
};
use marr_register::RegisterError;
use marr_surface::triangulate::{triangulate_range_image, TriangulateParams};
use nalgebra::Isometry3;

pub use marr_io::pose::{
    parse_pose_json, pose_conf, pose_json, pose_matrix, read_init_pose, read_pose,
};
use serde::Serialize;

/// Errors of the register pipeline.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RegisterPipelineError {
    /// Reading or writing a file failed.
    #[error(transparent)]
    Io(#[from] IoError),
    /// ICP could not start.
    #[error(transparent)]
    Register(#[from] RegisterError),
    /// Normal estimation failed.
    #[error(transparent)]
    Features(#[from] FeatureError),
    /// Triangulating a range-image target for point-to-triangle failed.
    #[error("triangulating the range-image target for point-to-triangle ICP: {0}")]
    Surface(#[from] marr_surface::SurfaceError),
}

/// What the caller asked for (the CLI flags).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RegisterRequest {
    /// ICP parameters (`method` from `--method`).
    pub params: IcpParams,
    /// Starting `target_from_source` (`--init FILE`); identity when `None`.
    pub init: Option<Isometry3<f64>>,
}

/// The JSON of `marr register --json`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RegisterSummary {
    /// `point-to-point`, `point-to-plane` or `point-to-triangle`.
    pub method: String,
    /// Finite source points.
    pub source_points: usize,
    /// Result pose, row-major 4 x 4 (`p_in_target = M * p_in_source`).
    pub target_from_source: [[f64; 4]; 4],
    /// Final RMSE (metres) of pairs within the final gate.
    pub rmse_m: f64,
    /// Share of source points within the final gate.
    pub inlier_fraction: f64,
    /// Iterations run.
    pub iterations: usize,
    /// `converged`, `max-iterations`, `error-rising`, `diverged`, `too-few-correspondences`
    /// or `degenerate: <reason>`.
    pub stop_reason: String,
    /// Whether the seed's normal-compatibility test ran.
    pub normal_test_applied: bool,
    /// Per-iteration RMSE (metres).
    pub rmse_history_m: Vec<f64>,
    /// Seconds spent (normals + ICP).
    pub seconds: f64,
    /// Why the result must not be used (diverged, no correspondences, degenerate); `None`
    /// when ICP converged or ran out of iterations. `marr register` exits non-zero then.
    pub failure: Option<String>,
    /// Reasons to doubt a result that is not a failure (see [`icp_verdict`]).
    pub warnings: Vec<String>,
    /// Geometric stability of the final pairs (Gelfand et al. 2003; `null` when too few
    /// pairs): `eigenvalues` (6, ascending, largest 1), `eigenvectors` (twists `[ω L; t]`),
    /// `condition` (`λ_min / λ_max`), `min_condition` (the threshold), `weakly_constrained`,
    /// `weakest` and `weak_motions` (`{"kind": "translation", "direction": [x, y, z]}` or
    /// `{"kind": "rotation", "axis": [..], "through": [..] (m), "pitch_m_per_rad": ..}`,
    /// target frame), `pairs`, `centroid` (m), `radius_m` and `normals` (`target`, `source`,
    /// `estimated` or `mixed`). See `marr_register::icp::stability`.
    pub stability: Option<Stability>,
}

/// Below this share of source points within the final gate, a converged pose is reported
/// with a warning: on the Stanford bunny the neighbouring pairs overlap 31-91 % (measured at
/// the bun.conf poses), and QA found poses 15-57 degrees off truth "converged" at 24-28 %.
pub const LOW_INLIER_FRACTION: f64 = 0.3;

/// Failure and warnings for an ICP outcome, for reports and exit codes: diverged, too few
/// correspondences and degenerate systems are failures; hitting the iteration cap (with the
/// error still falling or rising), an inlier fraction below [`LOW_INLIER_FRACTION`] and a
/// weakly constrained pose ([`weak_constraint_warning`]) are warnings. The method is not
/// known here: the advice for a weak pose names point-to-plane conditionally (see
/// [`icp_verdict_for`]).
pub fn icp_verdict(result: &IcpResult) -> (Option<String>, Vec<String>) {
    icp_verdict_for(result, None)
}

/// The warning for a pose the final pairs leave weakly constrained
/// ([`Stability::weakly_constrained`]): it names the weak motions in plain words and what
/// to do (point-to-plane instead of point-to-point when `method` is point-to-point or
/// unknown, more overlap, a region with more shape). `None` when the pose is well
/// constrained or was not analysed.
pub fn weak_constraint_warning(result: &IcpResult, method: Option<IcpMethod>) -> Option<String> {
    let s = result.stability.as_ref().filter(|s| s.weakly_constrained)?;
    let advice = match method {
        Some(IcpMethod::PointToPoint) => {
            "use point-to-plane ICP (--method point-to-plane), which converges along weak \
             directions instead of creeping and refuses an overlap that pins nothing, and "
        }
        Some(_) => "",
        None => "use point-to-plane ICP if this was point-to-point, and ",
    };
    let many = s.weak_motions.len() > 1;
    Some(format!(
        "the pose is weakly constrained by the overlap (geometric stability, Gelfand et al. \
         2003: eigenvalue ratio {:.1e} < {:.0e} over {} pairs): the surfaces can slide along \
         each other by {} {} with almost no change of the error, so the pose along {} is set \
         by noise and the stopping rule, not by the geometry; {advice}register over a larger \
         overlap or a region with more shape (edges, corners, curvature in several \
         directions)",
        s.condition,
        s.min_condition,
        s.pairs,
        if many { "any combination of" } else { "a" },
        s.describe_weak(),
        if many { "them" } else { "it" },
    ))
}

/// [`icp_verdict`] knowing the method (for the advice of [`weak_constraint_warning`]).
pub fn icp_verdict_for(
    result: &IcpResult,
    method: Option<IcpMethod>,
) -> (Option<String>, Vec<String>) {
    let mut warnings = Vec::new();
    let failure = match &result.stop_reason {
        StopReason::Converged => None,
        StopReason::MaxIterations => {
            warnings.push(format!(
                "ICP stopped at the iteration limit ({}) before the pose settled",
                result.iterations
            ));
            None
        }
        StopReason::ErrorRising => {
            warnings.push(format!(
                "ICP stopped at the iteration limit ({}) while the error was rising: the pose \
                 is not at a fixed point",
                result.iterations
            ));
            None
        }
        StopReason::Diverged => Some(
            "ICP diverged: the error grew from the start (the initial pose is too far off)".into(),
        ),
        StopReason::TooFewCorrespondences => Some(
            "ICP found too few correspondences within the gate (no overlap at this start?)".into(),
        ),
        StopReason::Degenerate(r) => Some(format!("ICP system degenerate: {r}")),
        other => Some(format!("ICP stopped: {other:?}")),
    };
    if failure.is_none() && result.inlier_fraction < LOW_INLIER_FRACTION {
        warnings.push(format!(
            "only {:.0} % of the source points lie within the gate of the target: the overlap \
             may be too small or the start too far for a reliable pose",
            100.0 * result.inlier_fraction
        ));
    }
    if failure.is_none() {
        warnings.extend(weak_constraint_warning(result, method));
    }
    (failure, warnings)
}

/// Output of [`register_geometries`].
#[derive(Debug, Clone)]
pub struct RegisterOutcome {
    /// The full ICP result.
    pub result: IcpResult,
    /// The summary for reports.
    pub summary: RegisterSummary,
    /// The source cloud moved into the target frame (`--aligned OUT`).
    pub aligned: PointCloud,
}

/// `c` (the points of `g`) with normals: its own, else estimated; for a range image the
/// estimated ones face its sensor by [`orient_toward_sensor`] (a Cyberware
/// grid looks along -z from far away: facing its frame's origin put the Stanford scans'
/// normals inside the bunny, opposite to the faces of their triangulations).
fn with_normals(g: &Geometry, mut c: PointCloud) -> Result<PointCloud, FeatureError> {
    if c.normals.is_none() {
        let mut normals = estimate_normals(&c, &NormalParams::default())?.normals;
        if let Geometry::Range(r) = g {
            orient_toward_sensor(&c.points, &mut normals, &r.sensor);
        }
        c.normals = Some(normals);
    }
    Ok(c)
}

fn to_cloud(g: &Geometry) -> PointCloud {
    match g {
        Geometry::Cloud(c) => c.clone(),
        Geometry::Range(r) => r.to_cloud(),
        Geometry::Mesh(m) => m.to_cloud(),
    }
}

/// Largest distance (metres, 0.1 mm) of a range-image pixel from the mesh
/// [`range_target_mesh`] builds for point-to-triangle ICP: well below the 0.25 mm / 0.5 mm
/// accuracy ICP reaches on the bunny scans, and about a third of the full grid's triangles
/// (bun000: 0.57 s).
pub const RANGE_TARGET_TOLERANCE_M: f64 = 1e-4;

/// The triangulation of a range image over its pixel grid that point-to-triangle ICP uses
/// as its target (`marr_surface::triangulate::triangulate_range_image` at
/// [`RANGE_TARGET_TOLERANCE_M`], default depth-jump rule: no triangle bridges a jump or a
/// hole).
///
/// # Errors
/// [`RegisterPipelineError::Surface`] when the valid pixels do not span a triangle.
pub fn range_target_mesh(img: &RangeImage) -> Result<TriangleMesh, RegisterPipelineError> {
    let params = TriangulateParams {
        tolerance: RANGE_TARGET_TOLERANCE_M,
        ..Default::default()
    };
    Ok(triangulate_range_image(img, &params)?.mesh)
}

/// Registers `source` onto `target` (see the module docs).
///
/// # Errors
/// [`RegisterPipelineError::Features`] when normals cannot be estimated,
/// [`RegisterPipelineError::Register`] when ICP cannot start (bad parameters, no finite
/// point, point-to-triangle onto a plain cloud), [`RegisterPipelineError::Surface`] when a
/// range-image target cannot be triangulated. Non-convergence is in the summary's
/// `stop_reason`, not an error.
pub fn register_geometries(
    source: &Geometry,
    target: &Geometry,
    req: &RegisterRequest,
) -> Result<RegisterOutcome, RegisterPipelineError> {
    let t = std::time::Instant::now();
    let method = req.params.method;
    // The normal test compares signs: normals from a file (PCL faces them toward the PCD
    // VIEWPOINT) and normals estimated here (toward the viewpoint, else outward by
    // propagation) need not agree. When only one cloud side carries normals, both sides are
    // estimated by the same rule. QA: `marr register moved.ply bun0.pcd` (bun0 with PCL's
    // normals, 3 deg off) rejected every pair: "too few correspondences".
    let cloud_target = !matches!(
        (method, target),
        (
            IcpMethod::PointToTriangle,
            Geometry::Mesh(_) | Geometry::Range(_)
        )
    );
    let src_file = to_cloud(source);
    let mut src_icp = src_file.clone();
    let mut tgt_cloud = to_cloud(target);
    if cloud_target && src_icp.normals.is_some() != tgt_cloud.normals.is_some() {
        src_icp.normals = None;
        tgt_cloud.normals = None;
    }
    let target_index = match (method, target) {
        (IcpMethod::PointToTriangle, Geometry::Mesh(m)) => IcpTarget::from_mesh(m)?,
        (IcpMethod::PointToTriangle, Geometry::Range(r)) => {
            IcpTarget::from_mesh(&range_target_mesh(r)?)?
        }
        (IcpMethod::PointToPoint, _) if req.params.normal_compatibility_rad.is_none() => {
            IcpTarget::from_cloud(&tgt_cloud)?
        }
        (_, _) => IcpTarget::from_cloud(&with_normals(target, tgt_cloud)?)?,
    };
    let src = if req.params.normal_compatibility_rad.is_some() {
        with_normals(source, src_icp)?
    } else {
        src_icp
    };
    let init = req.init.unwrap_or_else(Isometry3::identity);
    let result = register_icp(&src, &target_index, &init, &req.params)?;
    // The moved source keeps the file's own normals.
    let mut aligned = if src_file.normals.is_some() {
        src_file
    } else {
        src.clone()
    };
    aligned.transform(&result.target_from_source);
    let (failure, warnings) = icp_verdict_for(&result, Some(method));
    let summary = RegisterSummary {
        method: method.name().into(),
        source_points: src
            .points
            .iter()
            .filter(|p| p.coords.iter().all(|v| v.is_finite()))
            .count(),
        target_from_source: pose_matrix(&result.target_from_source),
        rmse_m: result.rmse_m,
        inlier_fraction: result.inlier_fraction,
        iterations: result.iterations,
        stop_reason: match &result.stop_reason {
            StopReason::Converged => "converged".into(),
            StopReason::MaxIterations => "max-iterations".into(),
            StopReason::ErrorRising => "error-rising".into(),
            StopReason::Diverged => "diverged".into(),
            StopReason::TooFewCorrespondences => "too-few-correspondences".into(),
            StopReason::Degenerate(r) => format!("degenerate: {r}"),
            other => format!("{other:?}"),
        },
        normal_test_applied: result.normal_test_applied,
        rmse_history_m: result.history.iter().map(|h| h.rmse_m).collect(),
        seconds: t.elapsed().as_secs_f64(),
        failure,
        warnings,
        stability: result.stability.clone(),
    };
    Ok(RegisterOutcome {
        result,
        summary,
        aligned,
    })
}

/// A point-to-triangle request needs the target as a mesh: this says whether `g` is one.
pub fn is_mesh(g: &Geometry) -> Option<&TriangleMesh> {
    match g {
        Geometry::Mesh(m) => Some(m),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix4, Vector3};
    use std::path::Path;

    #[test]
    fn registers_a_moved_copy() {
        let pts: Vec<marr_geom::Point3<f64>> = (0..1600)
            .map(|i| {
                let (x, y) = ((i % 40) as f64 * 0.0025, (i / 40) as f64 * 0.0025);
                marr_geom::Point3::new(
                    x,
                    y,
                    0.02 * (x / 0.03).sin() * (y / 0.05).cos() + 0.5 * y * y,
                )
            })
            .collect();
        let target = PointCloud::from_points(pts);
        let truth = Isometry3::new(
            Vector3::new(0.001, 0.0005, -0.001),
            Vector3::new(0.0, 0.01, 0.02),
        );
        let mut source = target.clone();
        source.transform(&truth.inverse());
        let out = register_geometries(
            &Geometry::Cloud(source),
            &Geometry::Cloud(target),
            &RegisterRequest::default(),
        )
        .unwrap();
        let (a, d) = marr_geom::transform::pose_difference(&out.result.target_from_source, &truth);
        assert_eq!(out.summary.stop_reason, "converged");
        assert!(a < 1e-4 && d < 1e-5, "off by {a} rad {d} m");
    }

    /// A near-plane (curvature radii 1 and 2 m over 0.2 m, sampled on two offset grids,
    /// 3 mm / 0.3 deg apart): point-to-point and point-to-plane both end without a failure
    /// but flagged weakly constrained, with a warning naming the weak motion; only the
    /// point-to-point one suggests point-to-plane.
    #[test]
    fn weakly_constrained_pose_is_a_warning_with_method_specific_advice() {
        let grid = |n: usize, off: f64| -> Vec<marr_geom::Point3<f64>> {
            let step = 0.2 / n as f64;
            (0..n * n)
                .map(|i| {
                    let (x, y) = (
                        ((i % n) as f64 + off) * step - 0.1,
                        ((i / n) as f64 + off) * step - 0.1,
                    );
                    marr_geom::Point3::new(x, y, 1.0 + 0.5 * x * x + 0.25 * y * y)
                })
                .collect()
        };
        let target = PointCloud::from_points(grid(70, 0.0));
        let truth = Isometry3::new(
            Vector3::new(0.002, -0.002, 0.001),
            Vector3::new(0.0, 0.0, 0.3f64.to_radians()),
        );
        let mut source = PointCloud::from_points(grid(50, 0.5));
        source.transform(&truth.inverse());
        for method in [IcpMethod::PointToPoint, IcpMethod::PointToPlane] {
            let req = RegisterRequest {
                params: IcpParams {
                    method,
                    ..Default::default()
                },
                init: None,
            };
            let out = register_geometries(
                &Geometry::Cloud(source.clone()),
                &Geometry::Cloud(target.clone()),
                &req,
            )
            .unwrap();
            let s = out.summary.stability.as_ref().expect("stability analysed");
            assert!(
                s.weakly_constrained,
                "{method:?}: condition {:.2e}",
                s.condition
            );
            assert!(out.summary.failure.is_none(), "{:?}", out.summary.failure);
            let w = out
                .summary
                .warnings
                .iter()
                .find(|w| w.contains("weakly constrained"))
                .unwrap_or_else(|| panic!("{method:?}: {:?}", out.summary.warnings));
            assert!(
                w.contains("translation along") || w.contains("rotation about"),
                "{w}"
            );
            assert_eq!(
                w.contains("--method point-to-plane"),
                method == IcpMethod::PointToPoint,
                "{method:?}: {w}"
            );
        }
    }

    /// QA (2026-12-14): `marr register bun180.ply bun090.ply --method point-to-triangle
    /// --init start.json` from this start (5 deg about the source centroid and 5 mm off
    /// bun.conf) stopped after 2 iterations "converged" 3.24 deg / 4.46 mm from bun.conf:
    /// the gated RMSE paused for one iteration (5.73 -> 3.29 -> 3.29 mm) while the pose was
    /// still moving degrees. Point-to-plane from the same start reaches 0.24 deg / 0.30 mm.
    #[test]
    fn point_to_triangle_does_not_stop_on_an_error_pause_while_moving() {
        let (Some(src), Some(tgt), Some(conf)) = (
            marr_testkit::data_path("stanford-bunny/data/bun180.ply"),
            marr_testkit::data_path("stanford-bunny/data/bun090.ply"),
            marr_testkit::data_path("stanford-bunny/data/bun.conf"),
        ) else {
            return;
        };
        let read = |p: &Path| marr_io::read_path(p, &marr_io::ReadOptions::default()).unwrap();
        let (source, target) = (read(&src).geometry, read(&tgt).geometry);
        let truth = read_init_pose(&conf, &src, &tgt).unwrap();
        #[rustfmt::skip]
        let start = Matrix4::new(
            0.06862712620486866, -0.01088345901684312, 0.9975831104428348, -0.00414728160037574,
            0.04966305646621667, 0.9987380225255182, 0.007479572364163, -0.00428117570517785,
            -0.9964055864895395, 0.04902971243523151, 0.06908102622695786, -0.00776732080752262,
            0.0, 0.0, 0.0, 1.0,
        );
        let init = parse_pose_json(
            &serde_json::to_string(&std::array::from_fn::<[f64; 4], 4, _>(|i| {
                std::array::from_fn(|j| start[(i, j)])
            }))
            .unwrap(),
            Path::new("start.json"),
        )
        .unwrap();
        let req = RegisterRequest {
            params: IcpParams {
                method: IcpMethod::PointToTriangle,
                ..Default::default()
            },
            init: Some(init),
        };
        let out = register_geometries(&source, &target, &req).unwrap();
        let (a, d) = marr_geom::transform::pose_difference(&out.result.target_from_source, &truth);
        let hist: Vec<String> = out
            .result
            .history
            .iter()
            .map(|h| {
                format!(
                    "{:.3} mm / {:.3} deg",
                    h.rmse_m * 1e3,
                    h.delta_rotation_rad.to_degrees()
                )
            })
            .collect();
        println!(
            "{} after {} iterations: {:.3} deg {:.3} mm; {hist:?}",
            out.summary.stop_reason,
            out.result.iterations,
            a.to_degrees(),
            d * 1e3
        );
        assert!(
            out.summary.stop_reason != "converged" || (a.to_degrees() < 0.5 && d < 0.6e-3),
            "point-to-triangle bun180->bun090 reported converged {:.3} deg / {:.3} mm from bun.conf (bound 0.5 deg / 0.6 mm); history {hist:?}",
            a.to_degrees(),
            d * 1e3
        );
    }

    /// QA (2026-12-14): `marr register moved.ply bun0.pcd` with `moved.ply` bun0 rotated 3 deg
    /// about its centroid and shifted 2.2 mm, no normals in it, stopped at 0 iterations "too
    /// few correspondences": bun0.pcd's PCL normals face the origin, the estimated ones face
    /// outward, and the signed normal test rejected every pair.
    #[test]
    fn file_normals_on_one_side_only_do_not_reject_every_pair() {
        let Some(path) = marr_testkit::data_path("pcl-test/bun0.pcd") else {
            return;
        };
        let doc = marr_io::read_path(&path, &marr_io::ReadOptions::default()).unwrap();
        let Geometry::Cloud(target) = doc.geometry else {
            panic!("bun0.pcd is a cloud");
        };
        assert!(target.normals.is_some(), "bun0.pcd carries normals");
        let n = target.len() as f64;
        let c = target.points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n;
        let rot = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 3f64.to_radians());
        let source_from_target = Isometry3::from_parts(
            nalgebra::Translation3::from(c + Vector3::new(0.002, 0.001, 0.0) - rot * c),
            rot,
        );
        let mut source = PointCloud::from_points(target.points.clone());
        source.transform(&source_from_target);
        let out = register_geometries(
            &Geometry::Cloud(source),
            &Geometry::Cloud(target),
            &RegisterRequest::default(),
        )
        .unwrap();
        let (a, d) = marr_geom::transform::pose_difference(
            &out.result.target_from_source,
            &source_from_target.inverse(),
        );
        assert_eq!(out.summary.stop_reason, "converged", "{:?}", out.summary);
        assert!(
            a < 1e-4 && d < 1e-5,
            "bun0 moved 3 deg / 2.2 mm back onto itself: off by {a} rad {d} m (bound 1e-4 rad, 1e-5 m)"
        );
        assert!(out.aligned.normals.is_some());
    }
}
