//! The error type of `marr-features`.

/// Errors raised by feature estimators.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum FeatureError {
    /// A parameter is outside its valid range.
    #[error("invalid parameter {name}: {reason}")]
    InvalidParameter {
        /// Parameter name as in the parameter struct.
        name: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// Not enough usable points for the estimate.
    #[error("not enough points for {what}: need {need}, got {got}")]
    NotEnoughPoints {
        /// What was being estimated.
        what: &'static str,
        /// Minimum needed.
        need: usize,
        /// Available.
        got: usize,
    },
    /// An error from the geometry layer.
    #[error(transparent)]
    Geom(#[from] marr_geom::GeomError),
}
