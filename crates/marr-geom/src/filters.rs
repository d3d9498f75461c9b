//! Cloud filters: voxel-grid downsampling and statistical / radius outlier removal.
//!
//! - [`voxel_downsample`]: one point per occupied cube of side `voxel_size_m` (PCL's
//!   `VoxelGrid`, Open3D's `voxel_down_sample`), every attribute reduced over the voxel.
//!   Voxels are found by sorting packed integer keys (a parallel sort, no hash map), so the
//!   output order is the voxel-key order and does not depend on the thread count.
//! - [`remove_statistical_outliers`]: PCL's `StatisticalOutlierRemoval` (R. B. Rusu et al.,
//!   *Towards 3D point cloud based object maps for household environments*, RAS 2008, §4).
//! - [`remove_radius_outliers`]: PCL's `RadiusOutlierRemoval`.
//!
//! Non-finite points are dropped by every filter (they are never anyone's neighbour and
//! never inliers). Written by hand: the packed-key reduction and PCL's exact statistics are a
//! few dozen lines over `kiddo` ([`crate::neighbors::KdIndex`]) and `rayon`.

use crate::neighbors::{KdIndex, Neighbor};
use crate::{GeomError, PointCloud, Rgba, ScalarField};
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

/// How the points of one voxel are merged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum VoxelReduce {
    /// Mean position; mean normal (renormalised, NaN normals ignored), mean colour (rounded
    /// per channel), mean scalars; the most frequent label (ties to the smallest).
    Centroid,
}

/// Parameters of [`voxel_downsample`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoxelParams {
    /// Edge length of the cubic voxels (metres, > 0).
    pub voxel_size_m: f64,
    /// Merge rule.
    pub reduce: VoxelReduce,
}

impl Default for VoxelParams {
    /// 5 mm voxels, centroid reduction (a common choice for Kinect-range indoor scenes).
    fn default() -> Self {
        Self {
            voxel_size_m: 0.005,
            reduce: VoxelReduce::Centroid,
        }
    }
}

impl VoxelParams {
    /// Checks the parameters.
    ///
    /// # Errors
    /// [`GeomError::InvalidParameter`] unless `voxel_size_m` is positive and finite.
    pub fn validate(&self) -> Result<(), GeomError> {
        if !(self.voxel_size_m.is_finite() && self.voxel_size_m > 0.0) {
            return Err(GeomError::InvalidParameter {
                name: "voxel_size_m",
                reason: format!("{} is not a positive finite length", self.voxel_size_m),
            });
        }
        Ok(())
    }
}

fn finite(p: &Point3<f64>) -> bool {
    p.x.is_finite() && p.y.is_finite() && p.z.is_finite()
}

