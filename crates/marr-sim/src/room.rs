//! A textured room corner for RGB-D tests and the demo: two walls and a floor with checkers
//! and stripes, a red sphere and a striped green cylinder (world frame, metres, `+y` down
//! like a camera's image rows), seen by a 640 x 480 PrimeSense-like pinhole.
//!
//! Seen from the origin toward `(0, 0.1, 2.5)` the back wall is 2.9 m away, the floor 0.8 m
//! below the eye, the left wall 1.3 m to the side; the sphere (r = 0.3 m) stands at 2.2 m,
//! the cylinder (r = 0.18 m, vertical) at 2.4 m. Every surface has colour that varies in the
//! world frame, so two views of the room agree on appearance where they overlap.

use crate::analytic::{
    scan_scene, AnalyticScan, AnalyticScanParams, AnalyticSurface, ScenePatch, SimError,
};
use crate::appearance::{colorize_scan, SurfaceAppearance, Texture};
use marr_geom::{Isometry3, Point3, Vector3};

/// The room's surfaces (labels 1-5: back wall, floor, left wall, sphere, cylinder).
pub fn textured_room() -> (Vec<ScenePatch>, Vec<SurfaceAppearance>) {
    let plane = |point: [f64; 3], normal: [f64; 3], label| ScenePatch {
        surface: AnalyticSurface::Plane {
            point: Point3::from(point),
            normal: Vector3::from(normal),
        },
        clip: None,
        label,
    };
    let patches = vec![
        // At 2.9 m, in the middle of a row of checker cubes (at 3.0 m the range noise would
        // flip pixels between two cubes).
        plane([0.0, 0.0, 2.9], [0.0, 0.0, -1.0], 1),
        plane([0.0, 0.8, 0.0], [0.0, -1.0, 0.0], 2),
        plane([-1.3, 0.0, 0.0], [1.0, 0.0, 0.0], 3),
        ScenePatch {
            surface: AnalyticSurface::Sphere {
                center: Point3::new(0.35, 0.45, 2.2),
                radius: 0.3,
            },
            clip: None,
            label: 4,
        },
        ScenePatch {
            surface: AnalyticSurface::Cylinder {
                axis_point: Point3::new(-0.5, 0.0, 2.4),
                axis: Vector3::y(),
                radius: 0.18,
            },
            clip: None,
            label: 5,
        },
    ];
    let look = |label, albedo, texture| SurfaceAppearance {
        label,
        albedo,
        texture,
    };
    let appearance = vec![
        look(
            1,
            [200, 180, 140],
            Texture::Checker {
                period_m: 0.2,
                contrast: 0.6,
            },
        ),
        look(
            2,
            [120, 90, 60],
            Texture::Stripes {
                period_m: 0.25,
                contrast: 0.5,
            },
        ),
        look(
            3,
            [90, 140, 200],
            Texture::Checker {
                period_m: 0.3,
                contrast: 0.5,
            },
        ),
        look(4, [220, 40, 40], Texture::Uniform),
        look(
            5,
            [40, 180, 60],
            Texture::Stripes {
                period_m: 0.05,
                contrast: 0.7,
            },
        ),
    ];
    (patches, appearance)
}

/// A coloured 640 x 480 scan of [`textured_room`] from `world_from_sensor` with Gaussian
/// range noise `noise_sigma_m` (metres) drawn from `seed`.
///
/// # Errors
/// As [`scan_scene`].
pub fn scan_textured_room(
    world_from_sensor: &Isometry3<f64>,
    noise_sigma_m: f64,
    seed: u64,
) -> Result<AnalyticScan, SimError> {
    let (patches, appearance) = textured_room();
    let mut s = scan_scene(
        &patches,
        &AnalyticScanParams {
            world_from_sensor: *world_from_sensor,
            noise_sigma_m,
            seed,
            ..Default::default()
        },
    )?;
    colorize_scan(&mut s, &appearance, [0, 0, 0, 255]);
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_surface_of_the_room_is_seen_in_colour() {
        let s = scan_textured_room(&Isometry3::identity(), 0.0, 1).unwrap();
        let labels = s.image.labels.as_ref().unwrap();
        let colors = s.image.colors.as_ref().unwrap();
        for l in 1..=5u32 {
            let px: Vec<usize> = (0..labels.len()).filter(|&i| labels[i] == l).collect();
            assert!(px.len() > 2000, "surface {l}: {} pixels", px.len());
            assert!(
                px.iter().all(|&i| colors[i] != [0, 0, 0, 255]),
                "surface {l} uncoloured"
            );
        }
    }
}
