//! Range-sensor models that ray-cast a [`Scene`] through its BVHs: a pinhole camera, an
//! orthographic grid and a scanning laser-stripe triangulation sensor, with seeded noise.
//!
//! # Sensor geometry (sensor frame: x right, y down, z forward)
//! - [`SimSensor::Pinhole`]: pixel `(row, col)` casts from the origin along
//!   `((col - cx)/fx, (row - cy)/fy, 1)` normalised (OpenCV convention, as
//!   `marr_geom::SensorModel::Pinhole`).
//! - [`SimSensor::Orthographic`]: pixel `(row, col)` casts from `(x0 + col dx, y0 + row dy,
//!   0)` along `+z` (as `marr_geom::SensorModel::Orthographic`); surfaces behind the `z = 0`
//!   plane are not seen.
//! - [`SimSensor::Triangulation`]: a laser at the sensor origin sweeps a plane of light
//!   about the sensor `x` axis (a Minolta-Vivid-like layout: horizontal stripe, vertical
//!   sweep, camera below the laser). Row `r` is one laser step: the light plane contains the
//!   `x` axis and the direction `(0, sin a_r, cos a_r)`, with the sweep angle `a_r` going
//!   linearly from `sweep_start_rad` (row 0) to `sweep_end_rad` (last row). Column `c` is a
//!   point on the stripe at fan angle `b_c` from `-fan_half_angle_rad` to
//!   `+fan_half_angle_rad`: the laser ray is `(sin b_c, cos b_c sin a_r, cos b_c cos a_r)`.
//!   The camera sits at `(0, baseline_m, 0)`. A surface point is measured only if the laser
//!   ray reaches it first (it is lit) **and** the segment from it to the camera is free and
//!   leaves the surface on the laser's side (the camera sees it): points the camera cannot
//!   see are the [`PixelStatus::CameraShadow`] pixels, and points the laser cannot reach are
//!   never sampled, which leaves the laser-shadow gap behind a step. The image is stored
//!   with [`SensorModel::Scanner`] (the rays are not a pinhole), points in the sensor frame.
//!
//! # Noise ([`NoiseModel`]), in this order per pixel
//! 1. **Grazing dropout**: with incidence angle `g` between the ray and the surface normal,
//!    the return is lost with probability 0 below `start_angle_rad`, 1 above
//!    `full_angle_rad`, linear in between.
//! 2. **Mixed pixels**: a pixel is at a depth edge when a 4-neighbour's noise-free range
//!    differs from its own by more than `edge_threshold_m`; such a pixel becomes, with
//!    `probability`, the blend `w r_own + (1 - w) r_nb` (`w` uniform in `(0, 1)`) with the
//!    neighbour of the largest jump, as a beam straddling the edge returns (flying pixels
//!    of time-of-flight sensors). Pixels away from edges are never mixed.
//! 3. **Gaussian range noise** along the ray, standard deviation
//!    `sqrt(gaussian_sigma_m^2 + (s_z / d_z)^2)` where `s_z = a + b z^2` is the optional
//!    depth-proportional depth noise (`z` the sensor-frame depth, `d_z` the ray's `z`
//!    component, so `s_z / d_z` is that depth noise measured along the ray).
//! 4. **Quantisation**: the depth `z` is rounded to a multiple of `quantisation_m` and the
//!    point moved along its ray to that depth (the range itself when `d_z <= 0`).
//!
//! Each pixel draws from its own `ChaCha8Rng` seeded with `seed` on stream `pixel index`,
//! so an image does not depend on the thread count or the pixel order.
//!
//! # Written by hand
//! Ray generation and the noise steps (a few lines each); the normal distribution comes
//! from `rand_distr`, random streams from `rand_chacha`, parallel rows from `rayon`.

use crate::analytic::SimError;
use crate::scene::{Scene, SceneHit, SimScan};
use marr_geom::{Isometry3, PinholeIntrinsics, Point3, RangeImage, SensorModel, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

/// A laser-stripe triangulation scanner (module docs for the geometry).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TriangulationSensor {
    /// Points per stripe (columns).
    pub width: usize,
    /// Laser steps (rows).
    pub height: usize,
    /// Sweep angle of row 0 about the sensor x axis (radians; + tilts the plane toward +y).
    pub sweep_start_rad: f64,
    /// Sweep angle of the last row (radians).
    pub sweep_end_rad: f64,
    /// Half the fan angle of the stripe (radians, in `(0, pi/2)`).
    pub fan_half_angle_rad: f64,
    /// Distance of the camera from the laser along the sensor `+y` axis (metres, non-zero).
    pub baseline_m: f64,
    /// Farthest measured range (metres).
    pub max_range_m: f64,
}

