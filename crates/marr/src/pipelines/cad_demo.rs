//! The CAD half of `marr demo` (seed 000): a model database built from the built-in parts,
//! a cluttered simulated scan of several of them with exact labels, the feature and
//! segmentation stages on it scored against the ground truth, and representation pictures.

use crate::pipelines::curvature::{curvature_for, CurvatureRequest, Estimator};
use crate::pipelines::db::{add_part_or_file, DbAddParams};
use crate::pipelines::demo::Picture;
use crate::pipelines::represent::{represent, RepresentRequest, RepresentSummary};
use crate::render::{label_image, palette_image, scalar_image_with_bar, ColorMap};
use marr_features::hk::{HkClass, HkParams};
use marr_features::normals::{estimate_normals_range_image, RangeNormalParams};
use marr_geom::TriangleMesh;
use marr_segment::grow::{segment_range_image, SegmentParams};
use marr_sim::scene::random_cluttered_scene;
use marr_sim::sensor::{NoiseModel, SimSensor};
use serde::Serialize;
use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

/// Parameters of [`run_cad_demo`].
#[derive(Debug, Clone, PartialEq)]
pub struct CadDemoParams {
    /// Built-in parts stored in the database and dropped on the table.
    pub parts: Vec<String>,
    /// Copies placed in the cluttered scene.
    pub placed: usize,
    /// Seed of the placement and the noise.
    pub seed: u64,
    /// Camera elevation above the table (radians).
    pub elevation_rad: f64,
    /// Views per part in the database (for the recognition section; default 60).
    pub views: usize,
}

impl Default for CadDemoParams {
    fn default() -> Self {
        Self {
            parts: [
                "block-holes",
                "stepped-shaft",
                "cone",
                "sphere",
                "l-bracket",
                "torus",
                "block-pocket",
                "cylinder",
            ]
            .iter()
            .map(|s| s.to_string())
            .collect(),
            placed: 6,
            seed: 3,
            elevation_rad: 55f64.to_radians(),
            views: 60,
        }
    }
}

/// Errors of the CAD demo.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CadDemoError {
    /// A stage failed; the message names it.
    #[error("{stage}: {message}")]
    Stage {
        /// Which stage.
        stage: &'static str,
        /// What went wrong.
        message: String,
    },
}

fn stage<E: std::fmt::Display>(stage: &'static str) -> impl Fn(E) -> CadDemoError {
    move |e| CadDemoError::Stage {
        stage,
        message: e.to_string(),
    }
}

/// Scores of the cluttered scan against its ground truth.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct CadDemoReport {
    /// Objects stored in the database, with the representations each got.
    pub database: Vec<(String, Vec<String>)>,
    /// Placed copies (part name per copy).
    pub placed: Vec<String>,
    /// Image size and valid pixels.
    pub valid_pixels: usize,
    /// Median angle between estimated and true normals over pixels away from label edges (deg).
    pub normal_error_median_deg: f64,
    /// HK class counts on the scan.
    pub hk_counts: Vec<(String, usize)>,
    /// Ground-truth surfaces visible with at least 200 pixels.
    pub gt_regions: usize,
    /// Segmentation regions.
    pub segmented_regions: usize,
    /// Ground-truth surfaces matched one-to-one by a region at 80% mutual overlap (Hoover
    /// et al.'s correct detection at T = 0.8).
    pub correctly_detected: usize,
    /// Per-stage seconds.
    pub timings: Vec<(String, f64)>,
    /// Representation summaries of two parts shown in pictures.
    pub representations: Vec<RepresentSummary>,
    /// Recognition of each object hypothesis of the cluttered scan against the database.
    pub recognition: Vec<RecognisedPart>,
}

/// One object hypothesis of the cluttered scan, recognised and scored against the truth.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RecognisedPart {
    /// Pixels of the hypothesis.
    pub pixels: usize,
    /// The placed part most of its pixels belong to (ground truth).
    pub truth: Option<String>,
    /// What recognition answered.
    pub recognised: Option<String>,
    /// Verification score.
    pub score: f64,
    /// ADD-S of the found pose against the true one (metres), when the object is right.
    pub add_s_m: Option<f64>,
    /// ADD-S as a fraction of the part's diameter.
    pub add_s_fraction: Option<f64>,
    /// Rotation error (degrees; symmetric parts have several right answers: see ADD-S).
    pub rotation_error_deg: Option<f64>,
    /// Translation error (metres).
    pub translation_error_m: Option<f64>,
    /// Seconds for this hypothesis.
    pub seconds: f64,
}

