//! Local contextual descriptors of ECV entities (seed 004 §5.3.1) and their matching.
//!
//! For every entity (a texlet or a surfling; anything with a position, a normal and maybe a
//! colour: [`SurfaceElement`]) the descriptor summarises the pairs of entities in its local
//! neighbourhood, as the paper's §5.3.1 does:
//! - **appearance**: per RGB channel, a 16-bin histogram of the colour differences of every
//!   pair of neighbours ("simple RGB differences", 0-255 scale, binned over
//!   [`DescriptorParams::color_range`]);
//! - **shape**: 16-bin histograms of three angles of every pair (i, j): between the two
//!   normals, between the first normal and the line l_ij joining them, between the second
//!   normal and l_ij.
//!
//! Choices the paper leaves open, and what marr does:
//! - The neighbourhood is the entity with its [`DescriptorParams::neighbours`] nearest
//!   entities in 3D (default 32; the paper: "a local neighbourhood"): k nearest rather than a
//!   radius keeps the descriptor's support the same number of entities at any depth.
//! - A pair's order (which is "first") is fixed by the distance to the described entity, the
//!   nearer first, so the two line angles and the signed colour differences keep their
//!   meaning from view to view (with an arbitrary order they would mix).
//! - Values are binned linearly between the two nearest bin centres (soft binning), each
//!   histogram normalised to sum 1, and the appearance part weighted by
//!   [`DescriptorParams::appearance_weight`]; entities without colour get an all-zero
//!   appearance part, so depth-only frames match on shape alone.
//! - Matches are mutual nearest neighbours in Euclidean distance that also pass Lowe's ratio
//!   test ([`DescriptorParams::ratio`]).
//!
//! Written by hand: no crate computes ECV descriptors.

use crate::relations::SurfaceElement;
use marr_geom::neighbors::KdIndex;
use marr_geom::{Point3, Vector3};
use rayon::prelude::*;
use serde::Serialize;

/// Bins per histogram (the paper: 16).
pub const BINS: usize = 16;

/// Histograms per descriptor: three colour channels, three angles.
pub const HISTOGRAMS: usize = 6;

/// Length of a descriptor.
pub const DESCRIPTOR_LEN: usize = BINS * HISTOGRAMS;

/// One descriptor: the six normalised histograms, colour (R, G, B) first, then the three
/// angles.
pub type Descriptor = [f32; DESCRIPTOR_LEN];

/// Parameters of [`describe`] and [`match_descriptors`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DescriptorParams {
    /// Nearest entities making up the neighbourhood of each (default 32). Measured on a
    /// simulated room whose back wall the range noise speckled (a checker boundary at the
    /// wall's depth), two views 320 mm / 11 degrees apart: 16 gave 19 agreeing matches of
    /// 872 and a pose 16 degrees off, 32 gave 39 of 802 and 2.8 mm, 48 no better at twice the
    /// time; on the Redwood frames 16 and 32 give the same errors.
    pub neighbours: usize,
    /// Colour differences are binned over `[-color_range, color_range]` (0-255 scale; larger
    /// differences go to the end bins; default 96).
    pub color_range: f64,
    /// Weight of the appearance histograms against the shape ones (default 1).
    pub appearance_weight: f32,
    /// Lowe's ratio: a match's distance must be under this fraction of the second nearest
    /// (default 0.95; 1 disables the test).
    pub ratio: f32,
}

impl Default for DescriptorParams {
    fn default() -> Self {
        Self {
            neighbours: 32,
            color_range: 96.0,
            appearance_weight: 1.0,
            ratio: 0.95,
        }
    }
}

/// Adds `w` of `value` (binned over `lo..hi`) to `hist` by linear interpolation between the
/// two nearest bin centres.
fn soft_bin(hist: &mut [f32], value: f64, lo: f64, hi: f64, w: f32) {
    let n = hist.len();
    let x = ((value - lo) / (hi - lo) * n as f64 - 0.5).clamp(0.0, (n - 1) as f64);
    let b = x.floor() as usize;
    let f = (x - b as f64) as f32;
    hist[b] += w * (1.0 - f);
    if b + 1 < n {
        hist[b + 1] += w * f;
    }
}

fn angle(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.dot(b).clamp(-1.0, 1.0).acos()
}

