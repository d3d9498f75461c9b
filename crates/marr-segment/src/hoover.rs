//! The segmentation metrics of Hoover, Jean-Baptiste, Jiang, Flynn, Bunke, Goldgof, Bowyer,
//! Eggert, Fitzgibbon and Fisher, "An Experimental Comparison of Range Image Segmentation
//! Algorithms", IEEE PAMI 18(7), 1996, Section 3.
//!
//! **In:** a ground-truth label image and a machine-segmented label image of the same size
//! (row-major, `0` = unlabelled / invalid), a compare tolerance `T` with `0.5 < T <= 1`, and
//! optionally the plane normals of the regions. **Out:** [`HooverScores`]: every ground-truth
//! region `R_n` and every machine region `M_m` classified once, the five counts and the mean
//! angle error between adjacent correctly detected planes; [`OverlapTable::sweep`] gives the
//! curves over `T`.
//!
//! # Definitions (the paper's Section 3)
//! With `P_n = |R_n|`, `P_m = |M_m|` and the overlap table `O_mn = |M_m ∩ R_n|`:
//! 1. **Correct detection** of `R_n` by `M_m`: `O_mn >= T P_m` and `O_mn >= T P_n`.
//! 2. **Over-segmentation** of `R_n` into `M_x1 .. M_xk`, `k >= 2`: `O_xi,n >= T P_xi` for
//!    every `i` and `sum_i O_xi,n >= T P_n`.
//! 3. **Under-segmentation** of `R_x1 .. R_xk`, `k >= 2`, into `M_m`: `O_m,xi >= T P_xi` for
//!    every `i` and `sum_i O_m,xi >= T P_m`.
//! 4. **Missed**: a ground-truth region in none of the above.
//! 5. **Noise**: a machine region in none of the above.
//!
//! # Order and ties
//! As in the paper's procedure each region takes part in one classification at most, tested
//! in the order correct detection, over-segmentation, under-segmentation: first every
//! correct detection is recorded (for `T > 0.5` each region has at most one partner, so this
//! is a matching and no tie can arise); then every ground-truth region not yet classified is
//! tested for over-segmentation with the machine regions not yet classified; then every
//! machine region not yet classified is tested for under-segmentation with the ground-truth
//! regions not yet classified. Regions are visited in ascending label order. For `T > 0.5`
//! the candidate sets of different regions are disjoint (a region more than half inside one
//! region is not more than half inside another), so the order only decides the cases the
//! paper's order decides: a pair that is a correct detection is never also reported as part
//! of an over- or under-segmentation (a correct detection `(M_m, R_n)` plus a small machine
//! region inside `R_n` also satisfies the over-segmentation inequalities).
//!
//! # Which pixels count
//! A pixel counts when its ground-truth label is non-zero and its ground-truth region has at
//! least [`HooverParams::min_gt_region_px`] pixels. `P_n`, `P_m` and `O_mn` are all counted
//! over these pixels: machine labels on pixels without ground truth (shadows, background,
//! too-small ground-truth regions) are not held against the segmenter, and a machine region
//! with no counted pixel is not a region of the comparison. A machine region with more of
//! its pixels on excluded (too small) ground-truth regions than on the compared ones is the
//! segmenter's version of an excluded region and is excluded too (listed in
//! [`HooverScores::excluded_seg`]); without it, a machine region that segments a small
//! ground-truth region well but spills a few pixels into a neighbour would count as noise.
//! Ground-truth pixels the segmenter left unlabelled (machine label 0) count in `P_n` only.
//!
//! # Angle error
//! For every pair of ground-truth regions that are 4-adjacent in the ground-truth image,
//! are both correctly detected, and are both planes in [`PlaneNormals`] (ground truth and
//! machine side), the error is `|angle(n_a, n_b) - angle(m_a, m_b)|` between the angle of
//! the two ground-truth normals and the angle of the two machine normals (degrees). Normals
//! must be oriented consistently (toward the sensor; [`orient_toward_sensor`],
//! [`plane_normals_from_range`], [`plane_normals_from_points`] and
//! [`plane_normals_from_partition`] do it). The mean and
//! standard deviation over the pairs are reported, as in the paper's tables.
//!
//! Written by hand: the metric is a few loops over a sparse overlap table; no crate
//! implements it (OTB's `HooverInstanceFilter` is C++ and lets a region be both correctly
//! detected and over-segmented, unlike the paper).

