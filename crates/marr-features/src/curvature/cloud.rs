//! Curvature of unorganised clouds: a least-squares quadric
//! `w = a u^2 + b uv + c v^2 + d u + e v + f` in each point's tangent frame over its k
//! nearest neighbours (or a radius), curvature from the fundamental forms at the point.
//!
//! The tangent frame's normal is the supplied normal if given (e.g. from
//! `marr_features::normals`), else the PCA normal of the same neighbourhood
//! ([`crate::eigen::symmetric_eigen3`]). Normals are turned toward the cloud's viewpoint
//! (`PointCloud::viewpoint`), or toward the frame origin when it has none (the sensor of a
//! sensor-frame cloud); the signs then follow the module convention of [`super`].

use super::{graph_curvature_in_frame, CurvatureField, LocalCurvature};
use crate::FeatureError;
use marr_geom::{neighbors::KdIndex, Matrix3, Point3, PointCloud, Vector3};
use nalgebra::{SMatrix, SVector};
use rayon::prelude::*;

/// Neighbourhood of [`curvature_cloud`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CloudNeighborhood {
    /// The `k` nearest neighbours (including the point).
    Knn(usize),
    /// All points within this radius (metres).
    Radius(f64),
}

/// Parameters of [`curvature_cloud`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CloudCurvatureParams {
    /// Neighbourhood (default 20 nearest neighbours).
    pub neighborhood: CloudNeighborhood,
}

impl Default for CloudCurvatureParams {
    fn default() -> Self {
        Self {
            neighborhood: CloudNeighborhood::Knn(20),
        }
    }
}

/// Per-point curvature of a cloud (NaN where the neighbourhood has fewer than 6 points or is
/// degenerate). `normals`, if given, must have one (possibly NaN) entry per point.
///
/// # Errors
/// [`FeatureError::InvalidParameter`] for `k < 6`, a non-positive radius or a normals array
/// of the wrong length; [`FeatureError::Geom`] if the k-d tree cannot be built.
pub fn curvature_cloud(
    cloud: &PointCloud,
    normals: Option<&[Vector3<f64>]>,
    params: &CloudCurvatureParams,
) -> Result<CurvatureField, FeatureError> {
    match params.neighborhood {
        CloudNeighborhood::Knn(k) if k < 6 => {
            return Err(FeatureError::InvalidParameter {
                name: "neighborhood",
                reason: format!("a quadric needs k >= 6, got {k}"),
            })
        }
        CloudNeighborhood::Radius(r) if !(r.is_finite() && r > 0.0) => {
            return Err(FeatureError::InvalidParameter {
                name: "neighborhood",
                reason: format!("radius must be positive, got {r}"),
            })
        }
        _ => {}
    }
    if let Some(n) = normals {
        if n.len() != cloud.len() {
            return Err(FeatureError::InvalidParameter {
                name: "normals",
                reason: format!("{} normals for {} points", n.len(), cloud.len()),
            });
        }
    }
    if cloud.is_empty() {
        return Ok(CurvatureField::default());
    }
    let index = KdIndex::build(&cloud.points)?;
    let vp = cloud
        .viewpoint
        .map(|v| Point3::from(v.translation.vector))
        .unwrap_or_else(Point3::origin);
    let local: Vec<LocalCurvature> = (0..cloud.len())
        .into_par_iter()
        .map(|i| {
            let p = cloud.points[i];
            if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
                return LocalCurvature::NAN;
            }
            let nb = match params.neighborhood {
                CloudNeighborhood::Knn(k) => index.knn(&p, k),
                CloudNeighborhood::Radius(r) => index.radius(&p, r),
            };
            let pts: Vec<Point3<f64>> = nb.iter().map(|n| cloud.points[n.index]).collect();
            let given = normals
                .map(|n| n[i])
                .filter(|n| n.iter().all(|x| x.is_finite()));
            point_curvature(&p, &pts, given, &(vp - p))
        })
        .collect();
    Ok(CurvatureField::from_local(&local))
}

