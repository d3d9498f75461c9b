//! Cubic Bezier triangles over a tolerance triangulation with Clough-Tocher splits and G1
//! joins (seed 002 §3.3).
//!
//! # Construction (and how the seed is read)
//! Input: a [`Triangulation`] (macro triangles with their 2-D domain) and one tangent plane
//! per vertex, from robust MCD normals ([`fit_bezier_range_image`] estimates them with
//! [`estimate_normals_range_image`] and [`TangentEstimator::Mcd`]).
//!
//! 1. **Boundary curves** (seed: "cubic Hermite interpolation using the domain vertices and
//!    the tangent plane at each vertex; the direction vector at each vertex is the orthogonal
//!    projection of AB onto the tangent plane, its length normalised to ||AB||"). The seed's
//!    direction vector `t_AB = ||AB|| P_A(AB) / ||P_A(AB)||` is computed for every edge at
//!    A. *Reading:* one linear map `J_A` (domain -> tangent plane at A) is fitted to all of
//!    A's direction vectors by least squares (`J_A (d_B - d_A) ≈ t_AB`), and the Hermite end
//!    tangent of edge AB is `J_A (d_B - d_A)`, so the edge control point next to A is
//!    `A + J_A (d_B - d_A) / 3`. It lies in A's tangent plane and reproduces `t_AB` exactly
//!    when A's edges are affinely consistent; it is what makes a cubic G1 join possible at
//!    all (with independent per-edge vectors the seed itself notes that quartic patches are
//!    needed).
//! 2. **b111 rule**: each macro triangle first gets the seed's centre coefficient
//!    `b111 = (b201 + b102 + b021 + b012 + b210 + b120) / 4 - (b300 + b030 + b003) / 6`.
//! 3. **Clough-Tocher split** at the centroid (Farin's modified CT): the macro cubic is
//!    split into three cubic mini-triangles `(V_k, V_k+1, C)`. Subdividing the b111 patch
//!    gives each mini-triangle its "natural" row-1 coefficient next to the macro edge,
//!    `m = (b210 + b120 + b111) / 3`.
//! 4. **G1 across macro edges, the smaller triangle adapts**: for every interior macro edge
//!    the triangle with the larger 3-D area keeps its natural `m`; the smaller one replaces
//!    its `m'` by Farin's (C1-in-the-domain, hence G1) condition
//!    `m' = β_a b210 + β_b b120 + β_C m`, with `β` the barycentric coordinates of the
//!    smaller triangle's centroid in the larger mini-triangle's domain `(a, b, C)`. The two
//!    end coefficients of the row satisfy the condition already because they come from the
//!    vertex maps `J`. Mesh-boundary edges keep the natural `m`.
//! 5. **Inner coefficients corrected for C1 inside the macro triangle** (the seed's second
//!    stage): `a_i = (V_i + b_ij + b_ik) / 3`, `s_i = (a_i + m_ij + m_ki) / 3`,
//!    `C = (s_0 + s_1 + s_2) / 3`.
//!
//! The result is C1 with respect to the domain everywhere, so the tangent plane is
//! continuous across every mini- and macro-edge (G1) wherever the surface is regular, and
//! the surface interpolates every triangulation vertex.
//!
//! # Control-point layout
//! [`BezierTriangle::control`] holds `b_ijk` (`i + j + k = 3`, `i` weighs corner 0) in the
//! order `300, 210, 201, 120, 111, 102, 030, 021, 012, 003` ([`BezierTriangle::index`]).
//! Patch `3 f + k` is the mini-triangle `(V_k, V_k+1, C)` of mesh face `f`.

use crate::triangulate::Triangulation;
use crate::SurfaceError;
use marr_features::normals::{
    estimate_normals_range_image, McdParams, RangeNormalParams, TangentEstimator,
};
use marr_geom::{Point3, RangeImage, TriangleMesh, Vector3};
use nalgebra::{Matrix2, Matrix3x2, Point2, Vector2};
use std::collections::HashMap;

/// A cubic Bezier triangle (10 control points, metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BezierTriangle {
    /// Control points `b_ijk` in the order of [`BezierTriangle::index`].
    pub control: [Point3<f64>; 10],
}

