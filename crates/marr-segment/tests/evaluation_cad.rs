//! The issue-4 evaluation: Hoover et al. (1996) scores at T = 0.8 of `segment_range_image`
//! on simulated range images of real CAD parts (the ABC sample plate, `featuretype`) and the
//! built-in parts with cones, spheres and holes, 3 views each, at ABW-like (0.5 mm) and
//! Perceptron-like (2 mm) noise. Protocol in `evaluation_support/mod.rs`; the larger run is
//! `cargo run --release -p marr-segment --example evaluate`.
//!
//! Measured (3 views at azimuths 30/150/270, elevation 50 degrees, at most 120 x 120 px,
//! tau = 2 sigma, GT regions >= 100 px), ABW-like: 71/88 = 80.7 % correct, 0.05 over,
//! 0 under, 0.76 missed, 0.57 noise per image, mean angle error 0.63 degrees over 29 pairs;
//! Perceptron-like: 44/92 = 47.8 % correct, angle error 3.6 degrees over 18 pairs.
//! The target (>= 90 % at ABW-like noise) is NOT met; failure modes:
//! - Almost every missed region is seen at grazing incidence (mean 57 degrees, where the
//!   ABW-like dropouts start at 60): the sparse, foreshortened, noisy pixels give no
//!   4-connected HK seed of `min_seed_px`, so the region is never grown (planes: side faces
//!   of block-holes, l-bracket, featuretype; cylinders: the fillets and small holes of
//!   featuretype and the ABC plate, 100-300 px).
//! - The ABC plate: at 1 mm per pixel only the face, and a few of its 23 cylinders (radii
//!   0.9-5 mm) reach 100 px; the thin (6.5 mm) side strips are missed.
//! - Perceptron-like: cones and spheres come out over-segmented (2 pieces each) and the
//!   stepped shaft's cylinders are missed (the HK classes of 2 mm noise on 1 mm pixels do
//!   not form seeds on curved surfaces of 10-20 mm radius); mixed pixels at depth jumps add
//!   noise regions.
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
    // Measured 71/88 = 80.7 % (target 90 % not reached; see the module docs).
    assert!(
        s.correct_fraction >= 0.75,
        "ABW-like: {} of {} GT regions correct at T = 0.8 = {:.3}, measured 0.807",
        s.total[0],
        s.gt_regions,
        s.correct_fraction
    );
    // Measured 0.63 degrees over 29 pairs (target < 1 degree).
    let a = s
        .angle_error_mean_deg
        .expect("adjacent correct planes exist");
    assert!(
        a < 1.0 && s.angle_pairs >= 20,
        "ABW-like mean angle error {a:.3} deg over {} pairs (measured 0.63 over 29)",
        s.angle_pairs
    );
    // Measured: 0.05 over-, 0 under-segmentations, 0.57 noise regions per image.
    assert!(
        s.mean[1] <= 0.2 && s.mean[2] <= 0.2 && s.mean[4] <= 1.0,
        "over {:.2} under {:.2} noise {:.2} per image",
        s.mean[1],
        s.mean[2],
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
    // Measured 44/92 = 47.8 %.
    assert!(
        s.correct_fraction >= 0.42,
        "Perceptron-like: {} of {} GT regions correct = {:.3}, measured 0.478",
        s.total[0],
        s.gt_regions,
        s.correct_fraction
    );
    // Measured 3.6 degrees over 18 pairs.
    let a = s
        .angle_error_mean_deg
        .expect("adjacent correct planes exist");
    assert!(
        a < 5.0,
        "Perceptron-like mean angle error {a:.3} deg, measured 3.6"
    );
    // block-holes (large planes, 11-mm holes) is fully recovered from all three views.
    for r in results
        .iter()
        .filter(|r| r.name.starts_with("block-holes/"))
    {
        assert_eq!(r.scores.correct, r.scores.gt_regions, "{}", r.name);
    }
}
