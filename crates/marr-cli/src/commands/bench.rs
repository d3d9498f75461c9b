//! `marr bench`: marr against its peer (Open3D from PyPI), measured in the same run on the
//! same file. The peer runs in a Python subprocess; when `open3d` is not importable the
//! peer column says so and no ratio is printed.

use crate::args::BenchWhat;
use anyhow::{Context, Result};
use marr::features::normals::{estimate_normals, NormalParams};
use marr::io::{self, Document, Geometry, WriteOptions};
use serde::Serialize;
use std::path::Path;
use std::process::Command;
use std::time::Instant;

/// One benchmark's outcome (the JSON of `marr bench --json`).
#[derive(Debug, Serialize)]
struct BenchReport {
    benchmark: String,
    points: usize,
    k: Option<usize>,
    file_bytes: Option<u64>,
    threads: usize,
    marr_seconds: f64,
    peer: String,
    peer_seconds: Option<f64>,
    /// peer_seconds / marr_seconds: above 1 means marr is faster.
    speedup: Option<f64>,
    note: Option<String>,
}

/// Open3D's k-NN normals; with `orient`, then its consistent tangent-plane orientation
/// over the 10-NN graph (the `orient` benchmark).
fn peer_normals(orient: bool) -> String {
    let orient = if orient {
        "    pcd.orient_normals_consistent_tangent_plane(10)\n"
    } else {
        ""
    };
    format!(
        r#"
import sys, time, json
import open3d as o3d
path, k, repeat = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
pcd = o3d.io.read_point_cloud(path)
best = float("inf")
for _ in range(repeat):
    pcd.normals = o3d.utility.Vector3dVector()
    t = time.perf_counter()
    pcd.estimate_normals(search_param=o3d.geometry.KDTreeSearchParamKNN(knn=k))
{orient}    best = min(best, time.perf_counter() - t)
print(json.dumps({{"seconds": best, "points": len(pcd.points), "version": o3d.__version__}}))
"#
    )
}

const PEER_PLY_READ: &str = r#"
import sys, time, json
import open3d as o3d
path, repeat = sys.argv[1], int(sys.argv[3])
best = float("inf")
n = 0
for _ in range(repeat):
    t = time.perf_counter()
    pcd = o3d.io.read_point_cloud(path)
    best = min(best, time.perf_counter() - t)
    n = len(pcd.points)
print(json.dumps({"seconds": best, "points": n, "version": o3d.__version__}))
"#;

fn run_peer(
    python: &str,
    script: &str,
    file: &Path,
    k: usize,
    repeat: usize,
) -> Result<(f64, String), String> {
    let out = Command::new(python)
        .arg("-c")
        .arg(script)
        .arg(file)
        .arg(k.to_string())
        .arg(repeat.to_string())
        .output()
        .map_err(|e| format!("could not start {python}: {e}"))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        let last = err.lines().last().unwrap_or("").to_string();
        return Err(format!("Open3D not available ({last})"));
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)
        .map_err(|e| format!("peer printed something unexpected: {e}"))?;
    let secs = v["seconds"].as_f64().ok_or("peer gave no time")?;
    Ok((
        secs,
        format!("open3d {}", v["version"].as_str().unwrap_or("?")),
    ))
}

fn best_of<T>(repeat: usize, mut f: impl FnMut() -> Result<T>) -> Result<(f64, T)> {
    let mut best = f64::INFINITY;
    let mut last = None;
    for _ in 0..repeat.max(1) {
        let t = Instant::now();
        let v = f()?;
        best = best.min(t.elapsed().as_secs_f64());
        last = Some(v);
    }
    Ok((best, last.context("no repetition ran")?))
}

