//! Reference QP solve through the clarabel interior-point solver (allocates; tests and benches).
//!
//! An interior-point iterate approaches a weakly active constraint (multiplier near
//! zero) only as fast as the complementarity gap closes, so with an ill-conditioned
//! `H` clarabel's raw `x` can sit 1e-6 away from the exact minimiser even at tight
//! tolerances. [`solve_clarabel`] therefore polishes: it takes the rows clarabel
//! reports as active (dual above slack), solves that equality-constrained problem
//! exactly by an SVD null-space method (independent of the active-set solver's
//! code), drops rows with negative multipliers, and accepts the polished point only
//! if it passes a full KKT check; otherwise it returns clarabel's raw `x`.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

use nalgebra::{DMatrix, DVector};

use super::{QpError, QpProblem};

/// Relative KKT tolerance a polished point must meet.
const POLISH_TOL: f64 = 1e-9;

/// Reference solver through clarabel (allocates; not for the hot path).
///
/// clarabel runs with 1e-10 gap and feasibility tolerances (1e-8 as a fallback), then
/// the result is polished to the exact minimiser of its active set when that passes a
/// KKT check. See [`clarabel_reference`].
pub fn solve_clarabel(p: &QpProblem<'_>) -> Result<Vec<f64>, QpError> {
    clarabel_reference(p).map(|r| r.x)
}

/// Both the polished and the raw clarabel result, to measure what polishing changes.
#[derive(Debug, Clone, PartialEq)]
pub struct ClarabelReference {
    /// Polished `x` if polishing passed the KKT check, else the raw `x`.
    pub x: Vec<f64>,
    /// clarabel's own `x`.
    pub raw_x: Vec<f64>,
    /// Whether `x` is the polished point.
    pub polished: bool,
    /// clarabel's status for `raw_x` (e.g. `Solved`, `AlmostSolved`).
    pub raw_status: String,
}

/// Runs clarabel and the polishing step, returning both points.
///
/// If the tight run (1e-10) neither solves nor polishes, clarabel is rerun without
/// equilibration (on some badly scaled problems its equilibration stalls progress
/// until the iteration limit), then once more at its default 1e-8 tolerances;
/// polishing restores full accuracy either way.
pub fn clarabel_reference(p: &QpProblem<'_>) -> Result<ClarabelReference, QpError> {
    let mut last = String::new();
    for (tol, equilibrate) in [(1e-10, true), (1e-10, false), (1e-8, false)] {
        let raw = run_clarabel(p, tol, equilibrate)?;
        let status = format!("{:?}", raw.status);
        let ok = matches!(
            raw.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        );
        if let Some(x) = polish(p, &raw) {
            return Ok(ClarabelReference {
                x,
                raw_x: raw.x,
                polished: true,
                raw_status: status,
            });
        }
        if ok {
            return Ok(ClarabelReference {
                x: raw.x.clone(),
                raw_x: raw.x,
                polished: false,
                raw_status: status,
            });
        }
        last = status;
    }
    Err(QpError::Clarabel(last))
}

struct RawSolution {
    x: Vec<f64>,
    z: Vec<f64>,
    s: Vec<f64>,
    status: SolverStatus,
}

/// One clarabel run with gap and feasibility tolerances `tol`.
fn run_clarabel(p: &QpProblem<'_>, tol: f64, equilibrate: bool) -> Result<RawSolution, QpError> {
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
        .tol_gap_abs(tol)
        .tol_gap_rel(tol)
        .tol_feas(tol)
        .equilibrate_enable(equilibrate)
        .max_iter(400)
        .build()
        .map_err(|e| QpError::Clarabel(e.to_string()))?;
    let mut solver = DefaultSolver::new(&hp, p.g, &am, p.b, &cones, settings)
        .map_err(|e| QpError::Clarabel(e.to_string()))?;
    solver.solve();
    let sol = &solver.solution;
    match sol.status {
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            Err(QpError::Infeasible)
        }
        status => Ok(RawSolution {
            x: sol.x.clone(),
            z: sol.z.clone(),
            s: sol.s.clone(),
            status,
        }),
    }
}

