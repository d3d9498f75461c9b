//! EGI-based orientation estimation (seed 000 EGI property 5: the EGI "allows us to
//! determine the object's orientation before knowing its position").
//!
//! The score of a rotation `R` (taking object `a` to object `b`) is a smoothed correlation of
//! the two EGIs at one level: every non-empty cell is represented by its mean normal (mass
//! vector direction) and its weight as a fraction of the total mass, and
//! `S(R) = sum_i sum_j wa_i wb_j exp(kappa (R da_i . db_j - 1))`, a von Mises-Fisher kernel of
//! width `sigma = kernel_width * cell size` (`kappa = 1 / sigma^2`), which is the cell-by-cell
//! correlation `sum_c w_a(c) w_b(R c)` with the cell boundaries blurred so that it varies
//! smoothly with `R`.
//!
//! The search runs coarse to fine: `coarse_samples` rotations spread uniformly over SO(3)
//! (a super-Fibonacci spiral, Alexa, CVPR 2022) scored at `coarse_level`; the best distinct
//! `candidates` are refined by a pattern search (rotations by `+-step` about the three axes,
//! the step halved when nothing improves) at each level down to `fine_level`, keeping half of
//! the candidates per level. The answer is the best at the finest level.

use super::{cell_count, EgiError, ExtendedGaussianImage, Icosphere};
use marr_geom::{UnitQuaternion, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Parameters of [`estimate_rotation`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EgiAlignParams {
    /// Level of the global search. Default 1 (80 cells): the seed's pyramid is searched from
    /// coarse to fine; level 0's 63 deg cells are too coarse to separate a box's faces.
    pub coarse_level: usize,
    /// Finest level refined; `None` = the finest level both EGIs hold.
    pub fine_level: Option<usize>,
    /// Rotations sampled uniformly over SO(3) at the coarse level. Default 4096 (covering
    /// radius about 12 deg, below the 18 deg kernel at level 1).
    pub coarse_samples: usize,
    /// Distinct coarse maxima refined. Default 8.
    pub candidates: usize,
    /// Kernel width as a fraction of the angular cell size of each level. Default 0.5.
    pub kernel_width: f64,
}

impl Default for EgiAlignParams {
    fn default() -> Self {
        Self {
            coarse_level: 1,
            fine_level: None,
            coarse_samples: 4096,
            candidates: 8,
            kernel_width: 0.5,
        }
    }
}

impl EgiAlignParams {
    /// Checks ranges.
    ///
    /// # Errors
    /// [`EgiError::InvalidParameter`].
    pub fn validate(&self) -> Result<(), EgiError> {
        let bad = |name, reason: &str| {
            Err(EgiError::InvalidParameter {
                name,
                reason: reason.to_string(),
            })
        };
        if self.coarse_samples == 0 || self.coarse_samples > 10_000_000 {
            return bad("coarse_samples", "must be in 1..=10,000,000");
        }
        if self.candidates == 0 {
            return bad("candidates", "must be at least 1");
        }
        if !(self.kernel_width.is_finite() && self.kernel_width > 0.0) {
            return bad("kernel_width", "must be finite and positive");
        }
        if let Some(f) = self.fine_level {
            if f < self.coarse_level {
                return bad("fine_level", "must not be below coarse_level");
            }
        }
        Ok(())
    }
}

/// Result of [`estimate_rotation`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EgiAlignment {
    /// The rotation taking object `a` onto object `b` (`b = b_from_a * a`).
    pub b_from_a: UnitQuaternion<f64>,
    /// Normalised correlation at the fine level, `S_ab / sqrt(S_aa S_bb)` in `[0, 1]` (1 for
    /// identical distributions).
    pub score: f64,
    /// Level of the final refinement.
    pub level: usize,
    /// Angular cell size (radians) of that level: the resolution the answer is good to.
    pub cell_size: f64,
    /// Score evaluations over all stages.
    pub evaluations: usize,
}

/// Non-empty cells of one level as (mean unit normal, weight / total mass).
fn entries(egi: &ExtendedGaussianImage, ico: &Icosphere, level: usize) -> Vec<(Vector3<f64>, f64)> {
    let total = egi.total_mass();
    let mut out = Vec::new();
    for c in 0..cell_count(level) {
        let w = egi.levels[level][c];
        if w <= 0.0 {
            continue;
        }
        let mv = egi.mass_vectors[level][c];
        let d = if mv.norm() > 1e-9 * w {
            mv.normalize()
        } else {
            match ico.center(level, c) {
                Ok(u) => u.into_inner(),
                Err(_) => continue,
            }
        };
        out.push((d, w / total));
    }
    out
}

struct Scorer {
    a: Vec<(Vector3<f64>, f64)>,
    b: Vec<(Vector3<f64>, f64)>,
    kappa: f64,
    cos_cut: f64,
}

impl Scorer {
    fn score(&self, r: &UnitQuaternion<f64>) -> f64 {
        let rm = r.to_rotation_matrix();
        let mut s = 0.0;
        for (da, wa) in &self.a {
            let d = rm * da;
            let mut inner = 0.0;
            for (db, wb) in &self.b {
                let t = d.dot(db);
                if t >= self.cos_cut {
                    inner += wb * (self.kappa * (t - 1.0)).exp();
                }
            }
            s += wa * inner;
        }
        s
    }
}

/// `n` rotations spread uniformly over SO(3) (super-Fibonacci spiral, Alexa 2022).
pub fn super_fibonacci_rotations(n: usize) -> Vec<UnitQuaternion<f64>> {
    let phi = 2f64.sqrt();
    let psi = 1.533_751_168_755_204_3_f64;
    let tau = std::f64::consts::TAU;
    (0..n)
        .map(|i| {
            let s = i as f64 + 0.5;
            let t = s / n as f64;
            let (r, big_r) = (t.sqrt(), (1.0 - t).sqrt());
            let (alpha, beta) = (tau * s / phi, tau * s / psi);
            UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                big_r * beta.cos(),
                r * alpha.sin(),
                r * alpha.cos(),
                big_r * beta.sin(),
            ))
        })
        .collect()
}

