//! Cross-site protection, on by default: no web page the operator happens to visit
//! can drive the stage.
//!
//! - **Host** must name this server: `localhost` or a loopback address, the address
//!   it is bound to (any IP address when bound to all of them), or a name given with
//!   `--allowed-host`. A DNS-rebinding page reaches the server under its own domain
//!   name and is answered 421 before any handler runs.
//! - **Origin**: a state-changing request (any method but GET, HEAD, OPTIONS) and every
//!   WebSocket upgrade that carries an `Origin` from another site is refused with 403.
//!   Browsers send `Origin` on every cross-site POST, `no-cors` ones included; scripts
//!   (curl, `requests`) send none and are not affected.
//! - **Content-Type**: a JSON endpoint answers 415 to a body that is not declared
//!   `application/json`, so a form or a `text/plain` body never reaches a handler.
//! - **Proxies**: a server that needs no token (bound to loopback) refuses requests that
//!   carry forwarding headers, since a reverse proxy in front of it would otherwise
//!   hand the whole API to its network. Such a deployment needs `--require-token`.

use std::net::IpAddr;
use std::sync::Arc;

use axum::extract::{Request, State};
use axum::http::{HeaderMap, Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use crate::serve::AppState;
use crate::serve::error::ApiError;

/// The names this server answers to, and whether it runs without tokens.
#[derive(Debug, Clone, Default)]
pub struct SitePolicy {
    /// Host names given with `--allowed-host` (lower case, without port).
    allowed_hosts: Arc<[String]>,
    /// Whether `/api` needs a bearer token (then forwarding headers are allowed).
    token_required: bool,
    /// The address the server is bound to.
    bound: Option<IpAddr>,
}

impl SitePolicy {
    /// The policy of a server bound to `bound`, for `allowed_hosts` (names,
    /// case-insensitive, with or without port).
    pub fn new(bound: IpAddr, allowed_hosts: &[String], token_required: bool) -> Self {
        let names: Vec<String> = allowed_hosts
            .iter()
            .map(|h| host_name(h.trim()).to_ascii_lowercase())
            .filter(|h| !h.is_empty())
            .collect();
        Self {
            allowed_hosts: names.into(),
            token_required,
            bound: Some(bound),
        }
    }

    /// Whether `name` (a host without port) names this server.
    pub fn host_allowed(&self, name: &str) -> bool {
        let name = name.to_ascii_lowercase();
        let ip = name
            .trim_start_matches('[')
            .trim_end_matches(']')
            .parse::<IpAddr>()
            .ok();
        let bound = |ip: IpAddr| {
            ip.is_loopback() || self.bound.is_none_or(|b| b.is_unspecified() || b == ip)
        };
        name == "localhost" || ip.is_some_and(bound) || self.allowed_hosts.contains(&name)
    }

    /// Why the request is refused, if it is.
    fn check(&self, method: &Method, path: &str, headers: &HeaderMap) -> Option<ApiError> {
        let host = headers
            .get(header::HOST)
            .and_then(|v| v.to_str().ok())
            .unwrap_or("");
        if !self.host_allowed(host_name(host)) {
            return Some(ApiError::field(
                StatusCode::MISDIRECTED_REQUEST,
                "Host",
                format!("header `Host`: `{host}` does not name this server"),
                "localhost, this server's address, or a name given with `piezolab serve --allowed-host`",
            ));
        }
        if !self.token_required && FORWARDED.iter().any(|h| headers.contains_key(*h)) {
            return Some(ApiError::field(
                StatusCode::FORBIDDEN,
                "Forwarded",
                "this server runs without tokens and refuses proxied requests".to_owned(),
                "a direct request; behind a proxy, start the server with `--require-token`",
            ));
        }
        let upgrade = headers
            .get(header::UPGRADE)
            .is_some_and(|v| v.as_bytes().eq_ignore_ascii_case(b"websocket"));
        if (changes_state(method) || upgrade) && !self.same_site(headers, host) {
            let origin = headers
                .get(header::ORIGIN)
                .and_then(|v| v.to_str().ok())
                .unwrap_or("?");
            return Some(ApiError::field(
                StatusCode::FORBIDDEN,
                "Origin",
                format!("header `Origin`: a request from `{origin}` may not change anything here"),
                "a page of this server (the dashboard), or a script that sends no Origin",
            ));
        }
        if changes_state(method) && needs_json(path) && has_body(headers) && !is_json(headers) {
            return Some(ApiError::field(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "Content-Type",
                "header `Content-Type`: this endpoint reads JSON".to_owned(),
                "application/json",
            ));
        }
        None
    }

    /// Whether the request's `Origin` (if any) is this server as the client reached it.
    fn same_site(&self, headers: &HeaderMap, host: &str) -> bool {
        let Some(origin) = headers.get(header::ORIGIN) else {
            // Fetch metadata, where a browser sends it without an Origin.
            return headers
                .get("sec-fetch-site")
                .is_none_or(|v| v.as_bytes() != b"cross-site");
        };
        let Ok(origin) = origin.to_str() else {
            return false;
        };
        let Some(authority) = origin
            .strip_prefix("http://")
            .or_else(|| origin.strip_prefix("https://"))
        else {
            // `null` (sandboxed frames, files) and other schemes.
            return false;
        };
        authority.eq_ignore_ascii_case(host)
            || self
                .allowed_hosts
                .iter()
                .any(|h| host_name(authority).eq_ignore_ascii_case(h))
    }
}

/// Headers a reverse proxy adds.
const FORWARDED: [&str; 4] = [
    "forwarded",
    "x-forwarded-for",
    "x-forwarded-host",
    "x-real-ip",
];

/// `host[:port]` or `[v6]:port` without the port.
fn host_name(host: &str) -> &str {
    if let Some(rest) = host.strip_prefix('[') {
        return rest.split(']').next().unwrap_or("");
    }
    match host.rsplit_once(':') {
        Some((name, port)) if port.bytes().all(|b| b.is_ascii_digit()) => name,
        _ => host,
    }
}

fn changes_state(method: &Method) -> bool {
    !matches!(*method, Method::GET | Method::HEAD | Method::OPTIONS)
}

/// Every body-carrying `/api` endpoint reads JSON except the recording upload, whose
/// body is the file (its format is in the query).
pub fn needs_json(path: &str) -> bool {
    path.starts_with("/api/") && path != "/api/recordings"
}

fn has_body(headers: &HeaderMap) -> bool {
    headers.contains_key(header::TRANSFER_ENCODING)
        || headers
            .get(header::CONTENT_LENGTH)
            .and_then(|v| v.to_str().ok())
            .is_some_and(|v| v.trim() != "0")
}

fn is_json(headers: &HeaderMap) -> bool {
    headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split(';').next())
        .is_some_and(|v| v.trim().eq_ignore_ascii_case("application/json"))
}

