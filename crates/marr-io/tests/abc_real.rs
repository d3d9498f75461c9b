//! The ABC sample's features YAML: counts from PROVENANCE.md, units (mm -> m) and the
//! implicit coefficients against the frames.
#![allow(clippy::unwrap_used)]

use marr_io::abc::{read_features, read_features_path, AbcCurveKind, AbcSurfaceKind};
use marr_io::{IoError, Location};
use nalgebra::{Matrix3, Point3, Vector3};

const YML: &str = "abc-sample/00000050_80d90bfdd2e74e709956122a_features_000.yml";

#[test]
fn counts_match_provenance() {
    let Some(path) = marr_testkit::data_path(YML) else {
        return;
    };
    let f = read_features_path(&path).unwrap();
    assert_eq!(f.surfaces.len(), 43);
    let planes = f
        .surfaces
        .iter()
        .filter(|s| s.kind == AbcSurfaceKind::Plane)
        .count();
    let cyls = f
        .surfaces
        .iter()
        .filter(|s| s.kind == AbcSurfaceKind::Cylinder)
        .count();
    assert_eq!((planes, cyls), (20, 23));
    assert_eq!(f.curves.len(), 106);
    let n = |k: AbcCurveKind| f.curves.iter().filter(|c| c.kind == k).count();
    assert_eq!(
        (
            n(AbcCurveKind::Line),
            n(AbcCurveKind::Circle),
            n(AbcCurveKind::BSpline)
        ),
        (52, 47, 7)
    );
    assert_eq!(f.curves.iter().filter(|c| c.sharp).count(), 77);
    // First curve: circle of radius 17.5145949 mm centred at (0, -3.175, 0) mm.
    let c0 = &f.curves[0];
    assert!((c0.radius.unwrap() - 0.0175145949).abs() < 1e-15);
    assert!((c0.location.unwrap() - Point3::new(0.0, -0.003175, 0.0)).norm() < 1e-15);
    assert!(f.surfaces[0].obj_face_count > 0);
}

#[test]
fn quadric_coefficients_describe_the_same_cylinder() {
    let Some(path) = marr_testkit::data_path(YML) else {
        return;
    };
    let f = read_features_path(&path).unwrap();
    let mut checked = 0;
    for s in f
        .surfaces
        .iter()
        .filter(|s| s.kind == AbcSurfaceKind::Cylinder)
    {
        let q = &s.coefficients;
        assert_eq!(q.len(), 10);
        let a = Matrix3::new(q[0], q[3], q[4], q[3], q[1], q[5], q[4], q[5], q[2]);
        let b = Vector3::new(q[6], q[7], q[8]);
        let eval = |p: &Point3<f64>| p.coords.dot(&(a * p.coords)) + 2.0 * b.dot(&p.coords) + q[9];
        let grad = |p: &Point3<f64>| 2.0 * (a * p.coords + b);
        let (loc, x, y, z, r) = (
            s.location.unwrap(),
            s.x_axis.unwrap(),
            s.y_axis.unwrap(),
            s.z_axis.unwrap(),
            s.radius.unwrap(),
        );
        for k in 0..12 {
            let t = k as f64 * 0.5;
            let h = (k as f64 - 6.0) * 0.004;
            let on = loc + x * (r * t.cos()) + y * (r * t.sin()) + z * h;
            // First-order distance |f| / |grad f| in metres.
            let d = eval(&on).abs() / grad(&on).norm();
            assert!(
                d < 1e-9,
                "quadric distance {d} m at a frame point, tolerance 1e-9 m"
            );
            let off = loc + x * (2.0 * r * t.cos()) + y * (2.0 * r * t.sin());
            let d_off = eval(&off).abs() / grad(&off).norm();
            assert!(
                d_off > 0.3 * r,
                "a point at 2r must be off the quadric: {d_off} m, r = {r} m"
            );
        }
        checked += 1;
    }
    assert_eq!(checked, 23);
    // The first cylinder per PROVENANCE: radius 0.882 mm about a y-parallel axis through
    // (23.147, *, -1.197) mm.
    let c = f
        .surfaces
        .iter()
        .find(|s| s.kind == AbcSurfaceKind::Cylinder)
        .unwrap();
    assert!((c.radius.unwrap() - 0.8819722e-3).abs() < 1e-12);
    assert!(c.z_axis.unwrap().cross(&Vector3::y()).norm() < 1e-12);
    let l = c.location.unwrap();
    assert!((l.x - 0.0231470415124478).abs() < 1e-12 && (l.z + 0.00119672231111725).abs() < 1e-12);
}

#[test]
fn plane_coefficients_match_frames() {
    let Some(path) = marr_testkit::data_path(YML) else {
        return;
    };
    let f = read_features_path(&path).unwrap();
    for s in f
        .surfaces
        .iter()
        .filter(|s| s.kind == AbcSurfaceKind::Plane)
    {
        let q = &s.coefficients;
        let n = Vector3::new(q[0], q[1], q[2]);
        let loc = s.location.unwrap();
        assert!(
            n.cross(&s.z_axis.unwrap()).norm() < 1e-9,
            "plane normal parallel to z_axis"
        );
        let d = (n.dot(&loc.coords) + q[3]).abs() / n.norm();
        assert!(d < 1e-12, "location off its plane by {d} m");
    }
}

#[test]
fn malformed_yaml_is_a_parse_error_with_a_line() {
    let bad = b"surfaces:\n- type: Plane\n  location: [0.0, 1.0\n  z_axis: [0, 0, 1]\n";
    match read_features(bad, "bad.yml".as_ref()) {
        Err(IoError::Parse {
            location: Location::Line(l),
            ..
        }) => assert!(l >= 3, "line {l}"),
        other => panic!("expected a parse error with a line, got {other:?}"),
    }
    let short = b"surfaces:\n- type: Plane\n  location: [0.0, 1.0]\n";
    assert!(matches!(
        read_features(short, "s.yml".as_ref()),
        Err(IoError::Parse { .. })
    ));
    let untyped = b"surfaces:\n- location: [0.0, 1.0, 2.0]\n";
    assert!(matches!(
        read_features(untyped, "u.yml".as_ref()),
        Err(IoError::Parse { .. })
    ));
}
