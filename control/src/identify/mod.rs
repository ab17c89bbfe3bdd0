//! Identification from recordings: Prandtl-Ishlinskii weights by linear least squares
//! (000 §2.3.2), the modified P-I direct inverse (001 §3.2), and the linear dynamics
//! (submodules: frequency-response fit, input delay, fit %, and an ARX fit from several
//! inputs at once).
//!
//! With the thresholds fixed (e.g. by [`crate::hysteresis::uniform_thresholds`]),
//! eq. (3) of 000 is linear in the weights, so they solve `min ‖Φ q − y‖₂` where
//! column `i` of `Φ` is the play operator `F_{r_i}[u]` over the record. The
//! problem is solved by a Householder QR of `Φ` (columns scaled to unit norm)
//! followed by an SVD of the small triangular factor, which also exposes
//! collinear operators instead of returning meaningless weights.
//!
//! For the classical P-I fit a faster path comes first: the column-scaled normal
//! equations are accumulated block by block while the play operators run (`Φ` is
//! never stored), solved by Cholesky and, when `cond(Φ) > 10³`, refined once with
//! the residual of a second pass (semi-normal equations). It is taken only when the
//! scaled Gram matrix is well conditioned (`cond(Φ) ≤ 10⁴`, so the error stays near
//! the QR's); otherwise, and for every rank-deficient problem, the QR path runs and
//! reports as before.
//!
//! The same machinery fits the modified P-I model of 001 (eq. 3), whose
//! polynomial terms are two more linear columns.
//!
//! [`PiProblem`] is the fit a lab recording needs: operators that start from the
//! record's rest state, the output offset fitted beside the weights, `cond(Φ)`, and
//! plain, monotone or Tikhonov-regularised weights (`pi_fit.rs`).

mod arx;
mod delay;
mod dynamics;
mod fit_percent;
mod frequency_fit;
mod pi_constrained;
mod pi_fit;

pub use arx::{ArxError, ArxFit, MAX_ARX_ORDER, arx_fit, observer_form};
pub use delay::{DelayEstimate, estimate_delay};
pub use dynamics::{DynamicsIdentification, IdentifyDynamicsError, identify_dynamics};
pub use fit_percent::{
    Comparison, FitPercentError, InitialState, OperatingPoint, compare,
    compare_about_operating_point, fit_percent,
};
pub use frequency_fit::{
    COHERENCE_CAP, DynamicsFit, DynamicsFitConfig, DynamicsFitError, MAX_DELAY_SAMPLES, MAX_ORDER,
    fit_frequency_response, with_input_delay,
};
pub use pi_constrained::{PiOffsetFit, pi_least_squares_nonneg, pi_least_squares_offset};
pub use pi_fit::{
    AutoWeights, MONOTONE_MAX_COST, OSCILLATION_SHARE, PiProblem, PiSolution, WeightsMethod,
    evaluate_from, negative_weight_share,
};

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

use crate::hysteresis::{
    HysteresisError, ModifiedPrandtlIshlinskii, PrandtlIshlinskii, operator_matrix, play,
    validate_thresholds,
};

