//! NURBS evaluation, curvature, knot insertion and validation against exact geometry.
#![allow(clippy::unwrap_used)]

use marr_geom::nurbs::{construct, NurbsCurve, NurbsSurface, ParametricSurface};
use marr_geom::{GeomError, Point3, Vector3};
use proptest::prelude::*;

fn lcg(seed: &mut u64) -> f64 {
    *seed = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*seed >> 11) as f64) / ((1u64 << 53) as f64)
}

#[test]
fn sphere_points_and_curvature_are_exact() {
    let c = Point3::new(0.1, -0.2, 0.3);
    let r = 0.05;
    let s = construct::sphere(c, r).unwrap();
    let mut seed = 7;
    for _ in 0..2000 {
        let u = lcg(&mut seed);
        let v = 0.01 + 0.98 * lcg(&mut seed);
        let p = s.eval(u, v);
        assert!(
            ((p - c).norm() - r).abs() < 1e-12,
            "|p - c| = {} vs r = {r} at ({u}, {v})",
            (p - c).norm()
        );
        let k = s.principal_curvatures(u, v);
        assert!(
            (k.gaussian * r * r - 1.0).abs() < 1e-9,
            "K r^2 = {} at ({u},{v})",
            k.gaussian * r * r
        );
        assert!((k.mean * r - 1.0).abs() < 1e-9, "H r = {}", k.mean * r);
        assert!((k.k1 * r - 1.0).abs() < 1e-7 && (k.k2 * r - 1.0).abs() < 1e-7);
        let outward = (p - c) / r;
        assert!(
            (k.normal - outward).norm() < 1e-9,
            "normal must point outward"
        );
    }
    // End knots and poles evaluate exactly.
    for (u, v) in [(0.0, 0.0), (1.0, 1.0), (0.0, 0.5), (1.0, 0.5), (0.25, 1.0)] {
        let p = s.eval(u, v);
        assert!(((p - c).norm() - r).abs() < 1e-12);
    }
    assert!((s.eval(0.3, 1.0) - (c + Vector3::new(0.0, 0.0, r))).norm() < 1e-15);
}

#[test]
fn cylinder_and_torus_curvature() {
    let r = 0.02;
    let axis = Vector3::new(1.0, 2.0, -0.5).normalize();
    let base = Point3::new(0.3, 0.0, 0.1);
    let cyl = construct::cylinder(base, nalgebra::Unit::new_normalize(axis), r, 0.1).unwrap();
    let mut seed = 11;
    for _ in 0..1000 {
        let (u, v) = (lcg(&mut seed), lcg(&mut seed));
        let k = cyl.principal_curvatures(u, v);
        assert!(
            (k.mean - 1.0 / (2.0 * r)).abs() * r < 1e-9,
            "H = {}",
            k.mean
        );
        assert!(k.gaussian.abs() * r * r < 1e-9, "K = {}", k.gaussian);
        assert!((k.k1 * r - 1.0).abs() < 1e-9 && (k.k2 * r).abs() < 1e-9);
        // k2 runs along the axis, k1 around it.
        assert!(k.dir2.dot(&axis).abs() > 1.0 - 1e-9, "dir2 along the axis");
        let p = cyl.eval(u, v);
        let radial = (p - base) - axis * (p - base).dot(&axis);
        assert!((radial.norm() - r).abs() < 1e-12);
    }
    let (big, small) = (0.1, 0.03);
    let t = construct::torus(Point3::origin(), Vector3::z_axis(), big, small).unwrap();
    for _ in 0..1000 {
        let (u, v) = (lcg(&mut seed), lcg(&mut seed));
        let p = t.eval(u, v);
        let rho = (p.x * p.x + p.y * p.y).sqrt();
        let dist_tube = ((rho - big).powi(2) + p.z * p.z).sqrt();
        assert!(
            (dist_tube - small).abs() < 1e-12,
            "torus point off the tube"
        );
        let cos_phi = (rho - big) / small;
        let k_exact = cos_phi / (small * (big + small * cos_phi));
        let k = t.principal_curvatures(u, v);
        assert!(
            (k.gaussian - k_exact).abs() < 1e-9 * k_exact.abs().max(1.0 / (small * big)),
            "torus K {} vs {k_exact}",
            k.gaussian
        );
        let h_exact = (big + 2.0 * small * cos_phi) / (2.0 * small * (big + small * cos_phi));
        assert!((k.mean - h_exact).abs() < 1e-8 * h_exact.abs().max(1.0 / small));
    }
}

