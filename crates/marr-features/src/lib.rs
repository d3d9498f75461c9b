//! # marr-features — differential features of range data
//!
//! **In:** `marr-geom` clouds, range images and meshes. **Out:** normals (PCA over k-NN,
//! radius or image windows; robust MCD tangent planes; viewpoint or propagated orientation),
//! principal curvatures and directions, mean and Gaussian curvature, shape index and
//! curvedness, HK sign maps. **Next:** segmentation and representations.

pub mod curvature;
pub mod descriptors;
pub mod eigen;
pub mod error;
pub mod hk;
pub mod normals;
pub mod orient;
pub mod range_noise;
pub mod shape;

pub use error::FeatureError;
