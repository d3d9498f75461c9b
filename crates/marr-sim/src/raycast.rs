//! Ray casting against triangle meshes through a bounding-volume hierarchy (BVH).
//!
//! [`Bvh::build`] makes a binary BVH over the non-degenerate triangles of a
//! [`TriangleMesh`] with the binned surface-area heuristic (16 bins per axis, all three axes
//! tried; Wald 2007, "On fast construction of SAH-based bounding volume hierarchies"),
//! stored as a flat node array (the two children of an interior node are adjacent, so a node
//! holds one index). [`Bvh::intersect`] walks it iteratively with a fixed 64-entry stack,
//! nearer child first, shrinking the ray's `t_max` at every hit so boxes behind the closest
//! hit are skipped; [`Bvh::occluded`] stops at the first hit.
//!
//! # Triangle test
//! The watertight ray-triangle test of Woop, Benthin and Wald (JCGT 2013), in `f64`: the
//! ray is sheared to the +z axis and the three 2D edge functions are evaluated on the
//! transformed corners. A shared edge of two triangles is evaluated with swapped operands,
//! which IEEE arithmetic negates exactly, so a ray through an edge or a vertex of a closed
//! mesh is never lost between its faces (it may be reported by both; the closest-hit rule
//! then picks one). Hits are taken in the open interval `(0, t_max)`, with `t` the ray
//! parameter (`point = origin + t * dir`; with a unit `dir` it is the distance in metres).
//! Slab tests skip an axis whose distances are the NaN of `0 * inf` (a ray parallel to a
//! slab and running in its face plane, which the closed slab contains), and widen the far distance by a few ulps (Ize 2013, "Robust
//! BVH ray traversal") so rounding never culls a box the triangle test would hit.
//!
//! # Degenerate input
//! Triangles with zero area or a non-finite corner are skipped at build time (counted in
//! [`Bvh::degenerate_faces`]); a mesh with none left is [`SimError::EmptyMesh`]. A ray with
//! a non-finite origin or direction, or a zero direction, hits nothing ([`Bvh::intersect`])
//! or is a [`SimError::InvalidRay`] ([`Bvh::try_intersect`], [`Bvh::intersect_batch`]).
//!
//! # Written by hand
//! The `bvh` crate (0.10-0.13) was evaluated from its documentation: it builds a SAH tree
//! over any `Bounded` shape and its ray traversal yields the shapes whose boxes the ray
//! crosses, leaving the primitive test and the closest-hit bookkeeping to the caller, with
//! no shrinking `t_max` during traversal. We need a closest-hit query that prunes by the
//! current hit, an exact watertight `f64` triangle test, and triangle data laid out in
//! tree order; that is ~300 lines written here, about as long as the adaptor code the crate
//! would need. Parallel batches use `rayon`.

use crate::analytic::SimError;
use marr_geom::{Aabb, Point3, TriangleMesh, Vector3};
use rayon::prelude::*;

/// Number of SAH bins per axis.
const BINS: usize = 16;
/// Largest leaf the builder makes when a split does not pay off.
const MAX_LEAF: usize = 8;
/// Leaves are always made at or below this many triangles.
const MIN_LEAF: usize = 2;
/// Depth at which the builder stops splitting (the traversal stack has 64 entries).
const MAX_DEPTH: usize = 60;
/// Cost of one box test relative to one triangle test in the SAH.
const TRAVERSAL_COST: f64 = 1.0;
/// Relative widening of the far slab distance (a few `f64` ulps; Ize 2013).
const SLAB_WIDEN: f64 = 1.0 + 4.0 * f64::EPSILON;

/// A ray `origin + t * dir` (the frame is the mesh's).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    /// Start point (metres).
    pub origin: Point3<f64>,
    /// Direction (need not be unit; `t` is measured in multiples of it).
    pub dir: Vector3<f64>,
}

