//! Pairwise relations between surface entities (§4.1.3 for texlets, §4.2.2 for surflings):
//! Euclidean distance `R_d`, angle `R_a`, normal distance `R_nd`, coplanarity `R_p` and
//! co-colority `R_c` (RGB and CIE94 ΔE), with their uncertainties.
//!
//! The geometric relations are functions of the two entities' positions and normals; their
//! standard deviations are propagated from the entities' 6 x 6 position-normal covariances by
//! the unscented transform (25 sigma points over the 12-dimensional pair state, normals
//! renormalised at every point), which stays meaningful where first-order propagation breaks
//! down (the angle between parallel normals, whose derivative is singular). The neighbouring
//! relation `R_nb` is the hexagonal grid's ([`crate::TexletLevel::neighbor_pairs`]).
//!
//! Coplanarity follows the paper: `S1 = n_i . n_j`, `S2 = max(|n_i . l_ij|, |n_j . l_ij|)`,
//! `R_p = (S1 - S2 + 2) / 3` in `[0, 1]`, 1 for two texlets in one plane.
//!
//! Written by hand: the formulas above and the sigma points (nalgebra's symmetric eigen-
//! decomposition gives the covariance square roots).

use crate::color::{delta_e94, rgb_distance};
use marr_geom::{Point3, Vector3};
use nalgebra::{Matrix6, SymmetricEigen, Vector6};
use serde::Serialize;

/// Anything with a position, a normal, an optional colour and a position-normal covariance
/// (texlets and surflings).
pub trait SurfaceElement {
    /// Position (sensor frame, metres).
    fn position(&self) -> Point3<f64>;
    /// Unit normal toward the sensor (sensor frame).
    fn normal(&self) -> Vector3<f64>;
    /// Mean sRGB colour (0-255), if there is colour.
    fn rgb(&self) -> Option<[f64; 3]>;
    /// Position-normal covariance (rows x y z nx ny nz).
    fn covariance(&self) -> Matrix6<f64>;
}

/// A relation's value and standard deviation (same unit).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Relation {
    /// Value.
    pub value: f64,
    /// Standard deviation propagated from the entities' covariances.
    pub std: f64,
}

/// The relations between two surface entities.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PairRelations {
    /// `R_d = |p_i - p_j|` (metres).
    pub distance_m: Relation,
    /// `R_a`: angle between the normals (radians, `[0, pi]`).
    pub angle_rad: Relation,
    /// `R_nd = (p_i - p_j) . n_j` (metres).
    pub normal_distance_m: Relation,
    /// `R_p = (S1 - S2 + 2) / 3` in `[0, 1]` (1 = coplanar).
    pub coplanarity: Relation,
    /// `R_c` in RGB: Euclidean distance of the mean colours over `255 sqrt(3)` (`[0, 1]`).
    pub co_colority_rgb: Option<f64>,
    /// `R_c` as the CIE 1994 colour difference ΔE*94 of the mean colours.
    pub co_colority_delta_e94: Option<f64>,
}

/// `R_d` (metres).
pub fn distance(pi: &Point3<f64>, pj: &Point3<f64>) -> f64 {
    (pi - pj).norm()
}

/// `R_a` (radians).
pub fn angle(ni: &Vector3<f64>, nj: &Vector3<f64>) -> f64 {
    // atan2 of |cross| and dot is accurate near 0 and pi, unlike acos.
    ni.cross(nj).norm().atan2(ni.dot(nj))
}

/// `R_nd = (p_i - p_j) . n_j` (metres).
pub fn normal_distance(pi: &Point3<f64>, pj: &Point3<f64>, nj: &Vector3<f64>) -> f64 {
    (pi - pj).dot(nj)
}

