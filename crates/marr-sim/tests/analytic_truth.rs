//! Ground truth of the analytic simulators against independent computations.

#![allow(clippy::unwrap_used)]

use marr_geom::{Point3, SensorModel, Vector3};
use marr_sim::analytic::*;

#[test]
fn saddle_truth_matches_numeric_normal_curvature() {
    // Normal curvature of the graph along dir1/dir2 by finite differences of the height
    // function measured along the normal: kn = -d2/ds2 (n . (p(s) - p0)) at s = 0.
    let s = AnalyticSurface::Saddle {
        center: Point3::new(0.1, -0.2, 1.0),
        k1: 3.0,
        k2: -1.5,
    };
    let p0 = Point3::new(0.25, -0.05, 0.0);
    let z = |x: f64, y: f64| 1.0 + 0.5 * (3.0 * (x - 0.1).powi(2) - 1.5 * (y + 0.2).powi(2));
    let p0 = Point3::new(p0.x, p0.y, z(p0.x, p0.y));
    let pc = s.principal_curvatures_at(&p0);
    let n = s.normal_at(&p0);
    assert!(pc.k1 >= pc.k2 && pc.k1 > 0.0 && pc.k2 < 0.0, "{pc:?}");
    for (k, d) in [(pc.k1, pc.dir1), (pc.k2, pc.dir2)] {
        assert!(d.dot(&n).abs() < 1e-12, "direction tangent");
        // Walk on the surface along the tangent direction projected to xy.
        let h = 1e-4;
        let q = |t: f64| {
            let (x, y) = (p0.x + t * d.x, p0.y + t * d.y);
            Point3::new(x, y, z(x, y))
        };
        let hgt = |t: f64| n.dot(&(q(t) - p0));
        let arc = (q(h) - q(-h)).norm() / 2.0;
        let kn = -(hgt(h) - 2.0 * hgt(0.0) + hgt(-h)) / (arc * arc);
        assert!(
            (kn - k).abs() < 1e-4 * k.abs().max(1.0),
            "normal curvature {kn} vs {k}"
        );
    }
}

#[test]
fn cylinder_scan_truth_and_points_on_surface() {
    let cyl = AnalyticSurface::Cylinder {
        axis_point: Point3::new(0.0, 0.0, 1.0),
        axis: Vector3::new(0.0, 1.0, 0.2),
        radius: 0.2,
    };
    let params = AnalyticScanParams {
        width: 40,
        height: 30,
        sensor: SensorModel::Orthographic {
            x0: -0.1,
            y0: -0.1,
            dx: 0.005,
            dy: 0.005,
        },
        ..Default::default()
    };
    let scan = scan_range_image(&cyl, &params).unwrap();
    assert_eq!(
        scan.image.valid_count(),
        40 * 30,
        "all rays hit within |x| < 0.1 < r"
    );
    for (p, t) in scan.image.points.iter().zip(&scan.truth) {
        let t = t.unwrap();
        assert!((t.k1 - 5.0).abs() < 1e-12 && t.k2.abs() < 1e-12, "{t:?}");
        assert!(t.normal.z < 0.0, "toward the sensor");
        let a = Vector3::new(0.0, 1.0, 0.2).normalize();
        let w = p - Point3::new(0.0, 0.0, 1.0);
        assert!(((w - a * a.dot(&w)).norm() - 0.2).abs() < 1e-12);
    }
}

#[test]
fn noisy_cloud_is_deterministic_and_noise_has_requested_sigma() {
    let sph = AnalyticSurface::Sphere {
        center: Point3::new(0.0, 0.0, 2.0),
        radius: 0.5,
    };
    let a = sample_cloud(&sph, 4000, 0.001, 7).unwrap();
    let b = sample_cloud(&sph, 4000, 0.001, 7).unwrap();
    assert_eq!(a, b, "fixed seed");
    let var: f64 = a
        .cloud
        .points
        .iter()
        .map(|p| ((p - Point3::new(0.0, 0.0, 2.0)).norm() - 0.5).powi(2))
        .sum::<f64>()
        / 4000.0;
    assert!(
        (var.sqrt() - 0.001).abs() < 0.0001,
        "radial noise sigma {} vs 0.001",
        var.sqrt()
    );
    assert!(a
        .truth
        .iter()
        .all(|t| t.normal.z < 0.0 && (t.k1 - 2.0).abs() < 1e-12));
}

#[test]
fn demo_scene_has_four_labelled_patches() {
    let d = demo_scene(320, 240, 0.0, 1).unwrap();
    let labels = d.scan.image.labels.as_ref().unwrap();
    for l in [
        DEMO_LABEL_PLANE,
        DEMO_LABEL_SPHERE,
        DEMO_LABEL_CYLINDER,
        DEMO_LABEL_SADDLE,
    ] {
        let count = labels.iter().filter(|&&x| x == l).count();
        assert!(
            count > 2000,
            "label {l} has {count} pixels, expected > 2000 of 76800"
        );
    }
    for (i, t) in d.scan.truth.iter().enumerate() {
        assert_eq!(t.is_some(), d.scan.image.valid[i]);
        if let Some(t) = t {
            let p = d.scan.image.points[i];
            assert!(t.normal.dot(&p.coords) < 0.0, "normal faces the camera");
            let expect_k = match labels[i] {
                DEMO_LABEL_SPHERE => Some((1.0 / 0.28, 1.0 / 0.28)),
                DEMO_LABEL_CYLINDER => Some((1.0 / 0.25, 0.0)),
                DEMO_LABEL_PLANE => Some((0.0, 0.0)),
                _ => None,
            };
            if let Some((k1, k2)) = expect_k {
                assert!(
                    (t.k1 - k1).abs() < 1e-9 && (t.k2 - k2).abs() < 1e-9,
                    "label {} pixel {i}: {t:?}",
                    labels[i]
                );
            } else {
                assert!(t.gaussian < 0.0, "saddle K < 0");
            }
        }
    }
}
