//! Pixel-space drawing over a picture of a range image: its background (the colour image
//! dimmed, or a grey shading of the depth), lines and discs in pixel coordinates (`x` =
//! column, `y` = row, pixel centres at integers). Used by the pictures of the RGB-D
//! hierarchy ([`crate::ecv`]) and of grasp hypotheses.

use image::{Rgb, RgbImage};
use marr_geom::RangeImage;

/// The background of a picture over a range image: the colour image dimmed to 60 %, or,
/// without colour, a grey shading of the depth `z` (near = light, 200 down to 50), black
/// where there is no depth. `img.width x img.height` pixels.
pub fn range_background(img: &RangeImage) -> RgbImage {
    let (w, h) = (img.width as u32, img.height as u32);
    let mut out = RgbImage::new(w, h);
    match &img.colors {
        Some(c) => {
            for (i, px) in out.pixels_mut().enumerate() {
                let q = c[i];
                *px = Rgb([q[0], q[1], q[2]].map(|v| (f64::from(v) * 0.6) as u8));
            }
        }
        None => {
            let zs: Vec<f64> = (0..img.len())
                .filter(|&i| img.valid[i] && img.points[i].z.is_finite())
                .map(|i| img.points[i].z)
                .collect();
            let lo = zs.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = zs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            for (i, px) in out.pixels_mut().enumerate() {
                let z = img.points[i].z;
                *px = if img.valid[i] && z.is_finite() && hi > lo {
                    let g = 200.0 - 150.0 * (z - lo) / (hi - lo);
                    Rgb([g as u8; 3])
                } else {
                    Rgb([0, 0, 0])
                };
            }
        }
    }
    out
}

/// Sets one pixel, ignoring pixels outside the picture.
fn put(img: &mut RgbImage, x: i64, y: i64, c: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, Rgb(c));
    }
}

/// Draws a 1-pixel line from `a` to `b` (pixels; at most 4,096 steps, clipped to the
/// picture).
pub fn draw_line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), c: [u8; 3]) {
    let steps = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).clamp(1, 4096);
    for s in 0..=steps {
        let t = s as f64 / steps as f64;
        put(
            img,
            (a.0 + (b.0 - a.0) * t).round() as i64,
            (a.1 + (b.1 - a.1) * t).round() as i64,
            c,
        );
    }
}

/// How [`draw_circle`] draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CircleFill {
    /// A disc: every pixel within the radius.
    Filled,
    /// A ring: the pixels within 0.6 px of the radius.
    Outline,
}

/// Draws a circle of radius `r` (pixels) about `c` (rounded to the nearest pixel), clipped
/// to the picture.
pub fn draw_circle(img: &mut RgbImage, c: (f64, f64), r: f64, col: [u8; 3], fill: CircleFill) {
    let ri = r.ceil() as i64;
    for dy in -ri..=ri {
        for dx in -ri..=ri {
            let d = ((dx * dx + dy * dy) as f64).sqrt();
            let on = match fill {
                CircleFill::Filled => d <= r,
                CircleFill::Outline => (d - r).abs() < 0.6,
            };
            if on {
                put(img, c.0.round() as i64 + dx, c.1.round() as i64 + dy, col);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use marr_geom::{Point3, SensorModel};

    #[test]
    fn discs_rings_and_lines_stay_inside_the_picture() {
        let mut img = RgbImage::new(9, 9);
        draw_circle(&mut img, (4.0, 4.0), 2.0, [255, 0, 0], CircleFill::Filled);
        assert_eq!(img.get_pixel(4, 4).0, [255, 0, 0]);
        assert_eq!(img.get_pixel(6, 4).0, [255, 0, 0], "radius 2 reaches 2 px");
        assert_eq!(
            img.get_pixel(6, 6).0,
            [0, 0, 0],
            "the corner is 2.83 px away"
        );
        let mut ring = RgbImage::new(9, 9);
        draw_circle(&mut ring, (4.0, 4.0), 3.0, [0, 255, 0], CircleFill::Outline);
        assert_eq!(
            ring.get_pixel(4, 4).0,
            [0, 0, 0],
            "a ring leaves its centre"
        );
        assert_eq!(ring.get_pixel(7, 4).0, [0, 255, 0]);
        draw_line(&mut img, (-5.0, 0.0), (20.0, 0.0), [0, 0, 255]);
        assert!((0..9).all(|x| img.get_pixel(x, 0).0 == [0, 0, 255]));
    }

    #[test]
    fn depth_background_is_light_near_and_black_without_depth() {
        let k = marr_geom::PinholeIntrinsics {
            fx: 1.0,
            fy: 1.0,
            cx: 1.0,
            cy: 0.0,
        };
        let mut r = RangeImage::new(3, 1, SensorModel::Pinhole(k));
        r.set(0, 0, Point3::new(0.0, 0.0, 1.0)).unwrap();
        r.set(0, 1, Point3::new(0.0, 0.0, 2.0)).unwrap();
        let b = range_background(&r);
        assert_eq!(b.get_pixel(0, 0).0, [200; 3]);
        assert_eq!(b.get_pixel(1, 0).0, [50; 3]);
        assert_eq!(b.get_pixel(2, 0).0, [0; 3]);
    }
}
