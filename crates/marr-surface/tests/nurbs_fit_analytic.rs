//! NURBS fitting to a tolerance on range images of known surfaces (issue 5 acceptance):
//! every sample within the tolerance of the fit (independently re-projected), and the fit
//! within tolerance (+ noise) of the TRUE surface at dense samples inside the trimmed domain.

use marr_geom::nurbs::{NurbsSurface, ParametricSurface};
use marr_geom::{Aabb, Isometry3, PinholeIntrinsics, Point3, RangeImage, SensorModel, Vector3};
use marr_sim::analytic::{scan_scene, AnalyticScanParams, AnalyticSurface, ScenePatch};
use marr_sim::bspline_parts::{fig8_coons_patch, CoonsPatchParams};
use marr_surface::nurbs_fit::{fit_nurbs, FitInput, NurbsFitParams, NurbsFitResult};

const W: usize = 100;
const H: usize = 80;

fn scan(surface: AnalyticSurface, clip: Option<Aabb>, noise: f64) -> RangeImage {
    let params = AnalyticScanParams {
        width: W,
        height: H,
        sensor: SensorModel::Pinhole(PinholeIntrinsics {
            fx: 120.0,
            fy: 120.0,
            cx: 49.5,
            cy: 39.5,
        }),
        world_from_sensor: Isometry3::identity(),
        noise_sigma_m: noise,
        seed: 7,
    };
    scan_scene(
        &[ScenePatch {
            surface,
            clip,
            label: 1,
        }],
        &params,
    )
    .expect("scan")
    .image
}

fn big_box(zmin: f64, zmax: f64) -> Aabb {
    Aabb {
        min: Point3::new(-10.0, -10.0, zmin),
        max: Point3::new(10.0, 10.0, zmax),
    }
}

/// Distance from a point to the analytic surface (first-order for graphs, exact otherwise).
fn true_distance(s: &AnalyticSurface, p: &Point3<f64>) -> f64 {
    match *s {
        AnalyticSurface::Sphere { center, radius } => ((p - center).norm() - radius).abs(),
        AnalyticSurface::Cylinder {
            axis_point,
            axis,
            radius,
        } => {
            let a = axis.normalize();
            let w = p - axis_point;
            ((w - a * a.dot(&w)).norm() - radius).abs()
        }
        AnalyticSurface::Saddle { center, k1, k2 }
        | AnalyticSurface::Paraboloid { center, k1, k2 } => {
            let (x, y) = (p.x - center.x, p.y - center.y);
            let f = center.z + 0.5 * (k1 * x * x + k2 * y * y);
            let g = Vector3::new(k1 * x, k2 * y, -1.0);
            (p.z - f).abs() / g.norm()
        }
        AnalyticSurface::Plane { point, normal } => (p - point).dot(&normal.normalize()).abs(),
    }
}

/// Every sample's distance to the fitted surface, re-projected from its initial grid
/// parameter and from the fit's final one (the smaller is an upper bound of the true
/// distance).
fn check_samples(fit: &NurbsFitResult, tol: f64, what: &str) {
    let (u0, u1, v0, v1) = fit.params.iter().fold(
        (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ),
        |a, p| (a.0.min(p[0]), a.1.max(p[0]), a.2.min(p[1]), a.3.max(p[1])),
    );
    assert!(
        u0 >= 0.0 && u1 <= 1.0 && v0 >= 0.0 && v1 <= 1.0,
        "{what}: params in [0,1]"
    );
    let mut worst: f64 = 0.0;
    for (k, p) in fit.points.iter().enumerate() {
        let a = fit.surface.closest_point(p, fit.params[k]).distance;
        worst = worst.max(a);
        assert!(
            a <= tol * (1.0 + 1e-9),
            "{what}: sample {k} at {p:?} is {a:.3e} m from the fit, tolerance {tol:.1e}"
        );
    }
    eprintln!("{what}: worst re-projected sample distance {worst:.3e} m");
}

