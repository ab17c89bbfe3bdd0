//! Plots rendered on the server with plotters: a run's trace, tracking error and
//! hysteresis loop, and a model's Bode diagram, as SVG or PNG.

use axum::extract::{Path, RawQuery, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use control::model::Model;
use serde::Deserialize;

use crate::bode_plot::{bode_png, bode_svg, model_curve};
use crate::run_plot::{RunPlotKind, RunTrace, run_plot_png, run_plot_svg};
use crate::serve::AppState;
use crate::serve::body;
use crate::serve::error::{ApiError, ApiResult};
use crate::serve::runs::fetch_run;

/// An image format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, utoipa::ToSchema)]
#[schema(rename_all = "lowercase")]
pub enum ImageFormat {
    /// Scalable vector graphics.
    Svg,
    /// Portable network graphics.
    Png,
}

/// `svg` or `png`, or a 400 naming `field`.
pub(crate) fn image_format(text: &str, field: &str) -> ApiResult<ImageFormat> {
    match text {
        "svg" => Ok(ImageFormat::Svg),
        "png" => Ok(ImageFormat::Png),
        other => Err(ApiError::field(
            StatusCode::BAD_REQUEST,
            field,
            format!("`{field}`: `{other}` is not allowed"),
            "svg, png",
        )),
    }
}

/// The image drawn by `svg` or `png`, with its content type.
pub(crate) fn image(
    format: ImageFormat,
    svg: impl FnOnce() -> Result<String, crate::bode_plot::PlotError>,
    png: impl FnOnce() -> Result<Vec<u8>, crate::bode_plot::PlotError>,
) -> ApiResult<Response> {
    let plot_error = |e: crate::bode_plot::PlotError| ApiError::invalid("", &e);
    Ok(match format {
        ImageFormat::Svg => (
            [(header::CONTENT_TYPE, "image/svg+xml")],
            svg().map_err(plot_error)?,
        )
            .into_response(),
        ImageFormat::Png => (
            [(header::CONTENT_TYPE, "image/png")],
            png().map_err(plot_error)?,
        )
            .into_response(),
    })
}

#[derive(Debug, Deserialize)]
struct SizeQuery {
    width: Option<u32>,
    height: Option<u32>,
    run_id: Option<i64>,
}

/// `trace.svg` → (kind, format).
fn plot_file(file: &str) -> ApiResult<(RunPlotKind, ImageFormat)> {
    let (kind, ext) = file.rsplit_once('.').ok_or_else(|| {
        ApiError::field(
            StatusCode::BAD_REQUEST,
            "plot",
            format!("`{file}` is not allowed"),
            "KIND.svg or KIND.png, KIND one of trace, error, hysteresis",
        )
    })?;
    let kind: RunPlotKind = kind.parse().map_err(|e: crate::bode_plot::PlotError| {
        ApiError::field(
            StatusCode::NOT_FOUND,
            "plot",
            e.to_string(),
            RunPlotKind::ALLOWED,
        )
    })?;
    Ok((kind, image_format(ext, "format")?))
}

/// Renders plot `file` of run `id`.
pub async fn run_plot(s: &AppState, id: i64, file: &str, raw: Option<&str>) -> ApiResult<Response> {
    let (kind, format) = plot_file(file)?;
    let q: SizeQuery = body::query(raw)?;
    let run = fetch_run(s, id).await?;
    // Read in bounded memory: the samples the plot can show, whatever the run's length.
    let src = crate::serve::stream::RunSource {
        pool: s.db.clone(),
        run_id: id,
        sample_rate_hz: run.sample_rate_hz,
        unit: run.output_unit.clone(),
    };
    let sub = crate::serve::stream::plot_subset(&src, kind == RunPlotKind::Hysteresis).await?;
    let title = format!("run {id}: {} ({})", run.label, run.reference);
    let (w, h) = (q.width.unwrap_or(900), q.height.unwrap_or(500));
    let ts_s = 1.0 / run.sample_rate_hz;
    let t0_s = sub.k0 as f64 * ts_s;
    // Rendering is CPU work: keep it off the async workers.
    tokio::task::spawn_blocking(move || {
        let trace = RunTrace {
            model_y: None,
            ts_s,
            t0_s,
            r: &sub.r,
            y: &sub.y,
            u_v: &sub.u_v,
            unit: &run.output_unit,
            title: &title,
            ticks: Some((&sub.k, sub.total)),
        };
        image(
            format,
            || run_plot_svg(kind, &trace, w, h),
            || run_plot_png(kind, &trace, w, h),
        )
    })
    .await
    .map_err(|e| ApiError::internal("rendering a plot", &e))?
}

/// A plot of a run: `trace`, `error` or `hysteresis`, as `.svg` or `.png`;
/// `?width=&height=` in px (200-4000, default 900 × 500).
#[utoipa::path(get, path = "/api/runs/{id}/plot/{file}", params(("id" = i64, Path, description = "the run's id"),
        ("file" = String, Path, pattern = "^(trace|error|hysteresis)\\.(svg|png)$", description = "KIND.svg or KIND.png, KIND one of trace, error, hysteresis"),
        ("width" = Option<u32>, Query, minimum = 200, maximum = 4000, description = "px (default 900)"), ("height" = Option<u32>, Query, minimum = 200, maximum = 4000, description = "px (default 500)")),
    responses((status = 200, description = "the image", content(("image/svg+xml"), ("image/png"))),
        (status = 404, description = "no run has this id", body = api::lab::ErrorBody),
        (status = 422, description = "the run has nothing to plot", body = api::lab::ErrorBody)))]
