//! Patch-group graph matching of two COSMOS views (seed 001 §4.2.2).
//!
//! "Merge some patches into patch-groups (which along with their connectivity information
//! define a patch-group graph), construct a consistent correspondence between the two
//! patch-group graphs, and compare the resulting graphs, iteratively until they become
//! isomorphic ... maximizes a measure of goodness in terms of similarities in the shape
//! index, mean curvedness, area and the neighbors' attributes ... given the topological
//! constraints imposed by the surface connectivity information."
//!
//! The paper gives no formulas; this is the reconstruction used here:
//! - **Groups** start as the patches. A group's attributes are the area-weighted means of its
//!   patches' (shape index, curvedness, normal, centroid) and its summed area (as a fraction
//!   of the view's visible area); groups are adjacent when any of their patches are.
//! - **Node similarity** `s(g, h) = shape · curv · area` with `shape = exp(-(ΔS_I / 0.1)^2)`
//!   (1 for two planar groups, 0 for planar against curved), `curv` the same Gaussian on the
//!   log ratio of the curvednesses normalised by each view's extent (width 0.7; 1 for planar
//!   groups), `area = (min/max)^(1/2)` of the area fractions.
//! - **Goodness** of a pair adds the neighbours: `G(g, h) = s(g, h) (1/2 + 1/2 N(g, h))`
//!   where `N` is the mean, over `g`'s neighbours, of their best similarity among `h`'s
//!   neighbours.
//! - **Correspondence**: greedy one-to-one on decreasing `G`, accepting a pair only when it
//!   keeps the topology of the pairs already accepted (for at least half of the accepted
//!   pairs adjacent to either side, adjacency agrees on both sides).
//! - **Grouping**: every group left unmatched, in either graph, is merged into its adjacent
//!   group of most similar shape; the correspondence is rebuilt, until every group is
//!   matched or nothing merges (at most 8 rounds).
//! - The match's **goodness** is the area-weighted mean of `G` over the matched pairs, times
//!   the fraction of the two views' area that is matched: in `[0, 1]`.

use marr_geom::{Point3, Vector3};
use marr_represent::cosmos::{CosmosView, PLANAR_SHAPE_INDEX};
use std::collections::BTreeSet;

/// Parameters of [`match_views`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PatchMatchParams {
    /// Width of the shape-index similarity (default 0.1).
    pub shape_width: f64,
    /// Width of the log-curvedness similarity (default 0.7).
    pub curvedness_width: f64,
    /// Patches below this fraction of the visible area are left out (default 0.005).
    pub min_area_fraction: f64,
    /// Grouping rounds (default 8).
    pub max_rounds: usize,
}

impl Default for PatchMatchParams {
    fn default() -> Self {
        Self {
            shape_width: 0.1,
            curvedness_width: 0.7,
            min_area_fraction: 0.005,
            max_rounds: 8,
        }
    }
}

/// A patch group of one view.
#[derive(Debug, Clone, PartialEq)]
pub struct Group {
    /// Patch ids (1-based, as in [`CosmosView::patches`]).
    pub patches: Vec<u32>,
    /// Area fraction of the view's visible area.
    pub area: f64,
    /// Mean shape index (2.0 planar).
    pub shape_index: f64,
    /// Mean curvedness times the view's extent (dimensionless).
    pub curvedness: f64,
    /// Mean unit normal (sensor frame).
    pub normal: Vector3<f64>,
    /// Centroid (sensor frame, metres).
    pub centroid: Point3<f64>,
}

/// One matched pair of groups.
#[derive(Debug, Clone, PartialEq)]
pub struct MatchedPair {
    /// Group of the first (query) view.
    pub query: Group,
    /// Group of the second (model) view.
    pub model: Group,
    /// Goodness `G` of the pair.
    pub goodness: f64,
}

/// Result of [`match_views`].
#[derive(Debug, Clone, PartialEq)]
pub struct PatchMatch {
    /// Matched groups, best first.
    pub pairs: Vec<MatchedPair>,
    /// Overall goodness in `[0, 1]` (module docs).
    pub goodness: f64,
    /// Grouping rounds run.
    pub rounds: usize,
}

struct Graph {
    groups: Vec<Group>,
    adj: Vec<BTreeSet<usize>>,
}

