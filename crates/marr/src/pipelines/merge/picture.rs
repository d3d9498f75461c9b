//! How well the merged views agree, as numbers and as a picture (`MODEL.png`):
//! [`marr_register::agreement`] measures (the definitions are there),
//! [`crate::render::agreement_picture`] draws.

use crate::render::agreement_picture;
use image::RgbImage;
use marr_geom::PointCloud;
use marr_register::agreement::{view_agreement, AGREEMENT_COLOR_M};
use nalgebra::{Isometry3, Point3, Vector3};

pub use marr_register::agreement::ViewAgreement;

/// Per-view agreement and the two-panel picture (width `2 * panel`, height `panel` plus a
/// legend strip naming the views by `names`), for views in the world frame given by
/// `world_from_view`. Every length of [`marr_register::agreement`] is multiplied by `scale`
/// (the merge's length scale: 1 on bunny-like data, 8 on depth-camera frames).
pub fn agreement(
    views: &[PointCloud],
    world_from_view: &[Isometry3<f64>],
    names: &[String],
    scale: f64,
    panel: u32,
) -> (Vec<ViewAgreement>, RgbImage) {
    let r = view_agreement(views, world_from_view, scale);
    let points: Vec<Point3<f64>> = r.samples.iter().map(|x| x.position).collect();
    let normals: Vec<Vector3<f64>> = r.samples.iter().map(|x| x.normal).collect();
    let view_of: Vec<usize> = r.samples.iter().map(|x| x.view).collect();
    let local_m: Vec<f64> = r.samples.iter().map(|x| x.local_m).collect();
    let img = agreement_picture(
        &points,
        &normals,
        &view_of,
        &local_m,
        names,
        AGREEMENT_COLOR_M * scale,
        panel,
    );
    (r.views, img)
}
