//! ICP on degenerate and hostile inputs: every case ends in a typed error or an honest stop
//! reason, never a panic or a wrong transform marked `Converged`; plus a seeded property
//! test on a synthetic non-symmetric surface and point-to-triangle against a mesh.

use marr_geom::transform::pose_difference;
use marr_geom::{Point3, PointCloud, TriangleMesh};
use marr_register::icp::{register_icp, IcpMethod, IcpParams, IcpTarget, Multiscale, StopReason};
use marr_register::mesh_distance::MeshDistance;
use marr_register::RegisterError;
use nalgebra::{Isometry3, Vector3};
use proptest::prelude::*;

/// Height of a curved, non-symmetric patch (metres) over `[0, 0.1]^2`.
fn height(x: f64, y: f64) -> f64 {
    0.02 * (x / 0.03).sin() * (y / 0.05).cos() + 3.0 * x * x * y + 0.5 * y * y
}

fn surface_normal(x: f64, y: f64) -> Vector3<f64> {
    let h = 1e-6;
    let dx = (height(x + h, y) - height(x - h, y)) / (2.0 * h);
    let dy = (height(x, y + h) - height(x, y - h)) / (2.0 * h);
    Vector3::new(-dx, -dy, 1.0).normalize()
}

/// An `n x n` sampled patch with exact normals; `offset` (in grid steps) shifts the samples.
fn patch(n: usize, offset: f64) -> PointCloud {
    let step = 0.1 / n as f64;
    let mut pts = Vec::new();
    let mut nrm = Vec::new();
    for i in 0..n {
        for j in 0..n {
            let (x, y) = ((i as f64 + offset) * step, (j as f64 + offset) * step);
            pts.push(Point3::new(x, y, height(x, y)));
            nrm.push(surface_normal(x, y));
        }
    }
    let mut c = PointCloud::from_points(pts);
    c.normals = Some(nrm);
    c
}

fn patch_mesh(n: usize) -> TriangleMesh {
    let c = patch(n, 0.0);
    let mut faces = Vec::new();
    for i in 0..n - 1 {
        for j in 0..n - 1 {
            let a = (i * n + j) as u32;
            let (b, cc, d) = (a + 1, a + n as u32, a + n as u32 + 1);
            faces.push([a, cc, d]);
            faces.push([a, d, b]);
        }
    }
    TriangleMesh::try_new(c.points, faces).expect("grid mesh is valid")
}

fn moved(c: &PointCloud, m: &Isometry3<f64>) -> PointCloud {
    let mut out = c.clone();
    out.transform(m);
    out
}

#[test]
fn identical_clouds_give_identity_zero_error_converged() {
    let c = patch(40, 0.0);
    let target = IcpTarget::from_cloud(&c).unwrap();
    for method in [IcpMethod::PointToPoint, IcpMethod::PointToPlane] {
        let params = IcpParams {
            method,
            ..Default::default()
        };
        let r = register_icp(&c, &target, &Isometry3::identity(), &params).unwrap();
        let (a, d) = pose_difference(&r.target_from_source, &Isometry3::identity());
        assert_eq!(r.stop_reason, StopReason::Converged, "{method:?}");
        assert!(
            a < 1e-12 && d < 1e-12,
            "{method:?}: moved {a} rad {d} m, want < 1e-12"
        );
        assert!(r.rmse_m < 1e-12, "{method:?}: rmse {} m, want 0", r.rmse_m);
        assert_eq!(r.inlier_fraction, 1.0);
    }
}

#[test]
fn non_overlapping_clouds_report_too_few_correspondences() {
    let c = patch(30, 0.0);
    let far = moved(&c, &Isometry3::translation(1.0, 0.0, 0.0));
    let target = IcpTarget::from_cloud(&c).unwrap();
    let r = register_icp(&far, &target, &Isometry3::identity(), &IcpParams::default()).unwrap();
    assert_eq!(r.stop_reason, StopReason::TooFewCorrespondences);
    assert!(!r.converged());
    assert!(r.rmse_m.is_nan() && r.inlier_fraction == 0.0);
}

#[test]
fn single_point_reports_too_few_correspondences() {
    let one = PointCloud::from_points(vec![Point3::new(0.01, 0.01, height(0.01, 0.01))]);
    let target = IcpTarget::from_cloud(&patch(30, 0.0)).unwrap();
    let params = IcpParams {
        method: IcpMethod::PointToPoint,
        ..Default::default()
    };
    let r = register_icp(&one, &target, &Isometry3::identity(), &params).unwrap();
    assert_eq!(r.stop_reason, StopReason::TooFewCorrespondences);
}

