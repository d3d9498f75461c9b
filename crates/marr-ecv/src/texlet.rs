//! 2D and 3D texlets (§4.1.1, §4.1.2): small image patches sampled on a hexagonal grid and
//! the small planar surface patches fitted to their back-projected depth.
//!
//! **2D texlet** `π^t = (G^t, A^t)`: the sampling point `(x, y)` of a [`HexGrid`] cell whose
//! patch (pixels within `patch_radius_px`) passes the texture test, with its mean colour and
//! the HSV histograms of five bins per channel. The paper's texture test is the intrinsic
//! dimensionality of its reference [15] (Felsberg et al.): homogeneous (i0D) and textured
//! (i2D) patches become texlets, edge-like (i1D) patches belong to the edge domain. marr
//! computes it from the grey-value structure tensor `J` of the patch (central differences):
//! with `m = sqrt(trace J)` (grey levels per pixel), `m' = m / (m + contrast_scale)` and the
//! coherence `c = (λ1 - λ2) / (λ1 + λ2)`, the barycentric confidences of the
//! intrinsic-dimensionality triangle are `i0D = 1 - m'`, `i1D = m' c`, `i2D = m' (1 - c)`;
//! the patch is a texlet unless `i1D` is the largest. Without colour there is no texture test
//! and every cell with depth becomes a 3D texlet (appearance absent, geometry unchanged).
//!
//! **3D texlet** `Π^T = (G^T, A^T, Σ_G^T, B^T)`: RANSAC on the patch's valid points (three-point
//! planes, inliers within `inlier_sigmas` of the depth noise at the patch's depth), then PCA on
//! the inliers (one refit against the PCA plane): the position is the inliers' centroid, the
//! normal the direction of least variance oriented to the viewpoint (obtuse angle with the
//! camera ray, Fig. 4), the size `s^T = sqrt(λ_max)` (metres). The paper says the largest
//! eigenvalue "describes the size"; its square root is used so that `s^T` is a length and the
//! surfling distance test `R_d < m (s_i + s_j) / 2` with the paper's `m` in `[2, 4]` scales
//! with depth: on a fronto-parallel plane neighbours are `3.5 s^T` apart at the default
//! spacing and radius (measured in `tests/hierarchy.rs`). The covariance `Σ_G^T` (6 x 6 over
//! position and normal, sensor frame) is estimated by Monte Carlo: the inliers are moved along
//! their rays by the [`KinectNoise`] model and refitted `monte_carlo_samples` times. The
//! confidence `B^T` is the paper's Kinect prior (`prior_confidence`, not given in the paper)
//! times the fraction of the patch's pixels that are inliers, so patches over holes or depth
//! edges count less.
//!
//! Written by hand: the RANSAC loop, the structure tensor and the Monte Carlo loop (each a
//! few lines; the 3 x 3 eigen-solver is `marr-features`' closed form).

use crate::color::rgb_to_hsv;
use crate::hexgrid::HexGrid;
use crate::noise::KinectNoise;
use crate::EcvError;
use marr_features::eigen::symmetric_eigen3;
use marr_geom::{Matrix3, Point3, RangeImage, SensorModel, UnitVector3, Vector3};
use nalgebra::{Matrix6, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;
use serde::Serialize;

/// The texture test of 2D texlets.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum TextureTest {
    /// Intrinsic dimensionality from the structure tensor (module docs); `contrast_scale` is
    /// the gradient magnitude (grey levels per pixel, 0-255 scale) at which a patch is half
    /// way between homogeneous and structured.
    IntrinsicDimensionality {
        /// Grey levels per pixel (> 0).
        contrast_scale: f64,
    },
    /// Every cell is a texlet (no test).
    None,
}

