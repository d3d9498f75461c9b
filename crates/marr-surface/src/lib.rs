//! # marr-surface — geometric models from range data (seed 002 §3)
//!
//! **In:** range images and clouds (`marr-geom`) with robust normals (`marr-features`).
//! **Out:** triangulations refined to a tolerance, cubic Bezier triangle surfaces with
//! Clough-Tocher splits and G1 joins, and tensor-product NURBS surfaces fitted to a
//! tolerance (`marr_geom::nurbs::NurbsSurface`). **Next:** `marr-io` writes them as IGES and
//! STEP for CAD systems.

pub mod bezier;
pub mod error;
pub mod nurbs_fit;
pub mod triangulate;

pub use error::SurfaceError;
