//! Object hypotheses in a cluttered view (`marr recognize` on a table scene): support planes
//! are removed and the connected components above them become one query each.
//!
//! 1. **Support plane**: a seeded RANSAC plane over the valid pixels (inlier distance
//!    [`SplitParams::plane_tolerance_m`]); it is a support only when it holds at least
//!    [`SplitParams::min_support_fraction`] of the pixels and at least half of the other
//!    pixels lie on the sensor's side of it (a face of the object itself has the rest of the
//!    object behind it) and it reaches the image border (a table or floor does; the face of
//!    an object seen against an empty background does not) or, seen whole, it surrounds the
//!    rest (its pixel box holds 90 % of it) and is at least twice as large. Up to [`SplitParams::max_planes`] planes are removed in turn (a table and a
//!    wall), each refitted by least squares on its inliers.
//! 2. **Components**: 4-connected components of the remaining pixels, neighbours joined when
//!    their depths differ by less than [`SplitParams::depth_step_rel`] of the depth; points
//!    on the sensor's side of a support plane only; components of fewer than
//!    [`SplitParams::min_pixels`] pixels are dropped.
//!
//! A view with no support plane is a single-object view (its components may be pieces of
//! one object separated by self-occlusion).

use marr_geom::{Point3, RangeImage, Vector3};
use serde::Serialize;

/// Parameters of [`split_scene`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SplitParams {
    /// RANSAC inlier distance (metres; default 4 mm: a Kinect's noise at 1.5 m).
    pub plane_tolerance_m: f64,
    /// A plane is a support when it holds this fraction of the valid pixels (default 0.2).
    pub min_support_fraction: f64,
    /// Planes removed at most (default 2).
    pub max_planes: usize,
    /// RANSAC iterations (default 300).
    pub iterations: usize,
    /// Depth continuity of components (fraction of the depth; default 0.02).
    pub depth_step_rel: f64,
    /// Smallest component (pixels; default 300).
    pub min_pixels: usize,
    /// Seed of the RANSAC draws.
    pub seed: u64,
}

impl Default for SplitParams {
    fn default() -> Self {
        Self {
            plane_tolerance_m: 4e-3,
            min_support_fraction: 0.2,
            max_planes: 2,
            iterations: 300,
            depth_step_rel: 0.02,
            min_pixels: 300,
            seed: 1,
        }
    }
}

/// A removed support plane: `normal . p = offset`, normal toward the sensor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SupportPlane {
    /// Unit normal (sensor frame, toward the sensor).
    pub normal: [f64; 3],
    /// Offset (metres).
    pub offset_m: f64,
    /// Pixels on it.
    pub pixels: usize,
}

/// The hypotheses of a view.
#[derive(Debug, Clone)]
pub struct SceneSplit {
    /// Removed planes.
    pub planes: Vec<SupportPlane>,
    /// One image per component (the input with every other pixel invalid), largest first.
    pub objects: Vec<RangeImage>,
    /// Pixel indices of each component.
    pub pixels: Vec<Vec<usize>>,
}

fn plane_from(a: &Point3<f64>, b: &Point3<f64>, c: &Point3<f64>) -> Option<(Vector3<f64>, f64)> {
    let n = (b - a).cross(&(c - a)).try_normalize(1e-12)?;
    Some((n, n.dot(&a.coords)))
}

fn refit(points: &[Point3<f64>]) -> Option<(Vector3<f64>, f64)> {
    if points.len() < 3 {
        return None;
    }
    let c = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / points.len() as f64;
    let mut cov = marr_geom::Matrix3::zeros();
    for p in points {
        let d = p.coords - c;
        cov += d * d.transpose();
    }
    let e = cov.symmetric_eigen();
    let k = e.eigenvalues.imin();
    let n: Vector3<f64> = e.eigenvectors.column(k).into_owned();
    Some((n, n.dot(&c)))
}

