//! Local shape descriptors: Fast Point Feature Histograms (FPFH).
//!
//! R. B. Rusu, N. Blodow, M. Beetz, *Fast Point Feature Histograms (FPFH) for 3D
//! Registration*, ICRA 2009, §IV. For a point `p` with normal `n` and each neighbour `q`
//! (normal `m`), the Darboux frame `u, v, w` at the source point of the pair gives three
//! values ([`pair_features`]):
//!
//! - `theta = atan2(w · m, u · m)` in `[-pi, pi]`,
//! - `alpha = v · m` in `[-1, 1]`,
//! - `phi = u · (q - p) / |q - p|` in `[-1, 1]`,
//!
//! where the source of the pair is the point whose normal makes the smaller angle with the
//! line joining them (the paper's rule, as in PCL and Open3D). Each value is binned into 11
//! equal bins; the Simplified PFH (SPFH) of `p` is the three 11-bin histograms over its
//! neighbours, each summing to 100. The FPFH then adds the neighbours' SPFHs (see
//! [`FpfhWeighting`]):
//!
//! - [`FpfhWeighting::Normalized`] (default; Open3D's `compute_fpfh_feature` and PCL's
//!   `FPFHEstimation`): `FPFH(p) = SPFH(p) + N(sum_i SPFH(p_i) / d_i^2)`, where `d_i^2` is
//!   the squared distance to neighbour `i` and `N` scales each 11-bin block to sum 100;
//! - [`FpfhWeighting::Paper`] (Rusu 2009, eq. 4): `FPFH(p) = SPFH(p) + (1/k) sum_i
//!   SPFH(p_i) / w_i` with `w_i = d_i` the distance.
//!
//! Bin layout (33 values): bins 0-10 `theta`, 11-21 `alpha`, 22-32 `phi` (Open3D's order,
//! so descriptors can be compared with Open3D's value by value).
//!
//! The neighbourhood of every point is searched once and kept in a flat per-chunk list; both
//! passes run in parallel with `rayon` without per-point allocation. Radius-bounded
//! neighbourhoods (`Radius`, `KnnRadius`) use a sorted uniform grid of cells of side the
//! radius (27 cells per query, the k nearest chosen by `select_nth_unstable`), `Knn` and
//! very dense grids the k-d tree; both give the same neighbour sets (test
//! `grid_search_equals_kd_tree`). On the bunny pair (2 x ~3,400 points, k = 100 within 15 mm)
//! this cut the FPFH time from ~117 ms to ~46 ms for both clouds. Written by hand: no maintained Rust crate computes FPFH.
//!
//! Cross-checked against Open3D 0.20 on `open3d-testdata/Feature/cloud_bin_0.pcd` (test
//! `descriptors_fpfh`).

use crate::normals::Neighborhood;
use crate::FeatureError;
use marr_geom::neighbors::{KdIndex, Neighbor};
use marr_geom::PointCloud;
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;
use std::f64::consts::PI;

/// Number of values in an FPFH descriptor (3 x 11 bins).
pub const FPFH_BINS: usize = 33;

/// Bins per angular feature.
const SUB_BINS: usize = 11;

/// How the neighbours' SPFHs are weighted into the FPFH (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum FpfhWeighting {
    /// Open3D / PCL: neighbour SPFHs weighted by `1 / d^2` and each 11-bin block of their
    /// sum normalised to 100, then added to the point's own SPFH (every block sums to 200).
    Normalized,
    /// Rusu et al. 2009, eq. 4: `SPFH(p) + (1/k) sum_i SPFH(p_i) / d_i` (`d_i` in metres).
    Paper,
}

/// Parameters of [`compute_fpfh`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FpfhParams {
    /// Neighbourhood of each point. Default `KnnRadius { k: 100, radius: 0.025 }`: Open3D's
    /// recommended feature radius of 5 voxels at a 5 mm voxel size, at most 100 neighbours.
    /// The radius should be several times the normal-estimation radius.
    pub neighborhood: Neighborhood,
    /// Neighbour weighting (default [`FpfhWeighting::Normalized`], as Open3D and PCL).
    pub weighting: FpfhWeighting,
}

impl Default for FpfhParams {
    fn default() -> Self {
        Self {
            neighborhood: Neighborhood::KnnRadius {
                k: 100,
                radius: 0.025,
            },
            weighting: FpfhWeighting::Normalized,
        }
    }
}

