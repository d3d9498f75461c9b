//! ICP and merging on Open3D's four Redwood depth frames (`open3d-testdata/RGBD`) against
//! the reference poses of `odometry.log` ("good reference poses, not survey-grade truth":
//! frame-to-frame they agree with the depth data to about 1.5 cm, see below).

use marr::pipelines::merge::{merge_views, parse_poses_log, MergeParams};
use marr::pipelines::register::{register_geometries, RegisterRequest};
use marr_geom::transform::pose_difference;
use nalgebra::Isometry3;
use std::path::{Path, PathBuf};

fn dir() -> Option<PathBuf> {
    marr_testkit::data_path("open3d-testdata")
}

fn read_options(d: &Path) -> marr_io::ReadOptions {
    let cam = marr_io::depth::read_intrinsics_json(&d.join("camera_primesense.json"))
        .expect("camera_primesense.json");
    marr_io::ReadOptions {
        intrinsics: Some(cam.intrinsics),
        depth_units_per_m: 1000.0,
        ..Default::default()
    }
}

fn frame(d: &Path, i: usize) -> PathBuf {
    d.join(format!("RGBD/depth/{i:05}.png"))
}

/// Camera-to-world poses of frames 0-3 from `odometry.log` (its fifth record is ignored).
fn reference(d: &Path) -> Vec<Isometry3<f64>> {
    let p = d.join("RGBD/odometry.log");
    let text = std::fs::read_to_string(&p).expect("odometry.log");
    parse_poses_log(&text, &p, 4)
        .expect("log parses")
        .into_iter()
        .map(|x| x.expect("a pose for each of the four frames"))
        .collect()
}

/// Frames 2 -> 0 and 3 -> 0 (46 and 70 mm, 1.5 and 2.2 degrees apart) from the identity with
/// the default point-to-plane ICP. Measured: 4.73 mm / 0.160 deg and 4.61 mm / 0.143 deg
/// from the reference (Open3D 0.20 `registration_icp` point-to-plane, 10 mm gate, normals
/// from 30 neighbours within 5 cm: 3.8 mm / 0.15 deg on 3 -> 0). Before the kernel-scale
/// floor and the automatic levels for organised sources, 3 -> 0 stopped at the iteration
/// cap 68 mm off, and with the MAD taken over all residuals 1 -> 0 "converged" at the
/// identity after one iteration (more than half the pairs of two frames of a static
/// scene have residual exactly 0).
#[test]
fn redwood_frames_register_from_the_identity() {
    let Some(d) = dir() else { return };
    let opts = read_options(&d);
    let refs = reference(&d);
    let read = |i| {
        marr_io::read_path(&frame(&d, i), &opts)
            .expect("depth frame")
            .geometry
    };
    let target = read(0);
    for s in [2, 3] {
        let out = register_geometries(
            &read(s),
            &target,
            &RegisterRequest {
                params: Default::default(),
                init: None,
            },
        )
        .expect("register");
        let truth = refs[0].inverse() * refs[s];
        let (a0, d0) = pose_difference(&Isometry3::identity(), &truth);
        let (a, dist) = pose_difference(&out.result.target_from_source, &truth);
        eprintln!(
            "{s} -> 0: start {:.3} deg {:.1} mm, result {:.3} deg {:.2} mm, {:?} after {}",
            a0.to_degrees(),
            d0 * 1e3,
            a.to_degrees(),
            dist * 1e3,
            out.result.stop_reason,
            out.result.iterations
        );
        assert!(
            out.result.converged(),
            "{s} -> 0: {:?}",
            out.result.stop_reason
        );
        assert!(
            a.to_degrees() < 0.3 && dist < 0.008,
            "{s} -> 0: {:.3} deg / {:.2} mm from odometry.log, bound 0.3 deg / 8 mm",
            a.to_degrees(),
            dist * 1e3
        );
    }
}

