//! Identification procedures on a recording, shared by `piezolab identify` and the
//! server's identification jobs: each takes the input and output columns, a fit
//! window and options, and returns the model file with the fit's figures of merit.
//!
//! So far: P-I weights by least squares (000 §2.3.2, eq 3), optionally with the
//! sensor offset fitted alongside or with the weights beyond the first kept ≥ 0.

use std::ops::Range;

use control::hysteresis::uniform_thresholds;
use control::identify::{pi_least_squares, pi_least_squares_nonneg, pi_least_squares_offset};
use control::model::{
    DynamicsSpec, ExtensionSpec, HysteresisSpec, InputSpec, MODEL_FORMAT, Model, ModelFile,
    OutputSpec,
};
use thiserror::Error;

use crate::recording::Recording;

/// Why an identification could not be done.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum IdentifyError {
    /// An option is out of its range.
    #[error("field `{field}`: {value} is not allowed (allowed: {allowed})")]
    Option {
        /// The option.
        field: &'static str,
        /// The value given.
        value: String,
        /// Its range.
        allowed: String,
    },
    /// The numerics failed (e.g. the window's input does not excite every operator).
    #[error("{0}")]
    Fit(String),
}

/// The sensor offset removed before a hysteresis fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OutputOffset {
    /// The mean of the window's first 50 samples when the stage is at rest there (input
    /// and output still), else fitted with the weights, as `Fit` (a recording that
    /// starts mid-motion has no sample that reads the offset).
    Auto,
    /// This value, in the output unit.
    Value(f64),
    /// Fitted with the weights; written as an `output_offset` extension.
    Fit,
}

impl std::str::FromStr for OutputOffset {
    type Err = IdentifyError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "auto" => Ok(Self::Auto),
            "fit" => Ok(Self::Fit),
            other => other
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .map(Self::Value)
                .ok_or_else(|| IdentifyError::Option {
                    field: "output_offset",
                    value: format!("`{other}`"),
                    allowed: "auto, fit or a finite number".to_owned(),
                }),
        }
    }
}

/// What a P-I fit is asked for.
#[derive(Debug, Clone)]
pub struct HysteresisRequest {
    /// Play operators (1-200), thresholds by 000 eq 5.
    pub operators: usize,
    /// The samples fitted; the samples after it validate the model.
    pub window: Range<usize>,
    /// The sensor offset.
    pub output_offset: OutputOffset,
    /// Keep every weight beyond the first ≥ 0 (a monotone, invertible model).
    pub nonneg: bool,
    /// Keep this model's dynamics and extensions and fit y / G(1).
    pub base: Option<Model>,
    /// Lowest safe input for the model file (default: the recording's minimum).
    pub input_min: Option<f64>,
    /// Highest safe input (default: the recording's maximum).
    pub input_max: Option<f64>,
    /// The input's unit.
    pub input_unit: String,
    /// The output's unit.
    pub output_unit: String,
}

/// A P-I fit's model and figures of merit.
#[derive(Debug, Clone)]
pub struct HysteresisOutcome {
    /// The model file.
    pub file: ModelFile,
    /// The offset removed from the output, output unit.
    pub offset: f64,
    /// RMSE on the window, % of the output range.
    pub fit_rmse_pct: f64,
    /// Largest error on the window, % of the output range.
    pub fit_max_pct: f64,
    /// RMSE of the prediction after the window, % of the output range (if any samples follow).
    pub validation_rmse_pct: Option<f64>,
    /// How the offset was found, in words.
    pub offset_source: &'static str,
    /// What the user must know before trusting the model (a fit that does not describe
    /// the recording); empty when none.
    pub warnings: Vec<String>,
}

/// Samples at the window's start that `auto` reads the offset from when they are still.
const REST_SAMPLES: usize = 50;

/// How much the input and the output may move over those samples and still count as at
/// rest, as a fraction of their ranges over the window.
const REST_SPREAD: f64 = 0.01;

