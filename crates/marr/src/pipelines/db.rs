//! `marr db add | list | show | remove`: the model database of CAD objects (seed 000: vision
//! models generated automatically from the CAD database, several representations per object).
//!
//! [`add_part_or_file`] loads a mesh (a CAD file through `marr_io::read_path`, or a built-in
//! part from `marr_sim::parts`), computes every available representation — a curvature
//! summary (Meyer et al. mesh operators), the multi-resolution EGI, polyhedral edges, the
//! generalized cylinder, the part decomposition and one EGI per part — and stores the object
//! with all of them in ONE transaction of the SQLite model database
//! ([`marr_recognize::db::ModelDb`]). A representation that does not apply to the model (a
//! generalized cylinder of a torus, say) is skipped with its reason in the report, not an
//! error.

use marr_geom::TriangleMesh;
use marr_io::LengthUnit;
use marr_recognize::db::{
    DbError, ModelDb, ModelStore, NewObject, NewRepresentation, ObjectId, ObjectRecord,
    ObjectSource, ObjectSummary, RepresentationData,
};
use marr_recognize::view_db::{view_entries, CLUSTER_CUT};
use marr_represent::decompose::{decompose_mesh, DecomposeParams};
use marr_represent::edges::{detect_edges, EdgeParams};
use marr_represent::egi::{egi_per_label_bounded, EgiParams, ExtendedGaussianImage, PartEgiLimits};
use marr_represent::gcyl::{generalized_cylinder, GcParams};
use marr_sim::view_sphere::{render_view_sphere, ViewSphereParams};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The database file used when `--db` is not given (in the current directory).
pub const DEFAULT_DB_PATH: &str = "marr-models.sqlite";

/// [`DEFAULT_DB_PATH`] as a path.
pub fn default_db_path() -> PathBuf {
    PathBuf::from(DEFAULT_DB_PATH)
}

/// Errors of the `db` pipelines.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DbPipelineError {
    /// Simulating a view failed.
    #[error("simulating views: {0}")]
    Views(String),
    /// A database error (name taken, not found, not a database, schema too new, ...).
    #[error(transparent)]
    Db(#[from] DbError),
    /// The CAD file could not be read.
    #[error(transparent)]
    Io(#[from] marr_io::IoError),
    /// The file holds a point cloud or range image, not a mesh.
    #[error("{path}: holds a {kind}, not a mesh; the model database stores CAD meshes")]
    NotAMesh {
        /// The file.
        path: PathBuf,
        /// `cloud` or `range_image`.
        kind: String,
    },
    /// Neither an existing file nor a built-in part.
    #[error("{name:?} is neither an existing file nor a built-in part (parts: {})", known.join(", "))]
    UnknownPart {
        /// What was given.
        name: String,
        /// The built-in part names.
        known: Vec<String>,
    },
    /// The built-in part failed to build.
    #[error("part {name}: {source}")]
    Part {
        /// The part name.
        name: String,
        /// The simulator's error.
        #[source]
        source: marr_sim::analytic::SimError,
    },
    /// Views were asked for but none of them gave features.
    #[error("{what}: none of the {views} rendered views gave COSMOS features (first reason: {reason}); check the unit (--unit) or add it with --views 0")]
    NoUsableViews {
        /// The file or part.
        what: String,
        /// Views rendered.
        views: usize,
        /// Why the first failed.
        reason: String,
    },
    /// The mesh has non-finite vertices.
    #[error("{what}: vertex {index} is not finite ({value})")]
    NonFiniteVertex {
        /// The file or part.
        what: String,
        /// The vertex index.
        index: usize,
        /// Its coordinates.
        value: String,
    },
    /// The mesh has no triangle.
    #[error("{what}: the mesh has no triangle")]
    EmptyMesh {
        /// The file or part.
        what: String,
    },
    /// Any other model-loading error.
    #[error(transparent)]
    Model(crate::pipelines::model::ModelError),
}

/// A representation [`add_part_or_file`] can compute.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RepresentationKind {
    /// `curvature`: summary of the per-vertex Meyer et al. curvature.
    Curvature,
    /// `egi`: the multi-resolution extended Gaussian image.
    Egi,
    /// `edges`: polyhedral edges by dihedral angle.
    Edges,
    /// `gcyl`: the generalized cylinder by iterative splitting.
    Gcyl,
    /// `parts`: the part decomposition graph.
    Parts,
    /// `egi-parts`: one EGI per decomposed part (needs `parts`).
    EgiParts,
}