/// Parameters of [`extract_texlets`] (§4.1; values the paper does not give are marked).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TexletParams {
    /// Hexagonal grid spacing (pixels). 10 px gives about 3,500 cells on 640 x 480, the
    /// paper's "~4000 texlets" scale.
    pub spacing_px: f64,
    /// Radius of a texlet's patch (pixels); the default 6 px about covers the hexagonal cell
    /// (circumradius `spacing / sqrt(3) = 5.8 px`).
    pub patch_radius_px: f64,
    /// The 2D texture test.
    pub texture_test: TextureTest,
    /// RANSAC iterations per patch (the paper names RANSAC, not the count).
    pub ransac_iterations: usize,
    /// RANSAC inlier distance in standard deviations of the depth noise at the patch's depth.
    pub inlier_sigmas: f64,
    /// Fewest inliers for a 3D texlet.
    pub min_points: usize,
    /// Depth noise model for the inlier threshold and the Monte Carlo covariance.
    pub noise: KinectNoise,
    /// Monte Carlo samples per texlet for `Σ_G^T` (0 = no covariance: all zero).
    pub monte_carlo_samples: usize,
    /// Prior confidence of a Kinect observation (the paper's "prior confidence"; no value
    /// given, 1).
    pub prior_confidence: f64,
    /// Seed of RANSAC and Monte Carlo (each cell derives its own stream).
    pub seed: u64,
}

impl Default for TexletParams {
    fn default() -> Self {
        Self {
            spacing_px: 10.0,
            patch_radius_px: 6.0,
            texture_test: TextureTest::IntrinsicDimensionality {
                contrast_scale: 5.0,
            },
            ransac_iterations: 20,
            inlier_sigmas: 3.0,
            min_points: 10,
            noise: KinectNoise::default(),
            monte_carlo_samples: 16,
            prior_confidence: 1.0,
            seed: 0,
        }
    }
}

impl TexletParams {
    /// Checks the parameters.
    ///
    /// # Errors
    /// [`EcvError::InvalidParameter`] naming the first bad field.
    pub fn validate(&self) -> Result<(), EcvError> {
        let bad =
            |name: &'static str, reason: String| Err(EcvError::InvalidParameter { name, reason });
        if !(self.spacing_px.is_finite() && self.spacing_px >= 2.0) {
            return bad(
                "spacing_px",
                format!("must be >= 2 pixels, got {}", self.spacing_px),
            );
        }
        if !(self.patch_radius_px.is_finite()
            && self.patch_radius_px >= 1.0
            && self.patch_radius_px <= 64.0)
        {
            return bad(
                "patch_radius_px",
                format!("must be in [1, 64] pixels, got {}", self.patch_radius_px),
            );
        }
        if let TextureTest::IntrinsicDimensionality { contrast_scale } = self.texture_test {
            if !(contrast_scale.is_finite() && contrast_scale > 0.0) {
                return bad(
                    "texture_test.contrast_scale",
                    format!("must be > 0, got {contrast_scale}"),
                );
            }
        }
        if self.ransac_iterations == 0 {
            return bad("ransac_iterations", "must be at least 1".into());
        }
        if !(self.inlier_sigmas.is_finite() && self.inlier_sigmas > 0.0) {
            return bad(
                "inlier_sigmas",
                format!("must be > 0, got {}", self.inlier_sigmas),
            );
        }
        if self.min_points < 3 {
            return bad(
                "min_points",
                format!("a plane needs at least 3 points, got {}", self.min_points),
            );
        }
        if !(self.prior_confidence.is_finite() && (0.0..=1.0).contains(&self.prior_confidence)) {
            return bad(
                "prior_confidence",
                format!("must be in [0, 1], got {}", self.prior_confidence),
            );
        }
        self.noise.validate()
    }
}

/// Appearance of a texlet (§4.1.1): the mean colour and HSV histograms.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Appearance {
    /// Mean sRGB colour of the patch (0-255).
    pub mean_rgb: [f64; 3],
    /// Hue histogram: five bins of 72 degrees, normalised to sum 1.
    pub hue: [f64; 5],
    /// Saturation histogram: five bins of 0.2, normalised.
    pub saturation: [f64; 5],
    /// Value histogram: five bins of 0.2, normalised.
    pub value: [f64; 5],
}

/// Intrinsic dimensionality confidences of a patch (they sum to 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct IntrinsicDimensionality {
    /// Homogeneous.
    pub i0d: f64,
    /// Edge-like (one orientation).
    pub i1d: f64,
    /// Textured or corner-like.
    pub i2d: f64,
}

