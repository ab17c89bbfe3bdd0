//! The candidate effects and their fits: each one is a model extension
//! (`docs/model-format.md`) with its parameters found on the fitting blocks only, and
//! the checks ([`super::bounds`]) its parameters must pass to be named.
//!
//! Where an effect is linear in a parameter (a gain, a polynomial coefficient, a
//! drift) that parameter comes from least squares on the response of the effect at
//! unit size; the other parameters (a time constant, a frequency, a rail, a rate)
//! come from a grid and a golden-section refinement of the fitting blocks' RMSE.

mod asymmetry;
mod coupling;
mod richer;

use super::bounds::Check;
use super::data::Data;
use super::search::{ModeGrid, log_search, mode_search};
use super::slow::BlockMeans;
use crate::model::{ExtensionSpec, HysteresisModel, Model, ModelFile};

/// A left-out effect the finder can fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Candidate {
    /// `input_delay`.
    TimeDelay,
    /// `gain_error`.
    GainError,
    /// `sensor_drift`.
    SensorDrift,
    /// `creep`.
    Creep,
    /// `unmodeled_resonance`.
    UnmodeledResonance,
    /// `rate_dependent_hysteresis`.
    RateDependentHysteresis,
    /// `asymmetric_hysteresis`.
    AsymmetricHysteresis,
    /// `input_saturation`.
    InputSaturation,
    /// `slew_rate_limit`.
    SlewRateLimit,
    /// `structural_mode`.
    StructuralMode,
    /// `output_asymmetry`.
    OutputAsymmetry,
    /// `log_creep`.
    LogCreep,
    /// `initial_hysteresis_state`.
    InitialState,
    /// `sensor_nonlinearity`.
    SensorNonlinearity,
    /// `cross_coupling`, one channel at a time.
    CrossCoupling,
}

impl Candidate {
    /// Every candidate, in the order they are tried.
    pub const ALL: [Candidate; 15] = [
        Self::TimeDelay,
        Self::GainError,
        Self::SensorDrift,
        Self::Creep,
        Self::UnmodeledResonance,
        Self::RateDependentHysteresis,
        Self::AsymmetricHysteresis,
        Self::InputSaturation,
        Self::SlewRateLimit,
        Self::StructuralMode,
        Self::OutputAsymmetry,
        Self::LogCreep,
        Self::InitialState,
        Self::SensorNonlinearity,
        Self::CrossCoupling,
    ];

    /// Its name in reports.
    pub const fn name(self) -> &'static str {
        match self {
            Self::TimeDelay => "time_delay",
            Self::GainError => "gain_error",
            Self::SensorDrift => "sensor_drift",
            Self::Creep => "creep",
            Self::UnmodeledResonance => "unmodeled_resonance",
            Self::RateDependentHysteresis => "rate_dependent_hysteresis",
            Self::AsymmetricHysteresis => "asymmetric_hysteresis",
            Self::InputSaturation => "input_saturation",
            Self::SlewRateLimit => "slew_rate_limit",
            Self::StructuralMode => "structural_mode",
            Self::OutputAsymmetry => "output_asymmetry",
            Self::LogCreep => "log_creep",
            Self::InitialState => "initial_hysteresis_state",
            Self::SensorNonlinearity => "sensor_nonlinearity",
            Self::CrossCoupling => "cross_coupling",
        }
    }

    /// How many numbers it fits: of two forms that explain the residual about as well,
    /// the finder names the one with fewer.
    pub const fn complexity(self) -> usize {
        match self {
            Self::TimeDelay | Self::GainError | Self::RateDependentHysteresis => 1,
            Self::SlewRateLimit | Self::InitialState => 1,
            Self::SensorDrift | Self::Creep | Self::InputSaturation => 2,
            Self::AsymmetricHysteresis | Self::OutputAsymmetry | Self::SensorNonlinearity => 3,
            Self::UnmodeledResonance => 3,
            Self::StructuralMode => 4,
            Self::LogCreep => 8,
            Self::CrossCoupling => 9,
        }
    }

    /// Whether its search runs the stage once per trial (so a long recording's search
    /// uses its first [`SEARCH_SAMPLES`]).
    const fn searches_on_prefix(self) -> bool {
        matches!(
            self,
            Self::TimeDelay
                | Self::UnmodeledResonance
                | Self::StructuralMode
                | Self::RateDependentHysteresis
                | Self::InputSaturation
                | Self::SlewRateLimit
                | Self::InitialState
        )
    }

    /// Whether it can be named again once kept (a coupling per other input).
    pub const fn repeats(self) -> bool {
        matches!(self, Self::CrossCoupling)
    }
}

