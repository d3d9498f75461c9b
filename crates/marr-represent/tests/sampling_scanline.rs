//! Scan-line surface sampling (seed 000 Fig. 6): counts, positions, normals, labels.
#![allow(clippy::unwrap_used)]

mod egi_common;

use egi_common::*;
use marr_geom::{Point3, TriangleMesh, Vector3};
use marr_represent::egi::geodesic_sphere_mesh;
use marr_represent::sampling::*;

/// Barycentric coordinates of `p` in triangle `t` and its distance from the plane.
fn barycentric(t: &[Point3<f64>; 3], p: &Point3<f64>) -> ([f64; 3], f64) {
    let n = (t[1] - t[0]).cross(&(t[2] - t[0]));
    let a2 = n.norm();
    let n = n / a2;
    let dist = (p - t[0]).dot(&n);
    let b0 = (t[1] - p).cross(&(t[2] - p)).dot(&n) / a2;
    let b1 = (t[2] - p).cross(&(t[0] - p)).dot(&n) / a2;
    ([b0, b1, 1.0 - b0 - b1], dist)
}

#[test]
fn count_matches_area_over_resolution_squared() {
    // (mesh, h, tolerance): large faces give a perimeter error of about +-perimeter / (2 h)
    // points per face; triangles smaller than h get 0 or 1 point each, a Bernoulli count
    // with relative spread 1/sqrt(N) (1.1% for the 7,850 expected here, 3% is 2.7 sigma).
    // Measured deviations are printed: box +0.09%, small-triangle sphere -0.46%, coarse
    // sphere -0.14%, cylinder +0.23%.
    let cases: Vec<(&str, TriangleMesh, f64, f64)> = vec![
        ("box", box_mesh([0.3, 0.2, 0.1]), 0.002, 0.01),
        (
            "sphere (triangles smaller than h)",
            geodesic_sphere_mesh(6, 0.05).unwrap(),
            0.002,
            0.03,
        ),
        (
            "sphere (triangles larger than h)",
            geodesic_sphere_mesh(3, 0.05).unwrap(),
            0.001,
            0.01,
        ),
        ("cylinder", cylinder_mesh(0.02, 0.08, 64, 4), 0.0005, 0.01),
    ];
    for (name, m, h, tol) in &cases {
        let s = sample_surface(
            m,
            &SamplingParams {
                resolution_m: *h,
                ..Default::default()
            },
        )
        .unwrap();
        let expected = m.area() / (h * h);
        let rel = (s.cloud.len() as f64 - expected) / expected;
        eprintln!(
            "{name}: {} points, expected {expected:.1}, relative deviation {rel:+.4}",
            s.cloud.len()
        );
        assert!(
            rel.abs() < *tol,
            "{name}: {} points vs area/h^2 = {expected:.1} (tolerance {tol})",
            s.cloud.len()
        );
        assert_eq!(s.area_per_point, h * h);
    }
}

#[test]
fn points_lie_strictly_inside_their_triangles_with_interpolated_normals() {
    let m = geodesic_sphere_mesh(3, 0.05).unwrap();
    let s = sample_surface(
        &m,
        &SamplingParams {
            resolution_m: 0.002,
            ..Default::default()
        },
    )
    .unwrap();
    let normals = s.cloud.normals.as_ref().unwrap();
    let labels = s.cloud.labels.as_ref().unwrap();
    let vn = m.vertex_normals.as_ref().unwrap();
    for (i, p) in s.cloud.points.iter().enumerate() {
        let f = s.face_of_point[i] as usize;
        let t = m.triangle(f);
        let (b, dist) = barycentric(&t, p);
        assert!(
            dist.abs() < 1e-15,
            "point {i} is {dist} m off its face plane"
        );
        assert!(
            b.iter().all(|&x| x > 0.0 && x < 1.0),
            "point {i} barycentric {b:?}"
        );
        let [a, bb, c] = m.faces[f].map(|v| vn[v as usize]);
        let want = (a * b[0] + bb * b[1] + c * b[2]).normalize();
        assert!(
            (normals[i] - want).norm() < 1e-9,
            "normal {i} is the barycentric blend of vertex normals"
        );
        assert_eq!(
            labels[i], f as u32,
            "without face labels the label is the face index"
        );
    }
    // A point's interpolated normal is closer to the true sphere normal than the face normal
    // is on average (the point of interpolating).
    let fnorm = m.face_normals();
    let (mut e_interp, mut e_face) = (0.0, 0.0);
    for (i, p) in s.cloud.points.iter().enumerate() {
        let truth = p.coords.normalize();
        e_interp += normals[i].angle(&truth);
        e_face += fnorm[s.face_of_point[i] as usize].angle(&truth);
    }
    assert!(
        e_interp < 0.5 * e_face,
        "interpolated normals err {e_interp}, face normals {e_face}"
    );
}

