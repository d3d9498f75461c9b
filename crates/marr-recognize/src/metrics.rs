//! Pose accuracy measures for recognition results.

use marr_geom::{Isometry3, Point3};

/// ADD-S (Hinterstoisser et al. 2012): the mean distance from each model point at the found
/// pose to the nearest model point at the true pose (metres); symmetric objects score 0 at
/// any of their equivalent poses. Brute force over `points` (use about 1,000).
pub fn add_s(points: &[Point3<f64>], found: &Isometry3<f64>, truth: &Isometry3<f64>) -> f64 {
    if points.is_empty() {
        return f64::NAN;
    }
    let a: Vec<Point3<f64>> = points.iter().map(|p| found * p).collect();
    let b: Vec<Point3<f64>> = points.iter().map(|p| truth * p).collect();
    a.iter()
        .map(|p| {
            b.iter()
                .map(|q| (p - q).norm_squared())
                .fold(f64::INFINITY, f64::min)
                .sqrt()
        })
        .sum::<f64>()
        / a.len() as f64
}

/// At most `n` of `points`, evenly strided.
pub fn stride_subset(points: &[Point3<f64>], n: usize) -> Vec<Point3<f64>> {
    let step = points.len().div_ceil(n.max(1)).max(1);
    points.iter().step_by(step).copied().collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use marr_geom::Vector3;

    #[test]
    fn adds_is_zero_for_a_symmetric_turn_and_the_offset_for_a_shift() {
        // Points of a ring about z: a turn about z is a symmetry.
        let pts: Vec<Point3<f64>> = (0..360)
            .map(|k| {
                let a = (k as f64).to_radians();
                Point3::new(a.cos(), a.sin(), 0.0)
            })
            .collect();
        let turn = Isometry3::new(Vector3::zeros(), Vector3::new(0.0, 0.0, 10f64.to_radians()));
        assert!(add_s(&pts, &turn, &Isometry3::identity()) < 1e-3);
        let shift = Isometry3::new(Vector3::new(0.0, 0.0, 0.01), Vector3::zeros());
        assert!((add_s(&pts, &shift, &Isometry3::identity()) - 0.01).abs() < 1e-9);
    }
}
