//! What an export of a run carries beside its samples, read from the lab database: the
//! run's row, the model and controller configuration it started with (the JSON
//! documents as stored with the run), the model's declared units, its stage with the
//! stage's hard limits, its metrics and its events.

use api::lab::RunOut;
use control::model::Model;
use serde_json::{Value, json};
use sqlx::SqlitePool;

use crate::serve::error::{ApiError, ApiResult};
use crate::serve::runs::{events_of, fetch_run_in};

/// A run's metadata, as exported.
#[derive(Debug, Clone)]
pub struct RunMeta {
    /// The run as the API shows it (label, reference, status, times, metrics, ...).
    pub run: RunOut,
    /// The `piezolab.model/1` document the run ran with.
    pub model_json: String,
    /// The `piezolab.controller/1` document the run started with (later changes are
    /// `swap` events).
    pub config_json: String,
    /// The model's `input.unit`: the unit of `u`.
    pub input_unit: String,
    /// The model's `output.unit`: the unit of `r` and `y`.
    pub output_unit: String,
    /// The stage: `{"id", "name", "description", "created_at", "limits"}` (`limits`
    /// null when none are set).
    pub stage: Value,
    /// The run's events, oldest first: `[{"at", "kind", "detail"}, ...]`.
    pub events: Value,
}

impl RunMeta {
    /// The metadata of run `id`; 404 when there is no such run.
    pub async fn load(pool: &SqlitePool, id: i64) -> ApiResult<Self> {
        let run = fetch_run_in(pool, id).await?;
        let (model_json, config_json): (String, String) =
            sqlx::query_as("SELECT model_json, config_json FROM runs WHERE id = ?")
                .bind(id)
                .fetch_optional(pool)
                .await?
                .ok_or_else(|| ApiError::not_found("run", id))?;
        let model = Model::from_json(&model_json)
            .map_err(|e| ApiError::internal("reading a run's model", &e))?;
        let events = serde_json::to_value(events_of(pool, id).await?)
            .map_err(|e| ApiError::internal("listing a run's events", &e))?;
        Ok(Self {
            stage: stage(pool, run.stage_id).await?,
            input_unit: model.file().input.unit.clone(),
            output_unit: model.file().output.unit.clone(),
            run,
            model_json,
            config_json,
            events,
        })
    }

    /// The run's metrics as `(name, value)`, integers apart from floats; none before
    /// the run has ended, and a metric that does not apply (null) is left out.
    pub fn metrics(&self) -> Vec<(String, MetricValue)> {
        let Some(m) = self.run.metrics else {
            return Vec::new();
        };
        let Ok(Value::Object(map)) = serde_json::to_value(m) else {
            return Vec::new();
        };
        map.into_iter()
            .filter_map(|(name, v)| match v {
                Value::Number(n) if n.is_i64() => n.as_i64().map(|i| (name, MetricValue::I64(i))),
                Value::Number(n) => n.as_f64().map(|x| (name, MetricValue::F64(x))),
                _ => None,
            })
            .collect()
    }
}

/// One metric's value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MetricValue {
    /// A count (missed deadlines).
    I64(i64),
    /// A measured value.
    F64(f64),
}

/// Stage `id` as JSON, with its hard limits.
async fn stage(pool: &SqlitePool, id: i64) -> ApiResult<Value> {
    let row: Option<(String, String, String)> =
        sqlx::query_as("SELECT name, description, created_at FROM stages WHERE id = ?")
            .bind(id)
            .fetch_optional(pool)
            .await?;
    let (name, description, created_at) = row.ok_or_else(|| ApiError::not_found("stage", id))?;
    let limits = crate::serve::limits::load(pool, id).await?;
    Ok(json!({
        "id": id,
        "name": name,
        "description": description,
        "created_at": created_at,
        "limits": limits,
    }))
}
