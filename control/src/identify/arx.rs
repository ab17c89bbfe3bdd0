//! Linear dynamics from several inputs at once by an ARX fit in the time domain
//! (Ljung, *System Identification*, §4.2 and §7.3; MATLAB's `arx`):
//!
//! `A(q) y(k) = Σ_i B_i(q) u_i(k) + e(k)`, `A = 1 + a_1 q⁻¹ + … + a_n q⁻ⁿ`,
//! `B_i = b_{i,r} q⁻ʳ + … + b_{i,n} q⁻ⁿ` (relative degree `r`, 0 or 1),
//!
//! linear in the coefficients, so they solve one least-squares problem. The paths share
//! the denominator: a multi-axis stage's actuators drive the same structural modes, so
//! one set of poles serves every path, and high orders (the modes of a mirror or a
//! long-stroke stage) stay one linear solve instead of a nonlinear fit per path. The
//! paths come out as state spaces in observer canonical form (the transposed direct
//! form: each `B_i/A` runs as `scipy.signal.lfilter` runs it).
//!
//! The normal equations are accumulated over blocks of rows (the regressor matrix is
//! never stored whole), columns scaled to unit norm, and solved by SVD with the
//! singular values below `1e-12` of the largest left out.
//!
//! ARX minimises the equation error, not the simulation error: with output noise the
//! poles are biased towards the noise's, so the order must be high enough for the
//! noise model as well (`fit %` of the simulation says whether it is).

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

use crate::linear::{DiscreteSs, SsError};

/// Largest order an ARX fit takes.
pub const MAX_ARX_ORDER: usize = 200;

/// Rows of the regressor matrix per block of the normal equations.
const BLOCK_ROWS: usize = 4096;

/// Why an ARX fit was refused or failed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ArxError {
    /// The order is out of range.
    #[error("field `order`: {0} is not allowed (allowed: 1 to {MAX_ARX_ORDER})")]
    Order(usize),
    /// The relative degree is out of range.
    #[error("field `relative_degree`: {0} is not allowed (allowed: 0 or 1)")]
    RelativeDegree(usize),
    /// No inputs, or inputs and output of different lengths.
    #[error("field `{field}`: {got} is not allowed (allowed: {allowed})")]
    Records {
        /// The record.
        field: String,
        /// What it holds.
        got: String,
        /// What is needed.
        allowed: String,
    },
    /// A sample is NaN or infinite.
    #[error("field `{field}`: sample {index} is not finite (allowed: any finite number)")]
    NotFinite {
        /// The record.
        field: String,
        /// Index of the first bad sample.
        index: usize,
    },
    /// The records do not determine the coefficients (an input that does not move).
    #[error(
        "the normal equations are singular: an input does not excite the model's {unknowns} coefficients (use a shorter order or a richer input)"
    )]
    Singular {
        /// Coefficients to fit.
        unknowns: usize,
    },
    /// The fitted denominator has a root on or outside the unit circle.
    #[error(
        "the fitted model is unstable (largest pole magnitude {radius:.6}, allowed: < 1): try another order"
    )]
    Unstable {
        /// The largest pole magnitude.
        radius: f64,
    },
    /// A path could not be realised.
    #[error(transparent)]
    StateSpace(#[from] SsError),
}

/// A fitted ARX model: the common denominator and one numerator per input.
#[derive(Debug, Clone, PartialEq)]
pub struct ArxFit {
    /// `[1, a_1, …, a_n]`.
    pub a: Vec<f64>,
    /// Per input, `[b_0, b_1, …, b_n]` (`b_0 = 0` for relative degree 1).
    pub b: Vec<Vec<f64>>,
    /// Each input's path `B_i/A` as a state space of order `n`.
    pub paths: Vec<DiscreteSs>,
    /// RMS of the equation error over the rows fitted.
    pub equation_error_rms: f64,
}

