//! Gain tuning on a model: a controller's gains (000's `N_p`, `N_c`, `R_0/Q_0`, `K_i`;
//! 001's `K_p`, `K_i`) searched on closed-loop simulations of the whole model (its
//! hysteresis and every extension) over given references, subject to gain and phase
//! margins on the model's linear chain.
//!
//! The search is a grid around the controller's own gains, then a pattern search
//! from the three best grid points (each gain times and divided by a factor that
//! shrinks from 4 to 1.1, each horizon ±1). Every candidate is a full closed-loop
//! run per reference, independent of the others, so each batch runs on all cores.
//! The controller's own gains are the first candidate: when they meet the margins,
//! the result is never worse than them on the model.
//!
//! ```
//! use control::controller_config::ControllerConfig;
//! use control::model::Model;
//! use control::tune::{TuneOptions, TuneReference, Tuner};
//!
//! let model = Model::from_json(r#"{"format": "piezolab.model/1", "sample_rate_hz": 5000.0,
//!   "input": {"unit": "V", "min": -10.0, "max": 10.0}, "output": {"unit": "V"},
//!   "dynamics": {"kind": "discrete_state_space", "a": [[0.9]], "b": [0.1], "c": [1.0], "d": 0.0}}"#)
//! .unwrap();
//! let base = ControllerConfig::from_json(r#"{"format": "piezolab.controller/1",
//!   "controller": {"kind": "pi", "kp": 0.1, "ki": 50.0}}"#).unwrap();
//! let r: Vec<f64> = (0..1000).map(|k| (k as f64 * 2e-3).sin()).collect();
//! let tuner = Tuner::new(&model, &base, vec![TuneReference::new(r, 100)], TuneOptions::default()).unwrap();
//! let report = tuner.run(&mut |_| {});
//! let best = report.best.unwrap();
//! assert!(best.cost <= report.base.cost);
//! ```

mod margins;
mod space;

pub use margins::{LoopError, loop_margins, mpc_loop_is_stable};
pub use space::Gains;

use thiserror::Error;

use crate::controller_config::{BuildError, ConfigError, ControllerConfig, ControllerFile};
use crate::linear::Margins;
use crate::model::{ExtensionSpec, Model, ModelError};
use crate::par::par_map;
use crate::scenario::{InputRange, ScenarioError, Tracking, run_closed_loop};
use crate::stage::SimulatedStage;

/// The smallest relative improvement the pattern search moves for: along a gain the
/// cost hardly depends on, a walk for rounding-level gains would end at its bound.
const MIN_GAIN: f64 = 1e-3;

/// What the tuner minimises over the references (their mean).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Metric {
    /// 000 eq 30, the papers' RMSE.
    #[default]
    Rmse,
    /// 000 eq 31, the largest error.
    Maxe,
}

impl Metric {
    fn of(self, t: &Tracking) -> f64 {
        match self {
            Self::Rmse => t.rmse,
            Self::Maxe => t.maxe,
        }
    }
}

/// The search's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TuneOptions {
    /// The figure minimised.
    pub metric: Metric,
    /// Smallest gain margin a candidate may have on the linear chain, dB.
    pub min_gm_db: f64,
    /// Smallest phase margin, degrees.
    pub min_pm_deg: f64,
    /// Pattern-search rounds per starting point, at most.
    pub max_rounds: usize,
    /// How many of the best candidates the report keeps.
    pub keep: usize,
    /// Whether the controller's own gains stay eligible below the margins (`retune`:
    /// the gains in use are kept unless a candidate within the margins does better).
    pub keep_own: bool,
    /// White noise added to the simulated sensor, output unit RMS (0: none): a
    /// candidate that amplifies the sensor's noise pays for it, as on the stage.
    pub sensor_noise_rms: f64,
    /// Whether the candidates' loops also take the model's safe input range as the
    /// rails of their anti-windup (`retune`; [`ControllerConfig::with_input_range_rails`]).
    pub input_range_rails: bool,
}

