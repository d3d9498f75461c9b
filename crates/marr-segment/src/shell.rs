//! A [`Brep`] as an open [`Shell`] of faces on elementary surfaces, the shape `marr-io`
//! writes as STEP (`marr_io::step_write`).
//!
//! **In:** the B-rep of a segmented range image ([`crate::brep::build_brep`]; metres, the
//! range image's sensor frame). **Out:** a [`ShellExport`]: the shell (same frame and units)
//! with the B-rep surface of each face and counts of what was left out and why.
//! [`brep_to_shell`] makes one face per plane, cylinder, cone or sphere with its loops
//! folded-checked, curved edges densified by Newton projection onto their surfaces and
//! shared intersection edges; [`add_pixel_boundary_faces`] adds a face bounded by the
//! region's own pixel boundary ([`pixel_faces`]) for a plane whose B-rep loop folds or
//! cannot be closed.

use crate::brep::{Brep, CurveKind};
use crate::specialize::Specialised;
use marr_geom::shell::{
    EdgeCurve, FaceBound, FaceSurface, OrientedEdge, Shell, ShellEdge, ShellFace,
};
use marr_geom::RangeImage;
use nalgebra::{Point3, Vector3};
use serde::Serialize;
use std::collections::HashMap;

mod pixel_faces;

/// Parameters of [`brep_to_shell`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ShellParams {
    /// Inner loops enclosing fewer pixels than this (dropout gaps and single unlabelled
    /// pixels inside a region) are not holes: the face covers them. Inner loops that are
    /// modelled holes ([`Brep::holes`]) or run along an intersection curve are always kept.
    pub min_inner_loop_px: f64,
    /// Largest spacing of the points of an edge on a curved surface (metres): the edge is
    /// resampled this densely and every new point projected onto the surfaces it lies on,
    /// so the chords stay within a few micrometres of the surface.
    pub max_edge_step_m: f64,
    /// A line or circle edge farther than this from one of its surfaces (metres, at 16
    /// samples) is replaced by a projected polyline.
    pub on_surface_tol_m: f64,
    /// A face whose loop folds over itself cutting off a lobe larger than this (m^2) is
    /// left out (OpenCASCADE would split it); smaller folds are tolerated.
    pub min_fold_lobe_m2: f64,
}

impl Default for ShellParams {
    fn default() -> Self {
        Self {
            min_inner_loop_px: 20.0,
            max_edge_step_m: 0.25e-3,
            on_surface_tol_m: 1e-6,
            min_fold_lobe_m2: 5e-8,
        }
    }
}

/// The STEP shell of a B-rep with its bookkeeping ([`brep_to_shell`]).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ShellExport {
    /// The shell to write.
    pub shell: Shell,
    /// The B-rep surface id of each face of `shell` (same order).
    pub face_surfaces: Vec<usize>,
    /// Surfaces without a face: general quadrics, ellipsoids, or no usable outer loop.
    pub skipped: usize,
    /// Inner loops left out: dropout gaps below
    /// [`ShellParams::min_inner_loop_px`], loops of other components.
    pub dropped_inner_loops: usize,
    /// Outer loops left out: every surface becomes one face, bounded by the outer loop of
    /// its largest component; the other (small) components are left out.
    pub dropped_outer_loops: usize,
    /// Surfaces left out because a loop folds over itself (counted in `skipped` too).
    pub crossing_loops: usize,
    /// Surfaces left out because AP214 has no elementary surface for them (general
    /// quadrics, ellipsoids; counted in `skipped` too).
    pub non_elementary: usize,
    /// Surfaces left out because no outer loop could be made into connected edges (counted
    /// in `skipped` too).
    pub no_outer_loop: usize,
    /// Ids of the surfaces left out for a folded loop or no outer loop (candidates for
    /// [`add_pixel_boundary_faces`]).
    pub broken_loop_surfaces: Vec<usize>,
    /// Faces bounded by their region's pixel boundary ([`add_pixel_boundary_faces`]).
    pub pixel_boundary_faces: usize,
}

/// The STEP open shell of a B-rep with the default [`ShellParams`]; returns the shell
/// and the number of surfaces left out (see [`brep_to_shell`]).
pub fn brep_to_shell_default(brep: &Brep, name: &str) -> (Shell, usize) {
    let e = brep_to_shell(brep, name, &ShellParams::default());
    (e.shell, e.skipped)
}