impl BezierTriangle {
    /// Position of `b_ijk` (`i + j + k = 3`) in [`BezierTriangle::control`].
    ///
    /// # Example
    /// ```
    /// use marr_surface::bezier::BezierTriangle;
    /// assert_eq!(BezierTriangle::index(3, 0, 0), 0);
    /// assert_eq!(BezierTriangle::index(1, 1, 1), 4);
    /// assert_eq!(BezierTriangle::index(0, 0, 3), 9);
    /// ```
    pub const fn index(i: usize, j: usize, k: usize) -> usize {
        let _ = k;
        (3 - i) * (4 - i) / 2 + (3 - i - j)
    }

    /// The control point `b_ijk`.
    pub fn b(&self, i: usize, j: usize, k: usize) -> Point3<f64> {
        self.control[Self::index(i, j, k)]
    }

    /// The three points of the last de Casteljau level at barycentric `(u, v, w)`: the
    /// surface point is their `(u, v, w)` combination and they span the tangent plane.
    fn linear_level(&self, u: f64, v: f64, w: f64) -> [Point3<f64>; 3] {
        // Level 1: quadratic net (6 points), level 2: linear (3 points).
        let mut q = [Point3::origin(); 6];
        let qi = |i: usize, j: usize| (2 - i) * (3 - i) / 2 + (2 - i - j);
        for i in 0..=2 {
            for j in 0..=(2 - i) {
                let k = 2 - i - j;
                let p = self.b(i + 1, j, k).coords * u
                    + self.b(i, j + 1, k).coords * v
                    + self.b(i, j, k + 1).coords * w;
                q[qi(i, j)] = Point3::from(p);
            }
        }
        let l = |i: usize, j: usize| {
            let k = 1 - i - j;
            let (a, b, c) = (q[qi(i + 1, j)], q[qi(i, j + 1)], {
                let _ = k;
                q[qi(i, j)]
            });
            Point3::from(a.coords * u + b.coords * v + c.coords * w)
        };
        [l(1, 0), l(0, 1), l(0, 0)]
    }

    /// The surface point at barycentric `(u, v, w)` (de Casteljau; `u + v + w = 1`).
    pub fn evaluate(&self, u: f64, v: f64, w: f64) -> Point3<f64> {
        let [a, b, c] = self.linear_level(u, v, w);
        Point3::from(a.coords * u + b.coords * v + c.coords * w)
    }

    /// The unit normal at `(u, v, w)`, oriented like the corner order (right-handed
    /// `b300 -> b030 -> b003`); NaN where the patch is singular.
    pub fn normal(&self, u: f64, v: f64, w: f64) -> Vector3<f64> {
        let [a, b, c] = self.linear_level(u, v, w);
        let n = (b - a).cross(&(c - a));
        let l = n.norm();
        if l > 0.0 {
            n / l
        } else {
            Vector3::repeat(f64::NAN)
        }
    }
}

/// A surface of cubic Bezier triangles (three Clough-Tocher mini-triangles per macro
/// triangle).
#[derive(Debug, Clone, PartialEq)]
pub struct BezierSurface {
    /// The patches; patch `3 f + k` is mini-triangle `k` of macro triangle `f`.
    pub patches: Vec<BezierTriangle>,
    /// The macro triangulation the patches were built on.
    pub macro_mesh: TriangleMesh,
    /// The unit tangent-plane normal used at each macro vertex.
    pub vertex_normals: Vec<Vector3<f64>>,
    /// Interior macro edges where the smaller triangle adapted to the larger one.
    pub adapted_edges: usize,
}

