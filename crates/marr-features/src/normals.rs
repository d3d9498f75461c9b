//! Surface normals of clouds and range images: PCA (total least squares) and robust MCD
//! tangent planes, oriented toward the sensor or by MST propagation.
//!
//! # Algorithm
//! For every point the neighbourhood ([`Neighborhood`]: k-NN, radius, or both) gives a 3x3
//! covariance, accumulated in `f64` on offsets from the query point (no cancellation), and
//! decomposed by the closed-form solver of [`crate::eigen`]. The normal is the eigenvector of
//! the smallest eigenvalue; the *surface variation* `λ0 / (λ0 + λ1 + λ2)` (M. Pauly, M. Gross,
//! L. Kobbelt, *Efficient simplification of point-sampled surfaces*, 2002, §3.3; PCL calls it
//! `curvature`) is returned beside it. [`TangentEstimator::Mcd`] replaces the covariance of
//! all neighbours by the minimum-covariance-determinant one (Koivunen and Vezien, *Machine
//! Vision Tools for CAGD*, §3.3 eq. 3; see [`McdParams`]), which ignores up to half of the
//! neighbours when they belong to another surface or are gross outliers.
//!
//! The sign is never left to the eigen-solver: [`Orientation`] (default
//! [`Orientation::Auto`]: toward `cloud.viewpoint` when known, else Hoppe-style propagation,
//! see [`crate::orient`]).
//!
//! # Performance
//! Points are processed in Morton (z-curve) order with `rayon`, one reusable scratch per
//! worker (`for_each_init`), no heap allocation per point in the PCA path. k-NN queries use
//! an exact cell-grid search (`normals/grid.rs`: queries of one cell share their 3x3x3
//! candidate list; a result is used only when provably exact, else the k-d tree of
//! `marr_geom::neighbors::KdIndex` answers). Radius neighbourhoods use the k-d tree.
//! Measured (`benches/normals.rs`, 1M-point wavy sheet, k = 20, PCA + viewpoint, 2 cores):
//! 0.76 s on a lightly loaded machine (1.7 s with the k-d tree alone).

mod grid;
mod mcd;

use crate::eigen::Eigen3;
use crate::orient::{
    face_sensor, orient_by_propagation, orient_toward_viewpoint, PropagationParams,
    PropagationReport,
};
use crate::FeatureError;
use grid::{knn_grid, spread, CellGrid, GridIndex, GridScratch};
use marr_geom::neighbors::{window_into, KdIndex, Neighbor};
use marr_geom::{PointCloud, RangeImage};
use mcd::{mcd_fit, McdConfig, McdScratch, Moments, SplitMix64};
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

/// Which points make up the neighbourhood of a point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Neighborhood {
    /// The `k` nearest points, the point itself included (PCL's `setKSearch`).
    Knn(usize),
    /// All points within this radius (metres), the point itself included (`setRadiusSearch`).
    Radius(f64),
    /// The `k` nearest points that also lie within `radius` metres (Open3D's
    /// `KDTreeSearchParamHybrid`).
    KnnRadius {
        /// Maximum number of neighbours.
        k: usize,
        /// Maximum distance (metres).
        radius: f64,
    },
}

/// Parameters of the MCD tangent-plane search (see the `mcd` module docs in the source).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct McdParams {
    /// Fraction of the `N` neighbours kept: `h = floor(N * h_fraction) + 1`. The paper's
    /// value is 0.5 (`h = floor(N/2) + 1`, maximal breakdown point); must be in `[0.5, 1)`.
    pub h_fraction: f64,
    /// Random elemental (4-point) starts per neighbourhood (default 16; with 30% outliers
    /// the chance that no start is clean is `(1 - 0.7^4)^16 ≈ 1 %`, and C-steps usually
    /// recover from contaminated starts too).
    pub starts: usize,
    /// Best candidates iterated to convergence (FAST-MCD keeps 10 of 500; default 3, at most 8).
    pub keep: usize,
    /// Maximum C-steps per kept candidate (default 20; convergence usually takes 2-5).
    pub max_c_steps: usize,
    /// Seed of the random starts; each point derives its own stream from `(seed, index)`.
    pub seed: u64,
}

impl Default for McdParams {
    fn default() -> Self {
        Self {
            h_fraction: 0.5,
            starts: 16,
            keep: 3,
            max_c_steps: 20,
            seed: 0,
        }
    }
}

