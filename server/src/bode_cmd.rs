//! `piezolab bode`: the Bode plot of a model's linear part, with the frequency response
//! measured from a recording (H1) beside it when one is given.

use anyhow::{Context, Result, bail};
use clap::Args;
use control::metrics::h1_estimate;
use server::bode_plot::{Curve, bode_svg, measured_points, model_curve};
use std::path::PathBuf;

use crate::cli_common::{MappingArgs, default_segment, read_model};

/// Arguments of `piezolab bode`.
#[derive(Debug, Args)]
pub struct BodeArgs {
    /// The model file.
    #[arg(long)]
    model: PathBuf,
    /// A recording whose measured response (H1, u → y) is drawn beside the model's.
    #[arg(long)]
    recording: Option<PathBuf>,
    #[command(flatten)]
    mapping: MappingArgs,
    /// Samples per H1 segment (Hann, 50 % overlap); default: the largest power of two
    /// that gives at least 8 segments, at most 65536.
    #[arg(long)]
    segment: Option<usize>,
    /// Lowest frequency of the model curve, Hz (default 0.1 Hz or the H1 resolution).
    #[arg(long)]
    fmin_hz: Option<f64>,
    /// Highest frequency, Hz (default: Nyquist).
    #[arg(long)]
    fmax_hz: Option<f64>,
    /// Where to write the SVG.
    #[arg(long)]
    out: PathBuf,
}

/// Runs `bode`.
pub fn run(a: &BodeArgs) -> Result<()> {
    let model = read_model(&a.model)?;
    let fs = model.sample_rate_hz();
    let nyquist = fs / 2.0;
    let mut curves = Vec::new();
    let mut f_lo = a.fmin_hz.unwrap_or(0.1);
    if let Some(path) = &a.recording {
        let (rec, u, y) = a.mapping.read(path)?;
        if (rec.sample_rate_hz() - fs).abs() > 1e-6 * fs {
            bail!(
                "the recording is sampled at {} Hz and the model at {fs} Hz (allowed: the same rate)",
                rec.sample_rate_hz()
            );
        }
        let seg = a
            .segment
            .unwrap_or_else(|| default_segment(u.len(), 1 << 16));
        let frf = h1_estimate(&u, &y, fs, seg).context("estimating the frequency response (H1)")?;
        let min_coh = 0.8;
        let measured = measured_points(&frf, min_coh);
        say!(
            "H1: {} segments of {seg} samples, {} of {} bins with coherence >= {min_coh}",
            u.len().saturating_sub(seg) / (seg / 2) + 1,
            measured.len(),
            frf.freqs_hz.len().saturating_sub(1)
        );
        if a.fmin_hz.is_none() {
            f_lo = f_lo.max(fs / seg as f64);
        }
        curves.push(Curve {
            label: format!("measured (H1, coherence >= {min_coh})"),
            points: measured,
            measured: true,
        });
    }
    let f_hi = a.fmax_hz.unwrap_or(nyquist).min(nyquist * 0.999);
    if !(f_lo > 0.0 && f_hi > f_lo) {
        bail!(
            "options `--fmin-hz`/`--fmax-hz`: {f_lo} .. {f_hi} Hz is not allowed (allowed: 0 < fmin < fmax <= {nyquist} Hz)"
        );
    }
    curves.push(model_curve(&model, f_lo, f_hi)?);
    let title = format!("Bode: {}", a.model.display());
    let svg = bode_svg(&title, &curves)?;
    std::fs::write(&a.out, svg).with_context(|| format!("writing {}", a.out.display()))?;
    say!("wrote {}", a.out.display());
    Ok(())
}
