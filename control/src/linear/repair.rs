//! Minimal repair of a discrete model: the smallest change (Euclidean norm) to one
//! row of `A` that gives a stated DC gain with every pole inside a stated radius.
//!
//! In a companion-like realisation that row holds the denominator coefficients,
//! so this is the least change of the characteristic polynomial that makes a
//! published model consistent with its published DC gain and stable.
//!
//! With `A' = A + e_r δᵀ` and `M = I - A`, Sherman–Morrison gives
//! `C M'^{-1} B = g0 + p (δᵀq) / (1 - δᵀv)` where `g0 = C M^{-1} B`, `p = C M^{-1} e_r`,
//! `q = M^{-1} B`, `v = M^{-1} e_r`. Setting this to `t = g* - D` is *linear* in δ:
//! `δᵀ (p q - (g0 - t) v) = t - g0`, so the DC condition alone has the closed-form
//! least-norm solution. If poles are still outside the radius, the pole
//! magnitudes are linearised with left/right eigenvectors
//! (`dλ = yᴴ dA x / yᴴ x`) and least-norm steps with the active constraints are
//! iterated (sequential quadratic programming with a small active-set solver).

use nalgebra::{Complex, DMatrix, DVector};
use thiserror::Error;

use super::poles::{EigError, eigenvalues};
use super::ss::DiscreteSs;

/// Why a repair was refused or failed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum RepairError {
    /// The stated DC gain is not finite.
    #[error("field `dc_gain`: {0} is not allowed (allowed: any finite number)")]
    DcGain(f64),
    /// The stated radius is outside (0, 1).
    #[error("field `max_radius`: {0} is not allowed (allowed: 0 < max_radius < 1)")]
    MaxRadius(f64),
    /// The row to change does not exist.
    #[error("field `row`: {row} is not allowed (allowed: 0 <= row < order = {order})")]
    Row {
        /// Row asked for.
        row: usize,
        /// State dimension of the model.
        order: usize,
    },
    /// `I - A` of the given model is singular, so its DC gain is undefined.
    #[error("the given model has a pole at z = 1 (I - A singular)")]
    PoleAtOne,
    /// The chosen row of `A` has no influence on the DC gain.
    #[error("row {0} of A has no influence on the DC gain (choose another row)")]
    DcUnreachable(usize),
    /// The constrained iteration did not reach the radius.
    #[error(
        "no repair found after {iterations} iterations (spectral radius {spectral_radius}, allowed: <= {max_radius})"
    )]
    NoConvergence {
        /// Iterations done.
        iterations: usize,
        /// Spectral radius reached.
        spectral_radius: f64,
        /// The stated radius.
        max_radius: f64,
    },
    /// Eigenvalues could not be computed.
    #[error("eigenvalues: {0}")]
    Eig(#[from] EigError),
}

/// What the repair must achieve and where it may change the model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RepairSpec {
    dc_gain: f64,
    max_radius: f64,
    row: usize,
}

impl RepairSpec {
    /// Stated DC gain, largest allowed pole magnitude, and which row of `A` to change.
    pub fn new(dc_gain: f64, max_radius: f64, row: usize) -> Result<Self, RepairError> {
        if !dc_gain.is_finite() {
            return Err(RepairError::DcGain(dc_gain));
        }
        if !(max_radius > 0.0 && max_radius < 1.0) {
            return Err(RepairError::MaxRadius(max_radius));
        }
        Ok(Self {
            dc_gain,
            max_radius,
            row,
        })
    }

    /// The stated DC gain.
    pub fn dc_gain(&self) -> f64 {
        self.dc_gain
    }

    /// The largest allowed pole magnitude.
    pub fn max_radius(&self) -> f64 {
        self.max_radius
    }

    /// The row of `A` that may change.
    pub fn row(&self) -> usize {
        self.row
    }
}

/// What the repair changed and what it achieved.
#[derive(Debug, Clone, PartialEq)]
pub struct RepairReport {
    /// The row of `A` that changed.
    pub row: usize,
    /// Change of each entry of that row (`A'[row][j] - A[row][j]`).
    pub delta: Vec<f64>,
    /// `max_j |delta_j|`.
    pub max_abs_change: f64,
    /// `‖delta‖₂`.
    pub norm_change: f64,
    /// DC gain of the repaired model.
    pub dc_gain: f64,
    /// Spectral radius of the repaired model.
    pub spectral_radius: f64,
    /// Linearisation steps taken (0 when the DC condition alone sufficed).
    pub iterations: usize,
    /// Pole-magnitude constraints binding at the solution.
    pub active_constraints: usize,
    /// Whether the linearisation steps settled; `false` means the model meets the
    /// radius but the change may not be the smallest one.
    pub converged: bool,
}

