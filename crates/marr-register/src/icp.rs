//! Iterative closest point (seed 002 §2.1; Besl & McKay 1992) with the seed's
//! normal-compatibility test, distance gating, trimming, robust weighting, relative-error
//! stopping, divergence detection and coarse-to-fine levels.
//!
//! One entry point, [`register_icp`], over a prepared [`IcpTarget`] (a cloud, searched
//! through a dense grid sized by each level's gate and built on first use, or a mesh
//! indexed by a triangle BVH; reusable across many sources and threads). Each iteration:
//!
//! 1. every finite source point, moved by the current estimate, is matched to its closest
//!    target point (cloud) or closest point on the closest triangle (mesh), in parallel;
//!    pairs farther than the level's gate (`max_correspondence_distance_m`) are dropped.
//!    The search is exact within the gate and only looks within it; each query starts
//!    from the previous iteration's match of the same point and from the match of the
//!    previous point in scan order, which bound it from the first step (`icp/grid.rs`);
//! 2. with [`IcpParams::normal_compatibility_rad`] = θ and normals on both sides, pairs with
//!    `n_target · (R n_source) <= cos θ` are rejected (seed §2.1); with
//!    [`IcpParams::normal_compatibility_final_rad`] the angle is lowered once the last level
//!    has converged at θ, and the level runs on to convergence at the lower angle;
//! 3. the worst pairs beyond [`IcpParams::trim_fraction`] are dropped, the rest weighted by
//!    the [`RobustKernel`] (its scale can follow the residuals: `factor * 1.4826 * MAD`);
//! 4. the increment is estimated ([`IcpMethod`]); the normal test is re-applied with the
//!    new rotation and the increment recomputed "until no point violates" it (seed §2.1; at
//!    most [`MAX_NORMAL_PASSES`] passes);
//! 5. point-to-point only: when successive increments agree in direction and shrink, the
//!    last one is extrapolated (Besl & McKay's accelerated ICP,
//!    [`IcpParams::accelerate_point_to_point`]);
//! 6. stop when the relative change of the error between two iterations falls below
//!    [`IcpParams::relative_error_stop`] (seed: 0.01 - 0.001) at a fixed point of the pose
//!    (point-to-point: the motion still to come, extrapolated from the decay of the
//!    increments, below [`IcpParams::fixed_point_tolerance`] of the gate; its error levels
//!    off, or over gated pairs rises, while the pose still slides) and not after an error
//!    rise over the last [`IcpParams::divergence_window`] iterations, or when the increment
//!    becomes negligible; on the iteration cap ([`StopReason::MaxIterations`], or
//!    [`StopReason::ErrorRising`] when the error was rising then); or when the error grows
//!    (by more than [`DIVERGENCE_GROWTH`]) for [`IcpParams::divergence_window`] iterations
//!    in a row above its starting value, or half of the initial correspondences are lost (the seed's
//!    poor-start symptom: "the mean square error e tends to increase or even diverge").
//!
//! Every pass over the correspondences (matching with the first normal test, the normal
//! re-tests, the point-to-plane normal equations) runs in parallel over fixed chunks of
//! 512 source points whose partial sums are merged in chunk order, so the result is
//! bit-identical for any thread count; one match buffer serves every pass of a call.
//! Only the trimming / MAD selection of the kernel scale and the 6 x 6 solve are serial.
//!
//! After the loop, the final pairs' geometric stability (Gelfand et al. 2003,
//! [`stability`]) says which motions the overlap leaves (nearly) free:
//! [`IcpResult::stability`] flags a pose that sliding surfaces (a plane, a cylinder, a
//! gently curved patch) do not pin down, whatever the stop reason; `Converged` only means
//! the iteration settled.
//!
//! Failing to converge is a [`StopReason`], never an error, and never reported as
//! `Converged`. Errors ([`RegisterError`]) are for inputs the loop cannot start on.
//!
//! The reported [`IcpResult::rmse_m`] is the root mean square Euclidean distance of the
//! gated pairs at the returned pose (Open3D's `inlier_rmse`), and
//! [`IcpResult::inlier_fraction`] their share of the finite source points (Open3D's
//! `fitness`), both re-measured after the last update.

pub mod bench;
mod estimate;
mod grid;
pub mod stability;

pub use estimate::{Pair, MIN_CONDITION};
pub use stability::{Stability, WeakMotion, DEFAULT_WEAK_CONSTRAINT_CONDITION};

use crate::mesh_distance::MeshDistance;
use crate::RegisterError;
use marr_geom::median::median_upper;
use marr_geom::{PointCloud, TriangleMesh};
use nalgebra::{Isometry3, Point3, Vector3};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::sync::Arc;

/// Maximum re-estimations per iteration for the normal-compatibility test (the seed reports
/// "only two or three ICP passes are necessary at each iteration").
pub const MAX_NORMAL_PASSES: usize = 5;

/// Relative growth of the error per iteration counted towards divergence (1%): smaller
/// creeps happen at a fixed point as the robust kernel re-weights.
pub const DIVERGENCE_GROWTH: f64 = 0.01;

/// Relative gain of gated pairs (2 %) above which an iteration's error growth is not
/// counted towards divergence: the new pairs, not a worse pose, raised the error.
pub const PAIR_GAIN: f64 = 0.02;

/// Largest Besl-McKay extrapolation, as a multiple of the last increment (their cap, 25).
pub const MAX_EXTRAPOLATION: f64 = 25.0;

/// Point-to-plane and point-to-triangle: the seed's relative-error stop counts as convergence
/// only when the last Gauss-Newton increment moved the level's points (RMS, 6-D motion) by
/// at most this many times [`IcpParams::fixed_point_tolerance`] times the level's gate
/// (10 * 1e-3 * 10 mm = 0.1 mm at the defaults). A single-iteration pause of the gated RMSE
/// during a 0.4 degree step otherwise reads as convergence (QA: point-to-triangle
/// bun180 -> bun090 stopped 3.24 degrees from bun.conf).
pub const PLANE_SETTLE_FACTOR: f64 = 10.0;

/// Successive increments within this angle (in the 6-D increment space) may be extrapolated
/// (Besl & McKay's `delta theta` = 10 degrees).
pub const EXTRAPOLATION_MAX_ANGLE_RAD: f64 = 10.0 * std::f64::consts::PI / 180.0;

/// The error metric minimised at each iteration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IcpMethod {
    /// Point-to-point distance, solved in closed form by Horn's quaternion (seed eq. 1).
    PointToPoint,
    /// Distance to the target's tangent plane, linearised least squares; needs target normals
    /// (a cloud's `normals`, or a mesh's face normals).
    PointToPlane,
    /// The seed's choice for triangulated models: the closest point on the closest triangle
    /// of a mesh target (BVH), minimising the distance to that triangle's plane (face normal;
    /// the point-to-plane step, whose residual then equals the point-triangle distance for
    /// points projecting inside their triangle). Needs an [`IcpTarget::from_mesh`] target.
    PointToTriangle,
}

impl IcpMethod {
    /// The method's name as the CLI spells it.
    pub fn name(self) -> &'static str {
        match self {
            Self::PointToPoint => "point-to-point",
            Self::PointToPlane => "point-to-plane",
            Self::PointToTriangle => "point-to-triangle",
        }
    }
}

/// Scale of a robust kernel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum KernelScale {
    /// A fixed scale (metres).
    Fixed(f64),
    /// `max(factor * 1.4826 * median|r|, min_m, s)`, re-estimated every iteration from the
    /// non-zero gated residuals (the MAD estimate of their standard deviation, Zhang 1994's
    /// adaptive threshold in robust form). Tukey's 95%-efficiency constant is
    /// `factor = 4.685`. `s` is the source's sampling spacing at the level (the median
    /// nearest-neighbour distance, or the level's voxel): closest-point matching does not
    /// resolve residuals below it, and without that floor the scale collapsed on depth
    /// camera frames, where walls give near-zero point-to-plane residuals whatever the
    /// in-plane motion (Open3D's Redwood frames 0 -> 1: 43 -> 3.9 -> 0.9 -> 0.08 mm in
    /// four iterations, then "converged" 1 cm short of the reference pose). On the bunny
    /// scans (0.5-0.7 mm spacing, MAD scale about 0.7 mm) the floor rarely binds.
    Adaptive {
        /// Multiple of the robust standard deviation.
        factor: f64,
        /// Floor of the scale (metres), e.g. the sensor noise.
        min_m: f64,
    },
}

/// Robust weighting of the residuals `r` (metres) of the gated pairs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RobustKernel {
    /// Plain least squares (weight 1).
    None,
    /// Huber: weight 1 for `|r| <= k`, `k / |r|` beyond.
    Huber(KernelScale),
    /// Tukey's biweight: `(1 - (r/c)^2)^2` for `|r| < c`, 0 beyond (a soft gate).
    Tukey(KernelScale),
}

