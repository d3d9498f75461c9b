//! The recognizer's index, cached in the model database so that a one-shot `marr recognize`
//! does not rebuild it.
//!
//! Loading a database of 3,813 views used to take 0.23-0.41 s of a 0.8-1.0 s one-shot query
//! (measured on the 12 shared meshes): reading 35 MB of feature text from SQLite, parsing
//! it as JSON, splitting the stored clusters into leaves ([`IndexParams::leaf_views`]) and
//! sampling the model surfaces of the candidate objects. All of that is derived from the
//! stored views, so the first load stores it as one binary blob (postcard) in the
//! database's `classifiers` table, under the kind [`INDEX_KIND`]; later loads read the
//! small rows (poses, moments) and that blob only: each view's cluster is in the blob too,
//! because the `cluster` column is stored after the features' text and reading it reads
//! the text (measured: the rows query took 7 % of a one-shot query's CPU until then).
//!
//! The cache cannot go stale: the schema-v4 triggers delete every row of `classifiers` in
//! the transaction that adds or removes an object or a view, and a blob is used only when
//! its format ([`INDEX_FORMAT`]), its leaf size and the exact list of object and view ids
//! match the database; otherwise the index is rebuilt from the stored features and the
//! cache replaced. A database that cannot be written (read-only file, locked by another
//! writer) is indexed in memory as before and [`LoadedIndex::note`] says why nothing was
//! cached. The answers do not change: the cached features are the stored ones decoded, and
//! the cached samples are the deterministic [`SurfaceSamples::of`] (a test compares a cached
//! and an uncached recognition bit for bit).

use crate::db::{CosmosIndexRows, ModelStore, StoredClassifier};
use crate::recognizer::{IndexParams, IndexedCluster, RecognizeError, Recognizer, SurfaceSamples};
use marr_represent::cosmos::CosmosView;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// The `classifiers.kind` under which the index is cached.
pub const INDEX_KIND: &str = "cosmos-index";

/// Version of the cached blob's layout and of what it derives from (the surface sampling
/// and the leaf split); a blob of another format is rebuilt.
pub const INDEX_FORMAT: u32 = 2;

#[derive(Serialize, Deserialize)]
struct Blob {
    format: u32,
    leaf_views: usize,
    object_ids: Vec<i64>,
    view_ids: Vec<i64>,
    /// Each view's stored cluster (not read with the rows: module docs).
    view_clusters: Vec<usize>,
    features: Vec<CosmosView>,
    samples: Vec<Option<SurfaceSamples>>,
    leaves: Vec<Leaf>,
}

#[derive(Serialize, Deserialize)]
struct Leaf {
    object: usize,
    centroid: [f64; 10],
    views: Vec<usize>,
}

/// A loaded index and where it came from.
pub struct LoadedIndex {
    /// The recognizer.
    pub recognizer: Recognizer,
    /// Whether the database's cache was used.
    pub from_cache: bool,
    /// Whether this load stored a new cache.
    pub stored: bool,
    /// Why a cache was not used or not stored, when it was not.
    pub note: Option<String>,
    /// Time spent loading (seconds).
    pub seconds: f64,
}

/// Object ids in the order the recognizer indexes them (first appearance in the rows).
fn object_order(rows: &CosmosIndexRows) -> Vec<i64> {
    let mut ids: Vec<i64> = Vec::new();
    for r in &rows.views {
        if !ids.contains(&r.object.0) {
            ids.push(r.object.0);
        }
    }
    ids
}

/// Decodes a cached blob for these rows, or says why it does not fit them.
fn decode(model: &[u8], rows: &CosmosIndexRows, index: &IndexParams) -> Result<Blob, String> {
    let blob: Blob = postcard::from_bytes(model).map_err(|e| format!("does not decode: {e}"))?;
    if blob.format != INDEX_FORMAT {
        return Err(format!(
            "format {} (this marr writes {INDEX_FORMAT})",
            blob.format
        ));
    }
    if blob.leaf_views != index.leaf_views {
        return Err(format!(
            "leaves of {} views (asked for {})",
            blob.leaf_views, index.leaf_views
        ));
    }
    let view_ids: Vec<i64> = rows.views.iter().map(|r| r.view.0).collect();
    let object_ids = object_order(rows);
    if blob.view_ids != view_ids
        || blob.object_ids != object_ids
        || blob.features.len() != view_ids.len()
        || blob.view_clusters.len() != view_ids.len()
        || blob.samples.len() != object_ids.len()
    {
        return Err("made for other views".into());
    }
    let bad_leaf = blob.leaves.iter().any(|l| {
        l.object >= object_ids.len()
            || l.views.is_empty()
            || l.views.iter().any(|&v| v >= view_ids.len())
    });
    if blob.leaves.is_empty() || bad_leaf {
        return Err("its leaves do not index these views".into());
    }
    Ok(blob)
}