impl McdParams {
    /// Checks the parameters.
    ///
    /// # Errors
    /// [`FeatureError::InvalidParameter`] naming the offending field.
    pub fn validate(&self) -> Result<(), FeatureError> {
        if !(0.5..1.0).contains(&self.h_fraction) {
            return Err(FeatureError::InvalidParameter {
                name: "h_fraction",
                reason: format!("{} is outside [0.5, 1)", self.h_fraction),
            });
        }
        if self.starts == 0 || self.keep == 0 || self.keep > 8 || self.max_c_steps == 0 {
            return Err(FeatureError::InvalidParameter {
                name: "starts/keep/max_c_steps",
                reason: format!(
                    "need starts >= 1, 1 <= keep <= 8, max_c_steps >= 1 (got {}, {}, {})",
                    self.starts, self.keep, self.max_c_steps
                ),
            });
        }
        Ok(())
    }

    fn config(&self) -> McdConfig {
        McdConfig {
            h_fraction: self.h_fraction,
            starts: self.starts,
            keep: self.keep,
            max_c_steps: self.max_c_steps,
        }
    }
}

/// How the tangent plane of a neighbourhood is estimated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TangentEstimator {
    /// Principal component analysis of all neighbours (least squares; PCL, Open3D).
    Pca,
    /// Minimum covariance determinant over `h` of the `N` neighbours (robust).
    Mcd(McdParams),
}

/// How the sign of each normal is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Orientation {
    /// Toward `cloud.viewpoint` when the cloud has one, else [`Orientation::Propagate`] with
    /// the default [`PropagationParams`].
    Auto,
    /// Toward this point (same frame as the cloud): `n · (viewpoint - p) >= 0`.
    Viewpoint(Point3<f64>),
    /// Toward the sensor origin of `cloud.viewpoint` (an error if the cloud has none).
    SensorOfCloud,
    /// Consistent minimum-spanning-tree propagation over a `k`-NN graph ([`crate::orient`]).
    Propagate {
        /// Neighbours per point in the propagation graph.
        k: usize,
    },
}

/// Parameters of [`estimate_normals`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalParams {
    /// Neighbourhood of each point (default 20 nearest, as in PCL's and Open3D's examples).
    pub neighborhood: Neighborhood,
    /// Tangent-plane estimator (default PCA).
    pub estimator: TangentEstimator,
    /// Sign rule (default [`Orientation::Auto`]).
    pub orientation: Orientation,
}

impl Default for NormalParams {
    fn default() -> Self {
        Self {
            neighborhood: Neighborhood::Knn(20),
            estimator: TangentEstimator::Pca,
            orientation: Orientation::Auto,
        }
    }
}

fn check_radius(r: f64) -> Result<(), FeatureError> {
    if r.is_finite() && r > 0.0 {
        Ok(())
    } else {
        Err(FeatureError::InvalidParameter {
            name: "radius",
            reason: format!("{r} m is not a positive finite radius"),
        })
    }
}

fn check_k(k: usize) -> Result<(), FeatureError> {
    if k >= 3 {
        Ok(())
    } else {
        Err(FeatureError::InvalidParameter {
            name: "k",
            reason: format!("a plane needs k >= 3, got {k}"),
        })
    }
}

impl NormalParams {
    /// Checks the parameters.
    ///
    /// # Errors
    /// [`FeatureError::InvalidParameter`] for `k < 3`, a non-positive radius, bad MCD
    /// parameters or a zero propagation `k`.
    pub fn validate(&self) -> Result<(), FeatureError> {
        match self.neighborhood {
            Neighborhood::Knn(k) => check_k(k)?,
            Neighborhood::Radius(r) => check_radius(r)?,
            Neighborhood::KnnRadius { k, radius } => {
                check_k(k)?;
                check_radius(radius)?;
            }
        }
        if let TangentEstimator::Mcd(m) = &self.estimator {
            m.validate()?;
        }
        match self.orientation {
            Orientation::Propagate { k } => PropagationParams { k }.validate()?,
            Orientation::Viewpoint(p) if !(p.coords.iter().all(|c| c.is_finite())) => {
                return Err(FeatureError::InvalidParameter {
                    name: "orientation",
                    reason: "viewpoint is not finite".into(),
                })
            }
            _ => {}
        }
        Ok(())
    }
}

