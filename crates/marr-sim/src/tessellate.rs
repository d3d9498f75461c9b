//! Watertight tessellation of multi-patch B-spline models to a chordal tolerance (seed 000,
//! "polyhedral representation": the *global* approach that leaves no gaps between patches).
//!
//! # Algorithm
//! 1. **Per-patch grid.** Each patch's domain is cut at its distinct knots, then interval
//!    midpoints are inserted (a tensor grid, graded per row/column) until, in every cell,
//!    the chord sagitta along u and along v is `<= tol / 2` and the deviation at the midpoint
//!    of the cell diagonal is `<= tol` (for a quadratic surface this bounds the deviation of
//!    any point of the two triangles by about `8/9 tol`). At least 3 intervals per direction.
//! 2. **Topology from geometry.** Every patch side (`v = v0`, `u = u1`, `v = v1`, `u = u0`,
//!    counter-clockwise in parameter space) is either degenerate (a pole: its 3D length is
//!    below `match_tolerance`) or a curve. Patch corners closer than `match_tolerance` become
//!    one model vertex. A side is cut wherever a model vertex of another patch lies on it
//!    (partial adjacency: one cylinder rim against four quarter-circle sides of a disk cap),
//!    and two side pieces with the same end vertices whose interior points coincide are one
//!    shared boundary — whatever their knot vectors, degrees, direction or parametrisation
//!    (seams of the same patch included).
//! 3. **Shared boundary sampling.** Each shared boundary is sampled ONCE, in the parameter
//!    of its first piece: the union of both sides' grid lines crossing it (the finer side's
//!    requirement; the other side's are mapped through 3D by closest-point projection),
//!    then bisected until the chord sagitta is `<= tol / 2`. Both patches use the same 3D
//!    vertices; the second patch gets the parameters of those vertices by projection.
//! 4. **Patch interiors.** The interior grid nodes form a structured quad grid (two
//!    triangles per cell, diagonal `(i, j)-(i+1, j+1)`); between its outer ring of nodes and
//!    the patch's boundary samples, each side gets a constrained strip zipped by parameter
//!    along the side (both rows are monotone on parallel lines, so the strip cannot fold).
//!    Triangles whose corners repeat a vertex (at poles) are dropped, which keeps the mesh
//!    closed.
//!
//! Triangles are counter-clockwise in (u, v), so mesh normals follow `su x sv`; build closed
//! models with outward `su x sv` (all constructors in `marr_geom::nurbs::construct` do).
//!
//! # Written by hand
//! No crate tessellates trimmed-free multi-patch NURBS with shared boundaries (truck's
//! meshing works per face on its own B-rep types).

use crate::bspline_parts::BsplineModel;
use marr_geom::nurbs::{NurbsSurface, ParametricSurface};
use marr_geom::{GeomError, Point3, TriangleMesh};

/// Parameters of [`tessellate_model`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TessellateParams {
    /// Maximum distance between the mesh and the exact surface (metres).
    pub chord_tolerance: f64,
    /// Distance below which patch corners and boundaries are taken to coincide (metres).
    pub match_tolerance: f64,
    /// Upper bound on grid intervals per patch direction (guards against tiny tolerances).
    pub max_intervals: usize,
    /// Upper bound on samples per shared boundary piece.
    pub max_boundary_samples: usize,
}

impl Default for TessellateParams {
    /// 0.5 mm chord tolerance, 1 micrometre matching, 1024 intervals, 4096 samples.
    fn default() -> Self {
        Self {
            chord_tolerance: 5e-4,
            match_tolerance: 1e-6,
            max_intervals: 1024,
            max_boundary_samples: 4096,
        }
    }
}

