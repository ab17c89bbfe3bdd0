//! Discrete-time SISO state space `x(k+1) = A x(k) + B u(k)`, `y(k) = C x(k) + D u(k)`.

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

/// Why a state-space model was refused.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum SsError {
    /// A matrix does not have the shape the state dimension needs.
    #[error("field `{field}`: expected {expected}, got {got}")]
    Shape {
        /// Which matrix (`a`, `b`, `c`).
        field: &'static str,
        /// What was expected, in words.
        expected: String,
        /// What was given, in words.
        got: String,
    },
    /// A coefficient is NaN or infinite.
    #[error("field `{field}`: entry {index} is not finite (allowed: any finite number)")]
    NotFinite {
        /// Which matrix.
        field: &'static str,
        /// Flat index of the entry.
        index: usize,
    },
    /// The sample time is not a positive finite number.
    #[error("field `ts_s`: {0} is not allowed (allowed: finite and > 0)")]
    SampleTime(f64),
    /// The system has no state.
    #[error("field `a`: the state dimension must be at least 1")]
    Empty,
    /// `I - A` is singular, so the DC gain does not exist (a pole at z = 1).
    #[error("the DC gain does not exist: I - A is singular (pole at z = 1)")]
    PoleAtOne,
}

/// A discrete-time single-input single-output state-space model.
///
/// Matrices are stored flat and row-major so that a simulation step does no
/// allocation and no bounds-checked indexing in its inner loops.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscreteSs {
    n: usize,
    a: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
    d: f64,
    ts_s: f64,
}

/// The state vector of a [`DiscreteSs`], kept apart from the model so that it can
/// be saved, restored and cloned without copying the matrices.
#[derive(Debug, Clone, PartialEq)]
pub struct SsState {
    /// `x(k)`.
    pub x: Vec<f64>,
    scratch: Vec<f64>,
}

fn check_finite(field: &'static str, v: &[f64]) -> Result<(), SsError> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(SsError::NotFinite { field, index }),
        None => Ok(()),
    }
}

impl DiscreteSs {
    /// Builds a model from `a` as rows, `b` and `c` as flat vectors, scalar `d`, sample time `ts_s`.
    pub fn new(
        a: Vec<Vec<f64>>,
        b: Vec<f64>,
        c: Vec<f64>,
        d: f64,
        ts_s: f64,
    ) -> Result<Self, SsError> {
        let n = a.len();
        if n == 0 {
            return Err(SsError::Empty);
        }
        if let Some((i, row)) = a.iter().enumerate().find(|(_, r)| r.len() != n) {
            return Err(SsError::Shape {
                field: "a",
                expected: format!("{n} rows of {n} entries"),
                got: format!("row {i} has {} entries", row.len()),
            });
        }
        let flat: Vec<f64> = a.into_iter().flatten().collect();
        Self::from_flat(n, flat, b, c, d, ts_s)
    }

    /// Builds a model from a row-major flat `a` of `n * n` entries.
    pub fn from_flat(
        n: usize,
        a: Vec<f64>,
        b: Vec<f64>,
        c: Vec<f64>,
        d: f64,
        ts_s: f64,
    ) -> Result<Self, SsError> {
        if n == 0 {
            return Err(SsError::Empty);
        }
        if a.len() != n * n {
            return Err(SsError::Shape {
                field: "a",
                expected: format!("{} entries ({n} x {n})", n * n),
                got: format!("{} entries", a.len()),
            });
        }
        for (field, v) in [("b", &b), ("c", &c)] {
            if v.len() != n {
                return Err(SsError::Shape {
                    field,
                    expected: format!("{n} entries"),
                    got: format!("{} entries", v.len()),
                });
            }
        }
        check_finite("a", &a)?;
        check_finite("b", &b)?;
        check_finite("c", &c)?;
        check_finite("d", &[d])?;
        if !(ts_s.is_finite() && ts_s > 0.0) {
            return Err(SsError::SampleTime(ts_s));
        }
        Ok(Self {
            n,
            a,
            b,
            c,
            d,
            ts_s,
        })
    }

