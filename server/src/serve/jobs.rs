//! Background jobs: identification of a model from a stored recording, the
//! mismatch finder ([`crate::serve::diagnoses`]) and gain tuning
//! ([`crate::serve::tunes`]). A job is checked when it is asked
//! for (a bad request is refused at once and stores nothing), then runs off the async
//! workers, reporting its progress in the `jobs` table; its result names the model
//! (or the diagnosis) it stored.

use api::lab::{JobIn, JobOut, Page};
use axum::Json;
use axum::body::Bytes;
use axum::extract::{Path, RawQuery, State};
use axum::http::StatusCode;
use control::model::Model;
use serde_json::{Value, json};
use sqlx::Row;
use sqlx::sqlite::SqliteRow;

use crate::identify::{
    HysteresisRequest, OutputOffset, WeightsChoice, check_operators, identify_hysteresis,
};
use crate::identify_dynamics::{DynamicsRequest, identify_dynamics};
use crate::recording::Recording;
use crate::serve::AppState;
use crate::serve::body;
use crate::serve::db::NOW;
use crate::serve::error::{ApiError, ApiResult};
use crate::serve::recordings;

/// A `jobs` row as the API shows it.
pub(crate) fn job_row(r: &SqliteRow) -> ApiResult<JobOut> {
    let parse = |text: Option<String>| -> ApiResult<Option<Value>> {
        text.map(|t| serde_json::from_str(&t).map_err(|e| ApiError::internal("reading a job", &e)))
            .transpose()
    };
    Ok(JobOut {
        id: r.try_get("id")?,
        kind: r.try_get("kind")?,
        status: r.try_get("status")?,
        progress: r.try_get("progress")?,
        request: parse(Some(r.try_get("request_json")?))?.unwrap_or(Value::Null),
        result: parse(r.try_get("result_json")?)?,
        error: r.try_get("error")?,
        created_at: r.try_get("created_at")?,
        finished_at: r.try_get("finished_at")?,
    })
}

/// 422 naming `field`.
pub(crate) fn unprocessable(field: &str, error: String, allowed: impl Into<String>) -> ApiError {
    ApiError::field(StatusCode::UNPROCESSABLE_ENTITY, field, error, allowed)
}

/// Stores a new job of `kind` for the request `input`, queued.
pub(crate) async fn insert_job(s: &AppState, kind: &str, input: &JobIn) -> ApiResult<JobOut> {
    let request_json = serde_json::to_string(input).unwrap_or_default();
    let row = sqlx::query(&format!(
        "INSERT INTO jobs (kind, status, progress, request_json, created_at) VALUES (?, 'queued', 0, ?, {NOW}) RETURNING *"
    ))
    .bind(kind)
    .bind(request_json)
    .fetch_one(&s.db)
    .await?;
    let job = job_row(&row)?;
    tracing::info!(target: "piezolab::jobs", job_id = job.id, kind, "job queued");
    Ok(job)
}

/// Marks job `id` running at `progress` (0 to 1).
pub(crate) async fn set_progress(pool: &sqlx::SqlitePool, id: i64, progress: f64) {
    // A lost progress update only makes the bar lag; the outcome is written by `finish`.
    let _ = sqlx::query("UPDATE jobs SET status = 'running', progress = ? WHERE id = ?")
        .bind(progress)
        .bind(id)
        .execute(pool)
        .await;
}

/// Ends job `id`: `done` with its result, or `failed` with the reason.
pub(crate) async fn finish(pool: &sqlx::SqlitePool, id: i64, result: Result<Value, String>) {
    let q = match &result {
        Ok(_) => format!(
            "UPDATE jobs SET status = 'done', progress = 1, result_json = ?, finished_at = {NOW} WHERE id = ?"
        ),
        Err(_) => format!(
            "UPDATE jobs SET status = 'failed', error = ?, finished_at = {NOW} WHERE id = ?"
        ),
    };
    match &result {
        Ok(_) => tracing::info!(target: "piezolab::jobs", job_id = id, "job done"),
        Err(reason) => tracing::warn!(target: "piezolab::jobs", job_id = id, %reason, "job failed"),
    }
    let value = match result {
        Ok(v) => v.to_string(),
        Err(e) => e,
    };
    if let Err(e) = sqlx::query(&q).bind(value).bind(id).execute(pool).await {
        tracing::error!(target: "piezolab::jobs", job_id = id, error = %e, "the job's end could not be stored");
    }
}

