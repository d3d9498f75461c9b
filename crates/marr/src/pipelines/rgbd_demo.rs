//! The RGB-D stage of `marr demo` (seed 004): the simulator's textured room
//! ([`marr_sim::room`]) seen by a 640 x 480 PrimeSense-like pinhole with 4 mm range noise,
//! its ECV hierarchy (texlets, surflings, surfaces, edges) drawn over the colour image, and
//! the pose between two views 166 mm / 2.6 degrees apart found with no initial guess
//! ([`marr_recognize::ecv_pose`]) and scored against the simulator's exact relative pose.

use crate::pipelines::demo::Picture;
use crate::pipelines::ecv::{run_ecv, EcvOptions};
use marr_ecv::{EcvLevel, LevelCounts, StageTimings};
use marr_geom::transform::pose_difference;
use marr_geom::{Isometry3, Point3, Vector3};
use marr_recognize::ecv_pose::{ecv_pose, EcvPoseParams};
use serde::Serialize;

/// File names of the pictures [`run_rgbd_demo`] draws (checked by `marr demo` first).
pub const PICTURE_FILES: [&str; 5] = [
    "rgbd_color.png",
    "rgbd_texlets.png",
    "rgbd_surflings.png",
    "rgbd_surfaces.png",
    "rgbd_edges.png",
];

/// Parameters of [`run_rgbd_demo`].
#[derive(Debug, Clone, PartialEq)]
pub struct RgbdDemoParams {
    /// Eye and look-at point of the first view (world, metres).
    pub first: ([f64; 3], [f64; 3]),
    /// Eye and look-at point of the second view.
    pub second: ([f64; 3], [f64; 3]),
    /// Range noise (metres, 1 sigma; default 4 mm, a Kinect's at about 1.7 m).
    pub noise_sigma_m: f64,
    /// Noise seed of the first view (the second uses `seed + 1`).
    pub seed: u64,
}

impl Default for RgbdDemoParams {
    fn default() -> Self {
        Self {
            first: ([0.0, 0.0, 0.0], [0.0, 0.1, 2.5]),
            second: ([0.15, -0.05, 0.05], [0.25, 0.1, 2.5]),
            noise_sigma_m: 0.004,
            seed: 1,
        }
    }
}

/// What the stage measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RgbdDemoReport {
    /// Entities per level of the first view.
    pub counts: LevelCounts,
    /// Seconds per level of the first view.
    pub timings: StageTimings,
    /// Rotation and translation between the two views (degrees, millimetres).
    pub views_apart_deg_mm: (f64, f64),
    /// Error of the ECV pose against the truth (degrees, millimetres).
    pub pose_error_deg_mm: (f64, f64),
    /// Descriptor matches, and those agreeing with the pose.
    pub matches: (usize, usize),
    /// Share of validation texlets on the other view at the pose.
    pub validation: f64,
    /// Seconds of the pose (descriptors, matching, RANSAC, ICP).
    pub pose_seconds: f64,
}

/// The stage's report and pictures.
pub struct RgbdDemoOutput {
    /// The figures.
    pub report: RgbdDemoReport,
    /// The colour image and the hierarchy's levels drawn over it ([`PICTURE_FILES`]).
    pub pictures: Vec<Picture>,
}

/// The frame's colour as a picture (black where there is none).
fn color_picture(img: &marr_geom::RangeImage) -> image::RgbImage {
    let mut out = image::RgbImage::new(img.width as u32, img.height as u32);
    if let Some(c) = &img.colors {
        for (px, q) in out.pixels_mut().zip(c) {
            *px = image::Rgb([q[0], q[1], q[2]]);
        }
    }
    out
}

fn world_from(view: &([f64; 3], [f64; 3])) -> Isometry3<f64> {
    marr_sim::analytic::look_at(&Point3::from(view.0), &Point3::from(view.1), &-Vector3::y())
}