use crate::fit::{fit_plane, SurfaceModel};
use crate::partition::Partition;
use crate::SegmentError;
use marr_geom::{RangeImage, SensorModel};
use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};

/// The smallest tolerance of the paper's sweep.
pub const SWEEP_MIN_TOLERANCE: f64 = 0.51;
/// The largest tolerance of the paper's sweep.
pub const SWEEP_MAX_TOLERANCE: f64 = 0.95;

/// Parameters of the comparison.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HooverParams {
    /// Compare tolerance `T`, `0.5 < T <= 1`. Hoover et al. tabulate `T = 0.8`.
    pub tolerance: f64,
    /// Ground-truth regions with fewer pixels are excluded from the comparison (module docs).
    /// `1` keeps every region (the paper's definition).
    pub min_gt_region_px: usize,
}

impl Default for HooverParams {
    /// `T = 0.8` (the paper's tables), every ground-truth region kept.
    fn default() -> Self {
        Self {
            tolerance: 0.8,
            min_gt_region_px: 1,
        }
    }
}

/// Checks `0.5 < t <= 1`.
fn validate_tolerance(t: f64) -> Result<(), SegmentError> {
    if !(t > 0.5 && t <= 1.0) {
        return Err(SegmentError::InvalidParameter {
            name: "tolerance",
            reason: format!("compare tolerance must be in (0.5, 1], got {t}"),
        });
    }
    Ok(())
}

impl HooverParams {
    /// Checks every field.
    ///
    /// # Errors
    /// [`SegmentError::InvalidParameter`] for a tolerance outside `(0.5, 1]`.
    pub fn validate(&self) -> Result<(), SegmentError> {
        validate_tolerance(self.tolerance)
    }
}

/// What happened to a ground-truth region.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "class", rename_all = "snake_case")]
pub enum GtClass {
    /// Correctly detected by machine region `seg`.
    Correct {
        /// The machine region.
        seg: u32,
    },
    /// Over-segmented into the machine regions `segs` (ascending, at least two).
    Over {
        /// The machine regions.
        segs: Vec<u32>,
    },
    /// Merged with other ground-truth regions into machine region `seg`.
    Under {
        /// The machine region.
        seg: u32,
    },
    /// In no classification.
    Missed,
}

/// What happened to a machine region.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "class", rename_all = "snake_case")]
pub enum SegClass {
    /// Correct detection of ground-truth region `gt`.
    Correct {
        /// The ground-truth region.
        gt: u32,
    },
    /// One of the pieces of the over-segmented ground-truth region `gt`.
    Over {
        /// The ground-truth region.
        gt: u32,
    },
    /// Covers the ground-truth regions `gts` (ascending, at least two).
    Under {
        /// The ground-truth regions.
        gts: Vec<u32>,
    },
    /// In no classification.
    Noise,
}

/// Classification of one ground-truth region.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct GtRegionClass {
    /// Ground-truth label.
    pub label: u32,
    /// Counted pixels `P_n`.
    pub pixels: usize,
    /// The classification.
    #[serde(flatten)]
    pub class: GtClass,
}

/// Classification of one machine region.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SegRegionClass {
    /// Machine label.
    pub label: u32,
    /// Counted pixels `P_m`.
    pub pixels: usize,
    /// The classification.
    #[serde(flatten)]
    pub class: SegClass,
}

/// One pair of adjacent, correctly detected planes and its angle error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AnglePair {
    /// The two ground-truth labels (ascending).
    pub gt: (u32, u32),
    /// The machine regions that detect them (same order).
    pub seg: (u32, u32),
    /// Angle between the ground-truth normals (degrees).
    pub gt_angle_deg: f64,
    /// Angle between the machine normals (degrees).
    pub seg_angle_deg: f64,
    /// `|gt_angle_deg - seg_angle_deg|`.
    pub error_deg: f64,
}

