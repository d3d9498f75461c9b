//! Rigid transforms: helpers around `nalgebra::Isometry3<f64>`.
//!
//! Poses are named `a_from_b` and map points of frame `b` into frame `a`.

use nalgebra::{Isometry3, Matrix4, Rotation3, Translation3, UnitQuaternion};

/// Builds an isometry from a row-major 4 x 4 homogeneous matrix, re-orthonormalising the
/// rotation block (matrices in text files carry 6 to 8 significant digits).
///
/// Returns `None` if the last row is not `0 0 0 1` (to 1e-6) or the rotation block is
/// singular or a reflection.
pub fn isometry_from_matrix(m: &Matrix4<f64>) -> Option<Isometry3<f64>> {
    let last = m.row(3);
    if (last[0].abs() + last[1].abs() + last[2].abs() + (last[3] - 1.0).abs()) > 1e-6 {
        return None;
    }
    let r = m.fixed_view::<3, 3>(0, 0).into_owned();
    if !r.iter().all(|v| v.is_finite()) || r.determinant() <= 0.0 {
        return None;
    }
    let rot = Rotation3::from_matrix_eps(&r, 1e-12, 100, Rotation3::identity());
    let t = Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
    Some(Isometry3::from_parts(
        t,
        UnitQuaternion::from_rotation_matrix(&rot),
    ))
}

/// The angle (radians) and translation distance (same unit as the poses) between two poses.
pub fn pose_difference(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let d = a.inverse() * b;
    (d.rotation.angle(), d.translation.vector.norm())
}

/// A 4 x 4 matrix from row-major nested vectors (missing entries are zero).
pub fn matrix4_from_rows(rows: &[Vec<f64>]) -> Matrix4<f64> {
    Matrix4::from_fn(|r, c| {
        rows.get(r)
            .and_then(|row| row.get(c))
            .copied()
            .unwrap_or(0.0)
    })
}
