//! Stages' hard limits in the lab database (`stage_limits`): written by
//! `piezolab stage limits` on the lab machine, read by every run on the stage and
//! shown by the API, which has no way to write them.

use realtime::StageLimits;
use sqlx::{Row, SqlitePool};

use crate::serve::db::NOW;

/// Why the limits could not be stored.
#[derive(Debug, thiserror::Error)]
pub enum LimitsError {
    /// The limits themselves.
    #[error(transparent)]
    Invalid(#[from] realtime::SafetyError),
    /// No stage with this id.
    #[error(
        "field `stage`: no stage with id {0} (allowed: the id of an existing stage, see GET /api/stages)"
    )]
    NoStage(i64),
    /// The database.
    #[error("the lab database: {0}")]
    Db(#[from] sqlx::Error),
}

/// The hard limits of `stage_id`, if set.
pub async fn load(pool: &SqlitePool, stage_id: i64) -> Result<Option<StageLimits>, sqlx::Error> {
    let row = sqlx::query("SELECT * FROM stage_limits WHERE stage_id = ?")
        .bind(stage_id)
        .fetch_optional(pool)
        .await?;
    row.map(|r| -> Result<StageLimits, sqlx::Error> {
        let y_min: Option<f64> = r.try_get("y_min")?;
        let y_max: Option<f64> = r.try_get("y_max")?;
        Ok(StageLimits {
            u_min_v: r.try_get("u_min_v")?,
            u_max_v: r.try_get("u_max_v")?,
            slew_v_per_s: r.try_get("slew_v_per_s")?,
            safe_output_v: r.try_get("safe_output_v")?,
            y_range: y_min.zip(y_max),
        })
    })
    .transpose()
}

/// Sets (or replaces) the hard limits of `stage_id`, noting who set them.
pub async fn store(
    pool: &SqlitePool,
    stage_id: i64,
    limits: StageLimits,
    set_by: &str,
) -> Result<(), LimitsError> {
    let limits = limits.validated()?;
    let found: Option<i64> = sqlx::query_scalar("SELECT id FROM stages WHERE id = ?")
        .bind(stage_id)
        .fetch_optional(pool)
        .await?;
    if found.is_none() {
        return Err(LimitsError::NoStage(stage_id));
    }
    sqlx::query(&format!(
        "INSERT INTO stage_limits (stage_id, u_min_v, u_max_v, slew_v_per_s, safe_output_v, y_min, y_max, set_by, set_at) \
         VALUES (?, ?, ?, ?, ?, ?, ?, ?, {NOW}) ON CONFLICT (stage_id) DO UPDATE SET \
         u_min_v = excluded.u_min_v, u_max_v = excluded.u_max_v, slew_v_per_s = excluded.slew_v_per_s, \
         safe_output_v = excluded.safe_output_v, y_min = excluded.y_min, y_max = excluded.y_max, \
         set_by = excluded.set_by, set_at = excluded.set_at"
    ))
    .bind(stage_id)
    .bind(limits.u_min_v)
    .bind(limits.u_max_v)
    .bind(limits.slew_v_per_s)
    .bind(limits.safe_output_v)
    .bind(limits.y_range.map(|r| r.0))
    .bind(limits.y_range.map(|r| r.1))
    .bind(set_by)
    .execute(pool)
    .await?;
    Ok(())
}

/// Removes the hard limits of `stage_id`; whether it had any.
pub async fn clear(pool: &SqlitePool, stage_id: i64) -> Result<bool, sqlx::Error> {
    let done = sqlx::query("DELETE FROM stage_limits WHERE stage_id = ?")
        .bind(stage_id)
        .execute(pool)
        .await?;
    Ok(done.rows_affected() > 0)
}

/// The wire form of the API.
pub fn to_api(l: &StageLimits) -> api::lab::HardLimits {
    api::lab::HardLimits {
        u_min_v: l.u_min_v,
        u_max_v: l.u_max_v,
        slew_v_per_s: l.slew_v_per_s,
        safe_output_v: l.safe_output_v,
        y_min: l.y_range.map(|r| r.0),
        y_max: l.y_range.map(|r| r.1),
    }
}