/// A 2D texlet `π^t` (§4.1.1).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Texlet2d {
    /// The grid cell it samples.
    pub cell: usize,
    /// Image position `(x, y)` (pixels: column, row).
    pub pixel: [f64; 2],
    /// Mean colour and HSV histograms; `None` without colour.
    pub appearance: Option<Appearance>,
    /// The texture test's confidences; `None` without colour.
    pub structure: Option<IntrinsicDimensionality>,
    /// The 3D texlet made from it (index into [`TexletLevel::texlets`]), if any.
    pub texlet: Option<usize>,
}

/// A 3D texlet `Π^T` (§4.1.2), sensor frame, metres.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Texlet {
    /// The 2D texlet it was made from (the correspondence `Φ(Π^T) = π^t`; index into
    /// [`TexletLevel::texlets2d`]).
    pub texlet2d: usize,
    /// The grid cell.
    pub cell: usize,
    /// Centroid of the RANSAC inliers (sensor frame, metres).
    pub position: Point3<f64>,
    /// Plane normal, oriented toward the sensor (sensor frame).
    pub normal: UnitVector3<f64>,
    /// Size `s^T = sqrt(λ_max)` of the inliers (metres).
    pub size_m: f64,
    /// Position-normal covariance `Σ_G^T` (sensor frame; rows/columns x y z nx ny nz;
    /// metres^2, metres, unitless).
    pub covariance: Matrix6<f64>,
    /// Confidence `B^T` in `[0, 1]`.
    pub confidence: f64,
    /// Appearance copied from the 2D texlet (`A^T = A^t`).
    pub appearance: Option<Appearance>,
    /// RANSAC inliers.
    pub inliers: usize,
    /// Root-mean-square distance of the inliers to the plane (metres).
    pub rms_m: f64,
    /// The surfling it belongs to (filled by the surfling stage).
    pub surfling: Option<usize>,
}

/// Why cells gave no texlet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct TexletRejections {
    /// Cells whose patch failed the texture test (edge-like).
    pub edge_like: usize,
    /// 2D texlets with too few valid depth points for a 3D texlet.
    pub too_few_points: usize,
    /// 2D texlets whose RANSAC found fewer than `min_points` inliers.
    pub too_few_inliers: usize,
}

/// What a grid cell holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum CellStatus {
    /// A 3D texlet (its index).
    Texlet(usize),
    /// The patch failed the texture test (edge-like).
    EdgeLike,
    /// Too few valid depth points.
    NoDepth,
    /// RANSAC found too few inliers.
    NoPlane,
}

/// The texlet level: 2D texlets, 3D texlets and the grid they were sampled on.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TexletLevel {
    /// The sampling grid.
    pub grid: HexGrid,
    /// 2D texlets, in cell order.
    pub texlets2d: Vec<Texlet2d>,
    /// 3D texlets, in cell order.
    pub texlets: Vec<Texlet>,
    /// The 3D texlet of each grid cell, if any.
    pub texlet_of_cell: Vec<Option<usize>>,
    /// What each grid cell holds.
    pub cell_status: Vec<CellStatus>,
    /// The i1D (edge) confidence of each edge-like cell (0 elsewhere).
    pub edge_confidence: Vec<f64>,
    /// Counts of cells without a texlet, by reason.
    pub rejections: TexletRejections,
}

impl TexletLevel {
    /// The neighbouring relation `R_nb` (§4.1.3): pairs `(i, j)`, `i < j`, of 3D texlets from
    /// neighbouring grid cells.
    pub fn neighbor_pairs(&self) -> Vec<(usize, usize)> {
        let mut out = Vec::with_capacity(self.texlets.len() * 3);
        for (i, t) in self.texlets.iter().enumerate() {
            for n in self.grid.neighbors(t.cell) {
                if let Some(j) = self.texlet_of_cell[n] {
                    if j > i {
                        out.push((i, j));
                    }
                }
            }
        }
        out
    }
}

