//! The candidate effects and their fits: each one is a model extension
//! (`docs/model-format.md`) with its parameters found on the fitting blocks only.
//!
//! Where an effect is linear in a parameter (a gain, a polynomial coefficient, a
//! drift) that parameter comes from least squares on the response of the effect at
//! unit size; the other parameters (a time constant, a frequency, a rail, a rate)
//! come from a grid and a golden-section refinement of the fitting blocks' RMSE.

use crate::model::{ExtensionSpec, HysteresisModel, Model, ModelFile};

/// The candidates, by their names in the model-file documentation.
pub const CANDIDATES: [&str; 9] = [
    "time_delay",
    "gain_error",
    "sensor_drift",
    "creep",
    "unmodeled_resonance",
    "rate_dependent_hysteresis",
    "asymmetric_hysteresis",
    "input_saturation",
    "slew_rate_limit",
];

/// The recording and its cross-validation blocks: a mask of the samples that judge.
pub(crate) struct Data<'a> {
    pub u: &'a [f64],
    pub y: &'a [f64],
    pub ts_s: f64,
    pub judge: Vec<bool>,
}

impl<'a> Data<'a> {
    /// Even blocks of `block` samples fit, odd blocks judge.
    pub fn new(u: &'a [f64], y: &'a [f64], ts_s: f64, block: usize) -> Self {
        Self {
            u,
            y,
            ts_s,
            judge: (0..y.len()).map(|k| (k / block) % 2 == 1).collect(),
        }
    }