fn local_search(
    scorer: &Scorer,
    start: UnitQuaternion<f64>,
    start_score: f64,
    cell: f64,
    evaluations: &mut usize,
) -> (UnitQuaternion<f64>, f64) {
    let (mut r, mut best) = (start, start_score);
    let mut step = 0.5 * cell;
    let min_step = cell / 64.0;
    let axes = [Vector3::x(), Vector3::y(), Vector3::z()];
    let mut budget = 400;
    while step > min_step && budget > 0 {
        let mut improved = None;
        for ax in &axes {
            for sign in [1.0, -1.0] {
                let cand = UnitQuaternion::from_scaled_axis(ax * (sign * step)) * r;
                let s = scorer.score(&cand);
                *evaluations += 1;
                budget -= 1;
                if s > best && improved.as_ref().is_none_or(|(_, b)| s > *b) {
                    improved = Some((cand, s));
                }
            }
        }
        match improved {
            Some((c, s)) => {
                r = c;
                best = s;
            }
            None => step *= 0.5,
        }
    }
    (r, best)
}

/// Estimates the rotation that best aligns EGI `a` onto EGI `b`, coarse to fine (see the
/// module doc). For an object with rotational symmetry the answer is one of the equivalent
/// rotations.
///
/// # Errors
/// [`EgiError::EmptyImage`], [`EgiError::InvalidParameter`], [`EgiError::LevelTooHigh`] when
/// a level is missing from either EGI, [`EgiError::Malformed`].
pub fn estimate_rotation(
    a: &ExtendedGaussianImage,
    b: &ExtendedGaussianImage,
    params: &EgiAlignParams,
) -> Result<EgiAlignment, EgiError> {
    params.validate()?;
    a.validate()?;
    b.validate()?;
    let common = a.max_level.min(b.max_level);
    let fine = params.fine_level.unwrap_or(common);
    if fine > common || params.coarse_level > fine {
        return Err(EgiError::LevelTooHigh {
            level: fine.max(params.coarse_level),
            max: common,
        });
    }
    if a.total_mass() <= 0.0 || !a.total_mass().is_finite() {
        return Err(EgiError::EmptyImage { which: "first" });
    }
    if b.total_mass() <= 0.0 || !b.total_mass().is_finite() {
        return Err(EgiError::EmptyImage { which: "second" });
    }
    let ico = Icosphere::new(fine)?;
    let scorer_at = |level: usize| -> Result<(Scorer, f64), EgiError> {
        let cell = ico.angular_cell_size(level)?;
        let sigma = params.kernel_width * cell;
        Ok((
            Scorer {
                a: entries(a, &ico, level),
                b: entries(b, &ico, level),
                kappa: 1.0 / (sigma * sigma),
                cos_cut: (4.0 * sigma).min(std::f64::consts::PI).cos(),
            },
            cell,
        ))
    };
    let mut evaluations = 0;
    let (coarse, coarse_cell) = scorer_at(params.coarse_level)?;
    let samples = super_fibonacci_rotations(params.coarse_samples);
    let scores: Vec<f64> = samples.par_iter().map(|r| coarse.score(r)).collect();
    evaluations += samples.len();
    let mut order: Vec<usize> = (0..samples.len()).collect();
    order.sort_by(|&i, &j| scores[j].total_cmp(&scores[i]).then(i.cmp(&j)));
    let mut cands: Vec<(UnitQuaternion<f64>, f64)> = Vec::new();
    for &i in &order {
        if cands.len() >= params.candidates {
            break;
        }
        if cands
            .iter()
            .all(|(r, _)| r.angle_to(&samples[i]) > coarse_cell)
        {
            cands.push((samples[i], scores[i]));
        }
    }
    let mut level = params.coarse_level;
    let mut cell;
    loop {
        let (scorer, c) = if level == params.coarse_level {
            (None, coarse_cell)
        } else {
            let (s, c) = scorer_at(level)?;
            (Some(s), c)
        };
        cell = c;
        let sc = scorer.as_ref().unwrap_or(&coarse);
        let refined: Vec<(UnitQuaternion<f64>, f64, usize)> = cands
            .par_iter()
            .map(|(r, _)| {
                let mut ev = 1;
                let s0 = sc.score(r);
                let (r, s) = local_search(sc, *r, s0, cell, &mut ev);
                (r, s, ev)
            })
            .collect();
        evaluations += refined.iter().map(|x| x.2).sum::<usize>();
        let mut sorted: Vec<(UnitQuaternion<f64>, f64)> =
            refined.into_iter().map(|(r, s, _)| (r, s)).collect();
        sorted.sort_by(|x, y| y.1.total_cmp(&x.1));
        // Candidates that converged onto the same maximum count once.
        cands.clear();
        for (r, s) in sorted {
            if cands.iter().all(|(q, _)| q.angle_to(&r) > 0.5 * cell) {
                cands.push((r, s));
            }
        }
        if level == fine {
            break;
        }
        let keep = (cands.len() / 2).max(1);
        cands.truncate(keep);
        level += 1;
    }
    let (best_r, best_s) = *cands
        .first()
        .ok_or(EgiError::Malformed("no rotation candidate".into()))?;
    let (fs, _) = scorer_at(fine)?;
    let id = UnitQuaternion::identity();
    let self_score = |e: &Vec<(Vector3<f64>, f64)>| {
        Scorer {
            a: e.clone(),
            b: e.clone(),
            kappa: fs.kappa,
            cos_cut: fs.cos_cut,
        }
        .score(&id)
    };
    let (self_a, self_b) = (self_score(&fs.a), self_score(&fs.b));
    let norm = (self_a * self_b).sqrt();
    Ok(EgiAlignment {
        b_from_a: best_r,
        score: if norm > 0.0 { best_s / norm } else { 0.0 },
        level: fine,
        cell_size: cell,
        evaluations,
    })
}
