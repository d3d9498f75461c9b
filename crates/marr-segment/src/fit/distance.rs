//! Exact point-to-quadric distance (seed 003, "Expansion", condition 2).
//!
//! With the origin moved to the query point `p`, the quadric reads
//! `G(u) = u^T A u + 2 e0 . u + F(p)` with `e0 = A p + b`. Diagonalising `A = R D R^T`
//! (`y = R^T u`, `e = R^T e0`) gives `G = sum d_i y_i^2 + 2 e_i y_i + c`, and the Lagrange
//! condition of the closest point is `y_i = -mu e_i / (1 + mu d_i)`. Substituting into
//! `G = 0` and multiplying by `prod (1 + mu d_j)^2` gives the 6th-degree polynomial
//!
//! `P(mu) = c prod_j (1 + mu d_j)^2 - sum_i e_i^2 mu (2 + mu d_i) prod_{j != i} (1 + mu d_j)^2`
//!
//! (the seed's polynomial, in the form that also covers paraboloids and cylinders, whose
//! `A` is singular). Its real roots, found as eigenvalues of the companion matrix and
//! polished by Newton's method, give the candidate closest points; the degenerate stationary
//! points `mu = -1 / d_i` (a point on a cylinder's axis or at a sphere's centre) are added by
//! solving `G = 0` for the free coordinate. Every candidate is checked to lie on the surface
//! and the nearest one is returned, so the answer can only err upward by the root polish
//! tolerance (about 1e-12 relative). Tested against dense brute-force sampling.
//!
//! # Fast path (what [`closest_point`] runs)
//! Finding all six roots (companion matrix, a Schur decomposition per pixel) was a quarter
//! of the segmentation time (`perf`, 512 x 512 bench). It is not needed: minimising `|u|^2`
//! subject to one quadratic equation is a generalized trust-region problem, whose global
//! minimiser satisfies the Lagrange condition with `I + mu A` positive semidefinite
//! (Moré 1993, "Generalizations of the trust region problem", Thm. 3.2), i.e.
//! `1 + mu d_i >= 0` for all `i`. On that interval around `mu = 0`,
//! `h(mu) = G(y(mu))` has `h' = -2 sum e_i^2 / (1 + mu d_i)^3 < 0`, so the global closest
//! point is the *single* root of `h` on the side of `0` given by the sign of `h(0) = F(p)`,
//! before the first pole, found by safeguarded Newton (bisection fallback); the boundary
//! case `1 + mu d_i = 0` (the "hard case", `e_i = 0`) is the degenerate stationary point
//! above, always added as a candidate. Same answer as the polynomial (test
//! `fast_distance_matches_polynomial` in `tests/speed.rs`, 20 000 random points on random
//! quadrics, agreement within 1e-9 relative) at about 1/10 of the cost;
//! [`closest_point_polynomial`] is kept as the oracle and as the fallback when the fast path
//! finds no candidate.

use super::{quadric_parts, SurfaceModel};
use marr_features::eigen::symmetric_eigen3;
use nalgebra::{DMatrix, Point3, Vector3};

/// The nearest point of a surface to a query point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClosestPoint {
    /// The nearest surface point (metres).
    pub point: Point3<f64>,
    /// Its distance from the query point (metres).
    pub distance: f64,
    /// Unit surface normal at `point` (gradient direction).
    pub normal: Vector3<f64>,
}

fn poly_mul(a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; a.len() + b.len() - 1];
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            out[i + j] += x * y;
        }
    }
    out
}

fn poly_add(a: &mut Vec<f64>, b: &[f64], s: f64) {
    if a.len() < b.len() {
        a.resize(b.len(), 0.0);
    }
    for (i, y) in b.iter().enumerate() {
        a[i] += s * y;
    }
}

fn poly_eval(p: &[f64], x: f64) -> (f64, f64) {
    let mut v = 0.0;
    let mut d = 0.0;
    for &c in p.iter().rev() {
        d = d * x + v;
        v = v * x + c;
    }
    (v, d)
}