#[test]
fn collinear_points_are_degenerate_for_point_to_point() {
    let line: Vec<Point3<f64>> = (0..50)
        .map(|i| Point3::new(i as f64 * 0.001, 0.0, 0.0))
        .collect();
    let target = IcpTarget::from_cloud(&PointCloud::from_points(line.clone())).unwrap();
    let source = PointCloud::from_points(
        line.iter()
            .map(|p| p + Vector3::new(0.0, 0.0005, 0.0))
            .collect(),
    );
    let params = IcpParams {
        method: IcpMethod::PointToPoint,
        ..Default::default()
    };
    let r = register_icp(&source, &target, &Isometry3::identity(), &params).unwrap();
    match &r.stop_reason {
        StopReason::Degenerate(why) => assert!(why.contains("collinear"), "{why}"),
        other => panic!("want Degenerate(collinear), got {other:?}"),
    }
}

#[test]
fn coplanar_target_is_degenerate_for_point_to_plane() {
    let mut plane = PointCloud::from_points(
        (0..900)
            .map(|i| Point3::new((i % 30) as f64 * 0.002, (i / 30) as f64 * 0.002, 0.0))
            .collect(),
    );
    plane.normals = Some(vec![Vector3::z(); 900]);
    let target = IcpTarget::from_cloud(&plane).unwrap();
    let source = moved(&plane, &Isometry3::translation(0.0005, 0.0, 0.001));
    let r = register_icp(
        &source,
        &target,
        &Isometry3::identity(),
        &IcpParams::default(),
    )
    .unwrap();
    match &r.stop_reason {
        StopReason::Degenerate(why) => assert!(why.contains("rank deficient"), "{why}"),
        other => panic!("want Degenerate(rank deficient), got {other:?}"),
    }
}

#[test]
fn nans_are_reported_not_panicked() {
    let c = patch(30, 0.0);
    let target = IcpTarget::from_cloud(&c).unwrap();
    // All-NaN source: a typed error.
    let nan = PointCloud::from_points(vec![Point3::new(f64::NAN, 0.0, 0.0); 10]);
    let e = register_icp(&nan, &target, &Isometry3::identity(), &IcpParams::default()).unwrap_err();
    assert!(matches!(e, RegisterError::NotEnoughPoints { .. }), "{e}");
    // Some NaN points: skipped, the rest registers.
    let mut some = moved(&c, &Isometry3::translation(0.0003, 0.0, 0.0));
    some.points[5] = Point3::new(f64::NAN, f64::NAN, f64::NAN);
    some.normals.as_mut().unwrap()[7] = Vector3::new(f64::NAN, 0.0, 0.0);
    let r = register_icp(
        &some,
        &target,
        &Isometry3::identity(),
        &IcpParams::default(),
    )
    .unwrap();
    let (a, d) = pose_difference(
        &r.target_from_source,
        &Isometry3::translation(-0.0003, 0.0, 0.0),
    );
    assert!(
        r.converged() && a < 1e-4 && d < 1e-5,
        "{:?} {a} rad {d} m",
        r.stop_reason
    );
    // NaN start and NaN parameters: typed errors.
    let mut bad = Isometry3::identity();
    bad.translation.vector.x = f64::NAN;
    assert!(matches!(
        register_icp(&c, &target, &bad, &IcpParams::default()),
        Err(RegisterError::InvalidParameter { name: "init", .. })
    ));
    let p = IcpParams {
        max_correspondence_distance_m: f64::NAN,
        ..Default::default()
    };
    assert!(matches!(
        register_icp(&c, &target, &Isometry3::identity(), &p),
        Err(RegisterError::InvalidParameter {
            name: "max_correspondence_distance_m",
            ..
        })
    ));
}

#[test]
fn wrong_target_kinds_are_typed_errors() {
    let mut c = patch(20, 0.0);
    c.normals = None;
    let target = IcpTarget::from_cloud(&c).unwrap();
    let e = register_icp(&c, &target, &Isometry3::identity(), &IcpParams::default()).unwrap_err();
    assert!(matches!(e, RegisterError::MissingNormals { .. }), "{e}");
    let p = IcpParams {
        method: IcpMethod::PointToTriangle,
        ..Default::default()
    };
    let e = register_icp(&c, &target, &Isometry3::identity(), &p).unwrap_err();
    assert!(matches!(e, RegisterError::WrongTarget { .. }), "{e}");
    // QA found "needs a a triangle mesh target (...) target".
    let msg = e.to_string();
    assert!(
        msg.starts_with("point-to-triangle ICP needs a triangle mesh target (")
            && !msg.contains("a a ")
            && msg.matches("target").count() == 1,
        "{msg}"
    );
}

