//! `marr merge VIEW... [--poses FILE] --out MODEL` and `marr register SOURCE TARGET --global`
//! (the FPFH + RANSAC benchmark against Open3D, `marr bench global`, is the CLI's).
//!
//! **Views.** Every view file becomes a cloud in its own frame (range images flatten to their
//! valid pixels, meshes to their vertices) with PCA normals facing its sensor. The sensor
//! position follows [`ViewpointRule`]: by default the file's own viewpoint, except for
//! Cyberware range scans (PLY `obj_info is_cyberware_data 1`, the Stanford repository's
//! scans), whose scanner looks down the scan's `-z` axis and whose files carry no pose: the
//! sensor is put 1 m up `+z`.
//!
//! **Pose files** (`--poses FILE`, written back next to the model): a Stanford `.conf`
//! (`bmesh <file> tx ty tz qx qy qz qw`, matched to the views by file name), or JSON, either
//! what [`poses_json`] writes — `{"views": [{"file": "bun000.ply", "world_from_view":
//! [[...], ...]}, ...]}` — an object `{"bun000.ply": [[...], ...], ...}`, or a bare array of
//! row-major 4 x 4 matrices in view order; or a Redwood / Open3D trajectory `.log`
//! ([`parse_poses_log`], record `i` for the `i`-th view). Views a file does not name get no starting pose
//! and are placed by global alignment ([`marr_register::global`]).
//!
//! **Global registration** ([`register_global_files`]): FPFH + RANSAC from no initial
//! guess, then point-to-plane ICP on the full clouds; the voxel size defaults to 1/70 of the
//! target's bounding-box diagonal (3 mm on the 0.2 m bunny, 5 cm on Open3D's `cloud_bin`
//! fragments), the scale Open3D's tutorial uses.

use marr_features::normals::{estimate_normals, NormalParams, Orientation};
use marr_features::FeatureError;
use marr_geom::transform::pose_difference;
use marr_geom::PointCloud;
use marr_io::{Document, Geometry, IoError, WriteOptions};
use marr_register::global::{register_global, GlobalParams, GlobalResult, GlobalStopReason};
use marr_register::icp::StopReason;
use marr_register::multiview::{
    build_model, MultiviewParams, MultiviewResult, StartSource, BUNNY_SPACING_M,
};
use marr_register::RegisterError;
use nalgebra::{Isometry3, Point3};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

use marr_io::pose::pose_matrix;
pub use marr_io::pose::{
    parse_poses_json, parse_poses_log, poses_conf, poses_json, read_view_poses, truth_from_conf,
    view_name,
};

pub mod picture;
pub use picture::ViewAgreement;

/// Width and height (pixels) of each panel of `MODEL.png`.
pub const PICTURE_PANEL_PX: u32 = 640;

/// Errors of the merge and global-registration pipelines.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MergeError {
    /// Reading or writing a file failed.
    #[error(transparent)]
    Io(#[from] IoError),
    /// Registration could not run.
    #[error(transparent)]
    Register(#[from] RegisterError),
    /// Normal estimation failed.
    #[error(transparent)]
    Features(#[from] FeatureError),
    /// Normals could not be estimated on one view.
    #[error("view {path}: {source}")]
    ViewFeatures {
        /// The view's file.
        path: PathBuf,
        /// The normal estimator's error.
        #[source]
        source: FeatureError,
    },
    /// A view has too few points with a normal to be registered.
    #[error(
        "view {path}: only {with_normal} of {points} points have a normal (collinear, \
         coincident or non-finite points); a view needs at least {need}"
    )]
    ViewTooSmall {
        /// The view's file.
        path: PathBuf,
        /// Points read.
        points: usize,
        /// Points with a finite normal.
        with_normal: usize,
        /// Minimum needed.
        need: usize,
    },
    /// The request itself is unusable (no views, bad voxel size).
    #[error("{0}")]
    Request(String),
}

/// Where a view's sensor is, for normal signs and the visibility test.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[non_exhaustive]
pub enum ViewpointRule {
    /// The file's viewpoint, except Cyberware scans (sensor 1 m up the scan's `+z`; see the
    /// module docs). The default.
    #[default]
    Auto,
    /// Always the file's viewpoint (the origin of its sensor frame when it has none).
    FromFile,
    /// This sensor position, in every view's own frame (metres).
    InView(Point3<f64>),
}

