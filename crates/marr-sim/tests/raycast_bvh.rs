//! BVH ray casting against a brute-force oracle, watertightness on a closed icosphere,
//! closest-hit selection and typed errors.
#![allow(clippy::unwrap_used)]

use marr_geom::{Point3, TriangleMesh, Vector3};
use marr_sim::analytic::SimError;
use marr_sim::raycast::{Bvh, Ray};
use marr_sim::scene::primitives::{box_mesh, icosphere};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Möller–Trumbore, independent of the BVH's watertight test: `(t, u, v)`.
fn moller_trumbore(
    o: &Point3<f64>,
    d: &Vector3<f64>,
    t: &[Point3<f64>; 3],
) -> Option<(f64, f64, f64)> {
    let e1 = t[1] - t[0];
    let e2 = t[2] - t[0];
    let p = d.cross(&e2);
    let det = e1.dot(&p);
    if det.abs() < 1e-300 {
        return None;
    }
    let s = o - t[0];
    let u = s.dot(&p) / det;
    let q = s.cross(&e1);
    let v = d.dot(&q) / det;
    if u < 0.0 || v < 0.0 || u + v > 1.0 {
        return None;
    }
    let tt = e2.dot(&q) / det;
    (tt > 0.0).then_some((tt, u, v))
}

/// All-triangles closest hit: `(t, face, min distance of (u, v) to an edge)`.
fn brute(mesh: &TriangleMesh, o: &Point3<f64>, d: &Vector3<f64>) -> Option<(f64, u32, f64)> {
    let mut best: Option<(f64, u32, f64)> = None;
    for f in 0..mesh.faces.len() {
        if let Some((t, u, v)) = moller_trumbore(o, d, &mesh.triangle(f)) {
            if best.is_none_or(|b| t < b.0) {
                best = Some((t, f as u32, u.min(v).min(1.0 - u - v)));
            }
        }
    }
    best
}

fn random_soup(rng: &mut ChaCha8Rng, n: usize) -> TriangleMesh {
    let mut m = TriangleMesh::default();
    for _ in 0..n {
        let c = Point3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let s = rng.random_range(0.02..0.3);
        let base = m.vertices.len() as u32;
        for _ in 0..3 {
            m.vertices.push(
                c + Vector3::new(
                    rng.random_range(-s..s),
                    rng.random_range(-s..s),
                    rng.random_range(-s..s),
                ),
            );
        }
        m.faces.push([base, base + 1, base + 2]);
    }
    m
}

#[test]
fn bvh_matches_brute_force_on_random_meshes() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut hits = 0;
    let mut checked = 0;
    for mesh_size in [1usize, 5, 50, 600, 3000] {
        let mesh = random_soup(&mut rng, mesh_size);
        let bvh = Bvh::build(&mesh).unwrap();
        assert_eq!(bvh.triangle_count(), mesh_size);
        for _ in 0..400 {
            let o = Point3::new(
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
            );
            let target = Point3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let d = (target - o) * rng.random_range(0.5..2.0);
            let got = bvh.intersect(&o, &d, f64::INFINITY);
            let want = brute(&mesh, &o, &d);
            checked += 1;
            match (got, want) {
                (Some(g), Some((t, f, _))) => {
                    hits += 1;
                    assert!(
                        (g.t - t).abs() <= 1e-9 * t.max(1.0),
                        "t {} vs oracle {t} (mesh {mesh_size})",
                        g.t
                    );
                    // Equal t on two faces (a shared point) may pick either.
                    if g.face != f {
                        let tf = moller_trumbore(&o, &d, &mesh.triangle(g.face as usize));
                        assert!(
                            tf.is_some_and(|x| (x.0 - t).abs() < 1e-9),
                            "face {} vs oracle {f}",
                            g.face
                        );
                    }
                    let tri = mesh.triangle(g.face as usize);
                    let p = tri[0].coords * (1.0 - g.u - g.v)
                        + tri[1].coords * g.u
                        + tri[2].coords * g.v;
                    assert!(
                        (p - g.point.coords).norm() < 1e-9,
                        "barycentric point off the ray"
                    );
                    assert!(bvh.occluded(&o, &d, f64::INFINITY));
                    assert!(
                        !bvh.occluded(&o, &d, g.t * (1.0 - 1e-9)),
                        "occluded before the first hit"
                    );
                }
                (None, None) => assert!(!bvh.occluded(&o, &d, f64::INFINITY)),
                // A disagreement is only acceptable for a ray grazing an edge.
                (g, w) => {
                    let edge = w.map(|w| w.2).unwrap_or(0.0);
                    assert!(edge < 1e-9, "BVH {g:?} vs oracle {w:?}");
                }
            }
        }
    }
    assert!(
        hits > checked / 4,
        "too few hits to be a test: {hits} of {checked}"
    );
}