/// Downsamples `cloud` to one point per occupied voxel (the voxel grid is anchored at the
/// minimum corner of the finite points' bounding box). Output points are ordered by voxel
/// key (x fastest, then y, then z). `pixel_of_point` is dropped (a merged point has no single
/// pixel); `viewpoint` is kept.
///
/// # Errors
/// [`GeomError::Empty`] if no point is finite, [`GeomError::InvalidParameter`] for a bad
/// voxel size or when the grid has more than `i64::MAX` cells (tiny voxels over a huge
/// extent), [`GeomError::LengthMismatch`] for an inconsistent cloud.
///
/// # Example
/// ```
/// use marr_geom::{filters::{voxel_downsample, VoxelParams}, PointCloud, Point3};
/// let c = PointCloud::from_points(vec![
///     Point3::new(0.1, 0.1, 0.1), Point3::new(0.3, 0.3, 0.3), Point3::new(1.5, 0.2, 0.2)]);
/// let d = voxel_downsample(&c, &VoxelParams { voxel_size_m: 1.0, ..Default::default() }).unwrap();
/// assert_eq!(d.len(), 2);
/// assert!((d.points[0].x - 0.2).abs() < 1e-12);
/// ```
pub fn voxel_downsample(cloud: &PointCloud, params: &VoxelParams) -> Result<PointCloud, GeomError> {
    params.validate()?;
    cloud.validate()?;
    let bb = cloud
        .bounding_box()
        .ok_or_else(|| GeomError::Empty("voxel_downsample: no finite point".into()))?;
    let grid = VoxelGrid::new(&bb, params)?;
    if cloud.len() > u32::MAX as usize {
        return Err(GeomError::InvalidParameter {
            name: "cloud",
            reason: format!(
                "{} points exceed the 2^32 limit of voxel_downsample",
                cloud.len()
            ),
        });
    }
    let mut keyed: Vec<(u64, u32)> = cloud
        .points
        .par_iter()
        .enumerate()
        .filter(|(_, p)| finite(p))
        .map(|(i, p)| (grid.key(p), i as u32))
        .collect();
    keyed.par_sort_unstable();
    // Run boundaries.
    let mut starts: Vec<usize> = Vec::new();
    for i in 0..keyed.len() {
        if i == 0 || keyed[i].0 != keyed[i - 1].0 {
            starts.push(i);
        }
    }
    starts.push(keyed.len());
    let runs: Vec<&[(u64, u32)]> = starts.windows(2).map(|w| &keyed[w[0]..w[1]]).collect();

    let points: Vec<Point3<f64>> = runs
        .par_iter()
        .map(|run| {
            let s = run.iter().fold(Vector3::zeros(), |a, &(_, i)| {
                a + cloud.points[i as usize].coords
            });
            Point3::from(s / run.len() as f64)
        })
        .collect();
    let normals = cloud.normals.as_ref().map(|ns| {
        runs.par_iter()
            .map(|run| {
                let s = run
                    .iter()
                    .map(|&(_, i)| ns[i as usize])
                    .filter(|n| n.iter().all(|c| c.is_finite()))
                    .fold(Vector3::zeros(), |a, n| a + n);
                let len = s.norm();
                if len > 0.0 {
                    s / len
                } else {
                    Vector3::repeat(f64::NAN)
                }
            })
            .collect()
    });
    let colors = cloud.colors.as_ref().map(|cs| {
        runs.par_iter()
            .map(|run| {
                let mut acc = [0u64; 4];
                for &(_, i) in run.iter() {
                    for (a, &c) in acc.iter_mut().zip(cs[i as usize].iter()) {
                        *a += c as u64;
                    }
                }
                mean_color(acc, run.len() as u64)
            })
            .collect()
    });
    let labels = cloud.labels.as_ref().map(|ls| {
        runs.par_iter()
            .map_init(Vec::new, |buf: &mut Vec<u32>, run| {
                buf.clear();
                buf.extend(run.iter().map(|&(_, i)| ls[i as usize]));
                majority(buf)
            })
            .collect()
    });
    let scalars = cloud
        .scalars
        .iter()
        .map(|f| ScalarField {
            name: f.name.clone(),
            kind: f.kind,
            values: runs
                .par_iter()
                .map(|run| {
                    run.iter().map(|&(_, i)| f.values[i as usize]).sum::<f64>() / run.len() as f64
                })
                .collect(),
        })
        .collect();
    Ok(PointCloud {
        points,
        normals,
        colors,
        labels,
        scalars,
        viewpoint: cloud.viewpoint,
        pixel_of_point: None,
    })
}

/// The voxel grid of [`voxel_downsample`]: cubes of side `voxel_size_m` anchored at the
/// minimum corner of a bounding box, keyed x fastest, then y, then z.
#[derive(Debug, Clone, Copy)]
struct VoxelGrid {
    min: Point3<f64>,
    inv: f64,
    n: [u64; 3],
}

impl VoxelGrid {
    fn new(bb: &crate::Aabb, params: &VoxelParams) -> Result<Self, GeomError> {
        let inv = 1.0 / params.voxel_size_m;
        let extent = bb.max - bb.min;
        // Cells per axis; the product must stay inside i64 so packed keys cannot overflow.
        let dims = [
            (extent.x * inv).floor() + 1.0,
            (extent.y * inv).floor() + 1.0,
            (extent.z * inv).floor() + 1.0,
        ];
        let cells = dims[0] * dims[1] * dims[2];
        if !(cells.is_finite() && cells < i64::MAX as f64) {
            return Err(GeomError::InvalidParameter {
                name: "voxel_size_m",
                reason: format!(
                    "a {} m grid over {:.3} x {:.3} x {:.3} m has {cells:.3e} cells, more than i64 can index",
                    params.voxel_size_m, extent.x, extent.y, extent.z
                ),
            });
        }
        Ok(Self {
            min: bb.min,
            inv,
            n: [dims[0] as u64, dims[1] as u64, dims[2] as u64],
        })
    }

