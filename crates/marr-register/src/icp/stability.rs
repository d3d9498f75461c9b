//! Geometric stability of a set of point-to-plane constraints (Gelfand, Ikemoto,
//! Rusinkiewicz & Levoy, "Geometrically stable sampling for the ICP algorithm", 3DIM 2003,
//! §3): which small rigid motions the overlap does not pin down.
//!
//! A pair `(p, n)` (point and unit surface normal) constrains a small motion `(ω, t)`
//! (rotation vector about the pairs' centroid `c`, translation) through the change of its
//! point-to-plane distance, `n · (ω × (p - c) + t) = [(p - c) × n; n] · [ω; t]`. The 6 x 6
//! constraint matrix `C = Σ w j j^T`, `j = [(p - c) × n / L; n]`, with `L` the pairs' RMS
//! radius about `c` (so a rotation is measured by the displacement `ω L` it causes and
//! compares with a translation, as in the paper's normalisation of the points to unit
//! size), has one eigenvalue per principal motion: a motion along an eigenvector with
//! eigenvalue `λ` changes the summed squared point-to-plane error by `λ |x|^2`. Zero
//! eigenvalues are motions the surface allows without any error (a plane: two translations
//! in it and the rotation about its normal; a cylinder: the rotation about its axis and the
//! translation along it; a sphere: the three rotations about its centre); small ones are
//! motions along which the error barely grows, so noise, sampling and the stopping rule
//! decide the pose there, not the geometry.
//!
//! [`analyse_stability`] computes it for any points with normals; [`crate::icp::register_icp`]
//! runs it over its final pairs ([`crate::icp::IcpResult::stability`]) and flags the pose as
//! weakly constrained when the condition `λ_min / λ_max` is below
//! [`crate::icp::IcpParams::weak_constraint_condition`] (default
//! [`DEFAULT_WEAK_CONSTRAINT_CONDITION`]; its calibration is documented there).

use super::estimate::PlaneSystem;
use crate::RegisterError;
use marr_features::normals::fit_plane_pca;
use marr_geom::neighbors::KdIndex;
use nalgebra::{DMatrix, Isometry3, Point3, SymmetricEigen, Unit, Vector3, Vector6};
use rayon::prelude::*;
use serde::Serialize;

/// Default [`crate::icp::IcpParams::weak_constraint_condition`]: a pose whose constraint
/// matrix has `λ_min / λ_max` below this (1e-3) is flagged as weakly constrained. Along the
/// weakest motion, a slide of `d` raises the RMS point-to-plane error by only
/// `sqrt(λ_min / λ_max) d` relative to a slide along the best-constrained one: below 1e-3,
/// a slide 30 times longer is needed for the same error change.
///
/// Calibrated on the condition of the final ICP pairs (`tests/icp_stability.rs`; the
/// bunny runs start 5 deg / 5 mm off bun.conf with seeds 100-106 as every bunny test):
///
/// ```text
/// not flagged                                                condition   ICP result
///   Stanford bunny, 7 neighbouring pairs, point-to-plane     0.035-0.118 Converged, <= 0.25 deg
///   Stanford bunny, 7 neighbouring pairs, point-to-point     0.036-0.118 Converged, <= 0.37 deg
///     (lowest: bun180->bun090, 31 % overlap; highest: bun315->bun000)
///   Open3D cloud_bin_0 -> cloud_bin_1, point-to-plane / -point   0.189 / 0.158  Converged
///   curved non-symmetric 0.1 m patch of the ICP tests (unit test)   0.0117
/// flagged
///   paraboloid, curvature radii 0.5 / 1 m over a 0.2 m square,
///     point-to-point from 3.6 mm / 0.5 deg (target / PCA normals) 1.1e-6 / 1.4e-6
///                                                   "Converged" 8.96 mm / 0.46 deg off
///   paraboloid, radii 1 / 2 m, point-to-plane (passes the 1e-7
///     rank test of the solver)                       2.4e-7      "Converged" 3.71 mm off
///   plane, point-to-point                            0 (rounding) "Converged" 0.32 mm off
///   cylinder r = 0.3 m, 0.6 m of axis, 90-degree band,
///     point-to-point (PCA normals)                   2.0e-5      "Converged" 15.0 mm off
/// ```
///
/// 1e-3 sits 12x below the lowest well-constrained overlap measured (the synthetic patch),
/// 35x below the lowest real one and 50x above the highest sliding one.
pub const DEFAULT_WEAK_CONSTRAINT_CONDITION: f64 = 1e-3;

