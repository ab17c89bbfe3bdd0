//! The candidates for the richer forms of real stages: a structural mode with its
//! own zero pair, a shape on the hysteresis output, creep close to logarithmic in
//! time, an unknown start state, a static sensor nonlinearity. Each fits the model
//! extension of the same name (`docs/model-format.md`).

use super::{Candidate, Ctx, Fitted};
use crate::diagnose::bounds::Check;
use crate::diagnose::data::nnls_normal;
use crate::diagnose::search::{ModeGrid, golden, mode_search};
use crate::diagnose::slow::lag_bank_normal_equations;
use crate::model::{ExtensionSpec, LogCreep, structural_mode_zero};

/// Pole frequencies log-spaced from 20 Hz to 0.45 fs and two dampings; at each the
/// zero pair's coefficients `(c1, c2)` of `M(s) = 1 + (c2 s² + c1 s)/D(s)` come from
/// least squares (the output is linear in them); then the pole by golden section.
pub(super) fn structural_mode(x: &Ctx) -> Option<Fitted> {
    if x.model.extensions().structural_modes.len() >= 4 {
        return None;
    }
    let fs = 1.0 / x.data.ts_s;
    let (f_lo, f_hi) = (20.0, 0.45 * fs);
    // The two regressors at pole (f, ζ): the responses to c2 = 0.1 and to c1 = 0.1 ωp
    // alone, per unit coefficient.
    let fit_at = |freq_hz: f64, zeta: f64| -> Option<(f64, f64, f64)> {
        let wp = 2.0 * std::f64::consts::PI * freq_hz;
        let mode = |c1: f64, c2: f64| {
            structural_mode_zero(freq_hz, zeta, c1, c2).map(|(zero_freq_hz, zero_zeta)| {
                ExtensionSpec::StructuralMode {
                    freq_hz,
                    zeta,
                    zero_freq_hz,
                    zero_zeta,
                }
            })
        };
        let b2: Vec<f64> = x.basis(&mode(0.0, 0.1)?)?.iter().map(|v| v / 0.1).collect();
        let b1: Vec<f64> = x
            .basis(&mode(0.1 * wp, 0.0)?)?
            .iter()
            .map(|v| v / (0.1 * wp))
            .collect();
        let c = x.data.ls(&x.e, &[&b1, &b2])?;
        Some((x.data.fit_sse(&x.e, &[&b1, &b2], &c), c[0], c[1]))
    };
    let sse = |r: Option<(f64, f64, f64)>| r.map_or(f64::INFINITY, |r| r.0);
    let grid = ModeGrid {
        f_lo,
        f_hi,
        f_cap: 0.49 * fs,
        steps: 24,
        zetas: &[0.01, 0.05],
        zeta_span: 4.0,
        iterations: 12,
    };
    let (freq_hz, zeta) = mode_search(|f, z| sse(fit_at(f, z)), &grid)?;
    let (_, c1, c2) = fit_at(freq_hz, zeta)?;
    let (zero_freq_hz, zero_zeta) = structural_mode_zero(freq_hz, zeta, c1, c2)?;
    let mut f = x.fitted(
        Candidate::StructuralMode,
        ExtensionSpec::StructuralMode {
            freq_hz,
            zeta,
            zero_freq_hz,
            zero_zeta,
        },
        vec![
            ("freq_hz", freq_hz),
            ("zeta", zeta),
            ("zero_freq_hz", zero_freq_hz),
            ("zero_zeta", zero_zeta),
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
                (0.01 / 4.0, 0.2),
            ),
            Check::solved(
                "zero_freq_hz",
                zero_freq_hz,
                (0.5 * freq_hz, (2.0 * freq_hz).min(0.49 * fs)),
                "within an octave of the pole, below Nyquist",
            ),
        ],
    );
    let (a, b) = (freq_hz.min(zero_freq_hz), freq_hz.max(zero_freq_hz));
    f.band_hz = Some((a * (1.0 - 2.0 * zeta), b * (1.0 + 2.0 * zeta)));
    Some(f)
}

/// The extremes of `v`.
fn extremes(v: &[f64]) -> (f64, f64) {
    v.iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        })
}

