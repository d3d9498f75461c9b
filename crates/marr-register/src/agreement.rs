//! How well registered views agree: per-sample disagreements and per-view statistics.
//!
//! Every view, at its final pose, is voxel-subsampled ([`AGREEMENT_VOXEL_M`]); each sample is
//! matched to the closest sample of any *other* view within [`AGREEMENT_GATE_M`] whose normal
//! is within [`AGREEMENT_NORMAL_DEG`] of its own (not the far side of a thin part: the
//! bunny's ears, 2-3 mm thick, otherwise showed as 0.5 mm disagreements), and its
//! disagreement is the distance from that match to the sample's tangent plane, signed along
//! its normal (positive: the other view lies in front of this one, toward its sensor). Two
//! perfectly registered noise-free scans of one surface give 0 everywhere; misregistration
//! shows as a coherent sign over a whole overlap, noise as speckle. This is the per-point form
//! of the residual the joint refinement minimises, measured after it.
//!
//! Each sample also gets its *local* disagreement, the mean signed disagreement of the view's
//! own samples within [`LOCAL_RADIUS_M`] (what `marr_viz::agreement_picture` colours, as a
//! magnitude up to [`AGREEMENT_COLOR_M`]). The local mean is what shows misregistration:
//! single samples are dominated by the scanner noise (0.1 mm median on the bunny), and the
//! front-most sample a pixel shows is biased to have the other views behind it, so a signed
//! per-sample colour came out almost all blue on a well-merged bunny; the magnitude of a
//! local mean is the same from either side of an overlap.
//!
//! **In:** views (metres, each in its own frame, with normals) and `world_from_view` poses.
//! **Out:** [`ViewAgreementResult`]: the samples in the world frame and a [`ViewAgreement`]
//! per view.

use marr_geom::filters::{voxel_downsample, VoxelParams};
use marr_geom::median::median_upper;
use marr_geom::neighbors::KdIndex;
use marr_geom::PointCloud;
use nalgebra::{Isometry3, Point3, Vector3};
use rayon::prelude::*;
use serde::Serialize;

/// Voxel of the per-view samples (metres; 1 mm, a few bunny scan spacings).
pub const AGREEMENT_VOXEL_M: f64 = 0.001;
/// Largest distance to another view's sample for a sample to count as overlapping (metres;
/// twice the voxel: the closest sample of a coincident surface is within about one voxel).
pub const AGREEMENT_GATE_M: f64 = 0.002;
/// Largest angle between the normals of a matched pair (degrees).
pub const AGREEMENT_NORMAL_DEG: f64 = 45.0;
/// Local disagreement at full colour in the picture (metres).
pub const AGREEMENT_COLOR_M: f64 = 0.0005;
/// Radius of the local mean of the picture (metres).
pub const LOCAL_RADIUS_M: f64 = 0.003;

/// The agreement of one view with the others (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ViewAgreement {
    /// Samples of the view (at [`AGREEMENT_VOXEL_M`]).
    pub samples: usize,
    /// Fraction of them with another view's sample within [`AGREEMENT_GATE_M`].
    pub overlap_fraction: f64,
    /// Median absolute disagreement over the overlapping samples (metres; NaN without any).
    pub median_abs_m: f64,
    /// Mean signed disagreement (metres): far from zero when the view sits in front of or
    /// behind the others as a whole.
    pub mean_signed_m: f64,
}
/// One agreement sample (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgreementSample {
    /// Position in the world frame (metres).
    pub position: Point3<f64>,
    /// Unit normal in the world frame.
    pub normal: Vector3<f64>,
    /// Index of its view.
    pub view: usize,
    /// Signed distance (metres) of the matched sample of another view to this sample's
    /// tangent plane, along its normal; NaN when no other view is near.
    pub disagreement_m: f64,
    /// Mean of `disagreement_m` over the view's own samples within [`LOCAL_RADIUS_M`] (NaN with `disagreement_m`).
    pub local_m: f64,
}

/// The samples and per-view statistics of [`view_agreement`].
#[derive(Debug, Clone, PartialEq)]
pub struct ViewAgreementResult {
    /// All samples of all views.
    pub samples: Vec<AgreementSample>,
    /// One entry per view, in view order.
    pub views: Vec<ViewAgreement>,
}

