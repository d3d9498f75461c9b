//! Grasp quality (seed 004 §5.1, issue 16): force closure with a friction cone of `mu`,
//! stability from the contact normals, clearance of the finger volumes from the rest of the
//! view.
//!
//! - **Two fingers** (point contacts with friction): the grasp is force-closed when the line
//!   between the contacts lies inside both friction cones, i.e. the angle between the
//!   contact line and each inward normal is at most `atan(mu)` (Nguyen 1988). Stability is
//!   `1 - max(angle) / atan(mu)`, 1 for a line along both normals.
//! - **Three fingers**: each friction cone is linearised with [`CONE_EDGES`] = 8 edges; the 24
//!   primitive wrenches (force, torque about the contacts' centroid divided by the grasp
//!   radius) must **positively span** R^6 (Murray, Li and Sastry 1994, §5.2). The test used
//!   is exact for the linearised cones: the wrenches positively span R^6 iff they have rank 6
//!   and `-sum(w)` lies in their conic hull, which a non-negative least-squares solve
//!   (Lawson and Hanson 1974) decides ([`positively_spans`]).
//! - **Clearance**: each finger is a box (width x thickness x length, default 10 x 10 x
//!   40 mm) just outside its contact, reaching back along the approach; a grasp whose finger
//!   boxes hold view points, or reach below the support plane, collides
//!   ([`finger_collides`]).

use marr_geom::neighbors::KdIndex;
use marr_geom::{Point3, UnitVector3, Vector3};
use nalgebra::{DMatrix, DVector};

/// Edges of the linearised friction cone of the three-finger test.
pub const CONE_EDGES: usize = 8;

/// Two unit vectors orthogonal to `n` and to each other.
fn tangent_basis(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let t1 = super::any_orthogonal(n);
    (t1, n.normalize().cross(&t1))
}

/// Angle between two directions (radians, `[0, pi]`).
pub fn angle(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let (na, nb) = (a.norm(), b.norm());
    if na == 0.0 || nb == 0.0 {
        return std::f64::consts::PI;
    }
    (a.dot(b) / (na * nb)).clamp(-1.0, 1.0).acos()
}

/// Two-finger force closure: the angles (radians) between the contact line and the inward
/// normal at each contact (`-outward`); closed when both are at most `atan(mu)`.
pub fn two_finger_angles(contacts: [&Point3<f64>; 2], outward: [&UnitVector3<f64>; 2]) -> [f64; 2] {
    let l = contacts[1] - contacts[0];
    [
        angle(&l, &-outward[0].into_inner()),
        angle(&-l, &-outward[1].into_inner()),
    ]
}

/// Whether two contacts with these outward normals are force-closed for friction `mu`.
pub fn two_finger_force_closure(
    contacts: [&Point3<f64>; 2],
    outward: [&UnitVector3<f64>; 2],
    mu: f64,
) -> bool {
    let a = two_finger_angles(contacts, outward);
    a[0] <= mu.atan() && a[1] <= mu.atan()
}

/// Primitive wrenches of point contacts with friction `mu` (8-edge cones each), torques
/// about the contacts' centroid divided by the largest contact distance from it.
pub fn contact_wrenches(
    contacts: &[Point3<f64>],
    outward: &[UnitVector3<f64>],
    mu: f64,
) -> Vec<[f64; 6]> {
    let n = contacts.len().max(1) as f64;
    let c = contacts.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n;
    let radius = contacts
        .iter()
        .map(|p| (p.coords - c).norm())
        .fold(0.0, f64::max)
        .max(1e-9);
    let mut out = Vec::with_capacity(contacts.len() * CONE_EDGES);
    for (p, o) in contacts.iter().zip(outward) {
        let inward = -o.into_inner();
        let (t1, t2) = tangent_basis(&inward);
        let r = (p.coords - c) / radius;
        for k in 0..CONE_EDGES {
            let phi = 2.0 * std::f64::consts::PI * k as f64 / CONE_EDGES as f64;
            let f = inward + mu * (phi.cos() * t1 + phi.sin() * t2);
            let tau = r.cross(&f);
            out.push([f.x, f.y, f.z, tau.x, tau.y, tau.z]);
        }
    }
    out
}

