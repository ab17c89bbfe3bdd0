//! Diagnoses: the mismatch finder ([`crate::diagnosis`]) as a background job on a
//! stored model and a stored recording (or a finished run's recording), its stored
//! reports, their plots (residual, before/after overlay, Bode of the model and of the
//! augmented model) and accepting the augmented model as a new model.
//!
//! A diagnosis keeps the model as given and the augmented model as text, so that its
//! plots and its accepted model do not change when the base model is edited or
//! deleted; the plots re-simulate both on the recording, which stays in its table.

use api::diagnosis::DiagnosisReport;
use api::lab::{AcceptIn, DiagnosisOut, DiagnosisSummary, JobIn, JobOut, ModelOut, Page};
use axum::Json;
use axum::body::Bytes;
use axum::extract::{Path, RawQuery, State};
use axum::http::StatusCode;
use axum::response::Response;
use control::model::Model;
use serde::Deserialize;
use serde_json::{Value, json};
use sqlx::Row;
use sqlx::sqlite::SqliteRow;

use crate::bode_plot::{Band, bode_bands_png, bode_bands_svg, linear_chain_curve};
use crate::recording::Recording;
use crate::run_plot::series::{Series, TimePlot, time_plot_png, time_plot_svg};
use crate::run_plot::{ERROR_COLOR, POSITION_COLOR, REFERENCE_COLOR};
use crate::serve::AppState;
use crate::serve::body;
use crate::serve::db::NOW;
use crate::serve::error::{ApiError, ApiResult};
use crate::serve::jobs::{self, unprocessable};
use crate::serve::plots::{ImageFormat, image, image_format};

/// Colour of the augmented model's output in the overlay.
const AUGMENTED_COLOR: plotters::style::RGBColor = plotters::style::RGBColor(44, 160, 44);

/// Where a diagnosis's recording comes from.
#[derive(Debug, Clone, Copy)]
enum Source {
    Recording(i64),
    Run(i64),
}

impl Source {
    /// The request field that names it.
    fn field(self) -> &'static str {
        match self {
            Source::Recording(_) => "recording_id",
            Source::Run(_) => "run_id",
        }
    }
}

/// The recording of `source`; a missing one is a 422 naming its field (the request
/// refers to nothing), a run still going a 409.
async fn load_source(s: &AppState, source: Source) -> ApiResult<Recording> {
    match source {
        Source::Recording(id) => crate::serve::recordings::load(s, id)
            .await
            .map_err(|e| missing(e, "recording_id", "recording", id, "GET /api/recordings")),
        Source::Run(id) => {
            let run = crate::serve::runs::fetch_run(s, id)
                .await
                .map_err(|e| missing(e, "run_id", "run", id, "GET /api/runs"))?;
            if run.status == "running" {
                return Err(ApiError::field(
                    StatusCode::CONFLICT,
                    "run_id",
                    format!("field `run_id`: run {id} is still running"),
                    "a run that has ended",
                ));
            }
            if run.samples < 2 {
                return Err(unprocessable(
                    "run_id",
                    format!("field `run_id`: run {id} recorded {} samples", run.samples),
                    "a run with a recording",
                ));
            }
            crate::serve::runs::run_recording(s, id).await
        }
    }
}

fn missing(e: ApiError, field: &str, what: &str, id: i64, list: &str) -> ApiError {
    if e.status == StatusCode::NOT_FOUND {
        unprocessable(
            field,
            format!("field `{field}`: no {what} with id {id}"),
            format!("the id of a stored {what} ({list})"),
        )
    } else {
        e
    }
}

/// Column `name` of `rec`, or a 422 naming `field` with the columns there are.
fn column(rec: &Recording, field: &str, name: &str) -> ApiResult<Vec<f64>> {
    rec.values(name).map(<[f64]>::to_vec).ok_or_else(|| {
        let names: Vec<&str> = rec.columns().iter().map(|c| c.name()).collect();
        unprocessable(
            field,
            format!("field `{field}`: the recording has no column `{name}`"),
            names.join(", "),
        )
    })
}

