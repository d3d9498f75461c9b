//! (in progress: B-rep engineer)
