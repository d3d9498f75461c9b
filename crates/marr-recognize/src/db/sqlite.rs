//! The SQLite implementation of [`ModelStore`].

use super::blob::{self, MESH_FORMAT_VERSION, VIEW_FORMAT_VERSION};
use super::schema::{self, APPLICATION_ID, LATEST_VERSION};
use super::{
    CosmosClusterRow, CosmosIndexRows, CosmosViewRow, DbError, ModelStore, NewCosmos, NewObject,
    NewRepresentation, NewView, ObjectId, ObjectKind, ObjectRecord, ObjectSource, ObjectSummary,
    Representation, RepresentationData, RepresentationId, RepresentationInfo, StoredClassifier,
    ViewId, ViewInfo, ViewRecord,
};
use marr_geom::{
    Aabb, Isometry3, Matrix3, Point3, SensorModel, Translation3, TriangleMesh, UnitQuaternion,
};
use nalgebra::Rotation3;
use rusqlite::{params, Connection, ErrorCode, OpenFlags, OptionalExtension, TransactionBehavior};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Whether [`ModelDb::open_with`] may create a missing file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OpenMode {
    /// Create an empty database when the file does not exist (`marr db add`).
    #[default]
    CreateIfMissing,
    /// Fail with [`DbError::NoSuchFile`] when it does not (`marr db list/show/remove`).
    ExistingOnly,
}

/// SQLite's `synchronous` setting in WAL mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Synchronous {
    /// fsync at every commit: a commit survives a power loss.
    #[default]
    Full,
    /// fsync at checkpoints only: a commit survives a killed process, a power loss may drop
    /// the last commits (never corrupting the file). Faster for bulk view inserts.
    Normal,
}

/// Options of [`ModelDb::open_with`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OpenOptions {
    /// Create or not.
    pub mode: OpenMode,
    /// Durability of commits.
    pub synchronous: Synchronous,
    /// How long a write waits for another process's write lock.
    pub busy_timeout: Duration,
}

impl Default for OpenOptions {
    /// Create if missing, `synchronous = FULL`, 10 s busy timeout.
    fn default() -> Self {
        Self {
            mode: OpenMode::CreateIfMissing,
            synchronous: Synchronous::Full,
            busy_timeout: Duration::from_secs(10),
        }
    }
}

/// Row counts and file size of a database.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct DbStats {
    /// Objects.
    pub objects: usize,
    /// Representations.
    pub representations: usize,
    /// Views.
    pub views: usize,
    /// `page_count * page_size` (bytes; WAL content not yet checkpointed included).
    pub database_bytes: u64,
}

/// A model database in one SQLite file (the embedded default [`ModelStore`]).
///
/// # Example
/// ```
/// use marr_recognize::db::{ModelDb, ModelStore, NewObject, ObjectSource};
/// use marr_geom::{Point3, TriangleMesh};
/// let mut db = ModelDb::open_in_memory().unwrap();
/// let mesh = TriangleMesh::try_new(
///     vec![Point3::origin(), Point3::new(1.0, 0.0, 0.0), Point3::new(0.0, 1.0, 0.0)],
///     vec![[0, 1, 2]],
/// ).unwrap();
/// let id = db.add_object(&NewObject {
///     name: "tri".into(),
///     source: ObjectSource::Part { part: "triangle".into(), params: serde_json::json!({}) },
///     source_unit: "m".into(),
///     mesh: &mesh,
/// }).unwrap();
/// assert_eq!(db.mesh(id).unwrap(), mesh);
/// assert_eq!(db.list().unwrap()[0].triangle_count, 1);
/// ```
#[derive(Debug)]
pub struct ModelDb {
    conn: Connection,
    path: PathBuf,
}

const SQLITE_MAGIC: &[u8; 16] = b"SQLite format 3\0";

/// Maps a SQLite error to the typed error, naming the file.
fn sql_err(path: &Path, e: rusqlite::Error) -> DbError {
    match e.sqlite_error_code() {
        Some(ErrorCode::NotADatabase) => DbError::NotADatabase {
            path: path.to_path_buf(),
            reason: format!("SQLite: {e}"),
        },
        Some(ErrorCode::DatabaseCorrupt) => DbError::Corrupt {
            path: path.to_path_buf(),
            detail: e.to_string(),
        },
        _ => DbError::Sqlite {
            path: path.to_path_buf(),
            source: e,
        },
    }
}

/// A printable rendering of a file's first bytes for an error message.
fn describe_head(head: &[u8]) -> String {
    let shown: String = head
        .iter()
        .take(16)
        .map(|&b| {
            if b.is_ascii_graphic() || b == b' ' {
                b as char
            } else {
                '.'
            }
        })
        .collect();
    format!("it starts with {shown:?}, not the SQLite header")
}