/// The sensor pose of a Cyberware scan: 1 m up its `+z` axis, looking down `-z`.
const CYBERWARE_VIEWPOINT_M: f64 = 1.0;

/// The sensor pose [`ViewpointRule::Auto`] gives a Cyberware range scan (PLY `obj_info
/// is_cyberware_data 1`): 1 m up the scan's `+z` axis, in the scan's frame (metres); `None`
/// for any other geometry.
pub fn cyberware_viewpoint(g: &Geometry) -> Option<Isometry3<f64>> {
    is_cyberware(g).then(|| Isometry3::translation(0.0, 0.0, CYBERWARE_VIEWPOINT_M))
}

/// A Cyberware range scan ([`marr_geom::SensorModel::is_cyberware`] says which
/// descriptions are).
fn is_cyberware(g: &Geometry) -> bool {
    matches!(g, Geometry::Range(r) if r.sensor.is_cyberware())
}

/// Fewest points with a normal a view must have (below it no registration is meaningful).
pub const MIN_VIEW_POINTS: usize = 10;

/// Reads one view as a cloud in its own frame with normals facing its sensor (see the
/// module docs); `viewpoint` is set to the sensor pose the rule picked.
///
/// # Errors
/// [`MergeError::Io`] for unreadable files, [`MergeError::ViewFeatures`] when normals cannot
/// be estimated (too few points), [`MergeError::ViewTooSmall`] when fewer than
/// [`MIN_VIEW_POINTS`] points have a normal (collinear or non-finite points).
pub fn read_view(
    path: &Path,
    rule: ViewpointRule,
    normals: &NormalParams,
    read_options: &marr_io::ReadOptions,
) -> Result<PointCloud, MergeError> {
    let doc = marr_io::read_path(path, read_options)?;
    view_cloud(doc.geometry, path, rule, normals)
}

/// [`read_view`] of a geometry already in memory: the cloud of one view in its own frame
/// with normals facing its sensor; `path` names the view in errors.
///
/// # Errors
/// As [`read_view`], without the reading errors.
pub fn view_cloud(
    geometry: Geometry,
    path: &Path,
    rule: ViewpointRule,
    normals: &NormalParams,
) -> Result<PointCloud, MergeError> {
    let cyberware = is_cyberware(&geometry);
    let mut c = match geometry {
        Geometry::Cloud(c) => c,
        Geometry::Range(r) => r.to_cloud(),
        Geometry::Mesh(m) => m.to_cloud(),
    };
    let sensor = match rule {
        ViewpointRule::InView(p) => Isometry3::translation(p.x, p.y, p.z),
        ViewpointRule::Auto if cyberware => Isometry3::translation(0.0, 0.0, CYBERWARE_VIEWPOINT_M),
        _ => c.viewpoint.unwrap_or_else(Isometry3::identity),
    };
    c.viewpoint = Some(sensor);
    if c.normals.is_none() {
        let est = estimate_normals(
            &c,
            &NormalParams {
                orientation: Orientation::Viewpoint(Point3::from(sensor.translation.vector)),
                ..*normals
            },
        )
        .map_err(|source| MergeError::ViewFeatures {
            path: path.to_path_buf(),
            source,
        })?;
        c.normals = Some(est.normals);
    }
    let with_normal = c.normals.as_ref().map_or(0, |n| {
        n.iter()
            .zip(&c.points)
            .filter(|(n, p)| {
                n.iter().all(|x| x.is_finite())
                    && n.norm() > 0.5
                    && p.coords.iter().all(|x| x.is_finite())
            })
            .count()
    });
    if with_normal < MIN_VIEW_POINTS {
        return Err(MergeError::ViewTooSmall {
            path: path.to_path_buf(),
            points: c.len(),
            with_normal,
            need: MIN_VIEW_POINTS,
        });
    }
    Ok(c)
}

