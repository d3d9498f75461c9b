//! The issue-4 evaluation: Hoover et al. (1996) scores at T = 0.8 of `segment_range_image`
//! on simulated range images of real CAD parts (the ABC sample plate, `featuretype`) and the
//! built-in parts with cones, spheres and holes, 3 views each, at ABW-like (0.5 mm) and
//! Perceptron-like (2 mm) noise. Protocol in `evaluation_support/mod.rs`; the larger run is
//! `cargo run --release -p marr-segment --example evaluate`.
//!
//! Measured (3 views at azimuths 30/150/270, elevation 50 degrees, at most 120 x 120 px,
//! tau = 2 sigma, GT regions = connected patches of one CAD surface, >= 100 px), ABW-like:
//! 82/86 = 95.3 % correct, 0 over, 0 under, 0.19 missed, 0.33 noise per image, mean angle
//! error 0.47 degrees over 43 pairs (4 views: 108/119 = 90.8 %); Perceptron-like: 50/90 =
//! 55.6 %, 4.9 degrees over 29 pairs. The target (>= 90 % at ABW-like noise, angle
//! error < 1 degree) is met on this protocol. Before curvature on incomplete windows
//! (`marr_segment::seeds`, module docs): 78/86 (4 views 111/119), Perceptron-like 54/90.
//!
//! With the defaults a user gets (`SegmentParams::default()`, `tau` measured from each
//! image; `EVAL_DEFAULT=1` in the example): ABW-like 82/86 = 95.3 %; at 160 px 93/101
//! (92 with tau = 2 sigma), Perceptron-like 50/103 (56).
//!
//! History (same images): with ground-truth regions taken as whole CAD surfaces (a face
//! split by a slot or a boss into two patches was one region no region grower can cover)
//! the same segmentation scored 73/88 = 83.0 %. Before the dropout-bridging adjacency, BIC
//! model selection and local-plane starts: 71/88 = 80.7 % on that protocol.
//!
//! Remaining failure modes:
//! - Small cylinders (fillets and holes of the ABC plate and `featuretype`, 100-200 px,
//!   seen at ~56 degrees) and the thin (6.5 mm) side strips of the ABC plate: no seed of
//!   their own; a quadric grown from a neighbour spans two or three of them.
//! - A plane meeting a small cylinder or a sparse grazing face (l-bracket, stepped-shaft
//!   shoulder) can be absorbed by one general quadric across the crease.
//! - Perceptron-like: the stepped shaft's cylinders are missed (2 mm noise on 1 mm pixels:
//!   HK classes do not form seeds on 10-20 mm radii); mixed pixels add noise regions.
//! - Finer pixels (`--max-px 512`, 0.2-0.3 mm): `featuretype` then shows ~50 regions per
//!   view, most of them 1-3 mm fillets whose sag is under tau (62/157 correct); see
//!   `marr_segment::seeds` ("Seeds at the scale of the noise") for the table.
#![allow(clippy::unwrap_used)]

mod evaluation_support;

use evaluation_support::*;

fn run(noise: Noise) -> Option<Vec<ImageResult>> {
    let mut parts = Vec::new();
    let abc = abc_part();
    let ft = featuretype_part();
    if abc.is_none() || ft.is_none() {
        // data_path already reported the missing file (and fails under MARR_REQUIRE_DATA).
        return None;
    }
    parts.extend(abc);
    parts.extend(ft);
    for n in [
        "block-holes",
        "stepped-shaft",
        "cone",
        "sphere",
        "l-bracket",
    ] {
        parts.push(builtin_part(n));
    }
    let view = ViewParams {
        max_px: 120,
        ..Default::default()
    };
    let mut results = Vec::new();
    for part in &parts {
        for (k, az) in [30.0, 150.0, 270.0].into_iter().enumerate() {
            results.push(evaluate_view(part, noise, az, &view, 7 + k as u64));
        }
    }
    println!("== {} noise ==", noise.name());
    print!("{}", table(&results));
    print!("{}", failure_table(&results));
    Some(results)
}

