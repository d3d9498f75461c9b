//! Acceptance tests of the range-image curvature estimators and HK maps on analytic scans.
//!
//! Each surface is scanned by a pinhole camera with Gaussian range noise of 0.1% of the
//! object's size (radius, 1/max|k|, or patch size for the plane).

#![allow(clippy::unwrap_used)]

use marr_features::curvature::{
    curvature_range_image, CurvatureField, GridCurvatureParams, GridMethod,
};
use marr_features::hk::{classify_hk, HkClass, HkParams};
use marr_geom::{PinholeIntrinsics, Point3, SensorModel, Vector3};
use marr_sim::analytic::*;

struct Case {
    name: &'static str,
    surface: AnalyticSurface,
    clip: Option<marr_geom::Aabb>,
    size: f64,
    class: HkClass,
}

fn cases() -> Vec<Case> {
    let bx = |c: Point3<f64>, h: f64| {
        Some(marr_geom::Aabb {
            min: Point3::new(c.x - h, c.y - h, 0.0),
            max: Point3::new(c.x + h, c.y + h, 10.0),
        })
    };
    vec![
        Case {
            name: "sphere",
            surface: AnalyticSurface::Sphere {
                center: Point3::new(0.0, 0.0, 1.0),
                radius: 0.1,
            },
            clip: None,
            size: 0.1,
            class: HkClass::Peak,
        },
        Case {
            name: "cylinder",
            surface: AnalyticSurface::Cylinder {
                axis_point: Point3::new(0.0, 0.0, 1.0),
                axis: Vector3::new(0.2, 1.0, 0.1),
                radius: 0.1,
            },
            clip: bx(Point3::new(0.0, 0.0, 0.0), 0.12),
            size: 0.1,
            class: HkClass::Ridge,
        },
        Case {
            name: "plane",
            surface: AnalyticSurface::Plane {
                point: Point3::new(0.0, 0.0, 0.95),
                normal: Vector3::new(0.3, -0.2, -1.0),
            },
            clip: bx(Point3::new(0.0, 0.0, 0.0), 0.1),
            size: 0.2,
            class: HkClass::Flat,
        },
        Case {
            name: "saddle",
            surface: AnalyticSurface::Saddle {
                center: Point3::new(0.0, 0.0, 0.9),
                k1: 10.0,
                k2: -5.0,
            },
            clip: bx(Point3::new(0.0, 0.0, 0.0), 0.06),
            size: 0.1,
            class: HkClass::SaddleRidge,
        },
    ]
}

fn scan(c: &Case, seed: u64) -> AnalyticScan {
    let k = PinholeIntrinsics {
        fx: 270.0,
        fy: 270.0,
        cx: 49.5,
        cy: 49.5,
    };
    let params = AnalyticScanParams {
        width: 100,
        height: 100,
        sensor: SensorModel::Pinhole(k),
        noise_sigma_m: 0.001 * c.size,
        seed,
        ..Default::default()
    };
    scan_scene(
        &[ScenePatch {
            surface: c.surface,
            clip: c.clip,
            label: 1,
        }],
        &params,
    )
    .unwrap()
}