impl Default for TriangulationSensor {
    /// 256 x 256 samples, a +-15 degree sweep and fan, a 0.2 m baseline, 3 m range
    /// (a desktop striper at roughly 1 m stand-off).
    fn default() -> Self {
        let a = 15f64.to_radians();
        Self {
            width: 256,
            height: 256,
            sweep_start_rad: -a,
            sweep_end_rad: a,
            fan_half_angle_rad: a,
            baseline_m: 0.2,
            max_range_m: 3.0,
        }
    }
}

/// A simulated range sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SimSensor {
    /// Perspective camera (OpenCV intrinsics, pixels).
    Pinhole {
        /// Intrinsics.
        intrinsics: PinholeIntrinsics,
        /// Columns.
        width: usize,
        /// Rows.
        height: usize,
    },
    /// Parallel rays along `+z` from the grid `(x0 + col dx, y0 + row dy, 0)` (metres).
    Orthographic {
        /// x of column 0 (metres).
        x0: f64,
        /// y of row 0 (metres).
        y0: f64,
        /// Column spacing (metres, non-zero).
        dx: f64,
        /// Row spacing (metres, non-zero).
        dy: f64,
        /// Columns.
        width: usize,
        /// Rows.
        height: usize,
    },
    /// Scanning laser-stripe triangulation.
    Triangulation(TriangulationSensor),
}

impl SimSensor {
    /// A 640 x 480 PrimeSense-intrinsics pinhole camera.
    pub const PRIMESENSE_VGA: SimSensor = SimSensor::Pinhole {
        intrinsics: PinholeIntrinsics::PRIMESENSE,
        width: 640,
        height: 480,
    };

    /// `(width, height)` of the image.
    pub fn size(&self) -> (usize, usize) {
        match self {
            SimSensor::Pinhole { width, height, .. }
            | SimSensor::Orthographic { width, height, .. } => (*width, *height),
            SimSensor::Triangulation(t) => (t.width, t.height),
        }
    }

    /// The `marr_geom` sensor model the image is stored with.
    pub fn sensor_model(&self) -> SensorModel {
        match self {
            SimSensor::Pinhole { intrinsics, .. } => SensorModel::Pinhole(*intrinsics),
            SimSensor::Orthographic { x0, y0, dx, dy, .. } => SensorModel::Orthographic {
                x0: *x0,
                y0: *y0,
                dx: *dx,
                dy: *dy,
            },
            SimSensor::Triangulation(t) => SensorModel::Scanner {
                description: format!(
                    "marr-sim laser-stripe triangulation: sweep {:.6}..{:.6} rad about x, \
                     fan +-{:.6} rad, camera at (0, {:.6}, 0) m",
                    t.sweep_start_rad, t.sweep_end_rad, t.fan_half_angle_rad, t.baseline_m
                ),
            },
        }
    }

