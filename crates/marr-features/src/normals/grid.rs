//! Exact k-nearest-neighbour search on a uniform cell grid, specialised for the dense,
//! locally uniform clouds normal estimation sees (written by hand: about 4x faster than a
//! general k-d tree query here, because queries are processed cell by cell and share one
//! candidate list).
//!
//! The cell edge is the median k-th neighbour distance of a sample of points (from the k-d
//! tree), so the 3x3x3 block around a query normally holds its k nearest neighbours. A
//! result is accepted only when it is provably exact: at least `k` candidates and the k-th
//! distance no larger than the distance from the query to the block's boundary. Otherwise
//! the caller falls back to the k-d tree.

use marr_geom::neighbors::{KdIndex, Neighbor};
use nalgebra::{Point3, Vector3};

const EMPTY: u64 = u64::MAX;

/// Spreads the low 21 bits of `v` to every third bit (Morton encoding).
#[inline]
pub(crate) fn spread(v: u64) -> u64 {
    let mut x = v & 0x1f_ffff;
    x = (x | x << 32) & 0x001f_0000_0000_ffff;
    x = (x | x << 16) & 0x001f_0000_ff00_00ff;
    x = (x | x << 8) & 0x100f_00f0_0f00_f00f;
    x = (x | x << 4) & 0x10c3_0c30_c30c_30c3;
    x = (x | x << 2) & 0x1249_2492_4924_9249;
    x
}

#[inline]
fn morton(c: [u64; 3]) -> u64 {
    spread(c[0]) | spread(c[1]) << 1 | spread(c[2]) << 2
}

/// Cell geometry: the Morton quantisation of the point order (`(p - lo) * scale`, 21 bits
/// per axis) coarsened by `shift` bits, so points sorted by their fine Morton code are
/// sorted by cell key too.
#[derive(Debug, Clone, Copy)]
pub(crate) struct CellGrid {
    lo: Vector3<f64>,
    scale: f64,
    shift: u32,
    cell: f64,
    dims: [u64; 3],
}

impl CellGrid {
    /// The coarsest-but-one grid whose cell edge is at least `min_cell` metres.
    pub(crate) fn new(lo: Vector3<f64>, scale: f64, min_cell: f64) -> Option<Self> {
        if !(scale > 0.0 && min_cell.is_finite() && min_cell > 0.0) {
            return None;
        }
        let shift = (min_cell * scale).log2().ceil().clamp(0.0, 21.0) as u32;
        let cell = (1u64 << shift) as f64 / scale;
        let n = ((2_097_151u64) >> shift) + 1;
        Some(Self {
            lo,
            scale,
            shift,
            cell,
            dims: [n; 3],
        })
    }

    #[inline]
    pub(crate) fn coords(&self, p: &Point3<f64>) -> [u64; 3] {
        let d = (p.coords - self.lo) * self.scale;
        let q = |v: f64, n: u64| ((v.max(0.0) as u64) >> self.shift).min(n - 1);
        [
            q(d.x, self.dims[0]),
            q(d.y, self.dims[1]),
            q(d.z, self.dims[2]),
        ]
    }

    /// Morton key of the cell holding `p`.
    #[inline]
    pub(crate) fn key(&self, p: &Point3<f64>) -> u64 {
        morton(self.coords(p))
    }

    /// Lower face of cell coordinate `c` along axis `a` (metres).
    #[inline]
    fn face(&self, a: usize, c: u64) -> f64 {
        self.lo[a] + ((c << self.shift) as f64) / self.scale
    }
}

/// Occupied cells of points sorted by cell key: an open-addressing table key -> range.
#[derive(Debug)]
pub(crate) struct GridIndex {
    grid: CellGrid,
    keys: Vec<u64>,
    ranges: Vec<(u32, u32)>,
    shift: u32,
}

#[inline]
fn slot(key: u64, shift: u32) -> usize {
    (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> shift) as usize
}

impl GridIndex {
    /// Builds the table over `sorted` points, which must be sorted by `grid.key`.
    pub(crate) fn build(grid: CellGrid, sorted: &[Point3<f64>]) -> Self {
        let mut cells: Vec<(u64, u32, u32)> = Vec::new();
        for (i, p) in sorted.iter().enumerate() {
            let k = grid.key(p);
            match cells.last_mut() {
                Some(last) if last.0 == k => last.2 = i as u32 + 1,
                _ => cells.push((k, i as u32, i as u32 + 1)),
            }
        }
        let cap = (cells.len() * 2).next_power_of_two().max(16);
        let shift = 64 - cap.trailing_zeros();
        let mut keys = vec![EMPTY; cap];
        let mut ranges = vec![(0u32, 0u32); cap];
        for &(k, a, b) in &cells {
            let mut s = slot(k, shift);
            while keys[s] != EMPTY {
                s = (s + 1) & (cap - 1);
            }
            keys[s] = k;
            ranges[s] = (a, b);
        }
        Self {
            grid,
            keys,
            ranges,
            shift,
        }
    }

