//! # marr-recognize — the model database and recognition
//!
//! **In:** objects (CAD source, representations from `marr-represent`, simulated views with
//! poses). **Out:** a versioned SQLite model database ([`db`]) and, later, recognition of an
//! object and its pose from one view. **Next:** the `marr` facade and the CLI.

pub mod db;
