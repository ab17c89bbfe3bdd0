//! `piezolab serve` and `piezolab token`: the lab server, and the API tokens it asks
//! for when bound to a non-loopback address.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use server::serve::{ServeConfig, auth, bind, db};

/// Arguments of `piezolab serve`.
#[derive(Debug, Args)]
pub struct ServeArgs {
    /// Where to listen. On any address but loopback, `/api` needs a bearer token.
    #[arg(long, default_value = "127.0.0.1:8080")]
    addr: SocketAddr,
    /// The data directory: the SQLite file `piezolab.sqlite` is created and migrated here.
    #[arg(long, default_value = "piezolab-data")]
    data: PathBuf,
    /// The front-end bundle served at `/`.
    #[arg(long, default_value = "static")]
    static_dir: PathBuf,
    /// Ask for a bearer token even on loopback.
    #[arg(long)]
    require_token: bool,
    /// A host name that reaches this server besides `localhost` and its address (the
    /// machine's DNS name, a reverse proxy's public name); repeatable. Requests whose
    /// `Host` names anything else are refused (421), so that no DNS-rebinding page
    /// can reach the API.
    #[arg(long)]
    allowed_host: Vec<String>,
    #[command(flatten)]
    rt: crate::cli_common::RtArgs,
    /// Do not store the papers' two simulated stages in a new database.
    #[arg(long)]
    no_examples: bool,
}

/// Runs the server until Ctrl-C or SIGTERM; running loops are stopped safely first.
pub fn run(a: &ServeArgs) -> Result<()> {
    let rt = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    rt.block_on(async {
        let config = ServeConfig {
            addr: a.addr,
            data_dir: a.data.clone(),
            static_dir: a.static_dir.clone(),
            require_token: a.require_token,
            allowed_hosts: a.allowed_host.clone(),
            seed_examples: !a.no_examples,
            rt: a.rt.request(),
        };
        let running = bind(&config).await?;
        say!(
            "piezolab serve: listening on http://{} (data in {}{})",
            running.addr,
            a.data.display(),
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
