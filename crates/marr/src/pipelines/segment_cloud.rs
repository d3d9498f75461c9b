//! `marr segment CLOUD --out DIR` for unorganised clouds (issue 14 item 7): the seed-003
//! region growing over a k-NN graph ([`marr_segment::cloud::segment_cloud`]).
//!
//! [`run_segment_any`] reads the input once to see what it holds: a range image (or a mesh,
//! which is refused) goes to [`super::segment::run_segment`] unchanged; an unorganised
//! cloud (PLY, PCD, XYZ, ...) is segmented here and `DIR` gets:
//!
//! - `segments.ply`: every input point in input order, coloured by label
//!   ([`crate::render::label_color`]; unlabelled points grey) with an `int label` field
//!   (0 = no surface), so that `marr eval-seg --gt GT.ply --seg segments.ply` can compare
//!   point by point;
//! - `report.json`: [`CloudSegmentReport`]: the regions (type and parameters of the
//!   specialised surface, point counts, residuals), the `tau` used and where it came from
//!   (`tau_source`: `measured` from the cloud's noise, `default` 0.6 mm when nothing could
//!   be measured, `given` by `--tau`), diagnostics and timings;
//! - `index.html` with `view.js` and the viewer's assets: the report page
//!   ([`crate::pipelines::pages::cloud_segment_scene`]): the facts, a 3D view of the points
//!   by segment (legend: label and surface kind) and links to the files.
//!
//! No label pictures (there is no pixel grid) and no B-rep / STEP: the B-rep's curves and
//! loops are traced along region boundaries on the pixel grid (`marr_segment::brep`), which
//! an unorganised cloud does not have; `report.json` says so in `brep`. The set is written
//! whole or not at all, as for range images ([`marr_io::output::OutputDir`]).

use super::segment::{parse_params, SegmentJob, SegmentPipelineError, SegmentReport};
use crate::render::label_color;
use marr_geom::PointCloud;
use marr_io::output::OutputDir;
use marr_io::{Document, Geometry, WriteOptions};
use marr_segment::cloud::{segment_cloud, CloudSegmentParams, CloudTau};
use marr_segment::specialize::Specialised;
use marr_segment::SegmentParams;
use serde::Serialize;
#[cfg(test)]
use std::path::PathBuf;
use std::time::Instant;

/// The data files [`run_segment_any`] writes for an unorganised cloud (beside its report
/// page).
pub const CLOUD_SEGMENT_OUTPUTS: [&str; 2] = ["segments.ply", "report.json"];

/// Why an unorganised cloud has no B-rep (in `report.json`).
pub const CLOUD_BREP_NOTE: &str = "not built: the B-rep traces region boundaries on a pixel \
     grid; segment an organised range image for brep.json and model.step";

/// Grey of unlabelled points in `segments.ply`.
const UNLABELLED_GREY: [u8; 4] = [128, 128, 128, 255];

/// One region of `report.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CloudRegionReport {
    /// Label in `segments.ply`.
    pub label: u32,
    /// Surface type: `plane`, `cylinder`, `cone`, `sphere`, `ellipsoid`, `quadric`.
    pub kind: &'static str,
    /// The specialised surface with its parameters (cloud frame, metres, radians).
    pub surface: Specialised,
    /// Whether the specific type replaced the general quadric of the growing stage.
    pub specialised: bool,
    /// Points.
    pub points: usize,
    /// RMS residual of `surface` (metres).
    pub rms_m: f64,
    /// Largest residual (metres).
    pub max_m: f64,
}

/// Wall-clock seconds per stage.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct CloudSegmentTimings {
    /// Reading the input.
    pub read_s: f64,
    /// Segmentation, specialisation included.
    pub segment_s: f64,
    /// Segmentation stages.
    pub segment_stages: marr_segment::grow::StageTimings,
    /// Writing the outputs.
    pub write_s: f64,
}

