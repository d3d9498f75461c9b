//! # marr-geom — the geometry types every other marr crate speaks
//!
//! **In:** nothing but numbers. **Out:** [`PointCloud`], [`RangeImage`] (an organised grid
//! with its [`SensorModel`]), [`TriangleMesh`], [`Aabb`], rigid poses ([`Isometry3`], named
//! `a_from_b`), and neighbourhood search ([`neighbors`]) with voxel-grid downsampling and
//! statistical outlier removal ([`filters`]), and B-rep topology ([`shell`]: an open
//! shell of faces, loops, edges, curves, pcurves and vertices). **Next:** `marr-io` reads and writes these types,
//! `marr-features` computes normals and curvature on them.
//!
//! ## Conventions
//! - Lengths in **metres**, angles in **radians**.
//! - Sensor frame as OpenCV/ROS optical frames: x right, y down, z forward (viewing direction).
//! - A pose `world_from_sensor: Isometry3<f64>` maps sensor-frame points into the world frame:
//!   `let p_in_world = world_from_sensor * p_in_sensor;`.
//! - Normals of a view point towards the sensor; normals of a closed model point outwards.
//!   A normal that could not be estimated is stored as NaN (see [`PointCloud::normals`]).
//!
//! ## Written by hand
//! Only the containers themselves; k-d trees come from `kiddo`, linear algebra from
//! `nalgebra`, parallel loops from `rayon`.

pub mod aabb;
pub mod cloud;
pub mod error;
pub mod filters;
pub mod geodesic;
pub mod median;
pub mod mesh;
pub mod neighbors;
pub mod nurbs;
pub mod range_image;
pub mod scalar;
pub mod shell;
pub mod transform;

pub use aabb::Aabb;
pub use cloud::PointCloud;
pub use error::GeomError;
pub use mesh::{TriangleMesh, WatertightReport};
pub use range_image::{PinholeIntrinsics, RangeImage, SensorModel, NORMAL_FIELD_NAMES};
pub use scalar::{Rgba, ScalarField, ScalarKind};

pub use nalgebra::{
    Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, UnitVector3, Vector3,
};