/// Splits a view into object hypotheses (module docs).
pub fn split_scene(img: &RangeImage, params: &SplitParams) -> SceneSplit {
    let n = img.len();
    let mut free: Vec<bool> = img.valid.clone();
    let valid: Vec<usize> = (0..n).filter(|&i| img.valid[i]).collect();
    let mut planes = Vec::new();
    let mut above = vec![true; n];
    let mut state = params.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next = |m: usize| {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state % m.max(1) as u64) as usize
    };
    for _ in 0..params.max_planes {
        let pool: Vec<usize> = valid.iter().copied().filter(|&i| free[i]).collect();
        if pool.len() < 3 {
            break;
        }
        let tol = params.plane_tolerance_m;
        let mut best: Option<(usize, Vector3<f64>, f64)> = None;
        let stride = (pool.len() / 4000).max(1);
        for _ in 0..params.iterations {
            let (a, b, c) = (
                pool[next(pool.len())],
                pool[next(pool.len())],
                pool[next(pool.len())],
            );
            let Some((nv, d)) = plane_from(&img.points[a], &img.points[b], &img.points[c]) else {
                continue;
            };
            let count = pool
                .iter()
                .step_by(stride)
                .filter(|&&i| (nv.dot(&img.points[i].coords) - d).abs() <= tol)
                .count();
            if best.is_none_or(|(bc, _, _)| count > bc) {
                best = Some((count, nv, d));
            }
        }
        let Some((_, nv, d)) = best else { break };
        let inl: Vec<Point3<f64>> = pool
            .iter()
            .filter(|&&i| (nv.dot(&img.points[i].coords) - d).abs() <= tol)
            .map(|&i| img.points[i])
            .collect();
        let Some((mut nv, mut d)) = refit(&inl) else {
            break;
        };
        // Normal toward the sensor (the origin for a pinhole, -z for orthographic).
        let toward = match img.sensor {
            marr_geom::SensorModel::Orthographic { .. } => -Vector3::z(),
            _ => -inl[0].coords,
        };
        if nv.dot(&toward) < 0.0 {
            nv = -nv;
            d = -d;
        }
        let on: Vec<usize> = pool
            .iter()
            .copied()
            .filter(|&i| (nv.dot(&img.points[i].coords) - d).abs() <= tol)
            .collect();
        if (on.len() as f64) < params.min_support_fraction * valid.len() as f64 {
            break;
        }
        // A support carries things: most of the rest of the view lies on the sensor's side
        // of it. A face of the object itself has the rest of the object behind it.
        let rest: Vec<usize> = pool
            .iter()
            .copied()
            .filter(|&i| (nv.dot(&img.points[i].coords) - d).abs() > tol)
            .collect();
        let in_front = rest
            .iter()
            .filter(|&&i| nv.dot(&img.points[i].coords) - d > tol)
            .count();
        // And it extends beyond what it carries: it reaches the image border (a table or a
        // floor does; a face of an object on an empty background does not).
        let (w, h) = (img.width, img.height);
        let on_border = on
            .iter()
            .filter(|&&i| {
                let (r, c) = (i / w, i % w);
                r < 2 || c < 2 || r + 2 >= h || c + 2 >= w
            })
            .count();
        let border_px = 4 * (w + h);
        // Or, seen whole within the frame, it surrounds what it carries: its pixel box holds
        // 90 % of the rest, and it is at least twice as large.
        let (mut r0, mut r1, mut c0, mut c1) = (usize::MAX, 0, usize::MAX, 0);
        for &i in &on {
            let (r, c) = (i / w, i % w);
            (r0, r1, c0, c1) = (r0.min(r), r1.max(r), c0.min(c), c1.max(c));
        }
        let inside = rest
            .iter()
            .filter(|&&i| {
                let (r, c) = (i / w, i % w);
                (r0..=r1).contains(&r) && (c0..=c1).contains(&c)
            })
            .count();
        let surrounds = on.len() >= 2 * rest.len() && inside as f64 >= 0.9 * rest.len() as f64;
        if rest.is_empty()
            || (in_front as f64) < 0.5 * rest.len() as f64
            || ((on_border as f64) < 0.02 * border_px as f64 && !surrounds)
        {
            break;
        }
        for &i in &on {
            free[i] = false;
        }
        for &i in &valid {
            if nv.dot(&img.points[i].coords) - d < tol {
                above[i] = false; // below or on the support
            }
        }
        planes.push(SupportPlane {
            normal: nv.into(),
            offset_m: d,
            pixels: on.len(),
        });
    }
    // Components of the free pixels above every support.
    let (w, h) = (img.width, img.height);
    let keep: Vec<bool> = (0..n).map(|i| free[i] && above[i]).collect();
    let mut comp = vec![usize::MAX; n];
    let mut comps: Vec<Vec<usize>> = Vec::new();
    for s in 0..n {
        if !keep[s] || comp[s] != usize::MAX {
            continue;
        }
        let id = comps.len();
        let mut stack = vec![s];
        comp[s] = id;
        let mut members = Vec::new();
        while let Some(i) = stack.pop() {
            members.push(i);
            let (r, c) = (i / w, i % w);
            let zi = img.points[i].z.abs();
            let mut push = |j: usize| {
                if keep[j]
                    && comp[j] == usize::MAX
                    && (img.points[j].z - img.points[i].z).abs() <= params.depth_step_rel * zi
                {
                    comp[j] = id;
                    stack.push(j);
                }
            };
            if c > 0 {
                push(i - 1);
            }
            if c + 1 < w {
                push(i + 1);
            }
            if r > 0 {
                push(i - w);
            }
            if r + 1 < h {
                push(i + w);
            }
        }
        comps.push(members);
    }
    comps.retain(|m| m.len() >= params.min_pixels);
    comps.sort_by_key(|m| std::cmp::Reverse(m.len()));
    let objects = comps
        .iter()
        .map(|m| {
            let mut o = RangeImage::new(w, h, img.sensor.clone());
            o.world_from_sensor = img.world_from_sensor;
            for &i in m {
                o.points[i] = img.points[i];
                o.valid[i] = true;
            }
            o
        })
        .collect();
    SceneSplit {
        planes,
        objects,
        pixels: comps,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use marr_geom::SensorModel;

    #[test]
    fn table_with_two_boxes() {
        let (w, h) = (120, 100);
        let mut img = RangeImage::new(
            w,
            h,
            SensorModel::Orthographic {
                x0: 0.0,
                y0: 0.0,
                dx: 0.002,
                dy: 0.002,
            },
        );
        for r in 0..h {
            for c in 0..w {
                let mut z = 1.0;
                if (20..40).contains(&r) && (20..45).contains(&c) {
                    z = 0.95;
                }
                if (60..85).contains(&r) && (70..100).contains(&c) {
                    z = 0.9;
                }
                img.points[r * w + c] = Point3::new(c as f64 * 0.002, r as f64 * 0.002, z);
                img.valid[r * w + c] = true;
            }
        }
        let s = split_scene(&img, &SplitParams::default());
        assert_eq!(s.planes.len(), 1, "{:?}", s.planes);
        assert_eq!(s.objects.len(), 2);
        assert_eq!(s.pixels[0].len(), 25 * 30);
        assert_eq!(s.pixels[1].len(), 20 * 25);
    }
}
