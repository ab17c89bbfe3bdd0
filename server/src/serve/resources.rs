//! Stages, models and controller configurations: create, read, update, delete and
//! list with pagination. Models and configurations are validated by `control`
//! before anything is stored; a refused request changes nothing.

use api::lab::{
    ConfigIn, ConfigOut, ModelIn, ModelOut, Page, ServerStatus, Stage, StageIn, ValidatedConfig,
};
use axum::Json;
use axum::body::Bytes;
use axum::extract::{Path, RawQuery, State};
use axum::http::StatusCode;
use control::controller_config::ControllerConfig;
use control::model::Model;
use serde_json::Value;
use sqlx::Row;
use sqlx::sqlite::SqliteRow;

use crate::serve::AppState;
use crate::serve::body::{self, PageQuery};
use crate::serve::db::NOW;
use crate::serve::error::{ApiError, ApiResult};

/// The server's version, access rule and running runs.
#[utoipa::path(get, path = "/api/status", responses((status = 200, body = ServerStatus)))]
pub async fn status(State(s): State<AppState>) -> Json<ServerStatus> {
    Json(ServerStatus {
        version: env!("CARGO_PKG_VERSION").to_owned(),
        token_required: s.token_required,
        running: s.runs.running(),
    })
}

/// Runs `count` and `select` (with `LIMIT ? OFFSET ?` appended) for one page.
pub async fn page<T>(
    s: &AppState,
    raw: Option<&str>,
    count: &str,
    select: &str,
    map: impl Fn(&SqliteRow) -> ApiResult<T>,
) -> ApiResult<Json<Page<T>>> {
    let (limit, offset) = body::query::<PageQuery>(raw)?.checked()?;
    let total: i64 = sqlx::query_scalar(count).fetch_one(&s.db).await?;
    let rows = sqlx::query(&format!("{select} LIMIT ? OFFSET ?"))
        .bind(limit)
        .bind(offset)
        .fetch_all(&s.db)
        .await?;
    let items = rows.iter().map(map).collect::<ApiResult<Vec<T>>>()?;
    Ok(Json(Page {
        items,
        total,
        limit,
        offset,
    }))
}

/// A stage with its hard limits (the `l_` columns).
const STAGE_SELECT: &str = "SELECT stages.*, l.u_min_v AS l_u_min_v, l.u_max_v AS l_u_max_v, \
     l.slew_v_per_s AS l_slew_v_per_s, l.safe_output_v AS l_safe_output_v, l.y_min AS l_y_min, \
     l.y_max AS l_y_max FROM stages LEFT JOIN stage_limits l ON l.stage_id = stages.id";

fn stage_row(r: &SqliteRow) -> ApiResult<Stage> {
    let limits = match r.try_get::<Option<f64>, _>("l_u_min_v")? {
        Some(u_min_v) => Some(api::lab::HardLimits {
            u_min_v,
            u_max_v: r.try_get("l_u_max_v")?,
            slew_v_per_s: r.try_get("l_slew_v_per_s")?,
            safe_output_v: r.try_get("l_safe_output_v")?,
            y_min: r.try_get("l_y_min")?,
            y_max: r.try_get("l_y_max")?,
        }),
        None => None,
    };
    Ok(Stage {
        id: r.try_get("id")?,
        name: r.try_get("name")?,
        description: r.try_get("description")?,
        created_at: r.try_get("created_at")?,
        limits,
    })
}

async fn fetch_stage(s: &AppState, id: i64) -> ApiResult<Stage> {
    let row = sqlx::query(&format!("{STAGE_SELECT} WHERE stages.id = ?"))
        .bind(id)
        .fetch_optional(&s.db)
        .await?
        .ok_or_else(|| ApiError::not_found("stage", id))?;
    stage_row(&row)
}

/// A unique-name violation is 409.
fn conflict_on_unique(e: sqlx::Error, field: &str, value: &str) -> ApiError {
    match &e {
        sqlx::Error::Database(d) if d.is_unique_violation() => ApiError::field(
            StatusCode::CONFLICT,
            field,
            format!("field `{field}`: \"{value}\" is taken"),
            "a name no other stage has",
        ),
        _ => e.into(),
    }
}

