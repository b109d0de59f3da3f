//! Banded symmetric positive-definite matrices and their Cholesky factorisation.
//!
//! The rod Hessian couples a node only with its two neighbours on each side (the bending stencil
//! spans three nodes), so with three unknowns per node its half bandwidth is 8. A dense solve
//! would cost O(n^3); the banded factorisation costs O(n w^2) and, being a fixed sequence of
//! plain multiplications and additions in a fixed order, is bit-identical from run to run.

/// A symmetric matrix stored as its lower band: entry (i, j) with `i - w <= j <= i`.
#[derive(Debug, Clone, Default)]
pub struct BandedMatrix {
    n: usize,
    w: usize,
    /// Row-major lower band, `(w + 1)` entries per row; entry (i, j) at `i * (w + 1) + (j + w - i)`.
    data: Vec<f64>,
}

/// Why a factorisation failed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NotPositiveDefinite {
    /// Row at which a non-positive (or non-finite) pivot appeared.
    pub row: usize,
}

impl BandedMatrix {
    /// A zero `n x n` matrix with half bandwidth `w`.
    pub fn zeros(n: usize, w: usize) -> BandedMatrix {
        BandedMatrix {
            n,
            w,
            data: vec![0.0; n * (w + 1)],
        }
    }

    /// Resizes to `n x n` with half bandwidth `w` and zeroes every entry (reuses the allocation).
    pub fn reset(&mut self, n: usize, w: usize) {
        self.n = n;
        self.w = w;
        self.data.clear();
        self.data.resize(n * (w + 1), 0.0);
    }

    /// Dimension.
    pub fn n(&self) -> usize {
        self.n
    }

    #[inline]
    fn idx(&self, i: usize, j: usize) -> usize {
        i * (self.w + 1) + (j + self.w - i)
    }

    /// Adds `v` to entry (i, j) of the symmetric matrix. Entries above the diagonal are mirrored
    /// onto the lower band; entries outside the band are a programming error and are ignored in
    /// release builds.
    #[inline]
    pub fn add(&mut self, i: usize, j: usize, v: f64) {
        let (r, c) = if i >= j { (i, j) } else { (j, i) };
        debug_assert!(r - c <= self.w, "entry outside the band");
        if r - c <= self.w {
            let k = self.idx(r, c);
            self.data[k] += v;
        }
    }

    /// Entry (i, j) of the symmetric matrix (0 outside the band).
    pub fn get(&self, i: usize, j: usize) -> f64 {
        let (r, c) = if i >= j { (i, j) } else { (j, i) };
        if r - c > self.w {
            0.0
        } else {
            self.data[self.idx(r, c)]
        }
    }

    /// Adds `v` to every diagonal entry.
    pub fn add_diagonal(&mut self, v: f64) {
        for i in 0..self.n {
            let k = self.idx(i, i);
            self.data[k] += v;
        }
    }

    /// Largest absolute diagonal entry.
    pub fn max_diagonal(&self) -> f64 {
        let mut m = 0.0f64;
        for i in 0..self.n {
            m = m.max(self.data[self.idx(i, i)].abs());
        }
        m
    }

    /// Computes `y = A x`.
    pub fn mul_vec(&self, x: &[f64], y: &mut [f64]) {
        for v in y.iter_mut() {
            *v = 0.0;
        }
        for i in 0..self.n {
            let j0 = i.saturating_sub(self.w);
            for j in j0..=i {
                let a = self.data[self.idx(i, j)];
                y[i] += a * x[j];
                if j != i {
                    y[j] += a * x[i];
                }
            }
        }
    }

    /// Factorises in place into its Cholesky factor `L` (A = L L^T), keeping the band layout.
    pub fn cholesky_in_place(&mut self) -> Result<(), NotPositiveDefinite> {
        let (n, w) = (self.n, self.w);
        for i in 0..n {
            let j0 = i.saturating_sub(w);
            for j in j0..=i {
                let mut sum = self.data[self.idx(i, j)];
                let k0 = j0.max(j.saturating_sub(w));
                for k in k0..j {
                    sum -= self.data[self.idx(i, k)] * self.data[self.idx(j, k)];
                }
                if i == j {
                    if sum.is_nan() || sum <= 0.0 || !sum.is_finite() {
                        return Err(NotPositiveDefinite { row: i });
                    }
                    let k = self.idx(i, i);
                    self.data[k] = sum.sqrt();
                } else {
                    let d = self.data[self.idx(j, j)];
                    let k = self.idx(i, j);
                    self.data[k] = sum / d;
                }
            }
        }
        Ok(())
    }

    /// Solves `L L^T x = b` in place (`b` becomes `x`) with a factor from [`Self::cholesky_in_place`].
    pub fn cholesky_solve(&self, b: &mut [f64]) {
        let (n, w) = (self.n, self.w);
        for i in 0..n {
            let mut sum = b[i];
            for k in i.saturating_sub(w)..i {
                sum -= self.data[self.idx(i, k)] * b[k];
            }
            b[i] = sum / self.data[self.idx(i, i)];
        }
        for i in (0..n).rev() {
            let mut sum = b[i];
            let k1 = (i + w).min(n - 1);
            for k in (i + 1)..=k1 {
                sum -= self.data[self.idx(k, i)] * b[k];
            }
            b[i] = sum / self.data[self.idx(i, i)];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_pentadiagonal_system_exactly_enough() {
        let n = 30;
        let mut a = BandedMatrix::zeros(n, 2);
        for i in 0..n {
            a.add(i, i, 6.0);
            if i + 1 < n {
                a.add(i + 1, i, -4.0 * 0.5);
            }
            if i + 2 < n {
                a.add(i + 2, i, 1.0);
            }
        }
        let x: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
        let mut b = vec![0.0; n];
        a.mul_vec(&x, &mut b);
        let mut f = a.clone();
        f.cholesky_in_place().unwrap();
        f.cholesky_solve(&mut b);
        for i in 0..n {
            assert!((b[i] - x[i]).abs() < 1e-12, "{i}: {} vs {}", b[i], x[i]);
        }
    }

    #[test]
    fn reports_indefinite_matrices() {
        let mut a = BandedMatrix::zeros(3, 1);
        a.add(0, 0, 1.0);
        a.add(1, 0, 2.0);
        a.add(1, 1, 1.0);
        a.add(2, 2, 1.0);
        assert_eq!(a.cholesky_in_place(), Err(NotPositiveDefinite { row: 1 }));
    }
}
