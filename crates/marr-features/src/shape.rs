//! Shape index and curvedness (seed 001, 4.1.1, COSMOS; Koenderink and van Doorn 1992).
//!
//! With the sign convention of [`crate::curvature`] (convex toward the viewer positive,
//! `k1 >= k2`):
//! - Koenderink's shape index `S = (2/π) atan((k1 + k2)/(k1 - k2))` in `[-1, 1]`: `+1`
//!   spherical cap (convex), `+0.5` ridge, `0` symmetric saddle, `-0.5` rut, `-1` cup;
//! - COSMOS's `S_I = (1 + S)/2` in `[0, 1]`. Dorai and Jain write
//!   `S_I = 1/2 - (1/π) atan((k1 + k2)/(k1 - k2))` with convex curvatures negative; under our
//!   sign flip that is exactly `(1 + S)/2`, and their stated values hold: spherical cap 1,
//!   ridge 0.75, saddle 0.5, rut 0.25, spherical cup 0;
//! - planar points (`|k1|, |k2| <=` a threshold) have no shape index: COSMOS labels them
//!   planar ("or sometimes, a shape index value of 2.0");
//! - curvedness `R = sqrt((k1^2 + k2^2)/2)` (1/m).

use serde::{Deserialize, Serialize};

/// Shape index of a point: a value, or the planar label.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum ShapeIndex {
    /// Both principal curvatures within the planarity threshold: no shape index.
    Planar,
    /// Koenderink `S` in `[-1, 1]` (use [`ShapeIndex::cosmos_value`] for `[0, 1]`).
    Value(f64),
    /// A curvature was NaN.
    Undefined,
}

impl ShapeIndex {
    /// Koenderink's shape index from `k1, k2` (either order); planar when
    /// `max(|k1|, |k2|) <= planar_threshold` (1/m).
    pub fn koenderink(k1: f64, k2: f64, planar_threshold: f64) -> ShapeIndex {
        if !(k1.is_finite() && k2.is_finite()) {
            return ShapeIndex::Undefined;
        }
        let (a, b) = if k1 >= k2 { (k1, k2) } else { (k2, k1) };
        if a.abs().max(b.abs()) <= planar_threshold {
            return ShapeIndex::Planar;
        }
        // atan2 handles the umbilic k1 = k2 (S = ±1) without dividing by zero.
        ShapeIndex::Value(std::f64::consts::FRAC_2_PI * (a + b).atan2(a - b))
    }

    /// COSMOS's shape index: as [`ShapeIndex::koenderink`] but valued `(1 + S)/2` in `[0, 1]`.
    pub fn cosmos(k1: f64, k2: f64, planar_threshold: f64) -> ShapeIndex {
        match Self::koenderink(k1, k2, planar_threshold) {
            ShapeIndex::Value(s) => ShapeIndex::Value(0.5 * (1.0 + s)),
            other => other,
        }
    }

    /// The COSMOS number of a Koenderink index: `(1 + S)/2`; 2.0 for planar (seed 001), NaN
    /// if undefined.
    pub fn cosmos_value(&self) -> f64 {
        match *self {
            ShapeIndex::Value(s) => 0.5 * (1.0 + s),
            ShapeIndex::Planar => 2.0,
            ShapeIndex::Undefined => f64::NAN,
        }
    }
}

/// Curvedness `R = sqrt((k1^2 + k2^2)/2)` (1/m).
pub fn curvedness(k1: f64, k2: f64) -> f64 {
    (0.5 * (k1 * k1 + k2 * k2)).sqrt()
}

/// COSMOS's named shape categories (Dorai and Jain 1997): nine equal-width bins of `S_I`
/// (the end bins half as wide) plus planar.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ShapeClass {
    /// `S_I` in `[0, 1/16)`.
    SphericalCup,
    /// `[1/16, 3/16)`.
    Trough,
    /// `[3/16, 5/16)`.
    Rut,
    /// `[5/16, 7/16)`.
    SaddleRut,
    /// `[7/16, 9/16)`.
    Saddle,
    /// `[9/16, 11/16)`.
    SaddleRidge,
    /// `[11/16, 13/16)`.
    Ridge,
    /// `[13/16, 15/16)`.
    Dome,
    /// `[15/16, 1]`.
    SphericalCap,
    /// Below the planarity threshold.
    Planar,
    /// Undefined curvature.
    Undefined,
}

/// Thresholds of [`ShapeClass::classify`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShapeClassParams {
    /// Planar when `max(|k1|, |k2|)` is at most this (1/m).
    pub planar_threshold: f64,
    /// The 8 inner bin edges in `S_I` (ascending); default `1/16, 3/16, ..., 15/16`.
    pub edges: [f64; 8],
}

impl Default for ShapeClassParams {
    fn default() -> Self {
        let mut edges = [0.0; 8];
        for (i, e) in edges.iter_mut().enumerate() {
            *e = (2 * i + 1) as f64 / 16.0;
        }
        Self {
            planar_threshold: 0.1,
            edges,
        }
    }
}

impl ShapeClass {
    /// The COSMOS category of a point with principal curvatures `k1, k2`.
    pub fn classify(k1: f64, k2: f64, params: &ShapeClassParams) -> ShapeClass {
        const BINS: [ShapeClass; 9] = [
            ShapeClass::SphericalCup,
            ShapeClass::Trough,
            ShapeClass::Rut,
            ShapeClass::SaddleRut,
            ShapeClass::Saddle,
            ShapeClass::SaddleRidge,
            ShapeClass::Ridge,
            ShapeClass::Dome,
            ShapeClass::SphericalCap,
        ];
        match ShapeIndex::cosmos(k1, k2, params.planar_threshold) {
            ShapeIndex::Planar => ShapeClass::Planar,
            ShapeIndex::Undefined => ShapeClass::Undefined,
            ShapeIndex::Value(si) => BINS[params.edges.iter().filter(|&&e| si >= e).count()],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cosmos_values_of_named_shapes() {
        let p = ShapeClassParams::default();
        let si = |a, b| ShapeIndex::koenderink(a, b, 0.1).cosmos_value();
        assert_eq!(ShapeIndex::cosmos(2.0, 0.0, 0.1), ShapeIndex::Value(0.75));
        assert!((si(2.0, 2.0) - 1.0).abs() < 1e-12, "cap");
        assert!((si(-2.0, -2.0) - 0.0).abs() < 1e-12, "cup");
        assert!((si(2.0, 0.0) - 0.75).abs() < 1e-12, "ridge");
        assert!((si(0.0, -2.0) - 0.25).abs() < 1e-12, "rut");
        assert!((si(1.0, -1.0) - 0.5).abs() < 1e-12, "saddle");
        assert_eq!(si(0.05, -0.05), 2.0, "planar");
        assert_eq!(ShapeClass::classify(3.0, 3.0, &p), ShapeClass::SphericalCap);
        assert_eq!(ShapeClass::classify(3.0, 0.0, &p), ShapeClass::Ridge);
        assert_eq!(ShapeClass::classify(3.0, -3.0, &p), ShapeClass::Saddle);
        assert_eq!(
            ShapeClass::classify(-3.0, -3.0, &p),
            ShapeClass::SphericalCup
        );
        assert!((curvedness(3.0, -4.0) - (12.5f64).sqrt()).abs() < 1e-12);
    }
}