/// Whether the wrenches positively span R^6 (module docs): rank 6 and `-sum(w)` in their
/// conic hull (relative NNLS residual below `1e-9`).
pub fn positively_spans(wrenches: &[[f64; 6]]) -> bool {
    let m = wrenches.len();
    if m < 7 {
        return false;
    }
    let a = DMatrix::from_fn(6, m, |r, c| wrenches[c][r]);
    let svd = a.clone().svd(false, false);
    let smax = svd.singular_values.max();
    if svd
        .singular_values
        .iter()
        .filter(|&&s| s > 1e-9 * smax)
        .count()
        < 6
    {
        return false;
    }
    let b = -a.column_sum();
    let x = nnls(&a, &b, 200);
    let r = &a * &x - &b;
    r.norm() <= 1e-9 * b.norm().max(1.0)
}

/// Lawson-Hanson non-negative least squares: `argmin |A x - b|` with `x >= 0`.
pub fn nnls(a: &DMatrix<f64>, b: &DVector<f64>, max_iter: usize) -> DVector<f64> {
    let n = a.ncols();
    let mut x = DVector::zeros(n);
    let mut passive = vec![false; n];
    let tol = 1e-12 * a.norm().max(1.0) * b.norm().max(1.0);
    for _ in 0..max_iter {
        let w = a.transpose() * (b - a * &x);
        let Some((j, wj)) = (0..n)
            .filter(|&j| !passive[j])
            .map(|j| (j, w[j]))
            .max_by(|p, q| p.1.total_cmp(&q.1))
        else {
            break;
        };
        if wj <= tol {
            break;
        }
        passive[j] = true;
        loop {
            let idx: Vec<usize> = (0..n).filter(|&k| passive[k]).collect();
            let ap = DMatrix::from_fn(a.nrows(), idx.len(), |r, c| a[(r, idx[c])]);
            let Some(z) = ap.clone().svd(true, true).solve(b, 1e-12).ok() else {
                return x;
            };
            if z.iter().all(|&v| v > 0.0) {
                for (c, &k) in idx.iter().enumerate() {
                    x[k] = z[c];
                }
                break;
            }
            let mut alpha = f64::INFINITY;
            for (c, &k) in idx.iter().enumerate() {
                if z[c] <= 0.0 {
                    let d = x[k] - z[c];
                    if d > 0.0 {
                        alpha = alpha.min(x[k] / d);
                    }
                }
            }
            if !alpha.is_finite() {
                alpha = 0.0;
            }
            for (c, &k) in idx.iter().enumerate() {
                x[k] += alpha * (z[c] - x[k]);
                if x[k] <= 1e-15 {
                    x[k] = 0.0;
                    passive[k] = false;
                }
            }
            if !passive.iter().any(|&p| p) {
                break;
            }
        }
    }
    x
}

/// One finger as a box in the sensor frame: `centre` and half extents along three axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FingerBox {
    /// Centre (metres).
    pub centre: Point3<f64>,
    /// Unit axes: outward from the contact, across the finger, along the approach.
    pub axes: [Vector3<f64>; 3],
    /// Half extents along `axes` (metres).
    pub half: [f64; 3],
}

impl FingerBox {
    /// The box of a finger touching `contact` from the side `outward` (unit) with the
    /// gripper approaching along `approach` (unit, orthogonal-ish to `outward`): from
    /// `gap` to `gap + thickness` outside the contact, `width` across, from `length` behind
    /// to `tip` ahead of the contact along the approach.
    #[allow(clippy::too_many_arguments)]
    pub fn at_contact(
        contact: &Point3<f64>,
        outward: &Vector3<f64>,
        approach: &Vector3<f64>,
        gap: f64,
        thickness: f64,
        width: f64,
        length: f64,
        tip: f64,
    ) -> Self {
        let o = outward.normalize();
        let a = (approach - o * approach.dot(&o)).normalize();
        let w = o.cross(&a);
        let centre = contact + o * (gap + thickness / 2.0) + a * ((tip - length) / 2.0);
        FingerBox {
            centre,
            axes: [o, w, a],
            half: [thickness / 2.0, width / 2.0, (tip + length) / 2.0],
        }
    }

    /// Whether `p` lies inside.
    pub fn contains(&self, p: &Point3<f64>) -> bool {
        let d = p - self.centre;
        (0..3).all(|k| d.dot(&self.axes[k]).abs() <= self.half[k])
    }

    /// Distance from `p` to the box (0 inside).
    pub fn distance(&self, p: &Point3<f64>) -> f64 {
        let d = p - self.centre;
        (0..3)
            .map(|k| (d.dot(&self.axes[k]).abs() - self.half[k]).max(0.0).powi(2))
            .sum::<f64>()
            .sqrt()
    }

