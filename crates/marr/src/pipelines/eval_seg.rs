//! `marr eval-seg --gt GT --seg LABELS [--range RANGE] [--tolerance 0.8] [--sweep PNG]
//! [--json]`: the Hoover et al. (1996) segmentation metrics between two label images.
//!
//! [`evaluate_label_images`] reads two 16-bit (or 8-bit) grey PNG label images (0 = no
//! label; `marr scan` writes the ground truth, `marr segment` the machine labels), optionally
//! the range image they label (any organised format `marr_io` reads) for the angle error,
//! and scores them with [`marr_segment::hoover`]: correct detections, over- and
//! under-segmentations, missed and noise regions at the compare tolerance, the mean angle
//! error between adjacent correctly detected planes, and optionally the sweep
//! `T = 0.51 .. 0.95`. [`sweep_plot`] draws the five curves against `T`;
//! [`format_report`] prints the human-readable table.
//!
//! **Ground-truth regions.** By default a ground-truth region is a connected patch of one
//! label ([`GtRegions::Connected`]), as in Hoover et al., whose regions are connected
//! sets of pixels: a label image from CAD surface ids (`marr scan`) gives one id to every
//! visible patch of a face the view splits apart, and no region-based segmenter can cover
//! such a label with one region. Region ids in the report are then the components' ids
//! (raster order); [`GtRegions::Labels`] (`--gt-as-labels`) keeps the labels as they are.
//!
//! **Planes for the angle error.** Without surface ground truth, the planes are found from
//! the range image: a region (ground truth or machine) is a plane when the RMS residual of
//! its total-least-squares plane is at most [`EvalSegRequest::plane_max_rms_m`], and its
//! normal is that plane's, turned toward the sensor.
//!
//! **The plot** is `marr-viz`'s [`crate::render::curve_plot`].

use crate::render::{curve_plot, Curve, CurvePlot};
use image::RgbImage;
use marr_io::{Geometry, IoError, ReadOptions};
use marr_segment::hoover::{
    connected_regions, plane_normals_from_points, plane_normals_from_range, sweep_tolerances,
    HooverCounts, HooverParams, HooverScores, OverlapTable, PlaneNormals,
};
use marr_segment::SegmentError;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Errors of the evaluation pipeline.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvalSegError {
    /// A label PNG cannot be read or is not grey.
    #[error("cannot read label image {path}: {reason}")]
    LabelPng {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// The two images (or the range image) differ in size.
    #[error("size mismatch: {what}")]
    SizeMismatch {
        /// Which sizes.
        what: String,
    },
    /// The range image cannot be read.
    #[error(transparent)]
    Io(#[from] IoError),
    /// The range file holds no organised range image.
    #[error("{path}: expected an organised range image, got {kind}")]
    NotRange {
        /// The file.
        path: PathBuf,
        /// What it holds.
        kind: String,
    },
    /// Bad parameters for the metrics.
    #[error(transparent)]
    Segment(#[from] SegmentError),
    /// Writing the plot failed.
    #[error("cannot write plot {path}: {reason}")]
    Plot {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
}

pub use marr_io::label_png::LabelImage;

/// Reads a 16-bit or 8-bit grey PNG as labels ([`marr_io::label_png::read_label_png`],
/// which refuses a header claiming more pixels than the file can hold).
///
/// # Errors
/// [`EvalSegError::LabelPng`] when the file cannot be read or decoded or is not grey.
pub fn read_label_png(path: &Path) -> Result<LabelImage, EvalSegError> {
    marr_io::label_png::read_label_png(path).map_err(|e| EvalSegError::LabelPng {
        path: path.to_path_buf(),
        reason: label_reason(&e),
    })
}

/// An I/O error's message without the file name [`EvalSegError::LabelPng`] already gives.
fn label_reason(e: &IoError) -> String {
    match e {
        IoError::Io { source, .. } => source.to_string(),
        IoError::Unsupported { what, .. } => what.clone(),
        IoError::Parse { message, .. } => message.clone(),
        other => other.to_string(),
    }
}

/// What to compute.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalSegRequest {
    /// Compare tolerance `T` (`0.5 < T <= 1`; the paper's tables use 0.8).
    pub tolerance: f64,
    /// Ground-truth regions below this many pixels are left out (1 = none).
    pub min_gt_region_px: usize,
    /// Also classify at `T = 0.51, 0.52, ..., 0.95`.
    pub sweep: SweepMode,
    /// Largest RMS plane residual of a region that counts as a plane for the angle error
    /// (metres; module docs). Default 1.5 mm (3 sigma of ABW-like noise).
    pub plane_max_rms_m: f64,
    /// How ground-truth labels become regions (module docs, "Ground-truth regions").
    pub gt_regions: GtRegions,
}

/// How the ground-truth label image is read as regions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GtRegions {
    /// Hoover et al.'s regions: the connected patches of each label
    /// ([`marr_segment::hoover::connected_regions`]), joined across runs of at most
    /// `max_gap_px` unlabelled pixels.
    Connected {
        /// Longest unlabelled run bridged (pixels).
        max_gap_px: usize,
        /// A patch of fewer pixels is a fragment and left out (its pixels count as
        /// unlabelled) when its label has a larger patch: specks that dropouts along a
        /// grazing rim cut off a face are not regions anyone would draw.
        min_fragment_px: usize,
    },
    /// Every label is one region, connected or not.
    Labels,
}

impl Default for GtRegions {
    /// Connected patches, bridging dropout runs of up to 3 pixels (as the segmenter's
    /// adjacency does, `SegmentParams::max_gap_px`), fragments under 10 pixels left out
    /// (a simulated ABW-like view of the cone part had 13 one- and two-pixel specks of its
    /// single face, each of which would count as a missed region).
    fn default() -> Self {
        GtRegions::Connected {
            max_gap_px: 3,
            min_fragment_px: 10,
        }
    }
}

/// Whether to sweep the tolerance.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SweepMode {
    /// Only the requested tolerance.
    Off,
    /// Also the sweep 0.51 .. 0.95.
    Sweep,
}

impl Default for EvalSegRequest {
    fn default() -> Self {
        Self {
            tolerance: 0.8,
            min_gt_region_px: 1,
            sweep: SweepMode::Off,
            plane_max_rms_m: 1.5e-3,
            gt_regions: GtRegions::default(),
        }
    }
}

/// The result of [`evaluate_label_images`] (the JSON of `marr eval-seg --json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    /// Ground-truth file.
    pub gt_path: PathBuf,
    /// Machine-segmentation file.
    pub seg_path: PathBuf,
    /// Range image used for the angle error, if any.
    pub range_path: Option<PathBuf>,
    /// Image size.
    pub width: usize,
    /// Image size.
    pub height: usize,
    /// Scores at the requested tolerance.
    pub scores: HooverScores,
    /// The five counts at `T = 0.51 .. 0.95` (empty without a sweep).
    pub sweep: Vec<HooverCounts>,
}