/// A polynomial shape fitted by [`polynomial`].
pub(super) struct Polynomial {
    pub quadratic: f64,
    pub cubic: f64,
    /// The polynomial's swing over ± `half`.
    pub swing: f64,
    /// The least slope of what it shapes (see [`polynomial`]'s `least`), if known.
    pub least_slope: Option<f64>,
}

/// A quadratic and a cubic term about `centre`, scaled by `half` (so the regressors
/// are of the signal's size), fitted by least squares; `make(q, c)` builds the
/// extension and `least(q, c)` the least slope of what it shapes over the range it
/// must rise on. Where the cubic turns that over (a slope at or below 0, which no
/// stage has), the quadratic is fitted alone: a cubic fitted on part of the range
/// extrapolates badly, a quadratic less so.
pub(super) fn polynomial(
    x: &Ctx,
    half: f64,
    make: impl Fn(f64, f64) -> ExtensionSpec,
    least: impl Fn(f64, f64) -> Option<f64>,
) -> Option<Polynomial> {
    let q = x.basis(&make(1.0 / half, 0.0))?;
    let c = x.basis(&make(0.0, 1.0 / (half * half)))?;
    let k = x.data.ls(&x.e, &[&q, &c])?;
    let (mut quadratic, mut cubic) = (k[0] / half, k[1] / (half * half));
    let mut least_slope = least(quadratic, cubic);
    if least_slope.is_some_and(|s| s <= 0.0) {
        let k = x.data.ls(&x.e, &[&q])?;
        (quadratic, cubic) = (k[0] / half, 0.0);
        least_slope = least(quadratic, cubic);
    }
    let swing = extremes(
        &(0..=20)
            .map(|i| -half + half * i as f64 / 10.0)
            .map(|d| quadratic * d * d + cubic * d * d * d)
            .collect::<Vec<f64>>(),
    );
    Some(Polynomial {
        quadratic,
        cubic,
        swing: swing.1 - swing.0,
        least_slope,
    })
}

/// The check that a shape leaves the output rising with the input (see [`polynomial`]).
pub(super) fn rises(least_slope: Option<f64>, allowed: &'static str) -> Option<Check> {
    least_slope.map(|s| {
        Check::solved(
            "least_slope",
            s,
            (f64::MIN_POSITIVE, f64::INFINITY),
            allowed,
        )
    })
}

/// What [`rises`] allows a shape of the hysteresis.
pub(super) const HYSTERESIS_RISES: &str =
    "above 0 over the stage's input range: a stage's output rises with its input";

/// A static polynomial on the sensor about the middle of the model's output.
pub(super) fn sensor_nonlinearity(x: &Ctx) -> Option<Fitted> {
    if x.model.extensions().sensor_nonlinearity.is_some() {
        return None;
    }
    let (lo, hi) = extremes(&x.base);
    let off = x.model.output_offset();
    let (centre, half) = (0.5 * (lo + hi) - off, 0.5 * (hi - lo));
    if half.is_nan() || half <= 0.0 {
        return None;
    }
    let make = |quadratic, cubic| ExtensionSpec::SensorNonlinearity {
        centre,
        quadratic,
        cubic,
    };
    // The reading's slope over the recorded output range.
    let reading = |q: f64, c: f64| {
        let slope = |d: f64| 1.0 + d * (2.0 * q + 3.0 * c * d);
        Some(
            (0..=20)
                .map(|i| slope(-half + half * i as f64 / 10.0))
                .fold(f64::INFINITY, f64::min),
        )
    };
    let p = polynomial(x, half, make, reading)?;
    let share = p.swing / x.y_range;
    let checks = [Check::solved(
        "share_of_range",
        share,
        (0.0, 0.1),
        "at most 10 % of the output's range (a sensor's linearity error)",
    )]
    .into_iter()
    .chain(rises(
        p.least_slope,
        "above 0 over the recorded output: a sensor's reading rises with the displacement",
    ));
    Some(
        x.fitted(
            Candidate::SensorNonlinearity,
            make(p.quadratic, p.cubic),
            [
                ("centre", centre),
                ("quadratic", p.quadratic),
                ("cubic", p.cubic),
                ("share_of_range", share),
            ]
            .into_iter()
            .chain(p.least_slope.map(|s| ("least_slope", s)))
            .collect(),
            checks.collect(),
        ),
    )
}