/// Everything the CAD demo produced.
#[derive(Debug, Clone)]
pub struct CadDemoOutput {
    /// Scores and timings.
    pub report: CadDemoReport,
    /// The simulated cluttered scan.
    pub scan: marr_geom::RangeImage,
    /// Pictures.
    pub pictures: Vec<Picture>,
    /// The segmentation's label of each pixel of `scan` (row-major; 0 = none).
    pub segment_labels: Vec<u32>,
}

use marr_geom::median::median_finite as median;

/// Hoover et al.'s correct detections at tolerance `t`: pairs (ground-truth region, machine
/// region) each covering at least `t` of the other.
pub fn correct_detections(gt: &[u32], seg: &[u32], min_px: usize, t: f64) -> (usize, usize) {
    let mut gt_n: HashMap<u32, usize> = HashMap::new();
    let mut seg_n: HashMap<u32, usize> = HashMap::new();
    let mut both: HashMap<(u32, u32), usize> = HashMap::new();
    for (&g, &s) in gt.iter().zip(seg) {
        if g != 0 {
            *gt_n.entry(g).or_default() += 1;
        }
        if s != 0 {
            *seg_n.entry(s).or_default() += 1;
        }
        if g != 0 && s != 0 {
            *both.entry((g, s)).or_default() += 1;
        }
    }
    let big: usize = gt_n.values().filter(|&&n| n >= min_px).count();
    let correct = both
        .iter()
        .filter(|(&(g, s), &n)| {
            let (ng, ns) = (gt_n[&g], seg_n[&s]);
            ng >= min_px && n as f64 >= t * ng as f64 && n as f64 >= t * ns as f64
        })
        .count();
    (correct, big)
}

/// The file names of the pictures [`run_cad_demo`] draws (`marr demo` checks them before
/// the work).
pub const PICTURE_FILES: [&str; 11] = [
    "stepped-shaft_egi.png",
    "stepped-shaft_gc.png",
    "block-pocket_edges.png",
    "block-pocket_model.png",
    "clutter_depth.png",
    "clutter_truth.png",
    "clutter_normals.png",
    "clutter_shape_index.png",
    "clutter_hk.png",
    "clutter_segments.png",
    "clutter_recognised.png",
];

