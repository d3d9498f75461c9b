//! Views of an object from a viewing sphere: the training views of the COSMOS view database
//! (seed 001 §4.2.1: "a database of 6,400 views of 20 free-form objects", 320 a object).
//!
//! The sensor sits on a sphere around the object's bounding-box centre at
//! [`ViewSphereParams::distance_radii`] bounding radii (default 3), looking at the centre, at
//! [`ViewSphereParams::views`] directions spread evenly by a Fibonacci spiral (default 320,
//! as the paper), each with the world `z` as "up" (or `x` at the poles). The camera is a
//! square pinhole of [`ViewSphereParams::size_px`] pixels (default 224) whose focal length
//! makes the bounding sphere span [`ViewSphereParams::sphere_px`] pixels (default 200), so
//! every object is seen at the same relative resolution whatever its size; range noise is
//! Gaussian along the ray ([`ViewSphereParams::noise_sigma_m`], default 0.2 mm), each view
//! seeded by `seed + index`.

use crate::analytic::{look_at, SimError};
use crate::scene::Scene;
use crate::sensor::{NoiseModel, SimSensor};
use marr_geom::{Isometry3, PinholeIntrinsics, Point3, RangeImage, TriangleMesh, Vector3};
use rayon::prelude::*;

/// Parameters of [`render_view_sphere`] (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewSphereParams {
    /// Number of views (default 320).
    pub views: usize,
    /// Image width and height (pixels; default 224).
    pub size_px: usize,
    /// Diameter of the bounding sphere in the image (pixels; default 200).
    pub sphere_px: f64,
    /// Sensor distance from the centre, in bounding radii (default 3).
    pub distance_radii: f64,
    /// Range noise (metres; default 0.2 mm).
    pub noise_sigma_m: f64,
    /// Seed of view 0's noise.
    pub seed: u64,
}

impl Default for ViewSphereParams {
    fn default() -> Self {
        Self {
            views: 320,
            size_px: 224,
            sphere_px: 200.0,
            distance_radii: 3.0,
            noise_sigma_m: 0.2e-3,
            seed: 1000,
        }
    }
}

/// `n` unit directions spread evenly over the sphere (Fibonacci spiral).
pub fn fibonacci_directions(n: usize) -> Vec<Vector3<f64>> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).max(0.0).sqrt();
            let a = golden * i as f64;
            Vector3::new(r * a.cos(), r * a.sin(), z)
        })
        .collect()
}

/// The sensor of [`render_view_sphere`] and the distance (metres) for a bounding radius.
pub fn view_sphere_sensor(params: &ViewSphereParams, radius_m: f64) -> (SimSensor, f64) {
    let d = params.distance_radii.max(1.01) * radius_m;
    let half_angle = (radius_m / d).asin();
    let f = 0.5 * params.sphere_px / half_angle.tan();
    let c = 0.5 * (params.size_px as f64 - 1.0);
    (
        SimSensor::Pinhole {
            intrinsics: PinholeIntrinsics {
                fx: f,
                fy: f,
                cx: c,
                cy: c,
            },
            width: params.size_px,
            height: params.size_px,
        },
        d,
    )
}

/// The poses `world_from_sensor` of the views (world = the mesh's frame).
pub fn view_sphere_poses(mesh: &TriangleMesh, params: &ViewSphereParams) -> Vec<Isometry3<f64>> {
    let Some(b) = mesh.bounding_box() else {
        return Vec::new();
    };
    let radius = (0.5 * b.diagonal()).max(1e-6);
    let (_, d) = view_sphere_sensor(params, radius);
    let c = b.center();
    fibonacci_directions(params.views)
        .into_iter()
        .map(|dir| {
            let eye = Point3::from(c.coords + dir * d);
            let up = if dir.z.abs() > 0.99 {
                Vector3::x()
            } else {
                Vector3::z()
            };
            look_at(&eye, &c, &up)
        })
        .collect()
}

/// Renders the views (module docs), in parallel; each image carries its
/// `world_from_sensor`. Returns `(image, seed)` per view.
///
/// # Errors
/// [`SimError::EmptyMesh`] for a mesh without triangles, [`SimError::InvalidParameter`] for
/// zero views or pixels.
pub fn render_view_sphere(
    mesh: &TriangleMesh,
    params: &ViewSphereParams,
) -> Result<Vec<(RangeImage, u64)>, SimError> {
    if params.views == 0
        || params.size_px == 0
        || params.sphere_px.is_nan()
        || params.sphere_px <= 0.0
    {
        return Err(SimError::InvalidParameter {
            name: "views",
            reason: format!(
                "{} views of {} px (sphere {} px)",
                params.views, params.size_px, params.sphere_px
            ),
        });
    }
    let scene = Scene::single(mesh)?;
    let b = mesh.bounding_box().ok_or(SimError::EmptyMesh {
        faces: mesh.faces.len(),
        degenerate: mesh.faces.len(),
    })?;
    let (sensor, _) = view_sphere_sensor(params, (0.5 * b.diagonal()).max(1e-6));
    view_sphere_poses(mesh, params)
        .par_iter()
        .enumerate()
        .map(|(i, pose)| {
            let seed = params.seed + i as u64;
            let noise = NoiseModel {
                gaussian_sigma_m: params.noise_sigma_m,
                seed,
                ..Default::default()
            };
            let scan = scene.scan(&sensor, pose, &noise)?;
            let mut img = scan.image;
            img.labels = None;
            Ok((img, seed))
        })
        .collect()
}

