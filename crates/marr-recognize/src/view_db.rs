//! The COSMOS entries of an object's training views (seed 001 §4.2.1): per view its
//! features, then the views clustered by complete link on their moment vectors, cut at 0.1,
//! with the cluster centroids — what [`crate::db::ModelStore::add_object_with_views`]
//! stores with the views in one transaction.

use crate::cluster::complete_link;
use crate::db::{NewCluster, NewCosmos, NewViewFeatures};
use marr_geom::RangeImage;
use marr_represent::cosmos::{view_features, CosmosParams, CosmosView};
use rayon::prelude::*;

/// The dissimilarity at which the complete-link dendrogram is cut (seed 001: "0.1 or less").
pub const CLUSTER_CUT: f64 = 0.1;

/// The views whose features could be computed and their COSMOS entries.
#[derive(Debug, Clone)]
pub struct ViewEntries {
    /// Indices (into the input views) of the views kept, in order.
    pub kept: Vec<usize>,
    /// Views dropped and why (too few pixels, say: an edge-on view of a thin plate).
    pub dropped: Vec<(usize, String)>,
    /// Entries of the kept views and their clusters.
    pub cosmos: NewCosmos,
    /// The features of the kept views.
    pub features: Vec<CosmosView>,
}

/// Computes the features of every view (in parallel) and clusters them (module docs).
pub fn view_entries(views: &[&RangeImage], params: &CosmosParams, cut: f64) -> ViewEntries {
    let results: Vec<Result<CosmosView, String>> = views
        .par_iter()
        .map(|img| {
            view_features(img, params)
                .map(|f| f.view)
                .map_err(|e| e.to_string())
        })
        .collect();
    let mut kept = Vec::new();
    let mut dropped = Vec::new();
    let mut features = Vec::new();
    for (i, r) in results.into_iter().enumerate() {
        match r {
            Ok(f) => {
                kept.push(i);
                features.push(f);
            }
            Err(e) => dropped.push((i, e)),
        }
    }
    let moments: Vec<[f64; 10]> = features.iter().map(|f| f.moments).collect();
    let clustering = complete_link(&moments, cut);
    let centroids = clustering.centroids(&moments);
    let cosmos = NewCosmos {
        views: features
            .iter()
            .zip(&clustering.assignment)
            .map(|(f, &c)| NewViewFeatures {
                moments: f.moments,
                features: serde_json::to_value(f).unwrap_or(serde_json::Value::Null),
                cluster: c,
            })
            .collect(),
        clusters: centroids
            .into_iter()
            .zip(&clustering.members)
            .map(|(centroid, m)| NewCluster {
                centroid,
                size: m.len(),
            })
            .collect(),
        params: serde_json::json!({
            "shape_diameter": params.shape_diameter,
            "spectrum_bin": params.spectrum_bin,
            "grid_px_per_radius": params.grid_px_per_radius,
            "planar_curvedness": params.planar_curvedness,
            "noise_curvedness": params.noise_curvedness,
            "min_patch_fraction": params.min_patch_fraction,
            "smoothing_iterations": params.curvature.smoothing.map(|s| s.iterations).unwrap_or(0),
            "cluster_cut": cut,
        }),
    };
    ViewEntries {
        kept,
        dropped,
        cosmos,
        features,
    }
}
