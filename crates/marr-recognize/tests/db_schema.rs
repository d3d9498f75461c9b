//! Schema versions and refusals: a v1 file upgrades to v2 with its data, a future version
//! is refused untouched, files that are not (our) databases are refused untouched.

#![allow(clippy::unwrap_used)] // test helpers

use marr_geom::{Point3, TriangleMesh};
use marr_recognize::db::{blob, schema, DbError, ModelDb, ModelStore, NewObject, ObjectSource};
use rusqlite::Connection;
use std::path::{Path, PathBuf};

fn tri() -> TriangleMesh {
    TriangleMesh::try_new(
        vec![
            Point3::origin(),
            Point3::new(0.01, 0.0, 0.0),
            Point3::new(0.0, 0.02, 0.0),
        ],
        vec![[0, 1, 2]],
    )
    .unwrap()
}

/// Bytes of `path` plus the names of its SQLite side files that exist.
fn snapshot(path: &Path) -> (Vec<u8>, Vec<PathBuf>) {
    let side: Vec<PathBuf> = ["-wal", "-shm", "-journal"]
        .iter()
        .map(|s| PathBuf::from(format!("{}{s}", path.display())))
        .filter(|p| p.exists())
        .collect();
    (std::fs::read(path).unwrap(), side)
}

#[test]
fn version_1_file_upgrades_to_the_latest_keeping_its_objects() {
    let dir = marr_testkit::temp_dir("db-migrate");
    let path = dir.join("v1.sqlite");
    let mesh = tri();
    {
        // A file as a v1 build wrote it.
        let mut conn = Connection::open(&path).unwrap();
        assert_eq!(schema::migrate(&mut conn, 1).unwrap(), vec![1]);
        assert_eq!(schema::user_version(&conn).unwrap(), 1);
        let source = serde_json::to_string(&ObjectSource::CadFile {
            path: "/cad/bracket.stl".into(),
            sha256: "ab".repeat(32),
            size_bytes: 684,
            format: "stl".into(),
        })
        .unwrap();
        conn.execute(
            "INSERT INTO objects (name, kind, source, source_unit, vertex_count, triangle_count,
                 surface_area, mesh_format, mesh)
             VALUES ('bracket', 'cad-file', ?1, 'mm', 3, 1, 1e-4, 1, ?2)",
            rusqlite::params![source, blob::encode_mesh(&mesh).unwrap()],
        )
        .unwrap();
        // No v2 column yet.
        assert!(conn.prepare("SELECT source_sha256 FROM objects").is_err());
    }
    let mut db = ModelDb::open(&path).unwrap();
    assert_eq!(db.schema_version().unwrap(), schema::LATEST_VERSION);
    assert_eq!(schema::LATEST_VERSION, 4);
    let rows = db.cosmos_index().unwrap();
    assert!(rows.views.is_empty());
    assert_eq!(
        rows.objects_without_views,
        ["bracket"],
        "v1 objects have no COSMOS views"
    );
    db.integrity_check().unwrap();
    let found = db.find_by_sha256(&"ab".repeat(32)).unwrap();
    assert_eq!(
        found.iter().map(|s| s.name.as_str()).collect::<Vec<_>>(),
        ["bracket"],
        "v2 backfills source_sha256 from the v1 source JSON"
    );
    let rec = db.get("bracket").unwrap().unwrap();
    assert_eq!(rec.source_unit, "mm");
    assert_eq!(db.mesh(rec.id).unwrap(), mesh);
    // New objects written by v2 are found by content too.
    db.add_object(&NewObject {
        name: "bracket-copy".into(),
        source: ObjectSource::CadFile {
            path: "/elsewhere/b.stl".into(),
            sha256: "ab".repeat(32),
            size_bytes: 684,
            format: "stl".into(),
        },
        source_unit: "mm".into(),
        mesh: &mesh,
    })
    .unwrap();
    assert_eq!(db.find_by_sha256(&"ab".repeat(32)).unwrap().len(), 2);
    drop(db);
    let conn = Connection::open(&path).unwrap();
    let log: Vec<(u32, String)> = conn
        .prepare("SELECT version, name FROM schema_migrations ORDER BY version")
        .unwrap()
        .query_map([], |r| Ok((r.get(0)?, r.get(1)?)))
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(log.iter().map(|l| l.0).collect::<Vec<_>>(), [1, 2, 3, 4]);
    // v4: the classifiers table and the triggers that drop a forest when objects change.
    let triggers: i64 = conn
        .query_row(
            "SELECT count(*) FROM sqlite_master WHERE type = 'trigger' AND tbl_name IN ('objects', 'views') AND sql LIKE '%classifiers%'",
            [],
            |r| r.get(0),
        )
        .unwrap();
    assert_eq!(triggers, 4);
    let plan: String = conn
        .query_row(
            "EXPLAIN QUERY PLAN SELECT id FROM objects WHERE source_sha256 = 'x'",
            [],
            |r| r.get(3),
        )
        .unwrap();
    assert!(plan.contains("objects_by_sha256"), "index used: {plan}");
    let mode: String = conn
        .query_row("PRAGMA journal_mode", [], |r| r.get(0))
        .unwrap();
    assert_eq!(mode, "wal");
    drop(conn);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_newer_schema_is_refused_and_left_untouched() {
    let dir = marr_testkit::temp_dir("db-future");
    let path = dir.join("future.sqlite");
    {
        let mut db = ModelDb::open(&path).unwrap();
        db.add_object(&NewObject {
            name: "t".into(),
            source: ObjectSource::Part {
                part: "tri".into(),
                params: serde_json::json!({}),
            },
            source_unit: "m".into(),
            mesh: &tri(),
        })
        .unwrap();
    }
    {
        let conn = Connection::open(&path).unwrap();
        conn.pragma_update(None, "user_version", 7).unwrap();
    }
    let before = snapshot(&path);
    assert!(before.1.is_empty(), "side files left: {:?}", before.1);
    let err = ModelDb::open(&path).unwrap_err();
    assert!(
        matches!(
            &err,
            DbError::SchemaTooNew { found: 7, supported: 4, path: p } if p == &path
        ),
        "{err}"
    );
    assert!(err.to_string().contains("upgrade marr"), "{err}");
    assert_eq!(
        snapshot(&path),
        before,
        "refused file must be byte-identical"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn files_that_are_not_model_databases_are_refused_and_untouched() {
    let dir = marr_testkit::temp_dir("db-notadb");
    // A PLY the user passed by mistake.
    let ply = dir.join("bunny.ply");
    std::fs::write(
        &ply,
        b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n0\n",
    )
    .unwrap();
    // A file with the SQLite magic and garbage after it.
    let garbage = dir.join("garbage.sqlite");
    let mut g = b"SQLite format 3\0".to_vec();
    g.extend((0..8192u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8));
    std::fs::write(&garbage, &g).unwrap();
    // Another application's SQLite database.
    let foreign = dir.join("other.db");
    {
        let conn = Connection::open(&foreign).unwrap();
        conn.execute_batch("CREATE TABLE t (x INTEGER); INSERT INTO t VALUES (1);")
            .unwrap();
    }
    for (path, what) in [(&ply, "ply"), (&garbage, "garbage"), (&foreign, "foreign")] {
        let before = snapshot(path);
        let err = ModelDb::open(path).unwrap_err();
        match what {
            "ply" => assert!(
                matches!(&err, DbError::NotADatabase { path: p, reason } if p == path && reason.contains("ply")),
                "{err}"
            ),
            "garbage" => assert!(
                matches!(&err, DbError::NotADatabase { .. } | DbError::Corrupt { .. }),
                "{err}"
            ),
            _ => assert!(
                matches!(
                    &err,
                    DbError::ForeignDatabase {
                        application_id: 0,
                        ..
                    }
                ),
                "{err}"
            ),
        }
        assert!(
            err.to_string().contains(&path.display().to_string()),
            "error names the file: {err}"
        );
        assert_eq!(
            snapshot(path),
            before,
            "{what}: file must be byte-identical, no side files"
        );
    }
    // A directory, and a missing file with open_existing (not created).
    assert!(matches!(
        ModelDb::open(&dir).unwrap_err(),
        DbError::NotADatabase { .. }
    ));
    let missing = dir.join("missing.sqlite");
    assert!(matches!(
        ModelDb::open_existing(&missing).unwrap_err(),
        DbError::NoSuchFile { .. }
    ));
    assert!(!missing.exists(), "open_existing must not create the file");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `/dev/null` (a character device) is refused before SQLite opens it, so no
/// `/dev/null-journal` is created beside it (issue 19).
#[cfg(unix)]
#[test]
fn a_device_is_not_a_database() {
    let journal = std::path::Path::new("/dev/null-journal");
    let had_journal = journal.exists();
    let err = ModelDb::open("/dev/null").unwrap_err();
    assert!(
        matches!(&err, DbError::NotADatabase { reason, .. } if reason.contains("character device")),
        "{err}"
    );
    if !had_journal {
        assert!(!journal.exists(), "/dev/null-journal created");
    }
}

#[test]
fn corrupt_mesh_blob_is_a_typed_error() {
    let dir = marr_testkit::temp_dir("db-badblob");
    let path = dir.join("m.sqlite");
    let id = {
        let mut db = ModelDb::open(&path).unwrap();
        db.add_object(&NewObject {
            name: "t".into(),
            source: ObjectSource::Part {
                part: "tri".into(),
                params: serde_json::json!({}),
            },
            source_unit: "m".into(),
            mesh: &tri(),
        })
        .unwrap()
    };
    {
        let conn = Connection::open(&path).unwrap();
        conn.execute("UPDATE objects SET mesh = substr(mesh, 1, 40)", [])
            .unwrap();
    }
    let db = ModelDb::open(&path).unwrap();
    let err = db.mesh(id).unwrap_err();
    assert!(
        matches!(
            err,
            DbError::BadBlob {
                what: "mesh",
                offset: 32,
                ..
            }
        ),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