/// The rules of the module doc, as middleware (outside the token check).
pub async fn protect(State(state): State<AppState>, req: Request, next: Next) -> Response {
    match state
        .site
        .check(req.method(), req.uri().path(), req.headers())
    {
        Some(refused) => refused.into_response(),
        None => next.run(req).await,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn headers(pairs: &[(&'static str, &str)]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for (k, v) in pairs {
            h.insert(*k, v.parse().expect("header value"));
        }
        h
    }

    #[test]
    fn host_names_are_split_from_ports() {
        assert_eq!(host_name("127.0.0.1:8080"), "127.0.0.1");
        assert_eq!(host_name("[::1]:8080"), "::1");
        assert_eq!(host_name("lab.example.org"), "lab.example.org");
        let loopback: IpAddr = "127.0.0.1".parse().unwrap();
        let p = SitePolicy::new(loopback, &["Lab.Example.org:443".to_owned()], false);
        assert!(p.host_allowed("lab.example.org"));
        assert!(p.host_allowed("LOCALHOST"));
        assert!(p.host_allowed("::1"));
        assert!(p.host_allowed("127.0.0.2"));
        assert!(!p.host_allowed("attacker.example"));
        assert!(
            !p.host_allowed("192.0.2.1"),
            "another address is not this loopback server"
        );
        let lab: IpAddr = "192.0.2.1".parse().unwrap();
        assert!(SitePolicy::new(lab, &[], true).host_allowed("192.0.2.1"));
        assert!(!SitePolicy::new(lab, &[], true).host_allowed("192.0.2.9"));
        let all: IpAddr = "0.0.0.0".parse().unwrap();
        assert!(SitePolicy::new(all, &[], true).host_allowed("192.0.2.9"));
    }

    #[test]
    fn cross_site_writes_are_refused_and_same_site_ones_pass() {
        let p = SitePolicy::new("127.0.0.1".parse().unwrap(), &[], false);
        let post = Method::POST;
        let same = headers(&[
            ("host", "127.0.0.1:8080"),
            ("origin", "http://127.0.0.1:8080"),
            ("content-type", "application/json"),
            ("content-length", "2"),
        ]);
        assert!(p.check(&post, "/api/runs", &same).is_none());
        let foreign = headers(&[
            ("host", "127.0.0.1:8080"),
            ("origin", "http://127.0.0.1:9999"),
            ("content-type", "text/plain"),
            ("content-length", "2"),
        ]);
        let e = p.check(&post, "/api/runs", &foreign).expect("refused");
        assert_eq!(e.status, StatusCode::FORBIDDEN);
        let null = headers(&[("host", "localhost:8080"), ("origin", "null")]);
        assert!(p.check(&post, "/api/runs/1/estop", &null).is_some());
        // Reading is not changing: a GET from anywhere passes the Origin rule.
        assert!(p.check(&Method::GET, "/api/runs", &foreign).is_none());
        let rebound = headers(&[("host", "attacker.example:8080")]);
        let e = p
            .check(&Method::GET, "/api/runs", &rebound)
            .expect("refused");
        assert_eq!(e.status, StatusCode::MISDIRECTED_REQUEST);
        let text = headers(&[
            ("host", "127.0.0.1:8080"),
            ("content-type", "text/plain"),
            ("content-length", "2"),
        ]);
        let e = p.check(&post, "/api/runs", &text).expect("refused");
        assert_eq!(e.status, StatusCode::UNSUPPORTED_MEDIA_TYPE);
        assert!(p.check(&post, "/api/recordings", &text).is_none());
        let proxied = headers(&[("host", "127.0.0.1:8080"), ("x-forwarded-for", "10.0.0.9")]);
        assert!(p.check(&Method::GET, "/api/runs", &proxied).is_some());
        assert!(
            SitePolicy::new("127.0.0.1".parse().unwrap(), &[], true)
                .check(&Method::GET, "/api/runs", &proxied)
                .is_none()
        );
    }
}
