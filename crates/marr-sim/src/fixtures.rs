//! Ready-made scans that tests and examples of several crates share (the segmentation's
//! B-rep and STEP checks, the facade's `marr segment` pipeline), so each does not build its
//! own copy of the same scene.

use crate::analytic::{look_at, SimError};
use crate::parts::by_name;
use crate::scene::{Scene, SimScan};
use crate::sensor::{NoiseModel, SimSensor};
use nalgebra::{Point3, Vector3};

/// The built-in part `name` alone, scanned orthographically (160 x 160 pixels of 1 mm,
/// centred on the viewing axis, ABW-like noise with `seed`) from `offset` (metres, world
/// frame, z up) above the point `(0, 0, tz)` it looks at.
///
/// # Errors
/// [`SimError::InvalidParameter`] for an unknown part name; the part's and the scan's own
/// errors.
pub fn ortho_part_scan(
    name: &str,
    tz: f64,
    offset: Vector3<f64>,
    seed: u64,
) -> Result<SimScan, SimError> {
    let spec = by_name(name).ok_or_else(|| SimError::InvalidParameter {
        name: "part",
        reason: format!("no built-in part named {name:?}"),
    })?;
    let part = spec.build()?;
    let scene = Scene::single(&part.mesh)?;
    let target = Point3::new(0.0, 0.0, tz);
    let world_from_sensor = look_at(&(target + offset), &target, &Vector3::z());
    let sensor = SimSensor::Orthographic {
        x0: -0.08,
        y0: -0.08,
        dx: 1e-3,
        dy: 1e-3,
        width: 160,
        height: 160,
    };
    scene.scan(&sensor, &world_from_sensor, &NoiseModel::abw_like(seed))
}
