//! Per-point attributes: colours and named scalar fields.

use serde::{Deserialize, Serialize};

/// An 8-bit RGBA colour (alpha 255 = opaque).
pub type Rgba = [u8; 4];

/// The storage type a scalar field had in its file, kept so writers can reproduce it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ScalarKind {
    /// Signed 8-bit integer.
    I8,
    /// Unsigned 8-bit integer.
    U8,
    /// Signed 16-bit integer.
    I16,
    /// Unsigned 16-bit integer.
    U16,
    /// Signed 32-bit integer.
    I32,
    /// Unsigned 32-bit integer.
    U32,
    /// 32-bit float.
    F32,
    /// 64-bit float.
    F64,
}

impl ScalarKind {
    /// Size in bytes of one value.
    pub fn size(self) -> usize {
        match self {
            ScalarKind::I8 | ScalarKind::U8 => 1,
            ScalarKind::I16 | ScalarKind::U16 => 2,
            ScalarKind::I32 | ScalarKind::U32 | ScalarKind::F32 => 4,
            ScalarKind::F64 => 8,
        }
    }
}

/// A named per-point scalar (for example `intensity`, `confidence`, `curvature`, `k1`).
///
/// Values are held as `f64` whatever the storage type; `kind` records the type to write back.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScalarField {
    /// Field name as it appears in files.
    pub name: String,
    /// Storage type in files.
    pub kind: ScalarKind,
    /// One value per point.
    pub values: Vec<f64>,
}

impl ScalarField {
    /// A new `f32`-typed field.
    pub fn new(name: impl Into<String>, values: Vec<f64>) -> Self {
        Self {
            name: name.into(),
            kind: ScalarKind::F32,
            values,
        }
    }
}