/// Runs `work` on a blocking thread; the fraction it reports (0 to 1) is stored as
/// the job's progress between 0.02 and 0.95, at most ten times a second, by a writer
/// task. `Err` when the thread panicked.
pub(crate) async fn blocking_with_progress<T: Send + 'static>(
    pool: &sqlx::SqlitePool,
    id: i64,
    work: impl FnOnce(&mut dyn FnMut(f64)) -> T + Send + 'static,
) -> Result<T, String> {
    set_progress(pool, id, 0.02).await;
    let (tx, mut rx) = tokio::sync::watch::channel(0.0f64);
    let writer = {
        let pool = pool.clone();
        tokio::spawn(async move {
            while rx.changed().await.is_ok() {
                let p = *rx.borrow_and_update();
                set_progress(&pool, id, 0.02 + 0.93 * p).await;
                tokio::time::sleep(std::time::Duration::from_millis(100)).await;
            }
        })
    };
    let outcome = tokio::task::spawn_blocking(move || {
        let mut last = 0.0;
        let mut progress = |p: f64| {
            if p - last >= 0.01 {
                last = p;
                let _ = tx.send(p);
            }
        };
        work(&mut progress)
    })
    .await;
    let _ = writer.await;
    outcome.map_err(|e| format!("the job stopped unexpectedly: {e}"))
}

/// The fields both identification jobs share.
struct Common {
    recording_id: i64,
    name: String,
    input: Option<String>,
    output: Option<String>,
    fit_from_s: Option<f64>,
    fit_to_s: Option<f64>,
    base_model_id: Option<i64>,
    stage_id: Option<i64>,
}

/// What a job computes, checked and ready to run.
enum Work {
    Hysteresis(
        crate::recording::Recording,
        Vec<f64>,
        Vec<f64>,
        HysteresisRequest,
    ),
    /// Sample rate, input, output, other inputs.
    Dynamics(f64, Vec<f64>, Vec<f64>, Vec<Vec<f64>>, DynamicsRequest),
}

impl Work {
    /// Runs the procedure: the model file, its figures of merit, the procedure's name.
    fn run(self) -> Result<(control::model::ModelFile, Value, &'static str), String> {
        match self {
            Work::Hysteresis(rec, u, y, req) => {
                let o = identify_hysteresis(&rec, &u, &y, &req).map_err(|e| e.to_string())?;
                let figures = json!({
                    "fit_rmse_pct": o.fit_rmse_pct,
                    "fit_max_pct": o.fit_max_pct,
                    "validation_rmse_pct": o.validation_rmse_pct,
                    "output_offset": o.offset,
                    "output_offset_source": o.offset_source,
                    "cond": o.cond,
                    "weights_method": o.weights_method.name(),
                    "weights_reason": o.weights_reason,
                    "lambda": o.lambda,
                    "start_state": o.start_state,
                    "start_source": o.start_source,
                    "threshold_span": o.threshold_span,
                    "warnings": o.warnings,
                });
                Ok((
                    o.file,
                    figures,
                    "identify hysteresis (P-I least squares, 000 §2.3.2)",
                ))
            }
            Work::Dynamics(fs, u, y, others, req) => {
                let others: Vec<&[f64]> = others.iter().map(Vec::as_slice).collect();
                let o = identify_dynamics(fs, &u, &y, &others, &req).map_err(|e| e.to_string())?;
                let figures = json!({
                    "segment": o.segment,
                    "band_hz": [o.band_hz.0, o.band_hz.1],
                    "min_coherence": o.min_coherence,
                    "points_used": o.points_used,
                    "delay_samples": o.delay_samples,
                    "max_mag_error_db": o.max_mag_error_db,
                    "max_phase_error_deg": o.max_phase_error_deg,
                    "fit_percent_zero_state": o.fit_percent.0,
                    "fit_percent_estimated_state": o.fit_percent.1,
                    "fit_percent_operating_point": o.operating_point.map(|(u0, y0)| json!({"u": u0, "y": y0})),
                    "couplings": o.couplings.iter().map(|c| json!({
                        "channel": c.channel,
                        "delay_samples": c.delay_samples,
                        "points_used": c.points_used,
                        "max_mag_error_db": c.max_mag_error_db,
                        "max_phase_error_deg": c.max_phase_error_deg,
                    })).collect::<Vec<_>>(),
                });
                Ok((
                    o.file,
                    figures,
                    "identify dynamics (H1 estimate, frequency-domain fit, 000 §2.3.1)",
                ))
            }
        }
    }
}

fn option(e: impl std::fmt::Display) -> ApiError {
    ApiError::invalid("", &e)
}

