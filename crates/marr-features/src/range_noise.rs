//! Range noise of an organised range image from second differences along its rows and
//! columns ([`estimate_range_noise`]).
//!
//! Used by segmentation (noise-scaled thresholds, tau) and by surface fitting (whether a
//! tolerance is below the noise). Written by hand: a robust (median) statistic over pixel
//! triples, no crate does this.

use marr_geom::{RangeImage, SensorModel};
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
    let t_of = |i: usize| -> f64 {
        let p = img.points[i];
        if ortho {
            p.z
        } else {
            p.coords.norm()
        }
    };
    // The jump gate never cuts into the noise itself: at least 8 robust sigmas of the
    // first differences (a relative gate alone truncates the noise of close, noisy scans:
    // 1 mm noise at 0.15 m range against a 1.5 mm gate measured 0.56 mm).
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
    let gate_abs = if d1.len() >= 100 {
        let k = d1.len() / 2;
        8.0 * 1.4826 * *d1.select_nth_unstable_by(k, f64::total_cmp).1
    } else {
        0.0
    };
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
    let ortho = matches!(img.sensor, SensorModel::Orthographic { .. });
    let t_of = |i: usize| -> f64 {
        let p = img.points[i];
        if ortho {
            p.z
        } else {
            p.coords.norm()
        }
    };
    let ok = |i: usize| img.valid[i] && t_of(i).is_finite();
    let mut d1: Vec<f64> = (0..h)
        .into_par_iter()
        .flat_map_iter(|r| {
            (0..w.saturating_sub(1)).filter_map(move |c| {
                let i = r * w + c;
                (ok(i) && ok(i + 1)).then(|| (t_of(i + 1) - t_of(i)).abs())
            })
        })
        .collect();
    if d1.len() < 100 {
        return None;
    }
    let k = d1.len() / 2;
    let gate_abs = 8.0 * 1.4826 * *d1.select_nth_unstable_by(k, f64::total_cmp).1;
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
