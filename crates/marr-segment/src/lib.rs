//! # marr-segment — range images to planes and quadrics to B-reps (seed 003)
//!
//! **In:** a `RangeImage` (with H and K from `marr-features`). **Out:** a [`Partition`] of the
//! pixels into surfaces (planes and quadrics, specialised to cylinders, cones and spheres),
//! their boundaries and a Region-Sheet-Curve-Vertex B-rep, and the Hoover et al. (1996)
//! segmentation metrics, and the B-rep as an open shell of faces ([`shell`]). **Next:** `marr-io`
//! writes the shell as STEP; recognition uses
//! the surfaces.
//!
//! Stages (seed 003, Fig. 1): [`preprocess`] (spike removal, anisotropic diffusion),
//! [`seeds`] (HK classes, morphological hysteresis, connected components), [`fit`] (plane
//! or Taubin quadric, exact distance), [`grow`] (expand / refit / contract, boundary
//! consistency, merging; entry point [`grow::segment_range_image`]). Unorganised clouds:
//! [`cloud::segment_cloud`], the same engine over a k-NN graph.

// `!(x > 0.0)` is used on purpose: it is also true for NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod brep;
pub mod cloud;
pub mod error;
pub mod fit;
pub mod grow;
pub mod hoover;
pub mod partition;
pub mod preprocess;
pub mod seeds;
pub mod shell;
pub mod specialize;

pub use cloud::{segment_cloud, CloudSegmentParams, CloudSegmentation};
pub use error::SegmentError;
pub use fit::SurfaceModel;
pub use grow::{
    estimate_tau, segment_range_image, SegmentDiagnostics, SegmentParams, Segmentation,
    StageTimings, TauEstimate,
};
pub use partition::{Partition, Region};