/// Fits `A(q) y = Σ B_i(q) u_i` of order `order` (and relative degree
/// `relative_degree`) to the records sampled every `ts_s`.
pub fn arx_fit(
    inputs: &[&[f64]],
    y: &[f64],
    order: usize,
    relative_degree: usize,
    ts_s: f64,
) -> Result<ArxFit, ArxError> {
    check(inputs, y, order, relative_degree)?;
    let n = order;
    let lags_b: Vec<usize> = (relative_degree..=n).collect();
    let unknowns = n + inputs.len() * lags_b.len();
    let rows = y.len() - n;
    if rows < 2 * unknowns {
        return Err(ArxError::Records {
            field: "y".into(),
            got: format!("{} samples", y.len()),
            allowed: format!("at least {} for {unknowns} coefficients", 2 * unknowns + n),
        });
    }
    let regressor = |k: usize, row: &mut [f64]| {
        for l in 1..=n {
            row[l - 1] = -y[k - l];
        }
        for (i, u) in inputs.iter().enumerate() {
            for (j, &l) in lags_b.iter().enumerate() {
                row[n + i * lags_b.len() + j] = u[k - l];
            }
        }
    };
    let (g, rhs, yy) = normal_equations(n..y.len(), unknowns, regressor, y);
    let theta = solve(&g, &rhs).ok_or(ArxError::Singular { unknowns })?;
    let sse = (yy - 2.0 * theta.dot(&rhs) + (&g * &theta).dot(&theta)).max(0.0);
    let mut a = vec![1.0];
    a.extend(theta.iter().take(n));
    let b: Vec<Vec<f64>> = (0..inputs.len())
        .map(|i| {
            let mut bi = vec![0.0; n + 1];
            for (j, &l) in lags_b.iter().enumerate() {
                bi[l] = theta[n + i * lags_b.len() + j];
            }
            bi
        })
        .collect();
    let paths = b
        .iter()
        .map(|bi| observer_form(&a, bi, ts_s))
        .collect::<Result<Vec<_>, _>>()?;
    let radius = paths[0].spectral_radius().unwrap_or(f64::INFINITY);
    if radius.is_nan() || radius >= 1.0 {
        return Err(ArxError::Unstable { radius });
    }
    Ok(ArxFit {
        a,
        b,
        paths,
        equation_error_rms: (sse / rows as f64).sqrt(),
    })
}

fn check(
    inputs: &[&[f64]],
    y: &[f64],
    order: usize,
    relative_degree: usize,
) -> Result<(), ArxError> {
    if order == 0 || order > MAX_ARX_ORDER {
        return Err(ArxError::Order(order));
    }
    if relative_degree > 1 {
        return Err(ArxError::RelativeDegree(relative_degree));
    }
    if inputs.is_empty() {
        return Err(ArxError::Records {
            field: "inputs".into(),
            got: "no input".into(),
            allowed: "at least one input".into(),
        });
    }
    for (i, u) in inputs.iter().enumerate() {
        if u.len() != y.len() {
            return Err(ArxError::Records {
                field: format!("inputs[{i}]"),
                got: format!("{} samples", u.len()),
                allowed: format!("as many samples as `y` ({})", y.len()),
            });
        }
    }
    let named = std::iter::once(("y".to_owned(), y)).chain(
        inputs
            .iter()
            .enumerate()
            .map(|(i, u)| (format!("inputs[{i}]"), *u)),
    );
    for (field, v) in named {
        if let Some(index) = v.iter().position(|x| !x.is_finite()) {
            return Err(ArxError::NotFinite { field, index });
        }
    }
    Ok(())
}