/// Lists stages.
#[utoipa::path(get, path = "/api/stages", params(("limit" = Option<i64>, Query, minimum = 1, maximum = 500, description = "items per page (default 50)"), ("offset" = Option<i64>, Query, minimum = 0, description = "items to skip (default 0)")),
    responses((status = 200, body = Page<Stage>)))]
pub async fn list_stages(
    State(s): State<AppState>,
    RawQuery(q): RawQuery,
) -> ApiResult<Json<Page<Stage>>> {
    page(
        &s,
        q.as_deref(),
        "SELECT COUNT(*) FROM stages",
        &format!("{STAGE_SELECT} ORDER BY stages.id"),
        stage_row,
    )
    .await
}

/// Creates a stage.
#[utoipa::path(post, path = "/api/stages", request_body = StageIn,
    responses((status = 201, body = Stage), (status = 409, description = "the name is taken", body = api::lab::ErrorBody),
        (status = 422, description = "the name is empty or too long", body = api::lab::ErrorBody)))]
pub async fn create_stage(
    State(s): State<AppState>,
    bytes: Bytes,
) -> ApiResult<(StatusCode, Json<Stage>)> {
    let input: StageIn = body::json(&bytes)?;
    let name = body::name("name", &input.name)?;
    let id: i64 = sqlx::query_scalar(&format!(
        "INSERT INTO stages (name, description, created_at) VALUES (?, ?, {NOW}) RETURNING id"
    ))
    .bind(&name)
    .bind(&input.description)
    .fetch_one(&s.db)
    .await
    .map_err(|e| conflict_on_unique(e, "name", &name))?;
    Ok((StatusCode::CREATED, Json(fetch_stage(&s, id).await?)))
}

/// One stage.
#[utoipa::path(get, path = "/api/stages/{id}", params(("id" = i64, Path, description = "the stage's id")),
    responses((status = 200, body = Stage), (status = 404, description = "no stage has this id", body = api::lab::ErrorBody)))]
pub async fn get_stage(State(s): State<AppState>, Path(id): Path<i64>) -> ApiResult<Json<Stage>> {
    Ok(Json(fetch_stage(&s, id).await?))
}

/// Renames or re-describes a stage.
#[utoipa::path(put, path = "/api/stages/{id}", params(("id" = i64, Path, description = "the stage's id")), request_body = StageIn,
    responses((status = 200, body = Stage), (status = 404, description = "no stage has this id", body = api::lab::ErrorBody),
        (status = 409, description = "the name is taken", body = api::lab::ErrorBody),
        (status = 422, description = "the name is empty or too long", body = api::lab::ErrorBody)))]
pub async fn update_stage(
    State(s): State<AppState>,
    Path(id): Path<i64>,
    bytes: Bytes,
) -> ApiResult<Json<Stage>> {
    let input: StageIn = body::json(&bytes)?;
    let name = body::name("name", &input.name)?;
    sqlx::query_scalar::<_, i64>(
        "UPDATE stages SET name = ?, description = ? WHERE id = ? RETURNING id",
    )
    .bind(&name)
    .bind(&input.description)
    .bind(id)
    .fetch_optional(&s.db)
    .await
    .map_err(|e| conflict_on_unique(e, "name", &name))?
    .ok_or_else(|| ApiError::not_found("stage", id))?;
    Ok(Json(fetch_stage(&s, id).await?))
}

/// Deletes a stage that has no runs.
#[utoipa::path(delete, path = "/api/stages/{id}", params(("id" = i64, Path, description = "the stage's id")),
    responses((status = 204, description = "deleted"), (status = 404, description = "no stage has this id", body = api::lab::ErrorBody),
        (status = 409, description = "the stage has runs or hard limits", body = api::lab::ErrorBody)))]
