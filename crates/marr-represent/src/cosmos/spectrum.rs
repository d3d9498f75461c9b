//! The shape spectrum of a view and its moments (seed 001 §4.1.2 and §4.2.1; Dorai & Jain
//! 1997b).
//!
//! The spectrum `H(h)` is the histogram of the shape index over `[0, 1]` (bin 0.005), each
//! pixel weighted by its surface area and the whole divided by the visible area, so `H` is
//! the fraction of the visible surface of each shape; planar pixels (COSMOS's 2.0) are kept
//! apart as the planar fraction, so `Σ H + planar = 1`.
//!
//! The moment vector `R` has ten entries: `R_1 = Σ h H(h)` and, for `k = 2..10`, the
//! central moments `R_k = Σ (h - μ)^k H(h)` about the mean `μ = R_1 / Σ H` of the curved part,
//! as in Dorai & Jain's moment features (the mean, then the spread characteristics). Because
//! `H` is normalised by the whole visible area, a view's planar fraction scales every
//! moment; an entirely planar view has `R = 0`. A sphere view gives `R = (1, 0, ...)`, a
//! cylinder `(0.75, 0, ...)`.

/// A shape spectrum.
#[derive(Debug, Clone, PartialEq)]
pub struct Spectrum {
    /// Area fraction per bin over `[0, 1]`.
    pub bins: Vec<f64>,
    /// Area fraction of planar pixels.
    pub planar_fraction: f64,
}

/// The spectrum of per-pixel shape indices `si` (`[0, 1]`, 2.0 planar, NaN undefined) with
/// per-pixel areas `area`, in bins of `bin` (module docs). All zero for an empty view.
pub fn shape_spectrum(si: &[f64], area: &[f64], bin: f64) -> Spectrum {
    let nb = (1.0 / bin).round().max(1.0) as usize;
    let mut bins = vec![0.0; nb];
    let (mut planar, mut total) = (0.0, 0.0);
    for (&s, &a) in si.iter().zip(area) {
        if !s.is_finite() || a.is_nan() || a <= 0.0 {
            continue;
        }
        total += a;
        if s > 1.0 + 1e-9 {
            planar += a;
        } else {
            let b = ((s / bin + 1e-9) as usize).min(nb - 1);
            bins[b] += a;
        }
    }
    if total > 0.0 {
        bins.iter_mut().for_each(|b| *b /= total);
        planar /= total;
    }
    Spectrum {
        bins,
        planar_fraction: planar,
    }
}

/// The 10 moments of a spectrum (module docs); bin centres stand for their values.
pub fn moments(bins: &[f64], bin: f64) -> [f64; 10] {
    let mass: f64 = bins.iter().sum();
    let mut r = [0.0; 10];
    if mass <= 0.0 {
        return r;
    }
    let centre = |k: usize| ((k as f64 + 0.5) * bin).min(1.0);
    let m1: f64 = bins.iter().enumerate().map(|(k, h)| centre(k) * h).sum();
    r[0] = m1;
    let mu = m1 / mass;
    for (k, h) in bins.iter().enumerate() {
        let d = centre(k) - mu;
        let mut p = d;
        for m in r.iter_mut().skip(1) {
            p *= d;
            *m += p * h;
        }
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cylinder_spike_at_three_quarters() {
        let si = vec![0.75; 100];
        let s = shape_spectrum(&si, &vec![1.0; 100], 0.005);
        assert_eq!(s.bins.len(), 200);
        assert!(
            (s.bins[150] - 1.0).abs() < 1e-12,
            "all area in the 0.75 bin"
        );
        let m = moments(&s.bins, 0.005);
        assert!(
            (m[0] - 0.7525).abs() < 1e-12,
            "bin centre 0.7525, got {}",
            m[0]
        );
        assert!(m[1..].iter().all(|v| v.abs() < 1e-12));
    }

    #[test]
    fn planar_fraction_scales_the_moments() {
        let mut si = vec![0.75; 50];
        si.extend(vec![2.0; 50]);
        si.push(f64::NAN);
        let s = shape_spectrum(&si, &vec![2.0; 101], 0.005);
        assert!((s.planar_fraction - 0.5).abs() < 1e-12);
        assert!((s.bins.iter().sum::<f64>() - 0.5).abs() < 1e-12);
        let m = moments(&s.bins, 0.005);
        assert!((m[0] - 0.5 * 0.7525).abs() < 1e-12);
    }

    #[test]
    fn variance_of_two_spikes() {
        let si = [0.25, 0.75];
        let s = shape_spectrum(&si, &[1.0, 1.0], 0.005);
        let m = moments(&s.bins, 0.005);
        assert!((m[1] - 0.0625).abs() < 1e-9, "variance of +-0.25: {}", m[1]);
        assert!(m[2].abs() < 1e-12, "symmetric: no skew");
    }
}
