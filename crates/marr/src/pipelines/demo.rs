//! `marr demo`: the main job on built-in data.
//!
//! A generated analytic scene (a plane, a sphere, a cylinder and a saddle seen by a
//! simulated 640 x 480 pinhole range camera with Gaussian range noise; exact per-pixel
//! normals and curvatures from `marr_sim::analytic::demo_scene`) is pushed through normal
//! estimation, bicubic curvature with curvature-consistency smoothing and the HK
//! classification; every stage is timed and scored against the ground truth per patch.

use crate::pipelines::curvature::{
    curvature_for, hk_name, hk_picture, CurvatureRequest, Estimator,
};
use crate::render::viewer::{Coloring, Layer, Legend, ViewFrame, ViewerScene};
use crate::render::{add_legend, label_color, label_image, scalar_image_with_bar, ColorMap};
use crate::render::{palette_image, LegendEntry};
use crate::report::HtmlReport;
use marr_features::hk::{classify_hk, HkClass};
use marr_features::normals::{estimate_normals_range_image, RangeNormalParams};
use marr_features::FeatureError;
use marr_geom::{PointCloud, RangeImage, Vector3};
use marr_sim::analytic::{
    demo_scene, DEMO_LABEL_CYLINDER, DEMO_LABEL_PLANE, DEMO_LABEL_SADDLE, DEMO_LABEL_SPHERE,
};
use serde::Serialize;
use std::time::Instant;

/// Parameters of [`run_demo`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemoParams {
    /// Image columns (default 640).
    pub width: usize,
    /// Image rows (default 480).
    pub height: usize,
    /// Gaussian range noise (metres; default 0.3 mm, a good structured-light scanner at 1.5 m).
    pub noise_sigma_m: f64,
    /// Noise seed.
    pub seed: u64,
    /// Curvature-consistency smoothing iterations (seed 001 §4.1.2: 15).
    pub smooth_iterations: usize,
    /// Pixels eroded from each patch before scoring (edges mix surfaces).
    pub interior_margin_px: usize,
    /// Shape-index planarity threshold (1/m): above the measured noise floor of the
    /// estimate on the plane (median |k| about 0.19 1/m at 0.3 mm noise).
    pub planar_threshold: f64,
}

impl Default for DemoParams {
    fn default() -> Self {
        Self {
            width: 640,
            height: 480,
            noise_sigma_m: 0.0003,
            seed: 1,
            smooth_iterations: 15,
            interior_margin_px: 3,
            planar_threshold: 0.5,
        }
    }
}

/// Accuracy on one analytic patch (interior pixels only).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PatchScore {
    /// `plane`, `sphere`, `cylinder`, `saddle`.
    pub patch: String,
    /// Interior pixels scored.
    pub pixels: usize,
    /// Median angle between estimated and true normals (degrees).
    pub normal_error_median_deg: f64,
    /// Median |k1 - k1_true| (1/m).
    pub k1_error_median: f64,
    /// Median |k2 - k2_true| (1/m).
    pub k2_error_median: f64,
    /// Median true k1 and k2 over the patch (1/m), for scale.
    pub k_true_median: [f64; 2],
    /// The HK class the ground truth gives most often on this patch.
    pub hk_expected: String,
    /// Fraction of interior pixels whose HK class matches the ground-truth class.
    pub hk_accuracy: f64,
}

/// Everything `marr demo` reports (the `summary.json` schema).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct DemoReport {
    /// Image size.
    pub width: usize,
    /// Image rows.
    pub height: usize,
    /// Valid pixels.
    pub valid_pixels: usize,
    /// Range noise (metres).
    pub noise_sigma_m: f64,
    /// Seed.
    pub seed: u64,
    /// Per-stage wall-clock seconds, in order.
    pub timings: Vec<(String, f64)>,
    /// Per-patch scores.
    pub patches: Vec<PatchScore>,
}

/// A named picture.
#[derive(Debug, Clone)]
pub struct Picture {
    /// File name (`depth.png`, ...).
    pub file: String,
    /// Caption.
    pub caption: String,
    /// The picture.
    pub image: image::RgbImage,
}