fn check_truth(
    fit: &NurbsFitResult,
    truth: &dyn Fn(&Point3<f64>) -> f64,
    bound: f64,
    what: &str,
) -> usize {
    let n = 80;
    let mut inside = 0;
    let mut worst: f64 = 0.0;
    for i in 0..=n {
        for j in 0..=n {
            let (u, v) = (i as f64 / n as f64, j as f64 / n as f64);
            if let Some(t) = &fit.trim {
                if !t.contains(u, v) {
                    continue;
                }
            }
            inside += 1;
            let p = fit.surface.eval(u, v);
            let d = truth(&p);
            worst = worst.max(d);
            assert!(
                d <= bound,
                "{what}: fit at (u, v) = ({u:.3}, {v:.3}) is {d:.3e} m from the true surface, bound {bound:.1e}"
            );
        }
    }
    eprintln!(
        "{what}: controls {:?} (initial {:?}, HK patches {:?}), iterations {}, knots +{:?}, eq8 moves {}, \
         max {:.3e} rms {:.3e}, worst truth distance {worst:.3e} over {inside} samples",
        [fit.surface.count_u(), fit.surface.count_v()],
        fit.initial_controls,
        fit.hk_patches,
        fit.iterations,
        fit.knots_inserted,
        fit.modified_controls,
        fit.max_error_m,
        fit.rms_error_m
    );
    inside
}

fn params(tol: f64) -> NurbsFitParams {
    NurbsFitParams {
        tolerance_m: tol,
        ..Default::default()
    }
}

#[test]
fn sphere_cap_with_hole_meets_tolerance() {
    let sphere = AnalyticSurface::Sphere {
        center: Point3::new(0.0, 0.0, 1.0),
        radius: 0.3,
    };
    let img = scan(sphere, Some(big_box(0.0, 0.78)), 0.0);
    // A hole: a disc of 6 pixels radius around pixel (40, 45) removed from the region.
    let mask: Vec<bool> = (0..W * H)
        .map(|i| {
            let (r, c) = ((i / W) as f64, (i % W) as f64);
            (r - 40.0).powi(2) + (c - 45.0).powi(2) > 36.0
        })
        .collect();
    let tol = 2e-4;
    let fit = fit_nurbs(
        &FitInput::RangeImage {
            image: &img,
            mask: Some(&mask),
        },
        &params(tol),
    )
    .expect("fit");
    assert!(
        fit.converged,
        "sphere: not converged, max error {:.3e}",
        fit.max_error_m
    );
    assert!(
        fit.max_error_m <= tol,
        "sphere max error {:.3e} > {tol:.1e}",
        fit.max_error_m
    );
    let valid = (0..W * H).filter(|&i| img.valid[i] && mask[i]).count();
    assert_eq!(
        fit.points.len(),
        valid,
        "every valid masked pixel is a sample"
    );
    check_samples(&fit, tol, "sphere");
    let trim = fit.trim.as_ref().expect("a trim");
    assert_eq!(trim.holes.len(), 1, "sphere: the masked disc is one hole");
    // The hole centre (col 45, row 40) in (u, v) of the valid bounding box.
    let (c0, c1, r0, r1) = bbox(&img, &mask);
    let hu = (45.0 - c0) / (c1 - c0);
    let hv = (40.0 - r0) / (r1 - r0);
    assert!(
        !trim.contains(hu, hv),
        "hole centre ({hu:.3}, {hv:.3}) is trimmed away"
    );
    let inside = check_truth(&fit, &|p| true_distance(&sphere, p), tol, "sphere");
    assert!(
        inside > 2500,
        "sphere: {inside} dense samples inside the trim"
    );
}

fn bbox(img: &RangeImage, mask: &[bool]) -> (f64, f64, f64, f64) {
    let mut b = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for i in (0..W * H).filter(|&i| img.valid[i] && mask[i]) {
        let (r, c) = ((i / W) as f64, (i % W) as f64);
        b = (b.0.min(c), b.1.max(c), b.2.min(r), b.3.max(r));
    }
    b
}

#[test]
fn saddle_meets_tolerance() {
    let saddle = AnalyticSurface::Saddle {
        center: Point3::new(0.0, 0.0, 1.0),
        k1: 2.0,
        k2: -2.0,
    };
    let img = scan(saddle, None, 0.0);
    assert_eq!(img.valid_count(), W * H, "saddle fills the image");
    let tol = 1e-4;
    let fit = fit_nurbs(
        &FitInput::RangeImage {
            image: &img,
            mask: None,
        },
        &params(tol),
    )
    .expect("fit");
    assert!(
        fit.converged && fit.max_error_m <= tol,
        "saddle max {:.3e}",
        fit.max_error_m
    );
    check_samples(&fit, tol, "saddle");
    let t = fit.trim.as_ref().expect("trim");
    assert!(
        t.holes.is_empty() && (t.area() - 1.0).abs() < 5e-3,
        "full rectangle trim, area {}",
        t.area()
    );
    check_truth(&fit, &|p| true_distance(&saddle, p), tol, "saddle");
}

