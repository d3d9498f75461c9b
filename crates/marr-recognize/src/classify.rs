//! View-invariant object classification from relation histograms (seed 004 §5.2 and its
//! reference [58]): a random forest over the texlet relation histograms of
//! [`marr_ecv::histogram`], trained on labelled views, answering with the class
//! probabilities and the relations that mattered most.
//!
//! **The forest.** The CART trees are `linfa-trees` (rust-ml's maintained decision trees,
//! Gini splits, grown to purity). The ensemble around them is written here, about 100
//! lines: each tree is grown on a bootstrap sample of the training views and a random
//! subset of the histogram bins (Ho's random subspaces, 1998, as `linfa-ensemble` does), the
//! class probabilities are the trees' vote shares, the out-of-bag votes give an honest
//! training accuracy, and the impurity decrease of each bin, summed over trees and blocks,
//! says which relations mattered. Why not a crate's forest: `smartcore` 0.7's
//! `RandomForestClassifier` returns neither probabilities nor importances, and
//! `linfa-ensemble` 0.8 fits the trees one after another and panics on a tree's fit error;
//! here trees grow in parallel (rayon) and errors are typed. Breiman's per-split feature
//! sampling is not available through `linfa-trees`' public API: per-tree subspaces are the
//! deviation.
//!
//! **Views to histograms** ([`view_histograms`]): 3D texlets of the view
//! ([`marr_ecv::extract_texlets`], without the Monte Carlo covariances, which the
//! histograms do not use), on a hexagonal grid whose spacing adapts to the view so that
//! the object gets about [`ViewFeatureParams::target_texlets`] texlets whatever the image
//! size and distance (a fixed 10 px grid gives 100 texlets on a database view and 600 on a
//! close query; normalised histograms of so different sample sizes differ by their noise).
//!
//! **Unknown objects.** A forest always names one of its classes. [`RelationForest`] keeps
//! the training histograms and flags an answer as low-confidence when the winning
//! probability is below [`ForestParams::min_probability`] or when the query is farther
//! (histogram distance) from every training view of the winning class than
//! [`ForestParams::novelty_factor`] times the 95th percentile of the training views'
//! distances to their nearest other view of the same class.

