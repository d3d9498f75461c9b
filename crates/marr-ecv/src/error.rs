//! The error type of `marr-ecv`.

/// Errors raised while building the ECV hierarchy.
///
/// Data the hierarchy cannot use at all (no pinhole model, colour of another size) is an
/// error; data that only leaves a level empty (all-zero depth, a frame without valid
/// texlets) is not: the level is empty and [`crate::Hierarchy::empty_levels`] says why.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum EcvError {
    /// A parameter is outside its valid range.
    #[error("invalid parameter {name}: {reason}")]
    InvalidParameter {
        /// Parameter name as in the parameter struct.
        name: &'static str,
        /// What is wrong, with the value.
        reason: String,
    },
    /// The colour image does not have the depth image's size (colour must be registered to
    /// depth pixel for pixel).
    #[error("colour is {color_width} x {color_height} but depth is {depth_width} x {depth_height}: colour must be registered to depth pixel for pixel")]
    ColorSizeMismatch {
        /// Colour columns.
        color_width: usize,
        /// Colour rows.
        color_height: usize,
        /// Depth columns.
        depth_width: usize,
        /// Depth rows.
        depth_height: usize,
    },
    /// The range image cannot be used (not organised, no sensor model with rays, sizes of
    /// its arrays disagree).
    #[error("unusable range image: {reason}")]
    UnusableImage {
        /// What is wrong.
        reason: String,
    },
    /// Too few 3D texlets for relation histograms (a view of almost nothing).
    #[error("{found} texlets, at least {needed} are needed for relation histograms")]
    TooFewTexlets {
        /// Texlets found.
        found: usize,
        /// Texlets needed.
        needed: usize,
    },
}