/// Pixels at least `margin` pixels (Chebyshev) from any pixel of another label or invalid.
fn interior(s: &AnalyticScan, margin: usize) -> Vec<usize> {
    let img = &s.image;
    let (w, h) = (img.width, img.height);
    let labels = img.labels.as_ref().unwrap();
    (0..w * h)
        .filter(|&i| {
            let (r, c) = (i / w, i % w);
            if !img.valid[i] || r < margin || c < margin || r + margin >= h || c + margin >= w {
                return false;
            }
            (r - margin..=r + margin).all(|rr| {
                (c - margin..=c + margin)
                    .all(|cc| img.valid[rr * w + cc] && labels[rr * w + cc] == labels[i])
            })
        })
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Median error of k1 and k2 over `idx`: relative to |k| where the true k is non-zero,
/// otherwise absolute error times `size` (i.e. relative to 1/size).
fn errors(f: &CurvatureField, s: &AnalyticScan, idx: &[usize], size: f64) -> (f64, f64, usize) {
    let mut e1 = Vec::new();
    let mut e2 = Vec::new();
    let mut nan = 0;
    for &i in idx {
        let t = s.truth[i].unwrap();
        if !f.k1[i].is_finite() {
            nan += 1;
            continue;
        }
        let rel = |est: f64, tru: f64| {
            if tru.abs() * size > 1e-6 {
                (est - tru).abs() / tru.abs()
            } else {
                (est - tru).abs() * size
            }
        };
        e1.push(rel(f.k1[i], t.k1));
        e2.push(rel(f.k2[i], t.k2));
    }
    (median(e1), median(e2), nan)
}

/// Prints the error table of every method (run with --nocapture) and checks that the
/// 15-iteration smoothing cuts the raw bicubic median error at least threefold (measured
/// 7x to 30x).
#[test]
fn measure_all_methods() {
    for c in cases() {
        let s = scan(&c, 3);
        let idx = interior(&s, 3);
        let mut table: Vec<(&str, f64)> = Vec::new();
        for (mname, method, half, smooth) in [
            ("bicubic5 raw", GridMethod::Bicubic5x5, 2, false),
            ("quadric5 raw", GridMethod::Quadric5x5, 2, false),
            ("fd raw", GridMethod::FiniteDifference, 1, false),
            ("bicubic5 smooth15", GridMethod::Bicubic5x5, 2, true),
            ("quadric5 smooth15", GridMethod::Quadric5x5, 2, true),
            ("quadric7 smooth15", GridMethod::Quadric5x5, 3, true),
        ] {
            let mut p = GridCurvatureParams {
                method,
                half_window: half,
                ..Default::default()
            };
            if !smooth {
                p.smoothing = None;
            }
            let f = curvature_range_image(&s.image, &p).unwrap();
            let (e1, e2, nan) = errors(&f, &s, &idx, c.size);
            eprintln!(
                "{} {mname}: n={} nan={nan} med k1 err {e1:.4} k2 err {e2:.4}",
                c.name,
                idx.len()
            );
            table.push((mname, e1.max(e2)));
        }
        let get = |n: &str| table.iter().find(|t| t.0 == n).map(|t| t.1).unwrap();
        let (raw, sm) = (get("bicubic5 raw"), get("bicubic5 smooth15"));
        assert!(
            sm * 3.0 < raw,
            "{}: smoothing {sm:.4} vs raw {raw:.4}, expected 3x better",
            c.name
        );
    }
}

/// The acceptance bound: bicubic 5x5 + 15 smoothing iterations (the paper's default
/// pipeline) gives median errors within 5% on every surface (measured: 0.2% to 1.9%; without
/// smoothing 7% to 27% and the plane's 0.5/size, so the smoothing is needed at this noise).
#[test]
fn principal_curvatures_within_5_percent_with_default_pipeline() {
    for c in cases() {
        let s = scan(&c, 11);
        let idx = interior(&s, 3);
        assert!(idx.len() > 500, "{}: {} interior pixels", c.name, idx.len());
        let f = curvature_range_image(&s.image, &GridCurvatureParams::default()).unwrap();
        let (e1, e2, nan) = errors(&f, &s, &idx, c.size);
        assert_eq!(nan, 0, "{}: no NaN in the interior", c.name);
        assert!(
            e1 < 0.05 && e2 < 0.05,
            "{}: median k1 err {e1:.4}, k2 err {e2:.4} (bound 0.05)",
            c.name
        );
    }
}

/// Raw estimators without smoothing on a noise-free scan: the fits are exact up to the
/// cubic/quartic terms of the surface over the window.
#[test]
fn noise_free_estimators_are_accurate() {
    for c in cases() {
        let params = AnalyticScanParams {
            width: 100,
            height: 100,
            sensor: SensorModel::Pinhole(PinholeIntrinsics {
                fx: 270.0,
                fy: 270.0,
                cx: 49.5,
                cy: 49.5,
            }),
            ..Default::default()
        };
        let s = scan_scene(
            &[ScenePatch {
                surface: c.surface,
                clip: c.clip,
                label: 1,
            }],
            &params,
        )
        .unwrap();
        let idx = interior(&s, 3);
        for (method, tol) in [
            (GridMethod::Bicubic5x5, 0.01),
            (GridMethod::Quadric5x5, 0.01),
            (GridMethod::FiniteDifference, 0.01),
        ] {
            let p = GridCurvatureParams {
                method,
                smoothing: None,
                ..Default::default()
            };
            let f = curvature_range_image(&s.image, &p).unwrap();
            let (e1, e2, _) = errors(&f, &s, &idx, c.size);
            assert!(
                e1 < tol && e2 < tol,
                "{} {method:?} noise-free: k1 err {e1:.5}, k2 err {e2:.5} (bound {tol})",
                c.name
            );
        }
    }
}

fn hk_accuracy(
    scan: &AnalyticScan,
    f: &CurvatureField,
    params: &HkParams,
    label: u32,
    want: HkClass,
) -> (f64, usize) {
    let img = &scan.image;
    let valid: Vec<bool> = (0..img.len())
        .map(|i| img.valid[i] && f.mean[i].is_finite())
        .collect();
    let m = classify_hk(&f.mean, &f.gaussian, &valid, img.width, img.height, params).unwrap();
    let labels = img.labels.as_ref().unwrap();
    let idx: Vec<usize> = interior(scan, 3)
        .into_iter()
        .filter(|&i| labels[i] == label)
        .collect();
    let ok = idx.iter().filter(|&&i| m.classes[i] == want).count();
    (ok as f64 / idx.len().max(1) as f64, idx.len())
}

/// HK classes on each analytic patch, >= 95% of interior pixels (thresholds for 0.1 m
/// objects: H 0.8/1.5 1/m, K 5/15 1/m^2).
#[test]
fn hk_map_labels_each_patch() {
    let params = HkParams {
        h_inner: 0.8,
        h_outer: 1.5,
        k_inner: 5.0,
        k_outer: 15.0,
        dilation_iterations: 10,
    };
    for c in cases() {
        let s = scan(&c, 5);
        let f = curvature_range_image(&s.image, &GridCurvatureParams::default()).unwrap();
        let (acc, n) = hk_accuracy(&s, &f, &params, 1, c.class);
        assert!(
            acc >= 0.95,
            "{}: {:.1}% of {n} interior pixels are {:?} (need 95%)",
            c.name,
            100.0 * acc,
            c.class
        );
    }
}

/// The demo scene (four patches in one 320x240 image, noise 0.3 mm = 0.1% of the sphere's
/// radius) with the default HK thresholds.
#[test]
fn hk_map_on_demo_scene() {
    let d = demo_scene(320, 240, 0.00028, 2).unwrap();
    let f = curvature_range_image(&d.scan.image, &GridCurvatureParams::default()).unwrap();
    for (label, want) in [
        (DEMO_LABEL_PLANE, HkClass::Flat),
        (DEMO_LABEL_SPHERE, HkClass::Peak),
        (DEMO_LABEL_CYLINDER, HkClass::Ridge),
        (DEMO_LABEL_SADDLE, HkClass::SaddleRidge),
    ] {
        let (acc, n) = hk_accuracy(&d.scan, &f, &HkParams::default(), label, want);
        eprintln!("demo label {label}: {:.2}% of {n}", 100.0 * acc);
        assert!(
            n > 300 && acc >= 0.95,
            "demo label {label}: {:.1}% of {n} interior pixels are {want:?} (need 95%)",
            100.0 * acc
        );
    }
}
