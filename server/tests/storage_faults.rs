//! Storage faults on a real small filesystem: a 20 kHz run on a tmpfs of a few MB
//! fills it; the run must ramp to the safe output and end `aborted: storage`, the
//! server keep answering, the SQLite file stay intact, and the stage not stay busy.
//! And a `running` row whose run is not going on (its end could not be stored) does
//! not make its stage busy.

mod common;
#[path = "common/small_fs.rs"]
mod small_fs;

use std::time::{Duration, Instant};

use common::Lab;
use realtime::rings::flags;
use serde_json::{Value, json};
use small_fs::SmallFs;
use sqlx::SqlitePool;

const REFERENCE: &str = "sine:amp_um=2.5,offset_um=2.5,freq_hz=5,phase_rad=-1.5707963267948966";
/// The tmpfs, MB.
const FS_MB: u32 = 8;
/// Left free by the ballast before the run: about three seconds of 20 kHz chunks.
const LEAVE_FREE: u64 = 2_000_000;
/// Free bytes below which the next quarter-second chunk (~165 kB of samples plus the
/// WAL's page headers) no longer fits: the disk is full for the run.
const FULL_BELOW: u64 = 200_000;

async fn open_db(dir: &std::path::Path) -> SqlitePool {
    SqlitePool::connect(&format!(
        "sqlite://{}",
        dir.join(server::serve::db::DB_FILE).display()
    ))
    .await
    .expect("the SQLite file opens")
}

/// Every sample stored for run `id`, in order.
async fn stored_samples(pool: &SqlitePool, id: i64) -> Vec<realtime::Sample> {
    let chunks: Vec<Vec<u8>> =
        sqlx::query_scalar("SELECT data FROM run_chunks WHERE run_id = ? ORDER BY seq")
            .bind(id)
            .fetch_all(pool)
            .await
            .unwrap();
    let mut out = Vec::new();
    for data in chunks {
        server::serve::chunks::decode(&data, &mut out).expect("a well-formed chunk");
    }
    out
}

fn run_body(stage: i64, model: i64, config: i64, duration_s: f64) -> Value {
    json!({"stage_id": stage, "model_id": model, "config_id": config,
           "reference": REFERENCE, "duration_s": duration_s})
}

/// A lab on a small tmpfs whose 20 kHz run has filled it and ended.
struct Filled {
    lab: Lab,
    fs: SmallFs,
    ballast: std::path::PathBuf,
    ids: (i64, i64, i64),
    run_id: i64,
}

