//! The `check_machine` job: the machine probe (`server::machine_check`) on the loops'
//! CPU with their grants, and the gate that keeps it and the runs apart. A probe
//! spins a real-time thread on the loop's CPU, so it would steal a run's time: it
//! starts only when no run is going on, and no run starts until it has ended.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::time::{Duration, Instant};

use api::lab::{JobIn, JobOut};
use axum::Json;
use axum::http::StatusCode;

use crate::machine_check::{options, report_json};
use crate::serve::AppState;
use crate::serve::error::{ApiError, ApiResult};
use crate::serve::jobs::{self, unprocessable};

/// The longest check the server runs, s.
pub const MAX_SECONDS: f64 = 60.0;

/// Keeps the machine check and the runs apart.
#[derive(Debug, Clone, Default)]
pub struct MachineGate {
    /// Held shared while a run starts, exclusively while a check begins.
    gate: Arc<tokio::sync::RwLock<()>>,
    /// The job id of the check going on, or 0.
    job: Arc<AtomicI64>,
    /// Set when the server shuts down: the check stops at its next window.
    cancel: Arc<AtomicBool>,
}

impl MachineGate {
    /// The job id of the machine check going on now, if any.
    pub fn checking(&self) -> Option<i64> {
        match self.job.load(Ordering::Acquire) {
            0 => None,
            id => Some(id),
        }
    }

    /// Stops the check going on (at its next window, within a second) and any later one.
    pub fn cancel(&self) {
        self.cancel.store(true, Ordering::Release);
    }

    /// Held while a run starts: a check cannot begin until it is dropped, and the
    /// run is refused (409) while a check goes on.
    pub async fn run_may_start(&self) -> ApiResult<tokio::sync::RwLockReadGuard<'_, ()>> {
        let guard = self.gate.read().await;
        match self.checking() {
            None => Ok(guard),
            Some(job) => Err(ApiError::new(
                StatusCode::CONFLICT,
                format!(
                    "the machine check (job {job}) is going on; runs start once it has ended (GET /api/jobs/{job})"
                ),
            )),
        }
    }
}

/// Starts a `check_machine` job; 409 while a run or another check goes on.
pub(crate) async fn start_job(s: &AppState, input: JobIn) -> ApiResult<(StatusCode, Json<JobOut>)> {
    let JobIn::CheckMachine { rate_hz, seconds } = input.clone() else {
        return Err(ApiError::internal(
            "starting a machine check",
            &"not a machine check request",
        ));
    };
    let rate_hz = rate_hz.unwrap_or(20_000.0);
    let seconds = seconds.unwrap_or(10.0);
    if !(seconds.is_finite() && seconds > 0.0 && seconds <= MAX_SECONDS) {
        return Err(unprocessable(
            "seconds",
            format!("field `seconds`: {seconds} is not allowed"),
            "0 < seconds <= 60",
        ));
    }
    let opts = options(rate_hz, seconds, 0.5, 1.0, s.rt)
        .map_err(|e| unprocessable(e.field, format!("field {e}"), e.allowed))?;

    let job = {
        let _exclusive = s.machine.gate.write().await;
        if let Some(other) = s.machine.checking() {
            return Err(ApiError::new(
                StatusCode::CONFLICT,
                format!("a machine check (job {other}) is going on already"),
            ));
        }
        let running = s.runs.running();
        if !running.is_empty() {
            let ids: Vec<String> = running.iter().map(i64::to_string).collect();
            return Err(ApiError::new(
                StatusCode::CONFLICT,
                format!(
                    "runs {} are going on; the check would take their CPU (stop them first)",
                    ids.join(", ")
                ),
            ));
        }
        let job = jobs::insert_job(s, "check_machine", &input).await?;
        s.machine.job.store(job.id, Ordering::Release);
        job
    };

    let (pool, id, gate) = (s.db.clone(), job.id, s.machine.clone());
    let cancel = Arc::clone(&gate.cancel);
    tokio::spawn(async move {
        jobs::set_progress(&pool, id, 0.0).await;
        let started = Instant::now();
        let mut probe =
            tokio::task::spawn_blocking(move || realtime::machine::probe_until(&opts, &cancel));
        let mut tick = tokio::time::interval(Duration::from_millis(500));
        let outcome = loop {
            tokio::select! {
                done = &mut probe => break done,
                _ = tick.tick() => {
                    let p = (started.elapsed().as_secs_f64() / seconds).min(0.99);
                    jobs::set_progress(&pool, id, p).await;
                }
            }
        };
        let result = match outcome {
            Ok(Ok(report)) => {
                let kept = crate::machine_check::Verdict::of(&report, rate_hz);
                if let Err(e) = crate::machine_check::remember(&kept) {
                    tracing::error!("keeping the machine check's verdict: {e}");
                }
                Ok(report_json(&report, rate_hz))
            }
            Ok(Err(e)) => Err(e.to_string()),
            Err(e) => Err(format!("the machine check stopped unexpectedly: {e}")),
        };
        jobs::finish(&pool, id, result).await;
        gate.job.store(0, Ordering::Release);
    });
    Ok((StatusCode::ACCEPTED, Json(job)))
}
