//! Closed-form eigen-decomposition of symmetric 3x3 matrices (the hot path of every
//! covariance-based normal and curvature estimator).
//!
//! # Algorithm
//! D. Eberly, *A Robust Eigensolver for 3x3 Symmetric Matrices* (Geometric Tools, 2014,
//! rev. 2021), the non-iterative variant:
//! 1. shift by `q = trace / 3` and scale by the largest absolute entry of `A - qI`, so the
//!    working matrix `B` has trace 0 and entries in `[-1, 1]` (this removes the overflow,
//!    underflow and near-identity cancellation problems of the plain Cardano formula);
//! 2. the eigenvalues of `B` are `2 cos(θ + 2πk/3)` scaled by `p = sqrt(tr(B²)/6)`, with
//!    `cos 3θ = det(B/p)/2` (trigonometric solution of the characteristic cubic);
//! 3. the eigenvector of the eigenvalue farthest from the other two (it is always separated
//!    from them by at least `√3 p`) is the longest cross product of two rows of `B - βI`;
//!    its eigenvalue is refined as a Rayleigh quotient;
//! 4. the other two pairs solve the 2x2 symmetric problem in the orthogonal complement of
//!    that vector exactly (one Jacobi rotation, as in Eberly's `ComputeEigenvector1` but
//!    without trusting the trigonometric values, whose error grows like `sqrt(ε)` near a
//!    repeated pair). Repeated eigenvalues need no special case, and the vectors are
//!    orthonormal and right-handed by construction.
//!
//! Non-finite input yields NaN output (no iteration can hang on it); if the closed form ever
//! produces a non-finite or degenerate result on finite input, the solver falls back to
//! nalgebra's iterative [`nalgebra::SymmetricEigen`] (reported in [`Eigen3::method`]).
//!
//! Written by hand because nalgebra only offers the iterative QR solver, which is several
//! times slower on 3x3 matrices; the implementation is checked against it in the tests.

use nalgebra::{Matrix3, Vector3};

/// How an [`Eigen3`] was computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EigenMethod {
    /// The closed-form (trigonometric + cross product) path.
    ClosedForm,
    /// The matrix was a multiple of the identity (or zero): trivial solution.
    Scalar,
    /// nalgebra's iterative `SymmetricEigen` (fallback).
    Iterative,
    /// The input held a NaN or infinity; values and vectors are NaN.
    NonFinite,
}

/// Eigen-decomposition of a symmetric 3x3 matrix: `A = Σ values[i] vectors[i] vectors[i]ᵀ`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Eigen3 {
    /// Eigenvalues in ascending order (`values[0]` is the smallest).
    pub values: [f64; 3],
    /// Unit eigenvectors, `vectors[i]` belongs to `values[i]`; orthonormal, right-handed.
    pub vectors: [Vector3<f64>; 3],
    /// Which path produced the result.
    pub method: EigenMethod,
}

impl Eigen3 {
    /// The eigenvector of the smallest eigenvalue (a plane normal for a covariance matrix).
    pub fn smallest_vector(&self) -> Vector3<f64> {
        self.vectors[0]
    }
}

/// Eigenvalues (ascending) and orthonormal eigenvectors of the symmetric matrix `m`.
///
/// The two off-diagonal triangles are averaged, so a slightly asymmetric matrix (from
/// rounding) is treated as its symmetric part.
///
/// # Example
/// ```
/// use marr_features::eigen::symmetric_eigen3;
/// use nalgebra::Matrix3;
/// let e = symmetric_eigen3(&Matrix3::from_diagonal(&nalgebra::Vector3::new(3.0, 1.0, 2.0)));
/// assert!((e.values[0] - 1.0).abs() < 1e-12 && (e.values[2] - 3.0).abs() < 1e-12);
/// assert!((e.vectors[0].y.abs() - 1.0).abs() < 1e-12);
/// ```
pub fn symmetric_eigen3(m: &Matrix3<f64>) -> Eigen3 {
    let a00 = m[(0, 0)];
    let a11 = m[(1, 1)];
    let a22 = m[(2, 2)];
    let a01 = 0.5 * (m[(0, 1)] + m[(1, 0)]);
    let a02 = 0.5 * (m[(0, 2)] + m[(2, 0)]);
    let a12 = 0.5 * (m[(1, 2)] + m[(2, 1)]);
    symmetric_eigen3_parts(a00, a01, a02, a11, a12, a22)
}