/// An RMSE above this, % of the output range, means the model does not describe the
/// recording: the outcome says so loudly.
pub const POOR_FIT_PCT: f64 = 10.0;

/// Whether the stage is at rest over the first samples of `u` and `y` (a window): both
/// move by at most [`REST_SPREAD`] of their ranges over the whole window.
pub fn starts_at_rest(u: &[f64], y: &[f64]) -> bool {
    let n = REST_SAMPLES.min(u.len()).min(y.len());
    let still = |v: &[f64]| range_of(&v[..n]) <= REST_SPREAD * range_of(v);
    n >= 2 && still(u) && still(y)
}

/// Checks an operator count.
pub fn check_operators(n: usize) -> Result<(), IdentifyError> {
    if !(1..=200).contains(&n) {
        return Err(IdentifyError::Option {
            field: "operators",
            value: n.to_string(),
            allowed: "1..=200".to_owned(),
        });
    }
    Ok(())
}

/// A new model file's frame: format, rate, input range and units, static unit dynamics.
pub fn new_model_file(sample_rate_hz: f64, input: InputSpec, output_unit: &str) -> ModelFile {
    ModelFile {
        format: MODEL_FORMAT.to_owned(),
        sample_rate_hz,
        input,
        output: OutputSpec {
            unit: output_unit.to_string(),
        },
        hysteresis: None,
        // y(k) = w(k): one state that nothing reaches.
        dynamics: DynamicsSpec::DiscreteStateSpace {
            a: vec![vec![0.0]],
            b: vec![0.0],
            c: vec![0.0],
            d: 1.0,
        },
        extensions: Vec::new(),
    }
}

/// `max - min` of `v` (0 for an empty slice).
pub fn range_of(v: &[f64]) -> f64 {
    let (lo, hi) = v
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    if hi >= lo { hi - lo } else { 0.0 }
}

/// RMS of `a − b` as % of `b`'s range.
pub fn rmse_pct(a: &[f64], b: &[f64]) -> f64 {
    let e: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    100.0 * control::metrics::rmse(&e) / range_of(b)
}

/// P-I weights by least squares on `u[window] → y[window]` (000 §2.3.2).
pub fn identify_hysteresis(
    rec: &Recording,
    u: &[f64],
    y_raw: &[f64],
    req: &HysteresisRequest,
) -> Result<HysteresisOutcome, IdentifyError> {
    check_operators(req.operators)?;
    let win = req.window.clone();
    if win.end > u.len() || win.end > y_raw.len() || win.len() < 2 {
        return Err(IdentifyError::Option {
            field: "window",
            value: format!("{} .. {}", win.start, win.end),
            allowed: format!("at least 2 of the recording's {} samples", u.len()),
        });
    }
    let (fit_offset, off, offset_source) =
        chosen_offset(req, &u[win.clone()], &y_raw[win.clone()])?;
    let gain = match &req.base {
        Some(m) => m.dynamics().dc_gain().map_err(|e| {
            IdentifyError::Fit(format!("the base model's dynamics have no DC gain: {e}"))
        })?,
        None => 1.0,
    };
    let y: Vec<f64> = y_raw.iter().map(|v| (v - off) / gain).collect();
    let (uw, yw) = (&u[win.clone()], &y[win.clone()]);
    let amplitude = uw.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let r = uniform_thresholds(req.operators, amplitude)
        .map_err(|e| IdentifyError::Fit(format!("thresholds: {e}")))?;
    let (fit, fitted_offset) = if fit_offset {
        let o =
            pi_least_squares_offset(uw, yw, &r).map_err(|e| IdentifyError::Fit(e.to_string()))?;
        (o.fit, o.offset)
    } else if req.nonneg {
        (
            pi_least_squares_nonneg(uw, yw, &r, 1)
                .map_err(|e| IdentifyError::Fit(e.to_string()))?,
            0.0,
        )
    } else {
        (
            pi_least_squares(uw, yw, &r).map_err(|e| IdentifyError::Fit(e.to_string()))?,
            0.0,
        )
    };
    let off = off + fitted_offset * gain;
    let validation_rmse_pct = (win.end < rec.len()).then(|| {
        // The model runs on from the window's start; the rest of the record validates it.
        let pred: Vec<f64> = fit
            .model
            .evaluate(&u[win.start..])
            .iter()
            .map(|w| w + fitted_offset)
            .collect();
        rmse_pct(&pred[win.len()..], &y[win.end..])
    });
    let input = InputSpec {
        unit: req.input_unit.clone(),
        min: req
            .input_min
            .unwrap_or_else(|| u.iter().copied().fold(f64::INFINITY, f64::min)),
        max: req
            .input_max
            .unwrap_or_else(|| u.iter().copied().fold(f64::NEG_INFINITY, f64::max)),
    };
    let mut file = match &req.base {
        Some(m) => {
            let mut file = m.file().clone();
            file.input = input;
            file
        }
        None => new_model_file(rec.sample_rate_hz(), input, &req.output_unit),
    };
    file.hysteresis = Some(HysteresisSpec::PrandtlIshlinskii {
        thresholds: fit.model.thresholds().to_vec(),
        weights: fit.model.weights().to_vec(),
    });
    if fit_offset {
        file.extensions
            .retain(|e| !matches!(e, ExtensionSpec::OutputOffset { .. }));
        file.extensions
            .push(ExtensionSpec::OutputOffset { value: off });
    }
    let warnings = poor_fit_warnings(fit.rmse_pct_of_range, validation_rmse_pct);
    Ok(HysteresisOutcome {
        file,
        offset: off,
        fit_rmse_pct: fit.rmse_pct_of_range,
        fit_max_pct: fit.max_pct_of_range,
        validation_rmse_pct,
        offset_source,
        warnings,
    })
}

