//! Issue 14 item 2, "Cylinders come out as planar strips": model selection over adjacent
//! regions (`marr_segment::grow`, module docs, "Merging") against the simulator's ground
//! truth. Scenes (fixed seeds) in `cylinder_support/mod.rs`; the survey over radii 20-200
//! mm, fine and coarse pixels and folds of 90-175 degrees is
//! `cargo run --release -p marr-segment --example cylinder_survey`.
#![allow(clippy::unwrap_used)]

mod cylinder_support;

use cylinder_support::*;
use marr_segment::cloud::{segment_cloud, CloudSegmentParams};
use marr_segment::fit::SurfaceModel;
use marr_segment::specialize::Specialised;
use marr_segment::{segment_range_image, Partition, SegmentParams};
use marr_sim::analytic::unorganised_cloud;

/// Regions with most of their pixels on ground-truth region `g`.
fn regions_on(part: &Partition, gt: &[u32], g: u32) -> Vec<usize> {
    (0..part.regions.len())
        .filter(|&r| {
            let px = &part.regions[r].pixels;
            2 * px.iter().filter(|&&i| gt[i as usize] == g).count() > px.len()
        })
        .collect()
}

/// A Kinect-like bottle (r = 35 mm, 1.6 m away: depth steps of 8 mm, tau 5.0 mm measured)
/// grew as three planar strips 49-55 degrees apart, which the 45-degree strip rule left
/// apart (measured before: 3 plane regions on the bottle). Now one region, specialised to
/// a cylinder of radius 34.05 mm (-2.7 %: 5 mm tau on a 35 mm radius).
#[test]
fn kinect_bottle_is_one_cylinder_not_planar_strips() {
    let scan = kinect_bottle(0.035, 1.6, 5);
    let gt = scan.image.labels.clone().unwrap();
    let seg = segment_range_image(&scan.image, &SegmentParams::default()).unwrap();
    let on = regions_on(&seg.partition, &gt, CYLINDER);
    let kinds: Vec<&str> = on
        .iter()
        .map(|&r| seg.partition.regions[r].surface.kind())
        .collect();
    assert_eq!(
        on.len(),
        1,
        "bottle in {} regions ({kinds:?}), expected 1",
        on.len()
    );
    let r = report(&gt, &seg.partition, &scan.image.points, CYLINDER, 50);
    let Some(Specialised::Cylinder { radius, .. }) = r.surface else {
        panic!("bottle is {:?}, expected a cylinder", r.surface)
    };
    assert!(
        (radius - 0.035).abs() < 0.05 * 0.035,
        "bottle radius {:.2} mm vs 35 mm (tolerance 5 %: tau {:.1} mm; measured -2.7 %)",
        radius * 1e3,
        seg.diagnostics.tau_used_m * 1e3
    );
}

/// The planar controls: a right-angled prism (box-like) and a 170-degree fold, both faces
/// 100 mm wide at 1 mm pixels and 0.5 mm noise (tau 1.0 mm). A quadric through a crease
/// explains it only approximately, so BIC keeps the two planes (measured: every face
/// correct, no quadric, on both paths).
fn assert_planar(part: &Partition, gt: &[u32], what: &str) {
    let (ok, total) = correct_count(gt, part, 200);
    assert_eq!(
        (ok, total),
        (3, 3),
        "{what}: {ok}/{total} faces correct at T = 0.8"
    );
    for g in [2, 3] {
        for r in regions_on(part, gt, g) {
            assert!(
                matches!(part.regions[r].surface, SurfaceModel::Plane { .. }),
                "{what}: face {g} is a {}",
                part.regions[r].surface.kind()
            );
        }
    }
}

#[test]
fn prism_and_shallow_fold_stay_planar() {
    for fold in [90.0, 170.0] {
        let scan = folded_planes(fold, 0.1, 1e-3, 0.5e-3, 4);
        let gt = scan.image.labels.clone().unwrap();
        let seg = segment_range_image(&scan.image, &SegmentParams::default()).unwrap();
        assert_planar(&seg.partition, &gt, &format!("range, fold {fold} deg"));
    }
}

#[test]
fn cloud_prism_and_shallow_fold_stay_planar() {
    for fold in [90.0, 170.0] {
        let scan = folded_planes(fold, 0.1, 1e-3, 0.5e-3, 4);
        let cloud = unorganised_cloud(&scan, 7);
        let gt = cloud.labels.clone().unwrap();
        let seg = segment_cloud(&cloud, &CloudSegmentParams::default()).unwrap();
        assert_planar(&seg.partition, &gt, &format!("cloud, fold {fold} deg"));
    }
}

/// The unorganised path: a lying r = 120 mm cylinder (1 mm spacing, 0.5 mm noise, tau 0.8
/// mm measured) grows as ~13 planar strips 8-14 degrees apart over the k-NN graph; the
/// general quadric of two strips is the plane *pair* (Taubin), so they never merged
/// (measured before: 13 regions on the cylinder, not detected at T = 0.8). The cylinder
/// about the strips' common direction explains them: now detected, radius 120.00 mm.
#[test]
fn cloud_cylinder_strips_merge_into_one_cylinder() {
    let scan = lying_cylinder(0.12, 1e-3, 0.5e-3, 3);
    let cloud = unorganised_cloud(&scan, 7);
    let gt = cloud.labels.clone().unwrap();
    let seg = segment_cloud(&cloud, &CloudSegmentParams::default()).unwrap();
    let r = report(&gt, &seg.partition, &cloud.points, CYLINDER, 200);
    let m = r
        .correct
        .unwrap_or_else(|| panic!("cylinder not detected at T = 0.8 ({} pieces)", r.pieces));
    let k = seg
        .partition
        .regions
        .iter()
        .position(|x| x.label == m)
        .unwrap();
    let Specialised::Cylinder { radius, .. } = seg.surfaces[k].surface else {
        panic!("cylinder region is {:?}", seg.surfaces[k].surface)
    };
    assert!(
        (radius - 0.12).abs() < 0.005 * 0.12,
        "radius {:.2} mm vs 120 mm (tolerance 0.5 %; measured 0.00 %)",
        radius * 1e3
    );
}
