//! Complete-link hierarchical clustering of an object's views on their spectrum-moment
//! vectors (seed 001 §4.2.1: "views are clustered based on their pair-wise dissimilarities
//! ... the Euclidean distance between the view moment vectors ... using ... the
//! complete-link algorithm (Jain and Dubes 1988). The partition is obtained by splitting the
//! hierarchical grouping ... at ... 0.1").
//!
//! Cutting the complete-link dendrogram at `cut` yields the clusters formed by merging, in
//! order of increasing complete-link distance, every pair of clusters whose largest
//! pairwise distance is at most `cut`. Implemented with a dissimilarity matrix updated by
//! the Lance-Williams rule for complete link (`d(k, i ∪ j) = max(d(k, i), d(k, j))`) and a
//! nearest-neighbour scan per step: `O(n^2)` memory and `O(n^3)` worst-case time, a few
//! milliseconds for the paper's 320 views. Ties are broken by the lower index, so the result
//! is deterministic. Written by hand: no maintained crate does complete link on a cut.

/// The partition of [`complete_link`]: cluster index per item and the members of each
/// cluster (ascending), clusters ordered by their smallest member.
#[derive(Debug, Clone, PartialEq)]
pub struct Clustering {
    /// Cluster of each item.
    pub assignment: Vec<usize>,
    /// Items of each cluster.
    pub members: Vec<Vec<usize>>,
}

impl Clustering {
    /// The centroid (mean vector) of each cluster.
    pub fn centroids<const D: usize>(&self, items: &[[f64; D]]) -> Vec<[f64; D]> {
        self.members
            .iter()
            .map(|m| {
                let mut c = [0.0; D];
                for &i in m {
                    for d in 0..D {
                        c[d] += items[i][d];
                    }
                }
                c.iter_mut().for_each(|v| *v /= m.len().max(1) as f64);
                c
            })
            .collect()
    }
}

