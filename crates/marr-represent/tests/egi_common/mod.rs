//! Hand-built test meshes shared by the EGI, edge, sampling and Gauss-map tests (the
//! `marr_sim::parts` library was not available when these tests were written).
#![allow(dead_code, clippy::unwrap_used)]

use marr_geom::{Point3, TriangleMesh, UnitQuaternion, Vector3};
use marr_represent::egi::geodesic_sphere_mesh;
use std::collections::HashMap;

/// Orients every face of a convex mesh centred at `center` outwards.
fn orient_outwards(mesh: &mut TriangleMesh, center: Point3<f64>) {
    for f in 0..mesh.faces.len() {
        let [a, b, c] = mesh.triangle(f);
        let centroid = Point3::from((a.coords + b.coords + c.coords) / 3.0);
        if mesh.face_cross(f).dot(&(centroid - center)) < 0.0 {
            mesh.faces[f].swap(1, 2);
        }
    }
}

/// Axis-aligned box with side lengths `s` (metres) centred at the origin; 12 triangles.
pub fn box_mesh(s: [f64; 3]) -> TriangleMesh {
    let vertices = (0..8)
        .map(|i| {
            Point3::new(
                if i & 1 == 0 { -0.5 } else { 0.5 } * s[0],
                if i & 2 == 0 { -0.5 } else { 0.5 } * s[1],
                if i & 4 == 0 { -0.5 } else { 0.5 } * s[2],
            )
        })
        .collect();
    let quads = [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ];
    let mut faces = Vec::new();
    for q in quads {
        faces.push([q[0], q[1], q[2]]);
        faces.push([q[0], q[2], q[3]]);
    }
    let mut m = TriangleMesh::try_new(vertices, faces).unwrap();
    orient_outwards(&mut m, Point3::origin());
    m
}

/// Closed cylinder of `radius` and `length` along +z centred at the origin: `segments`
/// around, `rings` rows along the side, caps fanned from a centre vertex. Face labels: 0
/// side, 1 top cap, 2 bottom cap.
pub fn cylinder_mesh(radius: f64, length: f64, segments: usize, rings: usize) -> TriangleMesh {
    let mut v = Vec::new();
    for r in 0..=rings {
        let z = -0.5 * length + length * r as f64 / rings as f64;
        for s in 0..segments {
            let t = std::f64::consts::TAU * s as f64 / segments as f64;
            v.push(Point3::new(radius * t.cos(), radius * t.sin(), z));
        }
    }
    let top = v.len() as u32;
    v.push(Point3::new(0.0, 0.0, 0.5 * length));
    let bottom = v.len() as u32;
    v.push(Point3::new(0.0, 0.0, -0.5 * length));
    let idx = |r: usize, s: usize| (r * segments + s % segments) as u32;
    let mut faces = Vec::new();
    let mut labels = Vec::new();
    for r in 0..rings {
        for s in 0..segments {
            faces.push([idx(r, s), idx(r, s + 1), idx(r + 1, s + 1)]);
            faces.push([idx(r, s), idx(r + 1, s + 1), idx(r + 1, s)]);
            labels.extend([0, 0]);
        }
    }
    for s in 0..segments {
        faces.push([top, idx(rings, s), idx(rings, s + 1)]);
        labels.push(1);
        faces.push([bottom, idx(0, s + 1), idx(0, s)]);
        labels.push(2);
    }
    let mut m = TriangleMesh::try_new(v, faces).unwrap();
    m.face_labels = Some(labels);
    orient_outwards(&mut m, Point3::origin());
    m
}