/// `(ΦᵀΦ, Φᵀy, yᵀy)` over the rows `ks`, the regressor rows filled by `regressor`,
/// accumulated over blocks of [`BLOCK_ROWS`].
fn normal_equations(
    ks: std::ops::Range<usize>,
    unknowns: usize,
    regressor: impl Fn(usize, &mut [f64]),
    y: &[f64],
) -> (DMatrix<f64>, DVector<f64>, f64) {
    let mut g = DMatrix::zeros(unknowns, unknowns);
    let mut rhs = DVector::zeros(unknowns);
    let mut yy = 0.0;
    let mut block = DMatrix::zeros(BLOCK_ROWS, unknowns);
    let mut row = vec![0.0; unknowns];
    let mut start = ks.start;
    while start < ks.end {
        let len = BLOCK_ROWS.min(ks.end - start);
        let mut target = DVector::zeros(len);
        for r in 0..len {
            regressor(start + r, &mut row);
            for (c, v) in row.iter().enumerate() {
                block[(r, c)] = *v;
            }
            target[r] = y[start + r];
            yy += y[start + r] * y[start + r];
        }
        let phi = block.rows(0, len);
        g.gemm_tr(1.0, &phi, &phi, 1.0);
        rhs.gemv_tr(1.0, &phi, &target, 1.0);
        start += len;
    }
    (g, rhs, yy)
}

/// The least-squares solution of `g θ = rhs`, columns scaled to unit norm, by SVD.
fn solve(g: &DMatrix<f64>, rhs: &DVector<f64>) -> Option<DVector<f64>> {
    let m = rhs.len();
    let scale: Vec<f64> = (0..m).map(|i| g[(i, i)].sqrt()).collect();
    if !scale.iter().all(|s| s.is_finite() && *s > 0.0) {
        return None;
    }
    let gs = DMatrix::from_fn(m, m, |i, j| g[(i, j)] / (scale[i] * scale[j]));
    let bs = DVector::from_fn(m, |i, _| rhs[i] / scale[i]);
    let svd = gs.svd(true, true);
    let (hi, lo) = (svd.singular_values.max(), svd.singular_values.min());
    if lo.is_nan() || lo <= 1e-14 * hi {
        return None;
    }
    let x = svd.solve(&bs, 1e-12 * hi).ok()?;
    Some(DVector::from_fn(m, |i, _| x[i] / scale[i]))
}

/// `B(z)/A(z)` (coefficients of `z⁻ᵏ`, `a[0] = 1`, as long as each other) in
/// observer canonical form: `A` with `−a_1 … −a_n` down the first column and ones
/// above the diagonal, `B_j = b_j − a_j b_0`, `C = e_1`, `D = b_0`.
pub fn observer_form(a: &[f64], b: &[f64], ts_s: f64) -> Result<DiscreteSs, SsError> {
    let n = a.len() - 1;
    let rows: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            (0..n)
                .map(|j| match j {
                    0 => -a[i + 1],
                    _ if j == i + 1 => 1.0,
                    _ => 0.0,
                })
                .collect()
        })
        .collect();
    let bb: Vec<f64> = (1..=n).map(|j| b[j] - a[j] * b[0]).collect();
    let mut c = vec![0.0; n];
    c[0] = 1.0;
    DiscreteSs::new(rows, bb, c, b[0], ts_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `y = B/A u` as a difference equation, written out.
    fn filter(a: &[f64], b: &[f64], u: &[f64]) -> Vec<f64> {
        let mut y = vec![0.0; u.len()];
        for k in 0..u.len() {
            let mut v = 0.0;
            for (j, bj) in b.iter().enumerate() {
                if k >= j {
                    v += bj * u[k - j];
                }
            }
            for (j, aj) in a.iter().enumerate().skip(1) {
                if k >= j {
                    v -= aj * y[k - j];
                }
            }
            y[k] = v;
        }
        y
    }

    #[test]
    fn the_observer_form_runs_as_the_difference_equation() {
        let a = [1.0, -1.2, 0.5, -0.1];
        let b = [0.3, 0.2, -0.1, 0.05];
        let u: Vec<f64> = (0..200).map(|k| ((k * 13) % 7) as f64 - 3.0).collect();
        let ss = observer_form(&a, &b, 1e-3).unwrap();
        let want = filter(&a, &b, &u);
        for (k, (g, w)) in ss.dlsim(&u).iter().zip(&want).enumerate() {
            assert!((g - w).abs() < 1e-12, "sample {k}: {g} vs {w}");
        }
    }
}