    /// The eight corners.
    pub fn corners(&self) -> [Point3<f64>; 8] {
        std::array::from_fn(|i| {
            let s = |b: usize| if i & (1 << b) == 0 { -1.0 } else { 1.0 };
            self.centre
                + self.axes[0] * (s(0) * self.half[0])
                + self.axes[1] * (s(1) * self.half[1])
                + self.axes[2] * (s(2) * self.half[2])
        })
    }

    /// Radius of the enclosing sphere.
    pub fn radius(&self) -> f64 {
        (self.half[0].powi(2) + self.half[1].powi(2) + self.half[2].powi(2)).sqrt()
    }
}

/// What a finger box meets: view points inside it, and the free distance to the nearest
/// view point within `search_m` of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FingerClearance {
    /// View points inside the box.
    pub points_inside: usize,
    /// Distance to the nearest view point outside (metres; `search_m` when none is nearer).
    pub free_m: f64,
    /// Whether a corner lies below the support plane.
    pub below_support: bool,
}

/// Checks one finger box against the view (`index` over `points`) and the support plane
/// (`(point, unit normal toward the sensor)`).
pub fn finger_clearance(
    b: &FingerBox,
    points: &[Point3<f64>],
    index: &KdIndex,
    support: Option<&(Point3<f64>, UnitVector3<f64>)>,
    search_m: f64,
) -> FingerClearance {
    let mut inside = 0;
    let mut free = search_m;
    for nb in index.radius(&b.centre, b.radius() + search_m) {
        let d = b.distance(&points[nb.index]);
        if d == 0.0 {
            inside += 1;
        } else {
            free = free.min(d);
        }
    }
    let below_support = support.is_some_and(|(q, n)| {
        b.corners()
            .iter()
            .any(|c| (c - q).dot(&n.into_inner()) < -1e-3)
    });
    FingerClearance {
        points_inside: inside,
        free_m: free,
        below_support,
    }
}

/// Whether a finger collides: more than `max_inside` view points inside, or below the
/// support plane.
pub fn finger_collides(c: &FingerClearance, max_inside: usize) -> bool {
    c.points_inside > max_inside || c.below_support
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_opposite_contacts_are_force_closed_and_tilted_ones_are_not() {
        let (p, q) = (Point3::new(-0.03, 0.0, 0.5), Point3::new(0.03, 0.0, 0.5));
        let (nx, mx) = (
            UnitVector3::new_normalize(-Vector3::x()),
            UnitVector3::new_normalize(Vector3::x()),
        );
        assert!(two_finger_force_closure([&p, &q], [&nx, &mx], 0.5));
        // 30 deg off the line: outside atan(0.5) = 26.6 deg.
        let t = UnitVector3::new_normalize(Vector3::new(
            30f64.to_radians().cos(),
            30f64.to_radians().sin(),
            0.0,
        ));
        assert!(!two_finger_force_closure([&p, &q], [&nx, &t], 0.5));
        assert!(two_finger_force_closure([&p, &q], [&nx, &t], 0.6));
    }

    #[test]
    fn three_contacts_around_a_disc_positively_span_and_one_sided_ones_do_not() {
        let mut c = Vec::new();
        let mut n = Vec::new();
        for k in 0..3 {
            let phi = 2.0 * std::f64::consts::PI * k as f64 / 3.0;
            let d = Vector3::new(phi.cos(), phi.sin(), 0.0);
            c.push(Point3::from(d * 0.04));
            n.push(UnitVector3::new_normalize(d));
        }
        assert!(positively_spans(&contact_wrenches(&c, &n, 0.5)));
        // All three on one side of a disc: no closure.
        let mut c2 = Vec::new();
        let mut n2 = Vec::new();
        for k in 0..3 {
            let phi = 0.3 * k as f64;
            let d = Vector3::new(phi.cos(), phi.sin(), 0.0);
            c2.push(Point3::from(d * 0.04));
            n2.push(UnitVector3::new_normalize(d));
        }
        assert!(!positively_spans(&contact_wrenches(&c2, &n2, 0.5)));
    }

    #[test]
    fn nnls_matches_a_known_solution() {
        let a = DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 1.0, 0.0, 1.0, 1.0]);
        let b = DVector::from_vec(vec![1.0, -1.0]);
        let x = nnls(&a, &b, 50);
        assert!(x.iter().all(|&v| v >= 0.0));
        assert!((x[0] - 1.0).abs() < 1e-9 && x[1].abs() < 1e-9, "{x}");
    }
}
