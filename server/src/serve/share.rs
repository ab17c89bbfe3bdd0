//! Share links: a read-only view of one run or of a comparison, reachable with the
//! share token alone. Tokens are 128-bit random, shown once, stored hashed, listed
//! and revocable.

use api::lab::{RunOut, ShareIn, ShareOut};
use api::table::ComparisonTable;
use axum::Json;
use axum::body::Bytes;
use axum::extract::{Path, RawQuery, State};
use axum::http::StatusCode;
use axum::response::{Html, IntoResponse, Response};
use serde::{Deserialize, Serialize};
use sqlx::Row;
use sqlx::sqlite::SqliteRow;

use crate::serve::AppState;
use crate::serve::auth::{new_token, token_hash};
use crate::serve::body;
use crate::serve::compare::{self, MAX_RUNS};
use crate::serve::db::NOW;
use crate::serve::error::{ApiError, ApiResult};
use crate::serve::runs::{fetch_run, recording_file};

fn share_row(r: &SqliteRow) -> ApiResult<ShareOut> {
    let target: String = r.try_get("target_json")?;
    let run_ids: Vec<i64> = serde_json::from_str(&target)
        .map_err(|e| ApiError::internal("reading a share link", &e))?;
    Ok(ShareOut {
        id: r.try_get("id")?,
        kind: r.try_get("kind")?,
        run_ids,
        created_at: r.try_get("created_at")?,
        revoked_at: r.try_get("revoked_at")?,
        token: None,
        url: None,
    })
}

/// Makes a share link of a run or a comparison.
#[utoipa::path(post, path = "/api/shares", request_body = ShareIn,
    responses((status = 201, body = ShareOut), (status = 404, description = "no run has one of the ids", body = api::lab::ErrorBody),
        (status = 422, description = "not 1 to 20 runs", body = api::lab::ErrorBody)))]
pub async fn create_share(
    State(s): State<AppState>,
    bytes: Bytes,
) -> ApiResult<(StatusCode, Json<ShareOut>)> {
    let input: ShareIn = body::json(&bytes)?;
    let (kind, ids) = match input {
        ShareIn::Run { run_id } => ("run", vec![run_id]),
        ShareIn::Comparison { run_ids } => {
            if run_ids.is_empty() || run_ids.len() > MAX_RUNS {
                return Err(ApiError::field(
                    StatusCode::UNPROCESSABLE_ENTITY,
                    "run_ids",
                    format!("field `run_ids`: {} runs is not allowed", run_ids.len()),
                    format!("1 to {MAX_RUNS} run ids"),
                ));
            }
            ("comparison", run_ids)
        }
    };
    for &id in &ids {
        fetch_run(&s, id).await?;
    }
    let token = new_token("").map_err(|e| ApiError::internal("making a token", &e))?;
    let row = sqlx::query(&format!(
        "INSERT INTO share_tokens (token_sha256, kind, target_json, created_at) VALUES (?, ?, ?, {NOW}) RETURNING *"
    ))
    .bind(token_hash(&token))
    .bind(kind)
    .bind(serde_json::to_string(&ids).unwrap_or_default())
    .fetch_one(&s.db)
    .await?;
    let mut out = share_row(&row)?;
    out.url = Some(format!("/share/{token}"));
    out.token = Some(token);
    Ok((StatusCode::CREATED, Json(out)))
}

/// Lists share links (without their tokens).
#[utoipa::path(get, path = "/api/shares", responses((status = 200, body = Vec<ShareOut>)))]
pub async fn list_shares(State(s): State<AppState>) -> ApiResult<Json<Vec<ShareOut>>> {
    let rows = sqlx::query("SELECT * FROM share_tokens ORDER BY id")
        .fetch_all(&s.db)
        .await?;
    Ok(Json(rows.iter().map(share_row).collect::<ApiResult<_>>()?))
}

