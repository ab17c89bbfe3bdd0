//! `GET /api/openapi.json`: the OpenAPI 3.1 document, generated from the handlers'
//! annotations and the body types of `api::lab`, then completed where the annotations
//! cannot say it:
//!
//! - [`Access`]: the bearer scheme as it works (optional on loopback, needed off it),
//!   and no scheme at all on the public paths;
//! - [`Refusals`]: the answers the middleware and the extractors give on every
//!   operation of a kind (cross-site 403/421, timeout 408, missing token 401, bad
//!   parameters 400, unknown id 404, body too large 413, body not JSON 415, 500);
//! - [`embed_documents`]: the model and controller documents' own JSON Schemas
//!   (`docs/model.schema.json`, `docs/controller.schema.json`) for the bodies that
//!   carry them.

use std::sync::OnceLock;

use axum::Json;
use serde_json::Value;
use utoipa::OpenApi;
use utoipa::openapi::path::Operation;
use utoipa::openapi::security::SecurityRequirement;
use utoipa::openapi::{ContentBuilder, Ref, RefOr, Response, ResponseBuilder};

use crate::serve::{
    auth, compare, diagnoses, guard, jobs, live, plots, recordings, resources, runs, share,
};

/// The API's description.
#[derive(OpenApi)]
#[openapi(
    info(title = "piezolab", description = "Lab control for piezo-actuated nanopositioning stages: stages, models, controller configurations, runs, recordings, identification and diagnosis jobs, comparison tables and share links. Every error answer has the body `ErrorBody`."),
    paths(
        resources::status, document,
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
    components(schemas(api::lab::ErrorBody, plots::ImageFormat, crate::serve::stream::Format, recordings::UploadFormat)),
    modifiers(&Access, &Refusals),
    security((), ("bearer" = []))
)]
pub struct ApiDoc;

/// The name of the bearer scheme in the document.
const BEARER: &str = "bearer";

/// What the bearer scheme's description says of when it is needed.
const BEARER_RULE: &str = "An API token from `piezolab token create`, as `Authorization: Bearer <token>` (or `?access_token=<token>`, for WebSockets). \
Needed on every `/api` path but `/api/status`, `/api/openapi.json` and `/api/share/...` when the server is bound to an address other than loopback, \
or started with `--require-token`; a server on loopback started without it needs none (`GET /api/status` says which: `token_required`).";

/// Declares the bearer scheme with the rule of [`auth`], and marks the public paths
/// as needing no scheme at all.
struct Access;

impl utoipa::Modify for Access {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            BEARER,
            SecurityScheme::Http(
                HttpBuilder::new()
                    .scheme(HttpAuthScheme::Bearer)
                    .description(Some(BEARER_RULE))
                    .build(),
            ),
        );
        for (path, item) in openapi.paths.paths.iter_mut() {
            if auth::public(path) {
                for op in operations(item) {
                    op.security = Some(vec![SecurityRequirement::default()]);
                }
            }
        }
    }
}

/// The operations of a path item.
fn operations(item: &mut utoipa::openapi::PathItem) -> impl Iterator<Item = &mut Operation> {
    [
        &mut item.get,
        &mut item.put,
        &mut item.post,
        &mut item.delete,
        &mut item.patch,
    ]
    .into_iter()
    .flatten()
}

/// Adds to every operation the refusals that come from outside its handler (the
/// layers of [`crate::serve::app`] and the extractors), where its annotation does not
/// already list them with its own words.
struct Refusals;

impl utoipa::Modify for Refusals {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        for (path, item) in openapi.paths.paths.iter_mut() {
            for op in operations(item) {
                for (status, why) in refusals(path, op) {
                    op.responses
                        .responses
                        .entry(status.to_owned())
                        .or_insert_with(|| error_response(why));
                }
            }
        }
    }
}

/// The refusals an operation on `path` gets from the middleware and the extractors.
fn refusals(path: &str, op: &Operation) -> Vec<(&'static str, &'static str)> {
    let mut out = vec![
        (
            "403",
            "refused by the cross-site rules: an `Origin` of another site on a change, or a forwarded request to a server without tokens",
        ),
        ("408", "the request took longer than the server allows"),
        ("421", "the `Host` header does not name this server"),
    ];
    if !auth::public(path) {
        out.push(("401", "no valid API token, on a server that needs one"));
    }
    let has_params = op.parameters.as_ref().is_some_and(|p| !p.is_empty());
    if has_params || op.request_body.is_some() {
        out.push((
            "400",
            "a parameter or the body is not of the documented shape",
        ));
    }
    if path.contains('{') {
        out.push(("404", "nothing has this id (or this name)"));
    }
    if op.request_body.is_some() {
        out.push(("413", "the body is larger than the server reads"));
        if guard::needs_json(path) {
            out.push(("415", "the body is not declared `application/json`"));
        }
    }
    if !NO_DATABASE.contains(&path) {
        out.push((
            "500",
            "the server failed (the database); nothing was changed",
        ));
    }
    out
}

