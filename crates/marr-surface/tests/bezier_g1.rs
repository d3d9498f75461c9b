//! Clough-Tocher Bezier triangles over tolerance triangulations (issue 5 item 5a acceptance):
//! G1 across every interior patch boundary, vertex interpolation, distance to the truth.
#![allow(clippy::unwrap_used)]

use marr_geom::{PinholeIntrinsics, Point3, SensorModel};
use marr_sim::analytic::{scan_range_image, AnalyticScanParams, AnalyticSurface};
use marr_surface::bezier::{fit_bezier_range_image, BezierParams, BezierSurface, BezierTriangle};
use marr_surface::triangulate::{triangulate_range_image, TriangulateParams};
use std::collections::HashMap;

const CORNER: [usize; 3] = [0, 6, 9]; // b300, b030, b003

fn bary(corner: usize, t: f64, other: usize) -> [f64; 3] {
    let mut w = [0.0; 3];
    w[corner] = 1.0 - t;
    w[other] += t;
    w
}

/// A patch edge named by its two corner points' bits (smaller first).
type EdgeKey = ([u64; 3], [u64; 3]);

struct G1Report {
    max_angle_within_deg: f64,
    max_angle_across_deg: f64,
    max_gap_m: f64,
    edges_within: usize,
    edges_across: usize,
}

/// Samples the tangent planes of both patches along every shared patch edge (found by
/// bit-identical corner points) and reports the largest angle between them.
fn g1_report(s: &BezierSurface, samples: usize) -> G1Report {
    let key = |p: &Point3<f64>| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()];
    let mut edges: HashMap<EdgeKey, Vec<(usize, usize, usize)>> = HashMap::new();
    for (pi, p) in s.patches.iter().enumerate() {
        for e in 0..3 {
            let (a, b) = (e, (e + 1) % 3);
            let (ka, kb) = (key(&p.control[CORNER[a]]), key(&p.control[CORNER[b]]));
            let k = if ka < kb { (ka, kb) } else { (kb, ka) };
            let (first, second) = if ka < kb { (a, b) } else { (b, a) };
            edges.entry(k).or_default().push((pi, first, second));
        }
    }
    let mut r = G1Report {
        max_angle_within_deg: 0.0,
        max_angle_across_deg: 0.0,
        max_gap_m: 0.0,
        edges_within: 0,
        edges_across: 0,
    };
    for sides in edges.values() {
        assert!(
            sides.len() <= 2,
            "a patch edge shared by {} patches",
            sides.len()
        );
        if sides.len() != 2 {
            continue;
        }
        let (p, q) = (&s.patches[sides[0].0], &s.patches[sides[1].0]);
        let within = sides[0].0 / 3 == sides[1].0 / 3;
        let mut worst = 0.0f64;
        for k in 0..=samples {
            let t = k as f64 / samples as f64;
            let eval = |tri: &BezierTriangle, a: usize, b: usize| {
                let w = bary(a, t, b);
                (tri.evaluate(w[0], w[1], w[2]), tri.normal(w[0], w[1], w[2]))
            };
            let (x1, n1) = eval(p, sides[0].1, sides[0].2);
            let (x2, n2) = eval(q, sides[1].1, sides[1].2);
            r.max_gap_m = r.max_gap_m.max((x1 - x2).norm());
            let ang = n1.dot(&n2).clamp(-1.0, 1.0).acos().to_degrees();
            assert!(ang.is_finite(), "singular patch normal");
            worst = worst.max(ang);
        }
        if within {
            r.edges_within += 1;
            r.max_angle_within_deg = r.max_angle_within_deg.max(worst);
        } else {
            r.edges_across += 1;
            r.max_angle_across_deg = r.max_angle_across_deg.max(worst);
        }
    }
    r
}