    /// Checks sizes and parameters.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] naming the offending field.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad =
            |name: &'static str, reason: String| Err(SimError::InvalidParameter { name, reason });
        let (w, h) = self.size();
        if w == 0 || h == 0 || w.checked_mul(h).is_none_or(|n| n > 1 << 28) {
            return bad("width/height", format!("{w} x {h}"));
        }
        match self {
            SimSensor::Pinhole { intrinsics: k, .. } => {
                if ![k.fx, k.fy, k.cx, k.cy].iter().all(|v| v.is_finite())
                    || k.fx == 0.0
                    || k.fy == 0.0
                {
                    return bad("intrinsics", format!("{k:?}"));
                }
            }
            SimSensor::Orthographic { x0, y0, dx, dy, .. } => {
                if ![x0, y0, dx, dy].iter().all(|v| v.is_finite()) || *dx == 0.0 || *dy == 0.0 {
                    return bad(
                        "orthographic grid",
                        format!("x0 {x0} y0 {y0} dx {dx} dy {dy}"),
                    );
                }
            }
            SimSensor::Triangulation(t) => {
                let half = std::f64::consts::FRAC_PI_2;
                if !(t.sweep_start_rad.is_finite()
                    && t.sweep_end_rad.is_finite()
                    && t.sweep_start_rad.abs() < half
                    && t.sweep_end_rad.abs() < half)
                {
                    return bad(
                        "sweep",
                        format!("{}..{}", t.sweep_start_rad, t.sweep_end_rad),
                    );
                }
                if !(t.fan_half_angle_rad > 0.0 && t.fan_half_angle_rad < half) {
                    return bad("fan_half_angle_rad", format!("{}", t.fan_half_angle_rad));
                }
                if !(t.baseline_m.is_finite() && t.baseline_m != 0.0) {
                    return bad("baseline_m", format!("{}", t.baseline_m));
                }
                if t.max_range_m.is_nan() || t.max_range_m <= 0.0 {
                    return bad("max_range_m", format!("{}", t.max_range_m));
                }
            }
        }
        Ok(())
    }

    /// The ray of pixel `(row, col)` in the sensor frame: origin and unit direction.
    pub fn ray(&self, row: usize, col: usize) -> (Point3<f64>, Vector3<f64>) {
        let (u, v) = (col as f64, row as f64);
        match self {
            SimSensor::Pinhole { intrinsics: k, .. } => (
                Point3::origin(),
                Vector3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0).normalize(),
            ),
            SimSensor::Orthographic { x0, y0, dx, dy, .. } => {
                (Point3::new(x0 + u * dx, y0 + v * dy, 0.0), Vector3::z())
            }
            SimSensor::Triangulation(t) => {
                let lerp = |a: f64, b: f64, i: usize, n: usize| {
                    if n <= 1 {
                        0.5 * (a + b)
                    } else {
                        a + (b - a) * i as f64 / (n - 1) as f64
                    }
                };
                let a = lerp(t.sweep_start_rad, t.sweep_end_rad, row, t.height);
                let b = lerp(-t.fan_half_angle_rad, t.fan_half_angle_rad, col, t.width);
                (
                    Point3::origin(),
                    Vector3::new(b.sin(), b.cos() * a.sin(), b.cos() * a.cos()),
                )
            }
        }
    }

    fn max_range(&self) -> f64 {
        match self {
            SimSensor::Triangulation(t) => t.max_range_m,
            _ => f64::INFINITY,
        }
    }
}

/// Depth-proportional noise `sigma_z = a_m + b_per_m * z^2` (metres; `z` the depth).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthProportionalNoise {
    /// Constant term (metres).
    pub a_m: f64,
    /// Quadratic coefficient (1/metre).
    pub b_per_m: f64,
}

impl DepthProportionalNoise {
    /// Kinect v1 (PrimeSense) depth noise, `sigma_z = 1.425e-3 z^2` (Khoshelham and Elberink
    /// 2012, "Accuracy and resolution of Kinect depth data", Sensors 12(2), eq. 9 fit).
    pub const KINECT_V1: DepthProportionalNoise = DepthProportionalNoise {
        a_m: 0.0,
        b_per_m: 1.425e-3,
    };
}

/// Loss of returns at grazing incidence (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GrazingDropout {
    /// Incidence angle (ray vs surface normal) where dropouts begin (radians).
    pub start_angle_rad: f64,
    /// Incidence angle at and beyond which every return is lost (radians, `> start`).
    pub full_angle_rad: f64,
}

/// Mixed pixels at depth edges (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MixedPixels {
    /// Probability that an edge pixel is mixed.
    pub probability: f64,
    /// Range jump to a 4-neighbour that makes a pixel an edge pixel (metres).
    pub edge_threshold_m: f64,
}

/// The noise of a simulated sensor (module docs); `Default` is noise-free.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NoiseModel {
    /// Standard deviation of Gaussian noise along the ray (metres).
    pub gaussian_sigma_m: f64,
    /// Optional depth-proportional depth noise.
    pub depth_proportional: Option<DepthProportionalNoise>,
    /// Depth quantisation step (metres; 0 = none).
    pub quantisation_m: f64,
    /// Optional grazing-angle dropouts.
    pub grazing_dropout: Option<GrazingDropout>,
    /// Optional mixed pixels at depth edges.
    pub mixed_pixels: Option<MixedPixels>,
    /// Seed of every random draw.
    pub seed: u64,
}

