//! Runs: start one (everything is checked before the run row is written), stop or
//! e-stop it, read it, list them, and download the recording as CSV, JSON, `.mat` or
//! HDF5.

use api::lab::{Page, RunIn, RunMetricsOut, RunOut};
use axum::Json;
use axum::body::Bytes;
use axum::extract::{Path, RawQuery, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use control::controller_config::ControllerConfig;
use control::model::Model;
use control::reference::Reference;
use realtime::select::AnyBackend;
use realtime::{Backend as _, Engine, LoopOptions, Sample};
use serde::Deserialize;
use sqlx::Row;
use sqlx::sqlite::SqliteRow;

use crate::recording::{Column, Recording};
use crate::run_setup::{self, BackendKind, RunPlan};
use crate::serve::AppState;
use crate::serve::body::{self, PageQuery};
use crate::serve::chunks;
use crate::serve::db::NOW;
use crate::serve::error::{ApiError, ApiResult};
use crate::serve::experiment::{Prepared, RunCommand};

/// Longest run, s.
pub const MAX_DURATION_S: f64 = 3600.0;

/// Runs going on at once at most (on as many stages); one more is answered 429.
pub const MAX_RUNS: usize = 8;

fn unprocessable(field: &str, error: String, allowed: &str) -> ApiError {
    ApiError::field(StatusCode::UNPROCESSABLE_ENTITY, field, error, allowed)
}

/// A run row as the API shows it.
pub fn run_row(r: &SqliteRow) -> ApiResult<RunOut> {
    let metrics = match r.try_get::<Option<i64>, _>("m_run_id")? {
        Some(_) => Some(RunMetricsOut {
            paper: api::table::RunMetrics {
                rmse_um: r.try_get("rmse_um")?,
                maxe_um: r.try_get("maxe_um")?,
                rmse_pct: r.try_get("rmse_pct")?,
                maxe_pct: r.try_get("maxe_pct")?,
                j_m_um: r.try_get("j_m_um")?,
                j_e_um: r.try_get("j_e_um")?,
                rise_time_s: r.try_get("rise_time_s")?,
                settling_time_s: r.try_get("settling_time_s")?,
                overshoot_pct: r.try_get("overshoot_pct")?,
                n_v: r.try_get("n_v")?,
                bandwidth_hz: r.try_get("bandwidth_hz")?,
            },
            lateness_p999_us: r.try_get("lateness_p999_us")?,
            missed_deadlines: r.try_get("missed_deadlines")?,
        }),
        None => None,
    };
    Ok(RunOut {
        id: r.try_get("id")?,
        stage_id: r.try_get("stage_id")?,
        model_id: r.try_get("model_id")?,
        config_id: r.try_get("config_id")?,
        label: r.try_get("label")?,
        reference: r.try_get("reference")?,
        duration_s: r.try_get("duration_s")?,
        backend: r.try_get("backend")?,
        extra_physics: r.try_get("extra_physics")?,
        software_version: r.try_get("software_version")?,
        sample_rate_hz: r.try_get("sample_rate_hz")?,
        output_unit: r.try_get("output_unit")?,
        status: r.try_get("status")?,
        end_reason: r.try_get("end_reason")?,
        samples: r.try_get("samples")?,
        created_at: r.try_get("created_at")?,
        started_at: r.try_get("started_at")?,
        ended_at: r.try_get("ended_at")?,
        metrics,
        warnings: Vec::new(),
    })
}

/// The columns of a run with its metrics.
pub const RUN_SELECT: &str = "SELECT runs.*, run_metrics.run_id AS m_run_id, rmse_um, maxe_um, rmse_pct, maxe_pct, \
     j_m_um, j_e_um, rise_time_s, settling_time_s, overshoot_pct, n_v, bandwidth_hz, lateness_p999_us, missed_deadlines \
     FROM runs LEFT JOIN run_metrics ON run_metrics.run_id = runs.id";

/// One run by id.
pub async fn fetch_run(s: &AppState, id: i64) -> ApiResult<RunOut> {
    fetch_run_in(&s.db, id).await
}

/// One run by id, from the lab database `pool`.
pub async fn fetch_run_in(pool: &sqlx::SqlitePool, id: i64) -> ApiResult<RunOut> {
    let row = sqlx::query(&format!("{RUN_SELECT} WHERE runs.id = ?"))
        .bind(id)
        .fetch_optional(pool)
        .await?
        .ok_or_else(|| ApiError::not_found("run", id))?;
    run_row(&row)
}

// (No `#[serde(flatten)]` of `PageQuery`: through a flattened map every query value
// arrives as text, and `limit=500` would be refused as "not an i64".)
#[derive(Debug, Deserialize)]
struct RunFilter {
    limit: Option<i64>,
    offset: Option<i64>,
    stage_id: Option<i64>,
    status: Option<String>,
}

/// Lists runs, newest last; filter by `stage_id` and `status`.
#[utoipa::path(get, path = "/api/runs",
    params(("limit" = Option<i64>, Query, minimum = 1, maximum = 500, description = "items per page (default 50)"),
        ("offset" = Option<i64>, Query, minimum = 0, description = "items to skip (default 0)"),
        ("stage_id" = Option<i64>, Query, description = "only the runs of this stage"),
        ("status" = Option<String>, Query, description = "only the runs of this status, e.g. `running`")),
    responses((status = 200, body = Page<RunOut>)))]
