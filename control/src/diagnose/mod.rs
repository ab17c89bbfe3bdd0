//! The mismatch finder: given a model and a recording (u, y), where do simulation
//! and measurement differ, which left-out physics explains it, and how much better
//! the model gets with it, judged on samples the fit did not see.
//!
//! The recording is cut into short blocks (50 ms); even blocks fit, odd blocks judge
//! (cross-validation within the recording rather than an information criterion: it
//! needs no noise model and no count of effective parameters for the grid-searched
//! ones; the simulation always runs over the whole record, so the stage's state is
//! continuous). Short blocks let an effect that shows only now and then (a clipped
//! peak, the ring after a step) be seen by both halves; the candidates have at most
//! three parameters each, too few to learn the residual of one block and carry it to
//! the next. A candidate effect is kept when it cuts the judged RMSE by at least
//! [`DiagnoseOptions::min_gain`] and the residual is not already at the sensor's noise.
//! Candidates ([`CANDIDATES`], fitted in [`candidates`]) are tried greedily: the best
//! one is added to the model and the others are tried again on top of it.
//!
//! The residual of the model as given and of the augmented model are tested
//! ([`residual`]: whiteness, cross-correlation with the input, spectrum against the
//! noise floor, motion phase, trend). When a structured residual well above the noise
//! remains that no candidate explains, the finder reports it as `unexplained`, with
//! where it is, rather than force a name on it.

mod bounds;
mod candidates;
mod data;
mod explain;
mod refine;
pub mod residual;
mod search;
mod slow;

use thiserror::Error;

pub use bounds::RejectReason;
use bounds::verdict;
pub use candidates::{CANDIDATES, Candidate};
use candidates::{Fitted, extended};
use data::Data;
pub use residual::{ResidualTests, residual_tests};

use crate::model::{ExtensionSpec, Model};

/// A remainder this many times the sensor noise, and not white, is `unexplained`.
pub const UNEXPLAINED_RATIO: f64 = 1.5;

/// Of candidates whose held-out RMSE is within this fraction of the best one's, the
/// one with the fewest parameters is named: the data cannot tell them apart, and the
/// simpler form says more.
pub const PARSIMONY: f64 = 0.03;

/// How the finder judges.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiagnoseOptions {
    /// Smallest relative cut of the judged RMSE that makes an effect significant.
    pub min_gain: f64,
    /// Block length of the cross-validation, s.
    pub block_s: f64,
    /// Shortest recording that can be diagnosed, s.
    pub min_duration_s: f64,
    /// Chunk length of the located time windows, s.
    pub window_s: f64,
    /// At most this many effects are named.
    pub max_effects: usize,
    /// Whether the recording is a closed loop's (a run's recording carries its
    /// reference `r`): the command is then the controller's answer to the stage, so
    /// it winds past a rail that it cannot move the stage beyond (the rails are
    /// searched over the whole commanded span, not only its outer 30 %), and the
    /// sensor noise is estimated from the augmented model's residual as well (a loop
    /// that rings on a stage the model lacks a part of leaves that ring in the model's
    /// own residual).
    pub closed_loop: bool,
}

impl Default for DiagnoseOptions {
    /// 10 % cut, 50 ms blocks, at least 2 s, windows in 0.25 s chunks, at most 3 effects.
    fn default() -> Self {
        Self {
            min_gain: 0.10,
            block_s: 0.05,
            min_duration_s: 2.0,
            window_s: 0.25,
            max_effects: 3,
            closed_loop: false,
        }
    }
}

/// Why a recording cannot be diagnosed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum DiagnoseError {
    /// Input and output differ in length.
    #[error("the recording's input has {u} samples and its output {y} (allowed: the same number)")]
    Lengths {
        /// Input samples.
        u: usize,
        /// Output samples.
        y: usize,
    },
    /// Too short to judge on held-out blocks.
    #[error(
        "the recording has {samples} samples, {seconds:.3} s: too short to say anything (allowed: at least {min_s} s, and at least 2 blocks of {block_s} s to fit on one and judge on the other)"
    )]
    TooShort {
        /// Samples.
        samples: usize,
        /// Duration, s.
        seconds: f64,
        /// The shortest allowed, s.
        min_s: f64,
        /// Block length, s.
        block_s: f64,
    },
    /// The output does not move: nothing to compare.
    #[error("the recording's output is flat (peak-to-peak {range}): there is nothing to explain")]
    FlatOutput {
        /// Peak-to-peak of the output.
        range: f64,
    },
    /// The model cannot run on this input.
    #[error("simulating the model: {0}")]
    Model(String),
}

