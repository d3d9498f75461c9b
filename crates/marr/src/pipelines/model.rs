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

/// Loads `name_or_path`: an existing file is read as a mesh (in `unit`, default metres);
/// otherwise the name is looked up in the built-in part library.
///
/// # Errors
/// [`ModelError`] naming the file or the unknown part.
pub fn load_model(name_or_path: &str, unit: Option<LengthUnit>) -> Result<LoadedModel, ModelError> {
    let path = Path::new(name_or_path);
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
    match marr_sim::parts::by_name(name_or_path) {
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
