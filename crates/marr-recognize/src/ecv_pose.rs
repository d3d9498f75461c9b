//! Pose between two RGB-D views from their ECV hierarchies (seed 004 §5.3).
//!
//! The paper's pipeline, step by step:
//! 1. **Local contextual descriptors** of the 3D texlets of both views (colour-difference and
//!    angle histograms, [`marr_ecv::descriptor`]) and their mutual nearest-neighbour matches.
//! 2. **3-point RANSAC**: three matches are drawn, their edge lengths must agree (the same
//!    check Open3D's RANSAC makes), a rigid motion is fitted (`marr_register::global::fit_rigid`),
//!    and the hypothesis is **validated at the primitive level**, as §5.3.2 found more
//!    reliable than counting matched high-level features: the share of the source's texlets
//!    (a fixed subsample) that land within the validation distance of a target texlet whose
//!    normal agrees within [`EcvPoseParams::validation_normal_deg`]. Matches that agree are
//!    counted first, cheaply; only hypotheses with at least half the best match count are
//!    validated. The iteration count adapts to the share of agreeing matches (confidence
//!    [`EcvPoseParams::confidence`]).
//! 3. **Refinement** (optional): the best pose refitted on its agreeing matches, then
//!    point-to-plane ICP of the source texlets onto the target texlets (marr's ICP, gated at
//!    the validation distance), kept only when it validates at least as well.
//!
//! Lengths scale with the data: the texlet spacing `s` (median nearest-neighbour distance of
//! the target's texlets; about 2 cm for a 640 x 480 Kinect frame at 2 m) sets the match
//! inlier distance (`2 s`) and the validation distance (`s`) unless they are given.
//!
//! The paper draws correspondences among contours and surflings and validates on edge
//! primitives and texlets; marr draws them among texlets (a few thousand per frame, so
//! the matches cover the overlap densely; surflings, a few hundred, gave too few matches on
//! the Redwood frames) and validates on texlets. Deviation measured in
//! `crates/marr-recognize/tests/ecv_pose.rs`.

use crate::RecognizeError;
use marr_ecv::{describe, match_descriptors, DescriptorMatch, DescriptorParams, Hierarchy, Texlet};
use marr_geom::neighbors::KdIndex;
use marr_geom::{Isometry3, Point3, PointCloud};
use marr_register::global::fit_rigid;
use marr_register::icp::{register_icp, IcpMethod, IcpParams, IcpTarget, Multiscale};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;
use std::time::Instant;

/// Parameters of [`ecv_pose`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EcvPoseParams {
    /// Descriptors and matching.
    pub descriptor: DescriptorParams,
    /// Distance within which a match agrees with a hypothesis (metres; default: twice the
    /// texlet spacing).
    pub inlier_distance_m: Option<f64>,
    /// Distance within which a posed source texlet validates against a target texlet
    /// (metres; default: the texlet spacing).
    pub validation_distance_m: Option<f64>,
    /// Largest angle between the normals of a validating texlet pair (degrees; default 20).
    pub validation_normal_deg: f64,
    /// Source texlets used for validation (a fixed, evenly spread subsample; default 500).
    pub validation_texlets: usize,
    /// Hypotheses at most (default 20,000).
    pub max_iterations: usize,
    /// Probability of drawing one all-inlier sample before stopping (default 0.999).
    pub confidence: f64,
    /// Sample edges must satisfy `min(a, b) >= ratio * max(a, b)` (default 0.9).
    pub edge_length_ratio: f64,
    /// Refine the RANSAC pose by ICP of the texlets (default true).
    pub refine: bool,
    /// RANSAC seed.
    pub seed: u64,
}

impl Default for EcvPoseParams {
    fn default() -> Self {
        Self {
            descriptor: DescriptorParams::default(),
            inlier_distance_m: None,
            validation_distance_m: None,
            validation_normal_deg: 20.0,
            validation_texlets: 500,
            max_iterations: 20_000,
            confidence: 0.999,
            edge_length_ratio: 0.9,
            refine: true,
            seed: 1,
        }
    }
}