pub async fn list_runs(
    State(s): State<AppState>,
    RawQuery(q): RawQuery,
) -> ApiResult<Json<Page<RunOut>>> {
    let f: RunFilter = body::query(q.as_deref())?;
    let (limit, offset) = PageQuery {
        limit: f.limit,
        offset: f.offset,
    }
    .checked()?;
    let filter = "WHERE (?1 IS NULL OR runs.stage_id = ?1) AND (?2 IS NULL OR runs.status = ?2)";
    let total: i64 = sqlx::query_scalar(&format!("SELECT COUNT(*) FROM runs {filter}"))
        .bind(f.stage_id)
        .bind(&f.status)
        .fetch_one(&s.db)
        .await?;
    let rows = sqlx::query(&format!(
        "{RUN_SELECT} {filter} ORDER BY runs.id LIMIT ?3 OFFSET ?4"
    ))
    .bind(f.stage_id)
    .bind(&f.status)
    .bind(limit)
    .bind(offset)
    .fetch_all(&s.db)
    .await?;
    Ok(Json(Page {
        items: rows.iter().map(run_row).collect::<ApiResult<_>>()?,
        total,
        limit,
        offset,
    }))
}

/// One run, with its metrics once it has ended.
#[utoipa::path(get, path = "/api/runs/{id}", params(("id" = i64, Path, description = "the run's id")),
    responses((status = 200, body = RunOut), (status = 404, description = "no run has this id", body = api::lab::ErrorBody)))]
pub async fn get_run(State(s): State<AppState>, Path(id): Path<i64>) -> ApiResult<Json<RunOut>> {
    Ok(Json(fetch_run(&s, id).await?))
}

/// The run report (`piezolab.run-report/1`) of an ended run.
#[utoipa::path(get, path = "/api/runs/{id}/report", params(("id" = i64, Path, description = "the run's id")),
    responses((status = 200, description = "the run report, `piezolab.run-report/1`", body = Object),
        (status = 404, description = "no run has this id", body = api::lab::ErrorBody),
        (status = 409, description = "the run has not ended normally: it has no report", body = api::lab::ErrorBody)))]
pub async fn get_report(State(s): State<AppState>, Path(id): Path<i64>) -> ApiResult<Response> {
    let report: Option<Option<String>> =
        sqlx::query_scalar("SELECT report_json FROM runs WHERE id = ?")
            .bind(id)
            .fetch_optional(&s.db)
            .await?;
    match report {
        None => Err(ApiError::not_found("run", id)),
        Some(None) => Err(ApiError::new(
            StatusCode::CONFLICT,
            format!("run {id} has no report: it has not ended normally"),
        )),
        Some(Some(json)) => {
            Ok(([(header::CONTENT_TYPE, "application/json")], json).into_response())
        }
    }
}

/// A stored JSON document of `table`.
async fn stored_json(
    s: &AppState,
    sql: &str,
    id: i64,
    field: &str,
    what: &str,
) -> ApiResult<String> {
    sqlx::query_scalar(sql)
        .bind(id)
        .fetch_optional(&s.db)
        .await?
        .ok_or_else(|| {
            unprocessable(
                field,
                format!("field `{field}`: no {what} with id {id}"),
                &format!("the id of an existing {what}"),
            )
        })
}

