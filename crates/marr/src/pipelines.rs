//! End-to-end workflows over in-memory types, shared by the CLI and tests.

pub mod cad_demo;
pub mod classify;
pub mod curvature;
pub mod db;
pub mod demo;
pub mod ecv;
pub mod eval_seg;
pub mod fit_surface;
pub mod grasps;
pub mod info;
pub mod merge;
pub mod model;
pub mod normals;
pub mod pages;
pub mod recognize;
pub mod register;
pub mod register_demo;
pub mod represent;
pub mod rgbd_demo;
pub mod scan;
pub mod segment;
pub mod segment_cloud;
pub mod triangulate;
pub mod view;