impl RobustKernel {
    fn validate(&self) -> Result<(), RegisterError> {
        let bad = |reason: String| RegisterError::InvalidParameter {
            name: "robust_kernel",
            reason,
        };
        match self {
            Self::None => Ok(()),
            Self::Huber(s) | Self::Tukey(s) => match *s {
                KernelScale::Fixed(v) if !(v.is_finite() && v > 0.0) => {
                    Err(bad(format!("fixed scale {v} m is not positive and finite")))
                }
                KernelScale::Adaptive { factor, min_m }
                    if !(factor.is_finite()
                        && factor > 0.0
                        && min_m.is_finite()
                        && min_m >= 0.0) =>
                {
                    Err(bad(format!(
                        "adaptive scale needs factor > 0 and min_m >= 0 (got {factor}, {min_m} m)"
                    )))
                }
                _ => Ok(()),
            },
        }
    }
}

/// One coarse-to-fine level.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScaleLevel {
    /// Voxel size (metres) of the source subsample at this level (one point kept per voxel);
    /// 0 keeps every point.
    pub voxel_m: f64,
    /// Correspondence gate at this level (metres).
    pub max_correspondence_distance_m: f64,
    /// Iteration cap at this level.
    pub max_iterations: usize,
}

/// Coarse-to-fine schedule.
#[derive(Debug, Clone, PartialEq)]
pub enum Multiscale {
    /// One level: all source points, [`IcpParams::max_correspondence_distance_m`] and
    /// [`IcpParams::max_iterations`].
    Off,
    /// With `s` the median nearest-neighbour spacing of the source, levels at voxels `4 s`
    /// (gate `2 d`) and `2 s` (gate `1.5 d`), then the full cloud at gate
    /// `d` = [`IcpParams::max_correspondence_distance_m`], each capped at
    /// [`IcpParams::max_iterations`]; sources under 2,000 points run one level, as
    /// [`Multiscale::Off`]. Organised sources (range images, depth frames) too: they used
    /// to run one level, and Open3D's Redwood depth frames 2 -> 0 and 3 -> 0 (47 and 70 mm
    /// apart) stopped 43 and 68 mm from the reference poses with the 10 mm default gate; with
    /// the levels they come within 4.6-4.7 mm (Open3D's point-to-plane ICP: 3.8 mm at 10 mm).
    Auto,
    /// Explicit levels, run in order (coarse first); the last one gives the final gate.
    Levels(Vec<ScaleLevel>),
}

/// Parameters of [`register_icp`].
#[derive(Debug, Clone, PartialEq)]
pub struct IcpParams {
    /// Error metric (default point-to-plane).
    pub method: IcpMethod,
    /// Correspondence gate (metres, default 0.01): pairs farther apart are ignored. Set it to
    /// about 2-3 times the expected initial misalignment.
    pub max_correspondence_distance_m: f64,
    /// Iteration cap per level (default 50; the seed reports "typically 100 iterations" for
    /// point-to-point, point-to-plane needs far fewer; Open3D's default is 30).
    pub max_iterations: usize,
    /// Stop when `|e_{k-1} - e_k| / e_{k-1}` falls below this (dimensionless; seed §2.1:
    /// "typical values ranging between 0.01 and 0.001"; default 1e-3).
    pub relative_error_stop: f64,
    /// Also stop when an increment rotates less than this (radians; default 1e-5, 0.0006°)
    /// and moves less than [`IcpParams::min_increment_translation_m`]: the Euclidean error
    /// of gated pairs can creep by 1e-4 per iteration at a fixed point while the pose no
    /// longer moves (PCL's `transformation_epsilon`).
    pub min_increment_rotation_rad: f64,
    /// Translation part of the increment stop (metres; default 1e-6), measured as the motion
    /// of the level's points' centroid (frame-independent).
    pub min_increment_translation_m: f64,
    /// The relative-error stop only counts as convergence when the pose is at a fixed point:
    /// the motion still to come, extrapolated from the last two increments as a geometric
    /// series (`m_k rho / (1 - rho)`, `rho = m_k / m_{k-1}`, `m` the RMS displacement of the
    /// level's points by one increment), must be below this fraction of the level's gate
    /// (dimensionless; default 1e-3: 10 um at the 10 mm default gate). Point-to-point ICP
    /// converges linearly along sliding directions, so its error can level off (or, over
    /// gated pairs, rise) while the pose still moves degrees from its optimum; such a run
    /// keeps iterating. 0 disables the check (the error change alone decides). Applies to
    /// [`IcpMethod::PointToPoint`] only: the Gauss-Newton plane steps converge in a few
    /// iterations; for them the error test needs only the last increment to have moved the
    /// points at most [`PLANE_SETTLE_FACTOR`] times this fraction of the gate.
    pub fixed_point_tolerance: f64,
    /// Besl & McKay's (1992, §IV.C) accelerated ICP for [`IcpMethod::PointToPoint`]: when two
    /// successive increments point the same way (within 10 degrees, in the 6-D space of
    /// rotation times the RMS radius and centroid displacement) and shrink (`rho < 1`), the
    /// last one is extrapolated by `rho / (1 - rho)` (at most [`MAX_EXTRAPOLATION`] times),
    /// the remaining sum of the geometric series. Default on; other methods ignore it (their
    /// Gauss-Newton steps converge in a few iterations).
    pub accelerate_point_to_point: bool,
    /// Normal-compatibility angle θ (radians; seed §2.1: 5° < θ < 10°, default 10°). `None`
    /// disables the test. Applied only when source and target both carry normals
    /// ([`IcpResult::normal_test_applied`] says whether it was).
    pub normal_compatibility_rad: Option<f64>,
    /// The rejection angle "lowered as the matching process converges" (seed §2.1; radians,
    /// at most [`IcpParams::normal_compatibility_rad`]; default `None`: a fixed angle). When
    /// set, the last level first converges with the test at `normal_compatibility_rad`, then
    /// the angle drops to this one and the level iterates again until it converges (or its
    /// iteration limit). A two-stage schedule: the seed leaves the schedule open; at the
    /// converged pose the remaining misalignment no longer widens the normal differences, so
    /// the tighter test only drops pairs whose normals disagree (creases, noise, the far
    /// side of thin parts). `IcpResult::normal_angle_lowered` says whether it happened.
    /// Measured on the seven Stanford bunny pairs from 5 deg / 5 mm starts
    /// (`tests/icp_bunny.rs`): lowered from 10 to 5 deg, the mean error is 0.115 deg /
    /// 0.160 mm against 0.110 deg / 0.156 mm fixed, one pair better, the narrowest-overlap
    /// pair worse (0.247 -> 0.288 deg); hence no schedule by default.
    pub normal_compatibility_final_rad: Option<f64>,
    /// Fraction of the gated pairs kept, best first (1.0 = no trimming; trimmed ICP,
    /// Chetverikov 2002).
    pub trim_fraction: f64,
    /// Robust weighting (default Tukey with adaptive scale `4.685 * 1.4826 * MAD`).
    pub robust_kernel: RobustKernel,
    /// Coarse-to-fine schedule (default [`Multiscale::Auto`]).
    pub multiscale: Multiscale,
    /// Fewest usable pairs to estimate an increment (default 10; at least 3).
    pub min_correspondences: usize,
    /// Consecutive error increases (each above the level's starting error) reported as
    /// divergence (default 3).
    pub divergence_window: usize,
    /// Use at most this many source points per level (a seeded random subset); `None` uses all.
    pub max_source_points: Option<usize>,
    /// Seed of the random subset.
    pub seed: u64,
    /// After the loop stops (any method, any stop reason), the geometric stability of the
    /// final pairs is analysed ([`IcpResult::stability`], Gelfand et al. 2003; see
    /// [`stability`]) and the pose flagged as weakly constrained when the condition
    /// `λ_min / λ_max` of its normalised 6 x 6 point-to-plane constraint matrix is below this
    /// (dimensionless, in `[0, 1]`; default [`DEFAULT_WEAK_CONSTRAINT_CONDITION`] = 1e-3,
    /// calibrated on the Stanford bunny and Open3D fragment pairs versus smooth, planar and
    /// cylindrical overlaps: see that constant). `None` skips the analysis
    /// (`stability` is then `None`). Unlike [`MIN_CONDITION`], which refuses a
    /// point-to-plane step, this only reports.
    pub weak_constraint_condition: Option<f64>,
}