/// The outcome of [`run_demo`]: what the CLI writes.
#[derive(Debug, Clone)]
pub struct DemoOutput {
    /// The simulated range image (with ground-truth labels).
    pub scan: RangeImage,
    /// Valid pixels with normals and curvature scalars.
    pub cloud: PointCloud,
    /// Scores and timings.
    pub report: DemoReport,
    /// Pictures.
    pub pictures: Vec<Picture>,
    /// The HTML page (pictures referenced by file name).
    pub html: String,
}

use marr_geom::median::median_finite as median;

/// Pixels of `label` at least `margin` pixels (Chebyshev) from any pixel of another label.
fn interior(labels: &[u32], w: usize, h: usize, label: u32, margin: usize) -> Vec<usize> {
    let m = margin as isize;
    (0..w * h)
        .filter(|&i| {
            if labels[i] != label {
                return false;
            }
            let (r, c) = ((i / w) as isize, (i % w) as isize);
            (-m..=m).all(|dr| {
                (-m..=m).all(|dc| {
                    let (rr, cc) = (r + dr, c + dc);
                    rr >= 0
                        && cc >= 0
                        && (rr as usize) < h
                        && (cc as usize) < w
                        && labels[rr as usize * w + cc as usize] == label
                })
            })
        })
        .collect()
}

fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.dot(b).clamp(-1.0, 1.0).acos().to_degrees()
}

/// The analytic scene's patches: ground-truth label and name.
const PATCHES: [(u32, &str); 4] = [
    (DEMO_LABEL_PLANE, "plane"),
    (DEMO_LABEL_SPHERE, "sphere"),
    (DEMO_LABEL_CYLINDER, "cylinder"),
    (DEMO_LABEL_SADDLE, "saddle"),
];

/// The file names of the pictures [`run_demo`] draws (`marr demo` checks them before the
/// work).
pub const PICTURE_FILES: [&str; 8] = [
    "depth.png",
    "labels_truth.png",
    "normals.png",
    "hk_truth.png",
    "mean_curvature.png",
    "gaussian_curvature.png",
    "shape_index.png",
    "hk_classes.png",
];