    /// Builds a model from nalgebra matrices (`a` n×n, `b` n×1, `c` 1×n).
    pub fn from_matrices(
        a: &DMatrix<f64>,
        b: &DVector<f64>,
        c: &DVector<f64>,
        d: f64,
        ts_s: f64,
    ) -> Result<Self, SsError> {
        let n = a.nrows();
        let mut flat = Vec::with_capacity(n * a.ncols());
        for i in 0..n {
            for j in 0..a.ncols() {
                flat.push(a[(i, j)]);
            }
        }
        Self::from_flat(
            n,
            flat,
            b.iter().copied().collect(),
            c.iter().copied().collect(),
            d,
            ts_s,
        )
    }

    /// State dimension.
    pub fn order(&self) -> usize {
        self.n
    }

    /// Sample time in seconds.
    pub fn ts_s(&self) -> f64 {
        self.ts_s
    }

    /// `A` as an nalgebra matrix.
    pub fn a(&self) -> DMatrix<f64> {
        DMatrix::from_row_slice(self.n, self.n, &self.a)
    }

    /// `B` as a column vector.
    pub fn b(&self) -> DVector<f64> {
        DVector::from_column_slice(&self.b)
    }

    /// `C` as a column vector (the transpose of the output row).
    pub fn c(&self) -> DVector<f64> {
        DVector::from_column_slice(&self.c)
    }

    /// The feedthrough `D`.
    pub fn d(&self) -> f64 {
        self.d
    }

    /// `A` row-major, flat.
    pub fn a_flat(&self) -> &[f64] {
        &self.a
    }

    /// `B`, flat.
    pub fn b_flat(&self) -> &[f64] {
        &self.b
    }

    /// `C`, flat.
    pub fn c_flat(&self) -> &[f64] {
        &self.c
    }

    /// A zero state `x(0) = 0`.
    pub fn zero_state(&self) -> SsState {
        SsState {
            x: vec![0.0; self.n],
            scratch: vec![0.0; self.n],
        }
    }

    /// `C x(k)`: the output before the input of sample k is known (the strictly proper part).
    #[inline]
    pub fn output_strict(&self, s: &SsState) -> f64 {
        dot(&self.c, &s.x)
    }

    /// One sample: returns `y(k) = C x(k) + D u(k)` and advances the state to `x(k+1)`.
    #[inline]
    pub fn step(&self, s: &mut SsState, u: f64) -> f64 {
        let y = dot(&self.c, &s.x) + self.d * u;
        self.advance(s, u);
        y
    }

    /// Advances `x(k) -> x(k+1) = A x(k) + B u(k)` without forming the output.
    #[inline]
    pub fn advance(&self, s: &mut SsState, u: f64) {
        let n = self.n;
        for ((out, row), bi) in s
            .scratch
            .iter_mut()
            .zip(self.a.chunks_exact(n))
            .zip(&self.b)
        {
            *out = dot(row, &s.x) + bi * u;
        }
        std::mem::swap(&mut s.x, &mut s.scratch);
    }

    /// Simulates from zero state: `y(k)` for every `u(k)` (MATLAB's `dlsim`).
    pub fn dlsim(&self, u: &[f64]) -> Vec<f64> {
        let mut s = self.zero_state();
        u.iter().map(|&uk| self.step(&mut s, uk)).collect()
    }

    /// DC gain `C (I - A)^-1 B + D`.
    pub fn dc_gain(&self) -> Result<f64, SsError> {
        let m = DMatrix::identity(self.n, self.n) - self.a();
        let x = m.lu().solve(&self.b()).ok_or(SsError::PoleAtOne)?;
        let g = self.c().dot(&x) + self.d;
        if g.is_finite() {
            Ok(g)
        } else {
            Err(SsError::PoleAtOne)
        }
    }
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
