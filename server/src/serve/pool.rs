//! The job pool: identification and diagnosis jobs run at most [`JobPool::workers`]
//! at a time (the rest wait as `queued`), and at most [`MAX_QUEUED`] wait. A job past
//! that is refused with 429 before anything is stored, so no number of requests can
//! pile up work or memory behind the running loops.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use axum::http::StatusCode;
use tokio::sync::{OwnedSemaphorePermit, Semaphore};

use crate::serve::error::{ApiError, ApiResult};

/// Jobs that may wait for a worker.
pub const MAX_QUEUED: usize = 16;

/// Workers and the count of admitted jobs (running or waiting).
#[derive(Debug, Clone)]
pub struct JobPool {
    slots: Arc<Semaphore>,
    workers: usize,
    admitted: Arc<AtomicUsize>,
}

impl Default for JobPool {
    /// One worker per core but one (the loops keep a core), at least one.
    fn default() -> Self {
        let cores = std::thread::available_parallelism().map_or(1, usize::from);
        Self::new(cores.saturating_sub(1).max(1))
    }
}

/// A job's place in the pool, from admission to its end.
#[derive(Debug)]
pub struct Ticket {
    slots: Arc<Semaphore>,
    admitted: Arc<AtomicUsize>,
}

impl Drop for Ticket {
    fn drop(&mut self) {
        self.admitted.fetch_sub(1, Ordering::AcqRel);
    }
}

impl Ticket {
    /// Waits for a worker; the job runs while the permit lives.
    pub async fn start(&self) -> Option<OwnedSemaphorePermit> {
        Arc::clone(&self.slots).acquire_owned().await.ok()
    }
}

impl JobPool {
    /// A pool of `workers` workers (at least 1).
    pub fn new(workers: usize) -> Self {
        let workers = workers.max(1);
        Self {
            slots: Arc::new(Semaphore::new(workers)),
            workers,
            admitted: Arc::default(),
        }
    }

    /// Jobs run at once.
    pub fn workers(&self) -> usize {
        self.workers
    }

    /// Jobs running now.
    pub fn running(&self) -> usize {
        self.workers - self.slots.available_permits().min(self.workers)
    }

    /// Jobs admitted and waiting for a worker.
    pub fn queued(&self) -> usize {
        self.admitted
            .load(Ordering::Acquire)
            .saturating_sub(self.running())
    }

    /// Admits a job, or 429 when [`MAX_QUEUED`] already wait.
    pub fn admit(&self) -> ApiResult<Ticket> {
        let cap = self.workers + MAX_QUEUED;
        self.admitted
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| {
                (n < cap).then_some(n + 1)
            })
            .map_err(|_| {
                ApiError::new(
                    StatusCode::TOO_MANY_REQUESTS,
                    format!(
                        "{cap} jobs are running or queued ({} at a time, {MAX_QUEUED} waiting at most); try again when one has ended",
                        self.workers
                    ),
                )
            })?;
        Ok(Ticket {
            slots: Arc::clone(&self.slots),
            admitted: Arc::clone(&self.admitted),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn the_pool_runs_its_workers_queues_the_rest_and_refuses_past_the_queue() {
        let pool = JobPool::new(2);
        let tickets: Vec<Ticket> = (0..2 + MAX_QUEUED)
            .map(|_| pool.admit().expect("room"))
            .collect();
        let e = pool.admit().expect_err("full");
        assert_eq!(e.status, StatusCode::TOO_MANY_REQUESTS);
        let a = tickets[0].start().await.expect("a worker");
        let _b = tickets[1].start().await.expect("a worker");
        let third =
            tokio::time::timeout(std::time::Duration::from_millis(50), tickets[2].start()).await;
        assert!(third.is_err(), "a third job waits for a worker");
        drop(a);
        assert!(tickets[2].start().await.is_some());
        drop(tickets);
        assert!(pool.admit().is_ok(), "ended jobs free their places");
    }
}
