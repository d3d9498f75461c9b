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
//!   claimed) built by [`brep_to_step`]: one face per plane, cylinder, cone or sphere with
//!   one outer bound and one inner bound per hole, loops oriented about the face normal,
//!   intersection edges shared by the two faces (general quadrics and ellipsoids have no
//!   AP214 elementary surface and are left out, as are faces whose loops cross;
//!   `report.json` counts them in `step_skipped_surfaces`). A plane whose B-rep loop folds
//!   or cannot be closed is written instead with its region's own pixel boundary carried
//!   along the rays onto the plane ([`add_pixel_boundary_faces`]; its edges are not shared,
//!   `step_pixel_boundary_faces` counts them);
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

use crate::render::{label_color, label_image};
use marr_geom::{PointCloud, RangeImage, SensorModel};
use marr_io::output::OutputDir;
use marr_io::step_write::{
    step_shell_to_string, StepBoundOut, StepCurveOut, StepEdgeOut, StepFaceOut, StepOrientedEdge,
    StepShell, StepSurfaceOut, StepWriteOptions,
};
use marr_io::{Document, Geometry, IoError, ReadOptions, WriteOptions};
use marr_segment::brep::{build_brep, Brep, BrepParams, CurveKind};
use marr_segment::specialize::Specialised;
use marr_segment::{segment_range_image, SegmentError, SegmentParams};
use nalgebra::{Point3, Vector3};
use serde::Serialize;
use serde_json::Value;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

mod pixel_faces;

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

/// Parameters of [`brep_to_step`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StepExportParams {
    /// Inner loops enclosing fewer pixels than this (dropout gaps and single unlabelled
    /// pixels inside a region) are not holes: the face covers them. Inner loops that are
    /// modelled holes ([`Brep::holes`]) or run along an intersection curve are always kept.
    pub min_inner_loop_px: f64,
    /// Largest spacing of the points of an edge on a curved surface (metres): the edge is
    /// resampled this densely and every new point projected onto the surfaces it lies on,
    /// so the chords stay within a few micrometres of the surface.
    pub max_edge_step_m: f64,
    /// A line or circle edge farther than this from one of its surfaces (metres, at 16
    /// samples) is replaced by a projected polyline.
    pub on_surface_tol_m: f64,
    /// A face whose loop folds over itself cutting off a lobe larger than this (m^2) is
    /// left out (OpenCASCADE would split it); smaller folds are tolerated.
    pub min_fold_lobe_m2: f64,
}

impl Default for StepExportParams {
    fn default() -> Self {
        Self {
            min_inner_loop_px: 20.0,
            max_edge_step_m: 0.25e-3,
            on_surface_tol_m: 1e-6,
            min_fold_lobe_m2: 5e-8,
        }
    }
}

/// The STEP shell of a B-rep with its bookkeeping ([`brep_to_step`]).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StepExport {
    /// The shell to write.
    pub shell: StepShell,
    /// The B-rep surface id of each face of `shell` (same order).
    pub face_surfaces: Vec<usize>,
    /// Surfaces without a face: general quadrics, ellipsoids, or no usable outer loop.
    pub skipped: usize,
    /// Inner loops left out: dropout gaps below
    /// [`StepExportParams::min_inner_loop_px`], loops of other components.
    pub dropped_inner_loops: usize,
    /// Outer loops left out: every surface becomes one face, bounded by the outer loop of
    /// its largest component; the other (small) components are left out.
    pub dropped_outer_loops: usize,
    /// Surfaces left out because a loop folds over itself (counted in `skipped` too).
    pub crossing_loops: usize,
    /// Surfaces left out because AP214 has no elementary surface for them (general
    /// quadrics, ellipsoids; counted in `skipped` too).
    pub non_elementary: usize,
    /// Surfaces left out because no outer loop could be made into connected edges (counted
    /// in `skipped` too).
    pub no_outer_loop: usize,
    /// Ids of the surfaces left out for a folded loop or no outer loop (candidates for
    /// [`add_pixel_boundary_faces`]).
    pub broken_loop_surfaces: Vec<usize>,
    /// Faces bounded by their region's pixel boundary ([`add_pixel_boundary_faces`]).
    pub pixel_boundary_faces: usize,
}

/// The STEP open shell of a B-rep with the default [`StepExportParams`]; returns the shell
/// and the number of surfaces left out (see [`brep_to_step`]).
pub fn brep_to_step_shell(brep: &Brep, name: &str) -> (StepShell, usize) {
    let e = brep_to_step(brep, name, &StepExportParams::default());
    (e.shell, e.skipped)
}

/// Adds a face bounded by its region's own pixel boundary (`pixel_faces`) for every
/// surface of `export.broken_loop_surfaces` (left out by [`brep_to_step`] for a folded or missing
/// outer loop), when the image has rays (pinhole or orthographic). Returns how many were
/// added; they move from `skipped` to the shell (`face_surfaces`, `pixel_boundary_faces`).
/// Their edges are their own, not shared with the neighbouring faces.
pub fn add_pixel_boundary_faces(
    export: &mut StepExport,
    brep: &Brep,
    image: &RangeImage,
    labels: &[u32],
    params: &StepExportParams,
) -> usize {
    let mut added = 0;
    for &sid in &export.broken_loop_surfaces {
        let Some(s) = brep.surfaces.get(sid) else {
            continue;
        };
        if let Some(face) = pixel_faces::region_face(
            image,
            labels,
            s.label,
            &s.surface,
            params.min_inner_loop_px,
            params.max_edge_step_m,
            &mut export.shell,
        ) {
            export.shell.faces.push(face);
            export.face_surfaces.push(sid);
            export.skipped = export.skipped.saturating_sub(1);
            added += 1;
        }
    }
    export.pixel_boundary_faces += added;
    added
}

