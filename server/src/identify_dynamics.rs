//! The linear dynamics from a sweep or noise recording (000 §2.3.1, 001 §3.3), shared
//! by `piezolab identify dynamics` and the server's identification jobs: an H1
//! estimate, a discrete model of the chosen order fitted to it, and the fit % about
//! the recording's operating point.
//!
//! When the recording holds other actuators' commands driven at the same time (a
//! multi-axis stage), the estimate is the multiple-input H1: each input's path with
//! the others' parts taken out. The model's own input gives the dynamics, each other
//! input a `cross_coupling_state_space` path fitted the same way, so the model
//! predicts the output from every actuator.

use std::ops::Range;

use api::lab::DynamicsMethod;
use control::identify::{
    DynamicsFit, DynamicsFitConfig, InitialState, arx_fit, compare_about_operating_point,
    estimate_delay, fit_frequency_response, fit_percent, with_input_delay,
};
use control::linear::DiscreteSs;
use control::metrics::{FrfEstimate, h1_estimate_inputs};
use control::model::{DynamicsSpec, ExtensionSpec, InputSpec, Model, ModelFile};

use crate::identify::{IdentifyError, new_model_file};

/// What a linear-dynamics fit is asked for (000 §2.3.1, 001 §3.3).
#[derive(Debug, Clone)]
pub struct DynamicsRequest {
    /// The samples used.
    pub window: Range<usize>,
    /// Poles of the discrete model (and of each coupling path).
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
    /// How the paths are fitted.
    pub method: DynamicsMethod,
}

/// One other input's fitted path to the output.
#[derive(Debug, Clone, PartialEq)]
pub struct CouplingFit {
    /// The other input, 1-based (the model's `channel`).
    pub channel: usize,
    /// Its delay in samples (realised as states of the path).
    pub delay_samples: usize,
    /// Frequency points used.
    pub points_used: usize,
    /// Largest magnitude error over the points used, dB.
    pub max_mag_error_db: f64,
    /// Largest phase error over the points used, deg.
    pub max_phase_error_deg: f64,
}

/// A dynamics fit's model and figures of merit.
#[derive(Debug, Clone)]
pub struct DynamicsOutcome {
    /// The model file.
    pub file: ModelFile,
    /// The H1 estimate the model was fitted to.
    pub frf: FrfEstimate,
    /// Samples per H1 segment.
    pub segment: usize,
    /// The band of the fit, Hz.
    pub band_hz: (f64, f64),
    /// Lowest coherence inside the band (the multiple coherence with other inputs).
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
    /// The other inputs' paths, channel 1 first (empty without other inputs).
    pub couplings: Vec<CouplingFit>,
    /// Fit % (NRMSE, MATLAB's `compare`) about the operating point, with a zero and an
    /// estimated initial state (the latter for one input only).
    pub fit_percent: (Option<f64>, Option<f64>),
    /// The operating point removed before the fit %: the window's mean input and output.
    pub operating_point: Option<(f64, f64)>,
}

/// The H1 segment length: a power of two giving at least 8 half-overlapping segments.
pub fn default_segment(len: usize, max_len: usize) -> usize {
    let mut s = 64usize;
    while s * 2 <= max_len && s * 2 * 9 / 2 <= len {
        s *= 2;
    }
    s.min(len)
}

fn fit_err(e: &dyn std::fmt::Display) -> IdentifyError {
    IdentifyError::Fit(e.to_string())
}

/// The fit's settings for one path, from the request.
struct Settings<'r> {
    req: &'r DynamicsRequest,
    ts_s: f64,
    band: (f64, f64),
}

impl Settings<'_> {
    fn config(&self, delay: usize) -> Result<DynamicsFitConfig, IdentifyError> {
        DynamicsFitConfig::new(
            self.ts_s,
            self.req.order,
            self.req.relative_degree,
            delay,
            self.band.0,
            self.band.1,
            self.req.min_coherence,
        )
        .map_err(|e| fit_err(&e))
    }

    /// The delay (given, or estimated) and the fit of one path's estimate.
    fn fit(&self, frf: &FrfEstimate, given: Option<usize>) -> Result<DynamicsFit, IdentifyError> {
        let delay = match given {
            Some(d) => d,
            None => {
                estimate_delay(frf, &self.config(0)?, self.req.max_delay_samples)
                    .map_err(|e| fit_err(&e))?
                    .samples
            }
        };
        fit_frequency_response(frf, &self.config(delay)?).map_err(|e| fit_err(&e))
    }
}

/// A model's state space as the model file's entries.
fn state_space(g: &DiscreteSs) -> (Vec<Vec<f64>>, Vec<f64>, Vec<f64>, f64) {
    let n = g.order();
    let a = g.a_flat().chunks_exact(n).map(<[f64]>::to_vec).collect();
    (a, g.b_flat().to_vec(), g.c_flat().to_vec(), g.d())
}

