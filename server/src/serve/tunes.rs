//! Tune jobs: [`crate::tuning`] on a stored model and a stored controller
//! configuration, off the async workers. The request is checked when it is made (a
//! bad one stores nothing); the pick is stored as a new configuration, and the job's
//! result holds its id and the report (`piezolab.tune-report/1`).

use api::lab::{JobIn, JobOut};
use api::tune::TuneReport;
use axum::Json;
use axum::http::StatusCode;
use control::controller_config::{ControllerConfig, ControllerFile};
use control::reference::Reference;
use serde_json::json;

use crate::serve::AppState;
use crate::serve::body;
use crate::serve::db::NOW;
use crate::serve::diagnoses::stored_model;
use crate::serve::error::{ApiError, ApiResult};
use crate::serve::jobs::{self, unprocessable};
use crate::tuning::{self, TuneRequest};

/// A stored configuration's name and validated document, or a 422 naming `config_id`.
async fn stored_config(s: &AppState, id: i64) -> ApiResult<(String, ControllerConfig)> {
    let row: Option<(String, String)> =
        sqlx::query_as("SELECT name, config_json FROM configs WHERE id = ?")
            .bind(id)
            .fetch_optional(&s.db)
            .await?;
    let (name, json) = row.ok_or_else(|| {
        unprocessable(
            "config_id",
            format!("field `config_id`: no configuration with id {id}"),
            "the id of a stored configuration (GET /api/configs)",
        )
    })?;
    let config = ControllerConfig::from_json(&json)
        .map_err(|e| ApiError::internal("reading a stored configuration", &e))?;
    Ok((name, config))
}

/// The request's search settings, each checked and named when refused.
fn request(input: &JobIn) -> ApiResult<TuneRequest> {
    let JobIn::Tune {
        references,
        duration_s,
        settle_s,
        metric,
        min_gm_db,
        min_pm_deg,
        sensor_noise_rms,
        keep_own,
        ..
    } = input
    else {
        return Err(ApiError::internal(
            "starting a tune job",
            &"not a tune request",
        ));
    };
    let references = references
        .iter()
        .map(|text| {
            text.parse::<Reference>().map_err(|e| {
                unprocessable(
                    "references",
                    format!("field `references`: `{text}`: {e}"),
                    "references in their text form, e.g. sine:amp_um=2,freq_hz=10,offset_um=5",
                )
            })
        })
        .collect::<ApiResult<Vec<_>>>()?;
    let d = TuneRequest::default();
    let mut margins = [
        ("min_gm_db", min_gm_db.unwrap_or(d.min_gm_db)),
        ("min_pm_deg", min_pm_deg.unwrap_or(d.min_pm_deg)),
    ];
    if let Some(v) = sensor_noise_rms
        && !(v.is_finite() && *v >= 0.0)
    {
        return Err(unprocessable(
            "sensor_noise_rms",
            format!("field `sensor_noise_rms`: {v} is not allowed"),
            "finite and >= 0 (output unit RMS)",
        ));
    }
    for (field, value) in &mut margins {
        if !(value.is_finite() && (0.0..=90.0).contains(value)) {
            return Err(unprocessable(
                field,
                format!("field `{field}`: {value} is not allowed"),
                "0 to 90",
            ));
        }
    }
    Ok(TuneRequest {
        references,
        duration_s: *duration_s,
        settle_s: *settle_s,
        metric: *metric,
        min_gm_db: margins[0].1,
        min_pm_deg: margins[1].1,
        sensor_noise_rms: sensor_noise_rms.unwrap_or(0.0),
        keep_own: *keep_own,
    })
}

/// `POST /api/jobs {"kind": "tune", ...}`: checks the request, then searches the gains
/// off the async workers; the job's result names the stored configuration.
pub(crate) async fn start_job(s: &AppState, input: JobIn) -> ApiResult<(StatusCode, Json<JobOut>)> {
    let JobIn::Tune {
        model_id,
        config_id,
        name,
        ..
    } = &input
    else {
        return Err(ApiError::internal(
            "starting a tune job",
            &"not a tune request",
        ));
    };
    let req = request(&input)?;
    let model = stored_model(s, *model_id).await?;
    let (config_name, base) = stored_config(s, *config_id).await?;
    let name = match name {
        Some(n) => body::name("name", n)?,
        None => body::name("name", &format!("{config_name} (tuned)"))?,
    };
    // What the job would refuse later is refused now: a controller without gains, one
    // that does not build on the model, a reference the model's rate cannot sample.
    tuning::check(&model, &base, &req).map_err(|e| {
        unprocessable(
            "config_id",
            e.to_string(),
            "an mpc or pi controller that builds on the model, and references it can track",
        )
    })?;
    let ticket = s.jobs.admit()?;
    let job = jobs::insert_job(s, "tune", &input).await?;
    let (pool, id) = (s.db.clone(), job.id);
    tokio::spawn(async move {
        let _worker = ticket.start().await;
        let outcome = jobs::blocking_with_progress(&pool, id, move |progress| {
            tuning::run(&model, &base, &req, progress).map_err(|e| e.to_string())
        })
        .await;
        let result = match outcome {
            Ok(Ok((report, file))) => store(&pool, &name, report, file).await,
            Ok(Err(e)) | Err(e) => Err(e),
        };
        jobs::finish(&pool, id, result).await;
    });
    Ok((StatusCode::ACCEPTED, Json(job)))
}

/// Stores the pick (if any) as a configuration; the job's result.
async fn store(
    pool: &sqlx::SqlitePool,
    name: &str,
    report: TuneReport,
    file: Option<ControllerFile>,
) -> Result<serde_json::Value, String> {
    let config_id = match file {
        None => None,
        Some(f) => {
            let kind = match &f.controller {
                control::controller_config::ControllerSpec::OpenLoop { .. } => "open_loop",
                control::controller_config::ControllerSpec::Mpc { .. } => "mpc",
                control::controller_config::ControllerSpec::Pi { .. } => "pi",
            };
            let id: i64 = sqlx::query_scalar(&format!(
                "INSERT INTO configs (name, kind, config_json, created_at) VALUES (?, ?, ?, {NOW}) RETURNING id"
            ))
            .bind(name)
            .bind(kind)
            .bind(f.to_json())
            .fetch_one(pool)
            .await
            .map_err(|e| format!("storing the tuned configuration: {e}"))?;
            Some(id)
        }
    };
    let message = match config_id {
        Some(_) => None,
        None => Some(format!(
            "no candidate has GM >= {} dB and PM >= {} deg on the model's linear chain; nothing was stored",
            report.min_gm_db, report.min_pm_deg
        )),
    };
    Ok(json!({"config_id": config_id, "message": message, "report": report}))
}