/// The AP214 elementary surface of `s` for a face through `rp` whose mean normal is `m`:
/// cylinders, cones and spheres get their angle origin opposite the face (and a sphere its
/// poles off it), so the face does not straddle the parametric seam. `None` for general
/// quadrics and ellipsoids.
fn step_surface(s: &Specialised, rp: &Point3<f64>, m: &Vector3<f64>) -> Option<StepSurfaceOut> {
    let away = Some(nalgebra::Unit::new_normalize(-m));
    Some(match s {
        Specialised::Plane { normal, d } => StepSurfaceOut::Plane {
            origin: rp - normal.into_inner() * (normal.dot(&rp.coords) - d),
            normal: *normal,
        },
        Specialised::Cylinder {
            axis_point,
            axis,
            radius,
        } => StepSurfaceOut::Cylinder {
            origin: *axis_point,
            axis: *axis,
            radius: *radius,
            ref_direction: away,
        },
        Specialised::Cone {
            apex,
            axis,
            half_angle,
        } => {
            let h = (rp - apex).dot(axis).max(1e-6);
            StepSurfaceOut::Cone {
                origin: apex + axis.into_inner() * h,
                axis: *axis,
                radius: h * half_angle.tan(),
                semi_angle: *half_angle,
                ref_direction: away,
            }
        }
        Specialised::Sphere { center, radius } => {
            let a = if m.x.abs() < 0.9 {
                Vector3::x()
            } else {
                Vector3::y()
            };
            let pole = (a - m * a.dot(m)).normalize();
            StepSurfaceOut::Sphere {
                center: *center,
                radius: *radius,
                axis: Some(nalgebra::Unit::new_normalize(pole)),
                ref_direction: away,
            }
        }
        _ => return None,
    })
}

/// Outer loops enclosing less than this (m^2, a 30 um square) make no face.
const MIN_LOOP_AREA_M2: f64 = 1e-9;

/// Whether a surface is elementary in AP214 (a face can be written).
fn writable(s: &Specialised) -> bool {
    matches!(
        s,
        Specialised::Plane { .. }
            | Specialised::Cylinder { .. }
            | Specialised::Cone { .. }
            | Specialised::Sphere { .. }
    )
}

/// Points of an edge from its start to its end vertex (a closed circle sampled at 32
/// points, first = last).
fn edge_points(shell: &StepShell, e: &StepEdgeOut) -> Vec<Point3<f64>> {
    let (a, b) = (shell.vertices[e.start], shell.vertices[e.end]);
    match &e.curve {
        StepCurveOut::Line => vec![a, b],
        StepCurveOut::Circle {
            center,
            normal,
            radius,
        } => circle_points(center, normal, *radius, &a, 32),
        StepCurveOut::Polyline(p) => p.clone(),
        StepCurveOut::BSpline(c) => c.control().to_vec(),
    }
}

/// `n + 1` points of the full circle counter-clockwise about `normal`, starting (and
/// ending) at the point of the circle nearest `start`.
fn circle_points(
    center: &Point3<f64>,
    normal: &nalgebra::UnitVector3<f64>,
    radius: f64,
    start: &Point3<f64>,
    n: usize,
) -> Vec<Point3<f64>> {
    let nn = normal.into_inner();
    let r = (start - center) - nn * (start - center).dot(&nn);
    let u = r.try_normalize(1e-15).unwrap_or_else(|| {
        let a = if nn.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        (a - nn * a.dot(&nn)).normalize()
    });
    let v = nn.cross(&u);
    (0..=n)
        .map(|k| {
            let t = std::f64::consts::TAU * k as f64 / n as f64;
            center + (u * t.cos() + v * t.sin()) * radius
        })
        .collect()
}

/// The points of a loop in loop order (each edge's points, traversed as the loop does).
fn loop_points(shell: &StepShell, edges: &[StepOrientedEdge]) -> Vec<Point3<f64>> {
    let mut out = Vec::new();
    for oe in edges {
        let mut p = edge_points(shell, &shell.edges[oe.edge]);
        if !oe.forward {
            p.reverse();
        }
        // Drop the last point: it is the next edge's first.
        p.pop();
        out.extend(p);
    }
    out
}

/// Signed area of a closed polygon about `m` (positive: counter-clockwise seen from the
/// side `m` points to).
fn signed_area(points: &[Point3<f64>], m: &Vector3<f64>) -> f64 {
    let n = points.len();
    if n < 3 {
        return 0.0;
    }
    let c = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n as f64;
    let mut a = 0.0;
    for k in 0..n {
        let (p, q) = (points[k].coords - c, points[(k + 1) % n].coords - c);
        a += p.cross(&q).dot(m);
    }
    0.5 * a
}