#[test]
fn mesh_bvh_matches_brute_force() {
    let mesh = patch_mesh(25);
    let bvh = MeshDistance::build(&mesh).unwrap();
    let mut s = 12345u64;
    let mut rnd = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    for _ in 0..2000 {
        let q = Point3::new(rnd() * 0.14 - 0.02, rnd() * 0.14 - 0.02, rnd() * 0.1 - 0.03);
        let fast = bvh.closest(&q, f64::INFINITY).unwrap();
        let slow = bvh.closest_brute_force(&q).unwrap();
        assert!(
            (fast.dist_sq - slow.dist_sq).abs() <= 1e-15,
            "BVH {} vs brute force {} m^2 at {q:?}",
            fast.dist_sq,
            slow.dist_sq
        );
    }
    // A gate below the true distance finds nothing.
    let q = Point3::new(0.05, 0.05, 1.0);
    let d = bvh.closest_brute_force(&q).unwrap().dist_sq.sqrt();
    assert!(bvh.closest(&q, d * 0.99).is_none());
}

#[test]
fn mesh_within_matches_brute_force() {
    // `within(q, r)` must say exactly whether the brute-force closest distance is <= r, on
    // both sides of the boundary.
    let mesh = patch_mesh(25);
    let bvh = MeshDistance::build(&mesh).unwrap();
    let mut s = 777u64;
    let mut rnd = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    for _ in 0..2000 {
        let q = Point3::new(rnd() * 0.14 - 0.02, rnd() * 0.14 - 0.02, rnd() * 0.1 - 0.03);
        let d = bvh.closest_brute_force(&q).unwrap().dist_sq.sqrt();
        assert!(bvh.within(&q, d * 1.001 + 1e-12), "{q:?} at {d} m");
        assert!(!bvh.within(&q, d * 0.999 - 1e-12), "{q:?} at {d} m");
        let r = rnd() * 0.05;
        assert_eq!(bvh.within(&q, r), d <= r, "{q:?} at {d} m, radius {r} m");
    }
    assert!(!bvh.within(&Point3::new(f64::NAN, 0.0, 0.0), 1.0));
    assert!(!bvh.within(&Point3::new(0.0, 0.0, 0.0), f64::NAN));
}

#[test]
fn point_to_triangle_recovers_motion_against_mesh() {
    // Mesh from a 50 x 50 grid (2 mm); source samples half a step off the vertices, so
    // they lie on the true surface, not on the mesh (chord error ~ h^2 k / 8 < 10 um).
    let mesh = patch_mesh(50);
    let target = IcpTarget::from_mesh(&mesh).unwrap();
    let truth = Isometry3::new(
        Vector3::new(0.002, -0.001, 0.0015),
        Vector3::new(0.02, -0.03, 0.025),
    );
    // Keep the samples inside the mesh's [0, 0.098]^2 so every residual is a surface one.
    let inside = patch(40, 0.5);
    let keep: Vec<usize> = (0..inside.len())
        .filter(|&i| inside.points[i].x < 0.097 && inside.points[i].y < 0.097)
        .collect();
    let source = moved(&inside.select(&keep), &truth.inverse());
    let params = IcpParams {
        method: IcpMethod::PointToTriangle,
        relative_error_stop: 1e-6,
        multiscale: Multiscale::Off,
        ..Default::default()
    };
    let r = register_icp(&source, &target, &Isometry3::identity(), &params).unwrap();
    let (a, d) = pose_difference(&r.target_from_source, &truth);
    assert!(r.converged(), "{:?}", r.stop_reason);
    assert!(
        a.to_degrees() < 0.01 && d < 2e-5,
        "point-to-triangle off by {:.4} deg / {:.1} um (want < 0.01 deg / 20 um; chord error bound)",
        a.to_degrees(),
        d * 1e6
    );
    assert!(r.rmse_m < 2e-5, "rmse {} m", r.rmse_m);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]
    /// ICP recovers a random small motion (<= 3 degrees, <= 3 mm) of a non-symmetric patch,
    /// point-to-plane from differently sampled points (0.5-step offset) and point-to-point
    /// from the same samples.
    #[test]
    fn icp_recovers_random_small_motion(
        ax in -1.0f64..1.0, ay in -1.0f64..1.0, az in -1.0f64..1.0,
        angle_deg in 0.2f64..3.0,
        tx in -0.003f64..0.003, ty in -0.003f64..0.003, tz in -0.003f64..0.003,
    ) {
        let axis = Vector3::new(ax, ay, az);
        prop_assume!(axis.norm() > 0.2);
        let truth = Isometry3::new(Vector3::new(tx, ty, tz), axis.normalize() * angle_deg.to_radians());
        let dense = patch(60, 0.0);
        let target = IcpTarget::from_cloud(&dense).unwrap();
        let plane = IcpParams { relative_error_stop: 1e-6, multiscale: Multiscale::Off, ..Default::default() };
        let src = moved(&patch(40, 0.5), &truth.inverse());
        let r = register_icp(&src, &target, &Isometry3::identity(), &plane).unwrap();
        let (a, d) = pose_difference(&r.target_from_source, &truth);
        prop_assert!(r.converged(), "{:?}", r.stop_reason);
        // Point-to-plane against a 1.7 mm-spaced tangent-plane field: bias from the planes'
        // curvature (~h^2 k), measured < 0.02 deg / 30 um.
        prop_assert!(a.to_degrees() < 0.05 && d < 1e-4, "point-to-plane {} deg {} m", a.to_degrees(), d);
        let p2p = IcpParams { method: IcpMethod::PointToPoint, relative_error_stop: 1e-9, max_iterations: 200, multiscale: Multiscale::Off, ..Default::default() };
        // Same samples: nearest-neighbour matching aliases to the grid beyond half a step
        // (0.83 mm), so the motion is scaled down to stay within it (<= 0.42 mm, <= 0.15 deg).
        let small = Isometry3::new(truth.translation.vector * 0.08, truth.rotation.scaled_axis() * 0.05);
        let truth = small;
        let same = moved(&dense, &truth.inverse());
        let r = register_icp(&same, &target, &Isometry3::identity(), &p2p).unwrap();
        let (a, d) = pose_difference(&r.target_from_source, &truth);
        prop_assert!(a.to_degrees() < 1e-3 && d < 1e-5, "point-to-point {} deg {} m ({:?})", a.to_degrees(), d, r.stop_reason);
    }
}

