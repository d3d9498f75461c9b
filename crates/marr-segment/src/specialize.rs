//! Quadric specialisation (seed 003, "Specialization of quadric surfaces").
//!
//! A general quadric `x^T A x + 2 b . x + c = 0` (coefficients in the [`SurfaceModel`]
//! order) is reduced to its central form by the eigensystem of `A = R D R^T`: the
//! coordinates are rotated into the eigenbasis and the centre `t = -A^+ b` (pseudo-inverse
//! over the eigenvalues that are not negligible) is moved to the origin, leaving
//! `y^T D y + K = 0` with `K = c + b . t`. With the eigenvalues scaled so that the largest
//! magnitude is 1 (`l_i`), the tests are (defaults in [`SpecialiseParams`]):
//!
//! - **plane**: all `|l_i|` negligible relative to `|b|` (the quadric is linear);
//! - **cylinder**: exactly one `|l_i| < zero_ratio` (the seed's `|R_z| > R_inf`; the
//!   near-null eigenvector is the axis), the other two of the same sign with ratio at least
//!   `circular_ratio`, and `K` of the opposite sign; radius `sqrt(-K / l)`;
//! - **cone**: no negligible eigenvalue, one of opposite sign to the other two (ratio of the
//!   pair at least `circular_ratio`), and `|K|` below `cone_k_ratio` times the mean
//!   `|y|^2` over the region's points (the seed's `|K| < eps_c`, made scale-free);
//!   the odd eigenvector is the axis, `tan^2(half_angle) = -l_odd / l_pair`;
//! - **sphere / ellipsoid**: all three of the same sign and `K` opposite (a real ellipsoid);
//!   a sphere when every ratio is at least `circular_ratio`;
//! - **plane pair**: two negligible eigenvalues (rank one `A`), or rank two of opposite
//!   signs with `K ~ 0`; kept as a [`Specialised::Quadric`] with class
//!   [`QuadricClass::PlanePair`];
//! - anything else (paraboloids, hyperboloids, elliptic cylinders) is tried as the
//!   circular cylinder about its least-curved eigenvector (axis point and radius from a
//!   circle fit of the points projected along it), since on a narrow or noisy arc of a
//!   cylinder the general fit often misses the thresholds; it is kept only when the refit
//!   passes the acceptance test below, else it stays a general quadric.
//!
//! The initial parameters from the reduction are then refined by Levenberg-Marquardt
//! ([`levenberg_marquardt`]) on the true geometric distance to the specific surface:
//! sphere `|p - c| - r`; cylinder `|(p - a) x u| - r`; cone `rho cos(alpha) - h sin(alpha)`
//! (`h` along the axis from the apex, `rho` from the axis; exact for points whose closest
//! point is on the nappe); ellipsoid the first-order (Sampson) distance `f / |grad f|`
//! of `f = sum (y_i / r_i)^2 - 1` in its frame (there is no closed form). The specific
//! surface replaces the general quadric when its RMS residual is at most
//! `accept_ratio` times the general quadric's Sampson RMS (or below `accept_rms_m`).
//!
//! # Range noise
//! A range sensor's noise is along its rays, not isotropic. With rays known
//! ([`specialise_surface_along_rays`], [`RayGeometry`]), every refit (planes included)
//! minimises the residuals along the rays (geometric residual over `|n . d|`): the
//! maximum-likelihood fit under range noise. For planes this is exact and solved in closed
//! form (linear least squares of the coordinate along parallel rays; reweighted linear
//! least squares for rays from a centre); for curved surfaces it is first order, so there
//! the weights stop growing at 60 degrees of incidence. Unweighted geometric fits are biased
//! toward models seen more obliquely: a narrow plane strip at 60 degrees of incidence by
//! `sigma^2 sin(i) cos(i) / w_rms^2` radians (about 1.2 degrees for an 8 mm strip at 0.5 mm
//! noise), a convex cylinder toward a smaller radius.
//!
//! # Robust refit
//! Every refit runs twice: Levenberg-Marquardt on all points, then again from that result
//! on the points whose residual lies within 3.5 robust standard deviations (`1.4826 MAD`)
//! of the median (Hampel's x84 rejection rule): a few pixels of a neighbouring surface at a
//! region's border otherwise pull a small region's radius by millimetres.
//!
//! # Written by hand
//! The small LM solver (a few parameters; numerical Jacobians by central differences on a
//! local, minimal parameterisation re-based after each accepted step: axis directions move
//! in their tangent plane, rotations by a rotation vector) — no crate in the workspace
//! offers LM over per-point residual closures without a heavyweight dependency.

use crate::fit::{quadric_parts, SurfaceModel};
use crate::SegmentError;
use nalgebra::{Matrix3, Point3, Rotation3, SMatrix, SVector, Unit, UnitVector3, Vector3};
use serde::{Deserialize, Serialize};

/// A surface of a specific type (sensor frame, metres, radians).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Specialised {
    /// The plane `normal . x = d`.
    Plane {
        /// Unit normal.
        normal: UnitVector3<f64>,
        /// Offset (metres).
        d: f64,
    },
    /// The circular cylinder of `radius` about the line through `axis_point` along `axis`.
    Cylinder {
        /// A point of the axis (metres; the one nearest the region's centroid).
        axis_point: Point3<f64>,
        /// Axis direction.
        axis: UnitVector3<f64>,
        /// Radius (metres).
        radius: f64,
    },
    /// The circular cone (one nappe) with apex `apex`, opening along `axis` by `half_angle`.
    Cone {
        /// Apex (metres).
        apex: Point3<f64>,
        /// Axis, pointing from the apex into the nappe that holds the region.
        axis: UnitVector3<f64>,
        /// Half opening angle (radians, in (0, pi/2)).
        half_angle: f64,
    },
    /// The sphere `|x - center| = radius`.
    Sphere {
        /// Centre (metres).
        center: Point3<f64>,
        /// Radius (metres).
        radius: f64,
    },
    /// The ellipsoid `sum_i ((x - center) . axes[i] / radii[i])^2 = 1`.
    Ellipsoid {
        /// Centre (metres).
        center: Point3<f64>,
        /// Orthonormal principal axes.
        axes: [UnitVector3<f64>; 3],
        /// Semi-axis lengths (metres), matching `axes`.
        radii: [f64; 3],
    },
    /// A general quadric in the [`SurfaceModel`] coefficient order.
    Quadric {
        /// `[A11, A22, A33, A12, A13, A23, b1, b2, b3, c]`.
        coeffs: [f64; 10],
    },
}