    /// The packed key of the voxel holding `p` (a finite point; points outside the box
    /// are clamped into its border voxels).
    fn key(&self, p: &Point3<f64>) -> u64 {
        let cell =
            |v: f64, lo: f64, n: u64| (((v - lo) * self.inv).floor().max(0.0) as u64).min(n - 1);
        let [nx, ny, nz] = self.n;
        let (ix, iy, iz) = (
            cell(p.x, self.min.x, nx),
            cell(p.y, self.min.y, ny),
            cell(p.z, self.min.z, nz),
        );
        ix + nx * (iy + ny * iz)
    }
}

/// The attributes of a chunk: normals, colors, labels, and the scalar fields' names and
/// kinds.
type ChunkFields = (bool, bool, bool, Vec<(String, crate::ScalarKind)>);

/// Grids of at most this many cells index their voxels' sums through a dense array (4
/// bytes a cell, 16 MiB at most), larger ones through a hash map.
const DENSE_SLOT_CELLS: u64 = 1 << 22;

/// Where a [`VoxelAccumulator`] finds the sums of a voxel key.
#[derive(Debug, Clone)]
enum VoxelSlots {
    /// One entry per cell (`u32::MAX`: not occupied).
    Dense(Vec<u32>),
    /// Occupied cells only.
    Sparse(std::collections::HashMap<u64, usize>),
}

/// The sums one voxel of a [`VoxelAccumulator`] keeps.
#[derive(Debug, Clone)]
struct VoxelSums {
    key: u64,
    n: u64,
    position: Vector3<f64>,
    normal: Vector3<f64>,
    color: [u64; 4],
    labels: Vec<u32>,
    scalars: Vec<f64>,
}

/// [`voxel_downsample`] over a cloud that arrives in chunks (a file too large to hold, read
/// part by part): the same grid (anchored at `bounds.min`, the bounding box of every
/// finite point of the whole cloud, found by a first pass) and the same reduction, summed
/// in arrival order, so the result equals `voxel_downsample` of the concatenated chunks
/// bit for bit. Memory grows with the occupied voxels, not with the points.
///
/// # Example
/// ```
/// use marr_geom::filters::{voxel_downsample, VoxelAccumulator, VoxelParams};
/// use marr_geom::{PointCloud, Point3};
/// let all = PointCloud::from_points(vec![
///     Point3::new(0.1, 0.1, 0.1), Point3::new(0.3, 0.3, 0.3), Point3::new(1.5, 0.2, 0.2)]);
/// let params = VoxelParams { voxel_size_m: 1.0, ..Default::default() };
/// let mut acc = VoxelAccumulator::new(&all.bounding_box().unwrap(), &params).unwrap();
/// acc.add(&PointCloud::from_points(all.points[..1].to_vec())).unwrap();
/// acc.add(&PointCloud::from_points(all.points[1..].to_vec())).unwrap();
/// assert_eq!(acc.finish(), voxel_downsample(&all, &params).unwrap());
/// ```
#[derive(Debug, Clone)]
pub struct VoxelAccumulator {
    grid: VoxelGrid,
    slot: VoxelSlots,
    sums: Vec<VoxelSums>,
    /// Which attributes the chunks carry (from the first chunk): normals, colors, labels,
    /// and the scalar fields' names and kinds.
    fields: Option<ChunkFields>,
    viewpoint: Option<crate::Isometry3<f64>>,
}

impl VoxelAccumulator {
    /// An empty accumulator over the grid of `bounds`.
    ///
    /// # Errors
    /// As [`voxel_downsample`]: a bad voxel size, or more cells than `i64` can index.
    pub fn new(bounds: &crate::Aabb, params: &VoxelParams) -> Result<Self, GeomError> {
        params.validate()?;
        let grid = VoxelGrid::new(bounds, params)?;
        let cells = grid.n[0] * grid.n[1] * grid.n[2];
        let slot = if cells <= DENSE_SLOT_CELLS {
            VoxelSlots::Dense(vec![u32::MAX; cells as usize])
        } else {
            VoxelSlots::Sparse(std::collections::HashMap::new())
        };
        Ok(Self {
            grid,
            slot,
            sums: Vec::new(),
            fields: None,
            viewpoint: None,
        })
    }

    /// Occupied voxels so far.
    pub fn voxels(&self) -> usize {
        self.sums.len()
    }

