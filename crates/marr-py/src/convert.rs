//! NumPy <-> marr conversions: copies in and out, any strides accepted (the arrays are
//! read through their views, so non-contiguous input needs no copy of its own).

use crate::errors::{Failure, Outcome};
use marr::geom::{Isometry3, Point3, Vector3};
use nalgebra::Matrix4;
use numpy::ndarray::{Array1, Array2, Array3, ArrayView2, ArrayView3};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3};
use pyo3::prelude::*;

/// `(N, 3)` rows as points.
pub fn points_from(a: ArrayView2<'_, f64>, what: &str) -> Outcome<Vec<Point3<f64>>> {
    if a.ncols() != 3 {
        return Err(Failure::argument(format!(
            "{what} must have shape (N, 3), got (N, {})",
            a.ncols()
        )));
    }
    Ok(a.rows()
        .into_iter()
        .map(|r| Point3::new(r[0], r[1], r[2]))
        .collect())
}

/// `(N, 3)` rows as vectors.
pub fn vectors_from(a: ArrayView2<'_, f64>, what: &str) -> Outcome<Vec<Vector3<f64>>> {
    Ok(points_from(a, what)?
        .into_iter()
        .map(|p| p.coords)
        .collect())
}

/// An `(H, W, 3)` grid as row-major points (NaN rows stay NaN: no return).
pub fn grid_from(a: ArrayView3<'_, f64>) -> Outcome<(usize, usize, Vec<Point3<f64>>)> {
    let (h, w, c) = a.dim();
    if c != 3 {
        return Err(Failure::argument(format!(
            "a grid must have shape (H, W, 3), got ({h}, {w}, {c})"
        )));
    }
    let mut pts = Vec::with_capacity(h * w);
    for row in a.outer_iter() {
        for p in row.outer_iter() {
            pts.push(Point3::new(p[0], p[1], p[2]));
        }
    }
    Ok((w, h, pts))
}

/// A 4 x 4 rigid motion (rotation block orthonormal to marr's one tolerance,
/// `marr_geom::transform::RIGID_ORTHONORMAL_TOL`, as pose files are read).
pub fn isometry_from(a: ArrayView2<'_, f64>, what: &str) -> Outcome<Isometry3<f64>> {
    if a.dim() != (4, 4) {
        return Err(Failure::argument(format!(
            "{what} must be a 4 x 4 matrix, got {:?}",
            a.shape()
        )));
    }
    let m = Matrix4::from_fn(|i, j| a[(i, j)]);
    if m.iter().any(|x| !x.is_finite()) {
        return Err(Failure::argument(format!(
            "{what} holds a non-finite entry"
        )));
    }
    let off = marr::geom::transform::rotation_block_error(&m);
    let tol = marr::geom::transform::RIGID_ORTHONORMAL_TOL;
    if off.is_nan() || off > tol {
        return Err(Failure::argument(format!(
            "{what}: the rotation block is not orthonormal (|R^T R - I| = {off:.1e} > {tol:.0e}): \
             a scale or a shear is not a rigid motion"
        )));
    }
    marr::geom::transform::isometry_from_matrix(&m)
        .ok_or_else(|| Failure::argument(format!("{what} is not a rigid motion")))
}

/// Points (or vectors, through `coords`) as an `(N, 3)` array.
pub fn rows3<'py>(
    py: Python<'py>,
    v: impl ExactSizeIterator<Item = [f64; 3]>,
) -> Bound<'py, PyArray2<f64>> {
    let n = v.len();
    let mut flat = Vec::with_capacity(3 * n);
    for r in v {
        flat.extend_from_slice(&r);
    }
    Array2::from_shape_vec((n, 3), flat)
        .unwrap_or_else(|_| Array2::zeros((0, 3)))
        .into_pyarray(py)
}

/// Points as an `(N, 3)` array.
pub fn points_array<'py>(py: Python<'py>, p: &[Point3<f64>]) -> Bound<'py, PyArray2<f64>> {
    rows3(py, p.iter().map(|p| [p.x, p.y, p.z]))
}

/// Vectors as an `(N, 3)` array.
pub fn vectors_array<'py>(py: Python<'py>, v: &[Vector3<f64>]) -> Bound<'py, PyArray2<f64>> {
    rows3(py, v.iter().map(|v| [v.x, v.y, v.z]))
}

/// Row-major per-pixel triples as an `(H, W, 3)` array.
pub fn grid_array<'py>(
    py: Python<'py>,
    w: usize,
    h: usize,
    v: impl Iterator<Item = [f64; 3]>,
) -> Bound<'py, PyArray3<f64>> {
    let mut flat = Vec::with_capacity(3 * w * h);
    for r in v {
        flat.extend_from_slice(&r);
    }
    Array3::from_shape_vec((h, w, 3), flat)
        .unwrap_or_else(|_| Array3::zeros((h, w, 3)))
        .into_pyarray(py)
}

/// Row-major per-pixel values as an `(H, W)` array.
pub fn image_array<'py, T: numpy::Element>(
    py: Python<'py>,
    w: usize,
    h: usize,
    v: Vec<T>,
) -> PyResult<Bound<'py, PyArray2<T>>> {
    Array2::from_shape_vec((h, w), v)
        .map(|a| a.into_pyarray(py))
        .map_err(|e| Failure::library(format!("image of {w} x {h}: {e}")).into())
}

/// A 1-D array.
pub fn vector_array<'py, T: numpy::Element>(py: Python<'py>, v: Vec<T>) -> Bound<'py, PyArray1<T>> {
    Array1::from_vec(v).into_pyarray(py)
}

/// A pose as a `(4, 4)` array.
pub fn pose_array<'py>(py: Python<'py>, p: &Isometry3<f64>) -> Bound<'py, PyArray2<f64>> {
    matrix_array(py, &marr::io::pose::pose_matrix(p))
}

/// A row-major 4 x 4 matrix as a `(4, 4)` array.
pub fn matrix_array<'py>(py: Python<'py>, m: &[[f64; 4]; 4]) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((4, 4), |(i, j)| m[i][j]).into_pyarray(py)
}

/// Any serialisable value as a Python object (through JSON: dicts, lists, floats, str).
pub fn to_python<'py, T: serde::Serialize>(py: Python<'py>, v: &T) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(v)
        .map_err(|e| PyErr::from(Failure::library(format!("encoding a result: {e}"))))?;
    py.import("json")?.call_method1("loads", (text,))
}
