//! Shared by `tests/evaluation_cad.rs` and `examples/evaluate.rs`: simulated range images of
//! real CAD parts (ABC sample, `featuretype`) and built-in parts with exact surface labels,
//! segmented by `segment_range_image` and scored with the Hoover et al. (1996) metrics.
//!
//! Protocol:
//! - **Views**: orthographic, looking at the part's bounding-box centre from azimuths
//!   `views` (degrees about world z) at elevation 50 degrees above the horizon (several
//!   faces visible, like the ABW images of blocks seen obliquely from above; for the ABC
//!   plate, from its face normal). The projected bounding box fills the image: pixel spacing
//!   `min(spacing_m, 1.05 * extent / max_px)` (at most 1 mm, the ABW spacing; finer for
//!   small parts, as an ABW image of a 20 cm part at 512 x 512 is about 0.4 mm per pixel).
//! - **Noise**: `NoiseModel::abw_like` (0.5 mm Gaussian, grazing dropouts 60-80 degrees) or
//!   `perceptron_like` (2 mm, dropouts 70-88 degrees, mixed pixels at depth jumps).
//! - **Ground truth**: the 4-connected patches of the simulator's per-pixel surface label
//!   (`connected_ground_truth`: Hoover et al.'s regions are connected patches, so a face
//!   the view splits into two patches is two regions; dropouts do not split) at measured
//!   pixels; mixed pixels (a blend of two depths, on no surface) get no label.
//!   Ground-truth regions below `min_gt_region_px` (100) are excluded (see `hoover` docs).
//! - **Segmentation**: `SegmentParams::with_tau(2 sigma)` (the 95th-percentile residual of
//!   the Gaussian noise: 1 mm ABW-like, 4 mm Perceptron-like, seed 003's values; used as
//!   given, as for a calibrated sensor), all else default; `EVAL_DEFAULT=1` segments with
//!   `SegmentParams::default()` (tau measured from each image).
//! - **Angle error**: ground-truth plane normals are the simulator's exact per-pixel normals
//!   (a region is a plane when all its pixel normals agree within 1e-6); machine normals are
//!   the segmenter's fitted planes, both turned toward the sensor.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use marr_geom::{Isometry3, Point3, TriangleMesh, Vector3};
use marr_io::{abc, step, Geometry, LengthUnit, ReadOptions};
use marr_segment::hoover::{
    orient_toward_sensor, plane_normals_from_partition, GtClass, HooverParams, HooverScores,
    OverlapTable, PlaneNormals,
};
use marr_segment::{segment_range_image, SegmentParams};
use marr_sim::analytic::look_at;
use marr_sim::cad_labels::{
    label_mesh_by_surfaces, surfaces_from_abc, surfaces_from_step, LabelGeometry, LabelParams,
};
use marr_sim::parts::{by_name, SurfaceKind};
use marr_sim::scene::Scene;
use marr_sim::sensor::{NoiseModel, PixelStatus, SimSensor};
use std::collections::BTreeMap;

/// ABC sample file stem.
pub const ABC: &str = "abc-sample/00000050_80d90bfdd2e74e709956122a";

/// A labelled part to scan: mesh with `face_labels`, and the kind of each label.
pub struct EvalPart {
    /// Name in the tables.
    pub name: String,
    /// Mesh in metres with 1-based `face_labels`.
    pub mesh: TriangleMesh,
    /// `kinds[label - 1]`: `plane`, `cylinder`, ...
    pub kinds: Vec<String>,
    /// The views' elevation is measured from the plane normal to this axis (z for parts
    /// resting on a table; the plate normal y for the ABC part).
    pub up: Vector3<f64>,
}

fn kind_name(k: &SurfaceKind) -> String {
    match k {
        SurfaceKind::Plane { .. } => "plane",
        SurfaceKind::Cylinder { .. } => "cylinder",
        SurfaceKind::Cone { .. } => "cone",
        SurfaceKind::Sphere { .. } => "sphere",
        SurfaceKind::Torus { .. } => "torus",
        #[allow(unreachable_patterns)]
        _ => "other",
    }
    .to_string()
}