pub async fn run_plot_handler(
    State(s): State<AppState>,
    Path((id, file)): Path<(i64, String)>,
    RawQuery(q): RawQuery,
) -> ApiResult<Response> {
    run_plot(&s, id, &file, q.as_deref()).await
}

#[derive(Debug, Deserialize)]
struct BodeQuery {
    format: Option<String>,
    fmin_hz: Option<f64>,
    fmax_hz: Option<f64>,
}

/// A model's Bode diagram (its linear part with the input delay): `?format=svg|png`,
/// `?fmin_hz=&fmax_hz=` (default 0.1 Hz to Nyquist).
#[utoipa::path(get, path = "/api/models/{id}/bode", params(("id" = i64, Path, description = "the model's id"),
        ("format" = Option<ImageFormat>, Query, description = "default svg"),
        ("fmin_hz" = Option<f64>, Query, description = "lowest frequency, Hz (default 0.1)"), ("fmax_hz" = Option<f64>, Query, description = "highest frequency, Hz (default: Nyquist)")),
    responses((status = 200, description = "the image", content(("image/svg+xml"), ("image/png"))),
        (status = 404, description = "no model has this id", body = api::lab::ErrorBody),
        (status = 422, description = "the band is empty or not below Nyquist", body = api::lab::ErrorBody)))]
pub async fn model_bode(
    State(s): State<AppState>,
    Path(id): Path<i64>,
    RawQuery(q): RawQuery,
) -> ApiResult<Response> {
    let q: BodeQuery = body::query(q.as_deref())?;
    let format = image_format(q.format.as_deref().unwrap_or("svg"), "format")?;
    let (name, json): (String, String) =
        sqlx::query_as("SELECT name, model_json FROM models WHERE id = ?")
            .bind(id)
            .fetch_optional(&s.db)
            .await?
            .ok_or_else(|| ApiError::not_found("model", id))?;
    let model =
        Model::from_json(&json).map_err(|e| ApiError::internal("reading a stored model", &e))?;
    let curve = model_curve(
        &model,
        q.fmin_hz.unwrap_or(0.1),
        q.fmax_hz.unwrap_or(f64::INFINITY),
    )
    .map_err(|e| {
        ApiError::field(
            StatusCode::UNPROCESSABLE_ENTITY,
            "fmin_hz",
            e.to_string(),
            "0 < fmin_hz < fmax_hz <= Nyquist",
        )
    })?;
    let title = format!("Bode: model {id} ({name})");
    let curves = [curve];
    image(
        format,
        || bode_svg(&title, &curves),
        || bode_png(&title, &curves),
    )
}

#[derive(Debug, Deserialize)]
struct MeasuredBodeQuery {
    model_id: Option<i64>,
    input: Option<String>,
    output: Option<String>,
    format: Option<String>,
    min_coherence: Option<f64>,
}

