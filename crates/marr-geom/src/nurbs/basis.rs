//! B-spline basis functions by the Cox-de Boor recursion (The NURBS Book, A2.1-A2.3) and
//! knot-vector validation.

use crate::GeomError;

/// Checks a knot vector for `count` control points of degree `degree`.
///
/// Rules: length `count + degree + 1`, every knot finite, non-decreasing, interior knot
/// multiplicity `<= degree`, end-knot multiplicity `<= degree + 1`, non-empty domain
/// `knots[degree] < knots[count]`.
///
/// # Errors
/// [`GeomError::InvalidKnotVector`] naming `direction` and the first broken rule, or
/// [`GeomError::InvalidParameter`] for a degree of 0 or too few control points.
pub fn validate_knots(
    direction: &'static str,
    degree: usize,
    count: usize,
    knots: &[f64],
) -> Result<(), GeomError> {
    let bad = |reason: String| GeomError::InvalidKnotVector { direction, reason };
    if degree == 0 || degree > MAX_DEGREE {
        return Err(GeomError::InvalidParameter {
            name: "degree",
            reason: format!("degree {degree} in {direction} must be in 1..={MAX_DEGREE}"),
        });
    }
    if count < degree + 1 {
        return Err(GeomError::InvalidParameter {
            name: "control",
            reason: format!(
                "{count} control points in {direction} cannot carry degree {degree} (need {})",
                degree + 1
            ),
        });
    }
    let expected = count + degree + 1;
    if knots.len() != expected {
        return Err(bad(format!(
            "has {} knots, but {count} control points of degree {degree} need {expected}",
            knots.len()
        )));
    }
    if let Some(i) = knots.iter().position(|k| !k.is_finite()) {
        return Err(bad(format!("knot {i} is not finite")));
    }
    if let Some(i) = knots.windows(2).position(|w| w[1] < w[0]) {
        return Err(bad(format!(
            "knots decrease at index {}: {} > {}",
            i + 1,
            knots[i],
            knots[i + 1]
        )));
    }
    let first = knots[0];
    let last = knots[knots.len() - 1];
    let mut i = 0;
    while i < knots.len() {
        let mut j = i;
        while j + 1 < knots.len() && knots[j + 1] == knots[i] {
            j += 1;
        }
        let mult = j - i + 1;
        let at_end = knots[i] == first || knots[i] == last;
        let limit = if at_end { degree + 1 } else { degree };
        if mult > limit {
            return Err(bad(format!(
                "knot {} has multiplicity {mult} > {limit}{}",
                knots[i],
                if at_end { " (end knot)" } else { "" }
            )));
        }
        i = j + 1;
    }
    if knots[degree] >= knots[count] {
        return Err(bad(format!(
            "empty domain [{}, {}]",
            knots[degree], knots[count]
        )));
    }
    Ok(())
}

/// Highest degree accepted (keeps the fixed-size work arrays small).
pub const MAX_DEGREE: usize = 15;

