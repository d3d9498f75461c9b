//! The model database: objects (CAD source + mesh), their representations and simulated
//! views, behind the [`ModelStore`] trait, with SQLite ([`ModelDb`], through `rusqlite` with
//! the bundled library) as the embedded default.
//!
//! # Schema (version [`schema::LATEST_VERSION`])
//! - `objects`: one row per object — unique `name`, `kind` (`part` / `cad-file`), `source`
//!   (JSON [`ObjectSource`]: the part name and its parameters, or the CAD file's path,
//!   SHA-256, size and format), `source_unit` (the unit the file was read in; the stored mesh
//!   is always metres), `created` (UTC, ISO 8601), the bounding box, vertex / triangle counts,
//!   surface area, and the mesh itself as a compact versioned binary blob ([`blob`]; vertices
//!   `f64`, faces `u32`, optional face labels `u32` and vertex normals `f64`, bit-exact).
//!   From v2 also `source_sha256` (indexed) so a file already in the database is found by
//!   content ([`ModelStore::find_by_sha256`]).
//! - `representations`: `(object_id, kind, params JSON, data JSON or blob, created)`. Kinds are
//!   free strings (`egi`, `gcyl`, `edges`, `parts`, `samples`, `curvature`, ...): the
//!   database stores what `marr-represent` serialises, without depending on its types.
//! - `views`: simulated range images of an object — `world_from_sensor` (4x4 row-major JSON),
//!   the sensor model (JSON of `marr_geom::SensorModel`), noise parameters (JSON), seed, size,
//!   valid-pixel count and the image as a compact blob ([`blob`]: a validity bitmask, the
//!   values of the valid pixels only — `f32` depth along the ray by default, or `f32` / `f64`
//!   xyz — and run-length coded labels). Indexed by object.
//! - `view_features` (v3): per view its COSMOS representation — the 10 shape-spectrum
//!   moments (JSON array), the whole `marr_represent::cosmos::CosmosView` (JSON) and its
//!   cluster index; `view_clusters` (v3): per object and cluster the moment centroid, the size
//!   and the parameters. Both cascade with their object and view.
//! - `schema_migrations`: a log of the applied migrations; `PRAGMA user_version` holds the
//!   version and `PRAGMA application_id` marks the file as a marr database.
//!
//! # Safety
//! Foreign keys are on with `ON DELETE CASCADE` (removing an object removes its
//! representations and views); the journal is WAL with `synchronous = FULL` by default;
//! every write is one `BEGIN IMMEDIATE` transaction, so a process killed mid-write leaves
//! the previous committed state (tested by killing a writer with SIGKILL). Opening refuses,
//! without writing a byte: a file that is not SQLite, a SQLite file of another application,
//! a schema newer than this build.
//!
//! Written by hand: only the blob codecs (no crate stores a `TriangleMesh` / `RangeImage`
//! compactly and bit-exactly); SQLite does the rest.

pub mod blob;
pub mod schema;
mod sqlite;

pub use sqlite::{DbStats, ModelDb, OpenMode, OpenOptions, Synchronous};

use marr_geom::{Aabb, Isometry3, RangeImage, SensorModel, TriangleMesh};
use serde::{Deserialize, Serialize};
use sha2::Digest;
use std::path::PathBuf;