/// As [`symmetric_eigen3`], from the six distinct entries `a00 a01 a02 a11 a12 a22`.
pub fn symmetric_eigen3_parts(
    a00: f64,
    a01: f64,
    a02: f64,
    a11: f64,
    a12: f64,
    a22: f64,
) -> Eigen3 {
    let all = [a00, a01, a02, a11, a12, a22];
    if all.iter().any(|v| !v.is_finite()) {
        let nan = Vector3::repeat(f64::NAN);
        return Eigen3 {
            values: [f64::NAN; 3],
            vectors: [nan; 3],
            method: EigenMethod::NonFinite,
        };
    }
    let q = (a00 + a11 + a22) / 3.0;
    let (b00, b11, b22) = (a00 - q, a11 - q, a22 - q);
    let scale = [b00, b11, b22, a01, a02, a12]
        .iter()
        .fold(0.0f64, |acc, v| acc.max(v.abs()));
    if scale == 0.0 || scale <= f64::EPSILON * q.abs() * 1e-3 {
        return Eigen3 {
            values: [q; 3],
            vectors: [Vector3::x(), Vector3::y(), Vector3::z()],
            method: EigenMethod::Scalar,
        };
    }
    let inv = 1.0 / scale;
    let (b00, b11, b22) = (b00 * inv, b11 * inv, b22 * inv);
    let (b01, b02, b12) = (a01 * inv, a02 * inv, a12 * inv);
    match closed_form(b00, b01, b02, b11, b12, b22) {
        Some((beta, vectors)) => {
            let values = [
                q + scale * beta[0],
                q + scale * beta[1],
                q + scale * beta[2],
            ];
            Eigen3 {
                values,
                vectors,
                method: EigenMethod::ClosedForm,
            }
        }
        None => iterative(&Matrix3::new(a00, a01, a02, a01, a11, a12, a02, a12, a22)),
    }
}

/// nalgebra's iterative solver, sorted ascending and made right-handed.
fn iterative(m: &Matrix3<f64>) -> Eigen3 {
    let se = nalgebra::SymmetricEigen::new(*m);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| se.eigenvalues[i].total_cmp(&se.eigenvalues[j]));
    let values = [
        se.eigenvalues[order[0]],
        se.eigenvalues[order[1]],
        se.eigenvalues[order[2]],
    ];
    let v0: Vector3<f64> = se.eigenvectors.column(order[0]).into_owned().normalize();
    let v1: Vector3<f64> = se.eigenvectors.column(order[1]).into_owned().normalize();
    let v2 = v0.cross(&v1);
    Eigen3 {
        values,
        vectors: [v0, v1, v2],
        method: EigenMethod::Iterative,
    }
}

/// Eberly's solver on a trace-free matrix with entries in [-1, 1] (not all zero).
/// Returns ascending eigenvalues and right-handed orthonormal vectors, or `None` when the
/// arithmetic degenerated (never observed on finite input; the caller falls back).
#[allow(clippy::type_complexity)]
fn closed_form(
    b00: f64,
    b01: f64,
    b02: f64,
    b11: f64,
    b12: f64,
    b22: f64,
) -> Option<([f64; 3], [Vector3<f64>; 3])> {
    let off = b01 * b01 + b02 * b02 + b12 * b12;
    if off == 0.0 {
        // Diagonal: sort the diagonal entries.
        let mut pairs = [
            (b00, Vector3::x()),
            (b11, Vector3::y()),
            (b22, Vector3::z()),
        ];
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let v0 = pairs[0].1;
        let v1 = pairs[1].1;
        return Some((
            [pairs[0].0, pairs[1].0, pairs[2].0],
            [v0, v1, v0.cross(&v1)],
        ));
    }
    // The matrix is already trace-free up to rounding; shift once more for accuracy.
    let q = (b00 + b11 + b22) / 3.0;
    let (c00, c11, c22) = (b00 - q, b11 - q, b22 - q);
    let p = ((c00 * c00 + c11 * c11 + c22 * c22 + 2.0 * off) / 6.0).sqrt();
    if p.is_nan() || p <= 0.0 {
        return None;
    }
    let m00 = c11 * c22 - b12 * b12;
    let m01 = b01 * c22 - b12 * b02;
    let m02 = b01 * b12 - c11 * b02;
    let det = (c00 * m00 - b01 * m01 + b02 * m02) / (p * p * p);
    let half_det = (0.5 * det).clamp(-1.0, 1.0);
    let angle = half_det.acos() / 3.0;
    const TWO_THIRDS_PI: f64 = 2.094_395_102_393_195_5;
    let beta2 = 2.0 * angle.cos();
    let beta0 = 2.0 * (angle + TWO_THIRDS_PI).cos();
    let rows = [
        Vector3::new(b00, b01, b02),
        Vector3::new(b01, b11, b12),
        Vector3::new(b02, b12, b22),
    ];
    // The eigenvalue farthest from the other two: its eigenvector is well conditioned and
    // its trigonometric value is accurate (d cos / dθ vanishes where the other two meet).
    let sep = if half_det >= 0.0 {
        q + p * beta2
    } else {
        q + p * beta0
    };
    let w = eigenvector_separated(&rows, sep)?;
    let bw = Vector3::new(rows[0].dot(&w), rows[1].dot(&w), rows[2].dot(&w));
    let lw = w.dot(&bw);
    // The other two: an exact 2x2 symmetric problem in the orthogonal complement of w
    // (one Jacobi rotation), so a (nearly) repeated pair costs no accuracy.
    let (u, v) = orthogonal_complement(&w);
    let bu = Vector3::new(rows[0].dot(&u), rows[1].dot(&u), rows[2].dot(&u));
    let bv = Vector3::new(rows[0].dot(&v), rows[1].dot(&v), rows[2].dot(&v));
    let (m00, m01, m11) = (u.dot(&bu), u.dot(&bv), v.dot(&bv));
    let (c, s) = if m01 == 0.0 {
        (1.0, 0.0)
    } else {
        let theta = (m11 - m00) / (2.0 * m01);
        let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
        let c = 1.0 / (t * t + 1.0).sqrt();
        (c, t * c)
    };
    let la = c * c * m00 - 2.0 * s * c * m01 + s * s * m11;
    let lb = s * s * m00 + 2.0 * s * c * m01 + c * c * m11;
    let a = u * c - v * s;
    let b = u * s + v * c;
    let mut pairs = [(lw, w), (la, a), (lb, b)];
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0));
    let v0 = pairs[0].1;
    let v1 = pairs[1].1;
    let v2 = v0.cross(&v1);
    let vals = [pairs[0].0, pairs[1].0, pairs[2].0];
    let ok = [v0, v1, v2].iter().all(|v| v.iter().all(|c| c.is_finite()))
        && vals.iter().all(|l| l.is_finite());
    ok.then_some((vals, [v0, v1, v2]))
}