/// One named effect, fitted (or the `unexplained` remainder).
#[derive(Debug, Clone, PartialEq)]
pub struct Finding {
    /// The candidate's name, e.g. `creep`, or `unexplained`.
    pub effect: &'static str,
    /// Plain words, with numbers.
    pub explanation: String,
    /// Where the residual it explains is largest, s.
    pub time_windows_s: Vec<(f64, f64)>,
    /// The frequency band it acts in, Hz, for frequency effects.
    pub band_hz: Option<(f64, f64)>,
    /// Its fitted parameters, by name.
    pub parameters: Vec<(&'static str, f64)>,
    /// The model extension that adds it (`None` for `unexplained`).
    pub extension: Option<ExtensionSpec>,
    /// Judged RMSE before adding it, output unit.
    pub rmse_before: f64,
    /// Judged RMSE after, output unit.
    pub rmse_after: f64,
    /// The standard error of each fitted parameter (a delete-a-group jackknife over
    /// the fitting blocks), by name; empty for `unexplained`.
    pub uncertainty: Vec<(&'static str, f64)>,
}

/// A candidate that was fitted but not named, with the reason.
#[derive(Debug, Clone, PartialEq)]
pub struct Rejected {
    /// The candidate's name.
    pub effect: &'static str,
    /// Why it is not named.
    pub reason: RejectReason,
    /// Its fitted parameters, by name.
    pub parameters: Vec<(&'static str, f64)>,
    /// Judged RMSE before it was tried, output unit.
    pub rmse_before: f64,
    /// Judged RMSE it would have given, output unit.
    pub rmse_after: f64,
}

impl Rejected {
    /// The rejection in plain words.
    pub fn explanation(&self) -> String {
        format!("`{}` is not named: {}", self.effect, self.reason)
    }
}

/// The finder's answer.
#[derive(Debug, Clone, PartialEq)]
pub struct Diagnosis {
    /// Whether anything significant is missing.
    pub mismatch: bool,
    /// Judged RMSE of the model as given.
    pub rmse_before: f64,
    /// Judged RMSE with every finding added.
    pub rmse_after: f64,
    /// The sensor noise estimated from the residual, output unit.
    pub noise_rms: f64,
    /// The findings, most important first.
    pub findings: Vec<Finding>,
    /// Candidates that would have cut the held-out RMSE but are not named: a
    /// parameter outside what a real stage can do or at the edge of its search, or
    /// dropped by the backward elimination.
    pub rejected: Vec<Rejected>,
    /// The model with the findings added.
    pub model: Model,
    /// The residual tests of the model as given.
    pub residual_before: ResidualTests,
    /// The residual tests of the augmented model.
    pub residual_after: ResidualTests,
}

/// The sensor noise, from the residual's second difference: white noise of σ gives
/// a second difference of σ√6, a smooth residual hardly any. The median absolute
/// value (÷ 0.6745 for a Gaussian) keeps a transient, e.g. a start from rest that
/// rings, from passing for noise.
fn noise_rms(e: &[f64]) -> f64 {
    if e.len() < 3 {
        return 0.0;
    }
    let mut d: Vec<f64> = e
        .windows(3)
        .map(|w| (w[2] - 2.0 * w[1] + w[0]).abs())
        .collect();
    let mid = d.len() / 2;
    let (_, median, _) = d.select_nth_unstable_by(mid, f64::total_cmp);
    *median / 0.6745 / 6f64.sqrt()
}

/// The `unexplained` finding for a structured remainder, if there is one.
fn unexplained(
    t: &ResidualTests,
    everywhere: Vec<(f64, f64)>,
    rmse_now: f64,
    noise: f64,
    unit: &str,
) -> Option<Finding> {
    let structured = !t.whiteness.passed || !t.excess_bands_hz.is_empty();
    if !(structured && rmse_now > UNEXPLAINED_RATIO * noise) {
        return None;
    }
    // The loudest band over the floor, and the part of the motion where it is worst.
    let band = t
        .bands
        .iter()
        .filter(|b| b.ratio_to_noise > residual::EXCESS_RATIO)
        .max_by(|a, b| a.ratio_to_noise.total_cmp(&b.ratio_to_noise))
        .map(|b| b.band_hz);
    let worst = t
        .motion
        .iter()
        .filter(|m| m.fraction > 0.01)
        .max_by(|a, b| a.rmse.total_cmp(&b.rmse))
        .filter(|m| m.rmse > 1.5 * t.rmse);
    let mut where_ = Vec::new();
    if let Some(w) = t.hot_windows_s.first() {
        where_.push(format!(
            "largest in {} window(s), the first {:.2}-{:.2} s",
            t.hot_windows_s.len(),
            w.0,
            w.1
        ));
    }
    if let Some((a, b)) = band {
        where_.push(format!("strongest at {a:.1}-{b:.1} Hz"));
    }
    if !t.excess_bands_hz.is_empty() {
        let bands: Vec<String> = t
            .excess_bands_hz
            .iter()
            .map(|(a, b)| format!("{a:.1}-{b:.1} Hz"))
            .collect();
        where_.push(format!(
            "over {} × the noise floor in {}",
            residual::EXCESS_RATIO,
            bands.join(", ")
        ));
    }
    if let Some(m) = worst {
        where_.push(format!(
            "worst during {} ({:.4} {unit} RMS there)",
            match m.phase {
                "reversal" => "direction reversals",
                "hold" => "holds",
                "fast" => "fast moves",
                _ => "the rest of the motion",
            },
            m.rmse
        ));
    }
    let mut explanation = format!(
        "a structured residual of {rmse_now:.4} {unit} RMS remains ({:.1} × the sensor noise of {noise:.4} {unit}) that none of the candidate effects explains",
        rmse_now / noise.max(f64::MIN_POSITIVE)
    );
    if !where_.is_empty() {
        explanation.push_str(": ");
        explanation.push_str(&where_.join("; "));
    }
    Some(Finding {
        effect: "unexplained",
        explanation,
        // A remainder with no hot window is spread over the recording: say where it
        // is largest all the same.
        time_windows_s: if t.hot_windows_s.is_empty() {
            everywhere
        } else {
            t.hot_windows_s.clone()
        },
        band_hz: band,
        parameters: vec![
            ("rmse_um", rmse_now),
            ("noise_rms_um", noise),
            ("whiteness_max_abs", t.whiteness.max_abs),
        ],
        extension: None,
        rmse_before: rmse_now,
        rmse_after: rmse_now,
        uncertainty: Vec::new(),
    })
}

/// The band where adding a finding removed the most residual power, for frequency
/// effects whose fit does not give one (the octave bands of [`residual`]).
fn band_of_change(before: &ResidualTests, after: &ResidualTests) -> Option<(f64, f64)> {
    before
        .bands
        .iter()
        .zip(&after.bands)
        .map(|(b, a)| (b.residual_psd - a.residual_psd, b.band_hz))
        .filter(|(d, _)| *d > 0.0)
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, band)| band)
}

/// Diagnoses `model` against the recording (`u`, `y`) sampled every `ts_s`;
/// `progress` is told the fraction done.
pub fn diagnose(
    model: &Model,
    ts_s: f64,
    u: &[f64],
    y: &[f64],
    options: DiagnoseOptions,
    progress: &mut dyn FnMut(f64),
) -> Result<Diagnosis, DiagnoseError> {
    diagnose_with_inputs(model, ts_s, u, y, &[], options, progress)
}

/// Checks the recording's shape; returns the block and chunk lengths in samples.
fn check_recording(
    ts_s: f64,
    u: &[f64],
    y: &[f64],
    others: &[&[f64]],
    options: &DiagnoseOptions,
) -> Result<(usize, usize), DiagnoseError> {
    if let Some(o) = std::iter::once(u)
        .chain(others.iter().copied())
        .find(|o| o.len() != y.len())
    {
        return Err(DiagnoseError::Lengths {
            u: o.len(),
            y: y.len(),
        });
    }
    let n = y.len();
    let block = ((options.block_s / ts_s).round() as usize).max(1);
    if n < 2 * block || (n as f64) * ts_s < options.min_duration_s {
        return Err(DiagnoseError::TooShort {
            samples: n,
            seconds: n as f64 * ts_s,
            min_s: options.min_duration_s,
            block_s: options.block_s,
        });
    }
    let (lo, hi) = y
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let range = hi - lo;
    if range.is_nan() || range <= 0.0 {
        return Err(DiagnoseError::FlatOutput { range });
    }
    // Chunks of the located windows (a quarter of them make a test's hot windows).
    Ok((block, ((options.window_s / ts_s).round() as usize).max(1)))
}

/// The greedy selection: each round fits every remaining candidate on top of the
/// effects kept so far and keeps the best one that passes its checks and cuts the
/// held-out RMSE by `min_gain`. Significant fits that fail their checks are returned
/// as rejected.
fn select(
    model: &Model,
    data: &Data,
    noise: f64,
    rmse_before: f64,
    options: &DiagnoseOptions,
    progress: &mut dyn FnMut(f64),
) -> (Vec<Fitted>, Vec<Rejected>) {
    let (mut kept, mut rejected) = (Vec::<Fitted>::new(), Vec::<Rejected>::new());
    let mut current = model.clone();
    let mut rmse_now = rmse_before;
    let mut remaining: Vec<Candidate> = Candidate::ALL.to_vec();
    let steps = (options.max_effects * Candidate::ALL.len()).max(1) as f64;
    let mut done = 0.0;
    // Stop at the sensor's noise: nothing more can be told apart from it.
    while kept.len() < options.max_effects && !remaining.is_empty() && rmse_now > 1.2 * noise {
        let significant = |r: f64| r < rmse_now * (1.0 - options.min_gain);
        // Every remaining candidate fitted on top of what is kept, on all cores.
        let Some(base) = data.simulate(&current) else {
            break;
        };
        let tried = crate::par::par_map(&remaining, |&c| {
            let f = candidates::fit_with_base(c, &current, data, &base)?;
            let (_, judged) = data.judged(&current, &f.extension)?;
            Some((f, judged))
        });
        done += remaining.len() as f64;
        progress((0.8 * done / steps).min(0.8));
        let mut eligible: Vec<(Fitted, f64)> = Vec::new();
        for (f, judged) in tried.into_iter().flatten() {
            if let Some(reason) = verdict(&f.checks) {
                let c = f.candidate;
                if significant(judged) && !rejected.iter().any(|r| r.effect == c.name()) {
                    rejected.push(Rejected {
                        effect: c.name(),
                        reason,
                        parameters: f.parameters.clone(),
                        rmse_before: rmse_now,
                        rmse_after: judged,
                    });
                }
                continue;
            }
            eligible.push((f, judged));
        }
        // The simplest of the forms within PARSIMONY of the best held-out RMSE.
        let lowest = eligible.iter().map(|e| e.1).fold(f64::INFINITY, f64::min);
        let best = eligible
            .into_iter()
            .filter(|e| e.1 <= lowest * (1.0 + PARSIMONY))
            .min_by(|a, b| {
                (a.0.candidate.complexity(), a.1)
                    .partial_cmp(&(b.0.candidate.complexity(), b.1))
                    .unwrap_or(std::cmp::Ordering::Equal)
            });
        let Some((f, after)) = best.filter(|b| significant(b.1)) else {
            break;
        };
        let Some(next) = extended(&current, &f.extension) else {
            break;
        };
        if !f.candidate.repeats() {
            remaining.retain(|c| *c != f.candidate);
        }
        current = next;
        rmse_now = after;
        kept.push(f);
    }
    (kept, rejected)
}

/// What the report of the kept effects starts from.
struct Start<'a> {
    e0: Vec<f64>,
    rmse: f64,
    tests: ResidualTests,
    noise: f64,
    block: usize,
    chunk: usize,
    unit: &'a str,
}

