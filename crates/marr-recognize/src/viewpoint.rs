//! Viewpoint signatures of a view: what the shape spectrum leaves out.
//!
//! The spectrum is invariant to the viewpoint's roll *and* blind to much of the viewpoint
//! itself: a machined part's views that show one, two or three faces have nearly the same
//! spectrum (all planar). Seed 001 verifies the few views the spectra retrieve; the views of
//! the right object that it retrieves are then often from the wrong side, and no coarse
//! pose from them converges (measured on the built-in parts: in 4 of the 10 wrong answers
//! the right object's best candidate scored under 0.7 while its true pose scored 1.0).
//!
//! Two cheap descriptors of the patches' Gauss map *in the frame of the line of sight*
//! (axis `a` = the direction from the sensor to the view's centroid) fill the gap:
//!
//! - the **polar histogram**: the area of the patches by the angle between their normal and
//!   the line of sight ([`POLAR_BINS`] bins over 0-90 degrees). It is invariant to the roll
//!   about the line of sight and separates views that see a face head-on from views that
//!   see two or three faces obliquely; retrieval ranks the views of the chosen clusters by
//!   it together with the moment distance;
//! - the **roll alignment**: the rolls about the line of sight that best superpose the
//!   query's patch normals and patch layout (centroid offsets across the line of sight) on
//!   the view's: both are splatted, area-weighted and smoothed by a Gaussian kernel
//!   ([`ROLL_KERNEL_RAD`]), on grids over (polar angle or radius, azimuth), whose circular
//!   correlation along the azimuth is evaluated every 5 degrees. The best rolls seed coarse
//!   poses; the best correlation, normalised, is a roll-invariant viewpoint similarity
//!   ([`ViewSignature::similarity`]) that ranks views for verification.
//!
//! Written by hand: a 1-D correlation over a few dozen patches needs no crate.

use marr_geom::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use marr_represent::cosmos::CosmosView;
use nalgebra::Rotation3;
use std::f64::consts::{FRAC_PI_2, TAU};

/// Bins of the polar histogram (10 degrees each).
pub const POLAR_BINS: usize = 9;

/// Width (standard deviation) of the Gaussian kernel of the roll alignment (radians; 12
/// degrees, about half the spacing of a 320-view sphere).
pub const ROLL_KERNEL_RAD: f64 = 0.21;

/// Azimuth bins of the Gauss-map grids (5 degrees each): the roll resolution.
const AZIMUTH_BINS: usize = 72;

/// Polar rows of the normal grid (10 degrees each, over 0-90 degrees).
const NORMAL_ROWS: usize = 9;

/// Radial rows of the layout grid (0.05 of the view's extent each, over 0-0.5).
const LAYOUT_ROWS: usize = 10;

/// Radial width of a layout row as a fraction of the extent; the layout kernel is this
/// wide radially and `ROLL_KERNEL_RAD` wide in arc length (in units of this width).
const LAYOUT_ROW: f64 = 0.05;

/// Patches (largest first) placed on the grids: the small ones carry little weight.
const MAX_PATCHES: usize = 24;

/// A view's viewpoint signature (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct ViewSignature {
    /// Area fraction of the patches by the angle of their normal to the line of sight.
    pub polar: [f64; POLAR_BINS],
    /// The line-of-sight frame: columns `e1`, `e2`, `a` (sensor frame).
    pub frame: Matrix3<f64>,
    /// The view's centroid (sensor frame, metres).
    pub centroid: Point3<f64>,
    /// Kernel-smoothed, area-weighted grids over (row, azimuth): the patch normals by polar
    /// angle, then the patch centroids' offsets across the line of sight by radius.
    grid: Vec<f64>,
    /// The grid's correlation with itself (normalises [`ViewSignature::similarity`]).
    self_correlation: f64,
}

