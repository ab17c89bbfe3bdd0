//! How well a model reproduces a measured output: the normalised RMS fit in
//! MATLAB's `compare` sense, `100 (1 − ‖y − ŷ‖ / ‖y − mean(y)‖)` percent.
//!
//! 100 % is a perfect match, 0 % is no better than the output's mean, and the value
//! is negative for a model worse than the mean. The model's simulated output depends
//! on its initial state, so [`compare`] takes an explicit [`InitialState`] policy and
//! returns it next to the number.
//!
//! A linear model describes deviations from an operating point: a recording taken
//! about a DC input `u₀` with a sensor offset reads `y₀ + G(1)·u₀` where the model
//! alone gives `G(1)·u₀` (zero state: 0), and the constant alone can drive the figure
//! far below zero. [`compare_about_operating_point`] removes the means of `u` and `y`
//! first (MATLAB's `detrend(…, 0)` before `compare`).

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

use crate::linear::DiscreteSs;

/// Why a fit percentage could not be computed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum FitPercentError {
    /// Two records differ in length.
    #[error(
        "field `{field}`: length {got} is not allowed (allowed: equal to the length of `y` = {expected})"
    )]
    LengthMismatch {
        /// `y_hat` or `u`.
        field: &'static str,
        /// Its length.
        got: usize,
        /// The length of `y`.
        expected: usize,
    },
    /// No samples.
    #[error("field `y`: an empty record is not allowed (allowed: at least 1 sample)")]
    Empty,
    /// A sample is NaN or infinite.
    #[error("field `{field}`: sample {index} is not finite (allowed: any finite number)")]
    NotFinite {
        /// `y`, `y_hat` or `u`.
        field: &'static str,
        /// Index of the first bad sample.
        index: usize,
    },
    /// `y` is constant, so `‖y − mean(y)‖ = 0` and the fit is undefined.
    #[error("field `y`: a constant record is not allowed (allowed: ‖y − mean(y)‖ > 0)")]
    ConstantOutput,
}

/// How the model's initial state is chosen when its output is simulated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InitialState {
    /// `x(0) = 0`: the experiment started from rest.
    Zero,
    /// `x(0)` that minimises `‖y − ŷ‖` (least squares; MATLAB `compare`'s `'e'`).
    Estimated,
}

/// A model's simulated output against a measured one.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    /// `100 (1 − ‖y − ŷ‖ / ‖y − mean(y)‖)`, with `ŷ` simulated from `x0`.
    pub fit_percent: f64,
    /// The policy that chose `x0`.
    pub initial_state: InitialState,
    /// The initial state used.
    pub x0: Vec<f64>,
    /// The simulated output `ŷ`.
    pub y_hat: Vec<f64>,
}

fn check_finite(field: &'static str, v: &[f64]) -> Result<(), FitPercentError> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(FitPercentError::NotFinite { field, index }),
        None => Ok(()),
    }
}

/// `100 (1 − ‖y − y_hat‖ / ‖y − mean(y)‖)`: 100 for `y_hat = y`, 0 for `y_hat = mean(y)`.
pub fn fit_percent(y: &[f64], y_hat: &[f64]) -> Result<f64, FitPercentError> {
    if y_hat.len() != y.len() {
        return Err(FitPercentError::LengthMismatch {
            field: "y_hat",
            got: y_hat.len(),
            expected: y.len(),
        });
    }
    if y.is_empty() {
        return Err(FitPercentError::Empty);
    }
    check_finite("y", y)?;
    check_finite("y_hat", y_hat)?;
    let mean = y.iter().sum::<f64>() / y.len() as f64;
    let spread = y.iter().map(|v| (v - mean).powi(2)).sum::<f64>().sqrt();
    if spread == 0.0 {
        return Err(FitPercentError::ConstantOutput);
    }
    let err = y
        .iter()
        .zip(y_hat)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    Ok(100.0 * (1.0 - err / spread))
}

