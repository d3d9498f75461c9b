//! Robust tangent planes by the minimum covariance determinant (MCD) estimator.
//!
//! V. Koivunen and J.-M. Vezien, *Machine Vision Tools for CAGD*, §3.3, eq. 3: the tangent
//! plane of a neighbourhood of `N` points is taken from the covariance of the
//! `h = floor(N/2) + 1` points whose covariance has the smallest determinant; the normal is
//! its smallest eigenvector. The search follows FAST-MCD (P. J. Rousseeuw and K. Van
//! Driessen, *A fast algorithm for the minimum covariance determinant estimator*,
//! Technometrics 41(3), 1999): random elemental starts of `p + 1 = 4` points, two C-steps
//! each ("concentration": keep the `h` points of smallest Mahalanobis distance under the
//! current mean and covariance, refit; the determinant never increases), then the best few
//! candidates are iterated until the determinant stops decreasing.
//!
//! The random generator is a hand-written SplitMix64 (five lines, no allocation, seeded per
//! point from `(seed, point index)` so results do not depend on the thread count).

use crate::eigen::{symmetric_eigen3_parts, Eigen3};
use nalgebra::Vector3;

/// SplitMix64 (Steele, Lea and Flood 2014): tiny, fast, statistically sound for sampling.
#[derive(Debug, Clone)]
pub(crate) struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator for point `index` under the user seed `seed`.
    pub(crate) fn for_point(seed: u64, index: u64) -> Self {
        let mut g = SplitMix64(seed ^ index.wrapping_mul(0xD1B5_4A32_D192_ED03));
        g.next_u64();
        g
    }

    pub(crate) fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform integer in `0..n` (`n > 0`), by Lemire's multiply-shift.
    pub(crate) fn below(&mut self, n: usize) -> usize {
        ((self.next_u64() as u128 * n as u128) >> 64) as usize
    }
}

/// Running first and second moments of offsets (from a fixed origin).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Moments {
    pub(crate) n: usize,
    s: [f64; 3],
    ss: [f64; 6],
}

impl Moments {
    #[inline]
    pub(crate) fn add(&mut self, d: &Vector3<f64>) {
        self.n += 1;
        self.s[0] += d.x;
        self.s[1] += d.y;
        self.s[2] += d.z;
        self.ss[0] += d.x * d.x;
        self.ss[1] += d.x * d.y;
        self.ss[2] += d.x * d.z;
        self.ss[3] += d.y * d.y;
        self.ss[4] += d.y * d.z;
        self.ss[5] += d.z * d.z;
    }

    /// Mean offset and the eigen-decomposition of the (1/n-normalised) covariance.
    #[inline]
    pub(crate) fn finish(&self) -> (Vector3<f64>, Eigen3) {
        let inv = 1.0 / self.n.max(1) as f64;
        let m = Vector3::new(self.s[0] * inv, self.s[1] * inv, self.s[2] * inv);
        let e = symmetric_eigen3_parts(
            self.ss[0] * inv - m.x * m.x,
            self.ss[1] * inv - m.x * m.y,
            self.ss[2] * inv - m.x * m.z,
            self.ss[3] * inv - m.y * m.y,
            self.ss[4] * inv - m.y * m.z,
            self.ss[5] * inv - m.z * m.z,
        );
        (m, e)
    }
}

/// Per-thread scratch space of the MCD search (reused: no allocation per point).
#[derive(Debug, Default)]
pub(crate) struct McdScratch {
    order: Vec<(f64, u32)>,
    perm: Vec<u32>,
}

/// A candidate fit: mean, eigen-decomposition and determinant of its h-subset covariance.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    mean: Vector3<f64>,
    eig: Eigen3,
    det: f64,
}

fn det_of(e: &Eigen3) -> f64 {
    e.values.iter().map(|v| v.max(0.0)).product()
}

fn fit(pts: &[Vector3<f64>], subset: impl Iterator<Item = usize>) -> Candidate {
    let mut m = Moments::default();
    for i in subset {
        m.add(&pts[i]);
    }
    let (mean, eig) = m.finish();
    Candidate {
        mean,
        eig,
        det: det_of(&eig),
    }
}