impl TessellateParams {
    /// Checks that tolerances are finite and positive and the caps are at least 3.
    ///
    /// # Errors
    /// [`GeomError::InvalidParameter`] naming the field.
    pub fn validate(&self) -> Result<(), GeomError> {
        let pos = |name: &'static str, x: f64| {
            if x.is_finite() && x > 0.0 {
                Ok(())
            } else {
                Err(GeomError::InvalidParameter {
                    name,
                    reason: format!("must be finite and > 0, got {x}"),
                })
            }
        };
        pos("chord_tolerance", self.chord_tolerance)?;
        pos("match_tolerance", self.match_tolerance)?;
        if self.max_intervals < 3 || self.max_boundary_samples < 3 {
            return Err(GeomError::InvalidParameter {
                name: "max_intervals",
                reason: "caps must be at least 3".into(),
            });
        }
        Ok(())
    }
}

/// Result of [`tessellate_model`].
#[derive(Debug, Clone, PartialEq)]
pub struct Tessellation {
    /// The triangle mesh; `face_labels[f]` is the index of the patch face `f` lies on.
    pub mesh: TriangleMesh,
    /// Per face, the (u, v) parameters of its three corners on its own patch (a vertex
    /// shared by two patches has different parameters in each).
    pub face_uv: Vec<[[f64; 2]; 3]>,
    /// Number of boundary pieces shared by two patch sides.
    pub shared_boundaries: usize,
    /// Number of boundary pieces used by one side only (open boundary of the model).
    pub open_boundaries: usize,
}

/// Tessellates one surface (its own seams and poles are detected and closed).
///
/// # Errors
/// As [`tessellate_model`].
///
/// # Example
/// ```
/// use marr_geom::nurbs::construct;
/// use marr_geom::Point3;
/// let s = construct::sphere(Point3::origin(), 0.1).unwrap();
/// let t = marr_sim::tessellate::tessellate_surface(&s, 1e-3).unwrap();
/// assert!(t.mesh.watertight_report().watertight);
/// ```
pub fn tessellate_surface(surface: &NurbsSurface, tol: f64) -> Result<Tessellation, GeomError> {
    let model = BsplineModel::try_new("surface", vec![surface.clone()], vec!["surface".into()])?;
    tessellate_model(
        &model,
        &TessellateParams {
            chord_tolerance: tol,
            ..Default::default()
        },
    )
}

