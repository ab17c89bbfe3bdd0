//! Step-response metrics of 001 §4.1: 10-90 % rise time, 2 % settling time,
//! overshoot, peak time and the vibration count `N_v`.
//!
//! Crossing instants are interpolated linearly between samples (the peak
//! parabolically), so the metrics resolve well below one sample period.

use thiserror::Error;

use super::{first_non_finite, is_positive_finite};

/// Half-width of the settling band, as a fraction of the step size.
const BAND: f64 = 0.02;

/// Why step metrics could not be computed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum StepError {
    /// The sample time is not a positive finite number.
    #[error("field `ts_s`: {0} is not allowed (allowed: finite and > 0)")]
    SampleTime(f64),
    /// The step time is outside the record.
    #[error(
        "field `step_time_s`: {value} is not allowed (allowed: 0 <= step_time_s <= {last_s}, leaving at least 2 samples after the step)"
    )]
    StepTime {
        /// The step time given.
        value: f64,
        /// The latest allowed step time.
        last_s: f64,
    },
    /// A sample or level is NaN or infinite.
    #[error("field `{field}`: entry {index} is not finite (allowed: any finite number)")]
    NotFinite {
        /// `y`, `initial` or `final_value`.
        field: &'static str,
        /// Index of the bad sample (0 for a scalar).
        index: usize,
    },
    /// The initial and final values are equal, so there is no step to measure.
    #[error(
        "field `final_value`: {0} is not allowed (allowed: any finite value other than `initial`)"
    )]
    ZeroStep(f64),
}

/// Step-response metrics; times are measured from the step time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepMetrics {
    /// Time from the 10 % to the 90 % crossing (`t_r`), `None` if 90 % is never reached.
    pub rise_time_s: Option<f64>,
    /// Time after which the response stays within ±2 % of the step around the final
    /// value (`t_s`), `None` if it is still outside at the end of the record.
    pub settling_time_s: Option<f64>,
    /// `M_p`: the largest excursion beyond the final value, in % of the step (0 if none).
    pub overshoot_pct: f64,
    /// Time of the largest excursion beyond the final value, `None` without overshoot.
    pub peak_time_s: Option<f64>,
    /// `N_v`: half the number of passes through the final value (see [`step_metrics`]).
    pub n_v: f64,
    /// The final value used (given, or the mean of the record's last tenth).
    pub final_value: f64,
}

/// Measures a step response `y` (sample `k` at `k·ts_s`) to a step from
/// `initial` to `final_value` applied at `step_time_s`.
///
/// Without `final_value`, the mean of the last tenth of the record is used.
/// `N_v` follows 001 ("half of the number that the response curve passes through
/// the steady value"), where a pass counts only once the response has gone from
/// one side of the ±2 % band to the other, so that noise and a slow creep into the
/// band do not count: a response that overshoots the band once and then settles
/// has `N_v = 0.5`, one that never leaves the band's near side has `N_v = 0`.
pub fn step_metrics(
    ts_s: f64,
    y: &[f64],
    step_time_s: f64,
    initial: f64,
    final_value: Option<f64>,
) -> Result<StepMetrics, StepError> {
    if !is_positive_finite(ts_s) {
        return Err(StepError::SampleTime(ts_s));
    }
    let last_s = y.len().saturating_sub(2) as f64 * ts_s;
    if y.len() < 2 || !(step_time_s.is_finite() && (0.0..=last_s).contains(&step_time_s)) {
        return Err(StepError::StepTime {
            value: step_time_s,
            last_s,
        });
    }
    if let Some(index) = first_non_finite(y) {
        return Err(StepError::NotFinite { field: "y", index });
    }
    if !initial.is_finite() {
        return Err(StepError::NotFinite {
            field: "initial",
            index: 0,
        });
    }
    // The first sample at or after the step (a tolerance absorbs t = k·ts rounding).
    let first = ((step_time_s / ts_s) - 1e-9).ceil().max(0.0) as usize;
    let final_value = match final_value {
        Some(v) if !v.is_finite() => {
            return Err(StepError::NotFinite {
                field: "final_value",
                index: 0,
            });
        }
        Some(v) => v,
        None => {
            let tail = &y[first..];
            let n = (tail.len() / 10).max(1);
            tail[tail.len() - n..].iter().sum::<f64>() / n as f64
        }
    };
    let size = final_value - initial;
    if size == 0.0 {
        return Err(StepError::ZeroStep(final_value));
    }
    // Normalised response: 0 before the step, 1 at the final value, for either sign.
    let norm = |i: usize| (y[i] - initial) / size;
    let time = |i: f64| i * ts_s - step_time_s;
    // The sample before the step, if any, brackets crossings that happen at once.
    let from = first.saturating_sub(1);

    let crossing = |level: f64, start: usize| -> Option<f64> {
        (start.max(first)..y.len()).find_map(|i| {
            let ni = norm(i);
            if ni < level {
                return None;
            }
            if i > from && i > 0 && norm(i - 1) < level {
                let prev = norm(i - 1);
                Some((i - 1) as f64 + (level - prev) / (ni - prev))
            } else {
                Some(i as f64)
            }
        })
    };
    let rise_time_s = crossing(0.1, first)
        .and_then(|t10| crossing(0.9, t10.floor() as usize).map(|t90| (t90 - t10) * ts_s));

    // Settling: the last sample outside the band, then the interpolated re-entry.
    let dev = |i: usize| norm(i) - 1.0;
    let settling_time_s = match (from..y.len()).rev().find(|&i| dev(i).abs() > BAND) {
        None => Some(0.0),
        Some(j) if j + 1 == y.len() => None,
        Some(j) => {
            let (a, b) = (dev(j), dev(j + 1));
            let edge = BAND * a.signum();
            let frac = ((a - edge) / (a - b)).clamp(0.0, 1.0);
            Some(time(j as f64 + frac).max(0.0))
        }
    };

    let (peak_i, peak) =
        (first..y.len())
            .map(|i| (i, norm(i)))
            .fold((first, f64::NEG_INFINITY), |best, p| {
                if p.1 > best.1 { p } else { best }
            });
    let (overshoot_pct, peak_time_s) = if peak > 1.0 {
        // A parabola through the peak and its neighbours refines the peak between samples.
        let (mut t, mut v) = (peak_i as f64, peak);
        if peak_i > first && peak_i + 1 < y.len() {
            let (l, r) = (norm(peak_i - 1), norm(peak_i + 1));
            let curv = l - 2.0 * peak + r;
            if curv < 0.0 {
                let off = 0.5 * (l - r) / curv;
                t += off;
                v = peak - 0.25 * (l - r) * off;
            }
        }
        (100.0 * (v - 1.0), Some(time(t)))
    } else {
        (0.0, None)
    };

    let mut side = -1.0;
    let mut passes = 0usize;
    for i in first..y.len() {
        let d = dev(i);
        if (side < 0.0 && d > BAND) || (side > 0.0 && d < -BAND) {
            passes += 1;
            side = -side;
        }
    }

    Ok(StepMetrics {
        rise_time_s,
        settling_time_s,
        overshoot_pct,
        peak_time_s,
        n_v: passes as f64 / 2.0,
        final_value,
    })
}
