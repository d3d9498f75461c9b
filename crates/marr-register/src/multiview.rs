//! (in progress: global-alignment engineer)
