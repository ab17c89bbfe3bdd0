//! `GET /api/openapi.json`: the OpenAPI 3 document, generated from the handlers'
//! annotations and the body types of `api::lab`.

use axum::Json;
use utoipa::OpenApi;

use crate::serve::{compare, diagnoses, jobs, live, plots, recordings, resources, runs, share};

/// The API's description.
#[derive(OpenApi)]
#[openapi(
    info(title = "piezolab", description = "Lab control for piezo-actuated nanopositioning stages: stages, models, controller configurations, runs, recordings, identification and diagnosis jobs, comparison tables and share links."),
    paths(
        resources::status,
        resources::list_stages, resources::create_stage, resources::get_stage, resources::update_stage, resources::delete_stage,
        resources::list_models, resources::create_model, resources::get_model, resources::delete_model,
        resources::list_configs, resources::create_config, resources::validate_config_handler, resources::get_config, resources::update_config, resources::delete_config,
        runs::list_runs, runs::start_run, runs::get_run, runs::delete_run, runs::stop_run, runs::estop_run, runs::swap_config, runs::run_events, runs::get_report,
        runs::download_recording, live::live, compare::comparison,
        plots::run_plot_handler, plots::model_bode, plots::shared_plot, plots::recording_bode, plots::recording_loop,
        jobs::create_job, jobs::get_job, jobs::list_jobs,
        diagnoses::list_diagnoses, diagnoses::get_diagnosis, diagnoses::delete_diagnosis, diagnoses::accept_diagnosis, diagnoses::diagnosis_plot,
        recordings::upload_recording, recordings::list_recordings, recordings::get_recording, recordings::delete_recording,
        recordings::download_recording,
        share::create_share, share::list_shares, share::revoke_share, share::shared_json, share::shared_recording,
    ),
    modifiers(&BearerAuth),
    security(("bearer" = []))
)]
pub struct ApiDoc;

/// Declares the bearer-token scheme that non-loopback servers ask for.
struct BearerAuth;

impl utoipa::Modify for BearerAuth {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "bearer",
            SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build()),
        );
    }
}

/// The document as JSON.
pub async fn document() -> Json<utoipa::openapi::OpenApi> {
    Json(ApiDoc::openapi())
}
