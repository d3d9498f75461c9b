//! FPFH + RANSAC on bun045 -> bun000 against Open3D's
//! `registration_ransac_based_on_feature_matching` in the same run (same voxel size, normal
//! and feature radii, correspondence distance, checkers and iteration limit). Times cover
//! downsampling, normals, FPFH and RANSAC; errors are against bun.conf. Open3D runs in a
//! `python3 -c` subprocess; when it does not import, its row says so.
//!
//! Run: `cargo bench -p marr-register --bench global` (`MARR_BENCH_REPEAT=n` repetitions,
//! default 5; `MARR_BENCH_NO_PEER=1` skips Open3D, e.g. for profiling).

use marr_features::descriptors::compute_fpfh;
use marr_features::normals::{estimate_normals, NormalParams};
use marr_geom::filters::{voxel_downsample, VoxelParams};
use marr_geom::transform::pose_difference;
use marr_register::global::{
    match_features, prepare_features, ransac_on_correspondences, register_global, GlobalParams,
};
use nalgebra::{Isometry3, Matrix4};
use std::process::Command;
use std::time::Instant;

const PEER: &str = r#"
import sys, time, json
import numpy as np
import open3d as o3d
reg = o3d.pipelines.registration
src_path, tgt_path, voxel, repeat = sys.argv[1], sys.argv[2], float(sys.argv[3]), int(sys.argv[4])
s0 = o3d.io.read_point_cloud(src_path); t0 = o3d.io.read_point_cloud(tgt_path)
best = float("inf"); T = None
for _ in range(repeat):
    t = time.perf_counter()
    feats = []
    for c in (s0, t0):
        d = c.voxel_down_sample(voxel)
        d.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2*voxel, max_nn=30))
        d.orient_normals_towards_camera_location(np.array([0.0, 0.0, 1.0]))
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

