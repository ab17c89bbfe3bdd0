//! `piezolab identify hysteresis|inverse|dynamics`: models from a lab recording,
//! written as `piezolab.model/1` files.

use anyhow::{Context, Result, bail};
use api::lab::DynamicsMethod;
use clap::{Args, Subcommand};
use control::hysteresis::uniform_thresholds;
use control::identify::mpi_least_squares;
use control::model::{HysteresisSpec, InputSpec};
use indicatif::{ProgressBar, ProgressStyle};
use server::identify::{
    HysteresisOutcome, HysteresisRequest, OutputOffset, WeightsChoice, identify_hysteresis,
};
use server::identify_dynamics::{DynamicsRequest, identify_dynamics};
use std::path::PathBuf;
use std::time::Duration;

use crate::cli_common::{
    MappingArgs, WindowArgs, new_model_file, range_of, read_model, write_model,
};

/// What to identify.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// P-I weights (000 eq 3) by least squares from a large, slow input (000 §2.3.2).
    Hysteresis(HysteresisArgs),
    /// The modified P-I direct inverse v = a1 y³ + a2 y + Σ p_i F_ri[y] (001 eq 3, §3.2).
    Inverse(InverseArgs),
    /// Linear dynamics from a small-amplitude sweep or noise: H1 estimate, then a
    /// discrete model of the chosen order fitted to it (000 §2.3.1, 001 §3.3).
    Dynamics(DynamicsArgs),
}

/// `identify dynamics`.
#[derive(Debug, Args)]
pub struct DynamicsArgs {
    /// The recording (.csv, .mat, .json or .h5).
    #[arg(long)]
    recording: PathBuf,
    #[command(flatten)]
    mapping: MappingArgs,
    #[command(flatten)]
    window: WindowArgs,
    /// Number of poles of the discrete model.
    #[arg(long, default_value_t = 6)]
    order: usize,
    /// Poles minus zeros: 0 biproper, 1 strictly proper.
    #[arg(long, default_value_t = 1)]
    relative_degree: usize,
    /// Input delay in samples; default: estimated over 0..=--max-delay-samples
    /// (`--method frequency`), 0 (`--method arx`, which does not estimate one).
    #[arg(long)]
    delay_samples: Option<usize>,
    /// Largest delay the estimate tries.
    #[arg(long, default_value_t = 20)]
    max_delay_samples: usize,
    /// Samples per H1 segment (Hann, 50 % overlap); default: a power of two giving at least 8 segments.
    #[arg(long)]
    segment: Option<usize>,
    /// Lowest frequency of the fit, Hz (default: two H1 bins).
    #[arg(long)]
    fmin_hz: Option<f64>,
    /// Highest frequency of the fit, Hz (default: 0.4 × the sample rate).
    #[arg(long)]
    fmax_hz: Option<f64>,
    /// Frequency points with lower coherence are left out of the fit.
    #[arg(long, default_value_t = 0.9)]
    min_coherence: f64,
    /// Start from this model file: keep its hysteresis, replace its dynamics.
    #[arg(long)]
    model_in: Option<PathBuf>,
    /// Another actuator's command column driven at the same time (repeat for each, in
    /// channel order 1, 2, …): the multiple-input H1 separates the paths, and each
    /// becomes a `cross_coupling_state_space` path of the model.
    #[arg(long = "other-input")]
    other_inputs: Vec<String>,
    /// How the paths are fitted: `frequency` (a rational model of `--order` fitted to
    /// the H1 estimate, per path, the delay estimated) or `arx` (one denominator of
    /// `--order` shared by every path, by least squares in the time domain: for the
    /// high orders of a mirror or a stage with many modes).
    #[arg(long, default_value = "frequency")]
    method: DynamicsMethod,
    /// Where to write the model file.
    #[arg(long)]
    out_model: PathBuf,
}