#[test]
fn sphere_bezier_is_g1_interpolates_and_stays_on_the_sphere() {
    let (center, radius) = (Point3::new(0.0, 0.0, 1.2), 0.5);
    let params = AnalyticScanParams {
        width: 160,
        height: 120,
        sensor: SensorModel::Pinhole(PinholeIntrinsics {
            fx: 400.0,
            fy: 400.0,
            cx: 79.5,
            cy: 59.5,
        }),
        ..Default::default()
    };
    let scan = scan_range_image(&AnalyticSurface::Sphere { center, radius }, &params).unwrap();
    // The seed: "the 2/3 triangulation can be done using a less strict tolerance value".
    let tol = 0.002;
    let tri = triangulate_range_image(
        &scan.image,
        &TriangulateParams {
            tolerance: tol,
            ..Default::default()
        },
    )
    .unwrap();
    let s = fit_bezier_range_image(&scan.image, &tri, &BezierParams::default()).unwrap();
    assert_eq!(s.patches.len(), 3 * tri.mesh.faces.len());
    // Interpolation: the macro vertices are patch corners and evaluate exactly there.
    for (f, face) in tri.mesh.faces.iter().enumerate() {
        for k in 0..3 {
            let p = &s.patches[3 * f + k];
            let v = tri.mesh.vertices[face[k] as usize];
            assert_eq!(
                p.control[0],
                v,
                "corner b300 of patch {} is vertex {}",
                3 * f + k,
                face[k]
            );
            assert!((p.evaluate(1.0, 0.0, 0.0) - v).norm() < 1e-15);
        }
    }
    let r = g1_report(&s, 16);
    eprintln!(
        "sphere: {} macro triangles, {} adapted edges; G1 max angle within CT {:.2e} deg over {} \
         edges, across macro edges {:.2e} deg over {} edges; max gap {:.1e} m",
        tri.mesh.faces.len(),
        s.adapted_edges,
        r.max_angle_within_deg,
        r.edges_within,
        r.max_angle_across_deg,
        r.edges_across,
        r.max_gap_m
    );
    assert!(
        r.edges_within == 3 * tri.mesh.faces.len(),
        "3 mini-edges per macro triangle"
    );
    assert!(
        r.edges_across > 0 && s.adapted_edges == r.edges_across,
        "every interior macro edge adapted once: {} vs {}",
        s.adapted_edges,
        r.edges_across
    );
    assert!(
        r.max_angle_within_deg < 1.0,
        "G1 within macro triangles: {} deg",
        r.max_angle_within_deg
    );
    assert!(
        r.max_angle_across_deg < 1.0,
        "G1 across macro edges: {} deg",
        r.max_angle_across_deg
    );
    assert!(
        r.max_gap_m < 1e-12,
        "C0: shared edges coincide, gap {} m",
        r.max_gap_m
    );
    // Distance to the true sphere over a 10-step barycentric grid of every patch.
    let mut worst = 0.0f64;
    for p in &s.patches {
        for i in 0..=10 {
            for j in 0..=(10 - i) {
                let (u, v) = (i as f64 / 10.0, j as f64 / 10.0);
                let x = p.evaluate(u, v, 1.0 - u - v);
                worst = worst.max(((x - center).norm() - radius).abs());
            }
        }
    }
    eprintln!("sphere: Bezier surface max distance to the sphere {worst:.3e} m (triangulation tol {tol} m)");
    // Measured 1.37e-4 m (0.07 tol) with MCD normals on the exact scan.
    assert!(
        worst < 0.1 * tol,
        "Bezier surface within {} m of the sphere, got {worst} m",
        0.1 * tol
    );
    let mesh = s.tessellate(4).unwrap();
    assert_eq!(mesh.faces.len(), s.patches.len() * 16);
}

#[test]
fn bunny_scan_bezier_is_g1() {
    let Some(path) = marr_testkit::data_path("stanford-bunny/data/bun000.ply") else {
        eprintln!("SKIP: stanford-bunny/data/bun000.ply missing");
        return;
    };
    let doc = marr_io::read_path(&path, &marr_io::ReadOptions::default()).unwrap();
    let marr_io::Geometry::Range(img) = doc.geometry else {
        panic!("bun000.ply must load as a range image");
    };
    let tri = triangulate_range_image(
        &img,
        &TriangulateParams {
            tolerance: 0.0005,
            ..Default::default()
        },
    )
    .unwrap();
    let s = fit_bezier_range_image(&img, &tri, &BezierParams::default()).unwrap();
    let r = g1_report(&s, 8);
    eprintln!(
        "bun000: {} macro triangles, {} patches, {} adapted; G1 max angle within CT {:.2e} deg \
         ({} edges), across {:.2e} deg ({} edges); max gap {:.1e} m",
        tri.mesh.faces.len(),
        s.patches.len(),
        s.adapted_edges,
        r.max_angle_within_deg,
        r.edges_within,
        r.max_angle_across_deg,
        r.edges_across,
        r.max_gap_m
    );
    assert!(
        r.max_angle_within_deg < 1.0,
        "G1 within: {} deg",
        r.max_angle_within_deg
    );
    assert!(
        r.max_angle_across_deg < 1.0,
        "G1 across: {} deg",
        r.max_angle_across_deg
    );
    assert!(r.max_gap_m < 1e-12, "C0 gap {} m", r.max_gap_m);
    // The surface interpolates the scan at every triangulation vertex.
    for (f, face) in tri.mesh.faces.iter().enumerate() {
        for k in 0..3 {
            assert_eq!(
                s.patches[3 * f + k].control[0],
                tri.mesh.vertices[face[k] as usize]
            );
        }
    }
}
