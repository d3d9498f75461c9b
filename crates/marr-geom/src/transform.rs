//! Rigid transforms: helpers around `nalgebra::Isometry3<f64>`.
//!
//! Poses are named `a_from_b` and map points of frame `b` into frame `a`.

use nalgebra::{Isometry3, Matrix4, Rotation3, Translation3, UnitQuaternion};

/// Builds an isometry from a row-major 4 x 4 homogeneous matrix, re-orthonormalising the
/// rotation block (matrices in text files carry 6 to 8 significant digits).
///
/// Returns `None` if the last row is not `0 0 0 1` (to 1e-6), or the rotation block is not
/// orthonormal to [`RIGID_ORTHONORMAL_TOL`] (a scale, a shear: not a rigid motion, and never
/// silently replaced by the nearest rotation), singular or a reflection.
pub fn isometry_from_matrix(m: &Matrix4<f64>) -> Option<Isometry3<f64>> {
    let last = m.row(3);
    if (last[0].abs() + last[1].abs() + last[2].abs() + (last[3] - 1.0).abs()) > 1e-6 {
        return None;
    }
    let r = m.fixed_view::<3, 3>(0, 0).into_owned();
    if !r.iter().all(|v| v.is_finite()) || r.determinant() <= 0.0 {
        return None;
    }
    if rotation_block_error(m) > RIGID_ORTHONORMAL_TOL {
        return None;
    }
    let rot = Rotation3::from_matrix_eps(&r, 1e-12, 100, Rotation3::identity());
    let t = Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
    Some(Isometry3::from_parts(
        t,
        UnitQuaternion::from_rotation_matrix(&rot),
    ))
}

/// Largest `|R^T R - I|` entry of a matrix read as a rigid motion: text matrices carry 6 to 8
/// digits, a scale or a shear is far beyond it.
pub const RIGID_ORTHONORMAL_TOL: f64 = 1e-5;

/// The largest entry of `|R^T R - I|` for the rotation block `R` of `m` (0 for a rotation;
/// NaN for non-finite entries).
pub fn rotation_block_error(m: &Matrix4<f64>) -> f64 {
    let r = m.fixed_view::<3, 3>(0, 0).into_owned();
    let e = r.transpose() * r - nalgebra::Matrix3::identity();
    if e.iter().any(|v| v.is_nan()) {
        return f64::NAN;
    }
    e.abs().max()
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scale_and_shear_are_not_rigid() {
        let rigid = Matrix4::new(
            0.0, -1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 2.0, 0.0, 0.0, 1.0, 3.0, 0.0, 0.0, 0.0, 1.0,
        );
        assert!(isometry_from_matrix(&rigid).is_some());
        let mut scaled = rigid;
        scaled.fixed_view_mut::<3, 3>(0, 0).scale_mut(2.0);
        assert!(isometry_from_matrix(&scaled).is_none(), "scale 2");
        let mut shear = Matrix4::identity();
        shear[(0, 1)] = 0.3;
        assert!(isometry_from_matrix(&shear).is_none(), "shear");
        // Six printed digits are still a pose.
        let mut printed = Matrix4::identity();
        printed[(0, 0)] = 0.999_999_5;
        assert!(isometry_from_matrix(&printed).is_some());
    }
}