/// The blob caching `rec`'s index (every object's surface samples drawn first);
/// `rows_clusters` are the stored clusters of its views, in order.
fn encode(
    rec: &Recognizer,
    rows_clusters: Vec<usize>,
    index: &IndexParams,
) -> Result<Vec<u8>, String> {
    let samples: Vec<Option<SurfaceSamples>> = rec
        .objects
        .par_iter()
        .map(|o| o.samples().ok().cloned())
        .collect();
    let blob = Blob {
        format: INDEX_FORMAT,
        leaf_views: index.leaf_views,
        object_ids: rec.objects.iter().map(|o| o.id.0).collect(),
        view_ids: rec.views.iter().map(|v| v.view.0).collect(),
        view_clusters: rows_clusters,
        features: rec.views.iter().map(|v| v.features.clone()).collect(),
        samples,
        leaves: rec
            .leaves()
            .iter()
            .map(|l| Leaf {
                object: l.object,
                centroid: l.centroid,
                views: l.views.clone(),
            })
            .collect(),
    };
    postcard::to_stdvec(&blob).map_err(|e| e.to_string())
}

/// Loads the recognizer of `store` from its index cache, or builds it
/// ([`Recognizer::from_store_with`]) and stores the cache (module docs).
///
/// # Errors
/// As [`Recognizer::from_store_with`]. A cache that does not fit, or that cannot be
/// written, is not an error ([`LoadedIndex::note`]).
pub fn load_or_index(
    store: &mut impl ModelStore,
    index: &IndexParams,
) -> Result<LoadedIndex, RecognizeError> {
    let t = Instant::now();
    let mut note = None;
    if let Some(cached) = store.classifier(INDEX_KIND)? {
        let mut rows = store.cosmos_index_without_features()?;
        match decode(&cached.model, &rows, index) {
            Ok(blob) => {
                for (r, &c) in rows.views.iter_mut().zip(&blob.view_clusters) {
                    r.cluster = c;
                }
                let mut rec =
                    Recognizer::from_rows(store, rows, Some((blob.features, blob.samples)))?;
                rec.set_leaves(
                    blob.leaves
                        .into_iter()
                        .map(|l| IndexedCluster {
                            object: l.object,
                            centroid: l.centroid,
                            views: l.views,
                        })
                        .collect(),
                );
                return Ok(LoadedIndex {
                    recognizer: rec,
                    from_cache: true,
                    stored: false,
                    note: None,
                    seconds: t.elapsed().as_secs_f64(),
                });
            }
            Err(why) => note = Some(format!("the stored index cache was not used: {why}")),
        }
    }
    let rows = store.cosmos_index()?;
    let rows_clusters: Vec<usize> = rows.views.iter().map(|r| r.cluster).collect();
    let rec = Recognizer::from_rows_with(store, rows, index)?;
    let stored = match encode(&rec, rows_clusters, index).and_then(|model| {
        store
            .put_classifier(&StoredClassifier {
                kind: INDEX_KIND.into(),
                params: serde_json::json!({
                    "format": INDEX_FORMAT,
                    "leaf_views": index.leaf_views,
                }),
                summary: serde_json::json!({
                    "bytes": model.len(),
                    "leaves": rec.leaves().len(),
                }),
                objects: rec.objects.len(),
                views: rec.views.len(),
                model,
                created: String::new(),
            })
            .map_err(|e| e.to_string())
    }) {
        Ok(()) => true,
        Err(e) => {
            note = Some(format!("the index was not cached in the database: {e}"));
            false
        }
    };
    Ok(LoadedIndex {
        recognizer: rec,
        from_cache: false,
        stored,
        note,
        seconds: t.elapsed().as_secs_f64(),
    })
}
