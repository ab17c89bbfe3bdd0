//! Exact solvers for tiny dense strictly convex quadratic programs.
//!
//! The constrained MPC of paper 000 (eq. 25) solves one QP per sample with a
//! handful of variables and a few dozen inequality rows. [`ActiveSetQp`] is an
//! allocation-free Goldfarb-Idnani dual active-set solver for that size;
//! [`solve_clarabel`] runs the same problem through the clarabel interior-point
//! solver and serves as the reference the active-set solver is tested against.

mod active_set;
mod reference;

pub use active_set::ActiveSetQp;
pub use reference::{ClarabelReference, clarabel_reference, solve_clarabel};

use thiserror::Error;

/// Relative asymmetry `|h_ij − h_ji| / max|h|` above which `H` is rejected.
pub const SYMMETRY_TOL: f64 = 1e-9;

/// Dense strictly convex QP: minimise ½ xᵀ H x + gᵀ x subject to A x ≤ b.
#[derive(Debug, Clone, Copy)]
pub struct QpProblem<'a> {
    /// Number of variables (at least 1).
    pub n: usize,
    /// Number of inequality rows (may be 0).
    pub m: usize,
    /// Hessian, `n*n` row-major, symmetric positive definite.
    pub h: &'a [f64],
    /// Linear term, length `n`.
    pub g: &'a [f64],
    /// Constraint matrix, `m*n` row-major.
    pub a: &'a [f64],
    /// Constraint right-hand side, length `m`.
    pub b: &'a [f64],
}

/// Outcome of one [`ActiveSetQp::solve`] call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QpStatus {
    /// `x` is the minimiser (KKT conditions hold to rounding).
    Solved,
    /// The iteration limit was hit; `x` is the last dual iterate and may violate constraints.
    IterationLimit,
    /// The constraints have no common point; `x` is the last dual iterate.
    Infeasible,
    /// The problem failed validation (sizes, non-finite data, `H` not SPD); `x` is untouched.
    /// [`ActiveSetQp::check`] names the reason.
    InvalidProblem,
}

/// Why a QP could not be accepted or solved.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum QpError {
    /// The variable count is zero.
    #[error("field `n`: 0 is not allowed (allowed: n >= 1)")]
    NoVariables,
    /// A slice does not have the length the dimensions imply.
    #[error("field `{field}`: length {got} is not allowed (allowed: {expected})")]
    Length {
        /// The offending field.
        field: &'static str,
        /// Its length.
        got: usize,
        /// The required length.
        expected: usize,
    },
    /// A dimension exceeds the solver's workspace.
    #[error(
        "field `{field}`: {got} is not allowed (allowed: {field} <= {max}, the workspace size)"
    )]
    TooLarge {
        /// `n` or `m`.
        field: &'static str,
        /// The requested size.
        got: usize,
        /// The workspace size given to [`ActiveSetQp::new`].
        max: usize,
    },
    /// An entry is NaN or infinite.
    #[error("field `{field}`: entry {index} is not finite (allowed: any finite number)")]
    NonFinite {
        /// The offending field.
        field: &'static str,
        /// Flat index of the entry.
        index: usize,
    },
    /// `H` is not symmetric.
    #[error(
        "field `h`: entries ({row},{col}) and ({col},{row}) differ by {diff:e} (allowed: <= {SYMMETRY_TOL:e} * max|h|)"
    )]
    NotSymmetric {
        /// Row of the upper-triangle entry.
        row: usize,
        /// Column of the upper-triangle entry.
        col: usize,
        /// Absolute difference.
        diff: f64,
    },
    /// `H` is not positive definite (Cholesky pivot not positive).
    #[error("field `h`: not positive definite, Cholesky pivot {pivot} is {value:e} (allowed: > 0)")]
    NotPositiveDefinite {
        /// Index of the failing pivot.
        pivot: usize,
        /// Value of the pivot before the square root.
        value: f64,
    },
    /// The constraints have no common point (reference solver).
    #[error("the constraints A x <= b have no common point")]
    Infeasible,
    /// clarabel refused the problem or ended without a solution.
    #[error("clarabel failed: {0}")]
    Clarabel(String),
}

impl QpProblem<'_> {
    /// Checks sizes, finiteness, symmetry and positive definiteness (allocates; not for the hot path).
    pub fn validate(&self) -> Result<(), QpError> {
        self.validate_shape()?;
        let mut l = vec![0.0; self.n * self.n];
        active_set::check_symmetric(self.n, self.h)?;
        active_set::cholesky(self.n, self.h, &mut l)?;
        Ok(())
    }

    /// Sizes and finiteness only; never allocates.
    pub(crate) fn validate_shape(&self) -> Result<(), QpError> {
        let (n, m) = (self.n, self.m);
        if n == 0 {
            return Err(QpError::NoVariables);
        }
        let lens = [
            ("h", self.h.len(), n * n),
            ("g", self.g.len(), n),
            ("a", self.a.len(), m * n),
            ("b", self.b.len(), m),
        ];
        for (field, got, expected) in lens {
            if got != expected {
                return Err(QpError::Length {
                    field,
                    got,
                    expected,
                });
            }
        }
        let data = [("h", self.h), ("g", self.g), ("a", self.a), ("b", self.b)];
        for (field, v) in data {
            if let Some(index) = v.iter().position(|e| !e.is_finite()) {
                return Err(QpError::NonFinite { field, index });
            }
        }
        Ok(())
    }
}
