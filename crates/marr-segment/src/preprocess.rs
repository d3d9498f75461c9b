//! Pre-processing of range images (seed 003, "Curvature Classification": spike noise
//! removal and boundary-preserving smoothing before curvature estimation), and the 5 x 5
//! plane-fit pixel normals of the growing conditions.
//!
//! Every pixel is treated as a point on its ray, `p = o + t d`: for a pinhole or scanner
//! model `o = 0`, `d = p / |p|` (a triangulation scanner's laser rays leave its origin); for
//! an orthographic model `o = (x, y, 0)`, `d = +z`. Both filters change only `t`.
//!
//! - **Spikes** ([`remove_spikes`]): a pixel is a spike when its range differs from the
//!   median of its valid 8-neighbours by more than the threshold **and** fewer than two of
//!   those neighbours lie within the threshold of it (so a step edge, where a pixel agrees
//!   with the neighbours on its own side, is kept). Spikes are made invalid.
//! - **Diffusion** ([`diffuse`]): Perona-Malik anisotropic diffusion of `t`,
//!   `t <- t + lambda sum_{4-nbrs} g(dt) dt` with the edge-stopping function
//!   `g(dt) = 1 / (1 + (dt / K)^2)`; neighbours across a depth jump
//!   (`|dt| > depth_jump_rel * t`) and invalid neighbours do not conduct. `lambda <= 0.25`
//!   keeps the explicit scheme stable.
//!
//! The diffused image feeds only the curvature estimate (seeds); surface fits and growing
//! use the spike-free raw points, so the smoothing never biases fitted radii.
//!
//! # Written by hand
//! Both filters (a few lines each; no crate does organised range images with rays).

