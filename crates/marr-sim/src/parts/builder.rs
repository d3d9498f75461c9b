//! A labelled mesh builder: shared vertex loops, strips between loops, and planar faces
//! with holes triangulated by a constrained Delaunay triangulation (`spade`).

use super::surface::{PartSurface, SurfaceKind};
use crate::analytic::{tangent_basis, SimError};
use marr_geom::{Point3, TriangleMesh, UnitVector3, Vector3};
use spade::{ConstrainedDelaunayTriangulation, Point2, Triangulation};

/// Accumulates vertices, labelled triangles and surface descriptions.
#[derive(Debug, Default)]
pub(crate) struct Builder {
    vertices: Vec<Point3<f64>>,
    faces: Vec<[u32; 3]>,
    labels: Vec<u32>,
    surfaces: Vec<PartSurface>,
}

fn geometry_error(reason: impl Into<String>) -> SimError {
    SimError::InvalidParameter {
        name: "part geometry",
        reason: reason.into(),
    }
}

impl Builder {
    /// Adds a vertex and returns its index.
    pub(crate) fn vertex(&mut self, p: Point3<f64>) -> u32 {
        self.vertices.push(p);
        (self.vertices.len() - 1) as u32
    }

    /// Registers a surface and returns its (1-based) label.
    pub(crate) fn surface(
        &mut self,
        name: impl Into<String>,
        kind: SurfaceKind,
        convex: bool,
    ) -> u32 {
        let label = self.surfaces.len() as u32 + 1;
        self.surfaces.push(PartSurface {
            label,
            name: name.into(),
            kind,
            convex,
        });
        label
    }

    /// Registers a plane through `point` with outward normal `normal`.
    pub(crate) fn plane(
        &mut self,
        name: impl Into<String>,
        point: Point3<f64>,
        normal: Vector3<f64>,
    ) -> u32 {
        self.surface(
            name,
            SurfaceKind::Plane {
                point,
                normal: UnitVector3::new_normalize(normal),
            },
            true,
        )
    }

    /// The position of vertex `i`.
    pub(crate) fn position(&self, i: u32) -> Point3<f64> {
        self.vertices[i as usize]
    }

    fn surface_of(&self, label: u32) -> &PartSurface {
        &self.surfaces[label as usize - 1]
    }

    /// Adds triangle `(a, b, c)` of surface `label`, flipped if needed so that its normal
    /// agrees with the surface's outward normal at the triangle centroid.
    pub(crate) fn triangle(&mut self, a: u32, b: u32, c: u32, label: u32) {
        let (pa, pb, pc) = (self.position(a), self.position(b), self.position(c));
        let n = (pb - pa).cross(&(pc - pa));
        let centroid = Point3::from((pa.coords + pb.coords + pc.coords) / 3.0);
        let outward = self
            .surface_of(label)
            .outward_normal_at(&centroid)
            .map(|u| u.into_inner())
            .unwrap_or(n);
        if n.dot(&outward) < 0.0 {
            self.faces.push([a, c, b]);
        } else {
            self.faces.push([a, b, c]);
        }
        self.labels.push(label);
    }

    /// A closed loop of `n` vertices on the circle of radius `r` about `center` in the plane
    /// spanned by the unit vectors `u`, `v`: vertex `k` at angle `2 pi k / n` from `u`.
    pub(crate) fn circle_loop(
        &mut self,
        center: Point3<f64>,
        u: Vector3<f64>,
        v: Vector3<f64>,
        r: f64,
        n: usize,
    ) -> Vec<u32> {
        (0..n)
            .map(|k| {
                let t = std::f64::consts::TAU * k as f64 / n as f64;
                let (s, c) = t.sin_cos();
                self.vertex(center + u * (r * c) + v * (r * s))
            })
            .collect()
    }

    /// Quads between two closed loops of equal length (vertex `k` of one facing vertex `k`
    /// of the other), each split into two triangles of surface `label`.
    pub(crate) fn strip(&mut self, a: &[u32], b: &[u32], label: u32) {
        let n = a.len().min(b.len());
        for k in 0..n {
            let k1 = (k + 1) % n;
            self.triangle(a[k], a[k1], b[k1], label);
            self.triangle(a[k], b[k1], b[k], label);
        }
    }

    /// A fan from the single vertex `apex` to the closed loop `ring`.
    pub(crate) fn fan(&mut self, apex: u32, ring: &[u32], label: u32) {
        let n = ring.len();
        for k in 0..n {
            self.triangle(apex, ring[k], ring[(k + 1) % n], label);
        }
    }