    /// Adds a chunk of the cloud (its finite points; points outside the bounds fall into
    /// the border voxels).
    ///
    /// # Errors
    /// [`GeomError::LengthMismatch`] for an inconsistent chunk, [`GeomError::InvalidParameter`]
    /// when a chunk carries other attributes than the first one did.
    pub fn add(&mut self, chunk: &PointCloud) -> Result<(), GeomError> {
        chunk.validate()?;
        let fields = (
            chunk.normals.is_some(),
            chunk.colors.is_some(),
            chunk.labels.is_some(),
            chunk
                .scalars
                .iter()
                .map(|f| (f.name.clone(), f.kind))
                .collect::<Vec<_>>(),
        );
        match &self.fields {
            None => {
                self.fields = Some(fields);
                self.viewpoint = chunk.viewpoint;
            }
            Some(f) if *f == fields => {}
            Some(_) => {
                return Err(GeomError::InvalidParameter {
                    name: "chunk",
                    reason: "a chunk carries other attributes than the first one".into(),
                })
            }
        }
        let n_scalars = chunk.scalars.len();
        // Points in voxel-key order (file order within a voxel, so the sums are those of
        // `voxel_downsample`): each voxel's slot is found once per chunk, and slots and
        // sums are visited in increasing order instead of at random (measured: 20 M random
        // points into 1 M voxels, 40 s visited in file order through a hash map).
        let mut keyed: Vec<(u64, u32)> = chunk
            .points
            .par_iter()
            .enumerate()
            .filter(|(_, p)| finite(p))
            .map(|(i, p)| (self.grid.key(p), i as u32))
            .collect();
        keyed.par_sort_unstable();
        let mut j = 0;
        while j < keyed.len() {
            let key = keyed[j].0;
            let mut e = j;
            while e < keyed.len() && keyed[e].0 == key {
                e += 1;
            }
            let k = self.slot_of(key, n_scalars);
            for &(_, i) in &keyed[j..e] {
                self.add_point(k, chunk, i as usize);
            }
            j = e;
        }
        Ok(())
    }

    /// The index into `sums` of voxel `key`, made when it is new.
    fn slot_of(&mut self, key: u64, n_scalars: usize) -> usize {
        let next = self.sums.len();
        let k = match &mut self.slot {
            VoxelSlots::Dense(v) => {
                let s = &mut v[key as usize];
                if *s == u32::MAX {
                    *s = next as u32;
                }
                *s as usize
            }
            VoxelSlots::Sparse(m) => *m.entry(key).or_insert(next),
        };
        if k == next {
            self.sums.push(VoxelSums {
                key,
                n: 0,
                position: Vector3::zeros(),
                normal: Vector3::zeros(),
                color: [0; 4],
                labels: Vec::new(),
                scalars: vec![0.0; n_scalars],
            });
        }
        k
    }

    /// Adds point `i` of `chunk` to the sums of slot `k`.
    fn add_point(&mut self, k: usize, chunk: &PointCloud, i: usize) {
        let p = &chunk.points[i];
        {
            let s = &mut self.sums[k];
            s.n += 1;
            s.position += p.coords;
            if let Some(ns) = &chunk.normals {
                if ns[i].iter().all(|c| c.is_finite()) {
                    s.normal += ns[i];
                }
            }
            if let Some(cs) = &chunk.colors {
                for (a, &c) in s.color.iter_mut().zip(cs[i].iter()) {
                    *a += c as u64;
                }
            }
            if let Some(ls) = &chunk.labels {
                s.labels.push(ls[i]);
            }
            for (a, f) in s.scalars.iter_mut().zip(&chunk.scalars) {
                *a += f.values[i];
            }
        }
    }

    /// The downsampled cloud, ordered by voxel key as [`voxel_downsample`]'s.
    pub fn finish(self) -> PointCloud {
        let mut order: Vec<(u64, usize)> = self
            .sums
            .iter()
            .enumerate()
            .map(|(k, s)| (s.key, k))
            .collect();
        order.sort_unstable();
        let (normals, colors, labels, scalar_fields) =
            self.fields.unwrap_or((false, false, false, Vec::new()));
        let sums = &self.sums;
        let at = |k: usize| &sums[order[k].1];
        let m = order.len();
        let points = (0..m)
            .map(|k| Point3::from(at(k).position / at(k).n as f64))
            .collect();
        let normals = normals.then(|| {
            (0..m)
                .map(|k| {
                    let s = at(k).normal;
                    let len = s.norm();
                    if len > 0.0 {
                        s / len
                    } else {
                        Vector3::repeat(f64::NAN)
                    }
                })
                .collect()
        });
        let colors = colors.then(|| (0..m).map(|k| mean_color(at(k).color, at(k).n)).collect());
        let labels = labels.then(|| {
            (0..m)
                .map(|k| {
                    let mut buf = at(k).labels.clone();
                    majority(&mut buf)
                })
                .collect()
        });
        let scalars = scalar_fields
            .into_iter()
            .enumerate()
            .map(|(j, (name, kind))| ScalarField {
                name,
                kind,
                values: (0..m).map(|k| at(k).scalars[j] / at(k).n as f64).collect(),
            })
            .collect();
        PointCloud {
            points,
            normals,
            colors,
            labels,
            scalars,
            viewpoint: self.viewpoint,
            pixel_of_point: None,
        }
    }
}