#[test]
fn cylinder_meets_tolerance() {
    let cyl = AnalyticSurface::Cylinder {
        axis_point: Point3::new(0.0, 0.0, 1.2),
        axis: Vector3::y(),
        radius: 0.3,
    };
    let clip = Aabb {
        min: Point3::new(-0.2, -10.0, 0.0),
        max: Point3::new(0.2, 10.0, 10.0),
    };
    let img = scan(cyl, Some(clip), 0.0);
    let tol = 2e-4;
    let fit = fit_nurbs(
        &FitInput::RangeImage {
            image: &img,
            mask: None,
        },
        &params(tol),
    )
    .expect("fit");
    assert!(
        fit.converged && fit.max_error_m <= tol,
        "cylinder max {:.3e}",
        fit.max_error_m
    );
    check_samples(&fit, tol, "cylinder");
    check_truth(&fit, &|p| true_distance(&cyl, p), tol, "cylinder");
}

#[test]
fn noisy_paraboloid_meets_tolerance_and_truth_within_noise() {
    let par = AnalyticSurface::Paraboloid {
        center: Point3::new(0.0, 0.0, 1.0),
        k1: 1.5,
        k2: 0.8,
    };
    let sigma = 1e-4;
    let img = scan(par, None, sigma);
    let tol = 6e-4;
    let fit = fit_nurbs(
        &FitInput::RangeImage {
            image: &img,
            mask: None,
        },
        &params(tol),
    )
    .expect("fit");
    assert!(
        fit.converged && fit.max_error_m <= tol,
        "paraboloid max {:.3e}",
        fit.max_error_m
    );
    check_samples(&fit, tol, "paraboloid");
    // Least squares averages the noise: the fit is far closer to the truth than the noise.
    check_truth(&fit, &|p| true_distance(&par, p), 3.0 * sigma, "paraboloid");
}

#[test]
fn tolerance_below_noise_is_reported_not_converged() {
    let par = AnalyticSurface::Paraboloid {
        center: Point3::new(0.0, 0.0, 1.0),
        k1: 1.5,
        k2: 0.8,
    };
    let img = scan(par, None, 1e-3);
    let p = NurbsFitParams {
        tolerance_m: 1e-4,
        max_iterations: 3,
        ..Default::default()
    };
    let fit = fit_nurbs(
        &FitInput::RangeImage {
            image: &img,
            mask: None,
        },
        &p,
    )
    .expect("fit");
    assert!(!fit.converged, "1 mm noise cannot be fitted to 0.1 mm");
    assert!(
        fit.max_error_m > 1e-4,
        "reported max error {:.3e}",
        fit.max_error_m
    );
    assert_eq!(fit.history.len(), fit.iterations + 1);
}

/// An orthographic range image sampling the Fig. 8 Coons patch exactly at a pixel grid of
/// parameters; returns it and the true surface.
fn coons_image(n: usize) -> (RangeImage, NurbsSurface) {
    let model = fig8_coons_patch(&CoonsPatchParams::default()).expect("coons");
    let s = model.patches[0].clone();
    let pts: Vec<Point3<f64>> = (0..n * n)
        .map(|i| {
            let (r, c) = (i / n, i % n);
            s.eval(c as f64 / (n - 1) as f64, r as f64 / (n - 1) as f64)
        })
        .collect();
    let size = CoonsPatchParams::default().size;
    let d = size / (n - 1) as f64;
    let img = RangeImage::from_points(
        n,
        n,
        pts,
        SensorModel::Orthographic {
            x0: 0.0,
            y0: 0.0,
            dx: d,
            dy: d,
        },
    )
    .expect("image");
    (img, s)
}