/// The candidates' names, in the order they are tried.
pub const CANDIDATES: [&str; Candidate::ALL.len()] = {
    let mut out = [""; Candidate::ALL.len()];
    let mut i = 0;
    while i < out.len() {
        out[i] = Candidate::ALL[i].name();
        i += 1;
    }
    out
};

/// `model` with `extension` added; an input delay adds to one already there.
pub(crate) fn extended(model: &Model, extension: &ExtensionSpec) -> Option<Model> {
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

/// A fitted candidate.
#[derive(Debug, Clone)]
pub(crate) struct Fitted {
    pub candidate: Candidate,
    pub extension: ExtensionSpec,
    /// The fitted parameters, then derived magnitudes (e.g. a fraction of the displacement).
    pub parameters: Vec<(&'static str, f64)>,
    pub band_hz: Option<(f64, f64)>,
    /// What the parameters must satisfy to be named.
    pub checks: Vec<Check>,
}

/// What every candidate's fit starts from: the model's residual on the recording.
struct Ctx<'m, 'd, 'a> {
    model: &'m Model,
    data: &'d Data<'a>,
    base: Vec<f64>,
    e: Vec<f64>,
    /// The dynamics' DC gain `G(1)`, if it has one.
    g1: Option<f64>,
    /// Peak-to-peak of the measured output.
    y_range: f64,
    /// The command's extremes.
    u_lo: f64,
    u_hi: f64,
    /// The linear part's input, once a branch needs it.
    w_lin: std::cell::OnceCell<Option<Vec<f64>>>,
    /// The linear part's output for it, once a change of it is tried.
    y_lin: std::cell::OnceCell<Vec<f64>>,
}

impl Ctx<'_, '_, '_> {
    /// The response an effect of unit size adds: simulation with it minus the model's.
    /// A parallel branch of the linear part is, when everything after it is linear,
    /// the branch's response to the linear part's input times the gain error: one
    /// filter pass instead of a run of the whole stage.
    fn basis(&self, ext: &ExtensionSpec) -> Option<Vec<f64>> {
        if let Some(w) = self.linear_input() {
            let factor = self.model.extensions().gain;
            if let Some(b) = crate::stage::parallel_branch_response(ext, self.data.ts_s, w) {
                return Some(b.into_iter().map(|v| factor * v).collect());
            }
            if matches!(ext, ExtensionSpec::StructuralMode { .. }) {
                let ts_s = self.data.ts_s;
                return self.change_after_linear_part(|y| {
                    crate::stage::structural_mode_response(ext, ts_s, y)
                });
            }
        }
        let s = self.data.simulate(&extended(self.model, ext)?)?;
        Some(s.iter().zip(&self.base).map(|(a, b)| a - b).collect())
    }

    /// The linear part's input, when the branches' responses add to the output
    /// linearly from the zero state (no sensor nonlinearity, no start at a rest).
    fn linear_input(&self) -> Option<&[f64]> {
        self.w_lin
            .get_or_init(|| {
                let x = self.model.extensions();
                (x.sensor_nonlinearity.is_none() && x.rest_v.is_none())
                    .then(|| self.model.linear_input(self.data.u).ok())
                    .flatten()
            })
            .as_deref()
    }

    /// What the output changes by when a linear, time-invariant operator `filter` (a
    /// structural mode, a delay) is put in series with the linear part. Both start at
    /// rest, so the series commute: the change is `filter(y_lin) − y_lin`, times the
    /// gain error, where `y_lin` is the linear part's response computed once. One pass
    /// of a second-order filter instead of a run of the linear part. `None` without
    /// the fast path.
    fn change_after_linear_part(
        &self,
        filter: impl FnOnce(&[f64]) -> Option<Vec<f64>>,
    ) -> Option<Vec<f64>> {
        let w = self.linear_input()?;
        let y0 = self
            .y_lin
            .get_or_init(|| crate::stage::linear_part_response(self.model, w));
        let y1 = filter(y0)?;
        let factor = self.model.extensions().gain;
        Some(y1.iter().zip(y0).map(|(a, b)| factor * (a - b)).collect())
    }

    /// RMSE on the fitting blocks of the model with `d` more samples of input delay:
    /// the linear part's output shifted, when the fast path applies, else a run.
    fn delay_cost(&self, d: usize) -> f64 {
        let shift = |y: &[f64]| {
            Some(
                (0..y.len())
                    .map(|k| if k >= d { y[k - d] } else { 0.0 })
                    .collect(),
            )
        };
        match self.change_after_linear_part(shift) {
            Some(c) => {
                let r: Vec<f64> = self.e.iter().zip(&c).map(|(e, c)| e - c).collect();
                self.data.rmse(&r, false)
            }
            None => self.cost(Some(ExtensionSpec::InputDelay { samples: d })),
        }
    }

    /// RMSE on the fitting blocks of the model with `ext`; infinite if it cannot run.
    fn cost(&self, ext: Option<ExtensionSpec>) -> f64 {
        ext.and_then(|x| self.data.judged(self.model, &x).map(|(f, _)| f))
            .unwrap_or(f64::INFINITY)
    }

    /// The least slope of the model's hysteresis output with `ext` over the model's
    /// input range ([`crate::stage::Shapes::slope_range`]); `None` unless the
    /// hysteresis is a classical P-I.
    fn least_slope(&self, ext: &ExtensionSpec) -> Option<f64> {
        let m = extended(self.model, ext)?;
        match m.hysteresis()? {
            HysteresisModel::Classical(h) => Some(
                crate::stage::Shapes::of(m.extensions())
                    .slope_range(h, m.input_range())
                    .0,
            ),
            HysteresisModel::Modified(_) => None,
        }
    }

    /// `gain / G(1)`: a branch's gain as a fraction of the dynamics' displacement.
    fn fraction(&self, gain: f64) -> f64 {
        self.g1.map_or(f64::NAN, |g| gain / g)
    }

    fn fitted(
        &self,
        c: Candidate,
        extension: ExtensionSpec,
        parameters: Vec<(&'static str, f64)>,
        checks: Vec<Check>,
    ) -> Fitted {
        Fitted {
            candidate: c,
            extension,
            parameters,
            band_hz: None,
            checks,
        }
    }
}

/// Samples the searches of the candidates that need a run of the stage per trial see
/// at most (52 s at 5 kHz, 13 s at 20 kHz): plenty to place a delay, a mode or a rail,
/// and the cost of a long recording's search stays bounded. The found effect is judged
/// on the whole recording all the same.
pub(crate) const SEARCH_SAMPLES: usize = 1 << 18;

/// Fits `c` to the residual of `model` on the fitting blocks of `data`; `None` when
/// the effect does not apply (e.g. already in the model) or cannot be fitted.
pub(crate) fn fit(c: Candidate, model: &Model, data: &Data) -> Option<Fitted> {
    let base = data.simulate(model)?;
    fit_with_base(c, model, data, &base)
}

/// [`fit`] with the model's simulation of the whole recording given (the same for
/// every candidate of a round).
pub(crate) fn fit_with_base(
    c: Candidate,
    model: &Model,
    data: &Data,
    base: &[f64],
) -> Option<Fitted> {
    if c.searches_on_prefix() && data.y.len() > SEARCH_SAMPLES {
        let head = data.prefix(SEARCH_SAMPLES);
        return fit_on(c, model, &head, base[..SEARCH_SAMPLES].to_vec());
    }
    fit_on(c, model, data, base.to_vec())
}

fn fit_on(c: Candidate, model: &Model, data: &Data, base: Vec<f64>) -> Option<Fitted> {
    let e: Vec<f64> = data.y.iter().zip(&base).map(|(a, b)| a - b).collect();
    let extremes = |v: &[f64]| {
        v.iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            })
    };
    let (u_lo, u_hi) = extremes(data.u);
    let (y_lo, y_hi) = extremes(data.y);
    let ctx = Ctx {
        model,
        data,
        base,
        e,
        g1: model
            .dynamics()
            .dc_gain()
            .ok()
            .filter(|g| g.is_finite() && *g != 0.0),
        y_range: y_hi - y_lo,
        u_lo,
        u_hi,
        w_lin: std::cell::OnceCell::new(),
        y_lin: std::cell::OnceCell::new(),
    };
    match c {
        Candidate::TimeDelay => time_delay(&ctx),
        Candidate::GainError => gain_error(&ctx),
        Candidate::SensorDrift => sensor_drift(&ctx),
        Candidate::Creep => creep(&ctx),
        Candidate::UnmodeledResonance => resonance(&ctx),
        Candidate::RateDependentHysteresis => rate_dependent(&ctx),
        Candidate::AsymmetricHysteresis => asymmetry::asymmetric(&ctx),
        Candidate::InputSaturation => saturation(&ctx),
        Candidate::SlewRateLimit => slew_limit(&ctx),
        Candidate::StructuralMode => richer::structural_mode(&ctx),
        Candidate::OutputAsymmetry => asymmetry::output_asymmetry(&ctx),
        Candidate::LogCreep => richer::log_creep(&ctx),
        Candidate::InitialState => richer::initial_state(&ctx),
        Candidate::SensorNonlinearity => richer::sensor_nonlinearity(&ctx),
        Candidate::CrossCoupling => coupling::cross_coupling(&ctx),
    }
}