/// The findings of `kept`, added one after the other in this order, each with its
/// cut, its windows, its band and its parameters' uncertainty; and the augmented
/// model with its residual and tests.
fn findings_of(
    model: &Model,
    kept: &[Fitted],
    data: &Data,
    start: &Start,
) -> Option<(Vec<Finding>, Model, f64, ResidualTests)> {
    let mut current = model.clone();
    let (mut e_now, mut rmse_now, mut tests_now) =
        (start.e0.clone(), start.rmse, start.tests.clone());
    let mut findings = Vec::new();
    for (i, f) in kept.iter().enumerate() {
        let others = refine::assemble(model, kept, Some(i))?;
        let uncertainty = refine::spread(f, &others, data, start.block);
        let next = extended(&current, &f.extension)?;
        let e_next = data.residual(&next)?;
        let after = data.rmse(&e_next, true);
        let tests_next = residual_tests(&e_next, data.u, data.ts_s, start.noise, start.chunk);
        let band_hz = match f.candidate {
            Candidate::TimeDelay => band_of_change(&tests_now, &tests_next),
            _ => f.band_hz,
        };
        // Where the part of the residual it explains is largest.
        let explained: Vec<f64> = e_now.iter().zip(&e_next).map(|(a, b)| a - b).collect();
        findings.push(Finding {
            effect: f.candidate.name(),
            explanation: explain::explain(
                &f.extension,
                &f.parameters,
                &uncertainty,
                rmse_now,
                after,
                start.unit,
            ),
            time_windows_s: residual::largest_windows(&explained, data.ts_s, start.chunk),
            band_hz,
            parameters: f.parameters.clone(),
            extension: Some(f.extension.clone()),
            rmse_before: rmse_now,
            rmse_after: after,
            uncertainty,
        });
        current = next;
        rmse_now = after;
        tests_now = tests_next;
        e_now = e_next;
    }
    Some((findings, current, rmse_now, tests_now))
}

