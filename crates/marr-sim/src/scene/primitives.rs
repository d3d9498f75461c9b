//! Small closed and open test meshes for the simulator: a geodesic icosphere, an axis-aligned
//! box, a rectangle and a height-field grid. (The CAD part library lives in `crate::parts`;
//! these exist so the simulator's tests and benchmark need nothing else.)

use marr_geom::{Point3, TriangleMesh};

/// A geodesic icosphere of `radius` (metres) centred at the origin: the icosahedron with
/// every triangle split into four `level` times (`20 * 4^level` faces), vertices projected
/// onto the sphere, faces counter-clockwise seen from outside (closed, watertight).
///
/// `level` is clamped to 10 (21M faces). This is [`TriangleMesh::icosphere`] without the
/// vertex normals (the simulator's meshes carry none unless asked).
pub fn icosphere(radius: f64, level: u32) -> TriangleMesh {
    TriangleMesh {
        vertex_normals: None,
        ..TriangleMesh::icosphere(radius, level)
    }
}

/// The closed box `[min, max]` as 12 triangles, counter-clockwise seen from outside; face
/// labels 0..6 name its sides (-x, +x, -y, +y, -z, +z).
pub fn box_mesh(min: Point3<f64>, max: Point3<f64>) -> TriangleMesh {
    let c = |i: usize| {
        Point3::new(
            if i & 1 == 0 { min.x } else { max.x },
            if i & 2 == 0 { min.y } else { max.y },
            if i & 4 == 0 { min.z } else { max.z },
        )
    };
    let vertices = (0..8).map(c).collect();
    // Quads counter-clockwise seen from outside.
    let quads: [[u32; 4]; 6] = [
        [0, 4, 6, 2], // -x
        [1, 3, 7, 5], // +x
        [0, 1, 5, 4], // -y
        [2, 6, 7, 3], // +y
        [0, 2, 3, 1], // -z
        [4, 5, 7, 6], // +z
    ];
    let mut faces = Vec::with_capacity(12);
    let mut labels = Vec::with_capacity(12);
    for (l, q) in quads.iter().enumerate() {
        faces.push([q[0], q[1], q[2]]);
        faces.push([q[0], q[2], q[3]]);
        labels.extend([l as u32, l as u32]);
    }
    TriangleMesh {
        vertices,
        faces,
        face_labels: Some(labels),
        ..Default::default()
    }
}

/// The rectangle `z = z0`, `x0 <= x <= x1`, `y0 <= y <= y1` as two triangles with normal
/// `+z` (face labels 0 and 1).
pub fn rectangle(x0: f64, x1: f64, y0: f64, y1: f64, z0: f64) -> TriangleMesh {
    TriangleMesh {
        vertices: vec![
            Point3::new(x0, y0, z0),
            Point3::new(x1, y0, z0),
            Point3::new(x1, y1, z0),
            Point3::new(x0, y1, z0),
        ],
        faces: vec![[0, 1, 2], [0, 2, 3]],
        face_labels: Some(vec![0, 1]),
        ..Default::default()
    }
}

/// A height field `z = height(x, y)` over `[x0, x1] x [y0, y1]` sampled on an
/// `nx x ny` vertex grid (`nx, ny >= 2`, else an empty mesh), two triangles per cell, normals
/// toward `+z`.
pub fn height_field(
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
    nx: usize,
    ny: usize,
    height: impl Fn(f64, f64) -> f64,
) -> TriangleMesh {
    if nx < 2 || ny < 2 {
        return TriangleMesh::default();
    }
    let mut vertices = Vec::with_capacity(nx * ny);
    for j in 0..ny {
        let y = y0 + (y1 - y0) * j as f64 / (ny - 1) as f64;
        for i in 0..nx {
            let x = x0 + (x1 - x0) * i as f64 / (nx - 1) as f64;
            vertices.push(Point3::new(x, y, height(x, y)));
        }
    }
    let mut faces = Vec::with_capacity(2 * (nx - 1) * (ny - 1));
    for j in 0..ny - 1 {
        for i in 0..nx - 1 {
            let a = (j * nx + i) as u32;
            let b = a + 1;
            let c = a + nx as u32;
            let d = c + 1;
            faces.push([a, b, d]);
            faces.push([a, d, c]);
        }
    }
    TriangleMesh {
        vertices,
        faces,
        ..Default::default()
    }
}