/// Adds a face bounded by its region's own pixel boundary (`pixel_faces`) for every
/// surface of `export.broken_loop_surfaces` (left out by [`brep_to_shell`] for a folded or missing
/// outer loop), when the image has rays (pinhole or orthographic). Returns how many were
/// added; they move from `skipped` to the shell (`face_surfaces`, `pixel_boundary_faces`).
/// Their edges are their own, not shared with the neighbouring faces.
pub fn add_pixel_boundary_faces(
    export: &mut ShellExport,
    brep: &Brep,
    image: &RangeImage,
    labels: &[u32],
    params: &ShellParams,
) -> usize {
    let mut added = 0;
    for &sid in &export.broken_loop_surfaces {
        let Some(s) = brep.surfaces.get(sid) else {
            continue;
        };
        if let Some(face) = pixel_faces::region_face(
            image,
            labels,
            s.label,
            &s.surface,
            params.min_inner_loop_px,
            params.max_edge_step_m,
            &mut export.shell,
        ) {
            export.shell.faces.push(face);
            export.face_surfaces.push(sid);
            export.skipped = export.skipped.saturating_sub(1);
            added += 1;
        }
    }
    export.pixel_boundary_faces += added;
    added
}

/// The AP214 elementary surface of `s` for a face through `rp` whose mean normal is `m`:
/// cylinders, cones and spheres get their angle origin opposite the face (and a sphere its
/// poles off it), so the face does not straddle the parametric seam. `None` for general
/// quadrics and ellipsoids.
fn face_surface(s: &Specialised, rp: &Point3<f64>, m: &Vector3<f64>) -> Option<FaceSurface> {
    let away = Some(nalgebra::Unit::new_normalize(-m));
    Some(match s {
        Specialised::Plane { normal, d } => FaceSurface::Plane {
            origin: rp - normal.into_inner() * (normal.dot(&rp.coords) - d),
            normal: *normal,
        },
        Specialised::Cylinder {
            axis_point,
            axis,
            radius,
        } => FaceSurface::Cylinder {
            origin: *axis_point,
            axis: *axis,
            radius: *radius,
            ref_direction: away,
        },
        Specialised::Cone {
            apex,
            axis,
            half_angle,
        } => {
            let h = (rp - apex).dot(axis).max(1e-6);
            FaceSurface::Cone {
                origin: apex + axis.into_inner() * h,
                axis: *axis,
                radius: h * half_angle.tan(),
                semi_angle: *half_angle,
                ref_direction: away,
            }
        }
        Specialised::Sphere { center, radius } => {
            let a = if m.x.abs() < 0.9 {
                Vector3::x()
            } else {
                Vector3::y()
            };
            let pole = (a - m * a.dot(m)).normalize();
            FaceSurface::Sphere {
                center: *center,
                radius: *radius,
                axis: Some(nalgebra::Unit::new_normalize(pole)),
                ref_direction: away,
            }
        }
        _ => return None,
    })
}

/// Outer loops enclosing less than this (m^2, a 30 um square) make no face.
const MIN_LOOP_AREA_M2: f64 = 1e-9;

/// Whether a surface is elementary in AP214 (a face can be written).
fn writable(s: &Specialised) -> bool {
    matches!(
        s,
        Specialised::Plane { .. }
            | Specialised::Cylinder { .. }
            | Specialised::Cone { .. }
            | Specialised::Sphere { .. }
    )
}

/// Points of an edge from its start to its end vertex (a closed circle sampled at 32
/// points, first = last).
fn edge_points(shell: &Shell, e: &ShellEdge) -> Vec<Point3<f64>> {
    let (a, b) = (shell.vertices[e.start], shell.vertices[e.end]);
    match &e.curve {
        EdgeCurve::Line => vec![a, b],
        EdgeCurve::Circle {
            center,
            normal,
            radius,
        } => circle_points(center, normal, *radius, &a, 32),
        EdgeCurve::Polyline(p) => p.clone(),
        EdgeCurve::BSpline(c) => c.control().to_vec(),
    }
}

