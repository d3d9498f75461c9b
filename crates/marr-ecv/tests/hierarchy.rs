//! The hierarchy against the simulator's exact ground truth (fixed seeds): texlets on known
//! planes, the Monte Carlo covariance against analytic propagation, surflings on planes,
//! co-colority at a colour boundary, curvatures of spheres and cylinders.

#![allow(clippy::unwrap_used)]

use marr_ecv::{build_hierarchy, EcvLevel, EcvParams, TexletParams};
use marr_geom::{Point3, Vector3};
use marr_sim::analytic::{
    scan_scene, AnalyticScan, AnalyticScanParams, AnalyticSurface, ScenePatch,
};
use marr_sim::appearance::{colorize_scan, SurfaceAppearance, Texture};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn scan(patches: &[ScenePatch], sigma: f64, seed: u64) -> AnalyticScan {
    scan_scene(
        patches,
        &AnalyticScanParams {
            noise_sigma_m: sigma,
            seed,
            ..Default::default()
        },
    )
    .unwrap()
}

fn plane(point: Point3<f64>, normal: Vector3<f64>, label: u32) -> ScenePatch {
    ScenePatch {
        surface: AnalyticSurface::Plane { point, normal },
        clip: None,
        label,
    }
}

/// Kinect v1 axial noise at depth z (Khoshelham and Elberink 2012).
fn kinect_sigma(z: f64) -> f64 {
    1.425e-3 * z * z
}

#[test]
fn texlets_on_a_tilted_plane_lie_on_it_and_face_the_sensor() {
    // A plane 1.5 m away, tilted 30 degrees, Kinect noise at 1.5 m (3.2 mm), seed 1.
    let n = Vector3::new(0.5, 0.0, -(0.75f64).sqrt());
    let mut s = scan(
        &[plane(Point3::new(0.0, 0.0, 1.5), n, 1)],
        kinect_sigma(1.5),
        1,
    );
    colorize_scan(
        &mut s,
        &[SurfaceAppearance {
            label: 1,
            albedo: [180, 120, 60],
            texture: Texture::Uniform,
        }],
        [0, 0, 0, 255],
    );
    let h = build_hierarchy(&s.image, &EcvParams::default(), EcvLevel::Texlets).unwrap();
    let t = &h.texlets.texlets;
    assert!(
        t.len() > 3000,
        "a plane filling the view: {} texlets",
        t.len()
    );
    let ang: Vec<f64> = t
        .iter()
        .map(|t| t.normal.dot(&n).clamp(-1.0, 1.0).acos().to_degrees())
        .collect();
    let dist: Vec<f64> = t
        .iter()
        .map(|t| (t.position - Point3::new(0.0, 0.0, 1.5)).dot(&n).abs())
        .collect();
    let (ma, md) = (median(ang.clone()), median(dist.clone()));
    eprintln!(
        "tilted plane: {} texlets, median normal error {ma:.2} deg, median distance {:.2} mm",
        t.len(),
        md * 1e3
    );
    // Noise 3.2 mm over ~100 points on a 22 mm patch: normal sd ~ 3.2/sqrt(100)/(6.5 mm) ~ 2.8 deg.
    assert!(
        ma < 4.0,
        "median normal error {ma} deg (noise 3.2 mm, patch radius 6 px)"
    );
    assert!(
        md < 1.0e-3,
        "median distance to the plane {md} m (noise 3.2 mm / sqrt(~100))"
    );
    assert!(
        t.iter().all(|t| t.normal.dot(&t.position.coords) < 0.0),
        "every normal faces the sensor"
    );
    // Appearance: the uniform albedo, and all of it in one HSV bin per channel.
    let a = t[t.len() / 2].appearance.unwrap();
    assert_eq!(a.mean_rgb, [180.0, 120.0, 60.0]);
    assert_eq!(a.hue[0], 1.0, "hue 30 degrees is in bin 0 (0-72)");
    // The neighbour distance over the texlet size, which the default m = 4 must exceed
    // (module docs of `texlet`): measured ~3.5 on a fronto-parallel plane.
    let pairs = h.texlets.neighbor_pairs();
    let ratio = median(
        pairs
            .iter()
            .map(|&(i, j)| {
                (t[i].position - t[j].position).norm() / (0.5 * (t[i].size_m + t[j].size_m))
            })
            .collect(),
    );
    eprintln!("neighbour distance / mean size: {ratio:.2}");
    assert!(ratio > 2.5 && ratio < 4.0, "ratio {ratio}");
}

