//! `piezolab simulate`: a model's output for a recorded input, written as a recording.

use anyhow::{Context, Result};
use clap::Args;
use server::recording::{Column, Recording, write_recording};
use std::path::PathBuf;

use crate::cli_common::{InputMappingArgs, read_model};

/// Arguments of `piezolab simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// The model file.
    #[arg(long)]
    model: PathBuf,
    /// The recording with the input (.csv, .mat, .json or .h5).
    #[arg(long)]
    input: PathBuf,
    #[command(flatten)]
    mapping: InputMappingArgs,
    /// Where to write `t, u, y` (.csv, .mat, .json or .h5).
    #[arg(long)]
    out: PathBuf,
    /// Another actuator's command column (repeat for each, channel 1 first): it drives
    /// the model's `cross_coupling` paths of that channel (absent: those run at 0).
    #[arg(long = "other-input")]
    other_inputs: Vec<String>,
}

/// Runs `simulate`.
pub fn run(a: &SimulateArgs) -> Result<()> {
    let model = read_model(&a.model)?;
    let (sample_rate_hz, t0_s, u) = a.mapping.read(&a.input)?;
    let fs = model.sample_rate_hz();
    if (sample_rate_hz - fs).abs() > 1e-6 * fs {
        anyhow::bail!(
            "the recording is sampled at {sample_rate_hz} Hz and the model at {fs} Hz (allowed: the same rate)"
        );
    }
    let others = a
        .other_inputs
        .iter()
        .map(|name| a.mapping.read_column(&a.input, name))
        .collect::<Result<Vec<Vec<f64>>>>()?;
    let others: Vec<&[f64]> = others.iter().map(Vec::as_slice).collect();
    // Without other inputs the paths run at 0, as in the realtime loop.
    let y = if others.is_empty() {
        model.simulate(&u)
    } else {
        model.simulate_with_inputs(&u, &others)
    }
    .context("simulating the model")?;
    let out = Recording::new(
        sample_rate_hz,
        t0_s,
        vec![
            Column::new(
                a.mapping.input_column.as_str(),
                a.mapping.input_unit.as_str(),
                u,
            ),
            Column::new("y", model.file().output.unit.as_str(), y),
        ],
    )
    .context("the simulated recording")?;
    write_recording(&out, &a.out, Some("t"))
        .with_context(|| format!("writing {}", a.out.display()))?;
    Ok(())
}
