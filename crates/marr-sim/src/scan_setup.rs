//! The sensor, noise model and sensor pose of a scan from a few request values (the
//! `marr scan --sensor --size --spacing --noise --sigma --seed --pose AZ,EL,D` flags): the
//! PrimeSense-like pinhole, orthographic grid or triangulation scanner of a given size,
//! the ABW- or Perceptron-like noise with a seed, and a pose orbiting a model's bounding
//! box (world frame, metres; angles in degrees only at this request edge).

use crate::analytic::{look_at, SimError};
use crate::sensor::{NoiseModel, SimSensor, TriangulationSensor};
use marr_geom::{Aabb, Isometry3, PinholeIntrinsics, Point3, Vector3};

/// Which simulated sensor [`sim_sensor`] builds (`marr scan --sensor`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SensorKind {
    /// Perspective camera: PrimeSense intrinsics (525 px focal length at 640 columns)
    /// scaled to the image width, principal point at the image centre.
    #[default]
    Pinhole,
    /// Parallel rays along the viewing direction, on a grid centred on the optical axis.
    Orthographic,
    /// Scanning laser-stripe triangulation (laser and camera must both see a point).
    Triangulation,
}

/// Which noise model [`noise_model`] builds (`marr scan --noise`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NoiseKind {
    /// Exact ranges.
    #[default]
    None,
    /// ABW-like structured light (0.5 mm, grazing dropouts).
    Abw,
    /// Perceptron-like time of flight (2 mm, mixed pixels).
    Perceptron,
}

/// The simulated sensor of `marr scan`: `size` `(width, height)` in pixels (default 640 x 480;
/// 256 x 256 for triangulation); `spacing_m` the orthographic pixel spacing in metres
/// (default: 1.1 x the largest extent of `bounds`, the model's bounding box, over the
/// smaller image side).
///
/// # Errors
/// [`SimError::ImageSize`] for a zero side or more than 64 Mpixel,
/// [`SimError::OrthographicSpacing`] for a spacing that is not a positive length.
pub fn sim_sensor(
    kind: SensorKind,
    size: Option<(usize, usize)>,
    spacing_m: Option<f64>,
    bounds: &Aabb,
) -> Result<SimSensor, SimError> {
    let (w, h) = match size {
        Some(s) => s,
        None if kind == SensorKind::Triangulation => (256, 256),
        None => (640, 480),
    };
    if w == 0 || h == 0 || w.saturating_mul(h) > 64_000_000 {
        return Err(SimError::ImageSize {
            width: w,
            height: h,
        });
    }
    Ok(match kind {
        SensorKind::Pinhole => {
            let s = w as f64 / 640.0;
            SimSensor::Pinhole {
                intrinsics: PinholeIntrinsics {
                    fx: 525.0 * s,
                    fy: 525.0 * s,
                    cx: (w as f64 - 1.0) / 2.0,
                    cy: (h as f64 - 1.0) / 2.0,
                },
                width: w,
                height: h,
            }
        }
        SensorKind::Orthographic => {
            let ext = bounds.extent();
            let sp = spacing_m.unwrap_or(1.1 * ext.x.max(ext.y).max(ext.z) / (w.min(h) as f64));
            if !(sp.is_finite() && sp > 0.0) {
                return Err(SimError::OrthographicSpacing { spacing_m: sp });
            }
            // The grid is centred on the optical axis, so a pose looking at the model
            // centre puts it in the middle of the image (default_view keeps it there too).
            SimSensor::Orthographic {
                x0: -0.5 * sp * (w as f64 - 1.0),
                y0: -0.5 * sp * (h as f64 - 1.0),
                dx: sp,
                dy: sp,
                width: w,
                height: h,
            }
        }
        SensorKind::Triangulation => SimSensor::Triangulation(TriangulationSensor {
            width: w,
            height: h,
            ..Default::default()
        }),
    })
}

/// The noise of `marr scan`: the model of `kind` with `seed`, its Gaussian range noise
/// replaced by `sigma_m` (metres) when given.
///
/// # Errors
/// [`SimError::NoiseSigma`] for a negative or non-finite `sigma_m`.
pub fn noise_model(
    kind: NoiseKind,
    seed: u64,
    sigma_m: Option<f64>,
) -> Result<NoiseModel, SimError> {
    let mut noise = match kind {
        NoiseKind::None => NoiseModel::default(),
        NoiseKind::Abw => NoiseModel::abw_like(seed),
        NoiseKind::Perceptron => NoiseModel::perceptron_like(seed),
    };
    noise.seed = seed;
    if let Some(s) = sigma_m {
        if !(s.is_finite() && s >= 0.0) {
            return Err(SimError::NoiseSigma { sigma_m: s });
        }
        noise.gaussian_sigma_m = s;
    }
    Ok(noise)
}

