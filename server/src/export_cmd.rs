//! `piezolab export`: a run's recording read from the lab database in the data
//! directory and written to a file as CSV, JSON, MAT v5 or HDF5
//! ([`server::serve::export`]): the same bytes (HDF5: the same datasets and
//! attributes) that `GET /api/runs/{id}/recording?format=` sends. The file appears whole or not at all: it is written beside `--out` under a
//! temporary name, then renamed.

use std::path::PathBuf;

use anyhow::{Context, Result, anyhow, bail};
use clap::Args;
use server::serve::stream::Format;
use server::serve::{db, export};

/// Arguments of `piezolab export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The run's id (see GET /api/runs).
    #[arg(long)]
    run: i64,
    /// csv, json, mat or h5 (default: the extension of `--out`; `.hdf5` is h5).
    #[arg(long)]
    format: Option<String>,
    /// The lab server's data directory.
    #[arg(long, default_value = "piezolab-data")]
    data: PathBuf,
    /// The file to write (replaced once the new one is complete).
    #[arg(long)]
    out: PathBuf,
}

/// The format `--format` names, else the one `--out`'s extension names.
fn format_of(a: &ExportArgs) -> Result<Format> {
    if let Some(name) = &a.format {
        return Format::from_name(name).ok_or_else(|| {
            anyhow!(
                "option `--format`: `{name}` is not allowed (allowed: {})",
                Format::NAMES
            )
        });
    }
    let ext = a
        .out
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let name = if ext == "hdf5" { "h5" } else { ext.as_str() };
    Format::from_name(name).ok_or_else(|| {
        anyhow!(
            "option `--out`: extension `{ext}` names no format; give `--format` (allowed: {})",
            Format::NAMES
        )
    })
}

/// Runs `piezolab export`.
pub fn run(a: &ExportArgs) -> Result<()> {
    let format = format_of(a)?;
    if !a.data.join(db::DB_FILE).is_file() {
        bail!(
            "option `--data`: no lab database ({}) in {}",
            db::DB_FILE,
            a.data.display()
        );
    }
    let dir = match a.out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_owned(),
        _ => PathBuf::from("."),
    };
    let tmp = tempfile::Builder::new()
        .prefix(".piezolab-export-")
        .permissions(std::os::unix::fs::PermissionsExt::from_mode(0o644))
        .tempfile_in(&dir)
        .with_context(|| format!("creating a file in {}", dir.display()))?;
    let rt = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    rt.block_on(async {
        let pool = db::open(&a.data)
            .await
            .with_context(|| format!("opening the lab database in {}", a.data.display()))?;
        let written = export::write(&pool, &a.data, a.run, format, tmp.path()).await;
        pool.close().await;
        written.map_err(|e| anyhow!(e.body.error))
    })?;
    tmp.persist(&a.out)
        .with_context(|| format!("writing {}", a.out.display()))?;
    say!(
        "piezolab export: run {} written to {} ({})",
        a.run,
        a.out.display(),
        format.name()
    );
    Ok(())
}
