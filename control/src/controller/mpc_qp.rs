//! The constrained MPC step of 000 eq 25 as a QP in `ΔU`, solved every sample.
//!
//! With `u(k+i−1) = u(k−1) + Σ_{j≤i} Δu(k+j−1)`, eq 22 under eq 25 is
//! `min ½ΔUᵀHΔU + gᵀΔU` s.t. `[L; −L; I; −I] ΔU ≤ [u_max − u(k−1); u(k−1) − u_min;
//! Δu_max; −Δu_min]`, `L` the lower-triangular matrix of ones, with the constant
//! `H = ΦᵀQΦ + R` and `g = ΦᵀQ(F x(k) − R_s)` (eq 22 halved). Only `g` and the first
//! `2·nc` entries of `b` change per sample. The default backend is the
//! allocation-free [`ActiveSetQp`]; [`QpBackend::Clarabel`] is the interior-point
//! reference for tests (it allocates). A solve that does not end in
//! [`QpStatus::Solved`] falls back to the closed-form move clamped to the bounds
//! and is counted.

use nalgebra::DMatrix;
use thiserror::Error;

use super::mpc::dot;
use crate::qp::{ActiveSetQp, QpError, QpProblem, QpStatus, solve_clarabel};

/// Largest active-set iteration limit [`MpcConstraints::with_max_iterations`] accepts.
pub const MAX_QP_ITERATIONS: usize = 100_000;

/// Which solver handles the QP of eq 25.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum QpBackend {
    /// The allocation-free dual active-set solver, warm-started from the previous sample.
    #[default]
    ActiveSet,
    /// clarabel's interior-point method: the reference, allocates on every step.
    Clarabel,
}

/// Why [`MpcConstraints`] were refused.
#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum MpcConstraintsError {
    /// A bound is NaN or infinite.
    #[error("field `{field}`: {value} is not allowed (allowed: finite)")]
    NotFinite {
        /// `u_min`, `u_max`, `du_min` or `du_max`.
        field: &'static str,
        /// The refused value.
        value: f64,
    },
    /// The input bounds are not ordered.
    #[error("field `u_max`: {u_max} is not allowed (allowed: u_max > u_min = {u_min})")]
    InputOrder {
        /// Lower input bound.
        u_min: f64,
        /// Upper input bound.
        u_max: f64,
    },
    /// The lower move bound is positive (holding the input would be infeasible).
    #[error("field `du_min`: {0} is not allowed (allowed: du_min <= 0)")]
    DuMin(f64),
    /// The upper move bound is negative or leaves no room above `du_min`.
    #[error(
        "field `du_max`: {du_max} is not allowed (allowed: du_max >= 0 and du_max > du_min = {du_min})"
    )]
    DuMax {
        /// Lower move bound.
        du_min: f64,
        /// Upper move bound.
        du_max: f64,
    },
    /// The iteration limit is outside `1 ..= MAX_QP_ITERATIONS`.
    #[error(
        "field `max_iterations`: {0} is not allowed (allowed: 1 <= max_iterations <= {MAX_QP_ITERATIONS})"
    )]
    MaxIterations(usize),
}

/// The bounds of 000 eq 25 and the QP backend.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MpcConstraints {
    u_min: f64,
    u_max: f64,
    du_min: f64,
    du_max: f64,
    backend: QpBackend,
    max_iterations: Option<usize>,
}

impl MpcConstraints {
    /// Eq. (25) of 000: `u_min ≤ u(k+i−1) ≤ u_max`, `Δu_min ≤ Δu(k+i−1) ≤ Δu_max` for `i = 1..nc`.
    pub fn new(
        u_min: f64,
        u_max: f64,
        du_min: f64,
        du_max: f64,
    ) -> Result<Self, MpcConstraintsError> {
        for (field, value) in [
            ("u_min", u_min),
            ("u_max", u_max),
            ("du_min", du_min),
            ("du_max", du_max),
        ] {
            if !value.is_finite() {
                return Err(MpcConstraintsError::NotFinite { field, value });
            }
        }
        if u_max <= u_min {
            return Err(MpcConstraintsError::InputOrder { u_min, u_max });
        }
        if du_min > 0.0 {
            return Err(MpcConstraintsError::DuMin(du_min));
        }
        if !(du_max >= 0.0 && du_max > du_min) {
            return Err(MpcConstraintsError::DuMax { du_min, du_max });
        }
        Ok(Self {
            u_min,
            u_max,
            du_min,
            du_max,
            backend: QpBackend::ActiveSet,
            max_iterations: None,
        })
    }

