//! # marr-py — the Python package `marr`
//!
//! **In:** NumPy arrays and file paths from Python. **Out:** NumPy arrays, result objects
//! and files. The extension module `marr._marr` is a thin shell over the facade crate
//! `marr` (its `pipelines`), as the CLI is: each function converts its arguments, calls the
//! same pipeline function `marr-cli` calls for the same command, with the GIL released
//! (`Python::detach`) during the work, and converts the answer back. It holds no
//! algorithm. The Python layer (`python/marr/__init__.py`) checks shapes and dtypes, and
//! documents every function with its units (metres, radians unless a name says otherwise).
//!
//! Errors are mapped in one place ([`errors`]): a file that cannot be read or written
//! raises `marr.MarrIOError` (a subclass of `marr.MarrError` and `OSError`), any other
//! error of the library `marr.MarrError`; both carry the Rust error's message with its
//! causes. Bad arguments (shapes, dtypes, unknown names) raise `ValueError`.

use pyo3::prelude::*;

mod convert;
mod errors;
mod functions;
mod types;

/// The extension module `marr._marr` (wrapped by the Python package `marr`).
#[pymodule]
fn _marr(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<types::Geometry>()?;
    m.add_class::<types::Segmentation>()?;
    m.add_class::<types::ModelDb>()?;
    m.add_function(wrap_pyfunction!(functions::read, m)?)?;
    m.add_function(wrap_pyfunction!(functions::write, m)?)?;
    m.add_function(wrap_pyfunction!(functions::estimate_normals, m)?)?;
    m.add_function(wrap_pyfunction!(functions::curvature, m)?)?;
    m.add_function(wrap_pyfunction!(functions::register, m)?)?;
    m.add_function(wrap_pyfunction!(functions::register_global, m)?)?;
    m.add_function(wrap_pyfunction!(functions::merge, m)?)?;
    m.add_function(wrap_pyfunction!(functions::segment, m)?)?;
    m.add_function(wrap_pyfunction!(functions::scan, m)?)?;
    m.add_function(wrap_pyfunction!(functions::part_names, m)?)?;
    m.add_function(wrap_pyfunction!(functions::hk_classes, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