/// Boundary of a union of unit voxels (edge `cell` metres) where `filled(i, j, k)`, for
/// `i, j, k` in `0..dims`; two triangles per exposed voxel face, vertices welded on the
/// lattice, faces oriented outwards.
pub fn voxel_mesh(
    dims: [i32; 3],
    cell: f64,
    filled: impl Fn(i32, i32, i32) -> bool,
) -> TriangleMesh {
    let inside = |i: i32, j: i32, k: i32| {
        i >= 0 && j >= 0 && k >= 0 && i < dims[0] && j < dims[1] && k < dims[2] && filled(i, j, k)
    };
    let mut index: HashMap<[i32; 3], u32> = HashMap::new();
    let mut vertices = Vec::new();
    let mut vid = |p: [i32; 3]| -> u32 {
        *index.entry(p).or_insert_with(|| {
            vertices.push(Point3::new(
                p[0] as f64 * cell,
                p[1] as f64 * cell,
                p[2] as f64 * cell,
            ));
            (vertices.len() - 1) as u32
        })
    };
    let mut faces = Vec::new();
    for i in 0..dims[0] {
        for j in 0..dims[1] {
            for k in 0..dims[2] {
                if !inside(i, j, k) {
                    continue;
                }
                for axis in 0..3 {
                    for sign in [-1i32, 1] {
                        let mut nb = [i, j, k];
                        nb[axis] += sign;
                        if inside(nb[0], nb[1], nb[2]) {
                            continue;
                        }
                        let (b, c) = ((axis + 1) % 3, (axis + 2) % 3);
                        let mut base = [i, j, k];
                        if sign > 0 {
                            base[axis] += 1;
                        }
                        let corner = |db: i32, dc: i32| {
                            let mut p = base;
                            p[b] += db;
                            p[c] += dc;
                            p
                        };
                        // (axis, b, c) is right-handed, so corners in (b, c) order face +axis.
                        let mut q = [
                            vid(corner(0, 0)),
                            vid(corner(1, 0)),
                            vid(corner(1, 1)),
                            vid(corner(0, 1)),
                        ];
                        if sign < 0 {
                            q.reverse();
                        }
                        faces.push([q[0], q[1], q[2]]);
                        faces.push([q[0], q[2], q[3]]);
                    }
                }
            }
        }
    }
    TriangleMesh::try_new(vertices, faces).unwrap()
}

/// A 6 x 6 x 3 block of `cell`-sized voxels with a 2 x 2 x 2 pocket cut into the middle of
/// its top: 12 outer box edges, 4 convex pocket-rim edges, 8 concave pocket edges.
pub fn pocket_block(cell: f64) -> TriangleMesh {
    voxel_mesh([6, 6, 3], cell, |i, j, k| {
        !((2..4).contains(&i) && (2..4).contains(&j) && k >= 1)
    })
}

/// A star-shaped, non-symmetric closed "lumpy sphere": a geodesic sphere whose radius varies
/// smoothly with direction (no rotational symmetry), without vertex normals.
pub fn lumpy_sphere(level: usize, radius: f64) -> TriangleMesh {
    let mut m = geodesic_sphere_mesh(level, 1.0).unwrap();
    for p in &mut m.vertices {
        let d = p.coords;
        let s = 1.0
            + 0.25 * d.x
            + 0.2 * d.y * d.y
            + 0.3 * (d.z.max(0.0)).powi(3)
            + 0.1 * d.x * d.y * d.z;
        *p = Point3::from(d * (radius * s));
    }
    m.vertex_normals = None;
    m
}