/// A recording's measured frequency response (H1, the bins whose coherence reaches
/// `min_coherence`, default 0.8) beside a stored model's: `?model_id=&format=svg|png`.
#[utoipa::path(get, path = "/api/recordings/{id}/bode", params(("id" = i64, Path, description = "the recording's id"),
        ("model_id" = Option<i64>, Query, description = "a stored model to draw beside it"),
        ("input" = Option<String>, Query, description = "the input column (default u)"), ("output" = Option<String>, Query, description = "the output column (default y)"),
        ("format" = Option<ImageFormat>, Query, description = "default svg"), ("min_coherence" = Option<f64>, Query, description = "bins of lower coherence are left out (default 0.8)")),
    responses((status = 200, description = "the image", content(("image/svg+xml"), ("image/png"))),
        (status = 404, description = "no recording, or no model, has this id", body = api::lab::ErrorBody),
        (status = 422, description = "no such column, or a recording too short for an estimate", body = api::lab::ErrorBody)))]
pub async fn recording_bode(
    State(s): State<AppState>,
    Path(id): Path<i64>,
    RawQuery(q): RawQuery,
) -> ApiResult<Response> {
    let q: MeasuredBodeQuery = body::query(q.as_deref())?;
    let format = image_format(q.format.as_deref().unwrap_or("svg"), "format")?;
    let min_coh = q.min_coherence.unwrap_or(0.8);
    let rec = crate::serve::recordings::load(&s, id).await?;
    let col = |name: Option<&str>, default: &str, field: &str| -> ApiResult<Vec<f64>> {
        let name = name.unwrap_or(default);
        rec.values(name).map(<[f64]>::to_vec).ok_or_else(|| {
            ApiError::field(
                StatusCode::UNPROCESSABLE_ENTITY,
                field,
                format!("`{field}`: the recording has no column `{name}`"),
                rec.columns()
                    .iter()
                    .map(|c| c.name().to_owned())
                    .collect::<Vec<_>>()
                    .join(", "),
            )
        })
    };
    let u = col(q.input.as_deref(), "u", "input")?;
    let y = col(q.output.as_deref(), "y", "output")?;
    let fs = rec.sample_rate_hz();
    let model = match q.model_id {
        Some(mid) => {
            let json: String = sqlx::query_scalar("SELECT model_json FROM models WHERE id = ?")
                .bind(mid)
                .fetch_optional(&s.db)
                .await?
                .ok_or_else(|| ApiError::not_found("model", mid))?;
            Some(
                Model::from_json(&json)
                    .map_err(|e| ApiError::internal("reading a stored model", &e))?,
            )
        }
        None => None,
    };
    let title = format!(
        "Bode: recording {id}{}",
        q.model_id
            .map(|m| format!(" and model {m}"))
            .unwrap_or_default()
    );
    tokio::task::spawn_blocking(move || {
        let seg = crate::identify_dynamics::default_segment(u.len(), 1 << 16);
        let frf = control::metrics::h1_estimate(&u, &y, fs, seg)
            .map_err(|e| ApiError::invalid("recording", &e))?;
        let mut curves = vec![crate::bode_plot::Curve {
            label: format!("measured (H1, coherence >= {min_coh})"),
            points: crate::bode_plot::measured_points(&frf, min_coh),
            measured: true,
        }];
        if let Some(m) = &model {
            curves.push(
                model_curve(m, fs / seg as f64, fs / 2.0)
                    .map_err(|e| ApiError::invalid("model_id", &e))?,
            );
        }
        image(
            format,
            || bode_svg(&title, &curves),
            || bode_png(&title, &curves),
        )
    })
    .await
    .map_err(|e| ApiError::internal("rendering a plot", &e))?
}

/// A recording's hysteresis loop (y against u) beside a stored model's output for the
/// same input: `?model_id=&input=u&output=y&format=svg|png&width=&height=`.
#[utoipa::path(get, path = "/api/recordings/{id}/hysteresis", params(("id" = i64, Path, description = "the recording's id"),
        ("model_id" = i64, Query, description = "the stored model whose output is drawn beside it"),
        ("input" = Option<String>, Query, description = "the input column (default u)"), ("output" = Option<String>, Query, description = "the output column (default y)"),
        ("format" = Option<ImageFormat>, Query, description = "default svg"),
        ("width" = Option<u32>, Query, minimum = 200, maximum = 4000, description = "px (default 700)"), ("height" = Option<u32>, Query, minimum = 200, maximum = 4000, description = "px (default 560)")),
    responses((status = 200, description = "the image", content(("image/svg+xml"), ("image/png"))),
        (status = 404, description = "no recording, or no model, has this id", body = api::lab::ErrorBody),
        (status = 422, description = "no such column, or a model that cannot simulate the input", body = api::lab::ErrorBody)))]