use marr_ecv::histogram::{
    chi_squared, combined_relation_histograms, BlockKind, HistogramParams, RelationHistograms,
};
use marr_ecv::{extract_texlets, EcvError, Texlet, TexletParams};
use marr_geom::{Isometry3, RangeImage};
use ndarray::{Array1, Array2};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Errors of training and classification.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ClassifyError {
    /// Fewer than two classes: nothing to discriminate.
    #[error("{found} object(s) to train on: classification needs at least 2 objects to discriminate between")]
    TooFewClasses {
        /// Classes with training views.
        found: usize,
    },
    /// No usable training view at all, or a class without one.
    #[error("no usable training view for {class:?}: {reason}")]
    NoTrainingViews {
        /// The class.
        class: String,
        /// Why.
        reason: String,
    },
    /// A feature vector of another length than the forest's.
    #[error("feature vector of {found} values, the forest expects {expected}")]
    FeatureLength {
        /// Given.
        found: usize,
        /// Expected.
        expected: usize,
    },
    /// The view gave no histograms (too few texlets, bad image).
    #[error("view features: {0}")]
    Ecv(#[from] EcvError),
    /// A parameter is out of range.
    #[error("invalid parameter {name}: {reason}")]
    InvalidParameter {
        /// Field name.
        name: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A stored forest does not decode.
    #[error("corrupt relation forest at byte {offset}: {detail}")]
    BadModel {
        /// Byte offset.
        offset: usize,
        /// What is wrong.
        detail: String,
    },
    /// The model database failed.
    #[error(transparent)]
    Db(#[from] crate::db::DbError),
    /// A tree failed to fit.
    #[error("fitting a tree: {0}")]
    Fit(String),
}

/// How a view becomes relation histograms ([`view_histograms`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewFeatureParams {
    /// Texlets aimed at on the object: the hexagonal grid spacing is chosen so that the
    /// valid pixels hold about this many cells (default 400).
    pub target_texlets: usize,
    /// Smallest and largest grid spacing (pixels; default 4 to 12).
    pub spacing_px: (f64, f64),
    /// Smallest texlet patch radius (pixels; default 3): the paper's radius is 0.6 of the
    /// spacing, but a patch must hold the RANSAC's `min_points` (10) pixels. Measured: a
    /// 91 mm plate 2.3 m away (3,306 valid pixels) got 0 texlets with 1.8 px patches.
    pub min_patch_radius_px: f64,
    /// The histograms.
    pub histograms: HistogramParams,
}

impl Default for ViewFeatureParams {
    fn default() -> Self {
        Self {
            target_texlets: 400,
            spacing_px: (4.0, 12.0),
            min_patch_radius_px: 3.0,
            histograms: HistogramParams::default(),
        }
    }
}

/// The texlet parameters [`view_histograms`] uses on `img`: the paper's (§4.1) but for the
/// grid spacing (module docs) and no Monte Carlo covariance.
pub fn texlet_params_for(img: &RangeImage, params: &ViewFeatureParams) -> TexletParams {
    let valid = img.valid.iter().filter(|v| **v).count().max(1) as f64;
    // A hexagonal cell of spacing s covers s^2 sqrt(3) / 2 pixels.
    let s = (valid / (params.target_texlets.max(1) as f64 * 0.866))
        .sqrt()
        .clamp(params.spacing_px.0, params.spacing_px.1);
    TexletParams {
        spacing_px: s,
        patch_radius_px: (0.6 * s).max(params.min_patch_radius_px),
        monte_carlo_samples: 0,
        ..TexletParams::default()
    }
}

/// The 3D texlets of a view for classification (sensor frame).
///
/// # Errors
/// [`ClassifyError::Ecv`] for an image the texlet stage cannot use.
pub fn view_texlets(
    img: &RangeImage,
    params: &ViewFeatureParams,
) -> Result<Vec<Texlet>, ClassifyError> {
    Ok(extract_texlets(img, &texlet_params_for(img, params))?.texlets)
}

/// Relation histograms of one view ([`view_texlets`], then
/// [`marr_ecv::histogram::relation_histograms`]).
///
/// # Errors
/// [`ClassifyError::Ecv`]: an unusable image or too few texlets.
pub fn view_histograms(
    img: &RangeImage,
    params: &ViewFeatureParams,
) -> Result<RelationHistograms, ClassifyError> {
    let t = view_texlets(img, params)?;
    Ok(combined_relation_histograms(
        &[(&t, Isometry3::identity())],
        &params.histograms,
    )?)
}

/// Relation histograms of several registered views, each with its `world_from_sensor`
/// (§5.2's multi-camera cell): texlets of all views in one frame, pairs across views too.
///
/// # Errors
/// As [`view_histograms`].
pub fn multi_view_histograms(
    views: &[(&RangeImage, Isometry3<f64>)],
    params: &ViewFeatureParams,
) -> Result<RelationHistograms, ClassifyError> {
    let texlets: Vec<(Vec<Texlet>, Isometry3<f64>)> = views
        .iter()
        .map(|(img, pose)| Ok((view_texlets(img, params)?, *pose)))
        .collect::<Result<_, ClassifyError>>()?;
    let refs: Vec<(&[Texlet], Isometry3<f64>)> =
        texlets.iter().map(|(t, p)| (t.as_slice(), *p)).collect();
    Ok(combined_relation_histograms(&refs, &params.histograms)?)
}

/// The training views of one object from its views' texlets (each with its
/// `world_from_sensor`): every view alone, plus `triples` combinations of three distinct
/// views drawn with `seed` (§5.2: the classifier of [58] is trained and tested on one and on
/// three views; a forest trained on single views only put 25 of 30 three-view queries of the
/// built-in parts right, see `tests/classify_sim.rs`). Views with too few texlets are left
/// out.
pub fn object_training_views(
    class: &str,
    views: &[(Vec<Texlet>, Isometry3<f64>)],
    triples: usize,
    params: &ViewFeatureParams,
    seed: u64,
) -> Vec<TrainingView> {
    let mut out: Vec<TrainingView> = views
        .par_iter()
        .filter_map(|(t, pose)| {
            combined_relation_histograms(&[(t.as_slice(), *pose)], &params.histograms).ok()
        })
        .map(|h| TrainingView {
            class: class.to_string(),
            histograms: h,
        })
        .collect();
    if views.len() >= 3 {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let picks: Vec<Vec<usize>> = (0..triples)
            .map(|_| rand::seq::index::sample(&mut rng, views.len(), 3).into_vec())
            .collect();
        out.par_extend(picks.par_iter().filter_map(|p| {
            let refs: Vec<(&[Texlet], Isometry3<f64>)> = p
                .iter()
                .map(|&i| (views[i].0.as_slice(), views[i].1))
                .collect();
            combined_relation_histograms(&refs, &params.histograms)
                .ok()
                .map(|h| TrainingView {
                    class: class.to_string(),
                    histograms: h,
                })
        }));
    }
    out
}

/// Forest parameters. Reference [58] of seed 004 names a random forest without its
/// settings; these are the usual ones (Breiman 2001: many fully grown trees).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ForestParams {
    /// Trees (default 100).
    pub trees: usize,
    /// Share of the histogram bins each tree sees (default 0.33).
    pub feature_share: f64,
    /// Seed of the bootstrap and the bin subsets.
    pub seed: u64,
    /// Answers whose winning vote share is below this are flagged low-confidence
    /// (default 0.4).
    pub min_probability: f64,
    /// Novelty factor of the unknown-object test (module docs; default 2).
    pub novelty_factor: f64,
}

impl Default for ForestParams {
    fn default() -> Self {
        Self {
            trees: 100,
            feature_share: 0.33,
            seed: 0,
            min_probability: 0.4,
            novelty_factor: 2.0,
        }
    }
}

impl ForestParams {
    fn validate(&self) -> Result<(), ClassifyError> {
        let bad = |name: &'static str, reason: String| {
            Err(ClassifyError::InvalidParameter { name, reason })
        };
        if self.trees == 0 {
            return bad("trees", "0 (at least 1)".into());
        }
        if !(self.feature_share > 0.0 && self.feature_share <= 1.0) {
            return bad(
                "feature_share",
                format!("{} (in (0, 1])", self.feature_share),
            );
        }
        if !(self.novelty_factor.is_finite() && self.novelty_factor > 0.0) {
            return bad("novelty_factor", format!("{} (> 0)", self.novelty_factor));
        }
        Ok(())
    }
}