/// Scores two label images in memory (see [`evaluate_label_images`]).
///
/// # Errors
/// [`EvalSegError::SizeMismatch`], [`EvalSegError::Segment`] for a bad tolerance.
pub fn evaluate_labels(
    gt: &LabelImage,
    seg: &LabelImage,
    range: Option<&marr_geom::RangeImage>,
    req: &EvalSegRequest,
) -> Result<(HooverScores, Vec<HooverCounts>), EvalSegError> {
    if (gt.width, gt.height) != (seg.width, seg.height) {
        return Err(EvalSegError::SizeMismatch {
            what: format!(
                "ground truth {} x {}, segmentation {} x {}",
                gt.width, gt.height, seg.width, seg.height
            ),
        });
    }
    let params = HooverParams {
        tolerance: req.tolerance,
        min_gt_region_px: req.min_gt_region_px,
    };
    params.validate()?;
    let split;
    let gt = match req.gt_regions {
        GtRegions::Labels => gt,
        GtRegions::Connected {
            max_gap_px,
            min_fragment_px,
        } => {
            let mut labels = connected_regions(&gt.labels, gt.width, gt.height, max_gap_px)?;
            // Patch sizes, and the largest patch per original label.
            let n = labels.iter().copied().max().unwrap_or(0) as usize;
            let mut size = vec![0usize; n + 1];
            let mut label_of = vec![0u32; n + 1];
            for (i, &l) in labels.iter().enumerate() {
                size[l as usize] += 1;
                label_of[l as usize] = gt.labels[i];
            }
            let mut largest: std::collections::HashMap<u32, usize> = Default::default();
            for k in 1..=n {
                let e = largest.entry(label_of[k]).or_default();
                *e = (*e).max(size[k]);
            }
            for l in labels.iter_mut() {
                let k = *l as usize;
                if k != 0 && size[k] < min_fragment_px && largest[&label_of[k]] > size[k] {
                    *l = 0;
                }
            }
            split = LabelImage {
                width: gt.width,
                height: gt.height,
                labels,
            };
            &split
        }
    };
    let normals = match range {
        Some(img) => {
            if (img.width, img.height) != (gt.width, gt.height) {
                return Err(EvalSegError::SizeMismatch {
                    what: format!(
                        "range image {} x {}, labels {} x {}",
                        img.width, img.height, gt.width, gt.height
                    ),
                });
            }
            Some(PlaneNormals {
                gt: plane_normals_from_range(&gt.labels, img, req.plane_max_rms_m)?,
                seg: plane_normals_from_range(&seg.labels, img, req.plane_max_rms_m)?,
            })
        }
        None => None,
    };
    let table = OverlapTable::new(
        &gt.labels,
        &seg.labels,
        gt.width,
        gt.height,
        params.min_gt_region_px,
    )?;
    let scores = table.classify(params.tolerance, normals.as_ref())?;
    let sweep = match req.sweep {
        SweepMode::Sweep => table.sweep(&sweep_tolerances())?,
        SweepMode::Off => Vec::new(),
    };
    Ok((scores, sweep))
}

