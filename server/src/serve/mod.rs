//! `piezolab serve`: the lab server. It owns the database (SQLite in the data
//! directory) and the running loops; it serves the dashboard from `static/`, the
//! REST API under `/api`, live WebSocket streams under `/api/runs/{id}/live` and
//! read-only share pages under `/share/{token}`.
//!
//! Access: bound to a loopback address everything works without login; bound to any
//! other address (or with [`ServeConfig::require_token`]), every `/api` request
//! needs `Authorization: Bearer <token>` except the status, the OpenAPI document
//! and the share views, which need only their share token.

pub mod auth;
pub mod body;
pub mod budget;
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
pub mod openapi;
pub mod plots;
pub mod pool;
pub mod received;
pub mod recordings;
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
use axum::routing::{get, post};
use sqlx::SqlitePool;
use tower_http::services::{ServeDir, ServeFile};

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
    /// The front-end bundle to serve at `/`.
    pub static_dir: PathBuf,
    /// Ask for a bearer token even on loopback (as on any other address).
    pub require_token: bool,
    /// Host names besides `localhost` and IP addresses that reach this server (a
    /// reverse proxy's public name, the machine's DNS name); see [`guard`].
    pub allowed_hosts: Vec<String>,
    /// Real-time priority, CPU and memory locking asked for every loop thread.
    pub rt: realtime::RtRequest,
    /// On a new database, store the papers' two simulated stages and their models.
    pub seed_examples: bool,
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
    /// The front-end bundle's folder.
    pub static_dir: PathBuf,
    /// The data directory: the database, and the HDF5 downloads being built
    /// ([`run_h5`]).
    pub data_dir: PathBuf,
    /// What every loop thread asks of the OS.
    pub rt: realtime::RtRequest,
    /// Keeps the machine check and the runs apart.
    pub machine: machine::MachineGate,
}

/// The whole application: API, share pages and static files.
pub fn app(state: AppState, static_dir: PathBuf) -> Router {
    let index = static_dir.join("index.html");
    let api = Router::new()
        .route("/status", get(resources::status))
        .route("/openapi.json", get(openapi::document))
        .route(
            "/stages",
            get(resources::list_stages).post(resources::create_stage),
        )
        .route(
            "/stages/{id}",
            get(resources::get_stage)
                .put(resources::update_stage)
                .delete(resources::delete_stage),
        )
        .route(
            "/models",
            get(resources::list_models).post(resources::create_model),
        )
        .route(
            "/models/{id}",
            get(resources::get_model).delete(resources::delete_model),
        )
        .route(
            "/configs",
            get(resources::list_configs).post(resources::create_config),
        )
        .route(
            "/configs/validate",
            post(resources::validate_config_handler),
        )
        .route(
            "/configs/{id}",
            get(resources::get_config)
                .put(resources::update_config)
                .delete(resources::delete_config),
        )
        .route("/runs", get(runs::list_runs).post(runs::start_run))
        .route("/runs/{id}", get(runs::get_run).delete(runs::delete_run))
        .route("/runs/{id}/stop", post(runs::stop_run))
        .route("/runs/{id}/estop", post(runs::estop_run))
        .route("/runs/{id}/config", post(runs::swap_config))
        .route("/runs/{id}/events", get(runs::run_events))
        .route("/runs/{id}/report", get(runs::get_report))
        .route("/runs/{id}/recording", get(runs::download_recording))
        .route("/runs/{id}/live", get(live::live))
        .route("/runs/{id}/plot/{file}", get(plots::run_plot_handler))
        .route("/models/{id}/bode", get(plots::model_bode))
        .route("/comparison", get(compare::comparison))
        .route("/jobs", get(jobs::list_jobs).post(jobs::create_job))
        .route("/jobs/{id}", get(jobs::get_job))
        .route("/diagnoses", get(diagnoses::list_diagnoses))
        .route(
            "/diagnoses/{id}",
            get(diagnoses::get_diagnosis).delete(diagnoses::delete_diagnosis),
        )
        .route("/diagnoses/{id}/accept", post(diagnoses::accept_diagnosis))
        .route(
            "/diagnoses/{id}/plot/{file}",
            get(diagnoses::diagnosis_plot),
        )
        .route(
            "/recordings",
            get(recordings::list_recordings)
                .post(recordings::upload_recording)
                .layer(DefaultBodyLimit::max(UPLOAD_LIMIT_BYTES)),
        )
        .route(
            "/recordings/{id}",
            get(recordings::get_recording).delete(recordings::delete_recording),
        )
        .route("/recordings/{id}/data", get(recordings::download_recording))
        .route("/recordings/{id}/bode", get(plots::recording_bode))
        .route("/recordings/{id}/hysteresis", get(plots::recording_loop))
        .route("/shares", get(share::list_shares).post(share::create_share))
        .route("/shares/{id}", axum::routing::delete(share::revoke_share))
        .route("/share/{token}", get(share::shared_json))
        .route("/share/{token}/recording", get(share::shared_recording))
        .route("/share/{token}/plot/{file}", get(plots::shared_plot))
        .fallback(body::api_not_found)
        .layer(DefaultBodyLimit::max(JSON_LIMIT_BYTES));
    Router::new()
        .nest("/api", api)
        .route("/", get(landing))
        .route("/share/{token}", get(share::share_page))
        .fallback_service(ServeDir::new(&static_dir).fallback(ServeFile::new(index)))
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
        .layer(axum::middleware::from_fn(received::stamp))
        .with_state(state)
}

/// `/`: the dashboard's `index.html` when its bundle is built, else a page that says
/// so and points to the API.
async fn landing(
    axum::extract::State(s): axum::extract::State<AppState>,
) -> axum::response::Html<String> {
    // The page is the dashboard only once its bundle is built (scripts/build-frontend.sh).
    if tokio::fs::metadata(s.static_dir.join("pkg/frontend_bg.wasm"))
        .await
        .is_ok()
        && let Ok(index) = tokio::fs::read_to_string(s.static_dir.join("index.html")).await
    {
        return axum::response::Html(index);
    }
    axum::response::Html(format!(
        "<!doctype html><html><head><meta charset=utf-8><title>piezolab</title></head><body style=\"font-family:sans-serif;margin:2em\">\
         <h1>piezolab {}</h1><p>The dashboard bundle is not in <code>{}</code>. The REST API is here:</p><ul>\
         <li><a href=\"/api/openapi.json\">/api/openapi.json</a>: every endpoint</li>\
         <li><a href=\"/api/status\">/api/status</a></li><li><a href=\"/api/runs\">/api/runs</a></li>\
         <li><a href=\"/api/stages\">/api/stages</a>, <a href=\"/api/models\">/api/models</a>, <a href=\"/api/configs\">/api/configs</a></li></ul>\
         <p><code>examples/client.py</code> drives a whole experiment through it.</p></body></html>",
        env!("CARGO_PKG_VERSION"),
        s.static_dir.display()
    ))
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
        jobs: pool::JobPool::default(),
        memory: budget::MemoryBudget::default(),
        static_dir: config.static_dir.clone(),
        data_dir: config.data_dir.clone(),
        rt: config.rt,
        machine: machine.clone(),
    };
    Ok(Running {
        addr,
        interrupted,
        listener,
        router: app(state, config.static_dir.clone()),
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