/// Errors of the model database.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DbError {
    /// An object of this name is already stored.
    #[error("an object named {name:?} already exists in the model database")]
    NameExists {
        /// The name.
        name: String,
    },
    /// No object with this name or id.
    #[error("no object {what} in the model database")]
    NoSuchObject {
        /// `"named X"` or `"with id N"`.
        what: String,
    },
    /// The database file does not exist (and the open mode does not create one).
    #[error("{path}: no such model database")]
    NoSuchFile {
        /// The path.
        path: PathBuf,
    },
    /// The file's schema is newer than this build understands; it is left untouched.
    #[error("{path}: model database schema version {found} is newer than this build supports ({supported}); upgrade marr")]
    SchemaTooNew {
        /// The path.
        path: PathBuf,
        /// `PRAGMA user_version` of the file.
        found: u32,
        /// The latest version this build knows.
        supported: u32,
    },
    /// The file is not a SQLite database; it is left untouched.
    #[error("{path}: not a model database ({reason}); the file was not modified")]
    NotADatabase {
        /// The path.
        path: PathBuf,
        /// What was found instead.
        reason: String,
    },
    /// A SQLite database that belongs to another application; it is left untouched.
    #[error("{path}: a SQLite database of another application (application_id {application_id:#010x}, user_version {user_version}); the file was not modified")]
    ForeignDatabase {
        /// The path.
        path: PathBuf,
        /// Its `PRAGMA application_id`.
        application_id: u32,
        /// Its `PRAGMA user_version`.
        user_version: u32,
    },
    /// SQLite reports the file as corrupt (or a row violates the schema's invariants).
    #[error("{path}: corrupt model database: {detail}")]
    Corrupt {
        /// The path.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// A stored blob does not decode.
    #[error("corrupt {what} blob at byte {offset}: {detail}")]
    BadBlob {
        /// `mesh` or `view`.
        what: &'static str,
        /// Byte offset in the blob.
        offset: usize,
        /// What was expected.
        detail: String,
    },
    /// The caller's input cannot be stored (empty name, invalid mesh, unencodable view).
    #[error("invalid input: {detail}")]
    InvalidInput {
        /// What is wrong.
        detail: String,
    },
    /// A file-system error.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// Any other SQLite error.
    #[error("{path}: SQLite: {source}")]
    Sqlite {
        /// The database path (`:memory:` for an in-memory database).
        path: PathBuf,
        /// The SQLite error.
        #[source]
        source: rusqlite::Error,
    },
}

/// Row id of an object.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct ObjectId(pub i64);

/// Row id of a representation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct RepresentationId(pub i64);

/// Row id of a view.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct ViewId(pub i64);

/// Where an object came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ObjectKind {
    /// A built-in parametric part (`marr_sim::parts`).
    Part,
    /// A CAD file (mesh or B-rep read by `marr-io`).
    CadFile,
}

impl ObjectKind {
    /// `part` or `cad-file` (the stored string).
    pub fn as_str(self) -> &'static str {
        match self {
            ObjectKind::Part => "part",
            ObjectKind::CadFile => "cad-file",
        }
    }

    /// Parses [`ObjectKind::as_str`].
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "part" => Some(ObjectKind::Part),
            "cad-file" => Some(ObjectKind::CadFile),
            _ => None,
        }
    }
}

/// The CAD source of an object (stored as JSON, tagged by `kind`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum ObjectSource {
    /// A built-in part and the parameters it was built with.
    Part {
        /// The part's name in the library.
        part: String,
        /// Its parameters (the part's parameter struct as JSON).
        params: serde_json::Value,
    },
    /// A CAD file.
    CadFile {
        /// The path as given (absolute when the pipeline could canonicalise it).
        path: String,
        /// SHA-256 of the file's bytes, lower-case hex.
        sha256: String,
        /// File size (bytes).
        size_bytes: u64,
        /// Detected format (`ply`, `stl`, `obj`, `off`, ...).
        format: String,
    },
}

impl ObjectSource {
    /// The kind of the source.
    pub fn kind(&self) -> ObjectKind {
        match self {
            ObjectSource::Part { .. } => ObjectKind::Part,
            ObjectSource::CadFile { .. } => ObjectKind::CadFile,
        }
    }

    /// The file's SHA-256 for a CAD file.
    pub fn sha256(&self) -> Option<&str> {
        match self {
            ObjectSource::CadFile { sha256, .. } => Some(sha256),
            ObjectSource::Part { .. } => None,
        }
    }
}

