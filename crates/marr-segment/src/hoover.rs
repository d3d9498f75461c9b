//! (in progress: evaluation engineer)