/// Largest physical delay, s.
const MAX_DELAY_S: f64 = 0.02;

/// Delays of 1..=12 samples, then steps of 25 % up to 20 ms, then the integers
/// between the best one's neighbours.
fn time_delay(x: &Ctx) -> Option<Fitted> {
    let ts_s = x.data.ts_s;
    let d_max = ((MAX_DELAY_S / ts_s).floor() as usize).clamp(1, 20_000);
    let mut grid: Vec<usize> = (1..=d_max.min(12)).collect();
    while let Some(&last) = grid.last() {
        let next = ((last as f64 * 1.25).round() as usize).max(last + 1);
        if next > d_max {
            break;
        }
        grid.push(next);
    }
    let cost = |d: usize| x.delay_cost(d);
    let scored: Vec<(f64, usize)> = grid.iter().map(|&d| (cost(d), d)).collect();
    let (i, &(mut best_cost, mut best)) = scored
        .iter()
        .enumerate()
        .filter(|(_, s)| s.0.is_finite())
        .min_by(|a, b| a.1.0.total_cmp(&b.1.0))?;
    let lo = if i > 0 { grid[i - 1] + 1 } else { best };
    let hi = grid.get(i + 1).map_or(best, |n| n - 1);
    for d in (lo..=hi).filter(|d| !grid.contains(d)) {
        let c = cost(d);
        if c < best_cost {
            (best_cost, best) = (c, d);
        }
    }
    let seconds = best as f64 * ts_s;
    Some(x.fitted(
        Candidate::TimeDelay,
        ExtensionSpec::InputDelay { samples: best },
        vec![("samples", best as f64), ("seconds", seconds)],
        vec![Check::searched(
            "samples",
            best as f64,
            (1.0, d_max as f64),
            "1 sample to 20 ms",
            (0.0, d_max as f64),
        )],
    ))
}

