//! COSMOS view features (seed 001, Dorai & Jain, §4.1): the representation of one range
//! view that recognition indexes and matches.
//!
//! [`view_features`] computes, for a range image of one object:
//! 1. principal curvatures by the 5 x 5 bicubic fit and 15 iterations of
//!    curvature-consistency smoothing ([`marr_features::curvature`], the paper's §4.1.2);
//! 2. the COSMOS shape index `S_I` in `[0, 1]` and the curvedness `R` of every pixel
//!    ([`marr_features::shape`]); planar pixels get the paper's label value 2.0;
//! 3. constant-shape maximal patches (CSMPs, [`csmp`]) by region merging, least merged shape
//!    diameter first, stopped at 0.25;
//! 4. per patch: area, mean shape index and curvedness (the support functions), mean
//!    normal (the Gauss patch map), centroid; and the connectivity list (patch adjacency with
//!    the shared boundary length);
//! 5. the shape spectrum (bin 0.005, normalised by the visible area) and its 10 moments
//!    ([`spectrum`]).
//!
//! # Where this deviates from the paper, and why
//! - **Feature grid.** The paper's scanner saw every object at about the same pixel
//!   footprint. Views reaching marr come from any sensor and distance, and a fixed 5 x 5
//!   window at another footprint measures curvature at another scale (and with another noise
//!   level: the curvature noise of a fixed-window fit grows as `sigma / h^2`). The view is
//!   therefore first subsampled by the integer factor that brings the object's extent in the
//!   image to at most [`CosmosParams::max_extent_px`] pixels (default 128); database views and
//!   queries then see the object at the same relative scale, and the feature time is bounded.
//! - **Planarity.** The paper labels a pixel planar when both curvatures are (near) zero
//!   without saying how near. Here a pixel is planar when its curvedness is below the larger
//!   of [`CosmosParams::planar_curvedness`] over the view's extent (a surface bending less
//!   than that over the whole view) and [`CosmosParams::noise_curvedness`] times the
//!   curvature scale of the measured range noise (`sigma / h^2`, [`RangeNoise`]), so noise
//!   on a plane does not read as shape.
//! - **Small patches.** Region merging leaves pixel-sized patches at creases and noise
//!   spikes; patches under [`CosmosParams::min_patch_fraction`] of the view are absorbed into
//!   the neighbour that widens their shape diameter least (the paper suggests adapting the
//!   diameter to the smallest CSMP; absorbing keeps the 0.25 diameter for every large patch).
//!
//! Written by hand (no crate computes COSMOS): the merging, the spectrum and its moments.

pub mod csmp;
pub mod spectrum;

use crate::RepresentError;
use marr_features::curvature::{curvature_range_image, GridCurvatureParams};
use marr_features::range_noise::{estimate_detrended_noise, estimate_range_noise, RangeNoise};
use marr_features::shape::{curvedness, ShapeIndex};
use marr_geom::{PinholeIntrinsics, Point3, RangeImage, SensorModel, Vector3};
use serde::{Deserialize, Serialize};

/// The shape-index value COSMOS gives planar pixels (seed 001: "or sometimes, a shape index
/// value of 2.0"); it is farther than any diameter limit from every curved value, so planar
/// and curved pixels never merge.
pub const PLANAR_SHAPE_INDEX: f64 = 2.0;

/// Parameters of [`view_features`] (defaults: seed 001 §4.1.2 where it gives a value).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CosmosParams {
    /// Curvature estimation (default: 5 x 5 bicubic, 15 smoothing iterations).
    pub curvature: GridCurvatureParams,
    /// Largest shape diameter (max - min of `S_I`) of a CSMP (paper: 0.25).
    pub shape_diameter: f64,
    /// Width of a shape-spectrum bin (paper: 0.005).
    pub spectrum_bin: f64,
    /// The view is subsampled so the object spans at most this many pixels (module docs;
    /// default 128; `0` keeps the image as it is).
    pub max_extent_px: usize,
    /// Planar when curvedness times the view's extent (the diagonal of its bounding box) is
    /// below this (dimensionless; default 0.5: a cylinder is curved when its radius is under
    /// about 1.4 view extents).
    pub planar_curvedness: f64,
    /// Planar when curvedness is below this times the range noise's curvature scale
    /// `sigma / h^2` (dimensionless; default 0.04). Calibrated on noisy planes (test
    /// `calibration::print_plane_curvedness_percentiles`): after the 15 smoothing iterations
    /// the curvedness of a plane is at most 0.018-0.022 `sigma / h^2` at 95 % of its pixels
    /// and 0.035-0.039 at 99 %, for `sigma / h` from 0.05 to 0.4.
    pub noise_curvedness: f64,
    /// Patches smaller than this fraction of the view's labelled pixels are absorbed into a
    /// neighbour (default 0.004).
    pub min_patch_fraction: f64,
    /// Fewest valid pixels (after subsampling) a view needs (default 200).
    pub min_valid_pixels: usize,
}

