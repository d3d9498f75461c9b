//! (in progress: CAD ground-truth engineer)