/// Whether the offset is fitted with the weights, the offset removed before the fit
/// (0 when fitted), and how it was found, for `req` on the window's `u` and `y`.
fn chosen_offset(
    req: &HysteresisRequest,
    u: &[f64],
    y: &[f64],
) -> Result<(bool, f64, &'static str), IdentifyError> {
    let at_rest = starts_at_rest(u, y);
    let (fit, source) = match req.output_offset {
        OutputOffset::Fit => (true, "fitted with the weights (asked for)"),
        OutputOffset::Value(_) => (false, "given"),
        OutputOffset::Auto if at_rest => {
            (false, "the mean of the window's first 50 samples, at rest")
        }
        OutputOffset::Auto => (
            true,
            "fitted with the weights: the window does not start at rest",
        ),
    };
    if fit && req.nonneg {
        return Err(IdentifyError::Option {
            field: "output_offset",
            value: if req.output_offset == OutputOffset::Auto {
                "auto, on a window that does not start at rest".to_owned()
            } else {
                "fit".to_owned()
            },
            allowed: "a number when the weights are kept >= 0 (or a window that starts at rest)"
                .to_owned(),
        });
    }
    let off = match req.output_offset {
        OutputOffset::Value(v) => v,
        OutputOffset::Auto if !fit => {
            let head = &y[..y.len().min(REST_SAMPLES)];
            head.iter().sum::<f64>() / head.len() as f64
        }
        _ => 0.0,
    };
    Ok((fit, off, source))
}

/// The warnings of a P-I fit whose RMSE on the window or after it exceeds
/// [`POOR_FIT_PCT`] of the output range.
fn poor_fit_warnings(fit_pct: f64, validation_pct: Option<f64>) -> Vec<String> {
    let mut out = Vec::new();
    // A NaN figure (an empty range) is poor too.
    let poor = |pct: f64| pct.is_nan() || pct > POOR_FIT_PCT;
    if poor(fit_pct) {
        out.push(format!(
            "RMSE {fit_pct:.1} % of the output range on the fitted window: the model does not describe this recording (check the columns, the window and the offset; more operators may help)"
        ));
    }
    if let Some(v) = validation_pct
        && poor(v)
    {
        out.push(format!(
            "RMSE {v:.1} % of the output range after the window: the model does not predict the rest of the recording"
        ));
    }
    out
}