/// Real roots of a polynomial (ascending coefficients) by the companion matrix, polished.
fn real_roots(p: &[f64]) -> Vec<f64> {
    let maxc = p.iter().fold(0.0f64, |m, c| m.max(c.abs()));
    if !(maxc > 0.0) {
        return Vec::new();
    }
    let mut deg = p.len() - 1;
    while deg > 0 && p[deg].abs() <= 1e-13 * maxc {
        deg -= 1;
    }
    if deg == 0 {
        return Vec::new();
    }
    let lead = p[deg];
    let mut comp = DMatrix::<f64>::zeros(deg, deg);
    for i in 1..deg {
        comp[(i, i - 1)] = 1.0;
    }
    for i in 0..deg {
        comp[(i, deg - 1)] = -p[i] / lead;
    }
    let ev = comp.complex_eigenvalues();
    let mut out = Vec::new();
    for z in ev.iter() {
        let scale = 1.0 + z.norm();
        if z.im.abs() > 1e-5 * scale {
            continue;
        }
        let mut x = z.re;
        for _ in 0..8 {
            let (v, d) = poly_eval(&p[..=deg], x);
            if d == 0.0 || !v.is_finite() {
                break;
            }
            let step = v / d;
            x -= step;
            if step.abs() <= 1e-15 * (1.0 + x.abs()) {
                break;
            }
        }
        if x.is_finite() {
            out.push(x);
        }
    }
    out
}

/// The nearest point of `surface` to `p` (exact; module docs, "Fast path"). `None` for an
/// empty (imaginary) quadric or non-finite input.
///
/// # Example
/// ```
/// use marr_segment::fit::{closest_point, SurfaceModel};
/// use nalgebra::{Point3, Vector3};
/// let cyl = SurfaceModel::cylinder(&Point3::origin(), &Vector3::z(), 0.02);
/// let cp = closest_point(&cyl, &Point3::new(0.05, 0.0, 0.1)).unwrap();
/// assert!((cp.distance - 0.03).abs() < 1e-12);
/// ```
pub fn closest_point(surface: &SurfaceModel, p: &Point3<f64>) -> Option<ClosestPoint> {
    if !p.coords.iter().all(|v| v.is_finite()) {
        return None;
    }
    let coeffs = match surface {
        SurfaceModel::Plane { .. } => return closest_point_polynomial(surface, p),
        SurfaceModel::Quadric { coeffs } => coeffs,
    };
    let (a, b, _) = quadric_parts(coeffs);
    let c = surface.value(p);
    let e0 = a * p.coords + b;
    let eig = symmetric_eigen3(&a);
    let r = nalgebra::Matrix3::from_columns(&eig.vectors);
    let dd = eig.values;
    let e = r.transpose() * e0;
    match closest_in_eigenframe(&dd, &e, c) {
        Some(y) => {
            let x = p + r * y;
            let normal = surface.normal_at(&x)?;
            Some(ClosestPoint {
                point: x,
                distance: y.norm(),
                normal,
            })
        }
        None => closest_point_polynomial(surface, p),
    }
}

