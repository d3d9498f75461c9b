//! Polyhedral edge detection (seed 000 Fig. 13): dihedral thresholds on known solids.
#![allow(clippy::unwrap_used)]

mod egi_common;

use egi_common::*;
use marr_geom::{Point3, TriangleMesh};
use marr_represent::edges::*;
use std::f64::consts::{FRAC_PI_2, PI};

#[test]
fn box_has_twelve_convex_right_angle_edges() {
    let m = box_mesh([0.3, 0.2, 0.1]);
    let e = detect_edges(&m, &EdgeParams::default()).unwrap();
    assert_eq!(
        e.edges.len(),
        12,
        "a box has 12 edges; the 6 face diagonals are flat"
    );
    assert_eq!(e.convex_count(), 12);
    for f in &e.edges {
        assert!(
            (f.bend_angle_rad - FRAC_PI_2).abs() < 1e-12,
            "bend {}",
            f.bend_angle_rad
        );
        assert!(
            (f.dihedral_angle_rad - FRAC_PI_2).abs() < 1e-12,
            "interior dihedral {}",
            f.dihedral_angle_rad
        );
    }
    assert!(
        (e.total_length() - 4.0 * (0.3 + 0.2 + 0.1)).abs() < 1e-12,
        "total edge length {}",
        e.total_length()
    );
    assert!(e.boundary_edges.is_empty() && e.non_manifold_edges.is_empty());
    // Every corner joins three edges, so each edge is its own chain.
    assert_eq!(e.chains.len(), 12);
    assert!(e.chains.iter().all(|c| !c.closed && c.edges.len() == 1));
}

#[test]
fn fine_cylinder_has_two_rim_circles_and_a_smooth_side() {
    let segments = 64;
    let m = cylinder_mesh(0.02, 0.08, segments, 6);
    let e = detect_edges(&m, &EdgeParams::default()).unwrap();
    assert_eq!(
        e.edges.len(),
        2 * segments,
        "two rims of {segments} edges, none on the side (5.6 deg facets)"
    );
    assert!(e
        .edges
        .iter()
        .all(|f| f.convex && (f.bend_angle_rad - FRAC_PI_2).abs() < 1e-9));
    assert_eq!(e.chains.len(), 2, "two rim loops");
    for c in &e.chains {
        assert!(c.closed, "rim chain is closed");
        assert_eq!(c.vertices.len(), segments);
        let z0 = m.vertices[c.vertices[0] as usize].z;
        assert!(
            c.vertices
                .iter()
                .all(|&v| (m.vertices[v as usize].z - z0).abs() < 1e-15),
            "a rim lies in one plane"
        );
        assert!(
            (z0.abs() - 0.04).abs() < 1e-15,
            "rims at z = +-0.04, got {z0}"
        );
    }
    // Lowering the threshold below the facet angle (360/64 = 5.625 deg) finds the side edges:
    // the vertical ones (64 x 6) and the ring edges between rows bend 0, the diagonals bend
    // less than the facet angle, so exactly the 384 vertical ones appear.
    let low = detect_edges(
        &m,
        &EdgeParams {
            min_bend_angle_rad: 5.0f64.to_radians(),
        },
    )
    .unwrap();
    assert_eq!(
        low.edges.len(),
        2 * segments + segments * 6,
        "vertical side edges at 5.625 deg"
    );
}

#[test]
fn block_with_a_pocket_has_concave_edges() {
    let m = pocket_block(0.01);
    assert!(m.is_watertight(), "{:?}", m.watertight_report());
    let e = detect_edges(&m, &EdgeParams::default()).unwrap();
    let convex_len: f64 = e.edges.iter().filter(|f| f.convex).map(|f| f.length).sum();
    let concave_len: f64 = e.edges.iter().filter(|f| !f.convex).map(|f| f.length).sum();
    // Outer box 6 x 6 x 3 cells: 4 (6 + 6 + 3) = 60 cells of convex edge; pocket rim 4 x 2 = 8
    // cells convex; pocket floor 4 x 2 = 8 and pocket vertical corners 4 x 2 = 8 cells concave.
    assert!(
        (convex_len - 0.68).abs() < 1e-9,
        "convex length {convex_len} m, expected 0.68"
    );
    assert!(
        (concave_len - 0.16).abs() < 1e-9,
        "concave length {concave_len} m, expected 0.16"
    );
    for f in &e.edges {
        assert!((f.bend_angle_rad - FRAC_PI_2).abs() < 1e-12);
        let expected = if f.convex { FRAC_PI_2 } else { 1.5 * PI };
        assert!((f.dihedral_angle_rad - expected).abs() < 1e-12);
    }
    assert!(e.concave_count() > 0);
}

#[test]
fn open_and_non_manifold_edges_are_reported_apart() {
    // Three triangles sharing the edge 0-1 (a "book" with three pages) plus nothing else.
    let v = vec![
        Point3::new(0.0, 0.0, 0.0),
        Point3::new(1.0, 0.0, 0.0),
        Point3::new(0.5, 1.0, 0.0),
        Point3::new(0.5, -1.0, 0.0),
        Point3::new(0.5, 0.0, 1.0),
    ];
    let m = TriangleMesh::try_new(v, vec![[0, 1, 2], [1, 0, 3], [0, 1, 4]]).unwrap();
    let e = detect_edges(&m, &EdgeParams::default()).unwrap();
    assert_eq!(e.non_manifold_edges, vec![[0, 1]]);
    assert_eq!(e.boundary_edges.len(), 6);
    assert!(e.edges.is_empty());
    // Degenerate faces and bad parameters are handled, never a panic.
    let deg = TriangleMesh::try_new(
        vec![
            Point3::origin(),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(2.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
        ],
        vec![[0, 1, 2], [1, 0, 3]],
    )
    .unwrap();
    assert_eq!(
        detect_edges(&deg, &EdgeParams::default())
            .unwrap()
            .degenerate_edges,
        1
    );
    assert!(matches!(
        detect_edges(
            &m,
            &EdgeParams {
                min_bend_angle_rad: f64::NAN
            }
        ),
        Err(EdgeError::InvalidParameter { .. })
    ));
    let mut bad = m.clone();
    bad.faces.push([0, 9, 1]);
    assert!(matches!(
        detect_edges(&bad, &EdgeParams::default()),
        Err(EdgeError::Geom(_))
    ));
}

#[test]
fn edge_set_round_trips_through_json() {
    let e = detect_edges(&pocket_block(0.01), &EdgeParams::default()).unwrap();
    let back: EdgeSet = serde_json::from_str(&serde_json::to_string(&e).unwrap()).unwrap();
    assert_eq!(back.edges.len(), e.edges.len());
    assert_eq!(back.chains, e.chains);
}