/// Which sign rule [`estimate_normals`] applied.
#[derive(Debug, Clone, PartialEq)]
pub enum OrientationUsed {
    /// Normals face this point.
    Viewpoint(Point3<f64>),
    /// Normals were propagated over a spanning tree.
    Propagated(PropagationReport),
}

/// Output of [`estimate_normals`]: one entry per input point.
#[derive(Debug, Clone, PartialEq)]
pub struct NormalResult {
    /// Unit normals; NaN where the point is not finite, has fewer than 3 neighbours, or its
    /// neighbours are degenerate (coincident or collinear).
    pub normals: Vec<Vector3<f64>>,
    /// Surface variation `λ0 / (λ0 + λ1 + λ2)` in `[0, 1/3]` (PCL's `curvature`); NaN
    /// where the normal is NaN.
    pub surface_variation: Vec<f64>,
    /// Neighbours used per point (the point included; `h` for MCD).
    pub neighbor_counts: Vec<u32>,
    /// Number of points that received a normal.
    pub estimated: usize,
    /// The sign rule that was applied.
    pub orientation_used: OrientationUsed,
}

/// A plane fitted by PCA: the result of [`fit_plane_pca`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaneFit {
    /// Mean of the points (metres).
    pub centroid: Point3<f64>,
    /// Unit normal (smallest eigenvector of the covariance; sign arbitrary).
    pub normal: Vector3<f64>,
    /// Eigenvalues of the 1/n-normalised covariance, ascending (m²).
    pub eigenvalues: [f64; 3],
    /// `λ0 / (λ0 + λ1 + λ2)`.
    pub surface_variation: f64,
}

/// Least-squares (PCA) plane through the finite points of `points`; `None` if fewer than 3
/// are finite or they are coincident/collinear.
///
/// # Example
/// ```
/// use marr_features::normals::fit_plane_pca;
/// use nalgebra::Point3;
/// let pts = [Point3::new(0.0, 0.0, 1.0), Point3::new(1.0, 0.0, 1.0), Point3::new(0.0, 1.0, 1.0)];
/// let f = fit_plane_pca(&pts).unwrap();
/// assert!((f.normal.z.abs() - 1.0).abs() < 1e-12 && f.surface_variation < 1e-12);
/// ```
pub fn fit_plane_pca(points: &[Point3<f64>]) -> Option<PlaneFit> {
    let origin = points.iter().find(|p| finite(p))?;
    let mut m = Moments::default();
    for p in points.iter().filter(|p| finite(p)) {
        m.add(&(p - origin));
    }
    if m.n < 3 {
        return None;
    }
    let (mean, eig) = m.finish();
    let sv = surface_variation(&eig)?;
    Some(PlaneFit {
        centroid: origin + mean,
        normal: eig.vectors[0],
        eigenvalues: eig.values,
        surface_variation: sv,
    })
}

/// Indices of the finite points of `points` in Morton (z-order) curve order over the cube
/// over their bounding box (21 bits per axis; ties by index): an order in which consecutive
/// points are near in space, so that neighbourhood queries made in it share tree nodes and
/// cache lines (about 3x faster than input order on million-point clouds, [`estimate_normals`]).
///
/// # Example
/// ```
/// use marr_features::normals::morton_sorted_indices;
/// use marr_geom::Point3;
/// let pts = vec![Point3::new(1.0, 1.0, 1.0), Point3::new(0.0, 0.0, 0.0), Point3::new(f64::NAN, 0.0, 0.0)];
/// assert_eq!(morton_sorted_indices(&pts), vec![1, 0]);
/// ```
pub fn morton_sorted_indices(points: &[Point3<f64>]) -> Vec<u32> {
    morton_order(points).0
}

