//! Loading a CAD model by file path or built-in part name, shared by `marr represent`,
//! `marr scan` and `marr db add`.

use marr_geom::TriangleMesh;
use marr_io::{Geometry, IoError, LengthUnit, ReadOptions};
use std::path::{Path, PathBuf};

/// Where a loaded model came from.
#[derive(Debug, Clone, PartialEq)]
pub enum ModelSource {
    /// A mesh file (OBJ, STL, PLY, OFF, ...).
    File {
        /// The path as given.
        path: PathBuf,
        /// Detected format name.
        format: String,
        /// SHA-256 of the file's bytes (hex).
        sha256: String,
        /// File size (bytes).
        size_bytes: u64,
    },
    /// A part of the built-in library (`marr_sim::parts`).
    Part {
        /// The library name.
        name: String,
    },
}

/// A model ready for the representations: a watertight-or-not mesh in metres.
#[derive(Debug, Clone)]
pub struct LoadedModel {
    /// The mesh (metres).
    pub mesh: TriangleMesh,
    /// Where it came from.
    pub source: ModelSource,
    /// A short name (file stem or part name).
    pub name: String,
    /// Ground-truth surfaces of a built-in part (empty for files).
    pub part_surfaces: Vec<marr_sim::parts::PartSurface>,
    /// Unit the file was read in (metres for parts).
    pub unit: LengthUnit,
    /// Vertices merged by the tolerance weld of a file mesh that was not watertight as read
    /// (0 when none was needed or it did not help).
    pub welded_vertices: usize,
}

/// Relative weld tolerance for file meshes (times the bounding-box diagonal): STL files are
/// triangle soups whose exporters round shared corners differently; `featuretype.STL`
/// (`../shared/data/trimesh-cad-parts`) has 576 open edges welded exactly and none at
/// 1e-6 in, i.e. 1.7e-7 of its 0.15 m diagonal.
pub const WELD_TOLERANCE_REL: f64 = 1e-6;

/// Welds a mesh that is not watertight with [`WELD_TOLERANCE_REL`], keeping the result only
/// when it has fewer open edges; returns the number of vertices merged.
pub fn weld_if_open(mesh: &mut TriangleMesh) -> usize {
    let before = mesh.watertight_report();
    if before.watertight || mesh.faces.is_empty() {
        return 0;
    }
    let Some(diag) = mesh.bounding_box().map(|b| b.diagonal()) else {
        return 0;
    };
    let mut welded = mesh.clone();
    welded.weld(WELD_TOLERANCE_REL * diag);
    let after = welded.watertight_report();
    if after.boundary_edges + after.non_manifold_edges
        < before.boundary_edges + before.non_manifold_edges
    {
        let merged = mesh.vertices.len() - welded.vertices.len();
        *mesh = welded;
        merged
    } else {
        0
    }
}

/// Errors of [`load_model`].
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
    /// Reading the file failed.
    #[error(transparent)]
    Io(#[from] IoError),
    /// The file holds a cloud or range image, not a mesh.
    #[error("{}: holds a {kind}, expected a mesh (OBJ, STL, PLY with faces, OFF)", path.display())]
    NotAMesh {
        /// The file.
        path: PathBuf,
        /// What it holds.
        kind: String,
    },
    /// Labelling the mesh by its CAD B-rep failed.
    #[error("{}: {reason}", path.display())]
    Labels {
        /// The B-rep file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// Neither a file nor a known part.
    #[error("{name:?} is neither a file nor a built-in part (parts: {})", known.join(", "))]
    UnknownPart {
        /// What was asked for.
        name: String,
        /// The library's names.
        known: Vec<String>,
    },
    /// Building a part failed.
    #[error("building part {name}: {source}")]
    Part {
        /// The part name.
        name: String,
        /// The cause.
        #[source]
        source: marr_sim::analytic::SimError,
    },
}

/// How well a mesh's triangles were labelled by the surfaces of its CAD B-rep
/// ([`label_by_cad_file`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CadLabelSummary {
    /// The B-rep file.
    pub file: String,
    /// `step` or `abc-yaml`.
    pub kind: &'static str,
    /// Surfaces read from it.
    pub surfaces: usize,
    /// Surfaces that label at least one triangle.
    pub surfaces_used: usize,
    /// Share of triangles whose residual is within the labelling tolerance.
    pub fraction_within_tolerance: f64,
    /// Labelling tolerance (metres).
    pub tolerance_m: f64,
    /// Largest triangle residual (metres).
    pub max_residual_m: f64,
}

