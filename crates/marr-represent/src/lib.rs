//! # marr-represent — vision models derived from CAD (seed 000, Bhanu & Ho)
//!
//! **In:** `marr-geom` meshes and NURBS surfaces (from CAD files or the `marr-sim` part
//! library). **Out:** surface samples with normals, polygon curvatures from the Gauss map,
//! polyhedral edges, multi-resolution extended Gaussian images, generalized cylinders and a
//! part decomposition. **Next:** `marr-recognize` stores them in the model database and
//! matches scenes against them.

pub mod cosmos;
pub mod decompose;
pub mod edges;
pub mod egi;
pub mod error;
pub mod gauss_map;
pub mod gcyl;
pub mod sampling;

pub use error::RepresentError;