/// A stored model, or a 422 naming `model_id`.
pub(crate) async fn stored_model(s: &AppState, id: i64) -> ApiResult<Model> {
    let json: String = sqlx::query_scalar("SELECT model_json FROM models WHERE id = ?")
        .bind(id)
        .fetch_optional(&s.db)
        .await?
        .ok_or_else(|| {
            unprocessable(
                "model_id",
                format!("field `model_id`: no model with id {id}"),
                "the id of a stored model (GET /api/models)",
            )
        })?;
    Model::from_json(&json).map_err(|e| ApiError::internal("reading a stored model", &e))
}

/// `POST /api/jobs {"kind": "diagnose", ...}`: checks the request, then runs the
/// finder off the async workers; the job's result names the stored diagnosis.
pub(crate) async fn start_job(s: &AppState, input: JobIn) -> ApiResult<(StatusCode, Json<JobOut>)> {
    let JobIn::Diagnose {
        model_id,
        recording_id,
        run_id,
        input: input_col,
        output: output_col,
        other_inputs,
    } = input.clone()
    else {
        return Err(ApiError::internal(
            "starting a diagnosis",
            &"not a diagnosis request",
        ));
    };
    let model = stored_model(s, model_id).await?;
    let source = match (recording_id, run_id) {
        (Some(id), None) => Source::Recording(id),
        (None, Some(id)) => Source::Run(id),
        _ => {
            return Err(unprocessable(
                "recording_id",
                "fields `recording_id`/`run_id`: give exactly one of them".to_owned(),
                "recording_id (GET /api/recordings) or run_id (GET /api/runs), not both",
            ));
        }
    };
    let rec = load_source(s, source).await?;
    let input_col = input_col.unwrap_or_else(|| "u".to_owned());
    let output_col = output_col.unwrap_or_else(|| "y".to_owned());
    let u = column(&rec, "input", &input_col)?;
    let y = column(&rec, "output", &output_col)?;
    let others = other_inputs
        .iter()
        .map(|name| column(&rec, "other_inputs", name))
        .collect::<ApiResult<Vec<Vec<f64>>>>()?;
    let closed_loop = rec.column("r").is_some();
    let (fs, rec_fs) = (model.sample_rate_hz(), rec.sample_rate_hz());
    if (rec_fs - fs).abs() > 1e-6 * fs {
        let field = source.field();
        let what = match source {
            Source::Recording(_) => "recording",
            Source::Run(_) => "run's recording",
        };
        return Err(unprocessable(
            field,
            format!("field `{field}`: the {what} is sampled at {rec_fs} Hz; the model at {fs} Hz"),
            format!("a recording sampled at {fs} Hz (the model's rate)"),
        ));
    }
    let ticket = s.jobs.admit()?;
    let job = jobs::insert_job(s, "diagnose", &input).await?;
    let (pool, id) = (s.db.clone(), job.id);
    tokio::spawn(async move {
        let _worker = ticket.start().await;
        let outcome = jobs::blocking_with_progress(&pool, id, move |progress| {
            let others: Vec<&[f64]> = others.iter().map(Vec::as_slice).collect();
            let d = crate::diagnosis::run(&model, rec_fs, (&u, &y), &others, closed_loop, progress)
                .map_err(|e| e.to_string())?;
            let report = crate::diagnosis::report(&d, &model, y.len(), closed_loop);
            Ok::<_, String>((report, model.to_json(), d.model.to_json()))
        })
        .await;
        let result = match outcome {
            Ok(Ok((report, model_json, augmented))) => {
                store(
                    &pool,
                    model_id,
                    source,
                    (&input_col, &output_col),
                    &report,
                    &model_json,
                    &augmented,
                )
                .await
            }
            Ok(Err(e)) | Err(e) => Err(e),
        };
        jobs::finish(&pool, id, result).await;
    });
    Ok((StatusCode::ACCEPTED, Json(job)))
}