/// Runs the demo pipeline in memory.
///
/// # Errors
/// [`FeatureError`] if a stage rejects its input (it does not on the built-in scene).
pub fn run_demo(params: &DemoParams) -> Result<DemoOutput, FeatureError> {
    let mut timings = Vec::new();
    let t = Instant::now();
    let scene = demo_scene(
        params.width,
        params.height,
        params.noise_sigma_m,
        params.seed,
    )
    .map_err(|e| FeatureError::InvalidParameter {
        name: "scene",
        reason: e.to_string(),
    })?;
    timings.push((
        "simulate range image".to_string(),
        t.elapsed().as_secs_f64(),
    ));
    let img = &scene.scan.image;
    let truth = &scene.scan.truth;
    let (w, h) = (img.width, img.height);
    let labels = img.labels.clone().unwrap_or_else(|| vec![0; w * h]);

    let t = Instant::now();
    let normals = estimate_normals_range_image(img, &RangeNormalParams::default())?;
    timings.push((
        "normals (5x5 window PCA)".to_string(),
        t.elapsed().as_secs_f64(),
    ));

    let t = Instant::now();
    let req = CurvatureRequest {
        estimator: Some(Estimator::Bicubic),
        smooth_iterations: params.smooth_iterations,
        planar_threshold: params.planar_threshold,
        ..Default::default()
    };
    let curv = curvature_for(&marr_io::Geometry::Range(img.clone()), &req)?;
    timings.push((
        format!(
            "curvature (bicubic 5x5 + {} smoothing iterations) + HK",
            params.smooth_iterations
        ),
        t.elapsed().as_secs_f64(),
    ));

    // Ground-truth HK map from the exact H and K with the same thresholds.
    let nan = f64::NAN;
    let h_true: Vec<f64> = truth.iter().map(|t| t.map_or(nan, |t| t.mean)).collect();
    let k_true: Vec<f64> = truth
        .iter()
        .map(|t| t.map_or(nan, |t| t.gaussian))
        .collect();
    let hk_true = classify_hk(&h_true, &k_true, &img.valid, w, h, &req.hk)?;
    let hk_est = curv
        .hk
        .as_ref()
        .map(|m| m.classes.clone())
        .unwrap_or_default();

    let mut patches = Vec::new();
    for (label, name) in PATCHES {
        let idx = interior(&labels, w, h, label, params.interior_margin_px);
        let tr = |i: usize| truth[i];
        let nerr = idx
            .iter()
            .filter_map(|&i| tr(i).map(|t| angle_deg(&normals.normals[i], &t.normal)))
            .collect();
        let k1e = idx
            .iter()
            .filter_map(|&i| tr(i).map(|t| (curv.field.k1[i] - t.k1).abs()))
            .collect();
        let k2e = idx
            .iter()
            .filter_map(|&i| tr(i).map(|t| (curv.field.k2[i] - t.k2).abs()))
            .collect();
        let k1t = idx.iter().filter_map(|&i| tr(i).map(|t| t.k1)).collect();
        let k2t = idx.iter().filter_map(|&i| tr(i).map(|t| t.k2)).collect();
        let mut counts = std::collections::BTreeMap::<&str, usize>::new();
        for &i in &idx {
            *counts.entry(hk_name(hk_true.classes[i])).or_default() += 1;
        }
        let expected = counts
            .iter()
            .max_by_key(|(_, &c)| c)
            .map(|(n, _)| n.to_string())
            .unwrap_or_default();
        let correct = idx
            .iter()
            .filter(|&&i| {
                hk_est.get(i) == Some(&hk_true.classes[i]) && hk_true.classes[i] != HkClass::Unknown
            })
            .count();
        patches.push(PatchScore {
            patch: name.into(),
            pixels: idx.len(),
            normal_error_median_deg: median(nerr),
            k1_error_median: median(k1e),
            k2_error_median: median(k2e),
            k_true_median: [median(k1t), median(k2t)],
            hk_expected: expected,
            hk_accuracy: if idx.is_empty() {
                0.0
            } else {
                correct as f64 / idx.len() as f64
            },
        });
    }

    let depth = img.depth_map();
    let normal_rgb = crate::render::normal_colors(&normals.normals);
    let patch_legend: Vec<LegendEntry> = PATCHES
        .iter()
        .filter(|(l, _)| labels.contains(l))
        .map(|&(l, name)| LegendEntry::new(label_color(l).0, name))
        .collect();
    let mut pictures = vec![
        Picture {
            file: "depth.png".into(),
            caption: "depth (m), turbo".into(),
            image: scalar_image_with_bar(&depth, w, h, ColorMap::Turbo, None, "depth", "m"),
        },
        Picture {
            file: "labels_truth.png".into(),
            caption: "ground-truth patches".into(),
            image: add_legend(&label_image(&labels, w, h), &patch_legend),
        },
        Picture {
            file: "normals.png".into(),
            caption: "estimated normals (RGB = -n)".into(),
            image: palette_image(&normal_rgb, w, h),
        },
        Picture {
            file: "hk_truth.png".into(),
            caption: "HK classes from exact H, K".into(),
            image: hk_picture(&hk_true.classes, w, h),
        },
    ];
    if let Some(p) = &curv.pictures {
        pictures.push(Picture {
            file: "mean_curvature.png".into(),
            caption: "H (1/m), blue < 0 < red".into(),
            image: p.mean.clone(),
        });
        pictures.push(Picture {
            file: "gaussian_curvature.png".into(),
            caption: "K (1/m^2), blue < 0 < red".into(),
            image: p.gaussian.clone(),
        });
        pictures.push(Picture {
            file: "shape_index.png".into(),
            caption: "shape index [-1, 1] (grey: planar)".into(),
            image: p.shape_index.clone(),
        });
        pictures.push(Picture {
            file: "hk_classes.png".into(),
            caption: "estimated HK classes".into(),
            image: p.hk.clone(),
        });
    }

    let report = DemoReport {
        width: w,
        height: h,
        valid_pixels: img.valid_count(),
        noise_sigma_m: params.noise_sigma_m,
        seed: params.seed,
        timings,
        patches,
    };
    let html = demo_html(&report, &pictures, &[], None, None, None);
    Ok(DemoOutput {
        scan: img.clone(),
        cloud: curv.cloud,
        report,
        pictures,
        html,
    })
}

/// Display budget of each 3D view of the demo report (points, evenly spaced; the full
/// clouds are linked beside each view).
pub const DEMO_VIEW_BUDGET: usize = 150_000;