/// The global minimiser `y` of `|y|` on `G(y) = sum d_i y_i^2 + 2 e_i y_i + c = 0` by the
/// monotone secular equation on the interval where `1 + mu d_i > 0` (module docs, "Fast
/// path"), with the hard-case stationary points; `None` when no candidate lies on the
/// surface (the caller then runs the polynomial method).
fn closest_in_eigenframe(dd: &[f64; 3], e: &Vector3<f64>, c: f64) -> Option<Vector3<f64>> {
    if c == 0.0 {
        return Some(Vector3::zeros());
    }
    let dmax = dd.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let g = |y: &Vector3<f64>| -> f64 {
        dd[0] * y[0] * y[0]
            + dd[1] * y[1] * y[1]
            + dd[2] * y[2] * y[2]
            + 2.0 * (e[0] * y[0] + e[1] * y[1] + e[2] * y[2])
            + c
    };
    let grad = |y: &Vector3<f64>| -> Vector3<f64> {
        Vector3::new(
            2.0 * (dd[0] * y[0] + e[0]),
            2.0 * (dd[1] * y[1] + e[1]),
            2.0 * (dd[2] * y[2] + e[2]),
        )
    };
    let y_of = |mu: f64| -> Vector3<f64> {
        Vector3::new(
            -mu * e[0] / (1.0 + mu * dd[0]),
            -mu * e[1] / (1.0 + mu * dd[1]),
            -mu * e[2] / (1.0 + mu * dd[2]),
        )
    };
    // h(mu) = G(y(mu)), h'(mu) = -2 sum e_i^2 / (1 + mu d_i)^3 < 0 on the interval.
    let h_dh = |mu: f64| -> (f64, f64) {
        let y = y_of(mu);
        let mut dh = 0.0;
        for i in 0..3 {
            let q = 1.0 + mu * dd[i];
            dh -= 2.0 * e[i] * e[i] / (q * q * q);
        }
        (g(&y), dh)
    };
    // Side of the root: h(0) = c and h decreases, so mu has the sign of c. The interval
    // ends at the first pole -1/d_i on that side.
    let sgn = c.signum();
    let pole = dd
        .iter()
        .filter(|&&d| d * sgn < -1e-12 * dmax)
        .map(|&d| -1.0 / d)
        .fold(f64::INFINITY, |m, t| m.min(t * sgn));
    // Bracket [lo, hi] in t = sgn * mu >= 0: h has the sign of c at lo, not at hi.
    let ht = |t: f64| h_dh(sgn * t);
    let (mut lo, mut hi) = (0.0f64, f64::NAN);
    let mut found = false;
    if pole.is_finite() {
        hi = pole;
        found = true;
    } else {
        // Grow an upper end from the first-order estimate c / (2 |e|^2).
        let e2 = e.norm_squared();
        let mut t = if e2 > 0.0 {
            c.abs() / (2.0 * e2)
        } else {
            1.0 / dmax.max(1.0)
        };
        for _ in 0..200 {
            if !t.is_finite() {
                break;
            }
            let (v, _) = ht(t);
            if v * sgn <= 0.0 {
                hi = t;
                found = true;
                break;
            }
            lo = t;
            t *= 4.0;
        }
    }
    let mut best: Option<(f64, Vector3<f64>)> = None;
    let consider = |mut y: Vector3<f64>, best: &mut Option<(f64, Vector3<f64>)>| {
        if !y.iter().all(|v| v.is_finite()) {
            return;
        }
        for _ in 0..2 {
            let gr = grad(&y);
            let n2 = gr.norm_squared();
            if n2 > 0.0 {
                y -= gr * (g(&y) / n2);
            }
        }
        let gn = grad(&y).norm();
        let res = g(&y).abs() / gn.max(f64::MIN_POSITIVE);
        if !(res <= 1e-9 * (1.0 + y.norm())) {
            return;
        }
        let d = y.norm();
        if best.is_none_or(|(bd, _)| d < bd) {
            *best = Some((d, y));
        }
    };
    if found {
        // Safeguarded Newton (bisection when a step leaves the bracket).
        let e2 = e.norm_squared();
        let mut t = if e2 > 0.0 {
            c.abs() / (2.0 * e2)
        } else {
            0.5 * (lo + hi)
        };
        if !(t > lo && t < hi) {
            t = 0.5 * (lo + hi);
        }
        for _ in 0..100 {
            let (v, dv) = ht(t);
            if !v.is_finite() {
                hi = t;
                t = 0.5 * (lo + hi);
                continue;
            }
            if v * sgn > 0.0 {
                lo = t;
            } else {
                hi = t;
            }
            if v == 0.0 {
                break;
            }
            // d h / d t = sgn * dh.
            let step = v / (sgn * dv);
            let mut tn = t - step;
            if !(tn > lo && tn < hi && tn.is_finite()) {
                tn = 0.5 * (lo + hi);
            }
            let done = (tn - t).abs() <= 1e-15 * t.abs().max(f64::MIN_POSITIVE)
                || hi - lo <= 1e-15 * hi.abs();
            t = tn;
            if done {
                break;
            }
        }
        consider(y_of(sgn * t), &mut best);
    }
    // Hard case: stationary points at mu = -1/d_i (a point on a cylinder axis, at a
    // sphere centre), where y_i is free.
    for i in 0..3 {
        if dd[i].abs() <= 1e-12 * dmax {
            continue;
        }
        let mu = -1.0 / dd[i];
        let mut y = Vector3::zeros();
        for j in 0..3 {
            let den = 1.0 + mu * dd[j];
            if j != i && den.abs() > 1e-9 {
                y[j] = -mu * e[j] / den;
            }
        }
        let rest: f64 = (0..3)
            .filter(|&j| j != i)
            .map(|j| dd[j] * y[j] * y[j] + 2.0 * e[j] * y[j])
            .sum::<f64>()
            + c;
        let disc = e[i] * e[i] - dd[i] * rest;
        if disc >= 0.0 {
            let sd = disc.sqrt();
            for yi in [(-e[i] + sd) / dd[i], (-e[i] - sd) / dd[i]] {
                let mut yy = y;
                yy[i] = yi;
                consider(yy, &mut best);
            }
        }
    }
    best.map(|(_, y)| y)
}