/// Labels every triangle of `model.mesh` with the B-rep face (STEP) or surface (ABC
/// features YAML) it lies on, so that `marr scan` writes per-surface ground truth for a real
/// CAD mesh instead of per-triangle labels (`marr_sim::cad_labels`). Surface `k` (1-based,
/// file order) becomes label `k`.
///
/// STEP files carry their unit (the reader returns metres); an ABC YAML is in the mesh
/// file's own unit, so it is matched against the mesh as read before `--unit` scaling.
/// The tolerance is 0.05 mm: `featuretype.STL`'s corners lie within 0.0061 mm of its STEP
/// B-rep but its chord triangles on the fillets sit up to 0.043 mm inside (measured, see
/// `marr-sim/tests/cad_labels_real.rs`).
///
/// # Errors
/// [`ModelError::Labels`] when the file cannot be read, holds no usable surface, or fits
/// fewer than half of the triangles (wrong file or wrong `--unit`).
pub fn label_by_cad_file(
    model: &mut LoadedModel,
    brep: &Path,
) -> Result<CadLabelSummary, ModelError> {
    use marr_sim::cad_labels::{
        label_mesh_by_surfaces, surfaces_from_abc, surfaces_from_step, LabelParams,
    };
    let bad = |reason: String| ModelError::Labels {
        path: brep.to_path_buf(),
        reason,
    };
    let ext = brep
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let tolerance_m = 5e-5;
    let (kind, surfaces, scale) = match ext.as_str() {
        "step" | "stp" => {
            let m = marr_io::step::read_step_path(brep).map_err(|e| bad(e.to_string()))?;
            let params = LabelParams {
                tolerance: tolerance_m,
                ..Default::default()
            };
            ("step", surfaces_from_step(&m, &params).0, 1.0)
        }
        "yml" | "yaml" => {
            let f = marr_io::abc::read_features_path(brep).map_err(|e| bad(e.to_string()))?;
            ("abc-yaml", surfaces_from_abc(&f), model.unit.metres())
        }
        _ => {
            return Err(bad(
                "expected a STEP B-rep (.step/.stp) or an ABC features file (.yml)".into(),
            ))
        }
    };
    if surfaces.is_empty() {
        return Err(bad(
            "holds no plane, cylinder, cone, sphere or B-spline surface the labeller uses".into(),
        ));
    }
    // Match in the surfaces' unit (metres for STEP, the file unit for ABC).
    let mut mesh = model.mesh.clone();
    if scale != 1.0 {
        for v in &mut mesh.vertices {
            v.coords /= scale;
        }
    }
    let params = LabelParams {
        tolerance: tolerance_m / scale,
        ..Default::default()
    };
    let r = label_mesh_by_surfaces(&mesh, &surfaces, &params).map_err(|e| bad(e.to_string()))?;
    let frac = r.fraction_within_tolerance();
    if frac < 0.5 {
        return Err(bad(format!(
            "only {:.1} % of the mesh's triangles lie within {} mm of its surfaces: is it \
             the B-rep of this mesh, and is --unit right?",
            100.0 * frac,
            tolerance_m * 1e3
        )));
    }
    model.mesh.face_labels = Some(r.labels.clone());
    Ok(CadLabelSummary {
        file: brep.display().to_string(),
        kind,
        surfaces: surfaces.len(),
        surfaces_used: r.counts.iter().filter(|c| **c > 0).count(),
        fraction_within_tolerance: frac,
        tolerance_m,
        max_residual_m: r.max_residual * scale,
    })
}

/// Loads `name_or_path`: an existing file (any file name, UTF-8 or not) is read as a mesh
/// (in `unit`, default metres); otherwise the name is looked up in the built-in part
/// library.
///
/// # Errors
/// [`ModelError`] naming the file or the unknown part.
pub fn load_model<S: AsRef<std::ffi::OsStr> + ?Sized>(
    name_or_path: &S,
    unit: Option<LengthUnit>,
) -> Result<LoadedModel, ModelError> {
    let raw = name_or_path.as_ref();
    let path = Path::new(raw);
    // File names need not be UTF-8; part names are.
    let lossy = raw.to_string_lossy();
    let name_or_path: &str = &lossy;
    if path.exists() {
        if path.is_dir() {
            return Err(IoError::IsDirectory {
                path: path.to_path_buf(),
            }
            .into());
        }
        let bytes = std::fs::read(path).map_err(|source| IoError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let opts = ReadOptions {
            unit,
            ..Default::default()
        };
        let doc = marr_io::read_bytes(&bytes, path, &opts)?;
        let format = doc.meta.format.map_or("unknown", |f| f.name()).to_string();
        let mut mesh = match doc.geometry {
            Geometry::Mesh(m) => m,
            other => {
                return Err(ModelError::NotAMesh {
                    path: path.to_path_buf(),
                    kind: other.kind().replace('_', " "),
                })
            }
        };
        let name = path.file_stem().map_or_else(
            || name_or_path.to_string(),
            |s| s.to_string_lossy().into_owned(),
        );
        let welded_vertices = weld_if_open(&mut mesh);
        return Ok(LoadedModel {
            mesh,
            source: ModelSource::File {
                path: path.to_path_buf(),
                format,
                sha256: marr_recognize::db::sha256_hex(&bytes),
                size_bytes: bytes.len() as u64,
            },
            name,
            part_surfaces: Vec::new(),
            unit: unit.unwrap_or_default(),
            welded_vertices,
        });
    }
    match raw.to_str().and_then(marr_sim::parts::by_name) {
        Some(spec) => {
            let part = spec.build().map_err(|source| ModelError::Part {
                name: name_or_path.to_string(),
                source,
            })?;
            Ok(LoadedModel {
                mesh: part.mesh,
                source: ModelSource::Part {
                    name: name_or_path.to_string(),
                },
                name: name_or_path.to_string(),
                part_surfaces: part.surfaces,
                unit: LengthUnit::Metre,
                welded_vertices: 0,
            })
        }
        None => Err(ModelError::UnknownPart {
            name: name_or_path.to_string(),
            known: marr_sim::parts::names()
                .into_iter()
                .map(String::from)
                .collect(),
        }),
    }
}
