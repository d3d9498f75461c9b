//! (in progress: segmentation engineer)
