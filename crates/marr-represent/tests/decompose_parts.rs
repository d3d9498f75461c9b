//! Part decomposition at zero crossings of K and negative minima of k2 (seed 000): a
//! dumbbell (two spheres joined by a cylindrical neck) gives three parts in a path, cut at
//! the neck junctions; a sphere is one part.

use marr_geom::{Point3, TriangleMesh};
use marr_represent::decompose::{decompose_mesh, DecomposeParams, SurfaceKind};
use marr_represent::RepresentError;
use std::f64::consts::{PI, TAU};

/// Surface of revolution about x of the profile `(x, rho)` (first and last `rho` = 0: the
/// poles), `seg` vertices per ring, faces outward.
fn revolve(profile: &[(f64, f64)], seg: usize) -> TriangleMesh {
    let n = profile.len();
    let mut v = vec![Point3::new(profile[0].0, 0.0, 0.0)];
    for &(x, r) in &profile[1..n - 1] {
        for j in 0..seg {
            let ph = TAU * j as f64 / seg as f64;
            v.push(Point3::new(x, r * ph.cos(), r * ph.sin()));
        }
    }
    v.push(Point3::new(profile[n - 1].0, 0.0, 0.0));
    let rings = n - 2;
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

/// Points of an arc of the circle `(cx, 0)`, radius `r`, from angle `a0` to `a1` (angle from
/// +x), about `h` apart, excluding the end.
fn arc(cx: f64, r: f64, a0: f64, a1: f64, h: f64) -> Vec<(f64, f64)> {
    let n = ((r * (a1 - a0).abs()) / h).ceil().max(1.0) as usize;
    (0..n)
        .map(|i| {
            let a = a0 + (a1 - a0) * i as f64 / n as f64;
            (cx + r * a.cos(), r * a.sin())
        })
        .collect()
}

/// Dumbbell: spheres of radius `big_r` centred at `±c` on x, joined by a cylinder of radius
/// `r`; returns the mesh and the junction abscissa `x_j` (the cylinder spans `|x| <= x_j`).
fn dumbbell(big_r: f64, c: f64, r: f64, h: f64, seg: usize) -> (TriangleMesh, f64) {
    let xj = c - (big_r * big_r - r * r).sqrt();
    let aj = (r / big_r).asin(); // angle of the junction seen from the right centre, from -x
    let mut p = arc(-c, big_r, PI, aj, h); // left pole (angle pi) to the junction
    let nn = ((2.0 * xj) / h).ceil() as usize;
    for i in 0..nn {
        p.push((-xj + 2.0 * xj * i as f64 / nn as f64, r));
    }
    p.extend(arc(c, big_r, PI - aj, 0.0, h));
    p.push((c + big_r, 0.0));
    (revolve(&p, seg), xj)
}

fn sphere(r: f64, h: f64, seg: usize) -> TriangleMesh {
    let mut p = arc(0.0, r, PI, 0.0, h);
    p.push((r, 0.0));
    revolve(&p, seg)
}

#[test]
fn dumbbell_is_three_parts_in_a_path_cut_at_the_neck_junctions() {
    let (big_r, c, r, h) = (0.03, 0.06, 0.012, 0.0015);
    let (mesh, xj) = dumbbell(big_r, c, r, h, 64);
    assert!(mesh.is_watertight());
    let g = decompose_mesh(&mesh, &DecomposeParams::default()).unwrap();
    let summary: Vec<_> = g
        .parts
        .iter()
        .map(|p| (p.label, p.faces.len(), p.area, p.kind))
        .collect();
    println!("parts {summary:?}\nadjacency {:?}", g.adjacency);
    assert_eq!(g.parts.len(), 3, "two spheres and the neck: {summary:?}");
    // Which part holds the poles and the neck middle.
    let centroid_x = |f: usize| {
        let [a, b, c] = mesh.triangle(f);
        (a.x + b.x + c.x) / 3.0
    };
    let label_at = |x: f64| {
        let f = (0..mesh.faces.len())
            .min_by(|&a, &b| {
                (centroid_x(a) - x)
                    .abs()
                    .total_cmp(&(centroid_x(b) - x).abs())
            })
            .unwrap();
        g.labels[f]
    };
    let (left, neck, right) = (label_at(-c - big_r), label_at(0.0), label_at(c + big_r));
    assert!(
        left != neck && neck != right && left != right,
        "poles and neck in different parts: {left} {neck} {right}"
    );
    // The part graph is the path left - neck - right.
    assert_eq!(g.adjacency.len(), 2, "two adjacencies: {:?}", g.adjacency);
    assert_eq!(g.neighbors(neck), {
        let mut v = vec![left, right];
        v.sort_unstable();
        v
    });
    assert_eq!(g.neighbors(left), vec![neck]);
    assert_eq!(g.neighbors(right), vec![neck]);
    // Both boundaries are circles of about the neck circumference.
    for e in &g.adjacency {
        assert!(
            (e.boundary_length - TAU * r).abs() < 0.1 * TAU * r,
            "boundary length {} vs neck circumference {} (10%)",
            e.boundary_length,
            TAU * r
        );
    }
    // Cuts near the junctions: every edge between two parts lies within 3 profile steps of
    // |x| = x_j.
    let adj = mesh.face_adjacency();
    let mut worst = 0.0f64;
    for (f, nb) in adj.iter().enumerate() {
        for (i, o) in nb.iter().enumerate() {
            let Some(o) = o else { continue };
            if g.labels[*o as usize] != g.labels[f] {
                let fa = mesh.faces[f];
                let mid = (mesh.vertices[fa[i] as usize].x
                    + mesh.vertices[fa[(i + 1) % 3] as usize].x)
                    / 2.0;
                worst = worst.max((mid.abs() - xj).abs());
            }
        }
    }
    println!("worst cut offset from the junction {worst:.4e} m (profile step {h} m)");
    assert!(
        worst < 3.0 * h,
        "cuts within 3 profile steps ({} m) of the junctions: worst {worst:.4e} m",
        3.0 * h
    );
    // Spheres are elliptic with K near 1/R^2.
    for lab in [left, right] {
        let p = &g.parts[lab as usize];
        assert_eq!(p.kind, SurfaceKind::Elliptic);
        let k = 1.0 / (big_r * big_r);
        assert!(
            (p.gaussian_curvature.median - k).abs() < 0.05 * k,
            "sphere part median K {} vs 1/R^2 {k} (5%; the mean {} includes the crease ring)",
            p.gaussian_curvature.median,
            p.gaussian_curvature.mean
        );
    }
    // Labels usable as face labels.
    let mut labelled = mesh.clone();
    labelled.face_labels = Some(g.labels.clone());
    labelled.validate().unwrap();
    // Serializable.
    let s = serde_json::to_string(&g).unwrap();
    assert!(s.contains("boundary_length"));
}

#[test]
fn sphere_is_one_part() {
    let mesh = sphere(0.05, 0.002, 64);
    let g = decompose_mesh(&mesh, &DecomposeParams::default()).unwrap();
    assert_eq!(
        g.parts.len(),
        1,
        "{:?}",
        g.parts.iter().map(|p| p.area).collect::<Vec<_>>()
    );
    assert!(g.adjacency.is_empty());
    let cv: Vec<_> = g
        .crease_vertices
        .iter()
        .map(|&v| mesh.vertices[v as usize])
        .collect();
    assert!(
        g.crease_vertices.is_empty(),
        "a sphere has no concave crease: {cv:?}"
    );
    assert!((g.parts[0].area - mesh.area()).abs() < 1e-12);
}

#[test]
fn bad_input_is_a_typed_error() {
    assert!(matches!(
        decompose_mesh(&TriangleMesh::default(), &DecomposeParams::default()),
        Err(RepresentError::EmptyMesh { .. })
    ));
    let p = DecomposeParams {
        curvature_neighbors: 3,
        ..Default::default()
    };
    assert!(matches!(
        decompose_mesh(&sphere(0.05, 0.01, 16), &p),
        Err(RepresentError::InvalidParameter {
            name: "curvature_neighbors",
            ..
        })
    ));
    let mut bad = sphere(0.05, 0.01, 16);
    bad.faces[0][0] = 99_999;
    assert!(matches!(
        decompose_mesh(&bad, &DecomposeParams::default()),
        Err(RepresentError::Geom(_))
    ));
    // An open mesh (hemisphere-like cap: drop half the faces) does not panic.
    let mut open = sphere(0.05, 0.004, 32);
    let verts = open.vertices.clone();
    open.faces
        .retain(|f| f.iter().all(|&v| verts[v as usize].x < 0.0));
    let g = decompose_mesh(&open, &DecomposeParams::default()).unwrap();
    assert_eq!(g.labels.len(), open.faces.len());
}

/// 8,000 separate small triangles (issue 19: `db add` of such an STL): every one is its own
/// part (no neighbour to merge into), found in time linear in the faces; merging small
/// regions used to rescan the whole mesh for each of them (14 s for 8,000, 3 s for 4,000).
#[test]
fn thousands_of_separate_small_parts_decompose_in_linear_time() {
    let time = |n: u32| {
        let mut vertices = Vec::new();
        let mut faces = Vec::new();
        for i in 0..n {
            let (x, y) = (f64::from(i % 90) * 0.01, f64::from(i / 90) * 0.01);
            vertices.extend([
                Point3::new(x, y, 0.0),
                Point3::new(x + 0.005, y, 0.0),
                Point3::new(x, y + 0.005, 0.0),
            ]);
            faces.push([3 * i, 3 * i + 1, 3 * i + 2]);
        }
        let m = TriangleMesh::try_new(vertices, faces).unwrap();
        let t = std::time::Instant::now();
        let g = decompose_mesh(&m, &DecomposeParams::default()).unwrap();
        (t.elapsed().as_secs_f64(), g.parts.len())
    };
    let (t8, parts) = time(8000);
    assert_eq!(parts, 8000);
    assert!(t8 < 3.0, "8,000 separate triangles took {t8:.2} s");
}