/// Indices of the finite points of `points` sorted along a Morton (z-order) curve over
/// the cube over their bounding box (21 bits per axis), ties by index; with the box corner
/// and the quantisation scale (cells per metre) used.
fn morton_order(points: &[Point3<f64>]) -> (Vec<u32>, Vector3<f64>, f64) {
    let (mut lo, mut hi) = (
        Vector3::repeat(f64::INFINITY),
        Vector3::repeat(f64::NEG_INFINITY),
    );
    for p in points.iter().filter(|p| finite(p)) {
        lo = lo.inf(&p.coords);
        hi = hi.sup(&p.coords);
    }
    // One scale for all axes (a cube over the box): per-axis scaling would blow up the thin
    // axis of a sheet-like cloud and destroy the locality the order is for.
    let ext = (hi - lo).max();
    let scale = if ext > 0.0 { 2_097_151.0 / ext } else { 0.0 };
    let mut keyed: Vec<(u64, u32)> = points
        .par_iter()
        .enumerate()
        .filter(|(_, p)| finite(p))
        .map(|(i, p)| {
            let d = (p.coords - lo) * scale;
            let key = spread(d.x as u64) | spread(d.y as u64) << 1 | spread(d.z as u64) << 2;
            (key, i as u32)
        })
        .collect();
    keyed.par_sort_unstable();
    (keyed.into_iter().map(|(_, i)| i).collect(), lo, scale)
}

#[inline]
fn finite(p: &Point3<f64>) -> bool {
    p.x.is_finite() && p.y.is_finite() && p.z.is_finite()
}

/// Surface variation, or `None` when the covariance is degenerate (coincident or collinear
/// points: the plane is undefined).
#[inline]
fn surface_variation(e: &Eigen3) -> Option<f64> {
    let l = [
        e.values[0].max(0.0),
        e.values[1].max(0.0),
        e.values[2].max(0.0),
    ];
    let sum = l[0] + l[1] + l[2];
    if sum.is_nan()
        || sum <= 0.0
        || l[1] <= 1e-14 * l[2]
        || !e.vectors[0].iter().all(|c| c.is_finite())
    {
        return None;
    }
    Some(l[0] / sum)
}

/// Per-worker scratch: neighbour list, centred coordinates, MCD buffers.
#[derive(Debug, Default)]
struct Scratch {
    nb: Vec<Neighbor>,
    pix: Vec<usize>,
    offsets: Vec<Vector3<f64>>,
    mcd: McdScratch,
    grid: GridScratch,
}

/// Whether k-NN queries may use the cell grid (tests switch it off with
/// `MARR_NORMALS_KDTREE_ONLY=1` to compare both paths).
fn use_grid() -> bool {
    std::env::var_os("MARR_NORMALS_KDTREE_ONLY").is_none()
}

/// The cell grid for exact k-NN: cell edge = median k-th neighbour distance of up to 256
/// evenly spaced points (k-d tree), rounded up to the Morton quantisation.
fn knn_cell_grid(
    tree: &KdIndex,
    sorted: &[Point3<f64>],
    lo: Vector3<f64>,
    scale: f64,
    k: usize,
) -> Option<GridIndex> {
    if sorted.len() < 1000 {
        return None; // the k-d tree alone is as fast
    }
    let step = (sorted.len() / 256).max(1);
    let mut buf = Vec::with_capacity(k);
    let mut kth: Vec<f64> = sorted
        .iter()
        .step_by(step)
        .map(|q| {
            tree.knn_into(q, k, &mut buf);
            buf.last().map_or(0.0, |n| n.dist_sq.sqrt())
        })
        .collect();
    kth.sort_by(f64::total_cmp);
    let r = kth[kth.len() / 2];
    let grid = CellGrid::new(lo, scale, r)?;
    Some(GridIndex::build(grid, sorted))
}