/// Watertight tessellation of every patch of `model` (see the module documentation).
///
/// # Errors
/// [`GeomError::InvalidParameter`] for invalid parameters; [`GeomError::Empty`] for a model
/// without patches.
pub fn tessellate_model(
    model: &BsplineModel,
    params: &TessellateParams,
) -> Result<Tessellation, GeomError> {
    params.validate()?;
    if model.patches.is_empty() {
        return Err(GeomError::Empty("B-spline model without patches".into()));
    }
    let tol = params.chord_tolerance;
    let mt = params.match_tolerance;
    let grids: Vec<Grid> = model
        .patches
        .iter()
        .map(|s| patch_grid(s, tol, params.max_intervals))
        .collect();

    // Model vertices from patch corners.
    let mut vertices: Vec<Point3<f64>> = Vec::new();
    let mut corner_vid = vec![[0u32; 4]; model.patches.len()];
    for (pi, s) in model.patches.iter().enumerate() {
        for (k, c) in corner_vid[pi].iter_mut().enumerate() {
            let [u, v] = side_uv(s, k, 0.0);
            let p = s.eval(u, v);
            *c = match vertices.iter().position(|q| (q - p).norm() <= mt) {
                Some(i) => i as u32,
                None => {
                    vertices.push(p);
                    (vertices.len() - 1) as u32
                }
            };
        }
    }
    let n_corner_vertices = vertices.len();

    // Side pieces.
    let mut pieces: Vec<Piece> = Vec::new();
    for (pi, s) in model.patches.iter().enumerate() {
        for k in 0..4 {
            let va = corner_vid[pi][k];
            let vb = corner_vid[pi][(k + 1) % 4];
            let len = side_length(s, k);
            if len <= mt {
                pieces.push(Piece {
                    patch: pi,
                    side: k,
                    t0: 0.0,
                    t1: 1.0,
                    va,
                    vb,
                    degenerate: true,
                    samples: Vec::new(),
                });
                continue;
            }
            let mut cuts: Vec<(f64, u32)> = Vec::new();
            for (vid, q) in vertices[..n_corner_vertices].iter().enumerate() {
                let (t, d) = project_on_side(s, k, 0.0, 1.0, q, None);
                if d <= mt && t > 1e-9 && t < 1.0 - 1e-9 {
                    let [u, v] = side_uv(s, k, t);
                    let p = s.eval(u, v);
                    let [ua, vaa] = side_uv(s, k, 0.0);
                    let [ub, vbb] = side_uv(s, k, 1.0);
                    if (p - s.eval(ua, vaa)).norm() > mt && (p - s.eval(ub, vbb)).norm() > mt {
                        cuts.push((t, vid as u32));
                    }
                }
            }
            cuts.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut prev = (0.0, va);
            for &(t, vid) in cuts.iter().chain(std::iter::once(&(1.0, vb))) {
                pieces.push(Piece {
                    patch: pi,
                    side: k,
                    t0: prev.0,
                    t1: t,
                    va: prev.1,
                    vb: vid,
                    degenerate: false,
                    samples: Vec::new(),
                });
                prev = (t, vid);
            }
        }
    }

    // Matching.
    let mut partner: Vec<Option<(usize, bool)>> = vec![None; pieces.len()];
    for a in 0..pieces.len() {
        if pieces[a].degenerate || partner[a].is_some() {
            continue;
        }
        for b in (a + 1)..pieces.len() {
            if pieces[b].degenerate || partner[b].is_some() {
                continue;
            }
            let (pa, pb) = (&pieces[a], &pieces[b]);
            let same_ends =
                (pa.va == pb.va && pa.vb == pb.vb) || (pa.va == pb.vb && pa.vb == pb.va);
            if !same_ends {
                continue;
            }
            if let Some(same_dir) = match_pieces(&model.patches, pa, pb, mt) {
                partner[a] = Some((b, same_dir));
                partner[b] = Some((a, same_dir));
                break;
            }
        }
    }

    // Sampling.
    let mut shared = 0;
    let mut open = 0;
    for a in 0..pieces.len() {
        if pieces[a].degenerate {
            let v = pieces[a].va;
            pieces[a].samples = vec![(0.0, v), (1.0, v)];
            continue;
        }
        let other = partner[a];
        if let Some((b, _)) = other {
            if b < a {
                continue; // sampled with its owner
            }
            shared += 1;
        } else {
            open += 1;
        }
        let pa = pieces[a].clone();
        let sa = &model.patches[pa.patch];
        let mut ts = grid_ts(&grids[pa.patch], pa.side, pa.t0, pa.t1);
        if let Some((b, _)) = other {
            let pb = &pieces[b];
            let sb = &model.patches[pb.patch];
            for tb in grid_ts(&grids[pb.patch], pb.side, pb.t0, pb.t1) {
                let [u, v] = side_uv(sb, pb.side, tb);
                let q = sb.eval(u, v);
                let (t, _) = project_on_side(sa, pa.side, pa.t0, pa.t1, &q, None);
                ts.push(t);
            }
        }
        ts.push(pa.t0);
        ts.push(pa.t1);
        ts.sort_by(f64::total_cmp);
        let min_gap = 1e-4 * (pa.t1 - pa.t0);
        let mut clean: Vec<f64> = Vec::with_capacity(ts.len());
        for t in ts {
            if t < pa.t0 || t > pa.t1 {
                continue;
            }
            match clean.last() {
                Some(&l) if t - l < min_gap => {}
                _ => clean.push(t),
            }
        }
        if let Some(l) = clean.last_mut() {
            *l = pa.t1;
        }
        if clean.len() < 2 {
            clean = vec![pa.t0, pa.t1];
        }
        let ts = refine_chord(sa, pa.side, &clean, tol * 0.5, params.max_boundary_samples);
        let mut samples = Vec::with_capacity(ts.len());
        for (i, &t) in ts.iter().enumerate() {
            let vid = if i == 0 {
                pa.va
            } else if i + 1 == ts.len() {
                pa.vb
            } else {
                let [u, v] = side_uv(sa, pa.side, t);
                vertices.push(sa.eval(u, v));
                (vertices.len() - 1) as u32
            };
            samples.push((t, vid));
        }
        if let Some((b, same_dir)) = other {
            let pb = pieces[b].clone();
            let sb = &model.patches[pb.patch];
            let ordered: Vec<u32> = if same_dir {
                samples.iter().map(|s| s.1).collect()
            } else {
                samples.iter().rev().map(|s| s.1).collect()
            };
            let mut bs = Vec::with_capacity(ordered.len());
            let mut prev_t = pb.t0;
            let last = ordered.len() - 1;
            for (i, &vid) in ordered.iter().enumerate() {
                let t = if i == 0 {
                    pb.t0
                } else if i == last {
                    pb.t1
                } else {
                    let (t, _) = project_on_side(
                        sb,
                        pb.side,
                        prev_t,
                        pb.t1,
                        &vertices[vid as usize],
                        Some(prev_t),
                    );
                    t
                };
                prev_t = t;
                bs.push((t, vid));
            }
            pieces[b].samples = bs;
        }
        pieces[a].samples = samples;
    }

    // Triangulation per patch.
    let mut faces: Vec<[u32; 3]> = Vec::new();
    let mut labels: Vec<u32> = Vec::new();
    let mut face_uv: Vec<[[f64; 2]; 3]> = Vec::new();
    for (pi, s) in model.patches.iter().enumerate() {
        let g = &grids[pi];
        let (m, n) = (g.u.len() - 1, g.v.len() - 1);
        let base = vertices.len() as u32;
        let inner = |i: usize, j: usize| base + ((i - 1) * (n - 1) + (j - 1)) as u32;
        for i in 1..m {
            for j in 1..n {
                vertices.push(s.eval(g.u[i], g.v[j]));
            }
        }
        let mut emit = |a: (u32, [f64; 2]), b: (u32, [f64; 2]), c: (u32, [f64; 2])| {
            if a.0 == b.0 || b.0 == c.0 || a.0 == c.0 {
                return;
            }
            faces.push([a.0, b.0, c.0]);
            labels.push(pi as u32);
            face_uv.push([a.1, b.1, c.1]);
        };
        for i in 1..m - 1 {
            for j in 1..n - 1 {
                let q = |a: usize, b: usize| (inner(a, b), [g.u[a], g.v[b]]);
                emit(q(i, j), q(i + 1, j), q(i + 1, j + 1));
                emit(q(i, j), q(i + 1, j + 1), q(i, j + 1));
            }
        }
        let (du, dv) = s.domain();
        for k in 0..4 {
            // Outer samples along side k (fraction t, vertex, uv).
            let mut outer: Vec<(f64, u32, [f64; 2])> = Vec::new();
            for p in pieces.iter().filter(|p| p.patch == pi && p.side == k) {
                for &(t, vid) in &p.samples {
                    if let Some(l) = outer.last() {
                        if (l.0 - t).abs() < 1e-15 && l.1 == vid {
                            continue;
                        }
                    }
                    outer.push((t, vid, side_uv(s, k, t)));
                }
            }
            outer.sort_by(|a, b| a.0.total_cmp(&b.0));
            // Inner nodes along side k, CCW, with absolute fractions.
            let inner_side: Vec<(f64, u32, [f64; 2])> = match k {
                0 => (1..m)
                    .map(|i| {
                        (
                            (g.u[i] - du[0]) / (du[1] - du[0]),
                            inner(i, 1),
                            [g.u[i], g.v[1]],
                        )
                    })
                    .collect(),
                1 => (1..n)
                    .map(|j| {
                        let i = m - 1;
                        (
                            (g.v[j] - dv[0]) / (dv[1] - dv[0]),
                            inner(i, j),
                            [g.u[i], g.v[j]],
                        )
                    })
                    .collect(),
                2 => (1..m)
                    .rev()
                    .map(|i| {
                        let j = n - 1;
                        (
                            (du[1] - g.u[i]) / (du[1] - du[0]),
                            inner(i, j),
                            [g.u[i], g.v[j]],
                        )
                    })
                    .collect(),
                _ => (1..n)
                    .rev()
                    .map(|j| {
                        (
                            (dv[1] - g.v[j]) / (dv[1] - dv[0]),
                            inner(1, j),
                            [g.u[1], g.v[j]],
                        )
                    })
                    .collect(),
            };
            let degenerate_side = pieces
                .iter()
                .any(|p| p.patch == pi && p.side == k && p.degenerate);
            let (mut a, mut b) = (0usize, 0usize);
            while a + 1 < outer.len() || b + 1 < inner_side.len() {
                let advance_outer = if a + 1 >= outer.len() {
                    false
                } else if b + 1 >= inner_side.len() {
                    true
                } else {
                    outer[a + 1].0 <= inner_side[b + 1].0
                };
                let mut o = (outer[a].1, outer[a].2);
                let ib = (inner_side[b].1, inner_side[b].2);
                if degenerate_side && b + 1 < inner_side.len() {
                    // A pole: give it the along-side parameter of the fan triangle, so that
                    // face_uv stays local (any parameter on this side maps to the pole).
                    let t = 0.5 * (inner_side[b].0 + inner_side[b + 1].0);
                    o.1 = side_uv(s, k, t);
                }
                if advance_outer {
                    let o2 = (outer[a + 1].1, outer[a + 1].2);
                    emit(o, o2, ib);
                    a += 1;
                } else {
                    let i2 = (inner_side[b + 1].1, inner_side[b + 1].2);
                    emit(o, i2, ib);
                    b += 1;
                }
            }
        }
    }
    let mut mesh = TriangleMesh::try_new(vertices, faces)?;
    mesh.face_labels = Some(labels);
    Ok(Tessellation {
        mesh,
        face_uv,
        shared_boundaries: shared,
        open_boundaries: open,
    })
}

