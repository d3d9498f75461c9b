//! Mesh (Meyer et al.) and cloud (tangent-frame quadric) curvature against analytic truth.

#![allow(clippy::unwrap_used)]

use marr_features::curvature::cloud::{curvature_cloud, CloudCurvatureParams};
use marr_features::curvature::mesh::curvature_mesh;
use marr_geom::{Isometry3, Point3, TriangleMesh, Vector3};
use marr_sim::analytic::*;

/// Icosphere of radius `r` (the shared geodesic builder, `levels` subdivisions).
fn icosphere(r: f64, levels: u32) -> TriangleMesh {
    TriangleMesh::icosphere(r, levels)
}

#[test]
fn icosphere_mean_curvature_and_gauss_bonnet() {
    let r = 0.3;
    let mesh = icosphere(r, 4);
    assert!(mesh.is_watertight());
    let mc = curvature_mesh(&mesh);
    let total: f64 = mc.angle_deficit.iter().sum();
    assert!(
        (total - 4.0 * std::f64::consts::PI).abs() < 1e-9,
        "sum of angle deficits {total} vs 4 pi"
    );
    let integrated: f64 = (0..mesh.vertices.len())
        .map(|i| mc.field.gaussian[i] * mc.mixed_area[i])
        .sum();
    assert!(
        (integrated - 4.0 * std::f64::consts::PI).abs() < 1e-9,
        "integral of K {integrated}"
    );
    let area: f64 = mc.mixed_area.iter().sum();
    assert!(
        (area - mesh.area()).abs() < 1e-9 * area,
        "mixed areas tile the surface"
    );
    for (i, &h) in mc.field.mean.iter().enumerate() {
        assert!(
            (h * r - 1.0).abs() < 0.02,
            "vertex {i}: H = {h}, expected 1/r = {} within 2%",
            1.0 / r
        );
        assert!(mc.field.k1[i] >= mc.field.k2[i]);
    }
}

/// Cloud quadric fit, k = 100, on 8000 points with normal noise of 0.1% of the size:
/// median relative error below 12% on curved surfaces (measured 3-7%),
/// absolute error x size
/// below 0.25 on the plane (measured 0.19; no smoothing on clouds, noise 0.2 mm).
#[test]
fn cloud_curvature_on_analytic_patches() {
    let cases = [
        (
            "sphere",
            AnalyticSurface::Sphere {
                center: Point3::new(0.0, 0.0, 1.0),
                radius: 0.1,
            },
            0.1,
        ),
        (
            "cylinder",
            AnalyticSurface::Cylinder {
                axis_point: Point3::new(0.0, 0.0, 1.0),
                axis: Vector3::new(0.2, 1.0, 0.1),
                radius: 0.1,
            },
            0.1,
        ),
        (
            "plane",
            AnalyticSurface::Plane {
                point: Point3::new(0.0, 0.0, 1.0),
                normal: Vector3::new(0.3, -0.2, -1.0),
            },
            0.2,
        ),
        (
            "saddle",
            AnalyticSurface::Saddle {
                center: Point3::new(0.0, 0.0, 0.9),
                k1: 10.0,
                k2: -5.0,
            },
            0.1,
        ),
    ];
    for (name, s, size) in cases {
        let p = CloudSampleParams {
            n: 8000,
            noise_sigma_m: 0.001 * size,
            seed: 9,
            half_extent_m: Some(0.1), // same sampling density on every patch
            ..Default::default()
        };
        let ac = sample_cloud_with(&s, &p).unwrap();
        let f = curvature_cloud(
            &ac.cloud,
            None,
            &CloudCurvatureParams {
                neighborhood: marr_features::curvature::cloud::CloudNeighborhood::Knn(100),
            },
        )
        .unwrap();
        // Exclude points near the patch border (one-sided neighbourhoods): keep those within
        // 0.3 size of the patch centre (the point facing the viewpoint at the origin).
        let centre = match s {
            AnalyticSurface::Plane { point, .. } => point.coords,
            AnalyticSurface::Saddle { center, .. } => center.coords,
            AnalyticSurface::Cylinder {
                axis_point,
                axis,
                radius,
            } => {
                let a = axis.normalize();
                let foot = axis_point.coords + a * a.dot(&-axis_point.coords);
                foot - foot.normalize() * radius
            }
            _ => Vector3::new(0.0, 0.0, 0.9),
        };
        let mut errs = [Vec::new(), Vec::new()];
        for (i, t) in ac.truth.iter().enumerate() {
            let d = ac.cloud.points[i].coords - centre;
            if d.norm() > 0.3 * size {
                continue;
            }
            for (e, est, tru) in [(0, f.k1[i], t.k1), (1, f.k2[i], t.k2)] {
                let err = if tru.abs() * size > 1e-6 {
                    (est - tru).abs() / tru.abs()
                } else {
                    (est - tru).abs() * size
                };
                errs[e].push(err);
            }
        }
        for (e, v) in errs.iter_mut().enumerate() {
            v.sort_by(f64::total_cmp);
            let med = v[v.len() / 2];
            eprintln!("{name} k{} median err {med:.4} over {}", e + 1, v.len());
            let bound = if name == "plane" { 0.25 } else { 0.12 };
            assert!(
                med < bound,
                "{name}: median k{} error {med:.4} (bound {bound})",
                e + 1
            );
        }
    }
}

#[test]
fn cloud_curvature_is_invariant_under_rigid_motion() {
    let s = AnalyticSurface::Saddle {
        center: Point3::new(0.0, 0.0, 0.9),
        k1: 10.0,
        k2: -5.0,
    };
    let ac = sample_cloud(&s, 1500, 0.0001, 4).unwrap();
    let params = CloudCurvatureParams::default();
    let a = curvature_cloud(&ac.cloud, None, &params).unwrap();
    for (seed, axis, angle, t) in [
        (
            0,
            Vector3::new(1.0, 2.0, 3.0),
            0.7,
            Vector3::new(0.3, -1.0, 2.0),
        ),
        (
            1,
            Vector3::new(-1.0, 0.5, 0.1),
            2.5,
            Vector3::new(5.0, 0.0, 0.0),
        ),
    ] {
        let iso = Isometry3::new(t, axis.normalize() * angle);
        let mut moved = ac.cloud.clone();
        moved.transform(&iso);
        let b = curvature_cloud(&moved, None, &params).unwrap();
        for i in 0..a.len() {
            let tol = 1e-6 * (1.0 + a.k1[i].abs());
            assert!(
                (a.k1[i] - b.k1[i]).abs() < tol && (a.k2[i] - b.k2[i]).abs() < tol,
                "motion {seed} point {i}: {} {} vs {} {}",
                a.k1[i],
                a.k2[i],
                b.k1[i],
                b.k2[i]
            );
            let d = iso.rotation * a.dir1[i];
            assert!(
                d.dot(&b.dir1[i]).abs() > 1.0 - 1e-6 || (a.k1[i] - a.k2[i]).abs() < 1e-6,
                "direction rotates with the cloud"
            );
        }
    }
}
