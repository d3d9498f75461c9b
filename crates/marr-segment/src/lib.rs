//! # marr-segment — range images to planes and quadrics to B-reps (seed 003)
//!
//! **In:** a `RangeImage` (with H and K from `marr-features`). **Out:** a `Partition` of the
//! pixels into surfaces (planes and quadrics, specialised to cylinders, cones and spheres),
//! their boundaries and a Region-Sheet-Curve-Vertex B-rep, and the Hoover et al. (1996)
//! segmentation metrics. **Next:** `marr-io` writes the B-rep as STEP; recognition uses
//! the surfaces.

pub mod fit;
pub mod grow;
pub mod preprocess;
pub mod seeds;
