//! False colours: per-pixel scalars and per-pixel colours as pictures.
//!
//! Colour maps are written by hand (a few lines each): `Turbo` (Google's polynomial
//! approximation, for magnitudes) and `Diverging` (blue - white - red, for signed
//! quantities such as H and K, symmetric about zero).

use image::{Rgb, RgbImage};

/// How values become colours.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColorMap {
    /// Sequential rainbow-like map for magnitudes (shape index, curvedness, depth).
    Turbo,
    /// Blue (negative) - white (zero) - red (positive), symmetric about zero.
    Diverging,
}

impl ColorMap {
    /// The colour of a finite value `v` when the picture spans `range` (`(lo, hi)`, in the
    /// unit of the values): Turbo maps `lo..hi` onto its ramp, Diverging maps
    /// `-m..m` with `m = max(|lo|, |hi|)` (values outside are clamped). This is exactly the
    /// colour [`scalar_image`] gives the pixel.
    pub fn color(self, v: f64, range: (f64, f64)) -> Rgb<u8> {
        let (lo, hi) = range;
        match self {
            ColorMap::Turbo => turbo((v - lo) / (hi - lo)),
            ColorMap::Diverging => diverging(v / hi.abs().max(lo.abs())),
        }
    }

    /// The values the picture's colours actually span for `range`: `range` itself for
    /// Turbo, `(-m, m)` with `m = max(|lo|, |hi|)` for Diverging (what a colour bar shows).
    pub fn displayed_range(self, range: (f64, f64)) -> (f64, f64) {
        match self {
            ColorMap::Turbo => range,
            ColorMap::Diverging => {
                let m = range.0.abs().max(range.1.abs());
                (-m, m)
            }
        }
    }
}

/// Colour of invalid pixels (no return / undefined value).
pub const INVALID: Rgb<u8> = Rgb([0, 0, 0]);

fn turbo(t: f64) -> Rgb<u8> {
    let t = t.clamp(0.0, 1.0);
    // Polynomial fit of the Turbo colour map (Mikhailov, 2019), evaluated per channel.
    let r = 0.13572138
        + t * (4.61539260
            + t * (-42.66032258 + t * (132.13108234 + t * (-152.94239396 + t * 59.28637943))));
    let g = 0.09140261
        + t * (2.19418839
            + t * (4.84296658 + t * (-14.18503333 + t * (4.27729857 + t * 2.82956604))));
    let b = 0.10667330
        + t * (12.64194608
            + t * (-60.58204836 + t * (110.36276771 + t * (-89.90310912 + t * 27.34824973))));
    let c = |v: f64| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
    Rgb([c(r), c(g), c(b)])
}

fn diverging(t: f64) -> Rgb<u8> {
    // t in [-1, 1]
    let t = t.clamp(-1.0, 1.0);
    let lerp = |a: f64, b: f64, s: f64| a + (b - a) * s;
    let (r, g, b) = if t < 0.0 {
        let s = -t;
        (lerp(1.0, 0.17, s), lerp(1.0, 0.35, s), lerp(1.0, 0.75, s))
    } else {
        (lerp(1.0, 0.75, t), lerp(1.0, 0.12, t), lerp(1.0, 0.15, t))
    };
    Rgb([(r * 255.0) as u8, (g * 255.0) as u8, (b * 255.0) as u8])
}

/// The colour of [`ColorMap::Turbo`] at `t` in `[0, 1]` (clamped).
pub fn turbo_color(t: f64) -> Rgb<u8> {
    turbo(t)
}

/// The value range used by [`scalar_image`] when none is given: the 2nd and 98th
/// percentiles of the finite values (symmetric about zero for [`ColorMap::Diverging`]).
pub fn robust_range(values: &[f64], map: ColorMap) -> (f64, f64) {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return (0.0, 1.0);
    }
    v.sort_by(f64::total_cmp);
    let q = |f: f64| v[((v.len() - 1) as f64 * f).round() as usize];
    match map {
        ColorMap::Turbo => {
            let (lo, hi) = (q(0.02), q(0.98));
            if hi > lo {
                (lo, hi)
            } else {
                (lo, lo + 1.0)
            }
        }
        ColorMap::Diverging => {
            let m = q(0.02).abs().max(q(0.98).abs());
            let m = if m > 0.0 { m } else { 1.0 };
            (-m, m)
        }
    }
}