/// Diagnoses `model` against the recording (`u`, `y`, and the other actuators'
/// commands `others`, channel 1 first) sampled every `ts_s`: the greedy selection,
/// the joint refit of what it kept, backward elimination, then the report;
/// `progress` is told the fraction done.
pub fn diagnose_with_inputs(
    model: &Model,
    ts_s: f64,
    u: &[f64],
    y: &[f64],
    others: &[&[f64]],
    options: DiagnoseOptions,
    progress: &mut dyn FnMut(f64),
) -> Result<Diagnosis, DiagnoseError> {
    let (block, chunk) = check_recording(ts_s, u, y, others, &options)?;
    let unit = model.file().output.unit.clone();
    let mut data = Data::new(u, y, others, ts_s, block);
    data.closed_loop = options.closed_loop;
    // The model's own residual, its cross-coupling paths driven by the other inputs.
    let e0 = model
        .simulate_with_inputs(u, others)
        .map(|s| y.iter().zip(&s).map(|(a, b)| a - b).collect::<Vec<f64>>())
        .map_err(|e| DiagnoseError::Model(e.to_string()))?;
    let noise = noise_rms(&e0);
    let residual_before = residual_tests(&e0, u, ts_s, noise, chunk);
    let rmse_before = data.rmse(&e0, true);
    let (mut kept, mut rejected) = select(model, &data, noise, rmse_before, &options, progress);
    refine::refit_together(model, &mut kept, &data, 2);
    for (f, cut) in refine::eliminate(model, &mut kept, &data, options.min_gain) {
        rejected.push(Rejected {
            effect: f.candidate.name(),
            reason: RejectReason::NoLongerSignificant {
                cut_pct: 100.0 * cut,
                min_pct: 100.0 * options.min_gain,
            },
            parameters: f.parameters,
            rmse_before,
            rmse_after: f64::NAN,
        });
    }
    // Most important first: the largest cut when it is the last one added.
    let cuts = refine::leave_one_out(model, &kept, &data);
    let mut order: Vec<usize> = (0..kept.len()).collect();
    order.sort_by(|&a, &b| cuts[b].total_cmp(&cuts[a]));
    let kept: Vec<Fitted> = order.into_iter().map(|i| kept[i].clone()).collect();
    progress(0.9);
    let start = Start {
        e0,
        rmse: rmse_before,
        tests: residual_before.clone(),
        noise,
        block,
        chunk,
        unit: &unit,
    };
    let (mut findings, current, rmse_now, tests_now) = findings_of(model, &kept, &data, &start)
        .ok_or_else(|| {
            DiagnoseError::Model("the augmented model does not run on the recording".to_owned())
        })?;
    let e_now = data.residual(&current);
    let spread_over = e_now
        .as_ref()
        .map(|e| residual::largest_windows(e, ts_s, chunk))
        .unwrap_or_default();
    let noise = match (&e_now, options.closed_loop) {
        (Some(e), true) => noise.min(noise_rms(e)),
        _ => noise,
    };
    if let Some(u) = unexplained(&tests_now, spread_over, rmse_now, noise, &unit) {
        findings.push(u);
    }
    progress(1.0);
    Ok(Diagnosis {
        mismatch: !findings.is_empty(),
        rmse_before,
        rmse_after: rmse_now,
        noise_rms: noise,
        findings,
        rejected,
        model: current,
        residual_before,
        residual_after: tests_now,
    })
}