/// Fewest pairs the analysis runs on (each pair adds a rank-one term to the 6 x 6 matrix).
pub const MIN_STABILITY_PAIRS: usize = 6;

/// ICP's analysis uses at most this many of its final pairs, evenly strided in scan order
/// (a 40,000-pair bunny scan: every fifth): the normalised eigenvalues of an even subsample
/// estimate those of the full sum (bunny pairs: conditions within 2 % of the full sums'),
/// at a fifth of the cost.
pub const MAX_STABILITY_PAIRS: usize = 8192;

/// When normals have to be estimated, at most this many pairs (evenly strided) enter the
/// analysis: the normalised eigenvalues of a sum over an even subsample estimate those of
/// the full sum, and the normal estimation is the only costly step.
pub const MAX_ESTIMATED_NORMAL_PAIRS: usize = 4096;

/// Estimated normals are fitted to neighbours among at most this many source points
/// (evenly strided in scan order; a 40,000-point bunny scan: every third point, so each
/// normal's 20 neighbours span about 8 point spacings instead of 5): the tangent planes of
/// the overlap at a slightly coarser scale, for a tree a third the size.
pub const MAX_NORMAL_SUPPORT_POINTS: usize = 16384;

/// Neighbours of a PCA normal estimated for the analysis (as `marr_features`' default).
pub const ESTIMATED_NORMAL_NEIGHBOURS: usize = 20;

/// A motion below this rotational share (`|ω L|^2` of the unit twist `[ω L; t]`) is
/// reported as a translation: its rotation moves the points by under a tenth of its
/// translation.
pub const TRANSLATION_SHARE: f64 = 0.99;

/// Where the normals of the analysed pairs came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum NormalSource {
    /// The target's normals (a cloud's normals, a mesh's face normals), or the normals
    /// given to [`analyse_stability`].
    Target,
    /// The source's normals, rotated into the target frame.
    Source,
    /// Estimated here by PCA over the source's neighbours of each paired point (see
    /// [`MAX_NORMAL_SUPPORT_POINTS`]).
    Estimated,
    /// Some pairs from each of several of the above.
    Mixed,
}

/// A small rigid motion, in the frame of the analysed points (the ICP target frame).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum WeakMotion {
    /// A translation along a direction (sign arbitrary).
    Translation {
        /// Unit direction.
        direction: Unit<Vector3<f64>>,
    },
    /// A rotation about an axis (sign arbitrary), possibly with a translation along it
    /// (a screw).
    Rotation {
        /// Unit axis direction.
        axis: Unit<Vector3<f64>>,
        /// The point of the axis closest to the pairs' centroid (metres).
        through: Point3<f64>,
        /// Translation along the axis per radian of rotation (metres per radian; 0 for a
        /// pure rotation).
        pitch_m_per_rad: f64,
    },
}

impl WeakMotion {
    /// The motion of the unit twist `x = [ω L; t]` (rotation about `centroid` scaled by the
    /// RMS radius `radius_m`, translation in metres).
    fn from_twist(x: &Vector6<f64>, centroid: &Point3<f64>, radius_m: f64) -> Self {
        let rot_scaled = Vector3::new(x[0], x[1], x[2]);
        let t = Vector3::new(x[3], x[4], x[5]);
        let share = rot_scaled.norm_squared() / x.norm_squared().max(f64::MIN_POSITIVE);
        if share < 1.0 - TRANSLATION_SHARE || radius_m <= 0.0 {
            return Self::Translation {
                direction: Unit::new_normalize(if t.norm() > 0.0 { t } else { rot_scaled }),
            };
        }
        let omega = rot_scaled / radius_m;
        let w2 = omega.norm_squared();
        // delta(p) = ω × (p - c) + t is parallel to ω on the axis through c + ω × t / |ω|^2.
        let through = centroid + omega.cross(&t) / w2;
        Self::Rotation {
            axis: Unit::new_normalize(omega),
            through,
            pitch_m_per_rad: omega.dot(&t) / w2,
        }
    }