/// Checks, reading only, that an existing non-empty file starts with the SQLite header.
fn precheck_file(path: &Path) -> Result<bool, DbError> {
    let meta = match std::fs::metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(false),
        Err(source) => {
            return Err(DbError::Io {
                path: path.to_path_buf(),
                source,
            })
        }
    };
    if meta.is_dir() {
        return Err(DbError::NotADatabase {
            path: path.to_path_buf(),
            reason: "it is a directory".into(),
        });
    }
    // A device or a pipe (`/dev/null`) is no database, and SQLite would create its journal
    // beside it (`/dev/null-journal`).
    if !meta.is_file() {
        return Err(DbError::NotADatabase {
            path: path.to_path_buf(),
            reason: format!("it is not a regular file ({})", special_kind(&meta)),
        });
    }
    if meta.len() == 0 {
        return Ok(true);
    }
    let mut head = Vec::with_capacity(100);
    std::fs::File::open(path)
        .and_then(|f| f.take(100).read_to_end(&mut head))
        .map_err(|source| DbError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    if !head.starts_with(SQLITE_MAGIC) {
        return Err(DbError::NotADatabase {
            path: path.to_path_buf(),
            reason: describe_head(&head),
        });
    }
    if head.len() < 100 {
        return Err(DbError::NotADatabase {
            path: path.to_path_buf(),
            reason: format!("truncated SQLite header ({} bytes)", head.len()),
        });
    }
    Ok(true)
}

/// What a file that is neither a regular file nor a directory is, for messages.
fn special_kind(meta: &std::fs::Metadata) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        let t = meta.file_type();
        if t.is_char_device() {
            return "a character device";
        }
        if t.is_block_device() {
            return "a block device";
        }
        if t.is_fifo() {
            return "a FIFO";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    let _ = meta;
    "a special file"
}

fn to_i64(n: usize) -> i64 {
    i64::try_from(n).unwrap_or(i64::MAX)
}

fn to_usize(n: i64) -> usize {
    usize::try_from(n).unwrap_or(0)
}

/// The 4x4 row-major matrix of a pose.
fn pose_to_json(pose: &Isometry3<f64>) -> serde_json::Value {
    let m = pose.to_homogeneous();
    serde_json::Value::Array(
        (0..4)
            .map(|r| serde_json::json!([m[(r, 0)], m[(r, 1)], m[(r, 2)], m[(r, 3)]]))
            .collect(),
    )
}

/// Parses [`pose_to_json`]: a rigid 4x4 (orthonormal rotation within 1e-6, last row 0 0 0 1).
fn pose_from_json(v: &serde_json::Value) -> Result<Isometry3<f64>, String> {
    let rows: Vec<Vec<f64>> =
        serde_json::from_value(v.clone()).map_err(|e| format!("pose is not 4x4 numbers: {e}"))?;
    if rows.len() != 4 || rows.iter().any(|r| r.len() != 4) {
        return Err("pose is not a 4x4 matrix".into());
    }
    if rows[3] != [0.0, 0.0, 0.0, 1.0] {
        return Err(format!("pose last row {:?} is not [0, 0, 0, 1]", rows[3]));
    }
    let r = Matrix3::from_fn(|i, j| rows[i][j]);
    let err = (r.transpose() * r - Matrix3::identity()).abs().max();
    let rigid = err <= 1e-6 && r.determinant() > 0.0;
    if !rigid {
        return Err(format!(
            "pose rotation is not a rotation (|R^T R - I| = {err})"
        ));
    }
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let t = Translation3::new(rows[0][3], rows[1][3], rows[2][3]);
    Ok(Isometry3::from_parts(t, q))
}

fn seed_to_sql(seed: u64) -> i64 {
    i64::from_le_bytes(seed.to_le_bytes())
}

fn seed_from_sql(v: i64) -> u64 {
    u64::from_le_bytes(v.to_le_bytes())
}

impl ModelDb {
    /// Opens (creating if missing) the database at `path`, upgrading an older schema.
    ///
    /// # Errors
    /// [`DbError::NotADatabase`] (file left untouched), [`DbError::ForeignDatabase`],
    /// [`DbError::SchemaTooNew`] (file left untouched), [`DbError::Corrupt`],
    /// [`DbError::Io`], [`DbError::Sqlite`].
    pub fn open(path: impl AsRef<Path>) -> Result<Self, DbError> {
        Self::open_with(path, &OpenOptions::default())
    }

    /// Opens an existing database ([`DbError::NoSuchFile`] if there is none).
    ///
    /// # Errors
    /// As [`ModelDb::open`], plus [`DbError::NoSuchFile`].
    pub fn open_existing(path: impl AsRef<Path>) -> Result<Self, DbError> {
        Self::open_with(
            path,
            &OpenOptions {
                mode: OpenMode::ExistingOnly,
                ..Default::default()
            },
        )
    }

    /// Opens with explicit options.
    ///
    /// Nothing is written before the file is known to be a marr database of a version this
    /// build understands (or a new, empty one).
    ///
    /// # Errors
    /// As [`ModelDb::open_existing`].
    pub fn open_with(path: impl AsRef<Path>, options: &OpenOptions) -> Result<Self, DbError> {
        let path = path.as_ref().to_path_buf();
        let exists = precheck_file(&path)?;
        if !exists && options.mode == OpenMode::ExistingOnly {
            return Err(DbError::NoSuchFile { path });
        }
        let mut flags = OpenFlags::SQLITE_OPEN_READ_WRITE | OpenFlags::SQLITE_OPEN_NO_MUTEX;
        if options.mode == OpenMode::CreateIfMissing {
            flags |= OpenFlags::SQLITE_OPEN_CREATE;
        }
        let conn = Connection::open_with_flags(&path, flags).map_err(|e| sql_err(&path, e))?;
        let mut db = Self { conn, path };
        db.configure(options, false)?;
        Ok(db)
    }

    /// A fresh database in memory (tests, scratch work).
    ///
    /// # Errors
    /// [`DbError::Sqlite`].
    pub fn open_in_memory() -> Result<Self, DbError> {
        let path = PathBuf::from(":memory:");
        let conn = Connection::open_in_memory().map_err(|e| sql_err(&path, e))?;
        let mut db = Self { conn, path };
        db.configure(&OpenOptions::default(), true)?;
        Ok(db)
    }