/// The descriptor of every entity of `elements` (module docs); `None` where fewer than 3
/// entities are finite (no pairs to summarise).
pub fn describe<T: SurfaceElement + Sync>(
    elements: &[T],
    params: &DescriptorParams,
) -> Vec<Option<Descriptor>> {
    let pos: Vec<Point3<f64>> = elements.iter().map(|e| e.position()).collect();
    let Ok(index) = KdIndex::build(&pos) else {
        return vec![None; elements.len()];
    };
    let k = (params.neighbours + 1).min(index.len());
    if k < 3 {
        return vec![None; elements.len()];
    }
    elements
        .par_iter()
        .map_init(Vec::new, |nb, e| {
            let p = e.position();
            if !p.coords.iter().all(|v| v.is_finite()) {
                return None;
            }
            index.knn_into(&p, k, nb);
            nb.sort_by(|a, b| a.dist_sq.total_cmp(&b.dist_sq).then(a.index.cmp(&b.index)));
            let ids: Vec<usize> = nb.iter().map(|n| n.index).collect();
            let mut d = [0f32; DESCRIPTOR_LEN];
            let mut pairs = 0usize;
            let mut colored = 0usize;
            for a in 0..ids.len() {
                let ea = &elements[ids[a]];
                let (pa, na) = (ea.position(), ea.normal());
                for &jb in &ids[a + 1..] {
                    // `ids` is sorted by distance to the described entity: a is the nearer.
                    let eb = &elements[jb];
                    let (pb, nb_) = (eb.position(), eb.normal());
                    let Some(l) = (pb - pa).try_normalize(1e-12) else {
                        continue;
                    };
                    pairs += 1;
                    let hist = |h: usize| h * BINS..(h + 1) * BINS;
                    soft_bin(
                        &mut d[hist(3)],
                        angle(&na, &nb_),
                        0.0,
                        std::f64::consts::PI,
                        1.0,
                    );
                    soft_bin(
                        &mut d[hist(4)],
                        angle(&na, &l),
                        0.0,
                        std::f64::consts::PI,
                        1.0,
                    );
                    soft_bin(
                        &mut d[hist(5)],
                        angle(&nb_, &l),
                        0.0,
                        std::f64::consts::PI,
                        1.0,
                    );
                    if let (Some(ca), Some(cb)) = (ea.rgb(), eb.rgb()) {
                        colored += 1;
                        for ch in 0..3 {
                            let r = params.color_range;
                            soft_bin(&mut d[hist(ch)], cb[ch] - ca[ch], -r, r, 1.0);
                        }
                    }
                }
            }
            if pairs == 0 {
                return None;
            }
            for h in 0..HISTOGRAMS {
                let n = if h < 3 { colored } else { pairs };
                let w = if h < 3 { params.appearance_weight } else { 1.0 };
                if n > 0 {
                    for v in &mut d[h * BINS..(h + 1) * BINS] {
                        *v *= w / n as f32;
                    }
                }
            }
            Some(d)
        })
        .collect()
}

/// A descriptor match: indices into the two entity lists and the descriptor distance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DescriptorMatch {
    /// Index of the entity in the first list.
    pub a: usize,
    /// Index of the entity in the second list.
    pub b: usize,
    /// Euclidean distance between their descriptors.
    pub distance: f32,
}

/// Squared Euclidean distance, accumulated in 8 lanes (so the compiler can vectorise it:
/// a single running sum of floats would have to stay in order).
fn dist_sq(x: &Descriptor, y: &Descriptor) -> f32 {
    let mut acc = [0f32; 8];
    for (cx, cy) in x.chunks_exact(8).zip(y.chunks_exact(8)) {
        for l in 0..8 {
            let d = cx[l] - cy[l];
            acc[l] += d * d;
        }
    }
    acc.iter().sum()
}

/// Nearest and second nearest of `q` among `set` (index, squared distances).
fn nearest2(q: &Descriptor, set: &[(usize, Descriptor)]) -> Option<(usize, f32, f32)> {
    let mut best = (usize::MAX, f32::INFINITY, f32::INFINITY);
    for (j, d) in set {
        let s = dist_sq(q, d);
        if s < best.1 {
            best = (*j, s, best.1);
        } else if s < best.2 {
            best.2 = s;
        }
    }
    (best.0 != usize::MAX).then_some(best)
}

