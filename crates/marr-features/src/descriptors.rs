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
//! The neighbourhood of every point is searched once (k-d tree over the valid points) and kept
//! in a flat per-chunk list; both passes run in parallel with `rayon` without per-point
//! allocation. Written by hand: no maintained Rust crate computes FPFH.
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
    let mut d = p2 - p1;
    let len = d.norm();
    if len == 0.0 {
        return None;
    }
    let a1 = n1.dot(&d) / len;
    let a2 = n2.dot(&d) / len;
    // Open3D compares acos(|a1|) > acos(|a2|), which is |a1| < |a2| on [0, 1].
    let (u, m, phi) = if a1.abs() <= 1.0 && a2.abs() <= 1.0 && a1.abs() < a2.abs() {
        d = -d;
        (n2, n1, -a2)
    } else {
        (n1, n2, a1)
    };
    let v = d.cross(u);
    let vn = v.norm();
    if vn == 0.0 {
        return None;
    }
    let v = v / vn;
    let w = u.cross(&v);
    let alpha = v.dot(m);
    let theta = w.dot(m).atan2(u.dot(m));
    Some([theta, alpha, phi])
}

fn bin(value: f64, lo: f64, span: f64) -> usize {
    let b = (SUB_BINS as f64 * (value - lo) / span).floor();
    if b >= SUB_BINS as f64 {
        SUB_BINS - 1
    } else if b > 0.0 {
        b as usize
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

fn search_chunk(
    index: &KdIndex,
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
        match hood {
            Neighborhood::Knn(k) => index.knn_into(q, k, buf),
            Neighborhood::Radius(r) => {
                index.radius_into(q, r, buf);
                sort_neighbors(buf);
            }
            Neighborhood::KnnRadius { k, radius } => {
                index.knn_into(q, k, buf);
                let r_sq = radius * radius;
                buf.retain(|n| n.dist_sq <= r_sq);
            }
        }
        // Open3D and PCL drop the first (nearest) result as the point itself; drop the
        // point by identity instead, so a duplicate point stays a neighbour.
        match buf.iter().position(|n| n.index == i) {
            Some(s) => items.extend(
                buf.iter()
                    .enumerate()
                    .filter(|&(j, _)| j != s)
                    .map(|(_, n)| (n.index as u32, n.dist_sq)),
            ),
            None => items.extend(buf.iter().skip(1).map(|n| (n.index as u32, n.dist_sq))),
        }
        offsets.push(items.len() as u32);
    }
    Chunk {
        start,
        offsets,
        items,
    }
}

fn sort_neighbors(buf: &mut [Neighbor]) {
    buf.sort_unstable_by(|a, b| a.dist_sq.total_cmp(&b.dist_sq).then(a.index.cmp(&b.index)));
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
    let index = KdIndex::build(&pts)?;
    let hood = params.neighborhood;
    let starts: Vec<usize> = (0..pts.len()).step_by(CHUNK).collect();
    let chunks: Vec<Chunk> = starts
        .par_iter()
        .map_init(Vec::new, |buf, &s| search_chunk(&index, &pts, s, hood, buf))
        .collect();

    // Pass 1: SPFH of every valid point.
    let mut spfh = vec![[0.0f64; FPFH_BINS]; pts.len()];
    spfh.par_chunks_mut(CHUNK)
        .zip(chunks.par_iter())
        .for_each(|(out, chunk)| {
            for (j, h) in out.iter_mut().enumerate() {
                let i = chunk.start + j;
                let nb = &chunk.items[chunk.offsets[j] as usize..chunk.offsets[j + 1] as usize];
                if nb.is_empty() {
                    continue;
                }
                let incr = 100.0 / nb.len() as f64;
                for &(q, _) in nb {
                    let q = q as usize;
                    let f = pair_features(&pts[i], &nrm[i], &pts[q], &nrm[q]).unwrap_or([0.0; 3]);
                    h[bin(f[0], -PI, 2.0 * PI)] += incr;
                    h[SUB_BINS + bin(f[1], -1.0, 2.0)] += incr;
                    h[2 * SUB_BINS + bin(f[2], -1.0, 2.0)] += incr;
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
                        let mut sum = [0.0f64; 3];
                        for &(q, d_sq) in nb {
                            if d_sq == 0.0 {
                                continue;
                            }
                            let s = &spfh[q as usize];
                            for b in 0..FPFH_BINS {
                                let val = s[b] / d_sq;
                                sum[b / SUB_BINS] += val;
                                h[b] += val;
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
    fn bins_clamp() {
        assert_eq!(bin(-PI, -PI, 2.0 * PI), 0);
        assert_eq!(bin(PI, -PI, 2.0 * PI), 10);
        assert_eq!(bin(0.0, -1.0, 2.0), 5);
        assert_eq!(bin(1.0 + 1e-9, -1.0, 2.0), 10);
        assert_eq!(bin(-1.5, -1.0, 2.0), 0);
    }
}
