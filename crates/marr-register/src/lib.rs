//! # marr-register — registration and multi-view model building (seed 002 §2.1)
//!
//! **In:** clouds, range images and meshes from `marr-geom` (with normals from
//! `marr-features`). **Out:** rigid poses `target_from_source` with diagnostics (ICP
//! variants, global alignment from local descriptors), and merged multi-view models with
//! per-view poses. **Next:** surface fitting (`marr-surface`) and recognition.

pub mod agreement;
pub mod error;
pub mod global;
pub mod icp;
pub mod mesh_distance;
pub mod multiview;

pub use error::RegisterError;