impl Default for CosmosParams {
    fn default() -> Self {
        Self {
            curvature: GridCurvatureParams::default(),
            shape_diameter: 0.25,
            spectrum_bin: 0.005,
            max_extent_px: 128,
            planar_curvedness: 0.5,
            noise_curvedness: 0.04,
            min_patch_fraction: 0.004,
            min_valid_pixels: 200,
        }
    }
}

impl CosmosParams {
    /// Checks every field.
    ///
    /// # Errors
    /// [`RepresentError::InvalidParameter`] naming the field.
    pub fn validate(&self) -> Result<(), RepresentError> {
        let bad = |name: &'static str, v: f64| RepresentError::InvalidParameter {
            name,
            reason: format!("must be finite and positive, got {v}"),
        };
        if !(self.shape_diameter.is_finite() && self.shape_diameter > 0.0) {
            return Err(bad("shape_diameter", self.shape_diameter));
        }
        if !(self.spectrum_bin.is_finite() && self.spectrum_bin > 0.0 && self.spectrum_bin <= 1.0) {
            return Err(bad("spectrum_bin", self.spectrum_bin));
        }
        if !(self.planar_curvedness.is_finite() && self.planar_curvedness >= 0.0) {
            return Err(bad("planar_curvedness", self.planar_curvedness));
        }
        if !(self.noise_curvedness.is_finite() && self.noise_curvedness >= 0.0) {
            return Err(bad("noise_curvedness", self.noise_curvedness));
        }
        if !(self.min_patch_fraction.is_finite() && (0.0..0.5).contains(&self.min_patch_fraction)) {
            return Err(bad("min_patch_fraction", self.min_patch_fraction));
        }
        Ok(())
    }
}

/// One constant-shape maximal patch: its support functions and its point on the Gauss
/// patch map. Vectors are in the view's sensor frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Patch {
    /// Label in [`CosmosFeatures::labels`] (1-based; patches are sorted by area, largest
    /// first).
    pub id: u32,
    /// Pixels of the feature grid.
    pub pixels: usize,
    /// Surface area (m^2).
    pub area_m2: f64,
    /// Area-weighted mean shape index in `[0, 1]`, or [`PLANAR_SHAPE_INDEX`].
    pub shape_index: f64,
    /// Smallest and largest shape index in the patch (equal to 2.0 for a planar patch).
    pub shape_index_range: [f64; 2],
    /// Area-weighted mean curvedness (1/m).
    pub curvedness: f64,
    /// Area-weighted mean unit normal (toward the sensor): the patch's Gauss-map point.
    pub normal: [f64; 3],
    /// Area-weighted centroid (metres).
    pub centroid: [f64; 3],
}

impl Patch {
    /// Whether the patch is planar.
    pub fn is_planar(&self) -> bool {
        self.shape_index >= PLANAR_SHAPE_INDEX - 1e-9
    }

    /// The normal as a vector.
    pub fn normal_vec(&self) -> Vector3<f64> {
        Vector3::from(self.normal)
    }

    /// The centroid as a point.
    pub fn centroid_point(&self) -> Point3<f64> {
        Point3::from(self.centroid)
    }
}

/// An edge of the connectivity list: patches `a < b` share `boundary_px` pixel edges.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Adjacency {
    /// Smaller patch id.
    pub a: u32,
    /// Larger patch id.
    pub b: u32,
    /// Number of 4-neighbour pixel pairs across the shared boundary.
    pub boundary_px: usize,
}