impl Specialised {
    /// Short type name: `plane`, `cylinder`, `cone`, `sphere`, `ellipsoid`, `quadric`.
    pub fn kind(&self) -> &'static str {
        match self {
            Specialised::Plane { .. } => "plane",
            Specialised::Cylinder { .. } => "cylinder",
            Specialised::Cone { .. } => "cone",
            Specialised::Sphere { .. } => "sphere",
            Specialised::Ellipsoid { .. } => "ellipsoid",
            Specialised::Quadric { .. } => "quadric",
        }
    }

    /// Signed geometric distance from `p` (metres): exact for planes, cylinders, spheres and
    /// cones (nappe side), first-order for ellipsoids, exact (unsigned) for general quadrics.
    pub fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        match self {
            Specialised::Plane { normal, d } => normal.dot(&p.coords) - d,
            Specialised::Cylinder {
                axis_point,
                axis,
                radius,
            } => cyl_dist(axis_point, axis, *radius, p),
            Specialised::Cone {
                apex,
                axis,
                half_angle,
            } => cone_dist(apex, axis, *half_angle, p),
            Specialised::Sphere { center, radius } => (p - center).norm() - radius,
            Specialised::Ellipsoid {
                center,
                axes,
                radii,
            } => ell_dist(center, axes, radii, p),
            Specialised::Quadric { coeffs } => {
                SurfaceModel::Quadric { coeffs: *coeffs }.distance(p)
            }
        }
    }

    /// Unsigned geometric distance from `p` (metres).
    pub fn distance(&self, p: &Point3<f64>) -> f64 {
        self.signed_distance(p).abs()
    }

    /// Unit normal of the level set through `p` (the gradient of the signed distance).
    pub fn normal_at(&self, p: &Point3<f64>) -> Option<Vector3<f64>> {
        let g = match self {
            Specialised::Plane { normal, .. } => normal.into_inner(),
            Specialised::Quadric { coeffs } => {
                return SurfaceModel::Quadric { coeffs: *coeffs }.normal_at(p)
            }
            _ => {
                let h = 1e-7;
                Vector3::new(
                    self.signed_distance(&(p + Vector3::x() * h))
                        - self.signed_distance(&(p - Vector3::x() * h)),
                    self.signed_distance(&(p + Vector3::y() * h))
                        - self.signed_distance(&(p - Vector3::y() * h)),
                    self.signed_distance(&(p + Vector3::z() * h))
                        - self.signed_distance(&(p - Vector3::z() * h)),
                )
            }
        };
        let n = g.norm();
        (n > 0.0 && n.is_finite()).then(|| g / n)
    }

    /// Where the line `origin + t dir` (`dir` a unit vector) meets the surface nearest the
    /// foot of `guess` on it: Newton's method on the signed distance along the line, from
    /// `t = (guess - origin) . dir`. `None` when it meets a non-finite distance, runs along
    /// the surface (`|n . dir| < 1e-6`) or ends farther than 1 um from the surface.
    pub fn ray_hit(
        &self,
        origin: &Point3<f64>,
        dir: &Vector3<f64>,
        guess: &Point3<f64>,
    ) -> Option<Point3<f64>> {
        let mut t = (guess - origin).dot(dir);
        for _ in 0..20 {
            let x = origin + dir * t;
            let f = self.signed_distance(&x);
            if !f.is_finite() {
                return None;
            }
            if f.abs() < 1e-10 {
                break;
            }
            let g = self.normal_at(&x)?.dot(dir);
            if g.abs() < 1e-6 {
                return None;
            }
            t -= f / g;
        }
        let x = origin + dir * t;
        (self.distance(&x) < 1e-6).then_some(x)
    }

    /// The point on the surface nearest `p`, found by Newton steps along the normal
    /// (exact in one step for planes, cylinders and spheres).
    pub fn project(&self, p: &Point3<f64>) -> Option<Point3<f64>> {
        let mut x = *p;
        for _ in 0..8 {
            let d = self.signed_distance(&x);
            if !d.is_finite() {
                return None;
            }
            if d.abs() < 1e-12 {
                break;
            }
            let n = match self {
                Specialised::Quadric { coeffs } => {
                    let c =
                        crate::fit::closest_point(&SurfaceModel::Quadric { coeffs: *coeffs }, p)?;
                    return Some(c.point);
                }
                _ => self.normal_at(&x)?,
            };
            x -= n * d;
        }
        Some(x)
    }
}

fn cyl_dist(a: &Point3<f64>, u: &UnitVector3<f64>, r: f64, p: &Point3<f64>) -> f64 {
    let v = p - a;
    (v - u.into_inner() * v.dot(u)).norm() - r
}

fn cone_dist(a: &Point3<f64>, u: &UnitVector3<f64>, alpha: f64, p: &Point3<f64>) -> f64 {
    let v = p - a;
    let h = v.dot(u);
    let rho = (v - u.into_inner() * h).norm();
    rho * alpha.cos() - h * alpha.sin()
}

fn ell_dist(c: &Point3<f64>, axes: &[UnitVector3<f64>; 3], r: &[f64; 3], p: &Point3<f64>) -> f64 {
    let v = p - c;
    let mut f = -1.0;
    let mut g = Vector3::zeros();
    for k in 0..3 {
        let y = v.dot(&axes[k]);
        f += (y / r[k]).powi(2);
        g += axes[k].into_inner() * (2.0 * y / (r[k] * r[k]));
    }
    let gn = g.norm();
    if gn > 0.0 {
        f / gn
    } else {
        -r.iter().copied().fold(f64::INFINITY, f64::min)
    }
}

/// The class the eigensystem reduction assigns to a quadric.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QuadricClass {
    /// `A` negligible: a plane.
    Plane,
    /// Circular cylinder.
    Cylinder,
    /// Circular cone.
    Cone,
    /// Sphere.
    Sphere,
    /// Ellipsoid (not a sphere).
    Ellipsoid,
    /// Two planes (rank-one `A`, or intersecting planes).
    PlanePair,
    /// Anything else (paraboloid, hyperboloid, elliptic or hyperbolic cylinder).
    Other,
}

