//! ICP accuracy on the Stanford bunny scans against bun.conf (issue 5 acceptance), and the
//! Open3D `cloud_bin` fragment pair.
mod icp_common;

use icp_common::*;
use marr_geom::transform::pose_difference;
use marr_register::icp::{register_icp, IcpParams, IcpTarget, Multiscale, StopReason};
use nalgebra::Isometry3;

/// Measured (seeds 100-106; degrees / mm from bun.conf, from the perturbed start and from
/// the truth itself):
/// ```text
/// bun045->bun000  0.081 0.115 | 0.081 0.115     bun090->bun045  0.069 0.066 | 0.069 0.066
/// bun180->bun090  0.248 0.309 | 0.248 0.309     bun315->bun000  0.070 0.091 | 0.070 0.091
/// chin->bun315    0.104 0.260 | 0.104 0.260     ear_back->180   0.134 0.126 | 0.133 0.125
/// top2->bun180    0.069 0.124 | 0.069 0.124
/// ```
/// Worst pair 180->090 (31 % overlap): started at the truth it settles at the same pairwise
/// optimum, so its 0.25 degrees are the pairwise-vs-joint offset the issue describes, not a
/// convergence failure.
#[test]
fn bunny_pairs_point_to_plane_from_5deg_5mm() {
    let Some(dir) = bunny_dir() else { return };
    let params = bunny_plane_params();
    println!("pair                      start(deg, mm)  icp(deg, mm)    from truth(deg, mm)  rmse mm  fitness  it  stop");
    let mut failures = Vec::new();
    for (k, (s, t)) in PAIRS.iter().enumerate() {
        let PairRun {
            truth: gt,
            init,
            from_init: r,
            from_truth: r_truth,
        } = run_pair(&dir, k, &params);
        let (a0, t0) = pose_difference(&init, &gt);
        let (a, d) = pose_difference(&r.target_from_source, &gt);
        let (at, dt) = pose_difference(&r_truth.target_from_source, &gt);
        println!(
            "{:>12}->{:<12} {:5.2} {:5.2}     {:6.3} {:6.3}   {:6.3} {:6.3}        {:6.3}   {:.2}  {:3}  {:?}",
            s,
            t,
            a0.to_degrees(),
            t0 * 1e3,
            a.to_degrees(),
            d * 1e3,
            at.to_degrees(),
            dt * 1e3,
            r.rmse_m * 1e3,
            r.inlier_fraction,
            r.iterations,
            r.stop_reason
        );
        if r.stop_reason != StopReason::Converged || a.to_degrees() > 0.25 || d > 0.5e-3 {
            failures.push(format!(
                "{s}->{t}: {:.3} deg {:.3} mm {:?}",
                a.to_degrees(),
                d * 1e3,
                r.stop_reason
            ));
        }
    }
    assert!(
        failures.is_empty(),
        "pairs not Converged within 0.25 deg / 0.5 mm of bun.conf from a 5 deg / 5 mm start: {failures:?}"
    );
}

/// Seed 002 §2.1: "the rejection angle could be dynamically set, and lowered as the matching
/// process converges". The seven pairs from the same 5 deg / 5 mm starts, with the angle fixed
/// at 10 deg and lowered from 10 to 5 deg once the last level converged
/// ([`IcpParams::normal_compatibility_final_rad`]); the table says what lowering changes (the
/// comparison the issue asks for). Measured: mean 0.110 deg / 0.156 mm fixed, 0.115 deg /
/// 0.160 mm lowered; chin->bun315 improves (0.106 -> 0.078 deg), the 31 %-overlap pair
/// bun180->bun090 worsens (0.247 -> 0.288 deg): the tighter test drops the few pairs that
/// hold its narrow overlap. So the default stays a fixed angle, and the lowered runs must
/// converge within 0.3 deg / 0.5 mm.
#[test]
fn bunny_pairs_with_the_rejection_angle_lowered_from_10_to_5_deg() {
    let Some(dir) = bunny_dir() else { return };
    let fixed = bunny_plane_params();
    let lowered = IcpParams {
        normal_compatibility_final_rad: Some(5f64.to_radians()),
        ..fixed.clone()
    };
    println!(
        "pair                       fixed 10 deg (deg, mm, it)   lowered 10 -> 5 deg (deg, mm, it)"
    );
    let (mut sum_fixed, mut sum_lowered) = ((0.0, 0.0), (0.0, 0.0));
    let mut failures = Vec::new();
    for (k, (s, t)) in PAIRS.iter().enumerate() {
        let a = run_pair(&dir, k, &fixed);
        let b = run_pair(&dir, k, &lowered);
        assert!(!a.from_init.normal_angle_lowered);
        assert!(
            b.from_init.normal_angle_lowered,
            "{s}->{t}: the angle was never lowered ({:?})",
            b.from_init.stop_reason
        );
        let (fa, fd) = pose_difference(&a.from_init.target_from_source, &a.truth);
        let (la, ld) = pose_difference(&b.from_init.target_from_source, &b.truth);
        println!(
            "{s:>12}->{t:<12}   {:6.3} {:6.3} {:3}               {:6.3} {:6.3} {:3}  {:?}",
            fa.to_degrees(),
            fd * 1e3,
            a.from_init.iterations,
            la.to_degrees(),
            ld * 1e3,
            b.from_init.iterations,
            b.from_init.stop_reason
        );
        sum_fixed.0 += fa.to_degrees() / PAIRS.len() as f64;
        sum_fixed.1 += fd * 1e3 / PAIRS.len() as f64;
        sum_lowered.0 += la.to_degrees() / PAIRS.len() as f64;
        sum_lowered.1 += ld * 1e3 / PAIRS.len() as f64;
        if b.from_init.stop_reason != StopReason::Converged || la.to_degrees() > 0.3 || ld > 0.5e-3
        {
            failures.push(format!(
                "{s}->{t}: {:.3} deg {:.3} mm",
                la.to_degrees(),
                ld * 1e3
            ));
        }
    }
    println!(
        "mean error: fixed {:.3} deg {:.3} mm, lowered {:.3} deg {:.3} mm",
        sum_fixed.0, sum_fixed.1, sum_lowered.0, sum_lowered.1
    );
    assert!(failures.is_empty(), "lowered angle: {failures:?}");
}