/// Parameters of [`merge_views`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MergeParams {
    /// Sequential registration, joint refinement and merge voxel (defaults tuned on the
    /// Stanford bunny scans: see [`MultiviewParams`]).
    pub multiview: MultiviewParams,
    /// Normals of views that carry none (default 20 nearest, PCA; the sign faces the sensor).
    pub normals: NormalParams,
    /// Where each view's sensor is.
    pub viewpoint: ViewpointRule,
    /// How to read the views (unit, depth scale, camera intrinsics for depth images).
    pub read_options: marr_io::ReadOptions,
    /// Use [`MergeParams::multiview`] as given. By default (`false`) the first view's
    /// sampling spacing `s` is measured and, unless it is within a factor of about 1.4 of
    /// the bunny's ([`BUNNY_SPACING_M`]), the lengths are replaced by
    /// [`MultiviewParams::scaled`] with the power of two nearest `s / 0.5 mm` (the gauge
    /// is kept). Powers of two keep the tuned defaults exactly on bunny-like data.
    pub fixed_lengths: bool,
}

/// The median nearest-neighbour distance of a view's finite points (metres), from up to
/// 4,000 of them ([`marr_geom::neighbors::median_spacing`]).
pub fn view_spacing(c: &PointCloud) -> Option<f64> {
    marr_geom::neighbors::median_spacing(&c.points, 4000)
}

/// The factor [`MergeParams::fixed_lengths`] applies for a first-view spacing `s`.
pub fn length_scale_for(spacing_m: f64) -> f64 {
    let r = (spacing_m / BUNNY_SPACING_M).log2().round();
    if r.is_finite() {
        2f64.powi(r.clamp(-20.0, 20.0) as i32)
    } else {
        1.0
    }
}

/// One view in [`MergeSummary`].
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct MergeViewSummary {
    /// File name (as matched in pose files).
    pub file: String,
    /// Points of the view.
    pub points: usize,
    /// `anchor` (defines the world frame), `given` (pose file) or `global` (FPFH + RANSAC).
    pub start: String,
    /// Model points facing this view's sensor, its sequential ICP target.
    pub visible_model_points: usize,
    /// Sequential ICP: iterations, RMSE (metres), stop reason (absent for the anchor).
    pub icp_iterations: Option<usize>,
    /// RMSE of the sequential ICP (metres).
    pub icp_rmse_m: Option<f64>,
    /// Why the sequential ICP stopped.
    pub icp_stop_reason: Option<String>,
    /// Geometric stability of the sequential ICP's final pairs (Gelfand et al. 2003): the
    /// smallest over largest eigenvalue of the point-to-plane constraint (absent for the
    /// anchor).
    pub icp_condition: Option<f64>,
    /// The motions the sequential ICP's pairs leave weakly constrained, in words (absent
    /// when none are: condition above `IcpParams::weak_constraint_condition`).
    pub icp_weak_motions: Option<String>,
    /// Final pose, row-major 4 x 4 (`p_in_world = M * p_in_view`).
    pub world_from_view: [[f64; 4]; 4],
    /// How far the joint refinement moved the view from its sequential pose (degrees, mm).
    pub joint_change_deg_mm: (f64, f64),
    /// How far the final pose is from the given one (degrees, mm; absent without one).
    pub from_given_deg_mm: Option<(f64, f64)>,
    /// How well the view agrees with the others at the final poses ([`picture`]).
    pub agreement: ViewAgreement,
}

/// The JSON report of `marr merge`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct MergeSummary {
    /// Per-view results in input order.
    pub views: Vec<MergeViewSummary>,
    /// Points of the merged model.
    pub model_points: usize,
    /// Joint refinement: iterations run.
    pub joint_iterations: Option<usize>,
    /// Joint refinement: RMS point-to-plane residual before / after (metres).
    pub joint_rmse_m: Option<(f64, f64)>,
    /// Joint refinement: overlapping ordered view pairs used.
    pub joint_overlapping_pairs: Option<usize>,
    /// Joint refinement: whether the updates fell below the stop threshold.
    pub joint_converged: Option<bool>,
    /// Why the joint refinement was skipped (the sequential poses are written), if it was.
    pub joint_skipped: Option<String>,
    /// World frame of the poses: `fit-given` (fitted to the given poses) or `first-view`
    /// (the first view's; also when fewer than two poses were given).
    pub gauge: String,
    /// For `fit-given`: the rotation (degrees) and translation (mm) of the motion that moved
    /// every pose from the first view's frame onto the given poses' (translation at the
    /// world origin).
    pub gauge_correction_deg_mm: Option<(f64, f64)>,
    /// The factor the registration lengths were scaled by for the data's spacing (1 on
    /// bunny-like data; see [`MergeParams::fixed_lengths`]).
    pub length_scale: f64,
    /// Seconds spent (reading, normals, registration, merging).
    pub seconds: f64,
}

