//! Neighbourhood search: k-d tree k-NN and radius queries over clouds (kiddo), and window
//! neighbourhoods on range images (no tree: the grid is the index).
//!
//! Radii are given in metres; kiddo works with squared distances, and the squaring happens
//! in exactly one place ([`KdIndex::radius`]). Returned distances are squared (`_sq`).

use crate::{GeomError, RangeImage};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::Point3;
use std::num::NonZeroUsize;

/// One neighbour: the index of the point in the indexed slice and its squared distance
/// (square metres) to the query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbor {
    /// Index into the slice the index was built from.
    pub index: usize,
    /// Squared Euclidean distance to the query (m^2).
    pub dist_sq: f64,
}

/// A static k-d tree over the finite points of a slice.
///
/// Non-finite points are left out of the tree, so they are never returned as neighbours;
/// indices always refer to the original slice.
pub struct KdIndex {
    tree: ImmutableKdTree<f64, 3>,
    /// Original index of each tree item.
    original: Vec<usize>,
}

impl std::fmt::Debug for KdIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KdIndex")
            .field("points", &self.original.len())
            .finish()
    }
}

impl KdIndex {
    /// Builds the tree (in parallel) over the finite points of `points`.
    ///
    /// # Errors
    /// [`GeomError::Empty`] when no point is finite.
    ///
    /// # Example
    /// ```
    /// use marr_geom::{neighbors::KdIndex, Point3};
    /// let pts = vec![Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 0.0, 0.0), Point3::new(5.0, 0.0, 0.0)];
    /// let idx = KdIndex::build(&pts).unwrap();
    /// let nn = idx.knn(&Point3::new(0.9, 0.0, 0.0), 2);
    /// assert_eq!(nn[0].index, 1);
    /// assert_eq!(nn[1].index, 0);
    /// ```
    pub fn build(points: &[Point3<f64>]) -> Result<Self, GeomError> {
        let mut coords = Vec::with_capacity(points.len());
        let mut original = Vec::with_capacity(points.len());
        for (i, p) in points.iter().enumerate() {
            if p.x.is_finite() && p.y.is_finite() && p.z.is_finite() {
                coords.push([p.x, p.y, p.z]);
                original.push(i);
            }
        }
        if coords.is_empty() {
            return Err(GeomError::Empty("no finite point to index".into()));
        }
        let tree = if coords.len() > 50_000 {
            ImmutableKdTree::new_from_slice_parallel(&coords)
        } else {
            ImmutableKdTree::new_from_slice(&coords)
        }
        .map_err(|e| GeomError::InvalidParameter {
            name: "points",
            reason: format!("{e:?}"),
        })?;
        Ok(Self { tree, original })
    }

    /// Number of indexed (finite) points.
    pub fn len(&self) -> usize {
        self.original.len()
    }

    /// Whether the index holds no point (never true for a built index).
    pub fn is_empty(&self) -> bool {
        self.original.is_empty()
    }

    /// The `k` nearest points to `q`, nearest first (fewer if the index is smaller).
    /// The query point itself is included when it is in the index.
    pub fn knn(&self, q: &Point3<f64>, k: usize) -> Vec<Neighbor> {
        let mut out = Vec::with_capacity(k);
        self.knn_into(q, k, &mut out);
        out
    }

    /// As [`KdIndex::knn`], writing into `out` (cleared first) to avoid allocation in loops.
    pub fn knn_into(&self, q: &Point3<f64>, k: usize, out: &mut Vec<Neighbor>) {
        out.clear();
        let Some(k) = NonZeroUsize::new(k.min(self.len())) else {
            return;
        };
        let res = self
            .tree
            .query(&[q.x, q.y, q.z])
            .nearest_n::<SquaredEuclidean<f64>>(k)
            .execute();
        out.extend(res.into_iter().map(|r| Neighbor {
            index: self.original[r.item as usize],
            dist_sq: r.distance,
        }));
    }

    /// All points within `radius` metres of `q` (inclusive), in no particular order.
    pub fn radius(&self, q: &Point3<f64>, radius: f64) -> Vec<Neighbor> {
        let mut out = Vec::new();
        self.radius_into(q, radius, &mut out);
        out
    }

    /// As [`KdIndex::radius`], writing into `out` (cleared first).
    pub fn radius_into(&self, q: &Point3<f64>, radius: f64, out: &mut Vec<Neighbor>) {
        out.clear();
        if radius.is_nan() || radius < 0.0 {
            return;
        }
        let radius_sq = radius * radius;
        let res = self
            .tree
            .query(&[q.x, q.y, q.z])
            .within::<SquaredEuclidean<f64>>(radius_sq)
            .unsorted()
            .execute();
        out.extend(res.into_iter().map(|r| Neighbor {
            index: self.original[r.item as usize],
            dist_sq: r.distance,
        }));
    }

