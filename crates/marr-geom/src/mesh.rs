//! Triangle meshes with edge adjacency and a watertightness check.

use crate::{Aabb, GeomError, PointCloud, Rgba, ScalarField};
use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// An indexed triangle mesh (positions in metres, faces counter-clockwise seen from outside).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TriangleMesh {
    /// Vertex positions (metres).
    pub vertices: Vec<Point3<f64>>,
    /// Triangles as vertex indices, counter-clockwise seen from the side the normal points to.
    pub faces: Vec<[u32; 3]>,
    /// Optional per-vertex unit normals.
    pub vertex_normals: Option<Vec<Vector3<f64>>>,
    /// Optional per-vertex colours.
    pub vertex_colors: Option<Vec<Rgba>>,
    /// Optional per-face labels (surface / part ids).
    pub face_labels: Option<Vec<u32>>,
    /// Further per-vertex scalars.
    pub vertex_scalars: Vec<ScalarField>,
}

/// Result of [`TriangleMesh::watertight_report`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct WatertightReport {
    /// Number of distinct undirected edges.
    pub edges: usize,
    /// Edges used by exactly one face (open boundary).
    pub boundary_edges: usize,
    /// Edges used by three or more faces.
    pub non_manifold_edges: usize,
    /// Edges whose two faces traverse them in the same direction (inconsistent orientation).
    pub inconsistent_edges: usize,
    /// Faces with a repeated vertex index or zero area.
    pub degenerate_faces: usize,
    /// True when every edge is shared by exactly two consistently oriented faces.
    pub watertight: bool,
}

/// Undirected edge key with the smaller index first.
#[inline]
fn edge_key(a: u32, b: u32) -> (u32, u32) {
    if a < b {
        (a, b)
    } else {
        (b, a)
    }
}

impl TriangleMesh {
    /// A mesh from vertices and faces, checking every index.
    ///
    /// # Errors
    /// [`GeomError::BadVertexIndex`] for the first face referring past the vertex array.
    ///
    /// # Example
    /// ```
    /// use marr_geom::{TriangleMesh, Point3};
    /// let m = TriangleMesh::try_new(
    ///     vec![Point3::origin(), Point3::new(1.0, 0.0, 0.0), Point3::new(0.0, 1.0, 0.0)],
    ///     vec![[0, 1, 2]],
    /// ).unwrap();
    /// assert!((m.area() - 0.5).abs() < 1e-12);
    /// ```
    pub fn try_new(vertices: Vec<Point3<f64>>, faces: Vec<[u32; 3]>) -> Result<Self, GeomError> {
        let m = Self {
            vertices,
            faces,
            ..Default::default()
        };
        m.validate()?;
        Ok(m)
    }

    /// Checks face indices and attribute lengths.
    ///
    /// # Errors
    /// [`GeomError::BadVertexIndex`] or [`GeomError::LengthMismatch`].
    pub fn validate(&self) -> Result<(), GeomError> {
        let n = self.vertices.len();
        for (fi, f) in self.faces.iter().enumerate() {
            for &v in f {
                if v as usize >= n {
                    return Err(GeomError::BadVertexIndex {
                        face: fi,
                        vertex: v,
                        vertex_count: n,
                    });
                }
            }
        }
        let check = |what: &str, expected: usize, got: Option<usize>| match got {
            Some(got) if got != expected => Err(GeomError::LengthMismatch {
                what: what.into(),
                expected,
                got,
            }),
            _ => Ok(()),
        };
        check(
            "vertex_normals",
            n,
            self.vertex_normals.as_ref().map(Vec::len),
        )?;
        check(
            "vertex_colors",
            n,
            self.vertex_colors.as_ref().map(Vec::len),
        )?;
        check(
            "face_labels",
            self.faces.len(),
            self.face_labels.as_ref().map(Vec::len),
        )?;
        for s in &self.vertex_scalars {
            check(&s.name, n, Some(s.values.len()))?;
        }
        Ok(())
    }

