//! The server's one error type: an HTTP status and the JSON body
//! `{"error", "field", "allowed"}`. Internal failures are logged and answered with a
//! generic 500; their details never reach the client.

use api::lab::ErrorBody;
use axum::Json;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};

/// An error answer of the REST API.
#[derive(Debug, Clone, PartialEq)]
pub struct ApiError {
    /// The HTTP status.
    pub status: StatusCode,
    /// The body.
    pub body: ErrorBody,
}

/// The REST handlers' result.
pub type ApiResult<T> = Result<T, ApiError>;

impl ApiError {
    /// An error with a status and a message, naming no field.
    pub fn new(status: StatusCode, error: impl Into<String>) -> Self {
        Self {
            status,
            body: ErrorBody {
                error: error.into(),
                field: None,
                allowed: None,
            },
        }
    }

    /// An error about one field, with what the field allows.
    pub fn field(
        status: StatusCode,
        field: impl Into<String>,
        error: impl Into<String>,
        allowed: impl Into<String>,
    ) -> Self {
        Self {
            status,
            body: ErrorBody {
                error: error.into(),
                field: Some(field.into()),
                allowed: Some(allowed.into()),
            },
        }
    }

    /// 404 for a missing item.
    pub fn not_found(what: &str, id: impl std::fmt::Display) -> Self {
        Self::new(StatusCode::NOT_FOUND, format!("no {what} with id {id}"))
    }

    /// 422 from a library error whose message follows the house form
    /// ``field `F`: ... (allowed: A)``: the field gets `prefix.` before it.
    pub fn invalid(prefix: &str, error: &dyn std::fmt::Display) -> Self {
        let text = error.to_string();
        let (field, allowed) = field_and_allowed(&text);
        let field = match (prefix.is_empty(), field) {
            (true, f) => f,
            (false, Some(f)) => Some(format!("{prefix}.{f}")),
            (false, None) => Some(prefix.to_owned()),
        };
        Self {
            status: StatusCode::UNPROCESSABLE_ENTITY,
            body: ErrorBody {
                error: if prefix.is_empty() {
                    text
                } else {
                    format!("in `{prefix}`: {text}")
                },
                field,
                allowed,
            },
        }
    }

    /// 500: logs the cause on the server and tells the client only that it failed.
    pub fn internal(context: &str, cause: &dyn std::fmt::Display) -> Self {
        tracing::error!("{context}: {cause}");
        Self::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            format!("internal error while {context}; nothing was changed"),
        )
    }
}

/// Any database failure is internal.
impl From<sqlx::Error> for ApiError {
    fn from(e: sqlx::Error) -> Self {
        Self::internal("using the database", &e)
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        (self.status, Json(self.body)).into_response()
    }
}

/// Pulls the field and the allowed values out of a message of the form
/// ``... field `F`: ... (allowed: A)`` (the form every `control` error uses).
pub fn field_and_allowed(text: &str) -> (Option<String>, Option<String>) {
    let field = text.find("field `").and_then(|i| {
        let rest = &text[i + 7..];
        rest.find('`').map(|j| rest[..j].to_owned())
    });
    let field = field.or_else(|| {
        // `at `path` (line ...)`: the syntax errors of the JSON readers.
        text.find("at `").and_then(|i| {
            let rest = &text[i + 4..];
            rest.find('`')
                .map(|j| rest[..j].to_owned())
                .filter(|f| !f.is_empty() && f != ".")
        })
    });
    let allowed = text.rfind("(allowed: ").map(|i| {
        let rest = &text[i + 10..];
        let end = matching_paren(rest).unwrap_or(rest.len());
        rest[..end].to_owned()
    });
    (field, allowed)
}

/// The index of the `)` closing an already opened `(`.
fn matching_paren(s: &str) -> Option<usize> {
    let mut depth = 1usize;
    for (i, c) in s.char_indices() {
        match c {
            '(' => depth += 1,
            ')' => {
                depth -= 1;
                if depth == 0 {
                    return Some(i);
                }
            }
            _ => {}
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_field_and_the_allowed_range_come_out_of_a_control_message() {
        let (f, a) = field_and_allowed(
            "in `controller`: field `np`: 0 is not allowed (allowed: 1 <= np <= 64)",
        );
        assert_eq!(f.as_deref(), Some("np"));
        assert_eq!(a.as_deref(), Some("1 <= np <= 64"));
        let (f, a) = field_and_allowed(
            "field `x`: y (allowed: a model whose `hysteresis` is of kind `p` (classical))",
        );
        assert_eq!(f.as_deref(), Some("x"));
        assert_eq!(
            a.as_deref(),
            Some("a model whose `hysteresis` is of kind `p` (classical)")
        );
        let (f, a) =
            field_and_allowed("controller file: at `controller.kind` (line 1, column 5): unknown");
        assert_eq!(f.as_deref(), Some("controller.kind"));
        assert_eq!(a, None);
    }
}
