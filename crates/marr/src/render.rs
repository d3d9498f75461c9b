//! Pictures: false-colour maps of per-pixel scalars, label images and class maps (PNG).
//!
//! Colour maps are written by hand (a few lines each): `Turbo` (Google's polynomial
//! approximation, for magnitudes) and `Diverging` (blue - white - red, for signed
//! quantities such as H and K, symmetric about zero).

use image::{Rgb, RgbImage};
use std::path::Path;

/// How values become colours.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColorMap {
    /// Sequential rainbow-like map for magnitudes (shape index, curvedness, depth).
    Turbo,
    /// Blue (negative) - white (zero) - red (positive), symmetric about zero.
    Diverging,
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
/// `range` defaults to [`robust_range`].
///
/// # Example
/// ```
/// use marr::render::{scalar_image, ColorMap};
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
    let (lo, hi) = range.unwrap_or_else(|| robust_range(values, map));
    let mut img = RgbImage::new(width as u32, height as u32);
    for (i, px) in img.pixels_mut().enumerate() {
        let v = values.get(i).copied().unwrap_or(f64::NAN);
        *px = if !v.is_finite() {
            INVALID
        } else {
            match map {
                ColorMap::Turbo => turbo((v - lo) / (hi - lo)),
                ColorMap::Diverging => diverging(v / hi.abs().max(lo.abs())),
            }
        };
    }
    img
}

/// A distinct colour for label `l` (0 = black: no label), from a golden-ratio hue walk.
pub fn label_color(l: u32) -> Rgb<u8> {
    if l == 0 {
        return INVALID;
    }
    let h = (l as f64 * 0.618_033_988_75).fract() * 6.0;
    let (s, v) = (
        0.65 + 0.35 * ((l / 7) % 2) as f64,
        0.95 - 0.25 * ((l / 3) % 2) as f64,
    );
    let c = v * s;
    let x = c * (1.0 - ((h % 2.0) - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    let q = |t: f64| ((t + m) * 255.0).round() as u8;
    Rgb([q(r), q(g), q(b)])
}

/// A picture of a row-major label image (0 = black).
pub fn label_image(labels: &[u32], width: usize, height: usize) -> RgbImage {
    let mut img = RgbImage::new(width as u32, height as u32);
    for (i, px) in img.pixels_mut().enumerate() {
        *px = label_color(labels.get(i).copied().unwrap_or(0));
    }
    img
}

/// A picture from one colour per pixel (`None` = black).
pub fn palette_image(colors: &[Option<[u8; 3]>], width: usize, height: usize) -> RgbImage {
    let mut img = RgbImage::new(width as u32, height as u32);
    for (i, px) in img.pixels_mut().enumerate() {
        *px = colors.get(i).copied().flatten().map(Rgb).unwrap_or(INVALID);
    }
    img
}

/// Saves a picture as PNG, refusing to replace an existing file unless `overwrite`.
///
/// # Errors
/// A message naming the file when it exists (and `overwrite` is false) or cannot be written.
pub fn save_png(img: &RgbImage, path: &Path, overwrite: bool) -> Result<(), String> {
    if path.exists() && !overwrite {
        return Err(format!(
            "{}: exists; refusing to overwrite (pass --force)",
            path.display()
        ));
    }
    img.save_with_format(path, image::ImageFormat::Png)
        .map_err(|e| format!("{}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maps_hit_their_ends() {
        assert_eq!(diverging(0.0), Rgb([255, 255, 255]));
        let lo = turbo(0.0);
        let hi = turbo(1.0);
        assert!(lo[2] > lo[0], "turbo starts blue-ish: {lo:?}");
        assert!(hi[0] > hi[2], "turbo ends red-ish: {hi:?}");
        assert_eq!(label_color(0), INVALID);
        assert_ne!(label_color(1), label_color(2));
    }

    #[test]
    fn robust_range_is_symmetric_for_diverging() {
        let (lo, hi) = robust_range(&[-1.0, 0.5, 2.0, f64::NAN], ColorMap::Diverging);
        assert_eq!(lo, -hi);
    }
}