    /// The three corner positions of face `f`.
    #[inline]
    pub fn triangle(&self, f: usize) -> [Point3<f64>; 3] {
        let [a, b, c] = self.faces[f];
        [
            self.vertices[a as usize],
            self.vertices[b as usize],
            self.vertices[c as usize],
        ]
    }

    /// Unnormalised face normal `(b - a) x (c - a)`; its length is twice the face area.
    #[inline]
    pub fn face_cross(&self, f: usize) -> Vector3<f64> {
        let [a, b, c] = self.triangle(f);
        (b - a).cross(&(c - a))
    }

    /// Unit face normals (zero vector for degenerate faces).
    pub fn face_normals(&self) -> Vec<Vector3<f64>> {
        (0..self.faces.len())
            .map(|f| {
                let n = self.face_cross(f);
                let l = n.norm();
                if l > 0.0 {
                    n / l
                } else {
                    Vector3::zeros()
                }
            })
            .collect()
    }

    /// Area-weighted vertex normals (unit; zero where no non-degenerate face touches).
    pub fn compute_vertex_normals(&self) -> Vec<Vector3<f64>> {
        let mut acc = vec![Vector3::zeros(); self.vertices.len()];
        for (f, face) in self.faces.iter().enumerate() {
            let n = self.face_cross(f);
            for &v in face {
                acc[v as usize] += n;
            }
        }
        for n in &mut acc {
            let l = n.norm();
            if l > 0.0 {
                *n /= l;
            }
        }
        acc
    }

    /// Total surface area (square metres).
    pub fn area(&self) -> f64 {
        (0..self.faces.len())
            .map(|f| 0.5 * self.face_cross(f).norm())
            .sum()
    }

    /// Bounding box of the vertices.
    pub fn bounding_box(&self) -> Option<Aabb> {
        Aabb::from_points(&self.vertices)
    }

    /// Map from each undirected edge `(min, max)` to the faces using it, in face order.
    pub fn edge_faces(&self) -> HashMap<(u32, u32), Vec<u32>> {
        let mut map: HashMap<(u32, u32), Vec<u32>> = HashMap::with_capacity(self.faces.len() * 2);
        for (fi, f) in self.faces.iter().enumerate() {
            for k in 0..3 {
                map.entry(edge_key(f[k], f[(k + 1) % 3]))
                    .or_default()
                    .push(fi as u32);
            }
        }
        map
    }

    /// For each face and each of its edges `k` (from corner `k` to `k+1`), the neighbouring
    /// face across that edge, or `None` on a boundary or non-manifold edge.
    pub fn face_adjacency(&self) -> Vec<[Option<u32>; 3]> {
        let ef = self.edge_faces();
        self.faces
            .iter()
            .enumerate()
            .map(|(fi, f)| {
                let mut out = [None; 3];
                for k in 0..3 {
                    if let Some(fs) = ef.get(&edge_key(f[k], f[(k + 1) % 3])) {
                        if fs.len() == 2 {
                            out[k] = fs.iter().copied().find(|&g| g as usize != fi);
                        }
                    }
                }
                out
            })
            .collect()
    }

    /// Counts boundary, non-manifold, inconsistently oriented edges and degenerate faces.
    pub fn watertight_report(&self) -> WatertightReport {
        let mut directed: HashMap<(u32, u32), (u32, u32)> = HashMap::new();
        let mut degenerate = 0;
        for (fi, f) in self.faces.iter().enumerate() {
            if f[0] == f[1] || f[1] == f[2] || f[0] == f[2] || self.face_cross(fi).norm() == 0.0 {
                degenerate += 1;
            }
            for k in 0..3 {
                let (a, b) = (f[k], f[(k + 1) % 3]);
                if a == b {
                    continue;
                }
                let e = directed.entry(edge_key(a, b)).or_insert((0, 0));
                if a < b {
                    e.0 += 1;
                } else {
                    e.1 += 1;
                }
            }
        }
        let mut r = WatertightReport {
            edges: directed.len(),
            boundary_edges: 0,
            non_manifold_edges: 0,
            inconsistent_edges: 0,
            degenerate_faces: degenerate,
            watertight: false,
        };
        for &(fwd, back) in directed.values() {
            match fwd + back {
                1 => r.boundary_edges += 1,
                2 if fwd != 1 => r.inconsistent_edges += 1,
                2 => {}
                _ => r.non_manifold_edges += 1,
            }
        }
        r.watertight = !self.faces.is_empty()
            && r.boundary_edges == 0
            && r.non_manifold_edges == 0
            && r.inconsistent_edges == 0;
        r
    }