/// Checks that a range image can carry the hierarchy: organised, arrays of its size, rays
/// known (pinhole or orthographic), colour (if any) registered pixel for pixel.
pub(crate) fn check_image(img: &RangeImage) -> Result<(), EcvError> {
    let n = img.width * img.height;
    if img.points.len() != n || img.valid.len() != n {
        return Err(EcvError::UnusableImage {
            reason: format!(
                "{} x {} grid with {} points and {} validity flags",
                img.width,
                img.height,
                img.points.len(),
                img.valid.len()
            ),
        });
    }
    match img.sensor {
        SensorModel::Pinhole(_) | SensorModel::Orthographic { .. } => {}
        _ => {
            return Err(EcvError::UnusableImage {
                reason: format!(
                    "the hierarchy needs a pinhole or orthographic sensor model, got {}",
                    img.sensor.kind()
                ),
            })
        }
    }
    if let Some(c) = &img.colors {
        if c.len() != n {
            return Err(EcvError::UnusableImage {
                reason: format!("{} colours for {n} pixels", c.len()),
            });
        }
    }
    Ok(())
}

fn patch_offsets(radius: f64) -> Vec<(isize, isize)> {
    let r = radius.floor() as isize;
    let mut v = Vec::new();
    for dy in -r..=r {
        for dx in -r..=r {
            if ((dx * dx + dy * dy) as f64) <= radius * radius {
                v.push((dx, dy));
            }
        }
    }
    v
}

/// Running first and second moments of 3D points (for PCA without storing them twice).
#[derive(Clone, Copy, Default)]
struct Moments {
    n: f64,
    s: Vector3<f64>,
    ss: [f64; 6],
}

impl Moments {
    #[inline]
    fn add(&mut self, p: &Vector3<f64>) {
        self.n += 1.0;
        self.s += p;
        self.ss[0] += p.x * p.x;
        self.ss[1] += p.x * p.y;
        self.ss[2] += p.x * p.z;
        self.ss[3] += p.y * p.y;
        self.ss[4] += p.y * p.z;
        self.ss[5] += p.z * p.z;
    }

    /// Centroid and covariance (divided by n).
    fn centroid_cov(&self) -> (Vector3<f64>, Matrix3<f64>) {
        let m = self.s / self.n;
        let c = |k: usize, a: f64, b: f64| self.ss[k] / self.n - a * b;
        let cov = Matrix3::new(
            c(0, m.x, m.x),
            c(1, m.x, m.y),
            c(2, m.x, m.z),
            c(1, m.x, m.y),
            c(3, m.y, m.y),
            c(4, m.y, m.z),
            c(2, m.x, m.z),
            c(4, m.y, m.z),
            c(5, m.z, m.z),
        );
        (m, cov)
    }
}

/// Plane of points by PCA: centroid, eigenvalues (ascending) and eigenvectors.
fn pca(points: &[Vector3<f64>], idx: &[usize]) -> (Vector3<f64>, [f64; 3], [Vector3<f64>; 3]) {
    let mut m = Moments::default();
    for &i in idx {
        m.add(&points[i]);
    }
    let (c, cov) = m.centroid_cov();
    let e = symmetric_eigen3(&cov);
    (c, e.values, e.vectors)
}