/// Reads the ground-truth and machine label PNGs (and the range image, if given) and
/// scores them.
///
/// # Errors
/// [`EvalSegError::LabelPng`], [`EvalSegError::Io`] / [`EvalSegError::NotRange`] for the
/// range file, [`EvalSegError::SizeMismatch`], [`EvalSegError::Segment`] for a bad
/// tolerance.
pub fn evaluate_label_images(
    gt_png: &Path,
    seg_png: &Path,
    range_image: Option<&Path>,
    req: &EvalSegRequest,
) -> Result<EvalReport, EvalSegError> {
    let gt = read_label_png(gt_png)?;
    let seg = read_label_png(seg_png)?;
    let range = match range_image {
        Some(p) => {
            let doc = marr_io::read_path(p, &ReadOptions::default())?;
            match doc.geometry {
                Geometry::Range(img) => Some(img),
                other => {
                    return Err(EvalSegError::NotRange {
                        path: p.to_path_buf(),
                        kind: other.kind().to_string(),
                    })
                }
            }
        }
        None => None,
    };
    let (scores, sweep) = evaluate_labels(&gt, &seg, range.as_ref(), req)?;
    Ok(EvalReport {
        gt_path: gt_png.to_path_buf(),
        seg_path: seg_png.to_path_buf(),
        range_path: range_image.map(Path::to_path_buf),
        width: gt.width,
        height: gt.height,
        scores,
        sweep,
    })
}

/// Whether `path` names a label image (PNG) rather than a labelled cloud.
fn is_png(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"))
}

/// Scores label images ([`evaluate_label_images`]) or, when either file is not a PNG,
/// the per-point labels of two labelled clouds ([`evaluate_point_labels`]).
///
/// # Errors
/// As the two functions.
pub fn evaluate_any(
    gt: &Path,
    seg: &Path,
    range_image: Option<&Path>,
    req: &EvalSegRequest,
) -> Result<EvalReport, EvalSegError> {
    if is_png(gt) && is_png(seg) {
        evaluate_label_images(gt, seg, range_image, req)
    } else {
        evaluate_point_labels(gt, seg, req)
    }
}

/// Neighbours per point of the graph that gives the ground-truth adjacency of the angle
/// error for point labels (as `marr segment`'s default graph on clouds).
pub const POINT_ADJACENCY_K: usize = 10;

/// Reads a cloud and its per-point labels (a PLY `label` field, PCD `label` field).
fn read_labelled_cloud(path: &Path) -> Result<(marr_geom::PointCloud, Vec<u32>), EvalSegError> {
    let doc = marr_io::read_path(path, &ReadOptions::default())?;
    let cloud = match doc.geometry {
        Geometry::Cloud(c) => c,
        Geometry::Range(r) => r.to_cloud(),
        other => {
            return Err(EvalSegError::LabelPng {
                path: path.to_path_buf(),
                reason: format!("holds a {}, expected labelled points", other.kind()),
            })
        }
    };
    let Some(labels) = cloud.labels.clone() else {
        return Err(EvalSegError::LabelPng {
            path: path.to_path_buf(),
            reason: "no per-point `label` field".into(),
        });
    };
    Ok((cloud, labels))
}