fn read_mesh(path: &std::path::Path, unit: LengthUnit) -> TriangleMesh {
    let doc = marr_io::read_path(
        path,
        &ReadOptions {
            unit: Some(unit),
            ..Default::default()
        },
    )
    .unwrap();
    match doc.geometry {
        Geometry::Mesh(m) => m,
        other => panic!("expected a mesh, got {}", other.kind()),
    }
}

/// The ABC sample part labelled by its YAML surfaces (`None` = data missing, loud skip).
pub fn abc_part() -> Option<EvalPart> {
    let stl = marr_testkit::data_path(&format!("{ABC}_trimesh_000.stl"))?;
    let yml = marr_testkit::data_path(&format!("{ABC}_features_000.yml"))?;
    let mut mesh = read_mesh(&stl, LengthUnit::Metre);
    let features = abc::read_features_path(&yml).unwrap();
    let surfaces = surfaces_from_abc(&features);
    let r = label_mesh_by_surfaces(&mesh, &surfaces, &LabelParams::default()).unwrap();
    mesh.face_labels = Some(r.labels);
    let kinds = surfaces
        .iter()
        .map(|s| match &s.geometry {
            LabelGeometry::Analytic(k) => kind_name(k),
            _ => "nurbs".to_string(),
        })
        .collect();
    Some(EvalPart {
        name: "abc-00000050".into(),
        mesh,
        kinds,
        // A 65 x 6.5 x 118 mm plate in the x-z plane: look at its face.
        up: Vector3::y(),
    })
}

/// `featuretype.STL` (inches, welded at 1e-6 in) labelled by its STEP B-rep faces.
pub fn featuretype_part() -> Option<EvalPart> {
    let stl = marr_testkit::data_path("trimesh-cad-parts/featuretype.STL")?;
    let stp = marr_testkit::data_path("trimesh-cad-parts/featuretype.STEP")?;
    let mut mesh = read_mesh(&stl, LengthUnit::Inch);
    mesh.weld(1e-6 * 0.0254);
    let model = step::read_step_path(&stp).unwrap();
    // 0.05 mm: the chord triangles of the fillets (see marr-sim's cad_labels_real test).
    let params = LabelParams {
        tolerance: 5e-5,
        ..Default::default()
    };
    let (surfaces, _) = surfaces_from_step(&model, &params);
    let r = label_mesh_by_surfaces(&mesh, &surfaces, &params).unwrap();
    mesh.face_labels = Some(r.labels);
    let kinds = surfaces
        .iter()
        .map(|s| match &s.geometry {
            LabelGeometry::Analytic(k) => kind_name(k),
            _ => "nurbs".to_string(),
        })
        .collect();
    Some(EvalPart {
        name: "featuretype".into(),
        mesh,
        kinds,
        up: Vector3::z(),
    })
}

/// A built-in part by name.
pub fn builtin_part(name: &str) -> EvalPart {
    let part = by_name(name).unwrap().build().unwrap();
    let mut kinds = vec![String::new(); part.surfaces.len()];
    for s in &part.surfaces {
        kinds[s.label as usize - 1] = kind_name(&s.kind);
    }
    EvalPart {
        name: name.into(),
        mesh: part.mesh,
        kinds,
        up: Vector3::z(),
    }
}

/// Which noise.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Noise {
    /// 0.5 mm.
    AbwLike,
    /// 2 mm.
    PerceptronLike,
}

impl Noise {
    /// The model.
    pub fn model(self, seed: u64) -> NoiseModel {
        match self {
            Noise::AbwLike => NoiseModel::abw_like(seed),
            Noise::PerceptronLike => NoiseModel::perceptron_like(seed),
        }
    }
    /// Table name.
    pub fn name(self) -> &'static str {
        match self {
            Noise::AbwLike => "abw",
            Noise::PerceptronLike => "perceptron",
        }
    }
}