    /// Checks identity and version (reads only), then sets WAL and migrates.
    fn configure(&mut self, options: &OpenOptions, in_memory: bool) -> Result<(), DbError> {
        let path = self.path.clone();
        let e = |e| sql_err(&path, e);
        self.conn.busy_timeout(options.busy_timeout).map_err(e)?;
        self.conn
            .pragma_update(None, "foreign_keys", true)
            .map_err(e)?;
        let app_id: i64 = self
            .conn
            .pragma_query_value(None, "application_id", |r| r.get(0))
            .map_err(e)?;
        let app_id = u32::from_le_bytes((app_id as i32).to_le_bytes());
        let version = schema::user_version(&self.conn).map_err(e)?;
        if app_id != APPLICATION_ID {
            let tables: i64 = self
                .conn
                .query_row("SELECT count(*) FROM sqlite_schema", [], |r| r.get(0))
                .map_err(e)?;
            if app_id != 0 || version != 0 || tables != 0 {
                return Err(DbError::ForeignDatabase {
                    path: self.path.clone(),
                    application_id: app_id,
                    user_version: version,
                });
            }
        }
        if version > LATEST_VERSION {
            return Err(DbError::SchemaTooNew {
                path: self.path.clone(),
                found: version,
                supported: LATEST_VERSION,
            });
        }
        if !in_memory {
            let mode: String = self
                .conn
                .pragma_update_and_check(None, "journal_mode", "WAL", |r| r.get(0))
                .map_err(e)?;
            if !mode.eq_ignore_ascii_case("wal") {
                return Err(DbError::Corrupt {
                    path: self.path.clone(),
                    detail: format!("could not switch to WAL journal (got {mode})"),
                });
            }
        }
        let sync = match options.synchronous {
            Synchronous::Full => "FULL",
            Synchronous::Normal => "NORMAL",
        };
        self.conn
            .pragma_update(None, "synchronous", sync)
            .map_err(e)?;
        if version < LATEST_VERSION {
            self.migrate_to(LATEST_VERSION)?;
        }
        Ok(())
    }

    fn migrate_to(&mut self, target: u32) -> Result<(), DbError> {
        schema::migrate(&mut self.conn, target)
            .map(|_| ())
            .map_err(|e| sql_err(&self.path, e))
    }

    /// The file path (`:memory:` for an in-memory database).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The schema version of the open file.
    ///
    /// # Errors
    /// [`DbError::Sqlite`].
    pub fn schema_version(&self) -> Result<u32, DbError> {
        schema::user_version(&self.conn).map_err(|e| sql_err(&self.path, e))
    }

    /// `PRAGMA integrity_check` plus `PRAGMA foreign_key_check`.
    ///
    /// # Errors
    /// [`DbError::Corrupt`] with SQLite's messages.
    pub fn integrity_check(&self) -> Result<(), DbError> {
        let e = |e| sql_err(&self.path, e);
        let mut stmt = self.conn.prepare("PRAGMA integrity_check").map_err(e)?;
        let msgs: Vec<String> = stmt
            .query_map([], |r| r.get::<_, String>(0))
            .map_err(e)?
            .collect::<Result<_, _>>()
            .map_err(e)?;
        if msgs != ["ok"] {
            return Err(DbError::Corrupt {
                path: self.path.clone(),
                detail: msgs.join("; "),
            });
        }
        let mut stmt = self.conn.prepare("PRAGMA foreign_key_check").map_err(e)?;
        let bad = stmt
            .query_map([], |r| r.get::<_, String>(0))
            .map_err(e)?
            .count();
        if bad != 0 {
            return Err(DbError::Corrupt {
                path: self.path.clone(),
                detail: format!("{bad} rows violate foreign keys"),
            });
        }
        Ok(())
    }

    /// Row counts and size.
    ///
    /// # Errors
    /// [`DbError::Sqlite`].
    pub fn stats(&self) -> Result<DbStats, DbError> {
        let e = |e| sql_err(&self.path, e);
        let count = |table: &str| -> Result<usize, DbError> {
            self.conn
                .query_row(&format!("SELECT count(*) FROM {table}"), [], |r| {
                    r.get::<_, i64>(0)
                })
                .map(to_usize)
                .map_err(e)
        };
        let pages: i64 = self
            .conn
            .pragma_query_value(None, "page_count", |r| r.get(0))
            .map_err(e)?;
        let page_size: i64 = self
            .conn
            .pragma_query_value(None, "page_size", |r| r.get(0))
            .map_err(e)?;
        Ok(DbStats {
            objects: count("objects")?,
            representations: count("representations")?,
            views: count("views")?,
            database_bytes: (pages.max(0) as u64) * (page_size.max(0) as u64),
        })
    }

    fn corrupt(&self, detail: impl Into<String>) -> DbError {
        DbError::Corrupt {
            path: self.path.clone(),
            detail: detail.into(),
        }
    }

    fn object_exists(conn: &Connection, id: ObjectId) -> rusqlite::Result<bool> {
        conn.query_row("SELECT 1 FROM objects WHERE id = ?1", [id.0], |_| Ok(()))
            .optional()
            .map(|o| o.is_some())
    }