fn structure_and_appearance(
    grey: &[f32],
    colors: &[[u8; 4]],
    w: usize,
    h: usize,
    center: (isize, isize),
    offsets: &[(isize, isize)],
) -> (Appearance, [f64; 3]) {
    let (mut jxx, mut jxy, mut jyy, mut ng) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut sum = [0.0f64; 3];
    let mut hist = [[0.0f64; 5]; 3];
    let mut n = 0.0f64;
    for &(dx, dy) in offsets {
        let (x, y) = (center.0 + dx, center.1 + dy);
        if x < 0 || y < 0 || x >= w as isize || y >= h as isize {
            continue;
        }
        let (x, y) = (x as usize, y as usize);
        let i = y * w + x;
        let c = colors[i];
        let rgb = [f64::from(c[0]), f64::from(c[1]), f64::from(c[2])];
        for k in 0..3 {
            sum[k] += rgb[k];
        }
        let hsv = rgb_to_hsv(rgb);
        hist[0][((hsv[0] / 72.0) as usize).min(4)] += 1.0;
        hist[1][((hsv[1] * 5.0) as usize).min(4)] += 1.0;
        hist[2][((hsv[2] * 5.0) as usize).min(4)] += 1.0;
        n += 1.0;
        if x > 0 && y > 0 && x + 1 < w && y + 1 < h {
            let gx = 0.5 * f64::from(grey[i + 1] - grey[i - 1]);
            let gy = 0.5 * f64::from(grey[i + w] - grey[i - w]);
            jxx += gx * gx;
            jxy += gx * gy;
            jyy += gy * gy;
            ng += 1.0;
        }
    }
    let n = n.max(1.0);
    let ng = ng.max(1.0);
    let app = Appearance {
        mean_rgb: sum.map(|s| s / n),
        hue: hist[0].map(|v| v / n),
        saturation: hist[1].map(|v| v / n),
        value: hist[2].map(|v| v / n),
    };
    let (jxx, jxy, jyy) = (jxx / ng, jxy / ng, jyy / ng);
    let tr = jxx + jyy;
    let disc = ((jxx - jyy).powi(2) + 4.0 * jxy * jxy).sqrt();
    let coherence = if tr > 0.0 { disc / tr } else { 0.0 };
    (app, [tr.sqrt(), coherence, 0.0])
}

/// The unit direction along which pixel `i`'s depth is measured (its ray).
fn ray_dir(sensor: &SensorModel, p: &Point3<f64>) -> Vector3<f64> {
    match sensor {
        SensorModel::Orthographic { .. } => Vector3::z(),
        _ => p.coords.normalize(),
    }
}

/// Normalised radius of pixel `(x, y)` from the principal point (0 for orthographic).
fn radius_of(sensor: &SensorModel, x: f64, y: f64) -> f64 {
    match sensor {
        SensorModel::Pinhole(k) => ((x - k.cx) / k.fx).hypot((y - k.cy) / k.fy),
        _ => 0.0,
    }
}

enum CellOutcome {
    EdgeLike(usize, f64),
    Texlet2dOnly(Texlet2d, Rejection),
    Full(Texlet2d, Box<Texlet>),
}

#[derive(Clone, Copy)]
enum Rejection {
    TooFewPoints,
    TooFewInliers,
}