pub async fn delete_stage(State(s): State<AppState>, Path(id): Path<i64>) -> ApiResult<StatusCode> {
    let runs: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM runs WHERE stage_id = ?")
        .bind(id)
        .fetch_one(&s.db)
        .await?;
    if runs > 0 {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            format!("stage {id} has {runs} runs; delete them first"),
        ));
    }
    if crate::serve::limits::load(&s.db, id).await?.is_some() {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            format!(
                "stage {id} has hard limits, set on the lab machine; clear them there first \
                 (`piezolab stage limits --stage {id} --clear`)"
            ),
        ));
    }
    let done = sqlx::query("DELETE FROM stages WHERE id = ?")
        .bind(id)
        .execute(&s.db)
        .await?;
    if done.rows_affected() == 0 {
        return Err(ApiError::not_found("stage", id));
    }
    Ok(StatusCode::NO_CONTENT)
}

fn json_column(r: &SqliteRow, name: &str) -> ApiResult<Value> {
    let text: String = r.try_get(name)?;
    serde_json::from_str(&text).map_err(|e| ApiError::internal("reading a stored document", &e))
}

/// A `models` row as the API shows it.
pub(crate) fn model_row(r: &SqliteRow) -> ApiResult<ModelOut> {
    Ok(ModelOut {
        id: r.try_get("id")?,
        name: r.try_get("name")?,
        stage_id: r.try_get("stage_id")?,
        sample_rate_hz: r.try_get("sample_rate_hz")?,
        model: json_column(r, "model_json")?,
        provenance: json_column(r, "provenance_json")?,
        created_at: r.try_get("created_at")?,
    })
}

/// A 404 when `stage_id` names no stage (422: the request refers to nothing).
async fn check_stage(s: &AppState, stage_id: Option<i64>) -> ApiResult<()> {
    if let Some(id) = stage_id {
        let found: Option<i64> = sqlx::query_scalar("SELECT id FROM stages WHERE id = ?")
            .bind(id)
            .fetch_optional(&s.db)
            .await?;
        if found.is_none() {
            return Err(ApiError::field(
                StatusCode::UNPROCESSABLE_ENTITY,
                "stage_id",
                format!("field `stage_id`: no stage with id {id}"),
                "the id of an existing stage (GET /api/stages)",
            ));
        }
    }
    Ok(())
}

/// Lists models.
#[utoipa::path(get, path = "/api/models", params(("limit" = Option<i64>, Query, minimum = 1, maximum = 500, description = "items per page (default 50)"), ("offset" = Option<i64>, Query, minimum = 0, description = "items to skip (default 0)")),
    responses((status = 200, body = Page<ModelOut>)))]
pub async fn list_models(
    State(s): State<AppState>,
    RawQuery(q): RawQuery,
) -> ApiResult<Json<Page<ModelOut>>> {
    page(
        &s,
        q.as_deref(),
        "SELECT COUNT(*) FROM models",
        "SELECT * FROM models ORDER BY id",
        model_row,
    )
    .await
}

/// Stores a `piezolab.model/1` document after validating it.
#[utoipa::path(post, path = "/api/models", request_body = ModelIn,
    responses((status = 201, body = ModelOut),
        (status = 422, description = "the model does not validate, or `stage_id` names no stage", body = api::lab::ErrorBody)))]
pub async fn create_model(
    State(s): State<AppState>,
    bytes: Bytes,
) -> ApiResult<(StatusCode, Json<ModelOut>)> {
    let input: ModelIn = body::json(&bytes)?;
    let name = body::name("name", &input.name)?;
    let model =
        Model::from_json(&input.model.to_string()).map_err(|e| ApiError::invalid("model", &e))?;
    let rate_hz = model.sample_rate_hz();
    if rate_hz > crate::run_setup::MAX_RATE_HZ {
        return Err(ApiError::field(
            StatusCode::UNPROCESSABLE_ENTITY,
            "model.sample_rate_hz",
            format!("field `model.sample_rate_hz`: {rate_hz} Hz is not allowed"),
            format!("0 < sample_rate_hz <= {}", crate::run_setup::MAX_RATE_HZ),
        ));
    }
    check_stage(&s, input.stage_id).await?;
    let provenance = input
        .provenance
        .map_or_else(|| serde_json::json!({"source": "upload"}), Value::Object);
    let out = insert_model(&s.db, input.stage_id, &name, &model, &provenance).await?;
    Ok((StatusCode::CREATED, Json(out)))
}