/// The mean of `n` colours from their per-channel sums, rounded half up.
fn mean_color(sums: [u64; 4], n: u64) -> Rgba {
    let mut out: Rgba = [0; 4];
    for (o, a) in out.iter_mut().zip(sums) {
        *o = ((a + n / 2) / n.max(1)).min(255) as u8;
    }
    out
}

/// The most frequent label of `buf` (ties to the smallest); `buf` is sorted in place.
fn majority(buf: &mut [u32]) -> u32 {
    buf.sort_unstable();
    let (mut best, mut best_n, mut j) = (buf.first().copied().unwrap_or(0), 0usize, 0usize);
    while j < buf.len() {
        let mut e = j;
        while e < buf.len() && buf[e] == buf[j] {
            e += 1;
        }
        if e - j > best_n {
            best_n = e - j;
            best = buf[j];
        }
        j = e;
    }
    best
}

/// Parameters of [`remove_statistical_outliers`] (PCL's defaults in its tutorial:
/// `setMeanK(50)`, `setStddevMulThresh(1.0)`; Open3D's example uses 20 and 2.0, the values
/// taken here).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutlierParams {
    /// Neighbours (excluding the point itself) whose mean distance is measured.
    pub k: usize,
    /// A point is kept if its mean distance is at most `mean + std_ratio * std` of all
    /// mean distances.
    pub std_ratio: f64,
}

impl Default for OutlierParams {
    fn default() -> Self {
        Self {
            k: 20,
            std_ratio: 2.0,
        }
    }
}

impl OutlierParams {
    /// Checks the parameters.
    ///
    /// # Errors
    /// [`GeomError::InvalidParameter`] for `k == 0` or a non-finite ratio.
    pub fn validate(&self) -> Result<(), GeomError> {
        if self.k == 0 {
            return Err(GeomError::InvalidParameter {
                name: "k",
                reason: "must be at least 1".into(),
            });
        }
        if !self.std_ratio.is_finite() {
            return Err(GeomError::InvalidParameter {
                name: "std_ratio",
                reason: format!("{} is not finite", self.std_ratio),
            });
        }
        Ok(())
    }
}

/// Output of the outlier filters.
#[derive(Debug, Clone, PartialEq)]
pub struct OutlierResult {
    /// The kept points with all their attributes, in input order.
    pub cloud: PointCloud,
    /// Indices (into the input) of the kept points, ascending.
    pub inliers: Vec<usize>,
    /// Per input point: mean distance to its `k` nearest neighbours (metres) for
    /// [`remove_statistical_outliers`], neighbour count within the radius for
    /// [`remove_radius_outliers`]; NaN for non-finite points.
    pub mean_distances: Vec<f64>,
    /// The distance threshold applied (metres; the neighbour-count minimum for the radius
    /// filter).
    pub threshold: f64,
}

