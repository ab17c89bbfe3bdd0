//! The memory the runs going on may take: a run holds its reference and, in its
//! recorder, every sample until its end metrics are computed, so a long fast run takes
//! gigabytes. A start that would take the runs' total past half of this machine's
//! memory is refused with 429 before anything is stored, instead of the server (and
//! every loop in it) being killed for want of memory mid-run.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::http::StatusCode;

use crate::serve::error::{ApiError, ApiResult};
use crate::serve::experiment::RunManager;

/// Bytes a run holds per sample: the reference (8), the recorded sample (40) and the
/// end metrics' copies of the tracked samples (about 56).
pub const BYTES_PER_SAMPLE: u64 = 104;

/// Bytes a run holds whatever its length: the loop's rings (2^20 samples, 2^14
/// buckets) and the threads' stacks.
pub const BYTES_PER_RUN: u64 = 48 << 20;

/// How long a reservation counts without its run being seen going on (a start in
/// progress).
const STARTING: Duration = Duration::from_secs(30);

/// The runs' memory, reserved per stage (a stage has one run at a time).
#[derive(Debug, Clone)]
pub struct MemoryBudget {
    total: u64,
    reserved: Arc<Mutex<HashMap<i64, (u64, Instant)>>>,
}

impl Default for MemoryBudget {
    /// Half of this machine's memory (`MemTotal`), or 4 GiB where it cannot be read.
    fn default() -> Self {
        let mem = std::fs::read_to_string("/proc/meminfo")
            .ok()
            .and_then(|m| {
                m.lines()
                    .find_map(|l| l.strip_prefix("MemTotal:"))
                    .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
            })
            .map_or(8 << 30, |kb| kb * 1024);
        Self::new(mem / 2)
    }
}

impl MemoryBudget {
    /// A budget of `total` bytes for the runs.
    pub fn new(total: u64) -> Self {
        Self {
            total,
            reserved: Arc::default(),
        }
    }

    /// The bytes a run of `samples` samples holds.
    pub fn need(samples: usize) -> u64 {
        BYTES_PER_RUN + samples as u64 * BYTES_PER_SAMPLE
    }

    /// Reserves the memory of a run of `samples` on `stage_id`, or 429 naming what is
    /// taken. Reservations of stages whose run has ended are given back first.
    pub fn reserve(&self, runs: &RunManager, stage_id: i64, samples: usize) -> ApiResult<()> {
        let need = Self::need(samples);
        let mut reserved = self.reserved.lock().unwrap_or_else(|e| e.into_inner());
        reserved
            .retain(|stage, (_, at)| runs.running_on(*stage).is_some() || at.elapsed() < STARTING);
        reserved.remove(&stage_id);
        let taken: u64 = reserved.values().map(|(b, _)| b).sum();
        if taken + need > self.total {
            let mb = |b: u64| b >> 20;
            return Err(ApiError::field(
                StatusCode::TOO_MANY_REQUESTS,
                "duration_s",
                format!(
                    "field `duration_s`: this run would hold {} MB; the runs going on hold {} MB of the {} MB they may take",
                    mb(need),
                    mb(taken),
                    mb(self.total)
                ),
                "a shorter run, or one after the others have ended",
            ));
        }
        reserved.insert(stage_id, (need, Instant::now()));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn runs_past_the_budget_are_refused_and_a_stage_replaces_its_own() {
        let pool = sqlx::SqlitePool::connect_lazy("sqlite::memory:").expect("a lazy pool");
        let runs = RunManager::new(pool);
        // Room for two hour-long 20 kHz runs and a little.
        let hour = 72_000_000;
        let budget = MemoryBudget::new(2 * MemoryBudget::need(hour) + (64 << 20));
        budget.reserve(&runs, 1, hour).expect("the first");
        budget.reserve(&runs, 2, hour).expect("the second");
        let e = budget
            .reserve(&runs, 3, hour)
            .expect_err("no room for a third");
        assert_eq!(e.status, StatusCode::TOO_MANY_REQUESTS);
        assert_eq!(e.body.field.as_deref(), Some("duration_s"));
        assert!(e.body.error.contains("MB"), "{}", e.body.error);
        // A short run still fits, and a stage's new start replaces its reservation.
        budget.reserve(&runs, 3, 5_000).expect("a short one fits");
        budget.reserve(&runs, 2, hour).expect("stage 2 again");
        assert_eq!(MemoryBudget::need(0), BYTES_PER_RUN);
    }
}