/// The Open3D fragments are already in a common frame (identity is about right; median
/// nearest-neighbour distance 2.5 cm per PROVENANCE). ICP from the identity with a 5 cm
/// gate (the fragments are 5 mm-voxel indoor scans) must not diverge and must not move far
/// from the identity.
#[test]
fn open3d_cloud_bin_pair_from_identity() {
    let (Some(p0), Some(p1)) = (
        marr_testkit::data_path("open3d-testdata/Feature/cloud_bin_0.pcd"),
        marr_testkit::data_path("open3d-testdata/Feature/cloud_bin_1.pcd"),
    ) else {
        return;
    };
    let read =
        |p: &std::path::Path| match marr_io::read_path(p, &Default::default()).unwrap().geometry {
            marr_io::Geometry::Cloud(c) => c,
            marr_io::Geometry::Range(r) => r.to_cloud(),
            marr_io::Geometry::Mesh(_) => panic!("unexpected mesh"),
        };
    let (src, tgt) = (read(&p0), read(&p1));
    assert!(tgt.normals.is_some(), "cloud_bin files carry normals");
    let params = IcpParams {
        max_correspondence_distance_m: 0.05,
        multiscale: Multiscale::Off,
        ..Default::default()
    };
    let target = IcpTarget::from_cloud(&tgt).unwrap();
    let r = register_icp(&src, &target, &Isometry3::identity(), &params).unwrap();
    let (a, d) = pose_difference(&r.target_from_source, &Isometry3::identity());
    let first = r.history.first().map_or(f64::NAN, |h| h.rmse_m);
    println!(
        "cloud_bin_0 -> cloud_bin_1: {:?} after {} iterations, rmse {:.2} mm (start {:.2} mm), fitness {:.3}, moved {:.3} deg / {:.2} mm",
        r.stop_reason,
        r.iterations,
        r.rmse_m * 1e3,
        first * 1e3,
        r.inlier_fraction,
        a.to_degrees(),
        d * 1e3
    );
    assert_eq!(
        r.stop_reason,
        StopReason::Converged,
        "ICP from identity must converge"
    );
    assert!(
        r.rmse_m <= first,
        "rmse must not grow: {} > {first} m",
        r.rmse_m
    );
    assert!(
        a.to_degrees() < 5.0 && d < 0.05,
        "the fragments share a frame: ICP must stay within 5 deg / 5 cm of identity, moved {:.2} deg / {:.1} mm",
        a.to_degrees(),
        d * 1e3
    );
}

/// The bench pair (bun000 -> bun045, 5 deg / 5 mm off, 5 mm gate, 30 iterations) gives the
/// bit-identical result on 1, 2 and 3 rayon threads (the passes split into fixed chunks
/// and sum them in chunk order), converged within 0.15 deg / 0.2 mm of bun.conf.
#[test]
fn bench_pair_is_deterministic_across_thread_counts() {
    let Some(dir) = bunny_dir() else {
        return;
    };
    let (s, t) = ("bun000.ply", "bun045.ply");
    let src = load_scan(&dir, s);
    let tgt = load_scan(&dir, t);
    let truth = truth(&dir, s, t);
    let init = perturb(&truth, &src, 5f64.to_radians(), 0.005, 7);
    let params = IcpParams {
        max_correspondence_distance_m: 0.005,
        max_iterations: 30,
        multiscale: Multiscale::Off,
        ..Default::default()
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let target = IcpTarget::from_cloud(&tgt).unwrap();
            register_icp(&src, &target, &init, &params).unwrap()
        })
    };
    let one = run(1);
    for threads in [2, 3] {
        let r = run(threads);
        assert_eq!(
            (r.target_from_source, r.rmse_m.to_bits(), r.iterations),
            (one.target_from_source, one.rmse_m.to_bits(), one.iterations),
            "{threads} threads differ from 1 thread"
        );
        assert_eq!(r.history, one.history, "{threads} threads: history differs");
    }
    let (a, d) = pose_difference(&one.target_from_source, &truth);
    assert_eq!(one.stop_reason, StopReason::Converged);
    assert!(
        a.to_degrees() < 0.15 && d < 0.0002,
        "bench pair off by {:.3} deg / {:.3} mm (want < 0.15 deg / 0.2 mm)",
        a.to_degrees(),
        d * 1e3
    );
}
