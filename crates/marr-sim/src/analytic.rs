//! Analytic ground-truth surfaces (plane, sphere, cylinder, saddle, paraboloid) sampled as
//! range images (exact ray intersection) and unorganised clouds, with the exact normal,
//! principal curvatures and directions, mean and Gaussian curvature at every sample.
//!
//! # Sign convention (shared with `marr_features::curvature`)
//! Principal curvatures are taken with respect to the unit normal that points **toward the
//! sensor** (outward for a sphere or cylinder seen from outside) and are **positive where
//! the surface curves away from that normal**, i.e. where it is convex toward the viewer:
//! - a sphere of radius `r` seen from outside: `k1 = k2 = +1/r`, `H = +1/r`, `K = 1/r^2`;
//! - a cylinder seen from outside: `k1 = 1/r` (around the axis), `k2 = 0` (along it);
//! - a plane: `k1 = k2 = 0`; a saddle: `k1 > 0 > k2`, `K < 0`.
//!
//! `k1 >= k2` always, `H = (k1 + k2)/2`, `K = k1 k2`. Koenderink's shape index
//! `S = (2/pi) atan((k1 + k2)/(k1 - k2))` is then `+1` on a convex cap, `-1` on a cup, and the
//! COSMOS shape index of seed 001 (Dorai and Jain) is `S_I = (1 + S)/2` in `[0, 1]`
//! (cap = 1, ridge = 0.75, saddle = 0.5, rut = 0.25, cup = 0). Dorai and Jain write
//! `S_I = 1/2 - (1/pi) atan((k1 + k2)/(k1 - k2))` with the opposite curvature sign
//! (convex = negative, outward normal and curvature positive toward the normal); with our sign
//! that formula becomes exactly `(1 + S)/2`, so their stated values (spherical cap 1,
//! cup 0) hold unchanged. Planar points (`k1 = k2 = 0`) have no shape index: COSMOS labels
//! them planar (or stores 2.0), see `marr_features::shape`.
//!
//! # Frames
//! Surfaces are defined in the **world** frame; a scan places the sensor with
//! `world_from_sensor` (identity = surfaces given in the sensor frame: x right, y down, z
//! forward). Range-image points and all per-pixel truth (normals, directions) are returned in
//! the **sensor** frame, as [`RangeImage`] stores them. Clouds are returned in the world frame
//! with `viewpoint` holding the sensor position.
//!
//! # Graph surfaces
//! [`AnalyticSurface::Saddle`] and [`AnalyticSurface::Paraboloid`] are the Monge patch
//! `z = z0 + (k1 (x - x0)^2 + k2 (y - y0)^2)/2` in world axes with apex `center = (x0, y0, z0)`;
//! their natural normal points toward `-z` (toward a sensor at the origin looking along `+z`),
//! so `k1, k2` are exactly the principal curvatures at the apex in the convention above;
//! away from the apex the exact Monge-patch formulas (first and second fundamental forms)
//! give the truth. The ray-graph intersection is solved in closed form: the graph is a
//! quadric, so along a ray it is a quadratic in the ray parameter (one Newton step polishes
//! the root); no iteration is needed.
//!
//! # Written by hand
//! Ray-quadric intersection and the fundamental forms of the Monge patch (a few lines each);
//! random numbers come from `rand_chacha` (`ChaCha8Rng::seed_from_u64`) and `rand_distr`.

use marr_geom::{
    Aabb, Isometry3, PinholeIntrinsics, Point3, PointCloud, RangeImage, SensorModel, Vector3,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Errors of the simulators.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum SimError {
    /// A parameter is outside its valid range.
    #[error("invalid parameter {name}: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A mesh has no triangle a ray could hit (no faces, or every face degenerate).
    #[error("mesh has no non-degenerate triangle ({faces} faces, {degenerate} degenerate)")]
    EmptyMesh {
        /// Faces in the mesh.
        faces: usize,
        /// Faces skipped as degenerate (zero area or non-finite corners).
        degenerate: usize,
    },
    /// An image size with a zero side or more than 64 Mpixel
    /// ([`crate::scan_setup::sim_sensor`]).
    #[error(
        "image size {width}x{height}: each side must be positive and the image at most 64 Mpixel"
    )]
    ImageSize {
        /// Columns asked for.
        width: usize,
        /// Rows asked for.
        height: usize,
    },
    /// An orthographic pixel spacing that is not a positive length
    /// ([`crate::scan_setup::sim_sensor`]).
    #[error("the orthographic spacing must be positive metres, got {spacing_m}")]
    OrthographicSpacing {
        /// The spacing (metres).
        spacing_m: f64,
    },
    /// A Gaussian range noise that is negative or not finite
    /// ([`crate::scan_setup::noise_model`]).
    #[error("the range noise sigma must be non-negative metres, got {sigma_m}")]
    NoiseSigma {
        /// The standard deviation (metres).
        sigma_m: f64,
    },
    /// A sensor distance that is not a positive length ([`crate::scan_setup::orbit_pose`]).
    #[error("the pose distance must be positive metres, got {distance_m}")]
    PoseDistance {
        /// The distance (metres).
        distance_m: f64,
    },
    /// A ray with a non-finite origin or direction, or a zero direction.
    #[error("invalid ray: origin {origin:?}, direction {dir:?}")]
    InvalidRay {
        /// Ray origin.
        origin: [f64; 3],
        /// Ray direction.
        dir: [f64; 3],
    },
}

