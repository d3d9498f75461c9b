//! Generalized cylinders (seed 000 iterative splitting) on shapes with a known axis: a bent
//! and tapered ellipsoid (the seed's Fig. 10 "deformed ellipsoid"), a straight cylinder, an
//! L-shaped prism, an open mesh and degenerate input.

use marr_geom::{Isometry3, Point3, TriangleMesh, Vector3};
use marr_represent::gcyl::{generalized_cylinder, GcParams};
use marr_represent::RepresentError;
use std::f64::consts::{PI, TAU};

/// A closed surface of revolution-like grid: rings `0..rings` (excluding the poles) of
/// `seg` vertices from `ring(i, j)`, plus two poles. Faces outward if `ring` runs from the
/// `-x` pole to the `+x` pole counter-clockwise about `+x`.
fn ring_mesh(
    rings: usize,
    seg: usize,
    pole0: Point3<f64>,
    pole1: Point3<f64>,
    ring: impl Fn(usize, usize) -> Point3<f64>,
) -> TriangleMesh {
    let mut v = vec![pole0];
    for i in 0..rings {
        for j in 0..seg {
            v.push(ring(i, j));
        }
    }
    v.push(pole1);
    let id = |i: usize, j: usize| (1 + i * seg + j % seg) as u32;
    let last = (v.len() - 1) as u32;
    let mut f = Vec::new();
    for j in 0..seg {
        f.push([0, id(0, j + 1), id(0, j)]);
    }
    for i in 0..rings - 1 {
        for j in 0..seg {
            f.push([id(i, j), id(i, j + 1), id(i + 1, j + 1)]);
            f.push([id(i, j), id(i + 1, j + 1), id(i + 1, j)]);
        }
    }
    for j in 0..seg {
        f.push([id(rings - 1, j), id(rings - 1, j + 1), last]);
    }
    TriangleMesh {
        vertices: v,
        faces: f,
        ..Default::default()
    }
}

/// Ellipsoid with semi-axes (a, b, c) along x, y, z, tapered (ring scale `1 + taper x/a`)
/// and bent: the x axis is mapped onto an arc of radius `rb` in the xy plane,
/// `(x, y, z) -> ((rb + y) sin(x/rb), (rb + y) cos(x/rb) - rb, z)`. The symmetry axis is the
/// arc `x -> (rb sin(x/rb), rb cos(x/rb) - rb, 0)`, `|x| <= a`; sections normal to it are
/// ellipses centred on it.
fn banana(a: f64, b: f64, c: f64, taper: f64, rb: f64, rings: usize, seg: usize) -> TriangleMesh {
    let bend = |x: f64, y: f64, z: f64| {
        let al = x / rb;
        Point3::new((rb + y) * al.sin(), (rb + y) * al.cos() - rb, z)
    };
    ring_mesh(rings, seg, bend(-a, 0.0, 0.0), bend(a, 0.0, 0.0), |i, j| {
        let th = PI * (1.0 - (i + 1) as f64 / (rings + 1) as f64);
        let ph = TAU * j as f64 / seg as f64;
        let x = a * th.cos();
        let s = th.sin() * (1.0 + taper * x / a);
        bend(x, b * s * ph.cos(), c * s * ph.sin())
    })
}

/// Distance of `p` (body frame) to the arc of radius `rb` for `|x| <= a`, and the arc
/// tangent at the nearest point.
fn arc_distance(p: &Point3<f64>, a: f64, rb: f64) -> (f64, Vector3<f64>) {
    let al = p.x.atan2(p.y + rb).clamp(-a / rb, a / rb);
    let q = Point3::new(rb * al.sin(), rb * al.cos() - rb, 0.0);
    ((p - q).norm(), Vector3::new(al.cos(), -al.sin(), 0.0))
}

fn pose() -> Isometry3<f64> {
    Isometry3::new(Vector3::new(0.3, -0.1, 0.7), Vector3::new(0.4, -0.9, 0.25))
}

fn transformed(m: &TriangleMesh, t: &Isometry3<f64>) -> TriangleMesh {
    let mut m = m.clone();
    for p in &mut m.vertices {
        *p = t * *p;
    }
    m
}