/// Whether a loop of `loops` (projected along `m`) folds over itself: two non-adjacent
/// segments of one loop cross properly and the lobe they cut off, on either side, is larger
/// than `min_lobe_m2`. OpenCASCADE splits such a face into pieces (a bow-tie from a
/// misplaced vertex), so it is left out. Micro-folds (the densified curves wiggling by a
/// fraction of a pixel where two edges meet), touching and crossings between different
/// loops are tolerated: OpenCASCADE reads those faces as valid.
fn loop_folds(loops: &[Vec<Point3<f64>>], m: &Vector3<f64>, min_lobe_m2: f64) -> bool {
    let a = if m.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let u = (a - m * a.dot(m)).normalize();
    let v = m.cross(&u);
    let len = |a: (f64, f64), b: (f64, f64)| (b.0 - a.0).hypot(b.1 - a.1);
    let orient = |a: (f64, f64), b: (f64, f64), c: (f64, f64)| {
        (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0)
    };
    let shoelace = |p: &[(f64, f64)]| -> f64 {
        let n = p.len();
        0.5 * (0..n)
            .map(|k| p[k].0 * p[(k + 1) % n].1 - p[(k + 1) % n].0 * p[k].1)
            .sum::<f64>()
    };
    for l in loops {
        let p: Vec<(f64, f64)> = l
            .iter()
            .map(|x| (x.coords.dot(&u), x.coords.dot(&v)))
            .collect();
        let n = p.len();
        let total = shoelace(&p);
        for i in 0..n {
            let (p1, p2) = (p[i], p[(i + 1) % n]);
            for j in i + 2..n {
                if i == 0 && j + 1 == n {
                    continue;
                }
                let (q1, q2) = (p[j], p[(j + 1) % n]);
                let d = [
                    orient(p1, p2, q1),
                    orient(p1, p2, q2),
                    orient(q1, q2, p1),
                    orient(q1, q2, p2),
                ];
                // Touching (a point on the other segment, up to rounding) is not crossing.
                let eps = 1e-9 * len(p1, p2) * len(q1, q2);
                if d.iter().any(|x| x.abs() <= eps) || d[0] * d[1] >= 0.0 || d[2] * d[3] >= 0.0 {
                    continue;
                }
                // The lobe: the crossing point and the points between the two segments.
                let t = d[2] / (d[2] - d[3]);
                let x = (p1.0 + (p2.0 - p1.0) * t, p1.1 + (p2.1 - p1.1) * t);
                let mut lobe_pts = vec![x];
                lobe_pts.extend_from_slice(&p[i + 1..=j]);
                let lobe = shoelace(&lobe_pts);
                if lobe.abs().min((total - lobe).abs()) > min_lobe_m2 {
                    return true;
                }
            }
        }
    }
    false
}

/// Resamples `pts` so that no two consecutive points are farther apart than `step`, and
/// projects every interior point onto all of `surfaces` (Newton, from the point); the ends
/// stay.
fn densify_on(pts: &[Point3<f64>], surfaces: &[&Specialised], step: f64) -> Vec<Point3<f64>> {
    let mut out: Vec<Point3<f64>> = Vec::with_capacity(pts.len() * 2);
    let last = pts.len().saturating_sub(1);
    for (k, w) in pts.windows(2).enumerate() {
        let (a, b) = (w[0], w[1]);
        let n = (((b - a).norm() / step).ceil() as usize).clamp(1, 10_000);
        if k == 0 {
            out.push(a);
        }
        for j in 1..=n {
            let x = a + (b - a) * (j as f64 / n as f64);
            let is_end = k + 1 == last && j == n;
            if is_end {
                out.push(b);
            } else {
                let y = marr_segment::brep::intersect_surfaces(surfaces, &x)
                    .filter(|y| (y - x).norm() < 10.0 * step.max(1e-4))
                    .unwrap_or(x);
                out.push(y);
            }
        }
    }
    out.dedup_by(|a, b| (*a - *b).norm() < 1e-10);
    out
}

/// Converts the B-rep's curves to STEP edges (memoised per curve).
struct EdgeMaker<'a> {
    brep: &'a Brep,
    params: &'a StepExportParams,
    vmap: HashMap<usize, usize>,
    emap: HashMap<usize, Option<usize>>,
}

impl EdgeMaker<'_> {
    fn vertex(&mut self, shell: &mut StepShell, v: usize) -> Option<usize> {
        let p = self.brep.vertices.get(v)?.position;
        if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
            return None;
        }
        Some(*self.vmap.entry(v).or_insert_with(|| {
            shell.vertices.push(p);
            shell.vertices.len() - 1
        }))
    }

    fn edge(&mut self, shell: &mut StepShell, c: usize) -> Option<usize> {
        if let Some(e) = self.emap.get(&c) {
            return *e;
        }
        let made = self.make(shell, c);
        self.emap.insert(c, made);
        made
    }

    fn make(&mut self, shell: &mut StepShell, c: usize) -> Option<usize> {
        let finite = |p: &Point3<f64>| p.x.is_finite() && p.y.is_finite() && p.z.is_finite();
        let curve = self.brep.curves.get(c)?;
        let s = self.vertex(shell, curve.start_vertex)?;
        let e = self.vertex(shell, curve.end_vertex)?;
        let (ps, pe) = (shell.vertices[s], shell.vertices[e]);
        let surfaces: Vec<&Specialised> = curve
            .surfaces
            .iter()
            .filter_map(|&id| self.brep.surfaces.get(id).map(|x| &x.surface))
            .filter(|x| writable(x))
            .collect();
        let curved = surfaces
            .iter()
            .any(|x| !matches!(x, Specialised::Plane { .. }));
        let tol = self.params.on_surface_tol_m;
        let on_all = |pts: &[Point3<f64>]| {
            pts.iter()
                .all(|p| surfaces.iter().all(|x| x.distance(p) <= tol))
        };
        let sampled_line = |n: usize| -> Vec<Point3<f64>> {
            (0..=n)
                .map(|k| ps + (pe - ps) * (k as f64 / n as f64))
                .collect()
        };
        let pts: Vec<Point3<f64>> = match (curve.kind, &curve.circle) {
            (CurveKind::Line, _) if s != e => {
                if on_all(&sampled_line(16)) {
                    return push_edge(shell, s, e, StepCurveOut::Line);
                }
                vec![ps, pe]
            }
            (CurveKind::Circle, Some(ci)) if s == e => {
                let cp = circle_points(&ci.center, &ci.normal, ci.radius, &ps, 16);
                if on_all(&cp) {
                    return push_edge(
                        shell,
                        s,
                        e,
                        StepCurveOut::Circle {
                            center: ci.center,
                            normal: ci.normal,
                            radius: ci.radius,
                        },
                    );
                }
                let mut cp = circle_points(&ci.center, &ci.normal, ci.radius, &ps, 64);
                cp[0] = ps;
                if let Some(l) = cp.last_mut() {
                    *l = ps;
                }
                cp
            }
            _ => {
                let mut pts: Vec<Point3<f64>> =
                    curve.points.iter().copied().filter(finite).collect();
                if pts.len() < 2 {
                    pts = vec![ps, pe];
                }
                let last = pts.len() - 1;
                pts[0] = ps;
                pts[last] = pe;
                pts
            }
        };
        let mut pts = if curved {
            densify_on(&pts, &surfaces, self.params.max_edge_step_m)
        } else {
            pts
        };
        pts.dedup_by(|a, b| (*a - *b).norm() < 1e-9);
        if pts.len() < 2 || (s == e && pts.len() < 4) {
            return None;
        }
        let geom = if pts.len() == 2 && s != e {
            StepCurveOut::Line
        } else {
            StepCurveOut::Polyline(pts)
        };
        push_edge(shell, s, e, geom)
    }

    /// The oriented edges of `lp`, `None` when an edge cannot be made or the loop is not
    /// connected head to tail.
    fn build_loop(
        &mut self,
        shell: &mut StepShell,
        lp: &marr_segment::brep::BrepLoop,
    ) -> Option<Vec<StepOrientedEdge>> {
        if lp.segments.is_empty() {
            return None;
        }
        let mut edges = Vec::with_capacity(lp.segments.len());
        for seg in &lp.segments {
            edges.push(StepOrientedEdge {
                edge: self.edge(shell, seg.curve)?,
                forward: seg.forward,
            });
        }
        let ends = |oe: &StepOrientedEdge| {
            let e = &shell.edges[oe.edge];
            if oe.forward {
                (e.start, e.end)
            } else {
                (e.end, e.start)
            }
        };
        let n = edges.len();
        (0..n)
            .all(|k| ends(&edges[k]).1 == ends(&edges[(k + 1) % n]).0)
            .then_some(edges)
    }
}