impl Ray {
    /// A ray, checked.
    ///
    /// # Errors
    /// [`SimError::InvalidRay`] for a non-finite origin or direction, or a zero direction.
    pub fn try_new(origin: Point3<f64>, dir: Vector3<f64>) -> Result<Self, SimError> {
        let r = Self { origin, dir };
        if r.is_valid() {
            Ok(r)
        } else {
            Err(SimError::InvalidRay {
                origin: [origin.x, origin.y, origin.z],
                dir: [dir.x, dir.y, dir.z],
            })
        }
    }

    /// Finite origin and direction, and a non-zero direction.
    pub fn is_valid(&self) -> bool {
        self.origin.iter().all(|v| v.is_finite())
            && self.dir.iter().all(|v| v.is_finite())
            && self.dir != Vector3::zeros()
    }

    /// The point at parameter `t`.
    pub fn at(&self, t: f64) -> Point3<f64> {
        self.origin + self.dir * t
    }
}

/// The closest intersection of a ray with a mesh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Ray parameter of the hit (`point = origin + t * dir`; metres for a unit `dir`).
    pub t: f64,
    /// Index of the hit face in the mesh's `faces`.
    pub face: u32,
    /// Barycentric coordinates: `point = (1 - u - v) a + u b + v c` for face corners
    /// `[a, b, c]`; both in `[0, 1]` with `u + v <= 1`.
    pub u: f64,
    /// See [`Hit::u`].
    pub v: f64,
    /// The hit point (mesh frame, metres).
    pub point: Point3<f64>,
    /// Unit geometric normal of the face, `(b - a) x (c - a)` normalised (outward for a
    /// counter-clockwise closed mesh; not flipped toward the ray).
    pub normal: Vector3<f64>,
}

/// One BVH node: a box and either two children (`count == 0`, children at `index` and
/// `index + 1`) or a leaf of `count` triangles starting at `index` in tree order.
#[derive(Debug, Clone, Copy)]
struct Node {
    min: [f64; 3],
    max: [f64; 3],
    index: u32,
    count: u32,
}

/// A bounding-volume hierarchy over one triangle mesh (module docs).
#[derive(Debug, Clone)]
pub struct Bvh {
    nodes: Vec<Node>,
    /// Triangle corners in tree order.
    tris: Vec<[Point3<f64>; 3]>,
    /// Mesh face index of each triangle in tree order.
    face_of: Vec<u32>,
    degenerate: usize,
    faces_in_mesh: usize,
}

/// Per-ray constants of the watertight test.
struct Shear {
    kx: usize,
    ky: usize,
    kz: usize,
    sx: f64,
    sy: f64,
    sz: f64,
}

impl Shear {
    fn new(dir: &Vector3<f64>) -> Self {
        let a = dir.abs();
        let kz = if a.x >= a.y && a.x >= a.z {
            0
        } else if a.y >= a.z {
            1
        } else {
            2
        };
        let mut kx = (kz + 1) % 3;
        let mut ky = (kx + 1) % 3;
        if dir[kz] < 0.0 {
            std::mem::swap(&mut kx, &mut ky);
        }
        Self {
            kx,
            ky,
            kz,
            sx: dir[kx] / dir[kz],
            sy: dir[ky] / dir[kz],
            sz: 1.0 / dir[kz],
        }
    }
}

/// Watertight ray-triangle test; returns `(t, u, v)` for `t` in `(0, t_max)`.
#[inline]
fn intersect_triangle(
    o: &Point3<f64>,
    sh: &Shear,
    tri: &[Point3<f64>; 3],
    t_max: f64,
) -> Option<(f64, f64, f64)> {
    let a = tri[0] - o;
    let b = tri[1] - o;
    let c = tri[2] - o;
    let ax = a[sh.kx] - sh.sx * a[sh.kz];
    let ay = a[sh.ky] - sh.sy * a[sh.kz];
    let bx = b[sh.kx] - sh.sx * b[sh.kz];
    let by = b[sh.ky] - sh.sy * b[sh.kz];
    let cx = c[sh.kx] - sh.sx * c[sh.kz];
    let cy = c[sh.ky] - sh.sy * c[sh.kz];
    let e0 = cx * by - cy * bx;
    let e1 = ax * cy - ay * cx;
    let e2 = bx * ay - by * ax;
    if (e0 < 0.0 || e1 < 0.0 || e2 < 0.0) && (e0 > 0.0 || e1 > 0.0 || e2 > 0.0) {
        return None;
    }
    let det = e0 + e1 + e2;
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let az = sh.sz * a[sh.kz];
    let bz = sh.sz * b[sh.kz];
    let cz = sh.sz * c[sh.kz];
    let t = (e0 * az + e1 * bz + e2 * cz) / det;
    if t > 0.0 && t < t_max {
        Some((t, e1 / det, e2 / det))
    } else {
        None
    }
}