/// Finite and strictly positive.
fn positive(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

fn invalid(name: &'static str, reason: impl Into<String>) -> SimError {
    SimError::InvalidParameter {
        name,
        reason: reason.into(),
    }
}

/// An analytic surface with closed-form normals and curvatures (world frame, metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AnalyticSurface {
    /// Infinite plane through `point` with unit `normal` (its natural normal).
    Plane {
        /// A point on the plane (metres).
        point: Point3<f64>,
        /// Plane normal (normalised internally).
        normal: Vector3<f64>,
    },
    /// Sphere; natural normal outward.
    Sphere {
        /// Centre (metres).
        center: Point3<f64>,
        /// Radius (metres, > 0).
        radius: f64,
    },
    /// Infinite circular cylinder; natural normal outward.
    Cylinder {
        /// A point on the axis (metres).
        axis_point: Point3<f64>,
        /// Axis direction (normalised internally).
        axis: Vector3<f64>,
        /// Radius (metres, > 0).
        radius: f64,
    },
    /// Saddle graph `z = z0 + (k1 dx^2 + k2 dy^2)/2`, `k1 > 0 > k2` (1/m); natural normal
    /// toward `-z`.
    Saddle {
        /// Apex `(x0, y0, z0)` (metres).
        center: Point3<f64>,
        /// Curvature along x at the apex (1/m, > 0).
        k1: f64,
        /// Curvature along y at the apex (1/m, < 0).
        k2: f64,
    },
    /// Elliptic paraboloid graph `z = z0 + (k1 dx^2 + k2 dy^2)/2` with `k1 k2 > 0`; natural
    /// normal toward `-z` (`k > 0`: convex toward a sensor looking along `+z`).
    Paraboloid {
        /// Apex (metres).
        center: Point3<f64>,
        /// Curvature along x at the apex (1/m).
        k1: f64,
        /// Curvature along y at the apex (1/m).
        k2: f64,
    },
}

/// Principal curvatures (1/m, `k1 >= k2`) and unit principal directions at a point, with
/// respect to a stated normal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PrincipalCurvatures {
    /// Larger principal curvature (1/m).
    pub k1: f64,
    /// Smaller principal curvature (1/m).
    pub k2: f64,
    /// Unit direction of `k1` (tangent).
    pub dir1: Vector3<f64>,
    /// Unit direction of `k2` (tangent).
    pub dir2: Vector3<f64>,
}

/// Exact differential geometry at one sample, normal oriented toward the sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceTruth {
    /// Unit normal toward the sensor.
    pub normal: Vector3<f64>,
    /// Larger principal curvature (1/m).
    pub k1: f64,
    /// Smaller principal curvature (1/m).
    pub k2: f64,
    /// Unit direction of `k1`.
    pub dir1: Vector3<f64>,
    /// Unit direction of `k2`.
    pub dir2: Vector3<f64>,
    /// Mean curvature `(k1 + k2)/2` (1/m).
    pub mean: f64,
    /// Gaussian curvature `k1 k2` (1/m^2).
    pub gaussian: f64,
}

impl SurfaceTruth {
    fn new(normal: Vector3<f64>, pc: PrincipalCurvatures) -> Self {
        Self {
            normal,
            k1: pc.k1,
            k2: pc.k2,
            dir1: pc.dir1,
            dir2: pc.dir2,
            mean: 0.5 * (pc.k1 + pc.k2),
            gaussian: pc.k1 * pc.k2,
        }
    }

    /// The same geometry seen with the opposite normal (curvatures negate, `k1`/`k2` swap).
    pub fn flipped(&self) -> Self {
        Self {
            normal: -self.normal,
            k1: -self.k2,
            k2: -self.k1,
            dir1: self.dir2,
            dir2: self.dir1,
            mean: -self.mean,
            gaussian: self.gaussian,
        }
    }

    /// This truth expressed in frame `b` given `b_from_a` (rotation applied to vectors).
    pub fn transformed(&self, b_from_a: &Isometry3<f64>) -> Self {
        Self {
            normal: b_from_a.rotation * self.normal,
            dir1: b_from_a.rotation * self.dir1,
            dir2: b_from_a.rotation * self.dir2,
            ..*self
        }
    }
}

/// Some unit vector orthogonal to unit `n`, and `n x` it: a right-handed tangent pair.
pub fn tangent_basis(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = (helper - n * n.dot(&helper)).normalize();
    let e2 = n.cross(&e1);
    (e1, e2)
}

/// Principal curvatures and directions of the graph `z = f(x, y)` from its derivatives, with
/// respect to the normal `(fx, fy, -1)/W` (toward `-z`); positive where the graph bends
/// toward `+z`, i.e. away from that normal. Directions are 3D tangents of the graph.
pub fn graph_curvatures(fx: f64, fy: f64, fxx: f64, fxy: f64, fyy: f64) -> PrincipalCurvatures {
    let w2 = 1.0 + fx * fx + fy * fy;
    let w = w2.sqrt();
    let (e, f, g) = (1.0 + fx * fx, fx * fy, 1.0 + fy * fy);
    let (l, m, nn) = (fxx / w, fxy / w, fyy / w);
    let det = e * g - f * f;
    let k = (l * nn - m * m) / det;
    let h = (e * nn - 2.0 * f * m + g * l) / (2.0 * det);
    let disc = (h * h - k).max(0.0).sqrt();
    let (k1, k2) = (h + disc, h - disc);
    let xu = Vector3::new(1.0, 0.0, fx);
    let xv = Vector3::new(0.0, 1.0, fy);
    let normal = Vector3::new(fx, fy, -1.0) / w;
    // Eigenvector of I^-1 II for k1: (II - k1 I) v = 0; take the better-conditioned row.
    let r1 = (m - k1 * f, -(l - k1 * e));
    let r2 = (nn - k1 * g, -(m - k1 * f));
    let (a, b) = if r1.0.hypot(r1.1) >= r2.0.hypot(r2.1) {
        r1
    } else {
        r2
    };
    let scale = (l.abs() + m.abs() + nn.abs()).max(f64::MIN_POSITIVE);
    let dir1 = if disc <= 1e-12 * scale || a.hypot(b) <= 1e-14 * scale {
        xu.normalize()
    } else {
        (xu * a + xv * b).normalize()
    };
    let dir2 = normal.cross(&dir1).normalize();
    PrincipalCurvatures { k1, k2, dir1, dir2 }
}

