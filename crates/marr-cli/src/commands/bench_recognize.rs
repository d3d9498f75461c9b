//! `marr bench recognize`: COSMOS recognition (seed 001) against two peers on the same
//! queries in the same run.
//!
//! The database holds `--objects` objects (the built-in parts interleaved with the shared
//! CAD meshes of `../shared/data`), each with `--views` views of marr's view sphere (a
//! 224 x 224 pinhole). The queries come from ANOTHER camera: a 320 x 320 pinhole with a
//! 40 degree field of view, 2.5-4 bounding radii away, random direction and roll about the
//! optical axis, 0.2 mm Gaussian range noise, all drawn from a fixed seed; views with fewer
//! than 500 valid pixels are drawn again. `--unknown` further objects stay out of the
//! database and their views must come back with no object.
//!
//! Peers, answering the same queries:
//! - **OpenCV PPF** (`cv2.ppf_match_3d`, Drost et al. 2010): one detector per model, run by
//!   `crates/marr/scripts/ppf_peer.py` in a Python subprocess on PLY files written here
//!   (models: surface samples with normals; queries: the range image's points with PCA
//!   normals facing the sensor). Its own score (query explained x model explained) with
//!   marr's acceptance threshold decides rejection.
//! - **FPFH + RANSAC**: marr's global registration (Open3D's recipe, voxel 1.5 % of the
//!   model diameter) of the query against every model's surface samples; each model's pose
//!   is scored by marr's verification and the best wins, below the acceptance threshold is
//!   a rejection. Its time is the registrations' (the scoring is marr's, not the peer's).
//!
//! Pose accuracy is ADD-S: the mean distance from each of about 2,000 model samples at the
//! found pose to the nearest point of the model's surface at the true pose, over the
//! object's diameter (bounding-box diagonal); a correct answer is "posed" under 2 %.

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use marr::features::normals::{estimate_normals, Neighborhood, NormalParams, Orientation};
use marr::geom::{Isometry3, Point3, PointCloud, RangeImage, TriangleMesh, Vector3};
use marr::io::{self, Document, Encoding, Geometry, LengthUnit, WriteOptions};
use marr::pipelines::db::{add_part_or_file, DbAddParams};
use marr::recognize::recognizer::ser_pose;
use marr::recognize::{RecognizeParams, Recognizer};
use marr::register::global::{register_global, GlobalParams, GlobalStopReason};
use marr::register::mesh_distance::MeshDistance;
use marr::represent::sampling::{sample_surface, SamplingParams};
use serde::Serialize;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Options of `marr bench recognize`.
#[derive(Debug, Clone)]
pub struct BenchRecognizeArgs {
    /// Objects in the database.
    pub objects: usize,
    /// Views per database object.
    pub views: usize,
    /// Query views per object.
    pub queries: usize,
    /// Objects left out of the database.
    pub unknown: usize,
    /// Seed of the queries.
    pub seed: u64,
    /// Run the peers.
    pub peers: bool,
    /// Python interpreter of the PPF peer.
    pub python: String,
    /// Shared data folder.
    pub data: PathBuf,
    /// Folder for the report and work files.
    pub out: Option<PathBuf>,
    /// JSON on stdout.
    pub json: bool,
    /// Who renders the queries.
    pub renderer: QueryRenderer,
}

/// The renderer of the query views.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum QueryRenderer {
    /// marr's simulator (`marr_sim::view_sphere::random_view`, another camera than the
    /// database's).
    #[default]
    Marr,
    /// Open3D's ray caster (`crates/marr/scripts/render_open3d.py`): views marr's code never
    /// touched, read back from PCD files as a user's would be.
    Open3d,
}

/// Valid pixels a query needs.
const MIN_PIXELS: usize = 500;
/// ADD-S threshold (fraction of the diameter).
const ADDS_OK: f64 = 0.02;
/// Query range noise (metres).
const QUERY_SIGMA_M: f64 = 0.2e-3;
/// Install line printed when `cv2` is missing.
const PPF_INSTALL: &str = "pip install opencv-contrib-python-headless numpy scipy";

/// A candidate object: a built-in part or a shared mesh.
struct Source {
    name: String,
    /// Part name or file path.
    spec: String,
    unit: Option<LengthUnit>,
}

/// The shared meshes (path under the data folder, unit), interleaved with the parts.
const FILES: &[(&str, &str, LengthUnit)] = &[
    (
        "featuretype",
        "trimesh-cad-parts/featuretype.STL",
        LengthUnit::Inch,
    ),
    (
        "bunny",
        "stanford-bunny/reconstruction/bun_zipper.ply",
        LengthUnit::Metre,
    ),
    ("box", "trimesh-cad-parts/box.STL", LengthUnit::Inch),
    (
        "plate_holes",
        "trimesh-cad-parts/plate_holes.STL",
        LengthUnit::Millimetre,
    ),
    (
        "octagonal_pocket",
        "trimesh-cad-parts/octagonal_pocket.stl",
        LengthUnit::Metre,
    ),
    (
        "abc_00000050",
        "abc-sample/00000050_80d90bfdd2e74e709956122a_trimesh_000.stl",
        LengthUnit::Metre,
    ),
    (
        "idler_riser",
        "trimesh-cad-parts/idler_riser.STL",
        LengthUnit::Inch,
    ),
    (
        "parasaurolophus",
        "uwa-opencv-surface-matching/parasaurolophus_6700.ply",
        LengthUnit::Millimetre,
    ),
    (
        "angle_block",
        "trimesh-cad-parts/angle_block.STL",
        LengthUnit::Inch,
    ),
    (
        "cycloidal",
        "trimesh-cad-parts/cycloidal.ply",
        LengthUnit::Metre,
    ),
    (
        "fandisk",
        "trimesh-cad-parts/fandisk.obj",
        LengthUnit::Metre,
    ),
    ("busted", "trimesh-cad-parts/busted.STL", LengthUnit::Inch),
    (
        "1002_tray_bottom",
        "trimesh-cad-parts/1002_tray_bottom.STL",
        LengthUnit::Millimetre,
    ),
];