/// Output of [`merge_views`].
#[derive(Debug, Clone)]
pub struct MergeOutput {
    /// The merged model in the world frame (labels = input view index).
    pub model: PointCloud,
    /// The view names, in input order.
    pub files: Vec<String>,
    /// Final `world_from_view` per view, in input order.
    pub world_from_view: Vec<Isometry3<f64>>,
    /// The full multi-view result (views in processing order: see [`MergeOutput::order`]).
    pub result: MultiviewResult,
    /// `order[k]` = input index of the `k`-th processed view (the first view with a given
    /// pose anchors the world frame, so it goes first).
    pub order: Vec<usize>,
    /// The report.
    pub summary: MergeSummary,
    /// The views coloured by view and by disagreement ([`picture`]), written as `MODEL.png`.
    pub picture: image::RgbImage,
}

/// Merges views into one model (see the module docs and
/// [`marr_register::multiview::build_model`]). With a pose file, the first view it names
/// anchors the world frame during registration (its pose is kept up to the joint
/// refinement), and with the default [`marr_register::multiview::Gauge::FitGiven`] the
/// final poses are then moved together onto all given poses; without one, the first view
/// anchors the frame and the others are placed by global alignment.
///
/// # Errors
/// [`MergeError::Request`] for fewer than two views, and the errors of reading, normals,
/// pose files and registration.
pub fn merge_views(
    paths: &[PathBuf],
    poses: Option<&Path>,
    params: &MergeParams,
) -> Result<MergeOutput, MergeError> {
    let t = Instant::now();
    if paths.len() < 2 {
        return Err(MergeError::Request(format!(
            "merging needs at least two views, got {}",
            paths.len()
        )));
    }
    let files: Vec<String> = paths.iter().map(|p| view_name(p)).collect();
    let given = match poses {
        Some(p) => read_view_poses(p, &files)?,
        None => vec![None; paths.len()],
    };
    let views: Vec<PointCloud> = paths
        .iter()
        .map(|p| read_view(p, params.viewpoint, &params.normals, &params.read_options))
        .collect::<Result<_, _>>()?;
    merge_view_clouds(views, files, &given, params, t)
}

/// [`merge_views`] of views already in memory (what the Python package's `marr.merge`
/// calls): each `(geometry, name)` is made a view by [`view_cloud`] (the name, a file name
/// as in a pose file, names it in the summary and in errors); `given[k]` is the
/// `world_from_view` pose of view `k` if known (a pose file's, [`read_view_poses`]), and the
/// first given one anchors the world frame. `params.read_options` is not used.
///
/// # Errors
/// As [`merge_views`], without the reading errors; [`MergeError::Request`] also when
/// `given` does not hold one entry per view.
pub fn merge_geometries(
    views: Vec<(Geometry, String)>,
    given: &[Option<Isometry3<f64>>],
    params: &MergeParams,
) -> Result<MergeOutput, MergeError> {
    let t = Instant::now();
    if views.len() < 2 {
        return Err(MergeError::Request(format!(
            "merging needs at least two views, got {}",
            views.len()
        )));
    }
    if given.len() != views.len() {
        return Err(MergeError::Request(format!(
            "{} views but {} initial poses",
            views.len(),
            given.len()
        )));
    }
    let files: Vec<String> = views.iter().map(|(_, n)| n.clone()).collect();
    let clouds: Vec<PointCloud> = views
        .into_iter()
        .map(|(g, n)| view_cloud(g, Path::new(&n), params.viewpoint, &params.normals))
        .collect::<Result<_, _>>()?;
    merge_view_clouds(clouds, files, given, params, t)
}

