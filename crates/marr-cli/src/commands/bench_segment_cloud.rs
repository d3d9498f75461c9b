//! `marr bench segment-cloud`: unorganised segmentation against a peer on the same cloud in
//! the same run, scored with the same Hoover metrics on the simulator's ground truth.
//!
//! The cloud is the 512 x 512 segmentation bench view
//! ([`marr::sim::analytic::segmentation_bench_scene`]: floor, two roof planes, a cylinder
//! r = 40 mm, a sphere r = 60 mm, 1 mm pixels, 0.5 mm range noise, seed 1) flattened and
//! shuffled ([`marr::sim::analytic::unorganised_cloud`], seed 7) and written as binary PLY.
//!
//! - **marr**: [`marr::segment::cloud::segment_cloud`] at its defaults (tau measured).
//! - **peer**: Open3D (pip `open3d`). Debian's `pcl-tools` has no region-growing or
//!   cylinder tool (its segmentation tools are `pcl_sac_segmentation_plane` and cluster
//!   extraction), so the peer is Open3D's usual recipe for an unorganised cloud: iterative
//!   RANSAC planes (`segment_plane`, 3 points, 1,000 iterations, seeded), each plane's
//!   inliers labelled and removed, until a plane has fewer than `min_region_points`
//!   inliers or fewer than that remain. Its distance threshold is the `tau` marr measured
//!   on the same cloud, so both use the same inlier distance. Open3D has no cylinder or
//!   sphere RANSAC: curved surfaces come out as planar facets, which is the peer's real
//!   behaviour on such a scene.
//!
//! Times exclude reading the file (both sides); the peer's time is measured inside Python
//! around the segmentation loop. Both label sets are scored against the ground truth by
//! [`marr::segment::hoover::OverlapTable::new_points`] at `T = 0.8`, ground-truth regions of
//! at least 200 points.

use marr::io::{Document, Geometry, WriteOptions};
use marr::segment::cloud::{segment_cloud, CloudSegmentParams};
use marr::segment::hoover::{HooverCounts, OverlapTable};
use serde::Serialize;
use std::path::Path;
use std::process::Command;
use std::time::Instant;

/// Ground-truth regions smaller than this are left out of the scores (points).
pub const BENCH_MIN_GT_POINTS: usize = 200;

/// Smallest plane the peer keeps, and its stopping rule (points; as marr's
/// `min_region_px` default, 50).
pub const PEER_MIN_REGION_POINTS: usize = 50;

/// One method's outcome.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MethodResult {
    /// `marr` or `open3d X.Y.Z`.
    pub name: String,
    /// Seconds (best of the repetitions; reading excluded).
    pub seconds: f64,
    /// Regions found.
    pub regions: usize,
    /// Hoover counts at `T = 0.8`.
    pub counts: HooverCounts,
    /// Correctly detected fraction of the ground-truth regions.
    pub correct_fraction: f64,
}

/// The benchmark's report (the JSON of `marr bench segment-cloud --json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SegmentCloudBench {
    /// Points of the cloud.
    pub points: usize,
    /// Threads.
    pub threads: usize,
    /// The tau marr measured and the peer was given (metres).
    pub tau_m: f64,
    /// marr's stage timings (of the best repetition's kind; graph, normals and curvature
    /// in `normals_s`).
    pub marr_stages: marr::segment::grow::StageTimings,
    /// marr.
    pub marr: MethodResult,
    /// The peer, when it ran.
    pub peer: Option<MethodResult>,
    /// Why the peer did not run.
    pub peer_note: Option<String>,
    /// Peer seconds over marr seconds (above 1: marr is faster).
    pub speedup: Option<f64>,
}