impl NoiseModel {
    /// An ABW-like structured-light scanner (the ABW images of the Hoover et al. 1996
    /// segmentation comparison): seed 003 (Fitzgibbon, Eggert and Fisher) needed an inlier
    /// distance `tau` of 1 mm on those images, with `tau` chosen so that ~95% of points lie
    /// within it, i.e. `sigma ~ tau / 1.96 ~ 0.5 mm`; returns fade beyond 60 degrees of
    /// incidence and vanish at 80 (the `theta = 80` degree normal threshold of seed 003).
    /// Triangulation sensors shadow edges rather than mix them: no mixed pixels.
    pub fn abw_like(seed: u64) -> Self {
        Self {
            gaussian_sigma_m: 0.5e-3,
            grazing_dropout: Some(GrazingDropout {
                start_angle_rad: 60f64.to_radians(),
                full_angle_rad: 80f64.to_radians(),
            }),
            seed,
            ..Default::default()
        }
    }

    /// A Perceptron-like time-of-flight scanner (the Perceptron images of the same
    /// comparison): seed 003 needed `tau = 4 mm` there, so `sigma ~ 2 mm`; an amplitude-
    /// modulated beam straddling a depth edge returns a blend (mixed pixels, probability 0.5
    /// at jumps over 1 cm); returns fade from 70 to 88 degrees of incidence.
    pub fn perceptron_like(seed: u64) -> Self {
        Self {
            gaussian_sigma_m: 2e-3,
            grazing_dropout: Some(GrazingDropout {
                start_angle_rad: 70f64.to_radians(),
                full_angle_rad: 88f64.to_radians(),
            }),
            mixed_pixels: Some(MixedPixels {
                probability: 0.5,
                edge_threshold_m: 0.01,
            }),
            seed,
            ..Default::default()
        }
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] naming the offending field.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad =
            |name: &'static str, v: String| Err(SimError::InvalidParameter { name, reason: v });
        let nonneg = |x: f64| x.is_finite() && x >= 0.0;
        if !nonneg(self.gaussian_sigma_m) {
            return bad("gaussian_sigma_m", format!("{}", self.gaussian_sigma_m));
        }
        if !nonneg(self.quantisation_m) {
            return bad("quantisation_m", format!("{}", self.quantisation_m));
        }
        if let Some(d) = self.depth_proportional {
            if !(nonneg(d.a_m) && nonneg(d.b_per_m)) {
                return bad("depth_proportional", format!("{d:?}"));
            }
        }
        if let Some(g) = self.grazing_dropout {
            let ok = g.start_angle_rad.is_finite()
                && g.full_angle_rad.is_finite()
                && g.start_angle_rad >= 0.0
                && g.full_angle_rad > g.start_angle_rad;
            if !ok {
                return bad("grazing_dropout", format!("{g:?}"));
            }
        }
        if let Some(m) = self.mixed_pixels {
            if !((0.0..=1.0).contains(&m.probability)
                && m.edge_threshold_m > 0.0
                && m.edge_threshold_m.is_finite())
            {
                return bad("mixed_pixels", format!("{m:?}"));
            }
        }
        Ok(())
    }

    fn is_noisy(&self) -> bool {
        *self
            != NoiseModel {
                seed: self.seed,
                ..Default::default()
            }
    }
}

/// What happened at one pixel of a [`SimScan`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum PixelStatus {
    /// The ray hits nothing (within range).
    NoHit = 0,
    /// A return was measured.
    Measured = 1,
    /// A return was measured as a blend of two depths (mixed pixel).
    Mixed = 2,
    /// The ray hits a surface, but the return was lost at grazing incidence.
    GrazingDropout = 3,
    /// Triangulation: the laser lights the surface but the camera cannot see it.
    CameraShadow = 4,
    /// The noisy range fell behind the sensor (non-positive); dropped.
    Rejected = 5,
}