impl FpfhParams {
    /// Checks the parameters.
    ///
    /// # Errors
    /// [`FeatureError::InvalidParameter`] for `k < 2` or a non-positive or non-finite radius.
    pub fn validate(&self) -> Result<(), FeatureError> {
        let check_k = |k: usize| {
            if k >= 2 {
                Ok(())
            } else {
                Err(FeatureError::InvalidParameter {
                    name: "k",
                    reason: format!("FPFH needs at least the point and one neighbour, got k = {k}"),
                })
            }
        };
        let check_r = |r: f64| {
            if r.is_finite() && r > 0.0 {
                Ok(())
            } else {
                Err(FeatureError::InvalidParameter {
                    name: "radius",
                    reason: format!("{r} m is not a positive finite radius"),
                })
            }
        };
        match self.neighborhood {
            Neighborhood::Knn(k) => check_k(k),
            Neighborhood::Radius(r) => check_r(r),
            Neighborhood::KnnRadius { k, radius } => {
                check_k(k)?;
                check_r(radius)
            }
        }
    }
}

/// Output of [`compute_fpfh`]: one descriptor per input point.
#[derive(Debug, Clone, PartialEq)]
pub struct FpfhResult {
    /// The descriptors (bins 0-10 `theta`, 11-21 `alpha`, 22-32 `phi`). All zeros where the
    /// point is not valid (see `valid`).
    pub descriptors: Vec<[f64; FPFH_BINS]>,
    /// Whether the point received a descriptor: finite position and normal and at least one
    /// neighbour besides itself.
    pub valid: Vec<bool>,
    /// Number of `true` entries of `valid`.
    pub valid_count: usize,
}

/// The three FPFH pair values `[theta, alpha, phi]` of points `p1`, `p2` with unit normals
/// `n1`, `n2` (see the module docs), or `None` when the points coincide or the frame is
/// degenerate (the normal of the source point is parallel to the line joining them).
/// Open3D's `ComputePairFeatures` returns zeros in those cases.
///
/// # Example
/// ```
/// use marr_features::descriptors::pair_features;
/// use nalgebra::{Point3, Vector3};
/// // Two points on a plane with parallel normals: theta = 0, alpha = 0, phi = 0.
/// let f = pair_features(&Point3::origin(), &Vector3::z(), &Point3::new(1.0, 0.0, 0.0), &Vector3::z()).unwrap();
/// assert!(f.iter().all(|v| v.abs() < 1e-12));
/// ```
pub fn pair_features(
    p1: &Point3<f64>,
    n1: &Vector3<f64>,
    p2: &Point3<f64>,
    n2: &Vector3<f64>,
) -> Option<[f64; 3]> {
    let [y, x, alpha, phi] = pair_values(p1, n1, p2, n2)?;
    Some([y.atan2(x), alpha, phi])
}

/// [`pair_features`] before the arc tangent: `[w · m, u · m, alpha, phi]`.
#[inline]
fn pair_values(
    p1: &Point3<f64>,
    n1: &Vector3<f64>,
    p2: &Point3<f64>,
    n2: &Vector3<f64>,
) -> Option<[f64; 4]> {
    pair_values_sym(p1, n1, p2, n2).0
}

/// [`pair_values`] and whether the values of the reversed pair `(p2, p1)` are bit for bit
/// the same: `p1 - p2 = -(p2 - p1)` and the dot products flip sign exactly, so when
/// `|a1| != |a2|` (both within `[-1, 1]`) exactly one order swaps and both orders evaluate
/// the same frame on the same inputs. Coincident points are `None` both ways.
#[inline]
fn pair_values_sym(
    p1: &Point3<f64>,
    n1: &Vector3<f64>,
    p2: &Point3<f64>,
    n2: &Vector3<f64>,
) -> (Option<[f64; 4]>, bool) {
    let mut d = p2 - p1;
    let len = d.norm();
    if len == 0.0 {
        return (None, true);
    }
    let a1 = n1.dot(&d) / len;
    let a2 = n2.dot(&d) / len;
    let inside = a1.abs() <= 1.0 && a2.abs() <= 1.0;
    let symmetric = inside && a1.abs() != a2.abs();
    // Open3D compares acos(|a1|) > acos(|a2|), which is |a1| < |a2| on [0, 1].
    let (u, m, phi) = if inside && a1.abs() < a2.abs() {
        d = -d;
        (n2, n1, -a2)
    } else {
        (n1, n2, a1)
    };
    let v = d.cross(u);
    let vn = v.norm();
    if vn == 0.0 {
        return (None, symmetric);
    }
    let v = v / vn;
    let w = u.cross(&v);
    let alpha = v.dot(m);
    (Some([w.dot(m), u.dot(m), alpha, phi]), symmetric)
}

/// Set on a [`pair_code`] whose reversed pair must be computed on its own.
const ASYMMETRIC: u16 = 0x8000;