/// Eigenvector of a simple eigenvalue: the longest cross product of two rows of `B - λI`.
fn eigenvector_separated(rows: &[Vector3<f64>; 3], lambda: f64) -> Option<Vector3<f64>> {
    let r0 = rows[0] - Vector3::new(lambda, 0.0, 0.0);
    let r1 = rows[1] - Vector3::new(0.0, lambda, 0.0);
    let r2 = rows[2] - Vector3::new(0.0, 0.0, lambda);
    let c01 = r0.cross(&r1);
    let c02 = r0.cross(&r2);
    let c12 = r1.cross(&r2);
    let (d01, d02, d12) = (c01.norm_squared(), c02.norm_squared(), c12.norm_squared());
    let (best, d) = if d01 >= d02 && d01 >= d12 {
        (c01, d01)
    } else if d02 >= d12 {
        (c02, d02)
    } else {
        (c12, d12)
    };
    // The separated eigenvalue is at least sqrt(3) p away from the others and p >= 1/sqrt(6)
    // after scaling, so a healthy cross product has |c|^2 of order 1; 1e-24 only catches
    // broken arithmetic.
    (d > 1e-24).then(|| best / d.sqrt())
}

/// A right-handed orthonormal basis `(u, v)` of the plane orthogonal to the unit vector `w`.
fn orthogonal_complement(w: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let u = if w.x.abs() > w.y.abs() {
        Vector3::new(-w.z, 0.0, w.x) / (w.x * w.x + w.z * w.z).sqrt()
    } else {
        Vector3::new(0.0, w.z, -w.y) / (w.y * w.y + w.z * w.z).sqrt()
    };
    (u, w.cross(&u))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn check_decomposition(m: &Matrix3<f64>, e: &Eigen3, tol: f64) {
        let scale = m.abs().max().max(1e-300);
        for i in 0..3 {
            let v = e.vectors[i];
            assert!(
                (v.norm() - 1.0).abs() < 1e-12,
                "unit eigenvector {i}: |v| = {}",
                v.norm()
            );
            let r = m * v - v * e.values[i];
            assert!(
                r.norm() <= tol * scale,
                "residual |Av - λv| = {} > {tol} * {scale}",
                r.norm()
            );
            for j in 0..i {
                assert!(v.dot(&e.vectors[j]).abs() < 1e-12, "orthogonal {i} {j}");
            }
        }
        assert!(
            e.values[0] <= e.values[1] && e.values[1] <= e.values[2],
            "ascending"
        );
        assert!(
            (e.vectors[0].cross(&e.vectors[1]) - e.vectors[2]).norm() < 1e-12,
            "right-handed"
        );
    }

    fn compare_with_nalgebra(m: &Matrix3<f64>) {
        let e = symmetric_eigen3(m);
        let r = iterative(m);
        let spectral = r.values[0].abs().max(r.values[2].abs()).max(1e-300);
        for i in 0..3 {
            let d = (e.values[i] - r.values[i]).abs();
            assert!(
                d <= 1e-9 * spectral,
                "eigenvalue {i}: closed form {} vs SymmetricEigen {} (tol 1e-9 * {spectral})",
                e.values[i],
                r.values[i]
            );
        }
        check_decomposition(m, &e, 1e-9);
        let gap = (r.values[1] - r.values[0]) / spectral;
        if gap > 1e-3 {
            let c = e.vectors[0].dot(&r.vectors[0]).abs().min(1.0);
            let angle = c.acos();
            assert!(
                angle < 1e-6,
                "smallest eigenvector angle {angle} rad vs SymmetricEigen (gap {gap})"
            );
        }
    }

    #[test]
    fn special_matrices() {
        let cases = [
            Matrix3::zeros(),
            Matrix3::identity(),
            Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 2.0)),
            Matrix3::from_diagonal(&Vector3::new(2.0, 1.0, 1.0)),
            Matrix3::from_diagonal(&Vector3::new(-1.0, 0.0, 1e-20)),
            {
                let v = Vector3::new(1.0, 2.0, -0.5);
                v * v.transpose()
            },
            {
                let v = Vector3::new(1.0, 2.0, -0.5).normalize();
                Matrix3::identity() * 3.0 - v * v.transpose()
            },
            Matrix3::identity() * 1e12
                + Matrix3::new(0.0, 1e-3, 0.0, 1e-3, 0.0, 0.0, 0.0, 0.0, 0.0),
            Matrix3::new(1e-200, 0.0, 3e-201, 0.0, 2e-200, 0.0, 3e-201, 0.0, 0.0),
        ];
        for m in &cases {
            compare_with_nalgebra(m);
        }
        let e = symmetric_eigen3(&Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 2.0)));
        assert!(
            (e.vectors[2].z.abs() - 1.0).abs() < 1e-12,
            "diag(1,1,2): top vector is z"
        );
        let e = symmetric_eigen3(&Matrix3::new(
            f64::NAN,
            0.0,
            0.0,
            0.0,
            1.0,
            0.0,
            0.0,
            0.0,
            1.0,
        ));
        assert_eq!(e.method, EigenMethod::NonFinite);
    }

    fn rotation(ax: f64, ay: f64, az: f64) -> Matrix3<f64> {
        *nalgebra::Rotation3::from_euler_angles(ax, ay, az).matrix()
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 2000, rng_seed: proptest::test_runner::RngSeed::Fixed(7), ..ProptestConfig::default() })]

        #[test]
        fn random_symmetric_matches_nalgebra(e in proptest::array::uniform6(-10.0f64..10.0)) {
            let m = Matrix3::new(e[0], e[1], e[2], e[1], e[3], e[4], e[2], e[4], e[5]);
            compare_with_nalgebra(&m);
        }

        #[test]
        fn random_spectra_match_nalgebra(
            l in proptest::array::uniform3(-1.0f64..1.0),
            rep in 0usize..4,
            ang in proptest::array::uniform3(-3.0f64..3.0),
            log_scale in -6.0f64..6.0,
        ) {
            // Repeated / nearly repeated eigenvalues in a random frame.
            let mut l = l;
            match rep {
                1 => l[1] = l[0],
                2 => { l[1] = l[0]; l[2] = l[0] + 1e-9; }
                3 => l[2] = 0.0,
                _ => {}
            }
            let r = rotation(ang[0], ang[1], ang[2]);
            let m = r * Matrix3::from_diagonal(&Vector3::from(l)) * r.transpose() * 10f64.powf(log_scale);
            let m = (m + m.transpose()) * 0.5;
            compare_with_nalgebra(&m);
        }

        #[test]
        fn thin_covariances(ang in proptest::array::uniform3(-3.0f64..3.0), thin in 1e-8f64..1e-2) {
            // Covariances of near-planar patches: the normal is the smallest eigenvector.
            let r = rotation(ang[0], ang[1], ang[2]);
            let m = r * Matrix3::from_diagonal(&Vector3::new(thin, 1.0, 1.3)) * r.transpose();
            let e = symmetric_eigen3(&m);
            let truth = r.column(0).into_owned();
            let angle = e.vectors[0].dot(&truth).abs().min(1.0).acos();
            prop_assert!(angle < 1e-6, "normal angle {} rad (thickness {})", angle, thin);
            prop_assert!((e.values[0] - thin).abs() < 1e-12, "λ0 {} vs {}", e.values[0], thin);
        }
    }
}