impl BezierSurface {
    /// Samples every patch on a barycentric grid with `subdivisions` steps per edge and
    /// welds coincident samples into a mesh (with per-vertex patch normals).
    ///
    /// # Errors
    /// [`SurfaceError::InvalidParameter`] for `subdivisions` of 0 or above 64.
    pub fn tessellate(&self, subdivisions: usize) -> Result<TriangleMesh, SurfaceError> {
        if subdivisions == 0 || subdivisions > 64 {
            return Err(SurfaceError::InvalidParameter {
                name: "subdivisions",
                reason: format!("{subdivisions} is outside 1..=64"),
            });
        }
        let n = subdivisions;
        let mut vertices = Vec::new();
        let mut normals = Vec::new();
        let mut faces = Vec::new();
        let mut key: HashMap<[u64; 3], u32> = HashMap::new();
        for p in &self.patches {
            let mut ids = vec![0u32; (n + 1) * (n + 2) / 2];
            let at = |i: usize, j: usize| i * (n + 1) - i * (i.saturating_sub(1)) / 2 + j;
            let mut slot = 0;
            for i in 0..=n {
                for j in 0..=(n - i) {
                    let (u, v) = (i as f64 / n as f64, j as f64 / n as f64);
                    let w = ((n - i - j) as f64) / n as f64;
                    let x = p.evaluate(u, v, w);
                    let k = [x.x.to_bits(), x.y.to_bits(), x.z.to_bits()];
                    let id = *key.entry(k).or_insert_with(|| {
                        vertices.push(x);
                        normals.push(p.normal(u, v, w));
                        (vertices.len() - 1) as u32
                    });
                    debug_assert_eq!(at(i, j), slot);
                    ids[slot] = id;
                    slot += 1;
                }
            }
            for i in 0..n {
                for j in 0..(n - i) {
                    let (a, b, c) = (ids[at(i + 1, j)], ids[at(i, j + 1)], ids[at(i, j)]);
                    faces.push([a, b, c]);
                    if j + 1 < n - i {
                        let d = ids[at(i + 1, j + 1)];
                        faces.push([a, d, b]);
                    }
                }
            }
        }
        Ok(TriangleMesh {
            vertices,
            faces,
            vertex_normals: Some(normals),
            ..Default::default()
        })
    }
}

/// Parameters of [`fit_bezier_range_image`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BezierParams {
    /// Tangent-plane estimation on the range image (default: MCD over 5 x 5 windows with the
    /// paper's `h = floor(N/2) + 1`, seed 002 eq. 3).
    pub normals: RangeNormalParams,
}

impl Default for BezierParams {
    fn default() -> Self {
        Self {
            normals: RangeNormalParams {
                estimator: TangentEstimator::Mcd(McdParams::default()),
                ..Default::default()
            },
        }
    }
}

/// Builds the Bezier surface over a range-image triangulation, with vertex tangent planes
/// from robust MCD normals of the image (the image the triangulation was built from).
///
/// # Errors
/// [`SurfaceError::Feature`] from the normal estimation, and as [`fit_bezier_triangles`].
pub fn fit_bezier_range_image(
    img: &RangeImage,
    tri: &Triangulation,
    params: &BezierParams,
) -> Result<BezierSurface, SurfaceError> {
    let nr = estimate_normals_range_image(img, &params.normals)?;
    let normals: Vec<Vector3<f64>> = tri
        .source_index
        .iter()
        .map(|&i| {
            nr.normals
                .get(i as usize)
                .copied()
                .unwrap_or(Vector3::repeat(f64::NAN))
        })
        .collect();
    fit_bezier_triangles(tri, &normals)
}

fn area(a: &Point3<f64>, b: &Point3<f64>, c: &Point3<f64>) -> f64 {
    0.5 * (b - a).cross(&(c - a)).norm()
}

/// Barycentric coordinates of `p` in the domain triangle `(a, b, c)`.
fn barycentric(p: Point2<f64>, a: Point2<f64>, b: Point2<f64>, c: Point2<f64>) -> [f64; 3] {
    let m = Matrix2::from_columns(&[a - c, b - c]);
    match m.try_inverse() {
        Some(inv) => {
            let x = inv * (p - c);
            [x.x, x.y, 1.0 - x.x - x.y]
        }
        None => [f64::NAN; 3],
    }
}