#[test]
fn monte_carlo_covariance_matches_analytic_propagation_on_a_plane() {
    // Fronto-parallel plane at 1 m, noise-free data; the model's noise is along the rays
    // (nearly z here). For n points with noise sigma along z: var(z_centroid) = sigma^2 / n,
    // var(n_x) = sigma^2 / sum (x - x_mean)^2 (least-squares slope).
    // The first-order formulas hold while the noise is small against the patch's spread
    // (5.7 mm here): at Kinect noise (1.4 mm at 1 m, ratio 0.25) PCA's second-order terms add
    // 13 % to var(n_x) (measured: 6.11e-4 against 5.50e-4, the same with nalgebra's
    // eigen-solver), so the check uses a tenth of the Kinect coefficient (ratio 0.025).
    let s = scan(
        &[plane(Point3::new(0.0, 0.0, 1.0), -Vector3::z(), 1)],
        0.0,
        1,
    );
    let params = EcvParams {
        texlets: TexletParams {
            monte_carlo_samples: 2000,
            noise: marr_ecv::KinectNoise {
                quadratic_per_m: 1.425e-4,
                min_sigma_m: 1e-5,
                ..Default::default()
            },
            ..Default::default()
        },
        ..Default::default()
    };
    let h = build_hierarchy(&s.image, &params, EcvLevel::Texlets).unwrap();
    let t = &h.texlets;
    // The texlet nearest the image centre.
    let c = t
        .texlets
        .iter()
        .min_by(|a, b| {
            (a.position.x.hypot(a.position.y)).total_cmp(&b.position.x.hypot(b.position.y))
        })
        .unwrap();
    let sigma = params.texlets.noise.sigma_m(1.0, 0.0);
    let n = c.inliers as f64;
    // Points of the patch: pixel offsets within 6 px at 1/525 m per px.
    let mut sxx = 0.0;
    for dy in -6i32..=6 {
        for dx in -6i32..=6 {
            if dx * dx + dy * dy <= 36 {
                sxx += (f64::from(dx) / 525.0).powi(2);
            }
        }
    }
    let var_z = sigma * sigma / n;
    let var_nx = sigma * sigma / sxx;
    let (mz, mnx) = (c.covariance[(2, 2)], c.covariance[(3, 3)]);
    eprintln!("MC var z {mz:.3e} vs {var_z:.3e}; var nx {mnx:.3e} vs {var_nx:.3e}");
    // 2000 samples: the sampling error of a variance is sqrt(2/2000) = 3 %; allow 10 %.
    assert!(
        (mz / var_z - 1.0).abs() < 0.1,
        "var z {mz} vs analytic {var_z}"
    );
    assert!(
        (mnx / var_nx - 1.0).abs() < 0.1,
        "var nx {mnx} vs analytic {var_nx}"
    );
    assert!(
        c.confidence > 0.99,
        "a full patch on a plane: confidence {}",
        c.confidence
    );
}