    /// The same bounds solved by `backend`.
    pub fn with_backend(mut self, backend: QpBackend) -> Self {
        self.backend = backend;
        self
    }

    /// The same bounds with an explicit active-set iteration limit (default `3·(4·nc) + 10`).
    pub fn with_max_iterations(
        mut self,
        max_iterations: usize,
    ) -> Result<Self, MpcConstraintsError> {
        if !(1..=MAX_QP_ITERATIONS).contains(&max_iterations) {
            return Err(MpcConstraintsError::MaxIterations(max_iterations));
        }
        self.max_iterations = Some(max_iterations);
        Ok(self)
    }

    /// `u_min` of eq 25.
    pub fn u_min(&self) -> f64 {
        self.u_min
    }

    /// `u_max` of eq 25.
    pub fn u_max(&self) -> f64 {
        self.u_max
    }

    /// `Δu_min` of eq 25, per sample.
    pub fn du_min(&self) -> f64 {
        self.du_min
    }

    /// `Δu_max` of eq 25, per sample.
    pub fn du_max(&self) -> f64 {
        self.du_max
    }

    /// The QP backend.
    pub fn backend(&self) -> QpBackend {
        self.backend
    }
}

/// The QP data of eq 25 for one MPC, allocated once.
#[derive(Debug, Clone)]
pub(crate) struct ConstrainedQp {
    cons: MpcConstraints,
    nc: usize,
    n: usize,
    h: Vec<f64>,
    /// `ΦᵀQ`, `nc × np` row-major: the gain on `R_s` in `g`.
    g_rs: Vec<f64>,
    /// `ΦᵀQF_1`, `nc × n` row-major: the gain on `Δx̂` in `g`.
    g_dx: Vec<f64>,
    /// `ΦᵀQF_2`, length `nc`: the gain on `y` in `g`.
    g_y: Vec<f64>,
    g: Vec<f64>,
    a: Vec<f64>,
    b: Vec<f64>,
    rs: Vec<f64>,
    x: Vec<f64>,
    solver: ActiveSetQp,
    fallbacks: u64,
}

impl ConstrainedQp {
    /// `hess = ΦᵀQΦ + R`, the output weight `q0`, `phi` and `f` of eq 21, plant order `n`.
    pub(crate) fn new(
        cons: MpcConstraints,
        hess: &DMatrix<f64>,
        q0: f64,
        phi: &DMatrix<f64>,
        f: &DMatrix<f64>,
        n: usize,
    ) -> Self {
        let (np, nc) = (phi.nrows(), phi.ncols());
        let phit_q = phi.transpose() * q0;
        let phit_q_f = &phit_q * f;
        let flat = |m: &DMatrix<f64>, cols: std::ops::Range<usize>| -> Vec<f64> {
            let mut v = Vec::with_capacity(m.nrows() * cols.len());
            for i in 0..m.nrows() {
                for j in cols.clone() {
                    v.push(m[(i, j)]);
                }
            }
            v
        };
        let m = 4 * nc;
        let mut a = vec![0.0; m * nc];
        for i in 0..nc {
            for j in 0..=i {
                a[i * nc + j] = 1.0;
                a[(nc + i) * nc + j] = -1.0;
            }
            a[(2 * nc + i) * nc + i] = 1.0;
            a[(3 * nc + i) * nc + i] = -1.0;
        }
        let mut b = vec![0.0; m];
        b[2 * nc..3 * nc].fill(cons.du_max);
        b[3 * nc..].fill(-cons.du_min);
        let max_iter = cons.max_iterations.unwrap_or(3 * m + 10);
        Self {
            cons,
            nc,
            n,
            h: flat(hess, 0..nc),
            g_rs: flat(&phit_q, 0..np),
            g_dx: flat(&phit_q_f, 0..n),
            g_y: (0..nc).map(|i| phit_q_f[(i, n)]).collect(),
            g: vec![0.0; nc],
            a,
            b,
            rs: vec![0.0; np],
            x: vec![0.0; nc],
            solver: ActiveSetQp::new(nc, m, max_iter),
            fallbacks: 0,
        }
    }

