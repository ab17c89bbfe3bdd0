//! Identification procedures on a recording, shared by `piezolab identify` and the
//! server's identification jobs: each takes the input and output columns, a fit
//! window and options, and returns the model file with the fit's figures of merit.
//!
//! P-I weights by least squares (000 §2.3.2, eq 3) with the defaults a real
//! recording needs: thresholds by 000 eq 5's spacing over the window input's range,
//! operators that start from the state the window starts in, the output offset
//! fitted with the weights, `cond(Φ)` reported, and monotone weights when the plain
//! ones oscillate; and the linear dynamics from a sweep, with the fit % taken about
//! the recording's operating point.

use std::ops::Range;

use control::hysteresis::uniform_thresholds;
use control::identify::{
    OSCILLATION_SHARE, PiProblem, PiSolution, WeightsMethod, evaluate_from, negative_weight_share,
};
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

/// The output offset of a hysteresis fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OutputOffset {
    /// Fitted with the weights, as `Fit`. A reading at rest is not the offset: the
    /// one-sided P-I's output at rest is `Σ q_i w_i(0)`, not 0 (e.g. `−90 Σ q_i` held
    /// at −90 V), and its loop is centred at `−Σ q_i r_i / 2` from the rest value.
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

/// How the P-I weights are to be found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WeightsChoice {
    /// Plain least squares unless its weights oscillate, then monotone
    /// ([`PiProblem::solve_auto`]).
    Auto,
    /// This method, whatever the weights look like.
    Forced(WeightsMethod),
}

impl std::str::FromStr for WeightsChoice {
    type Err = IdentifyError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "auto" => Ok(Self::Auto),
            "plain" => Ok(Self::Forced(WeightsMethod::Plain)),
            "monotone" => Ok(Self::Forced(WeightsMethod::Monotone)),
            "regularised" => Ok(Self::Forced(WeightsMethod::Regularised)),
            other => Err(IdentifyError::Option {
                field: "weights",
                value: format!("`{other}`"),
                allowed: "auto, plain, monotone or regularised".to_owned(),
            }),
        }
    }
}

/// What a P-I fit is asked for.
#[derive(Debug, Clone)]
pub struct HysteresisRequest {
    /// Play operators (1-200), thresholds by 000 eq 5 over the window input's range.
    pub operators: usize,
    /// The samples fitted; the samples after it validate the model.
    pub window: Range<usize>,
    /// The sensor offset.
    pub output_offset: OutputOffset,
    /// How the weights are found.
    pub weights: WeightsChoice,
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
    /// `cond(Φ S)` of the column-scaled least-squares problem (offset column included).
    pub cond: f64,
    /// How the weights were found.
    pub weights_method: WeightsMethod,
    /// Why that method, in one sentence.
    pub weights_reason: String,
    /// `λ` of the regularised fit (on the column-scaled weights).
    pub lambda: Option<f64>,
    /// Every operator's state before the window's first sample, input unit (0: zero state).
    pub start_state: f64,
    /// How the start state was chosen, in words.
    pub start_source: String,
    /// The thresholds' span `n·r_2`: the window input's `max − min`.
    pub threshold_span: f64,
    /// What the user must know before trusting the model (a fit that does not describe
    /// the recording, oscillating weights, an ill-conditioned problem); empty when none.
    pub warnings: Vec<String>,
}

/// Above this `cond(Φ S)` the weights are poorly determined by the window: warned about.
pub const ILL_CONDITIONED: f64 = 1e5;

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

/// The thresholds of 000 eq 5, `r_i = (i − 1)/n · (max − min)` of the window's input.
///
/// A one-sided operator `f_r` (000 eq 2) holds a band of width `r`, so an input that
/// spans `max − min` moves every operator with `r < max − min`: this spacing is that
/// of symmetric (±r) operators spread over the half-range `(max − min)/2`. It follows
/// the recording's excursion, not its sign: `−90..+90` V and `−20..+120` V give
/// 180 V and 140 V (`max|u|` gave 90 V and 120 V, and left the lower half of every
/// branch of a bipolar loop without a breakpoint).
pub fn window_thresholds(n: usize, u: &[f64]) -> Result<Vec<f64>, IdentifyError> {
    uniform_thresholds(n, range_of(u)).map_err(|e| {
        IdentifyError::Fit(format!(
            "thresholds over the window input's range: {e} (the input must move)"
        ))
    })
}