#[test]
fn surflings_on_a_plane_are_rectangles_in_it_of_five_to_ten_texlets() {
    let n = Vector3::new(0.2, -0.3, -1.0).normalize();
    let p0 = Point3::new(0.0, 0.0, 1.2);
    let s = scan(&[plane(p0, n, 1)], kinect_sigma(1.2), 2);
    let h = build_hierarchy(&s.image, &EcvParams::default(), EcvLevel::Surfaces).unwrap();
    let sl = &h.surflings.as_ref().unwrap().surflings;
    assert!(!sl.is_empty());
    let assigned: usize = sl.iter().map(|s| s.texlets.len()).sum();
    let mean = assigned as f64 / sl.len() as f64;
    eprintln!(
        "plane: {} texlets, {} surflings of {mean:.1} texlets, {} unassigned",
        h.texlets.texlets.len(),
        sl.len(),
        h.surflings.as_ref().unwrap().unassigned_texlets
    );
    assert!(
        (5.0..=10.0).contains(&mean),
        "mean texlets per surfling {mean}"
    );
    assert!(
        assigned as f64 > 0.95 * h.texlets.texlets.len() as f64,
        "texlets grouped: {assigned}"
    );
    let ang = median(
        sl.iter()
            .map(|s| s.normal.dot(&n).clamp(-1.0, 1.0).acos().to_degrees())
            .collect(),
    );
    let off = median(sl.iter().map(|s| (s.position - p0).dot(&n).abs()).collect());
    eprintln!(
        "surfling normal error {ang:.2} deg, distance {:.2} mm",
        off * 1e3
    );
    assert!(ang < 1.5, "surfling normal error {ang} deg");
    assert!(off < 1e-3, "surfling position off the plane by {off} m");
    for s in sl {
        assert!(s.size_m[0] >= s.size_m[1]);
        assert!(s.x_axis.dot(&s.normal).abs() < 1e-9 && s.y_axis.dot(&s.normal).abs() < 1e-9);
        assert!(
            (s.x_axis.cross(&s.y_axis) - s.normal.into_inner()).norm() < 1e-9,
            "right-handed"
        );
        // A surfling of ~7 texlets 23 mm apart spans about 2.6 spacings: 4 sqrt(E) ~ 60 mm.
        assert!(
            s.size_m[0] > 0.02 && s.size_m[0] < 0.2,
            "l_X {}",
            s.size_m[0]
        );
        for &t in &s.texlets {
            assert_eq!(
                h.texlets.texlets[t].surfling,
                Some(sl.iter().position(|x| std::ptr::eq(x, s)).unwrap())
            );
        }
    }
    let surf = &h.surfaces.as_ref().unwrap().surfaces;
    assert_eq!(surf.len(), 1, "one plane, one surface");
    let cu = surf[0].curvature.unwrap();
    assert!(
        cu.k1.abs() < 0.05 && cu.k2.abs() < 0.05,
        "plane curvature {cu:?}"
    );
    assert!(
        !surf[0].boundary_surflings.is_empty(),
        "the image border bounds the plane"
    );
    for &b in &surf[0].boundary_surflings {
        let s = &sl[b];
        let d = s.boundary_normal.expect("boundary normal");
        assert!(d.dot(&s.normal).abs() < 1e-9, "in the surfling plane");
        // Points out of the surface: away from the surface's centre.
        assert!(
            d.dot(&(s.position - surf[0].centroid)) > 0.0,
            "boundary normal points out"
        );
    }
}

#[test]
fn co_colority_keeps_surflings_on_one_side_of_a_colour_boundary() {
    // One plane, two colours split at x = 0 (labels from two clipped halves).
    let n = -Vector3::z();
    let half = |x0: f64, x1: f64, label: u32| ScenePatch {
        surface: AnalyticSurface::Plane {
            point: Point3::new(0.0, 0.0, 1.0),
            normal: n,
        },
        clip: Some(marr_geom::Aabb {
            min: Point3::new(x0, -10.0, 0.0),
            max: Point3::new(x1, 10.0, 10.0),
        }),
        label,
    };
    let mut s = scan(
        &[half(-10.0, 0.0, 1), half(0.0, 10.0, 2)],
        kinect_sigma(1.0),
        3,
    );
    colorize_scan(
        &mut s,
        &[
            SurfaceAppearance {
                label: 1,
                albedo: [200, 40, 40],
                texture: Texture::Uniform,
            },
            SurfaceAppearance {
                label: 2,
                albedo: [40, 40, 200],
                texture: Texture::Uniform,
            },
        ],
        [0, 0, 0, 255],
    );
    let labels = s.image.labels.clone().unwrap();
    let h = build_hierarchy(&s.image, &EcvParams::default(), EcvLevel::Surfaces).unwrap();
    let sl = &h.surflings.as_ref().unwrap().surflings;
    let label_of = |t: usize| {
        let p = h.texlets.texlets2d[h.texlets.texlets[t].texlet2d].pixel;
        labels[s.image.index(p[1].round() as usize, p[0].round() as usize)]
    };
    let mixed = sl
        .iter()
        .filter(|s| {
            let l0 = label_of(s.texlets[0]);
            s.texlets.iter().any(|&t| label_of(t) != l0)
        })
        .count();
    assert_eq!(mixed, 0, "surflings straddling the colour boundary");
    // Colour is not used for surfaces: both halves are one plane, one surface.
    assert_eq!(h.surfaces.as_ref().unwrap().surfaces.len(), 1);
    // The texture test puts the boundary column's patches in the edge domain.
    assert!(
        h.texlets.rejections.edge_like > 20,
        "edge-like cells {}",
        h.texlets.rejections.edge_like
    );
}