fn build_graph(view: &CosmosView, min_area: f64) -> Graph {
    let total = view.visible_area_m2.max(f64::MIN_POSITIVE);
    let ext = view.extent_m.max(1e-12);
    let keep: Vec<usize> = (0..view.patches.len())
        .filter(|&k| view.patches[k].area_m2 / total >= min_area)
        .collect();
    let mut index = vec![usize::MAX; view.patches.len()];
    for (g, &k) in keep.iter().enumerate() {
        index[k] = g;
    }
    let groups = keep
        .iter()
        .map(|&k| {
            let p = &view.patches[k];
            Group {
                patches: vec![p.id],
                area: p.area_m2 / total,
                shape_index: p.shape_index,
                curvedness: p.curvedness * ext,
                normal: p.normal_vec(),
                centroid: p.centroid_point(),
            }
        })
        .collect();
    let mut adj = vec![BTreeSet::new(); keep.len()];
    for e in &view.adjacency {
        let (a, b) = (e.a as usize - 1, e.b as usize - 1);
        if a < index.len() && b < index.len() {
            let (ga, gb) = (index[a], index[b]);
            if ga != usize::MAX && gb != usize::MAX && ga != gb {
                adj[ga].insert(gb);
                adj[gb].insert(ga);
            }
        }
    }
    Graph { groups, adj }
}

fn planar(g: &Group) -> bool {
    g.shape_index >= PLANAR_SHAPE_INDEX - 1e-9
}

fn similarity(a: &Group, b: &Group, p: &PatchMatchParams) -> f64 {
    let (pa, pb) = (planar(a), planar(b));
    if pa != pb {
        return 0.0;
    }
    let (shape, curv) = if pa {
        (1.0, 1.0)
    } else {
        let ds = (a.shape_index - b.shape_index) / p.shape_width;
        let lr = ((a.curvedness + 1e-3) / (b.curvedness + 1e-3)).ln() / p.curvedness_width;
        ((-ds * ds).exp(), (-lr * lr).exp())
    };
    let area = (a.area.min(b.area) / a.area.max(b.area).max(f64::MIN_POSITIVE)).sqrt();
    shape * curv * area
}

/// Merges group `b` into group `a` (attributes area-weighted).
fn merge_into(g: &mut Graph, a: usize, b: usize) {
    let gb = g.groups[b].clone();
    let ga = &mut g.groups[a];
    let (wa, wb) = (ga.area, gb.area);
    let w = (wa + wb).max(f64::MIN_POSITIVE);
    // A planar group absorbing a curved one stays planar (and vice versa) by majority area.
    let pa = planar(ga);
    let pb = planar(&gb);
    ga.shape_index = match (pa, pb) {
        (true, true) => PLANAR_SHAPE_INDEX,
        (false, false) => (ga.shape_index * wa + gb.shape_index * wb) / w,
        (true, false) if wa >= wb => PLANAR_SHAPE_INDEX,
        (false, true) if wa >= wb => ga.shape_index,
        _ => gb.shape_index,
    };
    ga.curvedness = (ga.curvedness * wa + gb.curvedness * wb) / w;
    ga.normal = (ga.normal * wa + gb.normal * wb)
        .try_normalize(1e-300)
        .unwrap_or(ga.normal);
    ga.centroid = Point3::from((ga.centroid.coords * wa + gb.centroid.coords * wb) / w);
    ga.area = wa + wb;
    ga.patches.extend(gb.patches);
    let nb: Vec<usize> = g.adj[b].iter().copied().collect();
    for k in nb {
        g.adj[k].remove(&b);
        if k != a {
            g.adj[k].insert(a);
            g.adj[a].insert(k);
        }
    }
    g.adj[b].clear();
    g.adj[a].remove(&a);
    g.groups[b].area = 0.0; // dead
}

fn alive(g: &Graph) -> Vec<usize> {
    (0..g.groups.len())
        .filter(|&k| g.groups[k].area > 0.0)
        .collect()
}