    fn insert_representation(
        conn: &Connection,
        object: ObjectId,
        rep: &NewRepresentation,
    ) -> Result<RepresentationId, DbError> {
        if rep.kind.is_empty() {
            return Err(DbError::InvalidInput {
                detail: "representation kind is empty".into(),
            });
        }
        let params = rep.params.to_string();
        let (json, bytes): (Option<String>, Option<&[u8]>) = match &rep.data {
            RepresentationData::Json(v) => (Some(v.to_string()), None),
            RepresentationData::Bytes(b) => (None, Some(b.as_slice())),
        };
        conn.execute(
            "INSERT INTO representations (object_id, kind, params, data_json, data_blob)
             VALUES (?1, ?2, ?3, ?4, ?5)",
            params![object.0, rep.kind, params, json, bytes],
        )
        .map_err(|source| DbError::Sqlite {
            path: PathBuf::new(),
            source,
        })?;
        Ok(RepresentationId(conn.last_insert_rowid()))
    }

    fn summaries(&self, filter: &str, arg: Option<&str>) -> Result<Vec<ObjectSummary>, DbError> {
        let e = |e| sql_err(&self.path, e);
        let sql = format!(
            "SELECT o.id, o.name, o.kind, o.vertex_count, o.triangle_count,
                    (SELECT count(*) FROM representations r WHERE r.object_id = o.id),
                    (SELECT count(*) FROM views v WHERE v.object_id = o.id),
                    o.created
             FROM objects o {filter} ORDER BY o.name"
        );
        let mut stmt = self.conn.prepare(&sql).map_err(e)?;
        let map = |r: &rusqlite::Row<'_>| {
            Ok((
                r.get::<_, i64>(0)?,
                r.get::<_, String>(1)?,
                r.get::<_, String>(2)?,
                r.get::<_, i64>(3)?,
                r.get::<_, i64>(4)?,
                r.get::<_, i64>(5)?,
                r.get::<_, i64>(6)?,
                r.get::<_, String>(7)?,
            ))
        };
        let rows: Vec<_> = match arg {
            Some(a) => stmt.query_map([a], map),
            None => stmt.query_map([], map),
        }
        .map_err(e)?
        .collect::<Result<_, _>>()
        .map_err(e)?;
        rows.into_iter()
            .map(|(id, name, kind, nv, nf, nr, nviews, created)| {
                Ok(ObjectSummary {
                    id: ObjectId(id),
                    kind: ObjectKind::parse(&kind).ok_or_else(|| {
                        self.corrupt(format!("object {name:?} has kind {kind:?}"))
                    })?,
                    name,
                    vertex_count: to_usize(nv),
                    triangle_count: to_usize(nf),
                    representation_count: to_usize(nr),
                    view_count: to_usize(nviews),
                    created,
                })
            })
            .collect()
    }

    fn representation_rows(
        &self,
        object: ObjectId,
        kind: Option<&str>,
        with_data: bool,
    ) -> Result<Vec<Representation>, DbError> {
        let e = |e| sql_err(&self.path, e);
        let data_cols = if with_data {
            "data_json, data_blob"
        } else {
            "NULL, NULL"
        };
        let sql = format!(
            "SELECT id, kind, params, data_json IS NOT NULL,
                    coalesce(length(CAST(data_json AS BLOB)), length(data_blob)), created, {data_cols}
             FROM representations WHERE object_id = ?1 AND (?2 IS NULL OR kind = ?2) ORDER BY id"
        );
        let mut stmt = self.conn.prepare(&sql).map_err(e)?;
        let rows: Vec<_> = stmt
            .query_map(params![object.0, kind], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    r.get::<_, String>(1)?,
                    r.get::<_, String>(2)?,
                    r.get::<_, bool>(3)?,
                    r.get::<_, i64>(4)?,
                    r.get::<_, String>(5)?,
                    r.get::<_, Option<String>>(6)?,
                    r.get::<_, Option<Vec<u8>>>(7)?,
                ))
            })
            .map_err(e)?
            .collect::<Result<_, _>>()
            .map_err(e)?;
        rows.into_iter()
            .map(|(id, kind, params, is_json, len, created, json, blob)| {
                let params = serde_json::from_str(&params)
                    .map_err(|err| self.corrupt(format!("representation {id} params: {err}")))?;
                let data = match (json, blob) {
                    (Some(j), _) => {
                        RepresentationData::Json(serde_json::from_str(&j).map_err(|err| {
                            self.corrupt(format!("representation {id} data: {err}"))
                        })?)
                    }
                    (None, Some(b)) => RepresentationData::Bytes(b),
                    (None, None) => RepresentationData::Bytes(Vec::new()),
                };
                Ok(Representation {
                    info: RepresentationInfo {
                        id: RepresentationId(id),
                        kind,
                        params,
                        encoding: if is_json { "json" } else { "blob" }.into(),
                        data_bytes: len.max(0) as u64,
                        created,
                    },
                    data,
                })
            })
            .collect()
    }
    /// Views matching `filter` (an SQL condition on one `?1` parameter), decoding the image
    /// only when `with_image`.
    fn view_rows(
        &self,
        filter: &str,
        arg: i64,
        with_image: bool,
    ) -> Result<Vec<(ViewInfo, Option<marr_geom::RangeImage>)>, DbError> {
        let e = |e| sql_err(&self.path, e);
        let image_col = if with_image { "image" } else { "NULL" };
        let sql = format!(
            "SELECT id, object_id, world_from_sensor, sensor, noise, seed, width, height,
                    valid_count, image_format, length(image), created, {image_col}
             FROM views WHERE {filter} ORDER BY id"
        );
        let mut stmt = self.conn.prepare(&sql).map_err(e)?;
        let mut rows = stmt.query([arg]).map_err(e)?;
        let mut out = Vec::new();
        while let Some(r) = rows.next().map_err(e)? {
            let id: i64 = r.get(0).map_err(e)?;
            let bad = |what: &str, err: String| self.corrupt(format!("view {id} {what}: {err}"));
            let text = |i: usize| r.get::<_, String>(i).map_err(e);
            let int = |i: usize| r.get::<_, i64>(i).map_err(e);
            let pose_json: serde_json::Value =
                serde_json::from_str(&text(2)?).map_err(|err| bad("pose", err.to_string()))?;
            let world_from_sensor = pose_from_json(&pose_json).map_err(|err| bad("pose", err))?;
            let sensor: SensorModel =
                serde_json::from_str(&text(3)?).map_err(|err| bad("sensor", err.to_string()))?;
            let noise =
                serde_json::from_str(&text(4)?).map_err(|err| bad("noise", err.to_string()))?;
            let (w, h) = (int(6)?, int(7)?);
            let format = int(9)?;
            if format != i64::from(VIEW_FORMAT_VERSION) {
                return Err(bad("image_format", format!("{format} unknown")));
            }
            let image = if with_image {
                // Borrow the blob from SQLite's buffer: no copy before decoding.
                let bytes = r
                    .get_ref(12)
                    .map_err(e)?
                    .as_blob()
                    .map_err(|err| bad("image", err.to_string()))?;
                let img = blob::decode_range_image(bytes, sensor.clone(), world_from_sensor)?;
                if to_i64(img.width) != w || to_i64(img.height) != h {
                    return Err(bad(
                        "size",
                        format!("columns say {w}x{h}, blob {}x{}", img.width, img.height),
                    ));
                }
                Some(img)
            } else {
                None
            };
            out.push((
                ViewInfo {
                    id: ViewId(id),
                    object: ObjectId(int(1)?),
                    world_from_sensor,
                    sensor,
                    noise,
                    seed: seed_from_sql(int(5)?),
                    width: to_usize(w),
                    height: to_usize(h),
                    valid_count: to_usize(int(8)?),
                    blob_bytes: to_usize(int(10)?),
                    created: text(11)?,
                },
                image,
            ));
        }
        Ok(out)
    }
}

