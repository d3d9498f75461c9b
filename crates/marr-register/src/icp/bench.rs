//! Point-to-plane ICP against Open3D's `registration_icp`, measured in the same run on the
//! same pair, start, correspondence distance and iteration limit (issue 5 "Speed").
//!
//! The peer runs in a `python3 -c` subprocess (as `marr bench` does); when Open3D cannot be
//! imported the report says so in `peer_note` and carries no ratio. Both timings include
//! building the target's search structure: Open3D builds its k-d tree inside
//! `registration_icp`, marr's timed loop calls [`IcpTarget::from_cloud`] and
//! [`register_icp`], which builds its gate-sized grid on first use. Normal estimation is
//! outside the timed region on both sides: the target's normals (PCA over 20 nearest
//! neighbours on both sides, Open3D's `KDTreeSearchParamKNN(20)`) and, for marr only, the
//! source's normals that the seed's normal-compatibility test needs (point-to-plane
//! itself uses the target's only; Open3D has no such test). `source` and `target` must
//! therefore arrive with their normals, as Open3D's target gets them before its clock
//! starts. On a shared machine the load drifts, so the two sides are
//! measured in [`ROUNDS`] alternating rounds (marr, then Open3D, each best of `repeat`) and
//! each side reports its best over all rounds.

use super::{register_icp, IcpParams, IcpTarget, StopReason};
use crate::RegisterError;
use marr_geom::transform::pose_difference;
use marr_geom::PointCloud;
use nalgebra::{Isometry3, Matrix4};
use std::fmt::Write as _;
use std::path::Path;
use std::process::Command;
use std::time::Instant;

/// Alternating measurement rounds (marr, peer) per comparison.
pub const ROUNDS: usize = 3;

/// Open3D side: reads both files, estimates target normals (k = 20), then times
/// `registration_icp` (point-to-plane) `repeat` times from the given start.
/// Prints one line: `seconds fitness inlier_rmse version m00 m01 ... m33`.
pub const PEER_SCRIPT: &str = r#"
import sys, time
import numpy as np
import open3d as o3d
src_path, tgt_path, gate, iters, repeat = sys.argv[1], sys.argv[2], float(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
init = np.array([float(v) for v in sys.argv[6:22]]).reshape(4, 4)
src = o3d.io.read_point_cloud(src_path)
tgt = o3d.io.read_point_cloud(tgt_path)
tgt.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn=20))
est = o3d.pipelines.registration.TransformationEstimationPointToPlane()
crit = o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=iters)
best = float("inf")
for _ in range(repeat):
    t = time.perf_counter()
    r = o3d.pipelines.registration.registration_icp(src, tgt, gate, init, est, crit)
    best = min(best, time.perf_counter() - t)
m = r.transformation
print(best, r.fitness, r.inlier_rmse, o3d.__version__, " ".join(repr(float(v)) for v in m.reshape(-1)))
"#;

/// One side's figures.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct IcpBenchSide {
    /// Best wall time over the repetitions (seconds).
    pub seconds: f64,
    /// Rotation error of the final pose against the truth (degrees).
    pub rotation_error_deg: f64,
    /// Translation error of the final pose against the truth (millimetres).
    pub translation_error_mm: f64,
    /// Reported inlier RMSE (metres).
    pub rmse_m: f64,
    /// Reported fitness / inlier fraction.
    pub fitness: f64,
}

/// Outcome of [`compare_with_open3d`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct IcpBenchReport {
    /// Source points.
    pub source_points: usize,
    /// Target points.
    pub target_points: usize,
    /// Correspondence gate used by both (metres).
    pub max_correspondence_distance_m: f64,
    /// Iteration limit used by both.
    pub max_iterations: usize,
    /// marr's figures.
    pub marr: IcpBenchSide,
    /// marr's stop reason and iteration count.
    pub marr_stop: String,
    /// Open3D's figures, when it ran.
    pub peer: Option<IcpBenchSide>,
    /// Peer name and version, or why it did not run.
    pub peer_note: String,
    /// Peer time / marr time (> 1: marr is faster).
    pub speedup: Option<f64>,
    /// Rayon threads used by marr.
    pub threads: usize,
}

impl IcpBenchReport {
    /// A human-readable table.
    pub fn table(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "point-to-plane ICP, {} -> {} points, gate {:.1} mm, <= {} iterations, {} threads",
            self.source_points,
            self.target_points,
            self.max_correspondence_distance_m * 1e3,
            self.max_iterations,
            self.threads
        );
        let row = |name: &str, v: &IcpBenchSide| {
            format!(
                "  {name:<14} {:8.4} s   error {:.3} deg / {:.3} mm   rmse {:.3} mm   fitness {:.3}\n",
                v.seconds,
                v.rotation_error_deg,
                v.translation_error_mm,
                v.rmse_m * 1e3,
                v.fitness
            )
        };
        s += &row("marr", &self.marr);
        let _ = writeln!(s, "  marr stop: {}", self.marr_stop);
        match &self.peer {
            Some(p) => s += &row(&self.peer_note, p),
            None => {
                let _ = writeln!(s, "  peer: {}", self.peer_note);
            }
        }
        if let Some(x) = self.speedup {
            let _ = writeln!(s, "  speedup (peer / marr): {x:.2}x");
        }
        s
    }
}

fn errors(pose: &Isometry3<f64>, truth: &Isometry3<f64>) -> (f64, f64) {
    let (a, d) = pose_difference(pose, truth);
    (a.to_degrees(), d * 1e3)
}