/// One concentration step: the `h` points nearest in Mahalanobis distance, refitted.
fn c_step(pts: &[Vector3<f64>], h: usize, c: &Candidate, s: &mut McdScratch) -> Candidate {
    let l = c.eig.values;
    // Regularise (near-)singular covariances: an exact planar fit gives λ0 = 0.
    let floor = (l[2].abs() * 1e-12).max(f64::MIN_POSITIVE);
    let inv = [
        1.0 / l[0].max(floor),
        1.0 / l[1].max(floor),
        1.0 / l[2].max(floor),
    ];
    let v = c.eig.vectors;
    s.order.clear();
    s.order.extend(pts.iter().enumerate().map(|(i, p)| {
        let d = p - c.mean;
        let (a, b, e) = (v[0].dot(&d), v[1].dot(&d), v[2].dot(&d));
        (a * a * inv[0] + b * b * inv[1] + e * e * inv[2], i as u32)
    }));
    if h < s.order.len() {
        s.order
            .select_nth_unstable_by(h - 1, |x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
    }
    let order = std::mem::take(&mut s.order);
    let out = fit(pts, order[..h].iter().map(|&(_, i)| i as usize));
    s.order = order;
    out
}

/// Parameters of the MCD search, already validated by the caller.
#[derive(Debug, Clone, Copy)]
pub(crate) struct McdConfig {
    pub(crate) h_fraction: f64,
    pub(crate) starts: usize,
    pub(crate) keep: usize,
    pub(crate) max_c_steps: usize,
}

/// Result of the MCD search on one neighbourhood.
#[derive(Debug, Clone, Copy)]
pub(crate) struct McdFit {
    /// Mean offset of the final h-subset.
    #[allow(dead_code)]
    pub(crate) mean: Vector3<f64>,
    /// Eigen-decomposition of its covariance.
    pub(crate) eig: Eigen3,
    /// Its size.
    pub(crate) h: usize,
}

/// MCD tangent plane of `pts` (offsets from any origin). Needs `pts.len() >= 3`.
pub(crate) fn mcd_fit(
    pts: &[Vector3<f64>],
    cfg: &McdConfig,
    rng: &mut SplitMix64,
    s: &mut McdScratch,
) -> McdFit {
    let n = pts.len();
    let h = (((n as f64) * cfg.h_fraction).floor() as usize + 1).clamp(3.min(n), n);
    if h >= n || n < 5 {
        let c = fit(pts, 0..n);
        return McdFit {
            mean: c.mean,
            eig: c.eig,
            h: n,
        };
    }
    // Elemental starts + two C-steps each; keep the best `keep` (smallest determinant).
    let mut best: [Option<Candidate>; 8] = [None; 8];
    let keep = cfg.keep.clamp(1, best.len());
    for _ in 0..cfg.starts {
        s.perm.clear();
        s.perm.extend(0..n as u32);
        for j in 0..4 {
            let r = j + rng.below(n - j);
            s.perm.swap(j, r);
        }
        let perm = std::mem::take(&mut s.perm);
        let mut c = fit(pts, perm[..4].iter().map(|&i| i as usize));
        s.perm = perm;
        for _ in 0..2 {
            c = c_step(pts, h, &c, s);
        }
        // Insert into the sorted best list.
        let mut cand = Some(c);
        for slot in best.iter_mut().take(keep) {
            match (slot.as_ref(), cand) {
                (None, _) => {
                    *slot = cand.take();
                    break;
                }
                (Some(b), Some(cc)) if cc.det < b.det => {
                    cand = slot.replace(cc);
                }
                _ => {}
            }
        }
    }
    let mut winner: Option<Candidate> = None;
    for c0 in best.iter().take(keep).flatten() {
        let mut c = *c0;
        for _ in 0..cfg.max_c_steps {
            if c.det <= 0.0 {
                break; // exact fit: h points on a plane
            }
            let next = c_step(pts, h, &c, s);
            let improved = next.det < c.det * (1.0 - 1e-12);
            if next.det <= c.det {
                c = next;
            }
            if !improved {
                break;
            }
        }
        if winner.is_none_or(|w| c.det < w.det) {
            winner = Some(c);
        }
    }
    let c = winner.unwrap_or_else(|| fit(pts, 0..n));
    McdFit {
        mean: c.mean,
        eig: c.eig,
        h,
    }
}