fn main() {
    let Some(dir) = marr_testkit::data_path("stanford-bunny/data") else {
        eprintln!("stanford-bunny data missing: benchmark skipped");
        return;
    };
    let (s, t) = ("bun045.ply", "bun000.ply");
    let load = |name: &str| {
        let doc = marr_io::read_path(&dir.join(name), &Default::default()).expect("scan");
        let marr_io::Geometry::Range(r) = doc.geometry else {
            panic!("range image")
        };
        let mut c = r.to_cloud();
        c.viewpoint = Some(Isometry3::translation(0.0, 0.0, 1.0));
        c
    };
    let (src, tgt) = (load(s), load(t));
    let conf = marr_io::conf::read_conf(&dir.join("bun.conf")).expect("conf");
    let truth = conf.view(t).expect("t").world_from_scan.inverse()
        * conf.view(s).expect("s").world_from_scan;
    let voxel = 0.003;
    let params = GlobalParams {
        refine: None,
        ..GlobalParams::for_voxel(voxel)
    };
    let repeat: usize = std::env::var("MARR_BENCH_REPEAT")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5);
    let mut best = f64::INFINITY;
    let mut result = None;
    for _ in 0..repeat {
        let t0 = Instant::now();
        let r = register_global(&src, &tgt, &params).expect("global");
        best = best.min(t0.elapsed().as_secs_f64());
        result = Some(r);
    }
    let r = result.expect("ran");
    // Stage breakdown (best of `repeat`, both clouds one after the other, so each stage
    // has both cores to itself).
    let mut st = [f64::INFINITY; 6];
    let mut sizes = (0, 0);
    for _ in 0..repeat {
        let mut acc = [0.0; 6];
        let mut feats = Vec::new();
        for c in [&src, &tgt] {
            let t0 = Instant::now();
            let mut down = voxel_downsample(
                c,
                &VoxelParams {
                    voxel_size_m: params.voxel_size_m,
                    ..Default::default()
                },
            )
            .expect("voxel");
            let t1 = Instant::now();
            let est = estimate_normals(
                &down,
                &NormalParams {
                    neighborhood: params.normals,
                    orientation: params.normal_orientation,
                    ..Default::default()
                },
            )
            .expect("normals");
            down.normals = Some(est.normals);
            let t2 = Instant::now();
            let f = compute_fpfh(&down, &params.fpfh).expect("fpfh");
            let t3 = Instant::now();
            acc[0] += (t1 - t0).as_secs_f64();
            acc[1] += (t2 - t1).as_secs_f64();
            acc[2] += (t3 - t2).as_secs_f64();
            feats.push((down, f));
        }
        let t0 = Instant::now();
        let fs = prepare_features(&src, &params).expect("features");
        let ft = prepare_features(&tgt, &params).expect("features");
        let t1 = Instant::now();
        let corr =
            match_features(&fs.descriptors, &ft.descriptors, params.correspondence).expect("match");
        let t2 = Instant::now();
        let _ = ransac_on_correspondences(
            &fs.points,
            &ft.points,
            &corr,
            params.max_correspondence_distance_m,
            &params.ransac,
            params.seed,
        )
        .expect("ransac");
        let t3 = Instant::now();
        acc[3] = (t1 - t0).as_secs_f64();
        acc[4] = (t2 - t1).as_secs_f64();
        acc[5] = (t3 - t2).as_secs_f64();
        for (b, a) in st.iter_mut().zip(acc) {
            *b = b.min(a);
        }
        sizes = (fs.points.len(), ft.points.len());
    }
    let ms = |s: f64| s * 1e3;
    println!(
        "marr stages (best of {repeat}, both clouds): voxel {:.1} ms, normals {:.1} ms, FPFH {:.1} ms; prepare_features x2 {:.1} ms, matching {:.1} ms, RANSAC {:.1} ms ({} + {} points)",
        ms(st[0]), ms(st[1]), ms(st[2]), ms(st[3]), ms(st[4]), ms(st[5]), sizes.0, sizes.1
    );
    let (a, d) = pose_difference(&r.coarse_target_from_source, &truth);
    println!(
        "marr   FPFH+RANSAC {s}->{t}: {:.1} ms (best of {repeat}), error {:.3} deg {:.3} mm, fitness {:.3}, {} iterations, {} threads",
        best * 1e3, a.to_degrees(), d * 1e3, r.fitness, r.iterations, rayon::current_num_threads()
    );
    if std::env::var_os("MARR_BENCH_NO_PEER").is_some() {
        return;
    }
    let out = Command::new("python3")
        .arg("-c")
        .arg(PEER)
        .arg(dir.join(s))
        .arg(dir.join(t))
        .arg(voxel.to_string())
        .arg(repeat.to_string())
        .output();
    let out = match out {
        Ok(o) if o.status.success() => o,
        Ok(o) => {
            let err = String::from_utf8_lossy(&o.stderr);
            println!("open3d not available: {}", err.lines().last().unwrap_or(""));
            return;
        }
        Err(e) => {
            println!("open3d not available: cannot start python3: {e}");
            return;
        }
    };
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("peer json");
    let secs = v["seconds"].as_f64().expect("seconds");
    let rows = v["T"].as_array().expect("T");
    let m = Matrix4::from_fn(|i, j| rows[i][j].as_f64().expect("number"));
    let pose = marr_geom::transform::isometry_from_matrix(&m).expect("rigid");
    let (pa, pd) = pose_difference(&pose, &truth);
    println!(
        "open3d {} FPFH+RANSAC: {:.1} ms (best of {repeat}), error {:.3} deg {:.3} mm, fitness {:.3}",
        v["version"].as_str().unwrap_or("?"),
        secs * 1e3,
        pa.to_degrees(),
        pd * 1e3,
        v["fitness"].as_f64().unwrap_or(f64::NAN)
    );
    println!("speed-up (open3d / marr): {:.2}x", secs / best);
}
