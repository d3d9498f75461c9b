//! The cell-grid k-NN fast path of `estimate_normals` is exact: it gives the same normals
//! as the k-d tree path (`MARR_NORMALS_KDTREE_ONLY=1`) on a cloud with dense, sparse and
//! duplicated regions. (Own test binary: it toggles an environment variable.)

use marr_features::normals::{estimate_normals, Neighborhood, NormalParams, Orientation};
use marr_geom::Point3;

#[test]
fn grid_knn_path_equals_kd_tree_path() {
    let mut cloud = marr_sim::clouds::wavy_sheet(60_000, 1e-4, 3);
    // A sparse far cluster (forces the fall-back), duplicates, a NaN.
    for i in 0..300 {
        let t = i as f64;
        cloud.points.push(Point3::new(
            3.0 + (t * 0.37).sin(),
            2.0 + (t * 0.11).cos(),
            1.0 + 0.3 * (t * 0.05).sin(),
        ));
    }
    for i in 0..50 {
        let p = cloud.points[i * 7];
        cloud.points.push(p);
    }
    cloud.points.push(Point3::new(f64::NAN, 0.0, 0.0));
    for k in [8, 20, 45] {
        let params = NormalParams {
            neighborhood: Neighborhood::Knn(k),
            orientation: Orientation::SensorOfCloud,
            ..Default::default()
        };
        std::env::remove_var("MARR_NORMALS_KDTREE_ONLY");
        let fast = estimate_normals(&cloud, &params).expect("grid path");
        std::env::set_var("MARR_NORMALS_KDTREE_ONLY", "1");
        let slow = estimate_normals(&cloud, &params).expect("kd-tree path");
        std::env::remove_var("MARR_NORMALS_KDTREE_ONLY");
        assert_eq!(fast.estimated, slow.estimated);
        let mut worst = 0.0f64;
        for (a, b) in fast.normals.iter().zip(&slow.normals) {
            if a.x.is_nan() || b.x.is_nan() {
                assert!(a.x.is_nan() && b.x.is_nan(), "NaN pattern identical");
                continue;
            }
            worst = worst.max((a - b).norm());
        }
        assert!(
            worst < 1e-9,
            "k = {k}: grid vs k-d tree normals differ by {worst} (exact k-NN expected)"
        );
        assert_eq!(fast.neighbor_counts, slow.neighbor_counts);
    }
    grid_path_is_thread_count_independent_on_a_lattice();
}

/// Called from the single test above: the tests of this binary must not run concurrently
/// with the environment-variable toggle.
fn grid_path_is_thread_count_independent_on_a_lattice() {
    // A regular lattice has many exactly tied k-th distances: ties must be broken the same
    // way whatever thread ran the neighbouring queries.
    let pts: Vec<Point3<f64>> = (0..40_000)
        .map(|i| {
            Point3::new(
                (i % 200) as f64 * 0.01,
                (i / 200) as f64 * 0.01,
                0.001 * ((i % 7) as f64),
            )
        })
        .collect();
    let cloud = marr_geom::PointCloud::from_points(pts);
    let params = NormalParams {
        neighborhood: Neighborhood::Knn(12),
        orientation: Orientation::Viewpoint(Point3::new(1.0, 1.0, 5.0)),
        ..Default::default()
    };
    let a = estimate_normals(&cloud, &params).expect("normals");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    let b = pool.install(|| estimate_normals(&cloud, &params).expect("normals"));
    assert_eq!(
        a.normals, b.normals,
        "bit-identical normals with 1 and N threads"
    );
    assert_eq!(a.surface_variation, b.surface_variation);
}
