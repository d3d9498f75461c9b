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
}