    pub(crate) fn constraints(&self) -> &MpcConstraints {
        &self.cons
    }

    pub(crate) fn fallbacks(&self) -> u64 {
        self.fallbacks
    }

    pub(crate) fn last_iterations(&self) -> usize {
        match self.cons.backend {
            QpBackend::ActiveSet => self.solver.last_iterations(),
            QpBackend::Clarabel => 0,
        }
    }

    /// The move `Δu(k)` of eq 25 and the solver's status; `du_free` is eq 26's unconstrained move.
    #[inline]
    pub(crate) fn solve(
        &mut self,
        rs: &[f64],
        y: f64,
        dx: &[f64],
        u_prev: f64,
        bias: f64,
        du_free: f64,
    ) -> (f64, QpStatus) {
        let nc = self.nc;
        // A short window holds its last value, as the closed form does.
        let last = rs.last().copied().unwrap_or(0.0);
        for (i, r) in self.rs.iter_mut().enumerate() {
            *r = rs.get(i).copied().unwrap_or(last);
        }
        for (((g, grs), gdx), gy) in self
            .g
            .iter_mut()
            .zip(self.g_rs.chunks_exact(self.rs.len()))
            .zip(self.g_dx.chunks_exact(self.n))
            .zip(&self.g_y)
        {
            *g = dot(gdx, dx) + gy * y - dot(grs, &self.rs);
        }
        let lo = self.cons.u_min - bias;
        let hi = self.cons.u_max - bias;
        let (b_hi, rest) = self.b.split_at_mut(nc);
        b_hi.fill(hi - u_prev);
        rest[..nc].fill(u_prev - lo);
        let p = QpProblem {
            n: nc,
            m: 4 * nc,
            h: &self.h,
            g: &self.g,
            a: &self.a,
            b: &self.b,
        };
        let status = match self.cons.backend {
            QpBackend::ActiveSet => self.solver.solve(&p, &mut self.x),
            QpBackend::Clarabel => match solve_clarabel(&p) {
                Ok(x) if x.len() == nc => {
                    self.x.copy_from_slice(&x);
                    QpStatus::Solved
                }
                Ok(_) => QpStatus::InvalidProblem,
                Err(QpError::Infeasible) => QpStatus::Infeasible,
                Err(QpError::Clarabel(_)) => QpStatus::IterationLimit,
                Err(_) => QpStatus::InvalidProblem,
            },
        };
        if status == QpStatus::Solved {
            return (self.x[0], status);
        }
        // Fallback: the closed form, its move clamped first, then the input bounds
        // (which win when u(k−1) lies outside them, e.g. after a jump in `bias`).
        self.fallbacks += 1;
        self.solver.reset_warm_start();
        let du = du_free.clamp(self.cons.du_min, self.cons.du_max);
        let u = (u_prev + du).clamp(lo, hi);
        (u - u_prev, status)
    }

    /// Rows of eq 25 with (near) zero slack at the last solution; computed on demand.
    pub(crate) fn active_rows(&self) -> usize {
        self.a
            .chunks_exact(self.nc)
            .zip(&self.b)
            .filter(|(row, b)| **b - dot(row, &self.x) <= 1e-9 * (1.0 + b.abs()))
            .count()
    }

    /// For a parameter swap: the next solve starts cold and the count continues from `fallbacks`.
    pub(crate) fn take_over(&mut self, fallbacks: u64) {
        self.solver.reset_warm_start();
        self.fallbacks = fallbacks;
    }

    pub(crate) fn reset(&mut self) {
        self.solver.reset_warm_start();
        self.x.fill(0.0);
        self.fallbacks = 0;
    }
}
