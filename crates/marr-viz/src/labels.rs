//! Label pictures: one colour per label, labels over a shaded range image, and the name of the coloured preview written beside
//! a 16-bit label PNG (which most viewers show black: labels 1, 2, 3 of 65535 are dark grey).

use crate::colormap::INVALID;
use image::{Rgb, RgbImage};
use marr_geom::RangeImage;
use nalgebra::{Point3, Vector3};
use std::path::{Path, PathBuf};

/// A distinct colour for label `l` (0 = black: no label), from a golden-ratio hue walk.
///
/// Labels 1 to 422 all get different colours, none darker than 70 % value; the walk comes
/// back after that (measured: 423 repeats 46's colour), so pictures of more labels may show
/// two far-apart labels alike.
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

/// A picture of a row-major label image in [`label_color`]s (0 = black). This is also the
/// coloured preview of a 16-bit label PNG ([`preview_path`]).
///
/// # Example
/// ```
/// use marr_viz::{label_color, label_image};
/// let img = label_image(&[0, 1, 2, 2], 2, 2);
/// assert_eq!(*img.get_pixel(0, 0), image::Rgb([0, 0, 0]));
/// assert_eq!(*img.get_pixel(1, 1), label_color(2));
/// ```
pub fn label_image(labels: &[u32], width: usize, height: usize) -> RgbImage {
    let mut img = RgbImage::new(width as u32, height as u32);
    for (i, px) in img.pixels_mut().enumerate() {
        *px = label_color(labels.get(i).copied().unwrap_or(0));
    }
    img
}

/// The labels of a range image's pixels in their [`label_color`]s blended 60/40 over the
/// image shaded by its normals (Lambert, light along the viewing ray; the normals from the
/// cross product of the neighbouring points' offsets), unlabelled pixels grey, invalid ones
/// black. `labels` is row-major on the image's grid (0 = no label).
pub fn label_overlay(image: &RangeImage, labels: &[u32]) -> RgbImage {
    let (w, h) = (image.width, image.height);
    let mut img = RgbImage::new(w as u32, h as u32);
    let pt = |r: usize, c: usize| -> Option<Point3<f64>> {
        let i = r * w + c;
        (image.valid.get(i) == Some(&true)).then(|| image.points[i])
    };
    for r in 0..h {
        for c in 0..w {
            let Some(p) = pt(r, c) else {
                continue;
            };
            let dx = match (c + 1 < w).then(|| pt(r, c + 1)).flatten() {
                Some(q) => q - p,
                None => match (c > 0).then(|| pt(r, c - 1)).flatten() {
                    Some(q) => p - q,
                    None => Vector3::zeros(),
                },
            };
            let dy = match (r + 1 < h).then(|| pt(r + 1, c)).flatten() {
                Some(q) => q - p,
                None => match (r > 0).then(|| pt(r - 1, c)).flatten() {
                    Some(q) => p - q,
                    None => Vector3::zeros(),
                },
            };
            let n = dx.cross(&dy);
            let view = p.coords.try_normalize(1e-12).unwrap_or(Vector3::z());
            let shade = n
                .try_normalize(1e-15)
                .map(|n| n.dot(&view).abs())
                .unwrap_or(0.5);
            let g = 40.0 + 200.0 * shade;
            let l = labels.get(r * w + c).copied().unwrap_or(0);
            let px = if l == 0 {
                [g as u8; 3]
            } else {
                let col = label_color(l).0;
                std::array::from_fn(|k| (0.6 * col[k] as f64 + 0.4 * g).round() as u8)
            };
            img.put_pixel(c as u32, r as u32, Rgb(px));
        }
    }
    img
}

/// The coloured preview written beside the label PNG `label_png`: `<stem>_preview.png` in
/// the same directory (`labels.png` -> `labels_preview.png`, `bh_labels.png` ->
/// `bh_labels_preview.png`).
///
/// # Example
/// ```
/// use std::path::Path;
/// assert_eq!(
///     marr_viz::preview_path(Path::new("out/bh_labels.png")),
///     Path::new("out/bh_labels_preview.png")
/// );
/// ```
pub fn preview_path(label_png: &Path) -> PathBuf {
    let stem = label_png
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "labels".into());
    label_png.with_file_name(format!("{stem}_preview.png"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn label_zero_is_black_and_small_labels_are_distinct_and_visible() {
        assert_eq!(label_color(0), INVALID);
        assert_eq!(
            label_color(423),
            label_color(46),
            "the measured first repeat"
        );
        // The labels a segmentation or a scan of one part produce (a labelled CAD part has
        // at most a few hundred faces): 1..=422 all get different colours, none dark; 423
        // is the first to repeat one (46's).
        let mut seen = std::collections::HashMap::new();
        for l in 1..=422u32 {
            let c = label_color(l).0;
            assert!(
                seen.insert(c, l).is_none(),
                "label {l} repeats colour {c:?}"
            );
            assert!(
                c.iter().copied().max().unwrap_or(0) >= 150,
                "label {l} is bright enough to see: {c:?}"
            );
        }
    }

    #[test]
    fn a_label_image_is_the_palette_pixel_by_pixel() {
        let labels = [0, 3, 3, 2001, 7, 0];
        let img = label_image(&labels, 3, 2);
        assert_eq!(img.dimensions(), (3, 2));
        for (i, &l) in labels.iter().enumerate() {
            let (x, y) = ((i % 3) as u32, (i / 3) as u32);
            assert_eq!(*img.get_pixel(x, y), label_color(l));
        }
    }

    #[test]
    fn preview_sits_beside_its_label_png() {
        assert_eq!(
            preview_path(Path::new("/tmp/seg/labels.png")),
            Path::new("/tmp/seg/labels_preview.png")
        );
        assert_eq!(
            preview_path(Path::new("scan_labels.png")),
            Path::new("scan_labels_preview.png")
        );
    }
}