impl Default for TuneOptions {
    /// RMSE, GM ≥ 6 dB, PM ≥ 45°, 12 rounds, 10 kept, the own gains held to the
    /// margins, no sensor noise.
    fn default() -> Self {
        Self {
            metric: Metric::Rmse,
            min_gm_db: 6.0,
            min_pm_deg: 45.0,
            max_rounds: 12,
            keep: 10,
            keep_own: false,
            sensor_noise_rms: 0.0,
            input_range_rails: false,
        }
    }
}

/// One reference the candidates track, and how many of its first samples are
/// settling (left out of the metric, as the papers leave out the first period).
#[derive(Debug, Clone, PartialEq)]
pub struct TuneReference {
    samples: Vec<f64>,
    settle: usize,
}

impl TuneReference {
    /// `samples` at the model's rate; the first `settle` are left out of the metric.
    pub fn new(samples: Vec<f64>, settle: usize) -> Self {
        Self { samples, settle }
    }
}

/// Why a tuning problem was refused.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum TuneError {
    /// The open loop has no gains to tune.
    #[error(
        "field `controller.kind`: \"open_loop\" is not allowed (allowed: \"mpc\" or \"pi\"; the open loop has no gains to tune)"
    )]
    NoGains,
    /// No reference was given.
    #[error("option `reference`: none given (allowed: at least one)")]
    NoReferences,
    /// A reference is empty, not finite, or all settling.
    #[error("reference {index}: {reason}")]
    Reference {
        /// 0-based position among the references.
        index: usize,
        /// What is wrong with it.
        reason: String,
    },
    /// The model's input range cannot clamp the commands.
    #[error("in the model's `input`: {0}")]
    InputRange(#[from] ScenarioError),
    /// A search setting is out of range.
    #[error("option `{field}`: {value} is not allowed (allowed: {allowed})")]
    Option {
        /// Which option.
        field: &'static str,
        /// The value given.
        value: f64,
        /// The allowed range.
        allowed: &'static str,
    },
    /// The sensor noise cannot be added to the model (it has its own).
    #[error("option `sensor_noise_rms`: {0}")]
    SensorNoise(ModelError),
    /// The controller's own gains do not build on the model.
    #[error("the controller does not build on the model: {0}")]
    Base(#[from] BuildError),
}

/// Why a candidate is not eligible.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// Built, within the margins, simulated.
    Feasible,
    /// Its margins on the linear chain are below the options'.
    LowMargins,
    /// The controller's own gains, below the margins but eligible ([`TuneOptions::keep_own`]).
    InUse,
    /// Its closed loop on the linear chain has a pole on or outside the unit circle.
    Unstable,
    /// Its gains are refused by the controller file's validation.
    Invalid(ConfigError),
    /// It does not build on the model.
    NotBuilt(BuildError),
    /// Its margins could not be computed.
    NoMargins(LoopError),
}

/// One candidate's gains and how it did.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// The gains.
    pub gains: Gains,
    /// The mean metric over the references (`+∞` when not simulated or not finite).
    pub cost: f64,
    /// RMSE and MAXE per reference (empty when not simulated).
    pub tracking: Vec<Tracking>,
    /// Margins on the linear chain (`None` when not computed).
    pub margins: Option<Margins>,
    /// Whether it is eligible, and why not.
    pub verdict: Verdict,
}

impl Evaluation {
    /// Whether it is eligible and its cost finite.
    pub fn is_feasible(&self) -> bool {
        matches!(self.verdict, Verdict::Feasible | Verdict::InUse) && self.cost.is_finite()
    }
}

/// What a search found.
#[derive(Debug, Clone, PartialEq)]
pub struct TuneReport {
    /// The controller's own gains on the model (simulated even below the margins).
    pub base: Evaluation,
    /// The eligible candidate with the lowest cost, if any met the margins.
    pub best: Option<Evaluation>,
    /// The best eligible candidates, lowest cost first (at most `keep`).
    pub ranked: Vec<Evaluation>,
    /// Candidates evaluated.
    pub evaluated: usize,
}

