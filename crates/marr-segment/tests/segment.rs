//! Segmentation of simulated and real range images against ground truth.
#![allow(clippy::unwrap_used)]

use marr_geom::{Aabb, RangeImage, SensorModel};
use marr_segment::fit::quadric_parts;
use marr_segment::fit::SurfaceModel;
use marr_segment::grow::{estimate_tau, KnownShape};
use marr_segment::{segment_range_image, Partition, SegmentParams};
use marr_sim::analytic::{scan_scene, AnalyticScanParams, AnalyticSurface, ScenePatch};
use nalgebra::{Point3, Vector3};

/// Ground-truth regions recovered at `t` mutual overlap: a GT region with at least
/// `min_px` pixels counts when some segment covers >= t of it and lies >= t inside it.
fn correct_detections(
    gt: &[u32],
    part: &Partition,
    t: f64,
    min_px: usize,
) -> (usize, usize, Vec<(u32, u32)>) {
    use std::collections::HashMap;
    let mut gt_size: HashMap<u32, usize> = HashMap::new();
    let mut seg_size: HashMap<u32, usize> = HashMap::new();
    let mut inter: HashMap<(u32, u32), usize> = HashMap::new();
    for (g, s) in gt.iter().zip(&part.labels) {
        if *g != 0 {
            *gt_size.entry(*g).or_default() += 1;
        }
        if *s != 0 {
            *seg_size.entry(*s).or_default() += 1;
        }
        if *g != 0 && *s != 0 {
            *inter.entry((*g, *s)).or_default() += 1;
        }
    }
    let mut found = Vec::new();
    let mut total = 0;
    let mut ok = 0;
    let mut gts: Vec<_> = gt_size.iter().filter(|(_, &n)| n >= min_px).collect();
    gts.sort();
    for (&g, &ng) in gts {
        total += 1;
        for (&(gg, s), &n) in &inter {
            if gg == g && n as f64 >= t * ng as f64 && n as f64 >= t * seg_size[&s] as f64 {
                ok += 1;
                found.push((g, s));
                break;
            }
        }
    }
    (ok, total, found)
}

fn ortho(width: usize, height: usize, spacing: f64) -> SensorModel {
    SensorModel::Orthographic {
        x0: -(width as f64) * spacing / 2.0,
        y0: -(height as f64) * spacing / 2.0,
        dx: spacing,
        dy: spacing,
    }
}

/// A machined-part-like scene seen from above (orthographic, 1 mm pixels, ABW noise):
/// a floor, a roof-like pair of 20-degree tilted planes, a lying cylinder r = 20 mm and a
/// sphere r = 25 mm.
fn abw_scene(seed: u64, noise: f64) -> (marr_sim::analytic::AnalyticScan, Vec<ScenePatch>) {
    let z0 = 1.0;
    let tilt = 20f64.to_radians();
    let patches = vec![
        ScenePatch {
            surface: AnalyticSurface::Plane {
                point: Point3::new(0.0, 0.0, z0),
                normal: -Vector3::z(),
            },
            clip: None,
            label: 1,
        },
        ScenePatch {
            surface: AnalyticSurface::Plane {
                point: Point3::new(-0.04, -0.03, z0 - 0.03),
                normal: Vector3::new(-tilt.sin(), 0.0, -tilt.cos()),
            },
            clip: Some(Aabb {
                min: Point3::new(-0.08, -0.07, 0.0),
                max: Point3::new(-0.04, 0.0, 2.0),
            }),
            label: 2,
        },
        ScenePatch {
            surface: AnalyticSurface::Plane {
                point: Point3::new(-0.04, -0.03, z0 - 0.03),
                normal: Vector3::new(tilt.sin(), 0.0, -tilt.cos()),
            },
            clip: Some(Aabb {
                min: Point3::new(-0.04, -0.07, 0.0),
                max: Point3::new(0.0, 0.0, 2.0),
            }),
            label: 3,
        },
        ScenePatch {
            surface: AnalyticSurface::Cylinder {
                axis_point: Point3::new(0.0, 0.04, z0 - 0.02),
                axis: Vector3::x(),
                radius: 0.02,
            },
            clip: Some(Aabb {
                min: Point3::new(-0.07, 0.0, 0.0),
                max: Point3::new(0.07, 0.08, 2.0),
            }),
            label: 4,
        },
        ScenePatch {
            surface: AnalyticSurface::Sphere {
                center: Point3::new(0.045, -0.035, z0 - 0.01),
                radius: 0.025,
            },
            clip: None,
            label: 5,
        },
    ];
    let params = AnalyticScanParams {
        width: 160,
        height: 160,
        sensor: ortho(160, 160, 1e-3),
        noise_sigma_m: noise,
        seed,
        ..Default::default()
    };
    (scan_scene(&patches, &params).unwrap(), patches)
}

