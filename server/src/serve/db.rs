//! The lab database: one SQLite file in the data directory, created and migrated at
//! start-up, in WAL mode so that readers never wait for the recorder.

use std::path::Path;
use std::str::FromStr;
use std::time::Duration;

use sqlx::SqlitePool;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};

/// The database file's name inside the data directory.
pub const DB_FILE: &str = "piezolab.sqlite";

/// The current time as RFC 3339 UTC with milliseconds, as SQLite writes it.
pub const NOW: &str = "strftime('%Y-%m-%dT%H:%M:%fZ', 'now')";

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
        .connect_with(options)
        .await?;
    sqlx::migrate!("../migrations").run(&pool).await?;
    Ok(pool)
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