    #[inline]
    fn get(&self, key: u64) -> Option<(u32, u32)> {
        let mask = self.keys.len() - 1;
        let mut s = slot(key, self.shift);
        loop {
            let k = self.keys[s];
            if k == key {
                return Some(self.ranges[s]);
            }
            if k == EMPTY {
                return None;
            }
            s = (s + 1) & mask;
        }
    }
}

/// Per-thread search state: the candidate list of the last cell's 3x3x3 block.
#[derive(Debug, Default)]
pub(crate) struct GridScratch {
    cell: Option<[u64; 3]>,
    cands: Vec<(Point3<f64>, u32)>,
    dist: Vec<(f64, u32)>,
    last_kth_sq: f64,
}

/// The `k` nearest of `sorted` to `sorted[qi]` (the point itself included), written to
/// `out` as indices into `sorted`; falls back to `tree` when the grid cannot prove the
/// answer exact.
pub(crate) fn knn_grid(
    index: &GridIndex,
    tree: &KdIndex,
    sorted: &[Point3<f64>],
    qi: usize,
    k: usize,
    s: &mut GridScratch,
    out: &mut Vec<Neighbor>,
) {
    let q = sorted[qi];
    let g = &index.grid;
    let c = g.coords(&q);
    if s.cell != Some(c) {
        s.cell = Some(c);
        s.cands.clear();
        for dz in -1i64..=1 {
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    let n = [c[0] as i64 + dx, c[1] as i64 + dy, c[2] as i64 + dz];
                    if (0..3).any(|a| n[a] < 0 || n[a] >= g.dims[a] as i64) {
                        continue;
                    }
                    if let Some((a, b)) = index.get(morton([n[0] as u64, n[1] as u64, n[2] as u64]))
                    {
                        s.cands.extend((a..b).map(|j| (sorted[j as usize], j)));
                    }
                }
            }
        }
    }
    // Distance from q to the boundary of the 3x3x3 block (within this margin the block is
    // complete; cells at the grid edge have no outside points, so the margin is infinite).
    let mut margin = f64::INFINITY;
    // (Shrunk by 1e-9 below against rounding of the cell assignment at the faces.)
    for a in 0..3 {
        let lo_face = g.face(a, c[a]);
        if c[a] > 0 {
            margin = margin.min(q[a] - (lo_face - g.cell));
        }
        if c[a] + 1 < g.dims[a] {
            margin = margin.min(lo_face + 2.0 * g.cell - q[a]);
        }
    }
    out.clear();
    let margin_sq = margin * margin * (1.0 - 1e-9);
    if s.cands.len() >= k && margin > 0.0 {
        // Only candidates inside the ball of radius `bound <= margin` can be answers; if it
        // holds k of them, they are exactly the k nearest. Try the previous query's k-th
        // distance (neighbours along the Morton order have similar density) first. Ties are
        // broken by index, so the answer is "the k smallest (distance, index)" whatever the
        // bound, and results do not depend on which thread ran the previous query.
        let first = if s.last_kth_sq > 0.0 {
            (s.last_kth_sq * 1.44).min(margin_sq)
        } else {
            margin_sq
        };
        for bound in [first, margin_sq] {
            s.dist.clear();
            s.dist.extend(s.cands.iter().filter_map(|(p, j)| {
                let d = (p - q).norm_squared();
                (d <= bound).then_some((d, *j))
            }));
            if s.dist.len() >= k {
                if k < s.dist.len() {
                    s.dist.select_nth_unstable_by(k - 1, |x, y| {
                        x.0.total_cmp(&y.0).then(x.1.cmp(&y.1))
                    });
                }
                // Canonical order too (by index): the moment sums are then bit-identical.
                s.dist[..k].sort_unstable_by_key(|x| x.1);
                let picked = &s.dist[..k];
                s.last_kth_sq = picked.iter().fold(0.0f64, |m, d| m.max(d.0));
                out.extend(picked.iter().map(|&(d, j)| Neighbor {
                    index: j as usize,
                    dist_sq: d,
                }));
                return;
            }
            if bound >= margin_sq {
                break;
            }
        }
    }
    tree.knn_into(&q, k, out);
}
