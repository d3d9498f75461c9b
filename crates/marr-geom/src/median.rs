//! Medians of `f64` samples (residuals in metres, angle errors, curvatures), in the one
//! order marr ranks floats by ([`f64::total_cmp`]).
//!
//! Of an even count the upper of the two middle values is taken, never their mean, so the
//! median is always one of the samples (a robust sigma `1.4826 * median(|r|)` is one
//! residual scaled). The averaged median of `marr-segment`'s quadric specialisation is a
//! different statistic and stays there.

/// The median of `v`: its element of rank `v.len() / 2` in the [`f64::total_cmp`] order
/// (the upper middle one of an even count); NaN when `v` is empty. Reorders `v` (an O(n)
/// selection); pass a copy to keep the order.
///
/// # Example
/// ```
/// use marr_geom::median::median_upper;
/// assert_eq!(median_upper(&mut [3.0, 1.0, 2.0]), 2.0);
/// assert_eq!(median_upper(&mut [4.0, 1.0, 3.0, 2.0]), 3.0, "upper of 2 and 3");
/// assert!(median_upper(&mut []).is_nan());
/// ```
pub fn median_upper(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let m = v.len() / 2;
    v.select_nth_unstable_by(m, f64::total_cmp);
    v[m]
}

/// [`median_upper`] of the finite values of `v` (NaN and infinities left out; NaN when
/// none is finite).
pub fn median_finite(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    median_upper(&mut v)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The selection agrees with a full sort (the old facade and ECV medians) on every
    /// length up to 40, with repeats, signed zeros and infinities.
    #[test]
    fn selection_is_the_sorted_element_of_rank_half_the_length() {
        let mut x = 0x2545_f491_4f6c_dd1du64;
        for n in 1..=40 {
            let v: Vec<f64> = (0..n)
                .map(|i| {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    match i % 11 {
                        0 => -0.0,
                        1 => f64::INFINITY,
                        _ => ((x % 9) as f64 - 4.0) * 0.25,
                    }
                })
                .collect();
            let mut sorted = v.clone();
            sorted.sort_by(f64::total_cmp);
            let m = median_upper(&mut v.clone());
            assert_eq!(m.to_bits(), sorted[n / 2].to_bits(), "n = {n}: {v:?}");
        }
    }

    #[test]
    fn finite_median_leaves_out_nan_and_infinities() {
        assert_eq!(
            median_finite(vec![f64::NAN, 5.0, f64::INFINITY, 1.0, 3.0]),
            3.0
        );
        assert!(median_finite(vec![f64::NAN, f64::NEG_INFINITY]).is_nan());
        assert!(median_finite(Vec::new()).is_nan());
    }
}