/// The three bins of the pair `(p1, p2)` packed as `b0 + 11 b1 + 121 b2`, with
/// [`ASYMMETRIC`] set when the reversed pair may bin differently. Degenerate pairs count as
/// zero values (Open3D).
#[inline]
fn pair_code(p1: &Point3<f64>, n1: &Vector3<f64>, p2: &Point3<f64>, n2: &Vector3<f64>) -> u16 {
    let (vals, symmetric) = pair_values_sym(p1, n1, p2, n2);
    let b = match vals {
        Some([y, x, alpha, phi]) => [theta_bin(y, x), bin(alpha, -1.0, 2.0), bin(phi, -1.0, 2.0)],
        None => [
            bin(0.0, -PI, 2.0 * PI),
            bin(0.0, -1.0, 2.0),
            bin(0.0, -1.0, 2.0),
        ],
    };
    let packed = (b[0] + SUB_BINS * (b[1] + SUB_BINS * b[2])) as u16;
    if symmetric {
        packed
    } else {
        packed | ASYMMETRIC
    }
}

/// `bin(y.atan2(x), -PI, 2 PI)` without the libm call in all but rare cases.
///
/// `atan(t)` for `t = min / max` of `|x|, |y|` is reduced to `|z| <= tan(pi / 12)` (by
/// `atan t = pi/6 + atan((t sqrt3 - 1) / (t + sqrt3))`) and summed as its Taylor series to
/// `z^15` (truncation below `z^17 / 17 < 1.2e-11`), then unfolded into `[-pi, pi]`. When the
/// bin coordinate `11 (theta + pi) / (2 pi)` lands within 1e-9 of a bin edge (the
/// approximation errs by < 1e-10 there), or `x` or `y` is zero (signed zeros decide
/// `atan2`) or not finite, the libm path decides, so the bin is always the one of `atan2`
/// (test `theta_bin_equals_atan2_bin`).
#[inline]
fn theta_bin(y: f64, x: f64) -> usize {
    use std::f64::consts::FRAC_PI_2;
    const SQRT3: f64 = 1.732_050_807_568_877_2;
    const TAN_PI_12: f64 = 0.267_949_192_431_122_7;
    let (ax, ay) = (x.abs(), y.abs());
    if x == 0.0 || y == 0.0 || !(ax.is_finite() && ay.is_finite()) {
        return bin(y.atan2(x), -PI, 2.0 * PI);
    }
    let swap = ay > ax;
    let t = if swap { ax / ay } else { ay / ax };
    let (z, base) = if t > TAN_PI_12 {
        ((t * SQRT3 - 1.0) / (t + SQRT3), PI / 6.0)
    } else {
        (t, 0.0)
    };
    let z2 = z * z;
    let series = z
        * (1.0
            + z2 * (-1.0 / 3.0
                + z2 * (1.0 / 5.0
                    + z2 * (-1.0 / 7.0
                        + z2 * (1.0 / 9.0 + z2 * (-1.0 / 11.0 + z2 * (1.0 / 13.0 - z2 / 15.0)))))));
    let mut a = base + series;
    if swap {
        a = FRAC_PI_2 - a;
    }
    if x < 0.0 {
        a = PI - a;
    }
    if y < 0.0 {
        a = -a;
    }
    let c = SUB_BINS as f64 * (a + PI) / (2.0 * PI);
    if (c - c.round()).abs() < 1e-9 {
        return bin(y.atan2(x), -PI, 2.0 * PI);
    }
    // c is at least 1e-9 inside (-1e-9, 11 + 1e-9) and off every edge.
    (c as usize).min(SUB_BINS - 1)
}

/// Bin of `value` among 11 equal bins over `[lo, lo + span]`, clamped. For positive `x`
/// the truncating cast equals `floor` (which is a libm call on baseline x86-64); NaN gives
/// bin 0, as `floor` did.
#[inline]
fn bin(value: f64, lo: f64, span: f64) -> usize {
    let x = SUB_BINS as f64 * (value - lo) / span;
    if x >= SUB_BINS as f64 {
        SUB_BINS - 1
    } else if x > 0.0 {
        x as usize
    } else {
        0
    }
}

/// Neighbour lists of a chunk of points: flat (index into the valid list, squared distance)
/// with per-point offsets, the point itself removed.
struct Chunk {
    start: usize,
    offsets: Vec<u32>,
    items: Vec<(u32, f64)>,
}

const CHUNK: usize = 256;