#[test]
fn t_max_limits_the_search() {
    let mesh = box_mesh(Point3::new(-1.0, -1.0, 2.0), Point3::new(1.0, 1.0, 3.0));
    let bvh = Bvh::build(&mesh).unwrap();
    let o = Point3::new(0.1, 0.2, 0.0);
    let d = Vector3::z();
    let h = bvh.intersect(&o, &d, f64::INFINITY).unwrap();
    assert!(
        (h.t - 2.0).abs() < 1e-12,
        "front face at z = 2, got {}",
        h.t
    );
    assert!(
        (h.normal - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12,
        "-z side normal"
    );
    assert_eq!(
        mesh.face_labels.as_ref().unwrap()[h.face as usize],
        4,
        "-z side label"
    );
    assert!(bvh.intersect(&o, &d, 2.0).is_none(), "t_max is exclusive");
    // From inside the box the first hit is the back face.
    let h = bvh
        .intersect(&Point3::new(0.1, 0.2, 2.5), &d, f64::INFINITY)
        .unwrap();
    assert!((h.t - 0.5).abs() < 1e-12);
}

#[test]
fn closest_of_nested_spheres_is_chosen() {
    let mut mesh = icosphere(1.0, 3);
    let inner = icosphere(0.5, 3);
    let off = mesh.faces.len() as u32;
    let voff = mesh.vertices.len() as u32;
    mesh.vertices.extend(inner.vertices);
    mesh.faces.extend(
        inner
            .faces
            .iter()
            .map(|f| [f[0] + voff, f[1] + voff, f[2] + voff]),
    );
    let bvh = Bvh::build(&mesh).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..500 {
        let dir = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        )
        .normalize();
        let o = Point3::from(dir * -5.0);
        let h = bvh.intersect(&o, &dir, f64::INFINITY).unwrap();
        assert!(
            h.face < off,
            "the outer sphere must win: o {o} dir {dir} hit {h:?}"
        );
        // The inner sphere from the origin outward.
        let h = bvh
            .intersect(&Point3::origin(), &dir, f64::INFINITY)
            .unwrap();
        assert!(
            h.face >= off && h.t < 0.5 + 1e-9 && h.t > 0.5 * 0.98,
            "inner exit at {}",
            h.t
        );
    }
}