/// Ray-box slab test; the entry distance if the ray meets the box within `(0, t_max)`.
#[inline]
fn slab(n: &Node, o: &Point3<f64>, inv: &Vector3<f64>, t_max: f64) -> Option<f64> {
    let mut t0 = 0.0f64;
    let mut t1 = t_max;
    for k in 0..3 {
        let ta = (n.min[k] - o[k]) * inv[k];
        let tb = (n.max[k] - o[k]) * inv[k];
        if ta.is_nan() || tb.is_nan() {
            // `0 * inf`: the ray runs inside a face plane of the closed slab.
            continue;
        }
        t0 = t0.max(ta.min(tb));
        t1 = t1.min(ta.max(tb) * SLAB_WIDEN);
    }
    (t0 <= t1).then_some(t0)
}

/// Build-time record of one triangle.
#[derive(Clone, Copy)]
struct Prim {
    min: [f64; 3],
    max: [f64; 3],
    centroid: [f64; 3],
}

#[derive(Clone, Copy)]
struct Bounds {
    min: [f64; 3],
    max: [f64; 3],
}

impl Bounds {
    const EMPTY: Bounds = Bounds {
        min: [f64::INFINITY; 3],
        max: [f64::NEG_INFINITY; 3],
    };
    fn grow(&mut self, min: &[f64; 3], max: &[f64; 3]) {
        for k in 0..3 {
            self.min[k] = self.min[k].min(min[k]);
            self.max[k] = self.max[k].max(max[k]);
        }
    }
    fn area(&self) -> f64 {
        let d = [
            self.max[0] - self.min[0],
            self.max[1] - self.min[1],
            self.max[2] - self.min[2],
        ];
        if d[0] < 0.0 {
            return 0.0;
        }
        2.0 * (d[0] * d[1] + d[1] * d[2] + d[2] * d[0])
    }
}