/// Extracts the 2D and 3D texlets of a range image (module docs). Colour comes from
/// `img.colors` (registered per pixel); without it appearance is absent and there is no
/// texture test.
///
/// An image without valid depth gives 2D texlets (with colour) and no 3D texlet. Results
/// do not depend on the number of threads (every cell has its own random stream).
///
/// # Errors
/// [`EcvError::InvalidParameter`] for bad parameters; [`EcvError::UnusableImage`] for an
/// image without rays or with inconsistent arrays.
pub fn extract_texlets(img: &RangeImage, params: &TexletParams) -> Result<TexletLevel, EcvError> {
    params.validate()?;
    check_image(img)?;
    let (w, h) = (img.width, img.height);
    let grid = HexGrid::new(w, h, params.spacing_px);
    let offsets = patch_offsets(params.patch_radius_px);
    let grey: Option<Vec<f32>> = img.colors.as_ref().map(|c| {
        c.par_iter()
            .map(|p| 0.299 * f32::from(p[0]) + 0.587 * f32::from(p[1]) + 0.114 * f32::from(p[2]))
            .collect()
    });
    // Standard normal deviates for the Monte Carlo step, drawn once per frame from the seed;
    // each texlet reads a window of distinct consecutive deviates from a random offset
    // (drawing them per texlet with ChaCha8 and the ziggurat took 70 % of the texlet level's
    // time: 74 of 107 ms on a 640 x 480 frame).
    let table_len = (params.monte_carlo_samples * offsets.len() * 4).max(1024);
    let mut table_rng = ChaCha8Rng::seed_from_u64(params.seed ^ 0x5EED_7AB1E);
    let normal_table: Vec<f64> = (0..table_len)
        .map(|_| table_rng.sample::<f64, _>(StandardNormal))
        .collect();
    let outcomes: Vec<CellOutcome> = (0..grid.len())
        .into_par_iter()
        .map(|cell| {
            let (r, c) = grid.row_col(cell);
            let pixel = grid.center(r, c);
            let center = (pixel[0].round() as isize, pixel[1].round() as isize);
            let (appearance, structure) = match (&grey, &img.colors) {
                (Some(g), Some(colors)) => {
                    let (app, [m, coh, _]) =
                        structure_and_appearance(g, colors, w, h, center, &offsets);
                    let s = match params.texture_test {
                        TextureTest::IntrinsicDimensionality { contrast_scale } => {
                            let mn = m / (m + contrast_scale);
                            Some(IntrinsicDimensionality {
                                i0d: 1.0 - mn,
                                i1d: mn * coh,
                                i2d: mn * (1.0 - coh),
                            })
                        }
                        TextureTest::None => None,
                    };
                    (Some(app), s)
                }
                _ => (None, None),
            };
            if let Some(s) = &structure {
                if s.i1d > s.i0d && s.i1d > s.i2d {
                    return CellOutcome::EdgeLike(cell, s.i1d);
                }
            }
            let t2 = Texlet2d {
                cell,
                pixel,
                appearance,
                structure,
                texlet: None,
            };
            match texlet3d(img, params, &normal_table, &offsets, cell, center, pixel) {
                Ok(mut t) => {
                    t.appearance = appearance;
                    CellOutcome::Full(t2, Box::new(t))
                }
                Err(rej) => CellOutcome::Texlet2dOnly(t2, rej),
            }
        })
        .collect();
    let mut level = TexletLevel {
        texlet_of_cell: vec![None; grid.len()],
        cell_status: vec![CellStatus::NoDepth; grid.len()],
        edge_confidence: vec![0.0; grid.len()],
        grid,
        texlets2d: Vec::new(),
        texlets: Vec::new(),
        rejections: TexletRejections::default(),
    };
    for o in outcomes {
        match o {
            CellOutcome::EdgeLike(cell, i1d) => {
                level.rejections.edge_like += 1;
                level.cell_status[cell] = CellStatus::EdgeLike;
                level.edge_confidence[cell] = i1d;
            }
            CellOutcome::Texlet2dOnly(t2, rej) => {
                match rej {
                    Rejection::TooFewPoints => level.rejections.too_few_points += 1,
                    Rejection::TooFewInliers => {
                        level.rejections.too_few_inliers += 1;
                        level.cell_status[t2.cell] = CellStatus::NoPlane;
                    }
                }
                level.texlets2d.push(t2);
            }
            CellOutcome::Full(mut t2, mut t) => {
                let i2 = level.texlets2d.len();
                let i3 = level.texlets.len();
                t2.texlet = Some(i3);
                t.texlet2d = i2;
                level.texlet_of_cell[t.cell] = Some(i3);
                level.cell_status[t.cell] = CellStatus::Texlet(i3);
                level.texlets2d.push(t2);
                level.texlets.push(*t);
            }
        }
    }
    Ok(level)
}