/// `R_p = (S1 - S2 + 2) / 3` (paper §4.1.3; 1 = coplanar). Two entities at the same position
/// have no connecting line: `S2 = 0`.
pub fn coplanarity(
    pi: &Point3<f64>,
    ni: &Vector3<f64>,
    pj: &Point3<f64>,
    nj: &Vector3<f64>,
) -> f64 {
    let s1 = ni.dot(nj);
    let l = pi - pj;
    let len = l.norm();
    let s2 = if len > 0.0 {
        let l = l / len;
        ni.dot(&l).abs().max(nj.dot(&l).abs())
    } else {
        0.0
    };
    (s1 - s2 + 2.0) / 3.0
}

/// Square root (`L L^T = C`) of a symmetric positive semi-definite covariance (negative
/// eigenvalues from rounding are clamped to 0).
fn sqrt_psd(c: &Matrix6<f64>) -> Matrix6<f64> {
    let e = SymmetricEigen::new(*c);
    let mut l = e.eigenvectors;
    for k in 0..6 {
        let s = e.eigenvalues[k].max(0.0).sqrt();
        for r in 0..6 {
            l[(r, k)] *= s;
        }
    }
    l
}

fn split(v: &Vector6<f64>) -> (Point3<f64>, Vector3<f64>) {
    let n = Vector3::new(v[3], v[4], v[5]);
    let len = n.norm();
    (
        Point3::new(v[0], v[1], v[2]),
        if len > 0.0 { n / len } else { n },
    )
}

/// Value and unscented standard deviation of `f` over the pair state.
fn unscented<F>(
    xi: &Vector6<f64>,
    li: &Matrix6<f64>,
    xj: &Vector6<f64>,
    lj: &Matrix6<f64>,
    f: F,
) -> Relation
where
    F: Fn(&Point3<f64>, &Vector3<f64>, &Point3<f64>, &Vector3<f64>) -> f64,
{
    let eval = |a: &Vector6<f64>, b: &Vector6<f64>| {
        let (pa, na) = split(a);
        let (pb, nb) = split(b);
        f(&pa, &na, &pb, &nb)
    };
    let value = eval(xi, xj);
    // Basic unscented transform with kappa = 0: 2n points at +-sqrt(n) columns, weight 1/2n.
    let scale = 12f64.sqrt();
    let mut vals = Vec::with_capacity(24);
    for k in 0..6 {
        let d = li.column(k) * scale;
        vals.push(eval(&(xi + d), xj));
        vals.push(eval(&(xi - d), xj));
        let d = lj.column(k) * scale;
        vals.push(eval(xi, &(xj + d)));
        vals.push(eval(xi, &(xj - d)));
    }
    let mean = vals.iter().sum::<f64>() / vals.len() as f64;
    let var = vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / vals.len() as f64
        + (mean - value).powi(2);
    Relation {
        value,
        std: var.sqrt(),
    }
}

