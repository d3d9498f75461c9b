//! HK sign maps: the eight Besl-Jain surface types from the signs of mean (H) and Gaussian
//! (K) curvature, with the morphological hysteresis thresholding of seed 003.
//!
//! Each of H and K is labelled per pixel Negative / Zero / Positive / Unknown: `|x| <= inner`
//! is Zero, `|x| >= outer` is Positive or Negative, in between (and NaN) Unknown. The
//! Unknown pixels of each sign map are then filled by morphological dilation of the known
//! labels with a 3x3 cross structuring element (4-neighbours; the majority known label
//! wins, ties broken Zero, Positive, Negative), iterated `dilation_iterations` times. Invalid
//! pixels are never labelled. Seed 003 gives no numeric thresholds (it sets the inner one at
//! "approximately the median curvature value observed in the planar region" and the outer
//! one near the smallest curvature of the curved region); the defaults here are chosen for
//! objects of 0.1 to 1 m radius, metres, and must be scaled with the scene (H in 1/m, K in
//! 1/m^2).
//!
//! Signs follow [`crate::curvature`] (convex toward the sensor is positive), so Besl and
//! Jain's peak (`H < 0, K > 0` with their upward normal) is `H > 0, K > 0` here.

use crate::FeatureError;

/// Besl-Jain surface type of a pixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum HkClass {
    /// `H > 0, K > 0` (convex cap toward the sensor).
    Peak,
    /// `H < 0, K > 0`.
    Pit,
    /// `H > 0, K = 0` (convex cylinder).
    Ridge,
    /// `H < 0, K = 0`.
    Valley,
    /// `H = 0, K = 0`.
    Flat,
    /// `H > 0, K < 0`.
    SaddleRidge,
    /// `H < 0, K < 0`.
    SaddleValley,
    /// `H = 0, K < 0`.
    Minimal,
    /// Not determined (invalid pixel, unresolved sign, or the impossible `H = 0, K > 0`).
    Unknown,
}

impl HkClass {
    /// A distinct colour per class (RGB), for label images.
    pub fn color(&self) -> [u8; 3] {
        match self {
            HkClass::Peak => [230, 25, 75],
            HkClass::Pit => [0, 130, 200],
            HkClass::Ridge => [245, 130, 48],
            HkClass::Valley => [70, 240, 240],
            HkClass::Flat => [200, 200, 200],
            HkClass::SaddleRidge => [255, 225, 25],
            HkClass::SaddleValley => [145, 30, 180],
            HkClass::Minimal => [60, 180, 75],
            HkClass::Unknown => [0, 0, 0],
        }
    }

    /// The class from the two signs (`-1`, `0`, `+1`).
    pub fn from_signs(h: i8, k: i8) -> HkClass {
        match (h.signum(), k.signum()) {
            (1, 1) => HkClass::Peak,
            (-1, 1) => HkClass::Pit,
            (1, 0) => HkClass::Ridge,
            (-1, 0) => HkClass::Valley,
            (0, 0) => HkClass::Flat,
            (1, -1) => HkClass::SaddleRidge,
            (-1, -1) => HkClass::SaddleValley,
            (0, -1) => HkClass::Minimal,
            _ => HkClass::Unknown,
        }
    }
}

/// Sign label of one curvature value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SignLabel {
    /// Confidently negative.
    Negative,
    /// Within the inner threshold.
    Zero,
    /// Confidently positive.
    Positive,
    /// Between the thresholds, NaN, or invalid.
    Unknown,
}

impl SignLabel {
    fn sign(self) -> Option<i8> {
        match self {
            SignLabel::Negative => Some(-1),
            SignLabel::Zero => Some(0),
            SignLabel::Positive => Some(1),
            SignLabel::Unknown => None,
        }
    }
}

/// Thresholds of [`classify_hk`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HkParams {
    /// `|H| <=` this is Zero (1/m).
    pub h_inner: f64,
    /// `|H| >=` this is Positive / Negative (1/m).
    pub h_outer: f64,
    /// `|K| <=` this is Zero (1/m^2).
    pub k_inner: f64,
    /// `|K| >=` this is Positive / Negative (1/m^2).
    pub k_outer: f64,
    /// Passes of 3x3-cross dilation into Unknown pixels.
    pub dilation_iterations: usize,
}

impl Default for HkParams {
    fn default() -> Self {
        Self {
            h_inner: 0.3,
            h_outer: 0.8,
            k_inner: 1.0,
            k_outer: 3.0,
            dilation_iterations: 10,
        }
    }
}

/// Result of [`classify_hk`].
#[derive(Debug, Clone, PartialEq)]
pub struct HkMap {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Row-major surface type.
    pub classes: Vec<HkClass>,
    /// H sign map after hysteresis and dilation.
    pub h_sign: Vec<SignLabel>,
    /// K sign map after hysteresis and dilation.
    pub k_sign: Vec<SignLabel>,
}