/// Scores the per-point labels of two clouds of the same points in the same order (the
/// ground truth, e.g. a simulated view flattened with its labels, and `marr segment`'s
/// `segments.ply`, which keeps every input point in order) with the same Hoover metrics
/// ([`OverlapTable::new_points`]). Labels are taken as regions as they are (the
/// connected-patch split of [`GtRegions::Connected`] is a pixel-grid operation). The
/// angle error uses planes fitted to each label's points (RMS at most
/// `plane_max_rms_m`), turned toward the cloud's viewpoint (or the origin), between
/// labels that are adjacent in the [`POINT_ADJACENCY_K`]-NN graph. The report's `width`
/// is the number of points, `height` 1.
///
/// # Errors
/// [`EvalSegError::LabelPng`] for a file without labelled points,
/// [`EvalSegError::SizeMismatch`] when the point counts differ or a point differs in
/// position by more than 1 um + 1e-6 of its distance from the origin (not the same points
/// in the same order), [`EvalSegError::Segment`] for a bad tolerance.
pub fn evaluate_point_labels(
    gt_path: &Path,
    seg_path: &Path,
    req: &EvalSegRequest,
) -> Result<EvalReport, EvalSegError> {
    let (gt_cloud, gt) = read_labelled_cloud(gt_path)?;
    let (seg_cloud, seg) = read_labelled_cloud(seg_path)?;
    if gt.len() != seg.len() {
        return Err(EvalSegError::SizeMismatch {
            what: format!(
                "ground truth {} points, segmentation {} points",
                gt.len(),
                seg.len()
            ),
        });
    }
    if let Some(i) = (0..gt.len()).find(|&i| {
        let (a, b) = (gt_cloud.points[i], seg_cloud.points[i]);
        let d = (a - b).norm();
        d.is_nan() || d > 1e-6 + 1e-6 * a.coords.norm()
    }) {
        return Err(EvalSegError::SizeMismatch {
            what: format!(
                "point {i} is at {:?} in the ground truth and {:?} in the segmentation \
                 (not the same points in the same order)",
                gt_cloud.points[i].coords.as_slice(),
                seg_cloud.points[i].coords.as_slice()
            ),
        });
    }
    let params = HooverParams {
        tolerance: req.tolerance,
        min_gt_region_px: req.min_gt_region_px,
    };
    params.validate()?;
    let finite = gt_cloud
        .points
        .iter()
        .all(|p| p.coords.iter().all(|c| c.is_finite()));
    let pairs: Vec<(usize, usize)> = if finite && gt.len() > 1 {
        let (off, tgt) = marr_segment::cloud::knn_graph(&gt_cloud.points, POINT_ADJACENCY_K)?;
        (0..gt.len())
            .flat_map(|i| {
                tgt[off[i] as usize..off[i + 1] as usize]
                    .iter()
                    .filter(move |&&j| (j as usize) > i)
                    .map(move |&j| (i, j as usize))
            })
            .collect()
    } else {
        Vec::new()
    };
    let viewpoint = gt_cloud
        .viewpoint
        .map(|v| nalgebra::Point3::from(v.translation.vector))
        .unwrap_or_else(nalgebra::Point3::origin);
    let normals = PlaneNormals {
        gt: plane_normals_from_points(&gt_cloud.points, &gt, req.plane_max_rms_m, &viewpoint),
        seg: plane_normals_from_points(&gt_cloud.points, &seg, req.plane_max_rms_m, &viewpoint),
    };
    let table = OverlapTable::new_points(&gt, &seg, params.min_gt_region_px, &pairs)?;
    let scores = table.classify(params.tolerance, Some(&normals))?;
    let sweep = match req.sweep {
        SweepMode::Sweep => table.sweep(&sweep_tolerances())?,
        SweepMode::Off => Vec::new(),
    };
    Ok(EvalReport {
        gt_path: gt_path.to_path_buf(),
        seg_path: seg_path.to_path_buf(),
        range_path: None,
        width: gt.len(),
        height: 1,
        scores,
        sweep,
    })
}