/// All relations between two surface entities (texlets or surflings).
pub fn relate<A: SurfaceElement, B: SurfaceElement>(a: &A, b: &B) -> PairRelations {
    let state = |p: Point3<f64>, n: Vector3<f64>| Vector6::new(p.x, p.y, p.z, n.x, n.y, n.z);
    let xi = state(a.position(), a.normal());
    let xj = state(b.position(), b.normal());
    let li = sqrt_psd(&a.covariance());
    let lj = sqrt_psd(&b.covariance());
    let colours = a.rgb().zip(b.rgb());
    PairRelations {
        distance_m: unscented(&xi, &li, &xj, &lj, |pi, _, pj, _| distance(pi, pj)),
        angle_rad: unscented(&xi, &li, &xj, &lj, |_, ni, _, nj| angle(ni, nj)),
        normal_distance_m: unscented(&xi, &li, &xj, &lj, |pi, _, pj, nj| {
            normal_distance(pi, pj, nj)
        }),
        coplanarity: unscented(&xi, &li, &xj, &lj, coplanarity),
        co_colority_rgb: colours.map(|(x, y)| rgb_distance(x, y)),
        co_colority_delta_e94: colours.map(|(x, y)| delta_e94(x, y)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct E {
        p: Point3<f64>,
        n: Vector3<f64>,
        c: Option<[f64; 3]>,
        cov: Matrix6<f64>,
    }

    impl SurfaceElement for E {
        fn position(&self) -> Point3<f64> {
            self.p
        }
        fn normal(&self) -> Vector3<f64> {
            self.n
        }
        fn rgb(&self) -> Option<[f64; 3]> {
            self.c
        }
        fn covariance(&self) -> Matrix6<f64> {
            self.cov
        }
    }

    #[test]
    fn hand_computed_pair() {
        // p_i = (0.1, 0, 1), n_i = z; p_j = (0, 0, 1), n_j tilted 30 degrees about y.
        let (s, c) = (30f64.to_radians().sin(), 30f64.to_radians().cos());
        let a = E {
            p: Point3::new(0.1, 0.0, 1.0),
            n: Vector3::z(),
            c: Some([255.0, 0.0, 0.0]),
            cov: Matrix6::zeros(),
        };
        let b = E {
            p: Point3::new(0.0, 0.0, 1.0),
            n: Vector3::new(s, 0.0, c),
            c: Some([255.0, 0.0, 0.0]),
            cov: Matrix6::zeros(),
        };
        let r = relate(&a, &b);
        assert!((r.distance_m.value - 0.1).abs() < 1e-12);
        assert!((r.angle_rad.value - 30f64.to_radians()).abs() < 1e-12);
        // (p_i - p_j) . n_j = 0.1 * sin 30 = 0.05.
        assert!((r.normal_distance_m.value - 0.05).abs() < 1e-12);
        // S1 = cos 30 = 0.8660; l = x: S2 = max(0, sin 30) = 0.5; R_p = (0.8660 - 0.5 + 2)/3.
        assert!((r.coplanarity.value - (c - 0.5 + 2.0) / 3.0).abs() < 1e-12);
        assert_eq!(r.co_colority_rgb, Some(0.0));
        assert_eq!(r.co_colority_delta_e94, Some(0.0));
        assert!(r.distance_m.std < 1e-12, "no covariance, no uncertainty");
        // Coplanar neighbours: 1; parallel planes one above the other: S2 = 1, R_p = 2/3.
        assert!(
            (coplanarity(
                &Point3::origin(),
                &Vector3::z(),
                &Point3::new(1.0, 0.0, 0.0),
                &Vector3::z()
            ) - 1.0)
                .abs()
                < 1e-12
        );
        assert!(
            (coplanarity(
                &Point3::origin(),
                &Vector3::z(),
                &Point3::new(0.0, 0.0, 1.0),
                &Vector3::z()
            ) - 2.0 / 3.0)
                .abs()
                < 1e-12
        );
    }

    #[test]
    fn distance_uncertainty_matches_first_order_propagation() {
        // Isotropic position noise sigma on both ends: var(R_d) = 2 sigma^2 along the line.
        let sigma = 1e-3;
        let mut cov = Matrix6::zeros();
        for k in 0..3 {
            cov[(k, k)] = sigma * sigma;
        }
        let a = E {
            p: Point3::new(0.2, 0.0, 1.0),
            n: Vector3::z(),
            c: None,
            cov,
        };
        let b = E {
            p: Point3::new(0.0, 0.0, 1.0),
            n: Vector3::z(),
            c: None,
            cov,
        };
        let r = relate(&a, &b);
        let expected = (2.0f64).sqrt() * sigma;
        assert!(
            (r.distance_m.std - expected).abs() < 0.02 * expected,
            "std {} vs first-order {expected}",
            r.distance_m.std
        );
        assert_eq!(r.co_colority_rgb, None, "no colour, no co-colority");
        // Normal distance of coplanar texlets: the position noise along n_j, sqrt(2) sigma.
        assert!((r.normal_distance_m.std - expected).abs() < 0.02 * expected);
    }
}
