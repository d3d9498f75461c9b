//! STEP faces bounded by the region's own pixel boundary, for surfaces whose B-rep loops
//! cannot be written.
//!
//! A B-rep loop is assembled from shared curves: intersection lines between neighbouring
//! surfaces, vertices where three surfaces meet, occluding contours simplified to `2 tau`.
//! On deep Kinect scenes `tau` is over 100 mm, the planes are rough, and these pieces no
//! longer fit together: the loop folds over itself and the face was left out (14 of
//! office1's 29 planes). Here such a plane gets a loop traced on the pixel lattice around
//! its largest component (4-connected), holes of at least `min_inner_loop_px` pixels as
//! inner loops, each lattice corner carried to the plane along its ray. The ray-plane map
//! is a projective map of the image onto the plane, so a simple lattice polygon stays
//! simple on the plane; the staircase is simplified in the image (Douglas-Peucker, half a
//! pixel) and kept unsimplified if that made any two edges cross.
//!
//! The face's edges are its own (closed polylines), not shared with its neighbours: the
//! shell is open there, as it is everywhere along occluding contours. Written by hand: the
//! crack-following tracer and the polygon checks are a few dozen lines each.

use crate::specialize::Specialised;
use marr_geom::shell::{EdgeCurve, FaceBound, OrientedEdge, Shell, ShellEdge, ShellFace};
use marr_geom::RangeImage;
use nalgebra::{Point3, Vector3};

/// A corner of the pixel lattice: `(row, col)` in `0..=h`, `0..=w`; it sits at image
/// coordinates `(u, v) = (col - 0.5, row - 0.5)`.
type Corner = (usize, usize);

/// The 4-connected component of `mask` (row-major `w x h`) with the most pixels
/// (`crate::hoover::connected_regions` without gap bridging).
fn largest_component(mask: &[bool], w: usize, h: usize) -> Vec<bool> {
    let labels: Vec<u32> = mask.iter().map(|&m| u32::from(m)).collect();
    let Ok(comp) = crate::hoover::connected_regions(&labels, w, h, 0) else {
        return vec![false; mask.len()];
    };
    let mut size = vec![0usize; comp.iter().copied().max().unwrap_or(0) as usize + 1];
    for &c in &comp {
        size[c as usize] += 1;
    }
    size[0] = 0;
    let best = (1..size.len()).max_by_key(|&k| size[k]).unwrap_or(0) as u32;
    comp.iter().map(|&c| c != 0 && c == best).collect()
}

