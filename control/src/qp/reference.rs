//! Reference QP solve through the clarabel interior-point solver (allocates; tests and benches).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

use super::{QpError, QpProblem};

/// Reference solver through clarabel (allocates; not for the hot path).
///
/// Tolerances are set to 1e-12 (gap) and 1e-12 (feasibility) so the result is
/// accurate far below the 1e-7 the active-set solver is checked to.
pub fn solve_clarabel(p: &QpProblem<'_>) -> Result<Vec<f64>, QpError> {
    p.validate()?;
    let (n, m) = (p.n, p.m);
    // P upper triangle, column by column (CSC).
    let mut colptr = Vec::with_capacity(n + 1);
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    colptr.push(0);
    for col in 0..n {
        for row in 0..=col {
            let v = 0.5 * (p.h[row * n + col] + p.h[col * n + row]);
            if v != 0.0 {
                rowval.push(row);
                nzval.push(v);
            }
        }
        colptr.push(rowval.len());
    }
    let hp = CscMatrix::new(n, n, colptr, rowval, nzval);
    let mut colptr = Vec::with_capacity(n + 1);
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    colptr.push(0);
    for col in 0..n {
        for row in 0..m {
            let v = p.a[row * n + col];
            if v != 0.0 {
                rowval.push(row);
                nzval.push(v);
            }
        }
        colptr.push(rowval.len());
    }
    let am = CscMatrix::new(m, n, colptr, rowval, nzval);
    // clarabel rejects an empty cone, so an unconstrained problem gets none.
    let cones: Vec<SupportedConeT<f64>> = if m == 0 {
        Vec::new()
    } else {
        vec![SupportedConeT::NonnegativeConeT(m)]
    };
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_gap_abs(1e-12)
        .tol_gap_rel(1e-12)
        .tol_feas(1e-12)
        .max_iter(400)
        .build()
        .map_err(|e| QpError::Clarabel(e.to_string()))?;
    let mut solver = DefaultSolver::new(&hp, p.g, &am, p.b, &cones, settings)
        .map_err(|e| QpError::Clarabel(e.to_string()))?;
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => Ok(solver.solution.x.clone()),
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            Err(QpError::Infeasible)
        }
        other => Err(QpError::Clarabel(format!("{other:?}"))),
    }
}