/// Stores `model` as a new model named `name`, with its provenance; the stored row.
pub(crate) async fn insert_model(
    pool: &sqlx::SqlitePool,
    stage_id: Option<i64>,
    name: &str,
    model: &Model,
    provenance: &serde_json::Value,
) -> ApiResult<ModelOut> {
    let row = sqlx::query(&format!(
        "INSERT INTO models (id, stage_id, name, model_json, sample_rate_hz, provenance_json, created_at) \
         VALUES ({fresh}, ?, ?, ?, ?, ?, {NOW}) RETURNING *",
        fresh = crate::serve::db::fresh_id(crate::serve::db::Fresh::Models)
    ))
    .bind(stage_id)
    .bind(name)
    .bind(model.to_json())
    .bind(model.sample_rate_hz())
    .bind(provenance.to_string())
    .fetch_one(pool)
    .await?;
    model_row(&row)
}

/// One model.
#[utoipa::path(get, path = "/api/models/{id}", params(("id" = i64, Path, description = "the model's id")),
    responses((status = 200, body = ModelOut), (status = 404, description = "no model has this id", body = api::lab::ErrorBody)))]
pub async fn get_model(
    State(s): State<AppState>,
    Path(id): Path<i64>,
) -> ApiResult<Json<ModelOut>> {
    let row = sqlx::query("SELECT * FROM models WHERE id = ?")
        .bind(id)
        .fetch_optional(&s.db)
        .await?
        .ok_or_else(|| ApiError::not_found("model", id))?;
    Ok(Json(model_row(&row)?))
}

/// Deletes a model (runs keep their snapshot of it).
#[utoipa::path(delete, path = "/api/models/{id}", params(("id" = i64, Path, description = "the model's id")),
    responses((status = 204, description = "deleted"), (status = 404, description = "no model has this id", body = api::lab::ErrorBody)))]
pub async fn delete_model(State(s): State<AppState>, Path(id): Path<i64>) -> ApiResult<StatusCode> {
    delete_by_id(&s, "models", "model", id).await
}

/// Deletes row `id` of `table`; 404 naming `what` when there is none.
pub async fn delete_by_id(s: &AppState, table: &str, what: &str, id: i64) -> ApiResult<StatusCode> {
    let done = sqlx::query(&format!("DELETE FROM {table} WHERE id = ?"))
        .bind(id)
        .execute(&s.db)
        .await?;
    if done.rows_affected() == 0 {
        return Err(ApiError::not_found(what, id));
    }
    Ok(StatusCode::NO_CONTENT)
}

fn config_row(r: &SqliteRow) -> ApiResult<ConfigOut> {
    Ok(ConfigOut {
        id: r.try_get("id")?,
        name: r.try_get("name")?,
        kind: r.try_get("kind")?,
        config: json_column(r, "config_json")?,
        created_at: r.try_get("created_at")?,
    })
}

/// Validates a controller document; returns its kind and canonical JSON.
fn validate_config(input: &ConfigIn) -> ApiResult<(String, String, String)> {
    let name = body::name("name", &input.name)?;
    let config = ControllerConfig::from_json(&input.config.to_string())
        .map_err(|e| ApiError::invalid("config", &e))?;
    let kind = input
        .config
        .pointer("/controller/kind")
        .and_then(Value::as_str)
        .unwrap_or("unknown")
        .to_owned();
    Ok((name, kind, config.to_json()))
}

/// Lists controller configurations.
#[utoipa::path(get, path = "/api/configs", params(("limit" = Option<i64>, Query, minimum = 1, maximum = 500, description = "items per page (default 50)"), ("offset" = Option<i64>, Query, minimum = 0, description = "items to skip (default 0)")),
    responses((status = 200, body = Page<ConfigOut>)))]
pub async fn list_configs(
    State(s): State<AppState>,
    RawQuery(q): RawQuery,
) -> ApiResult<Json<Page<ConfigOut>>> {
    page(
        &s,
        q.as_deref(),
        "SELECT COUNT(*) FROM configs",
        "SELECT * FROM configs ORDER BY id",
        config_row,
    )
    .await
}

