//! The crate's error type.

use thiserror::Error;

/// Why a registration call could not run at all.
///
/// Failing to *converge* is not an error: ICP reports it as a
/// [`StopReason`](crate::icp::StopReason) in its result. Errors are for inputs the
/// algorithm cannot start on (bad parameters, empty or non-finite inputs, missing normals).
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum RegisterError {
    /// A parameter is out of its documented range.
    #[error("invalid parameter {name}: {reason}")]
    InvalidParameter {
        /// The field's name.
        name: &'static str,
        /// What is wrong with its value.
        reason: String,
    },
    /// Too few usable (finite) points for the operation.
    #[error("not enough points for {what}: need {need}, got {got}")]
    NotEnoughPoints {
        /// The operation.
        what: &'static str,
        /// Points required.
        need: usize,
        /// Points available.
        got: usize,
    },
    /// An input holds a NaN or infinite coordinate where none is allowed.
    #[error("non-finite value in {what} at index {index}")]
    NonFinite {
        /// Which input.
        what: &'static str,
        /// The first offending index.
        index: usize,
    },
    /// The method needs normals the input does not carry.
    #[error(
        "{what} has no normals, which {method} needs (estimate them with marr_features::normals)"
    )]
    MissingNormals {
        /// Which input.
        what: &'static str,
        /// The method that needs them.
        method: &'static str,
    },
    /// The method needs a different kind of target (e.g. point-to-triangle needs a mesh).
    #[error("{method} needs {need}")]
    WrongTarget {
        /// The method.
        method: &'static str,
        /// The kind of target it needs, with its article (e.g. "a triangle mesh target").
        need: &'static str,
    },
    /// An error from the geometry layer (inconsistent attribute arrays, bad mesh indices).
    #[error(transparent)]
    Geom(#[from] marr_geom::GeomError),
    /// An error from feature estimation (normals, descriptors).
    #[error(transparent)]
    Features(#[from] marr_features::FeatureError),
}