/// Arguments shared by the hysteresis fits.
#[derive(Debug, Args)]
pub struct FitArgs {
    /// The recording (.csv, .mat, .json or .h5).
    #[arg(long)]
    recording: PathBuf,
    #[command(flatten)]
    mapping: MappingArgs,
    #[command(flatten)]
    window: WindowArgs,
    /// Number of play operators. Hysteresis: thresholds by 000 eq 5's spacing over the
    /// window input's range (max − min); inverse: 001 eq 18 over max |y|.
    #[arg(long, default_value_t = 10)]
    operators: usize,
    /// Output offset. Hysteresis: `auto` or `fit` (fitted with the weights and written
    /// as an `output_offset` extension) or a number removed before the fit. Inverse:
    /// `auto` (the mean of the window's first 50 samples) or a number.
    #[arg(long, default_value = "auto", allow_hyphen_values = true)]
    output_offset: String,
    /// Where to write the model file.
    #[arg(long)]
    out_model: PathBuf,
}

/// `identify hysteresis`.
#[derive(Debug, Args)]
pub struct HysteresisArgs {
    #[command(flatten)]
    fit: FitArgs,
    /// How the weights are found: `plain` least squares, `monotone` (q_i ≥ 0 beyond
    /// the first), `regularised` (Tikhonov, λ by generalized cross-validation), or
    /// `auto`: plain unless its weights oscillate (negative weights beyond the first
    /// carry over 5 % of Σ|q|), then monotone.
    #[arg(long, default_value = "auto")]
    weights: String,
    /// The same as `--weights monotone`.
    #[arg(long)]
    nonneg: bool,
    /// Start from this model file: keep its dynamics and extensions, fit y / G(1).
    #[arg(long)]
    model_in: Option<PathBuf>,
    /// Lowest safe input for the model file (default: the recording's minimum).
    #[arg(long, allow_hyphen_values = true)]
    input_min: Option<f64>,
    /// Highest safe input (default: the recording's maximum).
    #[arg(long, allow_hyphen_values = true)]
    input_max: Option<f64>,
}

/// `identify inverse`.
#[derive(Debug, Args)]
pub struct InverseArgs {
    #[command(flatten)]
    fit: FitArgs,
}

fn spinner(message: &str) -> ProgressBar {
    let pb = ProgressBar::new_spinner();
    if let Ok(style) = ProgressStyle::with_template("{spinner} {msg} {elapsed}") {
        pb.set_style(style);
    }
    pb.set_message(message.to_string());
    pb.enable_steady_tick(Duration::from_millis(100));
    pb
}

fn offset(spec: &str, y: &[f64]) -> Result<f64> {
    if spec == "fit" {
        bail!(
            "option `--output-offset`: `fit` is not allowed here (allowed: auto or a finite number)"
        );
    }
    if spec == "auto" {
        let n = y.len().min(50);
        return Ok(y[..n].iter().sum::<f64>() / n as f64);
    }
    spec.parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .with_context(|| {
            format!("option `--output-offset`: `{spec}` is not allowed (allowed: auto or a finite number)")
        })
}

/// Runs `identify`.
pub fn run(cmd: &Command) -> Result<()> {
    match cmd {
        Command::Hysteresis(a) => hysteresis(a),
        Command::Inverse(a) => inverse(a),
        Command::Dynamics(a) => dynamics(a),
    }
}

fn check_operators(n: usize) -> Result<()> {
    if let Err(server::identify::IdentifyError::Option { value, allowed, .. }) =
        server::identify::check_operators(n)
    {
        bail!("option `--operators`: {value} is not allowed (allowed: {allowed})");
    }
    Ok(())
}

/// What both hysteresis fits start from: the recording, its input and output, the window.
type Loaded = (
    server::recording::Recording,
    Vec<f64>,
    Vec<f64>,
    std::ops::Range<usize>,
);

impl FitArgs {
    /// Checks the operator count, reads the recording and resolves the fit window.
    fn load(&self) -> Result<Loaded> {
        check_operators(self.operators)?;
        let (rec, u, y) = self.mapping.read(&self.recording)?;
        let win = self.window.range(&rec)?;
        Ok((rec, u, y, win))
    }
}