/// The human-readable summary of a report.
pub fn format_report(r: &EvalReport) -> String {
    let s = &r.scores;
    let mut out = format!(
        "Hoover et al. 1996 at T = {:.2}: {} ground-truth regions ({} excluded), {} machine regions\n\
         correct {}  over {}  under {}  missed {}  noise {}  ({:.1} % correct)\n",
        s.tolerance,
        s.gt_regions,
        s.excluded_gt.len(),
        s.seg_regions,
        s.correct,
        s.over,
        s.under,
        s.missed,
        s.noise,
        100.0 * s.correct_fraction()
    );
    match (s.angle_error_mean_deg, s.angle_error_std_deg) {
        (Some(m), Some(sd)) => out.push_str(&format!(
            "angle error {m:.3} deg (std {sd:.3}) over {} adjacent plane pairs\n",
            s.angle_pairs.len()
        )),
        _ => out.push_str("angle error: no adjacent correctly detected planes\n"),
    }
    if !r.sweep.is_empty() {
        out.push_str("    T  correct  over  under  missed  noise\n");
        for c in &r.sweep {
            out.push_str(&format!(
                "{:.2} {:>8} {:>5} {:>6} {:>7} {:>6}\n",
                c.tolerance, c.correct, c.over, c.under, c.missed, c.noise
            ));
        }
    }
    out
}

/// Colours of the five curves: correct, over, under, missed, noise.
pub const CURVE_COLORS: [[u8; 3]; 5] = [
    [20, 140, 40],
    [30, 90, 220],
    [150, 60, 200],
    [220, 40, 30],
    [230, 150, 0],
];

/// Draws the five counts against the tolerance (x from 0.5 to 1, y from 0 to the largest
/// count), with axes, tick labels and a legend. `width x height` pixels (at least 200 x 150).
pub fn sweep_plot(points: &[HooverCounts], width: u32, height: u32) -> RgbImage {
    let names = ["correct", "over", "under", "missed", "noise"];
    let curves = (0..5)
        .map(|k| Curve {
            name: names[k].to_string(),
            color: CURVE_COLORS[k],
            points: points
                .iter()
                .map(|c| {
                    let v = [c.correct, c.over, c.under, c.missed, c.noise][k];
                    (c.tolerance, v as f64)
                })
                .collect(),
        })
        .collect();
    let plot = CurvePlot {
        x_min: 0.5,
        x_max: 1.0,
        x_ticks: 5,
        x_label: "compare tolerance T".into(),
        curves,
    };
    curve_plot(&plot, width, height)
}