/// Runs the CAD demo; the database is written at `db_path` (which must not exist yet).
///
/// # Errors
/// [`CadDemoError`] naming the stage that failed.
pub fn run_cad_demo(db_path: &Path, params: &CadDemoParams) -> Result<CadDemoOutput, CadDemoError> {
    let mut timings = Vec::new();
    let t = Instant::now();
    let mut database = Vec::new();
    for name in &params.parts {
        let r = add_part_or_file(
            db_path,
            name,
            &DbAddParams {
                views: params.views,
                ..Default::default()
            },
        )
        .map_err(stage("model database"))?;
        database.push((
            r.name.clone(),
            r.representations.iter().map(|s| s.kind.clone()).collect(),
        ));
    }
    timings.push((
        format!(
            "model database ({} parts, all representations)",
            params.parts.len()
        ),
        t.elapsed().as_secs_f64(),
    ));

    let t = Instant::now();
    let meshes: Vec<TriangleMesh> = params
        .parts
        .iter()
        .map(|n| {
            marr_sim::parts::by_name(n)
                .ok_or_else(|| CadDemoError::Stage {
                    stage: "parts",
                    message: format!("unknown part {n}"),
                })?
                .build()
                .map(|p| p.mesh)
                .map_err(stage("parts"))
        })
        .collect::<Result<_, _>>()?;
    let clutter = random_cluttered_scene(&meshes, params.placed, params.seed)
        .map_err(stage("cluttered scene"))?;
    let pose = clutter.view_from_elevation(params.elevation_rad);
    let scan = clutter
        .scene
        .scan(
            &SimSensor::PRIMESENSE_VGA,
            &pose,
            &NoiseModel::abw_like(params.seed),
        )
        .map_err(stage("range sensor"))?;
    timings.push((
        "simulate cluttered scan (ABW-like noise)".into(),
        t.elapsed().as_secs_f64(),
    ));
    let img = &scan.image;
    let (w, h) = (img.width, img.height);
    let gt = img.labels.clone().unwrap_or_else(|| vec![0; w * h]);

    let t = Instant::now();
    let normals = estimate_normals_range_image(img, &RangeNormalParams::default())
        .map_err(stage("normals"))?;
    timings.push(("normals (5x5 window PCA)".into(), t.elapsed().as_secs_f64()));
    let interior = |i: usize| {
        let (r, c) = (i / w, i % w);
        r >= 2
            && c >= 2
            && r + 2 < h
            && c + 2 < w
            && (0..25).all(|k| gt[(r + k / 5 - 2) * w + c + k % 5 - 2] == gt[i])
    };
    let nerr = (0..w * h)
        .filter(|&i| img.valid[i] && gt[i] != 0 && interior(i))
        .map(|i| {
            normals.normals[i]
                .dot(&scan.normal[i])
                .clamp(-1.0, 1.0)
                .acos()
                .to_degrees()
        })
        .collect();

    let t = Instant::now();
    // Parts are centimetres across: curvatures are tens of 1/m, so the HK thresholds scale up
    // from the 0.1-1 m defaults.
    let req = CurvatureRequest {
        estimator: Some(Estimator::Bicubic),
        smooth_iterations: 15,
        planar_threshold: 3.0,
        hk: HkParams {
            h_inner: 3.0,
            h_outer: 8.0,
            k_inner: 30.0,
            k_outer: 100.0,
            ..Default::default()
        },
        ..Default::default()
    };
    let curv =
        curvature_for(&marr_io::Geometry::Range(img.clone()), &req).map_err(stage("curvature"))?;
    timings.push((
        "curvature (bicubic 5x5 + 15 smoothing) + HK".into(),
        t.elapsed().as_secs_f64(),
    ));

    let t = Instant::now();
    // tau is the 95th-percentile residual of the sensor (seed 003): 2 sigma of the ABW-like
    // 0.5 mm noise, where the paper's 0.6 mm default would reject a third of the table.
    let seg_params = SegmentParams {
        tau_m: 2.0 * NoiseModel::abw_like(params.seed).gaussian_sigma_m,
        ..Default::default()
    };
    let seg = segment_range_image(img, &seg_params).map_err(stage("segmentation"))?;
    timings.push((
        "segmentation (seed 003 region growing)".into(),
        t.elapsed().as_secs_f64(),
    ));
    let (correct, gt_regions) = correct_detections(&gt, &seg.partition.labels, 200, 0.8);

    let t = Instant::now();
    let mut representations = Vec::new();
    let mut pictures = Vec::new();
    for (name, req, pics) in [
        (
            "stepped-shaft",
            RepresentRequest {
                egi_level: Some(3),
                gc: true,
                edges: false,
                ..Default::default()
            },
            ["egi.png", "gc.png"],
        ),
        (
            "block-pocket",
            RepresentRequest {
                egi_level: None,
                gc: false,
                edges: true,
                ..Default::default()
            },
            ["edges.png", "model.png"],
        ),
    ] {
        if let Some(spec) = marr_sim::parts::by_name(name) {
            let part = spec.build().map_err(stage("parts"))?;
            let out = represent(
                name,
                &part.mesh,
                &RepresentRequest {
                    picture_px: 360,
                    ..req
                },
            );
            for p in out
                .pictures
                .into_iter()
                .filter(|p| pics.contains(&p.file.as_str()))
            {
                pictures.push(Picture {
                    file: format!("{name}_{}", p.file),
                    caption: format!("{name}: {}", p.caption),
                    image: p.image,
                });
            }
            representations.push(out.summary);
        }
    }
    timings.push(("representation pictures".into(), t.elapsed().as_secs_f64()));

    let depth = img.depth_map();
    let seg_px = seg.partition.labels.clone();
    let segment_labels = seg_px.clone();
    let normal_rgb = crate::render::normal_colors(&normals.normals);
    let mut pics = vec![
        Picture {
            file: "clutter_depth.png".into(),
            caption: "cluttered scan: depth (m)".into(),
            image: scalar_image_with_bar(&depth, w, h, ColorMap::Turbo, None, "depth", "m"),
        },
        Picture {
            file: "clutter_truth.png".into(),
            caption: "ground-truth surfaces".into(),
            image: label_image(&gt, w, h),
        },
        Picture {
            file: "clutter_normals.png".into(),
            caption: "estimated normals".into(),
            image: palette_image(&normal_rgb, w, h),
        },
    ];
    if let Some(p) = &curv.pictures {
        pics.push(Picture {
            file: "clutter_shape_index.png".into(),
            caption: "shape index".into(),
            image: p.shape_index.clone(),
        });
        pics.push(Picture {
            file: "clutter_hk.png".into(),
            caption: "HK classes".into(),
            image: p.hk.clone(),
        });
    }
    pics.push(Picture {
        file: "clutter_segments.png".into(),
        caption: "segmentation (planes and quadrics)".into(),
        image: label_image(&seg_px, w, h),
    });
    pics.extend(pictures);

    let hk_counts = curv
        .summary
        .hk_counts
        .iter()
        .filter(|(_, n)| *n > 0)
        .cloned()
        .collect();
    let _ = HkClass::Unknown;
    let t = Instant::now();
    let (recognition, rec_picture) = recognise_clutter(db_path, &scan, &clutter, &meshes, params)
        .map_err(stage("recognition"))?;
    timings.push((
        format!(
            "recognition of the cluttered scan ({} views in the database)",
            params.views * params.parts.len()
        ),
        t.elapsed().as_secs_f64(),
    ));
    pics.push(rec_picture);
    let report = CadDemoReport {
        database,
        placed: clutter
            .placed
            .iter()
            .map(|p| params.parts[p.model_index].clone())
            .collect(),
        valid_pixels: img.valid_count(),
        normal_error_median_deg: median(nerr),
        hk_counts,
        gt_regions,
        segmented_regions: seg.partition.regions.len(),
        correctly_detected: correct,
        timings,
        representations,
        recognition,
    };
    Ok(CadDemoOutput {
        report,
        scan: scan.image,
        pictures: pics,
        segment_labels,
    })
}