/// Merging with no poses (global alignment, then ICP and joint refinement). The
/// bunny-tuned lengths are scaled x8 for the frames' 3-4 mm spacing (unscaled, FPFH
/// matching over 200,000 points a frame asked for 24 GB and was killed).
///
/// - Frames 0 + 3: 4.05 mm / 0.170 deg from the reference (pairwise `register`: 4.61 mm).
/// - Frames 0 + 1 (23 mm apart): 15.2 mm / 0.72 deg, the pairwise optimum (Open3D's
///   point-to-plane ICP lands 8.7-13 mm from the reference too). The joint refinement is
///   skipped with a reason: its boundary test rejects the links of these terraced depth
///   frames and the normal equations are singular; the sequential poses are written.
/// - All four frames: 15.0 / 30.1 / 17.5 mm and 0.67 / 1.32 / 0.77 deg for frames 1-3,
///   each closer than the identity (23 / 47 / 70 mm, 0.73 / 1.46 / 2.21 deg) but frame 2
///   is 30 mm off where the pair 0 + 2 alone comes within 3.8 mm: frame 1's 15 mm enters
///   the model frame 2 is registered against. Known limitation, asserted as measured so
///   a regression shows.
#[test]
fn redwood_frames_merge_without_poses() {
    let Some(d) = dir() else { return };
    let refs = reference(&d);
    let params = MergeParams {
        read_options: read_options(&d),
        ..Default::default()
    };
    let run = |frames: &[usize], bounds: &[(f64, f64)]| {
        let paths: Vec<PathBuf> = frames.iter().map(|&i| frame(&d, i)).collect();
        let out = merge_views(&paths, None, &params).expect("merge");
        assert_eq!(
            out.summary.length_scale, 8.0,
            "lengths scaled for the spacing"
        );
        for (k, &(deg, mm)) in bounds.iter().enumerate().map(|(k, b)| (k + 1, b)) {
            let got = out.world_from_view[0].inverse() * out.world_from_view[k];
            let truth = refs[frames[0]].inverse() * refs[frames[k]];
            let (a, dist) = pose_difference(&got, &truth);
            eprintln!(
                "{frames:?} frame {}: {:.3} deg {:.2} mm",
                frames[k],
                a.to_degrees(),
                dist * 1e3
            );
            assert!(
                a.to_degrees() < deg && dist * 1e3 < mm,
                "{frames:?} frame {}: {:.3} deg / {:.2} mm from odometry.log, bound {deg} deg / {mm} mm",
                frames[k],
                a.to_degrees(),
                dist * 1e3
            );
        }
        out
    };
    let pair = run(&[0, 3], &[(0.25, 6.0)]);
    assert!(
        pair.summary.joint_skipped.is_none(),
        "{:?}",
        pair.summary.joint_skipped
    );
    run(&[0, 1], &[(0.9, 18.0)]);
    run(&[0, 1, 2, 3], &[(0.9, 18.0), (1.4, 33.0), (0.9, 20.0)]);
}

/// The `.log` reader: records by frame id, malformed input named by line.
#[test]
fn trajectory_log_errors_name_the_line() {
    let p = Path::new("t.log");
    let ok = "0 0 1\n1 0 0 1\n0 1 0 2\n0 0 1 3\n0 0 0 1\n";
    let poses = parse_poses_log(ok, p, 2).expect("parses");
    assert_eq!(poses[0].expect("frame 0").translation.vector.z, 3.0);
    assert!(poses[1].is_none());
    for (bad, needle) in [
        ("0 0\n", "line 1"),
        ("0 0 1\n1 0 0 1\n0 1 0 2\n", "ends after 2"),
        ("0 0 1\n1 0 0 1\n0 1 x 2\n0 0 1 3\n0 0 0 1\n", "line 3"),
        ("0 0 1\n2 0 0 1\n0 1 0 2\n0 0 1 3\n0 0 0 1\n", "line 1"),
        ("", "no pose records"),
    ] {
        let e = parse_poses_log(bad, p, 2).expect_err(bad).to_string();
        assert!(e.contains(needle), "{bad:?}: {e}");
    }
}
