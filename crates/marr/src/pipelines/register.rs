//! `marr register SOURCE TARGET [--method ...] [--init FILE] [--json] [--aligned OUT]`:
//! ICP of one geometry onto another, with poses read and written as 4 x 4 JSON matrices or
//! Stanford `.conf` lines.
//!
//! The source becomes a cloud (range images flatten to their valid pixels, meshes to their
//! vertices). The target stays a mesh for point-to-triangle, otherwise becomes a cloud.
//! Missing normals are estimated (20 nearest neighbours, PCA, facing the file's viewpoint:
//! the same rule on both sides keeps their signs comparable for the normal test).
//!
//! Pose files: JSON is either a bare row-major 4 x 4 array `[[...], [...], [...], [...]]`
//! or an object with a `target_from_source` field holding one (what [`pose_json`] writes);
//! `.conf` is a Stanford file whose first `bmesh` line is `target_from_source`.

use marr_features::normals::{estimate_normals, NormalParams};
use marr_features::FeatureError;
use marr_geom::{PointCloud, TriangleMesh};
use marr_io::conf::{format_conf, read_conf, ConfView, StanfordConf};
use marr_io::{Geometry, IoError};
use marr_register::icp::{register_icp, IcpMethod, IcpParams, IcpResult, IcpTarget, StopReason};
use marr_register::RegisterError;
use nalgebra::{Isometry3, Matrix4};
use serde::Serialize;
use std::path::{Path, PathBuf};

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
    /// A pose file is malformed.
    #[error("pose file {path}: {reason}")]
    Pose {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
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
    /// `converged`, `max-iterations`, `diverged`, `too-few-correspondences` or
    /// `degenerate: <reason>`.
    pub stop_reason: String,
    /// Whether the seed's normal-compatibility test ran.
    pub normal_test_applied: bool,
    /// Per-iteration RMSE (metres).
    pub rmse_history_m: Vec<f64>,
    /// Seconds spent (normals + ICP).
    pub seconds: f64,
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

fn with_normals(mut c: PointCloud) -> Result<PointCloud, FeatureError> {
    if c.normals.is_none() {
        c.normals = Some(estimate_normals(&c, &NormalParams::default())?.normals);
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

/// Row-major 4 x 4 of a pose.
pub fn pose_matrix(pose: &Isometry3<f64>) -> [[f64; 4]; 4] {
    let m = pose.to_homogeneous();
    std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
}

/// Registers `source` onto `target` (see the module docs).
///
/// # Errors
/// [`RegisterPipelineError::Features`] when normals cannot be estimated,
/// [`RegisterPipelineError::Register`] when ICP cannot start (bad parameters, no finite
/// point, point-to-triangle without a mesh target). Non-convergence is in the summary's
/// `stop_reason`, not an error.
pub fn register_geometries(
    source: &Geometry,
    target: &Geometry,
    req: &RegisterRequest,
) -> Result<RegisterOutcome, RegisterPipelineError> {
    let t = std::time::Instant::now();
    let method = req.params.method;
    let target_index = match (method, target) {
        (IcpMethod::PointToTriangle, Geometry::Mesh(m)) => IcpTarget::from_mesh(m)?,
        (IcpMethod::PointToPoint, g) if req.params.normal_compatibility_rad.is_none() => {
            IcpTarget::from_cloud(&to_cloud(g))?
        }
        (_, g) => IcpTarget::from_cloud(&with_normals(to_cloud(g))?)?,
    };
    let src = if req.params.normal_compatibility_rad.is_some() {
        with_normals(to_cloud(source))?
    } else {
        to_cloud(source)
    };
    let init = req.init.unwrap_or_else(Isometry3::identity);
    let result = register_icp(&src, &target_index, &init, &req.params)?;
    let mut aligned = src.clone();
    aligned.transform(&result.target_from_source);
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
            StopReason::Diverged => "diverged".into(),
            StopReason::TooFewCorrespondences => "too-few-correspondences".into(),
            StopReason::Degenerate(r) => format!("degenerate: {r}"),
            other => format!("{other:?}"),
        },
        normal_test_applied: result.normal_test_applied,
        rmse_history_m: result.history.iter().map(|h| h.rmse_m).collect(),
        seconds: t.elapsed().as_secs_f64(),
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

fn pose_err(path: &Path, reason: impl Into<String>) -> RegisterPipelineError {
    RegisterPipelineError::Pose {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Parses a pose from JSON text (a bare 4 x 4 array or `{"target_from_source": ...}`);
/// `path` names it in errors.
///
/// # Errors
/// [`RegisterPipelineError::Pose`] for malformed JSON, a wrong shape, or a matrix that is
/// not a rigid motion (last row not `0 0 0 1`, reflection, singular rotation).
pub fn parse_pose_json(text: &str, path: &Path) -> Result<Isometry3<f64>, RegisterPipelineError> {
    let v: serde_json::Value =
        serde_json::from_str(text).map_err(|e| pose_err(path, format!("not JSON: {e}")))?;
    let m = v.get("target_from_source").unwrap_or(&v);
    let rows = m
        .as_array()
        .filter(|r| r.len() == 4)
        .ok_or_else(|| pose_err(path, "expected a 4 x 4 array of numbers"))?;
    let mut mat = Matrix4::zeros();
    for (i, row) in rows.iter().enumerate() {
        let row = row
            .as_array()
            .filter(|r| r.len() == 4)
            .ok_or_else(|| pose_err(path, format!("row {i} is not 4 numbers")))?;
        for (j, x) in row.iter().enumerate() {
            mat[(i, j)] = x.as_f64().filter(|x| x.is_finite()).ok_or_else(|| {
                pose_err(path, format!("entry ({i}, {j}) is not a finite number"))
            })?;
        }
    }
    // Text matrices carry 6-8 digits: accept rotation blocks orthonormal to 1e-5, then
    // re-orthonormalise; anything farther (a scale, a shear) is not a pose.
    let r = mat.fixed_view::<3, 3>(0, 0).into_owned();
    let off = (r.transpose() * r - nalgebra::Matrix3::identity())
        .abs()
        .max();
    if off.is_nan() || off > 1e-5 {
        return Err(pose_err(
            path,
            format!("the rotation block is not orthonormal (|R^T R - I| = {off:.1e} > 1e-5)"),
        ));
    }
    marr_geom::transform::isometry_from_matrix(&mat)
        .ok_or_else(|| pose_err(path, "the matrix is not a rigid motion"))
}

/// The JSON [`parse_pose_json`] reads back: `{"target_from_source": [[...], ...]}`.
pub fn pose_json(pose: &Isometry3<f64>) -> String {
    serde_json::json!({ "target_from_source": pose_matrix(pose) }).to_string()
}

/// A Stanford `.conf` holding one `bmesh <source_name>` line with `pose`.
pub fn pose_conf(pose: &Isometry3<f64>, source_name: &str) -> String {
    format_conf(&StanfordConf {
        camera: None,
        views: vec![ConfView {
            file: source_name.to_string(),
            world_from_scan: *pose,
        }],
    })
}

/// Reads `--init FILE`: `.conf` (first `bmesh` line) or JSON (anything else).
///
/// # Errors
/// [`RegisterPipelineError::Io`] when the file cannot be read or a `.conf` is malformed,
/// [`RegisterPipelineError::Pose`] for bad JSON or an empty `.conf`.
pub fn read_pose(path: &Path) -> Result<Isometry3<f64>, RegisterPipelineError> {
    let is_conf = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("conf"));
    if is_conf {
        let conf = read_conf(path)?;
        return conf
            .views
            .first()
            .map(|v| v.world_from_scan)
            .ok_or_else(|| pose_err(path, "no bmesh line"));
    }
    let text = std::fs::read_to_string(path).map_err(|source| IoError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_pose_json(&text, path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn pose_json_and_conf_round_trip() {
        let pose = Isometry3::new(Vector3::new(0.01, -0.02, 0.3), Vector3::new(0.1, 0.2, -0.3));
        let p = Path::new("x.json");
        let back = parse_pose_json(&pose_json(&pose), p).unwrap();
        let (a, d) = marr_geom::transform::pose_difference(&pose, &back);
        assert!(
            a < 1e-9 && d < 1e-12,
            "JSON round trip off by {a} rad {d} m"
        );
        let conf =
            marr_io::conf::parse_conf(&pose_conf(&pose, "src.ply"), Path::new("x.conf")).unwrap();
        let (a, d) = marr_geom::transform::pose_difference(&pose, &conf.views[0].world_from_scan);
        assert!(
            a < 1e-6 && d < 1e-6,
            ".conf round trip off by {a} rad {d} m"
        );
        assert!(parse_pose_json("[[1,0,0,0],[0,1,0,0],[0,0,1,0]]", p).is_err());
        assert!(
            parse_pose_json("[[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]", p).is_err(),
            "a scale is not a pose"
        );
        assert!(
            parse_pose_json("[[-1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]", p).is_err(),
            "reflection"
        );
    }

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
}