fn hysteresis(a: &HysteresisArgs) -> Result<()> {
    let f = &a.fit;
    let (rec, u, y_raw, win) = f.load()?;
    let output_offset: OutputOffset = f
        .output_offset
        .parse()
        .map_err(|e| anyhow::anyhow!("option `--output-offset`: {e}"))?;
    let weights = weights_choice(&a.weights, a.nonneg)?;
    let req = HysteresisRequest {
        operators: f.operators,
        window: win.clone(),
        output_offset,
        weights,
        base: match &a.model_in {
            Some(p) => Some(read_model(p)?),
            None => None,
        },
        input_min: a.input_min,
        input_max: a.input_max,
        input_unit: f.mapping.input_unit.clone(),
        output_unit: f.mapping.output_unit.clone(),
    };
    let pb = spinner("fitting P-I weights");
    let outcome = identify_hysteresis(&rec, &u, &y_raw, &req);
    pb.finish_and_clear();
    let outcome = outcome.context("fitting the P-I weights")?;
    report_hysteresis(&rec, &win, &f.mapping, &outcome);
    write_model(outcome.file, &f.out_model)?;
    say!("wrote {}", f.out_model.display());
    Ok(())
}

/// `--weights`, with `--nonneg` as `monotone` (both given must agree).
fn weights_choice(weights: &str, nonneg: bool) -> Result<WeightsChoice> {
    let choice: WeightsChoice = weights
        .parse()
        .map_err(|e| anyhow::anyhow!("option `--weights`: {e}"))?;
    let monotone = WeightsChoice::Forced(control::identify::WeightsMethod::Monotone);
    match (nonneg, choice) {
        (false, c) => Ok(c),
        (true, WeightsChoice::Auto) => Ok(monotone),
        (true, c) if c == monotone => Ok(c),
        (true, _) => bail!(
            "option `--nonneg`: with `--weights {weights}` is not allowed (allowed: `--nonneg` alone or with `--weights monotone`)"
        ),
    }
}

/// Prints a P-I fit's figures, and its warnings loudly on stderr.
fn report_hysteresis(
    rec: &server::recording::Recording,
    win: &std::ops::Range<usize>,
    mapping: &MappingArgs,
    o: &HysteresisOutcome,
) {
    say!(
        "fit on t = {:.4} .. {:.4} s ({} samples, offset {:.6} {} removed, {}): RMSE {:.3} %, max {:.3} % of the output range",
        rec.time_at_s(win.start),
        rec.time_at_s(win.end - 1),
        win.len(),
        o.offset,
        mapping.output_unit,
        o.offset_source,
        o.fit_rmse_pct,
        o.fit_max_pct
    );
    if let Some(v) = o.validation_rmse_pct {
        say!(
            "validation on t = {:.4} .. {:.4} s ({} samples): RMSE {v:.3} % of the output range",
            rec.time_at_s(win.end),
            rec.time_at_s(rec.len() - 1),
            rec.len() - win.end,
        );
    }
    say!(
        "thresholds: {} operators over the window input's range {:.4} {}; operators start from {}",
        o.file.hysteresis.as_ref().map_or(0, |h| match h {
            HysteresisSpec::PrandtlIshlinskii { thresholds, .. } => thresholds.len(),
            HysteresisSpec::ModifiedPrandtlIshlinskii { thresholds, .. } => thresholds.len(),
        }),
        o.threshold_span,
        mapping.input_unit,
        o.start_source
    );
    let lambda = o
        .lambda
        .map(|l| format!(", lambda {l:.3e}"))
        .unwrap_or_default();
    say!(
        "weights: {}; cond(Φ) {:.3e}{lambda}",
        o.weights_reason,
        o.cond
    );
    for w in &o.warnings {
        eprintln!("piezolab identify hysteresis: WARNING: {w}");
    }
}