/// Runs one benchmark and prints its report.
pub fn run(
    what: BenchWhat,
    points: usize,
    k: usize,
    repeat: usize,
    peer: bool,
    python: &str,
    json: bool,
) -> Result<()> {
    if points == 0 {
        anyhow::bail!("--points must be positive");
    }
    let dir = std::env::temp_dir().join(format!("marr-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let file = dir.join("bench.ply");
    if !json {
        eprintln!(
            "generating a {points}-point wavy sheet (seed 7) -> {}",
            file.display()
        );
    }
    let cloud = marr::sim::clouds::wavy_sheet(points, 1e-4, 7);
    let doc = Document::new(Geometry::Cloud(cloud.clone()));
    io::write_path(
        &doc,
        &file,
        &WriteOptions {
            overwrite: true,
            ..Default::default()
        },
    )?;
    let file_bytes = std::fs::metadata(&file).ok().map(|m| m.len());
    let threads = rayon::current_num_threads();
    let (name, marr_seconds, script, kk) = match what {
        BenchWhat::Normals => {
            let params = NormalParams {
                neighborhood: marr::features::normals::Neighborhood::Knn(k),
                ..Default::default()
            };
            let (secs, _) = best_of(repeat, || Ok(estimate_normals(&cloud, &params)?))?;
            ("normals", secs, peer_normals(false), Some(k))
        }
        BenchWhat::Orient => {
            let params = NormalParams {
                neighborhood: marr::features::normals::Neighborhood::Knn(k),
                orientation: marr::features::normals::Orientation::Propagate { k: 10 },
                ..Default::default()
            };
            let (secs, _) = best_of(repeat, || Ok(estimate_normals(&cloud, &params)?))?;
            ("orient", secs, peer_normals(true), Some(k))
        }
        BenchWhat::PlyRead => {
            let opts = io::ReadOptions::default();
            let (secs, _) = best_of(repeat, || Ok(io::read_path(&file, &opts)?))?;
            ("ply-read", secs, PEER_PLY_READ.to_string(), None)
        }
        BenchWhat::Icp
        | BenchWhat::Global
        | BenchWhat::Recognize
        | BenchWhat::Ecv
        | BenchWhat::Batch
        | BenchWhat::Classify
        | BenchWhat::Triangulate
        | BenchWhat::SegmentCloud => {
            anyhow::bail!("benchmarked on real data by `icp()` / `global()` / `bench_recognize`")
        }
    };
    let (peer_name, peer_seconds, note) = if peer {
        match run_peer(python, &script, &file, k, repeat) {
            Ok((s, n)) => (n, Some(s), None),
            Err(e) => ("open3d".to_string(), None, Some(e)),
        }
    } else {
        (
            "open3d".to_string(),
            None,
            Some("peer skipped (--no-peer)".into()),
        )
    };
    let report = BenchReport {
        benchmark: name.into(),
        points,
        k: kk,
        file_bytes,
        threads,
        marr_seconds,
        peer: peer_name,
        speedup: peer_seconds.map(|p| p / marr_seconds),
        peer_seconds,
        note,
    };
    let _ = std::fs::remove_dir_all(&dir);
    if json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    outln!(
        "benchmark: {} on {} points{} ({} threads, best of {})",
        report.benchmark,
        points,
        kk.map(|k| format!(", k = {k}")).unwrap_or_default(),
        threads,
        repeat.max(1)
    );
    let mbs = |s: f64| {
        file_bytes
            .map(|b| format!(" ({:.0} MB/s)", b as f64 / 1e6 / s))
            .unwrap_or_default()
    };
    let tput = |s: f64| {
        if matches!(what, BenchWhat::PlyRead) {
            mbs(s)
        } else {
            format!(" ({:.2} M points/s)", points as f64 / 1e6 / s)
        }
    };
    outln!("  marr:    {:.3} s{}", marr_seconds, tput(marr_seconds));
    match report.peer_seconds {
        Some(p) => {
            outln!("  {}: {:.3} s{}", report.peer, p, tput(p));
            outln!(
                "  ratio:   marr is {:.2}x {} than {}",
                if p >= marr_seconds {
                    p / marr_seconds
                } else {
                    marr_seconds / p
                },
                if p >= marr_seconds {
                    "faster"
                } else {
                    "slower"
                },
                report.peer
            );
        }
        None => outln!(
            "  peer:    {}",
            report.note.as_deref().unwrap_or("not measured")
        ),
    }
    Ok(())
}

/// `marr bench icp`.
pub fn icp(data: &Path, repeat: usize, peer: bool, python: &str, json: bool) -> Result<()> {
    let dir = data.join("stanford-bunny/data");
    if !dir.join("bun.conf").exists() {
        anyhow::bail!(
            "{}: no bun.conf; pass --data with the folder holding stanford-bunny/data",
            dir.display()
        );
    }
    let py = if peer {
        python
    } else {
        "/nonexistent-python-peer-skipped"
    };
    let r = super::bench_icp::bench_icp(&dir, "bun000.ply", "bun045.ply", repeat, py)?;
    if json {
        outln!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        outln!("benchmark: icp point-to-plane bun000 -> bun045 from 5 deg / 5 mm off bun.conf (best of {})", repeat.max(1));
        out!("{}", r.table());
    }
    Ok(())
}

/// `marr bench segment-cloud`.
pub fn segment_cloud(repeat: usize, peer: bool, python: &str, json: bool) -> Result<()> {
    use super::bench_segment_cloud::bench_segment_cloud;
    let dir = std::env::temp_dir().join(format!("marr-bench-seg-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let r = bench_segment_cloud(repeat, peer.then_some(python), &dir);
    let _ = std::fs::remove_dir_all(&dir);
    let r = r.map_err(|e| anyhow::anyhow!("{e}"))?;
    if json {
        outln!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    outln!(
        "benchmark: segment-cloud, {} shuffled points of the simulated bench view (floor, \
         roof, cylinder r = 40 mm, sphere r = 60 mm, 0.5 mm noise), tau {:.3} mm, {} threads, \
         best of {}",
        r.points,
        r.tau_m * 1e3,
        r.threads,
        repeat.max(1)
    );
    out!("{}", r.table());
    Ok(())
}

/// `marr bench global`.
pub fn global(data: &Path, repeat: usize, peer: bool, python: &str, json: bool) -> Result<()> {
    use super::bench_global::{bench_global, GlobalBenchRequest};
    let dir = data.join("stanford-bunny/data");
    if !dir.join("bun.conf").exists() {
        anyhow::bail!(
            "{}: no bun.conf; pass --data with the folder holding stanford-bunny/data",
            dir.display()
        );
    }
    let req = GlobalBenchRequest {
        source: dir.join("bun045.ply"),
        target: dir.join("bun000.ply"),
        conf: Some(dir.join("bun.conf")),
        voxel_size_m: 0.003,
        repeat,
        python: peer.then(|| python.to_string()),
    };
    let r = bench_global(&req)?;
    if json {
        outln!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    let err = |e: Option<(f64, f64)>| {
        e.map(|(d, mm)| format!("{d:.3} deg / {mm:.3} mm"))
            .unwrap_or_else(|| "-".into())
    };
    outln!(
        "FPFH + RANSAC, bun045 -> bun000 ({} / {} points, 3 mm voxels, best of {}, {} threads)",
        r.points.0,
        r.points.1,
        repeat,
        r.threads
    );
    outln!(
        "  marr     {:.3} s (features {:.3} s, matching {:.3} s, RANSAC {:.3} s), error {}, \
         fitness {:.3}",
        r.marr_seconds,
        r.marr_breakdown_s.0,
        r.marr_breakdown_s.1,
        r.marr_breakdown_s.2,
        err(r.marr_error_deg_mm),
        r.marr_fitness
    );
    match r.peer_seconds {
        Some(t) => {
            outln!(
                "  {:<8} {:.3} s, error {}, fitness {:.3}",
                r.peer,
                t,
                err(r.peer_error_deg_mm),
                r.peer_fitness.unwrap_or(f64::NAN)
            );
            if let Some(x) = r.speedup {
                outln!("  ratio    {x:.2}x (above 1: marr is faster)");
            }
        }
        None => outln!("  peer     did not run: {}", r.peer),
    }
    Ok(())
}