/// The agreement samples of `views` at `world_from_view` (see the module docs).
fn samples(
    views: &[PointCloud],
    world_from_view: &[Isometry3<f64>],
    scale: f64,
) -> Vec<AgreementSample> {
    let mut out: Vec<AgreementSample> = views
        .par_iter()
        .zip(world_from_view)
        .enumerate()
        .flat_map_iter(|(k, (v, pose))| {
            let small = voxel_downsample(
                v,
                &VoxelParams {
                    voxel_size_m: AGREEMENT_VOXEL_M * scale,
                    ..Default::default()
                },
            )
            .unwrap_or_default();
            let normals = small.normals.clone().unwrap_or_default();
            small
                .points
                .iter()
                .zip(normals)
                .filter(|(p, n)| {
                    p.coords.iter().all(|c| c.is_finite()) && n.iter().all(|c| c.is_finite())
                })
                .map(|(p, n)| AgreementSample {
                    position: pose * p,
                    normal: pose.rotation * n,
                    view: k,
                    disagreement_m: f64::NAN,
                    local_m: f64::NAN,
                })
                .collect::<Vec<_>>()
        })
        .collect();
    let points: Vec<Point3<f64>> = out.iter().map(|s| s.position).collect();
    let Ok(index) = KdIndex::build(&points) else {
        return out;
    };
    let gate2 = (AGREEMENT_GATE_M * scale).powi(2);
    let min_cos = AGREEMENT_NORMAL_DEG.to_radians().cos();
    let d: Vec<f64> = out
        .par_iter()
        .map(|s| {
            // The nearest samples are mostly the view's own: widen until another view shows.
            for k in [16, 64] {
                let nn = index.knn(&s.position, k);
                if let Some(m) = nn.iter().find(|m| {
                    let o = &out[m.index];
                    o.view != s.view && m.dist_sq <= gate2 && o.normal.dot(&s.normal) >= min_cos
                }) {
                    return s.normal.dot(&(points[m.index] - s.position));
                }
                if nn.last().is_none_or(|m| m.dist_sq > gate2) {
                    break;
                }
            }
            f64::NAN
        })
        .collect();
    for (s, d) in out.iter_mut().zip(d) {
        s.disagreement_m = d;
    }
    let local: Vec<f64> = out
        .par_iter()
        .map(|s| {
            if s.disagreement_m.is_nan() {
                return f64::NAN;
            }
            let (mut sum, mut n) = (0.0, 0usize);
            for m in index.radius(&s.position, LOCAL_RADIUS_M * scale) {
                let o = &out[m.index];
                if o.view == s.view && o.disagreement_m.is_finite() {
                    sum += o.disagreement_m;
                    n += 1;
                }
            }
            sum / n.max(1) as f64
        })
        .collect();
    for (s, l) in out.iter_mut().zip(local) {
        s.local_m = l;
    }
    out
}

/// Samples and per-view agreement of `views` at `world_from_view`. Every length of the
/// module docs is multiplied by `scale` (the merge's length scale: 1 on bunny-like data, 8
/// on depth-camera frames).
pub fn view_agreement(
    views: &[PointCloud],
    world_from_view: &[Isometry3<f64>],
    scale: f64,
) -> ViewAgreementResult {
    let s = samples(views, world_from_view, scale);
    let stats = (0..views.len())
        .map(|k| {
            let mine: Vec<&AgreementSample> = s.iter().filter(|x| x.view == k).collect();
            let mut abs: Vec<f64> = mine
                .iter()
                .filter(|x| x.disagreement_m.is_finite())
                .map(|x| x.disagreement_m.abs())
                .collect();
            let signed: Vec<f64> = mine
                .iter()
                .filter(|x| x.disagreement_m.is_finite())
                .map(|x| x.disagreement_m)
                .collect();
            ViewAgreement {
                samples: mine.len(),
                overlap_fraction: abs.len() as f64 / mine.len().max(1) as f64,
                median_abs_m: median_upper(&mut abs),
                mean_signed_m: if signed.is_empty() {
                    f64::NAN
                } else {
                    signed.iter().sum::<f64>() / signed.len() as f64
                },
            }
        })
        .collect();
    ViewAgreementResult {
        samples: s,
        views: stats,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Translation3;

    /// A plane patch (0.04 m square, 0.25 mm grid) with normals +z.
    fn patch(x0: f64) -> PointCloud {
        let mut c = PointCloud::default();
        let mut n = Vec::new();
        for i in 0..160 {
            for j in 0..160 {
                c.points.push(Point3::new(
                    x0 + i as f64 * 0.00025,
                    j as f64 * 0.00025,
                    0.0,
                ));
                n.push(Vector3::z());
            }
        }
        c.normals = Some(n);
        c
    }

    #[test]
    fn a_view_lifted_off_the_other_shows_its_offset() {
        // Two half-overlapping patches; the second 0.3 mm above the first.
        let views = [patch(0.0), patch(0.02)];
        let poses = [
            Isometry3::identity(),
            Isometry3::from(Translation3::new(0.0, 0.0, 0.0003)),
        ];
        let stats = view_agreement(&views, &poses, 1.0).views;
        for (k, s) in stats.iter().enumerate() {
            // The overlap is half of each patch (within a voxel column at the seam).
            assert!(
                (s.overlap_fraction - 0.5).abs() < 0.05,
                "view {k}: overlap {}",
                s.overlap_fraction
            );
            assert!(
                (s.median_abs_m - 0.0003).abs() < 1e-9,
                "view {k}: {}",
                s.median_abs_m
            );
        }
        // The lower view sees the other above it (+), the upper one below (-).
        assert!((stats[0].mean_signed_m - 0.0003).abs() < 1e-9);
        assert!((stats[1].mean_signed_m + 0.0003).abs() < 1e-9);
    }

    #[test]
    fn views_without_overlap_have_none() {
        let views = [patch(0.0), patch(0.1)];
        let poses = [Isometry3::identity(); 2];
        let stats = view_agreement(&views, &poses, 1.0).views;
        assert!(stats
            .iter()
            .all(|s| s.overlap_fraction == 0.0 && s.median_abs_m.is_nan()));
    }
}
