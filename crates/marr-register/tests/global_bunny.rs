//! Global alignment (FPFH + RANSAC) on real scans with ground truth: the Stanford bunny
//! neighbouring pairs (bun.conf) from the identity, and Open3D's `cloud_bin_0/1` pair from a
//! random rotation.

use marr_geom::transform::pose_difference;
use marr_geom::PointCloud;
use marr_register::global::{
    register_global, GlobalParams, GlobalResult, GlobalStopReason, GlobalTimings,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use std::path::Path;

/// Neighbouring scan pairs (source, target), the same as the ICP tests use (chosen there by
/// measured overlap at the bun.conf poses: 0.31 to 0.91).
const PAIRS: [(&str, &str); 7] = [
    ("bun045.ply", "bun000.ply"),
    ("bun090.ply", "bun045.ply"),
    ("bun180.ply", "bun090.ply"),
    ("bun315.ply", "bun000.ply"),
    ("chin.ply", "bun315.ply"),
    ("ear_back.ply", "bun180.ply"),
    ("top2.ply", "bun180.ply"),
];

/// A scan in its own frame; the Cyberware scanner looks down the scan's -z axis, so the
/// viewpoint (for normal signs) is put 1 m up +z.
fn load_scan(dir: &Path, name: &str) -> PointCloud {
    let doc = marr_io::read_path(&dir.join(name), &Default::default()).expect("scan reads");
    let marr_io::Geometry::Range(r) = doc.geometry else {
        panic!("{name} is not a range image")
    };
    let mut c = r.to_cloud();
    c.viewpoint = Some(Isometry3::translation(0.0, 0.0, 1.0));
    c
}

fn truth(dir: &Path, source: &str, target: &str) -> Isometry3<f64> {
    let conf = marr_io::conf::read_conf(&dir.join("bun.conf")).expect("bun.conf");
    let ws = conf.view(source).expect("source in conf").world_from_scan;
    let wt = conf.view(target).expect("target in conf").world_from_scan;
    wt.inverse() * ws
}

#[test]
fn bunny_pairs_global_from_identity() {
    let Some(dir) = marr_testkit::data_path("stanford-bunny/data") else {
        return;
    };
    let params = GlobalParams {
        refine: None,
        ..GlobalParams::for_voxel(0.003)
    };
    let mut ok = 0;
    let mut table =
        String::from("pair               corr  inl  iters  fitness  rot_deg  trans_mm\n");
    for (s, t) in PAIRS {
        let src = load_scan(&dir, s);
        let tgt = load_scan(&dir, t);
        let r = register_global(&src, &tgt, &params).expect("global");
        let gt = truth(&dir, s, t);
        let (a, d) = pose_difference(&r.coarse_target_from_source, &gt);
        let a_deg = a.to_degrees();
        if a_deg < 2.0 {
            ok += 1;
        }
        table += &format!(
            "{s:>9}->{t:<9} {:5} {:4} {:6} {:7.3} {:8.3} {:9.2}\n",
            r.correspondences,
            r.correspondence_inliers,
            r.iterations,
            r.fitness,
            a_deg,
            d * 1e3
        );
        assert_ne!(
            r.stop_reason,
            GlobalStopReason::NoConsistentSample,
            "{s}->{t}"
        );
    }
    eprintln!("{table}");
    assert!(
        ok * 10 >= PAIRS.len() * 8,
        "global alignment within 2 degrees on {ok} of {} pairs, need 80 %:\n{table}",
        PAIRS.len()
    );
}

fn load_cloud(rel: &str) -> Option<PointCloud> {
    let path = marr_testkit::data_path(rel)?;
    let doc = marr_io::read_path(&path, &Default::default()).expect("file reads");
    match doc.geometry {
        marr_io::Geometry::Cloud(c) => Some(c),
        _ => panic!("{rel} is an unorganised cloud"),
    }
}

/// Open3D's global-registration tutorial pair. The fragments are already in a common frame:
/// Open3D's own point-to-plane ICP from the identity (gate 5 cm) moves them by only 0.51
/// degrees / 2.2 cm, so the truth is the identity to about that. The source is moved by a
/// large random rigid motion `m`; global alignment must return about `m^-1`.
#[test]
fn cloud_bin_pair_from_random_rotation() {
    let (Some(src), Some(tgt)) = (
        load_cloud("open3d-testdata/Feature/cloud_bin_0.pcd"),
        load_cloud("open3d-testdata/Feature/cloud_bin_1.pcd"),
    ) else {
        return;
    };
    let params = GlobalParams::for_voxel(0.05);
    for (seed, m) in [
        Isometry3::from_parts(
            Translation3::new(0.7, -1.5, 0.4),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 2.3),
        ),
        Isometry3::from_parts(
            Translation3::new(-2.0, 0.2, 3.0),
            UnitQuaternion::from_euler_angles(-1.0, 0.6, 2.8),
        ),
    ]
    .into_iter()
    .enumerate()
    {
        let mut moved = src.clone();
        for p in &mut moved.points {
            *p = m * *p;
        }
        for n in moved.normals.as_mut().expect("normals in the file") {
            *n = m.rotation * *n;
        }
        let r = register_global(
            &moved,
            &tgt,
            &GlobalParams {
                seed: seed as u64,
                ..params.clone()
            },
        )
        .expect("global");
        // target_from_source * m should be the identity.
        let (a0, d0) = pose_difference(&(r.coarse_target_from_source * m), &Isometry3::identity());
        let (a, d) = pose_difference(&(r.target_from_source * m), &Isometry3::identity());
        eprintln!(
            "cloud_bin motion {seed}: {} corr, {} inliers, {} iters, fitness {:.3}; coarse {:.2} deg {:.1} mm; refined {:.2} deg {:.1} mm",
            r.correspondences, r.correspondence_inliers, r.iterations, r.fitness,
            a0.to_degrees(), d0 * 1e3, a.to_degrees(), d * 1e3
        );
        assert!(
            a0.to_degrees() < 3.0 && d0 < 0.08,
            "coarse pose off the identity by {:.2} deg / {:.1} mm (need < 3 deg / 80 mm)",
            a0.to_degrees(),
            d0 * 1e3
        );
        assert!(
            a.to_degrees() < 1.0 && d < 0.04,
            "refined pose off the identity by {:.2} deg / {:.1} mm (need < 1 deg / 40 mm; Open3D's ICP gives 0.51 deg / 22 mm)",
            a.to_degrees(),
            d * 1e3
        );
        assert!(r.fitness > 0.3, "fitness {}", r.fitness);
    }
}