/// Runs marr's [`register_icp`] (`params`) and Open3D's `registration_icp` (same files,
/// start, `params.max_correspondence_distance_m` and `params.max_iterations`) in
/// [`ROUNDS`] alternating rounds of `repeat` runs each, and compares the best times and
/// the errors against `truth` (`target_from_source`).
///
/// `source` and `target` must be the contents of `source_path` / `target_path` (the peer
/// reads the files itself); `target` must carry normals.
///
/// # Errors
/// Whatever [`IcpTarget::from_cloud`] or [`register_icp`] return. A missing or failing
/// peer is not an error: it is reported in `peer_note`.
#[allow(clippy::too_many_arguments)]
pub fn compare_with_open3d(
    source: &PointCloud,
    target: &PointCloud,
    source_path: &Path,
    target_path: &Path,
    init: &Isometry3<f64>,
    truth: &Isometry3<f64>,
    params: &IcpParams,
    repeat: usize,
    python: &str,
) -> Result<IcpBenchReport, RegisterError> {
    let mut best = f64::INFINITY;
    let mut last = None;
    let mut peer_runs: Vec<Result<PeerOut, String>> = Vec::new();
    for _ in 0..ROUNDS {
        for _ in 0..repeat.max(1) {
            let t = Instant::now();
            let tgt = IcpTarget::from_cloud(target)?;
            let r = register_icp(source, &tgt, init, params)?;
            best = best.min(t.elapsed().as_secs_f64());
            last = Some(r);
        }
        let run = run_peer(peer_command(
            python,
            source_path,
            target_path,
            init,
            params,
            repeat,
        ));
        let failed = run.is_err();
        peer_runs.push(run);
        if failed {
            break;
        }
    }
    let r = last.ok_or(RegisterError::InvalidParameter {
        name: "repeat",
        reason: "no repetition ran".into(),
    })?;
    let (ra, rt) = errors(&r.target_from_source, truth);
    let marr = IcpBenchSide {
        seconds: best,
        rotation_error_deg: ra,
        translation_error_mm: rt,
        rmse_m: r.rmse_m,
        fitness: r.inlier_fraction,
    };
    let marr_stop = format!(
        "{} after {} iterations",
        match &r.stop_reason {
            StopReason::Degenerate(w) => format!("degenerate ({w})"),
            other => format!("{other:?}"),
        },
        r.iterations
    );
    let peer_best = peer_runs
        .into_iter()
        .try_fold(None, |acc: Option<PeerOut>, run| {
            run.map(|p| match acc {
                Some(a) if a.0 <= p.0 => Some(a),
                _ => Some(p),
            })
        });
    let (peer, peer_note) =
        match peer_best.and_then(|p| p.ok_or_else(|| "peer did not run".to_string())) {
            Ok((secs, fitness, rmse, version, pose)) => {
                let (pa, pt) = errors(&pose, truth);
                (
                    Some(IcpBenchSide {
                        seconds: secs,
                        rotation_error_deg: pa,
                        translation_error_mm: pt,
                        rmse_m: rmse,
                        fitness,
                    }),
                    format!("open3d {version}"),
                )
            }
            Err(e) => (None, e),
        };
    Ok(IcpBenchReport {
        source_points: source.len(),
        target_points: target.len(),
        max_correspondence_distance_m: params.max_correspondence_distance_m,
        max_iterations: params.max_iterations,
        speedup: peer.as_ref().map(|p| p.seconds / best),
        marr,
        marr_stop,
        peer,
        peer_note,
        threads: rayon::current_num_threads(),
    })
}

type PeerOut = (f64, f64, f64, String, Isometry3<f64>);

fn peer_command(
    python: &str,
    source_path: &Path,
    target_path: &Path,
    init: &Isometry3<f64>,
    params: &IcpParams,
    repeat: usize,
) -> Command {
    let m = init.to_homogeneous();
    let mut cmd = Command::new(python);
    cmd.arg("-c")
        .arg(PEER_SCRIPT)
        .arg(source_path)
        .arg(target_path)
        .arg(params.max_correspondence_distance_m.to_string())
        .arg(params.max_iterations.to_string())
        .arg(repeat.max(1).to_string());
    for i in 0..4 {
        for j in 0..4 {
            cmd.arg(format!("{:e}", m[(i, j)]));
        }
    }
    cmd
}

fn run_peer(mut cmd: Command) -> Result<PeerOut, String> {
    let out = cmd
        .output()
        .map_err(|e| format!("could not start the peer: {e}"))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        return Err(format!(
            "Open3D not available ({})",
            err.lines().last().unwrap_or("")
        ));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().last().unwrap_or("");
    let tok: Vec<&str> = line.split_whitespace().collect();
    if tok.len() != 20 {
        return Err(format!(
            "peer printed {} fields, expected 20: {line:?}",
            tok.len()
        ));
    }
    let num = |s: &str| {
        s.parse::<f64>()
            .map_err(|_| format!("peer printed a non-number {s:?}"))
    };
    let mut m = Matrix4::zeros();
    for k in 0..16 {
        m[(k / 4, k % 4)] = num(tok[4 + k])?;
    }
    let pose =
        marr_geom::transform::isometry_from_matrix(&m).ok_or("peer returned a non-rigid matrix")?;
    Ok((
        num(tok[0])?,
        num(tok[1])?,
        num(tok[2])?,
        tok[3].to_string(),
        pose,
    ))
}
