//! Uploaded recordings: a CSV (with a column mapping) or a MATLAB `.mat` file sent
//! as the request body, checked by the same readers as the command line, stored
//! column-major; downloaded again as CSV, JSON or `.mat`.

use api::lab::{ColumnOut, Page, RecordingOut};
use axum::Json;
use axum::body::Bytes;
use axum::extract::{Path, RawQuery, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use sqlx::Row;
use sqlx::sqlite::SqliteRow;

use crate::recording::{Column, Mapping, Recording};
use crate::serve::AppState;
use crate::serve::body;
use crate::serve::db::NOW;
use crate::serve::error::{ApiError, ApiResult};

/// The formats an upload reads.
#[derive(Debug, Clone, Copy, utoipa::ToSchema)]
#[schema(rename_all = "lowercase")]
pub enum UploadFormat {
    /// Text with a header row.
    Csv,
    /// MATLAB level 5.
    Mat,
}

/// The query of an upload: the file's format and which columns hold what.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct UploadQuery {
    name: String,
    format: String,
    #[serde(default)]
    stage_id: Option<i64>,
    /// The time column; absent → `sample_rate_hz` is needed.
    #[serde(default)]
    time: Option<String>,
    #[serde(default)]
    sample_rate_hz: Option<f64>,
    input: String,
    output: String,
    #[serde(default)]
    input_unit: Option<String>,
    #[serde(default)]
    output_unit: Option<String>,
}

fn recording_row(r: &SqliteRow) -> ApiResult<RecordingOut> {
    let columns: String = r.try_get("columns_json")?;
    let columns: Vec<ColumnOut> = serde_json::from_str(&columns)
        .map_err(|e| ApiError::internal("reading a recording's columns", &e))?;
    Ok(RecordingOut {
        id: r.try_get("id")?,
        stage_id: r.try_get("stage_id")?,
        name: r.try_get("name")?,
        source_format: r.try_get("source_format")?,
        sample_rate_hz: r.try_get("sample_rate_hz")?,
        t0_s: r.try_get("t0_s")?,
        n_samples: r.try_get("n_samples")?,
        columns,
        created_at: r.try_get("created_at")?,
    })
}

const COLUMNS: &str =
    "id, stage_id, name, source_format, sample_rate_hz, t0_s, n_samples, columns_json, created_at";

/// Stores a recording sent as the body: `?name=&format=csv|mat&time=t&input=u&output=y`
/// (or `sample_rate_hz=` instead of `time`), optional `input_unit`, `output_unit`, `stage_id`.
#[utoipa::path(post, path = "/api/recordings",
    params(("name" = String, Query, min_length = 1, max_length = 100, pattern = "[^\\t\\n\\x0B\\f\\r \\u0085\\u00A0\\u1680\\u2000-\\u200A\\u2028\\u2029\\u202F\\u205F\\u3000]", description = "1-100 characters"),
        ("format" = UploadFormat, Query, description = "the body's format"),
        ("time" = Option<String>, Query, description = "the time column (or give `sample_rate_hz`)"),
        ("sample_rate_hz" = Option<f64>, Query, exclusive_minimum = 0.0, description = "the sample rate, Hz, when there is no time column"),
        ("input" = String, Query, description = "the input column"), ("output" = String, Query, description = "the output column"),
        ("input_unit" = Option<String>, Query, description = "default V"), ("output_unit" = Option<String>, Query, description = "default um"),
        ("stage_id" = Option<i64>, Query, description = "the stage it was recorded on")),
    request_body(description = "the CSV text or the .mat file", content(("text/csv"), ("application/octet-stream"))),
    responses((status = 201, body = RecordingOut),
        (status = 422, description = "the file does not read with this mapping, neither or both of `time` and `sample_rate_hz`, or `stage_id` names no stage", body = api::lab::ErrorBody)))]