/// The Hoover et al. scores at one tolerance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HooverScores {
    /// Compare tolerance `T`.
    pub tolerance: f64,
    /// Ground-truth regions in the comparison (after the minimum size).
    pub gt_regions: usize,
    /// Machine regions in the comparison (with at least one counted pixel).
    pub seg_regions: usize,
    /// Correct detections.
    pub correct: usize,
    /// Over-segmentation instances (ground-truth regions split).
    pub over: usize,
    /// Under-segmentation instances (machine regions covering several ground-truth regions).
    pub under: usize,
    /// Missed ground-truth regions.
    pub missed: usize,
    /// Noise machine regions.
    pub noise: usize,
    /// Mean angle error over [`Self::angle_pairs`] (degrees; `None` without pairs).
    pub angle_error_mean_deg: Option<f64>,
    /// Standard deviation of the angle errors (degrees; `None` without pairs).
    pub angle_error_std_deg: Option<f64>,
    /// The pairs the angle error is taken over.
    pub angle_pairs: Vec<AnglePair>,
    /// Ground-truth regions below the minimum size, left out (ascending).
    pub excluded_gt: Vec<u32>,
    /// Machine regions lying mostly on excluded ground-truth regions, left out (ascending).
    pub excluded_seg: Vec<u32>,
    /// Every ground-truth region in the comparison (ascending label).
    pub gt: Vec<GtRegionClass>,
    /// Every machine region in the comparison (ascending label).
    pub seg: Vec<SegRegionClass>,
}

impl HooverScores {
    /// `correct / gt_regions` (0 without ground-truth regions).
    pub fn correct_fraction(&self) -> f64 {
        if self.gt_regions == 0 {
            0.0
        } else {
            self.correct as f64 / self.gt_regions as f64
        }
    }

    /// The five counts at this tolerance.
    pub fn counts(&self) -> HooverCounts {
        HooverCounts {
            tolerance: self.tolerance,
            gt_regions: self.gt_regions,
            correct: self.correct,
            over: self.over,
            under: self.under,
            missed: self.missed,
            noise: self.noise,
        }
    }
}

/// The five counts at one tolerance (a point of the sweep).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HooverCounts {
    /// Compare tolerance `T`.
    pub tolerance: f64,
    /// Ground-truth regions in the comparison.
    pub gt_regions: usize,
    /// Correct detections.
    pub correct: usize,
    /// Over-segmentations.
    pub over: usize,
    /// Under-segmentations.
    pub under: usize,
    /// Missed regions.
    pub missed: usize,
    /// Noise regions.
    pub noise: usize,
}

/// Plane normals of the regions that are planes (labels absent from a map are not planes).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PlaneNormals {
    /// Ground-truth label -> unit normal (oriented toward the sensor).
    pub gt: BTreeMap<u32, Vector3<f64>>,
    /// Machine label -> unit normal (oriented toward the sensor).
    pub seg: BTreeMap<u32, Vector3<f64>>,
}

/// Region sizes, the sparse overlap table `O_mn` and the ground-truth adjacency of a pair of
/// label images; classify at any tolerance with [`OverlapTable::classify`].
#[derive(Debug, Clone, PartialEq)]
pub struct OverlapTable {
    /// Ground-truth label -> `P_n` (regions in the comparison only).
    pub gt_sizes: BTreeMap<u32, usize>,
    /// Machine label -> `P_m` (counted pixels only).
    pub seg_sizes: BTreeMap<u32, usize>,
    /// `(gt, seg)` -> `O_mn`, non-zero entries only.
    pub overlaps: BTreeMap<(u32, u32), usize>,
    /// Ground-truth label pairs `(a, b)`, `a < b`, that are 4-adjacent in the image.
    pub gt_adjacency: BTreeSet<(u32, u32)>,
    /// Ground-truth regions below the minimum size.
    pub excluded_gt: Vec<u32>,
    /// Machine regions with more pixels on excluded ground-truth regions than on compared
    /// ones.
    pub excluded_seg: Vec<u32>,
}

