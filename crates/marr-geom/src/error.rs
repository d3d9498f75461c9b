//! The error type of `marr-geom`.

/// Errors raised by geometry constructors and algorithms when given invalid input.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum GeomError {
    /// Two per-point arrays that must have the same length do not.
    #[error("length mismatch for {what}: expected {expected}, got {got}")]
    LengthMismatch {
        /// Which array disagrees.
        what: String,
        /// The length it should have (normally the point count).
        expected: usize,
        /// The length it has.
        got: usize,
    },
    /// A face refers to a vertex that does not exist.
    #[error("face {face} refers to vertex {vertex}, but the mesh has {vertex_count} vertices")]
    BadVertexIndex {
        /// Face index.
        face: usize,
        /// Offending vertex index.
        vertex: u32,
        /// Number of vertices.
        vertex_count: usize,
    },
    /// The input holds no usable point.
    #[error("empty input: {0}")]
    Empty(String),
    /// A parameter is outside its valid range.
    #[error("invalid parameter {name}: {reason}")]
    InvalidParameter {
        /// Parameter name as in the parameter struct.
        name: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// A coordinate is NaN or infinite where a finite value is required.
    #[error("non-finite coordinate at index {index}")]
    NonFinite {
        /// Index of the offending point.
        index: usize,
    },
    /// A knot vector breaks a B-spline rule (length, order, multiplicity, finiteness).
    #[error("invalid knot vector in {direction}: {reason}")]
    InvalidKnotVector {
        /// Which knot vector (`"u"`, `"v"` or `"curve"`).
        direction: &'static str,
        /// The rule it breaks, with the offending values.
        reason: String,
    },
    /// A rational weight is not finite and positive.
    #[error("weight {index} is {value}; NURBS weights must be finite and > 0")]
    InvalidWeight {
        /// Index of the offending weight (row-major for surfaces).
        index: usize,
        /// Its value.
        value: f64,
    },
}
