//! Closed-form and linearised rigid-transform estimators over weighted correspondences.
//!
//! - [`point_to_point`]: Horn's closed-form quaternion (seed 002 eq. 1; Horn 1987): the
//!   rotation is the eigenvector of the largest eigenvalue of a 4 x 4 symmetric matrix built
//!   from the cross-covariance, the translation maps the weighted centroids.
//! - [`PlaneSystem`]: one Gauss-Newton step of `sum w (n · (R p + t - q))^2` (Chen &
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

/// One linearised point-to-plane step (serially, through [`PlaneSystem`]): the motion `delta` reducing
/// `sum w (n · (delta * p - q))^2`.
///
/// # Errors
/// A reason string when the weights sum to zero, a normal is not finite, or the normal
/// equations are rank deficient (condition below [`MIN_CONDITION`]: planar overlap,
/// a cylinder's or sphere's sliding directions, collinear points).
#[cfg(test)]
pub fn point_to_plane(pairs: &[Pair]) -> Result<Isometry3<f64>, String> {
    let origin = pairs.first().map_or(Point3::origin(), |p| p.p);
    let mut sys = PlaneSystem::new(origin);
    for pr in pairs {
        sys.add(&pr.p, &pr.q, &pr.n, pr.w);
    }
    sys.solve()
}

/// A [`PlaneSystem`] in its centred, scaled frame: `(A, b, centroid, RMS radius)`.
type Centred = (Matrix6<f64>, Vector6<f64>, Point3<f64>, f64);

/// The point-to-plane normal equations accumulated in one pass, relative to a fixed
/// `origin` near the points (e.g. the moved source centroid): partial sums over disjoint
/// chunks of pairs can be [`PlaneSystem::merge`]d (in a fixed order, for results that do
/// not depend on the thread count). [`PlaneSystem::solve`] then moves the system exactly
/// (a linear change of the unknowns) into the frame centred on the weighted centroid and
/// scaled by the RMS radius, where the condition test ([`MIN_CONDITION`]) is defined.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PlaneSystem {
    origin: Point3<f64>,
    /// Pairs with a positive weight.
    pub(crate) used: usize,
    sw: f64,
    /// `sum w (p - origin)`.
    sp: Vector3<f64>,
    /// `sum w |p - origin|^2`.
    spp: f64,
    /// Upper triangle of `sum w j j^T`, `j = [(p - origin) x n, n]`, row by row.
    a: [f64; 21],
    /// `-sum w j r`, `r = n · (p - q)`.
    b: [f64; 6],
}

impl PlaneSystem {
    pub(crate) fn new(origin: Point3<f64>) -> Self {
        Self {
            origin,
            used: 0,
            sw: 0.0,
            sp: Vector3::zeros(),
            spp: 0.0,
            a: [0.0; 21],
            b: [0.0; 6],
        }
    }

    /// Adds one pair (skipped when `w` is not positive).
    #[inline]
    pub(crate) fn add(&mut self, p: &Point3<f64>, q: &Point3<f64>, n: &Vector3<f64>, w: f64) {
        if w.is_nan() || w <= 0.0 {
            return;
        }
        self.used += 1;
        let u = p - self.origin;
        self.sw += w;
        self.sp += u * w;
        self.spp += w * u.norm_squared();
        let c = u.cross(n);
        let j = [c.x, c.y, c.z, n.x, n.y, n.z];
        let r = n.dot(&(p - q));
        let mut k = 0;
        for i in 0..6 {
            let wi = w * j[i];
            for jk in &j[i..] {
                self.a[k] += wi * jk;
                k += 1;
            }
            self.b[i] -= wi * r;
        }
    }

    /// Adds another partial sum with the same origin.
    pub(crate) fn merge(&mut self, o: &Self) {
        self.used += o.used;
        self.sw += o.sw;
        self.sp += o.sp;
        self.spp += o.spp;
        for (a, b) in self.a.iter_mut().zip(&o.a) {
            *a += b;
        }
        for (a, b) in self.b.iter_mut().zip(&o.b) {
            *a += b;
        }
    }