/// `n + 1` points of the full circle counter-clockwise about `normal`, starting (and
/// ending) at the point of the circle nearest `start`.
fn circle_points(
    center: &Point3<f64>,
    normal: &nalgebra::UnitVector3<f64>,
    radius: f64,
    start: &Point3<f64>,
    n: usize,
) -> Vec<Point3<f64>> {
    let nn = normal.into_inner();
    let r = (start - center) - nn * (start - center).dot(&nn);
    let u = r.try_normalize(1e-15).unwrap_or_else(|| {
        let a = if nn.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        (a - nn * a.dot(&nn)).normalize()
    });
    let v = nn.cross(&u);
    (0..=n)
        .map(|k| {
            let t = std::f64::consts::TAU * k as f64 / n as f64;
            center + (u * t.cos() + v * t.sin()) * radius
        })
        .collect()
}

/// The points of a loop in loop order (each edge's points, traversed as the loop does).
fn loop_points(shell: &Shell, edges: &[OrientedEdge]) -> Vec<Point3<f64>> {
    let mut out = Vec::new();
    for oe in edges {
        let mut p = edge_points(shell, &shell.edges[oe.edge]);
        if !oe.forward {
            p.reverse();
        }
        // Drop the last point: it is the next edge's first.
        p.pop();
        out.extend(p);
    }
    out
}

/// Signed area of a closed polygon about `m` (positive: counter-clockwise seen from the
/// side `m` points to).
fn signed_area(points: &[Point3<f64>], m: &Vector3<f64>) -> f64 {
    let n = points.len();
    if n < 3 {
        return 0.0;
    }
    let c = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n as f64;
    let mut a = 0.0;
    for k in 0..n {
        let (p, q) = (points[k].coords - c, points[(k + 1) % n].coords - c);
        a += p.cross(&q).dot(m);
    }
    0.5 * a
}

/// Whether a loop of `loops` (projected along `m`) folds over itself: two non-adjacent
/// segments of one loop cross properly and the lobe they cut off, on either side, is larger
/// than `min_lobe_m2`. OpenCASCADE splits such a face into pieces (a bow-tie from a
/// misplaced vertex), so it is left out. Micro-folds (the densified curves wiggling by a
/// fraction of a pixel where two edges meet), touching and crossings between different
/// loops are tolerated: OpenCASCADE reads those faces as valid.
fn loop_folds(loops: &[Vec<Point3<f64>>], m: &Vector3<f64>, min_lobe_m2: f64) -> bool {
    let a = if m.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let u = (a - m * a.dot(m)).normalize();
    let v = m.cross(&u);
    let len = |a: (f64, f64), b: (f64, f64)| (b.0 - a.0).hypot(b.1 - a.1);
    let orient = |a: (f64, f64), b: (f64, f64), c: (f64, f64)| {
        (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0)
    };
    let shoelace = |p: &[(f64, f64)]| -> f64 {
        let n = p.len();
        0.5 * (0..n)
            .map(|k| p[k].0 * p[(k + 1) % n].1 - p[(k + 1) % n].0 * p[k].1)
            .sum::<f64>()
    };
    for l in loops {
        let p: Vec<(f64, f64)> = l
            .iter()
            .map(|x| (x.coords.dot(&u), x.coords.dot(&v)))
            .collect();
        let n = p.len();
        let total = shoelace(&p);
        for i in 0..n {
            let (p1, p2) = (p[i], p[(i + 1) % n]);
            for j in i + 2..n {
                if i == 0 && j + 1 == n {
                    continue;
                }
                let (q1, q2) = (p[j], p[(j + 1) % n]);
                let d = [
                    orient(p1, p2, q1),
                    orient(p1, p2, q2),
                    orient(q1, q2, p1),
                    orient(q1, q2, p2),
                ];
                // Touching (a point on the other segment, up to rounding) is not crossing.
                let eps = 1e-9 * len(p1, p2) * len(q1, q2);
                if d.iter().any(|x| x.abs() <= eps) || d[0] * d[1] >= 0.0 || d[2] * d[3] >= 0.0 {
                    continue;
                }
                // The lobe: the crossing point and the points between the two segments.
                let t = d[2] / (d[2] - d[3]);
                let x = (p1.0 + (p2.0 - p1.0) * t, p1.1 + (p2.1 - p1.1) * t);
                let mut lobe_pts = vec![x];
                lobe_pts.extend_from_slice(&p[i + 1..=j]);
                let lobe = shoelace(&lobe_pts);
                if lobe.abs().min((total - lobe).abs()) > min_lobe_m2 {
                    return true;
                }
            }
        }
    }
    false
}