/// Real roots of `a t^2 + b t + c = 0`, ascending (numerically stable form).
fn solve_quadratic(a: f64, b: f64, c: f64) -> Vec<f64> {
    let scale = a.abs().max(b.abs()).max(c.abs());
    if scale == 0.0 {
        return Vec::new();
    }
    if a.abs() <= 1e-14 * scale {
        return if b != 0.0 { vec![-c / b] } else { Vec::new() };
    }
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return Vec::new();
    }
    let q = -0.5 * (b + b.signum() * disc.sqrt());
    let mut r = if q == 0.0 {
        vec![0.0]
    } else {
        vec![q / a, c / q]
    };
    r.sort_by(f64::total_cmp);
    r
}

impl AnalyticSurface {
    /// Checks radii, axes and curvature signs.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] naming the offending field.
    pub fn validate(&self) -> Result<(), SimError> {
        match *self {
            AnalyticSurface::Plane { normal, .. } if !positive(normal.norm()) => {
                Err(invalid("normal", "plane normal must be non-zero"))
            }
            AnalyticSurface::Sphere { radius, .. } | AnalyticSurface::Cylinder { radius, .. }
                if !positive(radius) =>
            {
                Err(invalid(
                    "radius",
                    format!("must be positive and finite, got {radius}"),
                ))
            }
            AnalyticSurface::Cylinder { axis, .. } if !positive(axis.norm()) => {
                Err(invalid("axis", "cylinder axis must be non-zero"))
            }
            AnalyticSurface::Saddle { k1, k2, .. } if !(positive(k1) && positive(-k2)) => Err(
                invalid("k1/k2", format!("saddle needs k1 > 0 > k2, got {k1}, {k2}")),
            ),
            AnalyticSurface::Paraboloid { k1, k2, .. } if !positive(k1 * k2) => Err(invalid(
                "k1/k2",
                format!("paraboloid needs k1 k2 > 0, got {k1}, {k2}"),
            )),
            _ => Ok(()),
        }
    }

    /// A characteristic size (metres): radius, or `1/max|k|` for graphs, 1 for a plane.
    pub fn size(&self) -> f64 {
        match *self {
            AnalyticSurface::Plane { .. } => 1.0,
            AnalyticSurface::Sphere { radius, .. } | AnalyticSurface::Cylinder { radius, .. } => {
                radius
            }
            AnalyticSurface::Saddle { k1, k2, .. } | AnalyticSurface::Paraboloid { k1, k2, .. } => {
                1.0 / k1.abs().max(k2.abs())
            }
        }
    }

    /// The natural unit normal at a point on (or near) the surface: the plane's normal,
    /// outward for sphere and cylinder, toward `-z` for graphs.
    pub fn normal_at(&self, p: &Point3<f64>) -> Vector3<f64> {
        match *self {
            AnalyticSurface::Plane { normal, .. } => normal.normalize(),
            AnalyticSurface::Sphere { center, .. } => (p - center).normalize(),
            AnalyticSurface::Cylinder {
                axis_point, axis, ..
            } => {
                let a = axis.normalize();
                let w = p - axis_point;
                (w - a * a.dot(&w)).normalize()
            }
            AnalyticSurface::Saddle { center, k1, k2 }
            | AnalyticSurface::Paraboloid { center, k1, k2 } => {
                let (fx, fy) = (k1 * (p.x - center.x), k2 * (p.y - center.y));
                Vector3::new(fx, fy, -1.0).normalize()
            }
        }
    }

    /// Exact principal curvatures and directions at a point, with respect to
    /// [`AnalyticSurface::normal_at`] (see the module's sign convention).
    pub fn principal_curvatures_at(&self, p: &Point3<f64>) -> PrincipalCurvatures {
        let n = self.normal_at(p);
        match *self {
            AnalyticSurface::Plane { .. } => {
                let (dir1, dir2) = tangent_basis(&n);
                PrincipalCurvatures {
                    k1: 0.0,
                    k2: 0.0,
                    dir1,
                    dir2,
                }
            }
            AnalyticSurface::Sphere { radius, .. } => {
                let (dir1, dir2) = tangent_basis(&n);
                PrincipalCurvatures {
                    k1: 1.0 / radius,
                    k2: 1.0 / radius,
                    dir1,
                    dir2,
                }
            }
            AnalyticSurface::Cylinder { axis, radius, .. } => {
                let a = axis.normalize();
                PrincipalCurvatures {
                    k1: 1.0 / radius,
                    k2: 0.0,
                    dir1: a.cross(&n),
                    dir2: a,
                }
            }
            AnalyticSurface::Saddle { center, k1, k2 }
            | AnalyticSurface::Paraboloid { center, k1, k2 } => {
                graph_curvatures(k1 * (p.x - center.x), k2 * (p.y - center.y), k1, 0.0, k2)
            }
        }
    }