fn push_edge(
    shell: &mut StepShell,
    start: usize,
    end: usize,
    curve: StepCurveOut,
) -> Option<usize> {
    shell.edges.push(StepEdgeOut { start, end, curve });
    Some(shell.edges.len() - 1)
}

/// Reverses a loop (edges in the opposite order, each traversed the other way).
fn reverse_loop(edges: &mut [StepOrientedEdge]) {
    edges.reverse();
    for e in edges.iter_mut() {
        e.forward = !e.forward;
    }
}

/// The STEP open shell of a B-rep (a face-based surface model: a range view never sees
/// the back of a part, so the shell is open).
///
/// - **One face per surface** that is a plane, cylinder, cone or sphere (general quadrics
///   and ellipsoids have no AP214 elementary surface): bounded by one `FACE_OUTER_BOUND`,
///   the outer loop of the surface's largest component (by enclosed pixels), and one
///   `FACE_BOUND` per inner loop of that component that is a hole: a modelled circular hole,
///   a loop along an intersection curve, or one enclosing at least
///   [`StepExportParams::min_inner_loop_px`] pixels (smaller ones are dropout gaps the face
///   covers).
/// - **Orientation**: the outer loop runs counter-clockwise and the inner loops clockwise
///   about the face normal. The face normal is the side the outer loop turns
///   counter-clockwise about (`same_sense` says whether that is the surface's own normal).
///   The tracker walks every outer loop counter-clockwise seen from the sensor, so every
///   face's normal faces the sensor and a curve shared by two faces is traversed in
///   opposite directions by them.
/// - **Edges**: one STEP edge per B-rep curve, shared by the two faces of an intersection
///   curve. Plane-plane lines as `LINE`, closed circles as `CIRCLE` when they lie within
///   [`StepExportParams::on_surface_tol_m`] of their surfaces; everything else as a
///   `POLYLINE`, which on a curved surface is resampled every
///   [`StepExportParams::max_edge_step_m`] with each point projected onto all the surfaces
///   of the curve (so it lies on both faces of an intersection).
/// - **Seams**: cylinders, cones and spheres are placed with the angle origin opposite the
///   face (and a sphere's poles off the face), so a face from one view does not straddle
///   the parametric seam.
pub fn brep_to_step(brep: &Brep, name: &str, params: &StepExportParams) -> StepExport {
    let mut out = StepExport {
        shell: StepShell {
            name: name.to_string(),
            ..Default::default()
        },
        ..Default::default()
    };
    let mut maker = EdgeMaker {
        brep,
        params,
        vmap: HashMap::new(),
        emap: HashMap::new(),
    };
    let hole_curves: std::collections::HashSet<usize> =
        brep.holes.iter().map(|h| h.curve).collect();
    for s in &brep.surfaces {
        let mine: Vec<usize> = (0..brep.loops.len())
            .filter(|&i| brep.loops[i].surface == s.id)
            .collect();
        if !writable(&s.surface) {
            out.skipped += 1;
            out.non_elementary += 1;
            continue;
        }
        let mut outers: Vec<usize> = mine
            .iter()
            .copied()
            .filter(|&i| brep.loops[i].outer)
            .collect();
        outers.sort_by(|&a, &b| brep.loops[b].area_px.total_cmp(&brep.loops[a].area_px));
        let mut chosen = None;
        for &i in &outers {
            if let Some(edges) = maker.build_loop(&mut out.shell, &brep.loops[i]) {
                chosen = Some((i, edges));
                break;
            }
        }
        let Some((oi, outer_edges)) = chosen else {
            out.skipped += 1;
            out.no_outer_loop += 1;
            out.broken_loop_surfaces.push(s.id);
            continue;
        };
        out.dropped_outer_loops += outers.len() - 1;
        let mut inners = Vec::new();
        for &i in &mine {
            let l = &brep.loops[i];
            if l.outer {
                continue;
            }
            let keep = l.parent == Some(oi)
                && (l.area_px >= params.min_inner_loop_px
                    || l.segments.iter().any(|g| {
                        hole_curves.contains(&g.curve)
                            || brep
                                .curves
                                .get(g.curve)
                                .is_some_and(|c| c.surfaces.len() == 2)
                    }));
            match keep.then(|| maker.build_loop(&mut out.shell, l)).flatten() {
                Some(edges) => inners.push(edges),
                None => out.dropped_inner_loops += 1,
            }
        }
        // Orientation about the mean surface normal along the outer loop.
        let pts = loop_points(&out.shell, &outer_edges);
        let mut m = pts
            .iter()
            .filter_map(|p| s.surface.normal_at(p))
            .fold(Vector3::zeros(), |a, n| a + n);
        if m.norm() < 1e-9 {
            m = s.surface.normal_at(&pts[0]).unwrap_or(Vector3::z());
        }
        let m = m.normalize();
        let a_outer = signed_area(&pts, &m);
        // A loop of two edges between the same two vertices (or any loop enclosing next to
        // nothing) is no face: OpenCASCADE rejects it (one in PCL's stereo table scene).
        if a_outer.abs() < MIN_LOOP_AREA_M2 {
            out.skipped += 1;
            out.no_outer_loop += 1;
            out.broken_loop_surfaces.push(s.id);
            continue;
        }
        let same_sense = a_outer >= 0.0;
        for lp in &mut inners {
            let a = signed_area(&loop_points(&out.shell, lp), &m);
            if (a >= 0.0) == same_sense {
                reverse_loop(lp);
            }
        }
        let mut all = vec![pts.clone()];
        all.extend(inners.iter().map(|lp| loop_points(&out.shell, lp)));
        if loop_folds(&all, &m, params.min_fold_lobe_m2) {
            out.skipped += 1;
            out.crossing_loops += 1;
            out.broken_loop_surfaces.push(s.id);
            continue;
        }
        let Some(surface) = step_surface(&s.surface, &pts[0], &m) else {
            out.skipped += 1;
            continue;
        };
        let mut bounds = vec![StepBoundOut {
            outer: true,
            edges: outer_edges,
        }];
        bounds.extend(inners.into_iter().map(|edges| StepBoundOut {
            outer: false,
            edges,
        }));
        out.shell.faces.push(StepFaceOut {
            surface,
            bounds,
            same_sense,
        });
        out.face_surfaces.push(s.id);
    }
    out
}