/// Builds the Clough-Tocher Bezier surface over `tri` with the given per-vertex normals
/// (one per `tri.mesh` vertex; NaN or zero normals fall back to the mesh's area-weighted
/// vertex normal). See the module docs for the construction.
///
/// # Errors
/// [`SurfaceError::InvalidParameter`] when `normals` or `tri.domain` do not have one entry
/// per vertex, [`SurfaceError::DegenerateVertex`] when a vertex's incident edges do not
/// span the domain or its normal is unusable, [`SurfaceError::NotEnoughPoints`] for an
/// empty mesh.
pub fn fit_bezier_triangles(
    tri: &Triangulation,
    normals: &[Vector3<f64>],
) -> Result<BezierSurface, SurfaceError> {
    let mesh = &tri.mesh;
    let nv = mesh.vertices.len();
    if normals.len() != nv || tri.domain.len() != nv {
        return Err(SurfaceError::InvalidParameter {
            name: "normals",
            reason: format!(
                "{} normals and {} domain points for {nv} vertices",
                normals.len(),
                tri.domain.len()
            ),
        });
    }
    if mesh.faces.is_empty() {
        return Err(SurfaceError::NotEnoughPoints {
            what: "a Bezier surface (triangles)",
            need: 1,
            got: 0,
        });
    }
    mesh.validate()?;
    let fallback = mesh.compute_vertex_normals();
    let mut unit = Vec::with_capacity(nv);
    for (i, n) in normals.iter().enumerate() {
        let l = n.norm();
        let n = if l.is_finite() && l > 0.0 {
            n / l
        } else {
            let f = fallback[i];
            let lf = f.norm();
            if !(lf.is_finite() && lf > 0.0) {
                return Err(SurfaceError::DegenerateVertex {
                    vertex: i,
                    reason: "no usable normal".into(),
                });
            }
            f / lf
        };
        unit.push(n);
    }
    // Incident directed edges per vertex.
    let mut nbrs: Vec<Vec<u32>> = vec![Vec::new(); nv];
    for f in &mesh.faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            for (x, y) in [(a, b), (b, a)] {
                if !nbrs[x as usize].contains(&y) {
                    nbrs[x as usize].push(y);
                }
            }
        }
    }
    // Vertex maps J (domain -> tangent plane), least squares on the seed's direction vectors.
    let mut jac: Vec<Matrix3x2<f64>> = Vec::with_capacity(nv);
    for i in 0..nv {
        let (p, n) = (mesh.vertices[i], unit[i]);
        let mut dd = Matrix2::zeros();
        let mut td = Matrix3x2::zeros();
        for &j in &nbrs[i] {
            let ab = mesh.vertices[j as usize] - p;
            let proj = ab - n * n.dot(&ab);
            let pl = proj.norm();
            if pl.is_nan() || pl <= 0.0 {
                continue;
            }
            let t = proj * (ab.norm() / pl);
            let d: Vector2<f64> = tri.domain[j as usize] - tri.domain[i];
            dd += d * d.transpose();
            td += t * d.transpose();
        }
        let tr = dd.trace();
        let inv = (dd.determinant() > 1e-12 * tr * tr)
            .then(|| dd.try_inverse())
            .flatten()
            .ok_or_else(|| SurfaceError::DegenerateVertex {
                vertex: i,
                reason: format!("{} incident edges do not span the domain", nbrs[i].len()),
            })?;
        jac.push(td * inv);
    }
    let edge_pt = |a: u32, b: u32| -> Point3<f64> {
        let d: Vector2<f64> = tri.domain[b as usize] - tri.domain[a as usize];
        mesh.vertices[a as usize] + jac[a as usize] * d / 3.0
    };
    let nf = mesh.faces.len();
    // Natural row-1 coefficients m[f][k] for edge (V_k, V_k+1).
    let mut m: Vec<[Point3<f64>; 3]> = Vec::with_capacity(nf);
    let mut centroid_dom: Vec<Point2<f64>> = Vec::with_capacity(nf);
    let mut areas = Vec::with_capacity(nf);
    for f in &mesh.faces {
        let v = f.map(|i| mesh.vertices[i as usize]);
        let mut esum = Vector3::zeros();
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            esum += edge_pt(a, b).coords + edge_pt(b, a).coords;
        }
        let b111 = esum / 4.0 - (v[0].coords + v[1].coords + v[2].coords) / 6.0;
        let mk = |k: usize| {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            Point3::from((edge_pt(a, b).coords + edge_pt(b, a).coords + b111) / 3.0)
        };
        m.push([mk(0), mk(1), mk(2)]);
        let d = f.map(|i| tri.domain[i as usize]);
        centroid_dom.push(Point2::from(
            (d[0].coords + d[1].coords + d[2].coords) / 3.0,
        ));
        areas.push(area(&v[0], &v[1], &v[2]));
    }
    // Interior macro edges: the smaller triangle adapts (ties: the higher face index).
    let mut by_edge: HashMap<(u32, u32), Vec<(usize, usize)>> = HashMap::new();
    for (fi, f) in mesh.faces.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            by_edge
                .entry((a.min(b), a.max(b)))
                .or_default()
                .push((fi, k));
        }
    }
    let mut edges: Vec<_> = by_edge.into_iter().filter(|(_, v)| v.len() == 2).collect();
    edges.sort_unstable_by_key(|(k, _)| *k);
    let mut adapted = 0;
    for (_, sides) in &edges {
        let (mut big, mut small) = (sides[0], sides[1]);
        if areas[small.0] > areas[big.0] || (areas[small.0] == areas[big.0] && small.0 < big.0) {
            std::mem::swap(&mut big, &mut small);
        }
        let fb = mesh.faces[big.0];
        let (a, b) = (fb[big.1], fb[(big.1 + 1) % 3]);
        let beta = barycentric(
            centroid_dom[small.0],
            tri.domain[a as usize],
            tri.domain[b as usize],
            centroid_dom[big.0],
        );
        if beta.iter().any(|x| !x.is_finite()) {
            continue;
        }
        let p = edge_pt(a, b).coords * beta[0]
            + edge_pt(b, a).coords * beta[1]
            + m[big.0][big.1].coords * beta[2];
        m[small.0][small.1] = Point3::from(p);
        adapted += 1;
    }
    // Clough-Tocher inner coefficients and the patches.
    let mut patches = Vec::with_capacity(3 * nf);
    for (fi, f) in mesh.faces.iter().enumerate() {
        let v = f.map(|i| mesh.vertices[i as usize]);
        let e = |x: usize, y: usize| edge_pt(f[x], f[y]);
        let a: [Point3<f64>; 3] = std::array::from_fn(|i| {
            Point3::from((v[i].coords + e(i, (i + 1) % 3).coords + e(i, (i + 2) % 3).coords) / 3.0)
        });
        let mm = m[fi];
        let s: [Point3<f64>; 3] = std::array::from_fn(|i| {
            Point3::from((a[i].coords + mm[i].coords + mm[(i + 2) % 3].coords) / 3.0)
        });
        let c = Point3::from((s[0].coords + s[1].coords + s[2].coords) / 3.0);
        for k in 0..3 {
            let k1 = (k + 1) % 3;
            let mut control = [Point3::origin(); 10];
            let mut set = |i, j, l, p| control[BezierTriangle::index(i, j, l)] = p;
            set(3, 0, 0, v[k]);
            set(0, 3, 0, v[k1]);
            set(0, 0, 3, c);
            set(2, 1, 0, e(k, k1));
            set(1, 2, 0, e(k1, k));
            set(2, 0, 1, a[k]);
            set(1, 0, 2, s[k]);
            set(0, 2, 1, a[k1]);
            set(0, 1, 2, s[k1]);
            set(1, 1, 1, mm[k]);
            patches.push(BezierTriangle { control });
        }
    }
    Ok(BezierSurface {
        patches,
        macro_mesh: mesh.clone(),
        vertex_normals: unit,
        adapted_edges: adapted,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn de_casteljau_matches_bernstein() {
        let control: [Point3<f64>; 10] = std::array::from_fn(|i| {
            let x = i as f64;
            Point3::new(x.sin(), (1.3 * x).cos(), 0.1 * x * x)
        });
        let t = BezierTriangle { control };
        let (u, v, w): (f64, f64, f64) = (0.2, 0.5, 0.3);
        let mut p = Vector3::zeros();
        let fact = [1.0, 1.0, 2.0, 6.0];
        for i in 0..=3usize {
            for j in 0..=(3 - i) {
                let k = 3 - i - j;
                let bern = 6.0 / (fact[i] * fact[j] * fact[k])
                    * u.powi(i as i32)
                    * v.powi(j as i32)
                    * w.powi(k as i32);
                p += t.b(i, j, k).coords * bern;
            }
        }
        assert!((t.evaluate(u, v, w).coords - p).norm() < 1e-14);
        // Normal is perpendicular to finite-difference tangents.
        let h = 1e-6;
        let du = t.evaluate(u + h, v, w - h) - t.evaluate(u - h, v, w + h);
        let dv = t.evaluate(u, v + h, w - h) - t.evaluate(u, v - h, w + h);
        let n = t.normal(u, v, w);
        assert!(n.dot(&du).abs() < 1e-8 * du.norm() + 1e-12);
        assert!(n.dot(&dv).abs() < 1e-8 * dv.norm() + 1e-12);
    }
}
