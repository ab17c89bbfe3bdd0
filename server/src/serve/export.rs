//! A run's recording written to a file, in any download format: what `piezolab export`
//! does. CSV, JSON and MAT are the streamed download's bytes, written as they come;
//! HDF5 is built in place ([`crate::serve::run_h5`]).

use std::path::Path;

use futures_util::StreamExt as _;
use sqlx::SqlitePool;
use tokio::io::AsyncWriteExt as _;

use crate::serve::error::{ApiError, ApiResult};
use crate::serve::stream::{self, Format};
use crate::serve::{run_h5, runs};

/// Writes run `id` of the lab database `pool` (in `data_dir`) to `path` (created or
/// truncated) as `format`; 404 when there is no such run.
pub async fn write(
    pool: &SqlitePool,
    data_dir: &Path,
    id: i64,
    format: Format,
    path: &Path,
) -> ApiResult<()> {
    let src = runs::run_source(pool, id).await?;
    if format == Format::H5 {
        return run_h5::write_file(src, path.to_owned()).await;
    }
    let context = "writing a recording";
    let io = |e: std::io::Error| ApiError::internal(context, &e);
    let response = stream::download(src, format, "run", data_dir).await?;
    let file = tokio::fs::File::create(path).await.map_err(io)?;
    let mut out = tokio::io::BufWriter::new(file);
    let mut pieces = response.into_body().into_data_stream();
    while let Some(piece) = pieces.next().await {
        let piece = piece.map_err(|e| ApiError::internal(context, &e))?;
        out.write_all(&piece).await.map_err(io)?;
    }
    out.flush().await.map_err(io)
}