/// Exact minimiser on clarabel's active rows, if it passes the KKT check.
///
/// Rows with a negative multiplier are dropped and violated rows added (one per
/// pass), since clarabel's dual-above-slack guess misses weakly active rows.
fn polish(p: &QpProblem<'_>, raw: &RawSolution) -> Option<Vec<f64>> {
    if raw.x.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let mut active: Vec<usize> = (0..p.m).filter(|&i| raw.z[i] > raw.s[i]).collect();
    for _ in 0..2 * p.m + 2 {
        let (x, lam) = equality_minimiser(p, &active)?;
        let lam_scale = lam.iter().fold(1.0_f64, |acc, v| acc.max(v.abs()));
        let worst = (0..lam.len()).min_by(|&a, &b| lam[a].total_cmp(&lam[b]));
        if let Some(k) = worst.filter(|&k| lam[k] < -POLISH_TOL * lam_scale) {
            active.remove(k);
            continue;
        }
        let violated = (0..p.m)
            .filter(|i| !active.contains(i))
            .map(|i| (i, row_violation(p, &x, i)))
            .filter(|&(_, v)| v > 0.0)
            .max_by(|a, b| a.1.total_cmp(&b.1));
        match violated {
            Some((i, _)) => active.push(i),
            None => return kkt_holds(p, &x, &active, &lam).then_some(x),
        }
    }
    None
}

/// Violation of row `i` beyond [`POLISH_TOL`], relative to the row's scale (<= 0 if satisfied).
fn row_violation(p: &QpProblem<'_>, x: &[f64], i: usize) -> f64 {
    let n = p.n;
    let row = &p.a[i * n..(i + 1) * n];
    let x_inf = x.iter().fold(0.0_f64, |acc, v| acc.max(v.abs()));
    let ax: f64 = row.iter().zip(x).map(|(a, b)| a * b).sum();
    let a1: f64 = row.iter().map(|v| v.abs()).sum();
    let scale = (p.b[i].abs() + a1 * (1.0 + x_inf)).max(1.0);
    (ax - p.b[i]) / scale - POLISH_TOL
}

/// Minimiser of the QP with `active` rows as equalities (SVD null space) and min-norm multipliers.
fn equality_minimiser(p: &QpProblem<'_>, active: &[usize]) -> Option<(Vec<f64>, Vec<f64>)> {
    let n = p.n;
    let h = DMatrix::from_row_slice(n, n, p.h);
    let g = DVector::from_column_slice(p.g);
    let k = active.len();
    let (x, null) = if k == 0 {
        (DVector::zeros(n), DMatrix::identity(n, n))
    } else {
        // Zero rows pad to at least n rows so the thin SVD yields all of V.
        let rows = k.max(n);
        let aa = DMatrix::from_fn(
            rows,
            n,
            |r, c| {
                if r < k { p.a[active[r] * n + c] } else { 0.0 }
            },
        );
        let ba = DVector::from_fn(rows, |r, _| if r < k { p.b[active[r]] } else { 0.0 });
        let svd = aa.clone().svd(true, true);
        let v_t = svd.v_t.as_ref()?;
        let smax = svd.singular_values.max();
        if smax == 0.0 {
            return None;
        }
        let rank = svd
            .singular_values
            .iter()
            .filter(|&&s| s > 1e-10 * smax)
            .count();
        let xp = svd.solve(&ba, 1e-10 * smax).ok()?;
        // Rows of Vᵀ past the rank span the null space of the active rows.
        let null = v_t.rows(rank, n - rank).transpose();
        (xp, null)
    };
    let x = if null.ncols() == 0 {
        x
    } else {
        let reduced = null.transpose() * &h * &null;
        let rhs = -(null.transpose() * (&h * &x + &g));
        let w = reduced.cholesky()?.solve(&rhs);
        x + null * w
    };
    // Multipliers: Aᵀλ = −(Hx + g), least squares (min norm when rows repeat).
    let lam = if k == 0 {
        DVector::zeros(0)
    } else {
        let at = DMatrix::from_fn(n, k, |r, c| p.a[active[c] * n + r]);
        let rhs = -(&h * &x + &g);
        let svd = at.svd(true, true);
        let smax = svd.singular_values.max();
        svd.solve(&rhs, 1e-10 * smax).ok()?
    };
    Some((x.as_slice().to_vec(), lam.as_slice().to_vec()))
}

/// Stationarity, primal feasibility and multiplier signs to [`POLISH_TOL`] (relative).
fn kkt_holds(p: &QpProblem<'_>, x: &[f64], active: &[usize], lam: &[f64]) -> bool {
    let n = p.n;
    let mut res: Vec<f64> = (0..n)
        .map(|i| (0..n).map(|j| p.h[i * n + j] * x[j]).sum::<f64>())
        .collect();
    let mut scale = res
        .iter()
        .chain(p.g)
        .fold(1.0_f64, |acc, v| acc.max(v.abs()));
    for i in 0..n {
        res[i] += p.g[i];
    }
    for (&row, &l) in active.iter().zip(lam) {
        if l < -POLISH_TOL * scale {
            return false;
        }
        for i in 0..n {
            res[i] += l * p.a[row * n + i];
            scale = scale.max((l * p.a[row * n + i]).abs());
        }
    }
    if res.iter().any(|v| v.abs() > POLISH_TOL * scale) {
        return false;
    }
    (0..p.m).all(|i| row_violation(p, x, i) <= 0.0)
}
