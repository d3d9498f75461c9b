//! Voxel-grid and outlier filters against brute-force oracles on small seeded clouds.
#![allow(clippy::unwrap_used)]

use marr_geom::filters::{
    remove_radius_outliers, remove_statistical_outliers, voxel_downsample, OutlierParams,
    RadiusOutlierParams, VoxelAccumulator, VoxelParams,
};
use marr_geom::{GeomError, Point3, PointCloud, ScalarField, ScalarKind, Vector3};
use std::collections::BTreeMap;

fn lcg(seed: u64) -> impl FnMut() -> f64 {
    let mut s = seed;
    move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn random_cloud(n: usize, seed: u64) -> PointCloud {
    let mut r = lcg(seed);
    let points: Vec<Point3<f64>> = (0..n)
        .map(|_| Point3::new(r(), r() * 0.5, r() * 0.25))
        .collect();
    let normals = (0..n)
        .map(|_| Vector3::new(r() - 0.5, r() - 0.5, 1.0).normalize())
        .collect();
    let colors = (0..n)
        .map(|_| [(r() * 255.0) as u8, (r() * 255.0) as u8, 7, 255])
        .collect();
    let labels = (0..n).map(|_| (r() * 3.0) as u32).collect();
    let mut c = PointCloud {
        points,
        normals: Some(normals),
        colors: Some(colors),
        labels: Some(labels),
        ..Default::default()
    };
    let vals = (0..n).map(|_| r()).collect();
    c.set_scalar(ScalarField {
        name: "intensity".into(),
        kind: ScalarKind::F32,
        values: vals,
    })
    .unwrap();
    c
}

#[test]
fn voxel_matches_brute_force_grouping() {
    let mut cloud = random_cloud(3000, 11);
    cloud.points[17] = Point3::new(f64::NAN, 0.0, 0.0); // dropped, documented
    let voxel = 0.1;
    let out = voxel_downsample(
        &cloud,
        &VoxelParams {
            voxel_size_m: voxel,
            ..Default::default()
        },
    )
    .unwrap();
    // Oracle: group by (ix, iy, iz) from the bounding-box minimum, in (z, y, x) key order.
    let finite: Vec<usize> = cloud.finite_indices();
    let min = finite.iter().fold(Vector3::repeat(f64::INFINITY), |m, &i| {
        m.inf(&cloud.points[i].coords)
    });
    let mut groups: BTreeMap<(i64, i64, i64), Vec<usize>> = BTreeMap::new();
    for &i in &finite {
        let d = (cloud.points[i].coords - min) / voxel;
        groups
            .entry((d.z.floor() as i64, d.y.floor() as i64, d.x.floor() as i64))
            .or_default()
            .push(i);
    }
    assert_eq!(out.len(), groups.len(), "one point per occupied voxel");
    for (j, idx) in groups.values().enumerate() {
        let c = idx
            .iter()
            .fold(Vector3::zeros(), |a, &i| a + cloud.points[i].coords)
            / idx.len() as f64;
        assert!(
            (out.points[j].coords - c).norm() < 1e-12,
            "voxel {j}: centroid"
        );
        let ns = cloud.normals.as_ref().unwrap();
        let n = idx
            .iter()
            .fold(Vector3::zeros(), |a, &i| a + ns[i])
            .normalize();
        assert!(
            (out.normals.as_ref().unwrap()[j] - n).norm() < 1e-12,
            "voxel {j}: mean normal"
        );
        let s = cloud.scalars[0]
            .values
            .iter()
            .enumerate()
            .filter(|(i, _)| idx.contains(i))
            .map(|(_, v)| v)
            .sum::<f64>();
        assert!(
            (out.scalars[0].values[j] - s / idx.len() as f64).abs() < 1e-12,
            "voxel {j}: mean scalar"
        );
        let mut hist = [0usize; 3];
        for &i in idx {
            hist[cloud.labels.as_ref().unwrap()[i] as usize] += 1;
        }
        let best = (0..3)
            .max_by_key(|&l| (hist[l], std::cmp::Reverse(l)))
            .unwrap() as u32;
        assert_eq!(
            out.labels.as_ref().unwrap()[j],
            best,
            "voxel {j}: majority label"
        );
        let red = idx
            .iter()
            .map(|&i| cloud.colors.as_ref().unwrap()[i][0] as f64)
            .sum::<f64>()
            / idx.len() as f64;
        assert!(
            (out.colors.as_ref().unwrap()[j][0] as f64 - red).abs() <= 0.5,
            "voxel {j}: mean red"
        );
    }
}

/// The chunked accumulator equals the in-memory downsampling bit for bit, whatever the
/// chunk sizes, with every attribute (NaN points and NaN normals included).
#[test]
fn voxel_accumulator_equals_voxel_downsample() {
    let mut c = random_cloud(5000, 11);
    c.points[17] = Point3::new(f64::NAN, 0.0, 0.0);
    c.normals.as_mut().unwrap()[40] = Vector3::repeat(f64::NAN);
    let bb = c.bounding_box().unwrap();
    // 0.07 m: a grid of 15 x 8 x 4 cells (dense slots); 0.5 mm: 4e8 cells (a hash map).
    for (voxel, chunk) in [
        (0.07, 1usize),
        (0.07, 7),
        (0.07, 999),
        (0.07, 5000),
        (5e-4, 7),
        (5e-4, 5000),
    ] {
        let params = VoxelParams {
            voxel_size_m: voxel,
            ..Default::default()
        };
        let whole = voxel_downsample(&c, &params).unwrap();
        let mut acc = VoxelAccumulator::new(&bb, &params).unwrap();
        let mut start = 0;
        while start < c.len() {
            let end = (start + chunk).min(c.len());
            let idx: Vec<usize> = (start..end).collect();
            acc.add(&c.select(&idx)).unwrap();
            start = end;
        }
        assert_eq!(acc.voxels(), whole.len());
        // Compared through their debug text: a voxel holding only the NaN normal has a
        // NaN normal, which `==` never equals.
        let got = acc.finish();
        assert!(
            format!("{got:?}") == format!("{whole:?}"),
            "{voxel} m voxels, chunks of {chunk}: the accumulator differs"
        );
    }
    let params = VoxelParams {
        voxel_size_m: 0.07,
        ..Default::default()
    };
    // Chunks must agree on their attributes.
    let mut acc = VoxelAccumulator::new(&bb, &params).unwrap();
    acc.add(&c.select(&[0, 1])).unwrap();
    let bare = PointCloud::from_points(vec![c.points[2]]);
    assert!(matches!(
        acc.add(&bare),
        Err(GeomError::InvalidParameter { name: "chunk", .. })
    ));
}

#[test]
fn voxel_errors() {
    assert!(matches!(
        voxel_downsample(&PointCloud::default(), &VoxelParams::default()),
        Err(GeomError::Empty(_))
    ));
    let c = PointCloud::from_points(vec![
        Point3::new(-1e9, -1e9, -1e9),
        Point3::new(1e9, 1e9, 1e9),
    ]);
    let e = voxel_downsample(
        &c,
        &VoxelParams {
            voxel_size_m: 1e-3,
            ..Default::default()
        },
    );
    assert!(
        matches!(e, Err(GeomError::InvalidParameter { .. })),
        "2e12^3 cells must not overflow: {e:?}"
    );
    assert!(voxel_downsample(
        &c,
        &VoxelParams {
            voxel_size_m: 0.0,
            ..Default::default()
        }
    )
    .is_err());
    assert!(
        voxel_downsample(
            &c,
            &VoxelParams {
                voxel_size_m: 1e7,
                ..Default::default()
            }
        )
        .unwrap()
        .len()
            == 2
    );
}

#[test]
fn voxel_one_million_points_fast() {
    let mut r = lcg(5);
    let pts: Vec<Point3<f64>> = (0..1_000_000)
        .map(|_| Point3::new(r(), r(), r() * 0.1))
        .collect();
    let c = PointCloud::from_points(pts);
    let t = std::time::Instant::now();
    let out = voxel_downsample(
        &c,
        &VoxelParams {
            voxel_size_m: 0.01,
            ..Default::default()
        },
    )
    .unwrap();
    let dt = t.elapsed().as_secs_f64();
    eprintln!(
        "voxel_downsample: 1M points -> {} voxels in {dt:.3} s",
        out.len()
    );
    assert!(
        out.len() > 90_000 && out.len() <= 100_000,
        "100x100x10 grid nearly full: {}",
        out.len()
    );
    assert!(
        dt < 2.0,
        "1M points should take well under a second in release (test profile opt 2): {dt} s"
    );
}

fn brute_mean_dist(pts: &[Point3<f64>], i: usize, k: usize) -> f64 {
    let mut d: Vec<f64> = (0..pts.len())
        .filter(|&j| j != i)
        .map(|j| (pts[j] - pts[i]).norm())
        .collect();
    d.sort_by(f64::total_cmp);
    d[..k].iter().sum::<f64>() / k as f64
}

#[test]
fn statistical_outliers_match_pcl_semantics() {
    let mut cloud = random_cloud(600, 3);
    let mut r = lcg(99);
    for _ in 0..20 {
        cloud
            .points
            .push(Point3::new(3.0 + r() * 5.0, 3.0 + r() * 5.0, r() * 5.0));
    }
    cloud.points.push(Point3::new(0.5, f64::NAN, 0.1));
    let cloud = PointCloud::from_points(cloud.points);
    let params = OutlierParams {
        k: 8,
        std_ratio: 1.5,
    };
    let res = remove_statistical_outliers(&cloud, &params).unwrap();
    let finite = cloud.finite_indices();
    let fpts: Vec<Point3<f64>> = finite.iter().map(|&i| cloud.points[i]).collect();
    let means: Vec<f64> = (0..fpts.len())
        .map(|i| brute_mean_dist(&fpts, i, 8))
        .collect();
    let m = means.iter().sum::<f64>() / means.len() as f64;
    let var = means.iter().map(|d| (d - m).powi(2)).sum::<f64>() / (means.len() as f64 - 1.0);
    let thr = m + 1.5 * var.sqrt();
    assert!(
        (res.threshold - thr).abs() < 1e-9,
        "threshold {} vs oracle {thr}",
        res.threshold
    );
    let want: Vec<usize> = finite
        .iter()
        .zip(&means)
        .filter(|(_, &d)| d <= thr)
        .map(|(&i, _)| i)
        .collect();
    assert_eq!(res.inliers, want, "inliers equal the brute-force oracle");
    assert!(
        res.inliers.iter().all(|&i| i < 600),
        "all 20 far points removed"
    );
    assert!(
        res.inliers.len() > 550,
        "most of the dense cloud kept: {}",
        res.inliers.len()
    );
    assert!(
        res.mean_distances[620].is_nan(),
        "NaN point has no mean distance"
    );
    assert_eq!(res.cloud.len(), res.inliers.len());
}

#[test]
fn radius_outliers_match_brute_force() {
    let cloud = random_cloud(800, 21);
    let params = RadiusOutlierParams {
        radius_m: 0.05,
        min_neighbors: 3,
    };
    let res = remove_radius_outliers(&cloud, &params).unwrap();
    let want: Vec<usize> = (0..cloud.len())
        .filter(|&i| {
            (0..cloud.len())
                .filter(|&j| j != i && (cloud.points[j] - cloud.points[i]).norm() <= 0.05)
                .count()
                >= 3
        })
        .collect();
    assert_eq!(res.inliers, want);
    assert!(
        want.len() > 100 && want.len() < 800,
        "test is not trivial: {} kept",
        want.len()
    );
    assert!(matches!(
        remove_statistical_outliers(&PointCloud::default(), &OutlierParams::default()),
        Err(GeomError::Empty(_))
    ));
}