/// The merge of views (clouds with normals facing their sensors) named `files`, `t` the
/// start of the run.
fn merge_view_clouds(
    views: Vec<PointCloud>,
    files: Vec<String>,
    given: &[Option<Isometry3<f64>>],
    params: &MergeParams,
    t: Instant,
) -> Result<MergeOutput, MergeError> {
    let first = given.iter().position(Option::is_some).unwrap_or(0);
    let order: Vec<usize> = std::iter::once(first)
        .chain((0..views.len()).filter(|&k| k != first))
        .collect();
    let ordered: Vec<PointCloud> = order.iter().map(|&k| views[k].clone()).collect();
    let init: Vec<Option<Isometry3<f64>>> = order.iter().map(|&k| given[k]).collect();
    let (length_scale, scaled);
    let multiview = if params.fixed_lengths {
        length_scale = 1.0;
        &params.multiview
    } else {
        length_scale = view_spacing(&ordered[0]).map_or(1.0, length_scale_for);
        if length_scale == 1.0 {
            &params.multiview
        } else {
            scaled = MultiviewParams {
                gauge: params.multiview.gauge,
                ..MultiviewParams::scaled(length_scale)
            };
            &scaled
        }
    };
    let result = build_model(&ordered, &init, multiview)?;
    let mut world_from_view = vec![Isometry3::identity(); views.len()];
    for (pos, &k) in order.iter().enumerate() {
        world_from_view[k] = result.world_from_view[pos];
    }
    let mut model = result.model.clone();
    if let Some(labels) = &mut model.labels {
        for l in labels.iter_mut() {
            if let Some(&k) = order.get(*l as usize) {
                *l = k as u32;
            }
        }
    }
    let (agreement, picture) = picture::agreement(
        &views,
        &world_from_view,
        &files,
        length_scale,
        PICTURE_PANEL_PX,
    );
    let mut summary_views: Vec<Option<MergeViewSummary>> = vec![None; views.len()];
    for (pos, &k) in order.iter().enumerate() {
        let rep = &result.views[pos];
        let icp = rep.icp.as_ref();
        let (da, dd) = pose_difference(
            &result.sequential_world_from_view[pos],
            &result.world_from_view[pos],
        );
        summary_views[k] = Some(MergeViewSummary {
            file: files[k].clone(),
            points: views[k].len(),
            start: match rep.start {
                StartSource::Anchor => "anchor",
                StartSource::Given => "given",
                StartSource::Global => "global",
                _ => "other",
            }
            .into(),
            visible_model_points: rep.visible_model_points,
            icp_iterations: icp.map(|r| r.iterations),
            icp_rmse_m: icp.map(|r| r.rmse_m),
            icp_stop_reason: icp.map(|r| stop_name(&r.stop_reason)),
            icp_condition: icp.and_then(|r| r.stability.as_ref()).map(|s| s.condition),
            icp_weak_motions: icp
                .and_then(|r| r.stability.as_ref())
                .filter(|s| s.weakly_constrained)
                .map(|s| s.describe_weak()),
            world_from_view: pose_matrix(&world_from_view[k]),
            joint_change_deg_mm: (da.to_degrees(), dd * 1e3),
            from_given_deg_mm: given[k].map(|g| {
                let (a, d) = pose_difference(&world_from_view[k], &g);
                (a.to_degrees(), d * 1e3)
            }),
            agreement: agreement[k],
        });
    }
    let j = result.joint.as_ref();
    let summary = MergeSummary {
        views: summary_views.into_iter().flatten().collect(),
        model_points: model.len(),
        joint_iterations: j.map(|j| j.iterations),
        joint_rmse_m: j.map(|j| (j.rmse_before_m, j.rmse_after_m)),
        joint_overlapping_pairs: j.map(|j| j.overlaps.len()),
        joint_converged: j.map(|j| j.converged),
        joint_skipped: result.joint_skipped.clone(),
        gauge: if result.gauge_correction.is_some() {
            "fit-given"
        } else {
            "first-view"
        }
        .into(),
        gauge_correction_deg_mm: result.gauge_correction.map(|g| {
            (
                g.rotation.angle().to_degrees(),
                g.translation.vector.norm() * 1e3,
            )
        }),
        length_scale,
        seconds: t.elapsed().as_secs_f64(),
    };
    Ok(MergeOutput {
        model,
        files,
        world_from_view,
        result,
        order,
        summary,
        picture,
    })
}

fn stop_name(s: &StopReason) -> String {
    match s {
        StopReason::Converged => "converged".into(),
        StopReason::MaxIterations => "max-iterations".into(),
        StopReason::Diverged => "diverged".into(),
        StopReason::TooFewCorrespondences => "too-few-correspondences".into(),
        StopReason::Degenerate(r) => format!("degenerate: {r}"),
        other => format!("{other:?}"),
    }
}