    /// The motion in plain words, e.g. "translation along (0.71, 0.71, 0.00)" or "rotation
    /// about the axis (0.00, 0.00, 1.00) through (0.050, 0.050, 1.000) m".
    pub fn describe(&self) -> String {
        let v = |u: &Vector3<f64>| format!("({:.2}, {:.2}, {:.2})", u.x, u.y, u.z);
        match self {
            Self::Translation { direction } => format!("translation along {}", v(direction)),
            Self::Rotation {
                axis,
                through,
                pitch_m_per_rad,
            } => {
                let mut s = format!(
                    "rotation about the axis {} through ({:.3}, {:.3}, {:.3}) m",
                    v(axis),
                    through.x,
                    through.y,
                    through.z
                );
                if pitch_m_per_rad.abs() * 1f64.to_radians() >= 1e-5 {
                    s.push_str(&format!(
                        ", advancing {:.2} mm along it per degree",
                        pitch_m_per_rad.abs() * 1f64.to_radians() * 1e3
                    ));
                }
                s
            }
        }
    }
}

impl std::fmt::Display for WeakMotion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.describe())
    }
}

/// The geometric stability of a set of point-to-plane constraints (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Stability {
    /// Eigenvalues of the constraint matrix `C / Σ w`, ascending, divided by the largest
    /// (dimensionless; the last is 1).
    pub eigenvalues: [f64; 6],
    /// Unit eigenvectors (one per eigenvalue, same order) as twists `[ω L; t]`: rotation
    /// vector about [`Stability::centroid`] times [`Stability::radius_m`], then translation
    /// (both in metres of displacement per unit; target frame; sign arbitrary).
    pub eigenvectors: [[f64; 6]; 6],
    /// `λ_min / λ_max` (dimensionless, in `[0, 1]`; Gelfand et al.'s condition number is its
    /// inverse).
    pub condition: f64,
    /// The threshold it was compared with (see
    /// [`crate::icp::IcpParams::weak_constraint_condition`]).
    pub min_condition: f64,
    /// Whether `condition < min_condition`: some motion is barely constrained by the
    /// overlap, so the pose along it is not determined by the geometry.
    pub weakly_constrained: bool,
    /// The motion of the smallest eigenvalue.
    pub weakest: WeakMotion,
    /// Every eigen-direction below `min_condition`, as a basis of their span re-chosen to
    /// separate translations from rotations (a plane: two translations in it and the rotation
    /// about its normal; any motion in the span is weak); empty when not weakly constrained.
    pub weak_motions: Vec<WeakMotion>,
    /// Pairs analysed.
    pub pairs: usize,
    /// Weighted centroid of the analysed points (target frame, metres).
    pub centroid: Point3<f64>,
    /// Weighted RMS distance of the analysed points from the centroid (metres).
    pub radius_m: f64,
    /// Where the normals came from.
    pub normals: NormalSource,
}

impl Stability {
    /// The weak motions in plain words, as a list ("A, B and C"; the weakest alone when
    /// none is below the threshold). A rotation about an axis farther than 3 radii from the centroid
    /// is noted as locally a slide of the overlap along itself.
    pub fn describe_weak(&self) -> String {
        let list: Vec<WeakMotion> = if self.weak_motions.is_empty() {
            vec![self.weakest]
        } else {
            self.weak_motions.clone()
        };
        let words = list
            .iter()
            .map(|m| {
                let mut s = m.describe();
                if let WeakMotion::Rotation { through, .. } = m {
                    let d = (through - self.centroid).norm();
                    if d > 3.0 * self.radius_m {
                        s.push_str(&format!(
                            " ({:.0} mm from the overlap's centre: locally a slide of the \
                             surface along itself)",
                            d * 1e3
                        ));
                    }
                }
                s
            })
            .collect::<Vec<_>>();
        match words.split_last() {
            Some((last, rest)) if !rest.is_empty() => format!("{} and {last}", rest.join(", ")),
            Some((last, _)) => last.clone(),
            None => String::new(),
        }
    }
}

