//! `marr segment RANGE_IMAGE --out DIR [--params FILE]`: range image -> planes and quadrics
//! -> specialised surfaces -> B-rep -> STEP (seed 003, issue 4 item 8).
//!
//! [`run_segment`] reads any range image `marr_io::read_path` returns as
//! `Geometry::Range` (organised PCD, Stanford PLY scans, depth PNG + intrinsics), runs
//! [`marr_segment::segment_range_image`], the B-rep ([`marr_segment::brep::build_brep`],
//! which specialises the quadrics) and writes into `DIR`:
//!
//! - `labels.png`: 16-bit grey label image (0 = no surface);
//! - `labels_preview.png`: the same labels in colour ([`crate::render::label_image`]: the
//!   [`crate::render::label_color`] palette, 0 black), pixel for pixel, since most viewers
//!   show a 16-bit label image black;
//! - `overlay.png`: the label colours ([`crate::render::label_color`]) blended 60/40 over
//!   the range image shaded by its normals (Lambert, light along the viewing ray), with a
//!   legend on the right: the pure colour and `LABEL KIND` of every label present;
//! - `segments.ply`: the labelled points coloured by label (binary PLY with a `label`);
//! - `brep.json`: the [`Brep`] (schema in `marr_segment::brep`);
//! - `model.step`: AP214 face-based surface model (`SHELL_BASED_SURFACE_MODEL` of one
//!   `OPEN_SHELL`: a single range view never sees the back of a part, so no closed solid is
//!   claimed) built by [`brep_to_shell`]: one face per plane, cylinder, cone or sphere with
//!   one outer bound and one inner bound per hole, loops oriented about the face normal,
//!   intersection edges shared by the two faces (general quadrics and ellipsoids have no
//!   AP214 elementary surface and are left out, as are faces whose loops cross;
//!   `report.json` counts them in `step_skipped_surfaces`). A plane whose B-rep loop folds
//!   or cannot be closed is written instead with its region's own pixel boundary carried
//!   along the rays onto the plane ([`add_pixel_boundary_faces`]; its edges are not shared,
//!   `step_pixel_boundary_faces` counts them);
//! - `index.html` with `view.js` and the viewer's assets (`three-viewer.js`,
//!   `marr-viewer.js`, `three-LICENSE.txt`): the report page
//!   ([`crate::pipelines::pages`]): the facts (image, tau used, surfaces by kind, B-rep and
//!   STEP counts), `overlay.png` and `labels_preview.png` linked full size, a 3D view with
//!   the range image's points by segment (legend: label and surface kind), the fitted
//!   B-rep surfaces over their pixels and the B-rep curves as layers to toggle, and links
//!   to every file of the directory; it opens offline;
//! - `report.json`: [`SegmentReport`] (timings per stage, per-surface residuals, counts).
//!
//! The set is whole or absent: the files are written into a staging directory beside `DIR`
//! that replaces it in one step once all are written ([`marr_io::output::OutputDir`]), so a
//! reader, a crash or a failed `--force` rerun sees the whole old set or the whole new one,
//! and a failed run leaves no directory behind. `DIR`'s parent must exist.
//!
//! **Parameters** (`--params FILE`): a JSON object `{"segment": {...}, "brep": {...}}`
//! whose members are any subset of the fields of [`SegmentParams`] and [`BrepParams`]
//! (missing fields keep their defaults; nested structs merge field by field); a flat object
//! without those two keys is taken as the `segment` part. The B-rep's `tau_m` follows the
//! segmentation's unless given.

use crate::render::{encode_label_png, label_color, label_image, label_overlay};
use marr_geom::{PointCloud, RangeImage, SensorModel};
use marr_io::output::OutputDir;
use marr_io::step_write::{step_shell_to_string, StepWriteOptions};
use marr_io::{Document, Geometry, IoError, ReadOptions, WriteOptions};
use marr_segment::brep::{build_brep, Brep, BrepParams};
use marr_segment::{segment_range_image, SegmentError, SegmentParams};
use serde::Serialize;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::time::Instant;

pub use marr_segment::shell::{add_pixel_boundary_faces, brep_to_shell, ShellExport, ShellParams};

