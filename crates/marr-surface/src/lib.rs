//! # marr-surface — geometric models from range data (seed 002 §3)
//!
//! **In:** range images and clouds (`marr-geom`) with robust normals (`marr-features`).
//! **Out:** triangulations refined to a tolerance, cubic Bezier triangle surfaces with
//! Clough-Tocher splits and G1 joins, and tensor-product NURBS surfaces fitted to a
//! tolerance (`marr_geom::nurbs::NurbsSurface`). **Next:** `marr-io` writes them as IGES and
//! STEP for CAD systems.

pub mod bezier;
pub mod delaunay3;
pub mod error;
pub mod nurbs_fit;
pub mod restricted;
pub mod triangulate;

pub use error::SurfaceError;

/// Smallest ratio of a point set's second to first principal extent (square roots of the
/// covariance eigenvalues) that counts as spanning a plane: below it the points are
/// collinear or coincident to within the rounding of their coordinates (a 374 mm line with
/// 0.015 um of scatter has 4e-8), and any surface over them is degenerate.
pub const MIN_PLANAR_EXTENT_RATIO: f64 = 1e-6;

/// Whether the finite points of `points` span a plane ([`MIN_PLANAR_EXTENT_RATIO`]).
pub(crate) fn spans_plane<'a>(points: impl Iterator<Item = &'a marr_geom::Point3<f64>>) -> bool {
    use marr_geom::{Matrix3, Vector3};
    let pts: Vec<Vector3<f64>> = points
        .filter(|p| p.coords.iter().all(|v| v.is_finite()))
        .map(|p| p.coords)
        .collect();
    if pts.len() < 3 {
        return false;
    }
    let mean = pts.iter().fold(Vector3::zeros(), |a, p| a + p) / pts.len() as f64;
    let mut cov = Matrix3::zeros();
    for p in &pts {
        let d = p - mean;
        cov += d * d.transpose();
    }
    let eig = marr_features::eigen::symmetric_eigen3(&cov);
    let (mid, max) = (eig.values[1].max(0.0).sqrt(), eig.values[2].max(0.0).sqrt());
    max > 0.0 && mid > MIN_PLANAR_EXTENT_RATIO * max
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use marr_geom::{Point3, RangeImage, SensorModel};

    /// 20 collinear points 374 mm long with 15 nm of scatter (issue 19): no surface.
    fn collinear() -> Vec<Point3<f64>> {
        (0..20)
            .map(|i| {
                let t = i as f64 / 19.0;
                Point3::new(0.374 * t, 1.5e-8 * (i % 2) as f64, 0.0)
            })
            .collect()
    }

    #[test]
    fn collinear_points_have_no_plane() {
        assert!(!spans_plane(collinear().iter()));
        let square: Vec<Point3<f64>> = (0..16)
            .map(|i| Point3::new((i % 4) as f64 * 1e-3, (i / 4) as f64 * 1e-3, 0.0))
            .collect();
        assert!(spans_plane(square.iter()));
        let e = nurbs_fit::fit_nurbs(
            &nurbs_fit::FitInput::Cloud(&collinear()),
            &nurbs_fit::NurbsFitParams::default(),
        )
        .unwrap_err();
        assert!(matches!(e, SurfaceError::NoPlane { points: 20 }), "{e}");
    }

    #[test]
    fn a_grid_of_identical_points_is_refused() {
        let img = RangeImage::from_points(
            4,
            4,
            vec![Point3::new(0.1, 0.2, 1.0); 16],
            SensorModel::Scanner {
                description: String::new(),
            },
        )
        .unwrap();
        let e = triangulate::triangulate_range_image(&img, &Default::default()).unwrap_err();
        assert!(matches!(e, SurfaceError::NoPlane { points: 16 }), "{e}");
        let e = nurbs_fit::fit_nurbs(
            &nurbs_fit::FitInput::RangeImage {
                image: &img,
                mask: None,
            },
            &nurbs_fit::NurbsFitParams::default(),
        )
        .unwrap_err();
        assert!(matches!(e, SurfaceError::NoPlane { points: 16 }), "{e}");
    }
}