/// A view's blobs, encoded before the write transaction opens.
struct EncodedView {
    image: Vec<u8>,
    sensor: String,
}

fn encode_views(views: &[NewView<'_>]) -> Result<Vec<EncodedView>, DbError> {
    views
        .iter()
        .map(|v| {
            let image = blob::encode_range_image(v.image, v.encoding)?;
            let sensor =
                serde_json::to_string(&v.image.sensor).map_err(|err| DbError::InvalidInput {
                    detail: format!("sensor: {err}"),
                })?;
            Ok(EncodedView { image, sensor })
        })
        .collect()
}

/// Inserts the object row and its representations inside `tx` (the caller commits).
fn insert_object(
    tx: &Connection,
    path: &Path,
    object: &NewObject<'_>,
    representations: &[NewRepresentation],
) -> Result<ObjectId, DbError> {
    if object.name.is_empty() {
        return Err(DbError::InvalidInput {
            detail: "object name is empty".into(),
        });
    }
    let mesh_blob = blob::encode_mesh(object.mesh)?;
    let mesh = object.mesh;
    let bbox = mesh.bounding_box();
    let area = mesh.area();
    let source = serde_json::to_string(&object.source).map_err(|err| DbError::InvalidInput {
        detail: format!("source: {err}"),
    })?;
    let e = |e| sql_err(path, e);
    let taken = tx
        .query_row(
            "SELECT 1 FROM objects WHERE name = ?1",
            [&object.name],
            |_| Ok(()),
        )
        .optional()
        .map_err(e)?;
    if taken.is_some() {
        return Err(DbError::NameExists {
            name: object.name.clone(),
        });
    }
    let b = |f: fn(&Aabb) -> f64| bbox.as_ref().map(f);
    tx.execute(
        "INSERT INTO objects (name, kind, source, source_unit, bbox_min_x, bbox_min_y,
             bbox_min_z, bbox_max_x, bbox_max_y, bbox_max_z, vertex_count, triangle_count,
             surface_area, mesh_format, mesh, source_sha256)
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16)",
        params![
            object.name,
            object.source.kind().as_str(),
            source,
            object.source_unit,
            b(|a| a.min.x),
            b(|a| a.min.y),
            b(|a| a.min.z),
            b(|a| a.max.x),
            b(|a| a.max.y),
            b(|a| a.max.z),
            to_i64(mesh.vertices.len()),
            to_i64(mesh.faces.len()),
            area,
            MESH_FORMAT_VERSION,
            mesh_blob,
            object.source.sha256(),
        ],
    )
    .map_err(e)?;
    let id = ObjectId(tx.last_insert_rowid());
    for rep in representations {
        ModelDb::insert_representation(tx, id, rep).map_err(|err| match err {
            DbError::Sqlite { source, .. } => sql_err(path, source),
            other => other,
        })?;
    }
    Ok(id)
}