/// The COSMOS representation of one view (what the view database stores).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CosmosView {
    /// Subsampling factor applied before the features (1 = none).
    pub decimation: usize,
    /// Pixels with a shape index (planar or curved).
    pub labelled_pixels: usize,
    /// Visible area: the summed area of those pixels (m^2).
    pub visible_area_m2: f64,
    /// Diagonal of the bounding box of the valid points (metres).
    pub extent_m: f64,
    /// Area-weighted centroid of the valid points (metres, sensor frame).
    pub centroid: [f64; 3],
    /// The planarity threshold used (curvedness, 1/m) and why ([`PlanarRule`]).
    pub planar_threshold: f64,
    /// Which rule set [`CosmosView::planar_threshold`].
    pub planar_rule: PlanarRule,
    /// Range noise measured on the feature grid, if measurable.
    pub noise: Option<RangeNoise>,
    /// Fraction of the visible area that is planar.
    pub planar_fraction: f64,
    /// Shape spectrum: area fraction of the visible surface per `S_I` bin over `[0, 1]`
    /// (bin width [`CosmosParams::spectrum_bin`]); with `planar_fraction` it sums to 1.
    pub spectrum: Vec<f64>,
    /// The 10 spectrum moments ([`spectrum::moments`]).
    pub moments: [f64; 10],
    /// The CSMPs, largest first.
    pub patches: Vec<Patch>,
    /// The connectivity list.
    pub adjacency: Vec<Adjacency>,
}

/// What set the planarity threshold of a view.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PlanarRule {
    /// [`CosmosParams::planar_curvedness`] over the view's extent.
    Extent,
    /// [`CosmosParams::noise_curvedness`] times the noise's curvature scale.
    Noise,
}

/// [`CosmosView`] with the per-pixel maps of the feature grid (for pictures and tests).
#[derive(Debug, Clone)]
pub struct CosmosFeatures {
    /// The representation.
    pub view: CosmosView,
    /// The feature grid (the input, subsampled by `view.decimation`).
    pub grid: RangeImage,
    /// Per-pixel shape index (`[0, 1]`, 2.0 planar, NaN undefined), row-major on the grid.
    pub shape_index: Vec<f64>,
    /// Per-pixel curvedness (1/m; NaN undefined).
    pub curvedness: Vec<f64>,
    /// Per-pixel patch label (0 = none).
    pub labels: Vec<u32>,
    /// Per-pixel area (m^2; 0 where invalid).
    pub pixel_area: Vec<f64>,
    /// Per-pixel unit normal toward the sensor from the curvature fit (NaN undefined).
    pub normals: Vec<Vector3<f64>>,
}

/// Subsamples `img` by the integer factor that brings the valid pixels' bounding box to at
/// most `max_extent_px` pixels (the centre pixel of each block; the sensor model follows).
/// Returns the image and the factor (1 when nothing is done).
pub fn feature_grid(img: &RangeImage, max_extent_px: usize) -> (RangeImage, usize) {
    let (w, h) = (img.width, img.height);
    let (mut r0, mut r1, mut c0, mut c1) = (usize::MAX, 0, usize::MAX, 0);
    for (i, _) in img.valid.iter().enumerate().filter(|(_, v)| **v) {
        let (r, c) = (i / w.max(1), i % w.max(1));
        r0 = r0.min(r);
        r1 = r1.max(r);
        c0 = c0.min(c);
        c1 = c1.max(c);
    }
    if max_extent_px == 0 || r0 == usize::MAX {
        return (img.clone(), 1);
    }
    let extent = (r1 - r0 + 1).max(c1 - c0 + 1);
    let s = extent.div_ceil(max_extent_px).max(1);
    if s == 1 {
        return (img.clone(), 1);
    }
    let o = s / 2;
    let (nw, nh) = ((w - o).div_ceil(s), (h - o).div_ceil(s));
    let sensor = match &img.sensor {
        SensorModel::Pinhole(k) => SensorModel::Pinhole(PinholeIntrinsics {
            fx: k.fx / s as f64,
            fy: k.fy / s as f64,
            cx: (k.cx - o as f64) / s as f64,
            cy: (k.cy - o as f64) / s as f64,
        }),
        SensorModel::Orthographic { x0, y0, dx, dy } => SensorModel::Orthographic {
            x0: x0 + o as f64 * dx,
            y0: y0 + o as f64 * dy,
            dx: dx * s as f64,
            dy: dy * s as f64,
        },
        other => other.clone(),
    };
    let mut out = RangeImage::new(nw, nh, sensor);
    out.world_from_sensor = img.world_from_sensor;
    for r in 0..nh {
        for c in 0..nw {
            let j = (r * s + o) * w + (c * s + o);
            if img.valid[j] {
                out.points[r * nw + c] = img.points[j];
                out.valid[r * nw + c] = true;
            }
        }
    }
    (out, s)
}

