//! The second coarse pose (`--coarse egi`): the orientation of the query's extended Gaussian
//! image against the stored view's (seed 000, EGI property 5: the EGI "allows us to
//! determine the object's orientation before knowing its position"), with the translation
//! that maps the view's centroid onto the query's.
//!
//! Both EGIs are built from the views' Gauss patch maps (each CSMP's mean normal carrying its
//! area), which is what the view database stores; the rotation search is
//! [`marr_represent::egi::estimate_rotation`] (coarse-to-fine over SO(3)).

use marr_geom::{Isometry3, Point3, Translation3, Vector3};
use marr_represent::cosmos::{CosmosFeatures, CosmosView};
use marr_represent::egi::{estimate_rotation, EgiAlignParams, EgiParams, ExtendedGaussianImage};

fn egi_of(view: &CosmosView) -> Option<ExtendedGaussianImage> {
    let normals: Vec<Vector3<f64>> = view.patches.iter().map(|p| p.normal_vec()).collect();
    let areas: Vec<f64> = view.patches.iter().map(|p| p.area_m2).collect();
    ExtendedGaussianImage::from_oriented_areas(&normals, &areas, &EgiParams { level: 3 }).ok()
}

/// `query_sensor_from_view_sensor` from the EGIs of the query and of a stored view; `None`
/// when either has no patch.
pub fn from_views(query: &CosmosFeatures, view: &CosmosView) -> Option<Isometry3<f64>> {
    let (a, b) = (egi_of(view)?, egi_of(&query.view)?);
    let params = EgiAlignParams {
        coarse_samples: 1024,
        ..Default::default()
    };
    let al = estimate_rotation(&a, &b, &params).ok()?;
    let q = al.b_from_a;
    let (cv, cq) = (
        Point3::from(view.centroid),
        Point3::from(query.view.centroid),
    );
    let t = cq.coords - q * cv.coords;
    Some(Isometry3::from_parts(Translation3::from(t), q))
}