/// Recognises every object hypothesis of the cluttered scan and scores it against the
/// placed parts (object, ADD-S, rotation and translation error).
fn recognise_clutter(
    db_path: &Path,
    scan: &marr_sim::scene::SimScan,
    clutter: &marr_sim::scene::ClutteredScene,
    meshes: &[TriangleMesh],
    params: &CadDemoParams,
) -> Result<(Vec<RecognisedPart>, Picture), String> {
    use crate::pipelines::recognize::{
        open_recognizer, recognition_picture, recognize_image, ClutterMode, RecognizeOptions,
    };
    let rec = open_recognizer(db_path).map_err(|e| e.to_string())?;
    let opts = RecognizeOptions {
        clutter: ClutterMode::On,
        ..Default::default()
    };
    let report = recognize_image(&rec, &scan.image, &opts).map_err(|e| e.to_string())?;
    let sensor_from_world = scan.world_from_sensor.inverse();
    let mut out = Vec::new();
    let objects = report.objects.clone().unwrap_or_default();
    for (o, pixels) in objects.iter().zip(&report.hypothesis_pixels) {
        // The placed part most of the hypothesis' pixels hit.
        let mut count: HashMap<u32, usize> = HashMap::new();
        for &i in pixels {
            *count.entry(scan.part[i]).or_default() += 1;
        }
        let placed = count
            .iter()
            .filter(|(&p, _)| p != 0)
            .max_by_key(|(&p, &n)| (n, std::cmp::Reverse(p)))
            .and_then(|(&p, _)| clutter.placed.iter().find(|x| x.part_id == p));
        let truth = placed.map(|p| params.parts[p.model_index].clone());
        let mut r = RecognisedPart {
            pixels: o.pixels,
            truth: truth.clone(),
            recognised: o.object.clone(),
            score: o.score,
            add_s_m: None,
            add_s_fraction: None,
            rotation_error_deg: None,
            translation_error_m: None,
            seconds: o.seconds.total,
        };
        if let (Some(p), Some(found), true) = (placed, o.sensor_from_model, truth == o.object) {
            let mesh = &meshes[p.model_index];
            let true_pose = sensor_from_world * p.world_from_part;
            let pts = marr_recognize::metrics::stride_subset(&mesh.vertices, 1000);
            let d = marr_recognize::metrics::add_s(&pts, &found, &true_pose);
            let diameter = mesh.bounding_box().map(|b| b.diagonal()).unwrap_or(1.0);
            let (ang, dist) = marr_geom::transform::pose_difference(&found, &true_pose);
            r.add_s_m = Some(d);
            r.add_s_fraction = Some(d / diameter);
            r.rotation_error_deg = Some(ang.to_degrees());
            r.translation_error_m = Some(dist);
        }
        out.push(r);
    }
    let picture = Picture {
        file: "clutter_recognised.png".into(),
        caption: "recognised parts drawn at their found poses".into(),
        image: recognition_picture(&rec, &scan.image, &report),
    };
    Ok((out, picture))
}