    /// Whether every edge is shared by exactly two consistently oriented faces.
    pub fn is_watertight(&self) -> bool {
        self.watertight_report().watertight
    }

    /// Merges vertices closer than `tolerance` (metres), as needed for STL triangle soups;
    /// drops faces that collapse. Attributes of the first vertex of each cluster are kept.
    pub fn weld(&mut self, tolerance: f64) {
        // A non-positive or non-finite tolerance merges exact duplicates only; the cell size
        // then just needs to be finite.
        let cell = if tolerance.is_finite() && tolerance > 0.0 {
            tolerance
        } else {
            1.0
        };
        let key = |p: &Point3<f64>| {
            (
                (p.x / cell).round() as i64,
                (p.y / cell).round() as i64,
                (p.z / cell).round() as i64,
            )
        };
        let mut grid: HashMap<(i64, i64, i64), Vec<u32>> = HashMap::new();
        let mut remap = vec![0u32; self.vertices.len()];
        let mut kept: Vec<usize> = Vec::new();
        for (i, p) in self.vertices.iter().enumerate() {
            let (kx, ky, kz) = key(p);
            let mut found = None;
            'search: for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        let key = (
                            kx.saturating_add(dx),
                            ky.saturating_add(dy),
                            kz.saturating_add(dz),
                        );
                        if let Some(list) = grid.get(&key) {
                            for &j in list {
                                if (self.vertices[kept[j as usize]] - p).norm() <= tolerance {
                                    found = Some(j);
                                    break 'search;
                                }
                            }
                        }
                    }
                }
            }
            remap[i] = match found {
                Some(j) => j,
                None => {
                    let j = kept.len() as u32;
                    kept.push(i);
                    grid.entry((kx, ky, kz)).or_default().push(j);
                    j
                }
            };
        }
        let pick = |v: &Vec<_>| kept.iter().map(|&i| v[i]).collect::<Vec<_>>();
        self.vertex_normals = self
            .vertex_normals
            .as_ref()
            .map(|v| kept.iter().map(|&i| v[i]).collect());
        self.vertex_colors = self.vertex_colors.as_ref().map(pick);
        for s in &mut self.vertex_scalars {
            s.values = kept.iter().map(|&i| s.values[i]).collect();
        }
        self.vertices = kept.iter().map(|&i| self.vertices[i]).collect();
        let mut labels = Vec::new();
        let mut faces = Vec::with_capacity(self.faces.len());
        for (fi, f) in self.faces.iter().enumerate() {
            let g = [
                remap[f[0] as usize],
                remap[f[1] as usize],
                remap[f[2] as usize],
            ];
            if g[0] != g[1] && g[1] != g[2] && g[0] != g[2] {
                faces.push(g);
                if let Some(l) = &self.face_labels {
                    labels.push(l[fi]);
                }
            }
        }
        self.faces = faces;
        if self.face_labels.is_some() {
            self.face_labels = Some(labels);
        }
    }

    /// The vertices as a cloud (with vertex normals, colours and scalars).
    pub fn to_cloud(&self) -> PointCloud {
        PointCloud {
            points: self.vertices.clone(),
            normals: self.vertex_normals.clone(),
            colors: self.vertex_colors.clone(),
            labels: None,
            scalars: self.vertex_scalars.clone(),
            viewpoint: None,
            pixel_of_point: None,
        }
    }
}