/// `report.json` of an unorganised cloud.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CloudSegmentReport {
    /// Input file.
    pub input: String,
    /// Always `unorganised`.
    pub geometry: &'static str,
    /// Input points.
    pub points: usize,
    /// Labelled points.
    pub labelled_points: usize,
    /// The distance threshold tau used (metres).
    pub tau_used_m: f64,
    /// How tau was chosen (`measured`, `spacing_floor`, `default`, `given`) and the noise
    /// measured.
    pub tau: CloudTau,
    /// Regions.
    pub regions: Vec<CloudRegionReport>,
    /// Why there is no B-rep ([`CLOUD_BREP_NOTE`]).
    pub brep: &'static str,
    /// The engine's counts.
    pub diagnostics: marr_segment::SegmentDiagnostics,
    /// The cloud front end's counts.
    pub cloud: marr_segment::cloud::CloudDiagnostics,
    /// Timings.
    pub timings: CloudSegmentTimings,
    /// The parameters used.
    pub params: serde_json::Value,
    /// Files written.
    pub outputs: Vec<String>,
}

/// What [`run_segment_any`] did.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum SegmentOutcome {
    /// A range image: the full pipeline of [`super::segment::run_segment`].
    Range(Box<SegmentReport>),
    /// An unorganised cloud (module docs).
    Cloud(Box<CloudSegmentReport>),
}

/// Segments a range image or an unorganised cloud (module docs). The parameter file's
/// `segment` part applies to both; `--tau` (`job.tau_m`) is used as given.
///
/// # Errors
/// As [`super::segment::run_segment`]; for a cloud also the typed errors of
/// [`segment_cloud`] (empty cloud, non-finite points, too few points).
pub fn run_segment_any(job: &SegmentJob) -> Result<SegmentOutcome, SegmentPipelineError> {
    let seg_params = match &job.params_file {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| SegmentPipelineError::Params {
                path: p.clone(),
                reason: e.to_string(),
            })?;
            parse_params(&text, p)?.0
        }
        None => SegmentParams::default(),
    };
    let seg_params = match job.tau_m {
        Some(tau) => SegmentParams {
            tau_m: tau,
            tau_from_seeds: false,
            ..seg_params
        },
        None => seg_params,
    };
    seg_params.validate()?;
    // Outputs are checked before any work (every name either path may write).
    let set = super::segment::check_outputs(job)?;
    let t = Instant::now();
    let doc = marr_io::read_path(&job.input, &job.read_options)?;
    let Geometry::Cloud(cloud) = doc.geometry else {
        // A range image (or a mesh, which it refuses): the range pipeline, which reads
        // the file again (a second read of an organised file, tens of milliseconds).
        drop(set);
        return Ok(SegmentOutcome::Range(Box::new(
            super::segment::run_segment(job)?,
        )));
    };
    let read_s = t.elapsed().as_secs_f64();
    let params = CloudSegmentParams {
        segment: seg_params,
        ..Default::default()
    };
    let report = segment_cloud_to_dir(job, &cloud, &params, set, read_s)?;
    Ok(SegmentOutcome::Cloud(Box::new(report)))
}

/// The coloured, labelled copy of `cloud` written as `segments.ply` (module docs).
pub fn labelled_cloud(cloud: &PointCloud, labels: &[u32]) -> PointCloud {
    let mut out = PointCloud::from_points(cloud.points.clone());
    out.colors = Some(
        labels
            .iter()
            .map(|&l| {
                if l == 0 {
                    UNLABELLED_GREY
                } else {
                    let c = label_color(l).0;
                    [c[0], c[1], c[2], 255]
                }
            })
            .collect(),
    );
    out.labels = Some(labels.to_vec());
    out.viewpoint = cloud.viewpoint;
    out
}