use crate::SegmentError;
use marr_features::eigen::symmetric_eigen3;
use marr_geom::{RangeImage, SensorModel};
use nalgebra::{Matrix3, Point3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Parameters of [`preprocess`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PreprocessParams {
    /// Spike threshold: absolute part (metres).
    pub spike_threshold_m: f64,
    /// Spike threshold: part relative to the range (the threshold is the larger of the two).
    pub spike_threshold_rel: f64,
    /// Perona-Malik iterations (0 = no smoothing).
    pub diffusion_iterations: usize,
    /// Step size `lambda` (at most 0.25).
    pub diffusion_lambda: f64,
    /// Edge-stopping scale `K` of `g(dt) = 1 / (1 + (dt/K)^2)` (metres).
    pub diffusion_k_m: f64,
    /// Neighbours whose range differs by more than this fraction of the range are across a
    /// discontinuity and never exchange (also the window cut of [`pixel_normals`]).
    pub depth_jump_rel: f64,
}

impl Default for PreprocessParams {
    /// Seed 003 gives no values; these suit ABW-like images (0.5 mm noise at ~1 m, ~1 mm
    /// pixels): 3 mm spikes (6 sigma), 10 iterations with `K` = 1 mm, jumps over 1 %.
    fn default() -> Self {
        Self {
            spike_threshold_m: 3e-3,
            spike_threshold_rel: 0.0,
            diffusion_iterations: 10,
            diffusion_lambda: 0.2,
            diffusion_k_m: 1e-3,
            depth_jump_rel: 0.01,
        }
    }
}

impl PreprocessParams {
    /// Checks the ranges of every field.
    ///
    /// # Errors
    /// [`SegmentError::InvalidParameter`] naming the field.
    pub fn validate(&self) -> Result<(), SegmentError> {
        let bad = |name, reason: String| Err(SegmentError::InvalidParameter { name, reason });
        let nonneg = |x: f64| x.is_finite() && x >= 0.0;
        if !nonneg(self.spike_threshold_m) || !nonneg(self.spike_threshold_rel) {
            return bad("spike_threshold", format!("{self:?}"));
        }
        if !(self.diffusion_lambda > 0.0 && self.diffusion_lambda <= 0.25) {
            return bad(
                "diffusion_lambda",
                format!("must be in (0, 0.25], got {}", self.diffusion_lambda),
            );
        }
        if !(self.diffusion_k_m > 0.0 && self.diffusion_k_m.is_finite()) {
            return bad(
                "diffusion_k_m",
                format!("must be positive, got {}", self.diffusion_k_m),
            );
        }
        if !(self.depth_jump_rel > 0.0 && self.depth_jump_rel.is_finite()) {
            return bad(
                "depth_jump_rel",
                format!("must be positive, got {}", self.depth_jump_rel),
            );
        }
        Ok(())
    }
}

/// Ray of a pixel through its stored point: `(origin, unit direction, t)`.
fn ray_of(sensor: &SensorModel, p: &Point3<f64>) -> (Point3<f64>, Vector3<f64>, f64) {
    match sensor {
        SensorModel::Orthographic { .. } => (Point3::new(p.x, p.y, 0.0), Vector3::z(), p.z),
        _ => {
            let t = p.coords.norm();
            let d = if t > 0.0 { p.coords / t } else { Vector3::z() };
            (Point3::origin(), d, t)
        }
    }
}

/// Makes spike pixels invalid (module docs); returns the cleaned image and the spike count.
pub fn remove_spikes(img: &RangeImage, params: &PreprocessParams) -> (RangeImage, usize) {
    let (w, h) = (img.width, img.height);
    let t: Vec<f64> = img
        .points
        .iter()
        .zip(&img.valid)
        .map(|(p, &v)| {
            if v {
                ray_of(&img.sensor, p).2
            } else {
                f64::NAN
            }
        })
        .collect();
    let spikes: Vec<bool> = (0..w * h)
        .into_par_iter()
        .map(|i| {
            if !img.valid[i] || !t[i].is_finite() {
                return false;
            }
            let (r, c) = (i / w, i % w);
            let mut nb = [0.0f64; 8];
            let mut k = 0;
            for dr in -1i64..=1 {
                for dc in -1i64..=1 {
                    if dr == 0 && dc == 0 {
                        continue;
                    }
                    let (rr, cc) = (r as i64 + dr, c as i64 + dc);
                    if rr < 0 || cc < 0 || rr >= h as i64 || cc >= w as i64 {
                        continue;
                    }
                    let j = rr as usize * w + cc as usize;
                    if img.valid[j] && t[j].is_finite() {
                        nb[k] = t[j];
                        k += 1;
                    }
                }
            }
            if k < 3 {
                return false;
            }
            let thr = params
                .spike_threshold_m
                .max(params.spike_threshold_rel * t[i]);
            let s = &mut nb[..k];
            s.sort_by(f64::total_cmp);
            let med = s[k / 2];
            let agree = s.iter().filter(|&&v| (v - t[i]).abs() <= thr).count();
            (t[i] - med).abs() > thr && agree < 2
        })
        .collect();
    let mut out = img.clone();
    let mut n = 0;
    for (i, &s) in spikes.iter().enumerate() {
        if s {
            out.valid[i] = false;
            out.points[i] = Point3::new(f64::NAN, f64::NAN, f64::NAN);
            n += 1;
        }
    }
    (out, n)
}

/// Perona-Malik diffusion of the ranges (module docs).
pub fn diffuse(img: &RangeImage, params: &PreprocessParams) -> RangeImage {
    let (w, h) = (img.width, img.height);
    let rays: Vec<(Point3<f64>, Vector3<f64>, f64)> = img
        .points
        .iter()
        .zip(&img.valid)
        .map(|(p, &v)| {
            if v {
                ray_of(&img.sensor, p)
            } else {
                (Point3::origin(), Vector3::z(), f64::NAN)
            }
        })
        .collect();
    let mut t: Vec<f64> = rays.iter().map(|r| r.2).collect();
    let k2 = params.diffusion_k_m * params.diffusion_k_m;
    for _ in 0..params.diffusion_iterations {
        let prev = t.clone();
        t.par_iter_mut().enumerate().for_each(|(i, ti)| {
            let t0 = prev[i];
            if !img.valid[i] || !t0.is_finite() {
                return;
            }
            let (r, c) = (i / w, i % w);
            let jump = params.depth_jump_rel * t0.abs();
            let mut flux = 0.0;
            let mut add = |j: usize| {
                let tj = prev[j];
                if img.valid[j] && tj.is_finite() {
                    let d = tj - t0;
                    if d.abs() <= jump {
                        flux += d / (1.0 + d * d / k2);
                    }
                }
            };
            if r > 0 {
                add(i - w);
            }
            if r + 1 < h {
                add(i + w);
            }
            if c > 0 {
                add(i - 1);
            }
            if c + 1 < w {
                add(i + 1);
            }
            *ti = t0 + params.diffusion_lambda * flux;
        });
    }
    let mut out = img.clone();
    for i in 0..w * h {
        if img.valid[i] && t[i].is_finite() {
            let (o, d, _) = rays[i];
            out.points[i] = o + d * t[i];
        }
    }
    out
}

/// Result of [`preprocess`].
#[derive(Debug, Clone, PartialEq)]
pub struct Preprocessed {
    /// Input with spikes invalidated, other points untouched (used for fitting).
    pub cleaned: RangeImage,
    /// `cleaned` after anisotropic diffusion (used for curvature).
    pub smoothed: RangeImage,
    /// Number of spike pixels removed.
    pub spikes_removed: usize,
}

/// Spike removal then diffusion (module docs).
///
/// # Errors
/// [`SegmentError::InvalidParameter`] from [`PreprocessParams::validate`];
/// [`SegmentError::Geom`] for an image whose buffers do not match its size.
pub fn preprocess(
    img: &RangeImage,
    params: &PreprocessParams,
) -> Result<Preprocessed, SegmentError> {
    params.validate()?;
    check_image(img)?;
    let (cleaned, spikes_removed) = remove_spikes(img, params);
    let smoothed = diffuse(&cleaned, params);
    Ok(Preprocessed {
        cleaned,
        smoothed,
        spikes_removed,
    })
}

pub(crate) fn check_image(img: &RangeImage) -> Result<(), SegmentError> {
    let n = img
        .width
        .checked_mul(img.height)
        .ok_or_else(|| SegmentError::InvalidParameter {
            name: "image",
            reason: "width * height overflows".into(),
        })?;
    if img.points.len() != n || img.valid.len() != n {
        return Err(SegmentError::Geom(marr_geom::GeomError::LengthMismatch {
            what: "range image".into(),
            expected: n,
            got: img.points.len().min(img.valid.len()),
        }));
    }
    Ok(())
}

/// Unit normal per pixel by a least-squares plane over the `(2 half + 1)^2` window (seed 003
/// condition 4: 5 x 5, `half = 2`), using the valid window pixels within `depth_jump_rel` of
/// the centre's range; turned toward the sensor. NaN where fewer than 5 points remain or the
/// window is degenerate.
pub fn pixel_normals(img: &RangeImage, half: usize, depth_jump_rel: f64) -> Vec<Vector3<f64>> {
    pixel_normals_strided(img, half, 1, depth_jump_rel)
}

/// As [`pixel_normals`] over the window pixels at offsets `k * stride`, `|k| <= half`: the
/// same number of points spread over a `stride` times larger footprint, for images whose
/// pixels are much finer than the noise (`SegmentParams` docs, "Scale").
pub fn pixel_normals_strided(
    img: &RangeImage,
    half: usize,
    stride: usize,
    depth_jump_rel: f64,
) -> Vec<Vector3<f64>> {
    let stride = stride.max(1);
    let (w, h) = (img.width, img.height);
    let nan = Vector3::new(f64::NAN, f64::NAN, f64::NAN);
    (0..w * h)
        .into_par_iter()
        .with_min_len(w.max(1))
        .map(|i| {
            if !img.valid[i] {
                return nan;
            }
            let p0 = img.points[i];
            let (_, d0, t0) = ray_of(&img.sensor, &p0);
            let (r, c) = (i / w, i % w);
            let mut sum = Vector3::zeros();
            let mut sum2 = Matrix3::zeros();
            let mut n = 0usize;
            let reach = half * stride;
            let (r0, c0) = (
                r - (r.min(reach) / stride) * stride,
                c - (c.min(reach) / stride) * stride,
            );
            for rr in (r0..=(r + reach).min(h - 1)).step_by(stride) {
                for cc in (c0..=(c + reach).min(w - 1)).step_by(stride) {
                    let j = rr * w + cc;
                    if !img.valid[j] {
                        continue;
                    }
                    let q = img.points[j];
                    if (ray_of(&img.sensor, &q).2 - t0).abs() > depth_jump_rel * t0.abs() {
                        continue;
                    }
                    let d = q - p0;
                    sum += d;
                    sum2 += d * d.transpose();
                    n += 1;
                }
            }
            if n < 5 {
                return nan;
            }
            let m = sum / n as f64;
            let cov = sum2 / n as f64 - m * m.transpose();
            let e = symmetric_eigen3(&cov);
            if !(e.values[1] > 1e-12 * e.values[2].abs()) {
                return nan;
            }
            let mut nv = e.vectors[0];
            if nv.dot(&d0) > 0.0 {
                nv = -nv;
            }
            nv
        })
        .collect()
}