    /// Triangulates the planar face `label` bounded by the closed loop `outer` with the
    /// closed loops `holes` inside it, using exactly the loops' vertices (no Steiner points),
    /// so that every loop edge is an edge of the triangulation and neighbouring faces that
    /// share a loop stay watertight.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] when the loops intersect, repeat a point, or the
    /// triangulation does not have the `V + 2 H - 2` triangles of a polygon with holes.
    pub(crate) fn planar_face(
        &mut self,
        label: u32,
        outer: &[u32],
        holes: &[&[u32]],
    ) -> Result<(), SimError> {
        let (origin, normal) = match self.surface_of(label).kind {
            SurfaceKind::Plane { point, normal } => (point, normal),
            _ => return Err(geometry_error("planar_face on a non-planar surface")),
        };
        let e1 = tangent_basis(&normal).0;
        let e2 = normal.cross(&e1);
        let name = self.surface_of(label).name.clone();
        let loops: Vec<&[u32]> = std::iter::once(outer)
            .chain(holes.iter().copied())
            .collect();
        let loops_2d: Vec<Vec<[f64; 2]>> = loops
            .iter()
            .map(|l| {
                l.iter()
                    .map(|&i| {
                        let d = self.position(i) - origin;
                        [d.dot(&e1), d.dot(&e2)]
                    })
                    .collect()
            })
            .collect();
        let mut cdt = ConstrainedDelaunayTriangulation::<Point2<f64>>::new();
        let mut global: Vec<u32> = Vec::new();
        let mut handles: Vec<Vec<spade::handles::FixedVertexHandle>> = Vec::new();
        for (l, pts) in loops.iter().zip(&loops_2d) {
            if l.len() < 3 {
                return Err(geometry_error(format!(
                    "face {name}: a loop with {} vertices",
                    l.len()
                )));
            }
            let mut hl = Vec::with_capacity(l.len());
            for (&gi, p) in l.iter().zip(pts) {
                let h = cdt
                    .insert(Point2::new(p[0], p[1]))
                    .map_err(|e| geometry_error(format!("face {name}: {e:?}")))?;
                if h.index() != global.len() {
                    return Err(geometry_error(format!(
                        "face {name}: repeated boundary point"
                    )));
                }
                global.push(gi);
                hl.push(h);
            }
            handles.push(hl);
        }
        for hl in &handles {
            let n = hl.len();
            for k in 0..n {
                let added = cdt.try_add_constraint(hl[k], hl[(k + 1) % n]);
                if added.len() != 1 {
                    return Err(geometry_error(format!(
                        "face {name}: boundary loops intersect or touch"
                    )));
                }
            }
        }
        let before = self.faces.len();
        let tris: Vec<[usize; 3]> = cdt
            .inner_faces()
            .map(|f| f.vertices().map(|v| v.fix().index()))
            .collect();
        let flat: Vec<[f64; 2]> = loops_2d.iter().flatten().copied().collect();
        for t in tris {
            let c = [
                (flat[t[0]][0] + flat[t[1]][0] + flat[t[2]][0]) / 3.0,
                (flat[t[0]][1] + flat[t[1]][1] + flat[t[2]][1]) / 3.0,
            ];
            let inside = loops_2d.iter().filter(|l| point_in_polygon(&c, l)).count() % 2 == 1;
            if inside {
                self.triangle(global[t[0]], global[t[1]], global[t[2]], label);
            }
        }
        let expected = global.len() + 2 * holes.len() - 2;
        let got = self.faces.len() - before;
        if got != expected {
            return Err(geometry_error(format!(
                "face {name}: {got} triangles instead of {expected}: loops overlap or leave the face"
            )));
        }
        Ok(())
    }

    /// The finished mesh (with `face_labels`) and the surfaces.
    pub(crate) fn finish(self) -> (TriangleMesh, Vec<PartSurface>) {
        let mesh = TriangleMesh {
            vertices: self.vertices,
            faces: self.faces,
            face_labels: Some(self.labels),
            ..Default::default()
        };
        (mesh, self.surfaces)
    }
}

/// Even-odd crossing test of `p` against the closed polygon `poly`.
fn point_in_polygon(p: &[f64; 2], poly: &[[f64; 2]]) -> bool {
    let mut inside = false;
    let n = poly.len();
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (poly[i], poly[j]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if p[0] < x {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}