/// The repaired model with its report.
#[derive(Debug, Clone, PartialEq)]
pub struct Repair {
    /// The repaired model.
    pub model: DiscreteSs,
    /// What changed.
    pub report: RepairReport,
}

/// Linearisation steps allowed.
const MAX_OUTER: usize = 200;
/// Smallest backtracking fraction of a step.
const MIN_STEP: f64 = 1.0 / 1024.0;
/// Relative step size below which the linearisation steps have settled.
const STEP_TOL: f64 = 1e-12;
/// Active-set changes allowed per step.
const MAX_ACTIVE_SET: usize = 100;
/// Poles this close below the radius are linearised too, so that a step does not
/// push a neighbour out.
const CANDIDATE_BAND: f64 = 0.02;
/// The radius is aimed at from inside by this relative amount so that the
/// second-order error of the linearisation does not leave a pole just outside.
const RADIUS_SAFETY: f64 = 1e-9;

/// The least-norm change of row `spec.row()` of `A` giving the stated DC gain with
/// every pole magnitude at most `spec.max_radius()`.
pub fn repair_dc_gain_stable(sys: &DiscreteSs, spec: &RepairSpec) -> Result<Repair, RepairError> {
    let n = sys.order();
    let r = spec.row;
    if r >= n {
        return Err(RepairError::Row { row: r, order: n });
    }
    let a = sys.a();
    let m = DMatrix::identity(n, n) - &a;
    let lu = m.lu();
    let mut e_r = DVector::zeros(n);
    e_r[r] = 1.0;
    let q = lu.solve(&sys.b()).ok_or(RepairError::PoleAtOne)?;
    let v = lu.solve(&e_r).ok_or(RepairError::PoleAtOne)?;
    let c = sys.c();
    let g0 = c.dot(&q);
    let p = c.dot(&v);
    let t = spec.dc_gain - sys.d();
    if !(g0.is_finite() && p.is_finite()) {
        return Err(RepairError::PoleAtOne);
    }
    let w = &q * p - &v * (g0 - t);
    let h = t - g0;
    let ww = w.norm_squared();
    if ww == 0.0 || !ww.is_finite() {
        return Err(RepairError::DcUnreachable(r));
    }

    let build = |delta: &DVector<f64>| -> DMatrix<f64> {
        let mut a2 = a.clone();
        for j in 0..n {
            a2[(r, j)] += delta[j];
        }
        a2
    };

    // The DC condition alone: δ = w h / ‖w‖². If it meets the radius it is optimal.
    let mut delta = &w * (h / ww);
    let target = spec.max_radius * (1.0 - RADIUS_SAFETY);
    let mut iterations = 0;
    let mut active_constraints = 0;
    let mut converged = true;
    let mut penalty: f64 = 0.0;
    let mut radius = spectral_radius_of(&build(&delta))?;
    if radius > spec.max_radius {
        converged = false;
        while iterations < MAX_OUTER {
            iterations += 1;
            let a2 = build(&delta);
            let ev = eigenvalues(&a2)?;
            let fail = RepairError::NoConvergence {
                iterations,
                spectral_radius: radius,
                max_radius: spec.max_radius,
            };
            // One constraint per real pole or conjugate pair near or outside the radius.
            let mut rows: Vec<(DVector<f64>, f64)> = Vec::new();
            for lam in ev
                .iter()
                .filter(|z| z.im >= 0.0 && z.norm() > target - CANDIDATE_BAND)
            {
                let row = if lam.im == 0.0 {
                    real_pole_row(&a2, lam.re, target, r, &delta)
                } else {
                    // |λ| + gᵀ(δ' - δ) <= target, i.e. gᵀδ' <= target - |λ| + gᵀδ.
                    magnitude_gradient(&a2, *lam, r).map(|g| {
                        let b = target - lam.norm() + g.dot(&delta);
                        (g, b)
                    })
                };
                rows.push(row.ok_or(fail.clone())?);
            }
            let (next, active, mult_sum) = least_norm_qp(&w, h, &rows).ok_or(fail)?;
            active_constraints = active;
            let d = &next - &delta;
            let full_step = d.norm();
            // The projection step ignores the curvature of |λ(δ)|, which can make the
            // undamped iteration cycle; backtracking on the exact penalty
            // ½‖δ‖² + μ max(0, ρ(δ) - target) restores descent (any μ above the
            // multiplier sum makes its minimiser the constrained one).
            penalty = penalty.max(2.0 * mult_sum + 1.0);
            let merit = |dl: &DVector<f64>, rho: f64| {
                0.5 * dl.norm_squared() + penalty * (rho - target).max(0.0)
            };
            let m0 = merit(&delta, radius);
            let mut alpha = 1.0;
            loop {
                let cand = &delta + &d * alpha;
                let rho = spectral_radius_of(&build(&cand))?;
                if merit(&cand, rho) <= m0 - 1e-4 * alpha * full_step * full_step
                    || alpha <= MIN_STEP
                {
                    delta = cand;
                    radius = rho;
                    break;
                }
                alpha *= 0.5;
            }
            if radius <= spec.max_radius && full_step <= STEP_TOL * (1.0 + delta.norm()) {
                converged = true;
                break;
            }
        }
        if radius > spec.max_radius {
            return Err(RepairError::NoConvergence {
                iterations,
                spectral_radius: radius,
                max_radius: spec.max_radius,
            });
        }
    }

    let a2 = build(&delta);
    let mut flat = Vec::with_capacity(n * n);
    for i in 0..n {
        for j in 0..n {
            flat.push(a2[(i, j)]);
        }
    }
    let model = DiscreteSs::from_flat(
        n,
        flat,
        sys.b_flat().to_vec(),
        sys.c_flat().to_vec(),
        sys.d(),
        sys.ts_s(),
    )
    .map_err(|_| RepairError::PoleAtOne)?;
    let dc_gain = model.dc_gain().map_err(|_| RepairError::PoleAtOne)?;
    let spectral_radius = model.spectral_radius()?;
    let delta: Vec<f64> = delta.iter().copied().collect();
    let report = RepairReport {
        row: r,
        max_abs_change: delta.iter().fold(0.0, |m, d| f64::max(m, d.abs())),
        norm_change: delta.iter().map(|d| d * d).sum::<f64>().sqrt(),
        delta,
        dc_gain,
        spectral_radius,
        iterations,
        active_constraints,
        converged,
    };
    Ok(Repair { model, report })
}

