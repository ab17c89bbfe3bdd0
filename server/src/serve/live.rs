//! `GET /api/runs/{id}/live`: the run's live frames (docs/live-frames.md) over a
//! WebSocket, one binary message each. A client that falls behind skips the frames
//! it missed (the frame numbers show the gap); nobody else notices.

use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Path, State};
use axum::http::StatusCode;
use axum::response::Response;
use tokio::sync::broadcast::error::RecvError;

use crate::serve::AppState;
use crate::serve::error::{ApiError, ApiResult};
use crate::serve::runs::fetch_run;

/// Upgrades to a WebSocket streaming the run's frames until it ends.
#[utoipa::path(get, path = "/api/runs/{id}/live", params(("id" = i64, Path, description = "the run's id")),
    responses((status = 101, description = "a WebSocket of binary frames, docs/live-frames.md"),
        (status = 400, description = "not a WebSocket upgrade request, or a bad id", body = api::lab::ErrorBody),
        (status = 404, description = "no run has this id", body = api::lab::ErrorBody),
        (status = 409, description = "the run is not running", body = api::lab::ErrorBody),
        (status = 503, description = "the run has as many live clients as it serves", body = api::lab::ErrorBody)))]
pub async fn live(
    State(s): State<AppState>,
    Path(id): Path<i64>,
    ws: WebSocketUpgrade,
) -> ApiResult<Response> {
    let run = fetch_run(&s, id).await?;
    let Some(active) = s.runs.get(id) else {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            format!(
                "run {id} is not running (status: {}); its recording is at /api/runs/{id}/recording",
                run.status
            ),
        ));
    };
    let Some((watcher, rx)) = active.subscribe() else {
        return Err(ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            format!(
                "run {id} has {} live clients already (the most one run serves)",
                crate::serve::experiment::MAX_WATCHERS
            ),
        ));
    };
    Ok(ws.on_upgrade(move |socket| stream(socket, rx, watcher)))
}

async fn stream(
    mut socket: WebSocket,
    mut rx: tokio::sync::broadcast::Receiver<axum::body::Bytes>,
    _watcher: crate::serve::experiment::Watcher,
) {
    loop {
        match rx.recv().await {
            Ok(frame) => {
                // The kind byte of the header (docs/live-frames.md).
                let end = frame.get(5) == Some(&api::live::kind::END);
                if socket.send(Message::Binary(frame)).await.is_err() {
                    return;
                }
                if end {
                    break;
                }
            }
            // Too slow: skip to the oldest frame still kept.
            Err(RecvError::Lagged(_)) => continue,
            Err(RecvError::Closed) => break,
        }
    }
    let _ = socket.send(Message::Close(None)).await;
}