/// The stability of points `points` with unit normals `normals` (same frame) and optional
/// weights (`>= 0`; `None`: all 1). Pairs with a non-finite point or normal or a weight
/// that is not positive are skipped. Normal signs do not matter.
///
/// Returns `Ok(None)` when fewer than [`MIN_STABILITY_PAIRS`] pairs remain or they all
/// coincide.
///
/// # Errors
/// [`RegisterError::InvalidParameter`] when the slices differ in length or `min_condition`
/// is not in `[0, 1]`.
///
/// # Example
/// ```
/// use marr_register::icp::stability::{analyse_stability, WeakMotion};
/// use nalgebra::{Point3, Vector3};
/// // A flat 10 cm square: two translations in it and the rotation about z are free.
/// let pts: Vec<Point3<f64>> = (0..400)
///     .map(|i| Point3::new((i % 20) as f64 * 0.005, (i / 20) as f64 * 0.005, 1.0))
///     .collect();
/// let s = analyse_stability(&pts, &vec![Vector3::z(); 400], None, 1e-2).unwrap().unwrap();
/// assert!(s.weakly_constrained && s.eigenvalues[2] < 1e-12 && s.eigenvalues[3] > 0.4);
/// assert_eq!(s.weak_motions.len(), 3);
/// assert!(matches!(s.weak_motions[2], WeakMotion::Rotation { axis, .. } if axis.z.abs() > 0.999));
/// ```
pub fn analyse_stability(
    points: &[Point3<f64>],
    normals: &[Vector3<f64>],
    weights: Option<&[f64]>,
    min_condition: f64,
) -> Result<Option<Stability>, RegisterError> {
    let bad = |name: &'static str, reason: String| RegisterError::InvalidParameter { name, reason };
    if normals.len() != points.len() {
        return Err(bad(
            "normals",
            format!("{} normals for {} points", normals.len(), points.len()),
        ));
    }
    if let Some(w) = weights {
        if w.len() != points.len() {
            return Err(bad(
                "weights",
                format!("{} weights for {} points", w.len(), points.len()),
            ));
        }
    }
    validate_min_condition(min_condition)?;
    let sys = accumulate(points.len(), |i| {
        Some((points[i], normals[i], weights.map_or(1.0, |w| w[i])))
    });
    Ok(sys.and_then(|sys| finish(&sys, min_condition, NormalSource::Target)))
}

/// Checks a threshold for [`analyse_stability`] (`[0, 1]`, finite).
pub(crate) fn validate_min_condition(v: f64) -> Result<(), RegisterError> {
    if !(0.0..=1.0).contains(&v) {
        return Err(RegisterError::InvalidParameter {
            name: "weak_constraint_condition",
            reason: format!("{v} is outside [0, 1] (a ratio of eigenvalues)"),
        });
    }
    Ok(())
}

/// One final ICP pair for [`from_icp_pairs`]: the moved source point, the target normal
/// there (NaN when unknown), the weight the estimator gave it, and the source index.
#[derive(Debug, Clone, Copy)]
pub(crate) struct IcpPair {
    pub(crate) p: Point3<f64>,
    pub(crate) n: Vector3<f64>,
    pub(crate) w: f64,
    pub(crate) src: u32,
}

