//! View-invariant relation histograms (seed 004 §5.2, Fig. 14): two-dimensional histograms
//! over all pairs of 3D texlets of one view, or of several registered views combined in one
//! frame (the paper's three-camera cell), and a distance between them.
//!
//! The paper shows hue vs saturation and angle `R_a` vs normal distance `R_nd`, "and the
//! other relations"; its classifier ([58]) picks the relations that matter from histograms
//! of all of them. marr computes these blocks ([`BlockKind`]):
//!
//! | block | over | x | y |
//! |---|---|---|---|
//! | `angle_vs_normal_distance` | ordered texlet pairs | `R_a` (0-180 deg, 12 bins) | `R_nd` (signed, 15 bins) |
//! | `angle_vs_distance` | ordered texlet pairs | `R_a` (12 bins) | `R_d` (12 bins) |
//! | `coplanarity_vs_distance` | ordered texlet pairs | `R_p` (0-1, 10 bins) | `R_d` (12 bins) |
//! | `hue_vs_saturation` | texlets (colour only) | hue (0-360 deg, 12 bins) | saturation (0-1, 8 bins) |
//! | `color_difference_vs_distance` | ordered texlet pairs (colour only) | `R_c` RGB (0-1, 10 bins) | `R_d` (12 bins) |
//!
//! Samples are soft-binned (bilinear interpolation between the four nearest bin centres), so
//! noise moves a sample's weight smoothly between neighbouring bins instead of flipping it
//! from one to the next. Each block is normalised to sum 1, so views with more texlets (closer, larger images)
//! give comparable histograms. Ordered pairs: `R_nd(i, j) = (p_i - p_j) . n_j` is not
//! symmetric, so both `(i, j)` and `(j, i)` are counted, as "all possible pairs" implies.
//!
//! **Length axes.** The paper's Fig. 14 bins `R_nd` linearly over one box's size. marr's
//! objects range from 30 mm machined parts to 1 m furniture, so `R_d` and `R_nd` are binned
//! linearly in `asinh(x / s)` with `s = 5 mm` up to 1 m (`asinh(200) = 6.0`): about linear
//! below 5 mm, logarithmic above, with the same relative resolution on a 30 mm part as on a
//! 1 m one. Values beyond 1 m fall in the outermost bin. Lengths stay absolute (metres), so
//! size tells objects apart, as in the paper.
//!
//! **Cost.** `O(T^2)` in the number of texlets; views with more than
//! [`HistogramParams::max_texlets`] texlets are subsampled (a seeded shuffle) to that many.
//!
//! Written by hand: a few histograms over the relations of [`crate::relations`].

use crate::color::{rgb_distance, rgb_to_hsv};
use crate::relations::{angle, coplanarity, distance, normal_distance};
use crate::texlet::Texlet;
use crate::EcvError;
use marr_geom::{Isometry3, Point3, Vector3};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

/// The relation histograms marr computes (see the module table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BlockKind {
    /// `R_a` vs `R_nd` over ordered texlet pairs.
    AngleVsNormalDistance,
    /// `R_a` vs `R_d` over texlet pairs.
    AngleVsDistance,
    /// `R_p` vs `R_d` over texlet pairs.
    CoplanarityVsDistance,
    /// Hue vs saturation of the texlets' mean colours.
    HueVsSaturation,
    /// RGB colour difference `R_c` vs `R_d` over texlet pairs.
    ColorDifferenceVsDistance,
}

impl BlockKind {
    /// The geometric blocks (computed with or without colour).
    pub const GEOMETRIC: [BlockKind; 3] = [
        BlockKind::AngleVsNormalDistance,
        BlockKind::AngleVsDistance,
        BlockKind::CoplanarityVsDistance,
    ];
    /// The appearance blocks (computed only when every texlet has colour).
    pub const APPEARANCE: [BlockKind; 2] = [
        BlockKind::HueVsSaturation,
        BlockKind::ColorDifferenceVsDistance,
    ];

    /// The block's name as in JSON (`angle_vs_normal_distance`, ...).
    pub fn name(self) -> &'static str {
        match self {
            BlockKind::AngleVsNormalDistance => "angle_vs_normal_distance",
            BlockKind::AngleVsDistance => "angle_vs_distance",
            BlockKind::CoplanarityVsDistance => "coplanarity_vs_distance",
            BlockKind::HueVsSaturation => "hue_vs_saturation",
            BlockKind::ColorDifferenceVsDistance => "color_difference_vs_distance",
        }
    }

    /// Whether the block needs colour.
    pub fn needs_color(self) -> bool {
        matches!(
            self,
            BlockKind::HueVsSaturation | BlockKind::ColorDifferenceVsDistance
        )
    }
}