const PEER_SCRIPT: &str = r#"
import sys, time, json
import numpy as np
import open3d as o3d
path, out, tau, min_pts, repeat = sys.argv[1], sys.argv[2], float(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
pcd = o3d.io.read_point_cloud(path)
n = len(pcd.points)
best = float("inf")
labels = None
for _ in range(repeat):
    o3d.utility.random.seed(0)
    t = time.perf_counter()
    lab = np.zeros(n, dtype=np.int64)
    rest = np.arange(n)
    cur = pcd
    k = 0
    while len(rest) >= min_pts:
        _, inl = cur.segment_plane(distance_threshold=tau, ransac_n=3, num_iterations=1000)
        if len(inl) < min_pts:
            break
        k += 1
        inl = np.asarray(inl)
        lab[rest[inl]] = k
        keep = np.ones(len(rest), dtype=bool)
        keep[inl] = False
        rest = rest[keep]
        cur = cur.select_by_index(inl, invert=True)
    best = min(best, time.perf_counter() - t)
    labels = lab
np.savetxt(out, labels, fmt="%d")
print(json.dumps({"seconds": best, "regions": int(labels.max()), "version": o3d.__version__}))
"#;

/// Runs the benchmark (module docs); `python` = `None` skips the peer.
///
/// # Errors
/// Simulation, writing the temporary cloud, or the segmentation failing; a peer that fails
/// is reported in `peer_note`, not as an error.
pub fn bench_segment_cloud(
    repeat: usize,
    python: Option<&str>,
    work_dir: &Path,
) -> Result<SegmentCloudBench, Box<dyn std::error::Error + Send + Sync>> {
    let scan = marr::sim::analytic::segmentation_bench_scene(0.5e-3, 1)?;
    let cloud = marr::sim::analytic::unorganised_cloud(&scan, 7);
    let gt = cloud.labels.clone().unwrap_or_default();
    let file = work_dir.join("segment_cloud_bench.ply");
    marr::io::write_path(
        &Document::new(Geometry::Cloud(cloud.clone())),
        &file,
        &WriteOptions {
            overwrite: true,
            ..Default::default()
        },
    )?;
    let score = |labels: &[u32]| -> Result<HooverCounts, marr::segment::SegmentError> {
        Ok(
            OverlapTable::new_points(&gt, labels, BENCH_MIN_GT_POINTS, &[])?
                .classify(0.8, None)?
                .counts(),
        )
    };
    let fraction = |c: &HooverCounts| c.correct as f64 / c.gt_regions.max(1) as f64;
    let params = CloudSegmentParams::default();
    let mut best = f64::INFINITY;
    let mut seg = None;
    for _ in 0..repeat.max(1) {
        let t = Instant::now();
        let s = segment_cloud(&cloud, &params)?;
        best = best.min(t.elapsed().as_secs_f64());
        seg = Some(s);
    }
    let seg = seg.ok_or("no repetition ran")?;
    let counts = score(&seg.partition.labels)?;
    let marr = MethodResult {
        name: "marr".into(),
        seconds: best,
        regions: seg.partition.regions.len(),
        correct_fraction: fraction(&counts),
        counts,
    };
    let tau = seg.tau.tau_m;
    let (peer, peer_note) = match python {
        None => (None, Some("peer skipped (--no-peer)".to_string())),
        Some(py) => match run_peer(py, &file, work_dir, tau, repeat, gt.len()) {
            Ok((name, seconds, labels)) => {
                let counts = score(&labels)?;
                let regions = labels.iter().copied().max().unwrap_or(0) as usize;
                (
                    Some(MethodResult {
                        name,
                        seconds,
                        regions,
                        correct_fraction: fraction(&counts),
                        counts,
                    }),
                    None,
                )
            }
            Err(e) => (None, Some(e)),
        },
    };
    let _ = std::fs::remove_file(&file);
    Ok(SegmentCloudBench {
        points: cloud.len(),
        threads: rayon::current_num_threads(),
        tau_m: tau,
        marr_stages: seg.timings,
        speedup: peer.as_ref().map(|p| p.seconds / marr.seconds),
        marr,
        peer,
        peer_note,
    })
}

/// Runs the Open3D script; returns its name, seconds and labels.
fn run_peer(
    python: &str,
    file: &Path,
    work_dir: &Path,
    tau: f64,
    repeat: usize,
    n: usize,
) -> Result<(String, f64, Vec<u32>), String> {
    let labels_file = work_dir.join("segment_cloud_bench_peer.txt");
    let out = Command::new(python)
        .arg("-c")
        .arg(PEER_SCRIPT)
        .arg(file)
        .arg(&labels_file)
        .arg(format!("{tau:e}"))
        .arg(PEER_MIN_REGION_POINTS.to_string())
        .arg(repeat.max(1).to_string())
        .output()
        .map_err(|e| format!("could not start {python}: {e}"))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        return Err(format!(
            "Open3D not available ({})",
            err.lines().last().unwrap_or("")
        ));
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)
        .map_err(|e| format!("peer printed something unexpected: {e}"))?;
    let seconds = v["seconds"].as_f64().ok_or("peer gave no time")?;
    let text = std::fs::read_to_string(&labels_file).map_err(|e| e.to_string())?;
    let _ = std::fs::remove_file(&labels_file);
    let labels: Vec<u32> = text
        .lines()
        .map(|l| l.trim().parse::<u32>().map_err(|e| e.to_string()))
        .collect::<Result<_, _>>()?;
    if labels.len() != n {
        return Err(format!("peer wrote {} labels for {n} points", labels.len()));
    }
    Ok((
        format!("open3d {}", v["version"].as_str().unwrap_or("?")),
        seconds,
        labels,
    ))
}

impl SegmentCloudBench {
    /// The human table.
    pub fn table(&self) -> String {
        let row = |m: &MethodResult| {
            format!(
                "  {:<14} {:>8.3} s  {:>3} regions  correct {}/{} ({:.0} %)  over {} under {} missed {} noise {}\n",
                m.name,
                m.seconds,
                m.regions,
                m.counts.correct,
                m.counts.gt_regions,
                100.0 * m.correct_fraction,
                m.counts.over,
                m.counts.under,
                m.counts.missed,
                m.counts.noise
            )
        };
        let t = &self.marr_stages;
        let mut s = row(&self.marr);
        s += &format!(
            "  marr stages    graph+normals+curvature {:.2} s, seeds {:.2} s, grow {:.2} s, merge {:.2} s, boundary {:.2} s\n",
            t.normals_s, t.seeds_s, t.grow_s, t.merge_s, t.boundary_s
        );
        match &self.peer {
            Some(p) => {
                s += &row(p);
                if let Some(x) = self.speedup {
                    s += &format!(
                        "  ratio          {x:.2}x (peer seconds / marr seconds; above 1: marr is faster)\n"
                    );
                }
            }
            None => {
                s += &format!(
                    "  peer           did not run: {}\n",
                    self.peer_note.as_deref().unwrap_or("-")
                )
            }
        }
        s
    }
}
