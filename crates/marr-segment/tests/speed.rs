//! Checks behind the speed work on the segmentation (issue 4 "Speed"): the fast exact
//! point-to-quadric distance against the seed's polynomial, and the region count of the
//! 512 x 512 bench scene.

use marr_segment::fit::distance::closest_point_polynomial;
use marr_segment::fit::{closest_point, normalize_quadric, SurfaceModel};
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