/// Why a least-squares identification failed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum IdentifyError {
    /// The thresholds are invalid.
    #[error(transparent)]
    Thresholds(#[from] HysteresisError),
    /// Input and output records differ in length.
    #[error(
        "field `{field}`: length {got} is not allowed (allowed: equal to the input's length = {expected})"
    )]
    LengthMismatch {
        /// The output record's name (`y` or `v`).
        field: &'static str,
        /// Its length.
        got: usize,
        /// The input record's length.
        expected: usize,
    },
    /// Fewer samples than unknowns.
    #[error(
        "field `{field}`: {got} samples is not allowed (allowed: at least {needed}, one per unknown)"
    )]
    TooFewSamples {
        /// The input record's name (`u` or `y`).
        field: &'static str,
        /// Samples given.
        got: usize,
        /// Unknowns to fit.
        needed: usize,
    },
    /// A sample is NaN or infinite.
    #[error("field `{field}`: sample {index} is not finite (allowed: any finite number)")]
    NotFinite {
        /// The record's name (`u`, `y` or `v`).
        field: &'static str,
        /// Index of the first bad sample.
        index: usize,
    },
    /// The output never changes, so its range (the error scale) is zero.
    #[error("field `{0}`: a constant record is not allowed (allowed: max({0}) - min({0}) > 0)")]
    FlatOutput(&'static str),
    /// Some regressor columns are linearly dependent over this input.
    #[error(
        "the regressor has rank {rank} of {columns}: {} are collinear over this input{}",
        .collinear.join(", "),
        idle_hint(.idle_operators)
    )]
    RankDeficient {
        /// Numerical rank of the regressor.
        rank: usize,
        /// Number of columns (unknowns).
        columns: usize,
        /// The columns that take part in a linear dependence, e.g. `operator 10 (r = 4.5)`.
        collinear: Vec<String>,
        /// Operators (0-based) whose output never moves from zero over the input.
        idle_operators: Vec<usize>,
    },
    /// The number of unconstrained leading weights exceeds the operator count.
    #[error(
        "field `free`: {got} is not allowed (allowed: 0..={operators}, the number of operators)"
    )]
    FreeWeights {
        /// The value given.
        got: usize,
        /// Number of operators.
        operators: usize,
    },
    /// The constrained least-squares QP did not solve.
    #[error("the constrained least-squares problem did not solve: {message}")]
    ConstrainedSolve {
        /// clarabel's or the polishing step's reason.
        message: String,
    },
}

fn idle_hint(idle: &[usize]) -> String {
    if idle.is_empty() {
        String::new()
    } else {
        let list: Vec<String> = idle.iter().map(|i| (i + 1).to_string()).collect();
        format!(
            " (operators {} never move: their thresholds are at or above the input's excursion)",
            list.join(", ")
        )
    }
}

/// A fitted classical P-I model and its error on the identification record.
#[derive(Debug, Clone, PartialEq)]
pub struct PiFit {
    /// The model with the least-squares weights.
    pub model: PrandtlIshlinskii,
    /// Eq. (30) of 000 applied to `y − H[u]`.
    pub rmse: f64,
    /// Eq. (31) of 000 applied to `y − H[u]`.
    pub max_abs_error: f64,
    /// `rmse` as a percentage of `max(y) − min(y)` (000 reports 0.42 %).
    pub rmse_pct_of_range: f64,
    /// `max_abs_error` as a percentage of `max(y) − min(y)` (000 reports 0.92 %).
    pub max_pct_of_range: f64,
}

/// A fitted modified P-I model (001 eq. 3) and its error on the identification record.
#[derive(Debug, Clone, PartialEq)]
pub struct MpiFit {
    /// The model with the least-squares `a1`, `a2` and `p_i`.
    pub model: ModifiedPrandtlIshlinskii,
    /// RMS of `v − model[y]`.
    pub rmse: f64,
    /// Maximum of `|v − model[y]|`.
    pub max_abs_error: f64,
    /// `rmse` as a percentage of `max(v) − min(v)`.
    pub rmse_pct_of_range: f64,
    /// `max_abs_error` as a percentage of `max(v) − min(v)`.
    pub max_pct_of_range: f64,
}

/// Checks an (input, output) record pair named `names` and returns the output's range.
fn check_records(
    u: &[f64],
    y: &[f64],
    unknowns: usize,
    names: (&'static str, &'static str),
) -> Result<f64, IdentifyError> {
    if u.len() != y.len() {
        return Err(IdentifyError::LengthMismatch {
            field: names.1,
            got: y.len(),
            expected: u.len(),
        });
    }
    if u.len() < unknowns {
        return Err(IdentifyError::TooFewSamples {
            field: names.0,
            got: u.len(),
            needed: unknowns,
        });
    }
    for (field, v) in [(names.0, u), (names.1, y)] {
        if let Some(index) = v.iter().position(|x| !x.is_finite()) {
            return Err(IdentifyError::NotFinite { field, index });
        }
    }
    let (lo, hi) = y
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    if hi - lo <= 0.0 {
        return Err(IdentifyError::FlatOutput(names.1));
    }
    Ok(hi - lo)
}

