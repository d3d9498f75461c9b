//! Verification of a posed model against a query view: how much of the query the posed
//! model explains, and how much of the model's visible side the query explains.
//!
//! - **Query explained**: the fraction of query points within the tolerance of the model
//!   surface at the pose (closest point on the mesh).
//! - **Model explained**: model surface samples are posed into the sensor frame; those
//!   facing the sensor (cosine above [`FACING_COS`]) that project into the query image are
//!   the predicted visible side. A sample is *occluded* when the query pixel it falls on
//!   holds a surface nearer than it by more than the tolerance (the object itself or
//!   clutter in front), and left out; it is *explained* when a query point of the 3 x 3
//!   pixels around lies within the tolerance; otherwise (nothing there, or the query sees
//!   through where the model should be) it counts against the pose. Self-occluded samples
//!   fall on pixels of the model's own front surface and are left out like any occluded one.
//! - **Score** = query explained x model explained, in `[0, 1]`. A wrong object or a wrong
//!   pose fails one of the two: a small model inside a large query explains little of the
//!   query, a large model behind a small query predicts surface where there is none.
//!
//! For sensors without a closed-form projection the model side cannot be predicted, and
//! the score is the query side alone.

use marr_geom::{Isometry3, Point3, RangeImage, SensorModel, Vector3};
use marr_register::icp::IcpTarget;

/// Model samples must face the sensor at least this much (cosine between the normal and
/// the direction to the sensor) to count as visible (grazing samples are often missing in
/// real scans).
pub const FACING_COS: f64 = 0.2;

/// The model's surface prepared for verification and ICP (model frame, metres).
pub struct ModelSurface {
    /// Closest-point target over the mesh triangles (verification).
    pub target: IcpTarget,
    /// Dense surface samples with normals as a cloud target (point-to-plane ICP: on a mesh
    /// target marr's point-to-plane ICP found its normal equations rank deficient at every
    /// pose, measured on the built-in parts).
    pub icp_target: IcpTarget,
    /// Uniform surface samples with outward unit normals.
    pub samples: Vec<(Point3<f64>, Vector3<f64>)>,
    /// Diagonal of the mesh's bounding box (metres).
    pub diameter_m: f64,
}

/// Result of [`verify`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Verification {
    /// Query explained x model explained.
    pub score: f64,
    /// Fraction of query points within the tolerance of the posed model.
    pub query_explained: f64,
    /// Fraction of the model's predicted visible samples the query explains (NaN when the
    /// sensor has no projection).
    pub model_explained: f64,
    /// Predicted visible (not occluded) model samples.
    pub model_visible: usize,
    /// The distance tolerance used (metres).
    pub tolerance_m: f64,
}

fn range_of(sensor: &SensorModel, p: &Point3<f64>) -> f64 {
    match sensor {
        SensorModel::Orthographic { .. } => p.z,
        _ => p.coords.norm(),
    }
}

fn toward_sensor(sensor: &SensorModel, p: &Point3<f64>) -> Vector3<f64> {
    let t = sensor.toward_sensor(p);
    t.try_normalize(1e-300).unwrap_or(Vector3::z())
}

/// Scores `sensor_from_model` (module docs). `query` are sensor-frame query points (a
/// subsample), `image` the query range image they come from (for the model side); every
/// `sample_stride`-th model sample is used.
pub fn verify(
    query: &[Point3<f64>],
    image: &RangeImage,
    model: &ModelSurface,
    sensor_from_model: &Isometry3<f64>,
    tolerance_m: f64,
    sample_stride: usize,
) -> Verification {
    let side = model_side(image, model, sensor_from_model, tolerance_m, sample_stride);
    with_query_side(side, query, model, sensor_from_model)
}

/// The model side of [`verify`] alone: which posed samples are visible and explained. It
/// costs a projection per sample, the query side a closest-point search per query point,
/// so a caller ranking many poses can compute this first: the score never exceeds
/// [`ModelSide::bound`].
pub fn model_side(
    image: &RangeImage,
    model: &ModelSurface,
    sensor_from_model: &Isometry3<f64>,
    tolerance_m: f64,
    sample_stride: usize,
) -> ModelSide {
    let (w, h) = (image.width as i64, image.height as i64);
    let projectable = image.sensor.project(&Point3::new(0.0, 0.0, 1.0)).is_some();
    let (mut visible, mut explained) = (0usize, 0usize);
    if projectable {
        for (x, n) in model.samples.iter().step_by(sample_stride.max(1)) {
            let p = sensor_from_model * x;
            let nn = sensor_from_model.rotation * n;
            if nn.dot(&toward_sensor(&image.sensor, &p)) < FACING_COS {
                continue;
            }
            let Some(uv) = image.sensor.project(&p) else {
                continue;
            };
            let (c, r) = (uv.x.round() as i64, uv.y.round() as i64);
            if c < 0 || r < 0 || c >= w || r >= h {
                continue;
            }
            let i = (r * w + c) as usize;
            let rp = range_of(&image.sensor, &p);
            if image.valid[i] && range_of(&image.sensor, &image.points[i]) < rp - tolerance_m {
                continue; // occluded
            }
            visible += 1;
            let mut hit = false;
            'win: for dr in -1..=1 {
                for dc in -1..=1 {
                    let (rr, cc) = (r + dr, c + dc);
                    if rr < 0 || cc < 0 || rr >= h || cc >= w {
                        continue;
                    }
                    let j = (rr * w + cc) as usize;
                    if image.valid[j] && (image.points[j] - p).norm() <= tolerance_m {
                        hit = true;
                        break 'win;
                    }
                }
            }
            if hit {
                explained += 1;
            }
        }
    }
    ModelSide {
        projectable,
        visible,
        explained,
        tolerance_m,
    }
}

/// The model side of a verification ([`model_side`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelSide {
    /// Whether the sensor projects (else the score is the query side alone).
    pub projectable: bool,
    /// Predicted visible samples.
    pub visible: usize,
    /// Of those, the ones a query point explains.
    pub explained: usize,
    /// The distance tolerance used (metres).
    pub tolerance_m: f64,
}

impl ModelSide {
    /// The fraction of the visible side explained (NaN without a projection).
    pub fn fraction(&self) -> f64 {
        if self.projectable {
            self.explained as f64 / self.visible.max(1) as f64
        } else {
            f64::NAN
        }
    }

    /// An upper bound of the score the query side can make of it: the fraction, or 1
    /// without a projection.
    pub fn bound(&self) -> f64 {
        if self.projectable {
            self.fraction()
        } else {
            1.0
        }
    }
}

/// Completes a [`model_side`] into the [`verify`] result with the query side.
pub fn with_query_side(
    side: ModelSide,
    query: &[Point3<f64>],
    model: &ModelSurface,
    sensor_from_model: &Isometry3<f64>,
) -> Verification {
    let model_from_sensor = sensor_from_model.inverse();
    let near = query
        .iter()
        .filter(|p| {
            model
                .target
                .within(&(model_from_sensor * *p), side.tolerance_m)
        })
        .count();
    let query_explained = near as f64 / query.len().max(1) as f64;
    let model_explained = side.fraction();
    let score = if side.projectable {
        query_explained * model_explained
    } else {
        query_explained
    };
    Verification {
        score,
        query_explained,
        model_explained,
        model_visible: side.visible,
        tolerance_m: side.tolerance_m,
    }
}
