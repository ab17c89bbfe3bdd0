//! `piezolab tune` and `piezolab retune`: a controller's gains searched on the
//! closed-loop simulation of a model, subject to margins on its linear chain; the
//! table of the best candidates, the controller file with the pick, and the report.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use api::tune::{TuneMetric, TuneReport};
use clap::Args;
use control::controller_config::ControllerConfig;
use control::reference::Reference;
use indicatif::{ProgressBar, ProgressStyle};
use server::tuning::{self, TuneRequest};

use crate::cli_common::read_model;

/// What both commands take besides the model and the controller.
#[derive(Debug, Args)]
pub struct SearchArgs {
    /// A reference to track (repeat for several), e.g. `sine:amp_um=2,freq_hz=10,offset_um=5`
    /// in the model's output unit (default: sines at 1, 10 and 20 Hz over the middle
    /// 60 % of the output the model reaches).
    #[arg(long = "reference")]
    references: Vec<String>,
    /// Length of each reference's run, s (default: for a sine, one period of settling
    /// and one measured, at least 0.3 s; else 1 s).
    #[arg(long)]
    duration_s: Option<f64>,
    /// Settling at the start of each run, left out of the metric, s.
    #[arg(long)]
    settle_s: Option<f64>,
    /// What is minimised over the references: `rmse` or `maxe`.
    #[arg(long, default_value = "rmse")]
    metric: TuneMetric,
    /// Smallest gain margin on the model's linear chain, dB.
    #[arg(long, default_value_t = 6.0)]
    min_gm_db: f64,
    /// Smallest phase margin on the model's linear chain, degrees.
    #[arg(long, default_value_t = 45.0)]
    min_pm_deg: f64,
    /// The sensor's noise, output unit RMS, added to the simulated readings so that a
    /// candidate that amplifies it pays for it (default 0; `retune` takes it from
    /// `--diagnosis`).
    #[arg(long)]
    sensor_noise_rms: Option<f64>,
    /// Where to write the controller file with the tuned gains.
    #[arg(long)]
    out: PathBuf,
    /// Where to write the report (`piezolab.tune-report/1`, JSON).
    #[arg(long)]
    report: Option<PathBuf>,
}

/// Arguments of `piezolab tune`.
#[derive(Debug, Args)]
pub struct TuneArgs {
    /// The model the gains are tuned on (`piezolab.model/1`).
    #[arg(long)]
    model: PathBuf,
    /// The controller whose gains are searched (`piezolab.controller/1`); its parts
    /// and bounds are kept.
    #[arg(long)]
    controller: PathBuf,
    #[command(flatten)]
    search: SearchArgs,
}

/// Arguments of `piezolab retune`.
#[derive(Debug, Args)]
pub struct RetuneArgs {
    /// The augmented model `piezolab diagnose --out-model` wrote.
    #[arg(long)]
    model: PathBuf,
    /// The controller in use, designed on the model before the diagnosis.
    #[arg(long)]
    controller: PathBuf,
    /// The diagnosis report (`diagnose --report`): its estimate of the sensor's noise
    /// is added to the simulations unless `--sensor-noise-rms` is given.
    #[arg(long)]
    diagnosis: Option<PathBuf>,
    #[command(flatten)]
    search: SearchArgs,
}

/// Runs `tune`.
pub fn run(a: &TuneArgs) -> Result<()> {
    let noise = a.search.sensor_noise_rms.unwrap_or(0.0);
    search(&a.model, &a.controller, &a.search, noise, false).map(|_| ())
}