/// The ids of the demo report's 3D views, in order (each writes `{id}.js`).
pub const DEMO_VIEW_IDS: [&str; 4] = [
    "scene-labels",
    "curvature",
    "clutter-segments",
    "registration",
];

/// One 3D view of the demo report.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoView {
    /// Id (one of [`DEMO_VIEW_IDS`]; the data file is `{id}.js`).
    pub id: &'static str,
    /// Heading above the view.
    pub heading: String,
    /// The scene.
    pub scene: ViewerScene,
}

/// The demo report's 3D views, each within [`DEMO_VIEW_BUDGET`] points: the analytic scene
/// coloured by its ground-truth patch (sensor frame, linked to `scene.pcd`), the curvature
/// cloud coloured by mean curvature H (1/m, linked to `curvature.ply`), and when given the
/// segmented cluttered scan coloured by segment (`clutter.pcd`) and the two registered
/// views coloured by view, with the source's distance to the nearest target point as
/// `error` (m) and both sensor poses as axes (target sensor frame).
pub fn demo_views(
    out: &DemoOutput,
    cad: Option<&crate::pipelines::cad_demo::CadDemoOutput>,
    registration: Option<&crate::pipelines::register_demo::RegisterDemoReport>,
) -> Vec<DemoView> {
    let mut views = Vec::new();
    let mut scene = ViewerScene::new("analytic scene: ground-truth patches", ViewFrame::Optical);
    scene.point_budget = DEMO_VIEW_BUDGET;
    let cloud = out.scan.to_cloud();
    let mut layer = Layer::from_cloud("analytic scene", &cloud);
    if let Some(l) = &cloud.labels {
        let mut c = Coloring::labels("label", l);
        c.legend = Some(Legend::Categorical(
            PATCHES
                .iter()
                .filter(|(p, _)| l.contains(p))
                .map(|&(p, name)| LegendEntry::new(label_color(p).0, name))
                .collect(),
        ));
        layer.colorings.retain(|c| c.name != "label");
        layer = layer.with_default_coloring(c);
    }
    scene.push(layer).link("scene.pcd", "scene.pcd");
    views.push(DemoView {
        id: DEMO_VIEW_IDS[0],
        heading: "Analytic scene by ground-truth patch".into(),
        scene,
    });

    let mut scene = ViewerScene::new("estimated curvature", ViewFrame::Optical);
    scene.point_budget = DEMO_VIEW_BUDGET;
    let mut layer = Layer::from_cloud("curvature cloud", &out.cloud);
    if let Some(h) = out.cloud.scalars.iter().find(|s| s.name == "H") {
        layer = layer.with_default_coloring(Coloring::scalar(
            "curvature",
            &h.values,
            ColorMap::Diverging,
            "1/m",
        ));
    }
    scene.push(layer).link("curvature.ply", "curvature.ply");
    views.push(DemoView {
        id: DEMO_VIEW_IDS[1],
        heading: "Curvature cloud by mean curvature H".into(),
        scene,
    });

    if let Some(cad) = cad {
        let mut scene = ViewerScene::new("cluttered scan: segmentation", ViewFrame::Optical);
        scene.point_budget = DEMO_VIEW_BUDGET;
        let cloud = cad.scan.to_cloud();
        let mut layer = Layer::from_cloud("cluttered scan", &cloud);
        if let Some(px) = &cloud.pixel_of_point {
            let seg: Vec<u32> = px
                .iter()
                .map(|&i| cad.segment_labels.get(i as usize).copied().unwrap_or(0))
                .collect();
            layer = layer.with_default_coloring(Coloring::labels("segment", &seg));
            layer.labels = Some(seg);
        }
        scene.push(layer).link("clutter.pcd", "clutter.pcd");
        views.push(DemoView {
            id: DEMO_VIEW_IDS[2],
            heading: "Cluttered scan by segment (seed 003 region growing)".into(),
            scene,
        });
    }

    if let Some(r) = registration {
        let a = &r.aligned;
        let mut scene = ViewerScene::new("registered views", ViewFrame::Optical);
        scene.point_budget = DEMO_VIEW_BUDGET;
        let error: Vec<f64> = match marr_geom::neighbors::KdIndex::build(&a.target.points) {
            Ok(index) if !index.is_empty() => a
                .source_in_target
                .points
                .iter()
                .map(|p| index.nearest(p).dist_sq.sqrt())
                .collect(),
            _ => vec![f64::NAN; a.source_in_target.len()],
        };
        let diag = a.target.bounding_box().map_or(0.1, |b| b.diagonal());
        let source = Layer::points("source view (aligned)", a.source_in_target.points.clone())
            .with_coloring(Coloring::uniform("view", label_color(1).0, "source view"))
            .with_coloring(Coloring::scalar("error", &error, ColorMap::Turbo, "m"));
        let target = Layer::points("target view", a.target.points.clone())
            .with_coloring(Coloring::uniform("view", label_color(2).0, "target view"));
        scene
            .push(source)
            .push(target)
            .push(Layer::pose_axes(
                "target sensor",
                &marr_geom::Isometry3::identity(),
                0.2 * diag,
            ))
            .push(Layer::pose_axes(
                "source sensor (estimated)",
                &a.target_from_source,
                0.2 * diag,
            ));
        views.push(DemoView {
            id: DEMO_VIEW_IDS[3],
            heading: format!(
                "Registered views of the {} by view (error: distance to the nearest target point)",
                r.part
            ),
            scene,
        });
    }
    views
}