/// `$MARR_DATA_DIR`, else `--data` when it exists, else `../shared/data` beside the
/// workspace this binary was built from.
pub(crate) fn data_root(data: &Path) -> PathBuf {
    if let Ok(d) = std::env::var("MARR_DATA_DIR") {
        return PathBuf::from(d);
    }
    if data.is_dir() {
        return data.to_path_buf();
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data")
}

/// Parts and shared meshes, interleaved; missing files are listed in `notes`.
fn catalog(root: &Path, notes: &mut Vec<String>) -> Vec<Source> {
    let parts: Vec<Source> = marr::sim::parts::library()
        .iter()
        .map(|e| Source {
            name: e.name.to_string(),
            spec: e.name.to_string(),
            unit: None,
        })
        .collect();
    let mut files = Vec::new();
    for (name, rel, unit) in FILES {
        let p = root.join(rel);
        if p.is_file() {
            files.push(Source {
                name: (*name).to_string(),
                spec: p.display().to_string(),
                unit: Some(*unit),
            });
        } else {
            notes.push(format!("{name}: {} not found, left out", p.display()));
        }
    }
    let mut out = Vec::new();
    let (mut a, mut b) = (parts.into_iter(), files.into_iter());
    loop {
        match (a.next(), b.next()) {
            (None, None) => break,
            (x, y) => out.extend(x.into_iter().chain(y)),
        }
    }
    out
}

/// The benchmark objects as (name, part name or file path, unit) for other benchmarks
/// (`marr bench classify`); missing files are listed in `notes`.
pub(crate) fn catalog_sources(
    root: &Path,
    notes: &mut Vec<String>,
) -> Vec<(String, String, Option<LengthUnit>)> {
    catalog(root, notes)
        .into_iter()
        .map(|s| (s.name, s.spec, s.unit))
        .collect()
}

/// SplitMix64: a small seeded generator (the CLI carries no `rand`).
struct SplitMix(u64);

impl SplitMix {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
}

/// An object of the benchmark with what the evaluation needs.
struct Object {
    name: String,
    spec: String,
    unit: Option<LengthUnit>,
    mesh: TriangleMesh,
    diameter: f64,
    known: bool,
    /// About 2,000 surface samples (model frame) for ADD-S, and the closest-point BVH of
    /// the mesh they are measured against.
    adds_points: Vec<Point3<f64>>,
    adds_surface: MeshDistance,
}

impl Object {
    fn load(src: &Source) -> Result<Self> {
        let m = marr::pipelines::model::load_model(&src.spec, src.unit)
            .with_context(|| format!("loading {}", src.name))?;
        let mesh = m.mesh;
        let diameter = mesh
            .bounding_box()
            .map(|b| b.diagonal())
            .filter(|d| *d > 0.0)
            .context("the mesh has no extent")?;
        let area = mesh.area();
        let s = sample_surface(
            &mesh,
            &SamplingParams {
                resolution_m: (area / 2000.0).sqrt(),
                seed: 3,
                ..Default::default()
            },
        )?;
        let adds_points = s.cloud.points;
        let adds_surface = MeshDistance::build(&mesh)?;
        Ok(Self {
            name: src.name.clone(),
            spec: src.spec.clone(),
            unit: src.unit,
            mesh,
            diameter,
            known: false,
            adds_points,
            adds_surface,
        })
    }

    /// ADD-S of `found` against `truth` (both sensor_from_model), over the diameter: the
    /// mean distance of the samples at the found pose to the model SURFACE at the true pose
    /// (not to the nearest sample, whose spacing would floor the error of a symmetric
    /// object's flipped pose at about a third of the spacing).
    fn adds(&self, found: &Isometry3<f64>, truth: &Isometry3<f64>) -> f64 {
        let m = truth.inverse() * found;
        let sum: f64 = self
            .adds_points
            .iter()
            .map(|p| {
                self.adds_surface
                    .closest(&(m * p), f64::INFINITY)
                    .map_or(f64::NAN, |c| c.dist_sq.sqrt())
            })
            .sum();
        sum / self.adds_points.len().max(1) as f64 / self.diameter
    }
}

/// One query view.
struct QueryView {
    id: String,
    object: usize,
    image: RangeImage,
    truth: Isometry3<f64>,
}

/// A random view of `mesh` by the query camera (`marr_sim::view_sphere::random_view`: 320 x
/// 320 pinhole, 40 deg field of view, 2.5-4 bounding radii, random roll, 0.2 mm noise); the
/// true sensor_from_model with it.
fn render_query(
    mesh: &TriangleMesh,
    rng: &mut SplitMix,
    noise_seed: u64,
) -> Result<(RangeImage, Isometry3<f64>)> {
    let params = marr::sim::view_sphere::RandomViewParams {
        noise_sigma_m: QUERY_SIGMA_M,
        ..Default::default()
    };
    let seed = rng.next_u64() ^ noise_seed.rotate_left(32);
    Ok(marr::sim::view_sphere::random_view(mesh, &params, seed)?)
}

/// The query's points in the sensor frame (the sensor at the origin).
fn query_cloud(img: &RangeImage) -> PointCloud {
    let mut c = img.to_cloud();
    // `to_cloud` records world_from_sensor as the viewpoint, but the points are in the
    // sensor frame: the sensor is at the origin of the cloud's frame.
    c.viewpoint = Some(Isometry3::identity());
    PointCloud {
        points: c.points,
        viewpoint: c.viewpoint,
        ..Default::default()
    }
}

/// One method's answer to one query.
#[derive(Debug, Clone, Serialize)]
struct Answer {
    /// The object named, null when rejected.
    object: Option<String>,
    /// Best score (also when rejected).
    score: f64,
    /// Found pose (model -> sensor), null when rejected.
    #[serde(serialize_with = "ser_pose")]
    sensor_from_model: Option<Isometry3<f64>>,
    /// Seconds for this query.
    seconds: f64,
    /// ADD-S over the diameter, when the object is right.
    adds: Option<f64>,
    /// Error, when the method failed on the query.
    error: Option<String>,
}

impl Answer {
    fn failed(e: String) -> Self {
        Self {
            object: None,
            score: 0.0,
            sensor_from_model: None,
            seconds: 0.0,
            adds: None,
            error: Some(e),
        }
    }
}

/// Per-query record of the JSON report.
#[derive(Debug, Serialize)]
struct QueryRecord {
    id: String,
    truth: String,
    known: bool,
    pixels: usize,
    #[serde(serialize_with = "ser_pose")]
    true_sensor_from_model: Option<Isometry3<f64>>,
    marr: Answer,
    marr_features_seconds: f64,
    marr_retrieval_seconds: f64,
    marr_examined_views: usize,
    ppf: Option<Answer>,
    fpfh: Option<Answer>,
}

/// One method over all queries.
#[derive(Debug, Clone, Serialize)]
struct MethodSummary {
    method: String,
    /// Whether it ran; `note` says why not.
    ran: bool,
    note: Option<String>,
    known_queries: usize,
    correct: usize,
    /// Correct / known queries.
    top1: Option<f64>,
    /// Mean seconds per query (known and unknown).
    mean_seconds: Option<f64>,
    /// Correct answers with ADD-S under 2 % of the diameter, over the correct answers.
    adds_ok_of_correct: Option<f64>,
    /// The same over all known queries.
    adds_ok_of_known: Option<f64>,
    /// Median ADD-S of the correct answers (fraction of the diameter).
    median_adds: Option<f64>,
    unknown_queries: usize,
    rejected_unknown: usize,
    /// Rejected / unknown queries.
    rejection: Option<f64>,
    /// Known queries answered with no object.
    rejected_known: usize,
    /// Seconds to prepare the models (database build for marr, training for PPF, surface
    /// samples for FPFH).
    build_seconds: Option<f64>,
    /// Queries the method failed on with an error.
    errors: usize,
}

/// marr's stage breakdown.
#[derive(Debug, Clone, Serialize)]
struct MarrStages {
    /// Mean seconds of the query features (per 320 x 320 view).
    features_seconds: f64,
    /// Mean seconds of the two-tier retrieval.
    retrieval_seconds: f64,
    /// Mean seconds of matching, poses, ICP and verification.
    verification_seconds: f64,
    /// Mean of examined_views / database_views.
    examined_fraction: f64,
}

/// A peer against marr.
#[derive(Debug, Clone, Serialize)]
struct Ratio {
    peer: String,
    /// peer mean seconds / marr mean seconds (above 1: marr is faster).
    time_ratio: Option<f64>,
    /// marr top-1 minus the peer's (percentage points).
    top1_difference_pts: Option<f64>,
    /// marr rejection minus the peer's (percentage points).
    rejection_difference_pts: Option<f64>,
    /// marr ADD-S-ok-of-known minus the peer's (percentage points).
    adds_difference_pts: Option<f64>,
}

/// The report (JSON of `marr bench recognize --json`).
#[derive(Debug, Serialize)]
struct Report {
    benchmark: &'static str,
    objects: Vec<String>,
    unknown_objects: Vec<String>,
    views_per_object: usize,
    database_views: usize,
    queries_per_object: usize,
    known_queries: usize,
    unknown_queries: usize,
    /// Query renders redrawn for having fewer than 500 valid pixels.
    redrawn_views: usize,
    /// Wall time of the database build (views, features, clusters, SQLite).
    build_seconds: f64,
    /// Of which rendering the views and computing their features.
    views_seconds: f64,
    /// Loading the database into the recognizer.
    load_seconds: f64,
    accept_score: f64,
    adds_threshold: f64,
    query_camera: &'static str,
    renderer: QueryRenderer,
    seed: u64,
    threads: usize,
    marr: MethodSummary,
    marr_stages: MarrStages,
    ppf: MethodSummary,
    fpfh: MethodSummary,
    ratios: Vec<Ratio>,
    notes: Vec<String>,
    queries: Vec<QueryRecord>,
}

fn bar(len: u64, quiet: bool) -> ProgressBar {
    if quiet || !std::io::stderr().is_terminal() {
        return ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::hidden());
    }
    let b = ProgressBar::new(len);
    b.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} {msg} [{elapsed_precise}]")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    b.enable_steady_tick(Duration::from_millis(200));
    b
}