    /// RMSE of `e` on the judging (`judged`) or the fitting samples.
    pub fn rmse(&self, e: &[f64], judged: bool) -> f64 {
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

    /// `y − simulate(model)`, or `None` if the model cannot run on `u`.
    pub fn residual(&self, model: &Model) -> Option<Vec<f64>> {
        let sim = model.simulate(self.u).ok()?;
        Some(self.y.iter().zip(&sim).map(|(a, b)| a - b).collect())
    }

    /// `(fitting, judged)` RMSE of `model` + `ext`.
    pub fn judged(&self, model: &Model, ext: &ExtensionSpec) -> Option<(f64, f64)> {
        let e = self.residual(&extended(model, ext)?)?;
        Some((self.rmse(&e, false), self.rmse(&e, true)))
    }

    /// Least-squares coefficients of `bases` for `target` over the fitting samples
    /// (normal equations, at most 2 bases); `None` if they are singular.
    fn ls(&self, target: &[f64], bases: &[&[f64]]) -> Option<Vec<f64>> {
        let m = bases.len();
        let mut g = [[0.0; 2]; 2];
        let mut b = [0.0; 2];
        for k in 0..target.len() {
            if self.judge[k] {
                continue;
            }
            for i in 0..m {
                b[i] += bases[i][k] * target[k];
                for j in 0..m {
                    g[i][j] += bases[i][k] * bases[j][k];
                }
            }
        }
        match m {
            1 => (g[0][0] > 0.0).then(|| vec![b[0] / g[0][0]]),
            2 => {
                let det = g[0][0] * g[1][1] - g[0][1] * g[1][0];
                if det.abs() <= 1e-12 * (g[0][0] * g[1][1]).abs() || det == 0.0 {
                    return None;
                }
                Some(vec![
                    (b[0] * g[1][1] - b[1] * g[0][1]) / det,
                    (g[0][0] * b[1] - g[1][0] * b[0]) / det,
                ])
            }
            _ => None,
        }
    }

    /// Sum of squares of `e − Σ c_i basis_i` on the fitting samples.
    fn fit_sse(&self, e: &[f64], bases: &[&[f64]], c: &[f64]) -> f64 {
        let mut s = 0.0;
        for k in 0..e.len() {
            if !self.judge[k] {
                let mut r = e[k];
                for (b, c) in bases.iter().zip(c) {
                    r -= c * b[k];
                }
                s += r * r;
            }
        }
        s
    }
}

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
pub(crate) struct Fitted {
    pub effect: &'static str,
    pub extension: ExtensionSpec,
    pub parameters: Vec<(&'static str, f64)>,
    pub band_hz: Option<(f64, f64)>,
}

/// The response an effect of unit size adds: simulation with it minus `base`.
fn basis(model: &Model, ext: &ExtensionSpec, u: &[f64], base: &[f64]) -> Option<Vec<f64>> {
    let s = extended(model, ext)?.simulate(u).ok()?;
    Some(s.iter().zip(base).map(|(a, b)| a - b).collect())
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

/// Minimises `cost(x)` for `x = lo·(hi/lo)^(i/(n−1))`: a log grid of `n` points, then
/// golden section between the best point's neighbours. Returns `x`.
fn log_search(cost: impl Fn(f64) -> f64, lo: f64, hi: f64, n: usize, refine: usize) -> Option<f64> {
    let step = (hi / lo).powf(1.0 / (n - 1) as f64);
    let best = (0..n)
        .map(|i| lo * step.powi(i as i32))
        .map(|x| (cost(x), x))
        .filter(|(c, _)| c.is_finite())
        .min_by(|a, b| a.0.total_cmp(&b.0))?
        .1;
    let (a, b) = ((best / step).max(lo).ln(), (best * step).min(hi).ln());
    Some(golden(|l| cost(l.exp()), a, b, refine).exp())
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

/// Fits `effect` to the residual of `model` on the fitting blocks of `data`; `None`
/// when the effect does not apply (e.g. already in the model) or cannot be fitted.
pub(crate) fn fit(effect: &'static str, model: &Model, data: &Data) -> Option<Fitted> {
    let (u, ts_s) = (data.u, data.ts_s);
    let base = model.simulate(u).ok()?;
    let e: Vec<f64> = data.y.iter().zip(&base).map(|(a, b)| a - b).collect();
    let fit_rmse = |ext: &ExtensionSpec| data.judged(model, ext).map(|(f, _)| f);
    let cost = |ext: Option<ExtensionSpec>| ext.and_then(|x| fit_rmse(&x)).unwrap_or(f64::INFINITY);
    let x = model.extensions();
    let (u_lo, u_hi) = u
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let fitted = |extension: ExtensionSpec, parameters: Vec<(&'static str, f64)>| Fitted {
        effect,
        extension,
        parameters,
        band_hz: None,
    };
    match effect {
        "time_delay" => {
            let best = (1..=20usize)
                .filter_map(|d| {
                    let ext = ExtensionSpec::InputDelay { samples: d };
                    fit_rmse(&ext).map(|r| (r, d))
                })
                .min_by(|a, b| a.0.total_cmp(&b.0))?;
            Some(fitted(
                ExtensionSpec::InputDelay { samples: best.1 },
                vec![
                    ("samples", best.1 as f64),
                    ("seconds", best.1 as f64 * ts_s),
                ],
            ))
        }
        "gain_error" => {
            // The output is linear in the factor f: y(f) = y(1) + (f − 1)·(y(2) − y(1)).
            let b = basis(model, &ExtensionSpec::GainError { factor: 2.0 }, u, &base)?;
            let factor = 1.0 + data.ls(&e, &[&b])?[0];
            (factor > 0.0 && factor.is_finite()).then(|| {
                fitted(
                    ExtensionSpec::GainError { factor },
                    vec![("factor", factor)],
                )
            })
        }
        "sensor_drift" => {
            // e ≈ a + b t on the fitting samples.
            let t: Vec<f64> = (0..e.len()).map(|k| k as f64 * ts_s).collect();
            let one = vec![1.0; e.len()];
            let c = data.ls(&e, &[&one, &t])?;
            Some(fitted(
                ExtensionSpec::SensorDrift {
                    um_per_s: c[1],
                    initial_um: c[0],
                },
                vec![("um_per_s", c[1]), ("initial_um", c[0])],
            ))
        }
        "creep" => {
            // The gain by least squares for each time constant; the time constant on a
            // log grid over 0.1-100 s, refined by golden section.
            let fit_tau = |tau_s: f64| -> Option<(f64, f64)> {
                let c = basis(model, &ExtensionSpec::Creep { tau_s, gain: 1.0 }, u, &base)?;
                let g = data.ls(&e, &[&c])?[0];
                Some((data.fit_sse(&e, &[&c], &[g]), g))
            };
            let tau_s = log_search(
                |tau| fit_tau(tau).map_or(f64::INFINITY, |(r, _)| r),
                0.1,
                100.0,
                13,
                25,
            )?;
            let (_, gain) = fit_tau(tau_s)?;
            Some(fitted(
                ExtensionSpec::Creep { tau_s, gain },
                vec![("tau_s", tau_s), ("gain", gain)],
            ))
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
                    let Some(g) = data.ls(&e, &[&c]) else {
                        continue;
                    };
                    let r = data.fit_sse(&e, &[&c], &g);
                    if best.is_none_or(|b| r < b.0) {
                        best = Some((r, freq_hz, zeta, g[0]));
                    }
                }
            }
            let (_, f0, z0, _) = best?;
            // Refine the frequency between the grid's neighbours, then the damping
            // within a factor of 3, each by golden section with the gain by least squares.
            let fit_mode = |freq_hz: f64, zeta: f64| -> Option<(f64, f64)> {
                let unit = ExtensionSpec::UnmodeledResonance {
                    freq_hz,
                    zeta,
                    gain: 1.0,
                };
                let c = basis(model, &unit, u, &base)?;
                let g = data.ls(&e, &[&c])?;
                Some((data.fit_sse(&e, &[&c], &g), g[0]))
            };
            let step = (0.45 * fs / 20.0).powf(1.0 / 40.0);
            let sse = |r: Option<(f64, f64)>| r.map_or(f64::INFINITY, |(s, _)| s);
            let freq_hz = golden(
                |l| sse(fit_mode(l.exp(), z0)),
                (f0 / step).ln(),
                (f0 * step).min(0.49 * fs).ln(),
                15,
            )
            .exp();
            let zeta = golden(
                |l| sse(fit_mode(freq_hz, l.exp())),
                (z0 / 3.0).ln(),
                (z0 * 3.0).min(0.9).ln(),
                15,
            )
            .exp();
            let (_, gain) = fit_mode(freq_hz, zeta)?;
            Some(Fitted {
                band_hz: Some((freq_hz * (1.0 - 2.0 * zeta), freq_hz * (1.0 + 2.0 * zeta))),
                ..fitted(
                    ExtensionSpec::UnmodeledResonance {
                        freq_hz,
                        zeta,
                        gain,
                    },
                    vec![("freq_hz", freq_hz), ("zeta", zeta), ("gain", gain)],
                )
            })
        }
        "rate_dependent_hysteresis" => {
            // The widening at the 99th-percentile rate, from 0.1 % to 100 % of the
            // largest threshold.
            let r_max = match model.hysteresis()? {
                HysteresisModel::Classical(h) => h.thresholds().iter().copied().fold(0.0, f64::max),
                HysteresisModel::Modified(h) => h.thresholds().iter().copied().fold(0.0, f64::max),
            };
            let rate = rate_p99(u, ts_s);
            if x.rate_s.is_some() || r_max <= 0.0 || rate <= 0.0 {
                return None;
            }
            let scale = r_max / rate;
            let ext = |f: f64| ExtensionSpec::RateDependentHysteresis {
                rate_s: (f * scale).min(1.0),
            };
            let f = log_search(|f| cost(Some(ext(f))), 1e-3, 1.0, 13, 20)?;
            let rate_s = (f * scale).min(1.0);
            Some(fitted(ext(f), vec![("rate_s", rate_s)]))
        }
        "asymmetric_hysteresis" => {
            if x.asymmetry.is_some() || u_hi <= u_lo {
                return None;
            }
            let centre_v = 0.5 * (u_lo + u_hi);
            let unit = |quadratic, cubic| ExtensionSpec::AsymmetricHysteresis {
                centre_v,
                quadratic,
                cubic,
            };
            let q = basis(model, &unit(1.0, 0.0), u, &base)?;
            let c = basis(model, &unit(0.0, 1.0), u, &base)?;
            let k = data.ls(&e, &[&q, &c])?;
            Some(fitted(
                unit(k[0], k[1]),
                vec![("centre_v", centre_v), ("quadratic", k[0]), ("cubic", k[1])],
            ))
        }
        "input_saturation" => {
            if x.saturation.is_some() || u_hi <= u_lo {
                return None;
            }
            let (in_lo, in_hi) = model.input_range();
            let span = u_hi - u_lo;
            // A rail `f` of the commanded span inside either extreme, 0.2-30 %.
            let upper = |f: f64| ExtensionSpec::InputSaturation {
                min: in_lo,
                max: (u_hi - f * span).min(in_hi),
            };
            let lower = |f: f64| ExtensionSpec::InputSaturation {
                min: (u_lo + f * span).max(in_lo),
                max: in_hi,
            };
            let fu = log_search(|f| cost(Some(upper(f))), 2e-3, 0.3, 10, 15)?;
            let fl = log_search(|f| cost(Some(lower(f))), 2e-3, 0.3, 10, 15)?;
            let (
                ExtensionSpec::InputSaturation { max, .. },
                ExtensionSpec::InputSaturation { min, .. },
            ) = (upper(fu), lower(fl))
            else {
                return None;
            };
            let options = [
                upper(fu),
                lower(fl),
                ExtensionSpec::InputSaturation { min, max },
            ];
            let best = options
                .into_iter()
                .filter(|o| matches!(o, ExtensionSpec::InputSaturation { min, max } if min < max))
                .map(|o| (cost(Some(o.clone())), o))
                .min_by(|a, b| a.0.total_cmp(&b.0))?
                .1;
            let ExtensionSpec::InputSaturation { min, max } = best else {
                return None;
            };
            Some(fitted(best, vec![("min", min), ("max", max)]))
        }
        "slew_rate_limit" => {
            if x.slew_v_per_s.is_some() {
                return None;
            }
            let top = u
                .windows(2)
                .map(|w| (w[1] - w[0]).abs() / ts_s)
                .fold(0.0, f64::max);
            if top <= 0.0 {
                return None;
            }
            let ext = |f: f64| ExtensionSpec::SlewRateLimit { v_per_s: f * top };
            let f = log_search(|f| cost(Some(ext(f))), 0.01, 1.0, 12, 20)?;
            Some(fitted(ext(f), vec![("v_per_s", f * top)]))
        }
        _ => None,
    }
}