/// Starts a run; 409 when the stage is busy.
#[utoipa::path(post, path = "/api/runs", request_body = RunIn,
    responses((status = 201, body = RunOut),
        (status = 409, description = "the stage is busy, or a machine check is going on", body = api::lab::ErrorBody),
        (status = 422, description = "a field is refused: no such stage, model or configuration, a reference, backend or extra physics that does not parse or does not fit the model", body = api::lab::ErrorBody),
        (status = 429, description = "as many runs as the server runs at once are going on, or the memory the runs may take is spent", body = api::lab::ErrorBody)))]
pub async fn start_run(
    State(s): State<AppState>,
    bytes: Bytes,
) -> ApiResult<(StatusCode, Json<RunOut>)> {
    let input: RunIn = body::json(&bytes)?;
    check_duration(input.duration_s)?;
    let reference = run_reference(&s, &input.reference).await?;
    stored_json(
        &s,
        "SELECT name FROM stages WHERE id = ?",
        input.stage_id,
        "stage_id",
        "stage",
    )
    .await?;
    let model_json = stored_json(
        &s,
        "SELECT model_json FROM models WHERE id = ?",
        input.model_id,
        "model_id",
        "model",
    )
    .await?;
    let config_json = stored_json(
        &s,
        "SELECT config_json FROM configs WHERE id = ?",
        input.config_id,
        "config_id",
        "config",
    )
    .await?;
    let model = Model::from_json(&model_json).map_err(|e| ApiError::invalid("model", &e))?;
    let config =
        ControllerConfig::from_json(&config_json).map_err(|e| ApiError::invalid("config", &e))?;
    // Held until the loop has started: a machine check cannot begin meanwhile.
    let _no_check = s.machine.run_may_start().await?;
    admit(&s, input.stage_id)?;
    let samples = run_setup::samples_of(&model, input.duration_s).map_err(setup_error)?;
    s.memory.reserve(&s.runs, input.stage_id, samples)?;
    let stage = crate::serve::limits::load(&s.db, input.stage_id).await?;
    // The set-up resolves a device's name and opens its socket: off the async workers.
    let mut prepared = {
        let (input, model, config) = (input.clone(), model.clone(), config.clone());
        tokio::task::spawn_blocking(move || {
            prepare(&input, &model, &config, reference, samples, stage)
        })
        .await
        .map_err(|e| ApiError::internal("setting up the run", &e))??
    };
    prepared.options.rt = s.rt;

    let _claim = s.runs.claim_stage(input.stage_id).await?;
    let texts = RunTexts {
        label: input
            .label
            .clone()
            .unwrap_or_else(|| prepared.label.clone()),
        reference: prepared.reference_text.clone(),
        backend: prepared.backend.clone(),
    };
    let id = insert_run(&s, &input, &texts, &model, &model_json, &config_json).await?;
    launch(&s, id, input.stage_id, prepared).await?;
    let mut out = fetch_run(&s, id).await?;
    out.warnings = device_warnings(&input, &model);
    Ok((StatusCode::CREATED, Json(out)))
}

/// 422 unless `0 < duration_s <= MAX_DURATION_S`.
fn check_duration(duration_s: f64) -> ApiResult<()> {
    if duration_s.is_finite() && duration_s > 0.0 && duration_s <= MAX_DURATION_S {
        return Ok(());
    }
    Err(unprocessable(
        "duration_s",
        format!("field `duration_s`: {duration_s} is not allowed"),
        "0 < duration_s <= 3600",
    ))
}

/// The reference a run's `reference` text names: a stored recording's column, or one of
/// the generated kinds.
async fn run_reference(s: &AppState, text: &str) -> ApiResult<RunReference> {
    if let Some(rest) = text.trim().strip_prefix("recording:") {
        return Ok(RunReference::Recorded(recorded_reference(s, rest).await?));
    }
    let generated = text.parse().map_err(|e| {
        let mut err = ApiError::invalid("reference", &e);
        err.body.field = Some("reference".to_owned());
        err
    })?;
    Ok(RunReference::Generated(generated))
}

