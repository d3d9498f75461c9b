//! (in progress: NURBS-fitting engineer)
