//! Closest point on a triangle mesh: a bounding-volume hierarchy (axis-aligned boxes) over
//! the triangles and a pruned nearest-triangle query.
//!
//! This is the distance primitive of seed 002 §2.1 ("the closest point of the closest
//! primitive"), used by point-to-triangle ICP. Written by hand: the workspace's BVH in
//! `marr-sim` answers ray queries, not closest-point queries, and `parry3d` would pull a
//! second geometry stack (its own `Point`/`Isometry` types) into the registration crate.
//!
//! The tree is built by median splits of the triangle centroids along the longest axis
//! (leaves of at most [`LEAF_SIZE`] triangles). A query descends depth-first, nearer child
//! first, and skips every node whose box lies farther than the best distance found so far
//! (or than the caller's `max_distance_m`). The closest point on one triangle is Ericson's
//! Voronoi-region method (*Real-Time Collision Detection*, §5.1.5).

use crate::RegisterError;
use marr_geom::TriangleMesh;
use nalgebra::{Point3, Vector3};

/// Maximum triangles in a leaf.
pub const LEAF_SIZE: usize = 4;

/// The answer of a closest-point query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClosestPoint {
    /// Index of the closest triangle in `mesh.faces`.
    pub face: usize,
    /// The closest point on that triangle (mesh frame, metres).
    pub point: Point3<f64>,
    /// Squared distance from the query to `point` (m^2).
    pub dist_sq: f64,
    /// Unit normal of the triangle (right-hand rule over the face's vertex order).
    pub normal: Vector3<f64>,
}

#[derive(Debug, Clone, Copy)]
struct Node {
    lo: [f64; 3],
    hi: [f64; 3],
    /// Leaf: first triangle in `order`; inner: index of the left child (right = left + 1).
    start: u32,
    /// Leaf: number of triangles (> 0); inner: 0.
    count: u32,
}

/// A static BVH over the non-degenerate triangles of a mesh, answering closest-point queries.
#[derive(Debug, Clone)]
pub struct MeshDistance {
    tris: Vec<[Point3<f64>; 3]>,
    normals: Vec<Vector3<f64>>,
    /// Face index (into the mesh) of each entry of `tris`.
    face_of: Vec<u32>,
    nodes: Vec<Node>,
    /// Permutation of `tris` so that each leaf's triangles are contiguous.
    order: Vec<u32>,
}

fn tri_box(t: &[Point3<f64>; 3]) -> ([f64; 3], [f64; 3]) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in t {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    (lo, hi)
}

fn box_dist_sq(lo: &[f64; 3], hi: &[f64; 3], q: &Point3<f64>) -> f64 {
    let mut d = 0.0;
    for a in 0..3 {
        let v = if q[a] < lo[a] {
            lo[a] - q[a]
        } else if q[a] > hi[a] {
            q[a] - hi[a]
        } else {
            0.0
        };
        d += v * v;
    }
    d
}

pub use marr_geom::mesh::closest_point_on_triangle;