/// Adds weight `w` at (`row_pos` rows into `rows`, azimuth `phi`) to the rows `rows` of
/// `grid`, spread by a Gaussian of `row_sigma` rows and `phi_sigma` radians.
fn splat(
    grid: &mut [f64],
    rows: std::ops::Range<usize>,
    row_pos: f64,
    row_sigma: f64,
    phi: f64,
    phi_sigma: f64,
    w: f64,
) {
    let first = rows.start;
    let row_w: Vec<f64> = (0..rows.len())
        .map(|r| {
            let d = (r as f64 + 0.5 - row_pos) / row_sigma;
            (-0.5 * d * d).exp()
        })
        .collect();
    let rs: f64 = row_w.iter().sum();
    let phi_w: Vec<f64> = (0..AZIMUTH_BINS)
        .map(|j| {
            let c = TAU * (j as f64 + 0.5) / AZIMUTH_BINS as f64;
            let d = wrap(c - phi) / phi_sigma;
            (-0.5 * d * d).exp()
        })
        .collect();
    let ps: f64 = phi_w.iter().sum();
    if !(rs > 0.0 && ps > 0.0) {
        return;
    }
    for (r, rw) in row_w.iter().enumerate() {
        let base = (first + r) * AZIMUTH_BINS;
        for (j, pw) in phi_w.iter().enumerate() {
            grid[base + j] += w * rw / rs * pw / ps;
        }
    }
}

/// The line-of-sight frame of `axis` (columns `e1`, `e2`, `axis`), deterministic.
fn frame_of(axis: &Vector3<f64>) -> Option<Matrix3<f64>> {
    let a = axis.try_normalize(1e-12)?;
    let helper = if a.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = (helper - a * helper.dot(&a)).try_normalize(1e-12)?;
    let e2 = a.cross(&e1);
    Some(Matrix3::from_columns(&[e1, e2, a]))
}

impl ViewSignature {
    /// The signature of `view`, whose line of sight is `axis` (sensor frame; `z` for an
    /// orthographic view). `None` when the view has no patch with area or the axis is zero.
    pub fn new(view: &CosmosView, axis: &Vector3<f64>) -> Option<Self> {
        let frame = frame_of(axis)?;
        let a = frame.column(2).into_owned();
        let (e1, e2) = (frame.column(0).into_owned(), frame.column(1).into_owned());
        let total: f64 = view.patches.iter().map(|p| p.area_m2.max(0.0)).sum();
        if !(total > 0.0 && total.is_finite()) {
            return None;
        }
        let c = Vector3::from(view.centroid);
        let ext = view.extent_m.max(1e-12);
        let mut polar = [0.0; POLAR_BINS];
        let mut grid = vec![0.0; (NORMAL_ROWS + LAYOUT_ROWS) * AZIMUTH_BINS];
        let row_rad = FRAC_PI_2 / NORMAL_ROWS as f64;
        for (k, p) in view.patches.iter().enumerate() {
            let w = p.area_m2.max(0.0) / total;
            let n = Vector3::from(p.normal);
            if !(w > 0.0 && n.iter().all(|v| v.is_finite())) {
                continue;
            }
            // Normals face the sensor: along -a.
            let theta = (-n.dot(&a)).clamp(-1.0, 1.0).acos().min(FRAC_PI_2);
            let bin = ((theta / FRAC_PI_2) * POLAR_BINS as f64) as usize;
            polar[bin.min(POLAR_BINS - 1)] += w;
            if k >= MAX_PATCHES {
                continue;
            }
            // The azimuth of a normal matters as much as it leans off the line of sight.
            splat(
                &mut grid,
                0..NORMAL_ROWS,
                theta / row_rad,
                ROLL_KERNEL_RAD / row_rad,
                n.dot(&e2).atan2(n.dot(&e1)),
                ROLL_KERNEL_RAD / theta.sin().max(0.05),
                w,
            );
            let d = Vector3::from(p.centroid) - c;
            let (x, y) = (d.dot(&e1), d.dot(&e2));
            let r = x.hypot(y) / ext;
            if r.is_finite() {
                let rr = r / LAYOUT_ROW;
                splat(
                    &mut grid,
                    NORMAL_ROWS..NORMAL_ROWS + LAYOUT_ROWS,
                    rr,
                    ROLL_KERNEL_RAD / row_rad,
                    y.atan2(x),
                    ROLL_KERNEL_RAD / row_rad / rr.max(0.05),
                    w,
                );
            }
        }
        let mut sig = Self {
            polar,
            frame,
            centroid: Point3::from(c),
            grid,
            self_correlation: 0.0,
        };
        sig.self_correlation = sig.correlation_at(&sig, 0);
        Some(sig)
    }

