//! The registration stage of `marr demo` (seed 002 §2.1): two simulated ABW-like range views
//! of a built-in part, 40 degrees apart on a circle around it, aligned with **no initial
//! guess** (FPFH + RANSAC, then point-to-plane ICP) and scored against the simulator's exact
//! relative pose `target_from_source = world_from_target^-1 * world_from_source`.
//!
//! The part is `l-bracket` (no rotational symmetry, so the pose is unique); each view is a
//! 640 x 480 PrimeSense-like pinhole at 0.35 m, 40 degrees above the table, with the
//! ABW-like noise model (0.5 mm at 1 m) and fixed seeds, so the figures are reproducible.

use crate::pipelines::scan::{scan_mesh, ScanError, ScanRequest};
use marr_geom::transform::pose_difference;
use marr_geom::{Isometry3, PointCloud, Vector3};
use marr_register::global::{register_global, GlobalParams};
use marr_register::RegisterError;
use marr_sim::sensor::{NoiseModel, SimSensor};
use serde::Serialize;

/// Parameters of [`run_register_demo`].
#[derive(Debug, Clone, PartialEq)]
pub struct RegisterDemoParams {
    /// Built-in part name.
    pub part: String,
    /// Azimuths of the source and target views (degrees).
    pub azimuths_deg: (f64, f64),
    /// Elevation of both views above the part's base plane (degrees).
    pub elevation_deg: f64,
    /// Distance of both sensors from the part's centre (metres).
    pub distance_m: f64,
    /// Descriptor voxel as a fraction of the part's bounding-box diagonal (1/70, as
    /// `marr register --global` picks by default; at 1/50 RANSAC landed 3.8 deg off and at
    /// 1/100 it failed on this pair, measured).
    pub voxel_rel: f64,
    /// Noise seed of the first view (the second uses `seed + 1`).
    pub seed: u64,
}

impl Default for RegisterDemoParams {
    fn default() -> Self {
        Self {
            part: "l-bracket".into(),
            azimuths_deg: (20.0, 60.0),
            elevation_deg: 40.0,
            distance_m: 0.35,
            voxel_rel: 1.0 / 70.0,
            seed: 11,
        }
    }
}

/// What the stage measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RegisterDemoReport {
    /// The part.
    pub part: String,
    /// Valid points of the source and target views.
    pub points: (usize, usize),
    /// Rotation between the two sensor poses (degrees).
    pub view_separation_deg: f64,
    /// Error of the RANSAC pose before ICP (degrees, millimetres).
    pub coarse_error_deg_mm: (f64, f64),
    /// Error after ICP refinement (degrees, millimetres).
    pub final_error_deg_mm: (f64, f64),
    /// Why ICP stopped.
    pub icp_stop_reason: String,
    /// ICP inlier fraction.
    pub icp_inlier_fraction: f64,
    /// ICP RMSE (metres).
    pub icp_rmse_m: f64,
    /// Wall time of the alignment (seconds; scans excluded).
    pub seconds: f64,
    /// The two views after alignment, for the report's 3D view (not in `summary.json`).
    #[serde(skip)]
    pub aligned: RegisterDemoClouds,
}

/// The two views of the registration demo, both in the target sensor's frame (metres).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RegisterDemoClouds {
    /// The source view moved by the estimated `target_from_source`.
    pub source_in_target: PointCloud,
    /// The target view as scanned.
    pub target: PointCloud,
    /// The estimated pose (after ICP).
    pub target_from_source: Isometry3<f64>,
}

