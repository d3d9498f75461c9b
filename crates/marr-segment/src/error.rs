//! Typed errors of `marr-segment`.

use thiserror::Error;

/// Everything that can go wrong while segmenting a range image or fitting a surface.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum SegmentError {
    /// A parameter is out of its documented range.
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// Too few points for a surface model.
    #[error("not enough points for a {model} fit: need {need}, got {got}")]
    NotEnoughPoints {
        /// `plane`, `quadric`, `sphere`.
        model: &'static str,
        /// Minimum number of points.
        need: usize,
        /// Points given.
        got: usize,
    },
    /// The points do not determine the model (collinear, coincident, non-finite).
    #[error("degenerate {model} fit: {reason}")]
    Degenerate {
        /// `plane`, `quadric`, `sphere`.
        model: &'static str,
        /// Why.
        reason: String,
    },
    /// An unorganised cloud without points.
    #[error("the cloud has no points")]
    EmptyCloud,
    /// A point of an unorganised cloud has a NaN or infinite coordinate.
    #[error(
        "point {index} has a non-finite coordinate ({count} such points in all); remove them first"
    )]
    NonFinitePoint {
        /// Index of the first such point.
        index: usize,
        /// How many points are not finite.
        count: usize,
    },
    /// The image has no usable pixel for the requested operation.
    #[error("no valid pixels: {0}")]
    NoValidPixels(String),
    /// An error from the feature estimators (curvature, HK classification).
    #[error(transparent)]
    Feature(#[from] marr_features::FeatureError),
    /// An error from the geometry types.
    #[error(transparent)]
    Geom(#[from] marr_geom::GeomError),
}