/// Lower-case hex SHA-256 of `bytes` (the content key of a CAD file).
///
/// # Example
/// ```
/// assert_eq!(
///     marr_recognize::db::sha256_hex(b"abc"),
///     "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
/// );
/// ```
pub fn sha256_hex(bytes: &[u8]) -> String {
    let digest = sha2::Sha256::digest(bytes);
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// An object to insert.
#[derive(Debug, Clone)]
pub struct NewObject<'a> {
    /// Unique, non-empty name.
    pub name: String,
    /// The CAD source.
    pub source: ObjectSource,
    /// The unit the source was given in (`m`, `mm`, ...); the mesh itself is metres.
    pub source_unit: String,
    /// The mesh (metres); must pass `TriangleMesh::validate`.
    pub mesh: &'a TriangleMesh,
}

/// The payload of a representation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RepresentationData {
    /// Structured data (the representation's serde form).
    Json(serde_json::Value),
    /// Opaque bytes (a binary encoding chosen by the producer).
    Bytes(Vec<u8>),
}

impl RepresentationData {
    /// Size of the stored payload (bytes of JSON text or of the blob).
    pub fn stored_bytes(&self) -> usize {
        match self {
            RepresentationData::Json(v) => v.to_string().len(),
            RepresentationData::Bytes(b) => b.len(),
        }
    }
}

/// A representation to insert: `(kind, params, data)`.
#[derive(Debug, Clone, PartialEq)]
pub struct NewRepresentation {
    /// `egi`, `gcyl`, `edges`, `parts`, `samples`, `curvature`, ... (non-empty).
    pub kind: String,
    /// The parameters it was computed with.
    pub params: serde_json::Value,
    /// The data.
    pub data: RepresentationData,
}

/// A stored representation without its data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RepresentationInfo {
    /// Row id.
    pub id: RepresentationId,
    /// Kind.
    pub kind: String,
    /// Parameters.
    pub params: serde_json::Value,
    /// `json` or `blob`.
    pub encoding: String,
    /// Stored payload size (bytes).
    pub data_bytes: u64,
    /// Creation time (UTC, ISO 8601).
    pub created: String,
}

/// A stored representation with its data.
#[derive(Debug, Clone, PartialEq)]
pub struct Representation {
    /// Everything but the data.
    pub info: RepresentationInfo,
    /// The data.
    pub data: RepresentationData,
}

/// How a view's range image is stored (see [`blob`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ViewEncoding {
    /// [`ViewEncoding::DepthF32`] when every valid point lies on its pixel's ray (relative
    /// error below 1e-6 — true of every simulated view), else [`ViewEncoding::XyzF32`].
    #[default]
    Auto,
    /// `f32` depth along the optical axis per valid pixel; points are re-projected through
    /// the sensor model on read (relative error ~6e-8, the `f32` rounding).
    DepthF32,
    /// `f32` x, y, z per valid pixel.
    XyzF32,
    /// `f64` x, y, z per valid pixel (bit-exact).
    XyzF64,
}

/// A simulated view to insert.
#[derive(Debug, Clone)]
pub struct NewView<'a> {
    /// The range image (sensor frame; its `world_from_sensor` and `sensor` are stored too;
    /// `colors` and `scalars` are not stored).
    pub image: &'a RangeImage,
    /// Noise parameters of the simulation (JSON, free form).
    pub noise: serde_json::Value,
    /// Seed of the simulation's random generator.
    pub seed: u64,
    /// Storage encoding.
    pub encoding: ViewEncoding,
}

/// A stored view without its image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewInfo {
    /// Row id.
    pub id: ViewId,
    /// The object seen.
    pub object: ObjectId,
    /// Pose of the sensor in the object's (world) frame.
    pub world_from_sensor: Isometry3<f64>,
    /// The sensor model.
    pub sensor: SensorModel,
    /// Noise parameters.
    pub noise: serde_json::Value,
    /// Seed.
    pub seed: u64,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Valid pixels.
    pub valid_count: usize,
    /// Size of the image blob (bytes).
    pub blob_bytes: usize,
    /// Creation time (UTC, ISO 8601).
    pub created: String,
}

/// A stored view with its image.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewRecord {
    /// Everything but the image.
    pub info: ViewInfo,
    /// The decoded range image (with the stored pose and sensor).
    pub image: RangeImage,
}