#[derive(Debug, Clone)]
struct Piece {
    patch: usize,
    side: usize,
    t0: f64,
    t1: f64,
    va: u32,
    vb: u32,
    degenerate: bool,
    /// (t on this side, vertex id), increasing t, ends included.
    samples: Vec<(f64, u32)>,
}

struct Grid {
    u: Vec<f64>,
    v: Vec<f64>,
}

/// (u, v) of fraction `t` along side `k` (CCW: v=v0, u=u1, v=v1 reversed, u=u0 reversed).
fn side_uv(s: &NurbsSurface, k: usize, t: f64) -> [f64; 2] {
    let (du, dv) = s.domain();
    let lu = |t: f64| du[0] + t * (du[1] - du[0]);
    let lv = |t: f64| dv[0] + t * (dv[1] - dv[0]);
    match k {
        0 => [lu(t), dv[0]],
        1 => [du[1], lv(t)],
        2 => [lu(1.0 - t), dv[1]],
        _ => [du[0], lv(1.0 - t)],
    }
}

fn side_point(s: &NurbsSurface, k: usize, t: f64) -> Point3<f64> {
    let [u, v] = side_uv(s, k, t);
    s.eval(u, v)
}

fn side_length(s: &NurbsSurface, k: usize) -> f64 {
    let n = 64;
    (0..n)
        .map(|i| {
            (side_point(s, k, (i + 1) as f64 / n as f64) - side_point(s, k, i as f64 / n as f64))
                .norm()
        })
        .sum()
}