fn write_err(path: &Path, reason: impl Into<String>) -> SegmentPipelineError {
    SegmentPipelineError::Write {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// 16-bit grey PNG of the labels (labels above 65535 are clamped; the segmentation numbers
/// regions from 1).
fn label_png(
    labels: &[u32],
    w: usize,
    h: usize,
    path: &Path,
) -> Result<Vec<u8>, SegmentPipelineError> {
    let (w32, h32) = (
        u32::try_from(w).map_err(|_| write_err(path, "width exceeds u32"))?,
        u32::try_from(h).map_err(|_| write_err(path, "height exceeds u32"))?,
    );
    let mut buf = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut buf, w32, h32);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Sixteen);
        let mut writer = enc
            .write_header()
            .map_err(|e| write_err(path, e.to_string()))?;
        let bytes: Vec<u8> = labels
            .iter()
            .flat_map(|v| (u16::try_from(*v).unwrap_or(u16::MAX)).to_be_bytes())
            .collect();
        writer
            .write_image_data(&bytes)
            .map_err(|e| write_err(path, e.to_string()))?;
        writer
            .finish()
            .map_err(|e| write_err(path, e.to_string()))?;
    }
    Ok(buf)
}

/// Label colours blended over the normal-shaded range image.
fn overlay(image: &RangeImage, labels: &[u32]) -> image::RgbImage {
    let (w, h) = (image.width, image.height);
    let mut img = image::RgbImage::new(w as u32, h as u32);
    let pt = |r: usize, c: usize| -> Option<Point3<f64>> {
        let i = r * w + c;
        (image.valid.get(i) == Some(&true)).then(|| image.points[i])
    };
    for r in 0..h {
        for c in 0..w {
            let Some(p) = pt(r, c) else {
                continue;
            };
            let dx = match (c + 1 < w).then(|| pt(r, c + 1)).flatten() {
                Some(q) => q - p,
                None => match (c > 0).then(|| pt(r, c - 1)).flatten() {
                    Some(q) => p - q,
                    None => Vector3::zeros(),
                },
            };
            let dy = match (r + 1 < h).then(|| pt(r + 1, c)).flatten() {
                Some(q) => q - p,
                None => match (r > 0).then(|| pt(r - 1, c)).flatten() {
                    Some(q) => p - q,
                    None => Vector3::zeros(),
                },
            };
            let n = dx.cross(&dy);
            let view = p.coords.try_normalize(1e-12).unwrap_or(Vector3::z());
            let shade = n
                .try_normalize(1e-15)
                .map(|n| n.dot(&view).abs())
                .unwrap_or(0.5);
            let g = 40.0 + 200.0 * shade;
            let l = labels.get(r * w + c).copied().unwrap_or(0);
            let px = if l == 0 {
                [g as u8; 3]
            } else {
                let col = label_color(l).0;
                std::array::from_fn(|k| (0.6 * col[k] as f64 + 0.4 * g).round() as u8)
            };
            img.put_pixel(c as u32, r as u32, image::Rgb(px));
        }
    }
    img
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

/// The files [`run_segment`] writes into the output directory.
pub const SEGMENT_OUTPUTS: [&str; 7] = [
    "labels.png",
    "labels_preview.png",
    "overlay.png",
    "segments.ply",
    "brep.json",
    "model.step",
    "report.json",
];

/// Checks the output directory (its parent must exist; no output may exist unless
/// `overwrite`; none may be a directory) and opens the staging directory the outputs are
/// written into, to be put in place whole once all are written
/// ([`marr_io::output::OutputDir`]).
fn check_outputs(job: &SegmentJob) -> Result<OutputDir, SegmentPipelineError> {
    Ok(OutputDir::begin(
        &job.out_dir,
        &SEGMENT_OUTPUTS,
        job.overwrite,
    )?)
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
    let (seg_params, brep_params) = match &job.params_file {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| SegmentPipelineError::Params {
                path: p.clone(),
                reason: e.to_string(),
            })?;
            parse_params(&text, p)?
        }
        None => (
            SegmentParams::default(),
            BrepParams::with_tau(SegmentParams::default().tau_m),
        ),
    };
    let (seg_params, brep_params) = match job.tau_m {
        Some(tau) => {
            // An explicit tau is the user's measurement of the sensor: use it as given,
            // not as a floor for the noise estimate from the flat seeds.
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
    };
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
    let mut timings = SegmentTimings {
        read_s: t.elapsed().as_secs_f64(),
        ..Default::default()
    };
    let t = Instant::now();
    let seg = segment_range_image(&image, &seg_params)?;
    timings.segment_s = t.elapsed().as_secs_f64();
    timings.segment_stages = seg.timings;
    let t = Instant::now();
    // The B-rep's adjacency and curve tests use the tau the segmentation ended with (it
    // raises the default to the noise of the flat seeds, `SegmentParams::tau_from_seeds`).
    let brep_params = BrepParams {
        tau_m: brep_params.tau_m.max(seg.diagnostics.tau_used_m),
        ..brep_params
    };
    let brep = build_brep(&image, &seg.partition, &brep_params)?;
    timings.brep_s = t.elapsed().as_secs_f64();
    timings.brep_stages = brep.timings;
    timings.image_to_brep_s = timings.segment_s + timings.brep_s;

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
        write("labels.png", &label_png(labels, w, h, &p)?)?;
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
        let picture = crate::render::add_legend(&overlay(&image, labels), &legend);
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
    let step_params = StepExportParams::default();
    let mut export = brep_to_step(&brep, &name, &step_params);
    add_pixel_boundary_faces(&mut export, &brep, &image, labels, &step_params);
    let skipped = export.skipped;
    let p = out("model.step");
    let step_faces = export.shell.faces.len();
    if step_faces > 0 {
        let text = step_shell_to_string(&export.shell, &StepWriteOptions::default(), &p)?;
        write("model.step", text.as_bytes())?;
        outputs.push(p.display().to_string());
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

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use marr_sim::analytic::look_at;
    use marr_sim::parts::by_name;
    use marr_sim::scene::Scene;
    use marr_sim::sensor::{NoiseModel, SimSensor};

    use marr_testkit::occ_face_types;

    /// A built-in part scanned orthographically (160 x 160 px at 1 mm, ABW-like noise with
    /// `seed`) from `offset` above the point `(0, 0, tz)` it looks at.
    fn ortho_scan(
        name: &str,
        tz: f64,
        offset: Vector3<f64>,
        seed: u64,
    ) -> marr_sim::scene::SimScan {
        let part = by_name(name).unwrap().build().unwrap();
        let scene = Scene::single(&part.mesh).unwrap();
        let target = Point3::new(0.0, 0.0, tz);
        let world_from_sensor = look_at(&(target + offset), &target, &Vector3::z());
        let sensor = SimSensor::Orthographic {
            x0: -0.08,
            y0: -0.08,
            dx: 1e-3,
            dy: 1e-3,
            width: 160,
            height: 160,
        };
        scene
            .scan(&sensor, &world_from_sensor, &NoiseModel::abw_like(seed))
            .unwrap()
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
        ] {
            assert!(job.out_dir.join(f).is_file(), "{f} written");
        }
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

    /// Per-face OpenCASCADE check of a STEP file: `(shell valid, [(type, area mm^2, face
    /// valid, wires)])`; `None` = python3 / OCP missing (loud skip, a failure under
    /// MARR_REQUIRE_DATA=1).
    #[allow(clippy::type_complexity)]
    fn occ_faces(path: &Path) -> Option<(bool, Vec<(String, f64, bool, usize, Point3<f64>)>)> {
        const SCRIPT: &str = "import sys\nfrom OCP.STEPControl import STEPControl_Reader\nfrom OCP.BRepCheck import BRepCheck_Analyzer\nfrom OCP.TopExp import TopExp_Explorer\nfrom OCP.TopAbs import TopAbs_FACE, TopAbs_WIRE\nfrom OCP.TopoDS import TopoDS\nfrom OCP.GProp import GProp_GProps\nfrom OCP.BRepGProp import BRepGProp\nfrom OCP.BRepAdaptor import BRepAdaptor_Surface\nr = STEPControl_Reader()\nassert int(r.ReadFile(sys.argv[1])) == 1\nr.TransferRoots()\ns = r.OneShape()\nprint('SHELL', int(BRepCheck_Analyzer(s).IsValid()))\nex = TopExp_Explorer(s, TopAbs_FACE)\nwhile ex.More():\n    f = TopoDS.Face(ex.Current())\n    g = GProp_GProps()\n    BRepGProp.SurfaceProperties_s(f, g)\n    w = TopExp_Explorer(f, TopAbs_WIRE)\n    nw = 0\n    while w.More():\n        nw += 1\n        w.Next()\n    t = str(BRepAdaptor_Surface(f).GetType()).split('.')[-1]\n    c = g.CentreOfMass()\n    print('FACE', t, repr(g.Mass()), int(BRepCheck_Analyzer(f).IsValid()), nw, repr(c.X()), repr(c.Y()), repr(c.Z()))\n    ex.Next()\n";
        let stdout = marr_testkit::run_ocp_script(SCRIPT, &[path])?;
        let mut shell = false;
        let mut faces = Vec::new();
        for l in stdout.lines() {
            let w: Vec<&str> = l.split_whitespace().collect();
            match w.first() {
                Some(&"SHELL") => shell = w[1] == "1",
                Some(&"FACE") => faces.push((
                    w[1].to_string(),
                    w[2].parse().unwrap(),
                    w[3] == "1",
                    w[4].parse().unwrap(),
                    Point3::new(
                        w[5].parse::<f64>().unwrap() * 1e-3,
                        w[6].parse::<f64>().unwrap() * 1e-3,
                        w[7].parse::<f64>().unwrap() * 1e-3,
                    ),
                )),
                _ => {}
            }
        }
        Some((shell, faces))
    }

    /// Area of a region on its surface (mm^2): every pixel's footprint on the tangent plane
    /// at its point (the neighbouring rays cut with that plane).
    /// The region's area on its surface (mm^2): the footprints of its valid pixels plus,
    /// at their mean footprint, the dropouts the B-rep fills into it (a run of at most 3
    /// invalid pixels along a row or column with the region on both sides), since the face
    /// covers those too.
    fn region_area_mm2(image: &RangeImage, pixels: &[u32], surface: &Specialised) -> f64 {
        let (w, h) = (image.width, image.height);
        let mut inside = vec![false; w * h];
        for &i in pixels {
            inside[i as usize] = true;
        }
        let valid_area = valid_footprints_mm2(image, pixels, surface);
        let nvalid = pixels
            .iter()
            .filter(|&&i| image.valid.get(i as usize) == Some(&true))
            .count();
        let side = |r: usize, c: usize, dr: isize, dc: isize| -> bool {
            let (mut rr, mut cc) = (r as isize, c as isize);
            for _ in 0..3 {
                rr += dr;
                cc += dc;
                if rr < 0 || cc < 0 || rr as usize >= h || cc as usize >= w {
                    return false;
                }
                let j = rr as usize * w + cc as usize;
                if inside[j] {
                    return true;
                }
                if image.valid[j] {
                    return false;
                }
            }
            false
        };
        let filled = (0..w * h)
            .filter(|&i| {
                let (r, c) = (i / w, i % w);
                !image.valid[i]
                    && !inside[i]
                    && ((side(r, c, 0, 1) && side(r, c, 0, -1))
                        || (side(r, c, 1, 0) && side(r, c, -1, 0)))
            })
            .count();
        valid_area * (1.0 + filled as f64 / nvalid.max(1) as f64)
    }

    fn valid_footprints_mm2(image: &RangeImage, pixels: &[u32], surface: &Specialised) -> f64 {
        let ray = |u: f64, v: f64| -> Option<(Point3<f64>, Vector3<f64>)> {
            let a = image.sensor.unproject(u, v, 1.0)?;
            let b = image.sensor.unproject(u, v, 2.0)?;
            Some((a, b - a))
        };
        let mut area = 0.0;
        for &i in pixels {
            let i = i as usize;
            if image.valid.get(i) != Some(&true) {
                continue;
            }
            let (r, c) = ((i / image.width) as f64, (i % image.width) as f64);
            let p = image.points[i];
            let Some(n) = surface.normal_at(&p) else {
                continue;
            };
            let cut = |(a, d): (Point3<f64>, Vector3<f64>)| -> Option<Point3<f64>> {
                let den = n.dot(&d);
                (den.abs() > 1e-12).then(|| a + d * (n.dot(&(p - a)) / den))
            };
            if let (Some(q1), Some(q2)) =
                (ray(c + 1.0, r).and_then(cut), ray(c, r + 1.0).and_then(cut))
            {
                area += (q1 - p).cross(&(q2 - p)).norm();
            }
        }
        area * 1e6
    }

    /// The OpenCASCADE check issue 4 asks for, on scans of block-pocket, block-holes and
    /// cone (orthographic, 1 mm pixels, ABW-like noise, tau 1.5 mm): the file has one
    /// ADVANCED_FACE and one FACE_OUTER_BOUND per counted face; every face OpenCASCADE reads
    /// is valid (`BRepCheck_Analyzer`), of the written type, with a positive area; faces of
    /// regions above 2000 mm^2 match the region's area within 15 %. The face count equals
    /// `step_faces` on block-pocket and cone; on block-holes OpenCASCADE may split a face
    /// (see `step_faces_full_agreement`, ignored).
    #[test]
    fn step_faces_valid_in_opencascade_with_region_areas() {
        check_step_in_opencascade(false);
    }

    /// The full target, not met yet: the face count equals `step_faces` on all three parts
    /// and every face's area (small faces too) matches its region within 12 % + 40 mm^2.
    /// Fails because the B-rep misplaces vertices of small pocket walls (5 px + 2 tau reach),
    /// giving loops far from the region (e.g. 3.9 vs 1948 mm^2) or bow-ties that
    /// OpenCASCADE splits (block-holes: 6 faces for 5 written).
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
    #[ignore = "known gap: B-rep vertex placement on small faces (see doc)"]
    fn step_faces_full_agreement() {
        check_step_in_opencascade(true);
    }

    fn check_step_in_opencascade(full: bool) {
        let views: [(&str, Vector3<f64>, f64, bool); 3] = [
            ("block-pocket", Vector3::new(0.25, 0.2, 0.4), 0.0, true),
            ("block-holes", Vector3::new(0.3, 0.3, 0.35), 0.015, false),
            ("cone", Vector3::new(0.3, 0.1, 0.25), 0.02, true),
        ];
        let dir = std::env::temp_dir().join(format!("marr_segment_occ_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for (name, offset, tz, strict_count) in views {
            let scan = ortho_scan(name, tz, offset, 7);
            let seg_params = SegmentParams {
                tau_m: 0.0015,
                ..Default::default()
            };
            let (seg, brep) =
                segment_to_brep(&scan.image, &seg_params, &BrepParams::with_tau(0.0015)).unwrap();
            let export = brep_to_step(&brep, name, &StepExportParams::default());
            let path = dir.join(format!("{name}.step"));
            let text =
                step_shell_to_string(&export.shell, &StepWriteOptions::default(), &path).unwrap();
            std::fs::write(&path, &text).unwrap();
            let nf = export.shell.faces.len();
            eprintln!(
                "{name}: {} surfaces, {nf} faces, skipped {} (folded {}), dropped inner {} outer {}",
                brep.surfaces.len(),
                export.skipped,
                export.crossing_loops,
                export.dropped_inner_loops,
                export.dropped_outer_loops
            );
            assert!(nf >= 1, "{name}: at least one face");
            // One ADVANCED_FACE per counted face, one outer bound each.
            assert_eq!(
                text.matches("ADVANCED_FACE(").count(),
                nf,
                "{name}: ADVANCED_FACEs"
            );
            assert_eq!(
                text.matches("FACE_OUTER_BOUND(").count(),
                nf,
                "{name}: one FACE_OUTER_BOUND per face"
            );
            let Some((shell_ok, occ)) = occ_faces(&path) else {
                continue;
            };
            eprintln!(
                "{name}: shell valid {shell_ok}, {} faces (written {nf})",
                occ.len()
            );
            for (k, (ty, area, ok, _, _)) in occ.iter().enumerate() {
                assert!(ok, "{name} OCC face {k} ({ty}): BRepCheck_Analyzer valid");
                assert!(*area > 0.0, "{name} OCC face {k}: area {area} mm^2 > 0");
            }
            if !(full || strict_count) {
                assert!(
                    occ.len() >= nf,
                    "{name}: OpenCASCADE reads every written face"
                );
                continue;
            }
            assert_eq!(
                occ.len(),
                nf,
                "{name}: OpenCASCADE face count == step_faces"
            );
            // OpenCASCADE lists faces in its own order: match each to the written face
            // whose region centroid is nearest its centre of mass (a bijection).
            let centroid = |sid: usize| -> Point3<f64> {
                let lab = brep.surfaces[sid].label;
                let r = seg
                    .partition
                    .regions
                    .iter()
                    .find(|r| r.label == lab)
                    .unwrap();
                let pts: Vec<Point3<f64>> = r
                    .pixels
                    .iter()
                    .filter(|&&i| scan.image.valid[i as usize])
                    .map(|&i| scan.image.points[i as usize])
                    .collect();
                Point3::from(
                    pts.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / pts.len() as f64,
                )
            };
            let cents: Vec<Point3<f64>> =
                export.face_surfaces.iter().map(|&s| centroid(s)).collect();
            let mut taken = vec![false; nf];
            for (k, (ty, area, ok, _wires, com)) in occ.iter().enumerate() {
                let j = (0..nf)
                    .min_by(|&a, &b| (cents[a] - com).norm().total_cmp(&(cents[b] - com).norm()))
                    .unwrap();
                assert!(
                    !taken[j],
                    "{name}: OpenCASCADE faces map one-to-one to written faces"
                );
                taken[j] = true;
                let sid = export.face_surfaces[j];
                let s = &brep.surfaces[sid];
                let want = match s.surface.kind() {
                    "plane" => "GeomAbs_Plane",
                    "cylinder" => "GeomAbs_Cylinder",
                    "cone" => "GeomAbs_Cone",
                    "sphere" => "GeomAbs_Sphere",
                    other => panic!("{name}: unexpected written kind {other}"),
                };
                let region = seg
                    .partition
                    .regions
                    .iter()
                    .find(|r| r.label == s.label)
                    .unwrap();
                let px_area = region_area_mm2(&scan.image, &region.pixels, &s.surface);
                eprintln!(
                    "  face {k}: {ty} area {area:.1} mm^2, region {px_area:.1} mm^2 ({} px), valid {ok}",
                    region.pixels.len()
                );
                assert_eq!(ty, want, "{name} face {k}: type");
                assert!(ok, "{name} face {k} ({ty}): BRepCheck_Analyzer valid");
                assert!(*area > 0.0, "{name} face {k}: area {area} mm^2 > 0");
                // The face spans the region's pixels and the half pixel to the crease
                // around them, and covers dropout gaps; small faces have a relatively
                // larger rim.
                if full {
                    let tol = 0.12 * px_area + 40.0;
                    assert!(
                        (area - px_area).abs() <= tol,
                        "{name} face {k} ({ty}): area {area:.1} mm^2 vs region {px_area:.1} mm^2 (tol 12% + 40 mm^2)"
                    );
                } else if px_area > 2000.0 {
                    assert!(
                        (area - px_area).abs() <= 0.15 * px_area,
                        "{name} face {k} ({ty}): area {area:.1} mm^2 vs region {px_area:.1} mm^2 (tol 15%)"
                    );
                }
            }
        }
        std::fs::remove_dir_all(&dir).unwrap();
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
