//! `piezolab stage limits`: a stage's hard limits, set on the lab machine. The lab
//! server reads them for every run on the stage and has no way to change them, so a
//! request can only run inside them.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use realtime::StageLimits;
use server::serve::{db, limits};

/// `piezolab stage ...`.
#[derive(Debug, Subcommand)]
pub enum StageCommand {
    /// Set, show or clear a stage's hard limits (output range, slew, safe output,
    /// sensor range). Without a value to set, shows them.
    Limits(LimitsArgs),
}

/// Arguments of `piezolab stage limits`.
#[derive(Debug, Args)]
pub struct LimitsArgs {
    /// The lab server's data directory.
    #[arg(long, default_value = "piezolab-data")]
    data: PathBuf,
    /// The stage's id (see GET /api/stages).
    #[arg(long)]
    stage: i64,
    /// Lowest output the amplifier may be driven to, V.
    #[arg(long, allow_negative_numbers = true, requires_all = ["u_max", "slew_v_per_s"])]
    u_min: Option<f64>,
    /// Highest output, V.
    #[arg(long, allow_negative_numbers = true, requires_all = ["u_min", "slew_v_per_s"])]
    u_max: Option<f64>,
    /// Fastest change of the output, V/s.
    #[arg(long, requires_all = ["u_min", "u_max"])]
    slew_v_per_s: Option<f64>,
    /// The output a run leaves the stage at, V (default: 0 V if inside the range, else
    /// the bound nearest to it).
    #[arg(long, allow_negative_numbers = true, requires = "u_min")]
    safe_output_v: Option<f64>,
    /// The sensor's lowest reading (output unit); a reading outside the sensor range
    /// ends the run.
    #[arg(long, allow_negative_numbers = true, requires_all = ["y_max", "u_min"])]
    y_min: Option<f64>,
    /// The sensor's highest reading (output unit).
    #[arg(long, allow_negative_numbers = true, requires_all = ["y_min", "u_min"])]
    y_max: Option<f64>,
    /// Remove the stage's hard limits (then the server refuses device runs on it).
    #[arg(long, conflicts_with_all = ["u_min", "u_max", "slew_v_per_s"])]
    clear: bool,
}

/// Runs a `stage` subcommand.
pub fn run(cmd: &StageCommand) -> Result<()> {
    let StageCommand::Limits(a) = cmd;
    let rt = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    rt.block_on(async {
        let pool = db::open(&a.data)
            .await
            .with_context(|| format!("opening the lab database in {}", a.data.display()))?;
        if a.clear {
            let had = limits::clear(&pool, a.stage).await?;
            say!(
                "stage {}: hard limits {}",
                a.stage,
                if had { "cleared" } else { "were not set" }
            );
            return Ok(());
        }
        if let (Some(u_min_v), Some(u_max_v), Some(slew_v_per_s)) =
            (a.u_min, a.u_max, a.slew_v_per_s)
        {
            let l = StageLimits {
                u_min_v,
                u_max_v,
                slew_v_per_s,
                safe_output_v: a.safe_output_v,
                y_range: a.y_min.zip(a.y_max),
            };
            let by = format!("piezolab stage limits (pid {})", std::process::id());
            limits::store(&pool, a.stage, l, &by).await?;
        }
        match limits::load(&pool, a.stage).await? {
            Some(l) => say!("stage {}: {}", a.stage, describe(&l)),
            None => bail!("stage {}: no hard limits set", a.stage),
        }
        Ok(())
    })
}

fn describe(l: &StageLimits) -> String {
    let safe = l
        .safe_output_v
        .map_or("0 V or the nearest bound".to_owned(), |v| format!("{v} V"));
    let sensor = l
        .y_range
        .map_or("none".to_owned(), |(lo, hi)| format!("[{lo}, {hi}]"));
    format!(
        "output [{}, {}] V, slew {} V/s, safe output {safe}, sensor range {sensor}",
        l.u_min_v, l.u_max_v, l.slew_v_per_s
    )
}