/// One correspondence pass: greedy on goodness with the topology check.
fn correspond(q: &Graph, m: &Graph, p: &PatchMatchParams) -> Vec<(usize, usize, f64)> {
    let (qa, ma) = (alive(q), alive(m));
    let mut sim = vec![vec![0.0; m.groups.len()]; q.groups.len()];
    for &i in &qa {
        for &j in &ma {
            sim[i][j] = similarity(&q.groups[i], &m.groups[j], p);
        }
    }
    let mut cand = Vec::new();
    for &i in &qa {
        for &j in &ma {
            if sim[i][j] <= 1e-3 {
                continue;
            }
            let nq = &q.adj[i];
            let nbr = if nq.is_empty() {
                0.0
            } else {
                nq.iter()
                    .map(|&a| m.adj[j].iter().map(|&b| sim[a][b]).fold(0.0, f64::max))
                    .sum::<f64>()
                    / nq.len() as f64
            };
            cand.push((sim[i][j] * (0.5 + 0.5 * nbr), i, j));
        }
    }
    cand.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut used_q = vec![false; q.groups.len()];
    let mut used_m = vec![false; m.groups.len()];
    let mut out: Vec<(usize, usize, f64)> = Vec::new();
    for (gdn, i, j) in cand {
        if used_q[i] || used_m[j] {
            continue;
        }
        let (mut agree, mut relevant) = (0, 0);
        for &(a, b, _) in &out {
            let (qa, mb) = (q.adj[i].contains(&a), m.adj[j].contains(&b));
            if qa || mb {
                relevant += 1;
                if qa == mb {
                    agree += 1;
                }
            }
        }
        if relevant > 0 && 2 * agree < relevant {
            continue;
        }
        used_q[i] = true;
        used_m[j] = true;
        out.push((i, j, gdn));
    }
    out
}

/// Merges every unmatched group into its most similar adjacent group; returns whether any
/// merged.
fn group_unmatched(g: &mut Graph, matched: &[bool]) -> bool {
    let mut any = false;
    let mut order = alive(g);
    order.sort_by(|&a, &b| g.groups[a].area.total_cmp(&g.groups[b].area));
    for k in order {
        if matched.get(k).copied().unwrap_or(false) || g.groups[k].area <= 0.0 {
            continue;
        }
        let target = g.adj[k]
            .iter()
            .copied()
            .filter(|&n| g.groups[n].area > 0.0)
            .max_by(|&a, &b| {
                let sa = shape_closeness(&g.groups[k], &g.groups[a]);
                let sb = shape_closeness(&g.groups[k], &g.groups[b]);
                sa.total_cmp(&sb).then(b.cmp(&a))
            });
        if let Some(t) = target {
            merge_into(g, t, k);
            any = true;
        }
    }
    any
}

fn shape_closeness(a: &Group, b: &Group) -> f64 {
    match (planar(a), planar(b)) {
        (true, true) => 1.0,
        (false, false) => 1.0 - (a.shape_index - b.shape_index).abs(),
        _ => -1.0 + b.area,
    }
}

/// Matches the patch graphs of a query view and a model view (module docs).
pub fn match_views(
    query: &CosmosView,
    model: &CosmosView,
    params: &PatchMatchParams,
) -> PatchMatch {
    let mut q = build_graph(query, params.min_area_fraction);
    let mut m = build_graph(model, params.min_area_fraction);
    let mut pairs = correspond(&q, &m, params);
    let mut rounds = 0;
    while rounds < params.max_rounds {
        let mut mq = vec![false; q.groups.len()];
        let mut mm = vec![false; m.groups.len()];
        for &(i, j, _) in &pairs {
            mq[i] = true;
            mm[j] = true;
        }
        let unmatched = alive(&q).iter().any(|&k| !mq[k]) || alive(&m).iter().any(|&k| !mm[k]);
        if !unmatched {
            break;
        }
        rounds += 1;
        let a = group_unmatched(&mut q, &mq);
        let b = group_unmatched(&mut m, &mm);
        if !(a || b) {
            break;
        }
        pairs = correspond(&q, &m, params);
    }
    let (mut num, mut den) = (0.0, 0.0);
    for &(i, j, g) in &pairs {
        let w = 0.5 * (q.groups[i].area + m.groups[j].area);
        num += w * g;
        den += w;
    }
    let matched_area = den;
    let total_area = 0.5
        * (alive(&q).iter().map(|&k| q.groups[k].area).sum::<f64>()
            + alive(&m).iter().map(|&k| m.groups[k].area).sum::<f64>());
    let goodness = if den > 0.0 {
        num / den * (matched_area / total_area.max(f64::MIN_POSITIVE)).min(1.0)
    } else {
        0.0
    };
    let mut out: Vec<MatchedPair> = pairs
        .into_iter()
        .map(|(i, j, g)| MatchedPair {
            query: q.groups[i].clone(),
            model: m.groups[j].clone(),
            goodness: g,
        })
        .collect();
    out.sort_by(|a, b| b.goodness.total_cmp(&a.goodness));
    PatchMatch {
        pairs: out,
        goodness,
        rounds,
    }
}