/// The output is linear in the factor f: y(f) = y(1) + (f − 1)·(y(2) − y(1)).
fn gain_error(x: &Ctx) -> Option<Fitted> {
    let b = x.basis(&ExtensionSpec::GainError { factor: 2.0 })?;
    let factor = 1.0 + x.data.ls(&x.e, &[&b])?[0];
    factor.is_finite().then(|| {
        x.fitted(
            Candidate::GainError,
            ExtensionSpec::GainError { factor },
            vec![("factor", factor)],
            vec![Check::solved("factor", factor, (0.5, 2.0), "0.5 to 2")],
        )
    })
}

/// `e ≈ a + b t` on the fitting samples; a drift that would cross more than the
/// output's range over the recording is no sensor drift.
fn sensor_drift(x: &Ctx) -> Option<Fitted> {
    let ts_s = x.data.ts_s;
    let t: Vec<f64> = (0..x.e.len()).map(|k| k as f64 * ts_s).collect();
    let one = vec![1.0; x.e.len()];
    let c = x.data.ls(&x.e, &[&one, &t])?;
    let over = c[1] * x.data.duration_s();
    Some(x.fitted(
        Candidate::SensorDrift,
        ExtensionSpec::SensorDrift {
            um_per_s: c[1],
            initial_um: c[0],
        },
        vec![
            ("um_per_s", c[1]),
            ("initial_um", c[0]),
            ("over_recording", over),
        ],
        vec![
            Check::solved(
                "over_recording",
                over,
                (-x.y_range, x.y_range),
                "at most the output's range over the recording",
            ),
            Check::solved(
                "initial_um",
                c[0],
                (-x.y_range, x.y_range),
                "at most the output's range",
            ),
        ],
    ))
}

/// Shortest and longest creep time constants a real stack shows, s.
const CREEP_TAU_S: (f64, f64) = (0.005, 1000.0);
/// Largest creep, as a fraction of the displacement.
const MAX_CREEP: f64 = 0.5;

