//! `marr bench global`: FPFH + RANSAC of marr ([`marr::register::global::register_global`])
//! and of Open3D on the same Stanford bunny pair in the same run (moved from the facade's
//! `pipelines::merge`: bench code stays out of the library).

use marr::geom::transform::{isometry_from_matrix, matrix4_from_rows, pose_difference};
use marr::geom::{Isometry3, PointCloud};
use marr::io::Geometry;
use marr::pipelines::merge::{cyberware_viewpoint, truth_from_conf, MergeError};
use marr::register::global::{register_global, GlobalParams};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

/// Open3D's FPFH + RANSAC with the parameters of [`GlobalParams::for_voxel`] (mutual
/// filter, edge-length 0.9 and distance checkers, 100,000 iterations, confidence 0.999);
/// normals face the given viewpoint.
const PEER_GLOBAL: &str = r#"
import sys, time, json
import numpy as np
import open3d as o3d
reg = o3d.pipelines.registration
src_path, tgt_path, voxel, repeat = sys.argv[1], sys.argv[2], float(sys.argv[3]), int(sys.argv[4])
vps = [np.array([float(v) for v in sys.argv[5].split(",")]), np.array([float(v) for v in sys.argv[6].split(",")])]
s0 = o3d.io.read_point_cloud(src_path); t0 = o3d.io.read_point_cloud(tgt_path)
best = float("inf"); T = None; r = None
for _ in range(repeat):
    t = time.perf_counter()
    feats = []
    for c, vp in zip((s0, t0), vps):
        d = c.voxel_down_sample(voxel)
        d.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2*voxel, max_nn=30))
        d.orient_normals_towards_camera_location(vp)
        f = reg.compute_fpfh_feature(d, o3d.geometry.KDTreeSearchParamHybrid(radius=5*voxel, max_nn=100))
        feats.append((d, f))
    dist = 1.5 * voxel
    r = reg.registration_ransac_based_on_feature_matching(
        feats[0][0], feats[1][0], feats[0][1], feats[1][1], True, dist,
        reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(dist)],
        reg.RANSACConvergenceCriteria(100000, 0.999))
    best = min(best, time.perf_counter() - t)
    T = r.transformation
print(json.dumps({"seconds": best, "T": np.asarray(T).tolist(), "fitness": r.fitness, "version": o3d.__version__}))
"#;

/// What [`bench_global`] runs.
#[derive(Debug, Clone, PartialEq)]
pub struct GlobalBenchRequest {
    /// Source file (e.g. `stanford-bunny/data/bun045.ply`).
    pub source: PathBuf,
    /// Target file (e.g. `bun000.ply`).
    pub target: PathBuf,
    /// A Stanford `.conf` naming both files: the ground truth for the errors.
    pub conf: Option<PathBuf>,
    /// Voxel size (metres; 0.003 for the bunny).
    pub voxel_size_m: f64,
    /// Repetitions; the best time counts.
    pub repeat: usize,
    /// Python interpreter for the Open3D peer; `None` skips the peer.
    pub python: Option<String>,
}

/// Outcome of [`bench_global`] (times are best-of-`repeat`, covering downsampling, normals,
/// FPFH, matching and RANSAC; no ICP).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct GlobalBench {
    /// Points of the two files.
    pub points: (usize, usize),
    /// Threads marr used.
    pub threads: usize,
    /// marr's time (seconds).
    pub marr_seconds: f64,
    /// marr's breakdown (seconds) of its best run: features of both clouds, matching,
    /// RANSAC ([`marr::register::global::GlobalTimings`]).
    pub marr_breakdown_s: (f64, f64, f64),
    /// marr's rotation / translation error vs the `.conf` (degrees, mm).
    pub marr_error_deg_mm: Option<(f64, f64)>,
    /// marr's fitness.
    pub marr_fitness: f64,
    /// The peer's name and version, or why it did not run.
    pub peer: String,
    /// The peer's time (seconds).
    pub peer_seconds: Option<f64>,
    /// The peer's errors (degrees, mm).
    pub peer_error_deg_mm: Option<(f64, f64)>,
    /// The peer's fitness.
    pub peer_fitness: Option<f64>,
    /// `peer_seconds / marr_seconds` (above 1: marr is faster).
    pub speedup: Option<f64>,
}