/// Uniform grid of cubic cells of side `radius` over the points, sorted by cell `(x, y, z)`:
/// the points of cells `(x, y, z - 1 ..= z + 1)` are one contiguous run, so a radius query
/// is 9 binary searches and a scan of the 27 cells around the query's cell. On
/// voxel-downsampled surfaces this visits about three times the points inside the sphere,
/// with no tree descent or heap (kiddo's `nearest_n` with k = 100 cost ~10 us per query on
/// the bunny, this ~1 us).
struct CellGrid {
    radius: f64,
    origin: [f64; 3],
    /// Cell of each sorted point.
    keys: Vec<[i64; 3]>,
    /// Sorted points.
    pts: Vec<[f64; 3]>,
    /// Index (into the searched slice) of each sorted point.
    index: Vec<u32>,
}

impl CellGrid {
    /// `None` when the grid would not pay: a cell holds on average more than `max_mean`
    /// points (a radius large against the cloud).
    fn build(pts: &[Point3<f64>], radius: f64, max_mean: f64) -> Option<Self> {
        let mut origin = [f64::INFINITY; 3];
        for p in pts {
            for a in 0..3 {
                origin[a] = origin[a].min(p[a]);
            }
        }
        let cell = |p: &[f64; 3]| -> [i64; 3] {
            // `as` saturates: far-out cells merge, which only adds candidates.
            std::array::from_fn(|a| ((p[a] - origin[a]) / radius).floor() as i64)
        };
        let mut order: Vec<(u32, [i64; 3])> = pts
            .iter()
            .enumerate()
            .map(|(i, p)| (i as u32, cell(&[p.x, p.y, p.z])))
            .collect();
        order.sort_unstable_by_key(|&(i, k)| (k, i));
        let cells = 1 + order.windows(2).filter(|w| w[0].1 != w[1].1).count();
        if pts.len() as f64 / cells as f64 > max_mean {
            return None;
        }
        Some(Self {
            radius,
            origin,
            keys: order.iter().map(|o| o.1).collect(),
            pts: order
                .iter()
                .map(|o| {
                    let p = &pts[o.0 as usize];
                    [p.x, p.y, p.z]
                })
                .collect(),
            index: order.iter().map(|o| o.0).collect(),
        })
    }

    /// All points within the grid radius of `q` (inclusive), unordered, into `out`.
    fn radius_into(&self, q: &Point3<f64>, out: &mut Vec<Neighbor>) {
        out.clear();
        let c: [i64; 3] =
            std::array::from_fn(|a| ((q[a] - self.origin[a]) / self.radius).floor() as i64);
        let r_sq = self.radius * self.radius;
        for dx in -1..=1i64 {
            for dy in -1..=1i64 {
                let x = c[0].saturating_add(dx);
                let y = c[1].saturating_add(dy);
                let lo = [x, y, c[2].saturating_sub(1)];
                let hi = [x, y, c[2].saturating_add(1)];
                let a = self.keys.partition_point(|k| *k < lo);
                let b = a + self.keys[a..].partition_point(|k| *k <= hi);
                for (p, &i) in self.pts[a..b].iter().zip(&self.index[a..b]) {
                    let d = [p[0] - q.x, p[1] - q.y, p[2] - q.z];
                    let d_sq = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                    if d_sq <= r_sq {
                        out.push(Neighbor {
                            index: i as usize,
                            dist_sq: d_sq,
                        });
                    }
                }
            }
        }
    }
}

/// The neighbour search of [`compute_fpfh`]: the cell grid for radius-bounded
/// neighbourhoods, the k-d tree otherwise.
enum Search {
    Grid(CellGrid),
    Tree(KdIndex),
}

impl Search {
    fn build(pts: &[Point3<f64>], hood: Neighborhood) -> Result<Self, FeatureError> {
        let grid = match hood {
            Neighborhood::Radius(r) => CellGrid::build(pts, r, 256.0),
            // Beyond ~8k candidates per query the tree's k-NN is cheaper.
            Neighborhood::KnnRadius { k, radius } => {
                CellGrid::build(pts, radius, (8 * k + 512) as f64 / 27.0)
            }
            Neighborhood::Knn(_) => None,
        };
        Ok(match grid {
            Some(g) => Self::Grid(g),
            None => Self::Tree(KdIndex::build(pts)?),
        })
    }
}