/// What a linear-dynamics fit is asked for (000 §2.3.1, 001 §3.3).
#[derive(Debug, Clone)]
pub struct DynamicsRequest {
    /// The samples used.
    pub window: Range<usize>,
    /// Poles of the discrete model.
    pub order: usize,
    /// Poles minus zeros: 0 biproper, 1 strictly proper.
    pub relative_degree: usize,
    /// Input delay in samples; `None`: estimated over `0..=max_delay_samples`.
    pub delay_samples: Option<usize>,
    /// Largest delay the estimate tries.
    pub max_delay_samples: usize,
    /// Samples per H1 segment; `None`: a power of two giving at least 8 segments.
    pub segment: Option<usize>,
    /// Band of the fit, Hz; `None`: two H1 bins up to 0.4 × the sample rate.
    pub band_hz: (Option<f64>, Option<f64>),
    /// Points with lower coherence are left out.
    pub min_coherence: f64,
    /// Keep this model's hysteresis and extensions, replace its dynamics.
    pub base: Option<Model>,
    /// The input's unit.
    pub input_unit: String,
    /// The output's unit.
    pub output_unit: String,
}

/// A dynamics fit's model and figures of merit.
#[derive(Debug, Clone)]
pub struct DynamicsOutcome {
    /// The model file.
    pub file: ModelFile,
    /// The H1 estimate the model was fitted to.
    pub frf: control::metrics::FrfEstimate,
    /// Samples per H1 segment.
    pub segment: usize,
    /// The band of the fit, Hz.
    pub band_hz: (f64, f64),
    /// Lowest coherence inside the band.
    pub min_coherence: f64,
    /// Frequency points used.
    pub points_used: usize,
    /// The input delay, samples.
    pub delay_samples: usize,
    /// Largest magnitude error over the points used, dB.
    pub max_mag_error_db: f64,
    /// Largest phase error over the points used, deg.
    pub max_phase_error_deg: f64,
    /// Unstable poles reflected into the unit circle.
    pub reflected_poles: usize,
    /// Fit % (NRMSE, MATLAB's `compare`) with a zero and an estimated initial state.
    pub fit_percent: (Option<f64>, Option<f64>),
}

/// The H1 segment length: a power of two giving at least 8 half-overlapping segments.
pub fn default_segment(len: usize, max_len: usize) -> usize {
    let mut s = 64usize;
    while s * 2 <= max_len && s * 2 * 9 / 2 <= len {
        s *= 2;
    }
    s.min(len)
}