fn mean(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0).then(|| s / n as f64)
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[v.len() / 2])
}

/// Sets `adds` on a right answer.
fn grade(a: &mut Answer, obj: &Object, truth: &Isometry3<f64>) {
    if a.object.as_deref() == Some(obj.name.as_str()) {
        a.adds = a.sensor_from_model.map(|p| obj.adds(&p, truth));
    }
}

fn summarize(
    method: &str,
    answers: Option<Vec<(&Answer, &Object)>>,
    note: Option<String>,
    build_seconds: Option<f64>,
) -> MethodSummary {
    let Some(answers) = answers else {
        return MethodSummary {
            method: method.into(),
            ran: false,
            note,
            known_queries: 0,
            correct: 0,
            top1: None,
            mean_seconds: None,
            adds_ok_of_correct: None,
            adds_ok_of_known: None,
            median_adds: None,
            unknown_queries: 0,
            rejected_unknown: 0,
            rejection: None,
            rejected_known: 0,
            build_seconds,
            errors: 0,
        };
    };
    let known: Vec<&Answer> = answers
        .iter()
        .filter(|(_, o)| o.known)
        .map(|(a, _)| *a)
        .collect();
    let unknown: Vec<&Answer> = answers
        .iter()
        .filter(|(_, o)| !o.known)
        .map(|(a, _)| *a)
        .collect();
    let correct: Vec<&Answer> = answers
        .iter()
        .filter(|(a, o)| o.known && a.object.as_deref() == Some(o.name.as_str()))
        .map(|(a, _)| *a)
        .collect();
    let adds: Vec<f64> = correct.iter().filter_map(|a| a.adds).collect();
    let adds_ok = adds.iter().filter(|&&x| x < ADDS_OK).count();
    let rejected_unknown = unknown.iter().filter(|a| a.object.is_none()).count();
    let frac = |n: usize, d: usize| (d > 0).then(|| n as f64 / d as f64);
    MethodSummary {
        method: method.into(),
        ran: true,
        note,
        known_queries: known.len(),
        correct: correct.len(),
        top1: frac(correct.len(), known.len()),
        mean_seconds: mean(answers.iter().map(|(a, _)| a.seconds)),
        adds_ok_of_correct: frac(adds_ok, correct.len()),
        adds_ok_of_known: frac(adds_ok, known.len()),
        median_adds: median(adds),
        unknown_queries: unknown.len(),
        rejected_unknown,
        rejection: frac(rejected_unknown, unknown.len()),
        rejected_known: known.iter().filter(|a| a.object.is_none()).count(),
        build_seconds,
        errors: answers.iter().filter(|(a, _)| a.error.is_some()).count(),
    }
}