impl PixelStatus {
    /// Every status, in discriminant order.
    pub const ALL: [PixelStatus; 6] = [
        PixelStatus::NoHit,
        PixelStatus::Measured,
        PixelStatus::Mixed,
        PixelStatus::GrazingDropout,
        PixelStatus::CameraShadow,
        PixelStatus::Rejected,
    ];

    /// Whether the pixel holds a point.
    pub fn is_valid(self) -> bool {
        matches!(self, PixelStatus::Measured | PixelStatus::Mixed)
    }
}

/// The noise-free result of one pixel's ray.
#[derive(Clone, Copy)]
struct CleanPixel {
    hit: Option<SceneHit>,
    shadow: bool,
}

/// Scans `scene` with `sensor` placed at `world_from_sensor` (module docs).
///
/// # Errors
/// [`SimError::InvalidParameter`] for an invalid sensor, noise model or non-finite pose.
pub fn scan_scene(
    scene: &Scene,
    sensor: &SimSensor,
    world_from_sensor: &Isometry3<f64>,
    noise: &NoiseModel,
) -> Result<SimScan, SimError> {
    sensor.validate()?;
    noise.validate()?;
    if !world_from_sensor
        .to_homogeneous()
        .iter()
        .all(|v| v.is_finite())
    {
        return Err(SimError::InvalidParameter {
            name: "world_from_sensor",
            reason: "non-finite pose".into(),
        });
    }
    let (w, h) = sensor.size();
    let t_max = sensor.max_range();
    let camera_w = match sensor {
        SimSensor::Triangulation(t) => {
            Some(world_from_sensor * Point3::new(0.0, t.baseline_m, 0.0))
        }
        _ => None,
    };
    // Pass 1: noise-free rays, row-parallel.
    let clean: Vec<CleanPixel> = (0..h)
        .into_par_iter()
        .flat_map_iter(|row| {
            (0..w).map(move |col| {
                let (o_s, d_s) = sensor.ray(row, col);
                let o = world_from_sensor * o_s;
                let d = world_from_sensor.rotation * d_s;
                let hit = scene.intersect(&o, &d, t_max);
                let shadow = match (hit, camera_w) {
                    (Some(hit), Some(cam)) => !camera_sees(scene, &hit, &d, &cam),
                    _ => false,
                };
                CleanPixel { hit, shadow }
            })
        })
        .collect();
    let sensor_from_world = world_from_sensor.inverse();
    let stride = scene.label_stride();
    let n = w * h;
    let mut image = RangeImage::new(w, h, sensor.sensor_model());
    image.world_from_sensor = *world_from_sensor;
    let true_range: Vec<f64> = clean
        .iter()
        .map(|c| c.hit.map_or(f64::NAN, |hit| hit.t))
        .collect();
    let noisy = noise.is_noisy();
    // Pass 2: per-pixel noise, each pixel on its own random stream.
    let out: Vec<(Point3<f64>, PixelStatus)> = (0..n)
        .into_par_iter()
        .map(|i| {
            let c = &clean[i];
            let (row, col) = (i / w, i % w);
            let nan = Point3::new(f64::NAN, f64::NAN, f64::NAN);
            let Some(hit) = c.hit else {
                return (nan, PixelStatus::NoHit);
            };
            if c.shadow {
                return (nan, PixelStatus::CameraShadow);
            }
            let (o_s, d_s) = sensor.ray(row, col);
            let mut r = hit.t;
            if !noisy {
                return (o_s + d_s * r, PixelStatus::Measured);
            }
            let mut rng = ChaCha8Rng::seed_from_u64(noise.seed);
            rng.set_stream(i as u64);
            let mut status = PixelStatus::Measured;
            if let Some(g) = noise.grazing_dropout {
                let d_w = world_from_sensor.rotation * d_s;
                let cos = hit.normal.dot(&d_w).abs().min(1.0);
                let angle = cos.acos();
                let p = ((angle - g.start_angle_rad) / (g.full_angle_rad - g.start_angle_rad))
                    .clamp(0.0, 1.0);
                if rng.random::<f64>() < p {
                    return (nan, PixelStatus::GrazingDropout);
                }
            }
            if let Some(m) = noise.mixed_pixels {
                let mut best: Option<f64> = None;
                let nbs = [
                    (row > 0).then(|| i - w),
                    (row + 1 < h).then(|| i + w),
                    (col > 0).then(|| i - 1),
                    (col + 1 < w).then(|| i + 1),
                ];
                for j in nbs.into_iter().flatten() {
                    let rn = true_range[j];
                    // A camera-shadowed neighbour returns nothing to blend with.
                    if !clean[j].shadow
                        && rn.is_finite()
                        && (rn - r).abs() > m.edge_threshold_m
                        && best.is_none_or(|b: f64| (rn - r).abs() > (b - r).abs())
                    {
                        best = Some(rn);
                    }
                }
                if let Some(rn) = best {
                    if rng.random::<f64>() < m.probability {
                        let wgt: f64 = rng.random();
                        r = wgt * r + (1.0 - wgt) * rn;
                        status = PixelStatus::Mixed;
                    }
                }
            }
            let mut var = noise.gaussian_sigma_m * noise.gaussian_sigma_m;
            if let Some(dp) = noise.depth_proportional {
                let z = o_s.z + d_s.z * r;
                if d_s.z > 1e-12 {
                    let sz = (dp.a_m + dp.b_per_m * z * z) / d_s.z;
                    var += sz * sz;
                }
            }
            if var > 0.0 {
                let e: f64 = StandardNormal.sample(&mut rng);
                r += var.sqrt() * e;
            }
            if noise.quantisation_m > 0.0 {
                let q = noise.quantisation_m;
                if d_s.z > 1e-12 {
                    let z = o_s.z + d_s.z * r;
                    r = ((z / q).round() * q - o_s.z) / d_s.z;
                } else {
                    r = (r / q).round() * q;
                }
            }
            if r.is_nan() || r <= 0.0 || r.is_infinite() {
                return (nan, PixelStatus::Rejected);
            }
            (o_s + d_s * r, status)
        })
        .collect();
    let mut labels = vec![0u32; n];
    let mut part = vec![0u32; n];
    let mut face = vec![u32::MAX; n];
    let mut surface = vec![u32::MAX; n];
    let nan_v = Vector3::new(f64::NAN, f64::NAN, f64::NAN);
    let mut normal = vec![nan_v; n];
    let mut status = vec![PixelStatus::NoHit; n];
    for i in 0..n {
        let (p, s) = out[i];
        status[i] = s;
        if let Some(hit) = clean[i].hit {
            part[i] = hit.part_id;
            face[i] = hit.face;
            surface[i] = hit.surface;
            let (_, d_s) = sensor.ray(i / w, i % w);
            let nn = sensor_from_world.rotation * hit.normal;
            normal[i] = if nn.dot(&d_s) > 0.0 { -nn } else { nn };
            if s.is_valid() {
                labels[i] = hit
                    .part_id
                    .saturating_mul(stride)
                    .saturating_add(hit.surface);
            }
        }
        if s.is_valid() {
            image.points[i] = p;
            image.valid[i] = true;
        }
    }
    image.labels = Some(labels);
    Ok(SimScan {
        image,
        part,
        face,
        surface,
        normal,
        true_range,
        status,
        world_from_sensor: *world_from_sensor,
        part_poses: scene.part_poses(),
        label_stride: stride,
    })
}

/// Whether the triangulation camera at `cam` sees the lit point of `hit`: the camera is on
/// the same side of the surface as the laser, and nothing lies between (relative margin
/// 1e-6 of the distance, so the surface itself does not count).
fn camera_sees(scene: &Scene, hit: &SceneHit, laser_dir: &Vector3<f64>, cam: &Point3<f64>) -> bool {
    let to_cam = cam - hit.point;
    let laser_side = -hit.normal.dot(laser_dir);
    let cam_side = hit.normal.dot(&to_cam);
    if laser_side * cam_side <= 0.0 {
        return false;
    }
    let d = hit.point - cam;
    !scene.occluded(cam, &d, 1.0 - 1e-6)
}

impl Scene {
    /// Scans the scene; see [`scan_scene`].
    ///
    /// # Errors
    /// As [`scan_scene`].
    pub fn scan(
        &self,
        sensor: &SimSensor,
        world_from_sensor: &Isometry3<f64>,
        noise: &NoiseModel,
    ) -> Result<SimScan, SimError> {
        scan_scene(self, sensor, world_from_sensor, noise)
    }
}