/// Parameters of [`classify_quadric`] and [`specialise_surface`] (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SpecialiseParams {
    /// An eigenvalue counts as zero below this fraction of the largest (the seed's
    /// `R_inf` test: 0.02 means the axial "radius" exceeds 7 times the others).
    pub zero_ratio: f64,
    /// Smallest ratio of two eigenvalues treated as equal (circular cross-section).
    pub circular_ratio: f64,
    /// The seed's cone test `|K| < eps_c`, relative to the mean `|y|^2` of the points
    /// about the centre (eigenvalues scaled to largest magnitude 1).
    pub cone_k_ratio: f64,
    /// The specific surface is accepted when its RMS is at most this times the general
    /// quadric's Sampson RMS ...
    pub accept_ratio: f64,
    /// ... or at most this (metres).
    pub accept_rms_m: f64,
    /// Levenberg-Marquardt iteration cap.
    pub max_iterations: usize,
    /// Points used by the refit (a deterministic stride subsample above this).
    pub max_fit_points: usize,
}

impl Default for SpecialiseParams {
    fn default() -> Self {
        Self {
            zero_ratio: 0.02,
            circular_ratio: 0.6,
            cone_k_ratio: 0.1,
            accept_ratio: 1.5,
            accept_rms_m: 0.5e-3,
            max_iterations: 50,
            max_fit_points: 20_000,
        }
    }
}

impl SpecialiseParams {
    /// Checks the fields.
    ///
    /// # Errors
    /// [`SegmentError::InvalidParameter`] naming the field.
    pub fn validate(&self) -> Result<(), SegmentError> {
        let bad = |name, reason: String| Err(SegmentError::InvalidParameter { name, reason });
        if !(self.zero_ratio > 0.0 && self.zero_ratio < 1.0) {
            return bad(
                "zero_ratio",
                format!("must be in (0, 1), got {}", self.zero_ratio),
            );
        }
        if !(self.circular_ratio > 0.0 && self.circular_ratio <= 1.0) {
            return bad(
                "circular_ratio",
                format!("must be in (0, 1], got {}", self.circular_ratio),
            );
        }
        if !(self.cone_k_ratio >= 0.0 && self.cone_k_ratio.is_finite()) {
            return bad(
                "cone_k_ratio",
                format!("must be >= 0, got {}", self.cone_k_ratio),
            );
        }
        if !(self.accept_ratio >= 1.0 && self.accept_ratio.is_finite()) {
            return bad(
                "accept_ratio",
                format!("must be >= 1, got {}", self.accept_ratio),
            );
        }
        if !(self.accept_rms_m >= 0.0 && self.accept_rms_m.is_finite()) {
            return bad(
                "accept_rms_m",
                format!("must be >= 0, got {}", self.accept_rms_m),
            );
        }
        if self.max_fit_points < 10 {
            return bad("max_fit_points", "must be at least 10".into());
        }
        Ok(())
    }
}

/// The eigensystem reduction of a quadric (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct QuadricReduction {
    /// The class.
    pub class: QuadricClass,
    /// Eigenvalues of `A` scaled to largest magnitude 1 (sign chosen so that the majority
    /// is positive), in the order of `axes`.
    pub eigenvalues: [f64; 3],
    /// Eigenvectors of `A` (columns of `R`).
    pub axes: [UnitVector3<f64>; 3],
    /// The centre `t = -A^+ b` (metres).
    pub center: Point3<f64>,
    /// `K = c + b . t` in the same scaling as `eigenvalues`.
    pub k: f64,
    /// The initial specific surface from the reduction (before the refit).
    pub initial: Specialised,
}

fn degenerate(reason: impl Into<String>) -> SegmentError {
    SegmentError::Degenerate {
        model: "quadric",
        reason: reason.into(),
    }
}

