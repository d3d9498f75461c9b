//! Geodesic subdivision of the sphere: the regular icosahedron and its 4-to-1 midpoint
//! subdivision with vertices projected back onto the sphere.
//!
//! One implementation serves the extended Gaussian image's hierarchical tessellation
//! (`marr_represent::egi::Icosphere`, which needs the parent-to-child cell order), the
//! simulator's test spheres and the curvature tests ([`TriangleMesh::icosphere`]).
//! Written by hand: it is forty lines and no mesh crate in the workspace provides it with a
//! guaranteed child order.

use crate::TriangleMesh;
use nalgebra::{Point3, Vector3};
use std::collections::HashMap;

/// Highest subdivision level [`TriangleMesh::icosphere`] builds: `20 * 4^10` = 20,971,520
/// faces (about 1 GB of mesh); higher requests are clamped.
pub const MAX_ICOSPHERE_LEVEL: u32 = 10;

/// The regular icosahedron inscribed in the unit sphere: 12 unit vertex directions and 20
/// faces, each counter-clockwise seen from outside (outward normals by the right-hand rule).
pub fn icosahedron() -> (Vec<Vector3<f64>>, Vec<[u32; 3]>) {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let vertices: Vec<Vector3<f64>> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .iter()
    .map(|p| Vector3::from(*p).normalize())
    .collect();
    let mut faces: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for f in &mut faces {
        let [a, b, c] = f.map(|i| vertices[i as usize]);
        if a.cross(&b).dot(&c) < 0.0 {
            f.swap(1, 2);
        }
    }
    (vertices, faces)
}

/// One level of geodesic subdivision: every face `[a, b, c]` is split at its edge midpoints
/// (projected onto the unit sphere and appended to `vertices`, shared between the two faces
/// of an edge) into the four children `[a, ab, ca]`, `[ab, b, bc]`, `[ca, bc, c]`,
/// `[ab, bc, ca]`, so face `i` has children `4i..4i + 4` and orientation is preserved.
///
/// `vertices` must hold unit vectors and every index in `faces` must be in range (both hold
/// for the output of [`icosahedron`] and of earlier calls).
pub fn subdivide_sphere(vertices: &mut Vec<Vector3<f64>>, faces: &[[u32; 3]]) -> Vec<[u32; 3]> {
    let mut mid: HashMap<(u32, u32), u32> = HashMap::with_capacity(faces.len() * 2);
    let mut next = Vec::with_capacity(faces.len() * 4);
    let mut midpoint = |p: u32, q: u32, vertices: &mut Vec<Vector3<f64>>| -> u32 {
        *mid.entry((p.min(q), p.max(q))).or_insert_with(|| {
            let m = (vertices[p as usize] + vertices[q as usize]).normalize();
            vertices.push(m);
            (vertices.len() - 1) as u32
        })
    };
    for &[a, b, c] in faces {
        let ab = midpoint(a, b, vertices);
        let bc = midpoint(b, c, vertices);
        let ca = midpoint(c, a, vertices);
        next.extend([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
    }
    next
}

impl TriangleMesh {
    /// A geodesic icosphere of `radius` (metres) centred at the origin: the icosahedron with
    /// every face split into four `level` times (`20 * 4^level` faces, `10 * 4^level + 2`
    /// vertices), vertices on the sphere, faces counter-clockwise seen from outside (closed,
    /// watertight). The exact outward unit normals are stored as vertex normals.
    ///
    /// `level` is clamped to [`MAX_ICOSPHERE_LEVEL`].
    ///
    /// # Example
    /// ```
    /// use marr_geom::TriangleMesh;
    /// let s = TriangleMesh::icosphere(2.0, 2);
    /// assert_eq!((s.vertices.len(), s.faces.len()), (162, 320));
    /// assert!(s.vertices.iter().all(|p| (p.coords.norm() - 2.0).abs() < 1e-12));
    /// ```
    pub fn icosphere(radius: f64, level: u32) -> TriangleMesh {
        let (mut dirs, mut faces) = icosahedron();
        for _ in 0..level.min(MAX_ICOSPHERE_LEVEL) {
            faces = subdivide_sphere(&mut dirs, &faces);
        }
        TriangleMesh {
            vertices: dirs.iter().map(|d| Point3::from(d * radius)).collect(),
            faces,
            vertex_normals: Some(dirs),
            ..Default::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn icosphere_is_closed_outward_and_euler_two() {
        for level in 0..4 {
            let m = TriangleMesh::icosphere(1.5, level);
            let n = 4usize.pow(level);
            assert_eq!(m.faces.len(), 20 * n);
            assert_eq!(m.vertices.len(), 10 * n + 2);
            let rep = m.watertight_report();
            assert!(rep.watertight, "level {level}: {rep:?}");
            // Outward: every face normal points away from the centre.
            for f in &m.faces {
                let [a, b, c] = f.map(|i| m.vertices[i as usize].coords);
                let nrm = (b - a).cross(&(c - a));
                assert!(nrm.dot(&(a + b + c)) > 0.0, "inward face at level {level}");
            }
            // Volume approaches 4/3 pi r^3 from below.
            let vol: f64 = m
                .faces
                .iter()
                .map(|f| {
                    let [a, b, c] = f.map(|i| m.vertices[i as usize].coords);
                    a.dot(&b.cross(&c)) / 6.0
                })
                .sum();
            let sphere = 4.0 / 3.0 * std::f64::consts::PI * 1.5f64.powi(3);
            assert!(
                vol < sphere && vol > 0.6 * sphere,
                "volume {vol} vs {sphere}"
            );
        }
    }

    #[test]
    fn children_follow_parents() {
        let (mut v, f0) = icosahedron();
        let f1 = subdivide_sphere(&mut v, &f0);
        for (i, parent) in f0.iter().enumerate() {
            for child in &f1[4 * i..4 * i + 4] {
                // Every child's centroid lies inside its parent's spherical triangle.
                let c = child.iter().map(|&k| v[k as usize]).sum::<Vector3<f64>>();
                let p = parent.map(|k| v[k as usize]);
                for e in 0..3 {
                    let plane = p[e].cross(&p[(e + 1) % 3]);
                    assert!(plane.dot(&c) > 0.0, "child of {i} outside edge {e}");
                }
            }
        }
    }
}