/// The closest point of the closed triangle `(a, b, c)` to `p` (Ericson, Real-Time Collision
/// Detection §5.1.5); a zero-area triangle falls back to the nearest of its edges.
/// Used by point-to-triangle ICP (`marr-register`) and tolerance triangulation
/// (`marr-surface`).
pub fn closest_point_on_triangle(
    p: &Point3<f64>,
    a: &Point3<f64>,
    b: &Point3<f64>,
    c: &Point3<f64>,
) -> Point3<f64> {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(&ap);
    let d2 = ac.dot(&ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bp = p - b;
    let d3 = ab.dot(&bp);
    let d4 = ac.dot(&bp);
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let den = d1 - d3;
        let t = if den > 0.0 { d1 / den } else { 0.0 };
        return a + ab * t;
    }
    let cp = p - c;
    let d5 = ab.dot(&cp);
    let d6 = ac.dot(&cp);
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let den = d2 - d6;
        let t = if den > 0.0 { d2 / den } else { 0.0 };
        return a + ac * t;
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let den = (d4 - d3) + (d5 - d6);
        let t = if den > 0.0 { (d4 - d3) / den } else { 0.0 };
        return b + (c - b) * t;
    }
    let sum = va + vb + vc;
    if sum.abs() < f64::MIN_POSITIVE {
        // Degenerate (zero-area) triangle: best of the three edges.
        let seg = |s: &Point3<f64>, e: &Point3<f64>| {
            let d = e - s;
            let l = d.norm_squared();
            let t = if l > 0.0 {
                ((p - s).dot(&d) / l).clamp(0.0, 1.0)
            } else {
                0.0
            };
            s + d * t
        };
        let cands = [seg(a, b), seg(b, c), seg(c, a)];
        let mut best = cands[0];
        for q in &cands[1..] {
            if (p - q).norm_squared() < (p - best).norm_squared() {
                best = *q;
            }
        }
        return best;
    }
    let denom = 1.0 / sum;
    let v = vb * denom;
    let w = vc * denom;
    a + ab * v + ac * w
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tetra() -> TriangleMesh {
        TriangleMesh::try_new(
            vec![
                Point3::new(0.0, 0.0, 0.0),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(0.0, 1.0, 0.0),
                Point3::new(0.0, 0.0, 1.0),
            ],
            vec![[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]],
        )
        .unwrap()
    }

    #[test]
    fn tetrahedron_is_watertight() {
        let r = tetra().watertight_report();
        assert!(r.watertight, "{r:?}");
        assert_eq!(r.edges, 6);
    }

    #[test]
    fn open_and_flipped_meshes_are_not() {
        let mut m = tetra();
        m.faces.pop();
        let r = m.watertight_report();
        assert_eq!(r.boundary_edges, 3);
        let mut m = tetra();
        m.faces[0] = [0, 1, 2];
        assert_eq!(m.watertight_report().inconsistent_edges, 3);
    }

    #[test]
    fn weld_merges_soup() {
        let t = tetra();
        let mut soup = TriangleMesh::default();
        for f in 0..4 {
            let tri = t.triangle(f);
            let base = soup.vertices.len() as u32;
            soup.vertices.extend(tri);
            soup.faces.push([base, base + 1, base + 2]);
        }
        soup.weld(1e-9);
        assert_eq!(soup.vertices.len(), 4);
        assert!(soup.is_watertight());
    }

    #[test]
    fn weld_with_zero_or_huge_tolerance_does_not_panic() {
        let mut m = tetra();
        m.vertices.push(Point3::new(1e300, -1e300, 0.0));
        m.weld(0.0);
        assert_eq!(m.vertices.len(), 5);
        let mut m = tetra();
        m.weld(f64::NAN);
        assert_eq!(m.vertices.len(), 4);
        let mut m = tetra();
        m.weld(1e-300);
        assert!(m.is_watertight());
    }

    #[test]
    fn bad_index_is_an_error() {
        let e = TriangleMesh::try_new(vec![Point3::origin()], vec![[0, 0, 5]]).unwrap_err();
        assert!(matches!(e, GeomError::BadVertexIndex { vertex: 5, .. }));
    }
}