/// Classifies a quadric by the eigensystem reduction and derives the initial parameters of
/// the specific surface (module docs). `points` (the region's points) fix the cone test's
/// scale, the cone's nappe and the cylinder's axis point; they may be empty, in which case
/// the cone test uses `|K| < cone_k_ratio` directly.
///
/// # Errors
/// [`SegmentError::Degenerate`] for non-finite or all-zero coefficients;
/// [`SegmentError::InvalidParameter`] for invalid parameters.
pub fn classify_quadric(
    coeffs: &[f64; 10],
    points: &[Point3<f64>],
    params: &SpecialiseParams,
) -> Result<QuadricReduction, SegmentError> {
    params.validate()?;
    if coeffs.iter().any(|c| !c.is_finite()) {
        return Err(degenerate("non-finite coefficient"));
    }
    let (a, b, c) = quadric_parts(coeffs);
    let eig = a.symmetric_eigen();
    let lmax = eig.eigenvalues.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let bn = b.norm();
    if !(lmax > 0.0) && !(bn > 0.0) {
        return Err(degenerate("all quadratic and linear coefficients are zero"));
    }
    let centroid = centroid(points);
    // Linear: a plane 2 b . x + c = 0.
    if lmax <= 1e-9 * bn.max(f64::MIN_POSITIVE) || !(lmax > 0.0) {
        let n = Unit::new_normalize(b);
        let d = -c / (2.0 * bn);
        let axes = [n, n, n];
        return Ok(QuadricReduction {
            class: QuadricClass::Plane,
            eigenvalues: [0.0; 3],
            axes,
            center: Point3::from(n.into_inner() * d),
            k: 0.0,
            initial: Specialised::Plane { normal: n, d },
        });
    }
    // Scale so that the largest |eigenvalue| is 1 and the majority of signs positive.
    let mut l: Vec<f64> = eig.eigenvalues.iter().map(|v| v / lmax).collect();
    let mut s = 1.0 / lmax;
    let positives = l.iter().filter(|&&v| v > params.zero_ratio).count();
    let negatives = l.iter().filter(|&&v| v < -params.zero_ratio).count();
    if negatives > positives {
        l.iter_mut().for_each(|v| *v = -*v);
        s = -s;
    }
    let axes: [UnitVector3<f64>; 3] =
        std::array::from_fn(|k| Unit::new_normalize(eig.eigenvectors.column(k).into_owned()));
    let bs = b * s;
    let cs = c * s;
    // Centre over the non-negligible eigenvalues.
    let mut t = Vector3::zeros();
    for k in 0..3 {
        if l[k].abs() >= params.zero_ratio {
            t -= axes[k].into_inner() * (axes[k].dot(&bs) / l[k]);
        }
    }
    let k_const = cs + bs.dot(&t);
    let zero: Vec<usize> = (0..3).filter(|&k| l[k].abs() < params.zero_ratio).collect();
    let nonzero: Vec<usize> = (0..3)
        .filter(|&k| l[k].abs() >= params.zero_ratio)
        .collect();
    let ratio = |i: usize, j: usize| {
        let (x, y) = (l[i].abs(), l[j].abs());
        x.min(y) / x.max(y)
    };
    let center = Point3::from(t);
    let mut class = QuadricClass::Other;
    let mut initial = Specialised::Quadric { coeffs: *coeffs };
    match zero.len() {
        2 => class = QuadricClass::PlanePair,
        1 => {
            let (i, j) = (nonzero[0], nonzero[1]);
            let axis = axes[zero[0]];
            // b along the axis makes it a paraboloid, not a cylinder.
            let b_axial = axis.dot(&bs).abs();
            let r_scale = (k_const.abs() / l[i].abs().max(l[j].abs())).sqrt();
            if l[i] * l[j] > 0.0 && ratio(i, j) >= params.circular_ratio && k_const < 0.0 {
                if b_axial <= params.zero_ratio * r_scale.max(1e-12) * 2.0 {
                    let lam = 0.5 * (l[i] + l[j]);
                    let radius = (-k_const / lam).sqrt();
                    // Axis point nearest the centroid.
                    let ap = match centroid {
                        Some(g) => center + axis.into_inner() * (g - center).dot(&axis),
                        None => center,
                    };
                    class = QuadricClass::Cylinder;
                    initial = Specialised::Cylinder {
                        axis_point: ap,
                        axis,
                        radius,
                    };
                }
            } else if l[i] * l[j] < 0.0 && k_const.abs() < params.zero_ratio * params.zero_ratio {
                class = QuadricClass::PlanePair;
            }
        }
        _ => {
            let pos: Vec<usize> = (0..3).filter(|&k| l[k] > 0.0).collect();
            if pos.len() == 3 {
                if k_const < 0.0 {
                    let radii: [f64; 3] = std::array::from_fn(|k| (-k_const / l[k]).sqrt());
                    let all_round = ratio(0, 1) >= params.circular_ratio
                        && ratio(1, 2) >= params.circular_ratio
                        && ratio(0, 2) >= params.circular_ratio;
                    if all_round {
                        class = QuadricClass::Sphere;
                        initial = Specialised::Sphere {
                            center,
                            radius: radii.iter().sum::<f64>() / 3.0,
                        };
                    } else {
                        class = QuadricClass::Ellipsoid;
                        initial = Specialised::Ellipsoid {
                            center,
                            axes,
                            radii,
                        };
                    }
                }
            } else if pos.len() == 2 {
                let odd = (0..3).find(|k| !pos.contains(k)).unwrap_or(0);
                let (i, j) = (pos[0], pos[1]);
                // Scale of K: mean |y|^2 over the points (the eigenvalues are scaled to a
                // largest magnitude of 1, so this is the size of the quadratic term).
                let scale = match points.is_empty() {
                    true => 1.0,
                    false => {
                        points
                            .iter()
                            .map(|p| (p.coords - t).norm_squared())
                            .sum::<f64>()
                            / points.len() as f64
                    }
                };
                if k_const.abs() < params.cone_k_ratio * scale.max(f64::MIN_POSITIVE)
                    && ratio(i, j) >= params.circular_ratio
                {
                    let lam = 0.5 * (l[i] + l[j]);
                    let half = (-l[odd] / lam).sqrt().atan();
                    let mut axis = axes[odd];
                    if let Some(g) = centroid {
                        if (g - center).dot(&axis) < 0.0 {
                            axis = -axis;
                        }
                    }
                    class = QuadricClass::Cone;
                    initial = Specialised::Cone {
                        apex: center,
                        axis,
                        half_angle: half,
                    };
                }
            }
        }
    }
    Ok(QuadricReduction {
        class,
        eigenvalues: [l[0], l[1], l[2]],
        axes,
        center,
        k: k_const,
        initial,
    })
}

fn centroid(points: &[Point3<f64>]) -> Option<Point3<f64>> {
    if points.is_empty() {
        return None;
    }
    let s: Vector3<f64> = points.iter().map(|p| p.coords).sum();
    Some(Point3::from(s / points.len() as f64))
}

/// Result of [`specialise_surface`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Specialisation {
    /// The surface (the specific one when accepted, else the general quadric or plane).
    pub surface: Specialised,
    /// The reduction's class (also when the specific fit was rejected).
    pub class: QuadricClass,
    /// Whether the specific surface replaced the general quadric.
    pub accepted: bool,
    /// RMS geometric residual of `surface` over all points (metres).
    pub rms_m: f64,
    /// Largest geometric residual of `surface` (metres).
    pub max_m: f64,
    /// RMS Sampson residual of the general quadric (metres; the acceptance reference).
    pub general_rms_m: f64,
    /// Levenberg-Marquardt iterations of the refit (0 when none ran).
    pub iterations: usize,
    /// Points.
    pub n_points: usize,
}

/// Specialises a fitted surface on its region's points: planes pass through (residuals
/// computed), quadrics go through [`classify_quadric`] and, when a specific class is found,
/// the Levenberg-Marquardt refit (module docs).
///
/// # Errors
/// [`SegmentError::NotEnoughPoints`] below the refit's parameter count + 1 (4 for a plane);
/// [`SegmentError::Degenerate`] for non-finite points or coefficients, or coincident /
/// collinear points; [`SegmentError::InvalidParameter`] for invalid parameters.
///
/// # Example
/// ```
/// use marr_segment::fit::SurfaceModel;
/// use marr_segment::specialize::{specialise_surface, Specialised, SpecialiseParams};
/// use nalgebra::{Point3, Vector3};
/// let q = SurfaceModel::sphere(&Point3::new(0.0, 0.0, 1.0), 0.05);
/// let pts: Vec<_> = (0..200)
///     .map(|i| {
///         let (t, f) = (i as f64 * 0.37, (i % 20) as f64 * 0.07);
///         Point3::new(0.05 * f.sin() * t.cos(), 0.05 * f.sin() * t.sin(), 1.0 - 0.05 * f.cos())
///     })
///     .collect();
/// let s = specialise_surface(&q, &pts, &SpecialiseParams::default()).unwrap();
/// let Specialised::Sphere { radius, .. } = s.surface else { panic!("{:?}", s.surface) };
/// assert!((radius - 0.05).abs() < 1e-9);
/// ```
pub fn specialise_surface(
    model: &SurfaceModel,
    points: &[Point3<f64>],
    params: &SpecialiseParams,
) -> Result<Specialisation, SegmentError> {
    specialise_surface_along_rays(model, points, None, params)
}