impl OverlapTable {
    /// Builds the table from two row-major `width x height` label images.
    ///
    /// # Errors
    /// [`SegmentError::InvalidParameter`] when a buffer's length is not `width * height`.
    ///
    /// # Example
    /// ```
    /// use marr_segment::hoover::OverlapTable;
    /// // Ground truth: two halves; machine: one region over both.
    /// let gt = [1, 1, 2, 2];
    /// let seg = [5, 5, 5, 5];
    /// let s = OverlapTable::new(&gt, &seg, 4, 1, 1).unwrap().classify(0.8, None).unwrap();
    /// assert_eq!((s.correct, s.under, s.missed, s.noise), (0, 1, 0, 0));
    /// ```
    pub fn new(
        gt: &[u32],
        seg: &[u32],
        width: usize,
        height: usize,
        min_gt_region_px: usize,
    ) -> Result<Self, SegmentError> {
        let n = width
            .checked_mul(height)
            .ok_or(SegmentError::InvalidParameter {
                name: "width",
                reason: format!("{width} x {height} overflows"),
            })?;
        for (name, len) in [("gt", gt.len()), ("seg", seg.len())] {
            if len != n {
                return Err(SegmentError::InvalidParameter {
                    name,
                    reason: format!("{len} labels for a {width} x {height} image"),
                });
            }
        }
        let mut all_gt: BTreeMap<u32, usize> = BTreeMap::new();
        for &g in gt.iter().filter(|&&g| g != 0) {
            *all_gt.entry(g).or_default() += 1;
        }
        let mut excluded_gt = Vec::new();
        let mut gt_sizes = BTreeMap::new();
        for (&g, &c) in &all_gt {
            if c >= min_gt_region_px {
                gt_sizes.insert(g, c);
            } else {
                excluded_gt.push(g);
            }
        }
        let mut seg_sizes: BTreeMap<u32, usize> = BTreeMap::new();
        let mut seg_on_excluded: BTreeMap<u32, usize> = BTreeMap::new();
        let mut overlaps: BTreeMap<(u32, u32), usize> = BTreeMap::new();
        for (&g, &s) in gt.iter().zip(seg) {
            if g == 0 || s == 0 {
                continue;
            }
            if !gt_sizes.contains_key(&g) {
                *seg_on_excluded.entry(s).or_default() += 1;
                continue;
            }
            *seg_sizes.entry(s).or_default() += 1;
            *overlaps.entry((g, s)).or_default() += 1;
        }
        let excluded_seg: Vec<u32> = seg_sizes
            .iter()
            .filter(|(s, &n)| seg_on_excluded.get(s).is_some_and(|&e| e > n))
            .map(|(&s, _)| s)
            .collect();
        for s in &excluded_seg {
            seg_sizes.remove(s);
        }
        overlaps.retain(|(_, s), _| seg_sizes.contains_key(s));
        let mut gt_adjacency = BTreeSet::new();
        for r in 0..height {
            for c in 0..width {
                let a = gt[r * width + c];
                if !gt_sizes.contains_key(&a) {
                    continue;
                }
                let mut look = |b: u32| {
                    if b != a && gt_sizes.contains_key(&b) {
                        gt_adjacency.insert((a.min(b), a.max(b)));
                    }
                };
                if c + 1 < width {
                    look(gt[r * width + c + 1]);
                }
                if r + 1 < height {
                    look(gt[(r + 1) * width + c]);
                }
            }
        }
        Ok(Self {
            gt_sizes,
            seg_sizes,
            overlaps,
            gt_adjacency,
            excluded_gt,
            excluded_seg,
        })
    }

    /// Builds the table from the labels of two labellings of the same unorganised points
    /// (`gt[i]` and `seg[i]` belong to point `i`; 0 = unlabelled). The ground-truth
    /// adjacency of the angle error comes from `neighbour_pairs` (point index pairs, e.g.
    /// the edges of a k-NN graph; empty = no angle error) instead of the pixel grid.
    ///
    /// # Errors
    /// [`SegmentError::InvalidParameter`] when the two lengths differ or a pair names a
    /// point out of range.
    ///
    /// # Example
    /// ```
    /// use marr_segment::hoover::OverlapTable;
    /// let gt = [1, 2, 1, 2, 1, 2];
    /// let seg = [7, 8, 7, 8, 7, 8];
    /// let s = OverlapTable::new_points(&gt, &seg, 1, &[(0, 1)]).unwrap().classify(0.8, None).unwrap();
    /// assert_eq!(s.correct, 2);
    /// ```
    pub fn new_points(
        gt: &[u32],
        seg: &[u32],
        min_gt_region_px: usize,
        neighbour_pairs: &[(usize, usize)],
    ) -> Result<Self, SegmentError> {
        if gt.len() != seg.len() {
            return Err(SegmentError::InvalidParameter {
                name: "seg",
                reason: format!(
                    "{} machine labels for {} ground-truth points",
                    seg.len(),
                    gt.len()
                ),
            });
        }
        let mut t = Self::new(gt, seg, gt.len(), 1, min_gt_region_px)?;
        let mut adjacency = BTreeSet::new();
        for &(i, j) in neighbour_pairs {
            let (Some(&a), Some(&b)) = (gt.get(i), gt.get(j)) else {
                return Err(SegmentError::InvalidParameter {
                    name: "neighbour_pairs",
                    reason: format!("pair ({i}, {j}) outside {} points", gt.len()),
                });
            };
            if a != b && t.gt_sizes.contains_key(&a) && t.gt_sizes.contains_key(&b) {
                adjacency.insert((a.min(b), a.max(b)));
            }
        }
        t.gt_adjacency = adjacency;
        Ok(t)
    }