/// Revokes a share link: its token stops working at once.
#[utoipa::path(delete, path = "/api/shares/{id}", params(("id" = i64, Path, description = "the share link's id")),
    responses((status = 204, description = "revoked"), (status = 404, description = "no share link has this id", body = api::lab::ErrorBody)))]
pub async fn revoke_share(State(s): State<AppState>, Path(id): Path<i64>) -> ApiResult<StatusCode> {
    let done = sqlx::query(&format!(
        "UPDATE share_tokens SET revoked_at = COALESCE(revoked_at, {NOW}) WHERE id = ?"
    ))
    .bind(id)
    .execute(&s.db)
    .await?;
    if done.rows_affected() == 0 {
        return Err(ApiError::not_found("share link", id));
    }
    Ok(StatusCode::NO_CONTENT)
}

/// The share link of `token`, if live.
pub async fn resolve(s: &AppState, token: &str) -> ApiResult<ShareOut> {
    let row =
        sqlx::query("SELECT * FROM share_tokens WHERE token_sha256 = ? AND revoked_at IS NULL")
            .bind(token_hash(token))
            .fetch_optional(&s.db)
            .await?
            .ok_or_else(|| {
                ApiError::new(
                    StatusCode::NOT_FOUND,
                    "no such share link (it may have been revoked)",
                )
            })?;
    share_row(&row)
}

/// What a share link shows.
#[derive(Debug, Clone, Serialize, Deserialize, utoipa::ToSchema)]
pub struct SharedView {
    /// `run` or `comparison`.
    pub kind: String,
    /// The runs.
    pub runs: Vec<RunOut>,
    /// Their comparison table, when every run has metrics.
    #[schema(value_type = Option<Object>)]
    pub table: Option<ComparisonTable>,
}

async fn view(s: &AppState, token: &str) -> ApiResult<SharedView> {
    let share = resolve(s, token).await?;
    let mut runs = Vec::new();
    for &id in &share.run_ids {
        runs.push(fetch_run(s, id).await?);
    }
    let table = if runs.iter().all(|r| r.metrics.is_some()) {
        compare::table(s, &share.run_ids).await.ok()
    } else {
        None
    };
    Ok(SharedView {
        kind: share.kind,
        runs,
        table,
    })
}

/// The shared run or comparison as JSON (the share token is the only credential).
#[utoipa::path(get, path = "/api/share/{token}", params(("token" = String, Path, description = "the share link's token")),
    responses((status = 200, body = SharedView), (status = 404, description = "no live share link has this token", body = api::lab::ErrorBody)))]
pub async fn shared_json(
    State(s): State<AppState>,
    Path(token): Path<String>,
) -> ApiResult<Json<SharedView>> {
    Ok(Json(view(&s, &token).await?))
}

#[derive(Debug, Deserialize)]
struct SharedRecordingQuery {
    run_id: Option<i64>,
    format: Option<String>,
}

/// A shared run's recording: `?run_id=` (default: the first run) and `?format=csv|json|mat|h5`.
#[utoipa::path(get, path = "/api/share/{token}/recording", params(("token" = String, Path, description = "the share link's token"),
        ("run_id" = Option<i64>, Query, description = "which run of a shared comparison (default the first)"),
        ("format" = Option<crate::serve::stream::Format>, Query, description = "the file's format (default csv)")),
    responses((status = 200, description = "the recording as a file", content(("text/csv"), ("application/json"), ("application/x-matlab-data"), ("application/x-hdf5"))),
        (status = 404, description = "no live share link has this token, or the run is not part of it", body = api::lab::ErrorBody)))]
pub async fn shared_recording(
    State(s): State<AppState>,
    Path(token): Path<String>,
    RawQuery(q): RawQuery,
) -> ApiResult<Response> {
    let share = resolve(&s, &token).await?;
    let query: SharedRecordingQuery = body::query(q.as_deref())?;
    let id = query.run_id.unwrap_or(share.run_ids[0]);
    if !share.run_ids.contains(&id) {
        return Err(ApiError::new(
            StatusCode::NOT_FOUND,
            format!("run {id} is not part of this share link"),
        ));
    }
    recording_file(&s, id, query.format.as_deref()).await
}

fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn number(v: Option<f64>) -> String {
    v.map_or("—".to_owned(), |v| format!("{v:.4}"))
}

/// The read-only page of a share link (works without a login or an API token): the
/// dashboard's share view once its bundle is built, else a page rendered here.
pub async fn share_page(State(s): State<AppState>, Path(token): Path<String>) -> Response {
    if let Some(index) = s.bundle.dashboard_index().await {
        // The token is checked when the page asks `/api/share/{token}`; an unknown
        // one is still a 404 here, for scripts that only look at the status.
        return match resolve(&s, &token).await {
            Ok(_) => Html(index).into_response(),
            Err(e) => e.into_response(),
        };
    }
    let v = match view(&s, &token).await {
        Ok(v) => v,
        Err(e) => {
            let page = format!(
                "<!doctype html><meta charset=utf-8><title>piezolab</title><p>{}</p>",
                escape(&e.body.error)
            );
            return (e.status, Html(page)).into_response();
        }
    };
    let mut html =
        String::from("<!doctype html><html><head><meta charset=utf-8><title>piezolab: shared ");
    html.push_str(&v.kind);
    html.push_str("</title><style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:4px 8px;text-align:right}th:first-child,td:first-child{text-align:left}</style></head><body>");
    html.push_str(&format!("<h1>Shared {} (read-only)</h1>", escape(&v.kind)));
    html.push_str("<h2>Runs</h2><table><tr><th>run</th><th>controller</th><th>reference</th><th>status</th><th>RMSE</th><th>MAXE</th><th>recording</th></tr>");
    for r in &v.runs {
        let m = r.metrics.unwrap_or_default();
        html.push_str(&format!(
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{} {}</td><td>{} {}</td><td><a href=\"/api/share/{t}/recording?run_id={}&format=csv\">CSV</a> <a href=\"/api/share/{t}/recording?run_id={}&format=mat\">MAT</a> <a href=\"/api/share/{t}/recording?run_id={}&format=h5\">HDF5</a></td></tr>",
            r.id,
            escape(&r.label),
            escape(&r.reference),
            escape(r.end_reason.as_deref().unwrap_or(&r.status)),
            number(m.paper.rmse_um),
            escape(&r.output_unit),
            number(m.paper.maxe_um),
            escape(&r.output_unit),
            r.id,
            r.id,
            r.id,
            t = escape(&token),
        ));
    }
    html.push_str("</table>");
    for r in &v.runs {
        if r.samples < 2 {
            continue;
        }
        html.push_str(&format!("<h2>Run {}: {}</h2>", r.id, escape(&r.label)));
        for kind in ["trace", "error", "hysteresis"] {
            html.push_str(&format!(
                "<img alt=\"{kind} of run {id}\" width=\"600\" height=\"333\" src=\"/api/share/{t}/plot/{kind}.svg?run_id={id}\"> ",
                id = r.id,
                t = escape(&token),
            ));
        }
    }
    if let Some(t) = &v.table {
        html.push_str(&format!(
            "<h2>{}</h2><table><tr><th>metric</th>",
            escape(&t.title)
        ));
        for c in &t.columns {
            html.push_str(&format!("<th>{}</th>", escape(&c.label)));
        }
        html.push_str("</tr>");
        for row in &t.rows {
            html.push_str(&format!("<tr><td>{}</td>", escape(&row.label)));
            for (i, value) in row.values.iter().enumerate() {
                let cell = number(*value);
                if row.best == Some(i) {
                    html.push_str(&format!("<td><b>{cell}</b></td>"));
                } else {
                    html.push_str(&format!("<td>{cell}</td>"));
                }
            }
            html.push_str("</tr>");
        }
        html.push_str("</table>");
    }
    html.push_str("</body></html>");
    Html(html).into_response()
}