/// The camera of [`random_view`]: another sensor than the view sphere's, for queries that
/// recognition has not seen (the recognition test and `marr bench recognize`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RandomViewParams {
    /// Image width and height (pixels; default 320).
    pub size_px: usize,
    /// Full field of view (radians; default 40 degrees).
    pub fov_rad: f64,
    /// Distance range from the centre in bounding radii (default 2.5 to 4).
    pub distance_radii: (f64, f64),
    /// Range noise (metres; default 0.2 mm).
    pub noise_sigma_m: f64,
}

impl Default for RandomViewParams {
    fn default() -> Self {
        Self {
            size_px: 320,
            fov_rad: 40f64.to_radians(),
            distance_radii: (2.5, 4.0),
            noise_sigma_m: 0.2e-3,
        }
    }
}

/// The camera of [`random_view`]: a square pinhole of `size_px` with `fov_rad`.
pub fn random_view_sensor(params: &RandomViewParams) -> SimSensor {
    let half = 0.5 * params.size_px as f64;
    let f = half / (0.5 * params.fov_rad).tan();
    SimSensor::Pinhole {
        intrinsics: PinholeIntrinsics {
            fx: f,
            fy: f,
            cx: half - 0.5,
            cy: half - 0.5,
        },
        width: params.size_px,
        height: params.size_px,
    }
}

/// A view of `mesh` from a random direction, distance and roll about the optical axis, all
/// drawn from `seed`; returns the image and the true `sensor_from_model`.
///
/// # Errors
/// [`SimError::EmptyMesh`] for a mesh without triangles.
pub fn random_view(
    mesh: &TriangleMesh,
    params: &RandomViewParams,
    seed: u64,
) -> Result<(RangeImage, Isometry3<f64>), SimError> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let b = mesh.bounding_box().ok_or(SimError::EmptyMesh {
        faces: mesh.faces.len(),
        degenerate: mesh.faces.len(),
    })?;
    let r = (0.5 * b.diagonal()).max(1e-6);
    let sensor = random_view_sensor(params);
    let dir = loop {
        let v = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        if v.norm() > 0.1 && v.norm() < 1.0 {
            break v.normalize();
        }
    };
    let (d0, d1) = params.distance_radii;
    let d = rng.random_range(d0..d1.max(d0 + 1e-9)) * r;
    let eye = Point3::from(b.center().coords + dir * d);
    let up = if dir.z.abs() > 0.9 {
        Vector3::x()
    } else {
        Vector3::z()
    };
    let base = look_at(&eye, &b.center(), &up);
    let roll = marr_geom::UnitQuaternion::from_axis_angle(
        &Vector3::z_axis(),
        rng.random_range(0.0..std::f64::consts::TAU),
    );
    let world_from_sensor = base * Isometry3::from_parts(Default::default(), roll);
    let noise = NoiseModel {
        gaussian_sigma_m: params.noise_sigma_m,
        seed,
        ..Default::default()
    };
    let scan = Scene::single(mesh)?.scan(&sensor, &world_from_sensor, &noise)?;
    Ok((scan.image, world_from_sensor.inverse()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn directions_are_unit_and_balanced() {
        let d = fibonacci_directions(320);
        assert_eq!(d.len(), 320);
        let mean: Vector3<f64> = d.iter().sum::<Vector3<f64>>() / 320.0;
        assert!(mean.norm() < 0.01, "evenly spread: mean {mean:?}");
        assert!(d.iter().all(|v| (v.norm() - 1.0).abs() < 1e-12));
    }

    #[test]
    fn sphere_fills_the_planned_pixels() {
        let mesh = crate::scene::primitives::icosphere(0.05, 4);
        let p = ViewSphereParams {
            views: 4,
            noise_sigma_m: 0.0,
            ..Default::default()
        };
        let views = render_view_sphere(&mesh, &p).unwrap();
        for (img, _) in &views {
            let cols: Vec<usize> = (0..img.len())
                .filter(|&i| img.valid[i])
                .map(|i| i % img.width)
                .collect();
            let span = cols.iter().max().unwrap() - cols.iter().min().unwrap() + 1;
            // The icosphere's bounding box diagonal is 2 sqrt(3) r, so the sphere itself spans
            // tan(asin(1 / (3 sqrt 3))) / tan(asin(1 / 3)) of the 200 px: 110 px in
            // perspective, seen from 3 bounding radii.
            let a = (1.0 / (3.0 * 3f64.sqrt())).asin().tan() / (1.0f64 / 3.0).asin().tan();
            assert!(
                (span as f64 - 200.0 * a).abs() < 3.0,
                "span {span} vs {}",
                200.0 * a
            );
        }
    }
}