fn random_surface(seed: &mut u64) -> NurbsSurface {
    let (pu, pv) = (3, 2);
    let (nu, nv) = (6, 5);
    let knots = |p: usize, n: usize, seed: &mut u64| {
        let mut k = vec![0.0; p + 1];
        let mut interior: Vec<f64> = (0..n - p - 1).map(|_| 0.1 + 0.8 * lcg(seed)).collect();
        interior.sort_by(f64::total_cmp);
        k.extend(interior);
        k.extend(std::iter::repeat_n(1.0, p + 1));
        k
    };
    let ku = knots(pu, nu, seed);
    let kv = knots(pv, nv, seed);
    let mut control = Vec::new();
    let mut weights = Vec::new();
    for i in 0..nu {
        for j in 0..nv {
            control.push(Point3::new(
                i as f64 * 0.1,
                j as f64 * 0.1,
                0.05 * (lcg(seed) - 0.5),
            ));
            weights.push(0.5 + lcg(seed));
        }
    }
    NurbsSurface::try_new(pu, pv, ku, kv, control, weights).unwrap()
}

#[test]
fn derivatives_match_central_differences() {
    let mut seed = 3;
    let surfaces = [
        random_surface(&mut seed),
        construct::torus(Point3::origin(), Vector3::z_axis(), 0.1, 0.04).unwrap(),
        construct::sphere(Point3::origin(), 1.0).unwrap(),
    ];
    let h = 1e-5;
    for s in &surfaces {
        for _ in 0..200 {
            let u = 0.05 + 0.9 * lcg(&mut seed);
            let v = 0.05 + 0.9 * lcg(&mut seed);
            let d = s.derivatives(u, v);
            let du = (s.eval(u + h, v) - s.eval(u - h, v)) / (2.0 * h);
            let dv = (s.eval(u, v + h) - s.eval(u, v - h)) / (2.0 * h);
            let fd = |a: f64, b: f64| s.derivatives(a, b);
            let duu = (fd(u + h, v).su - fd(u - h, v).su) / (2.0 * h);
            let duv = (fd(u, v + h).su - fd(u, v - h).su) / (2.0 * h);
            let dvv = (fd(u, v + h).sv - fd(u, v - h).sv) / (2.0 * h);
            let scale = 1.0 + d.su.norm() + d.sv.norm();
            // Central differences are O(h^2) = 1e-10 relative; knots inside (u-h, u+h) add
            // a kink for cubic second derivatives, so allow 1e-5 relative there.
            assert!(
                (du - d.su).norm() < 1e-6 * scale,
                "su {:?} vs {:?}",
                d.su,
                du
            );
            assert!((dv - d.sv).norm() < 1e-6 * scale, "sv");
            let s2 = 1.0 + d.suu.norm() + d.svv.norm() + d.suv.norm();
            assert!(
                (duu - d.suu).norm() < 1e-4 * s2,
                "suu {:?} vs {duu:?}",
                d.suu
            );
            assert!((duv - d.suv).norm() < 1e-4 * s2, "suv");
            assert!((dvv - d.svv).norm() < 1e-4 * s2, "svv");
        }
    }
}

