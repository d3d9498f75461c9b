//! A small software rasteriser: an orthographic [`MeshView`], triangles with a depth buffer
//! and flat Lambert shading ([`render_mesh`]), depth-buffered point splats
//! ([`render_points`]) and 3D polylines drawn over either ([`draw_polyline`]).
//!
//! Frames: model coordinates in metres; the view frame has x right, y down (as image rows)
//! and z away from the viewer; pixels are counted from the top-left corner.

use image::{Rgb, RgbImage};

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

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    /// Two triangles at different depths over the same pixels: the nearer one wins, and the
    /// shading of a face seen head-on keeps its colour.
    #[test]
    fn the_depth_buffer_keeps_the_nearest_face() {
        let mut mesh = marr_geom::TriangleMesh::default();
        for z in [0.0, -1.0] {
            let base = mesh.vertices.len() as u32;
            mesh.vertices.extend([
                Point3::new(-1.0, -1.0, z),
                Point3::new(1.0, -1.0, z),
                Point3::new(0.0, 1.0, z),
            ]);
            mesh.faces.push([base, base + 1, base + 2]);
        }
        let view = MeshView {
            view_from_model: nalgebra::Rotation3::identity(),
            center: Point3::origin(),
            scale: 10.0,
            size: (40, 40),
        };
        let img = render_mesh(
            &mesh,
            &view,
            |f| if f == 0 { [200, 0, 0] } else { [0, 0, 200] },
        );
        // View z points away from the viewer: face 1 (z = -1) is nearer.
        assert_eq!(img.get_pixel(20, 20).0, [0, 0, 200]);
        assert_eq!(img.get_pixel(0, 0).0, [255, 255, 255], "background white");
        let pts = render_points(&[Point3::origin()], None, &view, 1, |_| Some([9, 9, 9]));
        assert_eq!(pts.get_pixel(20, 20).0, [9, 9, 9]);
        assert_eq!(pts.get_pixel(23, 20).0, [255, 255, 255], "a 3 x 3 splat");
    }
}