/// One training view: its class and histograms.
#[derive(Debug, Clone)]
pub struct TrainingView {
    /// Class (object name).
    pub class: String,
    /// The view's relation histograms.
    pub histograms: RelationHistograms,
}

/// How much one relation block mattered (impurity decrease summed over its bins and the
/// trees, normalised so all blocks sum to 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RelationImportance {
    /// Block name (`angle_vs_normal_distance`, ...).
    pub relation: String,
    /// Share of the forest's impurity decrease.
    pub importance: f64,
}

/// What training measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingSummary {
    /// Training views per class (in [`RelationForest::classes`] order).
    pub views_per_class: Vec<usize>,
    /// Out-of-bag accuracy: each view classified by the trees that did not see it.
    pub oob_accuracy: f64,
    /// Block importances, largest first.
    pub relations: Vec<RelationImportance>,
    /// Novelty threshold (histogram distance, module docs).
    pub novelty_distance: f64,
    /// Seconds spent fitting.
    pub fit_seconds: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct Tree {
    features: Vec<usize>,
    tree: linfa_trees::DecisionTree<f64, usize>,
}

/// A trained random forest over relation histograms.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RelationForest {
    /// Class names (object names), the forest's labels `0..n`.
    pub classes: Vec<String>,
    /// The histogram blocks of the feature vector, in order.
    pub blocks: Vec<BlockKind>,
    /// Parameters it was trained with.
    pub params: ForestParams,
    /// What training measured.
    pub summary: TrainingSummary,
    trees: Vec<Tree>,
    /// Training histograms (for the novelty test): label and features (as f32 to halve the
    /// stored size; the distance needs no more). Stored beside the JSON in
    /// [`RelationForest::to_bytes`].
    #[serde(skip)]
    train: Vec<(usize, Vec<f32>)>,
}