impl Default for IcpParams {
    fn default() -> Self {
        Self {
            method: IcpMethod::PointToPlane,
            max_correspondence_distance_m: 0.01,
            max_iterations: 50,
            relative_error_stop: 1e-3,
            min_increment_rotation_rad: 1e-5,
            min_increment_translation_m: 1e-6,
            fixed_point_tolerance: 1e-3,
            accelerate_point_to_point: true,
            normal_compatibility_rad: Some(10f64.to_radians()),
            normal_compatibility_final_rad: None,
            trim_fraction: 1.0,
            robust_kernel: RobustKernel::Tukey(KernelScale::Adaptive {
                factor: 4.685,
                min_m: 0.0,
            }),
            multiscale: Multiscale::Auto,
            min_correspondences: 10,
            divergence_window: 3,
            max_source_points: None,
            seed: 0,
            weak_constraint_condition: Some(DEFAULT_WEAK_CONSTRAINT_CONDITION),
        }
    }
}

impl IcpParams {
    /// Checks every field.
    ///
    /// # Errors
    /// [`RegisterError::InvalidParameter`] naming the field.
    pub fn validate(&self) -> Result<(), RegisterError> {
        let bad =
            |name: &'static str, reason: String| RegisterError::InvalidParameter { name, reason };
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !pos(self.max_correspondence_distance_m) {
            return Err(bad(
                "max_correspondence_distance_m",
                format!(
                    "{} m is not a positive finite length",
                    self.max_correspondence_distance_m
                ),
            ));
        }
        if self.max_iterations == 0 {
            return Err(bad("max_iterations", "must be at least 1".into()));
        }
        if !(self.relative_error_stop.is_finite() && self.relative_error_stop >= 0.0) {
            return Err(bad(
                "relative_error_stop",
                format!("{} is not a non-negative number", self.relative_error_stop),
            ));
        }
        for (name, v) in [
            (
                "min_increment_rotation_rad",
                self.min_increment_rotation_rad,
            ),
            (
                "min_increment_translation_m",
                self.min_increment_translation_m,
            ),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(name, format!("{v} is not a non-negative number")));
            }
        }
        if !(self.fixed_point_tolerance.is_finite() && self.fixed_point_tolerance >= 0.0) {
            return Err(bad(
                "fixed_point_tolerance",
                format!(
                    "{} is not a non-negative number",
                    self.fixed_point_tolerance
                ),
            ));
        }
        if let Some(t) = self.normal_compatibility_rad {
            if !(t.is_finite() && t > 0.0 && t <= std::f64::consts::PI) {
                return Err(bad(
                    "normal_compatibility_rad",
                    format!("{t} rad is outside (0, pi]"),
                ));
            }
        }
        if let Some(f) = self.normal_compatibility_final_rad {
            let start = self
                .normal_compatibility_rad
                .unwrap_or(std::f64::consts::PI);
            if !(f.is_finite() && f > 0.0 && f <= start) {
                return Err(bad(
                    "normal_compatibility_final_rad",
                    format!("{f} rad is outside (0, normal_compatibility_rad = {start}]"),
                ));
            }
        }
        if !(self.trim_fraction > 0.0 && self.trim_fraction <= 1.0) {
            return Err(bad(
                "trim_fraction",
                format!("{} is outside (0, 1]", self.trim_fraction),
            ));
        }
        self.robust_kernel.validate()?;
        if self.min_correspondences < 3 {
            return Err(bad(
                "min_correspondences",
                format!(
                    "a rigid motion needs at least 3 pairs, got {}",
                    self.min_correspondences
                ),
            ));
        }
        if self.divergence_window == 0 {
            return Err(bad("divergence_window", "must be at least 1".into()));
        }
        if let Some(t) = self.weak_constraint_condition {
            stability::validate_min_condition(t)?;
        }
        if self.max_source_points == Some(0) {
            return Err(bad("max_source_points", "must be positive".into()));
        }
        if let Multiscale::Levels(levels) = &self.multiscale {
            if levels.is_empty() {
                return Err(bad("multiscale", "no level given".into()));
            }
            for l in levels {
                if !(l.voxel_m.is_finite()
                    && l.voxel_m >= 0.0
                    && pos(l.max_correspondence_distance_m))
                    || l.max_iterations == 0
                {
                    return Err(bad(
                        "multiscale",
                        format!(
                            "level {l:?} needs voxel_m >= 0, a positive gate and iterations >= 1"
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Why the iteration stopped.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum StopReason {
    /// The relative error change fell below [`IcpParams::relative_error_stop`] with the pose
    /// at a fixed point ([`IcpParams::fixed_point_tolerance`]), the increment fell below the
    /// `min_increment_*` bounds, or the error reached zero, at the last level.
    Converged,
    /// The iteration cap of the last level was reached with the pose still moving (not at a
    /// fixed point) and the error not rising.
    MaxIterations,
    /// The iteration cap of the last level was reached while the error rose over the last
    /// [`IcpParams::divergence_window`] iterations (staying below its start, else
    /// [`StopReason::Diverged`]): the pose is not at a fixed point and may be moving away
    /// from the optimum.
    ErrorRising,
    /// The error grew for [`IcpParams::divergence_window`] iterations above its start, or
    /// half of the correspondences were lost: a poor start (seed §2.1).
    Diverged,
    /// Fewer than [`IcpParams::min_correspondences`] usable pairs (no overlap within the gate,
    /// too few points, every pair rejected).
    TooFewCorrespondences,
    /// The increment was not determined by the geometry; the reason says why.
    Degenerate(String),
}

/// Diagnostics of one iteration.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct IterationStats {
    /// Coarse-to-fine level (0 = first).
    pub level: usize,
    /// RMS Euclidean distance of the gated pairs before this iteration's update (metres).
    pub rmse_m: f64,
    /// Pairs used in the estimate (after gating, normal test, trimming and zero weights).
    pub inliers: usize,
    /// Pairs removed by the normal-compatibility test over all passes.
    pub normal_rejections: usize,
    /// Robust-kernel scale used (metres; NaN without a kernel).
    pub kernel_scale_m: f64,
    /// Rotation angle of this iteration's increment (radians).
    pub delta_rotation_rad: f64,
    /// Translation length of this iteration's increment (metres).
    pub delta_translation_m: f64,
    /// Besl-McKay extrapolation applied after the increment (multiple of the increment added;
    /// 0 = none, see [`IcpParams::accelerate_point_to_point`]).
    pub extrapolation: f64,
}

/// Output of [`register_icp`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct IcpResult {
    /// The estimate: `p_in_target = target_from_source * p_in_source`.
    pub target_from_source: Isometry3<f64>,
    /// RMS Euclidean distance (metres) of the pairs within the final gate at the returned
    /// pose (NaN when there are none).
    pub rmse_m: f64,
    /// Pairs within the final gate at the returned pose over finite source points.
    pub inlier_fraction: f64,
    /// Total iterations over all levels.
    pub iterations: usize,
    /// Why it stopped.
    pub stop_reason: StopReason,
    /// Whether the normal-compatibility test ran (both sides had normals and θ was set).
    pub normal_test_applied: bool,
    /// Whether the test's angle was lowered to [`IcpParams::normal_compatibility_final_rad`]
    /// after the last level converged at the first angle.
    pub normal_angle_lowered: bool,
    /// Per-iteration diagnostics, in order.
    pub history: Vec<IterationStats>,
    /// Geometric stability of the pairs within the final gate at the returned pose (target
    /// frame; the pairs and weights the estimator would use next: normal-compatible, trimmed
    /// and robustly weighted), with [`Stability::weakly_constrained`] set below
    /// [`IcpParams::weak_constraint_condition`]. `None` when that is `None` or fewer than
    /// [`stability::MIN_STABILITY_PAIRS`] pairs remain.
    pub stability: Option<Stability>,
}

impl IcpResult {
    /// Whether the stop reason is [`StopReason::Converged`].
    pub fn converged(&self) -> bool {
        self.stop_reason == StopReason::Converged
    }
}

/// Closest-point search over a cloud target: dense grids sized by the correspondence gate
/// ([`grid`]), built on first use for each gate and cached, with a k-d tree over `f32`
/// copies of the finite target points (built on first use) for unbounded queries and for
/// gates too small for a dense grid over the target's extent. Matches' distances are
/// recomputed in `f64`.
struct CloudIndex {
    /// Indices of the finite target points.
    valid: Vec<u32>,
    tree: std::sync::OnceLock<Option<kiddo::ImmutableKdTree<f32, 3>>>,
    /// Grids by gate (bit pattern of the gate in metres), most recent last; `None` = the
    /// dense grid was refused, use the tree.
    grids: std::sync::Mutex<Vec<(u64, Arc<Option<grid::Grid>>)>>,
}

/// Most grids kept per target (one per distinct gate, e.g. the coarse-to-fine levels).
const MAX_CACHED_GRIDS: usize = 6;

/// Cell budget of a dense grid: `max(GRID_CELLS_PER_POINT * n, GRID_MIN_CELLS)`.
const GRID_CELLS_PER_POINT: usize = 24;
const GRID_MIN_CELLS: usize = 1 << 20;

impl CloudIndex {
    fn tree(&self, points: &[Point3<f64>]) -> Option<&kiddo::ImmutableKdTree<f32, 3>> {
        self.tree
            .get_or_init(|| {
                let coords: Vec<[f32; 3]> = self
                    .valid
                    .iter()
                    .map(|&i| {
                        let p = &points[i as usize];
                        [p.x as f32, p.y as f32, p.z as f32]
                    })
                    .collect();
                kiddo::ImmutableKdTree::new_from_slice(&coords).ok()
            })
            .as_ref()
    }

    fn grid(&self, points: &[Point3<f64>], gate: f64) -> Arc<Option<grid::Grid>> {
        let key = gate.to_bits();
        let mut cache = self
            .grids
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some((_, g)) = cache.iter().find(|(k, _)| *k == key) {
            return Arc::clone(g);
        }
        let budget = (GRID_CELLS_PER_POINT * self.valid.len()).max(GRID_MIN_CELLS);
        let g = Arc::new(grid::Grid::build_for_gate(
            points,
            &self.valid,
            gate,
            budget,
        ));
        if cache.len() >= MAX_CACHED_GRIDS {
            cache.remove(0);
        }
        cache.push((key, Arc::clone(&g)));
        g
    }
}

/// What one `correspond` pass searches with (fetched once per pass, not per query).
enum Searcher<'a> {
    Grid(Arc<Option<grid::Grid>>, &'a CloudIndex),
    Mesh(&'a MeshDistance),
}

enum Index {
    Cloud(CloudIndex),
    Mesh(MeshDistance),
}

/// A registration target, indexed once for closest-point queries and reusable across calls
/// (and threads).
pub struct IcpTarget {
    index: Index,
    points: Vec<Point3<f64>>,
    normals: Option<Vec<Vector3<f64>>>,
}

impl std::fmt::Debug for IcpTarget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IcpTarget")
            .field(
                "kind",
                &match self.index {
                    Index::Cloud(_) => "cloud",
                    Index::Mesh(_) => "mesh",
                },
            )
            .field("points", &self.points.len())
            .field("normals", &self.normals.is_some())
            .finish()
    }
}

impl IcpTarget {
    /// Prepares a cloud (its finite points; the search grids and the k-d tree for
    /// unbounded [`IcpTarget::closest`] queries are built on first use). Its `normals`, if present, are
    /// used by point-to-plane and the normal test (NaN normals exclude their point from
    /// point-to-plane pairs).
    ///
    /// # Errors
    /// [`RegisterError::Geom`] for inconsistent attribute arrays or no finite point.
    pub fn from_cloud(cloud: &PointCloud) -> Result<Self, RegisterError> {
        cloud.validate()?;
        if cloud.len() > u32::MAX as usize {
            return Err(RegisterError::InvalidParameter {
                name: "target",
                reason: format!("{} points exceed the 2^32 index limit", cloud.len()),
            });
        }
        let valid: Vec<u32> = (0..cloud.len())
            .filter(|&i| {
                let p = &cloud.points[i];
                finite_point(p) && p.coords.iter().all(|v| v.abs() < 1e30)
            })
            .map(|i| i as u32)
            .collect();
        if valid.is_empty() {
            return Err(RegisterError::NotEnoughPoints {
                what: "ICP target (finite points)",
                need: 1,
                got: 0,
            });
        }
        let index = CloudIndex {
            valid,
            tree: std::sync::OnceLock::new(),
            grids: std::sync::Mutex::new(Vec::new()),
        };
        Ok(Self {
            index: Index::Cloud(index),
            points: cloud.points.clone(),
            normals: cloud.normals.clone(),
        })
    }

    /// Indexes a mesh (BVH over its triangles); face normals serve point-to-plane,
    /// point-to-triangle and the normal test.
    ///
    /// # Errors
    /// [`RegisterError::Geom`] for bad face indices, [`RegisterError::NotEnoughPoints`] when
    /// no triangle has positive area.
    pub fn from_mesh(mesh: &TriangleMesh) -> Result<Self, RegisterError> {
        let bvh = MeshDistance::build(mesh)?;
        Ok(Self {
            index: Index::Mesh(bvh),
            points: Vec::new(),
            normals: None,
        })
    }

    /// Whether the target is a mesh.
    pub fn is_mesh(&self) -> bool {
        matches!(self.index, Index::Mesh(_))
    }

    /// Whether normals are available (always for a mesh).
    pub fn has_normals(&self) -> bool {
        self.is_mesh() || self.normals.is_some()
    }

    /// Closest target point to `q` within `max_distance_m`, with the target normal there
    /// (NaN when unknown) and the squared distance.
    pub fn closest(
        &self,
        q: &Point3<f64>,
        max_distance_m: f64,
    ) -> Option<(Point3<f64>, Vector3<f64>, f64)> {
        match &self.index {
            Index::Cloud(ci) => {
                if !finite_point(q) {
                    return None;
                }
                let r = ci
                    .tree(&self.points)?
                    .query(&[q.x as f32, q.y as f32, q.z as f32])
                    .nearest_one::<kiddo::SquaredEuclidean<f32>>()
                    .execute();
                let i = *ci.valid.get(r.item as usize)?;
                self.cloud_match(i, q, max_distance_m)
            }
            Index::Mesh(bvh) => bvh
                .closest(q, max_distance_m)
                .map(|c| (c.point, c.normal, c.dist_sq)),
        }
    }

    /// Whether a target point lies within `max_distance_m` of `q`: the answer of
    /// `closest(q, max_distance_m).is_some()`, on a mesh without finding the closest
    /// triangle ([`MeshDistance::within`]).
    pub fn within(&self, q: &Point3<f64>, max_distance_m: f64) -> bool {
        match &self.index {
            Index::Cloud(_) => self.closest(q, max_distance_m).is_some(),
            Index::Mesh(bvh) => bvh.within(q, max_distance_m),
        }
    }
}

impl IcpTarget {
    /// The target point `i` as a match for `q` if within `gate` (`f64` distance).
    fn cloud_match(
        &self,
        i: u32,
        q: &Point3<f64>,
        gate: f64,
    ) -> Option<(Point3<f64>, Vector3<f64>, f64)> {
        let i = i as usize;
        let p = *self.points.get(i)?;
        let dist_sq = (p - q).norm_squared();
        if dist_sq.is_nan() || dist_sq > gate * gate {
            return None;
        }
        let n = match &self.normals {
            Some(ns) => ns.get(i).copied().unwrap_or(NAN3),
            None => NAN3,
        };
        Some((p, n, dist_sq))
    }

    /// The search structure for queries bounded by `gate` (built on first use).
    fn searcher(&self, gate: f64) -> Searcher<'_> {
        match &self.index {
            Index::Cloud(ci) => Searcher::Grid(ci.grid(&self.points, gate), ci),
            Index::Mesh(bvh) => Searcher::Mesh(bvh),
        }
    }

    /// Closest target point to `q` within `gate` through a [`Searcher`] for that gate,
    /// warm-started by `hints` (target point indices, e.g. the previous matches of this
    /// and of the previous source point; [`NO_HINT`] for none); also returns the index of
    /// the match (the next hint).
    fn closest_with(
        &self,
        s: &Searcher<'_>,
        q: &Point3<f64>,
        gate: f64,
        hints: [u32; 2],
    ) -> Option<(TargetMatch, u32)> {
        match s {
            Searcher::Grid(g, ci) => match g.as_ref() {
                Some(g) => {
                    let i = g.nearest_within(q, gate, &self.points, hints)?;
                    self.cloud_match(i, q, gate).map(|m| (m, i))
                }
                None => {
                    if !finite_point(q) {
                        return None;
                    }
                    let r = ci
                        .tree(&self.points)?
                        .query(&[q.x as f32, q.y as f32, q.z as f32])
                        .nearest_one::<kiddo::SquaredEuclidean<f32>>()
                        .execute();
                    let i = *ci.valid.get(r.item as usize)?;
                    self.cloud_match(i, q, gate).map(|m| (m, i))
                }
            },
            Searcher::Mesh(bvh) => bvh
                .closest(q, gate)
                .map(|c| ((c.point, c.normal, c.dist_sq), NO_HINT)),
        }
    }
}

/// A closest-point answer: target point, target normal there (NaN when unknown), squared
/// distance (m^2).
type TargetMatch = (Point3<f64>, Vector3<f64>, f64);

/// Source points per parallel work item of a correspondence pass.
const CORRESPOND_CHUNK: usize = 512;

/// No warm-start hint for a closest-point query.
const NO_HINT: u32 = u32::MAX;

const NAN3: Vector3<f64> = Vector3::new(f64::NAN, f64::NAN, f64::NAN);

fn finite_point(p: &Point3<f64>) -> bool {
    p.x.is_finite() && p.y.is_finite() && p.z.is_finite()
}

/// One point per voxel of size `voxel` (the lowest index in each voxel), in index order.
fn voxel_select(points: &[Point3<f64>], idx: &[usize], voxel: f64) -> Vec<usize> {
    if voxel <= 0.0 {
        return idx.to_vec();
    }
    let key = |p: &Point3<f64>| {
        (
            (p.x / voxel).floor() as i64,
            (p.y / voxel).floor() as i64,
            (p.z / voxel).floor() as i64,
        )
    };
    let mut keyed: Vec<((i64, i64, i64), usize)> =
        idx.iter().map(|&i| (key(&points[i]), i)).collect();
    keyed.sort_unstable();
    let mut out: Vec<usize> = Vec::with_capacity(keyed.len() / 4 + 1);
    let mut last = None;
    for (k, i) in keyed {
        if last != Some(k) {
            out.push(i);
            last = Some(k);
        }
    }
    out.sort_unstable();
    out
}

/// Median nearest-neighbour spacing over up to 2000 evenly strided finite points.
fn median_spacing(points: &[Point3<f64>], idx: &[usize]) -> Option<f64> {
    let sub: Vec<Point3<f64>> = idx.iter().map(|&i| points[i]).collect();
    marr_geom::neighbors::median_spacing(&sub, 2000)
}

/// Median nearest-neighbour distance of the finite source points `idx` (metres; 0 when
/// unknown). Above [`SPACING_SAMPLE`] points it is measured on an evenly hashed subset of
/// that size and scaled by `sqrt(subset / all)`, the spacing of a surface sampled at that
/// fraction of its density (the bunny scan bun000: 0.52 mm from all 40k points, 0.50 mm
/// from the subset).
fn sampling_spacing(points: &[Point3<f64>], idx: &[usize]) -> f64 {
    let n = idx.len();
    if n < 3 {
        return 0.0;
    }
    if n <= SPACING_SAMPLE {
        return median_spacing(points, idx).unwrap_or(0.0);
    }
    // A multiplicative hash spreads the subset over scan lines (a plain stride would keep
    // whole lines of an organised scan).
    let keep = (SPACING_SAMPLE as f64 / n as f64 * (1u64 << 53) as f64) as u64;
    let sub: Vec<usize> = idx
        .iter()
        .copied()
        .filter(|&i| ((i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 11) < keep)
        .collect();
    if sub.len() < 3 {
        return 0.0;
    }
    median_spacing(points, &sub).map_or(0.0, |d| d * (sub.len() as f64 / n as f64).sqrt())
}

/// Subset size of [`sampling_spacing`].
const SPACING_SAMPLE: usize = 8000;

fn levels_for(idx: &[usize], spacing: f64, params: &IcpParams) -> Vec<ScaleLevel> {
    let d = params.max_correspondence_distance_m;
    let fine = ScaleLevel {
        voxel_m: 0.0,
        max_correspondence_distance_m: d,
        max_iterations: params.max_iterations,
    };
    match &params.multiscale {
        Multiscale::Off => vec![fine],
        Multiscale::Levels(l) => l.clone(),
        Multiscale::Auto => {
            if idx.len() < 2000 || spacing <= 0.0 {
                return vec![fine];
            }
            match Some(spacing) {
                Some(s) => vec![
                    ScaleLevel {
                        voxel_m: 4.0 * s,
                        max_correspondence_distance_m: 2.0 * d,
                        max_iterations: params.max_iterations,
                    },
                    ScaleLevel {
                        voxel_m: 2.0 * s,
                        max_correspondence_distance_m: 1.5 * d,
                        max_iterations: params.max_iterations,
                    },
                    fine,
                ],
                None => vec![fine],
            }
        }
    }
}

/// Slot states in the match buffer.
const UNMATCHED: u8 = 0;
/// Within the gate, but the target normal is unknown (plane metrics cannot use it).
const UNUSABLE: u8 = 1;
/// Gated and (so far) normal-compatible: used by the estimate.
const ACTIVE: u8 = 2;
/// Gated but rejected by the normal-compatibility test.
const REJECTED: u8 = 3;

/// A correspondence slot (one per queried source point) before weighting.
#[derive(Clone, Copy)]
struct Match {
    src: u32,
    /// Target point index (the next query's warm start; [`NO_HINT`] for a mesh).
    tgt: u32,
    state: u8,
    p: Point3<f64>,
    q: Point3<f64>,
    n: Vector3<f64>,
    /// Residual the kernel weighs: `|n · (p - q)|` (plane metrics) or `|p - q|`.
    r: f64,
}

impl Match {
    const NONE: Self = Self {
        src: 0,
        tgt: NO_HINT,
        state: UNMATCHED,
        p: Point3::new(0.0, 0.0, 0.0),
        q: Point3::new(0.0, 0.0, 0.0),
        n: NAN3,
        r: f64::NAN,
    };
}

/// What every pass of one [`register_icp`] call shares.
struct Ctx<'a> {
    source: &'a [Point3<f64>],
    src_normals: Option<&'a [Vector3<f64>]>,
    /// `cos θ` of the normal test when it applies.
    normal_cos: Option<f64>,
    use_plane: bool,
    target: &'a IcpTarget,
}

/// Counts of one correspondence pass (summed over chunks in chunk order).
#[derive(Default, Clone, Copy)]
struct PassStats {
    /// Pairs within the gate, and their sum of squared distances.
    matched: usize,
    matched_sum_sq: f64,
    /// Of those, usable by the metric (finite target normal for plane metrics).
    gated: usize,
    gated_sum_sq: f64,
    /// Usable pairs failing the normal test at the matching pose.
    rejected: usize,
}

/// Matches `source[idx[k]]` (moved by `pose`) into `buf[k]` within `gate`, in parallel
/// over fixed chunks, and marks each slot's state (the normal test at `pose` included).
fn correspond(
    ctx: &Ctx<'_>,
    idx: &[usize],
    pose: &Isometry3<f64>,
    gate: f64,
    hints: &mut [u32],
    buf: &mut Vec<Match>,
) -> PassStats {
    let searcher = ctx.target.searcher(gate);
    if buf.len() != idx.len() {
        // Every slot is overwritten below.
        buf.clear();
        buf.resize(idx.len(), Match::NONE);
    }
    let chunks: Vec<PassStats> = {
        let hints = &*hints;
        let searcher = &searcher;
        // Fixed-size chunks, each walked in order: the previous source point's match (scan
        // order keeps neighbours together) warm-starts the next query even in the first
        // iteration; chunking does not depend on the thread count.
        buf.par_chunks_mut(CORRESPOND_CHUNK)
            .zip(idx.par_chunks(CORRESPOND_CHUNK))
            .map(|(out, ids)| {
                let mut st = PassStats::default();
                let mut previous = NO_HINT;
                for (slot, &i) in out.iter_mut().zip(ids) {
                    let p = pose * ctx.source[i];
                    let own = hints.get(i).copied().unwrap_or(NO_HINT);
                    let found = ctx.target.closest_with(searcher, &p, gate, [own, previous]);
                    previous = found.map_or(NO_HINT, |(_, t)| t);
                    *slot = match found {
                        None => Match {
                            src: i as u32,
                            ..Match::NONE
                        },
                        Some(((q, n, dist_sq), tgt)) => {
                            st.matched += 1;
                            st.matched_sum_sq += dist_sq;
                            let mut m = Match {
                                src: i as u32,
                                tgt,
                                state: ACTIVE,
                                p,
                                q,
                                n,
                                r: 0.0,
                            };
                            if ctx.use_plane && !n.iter().all(|v| v.is_finite()) {
                                m.state = UNUSABLE;
                            } else {
                                st.gated += 1;
                                st.gated_sum_sq += dist_sq;
                                m.r = if ctx.use_plane {
                                    n.dot(&(p - q)).abs()
                                } else {
                                    dist_sq.sqrt()
                                };
                                if let (Some(c), Some(ns)) = (ctx.normal_cos, ctx.src_normals) {
                                    if !compatible(pose, ns, &m, c) {
                                        m.state = REJECTED;
                                        st.rejected += 1;
                                    }
                                }
                            }
                            m
                        }
                    };
                }
                st
            })
            .collect()
    };
    // A stale hint (a point that found no match) is still a valid candidate: keep it.
    for m in buf.iter() {
        if m.state != UNMATCHED {
            if let Some(h) = hints.get_mut(m.src as usize) {
                *h = m.tgt;
            }
        }
    }
    chunks.iter().fold(PassStats::default(), |mut acc, c| {
        acc.matched += c.matched;
        acc.matched_sum_sq += c.matched_sum_sq;
        acc.gated += c.gated;
        acc.gated_sum_sq += c.gated_sum_sq;
        acc.rejected += c.rejected;
        acc
    })
}

/// Re-applies the normal test at `pose` to the active slots; returns how many it rejected.
fn retest_normals(
    buf: &mut [Match],
    pose: &Isometry3<f64>,
    src_normals: &[Vector3<f64>],
    cos_max: f64,
) -> usize {
    buf.par_chunks_mut(CORRESPOND_CHUNK)
        .map(|chunk| {
            let mut rejected = 0;
            for m in chunk.iter_mut() {
                if m.state == ACTIVE && !compatible(pose, src_normals, m, cos_max) {
                    m.state = REJECTED;
                    rejected += 1;
                }
            }
            rejected
        })
        .sum()
}

/// The increment from the active slots weighted by `w`: `(delta, pairs used)`, or the
/// reason it is undetermined. Point-to-plane sums the normal equations over fixed chunks
/// in parallel (merged in chunk order: the same result for any thread count) about
/// `origin`; point-to-point gathers the pairs for Horn's solution.
fn estimate_increment(
    buf: &[Match],
    w: &Weights,
    use_plane: bool,
    origin: &Point3<f64>,
    min_pairs: usize,
) -> Result<(Isometry3<f64>, usize), Option<String>> {
    if use_plane {
        let parts: Vec<estimate::PlaneSystem> = buf
            .par_chunks(CORRESPOND_CHUNK)
            .map(|chunk| {
                let mut sys = estimate::PlaneSystem::new(*origin);
                for m in chunk {
                    if m.state == ACTIVE {
                        sys.add(&m.p, &m.q, &m.n, w.of(m.r));
                    }
                }
                sys
            })
            .collect();
        let mut sys = estimate::PlaneSystem::new(*origin);
        for part in &parts {
            sys.merge(part);
        }
        if sys.used < min_pairs {
            return Err(None);
        }
        sys.solve().map(|d| (d, sys.used)).map_err(Some)
    } else {
        let pairs: Vec<Pair> = buf
            .iter()
            .filter(|m| m.state == ACTIVE)
            .map(|m| Pair {
                p: m.p,
                q: m.q,
                n: m.n,
                w: w.of(m.r),
            })
            .filter(|p| p.w > 0.0)
            .collect();
        if pairs.len() < min_pairs {
            return Err(None);
        }
        estimate::point_to_point(&pairs)
            .map(|d| (d, pairs.len()))
            .map_err(Some)
    }
}

/// Registers `source` onto `target` by ICP, starting from `init` (`target_from_source`).
///
/// Non-finite source points are skipped (the result's `inlier_fraction` counts finite points
/// only). See the module docs for the loop; the result says why it stopped.
///
/// # Errors
/// [`RegisterError::InvalidParameter`] for bad parameters or a non-finite `init`,
/// [`RegisterError::NotEnoughPoints`] if the source has no finite point,
/// [`RegisterError::MissingNormals`] for point-to-plane on a cloud target without normals,
/// [`RegisterError::WrongTarget`] for point-to-triangle on a cloud target,
/// [`RegisterError::Geom`] for a source with inconsistent attribute arrays.
///
/// # Example
/// ```
/// use marr_geom::{PointCloud, Point3};
/// use marr_register::icp::{register_icp, IcpMethod, IcpParams, IcpTarget, StopReason};
/// use nalgebra::{Isometry3, Vector3};
/// // A curved, non-symmetric patch and a copy moved by 0.7 mm and 0.3 degrees.
/// let pts: Vec<Point3<f64>> = (0..900)
///     .map(|i| {
///         let (x, y) = ((i % 30) as f64 * 0.002, (i / 30) as f64 * 0.002);
///         Point3::new(x, y, 3.0 * x * x + 5.0 * x * y * y + 2.0 * y * y * y)
///     })
///     .collect();
/// let target = PointCloud::from_points(pts.clone());
/// let moved = Isometry3::new(Vector3::new(0.0005, -0.0003, 0.0004), Vector3::new(0.0, 0.0, 0.005));
/// let source = PointCloud::from_points(pts.iter().map(|p| moved.inverse() * p).collect());
/// let params = IcpParams { method: IcpMethod::PointToPoint, relative_error_stop: 1e-9, ..Default::default() };
/// let r = register_icp(&source, &IcpTarget::from_cloud(&target).unwrap(), &Isometry3::identity(), &params).unwrap();
/// let (angle, dist) = marr_geom::transform::pose_difference(&r.target_from_source, &moved);
/// assert!(angle < 1e-6 && dist < 1e-7, "{angle} rad {dist} m, {:?}", r.stop_reason);
/// assert_eq!(r.stop_reason, StopReason::Converged);
/// ```
pub fn register_icp(
    source: &PointCloud,
    target: &IcpTarget,
    init: &Isometry3<f64>,
    params: &IcpParams,
) -> Result<IcpResult, RegisterError> {
    params.validate()?;
    source.validate()?;
    let init_ok = init.translation.vector.iter().all(|v| v.is_finite())
        && init.rotation.coords.iter().all(|v| v.is_finite());
    if !init_ok {
        return Err(RegisterError::InvalidParameter {
            name: "init",
            reason: "initial pose is not finite".into(),
        });
    }
    match params.method {
        IcpMethod::PointToPlane if !target.has_normals() => {
            return Err(RegisterError::MissingNormals {
                what: "target cloud",
                method: "point-to-plane ICP",
            })
        }
        IcpMethod::PointToTriangle if !target.is_mesh() => {
            return Err(RegisterError::WrongTarget {
                method: "point-to-triangle ICP",
                need: "a triangle mesh target (a file with faces, or an organised range image \
                       triangulated over its grid), not a point cloud",
            })
        }
        _ => {}
    }
    let finite: Vec<usize> = (0..source.len())
        .filter(|&i| finite_point(&source.points[i]))
        .collect();
    if finite.is_empty() {
        return Err(RegisterError::NotEnoughPoints {
            what: "ICP source (finite points)",
            need: 1,
            got: 0,
        });
    }
    let n_finite = finite.len();
    // The source's sampling spacing: the automatic levels' voxels and the floor of an
    // adaptive kernel scale.
    let spacing = match (&params.multiscale, &params.robust_kernel) {
        (Multiscale::Auto, _)
        | (_, RobustKernel::Huber(KernelScale::Adaptive { .. }))
        | (_, RobustKernel::Tukey(KernelScale::Adaptive { .. })) => {
            sampling_spacing(&source.points, &finite)
        }
        _ => 0.0,
    };
    let levels = levels_for(&finite, spacing, params);
    let src_normals = source.normals.as_deref();
    let mut normal_cos = match (
        params.normal_compatibility_rad,
        src_normals,
        target.has_normals(),
    ) {
        (Some(t), Some(_), true) => Some(t.cos()),
        _ => None,
    };
    // The lowered angle's cosine, while it is still to come (module docs, step 2).
    let mut lower_to = params
        .normal_compatibility_final_rad
        .filter(|_| normal_cos.is_some())
        .map(f64::cos);
    let mut lowered = false;
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    let mut pose = *init;
    let mut history = Vec::new();
    let mut stop = StopReason::MaxIterations;
    let use_plane = !matches!(params.method, IcpMethod::PointToPoint);
    let mut ctx = Ctx {
        source: &source.points,
        src_normals,
        normal_cos,
        use_plane,
        target,
    };
    // Per source point, its last match on the target: the next query's warm start.
    let mut hints = vec![NO_HINT; source.len()];
    // One match buffer and one residual scratch for every pass (no per-pass allocation).
    let mut buf: Vec<Match> = Vec::new();
    let mut scratch: Vec<f64> = Vec::new();
    // (pairs, sum of squared distances) within the final gate at `pose`, when known.
    let mut at_pose: Option<(usize, f64)> = None;
    'levels: for (li, level) in levels.iter().enumerate() {
        let mut idx = voxel_select(&source.points, &finite, level.voxel_m);
        if let Some(m) = params.max_source_points {
            if idx.len() > m {
                idx.shuffle(&mut rng);
                idx.truncate(m);
                idx.sort_unstable();
            }
        }
        // The normal equations are summed about the moved centroid of the level's points.
        let centroid = Point3::from(
            idx.iter()
                .map(|&i| source.points[i].coords)
                .sum::<Vector3<f64>>()
                / idx.len().max(1) as f64,
        );
        // RMS radius of the level's points about their centroid: rotation increments times
        // it are the displacements they cause.
        let radius = (idx
            .iter()
            .map(|&i| (source.points[i] - centroid).norm_squared())
            .sum::<f64>()
            / idx.len().max(1) as f64)
            .sqrt();
        let gate = level.max_correspondence_distance_m;
        let scale_floor = spacing.max(level.voxel_m);
        // A coarse level only hands its pose to the next one: the rising-error rule below
        // labels the reported (last) level. (Coarse point-to-plane levels were measured
        // rising 0.6 % over 11 iterations on gated pairs as the kernel trades pairs.)
        let last_level = li + 1 == levels.len();
        let settle_m = params.fixed_point_tolerance * gate;
        // Point-to-point steps converge linearly (sliding directions): its error stop needs
        // the fixed-point check. The Gauss-Newton plane steps converge in a few iterations
        // and keep the seed's error test alone.
        let check_fixed_point = !use_plane && params.fixed_point_tolerance > 0.0;
        let mut prev_rmse: Option<f64> = None;
        let mut last_rmse = f64::NAN;
        let mut first: Option<(f64, usize)> = None;
        let mut prev_gated: Option<usize> = None;
        let mut growing = 0usize;
        // Consecutive iterations whose error exceeded the previous one, and the error
        // before them.
        let mut rising = 0usize;
        let mut rise_from = f64::INFINITY;
        // Whether the error rose at each of the last `divergence_window` iterations and by
        // more than the relative-error stop in all (creep at a fixed point rises less).
        let rose = |rising: usize, from: f64, now: f64| {
            rising >= params.divergence_window && now > from * (1.0 + params.relative_error_stop)
        };
        // The last increment as a 6-D motion (rotation * radius, centroid displacement),
        // when the one before it was not extrapolated.
        let mut prev_motion: Option<nalgebra::Vector6<f64>> = None;
        // Whether the pose is at a fixed point (no increment yet: unknown, not settled).
        let mut settled = !check_fixed_point;
        stop = StopReason::MaxIterations;
        for _ in 0..level.max_iterations {
            let st = correspond(&ctx, &idx, &pose, gate, &mut hints, &mut buf);
            // At the last level over every finite point, these are the final measurement's
            // pairs for as long as the pose does not move.
            at_pose = (li + 1 == levels.len() && idx.len() == n_finite)
                .then_some((st.matched, st.matched_sum_sq));
            let gated = st.gated;
            if gated < params.min_correspondences {
                stop = StopReason::TooFewCorrespondences;
                break 'levels;
            }
            let rmse = (st.gated_sum_sq / gated as f64).sqrt();
            last_rmse = rmse;
            // Divergence: the error grows above its start, or correspondences are lost. An
            // iteration that gained pairs does not count: its error rises because more of
            // the overlap came within the gate, which is the alignment improving. (Open3D's
            // Redwood frames 3 -> 0, 70 mm apart, with a 10 mm gate: the gated RMSE rose
            // 4.1 -> 5.8 mm over 7 iterations while the pairs grew by half and the pose
            // closed from 70 to 35 mm, and was reported as diverged.)
            let (e0, c0) = *first.get_or_insert((rmse, gated));
            let gained =
                prev_gated.is_some_and(|g: usize| gated as f64 > g as f64 * (1.0 + PAIR_GAIN));
            prev_gated = Some(gated);
            if let Some(prev) = prev_rmse {
                if rmse > prev * (1.0 + DIVERGENCE_GROWTH) && rmse > e0 && !gained {
                    growing += 1;
                } else {
                    growing = 0;
                }
                if rmse > prev {
                    rising += 1;
                } else {
                    rising = 0;
                    rise_from = rmse;
                }
            }
            if growing >= params.divergence_window || 2 * gated < c0 {
                stop = StopReason::Diverged;
                history.push(IterationStats {
                    level: li,
                    rmse_m: rmse,
                    inliers: 0,
                    normal_rejections: 0,
                    kernel_scale_m: f64::NAN,
                    delta_rotation_rad: 0.0,
                    delta_translation_m: 0.0,
                    extrapolation: 0.0,
                });
                break 'levels;
            }
            // Relative error change (seed §2.1), at a fixed point of the pose.
            let converged_now = match prev_rmse {
                _ if rmse == 0.0 => true,
                Some(prev) if prev > 0.0 => {
                    settled
                        && !(last_level && rose(rising, rise_from, rmse))
                        && ((prev - rmse).abs() / prev) < params.relative_error_stop
                }
                _ => false,
            };
            if converged_now {
                // Converged at the first angle: lower it and converge again (seed §2.1).
                if let Some(c) = lower_to.filter(|_| last_level) {
                    lower_to = None;
                    lowered = true;
                    normal_cos = Some(c);
                    ctx.normal_cos = normal_cos;
                    prev_rmse = None;
                    settled = !check_fixed_point;
                    prev_motion = None;
                    continue;
                }
                stop = StopReason::Converged;
                break;
            }
            prev_rmse = Some(rmse);
            // The normal-compatibility test with the current pose ran in `correspond`.
            let mut rejected = st.rejected;
            let origin = pose * centroid;
            let mut weights = Weights::new(&buf, params, scale_floor, &mut scratch);
            let kernel_scale = weights.k;
            let mut delta;
            let mut used;
            let mut passes = 0;
            loop {
                match estimate_increment(
                    &buf,
                    &weights,
                    use_plane,
                    &origin,
                    params.min_correspondences,
                ) {
                    Ok((d, u)) => {
                        delta = d;
                        used = u;
                    }
                    Err(None) => {
                        stop = StopReason::TooFewCorrespondences;
                        break 'levels;
                    }
                    Err(Some(reason)) => {
                        stop = StopReason::Degenerate(reason);
                        break 'levels;
                    }
                }
                passes += 1;
                let (Some(c), Some(ns)) = (normal_cos, src_normals) else {
                    break;
                };
                if passes >= MAX_NORMAL_PASSES {
                    break;
                }
                let next = delta * pose;
                let newly = retest_normals(&mut buf, &next, ns, c);
                if newly == 0 {
                    break;
                }
                rejected += newly;
                weights = Weights::new(&buf, params, scale_floor, &mut scratch);
            }
            pose = delta * pose;
            at_pose = None;
            // The increment as a 6-D motion of the level's points.
            let moved_centroid = delta * origin;
            // Translation of the increment measured at the points (their centroid), not at
            // the frame origin: 4,000 km from it a 1e-12 rad rotation moves the origin
            // 4e-6 m (QA: georeferenced clouds ran to the cap at a 2.5e-10 m RMSE).
            let small = delta.rotation.angle() < params.min_increment_rotation_rad
                && (moved_centroid - origin).norm() < params.min_increment_translation_m;
            let rot = delta.rotation.scaled_axis();
            let motion = nalgebra::Vector6::new(
                rot.x * radius,
                rot.y * radius,
                rot.z * radius,
                moved_centroid.x - origin.x,
                moved_centroid.y - origin.y,
                moved_centroid.z - origin.z,
            );
            let m = motion.norm();
            // Geometric decay of the increments: rho and the motion still to come.
            let decay = prev_motion
                .map(|pm| (pm, pm.norm()))
                .filter(|(_, pn)| *pn > 0.0 && m < *pn)
                .map(|(pm, pn)| (pm, m / pn));
            settled = if check_fixed_point {
                m == 0.0 || decay.is_some_and(|(_, rho)| m * rho / (1.0 - rho) <= settle_m)
            } else {
                // Gauss-Newton plane steps: the error test counts only once an increment
                // moved the points less than the settle distance. QA: point-to-triangle
                // bun180 -> bun090 from 5 deg / 5 mm off paused its gated RMSE for one
                // iteration (3.288 -> 3.29 mm) after a 0.43 deg step and reported
                // "converged" 3.24 deg from bun.conf.
                params.fixed_point_tolerance <= 0.0 || m <= PLANE_SETTLE_FACTOR * settle_m
            };
            // Besl-McKay extrapolation along consistent, shrinking increments.
            let mut extrapolation = 0.0;
            if params.accelerate_point_to_point && !use_plane && !small {
                if let Some((pm, rho)) = decay {
                    let cos = motion.dot(&pm) / (m * pm.norm());
                    if cos > EXTRAPOLATION_MAX_ANGLE_RAD.cos() {
                        extrapolation = (rho / (1.0 - rho)).min(MAX_EXTRAPOLATION);
                    }
                }
            }
            if extrapolation > 0.0 {
                // `extrapolation` times the increment's twist, about the moved centroid.
                let r = nalgebra::UnitQuaternion::from_scaled_axis(rot * extrapolation);
                let c = moved_centroid.coords;
                let t = c + (moved_centroid - origin) * extrapolation - r * c;
                pose = Isometry3::from_parts(nalgebra::Translation3::from(t), r) * pose;
                // The next increment starts a new decay estimate.
                prev_motion = None;
                settled = false;
            } else {
                prev_motion = Some(motion);
            }
            history.push(IterationStats {
                level: li,
                rmse_m: rmse,
                inliers: used,
                normal_rejections: rejected,
                kernel_scale_m: kernel_scale,
                delta_rotation_rad: delta.rotation.angle(),
                delta_translation_m: delta.translation.vector.norm(),
                extrapolation,
            });
            if small {
                if let Some(c) = lower_to.filter(|_| last_level) {
                    lower_to = None;
                    lowered = true;
                    normal_cos = Some(c);
                    ctx.normal_cos = normal_cos;
                    prev_rmse = None;
                    settled = !check_fixed_point;
                    prev_motion = None;
                    continue;
                }
                stop = StopReason::Converged;
                break;
            }
        }
        if last_level && stop == StopReason::MaxIterations && rose(rising, rise_from, last_rmse) {
            stop = StopReason::ErrorRising;
        }
    }
    // Re-measure at the returned pose with the final gate.
    let final_gate = levels
        .last()
        .map_or(params.max_correspondence_distance_m, |l| {
            l.max_correspondence_distance_m
        });
    let (n_last, sum_sq) = match at_pose {
        Some(v) => v,
        None => {
            let st = correspond(&ctx, &finite, &pose, final_gate, &mut hints, &mut buf);
            (st.matched, st.matched_sum_sq)
        }
    };
    let rmse_m = if n_last == 0 {
        f64::NAN
    } else {
        (sum_sq / n_last as f64).sqrt()
    };
    if stop == StopReason::Converged && n_last < params.min_correspondences {
        stop = StopReason::TooFewCorrespondences;
    }
    // `buf` holds the pairs at the returned pose (the last correspondence pass either ran
    // at it or ran just above).
    let stability = params.weak_constraint_condition.and_then(|t| {
        let floor = spacing.max(levels.last().map_or(0.0, |l| l.voxel_m));
        final_stability(&buf, params, floor, &mut scratch, source, &pose, t)
    });
    Ok(IcpResult {
        target_from_source: pose,
        rmse_m,
        inlier_fraction: n_last as f64 / n_finite as f64,
        iterations: history.len(),
        stop_reason: stop,
        normal_test_applied: normal_cos.is_some(),
        normal_angle_lowered: lowered,
        history,
        stability,
    })
}

/// The stability analysis of the active slots of `buf` (at `pose`), weighted as the
/// estimator weighs them, over at most [`stability::MAX_STABILITY_PAIRS`] of them (evenly
/// strided in scan order).
fn final_stability(
    buf: &[Match],
    params: &IcpParams,
    scale_floor: f64,
    scratch: &mut Vec<f64>,
    source: &PointCloud,
    pose: &Isometry3<f64>,
    min_condition: f64,
) -> Option<Stability> {
    let weights = Weights::new(buf, params, scale_floor, scratch);
    let active = buf.iter().filter(|m| m.state == ACTIVE).count();
    let stride = active.div_ceil(stability::MAX_STABILITY_PAIRS).max(1);
    let pairs: Vec<stability::IcpPair> = buf
        .iter()
        .filter(|m| m.state == ACTIVE)
        .step_by(stride)
        .map(|m| stability::IcpPair {
            p: m.p,
            n: m.n,
            w: weights.of(m.r),
            src: m.src,
        })
        .collect();
    stability::from_icp_pairs(
        &pairs,
        &source.points,
        source.normals.as_deref(),
        pose,
        min_condition,
    )
}

fn compatible(
    pose: &Isometry3<f64>,
    src_normals: &[Vector3<f64>],
    m: &Match,
    cos_max: f64,
) -> bool {
    let Some(ns) = src_normals.get(m.src as usize) else {
        return true;
    };
    if !(ns.iter().all(|v| v.is_finite()) && m.n.iter().all(|v| v.is_finite())) {
        // Unknown normals cannot be tested; keep the pair.
        return true;
    }
    m.n.dot(&(pose.rotation * ns)) > cos_max
}

/// The weights of one estimate: trimming cut and robust kernel with its scale.
struct Weights {
    /// Residuals above the cut are trimmed (weight 0; +inf without trimming).
    cut: f64,
    /// 0 none, 1 Huber, 2 Tukey.
    kind: u8,
    /// Kernel scale (metres; NaN without a kernel).
    k: f64,
}

impl Weights {
    /// Trimming cut and kernel scale from the residuals of the active slots.
    fn new(buf: &[Match], params: &IcpParams, floor_m: f64, scratch: &mut Vec<f64>) -> Self {
        let needs_residuals = params.trim_fraction < 1.0
            || matches!(
                params.robust_kernel,
                RobustKernel::Huber(KernelScale::Adaptive { .. })
                    | RobustKernel::Tukey(KernelScale::Adaptive { .. })
            );
        scratch.clear();
        if needs_residuals {
            scratch.extend(buf.iter().filter(|m| m.state == ACTIVE).map(|m| m.r));
        }
        // Trimming: keep the best `trim_fraction` by residual.
        let cut = if params.trim_fraction < 1.0 && !scratch.is_empty() {
            let keep = ((scratch.len() as f64 * params.trim_fraction).ceil() as usize)
                .clamp(1, scratch.len());
            scratch.select_nth_unstable_by(keep - 1, f64::total_cmp);
            let cut = scratch[keep - 1];
            scratch.retain(|v| *v <= cut);
            cut
        } else {
            f64::INFINITY
        };
        let scale = |ks: &KernelScale, kept: &mut [f64]| match *ks {
            KernelScale::Fixed(v) => v,
            KernelScale::Adaptive { factor, min_m } => {
                // The MAD of the non-zero residuals: exact zeros carry no scale. Consecutive
                // frames of a depth camera repeat the same quantised depth at the same
                // pixel, which back-projects to the same point: on Open3D's Redwood frames
                // 0 -> 1 over half the pairs had a zero residual at the identity start, the
                // MAD was 0, every other pair got weight 0 and ICP stopped "converged" at
                // the start after one iteration (2.3 cm from the reference pose).
                let mut n = 0;
                for i in 0..kept.len() {
                    if kept[i] > 0.0 {
                        kept.swap(n, i);
                        n += 1;
                    }
                }
                if n == 0 {
                    min_m.max(floor_m)
                } else {
                    (factor * 1.4826 * median_upper(&mut kept[..n]))
                        .max(min_m)
                        .max(floor_m)
                }
            }
        };
        let (kind, k) = match &params.robust_kernel {
            RobustKernel::None => (0u8, f64::NAN),
            RobustKernel::Huber(s) => (1, scale(s, scratch)),
            RobustKernel::Tukey(s) => (2, scale(s, scratch)),
        };
        Self { cut, kind, k }
    }

    /// The weight of residual `r`.
    #[inline]
    fn of(&self, r: f64) -> f64 {
        if r > self.cut {
            return 0.0;
        }
        let k = self.k;
        match self.kind {
            1 => {
                if r <= k {
                    1.0
                } else {
                    k / r
                }
            }
            2 => {
                if k > 0.0 && r < k {
                    let u = r / k;
                    (1.0 - u * u) * (1.0 - u * u)
                } else if r == 0.0 {
                    1.0
                } else {
                    0.0
                }
            }
            _ => 1.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    /// The gate-bounded grid path (with arbitrary warm-start hints) against the k-d tree on
    /// a curved, unevenly sampled patch with gaps, for gates from below the point spacing to
    /// far above it: the same distance (f32 ties aside) or both beyond the gate.
    #[test]
    fn grid_search_agrees_with_kd_tree() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let pts: Vec<Point3<f64>> = (0..6000)
            .filter_map(|_| {
                let (x, y): (f64, f64) = (rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1));
                // A hole in the middle and a sparse strip.
                if x.hypot(y) < 0.02 || (x > 0.05 && rng.random_bool(0.8)) {
                    return None;
                }
                Some(Point3::new(x, y, 2.0 * x * x - y * y + 0.3 * x * y))
            })
            .collect();
        let cloud = PointCloud::from_points(pts.clone());
        let target = IcpTarget::from_cloud(&cloud).unwrap();
        let mut checked = 0;
        for gate in [0.0005, 0.003, 0.01, 0.04] {
            let searcher = target.searcher(gate);
            for _ in 0..3000 {
                let q = Point3::new(
                    rng.random_range(-0.12..0.12),
                    rng.random_range(-0.12..0.12),
                    rng.random_range(-0.03..0.06),
                );
                let hints = [
                    rng.random_range(0..pts.len() as u32),
                    if rng.random_bool(0.5) { NO_HINT } else { 3 },
                ];
                let kd = target.closest(&q, gate).map(|m| m.2);
                let grid = target
                    .closest_with(&searcher, &q, gate, hints)
                    .map(|(m, _)| m.2);
                match (kd, grid) {
                    (Some(a), Some(b)) => {
                        assert!(
                            (a - b).abs() < 1e-12,
                            "gate {gate} m: kd {a} m^2, grid {b} m^2"
                        );
                        checked += 1;
                    }
                    (None, None) => {}
                    other => panic!("gate {gate} m at {q:?}: kd/grid disagree {other:?}"),
                }
            }
        }
        assert!(checked > 3000, "only {checked} queries found a match");
    }
}