fn plane_normal(s: &SurfaceModel) -> Option<Vector3<f64>> {
    match s {
        SurfaceModel::Plane { normal, .. } => Some(*normal),
        _ => None,
    }
}

#[test]
fn abw_like_scene_regions_and_accuracy() {
    let (scan, patches) = abw_scene(11, 0.5e-3);
    let mut params = SegmentParams::with_tau(1.0e-3);
    if std::env::var("NOMERGE").is_ok() {
        params.merge_min_inlier_fraction = 2.0;
    }
    if std::env::var("NOBOUND").is_ok() {
        params.boundary_passes = 0;
    }
    let seg = segment_range_image(&scan.image, &params).unwrap();
    let gt = scan.image.labels.clone().unwrap();
    if std::env::var("HKDBG").is_ok() {
        let pre = marr_segment::preprocess::preprocess(&scan.image, &params.preprocess).unwrap();
        let f = marr_features::curvature::curvature_range_image(&pre.smoothed, &Default::default())
            .unwrap();
        for l in 1..=5u32 {
            let mut hs: Vec<f64> = (0..gt.len())
                .filter(|&i| gt[i] == l && f.mean[i].is_finite())
                .map(|i| f.mean[i].abs())
                .collect();
            hs.sort_by(f64::total_cmp);
            let mut ks: Vec<f64> = (0..gt.len())
                .filter(|&i| gt[i] == l && f.gaussian[i].is_finite())
                .map(|i| f.gaussian[i])
                .collect();
            ks.sort_by(f64::total_cmp);
            let q = |v: &Vec<f64>, x: f64| v[((v.len() - 1) as f64 * x) as usize];
            eprintln!(
                "label {l}: |H| q10 {:.1} q50 {:.1} q90 {:.1}; K q10 {:.0} q50 {:.0} q90 {:.0}",
                q(&hs, 0.1),
                q(&hs, 0.5),
                q(&hs, 0.9),
                q(&ks, 0.1),
                q(&ks, 0.5),
                q(&ks, 0.9)
            );
        }
    }
    let (ok, total, found) = correct_detections(&gt, &seg.partition, 0.8, 200);
    eprintln!("timings {:?}\ndiag {:?}", seg.timings, seg.diagnostics);
    for r in &seg.partition.regions {
        eprintln!(
            "region {} {} px {} rms {:.2e}",
            r.label,
            r.surface.kind(),
            r.pixels.len(),
            r.rms_residual_m
        );
    }
    eprintln!("found {found:?}");
    assert_eq!(
        ok, total,
        "correctly detected {ok}/{total} ground-truth regions at 80% overlap"
    );
    // Plane angles within 0.2 degrees.
    for (g, s) in &found {
        let truth = patches.iter().find(|p| p.label == *g).unwrap();
        if let AnalyticSurface::Plane { normal, .. } = truth.surface {
            let n =
                plane_normal(&seg.partition.region(*s).unwrap().surface).expect("plane expected");
            let ang = n
                .dot(&normal.normalize())
                .abs()
                .min(1.0)
                .acos()
                .to_degrees();
            assert!(ang < 0.2, "GT plane {g}: normal error {ang:.3} deg >= 0.2");
        }
    }
}

