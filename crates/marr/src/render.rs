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

/// Saves a picture as PNG, whole (`marr_io::output::write_file`: temporary sibling, then
/// rename; a link is replaced, never followed), refusing to replace an existing file unless
/// `overwrite`.
///
/// # Errors
/// A message naming the file when it exists (and `overwrite` is false) or cannot be written.
pub fn save_png(img: &RgbImage, path: &Path, overwrite: bool) -> Result<(), String> {
    let mut buf = std::io::Cursor::new(Vec::new());
    img.write_to(&mut buf, image::ImageFormat::Png)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    marr_io::output::write_file(path, buf.get_ref(), overwrite).map_err(|e| e.to_string())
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
        assert_eq!(label_color(0), INVALID);
        assert_ne!(label_color(1), label_color(2));
    }

    #[test]
    fn robust_range_is_symmetric_for_diverging() {
        let (lo, hi) = robust_range(&[-1.0, 0.5, 2.0, f64::NAN], ColorMap::Diverging);
        assert_eq!(lo, -hi);
    }
}

/// An orthographic camera for drawing a mesh and 3D overlays into the same picture.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeshView {
    /// Rotation taking model coordinates into the view frame (x right, y down, z away).
    pub view_from_model: nalgebra::Rotation3<f64>,
    /// Model-frame point at the picture centre.
    pub center: nalgebra::Point3<f64>,
    /// Pixels per metre.
    pub scale: f64,
    /// Picture width and height (pixels).
    pub size: (u32, u32),
}

impl MeshView {
    /// A view looking along the direction of least extent of `points` (so the picture shows
    /// the largest silhouette), tilted a little so that depth reads, fitting the points into
    /// `size` with a margin.
    pub fn fit(points: &[nalgebra::Point3<f64>], size: (u32, u32)) -> Self {
        let finite: Vec<_> = points
            .iter()
            .filter(|p| p.coords.iter().all(|c| c.is_finite()))
            .collect();
        let n = finite.len().max(1) as f64;
        let c = finite
            .iter()
            .fold(nalgebra::Vector3::zeros(), |a, p| a + p.coords)
            / n;
        let mut cov = nalgebra::Matrix3::zeros();
        for p in &finite {
            let d = p.coords - c;
            cov += d * d.transpose();
        }
        let eig = nalgebra::SymmetricEigen::new(cov);
        let mut idx = [0usize, 1, 2];
        idx.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let x = eig.eigenvectors.column(idx[0]).into_owned();
        let z = eig.eigenvectors.column(idx[2]).into_owned();
        let y = z.cross(&x);
        let base = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_rows(&[
            x.transpose(),
            y.transpose(),
            z.transpose(),
        ]));
        let tilt = nalgebra::Rotation3::from_euler_angles(0.45, -0.35, 0.0);
        let view_from_model = tilt * base;
        let mut lo = nalgebra::Vector2::new(f64::INFINITY, f64::INFINITY);
        let mut hi = -lo;
        for p in &finite {
            let q = view_from_model * (p.coords - c);
            lo = lo.inf(&q.xy());
            hi = hi.sup(&q.xy());
        }
        let ext = (hi - lo).map(|e| e.max(1e-12));
        let scale = 0.9 * (size.0 as f64 / ext.x).min(size.1 as f64 / ext.y);
        let mid = (lo + hi) / 2.0;
        let center = nalgebra::Point3::from(
            c + view_from_model.inverse() * nalgebra::Vector3::new(mid.x, mid.y, 0.0),
        );
        Self {
            view_from_model,
            center,
            scale,
            size,
        }
    }

    /// Pixel coordinates and view depth of a model-frame point.
    pub fn project(&self, p: &nalgebra::Point3<f64>) -> (f64, f64, f64) {
        let q = self.view_from_model * (p - self.center);
        (
            self.size.0 as f64 / 2.0 + q.x * self.scale,
            self.size.1 as f64 / 2.0 + q.y * self.scale,
            q.z,
        )
    }
}