fn max_gap(a: &NurbsSurface, b: &NurbsSurface, seed: &mut u64) -> f64 {
    let mut worst: f64 = 0.0;
    for k in 0..400 {
        let (u, v) = if k < 4 {
            ((k & 1) as f64, (k >> 1) as f64)
        } else {
            (lcg(seed), lcg(seed))
        };
        worst = worst.max((a.eval(u, v) - b.eval(u, v)).norm());
    }
    worst
}

#[test]
fn knot_insertion_split_and_bezier_preserve_the_surface() {
    let mut seed = 5;
    let s = random_surface(&mut seed);
    let t = s
        .insert_knot_u(0.37, 2)
        .unwrap()
        .insert_knot_v(0.61, 1)
        .unwrap();
    assert_eq!(t.count_u(), s.count_u() + 2);
    assert!(
        max_gap(&s, &t, &mut seed) < 1e-12,
        "insertion moved the surface"
    );
    let r = s
        .refine_u(&[0.2, 0.5, 0.8])
        .unwrap()
        .refine_v(&[0.3, 0.7])
        .unwrap();
    assert!(max_gap(&s, &r, &mut seed) < 1e-12);
    let (a, b) = s.split_u(0.42).unwrap();
    for _ in 0..200 {
        let (x, v) = (lcg(&mut seed), lcg(&mut seed));
        let pa = a.eval(0.42 * x, v);
        let pb = b.eval(0.42 + 0.58 * x, v);
        assert!((pa - s.eval(0.42 * x, v)).norm() < 1e-12);
        assert!((pb - s.eval(0.42 + 0.58 * x, v)).norm() < 1e-12);
    }
    let sphere = construct::sphere(Point3::origin(), 0.3).unwrap();
    let pieces = sphere.to_bezier_patches().unwrap();
    assert_eq!(
        pieces.len(),
        4 * 2,
        "4 quarter circles x 2 half semicircles"
    );
    for piece in &pieces {
        assert_eq!(piece.count_u(), 3);
        assert_eq!(piece.count_v(), 3);
        let (du, dv) = piece.domain();
        for _ in 0..50 {
            let u = du[0] + (du[1] - du[0]) * lcg(&mut seed);
            let v = dv[0] + (dv[1] - dv[0]) * lcg(&mut seed);
            assert!((piece.eval(u, v) - sphere.eval(u, v)).norm() < 1e-12);
        }
    }
    // Reversal and transposition are reparametrisations.
    let rv = s.reverse_u();
    let tr = s.transpose();
    for _ in 0..100 {
        let (u, v) = (lcg(&mut seed), lcg(&mut seed));
        assert!((rv.eval(1.0 - u, v) - s.eval(u, v)).norm() < 1e-12);
        assert!((tr.eval(v, u) - s.eval(u, v)).norm() < 1e-12);
    }
}

#[test]
fn curve_insertion_and_split() {
    let c = construct::circle(Point3::new(1.0, 2.0, 3.0), Vector3::x(), Vector3::y(), 0.5).unwrap();
    let d = c.insert_knot(0.1, 2).unwrap().refine(&[0.6, 0.9]).unwrap();
    let (l, r) = c.split(0.4).unwrap();
    for k in 0..=200 {
        let t = k as f64 / 200.0;
        let p = c.eval(t);
        assert!(((p - Point3::new(1.0, 2.0, 3.0)).norm() - 0.5).abs() < 1e-12);
        assert!((d.eval(t) - p).norm() < 1e-12);
        if t <= 0.4 {
            assert!((l.eval(t) - p).norm() < 1e-12);
        } else {
            assert!((r.eval(t) - p).norm() < 1e-12);
        }
    }
    let cd = c.derivatives(0.3);
    let h = 1e-6;
    let fd = (c.eval(0.3 + h) - c.eval(0.3 - h)) / (2.0 * h);
    assert!((fd - cd.d1).norm() < 1e-6 * cd.d1.norm());
}