/// Cylinder radius from a fitted quadric: A's two non-zero eigenvalues should be equal
/// (lambda), the third ~0; radius^2 = (b^T A^+ b - c) / lambda.
fn cylinder_radius(s: &SurfaceModel) -> Option<f64> {
    let SurfaceModel::Quadric { coeffs } = s else {
        return None;
    };
    let (a, b, c) = quadric_parts(coeffs);
    let e = a.symmetric_eigen();
    let mut idx: Vec<usize> = (0..3).collect();
    idx.sort_by(|&i, &j| e.eigenvalues[i].abs().total_cmp(&e.eigenvalues[j].abs()));
    let lam = 0.5 * (e.eigenvalues[idx[1]] + e.eigenvalues[idx[2]]);
    let mut bp = 0.0;
    for &k in &idx[1..] {
        let v = e.eigenvectors.column(k);
        bp += v.dot(&b).powi(2) / e.eigenvalues[k];
    }
    Some(((bp - c) / lam).sqrt())
}

#[test]
fn abw_like_cylinder_radius_and_sphere() {
    let (scan, _) = abw_scene(5, 0.5e-3);
    let seg = segment_range_image(&scan.image, &SegmentParams::with_tau(1.0e-3)).unwrap();
    let gt = scan.image.labels.clone().unwrap();
    let (_, _, found) = correct_detections(&gt, &seg.partition, 0.8, 200);
    let (_, s) = found
        .iter()
        .find(|(g, _)| *g == 4)
        .expect("cylinder (GT 4) not detected");
    let r = cylinder_radius(&seg.partition.region(*s).unwrap().surface)
        .expect("cylinder must be a quadric");
    assert!(
        (r - 0.02).abs() < 0.2e-3,
        "cylinder radius {:.4} mm vs 20 mm (tolerance 0.2 mm)",
        r * 1e3
    );
}

fn single_plane(w: usize, h: usize, noise: f64) -> RangeImage {
    let patches = [ScenePatch {
        surface: AnalyticSurface::Plane {
            point: Point3::new(0.0, 0.0, 1.0),
            normal: Vector3::new(0.1, 0.2, -1.0),
        },
        clip: None,
        label: 1,
    }];
    let p = AnalyticScanParams {
        width: w,
        height: h,
        sensor: ortho(w, h, 1e-3),
        noise_sigma_m: noise,
        seed: 1,
        ..Default::default()
    };
    scan_scene(&patches, &p).unwrap().image
}

#[test]
fn robustness_no_panics() {
    let params = SegmentParams::with_tau(1e-3);
    // No valid pixel.
    let empty = RangeImage::new(32, 32, ortho(32, 32, 1e-3));
    let seg = segment_range_image(&empty, &params).unwrap();
    assert_eq!(seg.partition.regions.len(), 0, "empty image: no region");
    // 1 x 1 image and 0 x 0 image.
    let one = single_plane(1, 1, 0.0);
    assert_eq!(
        segment_range_image(&one, &params)
            .unwrap()
            .partition
            .regions
            .len(),
        0
    );
    let zero = RangeImage::new(0, 0, ortho(1, 1, 1e-3));
    assert_eq!(
        segment_range_image(&zero, &params)
            .unwrap()
            .partition
            .labels
            .len(),
        0
    );
    // A single plane: one region covering >= 95% of the pixels.
    let plane = single_plane(64, 64, 0.5e-3);
    let seg = segment_range_image(&plane, &params).unwrap();
    assert_eq!(
        seg.partition.regions.len(),
        1,
        "single plane: {} regions",
        seg.partition.regions.len()
    );
    assert!(
        seg.partition.labelled_count() as f64 >= 0.95 * 4096.0,
        "plane labelled {}",
        seg.partition.labelled_count()
    );
    // NaNs sprinkled in.
    let mut holes = plane.clone();
    // 5% of the pixels (pseudo-random) become NaN (a step-7 pattern would cut the grid by
    // diagonal lines, which 4-connectivity cannot cross).
    for i in (0..holes.points.len()).filter(|i| (i * 2654435761usize) % 97 < 5) {
        holes.points[i] = Point3::new(f64::NAN, f64::NAN, f64::NAN);
        holes.valid[i] = false;
    }
    let seg = segment_range_image(&holes, &params).unwrap();
    assert_eq!(
        seg.partition.regions.len(),
        1,
        "plane with NaN holes: one region"
    );
    // Valid flag set on a NaN point (inconsistent input) must not panic.
    let mut bad = plane.clone();
    bad.points[100] = Point3::new(f64::NAN, 0.0, 1.0);
    let _ = segment_range_image(&bad, &params);
    // Pure noise: depths uniformly random over 10 cm; few or no regions, nothing labelled badly.
    let mut noise = plane.clone();
    let mut x: u64 = 12345;
    for p in noise.points.iter_mut() {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        p.z = 1.0 + 0.1 * ((x >> 11) as f64 / (1u64 << 53) as f64);
    }
    let seg = segment_range_image(&noise, &params).unwrap();
    assert!(
        seg.partition.labelled_count() < 400,
        "pure noise labelled {} of 4096",
        seg.partition.labelled_count()
    );
    // Wrong buffer sizes: a typed error.
    let mut short = plane.clone();
    short.points.pop();
    assert!(segment_range_image(&short, &params).is_err());
    // Invalid parameters: typed errors.
    assert!(segment_range_image(
        &plane,
        &SegmentParams {
            tau_m: -1.0,
            ..params
        }
    )
    .is_err());
}

