//! Quadric specialisation on noisy samples of specific surfaces (0.5 mm Gaussian noise along
//! the normal, like the ABW scanner) and on degenerate inputs.
#![allow(clippy::unwrap_used)]

use marr_segment::fit::{fit_quadric_taubin, SurfaceModel};
use marr_segment::specialize::{
    classify_quadric, specialise_surface, specialise_surface_along_rays, QuadricClass, RayGeometry,
    SpecialiseParams, Specialised,
};
use marr_segment::SegmentError;
use nalgebra::{Point3, Rotation3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

const SIGMA: f64 = 0.5e-3;

fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    (a.normalize().dot(&b.normalize()).abs().min(1.0))
        .acos()
        .to_degrees()
}

/// A pose that tilts the canonical surfaces so no axis is aligned with x, y, z.
fn pose() -> (Rotation3<f64>, Vector3<f64>) {
    (
        Rotation3::from_euler_angles(0.4, -0.3, 0.7),
        Vector3::new(0.02, -0.01, 0.8),
    )
}

/// Samples `f(u, v) -> (point, normal)` on a grid and adds normal noise.
fn sample(
    n: usize,
    seed: u64,
    f: impl Fn(f64, f64) -> (Point3<f64>, Vector3<f64>),
) -> Vec<Point3<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, SIGMA).unwrap();
    let (rot, t) = pose();
    let mut out = Vec::new();
    for i in 0..n {
        for j in 0..n {
            let (u, v) = (i as f64 / (n - 1) as f64, j as f64 / (n - 1) as f64);
            let (p, nn) = f(u, v);
            let q = p + nn.normalize() * noise.sample(&mut rng);
            out.push(rot * q + t);
        }
    }
    out
}

fn quadric_of(points: &[Point3<f64>]) -> SurfaceModel {
    fit_quadric_taubin(points).unwrap()
}

#[test]
fn cylinder_radius_and_axis() {
    let r = 0.02;
    // A 180-degree, 60 mm long patch.
    let pts = sample(60, 1, |u, v| {
        let a = std::f64::consts::PI * u;
        let n = Vector3::new(a.cos(), a.sin(), 0.0);
        (Point3::from(n * r + Vector3::z() * (0.06 * v)), n)
    });
    let s = specialise_surface(&quadric_of(&pts), &pts, &SpecialiseParams::default()).unwrap();
    assert_eq!(s.class, QuadricClass::Cylinder, "{s:?}");
    let Specialised::Cylinder {
        axis_point,
        axis,
        radius,
    } = s.surface
    else {
        panic!("expected a cylinder, got {:?}", s.surface)
    };
    let (rot, t) = pose();
    let true_axis = rot * Vector3::z();
    assert!(
        (radius - r).abs() < 0.2e-3,
        "radius {:.4} mm vs 20 mm (tolerance 0.2 mm)",
        radius * 1e3
    );
    let ang = angle_deg(&axis, &true_axis);
    assert!(ang < 0.2, "axis error {ang:.4} deg (tolerance 0.2 deg)");
    // The axis point lies on the true axis.
    let v = axis_point - Point3::from(t);
    let off = (v - true_axis * v.dot(&true_axis)).norm();
    assert!(
        off < 0.3e-3,
        "axis offset {:.4} mm (tolerance 0.3 mm)",
        off * 1e3
    );
    assert!(
        s.rms_m < 1.2 * SIGMA && s.rms_m > 0.8 * SIGMA,
        "rms {:.3} mm vs noise 0.5 mm",
        s.rms_m * 1e3
    );
}

#[test]
fn sphere_center_and_radius() {
    let r = 0.025;
    let pts = sample(50, 2, |u, v| {
        let (th, ph) = (std::f64::consts::TAU * u, 1.2 * v);
        let n = Vector3::new(ph.sin() * th.cos(), ph.sin() * th.sin(), ph.cos());
        (Point3::from(n * r), n)
    });
    let s = specialise_surface(&quadric_of(&pts), &pts, &SpecialiseParams::default()).unwrap();
    let Specialised::Sphere { center, radius } = s.surface else {
        panic!("expected a sphere, got {:?} ({:?})", s.surface, s.class)
    };
    let (_, t) = pose();
    assert!(
        (radius - r).abs() < 0.1e-3,
        "radius {:.4} mm vs 25 mm (tolerance 0.1 mm)",
        radius * 1e3
    );
    assert!(
        (center - Point3::from(t)).norm() < 0.2e-3,
        "centre error {:.4} mm (tolerance 0.2 mm)",
        (center - Point3::from(t)).norm() * 1e3
    );
}