/// Starts a lab on a tmpfs with a ballast file leaving [`LEAVE_FREE`], starts a long
/// 20 kHz run (001's stage with PI+HC+IS+SP) and waits until the run is no longer
/// going on. With `top_up`, the ballast takes the last free bytes as soon as the disk
/// is seen full, so that not even the run's end fits. Asserts that the run ended
/// within 3 s of the disk filling.
async fn run_until_the_disk_is_full(top_up: bool) -> Filled {
    let mut fs = SmallFs::mount(FS_MB);
    let lab = Lab::start_in(fs.take_dir(), false).await;
    let (stage, model, config) = lab.setup("P-753", "yang2014-stage", "pi-hc-is-sp").await;
    let ballast = fs.fill_leaving(LEAVE_FREE);
    let started = Instant::now();
    let (s, run) = lab
        .post("/api/runs", &run_body(stage, model, config, 60.0))
        .await;
    assert_eq!(s, 201, "{run}");
    let id = run["id"].as_i64().unwrap();
    let mut full_at = None;
    let deadline = started + Duration::from_secs(60);
    let ended = loop {
        assert!(
            Instant::now() < deadline,
            "run {id} still going on after a minute"
        );
        if full_at.is_none() && fs.free_bytes() < FULL_BELOW {
            full_at = Some(Instant::now());
            if top_up {
                fs.fill_up(&ballast);
            }
        }
        let (s, status) = lab.get("/api/status").await;
        assert_eq!(s, 200, "{status}");
        if !status["running"].as_array().unwrap().contains(&json!(id)) {
            break Instant::now();
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    let full_at = full_at.expect("the disk filled during the run");
    let after_full = ended.saturating_duration_since(full_at);
    eprintln!(
        "run {id}: disk full {:.2} s after the start; the run had ended {:.2} s later",
        (full_at - started).as_secs_f64(),
        after_full.as_secs_f64()
    );
    assert!(
        after_full < Duration::from_secs(3),
        "the run ended {after_full:?} after the disk filled"
    );
    Filled {
        lab,
        fs,
        ballast,
        ids: (stage, model, config),
        run_id: id,
    }
}

impl Filled {
    /// The server answers from the full disk: status, the run list with the run.
    async fn answers(&self) {
        let (s, status) = self.lab.get("/api/status").await;
        assert_eq!(s, 200, "{status}");
        let (s, runs) = self.lab.get("/api/runs").await;
        assert_eq!(s, 200, "{runs}");
        assert!(
            runs["items"]
                .as_array()
                .unwrap()
                .iter()
                .any(|r| r["id"] == self.run_id),
            "{runs}"
        );
        let (s, run) = self.lab.get(&format!("/api/runs/{}", self.run_id)).await;
        assert_eq!(s, 200, "{run}");
        eprintln!(
            "run {} on the full disk: status {}, end_reason {}",
            self.run_id, run["status"], run["end_reason"]
        );
    }

    /// POST /api/runs on the same stage (a short run); status and body.
    async fn start_again(&self) -> (u16, Value) {
        let (stage, model, config) = self.ids;
        self.lab
            .post("/api/runs", &run_body(stage, model, config, 0.2))
            .await
    }

    /// Frees the ballast; a new run on the stage starts (201) and completes; the full
    /// run is `aborted: storage: ...`, its report says aborted. Then the server is
    /// stopped and the SQLite file checked: integrity, and `samples` counts the
    /// samples stored, which end at the safe output if the ramp's end was stored.
    async fn free_and_check(self) {
        std::fs::remove_file(&self.ballast).unwrap();
        let (s, next) = self.start_again().await;
        assert_eq!(s, 201, "a new run on the stage once space is free: {next}");
        let next = self.lab.wait_run(next["id"].as_i64().unwrap()).await;
        assert_eq!(next["status"], "completed", "{next}");
        let id = self.run_id;
        let (_, run) = self.lab.get(&format!("/api/runs/{id}")).await;
        assert_eq!(run["status"], "aborted", "{run}");
        let reason = run["end_reason"].as_str().unwrap();
        assert!(reason.starts_with("aborted: storage: "), "{run}");
        let (s, report) = self.lab.get(&format!("/api/runs/{id}/report")).await;
        assert_eq!(s, 200, "{report}");
        assert_eq!(report["aborted"], true, "{report}");
        let (_, events) = self.lab.get(&format!("/api/runs/{id}/events")).await;
        eprintln!("run {id}: end_reason {reason:?}; events {events}");

        let dir = self.lab.shutdown().await;
        let pool = open_db(dir.path()).await;
        let check: String = sqlx::query_scalar("PRAGMA integrity_check")
            .fetch_one(&pool)
            .await
            .unwrap();
        assert_eq!(check, "ok");
        let stored = stored_samples(&pool, id).await;
        assert_eq!(
            run["samples"].as_i64().unwrap(),
            stored.len() as i64,
            "the row counts what was stored"
        );
        let produced = report["samples"].as_u64().unwrap();
        eprintln!(
            "run {id}: {} samples stored of {produced} the loop produced",
            stored.len()
        );
        assert!(
            !stored.is_empty() && (stored.len() as u64) < produced,
            "some samples were stored, not all"
        );
        assert!(produced < 60 * 20_000, "the run ended early: {produced}");
        let last = stored.last().unwrap();
        if last.k + 1 == produced {
            // The end of the ramp was stored: it is at the safe output.
            assert!(
                last.flags & flags::ENDING != 0 && last.u_v == 0.0,
                "{last:?}"
            );
        }
        pool.close().await;
        drop(dir);
        drop(self.fs);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_disk_ramps_the_run_to_safe_and_ends_it_aborted() {
    let filled = run_until_the_disk_is_full(false).await;
    filled.answers().await;
    filled.free_and_check().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_disk_too_full_for_the_runs_end_still_ends_it_and_frees_the_stage() {
    let filled = run_until_the_disk_is_full(true).await;
    filled.answers().await;
    // Still full: a new run may fail to be stored, but the stage is not busy.
    let (s, body) = filled.start_again().await;
    eprintln!("a new run on the full disk: {s} {body}");
    assert_ne!(s, 409, "the stage is not busy: {body}");
    if s == 201 {
        filled.lab.wait_run(body["id"].as_i64().unwrap()).await;
    }
    filled.free_and_check().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_running_row_whose_run_is_not_going_on_does_not_make_the_stage_busy() {
    let lab = Lab::start(false).await;
    let (stage, model, config) = lab.setup("P-753", "yang2014-stage", "pi-hc").await;
    // A row left `running` by a run whose end could not be stored.
    let pool = open_db(lab.dir.path()).await;
    let stale: i64 = sqlx::query_scalar(
        "INSERT INTO runs (stage_id, model_id, config_id, label, model_json, config_json, reference, \
         duration_s, backend, software_version, sample_rate_hz, output_unit, created_at, started_at, status) \
         VALUES (?, ?, ?, 'left behind', '{}', '{}', 'step:amp_um=1', 1.0, 'sim', '0', 20000.0, 'um', \
         '2024-01-01T00:00:00.000Z', '2024-01-01T00:00:00.000Z', 'running') RETURNING id",
    )
    .bind(stage)
    .bind(model)
    .bind(config)
    .fetch_one(&pool)
    .await
    .unwrap();

    let (s, run) = lab
        .post("/api/runs", &run_body(stage, model, config, 0.2))
        .await;
    assert_eq!(s, 201, "{run}");
    let (_, old) = lab.get(&format!("/api/runs/{stale}")).await;
    assert_eq!(old["status"], "failed", "{old}");
    let reason = old["end_reason"].as_str().unwrap();
    assert!(
        reason.starts_with("failed: the run ended but its end could not be stored (storage"),
        "{old}"
    );
    assert!(old["ended_at"].is_string(), "{old}");
    let run = lab.wait_run(run["id"].as_i64().unwrap()).await;
    assert_eq!(run["status"], "completed", "{run}");

    // A run going on is not stale: a second start is refused as busy, and its row
    // stays running.
    let (s, long) = lab
        .post("/api/runs", &run_body(stage, model, config, 30.0))
        .await;
    assert_eq!(s, 201, "{long}");
    let long_id = long["id"].as_i64().unwrap();
    let (s, busy) = lab
        .post("/api/runs", &run_body(stage, model, config, 0.2))
        .await;
    assert_eq!(s, 409, "{busy}");
    let (_, long) = lab.get(&format!("/api/runs/{long_id}")).await;
    assert_eq!(long["status"], "running", "{long}");
    let (s, stopped) = lab
        .post(&format!("/api/runs/{long_id}/stop"), &json!({}))
        .await;
    assert_eq!(s, 200, "{stopped}");
    assert_eq!(stopped["status"], "stopped", "{stopped}");
    pool.close().await;
}
