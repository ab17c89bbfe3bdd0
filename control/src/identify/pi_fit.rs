//! P-I weights for a lab recording (000 §2.3.2, eq 3), with what a real recording
//! needs beyond [`super::pi_least_squares`]:
//!
//! - the play operators start from a given state `w_i(0⁻) = start` for every `i`
//!   (0 is the model's zero state; a record held at `u₀` before it starts is
//!   `start = u₀`, since `f_r(u₀, u₀) = u₀` for every `r`);
//! - a constant `c` of `y ≈ c + H[u]` fitted beside the weights (the sensor's offset
//!   and the loop's centre, which a one-sided P-I does not put at the rest value);
//! - `cond(Φ S)` of the column-scaled regressor (`S` the inverse column norms), the
//!   figure that says how well the data determine the weights;
//! - three ways to find the weights: plain least squares, monotone (`q_i ≥ 0` for
//!   every operator beyond the first, the offset left free), or zero-order Tikhonov
//!   on the column-scaled weights with `λ` chosen by generalized cross-validation
//!   (Golub, Heath & Wahba 1979), the offset left unpenalised;
//! - an automatic choice among them ([`PiProblem::solve_auto`]).
//!
//! All three are solved on the triangular factor of one Householder QR of `Φ S`
//! ([`super::Reduced`]); the regressor is stored whole (`rows × (n + 1)`).

use nalgebra::DVector;

use super::{IdentifyError, PiFit, Reduced, check_records, operator_names, reduce_columns};
use crate::hysteresis::{PrandtlIshlinskii, play, validate_thresholds};
use crate::qp::{QpProblem, solve_clarabel};

/// Plain weights "oscillate" when the negative weights beyond the first carry more
/// than this share of `Σ |q_i|` (see [`negative_weight_share`]). Table 1 of 000
/// (`q_9 = −0.017` of `Σ|q_i| = 1.70`, 1 %) is below it.
pub const OSCILLATION_SHARE: f64 = 0.05;

/// The monotone fit replaces oscillating plain weights only while its RMSE stays
/// within this factor of the plain fit's; past it the record itself asks for weights
/// of both signs (e.g. a start state the operators cannot express), and the
/// regularised fit is taken instead.
pub const MONOTONE_MAX_COST: f64 = 1.25;

/// Points of the generalized cross-validation grid over `λ`, log-spaced.
const GCV_POINTS: usize = 400;

/// The grid spans `λ = σ_max · 10^(GCV_LOG_SPAN.0 ..= GCV_LOG_SPAN.1)` (`σ_max` the
/// largest singular value of the scaled operator block): from plain least squares
/// to weights shrunk far past any data.
const GCV_LOG_SPAN: (f64, f64) = (-8.0, 1.0);

/// How the weights are found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WeightsMethod {
    /// Unconstrained least squares.
    Plain,
    /// `q_i ≥ 0` for every operator beyond the first: a monotone, invertible loading curve.
    Monotone,
    /// Tikhonov `λ² ‖S⁻¹ q‖²` added, `λ` by generalized cross-validation.
    Regularised,
}

impl WeightsMethod {
    /// The method's name as options and outcomes spell it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Plain => "plain",
            Self::Monotone => "monotone",
            Self::Regularised => "regularised",
        }
    }
}

/// A P-I weights problem on a record.
#[derive(Debug, Clone, Copy)]
pub struct PiProblem<'a> {
    /// The input record.
    pub u: &'a [f64],
    /// The measured output.
    pub y: &'a [f64],
    /// The thresholds `r_i` (finite, `>= 0`, strictly increasing).
    pub thresholds: &'a [f64],
    /// Every operator's output before the first sample, input unit (0: zero state).
    pub start: f64,
    /// Fit a constant `c` of `y ≈ c + H[u]` beside the weights.
    pub offset: bool,
}

/// A solved [`PiProblem`].
#[derive(Debug, Clone, PartialEq)]
pub struct PiSolution {
    /// The model and the error statistics of `y − c − H[u]` (operators from `start`).
    pub fit: PiFit,
    /// The fitted constant `c` (0 when not fitted).
    pub offset: f64,
    /// The operators' start state used.
    pub start: f64,
    /// How the weights were found.
    pub method: WeightsMethod,
    /// `λ` of the Tikhonov term on the column-scaled weights (regularised only).
    pub lambda: Option<f64>,
    /// `cond(Φ S)` of the column-scaled regressor (offset column included).
    pub cond: f64,
}

/// What [`PiProblem::solve_auto`] chose and why.
#[derive(Debug, Clone, PartialEq)]
pub struct AutoWeights {
    /// The solution kept.
    pub solution: PiSolution,
    /// [`negative_weight_share`] of the plain weights.
    pub plain_negative_share: f64,
    /// One sentence: which method and why.
    pub reason: String,
}