/// The answer for one query.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Classification {
    /// The most probable object (`None` only when the forest has no classes).
    pub object: Option<String>,
    /// Every class with its probability (vote share), most probable first.
    pub probabilities: Vec<(String, f64)>,
    /// Whether the answer is doubtful (low vote share or an unfamiliar view: possibly an
    /// object that is not in the database).
    pub low_confidence: bool,
    /// Why it is doubtful.
    pub reason: Option<String>,
    /// Histogram distance of the query to the nearest training view of the answer.
    pub nearest_training_distance: f64,
    /// The relations that mattered most (forest-wide importances), largest first.
    pub relations: Vec<RelationImportance>,
    /// Whether the colour blocks were used.
    pub used_color: bool,
}

/// The mean [`chi_squared`] distance over the blocks of two feature vectors laid out with
/// `widths` (as [`marr_ecv::histogram::histogram_distance`] over whole histograms).
fn distance_f32(a: &[f32], b: &[f64], widths: &[usize]) -> f64 {
    let mut off = 0;
    let mut sum = 0.0;
    for &w in widths {
        sum += chi_squared(&a[off..off + w], &b[off..off + w]);
        off += w;
    }
    sum / widths.len().max(1) as f64
}

impl RelationForest {
    /// Trains a forest on labelled views. The feature vector is the geometric blocks, plus
    /// the colour blocks when every training view has colour.
    ///
    /// # Errors
    /// [`ClassifyError::TooFewClasses`] with fewer than two classes;
    /// [`ClassifyError::InvalidParameter`]; [`ClassifyError::Fit`].
    pub fn train(views: &[TrainingView], params: &ForestParams) -> Result<Self, ClassifyError> {
        params.validate()?;
        let t0 = std::time::Instant::now();
        let mut classes: Vec<String> = views.iter().map(|v| v.class.clone()).collect();
        classes.sort();
        classes.dedup();
        if classes.len() < 2 {
            return Err(ClassifyError::TooFewClasses {
                found: classes.len(),
            });
        }
        let color = views.iter().all(|v| v.histograms.has_color);
        let mut blocks: Vec<BlockKind> = BlockKind::GEOMETRIC.to_vec();
        if color {
            blocks.extend(BlockKind::APPEARANCE);
        }
        let rows: Vec<(usize, Vec<f64>)> = views
            .iter()
            .filter_map(|v| {
                let label = classes.binary_search(&v.class).ok()?;
                Some((label, v.histograms.features(&blocks)?))
            })
            .collect();
        let n = rows.len();
        let p = rows.first().map_or(0, |r| r.1.len());
        let mut views_per_class = vec![0usize; classes.len()];
        for (l, _) in &rows {
            views_per_class[*l] += 1;
        }
        let x = Array2::from_shape_fn((n, p), |(i, j)| rows[i].1[j]);
        let y: Vec<usize> = rows.iter().map(|r| r.0).collect();
        let m = ((p as f64 * params.feature_share).ceil() as usize).clamp(1, p);
        // Each tree's bootstrap and bin subset from its own seeded stream (thread-count
        // independent).
        let fitted: Vec<(Tree, Vec<bool>)> = (0..params.trees)
            .into_par_iter()
            .map(|t| {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(
                    params.seed ^ (t as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
                );
                let mut in_bag = vec![false; n];
                let sample: Vec<usize> = (0..n)
                    .map(|_| {
                        let i = rng.random_range(0..n);
                        in_bag[i] = true;
                        i
                    })
                    .collect();
                let mut feats: Vec<usize> = rand::seq::index::sample(&mut rng, p, m).into_vec();
                feats.sort_unstable();
                let xs = Array2::from_shape_fn((n, m), |(i, j)| x[(sample[i], feats[j])]);
                let ys = Array1::from_iter(sample.iter().map(|&i| y[i]));
                let ds = linfa::Dataset::new(xs, ys);
                use linfa::traits::Fit;
                let tree = linfa_trees::DecisionTree::params()
                    .split_quality(linfa_trees::SplitQuality::Gini)
                    .max_depth(None)
                    .min_weight_split(2.0)
                    .min_weight_leaf(1.0)
                    .fit(&ds)
                    .map_err(|e| ClassifyError::Fit(e.to_string()))?;
                Ok((
                    Tree {
                        features: feats,
                        tree,
                    },
                    in_bag,
                ))
            })
            .collect::<Result<_, ClassifyError>>()?;
        let (trees, bags): (Vec<Tree>, Vec<Vec<bool>>) = fitted.into_iter().unzip();

        // Out-of-bag accuracy.
        let k = classes.len();
        let mut oob = vec![vec![0u32; k]; n];
        for (tree, bag) in trees.iter().zip(&bags) {
            let idx: Vec<usize> = (0..n).filter(|&i| !bag[i]).collect();
            if idx.is_empty() {
                continue;
            }
            let xs = Array2::from_shape_fn((idx.len(), tree.features.len()), |(r, j)| {
                x[(idx[r], tree.features[j])]
            });
            let pred = predict_tree(&tree.tree, &xs);
            for (r, &i) in idx.iter().enumerate() {
                oob[i][pred[r].min(k - 1)] += 1;
            }
        }
        let (mut right, mut voted) = (0usize, 0usize);
        for (i, votes) in oob.iter().enumerate() {
            if votes.iter().sum::<u32>() > 0 {
                voted += 1;
                if argmax_u32(votes) == y[i] {
                    right += 1;
                }
            }
        }
        let oob_accuracy = if voted > 0 {
            right as f64 / voted as f64
        } else {
            0.0
        };

        // Importances: each tree's impurity decrease per bin, mapped back to the full vector.
        let mut imp = vec![0.0; p];
        for t in &trees {
            for (j, v) in t.tree.feature_importance().iter().enumerate() {
                if let Some(&f) = t.features.get(j) {
                    if v.is_finite() {
                        imp[f] += v;
                    }
                }
            }
        }
        let widths: Vec<usize> = blocks
            .iter()
            .map(|b| marr_ecv::histogram::block_len(*b))
            .collect();
        let mut relations = Vec::new();
        let mut off = 0;
        let total: f64 = imp.iter().sum::<f64>().max(f64::MIN_POSITIVE);
        for (b, w) in blocks.iter().zip(&widths) {
            relations.push(RelationImportance {
                relation: b.name().to_string(),
                importance: imp[off..off + w].iter().sum::<f64>() / total,
            });
            off += w;
        }
        relations.sort_by(|a, b| b.importance.total_cmp(&a.importance));

        // Novelty threshold: distances of each training view to its nearest other view of
        // the same class.
        let train: Vec<(usize, Vec<f32>)> = rows
            .iter()
            .map(|(l, f)| (*l, f.iter().map(|v| *v as f32).collect()))
            .collect();
        let mut nn: Vec<f64> = (0..n)
            .into_par_iter()
            .map(|i| {
                (0..n)
                    .filter(|&j| j != i && train[j].0 == train[i].0)
                    .map(|j| distance_f32(&train[j].1, &rows[i].1, &widths))
                    .fold(f64::INFINITY, f64::min)
            })
            .filter(|d| d.is_finite())
            .collect();
        nn.sort_by(f64::total_cmp);
        let novelty_distance = if nn.is_empty() {
            f64::INFINITY
        } else {
            nn[((nn.len() - 1) as f64 * 0.95).round() as usize]
        };
        Ok(Self {
            classes,
            blocks,
            params: params.clone(),
            summary: TrainingSummary {
                views_per_class,
                oob_accuracy,
                relations,
                novelty_distance,
                fit_seconds: t0.elapsed().as_secs_f64(),
            },
            trees,
            train,
        })
    }

    /// Class probabilities (vote shares, in [`RelationForest::classes`] order) of a feature
    /// vector laid out as [`RelationForest::blocks`].
    ///
    /// # Errors
    /// [`ClassifyError::FeatureLength`].
    pub fn probabilities(&self, features: &[f64]) -> Result<Vec<f64>, ClassifyError> {
        let expected = self.train.first().map_or(features.len(), |t| t.1.len());
        if features.len() != expected {
            return Err(ClassifyError::FeatureLength {
                found: features.len(),
                expected,
            });
        }
        let k = self.classes.len();
        let mut votes = vec![0u32; k];
        for t in &self.trees {
            let xs = Array2::from_shape_fn((1, t.features.len()), |(_, j)| features[t.features[j]]);
            if let Some(&c) = predict_tree(&t.tree, &xs).first() {
                votes[c.min(k - 1)] += 1;
            }
        }
        let total = votes.iter().sum::<u32>().max(1) as f64;
        Ok(votes.iter().map(|v| f64::from(*v) / total).collect())
    }

    /// Classifies a view's histograms. Colour blocks the forest was not trained on are
    /// ignored; a forest with colour blocks given a depth-only query is an error-free
    /// low-confidence answer (the colour blocks read as empty).
    ///
    /// # Errors
    /// [`ClassifyError::FeatureLength`] for histograms of another layout.
    pub fn classify(&self, h: &RelationHistograms) -> Result<Classification, ClassifyError> {
        let mut features = Vec::new();
        let mut missing_color = false;
        let mut widths = Vec::new();
        for b in &self.blocks {
            match h.block(*b) {
                Some(blk) => {
                    features.extend_from_slice(&blk.values);
                    widths.push(blk.values.len());
                }
                None => {
                    missing_color = true;
                    // The layout of a missing colour block is that of the training views.
                    let w = marr_ecv::histogram::block_len(*b);
                    features.extend(std::iter::repeat_n(0.0, w));
                    widths.push(w);
                }
            }
        }
        let probs = self.probabilities(&features)?;
        let mut ranked: Vec<(String, f64)> = self
            .classes
            .iter()
            .cloned()
            .zip(probs.iter().copied())
            .collect();
        ranked.sort_by(|a, b| b.1.total_cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
        let best = ranked.first().cloned();
        let label = best
            .as_ref()
            .and_then(|(name, _)| self.classes.iter().position(|c| c == name));
        let nearest = label.map_or(f64::INFINITY, |l| {
            self.train
                .iter()
                .filter(|t| t.0 == l)
                .map(|t| distance_f32(&t.1, &features, &widths))
                .fold(f64::INFINITY, f64::min)
        });
        let mut reasons = Vec::new();
        if let Some((_, p)) = &best {
            if *p < self.params.min_probability {
                reasons.push(format!(
                    "the winning vote share {p:.2} is below {:.2}",
                    self.params.min_probability
                ));
            }
        }
        let limit = self.params.novelty_factor * self.summary.novelty_distance;
        if nearest > limit {
            reasons.push(format!(
                "the view is farther from every training view of the answer (histogram distance {nearest:.3}) than {:.1} x the training views' own spread ({:.3}): possibly an object not in the database",
                self.params.novelty_factor, self.summary.novelty_distance
            ));
        }
        if missing_color {
            reasons.push("the forest uses colour and the query has none".into());
        }
        Ok(Classification {
            object: best.map(|b| b.0),
            probabilities: ranked,
            low_confidence: !reasons.is_empty(),
            reason: (!reasons.is_empty()).then(|| reasons.join("; ")),
            nearest_training_distance: nearest,
            relations: self.summary.relations.clone(),
            used_color: self.blocks.iter().any(|b| b.needs_color()) && !missing_color,
        })
    }

    /// Number of trees.
    pub fn tree_count(&self) -> usize {
        self.trees.len()
    }
}

/// Magic of [`RelationForest::to_bytes`] ("MRF" + format version 1).
const FOREST_MAGIC: &[u8; 4] = b"MRF1";

impl RelationForest {
    /// Encodes the forest: magic `MRF1`, the JSON length (u64 LE), the JSON of everything
    /// but the training histograms, then rows and columns (u32 LE each) and per row its
    /// label (u32 LE) and values (f32 LE).
    ///
    /// # Errors
    /// [`ClassifyError::Fit`] if the JSON cannot be written (it always can).
    pub fn to_bytes(&self) -> Result<Vec<u8>, ClassifyError> {
        let json = serde_json::to_vec(self).map_err(|e| ClassifyError::Fit(e.to_string()))?;
        let cols = self.train.first().map_or(0, |t| t.1.len());
        let mut out = Vec::with_capacity(24 + json.len() + self.train.len() * (4 + 4 * cols));
        out.extend_from_slice(FOREST_MAGIC);
        out.extend_from_slice(&(json.len() as u64).to_le_bytes());
        out.extend_from_slice(&json);
        out.extend_from_slice(&(self.train.len() as u32).to_le_bytes());
        out.extend_from_slice(&(cols as u32).to_le_bytes());
        for (l, v) in &self.train {
            out.extend_from_slice(&(*l as u32).to_le_bytes());
            for x in v {
                out.extend_from_slice(&x.to_le_bytes());
            }
        }
        Ok(out)
    }

    /// Decodes [`RelationForest::to_bytes`].
    ///
    /// # Errors
    /// [`ClassifyError::BadModel`] naming the byte offset of what does not decode.
    pub fn from_bytes(b: &[u8]) -> Result<Self, ClassifyError> {
        let bad = |offset: usize, detail: &str| ClassifyError::BadModel {
            offset,
            detail: detail.to_string(),
        };
        if b.len() < 12 || &b[..4] != FOREST_MAGIC {
            return Err(bad(0, "not a marr relation forest (magic MRF1)"));
        }
        let take = |off: usize, n: usize| b.get(off..off + n).ok_or_else(|| bad(off, "truncated"));
        let u32_at = |off: usize| -> Result<usize, ClassifyError> {
            let s = take(off, 4)?;
            Ok(u32::from_le_bytes([s[0], s[1], s[2], s[3]]) as usize)
        };
        let mut len8 = [0u8; 8];
        len8.copy_from_slice(take(4, 8)?);
        let jlen = usize::try_from(u64::from_le_bytes(len8)).map_err(|_| bad(4, "length"))?;
        if jlen > b.len() {
            return Err(bad(4, "JSON length beyond the end"));
        }
        let mut forest: RelationForest =
            serde_json::from_slice(take(12, jlen)?).map_err(|e| bad(12, &format!("JSON: {e}")))?;
        let mut off = 12 + jlen;
        let rows = u32_at(off)?;
        let cols = u32_at(off + 4)?;
        off += 8;
        let need = rows
            .checked_mul(4 + 4 * cols)
            .ok_or_else(|| bad(off, "size overflow"))?;
        if b.len() - off != need {
            return Err(bad(
                off,
                &format!(
                    "{rows} x {cols} training rows need {need} bytes, {} left",
                    b.len() - off
                ),
            ));
        }
        let mut train = Vec::with_capacity(rows);
        for _ in 0..rows {
            let label = u32_at(off)?;
            if label >= forest.classes.len() {
                return Err(bad(off, "label beyond the classes"));
            }
            off += 4;
            let v: Vec<f32> = b[off..off + 4 * cols]
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            off += 4 * cols;
            train.push((label, v));
        }
        if forest
            .trees
            .iter()
            .any(|t| t.features.iter().any(|&f| f >= cols))
        {
            return Err(bad(12, "a tree reads a bin beyond the feature vector"));
        }
        forest.train = train;
        Ok(forest)
    }
}

fn predict_tree(tree: &linfa_trees::DecisionTree<f64, usize>, xs: &Array2<f64>) -> Vec<usize> {
    use linfa::traits::Predict;
    let pred: Array1<usize> = tree.predict(xs);
    pred.to_vec()
}

fn argmax_u32(v: &[u32]) -> usize {
    let mut best = 0;
    for (i, x) in v.iter().enumerate() {
        if *x > v[best] {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use marr_ecv::texlet::Appearance;
    use marr_geom::{Point3, UnitVector3, Vector3};
    use nalgebra::Matrix6;

    /// Two plates 50 mm apart of one colour (`rgb`), jittered by `seed`: two objects of the
    /// same shape that only their colour tells apart.
    fn plates(rgb: [f64; 3], seed: u64) -> Vec<Texlet> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut out = Vec::new();
        for i in 0..6 {
            for j in 0..6 {
                for (z, n) in [(0.0, -1.0), (0.05, 1.0)] {
                    let jit = |r: &mut rand_chacha::ChaCha8Rng| r.random_range(-0.002..0.002);
                    out.push(Texlet {
                        texlet2d: 0,
                        cell: 0,
                        position: Point3::new(
                            i as f64 * 0.01 + jit(&mut rng),
                            j as f64 * 0.01 + jit(&mut rng),
                            z + jit(&mut rng),
                        ),
                        normal: UnitVector3::new_normalize(Vector3::new(
                            jit(&mut rng) * 20.0,
                            jit(&mut rng) * 20.0,
                            n,
                        )),
                        size_m: 0.005,
                        covariance: Matrix6::zeros(),
                        confidence: 1.0,
                        appearance: Some(Appearance {
                            mean_rgb: rgb.map(|c| c + rng.random_range(-10.0..10.0)),
                            hue: [0.0; 5],
                            saturation: [0.0; 5],
                            value: [0.0; 5],
                        }),
                        inliers: 10,
                        rms_m: 0.0,
                        surfling: None,
                    });
                }
            }
        }
        out
    }

    fn hist(t: &[Texlet]) -> RelationHistograms {
        combined_relation_histograms(&[(t, Isometry3::identity())], &HistogramParams::default())
            .unwrap()
    }

    #[test]
    fn colour_tells_apart_two_objects_of_one_shape_and_round_trips() {
        let red = [200.0, 40.0, 40.0];
        let blue = [40.0, 60.0, 200.0];
        let mut train = Vec::new();
        for k in 0..12 {
            train.push(TrainingView {
                class: "red".into(),
                histograms: hist(&plates(red, k)),
            });
            train.push(TrainingView {
                class: "blue".into(),
                histograms: hist(&plates(blue, 100 + k)),
            });
        }
        let forest = RelationForest::train(&train, &ForestParams::default()).unwrap();
        assert_eq!(forest.blocks.len(), 5, "colour blocks used");
        let c = forest.classify(&hist(&plates(blue, 999))).unwrap();
        assert_eq!(c.object.as_deref(), Some("blue"), "{c:?}");
        assert!(c.used_color);
        assert!(c.probabilities[0].1 > 0.9, "{c:?}");
        // The colour blocks carry the decision: their importance beats the geometry's.
        let colour: f64 = c
            .relations
            .iter()
            .filter(|r| r.relation.contains("hue") || r.relation.contains("color"))
            .map(|r| r.importance)
            .sum();
        assert!(colour > 0.5, "{:?}", c.relations);
        // Stored and read back, the forest answers the same.
        let back = RelationForest::from_bytes(&forest.to_bytes().unwrap()).unwrap();
        let c2 = back.classify(&hist(&plates(blue, 999))).unwrap();
        assert_eq!(c2, c);
        // A truncated or foreign blob is a typed error.
        let bytes = forest.to_bytes().unwrap();
        assert!(matches!(
            RelationForest::from_bytes(&bytes[..bytes.len() - 3]),
            Err(ClassifyError::BadModel { .. })
        ));
        assert!(matches!(
            RelationForest::from_bytes(b"PLY\nformat"),
            Err(ClassifyError::BadModel { offset: 0, .. })
        ));
    }
}
