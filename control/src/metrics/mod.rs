//! The papers' performance metrics: tracking errors (000 eqs 30-31), the
//! delay-shifted indexes `J_m`, `J_e` (001 eqs 21-23), step-response metrics
//! (001 §4.1) and the closed-loop bandwidth from measured data (H1 estimate with
//! Welch averaging) or from a model's frequency response.
//!
//! All functions take whole records (sample `k` at `t = k·ts_s`) and validate them;
//! nothing here runs on the per-sample path.

mod delay;
mod frf;
mod loop_width;
mod step;

pub use delay::{DelayError, DelayShiftedErrors, delay_shifted_errors};
pub use frf::{
    BandwidthError, FrfError, FrfEstimate, bandwidth_3db, bandwidth_3db_model, h1_estimate,
    h1_estimate_inputs,
};
pub use loop_width::loop_width_pct;
pub use step::{StepError, StepMetrics, step_metrics};

use thiserror::Error;

/// Eq. (30) of 000: `e_RMS = √(Σ e_i² / N)`; NaN for an empty slice.
pub fn rmse(e: &[f64]) -> f64 {
    if e.is_empty() {
        return f64::NAN;
    }
    (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt()
}

/// Eq. (31) of 000: `e_MAX = max |e|`; NaN for an empty slice or if any entry is NaN.
pub fn maxe(e: &[f64]) -> f64 {
    if e.is_empty() {
        return f64::NAN;
    }
    // f64::max drops NaN, so it is propagated explicitly.
    e.iter().fold(0.0f64, |m, v| {
        if v.is_nan() || m.is_nan() {
            f64::NAN
        } else {
            m.max(v.abs())
        }
    })
}

/// Why a tracking summary could not be computed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum TrackingError {
    /// `r` and `y` differ in length.
    #[error(
        "field `y`: length {got} is not allowed (allowed: equal to the length of `r` = {expected})"
    )]
    LengthMismatch {
        /// Length of `y`.
        got: usize,
        /// Length of `r`.
        expected: usize,
    },
    /// No samples.
    #[error("field `r`: an empty record is not allowed (allowed: at least 1 sample)")]
    Empty,
    /// A sample is NaN or infinite.
    #[error("field `{field}`: sample {index} is not finite (allowed: any finite number)")]
    NotFinite {
        /// `r` or `y`.
        field: &'static str,
        /// Index of the first bad sample.
        index: usize,
    },
    /// The stroke is not a positive finite number.
    #[error("field `stroke_um`: {0} is not allowed (allowed: finite and > 0)")]
    Stroke(f64),
}

/// RMSE and MAXE of a tracking record, in absolute terms and as a percentage of
/// the stage's stroke (Tables 2-3 of 000).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingSummary {
    /// Eq. (30) of 000 applied to `y − r`.
    pub rmse_um: f64,
    /// Eq. (31) of 000 applied to `y − r`.
    pub maxe_um: f64,
    /// The stroke the percentages refer to.
    pub stroke_um: f64,
    /// `100 · rmse_um / stroke_um`.
    pub rmse_pct_of_stroke: f64,
    /// `100 · maxe_um / stroke_um`.
    pub maxe_pct_of_stroke: f64,
}

/// Summarises the tracking error `y − r` against a stroke (e.g. the motion range of the test).
pub fn tracking_summary(
    r: &[f64],
    y: &[f64],
    stroke_um: f64,
) -> Result<TrackingSummary, TrackingError> {
    if r.len() != y.len() {
        return Err(TrackingError::LengthMismatch {
            got: y.len(),
            expected: r.len(),
        });
    }
    if r.is_empty() {
        return Err(TrackingError::Empty);
    }
    for (field, v) in [("r", r), ("y", y)] {
        if let Some(index) = v.iter().position(|x| !x.is_finite()) {
            return Err(TrackingError::NotFinite { field, index });
        }
    }
    if !(stroke_um.is_finite() && stroke_um > 0.0) {
        return Err(TrackingError::Stroke(stroke_um));
    }
    let e: Vec<f64> = y.iter().zip(r).map(|(y, r)| y - r).collect();
    let rmse_um = rmse(&e);
    let maxe_um = maxe(&e);
    Ok(TrackingSummary {
        rmse_um,
        maxe_um,
        stroke_um,
        rmse_pct_of_stroke: 100.0 * rmse_um / stroke_um,
        maxe_pct_of_stroke: 100.0 * maxe_um / stroke_um,
    })
}

/// `max(x) − min(x)`, the motion range of a record (a common choice of stroke); NaN if empty.
pub fn range(x: &[f64]) -> f64 {
    if x.is_empty() {
        return f64::NAN;
    }
    let (lo, hi) = x
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    hi - lo
}

fn is_positive_finite(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

fn first_non_finite(x: &[f64]) -> Option<usize> {
    x.iter().position(|v| !v.is_finite())
}