    /// Truth at `p` with the normal oriented so that `normal . toward >= 0` (`toward` points
    /// from the surface to the sensor); curvatures follow the orientation.
    pub fn truth_at(&self, p: &Point3<f64>, toward: &Vector3<f64>) -> SurfaceTruth {
        let t = SurfaceTruth::new(self.normal_at(p), self.principal_curvatures_at(p));
        if t.normal.dot(toward) < 0.0 {
            t.flipped()
        } else {
            t
        }
    }

    /// All ray parameters `t` (ascending) where `origin + t dir` meets the surface; `dir`
    /// need not be unit (then `t` is in units of `|dir|`).
    pub fn intersect(&self, origin: &Point3<f64>, dir: &Vector3<f64>) -> Vec<f64> {
        match *self {
            AnalyticSurface::Plane { point, normal } => {
                let dn = dir.dot(&normal);
                if dn.abs() <= 1e-15 * dir.norm() * normal.norm() {
                    Vec::new()
                } else {
                    vec![(point - origin).dot(&normal) / dn]
                }
            }
            AnalyticSurface::Sphere { center, radius } => {
                let w = origin - center;
                solve_quadratic(dir.dot(dir), 2.0 * dir.dot(&w), w.dot(&w) - radius * radius)
            }
            AnalyticSurface::Cylinder {
                axis_point,
                axis,
                radius,
            } => {
                let a = axis.normalize();
                let w = origin - axis_point;
                let dp = dir - a * a.dot(dir);
                let wp = w - a * a.dot(&w);
                solve_quadratic(
                    dp.dot(&dp),
                    2.0 * dp.dot(&wp),
                    wp.dot(&wp) - radius * radius,
                )
            }
            AnalyticSurface::Saddle { center, k1, k2 }
            | AnalyticSurface::Paraboloid { center, k1, k2 } => {
                let q = origin - center;
                let g = |t: f64| {
                    let (x, y) = (q.x + t * dir.x, q.y + t * dir.y);
                    q.z + t * dir.z - 0.5 * (k1 * x * x + k2 * y * y)
                };
                let dg = |t: f64| {
                    let (x, y) = (q.x + t * dir.x, q.y + t * dir.y);
                    dir.z - (k1 * x * dir.x + k2 * y * dir.y)
                };
                let a = -0.5 * (k1 * dir.x * dir.x + k2 * dir.y * dir.y);
                let b = dir.z - (k1 * q.x * dir.x + k2 * q.y * dir.y);
                let c = q.z - 0.5 * (k1 * q.x * q.x + k2 * q.y * q.y);
                solve_quadratic(a, b, c)
                    .into_iter()
                    .map(|t| {
                        let d = dg(t);
                        if d != 0.0 {
                            t - g(t) / d
                        } else {
                            t
                        }
                    })
                    .collect()
            }
        }
    }
}

/// One surface of a scene, optionally clipped to a world-frame box, with its label.
///
/// A ray sees the patch only where its first crossing of the surface lies inside the clip
/// box, so clipped closed surfaces never show their inside.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScenePatch {
    /// The surface.
    pub surface: AnalyticSurface,
    /// Only intersections inside this box count (world frame); `None` = unbounded.
    pub clip: Option<Aabb>,
    /// Label written to `RangeImage.labels` for pixels that see this patch (non-zero).
    pub label: u32,
}

/// Parameters of [`scan_range_image`] and [`scan_scene`].
#[derive(Debug, Clone, PartialEq)]
pub struct AnalyticScanParams {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Pinhole or orthographic (a `Scanner` model has no closed-form rays: an error).
    /// Orthographic rays start on the sensor's `z = 0` plane and look along `+z`.
    pub sensor: SensorModel,
    /// Pose of the sensor in the world (the frame the surfaces are given in).
    pub world_from_sensor: Isometry3<f64>,
    /// Standard deviation of the Gaussian range noise along each ray (metres).
    pub noise_sigma_m: f64,
    /// Seed of the `ChaCha8Rng` noise generator.
    pub seed: u64,
}

impl Default for AnalyticScanParams {
    /// 640 x 480 PrimeSense pinhole at the world origin, no noise, seed 0.
    fn default() -> Self {
        Self {
            width: 640,
            height: 480,
            sensor: SensorModel::Pinhole(PinholeIntrinsics::PRIMESENSE),
            world_from_sensor: Isometry3::identity(),
            noise_sigma_m: 0.0,
            seed: 0,
        }
    }
}

/// A simulated range image with exact per-pixel truth.
#[derive(Debug, Clone, PartialEq)]
pub struct AnalyticScan {
    /// The image (sensor frame; `labels` holds the patch label of each hit pixel, 0 = miss).
    pub image: RangeImage,
    /// Truth at the noise-free intersection of each pixel's ray (sensor frame, normal toward
    /// the sensor); `None` where the ray misses.
    pub truth: Vec<Option<SurfaceTruth>>,
}