/// Resamples `pts` so that no two consecutive points are farther apart than `step`, and
/// projects every interior point onto all of `surfaces` (Newton, from the point); the ends
/// stay.
fn densify_on(pts: &[Point3<f64>], surfaces: &[&Specialised], step: f64) -> Vec<Point3<f64>> {
    let mut out: Vec<Point3<f64>> = Vec::with_capacity(pts.len() * 2);
    let last = pts.len().saturating_sub(1);
    for (k, w) in pts.windows(2).enumerate() {
        let (a, b) = (w[0], w[1]);
        let n = (((b - a).norm() / step).ceil() as usize).clamp(1, 10_000);
        if k == 0 {
            out.push(a);
        }
        for j in 1..=n {
            let x = a + (b - a) * (j as f64 / n as f64);
            let is_end = k + 1 == last && j == n;
            if is_end {
                out.push(b);
            } else {
                let y = crate::brep::intersect_surfaces(surfaces, &x)
                    .filter(|y| (y - x).norm() < 10.0 * step.max(1e-4))
                    .unwrap_or(x);
                out.push(y);
            }
        }
    }
    out.dedup_by(|a, b| (*a - *b).norm() < 1e-10);
    out
}

/// Converts the B-rep's curves to STEP edges (memoised per curve).
struct EdgeMaker<'a> {
    brep: &'a Brep,
    params: &'a ShellParams,
    vmap: HashMap<usize, usize>,
    emap: HashMap<usize, Option<usize>>,
}

impl EdgeMaker<'_> {
    fn vertex(&mut self, shell: &mut Shell, v: usize) -> Option<usize> {
        let p = self.brep.vertices.get(v)?.position;
        if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
            return None;
        }
        Some(*self.vmap.entry(v).or_insert_with(|| {
            shell.vertices.push(p);
            shell.vertices.len() - 1
        }))
    }

    fn edge(&mut self, shell: &mut Shell, c: usize) -> Option<usize> {
        if let Some(e) = self.emap.get(&c) {
            return *e;
        }
        let made = self.make(shell, c);
        self.emap.insert(c, made);
        made
    }

    fn make(&mut self, shell: &mut Shell, c: usize) -> Option<usize> {
        let finite = |p: &Point3<f64>| p.x.is_finite() && p.y.is_finite() && p.z.is_finite();
        let curve = self.brep.curves.get(c)?;
        let s = self.vertex(shell, curve.start_vertex)?;
        let e = self.vertex(shell, curve.end_vertex)?;
        let (ps, pe) = (shell.vertices[s], shell.vertices[e]);
        let surfaces: Vec<&Specialised> = curve
            .surfaces
            .iter()
            .filter_map(|&id| self.brep.surfaces.get(id).map(|x| &x.surface))
            .filter(|x| writable(x))
            .collect();
        let curved = surfaces
            .iter()
            .any(|x| !matches!(x, Specialised::Plane { .. }));
        let tol = self.params.on_surface_tol_m;
        let on_all = |pts: &[Point3<f64>]| {
            pts.iter()
                .all(|p| surfaces.iter().all(|x| x.distance(p) <= tol))
        };
        let sampled_line = |n: usize| -> Vec<Point3<f64>> {
            (0..=n)
                .map(|k| ps + (pe - ps) * (k as f64 / n as f64))
                .collect()
        };
        let pts: Vec<Point3<f64>> = match (curve.kind, &curve.circle) {
            (CurveKind::Line, _) if s != e => {
                if on_all(&sampled_line(16)) {
                    return push_edge(shell, s, e, EdgeCurve::Line);
                }
                vec![ps, pe]
            }
            (CurveKind::Circle, Some(ci)) if s == e => {
                let cp = circle_points(&ci.center, &ci.normal, ci.radius, &ps, 16);
                if on_all(&cp) {
                    return push_edge(
                        shell,
                        s,
                        e,
                        EdgeCurve::Circle {
                            center: ci.center,
                            normal: ci.normal,
                            radius: ci.radius,
                        },
                    );
                }
                let mut cp = circle_points(&ci.center, &ci.normal, ci.radius, &ps, 64);
                cp[0] = ps;
                if let Some(l) = cp.last_mut() {
                    *l = ps;
                }
                cp
            }
            _ => {
                let mut pts: Vec<Point3<f64>> =
                    curve.points.iter().copied().filter(finite).collect();
                if pts.len() < 2 {
                    pts = vec![ps, pe];
                }
                let last = pts.len() - 1;
                pts[0] = ps;
                pts[last] = pe;
                pts
            }
        };
        let mut pts = if curved {
            densify_on(&pts, &surfaces, self.params.max_edge_step_m)
        } else {
            pts
        };
        pts.dedup_by(|a, b| (*a - *b).norm() < 1e-9);
        if pts.len() < 2 || (s == e && pts.len() < 4) {
            return None;
        }
        let geom = if pts.len() == 2 && s != e {
            EdgeCurve::Line
        } else {
            EdgeCurve::Polyline(pts)
        };
        push_edge(shell, s, e, geom)
    }

    /// The oriented edges of `lp`, `None` when an edge cannot be made or the loop is not
    /// connected head to tail.
    fn build_loop(
        &mut self,
        shell: &mut Shell,
        lp: &crate::brep::BrepLoop,
    ) -> Option<Vec<OrientedEdge>> {
        if lp.segments.is_empty() {
            return None;
        }
        let mut edges = Vec::with_capacity(lp.segments.len());
        for seg in &lp.segments {
            edges.push(OrientedEdge {
                edge: self.edge(shell, seg.curve)?,
                forward: seg.forward,
            });
        }
        let ends = |oe: &OrientedEdge| {
            let e = &shell.edges[oe.edge];
            if oe.forward {
                (e.start, e.end)
            } else {
                (e.end, e.start)
            }
        };
        let n = edges.len();
        (0..n)
            .all(|k| ends(&edges[k]).1 == ends(&edges[(k + 1) % n]).0)
            .then_some(edges)
    }
}