/// The paths whose handlers use neither the database nor anything else that can fail.
const NO_DATABASE: [&str; 2] = ["/api/status", "/api/openapi.json"];

/// An error answer with the `ErrorBody` schema.
fn error_response(description: &str) -> RefOr<Response> {
    RefOr::T(
        ResponseBuilder::new()
            .description(description)
            .content(
                "application/json",
                ContentBuilder::new()
                    .schema(Some(Ref::from_schema_name("ErrorBody")))
                    .build(),
            )
            .build(),
    )
}

/// A JSON Schema document of `docs/` that describes a body field.
struct Document {
    /// Its component's name.
    name: &'static str,
    /// The schema (draft 2020-12, as OpenAPI 3.1 reads it).
    schema: &'static str,
    /// The JSON pointers, in the generated document, of the fields it describes.
    fields: &'static [&'static str],
}

/// The model and controller documents and where they travel.
const DOCUMENTS: [Document; 2] = [
    Document {
        name: "ModelDocument",
        schema: include_str!("../../../docs/model.schema.json"),
        fields: &["/components/schemas/ModelIn/properties/model"],
    },
    Document {
        name: "ControllerDocument",
        schema: include_str!("../../../docs/controller.schema.json"),
        fields: &[
            "/components/schemas/ConfigIn/properties/config",
            "/components/schemas/SwapIn/properties/config",
        ],
    },
];

/// Puts each of [`DOCUMENTS`] into the components (its `$defs` as components of their
/// own, `NAME_DEF`) and points its fields at it. Panics when a field is not in `doc`
/// (a renamed body type), which the document's test catches.
pub fn embed_documents(doc: &mut Value) {
    for d in &DOCUMENTS {
        let mut schema: Value = serde_json::from_str(d.schema).expect("docs/ schemas are JSON");
        let defs = schema
            .as_object_mut()
            .and_then(|o| {
                o.remove("$schema");
                o.remove("$id");
                o.remove("$defs")
            })
            .unwrap_or(Value::Null);
        let prefix = format!("#/components/schemas/{}_", d.name);
        rewrite_refs(&mut schema, &prefix);
        let components = doc
            .pointer_mut("/components/schemas")
            .and_then(Value::as_object_mut)
            .expect("the document has component schemas");
        if let Value::Object(defs) = defs {
            for (def, mut s) in defs {
                rewrite_refs(&mut s, &prefix);
                components.insert(format!("{}_{def}", d.name), s);
            }
        }
        components.insert(d.name.to_owned(), schema);
        for field in d.fields {
            let slot = doc
                .pointer_mut(field)
                .unwrap_or_else(|| panic!("{field} is not in the document"));
            *slot = field_schema(slot, d.name);
        }
    }
}

/// `{"$ref"}` to component `name` in place of the field's generated `object` schema,
/// keeping its description and whether it may be null.
fn field_schema(generated: &Value, name: &str) -> Value {
    let reference = serde_json::json!({ "$ref": format!("#/components/schemas/{name}") });
    let nullable = generated["type"]
        .as_array()
        .is_some_and(|t| t.iter().any(|t| t == "null"));
    let mut out = if nullable {
        serde_json::json!({ "oneOf": [reference, { "type": "null" }] })
    } else {
        reference
    };
    if let Some(text) = generated.get("description") {
        out["description"] = text.clone();
    }
    out
}

/// Rewrites every `#/$defs/X` reference below `v` to `PREFIX X`.
fn rewrite_refs(v: &mut Value, prefix: &str) {
    match v {
        Value::Object(o) => {
            for (key, value) in o.iter_mut() {
                match (key.as_str(), value) {
                    ("$ref", Value::String(r)) => {
                        if let Some(def) = r.strip_prefix("#/$defs/") {
                            *r = format!("{prefix}{def}");
                        }
                    }
                    (_, value) => rewrite_refs(value, prefix),
                }
            }
        }
        Value::Array(a) => a.iter_mut().for_each(|x| rewrite_refs(x, prefix)),
        _ => {}
    }
}

/// The whole document as JSON.
pub fn document_json() -> Value {
    let mut doc = serde_json::to_value(ApiDoc::openapi()).expect("the document is JSON");
    embed_documents(&mut doc);
    doc
}

/// This document (OpenAPI 3.1).
#[utoipa::path(get, path = "/api/openapi.json",
    responses((status = 200, description = "the OpenAPI 3.1 document", content_type = "application/json", body = Object)))]
pub async fn document() -> Json<Value> {
    static DOCUMENT: OnceLock<Value> = OnceLock::new();
    Json(DOCUMENT.get_or_init(document_json).clone())
}