#[test]
fn cone_apex_axis_half_angle() {
    let alpha = 30f64.to_radians();
    // Nappe from 20 mm to 60 mm along the axis, 270 degrees around.
    let pts = sample(60, 3, |u, v| {
        let th = 1.5 * std::f64::consts::PI * u;
        let h = 0.02 + 0.04 * v;
        let rho = h * alpha.tan();
        let radial = Vector3::new(th.cos(), th.sin(), 0.0);
        let p = radial * rho + Vector3::z() * h;
        let n = radial * alpha.cos() - Vector3::z() * alpha.sin();
        (Point3::from(p), n)
    });
    let q = quadric_of(&pts);
    let s = specialise_surface(&q, &pts, &SpecialiseParams::default()).unwrap();
    let Specialised::Cone {
        apex,
        axis,
        half_angle,
    } = s.surface
    else {
        panic!("expected a cone, got {:?} ({:?})", s.surface, s.class)
    };
    let (rot, t) = pose();
    assert!(
        (half_angle - alpha).abs().to_degrees() < 0.2,
        "half-angle {:.3} deg vs 30 (tolerance 0.2 deg)",
        half_angle.to_degrees()
    );
    let ang = angle_deg(&axis, &(rot * Vector3::z()));
    assert!(ang < 0.3, "axis error {ang:.3} deg (tolerance 0.3 deg)");
    assert!(
        axis.dot(&(rot * Vector3::z())) > 0.0,
        "axis must point into the nappe"
    );
    let e = (apex - Point3::from(t)).norm();
    assert!(
        e < 0.5e-3,
        "apex error {:.3} mm (tolerance 0.5 mm)",
        e * 1e3
    );
}

#[test]
fn ellipsoid_radii() {
    let radii = [0.04, 0.025, 0.015];
    let pts = sample(60, 4, |u, v| {
        let (th, ph) = (std::f64::consts::TAU * u, 0.2 + 2.0 * v);
        let d = Vector3::new(ph.sin() * th.cos(), ph.sin() * th.sin(), ph.cos());
        let p = Vector3::new(d.x * radii[0], d.y * radii[1], d.z * radii[2]);
        let n = Vector3::new(
            p.x / radii[0].powi(2),
            p.y / radii[1].powi(2),
            p.z / radii[2].powi(2),
        );
        (Point3::from(p), n)
    });
    let s = specialise_surface(&quadric_of(&pts), &pts, &SpecialiseParams::default()).unwrap();
    let Specialised::Ellipsoid { radii: got, .. } = s.surface else {
        panic!("expected an ellipsoid, got {:?} ({:?})", s.surface, s.class)
    };
    let mut got = got.to_vec();
    got.sort_by(|a, b| b.total_cmp(a));
    for (g, t) in got.iter().zip(radii) {
        assert!(
            (g - t).abs() < 0.3e-3,
            "semi-axis {:.3} mm vs {:.1} mm (tolerance 0.3 mm)",
            g * 1e3,
            t * 1e3
        );
    }
}

