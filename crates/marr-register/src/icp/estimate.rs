//! Closed-form and linearised rigid-transform estimators over weighted correspondences.
//!
//! - [`point_to_point`]: Horn's closed-form quaternion (seed 002 eq. 1; Horn 1987): the
//!   rotation is the eigenvector of the largest eigenvalue of a 4 x 4 symmetric matrix built
//!   from the cross-covariance, the translation maps the weighted centroids.
//! - [`point_to_plane`]: one Gauss-Newton step of `sum w (n · (R p + t - q))^2` (Chen &
//!   Medioni 1992; Low 2004), 6 x 6 normal equations in a centred, length-normalised frame so
//!   the condition number compares like with like; the small rotation is then applied
//!   exactly (axis-angle), not as the linearised matrix.
//!
//! Both return `Err(reason)` when the geometry does not determine the pose (coincident or
//! collinear points, planar or otherwise sliding target geometry).

use nalgebra::{
    Isometry3, Matrix3, Matrix4, Matrix6, Point3, SymmetricEigen, Translation3, UnitQuaternion,
    Vector3, Vector6,
};

/// Smallest eigenvalue ratio (min / max) of the normalised normal equations accepted as
/// well-posed. A plane leaves three exact zeros (ratio ~1e-17); a slightly curved patch
/// (radius of curvature 100x its size) gives ~1e-5.
pub const MIN_CONDITION: f64 = 1e-7;

/// One weighted correspondence: the source point (already moved by the current pose), its
/// match on the target, and the target normal there (unit; only for point-to-plane).
#[derive(Debug, Clone, Copy)]
pub struct Pair {
    /// Source point in the target frame (current estimate applied).
    pub p: Point3<f64>,
    /// Matched target point.
    pub q: Point3<f64>,
    /// Unit normal of the target at `q` (NaN when unknown).
    pub n: Vector3<f64>,
    /// Weight (robust kernel), >= 0.
    pub w: f64,
}

fn weighted_centroids(pairs: &[Pair]) -> Option<(f64, Vector3<f64>, Vector3<f64>)> {
    let mut sw = 0.0;
    let mut cp = Vector3::zeros();
    let mut cq = Vector3::zeros();
    for pr in pairs {
        sw += pr.w;
        cp += pr.p.coords * pr.w;
        cq += pr.q.coords * pr.w;
    }
    (sw > 0.0 && sw.is_finite()).then(|| (sw, cp / sw, cq / sw))
}

/// Horn's closed-form absolute orientation: the weighted least-squares rigid motion
/// `delta` with `q ≈ delta * p`.
///
/// # Errors
/// A reason string when the weights sum to zero or the source points are coincident or
/// collinear (rotation about their line is undetermined).
pub fn point_to_point(pairs: &[Pair]) -> Result<Isometry3<f64>, String> {
    let (sw, cp, cq) = weighted_centroids(pairs).ok_or("all correspondence weights are zero")?;
    let mut s = Matrix3::zeros();
    let mut scatter = Matrix3::zeros();
    for pr in pairs {
        let a = pr.p.coords - cp;
        let b = pr.q.coords - cq;
        s += a * b.transpose() * pr.w;
        scatter += a * a.transpose() * pr.w;
    }
    s /= sw;
    scatter /= sw;
    let ev = SymmetricEigen::new(scatter).eigenvalues;
    let mut l = [ev[0], ev[1], ev[2]];
    l.sort_by(|a, b| b.total_cmp(a));
    if l[0].is_nan() || l[0] <= 0.0 {
        return Err("all matched source points coincide".into());
    }
    if l[1] < 1e-10 * l[0] {
        return Err(format!(
            "matched source points are collinear (scatter eigenvalues {:.3e}, {:.3e}, {:.3e} m^2): rotation about their line is undetermined",
            l[0], l[1], l[2]
        ));
    }
    let (sxx, sxy, sxz) = (s[(0, 0)], s[(0, 1)], s[(0, 2)]);
    let (syx, syy, syz) = (s[(1, 0)], s[(1, 1)], s[(1, 2)]);
    let (szx, szy, szz) = (s[(2, 0)], s[(2, 1)], s[(2, 2)]);
    #[rustfmt::skip]
    let n = Matrix4::new(
        sxx + syy + szz, syz - szy,        szx - sxz,        sxy - syx,
        syz - szy,       sxx - syy - szz,  sxy + syx,        szx + sxz,
        szx - sxz,       sxy + syx,        -sxx + syy - szz, syz + szy,
        sxy - syx,       szx + sxz,        syz + szy,        -sxx - syy + szz,
    );
    let eig = SymmetricEigen::new(n);
    let imax = eig.eigenvalues.imax();
    let v = eig.eigenvectors.column(imax);
    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(v[0], v[1], v[2], v[3]));
    if !q.coords.iter().all(|c| c.is_finite()) {
        return Err("Horn's eigen-solution is not finite".into());
    }
    let t = cq - q * cp;
    Ok(Isometry3::from_parts(Translation3::from(t), q))
}

