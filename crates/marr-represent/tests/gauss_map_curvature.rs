//! Gauss-map curvature on polygons (seed 000 "Surface curvature representation").
#![allow(clippy::unwrap_used)]

mod egi_common;

use egi_common::*;
use marr_represent::egi::geodesic_sphere_mesh;
use marr_represent::gauss_map::*;
use std::f64::consts::PI;

#[test]
fn sphere_has_k_one_over_r_squared() {
    let r = 0.05;
    let m = geodesic_sphere_mesh(5, r).unwrap();
    let k = gauss_map_curvature(&m, &GaussMapParams::default()).unwrap();
    let total: f64 = k.vertex_gauss_map_area.iter().sum();
    assert!(
        (total - 4.0 * PI).abs() < 1e-9,
        "Gauss-Bonnet: total Gauss-map area {total} = 4 pi"
    );
    let truth = 1.0 / (r * r);
    let err = |x: &f64| (x / truth - 1.0).abs();
    // The 12 icosahedron vertices (0..12, valence 5) against the rest (valence 6).
    let worst5 = k.vertex_gaussian[..12].iter().map(err).fold(0.0, f64::max);
    let worst6 = k.vertex_gaussian[12..].iter().map(err).fold(0.0, f64::max);
    let mean_v =
        k.vertex_gaussian.iter().sum::<f64>() / k.vertex_gaussian.len() as f64 / truth - 1.0;
    let worst_f = k.face_gaussian.iter().map(err).fold(0.0, f64::max);
    eprintln!("sphere level 5: vertex K worst {worst6:.4} (valence 6), {worst5:.4} (valence 5), mean {mean_v:+.5}; face K worst {worst_f:.4}");
    // Measured: valence-6 vertices within 0.24%, the 12 valence-5 vertices +14.6% (their
    // five faces are larger than the 1/3 area rule assumes: a known weakness of the
    // barycentric vertex area on geodesic spheres), mean +0.03%; the seed's per-face ratio
    // with exact vertex normals within 0.04%.
    assert!(
        worst6 < 0.01,
        "valence-6 vertex K within 1% of 1/r^2 = {truth}: worst {worst6}"
    );
    assert!(worst5 < 0.16, "valence-5 vertex K within 16%: {worst5}");
    assert!(mean_v.abs() < 0.002, "mean vertex K within 0.2%: {mean_v}");
    assert!(worst_f < 0.002, "face K within 0.2%: worst {worst_f}");
    assert!(
        k.vertex_gaussian.iter().all(|&x| x > 0.0),
        "convex: K > 0 everywhere"
    );
}

#[test]
fn cylinder_side_has_zero_gaussian_curvature() {
    let r = 0.02;
    let m = cylinder_mesh(r, 0.08, 96, 12);
    let k = gauss_map_curvature(&m, &GaussMapParams::default()).unwrap();
    let total: f64 = k.vertex_gauss_map_area.iter().sum();
    assert!(
        (total - 4.0 * PI).abs() < 1e-9,
        "closed cylinder: total {total} = 4 pi"
    );
    // Interior side vertices (rows 1..rings-1) see only side faces: their normals lie on one
    // great circle, so the spherical polygon has zero area.
    for row in 1..12 {
        for s in 0..96 {
            let v = row * 96 + s;
            assert!(
                k.vertex_gaussian[v].abs() < 1e-9,
                "side vertex {v}: K = {}",
                k.vertex_gaussian[v]
            );
        }
    }
    // The curvature concentrates on the rims, all positive (convex).
    let rim_total: f64 = (0..96)
        .chain(12 * 96..13 * 96)
        .map(|v| k.vertex_gauss_map_area[v])
        .sum();
    assert!(
        (rim_total - 4.0 * PI).abs() < 1e-9,
        "all 4 pi on the rims: {rim_total}"
    );
}

#[test]
fn saddle_has_negative_gaussian_curvature() {
    // z = a (x^2 - y^2): K(0) = -4 a^2 and K = -4 a^2 / (1 + 4 a^2 (x^2 + y^2))^2.
    let (n, half, a) = (81, 0.5, 1.0);
    let m = saddle_mesh(n, half, a);
    let k = gauss_map_curvature(&m, &GaussMapParams::default()).unwrap();
    let mut worst: f64 = 0.0;
    for j in 1..n - 1 {
        for i in 1..n - 1 {
            let v = j * n + i;
            let p = m.vertices[v];
            let truth = -4.0 * a * a / (1.0 + 4.0 * a * a * (p.x * p.x + p.y * p.y)).powi(2);
            let kv = k.vertex_gaussian[v];
            assert!(kv < 0.0, "interior vertex {v} K = {kv} must be negative");
            worst = worst.max((kv / truth - 1.0).abs());
        }
    }
    eprintln!("saddle: worst relative K error {worst:.4}");
    // Measured 0.03% on the valence-6 grid at h = 1/80.
    assert!(
        worst < 0.01,
        "saddle K within 1% of the analytic value: worst {worst}"
    );
    // Boundary vertices are undefined.
    assert!(k.vertex_gaussian[0].is_nan() && k.vertex_gaussian[n - 1].is_nan());
    // Face K (area-weighted vertex normals) is negative too, away from the boundary ring.
    let centre_faces = (0..m.faces.len()).filter(|&f| {
        let [p, _, _] = m.triangle(f);
        p.x.abs() < 0.3 && p.y.abs() < 0.3
    });
    for f in centre_faces {
        assert!(
            k.face_gaussian[f] < 0.0,
            "face {f}: K = {}",
            k.face_gaussian[f]
        );
    }
}

#[test]
fn box_corners_carry_a_quarter_turn_each() {
    let m = box_mesh([0.3, 0.2, 0.1]);
    let k = gauss_map_curvature(
        &m,
        &GaussMapParams {
            vertex_normals: VertexNormalSource::AreaWeighted,
        },
    )
    .unwrap();
    for v in 0..8 {
        assert!(
            (k.vertex_gauss_map_area[v] - PI / 2.0).abs() < 1e-12,
            "corner {v}: angle defect pi/2, got {}",
            k.vertex_gauss_map_area[v]
        );
    }
    // A pocket's inner corners are saddle-like or concave: negative or zero Gauss-map area.
    let p = pocket_block(0.01);
    let kp = gauss_map_curvature(&p, &GaussMapParams::default()).unwrap();
    let total: f64 = kp.vertex_gauss_map_area.iter().sum();
    assert!(
        (total - 4.0 * PI).abs() < 1e-9,
        "pocket block is a sphere topologically: {total}"
    );
    assert!(
        kp.vertex_gauss_map_area.iter().any(|&x| x < -1e-9),
        "the pocket rim corners are saddles (K < 0)"
    );
}

#[test]
fn open_mesh_boundary_is_nan_and_result_serialises() {
    let m = saddle_mesh(5, 0.5, 1.0);
    let k = gauss_map_curvature(&m, &GaussMapParams::default()).unwrap();
    let boundary = k.vertex_gaussian.iter().filter(|x| x.is_nan()).count();
    assert_eq!(boundary, 16, "the 16 boundary vertices of a 5 x 5 grid");
    let json = serde_json::to_string(&k).unwrap();
    assert!(json.contains("vertex_gaussian"));
}
