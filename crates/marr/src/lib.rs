//! # marr — 3D vision on range data
//!
//! The facade crate: re-exports the library crates under short names and holds
//! [`pipelines`], the end-to-end workflows the `marr` command (and later the Python package)
//! call. Every pipeline works on in-memory types; reading and writing files stays in the
//! shells.
//!
//! | module | crate | holds |
//! |---|---|---|
//! | [`geom`] | `marr-geom` | clouds, range images, meshes, poses, neighbourhoods, filters |
//! | [`io`] | `marr-io` | PLY, PCD, OBJ, STL, OFF, XYZ, VTK, depth images, Stanford `.conf` |
//! | [`sim`] | `marr-sim` | analytic scenes with ground truth |
//! | [`features`] | `marr-features` | normals, curvature, shape index, HK maps |
//! | [`segment`] | `marr-segment` | range segmentation into planes and quadrics (seed 003) |
//! | [`represent`] | `marr-represent` | EGI, edges, generalized cylinders, part decomposition |
//! | [`register`] | `marr-register` | ICP family, global alignment, multi-view merging |
//! | [`recognize`] | `marr-recognize` | the SQLite model database |
//! | [`ecv`] | `marr-ecv` | the RGB-D surface hierarchy: texlets, surflings, surfaces, relations (seed 004) |
//! | [`render`] | `marr-viz` | pictures: colour maps, label previews, colour bars, legends, a mesh and point rasteriser, text; plus `save_png` |

pub use marr_ecv as ecv;
pub use marr_features as features;
pub use marr_geom as geom;
pub use marr_io as io;
pub use marr_recognize as recognize;
pub use marr_register as register;
pub use marr_represent as represent;
pub use marr_segment as segment;
pub use marr_sim as sim;
pub use marr_viz as viz;

pub mod pipelines;
pub mod render;
pub mod report;
