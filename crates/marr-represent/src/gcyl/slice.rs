//! Plane sections of triangle meshes and Green's-theorem moments of the section polygons.
//!
//! # Robustness
//! Each vertex gets one side of the plane, `d >= 0` or `d < 0` with `d` its signed distance
//! (a vertex exactly on the plane counts as positive: symbolic perturbation). A triangle whose
//! vertices are not all on one side therefore crosses the plane along exactly two of its
//! edges, and the section point on an edge is computed from the edge's two vertices in index
//! order, so the two triangles sharing the edge produce the bit-identical point. Segments are
//! chained through these **edge keys**, not through coordinates: on a welded manifold mesh
//! every section is a set of closed loops with no tolerance at all, and a loop ends
//! (reported open) only where an edge has one face in the sliced set (an open mesh, or the
//! cut face of a piece) or three or more (a non-manifold edge). Zero-length pieces (a vertex
//! on the plane) are dropped afterwards.
//!
//! Written by hand: no maintained Rust crate slices an indexed mesh into keyed loops.

use marr_geom::{Point3, TriangleMesh, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// One chained loop (or open chain) of a plane section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SectionLoop {
    /// Polygon vertices in the plane (metres); the last point is not repeated.
    pub points: Vec<Point3<f64>>,
    /// Whether the chain returned to its start (false at an open mesh boundary, at the cut
    /// face of a piece or at a non-manifold edge).
    pub closed: bool,
    /// Signed area in the plane frame (m^2): positive for a loop that runs counter-clockwise
    /// about the plane normal. On a consistently outward-oriented mesh outer boundaries are
    /// positive and holes negative.
    pub signed_area: f64,
    /// Centroid of the polygon by Green's theorem (metres); for an open chain, of the chain
    /// closed by its chord.
    pub centroid: Point3<f64>,
}

/// An orthonormal frame `(u, v)` of the plane with normal `n`, `u x v = n`.
pub fn plane_frame(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let u = (helper - n * n.dot(&helper)).normalize();
    let v = n.cross(&u);
    (u, v)
}

/// Area and centroid of a closed polygon (metres) by Green's theorem in the plane's 2D frame:
/// `A = 1/2 Σ (x_i y_{i+1} - x_{i+1} y_i)`, `C = 1/(6A) Σ (p_i + p_{i+1}) (x_i y_{i+1} -
/// x_{i+1} y_i)`. Returns `(signed_area, centroid)`; the centroid of a zero-area polygon is
/// the vertex mean.
pub fn green_moments(
    points: &[Point3<f64>],
    origin: &Point3<f64>,
    normal: &Vector3<f64>,
) -> (f64, Point3<f64>) {
    let (u, v) = plane_frame(normal);
    let n = points.len();
    if n == 0 {
        return (0.0, *origin);
    }
    let xy: Vec<(f64, f64)> = points
        .iter()
        .map(|p| {
            let d = p - origin;
            (d.dot(&u), d.dot(&v))
        })
        .collect();
    let (mut a2, mut cx, mut cy) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let (x0, y0) = xy[i];
        let (x1, y1) = xy[(i + 1) % n];
        let c = x0 * y1 - x1 * y0;
        a2 += c;
        cx += (x0 + x1) * c;
        cy += (y0 + y1) * c;
    }
    let area = 0.5 * a2;
    let scale = xy
        .iter()
        .fold(0.0f64, |m, &(x, y)| m.max(x.abs()).max(y.abs()));
    if area.abs() <= 1e-14 * scale * scale || !area.is_finite() {
        let mean = points.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n as f64;
        return (area, Point3::from(mean));
    }
    let (cx, cy) = (cx / (6.0 * area), cy / (6.0 * area));
    (area, origin + u * cx + v * cy)
}

/// Whether the 2D projection of `q` lies inside the polygon (even-odd rule).
pub fn contains(points: &[Point3<f64>], q: &Point3<f64>, normal: &Vector3<f64>) -> bool {
    let (u, v) = plane_frame(normal);
    let (qx, qy) = (q.coords.dot(&u), q.coords.dot(&v));
    let n = points.len();
    let mut inside = false;
    for i in 0..n {
        let (a, b) = (points[i], points[(i + 1) % n]);
        let (ax, ay) = (a.coords.dot(&u), a.coords.dot(&v));
        let (bx, by) = (b.coords.dot(&u), b.coords.dot(&v));
        if (ay > qy) != (by > qy) {
            let x = ax + (qy - ay) / (by - ay) * (bx - ax);
            if qx < x {
                inside = !inside;
            }
        }
    }
    inside
}