#[test]
fn tau_from_a_known_plane_and_sphere() {
    let plane = single_plane(100, 100, 0.5e-3);
    let est = estimate_tau(&plane, KnownShape::Plane).unwrap();
    // Ortho rays along z, plane tilted by ~12.6 deg: perpendicular sigma = 0.5 mm * cos.
    let sigma = 0.5e-3 * Vector3::new(0.1f64, 0.2, -1.0).normalize().z.abs();
    assert!(
        (est.tau_m / (1.96 * sigma) - 1.0).abs() < 0.08,
        "tau {:.3e} vs 1.96 sigma {:.3e}",
        est.tau_m,
        1.96 * sigma
    );
    let patches = [ScenePatch {
        surface: AnalyticSurface::Sphere {
            center: Point3::new(0.0, 0.0, 1.0),
            radius: 0.05,
        },
        clip: None,
        label: 1,
    }];
    let p = AnalyticScanParams {
        width: 80,
        height: 80,
        sensor: ortho(80, 80, 1e-3),
        noise_sigma_m: 0.5e-3,
        seed: 2,
        ..Default::default()
    };
    let img = scan_scene(&patches, &p).unwrap().image;
    let est = estimate_tau(&img, KnownShape::Sphere).unwrap();
    let r = est.sphere_radius_m.unwrap();
    assert!((r - 0.05).abs() < 0.1e-3, "sphere radius {r}");
    assert!(
        est.tau_m > 0.5e-3 && est.tau_m < 1.0e-3,
        "sphere tau {:.3e} (noise 0.5 mm along z, less along normals)",
        est.tau_m
    );
    // The right shape leaves uncorrelated residuals; the wrong one a smooth misfit
    // (measured: plane 0.00, sphere 0.00; the sphere fitted as a plane 0.99).
    assert!(
        est.neighbour_correlation.abs() < 0.2,
        "sphere as sphere: neighbour correlation {}",
        est.neighbour_correlation
    );
    let wrong = estimate_tau(&img, KnownShape::Plane).unwrap();
    assert!(
        wrong.neighbour_correlation > 0.9,
        "sphere as plane: neighbour correlation {}",
        wrong.neighbour_correlation
    );
    let flat = estimate_tau(&plane, KnownShape::Plane).unwrap();
    assert!(
        flat.neighbour_correlation.abs() < 0.2,
        "plane as plane: {}",
        flat.neighbour_correlation
    );
    assert!(estimate_tau(&RangeImage::new(4, 4, ortho(4, 4, 1e-3)), KnownShape::Plane).is_err());
}