/// Renders a mesh with a depth buffer and Lambert shading (light from the viewer), faces
/// tinted by `face_color` (e.g. by label); background white.
pub fn render_mesh(
    mesh: &marr_geom::TriangleMesh,
    view: &MeshView,
    face_color: impl Fn(usize) -> [u8; 3],
) -> RgbImage {
    let (w, h) = view.size;
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let mut depth = vec![f64::INFINITY; (w * h) as usize];
    let eye = view.view_from_model.inverse() * nalgebra::Vector3::new(0.0, 0.0, -1.0);
    for f in 0..mesh.faces.len() {
        let tri = mesh.triangle(f);
        let p: Vec<(f64, f64, f64)> = tri.iter().map(|v| view.project(v)).collect();
        let n = mesh.face_cross(f);
        let len = n.norm();
        if len.is_nan() || len <= 0.0 {
            continue;
        }
        let shade = 0.35 + 0.65 * (n / len).dot(&eye).abs();
        let base = face_color(f);
        let col = Rgb(base.map(|c| (c as f64 * shade).round().clamp(0.0, 255.0) as u8));
        let (x0, x1) = (
            p.iter().map(|q| q.0).fold(f64::INFINITY, f64::min),
            p.iter().map(|q| q.0).fold(f64::NEG_INFINITY, f64::max),
        );
        let (y0, y1) = (
            p.iter().map(|q| q.1).fold(f64::INFINITY, f64::min),
            p.iter().map(|q| q.1).fold(f64::NEG_INFINITY, f64::max),
        );
        if !(x0.is_finite() && x1.is_finite() && y0.is_finite() && y1.is_finite()) {
            continue;
        }
        let area = (p[1].0 - p[0].0) * (p[2].1 - p[0].1) - (p[2].0 - p[0].0) * (p[1].1 - p[0].1);
        if area.abs() < 1e-12 {
            continue;
        }
        let (xs, xe) = (
            x0.floor().max(0.0) as u32,
            (x1.ceil() as i64).min(w as i64 - 1).max(-1),
        );
        let (ys, ye) = (
            y0.floor().max(0.0) as u32,
            (y1.ceil() as i64).min(h as i64 - 1).max(-1),
        );
        for y in ys as i64..=ye {
            for x in xs as i64..=xe {
                let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                let e = |a: (f64, f64, f64), b: (f64, f64, f64)| {
                    (b.0 - a.0) * (py - a.1) - (px - a.0) * (b.1 - a.1)
                };
                let (w0, w1, w2) = (
                    e(p[1], p[2]) / area,
                    e(p[2], p[0]) / area,
                    e(p[0], p[1]) / area,
                );
                if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                    continue;
                }
                let z = w0 * p[0].2 + w1 * p[1].2 + w2 * p[2].2;
                let i = (y as u32 * w + x as u32) as usize;
                if z < depth[i] {
                    depth[i] = z;
                    img.put_pixel(x as u32, y as u32, col);
                }
            }
        }
    }
    img
}

/// Draws a 3D polyline (model frame) over a picture made with the same view (2 px wide).
pub fn draw_polyline(
    img: &mut RgbImage,
    view: &MeshView,
    points: &[nalgebra::Point3<f64>],
    color: [u8; 3],
) {
    let (w, h) = img.dimensions();
    for pair in points.windows(2) {
        let (a, b) = (view.project(&pair[0]), view.project(&pair[1]));
        let steps = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).clamp(1, 100_000);
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
            for (dx, dy) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)] {
                let (px, py) = ((x + dx - 0.5).floor(), (y + dy - 0.5).floor());
                if px >= 0.0 && py >= 0.0 && (px as u32) < w && (py as u32) < h {
                    img.put_pixel(px as u32, py as u32, Rgb(color));
                }
            }
        }
    }
}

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
                turbo(0.15 + 0.85 * (v / max).sqrt())
            } else {
                Rgb([225, 225, 225])
            };
            img.put_pixel(px, py, col);
        }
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

/// The colour of [`ColorMap::Turbo`] at `t` in `[0, 1]` (clamped).
pub fn turbo_color(t: f64) -> Rgb<u8> {
    turbo(t)
}

/// Renders points as square splats of side `2 * radius_px + 1` with a depth buffer (nearest
/// wins), coloured by `color(i)` (`None`: not drawn) and, when `normals` are given, shaded by
/// Lambert's law with the light at the viewer; background white.
pub fn render_points(
    points: &[nalgebra::Point3<f64>],
    normals: Option<&[nalgebra::Vector3<f64>]>,
    view: &MeshView,
    radius_px: u32,
    color: impl Fn(usize) -> Option<[u8; 3]>,
) -> RgbImage {
    let (w, h) = view.size;
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let mut depth = vec![f64::INFINITY; (w as usize) * (h as usize)];
    let eye = view.view_from_model.inverse() * nalgebra::Vector3::new(0.0, 0.0, -1.0);
    let r = radius_px as i64;
    for (i, p) in points.iter().enumerate() {
        let (x, y, z) = view.project(p);
        if !(x.is_finite() && y.is_finite() && z.is_finite()) {
            continue;
        }
        let Some(base) = color(i) else { continue };
        let shade = normals
            .and_then(|n| n.get(i))
            .filter(|n| n.iter().all(|c| c.is_finite()))
            .map_or(1.0, |n| 0.35 + 0.65 * n.dot(&eye).abs());
        let col = Rgb(base.map(|c| (c as f64 * shade).round().clamp(0.0, 255.0) as u8));
        let (cx, cy) = (x.floor() as i64, y.floor() as i64);
        for py in (cy - r).max(0)..=(cy + r).min(h as i64 - 1) {
            for px in (cx - r).max(0)..=(cx + r).min(w as i64 - 1) {
                let k = py as usize * w as usize + px as usize;
                if z < depth[k] {
                    depth[k] = z;
                    img.put_pixel(px as u32, py as u32, col);
                }
            }
        }
    }
    img
}

/// Draws `text` with the 8 x 8 pixel `font8x8` glyphs, top-left corner at `(x, y)` (pixels;
/// characters outside ASCII are blank, pixels outside the picture skipped).
pub fn draw_text(img: &mut RgbImage, x: i64, y: i64, text: &str, color: [u8; 3]) {
    let (w, h) = img.dimensions();
    for (k, ch) in text.chars().enumerate() {
        let glyph = font8x8::legacy::BASIC_LEGACY
            .get(ch as usize)
            .copied()
            .unwrap_or([0; 8]);
        for (row, bits) in glyph.iter().enumerate() {
            for bit in 0..8 {
                let (px, py) = (x + 8 * k as i64 + bit, y + row as i64);
                if bits & (1 << bit) != 0 && px >= 0 && py >= 0 && px < w as i64 && py < h as i64 {
                    img.put_pixel(px as u32, py as u32, Rgb(color));
                }
            }
        }
    }
}