/// A tuning problem: the model, the controller whose gains are searched, the
/// references and the options.
#[derive(Debug, Clone)]
pub struct Tuner<'a> {
    model: &'a Model,
    /// The stage the candidates are simulated on: the model, with the sensor noise.
    stage: Model,
    base: ControllerConfig,
    base_gains: Gains,
    references: Vec<TuneReference>,
    range: InputRange,
    options: TuneOptions,
}

impl<'a> Tuner<'a> {
    /// Checks the problem: a controller with gains that builds on `model`, at least
    /// one reference with samples after its settling, finite options.
    pub fn new(
        model: &'a Model,
        base: &ControllerConfig,
        references: Vec<TuneReference>,
        options: TuneOptions,
    ) -> Result<Self, TuneError> {
        let base_gains = Gains::of(&base.file().controller).ok_or(TuneError::NoGains)?;
        let base = if options.input_range_rails {
            base.with_input_range_rails()
        } else {
            base.clone()
        };
        base.build(model)?;
        if references.is_empty() {
            return Err(TuneError::NoReferences);
        }
        for (index, r) in references.iter().enumerate() {
            let reason = if r.samples.len() <= r.settle {
                Some(format!(
                    "{} samples with {} settling leave none to measure (allowed: more samples than settling)",
                    r.samples.len(),
                    r.settle
                ))
            } else {
                r.samples
                    .iter()
                    .position(|v| !v.is_finite())
                    .map(|i| format!("sample {i} is not finite"))
            };
            if let Some(reason) = reason {
                return Err(TuneError::Reference { index, reason });
            }
        }
        if !(options.sensor_noise_rms.is_finite() && options.sensor_noise_rms >= 0.0) {
            return Err(TuneError::Option {
                field: "sensor_noise_rms",
                value: options.sensor_noise_rms,
                allowed: "finite and >= 0",
            });
        }
        for (field, value) in [
            ("min_gm_db", options.min_gm_db),
            ("min_pm_deg", options.min_pm_deg),
        ] {
            if !value.is_finite() {
                return Err(TuneError::Option {
                    field,
                    value,
                    allowed: "any finite number",
                });
            }
        }
        let (lo, hi) = model.input_range();
        let stage = if options.sensor_noise_rms > 0.0 {
            let noise = ExtensionSpec::SensorNoise {
                rms: options.sensor_noise_rms,
                seed: 1,
            };
            model.with_extra(&[noise]).map_err(TuneError::SensorNoise)?
        } else {
            model.clone()
        };
        Ok(Self {
            model,
            stage,
            base,
            base_gains,
            references,
            range: InputRange::new(lo, hi)?,
            options,
        })
    }

    /// The controller file with `gains` in place of the base's.
    pub fn file_of(&self, gains: &Gains) -> ControllerFile {
        let file = self.base.file();
        ControllerFile {
            controller: gains.apply(&file.controller),
            ..file.clone()
        }
    }

    /// Builds, checks the margins of, and (if eligible, or `always`) simulates `gains`.
    pub fn evaluate(&self, gains: &Gains, always: bool) -> Evaluation {
        let mut e = Evaluation {
            gains: *gains,
            cost: f64::INFINITY,
            tracking: Vec::new(),
            margins: None,
            verdict: Verdict::Feasible,
        };
        let config = match ControllerConfig::new(self.file_of(gains)) {
            Ok(c) => c,
            Err(err) => {
                return Evaluation {
                    verdict: Verdict::Invalid(err),
                    ..e
                };
            }
        };
        let controller = match config.build(self.model) {
            Ok(c) => c,
            Err(err) => {
                return Evaluation {
                    verdict: Verdict::NotBuilt(err),
                    ..e
                };
            }
        };
        match loop_margins(&controller, self.model) {
            Ok(m) => e.margins = m,
            Err(err) => e.verdict = Verdict::NoMargins(err),
        }
        if let Some(m) = e.margins
            && !(m.gm_db >= self.options.min_gm_db && m.pm_deg >= self.options.min_pm_deg)
        {
            e.verdict = Verdict::LowMargins;
        }
        match mpc_loop_is_stable(&controller, self.model) {
            Ok(Some(false)) => e.verdict = Verdict::Unstable,
            Ok(_) => {}
            Err(err) => e.verdict = Verdict::NoMargins(err),
        }
        if e.verdict != Verdict::Feasible && !always {
            return e;
        }
        let ts_s = 1.0 / self.model.sample_rate_hz();
        for r in &self.references {
            let mut stage = SimulatedStage::new(&self.stage);
            let mut c = controller.clone();
            match run_closed_loop(&mut stage, &mut c, &r.samples, self.range, ts_s) {
                Ok(trace) => e.tracking.push(trace.tracking(r.settle)),
                Err(_) => return e,
            }
        }
        let sum: f64 = e.tracking.iter().map(|t| self.options.metric.of(t)).sum();
        let cost = sum / e.tracking.len() as f64;
        e.cost = if cost.is_finite() {
            cost
        } else {
            f64::INFINITY
        };
        e
    }