/// Inserts encoded views of `object` inside `tx` (the caller commits).
fn insert_views(
    tx: &Connection,
    path: &Path,
    object: ObjectId,
    views: &[NewView<'_>],
    encoded: &[EncodedView],
) -> Result<Vec<ViewId>, DbError> {
    let e = |e| sql_err(path, e);
    let mut ids = Vec::with_capacity(views.len());
    let mut stmt = tx
        .prepare(
            "INSERT INTO views (object_id, world_from_sensor, sensor, noise, seed, width,
                 height, valid_count, image_format, image)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10)",
        )
        .map_err(e)?;
    for (v, enc) in views.iter().zip(encoded) {
        stmt.execute(params![
            object.0,
            pose_to_json(&v.image.world_from_sensor).to_string(),
            enc.sensor,
            v.noise.to_string(),
            seed_to_sql(v.seed),
            to_i64(v.image.width),
            to_i64(v.image.height),
            to_i64(v.image.valid_count()),
            VIEW_FORMAT_VERSION,
            enc.image,
        ])
        .map_err(e)?;
        ids.push(ViewId(tx.last_insert_rowid()));
    }
    Ok(ids)
}

/// Inserts the COSMOS features of the just-inserted `views` and the object's clusters.
fn insert_cosmos(
    tx: &Connection,
    path: &Path,
    object: ObjectId,
    view_ids: &[ViewId],
    cosmos: &NewCosmos,
) -> Result<(), DbError> {
    let e = |e| sql_err(path, e);
    if cosmos.views.len() != view_ids.len() {
        return Err(DbError::InvalidInput {
            detail: format!(
                "{} COSMOS feature sets for {} views",
                cosmos.views.len(),
                view_ids.len()
            ),
        });
    }
    let mut stmt = tx
        .prepare(
            "INSERT INTO view_features (view_id, object_id, moments, features, cluster)
             VALUES (?1, ?2, ?3, ?4, ?5)",
        )
        .map_err(e)?;
    for (f, id) in cosmos.views.iter().zip(view_ids) {
        if f.cluster >= cosmos.clusters.len() {
            return Err(DbError::InvalidInput {
                detail: format!(
                    "view cluster {} of {} clusters",
                    f.cluster,
                    cosmos.clusters.len()
                ),
            });
        }
        let moments = serde_json::to_string(&f.moments).map_err(|err| DbError::InvalidInput {
            detail: format!("moments: {err}"),
        })?;
        stmt.execute(params![
            id.0,
            object.0,
            moments,
            f.features.to_string(),
            to_i64(f.cluster)
        ])
        .map_err(e)?;
    }
    let mut stmt = tx
        .prepare(
            "INSERT INTO view_clusters (object_id, cluster, centroid, size, params)
             VALUES (?1, ?2, ?3, ?4, ?5)",
        )
        .map_err(e)?;
    for (k, c) in cosmos.clusters.iter().enumerate() {
        let centroid = serde_json::to_string(&c.centroid).map_err(|err| DbError::InvalidInput {
            detail: format!("centroid: {err}"),
        })?;
        stmt.execute(params![
            object.0,
            to_i64(k),
            centroid,
            to_i64(c.size),
            cosmos.params.to_string()
        ])
        .map_err(e)?;
    }
    Ok(())
}

impl ModelStore for ModelDb {
    fn add_object_with_representations(
        &mut self,
        object: &NewObject<'_>,
        representations: &[NewRepresentation],
    ) -> Result<ObjectId, DbError> {
        let path = self.path.clone();
        let e = |e| sql_err(&path, e);
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(e)?;
        let id = insert_object(&tx, &path, object, representations)?;
        tx.commit().map_err(e)?;
        Ok(id)
    }