/// [`specialise_surface`] for points measured along known sensor rays: the refits minimise
/// the residuals along the rays (module docs, "Range noise") instead of the geometric
/// distances, which removes the bias of the unweighted fit under range noise. `None` is
/// [`specialise_surface`] (planes kept as segmented).
///
/// # Errors
/// As [`specialise_surface`].
pub fn specialise_surface_along_rays(
    model: &SurfaceModel,
    points: &[Point3<f64>],
    rays: Option<&RayGeometry>,
    params: &SpecialiseParams,
) -> Result<Specialisation, SegmentError> {
    params.validate()?;
    if points
        .iter()
        .any(|p| !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()))
    {
        return Err(degenerate("non-finite point"));
    }
    let n = points.len();
    let coeffs = match model {
        SurfaceModel::Plane { normal, d } => {
            if n < 3 {
                return Err(SegmentError::NotEnoughPoints {
                    model: "plane",
                    need: 3,
                    got: n,
                });
            }
            let nn = normal.norm();
            if !(nn > 0.0 && nn.is_finite() && d.is_finite()) {
                return Err(SegmentError::Degenerate {
                    model: "plane",
                    reason: "zero or non-finite normal".into(),
                });
            }
            let mut surface = Specialised::Plane {
                normal: Unit::new_normalize(*normal),
                d: d / nn,
            };
            let mut iterations = 0;
            if let Some(rays) = rays {
                if let Some((normal, d)) = fit_plane_along_rays(points, rays) {
                    surface = Specialised::Plane { normal, d };
                    iterations = 2;
                }
            }
            let (rms, max) = residual_stats(&surface, points);
            return Ok(Specialisation {
                surface,
                class: QuadricClass::Plane,
                accepted: true,
                rms_m: rms,
                max_m: max,
                general_rms_m: rms,
                iterations,
                n_points: n,
            });
        }
        SurfaceModel::Quadric { coeffs } => *coeffs,
    };
    let red = classify_quadric(&coeffs, points, params)?;
    // Fallback (module docs): a quadric of no specific class (a near-cylinder whose null
    // eigenvalue or circular ratio missed the thresholds on a narrow or noisy arc) is
    // tried as the cylinder about its least-curved eigenvector.
    let (class, initial) = match red.class {
        QuadricClass::Other => {
            let k = (0..3)
                .min_by(|&i, &j| {
                    red.eigenvalues[i]
                        .abs()
                        .total_cmp(&red.eigenvalues[j].abs())
                })
                .unwrap_or(0);
            match cylinder_about_axis(points, &red.axes[k]) {
                Some(c) => (QuadricClass::Cylinder, c),
                None => (red.class, red.initial.clone()),
            }
        }
        c => (c, red.initial.clone()),
    };
    let need = match class {
        QuadricClass::Sphere => 5,
        QuadricClass::Cylinder => 6,
        QuadricClass::Cone => 7,
        QuadricClass::Ellipsoid => 10,
        _ => 4,
    };
    if n < need {
        return Err(SegmentError::NotEnoughPoints {
            model: "specialised quadric",
            need,
            got: n,
        });
    }
    check_spread(points)?;
    let general = SurfaceModel::Quadric { coeffs };
    let general_rms = (points
        .iter()
        .map(|p| general.sampson_distance(p).powi(2))
        .sum::<f64>()
        / n as f64)
        .sqrt();
    let stride = n.div_ceil(params.max_fit_points).max(1);
    let fit_pts: Vec<Point3<f64>> = points.iter().step_by(stride).copied().collect();
    let curved_rays = rays.map(|r| (r, MIN_RAY_COS_CURVED));
    let (refit, iterations) = match &initial {
        Specialised::Sphere { center, radius } => {
            let (m, it) = lm_trimmed(
                SphereM {
                    c: *center,
                    r: *radius,
                },
                &fit_pts,
                curved_rays,
                params.max_iterations,
            );
            (
                Some(Specialised::Sphere {
                    center: m.c,
                    radius: m.r.abs(),
                }),
                it.iterations,
            )
        }
        Specialised::Cylinder {
            axis_point,
            axis,
            radius,
        } => {
            let (m, it) = lm_trimmed(
                CylM {
                    p: *axis_point,
                    u: *axis,
                    r: *radius,
                },
                &fit_pts,
                curved_rays,
                params.max_iterations,
            );
            let g = centroid(points).unwrap_or(m.p);
            let ap = m.p + m.u.into_inner() * (g - m.p).dot(&m.u);
            (
                Some(Specialised::Cylinder {
                    axis_point: ap,
                    axis: m.u,
                    radius: m.r.abs(),
                }),
                it.iterations,
            )
        }
        Specialised::Cone {
            apex,
            axis,
            half_angle,
        } => {
            let (m, it) = lm_trimmed(
                ConeM {
                    a: *apex,
                    u: *axis,
                    t: *half_angle,
                },
                &fit_pts,
                curved_rays,
                params.max_iterations,
            );
            let ok = m.t > 0.0 && m.t < std::f64::consts::FRAC_PI_2;
            (
                ok.then_some(Specialised::Cone {
                    apex: m.a,
                    axis: m.u,
                    half_angle: m.t,
                }),
                it.iterations,
            )
        }
        Specialised::Ellipsoid {
            center,
            axes,
            radii,
        } => {
            // A right-handed frame (the eigenvectors may form a reflection).
            let z = axes[0].cross(&axes[1]);
            let m0 = Matrix3::from_columns(&[axes[0].into_inner(), axes[1].into_inner(), z]);
            let r0 = Rotation3::from_matrix_eps(&m0, 1e-12, 100, Rotation3::identity());
            let (m, it) = lm_trimmed(
                EllM {
                    c: *center,
                    rot: r0,
                    r: Vector3::new(radii[0], radii[1], radii[2]),
                },
                &fit_pts,
                curved_rays,
                params.max_iterations,
            );
            let axes: [UnitVector3<f64>; 3] =
                std::array::from_fn(|k| Unit::new_normalize(m.rot.matrix().column(k).into_owned()));
            (
                Some(Specialised::Ellipsoid {
                    center: m.c,
                    axes,
                    radii: [m.r.x.abs(), m.r.y.abs(), m.r.z.abs()],
                }),
                it.iterations,
            )
        }
        _ => (None, 0),
    };
    if let Some(s) = refit {
        let (rms, max) = residual_stats(&s, points);
        let accept = rms.is_finite()
            && (rms <= params.accept_ratio * general_rms || rms <= params.accept_rms_m);
        if accept {
            return Ok(Specialisation {
                surface: s,
                class,
                accepted: true,
                rms_m: rms,
                max_m: max,
                general_rms_m: general_rms,
                iterations,
                n_points: n,
            });
        }
    }
    let surface = Specialised::Quadric { coeffs };
    let (rms, max) = residual_stats(&surface, &fit_pts);
    Ok(Specialisation {
        surface,
        class: red.class,
        accepted: false,
        rms_m: rms,
        max_m: max,
        general_rms_m: general_rms,
        iterations,
        n_points: n,
    })
}

