//! The one place Rust errors become Python exceptions.
//!
//! | Rust | Python |
//! |---|---|
//! | any error whose chain holds a [`marr::io::IoError`] (unreadable, malformed or unwritable file, an output that exists) | `marr.MarrIOError` (subclass of `marr.MarrError` and `OSError`) |
//! | any other library error (too few points, bad parameters the library refused, ...) | `marr.MarrError` |
//! | a bad argument found by this shell (shape, dtype, unknown name) | `ValueError` |
//!
//! The message is the error and its causes joined by `": "`, leaving out a cause whose text
//! the message already holds (as the CLI prints it). The exception classes live in
//! `marr._errors` (Python), so that `MarrIOError` can derive from both `MarrError` and
//! `OSError`.

use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyType;

/// Which Python exception a failure raises.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// `marr.MarrIOError`.
    Io,
    /// `marr.MarrError`.
    Library,
    /// `ValueError`.
    Argument,
}

/// A failure computed without the GIL, raised once it is held again.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Failure {
    /// The exception class.
    pub kind: Kind,
    /// The message.
    pub message: String,
}

impl Failure {
    /// A bad argument (`ValueError`).
    pub fn argument(message: impl Into<String>) -> Self {
        Self {
            kind: Kind::Argument,
            message: message.into(),
        }
    }

    /// A library error (`marr.MarrError`) with a message of this shell's own.
    pub fn library(message: impl Into<String>) -> Self {
        Self {
            kind: Kind::Library,
            message: message.into(),
        }
    }

    /// A library error, its context first (`"registering: ..."`).
    pub fn context(self, what: &str) -> Self {
        Self {
            message: format!("{what}: {}", self.message),
            ..self
        }
    }
}

impl<E: std::error::Error + 'static> From<E> for Failure {
    fn from(e: E) -> Self {
        let mut message = String::new();
        let mut io = false;
        let mut cause: Option<&(dyn std::error::Error + 'static)> = Some(&e);
        while let Some(c) = cause {
            io |= c.downcast_ref::<marr::io::IoError>().is_some()
                || c.downcast_ref::<std::io::Error>().is_some();
            let text = c.to_string();
            if !message.contains(&text) {
                if !message.is_empty() {
                    message.push_str(": ");
                }
                message.push_str(&text);
            }
            cause = c.source();
        }
        Self {
            kind: if io { Kind::Io } else { Kind::Library },
            message,
        }
    }
}

impl From<Failure> for PyErr {
    fn from(f: Failure) -> Self {
        let name = match f.kind {
            Kind::Argument => return PyValueError::new_err(f.message),
            Kind::Io => "MarrIOError",
            Kind::Library => "MarrError",
        };
        Python::attach(|py| {
            let class = py
                .import("marr._errors")
                .and_then(|m| m.getattr(name))
                .and_then(|c| c.cast_into::<PyType>().map_err(PyErr::from));
            match class {
                Ok(class) => PyErr::from_type(class, f.message),
                // The Python half of the package is missing (the extension imported
                // alone): still raise, with the message.
                Err(_) => PyRuntimeError::new_err(f.message),
            }
        })
    }
}

/// The result type of the work done without the GIL.
pub type Outcome<T> = Result<T, Failure>;

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn file_errors_are_io_with_the_path_and_library_errors_are_not() {
        let missing = std::path::Path::new("/nonexistent/marr-py/bun.ply");
        let e = marr::io::read_path(missing, &marr::io::ReadOptions::default()).unwrap_err();
        let f = Failure::from(e);
        assert_eq!(f.kind, Kind::Io);
        assert!(
            f.message.contains("/nonexistent/marr-py/bun.ply"),
            "{}",
            f.message
        );
        // Two points span no tangent plane: a library error, not a file error.
        let c = marr::geom::PointCloud::from_points(vec![
            marr::geom::Point3::origin(),
            marr::geom::Point3::new(1.0, 0.0, 0.0),
        ]);
        let e = marr::pipelines::curvature::curvature_for(
            &marr::io::Geometry::Cloud(c),
            &Default::default(),
        )
        .unwrap_err();
        let f = Failure::from(e);
        assert_eq!(f.kind, Kind::Library);
        assert!(!f.message.is_empty());
        let f = f.context("curvature of two points");
        assert!(
            f.message.starts_with("curvature of two points: "),
            "{}",
            f.message
        );
    }
}