/// Height field `z = a (x^2 - y^2)` on an `n x n` grid over `[-half, half]^2` (a saddle).
pub fn saddle_mesh(n: usize, half: f64, a: f64) -> TriangleMesh {
    let mut v = Vec::new();
    for j in 0..n {
        for i in 0..n {
            let x = -half + 2.0 * half * i as f64 / (n - 1) as f64;
            let y = -half + 2.0 * half * j as f64 / (n - 1) as f64;
            v.push(Point3::new(x, y, a * (x * x - y * y)));
        }
    }
    let id = |i: usize, j: usize| (j * n + i) as u32;
    let mut faces = Vec::new();
    for j in 0..n - 1 {
        for i in 0..n - 1 {
            // One diagonal direction: every interior vertex has valence 6 (an alternating
            // pattern mixes valence 4 and 8, which the 1/3 vertex-area rule handles badly).
            faces.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            faces.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    TriangleMesh::try_new(v, faces).unwrap()
}

/// The mesh rotated by `q` about the origin (vertex normals rotated too).
pub fn rotate_mesh(mesh: &TriangleMesh, q: &UnitQuaternion<f64>) -> TriangleMesh {
    let mut m = mesh.clone();
    for p in &mut m.vertices {
        *p = q * *p;
    }
    if let Some(n) = &mut m.vertex_normals {
        for v in n {
            *v = q * *v;
        }
    }
    m
}

/// A reproducible pseudo-random rotation (SplitMix64 of `seed`, uniform on SO(3) by the
/// Shoemake subgroup algorithm).
pub fn random_rotation(seed: u64) -> UnitQuaternion<f64> {
    let mut s = seed;
    let mut next = || {
        s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = s;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    let (u1, u2, u3) = (next(), next(), next());
    let tau = std::f64::consts::TAU;
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        b * (tau * u3).cos(),
        a * (tau * u2).sin(),
        a * (tau * u2).cos(),
        b * (tau * u3).sin(),
    ))
}

/// A unit vector from spherical angles.
pub fn dir(theta: f64, phi: f64) -> Vector3<f64> {
    Vector3::new(
        theta.sin() * phi.cos(),
        theta.sin() * phi.sin(),
        theta.cos(),
    )
}

/// A convex polyhedron from its faces' corner points (any order within a face): corners are
/// sorted around each face's centroid, fanned into triangles, welded and oriented outwards
/// from the mean of all corners.
pub fn convex_polyhedron(faces: &[Vec<Point3<f64>>]) -> TriangleMesh {
    let all: Vec<Point3<f64>> = faces.iter().flatten().copied().collect();
    let center =
        Point3::from(all.iter().map(|p| p.coords).sum::<Vector3<f64>>() / all.len() as f64);
    let mut m = TriangleMesh::default();
    for face in faces {
        let c =
            Point3::from(face.iter().map(|p| p.coords).sum::<Vector3<f64>>() / face.len() as f64);
        let n = (c - center).normalize();
        let u = (face[0] - c).normalize();
        let v = n.cross(&u);
        let mut pts = face.clone();
        pts.sort_by(|a, b| {
            let ta = (a - c).dot(&v).atan2((a - c).dot(&u));
            let tb = (b - c).dot(&v).atan2((b - c).dot(&u));
            ta.total_cmp(&tb)
        });
        let base = m.vertices.len() as u32;
        m.vertices.extend(pts.iter().copied());
        for k in 1..pts.len() as u32 - 1 {
            m.faces.push([base, base + k, base + k + 1]);
        }
    }
    m.weld(1e-12);
    orient_outwards(&mut m, center);
    m
}

/// A box with sides `s` centred at the origin whose (+,+,+) corner is cut off by the plane
/// through the points `t[i]` metres from the corner along each edge: a convex polyhedron
/// with 7 faces and no rotational symmetry (for unequal `s` and `t`).
pub fn chamfered_box(s: [f64; 3], t: [f64; 3]) -> TriangleMesh {
    let h = [0.5 * s[0], 0.5 * s[1], 0.5 * s[2]];
    let corner = |sx: f64, sy: f64, sz: f64| Point3::new(sx * h[0], sy * h[1], sz * h[2]);
    let cut = [
        Point3::new(h[0] - t[0], h[1], h[2]),
        Point3::new(h[0], h[1] - t[1], h[2]),
        Point3::new(h[0], h[1], h[2] - t[2]),
    ];
    let mut faces = Vec::new();
    for axis in 0..3 {
        for sign in [-1.0, 1.0] {
            let mut pts = Vec::new();
            for a in [-1.0, 1.0] {
                for b in [-1.0, 1.0] {
                    let mut sg = [0.0; 3];
                    sg[axis] = sign;
                    sg[(axis + 1) % 3] = a;
                    sg[(axis + 2) % 3] = b;
                    if sg == [1.0, 1.0, 1.0] {
                        // The cut corner: the two cut points lying in this face instead.
                        for (k, p) in cut.iter().enumerate() {
                            if k != axis {
                                pts.push(*p);
                            }
                        }
                    } else {
                        pts.push(corner(sg[0], sg[1], sg[2]));
                    }
                }
            }
            faces.push(pts);
        }
    }
    faces.push(cut.to_vec());
    convex_polyhedron(&faces)
}
