//! One log line per request (method, matched route, status, latency) and the request
//! counter of `/metrics`. The route is the router's template (`/api/runs/{id}`), never
//! the path as sent, and the query is never logged: share tokens and `access_token`
//! stay out of the log.

use std::time::Instant;

use axum::extract::{MatchedPath, Request, State};
use axum::middleware::Next;
use axum::response::Response;

use crate::serve::AppState;

/// The route a request is counted and logged under: the matched template, or for a
/// path no route matched, `/api/*` or `/*` (the dashboard's files).
fn route_of(req: &Request) -> String {
    match req.extensions().get::<MatchedPath>() {
        Some(m) => m.as_str().to_owned(),
        None if req.uri().path().starts_with("/api/") => "/api/*".to_owned(),
        None => "/*".to_owned(),
    }
}

/// Logs and counts every request; the outermost layer but the arrival stamp.
pub async fn log(State(state): State<AppState>, req: Request, next: Next) -> Response {
    let start = Instant::now();
    let method = req.method().clone();
    let route = route_of(&req);
    let response = next.run(req).await;
    let status = response.status().as_u16();
    let latency_ms = start.elapsed().as_secs_f64() * 1e3;
    state.metrics.request(method.as_str(), &route, status);
    tracing::info!(
        target: "piezolab::http",
        method = %method,
        route = %route,
        status,
        latency_ms = format_args!("{latency_ms:.3}"),
        "request"
    );
    response
}
