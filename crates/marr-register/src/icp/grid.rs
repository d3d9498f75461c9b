//! Exact nearest neighbour within a radius over a fixed target: a dense uniform grid whose
//! cell size is tied to the correspondence gate.
//!
//! ICP asks the same question tens of thousands of times per iteration against one fixed
//! target: "the closest target point to `q`, if it lies within the gate `r`". Pairs beyond
//! `r` are rejected anyway, so a grid of cells of size `r / k` (k = 1..=3) only ever has to
//! look at the `(2k + 1)^3` cells around `q`, nearest first, skipping every cell (and every
//! slab or row of cells) whose box lies farther than the best distance found so far. The
//! points are sorted by cell (a counting sort, CSR offsets), so a query reads a few short
//! contiguous runs; source points arrive in scan order, so consecutive queries touch the
//! same cells. Coordinates are stored in `f32` relative to the grid origin (resolution
//! ~1e-8 m over a metre-sized target); the caller recomputes the winner's distance in
//! `f64` and applies the gate exactly.
//!
//! Written by hand: kiddo's k-d tree answers unbounded 1-NN queries and, on the bunny scans,
//! cost ~2-4 µs per query (it descends to the true nearest neighbour even for the ~15 % of
//! source points whose neighbour lies beyond the gate); a grid bounded by the gate answers
//! those by looking at a few empty cells. [`Grid::build`] refuses (returns `None`) when the
//! dense grid would exceed its cell budget (huge extent relative to the gate); the caller
//! then falls back to the k-d tree.

use nalgebra::Point3;
use rayon::prelude::*;

/// Occupied cells per parallel work item when cutting cells into leaves.
const CELLS_PER_TASK: usize = 64;

/// Largest `k` (cells per gate length): the search visits at most `(2k + 2)^3` cells.
const MAX_SPLIT: usize = 3;

/// Mean points per occupied cell above which the cell is split further (up to
/// [`MAX_SPLIT`] cells per gate). Within a cell, points sit in leaves of [`LEAF`], so
/// a full cell costs a few box tests, not a scan of every point.
const MAX_MEAN_OCCUPANCY: f64 = 64.0;

/// Points per leaf (one `f32` lane group; shorter leaves are padded with +inf).
const LEAF: usize = 8;

/// Marks an empty cell in [`Grid::slot`].
const EMPTY: u32 = u32::MAX;

/// Up to [`LEAF`] points of one cell, structure of arrays, with their tight box.
#[derive(Debug, Clone)]
struct Leaf {
    lo: [f32; 3],
    hi: [f32; 3],
    x: [f32; LEAF],
    y: [f32; LEAF],
    z: [f32; LEAF],
    /// Index into the build slice ([`EMPTY`] for padding).
    item: [u32; LEAF],
}

/// A dense uniform grid over finite target points.
#[derive(Debug)]
pub(crate) struct Grid {
    origin: [f64; 3],
    inv_cell: f64,
    cell: f64,
    dims: [usize; 3],
    points: usize,
    /// Per cell (x fastest): its rank among the occupied cells, or [`EMPTY`].
    slot: Vec<u32>,
    /// Per occupied cell: its leaves are `leaves[spans[s]..spans[s + 1]]`.
    spans: Vec<u32>,
    /// Tight bounding box of each occupied cell's points (`lo`, `hi`, relative to
    /// `origin`): a thin surface patch in a cell prunes far better than the cell.
    boxes: Vec<[f32; 6]>,
    leaves: Vec<Leaf>,
    /// Each leaf's box (`lo`, `hi`), packed apart from the points: a cell's leaf boxes are
    /// tested from one or two cache lines and only the leaves that pass are read.
    leaf_boxes: Vec<[f32; 6]>,
}

fn box_of(pts: &[([f32; 3], u32)]) -> ([f32; 3], [f32; 3]) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for (p, _) in pts {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    (lo, hi)
}