#[test]
fn banana_axis_within_two_percent_and_sections_perpendicular() {
    let (a, b, c, rb) = (0.1, 0.03, 0.02, 0.15);
    for taper in [0.0, 0.3] {
        let body = banana(a, b, c, taper, rb, 160, 96);
        let world_from_body = pose();
        let mesh = transformed(&body, &world_from_body);
        let gc = generalized_cylinder(&mesh, &GcParams::default()).unwrap();
        let true_len = 2.0 * a;
        let body_from_world = world_from_body.inverse();
        assert_eq!(
            gc.segments.len(),
            1,
            "banana (taper {taper}) is one GC: {:?}",
            gc.segments.iter().map(|s| s.axis.len()).collect::<Vec<_>>()
        );
        let seg = &gc.segments[0];
        assert!(seg.axis.len() >= 20, "{} sections", seg.axis.len());
        let mut worst = 0.0f64;
        let mut worst_angle = 0.0f64;
        let mut body_angle = 0.0f64;
        let r_max = seg.radius_profile.iter().cloned().fold(0.0, f64::max);
        for (k, s) in seg.cross_sections.iter().enumerate() {
            let p = body_from_world * s.centroid;
            let (d, t) = arc_distance(&p, a, rb);
            worst = worst.max(d);
            assert!(s.closed, "section {k} closed");
            let n = body_from_world * s.normal;
            let ang = n.angle(&t).min(PI - n.angle(&t));
            // Sections at the tips (equivalent radius < 1/3 of the largest) sit where the
            // surface turns round; the perpendicularity claim is for the body.
            if seg.radius_profile[k] > r_max / 3.0 {
                worst_angle = worst_angle.max(ang);
            }
            if seg.radius_profile[k] > 2.0 * r_max / 3.0 {
                body_angle = body_angle.max(ang);
            }
        }
        println!(
            "taper {taper}: {} sections, worst axis distance {:.3e} m ({:.4} of length), worst angle {:.3} deg, body {:.3} deg",
            seg.axis.len(),
            worst,
            worst / true_len,
            worst_angle.to_degrees(),
            body_angle.to_degrees()
        );
        assert!(
            worst / true_len < 0.02,
            "taper {taper}: axis within 2% of the length: worst {worst:.3e} m / {true_len} m"
        );
        assert!(
            worst < 1e-3,
            "taper {taper}: section centroids within 1 mm of the true axis: {worst:.3e} m"
        );
        assert!(
            worst_angle.to_degrees() < 4.0,
            "taper {taper}: section normal within 4 deg of the true axis tangent where r > r_max/3 \
             (measured 3.02 deg untapered, at the tip): {:.3} deg",
            worst_angle.to_degrees()
        );
        assert!(
            body_angle.to_degrees() < 2.0,
            "taper {taper}: within 2 deg where r > 2 r_max/3 (measured 0.87 deg, 1.34 deg \
             tapered): {:.3} deg",
            body_angle.to_degrees()
        );
        assert!(
            gc.diagnostics.max_normal_tangent_angle.to_degrees() < 3.0,
            "section normal vs recovered axis tangent: {:.3} deg",
            gc.diagnostics.max_normal_tangent_angle.to_degrees()
        );
        // The recovered axis spans the true one (end sections 2% inside the extrema).
        assert!(
            (seg.length - true_len).abs() / true_len < 0.1,
            "axis length {} vs {true_len}",
            seg.length
        );
    }
}

/// Closed cylinder of radius `r` and length `len` along x (centred), `seg` sides.
fn cylinder(r: f64, len: f64, rings: usize, seg: usize) -> TriangleMesh {
    ring_mesh(
        rings,
        seg,
        Point3::new(-len / 2.0, 0.0, 0.0),
        Point3::new(len / 2.0, 0.0, 0.0),
        |i, j| {
            let x = -len / 2.0 + len * i as f64 / (rings - 1) as f64;
            let ph = TAU * j as f64 / seg as f64;
            Point3::new(x, r * ph.cos(), r * ph.sin())
        },
    )
}

