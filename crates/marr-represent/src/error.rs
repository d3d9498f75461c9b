//! The error type of `marr-represent`.

/// Errors raised when deriving a representation from a model.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum RepresentError {
    /// A parameter is outside its valid range.
    #[error("invalid parameter {name}: {reason}")]
    InvalidParameter {
        /// Parameter name as in the parameter struct.
        name: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The mesh has no (non-degenerate) triangle.
    #[error("empty mesh: {what} needs at least one non-degenerate triangle")]
    EmptyMesh {
        /// The representation being built.
        what: &'static str,
    },
    /// The model is degenerate for this representation (flat, zero volume, non-finite, ...).
    #[error("degenerate model for {what}: {reason}")]
    Degenerate {
        /// The representation being built.
        what: &'static str,
        /// What is degenerate, with the measured value.
        reason: String,
    },
    /// An error from the geometry layer.
    #[error(transparent)]
    Geom(#[from] marr_geom::GeomError),
    /// An error from a feature estimator (curvature, normals).
    #[error(transparent)]
    Feature(#[from] marr_features::FeatureError),
}