/// `min ‖Φ x − y‖₂` reduced to its small triangular factor: `Φ S = Q R` with `S` the
/// inverse column norms, `b = Qᵀ y` (first `p` rows) and the SVD of `R`.
///
/// Every least-squares variant (plain, bounded, Tikhonov) is a problem in `R` and
/// `b` alone, since `‖Φ x − y‖² = ‖R S⁻¹ x − b‖² + ‖y_⊥‖²`.
pub(crate) struct Reduced {
    /// The triangular factor of the column-scaled regressor.
    pub(crate) r: DMatrix<f64>,
    /// The first `p` entries of `Qᵀ y`.
    pub(crate) b: DVector<f64>,
    /// The SVD of `r`, with both sets of singular vectors.
    pub(crate) svd: nalgebra::SVD<f64, nalgebra::Dyn, nalgebra::Dyn>,
    /// The column norms of `Φ` (`S⁻¹`): the solution in `Φ`'s units is `x_s / scale`.
    pub(crate) scale: Vec<f64>,
    /// The numerical-rank tolerance on the singular values of `r`.
    pub(crate) tol: f64,
    /// `‖y‖² − ‖b‖²`: the residual no choice of `x` removes.
    pub(crate) floor: f64,
    /// Rows of `Φ`.
    pub(crate) rows: usize,
}

impl Reduced {
    /// `cond(Φ S)`: largest over smallest singular value of the column-scaled regressor.
    pub(crate) fn cond(&self) -> f64 {
        let s = &self.svd.singular_values;
        s.max() / s.min()
    }

    /// The minimum-norm least-squares solution, in `Φ`'s units.
    pub(crate) fn solve(&self) -> Vec<f64> {
        let x = self
            .svd
            .solve(&self.b, self.tol)
            .expect("singular vectors were computed");
        x.iter().zip(&self.scale).map(|(v, s)| v / s).collect()
    }
}

/// Scales, factors and rank-checks `phi` against `target`, or names the dependent columns.
///
/// `names[j]` describes column `j`; `operator_offset` is the index of the first
/// play-operator column (for the idle-operator hint); `idle` lists operators
/// (0-based) already known not to move.
pub(crate) fn reduce_columns(
    mut phi: DMatrix<f64>,
    target: &[f64],
    names: &[String],
    operator_offset: usize,
    mut idle: Vec<usize>,
) -> Result<Reduced, IdentifyError> {
    let (rows, cols) = phi.shape();
    // Unit-norm columns make the rank decision independent of the signal's units.
    let mut scale = vec![0.0; cols];
    for j in 0..cols {
        let norm = phi.column(j).norm();
        scale[j] = norm;
        if norm > 0.0 {
            phi.column_mut(j).unscale_mut(norm);
        } else if j >= operator_offset && !idle.contains(&(j - operator_offset)) {
            idle.push(j - operator_offset);
        }
    }
    idle.sort_unstable();
    let qr = phi.qr();
    let mut rhs = DVector::from_column_slice(target);
    qr.q_tr_mul(&mut rhs);
    let r = qr.r();
    let svd = r.clone().svd(true, true);
    let sigma = &svd.singular_values;
    let sigma_max = sigma.max();
    // The usual numerical-rank tolerance (as in LAPACK-based rank tests).
    let tol = sigma_max * rows.max(cols) as f64 * f64::EPSILON;
    let rank = sigma.iter().filter(|&&s| s > tol).count();
    if rank < cols || !idle.is_empty() {
        let v_t = svd.v_t.as_ref().expect("computed above");
        let mut involved = vec![false; cols];
        for (k, &s) in sigma.iter().enumerate() {
            if s <= tol {
                let row = v_t.row(k);
                let peak = row.amax();
                for j in 0..cols {
                    if row[j].abs() > 1e-6 * peak {
                        involved[j] = true;
                    }
                }
            }
        }
        for &i in &idle {
            involved[i + operator_offset] = true;
        }
        let collinear = (0..cols)
            .filter(|&j| involved[j])
            .map(|j| names[j].clone())
            .collect();
        return Err(IdentifyError::RankDeficient {
            rank: rank.min(cols - idle.len()),
            columns: cols,
            collinear,
            idle_operators: idle,
        });
    }
    let b = rhs.rows(0, cols).into_owned();
    let floor = rhs.rows(cols, rows - cols).norm_squared();
    Ok(Reduced {
        r,
        b,
        svd,
        scale,
        tol,
        floor,
        rows,
    })
}