fn push_edge(shell: &mut Shell, start: usize, end: usize, curve: EdgeCurve) -> Option<usize> {
    shell.edges.push(ShellEdge { start, end, curve });
    Some(shell.edges.len() - 1)
}

/// Reverses a loop (edges in the opposite order, each traversed the other way).
fn reverse_loop(edges: &mut [OrientedEdge]) {
    edges.reverse();
    for e in edges.iter_mut() {
        e.forward = !e.forward;
    }
}

/// The STEP open shell of a B-rep (a face-based surface model: a range view never sees
/// the back of a part, so the shell is open).
///
/// - **One face per surface** that is a plane, cylinder, cone or sphere (general quadrics
///   and ellipsoids have no AP214 elementary surface): bounded by one `FACE_OUTER_BOUND`,
///   the outer loop of the surface's largest component (by enclosed pixels), and one
///   `FACE_BOUND` per inner loop of that component that is a hole: a modelled circular hole,
///   a loop along an intersection curve, or one enclosing at least
///   [`ShellParams::min_inner_loop_px`] pixels (smaller ones are dropout gaps the face
///   covers).
/// - **Orientation**: the outer loop runs counter-clockwise and the inner loops clockwise
///   about the face normal. The face normal is the side the outer loop turns
///   counter-clockwise about (`same_sense` says whether that is the surface's own normal).
///   The tracker walks every outer loop counter-clockwise seen from the sensor, so every
///   face's normal faces the sensor and a curve shared by two faces is traversed in
///   opposite directions by them.
/// - **Edges**: one STEP edge per B-rep curve, shared by the two faces of an intersection
///   curve. Plane-plane lines as `LINE`, closed circles as `CIRCLE` when they lie within
///   [`ShellParams::on_surface_tol_m`] of their surfaces; everything else as a
///   `POLYLINE`, which on a curved surface is resampled every
///   [`ShellParams::max_edge_step_m`] with each point projected onto all the surfaces
///   of the curve (so it lies on both faces of an intersection).
/// - **Seams**: cylinders, cones and spheres are placed with the angle origin opposite the
///   face (and a sphere's poles off the face), so a face from one view does not straddle
///   the parametric seam.
pub fn brep_to_shell(brep: &Brep, name: &str, params: &ShellParams) -> ShellExport {
    let mut out = ShellExport {
        shell: Shell {
            name: name.to_string(),
            ..Default::default()
        },
        ..Default::default()
    };
    let mut maker = EdgeMaker {
        brep,
        params,
        vmap: HashMap::new(),
        emap: HashMap::new(),
    };
    let hole_curves: std::collections::HashSet<usize> =
        brep.holes.iter().map(|h| h.curve).collect();
    for s in &brep.surfaces {
        let mine: Vec<usize> = (0..brep.loops.len())
            .filter(|&i| brep.loops[i].surface == s.id)
            .collect();
        if !writable(&s.surface) {
            out.skipped += 1;
            out.non_elementary += 1;
            continue;
        }
        let mut outers: Vec<usize> = mine
            .iter()
            .copied()
            .filter(|&i| brep.loops[i].outer)
            .collect();
        outers.sort_by(|&a, &b| brep.loops[b].area_px.total_cmp(&brep.loops[a].area_px));
        let mut chosen = None;
        for &i in &outers {
            if let Some(edges) = maker.build_loop(&mut out.shell, &brep.loops[i]) {
                chosen = Some((i, edges));
                break;
            }
        }
        let Some((oi, outer_edges)) = chosen else {
            out.skipped += 1;
            out.no_outer_loop += 1;
            out.broken_loop_surfaces.push(s.id);
            continue;
        };
        out.dropped_outer_loops += outers.len() - 1;
        let mut inners = Vec::new();
        for &i in &mine {
            let l = &brep.loops[i];
            if l.outer {
                continue;
            }
            let keep = l.parent == Some(oi)
                && (l.area_px >= params.min_inner_loop_px
                    || l.segments.iter().any(|g| {
                        hole_curves.contains(&g.curve)
                            || brep
                                .curves
                                .get(g.curve)
                                .is_some_and(|c| c.surfaces.len() == 2)
                    }));
            match keep.then(|| maker.build_loop(&mut out.shell, l)).flatten() {
                Some(edges) => inners.push(edges),
                None => out.dropped_inner_loops += 1,
            }
        }
        // Orientation about the mean surface normal along the outer loop.
        let pts = loop_points(&out.shell, &outer_edges);
        let mut m = pts
            .iter()
            .filter_map(|p| s.surface.normal_at(p))
            .fold(Vector3::zeros(), |a, n| a + n);
        if m.norm() < 1e-9 {
            m = s.surface.normal_at(&pts[0]).unwrap_or(Vector3::z());
        }
        let m = m.normalize();
        let a_outer = signed_area(&pts, &m);
        // A loop of two edges between the same two vertices (or any loop enclosing next to
        // nothing) is no face: OpenCASCADE rejects it (one in PCL's stereo table scene).
        if a_outer.abs() < MIN_LOOP_AREA_M2 {
            out.skipped += 1;
            out.no_outer_loop += 1;
            out.broken_loop_surfaces.push(s.id);
            continue;
        }
        let same_sense = a_outer >= 0.0;
        for lp in &mut inners {
            let a = signed_area(&loop_points(&out.shell, lp), &m);
            if (a >= 0.0) == same_sense {
                reverse_loop(lp);
            }
        }
        let mut all = vec![pts.clone()];
        all.extend(inners.iter().map(|lp| loop_points(&out.shell, lp)));
        if loop_folds(&all, &m, params.min_fold_lobe_m2) {
            out.skipped += 1;
            out.crossing_loops += 1;
            out.broken_loop_surfaces.push(s.id);
            continue;
        }
        let Some(surface) = face_surface(&s.surface, &pts[0], &m) else {
            out.skipped += 1;
            continue;
        };
        let mut bounds = vec![FaceBound {
            outer: true,
            edges: outer_edges,
        }];
        bounds.extend(inners.into_iter().map(|edges| FaceBound {
            outer: false,
            edges,
        }));
        out.shell.faces.push(ShellFace {
            surface,
            bounds,
            same_sense,
        });
        out.face_surfaces.push(s.id);
    }
    out
}