/// Lags per decade of the log creep's bank.
const LAGS_PER_DECADE: f64 = 2.0;

/// A bank of lags log-spaced from 20 samples (at least 5 ms) to the recording's
/// length (at most 1000 s), two per decade, with non-negative gains by non-negative
/// least squares.
pub(super) fn log_creep(x: &Ctx) -> Option<Fitted> {
    let g1 = x.g1.filter(|g| *g > 0.0)?;
    if x.model.extensions().log_creep.is_some() {
        return None;
    }
    let tau_min_s = (20.0 * x.data.ts_s).max(0.005);
    let tau_max_s = x.data.duration_s().min(1000.0);
    if tau_max_s <= 10.0 * tau_min_s {
        return None;
    }
    let n = (((tau_max_s / tau_min_s).log10() * LAGS_PER_DECADE).round() as usize + 1).clamp(2, 24);
    let bank = |gains: Vec<f64>| ExtensionSpec::LogCreep {
        tau_min_s,
        tau_max_s,
        gains,
    };
    let gains = match x.linear_input() {
        // The bank adds to the output linearly: its normal equations in one pass.
        Some(w) => {
            let unit = LogCreep {
                tau_min_s,
                tau_max_s,
                gains: vec![1.0; n],
            };
            let taus: Vec<f64> = (0..n).map(|i| unit.tau_s(i)).collect();
            let factor = x.model.extensions().gain;
            let (g, b) =
                lag_bank_normal_equations(w, &taus, x.data.ts_s, factor, &x.e, &x.data.fit);
            nnls_normal(&g, &b)?
        }
        None => {
            let bases: Vec<Vec<f64>> = (0..n)
                .map(|i| {
                    let mut g = vec![0.0; n];
                    g[i] = 1.0;
                    x.basis(&bank(g))
                })
                .collect::<Option<_>>()?;
            let refs: Vec<&[f64]> = bases.iter().map(Vec::as_slice).collect();
            x.data.nnls(&x.e, &refs)?
        }
    };
    let total = gains.iter().sum::<f64>();
    if total.is_nan() || total <= 0.0 {
        return None;
    }
    let fraction = total / g1;
    let decades = (tau_max_s / tau_min_s).log10();
    Some(x.fitted(
        Candidate::LogCreep,
        bank(gains),
        vec![
            ("tau_min_s", tau_min_s),
            ("tau_max_s", tau_max_s),
            ("fraction", fraction),
            ("fraction_per_decade", fraction / decades),
        ],
        vec![Check::solved(
            "fraction",
            fraction,
            (0.0, 0.5),
            "0 to 50 % of the displacement",
        )],
    ))
}

/// The input the stage rested at before the recording, searched over the command's
/// range (21 points, then golden section).
pub(super) fn initial_state(x: &Ctx) -> Option<Fitted> {
    if x.model.hysteresis().is_none() || x.model.extensions().rest_v.is_some() {
        return None;
    }
    let (in_lo, in_hi) = x.model.input_range();
    let (lo, hi) = (x.u_lo.max(in_lo), x.u_hi.min(in_hi));
    if hi.is_nan() || hi <= lo {
        return None;
    }
    let ext = |rest_v: f64| ExtensionSpec::InitialHysteresisState { rest_v };
    let grid: Vec<(f64, f64)> = (0..=20)
        .map(|i| lo + (hi - lo) * i as f64 / 20.0)
        .map(|v| (x.cost(Some(ext(v))), v))
        .collect();
    let (i, &(_, v0)) = grid
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.0.total_cmp(&b.1.0))?;
    let step = (hi - lo) / 20.0;
    let rest_v = if i == 0 || i == 20 {
        v0
    } else {
        golden(|v| x.cost(Some(ext(v))), v0 - step, v0 + step, 15)
    };
    Some(x.fitted(
        Candidate::InitialState,
        ext(rest_v),
        vec![("rest_v", rest_v)],
        vec![Check::solved(
            "rest_v",
            rest_v,
            (in_lo, in_hi),
            "inside the model's input range",
        )],
    ))
}