/// Stores a finished diagnosis; the job's result.
async fn store(
    pool: &sqlx::SqlitePool,
    model_id: i64,
    source: Source,
    (input, output): (&str, &str),
    report: &DiagnosisReport,
    model_json: &str,
    augmented_json: &str,
) -> Result<Value, String> {
    let (recording_id, run_id) = match source {
        Source::Recording(id) => (Some(id), None),
        Source::Run(id) => (None, Some(id)),
    };
    let report_json =
        serde_json::to_string(report).map_err(|e| format!("writing the report: {e}"))?;
    // The sub-selects store NULL for a model or recording deleted while the job ran.
    let id: i64 = sqlx::query_scalar(&format!(
        "INSERT INTO diagnoses (id, model_id, recording_id, run_id, report_json, model_json, augmented_model_json, input_column, output_column, created_at) \
         VALUES ({fresh}, (SELECT id FROM models WHERE id = ?), (SELECT id FROM recordings WHERE id = ?), (SELECT id FROM runs WHERE id = ?), ?, ?, ?, ?, ?, {NOW}) RETURNING id",
        fresh = crate::serve::db::fresh_id(crate::serve::db::Fresh::Diagnoses)
    ))
    .bind(model_id)
    .bind(recording_id)
    .bind(run_id)
    .bind(report_json)
    .bind(model_json)
    .bind(augmented_json)
    .bind(input)
    .bind(output)
    .fetch_one(pool)
    .await
    .map_err(|e| format!("storing the diagnosis: {e}"))?;
    Ok(json!({
        "diagnosis_id": id,
        "mismatch": report.mismatch,
        "effects": report.findings.iter().map(|f| f.effect.clone()).collect::<Vec<_>>(),
        "rmse_before_um": report.rmse_before_um,
        "rmse_after_um": report.rmse_after_um,
    }))
}

/// A stored report, read as JSON rather than as [`DiagnosisReport`]: reports stored
/// by an earlier or later version of the finder still read.
fn report_of(r: &SqliteRow) -> ApiResult<Value> {
    let text: String = r.try_get("report_json")?;
    serde_json::from_str(&text).map_err(|e| ApiError::internal("reading a diagnosis", &e))
}

/// The findings of a stored report.
fn findings(report: &Value) -> &[Value] {
    report["findings"].as_array().map_or(&[], Vec::as_slice)
}

/// An `[a, b]` interval of a stored report.
fn interval(v: &Value) -> Option<(f64, f64)> {
    Some((v[0].as_f64()?, v[1].as_f64()?))
}

/// A number of a stored report (NaN, written as null, when absent).
fn number(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

fn summary_row(r: &SqliteRow) -> ApiResult<DiagnosisSummary> {
    let report = report_of(r)?;
    Ok(DiagnosisSummary {
        id: r.try_get("id")?,
        model_id: r.try_get("model_id")?,
        recording_id: r.try_get("recording_id")?,
        run_id: r.try_get("run_id")?,
        mismatch: report["mismatch"].as_bool().unwrap_or(false),
        effects: findings(&report)
            .iter()
            .filter_map(|f| f["effect"].as_str().map(str::to_owned))
            .collect(),
        rmse_before_um: number(&report["rmse_before_um"]),
        rmse_after_um: number(&report["rmse_after_um"]),
        unit: report["unit"].as_str().unwrap_or("").to_owned(),
        created_at: r.try_get("created_at")?,
    })
}

fn diagnosis_row(r: &SqliteRow) -> ApiResult<DiagnosisOut> {
    let augmented: Option<String> = r.try_get("augmented_model_json")?;
    let augmented_model = match augmented {
        Some(text) => serde_json::from_str(&text)
            .map_err(|e| ApiError::internal("reading a diagnosis", &e))?,
        None => Value::Null,
    };
    Ok(DiagnosisOut {
        id: r.try_get("id")?,
        model_id: r.try_get("model_id")?,
        recording_id: r.try_get("recording_id")?,
        run_id: r.try_get("run_id")?,
        input: r.try_get("input_column")?,
        output: r.try_get("output_column")?,
        report: report_of(r)?,
        augmented_model,
        created_at: r.try_get("created_at")?,
    })
}

async fn fetch_row(s: &AppState, id: i64) -> ApiResult<SqliteRow> {
    sqlx::query("SELECT * FROM diagnoses WHERE id = ?")
        .bind(id)
        .fetch_optional(&s.db)
        .await?
        .ok_or_else(|| ApiError::not_found("diagnosis", id))
}

/// Lists diagnoses (their verdicts; the reports at `GET /api/diagnoses/{id}`).
#[utoipa::path(get, path = "/api/diagnoses", params(("limit" = Option<i64>, Query, minimum = 1, maximum = 500, description = "items per page (default 50)"), ("offset" = Option<i64>, Query, minimum = 0, description = "items to skip (default 0)")),
    responses((status = 200, body = Page<DiagnosisSummary>)))]
