//! The distance-dependent depth noise model of §4.1 used to perturb points in the Monte Carlo
//! estimate of a 3D texlet's covariance.
//!
//! The paper takes its Kinect model from its reference [60] (not in the seed): noise that
//! grows with the distance to the object and with the distance to the principal point. marr
//! uses the axial model `sigma_z = a z^2` of Khoshelham and Elberink (2012, "Accuracy and
//! resolution of Kinect depth data", Sensors 12(2), `a = 1.425e-3 1/m`, the same constant as
//! the simulator's `DepthProportionalNoise::KINECT_V1`), times `1 + radial_gain * rho^2` with
//! `rho` the distance of the pixel to the principal point over the focal length. The seed
//! gives no value for the radial term; `radial_gain` defaults to 0 until it is calibrated
//! on a sensor. Noise acts along the pixel's ray (a structured-light sensor measures depth
//! along it); a floor `min_sigma_m` keeps the model positive near the sensor.

use serde::Serialize;

/// Depth noise `sigma(z, rho) = max(min_sigma_m, a z^2 (1 + radial_gain rho^2))` (metres).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct KinectNoise {
    /// Quadratic coefficient `a` (1/metre): 1.425e-3 for Kinect v1 (Khoshelham and Elberink).
    pub quadratic_per_m: f64,
    /// Relative growth per squared normalised radius from the principal point (0 = none).
    pub radial_gain: f64,
    /// Smallest standard deviation (metres).
    pub min_sigma_m: f64,
}

impl Default for KinectNoise {
    fn default() -> Self {
        Self {
            quadratic_per_m: 1.425e-3,
            radial_gain: 0.0,
            min_sigma_m: 0.5e-3,
        }
    }
}

impl KinectNoise {
    /// Standard deviation of the depth (metres) at depth `z_m` and normalised radius
    /// `rho` (pixel distance to the principal point over the focal length).
    pub fn sigma_m(&self, z_m: f64, rho: f64) -> f64 {
        (self.quadratic_per_m * z_m * z_m * (1.0 + self.radial_gain * rho * rho))
            .max(self.min_sigma_m)
    }

    /// Checks that the coefficients are finite and non-negative.
    pub fn validate(&self) -> Result<(), crate::EcvError> {
        for (name, v) in [
            ("noise.quadratic_per_m", self.quadratic_per_m),
            ("noise.radial_gain", self.radial_gain),
            ("noise.min_sigma_m", self.min_sigma_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(crate::EcvError::InvalidParameter {
                    name,
                    reason: format!("must be finite and >= 0, got {v}"),
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinect_sigma_grows_with_the_square_of_depth() {
        let n = KinectNoise::default();
        assert!((n.sigma_m(1.0, 0.0) - 1.425e-3).abs() < 1e-12);
        assert!((n.sigma_m(2.0, 0.0) - 4.0 * 1.425e-3).abs() < 1e-12);
        assert_eq!(n.sigma_m(0.1, 0.0), 0.5e-3, "the floor near the sensor");
        let r = KinectNoise {
            radial_gain: 1.0,
            ..n
        };
        assert!((r.sigma_m(1.0, 0.5) - 1.25 * 1.425e-3).abs() < 1e-12);
    }
}
