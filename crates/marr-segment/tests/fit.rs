//! Surface fitting: Taubin exactness on noise-free quadrics, exact distance vs brute force,
#![allow(clippy::unwrap_used)]
//! degenerate inputs, the plane / quadric choice.

use marr_segment::fit::{
    closest_point, fit_plane, fit_quadric_taubin, fit_surface, normalize_quadric, FitParams,
    SurfaceModel,
};
use marr_segment::SegmentError;
use nalgebra::{Matrix3, Point3, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn coeffs(m: &SurfaceModel) -> [f64; 10] {
    match m {
        SurfaceModel::Quadric { coeffs } => normalize_quadric(coeffs),
        _ => panic!("expected quadric, got {m:?}"),
    }
}

fn coeff_err(a: &[f64; 10], b: &[f64; 10]) -> f64 {
    let plus = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    let minus = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x + y).abs())
        .fold(0.0, f64::max);
    plus.min(minus)
}

/// A general quadric x^T A x + 2 b.x + c from a diagonal form, rotated and translated.
fn posed(
    diag: [f64; 3],
    lin: [f64; 3],
    c: f64,
    rot: &Rotation3<f64>,
    t: Vector3<f64>,
) -> SurfaceModel {
    // In local frame y: sum d y^2 + 2 l.y + c; x = R y + t => y = R^T (x - t).
    let r = rot.matrix();
    let d = Matrix3::from_diagonal(&Vector3::from(diag));
    let a = r * d * r.transpose();
    let l = r * Vector3::from(lin);
    let b = l - a * t;
    let cc = c + t.dot(&(a * t)) - 2.0 * l.dot(&t);
    SurfaceModel::Quadric {
        coeffs: normalize_quadric(&marr_segment::fit::quadric_from_parts(&a, &b, cc)),
    }
}

/// Samples of x(u, v) mapped by the pose.
fn sample(
    f: impl Fn(f64, f64) -> Vector3<f64>,
    rot: &Rotation3<f64>,
    t: Vector3<f64>,
) -> Vec<Point3<f64>> {
    let mut out = Vec::new();
    for i in 0..20 {
        for j in 0..20 {
            let (u, v) = (i as f64 / 19.0, j as f64 / 19.0);
            out.push(Point3::from(rot * f(u, v) + t));
        }
    }
    out
}

#[test]
fn taubin_is_exact_on_noise_free_quadrics() {
    let rot = Rotation3::from_euler_angles(0.3, -0.7, 1.1);
    let t = Vector3::new(0.05, -0.02, 0.9);
    let pi = std::f64::consts::PI;
    // Sphere r = 0.04 (a 90 x 120 degree patch).
    let r = 0.04;
    let sphere_pts = sample(
        |u, v| {
            let (th, ph) = (0.2 + 1.5 * u, 2.0 * v);
            r * Vector3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos())
        },
        &rot,
        t,
    );
    let sphere = posed([1.0, 1.0, 1.0], [0.0; 3], -r * r, &rot, t);
    // Cylinder r = 0.015 about local z (120 degree arc, 30 mm long).
    let rc = 0.015;
    let cyl_pts = sample(
        |u, v| {
            let a = 2.0 * pi / 3.0 * u;
            Vector3::new(rc * a.cos(), rc * a.sin(), 0.03 * v)
        },
        &rot,
        t,
    );
    let cyl = posed([1.0, 1.0, 0.0], [0.0; 3], -rc * rc, &rot, t);
    // Cone half-angle 30 degrees, apex at origin, axis z: x^2 + y^2 - tan^2 z^2 = 0.
    let ta = (30f64).to_radians().tan();
    let cone_pts = sample(
        |u, v| {
            let (a, z) = (1.5 * u, 0.02 + 0.03 * v);
            Vector3::new(ta * z * a.cos(), ta * z * a.sin(), z)
        },
        &rot,
        t,
    );
    let cone = posed([1.0, 1.0, -ta * ta], [0.0; 3], 0.0, &rot, t);
    // Ellipsoid semi-axes 0.05, 0.03, 0.02.
    let (ea, eb, ec) = (0.05, 0.03, 0.02);
    let ell_pts = sample(
        |u, v| {
            let (th, ph) = (0.3 + 1.2 * u, 2.5 * v);
            Vector3::new(
                ea * th.sin() * ph.cos(),
                eb * th.sin() * ph.sin(),
                ec * th.cos(),
            )
        },
        &rot,
        t,
    );
    let ell = posed(
        [1.0 / (ea * ea), 1.0 / (eb * eb), 1.0 / (ec * ec)],
        [0.0; 3],
        -1.0,
        &rot,
        t,
    );
    for (name, pts, truth) in [
        ("sphere", sphere_pts, sphere),
        ("cylinder", cyl_pts, cyl),
        ("cone", cone_pts, cone),
        ("ellipsoid", ell_pts, ell),
    ] {
        let fit = fit_quadric_taubin(&pts).unwrap();
        let err = coeff_err(&coeffs(&fit), &coeffs(&truth));
        assert!(
            err < 1e-9,
            "{name}: max normalised coefficient error {err:e} >= 1e-9"
        );
        let dmax = pts.iter().map(|p| fit.distance(p)).fold(0.0, f64::max);
        assert!(dmax < 1e-9, "{name}: max exact residual {dmax:e} m >= 1e-9");
    }
}