pub async fn list_diagnoses(
    State(s): State<AppState>,
    RawQuery(q): RawQuery,
) -> ApiResult<Json<Page<DiagnosisSummary>>> {
    crate::serve::resources::page(
        &s,
        q.as_deref(),
        "SELECT COUNT(*) FROM diagnoses",
        "SELECT * FROM diagnoses ORDER BY id",
        summary_row,
    )
    .await
}

/// One diagnosis: its report (`piezolab.diagnosis/1`) and the augmented model.
#[utoipa::path(get, path = "/api/diagnoses/{id}", params(("id" = i64, Path, description = "the diagnosis's id")),
    responses((status = 200, body = DiagnosisOut), (status = 404, description = "no diagnosis has this id", body = api::lab::ErrorBody)))]
pub async fn get_diagnosis(
    State(s): State<AppState>,
    Path(id): Path<i64>,
) -> ApiResult<Json<DiagnosisOut>> {
    Ok(Json(diagnosis_row(&fetch_row(&s, id).await?)?))
}

/// Deletes a diagnosis (a model accepted from it stays).
#[utoipa::path(delete, path = "/api/diagnoses/{id}", params(("id" = i64, Path, description = "the diagnosis's id")),
    responses((status = 204, description = "deleted"), (status = 404, description = "no diagnosis has this id", body = api::lab::ErrorBody)))]
pub async fn delete_diagnosis(
    State(s): State<AppState>,
    Path(id): Path<i64>,
) -> ApiResult<StatusCode> {
    crate::serve::resources::delete_by_id(&s, "diagnoses", "diagnosis", id).await
}

/// Saves the diagnosis's augmented model as a new model, with its provenance (the
/// diagnosis, the base model, the recording and the effects added); 409 when the
/// diagnosis names nothing to add.
#[utoipa::path(post, path = "/api/diagnoses/{id}/accept", params(("id" = i64, Path, description = "the diagnosis's id")), request_body = AcceptIn,
    responses((status = 201, body = ModelOut), (status = 404, description = "no diagnosis has this id", body = api::lab::ErrorBody),
        (status = 409, description = "the diagnosis names nothing to add", body = api::lab::ErrorBody),
        (status = 422, description = "the name is refused, or `stage_id` names no stage", body = api::lab::ErrorBody)))]