    /// The nearest indexed point to `q`.
    pub fn nearest(&self, q: &Point3<f64>) -> Neighbor {
        let r = self
            .tree
            .query(&[q.x, q.y, q.z])
            .nearest_one::<SquaredEuclidean<f64>>()
            .execute();
        Neighbor {
            index: self.original[r.item as usize],
            dist_sq: r.distance,
        }
    }
}

/// The sampling spacing of a point set: the median distance from a point to its nearest
/// other point (metres), over about `queries` evenly strided points of the finite ones;
/// coincident pairs (distance 0) do not count. `None` for fewer than two distinct points.
///
/// # Example
/// ```
/// use marr_geom::{neighbors::median_spacing, Point3};
/// let grid: Vec<Point3<f64>> = (0..100)
///     .map(|i| Point3::new((i % 10) as f64 * 0.002, (i / 10) as f64 * 0.002, 0.0))
///     .collect();
/// assert!((median_spacing(&grid, 50).unwrap() - 0.002).abs() < 1e-12);
/// ```
pub fn median_spacing(points: &[Point3<f64>], queries: usize) -> Option<f64> {
    let index = KdIndex::build(points).ok()?;
    let finite: Vec<&Point3<f64>> = points
        .iter()
        .filter(|p| p.x.is_finite() && p.y.is_finite() && p.z.is_finite())
        .collect();
    let stride = (finite.len() / queries.max(1)).max(1);
    let mut d: Vec<f64> = finite
        .iter()
        .step_by(stride)
        .filter_map(|p| index.knn(p, 2).get(1).map(|n| n.dist_sq.sqrt()))
        .filter(|d| *d > 0.0)
        .collect();
    if d.is_empty() {
        return None;
    }
    let m = d.len() / 2;
    d.select_nth_unstable_by(m, f64::total_cmp);
    Some(d[m])
}

/// The valid pixels of the `(2 * half + 1)^2` window centred on `(row, col)` of a range
/// image, as row-major pixel indices (the centre included when valid). Pixels outside the
/// grid are skipped.
///
/// # Example
/// ```
/// use marr_geom::{neighbors::window, RangeImage, SensorModel};
/// let s = SensorModel::Orthographic { x0: 0.0, y0: 0.0, dx: 1.0, dy: 1.0 };
/// let img = RangeImage::from_depth(4, 4, &[1.0; 16], s).unwrap();
/// assert_eq!(window(&img, 0, 0, 1).len(), 4);
/// assert_eq!(window(&img, 1, 1, 1).len(), 9);
/// ```
pub fn window(img: &RangeImage, row: usize, col: usize, half: usize) -> Vec<usize> {
    let mut out = Vec::with_capacity((2 * half + 1).pow(2));
    window_into(img, row, col, half, &mut out);
    out
}

/// As [`window`], writing into `out` (cleared first).
pub fn window_into(img: &RangeImage, row: usize, col: usize, half: usize, out: &mut Vec<usize>) {
    out.clear();
    let r0 = row.saturating_sub(half);
    let r1 = (row + half).min(img.height.saturating_sub(1));
    let c0 = col.saturating_sub(half);
    let c1 = (col + half).min(img.width.saturating_sub(1));
    if img.is_empty() {
        return;
    }
    for r in r0..=r1 {
        for c in c0..=c1 {
            let i = r * img.width + c;
            if img.valid[i] {
                out.push(i);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg_points(n: usize, seed: u64) -> Vec<Point3<f64>> {
        let mut s = seed;
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..n)
            .map(|_| Point3::new(next(), next(), next()))
            .collect()
    }

    #[test]
    fn knn_matches_brute_force() {
        let pts = lcg_points(2000, 7);
        let idx = KdIndex::build(&pts).unwrap();
        for q in lcg_points(50, 99) {
            let got = idx.knn(&q, 10);
            let mut brute: Vec<(usize, f64)> = pts
                .iter()
                .enumerate()
                .map(|(i, p)| (i, (p - q).norm_squared()))
                .collect();
            brute.sort_by(|a, b| a.1.total_cmp(&b.1));
            for (g, b) in got.iter().zip(&brute) {
                assert!(
                    (g.dist_sq - b.1).abs() < 1e-15,
                    "kd-tree vs brute force, seed 7"
                );
            }
        }
    }

    #[test]
    fn radius_matches_brute_force_and_skips_nan() {
        let mut pts = lcg_points(1000, 3);
        pts.push(Point3::new(f64::NAN, 0.5, 0.5));
        let idx = KdIndex::build(&pts).unwrap();
        assert_eq!(idx.len(), 1000);
        let q = Point3::new(0.5, 0.5, 0.5);
        let mut got: Vec<usize> = idx.radius(&q, 0.2).iter().map(|n| n.index).collect();
        got.sort_unstable();
        let want: Vec<usize> = (0..1000).filter(|&i| (pts[i] - q).norm() <= 0.2).collect();
        assert_eq!(got, want);
    }

    #[test]
    fn empty_is_an_error() {
        assert!(KdIndex::build(&[]).is_err());
        assert!(KdIndex::build(&[Point3::new(f64::NAN, 0.0, 0.0)]).is_err());
    }
}