/// Section of the faces `faces` of `mesh` by the plane through `origin` with unit normal
/// `normal`: the chained loops (closed or open), oriented by the face normals (see
/// [`SectionLoop::signed_area`]). Faces with an out-of-range vertex index are skipped.
/// Consecutive points closer than `merge_tolerance` (metres) are merged.
pub fn slice_faces(
    mesh: &TriangleMesh,
    faces: &[u32],
    origin: &Point3<f64>,
    normal: &Vector3<f64>,
    merge_tolerance: f64,
) -> Vec<SectionLoop> {
    let nv = mesh.vertices.len();
    let dist = |i: u32| (mesh.vertices[i as usize] - origin).dot(normal);
    // Segment endpoints are edge keys; `points` holds the section point of each key.
    let mut points: HashMap<(u32, u32), Point3<f64>> = HashMap::new();
    let mut segs: Vec<[(u32, u32); 2]> = Vec::new();
    for &fi in faces {
        let Some(f) = mesh.faces.get(fi as usize) else {
            continue;
        };
        if f.iter().any(|&v| v as usize >= nv) {
            continue;
        }
        let d = [dist(f[0]), dist(f[1]), dist(f[2])];
        if d.iter().any(|x| !x.is_finite()) {
            continue;
        }
        let pos = [d[0] >= 0.0, d[1] >= 0.0, d[2] >= 0.0];
        if pos[0] == pos[1] && pos[1] == pos[2] {
            continue;
        }
        let mut ends: Vec<((u32, u32), Point3<f64>)> = Vec::with_capacity(2);
        for k in 0..3 {
            let (i, j) = (k, (k + 1) % 3);
            if pos[i] == pos[j] {
                continue;
            }
            let (a, b) = if f[i] < f[j] { (i, j) } else { (j, i) };
            let (pa, pb) = (mesh.vertices[f[a] as usize], mesh.vertices[f[b] as usize]);
            let p = if d[a] == 0.0 {
                pa
            } else if d[b] == 0.0 {
                pb
            } else {
                pa + (pb - pa) * (d[a] / (d[a] - d[b]))
            };
            ends.push(((f[a], f[b]), p));
        }
        if ends.len() != 2 || ends[0].0 == ends[1].0 {
            continue;
        }
        // Orientation: along normal x face normal (counter-clockwise about the plane normal
        // for an outward-oriented closed mesh).
        let fnrm = mesh.face_cross(fi as usize);
        let dir = normal.cross(&fnrm);
        let (s0, s1) = if (ends[1].1 - ends[0].1).dot(&dir) >= 0.0 {
            (ends[0], ends[1])
        } else {
            (ends[1], ends[0])
        };
        points.insert(s0.0, s0.1);
        points.insert(s1.0, s1.1);
        segs.push([s0.0, s1.0]);
    }
    chain(&segs, &points, origin, normal, merge_tolerance)
}

/// Chains keyed segments into loops.
fn chain(
    segs: &[[(u32, u32); 2]],
    points: &HashMap<(u32, u32), Point3<f64>>,
    origin: &Point3<f64>,
    normal: &Vector3<f64>,
    merge_tolerance: f64,
) -> Vec<SectionLoop> {
    let mut at: HashMap<(u32, u32), Vec<usize>> = HashMap::new();
    for (si, s) in segs.iter().enumerate() {
        at.entry(s[0]).or_default().push(si);
        at.entry(s[1]).or_default().push(si);
    }
    let mut used = vec![false; segs.len()];
    // Start at chain ends (keys with one segment or non-manifold) first, then at any segment;
    // sorted so the output does not depend on hash order.
    let mut starts: Vec<(u32, u32)> = at
        .iter()
        .filter(|(_, v)| v.len() != 2)
        .map(|(k, _)| *k)
        .collect();
    starts.sort_unstable();
    let mut out = Vec::new();
    let walk = |start_key: (u32, u32), first: usize, used: &mut Vec<bool>| {
        let mut keys = vec![start_key];
        let mut forward = 0usize;
        let mut backward = 0usize;
        let mut key = start_key;
        let mut seg = first;
        let mut closed = false;
        loop {
            used[seg] = true;
            let s = segs[seg];
            let next = if s[0] == key {
                forward += 1;
                s[1]
            } else {
                backward += 1;
                s[0]
            };
            if next == start_key {
                closed = at.get(&next).is_some_and(|v| v.len() == 2);
                break;
            }
            keys.push(next);
            key = next;
            let Some(cands) = at.get(&key) else { break };
            if cands.len() != 2 {
                break;
            }
            match cands.iter().find(|&&c| !used[c]) {
                Some(&c) => seg = c,
                None => break,
            }
        }
        if backward > forward {
            keys.reverse();
        }
        let mut pts: Vec<Point3<f64>> = Vec::with_capacity(keys.len());
        for k in &keys {
            if let Some(p) = points.get(k) {
                if pts
                    .last()
                    .is_none_or(|q: &Point3<f64>| (p - q).norm() > merge_tolerance)
                {
                    pts.push(*p);
                }
            }
        }
        if closed && pts.len() > 1 {
            if let (Some(a), Some(b)) = (pts.first(), pts.last()) {
                if (a - b).norm() <= merge_tolerance {
                    pts.pop();
                }
            }
        }
        let (signed_area, centroid) = green_moments(&pts, origin, normal);
        SectionLoop {
            points: pts,
            closed,
            signed_area,
            centroid,
        }
    };
    for k in starts {
        let Some(list) = at.get(&k) else { continue };
        for &s in list {
            if !used[s] {
                out.push(walk(k, s, &mut used));
            }
        }
    }
    for s in 0..segs.len() {
        if !used[s] {
            out.push(walk(segs[s][0], s, &mut used));
        }
    }
    out
}
