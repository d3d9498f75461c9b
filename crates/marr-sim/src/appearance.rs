//! Colour for simulated scans: a per-surface albedo and a procedural texture, so that
//! appearance (mean colours, colour histograms, colour edges) has exact ground truth.
//!
//! A [`SurfaceAppearance`] gives the albedo (sRGB, 0-255) of the pixels of one label and a
//! [`Texture`] that modulates it as a function of the surface point in the **world** frame
//! (so the texture sticks to the surface when the sensor moves). There is no shading: the
//! colour of a pixel is exactly `albedo * texture(p)`, which is what appearance tests
//! compare against ([`color_at`]).
//!
//! Written by hand: a few lines of arithmetic; no crate models this.

use crate::analytic::AnalyticScan;
use marr_geom::{Point3, Rgba};

/// A procedural texture on a surface (world frame, metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Texture {
    /// Uniform colour: the albedo everywhere.
    Uniform,
    /// A 3D checkerboard of cubes of side `period_m`: the albedo on even cells, the albedo
    /// scaled by `1 - contrast` on odd cells.
    Checker {
        /// Cube side (metres, > 0).
        period_m: f64,
        /// Brightness drop on odd cells (0 = uniform, 1 = black).
        contrast: f64,
    },
    /// Stripes across world `x`: brightness `1 - contrast * (1 + sin(2 pi x / period)) / 2`.
    Stripes {
        /// Stripe period (metres, > 0).
        period_m: f64,
        /// Brightness amplitude (0-1).
        contrast: f64,
    },
}

/// The appearance of the pixels carrying one label.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceAppearance {
    /// The label (as in `RangeImage::labels`).
    pub label: u32,
    /// Albedo (sRGB, 0-255).
    pub albedo: [u8; 3],
    /// Texture modulating the albedo.
    pub texture: Texture,
}

/// The brightness factor of `texture` at `p_in_world` (0-1).
pub fn texture_factor(texture: &Texture, p_in_world: &Point3<f64>) -> f64 {
    match *texture {
        Texture::Uniform => 1.0,
        Texture::Checker { period_m, contrast } => {
            if period_m.is_nan() || period_m <= 0.0 {
                return 1.0;
            }
            let c = (p_in_world.x / period_m).floor()
                + (p_in_world.y / period_m).floor()
                + (p_in_world.z / period_m).floor();
            if (c as i64).rem_euclid(2) == 0 {
                1.0
            } else {
                1.0 - contrast.clamp(0.0, 1.0)
            }
        }
        Texture::Stripes { period_m, contrast } => {
            if period_m.is_nan() || period_m <= 0.0 {
                return 1.0;
            }
            let s = (2.0 * std::f64::consts::PI * p_in_world.x / period_m).sin();
            1.0 - contrast.clamp(0.0, 1.0) * 0.5 * (1.0 + s)
        }
    }
}

/// The exact colour of a surface with appearance `a` at `p_in_world`.
pub fn color_at(a: &SurfaceAppearance, p_in_world: &Point3<f64>) -> Rgba {
    let f = texture_factor(&a.texture, p_in_world);
    let c = |v: u8| (f64::from(v) * f).round().clamp(0.0, 255.0) as u8;
    [c(a.albedo[0]), c(a.albedo[1]), c(a.albedo[2]), 255]
}

/// Colours a scan in place: every pixel whose label has an appearance gets
/// [`color_at`] of its point (moved into the world frame by the scan's
/// `world_from_sensor`); other pixels (misses, unlisted labels) get `background`.
///
/// The points carry the scan's range noise, so a pixel within the noise of a checker
/// boundary may take the neighbouring cell's colour; with no noise the colour is exact.
pub fn colorize_scan(scan: &mut AnalyticScan, appearance: &[SurfaceAppearance], background: Rgba) {
    let img = &mut scan.image;
    let labels = img.labels.clone().unwrap_or_else(|| vec![0; img.len()]);
    let mut colors = vec![background; img.len()];
    for (i, c) in colors.iter_mut().enumerate() {
        if !img.valid[i] {
            continue;
        }
        if let Some(a) = appearance.iter().find(|a| a.label == labels[i]) {
            *c = color_at(a, &(img.world_from_sensor * img.points[i]));
        }
    }
    img.colors = Some(colors);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analytic::{scan_range_image, AnalyticScanParams, AnalyticSurface};

    #[test]
    fn checker_alternates_and_uniform_keeps_the_albedo() {
        let a = SurfaceAppearance {
            label: 1,
            albedo: [200, 100, 50],
            texture: Texture::Checker {
                period_m: 0.1,
                contrast: 0.5,
            },
        };
        assert_eq!(
            color_at(&a, &Point3::new(0.05, 0.05, 0.05)),
            [200, 100, 50, 255]
        );
        assert_eq!(
            color_at(&a, &Point3::new(0.15, 0.05, 0.05)),
            [100, 50, 25, 255]
        );
        let u = SurfaceAppearance {
            texture: Texture::Uniform,
            ..a
        };
        assert_eq!(
            color_at(&u, &Point3::new(0.15, 0.05, 0.05)),
            [200, 100, 50, 255]
        );
    }

    #[test]
    fn colorize_paints_hits_and_leaves_misses_at_the_background() {
        let mut scan = scan_range_image(
            &AnalyticSurface::Sphere {
                center: Point3::new(0.0, 0.0, 1.0),
                radius: 0.2,
            },
            &AnalyticScanParams {
                width: 64,
                height: 48,
                sensor: marr_geom::SensorModel::Pinhole(marr_geom::PinholeIntrinsics {
                    fx: 52.5,
                    fy: 52.5,
                    cx: 31.5,
                    cy: 23.5,
                }),
                ..Default::default()
            },
        )
        .unwrap();
        let app = [SurfaceAppearance {
            label: 1,
            albedo: [10, 200, 30],
            texture: Texture::Uniform,
        }];
        colorize_scan(&mut scan, &app, [0, 0, 0, 255]);
        let colors = scan.image.colors.as_ref().unwrap();
        let centre = scan.image.index(23, 31);
        assert!(scan.image.valid[centre]);
        assert_eq!(colors[centre], [10, 200, 30, 255]);
        assert!(
            !scan.image.valid[0],
            "the corner ray misses a 0.2 m sphere at 1 m"
        );
        assert_eq!(colors[0], [0, 0, 0, 255]);
    }
}