/// One line of [`ModelStore::list`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectSummary {
    /// Row id.
    pub id: ObjectId,
    /// Name.
    pub name: String,
    /// Kind.
    pub kind: ObjectKind,
    /// Vertices of the mesh.
    pub vertex_count: usize,
    /// Triangles of the mesh.
    pub triangle_count: usize,
    /// Stored representations.
    pub representation_count: usize,
    /// Stored views.
    pub view_count: usize,
    /// Creation time (UTC, ISO 8601).
    pub created: String,
}

/// Everything about one object except the mesh, representation data and view images
/// (`marr db show --json` prints this).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectRecord {
    /// Row id.
    pub id: ObjectId,
    /// Name.
    pub name: String,
    /// Kind.
    pub kind: ObjectKind,
    /// CAD source.
    pub source: ObjectSource,
    /// Unit of the source (the mesh is metres).
    pub source_unit: String,
    /// Creation time (UTC, ISO 8601).
    pub created: String,
    /// Bounding box of the mesh (metres); `None` for an empty mesh.
    pub bounding_box: Option<Aabb>,
    /// Vertices.
    pub vertex_count: usize,
    /// Triangles.
    pub triangle_count: usize,
    /// Surface area (m^2).
    pub surface_area_m2: f64,
    /// Size of the mesh blob (bytes).
    pub mesh_bytes: usize,
    /// The representations (without data), in insertion order.
    pub representations: Vec<RepresentationInfo>,
    /// Stored views.
    pub view_count: usize,
}

/// The COSMOS features of one view to insert with it ([`ModelStore::add_object_with_views`]).
#[derive(Debug, Clone, PartialEq)]
pub struct NewViewFeatures {
    /// The 10 shape-spectrum moments (the retrieval key).
    pub moments: [f64; 10],
    /// The whole view representation (`marr_represent::cosmos::CosmosView` as JSON).
    pub features: serde_json::Value,
    /// Index of the view's cluster in [`NewCosmos::clusters`].
    pub cluster: usize,
}

/// One view cluster of an object: its moment centroid and size.
#[derive(Debug, Clone, PartialEq)]
pub struct NewCluster {
    /// Mean moment vector of the cluster's views.
    pub centroid: [f64; 10],
    /// Views in the cluster.
    pub size: usize,
}

/// The COSMOS view database entries of one object: per view (in the order of the views
/// inserted with it) and per cluster.
#[derive(Debug, Clone, PartialEq)]
pub struct NewCosmos {
    /// One per view.
    pub views: Vec<NewViewFeatures>,
    /// The object's view clusters.
    pub clusters: Vec<NewCluster>,
    /// Parameters the features and clusters were computed with (JSON, stored per cluster).
    pub params: serde_json::Value,
}

/// A stored view's COSMOS entry ([`ModelStore::cosmos_index`]).
#[derive(Debug, Clone, PartialEq)]
pub struct CosmosViewRow {
    /// The view.
    pub view: ViewId,
    /// Its object.
    pub object: ObjectId,
    /// The object's name.
    pub object_name: String,
    /// Pose of the object (model frame = the database's world frame) in the view's sensor
    /// frame: `p_in_sensor = sensor_from_model * p_in_model`.
    pub sensor_from_model: Isometry3<f64>,
    /// The spectrum moments.
    pub moments: [f64; 10],
    /// The view representation as stored (JSON text; the recognizer parses it, in
    /// parallel, into a `CosmosView`); empty from
    /// [`ModelStore::cosmos_index_without_features`].
    pub features: String,
    /// The view's cluster (per object).
    pub cluster: usize,
}

/// A stored cluster.
#[derive(Debug, Clone, PartialEq)]
pub struct CosmosClusterRow {
    /// Its object.
    pub object: ObjectId,
    /// Cluster index within the object.
    pub cluster: usize,
    /// Mean moment vector.
    pub centroid: [f64; 10],
    /// Views.
    pub size: usize,
}