fn ratio(marr: &MethodSummary, peer: &MethodSummary) -> Ratio {
    let pts = |a: Option<f64>, b: Option<f64>| a.zip(b).map(|(a, b)| 100.0 * (a - b));
    Ratio {
        peer: peer.method.clone(),
        time_ratio: peer
            .mean_seconds
            .zip(marr.mean_seconds)
            .filter(|(_, m)| *m > 0.0)
            .map(|(p, m)| p / m),
        top1_difference_pts: pts(marr.top1, peer.top1),
        rejection_difference_pts: pts(marr.rejection, peer.rejection),
        adds_difference_pts: pts(marr.adds_ok_of_known, peer.adds_ok_of_known),
    }
}

fn write_cloud(path: &Path, points: Vec<Point3<f64>>, normals: Vec<Vector3<f64>>) -> Result<()> {
    let cloud = PointCloud {
        points,
        normals: Some(normals),
        ..Default::default()
    };
    io::write_path(
        &Document::new(Geometry::Cloud(cloud)),
        path,
        &WriteOptions {
            encoding: Encoding::BinaryLittleEndian,
            overwrite: true,
            ..Default::default()
        },
    )?;
    Ok(())
}

/// The PPF script: `$MARR_PPF_SCRIPT`, else the workspace's `crates/marr/scripts`.
fn ppf_script() -> Option<PathBuf> {
    script("MARR_PPF_SCRIPT", "ppf_peer.py")
}

/// `$env` when set, else `name` in the workspace's `crates/marr/scripts`.
fn script(env: &str, name: &str) -> Option<PathBuf> {
    if let Ok(p) = std::env::var(env) {
        return Some(PathBuf::from(p));
    }
    let mut candidates = vec![PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../marr/scripts")
        .join(name)];
    if let Ok(exe) = std::env::current_exe() {
        // target/release/marr -> the workspace root.
        if let Some(root) = exe.parent().and_then(Path::parent).and_then(Path::parent) {
            candidates.push(root.join("crates/marr/scripts").join(name));
        }
    }
    candidates.into_iter().find(|p| p.is_file())
}

/// Install line printed when Open3D is missing.
const OPEN3D_INSTALL: &str =
    "pip install open3d numpy scipy (Debian also: apt-get install libusb-1.0-0)";