fn search_chunk(
    search: &Search,
    pts: &[Point3<f64>],
    start: usize,
    hood: Neighborhood,
    buf: &mut Vec<Neighbor>,
) -> Chunk {
    let end = (start + CHUNK).min(pts.len());
    let mut offsets = Vec::with_capacity(end - start + 1);
    let mut items = Vec::new();
    offsets.push(0u32);
    for i in start..end {
        let q = &pts[i];
        match (search, hood) {
            (Search::Grid(g), Neighborhood::KnnRadius { k, .. }) => {
                g.radius_into(q, buf);
                if buf.len() > k {
                    // The k nearest (ties to the lower index), as the k-d tree's k-NN
                    // followed by the radius cut.
                    buf.select_nth_unstable_by(k - 1, neighbor_order);
                    buf.truncate(k);
                }
            }
            (Search::Grid(g), _) => g.radius_into(q, buf),
            (Search::Tree(t), Neighborhood::Knn(k)) => t.knn_into(q, k, buf),
            (Search::Tree(t), Neighborhood::Radius(r)) => t.radius_into(q, r, buf),
            (Search::Tree(t), Neighborhood::KnnRadius { k, radius }) => {
                t.knn_into(q, k, buf);
                let r_sq = radius * radius;
                buf.retain(|n| n.dist_sq <= r_sq);
            }
        }
        // Open3D and PCL drop the first (nearest) result as the point itself; drop the
        // point by identity instead, so a duplicate point stays a neighbour.
        let own = buf.iter().position(|n| n.index == i).or_else(|| {
            // Not found (k duplicates nearer): drop the nearest.
            (0..buf.len()).min_by(|&a, &b| neighbor_order(&buf[a], &buf[b]))
        });
        items.extend(
            buf.iter()
                .enumerate()
                .filter(|&(j, _)| Some(j) != own)
                .map(|(_, n)| (n.index as u32, n.dist_sq)),
        );
        offsets.push(items.len() as u32);
    }
    Chunk {
        start,
        offsets,
        items,
    }
}

fn neighbor_order(a: &Neighbor, b: &Neighbor) -> std::cmp::Ordering {
    a.dist_sq.total_cmp(&b.dist_sq).then(a.index.cmp(&b.index))
}

