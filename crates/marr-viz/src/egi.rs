//! Pictures of an extended Gaussian image (EGI) over the unit sphere of directions.

use crate::colormap::turbo_color;
use image::{Rgb, RgbImage};

/// The two hemispheres of an extended Gaussian image side by side, seen from the oblique
/// direction (1, 1, 1) (left) and from (-1, -1, -1) (right) so that the six axis directions
/// all show; each cell is coloured by the square root of its weight (turbo), empty cells
/// light grey, cell borders drawn thin. `cell_of` maps a unit direction to a cell index.
pub fn egi_image(
    weights: &[f64],
    cell_of: impl Fn(&nalgebra::Vector3<f64>) -> Option<usize>,
    radius_px: u32,
) -> RgbImage {
    let r = radius_px as f64;
    let (w, h) = (4 * radius_px + 12, 2 * radius_px + 8);
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let max = weights
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max);
    let mut cells = vec![None; (w * h) as usize];
    for (side, cx) in [(1.0, r + 4.0), (-1.0, 3.0 * r + 8.0)] {
        // View frame: z toward the viewer along side * (1, 1, 1), x to the right, y up.
        let z = nalgebra::Vector3::new(1.0, 1.0, 1.0).normalize() * side;
        let x = nalgebra::Vector3::z().cross(&z).normalize();
        let y = z.cross(&x);
        let cy = r + 4.0;
        for py in 0..h {
            for px in 0..w {
                let (u, v) = ((px as f64 + 0.5 - cx) / r, (cy - py as f64 - 0.5) / r);
                let d2 = u * u + v * v;
                if d2 > 1.0 {
                    continue;
                }
                let dir = x * u + y * v + z * (1.0 - d2).sqrt();
                cells[(py * w + px) as usize] = cell_of(&dir);
            }
        }
    }
    for py in 0..h {
        for px in 0..w {
            let Some(c) = cells[(py * w + px) as usize] else {
                continue;
            };
            let border = (px + 1 < w && cells[(py * w + px + 1) as usize].is_some_and(|d| d != c))
                || (py + 1 < h && cells[((py + 1) * w + px) as usize].is_some_and(|d| d != c));
            let v = weights.get(c).copied().unwrap_or(0.0);
            let col = if border {
                Rgb([120, 120, 120])
            } else if v > 0.0 && max > 0.0 {
                turbo_color(0.15 + 0.85 * (v / max).sqrt())
            } else {
                Rgb([225, 225, 225])
            };
            img.put_pixel(px, py, col);
        }
    }
    img
}
