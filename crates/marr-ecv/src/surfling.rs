//! Surflings (§4.2.1): rectangular planar patches grouped from 3D texlets in four steps.
//!
//! - **S1 links.** Neighbouring texlets (hexagonal grid) are linked when their co-colority
//!   `R_c < t1` (ΔE*94 by default; skipped without colour), their distance
//!   `R_d < m (s_i + s_j) / 2`, and their coplanarity passes. The paper writes the coplanarity
//!   criterion as "`R_p < t2`", but its `R_p` is 1 for coplanar texlets and 2/3 for parallel
//!   ones (§4.1.3), so the test is read as a dissimilarity: `1 - R_p < t2`.
//! - **S2 sets.** Links are closed transitively (union-find).
//! - **S3 split.** A set of `n` texlets is split by k-means on the texlets' image positions
//!   into `k = round(n / n_t)` clusters (`n_t` in 5-10).
//! - **S4 parameters.** PCA of the member positions: origin at their centroid, `X` along the
//!   largest variance, `Z` the normal oriented to the viewpoint, `Y = Z x X`; the size
//!   `l = 4 sqrt(E)` along `X` and `Y`; the mean colour; the uncertainty
//!   `Σ_G^SL = mean(trace Σ_G^T)`. Where the members are nearly collinear (`E_Y < 0.05 E_X`)
//!   the PCA normal is undefined, and the mean texlet normal is used instead (orthogonalised
//!   against `X`).
//!
//! Sets or clusters of fewer than `min_texlets` texlets make no surfling (their texlets keep
//! `surfling: None`). Boundary labels and boundary normals are set by the surface stage
//! ([`crate::surface`]), which knows the surfaces.
//!
//! Written by hand (the paper's steps; helpers in [`crate::grouping`]).

use crate::color::delta_e94;
use crate::color::rgb_distance;
use crate::grouping::{kmeans_2d, UnionFind};
use crate::relations::coplanarity;
use crate::texlet::TexletLevel;
use crate::EcvError;
use marr_features::eigen::symmetric_eigen3;
use marr_geom::{Matrix3, Point3, SensorModel, UnitVector3, Vector3};
use nalgebra::Matrix6;
use rayon::prelude::*;
use serde::Serialize;

/// The colour difference used for co-colority links.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CoColority {
    /// CIE 1994 ΔE*94 of the mean colours (threshold in ΔE units).
    DeltaE94,
    /// Euclidean RGB distance over `255 sqrt(3)` (threshold in `[0, 1]`).
    Rgb,
}

/// Parameters of [`build_surflings`] (§4.2.1; the paper gives `m` in `[2, 4]` and `n_t` in
/// `[5, 10]`, no values for `t1` and `t2`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SurflingParams {
    /// Colour difference for `t1`.
    pub co_colority: CoColority,
    /// `t1`: largest colour difference of linked texlets (ΔE*94 units by default).
    pub t1_co_colority: f64,
    /// `m`: distance factor on the mean texlet size.
    pub m_distance: f64,
    /// `t2`: largest coplanarity dissimilarity `1 - R_p` of linked texlets. 0.1 admits about
    /// 15 degrees between neighbouring normals on a smooth surface and rejects a fold of 90
    /// degrees (`1 - R_p >= 1/3`) and parallel planes above each other (`1/3`).
    pub t2_coplanarity: f64,
    /// `n_t`: mean texlets per surfling.
    pub texlets_per_surfling: f64,
    /// Fewest texlets in a surfling.
    pub min_texlets: usize,
    /// k-means rounds.
    pub kmeans_iterations: usize,
    /// Seed of the k-means seeding.
    pub seed: u64,
}

impl Default for SurflingParams {
    fn default() -> Self {
        Self {
            co_colority: CoColority::DeltaE94,
            t1_co_colority: 15.0,
            m_distance: 4.0,
            t2_coplanarity: 0.1,
            texlets_per_surfling: 7.0,
            min_texlets: 3,
            kmeans_iterations: 20,
            seed: 0,
        }
    }
}

