//! `GET /metrics` scraped for real while a loop runs, and its text parsed by the
//! Prometheus project's own parser (`prometheus_client` for Python): the requests
//! made before are counted under their matched route and status, the running loop's
//! lateness histogram is there under its stage, and the runs are counted by status.
//! `/metrics` follows `/api`'s access rules.

mod common;

use std::io::Write;
use std::process::{Command, Stdio};

use common::Lab;
use serde_json::{Value, json};

const REFERENCE: &str = "sine:amp_um=2.5,offset_um=2.5,freq_hz=5,phase_rad=-1.5707963267948966";

/// Parses Prometheus text with `prometheus_client.parser`; one JSON object per sample.
fn parse(text: &str) -> Vec<Value> {
    let script = r#"
import json, sys
from prometheus_client.parser import text_string_to_metric_families
for family in text_string_to_metric_families(sys.stdin.read()):
    for s in family.samples:
        print(json.dumps({"family": family.name, "type": family.type, "name": s.name,
                          "labels": s.labels, "value": s.value}))
"#;
    let mut child = Command::new("python3")
        .args(["-c", script])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3 runs");
    child
        .stdin
        .take()
        .unwrap()
        .write_all(text.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "the parser refused the text: {}\n{text}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// The samples named `name` whose labels include every `(key, value)` of `with`.
fn find<'a>(samples: &'a [Value], name: &str, with: &[(&str, &str)]) -> Vec<&'a Value> {
    samples
        .iter()
        .filter(|s| s["name"] == name)
        .filter(|s| with.iter().all(|(k, v)| s["labels"][k] == *v))
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_scrape_during_a_run_has_the_requests_the_loop_and_the_runs() {
    let lab = Lab::start(false).await;
    let (stage, model, config) = lab
        .setup("metrics stage", "ming2018-stage", "ff-mpc-i")
        .await;
    assert_eq!(lab.get("/api/runs/424242").await.0, 404);
    let (s, run) = lab
        .post(
            "/api/runs",
            &json!({"stage_id": stage, "model_id": model, "config_id": config,
                    "reference": REFERENCE, "duration_s": 3.0}),
        )
        .await;
    assert_eq!(s, 201, "{run}");
    let id = run["id"].as_i64().unwrap();
    tokio::time::sleep(std::time::Duration::from_millis(500)).await;
    let r = reqwest::get(lab.url("/metrics")).await.unwrap();
    assert_eq!(r.status(), 200);
    let content_type = r.headers()["content-type"].to_str().unwrap().to_owned();
    assert!(content_type.starts_with("text/plain"), "{content_type}");
    let text = r.text().await.unwrap();
    assert!(text.contains("le=\"+Inf\""), "{text}");
    let samples = parse(&text);

    let counted = |route: &str, status: &str| {
        find(
            &samples,
            "piezolab_http_requests_total",
            &[("route", route), ("status", status)],
        )
        .iter()
        .map(|s| s["value"].as_f64().unwrap())
        .sum::<f64>()
    };
    assert_eq!(counted("/api/runs/{id}", "404"), 1.0);
    assert_eq!(counted("/api/runs", "201"), 1.0);
    assert_eq!(counted("/api/stages", "201"), 1.0);

    let stage_label = stage.to_string();
    let run_label = id.to_string();
    let labels = [
        ("stage_id", stage_label.as_str()),
        ("run_id", run_label.as_str()),
    ];
    let count = find(&samples, "piezolab_loop_lateness_seconds_count", &labels);
    assert_eq!(count.len(), 1, "{samples:?}");
    let ticks = count[0]["value"].as_f64().unwrap();
    // Half a second at 5 kHz, give or take the start.
    assert!(ticks > 500.0, "{ticks} ticks");
    let inf = find(&samples, "piezolab_loop_lateness_seconds_bucket", &labels)
        .into_iter()
        .find(|s| {
            s["labels"]["le"]
                .as_str()
                .and_then(|v| v.parse::<f64>().ok())
                == Some(f64::INFINITY)
        })
        .unwrap_or_else(|| panic!("no +Inf bucket in {samples:?}"));
    assert_eq!(inf["value"].as_f64().unwrap(), ticks);
    assert_eq!(
        find(&samples, "piezolab_loop_missed_deadlines_total", &labels).len(),
        1
    );
    let running = find(&samples, "piezolab_runs", &[("status", "running")]);
    assert_eq!(running.len(), 1);
    assert_eq!(running[0]["value"].as_f64().unwrap(), 1.0);
    assert_eq!(
        find(&samples, "piezolab_jobs_queued", &[])[0]["value"].as_f64(),
        Some(0.0)
    );
    lab.post(&format!("/api/runs/{id}/stop"), &json!({})).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_need_a_token_where_the_api_does() {
    let lab = Lab::start(true).await;
    let r = reqwest::get(lab.url("/metrics")).await.unwrap();
    assert_eq!(r.status(), 401);
    let open = Lab::start(false).await;
    let r = reqwest::get(open.url("/metrics")).await.unwrap();
    assert_eq!(r.status(), 200);
}
