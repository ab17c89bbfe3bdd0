//! Runs going on now: each has its loop thread (`realtime::LoopThread`), a recorder
//! thread that drains the loop's rings, and a database writer task.
//!
//! The recorder hands full-rate samples to the writer in chunks of a quarter second,
//! so a crash of the server loses at most that much; it turns the decimated buckets
//! into live frames on a `broadcast` channel, where a slow WebSocket client lags and
//! skips frames without holding up the loop or anyone else. Nothing here ever waits
//! on the loop thread, and the loop never waits on anything here.
//!
//! **Storage faults.** A chunk that cannot be stored is tried once more after
//! [`CHUNK_RETRY_AFTER`]; if that fails too, the writer trips the loop's abort latch
//! (the output ramps to the safe value at the slew limit and the run ends
//! `aborted: storage: <error>`) and logs a `storage` event. Later chunks are still
//! tried, once each, and the run row's `samples` counts what was stored. The final
//! status is tried [`FINISH_TRIES`] times; if it still cannot be stored, the run
//! leaves the running runs anyway and its end is kept in memory, and the next start
//! on its stage ([`RunManager::claim_stage`]) stores it, or marks the row `failed`,
//! so a row left `running` never makes its stage busy.

use std::collections::HashMap;
use std::sync::mpsc as std_mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use api::live::{LiveBucket, LiveFrame, LiveStatus, Mmm};
use api::run::{OsGrants, RUN_REPORT_FORMAT, RunReport};
use axum::body::Bytes;
use control::controller_config::ConfiguredController;
use control::reference::Reference;
use realtime::rings::flags;
use realtime::select::AnyBackend;
use realtime::{
    AbortCause, AbortLatch, Backend as _, Bucket, Command, EndReason, Engine, LoopOptions,
    LoopThread, Sample, Telemetry,
};
use sqlx::SqlitePool;
use tokio::sync::{broadcast, mpsc, watch};

use crate::run_metrics;
use crate::serve::chunks;
use crate::serve::db::NOW;

/// How often the recorder hands samples to the database.
const CHUNK_EVERY: Duration = Duration::from_millis(250);
/// How often a live frame of buckets goes out.
const FRAME_EVERY: Duration = Duration::from_millis(50);
/// How often a live status frame goes out.
const STATUS_EVERY: Duration = Duration::from_millis(250);
/// Live frames a client may fall behind before it skips ahead.
const LIVE_BACKLOG: usize = 64;
/// How long the writer waits before it tries a failed chunk once more.
pub const CHUNK_RETRY_AFTER: Duration = Duration::from_millis(100);
/// Tries of the run's final status and metrics before its end is kept in memory.
pub const FINISH_TRIES: usize = 3;
/// The waits between those tries (about a second in all).
const FINISH_BACKOFF: [Duration; FINISH_TRIES - 1] =
    [Duration::from_millis(200), Duration::from_millis(800)];

/// What an operator asks of a running run.
#[derive(Debug)]
pub enum RunCommand {
    /// Ramp the output to the safe value at the slew limit, then end.
    Stop,
    /// Take over these gains at the next sample boundary, keeping the state.
    Swap(Box<ConfiguredController>),
}

/// A run going on now, as the handlers see it.
#[derive(Debug, Clone)]
pub struct ActiveRun {
    /// The stage it runs on.
    pub stage_id: i64,
    commands: std_mpsc::Sender<RunCommand>,
    live: broadcast::Sender<Bytes>,
    /// The loop's counters, readable at any time.
    pub telemetry: Arc<Telemetry>,
    /// The loop's e-stop latch: set here, seen by the next tick.
    pub estop: Arc<realtime::EStopLatch>,
    watchers: Arc<std::sync::atomic::AtomicUsize>,
    done: watch::Receiver<bool>,
}

/// Live WebSocket clients one run serves at most; one more gets 503.
pub const MAX_WATCHERS: usize = 32;