    fn add_object_with_views(
        &mut self,
        object: &NewObject<'_>,
        representations: &[NewRepresentation],
        views: &[NewView<'_>],
        cosmos: Option<&NewCosmos>,
    ) -> Result<(ObjectId, Vec<ViewId>), DbError> {
        let encoded = encode_views(views)?;
        let path = self.path.clone();
        let e = |e| sql_err(&path, e);
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(e)?;
        let id = insert_object(&tx, &path, object, representations)?;
        let ids = insert_views(&tx, &path, id, views, &encoded)?;
        if let Some(c) = cosmos {
            insert_cosmos(&tx, &path, id, &ids, c)?;
        }
        tx.commit().map_err(e)?;
        Ok((id, ids))
    }

    fn add_representation(
        &mut self,
        object: ObjectId,
        representation: &NewRepresentation,
    ) -> Result<RepresentationId, DbError> {
        let path = self.path.clone();
        let e = |e| sql_err(&path, e);
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(e)?;
        if !Self::object_exists(&tx, object).map_err(e)? {
            return Err(DbError::NoSuchObject {
                what: format!("with id {}", object.0),
            });
        }
        let id =
            Self::insert_representation(&tx, object, representation).map_err(|err| match err {
                DbError::Sqlite { source, .. } => sql_err(&path, source),
                other => other,
            })?;
        tx.commit().map_err(e)?;
        Ok(id)
    }

    fn add_views(
        &mut self,
        object: ObjectId,
        views: &[NewView<'_>],
    ) -> Result<Vec<ViewId>, DbError> {
        let encoded = encode_views(views)?;
        let path = self.path.clone();
        let e = |e| sql_err(&path, e);
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(e)?;
        if !Self::object_exists(&tx, object).map_err(e)? {
            return Err(DbError::NoSuchObject {
                what: format!("with id {}", object.0),
            });
        }
        let ids = insert_views(&tx, &path, object, views, &encoded)?;
        tx.commit().map_err(e)?;
        Ok(ids)
    }

    fn cosmos_index(&self) -> Result<CosmosIndexRows, DbError> {
        self.cosmos_rows(true)
    }

    fn cosmos_index_without_features(&self) -> Result<CosmosIndexRows, DbError> {
        self.cosmos_rows(false)
    }

    fn list(&self) -> Result<Vec<ObjectSummary>, DbError> {
        self.summaries("", None)
    }

    fn get(&self, name: &str) -> Result<Option<ObjectRecord>, DbError> {
        let e = |e| sql_err(&self.path, e);
        let row = self
            .conn
            .query_row(
                "SELECT id, kind, source, source_unit, created, bbox_min_x, bbox_min_y,
                        bbox_min_z, bbox_max_x, bbox_max_y, bbox_max_z, vertex_count,
                        triangle_count, surface_area, length(mesh),
                        (SELECT count(*) FROM views v WHERE v.object_id = objects.id)
                 FROM objects WHERE name = ?1",
                [name],
                |r| {
                    let bbox: [Option<f64>; 6] = [
                        r.get(5)?,
                        r.get(6)?,
                        r.get(7)?,
                        r.get(8)?,
                        r.get(9)?,
                        r.get(10)?,
                    ];
                    Ok((
                        r.get::<_, i64>(0)?,
                        r.get::<_, String>(1)?,
                        r.get::<_, String>(2)?,
                        r.get::<_, String>(3)?,
                        r.get::<_, String>(4)?,
                        bbox,
                        r.get::<_, i64>(11)?,
                        r.get::<_, i64>(12)?,
                        r.get::<_, f64>(13)?,
                        r.get::<_, i64>(14)?,
                        r.get::<_, i64>(15)?,
                    ))
                },
            )
            .optional()
            .map_err(e)?;
        let Some((id, kind, source, source_unit, created, bbox, nv, nf, area, mesh_len, nviews)) =
            row
        else {
            return Ok(None);
        };
        let kind = ObjectKind::parse(&kind)
            .ok_or_else(|| self.corrupt(format!("object {name:?} has kind {kind:?}")))?;
        let source: ObjectSource = serde_json::from_str(&source)
            .map_err(|err| self.corrupt(format!("object {name:?} source: {err}")))?;
        let bounding_box = match bbox {
            [Some(a), Some(b), Some(c), Some(d), Some(e), Some(f)] => Some(Aabb {
                min: Point3::new(a, b, c),
                max: Point3::new(d, e, f),
            }),
            _ => None,
        };
        let id = ObjectId(id);
        let representations = self
            .representation_rows(id, None, false)?
            .into_iter()
            .map(|r| r.info)
            .collect();
        Ok(Some(ObjectRecord {
            id,
            name: name.to_string(),
            kind,
            source,
            source_unit,
            created,
            bounding_box,
            vertex_count: to_usize(nv),
            triangle_count: to_usize(nf),
            surface_area_m2: area,
            mesh_bytes: to_usize(mesh_len),
            representations,
            view_count: to_usize(nviews),
        }))
    }

    fn mesh(&self, object: ObjectId) -> Result<TriangleMesh, DbError> {
        let e = |e| sql_err(&self.path, e);
        let row: Option<(i64, Vec<u8>)> = self
            .conn
            .query_row(
                "SELECT mesh_format, mesh FROM objects WHERE id = ?1",
                [object.0],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .optional()
            .map_err(e)?;
        let Some((format, bytes)) = row else {
            return Err(DbError::NoSuchObject {
                what: format!("with id {}", object.0),
            });
        };
        if format != i64::from(MESH_FORMAT_VERSION) {
            return Err(DbError::BadBlob {
                what: "mesh",
                offset: 0,
                detail: format!("mesh_format column {format} unknown"),
            });
        }
        blob::decode_mesh(&bytes)
    }

    fn representations(
        &self,
        object: ObjectId,
        kind: Option<&str>,
    ) -> Result<Vec<Representation>, DbError> {
        self.representation_rows(object, kind, true)
    }

    fn views(&self, object: ObjectId) -> Result<Vec<ViewRecord>, DbError> {
        self.view_rows("object_id = ?1", object.0, true)?
            .into_iter()
            .map(|(info, image)| {
                image
                    .map(|image| ViewRecord { info, image })
                    .ok_or_else(|| self.corrupt("view image missing"))
            })
            .collect()
    }

    fn view_infos(&self, object: ObjectId) -> Result<Vec<ViewInfo>, DbError> {
        Ok(self
            .view_rows("object_id = ?1", object.0, false)?
            .into_iter()
            .map(|(info, _)| info)
            .collect())
    }

    fn view(&self, id: ViewId) -> Result<Option<ViewRecord>, DbError> {
        Ok(self
            .view_rows("id = ?1", id.0, true)?
            .into_iter()
            .next()
            .and_then(|(info, image)| image.map(|image| ViewRecord { info, image })))
    }

    fn remove(&mut self, name: &str) -> Result<bool, DbError> {
        let path = self.path.clone();
        let e = |e| sql_err(&path, e);
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(e)?;
        let n = tx
            .execute("DELETE FROM objects WHERE name = ?1", [name])
            .map_err(e)?;
        tx.commit().map_err(e)?;
        Ok(n > 0)
    }

    fn find_by_sha256(&self, sha256: &str) -> Result<Vec<ObjectSummary>, DbError> {
        self.summaries("WHERE o.source_sha256 = ?1", Some(sha256))
    }

    fn classifier(&self, kind: &str) -> Result<Option<StoredClassifier>, DbError> {
        let e = |e| sql_err(&self.path, e);
        let row = self
            .conn
            .query_row(
                "SELECT kind, params, summary, objects, views, model, created
                 FROM classifiers WHERE kind = ?1",
                [kind],
                |r| {
                    Ok((
                        r.get::<_, String>(0)?,
                        r.get::<_, String>(1)?,
                        r.get::<_, String>(2)?,
                        r.get::<_, i64>(3)?,
                        r.get::<_, i64>(4)?,
                        r.get::<_, Vec<u8>>(5)?,
                        r.get::<_, String>(6)?,
                    ))
                },
            )
            .optional()
            .map_err(e)?;
        let Some((kind, params, summary, objects, views, model, created)) = row else {
            return Ok(None);
        };
        let json = |what: &str, t: &str| {
            serde_json::from_str(t)
                .map_err(|err| self.corrupt(format!("classifier {kind:?} {what}: {err}")))
        };
        Ok(Some(StoredClassifier {
            params: json("params", &params)?,
            summary: json("summary", &summary)?,
            kind,
            objects: usize::try_from(objects).unwrap_or(0),
            views: usize::try_from(views).unwrap_or(0),
            model,
            created,
        }))
    }

    fn put_classifier(&mut self, c: &StoredClassifier) -> Result<(), DbError> {
        if c.kind.is_empty() {
            return Err(DbError::InvalidInput {
                detail: "a classifier needs a kind".into(),
            });
        }
        let path = self.path.clone();
        let e = |e| sql_err(&path, e);
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(e)?;
        tx.execute(
            "INSERT OR REPLACE INTO classifiers (kind, params, summary, objects, views, model)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            params![
                c.kind,
                c.params.to_string(),
                c.summary.to_string(),
                c.objects as i64,
                c.views as i64,
                c.model
            ],
        )
        .map_err(e)?;
        tx.commit().map_err(e)?;
        Ok(())
    }
}

impl ModelDb {
    /// [`ModelStore::cosmos_index`], with or without the features' text.
    fn cosmos_rows(&self, with_features: bool) -> Result<CosmosIndexRows, DbError> {
        let e = |e| sql_err(&self.path, e);
        let corrupt = |d: String| self.corrupt(d);
        let mut views = Vec::new();
        {
            let mut stmt = self
                .conn
                .prepare(
                    "SELECT f.view_id, f.object_id, o.name, v.world_from_sensor, f.moments,
                            CASE WHEN ?1 THEN f.features ELSE '' END,
                            CASE WHEN ?1 THEN f.cluster ELSE 0 END
                     FROM view_features f JOIN views v ON v.id = f.view_id
                     JOIN objects o ON o.id = f.object_id
                     ORDER BY f.object_id, f.view_id",
                )
                .map_err(e)?;
            let mut rows = stmt.query([with_features]).map_err(e)?;
            while let Some(r) = rows.next().map_err(e)? {
                let pose_text: String = r.get(3).map_err(e)?;
                let moments_text: String = r.get(4).map_err(e)?;
                let features_text: String = r.get(5).map_err(e)?;
                let pose_json: serde_json::Value = serde_json::from_str(&pose_text)
                    .map_err(|err| corrupt(format!("view pose: {err}")))?;
                let world_from_sensor = pose_from_json(&pose_json).map_err(corrupt)?;
                let moments: [f64; 10] = serde_json::from_str(&moments_text)
                    .map_err(|err| corrupt(format!("view moments: {err}")))?;
                let features = features_text;
                views.push(CosmosViewRow {
                    view: ViewId(r.get(0).map_err(e)?),
                    object: ObjectId(r.get(1).map_err(e)?),
                    object_name: r.get(2).map_err(e)?,
                    sensor_from_model: world_from_sensor.inverse(),
                    moments,
                    features,
                    cluster: to_usize(r.get(6).map_err(e)?),
                });
            }
        }
        let mut clusters = Vec::new();
        {
            let mut stmt = self
                .conn
                .prepare(
                    "SELECT object_id, cluster, centroid, size FROM view_clusters
                     ORDER BY object_id, cluster",
                )
                .map_err(e)?;
            let mut rows = stmt.query([]).map_err(e)?;
            while let Some(r) = rows.next().map_err(e)? {
                let text: String = r.get(2).map_err(e)?;
                let centroid: [f64; 10] = serde_json::from_str(&text)
                    .map_err(|err| corrupt(format!("cluster centroid: {err}")))?;
                clusters.push(CosmosClusterRow {
                    object: ObjectId(r.get(0).map_err(e)?),
                    cluster: to_usize(r.get(1).map_err(e)?),
                    centroid,
                    size: to_usize(r.get(3).map_err(e)?),
                });
            }
        }
        let objects_without: Vec<String> = {
            let mut stmt = self
                .conn
                .prepare(
                    "SELECT name FROM objects o WHERE NOT EXISTS
                       (SELECT 1 FROM view_features f WHERE f.object_id = o.id) ORDER BY name",
                )
                .map_err(e)?;
            let names = stmt
                .query_map([], |r| r.get::<_, String>(0))
                .map_err(e)?
                .collect::<Result<Vec<_>, _>>()
                .map_err(e)?;
            names
        };
        Ok(CosmosIndexRows {
            views,
            clusters,
            objects_without_views: objects_without,
        })
    }
}