fn finite3(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// The stability of ICP's final pairs at `target_from_source`: target normals where known,
/// else the source's (rotated), else PCA normals of the source (see
/// [`MAX_ESTIMATED_NORMAL_PAIRS`]).
pub(crate) fn from_icp_pairs(
    pairs: &[IcpPair],
    source_points: &[Point3<f64>],
    source_normals: Option<&[Vector3<f64>]>,
    target_from_source: &Isometry3<f64>,
    min_condition: f64,
) -> Option<Stability> {
    let src_n = |pr: &IcpPair| {
        source_normals
            .and_then(|ns| ns.get(pr.src as usize))
            .filter(|n| finite3(n) && n.norm_squared() > 0.0)
            .map(|n| target_from_source.rotation * n)
    };
    let given = |pr: &IcpPair| {
        if finite3(&pr.n) {
            Some(pr.n)
        } else {
            src_n(pr)
        }
    };
    let weighted = |pr: &&IcpPair| pr.w > 0.0;
    let (from_target, from_source, missing) =
        pairs
            .iter()
            .filter(weighted)
            .fold((0usize, 0usize, 0usize), |(t, s, m), pr| {
                if finite3(&pr.n) {
                    (t + 1, s, m)
                } else if src_n(pr).is_some() {
                    (t, s + 1, m)
                } else {
                    (t, s, m + 1)
                }
            });
    if missing == 0 {
        let source = match (from_target > 0, from_source > 0) {
            (true, false) => NormalSource::Target,
            (false, true) => NormalSource::Source,
            (true, true) => NormalSource::Mixed,
            (false, false) => return None,
        };
        let sys = accumulate(pairs.len(), |i| {
            let pr = &pairs[i];
            given(pr).map(|n| (pr.p, n, pr.w))
        })?;
        return finish(&sys, min_condition, source);
    }
    // Some normals must be estimated: an even subsample of the pairs, each with its known
    // normal or a PCA normal of its source point's neighbours.
    let used: Vec<&IcpPair> = pairs.iter().filter(weighted).collect();
    let stride = used.len().div_ceil(MAX_ESTIMATED_NORMAL_PAIRS).max(1);
    // The normals' support: the source strided to at most MAX_NORMAL_SUPPORT_POINTS.
    let support: Vec<Point3<f64>> = source_points
        .iter()
        .step_by(
            source_points
                .len()
                .div_ceil(MAX_NORMAL_SUPPORT_POINTS)
                .max(1),
        )
        .copied()
        .collect();
    let index = KdIndex::build(&support).ok()?;
    let (mut known, mut estimated) = (false, false);
    let mut nb = Vec::new();
    let mut local = Vec::with_capacity(ESTIMATED_NORMAL_NEIGHBOURS);
    let triples: Vec<(Point3<f64>, Vector3<f64>, f64)> = used
        .iter()
        .step_by(stride)
        .filter_map(|pr| {
            let n = match given(pr) {
                Some(n) => {
                    known = true;
                    n
                }
                None => {
                    let q = source_points.get(pr.src as usize)?;
                    index.knn_into(q, ESTIMATED_NORMAL_NEIGHBOURS, &mut nb);
                    local.clear();
                    local.extend(nb.iter().map(|x| support[x.index]));
                    estimated = true;
                    target_from_source.rotation * fit_plane_pca(&local)?.normal
                }
            };
            Some((pr.p, n, pr.w))
        })
        .collect();
    let source = match (known, estimated) {
        (false, true) => NormalSource::Estimated,
        (_, false) => NormalSource::Target,
        (true, true) => NormalSource::Mixed,
    };
    let sys = accumulate(triples.len(), |i| Some(triples[i]))?;
    finish(&sys, min_condition, source)
}

/// Pairs per parallel work item of [`accumulate`].
const CHUNK: usize = 512;

/// The constraint system of the pairs `pair(0..n)` (`None` skips one), summed in parallel
/// over fixed chunks merged in chunk order (the same result for any thread count), about
/// the first valid point; pairs with a non-finite or zero normal, a non-finite point or a
/// weight that is not positive and finite are skipped. `None` when no pair is valid.
fn accumulate<F>(n: usize, pair: F) -> Option<PlaneSystem>
where
    F: Fn(usize) -> Option<(Point3<f64>, Vector3<f64>, f64)> + Sync,
{
    let valid = |i: usize| {
        pair(i).filter(|(p, n, w)| {
            *w > 0.0 && w.is_finite() && finite3(&p.coords) && finite3(n) && n.norm_squared() > 0.0
        })
    };
    let origin = (0..n).find_map(valid)?.0;
    let parts: Vec<PlaneSystem> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut sys = PlaneSystem::new(origin);
            for i in c * CHUNK..((c + 1) * CHUNK).min(n) {
                if let Some((p, nrm, w)) = valid(i) {
                    sys.add(&p, &p, &nrm.normalize(), w);
                }
            }
            sys
        })
        .collect();
    let mut sys = PlaneSystem::new(origin);
    for part in &parts {
        sys.merge(part);
    }
    Some(sys)
}

/// The eigen-analysis of an accumulated system (see [`analyse_stability`]).
fn finish(sys: &PlaneSystem, min_condition: f64, normals: NormalSource) -> Option<Stability> {
    let used = sys.used;
    if used < MIN_STABILITY_PAIRS {
        return None;
    }
    let (c, centroid, radius_m) = sys.constraint_matrix()?;
    let eig = SymmetricEigen::new(c);
    let mut order: [usize; 6] = [0, 1, 2, 3, 4, 5];
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let max = eig.eigenvalues[order[5]];
    if !(max > 0.0 && max.is_finite()) {
        return None;
    }
    let eigenvalues: [f64; 6] = std::array::from_fn(|k| (eig.eigenvalues[order[k]] / max).max(0.0));
    let vec_of = |k: usize| -> Vector6<f64> { eig.eigenvectors.column(order[k]).into_owned() };
    let eigenvectors: [[f64; 6]; 6] = std::array::from_fn(|k| {
        let v = vec_of(k);
        std::array::from_fn(|i| v[i])
    });
    let condition = eigenvalues[0];
    let weakly_constrained = condition < min_condition;
    let weakest = WeakMotion::from_twist(&vec_of(0), &centroid, radius_m);
    let weak_motions = if weakly_constrained {
        let k = eigenvalues.iter().filter(|&&l| l < min_condition).count();
        separate(&(0..k).map(vec_of).collect::<Vec<_>>())
            .iter()
            .map(|x| WeakMotion::from_twist(x, &centroid, radius_m))
            .collect()
    } else {
        Vec::new()
    };
    Some(Stability {
        eigenvalues,
        eigenvectors,
        condition,
        min_condition,
        weakly_constrained,
        weakest,
        weak_motions,
        pairs: used,
        centroid,
        radius_m,
        normals,
    })
}

