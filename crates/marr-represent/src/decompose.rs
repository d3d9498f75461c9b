//! (in progress: generalized-cylinder engineer)