/// The `k` nearest neighbours of every point (itself excluded; all points finite), flat in
/// input order (`k` slots per point, neighbours ordered by index, not by distance),
/// `u32::MAX` in missing slots: the graph of [`crate::orient`] and of
/// `marr_segment::cloud`. Queries run in Morton order over the exact cell grid, as
/// [`estimate_normals`] does (on 1M points 5x faster than k-d tree queries in input order).
///
/// # Errors
/// [`FeatureError::Geom`] when the k-d tree cannot be built (no finite point).
///
/// # Example
/// ```
/// use marr_features::normals::knn_graph;
/// use marr_geom::Point3;
/// let pts: Vec<_> = (0..5).map(|i| Point3::new(i as f64, 0.0, 0.0)).collect();
/// let g = knn_graph(&pts, 2).unwrap();
/// assert_eq!(&g[4..6], &[1, 3]); // the neighbours of point 2
/// ```
pub fn knn_graph(points: &[Point3<f64>], k: usize) -> Result<Vec<u32>, FeatureError> {
    let n = points.len();
    let mut out = vec![u32::MAX; n * k];
    if k == 0 || n == 0 {
        return Ok(out);
    }
    let (order, lo, scale) = morton_order(points);
    let sorted: Vec<Point3<f64>> = order.iter().map(|&i| points[i as usize]).collect();
    let tree = KdIndex::build(&sorted)?;
    let grid = if use_grid() {
        knn_cell_grid(&tree, &sorted, lo, scale, k + 1)
    } else {
        None
    };
    let mut rows = vec![u32::MAX; n * k];
    rows.par_chunks_mut(k)
        .enumerate()
        .with_min_len(256)
        .for_each_init(
            || {
                (
                    GridScratch::default(),
                    Vec::<Neighbor>::with_capacity(k + 1),
                )
            },
            |(gs, buf), (si, row)| {
                match &grid {
                    Some(g) => knn_grid(g, &tree, &sorted, si, k + 1, gs, buf),
                    None => tree.knn_into(&sorted[si], k + 1, buf),
                }
                let mut w = 0;
                for nb in buf.iter() {
                    if nb.index != si && w < k {
                        row[w] = order[nb.index];
                        w += 1;
                    }
                }
            },
        );
    for (si, row) in rows.chunks(k).enumerate() {
        let i = order[si] as usize;
        out[i * k..(i + 1) * k].copy_from_slice(row);
    }
    Ok(out)
}

/// Tangent plane of the offsets `s.offsets` (from the query point): normal, surface
/// variation, count used.
#[inline]
fn tangent(
    s: &mut Scratch,
    estimator: &TangentEstimator,
    index: usize,
) -> Option<(Vector3<f64>, f64, u32)> {
    if s.offsets.len() < 3 {
        return None;
    }
    match estimator {
        TangentEstimator::Pca => {
            let mut m = Moments::default();
            for d in &s.offsets {
                m.add(d);
            }
            let (_, e) = m.finish();
            surface_variation(&e).map(|sv| (e.vectors[0], sv, m.n as u32))
        }
        TangentEstimator::Mcd(p) => {
            let mut rng = SplitMix64::for_point(p.seed, index as u64);
            let f = mcd_fit(&s.offsets, &p.config(), &mut rng, &mut s.mcd);
            surface_variation(&f.eig).map(|sv| (f.eig.vectors[0], sv, f.h as u32))
        }
    }
}

const NAN3: Vector3<f64> = Vector3::new(f64::NAN, f64::NAN, f64::NAN);

