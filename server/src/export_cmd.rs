//! `piezolab export`: a run's recording read from the lab database in the data
//! directory and written to a file as CSV, JSON, MAT v5 or HDF5: the same bytes (HDF5:
//! the same datasets and attributes) that `GET /api/runs/{id}/recording?format=`
//! sends. The file appears whole or not at all: it is written beside `--out` under a
//! temporary name, then renamed.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use clap::Args;
use futures_util::StreamExt as _;
use server::serve::error::ApiError;
use server::serve::stream::Format;
use server::serve::{db, run_h5, runs, stream};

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

fn api(e: ApiError) -> anyhow::Error {
    anyhow!(e.body.error)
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
        let src = runs::run_source(&pool, a.run).await.map_err(api)?;
        let written = match format {
            Format::H5 => run_h5::write_file(src, tmp.path().to_owned())
                .await
                .map_err(api),
            streamed => write_streamed(src, streamed, &a.data, tmp.as_file()).await,
        };
        pool.close().await;
        written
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

/// The streamed download of `src` in `format`, written to `file`.
async fn write_streamed(
    src: stream::RunSource,
    format: Format,
    data: &Path,
    file: &std::fs::File,
) -> Result<()> {
    let response = stream::download(src, format, "run", data)
        .await
        .map_err(api)?;
    let mut out = std::io::BufWriter::new(file);
    let mut pieces = response.into_body().into_data_stream();
    while let Some(piece) = pieces.next().await {
        let piece = piece.map_err(|e| anyhow!("reading the recording: {e}"))?;
        out.write_all(&piece).context("writing the recording")?;
    }
    out.flush().context("writing the recording")?;
    Ok(())
}
