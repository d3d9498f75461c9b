//! # marr-recognize — the view database and COSMOS recognition (seed 001)
//!
//! **In:** objects (CAD source, representations from `marr-represent`, simulated views with
//! poses and their COSMOS features) and query range views. **Out:** a versioned SQLite model
//! database ([`db`]) and the recognised object with its pose ([`recognizer`]). **Next:** the
//! `marr` facade and the CLI.
//!
//! The stages of recognition, each in its module: view clustering ([`cluster`]), two-tier
//! retrieval and the whole query ([`recognizer`]), patch-group graph matching
//! ([`patch_match`]), coarse poses from matched patches or EGIs ([`pose`], [`egi_pose`]),
//! verification of a posed model against the view ([`verify`]). Beside COSMOS: the pose
//! between two RGB-D views from their ECV hierarchies (seed 004 §5.3, [`ecv_pose`]) and
//! object classification from texlet relation histograms with a random forest (seed 004
//! §5.2, [`classify`]).

pub mod classifier_store;
pub mod classify;
pub mod cluster;
pub mod db;
pub mod ecv_pose;
pub mod egi_pose;
pub mod grasp;
pub mod index_cache;
pub mod metrics;
pub mod patch_match;
pub mod pose;
pub mod recognizer;
pub mod scene_split;
pub mod verify;
pub mod view_db;
pub mod viewpoint;

pub use recognizer::{
    Candidate, CoarseMethod, IndexParams, Recognition, RecognizeError, RecognizeParams, Recognizer,
};