/// The constraint "this real pole stays within ±target" in the exact form
/// `sign(z0) p_δ(z0) / p'(λ) >= 0` at `z0 = ±target`: the characteristic polynomial
/// `p_δ(z) = det(zI - A - e_r δᵀ)` is affine in δ, so unlike the pole itself this
/// condition has no curvature and the iteration lands on it in one step. Scaling by
/// `p'(λ)` gives it the units (and, to first order, the value) of `target - |λ|`.
fn real_pole_row(
    a: &DMatrix<f64>,
    lam: f64,
    target: f64,
    r: usize,
    delta: &DVector<f64>,
) -> Option<(DVector<f64>, f64)> {
    let n = a.nrows();
    let z0 = if lam >= 0.0 { target } else { -target };
    let charpoly = |z: f64| (DMatrix::identity(n, n) * z - a).determinant();
    let p0 = charpoly(z0);
    // p_{δ+e_j}(z0) = p0 - c_j: the cofactors of row r, by affinity.
    let c = DVector::from_fn(n, |j, _| {
        let mut m = DMatrix::identity(n, n) * z0 - a;
        m[(r, j)] -= 1.0;
        p0 - m.determinant()
    });
    let eps = 1e-6 * (1.0 + lam.abs());
    let slope = (charpoly(lam + eps) - charpoly(lam - eps)) / (2.0 * eps);
    if !(slope.is_finite() && slope != 0.0) {
        return None;
    }
    // sign(z0) (p0 - cᵀ(δ' - δ)) / slope >= 0  ⇔  gᵀδ' <= b.
    let k = z0.signum() / slope;
    let g = &c * k;
    let b = k * p0 + g.dot(delta);
    Some((g, b))
}

fn spectral_radius_of(a: &DMatrix<f64>) -> Result<f64, EigError> {
    Ok(eigenvalues(a)?.iter().map(|z| z.norm()).fold(0.0, f64::max))
}