impl Bvh {
    /// Builds the hierarchy over the mesh's non-degenerate triangles (module docs).
    ///
    /// # Errors
    /// [`SimError::EmptyMesh`] when no face is left; [`SimError::InvalidParameter`] when a
    /// face refers past the vertex array.
    ///
    /// # Example
    /// ```
    /// use marr_geom::{Point3, TriangleMesh, Vector3};
    /// use marr_sim::raycast::Bvh;
    /// let m = TriangleMesh::try_new(
    ///     vec![Point3::new(-1.0, -1.0, 2.0), Point3::new(1.0, -1.0, 2.0), Point3::new(0.0, 1.0, 2.0)],
    ///     vec![[0, 1, 2]],
    /// ).unwrap();
    /// let bvh = Bvh::build(&m).unwrap();
    /// let hit = bvh.intersect(&Point3::origin(), &Vector3::z(), f64::INFINITY).unwrap();
    /// assert!((hit.t - 2.0).abs() < 1e-12 && hit.face == 0);
    /// ```
    pub fn build(mesh: &TriangleMesh) -> Result<Bvh, SimError> {
        let nv = mesh.vertices.len();
        let mut tris = Vec::with_capacity(mesh.faces.len());
        let mut face_of = Vec::with_capacity(mesh.faces.len());
        let mut degenerate = 0usize;
        for (fi, f) in mesh.faces.iter().enumerate() {
            if f.iter().any(|&v| v as usize >= nv) {
                return Err(SimError::InvalidParameter {
                    name: "mesh",
                    reason: format!("face {fi} refers past {nv} vertices: {f:?}"),
                });
            }
            let t = mesh.triangle(fi);
            let finite = t.iter().all(|p| p.iter().all(|c| c.is_finite()));
            let cross = (t[1] - t[0]).cross(&(t[2] - t[0]));
            if !finite || cross.norm_squared() == 0.0 || !cross.norm_squared().is_finite() {
                degenerate += 1;
                continue;
            }
            tris.push(t);
            face_of.push(fi as u32);
        }
        if tris.is_empty() {
            return Err(SimError::EmptyMesh {
                faces: mesh.faces.len(),
                degenerate,
            });
        }
        if tris.len() >= u32::MAX as usize / 2 {
            return Err(SimError::InvalidParameter {
                name: "mesh",
                reason: format!("{} triangles exceed the BVH's u32 indices", tris.len()),
            });
        }
        let prims: Vec<Prim> = tris
            .iter()
            .map(|t| {
                let mut min = [f64::INFINITY; 3];
                let mut max = [f64::NEG_INFINITY; 3];
                for p in t {
                    for k in 0..3 {
                        min[k] = min[k].min(p[k]);
                        max[k] = max[k].max(p[k]);
                    }
                }
                let centroid = [
                    0.5 * (min[0] + max[0]),
                    0.5 * (min[1] + max[1]),
                    0.5 * (min[2] + max[2]),
                ];
                Prim { min, max, centroid }
            })
            .collect();
        let mut order: Vec<u32> = (0..prims.len() as u32).collect();
        let mut nodes = Vec::with_capacity(2 * prims.len() / MIN_LEAF + 1);
        nodes.push(Node {
            min: [0.0; 3],
            max: [0.0; 3],
            index: 0,
            count: 0,
        });
        // Explicit work list: (node, start, end, depth).
        let mut work = vec![(0usize, 0usize, prims.len(), 0usize)];
        while let Some((ni, start, end, depth)) = work.pop() {
            let mut bb = Bounds::EMPTY;
            let mut cb = Bounds::EMPTY;
            for &p in &order[start..end] {
                let p = &prims[p as usize];
                bb.grow(&p.min, &p.max);
                cb.grow(&p.centroid, &p.centroid);
            }
            nodes[ni].min = bb.min;
            nodes[ni].max = bb.max;
            let count = end - start;
            let split = if count <= MIN_LEAF || depth >= MAX_DEPTH {
                None
            } else {
                best_split(&prims, &order[start..end], &cb, &bb)
            };
            let mut mid = split.and_then(|(axis, pos)| {
                let slice = &mut order[start..end];
                let mut i = 0;
                let mut j = slice.len();
                while i < j {
                    if prims[slice[i] as usize].centroid[axis] < pos {
                        i += 1;
                    } else {
                        j -= 1;
                        slice.swap(i, j);
                    }
                }
                (i > 0 && i < slice.len()).then_some(start + i)
            });
            // SAH prefers a leaf (or its split rounded to one side), but keep leaves small:
            // median split on the widest centroid axis.
            if mid.is_none() && count > MAX_LEAF && depth < MAX_DEPTH {
                let ext: Vec<f64> = (0..3).map(|k| cb.max[k] - cb.min[k]).collect();
                let axis = if ext[0] >= ext[1] && ext[0] >= ext[2] {
                    0
                } else if ext[1] >= ext[2] {
                    1
                } else {
                    2
                };
                if ext[axis] > 0.0 {
                    let half = count / 2;
                    order[start..end].select_nth_unstable_by(half, |&a, &b| {
                        prims[a as usize].centroid[axis]
                            .total_cmp(&prims[b as usize].centroid[axis])
                    });
                    mid = Some(start + half);
                }
            }
            match mid {
                Some(mid) => {
                    let left = nodes.len();
                    for _ in 0..2 {
                        nodes.push(Node {
                            min: [0.0; 3],
                            max: [0.0; 3],
                            index: 0,
                            count: 0,
                        });
                    }
                    nodes[ni].index = left as u32;
                    nodes[ni].count = 0;
                    work.push((left + 1, mid, end, depth + 1));
                    work.push((left, start, mid, depth + 1));
                }
                None => {
                    nodes[ni].index = start as u32;
                    nodes[ni].count = count as u32;
                }
            }
        }
        let tris_ordered = order.iter().map(|&i| tris[i as usize]).collect();
        let face_ordered = order.iter().map(|&i| face_of[i as usize]).collect();
        Ok(Bvh {
            nodes,
            tris: tris_ordered,
            face_of: face_ordered,
            degenerate,
            faces_in_mesh: mesh.faces.len(),
        })
    }