/// Closed crack loops around `mask` (inside on the right of the direction of travel in
/// image coordinates, `v` down), each as its lattice corners where the direction changes.
/// At a corner where two inside pixels touch diagonally the loop turns to stay on its
/// pixel, so diagonal pixels are not joined (4-connectivity) and loops never cross.
fn crack_loops(mask: &[bool], w: usize, h: usize) -> Vec<Vec<Corner>> {
    let inside = |r: isize, c: isize| {
        r >= 0
            && c >= 0
            && (r as usize) < h
            && (c as usize) < w
            && mask[r as usize * w + c as usize]
    };
    let cw = w + 1;
    // Outgoing cracks per corner, by direction: 0 = +col, 1 = +row, 2 = -col, 3 = -row.
    let mut out = vec![0u8; (h + 1) * cw];
    for r in 0..h {
        for c in 0..w {
            if !mask[r * w + c] {
                continue;
            }
            let (ri, ci) = (r as isize, c as isize);
            if !inside(ri - 1, ci) {
                out[r * cw + c] |= 1; // top: (r, c) -> (r, c + 1)
            }
            if !inside(ri, ci + 1) {
                out[r * cw + c + 1] |= 2; // right: (r, c + 1) -> (r + 1, c + 1)
            }
            if !inside(ri + 1, ci) {
                out[(r + 1) * cw + c + 1] |= 4; // bottom: (r + 1, c + 1) -> (r + 1, c)
            }
            if !inside(ri, ci - 1) {
                out[(r + 1) * cw + c] |= 8; // left: (r + 1, c) -> (r, c)
            }
        }
    }
    let step = |(r, c): Corner, d: u8| -> Corner {
        match d {
            0 => (r, c + 1),
            1 => (r + 1, c),
            2 => (r, c - 1),
            _ => (r - 1, c),
        }
    };
    // Each incoming crack continues on the first of right turn (stays on its pixel),
    // straight, left that exists: a permutation of the cracks, whose cycles are the loops.
    let orig = out.clone();
    let next_dir = |at: Corner, d: u8| -> Option<u8> {
        [(d + 1) % 4, d, (d + 3) % 4]
            .into_iter()
            .find(|&n| orig[at.0 * cw + at.1] & (1 << n) != 0)
    };
    let mut loops = Vec::new();
    for k in 0..out.len() {
        while out[k] != 0 {
            let start: Corner = (k / cw, k % cw);
            let d0 = out[k].trailing_zeros() as u8;
            out[k] &= !(1 << d0);
            let mut corners = vec![start];
            let (mut at, mut d) = (step(start, d0), d0);
            let mut closed = false;
            for _ in 0..4 * out.len() {
                let Some(n) = next_dir(at, d) else { break };
                if at == start && n == d0 {
                    closed = true;
                    break;
                }
                out[at.0 * cw + at.1] &= !(1 << n);
                if n != d {
                    corners.push(at);
                }
                d = n;
                at = step(at, d);
            }
            if closed && corners.len() >= 4 {
                // The start corner is a turn only if the closing crack changes direction.
                if d == d0 {
                    corners.remove(0);
                }
                loops.push(corners);
            }
        }
    }
    loops
}

/// Signed shoelace area of a lattice loop (pixels; the sign is the orientation).
fn lattice_area(lp: &[Corner]) -> f64 {
    let n = lp.len();
    0.5 * (0..n)
        .map(|k| {
            let (a, b) = (lp[k], lp[(k + 1) % n]);
            a.1 as f64 * b.0 as f64 - b.1 as f64 * a.0 as f64
        })
        .sum::<f64>()
}

/// Douglas-Peucker on a closed polygon (split at its two farthest-apart points).
fn simplify_closed(p: &[(f64, f64)], tol: f64) -> Vec<(f64, f64)> {
    let n = p.len();
    if n < 8 {
        return p.to_vec();
    }
    let far = (1..n)
        .max_by(|&a, &b| {
            let da = (p[a].0 - p[0].0).hypot(p[a].1 - p[0].1);
            let db = (p[b].0 - p[0].0).hypot(p[b].1 - p[0].1);
            da.total_cmp(&db)
        })
        .unwrap_or(n / 2);
    let mut keep = vec![false; n];
    keep[0] = true;
    keep[far] = true;
    let mut stack = vec![(0usize, far), (far, n)];
    while let Some((a, b)) = stack.pop() {
        let (pa, pb) = (p[a], p[b % n]);
        let (dx, dy) = (pb.0 - pa.0, pb.1 - pa.1);
        let len = dx.hypot(dy);
        let mut best = (0.0f64, a);
        for (k, q) in p.iter().enumerate().take(b).skip(a + 1) {
            let d = if len > 0.0 {
                ((q.0 - pa.0) * dy - (q.1 - pa.1) * dx).abs() / len
            } else {
                (q.0 - pa.0).hypot(q.1 - pa.1)
            };
            if d > best.0 {
                best = (d, k);
            }
        }
        if best.0 > tol {
            keep[best.1] = true;
            stack.push((a, best.1));
            stack.push((best.1, b));
        }
    }
    p.iter()
        .zip(&keep)
        .filter(|(_, &k)| k)
        .map(|(q, _)| *q)
        .collect()
}

