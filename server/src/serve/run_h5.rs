//! A run's recording as an HDF5 file (layout: docs/recording-h5.md): the datasets
//! `t, r, u, y` filled from SQLite a chunk at a time, with the run, its model,
//! controller, stage and events as JSON text attributes and its metrics in the group
//! `metrics`.
//!
//! HDF5 cannot be written as a stream (its index points at the data by offset), so a
//! download is built in a file in the data directory's `exports/` folder, opened,
//! unlinked, and sent from disk. Memory stays at one chunk of samples whatever the
//! run's length; the disk holds about 32 bytes a sample (the SQLite recording takes
//! 33) until the download ends. Files a crash left there are removed at start-up
//! ([`clear_exports`]).

use std::path::{Path, PathBuf};

use axum::body::{Body, Bytes};
use tokio::io::AsyncReadExt as _;

use crate::recording::h5::{Attr, Writer};
use crate::serve::error::{ApiError, ApiResult};
use crate::serve::run_meta::{MetricValue, RunMeta};
use crate::serve::stream::{ChunkCursor, RunSource, TimeBase};

/// The folder of the data directory where downloads are built.
pub const EXPORTS_DIR: &str = "exports";

/// Bytes sent per piece of a download.
const PIECE_BYTES: usize = 256 << 10;

fn internal(context: &str) -> impl Fn(crate::recording::WriteError) -> ApiError + '_ {
    move |e| ApiError::internal(context, &e)
}

/// Writes run `src`'s recording and `meta` as HDF5 to `path` (created or truncated).
pub async fn write_file(src: RunSource, path: PathBuf) -> ApiResult<()> {
    let meta = RunMeta::load(&src.pool, src.run_id).await?;
    let (base, n) = TimeBase::of(&src).await?;
    let handle = tokio::runtime::Handle::current();
    // libhdf5 blocks: the file is written off the async workers, the chunks are read
    // on them.
    tokio::task::spawn_blocking(move || write_blocking(&handle, &src, &meta, base, n, &path))
        .await
        .map_err(|e| ApiError::internal("writing an HDF5 recording", &e))?
}

/// The datasets, the attributes, then the samples a chunk at a time: the first `n`
/// stored (a running run goes on storing).
fn write_blocking(
    handle: &tokio::runtime::Handle,
    src: &RunSource,
    meta: &RunMeta,
    base: TimeBase,
    n: u64,
    path: &Path,
) -> ApiResult<()> {
    let context = "writing an HDF5 recording";
    let n = usize::try_from(n).map_err(|e| ApiError::internal(context, &e))?;
    let (out, inp) = (meta.output_unit.as_str(), meta.input_unit.as_str());
    let columns = [("t", "s"), ("r", out), ("u", inp), ("y", out)];
    let writer =
        Writer::create(path, base.fs_hz, base.t0_s, &columns, n).map_err(internal(context))?;
    write_meta(&writer, meta).map_err(internal(context))?;
    let mut cursor = ChunkCursor::new(src.pool.clone(), src.run_id);
    let mut i = 0usize;
    let mut buf = Vec::new();
    while i < n {
        let Some(chunk) = handle.block_on(cursor.next())? else {
            break;
        };
        let chunk = &chunk[..chunk.len().min(n - i)];
        buf.clear();
        buf.extend((0..chunk.len()).map(|j| base.time_s((i + j) as u64)));
        writer.write_slice(0, i, &buf).map_err(internal(context))?;
        let values: [fn(&realtime::Sample) -> f64; 3] = [|s| s.r, |s| s.u_v, |s| s.y];
        for (c, value) in values.into_iter().enumerate() {
            buf.clear();
            buf.extend(chunk.iter().map(value));
            writer
                .write_slice(c + 1, i, &buf)
                .map_err(internal(context))?;
        }
        i += chunk.len();
    }
    if i < n {
        return Err(ApiError::internal(
            context,
            &format!("run {}: {i} samples found of {n} counted", src.run_id),
        ));
    }
    writer.finish().map_err(internal(context))
}

/// The run's attributes and its metrics group.
fn write_meta(w: &Writer, meta: &RunMeta) -> Result<(), crate::recording::WriteError> {
    let text = |v: &serde_json::Value| Attr::Text(v.to_string());
    let run = serde_json::to_value(&meta.run).unwrap_or(serde_json::Value::Null);
    w.set_attr("", "run_id", &Attr::I64(meta.run.id))?;
    w.set_attr("", "run", &text(&run))?;
    w.set_attr("", "model", &Attr::Text(meta.model_json.clone()))?;
    w.set_attr("", "controller", &Attr::Text(meta.config_json.clone()))?;
    w.set_attr("", "stage", &text(&meta.stage))?;
    w.set_attr("", "events", &text(&meta.events))?;
    w.set_attr(
        "",
        "software_version",
        &Attr::Text(meta.run.software_version.clone()),
    )?;
    for (name, value) in meta.metrics() {
        let value = match value {
            MetricValue::I64(i) => Attr::I64(i),
            MetricValue::F64(x) => Attr::F64(x),
        };
        w.set_attr("metrics", &name, &value)?;
    }
    Ok(())
}

/// Run `src`'s recording as HDF5, built in `data_dir`'s exports folder: the body that
/// sends it and its length in bytes.
pub async fn body(src: RunSource, data_dir: &Path) -> ApiResult<(Body, u64)> {
    let context = "building an HDF5 download";
    let dir = data_dir.join(EXPORTS_DIR);
    tokio::fs::create_dir_all(&dir)
        .await
        .map_err(|e| ApiError::internal(context, &e))?;
    let tmp = tempfile::Builder::new()
        .prefix(&format!("run-{}-", src.run_id))
        .suffix(".h5")
        .tempfile_in(&dir)
        .map_err(|e| ApiError::internal(context, &e))?;
    write_file(src, tmp.path().to_owned()).await?;
    let file = tokio::fs::File::open(tmp.path())
        .await
        .map_err(|e| ApiError::internal(context, &e))?;
    let len = file
        .metadata()
        .await
        .map_err(|e| ApiError::internal(context, &e))?
        .len();
    // Unlinked now: the open file is read to its end, and nothing is left behind.
    drop(tmp);
    Ok((Body::from_stream(pieces(file)), len))
}

/// `file` from its start to its end, [`PIECE_BYTES`] at a time; ends after an error.
fn pieces(
    file: tokio::fs::File,
) -> impl futures_util::Stream<Item = Result<Bytes, std::io::Error>> + Send {
    futures_util::stream::unfold(Some(file), |file| async move {
        let mut file = file?;
        let mut buf = vec![0u8; PIECE_BYTES];
        match file.read(&mut buf).await {
            Ok(0) => None,
            Ok(n) => {
                buf.truncate(n);
                Some((Ok(Bytes::from(buf)), Some(file)))
            }
            Err(e) => Some((Err(e), None)),
        }
    })
}

/// Removes the files of `data_dir`'s exports folder (downloads a crash left half
/// built); a missing folder is fine. The number removed.
pub fn clear_exports(data_dir: &Path) -> std::io::Result<usize> {
    let dir = data_dir.join(EXPORTS_DIR);
    let entries = match std::fs::read_dir(&dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(e),
    };
    let mut removed = 0;
    for entry in entries {
        let entry = entry?;
        if entry.file_type()?.is_file() {
            std::fs::remove_file(entry.path())?;
            removed += 1;
        }
    }
    Ok(removed)
}
