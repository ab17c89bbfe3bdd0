//! `piezolab serve`: the lab server. It owns the database (SQLite in the data
//! directory) and the running loops; it serves the dashboard (embedded, [`bundle`]), the
//! REST API under `/api`, live WebSocket streams under `/api/runs/{id}/live` and
//! read-only share pages under `/share/{token}`.
//!
//! Access: bound to a loopback address everything works without login; bound to any
//! other address (or with [`ServeConfig::require_token`]), every `/api` request and
//! `/metrics` need `Authorization: Bearer <token>`, except the status, the OpenAPI
//! document and the share views, which need only their share token.

pub mod auth;
pub mod body;
pub mod budget;
pub mod bundle;
pub mod chunks;
pub mod compare;
pub mod db;
pub mod diagnoses;
pub mod error;
pub mod experiment;
pub mod export;
pub mod guard;
pub mod jobs;
pub mod limits;
pub mod listen;
pub mod live;
pub mod machine;
pub mod metrics;
pub mod openapi;
pub mod plots;
pub mod pool;
pub mod received;
pub mod recordings;
pub mod request_log;
pub mod resources;
pub mod run_h5;
pub mod run_meta;
pub mod runs;
pub mod share;
pub mod stream;
pub mod tunes;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use axum::Router;
use axum::extract::DefaultBodyLimit;
use axum::handler::Handler;
use axum::routing::{MethodFilter, MethodRouter, get};
use sqlx::SqlitePool;

use crate::serve::experiment::RunManager;

/// Largest JSON request body, bytes.
pub const JSON_LIMIT_BYTES: usize = 1 << 20;
/// Largest recording upload, bytes.
pub const UPLOAD_LIMIT_BYTES: usize = 64 << 20;
/// Longest time a request may take (WebSocket streams excepted), s.
pub const REQUEST_TIMEOUT_S: u64 = 60;

/// How the server is started.
#[derive(Debug, Clone)]
pub struct ServeConfig {
    /// Where to listen.
    pub addr: SocketAddr,
    /// The data directory (the SQLite file lives here).
    pub data_dir: PathBuf,
    /// The dashboard's files served at `/`.
    pub bundle: bundle::Bundle,
    /// Ask for a bearer token even on loopback (as on any other address).
    pub require_token: bool,
    /// Host names besides `localhost` and IP addresses that reach this server (a
    /// reverse proxy's public name, the machine's DNS name); see [`guard`].
    pub allowed_hosts: Vec<String>,
    /// Real-time priority, CPU and memory locking asked for every loop thread.
    pub rt: realtime::RtRequest,
    /// On a new database, store the papers' two simulated stages and their models.
    pub seed_examples: bool,
    /// Jobs run at once (`None`: one per core but one).
    pub job_workers: Option<usize>,
    /// Stages' hard limits to store at start-up (a config file's `[[stage_limits]]`).
    pub stage_limits: Vec<(i64, realtime::StageLimits)>,
}

/// What every handler shares.
#[derive(Debug, Clone)]
pub struct AppState {
    /// The lab database.
    pub db: SqlitePool,
    /// The runs going on now.
    pub runs: RunManager,
    /// Whether `/api` needs a bearer token.
    pub token_required: bool,
    /// The cross-site rules ([`guard`]).
    pub site: guard::SitePolicy,
    /// API tokens recently found valid.
    pub tokens: auth::TokenCache,
    /// Identification and diagnosis jobs: a bounded pool with a bounded queue.
    pub jobs: pool::JobPool,
    /// The memory the runs going on may take.
    pub memory: budget::MemoryBudget,
    /// The dashboard's files.
    pub bundle: bundle::Bundle,
    /// The data directory: the database, and the HDF5 downloads being built
    /// ([`run_h5`]).
    pub data_dir: PathBuf,
    /// What every loop thread asks of the OS.
    pub rt: realtime::RtRequest,
    /// Keeps the machine check and the runs apart.
    pub machine: machine::MachineGate,
    /// The counters `/metrics` reports.
    pub metrics: metrics::Metrics,
}