/// Splits `pts` (with their `ids`) at the median of the longest box axis until at most
/// [`LEAF`] remain, appending one leaf per part.
fn split_into_leaves(pts: &mut [([f32; 3], u32)], out: &mut Vec<Leaf>) {
    let (lo, hi) = box_of(pts);
    if pts.len() <= LEAF {
        let mut leaf = Leaf {
            lo,
            hi,
            x: [f32::INFINITY; LEAF],
            y: [f32::INFINITY; LEAF],
            z: [f32::INFINITY; LEAF],
            item: [EMPTY; LEAF],
        };
        for (j, (p, id)) in pts.iter().enumerate() {
            leaf.x[j] = p[0];
            leaf.y[j] = p[1];
            leaf.z[j] = p[2];
            leaf.item[j] = *id;
        }
        out.push(leaf);
        return;
    }
    let axis = (0..3)
        .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])))
        .unwrap_or(0);
    let mid = pts.len() / 2;
    pts.select_nth_unstable_by(mid, |a, b| a.0[axis].total_cmp(&b.0[axis]));
    let (left, right) = pts.split_at_mut(mid);
    split_into_leaves(left, out);
    split_into_leaves(right, out);
}

/// Squared distance from `q` to the box `lo..hi` (0 inside).
#[inline(always)]
fn box_dist_sq(lo: &[f32; 3], hi: &[f32; 3], q: &[f32; 3]) -> f32 {
    let mut d_sq = 0.0;
    for a in 0..3 {
        let d = (lo[a] - q[a]).max(q[a] - hi[a]).max(0.0);
        d_sq += d * d;
    }
    d_sq
}

/// `floor(v)` as an integer for finite `v` well inside the `i64` range (no libm call).
#[inline(always)]
fn floor_i64(v: f64) -> i64 {
    let t = v as i64;
    t - i64::from((t as f64) > v)
}

impl Grid {
    /// Builds a grid for queries with radius up to `gate` over `points[i]` for `i` in
    /// `valid` (finite points). The cell is `gate / k`, with `k` the smallest of 1..=3 whose
    /// mean occupancy is at most [`MAX_MEAN_OCCUPANCY`] (or 3). `None` when `valid` is empty,
    /// the gate is not positive, or the grid would need more than `max_cells` cells.
    pub(crate) fn build_for_gate(
        points: &[Point3<f64>],
        valid: &[u32],
        gate: f64,
        max_cells: usize,
    ) -> Option<Self> {
        let mut grid = None;
        for k in 1..=MAX_SPLIT {
            match Self::build(points, valid, gate / k as f64, max_cells) {
                Some(g) => {
                    let dense_enough = g.mean_occupancy() <= MAX_MEAN_OCCUPANCY;
                    grid = Some(g);
                    if dense_enough {
                        break;
                    }
                }
                None => break,
            }
        }
        grid
    }

