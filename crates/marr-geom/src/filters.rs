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
    if cloud.len() > u32::MAX as usize {
        return Err(GeomError::InvalidParameter {
            name: "cloud",
            reason: format!(
                "{} points exceed the 2^32 limit of voxel_downsample",
                cloud.len()
            ),
        });
    }
    let (nx, ny, nz) = (dims[0] as u64, dims[1] as u64, dims[2] as u64);
    let cell = |v: f64, lo: f64, n: u64| (((v - lo) * inv).floor().max(0.0) as u64).min(n - 1);
    let mut keyed: Vec<(u64, u32)> = cloud
        .points
        .par_iter()
        .enumerate()
        .filter(|(_, p)| finite(p))
        .map(|(i, p)| {
            let (ix, iy, iz) = (
                cell(p.x, bb.min.x, nx),
                cell(p.y, bb.min.y, ny),
                cell(p.z, bb.min.z, nz),
            );
            (ix + nx * (iy + ny * iz), i as u32)
        })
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
                let n = run.len() as u64;
                let mut out: Rgba = [0; 4];
                for (o, a) in out.iter_mut().zip(acc) {
                    *o = ((a + n / 2) / n).min(255) as u8;
                }
                out
            })
            .collect()
    });
    let labels = cloud.labels.as_ref().map(|ls| {
        runs.par_iter()
            .map_init(Vec::new, |buf: &mut Vec<u32>, run| {
                buf.clear();
                buf.extend(run.iter().map(|&(_, i)| ls[i as usize]));
                buf.sort_unstable();
                let (mut best, mut best_n, mut j) = (buf[0], 0usize, 0usize);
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