/// One axis of a block: its quantity, range and bin count.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Axis {
    /// What is binned (`angle_deg`, `normal_distance_m`, `distance_m`, `coplanarity`,
    /// `hue_deg`, `saturation`, `color_difference`).
    pub quantity: String,
    /// Number of bins.
    pub bins: usize,
    /// Lower edges of the bins in the quantity's unit, plus the upper edge of the last one
    /// (`bins + 1` values; the length axes are spaced in `asinh(x / 5 mm)`).
    pub edges: Vec<f64>,
}

/// One two-dimensional histogram, normalised to sum 1 (all zero when it has no samples).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HistogramBlock {
    /// Which relations.
    pub kind: BlockKind,
    /// The first (row) axis.
    pub x: Axis,
    /// The second (column) axis.
    pub y: Axis,
    /// `x.bins * y.bins` values, row-major (x outer), summing to 1.
    pub values: Vec<f64>,
    /// Samples (pairs or texlets) counted.
    pub samples: usize,
}

/// The relation histograms of one view or of several registered views.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RelationHistograms {
    /// The blocks, geometric first, then appearance when there is colour.
    pub blocks: Vec<HistogramBlock>,
    /// Texlets used (after subsampling).
    pub texlets: usize,
    /// Texlets available before subsampling.
    pub texlets_available: usize,
    /// Views combined.
    pub views: usize,
    /// Whether the appearance blocks are present.
    pub has_color: bool,
}

/// Parameters of [`relation_histograms`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HistogramParams {
    /// Most texlets used (pairs grow as the square: 800 texlets, 639,200 ordered pairs,
    /// about 15 ms on one core).
    pub max_texlets: usize,
    /// Fewest texlets for a histogram (below, [`EcvError::UnusableImage`]-like
    /// [`EcvError::InvalidParameter`] is not raised: [`relation_histograms`] returns
    /// [`EcvError::TooFewTexlets`]).
    pub min_texlets: usize,
    /// Length scale `s` of the `asinh(x / s)` length axes (metres).
    pub length_scale_m: f64,
    /// Longest length binned (metres); longer ones fall in the last bin.
    pub max_length_m: f64,
    /// Seed of the subsampling shuffle.
    pub seed: u64,
}

impl Default for HistogramParams {
    fn default() -> Self {
        Self {
            max_texlets: 800,
            min_texlets: 8,
            length_scale_m: 0.005,
            max_length_m: 1.0,
            seed: 0,
        }
    }
}

impl HistogramParams {
    /// Checks the parameters.
    ///
    /// # Errors
    /// [`EcvError::InvalidParameter`] naming the first bad field.
    pub fn validate(&self) -> Result<(), EcvError> {
        let bad =
            |name: &'static str, reason: String| Err(EcvError::InvalidParameter { name, reason });
        if self.max_texlets < 2 {
            return bad("max_texlets", format!("{} (at least 2)", self.max_texlets));
        }
        if self.min_texlets < 2 || self.min_texlets > self.max_texlets {
            return bad(
                "min_texlets",
                format!("{} (2 to max_texlets)", self.min_texlets),
            );
        }
        if !(self.length_scale_m.is_finite() && self.length_scale_m > 0.0) {
            return bad("length_scale_m", format!("{} (> 0)", self.length_scale_m));
        }
        if !(self.max_length_m.is_finite() && self.max_length_m > self.length_scale_m) {
            return bad(
                "max_length_m",
                format!("{} (> length_scale_m)", self.max_length_m),
            );
        }
        Ok(())
    }
}

/// A texlet reduced to what the histograms need, in a common frame.
#[derive(Debug, Clone, Copy)]
struct Element {
    p: Point3<f64>,
    n: Vector3<f64>,
    rgb: Option<[f64; 3]>,
}

/// Position of a value in bin units over `[lo, hi]` relative to the bin centres (bin `k`'s
/// centre is at `k`), clamped to `[0, bins - 1]`; `NaN` goes to 0.
fn coord(v: f64, lo: f64, hi: f64, bins: usize) -> f64 {
    let t = (v - lo) / (hi - lo) * bins as f64 - 0.5;
    if t.is_nan() {
        0.0
    } else {
        t.clamp(0.0, (bins - 1) as f64)
    }
}

