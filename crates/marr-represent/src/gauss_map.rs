//! Gaussian curvature of polygon meshes by the Gauss-map area ratio (seed 000, "Surface
//! curvature representation": "For models in the form of subdivided polygons, we use an
//! alternative definition of Gaussian curvature used in EGI. The Gaussian curvature of a
//! small polygon can be approximated by the ratio of the area of regions enclosed by normals
//! of vertices on the Gaussian sphere to the actual area of the polygon").
//!
//! Two estimates, both signed by convexity through the orientation of the spherical polygon:
//! - **per vertex**: the normals of the faces around a vertex, in their cyclic order, span a
//!   spherical polygon; its signed area divided by the vertex's share of the surrounding
//!   face area (one third of each face) is `K`. Around a convex vertex the normals turn the
//!   same way as the faces (positive area), around a saddle the opposite way (negative). For
//!   a polyhedral vertex this area equals the angle defect, so the sum over a closed mesh is
//!   `2 pi chi` (Gauss-Bonnet; 4 pi for a sphere);
//! - **per face** (the seed's literal definition): the signed area of the spherical
//!   triangle of the face's three vertex normals divided by the face area.
//!
//! Spherical areas by Van Oosterom & Strackee's formula ([`crate::egi::spherical_triangle_area`]),
//! the polygon as a fan from its first normal. Boundary and non-manifold vertices get NaN.
//!
//! Written by hand: a few lines over the mesh's half-edges; no crate does it on marr's types.

use crate::egi::spherical_triangle_area;
use marr_geom::{GeomError, TriangleMesh, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Errors of [`gauss_map_curvature`].
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum GaussMapError {
    /// The mesh is invalid.
    #[error("invalid mesh: {0}")]
    Geom(#[from] GeomError),
}

/// Which vertex normals the per-face estimate uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum VertexNormalSource {
    /// The mesh's own vertex normals when present (exact for a tessellated CAD surface),
    /// else area-weighted face normals.
    #[default]
    MeshOrAreaWeighted,
    /// Always area-weighted face normals.
    AreaWeighted,
}

/// Parameters of [`gauss_map_curvature`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct GaussMapParams {
    /// Vertex normals of the per-face estimate. Default: the mesh's (the seed's CAD
    /// polygons carry the surface normal at their vertices).
    pub vertex_normals: VertexNormalSource,
}

/// Result of [`gauss_map_curvature`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaussMapCurvature {
    /// Gaussian curvature per vertex (1/m^2); NaN on boundary, non-manifold or isolated
    /// vertices.
    pub vertex_gaussian: Vec<f64>,
    /// Signed area (steradians) of each vertex's face-normal polygon (NaN as above).
    pub vertex_gauss_map_area: Vec<f64>,
    /// Each vertex's share of its faces' area (m^2): one third of each.
    pub vertex_area: Vec<f64>,
    /// Gaussian curvature per face from its vertex normals (1/m^2); NaN for degenerate faces.
    pub face_gaussian: Vec<f64>,
    /// Signed area (steradians) of each face's vertex-normal triangle.
    pub face_gauss_map_area: Vec<f64>,
}