#[test]
fn bspline_coons_patch_meets_tolerance() {
    let (img, truth) = coons_image(70);
    let tol = 5e-5;
    let fit = fit_nurbs(
        &FitInput::RangeImage {
            image: &img,
            mask: None,
        },
        &params(tol),
    )
    .expect("fit");
    assert!(
        fit.converged && fit.max_error_m <= tol,
        "coons max {:.3e}",
        fit.max_error_m
    );
    assert!(
        fit.hk_patches[0] >= 2 && fit.hk_patches[1] >= 2,
        "peak/saddle/pit patches {:?}",
        fit.hk_patches
    );
    check_samples(&fit, tol, "coons");
    let size = CoonsPatchParams::default().size;
    check_truth(
        &fit,
        &|p| truth.closest_point(p, [p.x / size, p.y / size]).distance,
        tol,
        "coons",
    );
}

#[test]
fn cloud_of_coons_patch_meets_tolerance() {
    // The same surface as an unorganised cloud (rotated, shuffled): base-plane parameters.
    let (img, truth) = coons_image(60);
    let rot = Isometry3::rotation(Vector3::new(0.3, -0.2, 0.5));
    let mut pts: Vec<Point3<f64>> = img.points.iter().map(|p| rot * p).collect();
    let n = pts.len();
    for i in 0..n {
        pts.swap(i, (i * 7919 + 13) % n);
    }
    let tol = 1e-4;
    let fit = fit_nurbs(&FitInput::Cloud(&pts), &params(tol)).expect("fit");
    assert!(
        fit.converged && fit.max_error_m <= tol,
        "coons cloud max {:.3e}",
        fit.max_error_m
    );
    check_samples(&fit, tol, "coons cloud");
    let inv = rot.inverse();
    let size = CoonsPatchParams::default().size;
    // The cloud's trim is traced at raster-cell resolution, so a sliver of the trimmed
    // domain may lie beyond the true patch's edge, where no truth exists: samples whose true
    // foot point is on the patch boundary are skipped (and counted).
    let skipped = std::cell::Cell::new(0usize);
    let inside = check_truth(
        &fit,
        &|p| {
            let q = inv * p;
            let cp = truth.closest_point(&q, [q.x / size, q.y / size]);
            let on_edge = [cp.u, cp.v].iter().any(|t| *t <= 0.0 || *t >= 1.0);
            if on_edge {
                skipped.set(skipped.get() + 1);
                0.0
            } else {
                cp.distance
            }
        },
        tol,
        "coons cloud",
    );
    assert!(
        skipped.get() * 100 <= inside * 3,
        "coons cloud: {} of {inside} dense samples lie beyond the true patch",
        skipped.get()
    );
}

#[test]
fn bad_inputs_are_errors() {
    let img = RangeImage::new(10, 10, SensorModel::Pinhole(PinholeIntrinsics::PRIMESENSE));
    assert!(fit_nurbs(
        &FitInput::RangeImage {
            image: &img,
            mask: None
        },
        &params(1e-3)
    )
    .is_err());
    let line: Vec<Point3<f64>> = (0..50).map(|i| Point3::new(i as f64, 0.0, 0.0)).collect();
    assert!(
        fit_nurbs(&FitInput::Cloud(&line), &params(1e-3)).is_err(),
        "collinear cloud"
    );
    let nan = vec![Point3::new(f64::NAN, 0.0, 0.0); 40];
    assert!(
        fit_nurbs(&FitInput::Cloud(&nan), &params(1e-3)).is_err(),
        "NaN cloud"
    );
    let p = NurbsFitParams {
        tolerance_m: -1.0,
        ..Default::default()
    };
    assert!(
        fit_nurbs(&FitInput::Cloud(&line), &p).is_err(),
        "negative tolerance"
    );
}

