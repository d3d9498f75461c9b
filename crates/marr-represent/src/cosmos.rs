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
//!   level: the curvature noise of a fixed-window fit grows as `sigma / h^2`; the share of a
//!   view's area that the window smears across an edge grows as `h`). The view is therefore
//!   first subsampled (nearest pixel on a grid of real step) to the footprint `rg /
//!   `[`CosmosParams::grid_px_per_radius`] where `rg` is the view's radius of gyration (RMS
//!   distance of the valid points from their centroid, which does not change with the roll or
//!   the sensor's distance); database views are rendered finer than that, so database views
//!   and queries see an object at the same relative scale, and the feature time is bounded.
//!   A view coarser than the target is used as it is.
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
//! - **Steep views.** The curvature fit skips windows that cross a depth step
//!   ([`GridCurvatureParams::max_depth_step_rel`], 2 % of the depth per pixel). On the
//!   subsampled grid a surface seen at grazing incidence steps that much between every pair of
//!   neighbours: an Open3D render of the 1002 tray seen almost edge-on (5,766 valid pixels,
//!   neighbouring depths 2.4 % apart at the median on the full-resolution image) got no
//!   curvature at all, and recognition stopped with an error. Subsampling also thins such a
//!   view: a plane at 85 degrees, 18 input rows tall, is 4 grid rows tall, where no 5 x 5
//!   window fits. When fewer than a quarter of the valid grid pixels get a curvature, the
//!   features are computed once more on the input's own pixels (no subsampling) with the gate
//!   doubled, and the result that labels the larger share of its pixels is kept;
//!   [`CosmosView::depth_step_rel`] and [`CosmosView::decimation`] report what was used.
//!   Views that pass at the paper's gate are untouched.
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
    /// The view is subsampled to a footprint of its radius of gyration over this many pixels
    /// (module docs; default 24: a disc then spans about 68 pixels; `0` keeps the image as it
    /// is).
    pub grid_px_per_radius: f64,
    /// Planar when curvedness times the view's extent (4 radii of gyration) is below this (dimensionless; default 0.5: a cylinder is curved when its radius is under
    /// about 1.4 view extents).
    pub planar_curvedness: f64,
    /// Planar when curvedness is below this times the range noise's curvature scale
    /// `sigma / h^2` (dimensionless; default 0.025; `h` the feature grid's footprint). On
    /// the feature grid a smoothed noisy plane's curvedness is 0.02-0.04 `sigma / h^2` at its
    /// median pixel and 0.05-0.08 at the 95th percentile; with the extent rule as well, 77-100
    /// % of a noisy plane reads planar for `sigma / h` up to 0.4 (test
    /// `calibration::print_plane_curvedness_percentiles`, which asserts 70 %). A larger factor
    /// made the built-in 40 mm sphere read planar at the database's footprint (0.04 did), so
    /// this is a compromise, not the 95 % point.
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
            grid_px_per_radius: 24.0,
            planar_curvedness: 0.5,
            noise_curvedness: 0.025,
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
    /// Subsampling step applied before the features (pixels of the input per grid pixel; 1 =
    /// none).
    pub decimation: f64,
    /// Pixels with a shape index (planar or curved).
    pub labelled_pixels: usize,
    /// Visible area: the summed area of those pixels (m^2).
    pub visible_area_m2: f64,
    /// Extent of the view: 4 times the radius of gyration of its valid points (metres).
    pub extent_m: f64,
    /// Area-weighted centroid of the valid points (metres, sensor frame).
    pub centroid: [f64; 3],
    /// Principal axes of the valid points (area-weighted covariance; unit columns, largest
    /// variance first, sensor frame) and their variances (m^2): a frame of the visible
    /// surface that recognition aligns as one of its coarse poses.
    #[serde(default)]
    pub principal_axes: [[f64; 3]; 3],
    /// Variances along [`CosmosView::principal_axes`] (m^2).
    #[serde(default)]
    pub principal_variances: [f64; 3],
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
    /// The depth-step gate the features were computed with (relative depth step per pixel;
    /// module docs, "Steep views"); 0 in databases written before it was recorded.
    #[serde(default)]
    pub depth_step_rel: f64,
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