#[test]
fn hoover_scores_on_cad_parts_abw_like() {
    let Some(results) = run(Noise::AbwLike) else {
        return;
    };
    let s = summarise(&results);
    assert_eq!(s.images, 21);
    // The target; measured 82/86 = 95.3 %.
    assert!(
        s.correct_fraction >= 0.93,
        "ABW-like: {} of {} GT regions correct at T = 0.8 = {:.3}, measured 0.953 (target 0.9)",
        s.total[0],
        s.gt_regions,
        s.correct_fraction
    );
    // Measured 0.47 degrees over 43 pairs (target < 1 degree).
    let a = s
        .angle_error_mean_deg
        .expect("adjacent correct planes exist");
    assert!(
        a < 0.8 && s.angle_pairs >= 40,
        "ABW-like mean angle error {a:.3} deg over {} pairs (measured 0.47 over 43)",
        s.angle_pairs
    );
    // Measured: 0 over-, 0 under-segmentations, 0.19 missed and 0.33 noise regions per
    // image.
    assert!(
        s.mean[1] <= 0.15 && s.mean[2] <= 0.15 && s.mean[3] <= 0.35 && s.mean[4] <= 0.5,
        "over {:.2} under {:.2} missed {:.2} noise {:.2} per image (measured 0 0 0.19 0.33)",
        s.mean[1],
        s.mean[2],
        s.mean[3],
        s.mean[4]
    );
    // The analytic cone and sphere and the stepped shaft from two of three views: every
    // region correct.
    for r in &results {
        if r.name.starts_with("cone/") || r.name.starts_with("sphere/") {
            assert_eq!(r.scores.correct, r.scores.gt_regions, "{}", r.name);
        }
    }
}

#[test]
fn hoover_scores_on_cad_parts_perceptron_like() {
    let Some(results) = run(Noise::PerceptronLike) else {
        return;
    };
    let s = summarise(&results);
    // Measured 50/90 = 55.6 % (one region of margin).
    assert!(
        s.correct_fraction >= 0.54,
        "Perceptron-like: {} of {} GT regions correct = {:.3}, measured 0.556",
        s.total[0],
        s.gt_regions,
        s.correct_fraction
    );
    // Measured 4.9 degrees over 29 pairs.
    let a = s
        .angle_error_mean_deg
        .expect("adjacent correct planes exist");
    assert!(
        a < 5.5,
        "Perceptron-like mean angle error {a:.3} deg, measured 4.9"
    );
    // block-holes (large planes, 11-mm holes) is fully recovered from all three views.
    for r in results
        .iter()
        .filter(|r| r.name.starts_with("block-holes/"))
    {
        assert_eq!(r.scores.correct, r.scores.gt_regions, "{}", r.name);
    }
}

/// Fine pixels for the noise: Perceptron-like 2 mm noise on 0.2-0.3 mm pixels (at most
/// 512 px). Without seeds at the scale of the noise (`coarse_curvature_scale = 0`) 2 of
/// these 20 regions came out correct (the cone and sphere in none of their views); measured
/// with the default: 19/20 (cone and sphere 6/6; block-holes 13/14, a hole the miss).
#[test]
fn fine_pixels_at_perceptron_noise() {
    let view = ViewParams {
        max_px: 512,
        ..Default::default()
    };
    let mut results = Vec::new();
    for name in ["block-holes", "cone", "sphere"] {
        let part = builtin_part(name);
        for (k, az) in [30.0, 150.0, 270.0].into_iter().enumerate() {
            results.push(evaluate_view(
                &part,
                Noise::PerceptronLike,
                az,
                &view,
                7 + k as u64,
            ));
        }
    }
    print!("{}", table(&results));
    let s = summarise(&results);
    assert!(
        s.total[0] >= 18,
        "{} of {} regions correct at 512 px, measured 19",
        s.total[0],
        s.gt_regions
    );
    for r in &results {
        if r.name.starts_with("cone/") || r.name.starts_with("sphere/") {
            assert_eq!(r.scores.correct, 1, "{}", r.name);
        }
    }
}
