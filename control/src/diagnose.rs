//! The mismatch finder: given a model and a recording (u, y), where do simulation
//! and measurement differ, which left-out physics explains it, and how much better
//! the model gets with it, judged on samples the fit did not see.
//!
//! The recording is cut into blocks of one second; even blocks fit, odd blocks judge
//! (cross-validation within the recording; the simulation always runs over the whole
//! record, so the stage's state is continuous). A candidate effect is kept when it
//! cuts the judged RMSE by at least [`DiagnoseOptions::min_gain`] and the residual is
//! not already at the sensor's noise. Candidates are tried greedily: the best one is
//! added to the model and the others are tried again on top of it.
//!
//! Candidates so far: `time_delay`, `gain_error`, `sensor_drift`, `creep`,
//! `unmodeled_resonance`. Each fit is a small search over the effect's nonlinear
//! parameters with its gain, where the effect is linear in one, by least squares.

use thiserror::Error;

use crate::model::{ExtensionSpec, Model, ModelFile};

/// How the finder judges.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiagnoseOptions {
    /// Smallest relative cut of the judged RMSE that makes an effect significant.
    pub min_gain: f64,
    /// Block length of the cross-validation, s.
    pub block_s: f64,
    /// At most this many effects are named.
    pub max_effects: usize,
}