/// Wall-clock seconds per stage of [`ecv_pose`].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct EcvPoseTimings {
    /// Descriptors of both views.
    pub describe_s: f64,
    /// Matching.
    pub match_s: f64,
    /// RANSAC with validation.
    pub ransac_s: f64,
    /// Refinement.
    pub refine_s: f64,
    /// All of it (the hierarchies excluded).
    pub total_s: f64,
}

/// Result of [`ecv_pose`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EcvPose {
    /// `p_in_target = target_from_source * p_in_source` (sensor frames, metres).
    #[serde(serialize_with = "crate::recognizer::ser_iso")]
    pub target_from_source: Isometry3<f64>,
    /// Descriptor matches.
    pub matches: usize,
    /// Matches that agree with the pose (within the inlier distance).
    pub inliers: usize,
    /// Validation subsample texlets that land on a target texlet at the pose.
    pub validated_texlets: usize,
    /// Size of the validation subsample.
    pub validation_texlets: usize,
    /// `validated_texlets / validation_texlets`.
    pub validation: f64,
    /// Hypotheses drawn.
    pub iterations: usize,
    /// Whether the ICP refinement was kept.
    pub refined: bool,
    /// Match inlier distance used (metres).
    pub inlier_distance_m: f64,
    /// Validation distance used (metres).
    pub validation_distance_m: f64,
    /// Texlet counts of the source and target.
    pub texlets: [usize; 2],
    /// Seconds per stage.
    pub timings: EcvPoseTimings,
}

struct Validator<'a> {
    index: KdIndex,
    target: &'a [Texlet],
    sample: Vec<usize>,
    dist_sq: f64,
    cos_normal: f64,
}

impl Validator<'_> {
    fn count(&self, source: &[Texlet], pose: &Isometry3<f64>) -> usize {
        self.sample
            .iter()
            .filter(|&&i| {
                let t = &source[i];
                let p = pose * t.position;
                let nb = self.index.nearest(&p);
                if nb.dist_sq > self.dist_sq || nb.index >= self.target.len() {
                    return false;
                }
                let n = pose.rotation * t.normal.into_inner();
                n.dot(&self.target[nb.index].normal) >= self.cos_normal
            })
            .count()
    }
}

fn texlet_cloud(t: &[Texlet]) -> PointCloud {
    let mut c = PointCloud::from_points(t.iter().map(|t| t.position).collect());
    c.normals = Some(t.iter().map(|t| t.normal.into_inner()).collect());
    c
}

