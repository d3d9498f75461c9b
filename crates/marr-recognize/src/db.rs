//! (in progress: database engineer)