/// One watcher's place among a run's [`MAX_WATCHERS`]; given back when dropped.
#[derive(Debug)]
pub struct Watcher(Arc<std::sync::atomic::AtomicUsize>);

impl Drop for Watcher {
    fn drop(&mut self) {
        self.0.fetch_sub(1, std::sync::atomic::Ordering::AcqRel);
    }
}

impl ActiveRun {
    /// Subscribes to its live frames, if fewer than [`MAX_WATCHERS`] watch already.
    pub fn subscribe(&self) -> Option<(Watcher, broadcast::Receiver<Bytes>)> {
        use std::sync::atomic::Ordering;
        self.watchers
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| {
                (n < MAX_WATCHERS).then_some(n + 1)
            })
            .ok()?;
        Some((Watcher(Arc::clone(&self.watchers)), self.live.subscribe()))
    }
}

/// Everything a run needs, checked and built before the run row is written.
pub struct Prepared {
    /// The engine, with its backend and controller.
    pub engine: Engine<AnyBackend, ConfiguredController>,
    /// The engine's outside ends.
    pub links: realtime::EngineLinks<ConfiguredController>,
    /// How the loop thread runs.
    pub options: LoopOptions,
    /// The reference, when it is one of the generated kinds (its kind picks the
    /// metrics: J_m/J_e for periodic ones, step metrics, bandwidth for noise/sweeps).
    pub reference: Option<Reference>,
    /// The reference in its text form, as the run row keeps it.
    pub reference_text: String,
    /// The controller's label.
    pub label: String,
    /// What of the model the controller's internal model holds.
    pub internal_model: Option<api::run::InternalModel>,
    /// What of the stage's front the controller compensates.
    pub front: Option<api::run::FrontCompensation>,
    /// The backend in words.
    pub backend: String,
}

/// The runs going on now, by run id.
#[derive(Debug, Clone)]
pub struct RunManager {
    state: Arc<Mutex<Runs>>,
    pool: SqlitePool,
}

/// What the manager keeps behind its lock.
#[derive(Debug, Default)]
struct Runs {
    /// The runs going on now.
    active: HashMap<i64, ActiveRun>,
    /// Runs that have ended but whose end could not be stored.
    unstored: HashMap<i64, UnstoredEnd>,
    /// Starts under way, by stage: between [`RunManager::claim_stage`] and the end of
    /// the start request.
    starting: HashMap<i64, usize>,
}

/// A run's end as it would be stored: status, end reason, report, samples stored.
#[derive(Debug)]
struct RunEnd {
    status: &'static str,
    end_reason: String,
    report: Box<RunReport>,
    stored: i64,
}

/// An ended run whose row could not be updated (the disk full, say).
#[derive(Debug)]
struct UnstoredEnd {
    /// Its end, when the recorder delivered one.
    end: Option<RunEnd>,
    /// Why it could not be stored.
    error: String,
}

/// A start under way on a stage (from [`RunManager::claim_stage`]): while it lives,
/// another start does not take that stage's `running` rows for stale ones (this
/// start's row may be written but its loop not yet registered).
#[derive(Debug)]
pub struct StageClaim {
    manager: RunManager,
    stage_id: i64,
}

impl Drop for StageClaim {
    fn drop(&mut self) {
        let mut runs = self.manager.lock();
        if let Some(n) = runs.starting.get_mut(&self.stage_id) {
            *n -= 1;
            if *n == 0 {
                runs.starting.remove(&self.stage_id);
            }
        }
    }
}

/// What the recorder thread sends the writer task.
enum ToWriter {
    Chunk {
        seq: i64,
        k0: u64,
        data: Vec<u8>,
    },
    Finish {
        reason: EndReason,
        report: Box<RunReport>,
        /// The sequence number of the live `End` frame.
        frame_seq: u32,
    },
}