/// Mutual nearest-neighbour matches between two descriptor lists that pass the ratio test
/// (module docs), sorted by distance. Brute force over all pairs, in parallel: a few
/// thousand descriptors a side take tens of milliseconds.
pub fn match_descriptors(
    a: &[Option<Descriptor>],
    b: &[Option<Descriptor>],
    params: &DescriptorParams,
) -> Vec<DescriptorMatch> {
    let sa: Vec<(usize, Descriptor)> = a
        .iter()
        .enumerate()
        .filter_map(|(i, d)| d.map(|d| (i, d)))
        .collect();
    let sb: Vec<(usize, Descriptor)> = b
        .iter()
        .enumerate()
        .filter_map(|(i, d)| d.map(|d| (i, d)))
        .collect();
    let ratio_sq = params.ratio * params.ratio;
    let a_to_b: Vec<Option<(usize, f32, f32)>> =
        sa.par_iter().map(|(_, d)| nearest2(d, &sb)).collect();
    let b_to_a: Vec<Option<usize>> = sb
        .par_iter()
        .map(|(_, d)| nearest2(d, &sa).map(|n| n.0))
        .collect();
    let slot_b = |j: usize| sb.binary_search_by_key(&j, |x| x.0).ok();
    let mut out: Vec<DescriptorMatch> = sa
        .iter()
        .zip(&a_to_b)
        .filter_map(|(&(i, _), m)| {
            let (j, d1, d2) = (*m)?;
            let back = b_to_a[slot_b(j)?]?;
            (back == i && (d2.is_infinite() || d1 <= ratio_sq * d2)).then_some(DescriptorMatch {
                a: i,
                b: j,
                distance: d1.sqrt(),
            })
        })
        .collect();
    out.sort_by(|x, y| x.distance.total_cmp(&y.distance).then(x.a.cmp(&y.a)));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use marr_geom::{Isometry3, Translation3, UnitQuaternion};
    use nalgebra::Matrix6;

    #[derive(Clone)]
    struct El {
        p: Point3<f64>,
        n: Vector3<f64>,
        c: Option<[f64; 3]>,
    }

    impl SurfaceElement for El {
        fn position(&self) -> Point3<f64> {
            self.p
        }
        fn normal(&self) -> Vector3<f64> {
            self.n
        }
        fn rgb(&self) -> Option<[f64; 3]> {
            self.c
        }
        fn covariance(&self) -> Matrix6<f64> {
            Matrix6::identity()
        }
    }

    /// Elements on a bumpy, coloured surface patch, jittered off a grid (no ties among the
    /// nearest neighbours, which a rigid motion's rounding would break either way).
    fn patch() -> Vec<El> {
        let mut v = Vec::new();
        for i in 0..30 {
            for j in 0..30 {
                let (fi, fj) = (i as f64, j as f64);
                let x = 0.01 * fi + 0.003 * (fi * 7.1 + fj * 3.3).sin();
                let y = 0.01 * fj + 0.003 * (fi * 2.7 - fj * 5.9).cos();
                let z = 0.02 * (x * 20.0).sin() * (y * 15.0).cos();
                let dzdx = 0.02 * 20.0 * (x * 20.0).cos() * (y * 15.0).cos();
                let dzdy = -0.02 * 15.0 * (x * 20.0).sin() * (y * 15.0).sin();
                let n = Vector3::new(-dzdx, -dzdy, 1.0).normalize();
                let c = [
                    128.0 + 100.0 * (x * 9.0).sin(),
                    128.0 + 100.0 * (y * 7.0).cos(),
                    128.0 + 60.0 * ((x + y) * 5.0).sin(),
                ];
                v.push(El {
                    p: Point3::new(x, y, z),
                    n,
                    c: Some(c),
                });
            }
        }
        v
    }

    #[test]
    fn soft_binning_keeps_the_mass_and_splits_between_centres() {
        let mut h = [0f32; 4];
        soft_bin(&mut h, 0.5, 0.0, 1.0, 1.0); // between bins 1 and 2
        assert!(
            (h[1] - 0.5).abs() < 1e-6 && (h[2] - 0.5).abs() < 1e-6,
            "{h:?}"
        );
        let mut h = [0f32; 4];
        soft_bin(&mut h, 7.0, 0.0, 1.0, 1.0);
        assert_eq!(h, [0.0, 0.0, 0.0, 1.0], "beyond the range: the end bin");
    }

    #[test]
    fn descriptors_are_invariant_to_rigid_motion_and_match_their_own_entities() {
        let a = patch();
        let pose = Isometry3::from_parts(
            Translation3::new(0.3, -0.1, 0.8),
            UnitQuaternion::from_euler_angles(0.4, -0.3, 1.1),
        );
        let b: Vec<El> = a
            .iter()
            .map(|e| El {
                p: pose * e.p,
                n: pose.rotation * e.n,
                c: e.c,
            })
            .collect();
        let params = DescriptorParams::default();
        let (da, db) = (describe(&a, &params), describe(&b, &params));
        for (x, y) in da.iter().zip(&db) {
            let (x, y) = (x.unwrap(), y.unwrap());
            assert!(
                dist_sq(&x, &y) < 1e-8,
                "a rigid motion changed a descriptor"
            );
            for h in 0..HISTOGRAMS {
                let s: f32 = x[h * BINS..(h + 1) * BINS].iter().sum();
                assert!((s - 1.0).abs() < 1e-4, "histogram {h} sums to {s}");
            }
        }
        let m = match_descriptors(&da, &db, &params);
        let right = m.iter().filter(|m| m.a == m.b).count();
        assert!(m.len() > 300, "{} matches of 900", m.len());
        assert!(
            right as f64 > 0.95 * m.len() as f64,
            "{right} of {} matches right",
            m.len()
        );
    }

    #[test]
    fn too_few_entities_give_no_descriptor() {
        let a: Vec<El> = patch().into_iter().take(2).collect();
        assert!(describe(&a, &DescriptorParams::default())
            .iter()
            .all(Option::is_none));
        assert!(describe::<El>(&[], &DescriptorParams::default()).is_empty());
    }
}
