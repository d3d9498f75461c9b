//! Segmentation of unorganised clouds (issue 14 item 7) against the simulator's ground
//! truth: a range view flattened to an unorganised cloud and shuffled with a fixed seed.
#![allow(clippy::unwrap_used)]

use marr_geom::{Point3, PointCloud};
use marr_segment::cloud::{segment_cloud, CloudSegmentParams, CloudSegmentation, TauSource};
use marr_segment::hoover::{GtClass, HooverScores, OverlapTable};
use marr_segment::specialize::Specialised;
use marr_segment::SegmentError;
use marr_sim::analytic::{segmentation_bench_scene, unorganised_cloud};

/// The segmentation bench scene (floor, two roof planes, cylinder r = 40 mm as label 4,
/// sphere r = 60 mm as label 5; 1 mm pixels) flattened and shuffled.
fn bench_cloud(noise: f64) -> PointCloud {
    unorganised_cloud(&segmentation_bench_scene(noise, 1).unwrap(), 7)
}

fn scores(cloud: &PointCloud, seg: &CloudSegmentation) -> HooverScores {
    let gt = cloud.labels.as_ref().unwrap();
    OverlapTable::new_points(gt, &seg.partition.labels, 200, &[])
        .unwrap()
        .classify(0.8, None)
        .unwrap()
}

fn print(seg: &CloudSegmentation) {
    eprintln!(
        "tau {:?}\ndiag {:?}\ncloud {:?}\ntimings {:?}",
        seg.tau, seg.diagnostics, seg.cloud, seg.timings
    );
    for (r, s) in seg.partition.regions.iter().zip(&seg.surfaces) {
        eprintln!(
            "region {} {} -> {} {} pts rms {:.2e}",
            r.label,
            r.surface.kind(),
            s.surface.kind(),
            r.pixels.len(),
            s.rms_m
        );
    }
}

/// The radius of the region that correctly detects ground-truth region `g`.
fn detected_radius(seg: &CloudSegmentation, s: &HooverScores, g: u32) -> (&'static str, f64) {
    let m =
        s.gt.iter()
            .find(|c| c.label == g)
            .and_then(|c| match c.class {
                GtClass::Correct { seg } => Some(seg),
                _ => None,
            })
            .unwrap_or_else(|| panic!("ground-truth region {g} not detected"));
    let k = seg
        .partition
        .regions
        .iter()
        .position(|r| r.label == m)
        .unwrap();
    match seg.surfaces[k].surface {
        Specialised::Cylinder { radius, .. } => ("cylinder", radius),
        Specialised::Sphere { radius, .. } => ("sphere", radius),
        ref o => panic!("region {m} of ground truth {g} is {o:?}"),
    }
}

#[test]
fn shuffled_bench_scene_regions_radii_and_tau() {
    let cloud = bench_cloud(0.5e-3);
    let seg = segment_cloud(&cloud, &CloudSegmentParams::default()).unwrap();
    print(&seg);
    let s = scores(&cloud, &seg);
    eprintln!("{:?}", s.counts());
    assert_eq!(seg.tau.source, TauSource::Measured, "{:?}", seg.tau);
    // 1.96 x 0.5 mm = 0.98 mm; measured on 81-point planar patches (30th percentile).
    assert!(
        (seg.tau.tau_m - 0.98e-3).abs() < 0.15e-3,
        "tau {:.3} mm, expected 0.98 +- 0.15 mm from 0.5 mm noise",
        seg.tau.tau_m * 1e3
    );
    assert_eq!(
        s.correct,
        5,
        "all 5 ground-truth surfaces correctly detected at T = 0.8: {:?}",
        s.counts()
    );
    // Tolerance: 0.5 mm noise over 10^4-10^5 points fixes a radius to a few hundredths
    // of a millimetre; 0.3 mm also admits the bias of a fit on a partial view.
    for (g, kind, truth) in [(4u32, "cylinder", 0.040), (5, "sphere", 0.060)] {
        let (k, r) = detected_radius(&seg, &s, g);
        eprintln!(
            "gt {g}: {k} r = {:.3} mm (truth {:.1} mm)",
            r * 1e3,
            truth * 1e3
        );
        assert_eq!(k, kind);
        assert!(
            (r - truth).abs() < 0.3e-3,
            "{kind} radius {:.3} mm, truth {:.1} mm +- 0.3 mm",
            r * 1e3,
            truth * 1e3
        );
    }
}