/// Closest point on side `k` restricted to `t in [t0, t1]`: coarse search then Newton.
/// Returns `(t, distance)`.
fn project_on_side(
    s: &NurbsSurface,
    k: usize,
    t0: f64,
    t1: f64,
    q: &Point3<f64>,
    _hint: Option<f64>,
) -> (f64, f64) {
    let n = 64;
    let mut best = (t0, (side_point(s, k, t0) - q).norm());
    for i in 1..=n {
        let t = t0 + (t1 - t0) * i as f64 / n as f64;
        let d = (side_point(s, k, t) - q).norm();
        if d < best.1 {
            best = (t, d);
        }
    }
    let (du, dv) = s.domain();
    let scale = if k.is_multiple_of(2) {
        du[1] - du[0]
    } else {
        dv[1] - dv[0]
    };
    let sign = if k >= 2 { -1.0 } else { 1.0 };
    let mut t = best.0;
    for _ in 0..30 {
        let [u, v] = side_uv(s, k, t);
        let d = s.derivatives(u, v);
        let (c1, c2) = if k.is_multiple_of(2) {
            (d.su * (sign * scale), d.suu * (scale * scale))
        } else {
            (d.sv * (sign * scale), d.svv * (scale * scale))
        };
        let r = d.p - q;
        let g = r.dot(&c1);
        let h = c1.dot(&c1) + r.dot(&c2);
        if h.abs() < 1e-300 || !h.is_finite() {
            break;
        }
        let nt = (t - g / h).clamp(t0, t1);
        let nd = (side_point(s, k, nt) - q).norm();
        if nd > best.1 {
            break;
        }
        let moved = (nt - t).abs();
        t = nt;
        best = (t, nd);
        if moved < 1e-15 {
            break;
        }
    }
    best
}