    /// Number of triangles in the hierarchy (mesh faces minus degenerate ones).
    pub fn triangle_count(&self) -> usize {
        self.tris.len()
    }

    /// Faces skipped at build time (zero area or a non-finite corner).
    pub fn degenerate_faces(&self) -> usize {
        self.degenerate
    }

    /// Faces in the mesh the hierarchy was built from.
    pub fn mesh_face_count(&self) -> usize {
        self.faces_in_mesh
    }

    /// Number of nodes (interior and leaves).
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }

    /// Bounding box of every triangle (mesh frame).
    pub fn bounding_box(&self) -> Aabb {
        let r = &self.nodes[0];
        Aabb {
            min: Point3::from(r.min),
            max: Point3::from(r.max),
        }
    }

    /// Walks the tree; `on_hit` gets `(triangle slot, t, u, v)` and returns whether to stop.
    #[inline]
    fn traverse(
        &self,
        origin: &Point3<f64>,
        dir: &Vector3<f64>,
        t_max: f64,
        mut on_hit: impl FnMut(usize, f64, f64, f64) -> bool,
    ) {
        let ray = Ray {
            origin: *origin,
            dir: *dir,
        };
        if !ray.is_valid() || t_max.is_nan() || t_max <= 0.0 {
            return;
        }
        let sh = Shear::new(dir);
        let inv = Vector3::new(1.0 / dir.x, 1.0 / dir.y, 1.0 / dir.z);
        let mut t_best = t_max;
        let mut stack = [0u32; 64];
        let mut sp = 0usize;
        if slab(&self.nodes[0], origin, &inv, t_best).is_none() {
            return;
        }
        let mut node = 0usize;
        loop {
            let n = &self.nodes[node];
            if n.count > 0 {
                let s = n.index as usize;
                for slot in s..s + n.count as usize {
                    if let Some((t, u, v)) =
                        intersect_triangle(origin, &sh, &self.tris[slot], t_best)
                    {
                        t_best = t;
                        if on_hit(slot, t, u, v) {
                            return;
                        }
                    }
                }
            } else {
                let l = n.index as usize;
                let tl = slab(&self.nodes[l], origin, &inv, t_best);
                let tr = slab(&self.nodes[l + 1], origin, &inv, t_best);
                match (tl, tr) {
                    (Some(a), Some(b)) => {
                        let (near, far) = if a <= b { (l, l + 1) } else { (l + 1, l) };
                        if sp < stack.len() {
                            stack[sp] = far as u32;
                            sp += 1;
                        }
                        node = near;
                        continue;
                    }
                    (Some(_), None) => {
                        node = l;
                        continue;
                    }
                    (None, Some(_)) => {
                        node = l + 1;
                        continue;
                    }
                    (None, None) => {}
                }
            }
            // Pop the next box that can still hold a closer hit.
            loop {
                if sp == 0 {
                    return;
                }
                sp -= 1;
                let cand = stack[sp] as usize;
                if slab(&self.nodes[cand], origin, &inv, t_best).is_some() {
                    node = cand;
                    break;
                }
            }
        }
    }

    fn make_hit(
        &self,
        origin: &Point3<f64>,
        dir: &Vector3<f64>,
        slot: usize,
        t: f64,
        u: f64,
        v: f64,
    ) -> Hit {
        let [a, b, c] = self.tris[slot];
        Hit {
            t,
            face: self.face_of[slot],
            u,
            v,
            point: origin + dir * t,
            normal: (b - a).cross(&(c - a)).normalize(),
        }
    }

    /// The closest hit with `t` in `(0, t_max)`, or `None` (also for an invalid ray: a
    /// non-finite origin or direction or a zero direction, or a NaN `t_max`).
    pub fn intersect(&self, origin: &Point3<f64>, dir: &Vector3<f64>, t_max: f64) -> Option<Hit> {
        let mut best: Option<(usize, f64, f64, f64)> = None;
        self.traverse(origin, dir, t_max, |slot, t, u, v| {
            best = Some((slot, t, u, v));
            false
        });
        best.map(|(slot, t, u, v)| self.make_hit(origin, dir, slot, t, u, v))
    }

    /// [`Bvh::intersect`] that reports an invalid ray instead of missing.
    ///
    /// # Errors
    /// [`SimError::InvalidRay`] for a non-finite origin or direction or a zero direction.
    pub fn try_intersect(
        &self,
        origin: &Point3<f64>,
        dir: &Vector3<f64>,
        t_max: f64,
    ) -> Result<Option<Hit>, SimError> {
        Ray::try_new(*origin, *dir)?;
        Ok(self.intersect(origin, dir, t_max))
    }

    /// Whether any triangle is hit with `t` in `(0, t_max)` (stops at the first hit).
    pub fn occluded(&self, origin: &Point3<f64>, dir: &Vector3<f64>, t_max: f64) -> bool {
        let mut any = false;
        self.traverse(origin, dir, t_max, |_, _, _, _| {
            any = true;
            true
        });
        any
    }

    /// Closest hits of many rays, in parallel (`rayon`); the result does not depend on the
    /// thread count.
    ///
    /// # Errors
    /// [`SimError::InvalidRay`] for the first invalid ray.
    pub fn intersect_batch(&self, rays: &[Ray], t_max: f64) -> Result<Vec<Option<Hit>>, SimError> {
        if let Some(bad) = rays.iter().find(|r| !r.is_valid()) {
            Ray::try_new(bad.origin, bad.dir)?;
        }
        Ok(rays
            .par_iter()
            .map(|r| self.intersect(&r.origin, &r.dir, t_max))
            .collect())
    }
}