/// Errors of the registration demo.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RegisterDemoError {
    /// The part is not in the library or failed to build.
    #[error("part {0}: not in the built-in library or failed to build")]
    Part(String),
    /// Simulating a view failed.
    #[error(transparent)]
    Scan(#[from] ScanError),
    /// Registration failed.
    #[error(transparent)]
    Register(#[from] RegisterError),
}

/// Scans the part twice and aligns the views from the identity (see the module docs).
///
/// # Errors
/// [`RegisterDemoError`] for an unknown part, a failed scan or a registration error.
pub fn run_register_demo(
    params: &RegisterDemoParams,
) -> Result<RegisterDemoReport, RegisterDemoError> {
    let part = marr_sim::parts::by_name(&params.part)
        .and_then(|s| s.build().ok())
        .ok_or_else(|| RegisterDemoError::Part(params.part.clone()))?;
    let bounds = part
        .mesh
        .bounding_box()
        .ok_or_else(|| RegisterDemoError::Part(params.part.clone()))?;
    let centre = bounds.center();
    let view = |az_deg: f64, seed: u64| -> Result<(PointCloud, Isometry3<f64>), ScanError> {
        let (az, el) = (az_deg.to_radians(), params.elevation_deg.to_radians());
        let eye = centre
            + params.distance_m * Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
        let pose = marr_sim::analytic::look_at(&eye, &centre, &Vector3::z());
        let out = scan_mesh(
            &part.mesh,
            &ScanRequest {
                sensor: SimSensor::PRIMESENSE_VGA,
                world_from_sensor: Some(pose),
                noise: NoiseModel::abw_like(seed),
            },
        )?;
        let mut cloud = out.scan.image.to_cloud();
        // Sensor frame: the sensor sits at the origin (normal signs face it).
        cloud.viewpoint = Some(Isometry3::identity());
        Ok((cloud, pose))
    };
    let (src, world_from_src) = view(params.azimuths_deg.0, params.seed)?;
    let (tgt, world_from_tgt) = view(params.azimuths_deg.1, params.seed + 1)?;
    let truth = world_from_tgt.inverse() * world_from_src;
    let voxel = params.voxel_rel * bounds.diagonal();
    let t = std::time::Instant::now();
    let r = register_global(&src, &tgt, &GlobalParams::for_voxel(voxel))?;
    let seconds = t.elapsed().as_secs_f64();
    let err = |p: &Isometry3<f64>| {
        let (a, d) = pose_difference(p, &truth);
        (a.to_degrees(), d * 1e3)
    };
    let (sep, _) = pose_difference(&world_from_src, &world_from_tgt);
    let icp = r.refinement.as_ref();
    Ok(RegisterDemoReport {
        part: params.part.clone(),
        points: (src.len(), tgt.len()),
        view_separation_deg: sep.to_degrees(),
        coarse_error_deg_mm: err(&r.coarse_target_from_source),
        final_error_deg_mm: err(&r.target_from_source),
        icp_stop_reason: icp
            .map(|i| format!("{:?}", i.stop_reason))
            .unwrap_or_else(|| "not run".into()),
        icp_inlier_fraction: icp.map_or(0.0, |i| i.inlier_fraction),
        icp_rmse_m: icp.map_or(f64::NAN, |i| i.rmse_m),
        seconds,
        aligned: RegisterDemoClouds {
            source_in_target: {
                let mut c = src.clone();
                c.transform(&r.target_from_source);
                c
            },
            target: tgt,
            target_from_source: r.target_from_source,
        },
    })
}

/// Adds the stage's section to the demo report.
pub fn append_html(page: &mut crate::report::HtmlReport, r: &RegisterDemoReport) {
    page.heading("Registration with no initial guess (seed 002)");
    page.paragraph(&format!(
        "Two simulated ABW-like views of the {} ({} and {} points, sensors {:.1} degrees \
         apart) aligned from the identity: FPFH + RANSAC, then point-to-plane ICP \
         ({}, {:.1} % inliers, RMSE {:.3} mm) in {:.2} s. Errors against the simulator's \
         exact relative pose:",
        r.part,
        r.points.0,
        r.points.1,
        r.view_separation_deg,
        r.icp_stop_reason,
        100.0 * r.icp_inlier_fraction,
        r.icp_rmse_m * 1e3,
        r.seconds
    ));
    page.table(
        &["pose", "rotation error (deg)", "translation error (mm)"],
        &[
            vec![
                "RANSAC".into(),
                format!("{:.3}", r.coarse_error_deg_mm.0),
                format!("{:.3}", r.coarse_error_deg_mm.1),
            ],
            vec![
                "after ICP".into(),
                format!("{:.3}", r.final_error_deg_mm.0),
                format!("{:.3}", r.final_error_deg_mm.1),
            ],
        ],
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_views_of_the_bracket_align_from_the_identity() {
        for seed in [11, 21, 31] {
            let r = run_register_demo(&RegisterDemoParams {
                seed,
                ..Default::default()
            })
            .unwrap();
            eprintln!("{r:?}");
            assert!(
                (r.view_separation_deg - 40.0).abs() < 1.0,
                "views {} deg apart",
                r.view_separation_deg
            );
            assert!(
                r.points.0 > 5_000 && r.points.1 > 5_000,
                "both views see the part: {:?}",
                r.points
            );
            // The RANSAC pose only has to land in ICP's basin on this small part (measured
            // 0.5-4.1 deg over these seeds; the 2 deg is for the bunny pairs, where
            // marr is 7/7 under 2 deg); ICP then reaches the bunny targets (0.25 deg /
            // 0.5 mm).
            assert!(
                r.coarse_error_deg_mm.0 < 10.0,
                "seed {seed}: RANSAC pose {:?} (deg, mm) off",
                r.coarse_error_deg_mm
            );
            assert!(
                r.final_error_deg_mm.0 < 0.25 && r.final_error_deg_mm.1 < 0.5,
                "seed {seed}: refined pose {:?} (deg, mm) off",
                r.final_error_deg_mm
            );
        }
    }
}