/// QA (2026-12-14): `marr register moved.ply target.ply` with both clouds 4,000 km from the
/// origin (georeferenced coordinates) aligned them to 6e-10 m but ran to the 50-iteration cap
/// ("before the pose settled"): the RMSE sits at the float noise floor (2.5e-10 m, jittering
/// by 100 %) and the small-increment stop measured the increment's translation about the
/// origin, where a 1e-12 rad rotation already moves 4e-6 m. Far away, each method must stop
/// as it does at the origin, at the same point error.
#[test]
fn far_from_origin_converges_instead_of_running_to_the_cap() {
    let run = |offset: Vector3<f64>, method: IcpMethod| {
        let mut target = patch(40, 0.0);
        for p in &mut target.points {
            p.coords += offset;
        }
        let c = Point3::from(offset + Vector3::new(0.05, 0.05, 0.0));
        let rot = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 3f64.to_radians());
        let truth = Isometry3::from_parts(
            nalgebra::Translation3::from(
                c.coords + Vector3::new(0.002, 0.001, 0.0) - rot * c.coords,
            ),
            rot,
        );
        let source = moved(&target, &truth.inverse());
        let params = IcpParams {
            method,
            max_iterations: 50,
            ..Default::default()
        };
        let idx = IcpTarget::from_cloud(&target).unwrap();
        let r = register_icp(&source, &idx, &Isometry3::identity(), &params).unwrap();
        // The motion of one point of the patch (the poses' translations are 2e5 m).
        let q = target.points[820];
        let err = (r.target_from_source * (truth.inverse() * q) - q).norm();
        (r.stop_reason, r.iterations, err)
    };
    let far = Vector3::new(5e5, 4e6, 100.0);
    for method in [IcpMethod::PointToPlane, IcpMethod::PointToPoint] {
        let (near_stop, near_it, near_err) = run(Vector3::zeros(), method);
        let (stop, it, err) = run(far, method);
        assert_eq!(
            (&stop, it),
            (&near_stop, near_it),
            "{method:?} 4,000 km from the origin: {stop:?} after {it} iterations (point error \
             {err:e} m); at the origin {near_stop:?} after {near_it} ({near_err:e} m)"
        );
        assert_eq!(stop, StopReason::Converged, "{method:?}");
        assert!(
            (err - near_err).abs() < 1e-6,
            "{method:?}: point error {err:e} m far away vs {near_err:e} m at the origin (bound 1e-6 m)"
        );
    }
    let (_, _, plane_err) = run(far, IcpMethod::PointToPlane);
    assert!(
        plane_err < 1e-6,
        "point-to-plane far away: point error {plane_err:e} m (bound 1e-6 m)"
    );
}