pub async fn accept_diagnosis(
    State(s): State<AppState>,
    Path(id): Path<i64>,
    bytes: Bytes,
) -> ApiResult<(StatusCode, Json<ModelOut>)> {
    let row = fetch_row(&s, id).await?;
    let input: AcceptIn = body::json(&bytes)?;
    let name = body::name("name", &input.name)?;
    let d = diagnosis_row(&row)?;
    let added: Vec<&str> = findings(&d.report)
        .iter()
        .filter(|f| f["extension"].is_object())
        .filter_map(|f| f["effect"].as_str())
        .collect();
    if added.is_empty() {
        let why = if findings(&d.report).is_empty() {
            format!(
                "diagnosis {id} found no mismatch: the model as given explains the recording, so there is nothing to add"
            )
        } else {
            format!(
                "diagnosis {id} names only an unexplained remainder: there is no model extension to add"
            )
        };
        let mut e = ApiError::new(StatusCode::CONFLICT, why);
        e.body.allowed = Some("a diagnosis with at least one named finding".to_owned());
        return Err(e);
    }
    let augmented: Option<String> = row.try_get("augmented_model_json")?;
    let model = augmented
        .as_deref()
        .map(Model::from_json)
        .transpose()
        .map_err(|e| ApiError::internal("reading an augmented model", &e))?
        .ok_or_else(|| {
            ApiError::new(
                StatusCode::CONFLICT,
                format!("diagnosis {id} was stored without its augmented model"),
            )
        })?;
    let stage_id = match input.stage_id {
        Some(sid) => {
            let found: Option<i64> = sqlx::query_scalar("SELECT id FROM stages WHERE id = ?")
                .bind(sid)
                .fetch_optional(&s.db)
                .await?;
            if found.is_none() {
                return Err(unprocessable(
                    "stage_id",
                    format!("field `stage_id`: no stage with id {sid}"),
                    "the id of an existing stage (GET /api/stages)",
                ));
            }
            Some(sid)
        }
        None => match d.model_id {
            Some(mid) => {
                sqlx::query_scalar::<_, Option<i64>>("SELECT stage_id FROM models WHERE id = ?")
                    .bind(mid)
                    .fetch_optional(&s.db)
                    .await?
                    .flatten()
            }
            None => None,
        },
    };
    let provenance = json!({
        "procedure": "diagnosis (the mismatch finder, docs/diagnosis-format.md)",
        "diagnosis_id": id,
        "base_model_id": d.model_id,
        "recording_id": d.recording_id,
        "run_id": d.run_id,
        "added": added,
        "rmse_before_um": d.report["rmse_before_um"],
        "rmse_after_um": d.report["rmse_after_um"],
    });
    let out =
        crate::serve::resources::insert_model(&s.db, stage_id, &name, &model, &provenance).await?;
    Ok((StatusCode::CREATED, Json(out)))
}

/// Which plot of a diagnosis.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PlotKind {
    Residual,
    Overlay,
    Bode,
}

const PLOT_KINDS: &str = "residual, overlay, bode";