/// Errors of the segment pipeline.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SegmentPipelineError {
    /// Reading the range image or writing an output.
    #[error(transparent)]
    Io(#[from] IoError),
    /// Segmentation or B-rep.
    #[error(transparent)]
    Segment(#[from] SegmentError),
    /// The input is not an organised range image.
    #[error("{}: expected a range image (organised PCD, PLY scan or depth image), got {kind}", path.display())]
    NotRange {
        /// The input.
        path: PathBuf,
        /// What was read.
        kind: &'static str,
    },
    /// The parameter file is unreadable or does not match the parameter structs.
    #[error("{}: bad parameters: {reason}", path.display())]
    Params {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// An output file could not be written.
    #[error("{}: {reason}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}

/// What to run.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentJob {
    /// The range image.
    pub input: PathBuf,
    /// Output directory (created if missing; its parent must exist), replaced whole.
    pub out_dir: PathBuf,
    /// Optional JSON parameter file (module docs).
    pub params_file: Option<PathBuf>,
    /// Replace existing outputs.
    pub overwrite: bool,
    /// How to read the input (unit, depth scale, camera intrinsics for depth images).
    pub read_options: ReadOptions,
    /// Distance threshold tau (metres) overriding the default and the parameter file, for
    /// the segmentation and the B-rep alike (`marr estimate-tau` measures it).
    pub tau_m: Option<f64>,
}

/// Wall-clock seconds per stage.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct SegmentTimings {
    /// Reading the input.
    pub read_s: f64,
    /// Segmentation (all its stages).
    pub segment_s: f64,
    /// Segmentation stages.
    pub segment_stages: marr_segment::grow::StageTimings,
    /// B-rep (specialisation, tracking, curves).
    pub brep_s: f64,
    /// B-rep stages.
    pub brep_stages: marr_segment::brep::BrepTimings,
    /// Image to B-rep (segmentation + B-rep).
    pub image_to_brep_s: f64,
    /// Writing the outputs.
    pub write_s: f64,
}

/// One surface in the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SurfaceReport {
    /// Surface id in `brep.json`.
    pub id: usize,
    /// Label in `labels.png`.
    pub label: u32,
    /// Type.
    pub kind: &'static str,
    /// Pixels.
    pub area_px: usize,
    /// RMS residual (metres).
    pub rms_m: f64,
    /// Largest residual (metres).
    pub max_m: f64,
}

/// `report.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SegmentReport {
    /// Input file.
    pub input: String,
    /// Image size.
    pub width: usize,
    /// Image size.
    pub height: usize,
    /// Valid pixels.
    pub valid_pixels: usize,
    /// Labelled pixels.
    pub labelled_pixels: usize,
    /// The distance threshold tau the segmentation used (metres): the given one, or the
    /// noise measured on the flat seeds when that is larger (`tau_from_seeds`).
    pub tau_used_m: f64,
    /// What the segmentation measured and did (noise, thresholds used, seed counts, merges).
    pub diagnostics: marr_segment::SegmentDiagnostics,
    /// Timings.
    pub timings: SegmentTimings,
    /// Surfaces with residuals.
    pub surfaces: Vec<SurfaceReport>,
    /// Curves.
    pub curves: usize,
    /// Vertices.
    pub vertices: usize,
    /// Holes.
    pub holes: usize,
    /// Pinhole intrinsics recovered from an organised cloud that came without them
    /// (`RangeImage::fit_pinhole`), when they were.
    pub fitted_intrinsics: Option<marr_geom::PinholeIntrinsics>,
    /// The orthographic grid recovered from an organised cloud that came without a sensor
    /// model and is no pinhole's (`RangeImage::fit_orthographic`), when it was.
    pub fitted_orthographic: Option<SensorModel>,
    /// Faces written to `model.step`.
    pub step_faces: usize,
    /// Surfaces left out of `model.step` (general quadrics, ellipsoids, broken loops).
    pub step_skipped_surfaces: usize,
    /// Why B-rep surfaces had no face of shared edges:
    /// `{"non_elementary": n, "no_outer_loop": n, "folded_loop": n}` (general quadrics and
    /// ellipsoids; no outer loop of connected edges; a loop that folds over itself). Planes
    /// of the last two kinds may still be written with their pixel boundary
    /// (`step_pixel_boundary_faces`).
    pub step_skipped_reasons: std::collections::BTreeMap<&'static str, usize>,
    /// Faces of `model.step` bounded by their region's pixel boundary instead of shared
    /// B-rep curves ([`add_pixel_boundary_faces`]; counted in `step_faces`).
    pub step_pixel_boundary_faces: usize,
    /// The parameters used.
    pub params: Value,
    /// Files written.
    pub outputs: Vec<String>,
}

/// Merges `patch` into `base` (objects field by field, anything else replaced).
fn merge(base: &mut Value, patch: &Value) {
    match (base, patch) {
        (Value::Object(b), Value::Object(p)) => {
            for (k, v) in p {
                match b.get_mut(k) {
                    Some(slot) => merge(slot, v),
                    None => {
                        b.insert(k.clone(), v.clone());
                    }
                }
            }
        }
        (b, p) => *b = p.clone(),
    }
}

