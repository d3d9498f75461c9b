//! `marr recognize`: name the object in a range view and find its pose against a model
//! database built by `marr db add` (seed 001, COSMOS; the algorithm is
//! [`marr_recognize::recognizer`]). A cluttered view (a table and several objects) is first
//! split into object hypotheses ([`marr_recognize::scene_split`]), each recognised in turn.

use marr_geom::{Isometry3, RangeImage};
use marr_recognize::db::ModelDb;
use marr_recognize::recognizer::ser_pose;
use marr_recognize::scene_split::{split_scene, SplitParams, SupportPlane};
use marr_recognize::{RecognizeError, RecognizeParams, Recognizer};
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

/// Errors of the recognition pipeline.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecognizePipelineError {
    /// Database or recognition error.
    #[error(transparent)]
    Recognize(#[from] RecognizeError),
    /// The query has no valid pixel.
    #[error("the query has no valid pixel (no range data)")]
    EmptyQuery,
}

/// Whether the query is split into object hypotheses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ClutterMode {
    /// Split when a support plane is found.
    #[default]
    Auto,
    /// Always split.
    On,
    /// Never: the whole view is one object.
    Off,
}

/// Options of [`recognize_image`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RecognizeOptions {
    /// Recognition parameters.
    pub params: RecognizeParams,
    /// Clutter handling.
    pub clutter: ClutterMode,
    /// Scene splitting.
    pub split: SplitParams,
}

/// One candidate in the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CandidateReport {
    /// Object name.
    pub object: String,
    /// Database view id.
    pub view: i64,
    /// Verification score.
    pub score: f64,
    /// Moment distance to the query.
    pub spectral_distance: f64,
    /// Patch-graph goodness.
    pub patch_goodness: f64,
    /// Which coarse pose won.
    pub coarse: String,
    /// Fraction of the query explained by the posed model.
    pub query_explained: Option<f64>,
    /// Fraction of the model's visible side explained by the query.
    pub model_explained: Option<f64>,
}

/// Seconds per stage (`seconds` in the JSON).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Seconds {
    /// Loading the database (first object only).
    pub load: f64,
    /// Splitting the scene.
    pub split: f64,
    /// Query features.
    pub features: f64,
    /// Retrieval.
    pub retrieval: f64,
    /// Matching, poses, ICP and verification.
    pub verification: f64,
    /// The whole query.
    pub total: f64,
}

/// The answer for one object hypothesis (the fields of `marr recognize --json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObjectReport {
    /// The recognised object, or null.
    pub object: Option<String>,
    /// Verification score of the answer (of the best candidate when rejected).
    pub score: f64,
    /// 4 x 4 row-major, metres: maps model-file points (after `--unit`) into the query's
    /// sensor frame; null when nothing is recognised.
    #[serde(serialize_with = "ser_pose")]
    pub sensor_from_model: Option<Isometry3<f64>>,
    /// Verified candidates, best first.
    pub candidates: Vec<CandidateReport>,
    /// Views compared in the second retrieval tier.
    pub examined_views: usize,
    /// Views in the database.
    pub database_views: usize,
    /// Seconds per stage.
    pub seconds: Seconds,
    /// Why nothing was recognised.
    pub rejection: Option<String>,
    /// Query pixels of this hypothesis.
    pub pixels: usize,
    /// CSMPs found in the query.
    pub query_patches: usize,
    /// Planar fraction of the query's visible area.
    pub query_planar_fraction: f64,
    /// Error of this hypothesis (too few pixels, ...), when it could not be recognised at
    /// all.
    pub error: Option<String>,
}

/// The whole report: the best object's fields at the top level; `objects` lists every
/// hypothesis of a cluttered view.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecognizeReport {
    /// The best hypothesis (the first recognised one of `objects`, by score).
    #[serde(flatten)]
    pub best: ObjectReport,
    /// Every hypothesis of a split view (null for a single-object view).
    pub objects: Option<Vec<ObjectReport>>,
    /// Support planes removed.
    pub support_planes: Vec<SupportPlane>,
    /// Pixel indices of each hypothesis (for pictures; not serialised).
    #[serde(skip)]
    pub hypothesis_pixels: Vec<Vec<usize>>,
}