/// One linearised point-to-plane step: the motion `delta` reducing
/// `sum w (n · (delta * p - q))^2`.
///
/// # Errors
/// A reason string when the weights sum to zero, a normal is not finite, or the normal
/// equations are rank deficient (condition below [`MIN_CONDITION`]: planar overlap,
/// a cylinder's or sphere's sliding directions, collinear points).
pub fn point_to_plane(pairs: &[Pair]) -> Result<Isometry3<f64>, String> {
    let (sw, cp, _) = weighted_centroids(pairs).ok_or("all correspondence weights are zero")?;
    let mut r2 = 0.0;
    for pr in pairs {
        r2 += pr.w * (pr.p.coords - cp).norm_squared();
    }
    let len = (r2 / sw).sqrt();
    if len.is_nan() || len <= 0.0 {
        return Err("all matched source points coincide".into());
    }
    let mut a: Matrix6<f64> = Matrix6::zeros();
    let mut b: Vector6<f64> = Vector6::zeros();
    for pr in pairs {
        if pr.w == 0.0 {
            continue;
        }
        let u = (pr.p.coords - cp) / len;
        let c = u.cross(&pr.n);
        let j = Vector6::new(c.x, c.y, c.z, pr.n.x, pr.n.y, pr.n.z);
        let r = pr.n.dot(&(pr.p - pr.q));
        // Upper triangle only; mirrored below.
        for i in 0..6 {
            let wi = pr.w * j[i];
            for k in i..6 {
                a[(i, k)] += wi * j[k];
            }
            b[i] -= wi * r;
        }
    }
    for i in 0..6 {
        for k in 0..i {
            a[(i, k)] = a[(k, i)];
        }
    }
    if !a.iter().all(|v| v.is_finite()) || !b.iter().all(|v| v.is_finite()) {
        return Err("point-to-plane system is not finite (NaN normal?)".into());
    }
    let ev = SymmetricEigen::new(a / sw).eigenvalues;
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for &e in ev.iter() {
        lo = lo.min(e);
        hi = hi.max(e);
    }
    if hi.is_nan() || hi <= 0.0 || lo.is_nan() || lo < MIN_CONDITION * hi {
        return Err(format!(
            "point-to-plane normal equations are rank deficient (eigenvalue ratio {:.1e} < {:.0e}): the overlap is planar, collinear or slides along itself (cylinder, sphere)",
            (lo / hi).max(0.0),
            MIN_CONDITION
        ));
    }
    let x = a
        .cholesky()
        .ok_or("point-to-plane normal equations are not positive definite")?
        .solve(&b);
    let omega = Vector3::new(x[0], x[1], x[2]) / len;
    let t = Vector3::new(x[3], x[4], x[5]);
    let rot = UnitQuaternion::from_scaled_axis(omega);
    // delta(p) = R (p - c) + c + t
    let trans = cp - rot * cp + t;
    Ok(Isometry3::from_parts(Translation3::from(trans), rot))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pairs_from(ps: &[Point3<f64>], m: &Isometry3<f64>) -> Vec<Pair> {
        ps.iter()
            .map(|p| Pair {
                p: *p,
                q: m * p,
                n: Vector3::from_element(f64::NAN),
                w: 1.0,
            })
            .collect()
    }

    #[test]
    fn horn_recovers_exact_motion() {
        let ps: Vec<Point3<f64>> = (0..50)
            .map(|i| {
                let f = i as f64;
                Point3::new(
                    (f * 0.37).sin(),
                    (f * 0.71).cos(),
                    (f * 0.13).sin() * f / 50.0,
                )
            })
            .collect();
        let m = Isometry3::new(Vector3::new(0.1, -0.2, 0.3), Vector3::new(0.3, -0.5, 0.2));
        let d = point_to_point(&pairs_from(&ps, &m)).unwrap();
        let (ang, tr) = marr_geom::transform::pose_difference(&d, &m);
        assert!(
            ang < 1e-12 && tr < 1e-12,
            "Horn error {ang} rad, {tr} m (want < 1e-12)"
        );
    }

    #[test]
    fn horn_rejects_collinear() {
        let ps: Vec<Point3<f64>> = (0..10).map(|i| Point3::new(i as f64, 0.0, 0.0)).collect();
        let e = point_to_point(&pairs_from(&ps, &Isometry3::identity())).unwrap_err();
        assert!(e.contains("collinear"), "{e}");
    }
}
