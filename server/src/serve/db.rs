//! The lab database: one SQLite file in the data directory, created and migrated at
//! start-up, in WAL mode so that readers never wait for the recorder.

use std::path::Path;
use std::str::FromStr;
use std::time::Duration;

use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Connection as _, SqlitePool};

/// The database file's name inside the data directory.
pub const DB_FILE: &str = "piezolab.sqlite";

/// The current time as RFC 3339 UTC with milliseconds, as SQLite writes it.
pub const NOW: &str = "strftime('%Y-%m-%dT%H:%M:%fZ', 'now')";

/// The tables whose ids are never reused (migration 0004).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fresh {
    /// `runs`.
    Runs,
    /// `models`.
    Models,
    /// `recordings`.
    Recordings,
    /// `diagnoses`.
    Diagnoses,
}

/// The SQL expression of a new id for `table`: above every id it holds and every id
/// it ever held (a deleted row's id is never handed out again). Evaluated inside the
/// `INSERT`, so two inserts cannot take the same id.
pub fn fresh_id(table: Fresh) -> &'static str {
    match table {
        Fresh::Runs => {
            "(SELECT MAX(IFNULL((SELECT MAX(id) FROM runs), 0), IFNULL((SELECT max_id FROM retired_ids WHERE tbl = 'runs'), 0)) + 1)"
        }
        Fresh::Models => {
            "(SELECT MAX(IFNULL((SELECT MAX(id) FROM models), 0), IFNULL((SELECT max_id FROM retired_ids WHERE tbl = 'models'), 0)) + 1)"
        }
        Fresh::Recordings => {
            "(SELECT MAX(IFNULL((SELECT MAX(id) FROM recordings), 0), IFNULL((SELECT max_id FROM retired_ids WHERE tbl = 'recordings'), 0)) + 1)"
        }
        Fresh::Diagnoses => {
            "(SELECT MAX(IFNULL((SELECT MAX(id) FROM diagnoses), 0), IFNULL((SELECT max_id FROM retired_ids WHERE tbl = 'diagnoses'), 0)) + 1)"
        }
    }
}

/// Opens (creating if missing) and migrates the database of `data_dir`.
pub async fn open(data_dir: &Path) -> Result<SqlitePool, sqlx::Error> {
    std::fs::create_dir_all(data_dir).map_err(sqlx::Error::Io)?;
    let path = data_dir.join(DB_FILE);
    let options = SqliteConnectOptions::from_str(&format!("sqlite://{}", path.display()))?
        .create_if_missing(true)
        .journal_mode(SqliteJournalMode::Wal)
        .synchronous(SqliteSynchronous::Normal)
        .foreign_keys(true)
        .busy_timeout(Duration::from_secs(5));
    let pool = SqlitePoolOptions::new()
        .max_connections(4)
        .after_release(|conn, _| Box::pin(still_clean(conn)))
        .connect_with(options)
        .await?;
    sqlx::migrate!("../migrations").run(&pool).await?;
    Ok(pool)
}

/// Whether a connection given back to the pool may be used again: not if sqlx still
/// counts a transaction on it. That happens after a write failed with a full disk:
/// SQLite rolls the transaction back by itself, sqlx's ROLLBACK then fails and its
/// count stays at one, and the connection's next transaction would begin with a
/// SAVEPOINT that a failure leaves open, holding the write lock ("database is
/// locked" for every other connection). Such a connection is closed (SQLite rolls
/// back whatever it holds) and the pool opens a fresh one.
async fn still_clean(conn: &mut sqlx::SqliteConnection) -> Result<bool, sqlx::Error> {
    // The ROLLBACK of a transaction dropped on an error is queued on the connection;
    // the ping runs after it.
    conn.ping().await?;
    Ok(!conn.is_in_transaction())
}

/// Marks the runs that were going on when the server last stopped without ending
/// them (a crash, `kill -9`, a power cut) as interrupted; returns how many.
pub async fn mark_interrupted(pool: &SqlitePool) -> Result<u64, sqlx::Error> {
    let done = sqlx::query(&format!(
        "UPDATE runs SET status = 'interrupted', ended_at = {NOW}, \
         end_reason = 'interrupted: the server stopped during the run; the samples recorded until then are kept' \
         WHERE status = 'running'"
    ))
    .execute(pool)
    .await?;
    let jobs = format!(
        "UPDATE jobs SET status = 'failed', finished_at = {NOW}, \
         error = 'the server stopped during the job' WHERE status IN ('queued', 'running')"
    );
    sqlx::query(&jobs).execute(pool).await?;
    Ok(done.rows_affected())
}

/// On a new database, the two simulated stages of the papers with their models, so
/// that the dashboard can run an experiment at once; returns whether it seeded.
pub async fn seed(pool: &SqlitePool) -> Result<bool, sqlx::Error> {
    let stages: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM stages")
        .fetch_one(pool)
        .await?;
    let models: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM models")
        .fetch_one(pool)
        .await?;
    if stages + models > 0 {
        return Ok(false);
    }
    let seeds = [
        (
            "Simulated stage of 000 (5 kHz)",
            "000 (Ming et al. 2018): Table 1's P-I and the repaired eq 4 plant, sensor in V (10 um/V)",
            "000 stage",
            include_str!("../../../examples/ming2018-stage.json"),
        ),
        (
            "Simulated stage of 001 (20 kHz)",
            "001 (Yang et al. 2014): the P-I of the reproduction and P_m(s) of eq 19",
            "001 stage",
            include_str!("../../../examples/yang2014-stage.json"),
        ),
    ];
    let mut tx = pool.begin().await?;
    for (stage, description, model, json) in seeds {
        let stage_id: i64 = sqlx::query_scalar(&format!(
            "INSERT INTO stages (name, description, created_at) VALUES (?, ?, {NOW}) RETURNING id"
        ))
        .bind(stage)
        .bind(description)
        .fetch_one(&mut *tx)
        .await?;
        let rate: f64 = serde_json::from_str::<serde_json::Value>(json)
            .ok()
            .and_then(|v| v["sample_rate_hz"].as_f64())
            .unwrap_or(0.0);
        sqlx::query(&format!(
            "INSERT INTO models (id, stage_id, name, model_json, sample_rate_hz, provenance_json, created_at) \
             VALUES ({}, ?, ?, ?, ?, '{{\"source\": \"examples (the reproductions)\"}}', {NOW})",
            fresh_id(Fresh::Models)
        ))
        .bind(stage_id)
        .bind(model)
        .bind(json)
        .bind(rate)
        .execute(&mut *tx)
        .await?;
    }
    tx.commit().await?;
    Ok(true)
}