/// 409 when the stage is busy, 429 when [`MAX_RUNS`] go on already (each run has a
/// loop thread, on a core of its own ideally, and a recorder).
fn admit(s: &AppState, stage_id: i64) -> ApiResult<()> {
    if let Some(busy) = s.runs.running_on(stage_id) {
        return Err(busy_error(stage_id, busy));
    }
    let going = s.runs.running().len();
    if going >= MAX_RUNS {
        return Err(ApiError::new(
            StatusCode::TOO_MANY_REQUESTS,
            format!("{going} runs are going on, the most this server runs at once ({MAX_RUNS})"),
        ));
    }
    Ok(())
}

/// What a run's row says of its set-up in words.
struct RunTexts {
    label: String,
    reference: String,
    backend: String,
}

/// Writes the run's row, `running`, with everything it runs with; its id. A second
/// running run of the stage (a race the index catches) is 409.
async fn insert_run(
    s: &AppState,
    input: &RunIn,
    texts: &RunTexts,
    model: &Model,
    model_json: &str,
    config_json: &str,
) -> ApiResult<i64> {
    let row = sqlx::query(&format!(
        "INSERT INTO runs (id, stage_id, model_id, config_id, label, model_json, config_json, reference, \
         duration_s, backend, extra_physics, software_version, sample_rate_hz, output_unit, created_at, \
         started_at, status) VALUES ({fresh}, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, {NOW}, {NOW}, 'running') RETURNING id",
        fresh = crate::serve::db::fresh_id(crate::serve::db::Fresh::Runs)
    ))
    .bind(input.stage_id)
    .bind(input.model_id)
    .bind(input.config_id)
    .bind(&texts.label)
    .bind(model_json)
    .bind(config_json)
    .bind(&texts.reference)
    .bind(input.duration_s)
    .bind(&texts.backend)
    .bind(&input.extra_physics)
    .bind(env!("CARGO_PKG_VERSION"))
    .bind(model.sample_rate_hz())
    .bind(&model.file().output.unit)
    .fetch_one(&s.db)
    .await;
    match row {
        Ok(r) => Ok(r.try_get("id")?),
        Err(sqlx::Error::Database(d)) if d.is_unique_violation() => {
            let busy = s.runs.running_on(input.stage_id).unwrap_or(0);
            Err(busy_error(input.stage_id, busy))
        }
        Err(e) => Err(e.into()),
    }
}

/// Starts the loop of run `id` off the async workers (a device's READY may take up to
/// its start timeout); a loop that cannot start marks the run failed.
async fn launch(s: &AppState, id: i64, stage_id: i64, prepared: Prepared) -> ApiResult<()> {
    let runs = s.runs.clone();
    let started = tokio::task::spawn_blocking(move || runs.start(id, stage_id, prepared))
        .await
        .map_err(|e| ApiError::internal("starting the loop", &e))?;
    let Err(e) = started else {
        return Ok(());
    };
    let q =
        format!("UPDATE runs SET status = 'failed', ended_at = {NOW}, end_reason = ? WHERE id = ?");
    sqlx::query(&q)
        .bind(format!("failed: {e}"))
        .bind(id)
        .execute(&s.db)
        .await?;
    Err(ApiError::internal("starting the loop", &e))
}

/// What this machine's checks say of a run on a device at the model's rate.
fn device_warnings(input: &RunIn, model: &Model) -> Vec<String> {
    let device = run_setup::BackendKind::of(input.backend.as_deref().unwrap_or("sim"))
        .is_some_and(run_setup::BackendKind::is_device);
    if !device {
        return Vec::new();
    }
    let kept = crate::machine_check::verdicts();
    crate::machine_check::warning_for(model.sample_rate_hz(), &kept)
        .into_iter()
        .collect()
}

fn busy_error(stage_id: i64, run_id: i64) -> ApiError {
    ApiError::field(
        StatusCode::CONFLICT,
        "stage_id",
        format!("stage {stage_id} is busy: run {run_id} is going on"),
        "a stage without a running run (stop it first: POST /api/runs/{id}/stop)",
    )
}

/// A run's reference: one of the generated kinds, or a stored recording's column.
enum RunReference {
    Generated(Reference),
    Recorded(Recorded),
}

