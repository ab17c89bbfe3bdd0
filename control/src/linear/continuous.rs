//! Continuous-time SISO state space `ẋ = A x + B u`, `y = C x + D u`.

use nalgebra::linalg::balancing::balance_parlett_reinsch;
use nalgebra::{Complex, DMatrix, DVector};
use thiserror::Error;

use super::poles::{EigError, eigenvalues};

/// Why a continuous state-space model was refused or a quantity does not exist.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ContinuousSsError {
    /// The system has no state.
    #[error("field `a`: the state dimension must be at least 1")]
    Empty,
    /// A matrix does not have the shape the state dimension needs.
    #[error("field `{field}`: expected {expected} entries, got {got}")]
    Shape {
        /// Which matrix (`a`, `b`, `c`).
        field: &'static str,
        /// Expected entry count (`n * n` or `n`).
        expected: usize,
        /// Entries given.
        got: usize,
    },
    /// A coefficient is NaN or infinite.
    #[error("field `{field}`: entry {index} is not finite (allowed: any finite number)")]
    NotFinite {
        /// Which matrix.
        field: &'static str,
        /// Column-major flat index of the entry.
        index: usize,
    },
    /// `A` is singular, so the DC gain does not exist (a pole at s = 0).
    #[error("the DC gain does not exist: A is singular (pole at s = 0)")]
    PoleAtZero,
}

/// A continuous-time single-input single-output state-space model.
#[derive(Debug, Clone, PartialEq)]
pub struct ContinuousSs {
    a: DMatrix<f64>,
    b: DVector<f64>,
    c: DVector<f64>,
    d: f64,
}

fn check_finite<'a>(
    field: &'static str,
    v: impl IntoIterator<Item = &'a f64>,
) -> Result<(), ContinuousSsError> {
    match v.into_iter().position(|x| !x.is_finite()) {
        Some(index) => Err(ContinuousSsError::NotFinite { field, index }),
        None => Ok(()),
    }
}

impl ContinuousSs {
    /// Builds a model from `a` (n×n), `b` (n), `c` (n, the output row) and `d`.
    pub fn new(
        a: DMatrix<f64>,
        b: DVector<f64>,
        c: DVector<f64>,
        d: f64,
    ) -> Result<Self, ContinuousSsError> {
        let n = a.nrows();
        if n == 0 {
            return Err(ContinuousSsError::Empty);
        }
        if a.ncols() != n {
            return Err(ContinuousSsError::Shape {
                field: "a",
                expected: n * n,
                got: a.len(),
            });
        }
        for (field, v) in [("b", &b), ("c", &c)] {
            if v.len() != n {
                return Err(ContinuousSsError::Shape {
                    field,
                    expected: n,
                    got: v.len(),
                });
            }
        }
        check_finite("a", a.iter())?;
        check_finite("b", b.iter())?;
        check_finite("c", c.iter())?;
        check_finite("d", [d].iter())?;
        Ok(Self { a, b, c, d })
    }

    /// State dimension.
    pub fn order(&self) -> usize {
        self.a.nrows()
    }

    /// `A`.
    pub fn a(&self) -> &DMatrix<f64> {
        &self.a
    }

    /// `B`.
    pub fn b(&self) -> &DVector<f64> {
        &self.b
    }

    /// `C` as a column vector (the transpose of the output row).
    pub fn c(&self) -> &DVector<f64> {
        &self.c
    }

    /// The feedthrough `D`.
    pub fn d(&self) -> f64 {
        self.d
    }

    /// `C (sI - A)^-1 B + D` at a complex point; non-finite at a pole.
    pub fn eval(&self, s: Complex<f64>) -> Complex<f64> {
        let n = self.order();
        let m = DMatrix::from_fn(n, n, |i, j| {
            let diag = if i == j { s } else { Complex::new(0.0, 0.0) };
            diag - Complex::new(self.a[(i, j)], 0.0)
        });
        let rhs = self.b.map(|v| Complex::new(v, 0.0));
        match m.lu().solve(&rhs) {
            Some(x) => {
                x.iter()
                    .zip(self.c.iter())
                    .map(|(xi, ci)| xi * *ci)
                    .sum::<Complex<f64>>()
                    + self.d
            }
            None => Complex::new(f64::INFINITY, f64::NAN),
        }
    }

    /// The poles: eigenvalues of `A`, largest magnitude first.
    pub fn poles(&self) -> Result<Vec<Complex<f64>>, EigError> {
        eigenvalues(&self.a)
    }

    /// DC gain `-C A^-1 B + D`.
    pub fn dc_gain(&self) -> Result<f64, ContinuousSsError> {
        let x = self
            .a
            .clone()
            .lu()
            .solve(&self.b)
            .ok_or(ContinuousSsError::PoleAtZero)?;
        let g = self.d - self.c.dot(&x);
        if g.is_finite() {
            Ok(g)
        } else {
            Err(ContinuousSsError::PoleAtZero)
        }
    }

    /// The same system after a diagonal similarity `T⁻¹ A T` (powers of two, so
    /// exact) that equalises row and column norms of `A`.
    ///
    /// A controllable canonical form of a high-order model with coefficients
    /// spanning many decades is badly scaled; the balanced realisation keeps the
    /// transfer function and makes the matrix exponential and simulation accurate.
    pub fn balanced(&self) -> Self {
        let mut a = self.a.clone();
        let t = balance_parlett_reinsch(&mut a);
        let b = self.b.component_div(&t);
        let c = self.c.component_mul(&t);
        Self { a, b, c, d: self.d }
    }
}
