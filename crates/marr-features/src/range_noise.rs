//! Range noise of an organised range image from second differences along its rows and
//! columns ([`estimate_range_noise`]).
//!
//! Used by segmentation (noise-scaled thresholds, tau) and by surface fitting (whether a
//! tolerance is below the noise). Written by hand: a robust (median) statistic over pixel
//! triples, no crate does this.

use marr_geom::{Point3, RangeImage, SensorModel};
use nalgebra::Vector3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Range noise and pixel footprint of an image ([`estimate_range_noise`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RangeNoise {
    /// Robust standard deviation of the range noise along the rays (metres).
    pub sigma_m: f64,
    /// Median distance between 4-neighbour points across the rays (metres).
    pub spacing_m: f64,
}

impl RangeNoise {
    /// `sigma / spacing^2` (1/m): the scale of the curvature noise of a fixed-window fit.
    pub fn curvature_scale(&self) -> f64 {
        self.sigma_m / (self.spacing_m * self.spacing_m)
    }
}

/// The ray parameter of pixel `i`: `z` for an orthographic image, the range `|p|`
/// otherwise.
fn ray_parameter(img: &RangeImage) -> impl Fn(usize) -> f64 + Sync + '_ {
    let ortho = matches!(img.sensor, SensorModel::Orthographic { .. });
    move |i: usize| {
        let p = img.points[i];
        if ortho {
            p.z
        } else {
            p.coords.norm()
        }
    }
}

/// The depth-jump gate that never cuts into the noise itself: 8 robust sigmas
/// (`1.4826 median`) of the first differences of `t` between horizontal neighbours. A
/// relative gate alone truncates the noise of close, noisy scans: 1 mm noise at 0.15 m
/// range against a 1.5 mm gate measured 0.56 mm. `None` with fewer than 100 pairs.
fn first_difference_gate(img: &RangeImage, t_of: &(impl Fn(usize) -> f64 + Sync)) -> Option<f64> {
    let (w, h) = (img.width, img.height);
    let mut d1: Vec<f64> = (0..h)
        .into_par_iter()
        .flat_map_iter(|r| {
            (0..w.saturating_sub(1)).filter_map(move |c| {
                let i = r * w + c;
                (img.valid[i] && img.valid[i + 1]).then(|| (t_of(i + 1) - t_of(i)).abs())
            })
        })
        .filter(|d| d.is_finite())
        .collect();
    if d1.len() < 100 {
        return None;
    }
    let k = d1.len() / 2;
    Some(8.0 * 1.4826 * *d1.select_nth_unstable_by(k, f64::total_cmp).1)
}

/// Range noise from second differences of the ray parameter `t` along rows and columns
/// (`t[i-1] - 2 t[i] + t[i+1]` is zero on a plane seen by an orthographic sensor and nearly
/// so under perspective, and has standard deviation `sqrt(6) sigma` for white noise):
/// `sigma = 1.4826 median |d2| / sqrt(6)`, the median discounting creases; triples across
/// a depth jump (`|dt| > depth_jump_rel t`) or with an invalid pixel are skipped. The
/// footprint is the median distance across the ray between horizontal neighbours. `None`
/// with fewer than 100 triples.
pub fn estimate_range_noise(img: &RangeImage, depth_jump_rel: f64) -> Option<RangeNoise> {
    let (w, h) = (img.width, img.height);
    let ortho = matches!(img.sensor, SensorModel::Orthographic { .. });
    let t_of = ray_parameter(img);
    let gate_abs = first_difference_gate(img, &t_of).unwrap_or(0.0);
    let per_row: Vec<(Vec<f64>, Vec<f64>)> = (0..h)
        .into_par_iter()
        .map(|r| {
            let mut d2 = Vec::new();
            let mut sp = Vec::new();
            for c in 0..w {
                let i = r * w + c;
                if !img.valid[i] {
                    continue;
                }
                let ti = t_of(i);
                let jump = (depth_jump_rel * ti.abs()).max(gate_abs);
                let mut tri = |a: usize, b: usize| {
                    if img.valid[a] && img.valid[b] {
                        let (ta, tb) = (t_of(a), t_of(b));
                        if (ta - ti).abs() <= jump && (tb - ti).abs() <= jump {
                            d2.push((ta - 2.0 * ti + tb).abs());
                        }
                    }
                };
                if c > 0 && c + 1 < w {
                    tri(i - 1, i + 1);
                }
                if r > 0 && r + 1 < h {
                    tri(i - w, i + w);
                }
                if c + 1 < w && img.valid[i + 1] {
                    let (p, q) = (img.points[i], img.points[i + 1]);
                    let d = q - p;
                    let ray = if ortho {
                        Vector3::z()
                    } else {
                        p.coords.try_normalize(1e-300).unwrap_or(Vector3::z())
                    };
                    if (t_of(i + 1) - ti).abs() <= jump {
                        sp.push((d - ray * d.dot(&ray)).norm());
                    }
                }
            }
            (d2, sp)
        })
        .collect();
    let (mut d2, mut sp): (Vec<f64>, Vec<f64>) = (Vec::new(), Vec::new());
    for (a, b) in per_row {
        d2.extend(a);
        sp.extend(b);
    }
    if d2.len() < 100 || sp.is_empty() {
        return None;
    }
    let med = |v: &mut Vec<f64>| {
        let k = v.len() / 2;
        *v.select_nth_unstable_by(k, f64::total_cmp).1
    };
    let sigma_m = 1.4826 * med(&mut d2) / 6f64.sqrt();
    let spacing_m = med(&mut sp);
    (sigma_m.is_finite() && spacing_m > 0.0 && spacing_m.is_finite())
        .then_some(RangeNoise { sigma_m, spacing_m })
}

/// Range noise (metres, robust standard deviation along the rays) from fourth differences
/// `t[i-2] - 4 t[i-1] + 6 t[i] - 4 t[i+1] + t[i+2]` along rows and columns, which vanish
/// on any cubic run of ranges, so the curvature of a smooth surface is not mistaken for
/// noise (the second differences of [`estimate_range_noise`] see a sphere or saddle's
/// `k h^2`): `sigma = 1.4826 median |d4| / sqrt(70)`. Runs with an invalid pixel or a step
/// over `max(depth_jump_rel t, 8 sigma_1)` between neighbours are skipped (`sigma_1` the
/// robust scale of the first differences). `None` with fewer than 100 runs.
pub fn estimate_detrended_noise(img: &RangeImage, depth_jump_rel: f64) -> Option<f64> {
    let (w, h) = (img.width, img.height);
    if img.points.len() != w * h || img.valid.len() != w * h {
        return None;
    }
    let t_of = ray_parameter(img);
    let ok = |i: usize| img.valid[i] && t_of(i).is_finite();
    let gate_abs = first_difference_gate(img, &t_of)?;
    let run = |idx: [usize; 5]| -> Option<f64> {
        let mut t = [0.0; 5];
        for (s, &i) in t.iter_mut().zip(&idx) {
            if !ok(i) {
                return None;
            }
            *s = t_of(i);
        }
        let jump = (depth_jump_rel * t[2].abs()).max(gate_abs);
        if t.windows(2).any(|p| (p[1] - p[0]).abs() > jump) {
            return None;
        }
        Some((t[0] - 4.0 * t[1] + 6.0 * t[2] - 4.0 * t[3] + t[4]).abs())
    };
    let mut d4: Vec<f64> = (0..h)
        .into_par_iter()
        .flat_map_iter(|r| {
            (0..w).flat_map(move |c| {
                let i = r * w + c;
                let row = (c >= 2 && c + 2 < w).then(|| run([i - 2, i - 1, i, i + 1, i + 2]));
                let col =
                    (r >= 2 && r + 2 < h).then(|| run([i - 2 * w, i - w, i, i + w, i + 2 * w]));
                [row.flatten(), col.flatten()].into_iter().flatten()
            })
        })
        .collect();
    if d4.len() < 100 {
        return None;
    }
    let k = d4.len() / 2;
    let sigma = 1.4826 * *d4.select_nth_unstable_by(k, f64::total_cmp).1 / 70f64.sqrt();
    sigma.is_finite().then_some(sigma)
}

/// Noise of an unorganised cloud sampling a smooth surface (metres, robust standard
/// deviation along the surface normal): `1.4826 median |r|` over the standardised local
/// residuals `r` of [`cloud_noise_residuals`]. `None` with fewer than `k + 1` finite points
/// or fewer than 100 usable fits.
pub fn estimate_cloud_noise(points: &[Point3<f64>], k: usize) -> Option<f64> {
    let mut r: Vec<f64> = cloud_noise_residuals(points, k)
        .into_iter()
        .filter(|x| x.is_finite())
        .collect();
    if r.len() < 100 {
        return None;
    }
    let m = r.len() / 2;
    Some(1.4826 * *r.select_nth_unstable_by(m, f64::total_cmp).1)
}

/// Per point of `points`, its standardised prediction error from the surface of its
/// neighbours (metres; NaN where it cannot be computed): a quadric
/// `z = a + b x + c y + d x^2 + e x y + f y^2` is fitted by least squares to the point's
/// `k` nearest neighbours (without it) in their PCA frame, and the point's residual `z - f`
/// is divided by `sqrt(1 + a^T (A^T A)^-1 a)` (`a` the point's monomials, `A` the
/// neighbours'), so that under noise of standard deviation `sigma` along the normal it has
/// standard deviation `sigma`. The quadric keeps the surface's curvature out of it.
pub fn cloud_noise_residuals(points: &[Point3<f64>], k: usize) -> Vec<f64> {
    use marr_geom::neighbors::KdIndex;
    let k = k.max(8);
    let finite = |p: &Point3<f64>| p.coords.iter().all(|x| x.is_finite());
    let n_finite = points.iter().filter(|p| finite(p)).count();
    if n_finite <= k {
        return vec![f64::NAN; points.len()];
    }
    let Ok(index) = KdIndex::build(points) else {
        return vec![f64::NAN; points.len()];
    };
    points
        .par_iter()
        .enumerate()
        .map(|(i, q)| {
            if !finite(q) {
                return f64::NAN;
            }
            let nb: Vec<Point3<f64>> = index
                .knn(q, k + 1)
                .into_iter()
                .filter(|n| n.index != i)
                .take(k)
                .map(|n| points[n.index])
                .collect();
            if nb.len() < k {
                return f64::NAN;
            }
            let c = nb.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / nb.len() as f64;
            let mut cov = nalgebra::Matrix3::zeros();
            for p in &nb {
                let d = p.coords - c;
                cov += d * d.transpose();
            }
            let e = crate::eigen::symmetric_eigen3(&cov);
            let n = e.vectors[0];
            let t1 = e.vectors[2];
            let t2 = n.cross(&t1);
            let row = |d: Vector3<f64>| {
                let (x, y) = (d.dot(&t1), d.dot(&t2));
                (
                    nalgebra::Vector6::new(1.0, x, y, x * x, x * y, y * y),
                    d.dot(&n),
                )
            };
            let mut ata = nalgebra::Matrix6::<f64>::zeros();
            let mut atb = nalgebra::Vector6::<f64>::zeros();
            for p in &nb {
                let (a, z) = row(p.coords - c);
                ata += a * a.transpose();
                atb += a * z;
            }
            let Some(chol) = ata.cholesky() else {
                return f64::NAN;
            };
            let coef = chol.solve(&atb);
            let (a, z) = row(q.coords - c);
            let lev = a.dot(&chol.solve(&a));
            let r = (z - a.dot(&coef)) / (1.0 + lev).sqrt();
            if r.is_finite() {
                r.abs()
            } else {
                f64::NAN
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use marr_geom::{Point3, RangeImage};

    /// An orthographic `n x n` image of `z = f(x, y)` plus seeded Gaussian noise `sigma`.
    fn image(n: usize, sigma: f64, f: impl Fn(f64, f64) -> f64) -> RangeImage {
        let mut img = RangeImage::new(
            n,
            n,
            SensorModel::Orthographic {
                x0: 0.0,
                y0: 0.0,
                dx: 1e-3,
                dy: 1e-3,
            },
        );
        let mut state = 7u64;
        let mut gauss = || {
            // Box-Muller over a 64-bit LCG.
            let mut u = || {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let (a, b) = (u(), u());
            (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
        };
        for r in 0..n {
            for c in 0..n {
                let (x, y) = (c as f64 * 1e-3, r as f64 * 1e-3);
                img.points[r * n + c] = Point3::new(x, y, 0.5 + f(x, y) + sigma * gauss());
                img.valid[r * n + c] = true;
            }
        }
        img
    }

    #[test]
    fn cloud_noise_by_local_quadrics() {
        // Curvature 4 /m, slopes at most 0.2: the noise along z is the noise along the
        // normal to 2 %.
        let saddle = |x: f64, y: f64| 2.0 * ((x - 0.05).powi(2) - (y - 0.05).powi(2));
        let pts = |sigma: f64| -> Vec<Point3<f64>> {
            let img = image(100, sigma, saddle);
            // Unorganised: a fixed shuffle of the pixels.
            let mut v: Vec<Point3<f64>> = img.points.clone();
            let n = v.len();
            for i in 0..n {
                v.swap(i, (i * 7919 + 13) % n);
            }
            v
        };
        let exact = estimate_cloud_noise(&pts(0.0), 24).expect("enough points");
        assert!(exact < 1e-7, "exact saddle: {exact:.3e} m");
        let s = estimate_cloud_noise(&pts(2e-4), 24).expect("enough points");
        assert!(
            (s - 2e-4).abs() < 0.15 * 2e-4,
            "0.2 mm noise measured as {:.4} mm (15 %)",
            s * 1e3
        );
        assert!(estimate_cloud_noise(&pts(0.0)[..10], 24).is_none());
    }

    #[test]
    fn fourth_differences_ignore_curvature_and_measure_noise() {
        // A saddle of curvature 20 /m at 1 mm pixels: second differences see 20e-6 m.
        let saddle = |x: f64, y: f64| 10.0 * ((x - 0.05).powi(2) - (y - 0.05).powi(2));
        let exact = image(100, 0.0, saddle);
        let d4 = estimate_detrended_noise(&exact, 0.01).expect("enough runs");
        let d2 = estimate_range_noise(&exact, 0.01)
            .expect("enough triples")
            .sigma_m;
        assert!(
            d4 < 1e-9,
            "exact saddle: fourth-difference sigma {d4:.3e} m, want ~0"
        );
        assert!(
            d2 > 5e-6,
            "second differences see the curvature: {d2:.3e} m"
        );
        let noisy = image(100, 2e-4, saddle);
        let s = estimate_detrended_noise(&noisy, 0.01).expect("enough runs");
        assert!(
            (s - 2e-4).abs() < 0.1 * 2e-4,
            "0.2 mm noise measured as {:.4} mm (10 %)",
            s * 1e3
        );
    }
}