pub async fn recording_loop(
    State(s): State<AppState>,
    Path(id): Path<i64>,
    RawQuery(q): RawQuery,
) -> ApiResult<Response> {
    #[derive(Debug, Deserialize)]
    struct LoopQuery {
        model_id: i64,
        input: Option<String>,
        output: Option<String>,
        format: Option<String>,
        width: Option<u32>,
        height: Option<u32>,
    }
    let q: LoopQuery = body::query(q.as_deref())?;
    let format = image_format(q.format.as_deref().unwrap_or("svg"), "format")?;
    let rec = crate::serve::recordings::load(&s, id).await?;
    let column = |name: Option<&str>, default: &str| -> ApiResult<Vec<f64>> {
        let name = name.unwrap_or(default);
        rec.values(name).map(<[f64]>::to_vec).ok_or_else(|| {
            ApiError::field(
                StatusCode::UNPROCESSABLE_ENTITY,
                if default == "u" { "input" } else { "output" },
                format!("the recording has no column `{name}`"),
                rec.columns()
                    .iter()
                    .map(|c| c.name().to_owned())
                    .collect::<Vec<_>>()
                    .join(", "),
            )
        })
    };
    let u = column(q.input.as_deref(), "u")?;
    let y = column(q.output.as_deref(), "y")?;
    let json: String = sqlx::query_scalar("SELECT model_json FROM models WHERE id = ?")
        .bind(q.model_id)
        .fetch_optional(&s.db)
        .await?
        .ok_or_else(|| ApiError::not_found("model", q.model_id))?;
    let model =
        Model::from_json(&json).map_err(|e| ApiError::internal("reading a stored model", &e))?;
    let unit = rec
        .column(q.output.as_deref().unwrap_or("y"))
        .map(|c| c.unit().to_owned())
        .unwrap_or_default();
    let (ts_s, t0_s) = (rec.ts_s(), rec.t0_s());
    let title = format!("recording {id} and model {}", q.model_id);
    let (w, h) = (q.width.unwrap_or(700), q.height.unwrap_or(560));
    tokio::task::spawn_blocking(move || {
        let y_model = model
            .simulate(&u)
            .map_err(|e| ApiError::invalid("model_id", &e))?;
        let trace = RunTrace {
            model_y: Some(&y_model),
            ticks: None,
            ts_s,
            t0_s,
            r: &y_model,
            y: &y,
            u_v: &u,
            unit: &unit,
            title: &title,
        };
        image(
            format,
            || run_plot_svg(RunPlotKind::Hysteresis, &trace, w, h),
            || run_plot_png(RunPlotKind::Hysteresis, &trace, w, h),
        )
    })
    .await
    .map_err(|e| ApiError::internal("rendering a plot", &e))?
}

/// A plot of a shared run (`?run_id=` picks one run of a shared comparison).
#[utoipa::path(get, path = "/api/share/{token}/plot/{file}", params(("token" = String, Path, description = "the share link's token"),
        ("file" = String, Path, pattern = "^(trace|error|hysteresis)\\.(svg|png)$", description = "KIND.svg or KIND.png, KIND one of trace, error, hysteresis"),
        ("run_id" = Option<i64>, Query, description = "which run of a shared comparison (default the first)"), ("width" = Option<u32>, Query, minimum = 200, maximum = 4000, description = "px (default 900)"), ("height" = Option<u32>, Query, minimum = 200, maximum = 4000, description = "px (default 500)")),
    responses((status = 200, description = "the image", content(("image/svg+xml"), ("image/png"))),
        (status = 404, description = "no live share link has this token, or the run is not part of it", body = api::lab::ErrorBody),
        (status = 422, description = "the run has nothing to plot", body = api::lab::ErrorBody)))]
pub async fn shared_plot(
    State(s): State<AppState>,
    Path((token, file)): Path<(String, String)>,
    RawQuery(q): RawQuery,
) -> ApiResult<Response> {
    let share = crate::serve::share::resolve(&s, &token).await?;
    let query: SizeQuery = body::query(q.as_deref())?;
    let id = query.run_id.unwrap_or(share.run_ids[0]);
    if !share.run_ids.contains(&id) {
        return Err(ApiError::new(
            StatusCode::NOT_FOUND,
            format!("run {id} is not part of this share link"),
        ));
    }
    run_plot(&s, id, &file, q.as_deref()).await
}