/// Everything recognition indexes, read in one go.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CosmosIndexRows {
    /// Every view with features, by object then view id.
    pub views: Vec<CosmosViewRow>,
    /// Every cluster, by object then index.
    pub clusters: Vec<CosmosClusterRow>,
    /// Objects stored without any view features (added before schema v3 or without views).
    pub objects_without_views: Vec<String>,
}

/// A stored classifier ([`ModelStore::classifier`]).
#[derive(Debug, Clone, PartialEq)]
pub struct StoredClassifier {
    /// Its kind (`relation-forest`, ...).
    pub kind: String,
    /// Its parameters (JSON).
    pub params: serde_json::Value,
    /// What training measured (JSON).
    pub summary: serde_json::Value,
    /// Objects in the database when it was trained.
    pub objects: usize,
    /// Views in the database when it was trained.
    pub views: usize,
    /// The model, in the classifier's own encoding.
    pub model: Vec<u8>,
    /// When it was stored (UTC, ISO 8601).
    pub created: String,
}

/// A model database: objects with their mesh, representations and simulated views.
///
/// Every write method is atomic: it either stores everything it was given or nothing.
pub trait ModelStore {
    /// Inserts an object.
    ///
    /// # Errors
    /// [`DbError::NameExists`], [`DbError::InvalidInput`] (empty name, invalid mesh),
    /// [`DbError::Sqlite`].
    fn add_object(&mut self, object: &NewObject<'_>) -> Result<ObjectId, DbError> {
        self.add_object_with_representations(object, &[])
    }

    /// Inserts an object and its representations in one transaction.
    ///
    /// # Errors
    /// As [`ModelStore::add_object`]; on any error nothing is stored.
    fn add_object_with_representations(
        &mut self,
        object: &NewObject<'_>,
        representations: &[NewRepresentation],
    ) -> Result<ObjectId, DbError>;

