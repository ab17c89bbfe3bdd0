//! Gain tuning on a model, shared by `piezolab tune`, `piezolab retune` and the lab
//! server's tune jobs: the references and their measured windows, the default set
//! for a model, [`control::tune`], and its report (`piezolab.tune-report/1`) as data
//! and as a table.

use std::fmt::Write as _;

use api::tune::{TUNE_REPORT_FORMAT, TuneCandidate, TuneMetric, TuneReport, TunedGains};
use control::controller_config::{ControllerConfig, ControllerFile};
use control::model::Model;
use control::reference::{Reference, Sine};
use control::tune::{
    Evaluation, Gains, Metric, TuneError, TuneOptions, TuneReference, Tuner, Verdict,
};
use thiserror::Error;

/// Why a search could not start.
#[derive(Debug, Error)]
pub enum TuningError {
    /// A reference's window is refused.
    #[error("option `{field}`: {value} is not allowed (allowed: {allowed})")]
    Window {
        /// `duration_s` or `settle_s`.
        field: &'static str,
        /// The value given.
        value: f64,
        /// The allowed range.
        allowed: &'static str,
    },
    /// A reference's samples could not be generated.
    #[error("reference `{reference}`: {message}")]
    Samples {
        /// Its text form.
        reference: String,
        /// What went wrong.
        message: String,
    },
    /// The tuner refused the problem.
    #[error(transparent)]
    Tune(#[from] TuneError),
}

/// What to tune for: the references, their windows, the metric and the margins.
#[derive(Debug, Clone, PartialEq)]
pub struct TuneRequest {
    /// The references tracked (none: [`default_references`]).
    pub references: Vec<Reference>,
    /// Length of each run, s (none: per reference, see [`window`]).
    pub duration_s: Option<f64>,
    /// Settling left out of the metric at the start of each run, s.
    pub settle_s: Option<f64>,
    /// What is minimised.
    pub metric: TuneMetric,
    /// Smallest gain margin, dB.
    pub min_gm_db: f64,
    /// Smallest phase margin, degrees.
    pub min_pm_deg: f64,
    /// The sensor's noise, output unit RMS, added to the simulations (0: none; a
    /// diagnosis estimates it).
    pub sensor_noise_rms: f64,
    /// A retune: the controller's own gains stay eligible below the margins, and its
    /// loop's limiter takes the model's input range as rails too
    /// ([`TuneOptions::input_range_rails`]).
    pub keep_own: bool,
}

impl Default for TuneRequest {
    /// The default references, RMSE, GM ≥ 6 dB, PM ≥ 45°.
    fn default() -> Self {
        let o = TuneOptions::default();
        Self {
            references: Vec::new(),
            duration_s: None,
            settle_s: None,
            metric: TuneMetric::Rmse,
            min_gm_db: o.min_gm_db,
            min_pm_deg: o.min_pm_deg,
            sensor_noise_rms: 0.0,
            keep_own: false,
        }
    }
}

/// The references a retune uses when none is given: sines at 1, 10 and 20 Hz (the
/// papers' tracking tests) over the middle 60 % of the output the model reaches
/// across its input range.
pub fn default_references(model: &Model) -> Vec<Reference> {
    let (lo, hi) = output_span(model);
    let (mid, amp) = (round3(0.5 * (lo + hi)), round3(0.3 * (hi - lo)));
    [1.0, 10.0, 20.0]
        .into_iter()
        .filter_map(|f| Sine::new(amp, f, mid, 0.0).ok().map(Reference::Sine))
        .collect()
}

/// `x` to three significant digits, so the references read as a user would write them.
fn round3(x: f64) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x;
    }
    let scale = 10f64.powi(2 - x.abs().log10().floor() as i32);
    (x * scale).round() / scale
}

