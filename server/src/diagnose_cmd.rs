//! `piezolab diagnose`: where a model and a recording differ, which left-out physics
//! explains it, fitted and proven on held-out samples; writes the report
//! (`piezolab.diagnosis/1`) and the augmented model.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use server::diagnosis;

use crate::cli_common::{MappingArgs, read_model};

/// Arguments of `piezolab diagnose`.
#[derive(Debug, Args)]
pub struct DiagnoseArgs {
    /// The model file (`piezolab.model/1`).
    #[arg(long)]
    model: PathBuf,
    /// The recording (.csv, .mat, .json or .h5) at the model's sample rate.
    #[arg(long)]
    recording: PathBuf,
    #[command(flatten)]
    mapping: MappingArgs,
    /// Where to write the report (`piezolab.diagnosis/1`, JSON).
    #[arg(long)]
    report: PathBuf,
    /// Where to write the model with the findings added.
    #[arg(long)]
    out_model: Option<PathBuf>,
    /// Another actuator's command column (repeat for each, in channel order 1, 2, …):
    /// the finder looks for the part of the output that follows it (`cross_coupling`).
    #[arg(long = "other-input")]
    other_inputs: Vec<String>,
    /// The recording is a closed loop's (its command is the controller's answer to
    /// the stage); assumed when the recording has a reference column `r`.
    #[arg(long)]
    closed_loop: bool,
}

/// Runs `diagnose`.
pub fn run(a: &DiagnoseArgs) -> Result<()> {
    let model = read_model(&a.model)?;
    let (rec, u, y) = a.mapping.read(&a.recording)?;
    let others = a.mapping.read_others(&a.recording, &a.other_inputs)?;
    let others: Vec<&[f64]> = others.iter().map(Vec::as_slice).collect();
    let pb = ProgressBar::new(100);
    if let Ok(style) = ProgressStyle::with_template("{bar:30} {percent:>3} % {msg} {elapsed}") {
        pb.set_style(style);
    }
    pb.set_message("trying the candidate effects");
    // A run's recording carries its reference: the loop's own.
    let has_reference = a.mapping.has_column(&a.recording, "r");
    let closed_loop = a.closed_loop || has_reference;
    if has_reference {
        pb.println("closed-loop recording (it carries the reference `r`)");
    }
    let d = diagnosis::run(
        &model,
        rec.sample_rate_hz(),
        (&u, &y),
        &others,
        closed_loop,
        &mut |p| pb.set_position((p * 100.0) as u64),
    );
    pb.finish_and_clear();
    let d = d.context("diagnosing the model against the recording")?;
    let unit = model.file().output.unit.clone();
    let report = diagnosis::report(&d, &model, y.len(), closed_loop);
    std::fs::write(&a.report, serde_json::to_string_pretty(&report)? + "\n")
        .with_context(|| format!("writing the report {}", a.report.display()))?;
    if d.mismatch {
        say!(
            "mismatch: held-out RMSE {:.4} {unit} -> {:.4} {unit} (sensor noise {:.4} {unit})",
            d.rmse_before,
            d.rmse_after,
            d.noise_rms
        );
        for (i, f) in d.findings.iter().enumerate() {
            say!("{}. {}: {}", i + 1, f.effect, f.explanation);
        }
    } else {
        say!(
            "no significant mismatch: the residual ({:.4} {unit} RMS held out) is at the sensor's noise ({:.4} {unit}) or no candidate explains 10 % of it, and it is white",
            d.rmse_before,
            d.noise_rms
        );
    }
    for r in &d.rejected {
        say!("rejected: {}", r.explanation());
    }
    if let Some(path) = &a.out_model {
        std::fs::write(path, d.model.to_json() + "\n")
            .with_context(|| format!("writing the model {}", path.display()))?;
        say!("wrote {}", path.display());
    }
    say!("wrote {}", a.report.display());
    Ok(())
}
