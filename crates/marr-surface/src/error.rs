//! The error type of `marr-surface`.

/// Errors raised by the surface builders (triangulation, Bezier triangles, NURBS fitting).
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum SurfaceError {
    /// A parameter is outside its valid range.
    #[error("invalid parameter {name}: {reason}")]
    InvalidParameter {
        /// Parameter name as in the parameter struct.
        name: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// Not enough usable points for the construction.
    #[error("not enough points for {what}: need {need}, got {got}")]
    NotEnoughPoints {
        /// What was being built.
        what: &'static str,
        /// Minimum needed.
        need: usize,
        /// Available.
        got: usize,
    },
    /// The cloud is not a height field over its best-fit plane (2.5-D triangulation needs one).
    #[error(
        "cloud is not a height field over its best-fit plane: {steep} of {total} points have \
         normals more than {max_angle_deg:.1} deg from the plane normal (allowed {allowed})"
    )]
    NotHeightField {
        /// Points whose normal is too steep.
        steep: usize,
        /// Points examined.
        total: usize,
        /// The angle limit (degrees).
        max_angle_deg: f64,
        /// How many steep points are tolerated.
        allowed: usize,
    },
    /// The Delaunay triangulator rejected a point (non-finite or out-of-range coordinate).
    #[error("triangulation rejected point {index}: {reason}")]
    Triangulation {
        /// Index of the input point.
        index: usize,
        /// The triangulator's message.
        reason: String,
    },
    /// The points have no best-fit plane to triangulate or fit a surface over: they are
    /// collinear or coincident ([`crate::MIN_PLANAR_EXTENT_RATIO`]).
    #[error(
        "the {points} points are collinear or coincident: no best-fit plane to triangulate \
         or fit a surface over"
    )]
    NoPlane {
        /// Finite points examined.
        points: usize,
    },
    /// A vertex tangent plane could not be built (too few or collinear incident edges).
    #[error("degenerate vertex {vertex} for the tangent frame: {reason}")]
    DegenerateVertex {
        /// Mesh vertex index.
        vertex: usize,
        /// What is wrong.
        reason: String,
    },
    /// An error from the feature layer (normals).
    #[error(transparent)]
    Feature(#[from] marr_features::FeatureError),
    /// An error from the geometry layer.
    #[error(transparent)]
    Geom(#[from] marr_geom::GeomError),
}