/// The lowest and highest output of the model over a slow sweep of its input range
/// (up, down, 1 s each): where a reference can go.
fn output_span(model: &Model) -> (f64, f64) {
    let (u_lo, u_hi) = model.input_range();
    let n = model.sample_rate_hz().round().max(2.0) as usize;
    let u: Vec<f64> = (0..2 * n)
        .map(|k| {
            let x = if k < n { k } else { 2 * n - k } as f64 / n as f64;
            u_lo + (u_hi - u_lo) * x
        })
        .collect();
    let y = model.simulate(&u).unwrap_or_default();
    let lo = y.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = y.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if lo.is_finite() && hi > lo {
        (lo, hi)
    } else {
        (u_lo, u_hi)
    }
}

/// A reference's run length and settling, s: as given, else for a sine one period
/// of settling (at least 0.1 s) and one measured (at least 0.2 s), else 1 s with
/// 0.2 s settling.
pub fn window(r: &Reference, duration_s: Option<f64>, settle_s: Option<f64>) -> (f64, f64) {
    let (d, s) = match r {
        Reference::Sine(s) => {
            let period = 1.0 / s.freq_hz();
            let settle = period.max(0.1);
            (settle + period.max(0.2), settle)
        }
        _ => (1.0, 0.2),
    };
    let settle = settle_s.unwrap_or(s);
    (duration_s.unwrap_or(d.max(settle + 0.2)), settle)
}

/// The references' samples and settling at the model's rate.
fn references(
    model: &Model,
    given: &[Reference],
    req: &TuneRequest,
) -> Result<Vec<TuneReference>, TuningError> {
    for (field, value) in [("duration_s", req.duration_s), ("settle_s", req.settle_s)] {
        if let Some(v) = value
            && !(0.0..=600.0).contains(&v)
        {
            return Err(TuningError::Window {
                field,
                value: v,
                allowed: "finite, >= 0 and <= 600 s",
            });
        }
    }
    let fs = model.sample_rate_hz();
    given
        .iter()
        .map(|r| {
            let (d, s) = window(r, req.duration_s, req.settle_s);
            let samples = r
                .try_samples(1.0 / fs, (d * fs).round() as usize)
                .map_err(|e| TuningError::Samples {
                    reference: r.to_string(),
                    message: e.to_string(),
                })?;
            Ok(TuneReference::new(samples, (s * fs).round() as usize))
        })
        .collect()
}

/// The references searched: the request's, else [`default_references`].
fn given(model: &Model, req: &TuneRequest) -> Vec<Reference> {
    if req.references.is_empty() {
        default_references(model)
    } else {
        req.references.clone()
    }
}

fn options(req: &TuneRequest) -> TuneOptions {
    TuneOptions {
        metric: match req.metric {
            TuneMetric::Rmse => Metric::Rmse,
            TuneMetric::Maxe => Metric::Maxe,
        },
        min_gm_db: req.min_gm_db,
        min_pm_deg: req.min_pm_deg,
        sensor_noise_rms: req.sensor_noise_rms,
        keep_own: req.keep_own,
        input_range_rails: req.keep_own,
        ..TuneOptions::default()
    }
}

/// What [`run`] would refuse, without searching.
pub fn check(model: &Model, base: &ControllerConfig, req: &TuneRequest) -> Result<(), TuningError> {
    let refs = references(model, &given(model, req), req)?;
    Tuner::new(model, base, refs, options(req))?;
    Ok(())
}

/// Searches `base`'s gains on `model`; returns the report and, when a candidate met
/// the margins, the controller file with its gains. `progress` is told the fraction done.
pub fn run(
    model: &Model,
    base: &ControllerConfig,
    req: &TuneRequest,
    progress: &mut dyn FnMut(f64),
) -> Result<(TuneReport, Option<ControllerFile>), TuningError> {
    let given = given(model, req);
    let refs = references(model, &given, req)?;
    let tuner = Tuner::new(model, base, refs, options(req))?;
    let found = tuner.run(progress);
    let file = found.best.as_ref().map(|b| tuner.file_of(&b.gains));
    let report = TuneReport {
        format: TUNE_REPORT_FORMAT.to_owned(),
        metric: req.metric,
        min_gm_db: req.min_gm_db,
        min_pm_deg: req.min_pm_deg,
        references: given.iter().map(Reference::to_string).collect(),
        unit: model.file().output.unit.clone(),
        base: candidate(&found.base),
        best: found.best.as_ref().map(candidate),
        ranked: found.ranked.iter().map(candidate).collect(),
        evaluated: found.evaluated,
    };
    Ok((report, file))
}