/// Solves `min ‖phi x − target‖₂`, or names the dependent columns.
///
/// `names[j]` describes column `j`; `operator_offset` is the index of the first
/// play-operator column (for the idle-operator hint).
fn solve_columns(
    phi: DMatrix<f64>,
    target: &[f64],
    names: &[String],
    operator_offset: usize,
) -> Result<Vec<f64>, IdentifyError> {
    Ok(reduce_columns(phi, target, names, operator_offset, Vec::new())?.solve())
}

/// Rows per block of the blocked normal equations: a block of ten columns stays in L1/L2.
const BLOCK_ROWS: usize = 1024;

/// The normal equations are used only up to this condition number of the scaled
/// regressor: their error grows as `cond² ε` (1e-8 here, and one refinement step
/// brings it back near the QR's `cond ε`).
const NORMAL_EQUATIONS_MAX_COND: f64 = 1e4;

/// Above this condition number (`cond² ε > 1e-10`) the solution is refined with a
/// second pass; below it the refinement would change the weights by less than
/// 1e-10 relative and is skipped.
const REFINE_ABOVE_COND: f64 = 1e3;

/// The play-operator columns `F_{r_j}[u]`, produced block by block in order.
struct PlayColumns<'a> {
    u: &'a [f64],
    thresholds: &'a [f64],
    w: Vec<f64>,
}

impl<'a> PlayColumns<'a> {
    fn new(u: &'a [f64], thresholds: &'a [f64]) -> Self {
        Self {
            u,
            thresholds,
            w: vec![0.0; thresholds.len()],
        }
    }

    /// Back to the zero state at `u[0]`.
    fn reset(&mut self) {
        self.w.iter_mut().for_each(|w| *w = 0.0);
    }

    /// Rows `start..start + len` (the next rows after the last call), column-major
    /// into `out` with column stride `BLOCK_ROWS`.
    fn fill(&mut self, start: usize, len: usize, out: &mut [f64]) {
        let u = &self.u[start..start + len];
        for (j, (&r, w)) in self.thresholds.iter().zip(&mut self.w).enumerate() {
            let col = &mut out[j * BLOCK_ROWS..j * BLOCK_ROWS + len];
            let mut wj = *w;
            for (c, &uk) in col.iter_mut().zip(u) {
                wj = play(uk, wj, r);
                *c = wj;
            }
            *w = wj;
        }
    }
}

/// `Σ a_i b_i` with eight independent partial sums, so that it vectorises.
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..8 {
            acc[i] += x[i] * y[i];
        }
    }
    let tail: f64 = ra.iter().zip(rb).map(|(x, y)| x * y).sum();
    acc.iter().sum::<f64>() + tail
}