/// Starts a job; answers 202 with the job, whose progress `GET /api/jobs/{id}` follows.
#[utoipa::path(post, path = "/api/jobs", request_body = JobIn,
    responses((status = 202, body = JobOut),
        (status = 409, description = "a machine check is asked for while a run or another check goes on", body = api::lab::ErrorBody),
        (status = 422, description = "a field is refused: no such recording, model, configuration or run, no such column, or an option out of range", body = api::lab::ErrorBody),
        (status = 429, description = "as many jobs as the server holds are running or queued", body = api::lab::ErrorBody)))]
pub async fn create_job(
    State(s): State<AppState>,
    bytes: Bytes,
) -> ApiResult<(StatusCode, Json<JobOut>)> {
    let input: JobIn = body::json(&bytes)?;
    let Some((kind, common)) = identification_of(&input) else {
        return match input {
            JobIn::CheckMachine { .. } => crate::serve::machine::start_job(&s, input).await,
            JobIn::Tune { .. } => crate::serve::tunes::start_job(&s, input).await,
            _ => crate::serve::diagnoses::start_job(&s, input).await,
        };
    };
    let name = body::name("name", &common.name)?;
    let recording_id = common.recording_id;
    let rec = job_recording(&s, recording_id).await?;
    let column =
        |field: &str, name: Option<String>, default: &str| -> ApiResult<(String, Vec<f64>)> {
            let name = name.unwrap_or_else(|| default.to_owned());
            let col = rec.column(&name).ok_or_else(|| {
                let names: Vec<&str> = rec.columns().iter().map(|c| c.name()).collect();
                unprocessable(
                    field,
                    format!("field `{field}`: the recording has no column `{name}`"),
                    names.join(", "),
                )
            })?;
            Ok((col.unit().to_owned(), col.values().to_vec()))
        };
    let (input_unit, u) = column("input", common.input.clone(), "u")?;
    let (output_unit, y) = column("output", common.output.clone(), "y")?;
    let (start, end) = job_window(&rec, common.fit_from_s, common.fit_to_s)?;
    let base = base_model(&s, common.base_model_id).await?;
    let work = match input.clone() {
        JobIn::IdentifyHysteresis {
            operators,
            output_offset,
            weights,
            nonneg,
            ..
        } => {
            let operators = operators.unwrap_or(10);
            check_operators(operators).map_err(option)?;
            let offset: OutputOffset = output_offset
                .as_deref()
                .unwrap_or("auto")
                .parse()
                .map_err(option)?;
            let weights = job_weights(weights.as_deref(), nonneg)?;
            Work::Hysteresis(
                rec.clone(),
                u,
                y,
                HysteresisRequest {
                    operators,
                    window: start..end,
                    output_offset: offset,
                    weights,
                    base,
                    input_min: None,
                    input_max: None,
                    input_unit,
                    output_unit,
                },
            )
        }
        JobIn::IdentifyDynamics {
            order,
            relative_degree,
            delay_samples,
            min_coherence,
            other_inputs,
            method,
            ..
        } => {
            let (order, relative_degree, min_coherence) =
                dynamics_options(order, relative_degree, min_coherence, end - start)?;
            let others = other_inputs
                .into_iter()
                .map(|name| column("other_inputs", Some(name), "").map(|(_, v)| v))
                .collect::<ApiResult<Vec<Vec<f64>>>>()?;
            Work::Dynamics(
                rec.sample_rate_hz(),
                u,
                y,
                others,
                DynamicsRequest {
                    window: start..end,
                    order,
                    relative_degree,
                    delay_samples,
                    max_delay_samples: 20,
                    segment: None,
                    band_hz: (None, None),
                    min_coherence,
                    base,
                    input_unit,
                    output_unit,
                    method,
                },
            )
        }
        JobIn::Diagnose { .. } | JobIn::CheckMachine { .. } | JobIn::Tune { .. } => {
            return Err(ApiError::internal(
                "starting a job",
                &"a diagnosis reached the identification path",
            ));
        }
    };
    let ticket = s.jobs.admit()?;
    let job = insert_job(&s, kind, &input).await?;
    spawn_identification(&s, &job, ticket, work, name, common.stage_id, recording_id);
    Ok((StatusCode::ACCEPTED, Json(job)))
}