/// An edge of a closed polygon: its ends, the polygon's index, the edge's index in it and
/// the polygon's edge count.
type Segment2 = ((f64, f64), (f64, f64), usize, usize, usize);

/// Whether any two non-adjacent edges of the closed polygons cross or touch.
fn any_crossing(loops: &[Vec<(f64, f64)>]) -> bool {
    let orient = |a: (f64, f64), b: (f64, f64), c: (f64, f64)| {
        (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0)
    };
    let segs: Vec<Segment2> = loops
        .iter()
        .enumerate()
        .flat_map(|(li, l)| {
            let n = l.len();
            (0..n).map(move |k| (l[k], l[(k + 1) % n], li, k, n))
        })
        .collect();
    for (x, &(p1, p2, la, ka, na)) in segs.iter().enumerate() {
        for &(q1, q2, lb, kb, _) in &segs[x + 1..] {
            if la == lb && (kb == ka + 1 || (ka == 0 && kb + 1 == na)) {
                continue;
            }
            let d = [
                orient(p1, p2, q1),
                orient(p1, p2, q2),
                orient(q1, q2, p1),
                orient(q1, q2, p2),
            ];
            if d[0] * d[1] <= 0.0 && d[2] * d[3] <= 0.0 {
                // Collinear pieces cross only where their extents overlap.
                if d.iter().all(|v| *v == 0.0) {
                    let overlap = |a: f64, b: f64, c: f64, e: f64| {
                        a.max(b) >= c.min(e) && c.max(e) >= a.min(b)
                    };
                    if !(overlap(p1.0, p2.0, q1.0, q2.0) && overlap(p1.1, p2.1, q1.1, q2.1)) {
                        continue;
                    }
                }
                return true;
            }
        }
    }
    false
}

/// The loop's corners in image coordinates `(u, v)`, each moved `eps` pixels into the
/// region along both of its edges' inward normals, so a loop that passes a corner twice
/// (two pixels touching diagonally) or touches another loop there becomes strictly simple.
fn offset_inward(lp: &[Corner], eps: f64) -> Vec<(f64, f64)> {
    let n = lp.len();
    // Inward normal (d_row, d_col) of the edge a -> b: the right-hand side in the image.
    let normal = |a: Corner, b: Corner| -> (f64, f64) {
        let dr = (b.0 as f64 - a.0 as f64).signum();
        let dc = (b.1 as f64 - a.1 as f64).signum();
        // Direction (dr, dc); its right on screen (col right, row down) is (dc, -dr).
        (dc, -dr)
    };
    (0..n)
        .map(|k| {
            let (prev, cur, next) = (lp[(k + n - 1) % n], lp[k], lp[(k + 1) % n]);
            let a = normal(prev, cur);
            let b = normal(cur, next);
            let (r, c) = (
                cur.0 as f64 + eps * (a.0 + b.0),
                cur.1 as f64 + eps * (a.1 + b.1),
            );
            (c - 0.5, r - 0.5)
        })
        .collect()
}

/// Where the ray through image point `(u, v)` meets the plane `n . x = d` (sensor frame);
/// `None` behind the sensor, parallel to the plane or for a sensor without rays.
fn ray_on_plane(
    image: &RangeImage,
    u: f64,
    v: f64,
    n: &Vector3<f64>,
    d: f64,
) -> Option<Point3<f64>> {
    let a = image.sensor.unproject(u, v, 1.0)?;
    let b = image.sensor.unproject(u, v, 2.0)?;
    let dir = b - a;
    let den = n.dot(&dir);
    if den.is_nan() || den.abs() <= 1e-12 {
        return None;
    }
    let t = (d - n.dot(&a.coords)) / den;
    let p = a + dir * t;
    // In front of the sensor: past the z = 1 point's foot, i.e. t > -1 along (z=1 -> z=2).
    (t > -1.0 + 1e-9 && p.coords.iter().all(|x| x.is_finite())).then_some(p)
}