/// [`curvature_cloud`] over given neighbourhoods: `rows` holds `k` neighbour indices per
/// point (the point itself excluded and added here; `u32::MAX` = empty slot), as
/// [`crate::normals::knn_graph`] returns them; `viewpoint` orients the normals and so the
/// signs (module docs). For callers that already have the k-NN graph (it saves the
/// k-d tree queries, which were most of the cloud segmentation's front end).
///
/// # Errors
/// [`FeatureError::InvalidParameter`] when `rows` is not `k` slots per point or `normals`
/// has the wrong length.
pub fn curvature_cloud_from_rows(
    points: &[Point3<f64>],
    normals: Option<&[Vector3<f64>]>,
    rows: &[u32],
    k: usize,
    viewpoint: &Point3<f64>,
) -> Result<CurvatureField, FeatureError> {
    if rows.len() != points.len() * k {
        return Err(FeatureError::InvalidParameter {
            name: "rows",
            reason: format!("{} slots for {} points x {k}", rows.len(), points.len()),
        });
    }
    if normals.is_some_and(|n| n.len() != points.len()) {
        return Err(FeatureError::InvalidParameter {
            name: "normals",
            reason: format!("normals for {} points expected", points.len()),
        });
    }
    let local: Vec<LocalCurvature> = (0..points.len())
        .into_par_iter()
        .map_init(Vec::new, |pts, i| {
            let p = points[i];
            if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
                return LocalCurvature::NAN;
            }
            pts.clear();
            pts.push(p);
            pts.extend(
                rows[i * k..(i + 1) * k]
                    .iter()
                    .filter(|&&j| j != u32::MAX)
                    .map(|&j| points[j as usize]),
            );
            let given = normals
                .map(|n| n[i])
                .filter(|n| n.iter().all(|x| x.is_finite()));
            point_curvature(&p, pts, given, &(viewpoint - p))
        })
        .collect();
    Ok(CurvatureField::from_local(&local))
}

/// Curvature at `p` from its neighbourhood `pts` by the tangent-frame quadric fit.
fn point_curvature(
    p: &Point3<f64>,
    pts: &[Point3<f64>],
    normal: Option<Vector3<f64>>,
    toward: &Vector3<f64>,
) -> LocalCurvature {
    if pts.len() < 6 {
        return LocalCurvature::NAN;
    }
    let n = match normal.and_then(|n| n.try_normalize(1e-300)) {
        Some(n) => n,
        None => {
            let mean = pts.iter().fold(Vector3::zeros(), |a, q| a + q.coords) / pts.len() as f64;
            let mut cov = Matrix3::zeros();
            for q in pts {
                let d = q.coords - mean;
                cov += d * d.transpose();
            }
            crate::eigen::symmetric_eigen3(&cov).vectors[0]
        }
    };
    let n = if n.dot(toward) < 0.0 { -n } else { n };
    let helper = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = (helper - n * n.dot(&helper)).normalize();
    let e2 = n.cross(&e1);
    let s = pts.iter().map(|q| (q - p).norm()).fold(0.0, f64::max);
    if s.is_nan() || s <= 0.0 {
        return LocalCurvature::NAN;
    }
    let mut ata = SMatrix::<f64, 6, 6>::zeros();
    let mut atb = SVector::<f64, 6>::zeros();
    for q in pts {
        let d = q - p;
        let (u, v, w) = (d.dot(&e1) / s, d.dot(&e2) / s, d.dot(&n));
        let b = SVector::<f64, 6>::from([1.0, u, v, u * u, u * v, v * v]);
        ata += b * b.transpose();
        atb += b * w;
    }
    let Some(c) = ata.cholesky().map(|ch| ch.solve(&atb)) else {
        return LocalCurvature::NAN;
    };
    let s2 = s * s;
    graph_curvature_in_frame(
        c[1] / s,
        c[2] / s,
        2.0 * c[3] / s2,
        c[4] / s2,
        2.0 * c[5] / s2,
        &e1,
        &e2,
        &n,
    )
}