/// Runs the stage.
///
/// # Errors
/// A message when the simulator, the hierarchy or the pose fails (none does with the
/// defaults).
pub fn run_rgbd_demo(params: &RgbdDemoParams) -> Result<RgbdDemoOutput, String> {
    let (w0, w1) = (world_from(&params.first), world_from(&params.second));
    let s0 = marr_sim::room::scan_textured_room(&w0, params.noise_sigma_m, params.seed)
        .map_err(|e| e.to_string())?;
    let s1 = marr_sim::room::scan_textured_room(&w1, params.noise_sigma_m, params.seed + 1)
        .map_err(|e| e.to_string())?;
    let opts = EcvOptions {
        level: Some(EcvLevel::Surfaces),
        ..Default::default()
    };
    let e0 = run_ecv(&s0.image, "the simulator's albedo and textures", &opts)
        .map_err(|e| e.to_string())?;
    let e1 = run_ecv(&s1.image, "the simulator's albedo and textures", &opts)
        .map_err(|e| e.to_string())?;
    let pose = ecv_pose(&e1.hierarchy, &e0.hierarchy, &EcvPoseParams::default())
        .map_err(|e| e.to_string())?;
    let truth = w0.inverse() * w1;
    let (ar, at) = pose_difference(&Isometry3::identity(), &truth);
    let (er, et) = pose_difference(&truth, &pose.target_from_source);
    let mut pictures = vec![Picture {
        file: "rgbd_color.png".into(),
        caption: "the simulated RGB-D frame's colour (first view)".into(),
        image: color_picture(&s0.image),
    }];
    for p in e0.pictures {
        pictures.push(Picture {
            file: format!("rgbd_{}", p.file),
            caption: p.caption,
            image: p.image,
        });
    }
    Ok(RgbdDemoOutput {
        report: RgbdDemoReport {
            counts: e0.report.counts,
            timings: e0.report.timings,
            views_apart_deg_mm: (ar.to_degrees(), at * 1e3),
            pose_error_deg_mm: (er.to_degrees(), et * 1e3),
            matches: (pose.matches, pose.inliers),
            validation: pose.validation,
            pose_seconds: pose.timings.total_s,
        },
        pictures,
    })
}

/// Appends the stage to the demo's HTML report.
pub fn append_html(page: &mut crate::report::HtmlReport, out: &RgbdDemoOutput) {
    let r = &out.report;
    let c = &r.counts;
    page.heading("RGB-D hierarchy and pose (seed 004)");
    page.paragraph(&format!(
        "A simulated textured room (640 x 480 RGB-D, 4 mm range noise): {} 3D texlets, {} \
         surflings, {} surfaces, {} edge primitives, in {:.2} s. Two views {:.1} degrees and \
         {:.0} mm apart were posed with no initial guess from texlet descriptors ({} matches, \
         {} agreeing; {:.0} % of the texlets validated) in {:.2} s: {:.3} degrees and {:.2} mm \
         from the simulator's exact relative pose.",
        c.texlets,
        c.surflings.unwrap_or(0),
        c.surfaces.unwrap_or(0),
        c.edge_primitives,
        r.timings.total_s,
        r.views_apart_deg_mm.0,
        r.views_apart_deg_mm.1,
        r.matches.0,
        r.matches.1,
        100.0 * r.validation,
        r.pose_seconds,
        r.pose_error_deg_mm.0,
        r.pose_error_deg_mm.1
    ));
    let figs: Vec<(&str, &str)> = out
        .pictures
        .iter()
        .map(|p| (p.file.as_str(), p.caption.as_str()))
        .collect();
    page.figures(&figs);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_room_is_posed_within_a_degree_and_a_centimetre() {
        let out = run_rgbd_demo(&RgbdDemoParams::default()).unwrap();
        let r = &out.report;
        assert!(r.views_apart_deg_mm.1 > 90.0, "{:?}", r.views_apart_deg_mm);
        assert!(
            r.pose_error_deg_mm.0 < 1.0 && r.pose_error_deg_mm.1 < 10.0,
            "{:?}",
            r.pose_error_deg_mm
        );
        assert!(r.counts.texlets > 1000 && r.counts.surfaces.unwrap_or(0) >= 3);
        let files: Vec<&str> = out.pictures.iter().map(|p| p.file.as_str()).collect();
        assert_eq!(files, PICTURE_FILES.to_vec());
    }
}