/// `Some(same_direction)` when pieces `a` and `b` trace the same 3D curve.
fn match_pieces(patches: &[NurbsSurface], a: &Piece, b: &Piece, mt: f64) -> Option<bool> {
    let sa = &patches[a.patch];
    let sb = &patches[b.patch];
    let mut tb = Vec::new();
    for f in [0.25, 0.5, 0.75] {
        let q = side_point(sa, a.side, a.t0 + f * (a.t1 - a.t0));
        let (t, d) = project_on_side(sb, b.side, b.t0, b.t1, &q, None);
        if d > 10.0 * mt {
            return None;
        }
        tb.push(t);
    }
    if a.va != a.vb {
        Some(a.va == b.va)
    } else {
        Some(tb[2] > tb[0])
    }
}

/// Grid lines of a patch crossing side `k` strictly inside `(t0, t1)`, as side fractions.
fn grid_ts(g: &Grid, k: usize, t0: f64, t1: f64) -> Vec<f64> {
    let lines = if k.is_multiple_of(2) { &g.u } else { &g.v };
    let (a, b) = (lines[0], lines[lines.len() - 1]);
    lines
        .iter()
        .map(|&x| {
            let f = (x - a) / (b - a);
            if k >= 2 {
                1.0 - f
            } else {
                f
            }
        })
        .filter(|&t| t > t0 && t < t1)
        .collect()
}

/// Distance from `p` to the segment `a b`.
fn dist_to_segment(p: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
    let ab = b - a;
    let l2 = ab.norm_squared();
    if l2 <= 0.0 {
        return (p - a).norm();
    }
    let t = ((p - a).dot(&ab) / l2).clamp(0.0, 1.0);
    (p - (a + ab * t)).norm()
}

fn refine_chord(s: &NurbsSurface, k: usize, ts: &[f64], tol: f64, cap: usize) -> Vec<f64> {
    let mut cur = ts.to_vec();
    loop {
        let mut next = Vec::with_capacity(cur.len() * 2);
        let mut changed = false;
        let mut added = 0;
        for w in cur.windows(2) {
            next.push(w[0]);
            let (a, b) = (side_point(s, k, w[0]), side_point(s, k, w[1]));
            let err = [0.25, 0.5, 0.75]
                .iter()
                .map(|f| dist_to_segment(&side_point(s, k, w[0] + f * (w[1] - w[0])), &a, &b))
                .fold(0.0, f64::max);
            if err > tol && cur.len() + added < cap {
                next.push(0.5 * (w[0] + w[1]));
                added += 1;
                changed = true;
            }
        }
        if let Some(&l) = cur.last() {
            next.push(l);
        }
        cur = next;
        if !changed || cur.len() >= cap {
            return cur;
        }
    }
}

