//! Ordered schema migrations. `PRAGMA user_version` is the schema version; each migration
//! runs in its own `BEGIN IMMEDIATE` transaction together with the `user_version` bump and a
//! row in `schema_migrations`, so a crash during an upgrade leaves the previous version.
//!
//! To add version N+1: append a [`Migration`] with `version: N + 1` to [`MIGRATIONS`] (never
//! edit an applied one) and bump [`LATEST_VERSION`]; files of version N are upgraded on open,
//! and builds that only know N refuse to open the upgraded file ([`super::DbError::SchemaTooNew`]).

use rusqlite::{Connection, TransactionBehavior};

/// `PRAGMA application_id` of a marr model database ("MARR" in ASCII).
pub const APPLICATION_ID: u32 = 0x4D41_5252;

/// The schema version this build writes.
pub const LATEST_VERSION: u32 = 4;

/// One schema step.
#[derive(Debug, Clone, Copy)]
pub struct Migration {
    /// The version the database has after this step.
    pub version: u32,
    /// A short description (stored in `schema_migrations`).
    pub name: &'static str,
    /// The SQL, run in one transaction.
    pub sql: &'static str,
}

/// Every migration, in order (`MIGRATIONS[i].version == i + 1`).
pub const MIGRATIONS: &[Migration] = &[
    Migration {
        version: 1,
        name: "objects, representations, views",
        sql: r#"
CREATE TABLE schema_migrations (
    version INTEGER PRIMARY KEY,
    name TEXT NOT NULL,
    applied TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
) STRICT;
CREATE TABLE objects (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL UNIQUE CHECK (length(name) > 0),
    kind TEXT NOT NULL CHECK (kind IN ('part', 'cad-file')),
    source TEXT NOT NULL CHECK (json_valid(source)),
    source_unit TEXT NOT NULL,
    created TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    bbox_min_x REAL, bbox_min_y REAL, bbox_min_z REAL,
    bbox_max_x REAL, bbox_max_y REAL, bbox_max_z REAL,
    vertex_count INTEGER NOT NULL CHECK (vertex_count >= 0),
    triangle_count INTEGER NOT NULL CHECK (triangle_count >= 0),
    surface_area REAL NOT NULL,
    mesh_format INTEGER NOT NULL,
    mesh BLOB NOT NULL
) STRICT;
CREATE TABLE representations (
    id INTEGER PRIMARY KEY,
    object_id INTEGER NOT NULL REFERENCES objects(id) ON DELETE CASCADE,
    kind TEXT NOT NULL CHECK (length(kind) > 0),
    params TEXT NOT NULL CHECK (json_valid(params)),
    data_json TEXT CHECK (data_json IS NULL OR json_valid(data_json)),
    data_blob BLOB,
    created TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    CHECK ((data_json IS NULL) <> (data_blob IS NULL))
) STRICT;
CREATE INDEX representations_by_object ON representations(object_id, kind);
CREATE TABLE views (
    id INTEGER PRIMARY KEY,
    object_id INTEGER NOT NULL REFERENCES objects(id) ON DELETE CASCADE,
    world_from_sensor TEXT NOT NULL CHECK (json_valid(world_from_sensor)),
    sensor TEXT NOT NULL CHECK (json_valid(sensor)),
    noise TEXT NOT NULL CHECK (json_valid(noise)),
    seed INTEGER NOT NULL,
    width INTEGER NOT NULL CHECK (width >= 0),
    height INTEGER NOT NULL CHECK (height >= 0),
    valid_count INTEGER NOT NULL CHECK (valid_count >= 0),
    image_format INTEGER NOT NULL,
    image BLOB NOT NULL,
    created TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
) STRICT;
CREATE INDEX views_by_object ON views(object_id);
PRAGMA application_id = 1296126546;
"#,
    },
    Migration {
        version: 2,
        name: "objects.source_sha256 with an index (find a CAD file by content)",
        sql: r#"
ALTER TABLE objects ADD COLUMN source_sha256 TEXT;
UPDATE objects SET source_sha256 = json_extract(source, '$.sha256') WHERE kind = 'cad-file';
CREATE INDEX objects_by_sha256 ON objects(source_sha256) WHERE source_sha256 IS NOT NULL;
"#,
    },
    Migration {
        version: 3,
        name: "COSMOS view features and view clusters (recognition)",
        sql: r#"
CREATE TABLE view_features (
    view_id INTEGER PRIMARY KEY REFERENCES views(id) ON DELETE CASCADE,
    object_id INTEGER NOT NULL REFERENCES objects(id) ON DELETE CASCADE,
    moments TEXT NOT NULL CHECK (json_valid(moments)),
    features TEXT NOT NULL CHECK (json_valid(features)),
    cluster INTEGER NOT NULL CHECK (cluster >= 0)
) STRICT;
CREATE INDEX view_features_by_object ON view_features(object_id);
CREATE TABLE view_clusters (
    id INTEGER PRIMARY KEY,
    object_id INTEGER NOT NULL REFERENCES objects(id) ON DELETE CASCADE,
    cluster INTEGER NOT NULL CHECK (cluster >= 0),
    centroid TEXT NOT NULL CHECK (json_valid(centroid)),
    size INTEGER NOT NULL CHECK (size > 0),
    params TEXT NOT NULL CHECK (json_valid(params)),
    UNIQUE (object_id, cluster)
) STRICT;
"#,
    },
    Migration {
        version: 4,
        name: "classifiers (relation-histogram random forests), dropped whenever objects or views change",
        sql: r#"
CREATE TABLE classifiers (
    kind TEXT PRIMARY KEY CHECK (length(kind) > 0),
    params TEXT NOT NULL CHECK (json_valid(params)),
    summary TEXT NOT NULL CHECK (json_valid(summary)),
    objects INTEGER NOT NULL CHECK (objects >= 0),
    views INTEGER NOT NULL CHECK (views >= 0),
    model BLOB NOT NULL,
    created TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
) STRICT;
CREATE TRIGGER classifiers_stale_on_object_insert AFTER INSERT ON objects
    BEGIN DELETE FROM classifiers; END;
CREATE TRIGGER classifiers_stale_on_object_delete AFTER DELETE ON objects
    BEGIN DELETE FROM classifiers; END;
CREATE TRIGGER classifiers_stale_on_view_insert AFTER INSERT ON views
    BEGIN DELETE FROM classifiers; END;
CREATE TRIGGER classifiers_stale_on_view_delete AFTER DELETE ON views
    BEGIN DELETE FROM classifiers; END;
"#,
    },
];