/// Loads the view database at `db_path`.
///
/// # Errors
/// [`RecognizeError::Db`] (no such file, not a database, ...), [`RecognizeError::NoViews`].
pub fn open_recognizer(db_path: &Path) -> Result<Recognizer, RecognizePipelineError> {
    let db = ModelDb::open_existing(db_path).map_err(RecognizeError::from)?;
    Ok(Recognizer::from_store(&db)?)
}

fn object_report(
    rec: &Recognizer,
    img: &RangeImage,
    params: &RecognizeParams,
) -> Result<ObjectReport, RecognizeError> {
    let r = rec.recognize(img, params)?;
    let q = r.query.as_ref();
    Ok(ObjectReport {
        object: r.object.clone(),
        score: r.score,
        sensor_from_model: r.sensor_from_model,
        candidates: r
            .candidates
            .iter()
            .map(|c| CandidateReport {
                object: c.object.clone(),
                view: c.view,
                score: c.score,
                spectral_distance: c.spectral_distance,
                patch_goodness: c.patch_goodness,
                coarse: c.coarse.to_string(),
                query_explained: c.verification.map(|v| v.query_explained),
                model_explained: c
                    .verification
                    .map(|v| v.model_explained)
                    .filter(|v| v.is_finite()),
            })
            .collect(),
        examined_views: r.examined_views,
        database_views: r.database_views,
        seconds: Seconds {
            features: r.seconds.features,
            retrieval: r.seconds.retrieval,
            verification: r.seconds.verification,
            total: r.seconds.total,
            ..Default::default()
        },
        rejection: r.rejection.clone(),
        pixels: img.valid_count(),
        query_patches: q.map(|q| q.patches.len()).unwrap_or(0),
        query_planar_fraction: q.map(|q| q.planar_fraction).unwrap_or(0.0),
        error: None,
    })
}

fn failed(img: &RangeImage, rec: &Recognizer, e: &RecognizeError) -> ObjectReport {
    ObjectReport {
        object: None,
        score: 0.0,
        sensor_from_model: None,
        candidates: Vec::new(),
        examined_views: 0,
        database_views: rec.views.len(),
        seconds: Seconds::default(),
        rejection: Some(e.to_string()),
        pixels: img.valid_count(),
        query_patches: 0,
        query_planar_fraction: 0.0,
        error: Some(e.to_string()),
    }
}

/// Recognises the object(s) in `img` (module docs).
///
/// # Errors
/// [`RecognizePipelineError::EmptyQuery`]; for a single-object view, the query's feature
/// errors (too few pixels, no curvature). Hypotheses of a split view that fail are reported
/// in `objects` with their `error`.
pub fn recognize_image(
    rec: &Recognizer,
    img: &RangeImage,
    opts: &RecognizeOptions,
) -> Result<RecognizeReport, RecognizePipelineError> {
    let t0 = Instant::now();
    if img.valid_count() == 0 {
        return Err(RecognizePipelineError::EmptyQuery);
    }
    let split = match opts.clutter {
        ClutterMode::Off => None,
        _ => Some(split_scene(img, &opts.split)),
    };
    let split_s = t0.elapsed().as_secs_f64();
    let cluttered = match (&split, opts.clutter) {
        (Some(_), ClutterMode::On) => true,
        (Some(s), ClutterMode::Auto) => !s.planes.is_empty(),
        _ => false,
    };
    if !cluttered {
        let mut best = object_report(rec, img, &opts.params)?;
        best.seconds.split = split_s;
        best.seconds.total = t0.elapsed().as_secs_f64();
        return Ok(RecognizeReport {
            best,
            objects: None,
            support_planes: Vec::new(),
            hypothesis_pixels: Vec::new(),
        });
    }
    let split = split.unwrap_or_else(|| split_scene(img, &opts.split));
    let mut objects: Vec<ObjectReport> = split
        .objects
        .iter()
        .map(|o| object_report(rec, o, &opts.params).unwrap_or_else(|e| failed(o, rec, &e)))
        .collect();
    for o in &mut objects {
        o.seconds.split = split_s;
    }
    let best = objects
        .iter()
        .filter(|o| o.object.is_some())
        .max_by(|a, b| a.score.total_cmp(&b.score))
        .or_else(|| objects.iter().max_by(|a, b| a.score.total_cmp(&b.score)))
        .cloned();
    let mut best = match best {
        Some(b) => b,
        None => ObjectReport {
            rejection: Some(format!(
                "no object hypothesis: {} support plane(s) removed, no component of {} pixels or more left",
                split.planes.len(),
                opts.split.min_pixels
            )),
            ..failed(img, rec, &RecognizeError::NoViews { objects: vec![] })
        },
    };
    best.error = None;
    best.seconds.total = t0.elapsed().as_secs_f64();
    Ok(RecognizeReport {
        best,
        objects: Some(objects),
        support_planes: split.planes,
        hypothesis_pixels: split.pixels,
    })
}