/// Runs `retune`: the controller built on the augmented model (its internal model
/// takes every linear finding in), then its gains tuned there; the gains in use stay
/// eligible below the margins, so a retune changes them only for better.
///
/// A diagnosis that names no missing physics leaves nothing to retune on: the
/// controller is written out as it is (the dashboard's "Accept and retune" is off
/// then too). Measured with `scripts/retune_proof.py --sim`: on the stage with a
/// concealed 1 kHz mode, which the closed-loop run does not show, gains searched on
/// the nominal model were 8-31 % worse on the stage.
pub fn retune(a: &RetuneArgs) -> Result<()> {
    let diagnosis = match &a.diagnosis {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading the diagnosis {}", path.display()))?;
            let d: api::diagnosis::DiagnosisReport = serde_json::from_str(&text)
                .with_context(|| format!("in the diagnosis {}", path.display()))?;
            Some(d)
        }
        None => None,
    };
    if let Some(d) = &diagnosis
        && d.findings.iter().all(|f| f.extension.is_none())
    {
        let text = std::fs::read_to_string(&a.controller)
            .with_context(|| format!("reading the controller file {}", a.controller.display()))?;
        ControllerConfig::from_json(&text)
            .with_context(|| format!("in the controller file {}", a.controller.display()))?;
        std::fs::write(&a.search.out, text)
            .with_context(|| format!("writing the controller {}", a.search.out.display()))?;
        say!(
            "the diagnosis names no missing physics: the controller is kept as it is (piezolab tune searches gains on any model); wrote {}",
            a.search.out.display()
        );
        return Ok(());
    }
    let noise = match (a.search.sensor_noise_rms, &diagnosis) {
        (Some(v), _) => v,
        (None, Some(d)) => d.noise_rms_um,
        (None, None) => 0.0,
    };
    let report = search(&a.model, &a.controller, &a.search, noise, true)?;
    if let (Some(own), Some(best)) = (report.base.cost, report.best.and_then(|b| b.cost)) {
        say!(
            "on the augmented model: {own:.5} {u} with the gains in use, {best:.5} {u} retuned ({:.0} % lower)",
            100.0 * (1.0 - best / own),
            u = report.unit
        );
    }
    Ok(())
}

/// The search of both commands; `keep_own`: the controller's gains stay eligible
/// below the margins (a retune keeps the gains in use unless others do better).
fn search(
    model: &Path,
    controller: &Path,
    a: &SearchArgs,
    noise: f64,
    keep_own: bool,
) -> Result<TuneReport> {
    let model = read_model(model)?;
    let text = std::fs::read_to_string(controller)
        .with_context(|| format!("reading the controller file {}", controller.display()))?;
    let base = ControllerConfig::from_json(&text)
        .with_context(|| format!("in the controller file {}", controller.display()))?;
    let references = a
        .references
        .iter()
        .map(|s| {
            s.parse::<Reference>()
                .map_err(|e| anyhow::anyhow!("option `--reference` `{s}`: {e}"))
        })
        .collect::<Result<Vec<_>>>()?;
    let req = TuneRequest {
        references,
        duration_s: a.duration_s,
        settle_s: a.settle_s,
        metric: a.metric,
        min_gm_db: a.min_gm_db,
        min_pm_deg: a.min_pm_deg,
        sensor_noise_rms: noise,
        keep_own,
    };
    let pb = ProgressBar::new(100);
    if let Ok(style) = ProgressStyle::with_template("{bar:30} {percent:>3} % {msg} {elapsed}") {
        pb.set_style(style);
    }
    pb.set_message("closed-loop simulations on all cores");
    let found = tuning::run(&model, &base, &req, &mut |p| {
        pb.set_position((p * 100.0) as u64)
    });
    pb.finish_and_clear();
    let (report, file) = found.context("tuning the controller on the model")?;
    say!("{}", tuning::table(&report));
    if let Some(path) = &a.report {
        std::fs::write(path, serde_json::to_string_pretty(&report)? + "\n")
            .with_context(|| format!("writing the report {}", path.display()))?;
        say!("wrote {}", path.display());
    }
    let Some(file) = file else {
        let m = |v: Option<f64>| v.map_or("none".to_owned(), |v| format!("{v:.1}"));
        bail!(
            "no candidate has GM >= {} dB and PM >= {} deg on the model's linear chain (the controller's own gains: GM {} dB, PM {} deg); lower --min-gm-db or --min-pm-deg, or change the controller's structure",
            a.min_gm_db,
            a.min_pm_deg,
            m(report.base.gm_db),
            m(report.base.pm_deg)
        );
    };
    std::fs::write(&a.out, file.to_json() + "\n")
        .with_context(|| format!("writing the controller {}", a.out.display()))?;
    say!("wrote {}", a.out.display());
    Ok(report)
}