#[test]
fn no_duplicates_deterministic_and_labelled() {
    let m = cylinder_mesh(0.02, 0.08, 32, 2);
    let p = SamplingParams {
        resolution_m: 0.001,
        seed: 7,
        ..Default::default()
    };
    let a = sample_surface(&m, &p).unwrap();
    let b = sample_surface(&m, &p).unwrap();
    assert_eq!(a.cloud.points, b.cloud.points, "same seed, same points");
    let mut keys: Vec<[i64; 3]> = a
        .cloud
        .points
        .iter()
        .map(|q| [q.x, q.y, q.z].map(|c| (c * 1e9).round() as i64))
        .collect();
    keys.sort();
    let n = keys.len();
    keys.dedup();
    assert_eq!(keys.len(), n, "no two points within 1 nm of each other");
    let labels = a.cloud.labels.as_ref().unwrap();
    let fl = m.face_labels.as_ref().unwrap();
    assert!(
        a.face_of_point
            .iter()
            .zip(labels)
            .all(|(&f, &l)| fl[f as usize] == l),
        "labels are face labels"
    );
    // Caps are labelled 1 and 2 and hold normals +-z (no vertex normals: face normals).
    let normals = a.cloud.normals.as_ref().unwrap();
    for (i, &l) in labels.iter().enumerate() {
        match l {
            1 => assert!((normals[i] - Vector3::z()).norm() < 1e-12),
            2 => assert!((normals[i] + Vector3::z()).norm() < 1e-12),
            _ => assert!(normals[i].z.abs() < 1e-12),
        }
    }
    let c = sample_surface(&m, &SamplingParams { seed: 8, ..p }).unwrap();
    assert_ne!(
        c.cloud.points, a.cloud.points,
        "another seed shifts the lattices"
    );
}

#[test]
fn bad_parameters_are_errors() {
    let m = box_mesh([1.0, 1.0, 1.0]);
    assert!(matches!(
        sample_surface(
            &m,
            &SamplingParams {
                resolution_m: 0.0,
                ..Default::default()
            }
        ),
        Err(SamplingError::InvalidParameter { .. })
    ));
    assert!(matches!(
        sample_surface(
            &m,
            &SamplingParams {
                resolution_m: f64::NAN,
                ..Default::default()
            }
        ),
        Err(SamplingError::InvalidParameter { .. })
    ));
    assert!(matches!(
        sample_surface(
            &m,
            &SamplingParams {
                resolution_m: 1e-6,
                ..Default::default()
            }
        ),
        Err(SamplingError::TooManyPoints { .. })
    ));
    let mut nan = m.clone();
    nan.vertices[0].x = f64::NAN;
    assert!(
        matches!(
            sample_surface(
                &nan,
                &SamplingParams {
                    resolution_m: 0.1,
                    ..Default::default()
                }
            ),
            Err(SamplingError::TooManyPoints { .. })
        ),
        "a NaN area is refused, not allocated"
    );
}
