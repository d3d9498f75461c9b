//! (in progress: EGI engineer)
