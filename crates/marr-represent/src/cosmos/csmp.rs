//! Constant-shape maximal patches (seed 001 §4.1.2): region merging of the pixels of a
//! view, starting with one patch per pixel and always merging the two adjacent patches
//! whose union has the least *shape diameter* (max - min of the shape index inside it),
//! until every remaining adjacent pair would exceed the limit (0.25).
//!
//! Implementation: a union-find over the pixels and a min-heap of the pixel adjacencies
//! keyed by the merged diameter of the two patches they join. Diameters only grow as
//! patches merge, so a popped key that is out of date is re-pushed with its current value
//! (a lazy heap): the merge order is exactly "least merged diameter first", and every
//! adjacency of two patches is witnessed by one of the original pixel pairs, so no patch
//! adjacency lists are needed. Pairs whose first key already exceeds the limit are never
//! pushed. Pixels across a depth discontinuity are not adjacent.

use super::{Adjacency, Patch, PLANAR_SHAPE_INDEX};
use marr_geom::{RangeImage, Vector3};
use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};

/// Union-find over pixels carrying each root's shape-index range and size.
struct Regions {
    parent: Vec<u32>,
    min: Vec<f64>,
    max: Vec<f64>,
    size: Vec<u32>,
}

impl Regions {
    fn find(&mut self, mut a: u32) -> u32 {
        while self.parent[a as usize] != a {
            let p = self.parent[a as usize];
            self.parent[a as usize] = self.parent[p as usize];
            a = p;
        }
        a
    }

    fn diameter(&self, a: u32, b: u32) -> f64 {
        let (a, b) = (a as usize, b as usize);
        self.max[a].max(self.max[b]) - self.min[a].min(self.min[b])
    }

    fn union(&mut self, a: u32, b: u32) -> u32 {
        let (big, small) = if self.size[a as usize] >= self.size[b as usize] {
            (a, b)
        } else {
            (b, a)
        };
        let (bi, si) = (big as usize, small as usize);
        self.parent[si] = big;
        self.size[bi] += self.size[si];
        self.min[bi] = self.min[bi].min(self.min[si]);
        self.max[bi] = self.max[bi].max(self.max[si]);
        big
    }
}

/// Orders `f64` keys in the heap (they are finite here).
#[derive(PartialEq)]
struct Key(f64);
impl Eq for Key {}
impl PartialOrd for Key {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Key {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
}

/// 4-neighbour pixel pairs `(i, i + 1)` and `(i, i + w)` between labelled pixels that do not
/// straddle a depth discontinuity (`|dz| > step_rel * z`).
pub(crate) fn pixel_edges<'a>(
    img: &'a RangeImage,
    si: &'a [f64],
    step_rel: f64,
) -> impl Iterator<Item = (usize, usize)> + 'a {
    let (w, h) = (img.width, img.height);
    (0..w * h).flat_map(move |i| {
        let ok = move |j: usize| {
            si[i].is_finite()
                && si[j].is_finite()
                && (img.points[j].z - img.points[i].z).abs() <= step_rel * img.points[i].z.abs()
        };
        let right = (i % w + 1 < w).then_some(i + 1).filter(|&j| ok(j));
        let down = (i / w + 1 < h).then_some(i + w).filter(|&j| ok(j));
        right.into_iter().chain(down).map(move |j| (i, j))
    })
}