/// An identification job's kind and the fields both kinds share; `None` for the
/// other kinds.
fn identification_of(input: &JobIn) -> Option<(&'static str, Common)> {
    Some(match input.clone() {
        JobIn::IdentifyHysteresis {
            recording_id,
            name,
            input,
            output,
            fit_from_s,
            fit_to_s,
            base_model_id,
            stage_id,
            ..
        } => (
            "identify_hysteresis",
            Common {
                recording_id,
                name,
                input,
                output,
                fit_from_s,
                fit_to_s,
                base_model_id,
                stage_id,
            },
        ),
        JobIn::IdentifyDynamics {
            recording_id,
            name,
            input,
            output,
            fit_from_s,
            fit_to_s,
            base_model_id,
            stage_id,
            ..
        } => (
            "identify_dynamics",
            Common {
                recording_id,
                name,
                input,
                output,
                fit_from_s,
                fit_to_s,
                base_model_id,
                stage_id,
            },
        ),
        JobIn::Diagnose { .. } | JobIn::CheckMachine { .. } | JobIn::Tune { .. } => return None,
    })
}

/// A hysteresis job's `weights` (default `auto`), with `nonneg: true` as `monotone`.
fn job_weights(weights: Option<&str>, nonneg: bool) -> ApiResult<WeightsChoice> {
    let choice: WeightsChoice = weights.unwrap_or("auto").parse().map_err(|e| {
        unprocessable(
            "weights",
            format!("{e}"),
            "auto, plain, monotone or regularised",
        )
    })?;
    let monotone = WeightsChoice::Forced(control::identify::WeightsMethod::Monotone);
    match (nonneg, choice) {
        (false, c) => Ok(c),
        (true, WeightsChoice::Auto) => Ok(monotone),
        (true, c) if c == monotone => Ok(c),
        (true, _) => Err(unprocessable(
            "nonneg",
            format!(
                "field `nonneg`: true with `weights` = {} is not allowed",
                weights.unwrap_or("auto")
            ),
            "nonneg alone, or with weights = monotone",
        )),
    }
}

/// The stored recording `recording_id` of a job; 422 naming the field when none.
async fn job_recording(s: &AppState, recording_id: i64) -> ApiResult<Recording> {
    recordings::load(s, recording_id).await.map_err(|e| {
        if e.status == StatusCode::NOT_FOUND {
            unprocessable(
                "recording_id",
                format!("field `recording_id`: no recording with id {recording_id}"),
                "the id of a stored recording (GET /api/recordings)",
            )
        } else {
            e
        }
    })
}

/// The samples `fit_from_s .. fit_to_s` of `rec` (default: all), at least 2.
fn job_window(
    rec: &Recording,
    fit_from_s: Option<f64>,
    fit_to_s: Option<f64>,
) -> ApiResult<(usize, usize)> {
    let n = rec.len();
    let index = |t: Option<f64>, field: &str, default: usize| -> ApiResult<usize> {
        match t {
            None => Ok(default),
            Some(t) if t.is_finite() => {
                let k = ((t - rec.t0_s()) * rec.sample_rate_hz()).round();
                Ok(k.clamp(0.0, n as f64) as usize)
            }
            Some(t) => Err(unprocessable(
                field,
                format!("field `{field}`: {t} is not allowed"),
                "a finite time in s",
            )),
        }
    };
    let start = index(fit_from_s, "fit_from_s", 0)?;
    let end = index(fit_to_s, "fit_to_s", n)?;
    if end < start + 2 {
        return Err(unprocessable(
            "fit_to_s",
            format!(
                "fields `fit_from_s`/`fit_to_s`: the window holds {} samples",
                end.saturating_sub(start)
            ),
            format!(
                "a window of at least 2 samples within t = {} .. {} s",
                rec.t0_s(),
                rec.time_at_s(n - 1)
            ),
        ));
    }
    Ok((start, end))
}

/// The model a job starts from, if it names one.
async fn base_model(s: &AppState, base_model_id: Option<i64>) -> ApiResult<Option<Model>> {
    Ok(match base_model_id {
        Some(id) => {
            let json: String = sqlx::query_scalar("SELECT model_json FROM models WHERE id = ?")
                .bind(id)
                .fetch_optional(&s.db)
                .await?
                .ok_or_else(|| {
                    unprocessable(
                        "base_model_id",
                        format!("field `base_model_id`: no model with id {id}"),
                        "the id of a stored model",
                    )
                })?;
            Some(
                Model::from_json(&json)
                    .map_err(|e| ApiError::internal("reading a stored model", &e))?,
            )
        }
        None => None,
    })
}