/// `Φᵀ v` (and, with `gram`, `ΦᵀΦ`) accumulated over blocks of rows; `v(k)` is
/// computed from the row's regressors by `rhs`.
fn accumulate(
    cols: &mut PlayColumns<'_>,
    mut gram: Option<&mut DMatrix<f64>>,
    mut rhs: impl FnMut(usize, &[f64], &mut [f64]),
) -> DVector<f64> {
    let p = cols.thresholds.len();
    let rows = cols.u.len();
    let mut buf = vec![0.0; p * BLOCK_ROWS];
    let mut v = vec![0.0; BLOCK_ROWS];
    let mut g = DVector::zeros(p);
    cols.reset();
    let mut start = 0;
    while start < rows {
        let len = BLOCK_ROWS.min(rows - start);
        cols.fill(start, len, &mut buf);
        rhs(start, &buf, &mut v[..len]);
        for j in 0..p {
            let cj = &buf[j * BLOCK_ROWS..j * BLOCK_ROWS + len];
            // Block sums are added to the totals: the rounding grows with the number
            // of blocks plus the block length, not with the record length.
            g[j] += dot(cj, &v[..len]);
            if let Some(gram) = gram.as_deref_mut() {
                for l in j..p {
                    gram[(j, l)] += dot(cj, &buf[l * BLOCK_ROWS..l * BLOCK_ROWS + len]);
                }
            }
        }
        start += len;
    }
    g
}

/// The fast path: column-scaled normal equations accumulated blockwise, solved by
/// Cholesky, one step of refinement with the true residual. `None` when a column
/// is zero or `cond(Φ_s) > NORMAL_EQUATIONS_MAX_COND` (the QR path decides then).
fn solve_normal_equations(cols: &mut PlayColumns<'_>, target: &[f64]) -> Option<Vec<f64>> {
    let p = cols.thresholds.len();
    let mut gram = DMatrix::zeros(p, p);
    let g = accumulate(cols, Some(&mut gram), |start, _, v| {
        v.copy_from_slice(&target[start..start + v.len()]);
    });
    for j in 0..p {
        for l in 0..j {
            gram[(j, l)] = gram[(l, j)];
        }
    }
    let scale: Vec<f64> = (0..p).map(|j| gram[(j, j)].sqrt()).collect();
    if scale.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
        return None;
    }
    let scaled = DMatrix::from_fn(p, p, |j, l| gram[(j, l)] / (scale[j] * scale[l]));
    let eig = scaled.clone().symmetric_eigen();
    let (lo, hi) = eig
        .eigenvalues
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), &e| {
            (lo.min(e), hi.max(e))
        });
    if !(lo > 0.0 && hi / lo <= NORMAL_EQUATIONS_MAX_COND * NORMAL_EQUATIONS_MAX_COND) {
        return None;
    }
    let chol = scaled.cholesky()?;
    let mut xs = chol.solve(&DVector::from_fn(p, |j, _| g[j] / scale[j]));
    if hi / lo <= REFINE_ABOVE_COND * REFINE_ABOVE_COND {
        let q: Vec<f64> = (0..p).map(|j| xs[j] / scale[j]).collect();
        return q.iter().all(|v| v.is_finite()).then_some(q);
    }
    // Refinement: the residual e = y − Φ x of the whole record, then Φ_sᵀ e.
    let x: Vec<f64> = (0..p).map(|j| xs[j] / scale[j]).collect();
    let ge = accumulate(cols, None, |start, buf, v| {
        for (i, vi) in v.iter_mut().enumerate() {
            let fitted: f64 = (0..p).map(|j| buf[j * BLOCK_ROWS + i] * x[j]).sum();
            *vi = target[start + i] - fitted;
        }
    });
    xs += chol.solve(&DVector::from_fn(p, |j, _| ge[j] / scale[j]));
    let q: Vec<f64> = (0..p).map(|j| xs[j] / scale[j]).collect();
    q.iter().all(|v| v.is_finite()).then_some(q)
}

fn operator_names(thresholds: &[f64]) -> Vec<String> {
    thresholds
        .iter()
        .enumerate()
        .map(|(i, r)| format!("operator {} (r = {r})", i + 1))
        .collect()
}

fn error_stats(target: &[f64], fitted: &[f64], range: f64) -> (f64, f64, f64, f64) {
    let mut sq = 0.0;
    let mut max = 0.0f64;
    for (t, f) in target.iter().zip(fitted) {
        let e = t - f;
        sq += e * e;
        max = max.max(e.abs());
    }
    let rmse = (sq / target.len() as f64).sqrt();
    (rmse, max, 100.0 * rmse / range, 100.0 * max / range)
}

