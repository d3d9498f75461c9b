//! Checks behind the speed work on the segmentation (issue 4 "Speed"): the fast exact
//! point-to-quadric distance against the seed's polynomial, and the region count of the
//! 512 x 512 bench scene.
#![allow(clippy::unwrap_used)]

use marr_segment::fit::distance::closest_point_polynomial;
use marr_segment::fit::{closest_point, normalize_quadric, SurfaceModel};
use marr_segment::{segment_range_image, SegmentParams};
use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[test]
fn fast_distance_matches_polynomial() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut worst = 0.0f64;
    let mut compared = 0;
    for q in 0..400 {
        // Random quadrics, a quarter of them degenerate kinds (cylinder, cone, sphere).
        let model = match q % 8 {
            0 => SurfaceModel::cylinder(
                &Point3::new(rng.random_range(-0.1..0.1), 0.0, 1.0),
                &Vector3::new(rng.random(), rng.random(), rng.random()),
                rng.random_range(0.005..0.1),
            ),
            1 => SurfaceModel::cone(
                &Point3::new(0.0, rng.random_range(-0.1..0.1), 0.9),
                &Vector3::new(rng.random(), rng.random(), 1.0),
                rng.random_range(0.1..1.2),
            ),
            2 => SurfaceModel::sphere(
                &Point3::new(0.0, 0.0, rng.random_range(0.8..1.2)),
                rng.random_range(0.01..0.2),
            ),
            _ => {
                let mut c = [0.0; 10];
                for v in c.iter_mut() {
                    *v = rng.random_range(-1.0..1.0);
                }
                SurfaceModel::Quadric {
                    coeffs: normalize_quadric(&c),
                }
            }
        };
        for _ in 0..50 {
            let p = Point3::new(
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
                rng.random_range(0.7..1.3),
            );
            let fast = closest_point(&model, &p);
            let slow = closest_point_polynomial(&model, &p);
            match (fast, slow) {
                (Some(f), Some(s)) => {
                    assert!(
                        model.sampson_distance(&f.point) < 1e-9,
                        "quadric {q}: fast closest point off the surface"
                    );
                    let rel = (f.distance - s.distance).abs() / (1e-6 + s.distance);
                    // The fast answer must never be farther than the polynomial's (both are
                    // on-surface points; the smaller is the truth).
                    assert!(
                        f.distance <= s.distance * (1.0 + 1e-9) + 1e-12,
                        "quadric {q} {model:?} at {p:?}: fast {} > polynomial {}",
                        f.distance,
                        s.distance
                    );
                    worst = worst.max(rel);
                    compared += 1;
                }
                (None, None) => {}
                (f, s) => panic!("quadric {q} at {p:?}: fast {f:?} vs polynomial {s:?}"),
            }
        }
    }
    assert!(compared > 15_000, "only {compared} comparisons");
    assert!(
        worst < 1e-9,
        "fast and polynomial distances differ by {worst:e} relative (tolerance 1e-9)"
    );
}

/// The 512 x 512 scene of `benches/segment.rs` (floor, two 20-degree roof planes, a lying
/// cylinder r = 40 mm, a sphere r = 60 mm; orthographic 1 mm pixels, 0.5 mm noise).
fn bench_scene() -> marr_sim::analytic::AnalyticScan {
    marr_sim::analytic::segmentation_bench_scene(0.5e-3, 1).unwrap()
}

/// The bench scene: no region straddles two surfaces, and the floor, both roof planes and
/// the sphere each come out as one region holding >= 95 % of their pixels. The lying
/// r = 40 mm cylinder grows as ~10 planar strips (each ~18 mm strip fits a plane within
/// tau = 1 mm; its H = 12.5 / m lies in the 8..15 / m hysteresis band); the planar-strip
/// merge joins them into one quadric (measured: 5 regions for 5 surfaces, was 14 with
/// 10 cylinder strips).
#[test]
fn bench_scene_region_count() {
    let scan = bench_scene();
    let seg = segment_range_image(&scan.image, &SegmentParams::with_tau(1e-3)).unwrap();
    let gt = scan.image.labels.clone().unwrap();
    let mut gt_px = [0usize; 6];
    for &g in &gt {
        gt_px[(g as usize).min(5)] += 1;
    }
    let mut best = [0usize; 6];
    let mut cylinder_regions = 0;
    for r in &seg.partition.regions {
        let mut hist = [0usize; 6];
        for &i in &r.pixels {
            hist[(gt[i as usize] as usize).min(5)] += 1;
        }
        let (g, &n) = hist.iter().enumerate().max_by_key(|(_, &n)| n).unwrap();
        assert!(
            n as f64 >= 0.99 * r.pixels.len() as f64,
            "region {} ({} px) straddles surfaces: {hist:?}",
            r.label,
            r.pixels.len()
        );
        best[g] = best[g].max(n);
        cylinder_regions += (g == 4) as usize;
    }
    for g in [1, 2, 3, 5] {
        assert!(
            best[g] as f64 >= 0.95 * gt_px[g] as f64,
            "surface {g}: largest region holds {} of {} px (need 95 %)",
            best[g],
            gt_px[g]
        );
    }
    assert!(
        cylinder_regions <= 2,
        "cylinder in {cylinder_regions} regions (measured 1)"
    );
    assert!(
        seg.partition.regions.len() <= 6,
        "{} regions for 5 surfaces (measured 5)",
        seg.partition.regions.len()
    );
}