/// A pose looking from `eye` at `target` (world frame) with the sensor's `-y` (image up)
/// as close as possible to `up`: the returned `world_from_sensor` has sensor `+z` along
/// `target - eye`.
pub fn look_at(eye: &Point3<f64>, target: &Point3<f64>, up: &Vector3<f64>) -> Isometry3<f64> {
    let z = (target - eye).normalize();
    let mut x = (-up).cross(&z);
    if x.norm() < 1e-12 {
        x = tangent_basis(&z).0;
    }
    let x = x.normalize();
    let y = z.cross(&x);
    let r = marr_geom::Matrix3::from_columns(&[x, y, z]);
    // `from_rotation_matrix` is the closed form (exact for any rotation); `from_matrix` is an
    // iterative projection that starts at the identity and stalls near 180 degrees.
    let rot = nalgebra::UnitQuaternion::from_rotation_matrix(
        &nalgebra::Rotation3::from_matrix_unchecked(r),
    );
    Isometry3::from_parts(nalgebra::Translation3::from(eye.coords), rot)
}

/// Scans one unbounded surface (label 1); see [`scan_scene`].
///
/// # Errors
/// As [`scan_scene`].
pub fn scan_range_image(
    surface: &AnalyticSurface,
    params: &AnalyticScanParams,
) -> Result<AnalyticScan, SimError> {
    scan_scene(
        &[ScenePatch {
            surface: *surface,
            clip: None,
            label: 1,
        }],
        params,
    )
}

/// Ray-casts every pixel against every patch (nearest hit in front of the sensor wins),
/// adds Gaussian noise along the ray, and records the exact truth at the noise-free hit.
///
/// # Errors
/// [`SimError::InvalidParameter`] for an invalid surface, a `Scanner` sensor model, a
/// negative or non-finite noise level, or a zero-sized image.
pub fn scan_scene(
    patches: &[ScenePatch],
    params: &AnalyticScanParams,
) -> Result<AnalyticScan, SimError> {
    for p in patches {
        p.surface.validate()?;
    }
    if params.width == 0 || params.height == 0 {
        return Err(invalid(
            "width/height",
            "image must have at least one pixel",
        ));
    }
    if !(params.noise_sigma_m.is_finite() && params.noise_sigma_m >= 0.0) {
        return Err(invalid(
            "noise_sigma_m",
            format!("got {}", params.noise_sigma_m),
        ));
    }
    let noise = Normal::new(0.0, params.noise_sigma_m.max(f64::MIN_POSITIVE))
        .map_err(|e| invalid("noise_sigma_m", e.to_string()))?;
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    let (w, h) = (params.width, params.height);
    let mut image = RangeImage::new(w, h, params.sensor.clone());
    image.world_from_sensor = params.world_from_sensor;
    let mut labels = vec![0u32; w * h];
    let mut truth = vec![None; w * h];
    let sensor_from_world = params.world_from_sensor.inverse();
    for row in 0..h {
        for col in 0..w {
            let (u, v) = (col as f64, row as f64);
            let (o_s, d_s) = match &params.sensor {
                SensorModel::Pinhole(k) => (
                    Point3::origin(),
                    Vector3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0).normalize(),
                ),
                SensorModel::Orthographic { x0, y0, dx, dy } => {
                    (Point3::new(x0 + u * dx, y0 + v * dy, 0.0), Vector3::z())
                }
                _ => {
                    return Err(invalid(
                        "sensor",
                        "scans need a pinhole or orthographic model",
                    ))
                }
            };
            let o_w = params.world_from_sensor * o_s;
            let d_w = params.world_from_sensor.rotation * d_s;
            let mut best: Option<(f64, usize)> = None;
            for (pi, patch) in patches.iter().enumerate() {
                let hit =
                    // The first surface crossing in front of the sensor; if it is clipped away
                    // the ray misses the patch (a clipped patch never shows its back side).
                    patch.surface.intersect(&o_w, &d_w).into_iter().find(|&t| t > 1e-9).filter(
                        |&t| patch.clip.is_none_or(|b| b.contains(&(o_w + d_w * t))),
                    );
                if let Some(t) = hit {
                    if best.is_none_or(|(bt, _)| t < bt) {
                        best = Some((t, pi));
                    }
                }
            }
            if let Some((t, pi)) = best {
                let i = row * w + col;
                let patch = &patches[pi];
                let p_w = o_w + d_w * t;
                let tr = patch.surface.truth_at(&p_w, &-d_w);
                truth[i] = Some(tr.transformed(&sensor_from_world));
                let eps = if params.noise_sigma_m > 0.0 {
                    noise.sample(&mut rng)
                } else {
                    0.0
                };
                image.points[i] = o_s + d_s * (t + eps);
                image.valid[i] = true;
                labels[i] = patch.label;
            }
        }
    }
    image.labels = Some(labels);
    Ok(AnalyticScan { image, truth })
}

/// Parameters of [`sample_cloud_with`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CloudSampleParams {
    /// Number of points.
    pub n: usize,
    /// Standard deviation of the Gaussian noise along the true normal (metres).
    pub noise_sigma_m: f64,
    /// Seed of the `ChaCha8Rng`.
    pub seed: u64,
    /// Sensor position (world frame); the visible patch faces it and normals point to it.
    pub viewpoint: Point3<f64>,
    /// Half side of the square patch for planes (default 0.5 m) and graphs (default
    /// `0.5 / max|k|`), half length along a cylinder's axis (default `2 r`).
    pub half_extent_m: Option<f64>,
    /// Angular half-width of the patch on spheres (polar angle of the cap) and cylinders
    /// (around the axis), radians; default 60 degrees.
    pub max_angle_rad: f64,
}

