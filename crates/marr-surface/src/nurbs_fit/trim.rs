//! Trimming loops in parameter space from an occupancy grid (marching squares).
//!
//! The valid samples of a range image (or the occupied cells of a rasterised cloud) are
//! cell-centred values 1 on a grid padded with 0. The iso-line 1/2 passes halfway between a
//! valid and an invalid centre; its closed polylines are the boundary of the valid region
//! (the largest loop) and of its holes. Saddle cells keep diagonal valid samples apart.
//! Loops are simplified by Douglas-Peucker and mapped to `(u, v)` by the same affine map as
//! the samples, then clamped to the parameter domain `[0, 1]^2`.
//!
//! Written by hand (about a hundred lines); no maintained crate traces binary contours into
//! closed, nested polygons.

use std::collections::HashMap;

/// Trimming curves of a fitted surface in its parameter space `[0, 1]^2`.
///
/// The trimmed domain is the inside of `outer` minus the inside of every hole. Loops are
/// closed polylines (the first vertex is not repeated), `outer` counter-clockwise in
/// `(u, v)`, holes clockwise.
#[derive(Debug, Clone, PartialEq)]
pub struct Trim {
    /// The outer boundary loop `(u, v)`.
    pub outer: Vec<[f64; 2]>,
    /// Hole loops `(u, v)`.
    pub holes: Vec<Vec<[f64; 2]>>,
}

impl Trim {
    /// Whether `(u, v)` lies in the trimmed domain (inside `outer`, outside every hole).
    pub fn contains(&self, u: f64, v: f64) -> bool {
        point_in_polygon(&self.outer, u, v) && !self.holes.iter().any(|h| point_in_polygon(h, u, v))
    }

    /// Area of the trimmed domain in parameter units (outer minus holes).
    pub fn area(&self) -> f64 {
        signed_area(&self.outer).abs()
            - self.holes.iter().map(|h| signed_area(h).abs()).sum::<f64>()
    }
}