pub async fn upload_recording(
    State(s): State<AppState>,
    RawQuery(q): RawQuery,
    bytes: Bytes,
) -> ApiResult<(StatusCode, Json<RecordingOut>)> {
    let query: UploadQuery = body::query(q.as_deref())?;
    let name = body::name("name", &query.name)?;
    let mut mapping = match (&query.time, query.sample_rate_hz) {
        (Some(t), None) => Mapping::time_column(t, &query.input, &query.output),
        (None, Some(fs)) if fs.is_finite() && fs > 0.0 => {
            Mapping::sample_rate(fs, &query.input, &query.output)
        }
        _ => {
            return Err(ApiError::field(
                StatusCode::UNPROCESSABLE_ENTITY,
                "time",
                "give the time column (`time=`) or the sample rate (`sample_rate_hz=`), not both"
                    .to_owned(),
                "time=NAME, or sample_rate_hz > 0",
            ));
        }
    };
    mapping = mapping.with_units(
        query.input_unit.as_deref().unwrap_or("V"),
        query.output_unit.as_deref().unwrap_or("um"),
    );
    // Parsing a large file is CPU work: keep it off the async workers.
    let format = query.format.clone();
    let parsed =
        tokio::task::spawn_blocking(move || match format.as_str() {
            "csv" => crate::recording::csv::read(&bytes, &mapping)
                .map_err(|e| ApiError::invalid("body", &e)),
            "mat" => crate::recording::mat::read(&bytes, &mapping)
                .map_err(|e| ApiError::invalid("body", &e)),
            other => Err(ApiError::field(
                StatusCode::BAD_REQUEST,
                "format",
                format!("query `format`: `{other}` is not allowed"),
                "csv, mat",
            )),
        })
        .await
        .map_err(|e| ApiError::internal("parsing an upload", &e))??;
    if let Some(id) = query.stage_id {
        let found: Option<i64> = sqlx::query_scalar("SELECT id FROM stages WHERE id = ?")
            .bind(id)
            .fetch_optional(&s.db)
            .await?;
        if found.is_none() {
            return Err(ApiError::field(
                StatusCode::UNPROCESSABLE_ENTITY,
                "stage_id",
                format!("query `stage_id`: no stage with id {id}"),
                "the id of an existing stage",
            ));
        }
    }
    let columns: Vec<ColumnOut> = parsed
        .columns()
        .iter()
        .map(|c| ColumnOut {
            name: c.name().to_owned(),
            unit: c.unit().to_owned(),
        })
        .collect();
    let mut data = Vec::with_capacity(parsed.len() * parsed.columns().len() * 8);
    for c in parsed.columns() {
        for v in c.values() {
            data.extend_from_slice(&v.to_le_bytes());
        }
    }
    let row = sqlx::query(&format!(
        "INSERT INTO recordings (id, stage_id, name, source_format, sample_rate_hz, t0_s, n_samples, columns_json, data, created_at) \
         VALUES ({fresh}, ?, ?, ?, ?, ?, ?, ?, ?, {NOW}) RETURNING {COLUMNS}",
        fresh = crate::serve::db::fresh_id(crate::serve::db::Fresh::Recordings)
    ))
    .bind(query.stage_id)
    .bind(name)
    .bind(&query.format)
    .bind(parsed.sample_rate_hz())
    .bind(parsed.t0_s())
    .bind(parsed.len() as i64)
    .bind(serde_json::to_string(&columns).unwrap_or_default())
    .bind(data)
    .fetch_one(&s.db)
    .await?;
    Ok((StatusCode::CREATED, Json(recording_row(&row)?)))
}

/// Lists recordings (without their data).
#[utoipa::path(get, path = "/api/recordings", params(("limit" = Option<i64>, Query, minimum = 1, maximum = 500, description = "items per page (default 50)"), ("offset" = Option<i64>, Query, minimum = 0, description = "items to skip (default 0)")),
    responses((status = 200, body = Page<RecordingOut>)))]
pub async fn list_recordings(
    State(s): State<AppState>,
    RawQuery(q): RawQuery,
) -> ApiResult<Json<Page<RecordingOut>>> {
    crate::serve::resources::page(
        &s,
        q.as_deref(),
        "SELECT COUNT(*) FROM recordings",
        &format!("SELECT {COLUMNS} FROM recordings ORDER BY id"),
        recording_row,
    )
    .await
}

/// One recording's description.
#[utoipa::path(get, path = "/api/recordings/{id}", params(("id" = i64, Path, description = "the recording's id")),
    responses((status = 200, body = RecordingOut), (status = 404, description = "no recording has this id", body = api::lab::ErrorBody)))]