    /// Classifies every region at tolerance `t` (module docs for the order) and, given
    /// `normals`, computes the angle error.
    ///
    /// # Errors
    /// [`SegmentError::InvalidParameter`] for `t` outside `(0.5, 1]`.
    pub fn classify(
        &self,
        t: f64,
        normals: Option<&PlaneNormals>,
    ) -> Result<HooverScores, SegmentError> {
        validate_tolerance(t)?;
        // Overlaps indexed both ways.
        let mut by_seg: BTreeMap<u32, Vec<(u32, usize)>> = BTreeMap::new();
        let mut by_gt: BTreeMap<u32, Vec<(u32, usize)>> = BTreeMap::new();
        for (&(g, s), &o) in &self.overlaps {
            by_gt.entry(g).or_default().push((s, o));
            by_seg.entry(s).or_default().push((g, o));
        }
        let ge = |o: usize, p: usize| o as f64 >= t * p as f64;
        let mut gt_class: BTreeMap<u32, GtClass> = BTreeMap::new();
        let mut seg_class: BTreeMap<u32, SegClass> = BTreeMap::new();
        // 1. Correct detections.
        for (&(g, s), &o) in &self.overlaps {
            let (pn, pm) = (self.gt_sizes[&g], self.seg_sizes[&s]);
            if ge(o, pm) && ge(o, pn) && !gt_class.contains_key(&g) && !seg_class.contains_key(&s) {
                gt_class.insert(g, GtClass::Correct { seg: s });
                seg_class.insert(s, SegClass::Correct { gt: g });
            }
        }
        // 2. Over-segmentation.
        for (&g, &pn) in &self.gt_sizes {
            if gt_class.contains_key(&g) {
                continue;
            }
            let parts: Vec<(u32, usize)> = by_gt
                .get(&g)
                .map(|v| {
                    v.iter()
                        .filter(|(s, o)| !seg_class.contains_key(s) && ge(*o, self.seg_sizes[s]))
                        .copied()
                        .collect()
                })
                .unwrap_or_default();
            let sum: usize = parts.iter().map(|p| p.1).sum();
            if parts.len() >= 2 && ge(sum, pn) {
                for (s, _) in &parts {
                    seg_class.insert(*s, SegClass::Over { gt: g });
                }
                gt_class.insert(
                    g,
                    GtClass::Over {
                        segs: parts.iter().map(|p| p.0).collect(),
                    },
                );
            }
        }
        // 3. Under-segmentation.
        for (&s, &pm) in &self.seg_sizes {
            if seg_class.contains_key(&s) {
                continue;
            }
            let parts: Vec<(u32, usize)> = by_seg
                .get(&s)
                .map(|v| {
                    v.iter()
                        .filter(|(g, o)| !gt_class.contains_key(g) && ge(*o, self.gt_sizes[g]))
                        .copied()
                        .collect()
                })
                .unwrap_or_default();
            let sum: usize = parts.iter().map(|p| p.1).sum();
            if parts.len() >= 2 && ge(sum, pm) {
                for (g, _) in &parts {
                    gt_class.insert(*g, GtClass::Under { seg: s });
                }
                seg_class.insert(
                    s,
                    SegClass::Under {
                        gts: parts.iter().map(|p| p.0).collect(),
                    },
                );
            }
        }
        // 4, 5. Missed and noise; the counts.
        let gt: Vec<GtRegionClass> = self
            .gt_sizes
            .iter()
            .map(|(&label, &pixels)| GtRegionClass {
                label,
                pixels,
                class: gt_class.remove(&label).unwrap_or(GtClass::Missed),
            })
            .collect();
        let seg: Vec<SegRegionClass> = self
            .seg_sizes
            .iter()
            .map(|(&label, &pixels)| SegRegionClass {
                label,
                pixels,
                class: seg_class.remove(&label).unwrap_or(SegClass::Noise),
            })
            .collect();
        let count_gt = |f: fn(&GtClass) -> bool| gt.iter().filter(|r| f(&r.class)).count();
        let count_seg = |f: fn(&SegClass) -> bool| seg.iter().filter(|r| f(&r.class)).count();
        let angle_pairs = match normals {
            Some(n) => self.angle_pairs(&gt, n),
            None => Vec::new(),
        };
        let (mean, std) = mean_std(angle_pairs.iter().map(|p| p.error_deg));
        Ok(HooverScores {
            tolerance: t,
            gt_regions: gt.len(),
            seg_regions: seg.len(),
            correct: count_gt(|c| matches!(c, GtClass::Correct { .. })),
            over: count_gt(|c| matches!(c, GtClass::Over { .. })),
            under: count_seg(|c| matches!(c, SegClass::Under { .. })),
            missed: count_gt(|c| matches!(c, GtClass::Missed)),
            noise: count_seg(|c| matches!(c, SegClass::Noise)),
            angle_error_mean_deg: mean,
            angle_error_std_deg: std,
            angle_pairs,
            excluded_gt: self.excluded_gt.clone(),
            excluded_seg: self.excluded_seg.clone(),
            gt,
            seg,
        })
    }