    /// The system moved exactly into the frame centred on the weighted centroid and scaled
    /// by the RMS radius (`j = M j0`): `(A, b, centroid, radius)`, `A` not yet divided by
    /// the weight sum.
    fn centred(&self) -> Result<Centred, String> {
        let sw = self.sw;
        if !(sw > 0.0 && sw.is_finite()) {
            return Err("all correspondence weights are zero".into());
        }
        let d = self.sp / sw;
        let cp = self.origin + d;
        let len = (self.spp / sw - d.norm_squared()).max(0.0).sqrt();
        if len.is_nan() || len <= 1e-7 * (self.spp / sw).sqrt() {
            return Err("all matched source points coincide".into());
        }
        let mut a0: Matrix6<f64> = Matrix6::zeros();
        let mut k = 0;
        for i in 0..6 {
            for j in i..6 {
                a0[(i, j)] = self.a[k];
                a0[(j, i)] = self.a[k];
                k += 1;
            }
        }
        let b0 = Vector6::from_column_slice(&self.b);
        // j = M j0 with j the Jacobian about the centroid, scaled by 1 / len:
        // (p - cp) x n = (p - origin) x n - [d]x n.
        let mut m: Matrix6<f64> = Matrix6::identity();
        let dx = d.cross_matrix();
        for i in 0..3 {
            for j in 0..3 {
                m[(i, j)] = if i == j { 1.0 / len } else { 0.0 };
                m[(i, j + 3)] = -dx[(i, j)] / len;
            }
        }
        let a = m * a0 * m.transpose();
        let b = m * b0;
        if !a.iter().all(|v| v.is_finite()) || !b.iter().all(|v| v.is_finite()) {
            return Err("point-to-plane system is not finite (NaN normal?)".into());
        }
        Ok((a, b, cp, len))
    }

    /// The normalised constraint matrix of the accumulated pairs (Gelfand et al. 2003):
    /// `sum w j j^T / sum w` with `j = [(p - c) x n / L; n]` about the weighted centroid `c`
    /// and scaled by the RMS radius `L`, with `c` and `L`; `None` when the weights sum to
    /// zero, the points coincide or a value is not finite.
    pub(crate) fn constraint_matrix(&self) -> Option<(Matrix6<f64>, Point3<f64>, f64)> {
        let (a, _, cp, len) = self.centred().ok()?;
        Some((a / self.sw, cp, len))
    }

    /// Solves the accumulated system.
    ///
    /// # Errors
    /// A reason string when the weights sum to zero, a normal is not finite, or the normal
    /// equations are rank deficient (condition below [`MIN_CONDITION`]: planar overlap,
    /// a cylinder's or sphere's sliding directions, collinear points).
    pub(crate) fn solve(&self) -> Result<Isometry3<f64>, String> {
        let (a, b, cp, len) = self.centred()?;
        let sw = self.sw;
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
        let trans = cp.coords - rot * cp.coords + t;
        Ok(Isometry3::from_parts(Translation3::from(trans), rot))
    }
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

    /// The one-pass system about an arbitrary origin, merged from chunks, gives the motion
    /// of a small exact displacement on a curved patch (one Gauss-Newton step is exact to
    /// second order in the angle), and the same answer as the serial sum within rounding.
    #[test]
    fn plane_system_chunked_matches_serial_and_recovers_motion() {
        let ps: Vec<Point3<f64>> = (0..400)
            .map(|i| {
                let (x, y) = ((i % 20) as f64 * 0.005, (i / 20) as f64 * 0.005);
                Point3::new(x, y, 4.0 * x * x - 3.0 * y * y + 6.0 * x * y)
            })
            .collect();
        let normal = |p: &Point3<f64>| {
            Vector3::new(-(8.0 * p.x + 6.0 * p.y), -(-6.0 * p.y + 6.0 * p.x), 1.0).normalize()
        };
        let m = Isometry3::new(
            Vector3::new(1e-4, -2e-4, 1.5e-4),
            Vector3::new(1e-4, 2e-4, -1e-4),
        );
        // Targets q = m p with the normal of the moved surface there.
        let pairs: Vec<Pair> = ps
            .iter()
            .map(|p| Pair {
                p: *p,
                q: m * p,
                n: m.rotation * normal(p),
                w: 1.0,
            })
            .collect();
        let serial = point_to_plane(&pairs).unwrap();
        let origin = Point3::new(0.3, -0.2, 0.1);
        let mut merged = PlaneSystem::new(origin);
        for chunk in pairs.chunks(37) {
            let mut part = PlaneSystem::new(origin);
            for pr in chunk {
                part.add(&pr.p, &pr.q, &pr.n, pr.w);
            }
            merged.merge(&part);
        }
        let chunked = merged.solve().unwrap();
        let (a, t) = marr_geom::transform::pose_difference(&serial, &chunked);
        assert!(
            a < 1e-12 && t < 1e-12,
            "serial vs chunked: {a} rad, {t} m (want < 1e-12)"
        );
        let (a, t) = marr_geom::transform::pose_difference(&serial, &m);
        assert!(
            a < 1e-7 && t < 1e-8,
            "one step vs truth: {a} rad, {t} m (want < 1e-7, 1e-8)"
        );
    }
}