/// Where the ray through image point `(u, v)` meets the curved `surface` nearest `guess`
/// ([`Specialised::ray_hit`]); `None` without a ray, when Newton does not converge onto
/// the surface, or lands farther than `reach` (metres) from `guess`.
fn ray_on_surface(
    image: &RangeImage,
    u: f64,
    v: f64,
    surface: &Specialised,
    guess: &Point3<f64>,
    reach: f64,
) -> Option<Point3<f64>> {
    let a = image.sensor.unproject(u, v, 1.0)?;
    let b = image.sensor.unproject(u, v, 2.0)?;
    let d = (b - a).try_normalize(1e-300)?;
    let x = surface.ray_hit(&a, &d, guess)?;
    ((x - guess).norm() < reach).then_some(x)
}

/// Whether every point of a curved face's boundary sees the sensor from the same side of
/// the surface and not at grazing incidence (`|cos| > 0.02`): a range view shows one side
/// of a surface. A near-flat region specialised as a cylinder of half a metre radius (PCL's
/// stereo table scene) had its boundary carried round 177 degrees of the cylinder, which
/// OpenCASCADE rejected.
fn front_facing(image: &RangeImage, surface: &Specialised, pts: &[Point3<f64>]) -> bool {
    let ortho = matches!(image.sensor, marr_geom::SensorModel::Orthographic { .. });
    let mut sign = 0.0f64;
    for x in pts {
        let Some(n) = surface.normal_at(x).and_then(|n| n.try_normalize(1e-12)) else {
            return false;
        };
        let to_eye = if ortho {
            -Vector3::z()
        } else {
            match (-x.coords).try_normalize(1e-12) {
                Some(v) => v,
                None => return false,
            }
        };
        let c = n.dot(&to_eye);
        if c.abs() <= 0.02 || (sign != 0.0 && c.signum() != sign) {
            return false;
        }
        sign = c.signum();
    }
    true
}

/// The point of a valid pixel labelled `label` nearest image point `(u, v)` (within 3
/// pixels).
fn nearest_region_point(
    image: &RangeImage,
    labels: &[u32],
    label: u32,
    u: f64,
    v: f64,
) -> Option<Point3<f64>> {
    let (w, h) = (image.width as isize, image.height as isize);
    let (r0, c0) = (v.round() as isize, u.round() as isize);
    let mut best: Option<(f64, Point3<f64>)> = None;
    for r in (r0 - 3).max(0)..=(r0 + 3).min(h - 1) {
        for c in (c0 - 3).max(0)..=(c0 + 3).min(w - 1) {
            let i = (r * w + c) as usize;
            if labels[i] != label || !image.valid[i] {
                continue;
            }
            let d2 = (r as f64 - v).powi(2) + (c as f64 - u).powi(2);
            if best.is_none_or(|b| d2 < b.0) {
                best = Some((d2, image.points[i]));
            }
        }
    }
    best.map(|b| b.1)
}