/// Area of each valid pixel (m^2) from the cross product of its central differences (one-
/// sided at borders and next to invalid or discontinuous neighbours), capped at 8 times the
/// median so grazing pixels at silhouettes do not dominate the spectrum.
fn pixel_areas(img: &RangeImage, max_step_rel: f64) -> Vec<f64> {
    let (w, h) = (img.width, img.height);
    let ok = |i: usize, j: usize| {
        img.valid[j]
            && (img.points[j].z - img.points[i].z).abs() <= max_step_rel * img.points[i].z.abs()
    };
    let diff = |i: usize, prev: Option<usize>, next: Option<usize>| -> Option<Vector3<f64>> {
        let p = prev.filter(|&j| ok(i, j));
        let n = next.filter(|&j| ok(i, j));
        match (p, n) {
            (Some(a), Some(b)) => Some((img.points[b] - img.points[a]) * 0.5),
            (None, Some(b)) => Some(img.points[b] - img.points[i]),
            (Some(a), None) => Some(img.points[i] - img.points[a]),
            (None, None) => None,
        }
    };
    let mut area = vec![0.0; w * h];
    let mut known = Vec::new();
    for r in 0..h {
        for c in 0..w {
            let i = r * w + c;
            if !img.valid[i] {
                continue;
            }
            let du = diff(i, (c > 0).then(|| i - 1), (c + 1 < w).then(|| i + 1));
            let dv = diff(i, (r > 0).then(|| i - w), (r + 1 < h).then(|| i + w));
            if let (Some(a), Some(b)) = (du, dv) {
                let s = a.cross(&b).norm();
                if s.is_finite() && s > 0.0 {
                    area[i] = s;
                    known.push(s);
                }
            }
        }
    }
    if known.is_empty() {
        return area;
    }
    let mid = known.len() / 2;
    let med = *known.select_nth_unstable_by(mid, f64::total_cmp).1;
    for i in 0..w * h {
        if img.valid[i] {
            area[i] = if area[i] > 0.0 {
                area[i].min(8.0 * med)
            } else {
                med
            };
        }
    }
    area
}