    /// Builds a grid of cell size `cell` (metres); see [`Grid::build_for_gate`].
    pub(crate) fn build(
        points: &[Point3<f64>],
        valid: &[u32],
        cell: f64,
        max_cells: usize,
    ) -> Option<Self> {
        if !(cell.is_finite() && cell > 0.0) || valid.is_empty() {
            return None;
        }
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for &i in valid {
            let p = points.get(i as usize)?;
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        let inv_cell = 1.0 / cell;
        let mut dims = [1usize; 3];
        let mut total = 1.0f64;
        for a in 0..3 {
            let n = ((hi[a] - lo[a]) * inv_cell).floor() + 1.0;
            if !n.is_finite() {
                return None;
            }
            total *= n;
            if total > max_cells as f64 {
                return None;
            }
            dims[a] = n as usize;
        }
        let ncell = dims[0] * dims[1] * dims[2];
        let cell_of = |p: &Point3<f64>| -> usize {
            let mut c = [0usize; 3];
            for a in 0..3 {
                let f = ((p[a] - lo[a]) * inv_cell).floor();
                c[a] = (f.max(0.0) as usize).min(dims[a] - 1);
            }
            (c[2] * dims[1] + c[1]) * dims[0] + c[0]
        };
        // Counting sort by cell: counts, then occupied ranks, then offsets.
        let keys: Vec<u32> = valid
            .par_iter()
            .with_min_len(4096)
            .map(|&i| cell_of(&points[i as usize]) as u32)
            .collect();
        let mut slot = vec![0u32; ncell];
        for &c in &keys {
            slot[c as usize] += 1;
        }
        let mut offsets = Vec::new();
        let mut offset = 0u32;
        for s in slot.iter_mut() {
            if *s == 0 {
                *s = EMPTY;
            } else {
                offsets.push(offset);
                offset += *s;
                *s = (offsets.len() - 1) as u32;
            }
        }
        offsets.push(offset);
        let occupied = offsets.len() - 1;
        let mut fill: Vec<u32> = offsets[..occupied].to_vec();
        let mut sorted = vec![([0f32; 3], 0u32); valid.len()];
        for (&i, &c) in valid.iter().zip(&keys) {
            let s = slot[c as usize] as usize;
            let at = fill[s] as usize;
            fill[s] += 1;
            let p = &points[i as usize];
            sorted[at] = (
                [
                    (p.x - lo[0]) as f32,
                    (p.y - lo[1]) as f32,
                    (p.z - lo[2]) as f32,
                ],
                i,
            );
        }
        // Cut each cell into leaves, groups of cells in parallel (the leaves do not depend
        // on the grouping), then concatenate in cell order.
        let mut runs: Vec<&mut [([f32; 3], u32)]> = Vec::with_capacity(occupied);
        let mut rest: &mut [([f32; 3], u32)] = &mut sorted;
        for s in 0..occupied {
            let (run, tail) =
                std::mem::take(&mut rest).split_at_mut((offsets[s + 1] - offsets[s]) as usize);
            runs.push(run);
            rest = tail;
        }
        let groups: Vec<(Vec<Leaf>, Vec<u32>)> = runs
            .par_chunks_mut(CELLS_PER_TASK)
            .map(|cells| {
                let n: usize = cells.iter().map(|c| c.len()).sum();
                let mut leaves = Vec::with_capacity(n / (LEAF / 2) + cells.len());
                let mut ends = Vec::with_capacity(cells.len());
                for run in cells.iter_mut() {
                    split_into_leaves(run, &mut leaves);
                    ends.push(leaves.len() as u32);
                }
                (leaves, ends)
            })
            .collect();
        let mut spans = Vec::with_capacity(occupied + 1);
        let mut boxes = Vec::with_capacity(occupied);
        let mut leaves = Vec::with_capacity(groups.iter().map(|g| g.0.len()).sum());
        for (group, ends) in groups {
            let base = leaves.len();
            let mut from = 0usize;
            for end in ends {
                let end = end as usize;
                spans.push((base + from) as u32);
                let mut b = [
                    f32::INFINITY,
                    f32::INFINITY,
                    f32::INFINITY,
                    f32::NEG_INFINITY,
                    f32::NEG_INFINITY,
                    f32::NEG_INFINITY,
                ];
                for l in &group[from..end] {
                    for a in 0..3 {
                        b[a] = b[a].min(l.lo[a]);
                        b[a + 3] = b[a + 3].max(l.hi[a]);
                    }
                }
                boxes.push(b);
                from = end;
            }
            leaves.extend(group);
        }
        spans.push(leaves.len() as u32);
        let leaf_boxes = leaves
            .iter()
            .map(|l: &Leaf| [l.lo[0], l.lo[1], l.lo[2], l.hi[0], l.hi[1], l.hi[2]])
            .collect();
        Some(Self {
            origin: lo,
            inv_cell,
            cell,
            dims,
            points: valid.len(),
            slot,
            spans,
            boxes,
            leaves,
            leaf_boxes,
        })
    }

    /// Points per non-empty cell.
    fn mean_occupancy(&self) -> f64 {
        self.points as f64 / self.boxes.len().max(1) as f64
    }

    /// Scans occupied cell `s` if its box is nearer than `best_sq`.
    #[inline(always)]
    fn visit(&self, s: usize, q: &[f32; 3], best_sq: &mut f32, best: &mut u32) {
        let (Some(b), Some(&from), Some(&to)) =
            (self.boxes.get(s), self.spans.get(s), self.spans.get(s + 1))
        else {
            return;
        };
        let (lo, hi) = ([b[0], b[1], b[2]], [b[3], b[4], b[5]]);
        if box_dist_sq(&lo, &hi, q) >= *best_sq {
            return;
        }
        let (from, to) = (from as usize, to as usize);
        let (Some(lbs), Some(leaves)) = (self.leaf_boxes.get(from..to), self.leaves.get(from..to))
        else {
            return;
        };
        for (lb, leaf) in lbs.iter().zip(leaves) {
            if box_dist_sq(&[lb[0], lb[1], lb[2]], &[lb[3], lb[4], lb[5]], q) >= *best_sq {
                continue;
            }
            let mut d = [0f32; LEAF];
            for j in 0..LEAF {
                let dx = leaf.x[j] - q[0];
                let dy = leaf.y[j] - q[1];
                let dz = leaf.z[j] - q[2];
                d[j] = dx * dx + dy * dy + dz * dz;
            }
            // Branch-free minimum over the lanes, then one compare with the best.
            let mut m = d[0];
            let mut mj = 0;
            for (j, &dj) in d.iter().enumerate().skip(1) {
                let closer = dj < m;
                m = if closer { dj } else { m };
                mj = if closer { j } else { mj };
            }
            if m < *best_sq {
                *best_sq = m;
                *best = leaf.item[mj];
            }
        }
    }

    /// The indexed point nearest to `q` among those within `radius` of it (up to `f32`
    /// rounding, ~1e-8 m: the caller re-checks the gate in `f64`): its index into the
    /// build slice `points`. Exact for any `radius`; fast when `radius` is at most the gate
    /// the grid was built for (the search looks at the cells within `radius`).
    ///
    /// `hints` (indices into `points`, `u32::MAX` for none) are warm starts: typically the
    /// previous iteration's match of the same source point and the match of the previous
    /// source point in scan order. The nearer one bounds the search from the start, so far
    /// cells and leaves are skipped without being scanned; any hints give the same answer
    /// (up to exact `f32` ties).
    pub(crate) fn nearest_within(
        &self,
        q: &Point3<f64>,
        radius: f64,
        points: &[Point3<f64>],
        hints: [u32; 2],
    ) -> Option<u32> {
        let mut offset = [0f64; 3];
        let mut rel = [0f32; 3];
        let mut own = [0usize; 3];
        for a in 0..3 {
            let r = q[a] - self.origin[a];
            let top = (self.dims[a] - 1) as f64;
            // `!(..)` also rejects NaN.
            if !((r + radius) * self.inv_cell >= 0.0 && (r - radius) * self.inv_cell < top + 1.0) {
                return None;
            }
            offset[a] = r;
            own[a] = floor_i64((r * self.inv_cell).clamp(0.0, top)) as usize;
            rel[a] = r as f32;
        }
        // Squared distance from `rel` to cell `c`'s slab along axis `a`.
        let cell = self.cell as f32;
        let slab = |a: usize, c: usize| -> f32 {
            let c0 = c as f32 * cell;
            let d = (c0 - rel[a]).max(rel[a] - c0 - cell).max(0.0);
            d * d
        };
        let slack = radius * (1.0 + 1e-6) + 1e-7;
        let mut best_sq = (slack * slack) as f32;
        let mut best = EMPTY;
        for hint in hints {
            let Some(h) = points.get(hint as usize) else {
                continue;
            };
            let mut d_sq = 0f32;
            for a in 0..3 {
                // The same rounding as the stored coordinates.
                let d = (h[a] - self.origin[a]) as f32 - rel[a];
                d_sq += d * d;
            }
            if d_sq < best_sq {
                best_sq = d_sq;
                best = hint;
            }
        }
        let nx = self.dims[0];
        let ny = self.dims[1];
        let slot_of = |c: usize| self.slot.get(c).copied().unwrap_or(EMPTY);
        // The cell holding `q` first: its best bounds everything else.
        let own_c = (own[2] * ny + own[1]) * nx + own[0];
        let s = slot_of(own_c);
        if s != EMPTY {
            self.visit(s as usize, &rel, &mut best_sq, &mut best);
        }
        // Only cells nearer than the best so far can hold a better point: with a good hint
        // that is usually the own cell alone.
        let reach = f64::from(best_sq).sqrt() * (1.0 + 1e-6) + 1e-9;
        let mut range = [(0usize, 0usize); 3];
        for a in 0..3 {
            let top = (self.dims[a] - 1) as f64;
            let lo = (offset[a] - reach) * self.inv_cell;
            let hi = (offset[a] + reach) * self.inv_cell;
            if !(hi >= 0.0 && lo < top + 1.0) {
                return (best != EMPTY).then_some(best);
            }
            range[a] = (
                floor_i64(lo.clamp(0.0, top)) as usize,
                floor_i64(hi.min(top)) as usize,
            );
        }
        for z in range[2].0..=range[2].1 {
            let dz = slab(2, z);
            if dz >= best_sq {
                continue;
            }
            for y in range[1].0..=range[1].1 {
                let dyz = dz + slab(1, y);
                if dyz >= best_sq {
                    continue;
                }
                let row = (z * ny + y) * nx;
                for x in range[0].0..=range[0].1 {
                    let c = row + x;
                    if c == own_c || dyz + slab(0, x) >= best_sq {
                        continue;
                    }
                    let s = slot_of(c);
                    if s != EMPTY {
                        self.visit(s as usize, &rel, &mut best_sq, &mut best);
                    }
                }
            }
        }
        (best != EMPTY).then_some(best)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The grid against brute force on a random cloud with clusters and empty space.
    #[test]
    fn grid_matches_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let pts: Vec<Point3<f64>> = (0..3000)
            .map(|i| {
                let c = if i % 2 == 0 { 0.0 } else { 0.3 };
                Point3::new(
                    c + rng.random_range(0.0..0.1),
                    rng.random_range(0.0..0.1),
                    rng.random_range(0.0..0.02),
                )
            })
            .collect();
        let valid: Vec<u32> = (0..pts.len() as u32).collect();
        for gate in [0.002, 0.01, 0.05] {
            let g = Grid::build_for_gate(&pts, &valid, gate, 1 << 22).expect("grid");
            for _ in 0..2000 {
                let q = Point3::new(
                    rng.random_range(-0.05..0.45),
                    rng.random_range(-0.05..0.15),
                    rng.random_range(-0.05..0.07),
                );
                let brute = pts
                    .iter()
                    .enumerate()
                    .map(|(i, p)| (i, (p - q).norm_squared()))
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .filter(|(_, d)| *d <= gate * gate);
                let got = g.nearest_within(&q, gate, &pts, [u32::MAX; 2]);
                let hinted =
                    g.nearest_within(&q, gate, &pts, [rng.random_range(0..pts.len() as u32), 7]);
                assert_eq!(
                    got.map(|j| (pts[j as usize] - q).norm_squared()),
                    hinted.map(|j| (pts[j as usize] - q).norm_squared()),
                    "a hint changed the answer"
                );
                match (brute, got) {
                    (None, None) => {}
                    (Some((i, d)), Some(j)) => {
                        let dj = (pts[j as usize] - q).norm_squared();
                        assert!(
                            j as usize == i || (dj - d).abs() < 1e-12,
                            "gate {gate}: brute {i} at {d}, grid {j} at {dj}"
                        );
                    }
                    (Some((_, d)), None) => assert!(
                        d > gate * gate * (1.0 - 1e-5),
                        "gate {gate}: grid missed a neighbour at {} m",
                        d.sqrt()
                    ),
                    (None, Some(j)) => {
                        let dj = (pts[j as usize] - q).norm();
                        assert!(dj < gate * (1.0 + 1e-5), "gate {gate}: {dj} m returned");
                    }
                }
            }
        }
    }

    #[test]
    fn grid_refuses_huge_extent_and_bad_queries() {
        let pts = vec![Point3::new(0.0, 0.0, 0.0), Point3::new(1e6, 0.0, 0.0)];
        assert!(Grid::build(&pts, &[0, 1], 1e-3, 1 << 20).is_none());
        let g = Grid::build(&pts, &[0], 1e-3, 1 << 20).expect("one point");
        assert_eq!(
            g.nearest_within(&Point3::new(f64::NAN, 0.0, 0.0), 1e-3, &pts, [0, 1]),
            None
        );
        assert_eq!(
            g.nearest_within(&Point3::new(1e300, 0.0, 0.0), 1e-3, &pts, [1, u32::MAX]),
            None
        );
        assert_eq!(
            g.nearest_within(&Point3::new(0.0, 0.0, 0.0005), 1e-3, &pts, [1, u32::MAX]),
            Some(0)
        );
    }
}
