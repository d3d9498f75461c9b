//! (in progress: normals engineer)