fn candidate(e: &Evaluation) -> TuneCandidate {
    let finite = |v: f64| v.is_finite().then_some(v);
    let reason = match &e.verdict {
        Verdict::Feasible if e.cost.is_finite() => None,
        Verdict::Feasible => Some("its closed loop did not stay finite".to_owned()),
        Verdict::LowMargins => Some("its margins are below the minimum".to_owned()),
        Verdict::Unstable => {
            Some("its closed loop on the model's linear chain is unstable".to_owned())
        }
        Verdict::InUse => Some(
            "the gains in use: below the margins, kept unless a candidate within them does better"
                .to_owned(),
        ),
        Verdict::Invalid(err) => Some(err.to_string()),
        Verdict::NotBuilt(err) => Some(err.to_string()),
        Verdict::NoMargins(err) => Some(err.to_string()),
    };
    TuneCandidate {
        gains: match e.gains {
            Gains::Mpc { np, nc, q0, r0, ki } => TunedGains::Mpc { np, nc, q0, r0, ki },
            Gains::Pi { kp, ki } => TunedGains::Pi { kp, ki },
        },
        cost: finite(e.cost),
        rmse: e.tracking.iter().map(|t| t.rmse).collect(),
        maxe: e.tracking.iter().map(|t| t.maxe).collect(),
        gm_db: e.margins.and_then(|m| finite(m.gm_db)),
        pm_deg: e.margins.and_then(|m| finite(m.pm_deg)),
        eligible: e.is_feasible(),
        reason,
    }
}

/// The gains in one cell of text.
pub fn gains_text(g: &TunedGains) -> String {
    match g {
        TunedGains::Mpc { np, nc, q0, r0, ki } => {
            let ki = ki.map_or(String::new(), |k| format!(" Ki {k:.4}"));
            format!("Np {np} Nc {nc} Q0 {q0} R0 {r0:.4}{ki}")
        }
        TunedGains::Pi { kp, ki } => format!("Kp {kp:.4} Ki {ki:.4}"),
    }
}

/// The report as a text table: the controller's own gains, then the best candidates,
/// with the metric per reference and the margins.
pub fn table(r: &TuneReport) -> String {
    let metric = match r.metric {
        TuneMetric::Rmse => "RMSE",
        TuneMetric::Maxe => "MAXE",
    };
    let margin = |v: Option<f64>| v.map_or("none".to_owned(), |v| format!("{v:.1}"));
    let mut out = String::new();
    let _ = writeln!(out, "references: {}", r.references.join("; "));
    let _ = writeln!(
        out,
        "{:<6} {:<44} {:>12} {:>8} {:>8}  RMSE per reference ({})",
        "", "gains", metric, "GM dB", "PM deg", r.unit
    );
    let rows = std::iter::once(("own", &r.base)).chain(
        r.ranked
            .iter()
            .enumerate()
            .map(|(i, c)| (RANKS[i.min(9)], c)),
    );
    for (label, c) in rows {
        let cost = c.cost.map_or("-".to_owned(), |v| format!("{v:.5}"));
        let per: Vec<String> = c.rmse.iter().map(|v| format!("{v:.5}")).collect();
        let _ = writeln!(
            out,
            "{label:<6} {:<44} {cost:>12} {:>8} {:>8}  {}",
            gains_text(&c.gains),
            margin(c.gm_db),
            margin(c.pm_deg),
            per.join(" ")
        );
    }
    let _ = writeln!(
        out,
        "{} candidates; the margins are those of the model's linear chain (at least {} dB, {} deg)",
        r.evaluated, r.min_gm_db, r.min_pm_deg
    );
    out
}

const RANKS: [&str; 10] = ["1", "2", "3", "4", "5", "6", "7", "8", "9", "10+"];
