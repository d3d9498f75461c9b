//! FPFH: cross-check against Open3D 0.20 and invariance under rigid motion.
//!
//! The expected values were computed once with Open3D 0.20.0 (the PyPI wheel installed on
//! the development machine) on the shared `open3d-testdata/Feature/cloud_bin_0.pcd`, using
//! the file's own normals:
//!
//! ```python
//! import open3d as o3d, numpy as np
//! p = o3d.io.read_point_cloud("cloud_bin_0.pcd")
//! f = o3d.pipelines.registration.compute_fpfh_feature(
//!     p, o3d.geometry.KDTreeSearchParamHybrid(radius=0.25, max_nn=100))
//! F = np.asarray(f.data).T   # F[1000], F[3000], F.mean(axis=0)
//! ```

use marr_features::descriptors::{compute_fpfh, FpfhParams, FpfhWeighting, FPFH_BINS};
use marr_features::normals::{estimate_normals, Neighborhood, NormalParams, Orientation};
use marr_geom::filters::{voxel_downsample, VoxelParams};
use marr_geom::PointCloud;
use marr_io::{read_path, Geometry, ReadOptions};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

const O3D_POINT_1000: [f64; 33] = [
    4.190229801939799,
    7.26554758946481,
    0.36413400811250723,
    0.987761625591737,
    5.491845852391035,
    147.0858242897292,
    20.194751407514467,
    3.574463582663064,
    0.6927506230951501,
    2.515325904087133,
    7.637365315411136,
    4.454930585573379,
    5.069365214282319,
    5.50300034567138,
    7.927035136827766,
    13.484394280920487,
    120.44586505633241,
    19.531060443365575,
    6.922925292877066,
    7.681620936893859,
    6.663544713318759,
    2.3162579939371266,
    2.281234536272835,
    3.708891846801003,
    7.503499362319042,
    8.984130462434546,
    40.60339534494635,
    98.20212811834776,
    7.789016880249123,
    4.55323247097922,
    1.4146966665591347,
    6.386377764733939,
    18.57339654635703,
];

const O3D_POINT_3000: [f64; 33] = [
    62.552439213337124,
    14.292571723983936,
    6.313540845295831,
    1.5149814032242999,
    2.2825414702195093,
    41.63714682765105,
    19.965837814492083,
    16.484158822870366,
    6.237340302681114,
    6.857710547192236,
    21.861731029052407,
    15.556633369111642,
    10.559364050772878,
    10.736380051771711,
    25.75972831562816,
    26.54633764824638,
    38.79718836635815,
    14.657391704994065,
    18.767515908660446,
    9.830057592313466,
    10.971827830142853,
    17.817575162000246,
    16.05168519539793,
    17.902353065681446,
    36.733006275528815,
    31.103701745138107,
    23.701249710566803,
    29.293805864012192,
    0.9269150814058925,
    1.5949012982974962,
    4.884999787002052,
    13.634841993788363,
    24.172539983180997,
];

const O3D_MEAN: [f64; 33] = [
    6.800938086750697,
    4.325672645281278,
    8.684037992850936,
    8.48140343902062,
    15.940613411732153,
    113.24099033046316,
    18.371258915956854,
    8.36242699029673,
    5.7136181526750915,
    4.076442567494076,
    6.002597467478097,
    10.68889405181859,
    8.21156090938715,
    8.451377879188861,
    10.98249179097292,
    21.366471009789812,
    79.7407427762807,
    21.76748629389296,
    11.13733205061288,
    8.621421782281,
    8.494977136499392,
    10.53724431927541,
    8.104636295997835,
    8.921161119266909,
    10.03724950380099,
    12.572038105302951,
    21.455905719373032,
    68.29655140026006,
    21.222072741205483,
    10.083660753916057,
    10.344206865284228,
    13.82402964252538,
    15.138487853067097,
];

fn load_cloud(rel: &str) -> Option<PointCloud> {
    let path = marr_testkit::data_path(rel)?;
    let doc = read_path(&path, &ReadOptions::default()).expect("file reads");
    Some(match doc.geometry {
        Geometry::Cloud(c) => c,
        Geometry::Range(r) => r.to_cloud(),
        Geometry::Mesh(_) => panic!("{rel} is a cloud"),
    })
}

#[test]
fn fpfh_matches_open3d_on_cloud_bin_0() {
    let Some(cloud) = load_cloud("open3d-testdata/Feature/cloud_bin_0.pcd") else {
        return;
    };
    assert_eq!(cloud.len(), 3903, "cloud_bin_0 has 3,903 points");
    assert!(cloud.normals.is_some(), "cloud_bin_0.pcd carries normals");
    let params = FpfhParams {
        neighborhood: Neighborhood::KnnRadius {
            k: 100,
            radius: 0.25,
        },
        weighting: FpfhWeighting::Normalized,
    };
    let r = compute_fpfh(&cloud, &params).expect("fpfh");
    for (i, want) in [(1000usize, &O3D_POINT_1000), (3000, &O3D_POINT_3000)] {
        for b in 0..FPFH_BINS {
            let got = r.descriptors[i][b];
            assert!(
                (got - want[b]).abs() < 1e-9,
                "point {i} bin {b}: marr {got} vs Open3D 0.20 {} (tolerance 1e-9)",
                want[b]
            );
        }
    }
    // The mean over all 3,903 descriptors catches a difference at any point. A single pair
    // falling into another bin (rounding at a bin edge) shifts the mean by at most
    // 100 / 3903 / k; allow 1e-6.
    let n = r.descriptors.len() as f64;
    for b in 0..FPFH_BINS {
        let mean: f64 = r.descriptors.iter().map(|d| d[b]).sum::<f64>() / n;
        assert!(
            (mean - O3D_MEAN[b]).abs() < 1e-6,
            "mean bin {b}: marr {mean} vs Open3D 0.20 {} (tolerance 1e-6)",
            O3D_MEAN[b]
        );
    }
    assert_eq!(r.valid_count, 3903, "every point has neighbours at 0.25 m");
}