/// `Σ_{i≥2} max(−q_i, 0) / Σ_i |q_i|`: the share of the weights' mass that is negative
/// beyond the first (0 for an empty or all-zero `q`).
///
/// A negative `q_i` (i ≥ 2) makes the loading curve's slope `Σ_{j≤i} q_j` fall at
/// `r_i`; large negative weights next to large positive ones are the alternating
/// pattern of an ill-determined fit.
pub fn negative_weight_share(weights: &[f64]) -> f64 {
    let total: f64 = weights.iter().map(|q| q.abs()).sum();
    if total.is_nan() || total <= 0.0 {
        return 0.0;
    }
    weights.iter().skip(1).map(|q| (-q).max(0.0)).sum::<f64>() / total
}

/// `c + Σ q_i F_{r_i}[u]` with every operator starting at `start`.
pub fn evaluate_from(model: &PrandtlIshlinskii, u: &[f64], start: f64, c: f64) -> Vec<f64> {
    let (r, q) = (model.thresholds(), model.weights());
    let mut w = vec![start; r.len()];
    u.iter()
        .map(|&uk| {
            let mut s = c;
            for ((wi, &ri), &qi) in w.iter_mut().zip(r).zip(q) {
                *wi = play(uk, *wi, ri);
                s += qi * *wi;
            }
            s
        })
        .collect()
}

impl PiProblem<'_> {
    /// Solves the problem with `method`.
    pub fn solve(&self, method: WeightsMethod) -> Result<PiSolution, IdentifyError> {
        let (red, range) = self.reduce()?;
        let lead = usize::from(self.offset);
        let (x, lambda) = match method {
            WeightsMethod::Plain => (red.solve(), None),
            WeightsMethod::Monotone => (monotone(&red, lead)?, None),
            WeightsMethod::Regularised => {
                let (x, lambda) = regularised(&red, lead);
                (x, Some(lambda))
            }
        };
        let offset = if self.offset { x[0] } else { 0.0 };
        let model = PrandtlIshlinskii::new(self.thresholds.to_vec(), x[lead..].to_vec())?;
        let fitted = evaluate_from(&model, self.u, self.start, offset);
        Ok(PiSolution {
            fit: PiFit::new(model, self.y, &fitted, range),
            offset,
            start: self.start,
            method,
            lambda,
            cond: red.cond(),
        })
    }

    /// Plain least squares unless its weights oscillate ([`negative_weight_share`]
    /// above [`OSCILLATION_SHARE`]); then the monotone fit if its RMSE is at most
    /// [`MONOTONE_MAX_COST`] times the plain one, else the regularised fit.
    pub fn solve_auto(&self) -> Result<AutoWeights, IdentifyError> {
        let plain = self.solve(WeightsMethod::Plain)?;
        let share = negative_weight_share(plain.fit.model.weights());
        let why = format!(
            "negative weights beyond the first carry {:.1} % of Σ|q| (oscillating above {:.0} %; cond {:.3e})",
            100.0 * share,
            100.0 * OSCILLATION_SHARE,
            plain.cond
        );
        if share <= OSCILLATION_SHARE {
            return Ok(AutoWeights {
                reason: format!("plain least squares: the weights do not oscillate: {why}"),
                solution: plain,
                plain_negative_share: share,
            });
        }
        let monotone = self.solve(WeightsMethod::Monotone)?;
        let cost = monotone.fit.rmse / plain.fit.rmse;
        let costs = format!(
            "RMSE plain {:.3} %, monotone {:.3} % of the output range",
            plain.fit.rmse_pct_of_range, monotone.fit.rmse_pct_of_range
        );
        if cost <= MONOTONE_MAX_COST {
            return Ok(AutoWeights {
                reason: format!(
                    "monotone (q_i >= 0 beyond the first): the plain weights oscillate: {why}; {costs}"
                ),
                solution: monotone,
                plain_negative_share: share,
            });
        }
        let regularised = self.solve(WeightsMethod::Regularised)?;
        Ok(AutoWeights {
            reason: format!(
                "regularised (Tikhonov, lambda by generalized cross-validation): the plain weights oscillate: {why}, and the monotone fit costs {cost:.2}x the plain RMSE (over {MONOTONE_MAX_COST}x); {costs}, regularised {:.3} %",
                regularised.fit.rmse_pct_of_range
            ),
            solution: regularised,
            plain_negative_share: share,
        })
    }

    /// Checks the records, builds the regressor `[1 | F_{r_i}[u] from start]` and reduces it.
    fn reduce(&self) -> Result<(Reduced, f64), IdentifyError> {
        validate_thresholds(self.thresholds)?;
        if !self.start.is_finite() {
            return Err(IdentifyError::NotFinite {
                field: "start",
                index: 0,
            });
        }
        let n = self.thresholds.len();
        let lead = usize::from(self.offset);
        let range = check_records(self.u, self.y, n + lead, ("u", "y"))?;
        let rows = self.u.len();
        let mut phi = nalgebra::DMatrix::from_element(rows, n + lead, 1.0);
        let mut idle = Vec::new();
        for (i, &r) in self.thresholds.iter().enumerate() {
            let mut w = self.start;
            let mut col = phi.column_mut(lead + i);
            for (k, &uk) in self.u.iter().enumerate() {
                w = play(uk, w, r);
                col[k] = w;
            }
            // An operator that never moves is a constant column: an offset, not hysteresis.
            if col.iter().all(|&v| v == col[0]) {
                idle.push(i);
            }
        }
        let mut names = Vec::with_capacity(n + lead);
        if self.offset {
            names.push("offset (constant)".to_string());
        }
        names.extend(operator_names(self.thresholds));
        Ok((reduce_columns(phi, self.y, &names, lead, idle)?, range))
    }
}