/// The demo's HTML page: the analytic scene and, when given, the 3D views (`(heading,
/// fragment)` of [`crate::pipelines::view::view_files`] over [`demo_views`]) and the CAD,
/// registration and RGB-D sections.
pub fn demo_html(
    r: &DemoReport,
    pictures: &[Picture],
    views: &[(String, String)],
    cad: Option<&crate::pipelines::cad_demo::CadDemoOutput>,
    registration: Option<&crate::pipelines::register_demo::RegisterDemoReport>,
    rgbd: Option<&crate::pipelines::rgbd_demo::RgbdDemoOutput>,
) -> String {
    let mut page = HtmlReport::new("marr demo: analytic scene through normals, curvature and HK");
    page.paragraph(&format!(
        "A simulated {} x {} pinhole range image ({} valid pixels, Gaussian range noise {:.2} mm, seed {}) of a plane, a sphere (r = 0.28 m), a cylinder (r = 0.25 m) and a saddle (k1 = 5, k2 = -2 1/m). Scores are over patch interiors against the exact analytic values.",
        r.width, r.height, r.valid_pixels, r.noise_sigma_m * 1e3, r.seed
    ));
    if !views.is_empty() {
        page.heading("3D views");
        page.paragraph("Drag to orbit, scroll to zoom, click a point to read its coordinates (m) and label; pick the colouring and the layers in each view's panel. The pictures below link to their full size.");
        for (heading, fragment) in views {
            page.heading(heading);
            page.viewer(fragment);
        }
    }
    page.heading("Pictures");
    let figs: Vec<(&str, &str)> = pictures
        .iter()
        .map(|p| (p.file.as_str(), p.caption.as_str()))
        .collect();
    page.figures(&figs);
    page.heading("Accuracy against ground truth");
    let rows: Vec<Vec<String>> = r
        .patches
        .iter()
        .map(|p| {
            vec![
                p.patch.clone(),
                p.pixels.to_string(),
                format!("{:.3}", p.normal_error_median_deg),
                format!("{:.3} / {:.3}", p.k_true_median[0], p.k_true_median[1]),
                format!("{:.4}", p.k1_error_median),
                format!("{:.4}", p.k2_error_median),
                p.hk_expected.clone(),
                format!("{:.1}%", 100.0 * p.hk_accuracy),
            ]
        })
        .collect();
    page.table(
        &[
            "patch",
            "pixels",
            "normal error median (deg)",
            "true k1 / k2 (1/m)",
            "|k1 err| median",
            "|k2 err| median",
            "HK truth",
            "HK correct",
        ],
        &rows,
    );
    page.heading("Timings");
    let rows: Vec<Vec<String>> = r
        .timings
        .iter()
        .map(|(n, s)| vec![n.clone(), format!("{:.3}", s)])
        .collect();
    page.table(&["stage", "seconds"], &rows);
    if let Some(cad) = cad {
        crate::pipelines::cad_demo::append_html(&mut page, cad);
    }
    if let Some(r) = registration {
        crate::pipelines::register_demo::append_html(&mut page, r);
    }
    if let Some(r) = rgbd {
        crate::pipelines::rgbd_demo::append_html(&mut page, r);
    }
    page.render()
}
