//! Large seeded synthetic clouds for benchmarks and stress tests.

use marr_geom::{Isometry3, Point3, PointCloud, Translation3, UnitQuaternion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// A wavy sheet `z = 1 + 0.05 sin(8x) cos(6y)` over `[-0.5, 0.5]^2` metres, sampled at `n`
/// uniformly random (x, y) with Gaussian noise of `noise_sigma_m` along z, seen by a sensor at
/// (0, 0, 0) looking along +z (`viewpoint` set). Deterministic for a given `seed`.
///
/// # Example
/// ```
/// let c = marr_sim::clouds::wavy_sheet(1000, 1e-4, 7);
/// assert_eq!(c.len(), 1000);
/// ```
pub fn wavy_sheet(n: usize, noise_sigma_m: f64, seed: u64) -> PointCloud {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, noise_sigma_m.abs()).unwrap_or_else(|_| {
        // sigma is finite and non-negative after abs() unless NaN; NaN means no noise
        Normal::new(0.0, 0.0).expect("zero sigma is valid")
    });
    let points = (0..n)
        .map(|_| {
            let x: f64 = rng.random_range(-0.5..0.5);
            let y: f64 = rng.random_range(-0.5..0.5);
            let z = 1.0 + 0.05 * (8.0 * x).sin() * (6.0 * y).cos() + noise.sample(&mut rng);
            Point3::new(x, y, z)
        })
        .collect();
    PointCloud {
        points,
        viewpoint: Some(Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::identity(),
        )),
        ..Default::default()
    }
}
