//! The issue-4 evaluation: Hoover et al. (1996) scores at T = 0.8 of `segment_range_image`
//! on simulated range images of real CAD parts (the ABC sample plate, `featuretype`) and the
//! built-in parts with cones, spheres and holes, 3 views each, at ABW-like (0.5 mm) and
//! Perceptron-like (2 mm) noise. Protocol in `evaluation_support/mod.rs`; the larger run is
//! `cargo run --release -p marr-segment --example evaluate`.
//!
//! Measured (3 views at azimuths 30/150/270, elevation 50 degrees, at most 120 x 120 px,
//! tau = 2 sigma, GT regions >= 100 px), ABW-like: 73/88 = 83.0 % correct, 0.10 over,
//! 0 under, 0.62 missed, 0.76 noise per image, mean angle error 0.47 degrees over 38 pairs
//! (before the dropout-bridging adjacency, BIC model selection and local-plane starts:
//! 71/88 = 80.7 %, 0.63 degrees over 29 pairs); Perceptron-like: 47/92 = 51.1 % correct,
//! angle error 3.9 degrees over 28 pairs (was 47.8 %, 3.6 over 18); with planar strips
//! merged into quadrics (`merge_strip_angle_rad`): ABW-like unchanged at 73/88 (0.46
//! degrees over 37 pairs; 4 views 104/117 = 88.9 %, was 101), Perceptron-like 52/92 =
//! 56.5 %, 3.5 degrees over 25 pairs.
//! The target (>= 90 % at ABW-like noise) is NOT met; remaining failure modes:
//! - Small cylinders (fillets and holes of the ABC plate and `featuretype`, 100-200 px,
//!   seen at ~56 degrees) and the thin (6.5 mm) side strips of the ABC plate: no seed of
//!   their own; a quadric grown from a neighbour spans two or three of them.
//! - A plane meeting a small cylinder or a sparse grazing face (l-bracket, stepped-shaft
//!   shoulder) can be absorbed by one general quadric across the crease.
//! - `featuretype`'s top face is split by raised features into pieces that are not
//!   4-adjacent, which Hoover counts as over-segmentation (no non-adjacent merging).
//! - Perceptron-like: cones and spheres come out over-segmented and the stepped shaft's
//!   cylinders are missed (2 mm noise on 1 mm pixels: the 5 x 5 normals are near random and
//!   HK classes do not form seeds on 10-20 mm radii); mixed pixels add noise regions.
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
    // Measured 73/88 = 83.0 % (target 90 % not reached; see the module docs); the margin
    // is one region.
    assert!(
        s.correct_fraction >= 0.81,
        "ABW-like: {} of {} GT regions correct at T = 0.8 = {:.3}, measured 0.830",
        s.total[0],
        s.gt_regions,
        s.correct_fraction
    );
    // Measured 0.47 degrees over 38 pairs (target < 1 degree).
    let a = s
        .angle_error_mean_deg
        .expect("adjacent correct planes exist");
    assert!(
        a < 0.8 && s.angle_pairs >= 32,
        "ABW-like mean angle error {a:.3} deg over {} pairs (measured 0.46 over 37)",
        s.angle_pairs
    );
    // Measured: 0.10 over-, 0 under-segmentations, 0.62 missed and 0.76 noise regions per
    // image.
    assert!(
        s.mean[1] <= 0.25 && s.mean[2] <= 0.15 && s.mean[3] <= 0.75 && s.mean[4] <= 0.9,
        "over {:.2} under {:.2} missed {:.2} noise {:.2} per image (measured 0.10 0 0.62 0.76)",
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
    // Measured 52/92 = 56.5 % (one region of margin).
    assert!(
        s.correct_fraction >= 0.55,
        "Perceptron-like: {} of {} GT regions correct = {:.3}, measured 0.565",
        s.total[0],
        s.gt_regions,
        s.correct_fraction
    );
    // Measured 3.5 degrees over 25 pairs.
    let a = s
        .angle_error_mean_deg
        .expect("adjacent correct planes exist");
    assert!(
        a < 5.0,
        "Perceptron-like mean angle error {a:.3} deg, measured 3.5"
    );
    // block-holes (large planes, 11-mm holes) is fully recovered from all three views.
    for r in results
        .iter()
        .filter(|r| r.name.starts_with("block-holes/"))
    {
        assert_eq!(r.scores.correct, r.scores.gt_regions, "{}", r.name);
    }
}