impl Default for DiagnoseOptions {
    /// 10 % cut, 1 s blocks, at most 3 effects.
    fn default() -> Self {
        Self {
            min_gain: 0.10,
            block_s: 1.0,
            max_effects: 3,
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
        "the recording has {samples} samples, {seconds:.3} s (allowed: at least 2 blocks of {block_s} s to fit on one and judge on the other)"
    )]
    TooShort {
        /// Samples.
        samples: usize,
        /// Duration, s.
        seconds: f64,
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

/// One named effect, fitted.
#[derive(Debug, Clone, PartialEq)]
pub struct Finding {
    /// The candidate's name, e.g. `creep`.
    pub effect: &'static str,
    /// Plain words, with numbers.
    pub explanation: String,
    /// Where the residual it explains is largest, s.
    pub time_windows_s: Vec<(f64, f64)>,
    /// The frequency band it acts in, Hz, for frequency effects.
    pub band_hz: Option<(f64, f64)>,
    /// Its fitted parameters, by name.
    pub parameters: Vec<(&'static str, f64)>,
    /// The model extension that adds it.
    pub extension: ExtensionSpec,
    /// Judged RMSE before adding it, output unit.
    pub rmse_before: f64,
    /// Judged RMSE after, output unit.
    pub rmse_after: f64,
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
    /// The model with the findings added.
    pub model: Model,
}

/// The judging blocks of a recording: a mask of the samples that judge.
struct Folds {
    judge: Vec<bool>,
}

impl Folds {
    fn new(n: usize, block: usize) -> Self {
        Self {
            judge: (0..n).map(|k| (k / block) % 2 == 1).collect(),
        }
    }

    fn rmse(&self, e: &[f64], judged: bool) -> f64 {
        let (mut s, mut n) = (0.0, 0usize);
        for (x, &j) in e.iter().zip(&self.judge) {
            if j == judged {
                s += x * x;
                n += 1;
            }
        }
        if n == 0 {
            f64::NAN
        } else {
            (s / n as f64).sqrt()
        }
    }
}

fn residual(model: &Model, u: &[f64], y: &[f64]) -> Result<Vec<f64>, DiagnoseError> {
    let sim = model
        .simulate(u)
        .map_err(|e| DiagnoseError::Model(e.to_string()))?;
    Ok(y.iter().zip(&sim).map(|(a, b)| a - b).collect())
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

/// Least-squares gain of `basis` for `target` over the fitting samples.
fn ls_gain(target: &[f64], basis: &[f64], folds: &Folds) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for ((t, b), &j) in target.iter().zip(basis).zip(&folds.judge) {
        if !j {
            num += t * b;
            den += b * b;
        }
    }
    if den > 0.0 { num / den } else { 0.0 }
}

/// A model file with `extension` added, or with its input delay raised by `extra`.
fn extended(model: &Model, extension: &ExtensionSpec) -> Option<Model> {
    if let ExtensionSpec::InputDelay { samples } = extension {
        let mut file: ModelFile = model.file().clone();
        let mut found = false;
        for e in &mut file.extensions {
            if let ExtensionSpec::InputDelay { samples: s } = e {
                *s += samples;
                found = true;
            }
        }
        if !found {
            file.extensions.push(extension.clone());
        }
        return Model::new(file).ok();
    }
    model.with_extra(std::slice::from_ref(extension)).ok()
}

/// A fitted candidate: its extension and parameters.
struct Fitted {
    effect: &'static str,
    extension: ExtensionSpec,
    parameters: Vec<(&'static str, f64)>,
    band_hz: Option<(f64, f64)>,
}

/// The judged RMSE of `model` + `extension`.
fn judged(
    model: &Model,
    ext: &ExtensionSpec,
    u: &[f64],
    y: &[f64],
    folds: &Folds,
) -> Option<(f64, f64)> {
    let m = extended(model, ext)?;
    let e = residual(&m, u, y).ok()?;
    Some((folds.rmse(&e, false), folds.rmse(&e, true)))
}

/// The response an effect of unit gain adds: simulation with it minus without.
fn basis(model: &Model, ext: &ExtensionSpec, u: &[f64], base: &[f64]) -> Option<Vec<f64>> {
    let m = extended(model, ext)?;
    let s = m.simulate(u).ok()?;
    Some(s.iter().zip(base).map(|(a, b)| a - b).collect())
}

fn fit_candidate(
    effect: &'static str,
    model: &Model,
    u: &[f64],
    y: &[f64],
    ts_s: f64,
    folds: &Folds,
) -> Option<Fitted> {
    let base = model.simulate(u).ok()?;
    let e: Vec<f64> = y.iter().zip(&base).map(|(a, b)| a - b).collect();
    let fit_rmse = |ext: &ExtensionSpec| judged(model, ext, u, y, folds).map(|(f, _)| f);
    match effect {
        "time_delay" => {
            let best = (1..=20usize)
                .filter_map(|d| {
                    let ext = ExtensionSpec::InputDelay { samples: d };
                    fit_rmse(&ext).map(|r| (r, d))
                })
                .min_by(|a, b| a.0.total_cmp(&b.0))?;
            Some(Fitted {
                effect,
                extension: ExtensionSpec::InputDelay { samples: best.1 },
                parameters: vec![
                    ("samples", best.1 as f64),
                    ("seconds", best.1 as f64 * ts_s),
                ],
                band_hz: None,
            })
        }
        "gain_error" => {
            // The factor on the linear part's output, by golden-section search of the
            // fitting samples' RMSE over 0.7-1.4.
            let cost =
                |f: f64| fit_rmse(&ExtensionSpec::GainError { factor: f }).unwrap_or(f64::INFINITY);
            let factor = golden(cost, 0.7, 1.4, 40);
            (factor > 0.0 && factor.is_finite()).then(|| Fitted {
                effect,
                extension: ExtensionSpec::GainError { factor },
                parameters: vec![("factor", factor)],
                band_hz: None,
            })
        }
        "sensor_drift" => {
            // e ≈ a + b t on the fitting samples.
            let (mut s1, mut st, mut stt, mut se, mut ste) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for (k, (&x, &j)) in e.iter().zip(&folds.judge).enumerate() {
                if !j {
                    let t = k as f64 * ts_s;
                    s1 += 1.0;
                    st += t;
                    stt += t * t;
                    se += x;
                    ste += x * t;
                }
            }
            let det = s1 * stt - st * st;
            if det.abs() < 1e-300 {
                return None;
            }
            let b = (s1 * ste - st * se) / det;
            let a = (se - b * st) / s1;
            Some(Fitted {
                effect,
                extension: ExtensionSpec::SensorDrift {
                    um_per_s: b,
                    initial_um: a,
                },
                parameters: vec![("um_per_s", b), ("initial_um", a)],
                band_hz: None,
            })
        }
        "creep" => {
            // The gain is linear: least squares for each time constant; the time
            // constant on a log grid over 0.1-100 s, then refined by golden section.
            let fit_tau = |tau_s: f64| -> Option<(f64, f64)> {
                let unit = ExtensionSpec::Creep { tau_s, gain: 1.0 };
                let c = basis(model, &unit, u, &base)?;
                let gain = ls_gain(&e, &c, folds);
                let r: f64 = e
                    .iter()
                    .zip(&c)
                    .zip(&folds.judge)
                    .filter(|(_, j)| !**j)
                    .map(|((x, c), _)| (x - gain * c).powi(2))
                    .sum();
                Some((r, gain))
            };
            let step = 1000f64.powf(1.0 / 12.0);
            let grid_best = (0..=12)
                .map(|i| 0.1 * step.powi(i))
                .filter_map(|tau| fit_tau(tau).map(|(r, _)| (r, tau)))
                .min_by(|a, b| a.0.total_cmp(&b.0))?
                .1;
            let lo = (grid_best / step).max(0.1).ln();
            let hi = (grid_best * step).min(100.0).ln();
            let tau_s = golden(
                |l| fit_tau(l.exp()).map_or(f64::INFINITY, |(r, _)| r),
                lo,
                hi,
                25,
            )
            .exp();
            let (_, gain) = fit_tau(tau_s)?;
            Some(Fitted {
                effect,
                extension: ExtensionSpec::Creep { tau_s, gain },
                parameters: vec![("tau_s", tau_s), ("gain", gain)],
                band_hz: None,
            })
        }
        "unmodeled_resonance" => {
            let fs = 1.0 / ts_s;
            let mut best: Option<(f64, f64, f64, f64)> = None;
            // Frequencies log-spaced from 20 Hz to 0.45 fs, three dampings.
            for i in 0..=40 {
                let freq_hz = 20.0 * (0.45 * fs / 20.0).powf(i as f64 / 40.0);
                for zeta in [0.01, 0.03, 0.1] {
                    let unit = ExtensionSpec::UnmodeledResonance {
                        freq_hz,
                        zeta,
                        gain: 1.0,
                    };
                    let Some(c) = basis(model, &unit, u, &base) else {
                        continue;
                    };
                    let gain = ls_gain(&e, &c, folds);
                    let r: f64 = e
                        .iter()
                        .zip(&c)
                        .zip(&folds.judge)
                        .filter(|(_, j)| !**j)
                        .map(|((x, c), _)| (x - gain * c).powi(2))
                        .sum();
                    if best.is_none_or(|b| r < b.0) {
                        best = Some((r, freq_hz, zeta, gain));
                    }
                }
            }
            let (_, freq_hz, zeta, gain) = best?;
            Some(Fitted {
                effect,
                extension: ExtensionSpec::UnmodeledResonance {
                    freq_hz,
                    zeta,
                    gain,
                },
                parameters: vec![("freq_hz", freq_hz), ("zeta", zeta), ("gain", gain)],
                band_hz: Some((freq_hz * (1.0 - 2.0 * zeta), freq_hz * (1.0 + 2.0 * zeta))),
            })
        }
        _ => None,
    }
}

/// The minimiser of a unimodal `f` on `[a, b]` after `iterations` golden-section steps.
fn golden(f: impl Fn(f64) -> f64, mut a: f64, mut b: f64, iterations: usize) -> f64 {
    let r = (5f64.sqrt() - 1.0) / 2.0;
    let (mut c, mut d) = (b - r * (b - a), a + r * (b - a));
    let (mut fc, mut fd) = (f(c), f(d));
    for _ in 0..iterations {
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - r * (b - a);
            fc = f(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + r * (b - a);
            fd = f(d);
        }
    }
    0.5 * (a + b)
}

/// The candidates, by their names in the model-file documentation.
pub const CANDIDATES: [&str; 5] = [
    "time_delay",
    "gain_error",
    "sensor_drift",
    "creep",
    "unmodeled_resonance",
];

/// Windows (s) where the moving RMS of `e` over `block` samples exceeds twice its median.
fn hot_windows(e: &[f64], ts_s: f64, block: usize) -> Vec<(f64, f64)> {
    let block = block.max(1);
    let rms: Vec<f64> = e
        .chunks(block)
        .map(|c| (c.iter().map(|x| x * x).sum::<f64>() / c.len() as f64).sqrt())
        .collect();
    let mut sorted = rms.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    let mut out: Vec<(f64, f64)> = Vec::new();
    for (i, r) in rms.iter().enumerate() {
        if *r > 2.0 * median {
            let (a, b) = (i * block, ((i + 1) * block).min(e.len()));
            let (t0, t1) = (a as f64 * ts_s, b as f64 * ts_s);
            match out.last_mut() {
                Some(last) if (last.1 - t0).abs() < 1e-12 => last.1 = t1,
                _ => out.push((t0, t1)),
            }
        }
    }
    out
}

fn explain(f: &Fitted, before: f64, after: f64, unit: &str) -> String {
    let cut = 100.0 * (1.0 - after / before);
    let what = match f.extension {
        ExtensionSpec::InputDelay { samples } => format!(
            "the stage responds {samples} sample(s) later than the model ({:.3} ms more delay)",
            f.parameters.get(1).map_or(0.0, |p| p.1 * 1e3)
        ),
        ExtensionSpec::GainError { factor } => format!(
            "the output is {:.2} % {} than the model's (a static gain of {factor:.4}: load, sensor or stroke calibration)",
            (factor - 1.0).abs() * 100.0,
            if factor > 1.0 { "larger" } else { "smaller" }
        ),
        ExtensionSpec::SensorDrift {
            um_per_s,
            initial_um,
        } => format!(
            "the sensor's offset drifts by {um_per_s:.4} {unit}/s (from {initial_um:.4} {unit} at the start)"
        ),
        ExtensionSpec::Creep { tau_s, gain } => format!(
            "after each change of level the output keeps creeping, with a time constant of {tau_s:.2} s and {:.2} % of the hysteresis output",
            gain * 100.0
        ),
        ExtensionSpec::UnmodeledResonance {
            freq_hz,
            zeta,
            gain,
        } => format!(
            "a lightly damped mode the model lacks, at {freq_hz:.1} Hz (damping {zeta:.3}, gain {gain:.4})"
        ),
        _ => String::new(),
    };
    format!(
        "{what}; adding it cuts the held-out RMSE from {before:.4} to {after:.4} {unit} ({cut:.0} %)"
    )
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
    if u.len() != y.len() {
        return Err(DiagnoseError::Lengths {
            u: u.len(),
            y: y.len(),
        });
    }
    let n = y.len();
    let block = ((options.block_s / ts_s).round() as usize).max(1);
    if n < 2 * block {
        return Err(DiagnoseError::TooShort {
            samples: n,
            seconds: n as f64 * ts_s,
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
    let unit = model.file().output.unit.clone();
    let folds = Folds::new(n, block);
    let mut current = model.clone();
    let e0 = residual(&current, u, y)?;
    let noise = noise_rms(&e0);
    let rmse_before = folds.rmse(&e0, true);
    let mut rmse_now = rmse_before;
    let mut findings = Vec::new();
    let mut remaining: Vec<&'static str> = CANDIDATES.to_vec();
    let steps = (options.max_effects * CANDIDATES.len()).max(1) as f64;
    let mut done = 0.0;
    while findings.len() < options.max_effects && !remaining.is_empty() {
        // Already at the sensor's noise: nothing more can be told apart from it.
        if rmse_now <= 1.2 * noise {
            break;
        }
        let mut best: Option<(Fitted, f64)> = None;
        for &c in &remaining {
            if let Some(f) = fit_candidate(c, &current, u, y, ts_s, &folds)
                && let Some((_, judged_rmse)) = judged(&current, &f.extension, u, y, &folds)
                && best.as_ref().is_none_or(|b| judged_rmse < b.1)
            {
                best = Some((f, judged_rmse));
            }
            done += 1.0;
            progress((done / steps).min(1.0));
        }
        let Some((f, after)) = best else { break };
        let significant = after < rmse_now * (1.0 - options.min_gain);
        if !significant {
            break;
        }
        let Some(next) = extended(&current, &f.extension) else {
            break;
        };
        let e = residual(&current, u, y)?;
        let windows = hot_windows(&e, ts_s, block / 4);
        findings.push(Finding {
            effect: f.effect,
            explanation: explain(&f, rmse_now, after, &unit),
            time_windows_s: windows,
            band_hz: f.band_hz,
            parameters: f.parameters.clone(),
            extension: f.extension.clone(),
            rmse_before: rmse_now,
            rmse_after: after,
        });
        remaining.retain(|c| *c != f.effect);
        current = next;
        rmse_now = after;
    }
    progress(1.0);
    Ok(Diagnosis {
        mismatch: !findings.is_empty(),
        rmse_before,
        rmse_after: rmse_now,
        noise_rms: noise,
        findings,
        model: current,
    })
}
