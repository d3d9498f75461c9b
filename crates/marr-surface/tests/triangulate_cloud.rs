//! Tolerance triangulation of unorganised clouds over their best-fit plane.
#![allow(clippy::unwrap_used)]

use marr_geom::{Point3, PointCloud, Vector3};
use marr_surface::triangulate::{point_triangle_distance, triangulate_cloud, TriangulateParams};
use marr_surface::SurfaceError;

/// A paraboloid cap `z = (x^2 + y^2) / 2` (k = 1 /m) over a 0.2 m square, sampled on a
/// jittered grid and rotated 30 degrees about x, so the best-fit plane is not an axis plane.
fn cap() -> Vec<Point3<f64>> {
    let rot = nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), 30f64.to_radians());
    let n = 60;
    let mut pts = Vec::new();
    for i in 0..n {
        for j in 0..n {
            let jit = ((i * 7919 + j * 104729) % 97) as f64 / 97.0 - 0.5;
            let x = -0.1 + 0.2 * (i as f64 + 0.3 * jit) / (n - 1) as f64;
            let y = -0.1 + 0.2 * (j as f64 - 0.3 * jit) / (n - 1) as f64;
            pts.push(rot * Point3::new(x, y, 0.5 * (x * x + y * y)));
        }
    }
    pts
}

#[test]
fn paraboloid_cloud_within_tolerance() {
    let pts = cap();
    let tol = 0.0002;
    let t = triangulate_cloud(
        &PointCloud::from_points(pts.clone()),
        &TriangulateParams {
            tolerance: tol,
            ..Default::default()
        },
    )
    .unwrap();
    let s = t.stats;
    eprintln!("paraboloid cloud: {s:?}");
    assert_eq!(s.input_points, pts.len());
    assert_eq!(s.uncovered_points, 0);
    // Brute force: every point within tol of some output triangle.
    let worst = pts
        .iter()
        .map(|p| {
            t.mesh
                .faces
                .iter()
                .map(|f| {
                    let v = f.map(|i| t.mesh.vertices[i as usize]);
                    point_triangle_distance(p, &v[0], &v[1], &v[2])
                })
                .fold(f64::INFINITY, f64::min)
        })
        .fold(0.0, f64::max);
    assert!(worst <= tol, "every point within {tol} m, got {worst}");
    // 3600 points; a Delaunay of all of them has ~7000 triangles. Measured 171.
    assert!(
        s.triangles < 700,
        "{} triangles (< 10 % of the full Delaunay)",
        s.triangles
    );
    // source_index maps back to the input.
    for (k, &i) in t.source_index.iter().enumerate() {
        assert_eq!(t.mesh.vertices[k], pts[i as usize]);
    }
}

#[test]
fn folded_and_degenerate_clouds_are_reported() {
    // A cylinder seen all round folds over any plane.
    let pts: Vec<Point3<f64>> = (0..3000)
        .map(|i| {
            let a = i as f64 * 0.731;
            Point3::new(0.1 * a.cos(), 0.1 * a.sin(), 0.2 * ((i % 50) as f64 / 50.0))
        })
        .collect();
    let r = triangulate_cloud(&PointCloud::from_points(pts), &TriangulateParams::default());
    assert!(
        matches!(r, Err(SurfaceError::NotHeightField { .. })),
        "got {r:?}"
    );
    let line: Vec<Point3<f64>> = (0..10).map(|i| Point3::new(i as f64, 0.0, 0.0)).collect();
    let r = triangulate_cloud(
        &PointCloud::from_points(line),
        &TriangulateParams::default(),
    );
    assert!(
        matches!(r, Err(SurfaceError::NoPlane { points: 10 })),
        "collinear points: {r:?}"
    );
    let r = triangulate_cloud(
        &PointCloud::from_points(vec![Point3::origin(); 2]),
        &TriangulateParams::default(),
    );
    assert!(
        matches!(r, Err(SurfaceError::NotEnoughPoints { .. })),
        "got {r:?}"
    );
    let nan = vec![Point3::new(f64::NAN, 0.0, 0.0); 5];
    let r = triangulate_cloud(&PointCloud::from_points(nan), &TriangulateParams::default());
    assert!(r.is_err(), "NaN cloud: {r:?}");
}