/// Per-pixel patch labels (0 = none, 1.. by decreasing area) of the CSMPs of a view:
/// merging under `diameter` (module docs), then patches of fewer than `min_pixels` pixels
/// absorbed, smallest first, into the neighbour whose union has the least diameter.
pub fn merge_patches(
    img: &RangeImage,
    si: &[f64],
    area: &[f64],
    diameter: f64,
    min_pixels: usize,
    step_rel: f64,
) -> Vec<u32> {
    let n = si.len();
    let mut reg = Regions {
        parent: (0..n as u32).collect(),
        min: si.to_vec(),
        max: si.to_vec(),
        size: vec![1; n],
    };
    let edges: Vec<(usize, usize)> = pixel_edges(img, si, step_rel).collect();
    let mut heap: BinaryHeap<Reverse<(Key, u32, u32)>> = edges
        .iter()
        .filter_map(|&(a, b)| {
            let d = reg.diameter(a as u32, b as u32);
            (d <= diameter).then_some(Reverse((Key(d), a as u32, b as u32)))
        })
        .collect();
    while let Some(Reverse((Key(d), a, b))) = heap.pop() {
        let (ra, rb) = (reg.find(a), reg.find(b));
        if ra == rb {
            continue;
        }
        let now = reg.diameter(ra, rb);
        if now > d {
            if now <= diameter {
                heap.push(Reverse((Key(now), a, b)));
            }
            continue;
        }
        reg.union(ra, rb);
    }
    // Absorb small patches: repeatedly take the smallest patch under min_pixels and merge it
    // into the adjacent patch that widens its diameter least.
    loop {
        let mut roots: HashMap<u32, Vec<u32>> = HashMap::new();
        for &(a, b) in &edges {
            let (ra, rb) = (reg.find(a as u32), reg.find(b as u32));
            if ra != rb {
                roots.entry(ra).or_default().push(rb);
                roots.entry(rb).or_default().push(ra);
            }
        }
        let mut small: Vec<u32> = roots
            .keys()
            .copied()
            .filter(|&r| (reg.size[r as usize] as usize) < min_pixels)
            .collect();
        if small.is_empty() {
            break;
        }
        small.sort_by_key(|&r| (reg.size[r as usize], r));
        let mut merged_any = false;
        for r in small {
            let r = reg.find(r);
            if reg.size[r as usize] as usize >= min_pixels {
                continue;
            }
            let Some(nbrs) = roots.get(&r) else { continue };
            let roots_of: Vec<u32> = nbrs.iter().map(|&q| reg.find(q)).collect();
            let best = roots_of.into_iter().filter(|&q| q != r).min_by(|&p, &q| {
                reg.diameter(r, p)
                    .total_cmp(&reg.diameter(r, q))
                    .then(reg.size[q as usize].cmp(&reg.size[p as usize]))
                    .then(p.cmp(&q))
            });
            if let Some(q) = best {
                reg.union(r, q);
                merged_any = true;
            }
        }
        if !merged_any {
            break;
        }
    }
    // Label: patches with at least `min_pixels` pixels (isolated specks stay 0), by area.
    let mut patch_area: HashMap<u32, (f64, u32)> = HashMap::new();
    for i in 0..n {
        if si[i].is_finite() {
            let r = reg.find(i as u32);
            let e = patch_area.entry(r).or_insert((0.0, r));
            e.0 += area[i];
        }
    }
    let mut order: Vec<(f64, u32)> = patch_area
        .into_values()
        .filter(|&(_, r)| reg.size[r as usize] as usize >= min_pixels)
        .collect();
    order.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    let label_of: HashMap<u32, u32> = order
        .iter()
        .enumerate()
        .map(|(k, &(_, r))| (r, k as u32 + 1))
        .collect();
    (0..n)
        .map(|i| {
            if si[i].is_finite() {
                let r = reg.find(i as u32);
                label_of.get(&r).copied().unwrap_or(0)
            } else {
                0
            }
        })
        .collect()
}

