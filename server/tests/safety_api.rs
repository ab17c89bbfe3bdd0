//! The lab server's safety rules over real HTTP with a real SQLite file: the e-stop
//! reaches the loop without the database and reports its latency; ids are never
//! reused and a deleted run's share links die with it.

mod common;

use common::Lab;
use serde_json::json;

const REFERENCE: &str = "sine:amp_um=2.5,offset_um=2.5,freq_hz=5,phase_rad=-1.5707963267948966";

async fn start_run(lab: &Lab, (stage, model, config): (i64, i64, i64), duration_s: f64) -> i64 {
    let (s, run) = lab
        .post(
            "/api/runs",
            &json!({"stage_id": stage, "model_id": model, "config_id": config,
                    "reference": REFERENCE, "duration_s": duration_s}),
        )
        .await;
    assert_eq!(s, 201, "{run}");
    run["id"].as_i64().unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_e_stop_ramps_at_the_slew_limit_and_logs_its_latency() {
    let lab = Lab::start(false).await;
    let ids = lab.setup("bench", "ming2018-stage", "mpc-i").await;
    let id = start_run(&lab, ids, 60.0).await;
    tokio::time::sleep(std::time::Duration::from_millis(600)).await;
    let (s, ended) = lab.post(&format!("/api/runs/{id}/estop"), &json!({})).await;
    assert_eq!(
        (s, ended["status"].as_str()),
        (200, Some("aborted")),
        "{ended}"
    );
    assert_eq!(ended["end_reason"], "aborted: e-stop", "{ended}");
    let (s, events) = lab.get(&format!("/api/runs/{id}/events")).await;
    assert_eq!(s, 200);
    let estop = events
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["kind"] == "estop")
        .unwrap_or_else(|| panic!("no estop event: {events}"));
    let latency_us = estop["detail"]["latency_us"].as_f64().expect("a latency");
    // The request reaches the loop through one atomic store; the loop's next tick (at
    // most one 200 µs period away at 5 kHz, plus a loaded machine's stalls) writes the
    // first safe command. An answer through the database would take longer than this.
    assert!((0.0..1e6).contains(&latency_us), "{latency_us} µs");

    // The samples: the ramp starts where the loop was and moves at most one slew step
    // (the model's range × 1000 per second) per sample down to the safe output.
    let u = lab.commands(id).await;
    assert_eq!(*u.last().unwrap(), 0.0, "ends at the safe output");
    let model = common::example("ming2018-stage");
    let range = model["input"]["max"].as_f64().unwrap() - model["input"]["min"].as_f64().unwrap();
    let step = range * 1000.0 / 5000.0;
    let worst = u
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(0.0, f64::max);
    assert!(
        worst <= step * (1.0 + 1e-9),
        "a step of {worst} V > {step} V"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_deleted_runs_id_and_share_links_are_never_handed_out_again() {
    let lab = Lab::start(false).await;
    let ids = lab.setup("bench", "ming2018-stage", "mpc-i").await;
    let first = start_run(&lab, ids, 0.2).await;
    lab.wait_run(first).await;
    let (s, share) = lab
        .post("/api/shares", &json!({"kind": "run", "run_id": first}))
        .await;
    assert_eq!(s, 201, "{share}");
    let (s, both) = lab
        .post(
            "/api/shares",
            &json!({"kind": "comparison", "run_ids": [first]}),
        )
        .await;
    assert_eq!(s, 201, "{both}");
    let link = share["url"].as_str().unwrap().to_owned();
    let api_link = link.replace("/share/", "/api/share/");
    assert_eq!(lab.get(&api_link).await.0, 200);

    // The newest run is deleted: SQLite alone would give its id to the next run.
    let r = lab
        .http
        .delete(lab.url(&format!("/api/runs/{first}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    let second = start_run(&lab, ids, 0.2).await;
    lab.wait_run(second).await;
    assert!(second > first, "run {second} reuses an id ({first})");
    let (s, v) = lab.get(&api_link).await;
    assert_eq!(s, 404, "the old link shows {v}");
    let r = lab.http.get(lab.url(&link)).send().await.unwrap();
    assert_eq!(r.status(), 404);
    let (_, shares) = lab.get("/api/shares").await;
    assert!(
        shares
            .as_array()
            .unwrap()
            .iter()
            .all(|s| !s["revoked_at"].is_null()),
        "both links of the deleted run are revoked: {shares}"
    );

    // Models and recordings too.
    let (_, m) = lab.get(&format!("/api/models/{}", ids.1)).await;
    let model = json!({"name": "copy", "model": m["model"]});
    let (s, a) = lab.post("/api/models", &model).await;
    assert_eq!(s, 201, "{a}");
    let a = a["id"].as_i64().unwrap();
    let r = lab
        .http
        .delete(lab.url(&format!("/api/models/{a}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    let (_, b) = lab.post("/api/models", &model).await;
    assert!(b["id"].as_i64().unwrap() > a, "{b}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rates_and_run_lengths_over_their_caps_are_refused_naming_the_cap() {
    let lab = Lab::start(false).await;
    let (stage, model, config) = lab.setup("bench", "ming2018-stage", "mpc-i").await;
    let before = lab.totals().await;
    let mut fast = common::example("ming2018-stage");
    fast["sample_rate_hz"] = json!(1e9);
    let (s, v) = lab
        .post("/api/models", &json!({"name": "fast", "model": fast}))
        .await;
    assert_eq!(
        (s, v["field"].as_str()),
        (422, Some("model.sample_rate_hz")),
        "{v}"
    );
    assert!(v["allowed"].as_str().unwrap().contains("200000"), "{v}");
    // A 100 kHz model is allowed, but not for 1000 s: 10^8 samples, over the cap of
    // 72 000 000 (an hour at 20 kHz), which keeps a run's buffers within memory.
    fast["sample_rate_hz"] = json!(1e5);
    let (s, m) = lab
        .post("/api/models", &json!({"name": "fast", "model": fast}))
        .await;
    assert_eq!(s, 201, "{m}");
    let (s, v) = lab
        .post(
            "/api/runs",
            &json!({"stage_id": stage, "model_id": m["id"], "config_id": config,
                    "reference": REFERENCE, "duration_s": 1000.0}),
        )
        .await;
    assert_eq!((s, v["field"].as_str()), (422, Some("duration_s")), "{v}");
    assert!(v["allowed"].as_str().unwrap().contains("72000000"), "{v}");
    let _ = model;
    let after_model = lab.totals().await;
    assert_eq!(after_model[3], before[3], "no run row was written");
    assert_eq!(
        after_model[1],
        before[1] + 1,
        "only the allowed model was stored"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_and_stalled_connections_neither_stop_a_run_nor_the_api() {
    use tokio::io::AsyncWriteExt as _;
    let lab = Lab::start(false).await;
    let ids = lab.setup("bench", "ming2018-stage", "mpc-i").await;
    let id = start_run(&lab, ids, 3.0).await;
    let addr = lab.base.trim_start_matches("http://").to_owned();
    // 500 connections that send nothing, and one that sends half a request.
    let mut idle = Vec::new();
    for _ in 0..500 {
        idle.push(
            tokio::net::TcpStream::connect(&addr)
                .await
                .expect("connects"),
        );
    }
    let mut stalled = tokio::net::TcpStream::connect(&addr).await.unwrap();
    stalled
        .write_all(b"GET /api/status HTTP/1.1\r\nHost: 127.0")
        .await
        .unwrap();
    let t0 = std::time::Instant::now();
    for _ in 0..20 {
        let (s, v) = lab.get("/api/status").await;
        assert_eq!(s, 200, "{v}");
    }
    assert!(
        t0.elapsed() < std::time::Duration::from_secs(5),
        "{:?}",
        t0.elapsed()
    );
    let run = lab.wait_run(id).await;
    assert_eq!(run["status"], "completed", "{run}");
    // The header-read timeout closes the stalled one (and the idle ones).
    let mut buf = [0u8; 256];
    let closed = tokio::time::timeout(
        std::time::Duration::from_secs(server::serve::listen::HEADER_READ_TIMEOUT_S + 5),
        async {
            use tokio::io::AsyncReadExt as _;
            loop {
                match stalled.read(&mut buf).await {
                    Ok(0) | Err(_) => return,
                    Ok(_) => {}
                }
            }
        },
    )
    .await;
    assert!(
        closed.is_ok(),
        "a connection that never finished its headers stayed open"
    );
    drop(idle);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_run_serves_a_bounded_number_of_live_clients() {
    let lab = Lab::start(false).await;
    let ids = lab.setup("bench", "ming2018-stage", "mpc-i").await;
    let id = start_run(&lab, ids, 30.0).await;
    let ws = lab
        .url(&format!("/api/runs/{id}/live"))
        .replace("http://", "ws://");
    let mut clients = Vec::new();
    for _ in 0..server::serve::experiment::MAX_WATCHERS {
        let (c, _) = tokio_tungstenite::connect_async(ws.as_str())
            .await
            .expect("a live client");
        clients.push(c);
    }
    match tokio_tungstenite::connect_async(ws.as_str()).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => assert_eq!(r.status(), 503),
        other => panic!(
            "one client too many was not refused: {:?}",
            other.map(|_| ())
        ),
    }
    // A client that leaves frees its place.
    drop(clients.pop());
    tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    let (c, _) = tokio_tungstenite::connect_async(ws.as_str())
        .await
        .expect("a place again");
    clients.push(c);
    let (s, v) = lab.post(&format!("/api/runs/{id}/stop"), &json!({})).await;
    assert_eq!(s, 200, "{v}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_streamed_recording_reads_back_the_same_in_every_format() {
    use server::recording::{Mapping, csv, json, mat};
    let lab = Lab::start(false).await;
    let ids = lab.setup("bench", "ming2018-stage", "mpc-i").await;
    let id = start_run(&lab, ids, 1.3).await;
    lab.wait_run(id).await;
    let get = |format: &'static str| {
        let url = lab.url(&format!("/api/runs/{id}/recording?format={format}"));
        let http = lab.http.clone();
        async move {
            let r = http.get(url).send().await.unwrap();
            assert_eq!(r.status(), 200);
            r.bytes().await.unwrap().to_vec()
        }
    };
    let (csv_bytes, json_bytes, mat_bytes) =
        (get("csv").await, get("json").await, get("mat").await);
    let from_json = json::read(&json_bytes).expect("the streamed JSON reads back");
    let (_, run) = lab.get(&format!("/api/runs/{id}")).await;
    assert_eq!(
        from_json.len() as i64,
        run["samples"].as_i64().unwrap(),
        "every sample"
    );
    let names: Vec<&str> = from_json.columns().iter().map(|c| c.name()).collect();
    assert_eq!(names, ["r", "u", "y"]);
    // The in-memory CSV writer, on what the JSON holds, writes the streamed CSV's bytes.
    let mut again = Vec::new();
    csv::write(&from_json, &mut again, Some("t")).unwrap();
    assert_eq!(again, csv_bytes, "CSV streamed and written whole differ");
    // The MAT reader (the matfile crate) reads the streamed, uncompressed vectors.
    let mapping = Mapping::time_column("t", "u", "y");
    let from_mat = mat::read(&mat_bytes, &mapping).expect("the streamed MAT reads back");
    let from_csv = csv::read(&csv_bytes, &mapping).expect("the streamed CSV reads back");
    for rec in [&from_mat, &from_csv] {
        assert_eq!(rec.values("u"), from_json.values("u"));
        assert_eq!(rec.values("y"), from_json.values("y"));
        assert!((rec.sample_rate_hz() - 5000.0).abs() < 1e-6);
    }
    // Plots come from the reduced trace of the same samples.
    for kind in ["trace.svg", "error.png", "hysteresis.svg"] {
        let r = lab
            .http
            .get(lab.url(&format!("/api/runs/{id}/plot/{kind}")))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200, "{kind}");
        assert!(r.bytes().await.unwrap().len() > 1000, "{kind}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_ninth_run_at_once_is_refused() {
    let lab = Lab::start(false).await;
    let (_, model, config) = lab.setup("stage 0", "ming2018-stage", "mpc-i").await;
    let mut ids = Vec::new();
    for i in 0..server::serve::runs::MAX_RUNS {
        let (s, st) = lab
            .post("/api/stages", &json!({"name": format!("stage {}", i + 1)}))
            .await;
        assert_eq!(s, 201, "{st}");
        ids.push(start_run(&lab, (st["id"].as_i64().unwrap(), model, config), 30.0).await);
    }
    let before = lab.totals().await;
    let (s, v) = lab
        .post(
            "/api/runs",
            &json!({"stage_id": 1, "model_id": model, "config_id": config,
                    "reference": REFERENCE, "duration_s": 1.0}),
        )
        .await;
    assert_eq!(s, 429, "{v}");
    assert_eq!(lab.totals().await, before, "the refused run stored nothing");
    for id in ids {
        let (s, v) = lab.post(&format!("/api/runs/{id}/stop"), &json!({})).await;
        assert_eq!(s, 200, "{v}");
    }
}