fn curvature_case(surface: AnalyticSurface, k1: f64, k2: f64, what: &str) {
    let s = scan(
        &[ScenePatch {
            surface,
            clip: None,
            label: 1,
        }],
        kinect_sigma(1.0),
        4,
    );
    let h = build_hierarchy(&s.image, &EcvParams::default(), EcvLevel::Surfaces).unwrap();
    let surf = &h.surfaces.as_ref().unwrap().surfaces;
    let big = surf.iter().max_by_key(|s| s.texlet_count).unwrap();
    let cu = big.curvature.unwrap();
    eprintln!(
        "{what}: {} surfaces, largest {} texlets, k1 {:.3} (truth {k1:.3}), k2 {:.3} (truth {k2:.3}) 1/m",
        surf.len(),
        big.texlet_count,
        cu.k1,
        cu.k2
    );
    let tol = 0.1 * k1.abs().max(k2.abs());
    assert!(
        (cu.k1 - k1).abs() < tol,
        "{what}: k1 {} vs {k1} (10 %)",
        cu.k1
    );
    assert!(
        (cu.k2 - k2).abs() < tol,
        "{what}: k2 {} vs {k2} (10 %)",
        cu.k2
    );
}

#[test]
fn surface_curvature_of_a_sphere_within_ten_percent() {
    curvature_case(
        AnalyticSurface::Sphere {
            center: Point3::new(0.0, 0.0, 1.2),
            radius: 0.25,
        },
        4.0,
        4.0,
        "sphere r = 0.25 m",
    );
}

#[test]
fn surface_curvature_of_a_cylinder_within_ten_percent() {
    curvature_case(
        AnalyticSurface::Cylinder {
            axis_point: Point3::new(0.0, 0.0, 1.2),
            axis: Vector3::new(0.1, 1.0, 0.0),
            radius: 0.2,
        },
        5.0,
        0.0,
        "cylinder r = 0.2 m",
    );
}

#[test]
fn bad_frames_give_empty_levels_with_reasons_not_panics() {
    let mut s = scan(
        &[plane(Point3::new(0.0, 0.0, 1.0), -Vector3::z(), 1)],
        0.0,
        1,
    );
    s.image.valid.iter_mut().for_each(|v| *v = false);
    let h = build_hierarchy(&s.image, &EcvParams::default(), EcvLevel::Surfaces).unwrap();
    assert!(h.texlets.texlets.is_empty());
    assert!(
        h.empty_levels
            .iter()
            .any(|e| e.level == "texlets" && e.reason.contains("no valid depth")),
        "{:?}",
        h.empty_levels
    );
    // NaN points flagged valid are skipped, not fitted.
    let mut s = scan(
        &[plane(Point3::new(0.0, 0.0, 1.0), -Vector3::z(), 1)],
        0.0,
        1,
    );
    s.image
        .points
        .iter_mut()
        .for_each(|p| *p = Point3::new(f64::NAN, f64::NAN, f64::NAN));
    let h = build_hierarchy(&s.image, &EcvParams::default(), EcvLevel::Surfaces).unwrap();
    assert!(h.texlets.texlets.is_empty() && h.surfaces.unwrap().surfaces.is_empty());
    // Colour of the wrong length is an error.
    let mut s = scan(
        &[plane(Point3::new(0.0, 0.0, 1.0), -Vector3::z(), 1)],
        0.0,
        1,
    );
    s.image.colors = Some(vec![[0, 0, 0, 255]; 10]);
    assert!(build_hierarchy(&s.image, &EcvParams::default(), EcvLevel::Texlets).is_err());
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let s = scan(
        &[ScenePatch {
            surface: AnalyticSurface::Sphere {
                center: Point3::new(0.0, 0.0, 1.2),
                radius: 0.3,
            },
            clip: None,
            label: 1,
        }],
        kinect_sigma(1.0),
        5,
    );
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                build_hierarchy(&s.image, &EcvParams::default(), EcvLevel::Surfaces).unwrap()
            })
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a.texlets.texlets, b.texlets.texlets);
    assert_eq!(a.surflings, b.surflings);
    assert_eq!(a.surfaces, b.surfaces);
}

