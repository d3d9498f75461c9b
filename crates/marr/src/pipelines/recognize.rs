//! `marr recognize`: name the object in a range view and find its pose against a model
//! database built by `marr db add` (seed 001, COSMOS; the algorithm is
//! [`marr_recognize::recognizer`]). A cluttered view (a table and several objects) is first
//! split into object hypotheses ([`marr_recognize::scene_split`]), each recognised in turn.

use marr_geom::{
    Isometry3, Point3, RangeImage, SensorModel, Translation3, UnitQuaternion, Vector3,
};
use marr_io::Geometry;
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
    /// The query cannot be made a range view.
    #[error("{0}")]
    BadQuery(String),
}

/// A query made a range view for recognition ([`query_view`]).
#[derive(Debug, Clone)]
pub struct QueryView {
    /// The range view recognition works on (its own sensor frame).
    pub image: RangeImage,
    /// Maps points of that frame into the input's frame (identity unless the input was
    /// turned to put its sensor on the `-z` side, as for the Stanford scans).
    pub file_from_query: Isometry3<f64>,
    /// What was done to the input, for the user.
    pub note: Option<String>,
}

/// Makes the input a range view with a sensor model recognition can project through:
///
/// - a range view with a pinhole or orthographic sensor is used as is;
/// - an organised grid without a sensor model gets the pinhole or orthographic grid its
///   points fit (within half a pixel), if any;
/// - a Cyberware range grid (the Stanford scans; the scanner looks along `-z`, measured:
///   the bunny's outward normals at the points of `bun000.ply` average `+z`) is turned half
///   a turn about `x` and resampled on an orthographic grid at its pixel spacing: its rows
///   are not straight lines (`y` bends with depth, 5 px off a line on `bun000.ply`), so no
///   grid fits, and a view without a projection can only be verified on the query side
///   (which misrecognised `bun000.ply`);
/// - any other grid that fits no sensor, and an unorganised cloud, are projected through a
///   virtual pinhole at the origin when 90 % of the points lie in front of it (`z > 0`) or
///   behind it (`z < 0`, a camera looking along `-z` as OpenGL's; turned half a turn about
///   `x` first), else resampled orthographically along `+z`.
///
/// Poses found in [`QueryView::image`]'s frame map into the input's frame by
/// [`QueryView::file_from_query`] ([`RecognizeReport::in_input_frame`]).
///
/// # Errors
/// [`RecognizePipelineError::BadQuery`] for a mesh or a cloud with too few usable points.
pub fn query_view(geometry: Geometry) -> Result<QueryView, RecognizePipelineError> {
    let bad = |e: marr_geom::GeomError| RecognizePipelineError::BadQuery(e.to_string());
    let (points, organised) = match geometry {
        Geometry::Range(mut r) => {
            if !matches!(r.sensor, SensorModel::Scanner { .. }) {
                return Ok(QueryView {
                    image: r,
                    file_from_query: Isometry3::identity(),
                    note: None,
                });
            }
            if let Some(k) = r.fit_pinhole(0.5) {
                r.sensor = SensorModel::Pinhole(k);
                let note = format!(
                    "pinhole recovered from the organised points (fx {:.1}, cx {:.1}, cy {:.1} px)",
                    k.fx, k.cx, k.cy
                );
                return Ok(QueryView {
                    image: r,
                    file_from_query: Isometry3::identity(),
                    note: Some(note),
                });
            }
            if let Some(o) = r.fit_orthographic(0.5) {
                r.sensor = o;
                return Ok(QueryView {
                    image: r,
                    file_from_query: Isometry3::identity(),
                    note: Some("orthographic grid recovered from the organised points".into()),
                });
            }
            if r.sensor.is_cyberware() {
                let spacing = r.neighbour_spacing().ok_or_else(|| {
                    RecognizePipelineError::BadQuery(
                        "the range grid has no two adjacent valid pixels".into(),
                    )
                })?;
                let flip = Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
                );
                let pts: Vec<Point3<f64>> = r
                    .points
                    .iter()
                    .zip(&r.valid)
                    .filter(|(_, v)| **v)
                    .map(|(p, _)| flip * p)
                    .collect();
                let image = RangeImage::resample_orthographic(&pts, spacing, 1024).map_err(bad)?;
                let note = format!(
                    "Cyberware range grid (scanner looking along -z): turned about x and resampled orthographically at {:.2} mm ({} x {} px)",
                    spacing * 1e3,
                    image.width,
                    image.height
                );
                return Ok(QueryView {
                    image,
                    file_from_query: flip.inverse(),
                    note: Some(note),
                });
            }
            let spacing = r.neighbour_spacing();
            let pts: Vec<Point3<f64>> = r
                .points
                .iter()
                .zip(&r.valid)
                .filter(|(_, v)| **v)
                .map(|(p, _)| *p)
                .collect();
            (pts, spacing)
        }
        Geometry::Cloud(c) => (c.points, None),
        Geometry::Mesh(_) => {
            return Err(RecognizePipelineError::BadQuery(
                "the file holds a triangle mesh; recognize needs a range view or a sensor-frame point cloud".into(),
            ))
        }
    };
    let finite: Vec<&Point3<f64>> = points
        .iter()
        .filter(|p| p.coords.iter().all(|v| v.is_finite()))
        .collect();
    let in_front = finite.iter().filter(|p| p.z > 0.0).count();
    let behind = finite.iter().filter(|p| p.z < 0.0).count();
    // In front of the origin (+z, the vision convention) or all behind it (-z, the OpenGL
    // camera convention, turned half a turn about x): a pinhole at the origin.
    for (count, turned) in [(in_front, false), (behind, true)] {
        if count * 10 < finite.len() * 9 || count < 3 {
            continue;
        }
        let flip = if turned {
            Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
            )
        } else {
            Isometry3::identity()
        };
        let pts: Vec<Point3<f64>> = points.iter().map(|p| flip * p).collect();
        let image = RangeImage::from_unorganised(&pts, 320).map_err(bad)?;
        let note = format!(
            "{} points without a sensor model{} projected through a virtual pinhole at the origin ({} x {} px, {} filled)",
            finite.len(),
            if turned { " (all at z < 0: a camera looking along -z, turned about x)" } else { "" },
            image.width,
            image.height,
            image.valid_count()
        );
        return Ok(QueryView {
            image,
            file_from_query: flip.inverse(),
            note: Some(note),
        });
    }
    // Not in front of an origin sensor: parallel rays along +z, at the grid's spacing or
    // at about 320 px across.
    let spacing = organised.unwrap_or_else(|| {
        let (mut lo, mut hi) = (Vector3::repeat(f64::MAX), Vector3::repeat(f64::MIN));
        for p in &finite {
            lo = lo.inf(&p.coords);
            hi = hi.sup(&p.coords);
        }
        let span = (hi.x - lo.x).max(hi.y - lo.y);
        (span / (finite.len() as f64).sqrt().clamp(8.0, 320.0)).max(1e-9)
    });
    let image = RangeImage::resample_orthographic(&points, spacing, 1024).map_err(bad)?;
    let note = format!(
        "{} points without a sensor model, not all in front of the origin: resampled orthographically along +z (sensor on the -z side) at {:.3} mm ({} x {} px)",
        finite.len(),
        spacing * 1e3,
        image.width,
        image.height
    );
    Ok(QueryView {
        image,
        file_from_query: Isometry3::identity(),
        note: Some(note),
    })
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
    /// Stored views that seeded coarse poses in the pose sweep (every view of an object
    /// whose best pose was weak; 0 when no sweep ran).
    pub swept_views: usize,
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

