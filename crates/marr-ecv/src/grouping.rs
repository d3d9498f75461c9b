//! Grouping helpers shared by the surfling and surface stages: transitive closure of links
//! (union-find, §4.2.1 step S2) and k-means on image positions (step S3).
//!
//! Written by hand: union-find with path halving and union by size, and Lloyd's k-means with
//! k-means++ seeding from a seeded `ChaCha8Rng` (a dozen lines each; deterministic).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Disjoint sets over `0..n`.
#[derive(Debug, Clone)]
pub struct UnionFind {
    parent: Vec<usize>,
    size: Vec<usize>,
}

impl UnionFind {
    /// `n` singleton sets.
    pub fn new(n: usize) -> Self {
        Self {
            parent: (0..n).collect(),
            size: vec![1; n],
        }
    }

    /// The representative of `i`'s set.
    pub fn find(&mut self, mut i: usize) -> usize {
        while self.parent[i] != i {
            self.parent[i] = self.parent[self.parent[i]];
            i = self.parent[i];
        }
        i
    }

    /// Joins the sets of `a` and `b`.
    pub fn union(&mut self, a: usize, b: usize) {
        let (mut ra, mut rb) = (self.find(a), self.find(b));
        if ra == rb {
            return;
        }
        if self.size[ra] < self.size[rb] {
            std::mem::swap(&mut ra, &mut rb);
        }
        self.parent[rb] = ra;
        self.size[ra] += self.size[rb];
    }

    /// The sets, each sorted, ordered by their smallest member (deterministic).
    pub fn sets(&mut self) -> Vec<Vec<usize>> {
        let n = self.parent.len();
        let mut index_of_root = vec![usize::MAX; n];
        let mut sets: Vec<Vec<usize>> = Vec::new();
        for i in 0..n {
            let r = self.find(i);
            if index_of_root[r] == usize::MAX {
                index_of_root[r] = sets.len();
                sets.push(Vec::new());
            }
            sets[index_of_root[r]].push(i);
        }
        sets
    }
}

/// Lloyd's k-means of 2D points into `k` clusters (k-means++ seeding, at most `iterations`
/// assignment rounds). Returns the cluster of each point; empty clusters are dropped and the
/// labels renumbered `0..` in order of first appearance.
pub fn kmeans_2d(points: &[[f64; 2]], k: usize, iterations: usize, seed: u64) -> Vec<usize> {
    let n = points.len();
    if n == 0 {
        return Vec::new();
    }
    let k = k.clamp(1, n);
    let d2 = |a: &[f64; 2], b: &[f64; 2]| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut centers: Vec<[f64; 2]> = vec![points[rng.random_range(0..n)]];
    let mut nearest: Vec<f64> = points.iter().map(|p| d2(p, &centers[0])).collect();
    while centers.len() < k {
        let total: f64 = nearest.iter().sum();
        let next = if total > 0.0 {
            let mut t = rng.random::<f64>() * total;
            let mut pick = n - 1;
            for (i, w) in nearest.iter().enumerate() {
                if t < *w {
                    pick = i;
                    break;
                }
                t -= w;
            }
            pick
        } else {
            break;
        };
        centers.push(points[next]);
        for (i, p) in points.iter().enumerate() {
            nearest[i] = nearest[i].min(d2(p, &points[next]));
        }
    }
    let mut label = vec![0usize; n];
    for round in 0..iterations.max(1) {
        let mut changed = false;
        for (i, p) in points.iter().enumerate() {
            let mut best = (f64::INFINITY, 0);
            for (c, q) in centers.iter().enumerate() {
                let d = d2(p, q);
                if d < best.0 {
                    best = (d, c);
                }
            }
            if label[i] != best.1 || round == 0 {
                changed |= label[i] != best.1;
                label[i] = best.1;
            }
        }
        if round > 0 && !changed {
            break;
        }
        let mut sum = vec![[0.0f64; 3]; centers.len()];
        for (i, p) in points.iter().enumerate() {
            let s = &mut sum[label[i]];
            s[0] += p[0];
            s[1] += p[1];
            s[2] += 1.0;
        }
        for (c, s) in centers.iter_mut().zip(&sum) {
            if s[2] > 0.0 {
                *c = [s[0] / s[2], s[1] / s[2]];
            }
        }
    }
    let mut renumber = vec![usize::MAX; centers.len()];
    let mut next = 0;
    for l in label.iter_mut() {
        if renumber[*l] == usize::MAX {
            renumber[*l] = next;
            next += 1;
        }
        *l = renumber[*l];
    }
    label
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn union_find_groups_transitively() {
        let mut u = UnionFind::new(6);
        u.union(0, 2);
        u.union(2, 4);
        u.union(1, 5);
        assert_eq!(u.sets(), vec![vec![0, 2, 4], vec![1, 5], vec![3]]);
    }

    #[test]
    fn kmeans_separates_two_blobs_and_is_deterministic() {
        let mut pts = Vec::new();
        for i in 0..10 {
            pts.push([i as f64 * 0.1, 0.0]);
            pts.push([100.0 + i as f64 * 0.1, 5.0]);
        }
        let a = kmeans_2d(&pts, 2, 20, 7);
        assert_eq!(a, kmeans_2d(&pts, 2, 20, 7));
        for i in 0..10 {
            assert_eq!(a[2 * i], a[0]);
            assert_eq!(a[2 * i + 1], a[1]);
        }
        assert_ne!(a[0], a[1]);
    }
}
