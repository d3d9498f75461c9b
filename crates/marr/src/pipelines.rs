//! End-to-end workflows over in-memory types, shared by the CLI and tests.

pub mod info;