    /// Distance between two polar histograms: half the L1 distance, in `[0, 1]`.
    pub fn polar_distance(&self, other: &Self) -> f64 {
        0.5 * self
            .polar
            .iter()
            .zip(&other.polar)
            .map(|(a, b)| (a - b).abs())
            .sum::<f64>()
    }

    /// Correlation of the grids with `view`'s turned by `shift` azimuth bins.
    fn correlation_at(&self, view: &Self, shift: usize) -> f64 {
        let mut s = 0.0;
        for (q, v) in self
            .grid
            .chunks_exact(AZIMUTH_BINS)
            .zip(view.grid.chunks_exact(AZIMUTH_BINS))
        {
            // q[j] against v[j - shift].
            let (v_head, v_tail) = v.split_at(AZIMUTH_BINS - shift);
            s += q[..shift]
                .iter()
                .zip(v_tail)
                .chain(q[shift..].iter().zip(v_head))
                .map(|(a, b)| a * b)
                .sum::<f64>();
        }
        s
    }

    /// The correlation at every roll step.
    fn correlation(&self, view: &Self) -> Vec<f64> {
        (0..AZIMUTH_BINS)
            .map(|k| self.correlation_at(view, k))
            .collect()
    }

    /// Roll-invariant similarity of two signatures in `[0, 1]`: the best roll's correlation
    /// normalised by the two self-correlations.
    pub fn similarity(&self, view: &Self) -> f64 {
        let best = self.correlation(view).into_iter().fold(0.0, f64::max);
        let d = (self.self_correlation * view.self_correlation).sqrt();
        if d > 0.0 {
            (best / d).clamp(0.0, 1.0)
        } else {
            0.0
        }
    }

    /// Up to `n` rolls (radians) about the line of sight that superpose `view`'s patches on
    /// this signature's (the query's) best, best first: local maxima of the correlation at
    /// least 30 degrees apart and at least half the best.
    pub fn best_rolls(&self, view: &Self, n: usize) -> Vec<f64> {
        let vals = self.correlation(view);
        let best = vals.iter().cloned().fold(0.0, f64::max);
        if best.is_nan() || best <= 0.0 {
            return Vec::new();
        }
        let steps = AZIMUTH_BINS;
        let mut peaks: Vec<(f64, usize)> = (0..steps)
            .filter(|&k| {
                let (l, r) = (vals[(k + steps - 1) % steps], vals[(k + 1) % steps]);
                vals[k] >= l && vals[k] >= r && vals[k] >= 0.5 * best
            })
            .map(|k| (vals[k], k))
            .collect();
        peaks.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        let mut out: Vec<f64> = Vec::new();
        for (_, k) in peaks {
            let psi = TAU * k as f64 / steps as f64;
            if out
                .iter()
                .all(|&o| wrap(o - psi).abs() >= 30f64.to_radians())
            {
                out.push(psi);
            }
            if out.len() >= n {
                break;
            }
        }
        out
    }

    /// The motion taking `view`'s sensor frame into this signature's (the query's) with
    /// `view`'s line of sight onto the query's, turned by `roll` about it, `view`'s centroid
    /// onto the query's (`query_sensor_from_view_sensor`, as [`crate::pose`]).
    pub fn rolled(&self, view: &Self, roll: f64) -> Isometry3<f64> {
        let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), roll);
        let r = self.frame * rz.matrix() * view.frame.transpose();
        let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
        let t = self.centroid.coords - q * view.centroid.coords;
        Isometry3::from_parts(Translation3::from(t), q)
    }
}

