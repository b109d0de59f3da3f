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
    /// After [`BandedMatrix::cholesky_in_place`]: `1 / L[i][i]` (one division per row instead of
    /// one per entry; divisions are what the factorisation's dependency chain waits on).
    inv_diag: Vec<f64>,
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
            inv_diag: Vec::new(),
        }
    }

    /// Resizes to `n x n` with half bandwidth `w` and zeroes every entry (reuses the allocation).
    pub fn reset(&mut self, n: usize, w: usize) {
        self.n = n;
        self.w = w;
        self.data.clear();
        self.data.resize(n * (w + 1), 0.0);
    }

    /// Becomes a copy of `other` (reusing the allocation; the factorisation state is dropped).
    pub fn copy_from(&mut self, other: &BandedMatrix) {
        self.n = other.n;
        self.w = other.w;
        self.data.clear();
        self.data.extend_from_slice(&other.data);
        self.inv_diag.clear();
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

    /// Adds a 3x3 block with its top-left corner at (i0, j0), `i0 >= j0`: wholly (i0 > j0, the
    /// block must lie below the diagonal and inside the band) or, on the diagonal (i0 == j0),
    /// its lower triangle. Direct writes: the rod assembly adds blocks, not scalars.
    #[inline]
    pub fn add_block3(&mut self, i0: usize, j0: usize, m: &[[f64; 3]; 3]) {
        debug_assert!(i0 >= j0 && (i0 == j0 || (i0 >= j0 + 3 && i0 + 2 - j0 <= self.w)));
        let w = self.w;
        for r in 0..3 {
            let i = i0 + r;
            let row = &mut self.data[i * (w + 1)..(i + 1) * (w + 1)];
            let cmax = if i0 == j0 { r } else { 2 };
            for c in 0..=cmax {
                row[j0 + c + w - i] += m[r][c];
            }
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
    ///
    /// Row `i` of the band holds `L[i][i - w ..= i]` contiguously, so every inner product
    /// `sum_k L[i][k] L[j][k]` is a dot product of two contiguous slices, accumulated in
    /// ascending `k` (the same order, hence the same bits, as the textbook triple loop).
    pub fn cholesky_in_place(&mut self) -> Result<(), NotPositiveDefinite> {
        let (n, w) = (self.n, self.w);
        let stride = w + 1;
        self.inv_diag.clear();
        self.inv_diag.resize(n, 0.0);
        for i in 0..n {
            if w == 8 && i >= 8 {
                // The rod's case (3 unknowns per node, bending stencil of 3 nodes): a fixed-width
                // row the compiler unrolls. Same operations in the same order as the loop below.
                let (before, rest) = self.data.split_at_mut(i * 9);
                let row_i: &mut [f64; 9] = (&mut rest[..9]).try_into().expect("row of 9");
                for jj in 0..8 {
                    let j = i - 8 + jj;
                    let row_j = &before[j * 9..j * 9 + 9];
                    let mut sum = row_i[jj];
                    for t in 0..jj {
                        sum -= row_i[t] * row_j[8 - jj + t];
                    }
                    row_i[jj] = sum * self.inv_diag[j];
                }
                let mut sum = row_i[8];
                for t in 0..8 {
                    sum -= row_i[t] * row_i[t];
                }
                if sum.is_nan() || sum <= 0.0 || !sum.is_finite() {
                    return Err(NotPositiveDefinite { row: i });
                }
                let d = sum.sqrt();
                row_i[8] = d;
                self.inv_diag[i] = 1.0 / d;
                continue;
            }
            let j0 = i.saturating_sub(w);
            let (before, rest) = self.data.split_at_mut(i * stride);
            let row_i = &mut rest[..stride];
            for j in j0..=i {
                // k runs over j0.max(j - w) .. j; with j >= j0 >= i - w that is j0 .. j.
                let len = j - j0;
                // Row i entry (i, k) sits at k + w - i; row j entry (j, k) at k + w - j.
                let oi = j0 + w - i;
                let mut sum = row_i[j + w - i];
                if j == i {
                    for v in &row_i[oi..oi + len] {
                        sum -= v * v;
                    }
                    if sum.is_nan() || sum <= 0.0 || !sum.is_finite() {
                        return Err(NotPositiveDefinite { row: i });
                    }
                    let d = sum.sqrt();
                    row_i[w] = d;
                    self.inv_diag[i] = 1.0 / d;
                } else {
                    let row_j = &before[j * stride..(j + 1) * stride];
                    let oj = j0 + w - j;
                    for (a, b) in row_i[oi..oi + len].iter().zip(&row_j[oj..oj + len]) {
                        sum -= a * b;
                    }
                    row_i[j + w - i] = sum * self.inv_diag[j];
                }
            }
        }
        Ok(())
    }

    /// Solves `L L^T x = b` in place (`b` becomes `x`) with a factor from [`Self::cholesky_in_place`].
    pub fn cholesky_solve(&self, b: &mut [f64]) {
        let (n, w) = (self.n, self.w);
        let stride = w + 1;
        for i in 0..n {
            let k0 = i.saturating_sub(w);
            let row = &self.data[i * stride..(i + 1) * stride];
            let mut sum = b[i];
            for (l, x) in row[k0 + w - i..w].iter().zip(&b[k0..i]) {
                sum -= l * x;
            }
            b[i] = sum * self.inv_diag[i];
        }
        // Backward substitution column by column: once x_i is known, remove its contribution
        // from the rows above, reading row i of L contiguously.
        for i in (0..n).rev() {
            let xi = b[i] * self.inv_diag[i];
            b[i] = xi;
            let k0 = i.saturating_sub(w);
            let row = &self.data[i * stride..(i + 1) * stride];
            for (bk, l) in b[k0..i].iter_mut().zip(&row[k0 + w - i..w]) {
                *bk -= l * xi;
            }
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