/// `residual.svg` (or `residual`, `bode.png`, ...) → (kind, format from the name).
fn plot_file(file: &str) -> ApiResult<(PlotKind, Option<ImageFormat>)> {
    let (stem, ext) = match file.rsplit_once('.') {
        Some((stem, ext)) => (stem, Some(image_format(ext, "format")?)),
        None => (file, None),
    };
    let kind = match stem {
        "residual" => PlotKind::Residual,
        "overlay" => PlotKind::Overlay,
        "bode" => PlotKind::Bode,
        other => {
            return Err(ApiError::field(
                StatusCode::NOT_FOUND,
                "plot",
                format!("no diagnosis plot `{other}`"),
                format!("KIND.svg or KIND.png, KIND one of {PLOT_KINDS}"),
            ));
        }
    };
    Ok((kind, ext))
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlotQuery {
    format: Option<String>,
    width: Option<u32>,
    height: Option<u32>,
}

/// A stored model text of a diagnosis row, or a 409 saying it is missing.
fn row_model(row: &SqliteRow, column: &str, id: i64) -> ApiResult<Model> {
    let text: Option<String> = row.try_get(column)?;
    let text = text.ok_or_else(|| {
        ApiError::new(
            StatusCode::CONFLICT,
            format!("diagnosis {id} was stored without its models"),
        )
    })?;
    Model::from_json(&text).map_err(|e| ApiError::internal("reading a diagnosis's model", &e))
}

/// A plot of a diagnosis, re-simulated from its stored models and its recording:
/// `residual` (measured minus simulated, before and after the findings, their time
/// windows shaded), `overlay` (measured, model, augmented model) or `bode` (the linear
/// chain of the model and of the augmented model, the findings' bands shaded); as
/// `.svg` (default) or `.png`, `?format=` overriding; `?width=&height=` in px.
#[utoipa::path(get, path = "/api/diagnoses/{id}/plot/{file}", params(("id" = i64, Path, description = "the diagnosis's id"),
        ("file" = String, Path, pattern = "^(residual|overlay|bode)(\\.(svg|png))?$", description = "residual, overlay or bode, with .svg or .png"),
        ("format" = Option<ImageFormat>, Query, description = "overrides the file's extension (default svg)"),
        ("width" = Option<u32>, Query, minimum = 200, maximum = 4000, description = "px (default 900)"),
        ("height" = Option<u32>, Query, minimum = 200, maximum = 4000, description = "px (default 420)")),
    responses((status = 200, description = "the image", content(("image/svg+xml"), ("image/png"))),
        (status = 404, description = "no diagnosis has this id", body = api::lab::ErrorBody),
        (status = 409, description = "the recording or the models the diagnosis was made on are gone", body = api::lab::ErrorBody),
        (status = 422, description = "a size out of range, or a recording that no longer has the diagnosis's columns", body = api::lab::ErrorBody)))]
pub async fn diagnosis_plot(
    State(s): State<AppState>,
    Path((id, file)): Path<(i64, String)>,
    RawQuery(q): RawQuery,
) -> ApiResult<Response> {
    let (kind, ext) = plot_file(&file)?;
    let q: PlotQuery = body::query(q.as_deref())?;
    let format = match q.format.as_deref() {
        Some(f) => image_format(f, "format")?,
        None => ext.unwrap_or(ImageFormat::Svg),
    };
    let row = fetch_row(&s, id).await?;
    let d = diagnosis_row(&row)?;
    let base = row_model(&row, "model_json", id)?;
    let augmented = row_model(&row, "augmented_model_json", id)?;
    if kind == PlotKind::Bode {
        return bode_image(id, &d.report, &base, &augmented, format);
    }
    let rec = plotted_recording(&s, id, &d).await?;
    let u = column(&rec, "input", &d.input)?;
    let y = column(&rec, "output", &d.output)?;
    let view = TimeView {
        kind,
        id,
        unit: d.report["unit"].as_str().unwrap_or("").to_owned(),
        ts_s: rec.ts_s(),
        t0_s: rec.t0_s(),
        windows: findings(&d.report)
            .iter()
            .filter_map(|f| f["time_windows_s"].as_array())
            .flatten()
            .filter_map(interval)
            .collect(),
        size: (q.width.unwrap_or(900), q.height.unwrap_or(420)),
        format,
    };
    // Two simulations of the whole recording and the rendering: CPU work.
    tokio::task::spawn_blocking(move || time_image(&view, &base, &augmented, &u, &y))
        .await
        .map_err(|e| ApiError::internal("rendering a plot", &e))?
}

/// The Bode plot of a diagnosis: the linear chains of the model as given and of the
/// augmented model, with the findings' bands.
fn bode_image(
    id: i64,
    report: &Value,
    base: &Model,
    augmented: &Model,
    format: ImageFormat,
) -> ApiResult<Response> {
    let bands: Vec<Band> = findings(report)
        .iter()
        .filter_map(|f| {
            Some(Band {
                label: format!("{} band", f["effect"].as_str().unwrap_or("finding")),
                band_hz: interval(&f["band_hz"])?,
            })
        })
        .collect();
    let curve = |m: &Model, label: &str| {
        // From 0.01 Hz: a creep's corner (1/(2π τ), τ up to 100 s) lies low.
        linear_chain_curve(m, 0.01, f64::INFINITY, label)
            .map_err(|e| ApiError::internal("a diagnosis's Bode curve", &e))
    };
    let curves = [
        curve(base, "model as given (linear part)")?,
        curve(augmented, "with the findings")?,
    ];
    let title = format!("diagnosis {id}: Bode, model and augmented model");
    image(
        format,
        || bode_bands_svg(&title, &curves, &bands),
        || bode_bands_png(&title, &curves, &bands),
    )
}

