//! When a request arrived: stamped by the outermost layer, before the cross-site
//! rules, the token check or any handler, so that a latency measured from it (the
//! e-stop's) includes everything the server does.

use std::time::Instant;

use axum::extract::Request;
use axum::middleware::Next;
use axum::response::Response;

/// The instant the request reached the server.
#[derive(Debug, Clone, Copy)]
pub struct Received(pub Instant);

/// Stamps every request with [`Received`].
pub async fn stamp(mut req: Request, next: Next) -> Response {
    req.extensions_mut().insert(Received(Instant::now()));
    next.run(req).await
}