impl MeshDistance {
    /// Builds the hierarchy over the mesh's triangles. Degenerate triangles (zero area) and
    /// triangles with a non-finite vertex are left out.
    ///
    /// # Errors
    /// [`RegisterError::Geom`] if a face indexes a missing vertex,
    /// [`RegisterError::NotEnoughPoints`] if no usable triangle remains.
    ///
    /// # Example
    /// ```
    /// use marr_geom::{TriangleMesh, Point3};
    /// use marr_register::mesh_distance::MeshDistance;
    /// let mesh = TriangleMesh::try_new(
    ///     vec![Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 0.0, 0.0), Point3::new(0.0, 1.0, 0.0)],
    ///     vec![[0, 1, 2]],
    /// ).unwrap();
    /// let bvh = MeshDistance::build(&mesh).unwrap();
    /// let c = bvh.closest(&Point3::new(0.2, 0.2, 0.5), f64::INFINITY).unwrap();
    /// assert!((c.dist_sq - 0.25).abs() < 1e-12);
    /// ```
    pub fn build(mesh: &TriangleMesh) -> Result<Self, RegisterError> {
        mesh.validate()?;
        let mut tris = Vec::with_capacity(mesh.faces.len());
        let mut normals = Vec::with_capacity(mesh.faces.len());
        let mut face_of = Vec::with_capacity(mesh.faces.len());
        for (f, face) in mesh.faces.iter().enumerate() {
            let t = face.map(|i| mesh.vertices[i as usize]);
            if !t.iter().all(|p| p.coords.iter().all(|c| c.is_finite())) {
                continue;
            }
            let n = (t[1] - t[0]).cross(&(t[2] - t[0]));
            let len = n.norm();
            if len.is_nan() || len <= 0.0 {
                continue;
            }
            tris.push(t);
            normals.push(n / len);
            face_of.push(f as u32);
        }
        if tris.is_empty() {
            return Err(RegisterError::NotEnoughPoints {
                what: "a mesh distance hierarchy (non-degenerate triangles)",
                need: 1,
                got: 0,
            });
        }
        let centroids: Vec<Point3<f64>> = tris
            .iter()
            .map(|t| Point3::from((t[0].coords + t[1].coords + t[2].coords) / 3.0))
            .collect();
        let mut order: Vec<u32> = (0..tris.len() as u32).collect();
        let mut nodes = Vec::with_capacity(2 * tris.len() / LEAF_SIZE + 2);
        nodes.push(Node {
            lo: [0.0; 3],
            hi: [0.0; 3],
            start: 0,
            count: 0,
        });
        // Iterative build: (node index, start, end) ranges of `order`.
        let mut stack = vec![(0usize, 0usize, tris.len())];
        while let Some((ni, s, e)) = stack.pop() {
            let mut lo = [f64::INFINITY; 3];
            let mut hi = [f64::NEG_INFINITY; 3];
            let mut clo = [f64::INFINITY; 3];
            let mut chi = [f64::NEG_INFINITY; 3];
            for &t in &order[s..e] {
                let (l, h) = tri_box(&tris[t as usize]);
                let c = centroids[t as usize];
                for a in 0..3 {
                    lo[a] = lo[a].min(l[a]);
                    hi[a] = hi[a].max(h[a]);
                    clo[a] = clo[a].min(c[a]);
                    chi[a] = chi[a].max(c[a]);
                }
            }
            nodes[ni].lo = lo;
            nodes[ni].hi = hi;
            if e - s <= LEAF_SIZE {
                nodes[ni].start = s as u32;
                nodes[ni].count = (e - s) as u32;
                continue;
            }
            let axis = (0..3)
                .max_by(|&a, &b| (chi[a] - clo[a]).total_cmp(&(chi[b] - clo[b])))
                .unwrap_or(0);
            let mid = s + (e - s) / 2;
            order[s..e].select_nth_unstable_by(mid - s, |&x, &y| {
                centroids[x as usize][axis].total_cmp(&centroids[y as usize][axis])
            });
            let left = nodes.len();
            let blank = Node {
                lo: [0.0; 3],
                hi: [0.0; 3],
                start: 0,
                count: 0,
            };
            nodes.push(blank);
            nodes.push(blank);
            nodes[ni].start = left as u32;
            nodes[ni].count = 0;
            stack.push((left, s, mid));
            stack.push((left + 1, mid, e));
        }
        Ok(Self {
            tris,
            normals,
            face_of,
            nodes,
            order,
        })
    }

    /// Number of triangles in the hierarchy (degenerate ones excluded).
    pub fn len(&self) -> usize {
        self.tris.len()
    }

    /// Whether the hierarchy holds no triangle (never true for a built one).
    pub fn is_empty(&self) -> bool {
        self.tris.is_empty()
    }

