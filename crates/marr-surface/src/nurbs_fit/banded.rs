//! Symmetric positive-definite banded systems: assembly and Cholesky solve.
//!
//! Written by hand: the least-squares normal equations of a tensor-product B-spline fit are
//! banded (half-bandwidth `p_u * n_v + p_v` in row-major control order) and nalgebra offers
//! only dense factorisations; a band Cholesky is `O(n b^2)` instead of `O(n^3)`.

/// A symmetric matrix of order `n` stored as its lower band of half-bandwidth `b`.
#[derive(Debug, Clone)]
pub(crate) struct BandMatrix {
    n: usize,
    b: usize,
    /// `data[i * (b + 1) + (i - j)]` holds `A[i][j]` for `i - b <= j <= i`.
    data: Vec<f64>,
}

impl BandMatrix {
    /// A zero matrix.
    pub(crate) fn zeros(n: usize, b: usize) -> Self {
        Self {
            n,
            b,
            data: vec![0.0; n * (b + 1)],
        }
    }

    /// Order of the matrix.
    pub(crate) fn order(&self) -> usize {
        self.n
    }

    /// Adds `x` to `A[i][j]` (and, by symmetry, `A[j][i]`); entries outside the band are
    /// ignored (callers size the band to hold every product they add).
    pub(crate) fn add(&mut self, i: usize, j: usize, x: f64) {
        let (i, j) = if i >= j { (i, j) } else { (j, i) };
        if i < self.n && i - j <= self.b {
            self.data[i * (self.b + 1) + (i - j)] += x;
        }
    }

    /// The diagonal entry `A[i][i]`.
    pub(crate) fn diag(&self, i: usize) -> f64 {
        self.data.get(i * (self.b + 1)).copied().unwrap_or(0.0)
    }

    /// In-place Cholesky factorisation `A = L L^T`; `None` when the matrix is not positive
    /// definite (a non-positive or non-finite pivot).
    pub(crate) fn cholesky(mut self) -> Option<BandCholesky> {
        let (n, b) = (self.n, self.b);
        let w = b + 1;
        for i in 0..n {
            let j0 = i.saturating_sub(b);
            for j in j0..=i {
                // s = A[i][j] - sum_k L[i][k] L[j][k], k in [max(i-b, j-b), j)
                let k0 = j0.max(j.saturating_sub(b));
                let mut s = self.data[i * w + (i - j)];
                for k in k0..j {
                    s -= self.data[i * w + (i - k)] * self.data[j * w + (j - k)];
                }
                if i == j {
                    if !(s > 0.0 && s.is_finite()) {
                        return None;
                    }
                    self.data[i * w] = s.sqrt();
                } else {
                    self.data[i * w + (i - j)] = s / self.data[j * w];
                }
            }
        }
        Some(BandCholesky { l: self })
    }
}

/// The factor of [`BandMatrix::cholesky`].
#[derive(Debug, Clone)]
pub(crate) struct BandCholesky {
    l: BandMatrix,
}

impl BandCholesky {
    /// Solves `A x = rhs` in place.
    pub(crate) fn solve_in_place(&self, rhs: &mut [f64]) {
        let (n, b) = (self.l.n, self.l.b);
        let w = b + 1;
        let d = &self.l.data;
        for i in 0..n.min(rhs.len()) {
            let mut s = rhs[i];
            for k in i.saturating_sub(b)..i {
                s -= d[i * w + (i - k)] * rhs[k];
            }
            rhs[i] = s / d[i * w];
        }
        for i in (0..n.min(rhs.len())).rev() {
            let mut s = rhs[i];
            for k in i + 1..(i + b + 1).min(n) {
                s -= d[k * w + (k - i)] * rhs[k];
            }
            rhs[i] = s / d[i * w];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn band_solve_matches_dense() {
        let n = 30;
        let b = 4;
        let mut a = BandMatrix::zeros(n, b);
        let mut dense = nalgebra::DMatrix::<f64>::zeros(n, n);
        for i in 0..n {
            for j in i.saturating_sub(b)..=i {
                let x = if i == j {
                    10.0 + i as f64 * 0.1
                } else {
                    ((i * 7 + j * 3) % 5) as f64 * 0.3 - 0.6
                };
                a.add(i, j, x);
                dense[(i, j)] = x;
                dense[(j, i)] = x;
            }
        }
        let rhs: Vec<f64> = (0..n).map(|i| (i as f64).sin()).collect();
        let want = dense
            .cholesky()
            .expect("SPD")
            .solve(&nalgebra::DVector::from_vec(rhs.clone()));
        let mut got = rhs;
        a.cholesky().expect("SPD").solve_in_place(&mut got);
        for i in 0..n {
            assert!(
                (got[i] - want[i]).abs() < 1e-12,
                "x[{i}] {} vs {}",
                got[i],
                want[i]
            );
        }
    }
}