/// Estimates a unit normal and the surface variation at every point of `cloud`.
///
/// Non-finite points get NaN and are never anyone's neighbour. The neighbourhood of a
/// point includes the point itself.
///
/// # Errors
/// [`FeatureError::InvalidParameter`] (see [`NormalParams::validate`], or
/// [`Orientation::SensorOfCloud`] on a cloud without viewpoint),
/// [`FeatureError::NotEnoughPoints`] if fewer than 3 points are finite,
/// [`FeatureError::Geom`] if the cloud's attribute arrays are inconsistent.
///
/// # Example
/// ```
/// use marr_features::normals::{estimate_normals, NormalParams, Orientation};
/// use marr_geom::{PointCloud, Point3};
/// let pts = (0..100).map(|i| Point3::new((i % 10) as f64, (i / 10) as f64, 2.0)).collect();
/// let cloud = PointCloud::from_points(pts);
/// let params = NormalParams { orientation: Orientation::Viewpoint(Point3::origin()), ..Default::default() };
/// let r = estimate_normals(&cloud, &params).unwrap();
/// assert!(r.normals.iter().all(|n| (n.z + 1.0).abs() < 1e-9)); // facing the origin
/// ```
pub fn estimate_normals(
    cloud: &PointCloud,
    params: &NormalParams,
) -> Result<NormalResult, FeatureError> {
    params.validate()?;
    cloud.validate()?;
    let finite_count = cloud.points.iter().filter(|p| finite(p)).count();
    if finite_count < 3 {
        return Err(FeatureError::NotEnoughPoints {
            what: "normal estimation",
            need: 3,
            got: finite_count,
        });
    }
    let viewpoint = match params.orientation {
        Orientation::Viewpoint(p) => Some(p),
        Orientation::SensorOfCloud => match &cloud.viewpoint {
            Some(vp) => Some(Point3::from(vp.translation.vector)),
            None => {
                return Err(FeatureError::InvalidParameter {
                    name: "orientation",
                    reason: "SensorOfCloud needs a cloud with a viewpoint".into(),
                })
            }
        },
        Orientation::Auto => cloud
            .viewpoint
            .map(|vp| Point3::from(vp.translation.vector)),
        Orientation::Propagate { .. } => None,
    };
    // Work in Morton (z-curve) order: consecutive queries then share tree nodes and
    // neighbour points in cache (about 3x faster on million-point clouds than input order).
    // The order only changes which thread computes what, never a result.
    let (order, lo, scale) = morton_order(&cloud.points);
    let sorted: Vec<Point3<f64>> = order.iter().map(|&i| cloud.points[i as usize]).collect();
    let index = KdIndex::build(&sorted)?;
    let m = sorted.len();
    let mut out = vec![(NAN3, f64::NAN, 0u32); m];
    let nbh = params.neighborhood;
    let estimator = params.estimator;
    let order_ref = &order;
    let sorted_ref = &sorted;
    let grid = match nbh {
        Neighborhood::Knn(k) if use_grid() => knn_cell_grid(&index, &sorted, lo, scale, k),
        _ => None,
    };
    let grid_ref = grid.as_ref();
    out.par_iter_mut()
        .enumerate()
        .with_min_len(256)
        .for_each_init(Scratch::default, |s, (si, o)| {
            let q = sorted_ref[si];
            match (nbh, grid_ref) {
                (Neighborhood::Knn(k), Some(g)) => {
                    knn_grid(g, &index, sorted_ref, si, k, &mut s.grid, &mut s.nb)
                }
                (Neighborhood::Knn(k), None) => index.knn_into(&q, k, &mut s.nb),
                (Neighborhood::Radius(r), _) => index.radius_into(&q, r, &mut s.nb),
                (Neighborhood::KnnRadius { k, radius }, _) => {
                    index.knn_into(&q, k, &mut s.nb);
                    let r_sq = radius * radius;
                    s.nb.retain(|nb| nb.dist_sq <= r_sq);
                }
            }
            s.offsets.clear();
            s.offsets
                .extend(s.nb.iter().map(|nb| sorted_ref[nb.index] - q));
            // The MCD stream is keyed by the original index: results do not depend on the order.
            if let Some(t) = tangent(s, &estimator, order_ref[si] as usize) {
                *o = t;
            }
        });
    let n = cloud.len();
    let points = &cloud.points;
    let mut normals = vec![NAN3; n];
    let mut sv = vec![f64::NAN; n];
    let mut counts = vec![0u32; n];
    for (&i, &(nv, v, c)) in order.iter().zip(&out) {
        normals[i as usize] = nv;
        sv[i as usize] = v;
        counts[i as usize] = c;
    }
    drop(out);
    let estimated = sv.iter().filter(|v| !v.is_nan()).count();
    let orientation_used =
        match (viewpoint, params.orientation) {
            (Some(vp), _) => {
                orient_toward_viewpoint(points, &mut normals, &vp);
                OrientationUsed::Viewpoint(vp)
            }
            (None, Orientation::Propagate { k }) => OrientationUsed::Propagated(
                orient_by_propagation(points, &mut normals, &PropagationParams { k })?,
            ),
            (None, _) => OrientationUsed::Propagated(orient_by_propagation(
                points,
                &mut normals,
                &PropagationParams::default(),
            )?),
        };
    Ok(NormalResult {
        normals,
        surface_variation: sv,
        neighbor_counts: counts,
        estimated,
        orientation_used,
    })
}

/// Parameters of [`estimate_normals_range_image`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeNormalParams {
    /// Half size of the square pixel window: 2 gives 5x5 (default).
    pub half_window: usize,
    /// A neighbour is used only if its depth differs from the centre's by at most
    /// `max_depth_jump_m + max_relative_depth_jump * depth` (metres; default 0.01 m).
    pub max_depth_jump_m: f64,
    /// Relative part of the depth-jump threshold (default 0.02, PCL's
    /// `max_depth_change_factor` of integral-image normals).
    pub max_relative_depth_jump: f64,
    /// Tangent-plane estimator (default PCA).
    pub estimator: TangentEstimator,
}

impl Default for RangeNormalParams {
    fn default() -> Self {
        Self {
            half_window: 2,
            max_depth_jump_m: 0.01,
            max_relative_depth_jump: 0.02,
            estimator: TangentEstimator::Pca,
        }
    }
}