/// Radius of gyration of the valid points (metres) and their median 4-neighbour spacing
/// across continuous depth (metres), or `None` without valid neighbours.
fn size_and_spacing(img: &RangeImage) -> Option<(f64, f64)> {
    let (w, h) = (img.width, img.height);
    let idx: Vec<usize> = (0..img.len()).filter(|&i| img.valid[i]).collect();
    if idx.len() < 3 {
        return None;
    }
    let c = idx
        .iter()
        .fold(Vector3::zeros(), |a, &i| a + img.points[i].coords)
        / idx.len() as f64;
    let rg = (idx
        .iter()
        .map(|&i| (img.points[i].coords - c).norm_squared())
        .sum::<f64>()
        / idx.len() as f64)
        .sqrt();
    let mut d = Vec::new();
    for &i in &idx {
        let p = img.points[i];
        for j in [
            (i % w + 1 < w).then(|| i + 1),
            (i / w + 1 < h).then(|| i + w),
        ]
        .into_iter()
        .flatten()
        {
            if img.valid[j] && (img.points[j].z - p.z).abs() <= 0.02 * p.z.abs() {
                d.push((img.points[j] - p).norm());
            }
        }
    }
    if d.is_empty() {
        return None;
    }
    let mid = d.len() / 2;
    let med = *d.select_nth_unstable_by(mid, f64::total_cmp).1;
    (rg > 0.0 && med > 0.0).then_some((rg, med))
}