/// The files [`write_merge`] wrote.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct MergeFiles {
    /// The merged model.
    pub model: PathBuf,
    /// The poses as a Stanford `.conf` (`MODEL` with extension `.conf`).
    pub conf: PathBuf,
    /// The poses as JSON (`MODEL` with extension `.poses.json`).
    pub json: PathBuf,
    /// The picture of the views and their agreement (`MODEL` with extension `.png`).
    pub picture: PathBuf,
}

/// The files [`write_merge`] writes for `model_path`: the model, `<stem>.conf` and
/// `<stem>.poses.json` beside it (so a caller can refuse existing outputs before merging).
pub fn merge_output_paths(model_path: &Path) -> MergeFiles {
    MergeFiles {
        model: model_path.to_path_buf(),
        conf: model_path.with_extension("conf"),
        json: model_path.with_extension("poses.json"),
        picture: model_path.with_extension("png"),
    }
}

/// Writes the merged model to `model_path` (format from its extension) and the poses next to
/// it as `.conf` and `.poses.json`, with the picture, as one set of sibling files (all
/// written, then renamed into place together).
///
/// # Errors
/// [`MergeError::Io`] when a file exists and `overwrite` is off, or writing fails.
pub fn write_merge(
    out: &MergeOutput,
    model_path: &Path,
    overwrite: bool,
) -> Result<MergeFiles, MergeError> {
    let files = merge_output_paths(model_path);
    for p in [&files.model, &files.conf, &files.json, &files.picture] {
        marr_io::output::check_output_file(p, overwrite)?;
    }
    // Every content first, then the four files as one sibling set
    // ([`marr_io::output::write_sibling_files`]): a failure leaves no mix of old and new.
    let format =
        marr_io::Format::from_extension(model_path).ok_or_else(|| IoError::UnknownFormat {
            path: model_path.to_path_buf(),
            hint: "cannot tell the output format from the extension".into(),
        })?;
    let mut model = Vec::new();
    marr_io::format::write_to(
        &Document::new(Geometry::Cloud(out.model.clone())),
        format,
        &WriteOptions {
            overwrite,
            ..Default::default()
        },
        &mut model,
        model_path,
    )?;
    let conf = poses_conf(&out.files, &out.world_from_view);
    let json = poses_json(&out.files, &out.world_from_view);
    let picture = crate::render::encode_png(&out.picture).map_err(|e| IoError::Io {
        path: files.picture.clone(),
        source: std::io::Error::other(e.to_string()),
    })?;
    marr_io::output::write_sibling_files(
        &[
            (&files.model, &model),
            (&files.conf, conf.as_bytes()),
            (&files.json, json.as_bytes()),
            (&files.picture, &picture),
        ],
        overwrite,
    )?;
    Ok(files)
}

/// Parameters of [`register_global_files`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GlobalRegisterParams {
    /// Voxel size of the descriptors (metres); `None` = 1/70 of the target's bounding-box
    /// diagonal.
    pub voxel_size_m: Option<f64>,
    /// Full parameters; when set they win over `voxel_size_m` (default
    /// [`GlobalParams::for_voxel`] with ICP refinement).
    pub global: Option<GlobalParams>,
    /// Where each file's sensor is (normal signs).
    pub viewpoint: ViewpointRule,
    /// Normals of clouds that carry none.
    pub normals: NormalParams,
    /// How to read both files (unit, depth scale, camera intrinsics for depth images).
    pub read_options: marr_io::ReadOptions,
    /// Changes to the ICP refinement after RANSAC (`marr register --global --method
    /// --max-distance --iterations`); unset fields keep [`GlobalParams::for_voxel`]'s.
    pub refine: RefineOverrides,
}

/// Overrides of the ICP refinement of a global registration (`None` keeps the default).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RefineOverrides {
    /// Error metric.
    pub method: Option<marr_register::icp::IcpMethod>,
    /// Largest correspondence distance (metres).
    pub max_correspondence_distance_m: Option<f64>,
    /// Iteration limit.
    pub max_iterations: Option<usize>,
}