impl RepresentationKind {
    /// Every kind, in the order they are computed and stored.
    pub const ALL: [RepresentationKind; 6] = [
        RepresentationKind::Curvature,
        RepresentationKind::Egi,
        RepresentationKind::Edges,
        RepresentationKind::Gcyl,
        RepresentationKind::Parts,
        RepresentationKind::EgiParts,
    ];

    /// The stored kind string.
    pub fn name(self) -> &'static str {
        match self {
            RepresentationKind::Curvature => "curvature",
            RepresentationKind::Egi => "egi",
            RepresentationKind::Edges => "edges",
            RepresentationKind::Gcyl => "gcyl",
            RepresentationKind::Parts => "parts",
            RepresentationKind::EgiParts => "egi-parts",
        }
    }
}

/// Parameters of [`add_part_or_file`].
#[derive(Debug, Clone, PartialEq)]
pub struct DbAddParams {
    /// Object name; default: the part name, or the file name without its extension.
    pub name: Option<String>,
    /// Unit of a CAD file's coordinates for formats without one (default metres).
    pub unit: Option<LengthUnit>,
    /// Representations to compute (default: all).
    pub representations: Vec<RepresentationKind>,
    /// EGI parameters (default level 3, 1280 cells).
    pub egi: EgiParams,
    /// Edge parameters (default 30 degrees).
    pub edges: EdgeParams,
    /// Generalized-cylinder parameters.
    pub gcyl: GcParams,
    /// Decomposition parameters.
    pub decompose: DecomposeParams,
    /// Bounds of the `egi-parts` representation: at most 64 part EGIs, none for parts under
    /// 0.1 % of the area (what is left out is said in [`DbAddReport::warnings`]).
    pub part_egi_limits: PartEgiLimits,
    /// Views rendered on the viewing sphere and stored with their COSMOS features for
    /// recognition (default 320, as seed 001; see `marr_sim::view_sphere` for the sensor:
    /// a 224 x 224 pinhole at 3 bounding radii whose bounding sphere spans 200 px, 0.2 mm
    /// range noise). 0 stores none (the object cannot then be recognised).
    pub views: usize,
    /// View features of the stored views.
    pub cosmos: marr_represent::cosmos::CosmosParams,
}

impl Default for DbAddParams {
    fn default() -> Self {
        Self {
            name: None,
            unit: None,
            representations: RepresentationKind::ALL.to_vec(),
            egi: EgiParams::default(),
            edges: EdgeParams::default(),
            gcyl: GcParams::default(),
            decompose: DecomposeParams::default(),
            part_egi_limits: PartEgiLimits::default(),
            views: 320,
            cosmos: Default::default(),
        }
    }
}

/// One stored representation in a [`DbAddReport`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StoredRepresentation {
    /// Kind.
    pub kind: String,
    /// Stored payload (bytes).
    pub bytes: usize,
    /// Time to compute it (seconds).
    pub seconds: f64,
}

/// A representation that did not apply, with the reason.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SkippedRepresentation {
    /// Kind.
    pub kind: String,
    /// The representation's error message.
    pub reason: String,
}

/// What [`add_part_or_file`] stored (JSON of `marr db add --json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DbAddReport {
    /// The database file.
    pub db_path: PathBuf,
    /// Row id of the new object.
    pub object_id: ObjectId,
    /// Its name.
    pub name: String,
    /// `part` or `cad-file`.
    pub kind: String,
    /// Vertices of the mesh.
    pub vertex_count: usize,
    /// Triangles of the mesh.
    pub triangle_count: usize,
    /// Stored representations, in order.
    pub representations: Vec<StoredRepresentation>,
    /// Representations that did not apply.
    pub skipped: Vec<SkippedRepresentation>,
    /// Other objects with the same file content (SHA-256), if any.
    pub same_content_as: Vec<String>,
    /// Views stored with their COSMOS features (in the object's transaction).
    pub views: usize,
    /// View clusters stored (complete link on the spectrum moments, cut at 0.1).
    pub view_clusters: usize,
    /// Rendered views dropped because their features could not be computed, with the reason
    /// (edge-on views of thin parts, say).
    pub views_dropped: Vec<String>,
    /// Seconds spent rendering the views and computing their features.
    pub views_seconds: f64,
    /// Warnings (a unit that makes the object metres wide or micrometres small, ...).
    pub warnings: Vec<String>,
    /// Wall time of the whole add (seconds).
    pub seconds: f64,
}