/// Simulates `model` on `u` from the initial state chosen by `initial_state` and
/// reports the fit of its output to the measured `y`.
///
/// With [`InitialState::Estimated`], `x(0)` solves `min ‖y − O x(0) − ŷ_0‖` where
/// `ŷ_0` is the zero-state response and row `k` of `O` is `C A^k` (the normal
/// equations, accumulated in one pass, solved by SVD with the poorly observable
/// directions left at zero).
pub fn compare(
    model: &DiscreteSs,
    u: &[f64],
    y: &[f64],
    initial_state: InitialState,
) -> Result<Comparison, FitPercentError> {
    if u.len() != y.len() {
        return Err(FitPercentError::LengthMismatch {
            field: "u",
            got: u.len(),
            expected: y.len(),
        });
    }
    check_finite("u", u)?;
    let n = model.order();
    let zero_state = model.dlsim(u);
    let x0 = match initial_state {
        InitialState::Zero => vec![0.0; n],
        InitialState::Estimated => estimate_x0(model, y, &zero_state),
    };
    let mut s = model.zero_state();
    s.x.copy_from_slice(&x0);
    let y_hat: Vec<f64> = u.iter().map(|&uk| model.step(&mut s, uk)).collect();
    let fit = fit_percent(y, &y_hat)?;
    Ok(Comparison {
        fit_percent: fit,
        initial_state,
        x0,
        y_hat,
    })
}

/// The operating point removed by [`compare_about_operating_point`]: the means of
/// the input and of the output over the record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OperatingPoint {
    /// Mean of `u`, input unit.
    pub u: f64,
    /// Mean of `y`, output unit.
    pub y: f64,
}

/// [`compare`] about the record's operating point: the means of `u` and `y` are
/// removed, the model is simulated on `u − ū` from the initial state `initial_state`
/// chooses, and `ŷ = ȳ + model[u − ū]` is compared with `y`.
///
/// The fit % is that of the deviations, so a constant offset of `y` (the sensor's or
/// the operating point's) neither helps nor hurts the figure.
pub fn compare_about_operating_point(
    model: &DiscreteSs,
    u: &[f64],
    y: &[f64],
    initial_state: InitialState,
) -> Result<(Comparison, OperatingPoint), FitPercentError> {
    if u.len() != y.len() {
        return Err(FitPercentError::LengthMismatch {
            field: "u",
            got: u.len(),
            expected: y.len(),
        });
    }
    if y.is_empty() {
        return Err(FitPercentError::Empty);
    }
    check_finite("u", u)?;
    check_finite("y", y)?;
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let op = OperatingPoint {
        u: mean(u),
        y: mean(y),
    };
    let du: Vec<f64> = u.iter().map(|v| v - op.u).collect();
    let dy: Vec<f64> = y.iter().map(|v| v - op.y).collect();
    let mut c = compare(model, &du, &dy, initial_state)?;
    c.y_hat.iter_mut().for_each(|v| *v += op.y);
    Ok((c, op))
}

/// Least-squares `x(0)` for the free response `y − ŷ_0`.
fn estimate_x0(model: &DiscreteSs, y: &[f64], zero_state: &[f64]) -> Vec<f64> {
    let n = model.order();
    let a = model.a_flat();
    let mut row = model.c_flat().to_vec();
    let mut next = vec![0.0; n];
    let mut gram = DMatrix::<f64>::zeros(n, n);
    let mut rhs = DVector::<f64>::zeros(n);
    for (yk, y0k) in y.iter().zip(zero_state) {
        let e = yk - y0k;
        for i in 0..n {
            rhs[i] += row[i] * e;
            for j in i..n {
                gram[(i, j)] += row[i] * row[j];
            }
        }
        // row ← row · A.
        for (j, out) in next.iter_mut().enumerate() {
            *out = (0..n).map(|i| row[i] * a[i * n + j]).sum();
        }
        std::mem::swap(&mut row, &mut next);
        if row.iter().all(|v| v.abs() < 1e-300) {
            break;
        }
    }
    for i in 0..n {
        for j in 0..i {
            gram[(i, j)] = gram[(j, i)];
        }
    }
    let svd = gram.svd(true, true);
    let tol = svd.singular_values.max() * 1e-12;
    match svd.solve(&rhs, tol) {
        Ok(x) if x.iter().all(|v| v.is_finite()) => x.iter().copied().collect(),
        _ => vec![0.0; n],
    }
}
