//! ECV pose (seed 004 §5.3, issue 15 item 8) between Open3D's Redwood RGB-D frames, against
//! `odometry.log`, with marr's FPFH + RANSAC on the same pairs in the same run; and on
//! simulated views with exact truth.

#![allow(clippy::unwrap_used)]

use marr_ecv::{build_hierarchy, EcvLevel, EcvParams, Hierarchy};
use marr_geom::Isometry3;
use marr_io::rgbd::read_rgbd_frame;
use marr_io::ReadOptions;
use marr_recognize::ecv_pose::{ecv_pose, EcvPoseParams};

/// Rotation (degrees) and translation (metres) between two poses.
fn pose_difference(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let (r, t) = marr_geom::transform::pose_difference(a, b);
    (r.to_degrees(), t)
}
use marr_register::global::{register_global, GlobalParams, GlobalStopReason};

struct Frames {
    images: Vec<marr_geom::RangeImage>,
    hierarchies: Vec<Hierarchy>,
    /// Camera-to-world of each frame (`odometry.log`).
    world_from: Vec<Isometry3<f64>>,
}

fn redwood() -> Option<Frames> {
    let dir = marr_testkit::data_path("open3d-testdata/RGBD")?;
    let cam = marr_testkit::data_path("open3d-testdata/camera_primesense.json")?;
    let k = marr_io::depth::read_intrinsics_json(&cam).unwrap();
    let opts = ReadOptions {
        intrinsics: Some(k.intrinsics),
        intrinsics_size: Some((k.width, k.height)),
        ..Default::default()
    };
    let log = dir.join("odometry.log");
    let text = std::fs::read_to_string(&log).unwrap();
    let world_from: Vec<Isometry3<f64>> = marr_io::pose::parse_poses_log(&text, &log, 4)
        .unwrap()
        .into_iter()
        .map(Option::unwrap)
        .collect();
    let mut images = Vec::new();
    let mut hierarchies = Vec::new();
    for i in 0..4 {
        let f = read_rgbd_frame(&dir.join(format!("depth/{i:05}.png")), None, &opts).unwrap();
        hierarchies
            .push(build_hierarchy(&f.image, &EcvParams::default(), EcvLevel::Texlets).unwrap());
        images.push(f.image);
    }
    Some(Frames {
        images,
        hierarchies,
        world_from,
    })
}