impl Default for CloudSampleParams {
    fn default() -> Self {
        Self {
            n: 2000,
            noise_sigma_m: 0.0,
            seed: 0,
            viewpoint: Point3::origin(),
            half_extent_m: None,
            max_angle_rad: 60f64.to_radians(),
        }
    }
}

/// A simulated unorganised cloud with exact per-point truth (world frame).
#[derive(Debug, Clone, PartialEq)]
pub struct AnalyticCloud {
    /// The noisy points; `viewpoint` holds the sensor position, `normals` is `None`.
    pub cloud: PointCloud,
    /// Truth at the noise-free sample of each point (normal toward the viewpoint).
    pub truth: Vec<SurfaceTruth>,
}

/// [`sample_cloud_with`] with default patch extents and the viewpoint at the origin.
///
/// # Errors
/// As [`sample_cloud_with`].
pub fn sample_cloud(
    surface: &AnalyticSurface,
    n: usize,
    noise_sigma_m: f64,
    seed: u64,
) -> Result<AnalyticCloud, SimError> {
    sample_cloud_with(
        surface,
        &CloudSampleParams {
            n,
            noise_sigma_m,
            seed,
            ..Default::default()
        },
    )
}

/// Samples `n` points uniformly (by area) on the patch of `surface` that faces the
/// viewpoint (a square on planes and graphs, a cap on spheres, a band on cylinders) and
/// moves each along its true normal by Gaussian noise.
///
/// # Errors
/// [`SimError::InvalidParameter`] for an invalid surface, extent or noise level.
pub fn sample_cloud_with(
    surface: &AnalyticSurface,
    params: &CloudSampleParams,
) -> Result<AnalyticCloud, SimError> {
    surface.validate()?;
    if !(params.noise_sigma_m.is_finite() && params.noise_sigma_m >= 0.0) {
        return Err(invalid(
            "noise_sigma_m",
            format!("got {}", params.noise_sigma_m),
        ));
    }
    if let Some(e) = params.half_extent_m {
        if !positive(e) {
            return Err(invalid("half_extent_m", format!("got {e}")));
        }
    }
    if !(positive(params.max_angle_rad) && params.max_angle_rad <= std::f64::consts::PI) {
        return Err(invalid(
            "max_angle_rad",
            format!("got {}", params.max_angle_rad),
        ));
    }
    let noise = Normal::new(0.0, params.noise_sigma_m.max(f64::MIN_POSITIVE))
        .map_err(|e| invalid("noise_sigma_m", e.to_string()))?;
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    let vp = params.viewpoint;
    let alpha = params.max_angle_rad;
    let mut points = Vec::with_capacity(params.n);
    let mut truth = Vec::with_capacity(params.n);
    while points.len() < params.n {
        let p: Point3<f64> = match *surface {
            AnalyticSurface::Plane { point, normal } => {
                let h = params.half_extent_m.unwrap_or(0.5);
                let (e1, e2) = tangent_basis(&normal.normalize());
                point + e1 * rng.random_range(-h..h) + e2 * rng.random_range(-h..h)
            }
            AnalyticSurface::Sphere { center, radius } => {
                let a = (vp - center).try_normalize(1e-12).unwrap_or(-Vector3::z());
                let (e1, e2) = tangent_basis(&a);
                let ct: f64 = rng.random_range(alpha.cos()..1.0);
                let st = (1.0 - ct * ct).max(0.0).sqrt();
                let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                center + (e1 * (st * phi.cos()) + e2 * (st * phi.sin()) + a * ct) * radius
            }
            AnalyticSurface::Cylinder {
                axis_point,
                axis,
                radius,
            } => {
                let ax = axis.normalize();
                let w = vp - axis_point;
                let foot = axis_point + ax * ax.dot(&w);
                let b = (vp - foot)
                    .try_normalize(1e-12)
                    .unwrap_or_else(|| tangent_basis(&ax).0);
                let e = ax.cross(&b);
                let h = params.half_extent_m.unwrap_or(2.0 * radius);
                let phi: f64 = rng.random_range(-alpha..alpha);
                let s: f64 = rng.random_range(-h..h);
                foot + ax * s + (b * phi.cos() + e * phi.sin()) * radius
            }
            AnalyticSurface::Saddle { center, k1, k2 }
            | AnalyticSurface::Paraboloid { center, k1, k2 } => {
                let h = params.half_extent_m.unwrap_or(0.5 / k1.abs().max(k2.abs()));
                let w_max = (1.0 + (k1 * h).powi(2) + (k2 * h).powi(2)).sqrt();
                let (x, y): (f64, f64) = (rng.random_range(-h..h), rng.random_range(-h..h));
                let w = (1.0 + (k1 * x).powi(2) + (k2 * y).powi(2)).sqrt();
                if rng.random::<f64>() * w_max > w {
                    continue; // rejection: uniform by area, not by parameter
                }
                Point3::new(
                    center.x + x,
                    center.y + y,
                    center.z + 0.5 * (k1 * x * x + k2 * y * y),
                )
            }
        };
        let tr = surface.truth_at(&p, &(vp - p));
        let eps = if params.noise_sigma_m > 0.0 {
            noise.sample(&mut rng)
        } else {
            0.0
        };
        points.push(p + tr.normal * eps);
        truth.push(tr);
    }
    let mut cloud = PointCloud::from_points(points);
    cloud.viewpoint = Some(Isometry3::translation(vp.x, vp.y, vp.z));
    Ok(AnalyticCloud { cloud, truth })
}

