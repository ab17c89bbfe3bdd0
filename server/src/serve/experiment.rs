//! Runs going on now: each has its loop thread (`realtime::LoopThread`), a recorder
//! thread that drains the loop's rings, and a database writer task.
//!
//! The recorder hands full-rate samples to the writer in chunks of a quarter second,
//! so a crash of the server loses at most that much; it turns the decimated buckets
//! into live frames on a `broadcast` channel, where a slow WebSocket client lags and
//! skips frames without holding up the loop or anyone else. Nothing here ever waits
//! on the loop thread, and the loop never waits on anything here.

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
use realtime::{Backend as _, Bucket, Command, Engine, LoopOptions, LoopThread, Sample, Telemetry};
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
    /// The backend in words.
    pub backend: String,
}

/// The runs going on now, by run id.
#[derive(Debug, Clone)]
pub struct RunManager {
    active: Arc<Mutex<HashMap<i64, ActiveRun>>>,
    pool: SqlitePool,
}

/// What the recorder thread sends the writer task.
enum ToWriter {
    Chunk {
        seq: i64,
        k0: u64,
        samples: i64,
        data: Vec<u8>,
    },
    Finish {
        status: &'static str,
        end_reason: String,
        report: Box<RunReport>,
        /// The sequence number of the live `End` frame.
        frame_seq: u32,
    },
}