/// Every ordered pair of the four frames posed from texlet descriptors with no initial
/// guess, within 1 deg / 1 cm of `odometry.log` (measured 2026-12-24: 0.06-0.12 deg,
/// 0.3-3.0 mm); on the six pairs s < t, marr's FPFH + RANSAC (+ ICP, the `register --global`
/// path) in the same run, whose median error must not be smaller (measured: 3.6-17 mm;
/// ECV 0.4-2.6 mm). These frames are at most 70 mm / 2.2 deg apart; the 90 mm /
/// 3 deg pairs are the simulated ones below.
#[test]
fn redwood_pairs_posed_from_texlet_descriptors() {
    let Some(f) = redwood() else {
        return;
    };
    let mut ecv_mm = Vec::new();
    let mut fpfh_mm = Vec::new();
    for s in 0..4 {
        for t in 0..4 {
            if s == t {
                continue;
            }
            let truth = f.world_from[t].inverse() * f.world_from[s];
            let (apart_deg, apart_m) = pose_difference(&Isometry3::identity(), &truth);
            let p = ecv_pose(
                &f.hierarchies[s],
                &f.hierarchies[t],
                &EcvPoseParams::default(),
            )
            .unwrap();
            let (d, m) = pose_difference(&truth, &p.target_from_source);
            println!(
                "{s} -> {t}: apart {apart_deg:.2} deg {:.0} mm | ECV {d:.3} deg {:.1} mm, {} matches, {} inliers, validation {:.2}, {:.2} s",
                apart_m * 1e3,
                m * 1e3,
                p.matches,
                p.inliers,
                p.validation,
                p.timings.total_s
            );
            assert!(
                d <= 1.0 && m <= 0.01,
                "{s} -> {t}: {d:.3} deg / {:.1} mm off",
                m * 1e3
            );
            if s > t {
                continue;
            }
            ecv_mm.push(m * 1e3);
            let (src, tgt) = (f.images[s].to_cloud(), f.images[t].to_cloud());
            let diag = tgt.bounding_box().map(|b| b.diagonal()).unwrap();
            let g = register_global(&src, &tgt, &GlobalParams::for_voxel(diag / 70.0)).unwrap();
            let found = matches!(
                g.stop_reason,
                GlobalStopReason::Confidence | GlobalStopReason::MaxIterations
            );
            let (gd, gm) = if found {
                pose_difference(&truth, &g.target_from_source)
            } else {
                (f64::INFINITY, f64::INFINITY)
            };
            println!("        FPFH + RANSAC + ICP {gd:.3} deg {:.1} mm", gm * 1e3);
            fpfh_mm.push(gm * 1e3);
        }
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (e, g) = (median(ecv_mm), median(fpfh_mm));
    println!("median translation error: ECV {e:.1} mm, FPFH + RANSAC {g:.1} mm");
    assert!(e <= g, "ECV {e:.1} mm vs FPFH + RANSAC {g:.1} mm");
}

/// The simulator's textured room seen from `eye` toward `at`, 4 mm noise, its hierarchy.
fn room_view(eye: [f64; 3], at: [f64; 3], seed: u64) -> (Hierarchy, Isometry3<f64>) {
    use marr_geom::{Point3, Vector3};
    let world_from_sensor =
        marr_sim::analytic::look_at(&Point3::from(eye), &Point3::from(at), &-Vector3::y());
    let s = marr_sim::room::scan_textured_room(&world_from_sensor, 0.004, seed).unwrap();
    let h = build_hierarchy(&s.image, &EcvParams::default(), EcvLevel::Texlets).unwrap();
    (h, world_from_sensor)
}

/// Simulated pairs 90-300 mm and 3-15 degrees apart, exact truth: within 1 deg / 1 cm.
#[test]
fn simulated_pairs_far_apart_posed_within_a_degree_and_a_centimetre() {
    let (h0, w0) = room_view([0.0, 0.0, 0.0], [0.0, 0.1, 2.5], 1);
    for (k, (eye, at)) in [
        ([0.09, 0.0, 0.0], [0.0, 0.1, 2.5]),
        ([0.15, -0.05, 0.05], [0.25, 0.1, 2.5]),
        ([-0.25, 0.0, 0.1], [-0.35, 0.2, 2.5]),
        ([0.3, 0.05, -0.1], [0.8, 0.0, 2.5]),
    ]
    .into_iter()
    .enumerate()
    {
        let (h1, w1) = room_view(eye, at, 2 + k as u64);
        let truth = w0.inverse() * w1;
        let (apart_deg, apart_m) = pose_difference(&Isometry3::identity(), &truth);
        assert!(apart_m >= 0.09 || apart_deg >= 3.0, "pair {k} is too close");
        let p = ecv_pose(&h1, &h0, &EcvPoseParams::default()).unwrap();
        let (d, m) = pose_difference(&truth, &p.target_from_source);
        println!(
            "pair {k}: apart {apart_deg:.1} deg {:.0} mm: error {d:.3} deg {:.1} mm, {} matches, {} inliers, validation {:.2}, {:.2} s",
            apart_m * 1e3,
            m * 1e3,
            p.matches,
            p.inliers,
            p.validation,
            p.timings.total_s
        );
        assert!(
            d <= 1.0 && m <= 0.01,
            "pair {k}: {d:.3} deg / {:.1} mm off",
            m * 1e3
        );
    }
}

/// A view without depth has no texlets: a typed error naming the counts, not a panic.
#[test]
fn views_without_texlets_are_refused() {
    use marr_geom::{PinholeIntrinsics, RangeImage, SensorModel};
    let (h0, _) = room_view([0.0, 0.0, 0.0], [0.0, 0.1, 2.5], 1);
    let empty = RangeImage::new(
        640,
        480,
        SensorModel::Pinhole(PinholeIntrinsics::PRIMESENSE),
    );
    let h = build_hierarchy(&empty, &EcvParams::default(), EcvLevel::Texlets).unwrap();
    let e = ecv_pose(&h, &h0, &EcvPoseParams::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("too few 3D texlets") && e.contains("source 0"),
        "{e}"
    );
    let bad = EcvPoseParams {
        confidence: 1.0,
        ..Default::default()
    };
    assert!(ecv_pose(&h0, &h0, &bad).is_err());
}