/// A picture of the query (grey by depth; each object hypothesis tinted) with every
/// recognised model drawn at its found pose (its surface samples facing the sensor, one
/// colour per object) and the object names written at their centres.
pub fn recognition_picture(
    rec: &Recognizer,
    img: &RangeImage,
    report: &RecognizeReport,
) -> image::RgbImage {
    use crate::render::{draw_text, label_color};
    let (w, h) = (img.width, img.height);
    let z: Vec<f64> = (0..img.len())
        .filter(|&i| img.valid[i])
        .map(|i| img.points[i].z)
        .collect();
    let (z0, z1) = z
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
    let mut out = image::RgbImage::new(w as u32, h as u32);
    for i in 0..img.len() {
        if img.valid[i] {
            let t = ((img.points[i].z - z0) / (z1 - z0).max(1e-12)).clamp(0.0, 1.0);
            let g = (230.0 - 150.0 * t) as u8;
            out.put_pixel((i % w) as u32, (i / w) as u32, image::Rgb([g, g, g]));
        }
    }
    let singles;
    let objects: &[ObjectReport] = match &report.objects {
        Some(o) => o,
        None => {
            singles = [report.best.clone()];
            &singles
        }
    };
    for (k, o) in objects.iter().enumerate() {
        let (Some(name), Some(pose)) = (&o.object, o.sensor_from_model) else {
            continue;
        };
        let Some(obj) = rec.objects.iter().find(|x| &x.name == name) else {
            continue;
        };
        let Ok(surface) = obj.surface() else { continue };
        let color = label_color(k as u32 + 1);
        let (mut cu, mut cv, mut n) = (0.0, 0.0, 0.0);
        for (x, nrm) in &surface.samples {
            let p = pose * x;
            let nn = pose.rotation * nrm;
            let toward = match img.sensor {
                marr_geom::SensorModel::Orthographic { .. } => -marr_geom::Vector3::z(),
                _ => -p.coords.normalize(),
            };
            if nn.dot(&toward) <= 0.0 {
                continue;
            }
            let Some(uv) = img.sensor.project(&p) else {
                continue;
            };
            let (c, r) = (uv.x.round() as i64, uv.y.round() as i64);
            if c < 0 || r < 0 || c >= w as i64 || r >= h as i64 {
                continue;
            }
            out.put_pixel(c as u32, r as u32, color);
            cu += uv.x;
            cv += uv.y;
            n += 1.0;
        }
        if n > 0.0 {
            draw_text(
                &mut out,
                (cu / n) as i64 - 4 * name.len() as i64,
                (cv / n) as i64,
                name,
                [255, 255, 255],
            );
        }
    }
    out
}