impl RangeNormalParams {
    /// Checks the parameters.
    ///
    /// # Errors
    /// [`FeatureError::InvalidParameter`] for a zero window or negative / non-finite
    /// thresholds, or bad MCD parameters.
    pub fn validate(&self) -> Result<(), FeatureError> {
        if self.half_window == 0 || self.half_window > 64 {
            return Err(FeatureError::InvalidParameter {
                name: "half_window",
                reason: format!("{} is outside 1..=64", self.half_window),
            });
        }
        for (name, v) in [
            ("max_depth_jump_m", self.max_depth_jump_m),
            ("max_relative_depth_jump", self.max_relative_depth_jump),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(FeatureError::InvalidParameter {
                    name,
                    reason: format!("{v} is not >= 0"),
                });
            }
        }
        if let TangentEstimator::Mcd(m) = &self.estimator {
            m.validate()?;
        }
        Ok(())
    }
}

/// Output of [`estimate_normals_range_image`]: one entry per pixel, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct RangeNormalResult {
    /// Unit normals in the sensor frame, facing the sensor; NaN at invalid pixels and where
    /// fewer than 3 window pixels pass the depth-jump test.
    pub normals: Vec<Vector3<f64>>,
    /// Surface variation `λ0 / (λ0 + λ1 + λ2)`; NaN where the normal is NaN.
    pub surface_variation: Vec<f64>,
    /// Window pixels used per pixel (centre included; `h` for MCD).
    pub neighbor_counts: Vec<u32>,
    /// Number of pixels that received a normal.
    pub estimated: usize,
}

/// Estimates per-pixel normals of a range image from square windows of its grid (no tree),
/// skipping neighbours across depth discontinuities.
///
/// Normals face the sensor: for pinhole and scanner models the sensor sits at the origin of
/// the sensor frame (`n · p <= 0`); for an orthographic model the rays run along +z
/// (`n_z <= 0`).
///
/// # Errors
/// [`FeatureError::InvalidParameter`] (see [`RangeNormalParams::validate`]),
/// [`FeatureError::Geom`] if the image's arrays are inconsistent.
///
/// # Example
/// ```
/// use marr_features::normals::{estimate_normals_range_image, RangeNormalParams};
/// use marr_geom::{RangeImage, SensorModel, PinholeIntrinsics};
/// let k = PinholeIntrinsics { fx: 100.0, fy: 100.0, cx: 10.0, cy: 10.0 };
/// let img = RangeImage::from_depth(20, 20, &[2.0; 400], SensorModel::Pinhole(k)).unwrap();
/// let r = estimate_normals_range_image(&img, &RangeNormalParams::default()).unwrap();
/// assert!((r.normals[210].z + 1.0).abs() < 1e-9); // the wall z = 2 faces the camera
/// ```
pub fn estimate_normals_range_image(
    img: &RangeImage,
    params: &RangeNormalParams,
) -> Result<RangeNormalResult, FeatureError> {
    params.validate()?;
    img.validate()?;
    let n = img.len();
    let mut normals = vec![NAN3; n];
    let mut sv = vec![f64::NAN; n];
    let mut counts = vec![0u32; n];
    let half = params.half_window;
    let estimator = params.estimator;
    normals
        .par_iter_mut()
        .zip(sv.par_iter_mut())
        .zip(counts.par_iter_mut())
        .enumerate()
        .with_min_len(256)
        .for_each_init(Scratch::default, |s, (i, ((n_out, sv_out), c_out))| {
            if !img.valid[i] {
                return;
            }
            let q = img.points[i];
            let (row, col) = (i / img.width, i % img.width);
            let jump = params.max_depth_jump_m + params.max_relative_depth_jump * q.z.abs();
            window_into(img, row, col, half, &mut s.pix);
            s.offsets.clear();
            for &j in &s.pix {
                let p = img.points[j];
                if (p.z - q.z).abs() <= jump {
                    s.offsets.push(p - q);
                }
            }
            if let Some((mut nv, v, c)) = tangent(s, &estimator, i) {
                face_sensor(&mut nv, &q, &img.sensor);
                *n_out = nv;
                *sv_out = v;
                *c_out = c;
            }
        });
    let estimated = sv.iter().filter(|v| !v.is_nan()).count();
    Ok(RangeNormalResult {
        normals,
        surface_variation: sv,
        neighbor_counts: counts,
        estimated,
    })
}