    fn angle_pairs(&self, gt: &[GtRegionClass], normals: &PlaneNormals) -> Vec<AnglePair> {
        let detected: BTreeMap<u32, u32> = gt
            .iter()
            .filter_map(|r| match r.class {
                GtClass::Correct { seg } => Some((r.label, seg)),
                _ => None,
            })
            .collect();
        let angle = |a: &Vector3<f64>, b: &Vector3<f64>| {
            let c = a.dot(b) / (a.norm() * b.norm());
            c.clamp(-1.0, 1.0).acos().to_degrees()
        };
        let mut out = Vec::new();
        for &(a, b) in &self.gt_adjacency {
            let (Some(&sa), Some(&sb)) = (detected.get(&a), detected.get(&b)) else {
                continue;
            };
            let (Some(na), Some(nb), Some(ma), Some(mb)) = (
                normals.gt.get(&a),
                normals.gt.get(&b),
                normals.seg.get(&sa),
                normals.seg.get(&sb),
            ) else {
                continue;
            };
            let (ga, sa_deg) = (angle(na, nb), angle(ma, mb));
            if ga.is_finite() && sa_deg.is_finite() {
                out.push(AnglePair {
                    gt: (a, b),
                    seg: (sa, sb),
                    gt_angle_deg: ga,
                    seg_angle_deg: sa_deg,
                    error_deg: (ga - sa_deg).abs(),
                });
            }
        }
        out
    }

    /// The five counts at every tolerance of `tolerances` (no angle error).
    ///
    /// # Errors
    /// [`SegmentError::InvalidParameter`] for a tolerance outside `(0.5, 1]`.
    pub fn sweep(&self, tolerances: &[f64]) -> Result<Vec<HooverCounts>, SegmentError> {
        tolerances
            .iter()
            .map(|&t| self.classify(t, None).map(|s| s.counts()))
            .collect()
    }
}

/// The paper's sweep `T = 0.51, 0.52, ..., 0.95` (45 values).
pub fn sweep_tolerances() -> Vec<f64> {
    (51..=95).map(|k| k as f64 / 100.0).collect()
}