impl RunManager {
    /// No runs yet.
    pub fn new(pool: SqlitePool) -> Self {
        Self {
            state: Arc::default(),
            pool,
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Runs> {
        // A panic while holding the maps cannot leave them inconsistent (inserts and
        // removes only), so a poisoned lock is still good.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The run going on now on `stage_id`, if any.
    pub fn running_on(&self, stage_id: i64) -> Option<i64> {
        self.lock()
            .active
            .iter()
            .find(|(_, r)| r.stage_id == stage_id)
            .map(|(id, _)| *id)
    }

    /// The run `run_id` if it is going on now.
    pub fn get(&self, run_id: i64) -> Option<ActiveRun> {
        self.lock().active.get(&run_id).cloned()
    }

    /// The ids of the runs going on now.
    pub fn running(&self) -> Vec<i64> {
        let mut ids: Vec<i64> = self.lock().active.keys().copied().collect();
        ids.sort_unstable();
        ids
    }

    /// Sets the e-stop of run `run_id`, received at `at`: the loop's next tick starts
    /// the ramp to the safe output. No database, channel or ring is involved. `None`
    /// if the run is not going on; else its latch.
    pub fn estop(&self, run_id: i64, at: Instant) -> Option<Arc<realtime::EStopLatch>> {
        let latch = Arc::clone(&self.lock().active.get(&run_id)?.estop);
        latch.trip(at);
        Some(latch)
    }

    /// Sends `cmd` to the run; `false` if it is not going on.
    pub fn command(&self, run_id: i64, cmd: RunCommand) -> bool {
        match self.lock().active.get(&run_id) {
            Some(r) => r.commands.send(cmd).is_ok(),
            None => false,
        }
    }

    /// Waits until the run has ended and everything it recorded is stored.
    pub async fn wait(&self, run_id: i64) {
        let Some(mut done) = self.get(run_id).map(|r| r.done) else {
            return;
        };
        let _ = done.wait_for(|d| *d).await;
    }

    /// Stops every run and waits (up to `timeout`) until each has stored its samples;
    /// then tries once more to store the ends that could not be stored (else the next
    /// start-up would take those runs for interrupted ones).
    pub async fn stop_all(&self, timeout: Duration) {
        let ids = self.running();
        for id in &ids {
            self.command(*id, RunCommand::Stop);
        }
        let wait_all = async {
            for id in ids {
                self.wait(id).await;
            }
        };
        let _ = tokio::time::timeout(timeout, wait_all).await;
        let kept: Vec<(i64, UnstoredEnd)> = self.lock().unstored.drain().collect();
        for (id, end) in kept {
            if let Err(e) = store_stale_end(&self.pool, id, Some(&end)).await {
                tracing::error!("run {id}: its end could not be stored: {e}");
            }
        }
    }

    /// Claims `stage_id` for a run about to be started: every row of that stage still
    /// `running` whose run is not going on (its end could not be stored) gets its end
    /// now, the one kept in memory if there is one, else `failed`; so such a row never
    /// makes the stage busy. Call it just before the new run's row is written, and
    /// keep the claim until the run's loop has started (or failed to). While another
    /// start on the stage holds a claim, its rows are left alone. An error means a
    /// stale row could not be ended (the database cannot write).
    pub async fn claim_stage(&self, stage_id: i64) -> Result<StageClaim, sqlx::Error> {
        let alone = {
            let mut runs = self.lock();
            let n = runs.starting.entry(stage_id).or_default();
            *n += 1;
            *n == 1
        };
        let claim = StageClaim {
            manager: self.clone(),
            stage_id,
        };
        if alone {
            self.end_stale_rows(stage_id).await?;
        }
        Ok(claim)
    }

    /// Ends the `running` rows of `stage_id` whose run is not going on; how many.
    async fn end_stale_rows(&self, stage_id: i64) -> Result<u64, sqlx::Error> {
        let ids: Vec<i64> =
            sqlx::query_scalar("SELECT id FROM runs WHERE stage_id = ? AND status = 'running'")
                .bind(stage_id)
                .fetch_all(&self.pool)
                .await?;
        let mut ended = 0;
        for id in ids {
            let kept = {
                let mut runs = self.lock();
                if runs.active.contains_key(&id) {
                    continue;
                }
                runs.unstored.remove(&id)
            };
            if let Err(e) = store_stale_end(&self.pool, id, kept.as_ref()).await {
                if let Some(kept) = kept {
                    self.lock().unstored.insert(id, kept);
                }
                return Err(e);
            }
            ended += 1;
        }
        Ok(ended)
    }

    /// The run has ended: it leaves the running runs, and its end is kept if it could
    /// not be stored (in one step, so a claim never sees it in neither place).
    fn ended(&self, run_id: i64, unstored: Option<UnstoredEnd>) {
        let mut runs = self.lock();
        runs.active.remove(&run_id);
        if let Some(u) = unstored {
            runs.unstored.insert(run_id, u);
        }
    }

    /// Starts the loop of the run `run_id` (its row already written as running).
    pub fn start(
        &self,
        run_id: i64,
        stage_id: i64,
        prepared: Prepared,
    ) -> Result<(), realtime::RunError> {
        let Prepared {
            engine,
            links,
            options,
            reference,
            reference_text,
            label,
            internal_model,
            front,
            backend,
        } = prepared;
        let ts_s = engine.config().ts_s;
        // The samples to expect: the reference, and room for the ramp at its end.
        let expected = engine.reference_len() + engine.reference_len() / 64 + 4096;
        let (cmd_tx, cmd_rx) = std_mpsc::channel();
        let (live_tx, _) = broadcast::channel(LIVE_BACKLOG);
        let (done_tx, done_rx) = watch::channel(false);
        let (writer_tx, writer_rx) = mpsc::unbounded_channel();
        let telemetry = Arc::clone(&links.telemetry);
        let estop = Arc::clone(&links.estop);
        let writer = Writer {
            manager: self.clone(),
            run_id,
            abort: Arc::clone(&links.abort),
            stored: 0,
            fault: None,
        };
        let thread = LoopThread::spawn(engine, options)?;
        self.lock().active.insert(
            run_id,
            ActiveRun {
                stage_id,
                commands: cmd_tx,
                live: live_tx.clone(),
                telemetry,
                estop,
                watchers: Arc::default(),
                done: done_rx,
            },
        );
        tokio::spawn(write_run(writer, writer_rx, live_tx.clone(), done_tx));
        let recorder = Recorder {
            run_id,
            ts_s,
            expected,
            links,
            commands: cmd_rx,
            live: live_tx,
            writer: writer_tx,
            reference,
            reference_text,
            label,
            internal_model,
            front,
            backend,
        };
        std::thread::Builder::new()
            .name(format!("recorder-{run_id}"))
            .spawn(move || recorder.run(thread))
            .map_err(realtime::RunError::Thread)?;
        tracing::info!(target: "piezolab::runs", run_id, stage_id, ts_s, "run started");
        Ok(())
    }
}

/// The recorder thread's state.
struct Recorder {
    run_id: i64,
    ts_s: f64,
    /// Samples the run should have, to size the buffer once: a growing buffer briefly
    /// holds its old and its doubled copy (three times the samples).
    expected: usize,
    links: realtime::EngineLinks<ConfiguredController>,
    commands: std_mpsc::Receiver<RunCommand>,
    live: broadcast::Sender<Bytes>,
    writer: mpsc::UnboundedSender<ToWriter>,
    reference: Option<Reference>,
    reference_text: String,
    label: String,
    internal_model: Option<api::run::InternalModel>,
    front: Option<api::run::FrontCompensation>,
    backend: String,
}

impl Recorder {
    fn run(mut self, thread: LoopThread<AnyBackend, ConfiguredController>) {
        let os = thread.os.clone();
        let mut all: Vec<Sample> = Vec::with_capacity(self.expected);
        let mut chunk_from = 0usize;
        let mut chunk_seq = 0i64;
        let mut frame_seq = 0u32;
        let mut buckets: Vec<Bucket> = Vec::new();
        let (mut last_chunk, mut last_frame, mut last_status) =
            (Instant::now(), Instant::now(), Instant::now());
        let mut finished = false;
        // Commands the loop's ring had no room for yet: handed over in order, never
        // dropped while the loop runs.
        let mut pending: std::collections::VecDeque<Command<ConfiguredController>> =
            std::collections::VecDeque::new();
        while !finished {
            finished = thread.is_finished();
            while let Ok(cmd) = self.commands.try_recv() {
                pending.push_back(match cmd {
                    RunCommand::Stop => Command::Stop,
                    RunCommand::Swap(new) => Command::Swap(new),
                });
            }
            while let Some(c) = pending.pop_front() {
                if let Err(realtime::rings::PushError::Full(c)) = self.links.commands.push(c) {
                    pending.push_front(c);
                    break;
                }
            }
            while let Ok(s) = self.links.samples.pop() {
                all.push(s);
            }
            while let Ok(b) = self.links.buckets.pop() {
                buckets.push(b);
            }
            while self.links.retired.pop().is_ok() {}
            let now = Instant::now();
            if finished || now - last_chunk >= CHUNK_EVERY {
                self.send_chunk(&all[chunk_from..], &mut chunk_seq);
                chunk_from = all.len();
                last_chunk = now;
            }
            if (finished || now - last_frame >= FRAME_EVERY) && !buckets.is_empty() {
                self.send_buckets(&buckets, &mut frame_seq);
                buckets.clear();
                last_frame = now;
            }
            if finished || now - last_status >= STATUS_EVERY {
                self.send_status(&mut frame_seq);
                last_status = now;
            }
            if !finished {
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        let outcome = thread.join();
        // The last samples of the ramp-down may arrive after the thread ended.
        let before = all.len();
        while let Ok(s) = self.links.samples.pop() {
            all.push(s);
        }
        if all.len() > before {
            self.send_chunk(&all[before..], &mut chunk_seq);
        }
        let link = outcome.engine.backend().link_counters();
        let tracked: Vec<&Sample> = all
            .iter()
            .filter(|s| s.flags & flags::ENDING == 0)
            .collect();
        let fs_hz = 1.0 / self.ts_s;
        let report = RunReport {
            format: RUN_REPORT_FORMAT.to_owned(),
            backend: self.backend.clone(),
            controller: self.label.clone(),
            internal_model: self.internal_model,
            front: self.front,
            reference: self.reference_text.clone(),
            sample_rate_hz: fs_hz,
            samples: all.len() as u64,
            tracked_samples: tracked.len() as u64,
            end: outcome.reason.to_string(),
            aborted: !outcome.reason.is_normal(),
            tracking: run_metrics::tracking(&tracked),
            delay_shifted: self
                .reference
                .as_ref()
                .and_then(|r| run_metrics::delay_shifted(r, &tracked, self.ts_s)),
            step: self
                .reference
                .as_ref()
                .and_then(|r| run_metrics::step(r, &tracked, self.ts_s)),
            bandwidth_hz: self
                .reference
                .as_ref()
                .and_then(|r| run_metrics::bandwidth(r, &tracked, self.ts_s)),
            telemetry: run_metrics::telemetry(&self.links.telemetry, link),
            os: OsGrants {
                priority: os.priority,
                affinity: os.affinity,
                memory_lock: os.memory_lock,
                timer_slack: os.timer_slack,
            },
            recording: None,
        };
        let _ = self.writer.send(ToWriter::Finish {
            reason: outcome.reason,
            report: Box::new(report),
            frame_seq,
        });
    }

    fn send_chunk(&self, samples: &[Sample], seq: &mut i64) {
        if samples.is_empty() {
            return;
        }
        let mut data = Vec::new();
        chunks::encode(samples, &mut data);
        let _ = self.writer.send(ToWriter::Chunk {
            seq: *seq,
            k0: samples[0].k,
            data,
        });
        *seq += 1;
    }

    fn send_buckets(&self, buckets: &[Bucket], seq: &mut u32) {
        let mmm = |m: realtime::MinMaxMean| Mmm {
            min: m.min,
            max: m.max,
            mean: m.mean,
        };
        let frame = LiveFrame::Buckets {
            seq: *seq,
            run_id: self.run_id,
            sample_rate_hz: 1.0 / self.ts_s,
            buckets: buckets
                .iter()
                .map(|b| LiveBucket {
                    k0: b.k0,
                    n: b.n,
                    flags: b.flags,
                    r: mmm(b.r),
                    y: mmm(b.y),
                    u_v: mmm(b.u_v),
                    e: mmm(b.e),
                })
                .collect(),
        };
        *seq = seq.wrapping_add(1);
        // No subscriber is not an error: nobody is watching.
        let _ = self.live.send(Bytes::from(api::live::encode(&frame)));
    }

    fn send_status(&self, seq: &mut u32) {
        // The device link's counters stay with the engine on the loop thread; the
        // live status carries the loop's own.
        let t = run_metrics::telemetry(&self.links.telemetry, realtime::LinkCounters::default());
        let frame = LiveFrame::Status {
            seq: *seq,
            run_id: self.run_id,
            status: LiveStatus::from_telemetry(self.links.telemetry.counters().ticks, &t),
        };
        *seq = seq.wrapping_add(1);
        let _ = self.live.send(Bytes::from(api::live::encode(&frame)));
    }
}

/// The writer task's state: what it has stored, and the storage fault, if any.
struct Writer {
    manager: RunManager,
    run_id: i64,
    /// The loop's abort latch, tripped when a chunk cannot be stored.
    abort: Arc<AbortLatch>,
    /// Samples stored so far: what the run row's `samples` says.
    stored: i64,
    /// The error that ended the run, once a chunk could not be stored.
    fault: Option<String>,
}

/// Stores what the recorder sends, in order; at the end, the run's status and
/// metrics, then the run leaves the map of running runs (also when its end could not
/// be stored: then the end is kept for [`RunManager::claim_stage`]).
async fn write_run(
    mut w: Writer,
    mut rx: mpsc::UnboundedReceiver<ToWriter>,
    live: broadcast::Sender<Bytes>,
    done: watch::Sender<bool>,
) {
    let mut unstored = None;
    let mut finished = false;
    while let Some(msg) = rx.recv().await {
        match msg {
            ToWriter::Chunk { seq, k0, data } => w.chunk(seq, k0, &data).await,
            ToWriter::Finish {
                reason,
                report,
                frame_seq,
            } => {
                finished = true;
                let (end_reason, not_stored) = w.finish(reason, report).await;
                unstored = not_stored;
                let frame = LiveFrame::End {
                    seq: frame_seq,
                    run_id: w.run_id,
                    status: end_reason,
                };
                let _ = live.send(Bytes::from(api::live::encode(&frame)));
            }
        }
    }
    if !finished {
        unstored = w.recorder_died().await;
    }
    w.manager.ended(w.run_id, unstored);
    let _ = done.send(true);
}

impl Writer {
    fn pool(&self) -> &SqlitePool {
        &self.manager.pool
    }

    /// Stores one chunk: tried again after [`CHUNK_RETRY_AFTER`] while no fault has
    /// happened, once only after one.
    async fn chunk(&mut self, seq: i64, k0: u64, data: &[u8]) {
        let n = (data.len() / chunks::RECORD_BYTES) as i64;
        let total = self.stored + n;
        let mut result = store_chunk(self.pool(), self.run_id, seq, k0, total, data).await;
        if result.is_err() && self.fault.is_none() {
            tokio::time::sleep(CHUNK_RETRY_AFTER).await;
            result = store_chunk(self.pool(), self.run_id, seq, k0, total, data).await;
        }
        match result {
            Ok(()) => self.stored = total,
            Err(e) => self.storage_failed(seq, &e).await,
        }
    }

    /// A chunk could not be stored: the first time, the loop is told to end (the
    /// ramp to the safe output) and a `storage` event is logged if it can be.
    async fn storage_failed(&mut self, seq: i64, e: &sqlx::Error) {
        let run_id = self.run_id;
        tracing::error!("run {run_id}: chunk {seq} could not be stored: {e}");
        if self.fault.is_some() {
            return;
        }
        self.abort.trip(AbortCause::Storage);
        let error = e.to_string();
        let detail = serde_json::json!({ "error": error }).to_string();
        if let Err(e) = store_event(self.pool(), run_id, "storage", &detail).await {
            tracing::error!("run {run_id}: the storage event could not be stored: {e}");
        }
        self.fault = Some(error);
    }

    /// Stores the run's end, tried [`FINISH_TRIES`] times; the end reason, and the
    /// end if it could not be stored.
    async fn finish(
        &self,
        reason: EndReason,
        report: Box<RunReport>,
    ) -> (String, Option<UnstoredEnd>) {
        let (status, end_reason) = end_text(reason, self.fault.as_deref());
        match status {
            "completed" | "stopped" => {
                tracing::info!(target: "piezolab::runs", run_id = self.run_id, status, reason = %end_reason, "run ended");
            }
            _ => {
                tracing::warn!(target: "piezolab::runs", run_id = self.run_id, status, reason = %end_reason, "run ended");
            }
        }
        let end = RunEnd {
            status,
            end_reason: end_reason.clone(),
            report,
            stored: self.stored,
        };
        let mut result = finish(self.pool(), self.run_id, &end).await;
        for wait in FINISH_BACKOFF {
            if result.is_ok() {
                break;
            }
            tokio::time::sleep(wait).await;
            result = finish(self.pool(), self.run_id, &end).await;
        }
        let unstored = result.err().map(|e| {
            tracing::error!(
                "run {}: its end could not be stored ({FINISH_TRIES} tries): {e}",
                self.run_id
            );
            UnstoredEnd {
                end: Some(end),
                error: e.to_string(),
            }
        });
        (end_reason, unstored)
    }

    /// The recorder thread died without finishing: the row is marked failed, keeping
    /// what was stored; if even that fails, the failure is kept.
    async fn recorder_died(&self) -> Option<UnstoredEnd> {
        let q = format!(
            "UPDATE runs SET status = 'failed', ended_at = {NOW}, \
             end_reason = 'failed: the recorder stopped unexpectedly' WHERE id = ? AND status = 'running'"
        );
        let result = sqlx::query(&q).bind(self.run_id).execute(self.pool()).await;
        result.err().map(|e| UnstoredEnd {
            end: None,
            error: e.to_string(),
        })
    }
}

/// The status and end reason of a run that ended for `reason`; a storage fault makes
/// it `aborted: storage: <error>` (naming the loop's own reason if it was another).
fn end_text(reason: EndReason, fault: Option<&str>) -> (&'static str, String) {
    let status = match reason {
        EndReason::Completed => "completed",
        EndReason::Stopped => "stopped",
        _ => "aborted",
    };
    match fault {
        None => (status, reason.to_string()),
        Some(error) if reason == EndReason::Storage => ("aborted", format!("{reason}: {error}")),
        Some(error) => (
            "aborted",
            format!("aborted: storage: {error} (the loop had ended: {reason})"),
        ),
    }
}

/// Ends the stale `running` row `run_id`: with the end kept in memory if there is one
/// and it can be stored now, else as `failed`.
async fn store_stale_end(
    pool: &SqlitePool,
    run_id: i64,
    kept: Option<&UnstoredEnd>,
) -> Result<(), sqlx::Error> {
    if let Some(end) = kept.and_then(|k| k.end.as_ref()) {
        match finish(pool, run_id, end).await {
            Ok(()) => return Ok(()),
            Err(e) => {
                tracing::error!("run {run_id}: its kept end could not be stored: {e}")
            }
        }
    }
    let reason = match kept {
        Some(UnstoredEnd {
            end: Some(end),
            error,
        }) => format!(
            "failed: the run ended ({}) but its end could not be stored (storage: {error})",
            end.end_reason
        ),
        Some(UnstoredEnd { end: None, error }) => {
            format!("failed: the run ended but its end could not be stored (storage: {error})")
        }
        None => "failed: the run ended but its end could not be stored (storage: the error was not kept)"
            .to_owned(),
    };
    sqlx::query(&format!(
        "UPDATE runs SET status = 'failed', ended_at = {NOW}, end_reason = ? \
         WHERE id = ? AND status = 'running'"
    ))
    .bind(reason)
    .bind(run_id)
    .execute(pool)
    .await?;
    Ok(())
}

/// Stores one chunk and the run's count of stored samples, `samples`, in one
/// transaction.
async fn store_chunk(
    pool: &SqlitePool,
    run_id: i64,
    seq: i64,
    k0: u64,
    samples: i64,
    data: &[u8],
) -> Result<(), sqlx::Error> {
    let n = (data.len() / chunks::RECORD_BYTES) as i64;
    let mut tx = pool.begin().await?;
    sqlx::query("INSERT INTO run_chunks (run_id, seq, k0, n, data) VALUES (?, ?, ?, ?, ?)")
        .bind(run_id)
        .bind(seq)
        .bind(k0 as i64)
        .bind(n)
        .bind(data)
        .execute(&mut *tx)
        .await?;
    sqlx::query("UPDATE runs SET samples = ? WHERE id = ?")
        .bind(samples)
        .bind(run_id)
        .execute(&mut *tx)
        .await?;
    tx.commit().await
}

/// Logs a run event of `kind` with its JSON detail.
async fn store_event(
    pool: &SqlitePool,
    run_id: i64,
    kind: &str,
    detail: &str,
) -> Result<(), sqlx::Error> {
    sqlx::query(&format!(
        "INSERT INTO run_events (run_id, at, kind, detail_json) VALUES (?, {NOW}, ?, ?)"
    ))
    .bind(run_id)
    .bind(kind)
    .bind(detail)
    .execute(pool)
    .await?;
    Ok(())
}

/// Stores the end of a run still `running`: status, end reason, report, the count of
/// samples stored, and its metrics, in one transaction. A row no longer running is
/// left as it is.
async fn finish(pool: &SqlitePool, run_id: i64, end: &RunEnd) -> Result<(), sqlx::Error> {
    let report = &end.report;
    let report_json = serde_json::to_string(report).unwrap_or_default();
    let mut tx = pool.begin().await?;
    let updated = sqlx::query(&format!(
        "UPDATE runs SET status = ?, end_reason = ?, ended_at = {NOW}, report_json = ?, samples = ? \
         WHERE id = ? AND status = 'running'"
    ))
    .bind(end.status)
    .bind(&end.end_reason)
    .bind(report_json)
    .bind(end.stored)
    .bind(run_id)
    .execute(&mut *tx)
    .await?;
    if updated.rows_affected() == 0 {
        return tx.commit().await;
    }
    let m = api::table::RunMetrics::from_report(report);
    let finite = |v: f64| v.is_finite().then_some(v);
    sqlx::query(
        "INSERT INTO run_metrics (run_id, rmse_um, maxe_um, rmse_pct, maxe_pct, j_m_um, j_e_um, \
         rise_time_s, settling_time_s, overshoot_pct, n_v, bandwidth_hz, lateness_p999_us, missed_deadlines) \
         VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
    )
    .bind(run_id)
    .bind(m.rmse_um)
    .bind(m.maxe_um)
    .bind(m.rmse_pct)
    .bind(m.maxe_pct)
    .bind(m.j_m_um)
    .bind(m.j_e_um)
    .bind(m.rise_time_s)
    .bind(m.settling_time_s)
    .bind(m.overshoot_pct)
    .bind(m.n_v)
    .bind(m.bandwidth_hz)
    .bind(finite(report.telemetry.lateness.p999_us))
    .bind(report.telemetry.missed_deadlines as i64)
    .execute(&mut *tx)
    .await?;
    tx.commit().await
}