/// The cylinder about `axis` through `points`: the points projected on the plane normal to
/// the axis, an algebraic (Kasa) circle fit there. `None` when degenerate.
fn cylinder_about_axis(points: &[Point3<f64>], axis: &UnitVector3<f64>) -> Option<Specialised> {
    let g = centroid(points)?;
    let (e1, e2) = tangent_basis(axis);
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    for p in points {
        let q = p - g;
        let (x, y) = (q.dot(&e1), q.dot(&e2));
        let row = Vector3::new(x, y, 1.0);
        ata += row * row.transpose();
        atb += row * (-(x * x + y * y));
    }
    let sol = ata.cholesky()?.solve(&atb);
    let (cx, cy) = (-0.5 * sol.x, -0.5 * sol.y);
    let r2 = cx * cx + cy * cy - sol.z;
    if !(r2 > 0.0 && r2.is_finite()) {
        return None;
    }
    Some(Specialised::Cylinder {
        axis_point: g + e1 * cx + e2 * cy,
        axis: *axis,
        radius: r2.sqrt(),
    })
}

fn check_spread(points: &[Point3<f64>]) -> Result<(), SegmentError> {
    let Some(g) = centroid(points) else {
        return Err(degenerate("no points"));
    };
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p - g;
        cov += d * d.transpose();
    }
    let e = cov.symmetric_eigen();
    let mut ev: Vec<f64> = e.eigenvalues.iter().copied().collect();
    ev.sort_by(f64::total_cmp);
    if !(ev[1] > 1e-12 * ev[2].max(f64::MIN_POSITIVE)) || !(ev[2] > 0.0) {
        return Err(degenerate("points are coincident or collinear"));
    }
    Ok(())
}

/// RMS and maximum of the geometric residuals of `surface` over `points` (metres).
pub fn residual_stats(surface: &Specialised, points: &[Point3<f64>]) -> (f64, f64) {
    if points.is_empty() {
        return (0.0, 0.0);
    }
    let mut ss = 0.0;
    let mut mx = 0.0f64;
    for p in points {
        let d = surface.distance(p);
        ss += d * d;
        mx = mx.max(d);
    }
    ((ss / points.len() as f64).sqrt(), mx)
}

/// Where the sensor's rays come from, in the points' frame (the range noise is along them).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum RayGeometry {
    /// Parallel rays along `direction` (orthographic sensors).
    Parallel {
        /// Unit ray direction.
        direction: UnitVector3<f64>,
    },
    /// Rays through a centre of projection (pinhole sensors).
    Central {
        /// The centre (metres).
        origin: Point3<f64>,
    },
}

impl RayGeometry {
    /// The unit ray direction through `p` (`None` at the centre of projection).
    pub fn direction(&self, p: &Point3<f64>) -> Option<Vector3<f64>> {
        match self {
            RayGeometry::Parallel { direction } => Some(direction.into_inner()),
            RayGeometry::Central { origin } => {
                let d = p - origin;
                let n = d.norm();
                (n > 0.0 && n.is_finite()).then(|| d / n)
            }
        }
    }
}

/// Planes: the smallest `|cos|` of the angle between a ray and the normal used to turn a
/// geometric residual into one along the ray (about 81 degrees of incidence; beyond, the
/// ABW-like sensor returns nothing anyway). Exact for a plane.
const MIN_RAY_COS_PLANE: f64 = 0.15;
/// Curved surfaces: the same floor at 60 degrees of incidence. `r / |n . d|` is the distance
/// along the ray only to first order; toward a silhouette the ray meets a curved surface far
/// from the foot point (or not at all) and the weights would amplify the error, so beyond
/// 60 degrees the residuals are weighted alike (geometric).
const MIN_RAY_COS_CURVED: f64 = 0.5;

/// A model whose residual is measured along the sensor ray: the geometric residual `r` of
/// `inner` divided by `|n . d|` (`n` the model's unit normal at the point, by central
/// differences of `r`; `d` the ray), i.e. to first order the distance along the ray to the
/// surface. Range noise `e` along the ray moves a point by `e |n . d|` off the surface, so
/// these residuals have the same variance everywhere and their least-squares minimum is the
/// maximum-likelihood fit; the geometric residuals' minimum is biased toward models whose
/// normals are perpendicular to the rays (planes seen more obliquely, convex cylinders of
/// smaller radius) by `sigma^2 (n . d)^2` in the expected cost.
#[derive(Clone)]
struct AlongRay<M> {
    inner: M,
    rays: RayGeometry,
    min_cos: f64,
}

impl<const N: usize, M: LmModel<N>> LmModel<N> for AlongRay<M> {
    fn residual(&self, p: &Point3<f64>) -> f64 {
        let r = self.inner.residual(p);
        let Some(d) = self.rays.direction(p) else {
            return r;
        };
        let g = match self.inner.normal(p) {
            Some(n) => n,
            None => {
                let h = 1e-6;
                let f = |q: Point3<f64>| self.inner.residual(&q);
                Vector3::new(
                    f(p + Vector3::x() * h) - f(p - Vector3::x() * h),
                    f(p + Vector3::y() * h) - f(p - Vector3::y() * h),
                    f(p + Vector3::z() * h) - f(p - Vector3::z() * h),
                )
            }
        };
        let gn = g.norm();
        if !(gn > 0.0 && gn.is_finite()) {
            return r;
        }
        r / (g.dot(&d).abs() / gn).max(self.min_cos)
    }
    fn step(&self, delta: &SVector<f64, N>) -> Self {
        AlongRay {
            inner: self.inner.step(delta),
            rays: self.rays,
            min_cos: self.min_cos,
        }
    }
}

/// [`levenberg_marquardt`] on residuals along `rays` when given, else geometric.
fn lm_along_rays<const N: usize, M: LmModel<N>>(
    model: M,
    points: &[Point3<f64>],
    rays: Option<(&RayGeometry, f64)>,
    max_iterations: usize,
) -> (M, LmReport) {
    match rays {
        Some((r, min_cos)) => {
            let (m, rep) = levenberg_marquardt(
                AlongRay {
                    inner: model,
                    rays: *r,
                    min_cos,
                },
                points,
                max_iterations,
            );
            (m.inner, rep)
        }
        None => levenberg_marquardt(model, points, max_iterations),
    }
}