/// The knot span index `i` with `knots[i] <= u < knots[i+1]` (A2.1), clamped to the
/// domain `[knots[degree], knots[count]]`; `u = knots[count]` maps to the last non-empty
/// span. A NaN `u` maps to the first span (results are then NaN through the caller).
pub fn find_span(degree: usize, count: usize, knots: &[f64], u: f64) -> usize {
    let n = count - 1;
    if u.is_nan() || u <= knots[degree] {
        // The first non-empty span at or after `degree`.
        let mut s = degree;
        while s < n && knots[s + 1] <= knots[degree] {
            s += 1;
        }
        return s;
    }
    if u >= knots[n + 1] {
        let mut s = n;
        while s > degree && knots[s] >= knots[n + 1] {
            s -= 1;
        }
        return s;
    }
    let (mut lo, mut hi) = (degree, n + 1);
    while hi - lo > 1 {
        let mid = (lo + hi) / 2;
        if u < knots[mid] {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    lo
}

/// Largest degree [`ders_basis_2`] handles on the stack.
pub const STACK_MAX_DEGREE: usize = 7;

/// [`ders_basis`] with `nd = 2` for `degree <= STACK_MAX_DEGREE`, in fixed-size arrays: the
/// same computation ([`ders_basis_into`]) without the 15 or so heap allocations per call
/// that made `malloc`/`free` 45 % of a NURBS fit's profile (`marr fit-surface` on bun000).
/// `out[k][j]` for `j <= degree`; `None` for a larger degree.
pub fn ders_basis_2(
    span: usize,
    u: f64,
    degree: usize,
    knots: &[f64],
) -> Option<[[f64; STACK_MAX_DEGREE + 1]; 3]> {
    const M: usize = STACK_MAX_DEGREE + 1;
    if degree > STACK_MAX_DEGREE {
        return None;
    }
    let mut work = [0.0f64; M * M + 4 * M];
    let mut flat = [0.0f64; 3 * M];
    ders_basis_into(span, u, degree, 2, knots, M, &mut work, &mut flat);
    let mut out = [[0.0f64; M]; 3];
    for (k, row) in out.iter_mut().enumerate() {
        row.copy_from_slice(&flat[k * M..(k + 1) * M]);
    }
    Some(out)
}

/// Algorithm A2.3 into caller storage with row stride `m >= degree + 1`: `work` holds
/// `ndu` (`m * m`), `a` (`2 m`), `left` and `right` (`m` each); `ders` (`(nd + 1) m`)
/// receives `ders[k * m + j]`.
#[allow(clippy::too_many_arguments)]
fn ders_basis_into(
    span: usize,
    u: f64,
    degree: usize,
    nd: usize,
    knots: &[f64],
    m: usize,
    work: &mut [f64],
    ders: &mut [f64],
) {
    let p = degree;
    let (ndu, rest) = work.split_at_mut(m * m);
    let (a, rest) = rest.split_at_mut(2 * m);
    let (left, right) = rest.split_at_mut(m);
    ndu[0] = 1.0;
    for j in 1..=p {
        left[j] = u - knots[span + 1 - j];
        right[j] = knots[span + j] - u;
        let mut saved = 0.0;
        for r in 0..j {
            ndu[j * m + r] = right[r + 1] + left[j - r];
            let temp = ndu[r * m + j - 1] / ndu[j * m + r];
            ndu[r * m + j] = saved + right[r + 1] * temp;
            saved = left[j - r] * temp;
        }
        ndu[j * m + j] = saved;
    }
    let nd_eff = nd.min(p);
    for j in 0..=p {
        ders[j] = ndu[j * m + p];
    }
    for r in 0..=p {
        let (mut s1, mut s2) = (0usize, m);
        a[0] = 1.0;
        for k in 1..=nd_eff {
            let mut d = 0.0;
            let rk = r as isize - k as isize;
            let pk = p - k;
            if r >= k {
                a[s2] = a[s1] / ndu[(pk + 1) * m + rk as usize];
                d = a[s2] * ndu[rk as usize * m + pk];
            }
            let j1 = if rk >= -1 { 1 } else { (-rk) as usize };
            let j2 = if (r as isize - 1) <= pk as isize {
                k - 1
            } else {
                p - r
            };
            for j in j1..=j2 {
                let idx = (rk + j as isize) as usize;
                a[s2 + j] = (a[s1 + j] - a[s1 + j - 1]) / ndu[(pk + 1) * m + idx];
                d += a[s2 + j] * ndu[idx * m + pk];
            }
            if r <= pk {
                a[s2 + k] = -a[s1 + k - 1] / ndu[(pk + 1) * m + r];
                d += a[s2 + k] * ndu[r * m + pk];
            }
            ders[k * m + r] = d;
            std::mem::swap(&mut s1, &mut s2);
        }
    }
    let mut fac = p as f64;
    for k in 1..=nd_eff {
        for v in ders[k * m..k * m + p + 1].iter_mut() {
            *v *= fac;
        }
        fac *= (p - k) as f64;
    }
}

/// Basis functions and their derivatives up to order `nd` at `u` in span `span` (A2.3):
/// `out[k][j]` is the k-th derivative of `N_{span-degree+j, degree}(u)`.
pub fn ders_basis(span: usize, u: f64, degree: usize, nd: usize, knots: &[f64]) -> Vec<Vec<f64>> {
    let m = degree + 1;
    let mut work = vec![0.0; m * m + 4 * m];
    let mut flat = vec![0.0; (nd + 1) * m];
    ders_basis_into(span, u, degree, nd, knots, m, &mut work, &mut flat);
    flat.chunks(m).map(<[f64]>::to_vec).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stack_basis_equals_the_heap_one() {
        let knots = [0.0, 0.0, 0.0, 0.0, 0.3, 0.5, 0.5, 1.0, 1.0, 1.0, 1.0];
        for p in 1..=3 {
            let kn: Vec<f64> = knots[3 - p..knots.len() - (3 - p)].to_vec();
            let n = kn.len() - p - 2;
            for k in 0..=50 {
                let u = k as f64 / 50.0;
                let s = find_span(p, n, &kn, u);
                let a = ders_basis(s, u, p, 2, &kn);
                let b = ders_basis_2(s, u, p, &kn).unwrap();
                for d in 0..=2 {
                    for j in 0..=p {
                        assert_eq!(
                            a[d][j].to_bits(),
                            b[d][j].to_bits(),
                            "p {p} u {u} d {d} j {j}"
                        );
                    }
                }
            }
        }
        assert!(ders_basis_2(0, 0.5, STACK_MAX_DEGREE + 1, &knots).is_none());
    }

    #[test]
    fn partition_of_unity_and_derivative_sum_zero() {
        let knots = [0.0, 0.0, 0.0, 0.0, 0.3, 0.5, 0.5, 1.0, 1.0, 1.0, 1.0];
        let (p, n) = (3, 7);
        for k in 0..=100 {
            let u = k as f64 / 100.0;
            let s = find_span(p, n, &knots, u);
            let d = ders_basis(s, u, p, 2, &knots);
            let s0: f64 = d[0].iter().sum();
            let s1: f64 = d[1].iter().sum();
            assert!((s0 - 1.0).abs() < 1e-14, "sum N = {s0} at u={u}");
            assert!(s1.abs() < 1e-11, "sum N' = {s1} at u={u}");
        }
    }
}