/// The gain by least squares for each time constant; the time constant on a log
/// grid, refined by golden section.
fn creep(x: &Ctx) -> Option<Fitted> {
    let (lo, hi) = (0.1, 100.0f64.min(x.data.duration_s().max(0.2)));
    let fit_tau = |tau_s: f64| -> Option<(f64, f64)> {
        let c = x.basis(&ExtensionSpec::Creep { tau_s, gain: 1.0 })?;
        let g = x.data.ls(&x.e, &[&c])?[0];
        Some((x.data.fit_sse(&x.e, &[&c], &[g]), g))
    };
    // τ is searched on block means when the branch adds to the output linearly; the
    // gain at the found τ comes from the samples.
    let means = x
        .linear_input()
        .and_then(|w| BlockMeans::for_lags(w, &x.e, &x.data.fit, x.data.ts_s, lo));
    let cost = |tau: f64| match &means {
        Some(m) => m.sse_after(&m.lag(tau)),
        None => fit_tau(tau).map_or(f64::INFINITY, |(r, _)| r),
    };
    let tau_s = log_search(cost, lo, hi, 13, 25)?;
    let (_, gain) = fit_tau(tau_s)?;
    let fraction = x.fraction(gain);
    Some(x.fitted(
        Candidate::Creep,
        ExtensionSpec::Creep { tau_s, gain },
        vec![("tau_s", tau_s), ("gain", gain), ("fraction", fraction)],
        vec![
            Check::searched("tau_s", tau_s, CREEP_TAU_S, "5 ms to 1000 s", (lo, hi)),
            Check::solved(
                "fraction",
                fraction,
                (0.0, MAX_CREEP),
                "0 to 50 % of the displacement, the same sign",
            ),
        ],
    ))
}

/// Frequencies log-spaced from 20 Hz to 0.45 fs, three dampings; then the frequency
/// between the grid's neighbours and the damping within a factor of 3, each by golden
/// section with the gain by least squares.
fn resonance(x: &Ctx) -> Option<Fitted> {
    let fs = 1.0 / x.data.ts_s;
    let (f_lo, f_hi) = (20.0, 0.45 * fs);
    let fit_mode = |freq_hz: f64, zeta: f64| -> Option<(f64, f64)> {
        let c = x.basis(&ExtensionSpec::UnmodeledResonance {
            freq_hz,
            zeta,
            gain: 1.0,
        })?;
        let g = x.data.ls(&x.e, &[&c])?;
        Some((x.data.fit_sse(&x.e, &[&c], &g), g[0]))
    };
    let sse = |r: Option<(f64, f64)>| r.map_or(f64::INFINITY, |(s, _)| s);
    let grid = ModeGrid {
        f_lo,
        f_hi,
        f_cap: 0.49 * fs,
        steps: 40,
        zetas: &[0.01, 0.03, 0.1],
        zeta_span: 3.0,
        iterations: 15,
    };
    let (freq_hz, zeta) = mode_search(|f, z| sse(fit_mode(f, z)), &grid)?;
    let (_, gain) = fit_mode(freq_hz, zeta)?;
    let relative = x.fraction(gain);
    let mut f = x.fitted(
        Candidate::UnmodeledResonance,
        ExtensionSpec::UnmodeledResonance {
            freq_hz,
            zeta,
            gain,
        },
        vec![
            ("freq_hz", freq_hz),
            ("zeta", zeta),
            ("gain", gain),
            ("relative_gain", relative),
        ],
        vec![
            Check::searched(
                "freq_hz",
                freq_hz,
                (2.0 / x.data.duration_s(), 0.49 * fs),
                "inside the band the recording resolves, below Nyquist",
                (f_lo, 0.49 * fs),
            ),
            Check::searched(
                "zeta",
                zeta,
                (0.001, 0.3),
                "0.001 to 0.3 (a lightly damped mode)",
                (0.01 / 3.0, 0.3),
            ),
            Check::solved(
                "relative_gain",
                relative,
                (-1.0, 1.0),
                "at most the dynamics' DC gain in size",
            ),
        ],
    );
    f.band_hz = Some((freq_hz * (1.0 - 2.0 * zeta), freq_hz * (1.0 + 2.0 * zeta)));
    Some(f)
}

/// The 99th percentile of `|u(k) − u(k−1)|/T_s`.
fn rate_p99(u: &[f64], ts_s: f64) -> f64 {
    let mut r: Vec<f64> = u.windows(2).map(|w| (w[1] - w[0]).abs() / ts_s).collect();
    if r.is_empty() {
        return 0.0;
    }
    let i = ((r.len() as f64 * 0.99) as usize).min(r.len() - 1);
    let (_, p, _) = r.select_nth_unstable_by(i, f64::total_cmp);
    *p
}