fn patch_grid(s: &NurbsSurface, tol: f64, cap: usize) -> Grid {
    let (du, dv) = s.domain();
    let breaks = |knots: &[f64], d: [f64; 2]| {
        let mut b = vec![d[0]];
        b.extend(knots.iter().copied().filter(|&k| k > d[0] && k < d[1]));
        b.push(d[1]);
        b.dedup();
        b
    };
    let mut u = breaks(s.knots_u(), du);
    let mut v = breaks(s.knots_v(), dv);
    let bisect_all = |x: &mut Vec<f64>| {
        let mut y = Vec::with_capacity(x.len() * 2);
        for w in x.windows(2) {
            y.push(w[0]);
            y.push(0.5 * (w[0] + w[1]));
        }
        y.push(x[x.len() - 1]);
        *x = y;
    };
    while u.len() < 4 {
        bisect_all(&mut u);
    }
    while v.len() < 4 {
        bisect_all(&mut v);
    }
    for _ in 0..40 {
        let mut pts = vec![Point3::origin(); u.len() * v.len()];
        for (i, &a) in u.iter().enumerate() {
            for (j, &b) in v.iter().enumerate() {
                pts[i * v.len() + j] = s.eval(a, b);
            }
        }
        let at = |i: usize, j: usize| pts[i * v.len() + j];
        let mut split_u = vec![false; u.len() - 1];
        let mut split_v = vec![false; v.len() - 1];
        for i in 0..u.len() - 1 {
            let um = 0.5 * (u[i] + u[i + 1]);
            for j in 0..v.len() - 1 {
                let vm = 0.5 * (v[j] + v[j + 1]);
                let mid =
                    |a: Point3<f64>, b: Point3<f64>| Point3::from((a.coords + b.coords) * 0.5);
                let eu = [j, j + 1]
                    .iter()
                    .map(|&jj| (s.eval(um, v[jj]) - mid(at(i, jj), at(i + 1, jj))).norm())
                    .fold(0.0, f64::max);
                let ev = [i, i + 1]
                    .iter()
                    .map(|&ii| (s.eval(u[ii], vm) - mid(at(ii, j), at(ii, j + 1))).norm())
                    .fold(0.0, f64::max);
                let ed = (s.eval(um, vm) - mid(at(i, j), at(i + 1, j + 1))).norm();
                let ecu = (s.eval(um, vm) - mid(s.eval(u[i], vm), s.eval(u[i + 1], vm))).norm();
                let ecv = (s.eval(um, vm) - mid(s.eval(um, v[j]), s.eval(um, v[j + 1]))).norm();
                let eu = eu.max(ecu);
                let ev = ev.max(ecv);
                if eu > 0.5 * tol {
                    split_u[i] = true;
                }
                if ev > 0.5 * tol {
                    split_v[j] = true;
                }
                if ed > tol && eu <= 0.5 * tol && ev <= 0.5 * tol {
                    split_u[i] = true;
                    split_v[j] = true;
                }
            }
        }
        let mut changed = false;
        let grow = |x: &mut Vec<f64>, flags: &[bool], changed: &mut bool| {
            if x.len() > cap {
                return;
            }
            let mut y = Vec::with_capacity(x.len() * 2);
            for (w, &f) in x.windows(2).zip(flags) {
                y.push(w[0]);
                if f && y.len() < 2 * cap {
                    y.push(0.5 * (w[0] + w[1]));
                    *changed = true;
                }
            }
            y.push(x[x.len() - 1]);
            y.truncate(cap + 1);
            if let Some(l) = y.last_mut() {
                *l = x[x.len() - 1];
            }
            *x = y;
        };
        grow(&mut u, &split_u, &mut changed);
        grow(&mut v, &split_v, &mut changed);
        if !changed {
            break;
        }
    }
    Grid { u, v }
}