/// A stored recording's column used as the reference.
struct Recorded {
    text: String,
    sample_rate_hz: f64,
    values: Vec<f64>,
}

/// `recording:ID[:COLUMN]` (column `r` by default): the column's samples.
async fn recorded_reference(s: &AppState, rest: &str) -> ApiResult<Recorded> {
    let allowed =
        "recording:ID or recording:ID:COLUMN (a stored recording; the column defaults to r)";
    let (id, column) = match rest.split_once(':') {
        Some((id, col)) => (id, col.trim().to_owned()),
        None => (rest, "r".to_owned()),
    };
    let id: i64 = id.trim().parse().map_err(|_| {
        unprocessable(
            "reference",
            format!("field `reference`: `recording:{rest}` is not allowed"),
            allowed,
        )
    })?;
    let rec = crate::serve::recordings::load(s, id).await.map_err(|e| {
        if e.status == StatusCode::NOT_FOUND {
            unprocessable(
                "reference",
                format!("field `reference`: no recording with id {id}"),
                allowed,
            )
        } else {
            e
        }
    })?;
    let values = rec.values(&column).map(<[f64]>::to_vec).ok_or_else(|| {
        let names: Vec<&str> = rec.columns().iter().map(|c| c.name()).collect();
        unprocessable(
            "reference",
            format!("field `reference`: recording {id} has no column `{column}`"),
            &format!("one of its columns: {}", names.join(", ")),
        )
    })?;
    Ok(Recorded {
        text: format!("recording:{id}:{column}"),
        sample_rate_hz: rec.sample_rate_hz(),
        values,
    })
}

/// Builds the engine: controller, reference samples, and the backend and limits of
/// [`crate::run_setup`] (the same set-up as `piezolab run`). Opens the backend: call
/// it off the async workers (a DNS look-up).
fn prepare(
    input: &RunIn,
    model: &Model,
    config: &ControllerConfig,
    reference: RunReference,
    n: usize,
    stage: Option<realtime::StageLimits>,
) -> ApiResult<Prepared> {
    let controller = config
        .build(model)
        .map_err(|e| ApiError::invalid("config", &e))?;
    let label = controller.kind().to_owned();
    let internal_model = run_setup::internal_model(model, &controller);
    let front = run_setup::front_compensation(model, &controller);
    let ts_s = 1.0 / model.sample_rate_hz();
    let (r, reference, reference_text) = reference_samples(reference, model, ts_s, n)?;
    let backend_text = input.backend.as_deref().unwrap_or("sim");
    let extra_physics = input
        .extra_physics
        .as_deref()
        .map(run_setup::extra_physics)
        .transpose()
        .map_err(setup_error)?;
    let setup = run_setup::plan(RunPlan {
        stage_model: None,
        backend: backend_text,
        offered: &[BackendKind::Sim, BackendKind::Udp],
        model,
        controller: &controller,
        extra_physics,
        stage,
        device_needs_limits: true,
        slew_v_per_s: None,
        safe_output_v: None,
        reply_wait_us: None,
        watchdog_ticks: 20,
        device_watchdog_periods: None,
    })
    .map_err(setup_error)?;
    let backend = AnyBackend::open(setup.spec).map_err(|e| {
        unprocessable(
            "backend",
            format!("field `backend`: opening `{backend_text}`: {e}"),
            "a backend that answers",
        )
    })?;
    let backend_name = backend.describe();
    let (engine, links) = Engine::new(backend, controller, &r, setup.engine)
        .map_err(|e| ApiError::invalid("", &e))?;
    Ok(Prepared {
        engine,
        links,
        options: LoopOptions {
            max_consecutive_overruns: setup.max_overruns.unwrap_or(u32::MAX),
            ..LoopOptions::default()
        },
        reference,
        reference_text,
        label,
        internal_model,
        front,
        backend: backend_name,
    })
}

/// A refused set-up as the API's 422.
fn setup_error(e: run_setup::SetupError) -> ApiError {
    unprocessable(e.field, e.to_string(), &e.allowed)
}