/// Subsamples `img` to the footprint `rg / px_per_radius` (module docs): grid pixel
/// `(r, c)` takes the input pixel nearest to `(o + r s, o + c s)` with step `s >= 1`; the
/// sensor model follows (to within half an input pixel). Returns the grid and `s` (1 when
/// nothing is done).
pub fn feature_grid(img: &RangeImage, px_per_radius: f64) -> (RangeImage, f64) {
    let Some((rg, spacing)) = size_and_spacing(img) else {
        return (img.clone(), 1.0);
    };
    if px_per_radius.is_nan() || px_per_radius <= 0.0 {
        return (img.clone(), 1.0);
    }
    let s = rg / px_per_radius / spacing;
    if !(s.is_finite() && s > 1.05) {
        return (img.clone(), 1.0);
    }
    let (w, h) = (img.width, img.height);
    let o = 0.5 * (s - 1.0);
    let (nw, nh) = (
        (((w as f64) - o) / s).floor() as usize,
        (((h as f64) - o) / s).floor() as usize,
    );
    let sensor = match &img.sensor {
        SensorModel::Pinhole(k) => SensorModel::Pinhole(PinholeIntrinsics {
            fx: k.fx / s,
            fy: k.fy / s,
            cx: (k.cx - o) / s,
            cy: (k.cy - o) / s,
        }),
        SensorModel::Orthographic { x0, y0, dx, dy } => SensorModel::Orthographic {
            x0: x0 + o * dx,
            y0: y0 + o * dy,
            dx: dx * s,
            dy: dy * s,
        },
        other => other.clone(),
    };
    let mut out = RangeImage::new(nw.max(1), nh.max(1), sensor);
    out.world_from_sensor = img.world_from_sensor;
    for r in 0..nh {
        let rr = ((o + r as f64 * s).round() as usize).min(h - 1);
        for c in 0..nw {
            let cc = ((o + c as f64 * s).round() as usize).min(w - 1);
            let j = rr * w + cc;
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
    let (grid, decimation) = feature_grid(img, params.grid_px_per_radius);
    let valid = grid.valid_count();
    if valid < params.min_valid_pixels {
        return Err(RepresentError::Degenerate {
            what: "COSMOS view features",
            reason: format!(
                "{valid} valid pixels after subsampling by {decimation:.2} (need at least {}); \
                 the view shows too little of the object",
                params.min_valid_pixels
            ),
        });
    }
    let step = params.curvature.max_depth_step_rel;
    let first = features_on_grid(img, grid, decimation, params, step);
    let sparse = match &first {
        Ok(f) => 4 * f.view.labelled_pixels < valid,
        Err(RepresentError::Degenerate { .. }) => true,
        Err(_) => false,
    };
    if !sparse {
        return first;
    }
    // Module docs, "Steep views": a second try on the input's own pixels with the gate
    // doubled, kept only when it labels a larger share of its pixels.
    let retry = features_on_grid(img, img.clone(), 1.0, params, 2.0 * step);
    let share = |f: &CosmosFeatures| f.view.labelled_pixels as f64 / f.grid.valid_count() as f64;
    match (first, retry) {
        (Ok(a), Ok(b)) if share(&b) > share(&a) => Ok(b),
        (Ok(a), _) => Ok(a),
        (Err(_), Ok(b)) => Ok(b),
        (Err(e), Err(_)) => Err(e),
    }
}

/// [`view_features`] on the subsampled `grid` of `img` with the depth-step gate `step`.
fn features_on_grid(
    img: &RangeImage,
    grid: RangeImage,
    decimation: f64,
    params: &CosmosParams,
    step: f64,
) -> Result<CosmosFeatures, RepresentError> {
    let valid = grid.valid_count();
    let mut curvature = params.curvature;
    curvature.max_depth_step_rel = step;
    let field = curvature_range_image(&grid, &curvature)?;
    let area = pixel_areas(&grid, step);
    let extent_m = 4.0 * size_and_spacing(&grid).map(|(rg, _)| rg).unwrap_or(0.0);
    // The range noise is measured on the input's regular grid (the subsampled grid's
    // irregular steps read a curved surface's shape as noise: a 40 mm sphere with 0.2 mm noise
    // measured 0.3 mm there, and read planar); the footprint is the grid's.
    let noise = estimate_range_noise(&grid, step).map(|n| RangeNoise {
        sigma_m: estimate_detrended_noise(img, step)
            .or_else(|| estimate_detrended_noise(&grid, step))
            .unwrap_or(n.sigma_m),
        spacing_m: size_and_spacing(&grid)
            .map(|(_, h)| h)
            .unwrap_or(n.spacing_m),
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
        if !(grid.valid[i] && k1.is_finite() && k2.is_finite()) {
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
                 an invalid pixel or a depth step of {:.1} % of the depth per pixel)",
                100.0 * step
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
    let mut cov = marr_geom::Matrix3::zeros();
    for i in (0..n).filter(|&i| grid.valid[i]) {
        let d = grid.points[i].coords - centroid;
        cov += d * d.transpose() * area[i];
    }
    if wsum > 0.0 {
        cov /= wsum;
    }
    let eig = marr_features::eigen::symmetric_eigen3(&cov);
    // symmetric_eigen3 sorts ascending: largest first here, right-handed.
    let a0 = eig.vectors[2];
    let a1 = eig.vectors[1];
    let a2 = a0.cross(&a1);
    let principal_axes = [a0.into(), a1.into(), a2.into()];
    let principal_variances = [eig.values[2], eig.values[1], eig.values[0]];
    let view = CosmosView {
        decimation,
        labelled_pixels: labelled,
        visible_area_m2,
        extent_m,
        centroid: centroid.into(),
        principal_axes,
        principal_variances,
        planar_threshold,
        planar_rule,
        noise,
        planar_fraction: spec.planar_fraction,
        moments: spectrum::moments(&spec.bins, params.spectrum_bin),
        spectrum: spec.bins,
        patches,
        adjacency,
        depth_step_rel: step,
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

    /// A plane seen by a 320 px, 45 degree pinhole camera at `incidence` degrees between its
    /// normal and the line of sight through the image centre, 0.5 m away; pixels whose depth
    /// falls outside 0.45-0.6 m are invalid.
    fn grazing_plane_view(incidence_deg: f64) -> RangeImage {
        let size = 320;
        let f = 160.0 / (22.5f64).to_radians().tan();
        let k = PinholeIntrinsics {
            fx: f,
            fy: f,
            cx: 159.5,
            cy: 159.5,
        };
        let mut img = RangeImage::new(size, size, SensorModel::Pinhole(k));
        let a = incidence_deg.to_radians();
        let n = Vector3::new(0.0, a.sin(), -a.cos());
        let p0 = Vector3::new(0.0, 0.0, 0.5);
        for r in 0..size {
            for c in 0..size {
                let d = Vector3::new((c as f64 - k.cx) / f, (r as f64 - k.cy) / f, 1.0);
                let t = n.dot(&p0) / n.dot(&d);
                let p = d * t;
                if t > 0.0 && (0.45..0.6).contains(&p.z) {
                    img.points[r * size + c] = Point3::from(p);
                    img.valid[r * size + c] = true;
                }
            }
        }
        img
    }

    /// Module docs, "Steep views": a plane at 85 degrees steps more than the 2 % gate between
    /// neighbouring pixels everywhere, and still comes out a plane (with the wider gate
    /// reported); a plane at 40 degrees keeps the paper's gate.
    #[test]
    fn a_plane_seen_at_grazing_incidence_still_gets_features() {
        let steep = grazing_plane_view(85.0);
        let f = view_features(&steep, &CosmosParams::default()).unwrap();
        assert!(
            f.view.depth_step_rel > 0.02,
            "gate {}",
            f.view.depth_step_rel
        );
        assert!(
            4 * f.view.labelled_pixels >= f.grid.valid_count(),
            "{} of {} labelled",
            f.view.labelled_pixels,
            f.grid.valid_count()
        );
        assert!(
            f.view.planar_fraction > 0.9,
            "planar {}",
            f.view.planar_fraction
        );
        let oblique = view_features(&grazing_plane_view(40.0), &CosmosParams::default()).unwrap();
        assert_eq!(oblique.view.depth_step_rel, 0.02);
        assert!(oblique.view.planar_fraction > 0.9);
    }

    #[test]
    fn too_few_pixels_is_a_typed_error() {
        let img = sphere_view(0.05, 12, 0.0);
        let e = view_features(&img, &CosmosParams::default()).unwrap_err();
        assert!(matches!(e, RepresentError::Degenerate { .. }), "{e}");
    }

    #[test]
    fn feature_grid_reaches_the_target_footprint() {
        let img = sphere_view(0.05, 400, 0.0);
        let (g, s) = feature_grid(&img, 32.0);
        let (rg, h) = size_and_spacing(&img).unwrap();
        assert!((s - rg / 32.0 / h).abs() < 1e-9 && s > 2.0, "step {s}");
        let (_, h2) = size_and_spacing(&g).unwrap();
        assert!(
            (h2 / (rg / 32.0) - 1.0).abs() < 0.1,
            "grid spacing {h2} vs target {}",
            rg / 32.0
        );
        // Subsampled points are points of the input.
        let i = g.valid.iter().position(|v| *v).unwrap();
        assert!(img.points.contains(&g.points[i]));
        // A coarse view is left alone.
        let (_, s1) = feature_grid(&sphere_view(0.05, 40, 0.0), 32.0);
        assert_eq!(s1, 1.0);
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

    /// The calibration behind [`CosmosParams::noise_curvedness`]: with the default rules, at
    /// least 70 % of a noisy plane's pixels read planar wherever `sigma / h <= 0.4`
    /// (measured 77-100 %).
    #[test]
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
            let planar = view_features(&img, &CosmosParams::default())
                .unwrap()
                .view
                .planar_fraction;
            eprintln!("  with the default rules: {:.1} % planar", 100.0 * planar);
            if sigma <= 0.4 * h {
                assert!(
                    planar >= 0.7,
                    "h {h} sigma {sigma}: only {:.1} % of a noisy plane reads planar",
                    100.0 * planar
                );
            }
        }
    }
}

#[cfg(test)]
mod normal_sign {
    use super::*;

    #[test]
    fn grid_normals_face_the_sensor() {
        // A tilted plane seen by a pinhole.
        let k = PinholeIntrinsics {
            fx: 100.0,
            fy: 100.0,
            cx: 49.5,
            cy: 49.5,
        };
        let mut img = RangeImage::new(100, 100, SensorModel::Pinhole(k));
        for r in 0..100 {
            for c in 0..100 {
                let (u, v) = ((c as f64 - 49.5) / 100.0, (r as f64 - 49.5) / 100.0);
                // z = 1 + 0.2 x on the ray (u, v, 1) * z: z = 1 / (1 - 0.2 u)
                let z = 1.0 / (1.0 - 0.2 * u);
                img.points[r * 100 + c] = Point3::new(u * z, v * z, z);
                img.valid[r * 100 + c] = true;
            }
        }
        let f = view_features(&img, &CosmosParams::default()).unwrap();
        let i = 50 * f.grid.width + 50;
        let n = f.normals[i];
        let toward = -f.grid.points[i].coords.normalize();
        assert!(
            n.dot(&toward) > 0.5,
            "normal {n:?} should face the sensor {toward:?}"
        );
    }
}