/// `--queries` views of every object by Open3D's ray caster (`render_open3d.py`: a 320 x 320
/// pinhole with a 45 deg field of view, the bounding sphere 45-85 % of the width, random
/// rotation, 0.2 mm range noise), read back from the PCDs it writes through the same
/// path as `marr recognize` ([`marr::pipelines::recognize::query_view`]).
fn render_queries_open3d(
    a: &BenchRecognizeArgs,
    objects: &[Object],
    work: &Path,
    quiet: bool,
) -> Result<Vec<QueryView>> {
    let script = script("MARR_RENDER_SCRIPT", "render_open3d.py")
        .context("crates/marr/scripts/render_open3d.py not found (set MARR_RENDER_SCRIPT)")?;
    let dir = work.join("open3d-queries");
    if !dir.is_dir() {
        std::fs::create_dir(&dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut meshes = Vec::new();
    for (oi, o) in objects.iter().enumerate() {
        let path = dir.join(format!("model{oi:03}.ply"));
        io::write_path(
            &Document::new(Geometry::Mesh(o.mesh.clone())),
            &path,
            &WriteOptions {
                encoding: Encoding::BinaryLittleEndian,
                overwrite: true,
                ..Default::default()
            },
        )?;
        meshes.push(serde_json::json!({
            "name": format!("o{oi:03}"), "path": path, "views": a.queries,
        }));
    }
    let jobs = dir.join("jobs.json");
    let spec = serde_json::json!({
        "meshes": meshes, "seed": a.seed, "size": 320, "fov_deg": 45.0,
        "noise_m": QUERY_SIGMA_M, "span": [0.45, 0.85], "min_pixels": MIN_PIXELS,
    });
    std::fs::write(&jobs, serde_json::to_vec_pretty(&spec)?)?;
    let pb = bar(1, quiet);
    pb.set_message("rendering queries with Open3D");
    let out = Command::new(&a.python)
        .arg(&script)
        .arg(&jobs)
        .arg(&dir)
        .stdin(Stdio::null())
        .output()
        .with_context(|| format!("could not start {}", a.python))?;
    pb.finish_and_clear();
    if !out.status.success() {
        bail!(
            "render_open3d.py failed ({}): {}\nInstall: {OPEN3D_INSTALL}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let truth: serde_json::Value = serde_json::from_slice(
        &std::fs::read(dir.join("truth.json")).context("render_open3d.py wrote no truth.json")?,
    )?;
    let mut queries = Vec::new();
    for v in truth["views"].as_array().context("truth.json: no views")? {
        let file = v["file"]
            .as_str()
            .context("truth.json: a view without a file")?;
        let name = v["object"].as_str().unwrap_or_default();
        let oi: usize = name
            .strip_prefix('o')
            .and_then(|n| n.parse().ok())
            .filter(|&k| k < objects.len())
            .with_context(|| format!("truth.json: unknown object {name}"))?;
        let truth_file = pose_from_json(&v["sensor_from_model"])
            .with_context(|| format!("truth.json: {file}: no rigid sensor_from_model"))?;
        let doc = io::read_path(&dir.join(file), &Default::default())?;
        let qv = marr::pipelines::recognize::query_view(doc.geometry)?;
        queries.push(QueryView {
            id: format!("q{:04}", queries.len()),
            object: oi,
            image: qv.image,
            truth: qv.file_from_query.inverse() * truth_file,
        });
    }
    Ok(queries)
}

/// Runs the OpenCV PPF peer; answers in query order, and the training seconds.
fn run_ppf(
    python: &str,
    work: &Path,
    objects: &[Object],
    queries: &[QueryView],
    accept: f64,
    quiet: bool,
) -> Result<(Vec<Answer>, f64, String), String> {
    let script =
        ppf_script().ok_or("crates/marr/scripts/ppf_peer.py not found (set MARR_PPF_SCRIPT)")?;
    let probe = Command::new(python)
        .args([
            "-c",
            "import cv2, numpy; cv2.ppf_match_3d_PPF3DDetector; print(cv2.__version__)",
        ])
        .output()
        .map_err(|e| format!("could not start {python}: {e}"))?;
    if !probe.status.success() {
        let err = String::from_utf8_lossy(&probe.stderr);
        return Err(format!(
            "OpenCV PPF not available ({}); install with `{PPF_INSTALL}`",
            err.lines().last().unwrap_or("").trim()
        ));
    }
    let version = String::from_utf8_lossy(&probe.stdout).trim().to_string();
    let (mdir, qdir) = (work.join("ppf-models"), work.join("ppf-queries"));
    for d in [&mdir, &qdir] {
        let _ = std::fs::remove_dir_all(d);
        std::fs::create_dir_all(d).map_err(|e| format!("{}: {e}", d.display()))?;
    }
    let prep = || -> Result<()> {
        for o in objects.iter().filter(|o| o.known) {
            let s = sample_surface(
                &o.mesh,
                &SamplingParams {
                    resolution_m: o.diameter / 200.0,
                    seed: 5,
                    ..Default::default()
                },
            )?;
            let normals = s.cloud.normals.clone().unwrap_or_default();
            write_cloud(
                &mdir.join(format!("{}.ply", o.name)),
                s.cloud.points,
                normals,
            )?;
        }
        for q in queries {
            let c = query_cloud(&q.image);
            let n = estimate_normals(
                &c,
                &NormalParams {
                    neighborhood: Neighborhood::Knn(20),
                    orientation: Orientation::Viewpoint(Point3::origin()),
                    ..Default::default()
                },
            )?;
            write_cloud(&qdir.join(format!("{}.ply", q.id)), c.points, n.normals)?;
        }
        Ok(())
    };
    prep().map_err(|e| format!("writing the PPF inputs: {}", super::chain(&e)))?;
    let result = work.join("ppf-result.json");
    let log = std::fs::File::create(work.join("ppf.log")).map_err(|e| e.to_string())?;
    let stage = crate::progress::Stage::start(
        &format!(
            "OpenCV PPF: training {} detectors, matching {} queries (log: {})",
            objects.iter().filter(|o| o.known).count(),
            queries.len(),
            work.join("ppf.log").display()
        ),
        quiet,
    );
    let status = Command::new(python)
        .arg(&script)
        .arg("--models")
        .arg(&mdir)
        .arg("--queries")
        .arg(&qdir)
        .arg("--out")
        .arg(&result)
        .stdout(Stdio::null())
        .stderr(Stdio::from(log))
        .status()
        .map_err(|e| format!("could not start {python}: {e}"))?;
    stage.finish();
    if !status.success() {
        let log = std::fs::read_to_string(work.join("ppf.log")).unwrap_or_default();
        return Err(format!(
            "ppf_peer.py failed ({status}): {}",
            log.lines().last().unwrap_or("").trim()
        ));
    }
    let v: serde_json::Value = std::fs::read(&result)
        .map_err(|e| e.to_string())
        .and_then(|b| serde_json::from_slice(&b).map_err(|e| e.to_string()))
        .map_err(|e| format!("reading {}: {e}", result.display()))?;
    let train: f64 = v["train_seconds"]
        .as_object()
        .map(|m| m.values().filter_map(|x| x.as_f64()).sum())
        .unwrap_or(f64::NAN);
    let mut by_id = std::collections::HashMap::new();
    for q in v["queries"].as_array().into_iter().flatten() {
        if let Some(id) = q["query"].as_str() {
            by_id.insert(id.to_string(), q.clone());
        }
    }
    let answers = queries
        .iter()
        .map(|q| {
            let Some(r) = by_id.get(&q.id) else {
                return Answer::failed("no answer from ppf_peer.py".into());
            };
            let score = r["score"].as_f64().unwrap_or(0.0);
            let pose = pose_from_json(&r["sensor_from_model"]);
            let object = r["object"]
                .as_str()
                .filter(|_| score >= accept && pose.is_some())
                .map(String::from);
            Answer {
                sensor_from_model: if object.is_some() { pose } else { None },
                object,
                score,
                seconds: r["seconds"].as_f64().unwrap_or(f64::NAN),
                adds: None,
                error: None,
            }
        })
        .collect();
    Ok((answers, train, format!("opencv {version}")))
}

/// A 4 x 4 row-major JSON matrix as a rigid motion (rotation re-orthonormalised).
fn pose_from_json(v: &serde_json::Value) -> Option<Isometry3<f64>> {
    let rows = v.as_array()?;
    let mut m = marr::geom::Matrix3::zeros();
    let mut t = Vector3::zeros();
    for (i, row) in rows.iter().take(3).enumerate() {
        let r = row.as_array()?;
        for j in 0..3 {
            m[(i, j)] = r.get(j)?.as_f64()?;
        }
        t[i] = r.get(3)?.as_f64()?;
    }
    if !(m.iter().all(|x| x.is_finite()) && t.iter().all(|x| x.is_finite())) {
        return None;
    }
    let rot = marr::geom::UnitQuaternion::from_matrix(&m);
    Some(Isometry3::from_parts(t.into(), rot))
}

/// The FPFH + RANSAC peer on one query: best marr verification score over every model.
fn fpfh_query(
    rec: &Recognizer,
    q: &QueryView,
    models: &[(&Object, PointCloud)],
    params: &RecognizeParams,
    seed: u64,
) -> Answer {
    let cloud = query_cloud(&q.image);
    let mut secs = 0.0;
    let mut best: Option<(f64, &str, Isometry3<f64>, bool)> = None;
    let mut errors = Vec::new();
    for (o, model) in models {
        let t = Instant::now();
        let gp = GlobalParams {
            seed,
            ..GlobalParams::for_voxel(0.015 * o.diameter)
        };
        let r = register_global(&cloud, model, &gp);
        secs += t.elapsed().as_secs_f64();
        let r = match r {
            Ok(r) => r,
            Err(e) => {
                errors.push(format!("{}: {e}", o.name));
                continue;
            }
        };
        if matches!(
            r.stop_reason,
            GlobalStopReason::NoConsistentSample | GlobalStopReason::TooFewCorrespondences
        ) {
            continue;
        }
        let pose = r.target_from_source.inverse();
        let (score, accepted) = match rec.score_pose(&q.image, &o.name, &pose, params) {
            Ok(Some(v)) => (v.score, params.accepts(&v)),
            Ok(None) => continue,
            Err(e) => {
                errors.push(format!("{}: scoring: {e}", o.name));
                continue;
            }
        };
        if best.as_ref().is_none_or(|b| score > b.0) {
            best = Some((score, o.name.as_str(), pose, accepted));
        }
    }
    let score = best.as_ref().map(|b| b.0).unwrap_or(0.0);
    // The same acceptance rule as marr's answers (score and share of the query explained).
    let accepted = best.filter(|b| b.3);
    Answer {
        object: accepted.map(|b| b.1.to_string()),
        score,
        sensor_from_model: accepted.map(|b| b.2),
        seconds: secs,
        adds: None,
        error: (errors.len() == models.len() && !models.is_empty()).then(|| errors.join("; ")),
    }
}

/// Adds `--objects` objects to a new database at `db_path` (one that fails is replaced by
/// the next of `sources`) and loads `--unknown` more that stay out; returns them with the
/// seconds spent adding (all of it, and rendering views with their features).
fn build_database(
    a: &BenchRecognizeArgs,
    sources: &[Source],
    db_path: &Path,
    quiet: bool,
    notes: &mut Vec<String>,
) -> Result<(Vec<Object>, f64, f64)> {
    let mut objects: Vec<Object> = Vec::new();
    let mut rest = sources.iter();
    let pb = bar(a.objects as u64, quiet);
    let mut build_seconds = 0.0;
    let mut views_seconds = 0.0;
    while objects.iter().filter(|o| o.known).count() < a.objects {
        let Some(src) = rest.next() else {
            pb.finish_and_clear();
            bail!("not enough objects could be added ({})", notes.join("; "));
        };
        pb.set_message(format!("database: {}", src.name));
        let mut obj = match Object::load(src) {
            Ok(o) => o,
            Err(e) => {
                notes.push(format!("{}: {}; left out", src.name, super::chain(&e)));
                continue;
            }
        };
        let params = DbAddParams {
            name: Some(obj.name.clone()),
            unit: obj.unit,
            views: a.views,
            representations: vec![],
            ..Default::default()
        };
        let t = Instant::now();
        let added = add_part_or_file(db_path, &obj.spec, &params);
        build_seconds += t.elapsed().as_secs_f64();
        match added {
            Ok(r) => {
                views_seconds += r.views_seconds;
                if !r.views_dropped.is_empty() {
                    notes.push(format!(
                        "{}: {} of {} views dropped",
                        obj.name,
                        r.views_dropped.len(),
                        a.views
                    ));
                }
                obj.known = true;
                objects.push(obj);
                pb.inc(1);
            }
            Err(e) => notes.push(format!("{}: not added ({e}); left out", src.name)),
        }
    }
    pb.finish_and_clear();
    while objects.iter().filter(|o| !o.known).count() < a.unknown {
        let Some(src) = rest.next() else {
            bail!("not enough objects left for --unknown {}", a.unknown);
        };
        match Object::load(src) {
            Ok(o) => objects.push(o),
            Err(e) => notes.push(format!("{}: {}; left out", src.name, super::chain(&e))),
        }
    }
    Ok((objects, build_seconds, views_seconds))
}

/// `--queries` views of every object by the query camera (module docs), redrawn when they
/// have fewer than 500 valid pixels; returns them and the number redrawn.
fn render_queries(
    a: &BenchRecognizeArgs,
    objects: &[Object],
    quiet: bool,
    notes: &mut Vec<String>,
) -> Result<(Vec<QueryView>, usize)> {
    let mut rng = SplitMix(a.seed);
    let mut queries = Vec::new();
    let mut redrawn = 0;
    let mut draws = 0u64;
    let pb = bar((objects.len() * a.queries) as u64, quiet);
    pb.set_message("rendering queries");
    for (oi, o) in objects.iter().enumerate() {
        let mut made = 0;
        let mut tries = 0;
        while made < a.queries && tries < 10 * a.queries {
            let noise_seed = a.seed.wrapping_mul(1_000_003).wrapping_add(draws);
            draws += 1;
            tries += 1;
            let (image, truth) = render_query(&o.mesh, &mut rng, noise_seed)?;
            if image.valid_count() < MIN_PIXELS {
                redrawn += 1;
                continue;
            }
            queries.push(QueryView {
                id: format!("q{:04}", queries.len()),
                object: oi,
                image,
                truth,
            });
            made += 1;
            pb.inc(1);
        }
        if made < a.queries {
            notes.push(format!(
                "{}: only {made} of {} queries with {MIN_PIXELS}+ valid pixels",
                o.name, a.queries
            ));
        }
    }
    pb.finish_and_clear();

    Ok((queries, redrawn))
}

/// Removes a work folder when dropped (also on errors).
struct RemoveOnDrop(PathBuf);

impl Drop for RemoveOnDrop {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Runs `marr bench recognize` and prints its report.
pub fn run(a: &BenchRecognizeArgs) -> Result<()> {
    if a.objects == 0 || a.views == 0 || a.queries == 0 {
        bail!("--objects, --views and --queries must be positive");
    }
    let t_all = Instant::now();
    let quiet = a.json;
    let mut notes = Vec::new();
    let root = data_root(&a.data);
    let sources = catalog(&root, &mut notes);
    let need = a.objects + a.unknown;
    if sources.len() < need {
        bail!(
            "{need} objects asked for ({} + {} unknown), {} available (the {} built-in parts \
             and the shared meshes under {}; set MARR_DATA_DIR or --data)",
            a.objects,
            a.unknown,
            sources.len(),
            marr::sim::parts::names().len(),
            root.display()
        );
    }
    // Work folder: --out, else a temporary one removed at the end.
    let (work, keep) = match &a.out {
        Some(d) => (d.clone(), true),
        None => (
            std::env::temp_dir().join(format!("marr-bench-recognize-{}", std::process::id())),
            false,
        ),
    };
    // marr creates the output directory it is given, never the directories above it.
    if !work.is_dir() {
        std::fs::create_dir(&work).with_context(|| format!("creating {}", work.display()))?;
    }
    let db_path = work.join("bench-recognize.sqlite");
    for ext in ["", "-wal", "-shm", "-journal"] {
        let _ = std::fs::remove_file(format!("{}{ext}", db_path.display()));
    }

    let _cleanup = (!keep).then(|| RemoveOnDrop(work.clone()));
    let (objects, build_seconds, views_seconds) =
        build_database(a, &sources, &db_path, quiet, &mut notes)?;
    let t_load = Instant::now();
    let rec = marr::pipelines::recognize::open_recognizer(&db_path)?;
    // Prepare every model surface now, so the first query does not pay for it.
    for o in &rec.objects {
        let _ = o.surface();
    }
    let load_seconds = t_load.elapsed().as_secs_f64();
    let params = RecognizeParams::default();

    let (queries, redrawn) = match a.renderer {
        QueryRenderer::Marr => render_queries(a, &objects, quiet, &mut notes)?,
        QueryRenderer::Open3d => (render_queries_open3d(a, &objects, &work, quiet)?, 0),
    };

    // marr.
    let pb = bar(queries.len() as u64, quiet);
    pb.set_message("marr recognize");
    let mut marr_answers = Vec::new();
    let mut stages = Vec::new();
    for q in &queries {
        let t = Instant::now();
        match rec.recognize(&q.image, &params) {
            Ok(r) => {
                marr_answers.push(Answer {
                    object: r.object.clone(),
                    score: r.score,
                    sensor_from_model: r.sensor_from_model.filter(|_| r.object.is_some()),
                    seconds: r.seconds.total,
                    adds: None,
                    error: None,
                });
                stages.push((
                    r.seconds.features,
                    r.seconds.retrieval,
                    r.seconds.verification,
                    r.examined_views,
                    r.database_views,
                ));
            }
            Err(e) => {
                let mut ans = Answer::failed(e.to_string());
                ans.seconds = t.elapsed().as_secs_f64();
                marr_answers.push(ans);
                stages.push((f64::NAN, f64::NAN, f64::NAN, 0, rec.views.len()));
            }
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    let database_views = rec.views.len();

    // FPFH + RANSAC against every model.
    let (fpfh_answers, fpfh_note, fpfh_build) = if a.peers {
        let t = Instant::now();
        let mut models = Vec::new();
        for o in objects.iter().filter(|o| o.known) {
            let s = sample_surface(
                &o.mesh,
                &SamplingParams {
                    resolution_m: o.diameter / 100.0,
                    seed: 4,
                    ..Default::default()
                },
            )?;
            models.push((o, s.cloud));
        }
        let build = t.elapsed().as_secs_f64();
        let pb = bar(queries.len() as u64, quiet);
        pb.set_message("FPFH + RANSAC against every model");
        let answers: Vec<Answer> = queries
            .iter()
            .enumerate()
            .map(|(i, q)| {
                let ans = fpfh_query(&rec, q, &models, &params, i as u64);
                pb.inc(1);
                ans
            })
            .collect();
        pb.finish_and_clear();
        (
            Some(answers),
            Some("marr register_global per model, voxel 1.5 % of the diameter; best marr verification score wins; seconds are the registrations'".to_string()),
            Some(build),
        )
    } else {
        (None, Some("peer skipped (--no-peer)".to_string()), None)
    };

    // OpenCV PPF.
    let (ppf_answers, ppf_note, ppf_build) = if a.peers {
        match run_ppf(
            &a.python,
            &work,
            &objects,
            &queries,
            params.accept_score,
            quiet,
        ) {
            Ok((ans, train, version)) => (
                Some(ans),
                Some(format!(
                    "{version}, cv2.ppf_match_3d via ppf_peer.py (script defaults)"
                )),
                Some(train),
            ),
            Err(e) => (None, Some(e), None),
        }
    } else {
        (None, Some("peer skipped (--no-peer)".to_string()), None)
    };

    // Grade.
    let mut fpfh_answers = fpfh_answers;
    let mut ppf_answers = ppf_answers;
    for (i, q) in queries.iter().enumerate() {
        let o = &objects[q.object];
        grade(&mut marr_answers[i], o, &q.truth);
        if let Some(v) = fpfh_answers.as_mut() {
            grade(&mut v[i], o, &q.truth);
        }
        if let Some(v) = ppf_answers.as_mut() {
            grade(&mut v[i], o, &q.truth);
        }
    }
    fn pair<'a>(
        v: Option<&'a Vec<Answer>>,
        queries: &[QueryView],
        objects: &'a [Object],
    ) -> Option<Vec<(&'a Answer, &'a Object)>> {
        v.map(|v| {
            v.iter()
                .zip(queries)
                .map(|(a, q)| (a, &objects[q.object]))
                .collect()
        })
    }
    let marr_summary = summarize(
        "marr (COSMOS)",
        pair(Some(&marr_answers), &queries, &objects),
        None,
        Some(build_seconds),
    );
    let ppf_summary = summarize(
        "OpenCV PPF",
        pair(ppf_answers.as_ref(), &queries, &objects),
        ppf_note,
        ppf_build,
    );
    let fpfh_summary = summarize(
        "FPFH + RANSAC",
        pair(fpfh_answers.as_ref(), &queries, &objects),
        fpfh_note,
        fpfh_build,
    );
    let finite = |x: &f64| x.is_finite();
    let marr_stages = MarrStages {
        features_seconds: mean(stages.iter().map(|s| s.0).filter(finite)).unwrap_or(f64::NAN),
        retrieval_seconds: mean(stages.iter().map(|s| s.1).filter(finite)).unwrap_or(f64::NAN),
        verification_seconds: mean(stages.iter().map(|s| s.2).filter(finite)).unwrap_or(f64::NAN),
        examined_fraction: mean(
            stages
                .iter()
                .filter(|s| s.4 > 0 && s.0.is_finite())
                .map(|s| s.3 as f64 / s.4 as f64),
        )
        .unwrap_or(f64::NAN),
    };
    let ratios = [&ppf_summary, &fpfh_summary]
        .into_iter()
        .filter(|p| p.ran)
        .map(|p| ratio(&marr_summary, p))
        .collect();
    let records = queries
        .iter()
        .enumerate()
        .map(|(i, q)| {
            let o = &objects[q.object];
            QueryRecord {
                id: q.id.clone(),
                truth: o.name.clone(),
                known: o.known,
                pixels: q.image.valid_count(),
                true_sensor_from_model: Some(q.truth),
                marr: marr_answers[i].clone(),
                marr_features_seconds: stages[i].0,
                marr_retrieval_seconds: stages[i].1,
                marr_examined_views: stages[i].3,
                ppf: ppf_answers.as_ref().map(|v| v[i].clone()),
                fpfh: fpfh_answers.as_ref().map(|v| v[i].clone()),
            }
        })
        .collect();
    notes.push(format!(
        "whole run {:.1} s; times are wall clock on {} threads shared with whatever else runs",
        t_all.elapsed().as_secs_f64(),
        rayon::current_num_threads()
    ));
    let report = Report {
        benchmark: "recognize",
        objects: objects
            .iter()
            .filter(|o| o.known)
            .map(|o| o.name.clone())
            .collect(),
        unknown_objects: objects
            .iter()
            .filter(|o| !o.known)
            .map(|o| o.name.clone())
            .collect(),
        views_per_object: a.views,
        database_views,
        queries_per_object: a.queries,
        known_queries: marr_summary.known_queries,
        unknown_queries: marr_summary.unknown_queries,
        redrawn_views: redrawn,
        build_seconds,
        views_seconds,
        load_seconds,
        accept_score: params.accept_score,
        adds_threshold: ADDS_OK,
        query_camera: match a.renderer {
            QueryRenderer::Marr => {
                "marr's simulator: 320 x 320 pinhole, 40 deg field of view, 2.5-4 bounding \
                 radii, random direction and roll, 0.2 mm Gaussian range noise"
            }
            QueryRenderer::Open3d => {
                "Open3D RaycastingScene (render_open3d.py): 320 x 320 pinhole, 45 deg field \
                 of view, bounding sphere 45-85 % of the width, random rotation, 0.2 mm \
                 Gaussian range noise, read back from PCD files"
            }
        },
        renderer: a.renderer,
        seed: a.seed,
        threads: rayon::current_num_threads(),
        marr: marr_summary,
        marr_stages,
        ppf: ppf_summary,
        fpfh: fpfh_summary,
        ratios,
        notes,
        queries: records,
    };
    if let Some(d) = &a.out {
        let p = d.join("bench-recognize.json");
        std::fs::write(&p, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    print_table(&report)?;
    if let Some(d) = &a.out {
        outln!("report: {}", d.join("bench-recognize.json").display());
    }
    Ok(())
}

fn print_table(r: &Report) -> Result<()> {
    let pct = |x: Option<f64>| {
        x.map(|v| format!("{:.1} %", 100.0 * v))
            .unwrap_or_else(|| "-".into())
    };
    let secs = |x: Option<f64>| x.map(|v| format!("{v:.3}")).unwrap_or_else(|| "-".into());
    outln!(
        "recognition: {} objects x {} views ({} database views), {} queries per object \
         ({} known, {} of {} unknown object(s)), {} threads, seed {}",
        r.objects.len(),
        r.views_per_object,
        r.database_views,
        r.queries_per_object,
        r.known_queries,
        r.unknown_queries,
        r.unknown_objects.len(),
        r.threads,
        r.seed
    );
    outln!("  objects: {}", r.objects.join(", "));
    outln!("  unknown: {}", r.unknown_objects.join(", "));
    outln!(
        "  database build {:.1} s (views and features {:.1} s), load {:.2} s",
        r.build_seconds,
        r.views_seconds,
        r.load_seconds
    );
    outln!(
        "  {:<15} {:>8} {:>10} {:>12} {:>11} {:>9} {:>10}",
        "method",
        "top-1",
        "s/query",
        "ADD-S<2%",
        "rejected",
        "median",
        "build s"
    );
    outln!(
        "  {:<15} {:>8} {:>10} {:>12} {:>11} {:>9} {:>10}",
        "",
        "",
        "",
        "of correct",
        "unknown",
        "ADD-S",
        ""
    );
    for m in [&r.marr, &r.ppf, &r.fpfh] {
        if !m.ran {
            outln!(
                "  {:<15} did not run: {}",
                m.method,
                m.note.as_deref().unwrap_or("?")
            );
            continue;
        }
        outln!(
            "  {:<15} {:>8} {:>10} {:>12} {:>11} {:>9} {:>10}",
            m.method,
            pct(m.top1),
            secs(m.mean_seconds),
            pct(m.adds_ok_of_correct),
            pct(m.rejection),
            pct(m.median_adds),
            m.build_seconds
                .map(|s| format!("{s:.1}"))
                .unwrap_or_else(|| "-".into())
        );
    }
    let s = &r.marr_stages;
    outln!(
        "  marr stages: features {:.3} s per 320 x 320 view, retrieval {:.2} ms, verification \
         {:.3} s; {:.1} % of the database views examined",
        s.features_seconds,
        1e3 * s.retrieval_seconds,
        s.verification_seconds,
        100.0 * s.examined_fraction
    );
    for x in &r.ratios {
        let f = |v: Option<f64>| {
            v.map(|v| format!("{v:+.1} pts"))
                .unwrap_or_else(|| "-".into())
        };
        outln!(
            "  vs {:<13} time {} (peer / marr, above 1: marr faster); marr - peer: top-1 {}, \
             ADD-S {}, rejection {}",
            x.peer,
            x.time_ratio
                .map(|t| format!("{t:.2}x"))
                .unwrap_or_else(|| "-".into()),
            f(x.top1_difference_pts),
            f(x.adds_difference_pts),
            f(x.rejection_difference_pts)
        );
    }
    for m in [&r.ppf, &r.fpfh] {
        if let (true, Some(n)) = (m.ran, &m.note) {
            outln!("  {}: {n}", m.method);
        }
    }
    for n in &r.notes {
        outln!("  note: {n}");
    }
    Ok(())
}