/// `min ‖R x − b‖²` s.t. `x_j ≥ 0` for the operator columns beyond the first
/// (`j ≥ lead + 1`), in `Φ`'s units. The plain minimiser when it meets the bounds;
/// otherwise clarabel on `½ xᵀ RᵀR x − (Rᵀ b)ᵀ x`, polished to its active set.
fn monotone(red: &Reduced, lead: usize) -> Result<Vec<f64>, IdentifyError> {
    let plain = red.solve();
    let p = plain.len();
    let first_bounded = lead + 1;
    if plain[first_bounded.min(p)..].iter().all(|&v| v >= 0.0) {
        return Ok(plain);
    }
    let gram = red.r.tr_mul(&red.r);
    let h: Vec<f64> = (0..p * p).map(|k| gram[(k / p, k % p)]).collect();
    let rtb = red.r.tr_mul(&red.b);
    let g: Vec<f64> = rtb.iter().map(|v| -v).collect();
    let m = p - first_bounded;
    let mut a = vec![0.0; m * p];
    for (row, j) in (first_bounded..p).enumerate() {
        a[row * p + j] = -1.0;
    }
    let b = vec![0.0; m];
    let problem = QpProblem {
        n: p,
        m,
        h: &h,
        g: &g,
        a: &a,
        b: &b,
    };
    let xs = solve_clarabel(&problem).map_err(|e| IdentifyError::ConstrainedSolve {
        message: e.to_string(),
    })?;
    // The bounds hold exactly: a polished zero may come back as −1e-18.
    Ok(xs
        .iter()
        .zip(&red.scale)
        .enumerate()
        .map(|(j, (v, s))| {
            let x = v / s;
            if j >= first_bounded { x.max(0.0) } else { x }
        })
        .collect())
}

/// Tikhonov on the scaled operator weights with the offset (the first `lead`
/// columns) free, `λ` by generalized cross-validation; returns `x` in `Φ`'s units and `λ`.
///
/// With `R = [r₁₁ r₁₂; 0 R₂₂]`, the free offset takes `r₁₁ x₀ + r₁₂ x = b₁` exactly,
/// so the weights solve `min ‖R₂₂ x − b₂‖² + λ² ‖x‖²`. With `R₂₂ = U Σ Vᵀ` and
/// `β = Uᵀ b₂`, `x_λ = V diag(σ/(σ² + λ²)) β`, the residual is
/// `‖y_⊥‖² + Σ (λ²/(σ² + λ²))² β²` and the hat matrix's trace `lead + Σ σ²/(σ² + λ²)`;
/// GCV minimises `RSS(λ) / (rows − trace)²` over a log grid.
fn regularised(red: &Reduced, lead: usize) -> (Vec<f64>, f64) {
    let p = red.r.ncols();
    let r22 = red.r.view((lead, lead), (p - lead, p - lead)).into_owned();
    let b2 = red.b.rows(lead, p - lead).into_owned();
    let svd = r22.svd(true, true);
    let (u, v_t) = (
        svd.u.as_ref().expect("computed"),
        svd.v_t.as_ref().expect("computed"),
    );
    let sigma = &svd.singular_values;
    let beta = u.tr_mul(&b2);
    let gcv = |lambda: f64| -> f64 {
        let l2 = lambda * lambda;
        let mut rss = red.floor;
        let mut trace = lead as f64;
        for (s, bk) in sigma.iter().zip(beta.iter()) {
            let f = l2 / (s * s + l2);
            rss += f * f * bk * bk;
            trace += 1.0 - f;
        }
        rss / (red.rows as f64 - trace).powi(2)
    };
    let s_max = sigma.max();
    let lambda = (0..GCV_POINTS)
        .map(|k| {
            let t = k as f64 / (GCV_POINTS - 1) as f64;
            s_max * 10f64.powf(GCV_LOG_SPAN.0 + t * (GCV_LOG_SPAN.1 - GCV_LOG_SPAN.0))
        })
        .map(|l| (l, gcv(l)))
        .fold(
            (0.0, f64::INFINITY),
            |best, (l, g)| {
                if g < best.1 { (l, g) } else { best }
            },
        )
        .0;
    let filtered = DVector::from_fn(p - lead, |k, _| {
        sigma[k] / (sigma[k] * sigma[k] + lambda * lambda) * beta[k]
    });
    let w = v_t.tr_mul(&filtered);
    let mut xs = vec![0.0; p];
    for k in 0..p - lead {
        xs[lead + k] = w[k];
    }
    for i in 0..lead {
        let coupled: f64 = (lead..p).map(|j| red.r[(i, j)] * xs[j]).sum();
        xs[i] = (red.b[i] - coupled) / red.r[(i, i)];
    }
    let x = xs.iter().zip(&red.scale).map(|(v, s)| v / s).collect();
    (x, lambda)
}