/// The COSMOS view features of `img` (module docs). The image should hold one object (its
/// background invalid); clutter is split before this is called.
///
/// # Errors
/// [`RepresentError::InvalidParameter`] for bad parameters; [`RepresentError::Degenerate`]
/// when fewer than [`CosmosParams::min_valid_pixels`] pixels remain after subsampling or no
/// pixel gets a shape index; curvature errors.
pub fn view_features(
    img: &RangeImage,
    params: &CosmosParams,
) -> Result<CosmosFeatures, RepresentError> {
    params.validate()?;
    img.validate()?;
    let (grid, decimation) = feature_grid(img, params.max_extent_px);
    let valid = grid.valid_count();
    if valid < params.min_valid_pixels {
        return Err(RepresentError::Degenerate {
            what: "COSMOS view features",
            reason: format!(
                "{valid} valid pixels after subsampling by {decimation} (need at least {}); \
                 the view shows too little of the object",
                params.min_valid_pixels
            ),
        });
    }
    let field = curvature_range_image(&grid, &params.curvature)?;
    let step = params.curvature.max_depth_step_rel;
    let area = pixel_areas(&grid, step);
    let bbox = grid.bounding_box();
    let extent_m = bbox.map(|b| b.diagonal()).unwrap_or(0.0);
    let noise = estimate_range_noise(&grid, step).map(|n| RangeNoise {
        sigma_m: estimate_detrended_noise(&grid, step).unwrap_or(n.sigma_m),
        ..n
    });
    let extent_threshold = params.planar_curvedness / extent_m.max(1e-12);
    let noise_threshold = noise
        .map(|n| params.noise_curvedness * n.curvature_scale())
        .filter(|t| t.is_finite())
        .unwrap_or(0.0);
    let (planar_threshold, planar_rule) = if noise_threshold > extent_threshold {
        (noise_threshold, PlanarRule::Noise)
    } else {
        (extent_threshold, PlanarRule::Extent)
    };
    let n = grid.len();
    let mut si = vec![f64::NAN; n];
    let mut cv = vec![f64::NAN; n];
    for i in 0..n {
        let (k1, k2) = (field.k1[i], field.k2[i]);
        if !grid.valid[i] || !(k1.is_finite() && k2.is_finite()) {
            continue;
        }
        let r = curvedness(k1, k2);
        cv[i] = r;
        si[i] = if r <= planar_threshold {
            PLANAR_SHAPE_INDEX
        } else {
            match ShapeIndex::cosmos(k1, k2, 0.0) {
                ShapeIndex::Value(s) => s,
                ShapeIndex::Planar => PLANAR_SHAPE_INDEX,
                ShapeIndex::Undefined => f64::NAN,
            }
        };
    }
    let labelled = si.iter().filter(|s| s.is_finite()).count();
    if labelled == 0 {
        return Err(RepresentError::Degenerate {
            what: "COSMOS view features",
            reason: format!(
                "no pixel of the {valid} valid ones has a curvature (every 5 x 5 window meets \
                 an invalid pixel or a depth step)"
            ),
        });
    }
    let min_pixels = ((params.min_patch_fraction * labelled as f64).ceil() as usize).max(2);
    let labels = csmp::merge_patches(&grid, &si, &area, params.shape_diameter, min_pixels, step);
    let (patches, adjacency) =
        csmp::describe_patches(&grid, &labels, &si, &cv, &area, &field.normals, step);
    let spec = spectrum::shape_spectrum(&si, &area, params.spectrum_bin);
    let visible_area_m2: f64 = (0..n).filter(|&i| si[i].is_finite()).map(|i| area[i]).sum();
    let mut c = Vector3::zeros();
    let mut wsum = 0.0;
    for i in (0..n).filter(|&i| grid.valid[i]) {
        c += grid.points[i].coords * area[i];
        wsum += area[i];
    }
    let centroid = if wsum > 0.0 { c / wsum } else { c };
    let view = CosmosView {
        decimation,
        labelled_pixels: labelled,
        visible_area_m2,
        extent_m,
        centroid: centroid.into(),
        planar_threshold,
        planar_rule,
        noise,
        planar_fraction: spec.planar_fraction,
        moments: spectrum::moments(&spec.bins, params.spectrum_bin),
        spectrum: spec.bins,
        patches,
        adjacency,
    };
    Ok(CosmosFeatures {
        view,
        grid,
        shape_index: si,
        curvedness: cv,
        labels,
        pixel_area: area,
        normals: field.normals,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sphere_view(radius: f64, size: usize, noise: f64) -> RangeImage {
        // Orthographic view of a sphere cap centred on the axis, 1 m away.
        let dx = 1.6 * radius / size as f64;
        let x0 = -0.8 * radius;
        let mut img = RangeImage::new(
            size,
            size,
            SensorModel::Orthographic {
                x0,
                y0: x0,
                dx,
                dy: dx,
            },
        );
        let mut state = 12345u64;
        for r in 0..size {
            for c in 0..size {
                let (x, y) = (x0 + c as f64 * dx, x0 + r as f64 * dx);
                let q = radius * radius - x * x - y * y;
                if q > 0.0 {
                    state = state
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    let u = ((state >> 11) as f64 / (1u64 << 53) as f64) - 0.5;
                    let z = 1.0 - q.sqrt() + noise * u * 12f64.sqrt();
                    img.points[r * size + c] = Point3::new(x, y, z);
                    img.valid[r * size + c] = true;
                }
            }
        }
        img
    }

    #[test]
    fn sphere_spectrum_is_a_spike_at_one() {
        let f = view_features(&sphere_view(0.05, 120, 0.0), &CosmosParams::default()).unwrap();
        let bins = &f.view.spectrum;
        let n = bins.len();
        let top: f64 = bins[n - 4..].iter().sum();
        assert!(
            top > 0.95,
            "sphere: {top:.3} of the area within 0.02 of S_I = 1 (need > 0.95); planar {:.3}",
            f.view.planar_fraction
        );
        assert!(
            f.view.patches[0].shape_index > 0.98,
            "{:?}",
            f.view.patches[0]
        );
        assert!(
            (f.view.moments[0] - 1.0).abs() < 0.03,
            "m1 {}",
            f.view.moments[0]
        );
    }

    #[test]
    fn too_few_pixels_is_a_typed_error() {
        let img = sphere_view(0.05, 12, 0.0);
        let e = view_features(&img, &CosmosParams::default()).unwrap_err();
        assert!(matches!(e, RepresentError::Degenerate { .. }), "{e}");
    }

    #[test]
    fn feature_grid_subsamples_to_the_extent() {
        let img = sphere_view(0.05, 400, 0.0);
        let (g, s) = feature_grid(&img, 128);
        assert_eq!(
            s, 4,
            "the sphere fills all 400 px: ceil(400 / 128) = 4, got {s}"
        );
        assert!(g.width <= 134 && g.valid_count() > 0);
        // Subsampled points are points of the input.
        let i = g.valid.iter().position(|v| *v).unwrap();
        assert!(img.points.contains(&g.points[i]));
    }
}

#[cfg(test)]
mod calibration {
    use super::*;

    /// Orthographic view of a tilted plane with Gaussian-ish noise.
    fn plane(size: usize, h: f64, sigma: f64, seed: u64) -> RangeImage {
        let mut img = RangeImage::new(
            size,
            size,
            SensorModel::Orthographic {
                x0: 0.0,
                y0: 0.0,
                dx: h,
                dy: h,
            },
        );
        let mut s = seed;
        let mut u = || {
            let mut acc = 0.0;
            for _ in 0..12 {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                acc += (s >> 11) as f64 / (1u64 << 53) as f64;
            }
            acc - 6.0
        };
        for r in 0..size {
            for c in 0..size {
                let (x, y) = (c as f64 * h, r as f64 * h);
                img.points[r * size + c] = Point3::new(x, y, 1.0 + 0.3 * x + 0.1 * y + sigma * u());
                img.valid[r * size + c] = true;
            }
        }
        img
    }

    #[test]
    #[ignore]
    fn print_plane_curvedness_percentiles() {
        for &(h, sigma) in &[
            (1e-3, 0.2e-3),
            (0.5e-3, 0.2e-3),
            (2e-3, 0.2e-3),
            (1e-3, 0.05e-3),
            (1e-3, 1e-3),
        ] {
            let img = plane(100, h, sigma, 3);
            let p = CosmosParams {
                noise_curvedness: 0.0,
                planar_curvedness: 0.0,
                ..Default::default()
            };
            let f = view_features(&img, &p).unwrap();
            let mut c: Vec<f64> = f
                .curvedness
                .iter()
                .copied()
                .filter(|v| v.is_finite())
                .collect();
            c.sort_by(f64::total_cmp);
            let n = f.view.noise.unwrap();
            let scale = n.curvature_scale();
            eprintln!(
                "h {h} sigma {sigma}: measured sigma {:.2e} spacing {:.2e}; curvedness p50 {:.3} p95 {:.3} p99 {:.3} (x scale: {:.4} {:.4} {:.4})",
                n.sigma_m, n.spacing_m, c[c.len() / 2], c[c.len() * 95 / 100], c[c.len() * 99 / 100],
                c[c.len() / 2] / scale, c[c.len() * 95 / 100] / scale, c[c.len() * 99 / 100] / scale
            );
        }
    }
}