/// A discrete model of the linear dynamics fitted to the H1 estimate of `u → y`.
pub fn identify_dynamics(
    sample_rate_hz: f64,
    u: &[f64],
    y: &[f64],
    req: &DynamicsRequest,
) -> Result<DynamicsOutcome, IdentifyError> {
    use control::identify::{
        DynamicsFitConfig, InitialState, compare, estimate_delay, fit_frequency_response,
    };
    let win = req.window.clone();
    if win.end > u.len().min(y.len()) || win.len() < 64 {
        return Err(IdentifyError::Option {
            field: "window",
            value: format!("{} .. {}", win.start, win.end),
            allowed: format!("at least 64 of the recording's {} samples", u.len()),
        });
    }
    let (uw, yw) = (&u[win.clone()], &y[win.clone()]);
    let fs = sample_rate_hz;
    let seg = req
        .segment
        .unwrap_or_else(|| default_segment(uw.len(), 1 << 18));
    let f_min = req.band_hz.0.unwrap_or(2.0 * fs / seg as f64);
    let f_max = req.band_hz.1.unwrap_or(0.4 * fs);
    let fit_err = |e: &dyn std::fmt::Display| IdentifyError::Fit(e.to_string());
    let config = |delay: usize| {
        DynamicsFitConfig::new(
            1.0 / fs,
            req.order,
            req.relative_degree,
            delay,
            f_min,
            f_max,
            req.min_coherence,
        )
        .map_err(|e| fit_err(&e))
    };
    let frf = control::metrics::h1_estimate(uw, yw, fs, seg).map_err(|e| fit_err(&e))?;
    let delay = match req.delay_samples {
        Some(d) => d,
        None => {
            estimate_delay(&frf, &config(0)?, req.max_delay_samples)
                .map_err(|e| fit_err(&e))?
                .samples
        }
    };
    let fit = fit_frequency_response(&frf, &config(delay)?).map_err(|e| fit_err(&e))?;
    let min_coherence = frf
        .freqs_hz
        .iter()
        .zip(&frf.coherence)
        .filter(|(f, _)| (f_min..=f_max).contains(*f))
        .map(|(_, &c)| c)
        .fold(f64::INFINITY, f64::min);
    let with_delay = fit.model_with_delay().map_err(|e| fit_err(&e))?;
    let percent = |policy| {
        compare(&with_delay, uw, yw, policy)
            .ok()
            .map(|c| c.fit_percent)
    };
    let fit_percent = (
        percent(InitialState::Zero),
        percent(InitialState::Estimated),
    );
    let g = &fit.model;
    let n = g.order();
    let a_flat = g.a_flat();
    let dynamics = DynamicsSpec::DiscreteStateSpace {
        a: a_flat.chunks_exact(n).map(<[f64]>::to_vec).collect(),
        b: g.b_flat().to_vec(),
        c: g.c_flat().to_vec(),
        d: g.d(),
    };
    let mut file = match &req.base {
        Some(m) => m.file().clone(),
        None => new_model_file(
            fs,
            InputSpec {
                unit: req.input_unit.clone(),
                min: u.iter().copied().fold(f64::INFINITY, f64::min),
                max: u.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            },
            &req.output_unit,
        ),
    };
    file.sample_rate_hz = fs;
    file.dynamics = dynamics;
    file.extensions
        .retain(|e| !matches!(e, ExtensionSpec::InputDelay { .. }));
    if delay > 0 {
        file.extensions
            .push(ExtensionSpec::InputDelay { samples: delay });
    }
    Ok(DynamicsOutcome {
        file,
        segment: seg,
        band_hz: (f_min, f_max),
        min_coherence,
        points_used: fit.points_used,
        delay_samples: delay,
        max_mag_error_db: fit.max_mag_error_db,
        max_phase_error_deg: fit.max_phase_error_deg,
        reflected_poles: fit.reflected_poles,
        fit_percent,
        frf,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_window_is_at_rest_only_when_input_and_output_are_still_at_its_start() {
        // Held for 100 samples, then a ramp up and down.
        let u: Vec<f64> = (0..1000)
            .map(|k| {
                if k < 100 {
                    0.0
                } else {
                    ((k - 100) as f64 * 0.1).sin() * 50.0
                }
            })
            .collect();
        let y: Vec<f64> = u.iter().map(|v| 0.4 * v + 3.0).collect();
        assert!(starts_at_rest(&u, &y));
        // The same record from sample 200 on: mid-motion.
        assert!(!starts_at_rest(&u[200..], &y[200..]));
        // Still input, but the output creeps by more than 1 % of its range.
        let creeping: Vec<f64> = y
            .iter()
            .enumerate()
            .map(|(k, v)| v + (k.min(50) as f64) * 0.05)
            .collect();
        assert!(!starts_at_rest(&u, &creeping));
    }

    #[test]
    fn poor_fits_are_warned_about_on_the_window_and_after_it() {
        assert!(poor_fit_warnings(1.0, Some(2.0)).is_empty());
        assert_eq!(poor_fit_warnings(25.0, None).len(), 1);
        assert_eq!(poor_fit_warnings(1.0, Some(f64::NAN)).len(), 1);
    }
}