/// The recording diagnosis `id` was made on; a 409 once it has been deleted.
async fn plotted_recording(s: &AppState, id: i64, d: &DiagnosisOut) -> ApiResult<Recording> {
    match (d.recording_id, d.run_id) {
        (Some(rid), _) => crate::serve::recordings::load(s, rid).await,
        (None, Some(run)) => crate::serve::runs::run_recording(s, run).await,
        (None, None) => Err(ApiError::new(
            StatusCode::CONFLICT,
            format!("the recording diagnosis {id} was made on has been deleted"),
        )),
    }
}

/// What a time plot of a diagnosis shows, besides the models and the samples.
struct TimeView {
    kind: PlotKind,
    id: i64,
    unit: String,
    ts_s: f64,
    t0_s: f64,
    /// The findings' time windows, shaded.
    windows: Vec<(f64, f64)>,
    /// Width and height, px.
    size: (u32, u32),
    format: ImageFormat,
}

/// The residual or the overlay plot: both models simulated on the input `u`, against
/// the measured `y`.
fn time_image(
    v: &TimeView,
    base: &Model,
    augmented: &Model,
    u: &[f64],
    y: &[f64],
) -> ApiResult<Response> {
    let simulate = |m: &Model| m.simulate(u).map_err(|e| ApiError::invalid("input", &e));
    let (y_base, y_aug) = (simulate(base)?, simulate(augmented)?);
    let rms = |r: &[f64]| (r.iter().map(|v| v * v).sum::<f64>() / r.len().max(1) as f64).sqrt();
    let (r_base, r_aug): (Vec<f64>, Vec<f64>) = y
        .iter()
        .zip(&y_base)
        .zip(&y_aug)
        .map(|((m, b), a)| (m - b, m - a))
        .unzip();
    let (id, unit) = (v.id, &v.unit);
    let (title, y_desc, series, zero_line) = match v.kind {
        PlotKind::Residual => (
            format!("diagnosis {id}: residual, measured - simulated"),
            format!("y - model ({unit})"),
            vec![
                Series {
                    label: format!("model as given, RMS {:.4} {unit}", rms(&r_base)),
                    values: &r_base,
                    color: ERROR_COLOR,
                },
                Series {
                    label: format!("with the findings, RMS {:.4} {unit}", rms(&r_aug)),
                    values: &r_aug,
                    color: POSITION_COLOR,
                },
            ],
            true,
        ),
        _ => (
            format!("diagnosis {id}: measured and simulated output"),
            format!("y ({unit})"),
            vec![
                Series {
                    label: "measured".to_owned(),
                    values: y,
                    color: POSITION_COLOR,
                },
                Series {
                    label: "model as given".to_owned(),
                    values: &y_base,
                    color: REFERENCE_COLOR,
                },
                Series {
                    label: "with the findings".to_owned(),
                    values: &y_aug,
                    color: AUGMENTED_COLOR,
                },
            ],
            false,
        ),
    };
    let plot = TimePlot {
        ts_s: v.ts_s,
        t0_s: v.t0_s,
        title: &title,
        y_desc,
        series,
        shaded_s: &v.windows,
        shade_label: "the findings' windows",
        zero_line,
    };
    let (w, h) = v.size;
    image(
        v.format,
        || time_plot_svg(&plot, w, h),
        || time_plot_png(&plot, w, h),
    )
}
