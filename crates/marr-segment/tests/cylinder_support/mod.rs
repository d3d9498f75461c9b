//! Scenes of the cylinder-strip survey (issue 14 item 2), shared by `tests/cylinder_merge.rs`
//! and `examples/cylinder_survey.rs`: a lying cylinder on a floor (orthographic, any radius
//! and pixel size), a Kinect-like bottle standing on a table (pinhole 640 x 480, quantised
//! depth), and planar controls (a prism lying on the floor, a shallow fold of two planes).
//! Every scene is simulated with a fixed seed; labels are the simulator's ground truth.
#![allow(dead_code, clippy::unwrap_used)]

use marr_geom::{Aabb, PinholeIntrinsics, SensorModel};
use marr_segment::hoover::{GtClass, OverlapTable};
use marr_segment::specialize::{specialise_surface, SpecialiseParams, Specialised};
use marr_segment::Partition;
use marr_sim::analytic::{
    scan_scene, AnalyticScan, AnalyticScanParams, AnalyticSurface, ScenePatch,
};
use nalgebra::{Isometry3, Point3, Vector3};

/// Ground-truth label of the cylinder in the cylinder scenes.
pub const CYLINDER: u32 = 2;

fn ortho(width: usize, height: usize, spacing: f64) -> SensorModel {
    SensorModel::Orthographic {
        x0: -(width as f64) * spacing / 2.0,
        y0: -(height as f64) * spacing / 2.0,
        dx: spacing,
        dy: spacing,
    }
}

/// A cylinder of `radius_m` lying along x on the floor `z = 1 m` (label 1), seen from above
/// (orthographic, `pixel_m` pixels, `noise_m` Gaussian range noise, `seed`). The image
/// spans 1.6 diameters across the axis and 1.5 radii (at least 60 px) along it.
pub fn lying_cylinder(radius_m: f64, pixel_m: f64, noise_m: f64, seed: u64) -> AnalyticScan {
    let z0 = 1.0;
    let w = ((1.5 * radius_m / pixel_m).ceil() as usize).max(60);
    let h = (3.2 * radius_m / pixel_m).ceil() as usize;
    // The cylinder cuts the floor in two: two ground-truth regions (labels 1 and 3).
    let floor = |y0: f64, y1: f64, label: u32| ScenePatch {
        surface: AnalyticSurface::Plane {
            point: Point3::new(0.0, 0.0, z0),
            normal: -Vector3::z(),
        },
        clip: Some(Aabb {
            min: Point3::new(-10.0, y0, 0.0),
            max: Point3::new(10.0, y1, 2.0),
        }),
        label,
    };
    let patches = [
        floor(-10.0, 0.0, 1),
        floor(0.0, 10.0, 3),
        ScenePatch {
            surface: AnalyticSurface::Cylinder {
                axis_point: Point3::new(0.0, 0.0, z0 - radius_m),
                axis: Vector3::x(),
                radius: radius_m,
            },
            clip: Some(Aabb {
                min: Point3::new(-10.0, -10.0, 0.0),
                max: Point3::new(10.0, 10.0, z0 - 1e-4),
            }),
            label: CYLINDER,
        },
    ];
    let p = AnalyticScanParams {
        width: w,
        height: h,
        sensor: ortho(w, h, pixel_m),
        noise_sigma_m: noise_m,
        seed,
        ..Default::default()
    };
    scan_scene(&patches, &p).unwrap()
}

/// Kinect v1 depth quantisation (1/8 pixel of disparity, baseline 75 mm, fx 525): the depth
/// step at range `z` is `z^2 / (525 * 0.075 * 8)` (3.2 mm at 1 m).
pub fn kinect_step(z: f64) -> f64 {
    z * z / (525.0 * 0.075 * 8.0)
}

/// A bottle (a cylinder of `radius_m`, 250 mm tall, label 2) standing on a table (label 1)
/// `distance_m` in front of a 640 x 480 Kinect-like pinhole that looks down at 30 degrees,
/// with Gaussian range noise of `1.4 mm z^2` and the depth quantised to [`kinect_step`].
pub fn kinect_bottle(radius_m: f64, distance_m: f64, seed: u64) -> AnalyticScan {
    let k = PinholeIntrinsics {
        fx: 525.0,
        fy: 525.0,
        cx: 319.5,
        cy: 239.5,
    };
    // World: table z = 0, bottle axis along z at the origin; camera 1 m away, 30 deg down.
    let el = 30f64.to_radians();
    let eye = Point3::new(0.0, -el.cos(), el.sin()) * distance_m;
    let world_from_sensor =
        marr_sim::analytic::look_at(&eye, &Point3::new(0.0, 0.0, 0.1), &Vector3::z());
    let patches = [
        ScenePatch {
            surface: AnalyticSurface::Plane {
                point: Point3::origin(),
                normal: Vector3::z(),
            },
            clip: Some(Aabb {
                min: Point3::new(-0.5 * distance_m, -0.4 * distance_m, -0.01),
                max: Point3::new(0.5 * distance_m, 0.5 * distance_m, 0.01),
            }),
            label: 1,
        },
        ScenePatch {
            surface: AnalyticSurface::Cylinder {
                axis_point: Point3::origin(),
                axis: Vector3::z(),
                radius: radius_m,
            },
            clip: Some(Aabb {
                min: Point3::new(-1.0, -1.0, 0.0),
                max: Point3::new(1.0, 1.0, 0.25),
            }),
            label: CYLINDER,
        },
    ];
    let p = AnalyticScanParams {
        width: 640,
        height: 480,
        sensor: SensorModel::Pinhole(k),
        world_from_sensor,
        noise_sigma_m: 0.0,
        seed,
    };
    let mut scan = scan_scene(&patches, &p).unwrap();
    // Range-dependent noise and quantisation along the ray (z of the sensor frame).
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let n01 = Normal::new(0.0, 1.0).unwrap();
    for (pt, &v) in scan.image.points.iter_mut().zip(&scan.image.valid) {
        if !v {
            continue;
        }
        let z = pt.z;
        let zn = z + 1.4e-3 * z * z * n01.sample(&mut rng);
        let step = kinect_step(z);
        let zq = (zn / step).round() * step;
        *pt = Point3::from(pt.coords * (zq / z));
    }
    scan
}