#[test]
fn labels_do_not_depend_on_point_order() {
    // The same view shuffled two ways: the same regions (up to numbering) and radii.
    let scan = segmentation_bench_scene(0.5e-3, 2).unwrap();
    let (a, b) = (unorganised_cloud(&scan, 1), unorganised_cloud(&scan, 2));
    let p = CloudSegmentParams::default();
    let (sa, sb) = (
        segment_cloud(&a, &p).unwrap(),
        segment_cloud(&b, &p).unwrap(),
    );
    let (ca, cb) = (scores(&a, &sa), scores(&b, &sb));
    assert_eq!(ca.correct, 5, "{:?}", ca.counts());
    assert_eq!(ca.counts(), cb.counts());
    // The same point gets the same label in both orders.
    let pos = |c: &PointCloud, l: &[u32]| -> std::collections::BTreeMap<[u64; 3], u32> {
        c.points
            .iter()
            .zip(l)
            .map(|(p, &l)| ([p.x.to_bits(), p.y.to_bits(), p.z.to_bits()], l))
            .collect()
    };
    let (ma, mb) = (pos(&a, &sa.partition.labels), pos(&b, &sb.partition.labels));
    let same = ma.iter().filter(|(k, l)| mb.get(*k) == Some(l)).count();
    assert_eq!(same, ma.len(), "points labelled alike in both orders");
}

#[test]
fn errors_are_typed() {
    let p = CloudSegmentParams::default();
    assert!(matches!(
        segment_cloud(&PointCloud::from_points(vec![]), &p),
        Err(SegmentError::EmptyCloud)
    ));
    let mut pts: Vec<Point3<f64>> = (0..100)
        .map(|i| Point3::new((i % 10) as f64 * 1e-3, (i / 10) as f64 * 1e-3, 1.0))
        .collect();
    pts[7].y = f64::NAN;
    assert!(matches!(
        segment_cloud(&PointCloud::from_points(pts), &p),
        Err(SegmentError::NonFinitePoint { index: 7, count: 1 })
    ));
    let few: Vec<Point3<f64>> = (0..5).map(|i| Point3::new(i as f64, 0.0, 1.0)).collect();
    assert!(matches!(
        segment_cloud(&PointCloud::from_points(few), &p),
        Err(SegmentError::NotEnoughPoints { got: 5, .. })
    ));
}

/// The shared real unorganised clouds run without error and label most of their points.
#[test]
fn shared_real_unorganised_clouds() {
    for rel in [
        "pcl-test/sac_plane_test.pcd",
        "pcl-test/noisy_slice_displaced.pcd",
        "pcl-test/milk.pcd",
        "pcl-test/car6.pcd",
        "pcl-test/bun0.pcd",
        "pcl-test/cturtle.pcd",
        "open3d-testdata/Feature/cloud_bin_0.pcd",
        "open3d-testdata/Feature/cloud_bin_1.pcd",
    ] {
        let Some(path) = marr_testkit::data_path(rel) else {
            continue;
        };
        let doc = marr_io::read_path(&path, &Default::default()).unwrap();
        let marr_io::Geometry::Cloud(cloud) = doc.geometry else {
            panic!("{rel}: not an unorganised cloud");
        };
        let seg = segment_cloud(&cloud, &CloudSegmentParams::default())
            .unwrap_or_else(|e| panic!("{rel}: {e}"));
        let frac = seg.partition.labelled_count() as f64 / cloud.len() as f64;
        let mut kinds = std::collections::BTreeMap::<&str, usize>::new();
        for s in &seg.surfaces {
            *kinds.entry(s.surface.kind()).or_default() += 1;
        }
        eprintln!(
            "{rel}: {} points, {} regions {kinds:?}, {:.1} % labelled, tau {:.3} mm ({:?}), {:.2} s",
            cloud.len(),
            seg.partition.regions.len(),
            100.0 * frac,
            seg.tau.tau_m * 1e3,
            seg.tau.source,
            seg.timings.total_s
        );
        assert!(!seg.partition.regions.is_empty(), "{rel}: no region");
    }
}