/// What [`remove`] did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DbRemoveReport {
    /// The name removed.
    pub name: String,
    /// Representations removed with it.
    pub representations: usize,
    /// Views removed with it.
    pub views: usize,
}

/// A loaded model: its mesh, source and default name.
struct Model {
    mesh: TriangleMesh,
    source: ObjectSource,
    unit: String,
    default_name: String,
}

fn load_model(
    name_or_path: &std::ffi::OsStr,
    params: &DbAddParams,
) -> Result<Model, DbPipelineError> {
    use crate::pipelines::model::{self, ModelError, ModelSource};
    let loaded = model::load_model(name_or_path, params.unit).map_err(|e| match e {
        ModelError::Io(e) => DbPipelineError::Io(e),
        ModelError::NotAMesh { path, kind } => DbPipelineError::NotAMesh { path, kind },
        ModelError::UnknownPart { name, known } => DbPipelineError::UnknownPart { name, known },
        ModelError::Part { name, source } => DbPipelineError::Part { name, source },
        e => DbPipelineError::Model(e),
    })?;
    let source = match &loaded.source {
        ModelSource::File {
            path,
            format,
            sha256,
            size_bytes,
        } => ObjectSource::CadFile {
            path: std::fs::canonicalize(path)
                .unwrap_or_else(|_| path.clone())
                .display()
                .to_string(),
            sha256: sha256.clone(),
            size_bytes: *size_bytes,
            format: format.clone(),
        },
        ModelSource::Part { name } => {
            let spec = marr_sim::parts::by_name(name);
            ObjectSource::Part {
                part: name.clone(),
                params: serde_json::json!({
                    "library_defaults": true,
                    "spec": spec.as_ref().and_then(|s| serde_json::to_value(s).ok()),
                    "surfaces": loaded.part_surfaces.len(),
                }),
            }
        }
    };
    Ok(Model {
        unit: loaded.unit.name().to_string(),
        default_name: loaded.name.clone(),
        mesh: loaded.mesh,
        source,
    })
}

/// Summary statistics of finite values.
fn stats(values: impl Iterator<Item = f64>) -> serde_json::Value {
    let mut v: Vec<f64> = values.filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return serde_json::json!({"count": 0});
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let mean = v.iter().sum::<f64>() / n as f64;
    serde_json::json!({
        "count": n,
        "min": v[0],
        "p05": v[n / 20],
        "median": v[n / 2],
        "p95": v[(n * 19) / 20],
        "max": v[n - 1],
        "mean": mean,
    })
}

/// The `curvature` representation: Meyer et al. per-vertex curvature summarised (1/m, 1/m^2).
fn curvature_summary(mesh: &TriangleMesh) -> serde_json::Value {
    let c = marr_features::curvature::mesh::curvature_mesh(mesh);
    let f = &c.field;
    // Gauss-Bonnet: the angle deficits of a closed mesh sum to 2 pi chi.
    let total_deficit: f64 = c.angle_deficit.iter().filter(|x| x.is_finite()).sum();
    let boundary = c.angle_deficit.iter().filter(|x| !x.is_finite()).count();
    serde_json::json!({
        "method": "meyer-2003 cotangent H, angle-deficit K",
        "vertices": mesh.vertices.len(),
        "boundary_or_undefined_vertices": boundary,
        "mean_curvature_per_m": stats(f.mean.iter().copied()),
        "gaussian_curvature_per_m2": stats(f.gaussian.iter().copied()),
        "k1_per_m": stats(f.k1.iter().copied()),
        "k2_per_m": stats(f.k2.iter().copied()),
        "total_angle_deficit_rad": total_deficit,
        "euler_characteristic_estimate": total_deficit / std::f64::consts::TAU,
    })
}

fn to_json<T: Serialize>(v: &T) -> Result<serde_json::Value, String> {
    serde_json::to_value(v).map_err(|e| format!("serialising: {e}"))
}