/// Gauss-map Gaussian curvature per vertex and per face (see the module doc).
///
/// # Errors
/// [`GaussMapError::Geom`] for an invalid mesh.
///
/// # Example
/// ```
/// use marr_represent::egi::geodesic_sphere_mesh;
/// use marr_represent::gauss_map::{gauss_map_curvature, GaussMapParams};
/// let r = 0.05;
/// let sphere = geodesic_sphere_mesh(4, r).unwrap();
/// let k = gauss_map_curvature(&sphere, &GaussMapParams::default()).unwrap();
/// let total: f64 = k.vertex_gauss_map_area.iter().sum();
/// assert!((total - 4.0 * std::f64::consts::PI).abs() < 1e-9); // Gauss-Bonnet
/// ```
pub fn gauss_map_curvature(
    mesh: &TriangleMesh,
    params: &GaussMapParams,
) -> Result<GaussMapCurvature, GaussMapError> {
    mesh.validate()?;
    let nv = mesh.vertices.len();
    let face_n = mesh.face_normals();
    let mut vertex_area = vec![0.0; nv];
    let mut incident = vec![0usize; nv];
    // Half-edge (v -> x) of face (v, x, y): the face and y.
    let mut next: HashMap<(u32, u32), (u32, u32)> = HashMap::with_capacity(mesh.faces.len() * 3);
    let mut bad_vertex = vec![false; nv];
    for (f, face) in mesh.faces.iter().enumerate() {
        let a = 0.5 * mesh.face_cross(f).norm();
        for k in 0..3 {
            let (v, x, y) = (face[k], face[(k + 1) % 3], face[(k + 2) % 3]);
            vertex_area[v as usize] += a / 3.0;
            incident[v as usize] += 1;
            if next.insert((v, x), (f as u32, y)).is_some() {
                bad_vertex[v as usize] = true; // repeated directed edge: non-manifold
            }
        }
    }
    let mut first_face: Vec<Option<(u32, u32, u32)>> = vec![None; nv];
    for (f, face) in mesh.faces.iter().enumerate() {
        for k in 0..3 {
            let v = face[k] as usize;
            if first_face[v].is_none() {
                first_face[v] = Some((f as u32, face[(k + 1) % 3], face[(k + 2) % 3]));
            }
        }
    }
    let mut vertex_gauss_map_area = vec![f64::NAN; nv];
    let mut vertex_gaussian = vec![f64::NAN; nv];
    let mut ring: Vec<Vector3<f64>> = Vec::new();
    for v in 0..nv {
        let Some((f0, x0, y0)) = first_face[v] else {
            continue;
        };
        if bad_vertex[v] {
            continue;
        }
        ring.clear();
        ring.push(face_n[f0 as usize]);
        let mut y = y0;
        let mut closed = false;
        for _ in 0..incident[v] {
            if y == x0 {
                closed = true;
                break;
            }
            match next.get(&(v as u32, y)) {
                Some(&(f, yn)) => {
                    ring.push(face_n[f as usize]);
                    y = yn;
                }
                None => break,
            }
        }
        if !closed || ring.len() != incident[v] || ring.iter().any(|n| n.norm_squared() == 0.0) {
            continue;
        }
        let mut omega = 0.0;
        for i in 1..ring.len().saturating_sub(1) {
            omega += spherical_triangle_area(&ring[0], &ring[i], &ring[i + 1]);
        }
        vertex_gauss_map_area[v] = omega;
        if vertex_area[v] > 0.0 {
            vertex_gaussian[v] = omega / vertex_area[v];
        }
    }
    let vn: Vec<Vector3<f64>> = match (&mesh.vertex_normals, params.vertex_normals) {
        (Some(n), VertexNormalSource::MeshOrAreaWeighted) => n
            .iter()
            .map(|m| {
                let l = m.norm();
                if l > 0.0 {
                    m / l
                } else {
                    *m
                }
            })
            .collect(),
        _ => mesh.compute_vertex_normals(),
    };
    let mut face_gaussian = Vec::with_capacity(mesh.faces.len());
    let mut face_gauss_map_area = Vec::with_capacity(mesh.faces.len());
    for (f, face) in mesh.faces.iter().enumerate() {
        let [a, b, c] = face.map(|i| vn[i as usize]);
        let omega = spherical_triangle_area(&a, &b, &c);
        let area = 0.5 * mesh.face_cross(f).norm();
        face_gauss_map_area.push(omega);
        face_gaussian.push(if area > 0.0 { omega / area } else { f64::NAN });
    }
    Ok(GaussMapCurvature {
        vertex_gaussian,
        vertex_gauss_map_area,
        vertex_area,
        face_gaussian,
        face_gauss_map_area,
    })
}
