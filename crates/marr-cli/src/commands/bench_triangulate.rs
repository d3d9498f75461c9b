//! `marr bench triangulate`: whole-object surface reconstruction of the merged Stanford bunny
//! against Open3D's screened Poisson and ball-pivoting reconstructions of the same points,
//! in the same run.
//!
//! The points are the model `marr merge` builds of the 8 scans with `bun.conf` as the start
//! (joint refinement, default merge voxel), written with their normals (which face the
//! scanner, i.e. outward) as binary PLY for the peer. Merging is not timed.
//!
//! - **marr**: `marr triangulate` on the model at `--tolerance` (default 0.5 mm):
//!   [`marr::pipelines::triangulate::triangulate_geometry`] (restricted 3D Delaunay refined
//!   to the tolerance).
//! - **Open3D** (pip `open3d`): `create_from_point_cloud_poisson(depth=9)` with the
//!   vertices of the lowest 2 % density removed (Open3D's tutorial recipe), and
//!   `create_from_point_cloud_ball_pivoting` with radii 1.5, 3 and 6 times the mean
//!   nearest-neighbour distance. Times are measured inside Python around the call.
//!
//! Every mesh is scored by the same code: the distance of every model point to the mesh
//! (fraction within the tolerance, 99th percentile, maximum), vertices, boundary edges, and
//! the Hausdorff distance to `reconstruction/bun_zipper.ply` over the covered region (mesh
//! samples to the zippered mesh; zippered-mesh vertices within 1 mm of a model point to the
//! mesh).

use marr::geom::neighbors::KdIndex;
use marr::geom::{Point3, PointCloud, TriangleMesh};
use marr::io::{Document, Geometry, WriteOptions};
use marr::pipelines::triangulate::{distances_to_mesh, triangulate_geometry, TriangulateRequest};
use serde::Serialize;
use std::path::Path;
use std::process::Command;
use std::time::Instant;

/// One method's mesh and scores.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MeshScore {
    /// `marr`, `open3d X poisson`, `open3d X ball-pivoting`.
    pub name: String,
    /// Seconds (best of the repetitions; reading and writing excluded).
    pub seconds: f64,
    /// Mesh vertices.
    pub vertices: usize,
    /// Mesh triangles.
    pub triangles: usize,
    /// Vertices over model points.
    pub vertex_fraction: f64,
    /// Fraction of the model points within the tolerance of the mesh.
    pub within_tolerance: f64,
    /// 99th percentile of the model points' distance to the mesh (metres).
    pub p99_m: f64,
    /// Largest model point distance to the mesh (metres).
    pub max_m: f64,
    /// Largest distance of the mesh's samples (vertices, centroids, edge midpoints) to the
    /// zippered mesh (metres).
    pub to_zipper_m: f64,
    /// Median of the same (metres).
    pub to_zipper_median_m: f64,
    /// Largest distance of the covered zippered-mesh vertices to the mesh (metres).
    pub from_zipper_m: f64,
    /// Edges used by one face.
    pub boundary_edges: usize,
    /// Edges used by three or more faces.
    pub non_manifold_edges: usize,
    /// Edges whose two faces disagree in orientation.
    pub inconsistent_edges: usize,
}

/// The benchmark's report (the JSON of `marr bench triangulate --json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TriangulateBench {
    /// Model points.
    pub points: usize,
    /// Threads.
    pub threads: usize,
    /// Tolerance (metres).
    pub tolerance_m: f64,
    /// Seconds the merge took (not compared).
    pub merge_seconds: f64,
    /// marr, then the peers that ran.
    pub methods: Vec<MeshScore>,
    /// Why a peer did not run.
    pub peer_note: Option<String>,
}

const PEER_SCRIPT: &str = r#"
import sys, time, json
import numpy as np
import open3d as o3d
path, out_dir, repeat = sys.argv[1], sys.argv[2], int(sys.argv[3])
pcd = o3d.io.read_point_cloud(path)
assert pcd.has_normals()
res = {"version": o3d.__version__}
best = float("inf")
for _ in range(repeat):
    t = time.perf_counter()
    mesh, dens = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(pcd, depth=9)
    dens = np.asarray(dens)
    mesh.remove_vertices_by_mask(dens < np.quantile(dens, 0.02))
    best = min(best, time.perf_counter() - t)
o3d.io.write_triangle_mesh(out_dir + "/poisson.ply", mesh)
res["poisson"] = best
d = float(np.mean(pcd.compute_nearest_neighbor_distance()))
radii = o3d.utility.DoubleVector([1.5 * d, 3 * d, 6 * d])
best = float("inf")
for _ in range(repeat):
    t = time.perf_counter()
    mesh = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(pcd, radii)
    best = min(best, time.perf_counter() - t)
