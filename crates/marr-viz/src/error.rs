//! The errors of marr-viz.

/// What can go wrong making picture files.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum VizError {
    /// The PNG encoder rejected the picture.
    #[error("cannot encode a {width} x {height} picture as PNG: {reason}")]
    Encode {
        /// Picture width (pixels).
        width: u32,
        /// Picture height (pixels).
        height: u32,
        /// The encoder's message.
        reason: String,
    },
    /// A label PNG cannot be encoded or decoded (the message says why; callers name the
    /// file).
    #[error("{reason}")]
    LabelPng {
        /// What went wrong.
        reason: String,
    },
    /// A viewer scene cannot be shown (counts that do not match, an invalid id).
    #[error("3D viewer{}: {reason}", if layer.is_empty() { String::new() } else { format!(" layer `{layer}`") })]
    Viewer {
        /// The layer's name (empty for the scene as a whole).
        layer: String,
        /// What is wrong.
        reason: String,
    },
}