impl RecognizeReport {
    /// The report with every pose and support plane mapped by `file_from_query` (the poses
    /// found in a [`QueryView`]'s frame, expressed in the input's frame).
    pub fn in_input_frame(&self, file_from_query: &Isometry3<f64>) -> Self {
        let mut r = self.clone();
        let map = |o: &mut ObjectReport| {
            o.sensor_from_model = o.sensor_from_model.map(|p| file_from_query * p);
        };
        map(&mut r.best);
        if let Some(objs) = &mut r.objects {
            objs.iter_mut().for_each(map);
        }
        for p in &mut r.support_planes {
            // n . x = d in the query frame; x = F^-1 y gives (R n) . y = d + (R n) . t.
            let n = file_from_query.rotation * Vector3::from(p.normal);
            p.offset_m += n.dot(&file_from_query.translation.vector);
            p.normal = [n.x, n.y, n.z];
        }
        r
    }
}

/// Loads the view database at `db_path`, from its index cache when it holds a fitting one,
/// else indexing it and caching the index in it ([`marr_recognize::index_cache`]).
///
/// # Errors
/// [`RecognizeError::Db`] (no such file, not a database, ...), [`RecognizeError::NoViews`].
pub fn open_recognizer(db_path: &Path) -> Result<Recognizer, RecognizePipelineError> {
    Ok(open_recognizer_cached(db_path)?.recognizer)
}