impl RunManager {
    /// No runs yet.
    pub fn new(pool: SqlitePool) -> Self {
        Self {
            active: Arc::new(Mutex::new(HashMap::new())),
            pool,
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<i64, ActiveRun>> {
        // A panic while holding the map cannot leave it inconsistent (inserts and
        // removes only), so a poisoned lock is still good.
        self.active.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The run going on now on `stage_id`, if any.
    pub fn running_on(&self, stage_id: i64) -> Option<i64> {
        self.lock()
            .iter()
            .find(|(_, r)| r.stage_id == stage_id)
            .map(|(id, _)| *id)
    }

    /// The run `run_id` if it is going on now.
    pub fn get(&self, run_id: i64) -> Option<ActiveRun> {
        self.lock().get(&run_id).cloned()
    }

    /// The ids of the runs going on now.
    pub fn running(&self) -> Vec<i64> {
        let mut ids: Vec<i64> = self.lock().keys().copied().collect();
        ids.sort_unstable();
        ids
    }

    /// Sets the e-stop of run `run_id`, received at `at`: the loop's next tick starts
    /// the ramp to the safe output. No database, channel or ring is involved. `None`
    /// if the run is not going on; else its latch.
    pub fn estop(&self, run_id: i64, at: Instant) -> Option<Arc<realtime::EStopLatch>> {
        let latch = Arc::clone(&self.lock().get(&run_id)?.estop);
        latch.trip(at);
        Some(latch)
    }

    /// Sends `cmd` to the run; `false` if it is not going on.
    pub fn command(&self, run_id: i64, cmd: RunCommand) -> bool {
        match self.lock().get(&run_id) {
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

    /// Stops every run and waits (up to `timeout`) until each has stored its samples.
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
            backend,
        } = prepared;
        let ts_s = engine.config().ts_s;
        let (cmd_tx, cmd_rx) = std_mpsc::channel();
        let (live_tx, _) = broadcast::channel(LIVE_BACKLOG);
        let (done_tx, done_rx) = watch::channel(false);
        let (writer_tx, writer_rx) = mpsc::unbounded_channel();
        let telemetry = Arc::clone(&links.telemetry);
        let estop = Arc::clone(&links.estop);
        let thread = LoopThread::spawn(engine, options)?;
        self.lock().insert(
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
        tokio::spawn(write_run(
            self.clone(),
            run_id,
            writer_rx,
            live_tx.clone(),
            done_tx,
        ));
        let recorder = Recorder {
            run_id,
            ts_s,
            links,
            commands: cmd_rx,
            live: live_tx,
            writer: writer_tx,
            reference,
            reference_text,
            label,
            backend,
        };
        std::thread::Builder::new()
            .name(format!("recorder-{run_id}"))
            .spawn(move || recorder.run(thread))
            .map_err(realtime::RunError::Thread)?;
        Ok(())
    }
}

/// The recorder thread's state.
struct Recorder {
    run_id: i64,
    ts_s: f64,
    links: realtime::EngineLinks<ConfiguredController>,
    commands: std_mpsc::Receiver<RunCommand>,
    live: broadcast::Sender<Bytes>,
    writer: mpsc::UnboundedSender<ToWriter>,
    reference: Option<Reference>,
    reference_text: String,
    label: String,
    backend: String,
}

impl Recorder {
    fn run(mut self, thread: LoopThread<AnyBackend, ConfiguredController>) {
        let os = thread.os.clone();
        let mut all: Vec<Sample> = Vec::new();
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
                self.send_chunk(&all[chunk_from..], &mut chunk_seq, all.len());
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
            self.send_chunk(&all[before..], &mut chunk_seq, all.len());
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
        let status = match outcome.reason {
            realtime::EndReason::Completed => "completed",
            realtime::EndReason::Stopped => "stopped",
            _ => "aborted",
        };
        let _ = self.writer.send(ToWriter::Finish {
            status,
            end_reason: outcome.reason.to_string(),
            report: Box::new(report),
            frame_seq,
        });
    }

    fn send_chunk(&self, samples: &[Sample], seq: &mut i64, total: usize) {
        if samples.is_empty() {
            return;
        }
        let mut data = Vec::new();
        chunks::encode(samples, &mut data);
        let _ = self.writer.send(ToWriter::Chunk {
            seq: *seq,
            k0: samples[0].k,
            samples: total as i64,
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

/// Stores what the recorder sends, in order; at the end, the run's status and
/// metrics, then the run leaves the map of running runs.
async fn write_run(
    manager: RunManager,
    run_id: i64,
    mut rx: mpsc::UnboundedReceiver<ToWriter>,
    live: broadcast::Sender<Bytes>,
    done: watch::Sender<bool>,
) {
    let pool = &manager.pool;
    let mut finished = false;
    while let Some(msg) = rx.recv().await {
        let result = match msg {
            ToWriter::Chunk {
                seq,
                k0,
                samples,
                data,
            } => store_chunk(pool, run_id, seq, k0, samples, data).await,
            ToWriter::Finish {
                status,
                end_reason,
                report,
                frame_seq,
            } => {
                finished = true;
                let r = finish(pool, run_id, status, &end_reason, &report).await;
                let frame = LiveFrame::End {
                    seq: frame_seq,
                    run_id,
                    status: end_reason,
                };
                let _ = live.send(Bytes::from(api::live::encode(&frame)));
                r
            }
        };
        if let Err(e) = result {
            eprintln!("piezolab serve: storing run {run_id}: {e}");
        }
    }
    if !finished {
        // The recorder thread died without finishing: keep what it stored.
        let q = format!(
            "UPDATE runs SET status = 'failed', ended_at = {NOW}, \
             end_reason = 'failed: the recorder stopped unexpectedly' WHERE id = ? AND status = 'running'"
        );
        let _ = sqlx::query(&q).bind(run_id).execute(pool).await;
    }
    manager.lock().remove(&run_id);
    let _ = done.send(true);
}

async fn store_chunk(
    pool: &SqlitePool,
    run_id: i64,
    seq: i64,
    k0: u64,
    samples: i64,
    data: Vec<u8>,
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

async fn finish(
    pool: &SqlitePool,
    run_id: i64,
    status: &str,
    end_reason: &str,
    report: &RunReport,
) -> Result<(), sqlx::Error> {
    let report_json = serde_json::to_string(report).unwrap_or_default();
    let mut tx = pool.begin().await?;
    sqlx::query(&format!(
        "UPDATE runs SET status = ?, end_reason = ?, ended_at = {NOW}, report_json = ?, samples = ? WHERE id = ?"
    ))
    .bind(status)
    .bind(end_reason)
    .bind(report_json)
    .bind(report.samples as i64)
    .bind(run_id)
    .execute(&mut *tx)
    .await?;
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