fn texlet3d(
    img: &RangeImage,
    params: &TexletParams,
    normals: &[f64],
    offsets: &[(isize, isize)],
    cell: usize,
    center: (isize, isize),
    pixel: [f64; 2],
) -> Result<Texlet, Rejection> {
    let (w, h) = (img.width as isize, img.height as isize);
    let mut pts: Vec<Vector3<f64>> = Vec::with_capacity(offsets.len());
    let mut in_image = 0usize;
    for &(dx, dy) in offsets {
        let (x, y) = (center.0 + dx, center.1 + dy);
        if x < 0 || y < 0 || x >= w || y >= h {
            continue;
        }
        in_image += 1;
        let i = (y * w + x) as usize;
        let p = img.points[i];
        if img.valid[i] && p.coords.iter().all(|v| v.is_finite()) && p.z > 0.0 {
            pts.push(p.coords);
        }
    }
    if pts.len() < params.min_points {
        return Err(Rejection::TooFewPoints);
    }
    let mean_z = pts.iter().map(|p| p.z).sum::<f64>() / pts.len() as f64;
    let rho = radius_of(&img.sensor, pixel[0], pixel[1]);
    let thr = params.inlier_sigmas * params.noise.sigma_m(mean_z, rho);
    let mut rng = ChaCha8Rng::seed_from_u64(
        params
            .seed
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(cell as u64),
    );
    let n = pts.len();
    let mut best_count = 0usize;
    let mut best_plane = (Vector3::z(), 0.0);
    // Adaptive stopping (Hartley and Zisserman, Alg. 4.5): after an iteration with inlier
    // ratio w, `log(1 - 0.99) / log(1 - w^3)` iterations find an all-inlier sample with
    // probability 0.99; `ransac_iterations` caps it. A clean patch stops after 2-3.
    let mut needed = params.ransac_iterations;
    let mut it = 0;
    while it < needed.min(params.ransac_iterations) {
        it += 1;
        let a = rng.random_range(0..n);
        let b = rng.random_range(0..n);
        let c = rng.random_range(0..n);
        if a == b || b == c || a == c {
            continue;
        }
        let nrm = (pts[b] - pts[a]).cross(&(pts[c] - pts[a]));
        let len = nrm.norm();
        if len < 1e-12 {
            continue;
        }
        let nrm = nrm / len;
        let d = nrm.dot(&pts[a]);
        let count = pts.iter().filter(|p| (nrm.dot(p) - d).abs() < thr).count();
        if count > best_count {
            best_count = count;
            best_plane = (nrm, d);
            let w = count as f64 / n as f64;
            let miss = 1.0 - w * w * w;
            needed = if miss <= 1e-9 {
                it
            } else {
                ((0.01f64).ln() / miss.ln()).ceil().max(1.0) as usize
            };
        }
    }
    if best_count < 3 {
        return Err(Rejection::TooFewInliers);
    }
    let select = |nrm: &Vector3<f64>, d: f64| -> Vec<usize> {
        (0..n)
            .filter(|&i| (nrm.dot(&pts[i]) - d).abs() < thr)
            .collect()
    };
    let mut inliers = select(&best_plane.0, best_plane.1);
    let (mut c, mut vals, mut vecs) = pca(&pts, &inliers);
    // One refit: the inliers of the PCA plane (RANSAC's three-point plane is noisier).
    let refit = select(&vecs[0], vecs[0].dot(&c));
    if refit.len() >= params.min_points {
        inliers = refit;
        (c, vals, vecs) = pca(&pts, &inliers);
    }
    if inliers.len() < params.min_points || !vals.iter().all(|v| v.is_finite()) {
        return Err(Rejection::TooFewInliers);
    }
    let position = Point3::from(c);
    let toward = img.sensor.toward_sensor(&position);
    let mut normal = vecs[0];
    if normal.dot(&toward) < 0.0 {
        normal = -normal;
    }
    let rms = (vals[0].max(0.0)).sqrt();
    let covariance =
        monte_carlo_covariance(img, params, &pts, &inliers, &normal, normals, &mut rng);
    let confidence =
        params.prior_confidence * (inliers.len() as f64 / in_image.max(1) as f64).min(1.0);
    Ok(Texlet {
        texlet2d: 0,
        cell,
        position,
        normal: UnitVector3::new_normalize(normal),
        size_m: vals[2].max(0.0).sqrt(),
        covariance,
        confidence,
        appearance: None,
        inliers: inliers.len(),
        rms_m: rms,
        surfling: None,
    })
}

/// The adjugate (transposed cofactor matrix) of a 3 x 3 matrix: `adj(A) A = det(A) I`.
fn adjugate(a: &Matrix3<f64>) -> Matrix3<f64> {
    let m = |r: usize, c: usize| a[(r, c)];
    let cof =
        |r0: usize, r1: usize, c0: usize, c1: usize| m(r0, c0) * m(r1, c1) - m(r0, c1) * m(r1, c0);
    Matrix3::new(
        cof(1, 2, 1, 2),
        -cof(0, 2, 1, 2),
        cof(0, 1, 1, 2),
        -cof(1, 2, 0, 2),
        cof(0, 2, 0, 2),
        -cof(0, 1, 0, 2),
        cof(1, 2, 0, 1),
        -cof(0, 2, 0, 1),
        cof(0, 1, 0, 1),
    )
}