/// `x` wrapped into `(-π, π]`.
fn wrap(x: f64) -> f64 {
    let y = x.rem_euclid(TAU);
    if y > std::f64::consts::PI {
        y - TAU
    } else {
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use marr_represent::cosmos::Patch;

    fn patch(n: Vector3<f64>, c: Point3<f64>, area: f64) -> Patch {
        let n = n.normalize();
        Patch {
            id: 1,
            pixels: 100,
            area_m2: area,
            shape_index: 2.0,
            shape_index_range: [2.0, 2.0],
            curvedness: 0.0,
            normal: [n.x, n.y, n.z],
            centroid: [c.x, c.y, c.z],
        }
    }

    fn view(patches: Vec<Patch>) -> CosmosView {
        let total: f64 = patches.iter().map(|p| p.area_m2).sum();
        let mut c = Vector3::zeros();
        for p in &patches {
            c += Vector3::from(p.centroid) * p.area_m2 / total;
        }
        CosmosView {
            decimation: 1.0,
            labelled_pixels: 1000,
            visible_area_m2: total,
            extent_m: 0.1,
            centroid: [c.x, c.y, c.z],
            principal_axes: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            principal_variances: [1.0, 1.0, 1.0],
            planar_threshold: 1.0,
            planar_rule: marr_represent::cosmos::PlanarRule::Extent,
            noise: None,
            planar_fraction: 1.0,
            spectrum: Vec::new(),
            moments: [0.0; 10],
            patches,
            adjacency: Vec::new(),
            depth_step_rel: 0.02,
        }
    }

    /// Three faces of a box corner seen obliquely, in a view frame, and the same view rolled
    /// by a known angle about its line of sight: the alignment finds the roll and `rolled`
    /// maps the view's patches onto the query's.
    #[test]
    fn alignment_recovers_a_known_roll() {
        let v = view(vec![
            patch(
                Vector3::new(0.6, 0.1, -1.0),
                Point3::new(0.03, 0.0, 0.5),
                3.0,
            ),
            patch(
                Vector3::new(-0.3, 0.7, -1.0),
                Point3::new(-0.01, 0.03, 0.5),
                2.0,
            ),
            patch(
                Vector3::new(-0.2, -0.8, -0.6),
                Point3::new(0.0, -0.03, 0.52),
                1.0,
            ),
        ]);
        let sv = ViewSignature::new(&v, &Vector3::from(v.centroid)).unwrap();
        for deg in [0.0f64, 40.0, 135.0, 250.0] {
            let axis = Vector3::from(v.centroid).normalize();
            let rot = UnitQuaternion::from_axis_angle(
                &nalgebra::Unit::new_normalize(axis),
                deg.to_radians(),
            );
            let motion = Isometry3::from_parts(Translation3::identity(), rot);
            let q = view(
                v.patches
                    .iter()
                    .map(|p| {
                        patch(
                            motion.rotation * Vector3::from(p.normal),
                            motion * Point3::from(p.centroid),
                            p.area_m2,
                        )
                    })
                    .collect(),
            );
            let sq = ViewSignature::new(&q, &Vector3::from(q.centroid)).unwrap();
            assert!(
                sq.polar_distance(&sv) < 1e-9,
                "polar histogram roll-invariant"
            );
            let rolls = sq.best_rolls(&sv, 3);
            let h = sq.rolled(&sv, rolls[0]);
            let (ang, _) = marr_geom::transform::pose_difference(&h, &motion);
            assert!(
                ang < 3f64.to_radians(),
                "{deg} deg: found off by {} deg",
                ang.to_degrees()
            );
        }
    }

    #[test]
    fn head_on_and_oblique_views_differ_in_polar_histogram() {
        let head_on = view(vec![patch(
            Vector3::new(0.0, 0.0, -1.0),
            Point3::new(0.0, 0.0, 0.5),
            1.0,
        )]);
        let oblique = view(vec![
            patch(
                Vector3::new(1.0, 0.0, -1.0),
                Point3::new(0.02, 0.0, 0.5),
                1.0,
            ),
            patch(
                Vector3::new(-1.0, 0.0, -1.0),
                Point3::new(-0.02, 0.0, 0.5),
                1.0,
            ),
        ]);
        let a = ViewSignature::new(&head_on, &Vector3::z()).unwrap();
        let b = ViewSignature::new(&oblique, &Vector3::z()).unwrap();
        assert!(a.polar_distance(&b) > 0.99);
        assert!(a.polar_distance(&a) < 1e-12);
    }
}