/// A STEP face on `surface` bounded by the pixel boundary of `label`'s largest component
/// (module docs); its vertices and edges are appended to `shell`. Planes take the
/// simplified lattice loops carried along the rays exactly; curved surfaces every lattice
/// corner of the boundary (Newton along its ray from the nearest pixel of the region), the
/// polyline then resampled every `max_edge_step_m` on the surface. `None` when the
/// component is too small, the surface is not elementary, a boundary point has no ray
/// onto the surface, or the loops cross.
pub(super) fn region_face(
    image: &RangeImage,
    labels: &[u32],
    label: u32,
    surface: &Specialised,
    min_inner_loop_px: f64,
    max_edge_step_m: f64,
    shell: &mut Shell,
) -> Option<ShellFace> {
    let (w, h) = (image.width, image.height);
    if labels.len() != w * h || image.points.len() != w * h {
        return None;
    }
    let mask: Vec<bool> = labels.iter().map(|&l| l == label).collect();
    let comp = largest_component(&mask, w, h);
    let mut loops = crack_loops(&comp, w, h);
    if loops.is_empty() {
        return None;
    }
    loops.sort_by(|a, b| lattice_area(b).abs().total_cmp(&lattice_area(a).abs()));
    let outer_area = lattice_area(&loops[0]);
    if outer_area.abs() < 4.0 {
        return None;
    }
    let kept: Vec<&Vec<Corner>> = std::iter::once(&loops[0])
        .chain(loops[1..].iter().filter(|l| {
            let a = lattice_area(l);
            a.signum() != outer_area.signum() && a.abs() >= min_inner_loop_px
        }))
        .collect();
    let raw: Vec<Vec<(f64, f64)>> = kept.iter().map(|l| offset_inward(l, 0.05)).collect();
    let plane = match surface {
        Specialised::Plane { normal, d } => Some((normal.into_inner(), *d)),
        _ => None,
    };
    let loops2d = if plane.is_some() {
        let simplified: Vec<Vec<(f64, f64)>> =
            raw.iter().map(|l| simplify_closed(l, 0.5)).collect();
        if simplified.iter().all(|l| l.len() >= 3) && !any_crossing(&simplified) {
            simplified
        } else if !any_crossing(&raw) {
            raw
        } else {
            return None;
        }
    } else {
        if any_crossing(&raw) {
            return None;
        }
        // Every lattice corner along the straight runs, so the boundary follows the surface.
        raw.iter()
            .map(|l| {
                let n = l.len();
                let mut out = Vec::new();
                for k in 0..n {
                    let (a, b) = (l[k], l[(k + 1) % n]);
                    let steps = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).round() as usize).max(1);
                    for j in 0..steps {
                        let t = j as f64 / steps as f64;
                        out.push((a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t));
                    }
                }
                out
            })
            .collect()
    };
    // How far a boundary point may land from the pixel it starts at: ten pixel footprints
    // at that pixel's depth, plus three times that pixel's own distance from the surface.
    let reach = |u: f64, v: f64, g: &Point3<f64>| -> Option<f64> {
        let a = image.sensor.unproject(u, v, g.z)?;
        let b = image.sensor.unproject(u + 1.0, v, g.z)?;
        Some(10.0 * (b - a).norm() + 3.0 * surface.distance(g) + 1e-3)
    };
    let mut loops3d = Vec::with_capacity(loops2d.len());
    for l in &loops2d {
        let mut pts = Vec::with_capacity(l.len());
        for &(u, v) in l {
            let p = match plane {
                Some((n, d)) => ray_on_plane(image, u, v, &n, d)?,
                None => {
                    let g = nearest_region_point(image, labels, label, u, v)?;
                    ray_on_surface(image, u, v, surface, &g, reach(u, v, &g)?)?
                }
            };
            pts.push(p);
        }
        if plane.is_none() && !front_facing(image, surface, &pts) {
            return None;
        }
        if plane.is_none() {
            let mut closed = pts.clone();
            closed.push(pts[0]);
            let mut dense = super::densify_on(&closed, &[surface], max_edge_step_m);
            dense.pop();
            pts = dense;
        }
        if pts.len() < 3 {
            return None;
        }
        loops3d.push(pts);
    }
    // Mean surface normal along the outer loop: orientation and the seam's placement.
    let m = match plane {
        Some((n, _)) => n,
        None => {
            let s = loops3d[0]
                .iter()
                .filter_map(|p| surface.normal_at(p))
                .fold(Vector3::zeros(), |a, n| a + n);
            s.try_normalize(1e-12)?
        }
    };
    let face_surface = super::face_surface(surface, &loops3d[0][0], &m)?;
    let mut bounds = Vec::with_capacity(loops3d.len());
    let mut outer_sign = 0.0;
    for (k, pts) in loops3d.iter().enumerate() {
        let v0 = shell.vertices.len();
        shell.vertices.push(pts[0]);
        let mut poly = pts.clone();
        poly.push(pts[0]);
        shell.edges.push(ShellEdge {
            start: v0,
            end: v0,
            curve: EdgeCurve::Polyline(poly),
        });
        let mut edges = vec![OrientedEdge {
            edge: shell.edges.len() - 1,
            forward: true,
        }];
        let a = super::signed_area(pts, &m);
        if k == 0 {
            outer_sign = a;
        } else if (a >= 0.0) == (outer_sign >= 0.0) {
            super::reverse_loop(&mut edges);
        }
        bounds.push(FaceBound {
            outer: k == 0,
            edges,
        });
    }
    Some(ShellFace {
        surface: face_surface,
        bounds,
        same_sense: outer_sign >= 0.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crack_loops_of_a_ring_and_a_diagonal_pair() {
        // A 6 x 6 ring of width 2 around a 2 x 2 hole: one outer and one inner loop.
        let (w, h) = (8, 8);
        let mut m = vec![false; w * h];
        for r in 1..7 {
            for c in 1..7 {
                m[r * w + c] = !(3..5).contains(&r) || !(3..5).contains(&c);
            }
        }
        let loops = crack_loops(&m, w, h);
        assert_eq!(loops.len(), 2, "{loops:?}");
        let mut areas: Vec<f64> = loops.iter().map(|l| lattice_area(l)).collect();
        areas.sort_by(f64::total_cmp);
        assert_eq!(
            areas.iter().map(|a| a.abs()).sum::<f64>(),
            40.0,
            "36 + 4: {areas:?}"
        );
        assert!(
            areas[0] * areas[1] < 0.0,
            "opposite orientations: {areas:?}"
        );
        assert!(loops.iter().all(|l| l.len() == 4), "rectangles: {loops:?}");
        // Two pixels touching at a corner: two separate loops (4-connectivity), and after
        // the inward offset no crossing or touching.
        let (w, h) = (3, 3);
        let mut m = vec![false; 9];
        m[0] = true;
        m[4] = true;
        let loops = crack_loops(&m, w, h);
        assert_eq!(loops.len(), 2, "{loops:?}");
        let off: Vec<Vec<(f64, f64)>> = loops.iter().map(|l| offset_inward(l, 0.05)).collect();
        assert!(!any_crossing(&off), "{off:?}");
        // A staircase of pixels keeps one loop that never crosses itself.
        let (w, h) = (6, 6);
        let mut m = vec![false; 36];
        for r in 0..6 {
            for c in 0..=r {
                m[r * w + c] = true;
            }
        }
        m[3 * w + 1] = false; // a one-pixel hole touching nothing
        let loops = crack_loops(&m, w, h);
        assert_eq!(loops.len(), 2);
        let off: Vec<Vec<(f64, f64)>> = loops.iter().map(|l| offset_inward(l, 0.05)).collect();
        assert!(!any_crossing(&off));
        let s: Vec<Vec<(f64, f64)>> = off.iter().map(|l| simplify_closed(l, 0.5)).collect();
        assert!(s[0].len() < off[0].len() || off[0].len() < 8, "{s:?}");
    }

    #[test]
    fn crossing_polygons_are_detected() {
        let bow = vec![(0.0, 0.0), (1.0, 1.0), (1.0, 0.0), (0.0, 1.0)];
        assert!(any_crossing(&[bow]));
        let square = vec![(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)];
        assert!(!any_crossing(std::slice::from_ref(&square)));
        let inner = vec![(0.2, 0.2), (0.2, 0.8), (0.8, 0.8), (0.8, 0.2)];
        assert!(!any_crossing(&[square.clone(), inner]));
        let through = vec![(0.5, 0.5), (0.5, 1.5), (1.5, 1.5), (1.5, 0.5)];
        assert!(any_crossing(&[square, through]));
    }
}