/// Outliers are residuals beyond this many robust standard deviations (`1.4826 MAD`) from
/// the median (Hampel's x84 rule uses 5.2 MAD = 3.5 sigma).
const TRIM_SIGMAS: f64 = 3.5;

/// [`lm_along_rays`], then once more on the points within [`TRIM_SIGMAS`] robust standard
/// deviations of the median residual (module docs, "Robust refit"): a few pixels of a
/// neighbouring surface at a region's border pull a small region's refit by millimetres.
fn lm_trimmed<const N: usize, M: LmModel<N>>(
    model: M,
    points: &[Point3<f64>],
    rays: Option<(&RayGeometry, f64)>,
    max_iterations: usize,
) -> (M, LmReport) {
    let (m, rep) = lm_along_rays(model, points, rays, max_iterations);
    let res: Vec<f64> = points.iter().map(|p| m.residual(p)).collect();
    if res.len() < 2 * N + 4 || res.iter().any(|r| !r.is_finite()) {
        return (m, rep);
    }
    let med = median_of(&res);
    let dev: Vec<f64> = res.iter().map(|r| (r - med).abs()).collect();
    let sigma = 1.4826 * median_of(&dev);
    if !(sigma > 0.0) {
        return (m, rep);
    }
    let inliers: Vec<Point3<f64>> = points
        .iter()
        .zip(&dev)
        .filter(|(_, d)| **d <= TRIM_SIGMAS * sigma)
        .map(|(p, _)| *p)
        .collect();
    if inliers.len() == points.len() || inliers.len() < 2 * N + 4 {
        return (m, rep);
    }
    let (m2, rep2) = lm_along_rays(m, &inliers, rays, max_iterations);
    (
        m2,
        LmReport {
            iterations: rep.iterations + rep2.iterations,
            ..rep2
        },
    )
}

fn median_of(v: &[f64]) -> f64 {
    let mut a = v.to_vec();
    a.sort_by(f64::total_cmp);
    let n = a.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        a[n / 2]
    } else {
        0.5 * (a[n / 2 - 1] + a[n / 2])
    }
}

/// The plane `n . x = d` minimising the squared residuals along the rays (module docs,
/// "Range noise"), in closed form, then once more without the points beyond
/// [`TRIM_SIGMAS`] robust standard deviations: parallel rays along `d` make it ordinary
/// least squares of the coordinate along `d` on the two across it; rays from a centre `o`
/// make the residual of `q = p - o` on the plane `m . q = 1` equal `|q| (m . q - 1) / (m . q)`,
/// minimised by reweighted linear least squares (weights `|q|^2 / (m . q)^2`, three rounds).
/// `None` when degenerate (collinear points, a plane through the centre).
fn fit_plane_along_rays(
    points: &[Point3<f64>],
    rays: &RayGeometry,
) -> Option<(UnitVector3<f64>, f64)> {
    let solve = |pts: &[&Point3<f64>]| -> Option<(UnitVector3<f64>, f64)> {
        match rays {
            RayGeometry::Parallel { direction } => {
                let (e1, e2) = tangent_basis(direction);
                let g = pts.iter().map(|p| p.coords).sum::<Vector3<f64>>() / pts.len() as f64;
                let (mut ata, mut atb) = (Matrix3::zeros(), Vector3::zeros());
                for p in pts {
                    let q = p.coords - g;
                    let row = Vector3::new(q.dot(&e1), q.dot(&e2), 1.0);
                    ata += row * row.transpose();
                    atb += row * q.dot(direction);
                }
                let x = ata.cholesky()?.solve(&atb);
                // w = a u + b v + c  <=>  (d - a e1 - b e2) . q = c
                let nv = direction.into_inner() - e1 * x.x - e2 * x.y;
                let k = nv.norm();
                let n = Unit::new_normalize(nv);
                Some((n, x.z / k + n.dot(&g)))
            }
            RayGeometry::Central { origin } => {
                let mut m: Option<Vector3<f64>> = None;
                for _ in 0..3 {
                    let (mut ata, mut atb) = (Matrix3::zeros(), Vector3::zeros());
                    for p in pts {
                        let q = *p - origin;
                        let w = match m {
                            Some(m) => {
                                let mq = m.dot(&q);
                                if !(mq.abs() > 1e-9) {
                                    continue;
                                }
                                q.norm_squared() / (mq * mq)
                            }
                            None => q.norm_squared(),
                        };
                        ata += q * q.transpose() * w;
                        atb += q * w;
                    }
                    m = Some(ata.cholesky()?.solve(&atb));
                }
                let m = m?;
                let mn = m.norm();
                if !(mn > 0.0 && mn.is_finite()) {
                    return None;
                }
                let n = Unit::new_normalize(m);
                Some((n, 1.0 / mn + n.dot(&origin.coords)))
            }
        }
    };
    let along = |n: &UnitVector3<f64>, d: f64, p: &Point3<f64>| {
        let r = n.dot(&p.coords) - d;
        match rays.direction(p) {
            Some(dir) => r / n.dot(&dir).abs().max(MIN_RAY_COS_PLANE),
            None => r,
        }
    };
    if points.len() < 3 {
        return None;
    }
    let all: Vec<&Point3<f64>> = points.iter().collect();
    let (n, d) = solve(&all)?;
    let res: Vec<f64> = points.iter().map(|p| along(&n, d, p)).collect();
    let med = median_of(&res);
    let dev: Vec<f64> = res.iter().map(|r| (r - med).abs()).collect();
    let sigma = 1.4826 * median_of(&dev);
    if !(sigma > 0.0) {
        return Some((n, d));
    }
    let inliers: Vec<&Point3<f64>> = points
        .iter()
        .zip(&dev)
        .filter(|(_, e)| **e <= TRIM_SIGMAS * sigma)
        .map(|(p, _)| p)
        .collect();
    if inliers.len() == points.len() || inliers.len() < 3 {
        return Some((n, d));
    }
    solve(&inliers).or(Some((n, d)))
}

/// A model for [`levenberg_marquardt`]: a residual per point and a local update of `N`
/// parameters around the current state.
pub trait LmModel<const N: usize>: Sized + Clone {
    /// Signed residual of point `p` (metres).
    fn residual(&self, p: &Point3<f64>) -> f64;
    /// The model moved by `delta` in its local parameterisation.
    fn step(&self, delta: &SVector<f64, N>) -> Self;
    /// The unit gradient of [`LmModel::residual`] at `p` (the surface normal) when known in
    /// closed form; `None` (the default) = by central differences where needed.
    fn normal(&self, _p: &Point3<f64>) -> Option<Vector3<f64>> {
        None
    }
}