/// Appends the CAD section to the demo page.
pub fn append_html(page: &mut crate::report::HtmlReport, cad: &CadDemoOutput) {
    let r = &cad.report;
    page.heading("CAD models: database, cluttered scan, segmentation, representations");
    page.paragraph(&format!(
        "A model database of {} built-in parts (curvature, EGI, edges, generalized cylinders, part decomposition, per-part EGIs) and a simulated 640 x 480 scan with ABW-like noise (0.5 mm) of {} copies on a table: {}. {} valid pixels.",
        r.database.len(), r.placed.len(), r.placed.join(", "), r.valid_pixels
    ));
    let figs: Vec<(&str, &str)> = cad
        .pictures
        .iter()
        .map(|p| (p.file.as_str(), p.caption.as_str()))
        .collect();
    page.figures(&figs);
    page.table(
        &["measure", "value"],
        &[
            vec![
                "median normal error, patch interiors (deg)".into(),
                format!("{:.3}", r.normal_error_median_deg),
            ],
            vec![
                "ground-truth surfaces (>= 200 px)".into(),
                r.gt_regions.to_string(),
            ],
            vec!["segmented regions".into(), r.segmented_regions.to_string()],
            vec![
                "correct detections at T = 0.8".into(),
                format!(
                    "{} ({:.0}%)",
                    r.correctly_detected,
                    100.0 * r.correctly_detected as f64 / r.gt_regions.max(1) as f64
                ),
            ],
        ],
    );
    let rows: Vec<Vec<String>> = r
        .timings
        .iter()
        .map(|(n, s)| vec![n.clone(), format!("{s:.3}")])
        .collect();
    page.table(&["stage", "seconds"], &rows);
    let rows: Vec<Vec<String>> = r
        .database
        .iter()
        .map(|(n, k)| vec![n.clone(), k.join(", ")])
        .collect();
    page.table(&["object", "representations stored"], &rows);
    page.paragraph("Recognition (COSMOS, seed 001) of each object hypothesis of the cluttered scan (table removed, components above it) against the database's views, scored against the placed parts. ADD-S is the mean distance from the model at the found pose to the model at the true pose (symmetric parts have several right poses: their rotation error can be large at ADD-S near 0).");
    let fmt = |v: Option<f64>, k: f64, d: usize| {
        v.map(|x| format!("{:.*}", d, x * k))
            .unwrap_or_else(|| "-".into())
    };
    let rows: Vec<Vec<String>> = r
        .recognition
        .iter()
        .map(|x| {
            vec![
                x.pixels.to_string(),
                x.truth.clone().unwrap_or_else(|| "-".into()),
                x.recognised.clone().unwrap_or_else(|| "(none)".into()),
                format!("{:.3}", x.score),
                fmt(x.add_s_m, 1e3, 2),
                fmt(x.add_s_fraction, 100.0, 2),
                fmt(x.rotation_error_deg, 1.0, 2),
                fmt(x.translation_error_m, 1e3, 2),
            ]
        })
        .collect();
    page.table(
        &[
            "pixels",
            "truth",
            "recognised",
            "score",
            "ADD-S (mm)",
            "ADD-S (% diameter)",
            "rotation error (deg)",
            "translation error (mm)",
        ],
        &rows,
    );
}