/// The reference's `n` samples at `ts_s`, the generated reference (for the metrics)
/// and its text.
fn reference_samples(
    reference: RunReference,
    model: &Model,
    ts_s: f64,
    n: usize,
) -> ApiResult<(Vec<f64>, Option<Reference>, String)> {
    let fs_hz = model.sample_rate_hz();
    match reference {
        RunReference::Generated(g) => {
            let r = g.try_samples(ts_s, n).map_err(|e| {
                unprocessable(
                    "reference",
                    format!("field `reference`: {e}"),
                    "a reference the model's rate can sample",
                )
            })?;
            let text = g.to_string();
            Ok((r, Some(g), text))
        }
        RunReference::Recorded(rec) => {
            if (rec.sample_rate_hz - fs_hz).abs() > 1e-6 * fs_hz {
                return Err(unprocessable(
                    "reference",
                    format!(
                        "field `reference`: {} is sampled at {} Hz, the model at {fs_hz} Hz",
                        rec.text, rec.sample_rate_hz
                    ),
                    "a recording at the model's sample rate",
                ));
            }
            let n = n.min(rec.values.len());
            Ok((rec.values[..n].to_vec(), None, rec.text))
        }
    }
}

fn not_running(id: i64, status: &str) -> ApiError {
    ApiError::new(
        StatusCode::CONFLICT,
        format!("run {id} is not running (status: {status})"),
    )
}

/// Notes an event of run `id`.
async fn log_event(s: &AppState, id: i64, kind: &str, detail: &str) -> ApiResult<()> {
    sqlx::query(&format!(
        "INSERT INTO run_events (run_id, at, kind, detail_json) VALUES (?, {NOW}, ?, ?)"
    ))
    .bind(id)
    .bind(kind)
    .bind(detail)
    .execute(&s.db)
    .await?;
    Ok(())
}

async fn command(s: &AppState, id: i64, cmd: RunCommand) -> ApiResult<Json<RunOut>> {
    let run = fetch_run(s, id).await?;
    if !s.runs.command(id, cmd) {
        return Err(not_running(id, &run.status));
    }
    log_event(s, id, "stop", "{}").await?;
    s.runs.wait(id).await;
    Ok(Json(fetch_run(s, id).await?))
}

/// How long the e-stop waits for the loop to confirm its first safe command.
const ESTOP_CONFIRM: std::time::Duration = std::time::Duration::from_secs(2);

/// Changes a running run's gains at the next sample boundary, bumplessly (the
/// integral, the MPC's state and u(k−1), the shaper and predictor states are kept).
#[utoipa::path(post, path = "/api/runs/{id}/config", params(("id" = i64, Path, description = "the run's id")), request_body = api::lab::SwapIn,
    responses((status = 200, body = RunOut), (status = 404, description = "no run has this id", body = api::lab::ErrorBody),
        (status = 409, description = "the run is not running", body = api::lab::ErrorBody),
        (status = 422, description = "neither or both of `config_id` and `config`, no such configuration, or one that does not validate or build on the run's model", body = api::lab::ErrorBody)))]
pub async fn swap_config(
    State(s): State<AppState>,
    Path(id): Path<i64>,
    bytes: Bytes,
) -> ApiResult<Json<RunOut>> {
    let input: api::lab::SwapIn = body::json(&bytes)?;
    let text = match (input.config_id, &input.config) {
        (Some(cid), None) => {
            stored_json(
                &s,
                "SELECT config_json FROM configs WHERE id = ?",
                cid,
                "config_id",
                "config",
            )
            .await?
        }
        (None, Some(doc)) => doc.to_string(),
        _ => {
            return Err(unprocessable(
                "config_id",
                "give `config_id` or `config`, one of them".to_owned(),
                "{\"config_id\": N} or {\"config\": {...}}",
            ));
        }
    };
    let config = ControllerConfig::from_json(&text).map_err(|e| ApiError::invalid("config", &e))?;
    let model_json: String = sqlx::query_scalar("SELECT model_json FROM runs WHERE id = ?")
        .bind(id)
        .fetch_optional(&s.db)
        .await?
        .ok_or_else(|| ApiError::not_found("run", id))?;
    let model = Model::from_json(&model_json)
        .map_err(|e| ApiError::internal("reading a run's model", &e))?;
    let controller = config
        .build(&model)
        .map_err(|e| ApiError::invalid("config", &e))?;
    let run = fetch_run(&s, id).await?;
    if !s.runs.command(id, RunCommand::Swap(Box::new(controller))) {
        return Err(not_running(id, &run.status));
    }
    log_event(&s, id, "swap", &config.to_json()).await?;
    tracing::info!(target: "piezolab::runs", run_id = id, "gains changed");
    Ok(Json(run))
}