/// Euclidean distance of two vectors.
pub fn distance<const D: usize>(a: &[f64; D], b: &[f64; D]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// Complete-link clustering of `items` cut at dissimilarity `cut` (module docs).
pub fn complete_link<const D: usize>(items: &[[f64; D]], cut: f64) -> Clustering {
    complete_link_bounded(items, cut, usize::MAX)
}

/// Complete-link clustering of `items` cut at `cut` in which no cluster grows beyond
/// `max_size` items: the agglomeration of [`complete_link`], except that a merge whose
/// union would hold more than `max_size` items is never made (the closest pair of live
/// clusters whose union fits is merged instead). With `max_size = usize::MAX` it is
/// [`complete_link`]. Recognition uses it to split large view clusters into an index of
/// small ones ([`crate::recognizer::IndexParams::leaf_views`]).
pub fn complete_link_bounded<const D: usize>(
    items: &[[f64; D]],
    cut: f64,
    max_size: usize,
) -> Clustering {
    let n = items.len();
    let mut d = vec![0.0f64; n * n];
    for i in 0..n {
        for j in i + 1..n {
            let v = distance(&items[i], &items[j]);
            d[i * n + j] = v;
            d[j * n + i] = v;
        }
    }
    let mut alive: Vec<bool> = vec![true; n];
    let mut members: Vec<Vec<usize>> = (0..n).map(|i| vec![i]).collect();
    loop {
        // The closest pair of live clusters.
        let mut best: Option<(f64, usize, usize)> = None;
        for i in (0..n).filter(|&i| alive[i]) {
            for j in (i + 1..n).filter(|&j| alive[j]) {
                if members[i].len() + members[j].len() > max_size {
                    continue;
                }
                let v = d[i * n + j];
                if best.is_none_or(|(b, _, _)| v < b) {
                    best = Some((v, i, j));
                }
            }
        }
        let Some((v, i, j)) = best else { break };
        if v > cut {
            break;
        }
        // Merge j into i; complete link keeps the larger distance.
        alive[j] = false;
        let mj = std::mem::take(&mut members[j]);
        members[i].extend(mj);
        for k in (0..n).filter(|&k| alive[k] && k != i) {
            let m = d[i * n + k].max(d[j * n + k]);
            d[i * n + k] = m;
            d[k * n + i] = m;
        }
    }
    let mut clusters: Vec<Vec<usize>> = (0..n)
        .filter(|&i| alive[i])
        .map(|i| {
            let mut m = std::mem::take(&mut members[i]);
            m.sort_unstable();
            m
        })
        .collect();
    clusters.sort_by_key(|m| m[0]);
    let mut assignment = vec![0; n];
    for (c, m) in clusters.iter().enumerate() {
        for &i in m {
            assignment[i] = c;
        }
    }
    Clustering {
        assignment,
        members: clusters,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Brute force: agglomerate by recomputing the complete-link distance of every pair of
    /// clusters from the items at each step.
    fn brute(items: &[[f64; 2]], cut: f64, max_size: usize) -> Vec<Vec<usize>> {
        let mut cl: Vec<Vec<usize>> = (0..items.len()).map(|i| vec![i]).collect();
        loop {
            let mut best: Option<(f64, usize, usize)> = None;
            for a in 0..cl.len() {
                for b in a + 1..cl.len() {
                    if cl[a].len() + cl[b].len() > max_size {
                        continue;
                    }
                    let mut m: f64 = 0.0;
                    for &i in &cl[a] {
                        for &j in &cl[b] {
                            m = m.max(distance(&items[i], &items[j]));
                        }
                    }
                    if best.is_none_or(|(v, _, _)| m < v) {
                        best = Some((m, a, b));
                    }
                }
            }
            match best {
                Some((v, a, b)) if v <= cut => {
                    let mb = cl.remove(b);
                    cl[a].extend(mb);
                }
                _ => break,
            }
        }
        for c in &mut cl {
            c.sort_unstable();
        }
        cl.sort_by_key(|c| c[0]);
        cl
    }

    #[test]
    fn two_blobs_split_at_the_cut() {
        let items = [
            [0.0, 0.0],
            [0.03, 0.0],
            [0.0, 0.04],
            [1.0, 1.0],
            [1.02, 1.0],
        ];
        let c = complete_link(&items, 0.1);
        assert_eq!(c.members, vec![vec![0, 1, 2], vec![3, 4]]);
        assert_eq!(c.assignment, vec![0, 0, 0, 1, 1]);
        let cen = c.centroids(&items);
        assert!((cen[1][0] - 1.01).abs() < 1e-12);
    }

    #[test]
    fn chain_is_not_single_link() {
        // A chain with 0.06 steps: single link would join all; complete link at 0.1 cannot
        // put points 0.12 apart together.
        let items: Vec<[f64; 2]> = (0..6).map(|i| [i as f64 * 0.06, 0.0]).collect();
        let c = complete_link(&items, 0.1);
        for m in &c.members {
            let span = (m[m.len() - 1] - m[0]) as f64 * 0.06;
            assert!(span <= 0.1 + 1e-12, "cluster {m:?} spans {span}");
        }
        assert_eq!(c.members.len(), 3);
    }

    proptest! {
        #[test]
        fn matches_brute_force(pts in proptest::collection::vec((0.0f64..1.0, 0.0f64..1.0), 1..40), cut in 0.05f64..0.6) {
            let items: Vec<[f64; 2]> = pts.iter().map(|&(x, y)| [x, y]).collect();
            let fast = complete_link(&items, cut);
            prop_assert_eq!(fast.members, brute(&items, cut, usize::MAX));
        }

        #[test]
        fn bounded_matches_brute_force(pts in proptest::collection::vec((0.0f64..1.0, 0.0f64..1.0), 1..40), cut in 0.05f64..2.0, max_size in 1usize..12) {
            let items: Vec<[f64; 2]> = pts.iter().map(|&(x, y)| [x, y]).collect();
            let fast = complete_link_bounded(&items, cut, max_size);
            prop_assert!(fast.members.iter().all(|m| m.len() <= max_size));
            prop_assert_eq!(fast.members, brute(&items, cut, max_size));
        }
    }
}