/// The whole pipeline (voxels, normals, FPFH grid search, GEMM matching, RANSAC) gives the
/// same result with one worker thread as with the default pool.
#[test]
fn bunny_pair_deterministic_across_thread_counts() {
    let Some(dir) = marr_testkit::data_path("stanford-bunny/data") else {
        return;
    };
    let (src, tgt) = (load_scan(&dir, "bun045.ply"), load_scan(&dir, "bun000.ply"));
    let params = GlobalParams {
        refine: None,
        seed: 42,
        ..GlobalParams::for_voxel(0.003)
    };
    let many = register_global(&src, &tgt, &params).expect("global");
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool")
        .install(|| register_global(&src, &tgt, &params))
        .expect("global");
    // Everything but the wall-clock stage timings.
    let untimed = |r: &GlobalResult| GlobalResult {
        timings: GlobalTimings::default(),
        ..r.clone()
    };
    assert_eq!(
        untimed(&many),
        untimed(&one),
        "{} threads vs 1 thread",
        rayon::current_num_threads()
    );
    let (a, _) = pose_difference(
        &many.coarse_target_from_source,
        &truth(&dir, "bun045.ply", "bun000.ply"),
    );
    assert!(
        a.to_degrees() < 2.0,
        "seed 42: {:.3} deg off bun.conf (need < 2)",
        a.to_degrees()
    );
}