/// One path's model and how well it matches its H1 estimate.
struct PathFit {
    /// Without the delay.
    model: DiscreteSs,
    delay_samples: usize,
    points_used: usize,
    max_mag_error_db: f64,
    max_phase_error_deg: f64,
    reflected_poles: usize,
}

impl PathFit {
    fn from_fit(fit: DynamicsFit) -> Self {
        Self {
            delay_samples: fit.delay_samples,
            points_used: fit.points_used,
            max_mag_error_db: fit.max_mag_error_db,
            max_phase_error_deg: fit.max_phase_error_deg,
            reflected_poles: fit.reflected_poles,
            model: fit.model,
        }
    }

    /// A model fitted another way, compared with the estimate on the points a
    /// frequency fit would use (in the band, coherent enough).
    fn against(
        model: DiscreteSs,
        delay_samples: usize,
        frf: &FrfEstimate,
        band: (f64, f64),
        min_coherence: f64,
    ) -> Self {
        let (mut points, mut db, mut deg) = (0, 0.0f64, 0.0f64);
        let used = frf.freqs_hz.iter().zip(&frf.h).zip(&frf.coherence);
        let ts_s = model.ts_s();
        for ((&f, h), &c) in used {
            if (band.0..=band.1).contains(&f) && c >= min_coherence && h.norm() > 0.0 {
                let lag = -2.0 * std::f64::consts::PI * f * ts_s * delay_samples as f64;
                let ratio = model.freq_response(f) * nalgebra::Complex::from_polar(1.0, lag) / h;
                db = db.max((20.0 * ratio.norm().log10()).abs());
                deg = deg.max(ratio.arg().to_degrees().abs());
                points += 1;
            }
        }
        Self {
            model,
            delay_samples,
            points_used: points,
            max_mag_error_db: db,
            max_phase_error_deg: deg,
            reflected_poles: 0,
        }
    }

    fn with_delay(&self) -> Result<DiscreteSs, IdentifyError> {
        with_input_delay(&self.model, self.delay_samples).map_err(|e| fit_err(&e))
    }
}

/// The records of the window about their means (the operating point).
fn about_mean(v: &[f64]) -> Vec<f64> {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    v.iter().map(|x| x - m).collect()
}

/// Every input's path: the own input's first.
fn fit_paths(
    req: &DynamicsRequest,
    settings: &Settings,
    inputs: &[&[f64]],
    yw: &[f64],
    frfs: &[FrfEstimate],
) -> Result<Vec<PathFit>, IdentifyError> {
    match req.method {
        DynamicsMethod::Frequency => frfs
            .iter()
            .enumerate()
            .map(|(i, f)| {
                let given = if i == 0 { req.delay_samples } else { None };
                settings.fit(f, given).map(PathFit::from_fit)
            })
            .collect(),
        DynamicsMethod::Arx => {
            // ARX does not estimate a delay: the own input's is the one given (or 0),
            // and the fit sees u(k − d).
            let d = req.delay_samples.unwrap_or(0);
            let mut centred: Vec<Vec<f64>> = inputs.iter().map(|u| about_mean(u)).collect();
            let own = &centred[0];
            centred[0] = (0..own.len())
                .map(|k| if k >= d { own[k - d] } else { 0.0 })
                .collect();
            let refs: Vec<&[f64]> = centred.iter().map(Vec::as_slice).collect();
            let fit = arx_fit(
                &refs,
                &about_mean(yw),
                req.order,
                req.relative_degree,
                settings.ts_s,
            )
            .map_err(|e| fit_err(&e))?;
            Ok(fit
                .paths
                .into_iter()
                .zip(frfs)
                .enumerate()
                .map(|(i, (m, f))| {
                    let delay = if i == 0 { d } else { 0 };
                    PathFit::against(m, delay, f, settings.band, req.min_coherence)
                })
                .collect())
        }
    }
}

