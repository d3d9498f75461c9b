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

/// Closed boundary loops of a `width x height` row-major occupancy grid, in grid coordinates
/// `(x = column, y = row)` of the cell centres: each crosses the line between an occupied
/// and an empty centre `margin` cells from the occupied one (0.5: the iso-1/2 line, the
/// cells' footprint; must be in (0, 1)).
pub(crate) fn occupancy_loops(
    occ: &[bool],
    width: usize,
    height: usize,
    margin: f64,
) -> Vec<Vec<[f64; 2]>> {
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
    // Where each crossing lies: `margin` from the occupied centre toward the empty one.
    let mut pos: HashMap<(i64, i64), [f64; 2]> = HashMap::new();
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
            // Centres of the cells: tl (c, r), tr (c + 1, r), br (c + 1, r + 1), bl (c, r + 1).
            let (x0, y0) = (c as f64, r as f64);
            let mut cross = |key: (i64, i64), a: bool, pa: [f64; 2], pb: [f64; 2]| {
                let (from, to) = if a { (pa, pb) } else { (pb, pa) };
                pos.entry(key).or_insert([
                    from[0] + margin * (to[0] - from[0]),
                    from[1] + margin * (to[1] - from[1]),
                ]);
                edges.push(key);
            };
            if tl != tr {
                cross(top, tl, [x0, y0], [x0 + 1.0, y0]);
            }
            if tr != br {
                cross(right, tr, [x0 + 1.0, y0], [x0 + 1.0, y0 + 1.0]);
            }
            if br != bl {
                cross(bottom, br, [x0 + 1.0, y0 + 1.0], [x0, y0 + 1.0]);
            }
            if bl != tl {
                cross(left, bl, [x0, y0 + 1.0], [x0, y0]);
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
            lp.push(
                pos.get(&cur)
                    .copied()
                    .unwrap_or([cur.0 as f64 * 0.5, cur.1 as f64 * 0.5]),
            );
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

/// The occupancy a trim is traced from: only the largest 4-connected component of occupied
/// cells (other islands are not part of the face), with every unoccupied 8-connected region
/// enclosed by it of fewer than `min_hole_cells` cells filled (sensor dropout specks would
/// otherwise each become a hole loop).
pub(crate) fn clean_occupancy(
    occ: &[bool],
    width: usize,
    height: usize,
    min_hole_cells: usize,
) -> Vec<bool> {
    let n = width * height;
    if occ.len() != n || n == 0 {
        return occ.to_vec();
    }
    // Connected components by flood fill; `diag` adds the 4 diagonal neighbours.
    let components = |want: bool, diag: bool| -> (Vec<u32>, Vec<(usize, bool)>) {
        let mut label = vec![u32::MAX; n];
        // (size, touches the grid border) per component.
        let mut comps: Vec<(usize, bool)> = Vec::new();
        let mut stack = Vec::new();
        for s in 0..n {
            if occ[s] != want || label[s] != u32::MAX {
                continue;
            }
            let id = comps.len() as u32;
            let mut size = 0;
            let mut border = false;
            label[s] = id;
            stack.push(s);
            while let Some(i) = stack.pop() {
                size += 1;
                let (r, c) = ((i / width) as i64, (i % width) as i64);
                if r == 0 || c == 0 || r + 1 == height as i64 || c + 1 == width as i64 {
                    border = true;
                }
                for (dr, dc) in [
                    (-1i64, 0i64),
                    (1, 0),
                    (0, -1),
                    (0, 1),
                    (-1, -1),
                    (-1, 1),
                    (1, -1),
                    (1, 1),
                ]
                .into_iter()
                .take(if diag { 8 } else { 4 })
                {
                    let (rr, cc) = (r + dr, c + dc);
                    if rr < 0 || cc < 0 || rr >= height as i64 || cc >= width as i64 {
                        continue;
                    }
                    let j = rr as usize * width + cc as usize;
                    if occ[j] == want && label[j] == u32::MAX {
                        label[j] = id;
                        stack.push(j);
                    }
                }
            }
            comps.push((size, border));
        }
        (label, comps)
    };
    let (label, comps) = components(true, false);
    let Some(keep) = (0..comps.len()).max_by_key(|&k| comps[k].0) else {
        return occ.to_vec();
    };
    let mut out: Vec<bool> = label.iter().map(|&l| l == keep as u32).collect();
    // Empty regions of the original grid: the ones left out of `out` by dropping islands
    // join their surroundings, so recompute on `out`.
    let (hole_label, holes) = {
        let occ = &out;
        let mut label = vec![u32::MAX; n];
        let mut comps: Vec<(usize, bool)> = Vec::new();
        let mut stack = Vec::new();
        for s in 0..n {
            if occ[s] || label[s] != u32::MAX {
                continue;
            }
            let id = comps.len() as u32;
            let (mut size, mut border) = (0, false);
            label[s] = id;
            stack.push(s);
            while let Some(i) = stack.pop() {
                size += 1;
                let (r, c) = ((i / width) as i64, (i % width) as i64);
                if r == 0 || c == 0 || r + 1 == height as i64 || c + 1 == width as i64 {
                    border = true;
                }
                for dr in -1i64..=1 {
                    for dc in -1i64..=1 {
                        let (rr, cc) = (r + dr, c + dc);
                        if rr < 0 || cc < 0 || rr >= height as i64 || cc >= width as i64 {
                            continue;
                        }
                        let j = rr as usize * width + cc as usize;
                        if !occ[j] && label[j] == u32::MAX {
                            label[j] = id;
                            stack.push(j);
                        }
                    }
                }
            }
            comps.push((size, border));
        }
        (label, comps)
    };
    for (i, o) in out.iter_mut().enumerate() {
        if let Some(&(size, border)) = hole_label.get(i).and_then(|&l| holes.get(l as usize)) {
            if !border && size < min_hole_cells {
                *o = true;
            }
        }
    }
    out
}

/// Whether closed segments `a-b` and `c-d` share a point.
fn segments_meet(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> bool {
    let orient = |p: [f64; 2], q: [f64; 2], r: [f64; 2]| {
        let x = (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]);
        if x > 0.0 {
            1
        } else if x < 0.0 {
            -1
        } else {
            0
        }
    };
    let on = |p: [f64; 2], q: [f64; 2], r: [f64; 2]| {
        r[0] >= p[0].min(q[0])
            && r[0] <= p[0].max(q[0])
            && r[1] >= p[1].min(q[1])
            && r[1] <= p[1].max(q[1])
    };
    let (o1, o2, o3, o4) = (
        orient(a, b, c),
        orient(a, b, d),
        orient(c, d, a),
        orient(c, d, b),
    );
    if o1 * o2 < 0 && o3 * o4 < 0 {
        return true;
    }
    (o1 == 0 && on(a, b, c))
        || (o2 == 0 && on(a, b, d))
        || (o3 == 0 && on(c, d, a))
        || (o4 == 0 && on(c, d, b))
}

/// Indices of the loops that cross or touch themselves or another loop (segments that are
/// not neighbours in the same loop sharing a point). Uniform-grid broad phase.
pub(crate) fn conflicting_loops(loops: &[Vec<[f64; 2]>]) -> Vec<bool> {
    let mut bad = vec![false; loops.len()];
    let segs: Vec<(usize, usize)> = loops
        .iter()
        .enumerate()
        .flat_map(|(l, lp)| (0..lp.len()).map(move |i| (l, i)))
        .collect();
    if segs.is_empty() {
        return bad;
    }
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in loops.iter().flatten() {
        for d in 0..2 {
            lo[d] = lo[d].min(p[d]);
            hi[d] = hi[d].max(p[d]);
        }
    }
    let g = ((segs.len() as f64).sqrt().ceil() as usize).clamp(1, 1024);
    let span = [(hi[0] - lo[0]).max(1e-300), (hi[1] - lo[1]).max(1e-300)];
    let cell = |x: f64, d: usize| -> usize {
        ((((x - lo[d]) / span[d]) * g as f64).floor().max(0.0) as usize).min(g - 1)
    };
    let mut grid: Vec<Vec<u32>> = vec![Vec::new(); g * g];
    let ends = |k: usize| {
        let (l, i) = segs[k];
        let lp = &loops[l];
        (lp[i], lp[(i + 1) % lp.len()])
    };
    for k in 0..segs.len() {
        let (a, b) = ends(k);
        for y in cell(a[1].min(b[1]), 1)..=cell(a[1].max(b[1]), 1) {
            for x in cell(a[0].min(b[0]), 0)..=cell(a[0].max(b[0]), 0) {
                grid[y * g + x].push(k as u32);
            }
        }
    }
    for bucket in &grid {
        for (x, &k1) in bucket.iter().enumerate() {
            for &k2 in &bucket[x + 1..] {
                let ((l1, i1), (l2, i2)) = (segs[k1 as usize], segs[k2 as usize]);
                if l1 == l2 {
                    let n = loops[l1].len();
                    if i1 == i2 || (i1 + 1) % n == i2 || (i2 + 1) % n == i1 {
                        continue;
                    }
                }
                let (a, b) = ends(k1 as usize);
                let (c, d) = ends(k2 as usize);
                if segments_meet(a, b, c, d) {
                    bad[l1] = true;
                    bad[l2] = true;
                }
            }
        }
    }
    bad
}

/// A loop with consecutive duplicate vertices (and a repeated first vertex) removed.
fn dedup_closed(mut lp: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    lp.dedup();
    while lp.len() > 1 && lp.first() == lp.last() {
        lp.pop();
    }
    lp
}

/// The trim of an occupancy grid (after [`clean_occupancy`] with `min_hole_cells`): loops
/// `margin_cells` outside the occupied centres ([`occupancy_loops`]), simplified by
/// `simplify_cells`, mapped by the affine, orientation-preserving `to_uv`
/// (grid `(x, y)` to `(u, v)`) and clamped to `[0, 1]^2`; the loop of largest area is the
/// outer boundary, loops inside it are holes. A simplified loop that crosses or touches
/// itself or another loop is used unsimplified (the traced loops are simple and apart):
/// OpenCASCADE splits a self-crossing trimming loop into several faces and integrates
/// garbage areas over it. `None` when the grid has no loop.
pub(crate) fn trim_from_occupancy(
    occ: &[bool],
    width: usize,
    height: usize,
    simplify_cells: f64,
    min_hole_cells: usize,
    margin_cells: f64,
    to_uv: impl Fn([f64; 2]) -> [f64; 2],
) -> Option<Trim> {
    let clean = clean_occupancy(occ, width, height, min_hole_cells);
    let raw = occupancy_loops(&clean, width, height, margin_cells.clamp(0.05, 0.95));
    let build = |l: &[[f64; 2]], level: u8| -> Vec<[f64; 2]> {
        let pts = if level == 0 {
            simplify_closed(l, simplify_cells)
        } else {
            l.to_vec()
        };
        dedup_closed(
            pts.into_iter()
                .map(|p| {
                    let q = to_uv(p);
                    [q[0].clamp(0.0, 1.0), q[1].clamp(0.0, 1.0)]
                })
                .collect(),
        )
    };
    let mut level = vec![0u8; raw.len()];
    let mut loops: Vec<Vec<[f64; 2]>> = raw.iter().map(|l| build(l, 0)).collect();
    for _ in 0..1 {
        let bad = conflicting_loops(&loops);
        let mut changed = false;
        for k in 0..loops.len() {
            if bad[k] && level[k] < 1 {
                level[k] += 1;
                loops[k] = build(&raw[k], level[k]);
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    let loops: Vec<Vec<[f64; 2]>> = loops
        .into_iter()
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
        let t = trim_from_occupancy(&occ, w, h, 0.0, 0, 0.5, |p| [p[0] / 10.0, p[1] / 8.0])
            .expect("a loop");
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

    #[test]
    fn specks_are_filled_islands_dropped_and_loops_stay_simple() {
        // 60 x 40 region with 30 one-pixel specks, one 5 x 5 hole and a separate island.
        let (w, h) = (80, 50);
        let mut occ = vec![false; w * h];
        for r in 2..42 {
            for c in 2..62 {
                occ[r * w + c] = true;
            }
        }
        for k in 0..30 {
            occ[(5 + (k * 7) % 34) * w + 4 + (k * 13) % 55] = false;
        }
        for r in 20..25 {
            for c in 30..35 {
                occ[r * w + c] = false;
            }
        }
        for r in 10..14 {
            for c in 70..75 {
                occ[r * w + c] = true;
            }
        }
        let t = trim_from_occupancy(&occ, w, h, 0.5, 20, 0.25, |p| [p[0] / 80.0, p[1] / 50.0])
            .expect("a trim");
        assert_eq!(
            t.holes.len(),
            1,
            "only the 25-pixel hole (specks < 20 px filled)"
        );
        let loops: Vec<Vec<[f64; 2]>> = std::iter::once(t.outer.clone())
            .chain(t.holes.clone())
            .collect();
        assert!(
            conflicting_loops(&loops).iter().all(|b| !b),
            "no crossing or touching loops"
        );
        // Outer: centres 2..=61 x 2..=41 plus a 0.25 margin each side, 59.5 x 39.5 cells; the
        // hole: empty cells 30..=34 bounded 0.25 inside the valid centres 29 and 35, 5.5 x 5.5.
        // Douglas-Peucker at 0.5 cells moves edges by at most half a cell: allow 0.25 cells
        // times the perimeter.
        let outer = signed_area(&t.outer) * 4000.0;
        let hole = -signed_area(&t.holes[0]) * 4000.0;
        assert!(
            (outer - 59.5 * 39.5).abs() <= 0.25 * 198.0,
            "outer {outer} cells, expected 2350.25 +- 49.5"
        );
        assert!(
            (hole - 5.5 * 5.5).abs() <= 0.25 * 22.0,
            "hole {hole} cells, expected 30.25 +- 5.5"
        );
        assert!(!t.contains(72.0 / 80.0, 12.0 / 50.0), "island dropped");
    }

    #[test]
    fn crossing_segments_are_found() {
        let bow = vec![vec![[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]];
        assert_eq!(
            conflicting_loops(&bow),
            vec![true],
            "a bow tie crosses itself"
        );
        let two = vec![
            vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]],
            vec![[1.0, 0.5], [2.0, 0.0], [2.0, 1.0]],
        ];
        assert_eq!(
            conflicting_loops(&two),
            vec![true, true],
            "a vertex on another loop touches"
        );
        let apart = vec![two[0].clone(), vec![[1.5, 0.5], [2.0, 0.0], [2.0, 1.0]]];
        assert_eq!(conflicting_loops(&apart), vec![false, false]);
    }
}