/// `PRAGMA user_version`.
///
/// # Errors
/// The SQLite error (e.g. `NotADatabase`).
pub fn user_version(conn: &Connection) -> rusqlite::Result<u32> {
    conn.pragma_query_value(None, "user_version", |r| r.get::<_, i64>(0))
        .map(|v| u32::try_from(v).unwrap_or(u32::MAX))
}

/// Applies the migrations after the file's version up to `target` (at most
/// [`LATEST_VERSION`]); returns the versions applied.
///
/// Exposed so tests and tools can build a file of an older version (`migrate(conn, 1)`)
/// and check the upgrade path.
///
/// # Errors
/// The SQLite error of the failing step (that step is rolled back; earlier ones stay).
pub fn migrate(conn: &mut Connection, target: u32) -> rusqlite::Result<Vec<u32>> {
    let mut applied = Vec::new();
    for m in MIGRATIONS.iter().filter(|m| m.version <= target) {
        let tx = conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
        // Re-read inside the write lock: another process may have migrated meanwhile.
        if user_version(&tx)? >= m.version {
            continue;
        }
        tx.execute_batch(m.sql)?;
        tx.execute(
            "INSERT INTO schema_migrations (version, name) VALUES (?1, ?2)",
            rusqlite::params![m.version, m.name],
        )?;
        tx.pragma_update(None, "user_version", m.version)?;
        tx.commit()?;
        applied.push(m.version);
    }
    Ok(applied)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn migrations_are_ordered_and_end_at_latest() {
        for (i, m) in MIGRATIONS.iter().enumerate() {
            assert_eq!(m.version as usize, i + 1, "migration {i} out of order");
        }
        assert_eq!(MIGRATIONS.last().map(|m| m.version), Some(LATEST_VERSION));
        assert_eq!(
            APPLICATION_ID, 1_296_126_546,
            "SQL literal in v1 must match"
        );
    }
}
