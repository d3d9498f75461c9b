//! The index cache in the model database: a cached load answers exactly as an uncached
//! one, a changed database is never answered from an old cache, and a cache that cannot be
//! used or written is a note, not an error.

#![allow(clippy::unwrap_used)]

use marr_geom::TriangleMesh;
use marr_recognize::db::{
    ModelDb, ModelStore, NewObject, NewView, ObjectSource, OpenMode, OpenOptions, StoredClassifier,
};
use marr_recognize::index_cache::{load_or_index, INDEX_KIND};
use marr_recognize::view_db::{view_entries, CLUSTER_CUT};
use marr_recognize::{IndexParams, RecognizeParams, Recognizer};
use marr_represent::cosmos::CosmosParams;
use marr_sim::view_sphere::{random_view, render_view_sphere, RandomViewParams, ViewSphereParams};

fn part(name: &str) -> TriangleMesh {
    marr_sim::parts::library()
        .into_iter()
        .find(|e| e.name == name)
        .unwrap()
        .spec
        .build()
        .unwrap()
        .mesh
}

fn add(db: &mut ModelDb, name: &str, views: usize) {
    let mesh = part(name);
    let vs = render_view_sphere(
        &mesh,
        &ViewSphereParams {
            views,
            ..Default::default()
        },
    )
    .unwrap();
    let imgs: Vec<&marr_geom::RangeImage> = vs.iter().map(|(i, _)| i).collect();
    let e = view_entries(&imgs, &CosmosParams::default(), CLUSTER_CUT);
    let new: Vec<NewView<'_>> = e
        .kept
        .iter()
        .map(|&k| NewView {
            image: &vs[k].0,
            noise: serde_json::json!({}),
            seed: vs[k].1,
            encoding: Default::default(),
        })
        .collect();
    db.add_object_with_views(
        &NewObject {
            name: name.into(),
            source: ObjectSource::Part {
                part: name.into(),
                params: serde_json::json!({}),
            },
            source_unit: "m".into(),
            mesh: &mesh,
        },
        &[],
        &new,
        Some(&e.cosmos),
    )
    .unwrap();
}

/// Everything an answer carries except the timings.
fn answer(rec: &Recognizer, name: &str, seed: u64) -> String {
    let (img, _) = random_view(&part(name), &RandomViewParams::default(), seed).unwrap();
    let mut r = rec.recognize(&img, &RecognizeParams::default()).unwrap();
    r.seconds = Default::default();
    serde_json::to_string(&r).unwrap()
}

#[test]
fn cached_loads_answer_as_uncached_ones_and_changes_rebuild_the_cache() {
    let dir = std::env::temp_dir().join(format!("marr-index-cache-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("views.sqlite");
    let mut db = ModelDb::open(&path).unwrap();
    add(&mut db, "block-holes", 24);
    add(&mut db, "cylinder", 24);
    let index = IndexParams::default();

    // First load: built and stored; second: from the cache, with the same index.
    let first = load_or_index(&mut db, &index).unwrap();
    assert!(!first.from_cache && first.stored, "{:?}", first.note);
    assert!(db.classifier(INDEX_KIND).unwrap().is_some());
    let second = load_or_index(&mut db, &index).unwrap();
    assert!(second.from_cache, "{:?}", second.note);
    let plain = Recognizer::from_store(&db).unwrap();
    for rec in [&first.recognizer, &second.recognizer] {
        assert_eq!(rec.views.len(), plain.views.len());
        assert_eq!(rec.leaves().len(), plain.leaves().len());
        for (a, b) in rec.leaves().iter().zip(plain.leaves()) {
            assert_eq!(
                (a.object, a.centroid, &a.views),
                (b.object, b.centroid, &b.views)
            );
        }
        for (a, b) in rec.views.iter().zip(&plain.views) {
            assert_eq!(a.features, b.features);
        }
        for (a, b) in rec.objects.iter().zip(&plain.objects) {
            assert_eq!(a.samples().unwrap(), b.samples().unwrap());
        }
    }
    // The answers, bit for bit (poses, scores, candidates).
    for (name, seed) in [("block-holes", 3), ("cylinder", 5)] {
        let want = answer(&plain, name, seed);
        assert_eq!(answer(&second.recognizer, name, seed), want, "{name}");
    }

    // Another leaf size does not use the cache (and replaces it).
    let other = load_or_index(&mut db, &IndexParams { leaf_views: 5 }).unwrap();
    assert!(!other.from_cache);
    assert!(other.note.unwrap().contains("leaves of 12 views"));

    // Adding an object drops the cache in the same transaction; the next load sees it.
    add(&mut db, "l-bracket", 24);
    assert!(db.classifier(INDEX_KIND).unwrap().is_none());
    let grown = load_or_index(&mut db, &index).unwrap();
    assert!(!grown.from_cache && grown.stored);
    assert_eq!(grown.recognizer.objects.len(), 3);

    // A corrupt blob is rebuilt, with a note.
    let mut c = db.classifier(INDEX_KIND).unwrap().unwrap();
    c.model.truncate(c.model.len() / 2);
    db.put_classifier(&StoredClassifier { ..c }).unwrap();
    let fixed = load_or_index(&mut db, &index).unwrap();
    assert!(!fixed.from_cache && fixed.stored);
    assert!(fixed.note.unwrap().contains("does not decode"));
    assert!(load_or_index(&mut db, &index).unwrap().from_cache);
    drop(db);

    // A database another process is writing (its write lock held past our busy timeout)
    // is indexed in memory, with a note saying nothing was cached.
    let locked = dir.join("locked.sqlite");
    {
        let mut db = ModelDb::open(&locked).unwrap();
        add(&mut db, "cylinder", 12);
    }
    let writer = rusqlite::Connection::open(&locked).unwrap();
    writer.execute_batch("BEGIN IMMEDIATE").unwrap();
    let mut db = ModelDb::open_with(
        &locked,
        &OpenOptions {
            mode: OpenMode::ExistingOnly,
            busy_timeout: std::time::Duration::from_millis(100),
            ..Default::default()
        },
    )
    .unwrap();
    let r = load_or_index(&mut db, &index).unwrap();
    assert!(!r.from_cache && !r.stored);
    assert!(r.note.unwrap().contains("not cached"));
    assert_eq!(r.recognizer.objects.len(), 1);
    writer.execute_batch("ROLLBACK").unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}