/// The widening at the 99th-percentile rate, from 0.1 % to 100 % of the largest
/// threshold.
fn rate_dependent(x: &Ctx) -> Option<Fitted> {
    let r_max = match x.model.hysteresis()? {
        HysteresisModel::Classical(h) => h.thresholds().iter().copied().fold(0.0, f64::max),
        HysteresisModel::Modified(h) => h.thresholds().iter().copied().fold(0.0, f64::max),
    };
    let rate = rate_p99(x.data.u, x.data.ts_s);
    if x.model.extensions().rate_s.is_some() || r_max <= 0.0 || rate <= 0.0 {
        return None;
    }
    let scale = r_max / rate;
    let ext = |f: f64| ExtensionSpec::RateDependentHysteresis {
        rate_s: (f * scale).min(1.0),
    };
    let f = log_search(|f| x.cost(Some(ext(f))), 1e-3, 1.0, 13, 20)?;
    let rate_s = (f * scale).min(1.0);
    Some(x.fitted(
        Candidate::RateDependentHysteresis,
        ext(f),
        vec![("rate_s", rate_s)],
        vec![Check::searched(
            "rate_s",
            rate_s,
            (0.0, 1.0),
            "0 to 1 s",
            (1e-3 * scale, scale.min(1.0)),
        )],
    ))
}

/// A rail `f` of the commanded span inside either extreme, 0.2-30 % (0.2-90 % in a
/// closed loop, whose command winds past the rail), or both.
fn saturation(x: &Ctx) -> Option<Fitted> {
    if x.model.extensions().saturation.is_some() || x.u_hi <= x.u_lo {
        return None;
    }
    let (in_lo, in_hi) = x.model.input_range();
    let span = x.u_hi - x.u_lo;
    let f_lo = 2e-3;
    let (f_hi, allowed) = if x.data.closed_loop {
        (
            0.9,
            "0 to 90 % of the commanded span (a closed loop's command winds past a rail)",
        )
    } else {
        (0.3, "0 to 30 % of the commanded span")
    };
    let upper = |f: f64| (x.u_hi - f * span).min(in_hi);
    let lower = |f: f64| (x.u_lo + f * span).max(in_lo);
    let rails = |min: f64, max: f64| ExtensionSpec::InputSaturation { min, max };
    let fu = log_search(|f| x.cost(Some(rails(in_lo, upper(f)))), f_lo, f_hi, 10, 15)?;
    let fl = log_search(|f| x.cost(Some(rails(lower(f), in_hi))), f_lo, f_hi, 10, 15)?;
    let options = [
        (in_lo, upper(fu), None, Some(fu)),
        (lower(fl), in_hi, Some(fl), None),
        (lower(fl), upper(fu), Some(fl), Some(fu)),
    ];
    let (min, max, cl, cu) = options
        .into_iter()
        .filter(|o| o.0 < o.1)
        .map(|o| (x.cost(Some(rails(o.0, o.1))), o))
        .min_by(|a, b| a.0.total_cmp(&b.0))?
        .1;
    let checks = [("lower_rail_share", cl), ("upper_rail_share", cu)]
        .into_iter()
        .filter_map(|(p, f)| f.map(|f| Check::searched(p, f, (0.0, f_hi), allowed, (f_lo, f_hi))))
        .collect();
    Some(x.fitted(
        Candidate::InputSaturation,
        rails(min, max),
        vec![("min", min), ("max", max)],
        checks,
    ))
}

/// A rate `f` of the command's largest step rate, 1-100 %.
fn slew_limit(x: &Ctx) -> Option<Fitted> {
    if x.model.extensions().slew_v_per_s.is_some() {
        return None;
    }
    let ts_s = x.data.ts_s;
    let top = x
        .data
        .u
        .windows(2)
        .map(|w| (w[1] - w[0]).abs() / ts_s)
        .fold(0.0, f64::max);
    if top <= 0.0 {
        return None;
    }
    let ext = |f: f64| ExtensionSpec::SlewRateLimit { v_per_s: f * top };
    let f = log_search(|f| x.cost(Some(ext(f))), 0.01, 1.0, 12, 20)?;
    Some(x.fitted(
        Candidate::SlewRateLimit,
        ext(f),
        vec![("v_per_s", f * top)],
        vec![Check::searched(
            "v_per_s",
            f * top,
            (0.0, f64::INFINITY),
            "> 0",
            (0.01 * top, top),
        )],
    ))
}