/// A method of the REST API.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Verb {
    /// `GET`.
    Get,
    /// `POST`.
    Post,
    /// `PUT`.
    Put,
    /// `DELETE`.
    Delete,
}

impl Verb {
    /// The method's name as an OpenAPI path item keys it (lower case).
    pub fn name(self) -> &'static str {
        match self {
            Verb::Get => "get",
            Verb::Post => "post",
            Verb::Put => "put",
            Verb::Delete => "delete",
        }
    }

    fn filter(self) -> MethodFilter {
        match self {
            Verb::Get => MethodFilter::GET,
            Verb::Post => MethodFilter::POST,
            Verb::Put => MethodFilter::PUT,
            Verb::Delete => MethodFilter::DELETE,
        }
    }
}

/// Where the REST API is mounted.
pub const API_PREFIX: &str = "/api";

/// One endpoint of the REST API: its method, its path under [`API_PREFIX`] and its
/// handler.
pub struct Endpoint {
    /// The method.
    pub verb: Verb,
    /// The path under [`API_PREFIX`], axum's form (`/runs/{id}`, as OpenAPI writes it).
    pub path: &'static str,
    handler: MethodRouter<AppState>,
}

impl Endpoint {
    fn new<H, T>(verb: Verb, path: &'static str, handler: H) -> Self
    where
        H: Handler<T, AppState>,
        T: 'static,
    {
        Self {
            verb,
            path,
            handler: axum::routing::on(verb.filter(), handler),
        }
    }

    /// The same endpoint reading bodies of up to `bytes` (instead of [`JSON_LIMIT_BYTES`]).
    fn body_limit(mut self, bytes: usize) -> Self {
        self.handler = self.handler.layer(DefaultBodyLimit::max(bytes));
        self
    }

    /// The full path, e.g. `/api/runs/{id}`.
    pub fn full_path(&self) -> String {
        format!("{API_PREFIX}{}", self.path)
    }
}

/// Every endpoint of the REST API. The router is built from this list alone, and the
/// OpenAPI document's test checks the document against it, so an endpoint cannot be
/// served without being described.
pub fn endpoints() -> Vec<Endpoint> {
    use Verb::{Delete, Get, Post, Put};
    vec![
        Endpoint::new(Get, "/status", resources::status),
        Endpoint::new(Get, "/openapi.json", openapi::document),
        Endpoint::new(Get, "/stages", resources::list_stages),
        Endpoint::new(Post, "/stages", resources::create_stage),
        Endpoint::new(Get, "/stages/{id}", resources::get_stage),
        Endpoint::new(Put, "/stages/{id}", resources::update_stage),
        Endpoint::new(Delete, "/stages/{id}", resources::delete_stage),
        Endpoint::new(Get, "/models", resources::list_models),
        Endpoint::new(Post, "/models", resources::create_model),
        Endpoint::new(Get, "/models/{id}", resources::get_model),
        Endpoint::new(Delete, "/models/{id}", resources::delete_model),
        Endpoint::new(Get, "/models/{id}/bode", plots::model_bode),
        Endpoint::new(Get, "/configs", resources::list_configs),
        Endpoint::new(Post, "/configs", resources::create_config),
        Endpoint::new(
            Post,
            "/configs/validate",
            resources::validate_config_handler,
        ),
        Endpoint::new(Get, "/configs/{id}", resources::get_config),
        Endpoint::new(Put, "/configs/{id}", resources::update_config),
        Endpoint::new(Delete, "/configs/{id}", resources::delete_config),
        Endpoint::new(Get, "/runs", runs::list_runs),
        Endpoint::new(Post, "/runs", runs::start_run),
        Endpoint::new(Get, "/runs/{id}", runs::get_run),
        Endpoint::new(Delete, "/runs/{id}", runs::delete_run),
        Endpoint::new(Post, "/runs/{id}/stop", runs::stop_run),
        Endpoint::new(Post, "/runs/{id}/estop", runs::estop_run),
        Endpoint::new(Post, "/runs/{id}/config", runs::swap_config),
        Endpoint::new(Get, "/runs/{id}/events", runs::run_events),
        Endpoint::new(Get, "/runs/{id}/report", runs::get_report),
        Endpoint::new(Get, "/runs/{id}/recording", runs::download_recording),
        Endpoint::new(Get, "/runs/{id}/live", live::live),
        Endpoint::new(Get, "/runs/{id}/plot/{file}", plots::run_plot_handler),
        Endpoint::new(Get, "/comparison", compare::comparison),
        Endpoint::new(Get, "/jobs", jobs::list_jobs),
        Endpoint::new(Post, "/jobs", jobs::create_job),
        Endpoint::new(Get, "/jobs/{id}", jobs::get_job),
        Endpoint::new(Get, "/diagnoses", diagnoses::list_diagnoses),
        Endpoint::new(Get, "/diagnoses/{id}", diagnoses::get_diagnosis),
        Endpoint::new(Delete, "/diagnoses/{id}", diagnoses::delete_diagnosis),
        Endpoint::new(Post, "/diagnoses/{id}/accept", diagnoses::accept_diagnosis),
        Endpoint::new(
            Get,
            "/diagnoses/{id}/plot/{file}",
            diagnoses::diagnosis_plot,
        ),
        Endpoint::new(Get, "/recordings", recordings::list_recordings),
        Endpoint::new(Post, "/recordings", recordings::upload_recording)
            .body_limit(UPLOAD_LIMIT_BYTES),
        Endpoint::new(Get, "/recordings/{id}", recordings::get_recording),
        Endpoint::new(Delete, "/recordings/{id}", recordings::delete_recording),
        Endpoint::new(Get, "/recordings/{id}/data", recordings::download_recording),
        Endpoint::new(Get, "/recordings/{id}/bode", plots::recording_bode),
        Endpoint::new(Get, "/recordings/{id}/hysteresis", plots::recording_loop),
        Endpoint::new(Get, "/shares", share::list_shares),
        Endpoint::new(Post, "/shares", share::create_share),
        Endpoint::new(Delete, "/shares/{id}", share::revoke_share),
        Endpoint::new(Get, "/share/{token}", share::shared_json),
        Endpoint::new(Get, "/share/{token}/recording", share::shared_recording),
        Endpoint::new(Get, "/share/{token}/plot/{file}", plots::shared_plot),
    ]
}

/// The whole application: API, share pages and static files.
pub fn app(state: AppState) -> Router {
    let api = endpoints()
        .into_iter()
        .fold(Router::new(), |router, e| router.route(e.path, e.handler))
        .fallback(body::api_not_found)
        .layer(DefaultBodyLimit::max(JSON_LIMIT_BYTES));
    Router::new()
        .nest(API_PREFIX, api)
        .route("/", get(landing))
        .route("/metrics", get(metrics::metrics))
        .route("/share/{token}", get(share::share_page))
        .fallback(dashboard_file)
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            auth::require_token,
        ))
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            guard::protect,
        ))
        .layer(axum::middleware::map_response(body::json_rejections))
        .layer(tower_http::timeout::TimeoutLayer::with_status_code(
            axum::http::StatusCode::REQUEST_TIMEOUT,
            Duration::from_secs(REQUEST_TIMEOUT_S),
        ))
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            request_log::log,
        ))
        .layer(axum::middleware::from_fn(received::stamp))
        .with_state(state)
}

