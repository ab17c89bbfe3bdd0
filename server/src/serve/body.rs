//! Request parsing with errors that name the field: JSON bodies (through
//! `serde_path_to_error`), query strings, pagination; and the JSON form of the
//! rejections axum and tower-http answer by themselves (413, 404, 405, 408).

use axum::body::Bytes;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use serde::de::DeserializeOwned;

use crate::serve::error::{ApiError, ApiResult};

/// Parses a JSON body into `T`; a malformed body is 400 naming the field.
pub fn json<T: DeserializeOwned>(bytes: &Bytes) -> ApiResult<T> {
    let de = &mut serde_json::Deserializer::from_slice(bytes);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        let field = if path.is_empty() || path == "." {
            "body".to_owned()
        } else {
            path
        };
        ApiError::field(
            StatusCode::BAD_REQUEST,
            field.clone(),
            format!(
                "the request body is not valid: at `{field}` (line {}, column {}): {inner}",
                inner.line(),
                inner.column()
            ),
            "JSON of the documented shape (see /api/openapi.json)",
        )
    })
}

/// Parses a query string into `T`; a bad parameter is 400 naming it.
pub fn query<T: DeserializeOwned>(raw: Option<&str>) -> ApiResult<T> {
    serde_urlencoded::from_str(raw.unwrap_or("")).map_err(|e| {
        let text = e.to_string();
        ApiError::field(
            StatusCode::BAD_REQUEST,
            "query",
            format!("the query string is not valid: {text}"),
            "the documented parameters (see /api/openapi.json)",
        )
    })
}

/// `?limit=&offset=` of a list.
#[derive(Debug, Clone, Copy, Deserialize, Default)]
pub struct PageQuery {
    /// Items per page, 1-500 (default 50).
    pub limit: Option<i64>,
    /// Items to skip, >= 0 (default 0).
    pub offset: Option<i64>,
}

impl PageQuery {
    /// The limit and the offset, checked.
    pub fn checked(self) -> ApiResult<(i64, i64)> {
        let limit = self.limit.unwrap_or(50);
        if !(1..=500).contains(&limit) {
            return Err(ApiError::field(
                StatusCode::BAD_REQUEST,
                "limit",
                format!("query `limit`: {limit} is not allowed"),
                "1 <= limit <= 500",
            ));
        }
        let offset = self.offset.unwrap_or(0);
        if offset < 0 {
            return Err(ApiError::field(
                StatusCode::BAD_REQUEST,
                "offset",
                format!("query `offset`: {offset} is not allowed"),
                "offset >= 0",
            ));
        }
        Ok((limit, offset))
    }
}

/// A name of 1-100 characters (as sent), not only white space; trimmed.
pub fn name(field: &str, value: &str) -> ApiResult<String> {
    let v = value.trim();
    if v.is_empty() || value.chars().count() > 100 {
        return Err(ApiError::field(
            StatusCode::UNPROCESSABLE_ENTITY,
            field,
            format!("field `{field}`: \"{value}\" is not allowed"),
            "1 to 100 characters, not only spaces",
        ));
    }
    Ok(v.to_owned())
}

/// 404 for any `/api` path that names no endpoint.
pub async fn api_not_found(uri: axum::http::Uri) -> ApiError {
    ApiError::new(
        StatusCode::NOT_FOUND,
        format!("no endpoint {} (see /api/openapi.json)", uri.path()),
    )
}

/// Turns the plain-text rejections of the framework into the JSON error body.
pub async fn json_rejections(response: Response) -> Response {
    let status = response.status();
    let is_json = response
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/json"));
    if is_json || !(status.is_client_error() || status.is_server_error()) {
        return response;
    }
    let (field, allowed, error) = match status {
        StatusCode::PAYLOAD_TOO_LARGE => (
            Some("body"),
            Some(format!(
                "JSON bodies up to {} bytes, uploads up to {} bytes",
                super::JSON_LIMIT_BYTES,
                super::UPLOAD_LIMIT_BYTES
            )),
            "the request body is too large".to_owned(),
        ),
        StatusCode::REQUEST_TIMEOUT => (
            None,
            None,
            format!(
                "the request took longer than {} s",
                super::REQUEST_TIMEOUT_S
            ),
        ),
        StatusCode::METHOD_NOT_ALLOWED => (None, None, "method not allowed here".to_owned()),
        StatusCode::NOT_FOUND => (None, None, "not found".to_owned()),
        other => (
            None,
            None,
            other.canonical_reason().unwrap_or("error").to_owned(),
        ),
    };
    let mut e = ApiError::new(status, error);
    e.body.field = field.map(str::to_owned);
    e.body.allowed = allowed;
    e.into_response()
}