/// A tolerance (1 mm) under the largest excursions of 0.5 mm noise (about 4 sigma over
/// 8,000 samples): with the noise test the fit stops where the residuals are the noise,
/// reports `noise_limited`, and stays close to the true surface; the seed's plain rule
/// (`noise_test_sigmas: None`) refines into the noise and lands farther from it.
#[test]
fn noise_limited_fit_follows_the_shape_not_the_noise() {
    let par = AnalyticSurface::Paraboloid {
        center: Point3::new(0.0, 0.0, 1.0),
        k1: 1.5,
        k2: 0.8,
    };
    let sigma = 5e-4;
    let img = scan(par, None, sigma);
    let tol = 1e-3;
    let input = FitInput::RangeImage {
        image: &img,
        mask: None,
    };
    let tested = fit_nurbs(&input, &params(tol)).expect("fit");
    let plain = fit_nurbs(
        &input,
        &NurbsFitParams {
            noise_test_sigmas: None,
            ..params(tol)
        },
    )
    .expect("fit");
    let truth_rms = |fit: &NurbsFitResult| {
        let n = 60;
        let mut ss = 0.0;
        for i in 0..=n {
            for j in 0..=n {
                let p = fit.surface.eval(i as f64 / n as f64, j as f64 / n as f64);
                ss += true_distance(&par, &p).powi(2);
            }
        }
        (ss / ((n + 1) * (n + 1)) as f64).sqrt()
    };
    let (t_rms, p_rms) = (truth_rms(&tested), truth_rms(&plain));
    let controls = |f: &NurbsFitResult| [f.surface.count_u(), f.surface.count_v()];
    eprintln!(
        "noise test: sigma {:.4} mm, controls {:?}, max {:.3} mm, truth RMS {:.4} mm, limited {}; \
         plain: controls {:?}, max {:.3} mm, truth RMS {:.4} mm",
        tested.noise_sigma_m * 1e3,
        controls(&tested),
        tested.max_error_m * 1e3,
        t_rms * 1e3,
        tested.noise_limited,
        controls(&plain),
        plain.max_error_m * 1e3,
        p_rms * 1e3
    );
    assert!(
        (tested.noise_sigma_m - sigma).abs() < 0.15 * sigma,
        "measured noise {:.4} mm, true 0.5 mm (15 %)",
        tested.noise_sigma_m * 1e3
    );
    assert!(
        !tested.converged && tested.noise_limited,
        "1 mm tolerance under 0.5 mm noise: not converged, noise-limited"
    );
    assert!(!plain.noise_limited, "the plain rule never reports noise");
    // Measured: 8 x 9 controls, truth RMS 0.070 mm; plain 63 x 50, 0.252 mm.
    assert!(
        controls(&tested).iter().all(|&c| c <= 16),
        "noise-tested control mesh {:?}, at most 16 per direction",
        controls(&tested)
    );
    assert!(
        t_rms < 0.2 * sigma && t_rms < 0.5 * p_rms,
        "truth RMS {:.4} mm with the noise test: under 0.1 mm and half the plain rule's {:.4}",
        t_rms * 1e3,
        p_rms * 1e3
    );
}

/// The same noisy paraboloid as an unorganised cloud: its noise is measured by local
/// quadric fits (no pixel grid), so the fit is again noise-limited instead of following
/// the noise.
#[test]
fn noisy_cloud_is_noise_limited_too() {
    let par = AnalyticSurface::Paraboloid {
        center: Point3::new(0.0, 0.0, 1.0),
        k1: 1.5,
        k2: 0.8,
    };
    let img = scan(par, None, 5e-4);
    let cloud: Vec<Point3<f64>> = (0..img.points.len())
        .filter(|&i| img.valid[i])
        .map(|i| img.points[i])
        .collect();
    // The noise is along the rays; the cloud's is measured along the normals: 0.5 mm times
    // the median cosine between ray and normal.
    let mut cos: Vec<f64> = cloud
        .iter()
        .map(|p| {
            let g = Vector3::new(1.5 * p.x, 0.8 * p.y, -1.0).normalize();
            g.dot(&p.coords.normalize()).abs()
        })
        .collect();
    cos.sort_by(f64::total_cmp);
    let sigma_n = 5e-4 * cos[cos.len() / 2];
    let fit = fit_nurbs(
        &FitInput::Cloud(&cloud),
        &NurbsFitParams {
            trim: false,
            ..params(1e-3)
        },
    )
    .expect("fit");
    eprintln!(
        "cloud: sigma {:.4} mm (normal {:.4}), controls {}x{}, max {:.3} mm, limited {}",
        fit.noise_sigma_m * 1e3,
        sigma_n * 1e3,
        fit.surface.count_u(),
        fit.surface.count_v(),
        fit.max_error_m * 1e3,
        fit.noise_limited
    );
    assert!(
        (fit.noise_sigma_m - sigma_n).abs() < 0.15 * sigma_n,
        "cloud noise {:.4} mm, {:.4} mm along the normals (15 %)",
        fit.noise_sigma_m * 1e3,
        sigma_n * 1e3
    );
    assert!(!fit.converged && fit.noise_limited, "noise-limited");
    assert!(
        fit.surface.count_u() <= 16 && fit.surface.count_v() <= 16,
        "a small control mesh"
    );
}
