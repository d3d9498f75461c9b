//! (in progress: NURBS engineer)
