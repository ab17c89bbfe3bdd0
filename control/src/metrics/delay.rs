//! The delay-shifted tracking indexes of 001 (eqs 21-23), which judge a periodic
//! response after removing the best whole-sample delay, because in scanning a
//! known delay is harmless while a distorted trajectory is not.

use thiserror::Error;

use super::{first_non_finite, is_positive_finite};

/// Why `J_m`, `J_e` could not be computed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum DelayError {
    /// The sample time is not a positive finite number.
    #[error("field `ts_s`: {0} is not allowed (allowed: finite and > 0)")]
    SampleTime(f64),
    /// The period is not positive, finite and at least one sample.
    #[error("field `period_s`: {value} is not allowed (allowed: finite and >= ts_s = {ts_s})")]
    Period {
        /// The period given.
        value: f64,
        /// The sample time.
        ts_s: f64,
    },
    /// The window starts before a full period of `y_d` history is recorded.
    #[error(
        "field `t_ss_s`: {value} is not allowed (allowed: finite and >= period_s = {period_s}, so every shift k <= T/Ts has recorded history)"
    )]
    SteadyStateTime {
        /// The `t_ss` given.
        value: f64,
        /// The period.
        period_s: f64,
    },
    /// `y` and `y_d` differ in length.
    #[error(
        "field `y_d`: length {got} is not allowed (allowed: equal to the length of `y` = {expected})"
    )]
    LengthMismatch {
        /// Length of `y_d`.
        got: usize,
        /// Length of `y`.
        expected: usize,
    },
    /// The record ends before `t_ss + 2T`.
    #[error(
        "field `y`: {got} samples is not allowed (allowed: at least {needed}, to cover t_ss_s + 2 period_s)"
    )]
    TooShort {
        /// Samples given.
        got: usize,
        /// Samples needed.
        needed: usize,
    },
    /// A sample is NaN or infinite.
    #[error("field `{field}`: sample {index} is not finite (allowed: any finite number)")]
    NotFinite {
        /// `y` or `y_d`.
        field: &'static str,
        /// Index of the first bad sample.
        index: usize,
    },
}

/// The indexes of eqs (21)-(23) of 001.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DelayShiftedErrors {
    /// Eq. (23) of 001: the shift `k*` (in samples) minimising the window's maximum error.
    pub k_star: usize,
    /// `k* · Ts`.
    pub delay_s: f64,
    /// Eq. (21) of 001: `J_m = max |y(t) − y_d(t − k* Ts)|` over `[t_ss, t_ss + 2T]`.
    pub j_m: f64,
    /// Eq. (22) of 001: `J_e`, the RMS of the same error over the same window.
    pub j_e: f64,
}

/// Computes `k*`, `J_m` and `J_e` (001 eqs 21-23) for a periodic reference of period `period_s`.
///
/// The window is the `round(2T/Ts)` samples from `round(t_ss/Ts)` on (two whole
/// periods, so the rectangle rule gives eq. 22's integral), and both `k*` and the
/// indexes use it; `k` runs over `0 ..= round(T/Ts)`, ties going to the smaller shift.
pub fn delay_shifted_errors(
    y: &[f64],
    y_d: &[f64],
    ts_s: f64,
    period_s: f64,
    t_ss_s: f64,
) -> Result<DelayShiftedErrors, DelayError> {
    if !is_positive_finite(ts_s) {
        return Err(DelayError::SampleTime(ts_s));
    }
    let k_max = (period_s / ts_s).round();
    if !(period_s.is_finite() && k_max >= 1.0) {
        return Err(DelayError::Period {
            value: period_s,
            ts_s,
        });
    }
    if !(t_ss_s.is_finite() && t_ss_s >= period_s) {
        return Err(DelayError::SteadyStateTime {
            value: t_ss_s,
            period_s,
        });
    }
    if y_d.len() != y.len() {
        return Err(DelayError::LengthMismatch {
            got: y_d.len(),
            expected: y.len(),
        });
    }
    let k_max = k_max as usize;
    let start = ((t_ss_s / ts_s).round() as usize).max(k_max);
    let len = (2.0 * period_s / ts_s).round() as usize;
    let needed = start.saturating_add(len);
    if y.len() < needed {
        return Err(DelayError::TooShort {
            got: y.len(),
            needed,
        });
    }
    for (field, v) in [("y", y), ("y_d", y_d)] {
        if let Some(index) = first_non_finite(v) {
            return Err(DelayError::NotFinite { field, index });
        }
    }
    let window = &y[start..start + len];
    let mut best = (0usize, f64::INFINITY);
    for k in 0..=k_max {
        let shifted = &y_d[start - k..start - k + len];
        let mut worst = 0.0f64;
        for (a, b) in window.iter().zip(shifted) {
            worst = worst.max((a - b).abs());
            // This shift already loses; stop scanning it.
            if worst >= best.1 {
                break;
            }
        }
        if worst < best.1 {
            best = (k, worst);
        }
    }
    let k_star = best.0;
    let shifted = &y_d[start - k_star..start - k_star + len];
    let mut sq = 0.0;
    for (a, b) in window.iter().zip(shifted) {
        sq += (a - b) * (a - b);
    }
    Ok(DelayShiftedErrors {
        k_star,
        delay_s: k_star as f64 * ts_s,
        j_m: best.1,
        j_e: (sq / len as f64).sqrt(),
    })
}