/// Adds one sample to a row-major `nx x ny` histogram by bilinear interpolation between the
/// four nearest bin centres (soft binning: a sample near an edge is shared between the two
/// bins, so noise moves weight smoothly instead of flipping it from one bin to the next).
fn splat(h: &mut [f64], ny: usize, x: f64, y: f64) {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (i0, j0) = (x0 as usize, y0 as usize);
    let nx = h.len() / ny;
    let (i1, j1) = ((i0 + 1).min(nx - 1), (j0 + 1).min(ny - 1));
    h[i0 * ny + j0] += (1.0 - fx) * (1.0 - fy);
    h[i1 * ny + j0] += fx * (1.0 - fy);
    h[i0 * ny + j1] += (1.0 - fx) * fy;
    h[i1 * ny + j1] += fx * fy;
}

struct LengthAxis {
    scale: f64,
    umax: f64,
}

impl LengthAxis {
    fn u(&self, x: f64) -> f64 {
        (x / self.scale).asinh() / self.umax
    }
    fn edges(&self, lo: f64, bins: usize) -> Vec<f64> {
        (0..=bins)
            .map(|k| {
                let u = lo + (1.0 - lo) * k as f64 / bins as f64;
                (u * self.umax).sinh() * self.scale
            })
            .collect()
    }
}

fn linear_edges(lo: f64, hi: f64, bins: usize) -> Vec<f64> {
    (0..=bins)
        .map(|k| lo + (hi - lo) * k as f64 / bins as f64)
        .collect()
}

const ANGLE_BINS: usize = 12;
// Odd, so that `R_nd = 0` (every coplanar pair) lies inside the middle bin, not on an edge
// where noise would split it between two bins.
const ND_BINS: usize = 15;
const D_BINS: usize = 12;
const COPLANARITY_BINS: usize = 10;
const HUE_BINS: usize = 12;
const SAT_BINS: usize = 8;
const CDIFF_BINS: usize = 10;

/// Number of values of a block (`x.bins * y.bins`), fixed by the binning above.
pub fn block_len(kind: BlockKind) -> usize {
    match kind {
        BlockKind::AngleVsNormalDistance => ANGLE_BINS * ND_BINS,
        BlockKind::AngleVsDistance => ANGLE_BINS * D_BINS,
        BlockKind::CoplanarityVsDistance => COPLANARITY_BINS * D_BINS,
        BlockKind::HueVsSaturation => HUE_BINS * SAT_BINS,
        BlockKind::ColorDifferenceVsDistance => CDIFF_BINS * D_BINS,
    }
}

fn axis(quantity: &str, edges: Vec<f64>) -> Axis {
    Axis {
        quantity: quantity.to_string(),
        bins: edges.len() - 1,
        edges,
    }
}

/// Relation histograms of the texlets of one view (sensor frame).
///
/// # Errors
/// [`EcvError::InvalidParameter`] for bad parameters; [`EcvError::TooFewTexlets`] when the
/// view has fewer than [`HistogramParams::min_texlets`] texlets.
///
/// # Example
/// ```
/// use marr_ecv::histogram::{relation_histograms, HistogramParams};
/// use marr_ecv::{extract_texlets, TexletParams};
/// use marr_geom::{PinholeIntrinsics, Point3, RangeImage, SensorModel};
/// // A fronto-parallel plane 1 m in front of a 160 x 120 camera: every pair is coplanar.
/// let k = PinholeIntrinsics { fx: 131.25, fy: 131.25, cx: 79.5, cy: 59.5 };
/// let mut img = RangeImage::new(160, 120, SensorModel::Pinhole(k));
/// for r in 0..120 {
///     for c in 0..160 {
///         let p = Point3::new((c as f64 - 79.5) / 131.25, (r as f64 - 59.5) / 131.25, 1.0);
///         img.set(r, c, p).unwrap();
///     }
/// }
/// let texlets = extract_texlets(&img, &TexletParams::default()).unwrap();
/// let h = relation_histograms(&texlets.texlets, &HistogramParams::default()).unwrap();
/// let block = &h.blocks[0]; // angle vs normal distance
/// // Angle 0 and normal distance 0: the first angle row, the middle distance column.
/// let near_zero = block.values[7];
/// assert!(near_zero > 0.99, "{near_zero}");
/// ```
pub fn relation_histograms(
    texlets: &[Texlet],
    params: &HistogramParams,
) -> Result<RelationHistograms, EcvError> {
    combined_relation_histograms(&[(texlets, Isometry3::identity())], params)
}

