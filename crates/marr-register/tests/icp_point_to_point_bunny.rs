//! Point-to-point ICP (Horn's closed form, seed 002 eq. 1) on the Stanford bunny pairs
//! against bun.conf. QA found it "converged" 4-5 degrees off truth with a rising error: the
//! relative change of the gated error levelled off (or rose) while the pose still slid, and
//! the stop took that for convergence.
mod icp_common;

use icp_common::*;
use marr_geom::transform::pose_difference;
use marr_register::icp::{register_icp, IcpMethod, IcpParams, IcpTarget, StopReason};

fn p2p() -> IcpParams {
    IcpParams {
        method: IcpMethod::PointToPoint,
        ..Default::default()
    }
}

/// Default point-to-point parameters (10 mm gate, Tukey, 10-degree normal test, the automatic
/// three levels) from 5 deg / 5 mm off bun.conf (seeds 100-106, as the point-to-plane test).
/// Measured (degrees / mm from bun.conf; the same from the truth; between the two results;
/// iterations over the levels):
/// ```text
/// bun045->bun000  0.099 0.119 | 0.069 0.081 | 0.033 0.042  18
/// bun090->bun045  0.062 0.134 | 0.082 0.160 | 0.027 0.033  29
/// bun180->bun090  0.425 0.561 | 0.366 0.463 | 0.069 0.104  24
/// bun315->bun000  0.054 0.100 | 0.050 0.083 | 0.020 0.019  16
/// chin->bun315    0.095 0.265 | 0.098 0.266 | 0.005 0.007  30
/// ear_back->180   0.088 0.108 | 0.063 0.074 | 0.033 0.044  24
/// top2->bun180    0.038 0.042 | 0.039 0.065 | 0.026 0.045  24
/// ```
/// (One level, before the organised scans got the automatic levels: bun180->bun090 0.371 /
/// 0.464, the others within 0.12 deg.) Every run reaches the fixed point a run started at
/// the truth reaches (within 0.07 deg / 0.11 mm). bun180->bun090 (31 % overlap) has its
/// point-to-point optimum 0.37 deg off bun.conf even started there: the pairwise bias, not
/// a convergence failure.
#[test]
fn bunny_pairs_point_to_point_from_5deg_5mm() {
    let Some(dir) = bunny_dir() else { return };
    let params = p2p();
    println!("pair                       icp(deg, mm)   from truth(deg, mm)  between  it  stop");
    let mut failures = Vec::new();
    for (k, (s, t)) in PAIRS.iter().enumerate() {
        let PairRun {
            truth: gt,
            from_init: r,
            from_truth: r_truth,
            ..
        } = run_pair(&dir, k, &params);
        let (a, d) = pose_difference(&r.target_from_source, &gt);
        let (at, dt) = pose_difference(&r_truth.target_from_source, &gt);
        let (ab, db) = pose_difference(&r.target_from_source, &r_truth.target_from_source);
        println!(
            "{:>12}->{:<12} {:6.3} {:6.3}   {:6.3} {:6.3}   {:6.3} {:6.3}  {:3}  {:?}",
            s,
            t,
            a.to_degrees(),
            d * 1e3,
            at.to_degrees(),
            dt * 1e3,
            ab.to_degrees(),
            db * 1e3,
            r.iterations,
            r.stop_reason
        );
        // The pairwise optimum of the 31 %-overlap ring step is 0.35 deg / 0.44 mm off.
        let (max_deg, max_m) = if *s == "bun180.ply" {
            (0.45, 0.0006)
        } else {
            (0.2, 0.0004)
        };
        if r.stop_reason != StopReason::Converged
            || a.to_degrees() > max_deg
            || d > max_m
            || ab.to_degrees() > 0.1
            || db > 0.00012
        {
            failures.push(format!(
                "{s}->{t}: {:.3} deg {:.3} mm from bun.conf (want < {max_deg} deg / {} mm), \
                 {:.3} deg {:.3} mm from the run started at the truth (want < 0.1 deg / 0.12 mm), {:?}",
                a.to_degrees(),
                d * 1e3,
                max_m * 1e3,
                ab.to_degrees(),
                db * 1e3,
                r.stop_reason
            ));
        }
    }
    assert!(
        failures.is_empty(),
        "point-to-point from 5 deg / 5 mm not Converged at the truth's fixed point: {failures:?}"
    );
}