/// The patches (support functions, Gauss-map points) and the connectivity list of a
/// labelling.
pub fn describe_patches(
    img: &RangeImage,
    labels: &[u32],
    si: &[f64],
    curvedness: &[f64],
    area: &[f64],
    normals: &[Vector3<f64>],
    step_rel: f64,
) -> (Vec<Patch>, Vec<Adjacency>) {
    let count = labels.iter().copied().max().unwrap_or(0) as usize;
    #[derive(Clone)]
    struct Acc {
        pixels: usize,
        area: f64,
        si: f64,
        si_min: f64,
        si_max: f64,
        cv: f64,
        n: Vector3<f64>,
        c: Vector3<f64>,
    }
    let mut acc = vec![
        Acc {
            pixels: 0,
            area: 0.0,
            si: 0.0,
            si_min: f64::INFINITY,
            si_max: f64::NEG_INFINITY,
            cv: 0.0,
            n: Vector3::zeros(),
            c: Vector3::zeros(),
        };
        count
    ];
    for i in 0..labels.len() {
        let l = labels[i] as usize;
        if l == 0 {
            continue;
        }
        let a = &mut acc[l - 1];
        let w = area[i];
        a.pixels += 1;
        a.area += w;
        a.si += w * si[i];
        a.si_min = a.si_min.min(si[i]);
        a.si_max = a.si_max.max(si[i]);
        if curvedness[i].is_finite() {
            a.cv += w * curvedness[i];
        }
        if normals[i].iter().all(|v| v.is_finite()) {
            a.n += normals[i] * w;
        }
        a.c += img.points[i].coords * w;
    }
    let patches = acc
        .iter()
        .enumerate()
        .map(|(k, a)| {
            let w = a.area.max(f64::MIN_POSITIVE);
            let planar = a.si_min >= PLANAR_SHAPE_INDEX - 1e-9;
            Patch {
                id: k as u32 + 1,
                pixels: a.pixels,
                area_m2: a.area,
                shape_index: if planar { PLANAR_SHAPE_INDEX } else { a.si / w },
                shape_index_range: [a.si_min, a.si_max],
                curvedness: a.cv / w,
                normal: a.n.try_normalize(1e-300).unwrap_or(Vector3::z()).into(),
                centroid: (a.c / w).into(),
            }
        })
        .collect();
    let mut adj: HashMap<(u32, u32), usize> = HashMap::new();
    for (i, j) in pixel_edges(img, si, step_rel) {
        let (a, b) = (labels[i], labels[j]);
        if a != 0 && b != 0 && a != b {
            *adj.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    let mut adjacency: Vec<Adjacency> = adj
        .into_iter()
        .map(|((a, b), boundary_px)| Adjacency { a, b, boundary_px })
        .collect();
    adjacency.sort_by_key(|e| (e.a, e.b));
    (patches, adjacency)
}

#[cfg(test)]
mod tests {
    use super::*;
    use marr_geom::{Point3, SensorModel};

    fn grid(si: &[f64], w: usize) -> RangeImage {
        let h = si.len() / w;
        let mut img = RangeImage::new(
            w,
            h,
            SensorModel::Orthographic {
                x0: 0.0,
                y0: 0.0,
                dx: 0.001,
                dy: 0.001,
            },
        );
        for i in 0..w * h {
            img.points[i] = Point3::new((i % w) as f64 * 0.001, (i / w) as f64 * 0.001, 1.0);
            img.valid[i] = true;
        }
        img
    }

    #[test]
    fn ramp_splits_into_patches_of_at_most_the_diameter() {
        // Shape index rising linearly from 0 to 1 across 100 columns.
        let w = 100;
        let si: Vec<f64> = (0..w * 10)
            .map(|i| (i % w) as f64 / (w - 1) as f64)
            .collect();
        let img = grid(&si, w);
        let labels = merge_patches(&img, &si, &vec![1.0; si.len()], 0.25, 1, 0.02);
        let count = *labels.iter().max().unwrap();
        assert!(
            (4..=7).contains(&count),
            "a 0..1 ramp at diameter 0.25 gives 4-7 patches, got {count}"
        );
        let mut range = vec![(f64::INFINITY, f64::NEG_INFINITY); count as usize + 1];
        for i in 0..si.len() {
            let r = &mut range[labels[i] as usize];
            r.0 = r.0.min(si[i]);
            r.1 = r.1.max(si[i]);
        }
        for l in 1..=count as usize {
            assert!(
                range[l].1 - range[l].0 <= 0.25 + 1e-12,
                "patch {l}: {:?}",
                range[l]
            );
        }
        // Maximal: no two patches that touch could merge under the limit.
        for (a, b) in pixel_edges(&img, &si, 0.02) {
            let (la, lb) = (labels[a] as usize, labels[b] as usize);
            if la != lb {
                let d = range[la].1.max(range[lb].1) - range[la].0.min(range[lb].0);
                assert!(d > 0.25, "patches {la} and {lb} touch and merge to {d}");
            }
        }
    }

    #[test]
    fn planar_and_curved_never_merge_and_specks_are_absorbed() {
        let w = 40;
        let mut si: Vec<f64> = (0..w * 40)
            .map(|i| if i % w < 20 { PLANAR_SHAPE_INDEX } else { 0.75 })
            .collect();
        si[10 * w + 30] = 0.1; // a one-pixel speck in the curved half
        let img = grid(&si, w);
        let labels = merge_patches(&img, &si, &vec![1.0; si.len()], 0.25, 5, 0.02);
        assert_eq!(*labels.iter().max().unwrap(), 2);
        assert_ne!(labels[0], labels[30]);
        assert_eq!(
            labels[10 * w + 30],
            labels[10 * w + 31],
            "the speck joins its patch"
        );
        let normals = vec![Vector3::z(); si.len()];
        let cv = vec![1.0; si.len()];
        let (patches, adj) = describe_patches(
            &img,
            &labels,
            &si,
            &cv,
            &vec![1.0; si.len()],
            &normals,
            0.02,
        );
        assert_eq!(patches.len(), 2);
        assert_eq!(adj.len(), 1);
        assert_eq!(
            adj[0].boundary_px, 40,
            "one pixel edge per row across the seam"
        );
    }
}