/// [`open_recognizer`], saying whether the index cache was used or stored, and why not.
///
/// # Errors
/// As [`open_recognizer`].
pub fn open_recognizer_cached(
    db_path: &Path,
) -> Result<marr_recognize::index_cache::LoadedIndex, RecognizePipelineError> {
    let mut db = ModelDb::open_existing(db_path).map_err(RecognizeError::from)?;
    Ok(marr_recognize::index_cache::load_or_index(
        &mut db,
        &marr_recognize::IndexParams::default(),
    )?)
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
        swept_views: r.swept_views,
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
        swept_views: 0,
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
    // `auto` took a plane for a support; a large face of a single object passes the same
    // tests (an idler bracket's plate, measured on Open3D renders: the plate removed, the
    // ring left alone scored 0.16). The whole view is recognised too, and kept as one
    // object when it is recognised and scores above every hypothesis: a real support is
    // not explained by any model, which keeps the whole view of a table scene low.
    if opts.clutter == ClutterMode::Auto {
        let split_best = objects
            .iter()
            .filter(|o| o.object.is_some())
            .map(|o| o.score)
            .fold(f64::NEG_INFINITY, f64::max);
        if let Ok(mut whole) = object_report(rec, img, &opts.params) {
            if whole.object.is_some() && whole.score > split_best {
                whole.seconds.split = split_s;
                whole.seconds.total = t0.elapsed().as_secs_f64();
                return Ok(RecognizeReport {
                    best: whole,
                    objects: None,
                    support_planes: Vec::new(),
                    hypothesis_pixels: Vec::new(),
                });
            }
        }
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

/// Query pixels are drawn this many picture pixels wide at least so that the long side of
/// the picture reaches this size ([`recognition_picture`]; the Stanford scans resample to
/// 143 x 180 px, where the model's samples and the name covered the whole view).
pub const PICTURE_MIN_SIDE_PX: usize = 480;

/// A picture of the query (grey by depth; each object hypothesis tinted) with every
/// recognised model drawn at its found pose (its surface samples facing the sensor, one
/// colour per object) and the object names written at their centres. Small queries are
/// enlarged by a whole factor ([`PICTURE_MIN_SIDE_PX`]): each query pixel becomes a block
/// and the model's samples are placed at their sub-pixel projections.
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
    let scale = PICTURE_MIN_SIDE_PX.div_ceil(w.max(h).max(1)).max(1);
    let (pw, ph) = (w * scale, h * scale);
    let mut out = image::RgbImage::new(pw as u32, ph as u32);
    for i in 0..img.len() {
        if img.valid[i] {
            let t = ((img.points[i].z - z0) / (z1 - z0).max(1e-12)).clamp(0.0, 1.0);
            let g = (230.0 - 150.0 * t) as u8;
            let (c, r) = ((i % w) * scale, (i / w) * scale);
            for dr in 0..scale {
                for dc in 0..scale {
                    out.put_pixel((c + dc) as u32, (r + dr) as u32, image::Rgb([g, g, g]));
                }
            }
        }
    }
    // Picture coordinates of a pixel position (pixel centres at integers).
    let to_pic = |u: f64| (u + 0.5) * scale as f64 - 0.5;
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
            let (x, y) = (to_pic(uv.x), to_pic(uv.y));
            // A sample covers one query pixel's block, placed at its own projection.
            let half = (scale as f64 - 1.0) / 2.0;
            let (c0, r0) = ((x - half).round() as i64, (y - half).round() as i64);
            if c0 + (scale as i64) <= 0
                || r0 + (scale as i64) <= 0
                || c0 >= pw as i64
                || r0 >= ph as i64
            {
                continue;
            }
            for r in r0.max(0)..(r0 + scale as i64).min(ph as i64) {
                for c in c0.max(0)..(c0 + scale as i64).min(pw as i64) {
                    out.put_pixel(c as u32, r as u32, color);
                }
            }
            cu += x;
            cv += y;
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

#[cfg(test)]
mod tests {
    use super::*;
    use marr_geom::PointCloud;

    fn cloud(turn: bool) -> Vec<Point3<f64>> {
        let mut pts = Vec::new();
        for r in 0..40 {
            for c in 0..40 {
                let p = Point3::new(c as f64 * 0.002 - 0.04, r as f64 * 0.002 - 0.04, 0.5);
                pts.push(if turn {
                    Point3::new(p.x, -p.y, -p.z)
                } else {
                    p
                });
            }
        }
        pts
    }

    /// A camera-frame cloud in front of the origin is used as it is; the same cloud in the
    /// OpenGL convention (all at z < 0) is turned about x, and `file_from_query` maps the
    /// query's points back onto the file's.
    #[test]
    fn clouds_behind_the_origin_are_turned_and_mapped_back() {
        let front = query_view(Geometry::Cloud(PointCloud::from_points(cloud(false)))).unwrap();
        assert_eq!(front.file_from_query, Isometry3::identity());
        let behind = query_view(Geometry::Cloud(PointCloud::from_points(cloud(true)))).unwrap();
        assert!(behind
            .note
            .as_deref()
            .unwrap_or("")
            .contains("turned about x"));
        let file = cloud(true);
        for (p, v) in behind.image.points.iter().zip(&behind.image.valid) {
            if *v {
                let back = behind.file_from_query * p;
                assert!(file.iter().any(|f| (f - back).norm() < 1e-12), "{back:?}");
            }
        }
        assert!(
            behind.image.valid_count() > 500,
            "{}",
            behind.image.valid_count()
        );
    }

    /// A cloud straddling z = 0 (a world-frame scan) is resampled orthographically, and a
    /// mesh is refused with a message that says what a query must be.
    #[test]
    fn straddling_clouds_are_resampled_and_meshes_refused() {
        let mut pts = cloud(false);
        for p in &mut pts {
            p.z -= 0.5 + 0.01 * p.x.signum();
        }
        let q = query_view(Geometry::Cloud(PointCloud::from_points(pts))).unwrap();
        assert!(matches!(q.image.sensor, SensorModel::Orthographic { .. }));
        let mesh = marr_geom::TriangleMesh::default();
        let e = query_view(Geometry::Mesh(mesh)).unwrap_err().to_string();
        assert!(e.contains("range view"), "{e}");
    }
}