/// Stores a `piezolab.controller/1` document after validating its gains.
#[utoipa::path(post, path = "/api/configs", request_body = ConfigIn,
    responses((status = 201, body = ConfigOut), (status = 422, description = "the controller document does not validate", body = api::lab::ErrorBody)))]
pub async fn create_config(
    State(s): State<AppState>,
    bytes: Bytes,
) -> ApiResult<(StatusCode, Json<ConfigOut>)> {
    let input: ConfigIn = body::json(&bytes)?;
    let (name, kind, json) = validate_config(&input)?;
    let row = sqlx::query(&format!(
        "INSERT INTO configs (name, kind, config_json, created_at) VALUES (?, ?, ?, {NOW}) RETURNING *"
    ))
    .bind(name)
    .bind(kind)
    .bind(json)
    .fetch_one(&s.db)
    .await?;
    Ok((StatusCode::CREATED, Json(config_row(&row)?)))
}

/// Checks a controller document without storing it (the dashboard's validation as
/// the user types): 200 with the canonical document, or 422 naming the field.
#[utoipa::path(post, path = "/api/configs/validate", request_body = ConfigIn,
    responses((status = 200, description = "the controller's kind and its canonical document", body = ValidatedConfig),
        (status = 422, description = "the controller document does not validate", body = api::lab::ErrorBody)))]
pub async fn validate_config_handler(bytes: Bytes) -> ApiResult<Json<ValidatedConfig>> {
    let input: ConfigIn = body::json(&bytes)?;
    let (_, kind, json) = validate_config(&input)?;
    let config: Value = serde_json::from_str(&json)
        .map_err(|e| ApiError::internal("re-reading a configuration", &e))?;
    Ok(Json(ValidatedConfig { kind, config }))
}

/// One controller configuration.
#[utoipa::path(get, path = "/api/configs/{id}", params(("id" = i64, Path, description = "the configuration's id")),
    responses((status = 200, body = ConfigOut), (status = 404, description = "no configuration has this id", body = api::lab::ErrorBody)))]
pub async fn get_config(
    State(s): State<AppState>,
    Path(id): Path<i64>,
) -> ApiResult<Json<ConfigOut>> {
    let row = sqlx::query("SELECT * FROM configs WHERE id = ?")
        .bind(id)
        .fetch_optional(&s.db)
        .await?
        .ok_or_else(|| ApiError::not_found("config", id))?;
    Ok(Json(config_row(&row)?))
}

/// Replaces a controller configuration's gains (runs keep their snapshot).
#[utoipa::path(put, path = "/api/configs/{id}", params(("id" = i64, Path, description = "the configuration's id")), request_body = ConfigIn,
    responses((status = 200, body = ConfigOut), (status = 404, description = "no configuration has this id", body = api::lab::ErrorBody),
        (status = 422, description = "the controller document does not validate", body = api::lab::ErrorBody)))]
pub async fn update_config(
    State(s): State<AppState>,
    Path(id): Path<i64>,
    bytes: Bytes,
) -> ApiResult<Json<ConfigOut>> {
    let input: ConfigIn = body::json(&bytes)?;
    let (name, kind, json) = validate_config(&input)?;
    let row = sqlx::query(
        "UPDATE configs SET name = ?, kind = ?, config_json = ? WHERE id = ? RETURNING *",
    )
    .bind(name)
    .bind(kind)
    .bind(json)
    .bind(id)
    .fetch_optional(&s.db)
    .await?
    .ok_or_else(|| ApiError::not_found("config", id))?;
    Ok(Json(config_row(&row)?))
}

/// Deletes a controller configuration (runs keep their snapshot).
#[utoipa::path(delete, path = "/api/configs/{id}", params(("id" = i64, Path, description = "the configuration's id")),
    responses((status = 204, description = "deleted"), (status = 404, description = "no configuration has this id", body = api::lab::ErrorBody)))]
pub async fn delete_config(
    State(s): State<AppState>,
    Path(id): Path<i64>,
) -> ApiResult<StatusCode> {
    delete_by_id(&s, "configs", "config", id).await
}