/// Computes the requested representations; returns (stored with their seconds, skipped);
/// what a representation left out goes to `warnings`.
fn compute_representations(
    mesh: &TriangleMesh,
    params: &DbAddParams,
    warnings: &mut Vec<String>,
) -> (Vec<(NewRepresentation, f64)>, Vec<SkippedRepresentation>) {
    let mut out = Vec::new();
    let mut skipped = Vec::new();
    let mut part_labels: Option<Vec<u32>> = None;
    for kind in RepresentationKind::ALL {
        if !params.representations.contains(&kind) {
            continue;
        }
        let t = Instant::now();
        let result: Result<(serde_json::Value, serde_json::Value), String> = match kind {
            RepresentationKind::Curvature => Ok((
                serde_json::json!({"estimator": "meyer-2003"}),
                curvature_summary(mesh),
            )),
            RepresentationKind::Egi => ExtendedGaussianImage::from_mesh(mesh, &params.egi)
                .map_err(|e| e.to_string())
                .and_then(|egi| Ok((to_json(&params.egi)?, to_json(&egi)?))),
            RepresentationKind::Edges => detect_edges(mesh, &params.edges)
                .map_err(|e| e.to_string())
                .and_then(|e| Ok((to_json(&params.edges)?, to_json(&e)?))),
            RepresentationKind::Gcyl => generalized_cylinder(mesh, &params.gcyl)
                .map_err(|e| e.to_string())
                .and_then(|g| Ok((to_json(&params.gcyl)?, to_json(&g)?))),
            RepresentationKind::Parts => decompose_mesh(mesh, &params.decompose)
                .map_err(|e| e.to_string())
                .and_then(|g| {
                    part_labels = Some(g.labels.clone());
                    Ok((to_json(&params.decompose)?, to_json(&g)?))
                }),
            RepresentationKind::EgiParts => match &part_labels {
                None => Err("needs the `parts` decomposition, which was not computed".into()),
                Some(labels) => {
                    let mut labelled = mesh.clone();
                    labelled.face_labels = Some(labels.clone());
                    egi_per_label_bounded(&labelled, &params.egi, &params.part_egi_limits)
                        .map_err(|e| e.to_string())
                        .and_then(|p| {
                            let left_out = p.skipped_small + p.skipped_over_cap;
                            if left_out > 0 {
                                warnings.push(format!(
                                    "egi-parts: {} of {} parts have an EGI; {} smaller than \
                                     {:.1} % of the area and {} beyond the cap of {} left \
                                     out ({:.2} % of the area)",
                                    p.parts.len(),
                                    p.total_parts,
                                    p.skipped_small,
                                    100.0 * params.part_egi_limits.min_area_rel,
                                    p.skipped_over_cap,
                                    params.part_egi_limits.max_parts,
                                    100.0 * p.skipped_area_rel
                                ));
                            }
                            Ok((
                                serde_json::json!({
                                    "egi": to_json(&params.egi)?,
                                    "labels": "parts",
                                    "limits": to_json(&params.part_egi_limits)?,
                                    "total_parts": p.total_parts,
                                    "skipped_small": p.skipped_small,
                                    "skipped_over_cap": p.skipped_over_cap,
                                }),
                                to_json(&p.parts)?,
                            ))
                        })
                }
            },
        };
        match result {
            Ok((p, data)) => out.push((
                NewRepresentation {
                    kind: kind.name().into(),
                    params: p,
                    data: RepresentationData::Json(data),
                },
                t.elapsed().as_secs_f64(),
            )),
            Err(reason) => skipped.push(SkippedRepresentation {
                kind: kind.name().into(),
                reason,
            }),
        }
    }
    (out, skipped)
}