/// Prism of height `h` over a counter-clockwise polygon with the given triangulation.
fn extrude(poly: &[(f64, f64)], tris: &[[u32; 3]], h: f64) -> TriangleMesh {
    let n = poly.len() as u32;
    let mut v: Vec<Point3<f64>> = poly.iter().map(|&(x, y)| Point3::new(x, y, 0.0)).collect();
    v.extend(poly.iter().map(|&(x, y)| Point3::new(x, y, h)));
    let mut f = Vec::new();
    for t in tris {
        f.push([t[0], t[2], t[1]]);
        f.push([t[0] + n, t[1] + n, t[2] + n]);
    }
    for i in 0..n {
        let j = (i + 1) % n;
        f.push([i, j, j + n]);
        f.push([i, j + n, i + n]);
    }
    TriangleMesh {
        vertices: v,
        faces: f,
        ..Default::default()
    }
}

#[test]
fn straight_cylinder_is_one_segment_with_constant_radius() {
    let (r, len, seg) = (0.02, 0.2, 64);
    let mesh = transformed(&cylinder(r, len, 41, seg), &pose());
    let gc = generalized_cylinder(&mesh, &GcParams::default()).unwrap();
    assert_eq!(gc.segments.len(), 1, "one GC");
    let s = &gc.segments[0];
    // The inscribed 64-gon has area seg/2 r^2 sin(2 pi/seg).
    let r_poly = r * (seg as f64 * (TAU / seg as f64).sin() / TAU).sqrt();
    for (k, &re) in s.radius_profile.iter().enumerate() {
        assert!(
            (re - r_poly).abs() < 1e-6 * r,
            "section {k}: equivalent radius {re} vs polygon {r_poly} (1e-6 r)"
        );
    }
    let axis = pose() * Vector3::x();
    let c = pose() * Point3::origin();
    for p in &s.axis {
        let d = (p - c) - axis * (p - c).dot(&axis);
        assert!(
            d.norm() < 1e-9,
            "axis point {} m off the cylinder axis",
            d.norm()
        );
    }
    assert!(
        s.axis.len() >= 30,
        "{} sections at resolution 1/32",
        s.axis.len()
    );
    assert!(
        gc.diagnostics.max_normal_tangent_angle < 1e-6,
        "normals along the axis: {}",
        gc.diagnostics.max_normal_tangent_angle
    );
}

#[test]
fn l_shaped_prism_splits_into_two_segments() {
    let (l, w) = (0.2, 0.04);
    let poly = [(0.0, 0.0), (l, 0.0), (l, w), (w, w), (w, l), (0.0, l)];
    let tris = [[3, 4, 5], [3, 5, 0], [3, 0, 1], [3, 1, 2]];
    let mesh = transformed(&extrude(&poly, &tris, w), &pose());
    let gc = generalized_cylinder(&mesh, &GcParams::default()).unwrap();
    let body_from_world = pose().inverse();
    for (i, sg) in gc.segments.iter().enumerate() {
        let pts: Vec<_> = sg.axis.iter().map(|p| body_from_world * p).collect();
        println!(
            "segment {i}: {:?}",
            pts.iter().map(|p| (p.x, p.y)).collect::<Vec<_>>()
        );
    }
    assert_eq!(gc.segments.len(), 2, "an L is two GCs");
    let mut dirs = Vec::new();
    for sg in &gc.segments {
        let a = body_from_world * sg.axis[0];
        let b = body_from_world * sg.axis[sg.axis.len() - 1];
        let d = (b - a).normalize();
        dirs.push(d);
        // Each arm's axis runs along its middle (z = w/2 and the arm's centre line).
        for p in sg.axis.iter().map(|p| body_from_world * p) {
            assert!(
                (p.z - w / 2.0).abs() < 1e-9,
                "axis at mid height: z = {}",
                p.z
            );
            let off = (p.x - w / 2.0).abs().min((p.y - w / 2.0).abs());
            assert!(
                off < 0.1 * w,
                "axis point ({}, {}) on an arm centre line (0.1 w)",
                p.x,
                p.y
            );
        }
        assert!(
            sg.length > 0.6 * l,
            "segment length {} > 0.6 arm length",
            sg.length
        );
    }
    let along = |d: &Vector3<f64>, e: Vector3<f64>| d.dot(&e).abs() > 0.99;
    assert!(
        (along(&dirs[0], Vector3::x()) && along(&dirs[1], Vector3::y()))
            || (along(&dirs[0], Vector3::y()) && along(&dirs[1], Vector3::x())),
        "segments along the two arms: {dirs:?}"
    );
}