/// A false-colour picture of a row-major per-pixel scalar; non-finite values are black.
///
/// `range` defaults to [`robust_range`]. [`crate::scalar_image_with_bar`] draws the same
/// picture with its colour bar.
///
/// # Example
/// ```
/// use marr_viz::{scalar_image, ColorMap};
/// let img = scalar_image(&[0.0, 1.0, f64::NAN, 0.5], 2, 2, ColorMap::Turbo, None);
/// assert_eq!(img.dimensions(), (2, 2));
/// ```
pub fn scalar_image(
    values: &[f64],
    width: usize,
    height: usize,
    map: ColorMap,
    range: Option<(f64, f64)>,
) -> RgbImage {
    let range = range.unwrap_or_else(|| robust_range(values, map));
    let mut img = RgbImage::new(width as u32, height as u32);
    for (i, px) in img.pixels_mut().enumerate() {
        let v = values.get(i).copied().unwrap_or(f64::NAN);
        *px = if !v.is_finite() {
            INVALID
        } else {
            map.color(v, range)
        };
    }
    img
}

/// A picture from one colour per pixel, row-major (`None` = black).
pub fn palette_image(colors: &[Option<[u8; 3]>], width: usize, height: usize) -> RgbImage {
    let mut img = RgbImage::new(width as u32, height as u32);
    for (i, px) in img.pixels_mut().enumerate() {
        *px = colors.get(i).copied().flatten().map(Rgb).unwrap_or(INVALID);
    }
    img
}

/// Pixel colours of unit normals (`RGB = (1 - n) / 2`, so a normal facing the sensor, -z,
/// is bluish); `None` where the normal is undefined.
pub fn normal_colors(normals: &[nalgebra::Vector3<f64>]) -> Vec<Option<[u8; 3]>> {
    normals
        .iter()
        .map(|n| {
            n.iter().all(|c| c.is_finite()).then(|| {
                [0, 1, 2].map(|k| ((0.5 - 0.5 * n[k]) * 255.0).round().clamp(0.0, 255.0) as u8)
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maps_hit_their_ends() {
        assert_eq!(diverging(0.0), Rgb([255, 255, 255]));
        // The polynomial Turbo is dark at 0 (35, 23, 27) and blue soon after.
        let lo = turbo(0.15);
        let hi = turbo(1.0);
        assert!(lo[2] > lo[0], "turbo is blue-ish near its start: {lo:?}");
        assert!(hi[0] > hi[2], "turbo ends red-ish: {hi:?}");
    }

    #[test]
    fn robust_range_is_symmetric_for_diverging() {
        let (lo, hi) = robust_range(&[-1.0, 0.5, 2.0, f64::NAN], ColorMap::Diverging);
        assert_eq!(lo, -hi);
    }

    #[test]
    fn the_map_colour_is_the_picture_colour() {
        let v = [-0.3, 0.0, 0.7, 2.0];
        for map in [ColorMap::Turbo, ColorMap::Diverging] {
            let range = robust_range(&v, map);
            let img = scalar_image(&v, 4, 1, map, None);
            for (i, &x) in v.iter().enumerate() {
                assert_eq!(
                    *img.get_pixel(i as u32, 0),
                    map.color(x, range),
                    "{map:?} {x}"
                );
            }
        }
        assert_eq!(
            ColorMap::Diverging.displayed_range((-0.5, 2.0)),
            (-2.0, 2.0)
        );
        assert_eq!(ColorMap::Turbo.displayed_range((-0.5, 2.0)), (-0.5, 2.0));
    }
}
