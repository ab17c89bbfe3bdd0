//! Peak memory of the lab server serving a long run (a bench binary that prints
//! numbers for BENCHMARKS.md; it asserts nothing).
//!
//! It stores a run of `PIEZOLAB_RSS_S` seconds (default 3600) at 20 kHz, 72 million
//! samples in quarter-second chunks as the recorder writes them, straight into a
//! fresh lab database; starts `piezolab serve` on it as its own process; downloads the
//! recording as CSV, JSON and MAT and renders its three plots; and after each reads
//! the server's peak resident set (`VmHWM` in /proc/PID/status) and the time taken.
//!
//! `cargo bench -p server --bench recording_rss`

use std::io::{BufRead as _, BufReader};
use std::process::{Command, Stdio};
use std::time::Instant;

use realtime::Sample;
use server::serve::{chunks, db};

const FS_HZ: f64 = 20_000.0;
const CHUNK: usize = 5_000;

fn peak_rss_mb(pid: u32) -> f64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// Stores a completed run of `n` samples; returns its id.
async fn store_run(pool: &sqlx::SqlitePool, n: usize) -> i64 {
    let model = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/yang2014-stage.json"
    ))
    .unwrap();
    sqlx::query("INSERT INTO stages (id, name, created_at) VALUES (1, 'bench', 'now')")
        .execute(pool)
        .await
        .unwrap();
    let id: i64 = sqlx::query_scalar(
        "INSERT INTO runs (stage_id, label, model_json, config_json, reference, duration_s, backend, \
         software_version, sample_rate_hz, output_unit, created_at, status, samples) \
         VALUES (1, 'pi', ?, '{}', 'sine:amp_um=10,freq_hz=1', ?, 'sim', 'bench', ?, 'um', 'now', 'completed', ?) RETURNING id",
    )
    .bind(&model)
    .bind(n as f64 / FS_HZ)
    .bind(FS_HZ)
    .bind(n as i64)
    .fetch_one(pool)
    .await
    .unwrap();
    let mut data = Vec::new();
    let mut tx = pool.begin().await.unwrap();
    for (seq, k0) in (0..n).step_by(CHUNK).enumerate() {
        let samples: Vec<Sample> = (k0..(k0 + CHUNK).min(n))
            .map(|k| {
                let t = k as f64 / FS_HZ;
                let r = 10.0 * (std::f64::consts::TAU * t).sin();
                Sample {
                    k: k as u64,
                    r,
                    u_v: 0.1 * r + 5.0,
                    y: 0.98 * r,
                    flags: 0,
                }
            })
            .collect();
        data.clear();
        chunks::encode(&samples, &mut data);
        sqlx::query("INSERT INTO run_chunks (run_id, seq, k0, n, data) VALUES (?, ?, ?, ?, ?)")
            .bind(id)
            .bind(seq as i64)
            .bind(k0 as i64)
            .bind(samples.len() as i64)
            .bind(&data)
            .execute(&mut *tx)
            .await
            .unwrap();
        if seq % 400 == 399 {
            tx.commit().await.unwrap();
            tx = pool.begin().await.unwrap();
        }
    }
    tx.commit().await.unwrap();
    id
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let seconds: f64 = std::env::var("PIEZOLAB_RSS_S")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3600.0);
    let n = (seconds * FS_HZ) as usize;
    let dir = tempfile::tempdir().unwrap();
    let t0 = Instant::now();
    let pool = db::open(dir.path()).await.unwrap();
    let id = store_run(&pool, n).await;
    pool.close().await;
    println!(
        "stored {n} samples ({seconds} s at 20 kHz) in {:.1} s",
        t0.elapsed().as_secs_f64()
    );

    let mut child = Command::new(env!("CARGO_BIN_EXE_piezolab"))
        .args(["serve", "--addr", "127.0.0.1:0", "--no-examples", "--data"])
        .arg(dir.path())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let base = line
        .split_whitespace()
        .find(|w| w.starts_with("http://"))
        .unwrap()
        .to_owned();
    let pid = child.id();
    println!("| request | bytes | time (s) | server peak RSS after (MB) |");
    println!("|---|---|---|---|");
    println!("| (server started) | | | {:.0} |", peak_rss_mb(pid));
    let http = reqwest::Client::new();
    let paths = [
        format!("/api/runs/{id}/recording?format=csv"),
        format!("/api/runs/{id}/recording?format=json"),
        format!("/api/runs/{id}/recording?format=mat"),
        format!("/api/runs/{id}/plot/trace.svg"),
        format!("/api/runs/{id}/plot/error.png"),
        format!("/api/runs/{id}/plot/hysteresis.png"),
    ];
    for path in paths {
        let t = Instant::now();
        let mut r = http.get(format!("{base}{path}")).send().await.unwrap();
        assert!(r.status().is_success(), "{path}: {}", r.status());
        let mut bytes = 0usize;
        while let Some(piece) = r.chunk().await.unwrap() {
            bytes += piece.len();
        }
        println!(
            "| GET {path} | {bytes} | {:.1} | {:.0} |",
            t.elapsed().as_secs_f64(),
            peak_rss_mb(pid)
        );
    }
    let _ = child.kill();
    let _ = child.wait();
}