/// Relation histograms of the texlets of several registered views, each given with its
/// `world_from_sensor` pose: the texlets are moved into the world frame and all pairs, also
/// across views, are counted (§5.2's three-camera cell).
///
/// # Errors
/// As [`relation_histograms`].
pub fn combined_relation_histograms(
    views: &[(&[Texlet], Isometry3<f64>)],
    params: &HistogramParams,
) -> Result<RelationHistograms, EcvError> {
    params.validate()?;
    let mut elems: Vec<Element> = views
        .iter()
        .flat_map(|(texlets, pose)| {
            texlets.iter().filter_map(move |t| {
                let p = pose * t.position;
                let n = pose.rotation * t.normal.into_inner();
                (p.coords.iter().chain(n.iter()).all(|v| v.is_finite())).then_some(Element {
                    p,
                    n,
                    rgb: t.appearance.map(|a| a.mean_rgb),
                })
            })
        })
        .collect();
    let available = elems.len();
    if available < params.min_texlets {
        return Err(EcvError::TooFewTexlets {
            found: available,
            needed: params.min_texlets,
        });
    }
    if elems.len() > params.max_texlets {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(params.seed);
        elems.shuffle(&mut rng);
        elems.truncate(params.max_texlets);
    }
    let has_color = elems.iter().all(|e| e.rgb.is_some());
    let len = LengthAxis {
        scale: params.length_scale_m,
        umax: (params.max_length_m / params.length_scale_m).asinh(),
    };
    let pi = std::f64::consts::PI;

    let mut and = vec![0.0; ANGLE_BINS * ND_BINS];
    let mut ad = vec![0.0; ANGLE_BINS * D_BINS];
    let mut cd = vec![0.0; COPLANARITY_BINS * D_BINS];
    let mut ccd = vec![0.0; CDIFF_BINS * D_BINS];
    let mut pairs = 0usize;
    for (i, a) in elems.iter().enumerate() {
        for (j, b) in elems.iter().enumerate() {
            if i == j {
                continue;
            }
            pairs += 1;
            let ra = angle(&a.n, &b.n);
            let rnd = normal_distance(&a.p, &b.p, &b.n);
            let xa = coord(ra, 0.0, pi, ANGLE_BINS);
            splat(&mut and, ND_BINS, xa, coord(len.u(rnd), -1.0, 1.0, ND_BINS));
            let rd = distance(&a.p, &b.p);
            let yd = coord(len.u(rd), 0.0, 1.0, D_BINS);
            splat(&mut ad, D_BINS, xa, yd);
            let rp = coplanarity(&a.p, &a.n, &b.p, &b.n);
            splat(&mut cd, D_BINS, coord(rp, 0.0, 1.0, COPLANARITY_BINS), yd);
            if has_color {
                if let (Some(ca), Some(cb)) = (a.rgb, b.rgb) {
                    let rc = rgb_distance(ca, cb);
                    splat(&mut ccd, D_BINS, coord(rc, 0.0, 1.0, CDIFF_BINS), yd);
                }
            }
        }
    }
    let normalise = |v: &mut Vec<f64>| {
        let s: f64 = v.iter().sum();
        if s > 0.0 {
            v.iter_mut().for_each(|x| *x /= s);
        }
    };
    let angle_axis = axis("angle_deg", linear_edges(0.0, 180.0, ANGLE_BINS));
    let d_axis = axis("distance_m", len.edges(0.0, D_BINS));
    let mut blocks = Vec::with_capacity(5);
    normalise(&mut and);
    blocks.push(HistogramBlock {
        kind: BlockKind::AngleVsNormalDistance,
        x: angle_axis.clone(),
        y: axis("normal_distance_m", len.edges(-1.0, ND_BINS)),
        values: and,
        samples: pairs,
    });
    normalise(&mut ad);
    blocks.push(HistogramBlock {
        kind: BlockKind::AngleVsDistance,
        x: angle_axis,
        y: d_axis.clone(),
        values: ad,
        samples: pairs,
    });
    normalise(&mut cd);
    blocks.push(HistogramBlock {
        kind: BlockKind::CoplanarityVsDistance,
        x: axis("coplanarity", linear_edges(0.0, 1.0, COPLANARITY_BINS)),
        y: d_axis.clone(),
        values: cd,
        samples: pairs,
    });
    if has_color {
        let mut hs = vec![0.0; HUE_BINS * SAT_BINS];
        for e in &elems {
            if let Some(c) = e.rgb {
                let [h, s, _] = rgb_to_hsv(c);
                splat(
                    &mut hs,
                    SAT_BINS,
                    coord(h, 0.0, 360.0, HUE_BINS),
                    coord(s, 0.0, 1.0, SAT_BINS),
                );
            }
        }
        normalise(&mut hs);
        blocks.push(HistogramBlock {
            kind: BlockKind::HueVsSaturation,
            x: axis("hue_deg", linear_edges(0.0, 360.0, HUE_BINS)),
            y: axis("saturation", linear_edges(0.0, 1.0, SAT_BINS)),
            values: hs,
            samples: elems.len(),
        });
        normalise(&mut ccd);
        blocks.push(HistogramBlock {
            kind: BlockKind::ColorDifferenceVsDistance,
            x: axis("color_difference", linear_edges(0.0, 1.0, CDIFF_BINS)),
            y: d_axis,
            values: ccd,
            samples: pairs,
        });
    }
    Ok(RelationHistograms {
        blocks,
        texlets: elems.len(),
        texlets_available: available,
        views: views.len(),
        has_color,
    })
}