/// Removes points whose mean distance to their `k` nearest neighbours is unusually large
/// (PCL's `StatisticalOutlierRemoval`: the point itself is excluded; the threshold is
/// `mean + std_ratio * std` with the sample standard deviation (n - 1) of the per-point
/// means; points with mean distance `<=` threshold are kept).
///
/// # Errors
/// [`GeomError::Empty`] if no point is finite, [`GeomError::InvalidParameter`] for bad
/// parameters, [`GeomError::LengthMismatch`] for an inconsistent cloud.
///
/// # Example
/// ```
/// use marr_geom::{filters::{remove_statistical_outliers, OutlierParams}, PointCloud, Point3};
/// let mut pts: Vec<_> = (0..100).map(|i| Point3::new((i % 10) as f64, (i / 10) as f64, 0.0)).collect();
/// pts.push(Point3::new(50.0, 50.0, 50.0));
/// let r = remove_statistical_outliers(&PointCloud::from_points(pts), &OutlierParams { k: 4, std_ratio: 1.0 }).unwrap();
/// assert_eq!(r.inliers.len(), 100);
/// ```
pub fn remove_statistical_outliers(
    cloud: &PointCloud,
    params: &OutlierParams,
) -> Result<OutlierResult, GeomError> {
    params.validate()?;
    cloud.validate()?;
    let index = KdIndex::build(&cloud.points)
        .map_err(|_| GeomError::Empty("remove_statistical_outliers: no finite point".into()))?;
    let k = params.k;
    let means: Vec<f64> = cloud
        .points
        .par_iter()
        .enumerate()
        .map_init(
            || Vec::<Neighbor>::with_capacity(k + 1),
            |buf, (i, p)| {
                if !finite(p) {
                    return f64::NAN;
                }
                index.knn_into(p, k + 1, buf);
                // Skip the point itself (or, for duplicates, one zero-distance neighbour,
                // which is the same thing distance-wise).
                let pos = buf.iter().position(|n| n.index == i).unwrap_or(0);
                let (sum, cnt) = buf
                    .iter()
                    .enumerate()
                    .filter(|&(j, _)| j != pos)
                    .take(k)
                    .fold((0.0, 0usize), |(s, c), (_, n)| {
                        (s + n.dist_sq.sqrt(), c + 1)
                    });
                if cnt == 0 {
                    f64::NAN
                } else {
                    sum / cnt as f64
                }
            },
        )
        .collect();
    // Global statistics over the finite means (sequential: order-independent result).
    let (mut s, mut ss, mut n) = (0.0f64, 0.0f64, 0usize);
    for &m in means.iter().filter(|m| !m.is_nan()) {
        s += m;
        ss += m * m;
        n += 1;
    }
    let threshold = if n == 0 {
        f64::NAN
    } else {
        let mean = s / n as f64;
        let var = if n > 1 {
            ((ss - s * s / n as f64) / (n as f64 - 1.0)).max(0.0)
        } else {
            0.0
        };
        mean + params.std_ratio * var.sqrt()
    };
    let inliers: Vec<usize> = if n == 0 {
        // A single finite point has no neighbour: keep it.
        cloud.finite_indices()
    } else {
        (0..means.len())
            .filter(|&i| means[i] <= threshold)
            .collect()
    };
    Ok(OutlierResult {
        cloud: cloud.select(&inliers),
        inliers,
        mean_distances: means,
        threshold,
    })
}

/// Parameters of [`remove_radius_outliers`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RadiusOutlierParams {
    /// Search radius (metres, > 0).
    pub radius_m: f64,
    /// Minimum number of other points within the radius for a point to be kept.
    pub min_neighbors: usize,
}

impl Default for RadiusOutlierParams {
    /// 5 cm and 2 neighbours (Open3D's tutorial values are 5 cm and 16 points on a
    /// downsampled room scan; choose for your density).
    fn default() -> Self {
        Self {
            radius_m: 0.05,
            min_neighbors: 2,
        }
    }
}

/// Removes points with fewer than `min_neighbors` other points within `radius_m` (PCL's
/// `RadiusOutlierRemoval`, Open3D's `remove_radius_outlier`). `mean_distances` holds the
/// neighbour counts (self excluded) as `f64`.
///
/// # Errors
/// [`GeomError::Empty`] if no point is finite, [`GeomError::InvalidParameter`] for a bad
/// radius, [`GeomError::LengthMismatch`] for an inconsistent cloud.
pub fn remove_radius_outliers(
    cloud: &PointCloud,
    params: &RadiusOutlierParams,
) -> Result<OutlierResult, GeomError> {
    if !(params.radius_m.is_finite() && params.radius_m > 0.0) {
        return Err(GeomError::InvalidParameter {
            name: "radius_m",
            reason: format!("{} is not a positive finite radius", params.radius_m),
        });
    }
    cloud.validate()?;
    let index = KdIndex::build(&cloud.points)
        .map_err(|_| GeomError::Empty("remove_radius_outliers: no finite point".into()))?;
    let counts: Vec<f64> = cloud
        .points
        .par_iter()
        .map_init(Vec::<Neighbor>::new, |buf, p| {
            if !finite(p) {
                return f64::NAN;
            }
            index.radius_into(p, params.radius_m, buf);
            buf.len().saturating_sub(1) as f64
        })
        .collect();
    let inliers: Vec<usize> = (0..counts.len())
        .filter(|&i| !counts[i].is_nan() && counts[i] >= params.min_neighbors as f64)
        .collect();
    Ok(OutlierResult {
        cloud: cloud.select(&inliers),
        inliers,
        mean_distances: counts,
        threshold: params.min_neighbors as f64,
    })
}