/// A prism lying on the floor `z = 1 m` (label 1): a ridge along y whose two faces (labels 2
/// and 3) meet at `fold_deg` (180 = flat), each face `face_m` wide, orthographic
/// `pixel_m` pixels, `noise_m` noise. `fold_deg = 90` is a right-angled roof (box-like);
/// 170 is a shallow fold that must stay two planes.
pub fn folded_planes(
    fold_deg: f64,
    face_m: f64,
    pixel_m: f64,
    noise_m: f64,
    seed: u64,
) -> AnalyticScan {
    let z0 = 1.0;
    let half = (180.0 - fold_deg).to_radians() / 2.0; // each face's tilt from horizontal
    let run = face_m * half.cos();
    let rise = face_m * half.sin();
    let ridge = Point3::new(0.0, 0.0, z0 - rise - 0.01);
    let face = |sx: f64, label: u32| ScenePatch {
        surface: AnalyticSurface::Plane {
            point: ridge,
            normal: Vector3::new(sx * half.sin(), 0.0, -half.cos()),
        },
        clip: Some(Aabb {
            min: Point3::new(if sx < 0.0 { -run } else { 0.0 }, -0.6 * face_m, 0.0),
            max: Point3::new(if sx < 0.0 { 0.0 } else { run }, 0.6 * face_m, 2.0),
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
        face(-1.0, 2),
        face(1.0, 3),
    ];
    let w = (2.6 * run / pixel_m).ceil() as usize;
    let h = (1.6 * face_m / pixel_m).ceil() as usize;
    let p = AnalyticScanParams {
        width: w,
        height: h,
        sensor: ortho(w, h, pixel_m),
        noise_sigma_m: noise_m,
        seed,
        ..Default::default()
    };
    scan_scene(&patches, &p).unwrap()
}

/// What the segmentation made of one ground-truth region.
#[derive(Debug, Clone)]
pub struct RegionReport {
    /// Machine regions with at least 10 % of their pixels on the ground-truth region.
    pub pieces: usize,
    /// The machine region that correctly detects it at T = 0.8, if any.
    pub correct: Option<u32>,
    /// The specialised surface of the largest piece.
    pub surface: Option<Specialised>,
}

/// Reports ground-truth region `g` of `gt` in `part` (Hoover at T = 0.8, ground-truth
/// regions of at least `min_px` pixels), specialising the largest piece on `points`.
pub fn report(
    gt: &[u32],
    part: &Partition,
    points: &[Point3<f64>],
    g: u32,
    min_px: usize,
) -> RegionReport {
    let n = part.regions.len();
    let mut on = vec![0usize; n];
    for r in 0..n {
        on[r] = part.regions[r]
            .pixels
            .iter()
            .filter(|&&i| gt[i as usize] == g)
            .count();
    }
    let pieces = (0..n)
        .filter(|&r| on[r] > 0 && on[r] * 10 >= part.regions[r].pixels.len())
        .count();
    let table = OverlapTable::new_points(gt, &part.labels, min_px, &[]).unwrap();
    let s = table.classify(0.8, None).unwrap();
    let correct =
        s.gt.iter()
            .find(|c| c.label == g)
            .and_then(|c| match c.class {
                GtClass::Correct { seg } => Some(seg),
                _ => None,
            });
    let surface = (0..n)
        .max_by_key(|&r| on[r])
        .filter(|&r| on[r] > 0)
        .and_then(|r| {
            let pts: Vec<Point3<f64>> = part.regions[r]
                .pixels
                .iter()
                .map(|&i| points[i as usize])
                .collect();
            specialise_surface(&part.regions[r].surface, &pts, &SpecialiseParams::default())
                .ok()
                .map(|s| s.surface)
        });
    RegionReport {
        pieces,
        correct,
        surface,
    }
}

/// Hoover correct detections at T = 0.8 over ground-truth regions of at least `min_px`.
pub fn correct_count(gt: &[u32], part: &Partition, min_px: usize) -> (usize, usize) {
    let s = OverlapTable::new_points(gt, &part.labels, min_px, &[])
        .unwrap()
        .classify(0.8, None)
        .unwrap();
    (s.correct, s.gt_regions)
}

/// A short name and the radius (metres) of a specialised surface.
pub fn kind_radius(s: &Specialised) -> (&'static str, f64) {
    match *s {
        Specialised::Plane { .. } => ("plane", f64::NAN),
        Specialised::Cylinder { radius, .. } => ("cylinder", radius),
        Specialised::Sphere { radius, .. } => ("sphere", radius),
        Specialised::Cone { .. } => ("cone", f64::NAN),
        _ => ("quadric", f64::NAN),
    }
}

/// Identity pose (re-exported for the scenes' callers).
pub fn identity() -> Isometry3<f64> {
    Isometry3::identity()
}
