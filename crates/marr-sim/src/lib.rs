//! # marr-sim — synthetic range data with ground truth
//!
//! **In:** analytic or CAD surfaces and a sensor. **Out:** `RangeImage`s and clouds with
//! per-pixel ground truth (normals, curvatures, labels), from fixed seeds. **Next:** tests,
//! the demo and benchmarks feed these to `marr-features` and later stages.

pub mod analytic;
pub mod appearance;
pub mod bspline_parts;
pub mod cad_labels;
pub mod clouds;
pub mod fixtures;
pub mod parts;
pub mod raycast;
pub mod room;
pub mod scan_setup;
pub mod scene;
pub mod sensor;
pub mod tessellate;
pub mod view_sphere;
