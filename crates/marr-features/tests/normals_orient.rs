//! Orientation: MST propagation (Hoppe et al. 1992) makes closed clouds point outward and
//! open surfaces consistent after random sign flips; viewpoint orientation faces the sensor.

use marr_features::normals::{
    estimate_normals, Neighborhood, NormalParams, Orientation, OrientationUsed,
};
use marr_features::orient::{orient_by_propagation, PropagationParams};
use marr_geom::{Point3, PointCloud, Vector3};

fn lcg(seed: u64) -> impl FnMut() -> f64 {
    let mut s = seed;
    move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Fibonacci sphere of radius 0.5 m centred at (1, 2, 3).
fn sphere(n: usize) -> (Vec<Point3<f64>>, Point3<f64>) {
    let c = Point3::new(1.0, 2.0, 3.0);
    let pts = (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let a = i as f64 * 2.399_963_229_728_653;
            let r = (1.0 - z * z).sqrt();
            c + Vector3::new(r * a.cos(), r * a.sin(), z) * 0.5
        })
        .collect();
    (pts, c)
}

/// Bumpy torus (ring radius 1 m, tube radius 0.35 m modulated by 10 %), with the direction
/// from the tube's core circle as the outward reference.
fn bumpy_torus(nu: usize, nv: usize) -> (Vec<Point3<f64>>, Vec<Vector3<f64>>) {
    let (mut pts, mut out) = (Vec::new(), Vec::new());
    for i in 0..nu {
        for j in 0..nv {
            let u = std::f64::consts::TAU * (i as f64 + 0.5 * (j % 2) as f64) / nu as f64;
            let v = std::f64::consts::TAU * j as f64 / nv as f64;
            let r = 0.35 * (1.0 + 0.1 * (5.0 * u).sin() * (3.0 * v).sin());
            let core = Vector3::new(u.cos(), u.sin(), 0.0);
            let radial = Vector3::new(v.cos() * u.cos(), v.cos() * u.sin(), v.sin());
            pts.push(Point3::from(core + radial * r));
            out.push(radial);
        }
    }
    (pts, out)
}

#[test]
fn propagation_makes_sphere_outward_after_random_flips() {
    let (pts, c) = sphere(3000);
    let mut r = lcg(4);
    // True normals, perturbed by up to ~3 degrees and flipped at random (half of them).
    let mut normals: Vec<Vector3<f64>> = pts
        .iter()
        .map(|p| {
            let n = ((p - c) + Vector3::new(r() - 0.5, r() - 0.5, r() - 0.5) * 0.05).normalize();
            if r() < 0.5 {
                -n
            } else {
                n
            }
        })
        .collect();
    let rep = orient_by_propagation(&pts, &mut normals, &PropagationParams::default())
        .expect("propagate");
    assert_eq!(rep.components, 1, "a dense sphere is one component");
    let inward = normals
        .iter()
        .zip(&pts)
        .filter(|(n, p)| n.dot(&(*p - c)) <= 0.0)
        .count();
    assert_eq!(
        inward, 0,
        "all 3000 sphere normals point outward after propagation"
    );
    assert!(
        rep.flipped > 1000,
        "about half were flipped: {}",
        rep.flipped
    );
}

#[test]
fn estimated_normals_on_bumpy_torus_point_outward() {
    let (pts, radial) = bumpy_torus(160, 48);
    let cloud = PointCloud::from_points(pts);
    let params = NormalParams {
        neighborhood: Neighborhood::Knn(12),
        ..Default::default()
    };
    let r = estimate_normals(&cloud, &params).expect("normals");
    let OrientationUsed::Propagated(rep) = &r.orientation_used else {
        panic!("no viewpoint: Auto must propagate");
    };
    assert_eq!(rep.components, 1);
    let inward = r
        .normals
        .iter()
        .zip(&radial)
        .filter(|(n, o)| n.dot(o) <= 0.0)
        .count();
    assert_eq!(
        inward,
        0,
        "all {} bumpy-torus normals point outward",
        cloud.len()
    );
}

#[test]
fn propagation_is_consistent_on_noisy_open_surface_and_separate_components() {
    let mut r = lcg(8);
    // Noisy wavy sheet z = 0.05 sin(8x) cos(6y) and, 5 m away, a second sheet: two components.
    let mut pts = Vec::new();
    for sheet in 0..2 {
        for _ in 0..4000 {
            let (x, y) = (r() - 0.5, r() - 0.5);
            let z = 0.05 * (8.0 * x).sin() * (6.0 * y).cos() + 0.001 * (r() - 0.5);
            pts.push(Point3::new(x + 5.0 * sheet as f64, y, z));
        }
    }
    let cloud = PointCloud::from_points(pts);
    let params = NormalParams {
        orientation: Orientation::Propagate { k: 10 },
        ..Default::default()
    };
    let res = estimate_normals(&cloud, &params).expect("normals");
    let OrientationUsed::Propagated(rep) = &res.orientation_used else {
        panic!("propagated")
    };
    assert_eq!(
        rep.components, 2,
        "two separated sheets are two components, each seeded"
    );
    for sheet in 0..2 {
        let nz: Vec<f64> = res.normals[sheet * 4000..(sheet + 1) * 4000]
            .iter()
            .map(|n| n.z)
            .collect();
        let up = nz.iter().filter(|&&z| z > 0.0).count();
        assert!(
            up == 0 || up == 4000,
            "sheet {sheet}: consistent orientation, {up} of 4000 up"
        );
    }
    // With random flips applied afterwards, propagation restores consistency.
    let mut flipped = res.normals.clone();
    for n in flipped.iter_mut() {
        if r() < 0.3 {
            *n = -*n;
        }
    }
    orient_by_propagation(&cloud.points, &mut flipped, &PropagationParams { k: 10 })
        .expect("propagate");
    let agree = flipped
        .iter()
        .zip(&res.normals)
        .filter(|(a, b)| a.dot(b) > 0.0)
        .count();
    assert_eq!(
        agree, 8000,
        "propagation after 30% random flips reproduces the consistent field"
    );
}

#[test]
fn viewpoint_orientation_faces_sensor() {
    let mut r = lcg(1);
    let pts: Vec<Point3<f64>> = (0..2000)
        .map(|_| Point3::new(r() - 0.5, r() - 0.5, 2.0 + 0.1 * (r() - 0.5) * 0.01))
        .collect();
    let vp = Point3::new(0.3, -0.2, 0.0);
    let cloud = PointCloud::from_points(pts);
    let params = NormalParams {
        orientation: Orientation::Viewpoint(vp),
        ..Default::default()
    };
    let res = estimate_normals(&cloud, &params).expect("normals");
    assert!(
        res.normals
            .iter()
            .zip(&cloud.points)
            .all(|(n, p)| n.dot(&(vp - p)) >= 0.0),
        "every normal faces the viewpoint"
    );
    let err = estimate_normals(
        &cloud,
        &NormalParams {
            orientation: Orientation::SensorOfCloud,
            ..Default::default()
        },
    );
    assert!(
        err.is_err(),
        "SensorOfCloud without cloud.viewpoint is an error"
    );
}