/// Computes the FPFH descriptor of every point of `cloud` from its normals (Rusu et al.
/// 2009; see the module docs for the exact definition and bin layout).
///
/// Points with a non-finite position or normal are left out of every neighbourhood and get
/// an all-zero descriptor with `valid = false`, as do points without any neighbour.
///
/// # Errors
/// [`FeatureError::InvalidParameter`] for bad parameters or a cloud without normals,
/// [`FeatureError::NotEnoughPoints`] when fewer than 2 points have a finite position and
/// normal, [`FeatureError::Geom`] for an inconsistent cloud.
///
/// # Example
/// ```
/// use marr_features::descriptors::{compute_fpfh, FpfhParams};
/// use marr_features::normals::Neighborhood;
/// use marr_geom::{PointCloud, Point3, Vector3};
/// let pts: Vec<_> = (0..400).map(|i| Point3::new((i % 20) as f64 * 0.01, (i / 20) as f64 * 0.01, 0.0)).collect();
/// let mut cloud = PointCloud::from_points(pts);
/// cloud.normals = Some(vec![Vector3::z(); 400]);
/// let params = FpfhParams { neighborhood: Neighborhood::Radius(0.03), ..Default::default() };
/// let r = compute_fpfh(&cloud, &params).unwrap();
/// // On a plane every pair has theta = alpha = phi = 0: all mass in the middle bins.
/// assert!((r.descriptors[210][5] - 200.0).abs() < 1e-9);
/// ```
pub fn compute_fpfh(cloud: &PointCloud, params: &FpfhParams) -> Result<FpfhResult, FeatureError> {
    params.validate()?;
    cloud.validate()?;
    let normals = cloud
        .normals
        .as_ref()
        .ok_or_else(|| FeatureError::InvalidParameter {
            name: "cloud.normals",
            reason: "FPFH needs normals; estimate them first".into(),
        })?;
    let n_all = cloud.len();
    // Compact list of the usable points.
    let mut orig = Vec::with_capacity(n_all);
    let mut pts = Vec::with_capacity(n_all);
    let mut nrm = Vec::with_capacity(n_all);
    for (i, (p, n)) in cloud.points.iter().zip(normals).enumerate() {
        if p.coords.iter().all(|c| c.is_finite()) && n.iter().all(|c| c.is_finite()) {
            orig.push(i);
            pts.push(*p);
            nrm.push(*n);
        }
    }
    if pts.len() < 2 {
        return Err(FeatureError::NotEnoughPoints {
            what: "FPFH",
            need: 2,
            got: pts.len(),
        });
    }
    if pts.len() > u32::MAX as usize {
        return Err(FeatureError::InvalidParameter {
            name: "cloud",
            reason: format!("{} points exceed the 2^32 limit of FPFH", pts.len()),
        });
    }
    let hood = params.neighborhood;
    let search = Search::build(&pts, hood)?;
    let starts: Vec<usize> = (0..pts.len()).step_by(CHUNK).collect();
    let chunks: Vec<Chunk> = starts
        .par_iter()
        .map_init(Vec::new, |buf, &s| {
            search_chunk(&search, &pts, s, hood, buf)
        })
        .collect();

    // Pass 1: SPFH of every valid point. Each pair is binned once, by its lower index
    // (codes aligned with the neighbour lists); the higher index finds itself in the lower
    // one's list and reuses the code unless the pair is order-dependent or the lists are not
    // mutual (k-capped). The SPFH adds equal increments, so it is bit for bit the same as
    // binning every ordered pair.
    let codes: Vec<Vec<u16>> = chunks
        .par_iter()
        .map(|chunk| {
            let mut out = vec![0u16; chunk.items.len()];
            for j in 0..chunk.offsets.len() - 1 {
                let i = chunk.start + j;
                let r = chunk.offsets[j] as usize..chunk.offsets[j + 1] as usize;
                for (c, &(q, _)) in out[r.clone()].iter_mut().zip(&chunk.items[r]) {
                    let q = q as usize;
                    if q > i {
                        *c = pair_code(&pts[i], &nrm[i], &pts[q], &nrm[q]);
                    }
                }
            }
            out
        })
        .collect();
    let mut spfh = vec![[0.0f64; FPFH_BINS]; pts.len()];
    spfh.par_chunks_mut(CHUNK)
        .zip(chunks.par_iter().zip(&codes))
        .for_each(|(out, (chunk, own))| {
            for (j, h) in out.iter_mut().enumerate() {
                let i = chunk.start + j;
                let r = chunk.offsets[j] as usize..chunk.offsets[j + 1] as usize;
                if r.is_empty() {
                    continue;
                }
                let incr = 100.0 / r.len() as f64;
                for (&c, &(q, _)) in own[r.clone()].iter().zip(&chunk.items[r]) {
                    let q = q as usize;
                    let code = if q > i {
                        c
                    } else {
                        let (qc, k) = (q / CHUNK, q % CHUNK);
                        let other = &chunks[qc];
                        let rq = other.offsets[k] as usize..other.offsets[k + 1] as usize;
                        let found = other.items[rq.clone()]
                            .iter()
                            .position(|&(x, _)| x as usize == i)
                            .map(|pos| codes[qc][rq.start + pos]);
                        match found {
                            Some(code) if code & ASYMMETRIC == 0 => code,
                            _ => pair_code(&pts[i], &nrm[i], &pts[q], &nrm[q]),
                        }
                    } as usize
                        & !(ASYMMETRIC as usize);
                    h[code % SUB_BINS] += incr;
                    h[SUB_BINS + (code / SUB_BINS) % SUB_BINS] += incr;
                    h[2 * SUB_BINS + code / (SUB_BINS * SUB_BINS)] += incr;
                }
            }
        });

    // Pass 2: FPFH.
    let weighting = params.weighting;
    let mut fpfh = vec![[0.0f64; FPFH_BINS]; pts.len()];
    fpfh.par_chunks_mut(CHUNK)
        .zip(chunks.par_iter())
        .for_each(|(out, chunk)| {
            for (j, h) in out.iter_mut().enumerate() {
                let i = chunk.start + j;
                let nb = &chunk.items[chunk.offsets[j] as usize..chunk.offsets[j + 1] as usize];
                if nb.is_empty() {
                    continue;
                }
                match weighting {
                    FpfhWeighting::Normalized => {
                        // Open3D divides each bin by d^2; one reciprocal per neighbour
                        // differs from that in the last bit only.
                        let mut sum = [0.0f64; 3];
                        for &(q, d_sq) in nb {
                            if d_sq == 0.0 {
                                continue;
                            }
                            let w = 1.0 / d_sq;
                            let s = &spfh[q as usize];
                            for (blk, total) in sum.iter_mut().enumerate() {
                                let r = blk * SUB_BINS..(blk + 1) * SUB_BINS;
                                let mut part = 0.0;
                                for (hb, &sb) in h[r.clone()].iter_mut().zip(&s[r]) {
                                    let val = sb * w;
                                    part += val;
                                    *hb += val;
                                }
                                *total += part;
                            }
                        }
                        for s in &mut sum {
                            if *s != 0.0 {
                                *s = 100.0 / *s;
                            }
                        }
                        for b in 0..FPFH_BINS {
                            h[b] = h[b] * sum[b / SUB_BINS] + spfh[i][b];
                        }
                    }
                    FpfhWeighting::Paper => {
                        let inv_k = 1.0 / nb.len() as f64;
                        for &(q, d_sq) in nb {
                            if d_sq == 0.0 {
                                continue;
                            }
                            let wgt = inv_k / d_sq.sqrt();
                            let s = &spfh[q as usize];
                            for b in 0..FPFH_BINS {
                                h[b] += wgt * s[b];
                            }
                        }
                        for b in 0..FPFH_BINS {
                            h[b] += spfh[i][b];
                        }
                    }
                }
            }
        });

    let mut descriptors = vec![[0.0f64; FPFH_BINS]; n_all];
    let mut valid = vec![false; n_all];
    let mut valid_count = 0;
    for (chunk_i, chunk) in chunks.iter().enumerate() {
        for j in 0..chunk.offsets.len() - 1 {
            let i = chunk_i * CHUNK + j;
            if chunk.offsets[j + 1] > chunk.offsets[j] {
                descriptors[orig[i]] = fpfh[i];
                valid[orig[i]] = true;
                valid_count += 1;
            }
        }
    }
    Ok(FpfhResult {
        descriptors,
        valid,
        valid_count,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pair_features_swap_rule_and_ranges() {
        // n1 along the joining line: the source becomes p2 (its normal is closer to it? no:
        // the source is the point whose normal makes the smaller angle with the line).
        let p1 = Point3::origin();
        let p2 = Point3::new(1.0, 0.0, 0.0);
        let n1 = Vector3::new(0.0, 0.0, 1.0);
        let n2 = Vector3::new(1.0, 0.0, 1.0).normalize();
        let f = pair_features(&p1, &n1, &p2, &n2).unwrap();
        // |n2 . d| > |n1 . d| so the pair is swapped: phi = -(n2 . d) = -0.7071.
        assert!((f[2] + 0.5f64.sqrt()).abs() < 1e-12, "phi {}", f[2]);
        assert!(f[0].abs() <= PI && f[1].abs() <= 1.0);
        // Degenerate: normal along the line and equal.
        assert!(pair_features(&p1, &Vector3::x(), &p2, &Vector3::x()).is_none());
        assert!(pair_features(&p1, &n1, &p1, &n1).is_none());
    }

    #[test]
    fn grid_search_equals_kd_tree() {
        // A wavy sheet plus scattered points, pseudo-random (no exact distance ties).
        let mut x = 0x2545_f491_4f6c_dd1du64;
        let mut rnd = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut pts: Vec<Point3<f64>> = (0..3000)
            .map(|_| {
                let (u, v) = (rnd() * 0.2, rnd() * 0.2);
                Point3::new(u, v, 0.01 * (40.0 * u).sin())
            })
            .collect();
        pts.extend((0..300).map(|_| Point3::new(rnd() * 0.3, rnd() * 0.3, rnd() * 0.1 - 0.05)));
        let tree = Search::Tree(KdIndex::build(&pts).expect("tree"));
        for hood in [
            Neighborhood::Radius(0.012),
            Neighborhood::KnnRadius {
                k: 40,
                radius: 0.015,
            },
            Neighborhood::KnnRadius {
                k: 100,
                radius: 0.01,
            },
        ] {
            let grid = Search::build(&pts, hood).expect("grid");
            assert!(matches!(grid, Search::Grid(_)), "{hood:?} uses the grid");
            let (mut b1, mut b2) = (Vec::new(), Vec::new());
            for start in (0..pts.len()).step_by(CHUNK) {
                let a = search_chunk(&grid, &pts, start, hood, &mut b1);
                let b = search_chunk(&tree, &pts, start, hood, &mut b2);
                assert_eq!(a.offsets, b.offsets, "{hood:?}: neighbour counts");
                for j in 0..a.offsets.len() - 1 {
                    let r = a.offsets[j] as usize..a.offsets[j + 1] as usize;
                    let mut x: Vec<_> = a.items[r.clone()].to_vec();
                    let mut y: Vec<_> = b.items[r].to_vec();
                    x.sort_by_key(|v| v.0);
                    y.sort_by_key(|v| v.0);
                    assert_eq!(x, y, "{hood:?}: neighbours of point {}", start + j);
                }
            }
        }
    }

    #[test]
    fn theta_bin_equals_atan2_bin() {
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        let mut rnd = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let check = |y: f64, x: f64| {
            assert_eq!(
                theta_bin(y, x),
                bin(y.atan2(x), -PI, 2.0 * PI),
                "atan2({y:e}, {x:e})"
            );
        };
        for _ in 0..200_000 {
            let (y, x) = (rnd(), rnd());
            check(y, x);
            check(y * 1e-200, x * 1e-200);
        }
        // On and next to every bin edge, and the special values.
        for k in 0..=SUB_BINS {
            let edge = -PI + 2.0 * PI * k as f64 / SUB_BINS as f64;
            for e in [-1e-9, -1e-12, -1e-15, 0.0, 1e-15, 1e-12, 1e-9] {
                let a = edge + e;
                check(a.sin(), a.cos());
                check(3.0 * a.sin(), 3.0 * a.cos());
            }
        }
        for (y, x) in [
            (0.0, 1.0),
            (-0.0, 1.0),
            (0.0, -1.0),
            (-0.0, -1.0),
            (0.0, 0.0),
            (-0.0, -0.0),
            (1.0, 0.0),
            (-1.0, -0.0),
            (f64::NAN, 1.0),
            (1.0, f64::INFINITY),
            (f64::INFINITY, -f64::INFINITY),
        ] {
            check(y, x);
        }
    }

    /// The pair-sharing SPFH and the grid search against a plain per-ordered-pair
    /// reference (k-d tree lists, `pair_features` + `atan2`, Open3D's division by `d^2`), on
    /// a cloud with a flat patch of exactly parallel normals (order-dependent ties) and a
    /// k cap that makes lists non-mutual.
    #[test]
    fn fpfh_equals_plain_reference() {
        let mut x = 0x1234_5678_9abc_def1u64;
        let mut rnd = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut pts = Vec::new();
        let mut nrm = Vec::new();
        for _ in 0..1500 {
            let (u, v) = (rnd() * 0.1, rnd() * 0.1);
            pts.push(Point3::new(
                u,
                v,
                0.005 * (60.0 * u).sin() * (40.0 * v).cos(),
            ));
            nrm.push(Vector3::new(rnd() - 0.5, rnd() - 0.5, 3.0).normalize());
        }
        for i in 0..20 {
            for j in 0..20 {
                pts.push(Point3::new(0.12 + 0.002 * i as f64, 0.002 * j as f64, 0.0));
                nrm.push(Vector3::z());
            }
        }
        let mut cloud = PointCloud::from_points(pts.clone());
        cloud.normals = Some(nrm.clone());
        let hood = Neighborhood::KnnRadius {
            k: 30,
            radius: 0.012,
        };
        let got = compute_fpfh(
            &cloud,
            &FpfhParams {
                neighborhood: hood,
                weighting: FpfhWeighting::Normalized,
            },
        )
        .expect("fpfh");
        let tree = Search::Tree(KdIndex::build(&pts).expect("tree"));
        let mut buf = Vec::new();
        let lists: Vec<Vec<(u32, f64)>> = (0..pts.len())
            .step_by(CHUNK)
            .flat_map(|s| {
                let c = search_chunk(&tree, &pts, s, hood, &mut buf);
                (0..c.offsets.len() - 1)
                    .map(|j| c.items[c.offsets[j] as usize..c.offsets[j + 1] as usize].to_vec())
                    .collect::<Vec<_>>()
            })
            .collect();
        let spfh: Vec<[f64; FPFH_BINS]> = (0..pts.len())
            .map(|i| {
                let mut h = [0.0; FPFH_BINS];
                let incr = 100.0 / lists[i].len() as f64;
                for &(q, _) in &lists[i] {
                    let q = q as usize;
                    let f = pair_features(&pts[i], &nrm[i], &pts[q], &nrm[q]).unwrap_or([0.0; 3]);
                    h[bin(f[0], -PI, 2.0 * PI)] += incr;
                    h[SUB_BINS + bin(f[1], -1.0, 2.0)] += incr;
                    h[2 * SUB_BINS + bin(f[2], -1.0, 2.0)] += incr;
                }
                h
            })
            .collect();
        let mut capped = 0;
        for i in 0..pts.len() {
            capped += usize::from(lists[i].len() == 29);
            let mut h = [0.0; FPFH_BINS];
            let mut sum = [0.0; 3];
            for &(q, d_sq) in &lists[i] {
                for b in 0..FPFH_BINS {
                    let val = spfh[q as usize][b] / d_sq;
                    sum[b / SUB_BINS] += val;
                    h[b] += val;
                }
            }
            for b in 0..FPFH_BINS {
                let want = h[b] * (100.0 / sum[b / SUB_BINS]) + spfh[i][b];
                let g = got.descriptors[i][b];
                assert!(
                    (g - want).abs() <= 1e-9 * want.abs().max(1.0),
                    "point {i} bin {b}: {g} vs reference {want}"
                );
            }
        }
        assert!(
            capped > 100,
            "{capped} k-capped lists (the test needs non-mutual lists)"
        );
    }

    #[test]
    fn bins_clamp() {
        assert_eq!(bin(-PI, -PI, 2.0 * PI), 0);
        assert_eq!(bin(PI, -PI, 2.0 * PI), 10);
        assert_eq!(bin(0.0, -1.0, 2.0), 5);
        assert_eq!(bin(1.0 + 1e-9, -1.0, 2.0), 10);
        assert_eq!(bin(-1.5, -1.0, 2.0), 0);
    }
}