fn inverse(a: &InverseArgs) -> Result<()> {
    let f = &a.fit;
    let (rec, v, y_raw, win) = f.load()?;
    let off = offset(&f.output_offset, &y_raw[win.clone()])?;
    let y: Vec<f64> = y_raw.iter().map(|x| x - off).collect();
    let (yw, vw) = (&y[win.clone()], &v[win.clone()]);
    let amplitude = yw.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let r = uniform_thresholds(f.operators, amplitude).context("thresholds")?;
    let pb = spinner("fitting the modified P-I inverse");
    let fit = mpi_least_squares(yw, vw, &r);
    pb.finish_and_clear();
    let fit = fit.context("fitting the direct inverse")?;
    say!(
        "fit on {} samples: RMSE {:.3} %, max {:.3} % of the command range; a1 = {:e}, a2 = {:e}",
        win.len(),
        fit.rmse_pct_of_range,
        fit.max_pct_of_range,
        fit.model.a1(),
        fit.model.a2()
    );
    // The compensator maps desired displacement to command: its input is the output unit.
    let input = InputSpec {
        unit: f.mapping.output_unit.clone(),
        min: yw.iter().copied().fold(f64::INFINITY, f64::min),
        max: yw.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    };
    if range_of(yw) <= 0.0 {
        bail!("the output does not move in the fit window");
    }
    let mut file = new_model_file(rec.sample_rate_hz(), input, &f.mapping.input_unit);
    file.hysteresis = Some(HysteresisSpec::ModifiedPrandtlIshlinskii {
        cubic: fit.model.a1(),
        linear: fit.model.a2(),
        thresholds: fit.model.thresholds().to_vec(),
        weights: fit.model.weights().to_vec(),
    });
    write_model(file, &f.out_model)?;
    say!(
        "wrote {} (a compensator: desired {} in, {} out)",
        f.out_model.display(),
        f.mapping.output_unit,
        f.mapping.input_unit
    );
    Ok(())
}

fn dynamics(a: &DynamicsArgs) -> Result<()> {
    let (rec, u, y) = a.mapping.read(&a.recording)?;
    let others = a.mapping.read_others(&a.recording, &a.other_inputs)?;
    let others: Vec<&[f64]> = others.iter().map(Vec::as_slice).collect();
    let win = a.window.range(&rec)?;
    let req = DynamicsRequest {
        window: win.clone(),
        order: a.order,
        relative_degree: a.relative_degree,
        delay_samples: a.delay_samples,
        max_delay_samples: a.max_delay_samples,
        segment: a.segment,
        band_hz: (a.fmin_hz, a.fmax_hz),
        min_coherence: a.min_coherence,
        base: match &a.model_in {
            Some(p) => Some(read_model(p)?),
            None => None,
        },
        input_unit: a.mapping.input_unit.clone(),
        output_unit: a.mapping.output_unit.clone(),
        method: a.method,
    };
    let pb = spinner("estimating the frequency response and fitting");
    let outcome = identify_dynamics(rec.sample_rate_hz(), &u, &y, &others, &req);
    pb.finish_and_clear();
    let o = outcome.context("identifying the dynamics")?;
    let (f_min, f_max) = o.band_hz;
    say!(
        "H1: {}-sample segments, band {f_min:.3} .. {f_max:.1} Hz, min coherence {:.4}; {} points used",
        o.segment,
        o.min_coherence,
        o.points_used
    );
    say!(
        "fit: order {}, input delay {} samples, max error {:.3} dB / {:.2} deg over the points used, {} poles reflected",
        a.order,
        o.delay_samples,
        o.max_mag_error_db,
        o.max_phase_error_deg,
        o.reflected_poles
    );
    for (c, name) in o.couplings.iter().zip(&a.other_inputs) {
        say!(
            "coupling path from `{name}` (channel {}): delay {} samples, max error {:.3} dB / {:.2} deg over {} points",
            c.channel,
            c.delay_samples,
            c.max_mag_error_db,
            c.max_phase_error_deg,
            c.points_used
        );
    }
    if let Some((u0, y0)) = o.operating_point {
        say!(
            "operating point removed for the fit %: mean input {u0:.6} {}, mean output {y0:.6} {}",
            a.mapping.input_unit,
            a.mapping.output_unit
        );
    }
    for (policy, value) in [("estimated", o.fit_percent.1), ("zero", o.fit_percent.0)] {
        if let Some(v) = value {
            say!(
                "fit % (NRMSE, MATLAB compare) on the window about the operating point, initial state {policy}: {v:.2} %"
            );
        }
    }
    write_model(o.file, &a.out_model)?;
    say!("wrote {}", a.out_model.display());
    Ok(())
}