/// `/`: the dashboard's `index.html` when its bundle is built, else a page that says
/// so and points to the API.
async fn landing(
    axum::extract::State(s): axum::extract::State<AppState>,
) -> axum::response::Html<String> {
    if let Some(index) = s.bundle.dashboard_index().await {
        return axum::response::Html(index);
    }
    axum::response::Html(format!(
        "<!doctype html><html><head><meta charset=utf-8><title>piezolab</title></head><body style=\"font-family:sans-serif;margin:2em\">\
         <h1>piezolab {}</h1><p>The dashboard bundle is not in {}. The REST API is here:</p><ul>\
         <li><a href=\"/api/openapi.json\">/api/openapi.json</a>: every endpoint</li>\
         <li><a href=\"/api/status\">/api/status</a></li><li><a href=\"/api/runs\">/api/runs</a></li>\
         <li><a href=\"/api/stages\">/api/stages</a>, <a href=\"/api/models\">/api/models</a>, <a href=\"/api/configs\">/api/configs</a></li></ul>\
         <p><code>examples/client.py</code> drives a whole experiment through it.</p></body></html>",
        env!("CARGO_PKG_VERSION"),
        s.bundle.describe()
    ))
}

/// Every other path outside `/api`: the dashboard's file there, else its `index.html`
/// (the dashboard routes itself).
async fn dashboard_file(
    axum::extract::State(s): axum::extract::State<AppState>,
    uri: axum::http::Uri,
) -> axum::response::Response {
    s.bundle.respond(&uri).await
}