/// Fits the weights `q_i` of a classical P-I model (000 eq. 3) to an input `u`
/// and measured output `y`, with the thresholds given.
///
/// The model starts from the zero state at `u[0]`, as in eq. (1) of 000; pass a
/// record that starts at rest (or trim it) and remove any sensor bias first.
pub fn pi_least_squares(u: &[f64], y: &[f64], thresholds: &[f64]) -> Result<PiFit, IdentifyError> {
    validate_thresholds(thresholds)?;
    let range = check_records(u, y, thresholds.len(), ("u", "y"))?;
    let q = match solve_normal_equations(&mut PlayColumns::new(u, thresholds), y) {
        Some(q) => q,
        None => solve_columns(
            operator_matrix(thresholds, u)?,
            y,
            &operator_names(thresholds),
            0,
        )?,
    };
    let model = PrandtlIshlinskii::new(thresholds.to_vec(), q)?;
    let fitted = model.evaluate(u);
    Ok(PiFit::new(model, y, &fitted, range))
}

impl PiFit {
    /// The fit of `model`, whose output on the record is `fitted`, to `y` of range `range`.
    pub(crate) fn new(model: PrandtlIshlinskii, y: &[f64], fitted: &[f64], range: f64) -> Self {
        let (rmse, max_abs_error, rmse_pct_of_range, max_pct_of_range) =
            error_stats(y, fitted, range);
        Self {
            model,
            rmse,
            max_abs_error,
            rmse_pct_of_range,
            max_pct_of_range,
        }
    }
}

/// Fits `a1`, `a2` and the weights `p_i` of the modified P-I model (001 eq. 3),
/// `v = a1 y³ + a2 y + Σ p_i F_{r_i}[y]`, to a displacement record `y` and the
/// command record `v`, with the thresholds given (001 eq. 18).
///
/// 001 identifies these parameters with a particle swarm; since the model is
/// linear in them, least squares gives the global optimum directly.
///
/// When the first threshold is zero (as eq. 18 makes it), `F_0[y] = y` for every
/// record, so `a2 y` and `p_0 F_0[y]` are the same column and only their sum is
/// identifiable. The fit then drops the `a2` column: it returns `a2 = 0` and lets
/// `p_0` carry the whole linear term, which is the same model.
pub fn mpi_least_squares(
    y: &[f64],
    v: &[f64],
    thresholds: &[f64],
) -> Result<MpiFit, IdentifyError> {
    let ops = operator_matrix(thresholds, y)?;
    let n = thresholds.len();
    let linear = usize::from(thresholds.first() != Some(&0.0));
    let lead = 1 + linear;
    let range = check_records(y, v, n + lead, ("y", "v"))?;
    let mut phi = DMatrix::zeros(y.len(), n + lead);
    for (k, &yk) in y.iter().enumerate() {
        phi[(k, 0)] = yk * yk * yk;
        if linear == 1 {
            phi[(k, 1)] = yk;
        }
    }
    phi.columns_mut(lead, n).copy_from(&ops);
    let mut names = vec!["a1 (y^3)".to_string()];
    if linear == 1 {
        names.push("a2 (y)".to_string());
    }
    names.extend(operator_names(thresholds));
    let x = solve_columns(phi, v, &names, lead)?;
    let a2 = if linear == 1 { x[1] } else { 0.0 };
    let model = ModifiedPrandtlIshlinskii::new(x[0], a2, thresholds.to_vec(), x[lead..].to_vec())?;
    let fitted = model.evaluate(y);
    let (rmse, max_abs_error, rmse_pct_of_range, max_pct_of_range) = error_stats(v, &fitted, range);
    Ok(MpiFit {
        model,
        rmse,
        max_abs_error,
        rmse_pct_of_range,
        max_pct_of_range,
    })
}