/// The sensor pose `world_from_sensor` at `distance_m` (metres) from the centre of `bounds`,
/// in the direction of azimuth `azimuth_deg` (about +z from +x) and elevation
/// `elevation_deg` (degrees), looking at the centre with +z up (+y when looking straight
/// down or up): `marr scan --pose AZ,EL,D`.
///
/// # Errors
/// [`SimError::PoseDistance`] for a distance that is not a positive length.
pub fn orbit_pose(
    azimuth_deg: f64,
    elevation_deg: f64,
    distance_m: f64,
    bounds: &Aabb,
) -> Result<Isometry3<f64>, SimError> {
    if !(distance_m.is_finite() && distance_m > 0.0) {
        return Err(SimError::PoseDistance { distance_m });
    }
    let (az, el) = (azimuth_deg.to_radians(), elevation_deg.to_radians());
    let c = bounds.center();
    let dir = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
    let eye = Point3::from(c.coords + dir * distance_m);
    let up = if el.cos().abs() < 1e-6 {
        Vector3::y()
    } else {
        Vector3::z()
    };
    Ok(look_at(&eye, &c, &up))
}

/// A sensor pose that sees the whole of `bounds` (world frame): from the `+z` side,
/// looking along `-z` with image up `+y` toward the box centre, far enough that the box's
/// bounding sphere fits a 45-degree field of view (an orthographic grid is centred on the
/// box instead and starts 1 m outside it).
pub fn default_view(bounds: &Aabb, sensor: &SimSensor) -> Isometry3<f64> {
    let c = bounds.center();
    let r = (0.5 * bounds.diagonal()).max(1e-3);
    let d = match sensor {
        SimSensor::Orthographic { .. } => r + 1.0,
        _ => r / (22.5f64.to_radians()).sin() + r * 0.1,
    };
    let eye = Point3::new(c.x, c.y, c.z + d);
    let pose = look_at(&eye, &c, &Vector3::y());
    if let SimSensor::Orthographic {
        x0,
        y0,
        dx,
        dy,
        width,
        height,
    } = sensor
    {
        // Shift so the grid centre is on the box centre.
        let mid = Vector3::new(
            x0 + dx * (*width as f64 - 1.0) / 2.0,
            y0 + dy * (*height as f64 - 1.0) / 2.0,
            0.0,
        );
        return pose * Isometry3::translation(-mid.x, -mid.y, 0.0);
    }
    pose
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn sensor_noise_and_pose_requests_are_checked_and_built_as_marr_scan_does() {
        let bounds = Aabb {
            min: Point3::new(-0.05, -0.05, 0.0),
            max: Point3::new(0.05, 0.05, 0.04),
        };
        // PrimeSense VGA: 525 px focal length at 640 columns, scaled with the width.
        match sim_sensor(SensorKind::Pinhole, Some((320, 240)), None, &bounds).unwrap() {
            SimSensor::Pinhole {
                intrinsics: k,
                width: 320,
                height: 240,
            } => {
                assert_eq!((k.fx, k.fy, k.cx, k.cy), (262.5, 262.5, 159.5, 119.5));
            }
            other => panic!("{other:?}"),
        }
        // Orthographic default spacing: 1.1 x the largest extent (0.1 m) over 480 px.
        match sim_sensor(SensorKind::Orthographic, None, None, &bounds).unwrap() {
            SimSensor::Orthographic { dx, dy, x0, .. } => {
                assert!((dx - 1.1 * 0.1 / 480.0).abs() < 1e-15 && dx == dy, "{dx}");
                assert!((x0 + 0.5 * dx * 639.0).abs() < 1e-15);
            }
            other => panic!("{other:?}"),
        }
        for bad in [
            sim_sensor(SensorKind::Pinhole, Some((0, 10)), None, &bounds),
            sim_sensor(SensorKind::Orthographic, None, Some(-1.0), &bounds),
        ] {
            assert!(
                matches!(
                    bad,
                    Err(SimError::ImageSize { .. } | SimError::OrthographicSpacing { .. })
                ),
                "{bad:?}"
            );
        }
        assert!(matches!(
            noise_model(NoiseKind::Abw, 3, Some(f64::NAN)),
            Err(SimError::NoiseSigma { .. })
        ));
        let n = noise_model(NoiseKind::Abw, 3, Some(0.001)).unwrap();
        assert_eq!((n.seed, n.gaussian_sigma_m), (3, 0.001));
        // Seen from azimuth 0, elevation 0 at 0.5 m: the sensor sits at +x of the centre.
        let p = orbit_pose(0.0, 0.0, 0.5, &bounds).unwrap();
        let c = bounds.center();
        assert!((p.translation.vector - (c.coords + Vector3::new(0.5, 0.0, 0.0))).norm() < 1e-12);
        assert!(matches!(
            orbit_pose(0.0, 0.0, 0.0, &bounds),
            Err(SimError::PoseDistance { .. })
        ));
    }
}