impl HkMap {
    /// Row-major RGB bytes (3 per pixel) of the class colours.
    pub fn to_rgb(&self) -> Vec<u8> {
        self.classes.iter().flat_map(|c| c.color()).collect()
    }
}

fn hysteresis(v: &[f64], valid: &[bool], inner: f64, outer: f64) -> Vec<SignLabel> {
    v.iter()
        .zip(valid)
        .map(|(&x, &ok)| {
            if !ok || !x.is_finite() {
                SignLabel::Unknown
            } else if x.abs() <= inner {
                SignLabel::Zero
            } else if x >= outer {
                SignLabel::Positive
            } else if x <= -outer {
                SignLabel::Negative
            } else {
                SignLabel::Unknown
            }
        })
        .collect()
}

/// Fills Unknown valid pixels from their 4-neighbours, `iterations` passes.
fn dilate(labels: &mut Vec<SignLabel>, valid: &[bool], w: usize, h: usize, iterations: usize) {
    for _ in 0..iterations {
        let mut next = labels.clone();
        let mut changed = false;
        for i in 0..w * h {
            if labels[i] != SignLabel::Unknown || !valid[i] {
                continue;
            }
            let (r, c) = (i / w, i % w);
            let mut count = [0usize; 3]; // Zero, Positive, Negative
            let mut look = |j: usize| match labels[j] {
                SignLabel::Zero => count[0] += 1,
                SignLabel::Positive => count[1] += 1,
                SignLabel::Negative => count[2] += 1,
                SignLabel::Unknown => {}
            };
            if r > 0 {
                look(i - w);
            }
            if r + 1 < h {
                look(i + w);
            }
            if c > 0 {
                look(i - 1);
            }
            if c + 1 < w {
                look(i + 1);
            }
            let best = (0..3).max_by_key(|&k| (count[k], 3 - k)).unwrap_or(0);
            if count[best] > 0 {
                next[i] = [SignLabel::Zero, SignLabel::Positive, SignLabel::Negative][best];
                changed = true;
            }
        }
        *labels = next;
        if !changed {
            break;
        }
    }
}

/// Besl-Jain HK map of row-major mean and Gaussian curvature images.
///
/// # Errors
/// [`FeatureError::InvalidParameter`] for mismatched lengths or thresholds with
/// `inner > outer` or negative values.
pub fn classify_hk(
    mean: &[f64],
    gaussian: &[f64],
    valid: &[bool],
    width: usize,
    height: usize,
    params: &HkParams,
) -> Result<HkMap, FeatureError> {
    let n = width * height;
    if mean.len() != n || gaussian.len() != n || valid.len() != n {
        return Err(FeatureError::InvalidParameter {
            name: "mean/gaussian/valid",
            reason: format!(
                "need {n} values each, got {}, {}, {}",
                mean.len(),
                gaussian.len(),
                valid.len()
            ),
        });
    }
    let ok = |i: f64, o: f64| i >= 0.0 && o >= i && o.is_finite();
    if !ok(params.h_inner, params.h_outer) || !ok(params.k_inner, params.k_outer) {
        return Err(FeatureError::InvalidParameter {
            name: "thresholds",
            reason: format!("need 0 <= inner <= outer, got {params:?}"),
        });
    }
    let mut h_sign = hysteresis(mean, valid, params.h_inner, params.h_outer);
    let mut k_sign = hysteresis(gaussian, valid, params.k_inner, params.k_outer);
    dilate(
        &mut h_sign,
        valid,
        width,
        height,
        params.dilation_iterations,
    );
    dilate(
        &mut k_sign,
        valid,
        width,
        height,
        params.dilation_iterations,
    );
    let classes = h_sign
        .iter()
        .zip(&k_sign)
        .map(|(h, k)| match (h.sign(), k.sign()) {
            (Some(h), Some(k)) => HkClass::from_signs(h, k),
            _ => HkClass::Unknown,
        })
        .collect();
    Ok(HkMap {
        width,
        height,
        classes,
        h_sign,
        k_sign,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hysteresis_and_cross_dilation() {
        // 3x3: centre is between thresholds (Unknown) and its 4-neighbours are Positive.
        let h = [0.0, 1.0, 0.0, 1.0, 0.5, 1.0, 0.0, 1.0, 0.0];
        let k = [0.0; 9];
        let m = classify_hk(&h, &k, &[true; 9], 3, 3, &HkParams::default()).unwrap();
        assert_eq!(
            m.classes[4],
            HkClass::Ridge,
            "filled from the cross neighbours"
        );
        assert_eq!(m.classes[0], HkClass::Flat);
        let m0 = classify_hk(
            &h,
            &k,
            &[true; 9],
            3,
            3,
            &HkParams {
                dilation_iterations: 0,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(m0.classes[4], HkClass::Unknown);
    }
}