fn mean_std(v: impl Iterator<Item = f64>) -> (Option<f64>, Option<f64>) {
    let v: Vec<f64> = v.collect();
    if v.is_empty() {
        return (None, None);
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    (Some(mean), Some(var.sqrt()))
}

/// Scores a machine segmentation against ground truth (builds the [`OverlapTable`] and
/// classifies at `params.tolerance`).
///
/// # Errors
/// [`SegmentError::InvalidParameter`] for bad parameters or buffer lengths.
///
/// # Example
/// ```
/// use marr_segment::hoover::{hoover_scores, HooverParams};
/// // Ground truth: one region of 4 pixels; machine: split in two halves.
/// let s = hoover_scores(&[1, 1, 1, 1], &[1, 1, 2, 2], 2, 2, &HooverParams::default(), None).unwrap();
/// assert_eq!((s.correct, s.over, s.missed, s.noise), (0, 1, 0, 0));
/// ```
pub fn hoover_scores(
    gt: &[u32],
    seg: &[u32],
    width: usize,
    height: usize,
    params: &HooverParams,
    normals: Option<&PlaneNormals>,
) -> Result<HooverScores, SegmentError> {
    params.validate()?;
    OverlapTable::new(gt, seg, width, height, params.min_gt_region_px)?
        .classify(params.tolerance, normals)
}

/// Turns `normal` toward the sensor that sees `centroid` (sensor frame;
/// [`SensorModel::toward_sensor`]).
pub fn orient_toward_sensor(
    normal: Vector3<f64>,
    centroid: &Point3<f64>,
    sensor: &SensorModel,
) -> Vector3<f64> {
    if normal.dot(&sensor.toward_sensor(centroid)) < 0.0 {
        -normal
    } else {
        normal
    }
}

/// Total-least-squares plane normals of the regions of `labels` (row-major over `image`'s
/// grid) whose valid points an RMS residual of at most `max_rms_m` explains (the regions
/// that are planes), oriented toward the sensor. Regions with fewer than 3 valid points or a
/// degenerate fit are left out.
///
/// # Errors
/// [`SegmentError::InvalidParameter`] when `labels` does not match the image size.
pub fn plane_normals_from_range(
    labels: &[u32],
    image: &RangeImage,
    max_rms_m: f64,
) -> Result<BTreeMap<u32, Vector3<f64>>, SegmentError> {
    if labels.len() != image.len() || image.points.len() != image.len() {
        return Err(SegmentError::InvalidParameter {
            name: "labels",
            reason: format!(
                "{} labels for a {} x {} range image",
                labels.len(),
                image.width,
                image.height
            ),
        });
    }
    let mut groups: BTreeMap<u32, Vec<Point3<f64>>> = BTreeMap::new();
    for ((&l, p), &v) in labels.iter().zip(&image.points).zip(&image.valid) {
        if l != 0 && v && p.coords.iter().all(|x| x.is_finite()) {
            groups.entry(l).or_default().push(*p);
        }
    }
    Ok(planar_group_normals(groups, max_rms_m, |normal, c| {
        orient_toward_sensor(normal, c, &image.sensor)
    }))
}

/// [`plane_normals_from_range`] for per-point labels of an unorganised cloud (`labels[i]`
/// labels `points[i]`; 0 = none; non-finite points are left out): the total-least-squares
/// plane normals of the labels whose points an RMS residual of at most `max_rms_m` (metres)
/// explains, each turned toward `viewpoint` (same frame as the points) from its points'
/// centroid. `marr eval-seg` on labelled clouds uses it for the angle error.
pub fn plane_normals_from_points(
    points: &[Point3<f64>],
    labels: &[u32],
    max_rms_m: f64,
    viewpoint: &Point3<f64>,
) -> BTreeMap<u32, Vector3<f64>> {
    let mut groups: BTreeMap<u32, Vec<Point3<f64>>> = BTreeMap::new();
    for (p, &l) in points.iter().zip(labels) {
        if l != 0 && p.coords.iter().all(|c| c.is_finite()) {
            groups.entry(l).or_default().push(*p);
        }
    }
    planar_group_normals(groups, max_rms_m, |normal, c| {
        if normal.dot(&(viewpoint - c)) < 0.0 {
            -normal
        } else {
            normal
        }
    })
}

/// The plane normals of the point groups that are planes within `max_rms_m` (RMS residual of
/// the total-least-squares plane), oriented by `orient(normal, centroid)`; groups with a
/// degenerate fit are left out.
fn planar_group_normals(
    groups: BTreeMap<u32, Vec<Point3<f64>>>,
    max_rms_m: f64,
    orient: impl Fn(Vector3<f64>, &Point3<f64>) -> Vector3<f64>,
) -> BTreeMap<u32, Vector3<f64>> {
    let mut out = BTreeMap::new();
    for (l, pts) in groups {
        let Ok(plane) = fit_plane(&pts) else {
            continue;
        };
        let SurfaceModel::Plane { normal, d } = plane else {
            continue;
        };
        let ss: f64 = pts
            .iter()
            .map(|p| (normal.dot(&p.coords) - d).powi(2))
            .sum();
        let rms = (ss / pts.len() as f64).sqrt();
        if rms <= max_rms_m {
            let c =
                Point3::from(pts.iter().map(|p| p.coords).sum::<Vector3<f64>>() / pts.len() as f64);
            out.insert(l, orient(normal, &c));
        }
    }
    out
}

/// The normals of the planar regions of a segmentation, oriented toward `sensor`.
pub fn plane_normals_from_partition(
    partition: &Partition,
    sensor: &SensorModel,
) -> BTreeMap<u32, Vector3<f64>> {
    partition
        .regions
        .iter()
        .filter_map(|r| match r.surface {
            SurfaceModel::Plane { normal, .. } => Some((
                r.label,
                orient_toward_sensor(normal, &Point3::from(r.centroid), sensor),
            )),
            SurfaceModel::Quadric { .. } => None,
        })
        .collect()
}

/// Ground-truth regions as connected patches: each non-zero label of `labels` split into
/// its 4-connected components, where two pixels of the same label also connect across a
/// run of at most `max_gap_px` unlabelled (0) pixels along a row or a column (sensor
/// dropouts inside a face do not split it). Hoover et al.'s regions are connected patches,
/// while a label image made from CAD surface ids (`marr scan`) gives one id to every patch
/// of a face that the view splits apart (by a slot, a boss, an occluding feature), which
/// no region grower can cover as one region. Returns labels renumbered `1..=n` in raster
/// order of each component's first pixel (0 stays 0).
///
/// # Errors
/// [`SegmentError::InvalidParameter`] when `labels.len() != width * height`.
pub fn connected_regions(
    labels: &[u32],
    width: usize,
    height: usize,
    max_gap_px: usize,
) -> Result<Vec<u32>, SegmentError> {
    if labels.len() != width * height {
        return Err(SegmentError::InvalidParameter {
            name: "labels",
            reason: format!("{} labels for a {width} x {height} image", labels.len()),
        });
    }
    let n = labels.len();
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(p: &mut [usize], mut i: usize) -> usize {
        while p[i] != i {
            p[i] = p[p[i]];
            i = p[i];
        }
        i
    }
    let union = |p: &mut Vec<usize>, a: usize, b: usize| {
        let (ra, rb) = (find(p, a), find(p, b));
        if ra != rb {
            let (lo, hi) = (ra.min(rb), ra.max(rb));
            p[hi] = lo;
        }
    };
    // Rows: the next labelled pixel within max_gap_px + 1 steps.
    for r in 0..height {
        for c in 0..width {
            let i = r * width + c;
            let l = labels[i];
            if l == 0 {
                continue;
            }
            for k in 1..=max_gap_px + 1 {
                if c + k >= width {
                    break;
                }
                let j = i + k;
                if labels[j] != 0 {
                    if labels[j] == l {
                        union(&mut parent, i, j);
                    }
                    break;
                }
            }
            for k in 1..=max_gap_px + 1 {
                if r + k >= height {
                    break;
                }
                let j = i + k * width;
                if labels[j] != 0 {
                    if labels[j] == l {
                        union(&mut parent, i, j);
                    }
                    break;
                }
            }
        }
    }
    let mut out = vec![0u32; n];
    let mut id_of_root: std::collections::HashMap<usize, u32> = std::collections::HashMap::new();
    for i in 0..n {
        if labels[i] == 0 {
            continue;
        }
        let root = find(&mut parent, i);
        let next = id_of_root.len() as u32 + 1;
        out[i] = *id_of_root.entry(root).or_insert(next);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn point_plane_normals_face_the_viewpoint_and_skip_non_planes() {
        // Label 1: the plane z = 1 (5 x 5 points); label 2: the plane x = 2; label 3: points
        // 0.1 m off a plane (RMS far above 1 mm); label 0 and a NaN point are left out.
        let mut points = Vec::new();
        let mut labels = Vec::new();
        for i in 0..5 {
            for j in 0..5 {
                let (u, v) = (i as f64 * 0.1, j as f64 * 0.1);
                points.push(Point3::new(u, v, 1.0));
                labels.push(1);
                points.push(Point3::new(2.0, u, v));
                labels.push(2);
                let bump = if (i + j) % 2 == 0 { 0.1 } else { -0.1 };
                points.push(Point3::new(u + 5.0, v, bump));
                labels.push(3);
                points.push(Point3::new(u, v, 9.0));
                labels.push(0);
            }
        }
        points.push(Point3::new(f64::NAN, 0.0, 1.0));
        labels.push(1);
        let n = plane_normals_from_points(&points, &labels, 1e-3, &Point3::origin());
        assert_eq!(n.keys().copied().collect::<Vec<_>>(), vec![1, 2]);
        assert!(
            (n[&1] - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-9,
            "{:?}",
            n[&1]
        );
        assert!(
            (n[&2] - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-9,
            "{:?}",
            n[&2]
        );
    }
}
