//! Exact nearest-neighbour matching of FPFH descriptors in 33-D through a matrix product.
//!
//! `|a - b|^2 = |a|^2 + |b|^2 - 2 a·b`, so for a fixed source row `a` the nearest target is
//! the one minimising `s_j = |b_j|^2 - 2 a·b_j`, and all the dot products of a block of
//! source rows with every target are one `f32` matrix product (nalgebra's GEMM, which goes
//! to `matrixmultiply` with its run-time AVX2/FMA kernels). Rounding in `f32` can reorder
//! near ties, so the product only *nominates*: every target whose approximate score is
//! within a proven error bound ([`tolerance`]) of the approximate minimum is re-scored
//! exactly in `f64` from the original descriptors, and the exact minimum wins (ties to the
//! lower index). The answer is therefore the exact `f64` nearest neighbour, independent of
//! the GEMM kernel, the CPU and the thread count. The same product gives the nearest source
//! of every target (for the mutual filter) by a column-wise pass over the same block.
//!
//! Measured on the bunny pair (3,333 x 3,477 descriptors, both directions, 2 cores): see
//! `benches/global.rs`; the previous exhaustive `f32` loop took 160-230 ms.

use marr_features::descriptors::FPFH_BINS;
use nalgebra::DMatrix;
use rayon::prelude::*;

/// Source rows per GEMM block (a block's scores are `targets x ROWS` f32 values).
const ROWS: usize = 128;
/// A block's result: nearest target of each row, the block's exact best source per target
/// `(target, source, approximate score, exact squared distance)`, the block's column minima.
type BlockOut = (Vec<u32>, Vec<(u32, u32, f32, f64)>, Vec<f32>);

/// Blocks evaluated in parallel before their column candidates are merged (bounds memory).
const WAVE: usize = 16;

/// Exact squared distance in `f64`.
#[inline]
fn exact(a: &[f64; FPFH_BINS], b: &[f64; FPFH_BINS]) -> f64 {
    let mut s = 0.0;
    for k in 0..FPFH_BINS {
        let d = a[k] - b[k];
        s += d * d;
    }
    s
}

/// Twice a bound on `|approximate score - exact score|` for a row of norm `na` against
/// targets of norm at most `nb_max` (both in descriptor units), with a safety factor of 2.
///
/// The score `fl(|b|^2) - 2 fl(a·b)` in `f32` errs by at most
/// `u (2 (K + 2) |a||b| + 2 |b|^2 + 2 |a||b|)` with `u = 2^-24`, `K = 33` terms of non-negative products (Higham, *Accuracy
/// and Stability*, §3.1) plus the conversions to `f32` and the final subtraction. Two
/// scores differ by at most twice that, so every target within it of the approximate
/// minimum is re-scored.
fn tolerance(na: f64, nb_max: f64) -> f32 {
    let u = f32::EPSILON as f64 * 0.5;
    let e = u * (2.0 * (FPFH_BINS as f64 + 3.0) * na * nb_max + 2.0 * nb_max * nb_max);
    (2.0 * 2.0 * e) as f32
}