/// A dynamics job's order, relative degree and coherence threshold, checked (and that
/// the window holds at least 64 samples).
fn dynamics_options(
    order: Option<usize>,
    relative_degree: Option<usize>,
    min_coherence: Option<f64>,
    window: usize,
) -> ApiResult<(usize, usize, f64)> {
    let order = order.unwrap_or(6);
    if !(1..=20).contains(&order) {
        return Err(unprocessable(
            "order",
            format!("field `order`: {order} is not allowed"),
            "1..=20",
        ));
    }
    let relative_degree = relative_degree.unwrap_or(1);
    if relative_degree > 1 {
        return Err(unprocessable(
            "relative_degree",
            format!("field `relative_degree`: {relative_degree} is not allowed"),
            "0 or 1",
        ));
    }
    let min_coherence = min_coherence.unwrap_or(0.9);
    if !(0.0..1.0).contains(&min_coherence) {
        return Err(unprocessable(
            "min_coherence",
            format!("field `min_coherence`: {min_coherence} is not allowed"),
            "0 <= min_coherence < 1",
        ));
    }
    if window < 64 {
        return Err(unprocessable(
            "fit_to_s",
            format!(
                "fields `fit_from_s`/`fit_to_s`: the window holds {} samples",
                window
            ),
            "at least 64 samples",
        ));
    }
    Ok((order, relative_degree, min_coherence))
}

/// Runs the identification `work` of `job` in the pool's turn, stores the model and
/// finishes the job.
fn spawn_identification(
    s: &AppState,
    job: &JobOut,
    ticket: crate::serve::pool::Ticket,
    work: Work,
    name: String,
    stage_id: Option<i64>,
    recording_id: i64,
) {
    let (pool, id) = (s.db.clone(), job.id);
    tokio::spawn(async move {
        let _worker = ticket.start().await;
        set_progress(&pool, id, 0.1).await;
        let outcome = tokio::task::spawn_blocking(move || work.run()).await;
        set_progress(&pool, id, 0.9).await;
        let result = match outcome {
            Ok(Ok((file, figures, procedure))) => {
                store_model(
                    &pool,
                    id,
                    &name,
                    stage_id,
                    recording_id,
                    file,
                    figures,
                    procedure,
                )
                .await
            }
            Ok(Err(e)) => Err(e),
            Err(e) => Err(format!("the fit stopped unexpectedly: {e}")),
        };
        finish(&pool, id, result).await;
    });
}

/// Validates the fitted model and stores it with its provenance.
async fn store_model(
    pool: &sqlx::SqlitePool,
    job_id: i64,
    name: &str,
    stage_id: Option<i64>,
    recording_id: i64,
    file: control::model::ModelFile,
    figures: Value,
    procedure: &str,
) -> Result<Value, String> {
    let model = Model::new(file).map_err(|e| format!("the fitted model does not validate: {e}"))?;
    let provenance = json!({
        "procedure": procedure,
        "recording_id": recording_id,
        "job_id": job_id,
        "figures": figures,
    });
    let model_id = crate::serve::resources::insert_model(pool, stage_id, name, &model, &provenance)
        .await
        .map_err(|e| format!("storing the model: {}", e.body.error))?
        .id;
    let mut result = figures;
    result["model_id"] = json!(model_id);
    Ok(result)
}

/// One job and its progress.
#[utoipa::path(get, path = "/api/jobs/{id}", params(("id" = i64, Path, description = "the job's id")),
    responses((status = 200, body = JobOut), (status = 404, description = "no job has this id", body = api::lab::ErrorBody)))]
pub async fn get_job(State(s): State<AppState>, Path(id): Path<i64>) -> ApiResult<Json<JobOut>> {
    let row = sqlx::query("SELECT * FROM jobs WHERE id = ?")
        .bind(id)
        .fetch_optional(&s.db)
        .await?
        .ok_or_else(|| ApiError::not_found("job", id))?;
    Ok(Json(job_row(&row)?))
}

/// Lists jobs.
#[utoipa::path(get, path = "/api/jobs", params(("limit" = Option<i64>, Query, minimum = 1, maximum = 500, description = "items per page (default 50)"), ("offset" = Option<i64>, Query, minimum = 0, description = "items to skip (default 0)")),
    responses((status = 200, body = Page<JobOut>)))]
pub async fn list_jobs(
    State(s): State<AppState>,
    RawQuery(q): RawQuery,
) -> ApiResult<Json<Page<JobOut>>> {
    crate::serve::resources::page(
        &s,
        q.as_deref(),
        "SELECT COUNT(*) FROM jobs",
        "SELECT * FROM jobs ORDER BY id",
        job_row,
    )
    .await
}