#[test]
fn open_mesh_sections_reported_not_closed() {
    let mut body = banana(0.1, 0.03, 0.02, 0.0, 0.15, 80, 48);
    // Cut the banana open: drop every face whose corners all lie at x > 0.05.
    let verts = body.vertices.clone();
    body.faces
        .retain(|f| !f.iter().all(|&v| verts[v as usize].x > 0.05));
    assert!(!body.is_watertight());
    let gc = generalized_cylinder(&body, &GcParams::default()).unwrap();
    let sections: Vec<_> = gc.segments.iter().flat_map(|s| &s.cross_sections).collect();
    assert!(
        sections.iter().any(|c| !c.closed),
        "the section at the open end is reported open"
    );
    assert!(
        sections.iter().filter(|c| c.closed).count() >= 5,
        "the closed part still gets sections"
    );
    // An open strip of two triangles that is not flat: never a panic.
    let strip = TriangleMesh::try_new(
        vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
            Point3::new(1.0, 1.0, 0.5),
        ],
        vec![[0, 1, 2], [1, 3, 2]],
    )
    .unwrap();
    match generalized_cylinder(&strip, &GcParams::default()) {
        Ok(gc) => assert!(gc
            .segments
            .iter()
            .flat_map(|s| &s.cross_sections)
            .all(|c| !c.closed)),
        Err(e) => assert!(matches!(e, RepresentError::Degenerate { .. }), "{e}"),
    }
}

#[test]
fn degenerate_input_is_a_typed_error() {
    let empty = TriangleMesh::default();
    assert!(matches!(
        generalized_cylinder(&empty, &GcParams::default()),
        Err(RepresentError::EmptyMesh { .. })
    ));
    let flat = TriangleMesh::try_new(
        vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
            Point3::new(1.0, 1.0, 0.0),
        ],
        vec![[0, 1, 2], [1, 3, 2]],
    )
    .unwrap();
    let e = generalized_cylinder(&flat, &GcParams::default()).unwrap_err();
    assert!(matches!(e, RepresentError::Degenerate { .. }), "{e}");
    let mut nan = cylinder(0.02, 0.2, 5, 8);
    nan.vertices[3].x = f64::NAN;
    assert!(matches!(
        generalized_cylinder(&nan, &GcParams::default()),
        Err(RepresentError::Degenerate { .. })
    ));
    let mut bad = cylinder(0.02, 0.2, 5, 8);
    bad.faces[0][1] = 10_000;
    assert!(matches!(
        generalized_cylinder(&bad, &GcParams::default()),
        Err(RepresentError::Geom(_))
    ));
    let p = GcParams {
        resolution_m: Some(-1.0),
        ..Default::default()
    };
    assert!(matches!(
        generalized_cylinder(&cylinder(0.02, 0.2, 5, 8), &p),
        Err(RepresentError::InvalidParameter {
            name: "resolution_m",
            ..
        })
    ));
    // Degenerate triangles mixed in are ignored.
    let mut degen = cylinder(0.02, 0.2, 21, 32);
    degen.faces.push([0, 0, 1]);
    assert_eq!(
        generalized_cylinder(&degen, &GcParams::default())
            .unwrap()
            .segments
            .len(),
        1
    );
}

#[test]
fn result_serializes() {
    let gc = generalized_cylinder(&cylinder(0.02, 0.2, 11, 16), &GcParams::default()).unwrap();
    let s = serde_json::to_string(&gc).unwrap();
    let back: marr_represent::gcyl::GeneralizedCylinder = serde_json::from_str(&s).unwrap();
    assert_eq!(back.segments.len(), gc.segments.len());
}