fn bunny_with_normals() -> Option<PointCloud> {
    let cloud = load_cloud("stanford-bunny/data/bun000.ply")?;
    let mut down = voxel_downsample(
        &cloud,
        &VoxelParams {
            voxel_size_m: 0.003,
            ..Default::default()
        },
    )
    .expect("voxel");
    let normals = estimate_normals(
        &down,
        &NormalParams {
            neighborhood: Neighborhood::KnnRadius {
                k: 30,
                radius: 0.006,
            },
            orientation: Orientation::Viewpoint(nalgebra::Point3::new(0.0, 0.0, 1.0)),
            ..Default::default()
        },
    )
    .expect("normals");
    down.normals = Some(normals.normals);
    Some(down)
}

#[test]
fn fpfh_invariant_under_rigid_motion() {
    let Some(mut cloud) = bunny_with_normals() else {
        return;
    };
    // Points whose PCA neighbourhoods hold the same points get normals equal up to a few
    // ulps (summation order), so the pair rule "source = the point whose normal makes the
    // smaller angle with the joining line" is a tie decided by rounding, and a rotation can
    // flip it (phi changes sign: measured on 46 of 3,480 descriptors). That is FPFH's own
    // discontinuity, not a defect of the rotation; jitter the normals by 1e-5 rad so no
    // tie is within rounding, then demand every descriptor to 1e-9.
    for (i, n) in cloud
        .normals
        .as_mut()
        .expect("normals")
        .iter_mut()
        .enumerate()
    {
        let h = (i as f64 * 12.9898).sin() * 43758.5453;
        let j = Vector3::new(h.fract(), (h * 1.7).fract(), (h * 2.3).fract()) * 1e-5;
        *n = (*n + j).normalize();
    }
    let params = FpfhParams {
        neighborhood: Neighborhood::KnnRadius {
            k: 100,
            radius: 0.015,
        },
        ..Default::default()
    };
    let base = compute_fpfh(&cloud, &params).expect("fpfh");
    assert!(base.valid_count > cloud.len() * 9 / 10, "most points valid");
    let poses = [
        Isometry3::from_parts(
            Translation3::new(0.3, -1.2, 2.5),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 2.1),
        ),
        Isometry3::from_parts(
            Translation3::new(-5.0, 0.01, 0.7),
            UnitQuaternion::from_euler_angles(0.4, -1.3, 2.9),
        ),
    ];
    for pose in poses {
        let mut moved = cloud.clone();
        for p in &mut moved.points {
            *p = pose * *p;
        }
        for n in moved.normals.as_mut().expect("normals") {
            *n = pose.rotation * *n;
        }
        let r = compute_fpfh(&moved, &params).expect("fpfh");
        assert_eq!(r.valid, base.valid, "validity is pose independent");
        // A pair value within rounding of a bin edge could still change bins (probability
        // ~1e-12 per pair); allow none of the ~3,500 descriptors to differ.
        let mut differing = 0;
        let mut max_diff = 0.0f64;
        for (a, b) in base.descriptors.iter().zip(&r.descriptors) {
            let d = a
                .iter()
                .zip(b)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max);
            if d > 1e-9 {
                differing += 1;
            } else {
                max_diff = max_diff.max(d);
            }
        }
        assert!(
            differing == 0,
            "{differing} of {} descriptors changed by more than 1e-9 under a rigid motion",
            base.descriptors.len()
        );
        assert!(max_diff < 1e-9, "max difference {max_diff}");
    }
}

#[test]
fn fpfh_block_sums_and_paper_weighting() {
    let Some(cloud) = bunny_with_normals() else {
        return;
    };
    let r = compute_fpfh(&cloud, &FpfhParams::default()).expect("fpfh");
    let p = compute_fpfh(
        &cloud,
        &FpfhParams {
            weighting: FpfhWeighting::Paper,
            ..Default::default()
        },
    )
    .expect("fpfh paper");
    for (i, d) in r.descriptors.iter().enumerate() {
        if !r.valid[i] {
            assert!(
                d.iter().all(|v| *v == 0.0),
                "invalid point has zero descriptor"
            );
            continue;
        }
        for blk in 0..3 {
            let s: f64 = d[blk * 11..blk * 11 + 11].iter().sum();
            assert!(
                (s - 200.0).abs() < 1e-6,
                "Open3D-normalised block {blk} of point {i} sums to {s}, expected 200"
            );
            let sp: f64 = p.descriptors[i][blk * 11..blk * 11 + 11].iter().sum();
            // SPFH (100) plus the mean of 100/d over neighbours: above 100 + 100/radius.
            assert!(
                sp >= 100.0 + 100.0 / 0.025 - 1e-6,
                "paper block {blk} of point {i} sums to {sp}"
            );
        }
    }
}

#[test]
fn fpfh_errors() {
    let c = PointCloud::from_points(vec![nalgebra::Point3::origin(); 5]);
    assert!(
        compute_fpfh(&c, &FpfhParams::default()).is_err(),
        "no normals"
    );
    let mut c = c;
    c.normals = Some(vec![Vector3::new(f64::NAN, 0.0, 0.0); 5]);
    assert!(
        compute_fpfh(&c, &FpfhParams::default()).is_err(),
        "no valid normal"
    );
    let bad = FpfhParams {
        neighborhood: Neighborhood::Radius(-1.0),
        ..Default::default()
    };
    assert!(bad.validate().is_err());
}