#[test]
fn exact_quadrics_classify_without_points() {
    let p = SpecialiseParams::default();
    let cyl = SurfaceModel::cylinder(
        &Point3::new(0.1, 0.0, 1.0),
        &Vector3::new(1.0, 2.0, 0.5),
        0.03,
    );
    let SurfaceModel::Quadric { coeffs } = cyl else {
        unreachable!()
    };
    let red = classify_quadric(&coeffs, &[], &p).unwrap();
    assert_eq!(red.class, QuadricClass::Cylinder);
    let Specialised::Cylinder { radius, .. } = red.initial else {
        panic!()
    };
    assert!(
        (radius - 0.03).abs() < 1e-12,
        "exact cylinder radius {radius}"
    );
    let sph = SurfaceModel::sphere(&Point3::new(0.0, 0.1, 0.9), 0.04);
    let SurfaceModel::Quadric { coeffs } = sph else {
        unreachable!()
    };
    assert_eq!(
        classify_quadric(&coeffs, &[], &p).unwrap().class,
        QuadricClass::Sphere
    );
    let cone = SurfaceModel::cone(&Point3::new(0.0, 0.0, 1.0), &Vector3::z(), 0.4);
    let SurfaceModel::Quadric { coeffs } = cone else {
        unreachable!()
    };
    let red = classify_quadric(&coeffs, &[], &p).unwrap();
    assert_eq!(red.class, QuadricClass::Cone);
    let Specialised::Cone { half_angle, .. } = red.initial else {
        panic!()
    };
    assert!(
        (half_angle - 0.4).abs() < 1e-9,
        "exact half-angle {half_angle}"
    );
    // Two planes x = 0.1 and x = -0.1: x^2 - 0.01 = 0 (rank-one A).
    let pair = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.01];
    assert_eq!(
        classify_quadric(&pair, &[], &p).unwrap().class,
        QuadricClass::PlanePair
    );
    // Hyperboloid of one sheet: x^2 + y^2 - z^2 - 0.01 = 0 stays general.
    // (points on its waist region fix the scale of the cone test: |K| against mean |y|^2).
    let hyp = [1.0, 1.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.01];
    let waist: Vec<_> = (0..100)
        .map(|i| {
            let (t, z) = (i as f64 * 0.3, (i % 10) as f64 * 0.01 - 0.05);
            let r = (0.01 + z * z).sqrt();
            Point3::new(r * t.cos(), r * t.sin(), z)
        })
        .collect();
    assert_eq!(
        classify_quadric(&hyp, &waist, &p).unwrap().class,
        QuadricClass::Other
    );
    // A linear "quadric" is a plane.
    let lin = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5, -0.5];
    let red = classify_quadric(&lin, &[], &p).unwrap();
    assert_eq!(red.class, QuadricClass::Plane);
    let Specialised::Plane { normal, d } = red.initial else {
        panic!()
    };
    assert!(
        (normal.z - 1.0).abs() < 1e-12 && (d - 0.5).abs() < 1e-12,
        "z = 0.5 plane"
    );
}

#[test]
fn degenerate_inputs_are_typed_errors() {
    let p = SpecialiseParams::default();
    let nan = [f64::NAN; 10];
    assert!(matches!(
        classify_quadric(&nan, &[], &p),
        Err(SegmentError::Degenerate { .. })
    ));
    assert!(matches!(
        classify_quadric(&[0.0; 10], &[], &p),
        Err(SegmentError::Degenerate { .. })
    ));
    let cyl = SurfaceModel::cylinder(&Point3::origin(), &Vector3::z(), 0.02);
    // Collinear points on the cylinder.
    let line: Vec<_> = (0..50)
        .map(|i| Point3::new(0.02, 0.0, i as f64 * 1e-3))
        .collect();
    assert!(matches!(
        specialise_surface(&cyl, &line, &p),
        Err(SegmentError::Degenerate { .. })
    ));
    // Too few points.
    let few = vec![Point3::new(0.02, 0.0, 0.0), Point3::new(0.0, 0.02, 0.0)];
    assert!(matches!(
        specialise_surface(&cyl, &few, &p),
        Err(SegmentError::NotEnoughPoints { .. })
    ));
    // NaN points.
    let mut bad = line.clone();
    bad[3].x = f64::NAN;
    assert!(matches!(
        specialise_surface(&cyl, &bad, &p),
        Err(SegmentError::Degenerate { .. })
    ));
    // Invalid parameters.
    let params = SpecialiseParams {
        zero_ratio: 2.0,
        ..Default::default()
    };
    assert!(matches!(
        specialise_surface(&cyl, &line, &params),
        Err(SegmentError::InvalidParameter {
            name: "zero_ratio",
            ..
        })
    ));
}

#[test]
fn plane_passes_through_with_residuals() {
    let pts = sample(20, 5, |u, v| {
        (Point3::new(0.05 * u, 0.05 * v, 0.0), Vector3::z())
    });
    let model = marr_segment::fit::fit_plane(&pts).unwrap();
    let s = specialise_surface(&model, &pts, &SpecialiseParams::default()).unwrap();
    assert_eq!(s.surface.kind(), "plane");
    assert!(
        (s.rms_m - SIGMA).abs() < 0.15 * SIGMA,
        "plane rms {:.3} mm vs 0.5 mm",
        s.rms_m * 1e3
    );
}

