//! Comparison tables of several runs in the papers' Table 2/3 form, as JSON, CSV or
//! Markdown.

use api::table::{ComparisonColumn, ComparisonTable, comparison_table, to_csv, to_markdown};
use axum::extract::{RawQuery, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;

use crate::serve::AppState;
use crate::serve::body;
use crate::serve::error::{ApiError, ApiResult};
use crate::serve::runs::fetch_run;

/// Most runs in one table.
pub const MAX_RUNS: usize = 20;

#[derive(Debug, Deserialize)]
struct CompareQuery {
    runs: Option<String>,
    format: Option<String>,
}

/// Parses `1,2,3` into run ids.
pub fn run_ids(text: &str) -> ApiResult<Vec<i64>> {
    let bad = || {
        ApiError::field(
            StatusCode::BAD_REQUEST,
            "runs",
            format!("query `runs`: `{text}` is not allowed"),
            format!("1 to {MAX_RUNS} run ids separated by commas, e.g. runs=1,2,3"),
        )
    };
    let ids: Vec<i64> = text
        .split(',')
        .map(|p| p.trim().parse::<i64>())
        .collect::<Result<_, _>>()
        .map_err(|_| bad())?;
    if ids.is_empty() || ids.len() > MAX_RUNS {
        return Err(bad());
    }
    Ok(ids)
}

/// The table of runs `ids` (each must exist and have ended with metrics).
pub async fn table(s: &AppState, ids: &[i64]) -> ApiResult<ComparisonTable> {
    let mut columns = Vec::with_capacity(ids.len());
    let mut unit = String::new();
    for &id in ids {
        let run = fetch_run(s, id).await?;
        let Some(m) = run.metrics else {
            return Err(ApiError::new(
                StatusCode::CONFLICT,
                format!("run {id} has no metrics yet (status: {})", run.status),
            ));
        };
        unit = run.output_unit.clone();
        columns.push(ComparisonColumn {
            run_id: id,
            label: run.label,
            reference: run.reference,
            metrics: m.paper,
        });
    }
    Ok(comparison_table("Comparison of runs", &unit, &columns))
}

/// The table as a response in `format` (json, csv, md).
pub fn render(t: &ComparisonTable, format: Option<&str>) -> ApiResult<Response> {
    match format.unwrap_or("json") {
        "json" => Ok(axum::Json(t).into_response()),
        "csv" => Ok((
            [(header::CONTENT_TYPE, "text/csv; charset=utf-8")],
            to_csv(t),
        )
            .into_response()),
        "md" | "markdown" => Ok((
            [(header::CONTENT_TYPE, "text/markdown; charset=utf-8")],
            to_markdown(t),
        )
            .into_response()),
        other => Err(ApiError::field(
            StatusCode::BAD_REQUEST,
            "format",
            format!("query `format`: `{other}` is not allowed"),
            "json, csv, md",
        )),
    }
}

/// The comparison table of `?runs=1,2,3` as `?format=json|csv|md` (default json).
#[utoipa::path(get, path = "/api/comparison",
    params(("runs" = String, Query, pattern = "^[\\t\\n\\x0B\\f\\r \\u0085\\u00A0\\u1680\\u2000-\\u200A\\u2028\\u2029\\u202F\\u205F\\u3000]*[+-]?[0-9]{1,18}[\\t\\n\\x0B\\f\\r \\u0085\\u00A0\\u1680\\u2000-\\u200A\\u2028\\u2029\\u202F\\u205F\\u3000]*(,[\\t\\n\\x0B\\f\\r \\u0085\\u00A0\\u1680\\u2000-\\u200A\\u2028\\u2029\\u202F\\u205F\\u3000]*[+-]?[0-9]{1,18}[\\t\\n\\x0B\\f\\r \\u0085\\u00A0\\u1680\\u2000-\\u200A\\u2028\\u2029\\u202F\\u205F\\u3000]*){0,19}$", description = "1 to 20 run ids separated by commas, e.g. `1,2,3`"),
        ("format" = Option<String>, Query, pattern = "^(json|csv|md|markdown)$", description = "json (default), csv, or md (Markdown)")),
    responses((status = 200, description = "the table", content((Object = "application/json"), ("text/csv"), ("text/markdown"))),
        (status = 404, description = "no run has one of the ids", body = api::lab::ErrorBody),
        (status = 409, description = "a run has no metrics yet", body = api::lab::ErrorBody)))]
pub async fn comparison(State(s): State<AppState>, RawQuery(q): RawQuery) -> ApiResult<Response> {
    let query: CompareQuery = body::query(q.as_deref())?;
    let ids = run_ids(query.runs.as_deref().unwrap_or(""))?;
    let t = table(&s, &ids).await?;
    render(&t, query.format.as_deref())
}