impl RefineOverrides {
    /// `icp` with the set fields replaced.
    pub fn apply(&self, icp: &mut marr_register::icp::IcpParams) {
        if let Some(m) = self.method {
            icp.method = m;
        }
        if let Some(d) = self.max_correspondence_distance_m {
            icp.max_correspondence_distance_m = d;
        }
        if let Some(n) = self.max_iterations {
            icp.max_iterations = n;
        }
    }
}

/// The JSON of `marr register --global`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct GlobalRegisterSummary {
    /// Whether a pose was found (RANSAC found a consistent hypothesis).
    pub found: bool,
    /// Final pose, row-major 4 x 4 (`p_in_target = M * p_in_source`).
    pub target_from_source: [[f64; 4]; 4],
    /// The RANSAC pose before ICP.
    pub coarse_target_from_source: [[f64; 4]; 4],
    /// Voxel size used (metres).
    pub voxel_size_m: f64,
    /// Points after downsampling (source, target).
    pub downsampled: (usize, usize),
    /// Feature correspondences.
    pub correspondences: usize,
    /// Correspondences within the inlier distance at the RANSAC pose.
    pub correspondence_inliers: usize,
    /// RANSAC hypotheses drawn.
    pub ransac_iterations: usize,
    /// Why RANSAC stopped.
    pub ransac_stop_reason: GlobalStopReason,
    /// Open3D-style fitness of the RANSAC pose on the downsampled clouds.
    pub fitness: f64,
    /// Open3D-style inlier RMSE of the RANSAC pose (metres).
    pub inlier_rmse_m: f64,
    /// ICP refinement: why it stopped (absent when it did not run).
    pub icp_stop_reason: Option<String>,
    /// ICP refinement RMSE (metres).
    pub icp_rmse_m: Option<f64>,
    /// ICP refinement inlier fraction.
    pub icp_inlier_fraction: Option<f64>,
    /// ICP refinement iterations.
    pub icp_iterations: Option<usize>,
    /// Seconds spent (normals, features, RANSAC, ICP).
    pub seconds: f64,
    /// Why the result must not be used (no consistent RANSAC hypothesis, or the ICP
    /// refinement failed); `marr register --global` exits non-zero then.
    pub failure: Option<String>,
    /// Reasons to doubt a result that is not a failure.
    pub warnings: Vec<String>,
}

/// Output of [`register_global_files`].
#[derive(Debug, Clone)]
pub struct GlobalRegisterOutcome {
    /// The full result.
    pub result: GlobalResult,
    /// The report.
    pub summary: GlobalRegisterSummary,
    /// The source moved into the target frame.
    pub aligned: PointCloud,
}