fn segment_cloud_to_dir(
    job: &SegmentJob,
    cloud: &PointCloud,
    params: &CloudSegmentParams,
    set: OutputDir,
    read_s: f64,
) -> Result<CloudSegmentReport, SegmentPipelineError> {
    let t = Instant::now();
    let seg = segment_cloud(cloud, params)?;
    let mut timings = CloudSegmentTimings {
        read_s,
        segment_s: t.elapsed().as_secs_f64(),
        segment_stages: seg.timings,
        ..Default::default()
    };
    let t = Instant::now();
    let out = |name: &str| job.out_dir.join(name);
    let write_err = |name: &str, reason: String| SegmentPipelineError::Write {
        path: out(name),
        reason,
    };
    marr_io::write_path(
        &Document::new(Geometry::Cloud(labelled_cloud(
            cloud,
            &seg.partition.labels,
        ))),
        &set.path("segments.ply"),
        &WriteOptions::default(),
    )?;
    // The report page: the points by segment, with the surface kinds in the legend.
    let kinds: Vec<(u32, &'static str)> = seg
        .partition
        .regions
        .iter()
        .zip(&seg.surfaces)
        .map(|(r, s)| (r.label, s.surface.kind()))
        .collect();
    let name = job.input.file_name().map_or_else(
        || job.input.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let mut scene = crate::pipelines::pages::cloud_segment_scene(
        &format!("segments of {name}"),
        cloud,
        &seg.partition.labels,
        &kinds,
    );
    scene.link("segments.ply", "segments.ply (the labelled points, full)");
    let labelled = seg.partition.labelled_count();
    let page = crate::pipelines::pages::ReportPage {
        title: format!("marr segment {name}"),
        facts: vec![
            ("input".to_string(), job.input.display().to_string()),
            (
                "cloud".into(),
                format!(
                    "unorganised, {} points, {labelled} labelled ({:.1} %)",
                    cloud.len(),
                    100.0 * labelled as f64 / cloud.len().max(1) as f64
                ),
            ),
            (
                "tau used".into(),
                format!(
                    "{:.3} mm ({})",
                    seg.tau.tau_m * 1e3,
                    serde_json::to_value(seg.tau.source)
                        .ok()
                        .and_then(|v| v.as_str().map(String::from))
                        .unwrap_or_default()
                ),
            ),
            (
                "surfaces".into(),
                format!(
                    "{} ({})",
                    kinds.len(),
                    crate::pipelines::pages::kind_counts(kinds.iter().map(|(_, k)| *k))
                ),
            ),
            ("B-rep".into(), CLOUD_BREP_NOTE.into()),
        ],
        pictures: Vec::new(),
        heading: "Points by segment".into(),
        scene: &scene,
        files: CLOUD_SEGMENT_OUTPUTS
            .iter()
            .map(|s| s.to_string())
            .collect(),
    };
    let page_files = crate::pipelines::pages::report_page_files(&page)
        .map_err(|e| write_err("index.html", e.to_string()))?;
    let mut outputs = Vec::new();
    for (f, bytes) in &page_files {
        std::fs::write(set.path(f), bytes).map_err(|e| write_err(f, e.to_string()))?;
        outputs.push(f.clone());
    }
    let outputs: Vec<String> = std::iter::once("segments.ply".to_string())
        .chain(outputs)
        .chain(std::iter::once("report.json".to_string()))
        .map(|n| out(&n).display().to_string())
        .collect();
    timings.write_s = t.elapsed().as_secs_f64();
    let report = CloudSegmentReport {
        input: job.input.display().to_string(),
        geometry: "unorganised",
        points: cloud.len(),
        labelled_points: seg.partition.labelled_count(),
        tau_used_m: seg.tau.tau_m,
        tau: seg.tau,
        regions: seg
            .partition
            .regions
            .iter()
            .zip(&seg.surfaces)
            .map(|(r, s)| CloudRegionReport {
                label: r.label,
                kind: s.surface.kind(),
                surface: s.surface.clone(),
                specialised: s.accepted,
                points: r.pixels.len(),
                rms_m: s.rms_m,
                max_m: s.max_m,
            })
            .collect(),
        brep: CLOUD_BREP_NOTE,
        diagnostics: seg.diagnostics,
        cloud: seg.cloud,
        timings,
        params: serde_json::to_value(params).unwrap_or(serde_json::Value::Null),
        outputs,
    };
    let json =
        serde_json::to_vec_pretty(&report).map_err(|e| write_err("report.json", e.to_string()))?;
    std::fs::write(set.path("report.json"), json)
        .map_err(|e| write_err("report.json", e.to_string()))?;
    set.commit()?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::pipelines::eval_seg::{evaluate_any, EvalSegRequest};
    use marr_io::ReadOptions;

    fn job(input: PathBuf, out_dir: PathBuf) -> SegmentJob {
        SegmentJob {
            input,
            out_dir,
            params_file: None,
            overwrite: false,
            read_options: ReadOptions::default(),
            tau_m: None,
        }
    }

    /// The shuffled bench view through `marr segment`'s pipeline and `marr eval-seg` on the
    /// point labels: all 5 surfaces correct at T = 0.8, the cylinder and sphere typed.
    #[test]
    fn shuffled_bench_view_to_segments_ply_and_point_label_scores() {
        let dir = marr_testkit::temp_dir("segment-cloud");
        let scan = marr_sim::analytic::segmentation_bench_scene(0.5e-3, 1).unwrap();
        let gt = marr_sim::analytic::unorganised_cloud(&scan, 7);
        let gt_path = dir.join("gt.ply");
        marr_io::write_path(
            &Document::new(Geometry::Cloud(gt)),
            &gt_path,
            &WriteOptions::default(),
        )
        .unwrap();
        let out = dir.join("seg");
        let SegmentOutcome::Cloud(r) = run_segment_any(&job(gt_path.clone(), out.clone())).unwrap()
        else {
            panic!("an unorganised cloud must take the cloud path");
        };
        assert_eq!(r.tau.source, marr_segment::cloud::TauSource::Measured);
        let kinds: Vec<&str> = r.regions.iter().map(|s| s.kind).collect();
        assert!(
            kinds.contains(&"cylinder") && kinds.contains(&"sphere"),
            "{kinds:?}"
        );
        for f in CLOUD_SEGMENT_OUTPUTS {
            assert!(out.join(f).exists(), "{f} written");
        }
        let report: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
        assert_eq!(report["brep"], CLOUD_BREP_NOTE);
        let e = evaluate_any(
            &gt_path,
            &out.join("segments.ply"),
            None,
            &EvalSegRequest {
                min_gt_region_px: 200,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(
            e.scores.correct,
            5,
            "eval-seg on point labels: {:?}",
            e.scores.counts()
        );
        // The two roof planes (40 degrees apart) are the only planes adjacent in the k-NN
        // graph (the roof stands 16-60 mm above the floor); 0.5 mm noise on ~20,000 points
        // a plane fixes their angle to hundredths of a degree.
        assert_eq!(e.scores.angle_pairs.len(), 1, "{:?}", e.scores.angle_pairs);
        assert!(
            e.scores.angle_pairs[0].error_deg < 0.1,
            "roof angle error {:?}",
            e.scores.angle_pairs[0]
        );
        // A second run without --force is refused before any work.
        assert!(run_segment_any(&job(gt_path, out)).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn organised_input_takes_the_range_path_and_empty_cloud_is_a_typed_error() {
        let dir = marr_testkit::temp_dir("segment-any");
        let plane = marr_sim::analytic::AnalyticSurface::Plane {
            point: nalgebra::Point3::new(0.0, 0.0, 1.0),
            normal: -nalgebra::Vector3::z(),
        };
        let p = marr_sim::analytic::AnalyticScanParams {
            width: 64,
            height: 64,
            sensor: marr_geom::SensorModel::Orthographic {
                x0: -0.032,
                y0: -0.032,
                dx: 1e-3,
                dy: 1e-3,
            },
            noise_sigma_m: 0.2e-3,
            ..Default::default()
        };
        let scan = marr_sim::analytic::scan_range_image(&plane, &p).unwrap();
        let range = dir.join("plane.pcd");
        marr_io::write_path(
            &Document::new(Geometry::Range(scan.image)),
            &range,
            &WriteOptions::default(),
        )
        .unwrap();
        let r = run_segment_any(&job(range, dir.join("range-out"))).unwrap();
        assert!(matches!(r, SegmentOutcome::Range(_)));
        assert!(dir.join("range-out/labels.png").exists());
        let empty = dir.join("empty.xyz");
        std::fs::write(&empty, "").unwrap();
        let e = run_segment_any(&job(empty, dir.join("empty-out")));
        assert!(
            matches!(
                e,
                Err(SegmentPipelineError::Segment(
                    marr_segment::SegmentError::EmptyCloud
                )) | Err(SegmentPipelineError::Io(_))
            ),
            "{e:?}"
        );
        assert!(
            !dir.join("empty-out").exists(),
            "a failed run leaves no directory"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
