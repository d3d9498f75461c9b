//! (in progress: parts engineer)