/// Brute-force distance from dense parametric samples of the true surface.
fn brute(f: &dyn Fn(f64, f64) -> Vector3<f64>, p: &Point3<f64>, n: usize) -> f64 {
    let mut best = f64::INFINITY;
    for i in 0..=n {
        for j in 0..=n {
            let q = f(i as f64 / n as f64, j as f64 / n as f64);
            best = best.min((q - p.coords).norm());
        }
    }
    best
}

type Case<'a> = (
    &'a str,
    SurfaceModel,
    &'a dyn Fn(f64, f64) -> Vector3<f64>,
    f64,
);

#[test]
fn exact_distance_matches_brute_force() {
    let pi = std::f64::consts::PI;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    // Ellipsoid (0.05, 0.03, 0.02), cylinder r 0.02 about z, hyperboloid of one sheet, cone.
    let (ea, eb, ec) = (0.05, 0.03, 0.02);
    let ellipsoid = SurfaceModel::Quadric {
        coeffs: [
            1.0 / (ea * ea),
            1.0 / (eb * eb),
            1.0 / (ec * ec),
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            -1.0,
        ],
    };
    let ell_f = move |u: f64, v: f64| {
        let (th, ph) = (pi * u, 2.0 * pi * v);
        Vector3::new(
            ea * th.sin() * ph.cos(),
            eb * th.sin() * ph.sin(),
            ec * th.cos(),
        )
    };
    let cyl = SurfaceModel::cylinder(&Point3::origin(), &Vector3::z(), 0.02);
    let cyl_f = |u: f64, v: f64| {
        let a = 2.0 * pi * u;
        Vector3::new(0.02 * a.cos(), 0.02 * a.sin(), -0.1 + 0.2 * v)
    };
    // Hyperboloid x^2/a^2 + y^2/a^2 - z^2/c^2 = 1, a = 0.02, c = 0.03.
    let (ha, hc) = (0.02f64, 0.03f64);
    let hyp = SurfaceModel::Quadric {
        coeffs: [
            1.0 / (ha * ha),
            1.0 / (ha * ha),
            -1.0 / (hc * hc),
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            -1.0,
        ],
    };
    let hyp_f = move |u: f64, v: f64| {
        let (a, s) = (2.0 * pi * u, -2.0 + 4.0 * v);
        Vector3::new(
            ha * s.cosh() * a.cos(),
            ha * s.cosh() * a.sin(),
            hc * s.sinh(),
        )
    };
    let cases: [Case; 3] = [
        ("ellipsoid", ellipsoid, &ell_f, 0.04),
        ("cylinder", cyl, &cyl_f, 0.03),
        ("hyperboloid", hyp, &hyp_f, 0.03),
    ];
    for (name, s, f, box_half) in cases {
        for k in 0..40 {
            let p = Point3::new(
                rng.random_range(-box_half..box_half),
                rng.random_range(-box_half..box_half),
                rng.random_range(-box_half..box_half),
            );
            let cp = closest_point(&s, &p).unwrap();
            let b = brute(f, &p, 600);
            // Brute force over a 600 x 600 grid overestimates by at most ~ half the sample
            // spacing (<= 0.2 mm for these sizes); the exact value is never above it.
            assert!(
                cp.distance <= b + 1e-12,
                "{name} #{k}: exact {} > brute {}",
                cp.distance,
                b
            );
            assert!(
                b - cp.distance < 3e-4,
                "{name} #{k}: exact {} vs brute {}",
                cp.distance,
                b
            );
            assert!(
                s.sampson_distance(&cp.point) < 1e-12,
                "{name}: closest point off surface"
            );
            let along = (p - cp.point).normalize();
            if cp.distance > 1e-6 {
                assert!(
                    along.cross(&cp.normal).norm() < 1e-6,
                    "{name}: p - x not along the normal"
                );
            }
        }
    }
    // Degenerate stationary point: a point on the cylinder axis is at distance r.
    let cp = closest_point(&cyl, &Point3::new(0.0, 0.0, 0.05)).unwrap();
    assert!(
        (cp.distance - 0.02).abs() < 1e-12,
        "on-axis distance {}",
        cp.distance
    );
    // Sphere centre.
    let sph = SurfaceModel::sphere(&Point3::new(0.1, 0.2, 0.3), 0.05);
    let cp = closest_point(&sph, &Point3::new(0.1, 0.2, 0.3)).unwrap();
    assert!(
        (cp.distance - 0.05).abs() < 1e-12,
        "centre distance {}",
        cp.distance
    );
}