/// The operator start states worth trying for a window, with how each was chosen.
///
/// A window that starts at rest at `u₀` (input and output still, [`starts_at_rest`])
/// starts with every operator at `u₀`, the state a long rest there leaves. For
/// `u₀ ≤ 0` the model file's zero state gives the same operators from its first sample
/// on (`f_r(u₀, 0) = u₀`); for `u₀ > 0` the model file names the start
/// (`initial_hysteresis_state`), which it can when the window is where the recording
/// starts (`named_start`); the zero state (a rise from rest at 0 to `u₀`) is tried
/// too, and the better fit kept. A window that starts in motion has no reading of its
/// history: the zero state.
fn start_candidates(u: &[f64], y: &[f64], named_start: bool) -> Vec<(f64, String)> {
    let u0 = u[0];
    if !starts_at_rest(u, y) {
        return vec![(
            0.0,
            "the zero state (the window starts in motion)".to_owned(),
        )];
    }
    let at_u0 = (
        u0,
        format!("every operator at {u0} (the window starts at rest there)"),
    );
    if u0 <= 0.0 {
        return vec![at_u0];
    }
    let zero = (
        0.0,
        format!(
            "the zero state (the window starts at rest at {u0}, taken as reached by a rise from 0)"
        ),
    );
    if named_start {
        vec![zero, at_u0]
    } else {
        vec![zero]
    }
}

/// The weights for `problem` as `choice` asks, with the reason in one sentence.
fn solve_weights(
    problem: &PiProblem<'_>,
    choice: WeightsChoice,
) -> Result<(PiSolution, String), IdentifyError> {
    let fit = |e: control::identify::IdentifyError| IdentifyError::Fit(e.to_string());
    match choice {
        WeightsChoice::Auto => {
            let a = problem.solve_auto().map_err(fit)?;
            Ok((a.solution, a.reason))
        }
        WeightsChoice::Forced(method) => {
            let s = problem.solve(method).map_err(fit)?;
            let reason = format!("{} (asked for)", method.name());
            Ok((s, reason))
        }
    }
}

/// The best fit over the start candidates of the window `(uw, yw)`, and how its start
/// state was chosen.
fn fit_window(
    uw: &[f64],
    yw: &[f64],
    thresholds: &[f64],
    fit_offset: bool,
    choice: WeightsChoice,
    named_start: bool,
) -> Result<(PiSolution, String, String), IdentifyError> {
    let mut best: Option<(PiSolution, String, String)> = None;
    for (start, source) in start_candidates(uw, yw, named_start) {
        let problem = PiProblem {
            u: uw,
            y: yw,
            thresholds,
            start,
            offset: fit_offset,
        };
        let (s, reason) = solve_weights(&problem, choice)?;
        let better = best.as_ref().is_none_or(|b| s.fit.rmse < b.0.fit.rmse);
        if better {
            best = Some((s, reason, source));
        }
    }
    best.ok_or_else(|| IdentifyError::Fit("no start state to try".to_owned()))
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
    let (fit_offset, off, offset_source) = chosen_offset(req);
    let gain = match &req.base {
        Some(m) => m.dynamics().dc_gain().map_err(|e| {
            IdentifyError::Fit(format!("the base model's dynamics have no DC gain: {e}"))
        })?,
        None => 1.0,
    };
    let y: Vec<f64> = y_raw.iter().map(|v| (v - off) / gain).collect();
    let (uw, yw) = (&u[win.clone()], &y[win.clone()]);
    let r = window_thresholds(req.operators, uw)?;
    let (sol, weights_reason, start_source) =
        fit_window(uw, yw, &r, fit_offset, req.weights, req.window.start == 0)?;
    let validation_rmse_pct = (win.end < rec.len()).then(|| {
        // The model runs on from the window's start; the rest of the record validates it.
        let pred = evaluate_from(&sol.fit.model, &u[win.start..], sol.start, sol.offset);
        rmse_pct(&pred[win.len()..], &y[win.end..])
    });
    let mut warnings = poor_fit_warnings(sol.fit.rmse_pct_of_range, validation_rmse_pct);
    warnings.extend(weight_warnings(&sol));
    Ok(HysteresisOutcome {
        file: hysteresis_file(rec, u, req, &sol, off + sol.offset * gain, fit_offset),
        offset: off + sol.offset * gain,
        fit_rmse_pct: sol.fit.rmse_pct_of_range,
        fit_max_pct: sol.fit.max_pct_of_range,
        validation_rmse_pct,
        offset_source,
        cond: sol.cond,
        weights_method: sol.method,
        weights_reason,
        lambda: sol.lambda,
        start_state: sol.start,
        start_source,
        threshold_span: range_of(uw),
        warnings,
    })
}

