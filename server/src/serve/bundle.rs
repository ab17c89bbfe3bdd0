//! The dashboard's files: embedded in the binary at build time (so an installed
//! `piezolab` serves the whole dashboard from any working directory), or read from a
//! folder given with `--static DIR`, for work on the dashboard itself.
//!
//! The embedded copy is the repository's `static/` as it was when the server was
//! compiled; `server/build.rs` makes cargo rebuild the server when a file there
//! changes (scripts/build-frontend.sh writes `static/pkg`).

use std::borrow::Cow;
use std::path::PathBuf;

use axum::body::Body;
use axum::http::{HeaderValue, StatusCode, Uri, header};
use axum::response::{IntoResponse, Response};

/// The files of `static/` at build time.
#[derive(rust_embed::Embed)]
#[folder = "../static/"]
struct Embedded;

/// The dashboard's WASM module, whose presence means the bundle is built.
const WASM: &str = "pkg/frontend_bg.wasm";
/// The page every path without a file of its own gets (the dashboard routes itself).
const INDEX: &str = "index.html";

/// Where the dashboard's files come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Bundle {
    /// Compiled into the binary.
    Embedded,
    /// Read from this folder at every request.
    Dir(PathBuf),
}

impl Bundle {
    /// The bytes of the file at `path` (relative, `/`-separated), if there is one.
    async fn file(&self, path: &str) -> Option<Cow<'static, [u8]>> {
        match self {
            Self::Embedded => Embedded::get(path).map(|f| f.data),
            Self::Dir(dir) => {
                // Only plain relative paths: no `..`, no absolute or empty parts.
                if path
                    .split('/')
                    .any(|p| p.is_empty() || p == "." || p == ".." || p.contains('\\'))
                {
                    return None;
                }
                tokio::fs::read(dir.join(path)).await.ok().map(Cow::Owned)
            }
        }
    }

    /// The dashboard's `index.html` once its bundle is built, else `None`.
    pub async fn dashboard_index(&self) -> Option<String> {
        self.file(WASM).await?;
        let bytes = self.file(INDEX).await?;
        String::from_utf8(bytes.into_owned()).ok()
    }

    /// Where the bundle is looked for, for the page that says it is missing.
    pub fn describe(&self) -> String {
        match self {
            Self::Embedded => {
                "this binary (build static/pkg with scripts/build-frontend.sh, then the server)"
                    .to_owned()
            }
            Self::Dir(dir) => dir.display().to_string(),
        }
    }

    /// The response for `uri`: its file with its type, else `index.html`, else 404.
    pub async fn respond(&self, uri: &Uri) -> Response {
        let path = uri.path().trim_start_matches('/');
        let (path, bytes) = match self.file(path).await {
            Some(b) if !path.is_empty() => (path, b),
            _ => match self.file(INDEX).await {
                Some(b) => (INDEX, b),
                None => return StatusCode::NOT_FOUND.into_response(),
            },
        };
        let mime = mime_guess::from_path(path).first_or_octet_stream();
        let mut response = Body::from(bytes).into_response();
        if let Ok(v) = HeaderValue::from_str(mime.as_ref()) {
            response.headers_mut().insert(header::CONTENT_TYPE, v);
        }
        response
    }
}