#[test]
fn disk_is_a_fold_free_exact_disk() {
    let d = construct::disk(Point3::new(0.0, 0.0, 1.0), Vector3::x(), Vector3::y(), 0.2).unwrap();
    for k in 0..=100 {
        let t = k as f64 / 100.0;
        for (u, v) in [(t, 0.0), (t, 1.0), (0.0, t), (1.0, t)] {
            let p = d.eval(u, v);
            assert!(((p.x * p.x + p.y * p.y).sqrt() - 0.2).abs() < 1e-12);
            assert!((p.z - 1.0).abs() < 1e-15);
        }
        for j in 0..=100 {
            let dd = d.derivatives(t, j as f64 / 100.0);
            let jac = dd.su.cross(&dd.sv).z;
            assert!(jac > 0.0, "disk parametrisation folds at ({t}, {j})");
        }
    }
}

#[test]
fn invalid_input_gives_typed_errors() {
    let p = vec![Point3::origin(); 4];
    let k = vec![0.0, 0.0, 1.0, 1.0];
    let e = NurbsSurface::try_new(
        1,
        1,
        vec![0.0, 1.0, 0.5, 1.0],
        k.clone(),
        p.clone(),
        vec![1.0; 4],
    );
    assert!(
        matches!(e, Err(GeomError::InvalidKnotVector { direction: "u", .. })),
        "{e:?}"
    );
    // Three v knots imply one control point: too few for degree 1.
    let e = NurbsSurface::try_new(
        1,
        1,
        k.clone(),
        vec![0.0, 0.0, 1.0],
        p.clone(),
        vec![1.0; 4],
    );
    assert!(
        matches!(
            e,
            Err(GeomError::InvalidParameter {
                name: "control",
                ..
            })
        ),
        "{e:?}"
    );
    let e = NurbsSurface::try_new(
        1,
        1,
        k.clone(),
        k.clone(),
        p.clone(),
        vec![1.0, 0.0, 1.0, 1.0],
    );
    assert_eq!(
        e,
        Err(GeomError::InvalidWeight {
            index: 1,
            value: 0.0
        })
    );
    let e = NurbsSurface::try_new(
        1,
        1,
        k.clone(),
        k.clone(),
        p.clone(),
        vec![1.0, 1.0, -2.0, 1.0],
    );
    assert!(matches!(e, Err(GeomError::InvalidWeight { index: 2, .. })));
    let mut bad = p.clone();
    bad[3].y = f64::NAN;
    let e = NurbsSurface::try_new(1, 1, k.clone(), k.clone(), bad, vec![1.0; 4]);
    assert_eq!(e, Err(GeomError::NonFinite { index: 3 }));
    let e = NurbsSurface::try_new(1, 1, k.clone(), k.clone(), p[..3].to_vec(), vec![1.0; 3]);
    assert!(matches!(
        e,
        Err(GeomError::LengthMismatch {
            expected: 4,
            got: 3,
            ..
        })
    ));
    let e = NurbsSurface::try_new(
        0,
        1,
        vec![0.0, 1.0],
        k.clone(),
        p[..2].to_vec(),
        vec![1.0; 2],
    );
    assert!(
        matches!(e, Err(GeomError::InvalidParameter { .. })),
        "{e:?}"
    );
    // Interior multiplicity above the degree.
    let e = NurbsCurve::try_new(
        2,
        vec![0.0, 0.0, 0.0, 0.5, 0.5, 0.5, 1.0, 1.0, 1.0],
        vec![Point3::origin(); 6],
        vec![1.0; 6],
    );
    assert!(
        matches!(
            e,
            Err(GeomError::InvalidKnotVector {
                direction: "curve",
                ..
            })
        ),
        "{e:?}"
    );
    let e = NurbsCurve::try_new(
        1,
        vec![0.0, 0.0, f64::NAN, 1.0],
        vec![Point3::origin(); 2],
        vec![1.0; 2],
    );
    assert!(matches!(e, Err(GeomError::InvalidKnotVector { .. })));
    // Knot insertion outside the domain or beyond the degree.
    let s = construct::sphere(Point3::origin(), 1.0).unwrap();
    assert!(s.insert_knot_u(1.5, 1).is_err());
    assert!(
        s.insert_knot_u(0.25, 1).is_err(),
        "0.25 already has multiplicity 2 = degree"
    );
    assert!(s.split_u(0.0).is_err());
    // NaN parameters evaluate to NaN instead of panicking.
    assert!(s.eval(f64::NAN, 0.5).x.is_nan());
    assert!(construct::sphere(Point3::origin(), -1.0).is_err());
    assert!(construct::torus(Point3::origin(), Vector3::z_axis(), 0.1, 0.2).is_err());
}

