//! (in progress: simulator engineer)