/// Gradient of `|λ|` with respect to row `r` of `A`: with right and left
/// eigenvectors `A x = λ x`, `yᴴ A = λ yᴴ`, `∂λ/∂A[r][j] = conj(y_r) x_j / (yᴴ x)` and
/// `∂|λ| = Re(conj(λ) ∂λ) / |λ|`. `None` for a defective (or zero) eigenvalue.
fn magnitude_gradient(a: &DMatrix<f64>, lam: Complex<f64>, r: usize) -> Option<DVector<f64>> {
    let x = null_vector(a, lam)?;
    let y = null_vector(&a.transpose(), lam.conj())?;
    // Aᵀ y = λ̄ y is yᴴ A = λ yᴴ for real A: y is the left eigenvector.
    let yhx: Complex<f64> = y.iter().zip(x.iter()).map(|(yi, xi)| yi.conj() * xi).sum();
    let mag = lam.norm();
    if yhx.norm() < 1e-12 || mag == 0.0 {
        return None;
    }
    let yr = y[r].conj();
    Some(DVector::from_iterator(
        a.nrows(),
        x.iter().map(|xj| (lam.conj() * yr * xj / yhx).re / mag),
    ))
}

/// Inverse iterations for a vector in the null space of `A - λI`.
fn null_vector(a: &DMatrix<f64>, lam: Complex<f64>) -> Option<DVector<Complex<f64>>> {
    let n = a.nrows();
    // A shift a little off λ keeps the factorisation nonsingular; inverse iteration
    // converges in one or two steps at this distance.
    let shift = lam + Complex::new(1e-10 * (1.0 + lam.norm()), 1e-10 * (1.0 + lam.norm()));
    let m = DMatrix::from_fn(n, n, |i, j| {
        Complex::new(a[(i, j)], 0.0)
            - if i == j {
                shift
            } else {
                Complex::new(0.0, 0.0)
            }
    });
    let lu = m.lu();
    let mut x = DVector::from_fn(n, |i, _| Complex::new(1.0 + 0.1 * i as f64, 0.3));
    for _ in 0..3 {
        x = lu.solve(&x)?;
        let nx = x.norm();
        if !(nx.is_finite() && nx > 0.0) {
            return None;
        }
        x /= Complex::new(nx, 0.0);
    }
    Some(x)
}

/// `min ‖δ‖²` s.t. `wᵀδ = h` and `gᵢᵀδ <= bᵢ`, by a primal active-set method whose
/// subproblems are least-norm solutions `δ = Kᵀ (K Kᵀ)⁺ r`. Returns δ, how many
/// inequalities bind, and the sum of their multipliers.
fn least_norm_qp(
    w: &DVector<f64>,
    h: f64,
    rows: &[(DVector<f64>, f64)],
) -> Option<(DVector<f64>, usize, f64)> {
    let n = w.len();
    let mut active: Vec<usize> = Vec::new();
    for _ in 0..MAX_ACTIVE_SET {
        let k = 1 + active.len();
        let mut kmat = DMatrix::zeros(k, n);
        let mut rhs = DVector::zeros(k);
        kmat.row_mut(0).copy_from(&w.transpose());
        rhs[0] = h;
        for (i, &idx) in active.iter().enumerate() {
            kmat.row_mut(i + 1).copy_from(&rows[idx].0.transpose());
            rhs[i + 1] = rows[idx].1;
        }
        let gram = &kmat * kmat.transpose();
        let eps = 1e-14 * gram.norm();
        let mu = gram.svd(true, true).solve(&rhs, eps).ok()?;
        let delta = kmat.transpose() * &mu;
        // KKT: δ = -Σ λᵢ gᵢ with λᵢ >= 0 on inequalities, and here δ = Kᵀ μ, so μᵢ <= 0.
        let worst_mult = (0..active.len())
            .filter(|&i| mu[i + 1] > 0.0)
            .max_by(|&i, &j| mu[i + 1].total_cmp(&mu[j + 1]));
        if let Some(i) = worst_mult {
            active.remove(i);
            continue;
        }
        let worst_viol = (0..rows.len())
            .filter(|i| !active.contains(i))
            .map(|i| (i, rows[i].0.dot(&delta) - rows[i].1))
            .filter(|&(_, v)| v > 1e-15)
            .max_by(|x, y| x.1.total_cmp(&y.1));
        match worst_viol {
            Some((i, _)) => active.push(i),
            None => {
                let mult_sum: f64 = (0..active.len()).map(|i| -mu[i + 1]).sum();
                return Some((delta, active.len(), mult_sum));
            }
        }
    }
    None
}