/// Whether the recorded error rose at each of the last `n` or more iterations and, over
/// that rise, by more than `rel` (the rule that withholds `Converged`).
fn rising_tail(r: &marr_register::icp::IcpResult, n: usize, rel: f64) -> bool {
    let e: Vec<f64> = r.history.iter().map(|h| h.rmse_m).collect();
    let Some(&last) = e.last() else { return false };
    let mut start = e.len() - 1;
    while start > 0 && e[start] > e[start - 1] {
        start -= 1;
    }
    e.len() - 1 - start >= n && last > e[start] * (1.0 + rel)
}

/// QA's case, bun180 -> bun090 without the Besl-McKay acceleration: the gated error rises
/// 3.880 -> 3.901 -> 3.914 -> 3.963 -> 3.984 mm over iterations 2-6 while the pose slides
/// toward the optimum (measured; the error then falls to 3.66 mm), and the old stop called
/// iteration 7 (3.9844 vs 3.9842 mm) converged 2 degrees off. Every cap from 4 to 12 must end
/// un-converged, as `ErrorRising` whenever the tail rose; and seed 1's 60-iteration run,
/// whose error rises slowly for its last ~50 iterations, ends `ErrorRising`.
#[test]
fn rising_error_is_not_reported_as_converged() {
    let Some(dir) = bunny_dir() else { return };
    let (s, t) = ("bun180.ply", "bun090.ply");
    let src = load_scan(&dir, s);
    let tgt = load_scan(&dir, t);
    let gt = truth(&dir, s, t);
    let target = IcpTarget::from_cloud(&tgt).unwrap();
    // One level, as the QA run had it (the scans are organised, which then meant one
    // level; `Multiscale::Auto` now runs three on them too).
    let slow = IcpParams {
        accelerate_point_to_point: false,
        multiscale: marr_register::icp::Multiscale::Off,
        ..p2p()
    };
    let init = perturb(&gt, &src, 5f64.to_radians(), 0.005, 102);
    let mut rising_runs = 0;
    for cap in 4..=12 {
        let params = IcpParams {
            max_iterations: cap,
            ..slow.clone()
        };
        let r = register_icp(&src, &target, &init, &params).unwrap();
        let (a, _) = pose_difference(&r.target_from_source, &gt);
        let rising = rising_tail(&r, params.divergence_window, params.relative_error_stop);
        println!(
            "cap {cap:2}: {:?} after {} iterations, {:.2} deg off, tail rising {rising}",
            r.stop_reason,
            r.iterations,
            a.to_degrees()
        );
        assert!(
            !r.converged(),
            "cap {cap}: reported Converged {:.2} deg off bun.conf (the pairwise optimum is 0.35)",
            a.to_degrees()
        );
        if rising {
            rising_runs += 1;
            assert_eq!(r.stop_reason, StopReason::ErrorRising, "cap {cap}");
        }
    }
    assert!(
        rising_runs >= 3,
        "expected caps 5-7 to end on a rising error, got {rising_runs} such runs"
    );
    let long = IcpParams {
        max_iterations: 60,
        ..slow
    };
    let init = perturb(&gt, &src, 5f64.to_radians(), 0.005, 1);
    let r = register_icp(&src, &target, &init, &long).unwrap();
    assert!(
        rising_tail(&r, 3, 1e-3),
        "seed 1: the error tail no longer rises"
    );
    assert_eq!(r.stop_reason, StopReason::ErrorRising);
}