pub async fn get_recording(
    State(s): State<AppState>,
    Path(id): Path<i64>,
) -> ApiResult<Json<RecordingOut>> {
    let row = sqlx::query(&format!("SELECT {COLUMNS} FROM recordings WHERE id = ?"))
        .bind(id)
        .fetch_optional(&s.db)
        .await?
        .ok_or_else(|| ApiError::not_found("recording", id))?;
    Ok(Json(recording_row(&row)?))
}

/// Deletes a recording.
#[utoipa::path(delete, path = "/api/recordings/{id}", params(("id" = i64, Path, description = "the recording's id")),
    responses((status = 204, description = "deleted"), (status = 404, description = "no recording has this id", body = api::lab::ErrorBody)))]
pub async fn delete_recording(
    State(s): State<AppState>,
    Path(id): Path<i64>,
) -> ApiResult<StatusCode> {
    crate::serve::resources::delete_by_id(&s, "recordings", "recording", id).await
}

/// A stored recording, rebuilt.
pub async fn load(s: &AppState, id: i64) -> ApiResult<Recording> {
    let row = sqlx::query("SELECT * FROM recordings WHERE id = ?")
        .bind(id)
        .fetch_optional(&s.db)
        .await?
        .ok_or_else(|| ApiError::not_found("recording", id))?;
    let meta = recording_row(&row)?;
    let data: Vec<u8> = row.try_get("data")?;
    let n = meta.n_samples as usize;
    if data.len() != n * 8 * meta.columns.len() {
        return Err(ApiError::internal(
            "reading a recording",
            &"its data has the wrong length",
        ));
    }
    let columns = meta
        .columns
        .iter()
        .zip(data.chunks_exact(n * 8))
        .map(|(c, bytes)| {
            let values = bytes
                .chunks_exact(8)
                .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")))
                .collect();
            Column::new(&c.name, &c.unit, values)
        })
        .collect();
    Recording::new(meta.sample_rate_hz, meta.t0_s, columns)
        .map_err(|e| ApiError::internal("reading a recording", &e))
}

/// `?format=` of a download.
#[derive(Debug, Deserialize)]
pub struct FormatQuery {
    /// csv, json or mat.
    pub format: Option<String>,
}

/// A stored recording as `?format=csv|json|mat` (default csv).
#[utoipa::path(get, path = "/api/recordings/{id}/data", params(("id" = i64, Path, description = "the recording's id"),
        ("format" = Option<crate::serve::stream::Format>, Query, description = "the file's format (default csv)")),
    responses((status = 200, description = "the recording as a file", content(("text/csv"), ("application/json"), ("application/x-matlab-data"))),
        (status = 404, description = "no recording has this id", body = api::lab::ErrorBody)))]
pub async fn download_recording(
    State(s): State<AppState>,
    Path(id): Path<i64>,
    RawQuery(q): RawQuery,
) -> ApiResult<Response> {
    let f: FormatQuery = body::query(q.as_deref())?;
    let rec = load(&s, id).await?;
    file_response(&rec, f.format.as_deref(), &format!("recording-{id}"))
}

/// `rec` as a downloadable file in `format` (csv, json, mat; default csv), named `stem.ext`.
pub fn file_response(rec: &Recording, format: Option<&str>, stem: &str) -> ApiResult<Response> {
    let (bytes, mime, ext) = match format.unwrap_or("csv") {
        "csv" => {
            let mut out = Vec::new();
            crate::recording::csv::write(rec, &mut out, Some("t"))
                .map_err(|e| ApiError::internal("writing CSV", &e))?;
            (out, "text/csv", "csv")
        }
        "json" => {
            let mut out = Vec::new();
            crate::recording::json::write(rec, &mut out)
                .map_err(|e| ApiError::internal("writing JSON", &e))?;
            (out, "application/json", "json")
        }
        "mat" => (
            crate::recording::mat::write_bytes(rec, Some("t"))
                .map_err(|e| ApiError::internal("writing MAT", &e))?,
            "application/x-matlab-data",
            "mat",
        ),
        other => {
            return Err(ApiError::field(
                StatusCode::BAD_REQUEST,
                "format",
                format!("query `format`: `{other}` is not allowed"),
                "csv, json, mat",
            ));
        }
    };
    Ok((
        [
            (header::CONTENT_TYPE, mime.to_owned()),
            (
                header::CONTENT_DISPOSITION,
                format!("attachment; filename=\"{stem}.{ext}\""),
            ),
        ],
        bytes,
    )
        .into_response())
}
