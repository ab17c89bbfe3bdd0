//! Load on the lab server (a bench binary, not a test: it prints numbers for
//! BENCHMARKS.md and asserts nothing about time).
//!
//! 1. REST: 100 concurrent clients for `PIEZOLAB_LOAD_S` seconds (default 30), each
//!    looping over a list, a single item and a small create; latency p50/p99/max.
//! 2. Loop: a 20 kHz simulated run of `PIEZOLAB_RUN_S` seconds (default 20) with no
//!    WebSocket client, then the same run with 10 clients on its live stream, then
//!    again without; the loop's lateness p99.9 and missed deadlines of each, side by
//!    side. The loop asks for SCHED_FIFO 80 on CPU 1 with locked memory.
//!
//! 3. E-stop: `PIEZOLAB_ESTOPS` times (default 40), a 20 kHz run with 10 WebSocket
//!    clients on its live stream while 100 REST clients write, e-stopped after 0.3 s;
//!    the latency from the request's arrival to the first safe command written to the
//!    backend, as the run's `estop` event records it: p50, p99, max.
//!
//! `cargo bench -p server --bench load`

use std::sync::Arc;
use std::time::{Duration, Instant};

use futures_util::StreamExt;
use serde_json::{Value, json};
use server::serve::{ServeConfig, bind};

fn env_s(name: &str, default: f64) -> f64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

#[path = "../../tests/support/serve_process.rs"]
mod serve_process;

use serve_process::example;

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

async fn post(http: &reqwest::Client, url: String, body: Value) -> Value {
    let r = http.post(url).json(&body).send().await.unwrap();
    assert!(r.status().is_success(), "{}", r.status());
    r.json().await.unwrap()
}

