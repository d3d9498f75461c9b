//! # marr-io — reading and writing range data, clouds and meshes
//!
//! **In:** files (or byte slices). **Out:** [`Document`]s holding a [`Geometry`] — a
//! `PointCloud`, a `RangeImage` or a `TriangleMesh` from `marr-geom` — plus what the file
//! said about itself ([`Meta`]: comments, `obj_info`, encoding, unit). **Next:**
//! `marr-features` and the rest of the pipeline work on the geometry.
//!
//! The format is detected from the content ([`detect_format`]), never trusted from the file
//! extension alone. Every reader checks counts in headers against the bytes actually present
//! before allocating, and reports errors as [`IoError`] with the file and the line or byte
//! offset. Where a small input can ask for much more memory (compressed depth images, PCD
//! `binary_compressed`, pipes and devices), what it would need is checked against
//! [`ReadOptions::max_memory_bytes`] (default 4 GiB) first ([`IoError::TooLarge`],
//! [`IoError::StreamTooLong`]). Repairs a reader makes to read a slightly malformed file are
//! listed in [`Meta::warnings`].
//!
//! | format | read | write | notes |
//! |---|---|---|---|
//! | PLY | ascii, binary LE/BE, any scalar type | same | Stanford `range_grid` -> range image |
//! | PCD v0.5/v0.7 | ascii, binary, binary_compressed (LZF) | same | organised -> range image, VIEWPOINT |
//! | OBJ | v, vn, f (polygons cut as zig-zag strips) | yes | |
//! | STL | ascii, binary (even starting with `solid`) | both | |
//! | OFF | OFF, COFF, NOFF | yes | |
//! | XYZ / PTS | whitespace columns | yes | |
//! | VTK legacy | ASCII POLYDATA | no | |
//! | depth PNG / TIFF | 16-bit, with pinhole intrinsics | yes | depth scale per dataset |
//! | label PNG | 8- or 16-bit grey labels | no (`marr-viz` encodes) | [`label_png`] |
//! | Stanford `.conf` | view poses | yes | |
//! | pose files | JSON, `.conf`, Redwood `.log` | JSON, `.conf` | [`pose`] |
//! | RGB-D colour | PNG, JPEG, TIFF (8-bit RGB/RGBA/grey), association files | no | [`rgbd`] |
//!
//! Units: PLY, PCD, OBJ, STL, OFF and XYZ carry no unit; values are taken as metres unless
//! the caller sets [`ReadOptions::unit`]. Depth images are converted to metres by
//! [`ReadOptions::depth_units_per_m`].

pub mod abc;
pub mod conf;
pub mod depth;
pub mod error;
pub mod format;
pub mod iges;
pub mod label_png;
pub mod obj;
pub mod off;
pub mod output;
pub mod pcd;
pub mod ply;
mod polygon;
pub mod pose;
pub mod rgbd;
pub mod step;
pub mod step_write;
pub mod stl;
pub mod vtk;
pub mod xyz;

pub use error::{IoError, Location};
pub use format::{
    detect_format, read_bytes, read_path, write_path, DepthEncoding, Document, Encoding, Format,
    Geometry, LengthUnit, Meta, ReadOptions, WriteOptions, DEFAULT_MAX_MEMORY_BYTES,
};
