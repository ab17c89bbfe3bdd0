//! Input-delay estimation from a frequency-response estimate, in whole and
//! fractional samples.
//!
//! # Method
//!
//! A raw phase slope `−dφ/dω` of the estimate is the group delay of the whole
//! plant: the input delay *plus* the lag of every pole and zero, which at low
//! frequency is of the same size as a few samples of delay (000's plant has 2.5
//! samples of low-frequency group delay and no delay at all). The delay is therefore
//! estimated together with the dynamics, as MATLAB's `delayest` does with ARX models:
//! for every candidate `d` in `0..=max_delay_samples` the model of the configured
//! order and relative degree is fitted (see [`super::fit_frequency_response`]) to
//! `Ĥ(ω) e^{jωd Ts}`, and the `d` with the smallest weighted output error wins. In
//! other words, the delay is the phase slope that the fitted rational model cannot
//! explain.
//!
//! The fractional delay is then a free parameter of the same fit: from each
//! whole-sample fit, Levenberg-Marquardt continues over the coefficients and a
//! residual delay `τ` together (removing `e^{-jωτTs}` is exact for any real `τ`), and
//! the result with the smallest cost, within `0..=max_delay_samples`, is reported.
//! Starting from every candidate matters: the cost as a function of the delay has
//! many local minima when the band reaches far up, where a wrong delay is a large
//! phase error.

use super::frequency_fit::{
    DynamicsFitConfig, DynamicsFitError, MAX_DELAY_SAMPLES, Points, cost_at_delay,
};
use crate::metrics::FrfEstimate;

/// The estimated input delay and the misfit of each whole-sample candidate.
#[derive(Debug, Clone, PartialEq)]
pub struct DelayEstimate {
    /// The whole-sample delay with the smallest misfit.
    pub samples: usize,
    /// The delay in (fractional) samples that minimises the misfit, with the delay
    /// as a free parameter of the fit (it may differ from `samples` by more than
    /// one when a model of this order fits a whole-sample delay poorly).
    pub fractional_samples: f64,
    /// `√(Σ c_k |G_k − Ĥ_k|²/|Ĥ_k|² / Σ c_k)` of the best model for delay `0, 1, …`
    /// (infinite where that fit failed).
    pub rms_relative_error_by_samples: Vec<f64>,
}

/// Estimates the input delay of the plant behind `frf` by fitting models of the
/// structure in `config` (its `delay_samples` is ignored) with every delay in
/// `0..=max_delay_samples` (at most 1000).
pub fn estimate_delay(
    frf: &FrfEstimate,
    config: &DynamicsFitConfig,
    max_delay_samples: usize,
) -> Result<DelayEstimate, DynamicsFitError> {
    if max_delay_samples > MAX_DELAY_SAMPLES {
        return Err(DynamicsFitError::OutOfRange {
            field: "max_delay_samples",
            value: max_delay_samples.to_string(),
            allowed: format!("0..={MAX_DELAY_SAMPLES}"),
        });
    }
    let points = Points::select(frf, config)?;
    let weight_sum: f64 = points.c.iter().sum();
    let mut first_error = None;
    let mut costs = Vec::with_capacity(max_delay_samples + 1);
    let mut fractional: Option<(f64, f64)> = None;
    for d in 0..=max_delay_samples {
        match cost_at_delay(&points, config, d as f64, false) {
            Ok((c, _)) => costs.push(c),
            Err(e) => {
                first_error.get_or_insert(e);
                costs.push(f64::INFINITY);
            }
        }
        if let Ok((c, tau)) = cost_at_delay(&points, config, d as f64, true) {
            let inside = (0.0..=max_delay_samples as f64).contains(&tau);
            if inside && c.is_finite() && fractional.is_none_or(|(best, _)| c < best) {
                fractional = Some((c, tau));
            }
        }
    }
    let (samples, best) = costs
        .iter()
        .copied()
        .enumerate()
        .min_by(|x, y| x.1.total_cmp(&y.1))
        .unwrap_or((0, f64::INFINITY));
    if !best.is_finite() {
        return Err(first_error.unwrap_or(DynamicsFitError::Singular("no delay could be fitted")));
    }
    let fractional_samples = match fractional {
        Some((c, tau)) if c < best => tau,
        _ => samples as f64,
    };
    Ok(DelayEstimate {
        samples,
        fractional_samples,
        rms_relative_error_by_samples: costs.iter().map(|c| (c / weight_sum).sqrt()).collect(),
    })
}