/// An orthonormal basis of the span of the orthonormal twists `w`, chosen to diagonalise
/// the translation part (the eigenvectors of `T^T T`, `T` the translation rows): pure
/// translations first, pure rotations last, each vector as translational as the span
/// allows in order.
fn separate(w: &[Vector6<f64>]) -> Vec<Vector6<f64>> {
    let k = w.len();
    if k <= 1 {
        return w.to_vec();
    }
    let g = DMatrix::from_fn(k, k, |a, b| (3..6).map(|i| w[a][i] * w[b][i]).sum::<f64>());
    let eig = SymmetricEigen::new(g);
    let mut order: Vec<usize> = (0..k).collect();
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    order
        .iter()
        .map(|&col| {
            let v = (0..k).fold(Vector6::zeros(), |acc, a| {
                acc + w[a] * eig.eigenvectors[(a, col)]
            });
            v.normalize()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Whether the twist `x` lies in the span of the weak eigenvectors of `s` (the squared
    /// norm of its unit vector's projection within `tol` of 1).
    fn in_weak_span(s: &Stability, x: &Vector6<f64>, tol: f64) -> bool {
        let k = s
            .eigenvalues
            .iter()
            .filter(|&&l| l < s.min_condition)
            .count();
        let x = x.normalize();
        let proj: f64 = (0..k)
            .map(|i| {
                let v = Vector6::from_column_slice(&s.eigenvectors[i]);
                v.dot(&x).powi(2)
            })
            .sum();
        (proj - 1.0).abs() < tol
    }

    /// Twist of a rotation about `axis` through `a`, in the scaled coordinates of `s`.
    fn rotation_twist(s: &Stability, axis: &Vector3<f64>, a: &Point3<f64>) -> Vector6<f64> {
        let w = axis.normalize();
        // delta(p) = w × (p - a) = w × (p - c) + w × (c - a).
        let t = w.cross(&(s.centroid - a));
        Vector6::new(
            w.x * s.radius_m,
            w.y * s.radius_m,
            w.z * s.radius_m,
            t.x,
            t.y,
            t.z,
        )
    }

    fn translation_twist(d: &Vector3<f64>) -> Vector6<f64> {
        Vector6::new(0.0, 0.0, 0.0, d.x, d.y, d.z)
    }

    /// A tilted plane (normal (1, 2, 3)/|.|): eigenvalues 0, 0, 0, 1/2, 1/2, 1 exactly (by
    /// symmetry of an evenly sampled square, the rotations about in-plane axes each take
    /// half of the RMS radius), the null space spanned by the two in-plane translations and
    /// the rotation about the normal through the centroid.
    #[test]
    fn plane_has_three_free_motions() {
        let n = Vector3::new(1.0, 2.0, 3.0).normalize();
        let (e1, e2) = marr_geom_basis(&n);
        let c0 = Point3::new(0.3, -0.2, 1.5);
        let mut pts = Vec::new();
        for i in 0..30 {
            for j in 0..30 {
                pts.push(c0 + e1 * (i as f64 - 14.5) * 0.004 + e2 * (j as f64 - 14.5) * 0.004);
            }
        }
        let s = analyse_stability(&pts, &vec![n; pts.len()], None, 1e-2)
            .unwrap()
            .unwrap();
        let l = s.eigenvalues;
        // Rounding only: the sums are shifted exactly from the first point to the
        // centroid, which leaves up to 1.8e-14 (measured).
        assert!(
            l[0] < 1e-12 && l[1] < 1e-12 && l[2] < 1e-12,
            "plane: three zero eigenvalues (rounding only), got {l:?}"
        );
        for (k, want) in [(3, 0.5), (4, 0.5), (5, 1.0)] {
            assert!(
                (l[k] - want).abs() < 1e-9,
                "plane eigenvalue {k}: {} (want {want})",
                l[k]
            );
        }
        assert!(s.weakly_constrained && s.condition < 1e-12);
        assert!((s.centroid - c0).norm() < 1e-12);
        for x in [
            translation_twist(&e1),
            translation_twist(&e2),
            rotation_twist(&s, &n, &c0),
        ] {
            assert!(
                in_weak_span(&s, &x, 1e-9),
                "{x:?} not in the plane's null space"
            );
        }
        // Reported as two translations in the plane and the rotation about the normal.
        assert_eq!(s.weak_motions.len(), 3, "{:?}", s.weak_motions);
        for m in &s.weak_motions[..2] {
            match m {
                WeakMotion::Translation { direction } => assert!(
                    direction.dot(&n).abs() < 1e-9,
                    "translation {direction:?} leaves the plane"
                ),
                other => panic!("want an in-plane translation, got {other:?}"),
            }
        }
        match s.weak_motions[2] {
            WeakMotion::Rotation {
                axis,
                through,
                pitch_m_per_rad,
            } => {
                assert!(axis.dot(&n).abs() > 1.0 - 1e-9, "axis {axis:?} vs normal");
                assert!((through - c0).norm() < 1e-9, "axis through {through:?}");
                assert!(pitch_m_per_rad.abs() < 1e-9);
            }
            other => panic!("want the rotation about the normal, got {other:?}"),
        }
    }

    fn marr_geom_basis(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let a = if n.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let e1 = n.cross(&a).normalize();
        (e1, n.cross(&e1))
    }

    /// A 120-degree band of a cylinder (r = 5 cm, axis along (0, 1, 1)/sqrt 2 through
    /// (0.1, 0, 0.2)): exactly two zero eigenvalues, the translation along the axis and the
    /// rotation about it; the others well away from zero.
    #[test]
    fn cylinder_leaves_its_axis_rotation_and_translation() {
        let axis = Vector3::new(0.0, 1.0, 1.0).normalize();
        let a0 = Point3::new(0.1, 0.0, 0.2);
        let r = 0.05;
        let (e1, e2) = marr_geom_basis(&axis);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (mut pts, mut nrm) = (Vec::new(), Vec::new());
        for _ in 0..3000 {
            let phi: f64 = rng.random_range(-1.05..1.05);
            let s: f64 = rng.random_range(-0.1..0.1);
            let radial = e1 * phi.cos() + e2 * phi.sin();
            pts.push(a0 + axis * s + radial * r);
            nrm.push(radial);
        }
        let s = analyse_stability(&pts, &nrm, None, 1e-2).unwrap().unwrap();
        let l = s.eigenvalues;
        assert!(l[0] < 1e-13 && l[1] < 1e-13, "two zero eigenvalues: {l:?}");
        assert!(l[2] > 0.02, "the third is not weak: {l:?}");
        assert!(in_weak_span(&s, &translation_twist(&axis), 1e-9));
        assert!(in_weak_span(&s, &rotation_twist(&s, &axis, &a0), 1e-9));
        assert_eq!(s.weak_motions.len(), 2, "{:?}", s.weak_motions);
        match s.weak_motions[0] {
            WeakMotion::Translation { direction } => {
                assert!(direction.dot(&axis).abs() > 1.0 - 1e-9, "{direction:?}")
            }
            other => panic!("want the axis translation first, got {other:?}"),
        }
        match s.weak_motions[1] {
            WeakMotion::Rotation {
                axis: ax, through, ..
            } => {
                assert!(ax.dot(&axis).abs() > 1.0 - 1e-9, "{ax:?}");
                // `through` lies on the cylinder's axis.
                let off = (through - a0) - axis * axis.dot(&(through - a0));
                assert!(
                    off.norm() < 1e-9,
                    "axis point {through:?} is {} m off",
                    off.norm()
                );
            }
            other => panic!("want the rotation about the axis, got {other:?}"),
        }
        assert!(s.describe_weak().contains("translation along"));
    }

    /// A 60-degree cap of a sphere (r = 8 cm, centre (0, 0, 0.5)): the three rotations
    /// about the centre are free, every reported axis passes through the centre; the
    /// translations are constrained.
    #[test]
    fn sphere_leaves_the_rotations_about_its_centre() {
        let c = Point3::new(0.0, 0.0, 0.5);
        let r = 0.08;
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let (mut pts, mut nrm) = (Vec::new(), Vec::new());
        for _ in 0..3000 {
            let ct: f64 = rng.random_range(0.5..1.0);
            let st = (1.0 - ct * ct).sqrt();
            let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let u = Vector3::new(st * phi.cos(), st * phi.sin(), -ct);
            pts.push(c + u * r);
            nrm.push(u);
        }
        let s = analyse_stability(&pts, &nrm, None, 1e-2).unwrap().unwrap();
        let l = s.eigenvalues;
        assert!(l[0] < 1e-13 && l[1] < 1e-13 && l[2] < 1e-13, "{l:?}");
        assert!(l[3] > 0.02, "translations are constrained: {l:?}");
        for ax in [Vector3::x(), Vector3::y(), Vector3::z()] {
            assert!(
                in_weak_span(&s, &rotation_twist(&s, &ax, &c), 1e-9),
                "{ax:?}"
            );
        }
        assert_eq!(s.weak_motions.len(), 3);
        for m in &s.weak_motions {
            let WeakMotion::Rotation { axis, through, .. } = m else {
                panic!("sphere: want rotations, got {m:?}")
            };
            let off = (through - c) - axis.into_inner() * axis.dot(&(through - c));
            assert!(
                off.norm() < 1e-9,
                "{m:?} misses the centre by {} m",
                off.norm()
            );
        }
    }

    /// A generic curved, non-symmetric patch (the ICP tests' surface) pins every motion:
    /// condition well above the default threshold, nothing flagged; weights of zero and
    /// NaN pairs are ignored; signs of normals do not matter.
    #[test]
    fn generic_shape_is_well_constrained() {
        let h = |x: f64, y: f64| {
            0.02 * (x / 0.03).sin() * (y / 0.05).cos() + 3.0 * x * x * y + 0.5 * y * y
        };
        let (mut pts, mut nrm) = (Vec::new(), Vec::new());
        for i in 0..40 {
            for j in 0..40 {
                let (x, y) = (i as f64 * 0.0025, j as f64 * 0.0025);
                let e = 1e-6;
                let dx = (h(x + e, y) - h(x - e, y)) / (2.0 * e);
                let dy = (h(x, y + e) - h(x, y - e)) / (2.0 * e);
                pts.push(Point3::new(x, y, h(x, y)));
                let n = Vector3::new(-dx, -dy, 1.0).normalize();
                nrm.push(if (i + j) % 2 == 0 { n } else { -n });
            }
        }
        let s = analyse_stability(&pts, &nrm, None, DEFAULT_WEAK_CONSTRAINT_CONDITION)
            .unwrap()
            .unwrap();
        // Measured 0.0117: ten times the default threshold.
        assert!(
            !s.weakly_constrained && s.condition > 0.01,
            "condition {} (want > 0.01)",
            s.condition
        );
        assert!(s.weak_motions.is_empty());
        // Extra pairs with zero weight or NaN change nothing.
        let mut p2 = pts.clone();
        let mut n2 = nrm.clone();
        let mut w = vec![1.0; pts.len()];
        p2.push(Point3::new(5.0, 5.0, 5.0));
        n2.push(Vector3::x());
        w.push(0.0);
        p2.push(Point3::new(f64::NAN, 0.0, 0.0));
        n2.push(Vector3::x());
        w.push(1.0);
        let s2 = analyse_stability(&p2, &n2, Some(&w), DEFAULT_WEAK_CONSTRAINT_CONDITION)
            .unwrap()
            .unwrap();
        assert_eq!(s2.pairs, pts.len());
        for k in 0..6 {
            assert!((s.eigenvalues[k] - s2.eigenvalues[k]).abs() < 1e-12);
        }
    }

    #[test]
    fn bad_inputs_are_typed_errors_or_none() {
        let p = vec![Point3::origin(); 3];
        let n = vec![Vector3::z(); 2];
        assert!(matches!(
            analyse_stability(&p, &n, None, 0.01),
            Err(RegisterError::InvalidParameter {
                name: "normals",
                ..
            })
        ));
        let n = vec![Vector3::z(); 3];
        assert!(matches!(
            analyse_stability(&p, &n, None, 2.0),
            Err(RegisterError::InvalidParameter { .. })
        ));
        assert!(matches!(
            analyse_stability(&p, &n, None, f64::NAN),
            Err(RegisterError::InvalidParameter { .. })
        ));
        // Too few pairs, and coincident points.
        assert_eq!(analyse_stability(&p, &n, None, 0.01).unwrap(), None);
        let p = vec![Point3::new(1.0, 2.0, 3.0); 10];
        let n = vec![Vector3::z(); 10];
        assert_eq!(analyse_stability(&p, &n, None, 0.01).unwrap(), None);
    }
}