/// Starts a 20 kHz run of `run_s`, with `clients` WebSocket readers; returns
/// (lateness p99.9 µs, missed deadlines, frames received, frames skipped).
async fn loop_run(
    http: &reqwest::Client,
    base: &str,
    ids: (i64, i64, i64),
    run_s: f64,
    clients: usize,
) -> (f64, u64, u64, u64) {
    let run = post(
        http,
        format!("{base}/api/runs"),
        json!({"stage_id": ids.0, "model_id": ids.1, "config_id": ids.2,
               "reference": "sine:amp_um=30,offset_um=35,freq_hz=10", "duration_s": run_s}),
    )
    .await;
    let id = run["id"].as_i64().unwrap();
    let mut readers = Vec::new();
    for _ in 0..clients {
        let url = base.replace("http://", "ws://") + &format!("/api/runs/{id}/live");
        readers.push(tokio::spawn(async move {
            let (mut socket, _) = tokio_tungstenite::connect_async(url).await.unwrap();
            let (mut frames, mut skipped, mut last) = (0u64, 0u64, None::<u32>);
            while let Some(Ok(msg)) = socket.next().await {
                if !msg.is_binary() {
                    continue;
                }
                let f = api::live::decode(&msg.into_data()).unwrap();
                if let Some(prev) = last {
                    skipped += u64::from(api::live::dropped_between(prev, f.seq()));
                }
                last = Some(f.seq());
                frames += 1;
                if matches!(f, api::live::LiveFrame::End { .. }) {
                    break;
                }
            }
            (frames, skipped)
        }));
    }
    let (mut frames, mut skipped) = (0, 0);
    for r in readers {
        let (f, s) = r.await.unwrap();
        frames += f;
        skipped += s;
    }
    loop {
        let r: Value = http
            .get(format!("{base}/api/runs/{id}"))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        if r["status"] != "running" {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let report: Value = http
        .get(format!("{base}/api/runs/{id}/report"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let t = &report["telemetry"];
    println!(
        "  (run {id}: OS granted: {}; {})",
        report["os"]["priority"], report["os"]["affinity"]
    );
    (
        t["lateness"]["p999_us"].as_f64().unwrap(),
        t["missed_deadlines"].as_u64().unwrap(),
        frames,
        skipped,
    )
}

#[tokio::main(flavor = "multi_thread")]
async fn main() {
    // `cargo bench` passes `--bench`; a plain `cargo test` of benches passes nothing.
    if std::env::args().any(|a| a == "--test" || a == "--list") {
        return;
    }
    let load_s = env_s("PIEZOLAB_LOAD_S", 30.0);
    let run_s = env_s("PIEZOLAB_RUN_S", 20.0);
    let dir = tempfile::tempdir().unwrap();
    let config = ServeConfig {
        addr: "127.0.0.1:0".parse().unwrap(),
        data_dir: dir.path().to_owned(),
        bundle: server::serve::bundle::Bundle::Dir(dir.path().join("static")),
        require_token: false,
        allowed_hosts: Vec::new(),
        rt: realtime::RtRequest {
            priority: Some(80),
            cpu: Some(1),
            lock_memory: true,
        },
        seed_examples: false,
        job_workers: None,
        stage_limits: Vec::new(),
    };
    let running = bind(&config).await.unwrap();
    let base = format!("http://{}", running.addr);
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(running.serve(async {
        let _ = stop_rx.await;
    }));
    let http = reqwest::Client::new();
    let stage = post(
        &http,
        format!("{base}/api/stages"),
        json!({"name": "P-753"}),
    )
    .await;
    let model = post(
        &http,
        format!("{base}/api/models"),
        json!({"name": "001", "model": example("yang2014-stage")}),
    )
    .await;
    let cfg = post(
        &http,
        format!("{base}/api/configs"),
        json!({"name": "PI+HC", "config": example("pi-hc")}),
    )
    .await;
    let ids = (
        stage["id"].as_i64().unwrap(),
        model["id"].as_i64().unwrap(),
        cfg["id"].as_i64().unwrap(),
    );

    // 1. REST.
    let deadline = Instant::now() + Duration::from_secs_f64(load_s);
    let latencies = Arc::new(std::sync::Mutex::new(Vec::<f64>::new()));
    let tasks = rest_clients(&http, &base, ids, deadline, &latencies);
    for t in tasks {
        t.await.unwrap();
    }
    let mut l = latencies.lock().unwrap().clone();
    l.sort_by(f64::total_cmp);
    println!(
        "REST, 100 clients for {load_s} s: {} requests ({:.0}/s), latency p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        l.len(),
        l.len() as f64 / load_s,
        quantile(&l, 0.5),
        quantile(&l, 0.99),
        l.last().copied().unwrap_or(f64::NAN)
    );

    // 2. The loop, without and with WebSocket clients.
    for clients in [0usize, 10, 0] {
        let (p999, missed, frames, skipped) = loop_run(&http, &base, ids, run_s, clients).await;
        println!(
            "20 kHz run of {run_s} s with {clients:2} WebSocket clients: lateness p99.9 {p999:.1} µs, missed deadlines {missed}; frames received {frames}, skipped {skipped}"
        );
    }
    // 3. The e-stop under load.
    let estops = env_s("PIEZOLAB_ESTOPS", 40.0) as usize;
    let deadline = Instant::now() + Duration::from_secs(3600);
    let sink = Arc::new(std::sync::Mutex::new(Vec::<f64>::new()));
    let load = rest_clients(&http, &base, ids, deadline, &sink);
    let mut lat = Vec::new();
    for _ in 0..estops {
        lat.push(estop_once(&http, &base, ids).await);
    }
    for t in load {
        t.abort();
    }
    lat.sort_by(f64::total_cmp);
    println!(
        "e-stop of a 20 kHz run with 10 WebSocket clients and 100 REST clients writing, {} times: request to first safe command p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs",
        lat.len(),
        quantile(&lat, 0.5),
        quantile(&lat, 0.99),
        lat.last().copied().unwrap_or(f64::NAN)
    );
    let _ = stop_tx.send(());
    server.await.unwrap().unwrap();
}

/// 100 clients looping over a list, an item and a create until `deadline`, their
/// latencies (ms) into `latencies`.
fn rest_clients(
    http: &reqwest::Client,
    base: &str,
    ids: (i64, i64, i64),
    deadline: Instant,
    latencies: &Arc<std::sync::Mutex<Vec<f64>>>,
) -> Vec<tokio::task::JoinHandle<()>> {
    (0..100)
        .map(|c| {
            let (http, base, latencies) = (http.clone(), base.to_owned(), Arc::clone(latencies));
            tokio::spawn(async move {
                let mut mine = Vec::new();
                let mut i = 0u64;
                while Instant::now() < deadline {
                    let t0 = Instant::now();
                    let r = match i % 3 {
                        0 => {
                            http.get(format!("{base}/api/configs?limit=20"))
                                .send()
                                .await
                        }
                        1 => {
                            http.get(format!("{base}/api/models/{}", ids.1))
                                .send()
                                .await
                        }
                        _ => {
                            http.post(format!("{base}/api/stages"))
                                .json(&json!({"name": format!("client {c} stage {i} {:?}", t0)}))
                                .send()
                                .await
                        }
                    };
                    let ok = r.map(|r| r.status().is_success()).unwrap_or(false);
                    assert!(ok, "a request failed under load");
                    mine.push(t0.elapsed().as_secs_f64() * 1e3);
                    i += 1;
                }
                latencies.lock().unwrap().extend(mine);
            })
        })
        .collect()
}

/// One 20 kHz run with 10 live clients, e-stopped after 0.3 s; the e-stop's latency, µs.
async fn estop_once(http: &reqwest::Client, base: &str, ids: (i64, i64, i64)) -> f64 {
    let run = post(
        http,
        format!("{base}/api/runs"),
        json!({"stage_id": ids.0, "model_id": ids.1, "config_id": ids.2,
               "reference": "sine:amp_um=30,offset_um=35,freq_hz=10", "duration_s": 60.0}),
    )
    .await;
    let id = run["id"].as_i64().unwrap();
    let url = base.replace("http://", "ws://") + &format!("/api/runs/{id}/live");
    let mut readers = Vec::new();
    for _ in 0..10 {
        let url = url.clone();
        readers.push(tokio::spawn(async move {
            let (mut socket, _) = tokio_tungstenite::connect_async(url).await.unwrap();
            while let Some(Ok(_)) = socket.next().await {}
        }));
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    post(http, format!("{base}/api/runs/{id}/estop"), json!({})).await;
    for r in readers {
        let _ = r.await;
    }
    let events: Value = http
        .get(format!("{base}/api/runs/{id}/events"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    events
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["kind"] == "estop")
        .and_then(|e| e["detail"]["latency_us"].as_f64())
        .unwrap_or(f64::NAN)
}