/// A narrow plane strip (8 mm wide, like the edge of an 8 mm plate) at 60 degrees of
/// incidence, sampled on a 0.1 mm orthographic grid with 0.5 mm range noise along the rays
/// (z): the total-least-squares plane tilts by `sigma^2 sin(i) cos(i) / w_rms^2` (about 1.2
/// degrees here) toward grazing; the refit along the rays removes it.
#[test]
fn narrow_plane_strip_refit_along_rays_removes_the_range_noise_bias() {
    let inc = 60f64.to_radians();
    // Plane normal tilted about the y axis; the strip is narrow across x.
    let n = Vector3::new(inc.sin(), 0.0, -inc.cos());
    let d = n.dot(&Vector3::new(0.0, 0.0, 1.0));
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let noise = Normal::new(0.0, SIGMA).unwrap();
    let half_w = 0.5 * 8e-3 * inc.cos(); // 8 mm in the plane = 4 mm across x in the image
    let mut pts = Vec::new();
    let step = 1e-4;
    let nx = (2.0 * half_w / step) as i64;
    for iy in 0..1500 {
        for ix in 0..=nx {
            let (x, y) = (-half_w + ix as f64 * step, -0.075 + iy as f64 * step);
            // On the plane n . p = d along the ray (x, y, z).
            let z = (d - n.x * x - n.y * y) / n.z;
            pts.push(Point3::new(x, y, z + noise.sample(&mut rng)));
        }
    }
    // The total-least-squares plane (what the segmentation hands over).
    let g = pts.iter().map(|p| p.coords).sum::<Vector3<f64>>() / pts.len() as f64;
    let mut cov = nalgebra::Matrix3::zeros();
    for p in &pts {
        let q = p.coords - g;
        cov += q * q.transpose();
    }
    let e = cov.symmetric_eigen();
    let tn = e.eigenvectors.column(e.eigenvalues.imin()).into_owned();
    let tls = SurfaceModel::Plane {
        normal: tn,
        d: tn.dot(&g),
    };
    let params = SpecialiseParams {
        max_fit_points: pts.len(),
        ..Default::default()
    };
    let plain = specialise_surface(&tls, &pts, &params).unwrap();
    let rays = RayGeometry::Parallel {
        direction: Vector3::z_axis(),
    };
    let along = specialise_surface_along_rays(&tls, &pts, Some(&rays), &params).unwrap();
    let err = |s: &Specialised| match s {
        Specialised::Plane { normal, .. } => angle_deg(normal, &n),
        other => panic!("not a plane: {other:?}"),
    };
    let (e_tls, e_ray) = (err(&plain.surface), err(&along.surface));
    eprintln!("strip normal error: TLS {e_tls:.3} deg, along rays {e_ray:.3} deg");
    assert!(
        e_tls > 0.8,
        "TLS bias {e_tls:.3} deg (predicted ~1.2 deg; the test must see the bias)"
    );
    assert!(
        e_ray < 0.2,
        "normal error along rays {e_ray:.3} deg (issue 4 target 0.2 deg)"
    );
}

/// Orthographic samples (rays along z, `step` apart) of the cylinder of `radius` about the
/// axis through `c` along `u`, with returns fading from 60 to 80 degrees of incidence (the
/// ABW-like sensor) and Gaussian range noise along the rays.
fn ray_sampled_cylinder(
    c: &Point3<f64>,
    u: &Vector3<f64>,
    radius: f64,
    step: f64,
    half: f64,
    seed: u64,
) -> Vec<Point3<f64>> {
    use rand::Rng;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, SIGMA).unwrap();
    let d = Vector3::z();
    let n = (half / step) as i64;
    let mut pts = Vec::new();
    for iy in -n..=n {
        for ix in -n..=n {
            let o = Point3::new(c.x + ix as f64 * step, c.y + iy as f64 * step, 0.0);
            // |(o + t d - c) x u|^2 = r^2
            let (w, du) = ((o - c).cross(u), d.cross(u));
            let (a, b, cc) = (du.dot(&du), 2.0 * w.dot(&du), w.dot(&w) - radius * radius);
            let disc = b * b - 4.0 * a * cc;
            if disc < 0.0 || a == 0.0 {
                continue;
            }
            let t = (-b - disc.sqrt()) / (2.0 * a);
            let p = o + d * t;
            let q = p - c;
            let nrm = (q - u * q.dot(u)).normalize();
            let inc = nrm.dot(&d).abs().min(1.0).acos().to_degrees();
            let keep = 1.0 - ((inc - 60.0) / 20.0).clamp(0.0, 1.0);
            if rng.random::<f64>() >= keep {
                continue;
            }
            pts.push(p + d * noise.sample(&mut rng));
        }
    }
    pts
}