impl SurflingParams {
    /// Checks the parameters.
    ///
    /// # Errors
    /// [`EcvError::InvalidParameter`] naming the first bad field.
    pub fn validate(&self) -> Result<(), EcvError> {
        let pos = |name: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(EcvError::InvalidParameter {
                    name,
                    reason: format!("must be finite and > 0, got {v}"),
                })
            }
        };
        pos("t1_co_colority", self.t1_co_colority)?;
        pos("m_distance", self.m_distance)?;
        pos("t2_coplanarity", self.t2_coplanarity)?;
        pos("texlets_per_surfling", self.texlets_per_surfling)?;
        if self.min_texlets < 1 {
            return Err(EcvError::InvalidParameter {
                name: "min_texlets",
                reason: "must be at least 1".into(),
            });
        }
        Ok(())
    }
}

/// A surfling `Ψ^SL` (§4.2.1), sensor frame, metres.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Surfling {
    /// Centroid of the member texlets' positions (sensor frame, metres).
    pub position: Point3<f64>,
    /// Local `X` axis: direction of largest extent (sensor frame).
    pub x_axis: UnitVector3<f64>,
    /// Local `Y = Z x X`.
    pub y_axis: UnitVector3<f64>,
    /// Local `Z`: the surfling normal `n^SL`, toward the sensor.
    pub normal: UnitVector3<f64>,
    /// `(l_X, l_Y) = 4 (sqrt(E_X), sqrt(E_Y))` (metres).
    pub size_m: [f64; 2],
    /// Mean colour of the members (sRGB 0-255), if there is colour.
    pub color: Option<[f64; 3]>,
    /// `Σ_G^SL`: mean trace of the member texlets' covariances.
    pub uncertainty: f64,
    /// Position-normal covariance of the mean of the members (mean texlet covariance over
    /// the member count), used by the relations.
    pub covariance: Matrix6<f64>,
    /// Member texlets (indices into the texlet level), sorted.
    pub texlets: Vec<usize>,
    /// The S2 set (index into [`SurflingLevel::sets`]) it was split from.
    pub set: usize,
    /// Whether it lies on its surface's boundary (`b^SL`; set by the surface stage).
    pub boundary: bool,
    /// Boundary normal `d_b^SL` in the surfling plane, pointing out of the surface.
    pub boundary_normal: Option<UnitVector3<f64>>,
    /// The surface it belongs to (set by the surface stage).
    pub surface: Option<usize>,
}

impl Surfling {
    /// The surfling size `s^SL` used by the surface links: `(l_X + l_Y) / 2` (metres).
    pub fn mean_size_m(&self) -> f64 {
        0.5 * (self.size_m[0] + self.size_m[1])
    }
}

/// The surfling level.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SurflingLevel {
    /// Surflings.
    pub surflings: Vec<Surfling>,
    /// The S1 links `(i, j)` between texlets, `i < j`.
    pub links: Vec<(usize, usize)>,
    /// The S2 sets of texlets (sorted, ordered by smallest member).
    pub sets: Vec<Vec<usize>>,
    /// Texlets in no surfling (sets or k-means clusters below `min_texlets`).
    pub unassigned_texlets: usize,
}

/// Whether two texlets pass the S1 link tests.
pub fn link_test(level: &TexletLevel, i: usize, j: usize, params: &SurflingParams) -> bool {
    let (a, b) = (&level.texlets[i], &level.texlets[j]);
    if let (Some(ca), Some(cb)) = (&a.appearance, &b.appearance) {
        let d = match params.co_colority {
            CoColority::DeltaE94 => delta_e94(ca.mean_rgb, cb.mean_rgb),
            CoColority::Rgb => rgb_distance(ca.mean_rgb, cb.mean_rgb),
        };
        if d >= params.t1_co_colority {
            return false;
        }
    }
    let dist = (a.position - b.position).norm();
    if dist >= params.m_distance * 0.5 * (a.size_m + b.size_m) {
        return false;
    }
    1.0 - coplanarity(&a.position, &a.normal, &b.position, &b.normal) < params.t2_coplanarity
}

/// Orients `v` toward the sensor seen from `p`.
pub(crate) fn toward_sensor(
    sensor: &SensorModel,
    p: &Point3<f64>,
    v: Vector3<f64>,
) -> Vector3<f64> {
    if v.dot(&sensor.toward_sensor(p)) < 0.0 {
        -v
    } else {
        v
    }
}