/// A discrete model of the linear dynamics fitted to the recording of `u → y` (by
/// [`DynamicsRequest::method`]), and with `others` (other actuators' commands, as
/// long as `u`) a coupling path from each.
pub fn identify_dynamics(
    sample_rate_hz: f64,
    u: &[f64],
    y: &[f64],
    others: &[&[f64]],
    req: &DynamicsRequest,
) -> Result<DynamicsOutcome, IdentifyError> {
    let win = req.window.clone();
    let shortest = others
        .iter()
        .map(|o| o.len())
        .fold(u.len().min(y.len()), usize::min);
    if win.end > shortest || win.len() < 64 {
        return Err(IdentifyError::Option {
            field: "window",
            value: format!("{} .. {}", win.start, win.end),
            allowed: format!("at least 64 of the recording's {shortest} samples"),
        });
    }
    let (uw, yw) = (&u[win.clone()], &y[win.clone()]);
    let ow: Vec<&[f64]> = others.iter().map(|o| &o[win.clone()]).collect();
    let fs = sample_rate_hz;
    let seg = req
        .segment
        .unwrap_or_else(|| default_segment(uw.len(), 1 << 18));
    let band = (
        req.band_hz.0.unwrap_or(2.0 * fs / seg as f64),
        req.band_hz.1.unwrap_or(0.4 * fs),
    );
    let inputs: Vec<&[f64]> = std::iter::once(uw).chain(ow.iter().copied()).collect();
    let frfs = h1_estimate_inputs(&inputs, yw, fs, seg).map_err(|e| fit_err(&e))?;
    let settings = Settings {
        req,
        ts_s: 1.0 / fs,
        band,
    };
    let mut paths = fit_paths(req, &settings, &inputs, yw, &frfs)?;
    let own = paths.remove(0);
    let frf = frfs
        .into_iter()
        .next()
        .ok_or_else(|| fit_err(&"no estimate"))?;
    let min_coherence = frf
        .freqs_hz
        .iter()
        .zip(&frf.coherence)
        .filter(|(f, _)| (band.0..=band.1).contains(*f))
        .map(|(_, &c)| c)
        .fold(f64::INFINITY, f64::min);
    let with_delay = own.with_delay()?;
    let path_models: Vec<DiscreteSs> = paths
        .iter()
        .map(PathFit::with_delay)
        .collect::<Result<_, _>>()?;
    let (fit_percent, operating_point) = if others.is_empty() {
        single_input_fit(&with_delay, uw, yw)
    } else {
        multiple_input_fit(&with_delay, &path_models, uw, &ow, yw)
    };
    let file = model_file(req, fs, u, &own, &path_models);
    Ok(DynamicsOutcome {
        file,
        segment: seg,
        band_hz: band,
        min_coherence,
        points_used: own.points_used,
        delay_samples: own.delay_samples,
        max_mag_error_db: own.max_mag_error_db,
        max_phase_error_deg: own.max_phase_error_deg,
        reflected_poles: own.reflected_poles
            + paths.iter().map(|p| p.reflected_poles).sum::<usize>(),
        couplings: paths
            .iter()
            .enumerate()
            .map(|(i, p)| CouplingFit {
                channel: i + 1,
                delay_samples: p.delay_samples,
                points_used: p.points_used,
                max_mag_error_db: p.max_mag_error_db,
                max_phase_error_deg: p.max_phase_error_deg,
            })
            .collect(),
        fit_percent,
        operating_point,
        frf,
    })
}

type FitFigures = ((Option<f64>, Option<f64>), Option<(f64, f64)>);

/// Fit % with a zero and an estimated initial state, about the window's operating
/// point (the model describes deviations from it: a DC input and the sensor offset
/// would otherwise dominate).
fn single_input_fit(g: &DiscreteSs, uw: &[f64], yw: &[f64]) -> FitFigures {
    let compared = |policy| compare_about_operating_point(g, uw, yw, policy).ok();
    let (zero, estimated) = (
        compared(InitialState::Zero),
        compared(InitialState::Estimated),
    );
    let operating_point = estimated.as_ref().map(|(_, op)| (op.u, op.y));
    (
        (
            zero.map(|(c, _)| c.fit_percent),
            estimated.map(|(c, _)| c.fit_percent),
        ),
        operating_point,
    )
}

/// Fit % from the zero state of the dynamics and every path, each input and the
/// output about their window means.
fn multiple_input_fit(
    g: &DiscreteSs,
    paths: &[DiscreteSs],
    uw: &[f64],
    ow: &[&[f64]],
    yw: &[f64],
) -> FitFigures {
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let mut predicted = g.dlsim(&about_mean(uw));
    for (p, o) in paths.iter().zip(ow) {
        for (a, b) in predicted.iter_mut().zip(p.dlsim(&about_mean(o))) {
            *a += b;
        }
    }
    let fit = fit_percent(&about_mean(yw), &predicted).ok();
    ((fit, None), Some((mean(uw), mean(yw))))
}

/// The model file: the base's (or a new one's) with these dynamics, the own path's
/// delay and the coupling paths (replacing any the base had; without other inputs
/// the base's paths stay).
fn model_file(
    req: &DynamicsRequest,
    fs: f64,
    u: &[f64],
    fit: &PathFit,
    paths: &[DiscreteSs],
) -> ModelFile {
    let (a, b, c, d) = state_space(&fit.model);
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
    file.dynamics = DynamicsSpec::DiscreteStateSpace { a, b, c, d };
    let coupled = !paths.is_empty();
    file.extensions.retain(|e| match e {
        ExtensionSpec::InputDelay { .. } => false,
        ExtensionSpec::CrossCoupling { .. } | ExtensionSpec::CrossCouplingStateSpace { .. } => {
            !coupled
        }
        _ => true,
    });
    if fit.delay_samples > 0 {
        file.extensions.push(ExtensionSpec::InputDelay {
            samples: fit.delay_samples,
        });
    }
    for (i, p) in paths.iter().enumerate() {
        let (a, b, c, d) = state_space(p);
        file.extensions
            .push(ExtensionSpec::CrossCouplingStateSpace {
                channel: i + 1,
                a,
                b,
                c,
                d,
            });
    }
    file
}