/// A cylinder of 15 mm radius seen with its axis 30 degrees from the rays (a vertical shaft
/// from 60 degrees elevation): every return at 60-80 degrees of incidence. Measured mean
/// radius error over 8 noise draws -0.047 mm (geometric and along the rays alike: beyond 60
/// degrees the curved-surface weights are capped).
#[test]
fn cylinder_at_high_incidence_radius_within_0_2_mm() {
    let u = Vector3::new(0.0, 30f64.to_radians().sin(), 30f64.to_radians().cos());
    let c = Point3::new(0.0, 0.0, 0.5);
    let rays = RayGeometry::Parallel {
        direction: Vector3::z_axis(),
    };
    let mut errs = Vec::new();
    for seed in 0..8 {
        let pts = ray_sampled_cylinder(&c, &u, 0.015, 1e-3, 0.03, seed);
        let q = SurfaceModel::cylinder(&c, &u, 0.015);
        let s = specialise_surface_along_rays(&q, &pts, Some(&rays), &SpecialiseParams::default())
            .unwrap();
        let Specialised::Cylinder { radius, axis, .. } = s.surface else {
            panic!("not a cylinder: {:?}", s.surface)
        };
        assert!(
            angle_deg(&axis, &u) < 0.2,
            "axis error {:.3} deg (tolerance 0.2)",
            angle_deg(&axis, &u)
        );
        errs.push(radius - 0.015);
    }
    let mean = errs.iter().sum::<f64>() / errs.len() as f64;
    let worst = errs.iter().fold(0.0f64, |m, e| m.max(e.abs()));
    assert!(
        mean.abs() < 0.1e-3 && worst < 0.2e-3,
        "radius bias {:.3} mm, worst {:.3} mm (measured -0.047 / 0.073; tolerance 0.1 / 0.2 mm)",
        mean * 1e3,
        worst * 1e3
    );
}

/// The narrow strip seen by a pinhole (rays from the origin, 0.5 mm noise along them): the
/// closed-form refit along central rays.
#[test]
fn narrow_plane_strip_refit_along_central_rays() {
    let inc = 60f64.to_radians();
    let n = Vector3::new(inc.sin(), 0.0, -inc.cos());
    let p0 = Point3::new(0.0, 0.0, 0.5);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let noise = Normal::new(0.0, SIGMA).unwrap();
    // In-plane axes: across the strip (8 mm) and along it (150 mm).
    let across = Vector3::new(inc.cos(), 0.0, inc.sin());
    let mut pts = Vec::new();
    for i in 0..80 {
        for j in 0..1500 {
            let q =
                p0 + across * (-4e-3 + i as f64 * 1e-4) + Vector3::y() * (-0.075 + j as f64 * 1e-4);
            let dir = q.coords.normalize();
            pts.push(q + dir * noise.sample(&mut rng));
        }
    }
    let g = pts.iter().map(|p| p.coords).sum::<Vector3<f64>>() / pts.len() as f64;
    let mut cov = nalgebra::Matrix3::zeros();
    for p in &pts {
        let q = p.coords - g;
        cov += q * q.transpose();
    }
    let e = cov.symmetric_eigen();
    let tn = e.eigenvectors.column(e.eigenvalues.imin()).into_owned();
    let tls = SurfaceModel::Plane {
        normal: tn,
        d: tn.dot(&g),
    };
    let rays = RayGeometry::Central {
        origin: Point3::origin(),
    };
    let s = specialise_surface_along_rays(&tls, &pts, Some(&rays), &SpecialiseParams::default())
        .unwrap();
    let Specialised::Plane { normal, d } = s.surface else {
        panic!("not a plane: {:?}", s.surface)
    };
    let (e_tls, e_ray) = (angle_deg(&tn, &n), angle_deg(&normal, &n));
    eprintln!("pinhole strip normal error: TLS {e_tls:.3} deg, along rays {e_ray:.3} deg");
    assert!(e_tls > 0.8, "TLS bias {e_tls:.3} deg must show");
    assert!(
        e_ray < 0.2,
        "normal error along rays {e_ray:.3} deg (target 0.2)"
    );
    let off = (normal.dot(&p0.coords) - d).abs();
    assert!(
        off < 0.1e-3,
        "plane offset {:.3} mm (tolerance 0.1 mm)",
        off * 1e3
    );
}