/// Even-odd point-in-polygon test.
pub(crate) fn point_in_polygon(poly: &[[f64; 2]], x: f64, y: f64) -> bool {
    let n = poly.len();
    if n < 3 {
        return false;
    }
    let mut inside = false;
    let mut j = n - 1;
    for i in 0..n {
        let (xi, yi) = (poly[i][0], poly[i][1]);
        let (xj, yj) = (poly[j][0], poly[j][1]);
        if (yi > y) != (yj > y) && x < (xj - xi) * (y - yi) / (yj - yi) + xi {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// Shoelace signed area (positive counter-clockwise).
pub(crate) fn signed_area(poly: &[[f64; 2]]) -> f64 {
    let n = poly.len();
    let mut a = 0.0;
    for i in 0..n {
        let p = poly[i];
        let q = poly[(i + 1) % n];
        a += p[0] * q[1] - q[0] * p[1];
    }
    0.5 * a
}

/// Closed iso-1/2 loops of a `width x height` row-major occupancy grid, in grid coordinates
/// `(x = column, y = row)` of the cell centres.
pub(crate) fn occupancy_loops(occ: &[bool], width: usize, height: usize) -> Vec<Vec<[f64; 2]>> {
    let at = |r: i64, c: i64| -> bool {
        r >= 0
            && c >= 0
            && (r as usize) < height
            && (c as usize) < width
            && occ
                .get(r as usize * width + c as usize)
                .copied()
                .unwrap_or(false)
    };
    // Crossing points are keyed by doubled coordinates (2x, 2y): unique and integral.
    let mut adj: HashMap<(i64, i64), Vec<(i64, i64)>> = HashMap::new();
    let mut link = |a: (i64, i64), b: (i64, i64)| {
        adj.entry(a).or_default().push(b);
        adj.entry(b).or_default().push(a);
    };
    for r in -1..height as i64 {
        for c in -1..width as i64 {
            let tl = at(r, c);
            let tr = at(r, c + 1);
            let br = at(r + 1, c + 1);
            let bl = at(r + 1, c);
            let top = (2 * c + 1, 2 * r);
            let bottom = (2 * c + 1, 2 * r + 2);
            let left = (2 * c, 2 * r + 1);
            let right = (2 * c + 2, 2 * r + 1);
            let mut edges = Vec::with_capacity(4);
            if tl != tr {
                edges.push(top);
            }
            if tr != br {
                edges.push(right);
            }
            if br != bl {
                edges.push(bottom);
            }
            if bl != tl {
                edges.push(left);
            }
            match edges.len() {
                2 => link(edges[0], edges[1]),
                4 => {
                    // Saddle: cut around each valid corner separately.
                    if tl {
                        link(top, left);
                        link(bottom, right);
                    } else {
                        link(top, right);
                        link(bottom, left);
                    }
                }
                _ => {}
            }
        }
    }
    let mut loops = Vec::new();
    let mut keys: Vec<(i64, i64)> = adj.keys().copied().collect();
    keys.sort_unstable();
    let mut used: std::collections::HashSet<(i64, i64)> = std::collections::HashSet::new();
    for start in keys {
        if used.contains(&start) {
            continue;
        }
        let mut lp = Vec::new();
        let mut prev: Option<(i64, i64)> = None;
        let mut cur = start;
        loop {
            used.insert(cur);
            lp.push([cur.0 as f64 * 0.5, cur.1 as f64 * 0.5]);
            let next = adj.get(&cur).and_then(|n| {
                n.iter()
                    .copied()
                    .find(|&q| Some(q) != prev && !used.contains(&q))
            });
            match next {
                Some(q) => {
                    prev = Some(cur);
                    cur = q;
                }
                None => break,
            }
        }
        if lp.len() >= 3 {
            loops.push(lp);
        }
    }
    loops
}

/// Douglas-Peucker simplification of a closed polyline to within `eps`.
pub(crate) fn simplify_closed(poly: &[[f64; 2]], eps: f64) -> Vec<[f64; 2]> {
    let n = poly.len();
    if n <= 4 || eps <= 0.0 {
        return poly.to_vec();
    }
    // Split at the vertex farthest from vertex 0 and simplify both open halves.
    let far = (1..n)
        .max_by(|&a, &b| dist2(poly[0], poly[a]).total_cmp(&dist2(poly[0], poly[b])))
        .unwrap_or(n / 2);
    let mut keep = vec![false; n + 1];
    keep[0] = true;
    keep[far] = true;
    keep[n] = true;
    let closed: Vec<[f64; 2]> = poly
        .iter()
        .copied()
        .chain(std::iter::once(poly[0]))
        .collect();
    dp(&closed, 0, far, eps, &mut keep);
    dp(&closed, far, n, eps, &mut keep);
    (0..n).filter(|&i| keep[i]).map(|i| poly[i]).collect()
}

fn dist2(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

fn dp(p: &[[f64; 2]], i: usize, j: usize, eps: f64, keep: &mut [bool]) {
    if j <= i + 1 {
        return;
    }
    let (a, b) = (p[i], p[j]);
    let d = [b[0] - a[0], b[1] - a[1]];
    let l = (d[0] * d[0] + d[1] * d[1]).sqrt();
    let mut best = (0.0, i);
    for (k, q) in p.iter().enumerate().take(j).skip(i + 1) {
        let e = if l > 0.0 {
            ((q[0] - a[0]) * d[1] - (q[1] - a[1]) * d[0]).abs() / l
        } else {
            dist2(*q, a).sqrt()
        };
        if e > best.0 {
            best = (e, k);
        }
    }
    if best.0 > eps {
        keep[best.1] = true;
        dp(p, i, best.1, eps, keep);
        dp(p, best.1, j, eps, keep);
    }
}

/// The trim of an occupancy grid: loops mapped by `to_uv` (grid `(x, y)` to `(u, v)`,
/// orientation preserving) and clamped to `[0, 1]^2`; the loop of largest area is the outer
/// boundary, loops inside it are holes, others (separate islands) are dropped. `None` when
/// the grid has no loop.
pub(crate) fn trim_from_occupancy(
    occ: &[bool],
    width: usize,
    height: usize,
    simplify_cells: f64,
    to_uv: impl Fn([f64; 2]) -> [f64; 2],
) -> Option<Trim> {
    let loops: Vec<Vec<[f64; 2]>> = occupancy_loops(occ, width, height)
        .into_iter()
        .map(|l| {
            simplify_closed(&l, simplify_cells)
                .into_iter()
                .map(|p| {
                    let q = to_uv(p);
                    [q[0].clamp(0.0, 1.0), q[1].clamp(0.0, 1.0)]
                })
                .collect::<Vec<_>>()
        })
        .filter(|l| l.len() >= 3 && signed_area(l).abs() > 0.0)
        .collect();
    let outer_idx = (0..loops.len()).max_by(|&a, &b| {
        signed_area(&loops[a])
            .abs()
            .total_cmp(&signed_area(&loops[b]).abs())
    })?;
    let mut outer = loops[outer_idx].clone();
    if signed_area(&outer) < 0.0 {
        outer.reverse();
    }
    let holes = loops
        .iter()
        .enumerate()
        .filter(|&(i, l)| i != outer_idx && point_in_polygon(&outer, l[0][0], l[0][1]))
        .map(|(_, l)| {
            let mut h = l.clone();
            if signed_area(&h) > 0.0 {
                h.reverse();
            }
            h
        })
        .collect();
    Some(Trim { outer, holes })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn square_with_hole() {
        let (w, h) = (10, 8);
        let mut occ = vec![false; w * h];
        for r in 1..7 {
            for c in 1..9 {
                occ[r * w + c] = !(r == 4 && c == 5);
            }
        }
        let t =
            trim_from_occupancy(&occ, w, h, 0.0, |p| [p[0] / 10.0, p[1] / 8.0]).expect("a loop");
        assert_eq!(t.holes.len(), 1, "one hole");
        // Outer loop spans pixel centres 1..8 x 1..6 widened by half a pixel.
        let area = t.area() * 80.0;
        // 8 x 6 rectangle with its four corners cut (0.125 each) minus the diamond around
        // the hole pixel (0.5).
        assert!((area - (48.0 - 0.5 - 0.5)).abs() < 1e-9, "area {area}");
        assert!(t.contains(0.35, 0.35));
        assert!(!t.contains(0.5, 0.5), "hole centre");
        assert!(!t.contains(0.02, 0.02), "outside");
        assert!(signed_area(&t.outer) > 0.0 && signed_area(&t.holes[0]) < 0.0);
    }
}