/// Label of the plane patch in [`demo_scene`].
pub const DEMO_LABEL_PLANE: u32 = 1;
/// Label of the sphere patch in [`demo_scene`].
pub const DEMO_LABEL_SPHERE: u32 = 2;
/// Label of the cylinder patch in [`demo_scene`].
pub const DEMO_LABEL_CYLINDER: u32 = 3;
/// Label of the saddle patch in [`demo_scene`].
pub const DEMO_LABEL_SADDLE: u32 = 4;

/// A demo scene: its scan and the patches it was made of.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoScene {
    /// The simulated scan (labels: [`DEMO_LABEL_PLANE`] .. [`DEMO_LABEL_SADDLE`], 0 = none).
    pub scan: AnalyticScan,
    /// The patches (world frame = sensor frame; identity pose).
    pub patches: Vec<ScenePatch>,
}

/// Four analytic patches side by side, about 1.5 m in front of a pinhole camera (PrimeSense
/// focal length scaled to `width`): a tilted plane (top left), a sphere of radius 0.28 m (top
/// right), a slightly tilted cylinder of radius 0.25 m (bottom left) and a saddle with
/// `k1 = 5, k2 = -2` 1/m clipped to 0.3 m x 0.3 m (bottom right), on an empty background. Range noise `noise_sigma_m`
/// along the rays, seeded by `seed`.
///
/// # Errors
/// [`SimError::InvalidParameter`] for a zero-sized image or invalid noise.
pub fn demo_scene(
    width: usize,
    height: usize,
    noise_sigma_m: f64,
    seed: u64,
) -> Result<DemoScene, SimError> {
    let s = width as f64 / 640.0;
    let k = PinholeIntrinsics {
        fx: 525.0 * s,
        fy: 525.0 * s,
        cx: (width as f64 - 1.0) / 2.0,
        cy: (height as f64 - 1.0) / 2.0,
    };
    let bx = |x0: f64, x1: f64, y0: f64, y1: f64| {
        Some(Aabb {
            min: Point3::new(x0, y0, 0.0),
            max: Point3::new(x1, y1, 10.0),
        })
    };
    let patches = vec![
        ScenePatch {
            surface: AnalyticSurface::Plane {
                point: Point3::new(-0.45, -0.34, 1.6),
                normal: Vector3::new(0.3, 0.2, -1.0).normalize(),
            },
            clip: bx(-0.85, -0.08, -0.65, -0.05),
            label: DEMO_LABEL_PLANE,
        },
        ScenePatch {
            surface: AnalyticSurface::Sphere {
                center: Point3::new(0.45, -0.34, 1.6),
                radius: 0.28,
            },
            clip: None,
            label: DEMO_LABEL_SPHERE,
        },
        ScenePatch {
            surface: AnalyticSurface::Cylinder {
                axis_point: Point3::new(-0.45, 0.34, 1.65),
                axis: Vector3::new(0.2, 1.0, 0.0).normalize(),
                radius: 0.25,
            },
            clip: bx(-0.85, -0.08, 0.05, 0.65),
            label: DEMO_LABEL_CYLINDER,
        },
        ScenePatch {
            surface: AnalyticSurface::Saddle {
                center: Point3::new(0.45, 0.34, 1.4),
                k1: 5.0,
                k2: -2.0,
            },
            clip: bx(0.3, 0.6, 0.19, 0.49),
            label: DEMO_LABEL_SADDLE,
        },
    ];
    let params = AnalyticScanParams {
        width,
        height,
        sensor: SensorModel::Pinhole(k),
        world_from_sensor: Isometry3::identity(),
        noise_sigma_m,
        seed,
    };
    let scan = scan_scene(&patches, &params)?;
    Ok(DemoScene { scan, patches })
}

/// The 512 x 512 segmentation benchmark scene (seed 003's kind of machined part seen from
/// above): a floor at 1 m, a roof of two planes tilted +-20 degrees, a lying cylinder of
/// radius 40 mm and a sphere of radius 60 mm (labels 1-5), scanned orthographically with
/// 1 mm pixels and `noise_sigma_m` Gaussian range noise (the benchmarks use 0.5 mm, seed 1).
///
/// # Errors
/// As [`scan_scene`] (a negative or non-finite noise level).
pub fn segmentation_bench_scene(noise_sigma_m: f64, seed: u64) -> Result<AnalyticScan, SimError> {
    let z0 = 1.0;
    let t = 20f64.to_radians();
    let roof = |nx: f64, min_x: f64, max_x: f64, label: u32| ScenePatch {
        surface: AnalyticSurface::Plane {
            point: Point3::new(-0.1, -0.1, z0 - 0.06),
            normal: Vector3::new(nx * t.sin(), 0.0, -t.cos()),
        },
        clip: Some(Aabb {
            min: Point3::new(min_x, -0.22, 0.0),
            max: Point3::new(max_x, 0.0, 2.0),
        }),
        label,
    };
    let patches = [
        ScenePatch {
            surface: AnalyticSurface::Plane {
                point: Point3::new(0.0, 0.0, z0),
                normal: -Vector3::z(),
            },
            clip: None,
            label: 1,
        },
        roof(-1.0, -0.22, -0.1, 2),
        roof(1.0, -0.1, 0.0, 3),
        ScenePatch {
            surface: AnalyticSurface::Cylinder {
                axis_point: Point3::new(0.0, 0.12, z0 - 0.03),
                axis: Vector3::x(),
                radius: 0.04,
            },
            clip: Some(Aabb {
                min: Point3::new(-0.2, 0.05, 0.0),
                max: Point3::new(0.2, 0.2, 2.0),
            }),
            label: 4,
        },
        ScenePatch {
            surface: AnalyticSurface::Sphere {
                center: Point3::new(0.12, -0.1, z0 - 0.02),
                radius: 0.06,
            },
            clip: None,
            label: 5,
        },
    ];
    let p = AnalyticScanParams {
        width: 512,
        height: 512,
        sensor: SensorModel::Orthographic {
            x0: -0.256,
            y0: -0.256,
            dx: 1e-3,
            dy: 1e-3,
        },
        noise_sigma_m,
        seed,
        ..Default::default()
    };
    scan_scene(&patches, &p)
}