impl RelationHistograms {
    /// The block of a kind, if present.
    pub fn block(&self, kind: BlockKind) -> Option<&HistogramBlock> {
        self.blocks.iter().find(|b| b.kind == kind)
    }

    /// The values of the given blocks concatenated in that order (a feature vector); a
    /// block this view lacks (colour blocks of a depth-only view) is `None`.
    pub fn features(&self, kinds: &[BlockKind]) -> Option<Vec<f64>> {
        let mut out = Vec::new();
        for k in kinds {
            out.extend_from_slice(&self.block(*k)?.values);
        }
        Some(out)
    }
}

/// The chi-squared distance `0.5 Σ (a - b)^2 / (a + b)` of two normalised histograms, in
/// `[0, 1]` (0 = equal, 1 = disjoint supports). Either side may be `f32` (stored training
/// histograms) or `f64`.
pub fn chi_squared<A: Copy + Into<f64>, B: Copy + Into<f64>>(a: &[A], b: &[B]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| {
            let (x, y): (f64, f64) = (x.into(), y.into());
            let s = x + y;
            if s > 0.0 {
                (x - y).powi(2) / s
            } else {
                0.0
            }
        })
        .sum::<f64>()
        * 0.5
}

/// The distance between two views' histograms: the mean [`chi_squared`] distance over the
/// blocks both have (the geometric ones always; the colour ones when both have colour), in
/// `[0, 1]`.
pub fn histogram_distance(a: &RelationHistograms, b: &RelationHistograms) -> f64 {
    let mut sum = 0.0;
    let mut n = 0usize;
    for ba in &a.blocks {
        if let Some(bb) = b.block(ba.kind) {
            sum += chi_squared(&ba.values, &bb.values);
            n += 1;
        }
    }
    if n == 0 {
        1.0
    } else {
        sum / n as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::texlet::Appearance;
    use marr_geom::UnitVector3;
    use nalgebra::Matrix6;

    fn texlet(p: Point3<f64>, n: Vector3<f64>, rgb: Option<[f64; 3]>) -> Texlet {
        Texlet {
            texlet2d: 0,
            cell: 0,
            position: p,
            normal: UnitVector3::new_normalize(n),
            size_m: 0.005,
            covariance: Matrix6::zeros(),
            confidence: 1.0,
            appearance: rgb.map(|mean_rgb| Appearance {
                mean_rgb,
                hue: [0.0; 5],
                saturation: [0.0; 5],
                value: [0.0; 5],
            }),
            inliers: 10,
            rms_m: 0.0,
            surfling: None,
        }
    }

    /// Two parallel plates 50 mm apart facing each other's outside (a box's opposite
    /// faces seen from both sides).
    fn plates(rgb: Option<[f64; 3]>) -> Vec<Texlet> {
        let mut t = Vec::new();
        for i in 0..5 {
            for j in 0..5 {
                let (x, y) = (i as f64 * 0.01, j as f64 * 0.01);
                t.push(texlet(Point3::new(x, y, 0.0), -Vector3::z(), rgb));
                t.push(texlet(Point3::new(x, y, 0.05), Vector3::z(), rgb));
            }
        }
        t
    }

    #[test]
    fn opposite_plates_peak_at_180_degrees_and_minus_their_gap() {
        let h = relation_histograms(&plates(None), &HistogramParams::default()).unwrap();
        assert!(!h.has_color);
        assert_eq!(h.blocks.len(), 3);
        let b = h.block(BlockKind::AngleVsNormalDistance).unwrap();
        let total: f64 = b.values.iter().sum();
        assert!((total - 1.0).abs() < 1e-12);
        // Pairs across the plates: angle 180 deg (last row), R_nd = (p_i - p_j) . n_j =
        // -50 mm for every cross pair (outward normals).
        // Soft binning spreads the -50 mm between its two nearest bins of the last row.
        let row = (ANGLE_BINS - 1) * ND_BINS;
        let cross: f64 = b.values[row..row + ND_BINS].iter().sum();
        let u = (-0.05f64 / 0.005).asinh() / (200f64).asinh();
        let k = coord(u, -1.0, 1.0, ND_BINS).floor() as usize;
        assert!((b.values[row + k] + b.values[row + k + 1] - cross).abs() < 1e-12);
        assert!(k < ND_BINS / 2, "negative: outward normals");
        // 25 x 25 x 2 cross pairs of 50 x 49 ordered pairs.
        assert!((cross - 1250.0 / 2450.0).abs() < 1e-12, "{cross}");
        // The rest is coplanar pairs within a plate: angle 0, R_nd 0.
        let same = b.values[ND_BINS / 2];
        assert!((same - 1200.0 / 2450.0).abs() < 1e-12, "{same}");
    }

    #[test]
    fn histograms_do_not_change_under_a_rigid_motion() {
        let t = plates(Some([200.0, 30.0, 30.0]));
        let a = relation_histograms(&t, &HistogramParams::default()).unwrap();
        let pose = Isometry3::new(Vector3::new(0.3, -0.1, 0.8), Vector3::new(0.4, 1.1, -0.3));
        let b = combined_relation_histograms(&[(&t, pose)], &HistogramParams::default()).unwrap();
        assert!(a.has_color && b.has_color);
        assert_eq!(a.blocks.len(), 5);
        let d = histogram_distance(&a, &b);
        assert!(d < 1e-9, "distance {d}");
        let hs = a.block(BlockKind::HueVsSaturation).unwrap();
        // Red-ish, saturation 0.85: hue bin 0, saturation between bins 6 and 7.
        assert!((hs.values[6] + hs.values[7] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn too_few_texlets_and_bad_parameters_are_errors() {
        let t = plates(None);
        assert!(matches!(
            relation_histograms(&t[..3], &HistogramParams::default()),
            Err(EcvError::TooFewTexlets {
                found: 3,
                needed: 8
            })
        ));
        let p = HistogramParams {
            length_scale_m: f64::NAN,
            ..Default::default()
        };
        assert!(matches!(
            relation_histograms(&t, &p),
            Err(EcvError::InvalidParameter {
                name: "length_scale_m",
                ..
            })
        ));
    }

    #[test]
    fn subsampling_keeps_the_cap_and_is_seeded() {
        let t = plates(None);
        let p = HistogramParams {
            max_texlets: 20,
            ..Default::default()
        };
        let a = relation_histograms(&t, &p).unwrap();
        let b = relation_histograms(&t, &p).unwrap();
        assert_eq!(a.texlets, 20);
        assert_eq!(a.texlets_available, 50);
        assert_eq!(a, b);
    }

    #[test]
    fn chi_squared_is_zero_for_equal_and_one_for_disjoint() {
        assert_eq!(chi_squared(&[0.5, 0.5, 0.0], &[0.5, 0.5, 0.0]), 0.0);
        assert!((chi_squared(&[1.0, 0.0], &[0.0, 1.0]) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn length_edges_are_monotone_and_end_at_the_maximum() {
        let len = LengthAxis {
            scale: 0.005,
            umax: 200f64.asinh(),
        };
        let e = len.edges(-1.0, ND_BINS);
        assert!(e.windows(2).all(|w| w[0] < w[1]));
        assert!((e[0] + 1.0).abs() < 1e-9 && (e[ND_BINS] - 1.0).abs() < 1e-9);
        for k in 0..=ND_BINS {
            assert!((e[k] + e[ND_BINS - k]).abs() < 1e-12, "symmetric about 0");
        }
    }
}
