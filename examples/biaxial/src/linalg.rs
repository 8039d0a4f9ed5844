//! Banded non-symmetric matrix with an in-place LU factorization without pivoting.
//!
//! The stiffness of the structured mesh is banded (half bandwidth `b`); the tangent of a
//! granular law need not be symmetric, so the factorization is a general LU. Without pivoting the
//! band is preserved (cost `n b²`); a zero or non-finite pivot is reported as an error, on which
//! the solver cuts the load increment back.

/// Why a banded solve failed (the solver cuts the load increment back on either).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LinalgError {
    /// A zero or non-finite pivot: the matrix is singular without pivoting (or not finite).
    #[error("zero or non-finite pivot {pivot:e} at dof {dof}")]
    Pivot { pivot: f64, dof: usize },
    /// The back substitution produced a non-finite value.
    #[error("non-finite solution at dof {dof}")]
    NonFiniteSolution { dof: usize },
}

/// For the callers that still carry errors as text (the solver's `?`).
impl From<LinalgError> for String {
    fn from(e: LinalgError) -> String {
        e.to_string()
    }
}

/// `n × n` matrix stored by rows within `|i - j| <= b`.
#[derive(Clone, Debug)]
pub struct Band {
    pub n: usize,
    pub b: usize,
    a: Vec<f64>,
}

impl Band {
    pub fn zeros(n: usize, b: usize) -> Band {
        let b = b.min(n.saturating_sub(1));
        Band {
            n,
            b,
            a: vec![0.0; n * (2 * b + 1)],
        }
    }
    #[inline]
    fn idx(&self, i: usize, j: usize) -> usize {
        debug_assert!(i.abs_diff(j) <= self.b);
        i * (2 * self.b + 1) + (j + self.b - i)
    }
    #[inline]
    pub fn get(&self, i: usize, j: usize) -> f64 {
        if i.abs_diff(j) > self.b {
            0.0
        } else {
            self.a[self.idx(i, j)]
        }
    }
    #[inline]
    pub fn add(&mut self, i: usize, j: usize, v: f64) {
        let k = self.idx(i, j);
        self.a[k] += v;
    }
    #[inline]
    pub fn set(&mut self, i: usize, j: usize, v: f64) {
        let k = self.idx(i, j);
        self.a[k] = v;
    }
    /// Columns `j` with a stored entry in row `i`.
    pub fn row_range(&self, i: usize) -> std::ops::Range<usize> {
        i.saturating_sub(self.b)..(i + self.b + 1).min(self.n)
    }
    /// `y = A x` (used by the tests).
    pub fn mul(&self, x: &[f64]) -> Vec<f64> {
        (0..self.n)
            .map(|i| self.row_range(i).map(|j| self.get(i, j) * x[j]).sum())
            .collect()
    }
    /// Factorize in place and solve `A x = rhs` (rhs overwritten by x; used by the tests).
    pub fn solve(mut self, rhs: &mut [f64]) -> Result<(), LinalgError> {
        self.factor()?;
        self.solve_factored(rhs)
    }

    /// LU factorization in place (unit lower triangle below the diagonal, U on and above).
    pub fn factor(&mut self) -> Result<(), LinalgError> {
        let (n, b) = (self.n, self.b);
        for k in 0..n {
            let p = self.a[self.idx(k, k)];
            if !(p.is_finite() && p != 0.0) {
                return Err(LinalgError::Pivot { pivot: p, dof: k });
            }
            let hi = (k + b + 1).min(n);
            for i in (k + 1)..hi {
                let ik = self.idx(i, k);
                let l = self.a[ik] / p;
                self.a[ik] = l;
                if l == 0.0 {
                    continue;
                }
                for j in (k + 1)..hi {
                    let kj = self.a[self.idx(k, j)];
                    let ij = self.idx(i, j);
                    self.a[ij] -= l * kj;
                }
            }
        }
        Ok(())
    }

    /// Solve with a matrix factorized by [`Band::factor`].
    pub fn solve_factored(&self, rhs: &mut [f64]) -> Result<(), LinalgError> {
        let (n, b) = (self.n, self.b);
        for k in 0..n {
            let hi = (k + b + 1).min(n);
            let rk = rhs[k];
            if rk != 0.0 {
                for i in (k + 1)..hi {
                    rhs[i] -= self.a[self.idx(i, k)] * rk;
                }
            }
        }
        for k in (0..n).rev() {
            let hi = (k + b + 1).min(n);
            let mut s = rhs[k];
            for j in (k + 1)..hi {
                s -= self.a[self.idx(k, j)] * rhs[j];
            }
            rhs[k] = s / self.a[self.idx(k, k)];
            if !rhs[k].is_finite() {
                return Err(LinalgError::NonFiniteSolution { dof: k });
            }
        }
        Ok(())
    }
}