/// Parameters from a JSON text (module docs); `path` names the file in errors.
///
/// # Errors
/// [`SegmentPipelineError::Params`] for invalid JSON, unknown fields or wrong types.
pub fn parse_params(
    text: &str,
    path: &Path,
) -> Result<(SegmentParams, BrepParams), SegmentPipelineError> {
    let bad = |reason: String| SegmentPipelineError::Params {
        path: path.to_path_buf(),
        reason,
    };
    let v: Value = serde_json::from_str(text).map_err(|e| bad(e.to_string()))?;
    let Value::Object(obj) = &v else {
        return Err(bad("expected a JSON object".into()));
    };
    let (seg_patch, brep_patch) = if obj.contains_key("segment") || obj.contains_key("brep") {
        if let Some(k) = obj.keys().find(|k| *k != "segment" && *k != "brep") {
            return Err(bad(format!("unknown top-level key `{k}`")));
        }
        (
            obj.get("segment").cloned().unwrap_or(Value::Null),
            obj.get("brep").cloned().unwrap_or(Value::Null),
        )
    } else {
        (v.clone(), Value::Null)
    };
    let check_keys =
        |base: &Value, patch: &Value, what: &str| -> Result<(), SegmentPipelineError> {
            if let (Value::Object(b), Value::Object(p)) = (base, patch) {
                if let Some(k) = p.keys().find(|k| !b.contains_key(*k)) {
                    return Err(bad(format!("unknown {what} parameter `{k}`")));
                }
            }
            Ok(())
        };
    let mut seg = serde_json::to_value(SegmentParams::default()).map_err(|e| bad(e.to_string()))?;
    if !seg_patch.is_null() {
        check_keys(&seg, &seg_patch, "segment")?;
        merge(&mut seg, &seg_patch);
    }
    let seg: SegmentParams = serde_json::from_value(seg).map_err(|e| bad(e.to_string()))?;
    let mut brep =
        serde_json::to_value(BrepParams::with_tau(seg.tau_m)).map_err(|e| bad(e.to_string()))?;
    if !brep_patch.is_null() {
        check_keys(&brep, &brep_patch, "brep")?;
        merge(&mut brep, &brep_patch);
    }
    let brep: BrepParams = serde_json::from_value(brep).map_err(|e| bad(e.to_string()))?;
    seg.validate()?;
    brep.validate()?;
    Ok((seg, brep))
}

/// Segmentation, specialisation and B-rep of an in-memory range image.
///
/// # Errors
/// As [`segment_range_image`] and [`build_brep`].
pub fn segment_to_brep(
    image: &RangeImage,
    seg_params: &SegmentParams,
    brep_params: &BrepParams,
) -> Result<(marr_segment::Segmentation, Brep), SegmentPipelineError> {
    let seg = segment_range_image(image, seg_params)?;
    let brep = build_brep(image, &seg.partition, brep_params)?;
    Ok((seg, brep))
}