#[test]
fn closest_point_recovers_the_foot_point() {
    let t = construct::torus(Point3::origin(), Vector3::z_axis(), 0.1, 0.03).unwrap();
    let mut seed = 17;
    for _ in 0..300 {
        let (u, v) = (0.05 + 0.9 * lcg(&mut seed), 0.05 + 0.9 * lcg(&mut seed));
        let p = t.eval(u, v);
        let n = t.normal(u, v);
        let q = p + n * 0.004;
        let cp = t.closest_point(&q, [u + 0.01, v - 0.01]);
        assert!(
            (cp.distance - 0.004).abs() < 1e-10,
            "distance {}",
            cp.distance
        );
        assert!((cp.point - p).norm() < 1e-9);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn garbage_never_panics(
        pu in 0usize..5, pv in 0usize..5,
        ku in proptest::collection::vec(prop_oneof![-2.0f64..2.0, Just(f64::NAN), Just(0.0), Just(1.0)], 0..12),
        kv in proptest::collection::vec(prop_oneof![-2.0f64..2.0, Just(f64::INFINITY), Just(0.0), Just(1.0)], 0..12),
        n in 0usize..40,
        w in prop_oneof![Just(1.0f64), Just(0.0), Just(-1.0), Just(f64::NAN), 0.01f64..3.0],
        u in -1.0f64..2.0, v in -1.0f64..2.0,
    ) {
        let mut ku = ku;
        let mut kv = kv;
        // Half the cases: sorted knots, so validation goes deeper.
        if n % 2 == 0 {
            ku.sort_by(f64::total_cmp);
            kv.sort_by(f64::total_cmp);
        }
        let control: Vec<Point3<f64>> = (0..n).map(|i| Point3::new(i as f64, (i * i) as f64, 0.0)).collect();
        let mut weights = vec![1.0; n];
        if n > 2 { weights[n / 2] = w; }
        if let Ok(s) = NurbsSurface::try_new(pu, pv, ku.clone(), kv, control.clone(), weights.clone()) {
            let d = s.derivatives(u, v);
            prop_assert!(d.p.x.is_finite());
            let _ = s.principal_curvatures(u, v);
            let _ = s.insert_knot_u(u, 1);
            let _ = s.split_v(v);
            let _ = s.to_bezier_patches();
        }
        if let Ok(c) = NurbsCurve::try_new(pu, ku, control, weights) {
            prop_assert!(c.eval(u).x.is_finite());
            let _ = c.split(u);
        }
    }

    #[test]
    fn insertion_preserves_random_surfaces(seed in 0u64..10_000, u in 0.01f64..0.99, v in 0.01f64..0.99, times in 1usize..3) {
        let mut s = seed;
        let surf = random_surface(&mut s);
        let a = surf.insert_knot_u(u, times.min(3 - surf.knots_u().iter().filter(|&&k| k == u).count()));
        if let Ok(a) = a {
            let b = a.insert_knot_v(v, 1).unwrap();
            for _ in 0..50 {
                let (x, y) = (lcg(&mut s), lcg(&mut s));
                prop_assert!((b.eval(x, y) - surf.eval(x, y)).norm() < 1e-12);
            }
        }
    }
}