/// Monte Carlo covariance of (centroid, normal) of the inliers under the depth noise model:
/// each sample moves every inlier along its ray by `sigma(z, rho) * N(0, 1)` (deviates from
/// `normals`, read from a random offset) and refits by PCA; normals are signed like
/// `nominal`.
fn monte_carlo_covariance(
    img: &RangeImage,
    params: &TexletParams,
    pts: &[Vector3<f64>],
    inliers: &[usize],
    nominal: &Vector3<f64>,
    normals: &[f64],
    rng: &mut ChaCha8Rng,
) -> Matrix6<f64> {
    let samples = params.monte_carlo_samples;
    if samples < 2 {
        return Matrix6::zeros();
    }
    let steps: Vec<Vector3<f64>> = inliers
        .iter()
        .map(|&i| {
            let p = Point3::from(pts[i]);
            let (x, y) = img
                .sensor
                .project(&p)
                .map(|q| (q.x, q.y))
                .unwrap_or((0.0, 0.0));
            let rho = radius_of(&img.sensor, x, y);
            ray_dir(&img.sensor, &p) * params.noise.sigma_m(p.z, rho)
        })
        .collect();
    let mut draws: Vec<Vector6<f64>> = Vec::with_capacity(samples);
    let mut at = rng.random_range(0..normals.len());
    for _ in 0..samples {
        let mut m = Moments::default();
        for (k, &i) in inliers.iter().enumerate() {
            let e = normals[at];
            at = if at + 1 == normals.len() { 0 } else { at + 1 };
            m.add(&(pts[i] + steps[k] * e));
        }
        let (c, cov) = m.centroid_cov();
        // The smallest eigenvector by inverse iteration from the nominal normal: the
        // adjugate has the same eigenvectors with eigenvalues l1 l2, l0 l2, l0 l1, so one
        // product shrinks the other directions by l0 / l1 (about 1e-4 on a texlet); two
        // products are exact to rounding and 8x cheaper than the closed-form solver.
        let adj = adjugate(&cov);
        let mut nrm = *nominal;
        for _ in 0..2 {
            let next = adj * nrm;
            let len = next.norm();
            if !(len.is_finite() && len > 0.0) {
                break;
            }
            nrm = next / len;
        }
        if nrm.dot(nominal) < 0.0 {
            nrm = -nrm;
        }
        draws.push(Vector6::new(c.x, c.y, c.z, nrm.x, nrm.y, nrm.z));
    }
    let mean = draws.iter().sum::<Vector6<f64>>() / samples as f64;
    let mut cov = Matrix6::zeros();
    for d in &draws {
        let e = d - mean;
        cov += e * e.transpose();
    }
    cov / (samples as f64 - 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adjugate_times_matrix_is_the_determinant() {
        let a = Matrix3::new(2.0, 0.3, -0.5, 0.3, 1.5, 0.2, -0.5, 0.2, 0.9);
        let p = adjugate(&a) * a;
        let d = a.determinant();
        assert!((p - Matrix3::identity() * d).norm() < 1e-12, "{p}");
    }

    #[test]
    fn patch_offsets_cover_a_disc() {
        let o = patch_offsets(6.0);
        assert_eq!(o.len(), 113, "lattice points within radius 6");
        assert!(o.contains(&(6, 0)) && !o.contains(&(5, 5)));
    }

    #[test]
    fn bad_parameters_are_named() {
        let p = TexletParams {
            min_points: 2,
            ..Default::default()
        };
        assert!(matches!(
            p.validate(),
            Err(EcvError::InvalidParameter {
                name: "min_points",
                ..
            })
        ));
        let p = TexletParams {
            spacing_px: f64::NAN,
            ..Default::default()
        };
        assert!(p.validate().is_err());
    }
}