#[test]
fn closed_icosphere_is_watertight_at_vertices_and_edges() {
    let mesh = icosphere(1.0, 3);
    assert!(mesh.is_watertight(), "{:?}", mesh.watertight_report());
    let bvh = Bvh::build(&mesh).unwrap();
    let mut lost = 0;
    let mut cast = 0;
    // Rays aimed exactly at every vertex and every edge midpoint, from outside and from the
    // centre, must hit; a non-watertight test loses some of these.
    let mut targets: Vec<Point3<f64>> = mesh.vertices.clone();
    for f in &mesh.faces {
        for k in 0..3 {
            let a = mesh.vertices[f[k] as usize];
            let b = mesh.vertices[f[(k + 1) % 3] as usize];
            targets.push(nalgebra::center(&a, &b));
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for p in &targets {
        // From the centre outward (exactly one exit), and from outside through the target
        // toward a random interior point (entering there; tangent rays through a silhouette
        // vertex may legitimately miss, so none is cast).
        let c = Point3::new(
            rng.random_range(-0.4..0.4),
            rng.random_range(-0.4..0.4),
            rng.random_range(-0.4..0.4),
        );
        let outside = p + (p - c) * rng.random_range(0.5..3.0);
        for (o, d) in [(Point3::origin(), p.coords), (outside, c - outside)] {
            cast += 1;
            if bvh.intersect(&o, &d, f64::INFINITY).is_none() {
                lost += 1;
            }
        }
    }
    assert_eq!(lost, 0, "{lost} of {cast} rays through vertices/edges lost");
    // Axis-parallel rays through vertices (zero direction components hit the slab NaN case).
    for p in mesh.vertices.iter().take(200) {
        let o = Point3::new(p.x, p.y, -3.0);
        assert!(
            bvh.intersect(&o, &Vector3::z(), f64::INFINITY).is_some(),
            "axis ray at {p}"
        );
    }
}

#[test]
fn degenerate_triangles_are_skipped_and_bad_input_is_typed() {
    let mut mesh = box_mesh(Point3::new(-1.0, -1.0, 1.0), Point3::new(1.0, 1.0, 2.0));
    mesh.vertices.push(Point3::new(0.0, 0.0, 0.5));
    mesh.vertices.push(Point3::new(f64::NAN, 0.0, 0.5));
    let v = mesh.vertices.len() as u32;
    mesh.faces.push([0, 0, 1]); // repeated vertex
    mesh.faces.push([v - 2, v - 2, v - 2]);
    mesh.faces.push([v - 1, 0, 1]); // NaN corner
    mesh.face_labels = None;
    let bvh = Bvh::build(&mesh).unwrap();
    assert_eq!(bvh.degenerate_faces(), 3);
    assert_eq!(bvh.triangle_count(), 12);
    let o = Point3::origin();
    assert!(bvh
        .intersect(&o, &Vector3::new(f64::NAN, 0.0, 1.0), 10.0)
        .is_none());
    assert!(bvh.intersect(&o, &Vector3::zeros(), 10.0).is_none());
    assert!(matches!(
        bvh.try_intersect(&o, &Vector3::new(0.0, f64::INFINITY, 1.0), 10.0),
        Err(SimError::InvalidRay { .. })
    ));
    let rays = [
        Ray::try_new(o, Vector3::z()).unwrap(),
        Ray {
            origin: o,
            dir: Vector3::zeros(),
        },
    ];
    assert!(matches!(
        bvh.intersect_batch(&rays, 10.0),
        Err(SimError::InvalidRay { .. })
    ));
    let e = Bvh::build(&TriangleMesh::default()).unwrap_err();
    assert_eq!(
        e,
        SimError::EmptyMesh {
            faces: 0,
            degenerate: 0
        }
    );
    let only_bad = TriangleMesh {
        vertices: vec![
            Point3::origin(),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(2.0, 0.0, 0.0),
        ],
        faces: vec![[0, 1, 2]],
        ..Default::default()
    };
    assert_eq!(
        Bvh::build(&only_bad).unwrap_err(),
        SimError::EmptyMesh {
            faces: 1,
            degenerate: 1
        }
    );
    let bad_index = TriangleMesh {
        vertices: vec![Point3::origin()],
        faces: vec![[0, 1, 2]],
        ..Default::default()
    };
    assert!(matches!(
        Bvh::build(&bad_index),
        Err(SimError::InvalidParameter { .. })
    ));
}

#[test]
fn batch_equals_single_rays() {
    let mesh = icosphere(1.0, 4);
    let bvh = Bvh::build(&mesh).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let rays: Vec<Ray> = (0..2000)
        .map(|_| Ray {
            origin: Point3::new(
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
                -3.0,
            ),
            dir: Vector3::new(
                rng.random_range(-0.2..0.2),
                rng.random_range(-0.2..0.2),
                1.0,
            ),
        })
        .collect();
    let batch = bvh.intersect_batch(&rays, f64::INFINITY).unwrap();
    let mut hits = 0;
    for (r, b) in rays.iter().zip(&batch) {
        assert_eq!(*b, bvh.intersect(&r.origin, &r.dir, f64::INFINITY));
        hits += b.is_some() as usize;
    }
    assert!(hits > 250, "{hits} hits of 2000 (expected ~pi/16 of them)");
}