#[test]
fn boundary_surflings_of_a_plate_lie_on_its_rim_with_outward_normals() {
    // A 0.4 m x 0.3 m plate at 1 m in front of a wall at 2 m (seed 6). The plate's boundary
    // surflings must lie near its rim and their boundary normals point out across it.
    let plate = ScenePatch {
        surface: AnalyticSurface::Plane {
            point: Point3::new(0.0, 0.0, 1.0),
            normal: -Vector3::z(),
        },
        clip: Some(marr_geom::Aabb {
            min: Point3::new(-0.2, -0.15, 0.5),
            max: Point3::new(0.2, 0.15, 1.5),
        }),
        label: 1,
    };
    let s = scan(
        &[plate, plane(Point3::new(0.0, 0.0, 2.0), -Vector3::z(), 2)],
        kinect_sigma(1.0),
        6,
    );
    let h = build_hierarchy(&s.image, &EcvParams::default(), EcvLevel::Surfaces).unwrap();
    let sl = &h.surflings.as_ref().unwrap().surflings;
    let surfaces = &h.surfaces.as_ref().unwrap().surfaces;
    // The plate's surface: the one whose centroid is nearest (0, 0, 1).
    let (k, plate_surface) = surfaces
        .iter()
        .enumerate()
        .min_by(|a, b| {
            (a.1.centroid - Point3::new(0.0, 0.0, 1.0))
                .norm()
                .total_cmp(&(b.1.centroid - Point3::new(0.0, 0.0, 1.0)).norm())
        })
        .unwrap();
    assert!((plate_surface.centroid.z - 1.0).abs() < 0.01);
    let boundary = &plate_surface.boundary_surflings;
    assert!(
        boundary.len() >= 10,
        "boundary surflings of the plate: {}",
        boundary.len()
    );
    let mut angles = Vec::new();
    for &b in boundary {
        let s = &sl[b];
        assert_eq!(s.surface, Some(k));
        let p = s.position;
        // Distance to the rim and the rim's outward normal at the nearest side.
        let sides = [
            (0.2 - p.x, Vector3::x()),
            (p.x + 0.2, -Vector3::x()),
            (0.15 - p.y, Vector3::y()),
            (p.y + 0.15, -Vector3::y()),
        ];
        let (d, out) = sides.iter().min_by(|a, b| a.0.total_cmp(&b.0)).unwrap();
        // A surfling of ~7 texlets 19 mm apart reaches ~40 mm in from the rim.
        assert!(
            *d < 0.06,
            "boundary surfling {:.3} m from the rim at {p:?}",
            d
        );
        let n = s.boundary_normal.unwrap();
        angles.push(n.dot(out).clamp(-1.0, 1.0).acos().to_degrees());
    }
    let med = median(angles.clone());
    eprintln!(
        "plate: {} boundary surflings, median boundary-normal error {med:.1} deg",
        boundary.len()
    );
    // Measured 7.3 deg (23 boundary surflings); 15 deg bounds it.
    assert!(
        med < 15.0,
        "median angle between boundary normal and the rim's outward normal: {med} deg"
    );
    assert!(
        angles.iter().filter(|&&a| a < 90.0).count() as f64 > 0.9 * angles.len() as f64,
        "pointing out"
    );
}