/// The binned-SAH split `(axis, centroid threshold)` of a node, or `None` when a leaf is
/// cheaper (or every centroid coincides).
fn best_split(prims: &[Prim], idx: &[u32], cb: &Bounds, bb: &Bounds) -> Option<(usize, f64)> {
    let parent_area = bb.area();
    let leaf_cost = idx.len() as f64;
    let mut best: Option<(f64, usize, f64)> = None;
    for axis in 0..3 {
        let lo = cb.min[axis];
        let ext = cb.max[axis] - lo;
        if ext.is_nan() || ext <= 0.0 {
            continue;
        }
        let scale = BINS as f64 / ext;
        let mut counts = [0usize; BINS];
        let mut boxes = [Bounds::EMPTY; BINS];
        for &p in idx {
            let p = &prims[p as usize];
            let b = (((p.centroid[axis] - lo) * scale) as usize).min(BINS - 1);
            counts[b] += 1;
            boxes[b].grow(&p.min, &p.max);
        }
        // Sweep: right-side areas and counts, then left to right.
        let mut right_area = [0.0; BINS];
        let mut right_count = [0usize; BINS];
        let mut acc = Bounds::EMPTY;
        let mut n = 0;
        for b in (1..BINS).rev() {
            acc.grow(&boxes[b].min, &boxes[b].max);
            n += counts[b];
            right_area[b] = acc.area();
            right_count[b] = n;
        }
        let mut acc = Bounds::EMPTY;
        let mut n = 0;
        for b in 0..BINS - 1 {
            acc.grow(&boxes[b].min, &boxes[b].max);
            n += counts[b];
            let (nl, nr) = (n, right_count[b + 1]);
            if nl == 0 || nr == 0 {
                continue;
            }
            let cost = TRAVERSAL_COST
                + (acc.area() * nl as f64 + right_area[b + 1] * nr as f64)
                    / parent_area.max(1e-300);
            if best.is_none_or(|(c, _, _)| cost < c) {
                best = Some((cost, axis, lo + (b + 1) as f64 / scale));
            }
        }
    }
    match best {
        Some((cost, axis, pos)) if cost < leaf_cost || idx.len() > MAX_LEAF => Some((axis, pos)),
        _ => None,
    }
}
