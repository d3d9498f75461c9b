//! Discrete curvature of triangle meshes after Meyer, Desbrun, Schröder and Barr, *Discrete
//! Differential-Geometry Operators for Triangulated 2-Manifolds* (2003):
//! - mean curvature from the cotangent Laplace-Beltrami operator,
//!   `K(x_i) = (1 / 2A) Σ_j (cot α_ij + cot β_ij)(x_i - x_j) = 2 H n`, with `A` the mixed
//!   Voronoi area (Voronoi area for non-obtuse triangles, half / quarter of the triangle
//!   area at / beside an obtuse corner); the sign of `H` is that of `K(x_i) · n_i` with the
//!   area-weighted outward vertex normal `n_i` (convex positive, module convention);
//! - Gaussian curvature from the angle deficit `(2π - Σ θ_j) / A`, so `Σ_i K_i A_i` equals
//!   `2π χ` exactly (Gauss-Bonnet) on a closed mesh;
//! - `k1, k2 = H ± sqrt(max(H² - K, 0))` (the discriminant is clamped at 0).
//!
//! Principal **directions are not estimated** (NaN): fitting a per-vertex curvature tensor
//! is left for later. Boundary vertices (an edge used by one face) and vertices without a
//! non-degenerate face get NaN everywhere.

use super::{CurvatureField, LocalCurvature};
use marr_geom::{TriangleMesh, Vector3};

/// Result of [`curvature_mesh`]: the field plus the mixed areas used.
#[derive(Debug, Clone, PartialEq)]
pub struct MeshCurvature {
    /// Per-vertex curvature (directions NaN, see the module doc).
    pub field: CurvatureField,
    /// Mixed Voronoi area of each vertex (m^2).
    pub mixed_area: Vec<f64>,
    /// Angle deficit of each vertex, `2π - Σ θ` (radians; NaN on the boundary).
    pub angle_deficit: Vec<f64>,
}

fn cot(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let c = a.cross(b).norm();
    if c > 0.0 {
        a.dot(b) / c
    } else {
        0.0
    }
}

/// Per-vertex Meyer et al. curvature of `mesh` (faces counter-clockwise seen from outside).
pub fn curvature_mesh(mesh: &TriangleMesh) -> MeshCurvature {
    let nv = mesh.vertices.len();
    let mut area = vec![0.0; nv];
    let mut angle_sum = vec![0.0; nv];
    let mut lap = vec![Vector3::zeros(); nv];
    let mut normal = vec![Vector3::zeros(); nv];
    for (fi, f) in mesh.faces.iter().enumerate() {
        let idx = [f[0] as usize, f[1] as usize, f[2] as usize];
        if idx.iter().any(|&v| v >= nv) || idx[0] == idx[1] || idx[1] == idx[2] || idx[0] == idx[2]
        {
            continue;
        }
        let p = idx.map(|v| mesh.vertices[v]);
        let cross = mesh.face_cross(fi);
        let tri_area = 0.5 * cross.norm();
        if tri_area.is_nan() || tri_area <= 0.0 {
            continue;
        }
        let mut ang = [0.0; 3];
        let mut cots = [0.0; 3];
        for k in 0..3 {
            let a = p[(k + 1) % 3] - p[k];
            let b = p[(k + 2) % 3] - p[k];
            ang[k] = a.angle(&b);
            cots[k] = cot(&a, &b);
        }
        let obtuse = ang.iter().position(|&a| a > std::f64::consts::FRAC_PI_2);
        for k in 0..3 {
            let (i, j, l) = (k, (k + 1) % 3, (k + 2) % 3);
            angle_sum[idx[i]] += ang[i];
            normal[idx[i]] += cross;
            // Edge i-j is opposite corner l, edge i-l opposite corner j.
            let eij = p[i] - p[j];
            let eil = p[i] - p[l];
            lap[idx[i]] += eij * cots[l] + eil * cots[j];
            area[idx[i]] += match obtuse {
                None => 0.125 * (eij.norm_squared() * cots[l] + eil.norm_squared() * cots[j]),
                Some(o) if o == i => 0.5 * tri_area,
                Some(_) => 0.25 * tri_area,
            };
        }
    }
    let mut boundary = vec![false; nv];
    for ((a, b), faces) in mesh.edge_faces() {
        if faces.len() != 2 {
            for v in [a, b] {
                if let Some(x) = boundary.get_mut(v as usize) {
                    *x = true;
                }
            }
        }
    }
    let mut local = vec![LocalCurvature::NAN; nv];
    let mut deficit = vec![f64::NAN; nv];
    for i in 0..nv {
        let Some(n) = normal[i].try_normalize(1e-300) else {
            continue;
        };
        if boundary[i] || area[i].is_nan() || area[i] <= 0.0 {
            continue;
        }
        let kn = lap[i] / (2.0 * area[i]);
        let h = 0.5 * kn.norm() * kn.dot(&n).signum();
        deficit[i] = std::f64::consts::TAU - angle_sum[i];
        let k = deficit[i] / area[i];
        let disc = (h * h - k).max(0.0).sqrt();
        local[i] = LocalCurvature {
            k1: h + disc,
            k2: h - disc,
            normal: n,
            ..LocalCurvature::NAN
        };
    }
    // H and K as computed (from_local would recompute them from the clamped k1, k2).
    let mut field = CurvatureField::from_local(&local);
    for i in 0..nv {
        if !deficit[i].is_nan() {
            let kn = lap[i] / (2.0 * area[i]);
            let n = field.normals[i];
            field.mean[i] = 0.5 * kn.norm() * kn.dot(&n).signum();
            field.gaussian[i] = deficit[i] / area[i];
        }
    }
    MeshCurvature {
        field,
        mixed_area: area,
        angle_deficit: deficit,
    }
}