/// Nearest target (by exact `f64` distance, ties to the lower index) of every source
/// descriptor, and, when `both`, the nearest source of every target. `None` when a value
/// is not finite (the caller then falls back to the plain loop).
pub(super) fn nearest_gemm(
    src: &[[f64; FPFH_BINS]],
    tgt: &[[f64; FPFH_BINS]],
    both: bool,
) -> Option<(Vec<u32>, Vec<u32>)> {
    let finite = |d: &[[f64; FPFH_BINS]]| d.iter().flatten().all(|v| v.is_finite());
    if src.is_empty() || tgt.is_empty() || !finite(src) || !finite(tgt) {
        return None;
    }
    let (n, m) = (src.len(), tgt.len());
    if n > u32::MAX as usize || m > u32::MAX as usize {
        return None;
    }
    let norm = |d: &[f64; FPFH_BINS]| d.iter().map(|v| v * v).sum::<f64>();
    let na: Vec<f64> = src.iter().map(norm).collect();
    let nb: Vec<f64> = tgt.iter().map(norm).collect();
    let na32: Vec<f32> = na.iter().map(|&v| v as f32).collect();
    let nb32: Vec<f32> = nb.iter().map(|&v| v as f32).collect();
    let na_max = na.iter().fold(0.0f64, |a, &b| a.max(b)).sqrt();
    let nb_max = nb.iter().fold(0.0f64, |a, &b| a.max(b)).sqrt();
    // Targets as rows (m x K), sources as columns (K x n): a block of source columns gives a
    // column-major m x rows product, one contiguous column of target scores per source.
    let b32 = DMatrix::<f32>::from_fn(m, FPFH_BINS, |j, k| tgt[j][k] as f32);
    let at32 = DMatrix::<f32>::from_fn(FPFH_BINS, n, |k, i| src[i][k] as f32);
    let col_tol: Vec<f32> = nb.iter().map(|&v| tolerance(v.sqrt(), na_max)).collect();

    let mut s_to_t = vec![0u32; n];
    let mut col_min = vec![f32::INFINITY; m];
    // Per target, the exact best (squared distance, source) among the sources nominated so
    // far. Nominations are re-scored as each wave is merged, so memory stays O(targets):
    // keeping them all for one pass at the end grew without bound when many descriptors
    // tie (two Redwood depth frames, 200,000 mostly planar FPFH each: 5.5 GB asked for).
    // A nomination that a later, lower column minimum would have filtered out cannot beat
    // the true minimum in exact distance, so re-scoring it early changes nothing.
    let mut col_best: Vec<(f64, u32)> = vec![(f64::INFINITY, u32::MAX); if both { m } else { 0 }];
    let blocks: Vec<usize> = (0..n).step_by(ROWS).collect();
    for wave in blocks.chunks(WAVE) {
        let out: Vec<BlockOut> = wave
            .par_iter()
            .map(|&r0| {
                let len = ROWS.min(n - r0);
                let prod = &b32 * at32.columns(r0, len);
                let mut rows = Vec::with_capacity(len);
                let mut cand = Vec::new();
                for r in 0..len {
                    let i = r0 + r;
                    let c = prod.column(r);
                    let c = c.as_slice();
                    let mut best = f32::INFINITY;
                    for (&dot, &b) in c.iter().zip(&nb32) {
                        best = best.min(b - 2.0 * dot);
                    }
                    let tol = tolerance(na[i].sqrt(), nb_max);
                    let lim = best + tol;
                    let (mut arg, mut d_best) = (0u32, f64::INFINITY);
                    for (j, (&dot, &b)) in c.iter().zip(&nb32).enumerate() {
                        if b - 2.0 * dot <= lim {
                            let d = exact(&src[i], &tgt[j]);
                            if d < d_best {
                                d_best = d;
                                arg = j as u32;
                            }
                        }
                    }
                    rows.push(arg);
                }
                let mut bmin = vec![f32::INFINITY; if both { m } else { 0 }];
                if both {
                    for r in 0..len {
                        let a = na32[r0 + r];
                        let c = prod.column(r);
                        for (mn, &dot) in bmin.iter_mut().zip(c.as_slice()) {
                            *mn = mn.min(a - 2.0 * dot);
                        }
                    }
                    // The block's exact best nomination per target: at most one candidate
                    // per target leaves the block, however many descriptors tie.
                    let mut best = vec![(f64::INFINITY, u32::MAX, f32::INFINITY); m];
                    for r in 0..len {
                        let a = na32[r0 + r];
                        let c = prod.column(r);
                        let i = (r0 + r) as u32;
                        for (j, (&dot, (&mn, &tol))) in c
                            .as_slice()
                            .iter()
                            .zip(bmin.iter().zip(&col_tol))
                            .enumerate()
                        {
                            let s = a - 2.0 * dot;
                            if s <= mn + tol {
                                let d = exact(&src[i as usize], &tgt[j]);
                                let b = &mut best[j];
                                if d < b.0 || (d == b.0 && i < b.1) {
                                    *b = (d, i, s);
                                }
                            }
                        }
                    }
                    cand.extend(
                        best.iter()
                            .enumerate()
                            .filter(|(_, b)| b.1 != u32::MAX)
                            .map(|(j, b)| (j as u32, b.1, b.2, b.0)),
                    );
                }
                (rows, cand, bmin)
            })
            .collect();
        for (&r0, (rows, cand, bmin)) in wave.iter().zip(out) {
            s_to_t[r0..r0 + rows.len()].copy_from_slice(&rows);
            for (g, b) in col_min.iter_mut().zip(bmin) {
                *g = g.min(b);
            }
            for (j, i, sc, d) in cand {
                let j = j as usize;
                if sc <= col_min[j] + col_tol[j] {
                    let best = &mut col_best[j];
                    // Ties to the lower source index.
                    if d < best.0 || (d == best.0 && i < best.1) {
                        *best = (d, i);
                    }
                }
            }
        }
    }
    let t_to_s = col_best
        .iter()
        .map(|&(_, i)| if i == u32::MAX { 0 } else { i })
        .collect();
    Some((s_to_t, t_to_s))
}

/// Exact `f64` brute force, the oracle of the tests.
#[cfg(test)]
pub(super) fn nearest_brute(data: &[[f64; FPFH_BINS]], queries: &[[f64; FPFH_BINS]]) -> Vec<u32> {
    queries
        .iter()
        .map(|q| {
            let (mut arg, mut best) = (0u32, f64::INFINITY);
            for (j, d) in data.iter().enumerate() {
                let e = exact(q, d);
                if e < best {
                    best = e;
                    arg = j as u32;
                }
            }
            arg
        })
        .collect()
}
