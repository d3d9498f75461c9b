//! The relation-histogram forest of a model database: trained on first use from the views
//! the database already stores, kept in it (schema v4 `classifiers`), dropped by the
//! database itself whenever objects or views are added or removed (`marr db add`
//! invalidates it), and retrained when asked for other parameters.

use crate::classify::{
    object_training_views, view_texlets, ClassifyError, ForestParams, RelationForest,
    ViewFeatureParams,
};
use crate::db::{ModelStore, StoredClassifier};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The `classifiers.kind` of the relation forest.
pub const RELATION_FOREST_KIND: &str = "relation-forest";

/// Everything that decides what the stored forest is: the view features, the training
/// set and the forest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassifierSetup {
    /// Views to histograms.
    pub features: ViewFeatureParams,
    /// Three-view training combinations per object, as a share of its stored views
    /// (default 0.5: 160 triples beside the 320 single views of a default `marr db add`).
    pub triples_per_view: f64,
    /// The forest.
    pub forest: ForestParams,
}

impl Default for ClassifierSetup {
    fn default() -> Self {
        Self {
            features: ViewFeatureParams::default(),
            triples_per_view: 0.5,
            forest: ForestParams::default(),
        }
    }
}

/// How the forest was obtained.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ForestOrigin {
    /// `true` when it was trained by this call (and stored), `false` when loaded.
    pub trained_now: bool,
    /// Seconds spent computing the training views' histograms (0 when loaded).
    pub histogram_seconds: f64,
    /// Training views per object whose histograms could not be computed (too few texlets),
    /// with the object's name.
    pub skipped_views: Vec<(String, usize)>,
    /// Objects and views in the database.
    pub objects: usize,
    /// Views in the database.
    pub views: usize,
}

/// Trains a forest on every stored view of every object (one class per object).
/// `progress(done, total)` is called after each object's views.
///
/// # Errors
/// [`ClassifyError::TooFewClasses`] for a database of fewer than two objects with views;
/// [`ClassifyError::Db`]; the forest's errors.
pub fn train_from_store(
    store: &dyn ModelStore,
    setup: &ClassifierSetup,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<(RelationForest, ForestOrigin), ClassifyError> {
    let t0 = std::time::Instant::now();
    let objects = store.list()?;
    let total_views: usize = objects.iter().map(|o| o.view_count).sum();
    let mut train = Vec::new();
    let mut skipped = Vec::new();
    let mut done = 0;
    for o in &objects {
        let views = store.views(o.id)?;
        let texlets: Vec<Option<(Vec<marr_ecv::Texlet>, marr_geom::Isometry3<f64>)>> = views
            .par_iter()
            .map(|v| {
                view_texlets(&v.image, &setup.features)
                    .ok()
                    .filter(|t| t.len() >= setup.features.histograms.min_texlets)
                    .map(|t| (t, v.info.world_from_sensor))
            })
            .collect();
        let bad = texlets.iter().filter(|t| t.is_none()).count();
        if bad > 0 {
            skipped.push((o.name.clone(), bad));
        }
        let usable: Vec<_> = texlets.into_iter().flatten().collect();
        let triples = (setup.triples_per_view.max(0.0) * usable.len() as f64).round() as usize;
        train.extend(object_training_views(
            &o.name,
            &usable,
            triples,
            &setup.features,
            setup.forest.seed ^ o.id.0 as u64,
        ));
        done += views.len();
        progress(done, total_views);
    }
    let histogram_seconds = t0.elapsed().as_secs_f64();
    let with_views = objects.iter().filter(|o| o.view_count > 0).count();
    if with_views < 2 {
        return Err(ClassifyError::TooFewClasses { found: with_views });
    }
    let forest = RelationForest::train(&train, &setup.forest)?;
    Ok((
        forest,
        ForestOrigin {
            trained_now: true,
            histogram_seconds,
            skipped_views: skipped,
            objects: objects.len(),
            views: total_views,
        },
    ))
}

/// The database's forest for `setup`: the stored one when it was trained with the same
/// setup on the database as it is, else a new one trained by [`train_from_store`] and
/// stored.
///
/// # Errors
/// As [`train_from_store`]; [`ClassifyError::BadModel`] is not returned for a stored
/// forest that does not decode: it is retrained and replaced.
pub fn load_or_train(
    store: &mut dyn ModelStore,
    setup: &ClassifierSetup,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<(RelationForest, ForestOrigin), ClassifyError> {
    let params = serde_json::to_value(setup).map_err(|e| ClassifyError::Fit(e.to_string()))?;
    if let Some(stored) = store.classifier(RELATION_FOREST_KIND)? {
        if stored.params == params {
            if let Ok(forest) = RelationForest::from_bytes(&stored.model) {
                return Ok((
                    forest,
                    ForestOrigin {
                        trained_now: false,
                        histogram_seconds: 0.0,
                        skipped_views: Vec::new(),
                        objects: stored.objects,
                        views: stored.views,
                    },
                ));
            }
        }
    }
    let (forest, origin) = train_from_store(store, setup, progress)?;
    store.put_classifier(&StoredClassifier {
        kind: RELATION_FOREST_KIND.into(),
        params,
        summary: serde_json::to_value(&forest.summary)
            .map_err(|e| ClassifyError::Fit(e.to_string()))?,
        objects: origin.objects,
        views: origin.views,
        model: forest.to_bytes()?,
        created: String::new(),
    })?;
    Ok((forest, origin))
}