    /// Visits the triangles whose boxes lie within `sqrt(*limit_sq)` of `q`, nearer boxes
    /// first; `visit(t, p, d_sq, limit_sq)` gets each triangle's closest point `p` to `q`
    /// and its squared distance, may lower `*limit_sq` (pruning the rest) and returns
    /// `true` to stop.
    fn search(
        &self,
        q: &Point3<f64>,
        limit_sq: &mut f64,
        mut visit: impl FnMut(u32, Point3<f64>, f64, &mut f64) -> bool,
    ) {
        let mut stack: [u32; 64] = [0; 64];
        let mut sp = 1usize;
        while sp > 0 {
            sp -= 1;
            let node = self.nodes[stack[sp] as usize];
            if box_dist_sq(&node.lo, &node.hi, q) > *limit_sq {
                continue;
            }
            if node.count > 0 {
                let s = node.start as usize;
                for &t in &self.order[s..s + node.count as usize] {
                    let [a, b, c] = &self.tris[t as usize];
                    let p = closest_point_on_triangle(q, a, b, c);
                    if visit(t, p, (p - q).norm_squared(), limit_sq) {
                        return;
                    }
                }
            } else if sp + 2 <= stack.len() {
                let l = node.start;
                let r = l + 1;
                let dl = {
                    let n = &self.nodes[l as usize];
                    box_dist_sq(&n.lo, &n.hi, q)
                };
                let dr = {
                    let n = &self.nodes[r as usize];
                    box_dist_sq(&n.lo, &n.hi, q)
                };
                // Push the farther child first so the nearer one is searched first.
                let (first, second) = if dl <= dr { (r, l) } else { (l, r) };
                stack[sp] = first;
                stack[sp + 1] = second;
                sp += 2;
            }
        }
    }

    /// The closest point on the mesh to `q`, if one lies within `max_distance_m` (metres;
    /// pass `f64::INFINITY` for no limit). `None` also for a non-finite `q`.
    pub fn closest(&self, q: &Point3<f64>, max_distance_m: f64) -> Option<ClosestPoint> {
        if !q.coords.iter().all(|c| c.is_finite()) || max_distance_m.is_nan() {
            return None;
        }
        let mut best_sq = if max_distance_m.is_finite() {
            max_distance_m * max_distance_m
        } else {
            f64::INFINITY
        };
        let mut best: Option<(u32, Point3<f64>)> = None;
        self.search(q, &mut best_sq, |t, p, d, limit| {
            if d <= *limit {
                *limit = d;
                best = Some((t, p));
            }
            false
        });
        best.map(|(t, p)| ClosestPoint {
            face: self.face_of[t as usize] as usize,
            point: p,
            dist_sq: best_sq,
            normal: self.normals[t as usize],
        })
    }

    /// Whether some point of the mesh lies within `max_distance_m` of `q` (metres). The
    /// answer of `closest(q, max_distance_m).is_some()`, found faster: the search stops at
    /// the first triangle within the distance instead of looking for the closest (measured
    /// on recognition's verification, which asks this of every query point at every pose:
    /// 48 Open3D-rendered queries took 27.1 s of CPU instead of 38.8 s, same answers).
    /// `false` for a non-finite `q` or distance.
    pub fn within(&self, q: &Point3<f64>, max_distance_m: f64) -> bool {
        if !q.coords.iter().all(|c| c.is_finite()) || max_distance_m.is_nan() {
            return false;
        }
        let mut limit_sq = max_distance_m * max_distance_m;
        let mut found = false;
        self.search(q, &mut limit_sq, |_, _, d, limit| {
            found = d <= *limit;
            found
        });
        found
    }

    /// Brute-force closest point (every triangle): the oracle for tests.
    pub fn closest_brute_force(&self, q: &Point3<f64>) -> Option<ClosestPoint> {
        let mut best: Option<ClosestPoint> = None;
        for (t, [a, b, c]) in self.tris.iter().enumerate() {
            let p = closest_point_on_triangle(q, a, b, c);
            let d = (p - q).norm_squared();
            if best.is_none_or(|bb| d < bb.dist_sq) {
                best = Some(ClosestPoint {
                    face: self.face_of[t] as usize,
                    point: p,
                    dist_sq: d,
                    normal: self.normals[t],
                });
            }
        }
        best
    }
}