/// What happened during a run: gain changes, stop and e-stop requests.
#[utoipa::path(get, path = "/api/runs/{id}/events", params(("id" = i64, Path, description = "the run's id")),
    responses((status = 200, body = Vec<api::lab::RunEvent>), (status = 404, description = "no run has this id", body = api::lab::ErrorBody)))]
pub async fn run_events(
    State(s): State<AppState>,
    Path(id): Path<i64>,
) -> ApiResult<Json<Vec<api::lab::RunEvent>>> {
    fetch_run(&s, id).await?;
    Ok(Json(events_of(&s.db, id).await?))
}

/// The events of run `id`, oldest first.
pub async fn events_of(pool: &sqlx::SqlitePool, id: i64) -> ApiResult<Vec<api::lab::RunEvent>> {
    let rows: Vec<(String, String, String)> =
        sqlx::query_as("SELECT at, kind, detail_json FROM run_events WHERE run_id = ? ORDER BY id")
            .bind(id)
            .fetch_all(pool)
            .await?;
    Ok(rows
        .into_iter()
        .map(|(at, kind, detail)| api::lab::RunEvent {
            at,
            kind,
            detail: serde_json::from_str(&detail).unwrap_or(serde_json::Value::Null),
        })
        .collect())
}

/// Stops a run: the output ramps to the safe value; answers once the run is stored.
#[utoipa::path(post, path = "/api/runs/{id}/stop", params(("id" = i64, Path, description = "the run's id")),
    responses((status = 200, body = RunOut), (status = 404, description = "no run has this id", body = api::lab::ErrorBody),
        (status = 409, description = "the run is not running", body = api::lab::ErrorBody)))]
pub async fn stop_run(State(s): State<AppState>, Path(id): Path<i64>) -> ApiResult<Json<RunOut>> {
    tracing::info!(target: "piezolab::runs", run_id = id, "stop requested");
    command(&s, id, RunCommand::Stop).await
}

/// E-stops a run: the loop's next tick starts the ramp to the safe output (no queued
/// command runs first). The loop is reached in memory before anything else is done;
/// the answer comes once the run is stored, and its `estop` event holds the latency
/// from the request to the first safe command. A loop that does not confirm within
/// 2 s is answered 503.
#[utoipa::path(post, path = "/api/runs/{id}/estop", params(("id" = i64, Path, description = "the run's id")),
    responses((status = 200, body = RunOut), (status = 404, description = "no run has this id", body = api::lab::ErrorBody),
        (status = 409, description = "the run is not running", body = api::lab::ErrorBody),
        (status = 503, description = "the loop has not confirmed the e-stop within 2 s", body = api::lab::ErrorBody)))]
pub async fn estop_run(
    State(s): State<AppState>,
    Path(id): Path<i64>,
    received: Option<axum::Extension<crate::serve::received::Received>>,
) -> ApiResult<Json<RunOut>> {
    let at = received.map_or_else(std::time::Instant::now, |r| r.0.0);
    let Some(latch) = s.runs.estop(id, at) else {
        let run = fetch_run(&s, id).await?;
        return Err(not_running(id, &run.status));
    };
    // Logged once the latch is set: the loop is never kept waiting for the log.
    tracing::warn!(target: "piezolab::runs", run_id = id, "e-stop");
    let _ = tokio::time::timeout(ESTOP_CONFIRM, s.runs.wait(id)).await;
    let latency_us = latch.latency().map(|d| d.as_secs_f64() * 1e6);
    let detail = serde_json::json!({ "latency_us": latency_us }).to_string();
    log_event(&s, id, "estop", &detail).await?;
    if !latch.applied() {
        return Err(ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            format!(
                "run {id}: the loop has not confirmed the e-stop within {} s; check the stage",
                ESTOP_CONFIRM.as_secs()
            ),
        ));
    }
    Ok(Json(fetch_run(&s, id).await?))
}