o3d.io.write_triangle_mesh(out_dir + "/bpa.ply", mesh)
res["bpa"] = best
print(json.dumps(res))
"#;

/// Mesh samples: vertices, face centroids and one edge midpoint a face.
fn samples(mesh: &TriangleMesh) -> Vec<Point3<f64>> {
    let mut out = mesh.vertices.clone();
    for f in 0..mesh.faces.len() {
        let [a, b, c] = mesh.triangle(f);
        out.push(Point3::from((a.coords + b.coords + c.coords) / 3.0));
        out.push(Point3::from((a.coords + b.coords) / 2.0));
    }
    out
}

fn quantile(mut v: Vec<f64>, q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

struct Scorer<'a> {
    model: &'a PointCloud,
    tol: f64,
    zipper: &'a TriangleMesh,
    covered_zipper: Vec<Point3<f64>>,
}

impl Scorer<'_> {
    fn score(&self, name: String, seconds: f64, mesh: &TriangleMesh) -> MeshScore {
        let d = distances_to_mesh(mesh, &self.model.points);
        let n = d.len().max(1) as f64;
        let to_zip = distances_to_mesh(self.zipper, &samples(mesh));
        let from_zip = distances_to_mesh(mesh, &self.covered_zipper);
        let topo = mesh.watertight_report();
        MeshScore {
            name,
            seconds,
            vertices: mesh.vertices.len(),
            triangles: mesh.faces.len(),
            vertex_fraction: mesh.vertices.len() as f64 / n,
            within_tolerance: d.iter().filter(|&&x| x <= self.tol).count() as f64 / n,
            p99_m: quantile(d.clone(), 0.99),
            max_m: d.iter().copied().fold(0.0, f64::max),
            to_zipper_m: to_zip.iter().copied().fold(0.0, f64::max),
            to_zipper_median_m: quantile(to_zip, 0.5),
            from_zipper_m: from_zip.iter().copied().fold(0.0, f64::max),
            boundary_edges: topo.boundary_edges,
            non_manifold_edges: topo.non_manifold_edges,
            inconsistent_edges: topo.inconsistent_edges,
        }
    }
}

/// Runs the benchmark (module docs) on the scans in `dir` (which holds `bun.conf`) and the
/// zippered mesh `zipper`; `python` = `None` skips the peers.
///
/// # Errors
/// Missing data, the merge, writing the model or the reconstruction failing; a peer that
/// fails is reported in `peer_note`, not as an error.
pub fn bench_triangulate(
    dir: &Path,
    zipper: &Path,
    tolerance: f64,
    repeat: usize,
    python: Option<&str>,
    work_dir: &Path,
) -> Result<TriangulateBench, Box<dyn std::error::Error + Send + Sync>> {
    let names = [
        "bun000.ply",
        "bun045.ply",
        "bun090.ply",
        "bun180.ply",
        "bun315.ply",
        "chin.ply",
        "ear_back.ply",
        "top2.ply",
    ];
    let paths: Vec<_> = names.iter().map(|n| dir.join(n)).collect();
    let t = Instant::now();
    let merged = marr::pipelines::merge::merge_views(
        &paths,
        Some(&dir.join("bun.conf")),
        &Default::default(),
    )?;
    let merge_seconds = t.elapsed().as_secs_f64();
    let mut model = merged.model;
    model.labels = None;
    let Geometry::Mesh(zip) = marr::io::read_path(zipper, &Default::default())?.geometry else {
        return Err(format!("{}: not a mesh", zipper.display()).into());
    };
    let index = KdIndex::build(&model.points)?;
    let scorer = Scorer {
        model: &model,
        tol: tolerance,
        covered_zipper: zip
            .vertices
            .iter()
            .filter(|p| index.nearest(p).dist_sq < 1e-6)
            .copied()
            .collect(),
        zipper: &zip,
    };
    let geometry = Geometry::Cloud(model.clone());
    let req = TriangulateRequest {
        tolerance_m: tolerance,
        ..Default::default()
    };
    let mut best = f64::INFINITY;
    let mut mesh = None;
    for _ in 0..repeat.max(1) {
        let t = Instant::now();
        let (m, _) = triangulate_geometry(&geometry, &req)?;
        best = best.min(t.elapsed().as_secs_f64());
        mesh = Some(m);
    }
    let mesh = mesh.ok_or("no repetition ran")?;
    let mut methods = vec![scorer.score("marr".into(), best, &mesh)];
    let mut peer_note = None;
    match python {
        None => peer_note = Some("peers skipped (--no-peer)".to_string()),
        Some(py) => {
            let file = work_dir.join("bunny_model.ply");
            marr::io::write_path(
                &Document::new(Geometry::Cloud(model.clone())),
                &file,
                &WriteOptions {
                    overwrite: true,
                    ..Default::default()
                },
            )?;
            match run_peer(py, &file, work_dir, repeat) {
                Ok((version, times)) => {
                    for (kind, file, secs) in [
                        ("poisson", "poisson.ply", times.0),
                        ("ball-pivoting", "bpa.ply", times.1),
                    ] {
                        let doc = marr::io::read_path(&work_dir.join(file), &Default::default())?;
                        let Geometry::Mesh(m) = doc.geometry else {
                            return Err(format!("Open3D {kind}: not a mesh").into());
                        };
                        methods.push(scorer.score(format!("open3d {version} {kind}"), secs, &m));
                    }
                }
                Err(e) => peer_note = Some(e),
            }
        }
    }
    Ok(TriangulateBench {
        points: model.len(),
        threads: rayon::current_num_threads(),
        tolerance_m: tolerance,
        merge_seconds,
        methods,
        peer_note,
    })
}