fn parametrise(
    level: &TexletLevel,
    sensor: &SensorModel,
    members: Vec<usize>,
    set: usize,
) -> Surfling {
    let n = members.len() as f64;
    let c = members
        .iter()
        .map(|&i| level.texlets[i].position.coords)
        .sum::<Vector3<f64>>()
        / n;
    let mut cov = Matrix3::zeros();
    let mut nsum = Vector3::zeros();
    let mut csum = Matrix6::zeros();
    let mut trace = 0.0;
    let mut col = [0.0f64; 3];
    let mut has_col = true;
    for &i in &members {
        let t = &level.texlets[i];
        let d = t.position.coords - c;
        cov += d * d.transpose();
        nsum += t.normal.into_inner();
        csum += t.covariance;
        trace += t.covariance.trace();
        match &t.appearance {
            Some(a) => (0..3).for_each(|k| col[k] += a.mean_rgb[k]),
            None => has_col = false,
        }
    }
    cov /= n;
    let position = Point3::from(c);
    let e = symmetric_eigen3(&cov);
    let (ex, ey) = (e.values[2].max(0.0), e.values[1].max(0.0));
    let mean_normal = toward_sensor(sensor, &position, nsum.normalize());
    let mut x = e.vectors[2];
    let z = if members.len() >= 3 && ey >= 0.05 * ex && e.vectors[0].iter().all(|v| v.is_finite()) {
        toward_sensor(sensor, &position, e.vectors[0])
    } else {
        x = (x - mean_normal * x.dot(&mean_normal)).normalize();
        mean_normal
    };
    if !x.iter().all(|v| v.is_finite()) {
        x = marr_geom::Vector3::x();
    }
    let y = z.cross(&x);
    Surfling {
        position,
        x_axis: UnitVector3::new_normalize(x),
        y_axis: UnitVector3::new_normalize(y),
        normal: UnitVector3::new_normalize(z),
        size_m: [4.0 * ex.sqrt(), 4.0 * ey.sqrt()],
        color: has_col.then(|| col.map(|v| v / n)),
        uncertainty: trace / n,
        covariance: csum / (n * n),
        texlets: members,
        set,
        boundary: false,
        boundary_normal: None,
        surface: None,
    }
}

/// Builds the surflings of a texlet level (module docs) and sets each texlet's `surfling`.
///
/// # Errors
/// [`EcvError::InvalidParameter`] for bad parameters.
pub fn build_surflings(
    level: &mut TexletLevel,
    sensor: &SensorModel,
    params: &SurflingParams,
) -> Result<SurflingLevel, EcvError> {
    params.validate()?;
    let pairs = level.neighbor_pairs();
    let lv: &TexletLevel = level;
    let links: Vec<(usize, usize)> = pairs
        .into_par_iter()
        .filter(|&(i, j)| link_test(lv, i, j, params))
        .collect();
    let mut uf = UnionFind::new(level.texlets.len());
    for &(i, j) in &links {
        uf.union(i, j);
    }
    let sets = uf.sets();
    let clusters: Vec<(usize, Vec<usize>)> = sets
        .par_iter()
        .enumerate()
        .flat_map_iter(|(s, set)| {
            let k = (set.len() as f64 / params.texlets_per_surfling)
                .round()
                .max(1.0) as usize;
            let groups: Vec<Vec<usize>> = if k <= 1 {
                vec![set.clone()]
            } else {
                let pts: Vec<[f64; 2]> = set
                    .iter()
                    .map(|&i| lv.texlets2d[lv.texlets[i].texlet2d].pixel)
                    .collect();
                let lab = kmeans_2d(
                    &pts,
                    k,
                    params.kmeans_iterations,
                    params.seed ^ (set[0] as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
                );
                let mut g = vec![Vec::new(); lab.iter().max().map_or(0, |m| m + 1)];
                for (pos, &l) in lab.iter().enumerate() {
                    g[l].push(set[pos]);
                }
                g
            };
            groups.into_iter().map(move |g| (s, g))
        })
        .collect();
    let mut unassigned = 0;
    let kept: Vec<(usize, Vec<usize>)> = clusters
        .into_iter()
        .filter(|(_, g)| {
            let ok = g.len() >= params.min_texlets;
            if !ok {
                unassigned += g.len();
            }
            ok
        })
        .collect();
    let surflings: Vec<Surfling> = kept
        .into_par_iter()
        .map(|(s, g)| parametrise(lv, sensor, g, s))
        .collect();
    for (k, sl) in surflings.iter().enumerate() {
        for &t in &sl.texlets {
            level.texlets[t].surfling = Some(k);
        }
    }
    Ok(SurflingLevel {
        surflings,
        links,
        sets,
        unassigned_texlets: unassigned,
    })
}