/// Default voxel of global alignment for a cloud: 1/70 of its bounding-box diagonal.
pub fn auto_voxel(c: &PointCloud) -> Option<f64> {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in &c.points {
        if p.coords.iter().all(|v| v.is_finite()) {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
    }
    let d = (0..3).map(|a| (hi[a] - lo[a]).powi(2)).sum::<f64>().sqrt();
    (d.is_finite() && d > 0.0).then_some(d / 70.0)
}

/// Aligns `source` onto `target` with no initial guess (FPFH + RANSAC, then ICP; see the
/// module docs). A failed search is `found = false` in the summary, not an error.
///
/// # Errors
/// [`MergeError::Request`] when no voxel size can be derived (empty target), and the errors
/// of reading, normals and registration (e.g. clouds too small for descriptors).
pub fn register_global_files(
    source: &Path,
    target: &Path,
    params: &GlobalRegisterParams,
) -> Result<GlobalRegisterOutcome, MergeError> {
    let t = Instant::now();
    let src = read_view(
        source,
        params.viewpoint,
        &params.normals,
        &params.read_options,
    )?;
    let tgt = read_view(
        target,
        params.viewpoint,
        &params.normals,
        &params.read_options,
    )?;
    register_global_views(src, tgt, target, params, t)
}

/// [`register_global_files`] of two geometries in memory (what the Python package's
/// `marr.register(..., global_init=True)` calls): each is made a view by [`view_cloud`]
/// (`source` and `target` name them in errors), then aligned as `marr register --global`
/// aligns the files. `params.read_options` is not used.
///
/// # Errors
/// As [`register_global_files`], without the reading errors.
pub fn register_global_geometries(
    source: (Geometry, &Path),
    target: (Geometry, &Path),
    params: &GlobalRegisterParams,
) -> Result<GlobalRegisterOutcome, MergeError> {
    let t = Instant::now();
    let src = view_cloud(source.0, source.1, params.viewpoint, &params.normals)?;
    let tgt = view_cloud(target.0, target.1, params.viewpoint, &params.normals)?;
    register_global_views(src, tgt, target.1, params, t)
}

/// The alignment of two views (clouds with normals facing their sensors), `t` the start of
/// the run for the summary's seconds.
fn register_global_views(
    src: PointCloud,
    tgt: PointCloud,
    target: &Path,
    params: &GlobalRegisterParams,
    t: Instant,
) -> Result<GlobalRegisterOutcome, MergeError> {
    let mut gp = match (&params.global, params.voxel_size_m) {
        (Some(g), _) => g.clone(),
        (None, Some(v)) => GlobalParams::for_voxel(v),
        (None, None) => GlobalParams::for_voxel(auto_voxel(&tgt).ok_or_else(|| {
            MergeError::Request(format!("{}: no finite point", target.display()))
        })?),
    };
    if let Some(icp) = gp.refine.as_mut() {
        params.refine.apply(icp);
    }
    let r = register_global(&src, &tgt, &gp)?;
    let found = matches!(
        r.stop_reason,
        GlobalStopReason::Confidence | GlobalStopReason::MaxIterations
    );
    let mut aligned = src;
    aligned.transform(&r.target_from_source);
    let icp = r.refinement.as_ref();
    let (mut failure, warnings) = match icp {
        Some(i) => {
            crate::pipelines::register::icp_verdict_for(i, gp.refine.as_ref().map(|p| p.method))
        }
        None => (None, Vec::new()),
    };
    if !found {
        failure = Some(format!(
            "global alignment found no consistent pose (RANSAC: {:?} after {} hypotheses, {} \
             feature correspondences)",
            r.stop_reason, r.iterations, r.correspondences
        ));
    }
    let summary = GlobalRegisterSummary {
        failure,
        warnings,
        found,
        target_from_source: pose_matrix(&r.target_from_source),
        coarse_target_from_source: pose_matrix(&r.coarse_target_from_source),
        voxel_size_m: gp.voxel_size_m,
        downsampled: r.downsampled,
        correspondences: r.correspondences,
        correspondence_inliers: r.correspondence_inliers,
        ransac_iterations: r.iterations,
        ransac_stop_reason: r.stop_reason,
        fitness: r.fitness,
        inlier_rmse_m: r.inlier_rmse_m,
        icp_stop_reason: icp.map(|i| stop_name(&i.stop_reason)),
        icp_rmse_m: icp.map(|i| i.rmse_m),
        icp_inlier_fraction: icp.map(|i| i.inlier_fraction),
        icp_iterations: icp.map(|i| i.iterations),
        seconds: t.elapsed().as_secs_f64(),
    };
    Ok(GlobalRegisterOutcome {
        result: r,
        summary,
        aligned,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn views_without_normals_are_named() {
        let dir = marr_testkit::temp_dir("merge-degenerate-view");
        let line = dir.join("line.xyz");
        let text: String = (0..50)
            .map(|i| format!("{} 0 0\n", i as f64 * 1e-3))
            .collect();
        std::fs::write(&line, text).expect("write");
        let one = dir.join("one.xyz");
        std::fs::write(&one, "0 0 0\n").expect("write");
        let p = MergeParams::default();
        let r = merge_views(&[line.clone(), line.clone()], None, &p);
        match r {
            Err(MergeError::ViewTooSmall {
                path,
                points: 50,
                with_normal: 0,
                ..
            }) => assert_eq!(path, line),
            other => panic!("collinear view: {other:?}"),
        }
        let r = merge_views(&[one.clone(), line], None, &p);
        match r {
            Err(e @ MergeError::ViewFeatures { .. }) => {
                assert!(e.to_string().contains("one.xyz"), "names the view: {e}")
            }
            other => panic!("one-point view: {other:?}"),
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn merge_needs_two_views() {
        let r = merge_views(&[PathBuf::from("a.ply")], None, &MergeParams::default());
        assert!(matches!(r, Err(MergeError::Request(_))), "{r:?}");
    }
}