fn write_err(path: &Path, reason: impl Into<String>) -> SegmentPipelineError {
    SegmentPipelineError::Write {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// The legend of `overlay.png`: one entry per label present, in increasing order, its
/// [`label_color`] and `LABEL KIND` (the B-rep surface of that region: `plane`, `cylinder`,
/// ...; `region` for a label without one).
fn overlay_legend(labels: &[u32], brep: &Brep) -> Vec<crate::render::LegendEntry> {
    let present: std::collections::BTreeSet<u32> =
        labels.iter().copied().filter(|&l| l != 0).collect();
    present
        .into_iter()
        .map(|l| {
            let kind = brep
                .surfaces
                .iter()
                .find(|s| s.label == l)
                .map_or("region", |s| s.surface.kind());
            crate::render::LegendEntry::new(label_color(l).0, format!("{l} {kind}"))
        })
        .collect()
}

/// The data files [`run_segment`] writes into the output directory (beside its report
/// page, [`segment_output_names`]).
pub const SEGMENT_OUTPUTS: [&str; 7] = [
    "labels.png",
    "labels_preview.png",
    "overlay.png",
    "segments.ply",
    "brep.json",
    "model.step",
    "report.json",
];

/// Every file either segment path may write into the output directory: the data files
/// ([`SEGMENT_OUTPUTS`]) and the report page's ([`crate::pipelines::pages::page_file_names`]:
/// `index.html`, `view.js` and the viewer's assets).
pub fn segment_output_names() -> Vec<String> {
    SEGMENT_OUTPUTS
        .iter()
        .map(|s| s.to_string())
        .chain(crate::pipelines::pages::page_file_names())
        .collect()
}

/// Opens the staging directory of `job`'s outputs ([`segment_output_names`]) after checking
/// the output directory (its parent must exist; no output may exist unless `overwrite`;
/// none may be a directory); the outputs are put in place whole once all are written
/// ([`marr_io::output::OutputDir`]).
pub(crate) fn check_outputs(job: &SegmentJob) -> Result<OutputDir, SegmentPipelineError> {
    let names = segment_output_names();
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    Ok(OutputDir::begin(&job.out_dir, &names, job.overwrite)?)
}

/// The segmentation and B-rep parameters of a run: the defaults, or those of a parameter
/// file's text (`(text, path)`, module docs), with an explicit `tau_m` (metres) overriding
/// both parts. An explicit tau is the user's measurement of the sensor: it is used as
/// given, not as a floor for the noise estimate from the flat seeds.
///
/// # Errors
/// [`SegmentPipelineError::Params`] for a bad parameter text, [`SegmentPipelineError::Segment`]
/// for parameters (or a tau) that do not validate.
pub fn segment_params(
    params: Option<(&str, &Path)>,
    tau_m: Option<f64>,
) -> Result<(SegmentParams, BrepParams), SegmentPipelineError> {
    let (seg_params, brep_params) = match params {
        Some((text, path)) => parse_params(text, path)?,
        None => (
            SegmentParams::default(),
            BrepParams::with_tau(SegmentParams::default().tau_m),
        ),
    };
    Ok(match tau_m {
        Some(tau) => {
            let seg = SegmentParams {
                tau_m: tau,
                tau_from_seeds: false,
                ..seg_params
            };
            let brep = BrepParams {
                tau_m: tau,
                ..brep_params
            };
            seg.validate()?;
            brep.validate()?;
            (seg, brep)
        }
        None => (seg_params, brep_params),
    })
}

/// What [`segment_image`] made of a range image.
#[derive(Debug, Clone)]
pub struct SegmentedImage {
    /// The image segmented: the input, with the sensor model recovered from the points
    /// when it had none (`fitted_intrinsics`, `fitted_orthographic`).
    pub image: RangeImage,
    /// Labels per pixel (0 = no surface), regions and diagnostics.
    pub segmentation: marr_segment::Segmentation,
    /// The B-rep of the labelled regions, in the image's sensor frame (metres).
    pub brep: Brep,
    /// The B-rep parameters used (tau raised to the segmentation's measured one).
    pub brep_params: BrepParams,
    /// Pinhole intrinsics recovered from an organised cloud without a sensor model.
    pub fitted_intrinsics: Option<marr_geom::PinholeIntrinsics>,
    /// Orthographic grid recovered from an organised cloud without a sensor model.
    pub fitted_orthographic: Option<SensorModel>,
    /// Seconds of the segmentation.
    pub segment_s: f64,
    /// Seconds of the B-rep.
    pub brep_s: f64,
}

/// Segmentation and B-rep of an in-memory range image exactly as [`run_segment`] does
/// them (what `marr segment` and the Python package's `marr.segment` call). An organised
/// cloud without intrinsics (a [`SensorModel::Scanner`]) whose points fit a pinhole (or
/// else an orthographic grid) within [`PINHOLE_FIT_MAX_PX`] is segmented as that sensor's
/// image. The B-rep's tau is raised to the one the segmentation ended with.
///
/// # Errors
/// [`SegmentPipelineError::Segment`]: invalid parameters, segmentation or B-rep errors.
pub fn segment_image(
    image: RangeImage,
    seg_params: &SegmentParams,
    brep_params: &BrepParams,
) -> Result<SegmentedImage, SegmentPipelineError> {
    // An organised cloud without intrinsics (PCD) is usually a pinhole's: recover them, so
    // B-rep boundaries are placed along the pixels' rays (projecting the noisy boundary
    // points instead folded 20 of office1's 29 STEP loops).
    let mut image = image;
    let mut fitted_orthographic = None;
    let fitted_intrinsics = match image.sensor {
        SensorModel::Scanner { .. } => {
            let k = image.fit_pinhole(PINHOLE_FIT_MAX_PX);
            if let Some(k) = k {
                image.sensor = SensorModel::Pinhole(k);
            } else if let Some(o) = image.fit_orthographic(PINHOLE_FIT_MAX_PX) {
                image.sensor = o.clone();
                fitted_orthographic = Some(o);
            }
            k
        }
        _ => None,
    };
    let t = Instant::now();
    let seg = segment_range_image(&image, seg_params)?;
    let segment_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    // The B-rep's adjacency and curve tests use the tau the segmentation ended with (it
    // raises the default to the noise of the flat seeds, `SegmentParams::tau_from_seeds`).
    let brep_params = BrepParams {
        tau_m: brep_params.tau_m.max(seg.diagnostics.tau_used_m),
        ..*brep_params
    };
    let brep = build_brep(&image, &seg.partition, &brep_params)?;
    let brep_s = t.elapsed().as_secs_f64();
    Ok(SegmentedImage {
        image,
        segmentation: seg,
        brep,
        brep_params,
        fitted_intrinsics,
        fitted_orthographic,
        segment_s,
        brep_s,
    })
}

/// The STEP face set of a segmented image as `model.step` holds it: [`brep_to_shell`] with
/// [`ShellParams::default`], plus [`add_pixel_boundary_faces`] for planes whose loop
/// folds. `name` names the shell.
pub fn step_export(brep: &Brep, image: &RangeImage, labels: &[u32], name: &str) -> ShellExport {
    let step_params = ShellParams::default();
    let mut export = brep_to_shell(brep, name, &step_params);
    add_pixel_boundary_faces(&mut export, brep, image, labels, &step_params);
    export
}

/// Largest pixel residual at which an organised cloud counts as a pinhole's or an
/// orthographic grid's ([`marr_geom::RangeImage::fit_pinhole`],
/// [`marr_geom::RangeImage::fit_orthographic`]; PCL's stereo scene fits to 0.02 px).
pub const PINHOLE_FIT_MAX_PX: f64 = 0.05;

/// Runs the whole pipeline (module docs) and returns the report it also writes. An
/// organised cloud without intrinsics whose points fit a pinhole (or else an orthographic
/// grid) within [`PINHOLE_FIT_MAX_PX`] is segmented as that sensor's image
/// (`fitted_intrinsics`, `fitted_orthographic`).
///
/// # Errors
/// [`SegmentPipelineError`]: unreadable input or a non-range geometry, bad parameters,
/// segmentation errors, outputs that exist (without `overwrite`) or cannot be written.
pub fn run_segment(job: &SegmentJob) -> Result<SegmentReport, SegmentPipelineError> {
    let params_text = match &job.params_file {
        Some(p) => Some(
            std::fs::read_to_string(p).map_err(|e| SegmentPipelineError::Params {
                path: p.clone(),
                reason: e.to_string(),
            })?,
        ),
        None => None,
    };
    let (seg_params, brep_params) = segment_params(
        params_text.as_deref().zip(job.params_file.as_deref()),
        job.tau_m,
    )?;
    // Refuse before the work, not after it: every output must be writable. The outputs go
    // into a staging directory and replace the old set whole at the end (or not at all).
    let set = check_outputs(job)?;
    let t = Instant::now();
    let doc = marr_io::read_path(&job.input, &job.read_options)?;
    let image = match doc.geometry {
        Geometry::Range(r) => r,
        Geometry::Cloud(_) => {
            return Err(SegmentPipelineError::NotRange {
                path: job.input.clone(),
                kind: "an unorganised point cloud",
            })
        }
        Geometry::Mesh(_) => {
            return Err(SegmentPipelineError::NotRange {
                path: job.input.clone(),
                kind: "a triangle mesh",
            })
        }
    };
    let read_s = t.elapsed().as_secs_f64();
    let SegmentedImage {
        image,
        segmentation: seg,
        brep,
        brep_params,
        fitted_intrinsics,
        fitted_orthographic,
        segment_s,
        brep_s,
    } = segment_image(image, &seg_params, &brep_params)?;
    let mut timings = SegmentTimings {
        read_s,
        segment_s,
        segment_stages: seg.timings,
        brep_s,
        brep_stages: brep.timings,
        image_to_brep_s: segment_s + brep_s,
        ..Default::default()
    };

    let t = Instant::now();
    let (w, h) = (image.width, image.height);
    let labels = &seg.partition.labels;
    let mut outputs = Vec::new();
    // Files are written into the staging directory; paths in the report and in errors are
    // where they end up.
    let out = |name: &str| job.out_dir.join(name);
    let write = |name: &str, bytes: &[u8]| -> Result<(), SegmentPipelineError> {
        std::fs::write(set.path(name), bytes).map_err(|e| write_err(&out(name), e.to_string()))
    };
    // labels.png
    let p = out("labels.png");
    if w > 0 && h > 0 {
        write(
            "labels.png",
            &encode_label_png(labels, w, h).map_err(|e| write_err(&p, e.to_string()))?,
        )?;
        outputs.push(p.display().to_string());
        // labels_preview.png: the same labels in colour, for viewers that show 16-bit grey
        // labels black.
        let p = out("labels_preview.png");
        crate::render::save_png(
            &label_image(labels, w, h),
            &set.path("labels_preview.png"),
            false,
        )
        .map_err(|e| write_err(&p, e))?;
        outputs.push(p.display().to_string());
        // overlay.png
        let p = out("overlay.png");
        let legend = overlay_legend(labels, &brep);
        let picture = crate::render::add_legend(&label_overlay(&image, labels), &legend);
        crate::render::save_png(&picture, &set.path("overlay.png"), false)
            .map_err(|e| write_err(&p, e))?;
        outputs.push(p.display().to_string());
    }
    // segments.ply
    let mut pts = Vec::new();
    let mut cols = Vec::new();
    let mut labs = Vec::new();
    for (i, &l) in labels.iter().enumerate() {
        if l != 0 && image.valid.get(i) == Some(&true) {
            pts.push(image.points[i]);
            let c = label_color(l).0;
            cols.push([c[0], c[1], c[2], 255]);
            labs.push(l);
        }
    }
    let mut cloud = PointCloud::from_points(pts);
    cloud.colors = Some(cols);
    cloud.labels = Some(labs);
    let p = out("segments.ply");
    marr_io::write_path(
        &Document::new(Geometry::Cloud(cloud)),
        &set.path("segments.ply"),
        &WriteOptions::default(),
    )?;
    outputs.push(p.display().to_string());
    // brep.json
    let p = out("brep.json");
    let json = serde_json::to_vec_pretty(&brep).map_err(|e| write_err(&p, e.to_string()))?;
    write("brep.json", &json)?;
    outputs.push(p.display().to_string());
    // model.step
    let name = job
        .input
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "marr".into());
    let export = step_export(&brep, &image, labels, &name);
    let skipped = export.skipped;
    let p = out("model.step");
    let step_faces = export.shell.faces.len();
    if step_faces > 0 {
        let text = step_shell_to_string(&export.shell, &StepWriteOptions::default(), &p)?;
        write("model.step", text.as_bytes())?;
        outputs.push(p.display().to_string());
    }
    // index.html, view.js and the viewer's assets (nothing run-dependent on the page, so
    // two runs on one input write the same page).
    let page_facts = segment_facts(
        &job.input,
        &image,
        seg.partition.labelled_count(),
        seg.diagnostics.tau_used_m,
        &brep,
        &export,
        fitted_intrinsics.is_some() || fitted_orthographic.is_some(),
    );
    let scene = crate::pipelines::pages::segment_scene(
        &format!("segments of {name}"),
        &image,
        labels,
        &brep,
    );
    let mut scene = scene;
    scene.link("segments.ply", "segments.ply (the labelled points, full)");
    let files: Vec<String> = outputs
        .iter()
        .filter_map(|o| Path::new(o).file_name())
        .map(|n| n.to_string_lossy().into_owned())
        .filter(|n| n != "overlay.png" && n != "labels_preview.png")
        .chain(std::iter::once("report.json".to_string()))
        .collect();
    let pictures = ["overlay.png", "labels_preview.png"]
        .iter()
        .filter(|f| outputs.iter().any(|o| o.ends_with(*f)))
        .map(|f| crate::render::report_page::ReportPicture {
            file: f.to_string(),
            caption: if *f == "overlay.png" {
                "Segments over the range image shaded by its normals, with the legend".into()
            } else {
                "The labels in colour, pixel for pixel (labels.png holds them as 16-bit grey)"
                    .into()
            },
        })
        .collect();
    let page = crate::pipelines::pages::ReportPage {
        title: format!("marr segment {name}"),
        facts: page_facts,
        pictures,
        heading: "Range image points by segment, B-rep surfaces and curves (sensor frame)".into(),
        scene: &scene,
        files,
    };
    let page_files = crate::pipelines::pages::report_page_files(&page)
        .map_err(|e| write_err(&out("index.html"), e.to_string()))?;
    for (f, bytes) in &page_files {
        write(f, bytes)?;
        outputs.push(out(f).display().to_string());
    }
    let p = out("report.json");
    outputs.push(p.display().to_string());
    timings.write_s = t.elapsed().as_secs_f64();
    let report = SegmentReport {
        input: job.input.display().to_string(),
        width: w,
        height: h,
        valid_pixels: image.valid.iter().filter(|v| **v).count(),
        labelled_pixels: seg.partition.labelled_count(),
        tau_used_m: seg.diagnostics.tau_used_m,
        diagnostics: seg.diagnostics,
        timings,
        surfaces: brep
            .surfaces
            .iter()
            .map(|s| SurfaceReport {
                id: s.id,
                label: s.label,
                kind: s.surface.kind(),
                area_px: s.area_px,
                rms_m: s.rms_m,
                max_m: s.max_m,
            })
            .collect(),
        curves: brep.curves.len(),
        vertices: brep.vertices.len(),
        holes: brep.holes.len(),
        fitted_intrinsics,
        fitted_orthographic,
        step_faces,
        step_skipped_surfaces: skipped,
        step_skipped_reasons: [
            ("non_elementary", export.non_elementary),
            ("no_outer_loop", export.no_outer_loop),
            ("folded_loop", export.crossing_loops),
        ]
        .into_iter()
        .collect(),
        step_pixel_boundary_faces: export.pixel_boundary_faces,
        params: serde_json::json!({
            "segment": serde_json::to_value(seg_params).unwrap_or(Value::Null),
            "brep": serde_json::to_value(brep_params).unwrap_or(Value::Null),
        }),
        outputs,
    };
    let json = serde_json::to_vec_pretty(&report).map_err(|e| write_err(&p, e.to_string()))?;
    write("report.json", &json)?;
    set.commit()?;
    Ok(report)
}

/// The facts of `marr segment`'s page: input, image, tau, surfaces by kind, the B-rep's
/// counts and what `model.step` holds.
fn segment_facts(
    input: &Path,
    image: &RangeImage,
    labelled: usize,
    tau_used_m: f64,
    brep: &Brep,
    export: &ShellExport,
    sensor_fitted: bool,
) -> Vec<(String, String)> {
    let valid = image.valid.iter().filter(|v| **v).count();
    let mut facts = vec![
        ("input".to_string(), input.display().to_string()),
        (
            "range image".into(),
            format!(
                "{} x {} pixels, {valid} valid, {labelled} labelled ({:.1} %)",
                image.width,
                image.height,
                100.0 * labelled as f64 / valid.max(1) as f64
            ),
        ),
        ("tau used".into(), format!("{:.3} mm", tau_used_m * 1e3)),
        (
            "surfaces".into(),
            format!(
                "{} ({})",
                brep.surfaces.len(),
                crate::pipelines::pages::kind_counts(
                    brep.surfaces.iter().map(|s| s.surface.kind())
                )
            ),
        ),
        (
            "B-rep".into(),
            format!(
                "{} curves, {} vertices, {} holes",
                brep.curves.len(),
                brep.vertices.len(),
                brep.holes.len()
            ),
        ),
        (
            "model.step".into(),
            if export.shell.faces.is_empty() {
                "not written: no surface could be exported as a bounded STEP face".into()
            } else {
                format!(
                    "{} faces ({} bounded by their pixel boundary); {} surfaces left out",
                    export.shell.faces.len(),
                    export.pixel_boundary_faces,
                    export.skipped
                )
            },
        ),
    ];
    if sensor_fitted {
        facts.push((
            "sensor".into(),
            "recovered from the organised points (the file had no sensor model)".into(),
        ));
    }
    facts
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use marr_sim::scene::SimScan;
    use nalgebra::Vector3;

    use marr_testkit::occ_face_types;

    /// `marr_sim::fixtures::ortho_part_scan`.
    fn ortho_scan(name: &str, tz: f64, offset: Vector3<f64>, seed: u64) -> SimScan {
        marr_sim::fixtures::ortho_part_scan(name, tz, offset, seed).unwrap()
    }

    #[test]
    fn block_with_holes_scan_to_all_outputs_and_cad_kernel() {
        // From above and to the side: top face with two holes and two side faces.
        let scan = ortho_scan("block-holes", 0.015, Vector3::new(0.3, 0.3, 0.35), 4);
        let dir = std::env::temp_dir().join(format!("marr_segment_pipe_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let input = dir.join("scan.pcd");
        marr_io::write_path(
            &Document::new(Geometry::Range(scan.image.clone())),
            &input,
            &WriteOptions::default(),
        )
        .unwrap();
        let params = dir.join("params.json");
        std::fs::write(&params, r#"{"segment": {"tau_m": 0.001}}"#).unwrap();
        let job = SegmentJob {
            input: input.clone(),
            out_dir: dir.join("out"),
            params_file: Some(params),
            overwrite: false,
            read_options: ReadOptions::default(),
            tau_m: None,
        };
        let report = run_segment(&job).unwrap();
        eprintln!("timings {:?}", report.timings);
        // The PCD has no sensor model: the orthographic grid is recovered from the points.
        assert!(
            matches!(
                report.fitted_orthographic,
                Some(SensorModel::Orthographic { .. })
            ) && report.fitted_intrinsics.is_none(),
            "orthographic grid recovered: {:?}",
            report.fitted_orthographic
        );
        for f in [
            "labels.png",
            "labels_preview.png",
            "overlay.png",
            "segments.ply",
            "brep.json",
            "model.step",
            "report.json",
            "index.html",
            "view.js",
            "three-viewer.js",
            "marr-viewer.js",
            "three-LICENSE.txt",
        ] {
            assert!(job.out_dir.join(f).is_file(), "{f} written");
        }
        assert_eq!(
            report.outputs.len(),
            segment_output_names().len(),
            "every output, the page's among them, is in report.json: {:?}",
            report.outputs
        );
        // The page's scene: the points by segment, the fitted surfaces and the curves.
        let page = std::fs::read_to_string(job.out_dir.join("view.js")).unwrap();
        for layer in [
            "\"name\":\"range image points\"",
            "\"name\":\"B-rep surfaces (fitted, over their pixels)\"",
            "\"name\":\"B-rep curves\"",
        ] {
            assert!(page.contains(layer), "{layer} in view.js");
        }
        let html = std::fs::read_to_string(job.out_dir.join("index.html")).unwrap();
        assert!(html.contains("tau used</th><td>"), "the facts state tau");
        // Second run refuses to overwrite.
        assert!(
            run_segment(&job).is_err(),
            "outputs exist: refuse to overwrite"
        );
        // brep.json parses back.
        let brep: Brep =
            serde_json::from_slice(&std::fs::read(job.out_dir.join("brep.json")).unwrap()).unwrap();
        let planes = brep
            .surfaces
            .iter()
            .filter(|s| s.surface.kind() == "plane" && s.area_px > 300)
            .count();
        assert_eq!(planes, 3, "top and two sides");
        assert_eq!(brep.holes.len(), 2, "two holes in the top face");
        // Oblique view (about 50 degrees from the top normal): the rim pixels next to the
        // visible hole wall go to the wall, so the radius is biased up; measured 0.39 and
        // 0.36 mm here (straight-down views reach 0.05 mm: marr-segment tests/brep_scenes).
        for h in &brep.holes {
            eprintln!("hole radius {:.3} mm", h.radius * 1e3);
            assert!(
                (h.radius - 0.008).abs() < 0.6e-3,
                "hole radius {:.3} mm vs 8 mm (tol 0.6 mm, oblique view)",
                h.radius * 1e3
            );
        }
        // labels.png: 16-bit, same labels.
        let dec = png::Decoder::new(std::io::BufReader::new(
            std::fs::File::open(job.out_dir.join("labels.png")).unwrap(),
        ));
        let mut reader = dec.read_info().unwrap();
        let mut buf = vec![0u8; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!(
            (info.width, info.height, info.bit_depth),
            (160, 160, png::BitDepth::Sixteen)
        );
        // labels_preview.png: the same labels in the label palette, pixel for pixel.
        let labels: Vec<u32> = buf[..info.buffer_size()]
            .chunks_exact(2)
            .map(|b| u32::from(u16::from_be_bytes([b[0], b[1]])))
            .collect();
        let preview = image::open(job.out_dir.join("labels_preview.png"))
            .unwrap()
            .into_rgb8();
        assert_eq!(preview.dimensions(), (160, 160));
        for (i, &l) in labels.iter().enumerate() {
            let px = preview.get_pixel((i % 160) as u32, (i / 160) as u32);
            assert_eq!(*px, label_color(l), "preview pixel {i} of label {l}");
        }
        assert!(labels.iter().any(|&l| l > 0), "some pixels labelled");
        // model.step: our reader and OpenCASCADE agree on faces and types.
        let step = job.out_dir.join("model.step");
        let model = marr_io::step::read_step_path(&step).unwrap();
        assert_eq!(model.faces.len(), report.step_faces);
        let plane_faces = model
            .faces
            .iter()
            .filter(|f| f.surface.kind_name() == "plane")
            .count();
        assert!(
            plane_faces >= 3,
            "at least the 3 visible planes as STEP faces, got {plane_faces}"
        );
        let top = model
            .faces
            .iter()
            .find(|f| f.bounds.len() == 3)
            .expect("top face with an outer loop and two hole loops");
        assert!(top.bounds[0].outer);
        if let Some(types) = occ_face_types(&step) {
            assert_eq!(types.len(), model.faces.len(), "OpenCASCADE face count");
            let occ_planes = types.iter().filter(|t| *t == "GeomAbs_Plane").count();
            assert_eq!(occ_planes, plane_faces, "OpenCASCADE plane faces");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// PCL's `office1.pcd` (an organised Kinect cloud, no intrinsics, tau 128 mm) and stereo
    /// table scene: the pinhole is recovered (525 / 320 / 240; 964.4 / 319.8 / 223.4), and
    /// the surfaces whose B-rep loops fold (the shared curves of planes this rough do not
    /// fit together) are written with their pixel boundary. Measured: office1 7 STEP faces
    /// before either, 13 with the rays, 29 of 29 with the pixel boundaries (16 of them);
    /// stereo table 68 -> 102 of 109 (51), one face of a half-metre cylinder left out as
    /// not front-facing; every face valid in OpenCASCADE.
    #[test]
    fn organised_kinect_clouds_export_their_surfaces_as_valid_faces() {
        for (file, fx, cx, cy, min_faces) in [
            ("pcl-test/office1.pcd", 525.0, 320.0, 240.0, 27),
            (
                "pcl-test/table_scene_mug_stereo_textured.pcd",
                964.36,
                319.81,
                223.36,
                95,
            ),
        ] {
            let Some(input) = marr_testkit::data_path(file) else {
                return;
            };
            let dir = marr_testkit::temp_dir("segment-kinect-step");
            let job = SegmentJob {
                input,
                out_dir: dir.join("out"),
                params_file: None,
                overwrite: false,
                read_options: ReadOptions::default(),
                tau_m: None,
            };
            let report = run_segment(&job).unwrap();
            let k = report.fitted_intrinsics.expect("a pinhole is recovered");
            for (got, want) in [(k.fx, fx), (k.fy, fx), (k.cx, cx), (k.cy, cy)] {
                assert!((got - want).abs() < 0.01, "{file}: intrinsics {k:?}");
            }
            eprintln!(
                "{file}: {} surfaces, {} STEP faces ({} pixel-bounded), {:?}",
                report.surfaces.len(),
                report.step_faces,
                report.step_pixel_boundary_faces,
                report.step_skipped_reasons
            );
            assert!(
                report.step_faces >= min_faces && report.step_pixel_boundary_faces > 0,
                "{file}: {} STEP faces, at least {min_faces}",
                report.step_faces
            );
            let step = job.out_dir.join("model.step");
            if let Some((n, bad, _)) = marr_testkit::occ_face_validity(&step, false) {
                assert!(n >= report.step_faces, "{file}: OCC faces {n}");
                assert_eq!(
                    bad, 0,
                    "{file}: every face valid in OpenCASCADE ({n} faces)"
                );
            }
            let _ = std::fs::remove_dir_all(&dir);
        }
    }

    #[test]
    fn params_files_merge_and_reject_unknown_keys() {
        let p = Path::new("p.json");
        let (s, b) = parse_params(r#"{"tau_m": 0.004, "seeds": {"min_seed_px": 30}}"#, p).unwrap();
        assert_eq!(s.tau_m, 0.004);
        assert_eq!(s.seeds.min_seed_px, 30);
        assert_eq!(b.tau_m, 0.004, "B-rep tau follows the segmentation's");
        let (_, b) = parse_params(r#"{"brep": {"tau_m": 0.002, "fill_passes": 0}}"#, p).unwrap();
        assert_eq!((b.tau_m, b.fill_passes), (0.002, 0));
        assert!(parse_params(r#"{"tau": 1}"#, p).is_err());
        assert!(parse_params(r#"{"segment": {"tau_m": -1}}"#, p).is_err());
        assert!(parse_params("[1]", p).is_err());
    }
}
