//! (in progress: curvature engineer)
