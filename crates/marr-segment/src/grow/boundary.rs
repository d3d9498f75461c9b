//! Intersection boundary consistency (seed 003): an *ambiguous* pixel, within `tau` (and
//! `theta`) of the surfaces of two regions, is labelled by the side of the **decision
//! surface** it lies on instead of by the nearer surface. For two planes
//! `n1 . x = d1`, `n2 . x = d2` (normals both toward the sensor) the decision plane is the
//! bisector `(n1 - n2) . x = d1 - d2` through their intersection line; for curved surfaces
//! the same is done with the local tangent planes at the pixel's closest points (computed
//! per pixel, as the seed says). Which side belongs to which region is read from the
//! region's own labelled pixels in the 5 x 5 window around the pixel (the mean of the
//! decision function over each region's pixels); if the window does not separate them the
//! nearer surface wins.
//!
//! A pass reads the labels of the previous pass (Jacobi order, so the result does not
//! depend on the pixel order or the thread count); pixels compatible with exactly one
//! neighbouring surface take it, which also fills unlabelled pixels next to a region.

use super::{evaluate, Adjacency, Ctx};
use crate::fit::{closest_point, SurfaceModel};
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

/// Distinct labels a pixel is tested against (its own and its neighbours'; the grid has at
/// most 5, a k-NN neighbourhood is capped here).
const MAX_CANDIDATES: usize = 8;

/// The direction both tangent planes of a decision are turned toward: the sensor of a
/// range image; for a cloud the point's own normal (or the first surface's normal there).
/// Only the consistency of the two signs matters: the side test is invariant under
/// flipping both.
fn toward(ctx: &Ctx, i: usize, first: &SurfaceModel) -> Vector3<f64> {
    let p = &ctx.points[i];
    match ctx.sensor {
        Some(s) => s.toward_sensor(p),
        None => {
            let n = ctx.normals[i];
            if n.x.is_finite() {
                n
            } else {
                first.normal_at(p).unwrap_or_else(Vector3::z)
            }
        }
    }
}

/// Tangent plane `(n, d)` of `s` at the closest point to `p`, `n` toward the sensor.
fn tangent_plane(
    s: &SurfaceModel,
    p: &Point3<f64>,
    toward: &Vector3<f64>,
) -> Option<(Vector3<f64>, f64)> {
    let cp = closest_point(s, p)?;
    let n = if cp.normal.dot(toward) < 0.0 {
        -cp.normal
    } else {
        cp.normal
    };
    Some((n, n.dot(&cp.point.coords)))
}

/// One pass; returns the number of ambiguous pixels decided by a decision surface.
pub(crate) fn consistency_pass(
    ctx: &Ctx,
    labels: &mut [u32],
    models: &[SurfaceModel],
    alive: &[bool],
) -> usize {
    let (w, h) = (ctx.w, ctx.h);
    let old = labels.to_vec();
    let results: Vec<(u32, bool)> = (0..w * h)
        .into_par_iter()
        .with_min_len(w.max(1))
        .map(|i| {
            let own = old[i];
            if !ctx.valid[i] {
                return (own, false);
            }
            let (r, c) = (i / w, i % w);
            let mut cand = [0u32; MAX_CANDIDATES];
            let mut n = 0;
            let mut push = |l: u32| {
                if l != 0 && n < MAX_CANDIDATES && alive[l as usize - 1] && !cand[..n].contains(&l)
                {
                    cand[n] = l;
                    n += 1;
                }
            };
            push(own);
            for j in super::neighbours(ctx.nbrs, i) {
                push(old[j]);
            }
            let mut compat: Vec<(u32, f64)> = cand[..n]
                .iter()
                .filter_map(|&l| evaluate(ctx, i, &models[l as usize - 1]).map(|(d, _)| (l, d)))
                .collect();
            match compat.len() {
                0 => (own, false),
                1 => (compat[0].0, false),
                _ => {
                    compat.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
                    let (la, lb) = (compat[0].0, compat[1].0);
                    let p = ctx.points[i];
                    let toward = toward(ctx, i, &models[la as usize - 1]);
                    let (Some((na, da)), Some((nb, db))) = (
                        tangent_plane(&models[la as usize - 1], &p, &toward),
                        tangent_plane(&models[lb as usize - 1], &p, &toward),
                    ) else {
                        return (la, true);
                    };
                    let f = |x: &Point3<f64>| (na - nb).dot(&x.coords) - (da - db);
                    let (mut sa, mut sb) = (0.0, 0.0);
                    let mut add = |j: usize| {
                        if j == i || !ctx.valid[j] {
                            return;
                        }
                        if old[j] == la {
                            sa += f(&ctx.points[j]);
                        } else if old[j] == lb {
                            sb += f(&ctx.points[j]);
                        }
                    };
                    match ctx.nbrs {
                        Adjacency::Grid(_) => {
                            for rr in r.saturating_sub(2)..=(r + 2).min(h - 1) {
                                for cc in c.saturating_sub(2)..=(c + 2).min(w - 1) {
                                    add(rr * w + cc);
                                }
                            }
                        }
                        // The k-NN neighbours are the cloud's window.
                        Adjacency::Graph { .. } => {
                            for j in super::neighbours(ctx.nbrs, i) {
                                add(j);
                            }
                        }
                    }
                    if sa * sb < 0.0 {
                        let fp = f(&p);
                        (if fp * sa >= 0.0 { la } else { lb }, true)
                    } else {
                        (la, true)
                    }
                }
            }
        })
        .collect();
    let mut amb = 0;
    for (i, (l, a)) in results.into_iter().enumerate() {
        labels[i] = l;
        amb += a as usize;
    }
    amb
}