/// FPFH + RANSAC of marr and of Open3D on the same pair in the same run (see
/// [`GlobalBenchRequest`]); the peer runs in a `python3 -c` subprocess and, when it cannot
/// import `open3d`, [`GlobalBench::peer`] says why.
///
/// # Errors
/// The errors of reading and registration; a failing peer is not an error.
pub fn bench_global(req: &GlobalBenchRequest) -> Result<GlobalBench, MergeError> {
    if !(req.voxel_size_m.is_finite() && req.voxel_size_m > 0.0) {
        return Err(MergeError::Request(format!(
            "voxel size {} m is not positive",
            req.voxel_size_m
        )));
    }
    let load = |p: &Path| -> Result<PointCloud, MergeError> {
        let doc = marr::io::read_path(p, &Default::default())?;
        let cyber = cyberware_viewpoint(&doc.geometry);
        let mut c = match doc.geometry {
            Geometry::Cloud(c) => c,
            Geometry::Range(r) => r.to_cloud(),
            Geometry::Mesh(m) => m.to_cloud(),
        };
        if cyber.is_some() {
            c.viewpoint = cyber;
        }
        // Normals are part of the timed work on both sides.
        c.normals = None;
        Ok(c)
    };
    let (src, tgt) = (load(&req.source)?, load(&req.target)?);
    let truth = match &req.conf {
        Some(c) => Some(truth_from_conf(c, &req.source, &req.target)?),
        None => None,
    };
    let params = GlobalParams {
        refine: None,
        ..GlobalParams::for_voxel(req.voxel_size_m)
    };
    let repeat = req.repeat.max(1);
    let mut best = f64::INFINITY;
    let mut result = None;
    for _ in 0..repeat {
        let t0 = Instant::now();
        let r = register_global(&src, &tgt, &params)?;
        let secs = t0.elapsed().as_secs_f64();
        if secs < best {
            best = secs;
            result = Some(r);
        }
    }
    let r = result.ok_or_else(|| MergeError::Request("no repetition ran".into()))?;
    let err = |pose: &Isometry3<f64>| {
        truth.map(|gt| {
            let (a, d) = pose_difference(pose, &gt);
            (a.to_degrees(), d * 1e3)
        })
    };
    let mut out = GlobalBench {
        points: (src.len(), tgt.len()),
        threads: rayon::current_num_threads(),
        marr_seconds: best,
        marr_breakdown_s: (
            r.timings.features_s,
            r.timings.matching_s,
            r.timings.ransac_s,
        ),
        marr_error_deg_mm: err(&r.coarse_target_from_source),
        marr_fitness: r.fitness,
        peer: "not run".into(),
        peer_seconds: None,
        peer_error_deg_mm: None,
        peer_fitness: None,
        speedup: None,
    };
    let Some(python) = &req.python else {
        return Ok(out);
    };
    let vp = |c: &PointCloud| {
        let v = c
            .viewpoint
            .unwrap_or_else(Isometry3::identity)
            .translation
            .vector;
        format!("{},{},{}", v.x, v.y, v.z)
    };
    let run = Command::new(python)
        .arg("-c")
        .arg(PEER_GLOBAL)
        .arg(&req.source)
        .arg(&req.target)
        .arg(req.voxel_size_m.to_string())
        .arg(repeat.to_string())
        .arg(vp(&src))
        .arg(vp(&tgt))
        .output();
    let o = match run {
        Ok(o) if o.status.success() => o,
        Ok(o) => {
            let e = String::from_utf8_lossy(&o.stderr);
            out.peer = format!(
                "Open3D not available ({})",
                e.lines().last().unwrap_or("no message")
            );
            return Ok(out);
        }
        Err(e) => {
            out.peer = format!("could not start {python}: {e}");
            return Ok(out);
        }
    };
    let parsed = (|| {
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).ok()?;
        let secs = v["seconds"].as_f64()?;
        let rows = v["T"].as_array()?;
        let mut m = vec![vec![0.0; 4]; 4];
        for i in 0..4 {
            for j in 0..4 {
                m[i][j] = rows.get(i)?.get(j)?.as_f64()?;
            }
        }
        Some((
            secs,
            matrix4_from_rows(&m),
            v["fitness"].as_f64().unwrap_or(f64::NAN),
            v["version"].as_str().unwrap_or("?").to_string(),
        ))
    })();
    match parsed {
        Some((secs, m, fit, version)) => {
            out.peer = format!("open3d {version}");
            out.peer_seconds = Some(secs);
            out.peer_fitness = Some(fit);
            out.peer_error_deg_mm = isometry_from_matrix(&m).and_then(|pose| err(&pose));
            out.speedup = Some(secs / best);
        }
        None => out.peer = "the peer printed something unexpected".into(),
    }
    Ok(out)
}