/// A server that is listening.
pub struct Running {
    /// The address it listens on (the port is known once bound).
    pub addr: SocketAddr,
    /// Interrupted runs found (and marked) at start-up.
    pub interrupted: u64,
    listener: tokio::net::TcpListener,
    router: Router,
    runs: RunManager,
    machine: machine::MachineGate,
}

/// Opens the database, marks interrupted runs, and binds the address.
pub async fn bind(config: &ServeConfig) -> anyhow::Result<Running> {
    use anyhow::Context as _;
    let db = db::open(&config.data_dir)
        .await
        .with_context(|| format!("opening the lab database in {}", config.data_dir.display()))?;
    let interrupted = db::mark_interrupted(&db)
        .await
        .context("marking interrupted runs")?;
    run_h5::clear_exports(&config.data_dir).with_context(|| {
        format!(
            "removing the half-built downloads in {}",
            config.data_dir.join(run_h5::EXPORTS_DIR).display()
        )
    })?;
    if config.seed_examples {
        db::seed(&db).await.context("storing the example stages")?;
    }
    for (stage_id, l) in &config.stage_limits {
        limits::store(&db, *stage_id, *l, "the config file")
            .await
            .with_context(|| format!("storing the hard limits of stage {stage_id}"))?;
    }
    let listener = tokio::net::TcpListener::bind(config.addr)
        .await
        .with_context(|| format!("listening on {}", config.addr))?;
    let addr = listener.local_addr()?;
    let token_required = config.require_token || !addr.ip().is_loopback();
    let runs = RunManager::new(db.clone());
    let machine = machine::MachineGate::default();
    let state = AppState {
        db,
        runs: runs.clone(),
        token_required,
        site: guard::SitePolicy::new(addr.ip(), &config.allowed_hosts, token_required),
        tokens: auth::TokenCache::default(),
        jobs: config
            .job_workers
            .map_or_else(pool::JobPool::default, pool::JobPool::new),
        memory: budget::MemoryBudget::default(),
        bundle: config.bundle.clone(),
        data_dir: config.data_dir.clone(),
        rt: config.rt,
        machine: machine.clone(),
        metrics: metrics::Metrics::default(),
    };
    Ok(Running {
        addr,
        interrupted,
        listener,
        router: app(state),
        runs,
        machine,
    })
}

impl Running {
    /// Serves until `shutdown` resolves, then stops every running loop (the output
    /// ramps to the safe value) and waits until their recordings are stored.
    pub async fn serve(
        self,
        shutdown: impl std::future::Future<Output = ()> + Send + 'static,
    ) -> anyhow::Result<()> {
        let (runs, machine) = (self.runs.clone(), self.machine.clone());
        // Runs stop first, so that their live streams end and the connections close;
        // a machine check ends within a second.
        let stop = async move {
            shutdown.await;
            machine.cancel();
            runs.stop_all(Duration::from_secs(30)).await;
        };
        listen::serve(self.listener, self.router, stop).await?;
        Ok(())
    }
}