/// The model file of a P-I fit: the base model's (or a new frame), the fitted
/// hysteresis, the offset `off` as an extension when it was fitted, and the operators'
/// start state when it is not the zero state.
fn hysteresis_file(
    rec: &Recording,
    u: &[f64],
    req: &HysteresisRequest,
    sol: &PiSolution,
    off: f64,
    fit_offset: bool,
) -> ModelFile {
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
        thresholds: sol.fit.model.thresholds().to_vec(),
        weights: sol.fit.model.weights().to_vec(),
    });
    if fit_offset {
        file.extensions
            .retain(|e| !matches!(e, ExtensionSpec::OutputOffset { .. }));
        file.extensions
            .push(ExtensionSpec::OutputOffset { value: off });
    }
    // A start at rest away from 0 (every operator at it, the linear part settled),
    // when the window is where the recording starts.
    file.extensions
        .retain(|e| !matches!(e, ExtensionSpec::InitialHysteresisState { .. }));
    let rest_v = sol.start;
    if rest_v != 0.0 && req.window.start == 0 && (file.input.min..=file.input.max).contains(&rest_v)
    {
        file.extensions
            .push(ExtensionSpec::InitialHysteresisState { rest_v });
    }
    file
}

/// Whether the offset is fitted with the weights, the offset removed before the fit
/// (0 when fitted), and how it was found.
fn chosen_offset(req: &HysteresisRequest) -> (bool, f64, &'static str) {
    match req.output_offset {
        OutputOffset::Fit => (true, 0.0, "fitted with the weights (asked for)"),
        OutputOffset::Value(v) => (false, v, "given"),
        OutputOffset::Auto => (true, 0.0, "fitted with the weights"),
    }
}

/// The warnings about the weights themselves: oscillating weights that were kept, and
/// an ill-conditioned problem.
fn weight_warnings(sol: &PiSolution) -> Vec<String> {
    let mut out = Vec::new();
    let share = negative_weight_share(sol.fit.model.weights());
    if sol.method != WeightsMethod::Monotone && share > OSCILLATION_SHARE {
        out.push(format!(
            "the {} weights alternate in sign (negative weights beyond the first carry {:.1} % of Σ|q|, over {:.0} %): the loading curve is not monotone and the model may not be invertible; `--weights monotone` keeps q_i >= 0",
            sol.method.name(),
            100.0 * share,
            100.0 * OSCILLATION_SHARE
        ));
    }
    if sol.cond > ILL_CONDITIONED {
        out.push(format!(
            "cond(Φ) = {:.3e} (over {ILL_CONDITIONED:.0e}): the operators are nearly collinear over this window and the weights are poorly determined (fewer operators or a richer input help)",
            sol.cond
        ));
    }
    out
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
