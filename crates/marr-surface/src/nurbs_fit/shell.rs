//! A trimmed NURBS fit as an open [`Shell`] of one B-spline face, the shape `marr-io`
//! writes as STEP (`marr_io::step_write`).
//!
//! **In:** a [`NurbsFitResult`] (surface in the input's frame, metres; trimming loops in
//! `(u, v)`). **Out:** a [`Shell`] in the same frame and units whose edges are 3-D polylines
//! on the surface with their `(u, v)` polylines as pcurves.

use super::{NurbsFitResult, Trim};
use marr_geom::nurbs::{NurbsSurface, ParametricSurface};
use marr_geom::shell::{
    EdgeCurve, FaceBound, FaceSurface, OrientedEdge, Pcurve, Shell, ShellEdge, ShellFace,
};
use marr_geom::Point3;

/// Largest distance (metres) between a trimming edge's 3-D polyline and the surface curve
/// it stands for: each loop segment is halved until its chords are this close.
const EDGE_SAG_M: f64 = 1e-5;

/// One trimming edge: its `(u, v)` polyline and the matching model-space polyline.
type EdgePolylines = (Vec<[f64; 2]>, Vec<Point3<f64>>);

/// Parameters in `(t0, t1]` along `a -> b` at which the polyline through the surface
/// points must break so that the midpoint of every piece is within [`EDGE_SAG_M`] of its
/// chord (bisection, at most `depth` levels).
fn refine_piece(
    s: &NurbsSurface,
    a: [f64; 2],
    b: [f64; 2],
    (t0, t1): (f64, f64),
    depth: u32,
    out: &mut Vec<f64>,
) {
    let at = |t: f64| [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t];
    let tm = 0.5 * (t0 + t1);
    let (p0, pm, p1) = (at(t0), at(tm), at(t1));
    let chord = nalgebra::center(&s.eval(p0[0], p0[1]), &s.eval(p1[0], p1[1]));
    if depth > 0 && (s.eval(pm[0], pm[1]) - chord).norm() > EDGE_SAG_M {
        refine_piece(s, a, b, (t0, tm), depth - 1, out);
        refine_piece(s, a, b, (tm, t1), depth - 1, out);
    } else {
        out.push(t1);
    }
}

/// The edges of a parameter loop on `s`, one per loop segment, as matching `(u, v)` and
/// model-space polylines from the segment's start to its end, bisected until every piece's
/// midpoint is within [`EDGE_SAG_M`] of its chord (at most 2^12 pieces a segment).
fn loop_on_surface(s: &NurbsSurface, lp: &[[f64; 2]]) -> Vec<EdgePolylines> {
    let n = lp.len();
    let mut out = Vec::with_capacity(n);
    let mut ts = Vec::new();
    for i in 0..n {
        let (a, b) = (lp[i], lp[(i + 1) % n]);
        if a == b {
            continue;
        }
        ts.clear();
        ts.push(0.0);
        refine_piece(s, a, b, (0.0, 1.0), 12, &mut ts);
        let uv: Vec<[f64; 2]> = ts
            .iter()
            .map(|&t| {
                if t >= 1.0 {
                    b
                } else {
                    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t]
                }
            })
            .collect();
        let pts = uv.iter().map(|q| s.eval(q[0], q[1])).collect();
        out.push((uv, pts));
    }
    out
}

/// The STEP shell of a fit: one B-spline face bounded by its trimming loops, or by the
/// parameter rectangle when untrimmed. Each loop segment is an edge: a 3-D polyline on the
/// surface ([`loop_on_surface`]) with its `(u, v)` polyline as the `PCURVE`, so a CAD
/// kernel trims in parameter space exactly as with IGES 142 instead of projecting.
pub fn trimmed_shell(fit: &NurbsFitResult, name: &str) -> Shell {
    let s = &fit.surface;
    let rect = Trim {
        outer: vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]],
        holes: Vec::new(),
    };
    let trim = fit.trim.as_ref().unwrap_or(&rect);
    let mut shell = Shell {
        name: name.into(),
        ..Default::default()
    };
    let mut bounds = Vec::new();
    for (k, lp) in std::iter::once(&trim.outer).chain(&trim.holes).enumerate() {
        let segs = loop_on_surface(s, lp);
        if segs.is_empty() {
            continue;
        }
        let v0 = shell.vertices.len();
        let m = segs.len();
        let mut edges = Vec::with_capacity(m);
        for (i, (uv, pts)) in segs.into_iter().enumerate() {
            shell.vertices.push(pts[0]);
            let e = shell.edges.len();
            shell.edges.push(ShellEdge {
                start: v0 + i,
                end: v0 + (i + 1) % m,
                curve: EdgeCurve::Polyline(pts),
            });
            shell.pcurves.push(Pcurve {
                edge: e,
                face: 0,
                uv,
            });
            edges.push(OrientedEdge {
                edge: e,
                forward: true,
            });
        }
        bounds.push(FaceBound {
            outer: k == 0,
            edges,
        });
    }
    shell.faces.push(ShellFace {
        surface: FaceSurface::BSpline(s.clone()),
        bounds,
        same_sense: true,
    });
    shell
}