/// Runs the Open3D script; returns its version and the (Poisson, ball-pivoting) seconds.
fn run_peer(
    python: &str,
    file: &Path,
    work_dir: &Path,
    repeat: usize,
) -> Result<(String, (f64, f64)), String> {
    let out = Command::new(python)
        .arg("-c")
        .arg(PEER_SCRIPT)
        .arg(file)
        .arg(work_dir)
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
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().last().unwrap_or("");
    let v: serde_json::Value = serde_json::from_str(line)
        .map_err(|e| format!("peer printed something unexpected: {e}"))?;
    let p = v["poisson"].as_f64().ok_or("peer gave no Poisson time")?;
    let b = v["bpa"].as_f64().ok_or("peer gave no ball-pivoting time")?;
    Ok((v["version"].as_str().unwrap_or("?").to_string(), (p, b)))
}

impl TriangulateBench {
    /// The human table.
    pub fn table(&self) -> String {
        let mut s = format!(
            "  {:<30} {:>8} {:>8} {:>7} {:>9} {:>8} {:>8} {:>10} {:>10} {:>9} {:>8}\n",
            "method",
            "seconds",
            "vertices",
            "vert %",
            "in tol %",
            "p99 mm",
            "max mm",
            "->zip mm",
            "zip-> mm",
            "boundary",
            "ratio"
        );
        let marr_s = self.methods.first().map_or(f64::NAN, |m| m.seconds);
        for m in &self.methods {
            s += &format!(
                "  {:<30} {:>8.2} {:>8} {:>7.2} {:>9.2} {:>8.3} {:>8.3} {:>10.3} {:>10.3} {:>9} {:>7.2}x\n",
                m.name,
                m.seconds,
                m.vertices,
                100.0 * m.vertex_fraction,
                100.0 * m.within_tolerance,
                m.p99_m * 1e3,
                m.max_m * 1e3,
                m.to_zipper_m * 1e3,
                m.from_zipper_m * 1e3,
                m.boundary_edges,
                m.seconds / marr_s
            );
        }
        s += "  ratio: method seconds / marr seconds (above 1: marr is faster); ->zip: mesh to \
              bun_zipper (Hausdorff half), zip->: covered bun_zipper vertices to the mesh\n";
        if let Some(n) = &self.peer_note {
            s += &format!("  peers: {n}\n");
        }
        s
    }
}

/// `marr bench triangulate`: the shell around [`bench_triangulate`].
pub fn run(
    data: &Path,
    tolerance: f64,
    repeat: usize,
    peer: bool,
    python: &str,
    json: bool,
) -> anyhow::Result<()> {
    let dir = data.join("stanford-bunny/data");
    let zipper = data.join("stanford-bunny/reconstruction/bun_zipper.ply");
    if !dir.join("bun.conf").exists() || !zipper.exists() {
        anyhow::bail!(
            "{}: no stanford-bunny/data/bun.conf or reconstruction/bun_zipper.ply; pass --data \
             with the folder holding them",
            data.display()
        );
    }
    let work = std::env::temp_dir().join(format!("marr-bench-tri-{}", std::process::id()));
    std::fs::create_dir_all(&work)?;
    let r = bench_triangulate(
        &dir,
        &zipper,
        tolerance,
        repeat,
        peer.then_some(python),
        &work,
    );
    let _ = std::fs::remove_dir_all(&work);
    let r = r.map_err(|e| anyhow::anyhow!("{e}"))?;
    if json {
        outln!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    outln!(
        "benchmark: triangulate, the 8 Stanford bunny scans merged ({} points with normals, \
         merge {:.1} s, not compared), tolerance {:.3} mm, {} threads, best of {}",
        r.points,
        r.merge_seconds,
        r.tolerance_m * 1e3,
        r.threads,
        repeat.max(1)
    );
    out!("{}", r.table());
    Ok(())
}