/// The pose of the source view in the target view's sensor frame (module docs).
///
/// # Errors
/// [`RecognizeError::InvalidParameter`] for bad parameters, [`RecognizeError::EcvPose`]
/// when a view has fewer than 3 texlets, fewer than 3 descriptor matches are found, or no
/// hypothesis survives the checks.
pub fn ecv_pose(
    source: &Hierarchy,
    target: &Hierarchy,
    params: &EcvPoseParams,
) -> Result<EcvPose, RecognizeError> {
    let bad =
        |name: &'static str, reason: String| RecognizeError::InvalidParameter { name, reason };
    if !(params.confidence > 0.0 && params.confidence < 1.0) {
        return Err(bad(
            "confidence",
            format!("{} is outside (0, 1)", params.confidence),
        ));
    }
    if params.max_iterations == 0 || params.validation_texlets == 0 {
        return Err(bad(
            "max_iterations / validation_texlets",
            "must be at least 1".into(),
        ));
    }
    for (name, v) in [
        ("inlier_distance_m", params.inlier_distance_m),
        ("validation_distance_m", params.validation_distance_m),
    ] {
        if let Some(v) = v {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(name, format!("{v} m is not a positive length")));
            }
        }
    }
    let t0 = Instant::now();
    let (src, tgt) = (&source.texlets.texlets, &target.texlets.texlets);
    if src.len() < 3 || tgt.len() < 3 {
        return Err(RecognizeError::EcvPose(format!(
            "too few 3D texlets to pose (source {}, target {}); is there valid depth?",
            src.len(),
            tgt.len()
        )));
    }
    let tpos: Vec<Point3<f64>> = tgt.iter().map(|t| t.position).collect();
    let spacing = marr_geom::neighbors::median_spacing(&tpos, 500).unwrap_or(0.01);
    let inlier_d = params.inlier_distance_m.unwrap_or(2.0 * spacing);
    let valid_d = params.validation_distance_m.unwrap_or(spacing);
    let (da, db) = rayon::join(
        || describe(src, &params.descriptor),
        || describe(tgt, &params.descriptor),
    );
    let describe_s = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let matches: Vec<DescriptorMatch> = match_descriptors(&da, &db, &params.descriptor);
    let match_s = t1.elapsed().as_secs_f64();
    if matches.len() < 3 {
        return Err(RecognizeError::EcvPose(format!(
            "{} descriptor matches between {} and {} texlets: too few for a pose",
            matches.len(),
            src.len(),
            tgt.len()
        )));
    }
    let t2 = Instant::now();
    let index = KdIndex::build(&tpos).map_err(|e| RecognizeError::EcvPose(e.to_string()))?;
    let step = (src.len() as f64 / params.validation_texlets as f64).max(1.0);
    let sample: Vec<usize> = (0..)
        .map(|k| (k as f64 * step) as usize)
        .take_while(|&i| i < src.len())
        .collect();
    let validator = Validator {
        index,
        target: tgt,
        sample,
        dist_sq: valid_d * valid_d,
        cos_normal: params.validation_normal_deg.to_radians().cos(),
    };
    let ps: Vec<Point3<f64>> = matches.iter().map(|m| src[m.a].position).collect();
    let qs: Vec<Point3<f64>> = matches.iter().map(|m| tgt[m.b].position).collect();
    let inlier_sq = inlier_d * inlier_d;
    let agreeing = |pose: &Isometry3<f64>| {
        ps.iter()
            .zip(&qs)
            .filter(|(p, q)| (pose * **p - **q).norm_squared() <= inlier_sq)
            .count()
    };
    // Hypotheses in parallel blocks; each iteration draws from its own seeded stream, so the
    // result does not depend on the number of threads.
    const BLOCK: usize = 256;
    let n = matches.len();
    let log_fail = (1.0 - params.confidence).ln();
    let mut best: Option<(usize, usize, Isometry3<f64>, usize)> = None; // validated, agreeing, pose, iteration
    let (mut done, mut needed) = (0usize, params.max_iterations);
    while done < needed {
        let end = (done + BLOCK).min(needed);
        let floor = best.map_or(4, |b| (b.1 / 2).max(4));
        let block: Option<(usize, usize, Isometry3<f64>, usize)> = (done..end)
            .into_par_iter()
            .filter_map(|it| {
                let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
                rng.set_stream(it as u64);
                let pick = [
                    rng.random_range(0..n),
                    rng.random_range(0..n),
                    rng.random_range(0..n),
                ];
                if pick[0] == pick[1] || pick[0] == pick[2] || pick[1] == pick[2] {
                    return None;
                }
                let a = pick.map(|k| ps[k]);
                let b = pick.map(|k| qs[k]);
                for (x, y) in [(0, 1), (0, 2), (1, 2)] {
                    let (ls, lt) = ((a[x] - a[y]).norm(), (b[x] - b[y]).norm());
                    if ls.min(lt) < params.edge_length_ratio * ls.max(lt) {
                        return None;
                    }
                }
                let pose = fit_rigid(&a, &b)?;
                if a.iter()
                    .zip(&b)
                    .any(|(x, y)| (pose * *x - *y).norm_squared() > inlier_sq)
                {
                    return None;
                }
                let agree = agreeing(&pose);
                if agree < floor {
                    return None;
                }
                Some((validator.count(src, &pose), agree, pose, it))
            })
            .reduce_with(|x, y| {
                if (y.0, y.1, x.3) > (x.0, x.1, y.3) {
                    y
                } else {
                    x
                }
            });
        done = end;
        if let Some(h) = block {
            if best.is_none_or(|b| (h.0, h.1) > (b.0, b.1)) {
                best = Some(h);
                let w = h.1 as f64 / n as f64;
                let p_good = w.powi(3);
                if p_good >= 1.0 {
                    needed = done;
                } else if p_good > 0.0 {
                    let k = (log_fail / (1.0 - p_good).ln()).ceil();
                    if k.is_finite() && (k as usize) < needed {
                        needed = (k as usize).max(done);
                    }
                }
            }
        }
    }
    let Some((mut validated, mut inliers, mut pose, _)) = best else {
        return Err(RecognizeError::EcvPose(format!(
            "no consistent 3-match sample in {done} hypotheses over {n} matches"
        )));
    };
    // Refit on every agreeing match while validation does not drop.
    let (pi, qi): (Vec<Point3<f64>>, Vec<Point3<f64>>) = ps
        .iter()
        .zip(&qs)
        .filter(|(p, q)| (pose * **p - **q).norm_squared() <= inlier_sq)
        .map(|(p, q)| (*p, *q))
        .unzip();
    if let Some(refit) = fit_rigid(&pi, &qi) {
        let v = validator.count(src, &refit);
        if v >= validated {
            (validated, inliers, pose) = (v, agreeing(&refit), refit);
        }
    }
    let ransac_s = t2.elapsed().as_secs_f64();
    let t3 = Instant::now();
    let mut refined = false;
    if params.refine {
        let target_cloud = texlet_cloud(tgt);
        let source_cloud = texlet_cloud(src);
        if let Ok(tgt_index) = IcpTarget::from_cloud(&target_cloud) {
            let mut p = pose;
            for gate in [2.0 * valid_d, valid_d] {
                let icp = IcpParams {
                    method: IcpMethod::PointToPlane,
                    max_correspondence_distance_m: gate,
                    max_iterations: 30,
                    multiscale: Multiscale::Off,
                    ..Default::default()
                };
                match register_icp(&source_cloud, &tgt_index, &p, &icp) {
                    Ok(r)
                        if r.target_from_source
                            .translation
                            .vector
                            .iter()
                            .all(|v| v.is_finite()) =>
                    {
                        p = r.target_from_source
                    }
                    _ => break,
                }
            }
            let v = validator.count(src, &p);
            // Kept unless validation drops by more than 5 %: the texlet count moves by a
            // few either way at the right pose (measured on the 12 ordered pairs of the
            // Redwood frames: ICP took the error from 4-30 mm to 0.3-3 mm while the count
            // fell by up to 3 %, so "at least as many" threw the better pose away).
            if v as f64 >= 0.95 * validated as f64 {
                (validated, inliers, pose, refined) = (v, agreeing(&p), p, true);
            }
        }
    }
    let refine_s = t3.elapsed().as_secs_f64();
    let m = validator.sample.len();
    Ok(EcvPose {
        target_from_source: pose,
        matches: n,
        inliers,
        validated_texlets: validated,
        validation_texlets: m,
        validation: validated as f64 / m.max(1) as f64,
        iterations: done,
        refined,
        inlier_distance_m: inlier_d,
        validation_distance_m: valid_d,
        texlets: [src.len(), tgt.len()],
        timings: EcvPoseTimings {
            describe_s,
            match_s,
            ransac_s,
            refine_s,
            total_s: t0.elapsed().as_secs_f64(),
        },
    })
}
