//! `piezolab serve` and `piezolab token`: the lab server, and the API tokens it asks
//! for when bound to a non-loopback address.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use server::serve::bundle::Bundle;
use server::serve::{ServeConfig, auth, bind, db};

/// Where the server listens without `--addr`, `PIEZOLAB_ADDR` or `addr` in the file.
const DEFAULT_ADDR: &str = "127.0.0.1:8080";
/// The data directory without `--data`, `PIEZOLAB_DATA` or `data` in the file.
const DEFAULT_DATA: &str = "piezolab-data";

/// Arguments of `piezolab serve`. Each setting is taken from its flag, else its
/// environment variable, else the `--config` file, else the default.
#[derive(Debug, Args)]
pub struct ServeArgs {
    /// A TOML file of settings (README.md shows one); flags and environment
    /// variables override it.
    #[arg(long, env = "PIEZOLAB_CONFIG", value_name = "FILE")]
    config: Option<PathBuf>,
    /// Where to listen [default: 127.0.0.1:8080]. On any address but loopback, `/api`
    /// needs a bearer token.
    #[arg(long, env = "PIEZOLAB_ADDR")]
    addr: Option<SocketAddr>,
    /// The data directory: the SQLite file `piezolab.sqlite` is created and migrated
    /// here [default: piezolab-data].
    #[arg(long, env = "PIEZOLAB_DATA")]
    data: Option<PathBuf>,
    /// Serve the dashboard from this folder instead of the copy built into the binary
    /// (for work on the dashboard: `scripts/build-frontend.sh` writes `static/pkg`).
    #[arg(long = "static", visible_alias = "static-dir", value_name = "DIR")]
    static_dir: Option<PathBuf>,
    /// Ask for a bearer token even on loopback.
    #[arg(long)]
    require_token: bool,
    /// A host name that reaches this server besides `localhost` and its address (the
    /// machine's DNS name, a reverse proxy's public name); repeatable. Requests whose
    /// `Host` names anything else are refused (421), so that no DNS-rebinding page
    /// can reach the API.
    #[arg(long)]
    allowed_host: Vec<String>,
    /// How log lines are written to stderr: `text` for people, `json` (one object per
    /// line) for log collectors. `RUST_LOG` filters them (default `info`).
    #[arg(long, value_enum)]
    log_format: Option<LogFormat>,
    #[command(flatten)]
    rt: crate::cli_common::RtArgs,
    /// Do not store the papers' two simulated stages in a new database.
    #[arg(long)]
    no_examples: bool,
}

/// The log lines' format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LogFormat {
    /// One human-readable line per event.
    Text,
    /// One JSON object per event.
    Json,
}

/// Sends `tracing`'s events (the server's, and sqlx's) to stderr, filtered by
/// `RUST_LOG` (default `info`).
fn init_logging(format: LogFormat) -> Result<()> {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_writer(std::io::stderr);
    let done = match format {
        LogFormat::Text => builder.try_init(),
        LogFormat::Json => builder.json().try_init(),
    };
    done.map_err(|e| anyhow::anyhow!("starting the log: {e}"))
}

/// The server's settings: the flags (and environment) over the file over the defaults.
fn settings(a: &ServeArgs) -> Result<(ServeConfig, LogFormat)> {
    let file = match &a.config {
        Some(path) => crate::serve_config::read(path)?,
        None => crate::serve_config::ServeFile::default(),
    };
    let addr = match a.addr.or(file.addr) {
        Some(addr) => addr,
        None => DEFAULT_ADDR.parse().context("the default address")?,
    };
    let mut allowed_hosts = file.allowed_hosts.clone();
    allowed_hosts.extend(a.allowed_host.iter().cloned());
    let config = ServeConfig {
        addr,
        data_dir: a
            .data
            .clone()
            .or(file.data)
            .unwrap_or_else(|| PathBuf::from(DEFAULT_DATA)),
        bundle: match a.static_dir.clone().or(file.static_dir) {
            Some(dir) => Bundle::Dir(dir),
            None => Bundle::Embedded,
        },
        require_token: a.require_token || file.require_token.unwrap_or(false),
        allowed_hosts,
        seed_examples: !a.no_examples,
        rt: a.rt.request(),
        job_workers: file.job_workers,
        stage_limits: file.stage_limits.iter().map(|e| e.limits()).collect(),
    };
    let log_format = a.log_format.or(file.log_format).unwrap_or(LogFormat::Text);
    Ok((config, log_format))
}

/// Runs the server until Ctrl-C or SIGTERM; running loops are stopped safely first.
pub fn run(a: &ServeArgs) -> Result<()> {
    let (config, log_format) = settings(a)?;
    init_logging(log_format)?;
    let rt = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    rt.block_on(async {
        let running = bind(&config).await?;
        say!(
            "piezolab serve: listening on http://{} (data in {}{})",
            running.addr,
            config.data_dir.display(),
            if config.require_token || !running.addr.ip().is_loopback() {
                "; /api needs a bearer token"
            } else {
                ""
            }
        );
        if running.interrupted > 0 {
            say!(
                "piezolab serve: {} run(s) were interrupted when the server last stopped; marked so, their samples kept",
                running.interrupted
            );
        }
        running.serve(shutdown_signal()).await
    })
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    tokio::select! {
        () = ctrl_c => {},
        () = term => {},
    }
    say!("piezolab serve: stopping (running loops ramp to their safe output first)");
}

/// `piezolab token ...`.
#[derive(Debug, Subcommand)]
pub enum TokenCommand {
    /// Make an API token (printed once; only its hash is stored).
    Create {
        /// What the token is for, e.g. a script's or a person's name.
        #[arg(long)]
        name: String,
        /// The server's data directory.
        #[arg(long, default_value = "piezolab-data")]
        data: PathBuf,
    },
    /// List API tokens.
    List {
        /// The server's data directory.
        #[arg(long, default_value = "piezolab-data")]
        data: PathBuf,
    },
    /// Revoke an API token by id.
    Revoke {
        /// The token's id (see `token list`).
        id: i64,
        /// The server's data directory.
        #[arg(long, default_value = "piezolab-data")]
        data: PathBuf,
    },
}

/// Runs a `token` subcommand.
pub fn token(cmd: &TokenCommand) -> Result<()> {
    let rt = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    rt.block_on(async {
        match cmd {
            TokenCommand::Create { name, data } => {
                let pool = db::open(data).await.context("opening the lab database")?;
                let (id, token) = auth::create_api_token(&pool, name).await?;
                say!("{token}");
                eprintln!("token {id} ({name}) created; it is shown only now");
            }
            TokenCommand::List { data } => {
                let pool = db::open(data).await.context("opening the lab database")?;
                let rows: Vec<(i64, String, String, Option<String>)> = sqlx::query_as(
                    "SELECT id, name, created_at, revoked_at FROM api_tokens ORDER BY id",
                )
                .fetch_all(&pool)
                .await?;
                for (id, name, created, revoked) in rows {
                    say!(
                        "{id}\t{name}\tcreated {created}\t{}",
                        revoked.map_or("active".to_owned(), |r| format!("revoked {r}"))
                    );
                }
            }
            TokenCommand::Revoke { id, data } => {
                let pool = db::open(data).await.context("opening the lab database")?;
                let done = sqlx::query(&format!(
                    "UPDATE api_tokens SET revoked_at = COALESCE(revoked_at, {}) WHERE id = ?",
                    db::NOW
                ))
                .bind(id)
                .execute(&pool)
                .await?;
                anyhow::ensure!(done.rows_affected() == 1, "no API token with id {id}");
                say!("token {id} revoked");
            }
        }
        Ok(())
    })
}