/// How [`levenberg_marquardt`] ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LmReport {
    /// Accepted plus rejected iterations.
    pub iterations: usize,
    /// Final sum of squared residuals (m^2).
    pub cost: f64,
    /// Whether the relative cost decrease fell below 1e-12 (else the cap was hit).
    pub converged: bool,
}

/// Levenberg-Marquardt (Marquardt's diagonal scaling) on the residuals of `points`, with
/// central-difference Jacobians (step 1e-7 in the local parameters). Starts at `model`.
pub fn levenberg_marquardt<const N: usize, M: LmModel<N>>(
    model: M,
    points: &[Point3<f64>],
    max_iterations: usize,
) -> (M, LmReport) {
    let cost_of = |m: &M| points.iter().map(|p| m.residual(p).powi(2)).sum::<f64>();
    let mut m = model;
    let mut cost = cost_of(&m);
    let mut mu = 1e-3;
    let h = 1e-7;
    let mut iterations = 0;
    let mut converged = false;
    if !cost.is_finite() {
        return (
            m,
            LmReport {
                iterations,
                cost,
                converged,
            },
        );
    }
    'outer: while iterations < max_iterations {
        let shifted: Vec<(M, M)> = (0..N)
            .map(|k| {
                let mut d = SVector::<f64, N>::zeros();
                d[k] = h;
                (m.step(&d), m.step(&(-d)))
            })
            .collect();
        let mut jtj = SMatrix::<f64, N, N>::zeros();
        let mut jtr = SVector::<f64, N>::zeros();
        for p in points {
            let r = m.residual(p);
            let mut j = SVector::<f64, N>::zeros();
            for (k, (a, b)) in shifted.iter().enumerate() {
                j[k] = (a.residual(p) - b.residual(p)) / (2.0 * h);
            }
            if !(r.is_finite() && j.iter().all(|v| v.is_finite())) {
                continue;
            }
            jtj += j * j.transpose();
            jtr += j * r;
        }
        loop {
            iterations += 1;
            let mut a = jtj;
            for k in 0..N {
                a[(k, k)] += mu * (jtj[(k, k)] + 1e-12);
            }
            let Some(ch) = a.cholesky() else {
                mu *= 10.0;
                if iterations >= max_iterations || mu > 1e12 {
                    break 'outer;
                }
                continue;
            };
            let delta = -ch.solve(&jtr);
            let cand = m.step(&delta);
            let c = cost_of(&cand);
            if c.is_finite() && c < cost {
                let rel = (cost - c) / cost.max(f64::MIN_POSITIVE);
                m = cand;
                cost = c;
                mu = (mu * 0.3).max(1e-12);
                if rel < 1e-12 {
                    converged = true;
                    break 'outer;
                }
                break;
            }
            mu *= 10.0;
            if mu > 1e12 {
                converged = true;
                break 'outer;
            }
            if iterations >= max_iterations {
                break 'outer;
            }
        }
    }
    (
        m,
        LmReport {
            iterations,
            cost,
            converged,
        },
    )
}

fn tangent_basis(u: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let a = if u.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = u.cross(&a).normalize();
    (e1, u.cross(&e1))
}

#[derive(Clone)]
struct SphereM {
    c: Point3<f64>,
    r: f64,
}

impl LmModel<4> for SphereM {
    fn residual(&self, p: &Point3<f64>) -> f64 {
        (p - self.c).norm() - self.r
    }
    fn normal(&self, p: &Point3<f64>) -> Option<Vector3<f64>> {
        (p - self.c).try_normalize(1e-15)
    }
    fn step(&self, d: &SVector<f64, 4>) -> Self {
        SphereM {
            c: self.c + Vector3::new(d[0], d[1], d[2]),
            r: self.r + d[3],
        }
    }
}

#[derive(Clone)]
struct CylM {
    p: Point3<f64>,
    u: UnitVector3<f64>,
    r: f64,
}

impl LmModel<5> for CylM {
    fn residual(&self, p: &Point3<f64>) -> f64 {
        cyl_dist(&self.p, &self.u, self.r, p)
    }
    fn normal(&self, p: &Point3<f64>) -> Option<Vector3<f64>> {
        let v = p - self.p;
        (v - self.u.into_inner() * v.dot(&self.u)).try_normalize(1e-15)
    }
    fn step(&self, d: &SVector<f64, 5>) -> Self {
        let (e1, e2) = tangent_basis(&self.u);
        CylM {
            p: self.p + e1 * d[0] + e2 * d[1],
            u: Unit::new_normalize(self.u.into_inner() + e1 * d[2] + e2 * d[3]),
            r: self.r + d[4],
        }
    }
}

#[derive(Clone)]
struct ConeM {
    a: Point3<f64>,
    u: UnitVector3<f64>,
    t: f64,
}

impl LmModel<6> for ConeM {
    fn residual(&self, p: &Point3<f64>) -> f64 {
        cone_dist(&self.a, &self.u, self.t, p)
    }
    fn step(&self, d: &SVector<f64, 6>) -> Self {
        let (e1, e2) = tangent_basis(&self.u);
        ConeM {
            a: self.a + Vector3::new(d[0], d[1], d[2]),
            u: Unit::new_normalize(self.u.into_inner() + e1 * d[3] + e2 * d[4]),
            t: self.t + d[5],
        }
    }
}

#[derive(Clone)]
struct EllM {
    c: Point3<f64>,
    rot: Rotation3<f64>,
    r: Vector3<f64>,
}

impl LmModel<9> for EllM {
    fn residual(&self, p: &Point3<f64>) -> f64 {
        let m = self.rot.matrix();
        let axes: [UnitVector3<f64>; 3] =
            std::array::from_fn(|k| Unit::new_unchecked(m.column(k).into_owned()));
        ell_dist(&self.c, &axes, &[self.r.x, self.r.y, self.r.z], p)
    }
    fn step(&self, d: &SVector<f64, 9>) -> Self {
        EllM {
            c: self.c + Vector3::new(d[0], d[1], d[2]),
            rot: self.rot * Rotation3::new(Vector3::new(d[3], d[4], d[5])),
            r: self.r + Vector3::new(d[6], d[7], d[8]),
        }
    }
}