/// Viewing protocol.
#[derive(Debug, Clone, Copy)]
pub struct ViewParams {
    /// Preferred pixel spacing (metres).
    pub spacing_m: f64,
    /// Largest image side (pixels).
    pub max_px: usize,
    /// Elevation above the horizon (degrees).
    pub elevation_deg: f64,
}

impl Default for ViewParams {
    fn default() -> Self {
        Self {
            spacing_m: 1e-3,
            max_px: 160,
            elevation_deg: 50.0,
        }
    }
}

/// A ground-truth region that was not correctly detected.
#[derive(Debug, Clone)]
pub struct Failure {
    /// Ground-truth label.
    pub label: u32,
    /// Surface kind.
    pub kind: String,
    /// Pixels.
    pub pixels: usize,
    /// `over`, `under` or `missed`.
    pub class: &'static str,
    /// Mean angle of incidence of the view ray on the region (degrees).
    pub incidence_deg: f64,
}

/// A segmented region: label, surface kind, pixels, ground-truth labels with counts.
pub type RegionComposition = (u32, &'static str, usize, Vec<(u32, usize)>);

/// One evaluated image.
#[derive(Debug, Clone)]
pub struct ImageResult {
    /// `part/noise/azimuth`.
    pub name: String,
    /// Image size.
    pub width: usize,
    /// Image size.
    pub height: usize,
    /// Pixel spacing (metres).
    pub spacing_m: f64,
    /// The scores at T = 0.8.
    pub scores: HooverScores,
    /// Not correctly detected regions.
    pub failures: Vec<Failure>,
    /// Seconds of segmentation.
    pub segment_s: f64,
    /// Per segmented region: label, surface kind, pixels, and the ground-truth labels it
    /// covers with their pixel counts (largest first; 0 = no ground truth).
    pub composition: Vec<RegionComposition>,
}

/// A simulated view with its ground truth.
pub struct ScannedView {
    /// The scan (image, per-pixel surface, normal and status).
    pub scan: marr_sim::scene::SimScan,
    /// Ground-truth region per pixel at measured pixels, else 0: the 4-connected components
    /// of each CAD surface's pixels (module docs).
    pub gt: Vec<u32>,
    /// `gt_surface[region - 1]`: the CAD surface label of ground-truth region `region`.
    pub gt_surface: Vec<u32>,
    /// Pixel spacing (metres).
    pub spacing_m: f64,
}

/// Scans `part` from `azimuth_deg` (the protocol of the module docs).
pub fn scan_view(
    part: &EvalPart,
    noise: Noise,
    azimuth_deg: f64,
    view: &ViewParams,
    seed: u64,
) -> ScannedView {
    let scene = Scene::single(&part.mesh).unwrap();
    let bounds = scene.bounding_box().unwrap();
    let c = bounds.center();
    let diameter = bounds.diagonal();
    let up = part.up.normalize();
    let e1 = if up.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = (e1 - up * up.dot(&e1)).normalize();
    let e2 = up.cross(&e1);
    let (az, el) = (azimuth_deg.to_radians(), view.elevation_deg.to_radians());
    let dir = up * el.sin() + (e1 * az.cos() + e2 * az.sin()) * el.cos();
    let eye = c + dir * (0.5 * diameter + 1.0);
    let pose: Isometry3<f64> = look_at(&eye, &c, &up);
    // Fit the projected bounding box: image axes are the sensor's x and y.
    let (ex, ey) = (pose.rotation * Vector3::x(), pose.rotation * Vector3::y());
    let (mut xr, mut yr) = ((f64::MAX, f64::MIN), (f64::MAX, f64::MIN));
    for k in 0..8 {
        let p = Point3::new(
            if k & 1 == 0 {
                bounds.min.x
            } else {
                bounds.max.x
            },
            if k & 2 == 0 {
                bounds.min.y
            } else {
                bounds.max.y
            },
            if k & 4 == 0 {
                bounds.min.z
            } else {
                bounds.max.z
            },
        );
        let (x, y) = ((p - eye).dot(&ex), (p - eye).dot(&ey));
        xr = (xr.0.min(x), xr.1.max(x));
        yr = (yr.0.min(y), yr.1.max(y));
    }
    let extent = (xr.1 - xr.0).max(yr.1 - yr.0);
    let spacing = view.spacing_m.min(1.05 * extent / view.max_px as f64);
    let wn = (((xr.1 - xr.0) * 1.05 / spacing).ceil() as usize).clamp(8, view.max_px);
    let hn = (((yr.1 - yr.0) * 1.05 / spacing).ceil() as usize).clamp(8, view.max_px);
    let sensor = SimSensor::Orthographic {
        x0: 0.5 * (xr.0 + xr.1) - 0.5 * (wn as f64 - 1.0) * spacing,
        y0: 0.5 * (yr.0 + yr.1) - 0.5 * (hn as f64 - 1.0) * spacing,
        dx: spacing,
        dy: spacing,
        width: wn,
        height: hn,
    };
    let scan = scene.scan(&sensor, &pose, &noise.model(seed)).unwrap();
    let (gt, gt_surface) = connected_ground_truth(&scan);
    ScannedView {
        scan,
        gt,
        gt_surface,
        spacing_m: spacing,
    }
}

/// Ground-truth regions as Hoover et al. draw them: a region is a connected patch of one
/// surface in the image, so a CAD face that the view shows as two patches (split by an
/// occluding feature, a slot, a boss) is two regions. Components are 4-connected over every
/// pixel whose ray hits the surface, measured or not, so sensor dropouts inside a face do
/// not split it; only measured pixels are labelled. Returns the labels and each region's
/// CAD surface label.
pub fn connected_ground_truth(scan: &marr_sim::scene::SimScan) -> (Vec<u32>, Vec<u32>) {
    let img = &scan.image;
    let (w, h) = (img.width, img.height);
    let mut comp = vec![0u32; img.len()];
    let mut gt_surface = Vec::new();
    let mut stack = Vec::new();
    for start in 0..img.len() {
        let s = scan.surface[start];
        if s == u32::MAX || comp[start] != 0 {
            continue;
        }
        gt_surface.push(s);
        let id = gt_surface.len() as u32;
        comp[start] = id;
        stack.push(start);
        while let Some(i) = stack.pop() {
            let (x, y) = (i % w, i / w);
            let mut visit = |j: usize| {
                if comp[j] == 0 && scan.surface[j] == s {
                    comp[j] = id;
                    stack.push(j);
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < w {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - w);
            }
            if y + 1 < h {
                visit(i + w);
            }
        }
    }
    let gt = (0..img.len())
        .map(|i| {
            if img.valid[i] && scan.status[i] == PixelStatus::Measured && comp[i] != 0 {
                comp[i]
            } else {
                0
            }
        })
        .collect();
    (gt, gt_surface)
}

/// Scans `part` from `azimuth_deg`, segments and scores it.
pub fn evaluate_view(
    part: &EvalPart,
    noise: Noise,
    azimuth_deg: f64,
    view: &ViewParams,
    seed: u64,
) -> ImageResult {
    let ScannedView {
        scan,
        gt,
        gt_surface,
        spacing_m: spacing,
    } = scan_view(part, noise, azimuth_deg, view, seed);
    let img = &scan.image;
    let sigma = noise.model(0).gaussian_sigma_m;
    let mut params = SegmentParams::with_tau(2.0 * sigma);
    // EVAL_DEFAULT=1: the defaults a user gets (tau measured from the image).
    if std::env::var("EVAL_DEFAULT").is_ok() {
        params = SegmentParams::default();
    }
    // Ablations for `examples/evaluate.rs`: EVAL_NS="inner,outer" (noise-scaled HK
    // thresholds), EVAL_MS=DEG (planar-strip merge angle; 0 = off) and EVAL_CS=C (seed
    // block scale `coarse_curvature_scale`; 0 = full resolution).
    if let Ok(v) = std::env::var("EVAL_NS") {
        let v: Vec<f64> = v.split(',').map(|x| x.parse().unwrap()).collect();
        params.seeds.hk_noise_inner = v[0];
        params.seeds.hk_noise_outer = v[1];
    }
    if let Ok(v) = std::env::var("EVAL_CS") {
        params.seeds.coarse_curvature_scale = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("EVAL_MS") {
        params.merge_strip_angle_rad = v.parse::<f64>().unwrap().to_radians();
    }
    let t0 = std::time::Instant::now();
    let seg = segment_range_image(img, &params).unwrap();
    let segment_s = t0.elapsed().as_secs_f64();
    // Exact ground-truth plane normals.
    let mut groups: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
    for (i, &g) in gt.iter().enumerate() {
        if g != 0 {
            groups.entry(g).or_default().push(i);
        }
    }
    let mut normals = PlaneNormals::default();
    for (g, px) in &groups {
        let ns: Vec<Vector3<f64>> = px.iter().map(|&i| scan.normal[i]).collect();
        let mean = ns.iter().sum::<Vector3<f64>>() / ns.len() as f64;
        if mean.norm() > 0.0 && ns.iter().all(|v| (v - mean).norm() < 1e-6) {
            let centroid = Point3::from(
                px.iter()
                    .map(|&i| img.points[i].coords)
                    .sum::<Vector3<f64>>()
                    / px.len() as f64,
            );
            normals.gt.insert(
                *g,
                orient_toward_sensor(mean.normalize(), &centroid, &img.sensor),
            );
        }
    }
    normals.seg = plane_normals_from_partition(&seg.partition, &img.sensor);
    let hp = HooverParams {
        tolerance: 0.8,
        min_gt_region_px: 100,
    };
    let scores = OverlapTable::new(
        &gt,
        &seg.partition.labels,
        img.width,
        img.height,
        hp.min_gt_region_px,
    )
    .unwrap()
    .classify(hp.tolerance, Some(&normals))
    .unwrap();
    let failures = scores
        .gt
        .iter()
        .filter_map(|r| {
            let class = match r.class {
                GtClass::Correct { .. } => return None,
                GtClass::Over { .. } => "over",
                GtClass::Under { .. } => "under",
                GtClass::Missed => "missed",
            };
            Some(Failure {
                label: r.label,
                kind: gt_surface
                    .get((r.label as usize).wrapping_sub(1))
                    .and_then(|&s| part.kinds.get((s as usize).wrapping_sub(1)))
                    .cloned()
                    .unwrap_or_default(),
                pixels: r.pixels,
                class,
                incidence_deg: groups.get(&r.label).map_or(f64::NAN, |px| {
                    px.iter()
                        .map(|&i| scan.normal[i].z.abs().min(1.0).acos().to_degrees())
                        .sum::<f64>()
                        / px.len() as f64
                }),
            })
        })
        .collect();
    let composition = seg
        .partition
        .regions
        .iter()
        .map(|r| {
            let mut m: BTreeMap<u32, usize> = BTreeMap::new();
            for &i in &r.pixels {
                *m.entry(gt[i as usize]).or_default() += 1;
            }
            let mut v: Vec<(u32, usize)> = m.into_iter().collect();
            v.sort_by_key(|e| std::cmp::Reverse(e.1));
            (r.label, r.surface.kind(), r.pixels.len(), v)
        })
        .collect();
    ImageResult {
        composition,
        name: format!("{}/{}/az{:.0}", part.name, noise.name(), azimuth_deg),
        width: img.width,
        height: img.height,
        spacing_m: spacing,
        scores,
        failures,
        segment_s,
    }
}

/// Averages over images.
#[derive(Debug, Clone, Copy, Default)]
pub struct Summary {
    /// Images.
    pub images: usize,
    /// Sum of GT regions.
    pub gt_regions: usize,
    /// Mean per image of the five counts.
    pub mean: [f64; 5],
    /// Sum over images of the five counts.
    pub total: [usize; 5],
    /// Sum correct / sum GT regions.
    pub correct_fraction: f64,
    /// Mean angle error over all pairs of all images (degrees).
    pub angle_error_mean_deg: Option<f64>,
    /// Pairs.
    pub angle_pairs: usize,
}

/// Summary of `results`.
pub fn summarise(results: &[ImageResult]) -> Summary {
    let mut s = Summary {
        images: results.len(),
        ..Default::default()
    };
    let mut angle_sum = 0.0;
    for r in results {
        let c = &r.scores;
        let v = [c.correct, c.over, c.under, c.missed, c.noise];
        for k in 0..5 {
            s.total[k] += v[k];
        }
        s.gt_regions += c.gt_regions;
        for p in &c.angle_pairs {
            angle_sum += p.error_deg;
            s.angle_pairs += 1;
        }
    }
    for k in 0..5 {
        s.mean[k] = s.total[k] as f64 / s.images.max(1) as f64;
    }
    s.correct_fraction = s.total[0] as f64 / s.gt_regions.max(1) as f64;
    s.angle_error_mean_deg = (s.angle_pairs > 0).then(|| angle_sum / s.angle_pairs as f64);
    s
}

/// A printable table: one row per image, then the averages.
pub fn table(results: &[ImageResult]) -> String {
    let mut out = String::new();
    out.push_str(&format!(
        "{:<34} {:>7} {:>5} {:>4} {:>4} {:>4} {:>4} {:>4} {:>4} {:>8} {:>6}\n",
        "image", "px", "mm/px", "GT", "corr", "over", "undr", "miss", "nois", "angle", "seg s"
    ));
    for r in results {
        let c = &r.scores;
        out.push_str(&format!(
            "{:<34} {:>7} {:>5.2} {:>4} {:>4} {:>4} {:>4} {:>4} {:>4} {:>8} {:>6.2}\n",
            r.name,
            format!("{}x{}", r.width, r.height),
            r.spacing_m * 1e3,
            c.gt_regions,
            c.correct,
            c.over,
            c.under,
            c.missed,
            c.noise,
            c.angle_error_mean_deg
                .map(|a| format!("{a:.3}"))
                .unwrap_or_else(|| "-".into()),
            r.segment_s
        ));
    }
    let s = summarise(results);
    out.push_str(&format!(
        "mean over {} images: GT {:.2} correct {:.2} over {:.2} under {:.2} missed {:.2} noise {:.2}; correct {}/{} = {:.1} %; angle error {} deg over {} pairs\n",
        s.images,
        s.gt_regions as f64 / s.images.max(1) as f64,
        s.mean[0],
        s.mean[1],
        s.mean[2],
        s.mean[3],
        s.mean[4],
        s.total[0],
        s.gt_regions,
        100.0 * s.correct_fraction,
        s.angle_error_mean_deg
            .map(|a| format!("{a:.3}"))
            .unwrap_or_else(|| "-".into()),
        s.angle_pairs
    ));
    out
}

/// Failure modes: per surface kind and class, how many regions and pixels.
pub fn failure_table(results: &[ImageResult]) -> String {
    let mut m: BTreeMap<(String, &'static str), (usize, usize, f64)> = BTreeMap::new();
    for r in results {
        for f in &r.failures {
            let e = m.entry((f.kind.clone(), f.class)).or_default();
            e.0 += 1;
            e.1 += f.pixels;
            e.2 += f.incidence_deg;
        }
    }
    let mut out =
        String::from("failures by kind and class (regions, pixels, mean incidence deg):\n");
    for ((k, c), (n, px, inc)) in m {
        out.push_str(&format!(
            "  {k:<9} {c:<7} {n:>4} {px:>8} {:>6.1}\n",
            inc / n as f64
        ));
    }
    out
}