    /// Runs the search; `progress` receives the fraction done, 0 to 1, after each batch.
    pub fn run(&self, progress: &mut dyn FnMut(f64)) -> TuneReport {
        let grid = self.base_gains.grid(self.model.input_delay_samples());
        let starts = 3;
        let per_round = self
            .base_gains
            .neighbours(2.0, &self.base_gains)
            .len()
            .max(1);
        let budget = (grid.len() + starts * self.options.max_rounds * per_round) as f64;
        let mut seen: Vec<Evaluation> = Vec::new();
        let mut base = self.evaluate(&self.base_gains, true);
        if self.options.keep_own && base.verdict == Verdict::LowMargins {
            base.verdict = Verdict::InUse;
        }
        seen.push(base.clone());
        for chunk in grid[1..].chunks(16) {
            seen.extend(par_map(chunk, |g| self.evaluate(g, false)));
            progress((seen.len() as f64 / budget).min(1.0));
        }
        let mut points: Vec<(Gains, f64, f64)> = ranked(&seen, starts)
            .into_iter()
            .map(|e| (e.gains, e.cost, 4.0))
            .collect();
        for _ in 0..self.options.max_rounds {
            let todo: Vec<Gains> = points
                .iter()
                .filter(|p| p.2 >= 1.1)
                .flat_map(|p| p.0.neighbours(p.2, &self.base_gains))
                .filter(|g| !seen.iter().any(|e| e.gains == *g))
                .fold(Vec::new(), |mut v, g| {
                    if !v.contains(&g) {
                        v.push(g);
                    }
                    v
                });
            if points.iter().all(|p| p.2 < 1.1) {
                break;
            }
            seen.extend(par_map(&todo, |g| self.evaluate(g, false)));
            progress((seen.len() as f64 / budget).min(1.0));
            for p in points.iter_mut().filter(|p| p.2 >= 1.1) {
                let better =
                    p.0.neighbours(p.2, &self.base_gains)
                        .iter()
                        .filter_map(|g| seen.iter().find(|e| e.gains == *g))
                        .filter(|e| e.is_feasible() && e.cost < p.1 * (1.0 - MIN_GAIN))
                        .min_by(|a, b| a.cost.total_cmp(&b.cost))
                        .map(|e| (e.gains, e.cost));
                match better {
                    Some((g, c)) => (p.0, p.1) = (g, c),
                    None => p.2 = p.2.sqrt(),
                }
            }
        }
        progress(1.0);
        let ranked = ranked(&seen, self.options.keep);
        TuneReport {
            base,
            best: ranked.first().cloned(),
            ranked,
            evaluated: seen.len(),
        }
    }
}

/// The `n` eligible evaluations with the lowest cost, lowest first.
fn ranked(seen: &[Evaluation], n: usize) -> Vec<Evaluation> {
    let mut ok: Vec<&Evaluation> = seen.iter().filter(|e| e.is_feasible()).collect();
    ok.sort_by(|a, b| a.cost.total_cmp(&b.cost));
    ok.into_iter().take(n).cloned().collect()
}