/// Deletes an ended run with its recording and metrics.
#[utoipa::path(delete, path = "/api/runs/{id}", params(("id" = i64, Path, description = "the run's id")),
    responses((status = 204, description = "deleted"), (status = 404, description = "no run has this id", body = api::lab::ErrorBody),
        (status = 409, description = "the run is running", body = api::lab::ErrorBody)))]
pub async fn delete_run(State(s): State<AppState>, Path(id): Path<i64>) -> ApiResult<StatusCode> {
    let run = fetch_run(&s, id).await?;
    if run.status == "running" {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            format!("run {id} is running; stop it first"),
        ));
    }
    sqlx::query("DELETE FROM runs WHERE id = ?")
        .bind(id)
        .execute(&s.db)
        .await?;
    Ok(StatusCode::NO_CONTENT)
}

/// All samples stored for run `id`, in order.
pub async fn samples(s: &AppState, id: i64) -> ApiResult<Vec<Sample>> {
    let rows = sqlx::query("SELECT data FROM run_chunks WHERE run_id = ? ORDER BY seq")
        .bind(id)
        .fetch_all(&s.db)
        .await?;
    let mut out = Vec::new();
    for row in rows {
        let data: Vec<u8> = row.try_get("data")?;
        chunks::decode(&data, &mut out).ok_or_else(|| {
            ApiError::internal("reading a recording", &"a chunk of partial records")
        })?;
    }
    Ok(out)
}

/// The recording of run `id` as a file in `format` (csv, json, mat, h5).
///
/// Read from the database a chunk at a time, so any run downloads in bounded memory:
/// CSV, JSON and MAT are streamed, HDF5 is built in a file in the data directory first
/// ([`crate::serve::run_h5`]).
pub async fn recording_file(s: &AppState, id: i64, format: Option<&str>) -> ApiResult<Response> {
    let format = crate::serve::stream::Format::of(format)?;
    let src = run_source(&s.db, id).await?;
    crate::serve::stream::download(src, format, &format!("run-{id}"), &s.data_dir).await
}

/// What streaming run `id`'s recording needs; 404 when there is no such run.
pub async fn run_source(
    pool: &sqlx::SqlitePool,
    id: i64,
) -> ApiResult<crate::serve::stream::RunSource> {
    let run = fetch_run_in(pool, id).await?;
    Ok(crate::serve::stream::RunSource {
        pool: pool.clone(),
        run_id: id,
        sample_rate_hz: run.sample_rate_hz,
        unit: run.output_unit,
    })
}

/// The recording of run `id` as a [`Recording`] with the columns `r`, `u` (V) and `y`.
pub async fn run_recording(s: &AppState, id: i64) -> ApiResult<Recording> {
    let run = fetch_run(s, id).await?;
    let all = samples(s, id).await?;
    let unit = run.output_unit.clone();
    let rec = Recording::new(
        run.sample_rate_hz,
        all.first().map_or(0.0, |x| x.k as f64 / run.sample_rate_hz),
        vec![
            Column::new("r", &unit, all.iter().map(|x| x.r).collect()),
            Column::new("u", "V", all.iter().map(|x| x.u_v).collect()),
            Column::new("y", &unit, all.iter().map(|x| x.y).collect()),
        ],
    )
    .map_err(|e| ApiError::internal("assembling a recording", &e))?;
    Ok(rec)
}

/// The recording of a run (t, r, u, y): `?format=csv|json|mat|h5` (default csv).
#[utoipa::path(get, path = "/api/runs/{id}/recording", operation_id = "download_run_recording", params(("id" = i64, Path, description = "the run's id"), ("format" = Option<crate::serve::stream::Format>, Query, description = "the file's format (default csv)")),
    responses((status = 200, description = "the recording as a file", content(("text/csv"), ("application/json"), ("application/x-matlab-data"), ("application/x-hdf5"))),
        (status = 404, description = "no run has this id", body = api::lab::ErrorBody)))]
pub async fn download_recording(
    State(s): State<AppState>,
    Path(id): Path<i64>,
    RawQuery(q): RawQuery,
) -> ApiResult<Response> {
    let f: crate::serve::recordings::FormatQuery = body::query(q.as_deref())?;
    recording_file(&s, id, f.format.as_deref()).await
}