/// Writes [`sweep_plot`] as a PNG (refusing to replace a file unless `overwrite`).
///
/// # Errors
/// [`EvalSegError::Plot`] when the file exists or cannot be written.
pub fn write_sweep_plot(
    points: &[HooverCounts],
    path: &Path,
    overwrite: bool,
) -> Result<(), EvalSegError> {
    let img = sweep_plot(points, 640, 400);
    crate::render::save_png(&img, path, overwrite).map_err(|reason| EvalSegError::Plot {
        path: path.to_path_buf(),
        reason,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn temp(tag: &str) -> PathBuf {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos();
        std::env::temp_dir().join(format!("marr-evalseg-{tag}-{}-{nanos}", std::process::id()))
    }

    fn write_png16(path: &Path, w: u32, h: u32, v: &[u16]) {
        let mut buf = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut buf, w, h);
            enc.set_color(png::ColorType::Grayscale);
            enc.set_depth(png::BitDepth::Sixteen);
            let mut wr = enc.write_header().unwrap();
            let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_be_bytes()).collect();
            wr.write_image_data(&bytes).unwrap();
        }
        std::fs::write(path, buf).unwrap();
    }

    #[test]
    fn label_pngs_scored_and_swept() {
        let dir = temp("rt");
        std::fs::create_dir_all(&dir).unwrap();
        // 20 x 10: GT halves 1 | 2; machine: left half split in two (over), right correct.
        let (w, h) = (20u32, 10u32);
        let mut gt = vec![0u16; 200];
        let mut seg = vec![0u16; 200];
        for r in 0..10 {
            for c in 0..20 {
                let i = r * 20 + c;
                gt[i] = if c < 10 { 1 } else { 2 };
                seg[i] = if c >= 10 {
                    700
                } else if r < 5 {
                    300
                } else {
                    301
                };
            }
        }
        let (gp, sp) = (dir.join("gt.png"), dir.join("seg.png"));
        write_png16(&gp, w, h, &gt);
        write_png16(&sp, w, h, &seg);
        let req = EvalSegRequest {
            sweep: SweepMode::Sweep,
            ..Default::default()
        };
        let rep = evaluate_label_images(&gp, &sp, None, &req).unwrap();
        let s = &rep.scores;
        assert_eq!(
            [s.correct, s.over, s.under, s.missed, s.noise],
            [1, 1, 0, 0, 0]
        );
        assert_eq!(rep.sweep.len(), 45);
        assert!(rep.sweep.iter().all(|c| c.correct == 1 && c.over == 1));
        let text = format_report(&rep);
        assert!(text.contains("correct 1  over 1"), "{text}");
        let json = serde_json::to_string(&rep).unwrap();
        assert!(json.contains("\"class\":\"over\""), "{json}");
        let plot = dir.join("sweep.png");
        write_sweep_plot(&rep.sweep, &plot, false).unwrap();
        assert!(write_sweep_plot(&rep.sweep, &plot, false).is_err());
        let back = image::open(&plot).unwrap().to_rgb8();
        assert_eq!(back.dimensions(), (640, 400));
        // Every colour is in the legend; 'over' (drawn after 'correct' on the same y = 1)
        // and 'noise' (drawn last on y = 0) are curves across the plot.
        let count = |c: [u8; 3]| back.pixels().filter(|p| p.0 == c).count();
        for c in CURVE_COLORS {
            assert!(count(c) >= 40, "legend swatch {c:?}: {} px", count(c));
        }
        assert!(count(CURVE_COLORS[1]) > 500 && count(CURVE_COLORS[4]) > 500);
        // Size mismatch and bad tolerance are typed errors.
        write_png16(&sp, 10, 20, &seg);
        assert!(matches!(
            evaluate_label_images(&gp, &sp, None, &req),
            Err(EvalSegError::SizeMismatch { .. })
        ));
        let bad = EvalSegRequest {
            tolerance: 0.4,
            ..Default::default()
        };
        assert!(matches!(
            evaluate_label_images(&gp, &gp, None, &bad),
            Err(EvalSegError::Segment(_))
        ));
        std::fs::write(&sp, b"not a png").unwrap();
        assert!(matches!(
            evaluate_label_images(&gp, &sp, None, &req),
            Err(EvalSegError::LabelPng { .. })
        ));
        std::fs::remove_dir_all(&dir).ok();
    }

    /// A face that a slot splits into two patches: one label in the ground truth, two
    /// machine regions. As connected patches (the default) both are correct detections; as
    /// labels, the face is over-segmented (each patch is half of it). A 2-pixel dropout run
    /// inside a patch does not split it; a 4-pixel one, beyond `max_gap_px` 3, does.
    #[test]
    fn ground_truth_regions_are_connected_patches() {
        let (w, h) = (30usize, 10usize);
        let mut gt = vec![0u32; w * h];
        let mut seg = vec![0u32; w * h];
        for r in 0..h {
            for c in 0..w {
                let i = r * w + c;
                // Columns 0-11 and 18-29: label 5; the slot 12-17: label 9.
                gt[i] = if (12..18).contains(&c) { 9 } else { 5 };
                seg[i] = if c < 12 {
                    1
                } else if c < 18 {
                    2
                } else {
                    3
                };
            }
        }
        // A 2-px dropout column pair inside the left patch, rows 0-9.
        for r in 0..h {
            gt[r * w + 4] = 0;
            gt[r * w + 5] = 0;
        }
        let img = |labels: Vec<u32>| LabelImage {
            width: w,
            height: h,
            labels,
        };
        let (gti, segi) = (img(gt.clone()), img(seg.clone()));
        let (s, _) = evaluate_labels(&gti, &segi, None, &EvalSegRequest::default()).unwrap();
        assert_eq!(s.gt_regions, 3, "two patches of label 5 and the slot");
        assert_eq!([s.correct, s.over, s.missed], [3, 0, 0]);
        let labels = EvalSegRequest {
            gt_regions: GtRegions::Labels,
            ..Default::default()
        };
        let (s, _) = evaluate_labels(&gti, &segi, None, &labels).unwrap();
        assert_eq!(s.gt_regions, 2);
        assert_eq!([s.correct, s.over], [1, 1]);
        // A 4-px dropout run splits the left patch into two regions.
        let mut gt4 = gt;
        for r in 0..h {
            for c in 4..8 {
                gt4[r * w + c] = 0;
            }
        }
        let split = connected_regions(&gt4, w, h, 3).unwrap();
        let ids: std::collections::BTreeSet<u32> = split.into_iter().filter(|&l| l != 0).collect();
        assert_eq!(ids.len(), 4);
        assert!(connected_regions(&gt4, w, h + 1, 3).is_err());
    }
}