/// A scan flattened to an unorganised cloud with its ground truth: the hit pixels' points
/// (sensor frame, metres) in an order shuffled by `seed` (ChaCha8), `labels` = the patch
/// label of each point, no `pixel_of_point` (nothing of the grid is left), `viewpoint` =
/// the sensor at the origin. The ground truth of unorganised segmentation (issue 14
/// item 7).
///
/// # Example
/// ```
/// use marr_sim::analytic::{segmentation_bench_scene, unorganised_cloud};
/// let scan = segmentation_bench_scene(0.5e-3, 1).unwrap();
/// let cloud = unorganised_cloud(&scan, 7);
/// let hits = scan.image.valid.iter().filter(|v| **v).count();
/// assert_eq!(cloud.len(), hits);
/// assert_eq!(cloud.labels.as_ref().unwrap().len(), hits);
/// ```
pub fn unorganised_cloud(scan: &AnalyticScan, seed: u64) -> marr_geom::PointCloud {
    use rand::seq::SliceRandom;
    let img = &scan.image;
    let mut idx: Vec<usize> = (0..img.len()).filter(|&i| img.valid[i]).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    idx.shuffle(&mut rng);
    let mut cloud =
        marr_geom::PointCloud::from_points(idx.iter().map(|&i| img.points[i]).collect());
    cloud.labels = img
        .labels
        .as_ref()
        .map(|l| idx.iter().map(|&i| l[i]).collect());
    cloud.viewpoint = Some(Isometry3::identity());
    cloud
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn look_at_points_the_optical_axis_at_the_target_from_any_eye() {
        // Includes the eye that needs a ~180 degree rotation from the identity (found by the
        // geometric-accuracy survey: the iterative quaternion projection stalled there).
        let target = Point3::new(0.0, 0.0, 0.01);
        let up = Vector3::z();
        let mut eyes = vec![Point3::new(0.0, 0.171, 0.490)];
        for k in 0..72 {
            let az = (k as f64 * 5.0).to_radians();
            for el in [5.0f64, 30.0, 60.0, 85.0] {
                let el = el.to_radians();
                eyes.push(Point3::new(
                    0.5 * el.cos() * az.cos(),
                    0.5 * el.cos() * az.sin(),
                    0.5 * el.sin(),
                ));
            }
        }
        for eye in eyes {
            let pose = look_at(&eye, &target, &up);
            let axis = pose.rotation * Vector3::z();
            let want = (target - eye).normalize();
            assert!(
                (axis - want).norm() < 1e-9,
                "eye {eye:?}: optical axis {axis:?}, want {want:?}"
            );
            // Image rows run down: the camera's +y has no component along `up`'s positive side.
            assert!(
                (pose.rotation * Vector3::y()).dot(&up) <= 1e-9,
                "eye {eye:?}"
            );
        }
    }

    #[test]
    fn graph_curvature_matches_sphere_cap() {
        // z = -sqrt(r^2 - x^2 - y^2) (near cap of a sphere seen from -z) at x = 0.3, y = 0.2.
        let r: f64 = 1.0;
        let (x, y) = (0.3f64, 0.2f64);
        let s = (r * r - x * x - y * y).sqrt();
        let (fx, fy) = (x / s, y / s);
        let fxx = (r * r - y * y) / s.powi(3);
        let fyy = (r * r - x * x) / s.powi(3);
        let fxy = x * y / s.powi(3);
        let pc = graph_curvatures(fx, fy, fxx, fxy, fyy);
        assert!(
            (pc.k1 - 1.0).abs() < 1e-12 && (pc.k2 - 1.0).abs() < 1e-12,
            "{pc:?}"
        );
    }

    #[test]
    fn sphere_scan_truth_is_convex() {
        let sphere = AnalyticSurface::Sphere {
            center: Point3::new(0.0, 0.0, 2.0),
            radius: 0.5,
        };
        let k = PinholeIntrinsics {
            fx: 50.0,
            fy: 50.0,
            cx: 32.0,
            cy: 24.0,
        };
        let params = AnalyticScanParams {
            width: 64,
            height: 48,
            sensor: SensorModel::Pinhole(k),
            ..Default::default()
        };
        let scan = scan_range_image(&sphere, &params).unwrap();
        let i = 24 * 64 + 32;
        let t = scan.truth[i].unwrap();
        assert!((t.k1 - 2.0).abs() < 1e-12 && (t.mean - 2.0).abs() < 1e-12);
        assert!(t.normal.z < -0.99, "normal toward sensor: {:?}", t.normal);
        let p = scan.image.points[i];
        assert!(((p - Point3::new(0.0, 0.0, 2.0)).norm() - 0.5).abs() < 1e-12);
    }
}
