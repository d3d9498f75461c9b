//! Object classification from texlet relation histograms (seed 004 §5.2): the database's
//! random forest (trained on first use, [`marr_recognize::classifier_store`]) applied to
//! one view or to several registered views combined (the paper's multi-camera cell).

use crate::pipelines::recognize::QueryView;
use marr_geom::{Isometry3, RangeImage};
use marr_recognize::classifier_store::{load_or_train, ClassifierSetup, ForestOrigin};
use marr_recognize::classify::{
    multi_view_histograms, view_histograms, Classification, ClassifyError, TrainingSummary,
};
use marr_recognize::db::ModelDb;
use serde::Serialize;
use std::path::Path;

/// What `marr classify` reports (the JSON schema of `--json`).
#[derive(Debug, Clone, Serialize)]
pub struct ClassifyReport {
    /// The most probable object.
    pub object: Option<String>,
    /// Every enrolled object with its probability, most probable first.
    pub probabilities: Vec<ClassProbability>,
    /// Whether the answer is doubtful (possibly an object not in the database).
    pub low_confidence: bool,
    /// Why it is doubtful.
    pub reason: Option<String>,
    /// The relations that mattered most (the forest's block importances), largest first.
    pub relations: Vec<marr_recognize::classify::RelationImportance>,
    /// Histogram distance of the query to the nearest training view of the answer.
    pub nearest_training_distance: f64,
    /// Views combined into the query.
    pub views: usize,
    /// Texlets in the query's histograms (after subsampling) and before.
    pub texlets: usize,
    /// Texlets available before subsampling.
    pub texlets_available: usize,
    /// Whether colour was used (the database's simulated views have none: `false`).
    pub used_color: bool,
    /// The forest: trained now or loaded, training views, out-of-bag accuracy.
    pub forest: ForestReport,
    /// Seconds: query features, classification.
    pub seconds: ClassifySeconds,
}

/// One class probability.
#[derive(Debug, Clone, Serialize)]
pub struct ClassProbability {
    /// Object name.
    pub object: String,
    /// Vote share of the forest's trees.
    pub probability: f64,
}

/// The forest behind an answer.
#[derive(Debug, Clone, Serialize)]
pub struct ForestReport {
    /// How it was obtained.
    pub origin: ForestOrigin,
    /// What training measured.
    pub training: TrainingSummary,
    /// Trees.
    pub trees: usize,
    /// Objects it discriminates.
    pub classes: Vec<String>,
}

/// Wall-clock seconds.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct ClassifySeconds {
    /// Loading or training the forest.
    pub forest: f64,
    /// The query's texlets and histograms.
    pub features: f64,
    /// The forest's vote and the novelty test.
    pub classify: f64,
}

/// Errors of the classification pipeline.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ClassifyPipelineError {
    /// Database, features or forest.
    #[error(transparent)]
    Classify(#[from] ClassifyError),
    /// No query view.
    #[error("no query view given")]
    NoQuery,
}

/// Classifies one view or several registered views (`world_from_sensor` each) against the
/// forest of the database at `db_path`, training and storing it first when the database
/// has none for `setup`. `progress(done, total)` reports training views.
///
/// # Errors
/// [`ClassifyPipelineError::NoQuery`]; the database's errors; [`ClassifyError::TooFewClasses`]
/// for a database of one object; the query's feature errors (too few texlets).
pub fn classify_views(
    db_path: &Path,
    queries: &[(QueryView, Isometry3<f64>)],
    setup: &ClassifierSetup,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<ClassifyReport, ClassifyPipelineError> {
    if queries.is_empty() {
        return Err(ClassifyPipelineError::NoQuery);
    }
    let t0 = std::time::Instant::now();
    let mut db = ModelDb::open_existing(db_path).map_err(ClassifyError::from)?;
    let (forest, origin) = load_or_train(&mut db, setup, progress)?;
    let forest_s = t0.elapsed().as_secs_f64();
    let t1 = std::time::Instant::now();
    // Each query's frame: its view frame mapped into the input's, then by the given pose.
    let views: Vec<(&RangeImage, Isometry3<f64>)> = queries
        .iter()
        .map(|(q, world_from_file)| (&q.image, world_from_file * q.file_from_query))
        .collect();
    let h = if views.len() == 1 {
        view_histograms(views[0].0, &setup.features)?
    } else {
        multi_view_histograms(&views, &setup.features)?
    };
    let features_s = t1.elapsed().as_secs_f64();
    let t2 = std::time::Instant::now();
    let c: Classification = forest.classify(&h)?;
    Ok(ClassifyReport {
        object: c.object,
        probabilities: c
            .probabilities
            .into_iter()
            .map(|(object, probability)| ClassProbability {
                object,
                probability,
            })
            .collect(),
        low_confidence: c.low_confidence,
        reason: c.reason,
        relations: c.relations,
        nearest_training_distance: c.nearest_training_distance,
        views: views.len(),
        texlets: h.texlets,
        texlets_available: h.texlets_available,
        used_color: c.used_color,
        forest: ForestReport {
            origin,
            training: forest.summary.clone(),
            trees: forest.tree_count(),
            classes: forest.classes.clone(),
        },
        seconds: ClassifySeconds {
            forest: forest_s,
            features: features_s,
            classify: t2.elapsed().as_secs_f64(),
        },
    })
}