/// The nearest point of `surface` to `p` through the seed's 6th-degree polynomial in the
/// Lagrange multiplier (all real roots by the companion matrix, module docs). Slower than
/// [`closest_point`] (which it backs up, and against which it is tested); `None` for an
/// empty (imaginary) quadric or non-finite input.
pub fn closest_point_polynomial(surface: &SurfaceModel, p: &Point3<f64>) -> Option<ClosestPoint> {
    if !p.coords.iter().all(|v| v.is_finite()) {
        return None;
    }
    let coeffs = match surface {
        SurfaceModel::Plane { normal, d } => {
            let s = normal.dot(&p.coords) - d;
            return Some(ClosestPoint {
                point: p - normal * s,
                distance: s.abs(),
                normal: *normal,
            });
        }
        SurfaceModel::Quadric { coeffs } => coeffs,
    };
    let (a, b, _) = quadric_parts(coeffs);
    let c = surface.value(p);
    let e0 = a * p.coords + b;
    let eig = symmetric_eigen3(&a);
    let r = nalgebra::Matrix3::from_columns(&eig.vectors);
    let dd = eig.values;
    let e = r.transpose() * e0;
    let g = |y: &Vector3<f64>| -> f64 {
        (0..3)
            .map(|i| dd[i] * y[i] * y[i] + 2.0 * e[i] * y[i])
            .sum::<f64>()
            + c
    };
    let grad = |y: &Vector3<f64>| -> Vector3<f64> {
        Vector3::new(
            2.0 * (dd[0] * y[0] + e[0]),
            2.0 * (dd[1] * y[1] + e[1]),
            2.0 * (dd[2] * y[2] + e[2]),
        )
    };
    // Polynomial P(mu) in the scaled variable nu = mu * dmax (well-conditioned roots).
    let dmax = dd.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let scale = if dmax > 0.0 { dmax } else { 1.0 };
    let ds = dd.map(|v| v / scale);
    let lin = |i: usize| [1.0, ds[i]];
    let sq = |i: usize| poly_mul(&lin(i), &lin(i));
    let mut poly = vec![c];
    for i in 0..3 {
        poly = poly_mul(&poly, &sq(i));
    }
    for i in 0..3 {
        let e2 = e[i] * e[i] / scale;
        let mut t = vec![0.0, 2.0 * e2, ds[i] * e2];
        for j in 0..3 {
            if j != i {
                t = poly_mul(&t, &sq(j));
            }
        }
        poly_add(&mut poly, &t, -1.0);
    }
    let y_of = |mu: f64| -> Option<Vector3<f64>> {
        let mut y = Vector3::zeros();
        for i in 0..3 {
            let den = 1.0 + mu * dd[i];
            if den == 0.0 {
                return None;
            }
            y[i] = -mu * e[i] / den;
        }
        Some(y)
    };
    let mut candidates: Vec<Vector3<f64>> = Vec::with_capacity(12);
    for nu in real_roots(&poly) {
        let mut mu = nu / scale;
        // Newton on h(mu) = G(y(mu)) polishes the root of the rational equation.
        for _ in 0..6 {
            let Some(y) = y_of(mu) else { break };
            let h = g(&y);
            let dh: f64 = (0..3)
                .map(|i| {
                    let den = 1.0 + mu * dd[i];
                    (2.0 * dd[i] * y[i] + 2.0 * e[i]) * (-e[i] / (den * den))
                })
                .sum();
            if !(dh != 0.0 && dh.is_finite()) {
                break;
            }
            let step = h / dh;
            if !step.is_finite() {
                break;
            }
            mu -= step;
            if step.abs() <= 1e-16 * mu.abs() {
                break;
            }
        }
        if let Some(y) = y_of(mu) {
            candidates.push(y);
        }
    }
    // Degenerate stationary points mu = -1/d_i: solve G = 0 for the free coordinate(s).
    for i in 0..3 {
        if dd[i].abs() <= 1e-12 * dmax {
            continue;
        }
        let mu = -1.0 / dd[i];
        let mut y = Vector3::zeros();
        for j in 0..3 {
            let den = 1.0 + mu * dd[j];
            if j != i && den.abs() > 1e-9 {
                y[j] = -mu * e[j] / den;
            }
        }
        let rest: f64 = (0..3)
            .filter(|&j| j != i)
            .map(|j| dd[j] * y[j] * y[j] + 2.0 * e[j] * y[j])
            .sum::<f64>()
            + c;
        let disc = e[i] * e[i] - dd[i] * rest;
        if disc >= 0.0 {
            let sd = disc.sqrt();
            for yi in [(-e[i] + sd) / dd[i], (-e[i] - sd) / dd[i]] {
                let mut yy = y;
                yy[i] = yi;
                candidates.push(yy);
            }
        }
    }
    // Newton projection from the query point (always an on-surface upper bound).
    {
        let mut y = Vector3::zeros();
        for _ in 0..20 {
            let gv = g(&y);
            let gr = grad(&y);
            let n2 = gr.norm_squared();
            if !(n2 > 0.0) {
                break;
            }
            y -= gr * (gv / n2);
        }
        candidates.push(y);
    }
    let mut best: Option<(f64, Vector3<f64>)> = None;
    for mut y in candidates {
        if !y.iter().all(|v| v.is_finite()) {
            continue;
        }
        // One Newton projection step polishes rounding in the root.
        for _ in 0..2 {
            let gr = grad(&y);
            let n2 = gr.norm_squared();
            if n2 > 0.0 {
                y -= gr * (g(&y) / n2);
            }
        }
        let gr = grad(&y);
        let gn = gr.norm();
        let res = g(&y).abs() / gn.max(f64::MIN_POSITIVE);
        if !(res <= 1e-9 * (1.0 + y.norm())) {
            continue;
        }
        let d = y.norm();
        if best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, y));
        }
    }
    let (d, y) = best?;
    let x = p + r * y;
    let normal = surface.normal_at(&x)?;
    Some(ClosestPoint {
        point: x,
        distance: d,
        normal,
    })
}
