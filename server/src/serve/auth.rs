//! Bearer tokens: API tokens for scripts and browsers (`piezolab token create`),
//! share tokens for read-only links. Both are 128-bit random, shown once, stored as
//! their SHA-256.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::extract::{Request, State};
use axum::http::{StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use sha2::{Digest, Sha256};
use sqlx::SqlitePool;

use crate::serve::AppState;
use crate::serve::db::NOW;
use crate::serve::error::ApiError;

/// A new random token: 128 bits as 32 lowercase hex digits, after `prefix`.
pub fn new_token(prefix: &str) -> Result<String, getrandom::Error> {
    let mut bytes = [0u8; 16];
    getrandom::fill(&mut bytes)?;
    let mut s = String::with_capacity(prefix.len() + 32);
    s.push_str(prefix);
    for b in bytes {
        s.push_str(&format!("{b:02x}"));
    }
    Ok(s)
}

/// The SHA-256 of a token, hex.
pub fn token_hash(token: &str) -> String {
    let digest = Sha256::digest(token.as_bytes());
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// Creates an API token named `name`; returns its id and the token (shown only now).
pub async fn create_api_token(pool: &SqlitePool, name: &str) -> anyhow::Result<(i64, String)> {
    let token = new_token("plt_").map_err(|e| anyhow::anyhow!("the OS random source: {e}"))?;
    let id: i64 = sqlx::query_scalar(&format!(
        "INSERT INTO api_tokens (name, token_sha256, created_at) VALUES (?, ?, {NOW}) RETURNING id"
    ))
    .bind(name)
    .bind(token_hash(&token))
    .fetch_one(pool)
    .await?;
    Ok((id, token))
}

/// Whether `token` is a live API token.
pub async fn valid_api_token(pool: &SqlitePool, token: &str) -> Result<bool, sqlx::Error> {
    let found: Option<i64> = sqlx::query_scalar(
        "SELECT id FROM api_tokens WHERE token_sha256 = ? AND revoked_at IS NULL",
    )
    .bind(token_hash(token))
    .fetch_optional(pool)
    .await?;
    Ok(found.is_some())
}

/// How long a token checked against the database is trusted without a new look-up:
/// a revocation (`piezolab token revoke`) takes effect within this time.
pub const TOKEN_TRUST: Duration = Duration::from_secs(10);

/// Tokens most recently found valid, so that a request (an e-stop above all) does not
/// wait for the database on every call.
#[derive(Debug, Clone, Default)]
pub struct TokenCache(Arc<Mutex<HashMap<String, Instant>>>);

/// Tokens the cache holds at most; past that it starts again empty.
const TOKEN_CACHE_MAX: usize = 1024;

impl TokenCache {
    fn map(&self) -> std::sync::MutexGuard<'_, HashMap<String, Instant>> {
        // Inserts and look-ups only: a poisoned map is still consistent.
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Whether the token of this hash was found valid less than [`TOKEN_TRUST`] ago.
    fn trusted(&self, hash: &str) -> bool {
        self.map()
            .get(hash)
            .is_some_and(|at| at.elapsed() < TOKEN_TRUST)
    }

    fn remember(&self, hash: String) {
        let mut map = self.map();
        if map.len() >= TOKEN_CACHE_MAX {
            map.clear();
        }
        map.insert(hash, Instant::now());
    }
}

/// Paths anyone may read: the status, the API's description, share views, and
/// everything outside `/api` but `/metrics` (the dashboard's files, share pages).
pub fn public(path: &str) -> bool {
    !(path.starts_with("/api/") || path == "/metrics")
        || path == "/api/status"
        || path == "/api/openapi.json"
        || path.starts_with("/api/share/")
}

/// The access rule of the module doc, as middleware.
pub async fn require_token(State(state): State<AppState>, req: Request, next: Next) -> Response {
    if !state.token_required || public(req.uri().path()) {
        return next.run(req).await;
    }
    // Browsers cannot set headers on a WebSocket: `?access_token=` stands in for the
    // header there (and anywhere else).
    let from_query = req.uri().query().and_then(|q| {
        q.split('&')
            .find_map(|kv| kv.strip_prefix("access_token="))
            .map(str::to_owned)
    });
    let bearer = req
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
        .map(|v| v.trim().to_owned())
        .or(from_query);
    let bearer = bearer.as_deref();
    let unauthorized = |why: &str| {
        let mut e = ApiError::new(StatusCode::UNAUTHORIZED, why.to_owned());
        e.body.field = Some("Authorization".to_owned());
        e.body.allowed = Some("Bearer <token from `piezolab token create`>".to_owned());
        let mut r = e.into_response();
        r.headers_mut().insert(
            header::WWW_AUTHENTICATE,
            header::HeaderValue::from_static("Bearer"),
        );
        r
    };
    let Some(token) = bearer else {
        return unauthorized("this server needs an API token for this request");
    };
    let hash = token_hash(token);
    if state.tokens.trusted(&hash) {
        return next.run(req).await;
    }
    match valid_api_token(&state.db, token).await {
        Ok(true) => {
            state.tokens.remember(hash);
            next.run(req).await
        }
        Ok(false) => unauthorized("the token is not a valid API token (or was revoked)"),
        Err(e) => ApiError::from(e).into_response(),
    }
}
