//! Crash recovery: a 20 kHz simulated run started through the API, the server killed
//! with SIGKILL three seconds in, then started again on the same data directory. The
//! run must be marked interrupted, keep at least two seconds of samples, and the
//! SQLite file must pass `PRAGMA integrity_check`.

use std::time::Duration;

use serde_json::{Value, json};

#[path = "support/serve_process.rs"]
mod serve_process;

use serve_process::{Server, example};

async fn post(http: &reqwest::Client, url: String, body: Value) -> Value {
    let r = http.post(url).json(&body).send().await.unwrap();
    assert!(r.status().is_success(), "{}", r.status());
    r.json().await.unwrap()
}

#[tokio::test]
async fn a_killed_server_leaves_an_interrupted_run_with_its_samples_and_a_sound_database() {
    let dir = tempfile::tempdir().unwrap();
    let http = reqwest::Client::new();
    let mut server = Server::start(dir.path(), Some(&dir.path().join("static")));
    let b = server.base.clone();
    let stage = post(&http, format!("{b}/api/stages"), json!({"name": "P-753"})).await;
    let model = post(
        &http,
        format!("{b}/api/models"),
        json!({"name": "001 stage", "model": example("yang2014-stage")}),
    )
    .await;
    let config = post(
        &http,
        format!("{b}/api/configs"),
        json!({"name": "PI+HC", "config": example("pi-hc")}),
    )
    .await;
    let run = post(
        &http,
        format!("{b}/api/runs"),
        json!({"stage_id": stage["id"], "model_id": model["id"], "config_id": config["id"],
               "reference": "sine:amp_um=30,offset_um=35,freq_hz=10", "duration_s": 60.0}),
    )
    .await;
    assert_eq!(run["sample_rate_hz"], 20000.0);
    let id = run["id"].as_i64().unwrap();
    tokio::time::sleep(Duration::from_secs(3)).await;
    server.child.kill().unwrap(); // SIGKILL: no shutdown, no flush.
    server.child.wait().unwrap();

    let server = Server::start(dir.path(), Some(&dir.path().join("static")));
    let b = server.base.clone();
    let run: Value = http
        .get(format!("{b}/api/runs/{id}"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(run["status"], "interrupted", "{run}");
    assert!(
        run["end_reason"].as_str().unwrap().contains("interrupted"),
        "{run}"
    );
    let samples = run["samples"].as_i64().unwrap();
    assert!(samples >= 2 * 20_000, "only {samples} samples kept");
    let csv = http
        .get(format!("{b}/api/runs/{id}/recording?format=csv"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert_eq!(
        csv.lines().count() as i64,
        samples + 1,
        "header + every kept sample"
    );
    // The samples kept are the first ones, in order, without a gap.
    let t: Vec<f64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(t[0], 0.0);
    assert!((t[t.len() - 1] - (samples - 1) as f64 / 20_000.0).abs() < 1e-9);

    // A new run on the stage is allowed: the interrupted one no longer holds it.
    let again = http
        .post(format!("{b}/api/runs"))
        .json(
            &json!({"stage_id": stage["id"], "model_id": model["id"], "config_id": config["id"],
                      "reference": "sine:amp_um=30,offset_um=35,freq_hz=10", "duration_s": 0.1}),
        )
        .send()
        .await
        .unwrap();
    assert_eq!(again.status(), 201);
    drop(server);

    let pool = sqlx::SqlitePool::connect(&format!(
        "sqlite://{}",
        dir.path().join("piezolab.sqlite").display()
    ))
    .await
    .unwrap();
    let check: String = sqlx::query_scalar("PRAGMA integrity_check")
        .fetch_one(&pool)
        .await
        .unwrap();
    assert_eq!(check, "ok");
}