    /// Inserts an object, its representations, its views and (optionally) their COSMOS
    /// features and clusters in ONE transaction: after a crash either all of it is stored
    /// or none. Returns the object id and the view ids in order.
    ///
    /// # Errors
    /// As [`ModelStore::add_object`] and [`ModelStore::add_views`];
    /// [`DbError::InvalidInput`] when the feature count differs from the view count or a
    /// view names a cluster that does not exist. On any error nothing is stored.
    fn add_object_with_views(
        &mut self,
        object: &NewObject<'_>,
        representations: &[NewRepresentation],
        views: &[NewView<'_>],
        cosmos: Option<&NewCosmos>,
    ) -> Result<(ObjectId, Vec<ViewId>), DbError>;

    /// Every stored view's COSMOS entry and every cluster (what recognition loads).
    ///
    /// # Errors
    /// [`DbError::Corrupt`] for rows that do not decode, [`DbError::Sqlite`].
    fn cosmos_index(&self) -> Result<CosmosIndexRows, DbError>;

    /// As [`ModelStore::cosmos_index`] with every [`CosmosViewRow::features`] left empty and
    /// every [`CosmosViewRow::cluster`] 0: what an index cache ([`crate::index_cache`], which
    /// holds both) needs besides itself, without reading the features' text (35 MB for 3,813
    /// views; the cluster column is stored after it, so reading it reads the text too).
    ///
    /// # Errors
    /// As [`ModelStore::cosmos_index`].
    fn cosmos_index_without_features(&self) -> Result<CosmosIndexRows, DbError> {
        let mut rows = self.cosmos_index()?;
        for v in &mut rows.views {
            v.features.clear();
            v.cluster = 0;
        }
        Ok(rows)
    }

    /// Adds a representation to a stored object.
    ///
    /// # Errors
    /// [`DbError::NoSuchObject`], [`DbError::InvalidInput`] (empty kind).
    fn add_representation(
        &mut self,
        object: ObjectId,
        representation: &NewRepresentation,
    ) -> Result<RepresentationId, DbError>;

    /// Adds a view of a stored object.
    ///
    /// # Errors
    /// [`DbError::NoSuchObject`], [`DbError::InvalidInput`] (an image that fails
    /// `RangeImage::validate`, or `DepthF32` for points off their rays).
    fn add_view(&mut self, object: ObjectId, view: &NewView<'_>) -> Result<ViewId, DbError> {
        let ids = self.add_views(object, std::slice::from_ref(view))?;
        ids.into_iter().next().ok_or_else(|| DbError::InvalidInput {
            detail: "no view id returned".into(),
        })
    }

    /// Adds several views in one transaction.
    ///
    /// # Errors
    /// As [`ModelStore::add_view`]; on any error none is stored.
    fn add_views(
        &mut self,
        object: ObjectId,
        views: &[NewView<'_>],
    ) -> Result<Vec<ViewId>, DbError>;

    /// Every object, ordered by name.
    ///
    /// # Errors
    /// [`DbError::Sqlite`], [`DbError::Corrupt`].
    fn list(&self) -> Result<Vec<ObjectSummary>, DbError>;

    /// The object of this name, if any.
    ///
    /// # Errors
    /// [`DbError::Sqlite`], [`DbError::Corrupt`].
    fn get(&self, name: &str) -> Result<Option<ObjectRecord>, DbError>;

    /// The decoded mesh of an object.
    ///
    /// # Errors
    /// [`DbError::NoSuchObject`], [`DbError::BadBlob`].
    fn mesh(&self, object: ObjectId) -> Result<TriangleMesh, DbError>;

    /// The representations of an object with their data, optionally of one kind only, in
    /// insertion order.
    ///
    /// # Errors
    /// [`DbError::Sqlite`], [`DbError::Corrupt`].
    fn representations(
        &self,
        object: ObjectId,
        kind: Option<&str>,
    ) -> Result<Vec<Representation>, DbError>;

    /// The views of an object with their images, in insertion order.
    ///
    /// # Errors
    /// [`DbError::BadBlob`], [`DbError::Corrupt`], [`DbError::Sqlite`].
    fn views(&self, object: ObjectId) -> Result<Vec<ViewRecord>, DbError>;

    /// The views of an object without their images (cheap: the blobs are not read), in
    /// insertion order. With thousands of views, list them this way and decode one at a time
    /// with [`ModelStore::view`] (a decoded 640x480 image holds 7.4 MB of `f64` points).
    ///
    /// # Errors
    /// [`DbError::Corrupt`], [`DbError::Sqlite`].
    fn view_infos(&self, object: ObjectId) -> Result<Vec<ViewInfo>, DbError>;

    /// One view with its image, if it exists.
    ///
    /// # Errors
    /// [`DbError::BadBlob`], [`DbError::Corrupt`], [`DbError::Sqlite`].
    fn view(&self, id: ViewId) -> Result<Option<ViewRecord>, DbError>;

    /// Removes an object with its representations and views; `false` if there was none.
    ///
    /// # Errors
    /// [`DbError::Sqlite`].
    fn remove(&mut self, name: &str) -> Result<bool, DbError>;

    /// Objects whose CAD file has this SHA-256 (the same file added under other names).
    ///
    /// # Errors
    /// [`DbError::Sqlite`].
    fn find_by_sha256(&self, sha256: &str) -> Result<Vec<ObjectSummary>, DbError>;

    /// The stored classifier of this kind, if any. Adding or removing objects or views
    /// drops every stored classifier in the same transaction (schema v4 triggers), so a
    /// classifier that is there was trained on the database as it is.
    ///
    /// # Errors
    /// [`DbError::Corrupt`] for a row that does not decode, [`DbError::Sqlite`].
    fn classifier(&self, kind: &str) -> Result<Option<StoredClassifier>, DbError>;

    /// Stores a classifier, replacing one of the same kind.
    ///
    /// # Errors
    /// [`DbError::InvalidInput`] (empty kind), [`DbError::Sqlite`].
    fn put_classifier(&mut self, classifier: &StoredClassifier) -> Result<(), DbError>;
}
