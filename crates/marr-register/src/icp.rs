//! (in progress: ICP engineer)
