//! (in progress: triangulation engineer)