#[test]
fn degenerate_fits_are_typed_errors() {
    let line: Vec<_> = (0..20)
        .map(|i| Point3::new(i as f64 * 0.01, 0.0, 1.0))
        .collect();
    assert!(matches!(
        fit_plane(&line),
        Err(SegmentError::Degenerate { .. })
    ));
    assert!(matches!(
        fit_quadric_taubin(&line),
        Err(SegmentError::Degenerate { .. })
    ));
    let few: Vec<_> = (0..8)
        .map(|i| Point3::new(i as f64, (i * i) as f64, 1.0))
        .collect();
    assert!(matches!(
        fit_quadric_taubin(&few),
        Err(SegmentError::NotEnoughPoints {
            need: 9,
            got: 8,
            ..
        })
    ));
    assert!(matches!(
        fit_plane(&few[..2]),
        Err(SegmentError::NotEnoughPoints { .. })
    ));
    let nan = vec![Point3::new(f64::NAN, 0.0, 0.0); 12];
    assert!(fit_surface(&nan, &FitParams::default()).is_err());
    assert!(fit_surface(&line, &FitParams::default()).is_err());
}

#[test]
fn plane_versus_quadric_choice() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let noise = rand_distr::Normal::new(0.0, 0.5e-3).unwrap();
    use rand_distr::Distribution;
    // 30 x 30 mm plane patch at 1 mm spacing, 0.5 mm noise: a plane within 0.2 degrees.
    let n_true = Vector3::new(0.2, -0.1, -1.0).normalize();
    let (u, v) = (
        n_true.cross(&Vector3::x()).normalize(),
        n_true.cross(&Vector3::y()).normalize(),
    );
    let c = Point3::new(0.0, 0.0, 1.0);
    let pts: Vec<_> = (0..900)
        .map(|i| {
            c + u * ((i % 30) as f64 * 1e-3)
                + v * ((i / 30) as f64 * 1e-3)
                + n_true * noise.sample(&mut rng)
        })
        .collect();
    let fit = fit_surface(&pts, &FitParams::default()).unwrap();
    let SurfaceModel::Plane { normal, .. } = fit.model else {
        panic!("plane expected, got {:?}", fit.model)
    };
    let ang = normal.dot(&n_true).abs().min(1.0).acos().to_degrees();
    assert!(ang < 0.2, "plane normal error {ang} deg >= 0.2");
    // A 15 mm cylinder patch (120 degrees): a quadric.
    let cyl: Vec<_> = (0..900)
        .map(|i| {
            let a = 2.0 * std::f64::consts::PI / 3.0 * (i % 30) as f64 / 29.0;
            let r = 0.015 + noise.sample(&mut rng) * 0.2;
            Point3::new(r * a.cos(), r * a.sin(), 1.0 + (i / 30) as f64 * 1e-3)
        })
        .collect();
    let fit = fit_surface(&cyl, &FitParams::default()).unwrap();
    assert!(!fit.model.is_plane(), "cylinder patch fitted as a plane");
    let _ = rng.random::<u8>();
}