/// Adds a CAD file (any mesh format `marr_io` reads) or a built-in part (by name, see
/// `marr_sim::parts::names`) with its representations to the database at `db_path`
/// (created if missing), in one transaction.
///
/// # Errors
/// [`DbPipelineError::UnknownPart`], [`DbPipelineError::Io`], [`DbPipelineError::NotAMesh`],
/// [`DbPipelineError::EmptyMesh`], and [`DbPipelineError::Db`] (`NameExists` when the name
/// is taken; the database is unchanged on every error).
pub fn add_part_or_file<S: AsRef<std::ffi::OsStr> + ?Sized>(
    db_path: &Path,
    name_or_path: &S,
    params: &DbAddParams,
) -> Result<DbAddReport, DbPipelineError> {
    let start = Instant::now();
    let raw = name_or_path.as_ref();
    let model = load_model(raw, params)?;
    let lossy = raw.to_string_lossy();
    let name_or_path: &str = &lossy;
    if model.mesh.faces.is_empty() {
        return Err(DbPipelineError::EmptyMesh {
            what: name_or_path.to_string(),
        });
    }
    if let Some((index, v)) = model
        .mesh
        .vertices
        .iter()
        .enumerate()
        .find(|(_, v)| !v.coords.iter().all(|c| c.is_finite()))
    {
        return Err(DbPipelineError::NonFiniteVertex {
            what: name_or_path.to_string(),
            index,
            value: format!("{:?}", v.coords.as_slice()),
        });
    }
    let warnings = size_warnings(&model.mesh, &model.unit);
    let name = params
        .name
        .clone()
        .unwrap_or_else(|| model.default_name.clone());
    // Open before the (slow) representations so a bad --db or a taken name fails fast.
    let mut db = ModelDb::open(db_path)?;
    if db.get(&name)?.is_some() {
        return Err(DbError::NameExists { name }.into());
    }
    let same_content_as = match model.source.sha256() {
        Some(sha) => db
            .find_by_sha256(sha)?
            .into_iter()
            .map(|s| s.name)
            .collect(),
        None => Vec::new(),
    };
    let mut warnings = warnings;
    let (reps, skipped) = compute_representations(&model.mesh, params, &mut warnings);
    let stored: Vec<StoredRepresentation> = reps
        .iter()
        .map(|(r, s)| StoredRepresentation {
            kind: r.kind.clone(),
            bytes: r.data.stored_bytes(),
            seconds: *s,
        })
        .collect();
    let reps: Vec<NewRepresentation> = reps.into_iter().map(|(r, _)| r).collect();
    let t_views = Instant::now();
    let (views, entries) = if params.views > 0 {
        let vs = render_view_sphere(
            &model.mesh,
            &ViewSphereParams {
                views: params.views,
                ..Default::default()
            },
        )
        .map_err(|e| DbPipelineError::Views(e.to_string()))?;
        let imgs: Vec<&marr_geom::RangeImage> = vs.iter().map(|(i, _)| i).collect();
        let e = view_entries(&imgs, &params.cosmos, CLUSTER_CUT);
        if e.kept.is_empty() {
            return Err(DbPipelineError::NoUsableViews {
                what: name_or_path.to_string(),
                views: vs.len(),
                reason: e.dropped.first().map(|d| d.1.clone()).unwrap_or_default(),
            });
        }
        (vs, Some(e))
    } else {
        (Vec::new(), None)
    };
    let new_views: Vec<marr_recognize::db::NewView<'_>> = entries
        .iter()
        .flat_map(|e| e.kept.iter())
        .map(|&k| marr_recognize::db::NewView {
            image: &views[k].0,
            noise: serde_json::json!({"model": "gaussian", "gaussian_sigma_m": ViewSphereParams::default().noise_sigma_m}),
            seed: views[k].1,
            encoding: Default::default(),
        })
        .collect();
    let views_seconds = t_views.elapsed().as_secs_f64();
    let (object_id, _) = db.add_object_with_views(
        &NewObject {
            name: name.clone(),
            source: model.source.clone(),
            source_unit: model.unit.clone(),
            mesh: &model.mesh,
        },
        &reps,
        &new_views,
        entries.as_ref().map(|e| &e.cosmos),
    )?;
    Ok(DbAddReport {
        db_path: db_path.to_path_buf(),
        object_id,
        views: new_views.len(),
        view_clusters: entries
            .as_ref()
            .map(|e| e.cosmos.clusters.len())
            .unwrap_or(0),
        views_dropped: entries
            .as_ref()
            .map(|e| {
                e.dropped
                    .iter()
                    .map(|(i, r)| format!("view {i}: {r}"))
                    .collect()
            })
            .unwrap_or_default(),
        views_seconds,
        warnings,
        name,
        kind: model.source.kind().as_str().into(),
        vertex_count: model.mesh.vertices.len(),
        triangle_count: model.mesh.faces.len(),
        representations: stored,
        skipped,
        same_content_as,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// Warnings for a model whose size suggests a wrong unit: over 5 m or under 1 mm across.
fn size_warnings(mesh: &TriangleMesh, unit: &str) -> Vec<String> {
    let Some(b) = mesh.bounding_box() else {
        return Vec::new();
    };
    let d = b.diagonal();
    if d > 5.0 {
        vec![format!(
            "the object is {d:.1} m across (read as {unit}); if the file is in mm or inches, pass --unit mm or --unit in"
        )]
    } else if d < 1e-3 {
        vec![format!(
            "the object is {:.1} um across (read as {unit}); if the file is in metres already, pass --unit m, else check the unit",
            d * 1e6
        )]
    } else {
        Vec::new()
    }
}

/// Every object in the database at `db_path`, by name.
///
/// # Errors
/// [`DbError::NoSuchFile`] when there is no database there, and the open errors.
pub fn list(db_path: &Path) -> Result<Vec<ObjectSummary>, DbPipelineError> {
    Ok(ModelDb::open_existing(db_path)?.list()?)
}

/// One object's record (source, counts, bounding box, representations, view count); the
/// JSON of `marr db show --json`.
///
/// # Errors
/// [`DbError::NoSuchObject`] when there is no such object, and the open errors.
pub fn show(db_path: &Path, name: &str) -> Result<ObjectRecord, DbPipelineError> {
    ModelDb::open_existing(db_path)?.get(name)?.ok_or_else(|| {
        DbError::NoSuchObject {
            what: format!("named {name:?}"),
        }
        .into()
    })
}

/// Removes an object with its representations and views.
///
/// # Errors
/// [`DbError::NoSuchObject`] when there is no such object, and the open errors.
pub fn remove(db_path: &Path, name: &str) -> Result<DbRemoveReport, DbPipelineError> {
    let mut db = ModelDb::open_existing(db_path)?;
    let rec = db.get(name)?.ok_or_else(|| DbError::NoSuchObject {
        what: format!("named {name:?}"),
    })?;
    db.remove(name)?;
    Ok(DbRemoveReport {
        name: name.to_string(),
        representations: rec.representations.len(),
        views: rec.view_count,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn add_show_list_remove_a_built_in_part_and_a_file() {
        let dir = std::env::temp_dir().join(format!("marr-db-pipeline-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let db = dir.join("models.sqlite");
        let part = "cylinder";
        let few_views = DbAddParams {
            views: 8,
            ..Default::default()
        };
        let rep = add_part_or_file(&db, part, &few_views).unwrap();
        assert_eq!(rep.views, 8, "every view of a cylinder gives features");
        assert!(rep.view_clusters >= 1 && rep.warnings.is_empty(), "{rep:?}");
        eprintln!(
            "{part}: {} triangles, stored {:?}, skipped {:?}",
            rep.triangle_count,
            rep.representations
                .iter()
                .map(|r| (r.kind.as_str(), r.bytes))
                .collect::<Vec<_>>(),
            rep.skipped
        );
        assert_eq!(rep.kind, "part");
        assert!(rep.triangle_count > 0);
        let kinds: Vec<&str> = rep
            .representations
            .iter()
            .map(|r| r.kind.as_str())
            .collect();
        assert!(
            kinds.contains(&"curvature") && kinds.contains(&"egi") && kinds.contains(&"edges"),
            "stored {kinds:?}, skipped {:?}",
            rep.skipped
        );
        assert_eq!(
            kinds.len() + rep.skipped.len(),
            RepresentationKind::ALL.len(),
            "every kind is stored or skipped with a reason"
        );
        let rec = show(&db, part).unwrap();
        assert_eq!(rec.triangle_count, rep.triangle_count);
        assert_eq!(rec.representations.len(), kinds.len());
        // The stored EGI's total mass is the surface area of the mesh.
        let mdb = ModelDb::open_existing(&db).unwrap();
        let egi = &mdb.representations(rec.id, Some("egi")).unwrap()[0];
        let RepresentationData::Json(j) = &egi.data else {
            panic!("egi stored as JSON")
        };
        let egi: ExtendedGaussianImage = serde_json::from_value(j.clone()).unwrap();
        assert!(
            (egi.total_mass() - rec.surface_area_m2).abs() < 1e-12 * rec.surface_area_m2.max(1.0),
            "EGI mass {} vs area {}",
            egi.total_mass(),
            rec.surface_area_m2
        );
        drop(mdb);
        // Same name again: typed error, database unchanged.
        let err = add_part_or_file(&db, part, &few_views).unwrap_err();
        assert!(
            matches!(err, DbPipelineError::Db(DbError::NameExists { .. })),
            "{err}"
        );
        // A CAD file (STL written here), added twice under two names: found by content.
        let stl = dir.join("tri.stl");
        std::fs::write(
            &stl,
            "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid t\n",
        )
        .unwrap();
        // One 1 mm triangle: its views give no features; a typed error, nothing stored.
        let err = add_part_or_file(
            &db,
            stl.to_str().unwrap(),
            &DbAddParams {
                unit: Some(LengthUnit::Millimetre),
                views: 4,
                ..Default::default()
            },
        )
        .unwrap_err();
        assert!(
            matches!(err, DbPipelineError::NoUsableViews { .. }),
            "{err}"
        );
        assert!(show(&db, "tri").is_err(), "nothing half written");
        let only_curv = DbAddParams {
            unit: Some(LengthUnit::Millimetre),
            representations: vec![RepresentationKind::Curvature],
            views: 0,
            ..Default::default()
        };
        let a = add_part_or_file(&db, stl.to_str().unwrap(), &only_curv).unwrap();
        assert_eq!((a.name.as_str(), a.kind.as_str()), ("tri", "cad-file"));
        let b = add_part_or_file(
            &db,
            stl.to_str().unwrap(),
            &DbAddParams {
                name: Some("tri-again".into()),
                ..only_curv.clone()
            },
        )
        .unwrap();
        assert_eq!(b.same_content_as, ["tri"]);
        let rec = show(&db, "tri").unwrap();
        assert_eq!(rec.source_unit, "mm");
        let bb = rec.bounding_box.unwrap();
        assert!((bb.max.x - 1e-3).abs() < 1e-15, "1 mm -> 0.001 m: {bb:?}");
        assert_eq!(
            list(&db)
                .unwrap()
                .iter()
                .map(|s| s.name.as_str())
                .collect::<Vec<_>>(),
            [part, "tri", "tri-again"]
        );
        let r = remove(&db, part).unwrap();
        assert_eq!(r.representations, kinds.len());
        assert!(matches!(
            remove(&db, part).unwrap_err(),
            DbPipelineError::Db(DbError::NoSuchObject { .. })
        ));
        assert!(matches!(
            add_part_or_file(&db, "no-such-part", &DbAddParams::default()).unwrap_err(),
            DbPipelineError::UnknownPart { .. }
        ));
        assert!(matches!(
            list(&dir.join("absent.sqlite")).unwrap_err(),
            DbPipelineError::Db(DbError::NoSuchFile { .. })
        ));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn real_cad_file_featuretype_stl_in_inches() {
        let Some(stl) = marr_testkit::data_path("trimesh-cad-parts/featuretype.STL") else {
            return; // loud skip printed by data_path
        };
        let dir = std::env::temp_dir().join(format!("marr-db-featuretype-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let db = dir.join("models.sqlite");
        let params = DbAddParams {
            unit: Some(LengthUnit::Inch),
            ..Default::default()
        };
        let rep = add_part_or_file(&db, stl.to_str().unwrap(), &params).unwrap();
        eprintln!(
            "featuretype: {} triangles in {:.2} s, stored {:?}, skipped {:?}",
            rep.triangle_count,
            rep.seconds,
            rep.representations
                .iter()
                .map(|r| (r.kind.as_str(), r.bytes, r.seconds))
                .collect::<Vec<_>>(),
            rep.skipped
        );
        // PROVENANCE.md: 3,476 triangles, extent 5 x 2.5 x 1.375 (inches).
        assert_eq!(rep.triangle_count, 3476);
        let rec = show(&db, "featuretype").unwrap();
        let ObjectSource::CadFile {
            sha256,
            format,
            size_bytes,
            ..
        } = &rec.source
        else {
            panic!("cad-file source expected: {:?}", rec.source)
        };
        // SHA256SUMS of the data folder.
        assert_eq!(
            sha256,
            "c9946c4bb8034cd43522526a2f325200e2d2322a0c7258f848a81f00e418dab3"
        );
        assert_eq!((format.as_str(), *size_bytes), ("stl", 173_884));
        assert_eq!(rec.source_unit, "in");
        let e = rec.bounding_box.unwrap().extent();
        let mut ext = [e.x, e.y, e.z];
        ext.sort_by(f64::total_cmp);
        for (got, inches) in ext.iter().zip([1.375, 2.5, 5.0]) {
            assert!(
                (got - inches * 0.0254).abs() < 1e-6,
                "extent {got} m vs {inches} in (PROVENANCE.md), 1 um"
            );
        }
        assert!(rec.representations.iter().any(|r| r.kind == "egi"));
        assert!(rec.representations.iter().any(|r| r.kind == "edges"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
