//! Cross-check against PCL's own expectation (test_normal_estimation on bun0.pcd): the PCA
//! plane over all 397 points has |n| = (0.035592, 0.369596, 0.928511) and surface variation
//! ("curvature") 0.0693136, both at 1e-4. Normals are compared without sign.

use marr_features::normals::{estimate_normals, fit_plane_pca, NormalParams, Orientation};
use marr_io::{read_path, Geometry, ReadOptions};

fn load_bun0() -> Option<marr_geom::PointCloud> {
    let path = marr_testkit::data_path("pcl-test/bun0.pcd")?;
    let doc = read_path(&path, &ReadOptions::default()).expect("bun0.pcd reads");
    match doc.geometry {
        Geometry::Cloud(c) => Some(c),
        Geometry::Range(r) => Some(r.to_cloud()),
        Geometry::Mesh(_) => panic!("bun0.pcd is a cloud"),
    }
}

#[test]
fn bun0_plane_matches_pcl() {
    let Some(cloud) = load_bun0() else { return };
    assert_eq!(
        cloud.len(),
        397,
        "bun0.pcd holds 397 points (PROVENANCE.md)"
    );
    let fit = fit_plane_pca(&cloud.points).expect("plane");
    let want = [0.035592, 0.369596, 0.928511];
    for (i, w) in want.iter().enumerate() {
        let got = fit.normal[i].abs();
        assert!(
            (got - w).abs() < 1e-4,
            "bun0 |n[{i}]| = {got}, PCL expects {w} within 1e-4"
        );
    }
    assert!(
        (fit.surface_variation - 0.0693136).abs() < 1e-4,
        "bun0 surface variation {} vs PCL 0.0693136 within 1e-4",
        fit.surface_variation
    );
}

#[test]
fn bun0_per_point_normals_match_file_normals() {
    // bun0.pcd stores PCL's own normals; with the same k our unsigned normals should agree
    // closely for most points (PCL's file was made with an unknown k: compare the median).
    // Measured with k = 20: median 7.7 degrees, 90th percentile 17.9 degrees.
    let Some(cloud) = load_bun0() else { return };
    let Some(file_normals) = cloud.normals.clone() else {
        panic!("bun0.pcd has normal_x/y/z fields");
    };
    let params = NormalParams {
        orientation: Orientation::Propagate { k: 10 },
        ..Default::default()
    };
    let r = estimate_normals(&cloud, &params).expect("normals");
    assert_eq!(r.estimated, 397);
    let mut angles: Vec<f64> = r
        .normals
        .iter()
        .zip(&file_normals)
        .map(|(a, b)| a.dot(&b.normalize()).abs().min(1.0).acos().to_degrees())
        .collect();
    angles.sort_by(f64::total_cmp);
    let median = angles[angles.len() / 2];
    eprintln!(
        "bun0: median angle to the file's normals {median:.2} deg, 90th pct {:.2}",
        angles[angles.len() * 9 / 10]
    );
    assert!(
        median < 10.0,
        "bun0 normals vs the file's PCL normals: median {median} deg (< 10 deg)"
    );
}
